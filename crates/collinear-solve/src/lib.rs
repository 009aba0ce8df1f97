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
//! - [`statistics`]: [`Statistics`] of a solved problem: sigma0, redundancy, the chi-square
//!   test, joint covariance of any blocks, redundancy numbers and Baarda's w-test
//!   ([`ObservationTest`]); [`distribution`]: the chi-square CDF and quantiles.
//! - [`bal`]: reader, writer and adapter for Bundle Adjustment in the Large files.
//!
//! # Statistics
//!
//! Conventions: residuals are whitened by their a priori sigma (`e = (projected - measured) /
//! sigma_px`; priors `(x - mean) / sigma`), so the weight matrix is the identity and every
//! covariance the crate returns is the **a priori cofactor matrix** `Qxx = N^-1` of the
//! whitened normal matrix `N = J^T J` (multiply by `sigma0^2` for the a posteriori values).
//! With a robust loss, `J` carries the loss's IRLS weights at the solution.
//!
//! ```text
//! v^T P v  = sum e^2 (observations and priors, before the loss)
//! r        = m - n           residuals minus free parameters (datum parameters removed)
//! sigma0   = sqrt(v^T P v / r)
//! T        = v^T P v / s0^2 ~ chi2(r)        two-sided test at alpha, p = 2 min(F, 1 - F)
//! ```
//!
//! Covariance through the Schur complement (`S = U - W V^-1 W^T`, `Y = W V^-1`), never
//! forming `N^-1`: cameras `C_cc = S^-1` (columns of the requested blocks only), cross
//! `C_cp = -S^-1 Y`, points `C_pq = delta_pq V^-1 + Y_p^T S^-1 Y_q`. In a free network
//! ([`Datum::InnerConstraints`]) these are computed in an internal minimal datum and moved to
//! the inner constraints on the object points by the S-transformation
//! `C = T C_min T^T`, `T = I - G (E^T G)^-1 E^T` (`G`: the 7 similarity directions, `E`: their
//! point rows): the point block is the pseudo-inverse of the point normal matrix after
//! eliminating the cameras (minimum trace). Intrinsics, ratios of distances, angles and
//! residual statistics are datum invariant.
//!
//! Data snooping (Baarda): per observation `Qvv = I - J_o Qxx J_o^T` (2x2), redundancy
//! numbers `diag(Qvv)` (summing with the priors' `1 - w^2 Qxx[k, k]` to `r`),
//! `w = v / (s0 sqrt(qvv))` per coordinate (N(0, 1) under H0; the usual critical value 3.29
//! is alpha = 0.001) and `T = v^T Qvv^-1 v / s0^2` per image point (chi2(2)); see
//! [`Statistics::observation_tests`].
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
/// The chi-square distribution, shared with collinear-calib: see [`collinear_geom::distribution`].
pub use collinear_geom::distribution;
mod engine;
pub mod error;
mod linear;
pub mod loss;
pub mod options;
pub mod problem;
mod solver;
pub mod statistics;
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
pub use statistics::{ObservationTest, Statistics};
pub use summary::{correlation, Chi2Test, Covariance, IterationLog, Summary, Termination};

#[doc(hidden)]
pub mod testing {
    //! Hooks for the crate's own tests: the linearization, one reduced-system step with a
    //! chosen solver, and a solve with the row-group Schur assembly (large systems) forced.
    pub use crate::solver::{debug_linearization, debug_step, solve_row_major};
}
