//! Errors of network adjustment. Each says what is wrong and what to do about it.

/// Errors of [`crate::adjust_network`] and the conversions of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NetworkError {
    /// The input cannot be adjusted as given (the message names the image, point or option).
    #[error("invalid network input: {0}")]
    InvalidInput(String),
    /// Initialisation found no usable start (the message says what is missing).
    #[error("cannot initialise the network: {0}")]
    Initialisation(String),
    /// A geometric step (resection, triangulation, similarity) failed.
    #[error("{context}: {source}")]
    Geometry {
        context: String,
        #[source]
        source: collinear_geom::GeomError,
    },
    /// A camera model operation failed.
    #[error("{context}: {source}")]
    Camera {
        context: String,
        #[source]
        source: collinear_camera::CameraError,
    },
    /// Data snooping would reject more than `NetworkOptions::max_rejected_fraction` of the
    /// observations: the model, the point ids or the sigmas are wrong, not a few marks.
    #[error("data snooping would reject {rejected} of {total} observations: {hint}")]
    TooManyOutliers {
        rejected: usize,
        total: usize,
        hint: String,
    },
    /// The bundle adjustment failed.
    #[error("bundle adjustment: {0}")]
    Solve(#[from] collinear_solve::SolveError),
    /// Reading an input file failed.
    #[error(transparent)]
    Io(#[from] collinear_io::IoError),
}

/// Result with [`NetworkError`].
pub type Result<T> = std::result::Result<T, NetworkError>;

pub(crate) fn geom(
    context: impl Into<String>,
) -> impl FnOnce(collinear_geom::GeomError) -> NetworkError {
    let context = context.into();
    move |source| NetworkError::Geometry { context, source }
}

pub(crate) fn camera(
    context: impl Into<String>,
) -> impl FnOnce(collinear_camera::CameraError) -> NetworkError {
    let context = context.into();
    move |source| NetworkError::Camera { context, source }
}
