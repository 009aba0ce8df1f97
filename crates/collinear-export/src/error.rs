use std::path::{Path, PathBuf};

use collinear_camera::CameraError;

/// Why an export or an import failed. Each variant names the format, the parameter or the
/// line, and what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The camera cannot be written exactly in this format.
    #[error("{format} cannot represent this {model} camera: {reason}")]
    NotRepresentable {
        format: &'static str,
        model: String,
        reason: String,
    },
    /// A file of another tool could not be understood; `line` 0 when the problem is not on one
    /// line (a missing key).
    #[error("{format}{}: {message}", if *line > 0 { format!(", line {line}") } else { String::new() })]
    Parse {
        format: &'static str,
        line: usize,
        message: String,
    },
    /// Values nested deeper than [`crate::MAX_NESTING_DEPTH`]: no file of the format nests
    /// so deep, so the file is damaged or of another kind.
    #[error("{format}, line {line}: values are nested more than {limit} levels deep (collinear reads at most {limit}; {format} files nest a few levels), so the file is damaged or not a {format} file")]
    TooDeep {
        format: &'static str,
        line: usize,
        limit: usize,
    },
    /// The camera in the result file is invalid (a missing or unknown parameter).
    #[error("the calibration's camera: {0}")]
    Record(String),
    #[error("cannot read {path}: {error}")]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A collinear file could not be read (the message names the file and the fix).
    #[error("{0}")]
    Collinear(String),
    /// An error inside a named file.
    #[error("{path}: {error}")]
    InFile {
        path: PathBuf,
        error: Box<ExportError>,
    },
    #[error(transparent)]
    Camera(#[from] CameraError),
}

impl ExportError {
    /// The same error, said to be in `path`.
    pub fn in_file(self, path: &Path) -> ExportError {
        ExportError::InFile {
            path: path.to_path_buf(),
            error: Box::new(self),
        }
    }
}

/// `Ok` while `depth` (1 at the top level) is within [`crate::MAX_NESTING_DEPTH`], else
/// [`ExportError::TooDeep`] at `line`.
pub(crate) fn check_depth(format: &'static str, line: usize, depth: usize) -> Result<()> {
    if depth > crate::MAX_NESTING_DEPTH {
        return Err(ExportError::TooDeep {
            format,
            line,
            limit: crate::MAX_NESTING_DEPTH,
        });
    }
    Ok(())
}

/// Result with [`ExportError`].
pub type Result<T> = std::result::Result<T, ExportError>;
