//! Statistics at convergence: covariance of any blocks through the Schur complement against
//! dense references, by Monte Carlo, in a free network, and the residual tests.

mod common;

use collinear_geom::rotation::skew;
use collinear_solve::testing::debug_linearization;
use collinear_solve::{
    solve, BlockId, CovarianceRequest, Datum, Loss, PointPrior, PosePrior, Problem, SolveError,
    SolverOptions, Statistics,
};
use common::{minimal_datum, renoise, scene};
use nalgebra::{DMatrix, DVector, Vector2, Vector3};

fn opts(datum: Datum) -> SolverOptions {
    SolverOptions {
        function_tolerance: 1e-14,
        parameter_tolerance: 1e-14,
        gradient_tolerance: 1e-12,
        max_iterations: 100,
        datum,
        ..Default::default()
    }
}

fn solved(p: &mut Problem, o: &SolverOptions) {
    let s = solve(p, o).unwrap();
    assert!(s.termination.converged(), "{}", s.full_report());
}

/// Offsets of the blocks in the full layout of `debug_linearization`.
fn offset(p: &Problem, id: BlockId) -> usize {
    let ni: usize = p.intrinsics.iter().map(|b| b.camera.params.len()).sum();
    match id {
        BlockId::Intrinsics(i) => p.intrinsics[..i]
            .iter()
            .map(|b| b.camera.params.len())
            .sum(),
        BlockId::Pose(i) => ni + 6 * i,
        BlockId::Point(i) => ni + 6 * p.poses.len() + 3 * i,
    }
}

fn size(p: &Problem, id: BlockId) -> usize {
    match id {
        BlockId::Intrinsics(i) => p.intrinsics[i].camera.params.len(),
        BlockId::Pose(_) => 6,
        BlockId::Point(_) => 3,
    }
}

/// The full-layout indices of `blocks`, in order.
fn full_indices(p: &Problem, blocks: &[BlockId]) -> Vec<usize> {
    blocks
        .iter()
        .flat_map(|&b| (0..size(p, b)).map(move |k| (b, k)))
        .map(|(b, k)| offset(p, b) + k)
        .collect()
}

/// Dense inverse of the normal matrix over the parameters with a nonzero Jacobian column,
/// scattered back into the full layout (zero rows and columns for fixed parameters).
fn dense_covariance(jac: &DMatrix<f64>) -> DMatrix<f64> {
    let n = jac.ncols();
    let free: Vec<usize> = (0..n).filter(|&c| jac.column(c).amax() > 0.0).collect();
    let jf = DMatrix::from_fn(jac.nrows(), free.len(), |r, c| jac[(r, free[c])]);
    let inv = (jf.transpose() * &jf).try_inverse().unwrap();
    let mut out = DMatrix::zeros(n, n);
    for (a, &i) in free.iter().enumerate() {
        for (b, &j) in free.iter().enumerate() {
            out[(i, j)] = inv[(a, b)];
        }
    }
    out
}

fn sub(m: &DMatrix<f64>, idx: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(idx.len(), idx.len(), |r, c| m[(idx[r], idx[c])])
}

fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

/// Joint covariance of intrinsics, poses and points (with all cross blocks), from the Schur
/// complement, equals the dense inverse of the full normal matrix; with priors and a fixed
/// intrinsic parameter too. The summary's covariance agrees.
#[test]
fn block_covariance_matches_dense_inverse() {
    let s = scene(5, 25, 0.5, 21);
    let mut p = s.start.clone();
    minimal_datum(&mut p);
    p.intrinsics[0].fixed[2] = true;
    p.poses[3].prior = Some(PosePrior {
        mean: p.poses[3].cam_from_world,
        sigma_rotation_rad: Vector3::new(0.01, f64::INFINITY, 0.02),
        sigma_translation: Vector3::new(0.05, 0.05, f64::INFINITY),
    });
    p.points[4].prior = Some(PointPrior {
        mean: p.points[4].p_in_world,
        sigma: Vector3::new(0.01, 0.01, 0.02),
    });
    let mut o = opts(Datum::AsGiven);
    o.covariance = CovarianceRequest {
        intrinsics: true,
        poses: vec![2],
        points: vec![7],
    };
    let summary = solve(&mut p, &o).unwrap();
    let stats = Statistics::new(&p, &o).unwrap();
    let blocks = [
        BlockId::Intrinsics(0),
        BlockId::Pose(1),
        BlockId::Point(7),
        BlockId::Pose(2),
        BlockId::Point(4),
        BlockId::Point(11),
        BlockId::Pose(0),
    ];
    let c = stats.covariance(&blocks).unwrap();
    let (_, jac, _) = debug_linearization(&p, &Loss::Trivial).unwrap();
    let dense = sub(&dense_covariance(&jac), &full_indices(&p, &blocks));
    let r = rel(&c, &dense);
    eprintln!("Schur block covariance vs dense inverse: {r:e}");
    assert!(r < 1e-9, "{r:e}");
    // The sparse factorisation of S gives the same blocks.
    let os = SolverOptions {
        dense_max_camera_params: 0,
        ..o.clone()
    };
    let sparse = Statistics::new(&p, &os)
        .unwrap()
        .covariance(&blocks)
        .unwrap();
    assert!(
        rel(&sparse, &dense) < 1e-9,
        "sparse: {:e}",
        rel(&sparse, &dense)
    );
    // Fixed parameters: zero rows (cy of the intrinsics, all of pose 0).
    assert_eq!(c[(2, 2)], 0.0);
    assert!(c.view((5 + 6 + 3 + 6 + 3 + 3, 0), (6, c.ncols())).amax() == 0.0);
    // The summary's blocks are the same numbers.
    let cov = summary.covariance.unwrap();
    let ci = cov.intrinsics[0].clone().unwrap();
    assert!(rel(&ci, &c.view((0, 0), (5, 5)).clone_owned()) < 1e-9);
    let cp = DMatrix::from_fn(3, 3, |r, k| cov.points[0].1[(r, k)]);
    assert!(rel(&cp, &c.view((11, 11), (3, 3)).clone_owned()) < 1e-9);
    // sigma0 and redundancy are those of the summary.
    assert_eq!(stats.redundancy(), summary.redundancy);
    assert!((stats.sigma0() - summary.sigma0).abs() < 1e-9 * summary.sigma0);
    // Bad index.
    assert!(stats.covariance(&[BlockId::Point(999)]).is_err());
}

/// Monte Carlo (200 noise draws): empirical standard deviations of quantities that need the
/// cross covariances (camera-camera, camera-point, point-point) agree with the predicted ones
/// within 15%. The noise is 0.3 px: at 1 px this weak 8-image network is visibly nonlinear
/// (Gauss-Newton converges linearly at a rate of about 0.15, and the empirical spreads exceed
/// the linear prediction by 8-18%).
#[test]
fn monte_carlo_cross_covariance() {
    let base = scene(8, 40, 0.3, 22);
    let draws = 200;
    let blocks = [
        BlockId::Intrinsics(0),
        BlockId::Pose(3),
        BlockId::Point(5),
        BlockId::Point(9),
    ];
    // Quantities: f + tz(pose 3) (camera-camera), tx(pose 3) + z(point 5) (camera-point),
    // distance point 5 - point 9 (point-point), x(point 9) - cx.
    let quantities = |p: &Problem| -> (Vec<f64>, Vec<DVector<f64>>) {
        let k = &p.intrinsics[0].camera.params;
        let t = p.poses[3].cam_from_world.translation;
        let (a, b) = (p.points[5].p_in_world, p.points[9].p_in_world);
        let d = (a - b).norm();
        let u = (a - b) / d;
        let n = 5 + 6 + 3 + 3;
        let mut g = vec![DVector::zeros(n); 4];
        g[0][0] = 1.0;
        g[0][5 + 5] = 1.0;
        g[1][5 + 3] = 1.0;
        g[1][11 + 2] = 1.0;
        for i in 0..3 {
            g[2][11 + i] = u[i];
            g[2][14 + i] = -u[i];
        }
        g[3][14] = 1.0;
        g[3][1] = -1.0;
        (vec![k[0] + t.z, t.x + a.z, d, b.x - k[1]], g)
    };
    let mut values: Vec<Vec<f64>> = Vec::new();
    let mut pred = [0.0f64; 4];
    for draw in 0..draws {
        let s = renoise(&base, 5000 + draw);
        let mut p = s.start.clone();
        p.poses[0] = s.truth.poses[0].clone();
        p.poses[1] = s.truth.poses[1].clone();
        minimal_datum(&mut p);
        let o = SolverOptions {
            function_tolerance: 1e-10,
            threads: 1,
            ..Default::default()
        };
        solved(&mut p, &o);
        let stats = Statistics::new(&p, &o).unwrap();
        let c = stats.covariance(&blocks).unwrap();
        let (v, g) = quantities(&p);
        for k in 0..4 {
            pred[k] += (g[k].transpose() * &c * &g[k])[(0, 0)] / draws as f64;
        }
        values.push(v);
    }
    for k in 0..4 {
        let mean = values.iter().map(|v| v[k]).sum::<f64>() / draws as f64;
        let var = values.iter().map(|v| (v[k] - mean).powi(2)).sum::<f64>() / (draws as f64 - 1.0);
        let ratio = var.sqrt() / pred[k].sqrt();
        eprintln!(
            "quantity {k}: predicted sd {:.3e}, empirical/predicted {ratio:.3}",
            pred[k].sqrt()
        );
        assert!((ratio - 1.0).abs() < 0.15, "quantity {k}: ratio {ratio}");
    }
}

/// Point rows of the 7 similarity directions (any basis of their span): translations,
/// rotations about the origin, scale about the origin.
fn point_similarity_rows(p: &Problem) -> DMatrix<f64> {
    let np = p.points.len();
    let mut e = DMatrix::zeros(3 * np, 7);
    for (i, pt) in p.points.iter().enumerate() {
        let x = pt.p_in_world;
        for k in 0..3 {
            e[(3 * i + k, k)] = 1.0;
        }
        let r = -skew(&x);
        for a in 0..3 {
            for k in 0..3 {
                e[(3 * i + k, 3 + a)] = r[(k, a)];
            }
        }
        for k in 0..3 {
            e[(3 * i + k, 6)] = x[k];
        }
    }
    e
}

/// Free network: the covariance is the inner-constraint (minimum-trace over the points)
/// solution: its point block is the Moore-Penrose pseudo-inverse of the point normal matrix
/// after eliminating the cameras, and all blocks equal the bordered inverse
/// `[N E; E^T 0]^-1`. Datum-invariant quantities have the same variance with 7 fixed point
/// coordinates as the datum.
#[test]
fn free_network_covariance_is_the_inner_constraint_solution() {
    let s = scene(6, 30, 0.5, 23);
    let mut o = opts(Datum::InnerConstraints);
    o.covariance = CovarianceRequest {
        intrinsics: true,
        poses: vec![4],
        points: vec![17],
    };
    let mut free = s.start.clone();
    let summary = solve(&mut free, &o).unwrap();
    assert!(summary.termination.converged());
    let stats = Statistics::new(&free, &o).unwrap();
    // The summary's free-network blocks are the statistics' ones.
    let cov = summary.covariance.unwrap();
    let c4 = stats.covariance(&[BlockId::Pose(4)]).unwrap();
    let c17 = stats.covariance(&[BlockId::Point(17)]).unwrap();
    assert!(rel(&DMatrix::from_fn(6, 6, |r, k| cov.poses[0].1[(r, k)]), &c4) < 1e-12);
    assert!(
        rel(
            &DMatrix::from_fn(3, 3, |r, k| cov.points[0].1[(r, k)]),
            &c17
        ) < 1e-12
    );
    let np = free.points.len();
    let all_points: Vec<BlockId> = (0..np).map(BlockId::Point).collect();
    let c_points = stats.covariance(&all_points).unwrap();
    // Dense reference: eliminate the cameras (intrinsics and poses) from N.
    let (_, jac, _) = debug_linearization(&free, &Loss::Trivial).unwrap();
    let n = jac.transpose() * &jac;
    let nc = 5 + 6 * free.poses.len();
    let ncc = n.view((0, 0), (nc, nc)).clone_owned();
    let ncx = n.view((0, nc), (nc, 3 * np)).clone_owned();
    let nxx = n.view((nc, nc), (3 * np, 3 * np)).clone_owned();
    let reduced = &nxx - ncx.transpose() * ncc.try_inverse().unwrap() * &ncx;
    let pinv = reduced
        .clone()
        .pseudo_inverse(1e-10 * reduced.norm())
        .unwrap();
    let r = rel(&c_points, &pinv);
    eprintln!("free-network point covariance vs pseudo-inverse: {r:e}");
    assert!(r < 1e-6, "{r:e}");
    // Minimum trace: the point covariance is orthogonal to the similarity directions.
    let e = point_similarity_rows(&free);
    let leak = (e.transpose() * &c_points).norm() / (e.norm() * c_points.norm());
    assert!(leak < 1e-7, "{leak:e}");
    // Bordered inverse for every block and the cross blocks.
    let nn = n.nrows();
    let mut bordered = DMatrix::zeros(nn + 7, nn + 7);
    bordered.view_mut((0, 0), (nn, nn)).copy_from(&n);
    bordered.view_mut((nc, nn), (3 * np, 7)).copy_from(&e);
    bordered
        .view_mut((nn, nc), (7, 3 * np))
        .copy_from(&e.transpose());
    let binv = bordered.try_inverse().unwrap();
    let blocks = [
        BlockId::Intrinsics(0),
        BlockId::Pose(1),
        BlockId::Pose(4),
        BlockId::Point(2),
        BlockId::Point(17),
    ];
    let c = stats.covariance(&blocks).unwrap();
    let reference = sub(&binv, &full_indices(&free, &blocks));
    let r = rel(&c, &reference);
    eprintln!("free-network joint covariance vs bordered inverse: {r:e}");
    assert!(r < 1e-6, "{r:e}");

    // Another datum: 7 fixed coordinates (points 0 and 1 entirely, z of point 2).
    let mut fixed = s.start.clone();
    fixed.points[0].fixed = [true; 3];
    fixed.points[1].fixed = [true; 3];
    fixed.points[2].fixed = [false, false, true];
    let of = opts(Datum::AsGiven);
    solved(&mut fixed, &of);
    let sf = Statistics::new(&fixed, &of).unwrap();
    let ci_free = stats.covariance(&[BlockId::Intrinsics(0)]).unwrap();
    let ci_fixed = sf.covariance(&[BlockId::Intrinsics(0)]).unwrap();
    let r = rel(&ci_free, &ci_fixed);
    eprintln!("intrinsics covariance, inner vs 7 fixed coordinates: {r:e}");
    assert!(r < 1e-6, "{r:e}");
    // Ratio of two distances and an angle between points 5, 8, 12, 20.
    let idx = [5usize, 8, 12, 20];
    let pts: Vec<BlockId> = idx.iter().map(|&i| BlockId::Point(i)).collect();
    let invariants = |p: &Problem| -> Vec<DVector<f64>> {
        let x: Vec<Vector3<f64>> = idx.iter().map(|&i| p.points[i].p_in_world).collect();
        let (d1, d2) = (x[0] - x[1], x[2] - x[3]);
        let (n1, n2) = (d1.norm(), d2.norm());
        let ratio = n1 / n2;
        let mut g_ratio = DVector::zeros(12);
        for k in 0..3 {
            g_ratio[k] = d1[k] / n1 / n2;
            g_ratio[3 + k] = -d1[k] / n1 / n2;
            g_ratio[6 + k] = -ratio * d2[k] / (n2 * n2);
            g_ratio[9 + k] = ratio * d2[k] / (n2 * n2);
        }
        // Cosine of the angle at point 8 between points 5 and 12.
        let (a, b) = (x[0] - x[1], x[2] - x[1]);
        let (na, nb) = (a.norm(), b.norm());
        let cosv = a.dot(&b) / (na * nb);
        let ga = b / (na * nb) - a * cosv / (na * na);
        let gb = a / (na * nb) - b * cosv / (nb * nb);
        let mut g_cos = DVector::zeros(12);
        for k in 0..3 {
            g_cos[k] = ga[k];
            g_cos[6 + k] = gb[k];
            g_cos[3 + k] = -ga[k] - gb[k];
        }
        vec![g_ratio, g_cos]
    };
    let cf = stats.covariance(&pts).unwrap();
    let cx = sf.covariance(&pts).unwrap();
    for (k, (ga, gb)) in invariants(&free)
        .iter()
        .zip(invariants(&fixed).iter())
        .enumerate()
    {
        let va = (ga.transpose() * &cf * ga)[(0, 0)];
        let vb = (gb.transpose() * &cx * gb)[(0, 0)];
        eprintln!("invariant {k}: variance {va:.6e} (inner) vs {vb:.6e} (fixed coordinates)");
        assert!((va - vb).abs() < 1e-5 * vb, "invariant {k}: {va} vs {vb}");
    }
    // A plain coordinate is not invariant: its variance differs between the datums.
    assert!((cf[(0, 0)] - cx[(0, 0)]).abs() > 1e-3 * cf[(0, 0)]);
    // Redundancy numbers sum to the redundancy in the free network too.
    let tests = stats.observation_tests(1.0).unwrap();
    let sum: f64 = tests
        .iter()
        .map(|t| t.redundancy[0] + t.redundancy[1])
        .sum();
    assert!(
        (sum - stats.redundancy() as f64).abs() < 1e-6,
        "{sum} vs {}",
        stats.redundancy()
    );
}

/// Redundancy numbers sum to the redundancy (observations plus priors), Qvv and w match a
/// dense computation, and a planted 20-sigma gross error heads the list.
#[test]
fn w_test_finds_a_planted_gross_error() {
    let s = scene(6, 30, 0.5, 24);
    let mut p = s.start.clone();
    minimal_datum(&mut p);
    let bad = 37;
    let sigma = p.observations[bad].sigma_px;
    p.observations[bad].px += Vector2::new(20.0 * sigma, 0.0);
    p.points[3].prior = Some(PointPrior {
        mean: s.truth.points[3].p_in_world,
        sigma: Vector3::new(0.005, 0.005, f64::INFINITY),
    });
    let o = opts(Datum::AsGiven);
    solved(&mut p, &o);
    let stats = Statistics::new(&p, &o).unwrap();
    let tests = stats.observation_tests(1.0).unwrap();
    assert_eq!(tests.len(), p.observations.len());
    let sum: f64 = tests
        .iter()
        .map(|t| t.redundancy[0] + t.redundancy[1])
        .sum::<f64>()
        + stats.prior_redundancy().unwrap();
    eprintln!(
        "sum of redundancy numbers {sum:.9}, redundancy {}",
        stats.redundancy()
    );
    assert!((sum - stats.redundancy() as f64).abs() < 1e-6);
    let top = &tests[0];
    eprintln!(
        "top: observation {} T {:.1} w {:?} r {:?}; next T {:.1}",
        top.observation, top.t, top.w, top.redundancy, tests[1].t
    );
    assert_eq!(top.observation, bad);
    assert!(top.w[0].abs() > 3.29 && top.p_value < 1e-6);
    for t in tests.windows(2) {
        assert!(t[0].t >= t[1].t || t[1].t.is_nan());
    }
    // Dense reference: Qvv = I - J N^-1 J^T for the rows of the bad observation.
    let (res, jac, _) = debug_linearization(&p, &Loss::Trivial).unwrap();
    let c = dense_covariance(&jac);
    let jo = jac.rows(2 * bad, 2).clone_owned();
    let qvv = DMatrix::identity(2, 2) - &jo * &c * jo.transpose();
    for r in 0..2 {
        for k in 0..2 {
            assert!(
                (qvv[(r, k)] - top.qvv[(r, k)]).abs() < 1e-9,
                "qvv {r}{k}: {} vs {}",
                qvv[(r, k)],
                top.qvv[(r, k)]
            );
        }
        let w = res[2 * bad + r] / qvv[(r, r)].sqrt();
        assert!(
            (w - top.w[r]).abs() < 1e-7 * w.abs().max(1.0),
            "w {w} vs {}",
            top.w[r]
        );
    }
    // Without the gross error the w values are standard normal: mean w^2 ~ 1.
    let mut clean = s.start.clone();
    minimal_datum(&mut clean);
    solved(&mut clean, &o);
    let st = Statistics::new(&clean, &o).unwrap();
    let t = st.observation_tests(0.5 / 0.5).unwrap();
    let w2: Vec<f64> = t
        .iter()
        .flat_map(|t| t.w)
        .filter(|w| w.is_finite())
        .map(|w| w * w)
        .collect();
    let mean = w2.iter().sum::<f64>() / w2.len() as f64;
    eprintln!("clean data: mean w^2 = {mean:.3} over {}", w2.len());
    assert!((mean - 1.0).abs() < 0.15, "{mean}");
    // sigma0 test: passes on clean data, fails against a wrong a priori sigma0.
    assert!(st.chi2_test(1.0, 0.05).unwrap().passes);
    let wrong = st.chi2_test(0.7, 0.05).unwrap();
    assert!(!wrong.passes && wrong.p_value < 1e-6, "{wrong:?}");
}

/// An exactly singular camera-side system (focal length against camera distance: a flat
/// target parallel to the image plane seen by one camera with its own focal length) is a
/// typed error naming the intrinsics and the pose.
#[test]
fn singular_camera_parameters_are_named() {
    let cam = common::brown_k2([800.0, 320.0, 240.0, 0.0, 0.0]);
    let pose =
        collinear_geom::Rigid3::from_angle_axis(&Vector3::zeros(), &Vector3::new(0.0, 0.0, 4.0));
    let mut p = Problem {
        intrinsics: vec![collinear_solve::IntrinsicsBlock::free(cam.clone())],
        poses: vec![collinear_solve::PoseBlock::free(pose)],
        ..Default::default()
    };
    p.intrinsics[0].fixed = vec![false, true, true, true, true];
    for i in 0..5 {
        for j in 0..5 {
            let x = Vector3::new(i as f64 * 0.4 - 0.8, j as f64 * 0.3 - 0.6, 0.0);
            let mut b = collinear_solve::PointBlock::free(x);
            b.fixed = [true; 3];
            p.points.push(b);
            p.observations.push(collinear_solve::Observation {
                intrinsics: 0,
                pose: 0,
                point: p.points.len() - 1,
                px: cam.project(&pose.apply(&x)).unwrap(),
                sigma_px: 1.0,
            });
        }
    }
    // solve converges (the damping hides the defect) and warns; Statistics is an error.
    let mut q = p.clone();
    let summary = solve(&mut q, &SolverOptions::default()).unwrap();
    assert!(
        summary
            .warnings
            .iter()
            .any(|w| w.contains("tz") && w.contains("intrinsics block 0")),
        "{:?}",
        summary.warnings
    );
    let err = Statistics::new(&p, &SolverOptions::default())
        .err()
        .unwrap();
    eprintln!("{err}");
    match err {
        SolveError::RankDeficient {
            blocks, details, ..
        } => {
            assert!(blocks.contains(&BlockId::Intrinsics(0)), "{blocks:?}");
            assert!(blocks.contains(&BlockId::Pose(0)), "{blocks:?}");
            assert!(
                details.contains("tz") && details.contains("intrinsics block 0"),
                "{details}"
            );
        }
        e => panic!("unexpected {e}"),
    }
}
