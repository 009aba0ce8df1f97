//! The error type of collinear-geom.
//!
//! Every fallible function in this crate returns [`Result`]. Nothing in the crate panics on
//! user input: empty slices, mismatched lengths, NaN and degenerate geometry all come back as a
//! [`GeomError`] whose message says what was wrong and, where possible, how to fix it.

use thiserror::Error;

/// What went wrong in a geometric computation.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum GeomError {
    /// Fewer data than the estimator's minimum.
    #[error("too few points: need at least {needed}, got {got}")]
    TooFewPoints {
        /// The minimum the estimator needs.
        needed: usize,
        /// How many were given.
        got: usize,
    },
    /// The data do not determine the result (collinear points, zero baseline, ...).
    /// `what` names the degeneracy and what would fix it.
    #[error("degenerate configuration: {what}")]
    Degenerate {
        /// What is degenerate and what would fix it.
        what: String,
    },
    /// An input or an intermediate value is NaN or infinite.
    #[error("non-finite value: {what}")]
    NonFinite {
        /// Which value was not finite.
        what: String,
    },
    /// An iterative method stopped without converging.
    #[error("no convergence after {iterations} iterations")]
    NoConvergence {
        /// Iterations performed.
        iterations: usize,
    },
    /// An argument is outside its valid domain (mismatched lengths, negative weights, ...).
    #[error("invalid input: {what}")]
    InvalidInput {
        /// What was invalid.
        what: String,
    },
    /// A problem too large to hold within the memory limit, refused before allocating.
    #[error(
        "the adjustment needs at least {estimate_gib:.1} GiB ({residuals} residuals x \
         {unknowns} unknowns, held densely), above the limit of {limit_gib:.1} GiB: use fewer \
         images or points, or raise the limit (collinear: --max-memory-gb)"
    )]
    MemoryLimit {
        /// Rows of the Jacobian.
        residuals: usize,
        /// Columns of the Jacobian.
        unknowns: usize,
        /// The estimate, GiB.
        estimate_gib: f64,
        /// The limit, GiB.
        limit_gib: f64,
    },
    /// The system refused the memory of a problem within the limit.
    #[error(
        "the adjustment needs at least {estimate_gib:.1} GiB ({residuals} residuals x \
         {unknowns} unknowns, held densely) and the system could not provide it: use fewer \
         images or points, or free memory"
    )]
    OutOfMemory {
        /// Rows of the Jacobian.
        residuals: usize,
        /// Columns of the Jacobian.
        unknowns: usize,
        /// The estimate, GiB.
        estimate_gib: f64,
    },
}

/// `std::result::Result` with [`GeomError`].
pub type Result<T> = std::result::Result<T, GeomError>;

pub(crate) fn invalid(what: impl Into<String>) -> GeomError {
    GeomError::InvalidInput { what: what.into() }
}

pub(crate) fn degenerate(what: impl Into<String>) -> GeomError {
    GeomError::Degenerate { what: what.into() }
}

pub(crate) fn non_finite(what: impl Into<String>) -> GeomError {
    GeomError::NonFinite { what: what.into() }
}

/// Errors unless two slices have the same length; `what` names them in the message.
pub(crate) fn check_same_len(a: usize, b: usize, what: &str) -> Result<()> {
    if a == b {
        Ok(())
    } else {
        Err(invalid(format!("{what}: lengths differ ({a} vs {b})")))
    }
}

/// Errors unless at least `needed` items were given.
pub(crate) fn check_count(got: usize, needed: usize) -> Result<()> {
    if got >= needed {
        Ok(())
    } else {
        Err(GeomError::TooFewPoints { needed, got })
    }
}
