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
//! Under the stochastic model `r sigma0^2 ~ chi2(r)`; [`Summary::chi2`] is the two-sided test
//! at 5% against 1 ([`Chi2Test`], quantiles from [`crate::distribution`]).

use nalgebra::{DMatrix, Matrix3, Matrix6};

use crate::distribution::{chi2_cdf, chi2_quantile, chi2_sf};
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

/// Two-sided chi-square test of the a posteriori variance factor against its a priori value.
///
/// With whitened residuals and an a priori standard deviation of unit weight `s0` (1 when the
/// observation sigmas are right), `T = v^T P v / s0^2 ~ chi2(r)` under the stochastic model.
/// The test passes when `T` lies in `[chi2_{alpha/2}(r), chi2_{1-alpha/2}(r)]`; the p-value is
/// `2 min(F(T), 1 - F(T))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chi2Test {
    /// `r * sigma0^2 / s0^2` (equals `v^T P v` for `s0 = 1`).
    pub statistic: f64,
    /// `alpha / 2` quantile of chi2(r).
    pub lower: f64,
    /// `1 - alpha / 2` quantile of chi2(r).
    pub upper: f64,
    /// Whether `lower <= statistic <= upper`.
    pub passes: bool,
    /// Degrees of freedom `r` (the redundancy).
    pub dof: usize,
    /// Significance level of the two-sided test.
    pub alpha: f64,
    /// The a priori standard deviation of unit weight tested against.
    pub sigma0_apriori: f64,
    /// Two-sided p-value `2 min(F(T), 1 - F(T))`.
    pub p_value: f64,
}

impl Chi2Test {
    /// The test of `statistic = v^T P v` with `dof` degrees of freedom against `s0 = 1` at
    /// `alpha = 0.05`.
    pub fn new(statistic: f64, dof: usize) -> Option<Chi2Test> {
        Chi2Test::with_level(statistic, dof, 1.0, 0.05)
    }

    /// The test of `vtpv = v^T P v` (whitened residuals) with `dof` degrees of freedom against
    /// the a priori standard deviation of unit weight `sigma0_apriori` at level `alpha`.
    /// `None` when `dof = 0`, `alpha` is not in (0, 1) or `sigma0_apriori` is not > 0.
    pub fn with_level(vtpv: f64, dof: usize, sigma0_apriori: f64, alpha: f64) -> Option<Chi2Test> {
        if dof == 0 || !(alpha > 0.0 && alpha < 1.0) || !(sigma0_apriori > 0.0) {
            return None;
        }
        let r = dof as f64;
        let statistic = vtpv / (sigma0_apriori * sigma0_apriori);
        let lower = chi2_quantile(0.5 * alpha, r);
        let upper = chi2_quantile(1.0 - 0.5 * alpha, r);
        let p_value = (2.0 * chi2_cdf(statistic, r).min(chi2_sf(statistic, r))).min(1.0);
        Some(Chi2Test {
            statistic,
            lower,
            upper,
            passes: statistic >= lower && statistic <= upper,
            dof,
            alpha,
            sigma0_apriori,
            p_value,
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
                "  chi2 {:.1} in [{:.1}, {:.1}] (p {:.3}): {}",
                c.statistic,
                c.lower,
                c.upper,
                c.p_value,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// At the upper quantile the two-sided p-value equals alpha; the interval holds the
    /// tabulated chi2(100) quantiles; the a priori sigma0 scales the statistic.
    #[test]
    fn chi2_test_levels_and_p_values() {
        let t = Chi2Test::with_level(100.0, 100, 1.0, 0.05).unwrap();
        assert!((t.lower - 74.221_927).abs() < 1e-4 && (t.upper - 129.561_197).abs() < 1e-4);
        assert!(t.passes && t.p_value > 0.9);
        let at_upper = Chi2Test::with_level(t.upper, 100, 1.0, 0.05).unwrap();
        assert!(
            (at_upper.p_value - 0.05).abs() < 1e-9,
            "{}",
            at_upper.p_value
        );
        // sigma0 = 1.2 against an a priori 1.2 passes, against 1 it fails.
        let vtpv = 100.0 * 1.44;
        assert!(Chi2Test::with_level(vtpv, 100, 1.2, 0.05).unwrap().passes);
        let f = Chi2Test::with_level(vtpv, 100, 1.0, 0.05).unwrap();
        assert!(!f.passes && f.p_value < 0.05);
        assert!(Chi2Test::with_level(1.0, 0, 1.0, 0.05).is_none());
        assert!(Chi2Test::with_level(1.0, 5, 1.0, 1.5).is_none());
    }
}
