//! Network adjustment on simulated convergent networks with known truth: the estimated
//! intrinsics and check points must agree with the truth within their predicted precision.

mod common;

use collinear_calib::{chi_square_quantile, ModelRule};
use collinear_camera::{Camera, LensModel};
use collinear_network::{
    adjust_network, familywise_critical_value, select_network_model, ControlUse, NetworkError,
    NetworkInput, NetworkOptions, SnoopingTest,
};
use collinear_sim::{simulate_network, NetworkSpec, NoiseSpec, Simulation};
use nalgebra::{DMatrix, DVector, Vector3};

fn model() -> LensModel {
    LensModel::Brown {
        radial: 3,
        decentering: true,
        affinity: false,
    }
}

fn true_camera() -> Camera {
    common::network_camera()
}

fn simulate(seed: u64) -> Simulation {
    simulate_with(
        seed,
        NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        },
    )
}

fn simulate_with(seed: u64, noise: NoiseSpec) -> Simulation {
    simulate_network(&spec(seed, noise)).unwrap()
}

fn spec(seed: u64, noise: NoiseSpec) -> NetworkSpec {
    common::network_spec(seed, noise)
}

fn input(sim: &Simulation) -> NetworkInput {
    NetworkInput {
        observations: sim.observations.clone(),
        target: sim.target.clone(),
        default_sigma_px: sim.truth.noise_sigma_px,
    }
}

/// `d^T C^-1 d` over the free intrinsics (C the a posteriori covariance).
fn intrinsics_chi2(est: &Camera, cov: &DMatrix<f64>, truth: &Camera, free: &[usize]) -> f64 {
    let d = DVector::from_iterator(
        free.len(),
        free.iter().map(|&i| est.params[i] - truth.params[i]),
    );
    let c = DMatrix::from_fn(free.len(), free.len(), |a, b| cov[(free[a], free[b])]);
    let inv = c.try_inverse().unwrap();
    (d.transpose() * inv * &d)[(0, 0)]
}

/// From nothing but the image size and 8 weighted control points: the intrinsics and the
/// check points agree with the truth as their covariance predicts (chi-square at 99.9%, both
/// tails, so inflated sigmas fail too), and sigma0 is consistent with the simulated noise.
#[test]
fn weighted_control_recovers_the_truth_within_predicted_sigmas() {
    let sim = simulate(11);
    let options = NetworkOptions {
        model: model(),
        pixel_mm: Some(0.004),
        ..NetworkOptions::default()
    };
    let r = adjust_network(&input(&sim), &options).unwrap();
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert_eq!(r.images.len(), 12);
    // sigma0 of a correct model: chi2(r)/r, whose spread is sqrt(2/r).
    assert!(
        (r.sigma0 - 1.0).abs() < 4.0 * (0.5 / r.redundancy as f64).sqrt(),
        "{}",
        r.sigma0
    );

    let truth = true_camera();
    let free: Vec<usize> = (0..truth.params.len()).collect();
    let chi2 = intrinsics_chi2(
        &r.camera,
        r.intrinsics_covariance.as_ref().unwrap(),
        &truth,
        &free,
    );
    let n = free.len() as f64;
    let (lo, hi) = (
        chi_square_quantile(0.0005, n).unwrap(),
        chi_square_quantile(0.9995, n).unwrap(),
    );
    eprintln!(
        "sigma0 {:.4}, intrinsics chi2 {chi2:.2} (dof {n})",
        r.sigma0
    );
    assert!(
        chi2 > lo && chi2 < hi,
        "intrinsics chi2 {chi2} outside [{lo}, {hi}]"
    );

    // Check points: adjusted (after the similarity onto control) vs TRUE coordinates, in units
    // of their predicted sigmas.
    let check = r.check.as_ref().unwrap();
    assert_eq!(check.num_control, 8);
    assert_eq!(check.check_residuals.len(), 8);
    let mut chi2 = 0.0;
    let mut dof = 0.0;
    for p in r
        .points
        .iter()
        .filter(|p| p.role == collinear_io::PointRole::Check)
    {
        let t = sim.truth.points.iter().find(|t| t.id == p.id).unwrap();
        let est = check.surveyed_from_adjusted.apply(&p.xyz);
        let s = p.sigma.unwrap();
        for k in 0..3 {
            chi2 += ((est[k] - t.xyz[k]) / s[k]).powi(2);
            dof += 1.0;
        }
    }
    let (lo, hi) = (
        chi_square_quantile(0.0005, dof).unwrap(),
        chi_square_quantile(0.9995, dof).unwrap(),
    );
    eprintln!(
        "check chi2 {chi2:.2} (dof {dof}), rmse {:.3} mm",
        check.rmse_3d
    );
    assert!(
        chi2 > lo && chi2 < hi,
        "check-point chi2 {chi2} outside [{lo}, {hi}]"
    );
    // The surveyed check coordinates carry 0.3 mm of noise; the residuals against them are a
    // few tenths of a mm, not more.
    assert!(check.rmse_3d < 3.0 * 0.3 * 3f64.sqrt(), "{}", check.rmse_3d);
    let stats = check.distance_stats.as_ref().unwrap();
    assert_eq!(stats.count, 28);
    assert!(stats.rmse < 2.0, "{stats:?}");

    let report = r.to_check_point_report().unwrap();
    assert_eq!(report.points.len(), 8);
    assert_eq!(report.rmse_3d, check.rmse_3d);

    // The millimetre view carries the same relative precision.
    let (pp, sig) = r.photogrammetric.as_ref().unwrap();
    assert!((pp.c_mm - 0.004 * r.camera.params[0]).abs() < 1e-12);
    assert!((sig.c_mm - 0.004 * r.intrinsics_sigma[0]).abs() < 1e-9 * sig.c_mm.max(1e-12));
}

/// Free network (inner constraints): the intrinsics are datum-invariant and still agree with
/// the truth; check points after the similarity onto control match the surveyed points.
#[test]
fn free_network_recovers_the_intrinsics() {
    let sim = simulate(12);
    let options = NetworkOptions {
        model: model(),
        control: ControlUse::FreeNetwork,
        ..NetworkOptions::default()
    };
    let r = adjust_network(&input(&sim), &options).unwrap();
    let truth = true_camera();
    let free: Vec<usize> = (0..truth.params.len()).collect();
    let chi2 = intrinsics_chi2(
        &r.camera,
        r.intrinsics_covariance.as_ref().unwrap(),
        &truth,
        &free,
    );
    let hi = chi_square_quantile(0.9995, free.len() as f64).unwrap();
    eprintln!(
        "free network: intrinsics chi2 {chi2:.2}, check rmse {:.3}",
        r.check.as_ref().unwrap().rmse_3d
    );
    assert!(chi2 < hi, "intrinsics chi2 {chi2} > {hi}");
    assert!(r.points.iter().all(|p| p.sigma.is_none()));
    let check = r.check.as_ref().unwrap();
    assert!(
        check.rmse_3d < 2.0,
        "free-network check RMSE {} mm",
        check.rmse_3d
    );
    // The similarity brings the free network into the surveyed frame at the right scale.
    assert!((check.surveyed_from_adjusted.scale - 1.0).abs() < 0.5);
    let t = sim
        .truth
        .points
        .iter()
        .find(|t| t.id == check.check_residuals[0].0)
        .unwrap();
    let p = r.points.iter().find(|p| p.id == t.id).unwrap();
    let est = check.surveyed_from_adjusted.apply(&p.xyz);
    assert!((est - Vector3::from(t.xyz)).norm() < 3.0);
}

/// Too little control is an error that says so, not a panic.
#[test]
fn too_little_control_is_a_clear_error() {
    let mut sim = simulate(13);
    let mut kept = 0;
    for p in &mut sim.target.points {
        if p.role == collinear_io::PointRole::Control {
            kept += 1;
            if kept > 3 {
                p.role = collinear_io::PointRole::Free;
            }
        }
    }
    let msg = adjust_network(&input(&sim), &NetworkOptions::default())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("control"), "{msg}");
    let bad = NetworkOptions {
        fixed_parameters: vec!["K9".into()],
        ..NetworkOptions::default()
    };
    let msg = adjust_network(&input(&simulate(14)), &bad)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("K9"), "{msg}");
}

/// Monte Carlo over 24 simulated networks: the mean intrinsics chi-square equals the number of
/// parameters (8) when the predicted covariance is right; its standard error is sqrt(16/24).
#[test]
fn predicted_intrinsics_covariance_matches_monte_carlo() {
    let truth = true_camera();
    let free: Vec<usize> = (0..truth.params.len()).collect();
    let runs = 24;
    let mean = (0..runs)
        .map(|k| {
            let sim = simulate(100 + k);
            let options = NetworkOptions {
                model: model(),
                ..NetworkOptions::default()
            };
            let r = adjust_network(&input(&sim), &options).unwrap();
            intrinsics_chi2(
                &r.camera,
                r.intrinsics_covariance.as_ref().unwrap(),
                &truth,
                &free,
            )
        })
        .sum::<f64>()
        / runs as f64;
    let n = free.len() as f64;
    let se = (2.0 * n / runs as f64).sqrt();
    eprintln!("Monte Carlo mean intrinsics chi2 {mean:.2} (expected {n} +- {se:.2})");
    assert!((mean - n).abs() < 3.5 * se, "mean chi2 {mean}");
}

/// 2% gross errors (5-30 px), snooping off: initialisation (RANSAC resection, robust first
/// stage) still converges and a robust final stage keeps the intrinsics within their
/// predicted sigmas.
#[test]
fn gross_errors_do_not_break_initialisation() {
    let mut spec_sim = simulate(21);
    // Re-simulate with outliers by corrupting 2% of the observations deterministically.
    let mut k = 0usize;
    for img in &mut spec_sim.observations.images {
        for p in &mut img.points {
            k += 1;
            if k % 50 == 0 {
                p.u += 5.0 + (k % 26) as f64;
                p.v -= 3.0 + (k % 17) as f64;
            }
        }
    }
    let options = NetworkOptions {
        model: model(),
        loss: collinear_solve::Loss::Cauchy(1.0),
        snooping: false,
        ..NetworkOptions::default()
    };
    let r = adjust_network(&input(&spec_sim), &options).unwrap();
    let truth = true_camera();
    let free: Vec<usize> = (0..truth.params.len()).collect();
    let chi2 = intrinsics_chi2(
        &r.camera,
        r.intrinsics_covariance.as_ref().unwrap(),
        &truth,
        &free,
    );
    let hi = chi_square_quantile(0.9995, free.len() as f64).unwrap();
    eprintln!("with 2% gross errors: intrinsics chi2 {chi2:.2}");
    assert!(chi2 < hi, "intrinsics chi2 {chi2} > {hi}");
    // Without a robust loss the same data bias the camera far more.
    let no_snooping = NetworkOptions {
        snooping: false,
        ..NetworkOptions::default()
    };
    let plain = adjust_network(&input(&spec_sim), &no_snooping).unwrap();
    let chi2_plain = intrinsics_chi2(
        &plain.camera,
        r.intrinsics_covariance.as_ref().unwrap(),
        &truth,
        &free,
    );
    assert!(chi2_plain > chi2, "{chi2_plain} vs {chi2}");
    assert!(
        plain.sigma0 > 3.0,
        "gross errors must show in sigma0: {}",
        plain.sigma0
    );
}

/// 0.3 px noise and `fraction` of the observations displaced by 5-30 px (17-100 sigma).
fn gross(fraction: f64) -> NoiseSpec {
    NoiseSpec {
        sigma_px: 0.3,
        outlier_fraction: fraction,
        outlier_min_px: 5.0,
        outlier_max_px: 30.0,
    }
}

/// 2% planted gross errors of 5-30 px: snooping rejects every one and no good observation,
/// and afterwards sigma0 and the intrinsics agree with the truth as the covariance predicts,
/// while the same least-squares adjustment without snooping is biased far beyond it.
#[test]
fn snooping_rejects_planted_gross_errors() {
    let sim = simulate_with(31, gross(0.02));
    let planted = &sim.truth.outliers;
    assert!(planted.len() >= 15, "{} planted", planted.len());
    let options = NetworkOptions {
        model: model(),
        ..NetworkOptions::default()
    };
    let r = adjust_network(&input(&sim), &options).unwrap();
    let report = r.snooping.as_ref().unwrap();
    let (missed, false_alarms) =
        common::misses_and_false_alarms(&sim, &r, 8.0 * sim.truth.noise_sigma_px);
    eprintln!(
        "{} planted, {} rejected in {} rounds, {missed} missed, {false_alarms} false; \
         critical value {:.2} (n = {}), tau s0 {:.3}, sigma0 {:.3} before, {:.4} after",
        planted.len(),
        r.rejected.len(),
        report.rounds,
        report.critical_value,
        report.num_tested,
        report.s0,
        report.sigma0_before,
        r.sigma0
    );
    // Every planted error is >= 17 sigma, far above the minimal detectable error (about
    // 7 sigma at the critical value ~28 and redundancy numbers ~0.8), so none may be missed.
    assert_eq!(missed, 0);
    // A false alarm has familywise probability 0.001 on clean data; a gross error can push a
    // neighbour over the threshold in an early round, so at most one is allowed.
    assert!(
        false_alarms <= 1,
        "{false_alarms} good observations rejected"
    );
    assert_eq!(report.test, SnoopingTest::Tau);
    assert_eq!(
        report.critical_value,
        familywise_critical_value(1e-3, report.num_tested)
    );
    for x in &r.rejected {
        assert!(x.test_value > x.critical_value, "{x:?}");
        let obs = &sim.observations.images[x.image_index];
        assert_eq!(obs.name, x.image);
        let p = obs.points.iter().find(|p| p.id == x.id).unwrap();
        assert_eq!(x.observed_px, [p.u, p.v]);
    }
    // The robust scale estimates the true noise (sigma0 = 1) to a few per cent (the median
    // of ~1400 Rayleigh lengths has a standard error of ~2%).
    assert!((report.s0 - 1.0).abs() < 0.1, "tau s0 {}", report.s0);
    assert!(report.sigma0_before > 5.0, "{}", report.sigma0_before);
    assert!(
        (r.sigma0 - 1.0).abs() < 4.0 * (0.5 / r.redundancy as f64).sqrt(),
        "sigma0 after snooping {}",
        r.sigma0
    );
    // The residuals listed are those the adjustment used: the rejected ones are left out.
    let used: usize = r.image_residuals(&input(&sim)).iter().map(Vec::len).sum();
    assert_eq!(used, r.num_image_points);

    let truth = true_camera();
    let free: Vec<usize> = (0..truth.params.len()).collect();
    let cov = r.intrinsics_covariance.as_ref().unwrap();
    let chi2 = intrinsics_chi2(&r.camera, cov, &truth, &free);
    let hi = chi_square_quantile(0.9995, free.len() as f64).unwrap();
    let no_snooping = NetworkOptions {
        snooping: false,
        ..options.clone()
    };
    let plain = adjust_network(&input(&sim), &no_snooping).unwrap();
    // The bias without snooping in units of the clean adjustment's precision.
    let chi2_plain = intrinsics_chi2(&plain.camera, cov, &truth, &free);
    eprintln!(
        "intrinsics chi2 vs truth (dof 8, 99.95% {hi:.1}): {chi2:.2} with snooping, \
         {chi2_plain:.1} without (sigma0 {:.2}); c error {:.3} / {:.3} px (sigma {:.3})",
        plain.sigma0,
        r.camera.params[0] - truth.params[0],
        plain.camera.params[0] - truth.params[0],
        r.intrinsics_sigma[0]
    );
    assert!(chi2 < hi, "intrinsics chi2 after snooping {chi2} > {hi}");
    assert!(chi2_plain > 10.0 * hi, "without snooping {chi2_plain}");
    assert!(plain.rejected.is_empty() && plain.snooping.is_none());
}

/// 5% planted gross errors (about 7 per image): the screening of the robust solution rejects
/// those the robust loss ignores (beyond 9 px here, 3 Cauchy scales: about 80% of the 5-30 px
/// errors) at once, so the least-squares rounds, one rejection per image each, handle only the
/// small ones: at most their largest per-image count plus the last round (which rejects
/// nothing) and one for a coupled pair, where one rejection per image and round would need
/// the largest per-image count of all the errors plus one. Nothing is missed and nothing good
/// is taken.
#[test]
fn screening_leaves_the_rounds_only_the_small_gross_errors() {
    let sim = simulate_with(33, gross(0.05));
    let planted = &sim.truth.outliers;
    let most_in_one_image = |min_px: f64, max_px: f64| {
        let mut per_image: std::collections::HashMap<&str, usize> = Default::default();
        for o in planted
            .iter()
            .filter(|o| o.error_px >= min_px && o.error_px <= max_px)
        {
            *per_image.entry(o.image.as_str()).or_default() += 1;
        }
        per_image.values().copied().max().unwrap_or(0)
    };
    let (most, most_small) = (most_in_one_image(0.0, 30.0), most_in_one_image(0.0, 9.0));
    let options = NetworkOptions {
        model: model(),
        ..NetworkOptions::default()
    };
    let r = adjust_network(&input(&sim), &options).unwrap();
    let report = r.snooping.as_ref().unwrap();
    let screened = r.rejected.iter().filter(|x| x.round == 0).count();
    let (missed, false_alarms) =
        common::misses_and_false_alarms(&sim, &r, 8.0 * sim.truth.noise_sigma_px);
    eprintln!(
        "{} planted (at most {most} in one image, {most_small} up to 9 px), {} rejected: {screened} by the \
         screening, the rest in {} rounds; {missed} missed, {false_alarms} false",
        planted.len(),
        r.rejected.len(),
        report.rounds
    );
    assert!(most >= 8, "{most}");
    assert_eq!(missed, 0);
    assert!(false_alarms <= 1, "{false_alarms}");
    let beyond_9px = planted.iter().filter(|o| o.error_px > 9.0).count();
    assert!(
        screened + 2 >= beyond_9px,
        "{screened} screened, {beyond_9px} beyond 9 px"
    );
    assert!(report.rounds <= most_small + 2, "{} rounds", report.rounds);
    assert!(report.rounds < most + 1, "{} rounds", report.rounds);
}

/// Clean networks: snooping rejects nothing. With the familywise alpha = 0.001 the expected
/// number of false rejections over these 4 captures is at most 4 * 0.001 = 0.004; two use the
/// tau test, two Baarda's with the true sigma asserted.
#[test]
fn snooping_keeps_every_observation_of_clean_networks() {
    for seed in 41..45 {
        let sim = simulate_with(seed, gross(0.0));
        let options = NetworkOptions {
            model: model(),
            snooping_test: if seed % 2 == 0 {
                SnoopingTest::Tau
            } else {
                SnoopingTest::Baarda
            },
            ..NetworkOptions::default()
        };
        let r = adjust_network(&input(&sim), &options).unwrap();
        let report = r.snooping.as_ref().unwrap();
        eprintln!(
            "seed {seed} {:?}: {} rejected, rounds {}, s0 {:.3}, sigma0 {:.4}",
            report.test,
            r.rejected.len(),
            report.rounds,
            report.s0,
            r.sigma0
        );
        assert!(r.rejected.is_empty(), "seed {seed}: {:?}", r.rejected);
        assert_eq!(report.rounds, 1);
        // Nothing rejected: the final adjustment is the first round's (re-solved with the
        // covariance from the converged point, so equal to the solver's tolerance).
        assert!((r.sigma0 / report.sigma0_before - 1.0).abs() < 1e-6);
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }
}

/// Model selection snoops once with the largest candidate and compares every candidate on
/// the cleaned observations; the chosen result lists the rejections.
#[test]
fn model_selection_snoops_before_the_model_table() {
    let sim = simulate_with(32, gross(0.02));
    let candidates: Vec<LensModel> = ["brown-k1", "brown-k2-p", "brown-k3-p"]
        .iter()
        .map(|n| LensModel::from_name(n).unwrap())
        .collect();
    assert_eq!(candidates[2], model());
    let s = select_network_model(
        &input(&sim),
        &NetworkOptions::default(),
        &candidates,
        &ModelRule::default(),
    )
    .unwrap();
    let (missed, false_alarms) =
        common::misses_and_false_alarms(&sim, &s.result, 8.0 * sim.truth.noise_sigma_px);
    eprintln!(
        "selection: {} planted, {} rejected, {missed} missed, {false_alarms} false; sigma0 {:?}",
        sim.truth.outliers.len(),
        s.result.rejected.len(),
        s.trials.iter().map(|t| t.sigma0).collect::<Vec<_>>()
    );
    assert_eq!(missed, 0);
    assert!(false_alarms <= 1);
    assert!(s.result.snooping.is_some());
    // Every candidate saw the same cleaned observations: the redundancies differ by exactly
    // the parameter counts, and the full model's sigma0 is that of clean data (1 within 4 of
    // its standard errors sqrt(1 / 2r) ~ 0.02).
    for t in &s.trials {
        assert_eq!(
            t.redundancy + t.num_intrinsics,
            s.trials[2].redundancy + s.trials[2].num_intrinsics,
            "{}",
            t.model.name()
        );
    }
    let full = s.trials[2].sigma0.unwrap();
    assert!((full - 1.0).abs() < 4.0 * (0.5 / s.trials[2].redundancy as f64).sqrt());
    // The cleaning is the full model's own snooping.
    let alone = adjust_network(&input(&sim), &NetworkOptions::default()).unwrap();
    assert_eq!(alone.rejected, s.result.rejected);
    assert_eq!(
        s.result.num_image_points,
        sim.observations.num_observations() - s.result.rejected.len()
    );
}

/// Bad snooping settings and hopeless data are errors that say what to change.
#[test]
fn snooping_settings_and_too_many_outliers_are_clear_errors() {
    let sim = simulate(15);
    let bad = NetworkOptions {
        snooping_alpha: 0.0,
        ..NetworkOptions::default()
    };
    let msg = adjust_network(&input(&sim), &bad).unwrap_err().to_string();
    assert!(msg.contains("snooping_alpha"), "{msg}");
    // Asserting a pixel sigma 10 times too small fails nearly every observation.
    let mut tight = input(&sim);
    tight.default_sigma_px = 0.03;
    let baarda = NetworkOptions {
        model: model(),
        snooping_test: SnoopingTest::Baarda,
        ..NetworkOptions::default()
    };
    match adjust_network(&tight, &baarda) {
        Err(e @ NetworkError::TooManyOutliers { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("pixel sigma"), "{msg}");
        }
        other => panic!("expected TooManyOutliers, got {other:?}"),
    }
}

/// All control in one plane and a single image seeing it: no focal length can be started
/// (Zhang's constraints need two tilted views), and the error says so and what to give.
#[test]
fn coplanar_control_in_one_image_is_a_clear_error() {
    let mut flat = spec(16, gross(0.0));
    flat.relief = 0.0;
    let mut sim = simulate_network(&flat).unwrap();
    sim.observations.images.truncate(1);
    let msg = adjust_network(&input(&sim), &NetworkOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("coplanar") && msg.contains("1 image") && msg.contains("initial camera"),
        "{msg}"
    );
}

/// Cross-validation of the network route: over captures, the halves' projection difference
/// has the mean square its prediction gives (E[rms^2] = predicted^2 when the model and sigmas
/// are right). Each ratio^2 scatters by about sqrt(2 / nu) with nu a few error modes, so the
/// mean of 10 lies within 0.4..1.8 unless the prediction is off by a factor of about 1.4 in
/// sigma.
#[test]
fn cross_validation_difference_matches_its_prediction() {
    use collinear_network::cross_validate_network;
    let runs: u64 = std::env::var("CV_RUNS").map_or(10, |v| v.parse().unwrap());
    let mut ratio2 = Vec::new();
    for seed in 0..runs {
        let sim = simulate(500 + seed);
        let options = NetworkOptions {
            model: model(),
            snooping: false,
            ..NetworkOptions::default()
        };
        let full = adjust_network(&input(&sim), &options).unwrap();
        let cv = cross_validate_network(&input(&sim), &options, &full, (16, 12), 0.05).unwrap();
        assert_eq!(cv.halves[0].len() + cv.halves[1].len(), 12);
        let predicted = cv.predicted_rms_px.unwrap();
        ratio2.push((cv.rms_px / predicted).powi(2));
    }
    let mean = ratio2.iter().sum::<f64>() / runs as f64;
    eprintln!("cross-validation: mean (rms / predicted)^2 = {mean:.3} over {runs} captures");
    assert!((0.4..1.8).contains(&mean), "{mean}: {ratio2:?}");
    // Too few images for two halves is an error that says so.
    let sim = simulate(600);
    let mut few = input(&sim);
    few.observations.images.truncate(5);
    let options = NetworkOptions {
        model: model(),
        snooping: false,
        ..NetworkOptions::default()
    };
    let full = adjust_network(&few, &options).unwrap();
    let err = cross_validate_network(&few, &options, &full, (16, 12), 0.05).unwrap_err();
    assert!(
        err.to_string().contains("at least 6 oriented images"),
        "{err}"
    );
}

/// The free network's intrinsics covariance against Monte Carlo: over 30 captures the sum of
/// the intrinsics' chi-square against the truth (8 dof each) is chi-square(240) when the
/// covariance is right (0.1% two-sided bounds). Measured 0.97 per dof; the same captures with
/// the noisy control held fixed give 1.33 (the survey's errors are then not in the
/// covariance), and free networks of only 6 of the 12 images 77 (c wanders by 50-300 px and
/// the bundle often stops at its iteration limit: such a network does not determine c).
#[test]
fn free_network_intrinsics_covariance_matches_monte_carlo() {
    let truth = true_camera();
    let free: Vec<usize> = (0..truth.params.len()).collect();
    let runs = 30;
    let mut sum = 0.0;
    for seed in 0..runs {
        let sim = simulate(800 + seed);
        let options = NetworkOptions {
            model: model(),
            control: ControlUse::FreeNetwork,
            snooping: false,
            ..NetworkOptions::default()
        };
        let r = adjust_network(&input(&sim), &options).unwrap();
        sum += intrinsics_chi2(
            &r.camera,
            r.intrinsics_covariance.as_ref().unwrap(),
            &truth,
            &free,
        );
    }
    let dof = 8.0 * runs as f64;
    let (lo, hi) = (
        chi_square_quantile(0.0005, dof).unwrap(),
        chi_square_quantile(0.9995, dof).unwrap(),
    );
    eprintln!("free network: intrinsics chi2 {sum:.1} on {dof} dof");
    assert!(sum > lo && sum < hi, "{sum} outside [{lo}, {hi}]");
}
