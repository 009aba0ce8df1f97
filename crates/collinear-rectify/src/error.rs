//! Typed errors of collinear-rectify.

use collinear_camera::CameraError;

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, RectifyError>;

/// Why an undistortion or rectification step failed.
///
/// Pixels use collinear's convention: (0, 0) is the centre of the top-left pixel, u right,
/// v down.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RectifyError {
    /// The lens model could not be inverted at a pixel the computation needs (a distortion
    /// that folds back inside the image, a fisheye ray at 90 degrees or more, ...).
    #[error(
        "cannot unproject pixel ({u:.2}, {v:.2}) of the {model} camera: {source}; the \
         calibration is not invertible over the whole image (check its distortion \
         coefficients, or crop the image to the region where the model is valid)"
    )]
    NotInvertible {
        /// Pixel column.
        u: f64,
        /// Pixel row.
        v: f64,
        /// Lens model name.
        model: String,
        /// The camera's own error.
        source: CameraError,
    },
    /// A camera is not valid (parameter count, focal length, image size, ...).
    #[error("invalid {which} camera: {source}")]
    InvalidCamera {
        /// Which camera ("distorted", "rectified", "left", ...).
        which: &'static str,
        /// The camera's own error.
        source: CameraError,
    },
    /// An argument is out of range.
    #[error("invalid argument {name} = {value}: {reason}")]
    InvalidArgument {
        /// Argument name.
        name: &'static str,
        /// Its value, printed.
        value: String,
        /// What is accepted.
        reason: String,
    },
    /// The undistorted image region is degenerate (zero or negative extent), so no new
    /// camera maps it onto the image.
    #[error("degenerate undistorted region: {what}")]
    Degenerate {
        /// What is degenerate, with the numbers.
        what: String,
    },
    /// The image given to [`crate::remap`] has a size or pixel type the map cannot be applied
    /// to.
    #[error("cannot remap image: {what}")]
    Image {
        /// What is wrong and what is expected.
        what: String,
    },
}
