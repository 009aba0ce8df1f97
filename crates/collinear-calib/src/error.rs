/// Errors of calibration workflows; each says what was wrong with the data and what to do.
#[derive(Clone, Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibError {
    #[error("too few usable images: {usable} of {total} (need at least {needed}); {hint}")]
    TooFewImages {
        usable: usize,
        total: usize,
        needed: usize,
        hint: String,
    },
    #[error("the data cannot determine the calibration: {0}")]
    Undetermined(String),
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error(
        "too many outliers: data snooping rejected {rejected} of {total} observations; {hint}"
    )]
    TooManyOutliers {
        rejected: usize,
        total: usize,
        hint: String,
    },
    #[error("lens model {model} cannot be calibrated here: {reason}")]
    UnsupportedModel { model: String, reason: String },
    #[error(transparent)]
    Geom(#[from] collinear_geom::GeomError),
    #[error(transparent)]
    Camera(#[from] collinear_camera::CameraError),
}

/// Result with [`CalibError`].
pub type Result<T> = std::result::Result<T, CalibError>;
