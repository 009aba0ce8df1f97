use std::path::PathBuf;

/// Errors of reading and writing collinear's files. Each names the file and says how to fix it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source} (does the folder exist and is it writable?)")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}:{column}: invalid JSON: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: expected a \"{expected}\" file but its \"format\" is \"{found}\"")]
    WrongFormat {
        path: PathBuf,
        expected: &'static str,
        found: String,
    },
    #[error(
        "{path}: \"{format}\" version {found} was written by a newer collinear (this one reads up to version {supported}); upgrade collinear"
    )]
    NewerVersion {
        path: PathBuf,
        format: &'static str,
        found: u32,
        supported: u32,
    },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
}

/// Result with [`IoError`].
pub type Result<T> = std::result::Result<T, IoError>;
