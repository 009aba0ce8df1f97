use serde::{Deserialize, Serialize};

use crate::{CameraRecord, JsonDocument, PoseRecord};

/// What a simulation really was, kept apart from the observations so that nothing an estimator
/// reads can leak the answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimulationTruth {
    /// Units of object space.
    pub units: String,
    /// True calibration of each camera, in the order of the observation file's cameras.
    pub cameras: Vec<CameraRecord>,
    /// True pose of each image, in the order of the observation file's images.
    pub images: Vec<TrueImage>,
    /// True object coordinates of every target point (boards: including their warp).
    pub points: Vec<TruePoint>,
    /// Standard deviation of the Gaussian noise added to every image coordinate, in pixels.
    pub noise_sigma_px: f64,
    /// The observations that were replaced by gross errors.
    pub outliers: Vec<Outlier>,
    /// The seed that reproduces the simulation.
    pub seed: u64,
}

impl JsonDocument for SimulationTruth {
    const FORMAT: &'static str = "collinear-truth";
    const VERSION: u32 = 1;
}

/// True pose of one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrueImage {
    pub name: String,
    pub cam_from_world: PoseRecord,
}

/// True object coordinates of one target point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruePoint {
    pub id: u32,
    pub xyz: [f64; 3],
}

/// One observation replaced by a gross error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outlier {
    pub image: String,
    pub id: u32,
    /// Size of the gross error in pixels.
    pub error_px: f64,
}
