use collinear_camera::ImageSize;
use serde::{Deserialize, Serialize};

use crate::JsonDocument;

/// Measured image points of a capture: the input of calibration and adjustment.
///
/// Pixel coordinates have their origin at the centre of the top-left pixel, u right, v down.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservationSet {
    /// The physical cameras that took the images.
    pub cameras: Vec<CameraInfo>,
    /// One entry per image, in capture order.
    pub images: Vec<ImageObservations>,
}

impl JsonDocument for ObservationSet {
    const FORMAT: &'static str = "collinear-observations";
    const VERSION: u32 = 1;
}

/// A physical camera: images that share one calibration name the same camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub name: String,
    pub image_size: ImageSize,
}

/// The points measured in one image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageObservations {
    /// The image's name (a file name for real captures).
    pub name: String,
    /// Index into [`ObservationSet::cameras`].
    pub camera: usize,
    pub points: Vec<PointObservation>,
}

/// One measured target point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointObservation {
    /// The id of the target point (see [`crate::TargetField`]).
    pub id: u32,
    /// Pixel coordinates, origin at the centre of the top-left pixel.
    pub u: f64,
    pub v: f64,
    /// A priori standard deviation of u and v in pixels; absent means "use the default".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_px: Option<f64>,
}

impl ObservationSet {
    /// Checks what the types cannot: camera indices in range, finite coordinates, positive
    /// sigmas, no point id measured twice in one image. The message names the image.
    pub fn validate(&self) -> Result<(), String> {
        for image in &self.images {
            if image.camera >= self.cameras.len() {
                return Err(format!(
                    "image \"{}\" names camera {} but only {} camera(s) are listed",
                    image.name,
                    image.camera,
                    self.cameras.len()
                ));
            }
            let mut seen = std::collections::HashSet::new();
            for p in &image.points {
                if !(p.u.is_finite() && p.v.is_finite()) {
                    return Err(format!(
                        "image \"{}\", point {}: pixel coordinates are not finite",
                        image.name, p.id
                    ));
                }
                if let Some(s) = p.sigma_px {
                    if !(s.is_finite() && s > 0.0) {
                        return Err(format!(
                            "image \"{}\", point {}: sigma_px must be positive, got {s}",
                            image.name, p.id
                        ));
                    }
                }
                if !seen.insert(p.id) {
                    return Err(format!(
                        "image \"{}\": point {} is measured twice",
                        image.name, p.id
                    ));
                }
            }
        }
        Ok(())
    }

    /// Total number of measured points over all images.
    pub fn num_observations(&self) -> usize {
        self.images.iter().map(|i| i.points.len()).sum()
    }
}
