//! Typed errors of collinear-solve.
//!
//! Every variant names what is wrong (file and line, block index, option name) and how to fix
//! it. Non-convergence is not an error: it is a [`crate::Termination`] in the summary.

use std::path::PathBuf;

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, SolveError>;

/// Which parameter block an error or a warning is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BlockId {
    /// `Problem::intrinsics[i]`.
    Intrinsics(usize),
    /// `Problem::poses[i]`.
    Pose(usize),
    /// `Problem::points[i]`.
    Point(usize),
}

impl std::fmt::Display for BlockId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BlockId::Intrinsics(i) => write!(f, "intrinsics block {i}"),
            BlockId::Pose(i) => write!(f, "pose {i}"),
            BlockId::Point(i) => write!(f, "point {i}"),
        }
    }
}

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// An observation refers to a block that does not exist.
    #[error("observation {observation}: {what} index {index} is out of range (the problem has {len}); fix the index or add the block")]
    UnknownIndex {
        /// Index into `Problem::observations`.
        observation: usize,
        /// "intrinsics", "pose" or "point".
        what: &'static str,
        /// The bad index.
        index: usize,
        /// Number of blocks of that kind.
        len: usize,
    },
    /// A value of the problem is not finite or out of its range.
    #[error("{what}: {reason}")]
    InvalidInput {
        /// Where the value is ("observation 12 pixel", "point 3 prior sigma", ...).
        what: String,
        /// What is wrong and how to fix it.
        reason: String,
    },
    /// An observed point cannot be projected at the initial values.
    #[error("observation {observation}: point {point} cannot be projected into image (pose {pose}) at the initial values: {source}; fix the initial pose or point, or drop the observation")]
    NotProjectable {
        /// Index into `Problem::observations`.
        observation: usize,
        /// Its pose index.
        pose: usize,
        /// Its point index.
        point: usize,
        /// The lens model's reason (for example the point is behind the camera).
        source: collinear_camera::CameraError,
    },
    /// A solver option is out of range.
    #[error("SolverOptions::{option}: {reason}")]
    InvalidOption {
        /// The option's field name.
        option: &'static str,
        /// What is wrong and the accepted range.
        reason: String,
    },
    /// The datum (gauge) or some blocks are not determined by the observations and constraints.
    #[error("the problem is rank deficient: {details}; {fix}")]
    RankDeficient {
        /// Which blocks or directions are undetermined.
        details: String,
        /// How to fix it.
        fix: String,
        /// The blocks concerned, empty where the defect is a global datum direction.
        blocks: Vec<BlockId>,
    },
    /// A linear-algebra failure that damping could not cure (or, for covariance, a singular
    /// normal matrix).
    #[error("linear solver failed: {0}")]
    LinearSolver(String),
    /// A BAL header count is larger than collinear reads ([`crate::bal::MAX_BAL_COUNT`]).
    #[error("{}:{line}: the header's number of {what} is {count}, more than the {limit} collinear reads; the header is damaged: fix its counts", path.display())]
    BalCount {
        /// The file.
        path: PathBuf,
        /// The line of the count.
        line: usize,
        /// "cameras", "points" or "observations".
        what: &'static str,
        /// The count the header states.
        count: u128,
        /// The largest count read.
        limit: usize,
    },
    /// A BAL problem would need more memory than the limit allows.
    #[error("{}: {what} needs about {:.2} GiB ({estimate_bytes} bytes) to read and adjust, more than the limit of {:.2} GiB ({limit_bytes} bytes); raise the limit with --max-memory-gb if the machine has the memory", path.display(), *estimate_bytes as f64 / GIB, *limit_bytes as f64 / GIB)]
    BalMemory {
        /// The file.
        path: PathBuf,
        /// What needs the memory ("the problem (2 cameras, 3 points, 6 observations)", "the
        /// file (12 bytes)").
        what: String,
        /// [`crate::bal::bal_memory_estimate`] of the header's counts plus the file's text, or
        /// the file's size before it is read.
        estimate_bytes: u64,
        /// The limit it exceeds.
        limit_bytes: u64,
    },
    /// Reading a BAL file failed.
    #[error("{}:{line}: {reason}", path.display())]
    Bal {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the file could not be opened).
        line: usize,
        /// What is wrong there.
        reason: String,
    },
}

/// Bytes in a GiB, for messages.
const GIB: f64 = (1u64 << 30) as f64;

pub(crate) fn invalid(what: impl Into<String>, reason: impl Into<String>) -> SolveError {
    SolveError::InvalidInput {
        what: what.into(),
        reason: reason.into(),
    }
}
