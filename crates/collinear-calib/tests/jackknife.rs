//! The image-level (jackknife) covariance on simulated captures (OpenCV5 camera, 9 x 6
//! chessboard, 0.3 px corner noise): with independent corner noise only, the jackknife sigmas
//! agree with the formal ones and the `covariance-understated` warning is rare; with an error
//! shared by the corners of each image (a common random offset per image) the jackknife is
//! larger and the warning fires. Release mode.

mod common;

use collinear_calib::{
    analyse_calibration, calibrate_planar, understated_limit, AnalysisOptions, RefineOptions,
    UNDERSTATED_ALPHA,
};
use collinear_geom::transform::Rigid3;
use collinear_io::{CalibrationResult, ObservationSet};
use collinear_sim::Simulation;
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// An error shared by the corners of each image: the board of each image flexes by its own
/// random sag, `dz = s (1 - x'^2) (1 - y'^2)` (x', y' in -1..1 across the board, `s ~ N(0,
/// sag_sigma)` target units per image), so every corner moves by the difference of its warped
/// and flat projections (true camera and pose); the corners' own noise stays as simulated.
fn flex_boards(sim: &Simulation, observations: &mut ObservationSet, sag_sigma: f64, seed: u64) {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sag_sigma).unwrap();
    let camera = common::true_camera();
    let (lo, hi) = sim.target.points.iter().fold(
        ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p.xyz[0]), lo[1].min(p.xyz[1])],
                [hi[0].max(p.xyz[0]), hi[1].max(p.xyz[1])],
            )
        },
    );
    let unit = |v: f64, k: usize| 2.0 * (v - lo[k]) / (hi[k] - lo[k]) - 1.0;
    for (image, truth) in observations.images.iter_mut().zip(&sim.truth.images) {
        let sag = normal.sample(&mut rng);
        let pose = Rigid3::from(&truth.cam_from_world);
        for p in &mut image.points {
            let xyz = sim.target.points.iter().find(|t| t.id == p.id).unwrap().xyz;
            let flat = Vector3::from(xyz);
            let dz = sag * (1.0 - unit(xyz[0], 0).powi(2)) * (1.0 - unit(xyz[1], 1).powi(2));
            let warped = flat + Vector3::new(0.0, 0.0, dz);
            let shift = camera.project(&pose.apply(&warped)).unwrap()
                - camera.project(&pose.apply(&flat)).unwrap();
            p.u += shift.x;
            p.v += shift.y;
        }
    }
}

/// A joint calibration of a fresh capture of `images` views (boards flexing per image by
/// `sag_sigma` mm when positive), analysed with the jackknife.
fn analysed(images: usize, sag_sigma: f64, seed: u64) -> CalibrationResult {
    let sim = common::simulate_capture(common::true_camera(), 0.3, 0.0, images, seed);
    let mut observations = sim.observations.clone();
    if sag_sigma > 0.0 {
        flex_boards(&sim, &mut observations, sag_sigma, seed ^ 0x5eed);
    }
    let options = RefineOptions {
        default_sigma_px: 0.3,
        ..RefineOptions::default()
    };
    let calibration =
        calibrate_planar(&observations, &sim.target, common::OPENCV5, &options).unwrap();
    let analysis = AnalysisOptions {
        sigma_px: Some(0.3),
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    analyse_calibration(&observations, &sim.target, &calibration, "joint", &analysis).unwrap()
}

fn ratios(result: &CalibrationResult) -> Vec<f64> {
    let jk = result
        .image_level
        .as_ref()
        .expect("an image-level covariance");
    jk.ratio_to_formal
        .values()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn warned(result: &CalibrationResult) -> bool {
    result
        .warnings
        .iter()
        .any(|w| w.code == "covariance-understated")
}

/// The Monte Carlo of docs/compare.md, for the record (slow): `JACKKNIFE_MC=runs,images`.
#[test]
#[ignore]
fn ratio_distribution_monte_carlo() {
    let spec = std::env::var("JACKKNIFE_MC").unwrap_or_else(|_| "200,13,0,1".into());
    let mut it = spec.split(',').map(|s| s.parse::<f64>().unwrap());
    let (runs, images) = (it.next().unwrap() as usize, it.next().unwrap() as usize);
    for offset in it {
        let (mut all, mut max, mut mean_square, mut hits) = (Vec::new(), Vec::new(), Vec::new(), 0);
        for k in 0..runs {
            let r = analysed(images, offset, 50_000 + k as u64);
            let q = ratios(&r);
            max.push(q.iter().copied().fold(0.0, f64::max));
            mean_square.push(q.iter().map(|r| r * r).sum::<f64>() / q.len() as f64);
            all.extend(q);
            hits += usize::from(warned(&r));
        }
        let limit = understated_limit(images, 9, UNDERSTATED_ALPHA);
        eprintln!(
            "board sag sd {offset} mm, {runs} captures of {images} images: ratio quantiles 5/25/50/75/95% {:.3} {:.3} {:.3} {:.3} {:.3}; max ratio 50/90/95/99% {:.3} {:.3} {:.3} {:.3}; mean ratio^2 50/90/95/99% {:.3} {:.3} {:.3} {:.3}; limit {limit:.3}, warned {hits}/{runs}",
            quantile(&all, 0.05),
            quantile(&all, 0.25),
            quantile(&all, 0.5),
            quantile(&all, 0.75),
            quantile(&all, 0.95),
            quantile(&max, 0.5),
            quantile(&max, 0.9),
            quantile(&max, 0.95),
            quantile(&max, 0.99),
            quantile(&mean_square, 0.5),
            quantile(&mean_square, 0.9),
            quantile(&mean_square, 0.95),
            quantile(&mean_square, 0.99),
        );
    }
}

/// The median of all ratios over `captures` analysed captures, and how many warned.
fn summary(captures: usize, images: usize, sag_sigma: f64, seed: u64) -> (f64, usize) {
    let (mut all, mut hits) = (Vec::new(), 0);
    for k in 0..captures {
        let r = analysed(images, sag_sigma, seed + k as u64);
        all.extend(ratios(&r));
        hits += usize::from(warned(&r));
    }
    (quantile(&all, 0.5), hits)
}

/// Independent corner noise only, 20 captures of 13 images: the jackknife sigmas agree with
/// the formal ones (the Monte Carlo's median ratio is 1.08; the median of 180 ratios of 20
/// captures has a standard error of about 0.06, so 0.9..1.26 is three of them), and the
/// warning, false with probability about 1% per capture, fires in at most 2 of 20
/// (P(3 or more) = 0.001).
#[test]
fn independent_corner_noise_gives_jackknife_sigmas_near_the_formal_ones() {
    if cfg!(debug_assertions) {
        eprintln!("skipped in debug mode (20 captures, 13 re-adjustments each); use --release");
        return;
    }
    let (median, hits) = summary(20, 13, 0.0, 7_000);
    eprintln!("independent noise: median ratio {median:.3}, warned {hits}/20");
    assert!((0.9..1.26).contains(&median), "median ratio {median}");
    assert!(hits <= 2, "warned in {hits} of 20");
}

/// Each image's board flexes by its own random sag (sd 2 mm, 0.3 px corner noise): errors
/// shared by the corners of one image, which the formal covariance leaves out. The jackknife
/// sigmas are larger (Monte Carlo of 200 captures: median ratio 2.89; the median of 90 ratios
/// of 10 captures has a standard error of about 0.27, so 2.0 is over three below) and the
/// warning fires (157 of 200 in the Monte Carlo; fewer than 5 of 10 at that rate has
/// probability 0.009).
#[test]
fn a_per_image_board_flex_raises_the_jackknife_and_the_warning() {
    if cfg!(debug_assertions) {
        eprintln!("skipped in debug mode (10 captures, 13 re-adjustments each); use --release");
        return;
    }
    let (median, hits) = summary(10, 13, 2.0, 8_000);
    eprintln!("board flex 2 mm: median ratio {median:.3}, warned {hits}/10");
    assert!(median > 2.0, "median ratio {median}");
    assert!(hits >= 5, "warned in {hits} of 10");
}

/// The limit at the Monte Carlo's sizes (docs/compare.md).
#[test]
fn the_understated_limit_grows_as_images_get_fewer() {
    let (l8, l13, l30) = (
        understated_limit(8, 9, UNDERSTATED_ALPHA),
        understated_limit(13, 9, UNDERSTATED_ALPHA),
        understated_limit(30, 9, UNDERSTATED_ALPHA),
    );
    eprintln!("limits: 8 images {l8:.3}, 13 {l13:.3}, 30 {l30:.3}");
    assert!(l8 > l13 && l13 > l30 && l30 > 2.3);
    // 2.3 sqrt(chi2_0.99889(12) / 12) = 2.3 x 1.649.
    assert!((l13 - 3.79).abs() < 0.01, "{l13}");
}

/// compare on pairs of independent captures of one camera (independent corners, or each
/// image's board flexing by 1 mm), with the formal and with the image-level covariances: the
/// rate of Hotelling's p below 0.2 and 0.01, and the mean p; then the power at 0.01 against cx
/// moved by 7 sqrt(2) of its formal sigma (as tests/compare_stats.rs).
/// `JACKKNIFE_COMPARE=pairs,images`.
#[test]
#[ignore]
fn compare_false_alarms_monte_carlo() {
    use collinear_calib::{compare_calibrations, CompareOptions, ParameterEstimate};
    let spec = std::env::var("JACKKNIFE_COMPARE").unwrap_or_else(|_| "100,8".into());
    let mut it = spec.split(',').map(|s| s.parse::<usize>().unwrap());
    let (pairs, images) = (it.next().unwrap(), it.next().unwrap());
    for (sag, shift) in [(0.0, 0.0), (1.0, 0.0), (0.0, 7.0 * 2f64.sqrt())] {
        let mut rows = [[0.0; 3]; 2];
        for k in 0..pairs {
            let a = analysed(images, sag, 90_000 + 2 * k as u64);
            let mut b = analysed(images, sag, 90_001 + 2 * k as u64);
            let sigma_cx = b.sigmas["cx"].as_f64().unwrap();
            let cx = b.camera.parameters["cx"].as_f64().unwrap();
            b.camera.parameters["cx"] = (cx + shift * sigma_cx).into();
            let estimates = [
                (
                    ParameterEstimate::from_result(&a, "a").unwrap(),
                    ParameterEstimate::from_result(&b, "b").unwrap(),
                ),
                (
                    ParameterEstimate::image_level_from_result(&a, "a")
                        .unwrap()
                        .unwrap(),
                    ParameterEstimate::image_level_from_result(&b, "b")
                        .unwrap()
                        .unwrap(),
                ),
            ];
            for (row, (ea, eb)) in rows.iter_mut().zip(&estimates) {
                let c = compare_calibrations(ea, eb, &CompareOptions::default()).unwrap();
                let p = c.parameters.unwrap().hotelling.p_value;
                row[0] += f64::from(u8::from(p < 0.2));
                row[1] += f64::from(u8::from(p < 0.01));
                row[2] += p;
            }
        }
        for (name, row) in ["formal", "image-level"].iter().zip(rows) {
            eprintln!(
                "sag {sag} mm, cx moved by {shift:.1} formal sigmas, {pairs} pairs of {images} images, {name}: p < 0.2 in {}, p < 0.01 in {}, mean p {:.3}",
                row[0],
                row[1],
                row[2] / pairs as f64
            );
        }
    }
}
