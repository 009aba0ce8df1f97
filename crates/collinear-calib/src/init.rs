//! Closed-form initialisation for planar targets: a homography per image (robust to gross
//! errors), Zhang's intrinsics, and a pose per image.

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::homography::{apply_homography, ransac_homography, refine_homography};
use collinear_geom::ransac::RansacOptions;
use collinear_geom::transform::Rigid3;
use collinear_io::{ImageObservations, ObservationSet, TargetField};
use nalgebra::{Matrix3, Vector2};

use crate::{focal_from_homographies, pose_from_homography, CalibError, Result};

/// Starting values for a planar calibration.
#[derive(Clone, Debug)]
pub struct PlanarInit {
    /// Pinhole camera matrix (pixels): focal lengths from the closed form, principal point at
    /// the image centre, distortion ignored.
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
    let centre = (
        0.5 * (f64::from(size.width) - 1.0),
        0.5 * (f64::from(size.height) - 1.0),
    );
    let k = focal_from_homographies(&usable, centre)?;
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
    let (h, _) = ransac_homography(&plane, &pixels, &options).ok()?;
    tighten(&plane, &pixels, h)
}

/// The first threshold must be loose, since a homography cannot follow lens distortion; it
/// also lets moderate gross errors in. Refit on the points within 3 times the median transfer
/// error (the 99% point of a Rayleigh distribution is 2.6 medians), which rejects those.
fn tighten(
    plane: &[Vector2<f64>],
    pixels: &[Vector2<f64>],
    h: Matrix3<f64>,
) -> Option<Matrix3<f64>> {
    let errors: Vec<f64> = plane
        .iter()
        .zip(pixels)
        .map(|(p, q)| apply_homography(&h, p).map_or(f64::INFINITY, |m| (m - q).norm()))
        .collect();
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied()?;
    let threshold = (3.0 * median).max(0.5);
    let (kept_plane, kept_pixels): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = errors
        .iter()
        .zip(plane.iter().zip(pixels))
        .filter(|(e, _)| **e <= threshold)
        .map(|(_, (p, q))| (*p, *q))
        .unzip();
    if kept_plane.len() < MIN_POINTS_PER_IMAGE {
        return Some(h);
    }
    refine_homography(&kept_plane, &kept_pixels, &h)
        .ok()
        .or(Some(h))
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
