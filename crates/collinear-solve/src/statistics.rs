//! Statistics of a solved adjustment: variance factor, chi-square test, covariance of any
//! blocks (with their cross covariances) through the Schur complement, and standardised
//! residuals for data snooping (Baarda's w-test).
//!
//! Build a [`Statistics`] from the problem **after** [`crate::solve`] (its values are the
//! solution) with the same options. All covariances are **a priori cofactor matrices** `Qxx`
//! of the whitened problem (multiply by `sigma0^2` for the a posteriori values), at the
//! linearisation of the solution, with the robust loss's IRLS weights when a loss is set.
//!
//! With `J = [Jc Jp]` (cameras: intrinsics and poses; points) and the undamped
//! `N = [U W; W^T V]`, `S = U - W V^-1 W^T` and `Y = W V^-1`:
//!
//! ```text
//! C_cc = S^-1                         (only the columns of the requested camera blocks)
//! C_cp = -S^-1 W V^-1 = -S^-1 Y
//! C_pq = delta_pq V_p^-1 + Y_p^T S^-1 Y_q
//! ```
//!
//! `S^-1 Y_p` needs the columns of `S^-1` of the camera blocks that see `p` only, so the full
//! inverse is never formed. Free network ([`crate::Datum::InnerConstraints`]): the covariance
//! is computed in an internal minimal datum (`C_min`) and moved to the inner constraints on
//! the object points by the S-transformation
//!
//! ```text
//! C = T C_min T^T,  T = I - G (E^T G)^-1 E^T
//! ```
//!
//! with `G` (n x 7) the similarity directions of all parameters and `E` = `G` restricted to
//! the point rows (zero elsewhere): the minimum-trace covariance of the points, equal to the
//! pseudo-inverse of the point normal matrix after eliminating the cameras. Datum-invariant
//! quantities (intrinsics, ratios of distances, angles, residuals) are the same in every datum.
//!
//! Residuals: per observation `o` with whitened residual `v` and Jacobian `J_o` (2 rows),
//!
//! ```text
//! Qvv_o = I - J_o Qxx J_o^T                       (2x2; the same in every datum)
//! r_u, r_v = diag(Qvv_o)                          (redundancy numbers; sum = m - n)
//! w_k = v_k / (s0 sqrt(Qvv_o[k, k]))              (Baarda, N(0, 1) under H0)
//! T_o = v^T Qvv_o^-1 v / s0^2                     (chi2(2) under H0)
//! ```

use collinear_camera::Camera;
use faer::Mat;
use nalgebra::{DMatrix, Matrix2, SMatrix, Vector2};
use rayon::prelude::*;

use crate::distribution::chi2_sf;
use crate::engine::{evaluate, is_fixed, prior_cost, Masks, ObsEval, Schur, State};
use crate::error::{invalid, BlockId, Result, SolveError};
use crate::linear::{null_directions, Factor};
use crate::options::{Datum, SolverOptions};
use crate::problem::Problem;
use crate::solver::{
    check_gauge, initial_state, minimal_datum, obs_refs, similarity_tangents, structure,
};
use crate::structure::Structure;
use crate::summary::Chi2Test;

/// Data snooping needs all of `S^-1`: at most this many camera-side parameters.
pub const MAX_SNOOPING_CAMERA_PARAMS: usize = 6000;

/// Rank diagnosis decomposes S densely up to this many camera-side parameters.
const MAX_DIAGNOSIS_PARAMS: usize = 3000;

/// The test of one image observation: residual, its cofactor, redundancy numbers, w-tests.
#[derive(Clone, Debug, PartialEq)]
pub struct ObservationTest {
    /// Index into `Problem::observations`.
    pub observation: usize,
    /// Whitened residual `v = (projected - measured) / sigma_px` (u, v), loss-corrected.
    pub residual: Vector2<f64>,
    /// Cofactor of the whitened residuals `Qvv = I - J Qxx J^T`.
    pub qvv: Matrix2<f64>,
    /// Redundancy numbers of the u and v coordinates (`diag(Qvv)`, each in [0, 1]).
    pub redundancy: [f64; 2],
    /// Baarda's `w = v / (s0 sqrt(qvv))` per coordinate; NaN where `qvv < 1e-12` (an
    /// uncontrolled coordinate: a gross error there cannot be detected).
    pub w: [f64; 2],
    /// `T = v^T Qvv^-1 v / s0^2` (chi2 with 2 degrees of freedom under H0); NaN when `Qvv`
    /// is singular.
    pub t: f64,
    /// `P(chi2(2) > T)`.
    pub p_value: f64,
}

/// The inner-constraint datum: what the S-transformation needs (solver layout).
struct InnerDatum {
    /// Similarity directions of every solver parameter, n x 7.
    g: DMatrix<f64>,
    /// `C_min E`, n x 7.
    z: DMatrix<f64>,
    /// `(E^T G)^-1`.
    k_inv: SMatrix<f64, 7, 7>,
    /// `E^T C_min E`.
    m: SMatrix<f64, 7, 7>,
}

/// One block in the solver layout: a camera block of S or a free point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Item {
    Cam(usize),
    Pt(usize),
}

/// Statistics at the solution of a problem; see the module documentation.
pub struct Statistics<'a> {
    problem: &'a Problem,
    st: Structure,
    /// The user's fixed flags.
    user_masks: Masks,
    /// With the internal minimal datum of a free network.
    masks: Masks,
    schur: Schur,
    evals: Vec<ObsEval>,
    factor: Factor,
    inner: Option<InnerDatum>,
    /// Per solver index (camera parameters, then 3 per free point): pinned by the datum or
    /// fixed by the user.
    pinned: Vec<bool>,
    vtpv: f64,
    num_residuals: usize,
    redundancy: usize,
}

impl<'a> Statistics<'a> {
    /// Linearises `problem` at its current values (the solution of [`crate::solve`] with the
    /// same `options`: loss and datum are taken from them) and factors the reduced system.
    ///
    /// Errors: an invalid problem or options, an undetermined datum, or a singular normal
    /// matrix ([`SolveError::RankDeficient`] naming the undetermined blocks and parameters).
    pub fn new(problem: &'a Problem, options: &SolverOptions) -> Result<Statistics<'a>> {
        options.validate()?;
        problem.validate()?;
        let state = initial_state(problem);
        let user_masks = Masks::new(problem);
        let mut masks = user_masks.clone();
        match options.datum {
            Datum::InnerConstraints => minimal_datum(problem, &state, &mut masks)?,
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
        let st = structure(&user_masks, &obs_refs(problem), true);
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
        .map_err(|o| {
            invalid(
                format!("observation {o}"),
                "cannot be projected at the current values; call Statistics::new on the solved problem",
            )
        })?;
        let mut schur = Schur::new(&st);
        if !schur.build(&st, problem, &state, &masks, &evals, 0.0) {
            return Err(singular_points(&st, &masks, &evals));
        }
        let dense = st.num_cam_params <= options.dense_max_camera_params;
        let factor = Factor::new(&st, &schur.rows, dense)
            .map_err(|e| singular_cameras(&st, &schur.rows, problem, &e))?;
        let (_, prior_rows, prior_sq) = prior_cost(problem, &state, &masks);
        let vtpv = evals.iter().map(|e| e.sq).sum::<f64>() + prior_sq;
        let num_residuals = 2 * problem.observations.len() + prior_rows;
        let num_free = count_free(&masks);
        let pinned = pinned_flags(&st, &masks);
        let mut stats = Statistics {
            pinned,
            problem,
            st,
            user_masks,
            masks,
            schur,
            evals,
            factor,
            inner: None,
            vtpv,
            num_residuals,
            redundancy: num_residuals.saturating_sub(num_free),
        };
        if options.datum == Datum::InnerConstraints {
            stats.inner = Some(stats.inner_datum(&state)?);
        }
        Ok(stats)
    }

    /// `v^T P v`, the sum of squared whitened residuals (observations and priors, before the
    /// loss).
    pub fn vtpv(&self) -> f64 {
        self.vtpv
    }

    /// Redundancy `r = m - n` (residuals minus free parameters, datum removed).
    pub fn redundancy(&self) -> usize {
        self.redundancy
    }

    /// Number of residuals `m`.
    pub fn num_residuals(&self) -> usize {
        self.num_residuals
    }

    /// A posteriori standard deviation of unit weight `sqrt(v^T P v / r)` (NaN when r = 0).
    pub fn sigma0(&self) -> f64 {
        if self.redundancy == 0 {
            f64::NAN
        } else {
            (self.vtpv / self.redundancy as f64).sqrt()
        }
    }

    /// Two-sided chi-square test of sigma0 against `sigma0_apriori` at level `alpha`
    /// (`None` when r = 0 or the arguments are out of range).
    pub fn chi2_test(&self, sigma0_apriori: f64, alpha: f64) -> Option<Chi2Test> {
        Chi2Test::with_level(self.vtpv, self.redundancy, sigma0_apriori, alpha)
    }

    /// Size of a block in the full numbering: all parameters of an intrinsics block, 6 for
    /// a pose (`[r (rad), t]`), 3 for a point.
    pub fn block_size(&self, id: BlockId) -> usize {
        match id {
            BlockId::Intrinsics(i) => self
                .problem
                .intrinsics
                .get(i)
                .map_or(0, |b| b.camera.params.len()),
            BlockId::Pose(_) => 6,
            BlockId::Point(_) => 3,
        }
    }

    /// The joint a priori covariance (cofactor `Qxx`) of `blocks`, in the given order, each
    /// in its full numbering ([`Self::block_size`]): intrinsics in `param_names()` order,
    /// poses `[r, t]`, points `[x, y, z]`. Rows and columns of fixed parameters are zero.
    /// Cross blocks are included. Errors: an index out of range.
    pub fn covariance(&self, blocks: &[BlockId]) -> Result<DMatrix<f64>> {
        for &id in blocks {
            let (len, what) = match id {
                BlockId::Intrinsics(_) => (self.problem.intrinsics.len(), "intrinsics"),
                BlockId::Pose(_) => (self.problem.poses.len(), "pose"),
                BlockId::Point(_) => (self.problem.points.len(), "point"),
            };
            let i = match id {
                BlockId::Intrinsics(i) | BlockId::Pose(i) | BlockId::Point(i) => i,
            };
            if i >= len {
                return Err(invalid(
                    "Statistics::covariance",
                    format!("{what} {i} does not exist (the problem has {len})"),
                ));
            }
        }
        // Full numbering -> solver index, per requested parameter.
        let mut index: Vec<Option<usize>> = Vec::new();
        let mut items: Vec<Item> = Vec::new();
        for &id in blocks {
            if let Some(item) = self.item_of(id) {
                if !items.contains(&item) {
                    items.push(item);
                }
            }
            for k in 0..self.block_size(id) {
                index.push(self.solver_index(id, k));
            }
        }
        let (c, layout) = self.joint(&items)?;
        // Solver index -> row in `c`.
        let pos = |s: usize| layout.iter().position(|&x| x == s);
        let rows: Vec<Option<usize>> = index.iter().map(|s| s.and_then(pos)).collect();
        let n = rows.len();
        Ok(DMatrix::from_fn(n, n, |r, col| {
            match (rows[r], rows[col]) {
                (Some(a), Some(b)) => c[(a, b)],
                _ => 0.0,
            }
        }))
    }

    /// The tests of every observation, sorted by decreasing `T` (untestable ones last):
    /// the first entry is the most likely gross error. `sigma0_apriori` is the a priori
    /// standard deviation of unit weight (1 when the observation sigmas are right).
    ///
    /// Needs all of `S^-1`: errors when the reduced system has more than
    /// [`MAX_SNOOPING_CAMERA_PARAMS`] parameters.
    pub fn observation_tests(&self, sigma0_apriori: f64) -> Result<Vec<ObservationTest>> {
        if !(sigma0_apriori > 0.0 && sigma0_apriori.is_finite()) {
            return Err(invalid(
                "Statistics::observation_tests sigma0_apriori",
                format!("must be finite and > 0, got {sigma0_apriori}"),
            ));
        }
        let n_c = self.st.num_cam_params;
        if n_c > MAX_SNOOPING_CAMERA_PARAMS {
            return Err(invalid(
                "Statistics::observation_tests",
                format!("the reduced system has {n_c} parameters, more than the {MAX_SNOOPING_CAMERA_PARAMS} for which all of S^-1 is formed; test a subset of the images"),
            ));
        }
        let all: Vec<usize> = (0..n_c).collect();
        let sinv = self.sinv_columns(&all)?;
        let s0 = sigma0_apriori;
        // Observations grouped by free point (S^-1 Y_j once per point), then the others.
        let mut groups: Vec<(Option<usize>, Vec<usize>)> = (0..self.st.free_points.len())
            .map(|j| (Some(j), self.st.point_obs.get(j).to_vec()))
            .collect();
        let loose: Vec<usize> = (0..self.problem.observations.len())
            .filter(|&o| {
                let p = self.problem.observations[o].point;
                self.st.point_fp.get(p).copied().flatten().is_none()
            })
            .collect();
        groups.push((None, loose));
        let mut tests: Vec<ObservationTest> = groups
            .par_iter()
            .flat_map_iter(|(j, list)| {
                let h = j.map(|j| self.sinv_y(j, &sinv, &all));
                list.iter()
                    .map(|&o| {
                        let (qvv, e) = self.residual_cofactor(o, &sinv, &all, h.as_ref());
                        observation_test(o, qvv, e, s0)
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        let key = |t: &ObservationTest| if t.t.is_nan() { f64::NEG_INFINITY } else { t.t };
        tests.sort_by(|a, b| key(b).total_cmp(&key(a)));
        Ok(tests)
    }

    /// Sum of the redundancy numbers `1 - w^2 Qxx[k, k]` of the prior rows (pseudo-
    /// observations of weight `w = 1 / sigma`); with the observations' redundancy numbers it
    /// sums to [`Self::redundancy`].
    pub fn prior_redundancy(&self) -> Result<f64> {
        let state = initial_state(self.problem);
        let mut rows: Vec<(BlockId, usize, f64)> = Vec::new();
        crate::engine::for_each_prior(self.problem, &state, |id, k, _, w| {
            if !is_fixed(&self.masks, id, k) {
                rows.push((id, k, w));
            }
        });
        let mut ids: Vec<BlockId> = rows.iter().map(|r| r.0).collect();
        ids.dedup();
        let mut sum = 0.0;
        for id in ids {
            let c = self.covariance(&[id])?;
            for &(_, k, w) in rows.iter().filter(|r| r.0 == id) {
                sum += 1.0 - w * w * c[(k, k)];
            }
        }
        Ok(sum)
    }

    /// The solver-layout item of a block, `None` when it has no free parameter.
    fn item_of(&self, id: BlockId) -> Option<Item> {
        match id {
            BlockId::Intrinsics(i) => self.st.intr_cb.get(i).copied().flatten().map(Item::Cam),
            BlockId::Pose(i) => self.st.pose_cb.get(i).copied().flatten().map(Item::Cam),
            BlockId::Point(i) => self.st.point_fp.get(i).copied().flatten().map(Item::Pt),
        }
    }

    /// Solver index of parameter `k` (full numbering) of block `id`; `None` when fixed by
    /// the user.
    fn solver_index(&self, id: BlockId, k: usize) -> Option<usize> {
        if is_fixed(&self.user_masks, id, k) {
            return None;
        }
        let n_c = self.st.num_cam_params;
        match id {
            BlockId::Intrinsics(i) => {
                let b = self.st.intr_cb.get(i).copied().flatten()?;
                Some(self.st.blocks[b].offset + self.masks.intr_slot(i, k)?)
            }
            BlockId::Pose(i) => {
                let b = self.st.pose_cb.get(i).copied().flatten()?;
                Some(self.st.blocks[b].offset + k)
            }
            BlockId::Point(i) => {
                let j = self.st.point_fp.get(i).copied().flatten()?;
                Some(n_c + 3 * j + k)
            }
        }
    }

    /// Solver indices of an item.
    fn indices(&self, item: Item) -> std::ops::Range<usize> {
        match item {
            Item::Cam(b) => {
                let cb = &self.st.blocks[b];
                cb.offset..cb.offset + cb.size
            }
            Item::Pt(j) => {
                let o = self.st.num_cam_params + 3 * j;
                o..o + 3
            }
        }
    }

    /// Whether solver index `s` is a parameter pinned by the (internal) datum or the user.
    fn pinned(&self, s: usize) -> bool {
        self.pinned.get(s).copied().unwrap_or(true)
    }

    /// Columns `cols` of `S^-1` (n_c x cols.len()), rows and columns of pinned parameters
    /// zero.
    fn sinv_columns(&self, cols: &[usize]) -> Result<DMatrix<f64>> {
        let n_c = self.st.num_cam_params;
        let mut b = Mat::<f64>::from_fn(n_c, cols.len(), |i, j| f64::from(cols[j] == i));
        self.factor
            .solve(&mut b)
            .map_err(|e| SolveError::LinearSolver(format!("covariance solve: {e}")))?;
        let pinned: Vec<bool> = (0..n_c).map(|s| self.pinned(s)).collect();
        Ok(DMatrix::from_fn(n_c, cols.len(), |i, j| {
            if pinned[i] || pinned[cols[j]] {
                0.0
            } else {
                b[(i, j)]
            }
        }))
    }

    /// `Y_bj` (n_b x 3, row-major) of incidence `i`.
    fn y_block(&self, i: usize) -> DMatrix<f64> {
        let inc = &self.st.incidences[i];
        let n = self.st.blocks[inc.block].size;
        DMatrix::from_row_slice(n, 3, &self.schur.y[inc.w_off..inc.w_off + 3 * n])
    }

    /// `V_j^-1` with the rows and columns of fixed coordinates zero.
    fn vinv(&self, j: usize) -> DMatrix<f64> {
        let i = self.st.free_points[j];
        let v = self.schur.vinv[j];
        DMatrix::from_fn(3, 3, |r, c| {
            if is_fixed(&self.masks, BlockId::Point(i), r)
                || is_fixed(&self.masks, BlockId::Point(i), c)
            {
                0.0
            } else {
                v[(r, c)]
            }
        })
    }

    /// `S^-1 Y_j` (n_c x 3) from the columns `sinv` (indexed through `col_of`).
    fn sinv_y(&self, j: usize, sinv: &DMatrix<f64>, col_of: &[usize]) -> DMatrix<f64> {
        let mut h = DMatrix::zeros(self.st.num_cam_params, 3);
        for &i in self.st.point_inc.get(j) {
            let inc = &self.st.incidences[i];
            let cb = &self.st.blocks[inc.block];
            let y = self.y_block(i);
            for k in 0..cb.size {
                let col = sinv.column(col_of[cb.offset + k]);
                for c in 0..3 {
                    let f = y[(k, c)];
                    if f != 0.0 {
                        h.column_mut(c).axpy(f, &col, 1.0);
                    }
                }
            }
        }
        h
    }

    /// The joint covariance of `items` in the datum of the statistics, with the solver
    /// indices of its rows.
    fn joint(&self, items: &[Item]) -> Result<(DMatrix<f64>, Vec<usize>)> {
        let (c, layout) = self.joint_min(items)?;
        let Some(inner) = &self.inner else {
            return Ok((c, layout));
        };
        let g = DMatrix::from_fn(layout.len(), 7, |r, k| inner.g[(layout[r], k)]);
        let z = DMatrix::from_fn(layout.len(), 7, |r, k| inner.z[(layout[r], k)]);
        let ki = DMatrix::from_fn(7, 7, |r, k| inner.k_inv[(r, k)]);
        let m = DMatrix::from_fn(7, 7, |r, k| inner.m[(r, k)]);
        let gk = &g * &ki;
        let zgk = &z * gk.transpose();
        let c = &c - &zgk - zgk.transpose() + &gk * m * gk.transpose();
        Ok((c, layout))
    }

    /// The joint covariance of `items` in the minimal datum (`C_min`).
    fn joint_min(&self, items: &[Item]) -> Result<(DMatrix<f64>, Vec<usize>)> {
        let n_c = self.st.num_cam_params;
        // Columns of S^-1: the requested camera blocks and those that see a requested point.
        let mut cblocks: Vec<usize> = Vec::new();
        for it in items {
            match *it {
                Item::Cam(b) => cblocks.push(b),
                Item::Pt(j) => cblocks.extend(
                    self.st
                        .point_inc
                        .get(j)
                        .iter()
                        .map(|&i| self.st.incidences[i].block),
                ),
            }
        }
        cblocks.sort_unstable();
        cblocks.dedup();
        let mut cols = Vec::new();
        let mut col_of = vec![usize::MAX; n_c];
        for &b in &cblocks {
            let cb = &self.st.blocks[b];
            for k in cb.offset..cb.offset + cb.size {
                col_of[k] = cols.len();
                cols.push(k);
            }
        }
        let sinv = self.sinv_columns(&cols)?;
        let h: Vec<Option<DMatrix<f64>>> = items
            .iter()
            .map(|it| match *it {
                Item::Pt(j) => Some(self.sinv_y(j, &sinv, &col_of)),
                Item::Cam(_) => None,
            })
            .collect();
        let layout: Vec<usize> = items.iter().flat_map(|&it| self.indices(it)).collect();
        let n = layout.len();
        let mut c = DMatrix::zeros(n, n);
        let mut r0 = 0;
        for (a, &ia) in items.iter().enumerate() {
            let ra = self.indices(ia);
            let mut c0 = 0;
            for (b, &ib) in items.iter().enumerate() {
                let rb = self.indices(ib);
                let blk = self.pair(ia, ib, h[a].as_ref(), h[b].as_ref(), &sinv, &col_of);
                c.view_mut((r0, c0), (ra.len(), rb.len())).copy_from(&blk);
                c0 += rb.len();
            }
            r0 += ra.len();
        }
        // Pinned parameters (datum, fixed point coordinates) have no covariance.
        for (r, &s) in layout.iter().enumerate() {
            if self.pinned(s) {
                c.row_mut(r).fill(0.0);
                c.column_mut(r).fill(0.0);
            }
        }
        Ok((c, layout))
    }

    /// Block `(a, b)` of `C_min`; `ha`, `hb` are `S^-1 Y` of point items.
    fn pair(
        &self,
        a: Item,
        b: Item,
        ha: Option<&DMatrix<f64>>,
        hb: Option<&DMatrix<f64>>,
        sinv: &DMatrix<f64>,
        col_of: &[usize],
    ) -> DMatrix<f64> {
        let rows = |r: std::ops::Range<usize>, m: &DMatrix<f64>| -> DMatrix<f64> {
            DMatrix::from_fn(r.len(), m.ncols(), |i, k| m[(r.start + i, k)])
        };
        match (a, b, ha, hb) {
            (Item::Cam(_), Item::Cam(_), _, _) => {
                let (ra, rb) = (self.indices(a), self.indices(b));
                DMatrix::from_fn(ra.len(), rb.len(), |i, k| {
                    sinv[(ra.start + i, col_of[rb.start + k])]
                })
            }
            (Item::Cam(_), Item::Pt(_), _, Some(hb)) => -rows(self.indices(a), hb),
            (Item::Pt(_), Item::Cam(_), Some(ha), _) => -rows(self.indices(b), ha).transpose(),
            (Item::Pt(ja), Item::Pt(jb), _, Some(hb)) => {
                // Y_a^T S^-1 Y_b = sum over the camera blocks of a of Y_ab^T (S^-1 Y_b)_rows.
                let mut out = if ja == jb {
                    self.vinv(ja)
                } else {
                    DMatrix::zeros(3, 3)
                };
                for &i in self.st.point_inc.get(ja) {
                    let inc = &self.st.incidences[i];
                    let cb = &self.st.blocks[inc.block];
                    let y = self.y_block(i);
                    out += y.transpose() * rows(cb.offset..cb.offset + cb.size, hb);
                }
                out
            }
            _ => DMatrix::zeros(self.indices(a).len(), self.indices(b).len()),
        }
    }

    /// `Qvv` of observation `o` and its (loss-corrected) whitened residual, from all columns
    /// of `S^-1` (in the minimal datum: Qvv does not depend on it).
    fn residual_cofactor(
        &self,
        o: usize,
        sinv: &DMatrix<f64>,
        all: &[usize],
        h: Option<&DMatrix<f64>>,
    ) -> (Matrix2<f64>, [f64; 2]) {
        let obs = &self.problem.observations[o];
        let ev = &self.evals[o];
        let mut items = Vec::new();
        let mut jac: Vec<(Item, DMatrix<f64>)> = Vec::new();
        if let Some(b) = self.st.intr_cb.get(obs.intrinsics).copied().flatten() {
            let n = self.st.blocks[b].size;
            items.push(Item::Cam(b));
            jac.push((Item::Cam(b), DMatrix::from_row_slice(2, n, &ev.ji)));
        }
        if let Some(b) = self.st.pose_cb.get(obs.pose).copied().flatten() {
            items.push(Item::Cam(b));
            jac.push((Item::Cam(b), DMatrix::from_row_slice(2, 6, &ev.jpose)));
        }
        if let Some(j) = self.st.point_fp.get(obs.point).copied().flatten() {
            items.push(Item::Pt(j));
            jac.push((Item::Pt(j), DMatrix::from_row_slice(2, 3, &ev.jpoint)));
        }
        let mut jcj = Matrix2::zeros();
        for (a, ja) in &jac {
            for (b, jb) in &jac {
                let ha = h.filter(|_| matches!(a, Item::Pt(_)));
                let hb = h.filter(|_| matches!(b, Item::Pt(_)));
                let mut blk = self.pair(*a, *b, ha, hb, sinv, all);
                self.zero_pinned(&mut blk, *a, *b);
                let m = ja * blk * jb.transpose();
                jcj += Matrix2::from_fn(|r, c| m[(r, c)]);
            }
        }
        (Matrix2::identity() - jcj, ev.e)
    }

    fn zero_pinned(&self, blk: &mut DMatrix<f64>, a: Item, b: Item) {
        for (r, s) in self.indices(a).enumerate() {
            if self.pinned(s) {
                blk.row_mut(r).fill(0.0);
            }
        }
        for (c, s) in self.indices(b).enumerate() {
            if self.pinned(s) {
                blk.column_mut(c).fill(0.0);
            }
        }
    }

    /// `G`, `C_min E`, `(E^T G)^-1` and `E^T C_min E` of the inner constraints on the points.
    fn inner_datum(&self, state: &State) -> Result<InnerDatum> {
        let st = &self.st;
        let n_c = st.num_cam_params;
        let n = n_c + 3 * st.free_points.len();
        let tangents = similarity_tangents(state);
        let mut g = DMatrix::zeros(n, 7);
        for (a, (tp, tx)) in tangents.iter().enumerate() {
            for cb in &st.blocks {
                if let BlockId::Pose(i) = cb.id {
                    for k in 0..6 {
                        g[(cb.offset + k, a)] = tp[i][k];
                    }
                }
            }
            for (j, &i) in st.free_points.iter().enumerate() {
                for k in 0..3 {
                    g[(n_c + 3 * j + k, a)] = tx[i][k];
                }
            }
        }
        let gp = g.rows(n_c, n - n_c).clone_owned();
        let k = gp.transpose() * &gp;
        let k = SMatrix::<f64, 7, 7>::from_fn(|r, c| k[(r, c)]);
        let k_inv = k.try_inverse().ok_or_else(|| SolveError::RankDeficient {
            details: "the inner constraints need at least 3 non-collinear object points".into(),
            fix: "add points or use Datum::AsGiven with control".into(),
            blocks: vec![],
        })?;
        // Z = N_min^-1 E by the Schur complement: S zc = -sum_j Y_j ep_j,
        // zp_j = V_j^-1 (ep_j - sum_b W_bj^T zc_b).
        let mut rhs = Mat::<f64>::zeros(n_c, 7);
        for (j, _) in st.free_points.iter().enumerate() {
            for &i in st.point_inc.get(j) {
                let inc = &st.incidences[i];
                let cb = &st.blocks[inc.block];
                let y = self.y_block(i);
                for a in 0..7 {
                    for r in 0..cb.size {
                        let mut acc = 0.0;
                        for c in 0..3 {
                            acc += y[(r, c)] * gp[(3 * j + c, a)];
                        }
                        rhs[(cb.offset + r, a)] -= acc;
                    }
                }
            }
        }
        for s in 0..n_c {
            if self.pinned(s) {
                for a in 0..7 {
                    rhs[(s, a)] = 0.0;
                }
            }
        }
        self.factor
            .solve(&mut rhs)
            .map_err(|e| SolveError::LinearSolver(format!("inner-constraint solve: {e}")))?;
        let mut z = DMatrix::zeros(n, 7);
        for s in 0..n_c {
            if !self.pinned(s) {
                for a in 0..7 {
                    z[(s, a)] = rhs[(s, a)];
                }
            }
        }
        for j in 0..st.free_points.len() {
            let mut acc = DMatrix::from_fn(3, 7, |c, a| gp[(3 * j + c, a)]);
            for &i in st.point_inc.get(j) {
                let inc = &st.incidences[i];
                let cb = &st.blocks[inc.block];
                let wb = DMatrix::from_row_slice(
                    cb.size,
                    3,
                    &self.schur.w[inc.w_off..inc.w_off + 3 * cb.size],
                );
                let zc = z.rows(cb.offset, cb.size).clone_owned();
                acc -= wb.transpose() * zc;
            }
            let zp = self.vinv(j) * acc;
            z.view_mut((n_c + 3 * j, 0), (3, 7)).copy_from(&zp);
        }
        let m = gp.transpose() * z.rows(n_c, n - n_c);
        Ok(InnerDatum {
            g,
            z,
            k_inv,
            m: SMatrix::<f64, 7, 7>::from_fn(|r, c| m[(r, c)]),
        })
    }
}

/// The w-tests and the 2-dof test of one observation from its residual cofactor.
fn observation_test(o: usize, qvv: Matrix2<f64>, e: [f64; 2], s0: f64) -> ObservationTest {
    let v = Vector2::new(e[0], e[1]);
    let w = std::array::from_fn(|k| {
        if qvv[(k, k)] > 1e-12 {
            v[k] / (s0 * qvv[(k, k)].sqrt())
        } else {
            f64::NAN
        }
    });
    let det = qvv.determinant();
    let t = if det > 1e-12 * qvv.trace().powi(2).max(1e-300) {
        qvv.try_inverse()
            .map_or(f64::NAN, |qi| (v.transpose() * qi * v)[(0, 0)] / (s0 * s0))
    } else {
        f64::NAN
    };
    ObservationTest {
        observation: o,
        residual: v,
        qvv,
        redundancy: [qvv[(0, 0)], qvv[(1, 1)]],
        w,
        t,
        p_value: if t.is_nan() {
            f64::NAN
        } else {
            chi2_sf(t, 2.0)
        },
    }
}

fn pinned_flags(st: &Structure, masks: &Masks) -> Vec<bool> {
    let mut out = vec![false; st.num_cam_params + 3 * st.free_points.len()];
    for cb in &st.blocks {
        for k in 0..cb.size {
            out[cb.offset + k] = crate::engine::is_pinned(masks, cb.id, k);
        }
    }
    for (j, &i) in st.free_points.iter().enumerate() {
        for k in 0..3 {
            out[st.num_cam_params + 3 * j + k] = is_fixed(masks, BlockId::Point(i), k);
        }
    }
    out
}

fn count_free(masks: &Masks) -> usize {
    let free = |m: &[bool]| m.iter().filter(|f| !**f).count();
    masks.intr.iter().map(|m| free(m)).sum::<usize>()
        + masks.pose.iter().map(|m| free(m)).sum::<usize>()
        + masks.point.iter().map(|m| free(m)).sum::<usize>()
}

/// The error for free points whose 3x3 normal block is singular (fewer than two rays, or
/// rays that are (nearly) parallel).
fn singular_points(st: &Structure, masks: &Masks, evals: &[ObsEval]) -> SolveError {
    let mut blocks = Vec::new();
    for (j, &i) in st.free_points.iter().enumerate() {
        let mut v = nalgebra::Matrix3::<f64>::zeros();
        for &o in st.point_obs.get(j) {
            let jp = nalgebra::Matrix2x3::from_row_slice(&evals[o].jpoint);
            v += jp.transpose() * jp;
        }
        for k in 0..3 {
            if is_fixed(masks, BlockId::Point(i), k) {
                v.row_mut(k).fill(0.0);
                v.column_mut(k).fill(0.0);
                v[(k, k)] = 1.0;
            }
        }
        let eig = v.symmetric_eigenvalues();
        if !(eig.min() > 1e-12 * eig.max().max(1e-300)) {
            blocks.push(BlockId::Point(i));
        }
    }
    let list: Vec<String> = blocks.iter().take(10).map(|b| b.to_string()).collect();
    SolveError::RankDeficient {
        details: format!(
            "{} point(s) are not determined at the solution (rays nearly parallel or too few): {}",
            blocks.len(),
            list.join(", ")
        ),
        fix: "remove these points, or give them more widely separated observations or priors"
            .into(),
        blocks,
    }
}

/// The error for a singular reduced camera matrix, naming the blocks and parameters of its
/// null directions when S is small enough to decompose.
fn singular_cameras(
    st: &Structure,
    rows: &[Vec<f64>],
    problem: &Problem,
    reason: &str,
) -> SolveError {
    let dirs = null_directions(st, rows, MAX_DIAGNOSIS_PARAMS);
    let mut blocks: Vec<BlockId> = Vec::new();
    let mut desc = Vec::new();
    for d in &dirs {
        let parts: Vec<String> = d
            .iter()
            .take(6)
            .filter_map(|&(s, w)| {
                let cb = st
                    .blocks
                    .iter()
                    .find(|cb| s >= cb.offset && s < cb.offset + cb.size)?;
                if !blocks.contains(&cb.id) {
                    blocks.push(cb.id);
                }
                Some(format!(
                    "{} {} ({w:+.2})",
                    cb.id,
                    param_name(problem, cb.id, s - cb.offset)
                ))
            })
            .collect();
        desc.push(parts.join(" + "));
    }
    let details = if dirs.is_empty() {
        format!("the reduced camera matrix is singular at the solution ({reason})")
    } else {
        format!(
            "{} direction(s) of the camera parameters are undetermined ({reason}): {}",
            dirs.len(),
            desc.join("; ")
        )
    };
    SolveError::RankDeficient {
        details,
        fix: "fix or give priors to the parameters named, or add observations that separate them"
            .into(),
        blocks,
    }
}

/// Name of parameter `k` (compacted numbering for intrinsics) of a camera block.
fn param_name(problem: &Problem, id: BlockId, k: usize) -> String {
    match id {
        BlockId::Pose(_) => ["rx", "ry", "rz", "tx", "ty", "tz"]
            .get(k)
            .map_or_else(|| format!("#{k}"), |s| (*s).to_string()),
        BlockId::Intrinsics(i) => problem
            .intrinsics
            .get(i)
            .and_then(|b| {
                let cam: &Camera = &b.camera;
                let free: Vec<usize> = (0..cam.params.len()).filter(|&p| !b.fixed[p]).collect();
                let names = cam.model.param_names();
                free.get(k)
                    .and_then(|&p| names.get(p))
                    .map(|s| s.to_string())
            })
            .unwrap_or_else(|| format!("#{k}")),
        BlockId::Point(_) => ["x", "y", "z"]
            .get(k)
            .map_or_else(|| format!("#{k}"), |s| (*s).to_string()),
    }
}
