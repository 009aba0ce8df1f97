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
    /// sigmas, no point id measured twice in one image, no image name twice for one camera
    /// (two cameras of a rig may share names), and no image whose points all lie outside its
    /// camera's image size (a size of 0 is unknown and not checked; some points outside is
    /// allowed). The message names the image.
    pub fn validate(&self) -> Result<(), String> {
        let mut names = std::collections::HashSet::new();
        for image in &self.images {
            let Some(camera) = self.cameras.get(image.camera) else {
                return Err(format!(
                    "image \"{}\" names camera {} but only {} camera(s) are listed",
                    image.name,
                    image.camera,
                    self.cameras.len()
                ));
            };
            if !names.insert((image.camera, image.name.as_str())) {
                return Err(format!(
                    "image {:?} is listed twice for camera {:?}; give each image once, with all its points",
                    image.name, camera.name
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
            outside_check(image, camera.image_size)?;
        }
        Ok(())
    }

    /// Total number of measured points over all images.
    pub fn num_observations(&self) -> usize {
        self.images.iter().map(|i| i.points.len()).sum()
    }
}

/// The error for an image whose points all lie outside `size` (pixel centres run from 0 to
/// width - 1, so the image spans -0.5 to width - 0.5).
fn outside_check(image: &ImageObservations, size: ImageSize) -> Result<(), String> {
    if size.width == 0 || size.height == 0 {
        return Ok(());
    }
    let (w, h) = (f64::from(size.width) - 0.5, f64::from(size.height) - 0.5);
    let inside = |p: &PointObservation| (-0.5..=w).contains(&p.u) && (-0.5..=h).contains(&p.v);
    match image.points.first() {
        Some(first) if !image.points.iter().any(inside) => Err(format!(
            "image {:?}: all {} points lie outside the {} x {} image (the first at u = {}, v = {}); give the right image size (--image-size WxH) or check that u, v are pixels from the top-left pixel",
            image.name,
            image.points.len(),
            size.width,
            size.height,
            first.u,
            first.v
        )),
        _ => Ok(()),
    }
}
