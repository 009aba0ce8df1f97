use serde::{Deserialize, Serialize};

use crate::{CameraRecord, JsonDocument, PoseRecord};

/// The result of a calibration: the camera, the precision of each parameter, the fit, and the
/// pose of every image. Parameters and sigmas are keyed by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationResult {
    /// Units of object space (the target's).
    pub units: String,
    pub camera: CameraRecord,
    /// Standard deviation of each estimated parameter (a posteriori, scaled by sigma0), by name.
    pub sigmas: serde_json::Map<String, serde_json::Value>,
    /// A posteriori standard deviation of unit weight.
    pub sigma0: f64,
    /// Degrees of freedom.
    pub redundancy: usize,
    /// RMS reprojection error sqrt(sum |d|^2 / N), pixels.
    pub rms_px: f64,
    pub images: Vec<CalibratedImage>,
}

impl JsonDocument for CalibrationResult {
    const FORMAT: &'static str = "collinear-calibration";
    const VERSION: u32 = 1;
}

/// One image of a calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibratedImage {
    pub name: String,
    /// `cam_from_world` (world: the target frame); absent when the image was left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cam_from_world: Option<PoseRecord>,
    pub num_points: usize,
    pub rms_px: f64,
}
