//! The Levenberg-Marquardt loop, the datum, statistics and covariance.
//!
//! Each iteration forms the damped, Schur-reduced system at the current Jacobian, solves it,
//! back-substitutes the points and evaluates the trial cost. The gain ratio
//!
//! ```text
//! rho = (cost - cost_trial) / (-g^T dx - 0.5 |J dx|^2)
//! ```
//!
//! decides: `rho > 1e-3` accepts and shrinks lambda by `max(1/3, 1 - (2 rho - 1)^3)`
//! (Nielsen), otherwise lambda grows by `nu` and `nu` doubles. A trial point where an
//! observation cannot be projected is a rejected step.
//!
//! Datum. `AsGiven`: before iterating, the 7 similarity directions `G` of the object space are
//! tested: the smallest eigenvalues of `G~^T (J^T J + fixed) G~` (columns normalised in the
//! Marquardt metric) below 1e-10 mean an undetermined datum, and the error says which
//! combination of translation, rotation and scale is free. `InnerConstraints`: the solver
//! iterates in the free gauge as Ceres does (nothing held fixed; the damping, kept at least
//! 1e-16, makes the reduced system definite), then applies the similarity that best fits the
//! solved points to the initial ones (the nonlinear form of the inner constraints
//! `G_p^T dX = 0`). Statistics and covariance use an internal minimal datum (the most
//! observed pose fixed, plus the translation component of a second pose that carries the
//! scale). Intrinsics, cost and their covariance do not depend on the datum.
//!
//! Covariance: through [`crate::Statistics`] at the solution (Schur complement, any datum).

use std::time::Instant;

use collinear_geom::rotation::{angle_axis_to_matrix, matrix_to_angle_axis};
use collinear_geom::{estimate_similarity, Similarity3};
use nalgebra::{DMatrix, Matrix3, Matrix6, SymmetricEigen, Vector3};
use rayon::prelude::*;

use crate::engine::{cam_jac, evaluate, is_fixed, prior_cost, Masks, ObsEval, Schur, State};
use crate::error::{BlockId, Result, SolveError};
use crate::linear::{ReducedSolver, SparseSchurSolver};
use crate::options::{Datum, LinearSolverKind, SolverOptions};
use crate::problem::Problem;
use crate::statistics::Statistics;
use crate::structure::{ObsRef, Structure};
use crate::summary::{Chi2Test, Covariance, IterationLog, Summary, Termination};

/// Adjusts `problem` in place (intrinsics, poses, points) and reports what happened.
///
/// Errors: invalid options or problem ([`Problem::validate`]), an undetermined datum or
/// blocks ([`SolveError::RankDeficient`]), a datum option that conflicts with the problem,
/// or a covariance request on a singular normal matrix. Non-convergence is a
/// [`Termination`], not an error; the best point found is written back.
pub fn solve(problem: &mut Problem, options: &SolverOptions) -> Result<Summary> {
    solve_with_assembly(problem, options, true)
}

/// [`solve`] with the row-group Schur assembly forced (the path of large reduced systems).
/// For tests.
pub fn solve_row_major(problem: &mut Problem, options: &SolverOptions) -> Result<Summary> {
    solve_with_assembly(problem, options, false)
}

/// Validates, then solves in a pool of `options.threads` workers; `allow_point_major` lets
/// small reduced systems use the chunked point-major Schur assembly (else row groups).
fn solve_with_assembly(
    problem: &mut Problem,
    options: &SolverOptions,
    allow_point_major: bool,
) -> Result<Summary> {
    options.validate()?;
    problem.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads)
        .build()
        .map_err(|e| SolveError::InvalidOption {
            option: "threads",
            reason: format!("cannot start the thread pool: {e}"),
        })?;
    pool.install(|| solve_in_pool(problem, options, allow_point_major))
}

/// The block indices of every observation, the input of the sparsity structure.
pub(crate) fn obs_refs(problem: &Problem) -> Vec<ObsRef> {
    problem
        .observations
        .iter()
        .map(|o| ObsRef {
            intrinsics: o.intrinsics,
            pose: o.pose,
            point: o.point,
        })
        .collect()
}

pub(crate) fn initial_state(problem: &Problem) -> State {
    State {
        cameras: problem
            .intrinsics
            .iter()
            .map(|b| b.camera.clone())
            .collect(),
        poses: problem
            .poses
            .iter()
            .map(|p| {
                let r = p.cam_from_world.angle_axis();
                let t = p.cam_from_world.translation;
                [r.x, r.y, r.z, t.x, t.y, t.z]
            })
            .collect(),
        points: problem.points.iter().map(|p| p.p_in_world).collect(),
    }
}

/// The internal minimal datum for inner constraints: fixes pose `p0` and one translation
/// component of pose `p1`.
pub(crate) fn minimal_datum(problem: &Problem, state: &State, masks: &mut Masks) -> Result<()> {
    let mut count = vec![0usize; problem.poses.len()];
    for o in &problem.observations {
        if let Some(c) = count.get_mut(o.pose) {
            *c += 1;
        }
    }
    let p0 = (0..count.len())
        .max_by_key(|&i| (count[i], usize::MAX - i))
        .ok_or_else(|| SolveError::RankDeficient {
            details: "inner constraints need at least two poses".into(),
            fix: "add images".into(),
            blocks: vec![],
        })?;
    let center = |i: usize| {
        let p = &state.poses[i];
        let rot = angle_axis_to_matrix(&Vector3::new(p[0], p[1], p[2]));
        (rot, -(rot.transpose() * Vector3::new(p[3], p[4], p[5])))
    };
    let (_, c0) = center(p0);
    let mut best: Option<(f64, usize, usize)> = None;
    for i in (0..count.len()).filter(|&i| i != p0 && count[i] > 0) {
        let (r1, c1) = center(i);
        let d = r1 * (c0 - c1);
        let k = d.iamax();
        if best.is_none_or(|(v, _, _)| d[k].abs() > v) {
            best = Some((d[k].abs(), i, k));
        }
    }
    let Some((v, p1, k)) = best else {
        return Err(SolveError::RankDeficient {
            details: "inner constraints need at least two observed poses".into(),
            fix: "add images".into(),
            blocks: vec![],
        });
    };
    if !(v > 0.0) {
        return Err(SolveError::RankDeficient {
            details: "all camera centres coincide: the scale is undetermined".into(),
            fix: "use images taken from different positions".into(),
            blocks: vec![],
        });
    }
    masks.pose[p0] = [true; 6];
    masks.pose[p1][3 + k] = true;
    Ok(())
}

/// Applies the similarity `new_from_old` to every pose and point of `state`:
/// `X' = s Q X + d`, `R' = R Q^T`, `t' = s t - R' d`, which leaves every projection unchanged.
fn apply_similarity(state: &mut State, sim: &Similarity3) {
    for x in &mut state.points {
        *x = sim.apply(x);
    }
    for p in &mut state.poses {
        let rot = angle_axis_to_matrix(&Vector3::new(p[0], p[1], p[2]));
        let r2 = rot * sim.rotation.transpose();
        let t2 = Vector3::new(p[3], p[4], p[5]) * sim.scale - r2 * sim.translation;
        let a = matrix_to_angle_axis(&r2);
        *p = [a.x, a.y, a.z, t2.x, t2.y, t2.z];
    }
}

/// Tangents of the 7 similarity directions at `state`, as `(pose tangents, point tangents)`.
/// Per direction: the tangent of every pose `[r, t]` and of every point.
pub(crate) type Tangents = Vec<(Vec<[f64; 6]>, Vec<Vector3<f64>>)>;

pub(crate) fn similarity_tangents(state: &State) -> Tangents {
    let n = state.points.len().max(1) as f64;
    let c = state.points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let spread = (state
        .points
        .iter()
        .map(|p| (p - c).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt()
        .max(1e-12);
    let eps = 1e-6;
    let mut out = Vec::with_capacity(7);
    for dir in 0..7 {
        let sim = |h: f64| -> Similarity3 {
            let mut e = Vector3::zeros();
            match dir {
                0..=2 => {
                    e[dir] = h * spread;
                    Similarity3::new(1.0, Matrix3::identity(), e)
                }
                3..=5 => {
                    e[dir - 3] = h;
                    let q = angle_axis_to_matrix(&e);
                    Similarity3::new(1.0, q, c - q * c)
                }
                _ => Similarity3::new(1.0 + h, Matrix3::identity(), c - c * (1.0 + h)),
            }
        };
        let mut plus = state.clone();
        let mut minus = state.clone();
        apply_similarity(&mut plus, &sim(eps));
        apply_similarity(&mut minus, &sim(-eps));
        let poses = plus
            .poses
            .iter()
            .zip(&minus.poses)
            .map(|(a, b)| std::array::from_fn(|k| (a[k] - b[k]) / (2.0 * eps)))
            .collect();
        let points = plus
            .points
            .iter()
            .zip(&minus.points)
            .map(|(a, b)| (a - b) / (2.0 * eps))
            .collect();
        out.push((poses, points));
    }
    out
}

/// Checks that the 7 similarity directions are determined by observations, priors and fixed
/// parameters; returns a description of the undetermined combinations.
pub(crate) fn check_gauge(
    problem: &Problem,
    state: &State,
    masks: &Masks,
    loss: &crate::Loss,
) -> Option<String> {
    if state.points.is_empty() || problem.observations.is_empty() {
        return None;
    }
    let mut evals = vec![ObsEval::default(); problem.observations.len()];
    // Unmasked Jacobians: fixed parameters act as constraints below.
    if evaluate(problem, state, masks, loss, true, false, &mut evals).is_err() {
        return None;
    }
    let tangents = similarity_tangents(state);
    // Marquardt metric: diag(J^T J) per parameter (unmasked), plus prior weights.
    let mut dpose = vec![[0.0f64; 6]; state.poses.len()];
    let mut dpoint = vec![[0.0f64; 3]; state.points.len()];
    for (ev, o) in evals.iter().zip(&problem.observations) {
        for k in 0..6 {
            dpose[o.pose][k] += ev.jpose[k].powi(2) + ev.jpose[6 + k].powi(2);
        }
        for k in 0..3 {
            dpoint[o.point][k] += ev.jpoint[k].powi(2) + ev.jpoint[3 + k].powi(2);
        }
    }
    // Gram matrix A = sum over rows of (row . g_a)(row . g_b).
    let mut gram = nalgebra::SMatrix::<f64, 7, 7>::zeros();
    let mut add_row = |v: [f64; 7]| {
        let v = nalgebra::SVector::<f64, 7>::from(v);
        gram += v * v.transpose();
    };
    for (ev, o) in evals.iter().zip(&problem.observations) {
        for row in 0..2 {
            let mut v = [0.0; 7];
            for (a, (tp, tx)) in tangents.iter().enumerate() {
                let g = &tp[o.pose];
                let x = &tx[o.point];
                let mut acc = 0.0;
                for k in 0..6 {
                    acc += ev.jpose[row * 6 + k] * g[k];
                }
                for k in 0..3 {
                    acc += ev.jpoint[row * 3 + k] * x[k];
                }
                v[a] = acc;
            }
            add_row(v);
        }
    }
    crate::engine::for_each_prior(problem, state, |id, k, _, w| {
        let mut v = [0.0; 7];
        for (a, (tp, tx)) in tangents.iter().enumerate() {
            v[a] = w * match id {
                BlockId::Pose(i) => tp[i][k],
                BlockId::Point(i) => tx[i][k],
                BlockId::Intrinsics(_) => 0.0,
            };
        }
        add_row(v);
    });
    for (i, m) in masks.pose.iter().enumerate() {
        for k in 0..6 {
            if m[k] {
                let w = dpose[i][k].max(1e-12).sqrt();
                add_row(std::array::from_fn(|a| w * tangents[a].0[i][k]));
            }
        }
    }
    for (i, m) in masks.point.iter().enumerate() {
        for k in 0..3 {
            if m[k] {
                let w = dpoint[i][k].max(1e-12).sqrt();
                add_row(std::array::from_fn(|a| w * tangents[a].1[i][k]));
            }
        }
    }
    // Normalise each direction by its length in the Marquardt metric.
    let mut norm = [0.0f64; 7];
    for (a, (tp, tx)) in tangents.iter().enumerate() {
        let mut s = 0.0;
        for (i, g) in tp.iter().enumerate() {
            for k in 0..6 {
                s += dpose[i][k] * g[k] * g[k];
            }
        }
        for (i, x) in tx.iter().enumerate() {
            for k in 0..3 {
                s += dpoint[i][k] * x[k] * x[k];
            }
        }
        norm[a] = s.sqrt().max(1e-300);
    }
    let scaled = nalgebra::SMatrix::<f64, 7, 7>::from_fn(|i, j| gram[(i, j)] / (norm[i] * norm[j]));
    let eig = SymmetricEigen::new(scaled);
    let names = ["tx", "ty", "tz", "rx", "ry", "rz", "scale"];
    let mut defects = Vec::new();
    for (k, &ev) in eig.eigenvalues.iter().enumerate() {
        if ev < 1e-10 {
            let v = eig.eigenvectors.column(k);
            let mut parts: Vec<(f64, &str)> = v.iter().map(|x| x.abs()).zip(names).collect();
            parts.sort_by(|a, b| b.0.total_cmp(&a.0));
            let desc: Vec<String> = parts
                .iter()
                .filter(|(w, _)| *w > 0.1)
                .map(|(w, n)| format!("{n} ({w:.2})"))
                .collect();
            defects.push(desc.join(" + "));
        }
    }
    (!defects.is_empty()).then(|| {
        format!(
            "{} similarity direction(s) of the object space are free: {}",
            defects.len(),
            defects.join("; ")
        )
    })
}

/// The block layout: intrinsics blocks of their free parameters, poses of 6, free points.
pub(crate) fn structure(masks: &Masks, obs_refs: &[ObsRef], allow_point_major: bool) -> Structure {
    let intr_sizes: Vec<usize> = masks.intr_free.iter().map(|f| f.len()).collect();
    let any_free = |m: &[bool]| m.iter().any(|f| !f);
    Structure::new(
        &intr_sizes,
        &intr_sizes.iter().map(|&n| n > 0).collect::<Vec<_>>(),
        &masks.pose.iter().map(|m| any_free(m)).collect::<Vec<_>>(),
        &masks.point.iter().map(|m| any_free(m)).collect::<Vec<_>>(),
        obs_refs,
        allow_point_major,
    )
}

struct Stepper<'a> {
    problem: &'a Problem,
    st: Structure,
    masks: Masks,
    schur: Schur,
    linear: ReducedSolver,
}

impl Stepper<'_> {
    fn apply(&self, state: &State, dc: &[f64], dp: &[Vector3<f64>]) -> State {
        let mut out = state.clone();
        for cb in &self.st.blocks {
            let d = dc.get(cb.offset..cb.offset + cb.size).unwrap_or(&[]);
            match cb.id {
                BlockId::Pose(i) => {
                    if let Some(p) = out.poses.get_mut(i) {
                        for (v, x) in p.iter_mut().zip(d) {
                            *v += x;
                        }
                    }
                }
                BlockId::Intrinsics(i) => {
                    let cols = self
                        .masks
                        .intr_free
                        .get(i)
                        .map_or(&[][..], |c| c.as_slice());
                    if let Some(c) = out.cameras.get_mut(i) {
                        for (&col, x) in cols.iter().zip(d) {
                            if let Some(v) = c.params.get_mut(col) {
                                *v += x;
                            }
                        }
                    }
                }
                BlockId::Point(_) => {}
            }
        }
        for (j, &i) in self.st.free_points.iter().enumerate() {
            if let (Some(p), Some(d)) = (out.points.get_mut(i), dp.get(j)) {
                *p += d;
            }
        }
        out
    }

    /// `-g^T dx - 0.5 |J dx|^2` (the decrease predicted by the Gauss-Newton model).
    fn model_decrease(
        &self,
        state: &State,
        evals: &[ObsEval],
        dc: &[f64],
        dp: &[Vector3<f64>],
    ) -> f64 {
        let st = &self.st;
        let g_dx: f64 = self
            .schur
            .gc
            .iter()
            .zip(dc)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            + self
                .schur
                .gp
                .iter()
                .zip(dp)
                .map(|(a, b)| a.dot(b))
                .sum::<f64>();
        let block_dx = |b: Option<&Option<usize>>| {
            b.copied()
                .flatten()
                .and_then(|b| st.blocks.get(b))
                .and_then(|cb| dc.get(cb.offset..cb.offset + cb.size))
        };
        let jdx: Vec<f64> = evals
            .par_iter()
            .zip(&self.problem.observations)
            .map(|(ev, o)| {
                let mut v = [0.0; 2];
                if let Some(d) = block_dx(st.pose_cb.get(o.pose)) {
                    for r in 0..2 {
                        v[r] += (0..6).map(|k| ev.jpose[r * 6 + k] * d[k]).sum::<f64>();
                    }
                }
                if let Some(d) = block_dx(st.intr_cb.get(o.intrinsics)) {
                    let n = d.len();
                    let j = cam_jac(ev, BlockId::Intrinsics(0));
                    for r in 0..2 {
                        v[r] += (0..n).map(|k| j[r * n + k] * d[k]).sum::<f64>();
                    }
                }
                if let Some(d) = st
                    .point_fp
                    .get(o.point)
                    .copied()
                    .flatten()
                    .and_then(|j| dp.get(j))
                {
                    for r in 0..2 {
                        v[r] += (0..3).map(|k| ev.jpoint[r * 3 + k] * d[k]).sum::<f64>();
                    }
                }
                v[0] * v[0] + v[1] * v[1]
            })
            .collect();
        let mut jdx2: f64 = jdx.iter().sum();
        crate::engine::for_each_prior(self.problem, state, |id, k, _, w| {
            if is_fixed(&self.masks, id, k) {
                return;
            }
            let d = match id {
                BlockId::Point(i) => st
                    .point_fp
                    .get(i)
                    .copied()
                    .flatten()
                    .and_then(|j| dp.get(j))
                    .map(|d| d[k]),
                BlockId::Pose(i) => block_dx(st.pose_cb.get(i)).and_then(|d| d.get(k).copied()),
                BlockId::Intrinsics(i) => block_dx(st.intr_cb.get(i))
                    .and_then(|d| d.get(self.masks.intr_slot(i, k)?).copied()),
            };
            jdx2 += (w * d.unwrap_or(0.0)).powi(2);
        });
        -g_dx - 0.5 * jdx2
    }
}

/// Smallest damping while iterating in the free gauge (Ceres: `1 / max_trust_region_radius`).
const FREE_GAUGE_MIN_LAMBDA: f64 = 1e-16;

fn solve_in_pool(
    problem: &mut Problem,
    options: &SolverOptions,
    allow_point_major: bool,
) -> Result<Summary> {
    let t_start = Instant::now();
    let mut warnings = Vec::new();
    let undetermined = problem.undetermined_blocks();
    if !undetermined.is_empty() {
        let list: Vec<String> = undetermined
            .iter()
            .take(10)
            .map(|b| b.to_string())
            .collect();
        return Err(SolveError::RankDeficient {
            details: format!(
                "{} block(s) are not determined by the observations: {}{}",
                undetermined.len(),
                list.join(", "),
                if undetermined.len() > 10 { ", ..." } else { "" }
            ),
            fix: "fix them, give them priors, or remove them (points need two images, poses three points)"
                .into(),
            blocks: undetermined,
        });
    }
    let mut state = initial_state(problem);
    let masks = Masks::new(problem);
    let initial_points = state.points.clone();
    let mut datum_masks: Option<Masks> = None;
    match options.datum {
        Datum::InnerConstraints => {
            // Blocks without observations do not touch the datum.
            let mut observed_pose = vec![false; problem.poses.len()];
            let mut observed_point = vec![false; problem.points.len()];
            for o in &problem.observations {
                observed_pose[o.pose] = true;
                observed_point[o.point] = true;
            }
            let constrained = |fixed: &[bool], prior: bool| prior || fixed.iter().any(|f| *f);
            let conflict = problem
                .poses
                .iter()
                .zip(&observed_pose)
                .any(|(p, &seen)| seen && constrained(&p.fixed, p.prior.is_some()))
                || problem
                    .points
                    .iter()
                    .zip(&observed_point)
                    .any(|(p, &seen)| seen && constrained(&p.fixed, p.prior.is_some()));
            if conflict {
                return Err(SolveError::InvalidOption {
                    option: "datum",
                    reason: "InnerConstraints needs a free network: no pose or point may be fixed or carry a prior; use Datum::AsGiven".into(),
                });
            }
            // Iterate in the free gauge, as Ceres does: the damping keeps the reduced system
            // positive definite, and damping every pose alike takes fewer iterations than
            // pinning one pose. The minimal datum serves the statistics and the covariance.
            let mut dm = masks.clone();
            minimal_datum(problem, &state, &mut dm)?;
            datum_masks = Some(dm);
        }
        Datum::AsGiven => {
            if let Some(details) = check_gauge(problem, &state, &masks, &options.loss) {
                return Err(SolveError::RankDeficient {
                    details,
                    fix: "fix a pose and one scale parameter, add control-point priors, or use Datum::InnerConstraints".into(),
                    blocks: vec![],
                });
            }
        }
    }
    let obs_refs = obs_refs(problem);
    let st = structure(&masks, &obs_refs, allow_point_major);
    let kind = match options.linear_solver {
        LinearSolverKind::Auto if st.num_cam_params <= options.dense_max_camera_params => {
            LinearSolverKind::DenseSchur
        }
        LinearSolverKind::Auto => LinearSolverKind::SparseSchur,
        k => k,
    };
    let linear = match kind {
        LinearSolverKind::SparseSchur => ReducedSolver::Sparse(Box::new(
            SparseSchurSolver::new(&st).map_err(SolveError::LinearSolver)?,
        )),
        LinearSolverKind::IterativeSchur => ReducedSolver::Pcg {
            tol: options.pcg_tolerance,
            max_iter: options.pcg_max_iterations,
        },
        _ => ReducedSolver::Dense,
    };
    let free_gauge = datum_masks.is_some();
    let schur = Schur::new(&st);
    let mut sp = Stepper {
        problem: &*problem,
        st,
        masks,
        schur,
        linear,
    };
    let n_obs = sp.problem.observations.len();
    let mut evals = vec![ObsEval::default(); n_obs];
    let mut trial_evals = vec![ObsEval::default(); n_obs];
    let (mut t_jac, mut t_lin) = (0.0, 0.0);
    let t0 = Instant::now();
    let mut cost = evaluate(
        sp.problem,
        &state,
        &sp.masks,
        &options.loss,
        true,
        true,
        &mut evals,
    )
    .map_err(|o| SolveError::InvalidInput {
        what: format!("observation {o}"),
        reason: "cannot be evaluated at the initial values".into(),
    })?;
    t_jac += t0.elapsed().as_secs_f64();
    let initial_cost = cost;
    let mut lambda = options.initial_lambda;
    // In the free gauge the damping alone makes the reduced system definite: keep it above
    // Ceres's floor (1 / max_trust_region_radius).
    let lambda_min = if free_gauge {
        FREE_GAUGE_MIN_LAMBDA
    } else {
        0.0
    };
    let mut nu = 2.0;
    let mut log = Vec::new();
    let mut termination = Termination::MaxIterations;
    let mut dc = vec![0.0; sp.st.num_cam_params];
    let mut dp = vec![Vector3::zeros(); sp.st.free_points.len()];
    for iteration in 0..options.max_iterations {
        let t_it = Instant::now();
        let t1 = Instant::now();
        let built = sp
            .schur
            .build(&sp.st, sp.problem, &state, &sp.masks, &evals, lambda);
        let gmax = sp
            .schur
            .gc
            .iter()
            .map(|v| v.abs())
            .chain(sp.schur.gp.iter().map(|v| v.amax()))
            .fold(0.0, f64::max);
        let mut entry = IterationLog {
            iteration,
            cost,
            relative_decrease: 0.0,
            gradient_max: gmax,
            step_norm: 0.0,
            lambda,
            accepted: false,
            linear_iterations: 0,
            time_s: 0.0,
        };
        if built && gmax <= options.gradient_tolerance {
            termination = Termination::GradientTolerance;
            break;
        }
        let solved = if built {
            let r = sp
                .linear
                .solve(&sp.st, &sp.schur.rows, &sp.schur.rhs, &mut dc);
            sp.schur.back_substitute(&sp.st, &dc, &mut dp);
            r.ok()
        } else {
            None
        };
        t_lin += t1.elapsed().as_secs_f64();
        if let Some(info) = solved {
            entry.linear_iterations = info.iterations;
            let step2: f64 = dc.iter().map(|v| v * v).sum::<f64>()
                + dp.iter().map(|v| v.norm_squared()).sum::<f64>();
            let x2: f64 = state.points.iter().map(|p| p.norm_squared()).sum::<f64>()
                + state
                    .poses
                    .iter()
                    .flat_map(|p| p.iter())
                    .map(|v| v * v)
                    .sum::<f64>()
                + state
                    .cameras
                    .iter()
                    .flat_map(|c| c.params.iter())
                    .map(|v| v * v)
                    .sum::<f64>();
            entry.step_norm = step2.sqrt();
            if step2.sqrt()
                <= options.parameter_tolerance * (x2.sqrt() + options.parameter_tolerance)
            {
                termination = Termination::ParameterTolerance;
                entry.time_s = t_it.elapsed().as_secs_f64();
                log.push(entry);
                break;
            }
            let trial = sp.apply(&state, &dc, &dp);
            let model = sp.model_decrease(&state, &evals, &dc, &dp);
            let t2 = Instant::now();
            let trial_cost = evaluate(
                sp.problem,
                &trial,
                &sp.masks,
                &options.loss,
                false,
                true,
                &mut trial_evals,
            );
            t_jac += t2.elapsed().as_secs_f64();
            if let Ok(new_cost) = trial_cost {
                let rho = (cost - new_cost) / model;
                entry.relative_decrease = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                if model > 0.0 && rho > 1e-3 {
                    state = trial;
                    let rel = entry.relative_decrease;
                    cost = new_cost;
                    lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                    lambda = lambda.max(lambda_min);
                    nu = 2.0;
                    let t3 = Instant::now();
                    if let Err(o) = evaluate(
                        sp.problem,
                        &state,
                        &sp.masks,
                        &options.loss,
                        true,
                        true,
                        &mut evals,
                    ) {
                        return Err(SolveError::LinearSolver(format!(
                            "observation {o} evaluated at the trial point but not with Jacobians"
                        )));
                    }
                    t_jac += t3.elapsed().as_secs_f64();
                    entry.accepted = true;
                    entry.cost = cost;
                    entry.time_s = t_it.elapsed().as_secs_f64();
                    log.push(entry.clone());
                    if rel.abs() <= options.function_tolerance {
                        termination = Termination::FunctionTolerance;
                        break;
                    }
                    continue;
                }
            }
        }
        lambda *= nu;
        nu *= 2.0;
        entry.time_s = t_it.elapsed().as_secs_f64();
        log.push(entry);
        if lambda > 1e32 {
            termination = Termination::NoProgress;
            break;
        }
    }
    if let Some(dm) = datum_masks {
        sp.masks = dm;
    }
    // Datum of a free network: best-fit similarity of the solved points onto the initial ones.
    if options.datum == Datum::InnerConstraints && state.points.len() >= 3 {
        match estimate_similarity(&state.points, &initial_points, None) {
            Ok(sim) => apply_similarity(&mut state, &sim),
            Err(e) => warnings.push(format!("inner-constraint alignment failed: {e}")),
        }
    }
    // Statistics at the solution (non-robust whitened residuals).
    let t4 = Instant::now();
    let _ = evaluate(
        sp.problem,
        &state,
        &sp.masks,
        &options.loss,
        true,
        true,
        &mut evals,
    );
    t_jac += t4.elapsed().as_secs_f64();
    let (_, prior_rows, prior_sq) = prior_cost(sp.problem, &state, &sp.masks);
    let vtpv: f64 = evals.iter().map(|e| e.sq).sum::<f64>() + prior_sq;
    let num_residuals = 2 * n_obs + prior_rows;
    let num_free = sp
        .masks
        .intr
        .iter()
        .map(|m| m.iter().filter(|f| !**f).count())
        .chain(
            sp.masks
                .pose
                .iter()
                .map(|m| m.iter().filter(|f| !**f).count()),
        )
        .chain(
            sp.masks
                .point
                .iter()
                .map(|m| m.iter().filter(|f| !**f).count()),
        )
        .sum::<usize>();
    let redundancy = num_residuals.saturating_sub(num_free);
    let sigma0 = if redundancy > 0 {
        (vtpv / redundancy as f64).sqrt()
    } else {
        f64::NAN
    };
    let num_camera_params = sp.st.num_cam_params;
    drop(sp);
    write_back(problem, &state);
    let covariance = if options.covariance != Default::default() {
        let t5 = Instant::now();
        let c = summary_covariance(problem, options, sigma0 * sigma0)?;
        t_lin += t5.elapsed().as_secs_f64();
        Some(c)
    } else {
        if num_free <= RANK_CHECK_MAX_PARAMS && kind == LinearSolverKind::DenseSchur {
            // Small problems: one undamped factorisation names undetermined parameters that
            // the damping hid while iterating (the datum was checked before).
            if let Err(e @ SolveError::RankDeficient { .. }) = Statistics::new(problem, options) {
                warnings.push(e.to_string());
            }
        }
        None
    };
    let total = t_start.elapsed().as_secs_f64();
    let summary = Summary {
        initial_cost,
        final_cost: cost,
        iterations: log,
        termination,
        linear_solver: kind,
        threads: rayon::current_num_threads(),
        num_residuals,
        num_free_params: num_free,
        num_camera_params,
        redundancy,
        sigma0,
        chi2: Chi2Test::new(vtpv, redundancy),
        time_jacobian_s: t_jac,
        time_linear_s: t_lin,
        time_other_s: (total - t_jac - t_lin).max(0.0),
        time_total_s: total,
        covariance,
        warnings,
    };
    Ok(summary)
}

fn write_back(problem: &mut Problem, state: &State) {
    for (b, c) in problem.intrinsics.iter_mut().zip(&state.cameras) {
        b.camera.params.clone_from(&c.params);
    }
    for (b, p) in problem.poses.iter_mut().zip(&state.poses) {
        b.cam_from_world = collinear_geom::Rigid3::from_angle_axis(
            &Vector3::new(p[0], p[1], p[2]),
            &Vector3::new(p[3], p[4], p[5]),
        );
    }
    for (b, x) in problem.points.iter_mut().zip(&state.points) {
        b.p_in_world = *x;
    }
}

/// Problems with at most this many free parameters (and a dense reduced system) get a rank
/// check at the solution when no covariance is requested.
const RANK_CHECK_MAX_PARAMS: usize = 20_000;

/// The summary's covariance blocks, through [`Statistics`] (any datum).
fn summary_covariance(
    problem: &Problem,
    options: &SolverOptions,
    sigma0_squared: f64,
) -> Result<Covariance> {
    let req = &options.covariance;
    let stats = Statistics::new(problem, options)?;
    let mut out = Covariance {
        sigma0_squared,
        intrinsics: vec![None; problem.intrinsics.len()],
        ..Default::default()
    };
    if req.intrinsics {
        for (i, b) in problem.intrinsics.iter().enumerate() {
            if b.fixed.iter().any(|f| !f) {
                out.intrinsics[i] = Some(stats.covariance(&[BlockId::Intrinsics(i)])?);
            }
        }
    }
    for &p in &req.poses {
        let m = stats.covariance(&[BlockId::Pose(p)])?;
        out.poses.push((p, Matrix6::from_fn(|r, c| m[(r, c)])));
    }
    for &p in &req.points {
        let m = stats.covariance(&[BlockId::Point(p)])?;
        out.points.push((p, Matrix3::from_fn(|r, c| m[(r, c)])));
    }
    Ok(out)
}

/// Offsets of each block in the full parameter layout used by the test hooks:
/// every intrinsics block, then every pose (6), then every point (3).
fn full_layout(problem: &Problem) -> (Vec<usize>, Vec<usize>, Vec<usize>, usize) {
    let mut off = 0;
    let mut oi = Vec::new();
    for b in &problem.intrinsics {
        oi.push(off);
        off += b.camera.params.len();
    }
    let mut op = Vec::new();
    for _ in &problem.poses {
        op.push(off);
        off += 6;
    }
    let mut ox = Vec::new();
    for _ in &problem.points {
        ox.push(off);
        off += 3;
    }
    (oi, op, ox, off)
}

/// Residuals (loss-corrected), Jacobian and cost at the problem's values, in the full layout
/// (intrinsics blocks, poses `[r, t]`, points), fixed columns zero. For tests.
pub fn debug_linearization(
    problem: &Problem,
    loss: &crate::Loss,
) -> Result<(nalgebra::DVector<f64>, DMatrix<f64>, f64)> {
    problem.validate()?;
    let state = initial_state(problem);
    let masks = Masks::new(problem);
    let mut evals = vec![ObsEval::default(); problem.observations.len()];
    let cost = evaluate(problem, &state, &masks, loss, true, true, &mut evals).map_err(|o| {
        SolveError::InvalidInput {
            what: format!("observation {o}"),
            reason: "cannot be evaluated".into(),
        }
    })?;
    let (oi, op, ox, n) = full_layout(problem);
    let (_, prior_rows, _) = prior_cost(problem, &state, &masks);
    let m = 2 * evals.len() + prior_rows;
    let mut res = nalgebra::DVector::zeros(m);
    let mut jac = DMatrix::zeros(m, n);
    for (k, (ev, o)) in evals.iter().zip(&problem.observations).enumerate() {
        let cols = &masks.intr_free[o.intrinsics];
        let ni = cols.len();
        for r in 0..2 {
            res[2 * k + r] = ev.e[r];
            for c in 0..6 {
                jac[(2 * k + r, op[o.pose] + c)] = ev.jpose[r * 6 + c];
            }
            for c in 0..3 {
                jac[(2 * k + r, ox[o.point] + c)] = ev.jpoint[r * 3 + c];
            }
            for (c, &col) in cols.iter().enumerate() {
                jac[(2 * k + r, oi[o.intrinsics] + col)] = ev.ji[r * ni + c];
            }
        }
    }
    let mut row = 2 * evals.len();
    crate::engine::for_each_prior(problem, &state, |id, k, r, w| {
        if is_fixed(&masks, id, k) {
            return;
        }
        let col = match id {
            BlockId::Intrinsics(i) => oi[i] + k,
            BlockId::Pose(i) => op[i] + k,
            BlockId::Point(i) => ox[i] + k,
        };
        res[row] = r;
        jac[(row, col)] = w;
        row += 1;
    });
    Ok((res, jac, cost))
}

/// One damped step `dx` (full layout, see [`debug_linearization`]) at the problem's values,
/// computed with `options.linear_solver` (Auto resolves as in [`solve`]). For tests.
pub fn debug_step(
    problem: &Problem,
    options: &SolverOptions,
    lambda: f64,
) -> Result<nalgebra::DVector<f64>> {
    problem.validate()?;
    let state = initial_state(problem);
    let masks = Masks::new(problem);
    let obs_refs = obs_refs(problem);
    let st = structure(&masks, &obs_refs, true);
    let mut linear = match options.linear_solver {
        LinearSolverKind::SparseSchur => ReducedSolver::Sparse(Box::new(
            SparseSchurSolver::new(&st).map_err(SolveError::LinearSolver)?,
        )),
        LinearSolverKind::IterativeSchur => ReducedSolver::Pcg {
            tol: options.pcg_tolerance,
            max_iter: options.pcg_max_iterations,
        },
        _ => ReducedSolver::Dense,
    };
    let mut evals = vec![ObsEval::default(); problem.observations.len()];
    evaluate(
        problem,
        &state,
        &masks,
        &options.loss,
        true,
        true,
        &mut evals,
    )
    .map_err(|o| SolveError::InvalidInput {
        what: format!("observation {o}"),
        reason: "cannot be evaluated".into(),
    })?;
    let mut schur = Schur::new(&st);
    if !schur.build(&st, problem, &state, &masks, &evals, lambda) {
        return Err(SolveError::LinearSolver("a point block is singular".into()));
    }
    let mut dc = vec![0.0; st.num_cam_params];
    let mut dp = vec![Vector3::zeros(); st.free_points.len()];
    linear
        .solve(&st, &schur.rows, &schur.rhs, &mut dc)
        .map_err(SolveError::LinearSolver)?;
    schur.back_substitute(&st, &dc, &mut dp);
    let (oi, op, ox, n) = full_layout(problem);
    let mut out = nalgebra::DVector::zeros(n);
    for cb in &st.blocks {
        for k in 0..cb.size {
            let full = match cb.id {
                BlockId::Intrinsics(i) => oi[i] + masks.intr_free[i][k],
                BlockId::Pose(i) => op[i] + k,
                BlockId::Point(i) => ox[i] + k,
            };
            out[full] = dc[cb.offset + k];
        }
    }
    for (j, &i) in st.free_points.iter().enumerate() {
        for k in 0..3 {
            out[ox[i] + k] = dp[j][k];
        }
    }
    Ok(out)
}
