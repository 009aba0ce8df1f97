//! A small dense Levenberg-Marquardt solver.
//!
//! Minimises the cost `F(x) = 0.5 * |r(x)|^2` for problems of up to a few thousand parameters,
//! where factorising the dense normal matrix `J^T J` is affordable. Bundle adjustment with many
//! points needs a sparse solver; this one serves resection, PnP, triangulation, homography
//! refinement and single-camera calibration. The Jacobian is dense storage, but `J^T J` and
//! `J^T r` are formed only where its columns are non-zero ([`crate::normal::ColumnSupport`]),
//! once per accepted point, so a calibration's pose blocks cost little. A problem that declares
//! its arrowhead structure ([`ArrowLayout`]: shared unknowns, then per-image blocks) is not
//! scanned, and its damped system is solved by eliminating the blocks.
//!
//! Each iteration solves the damped normal equations
//!
//! ```text
//! (J^T J + lambda * D) dx = -J^T r,    D = diag(J^T J) clamped below by a floor
//! ```
//!
//! Marquardt's scaling `D` makes the damping invariant to the units of each parameter; the floor
//! keeps the system positive definite when a parameter does not (yet) affect the residuals. A step
//! is accepted when the gain ratio `rho = actual reduction / predicted reduction` is positive; the
//! damping then shrinks by Nielsen's rule `max(1/3, 1 - (2 rho - 1)^3)`, otherwise it grows by a
//! doubling factor. A trial point whose cost or Jacobian is not finite counts as a rejected step,
//! so problems with a restricted domain (a point that must stay in front of a camera) work as long
//! as the start is inside it.

use nalgebra::{DMatrix, DVector};

use crate::arrow::ArrowLayout;
use crate::error::{invalid, non_finite, GeomError, Result};
use crate::normal::ColumnSupport;

/// A nonlinear least-squares problem `min_x 0.5 * |r(x)|^2`.
pub trait LeastSquaresProblem {
    /// Length of the parameter vector `x`.
    fn num_params(&self) -> usize;
    /// Length of the residual vector `r(x)`.
    fn num_residuals(&self) -> usize;
    /// Fills residuals r(x) (len num_residuals) and, when asked, the Jacobian dr/dx
    /// (num_residuals x num_params, residuals on the rows).
    ///
    /// Both buffers arrive with the right size (the Jacobian zero-filled, or zero outside the
    /// declared [`LeastSquaresProblem::arrow_layout`] and to be overwritten inside it); an implementation
    /// must not resize them. It may return an error (for example when `x` leaves the
    /// problem's domain); the solver then treats the trial point as a rejected step, except at
    /// `x0`, where the error is returned.
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<()>;

    /// The arrowhead structure of the Jacobian, when the problem has one and declares it
    /// ([`ArrowLayout`]): the solver then forms `J^T J` from the layout instead of scanning the
    /// Jacobian, and eliminates the blocks instead of factorising all of `J^T J`. `evaluate`
    /// must then write no non-zero outside the layout, and a layout that does not fit the
    /// problem's sizes ([`ArrowLayout::check`]) is an `InvalidInput` error of the solve. `None`
    /// (the default): the solver finds the structure by scanning ([`ColumnSupport`]).
    fn arrow_layout(&self) -> Option<ArrowLayout> {
        None
    }
}

/// Settings of [`levenberg_marquardt`].
#[derive(Clone, Debug)]
pub struct LmOptions {
    /// Iterations (accepted or rejected steps) before stopping with [`Termination::MaxIterations`].
    pub max_iterations: usize,
    /// Stop when an accepted step reduces the cost by less than this fraction of the cost.
    pub function_tolerance: f64,
    /// Stop when `|dx| <= parameter_tolerance * (|x| + parameter_tolerance)`.
    pub parameter_tolerance: f64,
    /// Stop when the largest gradient component `max |J^T r|` is at most this.
    pub gradient_tolerance: f64,
    /// Initial damping, relative to the Marquardt scaling `diag(J^T J)`.
    pub initial_lambda: f64,
    /// A problem whose dense Jacobian and normal matrix ([`dense_memory_bytes`]) exceed this
    /// is refused before anything is allocated, with [`GeomError::MemoryLimit`].
    pub max_memory_bytes: u64,
}

/// The default of [`LmOptions::max_memory_bytes`]: 8 GiB.
pub const DEFAULT_MAX_MEMORY_BYTES: u64 = 8 << 30;

/// The bytes [`levenberg_marquardt`] holds for `m` residuals and `n` unknowns: the dense
/// Jacobian (m x n) and the normal matrix (n x n), 8 bytes each entry (saturating).
pub fn dense_memory_bytes(m: usize, n: usize) -> u64 {
    let (m, n) = (m as u64, n as u64);
    m.saturating_mul(n)
        .saturating_add(n.saturating_mul(n))
        .saturating_mul(8)
}

/// Errors with [`GeomError::MemoryLimit`] unless `m` residuals and `n` unknowns fit `limit`
/// ([`dense_memory_bytes`]): for callers that know a problem's size before building it.
pub fn check_dense_memory(m: usize, n: usize, limit: u64) -> Result<()> {
    let estimate = dense_memory_bytes(m, n);
    if estimate <= limit {
        return Ok(());
    }
    let gib = |bytes: u64| bytes as f64 / (1u64 << 30) as f64;
    Err(GeomError::MemoryLimit {
        residuals: m,
        unknowns: n,
        estimate_gib: gib(estimate),
        limit_gib: gib(limit),
    })
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            function_tolerance: 1e-12,
            parameter_tolerance: 1e-12,
            gradient_tolerance: 1e-12,
            initial_lambda: 1e-4,
            max_memory_bytes: DEFAULT_MAX_MEMORY_BYTES,
        }
    }
}

impl LmOptions {
    /// Checks that every tolerance is finite and non-negative and the damping positive.
    pub fn validate(&self) -> Result<()> {
        let tolerances = [
            ("function_tolerance", self.function_tolerance),
            ("parameter_tolerance", self.parameter_tolerance),
            ("gradient_tolerance", self.gradient_tolerance),
        ];
        for (name, value) in tolerances {
            if !(value.is_finite() && value >= 0.0) {
                return Err(invalid(format!(
                    "LmOptions::{name} must be finite and >= 0, got {value}"
                )));
            }
        }
        if !(self.initial_lambda.is_finite() && self.initial_lambda > 0.0) {
            return Err(invalid(format!(
                "LmOptions::initial_lambda must be finite and > 0, got {}",
                self.initial_lambda
            )));
        }
        if self.max_memory_bytes == 0 {
            return Err(invalid("LmOptions::max_memory_bytes must be > 0"));
        }
        Ok(())
    }
}

/// Why [`levenberg_marquardt`] stopped. All variants are normal terminations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The relative cost decrease of an accepted step fell below `function_tolerance`
    /// (or the cost reached zero).
    FunctionTolerance,
    /// The step became smaller than `parameter_tolerance` relative to `|x|`, or the damping
    /// grew so large that no further step can be taken.
    ParameterTolerance,
    /// The gradient fell below `gradient_tolerance`.
    GradientTolerance,
    /// `max_iterations` was reached; the best point so far is returned.
    MaxIterations,
}

/// Result of [`levenberg_marquardt`].
#[derive(Clone, Debug)]
pub struct LmSummary {
    /// The solution (the lowest-cost point visited).
    pub x: DVector<f64>,
    /// `0.5 * |r(x0)|^2`.
    pub initial_cost: f64,
    /// `0.5 * |r(x)|^2` at the solution.
    pub final_cost: f64,
    /// Iterations performed (accepted and rejected steps).
    pub iterations: usize,
    /// Why the solver stopped.
    pub termination: Termination,
    /// `J^T J` at the solution, for covariance: with residuals whitened to unit variance the
    /// covariance of `x` is its inverse; otherwise scale by `sigma0^2 = 2 * final_cost / (m - n)`.
    pub normal_matrix: DMatrix<f64>,
}

/// Damping beyond which a step is numerically zero: stop rather than spin.
const MAX_LAMBDA: f64 = 1e32;
/// Relative floor of the Marquardt scaling, so columns of zero keep the system definite.
const DIAG_FLOOR_RELATIVE: f64 = 1e-12;

/// Minimises `0.5 * |r(x)|^2` from `x0` by Levenberg-Marquardt.
///
/// Errors: `x0` of the wrong length, invalid options, or a residual/Jacobian at `x0` that is
/// not finite or has the wrong size. Reaching `max_iterations` is not an error.
pub fn levenberg_marquardt<P: LeastSquaresProblem + ?Sized>(
    problem: &P,
    x0: DVector<f64>,
    options: &LmOptions,
) -> Result<LmSummary> {
    options.validate()?;
    let n = problem.num_params();
    let m = problem.num_residuals();
    if x0.len() != n {
        return Err(invalid(format!(
            "x0 has {} entries but the problem has {n} parameters",
            x0.len()
        )));
    }
    if x0.iter().any(|v| !v.is_finite()) {
        return Err(non_finite("initial parameter vector x0"));
    }
    check_dense_memory(m, n, options.max_memory_bytes)?;
    let layout = problem.arrow_layout();
    if let Some(layout) = &layout {
        layout.check(m, n)?;
    }
    let mut solver = Solver::new(options.initial_lambda, layout);
    solver.jacobian.allocate(m, n)?;
    let mut state = State::at(problem, x0, m, n, &mut solver.jacobian)?;
    let initial_cost = state.cost;
    let mut iterations = 0;
    let termination = loop {
        if let Some(reason) = state.converged_by_gradient(options) {
            break reason;
        }
        if iterations >= options.max_iterations {
            break Termination::MaxIterations;
        }
        iterations += 1;
        match solver.step(problem, &mut state, options) {
            StepOutcome::Continue => {}
            StepOutcome::Stop(reason) => break reason,
        }
    };
    Ok(LmSummary {
        normal_matrix: state.normal,
        x: state.x,
        initial_cost,
        final_cost: state.cost,
        iterations,
        termination,
    })
}

/// The current (accepted) point with its residuals, gradient `J^T r` and normal matrix `J^T J`.
///
/// Both products are formed once per accepted point (rejected steps reuse them), from the
/// problem's [`ArrowLayout`] when it declares one, else over the row ranges where each Jacobian
/// column is non-zero ([`ColumnSupport`]): for a calibration the pose columns of different
/// images never overlap, which makes this the cheap part of an iteration.
struct State {
    x: DVector<f64>,
    residuals: DVector<f64>,
    gradient: DVector<f64>,
    normal: DMatrix<f64>,
    cost: f64,
}

impl State {
    /// Evaluates `problem` at `x`, its Jacobian into `buffer`.
    fn at<P: LeastSquaresProblem + ?Sized>(
        problem: &P,
        x: DVector<f64>,
        m: usize,
        n: usize,
        buffer: &mut JacobianBuffer,
    ) -> Result<Self> {
        let residuals = evaluate_full(problem, &x, m, n, buffer.zeroed(m, n))?;
        Self::from_evaluation(x, residuals, buffer)
    }

    /// The state at `x` from its residuals and its Jacobian (in `buffer`); the error (a
    /// non-finite cost or Jacobian) is reported only at x0, a trial point is just rejected.
    fn from_evaluation(
        x: DVector<f64>,
        residuals: DVector<f64>,
        buffer: &mut JacobianBuffer,
    ) -> Result<Self> {
        let jacobian = &buffer.matrix;
        debug_assert!(
            buffer.layout.as_ref().is_none_or(|l| l.holds(jacobian)),
            "the problem wrote outside its declared arrow layout"
        );
        let cost = half_squared_norm(&residuals);
        let (normal, gradient) = match &buffer.layout {
            Some(layout) => (
                layout.normal_matrix(jacobian),
                layout.gradient(jacobian, &residuals),
            ),
            None => {
                let support = ColumnSupport::of(jacobian);
                let products = (
                    support.normal_matrix(jacobian),
                    support.gradient(jacobian, &residuals),
                );
                buffer.support = Some(support);
                products
            }
        };
        // A NaN or infinite Jacobian entry lies inside its column's support (or the layout),
        // so it makes that column's diagonal entry of J^T J non-finite: no separate scan needed.
        if !cost.is_finite() || normal.diagonal().iter().any(|v| !v.is_finite()) {
            return Err(non_finite("residuals or Jacobian at the initial point x0"));
        }
        Ok(Self {
            gradient,
            normal,
            x,
            residuals,
            cost,
        })
    }

    fn converged_by_gradient(&self, options: &LmOptions) -> Option<Termination> {
        if self.cost == 0.0 {
            return Some(Termination::FunctionTolerance);
        }
        let g_max = self.gradient.amax();
        (g_max <= options.gradient_tolerance).then_some(Termination::GradientTolerance)
    }
}

enum StepOutcome {
    Continue,
    Stop(Termination),
}

/// An m x n matrix of zeros in memory the system hands out zeroed (calloc), whose pages are
/// only touched where they are written; `DMatrix::zeros` writes every entry (a memset of the
/// whole matrix, and a page fault per page). For large, mostly structurally zero Jacobians.
/// Aborts as `vec!` does when the memory is refused (`JacobianBuffer::allocate` asks first).
pub fn zeroed_matrix(m: usize, n: usize) -> DMatrix<f64> {
    DMatrix::from_vec(m, n, vec![0.0; m * n])
}

/// The damping state carried between iterations.
struct Solver {
    lambda: f64,
    nu: f64,
    /// The Jacobian buffer, allocated once per solve.
    jacobian: JacobianBuffer,
}

/// The m x n Jacobian storage reused by every evaluation, with the support of what it holds.
struct JacobianBuffer {
    matrix: DMatrix<f64>,
    /// Where `matrix` may be non-zero after the last accepted evaluation; `None` when that is
    /// unknown (never evaluated, or a trial point that was rejected or failed part-way: the next
    /// evaluation then zero-fills all of it). Not used with a layout.
    support: Option<ColumnSupport>,
    /// The problem's declared layout, which holds for every evaluation.
    layout: Option<ArrowLayout>,
}

impl JacobianBuffer {
    /// Allocates the buffer at m x n, zeroed: an error, not an abort, when the system refuses.
    fn allocate(&mut self, m: usize, n: usize) -> Result<()> {
        let refused = || GeomError::OutOfMemory {
            residuals: m,
            unknowns: n,
            estimate_gib: dense_memory_bytes(m, n) as f64 / (1u64 << 30) as f64,
        };
        let len = m.checked_mul(n).ok_or_else(refused)?;
        // The reservation asks the system for the memory and answers a refusal with an error;
        // it is given back untouched, and `vec!` of zeros then takes memory the system hands
        // out already zeroed (calloc), whose pages are only touched where the Jacobian is
        // written: a calibration's layout writes about 1/30 of a 70-view Jacobian's pages,
        // where filling the reservation with zeros wrote all of them (profiled: a third of
        // psc's time was page faults and memset).
        Vec::<f64>::new()
            .try_reserve_exact(len)
            .map_err(|_| refused())?;
        self.matrix = zeroed_matrix(m, n);
        Ok(())
    }

    /// The buffer zero-filled at m x n: only the last support is cleared when it is known
    /// (for a calibration about 1/6 of the matrix), else all of it.
    fn zeroed(&mut self, m: usize, n: usize) -> &mut DMatrix<f64> {
        let cleared = match (&self.layout, self.support.take()) {
            (Some(layout), _) if self.matrix.shape() == (m, n) => {
                layout.clear(&mut self.matrix);
                true
            }
            (None, Some(support)) => support.clear(&mut self.matrix),
            _ => false,
        };
        if !cleared {
            if self.matrix.shape() == (m, n) {
                // The slice's fill is a memset; the matrix's goes through an iterator.
                self.matrix.as_mut_slice().fill(0.0);
            } else {
                self.matrix = zeroed_matrix(m, n);
            }
        }
        &mut self.matrix
    }
}

impl Solver {
    fn new(lambda: f64, layout: Option<ArrowLayout>) -> Self {
        Self {
            lambda,
            nu: 2.0,
            jacobian: JacobianBuffer {
                matrix: DMatrix::zeros(0, 0),
                support: None,
                layout,
            },
        }
    }

    /// One iteration: solve the damped system, try the step, accept or reject it.
    fn step<P: LeastSquaresProblem + ?Sized>(
        &mut self,
        problem: &P,
        state: &mut State,
        options: &LmOptions,
    ) -> StepOutcome {
        let (normal, gradient) = (&state.normal, &state.gradient);
        let Some(dx) = self.damped_step(normal, gradient) else {
            return self.reject();
        };
        let x_norm = state.x.norm();
        if dx.norm() <= options.parameter_tolerance * (x_norm + options.parameter_tolerance) {
            return StepOutcome::Stop(Termination::ParameterTolerance);
        }
        // Predicted reduction of the quadratic model: -g.dx - 0.5 dx^T (J^T J) dx.
        let predicted = -gradient.dot(&dx) - 0.5 * dx.dot(&(normal * &dx));
        let x_new = &state.x + &dx;
        let (m, n) = (state.residuals.len(), state.x.len());
        // The trial point's Jacobian is evaluated with its residuals: most steps are accepted,
        // and one evaluation with the Jacobian costs less than one without plus one with. A
        // rejected step costs a Jacobian (and, without a layout, a full zero fill next time).
        let Ok(residuals) = evaluate_full(problem, &x_new, m, n, self.jacobian.zeroed(m, n)) else {
            return self.reject();
        };
        let new_cost = half_squared_norm(&residuals);
        if !new_cost.is_finite() {
            return self.reject();
        }
        let actual = state.cost - new_cost;
        let rho = if predicted > 0.0 {
            actual / predicted
        } else {
            -1.0
        };
        if !(rho > 0.0 && actual > 0.0) {
            return self.reject();
        }
        let Ok(new_state) = State::from_evaluation(x_new, residuals, &mut self.jacobian) else {
            return self.reject();
        };
        let old_cost = state.cost;
        *state = new_state;
        self.lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
        self.nu = 2.0;
        if actual <= options.function_tolerance * old_cost {
            return StepOutcome::Stop(Termination::FunctionTolerance);
        }
        StepOutcome::Continue
    }

    fn reject(&mut self) -> StepOutcome {
        self.lambda *= self.nu;
        self.nu *= 2.0;
        if self.lambda > MAX_LAMBDA || !self.lambda.is_finite() {
            return StepOutcome::Stop(Termination::ParameterTolerance);
        }
        StepOutcome::Continue
    }

    /// Solves `(N + lambda D) dx = -g`; None when the damped matrix is not positive definite.
    fn damped_step(&self, normal: &DMatrix<f64>, gradient: &DVector<f64>) -> Option<DVector<f64>> {
        let max_diag = normal.diagonal().amax();
        let floor = (DIAG_FLOOR_RELATIVE * max_diag).max(f64::MIN_POSITIVE);
        let mut damped = normal.clone();
        for i in 0..damped.nrows() {
            let d = damped[(i, i)];
            damped[(i, i)] = d + self.lambda * d.max(floor);
        }
        let dx = match &self.jacobian.layout {
            Some(layout) => layout.solve(&damped, &(-gradient))?,
            None => damped.cholesky()?.solve(&(-gradient)),
        };
        dx.iter().all(|v| v.is_finite()).then_some(dx)
    }
}

/// Residuals at `x`, and the Jacobian into `jacobian` (zero-filled, m x n).
fn evaluate_full<P: LeastSquaresProblem + ?Sized>(
    problem: &P,
    x: &DVector<f64>,
    m: usize,
    n: usize,
    jacobian: &mut DMatrix<f64>,
) -> Result<DVector<f64>> {
    let mut residuals = DVector::zeros(m);
    problem.evaluate(x, &mut residuals, Some(jacobian))?;
    if residuals.len() != m || jacobian.shape() != (m, n) {
        return Err(invalid(format!(
            "evaluate resized its buffers: residuals {} (expected {m}), Jacobian {:?} (expected {:?})",
            residuals.len(),
            jacobian.shape(),
            (m, n)
        )));
    }
    Ok(residuals)
}

fn half_squared_norm(r: &DVector<f64>) -> f64 {
    0.5 * r.norm_squared()
}

/// Central finite-difference Jacobian of `problem` at `x`, with per-parameter step
/// `step * max(1, |x_i|)`. For testing analytic Jacobians: with `step ~ 1e-6` its error is
/// about `step^2 * |r'''|` plus `eps * |r| / step`.
pub fn finite_difference_jacobian<P: LeastSquaresProblem + ?Sized>(
    problem: &P,
    x: &DVector<f64>,
    step: f64,
) -> Result<DMatrix<f64>> {
    let n = problem.num_params();
    let m = problem.num_residuals();
    if x.len() != n {
        return Err(invalid(format!(
            "x has {} entries but the problem has {n} parameters",
            x.len()
        )));
    }
    if !(step.is_finite() && step > 0.0) {
        return Err(invalid(format!("step must be finite and > 0, got {step}")));
    }
    let mut jacobian = DMatrix::zeros(m, n);
    let mut r_plus = DVector::zeros(m);
    let mut r_minus = DVector::zeros(m);
    for j in 0..n {
        let h = step * x[j].abs().max(1.0);
        let mut xp = x.clone();
        xp[j] += h;
        let mut xm = x.clone();
        xm[j] -= h;
        problem.evaluate(&xp, &mut r_plus, None)?;
        problem.evaluate(&xm, &mut r_minus, None)?;
        if r_plus.len() != m || r_minus.len() != m {
            return Err(invalid("evaluate resized the residual buffer"));
        }
        jacobian.set_column(j, &((&r_plus - &r_minus) / (2.0 * h)));
    }
    Ok(jacobian)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::GeomError;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Rosenbrock as least squares: r = (10 (x1 - x0^2), 1 - x0), minimum 0 at (1, 1).
    struct Rosenbrock;

    impl LeastSquaresProblem for Rosenbrock {
        fn num_params(&self) -> usize {
            2
        }
        fn num_residuals(&self) -> usize {
            2
        }
        fn evaluate(
            &self,
            x: &DVector<f64>,
            r: &mut DVector<f64>,
            j: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            r[0] = 10.0 * (x[1] - x[0] * x[0]);
            r[1] = 1.0 - x[0];
            if let Some(j) = j {
                j[(0, 0)] = -20.0 * x[0];
                j[(0, 1)] = 10.0;
                j[(1, 0)] = -1.0;
                j[(1, 1)] = 0.0;
            }
            Ok(())
        }
    }

    /// y = a * exp(b * t) + c observed at times `t`.
    struct ExpFit {
        t: Vec<f64>,
        y: Vec<f64>,
    }

    fn exp_model(p: &[f64; 3], t: f64) -> f64 {
        p[0] * (p[1] * t).exp() + p[2]
    }

    impl LeastSquaresProblem for ExpFit {
        fn num_params(&self) -> usize {
            3
        }
        fn num_residuals(&self) -> usize {
            self.t.len()
        }
        fn evaluate(
            &self,
            x: &DVector<f64>,
            r: &mut DVector<f64>,
            mut jac: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            let p = [x[0], x[1], x[2]];
            for (i, (&t, &y)) in self.t.iter().zip(&self.y).enumerate() {
                r[i] = exp_model(&p, t) - y;
                if let Some(j) = jac.as_deref_mut() {
                    let e = (p[1] * t).exp();
                    j[(i, 0)] = e;
                    j[(i, 1)] = p[0] * t * e;
                    j[(i, 2)] = 1.0;
                }
            }
            Ok(())
        }
    }

    fn exp_fit(sigma: f64, seed: u64) -> (ExpFit, [f64; 3]) {
        let truth = [2.0, -1.5, 0.5];
        let mut rng = StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).unwrap();
        let t: Vec<f64> = (0..60).map(|i| i as f64 * 0.05).collect();
        let y = t
            .iter()
            .map(|&t| exp_model(&truth, t) + noise.sample(&mut rng))
            .collect();
        (ExpFit { t, y }, truth)
    }

    /// Curves y = a_c exp(b t) + d_c sharing the rate b: unknowns [b | a_0 d_0 | a_1 d_1 | ...],
    /// curve c's residuals on rows 8c..8c+8. `declare` says whether it declares that layout.
    struct SharedRate {
        y: Vec<Vec<f64>>,
        declare: bool,
    }

    const RATE_TIMES: [f64; 8] = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.4, 2.0];

    impl LeastSquaresProblem for SharedRate {
        fn num_params(&self) -> usize {
            1 + 2 * self.y.len()
        }
        fn num_residuals(&self) -> usize {
            RATE_TIMES.len() * self.y.len()
        }
        fn evaluate(
            &self,
            x: &DVector<f64>,
            r: &mut DVector<f64>,
            mut jac: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            for (c, y) in self.y.iter().enumerate() {
                let (a, d) = (x[1 + 2 * c], x[2 + 2 * c]);
                for (i, (&t, &y)) in RATE_TIMES.iter().zip(y).enumerate() {
                    let row = RATE_TIMES.len() * c + i;
                    let e = (x[0] * t).exp();
                    r[row] = a * e + d - y;
                    if let Some(j) = jac.as_deref_mut() {
                        j[(row, 0)] = a * t * e;
                        j[(row, 1 + 2 * c)] = e;
                        j[(row, 2 + 2 * c)] = 1.0;
                    }
                }
            }
            Ok(())
        }
        fn arrow_layout(&self) -> Option<ArrowLayout> {
            let rows = (0..self.num_residuals()).map(|row| Some(row / RATE_TIMES.len()));
            self.declare
                .then(|| ArrowLayout::from_row_blocks(1, 2, self.y.len(), rows))
                .flatten()
        }
    }

    /// The declared layout changes how the normal equations are formed and solved, not the
    /// minimum: both runs end at the same point (the last iterations, which decide at the
    /// rounding level, may differ), which is the truth within the noise.
    #[test]
    fn a_declared_arrow_layout_gives_the_scanned_solution() {
        let mut rng = StdRng::seed_from_u64(5);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let truth = (-1.2, [(1.0, 0.2), (2.5, -0.4), (0.7, 1.0), (1.8, 0.0)]);
        let y: Vec<Vec<f64>> = truth
            .1
            .iter()
            .map(|&(a, d)| {
                RATE_TIMES
                    .iter()
                    .map(|&t| a * (truth.0 * t).exp() + d + noise.sample(&mut rng))
                    .collect()
            })
            .collect();
        let x0 = DVector::from_fn(9, |i, _| if i == 0 { -0.5 } else { 1.0 });
        let mut runs = [true, false].map(|declare| {
            let problem = SharedRate {
                y: y.clone(),
                declare,
            };
            assert_eq!(problem.arrow_layout().is_some(), declare);
            let mut r = DVector::zeros(problem.num_residuals());
            let mut j = DMatrix::zeros(problem.num_residuals(), 9);
            problem.evaluate(&x0, &mut r, Some(&mut j)).unwrap();
            if let Some(layout) = problem.arrow_layout() {
                assert!(layout.holds(&j));
            }
            levenberg_marquardt(&problem, x0.clone(), &LmOptions::default()).unwrap()
        });
        let scanned = runs[1].clone();
        let declared = &mut runs[0];
        assert!((&declared.x - &scanned.x).amax() < 1e-9);
        assert!((&declared.normal_matrix - &scanned.normal_matrix).amax() < 1e-9);
        // The rate from 32 points of noise 1e-3: its sigma is ~1e-3, so 5e-3 is a 5-sigma bound.
        assert!(
            (declared.x[0] - truth.0).abs() < 5e-3,
            "rate {}",
            declared.x[0]
        );
    }

    /// A layout that does not fit the problem is an error, not a silent wrong solve.
    #[test]
    fn a_layout_of_the_wrong_size_is_refused() {
        struct Wrong;
        impl LeastSquaresProblem for Wrong {
            fn num_params(&self) -> usize {
                3
            }
            fn num_residuals(&self) -> usize {
                4
            }
            fn evaluate(
                &self,
                x: &DVector<f64>,
                r: &mut DVector<f64>,
                _: Option<&mut DMatrix<f64>>,
            ) -> Result<()> {
                r.fill(x.sum());
                Ok(())
            }
            fn arrow_layout(&self) -> Option<ArrowLayout> {
                Some(ArrowLayout {
                    shared: 1,
                    block_size: 1,
                    block_rows: vec![(0, 2), (2, 6)],
                })
            }
        }
        let result = levenberg_marquardt(&Wrong, DVector::zeros(3), &LmOptions::default());
        assert!(
            matches!(result, Err(GeomError::InvalidInput { .. })),
            "{result:?}"
        );
    }

    #[test]
    fn rosenbrock_converges_to_the_minimum() {
        let x0 = DVector::from_vec(vec![-1.2, 1.0]);
        let s = levenberg_marquardt(&Rosenbrock, x0, &LmOptions::default()).unwrap();
        // The minimum is exact and isolated; a zero-residual problem converges quadratically,
        // so the solution is exact to round-off.
        assert!((s.x[0] - 1.0).abs() < 1e-9, "{:?}", s.x);
        assert!((s.x[1] - 1.0).abs() < 1e-9, "{:?}", s.x);
        assert!(s.final_cost < 1e-20);
        assert!(s.initial_cost > s.final_cost);
        assert_ne!(s.termination, Termination::MaxIterations);
    }

    #[test]
    fn rosenbrock_jacobian_matches_finite_differences() {
        let x = DVector::from_vec(vec![-0.7, 0.3]);
        let mut r = DVector::zeros(2);
        let mut j = DMatrix::zeros(2, 2);
        Rosenbrock.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        let fd = finite_difference_jacobian(&Rosenbrock, &x, 1e-6).unwrap();
        // Central differences of a quadratic are exact up to round-off eps*|r|/h ~ 1e-9.
        assert!((j - fd).amax() < 1e-7);
    }

    #[test]
    fn exponential_fit_recovers_truth_within_predicted_standard_errors() {
        let sigma = 0.01;
        let (problem, truth) = exp_fit(sigma, 7);
        let x0 = DVector::from_vec(vec![1.0, -1.0, 0.0]);
        let s = levenberg_marquardt(&problem, x0, &LmOptions::default()).unwrap();
        // With Gaussian noise sigma, cov(x) = sigma^2 (J^T J)^-1. Each estimate is then within
        // 4 standard errors of the truth with probability 0.99994 (and the seed is fixed).
        let cov = s.normal_matrix.clone().try_inverse().unwrap() * sigma * sigma;
        for k in 0..3 {
            let se = cov[(k, k)].sqrt();
            assert!(
                (s.x[k] - truth[k]).abs() < 4.0 * se,
                "param {k}: {} vs {} (se {se})",
                s.x[k],
                truth[k]
            );
        }
        // The residual RMS estimates sigma: sigma0^2 = 2 cost / (m - n) has relative standard
        // error sqrt(2 / (m - n)) = 0.19 for m - n = 57; allow 3 of those.
        let sigma0 = (2.0 * s.final_cost / 57.0).sqrt();
        assert!((sigma0 / sigma - 1.0).abs() < 3.0 * (2.0f64 / 57.0).sqrt());
        // At a least-squares minimum the gradient vanishes (relative to |J| |r|).
        let mut r = DVector::zeros(60);
        let mut j = DMatrix::zeros(60, 3);
        problem.evaluate(&s.x, &mut r, Some(&mut j)).unwrap();
        assert!(j.tr_mul(&r).amax() < 1e-8 * j.norm() * r.norm());
    }

    #[test]
    fn exponential_fit_jacobian_matches_finite_differences() {
        let (problem, _) = exp_fit(0.01, 3);
        let x = DVector::from_vec(vec![1.3, -0.8, 0.2]);
        let mut r = DVector::zeros(60);
        let mut j = DMatrix::zeros(60, 3);
        problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        let fd = finite_difference_jacobian(&problem, &x, 1e-6).unwrap();
        // Truncation error h^2 |r'''| / 6 with h = 1e-6 and |r'''| < 30 is < 1e-11.
        assert!((j - fd).amax() < 1e-8);
    }

    #[test]
    fn max_iterations_is_a_normal_termination() {
        let x0 = DVector::from_vec(vec![-1.2, 1.0]);
        let options = LmOptions {
            max_iterations: 2,
            ..LmOptions::default()
        };
        let s = levenberg_marquardt(&Rosenbrock, x0, &options).unwrap();
        assert_eq!(s.termination, Termination::MaxIterations);
        assert_eq!(s.iterations, 2);
        assert!(s.final_cost <= s.initial_cost);
    }

    /// r = sqrt(x) - 2: NaN for x < 0, so an undamped step from x = 0.01 leaves the domain.
    struct SqrtProblem;

    impl LeastSquaresProblem for SqrtProblem {
        fn num_params(&self) -> usize {
            1
        }
        fn num_residuals(&self) -> usize {
            1
        }
        fn evaluate(
            &self,
            x: &DVector<f64>,
            r: &mut DVector<f64>,
            j: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            r[0] = x[0].sqrt() - 2.0;
            if let Some(j) = j {
                j[(0, 0)] = 0.5 / x[0].sqrt();
            }
            Ok(())
        }
    }

    #[test]
    fn nan_trial_points_are_rejected_not_fatal() {
        // From x = 9 the Gauss-Newton step is -2 sqrt(9) * 1 = -6, to x = 3 (fine); from x = 100
        // it is -2 * 10 * 8 = -160, to x = -60, where the cost is NaN. LM must back off.
        let s = levenberg_marquardt(
            &SqrtProblem,
            DVector::from_vec(vec![100.0]),
            &LmOptions {
                initial_lambda: 1e-8,
                ..LmOptions::default()
            },
        )
        .unwrap();
        assert!((s.x[0] - 4.0).abs() < 1e-9, "{}", s.x[0]);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let wrong_len = levenberg_marquardt(&Rosenbrock, DVector::zeros(3), &LmOptions::default());
        assert!(matches!(wrong_len, Err(GeomError::InvalidInput { .. })));
        let nan = levenberg_marquardt(
            &Rosenbrock,
            DVector::from_vec(vec![f64::NAN, 0.0]),
            &LmOptions::default(),
        );
        assert!(matches!(nan, Err(GeomError::NonFinite { .. })));
        let nan_start = levenberg_marquardt(
            &SqrtProblem,
            DVector::from_vec(vec![-1.0]),
            &LmOptions::default(),
        );
        assert!(matches!(nan_start, Err(GeomError::NonFinite { .. })));
        let bad_options = LmOptions {
            initial_lambda: 0.0,
            ..LmOptions::default()
        };
        let r = levenberg_marquardt(&Rosenbrock, DVector::zeros(2), &bad_options);
        assert!(matches!(r, Err(GeomError::InvalidInput { .. })));
    }

    /// Claims a size no machine holds; evaluating it is an error, so only a check made before
    /// the first evaluation can report the memory.
    struct Huge;

    impl LeastSquaresProblem for Huge {
        fn num_params(&self) -> usize {
            324_000
        }
        fn num_residuals(&self) -> usize {
            5_400_000
        }
        fn evaluate(
            &self,
            _x: &DVector<f64>,
            _r: &mut DVector<f64>,
            _j: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            Err(invalid("evaluated"))
        }
    }

    #[test]
    fn a_problem_beyond_the_memory_limit_is_refused_before_allocating() {
        let r = levenberg_marquardt(&Huge, DVector::zeros(324_000), &LmOptions::default());
        let Err(e @ GeomError::MemoryLimit { .. }) = r else {
            panic!("expected MemoryLimit, got {r:?}");
        };
        // 8 (5.4e6 x 3.24e5 + 3.24e5^2) bytes = 14.8 TB = 13 494 GiB.
        let expected_gib = 8.0 * (5.4e6 * 3.24e5 + 3.24e5 * 3.24e5) / (1u64 << 30) as f64;
        let GeomError::MemoryLimit {
            estimate_gib,
            limit_gib,
            ..
        } = e
        else {
            unreachable!()
        };
        assert!(
            (estimate_gib / expected_gib - 1.0).abs() < 1e-9,
            "{estimate_gib}"
        );
        assert_eq!(limit_gib, 8.0);
        assert!(e.to_string().contains("--max-memory-gb"), "{e}");
        // The limit is the caller's: 64 bytes (2 x 2 + 2 x 2 entries of 8 bytes) is exactly enough.
        for (limit, fits) in [(64, true), (63, false)] {
            let options = LmOptions {
                max_memory_bytes: limit,
                ..LmOptions::default()
            };
            let r = levenberg_marquardt(&Rosenbrock, DVector::zeros(2), &options);
            assert_eq!(r.is_ok(), fits, "limit {limit}: {r:?}");
        }
        assert_eq!(dense_memory_bytes(usize::MAX, usize::MAX), u64::MAX);
    }

    /// No parameters and no residuals: the trivial problem must not panic.
    struct Empty;

    impl LeastSquaresProblem for Empty {
        fn num_params(&self) -> usize {
            0
        }
        fn num_residuals(&self) -> usize {
            0
        }
        fn evaluate(
            &self,
            _: &DVector<f64>,
            _: &mut DVector<f64>,
            _: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            Ok(())
        }
    }

    /// Resizes its residual buffer, which the solver must refuse.
    struct Resizer;

    impl LeastSquaresProblem for Resizer {
        fn num_params(&self) -> usize {
            1
        }
        fn num_residuals(&self) -> usize {
            2
        }
        fn evaluate(
            &self,
            _: &DVector<f64>,
            r: &mut DVector<f64>,
            _: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            *r = DVector::zeros(5);
            Ok(())
        }
    }

    #[test]
    fn empty_and_misbehaving_problems_do_not_panic() {
        let s = levenberg_marquardt(&Empty, DVector::zeros(0), &LmOptions::default()).unwrap();
        assert_eq!(s.final_cost, 0.0);
        assert!(matches!(
            levenberg_marquardt(&Resizer, DVector::zeros(1), &LmOptions::default()),
            Err(GeomError::InvalidInput { .. })
        ));
        assert!(finite_difference_jacobian(&Resizer, &DVector::zeros(1), 1e-6).is_err());
    }

    /// A parameter that does not affect the residuals: J has a zero column.
    struct Unobservable;

    impl LeastSquaresProblem for Unobservable {
        fn num_params(&self) -> usize {
            2
        }
        fn num_residuals(&self) -> usize {
            1
        }
        fn evaluate(
            &self,
            x: &DVector<f64>,
            r: &mut DVector<f64>,
            j: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            r[0] = x[0] - 3.0;
            if let Some(j) = j {
                j[(0, 0)] = 1.0;
            }
            Ok(())
        }
    }

    #[test]
    fn rank_deficient_problem_still_converges_on_the_observable_part() {
        let s = levenberg_marquardt(
            &Unobservable,
            DVector::from_vec(vec![0.0, 5.0]),
            &LmOptions::default(),
        )
        .unwrap();
        assert!((s.x[0] - 3.0).abs() < 1e-9);
        assert!(
            (s.x[1] - 5.0).abs() < 1e-6,
            "unobservable parameter drifted"
        );
    }
}
