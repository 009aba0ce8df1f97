//! How to solve: iteration limits, tolerances, the linear solver, threads, loss and datum.
//!
//! Levenberg-Marquardt solves `(J^T J + lambda D) dx = -J^T e` with
//! `D = clamp(diag(J^T J), 1e-6, 1e32)` (Marquardt scaling), points eliminated by the Schur
//! complement. Stopping rules (checked in this order each iteration):
//!
//! ```text
//! gradient   max_i |g_i| <= gradient_tolerance                       (g = J^T e, corrected)
//! parameter  |dx| <= parameter_tolerance (|x| + parameter_tolerance)
//! function   |cost_old - cost_new| <= function_tolerance * cost_old  (accepted step)
//! ```

use crate::error::{Result, SolveError};
use crate::loss::Loss;

/// The solver of the reduced camera system `S dc = rhs`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinearSolverKind {
    /// Dense Cholesky below [`SolverOptions::dense_max_camera_params`] camera parameters,
    /// sparse Cholesky above.
    #[default]
    Auto,
    /// Dense Cholesky (faer) of the reduced camera matrix: for few cameras.
    DenseSchur,
    /// Sparse supernodal Cholesky (faer) with the symbolic analysis done once.
    SparseSchur,
    /// Preconditioned conjugate gradients on the reduced camera matrix with a block-Jacobi
    /// (Schur-Jacobi) preconditioner.
    IterativeSchur,
}

/// How the 7-parameter similarity datum of the object space is fixed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Datum {
    /// By the problem itself: fixed parameters and priors (control points, fixed poses).
    #[default]
    AsGiven,
    /// Free network: inner constraints on the object points. The solution is the one whose
    /// points are closest (least squares, similarity) to the initial points; intrinsics,
    /// cost and the precision of estimable quantities do not depend on it. Requires that no
    /// pose or point has fixed parameters or a prior.
    InnerConstraints,
}

/// Which covariance blocks to compute at convergence.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CovarianceRequest {
    /// Every intrinsics block (and its correlations).
    pub intrinsics: bool,
    /// These poses.
    pub poses: Vec<usize>,
    /// These points.
    pub points: Vec<usize>,
}

/// Solver settings ("how"); the problem itself says "what".
#[derive(Clone, Debug)]
pub struct SolverOptions {
    /// Iterations (accepted or rejected steps) before [`crate::Termination::MaxIterations`].
    pub max_iterations: usize,
    /// Relative cost decrease of an accepted step below which the solver stops.
    pub function_tolerance: f64,
    /// Largest gradient component below which the solver stops.
    pub gradient_tolerance: f64,
    /// Relative step size below which the solver stops.
    pub parameter_tolerance: f64,
    /// Initial damping `lambda` relative to the Marquardt scaling.
    pub initial_lambda: f64,
    /// The reduced-system solver.
    pub linear_solver: LinearSolverKind,
    /// `Auto` switches from dense to sparse Cholesky above this many camera parameters.
    pub dense_max_camera_params: usize,
    /// Relative residual at which PCG stops (IterativeSchur).
    pub pcg_tolerance: f64,
    /// Most PCG iterations per solve.
    pub pcg_max_iterations: usize,
    /// Worker threads; 0 = rayon's default (all cores). Results do not depend on it beyond
    /// rounding in the dense factorisation.
    pub threads: usize,
    /// Robust loss of the reprojection residuals (priors are never robustified).
    pub loss: Loss,
    /// How the datum is fixed.
    pub datum: Datum,
    /// Covariance blocks to compute at convergence (empty = none).
    pub covariance: CovarianceRequest,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-8,
            initial_lambda: 1e-4,
            linear_solver: LinearSolverKind::Auto,
            dense_max_camera_params: 1500,
            pcg_tolerance: 1e-8,
            pcg_max_iterations: 500,
            threads: 0,
            loss: Loss::Trivial,
            datum: Datum::AsGiven,
            covariance: CovarianceRequest::default(),
        }
    }
}

impl SolverOptions {
    /// Checks every option's range; the error names the option.
    pub fn validate(&self) -> Result<()> {
        let nonneg = [
            ("function_tolerance", self.function_tolerance),
            ("gradient_tolerance", self.gradient_tolerance),
            ("parameter_tolerance", self.parameter_tolerance),
        ];
        for (option, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SolveError::InvalidOption {
                    option,
                    reason: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        let positive = [
            ("initial_lambda", self.initial_lambda),
            ("pcg_tolerance", self.pcg_tolerance),
        ];
        for (option, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SolveError::InvalidOption {
                    option,
                    reason: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        if self.pcg_max_iterations == 0 {
            return Err(SolveError::InvalidOption {
                option: "pcg_max_iterations",
                reason: "must be >= 1".into(),
            });
        }
        if let Some(a) = self.loss.scale_px() {
            if !(a.is_finite() && a > 0.0) {
                return Err(SolveError::InvalidOption {
                    option: "loss",
                    reason: format!("the scale must be finite and > 0 pixels, got {a}"),
                });
            }
        }
        Ok(())
    }
}
