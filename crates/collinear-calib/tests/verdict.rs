//! The verdict on a calibration: each trigger fires on a capture or result built to fire it, and
//! good captures never fire one.

mod common;

use collinear_calib::{
    analyse_calibration, calibrate_planar, local_noise_px, verdict, AnalysisOptions, Calibration,
    RefineOptions, MAX_PROJECTION_SIGMA_PX,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::CalibrationResult;

fn codes(v: &collinear_io::Verdict) -> Vec<String> {
    v.reasons.iter().map(|r| r.code.clone()).collect()
}

/// The model-free corner noise: 0.3 px simulated, on a perspective lens and on a 200-degree
/// fisheye. Each of ~1000 neighbourhoods has 6 degrees of freedom, so the median's own scatter
/// is a few percent; 15% allows for what a quadratic cannot follow of a fisheye inside a
/// neighbourhood (measured: 0.304 and 0.315 px).
#[test]
fn local_noise_measures_the_corner_noise_without_a_lens_model() {
    let fisheye = Camera::new(
        LensModel::KB4,
        vec![401.3, 400.6, 639.2, 481.4, 0.021, -0.0032, 4.1e-4, -2.8e-5],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap();
    for (truth, fill) in [(common::true_camera(), (0.5, 0.8)), (fisheye, (0.25, 0.45))] {
        let mut spec = common::capture_spec(truth.clone(), 0.3, 0.0, 20, 4);
        spec.fill = fill;
        let sim = collinear_sim::simulate_planar(&spec).unwrap();
        let noise = local_noise_px(&sim.observations, &sim.target).unwrap();
        eprintln!("{}: local noise {noise:.4} px (0.3 simulated)", truth.model);
        assert!((noise / 0.3 - 1.0).abs() < 0.15, "{}: {noise}", truth.model);
    }
}

/// 15 simulated views (0.3 px) of the tests' true camera, calibrated with `model` from the image
/// size alone, and analysed (with cross-validation when asked).
fn calibrated(
    model: LensModel,
    seed: u64,
    cross_validation: bool,
) -> (collinear_sim::Simulation, Calibration, CalibrationResult) {
    let sim = common::simulate_capture(common::true_camera(), 0.3, 0.0, 15, seed);
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        model,
        &RefineOptions::default(),
    )
    .unwrap();
    let options = AnalysisOptions {
        cross_validation,
        ..AnalysisOptions::default()
    };
    let r = analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options).unwrap();
    (sim, cal, r)
}

/// A good capture calibrated with its true model: usable, no reason.
#[test]
fn a_good_capture_is_usable() {
    let (_, _, r) = calibrated(common::OPENCV5, 8, true);
    let v = r.verdict.as_ref().unwrap();
    assert!(v.usable, "{:?}", codes(v));
}

/// A barrel-distorted lens (k1 = -0.2, about 25 px at the corners) calibrated as a pinhole: the
/// residuals are many times the 0.3 px noise, so lack of fit fires; cross-validation may fire as
/// well.
#[test]
fn a_model_without_the_lens_distortion_is_unusable() {
    let (_, _, r) = calibrated(LensModel::Pinhole { skew: false }, 9, false);
    let v = r.verdict.as_ref().unwrap();
    assert!(!v.usable);
    // The model error also inflates sigma0 and with it the predicted uncertainty.
    assert!(
        codes(v).contains(&"unusable-lack-of-fit".to_string()),
        "{v:?}"
    );
}

/// The true camera with a k3 that folds the distortion over inside the observed region (the
/// radial function r (1 + k1 r^2 + k2 r^4 + k3 r^6) turns back below the largest observed
/// radius): the fold check fires, naming a pixel.
#[test]
fn a_model_that_folds_where_the_data_are_is_unusable() {
    let (sim, mut cal, _) = calibrated(common::OPENCV5, 10, false);
    let k3 = cal
        .camera
        .model
        .param_names()
        .iter()
        .position(|n| *n == "k3");
    cal.camera.params[k3.unwrap()] = -0.6;
    let r = cal.to_result(&sim.observations, "mm");
    let v = verdict(&sim.observations, &sim.target, &cal, &r);
    assert!(!v.usable);
    assert_eq!(codes(&v), ["unusable-fold"], "{v:?}");
    assert!(v.reasons[0].message.contains("pixel ("));
}

/// The precision and cross-validation rules on a good result with the statistics they read
/// moved past their limits (and only just within them: no reason).
#[test]
fn precision_and_cross_validation_limits() {
    let (sim, cal, r) = calibrated(common::OPENCV5, 8, true);
    let hi = r
        .cross_validation
        .as_ref()
        .unwrap()
        .expected_range_px
        .unwrap()[1];
    let mut near = r.clone();
    let set_sigma = |r: &mut CalibrationResult, value: f64| {
        let grid = &mut r.projection_uncertainty.as_mut().unwrap().grid;
        for v in &mut grid.values {
            *v = Some(value);
        }
    };
    set_sigma(&mut near, 0.99 * MAX_PROJECTION_SIGMA_PX);
    near.cross_validation.as_mut().unwrap().rms_px = 2.9 * hi;
    let v = verdict(&sim.observations, &sim.target, &cal, &near);
    assert!(v.usable, "{:?}", codes(&v));
    let mut far = near.clone();
    set_sigma(&mut far, 1.01 * MAX_PROJECTION_SIGMA_PX);
    far.cross_validation.as_mut().unwrap().rms_px = 3.1 * hi;
    let v = verdict(&sim.observations, &sim.target, &cal, &far);
    assert_eq!(
        codes(&v),
        ["unusable-cross-validation", "unusable-precision"]
    );
}
