//! Closed-form initialisation for planar targets, from nothing but the image size.
//!
//! Perspective lenses: a homography per image (robust to gross errors), the focal lengths with
//! the principal point at the image centre (Zhang's constraints, reduced as OpenCV does), and a
//! pose per image. Fisheye lenses: the images are too distorted for pixel homographies, so the
//! focal length is found by a one-dimensional search: for each candidate, the observations are
//! unprojected with the undistorted model (equidistant for Kannala-Brandt), and the focal length
//! whose plane-to-ray homographies best satisfy Zhang's constraints with K = I wins.

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::homography::{
    apply_homography, estimate_homography, ransac_homography, refine_homography,
};
use collinear_geom::ransac::RansacOptions;
use collinear_geom::transform::Rigid3;
use collinear_io::{ImageObservations, ObservationSet, TargetField};
use nalgebra::{Matrix3, Vector2};

use crate::{focal_from_homographies, pose_from_homography, CalibError, Result};

/// Starting values for a planar calibration.
#[derive(Clone, Debug)]
pub struct PlanarInit {
    /// The camera to refine: focal length(s) from the closed form, principal point at the image
    /// centre, distortion zero.
    pub camera: Camera,
    /// `cam_from_target` of each image of the observation set; `None` for images that could not
    /// be initialised (too few points), which refinement then leaves out.
    pub cam_from_target: Vec<Option<Rigid3>>,
}

/// Minimum points for a homography that RANSAC can check.
const MIN_POINTS_PER_IMAGE: usize = 6;
/// Minimum initialised images: Zhang's constraints need three views for a unique answer.
const MIN_IMAGES: usize = 3;

/// Initialises camera `camera` of `observations`, of lens model `model`, from its images of
/// the planar `target` (all points at z = 0).
pub fn initialise_planar(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
    model: LensModel,
) -> Result<PlanarInit> {
    check_planar(target)?;
    let size = observations
        .cameras
        .get(camera)
        .ok_or_else(|| CalibError::InvalidInput(format!("no camera {camera} in the observations")))?
        .image_size;
    let pairs: Vec<Option<Correspondences>> = observations
        .images
        .iter()
        .map(|image| {
            (image.camera == camera)
                .then(|| correspondences(image, target))
                .flatten()
        })
        .collect();
    let usable = pairs.iter().flatten().count();
    if usable < MIN_IMAGES {
        return Err(too_few(usable, observations.images.len()));
    }
    if model.is_perspective() {
        initialise_perspective(&pairs, size, model, observations.images.len())
    } else {
        initialise_by_focal_search(&pairs, size, model, observations.images.len())
    }
}

fn too_few(usable: usize, total: usize) -> CalibError {
    CalibError::TooFewImages {
        usable,
        total,
        needed: MIN_IMAGES,
        hint: format!(
            "each image needs at least {MIN_POINTS_PER_IMAGE} target points whose ids are in the target file"
        ),
    }
}

/// Target-plane points and the pixels they were measured at, in one image.
struct Correspondences {
    plane: Vec<Vector2<f64>>,
    pixels: Vec<Vector2<f64>>,
}

fn correspondences(image: &ImageObservations, target: &TargetField) -> Option<Correspondences> {
    let (plane, pixels): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = image
        .points
        .iter()
        .filter_map(|obs| {
            let p = target.point(obs.id)?;
            Some((Vector2::new(p.xyz[0], p.xyz[1]), Vector2::new(obs.u, obs.v)))
        })
        .unzip();
    (plane.len() >= MIN_POINTS_PER_IMAGE).then_some(Correspondences { plane, pixels })
}

fn image_centre(size: ImageSize) -> (f64, f64) {
    (
        0.5 * (f64::from(size.width) - 1.0),
        0.5 * (f64::from(size.height) - 1.0),
    )
}

/// A gross-error threshold in pixels that also tolerates what a homography cannot model.
fn loose_threshold_px(size: ImageSize) -> f64 {
    0.01 * f64::from(size.width.max(size.height)).max(1.0)
}

fn initialise_perspective(
    pairs: &[Option<Correspondences>],
    size: ImageSize,
    model: LensModel,
    total: usize,
) -> Result<PlanarInit> {
    let threshold = loose_threshold_px(size);
    let homographies: Vec<Option<Matrix3<f64>>> = pairs
        .iter()
        .map(|c| {
            c.as_ref()
                .and_then(|c| robust_homography(&c.plane, &c.pixels, threshold, 0.5))
        })
        .collect();
    let usable: Vec<Matrix3<f64>> = homographies.iter().flatten().copied().collect();
    if usable.len() < MIN_IMAGES {
        return Err(too_few(usable.len(), total));
    }
    let k = focal_from_homographies(&usable, image_centre(size))?;
    let cam_from_target = homographies
        .iter()
        .map(|h| h.and_then(|h| pose_from_homography(&k, &h).ok()))
        .collect();
    Ok(PlanarInit {
        camera: camera_from_pinhole(model, &k, size)?,
        cam_from_target,
    })
}

fn initialise_by_focal_search(
    pairs: &[Option<Correspondences>],
    size: ImageSize,
    model: LensModel,
    total: usize,
) -> Result<PlanarInit> {
    let (cx, cy) = image_centre(size);
    let width = f64::from(size.width);
    let camera_at = |f: f64| {
        camera_from_pinhole(
            model,
            &Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0),
            size,
        )
    };
    // Focal lengths from a 200-degree fisheye to a long lens, log-spaced, then refined by
    // golden-section search around the best.
    let candidates: Vec<f64> = (0..60)
        .map(|i| width * 0.05 * (60.0f64).powf(f64::from(i) / 59.0))
        .collect();
    let mut scored = Vec::with_capacity(candidates.len());
    for &f in &candidates {
        scored.push((f, constraint_misfit(&camera_at(f)?, pairs)));
    }
    let (best_index, _) = scored
        .iter()
        .enumerate()
        .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
        .ok_or_else(|| CalibError::Undetermined("no focal length candidates".into()))?;
    let lo = candidates[best_index.saturating_sub(1)];
    let hi = candidates[(best_index + 1).min(candidates.len() - 1)];
    let f = golden_section(lo, hi, |f| {
        camera_at(f).map_or(f64::INFINITY, |c| constraint_misfit(&c, pairs))
    });
    let camera = camera_at(f)?;
    if !constraint_misfit(&camera, pairs).is_finite() {
        return Err(CalibError::Undetermined(
            "no focal length makes the views of the plane consistent; check the target ids and the lens model".into(),
        ));
    }
    let threshold = loose_threshold_px(size) / f;
    let cam_from_target: Vec<Option<Rigid3>> = pairs
        .iter()
        .map(|c| {
            let (plane, rays) = normalised(&camera, c.as_ref()?);
            let h = robust_homography(&plane, &rays, threshold, 0.5 / f)?;
            pose_from_homography(&Matrix3::identity(), &h).ok()
        })
        .collect();
    let initialised = cam_from_target.iter().flatten().count();
    if initialised < MIN_IMAGES {
        return Err(too_few(initialised, total));
    }
    Ok(PlanarInit {
        camera,
        cam_from_target,
    })
}

/// Plane points and the normalised coordinates of their rays (rays at or beyond 90 degrees
/// have none and are dropped).
fn normalised(camera: &Camera, c: &Correspondences) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    c.plane
        .iter()
        .zip(&c.pixels)
        .filter_map(|(p, px)| Some((*p, camera.unproject_normalized(px).ok()?)))
        .unzip()
}

/// Mean squared violation of Zhang's constraints with K = I (h1 . h2 = 0, |h1| = |h2|, both
/// scale-free) over the images: zero when the rays are those of the true focal length.
fn constraint_misfit(camera: &Camera, pairs: &[Option<Correspondences>]) -> f64 {
    let mut sum = 0.0;
    let mut count = 0usize;
    for c in pairs.iter().flatten() {
        let (plane, rays) = normalised(camera, c);
        if plane.len() < MIN_POINTS_PER_IMAGE {
            continue;
        }
        let Ok(h) = estimate_homography(&plane, &rays) else {
            continue;
        };
        let (h1, h2) = (h.column(0), h.column(1));
        let (n1, n2) = (h1.norm_squared(), h2.norm_squared());
        let e1 = h1.dot(&h2) / (n1 * n2).sqrt();
        let e2 = (n1 - n2) / (n1 + n2);
        sum += e1 * e1 + e2 * e2;
        count += 1;
    }
    if count < MIN_IMAGES {
        f64::INFINITY
    } else {
        sum / count as f64
    }
}

fn golden_section(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let a = hi - ratio * (hi - lo);
        let b = lo + ratio * (hi - lo);
        if f(a) < f(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    0.5 * (lo + hi)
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

/// Homography target plane -> `dst`, robust to gross errors: LO-RANSAC with a loose
/// `threshold` (a homography cannot follow lens distortion, so it must be loose, and lets
/// moderate gross errors in), then a refit on the points within 3 times the median transfer
/// error (the 99% point of a Rayleigh distribution is 2.6 medians), but at least `floor`.
fn robust_homography(
    plane: &[Vector2<f64>],
    dst: &[Vector2<f64>],
    threshold: f64,
    floor: f64,
) -> Option<Matrix3<f64>> {
    let options = RansacOptions {
        threshold,
        ..RansacOptions::default()
    };
    let (h, _) = ransac_homography(plane, dst, &options).ok()?;
    let errors: Vec<f64> = plane
        .iter()
        .zip(dst)
        .map(|(p, q)| apply_homography(&h, p).map_or(f64::INFINITY, |m| (m - q).norm()))
        .collect();
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied()?;
    let tight = (3.0 * median).max(floor);
    let (kept_plane, kept_dst): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = errors
        .iter()
        .zip(plane.iter().zip(dst))
        .filter(|(e, _)| **e <= tight)
        .map(|(_, (p, q))| (*p, *q))
        .unzip();
    if kept_plane.len() < MIN_POINTS_PER_IMAGE {
        return Some(h);
    }
    refine_homography(&kept_plane, &kept_dst, &h)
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
