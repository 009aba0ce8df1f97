//! Photogrammetric self-calibration (robust stage, data snooping, model selection) on simulated
//! captures with known truth.

mod common;

use std::collections::HashSet;

use collinear_calib::{calibrate_planar, calibrate_psc, CalibError, PscOptions, RefineOptions};
use collinear_camera::convert::brown_to_opencv;
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_sim::Simulation;

fn brown(radial: u8, decentering: bool, affinity: bool) -> LensModel {
    LensModel::Brown {
        radial,
        decentering,
        affinity,
    }
}

/// A Brown camera: c cx cy K1..Kn [P1 P2] [B1 B2] from the full list, zeros left out.
fn camera(model: LensModel, k: [f64; 3], p: [f64; 2]) -> Camera {
    let LensModel::Brown {
        radial,
        decentering,
        affinity,
    } = model
    else {
        panic!("a Brown model")
    };
    let mut params = vec![760.0, 652.0, 471.0];
    params.extend(k.iter().take(usize::from(radial)));
    if decentering {
        params.extend(p);
    }
    if affinity {
        params.extend([0.0, 0.0]);
    }
    Camera::new(
        model,
        params,
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap()
}

fn simulate(truth: Camera, outliers: f64, num_images: usize, seed: u64) -> Simulation {
    common::simulate_capture(truth, 0.3, outliers, num_images, seed)
}

const K3_TRUTH: [f64; 3] = [-0.2, 0.06, -0.02];
const P_TRUTH: [f64; 2] = [1.2e-3, -8e-4];

/// Value of parameter `name` of `camera` (0 when the model lacks it).
fn param(camera: &Camera, name: &str) -> f64 {
    camera
        .model
        .param_names()
        .iter()
        .position(|n| *n == name)
        .map_or(0.0, |i| camera.params[i])
}

/// 4% gross errors (5 to 30 px, i.e. 17 to 100 sigma): snooping removes all of them, few good
/// ones, and the cleaned solution is within 4 predicted sigmas of the truth; a plain refinement
/// of the same data is not.
#[test]
fn snooping_removes_gross_errors_and_lists_them() {
    let truth = camera(brown(3, true, false), K3_TRUTH, P_TRUTH);
    let sim = simulate(truth.clone(), 0.04, 15, 31);
    let num_obs = sim.observations.num_observations();
    let outliers: HashSet<(String, u32)> = sim
        .truth
        .outliers
        .iter()
        .map(|o| (o.image.clone(), o.id))
        .collect();
    assert!(outliers.len() > 20, "{} outliers", outliers.len());
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();

    // Every rejection names its image (consistently with the index) and a point id.
    for r in &psc.rejected {
        assert_eq!(sim.observations.images[r.image_index].name, r.image);
        assert!(r.test_value > psc.critical_value);
    }
    let rejected: HashSet<(String, u32)> = psc
        .rejected
        .iter()
        .map(|r| (r.image.clone(), r.id))
        .collect();
    let caught = outliers.intersection(&rejected).count();
    let false_rejections = rejected.len() - caught;
    // Gross errors of at least 5 px = 17 sigma are all detectable (minimal detectable error at
    // alpha = 0.001 familywise over ~800 points, power 0.8, redundancy ~0.9: 6.3 sigma).
    assert_eq!(
        caught,
        outliers.len(),
        "caught {caught} of {}",
        outliers.len()
    );
    // alpha = 0.001 familywise per round, a few rounds: ~0.005 false rejections expected;
    // P(X >= 2) ~ 1e-5.
    let expected_false = psc.rejected.iter().map(|r| r.round).max().unwrap_or(1) as f64 * 1e-3;
    assert!(
        false_rejections <= 1,
        "{false_rejections} false rejections (expected {expected_false:.1})"
    );
    eprintln!(
        "{} observations, {} outliers simulated, {caught} caught, {false_rejections} false rejections (expected {expected_false:.2}), robust sigma0 {:.3}, test {:?} c = {:.2}",
        num_obs,
        outliers.len(),
        psc.robust_stage_sigma0,
        psc.snooping_test,
        psc.critical_value
    );
    // Tau test: the robust stage's sigma0 estimates the 0.3 px noise (1 px a priori).
    assert!((psc.robust_stage_sigma0 / 0.3 - 1.0).abs() < 0.1);

    // The cleaned solution (the cleaning model brown-k3-p-b, truth B = 0) within 4 sigmas.
    let cleaned = &psc.cleaned;
    let names = cleaned.camera.model.param_names();
    let mut worst_plain = 0.0f64;
    let plain = calibrate_planar(
        &sim.observations,
        &sim.target,
        cleaned.camera.model,
        &RefineOptions::default(),
    )
    .unwrap();
    for (i, name) in names.iter().enumerate() {
        let sigma = cleaned.param_sigmas[i];
        let err = cleaned.camera.params[i] - param(&truth, name);
        assert!(
            err.abs() < 4.0 * sigma,
            "{name}: error {err}, sigma {sigma}"
        );
        worst_plain = worst_plain.max((plain.camera.params[i] - param(&truth, name)).abs() / sigma);
    }
    // Without robustness and snooping the errors are many clean sigmas: the check above would
    // fail on the plain solution.
    assert!(
        worst_plain > 4.0,
        "plain refinement: worst error {worst_plain} sigma"
    );
    eprintln!("plain refinement: worst error {worst_plain:.1} clean sigmas");

    // The chosen model has the truth's terms, and its parameters are within 4 sigmas too.
    let chosen = &psc.calibration;
    assert_eq!(
        chosen.camera.model,
        brown(3, true, false),
        "{}",
        psc.chosen_reason
    );
    for (i, name) in chosen.camera.model.param_names().iter().enumerate() {
        let err = chosen.camera.params[i] - param(&truth, name);
        assert!(err.abs() < 4.0 * chosen.param_sigmas[i], "{name}: {err}");
    }
    common::print_table(&psc);
}

/// Clean captures (no gross errors): the familywise level (default) loses no good point, the
/// per-point level loses n alpha of them on average, as its documentation says.
#[test]
fn snooping_on_clean_captures_rejects_at_the_documented_rate() {
    let truth = camera(brown(3, true, false), K3_TRUTH, P_TRUTH);
    let per_point = PscOptions {
        familywise: false,
        ..PscOptions::default()
    };
    let (mut familywise_false, mut per_point_false, mut points) = (0, 0, 0);
    for seed in 1..=5 {
        let sim = simulate(truth.clone(), 0.0, 15, 100 + seed);
        let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
        familywise_false += psc.rejected.len();
        let classic = calibrate_psc(&sim.observations, &sim.target, &per_point).unwrap();
        per_point_false += classic.rejected.len();
        points += sim.observations.num_observations();
    }
    // Familywise: P(any rejection in a capture) <= 0.001 a round, so none in 5 captures
    // (P(X >= 1) ~ 0.005). Per point: Poisson(n alpha ~ 4), P(X >= 12) ~ 1e-3; P(X = 0) ~ 0.02,
    // which these seeds (2 rejections) are not, so the check also shows the option takes effect.
    let expected = points as f64 * 1e-3;
    eprintln!(
        "{points} good points: familywise {familywise_false} rejections, per point {per_point_false} (expected {expected:.1})"
    );
    assert_eq!(familywise_false, 0);
    assert!(
        (1..=12).contains(&per_point_false),
        "{per_point_false} false rejections per point, expected {expected:.1}"
    );
}

/// Truth with K1 K2 only: the selection stops at brown-k2 (K3 and the decentering pair are
/// insignificant), and the radial test fails brown-k1. Over 12 seeds the t of the (zero) K3 of
/// a brown-k3 fit spread like N(0, 1) (|t| <= 2.1); the seed is not one of the 0.3% whose |t|
/// lands near the threshold of 3, where the assertion would test round-off.
#[test]
fn model_selection_does_not_add_k3_to_a_k1_k2_lens() {
    let truth = camera(brown(2, false, false), K3_TRUTH, P_TRUTH);
    let sim = simulate(truth, 0.0, 12, 108);
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    common::print_table(&psc);
    assert_eq!(
        psc.calibration.camera.model,
        brown(2, false, false),
        "{}",
        psc.chosen_reason
    );
    let k1 = &psc.model_table[0];
    assert_eq!(k1.model, brown(1, false, false));
    assert!(!k1.radial_test_passed, "{}", k1.note);
    let k3 = &psc.model_table[2];
    assert_eq!(k3.model, brown(3, false, false));
    assert!(!k3.terms_significant, "{}", k3.note);
}

/// Truth with K1..K3 and decentering: a model with decentering is chosen. A K1-only fit of the
/// same data fails the binned radial residual test.
#[test]
fn model_selection_finds_decentering_and_the_radial_test_flags_a_small_model() {
    let truth = camera(brown(3, true, false), K3_TRUTH, P_TRUTH);
    let sim = simulate(truth, 0.0, 12, 17);
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    common::print_table(&psc);
    let LensModel::Brown { decentering, .. } = psc.calibration.camera.model else {
        panic!("Brown candidates only")
    };
    assert!(decentering, "{}", psc.chosen_reason);
    assert!(psc.rejected.len() <= 4);

    let k1_only = PscOptions {
        candidates: vec![brown(1, false, false)],
        ..PscOptions::default()
    };
    // Snooping with the K1 model would take the systematic corner residuals for gross errors;
    // clean with the full model, then fit K1 alone.
    let options = PscOptions {
        cleaning_model: Some(brown(3, true, false)),
        ..k1_only
    };
    let psc = calibrate_psc(&sim.observations, &sim.target, &options).unwrap();
    let trial = &psc.model_table[0];
    assert!(!trial.radial_test_passed, "{}", trial.note);
    let worst = trial
        .radial_bins
        .iter()
        .map(|b| b.ratio())
        .fold(0.0, f64::max);
    assert!(worst > 3.0);
    assert!(
        psc.chosen_reason.contains("NO candidate"),
        "{}",
        psc.chosen_reason
    );
}

/// A shear B2 = 3e-3 (0.3 px at 100 px from cy: about 2 noise sigma RMS over this capture's
/// corners at 0.3 px) is estimated, by a model with B2, within 4 sigma of the truth; the same
/// capture without it holds B2 at 0, so the model chosen has an exact OpenCV form.
#[test]
fn a_shear_is_estimated_only_when_it_moves_the_corners_beyond_the_noise() {
    let model = brown(2, true, true);
    let mut truth = camera(model, K3_TRUTH, P_TRUTH);
    let b2 = model.param_names().iter().position(|n| *n == "B2").unwrap();
    for (shear, seed) in [(3e-3, 31), (0.0, 32)] {
        truth.params[b2] = shear;
        let sim = simulate(truth.clone(), 0.0, 12, seed);
        let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
        common::print_table(&psc);
        let test = psc.shear_test.expect("the cleaning model has B2");
        let chosen = &psc.calibration;
        let estimated = param(&chosen.camera, "B2");
        if shear != 0.0 {
            assert!(!test.held && test.effect_sigmas > 1.5, "{test:?}");
            let i = chosen
                .camera
                .model
                .param_names()
                .iter()
                .position(|n| *n == "B2");
            let sigma = chosen.param_sigmas[i.expect(&psc.chosen_reason)];
            assert!(
                (estimated - shear).abs() < 4.0 * sigma,
                "{estimated} +- {sigma}"
            );
        } else {
            assert!(test.held && test.effect_sigmas < 0.5, "{test:?}");
            assert_eq!(estimated, 0.0, "{}", psc.chosen_reason);
            assert!(psc.chosen_reason.contains("B2 held at 0"));
            // Every adjusted candidate with B2 held it; the chosen camera has an OpenCV form.
            for trial in psc.model_table.iter().filter(|t| t.sigma0.is_some()) {
                if trial.model.param_names().contains(&"B2") {
                    assert!(trial.note.starts_with("B2 held at 0"), "{}", trial.note);
                    assert!(trial.t_values.iter().all(|(n, _)| n != "B2"));
                }
            }
            let exportable = match chosen.camera.model {
                LensModel::Brown { .. } => brown_to_opencv(&chosen.camera).is_ok(),
                _ => true,
            };
            assert!(exportable, "{}", chosen.camera.model.name());
        }
    }
}

/// OpenCV truth (opencv5, fx / fy - 1 = 2e-3, no shear): the OpenCV family wins. The shear is
/// held at 0 (it moves nothing), so brown-k3-p-b is opencv5 and not adjusted again; opencv4
/// fails on k3 (t ~ 10 for the simulated -0.02 over this capture). The chosen parameters are within 4 sigmas, and the
/// added terms of opencv5 are counted against opencv4, not against the Brown candidate before.
#[test]
fn model_selection_chooses_opencv_for_non_square_pixels() {
    let opencv5 = LensModel::from_name("opencv5").unwrap();
    let opencv4 = LensModel::from_name("opencv4").unwrap();
    let params = vec![
        761.52, 760.0, 652.0, 471.0, -0.2, 0.06, -8e-4, 1.2e-3, -0.02,
    ];
    let truth = Camera::new(
        opencv5,
        params,
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap();
    let sim = simulate(truth.clone(), 0.0, 12, 17);
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    common::print_table(&psc);
    let chosen = &psc.calibration;
    assert_eq!(chosen.camera.model, opencv5, "{}", psc.chosen_reason);
    for (i, name) in opencv5.param_names().iter().enumerate() {
        let err = chosen.camera.params[i] - truth.params[i];
        assert!(err.abs() < 4.0 * chosen.param_sigmas[i], "{name}: {err}");
    }
    let row = |m: LensModel| psc.model_table.iter().find(|t| t.model == m).unwrap();
    assert_eq!(row(opencv5).added_terms, vec!["k3".to_string()]);
    // The affinity is tested as a term: fx - fy over its sigma, ~4 here like Brown's B1.
    let aspect = row(opencv5)
        .t_values
        .iter()
        .find(|(n, _)| n == "fx-fy")
        .map(|(_, t)| t.abs())
        .unwrap();
    assert!(aspect > 2.0, "t(fx - fy) = {aspect}");
    assert_eq!(row(opencv4).added_terms.len(), opencv4.num_params());
    // The same affinity with the shear as an extra parameter is worse by BIC.
    assert!(row(brown(3, true, true)).bic > row(opencv5).bic);
    // The square-pixel model of the same terms is worse too: its BIC exceeds opencv5's by
    // about t(B1)^2 - ln m (t(B1) ~ 4 here, so ~ 11).
    assert!(row(brown(3, true, false)).bic > row(opencv5).bic);
}

#[test]
fn bad_input_is_a_clear_error() {
    let truth = camera(brown(2, false, false), K3_TRUTH, P_TRUTH);

    // Every observation a gross error, with the noise level asserted: no panic, an error.
    let garbage = simulate(truth.clone(), 1.0, 8, 3);
    let options = PscOptions {
        sigma_px: Some(0.3),
        ..PscOptions::default()
    };
    let err = calibrate_psc(&garbage.observations, &garbage.target, &options).unwrap_err();
    eprintln!("all outliers: {err}");

    let sim = simulate(truth, 0.0, 8, 4);
    let mut two = sim.observations.clone();
    two.images.truncate(2);
    let err = calibrate_psc(&two, &sim.target, &PscOptions::default()).unwrap_err();
    assert!(matches!(err, CalibError::TooFewImages { .. }), "{err}");

    let mut few = sim.observations.clone();
    for image in &mut few.images {
        image.points.truncate(3);
    }
    let err = calibrate_psc(&few, &sim.target, &PscOptions::default()).unwrap_err();
    assert!(matches!(err, CalibError::TooFewImages { .. }), "{err}");

    let none = PscOptions {
        candidates: Vec::new(),
        ..PscOptions::default()
    };
    let err = calibrate_psc(&sim.observations, &sim.target, &none).unwrap_err();
    assert!(matches!(err, CalibError::InvalidInput(_)), "{err}");
}

/// A real but small K3 (|t| about 2 to 3 on this capture): AIC with |t| > 2 keeps it more often
/// than BIC, whose ln m penalty drops terms up to |t| ~ 2.8, and over the captures the kept
/// term gives the smaller mean squared projection error against the truth (the dropped term's
/// bias outweighs the variance it costs when its true |t| exceeds 1; selection module header).
/// The comparison is paired: both rules see the same data, so only the captures where they
/// choose differently contribute to the difference.
#[test]
fn aic_keeps_a_small_real_term_that_bic_drops() {
    use collinear_calib::{projection_difference, InformationCriterion, ModelRule};
    let k3 = [-0.2, 0.06, -0.0045];
    let truth = camera(brown(3, false, false), k3, [0.0, 0.0]);
    let rule = |criterion| PscOptions {
        candidates: vec![brown(2, false, false), brown(3, false, false)],
        model_rule: ModelRule {
            criterion,
            ..ModelRule::default()
        },
        board_warp: false,
        ..PscOptions::default()
    };
    let (aic, bic) = (
        rule(InformationCriterion::Aic),
        rule(InformationCriterion::Bic),
    );
    const SEEDS: u64 = 20;
    let (mut kept_aic, mut kept_bic) = (0, 0);
    let (mut sum_aic, mut sum_bic) = (0.0, 0.0);
    for seed in 1..=SEEDS {
        let sim = simulate(truth.clone(), 0.0, 12, 100 + seed);
        let with_aic = calibrate_psc(&sim.observations, &sim.target, &aic).unwrap();
        let with_bic = calibrate_psc(&sim.observations, &sim.target, &bic).unwrap();
        let keeps =
            |p: &collinear_calib::PscCalibration| p.calibration.camera.model.num_params() == 6;
        let error = |p: &collinear_calib::PscCalibration| {
            projection_difference(&truth, &p.calibration.camera, 16, 12, true)
                .unwrap()
                .rms_px
        };
        let (e_aic, e_bic) = (error(&with_aic), error(&with_bic));
        eprintln!(
            "seed {seed}: K3 kept by AIC {}, by BIC {}; error {e_aic:.3} px vs {e_bic:.3} px",
            keeps(&with_aic),
            keeps(&with_bic)
        );
        kept_aic += usize::from(keeps(&with_aic));
        kept_bic += usize::from(keeps(&with_bic));
        sum_aic += e_aic * e_aic;
        sum_bic += e_bic * e_bic;
    }
    eprintln!(
        "K3 kept in {kept_aic} of {SEEDS} captures by AIC, {kept_bic} by BIC; rms error {:.3} vs {:.3} px",
        (sum_aic / SEEDS as f64).sqrt(),
        (sum_bic / SEEDS as f64).sqrt()
    );
    assert!(kept_aic > kept_bic, "AIC {kept_aic}, BIC {kept_bic}");
    assert!(sum_aic < sum_bic, "AIC {sum_aic}, BIC {sum_bic}");
}
