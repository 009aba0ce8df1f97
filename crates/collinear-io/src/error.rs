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
    /// A file that ends in the middle of what it has begun (a record cut short, a section
    /// missing): most often a copy or a write that was interrupted.
    #[error("{path}: line {line}: {what}; the file looks truncated (cut short while it was written or copied): export or copy it again")]
    Truncated {
        path: PathBuf,
        line: usize,
        what: String,
    },
    /// Observations that measure points the target does not have.
    #[error("{observations}: {count} observation(s) measure point ids that the target {target} does not have ({ids}); first: {first}. Check that the target matches the board or field in the images (its size, or its id numbering)", first = unknown_list(examples))]
    UnknownPointIds {
        observations: PathBuf,
        target: PathBuf,
        /// How many observations name an unknown id.
        count: usize,
        /// The target's ids, described (e.g. "ids 0 to 53").
        ids: String,
        /// The first few unknown ones: (image name, point id).
        examples: Vec<(String, u32)>,
    },
}

fn unknown_list(examples: &[(String, u32)]) -> String {
    examples
        .iter()
        .map(|(image, id)| format!("point {id} in image {image:?}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Result with [`IoError`].
pub type Result<T> = std::result::Result<T, IoError>;
