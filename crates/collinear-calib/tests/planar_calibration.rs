//! The planar calibration path on simulated captures with known truth.

mod common;
use common::{true_camera, with_noise, OPENCV5};

use collinear_calib::{
    calibrate_planar, initialise_planar, intrinsics_from_homographies, pose_from_homography,
    refine_calibration, CalibError, RefineOptions,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::transform::Rigid3;
use collinear_sim::{simulate_planar, PlanarSpec};
use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;

fn spec(noise_px: f64, outliers: f64, num_images: usize, seed: u64) -> PlanarSpec {
    common::capture_spec(true_camera(), noise_px, outliers, num_images, seed)
}

#[test]
fn zhang_recovers_k_exactly_from_exact_homographies() {
    let k = Matrix3::new(800.0, 0.0, 640.0, 0.0, 790.0, 480.0, 0.0, 0.0, 1.0);
    let poses = [
        Rigid3::from_angle_axis(
            &Vector3::new(0.3, 0.1, 0.0),
            &Vector3::new(-100.0, -80.0, 900.0),
        ),
        Rigid3::from_angle_axis(
            &Vector3::new(-0.2, 0.4, 1.2),
            &Vector3::new(50.0, -60.0, 1000.0),
        ),
        Rigid3::from_angle_axis(
            &Vector3::new(0.1, -0.35, -0.5),
            &Vector3::new(0.0, 20.0, 800.0),
        ),
        Rigid3::from_angle_axis(
            &Vector3::new(0.45, 0.2, 0.3),
            &Vector3::new(-30.0, 10.0, 1100.0),
        ),
    ];
    let homographies: Vec<Matrix3<f64>> = poses
        .iter()
        .map(|p| {
            let r = p.rotation;
            k * Matrix3::from_columns(&[r.column(0).into(), r.column(1).into(), p.translation])
        })
        .collect();
    let estimated = intrinsics_from_homographies(&homographies).unwrap();
    assert!((estimated - k).amax() < 1e-6, "{estimated}");
    for (h, pose) in homographies.iter().zip(&poses) {
        let recovered = pose_from_homography(&k, h).unwrap();
        assert!((recovered.rotation - pose.rotation).amax() < 1e-9);
        assert!((recovered.translation - pose.translation).amax() < 1e-6);
    }
}

#[test]
fn parallel_views_do_not_determine_the_focal_length() {
    // Three fronto-parallel views: a classic degenerate capture for Zhang's method.
    let k = Matrix3::new(800.0, 0.0, 640.0, 0.0, 800.0, 480.0, 0.0, 0.0, 1.0);
    let homographies: Vec<Matrix3<f64>> = [900.0, 1000.0, 1100.0]
        .iter()
        .map(|&z| k * Matrix3::new(1.0, 0.0, -50.0, 0.0, 1.0, -40.0, 0.0, 0.0, z))
        .collect();
    assert!(matches!(
        intrinsics_from_homographies(&homographies),
        Err(CalibError::Undetermined(_))
    ));
}

/// Gross errors (5% of the corners, 5 to 30 px) must not break the closed-form start: started
/// from the initialisation of the corrupted observations, refinement on the clean ones reaches
/// the same optimum as from the clean initialisation.
#[test]
fn initialisation_survives_gross_outliers() {
    let sim = simulate_planar(&spec(0.0, 0.0, 12, 21)).unwrap();
    let clean = with_noise(&sim, 0.3, 77);
    let mut corrupted = clean.clone();
    let mut rng = StdRng::seed_from_u64(5);
    let mut count = 0;
    for image in &mut corrupted.images {
        for p in &mut image.points {
            if rand::Rng::random::<f64>(&mut rng) < 0.05 {
                let angle = rand::Rng::random::<f64>(&mut rng) * std::f64::consts::TAU;
                let length = 5.0 + 25.0 * rand::Rng::random::<f64>(&mut rng);
                p.u += length * angle.cos();
                p.v += length * angle.sin();
                count += 1;
            }
        }
    }
    assert!(count > 20);
    let reference = initialise_planar(&clean, &sim.target, 0, OPENCV5).unwrap();
    let init = initialise_planar(&corrupted, &sim.target, 0, OPENCV5).unwrap();
    assert!(init.cam_from_target.iter().all(Option::is_some));
    let options = RefineOptions::default();
    let from_clean = refine_calibration(
        &clean,
        &sim.target,
        reference.camera,
        &reference.cam_from_target,
        &options,
    )
    .unwrap();
    let from_corrupted = refine_calibration(
        &clean,
        &sim.target,
        init.camera,
        &init.cam_from_target,
        &options,
    )
    .unwrap();
    for (i, name) in OPENCV5.param_names().iter().enumerate() {
        let (a, b) = (from_clean.camera.params[i], from_corrupted.camera.params[i]);
        // Both runs stop at the same optimum to the minimiser's tolerances, far below sigma.
        assert!(
            (a - b).abs() < 1e-3 * from_clean.param_sigmas[i],
            "{name}: {a} vs {b}"
        );
    }
}

/// Every parameter within 4 of its own predicted standard deviations of the truth, and sigma0
/// consistent with the simulated noise: with the a priori sigma at 1 px, sigma0 estimates the
/// noise (0.3 px) with relative standard error 1/sqrt(2 r).
#[test]
fn calibration_recovers_the_truth_within_its_predicted_uncertainty() {
    let sim = simulate_planar(&spec(0.3, 0.0, 15, 5)).unwrap();
    let calib = calibrate_planar(
        &sim.observations,
        &sim.target,
        OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    let truth = true_camera();
    for (i, name) in OPENCV5.param_names().iter().enumerate() {
        let err = calib.camera.params[i] - truth.params[i];
        let sigma = calib.param_sigmas[i];
        assert!(
            sigma > 0.0 && err.abs() < 4.0 * sigma,
            "{name}: error {err}, sigma {sigma}"
        );
    }
    let rel_se = (1.0 / (2.0 * calib.redundancy as f64)).sqrt();
    assert!(
        (calib.sigma0 / 0.3 - 1.0).abs() < 4.0 * rel_se,
        "sigma0 {}",
        calib.sigma0
    );
    // RMS of residual lengths ~ sqrt(2) sigma, reduced slightly by the fit (factor sqrt(r/m)).
    assert!(
        (calib.rms_px / (0.3 * 2f64.sqrt()) - 1.0).abs() < 0.05,
        "rms {}",
        calib.rms_px
    );
    assert_eq!(calib.per_image.len(), 15);
    assert!(calib.per_image.iter().all(|s| s.num_points == 54));
}

/// Monte Carlo: the spread of the estimates over independent noise draws on the same capture
/// must match the predicted standard deviations. With N draws the sample standard deviation has
/// relative standard error ~ 1/sqrt(2 (N - 1)) = 0.10 for N = 50; the bound 0.35 is 3.5 of those.
#[test]
fn predicted_standard_deviations_match_monte_carlo() {
    let clean = simulate_planar(&spec(0.0, 0.0, 10, 9)).unwrap();
    let sigma_px = 0.5;
    let options = RefineOptions {
        default_sigma_px: sigma_px,
        ..RefineOptions::default()
    };
    let draws = 50;
    let mut estimates: Vec<Vec<f64>> = Vec::new();
    let mut predicted = vec![0.0; OPENCV5.num_params()];
    for draw in 0..draws {
        let obs = with_noise(&clean, sigma_px, 1000 + draw);
        let calib = calibrate_planar(&obs, &clean.target, OPENCV5, &options).unwrap();
        // With the right a priori sigma the prediction is sigma0-free: (J^T P J)^-1.
        for (p, s) in predicted.iter_mut().zip(&calib.param_sigmas) {
            *p += s / calib.sigma0 / draws as f64;
        }
        estimates.push(calib.camera.params);
    }
    for (i, name) in OPENCV5.param_names().iter().enumerate() {
        let mean = estimates.iter().map(|e| e[i]).sum::<f64>() / draws as f64;
        let var = estimates.iter().map(|e| (e[i] - mean).powi(2)).sum::<f64>() / (draws - 1) as f64;
        let ratio = var.sqrt() / predicted[i];
        assert!(
            (ratio - 1.0).abs() < 0.35,
            "{name}: empirical/predicted = {ratio}"
        );
    }
}

#[test]
fn fixed_parameters_stay_put_and_have_no_sigma() {
    let sim = simulate_planar(&spec(0.3, 0.0, 10, 4)).unwrap();
    let options = RefineOptions {
        fixed: vec!["k3".into(), "p1".into(), "p2".into()],
        ..RefineOptions::default()
    };
    let calib = calibrate_planar(&sim.observations, &sim.target, OPENCV5, &options).unwrap();
    for name in ["k3", "p1", "p2"] {
        let i = OPENCV5
            .param_names()
            .iter()
            .position(|n| *n == name)
            .unwrap();
        assert_eq!(calib.camera.params[i], 0.0);
        assert_eq!(calib.param_sigmas[i], 0.0);
    }
}

#[test]
fn bad_requests_are_clear_errors() {
    let sim = simulate_planar(&spec(0.3, 0.0, 10, 4)).unwrap();
    let options = RefineOptions {
        fixed: vec!["k9".into()],
        ..RefineOptions::default()
    };
    let err = calibrate_planar(&sim.observations, &sim.target, OPENCV5, &options).unwrap_err();
    assert!(err.to_string().contains("k9"), "{err}");

    let mut two = sim.observations.clone();
    two.images.truncate(2);
    let err = calibrate_planar(&two, &sim.target, OPENCV5, &RefineOptions::default()).unwrap_err();
    assert!(matches!(err, CalibError::TooFewImages { .. }), "{err}");

    let mut bent = sim.target.clone();
    bent.points[3].xyz[2] = 5.0;
    let err =
        calibrate_planar(&sim.observations, &bent, OPENCV5, &RefineOptions::default()).unwrap_err();
    assert!(matches!(err, CalibError::InvalidInput(_)), "{err}");

    let mut empty = sim.observations.clone();
    for image in &mut empty.images {
        image.points.clear();
    }
    let err =
        calibrate_planar(&empty, &sim.target, OPENCV5, &RefineOptions::default()).unwrap_err();
    assert!(matches!(err, CalibError::TooFewImages { .. }), "{err}");

    // a splined model needs an adjustment these calibrations do not have: a typed refusal
    let splined = LensModel::from_name("splined-stereographic-o3-16x12-fov150").unwrap();
    let err = calibrate_planar(
        &sim.observations,
        &sim.target,
        splined,
        &RefineOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, CalibError::UnsupportedModel { .. }) && err.to_string().contains("fit"),
        "{err}"
    );
    let psc = collinear_calib::PscOptions {
        candidates: vec![OPENCV5, splined],
        ..collinear_calib::PscOptions::default()
    };
    let err = collinear_calib::calibrate_psc(&sim.observations, &sim.target, &psc).unwrap_err();
    assert!(matches!(err, CalibError::UnsupportedModel { .. }), "{err}");
}

/// A fisheye (about 190 degrees across the diagonal) from nothing but the image size: the
/// focal search starts it, refinement brings every parameter within 4 predicted sigmas.
#[test]
fn fisheye_calibrates_from_nothing_but_the_image_size() {
    let size = ImageSize {
        width: 1024,
        height: 768,
    };
    let truth = Camera::new(
        LensModel::KB4,
        vec![318.0, 317.4, 524.8, 376.6, 0.02, -0.01, 0.003, -0.0005],
        size,
    )
    .unwrap();
    let spec = PlanarSpec {
        camera: truth.clone(),
        ..spec(0.3, 0.0, 16, 13)
    };
    let sim = simulate_planar(&spec).unwrap();
    let init = initialise_planar(&sim.observations, &sim.target, 0, LensModel::KB4).unwrap();
    assert!(
        (init.camera.params[0] / 318.0 - 1.0).abs() < 0.1,
        "start {}",
        init.camera.params[0]
    );
    let calib = calibrate_planar(
        &sim.observations,
        &sim.target,
        LensModel::KB4,
        &RefineOptions::default(),
    )
    .unwrap();
    for (i, name) in LensModel::KB4.param_names().iter().enumerate() {
        let err = calib.camera.params[i] - truth.params[i];
        assert!(
            err.abs() < 4.0 * calib.param_sigmas[i],
            "{name}: error {err}, sigma {}",
            calib.param_sigmas[i]
        );
    }
}
