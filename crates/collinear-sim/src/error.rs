/// Errors of the simulator: a spec that cannot be simulated, and what to change.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error("invalid simulation spec: {0}")]
    InvalidSpec(String),
    #[error("could not place the board in image {image} so that it is fully visible after {attempts} attempts: {hint}")]
    CannotPlaceBoard {
        image: usize,
        attempts: usize,
        hint: &'static str,
    },
    #[error(transparent)]
    Camera(#[from] collinear_camera::CameraError),
    #[error(transparent)]
    Geom(#[from] collinear_geom::GeomError),
}

/// Result with [`SimError`].
pub type Result<T> = std::result::Result<T, SimError>;
