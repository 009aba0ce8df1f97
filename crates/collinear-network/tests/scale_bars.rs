//! Scale bars on simulated networks with known truth: a free network scaled by its bars has
//! the true size within the predicted sigma of the scale factor (Monte Carlo), and bars in a
//! controlled network check its lengths within their predicted sigmas.

mod common;

use collinear_calib::chi_square_quantile;
use collinear_camera::LensModel;
use collinear_geom::estimate_similarity;
use collinear_io::{PointRole, ScaleBar};
use collinear_network::{adjust_network, ControlUse, NetworkInput, NetworkOptions};
use collinear_sim::{simulate_network, NoiseSpec, Simulation};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

fn model() -> LensModel {
    LensModel::Brown {
        radial: 3,
        decentering: true,
        affinity: false,
    }
}

fn simulate(seed: u64) -> Simulation {
    simulate_network(&common::network_spec(
        seed,
        NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        },
    ))
    .unwrap()
}

fn true_xyz(sim: &Simulation, id: u32) -> Vector3<f64> {
    Vector3::from(sim.truth.points.iter().find(|p| p.id == id).unwrap().xyz)
}

/// Bars between free points 1.2-2.5 m apart (at most `count`, no point used twice), with
/// calibrated lengths drawn around the truth with `sigma_mm`.
fn bars(sim: &Simulation, count: usize, sigma_mm: f64, seed: u64) -> Vec<ScaleBar> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let free: Vec<u32> = sim
        .target
        .points
        .iter()
        .filter(|p| p.role == PointRole::Free)
        .map(|p| p.id)
        .collect();
    let mut used = std::collections::HashSet::new();
    let mut out = Vec::new();
    for (i, &a) in free.iter().enumerate() {
        for &b in &free[i + 1..] {
            let d = (true_xyz(sim, a) - true_xyz(sim, b)).norm();
            if out.len() < count && (1200.0..2500.0).contains(&d) && !used.contains(&a) {
                if used.contains(&b) {
                    continue;
                }
                used.insert(a);
                used.insert(b);
                let e: f64 = rng.sample(StandardNormal);
                out.push(ScaleBar {
                    from: a,
                    to: b,
                    length: d + sigma_mm * e,
                    sigma: Some(sigma_mm),
                });
            }
        }
    }
    assert_eq!(out.len(), count);
    out
}

fn input(sim: &Simulation, bars: Vec<ScaleBar>) -> NetworkInput {
    let mut target = sim.target.clone();
    target.scale_bars = bars;
    NetworkInput {
        observations: sim.observations.clone(),
        target,
        default_sigma_px: sim.truth.noise_sigma_px,
    }
}

fn options(control: ControlUse) -> NetworkOptions {
    NetworkOptions {
        model: model(),
        control,
        snooping: false,
        ..NetworkOptions::default()
    }
}

/// The scale of the adjusted network against the truth: the factor of the least-squares
/// similarity of the true points onto the adjusted ones (1 = the true size).
fn size_against_truth(sim: &Simulation, r: &collinear_network::NetworkResult) -> f64 {
    let (adjusted, truth): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = r
        .points
        .iter()
        .map(|p| (p.xyz, true_xyz(sim, p.id)))
        .unzip();
    estimate_similarity(&truth, &adjusted, None).unwrap().scale
}

/// One bar sets the scale exactly: the scaled bar has its calibrated length, and with no
/// redundancy there is no test.
#[test]
fn one_bar_scales_the_free_network_to_its_length() {
    let sim = simulate(21);
    let bar = bars(&sim, 1, 0.05, 1);
    let r = adjust_network(&input(&sim, bar.clone()), &options(ControlUse::FreeNetwork)).unwrap();
    let report = r.scale_bars.as_ref().unwrap();
    assert!(report.scale.is_some());
    assert_eq!(report.dof, 0);
    assert!(report.chi_square.is_none());
    let b = &report.bars[0];
    assert!((b.adjusted - bar[0].length).abs() < 1e-9 * bar[0].length);
    let find = |id: u32| r.points.iter().find(|p| p.id == id).unwrap().xyz;
    assert!(((find(bar[0].from) - find(bar[0].to)).norm() - bar[0].length).abs() < 1e-9 * 2e3);
    // The check points then test the bar's scale: a rigid motion onto control, not a
    // similarity.
    assert_eq!(r.check.as_ref().unwrap().surveyed_from_adjusted.scale, 1.0);
}

/// Monte Carlo over captures and bar errors: the scale factor's predicted sigma (bars' sigmas
/// and the network's precision of their lengths) matches the spread of the true size error.
/// The network's length precision dominates here (about 0.2 mm on 2 m against the bars'
/// 0.05 mm), so leaving it out would underpredict the spread several times over. The control's
/// scale on top of the bars' (`CheckAnalysis::control_scale`) is 1 within its and the bars'
/// sigmas, which the CLI's disagreement warning relies on.
#[test]
fn free_network_scale_sigma_matches_monte_carlo() {
    let runs = 40;
    let mut z2 = Vec::new();
    let mut rel = Vec::new();
    let mut chi2 = 0.0;
    let mut w2 = Vec::new();
    let mut control_z2 = Vec::new();
    for seed in 0..runs {
        let sim = simulate(100 + seed);
        let r = adjust_network(
            &input(&sim, bars(&sim, 3, 0.05, seed)),
            &options(ControlUse::FreeNetwork),
        )
        .unwrap();
        let report = r.scale_bars.as_ref().unwrap();
        let scale = report.scale.as_ref().unwrap();
        assert_eq!(report.dof, 2);
        // The bars alone would claim 1 / sqrt(sum L^2 / sigma^2), several times less.
        let bars_only = report
            .bars
            .iter()
            .map(|b| (b.adjusted / 0.05).powi(2))
            .sum::<f64>()
            .sqrt()
            .recip();
        assert!(
            scale.relative_sigma > 3.0 * bars_only,
            "{scale:?} vs {bars_only}"
        );
        chi2 += report.chi_square.unwrap();
        w2.extend(report.bars.iter().map(|b| b.normalised_residual.powi(2)));
        let error = size_against_truth(&sim, &r) - 1.0;
        z2.push((error / scale.relative_sigma).powi(2));
        rel.push(scale.relative_sigma);
        // The control's scale on top of the bars' (the CLI warns beyond 4 sigmas of both).
        let control = r.check.as_ref().unwrap().control_scale.unwrap();
        let sigma = control.sigma.hypot(scale.relative_sigma);
        control_z2.push(((control.factor - 1.0) / sigma).powi(2));
    }
    let mean_control_z2 = control_z2.iter().sum::<f64>() / runs as f64;
    eprintln!("control scale vs bars: mean z^2 {mean_control_z2:.3} over {runs} runs");
    assert!(
        mean_control_z2 > 0.42 && mean_control_z2 < 1.85,
        "{mean_control_z2}"
    );
    let mean_z2 = z2.iter().sum::<f64>() / runs as f64;
    let mean_rel = rel.iter().sum::<f64>() / runs as f64;
    eprintln!("scale: mean z^2 {mean_z2:.3} over {runs} runs, mean relative sigma {mean_rel:.2e}");
    // mean z^2 ~ chi2(40)/40 when the sigma is right: 99.9% two-sided bounds.
    assert!(mean_z2 > 0.42 && mean_z2 < 1.85, "mean z^2 {mean_z2}");
    // The bars' test: independent captures, each chi-square(2), so the sum is chi-square(80).
    let dof = 2.0 * runs as f64;
    let (lo, hi) = (
        chi_square_quantile(0.0005, dof).unwrap(),
        chi_square_quantile(0.9995, dof).unwrap(),
    );
    eprintln!("bars' chi-square sum {chi2:.1} on {dof} dof");
    assert!(chi2 > lo && chi2 < hi, "{chi2} outside [{lo}, {hi}]");
    // Each bar's w is N(0, 1) when the bars are right: the mean of w^2 over the 120 bars (three
    // per capture, correlated within it) lies near 1.
    let mean_w2 = w2.iter().sum::<f64>() / w2.len() as f64;
    eprintln!("bars' mean w^2 {mean_w2:.3} over {} bars", w2.len());
    assert!((0.6..1.5).contains(&mean_w2), "{mean_w2}");
}

/// Bars far more precise than the network (1 um against its ~0.2 mm on 2 m) reshape it: the
/// adjusted bars take their calibrated lengths to a few um, where scaling alone would leave
/// each at its own share of the network's error; and the intrinsics' covariance only shrinks.
#[test]
fn precise_bars_reshape_the_free_network() {
    let sim = simulate(25);
    let precise = bars(&sim, 3, 0.001, 5);
    let r = adjust_network(
        &input(&sim, precise.clone()),
        &options(ControlUse::FreeNetwork),
    )
    .unwrap();
    let plain =
        adjust_network(&input(&sim, Vec::new()), &options(ControlUse::FreeNetwork)).unwrap();
    let report = r.scale_bars.as_ref().unwrap();
    for b in &report.bars {
        eprintln!(
            "bar {}-{}: calibrated - adjusted {:+.4} mm (sigma {:.4}), w {:+.2}",
            b.from,
            b.to,
            b.calibrated - b.adjusted,
            b.residual_sigma,
            b.normalised_residual
        );
        assert!((b.calibrated - b.adjusted).abs() < 0.005, "{b:?}");
    }
    // Without the reshaping, the same bars' lengths disagree by the network's length errors:
    // the scaled plain network's bars differ from their calibrated lengths by far more.
    let s = report.scale.as_ref().unwrap().factor;
    let find = |res: &collinear_network::NetworkResult, id: u32| {
        res.points.iter().find(|p| p.id == id).unwrap().xyz
    };
    let worst_plain = precise
        .iter()
        .map(|b| (s * (find(&plain, b.from) - find(&plain, b.to)).norm() - b.length).abs())
        .fold(0.0, f64::max);
    eprintln!("scaling alone would leave up to {worst_plain:.4} mm");
    assert!(worst_plain > 0.02, "{worst_plain}");
    // The update's cost to the images: for bars this precise the whitened sum of squares of
    // the image residuals rises by sigma0^2 times the bars' chi-square (the update is the
    // smallest change, in the network's metric, that closes the bars); a wrong pose or
    // camera update would raise it more.
    let sum_sq = |res: &collinear_network::NetworkResult, bars: Vec<ScaleBar>| {
        res.image_residuals(&input(&sim, bars))
            .iter()
            .flatten()
            .map(|v| (v.residual_px / 0.3).norm_squared())
            .sum::<f64>()
    };
    let rise = sum_sq(&r, precise.clone()) - sum_sq(&plain, Vec::new());
    let predicted = r.sigma0.powi(2) * report.chi_square.unwrap();
    eprintln!("image sum of squares rises by {rise:.3}, predicted {predicted:.3}");
    assert!(
        (rise / predicted - 1.0).abs() < 0.1,
        "{rise} vs {predicted}"
    );
    let (reduced, full) = (
        r.intrinsics_covariance.as_ref().unwrap(),
        plain.intrinsics_covariance.as_ref().unwrap(),
    );
    for i in 0..reduced.nrows() {
        assert!(reduced[(i, i)] <= full[(i, i)] * (1.0 + 1e-9) && reduced[(i, i)] > 0.0);
    }
    // ... and the bars' shape information does reach the camera: c's variance drops.
    eprintln!("c variance ratio {:.4}", reduced[(0, 0)] / full[(0, 0)]);
    assert!(reduced[(0, 0)] < full[(0, 0)] * (1.0 - 1e-4));
}

/// With control fixing the scale, the bars are checks: each capture's chi-square of the bars
/// (the network's covariance of the lengths in the control datum, with their correlations,
/// plus the bars' sigmas) is chi-square(3), so the sum over independent captures is
/// chi-square(3 runs).
#[test]
fn bars_check_a_controlled_network() {
    let mut chi2 = 0.0;
    let mut passed = 0;
    let runs = 12;
    for seed in 0..runs {
        let sim = simulate(300 + seed);
        let r = adjust_network(
            &input(&sim, bars(&sim, 3, 0.05, seed)),
            &options(ControlUse::AsSurveyed),
        )
        .unwrap();
        let report = r.scale_bars.as_ref().unwrap();
        assert!(report.scale.is_none());
        assert_eq!(report.dof, 3);
        chi2 += report.chi_square.unwrap();
        passed += u64::from(report.passed == Some(true));
    }
    let dof = 3.0 * runs as f64;
    let (lo, hi) = (
        chi_square_quantile(0.0005, dof).unwrap(),
        chi_square_quantile(0.9995, dof).unwrap(),
    );
    eprintln!("controlled: bars' chi-square sum {chi2:.1} on {dof} dof, {passed}/{runs} passed");
    assert!(chi2 > lo && chi2 < hi, "{chi2} outside [{lo}, {hi}]");
}

/// A bar between two held control points without a sigma has no variance: it is left out of
/// the test with a warning that gives its residual, and the adjustment goes on.
#[test]
fn a_bar_between_held_control_points_is_left_out_of_the_test() {
    let sim = simulate(23);
    let control: Vec<u32> = sim
        .target
        .points
        .iter()
        .filter(|p| p.role == PointRole::Control)
        .map(|p| p.id)
        .take(2)
        .collect();
    let mut all = bars(&sim, 1, 0.05, 3);
    all.push(ScaleBar {
        from: control[0],
        to: control[1],
        length: (true_xyz(&sim, control[0]) - true_xyz(&sim, control[1])).norm(),
        sigma: None,
    });
    let r = adjust_network(&input(&sim, all), &options(ControlUse::Fixed)).unwrap();
    let report = r.scale_bars.as_ref().unwrap();
    assert_eq!((report.bars.len(), report.dof), (1, 1));
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains(&format!("{}-{}", control[0], control[1]))
                && w.contains("checks the")),
        "{:?}",
        r.warnings
    );
}

/// A bar whose end point was never adjusted is left out with a warning that names it.
#[test]
fn a_bar_on_an_unadjusted_point_is_reported() {
    let sim = simulate(22);
    let mut bar = bars(&sim, 1, 0.05, 2);
    let mut target_input = input(&sim, Vec::new());
    let lonely = 99_999;
    target_input.target.points.push(collinear_io::TargetPoint {
        id: lonely,
        xyz: [0.0; 3],
        sigma: None,
        role: PointRole::Free,
    });
    bar.push(ScaleBar {
        from: bar[0].from,
        to: lonely,
        length: 1000.0,
        sigma: None,
    });
    target_input.target.scale_bars = bar;
    let r = adjust_network(&target_input, &options(ControlUse::FreeNetwork)).unwrap();
    assert_eq!(r.scale_bars.as_ref().unwrap().bars.len(), 1);
    assert!(
        r.warnings.iter().any(|w| w.contains(&format!("-{lonely}"))),
        "{:?}",
        r.warnings
    );
}

/// Coded targets and a scale bar, no control at all: the free network starts from the
/// relative orientation of its best image pair (from a principal distance guessed from the
/// image size, 17% off here), the bars give it the true size within the predicted sigma (4
/// sigma: one capture), and the intrinsics agree with the truth within 4 of their sigmas.
/// Without `FreeNetwork` the same input has no datum, and the error says what to do.
#[test]
fn a_network_without_control_starts_from_relative_orientation() {
    let sim = simulate(24);
    let mut net = input(&sim, bars(&sim, 3, 0.05, 4));
    for p in &mut net.target.points {
        p.role = PointRole::Free;
        p.sigma = None;
    }
    let r = adjust_network(&net, &options(ControlUse::FreeNetwork)).unwrap();
    assert_eq!(r.images.len(), 12);
    assert_eq!(r.images_from_control, 0);
    assert!(r.check.is_none());
    let scale = r.scale_bars.as_ref().unwrap().scale.clone().unwrap();
    let error = size_against_truth(&sim, &r) - 1.0;
    eprintln!(
        "no control: size error {error:.2e}, predicted sigma {:.2e}; sigma0 {:.4}",
        scale.relative_sigma, r.sigma0
    );
    assert!(
        error.abs() < 4.0 * scale.relative_sigma,
        "{error} vs {scale:?}"
    );
    let truth = &sim.truth.cameras[0];
    for (i, name) in r.camera.model.param_names().iter().enumerate() {
        let t = truth.parameters[*name].as_f64().unwrap();
        assert!(
            (r.camera.params[i] - t).abs() < 4.0 * r.intrinsics_sigma[i],
            "{name}: {} vs {t} +- {}",
            r.camera.params[i],
            r.intrinsics_sigma[i]
        );
    }
    let err = adjust_network(&net, &options(ControlUse::AsSurveyed)).unwrap_err();
    assert!(err.to_string().contains("free network"), "{err}");
}

/// A bar whose calibrated length is absurd (1e12 mm) is still tested against the network, not
/// taken for a bar without variance: it fails loudly.
#[test]
fn an_absurd_bar_fails_the_test() {
    let sim = simulate(26);
    let mut bar = bars(&sim, 1, 0.01, 6);
    bar[0].length = 1e12;
    let r = adjust_network(&input(&sim, bar), &options(ControlUse::AsSurveyed)).unwrap();
    let report = r.scale_bars.as_ref().unwrap();
    assert_eq!(report.bars.len(), 1);
    assert_eq!(report.passed, Some(false));
    assert!(report.bars[0].normalised_residual > 1e6);
}

/// The relative start on a wide lens with strong distortion (the CLI's default simulated
/// network: f 768 px on 1280, k1 -0.18) from a principal distance guess 67% too long and no
/// control: the pair's homography test must not take the distortion-dominated errors for a
/// plane, and the bundle reaches the true c.
#[test]
fn a_wide_lens_without_control_starts_from_relative_orientation() {
    let camera = collinear_camera::Camera::new(
        LensModel::from_name("opencv5").unwrap(),
        vec![
            769.536, 768.0, 656.14, 470.86, -0.18, 0.05, 4e-4, -2.5e-4, -0.005,
        ],
        collinear_camera::ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap();
    let mut spec = common::network_spec(
        1,
        NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        },
    );
    spec.camera = camera;
    let sim = simulate_network(&spec).unwrap();
    let mut net = input(&sim, Vec::new());
    for p in &mut net.target.points {
        p.role = PointRole::Free;
        p.sigma = None;
    }
    let r = adjust_network(&net, &options(ControlUse::FreeNetwork)).unwrap();
    assert_eq!(r.images.len(), 12);
    let c = r.camera.params[0];
    assert!((c - 768.0).abs() < 0.01 * 768.0, "c {c}");
}
