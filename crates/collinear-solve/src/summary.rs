//! What the solver did: costs, per-iteration log, termination, timings and statistics.
//!
//! Cost is `0.5 * sum rho(|e|^2)` over whitened residuals (the Ceres convention, so with unit
//! sigmas and the trivial loss it is half the sum of squared pixel residuals).
//!
//! A posteriori variance factor (Gauss-Markov, whitened residuals, no robust weights):
//!
//! ```text
//! sigma0^2 = v^T P v / r,   r = m - n   (residuals minus free parameters; datum included)
//! ```
//!
//! Under the stochastic model `r sigma0^2 ~ chi2(r)`; the two-sided 95% test uses the
//! Wilson-Hilferty approximation of the quantiles (relative error < 1e-3 for r >= 10).

use nalgebra::{DMatrix, Matrix3, Matrix6};

use crate::options::LinearSolverKind;

/// Why the solver stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Termination {
    /// An accepted step reduced the cost by less than `function_tolerance` (relative).
    FunctionTolerance,
    /// The gradient fell below `gradient_tolerance`.
    GradientTolerance,
    /// The step fell below `parameter_tolerance` (relative).
    ParameterTolerance,
    /// `max_iterations` reached; the best point is returned.
    MaxIterations,
    /// The damping grew beyond 1e32 without an acceptable step.
    NoProgress,
}

impl Termination {
    /// Whether the solver converged (every reason but `MaxIterations` and `NoProgress`).
    pub fn converged(&self) -> bool {
        !matches!(self, Termination::MaxIterations | Termination::NoProgress)
    }
}

/// One Levenberg-Marquardt iteration (accepted or rejected step).
#[derive(Clone, Debug)]
pub struct IterationLog {
    /// 0-based iteration.
    pub iteration: usize,
    /// Cost after this iteration (unchanged when rejected).
    pub cost: f64,
    /// `(cost_before - cost_trial) / cost_before` of the trial step.
    pub relative_decrease: f64,
    /// Largest gradient component at the start of the iteration.
    pub gradient_max: f64,
    /// Euclidean norm of the step in solver parameters.
    pub step_norm: f64,
    /// Damping used for this step.
    pub lambda: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
    /// PCG iterations of the linear solve (0 for direct solvers).
    pub linear_iterations: usize,
    /// Wall time of the iteration, seconds.
    pub time_s: f64,
}

/// Two-sided chi-square test of `sigma0^2` against 1 at 95%.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chi2Test {
    /// `r * sigma0^2` (equals `v^T P v`).
    pub statistic: f64,
    /// 2.5% quantile of chi2(r).
    pub lower: f64,
    /// 97.5% quantile of chi2(r).
    pub upper: f64,
    /// Whether `lower <= statistic <= upper`.
    pub passes: bool,
}

impl Chi2Test {
    /// The test of `statistic = v^T P v` with `dof` degrees of freedom.
    pub fn new(statistic: f64, dof: usize) -> Option<Chi2Test> {
        if dof == 0 {
            return None;
        }
        let r = dof as f64;
        let q = |z: f64| {
            let a = 2.0 / (9.0 * r);
            r * (1.0 - a + z * a.sqrt()).powi(3)
        };
        let z = 1.959_963_984_540_054;
        let (lower, upper) = (q(-z).max(0.0), q(z));
        Some(Chi2Test {
            statistic,
            lower,
            upper,
            passes: statistic >= lower && statistic <= upper,
        })
    }
}

/// Covariances at convergence, **a priori** (`N^-1` of the whitened problem); multiply by
/// `sigma0_squared` for the a posteriori values ([`Covariance::a_posteriori`]).
#[derive(Clone, Debug, Default)]
pub struct Covariance {
    /// The a posteriori variance factor.
    pub sigma0_squared: f64,
    /// Per intrinsics block (`param_names()` order; rows/columns of fixed parameters zero),
    /// `None` when every parameter is fixed or not requested.
    pub intrinsics: Vec<Option<DMatrix<f64>>>,
    /// Requested poses: index and 6x6 covariance of `[r (rad), t]`.
    pub poses: Vec<(usize, Matrix6<f64>)>,
    /// Requested points: index and 3x3 covariance (object-space units squared).
    pub points: Vec<(usize, Matrix3<f64>)>,
}

impl Covariance {
    /// `sigma0^2 * m`.
    pub fn a_posteriori(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        m * self.sigma0_squared
    }
}

/// Correlation matrix of a covariance matrix (0 where a variance is 0).
pub fn correlation(cov: &DMatrix<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(cov.nrows(), cov.ncols(), |i, j| {
        let d = (cov[(i, i)] * cov[(j, j)]).sqrt();
        if d > 0.0 {
            cov[(i, j)] / d
        } else {
            0.0
        }
    })
}

/// The result of [`crate::solve`].
#[derive(Clone, Debug)]
pub struct Summary {
    /// Cost at the initial values.
    pub initial_cost: f64,
    /// Cost at the solution.
    pub final_cost: f64,
    /// Every iteration.
    pub iterations: Vec<IterationLog>,
    /// Why it stopped.
    pub termination: Termination,
    /// The reduced-system solver actually used.
    pub linear_solver: LinearSolverKind,
    /// Worker threads used.
    pub threads: usize,
    /// Residuals (2 per observation plus prior rows).
    pub num_residuals: usize,
    /// Free parameters (after the datum).
    pub num_free_params: usize,
    /// Camera-side parameters in the reduced system.
    pub num_camera_params: usize,
    /// Redundancy `r = m - n`.
    pub redundancy: usize,
    /// A posteriori standard deviation of unit weight (sqrt of `v^T P v / r`).
    pub sigma0: f64,
    /// Chi-square test of sigma0 (None when r = 0).
    pub chi2: Option<Chi2Test>,
    /// Seconds spent evaluating residuals and Jacobians.
    pub time_jacobian_s: f64,
    /// Seconds spent in Schur elimination and the reduced solve.
    pub time_linear_s: f64,
    /// Everything else.
    pub time_other_s: f64,
    /// Total wall time.
    pub time_total_s: f64,
    /// Covariance, when requested.
    pub covariance: Option<Covariance>,
    /// Non-fatal remarks (for example what the covariance does not include).
    pub warnings: Vec<String>,
}

impl Summary {
    /// One line: costs, iterations, termination, time.
    pub fn brief_report(&self) -> String {
        format!(
            "collinear-solve: cost {:.6e} -> {:.6e}, {} iterations, {:?}, {:.3} s, sigma0 {:.4}",
            self.initial_cost,
            self.final_cost,
            self.iterations.len(),
            self.termination,
            self.time_total_s,
            self.sigma0
        )
    }

    /// Several lines: sizes, settings, the iteration table, timings, statistics.
    pub fn full_report(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "collinear-solve report");
        let _ = writeln!(
            s,
            "  residuals {}  free parameters {}  camera parameters {}  redundancy {}",
            self.num_residuals, self.num_free_params, self.num_camera_params, self.redundancy
        );
        let _ = writeln!(
            s,
            "  linear solver {:?}  threads {}",
            self.linear_solver, self.threads
        );
        let _ = writeln!(
            s,
            "  iter      cost        rel.dec    |grad|max   |step|     lambda    ok  lin  time_s"
        );
        for it in &self.iterations {
            let _ = writeln!(
                s,
                "  {:4} {:.6e} {:+.3e} {:.3e} {:.3e} {:.3e} {:>3} {:4} {:.4}",
                it.iteration,
                it.cost,
                it.relative_decrease,
                it.gradient_max,
                it.step_norm,
                it.lambda,
                if it.accepted { "y" } else { "n" },
                it.linear_iterations,
                it.time_s
            );
        }
        let _ = writeln!(
            s,
            "  initial cost {:.6e}  final cost {:.6e}  termination {:?}",
            self.initial_cost, self.final_cost, self.termination
        );
        let _ = writeln!(
            s,
            "  time: jacobian {:.3} s  linear {:.3} s  other {:.3} s  total {:.3} s",
            self.time_jacobian_s, self.time_linear_s, self.time_other_s, self.time_total_s
        );
        let _ = write!(s, "  sigma0 {:.5}", self.sigma0);
        if let Some(c) = &self.chi2 {
            let _ = write!(
                s,
                "  chi2 {:.1} in [{:.1}, {:.1}]: {}",
                c.statistic,
                c.lower,
                c.upper,
                if c.passes { "pass" } else { "FAIL" }
            );
        }
        let _ = writeln!(s);
        for w in &self.warnings {
            let _ = writeln!(s, "  warning: {w}");
        }
        s
    }
}
