//! psc's board-warp test: a sagging board (mrcal's parabolic warp, 1 mm at the centre) with and
//! without 2% gross errors against the same seed's flat capture, and flat boards, where the warp
//! must not be kept and the result must be the flat-board result.

mod common;

use std::collections::HashSet;

use collinear_calib::{
    analyse_psc, calibrate_psc, chi_square_quantile, projection_difference, AnalysisOptions,
    PscCalibration, PscOptions,
};
use collinear_sim::{simulate_planar, BoardWarp, Simulation};

/// The standard capture (20 views of a 9 x 6 board, 0.3 px noise), warped by `sag` mm along
/// each axis, with `outliers` gross errors. One seed: same poses and noise whatever the warp
/// and the gross errors (those have their own random stream).
fn capture(sag: f64, outliers: f64, seed: u64) -> Simulation {
    let mut spec = common::capture_spec(common::true_camera(), 0.3, outliers, 20, seed);
    spec.warp = BoardWarp {
        x_sag: sag,
        y_sag: sag,
    };
    simulate_planar(&spec).unwrap()
}

fn options() -> PscOptions {
    PscOptions {
        sigma_px: Some(0.3),
        ..PscOptions::default()
    }
}

fn difference_to_truth(psc: &PscCalibration) -> f64 {
    projection_difference(
        &common::true_camera(),
        &psc.calibration.camera,
        16,
        12,
        true,
    )
    .unwrap()
    .rms_px
}

/// 1 mm of sag (0.5 mm per axis), alone and with 2% gross errors (5 to 30 px): the warp is
/// kept, estimated within 4 of its sigmas of the truth (a 2-D Gaussian leaves a component
/// beyond 4 sigma with probability 6e-5), every gross error is rejected, and the projection
/// difference to the truth stays within 1.5x of the flat captures' of the same seeds (issue 4),
/// pooled (rms) over 4 seeds. Why pooled: the two extra unknowns raise the predicted projection
/// uncertainty by 1.13-1.17x on these captures (calib_json's `predicted_uncertainty_px`, flat vs
/// sagging board), i.e. they add an error of ~0.5x the flat one that is independent of it, and
/// a single draw's rms is dominated by one error mode (the focal length), so one seed's ratio
/// scatters far beyond 1.5x (3.0x on the bench's seed 2, for mrcal too) while the pooled ratio
/// estimates the expected 1.15x.
#[test]
fn a_sagging_board_is_detected_and_costs_little() {
    // (sum of squared flat differences, sum of squared warped ones) per outlier level.
    let mut pooled = [(0.0, 0.0); 2];
    for seed in [1, 2, 3, 4] {
        let flat_sim = capture(0.0, 0.0, seed);
        let flat = calibrate_psc(&flat_sim.observations, &flat_sim.target, &options()).unwrap();
        let flat_diff = difference_to_truth(&flat);
        for (level, outliers) in [0.0, 0.02].into_iter().enumerate() {
            let sim = capture(0.5, outliers, seed);
            let psc = calibrate_psc(&sim.observations, &sim.target, &options()).unwrap();
            let test = psc.board_warp_test.as_ref().unwrap();
            assert!(test.kept, "{}", psc.chosen_reason);
            assert!(psc.chosen_reason.contains("Board warp: estimated"));
            let estimate = psc.calibration.board_warp.unwrap();
            for (value, sigma) in [estimate.warp.x_sag, estimate.warp.y_sag]
                .into_iter()
                .zip(estimate.sigmas)
            {
                assert!(
                    (value - 0.5).abs() < 4.0 * sigma,
                    "seed {seed}: sag {value} +- {sigma} mm, truth 0.5"
                );
            }
            let truth: HashSet<(String, u32)> = sim
                .truth
                .outliers
                .iter()
                .map(|o| (o.image.clone(), o.id))
                .collect();
            let rejected: HashSet<(String, u32)> = psc
                .rejected
                .iter()
                .map(|r| (r.image.clone(), r.id))
                .collect();
            assert_eq!(truth.len(), truth.intersection(&rejected).count());
            // As on a flat board (tests/psc.rs): alpha = 0.001 familywise per round, so at most
            // one good point lost; a sag the cleaning did not model would cost dozens.
            assert!(
                rejected.len() <= truth.len() + 1,
                "{} rejected",
                rejected.len()
            );
            let diff = difference_to_truth(&psc);
            eprintln!(
                "seed {seed}, {:.0}% outliers: warp x {:.3} +- {:.3}, y {:.3} +- {:.3} mm, T = {:.0}; {} rejected of {} simulated; projection difference {diff:.3} px vs flat {flat_diff:.3} px ({:.2}x); sigma0 {:.3}",
                100.0 * outliers,
                estimate.warp.x_sag,
                estimate.sigmas[0],
                estimate.warp.y_sag,
                estimate.sigmas[1],
                test.test_value,
                rejected.len(),
                truth.len(),
                diff / flat_diff,
                psc.calibration.sigma0,
            );
            pooled[level].0 += flat_diff * flat_diff;
            pooled[level].1 += diff * diff;
            // The sag is modelled, so nothing is left in the residuals: sigma0 near 1
            // (redundancy ~2000: its standard deviation is 0.016).
            assert!((psc.calibration.sigma0 - 1.0).abs() < 0.06);
        }
    }
    for (level, (flat, warped)) in pooled.into_iter().enumerate() {
        let ratio = (warped / flat).sqrt();
        eprintln!("outlier level {level}: pooled ratio {ratio:.2}");
        assert!(
            ratio < 1.5,
            "pooled projection difference {ratio:.2}x the flat board's"
        );
    }
}

/// The analysis of a warped result re-estimates the warp in its Monte Carlo and
/// cross-validation refits and reports the decision in the model-choice text and a warning.
#[test]
fn the_analysis_of_a_warped_board_reports_the_warp() {
    let sim = capture(0.5, 0.0, 3);
    let psc = calibrate_psc(&sim.observations, &sim.target, &options()).unwrap();
    let result = analyse_psc(
        &sim.observations,
        &sim.target,
        &psc,
        &AnalysisOptions::default(),
    )
    .unwrap();
    assert!(result.model_choice.contains("Board warp: estimated"));
    assert!(result.warnings.iter().any(|w| w.code == "board-warp"));
    // The result file's section: the test, the decision and the calibration's estimate, which
    // reads back from JSON.
    let record = result.board_warp.as_ref().unwrap();
    assert!(record.kept && record.test_value > record.critical_value);
    let estimate = record.estimate.as_ref().unwrap();
    let sag = psc.calibration.board_warp.unwrap();
    assert_eq!(estimate.x_sag, sag.warp.x_sag);
    assert!(
        (estimate.x_sag - 0.5).abs() < 4.0 * estimate.sigmas[0],
        "{estimate:?}"
    );
    assert!(record.halves.is_some());
    let text = serde_json::to_string(&result).unwrap();
    let back: collinear_io::CalibrationResult = serde_json::from_str(&text).unwrap();
    assert_eq!(back.board_warp, result.board_warp);
    // With the warp modelled the a posteriori sigma0 agrees with the 0.3 px a priori.
    assert!(result.sigma0_test.as_ref().unwrap().passed);
    // Residuals of the warped board: 0.3 px noise, not the ~1 px of the sag.
    assert!(result.rms_px < 0.3 * 2f64.sqrt() * 1.1, "{}", result.rms_px);
}

/// Flat boards: the warp's Wald statistic is chi-square(2), so over 12 captures its sum is
/// chi-square(24) (checked at the 0.1% two-sided level: this checks the warp's sigmas, on which
/// the false-alarm rate rests); the warp is kept with probability alpha = 0.001 per capture (the
/// familywise level of psc); and where it is not kept the result is exactly that of psc without
/// the warp test. The true model as the only candidate keeps the 24 calibrations fast.
#[test]
fn a_flat_board_keeps_no_warp_and_the_result_is_unchanged() {
    let one_model = PscOptions {
        candidates: vec![common::OPENCV5],
        ..options()
    };
    let no_warp = PscOptions {
        board_warp: false,
        ..one_model.clone()
    };
    let mut sum = 0.0;
    let seeds = 101u64..113;
    let num_seeds = seeds.end - seeds.start;
    for seed in seeds {
        let sim = capture(0.0, 0.02, seed);
        let psc = calibrate_psc(&sim.observations, &sim.target, &one_model).unwrap();
        let test = psc.board_warp_test.as_ref().unwrap();
        assert!(!test.kept, "seed {seed}: {}", psc.chosen_reason);
        assert!(psc.calibration.board_warp.is_none());
        assert!(psc.chosen_reason.contains("not significant"));
        sum += test.test_value;
        let before = calibrate_psc(&sim.observations, &sim.target, &no_warp).unwrap();
        assert!(before.board_warp_test.is_none());
        assert_eq!(
            psc.calibration.camera.params,
            before.calibration.camera.params
        );
        assert_eq!(psc.rejected, before.rejected);
        assert_eq!(psc.calibration.sigma0, before.calibration.sigma0);
    }
    let dof = 2.0 * num_seeds as f64;
    let (low, high) = (
        chi_square_quantile(0.0005, dof).unwrap(),
        chi_square_quantile(0.9995, dof).unwrap(),
    );
    eprintln!("sum of T over {num_seeds} flat captures: {sum:.1} (chi-square({dof}) 99.9% interval {low:.1}..{high:.1})");
    assert!(sum > low && sum < high, "{sum} not in {low}..{high}");
}

/// OpenCV's real left sample (13 views of a 9 x 6 board, square 1.0): the sag test is
/// significant (the printed board is bent by a few thousandths of a square), but the sag moves
/// the corners by less than their noise, so psc does not estimate it and the result is the
/// flat-board result. Estimating it made the two halves of these images disagree 1.5x more
/// (0.153 -> 0.234 px; 0.384 -> 1.151 px on the right set). Skipped without the shared data.
#[test]
fn a_real_board_bent_below_the_noise_is_not_estimated() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/opencv_chessboard_stereo");
    if !dir.is_dir() {
        eprintln!("skipped: {} not found", dir.display());
        return;
    }
    let geometry = collinear_io::TargetGeometry::Chessboard {
        cols: 9,
        rows: 6,
        square: 1.0,
    };
    let target = collinear_sim::board_target(&geometry, "squares").unwrap();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("left") && n.ends_with(".jpg"))
        .collect();
    names.sort();
    let mut observations = collinear_io::ObservationSet {
        cameras: vec![collinear_io::CameraInfo {
            name: "left".into(),
            image_size: collinear_camera::ImageSize {
                width: 640,
                height: 480,
            },
        }],
        images: Vec::new(),
    };
    for name in &names {
        let image = collinear_detect::load_gray(dir.join(name)).unwrap();
        let corners = collinear_detect::detect_chessboard(
            &image,
            9,
            6,
            &collinear_detect::ChessboardOptions::default(),
        )
        .unwrap()
        .expect("OpenCV's sample boards are all found")
        .corners;
        observations
            .images
            .push(collinear_detect::image_observations(
                name, 0, &corners, None,
            ));
    }
    let psc = calibrate_psc(&observations, &target, &PscOptions::default()).unwrap();
    let test = psc.board_warp_test.as_ref().expect("the warp was tested");
    assert!(test.test_value > test.critical_value, "{test:?}");
    assert!(test.below_noise() && !test.kept, "{test:?}");
    assert!(
        test.effect_sigmas < 1.0 && test.effect_sigmas > 0.2,
        "{}",
        test.effect_sigmas
    );
    assert!(psc.calibration.board_warp.is_none());
    let flat = calibrate_psc(
        &observations,
        &target,
        &PscOptions {
            board_warp: false,
            ..PscOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        psc.calibration.camera.params,
        flat.calibration.camera.params
    );
}
