//! The verdict on a calibration: each trigger fires on a capture or result built to fire it, and
//! good captures never fire one.

mod common;

use collinear_calib::{
    analyse_calibration, analyse_psc, calibrate_planar, calibrate_psc, measure_local_noise,
    network_verdict, verdict, AnalysisOptions, Calibration, PscOptions, RefineOptions,
    MAX_GROSS_ERROR_FRACTION, MAX_PROJECTION_SIGMA_PX, MIN_GROSS_ERROR_PX,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::CalibrationResult;

fn codes(v: &collinear_io::Verdict) -> Vec<String> {
    v.reasons.iter().map(|r| r.code.clone()).collect()
}

/// The model-free corner noise: 0.3 px simulated, on a perspective lens and on a 200-degree
/// fisheye, with 0 to 30% gross errors of 5-30 px. The median over ~1000 trimmed patch fits
/// scatters by a few percent; 15% allows for what a quadratic cannot follow of a fisheye inside
/// a patch. The gross errors counted are the planted ones: within 4 binomial standard
/// deviations of the planted fraction, plus 1% for clean points at the board's edge, whose
/// patch lies on one side of them so that the quadratic extrapolates (measured: 0.3%).
#[test]
fn local_noise_measures_the_corner_noise_and_gross_errors_without_a_lens_model() {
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
        for planted in [0.0, 0.1, 0.3] {
            let mut spec = common::capture_spec(truth.clone(), 0.3, planted, 20, 4);
            spec.fill = fill;
            let sim = collinear_sim::simulate_planar(&spec).unwrap();
            let local = measure_local_noise(&sim.observations, &sim.target).unwrap();
            let fraction = local.gross_error_fraction();
            eprintln!(
                "{} {planted}: noise {:.4} px (0.3 simulated), gross errors {fraction:.4} of {} patches",
                truth.model, local.noise_px, local.patches
            );
            assert!((local.noise_px / 0.3 - 1.0).abs() < 0.15, "{local:?}");
            let sd = (planted * (1.0 - planted) / local.patches as f64).sqrt();
            assert!((fraction - planted).abs() <= 4.0 * sd + 0.01, "{local:?}");
        }
    }
}

/// Rendered images give corner noise of a few hundredths of a pixel with a systematic tail; a
/// 5-sigma test alone would call a 0.3 px deviation gross. 10% of the points moved by 0.2-0.4
/// px over 0.02 px noise are not gross errors (under [`MIN_GROSS_ERROR_PX`]); moved by 1-2 px
/// they are, and are counted as planted (4 binomial sd + 1%, as above).
#[test]
fn deviations_under_half_a_pixel_are_never_gross_errors() {
    for (range, counted) in [((0.2, 0.4), false), ((1.0, 2.0), true)] {
        let mut spec = common::capture_spec(common::true_camera(), 0.02, 0.1, 20, 4);
        (spec.noise.outlier_min_px, spec.noise.outlier_max_px) = range;
        let sim = collinear_sim::simulate_planar(&spec).unwrap();
        let local = measure_local_noise(&sim.observations, &sim.target).unwrap();
        let fraction = local.gross_error_fraction();
        eprintln!("moved {range:?} px: {local:?}");
        let expected = if counted { 0.1 } else { 0.0 };
        let sd = (0.1 * 0.9 / local.patches as f64).sqrt();
        assert!(
            (fraction - expected).abs() <= 4.0 * sd + 0.01,
            "{range:?}: {local:?}"
        );
        assert!(MIN_GROSS_ERROR_PX > range.1 || counted);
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
    let v = verdict(&sim.observations, &sim.observations, &sim.target, &cal, &r);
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
    let v = verdict(
        &sim.observations,
        &sim.observations,
        &sim.target,
        &cal,
        &near,
    );
    assert!(v.usable, "{:?}", codes(&v));
    let mut far = near.clone();
    set_sigma(&mut far, 1.01 * MAX_PROJECTION_SIGMA_PX);
    far.cross_validation.as_mut().unwrap().rms_px = 3.1 * hi;
    let v = verdict(
        &sim.observations,
        &sim.observations,
        &sim.target,
        &cal,
        &far,
    );
    assert_eq!(
        codes(&v),
        ["unusable-cross-validation", "unusable-precision"]
    );
}

fn psc_verdict(
    sim: &collinear_sim::Simulation,
) -> Result<Vec<String>, collinear_calib::CalibError> {
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default())?;
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let r = analyse_psc(&sim.observations, &sim.target, &psc, &options)?;
    Ok(codes(r.verdict.as_ref().unwrap()))
}

/// Planted gross errors of 5-30 px, 0 to 90% of the observations. Up to 20% psc removes them
/// and the result is usable; from 30% to 50% psc refuses (more than 20% rejected); beyond, its
/// own robust scale is inflated and snooping passes everything, and the verdict refuses by the
/// model-free measure: the noise and the gross errors left in the observations adjusted.
#[test]
fn planted_gross_errors_from_0_to_90_percent() {
    for planted in [0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9] {
        let sim = common::simulate_capture(common::true_camera(), 0.2, planted, 14, 3);
        let verdict = psc_verdict(&sim);
        eprintln!("planted {planted}: {verdict:?}");
        match verdict {
            Ok(reasons) if planted <= 0.2 => assert!(reasons.is_empty(), "{planted}: {reasons:?}"),
            Ok(reasons) => assert!(
                reasons
                    .iter()
                    .any(|c| c == "unusable-noise" || c == "unusable-gross-errors"),
                "{planted}: {reasons:?}"
            ),
            Err(collinear_calib::CalibError::TooManyOutliers { .. }) => {
                assert!(planted > 0.2, "{planted}")
            }
            Err(e) => panic!("{planted}: {e}"),
        }
    }
}

/// Least squares keeps every gross error: 5% of them make a joint calibration unusable, by
/// name.
#[test]
fn gross_errors_in_a_least_squares_mode_are_unusable() {
    let sim = common::simulate_capture(common::true_camera(), 0.3, 0.05, 15, 11);
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        common::OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let r = analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options).unwrap();
    let reasons = codes(r.verdict.as_ref().unwrap());
    assert!(
        reasons.contains(&"unusable-gross-errors".to_string()),
        "{reasons:?}"
    );
}

/// Corner noise of 5 px is far above any detector's: unusable whatever the fit; 1 px (a blurred
/// capture) is not refused for its noise.
#[test]
fn noise_far_above_detection_is_unusable() {
    for (sigma, refused) in [(5.0, true), (1.0, false)] {
        let sim = common::simulate_capture(common::true_camera(), sigma, 0.0, 15, 12);
        let reasons = psc_verdict(&sim).unwrap();
        assert_eq!(
            reasons.contains(&"unusable-noise".to_string()),
            refused,
            "{sigma} px: {reasons:?}"
        );
    }
}

/// Two images repeated under other names among 12: the copies are named.
#[test]
fn copied_images_are_unusable() {
    let mut sim = common::simulate_capture(common::true_camera(), 0.3, 0.0, 12, 13);
    for k in 0..2 {
        let mut copy = sim.observations.images[k].clone();
        copy.name = format!("copy_of_{}", copy.name);
        sim.observations.images.push(copy);
    }
    let reasons = psc_verdict(&sim).unwrap();
    assert_eq!(
        reasons.first().map(String::as_str),
        Some("unusable-copies"),
        "{reasons:?}"
    );
}

/// Twenty images of one pose (new noise in each): refused, by the start (the views do not
/// determine the focal length) or by the verdict (one distinct pose).
#[test]
fn views_that_repeat_one_pose_are_refused() {
    let one = common::simulate_capture(common::true_camera(), 0.0, 0.0, 1, 14);
    let mut sim = one.clone();
    sim.observations.images.clear();
    for k in 0..20 {
        let noisy = common::with_noise(&one, 0.3, 100 + k);
        let mut image = noisy.images[0].clone();
        image.name = format!("view_{k:02}");
        sim.observations.images.push(image);
    }
    match psc_verdict(&sim) {
        Ok(reasons) => assert!(
            reasons.contains(&"unusable-identical-views".to_string()),
            "{reasons:?}"
        ),
        Err(e) => eprintln!("refused by the start: {e}"),
    }
}

/// An adjustment cut off after two iterations has not converged: unusable.
#[test]
fn an_adjustment_that_did_not_converge_is_unusable() {
    let sim = common::simulate_capture(common::true_camera(), 0.3, 0.0, 15, 15);
    let mut options = RefineOptions::default();
    options.lm.max_iterations = 2;
    let cal = calibrate_planar(&sim.observations, &sim.target, common::OPENCV5, &options).unwrap();
    assert!(!cal.converged);
    let r = cal.to_result(&sim.observations, "mm");
    let v = verdict(&sim.observations, &sim.observations, &sim.target, &cal, &r);
    assert!(
        codes(&v).contains(&"unusable-not-converged".to_string()),
        "{v:?}"
    );
}

/// A wide fisheye (1920 x 1080, fx 520, about 125 degrees across) with 15% gross errors, all of
/// which snooping removes: the quadratic patches over the pixels cannot follow the lens's
/// curvature where gross errors were cut from them, and read it as noise (with one noise scale
/// for the capture they counted clean points as gross errors, over 2% of the cleaned set);
/// over the fitted camera's residuals they read the simulated noise and no gross errors, and
/// the verdict takes that measure.
#[test]
fn a_wide_fisheye_cleaned_by_snooping_is_not_refused_for_gross_errors() {
    let truth = Camera::new(
        LensModel::KB4,
        vec![520.0, 520.0, 960.0, 540.0, 0.02, -0.003, 4e-4, -3e-5],
        ImageSize {
            width: 1920,
            height: 1080,
        },
    )
    .unwrap();
    // The board of `collinear simulate planar`, on which this was found.
    let spec = collinear_sim::PlanarSpec {
        board: collinear_io::TargetGeometry::Chessboard {
            cols: 10,
            rows: 7,
            square: 30.0,
        },
        ..common::capture_spec(truth, 0.2, 0.15, 20, 13)
    };
    let sim = collinear_sim::simulate_planar(&spec).unwrap();
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    let mut cleaned = sim.observations.clone();
    for r in &psc.rejected {
        cleaned.images[r.image_index]
            .points
            .retain(|p| p.id != r.id);
    }
    let raw = measure_local_noise(&cleaned, &sim.target).unwrap();
    let about = collinear_calib::measure_local_noise_about(
        &cleaned,
        &sim.target,
        &psc.calibration.camera,
        &psc.calibration.cam_from_target,
    )
    .unwrap();
    eprintln!(
        "raw {raw:?}, about the camera {about:?}, rejected {}",
        psc.rejected.len()
    );
    // Over the pixels the curvature reads as noise: the capture's, and each image's own,
    // whose scale then hides its clean points' misfit (before per-image scales, over 2% of the
    // cleaned set were counted as gross errors).
    assert!(raw.noise_px > 1.5 * about.noise_px, "{raw:?}");
    assert!(
        about.gross_error_fraction() < 0.5 * MAX_GROSS_ERROR_FRACTION,
        "{about:?}"
    );
    // 0.2 px noise: the consistency factor holds to about 10% on chessboards.
    assert!((about.noise_px - 0.2).abs() < 0.03, "{about:?}");
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let r = analyse_psc(&sim.observations, &sim.target, &psc, &options).unwrap();
    let verdict = r.verdict.as_ref().unwrap();
    assert!(verdict.usable, "{:?}", codes(verdict));
}

/// The network verdict on a good result is usable; residuals three times the marks' sigma are
/// unusable only beyond 3 px as well (a user's too small sigma is no wrong minimum), and an
/// unconverged bundle is unusable whatever its residuals.
#[test]
fn network_verdict_limits() {
    let (_, cal, mut r) = calibrated(common::OPENCV5, 8, false);
    let observed: Vec<nalgebra::Vector2<f64>> = vec![nalgebra::Vector2::new(600.0, 400.0)];
    let good = network_verdict(&r, &cal.camera, &observed, true, 1.0);
    assert!(good.usable, "{:?}", codes(&good));
    // rms 2.5 px per coordinate against a claimed 0.1 px: 25 times, but within what marks do.
    r.rms_px = 2.5 * std::f64::consts::SQRT_2;
    assert!(network_verdict(&r, &cal.camera, &observed, true, 0.1).usable);
    r.rms_px = 3.5 * std::f64::consts::SQRT_2;
    let far = network_verdict(&r, &cal.camera, &observed, true, 1.0);
    assert_eq!(codes(&far), vec!["unusable-lack-of-fit".to_string()]);
    // 3.5 px against a claimed 1.5 px is within 3 times it.
    assert!(network_verdict(&r, &cal.camera, &observed, true, 1.5).usable);
    r.rms_px = 0.3;
    let stopped = network_verdict(&r, &cal.camera, &observed, false, 1.0);
    assert_eq!(codes(&stopped), vec!["unusable-not-converged".to_string()]);
}
