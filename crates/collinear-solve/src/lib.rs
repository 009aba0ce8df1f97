//! collinear-solve: sparse bundle adjustment with Schur elimination and photogrammetric
//! statistics.
//!
//! The crate knows parameter blocks and residuals, not images or files (except the BAL
//! adapter in [`bal`]). The pieces, one concept per module:
//!
//! - [`problem`]: [`Problem`] (what is estimated and measured): intrinsics, poses, points,
//!   observations, fixed parameters and priors, and [`Problem::validate`].
//! - [`loss`]: robust [`Loss`] functions (scale in pixels) and the Triggs correction.
//! - [`options`]: [`SolverOptions`] (how to solve), [`LinearSolverKind`], [`Datum`].
//! - [`summary`]: [`Summary`] with the iteration log, termination, timings, sigma0, the
//!   chi-square test and [`Covariance`].
//! - [`solve`]: Levenberg-Marquardt with points eliminated by the Schur complement
//!   (internals: `structure` block layout, `engine` residuals/Jacobians/elimination, `linear`
//!   dense, sparse and PCG reduced solvers).
//! - [`bal`]: reader, writer and adapter for Bundle Adjustment in the Large files.
//!
//! Frames and units follow `docs/conventions.md`: `cam_from_world` poses
//! (`p_in_cam = R p_in_world + t`), camera x right, y down, z forward; pixels with (0, 0) at
//! the centre of the top-left pixel; angles in radians; residuals whitened by their sigma.
//! Cost is `0.5 * sum rho(|e|^2)` (Ceres's convention).
// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
#![warn(missing_docs)]
// `!(x > 0.0)` is the deliberate NaN-rejecting form of the range checks.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Small dense kernels index several arrays by the same row/column; iterator zips read worse.
#![allow(clippy::needless_range_loop)]

pub mod bal;
mod engine;
pub mod error;
mod linear;
pub mod loss;
pub mod options;
pub mod problem;
mod solver;
mod structure;
pub mod summary;

pub use error::{BlockId, Result, SolveError};
pub use loss::{Loss, LossValue};
pub use options::{CovarianceRequest, Datum, LinearSolverKind, SolverOptions};
pub use problem::{
    IntrinsicsBlock, IntrinsicsPrior, Observation, PointBlock, PointPrior, PoseBlock, PosePrior,
    Problem,
};
pub use solver::solve;
pub use summary::{correlation, Chi2Test, Covariance, IterationLog, Summary, Termination};

#[doc(hidden)]
pub mod testing {
    //! Hooks for the crate's own tests: the linearization, one reduced-system step with a
    //! chosen solver, and a solve with the row-major Schur assembly forced.
    pub use crate::solver::{debug_linearization, debug_step, solve_row_major};
}
