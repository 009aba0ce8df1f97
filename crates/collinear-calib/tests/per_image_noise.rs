//! Corner noise that differs between the images of one capture (motion blur, defocus): each
//! image's points are tested for gross errors at their own image's noise (crate::local_noise),
//! so a blurred view's clean corners are not gross errors, the gross errors of every view are
//! still found, and an image far noisier than the rest is named.

mod common;

use std::collections::HashSet;

use collinear_calib::{
    analyse_calibration, analyse_psc, calibrate_planar, calibrate_psc, measure_local_noise,
    measure_local_noise_about, AnalysisOptions, LocalNoise, PscOptions, RefineOptions,
    MAX_GROSS_ERROR_FRACTION,
};
use collinear_io::{CalibrationResult, ObservationSet};
use collinear_sim::Simulation;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Views of the tests' capture (9 x 6 chessboard, 54 points each).
const VIEWS: usize = 20;
/// Noise per image, cycling: three sharp views to one blurred (EuRoC cam0's images read
/// 0.1-0.9 px, a quarter of them above 0.4 px).
const SHARP_AND_BLURRED: [f64; 4] = [0.3, 0.3, 0.3, 0.9];
/// Clean points that the local measure calls gross: those at the board's edge, whose patch lies
/// on one side of them (the allowance of tests/verdict.rs; measured 0.2-0.3%).
const EDGE_ALLOWANCE: f64 = 0.01;

/// The simulated capture with Gaussian noise of `sigmas[i % len]` px in image i, and a fraction
/// `gross` of the points moved by `gross_px` (length uniform in the range, direction uniform);
/// the (image, id) of each point moved.
fn capture(
    sigmas: &[f64],
    gross: f64,
    gross_px: (f64, f64),
    seed: u64,
) -> (Simulation, HashSet<(usize, u32)>) {
    let mut sim = common::simulate_capture(common::true_camera(), 0.0, 0.0, VIEWS, seed);
    let mut rng = StdRng::seed_from_u64(seed ^ 0x9e37_79b9);
    let mut planted = HashSet::new();
    for (i, image) in sim.observations.images.iter_mut().enumerate() {
        let normal = Normal::new(0.0, sigmas[i % sigmas.len()]).unwrap();
        for p in &mut image.points {
            p.u += normal.sample(&mut rng);
            p.v += normal.sample(&mut rng);
            if rng.random::<f64>() < gross {
                let length = rng.random_range(gross_px.0..=gross_px.1);
                let angle = rng.random_range(0.0..std::f64::consts::TAU);
                p.u += length * angle.cos();
                p.v += length * angle.sin();
                planted.insert((i, p.id));
            }
        }
    }
    (sim, planted)
}

fn print_images(noise: &LocalNoise, sigmas: &[f64]) {
    eprintln!(
        "capture noise {:.3} px, gross errors {} of {} ({:.2}%)",
        noise.noise_px,
        noise.gross_errors,
        noise.patches,
        100.0 * noise.gross_error_fraction()
    );
    for i in &noise.images {
        eprintln!(
            "  image {:2}: simulated {:.2} px, own {:.3} px, tested at {:.3} px{}, gross {} of {}",
            i.image,
            sigmas[i.image % sigmas.len()],
            i.own_px,
            i.noise_px,
            if i.capped { " (capped)" } else { "" },
            i.gross_errors,
            i.tested
        );
    }
}

fn psc_result(observations: &ObservationSet, sim: &Simulation) -> CalibrationResult {
    let psc = calibrate_psc(observations, &sim.target, &PscOptions::default()).unwrap();
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    analyse_psc(observations, &sim.target, &psc, &options).unwrap()
}

fn codes(warnings: &[collinear_io::Warning]) -> Vec<String> {
    warnings.iter().map(|w| w.code.clone()).collect()
}

/// Sharp views at 0.3 px and blurred ones at 0.9 px, no gross errors. With one noise scale for
/// the capture (0.41 px here, the sharp views being the majority) the blurred views' clean
/// corners beyond 5 times it would be gross errors, 10% of them, 2.5% of the capture, over the
/// 2% tolerated. Tested at their own image's noise, only the board's edge remains (within
/// [`EDGE_ALLOWANCE`]), over the pixels and over psc's fitted camera. Over the camera, which
/// takes out what a quadratic cannot follow of the lens, each image's own noise is within 40%
/// (4 standard deviations: its median over 54 centres scatters by 0.72 / sqrt(54) = 10%; read
/// 0.89-1.34 times the simulated here) of the simulated, and no image reaches the cap; psc's
/// result is usable.
#[test]
fn images_of_different_noise_are_not_refused_for_gross_errors() {
    let (sim, _) = capture(&SHARP_AND_BLURRED, 0.0, (0.0, 0.0), 31);
    let raw = measure_local_noise(&sim.observations, &sim.target).unwrap();
    print_images(&raw, &SHARP_AND_BLURRED);
    assert!(raw.gross_error_fraction() <= EDGE_ALLOWANCE, "{raw:?}");
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    let about = measure_local_noise_about(
        &sim.observations,
        &sim.target,
        &psc.calibration.camera,
        &psc.calibration.cam_from_target,
    )
    .unwrap();
    print_images(&about, &SHARP_AND_BLURRED);
    assert!(about.gross_error_fraction() <= EDGE_ALLOWANCE, "{about:?}");
    for i in &about.images {
        let simulated = SHARP_AND_BLURRED[i.image % SHARP_AND_BLURRED.len()];
        assert!((i.own_px / simulated - 1.0).abs() < 0.4, "{i:?}");
        assert!(!i.capped, "{i:?}");
    }
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let r = analyse_psc(&sim.observations, &sim.target, &psc, &options).unwrap();
    let verdict = r.verdict.as_ref().unwrap();
    eprintln!(
        "psc: rejected {}, rms {:.3} px, {:?}",
        psc.rejected.len(),
        r.rms_px,
        codes(&verdict.reasons)
    );
    assert!(verdict.usable, "{:?}", verdict.reasons);
    assert!(!codes(&r.warnings).contains(&"noisy-images".to_string()));
}

/// The same capture with 8% gross errors of 6-15 px: beyond 5 times the blurred views' 0.9 px,
/// so each is detectable in its own image. The local measure counts the planted fraction
/// (within 4 binomial standard deviations and the edge allowance), psc's snooping finds at
/// least 95% of them and its result is usable, and a least-squares calibration, which keeps
/// them, is refused for gross errors.
#[test]
fn gross_errors_in_images_of_different_noise_are_found() {
    let (sim, planted) = capture(&SHARP_AND_BLURRED, 0.08, (6.0, 15.0), 32);
    let noise = measure_local_noise(&sim.observations, &sim.target).unwrap();
    print_images(&noise, &SHARP_AND_BLURRED);
    let points: usize = sim.observations.images.iter().map(|i| i.points.len()).sum();
    let share = planted.len() as f64 / points as f64;
    let sd = (share * (1.0 - share) / noise.patches as f64).sqrt();
    let fraction = noise.gross_error_fraction();
    eprintln!("planted {share:.4}, counted {fraction:.4}");
    assert!(
        (fraction - share).abs() <= 4.0 * sd + EDGE_ALLOWANCE,
        "{fraction}"
    );

    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    let found = psc
        .rejected
        .iter()
        .filter(|r| planted.contains(&(r.image_index, r.id)))
        .count();
    eprintln!(
        "psc rejected {}, of them planted {found} of {}",
        psc.rejected.len(),
        planted.len()
    );
    assert!(found as f64 >= 0.95 * planted.len() as f64);
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let r = analyse_psc(&sim.observations, &sim.target, &psc, &options).unwrap();
    let verdict = r.verdict.as_ref().unwrap();
    assert!(verdict.usable, "{:?}", verdict.reasons);

    let joint = calibrate_planar(
        &sim.observations,
        &sim.target,
        common::OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    let r = analyse_calibration(&sim.observations, &sim.target, &joint, "joint", &options).unwrap();
    let reasons = codes(&r.verdict.as_ref().unwrap().reasons);
    eprintln!("joint: {reasons:?}");
    assert!(share > MAX_GROSS_ERROR_FRACTION);
    assert!(
        reasons.contains(&"unusable-gross-errors".to_string()),
        "{reasons:?}"
    );
}

/// One view of 5 px noise among 0.3 px ones: 17 times the capture's noise, far beyond the cap
/// of 3, so it cannot pass unseen. psc's snooping removes most of its points (so the verdict's
/// count, over the points adjusted, no longer holds them); the analysis names it in a
/// `noisy-images` warning.
#[test]
fn an_image_far_noisier_than_the_rest_is_named() {
    let mut sigmas = [0.3; VIEWS];
    sigmas[7] = 5.0;
    let (sim, _) = capture(&sigmas, 0.0, (0.0, 0.0), 33);
    let noise = measure_local_noise(&sim.observations, &sim.target).unwrap();
    print_images(&noise, &sigmas);
    let capped: Vec<usize> = noise.capped_images().map(|i| i.image).collect();
    assert_eq!(capped, [7]);
    let r = psc_result(&sim.observations, &sim);
    let warning = r.warnings.iter().find(|w| w.code == "noisy-images");
    eprintln!(
        "psc: {:?}, {warning:?}",
        codes(&r.verdict.as_ref().unwrap().reasons)
    );
    let name = &sim.observations.images[7].name;
    assert!(warning.is_some_and(|w| w.message.contains(name.as_str())));
}
