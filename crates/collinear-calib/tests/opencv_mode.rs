//! The OpenCV-compatible mode on simulated captures: each flag's effect, OpenCV's statistics by
//! their definitions, and the predicted deviations against a Monte Carlo over noise draws.

mod common;
use common::{true_camera, with_noise, OPENCV5};

use collinear_calib::{
    calibrate_opencv, calibrate_planar, CalibError, OpenCvCalibration, OpenCvFlags, RefineOptions,
    OPENCV_INTRINSIC_NAMES,
};
use collinear_camera::Camera;
use collinear_sim::Simulation;
use nalgebra::Vector3;

fn simulate(noise_px: f64, num_images: usize, seed: u64) -> Simulation {
    common::simulate_capture(true_camera(), noise_px, 0.0, num_images, seed)
}

fn flags(text: &str) -> OpenCvFlags {
    OpenCvFlags::parse(text).unwrap()
}

fn param(result: &OpenCvCalibration, name: &str) -> f64 {
    let camera = &result.calibration.camera;
    let i = camera
        .model
        .param_names()
        .iter()
        .position(|n| *n == name)
        .unwrap();
    camera.params[i]
}

fn std_dev(result: &OpenCvCalibration, name: &str) -> f64 {
    let i = OPENCV_INTRINSIC_NAMES
        .iter()
        .position(|n| *n == name)
        .unwrap();
    result.std_deviations_intrinsics[i]
}

#[test]
fn flag_names_parse_and_unknown_names_are_errors() {
    let f = flags("FIX_ASPECT_RATIO|ZERO_TANGENT_DIST");
    assert!(f.fix_aspect_ratio && f.zero_tangent_dist && !f.fix_principal_point);
    assert_eq!(f.bits(), 0x2 | 0x8);
    let f = flags("calib_fix_principal_point + CALIB_FIX_K3, RATIONAL_MODEL");
    assert!(f.fix_principal_point && f.fix_k == [false, false, true, false, false, false]);
    assert!(f.rational_model);
    assert_eq!(flags("0"), OpenCvFlags::default());
    assert_eq!(flags(""), OpenCvFlags::default());
    // OpenCV's numeric mask: FIX_ASPECT_RATIO (2) | FIX_K4 (0x800).
    assert_eq!(flags("2050"), flags("FIX_ASPECT_RATIO|FIX_K4"));
    assert_eq!(flags("0x4000"), flags("RATIONAL_MODEL"));
    for text in ["FIX_ASPECT_RATIO|FIX_BOGUS", "FIX_K7"] {
        let err = OpenCvFlags::parse(text).unwrap_err();
        let bad = text.rsplit('|').next().unwrap();
        assert!(
            matches!(err, CalibError::InvalidInput(_)) && err.to_string().contains(bad),
            "{err}"
        );
    }
    let err = OpenCvFlags::parse("SAME_FOCAL_LENGTH").unwrap_err();
    assert!(err.to_string().contains("stereoCalibrate"), "{err}");
    assert!(OpenCvFlags::from_bits(0x0040_0000).is_err());
}

/// Flags 0: the optimum is that of the plain unweighted least squares (collinear's planar
/// calibration with 1 px sigmas reaches the same point), and rms, per-view errors and standard
/// deviations are what OpenCV's definitions give when recomputed from the result.
#[test]
fn default_flags_reproduce_opencv_definitions() {
    let sim = simulate(0.3, 12, 5);
    let result = calibrate_opencv(&sim.observations, &sim.target, &flags("0"), None).unwrap();
    let calib = &result.calibration;
    assert_eq!(calib.camera.model, OPENCV5);

    let mut total = (0usize, 0.0f64);
    for (i, image) in sim.observations.images.iter().enumerate() {
        let pose = calib.cam_from_target[i].unwrap();
        let mut view = (0usize, 0.0f64);
        for p in &image.points {
            let xyz = Vector3::from(sim.target.point(p.id).unwrap().xyz);
            let px = calib.camera.project(&pose.apply(&xyz)).unwrap();
            view.0 += 1;
            view.1 += (px.x - p.u).powi(2) + (px.y - p.v).powi(2);
        }
        let expected = (view.1 / view.0 as f64).sqrt();
        assert!((result.per_view_errors[i] / expected - 1.0).abs() < 1e-12);
        total.0 += view.0;
        total.1 += view.1;
    }
    assert_eq!(result.num_points, total.0);
    assert!((result.rms / (total.1 / total.0 as f64).sqrt() - 1.0).abs() < 1e-12);
    assert!((result.sum_squared_px / total.1 - 1.0).abs() < 1e-12);
    // OpenCV's cost is the plain sum of squares, twice collinear's 0.5 |r|^2 at unit weights.
    assert!((result.sum_squared_px / (2.0 * calib.final_cost) - 1.0).abs() < 1e-9);
    assert_eq!(result.num_free_params, 9 + 6 * 12);

    // OpenCV >= 4.7: s^2 = sum |d|^2 / (2N - n), i.e. the Gauss-Markov deviations.
    let names = OPENCV5.param_names();
    for (i, name) in names.iter().enumerate() {
        let s = std_dev(&result, name);
        assert!(
            s > 0.0 && (s / calib.param_sigmas[i] - 1.0).abs() < 1e-9,
            "{name}"
        );
        let err = calib.camera.params[i] - true_camera().params[i];
        assert!(err.abs() < 4.0 * s, "{name}: error {err}, std {s}");
    }
    for name in &OPENCV_INTRINSIC_NAMES[9..] {
        assert_eq!(std_dev(&result, name), 0.0, "{name}");
    }
    let extrinsic = result.std_deviations_extrinsics[0].unwrap();
    assert!(extrinsic.iter().all(|s| *s > 0.0));

    let planar = calibrate_planar(
        &sim.observations,
        &sim.target,
        OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    for (i, name) in names.iter().enumerate() {
        let diff = planar.camera.params[i] - calib.camera.params[i];
        assert!(diff.abs() < 1e-4 * calib.param_sigmas[i], "{name}: {diff}");
    }
}

#[test]
fn fix_aspect_ratio_ties_fx_to_fy() {
    let sim = simulate(0.3, 10, 4);
    let free = calibrate_opencv(&sim.observations, &sim.target, &flags("0"), None).unwrap();
    let tied = calibrate_opencv(
        &sim.observations,
        &sim.target,
        &flags("FIX_ASPECT_RATIO"),
        None,
    )
    .unwrap();
    // No initial camera: OpenCV's cameraMatrix is the identity, so fx = 1 * fy.
    assert_eq!(tied.aspect_ratio, Some(1.0));
    assert_eq!(param(&tied, "fx"), param(&tied, "fy"));
    assert!(param(&tied, "fy") != param(&free, "fy"));
    assert!(tied.rms >= free.rms);
    assert_eq!(tied.num_free_params, free.num_free_params - 1);

    // The ratio of a given camera, held exactly while fy moves away from its start.
    let aspect = 1.01;
    let mut start = true_camera();
    start.params[0] = aspect * 700.0;
    start.params[1] = 700.0;
    let tied = calibrate_opencv(
        &sim.observations,
        &sim.target,
        &flags("FIX_ASPECT_RATIO"),
        Some(start),
    )
    .unwrap();
    let (fx, fy) = (param(&tied, "fx"), param(&tied, "fy"));
    assert!((fx / fy / aspect - 1.0).abs() < 1e-15, "{fx} / {fy}");
    assert!((fy - 758.0).abs() > 1.0, "a wrong ratio biases fy: {fy}");
    assert_eq!(std_dev(&tied, "fx"), 0.0);
    let sigmas = &tied.calibration.param_sigmas;
    assert!(sigmas[1] > 0.0 && (sigmas[0] / (aspect * sigmas[1]) - 1.0).abs() < 1e-12);
    assert!((std_dev(&tied, "fy") / sigmas[1] - 1.0).abs() < 1e-9);
    assert!((tied.calibration.correlations[(0, 1)] - 1.0).abs() < 1e-12);

    let mut wide = true_camera();
    wide.params[0] = 200.0 * wide.params[1];
    let err = calibrate_opencv(
        &sim.observations,
        &sim.target,
        &flags("FIX_ASPECT_RATIO"),
        Some(wide),
    )
    .unwrap_err();
    assert!(err.to_string().contains("aspect ratio"), "{err}");
}

#[test]
fn held_parameters_stay_put() {
    let sim = simulate(0.3, 10, 6);
    let run = |text: &str, initial: Option<Camera>| {
        calibrate_opencv(&sim.observations, &sim.target, &flags(text), initial).unwrap()
    };
    let held = |r: &OpenCvCalibration, name: &str, value: f64| {
        assert_eq!(param(r, name), value, "{name}");
        assert_eq!(std_dev(r, name), 0.0, "{name}");
    };

    let r = run("FIX_PRINCIPAL_POINT", None);
    held(&r, "cx", 639.5);
    held(&r, "cy", 479.5);
    assert!(std_dev(&r, "fx") > 0.0 && std_dev(&r, "k3") > 0.0);

    let r = run("ZERO_TANGENT_DIST", None);
    held(&r, "p1", 0.0);
    held(&r, "p2", 0.0);

    let r = run("FIX_K2|FIX_K3", None);
    held(&r, "k2", 0.0);
    held(&r, "k3", 0.0);
    assert!(param(&r, "k1") != 0.0 && std_dev(&r, "k1") > 0.0);

    let r = run("FIX_K1", None);
    held(&r, "k1", 0.0);

    // With a guess, held values are the guess's, except that ZERO_TANGENT_DIST zeroes p1, p2.
    let mut guess = true_camera();
    guess.params[2] = 650.0;
    guess.params[3] = 480.0;
    let r = run(
        "USE_INTRINSIC_GUESS|FIX_PRINCIPAL_POINT|FIX_K3|ZERO_TANGENT_DIST",
        Some(guess.clone()),
    );
    held(&r, "cx", 650.0);
    held(&r, "cy", 480.0);
    held(&r, "k3", -0.008);
    held(&r, "p1", 0.0);
    held(&r, "p2", 0.0);

    let r = run("USE_INTRINSIC_GUESS|FIX_FOCAL_LENGTH", Some(guess.clone()));
    held(&r, "fx", 760.0);
    held(&r, "fy", 758.0);

    // The guess as a start: the same optimum as from the closed form.
    let from_guess = run("USE_INTRINSIC_GUESS", Some(guess));
    let from_nothing = run("0", None);
    for name in OPENCV5.param_names() {
        let diff = param(&from_guess, name) - param(&from_nothing, name);
        assert!(diff.abs() < 1e-4 * std_dev(&from_nothing, name), "{name}");
    }

    let err = calibrate_opencv(
        &sim.observations,
        &sim.target,
        &flags("USE_INTRINSIC_GUESS"),
        None,
    )
    .unwrap_err();
    assert!(err.to_string().contains("USE_INTRINSIC_GUESS"), "{err}");
    let mut outside = true_camera();
    outside.params[2] = 1500.0;
    let err = calibrate_opencv(
        &sim.observations,
        &sim.target,
        &flags("USE_INTRINSIC_GUESS"),
        Some(outside),
    )
    .unwrap_err();
    assert!(err.to_string().contains("principal point"), "{err}");
}

/// RATIONAL / THIN_PRISM / TILTED add their groups; held groups have zero deviations.
#[test]
fn model_flags_add_their_coefficients() {
    let sim = simulate(0.3, 15, 8);
    let base = calibrate_opencv(&sim.observations, &sim.target, &flags("0"), None).unwrap();
    for (text, num_params, added) in [
        ("RATIONAL_MODEL", 12, &["k4", "k5", "k6"][..]),
        ("THIN_PRISM_MODEL", 13, &["s1", "s2", "s3", "s4"][..]),
        ("TILTED_MODEL", 11, &["tau_x", "tau_y"][..]),
    ] {
        let r = calibrate_opencv(&sim.observations, &sim.target, &flags(text), None).unwrap();
        assert_eq!(
            r.calibration.camera.model.num_params(),
            num_params,
            "{text}"
        );
        for name in added {
            assert!(std_dev(&r, name) > 0.0, "{text}: {name}");
        }
        // More parameters cannot fit worse (nested models, same optimum family).
        assert!(r.rms <= base.rms * (1.0 + 1e-9), "{text}");
    }
    let r = calibrate_opencv(
        &sim.observations,
        &sim.target,
        &flags("RATIONAL_MODEL|FIX_K5"),
        None,
    )
    .unwrap();
    assert_eq!(param(&r, "k5"), 0.0);
    assert_eq!(std_dev(&r, "k5"), 0.0);
    assert!(std_dev(&r, "k4") > 0.0);
}

/// Monte Carlo over noise draws on one capture, under the aspect tie: the spread of every
/// estimate (fx, which follows fy, included) matches the predicted deviation. With 50 draws the
/// sample standard deviation has relative standard error 1/sqrt(2 * 49) = 0.10; the bound 0.35
/// is 3.5 of those. The ratio is held at its true value (760/758) so the tie adds no bias.
#[test]
fn standard_deviations_match_monte_carlo() {
    let clean = simulate(0.0, 10, 9);
    let sigma_px = 0.5;
    let mut start = true_camera();
    start.params[0] = 760.0;
    start.params[1] = 758.0;
    let f = flags("FIX_ASPECT_RATIO");
    let draws = 50;
    let names = OPENCV5.param_names();
    let mut estimates: Vec<Vec<f64>> = Vec::new();
    let mut predicted = vec![0.0; names.len()];
    for draw in 0..draws {
        let obs = with_noise(&clean, sigma_px, 2000 + draw);
        let r = calibrate_opencv(&obs, &clean.target, &f, Some(start.clone())).unwrap();
        // The deviations scale with the estimated noise; normalise to the true one.
        let scale = sigma_px / r.calibration.sigma0;
        for (i, p) in predicted.iter_mut().enumerate() {
            let s = if i == 0 {
                r.calibration.param_sigmas[0]
            } else {
                std_dev(&r, names[i])
            };
            *p += s * scale / draws as f64;
        }
        estimates.push(r.calibration.camera.params.clone());
    }
    for (i, name) in names.iter().enumerate() {
        let mean = estimates.iter().map(|e| e[i]).sum::<f64>() / draws as f64;
        let var = estimates.iter().map(|e| (e[i] - mean).powi(2)).sum::<f64>() / (draws - 1) as f64;
        let ratio = var.sqrt() / predicted[i];
        eprintln!(
            "{name}: empirical {:.4e} / predicted {:.4e} = {ratio:.3}",
            var.sqrt(),
            predicted[i]
        );
        assert!(
            (ratio - 1.0).abs() < 0.35,
            "{name}: empirical/predicted = {ratio}"
        );
    }
}
