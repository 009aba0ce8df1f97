//! Fixtures shared by the calibration tests: the OpenCV5 camera they simulate, the standard
//! simulated capture, and fresh noise on a simulation's exact observations.
#![allow(dead_code)]

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_io::ObservationSet;
use collinear_sim::{simulate_planar, NoiseSpec, PlanarSpec, Simulation};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

pub const OPENCV5: LensModel = LensModel::OpenCv(OpenCvTerms {
    k3: true,
    rational: false,
    thin_prism: false,
    tilt: false,
});

/// The true camera of the simulated captures: 1280 x 960, about 80 degrees, barrel distortion.
pub fn true_camera() -> Camera {
    Camera::new(
        OPENCV5,
        vec![760.0, 758.0, 652.0, 471.0, -0.2, 0.06, 4e-4, -3e-4, -0.008],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap()
}

/// The observations of `sim` with new Gaussian noise of `sigma` px (reproducible by `seed`).
pub fn with_noise(sim: &Simulation, sigma: f64, seed: u64) -> ObservationSet {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma).unwrap();
    let mut obs = sim.observations.clone();
    for image in &mut obs.images {
        for p in &mut image.points {
            p.u += normal.sample(&mut rng);
            p.v += normal.sample(&mut rng);
        }
    }
    obs
}

/// The standard capture of the calibration tests: `num_images` views of a 9 x 6 chessboard of
/// 30 mm squares (flat), tilted by up to 45 degrees, rolled, spanning 50-80% of the horizontal
/// field of view, with `noise_px` Gaussian noise and a fraction `outlier_fraction` of gross
/// errors.
pub fn capture_spec(
    camera: Camera,
    noise_px: f64,
    outlier_fraction: f64,
    num_images: usize,
    seed: u64,
) -> PlanarSpec {
    let noise = NoiseSpec {
        sigma_px: noise_px,
        outlier_fraction,
        ..NoiseSpec::default()
    };
    PlanarSpec::chessboard_capture(camera, noise, num_images, seed)
}

/// [`capture_spec`] simulated.
pub fn simulate_capture(
    camera: Camera,
    noise_px: f64,
    outlier_fraction: f64,
    num_images: usize,
    seed: u64,
) -> Simulation {
    simulate_planar(&capture_spec(
        camera,
        noise_px,
        outlier_fraction,
        num_images,
        seed,
    ))
    .unwrap()
}

/// The model table of a psc run, for the test log.
pub fn print_table(psc: &collinear_calib::PscCalibration) {
    eprintln!("model           n  sigma0  redund     BIC    radial  signif  max|rho|");
    for t in &psc.model_table {
        eprintln!(
            "{:14} {:2} {:7.4} {:7} {:9.1} {:>7} {:>7}  {}  | {}",
            t.model.name(),
            t.num_intrinsics,
            t.sigma0.unwrap_or(f64::NAN),
            t.redundancy,
            t.bic,
            if t.radial_test_passed { "pass" } else { "FAIL" },
            if t.terms_significant { "yes" } else { "no" },
            t.max_correlation
                .as_ref()
                .map_or(String::new(), |(a, b, r)| format!("{a}-{b} {r:+.3}")),
            t.t_values
                .iter()
                .map(|(n, v)| format!("{n} {v:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    eprintln!("chosen: {}", psc.chosen_reason);
}
