//! Closed-form initialisation for planar targets: a homography per image (robust to gross
//! errors), Zhang's intrinsics, and a pose per image.

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::homography::ransac_homography;
use collinear_geom::ransac::RansacOptions;
use collinear_geom::transform::Rigid3;
use collinear_io::{ImageObservations, ObservationSet, TargetField};
use nalgebra::{Matrix3, Vector2};

use crate::{intrinsics_from_homographies, pose_from_homography, CalibError, Result};

/// Starting values for a planar calibration.
#[derive(Clone, Debug)]
pub struct PlanarInit {
    /// Pinhole camera matrix (pixels), distortion ignored.
    pub k: Matrix3<f64>,
    /// `cam_from_target` of each image of the observation set; `None` for images that could not
    /// be initialised (too few points), which refinement then leaves out.
    pub cam_from_target: Vec<Option<Rigid3>>,
}

/// Minimum points for a homography that RANSAC can check.
const MIN_POINTS_PER_IMAGE: usize = 6;

/// Initialises the camera `camera` of `observations` from its images of the planar `target`.
pub fn initialise_planar(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
) -> Result<PlanarInit> {
    check_planar(target)?;
    let size = observations
        .cameras
        .get(camera)
        .ok_or_else(|| CalibError::InvalidInput(format!("no camera {camera} in the observations")))?
        .image_size;
    let threshold_px = 0.01 * f64::from(size.width.max(size.height)).max(1.0);
    let homographies: Vec<Option<Matrix3<f64>>> = observations
        .images
        .iter()
        .map(|image| {
            (image.camera == camera)
                .then(|| image_homography(image, target, threshold_px))
                .flatten()
        })
        .collect();
    let usable: Vec<Matrix3<f64>> = homographies.iter().flatten().copied().collect();
    if usable.len() < 3 {
        return Err(CalibError::TooFewImages {
            usable: usable.len(),
            total: observations.images.len(),
            needed: 3,
            hint: format!(
                "each image needs at least {MIN_POINTS_PER_IMAGE} target points whose ids are in the target file"
            ),
        });
    }
    let k = intrinsics_from_homographies(&usable)?;
    let cam_from_target = homographies
        .iter()
        .map(|h| h.and_then(|h| pose_from_homography(&k, &h).ok()))
        .collect();
    Ok(PlanarInit { k, cam_from_target })
}

fn check_planar(target: &TargetField) -> Result<()> {
    let extent = target
        .points
        .iter()
        .flat_map(|p| [p.xyz[0].abs(), p.xyz[1].abs()])
        .fold(0.0, f64::max);
    let max_z = target
        .points
        .iter()
        .map(|p| p.xyz[2].abs())
        .fold(0.0, f64::max);
    if max_z > 1e-9 * extent.max(1.0) {
        return Err(CalibError::InvalidInput(format!(
            "the planar initialisation needs all target points at z = 0, but a point has |z| = {max_z}; 3D fields are initialised by DLT resection"
        )));
    }
    Ok(())
}

/// Homography target plane -> pixels of one image, `None` when it has too few points or RANSAC
/// finds no consistent model.
fn image_homography(
    image: &ImageObservations,
    target: &TargetField,
    threshold_px: f64,
) -> Option<Matrix3<f64>> {
    let (plane, pixels): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = image
        .points
        .iter()
        .filter_map(|obs| {
            let p = target.point(obs.id)?;
            Some((Vector2::new(p.xyz[0], p.xyz[1]), Vector2::new(obs.u, obs.v)))
        })
        .unzip();
    if plane.len() < MIN_POINTS_PER_IMAGE {
        return None;
    }
    let options = RansacOptions {
        threshold: threshold_px,
        ..RansacOptions::default()
    };
    ransac_homography(&plane, &pixels, &options)
        .ok()
        .map(|(h, _inliers)| h)
}

/// A camera of `model` whose focal lengths and principal point come from K and whose other
/// parameters are zero (no distortion): the starting point of refinement.
pub fn camera_from_pinhole(model: LensModel, k: &Matrix3<f64>, size: ImageSize) -> Result<Camera> {
    let params = model
        .param_names()
        .iter()
        .map(|name| match *name {
            "fx" => k[(0, 0)],
            "fy" => k[(1, 1)],
            "c" => 0.5 * (k[(0, 0)] + k[(1, 1)]),
            "cx" => k[(0, 2)],
            "cy" => k[(1, 2)],
            "skew" => k[(0, 1)],
            _ => 0.0,
        })
        .collect();
    Ok(Camera::new(model, params, size)?)
}
