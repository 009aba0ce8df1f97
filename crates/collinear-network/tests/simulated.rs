//! Network adjustment on simulated convergent networks with known truth: the estimated
//! intrinsics and check points must agree with the truth within their predicted precision.

use collinear_calib::chi_square_quantile;
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_network::{adjust_network, ControlUse, NetworkInput, NetworkOptions};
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
    Camera::new(
        model(),
        vec![2400.0, 1010.0, 740.0, -0.12, 0.05, 0.0, 2e-4, -1e-4],
        ImageSize {
            width: 2000,
            height: 1500,
        },
    )
    .unwrap()
}

fn simulate(seed: u64) -> Simulation {
    simulate_network(&NetworkSpec {
        camera: true_camera(),
        units: "mm".into(),
        num_points: 120,
        extent: [3000.0, 2000.0],
        relief: 600.0,
        num_stations: 12,
        distance: 4000.0,
        elevation_deg: 45.0,
        rolls: true,
        num_control: 8,
        num_check: 8,
        survey_sigma: 0.3,
        free_approx_sigma: 50.0,
        noise: NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        },
        seed,
    })
    .unwrap()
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

/// 2% gross errors (5-30 px): initialisation (RANSAC resection, robust first stage) still
/// converges and a robust final stage keeps the intrinsics within their predicted sigmas.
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
    let plain = adjust_network(&input(&spec_sim), &NetworkOptions::default()).unwrap();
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
