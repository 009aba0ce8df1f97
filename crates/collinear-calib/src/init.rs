//! Closed-form initialisation for planar targets, from nothing but the image size.
//!
//! The start assumes no lens type (a field of view from a long lens to beyond 180 degrees):
//!
//! 1. The focal length of an equidistant camera (Kannala-Brandt with k = 0, principal point at the
//!    image centre) by a one-dimensional search: for each candidate the observations are
//!    unprojected to unit rays, and the focal length whose plane-to-ray homographies
//!    ([`estimate_ray_homography`], valid for rays in any direction) best satisfy Zhang's
//!    constraints with K = I wins. Equidistant is the middle of the lens families: within 10% of
//!    a pinhole's radius up to 30 degrees off-axis, of a stereographic or equisolid fisheye's up
//!    to 90.
//! 2. A pose per image from its ray homography, the points whose rays it misses by more than
//!    three times the median (gross errors) left out of the start.
//! 3. Kannala-Brandt KB4 (`fx fy cx cy k1..k4`) refined on those points: the lens probe. KB4
//!    follows perspective and fisheye lenses alike over the observed region.
//! 4. The requested model fitted to the probe at the observed pixels
//!    ([`collinear_camera::fit::fit_model_at_pixels`]), with the probe's poses: an exact warm
//!    start wherever the model can follow the probe, so a wide lens does not start a
//!    perspective model in a wrong minimum.
//!
//! When the probe fails (too few usable rays) a perspective model falls back on Zhang's start:
//! a pixel homography per image (robust to gross errors), the focal lengths with the principal
//! point at the image centre (reduced as OpenCV does) and a pose per image.

use collinear_camera::fit::fit_model_at_pixels;
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::homography::{
    apply_homography, estimate_ray_homography, ransac_homography, refine_homography,
};
use collinear_geom::ransac::RansacOptions;
use collinear_geom::transform::Rigid3;
use collinear_io::{ImageObservations, ObservationSet, TargetField};
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::refine::{refine_core, RefineSetup, Weighting};
use crate::{
    focal_from_homographies, pose_from_homography, pose_from_ray_homography, CalibError, Result,
};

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

/// Largest relative standard deviation of the probe's focal length: beyond it the views do not
/// determine the focal length (views parallel to the image give 50% and more; a capture with
/// tilted views well under 1%).
const MAX_PROBE_FOCAL_SIGMA: f64 = 0.2;
/// Minimum points for a homography that RANSAC can check.
const MIN_POINTS_PER_IMAGE: usize = 6;
/// Minimum initialised images: Zhang's constraints need three views for a unique answer.
const MIN_IMAGES: usize = 3;

/// Initialises camera `camera` of `observations`, of lens model `model`, from its images of
/// the planar `target` (all points at z = 0), for any lens (module header).
pub fn initialise_planar(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
    model: LensModel,
) -> Result<PlanarInit> {
    initialise_planar_holding(observations, target, camera, model, &[])
}

/// [`initialise_planar`] with the parameters at indices `held` kept at their undistorted
/// values ([`camera_from_pinhole`]'s: zero, EUCM's beta one) in the warm start, as a
/// calibration that holds them fixed needs.
pub fn initialise_planar_holding(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
    model: LensModel,
    held: &[usize],
) -> Result<PlanarInit> {
    PlanarStarts::new(observations, target, camera)?.start(model, held)
}

/// What every start of one camera's planar capture shares: the correspondences and the lens
/// probe (steps 1-3 of the module header), computed once, so that starting several models
/// (psc's cleaning ladder) does not repeat the probe.
pub struct PlanarStarts {
    pairs: Vec<Option<Correspondences>>,
    size: ImageSize,
    total: usize,
    probe: Result<PlanarInit>,
}

impl PlanarStarts {
    /// The correspondences of camera `camera` and its lens probe. Errors: a target that is not
    /// planar, an unknown camera, too few usable images; a probe that fails is kept as its
    /// error (a perspective model then starts from Zhang's closed form).
    pub fn new(observations: &ObservationSet, target: &TargetField, camera: usize) -> Result<Self> {
        let (pairs, size) = planar_correspondences(observations, target, camera)?;
        let probe = lens_probe(observations, target, camera, &pairs, size);
        Ok(PlanarStarts {
            pairs,
            size,
            total: observations.images.len(),
            probe,
        })
    }

    /// The start of `model` (step 4 of the module header) with the parameters at `held` kept
    /// undistorted; Zhang's for a perspective model when the probe failed.
    pub fn start(&self, model: LensModel, held: &[usize]) -> Result<PlanarInit> {
        match &self.probe {
            Ok(probe) => start_from_probe(probe, model, &self.pairs, held),
            Err(_) if model.is_perspective() => {
                initialise_perspective(&self.pairs, self.size, model, self.total)
            }
            Err(e) => Err(e.clone()),
        }
    }
}

/// OpenCV's initialisation of a perspective model (its `calibrateCamera`'s, for parity):
/// Zhang's closed form on pixel homographies, principal point at the image centre, distortion
/// zero. Not for wide lenses, whose pixel homographies it cannot fit.
pub fn initialise_planar_closed_form(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
    model: LensModel,
) -> Result<PlanarInit> {
    if !model.is_perspective() {
        return Err(CalibError::InvalidInput(format!(
            "the closed-form initialisation is for perspective models; {model} is not one"
        )));
    }
    let (pairs, size) = planar_correspondences(observations, target, camera)?;
    initialise_perspective(&pairs, size, model, observations.images.len())
}

/// The correspondences of every image of camera `camera` (`None` for other cameras and images
/// with too few points) and the camera's image size.
fn planar_correspondences(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
) -> Result<(Vec<Option<Correspondences>>, ImageSize)> {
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
    Ok((pairs, size))
}

/// The lens model of the probe (steps 1-3 of the module header): Kannala-Brandt KB4.
pub const PROBE_MODEL: LensModel = LensModel::KB4;

/// Steps 1-3 of the module header: the equidistant focal search, the poses, and KB4 refined on
/// the points the ray homographies keep.
fn lens_probe(
    observations: &ObservationSet,
    target: &TargetField,
    camera: usize,
    pairs: &[Option<Correspondences>],
    size: ImageSize,
) -> Result<PlanarInit> {
    let total = observations.images.len();
    let (start, kept) = initialise_by_focal_search(pairs, size, PROBE_MODEL, total)?;
    let mut inliers = observations.clone();
    for (image, keep) in inliers.images.iter_mut().zip(&kept) {
        if image.camera != camera {
            continue;
        }
        match keep {
            Some(ids) => image.points.retain(|p| ids.contains(&p.id)),
            None => image.points.clear(),
        }
    }
    let lm = collinear_geom::LmOptions::default();
    let setup = RefineSetup {
        free_intrinsics: (0..PROBE_MODEL.num_params()).collect(),
        fx_from_fy: None,
        board_warp: None,
        weighting: Weighting::PerObservation {
            default_sigma_px: 1.0,
        },
        lm: &lm,
    };
    let refined = refine_core(
        &inliers,
        target,
        start.camera,
        &start.cam_from_target,
        &setup,
    )?;
    let (f, sigma_f) = (
        refined.calibration.camera.params[0],
        refined.calibration.param_sigmas[0],
    );
    // NaN sigmas (a singular probe) fail too.
    let determined = sigma_f < MAX_PROBE_FOCAL_SIGMA * f;
    if !determined {
        return Err(CalibError::Undetermined(format!(
            "the views of the plane do not constrain the focal length ({f:.1} +- {sigma_f:.1} px; are they all parallel to the image? tilt the target by 20 degrees or more in different directions)"
        )));
    }
    Ok(PlanarInit {
        camera: refined.calibration.camera,
        cam_from_target: refined.calibration.cam_from_target,
    })
}

/// Step 4 of the module header: `model` fitted to the probe at the observed pixels.
fn start_from_probe(
    probe: &PlanarInit,
    model: LensModel,
    pairs: &[Option<Correspondences>],
    held: &[usize],
) -> Result<PlanarInit> {
    if model == PROBE_MODEL && held.is_empty() {
        return Ok(probe.clone());
    }
    let size = probe.camera.image_size;
    let undistorted = camera_from_pinhole(model, &Matrix3::identity(), size)?;
    let held: Vec<(usize, f64)> = held
        .iter()
        .filter_map(|&i| Some((i, *undistorted.params.get(i)?)))
        .collect();
    let pixels: Vec<Vector2<f64>> = pairs
        .iter()
        .flatten()
        .flat_map(|c| c.pixels.iter().copied())
        .collect();
    let fit = fit_model_at_pixels(&probe.camera, model, &pixels, &held, FIT_ITERATIONS)?;
    Ok(PlanarInit {
        camera: fit.camera,
        cam_from_target: probe.cam_from_target.clone(),
    })
}

/// Iterations of the warm start's fit (it converges in a few; a model that cannot follow the
/// probe ends wherever it is, and the calibration's own adjustment goes on from there).
const FIT_ITERATIONS: usize = 100;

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
    ids: Vec<u32>,
}

fn correspondences(image: &ImageObservations, target: &TargetField) -> Option<Correspondences> {
    let mut c = Correspondences {
        plane: Vec::new(),
        pixels: Vec::new(),
        ids: Vec::new(),
    };
    for obs in &image.points {
        let Some(p) = target.point(obs.id) else {
            continue;
        };
        c.plane.push(Vector2::new(p.xyz[0], p.xyz[1]));
        c.pixels.push(Vector2::new(obs.u, obs.v));
        c.ids.push(obs.id);
    }
    (c.plane.len() >= MIN_POINTS_PER_IMAGE).then_some(c)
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

/// Steps 1 and 2 of the module header with `model` (distortion zero) as the undistorted
/// camera: the start, and per image the ids of the points its ray homography keeps (`None`
/// where it has none).
fn initialise_by_focal_search(
    pairs: &[Option<Correspondences>],
    size: ImageSize,
    model: LensModel,
    total: usize,
) -> Result<(PlanarInit, Vec<Option<Vec<u32>>>)> {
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
    // Trimming never cuts below half a pixel, as an angle.
    let floor = 0.5 / f;
    let (cam_from_target, kept): (Vec<Option<Rigid3>>, Vec<Option<Vec<u32>>>) = pairs
        .iter()
        .map(|c| {
            let Some((pose, ids)) = c.as_ref().and_then(|c| trimmed_pose(&camera, c, floor)) else {
                return (None, None);
            };
            (Some(pose), Some(ids))
        })
        .unzip();
    let initialised = cam_from_target.iter().flatten().count();
    if initialised < MIN_IMAGES {
        return Err(too_few(initialised, total));
    }
    Ok((
        PlanarInit {
            camera,
            cam_from_target,
        },
        kept,
    ))
}

/// Plane points, their unit rays through `camera` and their ids (points without a ray are
/// dropped).
fn rays(camera: &Camera, c: &Correspondences) -> (Vec<Vector2<f64>>, Vec<Vector3<f64>>, Vec<u32>) {
    let mut out = (Vec::new(), Vec::new(), Vec::new());
    for ((p, px), id) in c.plane.iter().zip(&c.pixels).zip(&c.ids) {
        if let Ok(ray) = camera.unproject(px) {
            out.0.push(*p);
            out.1.push(ray.normalize());
            out.2.push(*id);
        }
    }
    out
}

/// Angle between `ray` (unit) and the direction `h` gives plane point `p`.
fn ray_error(h: &Matrix3<f64>, p: &Vector2<f64>, ray: &Vector3<f64>) -> f64 {
    let d = h * Vector3::new(p.x, p.y, 1.0);
    d.angle(ray)
}

/// The pose of one image from its plane-to-ray homography, refitted without the points it
/// misses by more than three times the median angle (at least `floor`), and the ids it kept.
fn trimmed_pose(camera: &Camera, c: &Correspondences, floor: f64) -> Option<(Rigid3, Vec<u32>)> {
    let (plane, rays, ids) = rays(camera, c);
    if plane.len() < MIN_POINTS_PER_IMAGE {
        return None;
    }
    let h = estimate_ray_homography(&plane, &rays).ok()?;
    let errors: Vec<f64> = plane
        .iter()
        .zip(&rays)
        .map(|(p, r)| ray_error(&h, p, r))
        .collect();
    let keep = within_three_medians(&errors, floor)?;
    let h = if keep.len() >= MIN_POINTS_PER_IMAGE && keep.len() < plane.len() {
        let sub_plane: Vec<_> = keep.iter().map(|&i| plane[i]).collect();
        let sub_rays: Vec<_> = keep.iter().map(|&i| rays[i]).collect();
        estimate_ray_homography(&sub_plane, &sub_rays).unwrap_or(h)
    } else {
        h
    };
    let pose = pose_from_ray_homography(&h).ok()?;
    Some((pose, keep.iter().map(|&i| ids[i]).collect()))
}

/// Mean squared violation of Zhang's constraints with K = I (h1 . h2 = 0, |h1| = |h2|, both
/// scale-free) over the images, each from its plane-to-ray homography: zero when the rays are
/// those of the true focal length.
fn constraint_misfit(camera: &Camera, pairs: &[Option<Correspondences>]) -> f64 {
    let mut sum = 0.0;
    let mut count = 0usize;
    for c in pairs.iter().flatten() {
        let (plane, rays, _) = rays(camera, c);
        if plane.len() < MIN_POINTS_PER_IMAGE {
            continue;
        }
        let Ok(h) = estimate_ray_homography(&plane, &rays) else {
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
    let (kept_plane, kept_dst): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) =
        within_three_medians(&errors, floor)?
            .into_iter()
            .map(|i| (plane[i], dst[i]))
            .unzip();
    if kept_plane.len() < MIN_POINTS_PER_IMAGE {
        return Some(h);
    }
    refine_homography(&kept_plane, &kept_dst, &h)
        .ok()
        .or(Some(h))
}

/// Indices of the `errors` within three times their median (the 99% point of a Rayleigh
/// distribution is 2.6 medians), but at least `floor`; `None` when there are none.
fn within_three_medians(errors: &[f64], floor: f64) -> Option<Vec<usize>> {
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    let tight = (3.0 * sorted.get(sorted.len() / 2)?).max(floor);
    Some((0..errors.len()).filter(|&i| errors[i] <= tight).collect())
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
            // EUCM's beta = 1 with alpha = 0 is the pinhole, as zero is for every other term.
            "beta" => 1.0,
            _ => 0.0,
        })
        .collect();
    Ok(Camera::new(model, params, size)?)
}
