use std::path::PathBuf;

/// Errors of loading images and of detection's input checks. Each names the file (where there is
/// one) and says how to fix it. "Board not found" is not an error: detectors return `Ok(None)`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DetectError {
    /// The file could not be opened or read.
    #[error("cannot read image {path}: {source} (check that the file exists and is readable)")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The bytes are not a decodable PNG, JPEG or TIFF image (corrupt, truncated, other format).
    #[error(
        "cannot decode image {path}: {message} (the file is corrupt, truncated or not a PNG/JPEG/TIFF image; re-export it)"
    )]
    Decode { path: PathBuf, message: String },
    /// The image has no pixels.
    #[error("image {path} has zero size ({width} x {height} pixels); supply a non-empty image")]
    EmptyImage {
        path: PathBuf,
        width: u32,
        height: u32,
    },
    /// The header claims dimensions beyond what collinear will decode.
    #[error(
        "image {path} claims {width} x {height} pixels, more than the {max_pixels}-pixel limit (a corrupt header, or an image to crop or downscale first)"
    )]
    TooLarge {
        path: PathBuf,
        width: u32,
        height: u32,
        max_pixels: u64,
    },
    /// An output file (an overlay) could not be written.
    #[error("cannot write {path}: {message} (check that the folder exists and is writable)")]
    Write { path: PathBuf, message: String },
    /// Bad arguments to a detector (pattern size, options, an empty in-memory image).
    #[error("invalid detector input: {0}")]
    InvalidInput(String),
}

/// Result with [`DetectError`].
pub type Result<T, E = DetectError> = std::result::Result<T, E>;
