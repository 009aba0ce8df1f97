//! Residual and Jacobian evaluation, and the Schur elimination of the points.
//!
//! Reprojection of observation o (whitened by its sigma; see [`crate::problem`]):
//!
//! ```text
//! p_cam = R(r) X + t
//! e     = (project_k(p_cam) - px) / sigma
//! de/dr = A dRX/dr,  de/dt = A,  de/dX = A R,  de/dk = (d px / d k) / sigma,
//! A     = (d px / d p_cam) / sigma
//! ```
//!
//! `dRX/dr` is the exact derivative in the angle-axis components
//! (`collinear_geom::rotate_point_with_jacobians`). Robust losses enter through the Triggs
//! correction of [`crate::loss`]. Fixed pose and point parameters keep their slot but get a
//! zero Jacobian column and a unit diagonal in the normal equations, so their step is exactly
//! zero and those blocks keep their fixed size (2x6 pose, 2x3 point). Fixed intrinsics
//! parameters are compacted out instead: an intrinsics block holds only its free parameters
//! ([`Masks::intr_free`]; BAL's cx, cy cost nothing), so its Jacobian is 2 x (free count).
//!
//! Schur elimination (see [`crate::structure`]) with Marquardt damping
//! `D = clamp(diag(J^T J), 1e-6, 1e32)`:
//!
//! ```text
//! V_j <- V_j + lambda D_j,   Y_bj = W_bj V_j^-1,
//! S   = U + lambda D_c - sum_j Y_bj W_b'j^T,   rhs = -gc + sum_j Y_bj gp_j
//! dp_j = -V_j^-1 (gp_j + sum_b W_bj^T dc_b)
//! ```

use collinear_camera::Camera;
use collinear_geom::rotation::{angle_axis_to_matrix, skew};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::error::BlockId;
use crate::loss::{correction, Loss};
use crate::problem::Problem;
use crate::structure::{split_by, RowGroups, Structure};

/// Marquardt scaling bounds (as Ceres: keeps D positive and finite).
pub(crate) const MIN_DIAG: f64 = 1e-6;
pub(crate) const MAX_DIAG: f64 = 1e32;

/// The estimated values, in solver parameterisation.
#[derive(Clone, Debug)]
pub(crate) struct State {
    pub cameras: Vec<Camera>,
    /// `[r, t]`: angle-axis (radians) and translation of `cam_from_world`.
    pub poses: Vec<[f64; 6]>,
    pub points: Vec<Vector3<f64>>,
}

/// Fixed flags (true = fixed), per parameter.
#[derive(Clone, Debug)]
pub(crate) struct Masks {
    pub intr: Vec<Vec<bool>>,
    pub pose: Vec<[bool; 6]>,
    pub point: Vec<[bool; 3]>,
    /// Per intrinsics block: the indices of its free parameters, increasing. These are the
    /// columns of [`ObsEval::ji`] and the parameters of its camera block.
    pub intr_free: Vec<Vec<usize>>,
}

impl Masks {
    /// The fixed flags of `problem`.
    pub fn new(problem: &Problem) -> Masks {
        let intr: Vec<Vec<bool>> = problem.intrinsics.iter().map(|b| b.fixed.clone()).collect();
        let intr_free = problem
            .intrinsics
            .iter()
            .zip(&intr)
            .map(|(b, m)| {
                (0..b.camera.params.len())
                    .filter(|&k| !m.get(k).copied().unwrap_or(true))
                    .collect()
            })
            .collect();
        Masks {
            intr,
            pose: problem.poses.iter().map(|b| b.fixed).collect(),
            point: problem.points.iter().map(|b| b.fixed).collect(),
            intr_free,
        }
    }

    /// Position of intrinsics parameter `k` of block `i` in its compacted block.
    pub fn intr_slot(&self, i: usize, k: usize) -> Option<usize> {
        self.intr_free.get(i)?.binary_search(&k).ok()
    }
}

/// Residual and Jacobians of one observation (corrected for the loss, fixed columns zero).
#[derive(Clone, Debug, Default)]
pub(crate) struct ObsEval {
    pub e: [f64; 2],
    /// 2x6 row-major: d e / d [r, t].
    pub jpose: [f64; 12],
    /// 2x3 row-major: d e / d X.
    pub jpoint: [f64; 6],
    /// 2 x nf row-major: d e / d k over the free intrinsics parameters only
    /// ([`Masks::intr_free`]), whatever `mask` says.
    pub ji: Vec<f64>,
    /// `0.5 rho(|e|^2)`.
    pub cost: f64,
    /// `|e|^2` before the loss.
    pub sq: f64,
}

/// `R(r)` and the left Jacobian `J_l(r) = I + b K + c K^2` (`K = [r]x`) with the coefficients
/// of `collinear_geom::rotation` (series below 1e-4 rad), so that
/// `d(R X)/dr = -[R X]x J_l(r)` for every point X of the pose.
fn rotation_and_left_jacobian(r: &Vector3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let theta = r.norm();
    let (b, c) = if theta < 1e-4 {
        let t2 = theta * theta;
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let (s, co) = theta.sin_cos();
        let t2 = theta * theta;
        ((1.0 - co) / t2, (theta - s) / (t2 * theta))
    };
    let k = skew(r);
    let left = Matrix3::identity() + k * b + k * k * c;
    (angle_axis_to_matrix(r), left)
}

/// Evaluates one observation; `None` when it cannot be projected.
#[allow(clippy::too_many_arguments)]
fn eval_one(
    problem: &Problem,
    state: &State,
    masks: &Masks,
    loss: &Loss,
    rotations: &[(Matrix3<f64>, Matrix3<f64>)],
    o: usize,
    jac: bool,
    mask: bool,
    buf: &mut Vec<f64>,
    out: &mut ObsEval,
) -> Option<()> {
    let obs = problem.observations.get(o)?;
    let cam = state.cameras.get(obs.intrinsics)?;
    let pose = state.poses.get(obs.pose)?;
    let x = state.points.get(obs.point)?;
    let t = Vector3::new(pose[3], pose[4], pose[5]);
    let inv_sigma = 1.0 / obs.sigma_px;
    let (rot, left) = rotations.get(obs.pose)?;
    let rx = rot * x;
    let p_cam = rx + t;
    if !jac {
        let px = cam.project(&p_cam).ok()?;
        let e = [(px.x - obs.px.x) * inv_sigma, (px.y - obs.px.y) * inv_sigma];
        let (_, _, _, v) = correction(loss, &e, obs.sigma_px);
        out.e = e;
        out.sq = e[0] * e[0] + e[1] * e[1];
        out.cost = 0.5 * v.rho;
        return out.cost.is_finite().then_some(());
    }
    let (px, d_px_d_point) = cam.project_with_jacobians_into(&p_cam, buf).ok()?;
    let e = [(px.x - obs.px.x) * inv_sigma, (px.y - obs.px.y) * inv_sigma];
    let (rs, sqrt_d1, alpha, v) = correction(loss, &e, obs.sigma_px);
    let s = e[0] * e[0] + e[1] * e[1];
    // M = sqrt(rho') (I - alpha e e^T / s) applied to every Jacobian row pair.
    let m = if alpha == 0.0 {
        [sqrt_d1, 0.0, 0.0, sqrt_d1]
    } else {
        let k = alpha / s;
        [
            sqrt_d1 * (1.0 - k * e[0] * e[0]),
            -sqrt_d1 * k * e[0] * e[1],
            -sqrt_d1 * k * e[1] * e[0],
            sqrt_d1 * (1.0 - k * e[1] * e[1]),
        ]
    };
    let a = d_px_d_point * inv_sigma;
    let a = nalgebra::Matrix2::new(m[0], m[1], m[2], m[3]) * a;
    // d(R X)/dr = -[R X]x J_l(r), as collinear_geom::rotate_point_with_jacobians.
    let d_rx_dr = -skew(&rx) * left;
    let d_r = a * d_rx_dr;
    let d_x = a * rot;
    let pm = masks.pose.get(obs.pose)?;
    let xm = masks.point.get(obs.point)?;
    for row in 0..2 {
        for c in 0..3 {
            out.jpose[row * 6 + c] = if mask && pm[c] { 0.0 } else { d_r[(row, c)] };
            out.jpose[row * 6 + 3 + c] = if mask && pm[3 + c] { 0.0 } else { a[(row, c)] };
            out.jpoint[row * 3 + c] = if mask && xm[c] { 0.0 } else { d_x[(row, c)] };
        }
    }
    // d px / d params is column-major 2 x n; keep the free columns only.
    let cols = masks.intr_free.get(obs.intrinsics)?;
    let n = cols.len();
    out.ji.resize(2 * n, 0.0);
    for (c, &col) in cols.iter().enumerate() {
        let (j0, j1) = (
            buf.get(2 * col)? * inv_sigma,
            buf.get(2 * col + 1)? * inv_sigma,
        );
        out.ji[c] = m[0] * j0 + m[1] * j1;
        out.ji[n + c] = m[2] * j0 + m[3] * j1;
    }
    out.e = [rs * e[0], rs * e[1]];
    out.sq = s;
    out.cost = 0.5 * v.rho;
    out.cost.is_finite().then_some(())
}

/// Evaluates every observation in parallel. Returns the total cost (summed in observation
/// order, so independent of the thread count) plus the prior cost, or the index of an
/// observation that cannot be evaluated.
pub(crate) fn evaluate(
    problem: &Problem,
    state: &State,
    masks: &Masks,
    loss: &Loss,
    jac: bool,
    mask: bool,
    out: &mut [ObsEval],
) -> Result<f64, usize> {
    // Per pose, once: R(r) and the left Jacobian J_l(r) of SO(3).
    let rotations: Vec<(Matrix3<f64>, Matrix3<f64>)> = state
        .poses
        .iter()
        .map(|p| rotation_and_left_jacobian(&Vector3::new(p[0], p[1], p[2])))
        .collect();
    let failed: Option<usize> = out
        .par_iter_mut()
        .enumerate()
        .map_init(Vec::new, |buf, (o, ev)| {
            eval_one(
                problem, state, masks, loss, &rotations, o, jac, mask, buf, ev,
            )
            .is_none()
            .then_some(o)
        })
        .flatten()
        .min();
    if let Some(o) = failed {
        return Err(o);
    }
    let obs_cost: f64 = out.iter().map(|e| e.cost).sum();
    Ok(obs_cost + prior_cost(problem, state, masks).0)
}

/// Visits every prior row: `(block, parameter index, whitened residual, 1 / sigma)`.
pub(crate) fn for_each_prior(
    problem: &Problem,
    state: &State,
    mut f: impl FnMut(BlockId, usize, f64, f64),
) {
    for (i, b) in problem.intrinsics.iter().enumerate() {
        let (Some(p), Some(cam)) = (&b.prior, state.cameras.get(i)) else {
            continue;
        };
        for (k, ((m, s), x)) in p.mean.iter().zip(&p.sigma).zip(&cam.params).enumerate() {
            if s.is_finite() {
                f(BlockId::Intrinsics(i), k, (x - m) / s, 1.0 / s);
            }
        }
    }
    for (i, b) in problem.poses.iter().enumerate() {
        let (Some(p), Some(x)) = (&b.prior, state.poses.get(i)) else {
            continue;
        };
        let r0 = p.mean.angle_axis();
        let t0 = p.mean.translation;
        for k in 0..6 {
            let (m, s) = if k < 3 {
                (r0[k], p.sigma_rotation_rad[k])
            } else {
                (t0[k - 3], p.sigma_translation[k - 3])
            };
            if s.is_finite() {
                f(BlockId::Pose(i), k, (x[k] - m) / s, 1.0 / s);
            }
        }
    }
    for (i, b) in problem.points.iter().enumerate() {
        let (Some(p), Some(x)) = (&b.prior, state.points.get(i)) else {
            continue;
        };
        for k in 0..3 {
            let s = p.sigma[k];
            if s.is_finite() {
                f(BlockId::Point(i), k, (x[k] - p.mean[k]) / s, 1.0 / s);
            }
        }
    }
}

/// Whether parameter `k` of camera block `id` (compacted numbering) is pinned in the reduced
/// system: fixed pose parameters are; intrinsics blocks hold free parameters only.
pub(crate) fn is_pinned(masks: &Masks, id: BlockId, k: usize) -> bool {
    match id {
        BlockId::Intrinsics(_) => false,
        _ => is_fixed(masks, id, k),
    }
}

/// Whether parameter `k` of block `id` (full numbering) is fixed.
pub(crate) fn is_fixed(masks: &Masks, id: BlockId, k: usize) -> bool {
    match id {
        BlockId::Intrinsics(i) => masks
            .intr
            .get(i)
            .and_then(|m| m.get(k))
            .copied()
            .unwrap_or(true),
        BlockId::Pose(i) => masks
            .pose
            .get(i)
            .and_then(|m| m.get(k))
            .copied()
            .unwrap_or(true),
        BlockId::Point(i) => masks
            .point
            .get(i)
            .and_then(|m| m.get(k))
            .copied()
            .unwrap_or(true),
    }
}

/// `(0.5 sum r^2, number of rows, sum r^2)` of the priors on free parameters.
pub(crate) fn prior_cost(problem: &Problem, state: &State, masks: &Masks) -> (f64, usize, f64) {
    let mut sq = 0.0;
    let mut n = 0;
    for_each_prior(problem, state, |id, k, r, _| {
        if !is_fixed(masks, id, k) {
            sq += r * r;
            n += 1;
        }
    });
    (0.5 * sq, n, sq)
}

/// Buffers of the eliminated system, reused between iterations.
#[derive(Clone, Debug, Default)]
pub(crate) struct Schur {
    /// Block rows of S (see [`Structure`]).
    pub rows: Vec<Vec<f64>>,
    pub rhs: Vec<f64>,
    /// Camera-side gradient and undamped diagonal.
    pub gc: Vec<f64>,
    pub diag_c: Vec<f64>,
    pub w: Vec<f64>,
    pub y: Vec<f64>,
    pub vinv: Vec<Matrix3<f64>>,
    pub gp: Vec<Vector3<f64>>,
    pub diag_p: Vec<Vector3<f64>>,
    /// Start of each free point's W storage.
    w_start: Vec<usize>,
    c_start: Vec<usize>,
    /// Point-major assembly ([`Structure::point_major`]): per chunk, its sum of `-Y W^T`
    /// over the concatenated rows of S, its sum of `Y gp`, and its first free point.
    part: Vec<f64>,
    part_rhs: Vec<f64>,
    chunk_start: Vec<usize>,
}

/// Calls `$fixed::<N1, N2>($args)` when `($n1, $n2)` are both block sizes with a fixed-size
/// kernel (3, 4, 5, 6, 8, 9: points, poses and the usual intrinsics), else `$dynamic`. The
/// fixed kernels do the same operations in the same order as the dynamic ones, so the results
/// are identical; the constant bounds let the compiler unroll, vectorise and drop the bounds
/// checks.
macro_rules! dispatch_sizes {
    ($n1:expr, $n2:expr, $fixed:ident $args:tt, $dynamic:expr) => {
        dispatch_sizes!(@outer $n1, $n2, $fixed $args, $dynamic, [3, 4, 5, 6, 8, 9])
    };
    (@outer $n1:expr, $n2:expr, $fixed:ident $args:tt, $dynamic:expr, [$($a:literal),*]) => {
        match $n1 {
            $($a => dispatch_sizes!(@inner $a, $n2, $fixed $args, $dynamic, [3, 4, 5, 6, 8, 9]),)*
            _ => $dynamic,
        }
    };
    (@inner $a:literal, $n2:expr, $fixed:ident $args:tt, $dynamic:expr, [$($b:literal),*]) => {
        match $n2 {
            $($b => $fixed::<$a, $b> $args,)*
            _ => $dynamic,
        }
    };
}

/// `out (n1 x n2) += a^T b` for `a` 2 x n1 and `b` 2 x n2, all row-major.
#[inline]
fn add_jtj(out: &mut [f64], a: &[f64], n1: usize, b: &[f64], n2: usize) {
    dispatch_sizes!(
        n1,
        n2,
        add_jtj_fixed(out, a, b),
        add_jtj_dyn(out, a, n1, b, n2)
    )
}

#[inline(always)]
fn add_jtj_fixed<const N1: usize, const N2: usize>(out: &mut [f64], a: &[f64], b: &[f64]) {
    let (out, a, b) = (&mut out[..N1 * N2], &a[..2 * N1], &b[..2 * N2]);
    for r in 0..N1 {
        let (a0, a1) = (a[r], a[N1 + r]);
        for c in 0..N2 {
            out[r * N2 + c] += a0 * b[c] + a1 * b[N2 + c];
        }
    }
}

fn add_jtj_dyn(out: &mut [f64], a: &[f64], n1: usize, b: &[f64], n2: usize) {
    for r in 0..n1 {
        let (a0, a1) = (a[r], a[n1 + r]);
        let row = &mut out[r * n2..(r + 1) * n2];
        for (c, v) in row.iter_mut().enumerate() {
            *v += a0 * b[c] + a1 * b[n2 + c];
        }
    }
}

/// `blk (n1 x n2) -= y (n1 x 3) w^T` for `w` n2 x 3, all row-major (one Schur term).
#[inline]
fn sub_ywt(blk: &mut [f64], y: &[f64], n1: usize, w: &[f64], n2: usize) {
    dispatch_sizes!(
        n1,
        n2,
        sub_ywt_fixed(blk, y, w),
        sub_ywt_dyn(blk, y, n1, w, n2)
    )
}

#[inline(always)]
fn sub_ywt_fixed<const N1: usize, const N2: usize>(blk: &mut [f64], y: &[f64], w: &[f64]) {
    let (blk, y, w) = (&mut blk[..N1 * N2], &y[..3 * N1], &w[..3 * N2]);
    for r in 0..N1 {
        let (a0, a1, a2) = (y[3 * r], y[3 * r + 1], y[3 * r + 2]);
        for c in 0..N2 {
            blk[r * N2 + c] -= a0 * w[3 * c] + a1 * w[3 * c + 1] + a2 * w[3 * c + 2];
        }
    }
}

fn sub_ywt_dyn(blk: &mut [f64], y: &[f64], n1: usize, w: &[f64], n2: usize) {
    for r in 0..n1 {
        let (a0, a1, a2) = (y[3 * r], y[3 * r + 1], y[3 * r + 2]);
        let out = &mut blk[r * n2..(r + 1) * n2];
        for (c, v) in out.iter_mut().enumerate() {
            *v -= a0 * w[3 * c] + a1 * w[3 * c + 1] + a2 * w[3 * c + 2];
        }
    }
}

/// One block row of S being assembled, with its slices of the camera-side vectors.
struct RowOut<'a> {
    b: usize,
    row: &'a mut Vec<f64>,
    rhs: &'a mut [f64],
    gc: &'a mut [f64],
    dg: &'a mut [f64],
}

/// What the camera-side terms of every row are formed from.
struct RowInput<'a> {
    st: &'a Structure,
    problem: &'a Problem,
    masks: &'a Masks,
    evals: &'a [ObsEval],
    cam_prior: &'a [Vec<(usize, f64, f64)>],
    lambda: f64,
}

impl RowInput<'_> {
    /// Row `out.b` before the Schur terms: U and the cross blocks of observations that see two
    /// camera blocks, priors, pinned parameters, damping; `gc`, its undamped diagonal, and
    /// `rhs = -gc`.
    fn camera_terms(&self, out: &mut RowOut) {
        let (st, b1) = (self.st, out.b);
        let (row, rhs, gc, dg) = (&mut *out.row, &mut *out.rhs, &mut *out.gc, &mut *out.dg);
        row.fill(0.0);
        gc.fill(0.0);
        let Some(cb) = st.blocks.get(b1) else { return };
        let n1 = cb.size;
        for &o in st.block_obs.get(b1) {
            let (Some(ev), Some(obs)) = (self.evals.get(o), self.problem.observations.get(o))
            else {
                continue;
            };
            let j1 = cam_jac(ev, cb.id);
            add_jtj(&mut row[..n1 * n1], j1, n1, j1, n1);
            for r in 0..n1 {
                gc[r] += j1[r] * ev.e[0] + j1[n1 + r] * ev.e[1];
            }
            // The other camera block of this observation, if it comes later.
            let other = match cb.id {
                BlockId::Pose(_) => st.intr_cb.get(obs.intrinsics),
                _ => st.pose_cb.get(obs.pose),
            };
            if let (Some(Some(b2)), Some(Some(off))) = (other, st.obs_pair_off.get(o)) {
                if *b2 > b1 {
                    if let Some(cb2) = st.blocks.get(*b2) {
                        let n2 = cb2.size;
                        add_jtj(
                            &mut row[*off..*off + n1 * n2],
                            j1,
                            n1,
                            cam_jac(ev, cb2.id),
                            n2,
                        );
                    }
                }
            }
        }
        for &(k, r, wt) in self.cam_prior.get(b1).map(|v| v.as_slice()).unwrap_or(&[]) {
            row[k * n1 + k] += wt * wt;
            gc[k] += wt * r;
        }
        for k in 0..n1 {
            if is_pinned(self.masks, cb.id, k) {
                for c in 0..n1 {
                    row[k * n1 + c] = 0.0;
                    row[c * n1 + k] = 0.0;
                }
                row[k * n1 + k] = 1.0;
                gc[k] = 0.0;
            }
            dg[k] = row[k * n1 + k];
            row[k * n1 + k] += self.lambda * dg[k].clamp(MIN_DIAG, MAX_DIAG);
            rhs[k] = -gc[k];
        }
    }
}

/// The Schur terms `S(b1, b2) -= Y_b1j W_b2j^T` and `rhs_b1 += Y_b1j gp_j` of the rows of
/// group `g` (`group`, in [`RowGroups::local`] order): the group's points in increasing
/// order, each point's W and Y read once for all its incidences in the group.
fn group_schur_terms(
    st: &Structure,
    rg: &RowGroups,
    g: usize,
    group: &mut [RowOut],
    w: &[f64],
    y: &[f64],
    gp: &[Vector3<f64>],
) {
    for &j in rg.points.get(g) {
        let Some(gv) = gp.get(j) else { continue };
        let incs = st.point_inc.get(j);
        for &i1 in incs {
            let Some(a) = st.incidences.get(i1) else {
                continue;
            };
            if rg.owner.get(a.block) != Some(&g) {
                continue;
            }
            let (Some(out), Some(cb1), Some(&p0), Some(&p1)) = (
                rg.local.get(a.block).and_then(|&l| group.get_mut(l)),
                st.blocks.get(a.block),
                rg.pair_start.get(i1),
                rg.pair_start.get(i1 + 1),
            ) else {
                continue;
            };
            let n1 = cb1.size;
            let y1 = &y[a.w_off..a.w_off + 3 * n1];
            let mut offs = rg.pair_off.get(p0..p1).unwrap_or(&[]).iter();
            for &i2 in incs {
                let Some(b) = st.incidences.get(i2) else {
                    continue;
                };
                if b.block < a.block {
                    continue;
                }
                let (Some(&off), Some(cb2)) = (offs.next(), st.blocks.get(b.block)) else {
                    break;
                };
                let (off, n2) = (off as usize, cb2.size);
                let w2 = &w[b.w_off..b.w_off + 3 * n2];
                if let Some(blk) = out.row.get_mut(off..off + n1 * n2) {
                    sub_ywt(blk, y1, n1, w2, n2);
                }
            }
            for (r, v) in out.rhs.iter_mut().enumerate().take(n1) {
                *v += y1[3 * r] * gv[0] + y1[3 * r + 1] * gv[1] + y1[3 * r + 2] * gv[2];
            }
        }
    }
}

/// The Jacobian of observation `ev` with respect to camera block `id` (2 x n row-major).
#[inline]
pub(crate) fn cam_jac(ev: &ObsEval, id: BlockId) -> &[f64] {
    match id {
        BlockId::Pose(_) => &ev.jpose,
        _ => &ev.ji,
    }
}

impl Schur {
    pub fn new(st: &Structure) -> Schur {
        let mut w_start = Vec::with_capacity(st.free_points.len() + 1);
        for j in 0..st.free_points.len() {
            let first = st.point_inc.get(j).first().copied();
            w_start.push(
                first
                    .and_then(|i| st.incidences.get(i))
                    .map_or(0, |inc| inc.w_off),
            );
        }
        // Points without incidences inherit the next start; fix them going backwards.
        w_start.push(st.w_len);
        for j in (0..st.free_points.len()).rev() {
            if st.point_inc.get(j).is_empty() {
                w_start[j] = w_start[j + 1];
            }
        }
        let mut c_start: Vec<usize> = st.blocks.iter().map(|b| b.offset).collect();
        c_start.push(st.num_cam_params);
        let np = st.free_points.len();
        let (part, part_rhs, chunk_start) = match &st.point_major {
            Some(pm) => {
                let s_len = pm.row_start.last().copied().unwrap_or(0);
                (
                    vec![0.0; pm.chunks * s_len],
                    vec![0.0; pm.chunks * st.num_cam_params],
                    (0..=pm.chunks).map(|c| c * np / pm.chunks).collect(),
                )
            }
            None => (Vec::new(), Vec::new(), Vec::new()),
        };
        Schur {
            part,
            part_rhs,
            chunk_start,
            rows: st.row_len.iter().map(|&n| vec![0.0; n]).collect(),
            rhs: vec![0.0; st.num_cam_params],
            gc: vec![0.0; st.num_cam_params],
            diag_c: vec![0.0; st.num_cam_params],
            w: vec![0.0; st.w_len],
            y: vec![0.0; st.w_len],
            vinv: vec![Matrix3::zeros(); np],
            gp: vec![Vector3::zeros(); np],
            diag_p: vec![Vector3::zeros(); np],
            w_start,
            c_start,
        }
    }

    /// Forms S and rhs for damping `lambda` from the evaluated Jacobians. Returns false when a
    /// point block is not positive definite (the caller raises the damping).
    pub fn build(
        &mut self,
        st: &Structure,
        problem: &Problem,
        state: &State,
        masks: &Masks,
        evals: &[ObsEval],
        lambda: f64,
    ) -> bool {
        // Priors, gathered per block once (few).
        let mut pt_prior: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); st.free_points.len()];
        let mut cam_prior: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); st.blocks.len()];
        for_each_prior(problem, state, |id, k, r, w| match id {
            BlockId::Point(i) => {
                if let Some(Some(j)) = st.point_fp.get(i) {
                    pt_prior[*j].push((k, r, w));
                }
            }
            BlockId::Pose(i) => {
                if let Some(Some(b)) = st.pose_cb.get(i) {
                    cam_prior[*b].push((k, r, w));
                }
            }
            BlockId::Intrinsics(i) => {
                if let (Some(Some(b)), Some(slot)) = (st.intr_cb.get(i), masks.intr_slot(i, k)) {
                    cam_prior[*b].push((slot, r, w));
                }
            }
        });
        // 1. Points: V, gp, W, V^-1, Y.
        let w_chunks = split_by(&mut self.w, &self.w_start);
        let y_chunks = split_by(&mut self.y, &self.w_start);
        let ok = w_chunks
            .into_par_iter()
            .zip(y_chunks)
            .zip(self.vinv.par_iter_mut())
            .zip(self.gp.par_iter_mut())
            .zip(self.diag_p.par_iter_mut())
            .enumerate()
            .all(|(j, ((((w, y), vinv), gp), diag))| {
                let base = self.w_start[j];
                w.fill(0.0);
                let mut v = [0.0; 9];
                let mut g = [0.0; 3];
                let incs = st.point_inc.get(j);
                for &o in st.point_obs.get(j) {
                    let Some(ev) = evals.get(o) else { continue };
                    add_jtj(&mut v, &ev.jpoint, 3, &ev.jpoint, 3);
                    for c in 0..3 {
                        g[c] += ev.jpoint[c] * ev.e[0] + ev.jpoint[3 + c] * ev.e[1];
                    }
                    for inc in st.obs_inc.get(o).into_iter().flatten().flatten() {
                        let Some(inc) = st.incidences.get(*inc) else {
                            continue;
                        };
                        let Some(cb) = st.blocks.get(inc.block) else {
                            continue;
                        };
                        let off = inc.w_off - base;
                        let n = cb.size;
                        add_jtj(
                            &mut w[off..off + 3 * n],
                            cam_jac(ev, cb.id),
                            n,
                            &ev.jpoint,
                            3,
                        );
                    }
                }
                let pid = st.free_points.get(j).copied().unwrap_or(0);
                for &(k, r, wt) in pt_prior.get(j).map(|v| v.as_slice()).unwrap_or(&[]) {
                    v[4 * k] += wt * wt;
                    g[k] += wt * r;
                }
                let fixed = masks.point.get(pid).copied().unwrap_or([true; 3]);
                for k in 0..3 {
                    if fixed[k] {
                        for c in 0..3 {
                            v[3 * k + c] = 0.0;
                            v[3 * c + k] = 0.0;
                        }
                        v[4 * k] = 1.0;
                        g[k] = 0.0;
                    }
                    diag[k] = v[4 * k];
                    v[4 * k] += lambda * v[4 * k].clamp(MIN_DIAG, MAX_DIAG);
                }
                *gp = Vector3::from(g);
                let vm = Matrix3::from_row_slice(&v);
                let Some(chol) = vm.cholesky() else {
                    return false;
                };
                *vinv = chol.inverse();
                for &i in incs {
                    let Some(inc) = st.incidences.get(i) else {
                        continue;
                    };
                    let n = st.blocks.get(inc.block).map_or(0, |b| b.size);
                    let off = inc.w_off - base;
                    for r in 0..n {
                        for c in 0..3 {
                            let mut acc = 0.0;
                            for k in 0..3 {
                                acc += w[off + 3 * r + k] * vinv[(k, c)];
                            }
                            y[off + 3 * r + c] = acc;
                        }
                    }
                }
                true
            });
        if !ok {
            return false;
        }
        let (w, y, gp) = (&self.w, &self.y, &self.gp);
        // 1b. Point-major: each chunk of points sums its Schur terms into its own copy of S.
        let ncp = st.num_cam_params;
        let s_len = st
            .point_major
            .as_ref()
            .and_then(|pm| pm.row_start.last().copied())
            .unwrap_or(0);
        if let Some(pm) = &st.point_major {
            let nb = st.blocks.len();
            let chunk_start = &self.chunk_start;
            self.part
                .par_chunks_mut(s_len.max(1))
                .zip(self.part_rhs.par_chunks_mut(ncp.max(1)))
                .enumerate()
                .for_each(|(c, (part, prhs))| {
                    part.fill(0.0);
                    prhs.fill(0.0);
                    let (j0, j1) = (chunk_start[c], chunk_start[c + 1]);
                    for j in j0..j1 {
                        let Some(g) = gp.get(j) else { continue };
                        let incs = st.point_inc.get(j);
                        for &i1 in incs {
                            let Some(a) = st.incidences.get(i1) else {
                                continue;
                            };
                            let Some(cb1) = st.blocks.get(a.block) else {
                                continue;
                            };
                            let n1 = cb1.size;
                            let y1 = &y[a.w_off..a.w_off + 3 * n1];
                            let r = &mut prhs[cb1.offset..cb1.offset + n1];
                            for k in 0..n1 {
                                r[k] +=
                                    y1[3 * k] * g[0] + y1[3 * k + 1] * g[1] + y1[3 * k + 2] * g[2];
                            }
                            for &i2 in incs {
                                let Some(b) = st.incidences.get(i2) else {
                                    continue;
                                };
                                if b.block < a.block {
                                    continue;
                                }
                                let off = pm.pair_off[a.block * nb + b.block];
                                if off == u32::MAX {
                                    continue;
                                }
                                let off = off as usize;
                                let n2 = st.blocks.get(b.block).map_or(0, |cb| cb.size);
                                let w2 = &w[b.w_off..b.w_off + 3 * n2];
                                sub_ywt(&mut part[off..off + n1 * n2], y1, n1, w2, n2);
                            }
                        }
                    }
                });
        }
        let (part, part_rhs) = (&self.part, &self.part_rhs);
        // 2. Camera block rows: U, damping, minus the Schur terms.
        let input = RowInput {
            st,
            problem,
            masks,
            evals,
            cam_prior: &cam_prior,
            lambda,
        };
        let rhs_chunks = split_by(&mut self.rhs, &self.c_start);
        let gc_chunks = split_by(&mut self.gc, &self.c_start);
        let dg_chunks = split_by(&mut self.diag_c, &self.c_start);
        let outs = self
            .rows
            .iter_mut()
            .zip(rhs_chunks)
            .zip(gc_chunks)
            .zip(dg_chunks)
            .enumerate()
            .map(|(b, (((row, rhs), gc), dg))| RowOut {
                b,
                row,
                rhs,
                gc,
                dg,
            });
        if let Some(pm) = &st.point_major {
            outs.collect::<Vec<_>>()
                .into_par_iter()
                .for_each(|mut out| {
                    input.camera_terms(&mut out);
                    let (Some(cb), Some(&s0), Some(&s1)) = (
                        st.blocks.get(out.b),
                        pm.row_start.get(out.b),
                        pm.row_start.get(out.b + 1),
                    ) else {
                        return;
                    };
                    for c in 0..pm.chunks {
                        let p = &part[c * s_len + s0..c * s_len + s1];
                        for (v, x) in out.row.iter_mut().zip(p) {
                            *v += x;
                        }
                        let pr = &part_rhs[c * ncp + cb.offset..c * ncp + cb.offset + cb.size];
                        for (v, x) in out.rhs.iter_mut().zip(pr) {
                            *v += x;
                        }
                    }
                });
        } else if let Some(rg) = &st.row_groups {
            let mut groups: Vec<Vec<RowOut>> = rg
                .group_len
                .iter()
                .map(|&n| Vec::with_capacity(n))
                .collect();
            for out in outs {
                if let Some(group) = rg.owner.get(out.b).and_then(|&g| groups.get_mut(g)) {
                    group.push(out);
                }
            }
            groups
                .into_par_iter()
                .enumerate()
                .for_each(|(g, mut group)| {
                    for out in &mut group {
                        input.camera_terms(out);
                    }
                    group_schur_terms(st, rg, g, &mut group, w, y, gp);
                });
        }
        true
    }

    /// Point steps from the camera step: `dp_j = -V_j^-1 (gp_j + sum_b W_bj^T dc_b)`.
    pub fn back_substitute(&self, st: &Structure, dc: &[f64], dp: &mut [Vector3<f64>]) {
        dp.par_iter_mut().enumerate().for_each(|(j, d)| {
            let mut acc = self.gp.get(j).copied().unwrap_or_else(Vector3::zeros);
            for &i in st.point_inc.get(j) {
                let Some(inc) = st.incidences.get(i) else {
                    continue;
                };
                let Some(cb) = st.blocks.get(inc.block) else {
                    continue;
                };
                for r in 0..cb.size {
                    let x = dc.get(cb.offset + r).copied().unwrap_or(0.0);
                    for k in 0..3 {
                        acc[k] += self.w[inc.w_off + 3 * r + k] * x;
                    }
                }
            }
            *d = -(self.vinv.get(j).copied().unwrap_or_else(Matrix3::zeros) * acc);
        });
    }
}
