//! Typed errors of collinear-camera.
//!
//! Every failure of a lens-model operation is a value of [`CameraError`]; nothing in this crate
//! panics on user input, and a non-finite input or result is reported instead of returned as a
//! wrong number.

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, CameraError>;

/// Why a camera operation failed.
///
/// Pixel values in the variants use the collinear pixel convention: (0, 0) is the centre of the
/// top-left pixel, u right, v down.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// The parameter vector does not have the length the lens model requires.
    #[error("lens model {model} takes {expected} parameters, got {got}")]
    WrongParameterCount {
        /// Stable name of the lens model (see `LensModel::name`).
        model: String,
        /// Number of parameters the model takes.
        expected: usize,
        /// Number of parameters supplied.
        got: usize,
    },
    /// A parameter value is not acceptable (non-finite, non-positive focal length, ...).
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name as in `LensModel::param_names`.
        name: String,
        /// The offending value.
        value: f64,
        /// Why it is rejected and what is accepted.
        reason: String,
    },
    /// Width or height of the image is zero.
    #[error("invalid image size {width} x {height} px: both must be at least 1")]
    InvalidImageSize {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// An input point or pixel contains NaN or an infinity.
    #[error("non-finite input: {what}")]
    NonFiniteInput {
        /// Which input, with its value.
        what: String,
    },
    /// A perspective (non-fisheye) model cannot image a point with z <= 0 in the camera frame.
    #[error("point is not in front of the camera (z = {z}); this lens model needs z > 0")]
    PointBehindCamera {
        /// z of the point in the camera frame (z forward).
        z: f64,
    },
    /// The point or ray is outside the region where the lens model is a valid, one-to-one mapping
    /// (fisheye theta >= pi, distortion that folds back, a pole of the rational model, ...).
    #[error("outside the valid region of the lens model: {what}")]
    OutsideValidRegion {
        /// What exactly failed, with the values involved.
        what: String,
    },
    /// Iterative unprojection did not reach the required accuracy.
    #[error(
        "unprojection of pixel ({u}, {v}) did not converge after {iterations} iterations \
         (reprojection residual {residual_px} px)"
    )]
    UnprojectionDidNotConverge {
        /// Pixel column (0 = centre of the left-most pixel).
        u: f64,
        /// Pixel row (0 = centre of the top pixel, v down).
        v: f64,
        /// Iterations used.
        iterations: usize,
        /// Remaining reprojection residual in pixels.
        residual_px: f64,
    },
    /// A lens-model name is not known.
    #[error("unknown lens model {name:?}; known models: {known}")]
    UnknownModel {
        /// The name that was asked for.
        name: String,
        /// The names that are accepted.
        known: String,
    },
    /// A conversion between two lens models is not exact for this camera.
    #[error("cannot convert {from} to {to}: {reason}")]
    NotConvertible {
        /// Source model name.
        from: String,
        /// Target model name.
        to: String,
        /// Why the conversion would not be exact.
        reason: String,
    },
    /// Fitting one model to another failed.
    #[error("model fit failed: {reason}")]
    FitFailed {
        /// Why, including any solver message.
        reason: String,
    },
    /// A batch call got an output slice whose length differs from the input's.
    #[error(
        "batch of {points} points but {out} output slots; pass an output slice of the same \
         length as the points"
    )]
    BatchLengthMismatch {
        /// Number of input points.
        points: usize,
        /// Length of the output slice.
        out: usize,
    },
}

impl CameraError {
    /// The camera centre itself, which no central model can project.
    pub(crate) fn centre_has_no_direction() -> CameraError {
        CameraError::OutsideValidRegion {
            what: "the camera centre (0, 0, 0) has no direction".to_string(),
        }
    }
}
