//! A realistic calibration result for the report tests: a simulated planar capture with known
//! truth (Brown K1..K3 + P camera, 0.3 px noise, 1% gross errors), calibrated by psc and
//! analysed by collinear-calib, so the report is exercised on the numbers it will be given.
#![allow(dead_code)]

use collinear_calib::{analyse_psc, calibrate_psc, AnalysisOptions, PscOptions};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::{CalibrationResult, Warning};
use collinear_sim::{simulate_planar, NoiseSpec, PlanarSpec, Simulation};

/// The simulated noise, px.
pub const SIGMA_PX: f64 = 0.3;

pub fn true_camera() -> Camera {
    Camera::new(
        LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: false,
        },
        vec![760.0, 652.0, 471.0, -0.2, 0.06, -0.02, 1.2e-3, -8e-4],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap()
}

/// The capture; image 0 is renamed to `first_name` (user input the report must escape).
pub fn simulate(first_name: &str) -> Simulation {
    let noise = NoiseSpec {
        sigma_px: SIGMA_PX,
        outlier_fraction: 0.01,
        ..NoiseSpec::default()
    };
    let mut sim =
        simulate_planar(&PlanarSpec::chessboard_capture(true_camera(), noise, 12, 6)).unwrap();
    sim.observations.images[0].name = first_name.to_string();
    sim
}

/// Only what `Calibration::to_result` writes (no analysis sections).
pub fn bare_result(sim: &Simulation) -> CalibrationResult {
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    psc.calibration.to_result(&sim.observations, "mm")
}

/// Every section filled in, by collinear-calib's analysis of the psc calibration with the
/// a priori sigma stated (so sigma0 is tested), plus one warning with markup in it
/// (user-visible text the report must escape).
pub fn full_result(sim: &Simulation) -> CalibrationResult {
    let options = PscOptions {
        sigma_px: Some(SIGMA_PX),
        ..PscOptions::default()
    };
    let psc = calibrate_psc(&sim.observations, &sim.target, &options).unwrap();
    let mut result = analyse_psc(
        &sim.observations,
        &sim.target,
        &psc,
        &AnalysisOptions::default(),
    )
    .unwrap();
    result.target = "chessboard:9x6:30mm".into();
    result.warnings.push(Warning {
        code: "test-markup".into(),
        message: "A warning with <markup> in it.".into(),
        remedy: "Add images with the target near the corners & edges.".into(),
    });
    result
}

pub mod rig;
