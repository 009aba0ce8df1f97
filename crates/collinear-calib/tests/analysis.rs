//! The analysis of a calibration (result file sections) on simulated captures with known truth.

mod common;

use collinear_calib::{
    analyse_calibration, analyse_psc, calibrate_planar, calibrate_psc, calibration_uncertainty,
    projection_difference, refine_calibration, AnalysisOptions, PscOptions, RefineOptions,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_sim::{simulate_planar, PlanarSpec, Simulation};

fn brown(radial: u8, decentering: bool) -> LensModel {
    LensModel::Brown {
        radial,
        decentering,
        affinity: false,
    }
}

/// Brown K1 K2 truth (c 760 px, 1280 x 960).
fn brown_truth() -> Camera {
    Camera::new(
        brown(2, false),
        vec![760.0, 652.0, 471.0, -0.2, 0.06],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap()
}

fn spec(truth: Camera, num_images: usize, seed: u64) -> PlanarSpec {
    common::capture_spec(truth, 0.3, 0.0, num_images, seed)
}

fn simulate(truth: Camera, num_images: usize, seed: u64) -> Simulation {
    common::simulate_capture(truth, 0.3, 0.0, num_images, seed)
}

/// Predicted projection uncertainty against the spread of N = 50 recalibrations of the same
/// capture with fresh 0.3 px noise (the "within ~20%"). The empirical mean square over
/// the grid and the draws has a relative standard deviation of sqrt(2 / (N nu)), nu the
/// effective number of error modes of the map (`ProjectionUncertaintyMap::effective_dof`,
/// ~1.3 here: the focal length dominates), so the empirical rms scatters by
/// 0.5 sqrt(2 / (N nu)) ~ 9%: the 20% tolerance is about 2.2 of its standard deviations (the
/// seeds are fixed; measured agreement 5% and 1%). A wrong covariance (e.g. without the sigma0
/// scaling, a factor 3.3 here) fails it by far.
#[test]
fn projection_uncertainty_matches_monte_carlo() {
    let truth = common::true_camera();
    let mut exact = spec(truth.clone(), 20, 11);
    exact.noise.sigma_px = 0.0;
    let sim = simulate_planar(&exact).unwrap();
    let first = common::with_noise(&sim, 0.3, 1000);
    let cal0 = calibrate_planar(
        &first,
        &sim.target,
        common::OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    let predicted = calibration_uncertainty(&cal0, 16, 12).unwrap();
    let draws = 50;
    let (mut sum_sq, mut sum_sq_frame, mut count) = (0.0, 0.0, 0usize);
    for seed in 0..draws {
        let obs = common::with_noise(&sim, 0.3, seed);
        let cal = refine_calibration(
            &obs,
            &sim.target,
            cal0.camera.clone(),
            &cal0.cam_from_target,
            &RefineOptions::default(),
        )
        .unwrap();
        let d = projection_difference(&truth, &cal.camera, 16, 12, true).unwrap();
        let f = projection_difference(&truth, &cal.camera, 16, 12, false).unwrap();
        sum_sq += d.differences_px.iter().map(|x| x * x).sum::<f64>();
        sum_sq_frame += f.differences_px.iter().map(|x| x * x).sum::<f64>();
        count += d.differences_px.len();
    }
    // |d|^2 has both coordinates: the per-coordinate rms is sqrt(mean |d|^2 / 2).
    let empirical = (sum_sq / count as f64 / 2.0).sqrt();
    let empirical_frame = (sum_sq_frame / count as f64 / 2.0).sqrt();
    let nu = predicted.effective_dof;
    let rel_sd_rms = 0.5 * (2.0 / (draws as f64 * nu)).sqrt();
    eprintln!(
        "predicted {:.4} px (camera frame {:.4}), Monte Carlo {empirical:.4} px (camera frame {empirical_frame:.4}), nu {nu:.2}, rms relative sd {rel_sd_rms:.3}",
        predicted.rms_px, predicted.camera_frame_rms_px
    );
    assert!(rel_sd_rms < 0.1, "too few draws for a 20% check");
    assert!(
        (empirical / predicted.rms_px - 1.0).abs() < 0.2,
        "Monte Carlo {empirical} vs predicted {}",
        predicted.rms_px
    );
    assert!(
        (empirical_frame / predicted.camera_frame_rms_px - 1.0).abs() < 0.2,
        "camera frame: Monte Carlo {empirical_frame} vs predicted {}",
        predicted.camera_frame_rms_px
    );
    // The rotation removes something real: the naive figure is visibly larger.
    assert!(predicted.camera_frame_rms_px > 1.2 * predicted.rms_px);
}

/// (measured^2, predicted^2, effective dof) of the cross-validation of a `model` calibration.
fn cross_validation_stats(sim: &Simulation, model: LensModel) -> (f64, f64, f64) {
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        model,
        &RefineOptions::default(),
    )
    .unwrap();
    let result = analyse_calibration(
        &sim.observations,
        &sim.target,
        &cal,
        "joint",
        &AnalysisOptions::default(),
    )
    .unwrap();
    let cv = result.cross_validation.unwrap();
    assert_eq!(
        cv.halves[0].len() + cv.halves[1].len(),
        sim.observations.images.len()
    );
    assert!(cv.halves[0].iter().all(|n| !cv.halves[1].contains(n)));
    (
        cv.rms_px.powi(2),
        cv.predicted_rms_px.unwrap().powi(2),
        cv.effective_dof.unwrap(),
    )
}

/// Cross-validation on 10 captures (16 images, halves of 8): the measured mean square
/// difference of each is a weighted sum of chi-square(1) terms with expectation predicted^2 and
/// variance ~2 predicted^4 / nu (Satterthwaite), so the sum S over captures lies within 3.5
/// standard deviations of its expectation. A K1-only model of the K1 K2 lens makes the halves
/// disagree by far more than their uncertainties say (the sum is many standard deviations off).
#[test]
fn cross_validation_agrees_with_prediction_and_flags_a_wrong_model() {
    let (mut s, mut e, mut var) = (0.0, 0.0, 0.0);
    let (mut s_wrong, mut e_wrong, mut var_wrong) = (0.0, 0.0, 0.0);
    for seed in 0..10 {
        let sim = simulate(brown_truth(), 16, 200 + seed);
        let (m, p, nu) = cross_validation_stats(&sim, brown(2, false));
        s += m;
        e += p;
        var += 2.0 * p * p / nu;
        let (m, p, nu) = cross_validation_stats(&sim, brown(1, false));
        s_wrong += m;
        e_wrong += p;
        var_wrong += 2.0 * p * p / nu;
    }
    let z = (s - e) / var.sqrt();
    let z_wrong = (s_wrong - e_wrong) / var_wrong.sqrt();
    eprintln!(
        "right model: measured rms^2 sum {s:.4} vs predicted {e:.4} (z = {z:.2}); K1 only: {s_wrong:.4} vs {e_wrong:.4} (z = {z_wrong:.1})"
    );
    assert!(z.abs() < 3.5, "z = {z}");
    assert!(z_wrong > 10.0 && s_wrong > 4.0 * s, "z = {z_wrong}");
}

/// Warning codes of an analysis.
fn codes(result: &collinear_io::CalibrationResult) -> Vec<String> {
    result.warnings.iter().map(|w| w.code.clone()).collect()
}

fn print_warnings(result: &collinear_io::CalibrationResult) {
    for w in &result.warnings {
        eprintln!("warning {}: {} -> {}", w.code, w.message, w.remedy);
    }
}

fn psc_options(sigma_px: Option<f64>) -> PscOptions {
    PscOptions {
        sigma_px,
        ..PscOptions::default()
    }
}

/// A good capture (20 images over the whole sensor, tilted and rolled, the right a priori
/// sigma) gets no warning, and every section of the result is filled with consistent numbers.
#[test]
fn a_good_capture_triggers_no_warning_and_fills_every_section() {
    let sim = simulate(brown_truth(), 20, 5);
    let psc = calibrate_psc(&sim.observations, &sim.target, &psc_options(Some(0.3))).unwrap();
    let r = analyse_psc(
        &sim.observations,
        &sim.target,
        &psc,
        &AnalysisOptions::default(),
    )
    .unwrap();
    print_warnings(&r);
    assert!(r.warnings.is_empty());
    assert_eq!(r.mode, "psc");
    assert_eq!(r.camera.model, "brown-k2");
    let test = r.sigma0_test.as_ref().unwrap();
    assert!(test.passed && test.lower < r.sigma0 && r.sigma0 < test.upper);
    assert_eq!(test.dof, r.redundancy);
    // Residuals: every used observation, and their rms is the result's.
    let residuals: Vec<[f64; 2]> = r
        .images
        .iter()
        .flat_map(|i| i.residuals.iter().map(|p| p.residual_px))
        .collect();
    assert_eq!(residuals.len(), psc.num_observations);
    let rms = (residuals
        .iter()
        .map(|d| d[0] * d[0] + d[1] * d[1])
        .sum::<f64>()
        / residuals.len() as f64)
        .sqrt();
    assert!((rms - r.rms_px).abs() < 1e-9 * r.rms_px);
    // Correlations: the free intrinsics, unit diagonal, symmetric.
    let corr = r.correlations.as_ref().unwrap();
    assert_eq!(corr.names, brown(2, false).param_names());
    for i in 0..corr.names.len() {
        assert!((corr.get(i, i) - 1.0).abs() < 1e-12);
        for j in 0..corr.names.len() {
            assert!((corr.get(i, j) - corr.get(j, i)).abs() < 1e-12);
        }
    }
    assert_eq!(r.models_tried.len(), psc.model_table.len());
    assert_eq!(r.models_tried.iter().filter(|m| m.chosen).count(), 1);
    // Every adjusted trial has its radial bins (the shear is held on this capture, so
    // brown-k2-p-b and brown-k3-p-b are opencv4 and opencv5 and not adjusted again). The
    // corners reach beyond 45 degrees off the axis, so the fisheye candidates are adjusted
    // too; none may be chosen over the true perspective model.
    assert!(r
        .models_tried
        .iter()
        .all(|m| m.sigma0.is_none() || !m.radial_bins.is_empty()));
    let fisheye: Vec<_> = psc
        .model_table
        .iter()
        .filter(|t| !t.model.is_perspective())
        .collect();
    assert!(
        fisheye.len() >= 4,
        "the default candidates include the fisheye families"
    );
    assert!(fisheye.iter().all(|t| t.sigma0.is_some() && !t.acceptable));
    assert_eq!(
        r.models_tried.iter().filter(|m| m.sigma0.is_none()).count(),
        2
    );
    assert!(!r.model_choice.is_empty());
    let pu = r.projection_uncertainty.as_ref().unwrap();
    assert_eq!(pu.grid.values.len(), 16 * 12);
    assert!(pu.rms_px > 0.0 && pu.max_px >= pu.rms_px && pu.monte_carlo_rms_px.is_none());
    let d = r.diagnostics.as_ref().unwrap();
    assert_eq!(d.tilt_deg.len(), 20);
    assert!(d.coverage_fraction > 0.9);
    let total: f64 = d.coverage.values.iter().flatten().sum();
    assert_eq!(total as usize, psc.num_observations);
    let cv = r.cross_validation.as_ref().unwrap();
    assert_eq!(cv.consistent, Some(true));
    // The file round-trips.
    let json = serde_json::to_string(&r).unwrap();
    let back: collinear_io::CalibrationResult = serde_json::from_str(&json).unwrap();
    assert_eq!(back.warnings.len(), 0);
    assert_eq!(back.models_tried.len(), r.models_tried.len());
}

/// A stated 1 px a priori sigma on 0.3 px noise fails the sigma0 test (sigma0 ~0.3, far below
/// its interval) and the warning gives the measured level; with no stated sigma there is no
/// test and no warning (the 1 px default of the weights is a placeholder, not a claim).
#[test]
fn a_wrong_a_priori_sigma_fails_the_sigma0_test() {
    let sim = simulate(brown_truth(), 20, 5);
    let unstated = calibrate_psc(&sim.observations, &sim.target, &psc_options(None)).unwrap();
    let r = analyse_psc(
        &sim.observations,
        &sim.target,
        &unstated,
        &AnalysisOptions::default(),
    )
    .unwrap();
    assert!(r.sigma0_test.is_none());
    assert!(codes(&r).is_empty(), "{:?}", codes(&r));

    let psc = calibrate_psc(&sim.observations, &sim.target, &psc_options(Some(1.0))).unwrap();
    let r = analyse_psc(
        &sim.observations,
        &sim.target,
        &psc,
        &AnalysisOptions::default(),
    )
    .unwrap();
    print_warnings(&r);
    let test = r.sigma0_test.as_ref().unwrap();
    assert!(!test.passed && r.sigma0 < test.lower);
    assert!((r.sigma0 - 0.3).abs() < 0.03);
    assert_eq!(codes(&r), vec!["sigma0-test"]);
    assert!(
        r.warnings[0].remedy.contains("0.30"),
        "{}",
        r.warnings[0].remedy
    );
}

/// No image puts the target into the top-left corner: the warning names that corner and no
/// other.
#[test]
fn an_empty_corner_is_named() {
    let mut sim = simulate(brown_truth(), 24, 6);
    let in_corner = |u: f64, v: f64| u < 0.2 * 1280.0 && v < 0.2 * 960.0;
    sim.observations
        .images
        .retain(|i| !i.points.iter().any(|p| in_corner(p.u, p.v)));
    assert!(sim.observations.images.len() >= 15);
    let psc = calibrate_psc(&sim.observations, &sim.target, &psc_options(Some(0.3))).unwrap();
    let r = analyse_psc(
        &sim.observations,
        &sim.target,
        &psc,
        &AnalysisOptions::default(),
    )
    .unwrap();
    print_warnings(&r);
    let corner: Vec<_> = r
        .warnings
        .iter()
        .filter(|w| w.code == "coverage-corner")
        .collect();
    assert_eq!(corner.len(), 1);
    assert!(corner[0].remedy.contains("top-left corner"));
}

/// Too few images for the model: a warning, and cross-validation is skipped with a reason.
#[test]
fn too_few_images_for_the_model_warn() {
    let sim = simulate(brown_truth(), 4, 7);
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        brown(2, false),
        &RefineOptions {
            default_sigma_px: 0.3,
            ..RefineOptions::default()
        },
    )
    .unwrap();
    let options = AnalysisOptions {
        sigma_px: Some(0.3),
        ..AnalysisOptions::default()
    };
    let r = analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options).unwrap();
    print_warnings(&r);
    let c = codes(&r);
    assert!(c.contains(&"few-images".to_string()));
    assert!(c.contains(&"cross-validation-skipped".to_string()));
    assert!(r.cross_validation.is_none());
}

/// Terms the lens does not have (K3, P1 P2 of a K1 K2 lens, fitted freely) are smaller than
/// their sigmas, and K2-K3 cannot be separated: both warnings.
#[test]
fn undetermined_parameters_warn() {
    let sim = simulate(brown_truth(), 12, 8);
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: true,
        },
        &RefineOptions {
            default_sigma_px: 0.3,
            ..RefineOptions::default()
        },
    )
    .unwrap();
    let options = AnalysisOptions {
        sigma_px: Some(0.3),
        ..AnalysisOptions::default()
    };
    let r = analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options).unwrap();
    print_warnings(&r);
    let c = codes(&r);
    assert!(c.contains(&"undetermined-parameter".to_string()));
    assert!(c.contains(&"high-correlation".to_string()));
}

/// All boards parallel to the sensor (tilt <= 2 degrees, different places and distances): the
/// focal length trades against the distance, and the warning says so.
#[test]
fn parallel_views_warn_about_the_focal_length() {
    use collinear_geom::transform::Rigid3;
    use nalgebra::Vector3;
    let truth = brown_truth();
    let base = simulate(truth.clone(), 1, 9);
    let mut observations = base.observations.clone();
    observations.images.clear();
    let mut poses = Vec::new();
    let mut rng_state = 12345u64;
    let mut uniform = || {
        // A small LCG is enough for placing boards.
        rng_state = rng_state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng_state >> 11) as f64 / (1u64 << 53) as f64
    };
    for k in 0..12 {
        let tilt = Vector3::new(
            0.035 * (2.0 * uniform() - 1.0),
            0.035 * (2.0 * uniform() - 1.0),
            std::f64::consts::FRAC_PI_2 * (k % 4) as f64,
        );
        let z = 400.0 + 150.0 * uniform();
        let pose = Rigid3::from_angle_axis(
            &tilt,
            &Vector3::new(-120.0 + 80.0 * uniform(), -75.0 + 60.0 * uniform(), z),
        );
        let points = base
            .target
            .points
            .iter()
            .filter_map(|p| {
                let px = truth.project(&pose.apply(&Vector3::from(p.xyz))).ok()?;
                let inside = px.x > 0.0 && px.y > 0.0 && px.x < 1279.0 && px.y < 959.0;
                inside.then_some(collinear_io::PointObservation {
                    id: p.id,
                    u: px.x + 0.3 * (uniform() - 0.5) * 3.46,
                    v: px.y + 0.3 * (uniform() - 0.5) * 3.46,
                    sigma_px: None,
                })
            })
            .collect();
        poses.push(Some(pose));
        observations.images.push(collinear_io::ImageObservations {
            name: format!("flat_{k}"),
            camera: 0,
            points,
        });
    }
    // Zhang's closed form refuses this capture with a clear error; a refinement from the truth
    // (as if the user had a good guess) converges, and the analysis must still warn.
    let err = calibrate_planar(
        &observations,
        &base.target,
        brown(2, false),
        &RefineOptions::default(),
    )
    .unwrap_err();
    eprintln!("closed form: {err}");
    let cal = refine_calibration(
        &observations,
        &base.target,
        truth,
        &poses,
        &RefineOptions {
            default_sigma_px: 0.3,
            ..RefineOptions::default()
        },
    )
    .unwrap();
    let options = AnalysisOptions {
        sigma_px: Some(0.3),
        ..AnalysisOptions::default()
    };
    let r = analyse_calibration(&observations, &base.target, &cal, "joint", &options).unwrap();
    print_warnings(&r);
    let tilt = r
        .warnings
        .iter()
        .find(|w| w.code == "tilt-diversity")
        .unwrap();
    assert!(tilt.message.contains("focal length"));
    let d = r.diagnostics.as_ref().unwrap();
    assert!(d.tilt_deg.iter().all(|&t| t < 3.5), "{:?}", d.tilt_deg);
}

/// The analysis's own Monte Carlo check (`monte_carlo_runs`): 40 re-calibrations from the
/// fitted model with noise at the a posteriori level. Its scatter is ~0.5 sqrt(2 / (40 nu)) ~ 10%
/// (nu ~1.3), so agreement within 25% (2.5 of those) is asked; it is recorded only when run.
#[test]
fn the_analysis_runs_its_monte_carlo_check_when_asked() {
    let sim = simulate(brown_truth(), 20, 5);
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        brown(2, false),
        &RefineOptions::default(),
    )
    .unwrap();
    let options = AnalysisOptions {
        monte_carlo_runs: 40,
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let r = analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options).unwrap();
    let pu = r.projection_uncertainty.unwrap();
    let mc = pu.monte_carlo_rms_px.unwrap();
    eprintln!("predicted {:.4} px, Monte Carlo {mc:.4} px", pu.rms_px);
    assert!((mc / pu.rms_px - 1.0).abs() < 0.25);
    let plain = analyse_calibration(
        &sim.observations,
        &sim.target,
        &cal,
        "joint",
        &AnalysisOptions::default(),
    )
    .unwrap();
    assert!(plain
        .projection_uncertainty
        .unwrap()
        .monte_carlo_rms_px
        .is_none());
}

/// The uncertainty at a finite distance (`uncertainty_distance`), at the capture's mean board
/// range, against the analysis's Monte Carlo check with the same definition (each
/// re-calibration's camera-centre displacement from its poses, rotation fitted), N = 50 runs.
/// The same at a fifth of that range, near the camera. The empirical rms scatters by
/// 0.5 sqrt(2 / (N nu)); nu, the effective number of error modes of the map
/// (`ProjectionUncertaintyMap::effective_dof`), measured 2.9 at the board range and 1.1 at a
/// fifth of it, so the scatter is 6% and 9.5% and 20% is over 2 of it (measured: -9% and -1%).
/// A very large distance must give the figures at infinity: the centre's term falls as
/// f / d (here 1e-9 px per target unit), far below the 1e-6 relative asked.
#[test]
fn uncertainty_at_a_distance_matches_monte_carlo_and_tends_to_infinity() {
    let sim = simulate(brown_truth(), 20, 5);
    let cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        brown(2, false),
        &RefineOptions::default(),
    )
    .unwrap();
    // Mean range of the board centres, target units (mm).
    let centre = sim
        .target
        .points
        .iter()
        .map(|p| nalgebra::Vector3::from(p.xyz))
        .sum::<nalgebra::Vector3<f64>>()
        / sim.target.points.len() as f64;
    let ranges: Vec<f64> = cal
        .cam_from_target
        .iter()
        .flatten()
        .map(|pose| pose.apply(&centre).norm())
        .collect();
    let board_range = ranges.iter().sum::<f64>() / ranges.len() as f64;
    let analysed = |distance: Option<f64>, runs: usize| {
        let options = AnalysisOptions {
            uncertainty_distance: distance,
            monte_carlo_runs: runs,
            cross_validation: false,
            ..AnalysisOptions::default()
        };
        analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options)
            .unwrap()
            .projection_uncertainty
            .unwrap()
    };
    let at_infinity = analysed(None, 0);
    let near = analysed(Some(board_range), 50);
    let far = analysed(Some(1e9 * board_range), 0);
    let close = analysed(Some(0.2 * board_range), 50);
    eprintln!(
        "board range {board_range:.0} mm: predicted {:.4} px (max {:.4}), Monte Carlo {:.4} px; at 0.2 x range: predicted {:.4} px, Monte Carlo {:.4} px; at infinity {:.4} px (max {:.4}); at 1e9 x range {:.6} px",
        near.rms_px,
        near.max_px,
        near.monte_carlo_rms_px.unwrap(),
        close.rms_px,
        close.monte_carlo_rms_px.unwrap(),
        at_infinity.rms_px,
        at_infinity.max_px,
        far.rms_px
    );
    assert_eq!(near.distance, board_range);
    assert_eq!(at_infinity.distance, 0.0);
    for map in [&near, &close] {
        let mc = map.monte_carlo_rms_px.unwrap();
        assert!(
            (mc / map.rms_px - 1.0).abs() < 0.2,
            "at {}: Monte Carlo {mc} vs predicted {}",
            map.distance,
            map.rms_px
        );
    }
    // mrcal's shape: near the camera the centre's uncertainty dominates (here 3x the figure
    // at infinity); at the board range the observations pin the projections down, since the
    // centre's displacement is correlated with the intrinsics' errors and cancels part of
    // them, so the figure there is below the one at infinity (here 0.4x).
    assert!(close.rms_px > 2.0 * at_infinity.rms_px);
    assert!(near.rms_px < 0.7 * at_infinity.rms_px);
    assert!(
        (far.rms_px / at_infinity.rms_px - 1.0).abs() < 1e-6,
        "{} vs {}",
        far.rms_px,
        at_infinity.rms_px
    );
    assert!((far.max_px / at_infinity.max_px - 1.0).abs() < 1e-6);
    assert!(
        (far.camera_frame_rms_px.unwrap() / at_infinity.camera_frame_rms_px.unwrap() - 1.0).abs()
            < 1e-6
    );
    for (a, b) in far.grid.values.iter().zip(&at_infinity.grid.values) {
        let (a, b) = (a.unwrap(), b.unwrap());
        assert!((a / b - 1.0).abs() < 1e-5, "cell {a} vs {b}");
    }
    // The figure at infinity is unchanged by the new option: identical to the library's.
    assert_eq!(
        at_infinity.rms_px,
        calibration_uncertainty(&cal, 16, 12).unwrap().rms_px
    );
    let bad = AnalysisOptions {
        uncertainty_distance: Some(-1.0),
        ..AnalysisOptions::default()
    };
    assert!(analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &bad).is_err());
}

/// A calibration whose pose puts a board behind the camera cannot give the uncertainty at a
/// distance (those points would drop out of the normal matrix silently): the analysis says so
/// in a warning instead of a map.
#[test]
fn the_uncertainty_at_a_distance_needs_every_point_to_project() {
    let sim = simulate(brown_truth(), 8, 6);
    let mut cal = calibrate_planar(
        &sim.observations,
        &sim.target,
        brown(2, false),
        &RefineOptions::default(),
    )
    .unwrap();
    let pose = cal.cam_from_target[0].unwrap();
    let mut behind = pose;
    behind.translation.z = -pose.translation.z;
    cal.cam_from_target[0] = Some(behind);
    let options = AnalysisOptions {
        uncertainty_distance: Some(1000.0),
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let result =
        analyse_calibration(&sim.observations, &sim.target, &cal, "joint", &options).unwrap();
    assert!(result.projection_uncertainty.is_none());
    let warning = result
        .warnings
        .iter()
        .find(|w| w.code == "projection-uncertainty-skipped")
        .expect("a warning");
    assert!(
        warning.message.contains("does not project"),
        "{}",
        warning.message
    );
}
