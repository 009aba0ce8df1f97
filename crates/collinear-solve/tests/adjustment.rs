//! Solver tests on simulated networks with known truth.

mod common;

use collinear_geom::Rigid3;
use collinear_solve::testing::{debug_linearization, debug_step};
use collinear_solve::{
    solve, CovarianceRequest, Datum, IntrinsicsPrior, LinearSolverKind, Loss, PointPrior,
    PosePrior, Problem, SolveError, SolverOptions,
};
use common::{minimal_datum, renoise, scene};
use nalgebra::{DMatrix, DVector, Vector3};

fn full_params(p: &Problem) -> DVector<f64> {
    let mut v = Vec::new();
    for b in &p.intrinsics {
        v.extend(&b.camera.params);
    }
    for b in &p.poses {
        let r = b.cam_from_world.angle_axis();
        v.extend(r.iter());
        v.extend(b.cam_from_world.translation.iter());
    }
    for b in &p.points {
        v.extend(b.p_in_world.iter());
    }
    DVector::from_vec(v)
}

fn set_full_params(p: &mut Problem, x: &DVector<f64>) {
    let mut k = 0;
    for b in &mut p.intrinsics {
        for v in &mut b.camera.params {
            *v = x[k];
            k += 1;
        }
    }
    for b in &mut p.poses {
        let r = Vector3::new(x[k], x[k + 1], x[k + 2]);
        let t = Vector3::new(x[k + 3], x[k + 4], x[k + 5]);
        b.cam_from_world = Rigid3::from_angle_axis(&r, &t);
        k += 6;
    }
    for b in &mut p.points {
        b.p_in_world = Vector3::new(x[k], x[k + 1], x[k + 2]);
        k += 3;
    }
}

fn with_priors(mut p: Problem) -> Problem {
    let cam = &p.intrinsics[0].camera;
    p.intrinsics[0].prior = Some(IntrinsicsPrior {
        mean: cam.params.iter().map(|v| v + 0.01).collect(),
        sigma: vec![5.0, f64::INFINITY, 2.0, 0.1, 0.1],
    });
    p.poses[1].prior = Some(PosePrior {
        mean: p.poses[1].cam_from_world,
        sigma_rotation_rad: Vector3::new(0.01, 0.02, f64::INFINITY),
        sigma_translation: Vector3::new(0.05, 0.05, 0.05),
    });
    p.points[0].prior = Some(PointPrior {
        mean: p.points[0].p_in_world + Vector3::new(0.001, 0.0, -0.002),
        sigma: Vector3::new(0.01, 0.01, 0.02),
    });
    p
}

/// The analytic Jacobian (reprojection wrt intrinsics, pose, point; priors) equals central
/// finite differences of the residuals.
#[test]
fn jacobian_matches_finite_differences() {
    let s = scene(4, 12, 0.5, 3);
    let mut p = with_priors(s.start.clone());
    p.points[2].fixed[1] = true;
    p.intrinsics[0].fixed[2] = true;
    let (_, jac, _) = debug_linearization(&p, &Loss::Trivial).unwrap();
    let x0 = full_params(&p);
    // Fixed columns are zero by design; compare the free ones against differences.
    let fixed_cols = [2usize, 5 + 4 * 6 + 2 * 3 + 1];
    let mut worst = 0.0f64;
    for k in 0..x0.len() {
        let h = 1e-6 * x0[k].abs().max(1.0);
        let mut xp = x0.clone();
        let mut xm = x0.clone();
        xp[k] += h;
        xm[k] -= h;
        let mut pp = p.clone();
        set_full_params(&mut pp, &xp);
        let mut pm = p.clone();
        set_full_params(&mut pm, &xm);
        let (rp, _, _) = debug_linearization(&pp, &Loss::Trivial).unwrap();
        let (rm, _, _) = debug_linearization(&pm, &Loss::Trivial).unwrap();
        let fd = (rp - rm) / (2.0 * h);
        if fixed_cols.contains(&k) {
            assert_eq!(jac.column(k).amax(), 0.0);
            continue;
        }
        let err = (jac.column(k) - &fd).amax() / (1.0 + fd.amax());
        worst = worst.max(err);
        assert!(err < 1e-6, "column {k}: relative error {err:e}");
    }
    eprintln!("worst relative Jacobian error {worst:e}");
}

/// With a robust loss the corrected residuals and Jacobian give the exact gradient of the
/// robust cost.
#[test]
fn robust_gradient_matches_finite_differences() {
    let s = scene(4, 12, 0.5, 4);
    let mut p = s.start.clone();
    p.observations[3].px.x += 30.0;
    for loss in [
        Loss::Huber(1.0),
        Loss::Cauchy(1.0),
        Loss::SoftL1(1.0),
        Loss::Tukey(40.0),
    ] {
        let (r, jac, _) = debug_linearization(&p, &loss).unwrap();
        let g = jac.transpose() * r;
        let x0 = full_params(&p);
        for k in (0..x0.len()).step_by(3) {
            let h = 1e-6 * x0[k].abs().max(1.0);
            let mut xp = x0.clone();
            let mut xm = x0.clone();
            xp[k] += h;
            xm[k] -= h;
            let mut pp = p.clone();
            set_full_params(&mut pp, &xp);
            let mut pm = p.clone();
            set_full_params(&mut pm, &xm);
            let cp = debug_linearization(&pp, &loss).unwrap().2;
            let cm = debug_linearization(&pm, &loss).unwrap().2;
            let fd = (cp - cm) / (2.0 * h);
            assert!(
                (g[k] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "{loss:?} {k}: {} vs {fd}",
                g[k]
            );
        }
    }
}

/// Dense-, sparse- and iterative-Schur steps equal the step of the full damped normal
/// equations solved densely.
#[test]
fn schur_steps_match_dense_reference() {
    let s = scene(5, 25, 0.5, 5);
    let mut p = with_priors(s.start.clone());
    p.points[3].fixed = [true; 3];
    p.points[4].fixed[0] = true;
    p.intrinsics[0].fixed[1] = true;
    minimal_datum(&mut p);
    let lambda = 1e-3;
    let (r, jac, _) = debug_linearization(&p, &Loss::Trivial).unwrap();
    let mut n = jac.transpose() * &jac;
    let g = jac.transpose() * r;
    for k in 0..n.nrows() {
        if jac.column(k).amax() == 0.0 {
            n[(k, k)] = 1.0;
        }
        let d = n[(k, k)].clamp(1e-6, 1e32);
        n[(k, k)] += lambda * d;
    }
    let reference = n.cholesky().unwrap().solve(&(-g));
    for kind in [
        LinearSolverKind::DenseSchur,
        LinearSolverKind::SparseSchur,
        LinearSolverKind::IterativeSchur,
    ] {
        let opts = SolverOptions {
            linear_solver: kind,
            pcg_tolerance: 1e-14,
            pcg_max_iterations: 2000,
            ..Default::default()
        };
        let dx = debug_step(&p, &opts, lambda).unwrap();
        let rel = (&dx - &reference).norm() / reference.norm();
        eprintln!("{kind:?}: relative step difference {rel:e}");
        assert!(rel < 1e-8, "{kind:?}: {rel:e}");
    }
}

fn solve_ok(p: &mut Problem, opts: &SolverOptions) -> collinear_solve::Summary {
    let s = solve(p, opts).unwrap();
    assert!(s.termination.converged(), "{}", s.full_report());
    s
}

/// The adjustment recovers the truth within its predicted uncertainty, with sigma0 ~ 1.
#[test]
fn recovers_truth_within_uncertainty() {
    let s = scene(8, 60, 0.5, 6);
    let mut p = s.start.clone();
    // Datum at the true values, so that the estimate is comparable with the truth.
    p.poses[0] = s.truth.poses[0].clone();
    p.poses[1] = s.truth.poses[1].clone();
    minimal_datum(&mut p);
    let opts = SolverOptions {
        function_tolerance: 1e-12,
        covariance: CovarianceRequest {
            intrinsics: true,
            poses: vec![3],
            points: vec![7],
        },
        ..Default::default()
    };
    let summary = solve_ok(&mut p, &opts);
    eprintln!("{}", summary.full_report());
    let cov = summary.covariance.as_ref().unwrap();
    let ci = cov.a_posteriori(cov.intrinsics[0].as_ref().unwrap());
    for k in 0..5 {
        let err = p.intrinsics[0].camera.params[k] - common::TRUE_INTRINSICS[k];
        let sd = ci[(k, k)].sqrt();
        assert!(err.abs() < 4.0 * sd, "param {k}: error {err} vs sigma {sd}");
    }
    let (_, cp) = cov.points[0];
    let e = p.points[7].p_in_world - s.truth.points[7].p_in_world;
    for k in 0..3 {
        assert!(e[k].abs() < 4.0 * (cp[(k, k)] * cov.sigma0_squared).sqrt());
    }
    assert!(
        (summary.sigma0 - 1.0).abs() < 0.1,
        "sigma0 {}",
        summary.sigma0
    );
    assert!(summary.chi2.unwrap().passes);
    assert!(summary.final_cost < summary.initial_cost);
}

/// Monte Carlo: empirical standard deviations of c, K1 and a point coordinate agree with the
/// predicted ones within 15% (200 noise draws).
#[test]
fn monte_carlo_uncertainty() {
    let base = scene(8, 40, 1.0, 7);
    let draws = 200;
    let mut est: Vec<[f64; 3]> = Vec::new();
    let mut pred = [0.0f64; 3];
    for d in 0..draws {
        let s = renoise(&base, 1000 + d);
        let mut p = s.start.clone();
        p.poses[0] = s.truth.poses[0].clone();
        p.poses[1] = s.truth.poses[1].clone();
        minimal_datum(&mut p);
        let opts = SolverOptions {
            function_tolerance: 1e-10,
            threads: 1,
            covariance: CovarianceRequest {
                intrinsics: true,
                poses: vec![],
                points: vec![5],
            },
            ..Default::default()
        };
        let summary = solve_ok(&mut p, &opts);
        let cov = summary.covariance.unwrap();
        // A priori covariance (sigma known): the predicted spread.
        let ci = cov.intrinsics[0].clone().unwrap();
        pred[0] += ci[(0, 0)] / draws as f64;
        pred[1] += ci[(3, 3)] / draws as f64;
        pred[2] += cov.points[0].1[(2, 2)] / draws as f64;
        est.push([
            p.intrinsics[0].camera.params[0],
            p.intrinsics[0].camera.params[3],
            p.points[5].p_in_world.z,
        ]);
    }
    for k in 0..3 {
        let mean = est.iter().map(|e| e[k]).sum::<f64>() / draws as f64;
        let var = est.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (draws as f64 - 1.0);
        let ratio = var.sqrt() / pred[k].sqrt();
        eprintln!("quantity {k}: empirical/predicted sd = {ratio:.3}");
        assert!((ratio - 1.0).abs() < 0.15, "quantity {k}: ratio {ratio}");
    }
}

/// Free network: the inner-constraint covariance of the intrinsics equals the minimal-datum
/// one and the pseudo-inverse of the full normal matrix; the solution is invariant to a
/// similarity transform of the initial values.
#[test]
fn free_network_inner_constraints() {
    let s = scene(6, 40, 0.5, 8);
    let opts = SolverOptions {
        function_tolerance: 1e-14,
        parameter_tolerance: 1e-14,
        gradient_tolerance: 1e-12,
        datum: Datum::InnerConstraints,
        covariance: CovarianceRequest {
            intrinsics: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut free = s.start.clone();
    let sf = solve_ok(&mut free, &opts);
    let c_free = sf.covariance.unwrap().intrinsics[0].clone().unwrap();
    // Minimal datum.
    let mut minimal = s.start.clone();
    minimal_datum(&mut minimal);
    let om = SolverOptions {
        datum: Datum::AsGiven,
        ..opts.clone()
    };
    let sm = solve_ok(&mut minimal, &om);
    let c_min = sm.covariance.unwrap().intrinsics[0].clone().unwrap();
    let rel = (&c_free - &c_min).norm() / c_min.norm();
    eprintln!("inner vs minimal intrinsics covariance: {rel:e}");
    assert!(rel < 1e-6, "{rel:e}");
    assert!((sf.final_cost - sm.final_cost).abs() < 1e-8 * sm.final_cost);
    // Pseudo-inverse of the full normal matrix at the solution.
    let (_, jac, _) = debug_linearization(&free, &Loss::Trivial).unwrap();
    let n = jac.transpose() * &jac;
    let pinv = n.clone().pseudo_inverse(1e-9 * n.norm()).unwrap();
    let c_pinv = pinv.view((0, 0), (5, 5)).clone_owned();
    let rel = (&c_free - &c_pinv).norm() / c_pinv.norm();
    eprintln!("inner vs pseudo-inverse intrinsics covariance: {rel:e}");
    assert!(rel < 1e-5, "{rel:e}");
    // Similarity of the initial values: same intrinsics, points transformed.
    let sim = collinear_geom::Similarity3::new(
        2.5,
        collinear_geom::rotation::angle_axis_to_matrix(&Vector3::new(0.3, -0.2, 0.5)),
        Vector3::new(10.0, -4.0, 2.0),
    );
    let mut moved = s.start.clone();
    for pt in &mut moved.points {
        pt.p_in_world = sim.apply(&pt.p_in_world);
    }
    for ps in &mut moved.poses {
        let r2 = ps.cam_from_world.rotation * sim.rotation.transpose();
        let t2 = ps.cam_from_world.translation * sim.scale - r2 * sim.translation;
        ps.cam_from_world = Rigid3::new(r2, t2);
    }
    solve_ok(&mut moved, &opts);
    let dk = DVector::from_vec(moved.intrinsics[0].camera.params.clone())
        - DVector::from_vec(free.intrinsics[0].camera.params.clone());
    assert!(dk.amax() < 1e-6, "intrinsics moved by {}", dk.amax());
    for (a, b) in moved.points.iter().zip(&free.points) {
        let d = (a.p_in_world - sim.apply(&b.p_in_world)).norm();
        assert!(d < 1e-6 * sim.scale, "point differs by {d}");
    }
}

/// 5% gross outliers: robust losses stay at the clean solution (intrinsics within 1 sigma,
/// points all within 2 sigma, their median below 0.4 sigma), the trivial loss does not.
#[test]
fn robust_losses_resist_outliers() {
    let s = scene(8, 60, 0.5, 9);
    let mut clean = s.start.clone();
    minimal_datum(&mut clean);
    let opts = SolverOptions {
        covariance: CovarianceRequest {
            intrinsics: true,
            ..Default::default()
        },
        function_tolerance: 1e-10,
        ..Default::default()
    };
    let sc = solve_ok(&mut clean, &opts);
    let cov = sc.covariance.unwrap();
    let sd: Vec<f64> = (0..5)
        .map(|k| cov.a_posteriori(cov.intrinsics[0].as_ref().unwrap())[(k, k)].sqrt())
        .collect();
    let mut dirty = s.start.clone();
    minimal_datum(&mut dirty);
    let n = dirty.observations.len();
    let mut state = 12345u64;
    for k in (0..n).step_by(20) {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mag = 20.0 + 30.0 * ((state >> 33) as f64 / (1u64 << 31) as f64);
        let ang = (state & 0xffff) as f64;
        dirty.observations[k].px += nalgebra::Vector2::new(mag * ang.cos(), mag * ang.sin());
    }
    // Point standard deviations of the clean solution, for the point check below.
    let stats = collinear_solve::Statistics::new(&clean, &opts).unwrap();
    let s0 = stats.sigma0();
    let point_sd: Vec<Vector3<f64>> = (0..clean.points.len())
        .map(|i| {
            let c = stats
                .covariance(&[collinear_solve::BlockId::Point(i)])
                .unwrap();
            Vector3::new(c[(0, 0)], c[(1, 1)], c[(2, 2)]).map(|v| s0 * v.sqrt())
        })
        .collect();
    let dist = |p: &Problem| -> f64 {
        (0..5)
            .map(|k| {
                ((p.intrinsics[0].camera.params[k] - clean.intrinsics[0].camera.params[k]) / sd[k])
                    .abs()
            })
            .fold(0.0, f64::max)
    };
    // Largest point deviation from the clean solution in units of its sigma, and the median.
    let point_dist = |p: &Problem| -> (f64, f64) {
        let mut d: Vec<f64> = p
            .points
            .iter()
            .zip(&clean.points)
            .zip(&point_sd)
            .flat_map(|((a, b), sd)| {
                let e = a.p_in_world - b.p_in_world;
                (0..3).map(move |k| (e[k] / sd[k]).abs())
            })
            .collect();
        d.sort_by(|a, b| a.total_cmp(b));
        (d[d.len() - 1], d[d.len() / 2])
    };
    let mut trivial = dirty.clone();
    solve(&mut trivial, &opts).unwrap();
    let d_trivial = dist(&trivial);
    let (pmax_trivial, pmed_trivial) = point_dist(&trivial);
    eprintln!("trivial loss: {d_trivial:.1} sigma from the clean solution; points: max {pmax_trivial:.1}, median {pmed_trivial:.2} sigma");
    assert!(d_trivial > 3.0);
    for loss in [
        Loss::Huber(1.0),
        Loss::Cauchy(1.0),
        Loss::SoftL1(1.0),
        Loss::Tukey(5.0),
    ] {
        let mut p = dirty.clone();
        // Tukey needs a start near the solution: start it from the Cauchy estimate path.
        let o = SolverOptions {
            loss,
            ..opts.clone()
        };
        solve(&mut p, &o).unwrap();
        let d = dist(&p);
        let (pmax, pmed) = point_dist(&p);
        eprintln!(
            "{loss:?}: {d:.2} sigma from the clean solution; points: max {pmax:.2}, median {pmed:.2} sigma"
        );
        assert!(d < 1.0, "{loss:?}: {d}");
        assert!(pmax < 2.0 && pmed < 0.4, "{loss:?}: points {pmax} {pmed}");
    }
}

/// Results do not depend on the thread count.
#[test]
fn thread_count_does_not_change_the_result() {
    let s = scene(6, 40, 0.5, 10);
    let mut runs = Vec::new();
    for threads in [1, 2, 3] {
        for kind in [LinearSolverKind::SparseSchur, LinearSolverKind::DenseSchur] {
            let mut p = s.start.clone();
            minimal_datum(&mut p);
            let o = SolverOptions {
                threads,
                linear_solver: kind,
                ..Default::default()
            };
            let summary = solve_ok(&mut p, &o);
            runs.push((summary.final_cost, p.intrinsics[0].camera.params.clone()));
        }
    }
    for r in &runs[1..] {
        assert!((r.0 - runs[0].0).abs() <= 1e-12 * runs[0].0);
        for (a, b) in r.1.iter().zip(&runs[0].1) {
            assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0));
        }
    }
}

/// The row-group Schur assembly (used when S is too large for point-major copies) gives the
/// same solution as the point-major one, with fixed intrinsics compacted out and a robust loss.
#[test]
fn row_major_assembly_matches_point_major() {
    let s = scene(6, 40, 0.5, 12);
    let mut runs = Vec::new();
    for row_major in [false, true] {
        for kind in [
            LinearSolverKind::SparseSchur,
            LinearSolverKind::IterativeSchur,
        ] {
            let mut p = s.start.clone();
            p.intrinsics[0].fixed[1] = true;
            p.intrinsics[0].fixed[2] = true;
            minimal_datum(&mut p);
            let o = SolverOptions {
                threads: 2,
                linear_solver: kind,
                loss: Loss::Huber(1.0),
                pcg_tolerance: 1e-12,
                ..Default::default()
            };
            let summary = if row_major {
                collinear_solve::testing::solve_row_major(&mut p, &o).unwrap()
            } else {
                solve(&mut p, &o).unwrap()
            };
            assert!(summary.termination.converged(), "{}", summary.full_report());
            runs.push((summary.final_cost, p.intrinsics[0].camera.params.clone()));
        }
    }
    for r in &runs[1..] {
        assert!(
            (r.0 - runs[0].0).abs() <= 1e-9 * runs[0].0,
            "{} vs {}",
            r.0,
            runs[0].0
        );
        for (a, b) in r.1.iter().zip(&runs[0].1) {
            assert!((a - b).abs() <= 1e-7 * a.abs().max(1.0), "{a} vs {b}");
        }
    }
    // Pinned intrinsics stay exactly where they were.
    assert_eq!(runs[0].1[1], s.start.intrinsics[0].camera.params[1]);
    assert_eq!(runs[0].1[2], s.start.intrinsics[0].camera.params[2]);
}

/// The row-group Schur assembly of large reduced systems splits the rows into a number of
/// groups that follows the thread count (4, 8 and 12 of the 13 camera blocks here, one of
/// them the shared intrinsics that every point touches); every entry of S still receives its
/// terms in point order, so the solution is the same bit for bit.
#[test]
fn row_group_assembly_does_not_depend_on_the_thread_count() {
    let s = scene(12, 60, 0.5, 13);
    let mut runs = Vec::new();
    for threads in [1, 2, 3] {
        let mut p = s.start.clone();
        minimal_datum(&mut p);
        let o = SolverOptions {
            threads,
            linear_solver: LinearSolverKind::SparseSchur,
            ..Default::default()
        };
        let summary = collinear_solve::testing::solve_row_major(&mut p, &o).unwrap();
        assert!(summary.termination.converged(), "{}", summary.full_report());
        let poses: Vec<_> = p.poses.iter().map(|b| b.cam_from_world).collect();
        runs.push((
            summary.final_cost,
            p.intrinsics[0].camera.params.clone(),
            poses,
        ));
    }
    for r in &runs[1..] {
        assert_eq!(
            r.0.to_bits(),
            runs[0].0.to_bits(),
            "{} vs {}",
            r.0,
            runs[0].0
        );
        assert_eq!(r.1, runs[0].1);
        assert_eq!(r.2, runs[0].2);
    }
}

/// All three linear solvers converge to the same solution.
#[test]
fn linear_solvers_agree_on_the_solution() {
    let s = scene(6, 40, 0.5, 11);
    let mut costs = Vec::new();
    for kind in [
        LinearSolverKind::DenseSchur,
        LinearSolverKind::SparseSchur,
        LinearSolverKind::IterativeSchur,
    ] {
        let mut p = s.start.clone();
        minimal_datum(&mut p);
        let o = SolverOptions {
            linear_solver: kind,
            function_tolerance: 1e-12,
            ..Default::default()
        };
        let summary = solve_ok(&mut p, &o);
        costs.push(summary.final_cost);
    }
    for c in &costs {
        assert!((c - costs[0]).abs() < 1e-8 * costs[0], "{costs:?}");
    }
}

/// Bad input gets typed errors that name the block.
#[test]
fn bad_input_is_reported() {
    let s = scene(4, 12, 0.5, 12);
    let opts = SolverOptions::default();
    let mut p = s.start.clone();
    p.points[3].p_in_world.x = f64::NAN;
    assert!(
        matches!(solve(&mut p, &opts), Err(SolveError::InvalidInput { ref what, .. }) if what.contains("point 3"))
    );
    let mut p = s.start.clone();
    p.observations[2].pose = 99;
    assert!(matches!(
        solve(&mut p, &opts),
        Err(SolveError::UnknownIndex {
            observation: 2,
            what: "pose",
            ..
        })
    ));
    let mut p = s.start.clone();
    let o = p.observations[5].clone();
    let c = p.poses[o.pose].cam_from_world.center();
    let x = p.points[o.point].p_in_world;
    p.points[o.point].p_in_world = c + (c - x);
    assert!(matches!(
        solve(&mut p, &opts),
        Err(SolveError::NotProjectable { point, .. }) if point == o.point
    ));
    let mut p = s.start.clone();
    p.observations[0].sigma_px = 0.0;
    assert!(solve(&mut p, &opts).is_err());
    // Free network without datum.
    let mut p = s.start.clone();
    let err = solve(&mut p, &opts).unwrap_err();
    eprintln!("{err}");
    match err {
        SolveError::RankDeficient { details, .. } => {
            assert!(details.contains("7 similarity direction"), "{details}")
        }
        e => panic!("unexpected {e}"),
    }
    // Only pose 0 fixed: the scale stays free.
    let mut p = s.start.clone();
    p.poses[0].fixed = [true; 6];
    let err = solve(&mut p, &opts).unwrap_err();
    eprintln!("{err}");
    assert!(
        matches!(err, SolveError::RankDeficient { ref details, .. } if details.contains("1 similarity direction") && details.contains("scale"))
    );
    // A point seen once.
    let mut p = s.start.clone();
    minimal_datum(&mut p);
    let keep = p.observations.iter().position(|o| o.point == 4).unwrap();
    let mut k = 0;
    p.observations.retain(|o| {
        k += 1;
        o.point != 4 || k - 1 == keep
    });
    let err = solve(&mut p, &opts).unwrap_err();
    assert!(
        matches!(err, SolveError::RankDeficient { ref blocks, .. } if blocks == &vec![collinear_solve::BlockId::Point(4)]),
        "{err}"
    );
    // Bad options.
    let bad = SolverOptions {
        function_tolerance: -1.0,
        ..Default::default()
    };
    assert!(matches!(
        bad.validate(),
        Err(SolveError::InvalidOption {
            option: "function_tolerance",
            ..
        })
    ));
    let _ = DMatrix::<f64>::zeros(1, 1);
}
