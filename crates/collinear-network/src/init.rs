//! Start values from nothing but the image size and the control points.
//!
//! 1. Principal distance: per image seeing at least 6 non-coplanar control points, the DLT
//!    projection matrix and its camera matrix; for a planar control field, Zhang's focal
//!    constraints on the control-plane homographies with the principal point at the image
//!    centre. The median (DLT) or the joint solution (planar) starts the camera, with the
//!    principal point at the centre and no distortion.
//! 2. Resection of every image that sees at least 4 control points (PnP), then triangulation
//!    of every other point seen by two posed images; then, in rounds, resection of the images
//!    that see at least [`MIN_RESECTION_POINTS`] known points (RANSAC PnP) and triangulation of
//!    the points they add, until nothing changes.
//! 3. A free network whose control orients no image (none, or too little) starts instead from
//!    the relative orientation of the image pair with the most shared points and enough
//!    parallax (essential matrix, RANSAC), in that pair's frame with a unit baseline; the
//!    rounds of step 2 then orient the rest. Its scale comes from scale bars, if any.

use std::collections::{BTreeMap, HashMap};

use collinear_camera::{Camera, LensModel};
use collinear_geom::robust::median;
use collinear_geom::{
    decompose_projection, dlt_projection_matrix, estimate_homography, ransac_pnp, relative_pose,
    solve_pnp, triangulate_linear, RansacOptions, Rigid3,
};
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{camera as camera_err, NetworkError, Result};

/// Known points an image needs before it is resected from triangulated points.
pub const MIN_RESECTION_POINTS: usize = 6;

/// One image's measurements: (point id, pixel).
pub(crate) type ImageMarks = Vec<(u32, Vector2<f64>)>;

/// What initialisation found.
#[derive(Clone, Debug)]
pub(crate) struct Start {
    pub camera: Camera,
    pub poses: Vec<Option<Rigid3>>,
    pub points: BTreeMap<u32, Vector3<f64>>,
    /// Images resected from control alone.
    pub from_control: usize,
    /// Resection/triangulation rounds after the first.
    pub rounds: usize,
}

/// Relative size of the smallest principal axis below which a point set counts as planar.
const PLANAR_RATIO: f64 = 0.02;

/// The control points' principal frame: returns `plane_from_world` and whether they are planar.
fn principal_frame(points: &[Vector3<f64>]) -> Option<(Rigid3, bool)> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - mean;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let e1: Vector3<f64> = eig.eigenvectors.column(order[0]).into();
    let e2: Vector3<f64> = eig.eigenvectors.column(order[1]).into();
    let e3 = e1.cross(&e2);
    let rotation = Matrix3::from_rows(&[e1.transpose(), e2.transpose(), e3.transpose()]);
    let largest = eig.eigenvalues[order[0]].max(0.0).sqrt();
    let smallest = eig.eigenvalues[order[2]].max(0.0).sqrt();
    let planar = smallest <= PLANAR_RATIO * largest;
    Some((Rigid3::new(rotation, -rotation * mean), planar))
}

/// The control points an image sees: (world point, pixel).
fn control_in(
    marks: &ImageMarks,
    control: &HashMap<u32, Vector3<f64>>,
) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>) {
    marks
        .iter()
        .filter_map(|(id, px)| control.get(id).map(|x| (*x, *px)))
        .unzip()
}

fn focal_guess(
    images: &[ImageMarks],
    control: &HashMap<u32, Vector3<f64>>,
    centre: Vector2<f64>,
) -> Result<f64> {
    let all: Vec<Vector3<f64>> = control.values().copied().collect();
    let (plane_from_world, planar) = principal_frame(&all).ok_or_else(|| {
        NetworkError::Initialisation(format!(
            "{} control point(s): at least 4 are needed to start without a camera guess",
            all.len()
        ))
    })?;
    if !planar {
        let focals: Vec<f64> = images
            .iter()
            .filter_map(|m| {
                let (w, px) = control_in(m, control);
                let p = dlt_projection_matrix(&w, &px).ok()?;
                let (k, _, _) = decompose_projection(&p).ok()?;
                Some(0.5 * (k[(0, 0)] + k[(1, 1)]))
            })
            .filter(|f| f.is_finite() && *f > 0.0)
            .collect();
        return median(&focals).ok_or_else(|| {
            NetworkError::Initialisation(
                "no image sees 6 or more non-coplanar control points, which the DLT needs; add \
                 control points or give an initial camera"
                    .into(),
            )
        });
    }
    let homographies: Vec<Matrix3<f64>> = images
        .iter()
        .filter_map(|m| {
            let (w, px) = control_in(m, control);
            if w.len() < 4 {
                return None;
            }
            let plane: Vec<Vector2<f64>> =
                w.iter().map(|p| plane_from_world.apply(p).xy()).collect();
            estimate_homography(&plane, &px).ok()
        })
        .collect();
    if homographies.len() < 2 {
        return Err(NetworkError::Initialisation(format!(
            "the control points are coplanar and only {} image(s) see 4 or more of them; \
             Zhang's focal constraints need 2 tilted views (or give an initial camera)",
            homographies.len()
        )));
    }
    let k = collinear_calib::focal_from_homographies(&homographies, (centre.x, centre.y))
        .map_err(|e| NetworkError::Initialisation(e.to_string()))?;
    Ok((k[(0, 0)] * k[(1, 1)]).sqrt())
}

/// The start camera: `model` with principal distance `f`, principal point at the centre.
fn start_camera(model: LensModel, f: f64, size: collinear_camera::ImageSize) -> Result<Camera> {
    let mut params = vec![0.0; model.num_params()];
    let centre = size.center();
    params[0] = f;
    params[1] = centre.x;
    params[2] = centre.y;
    Camera::new(model, params, size).map_err(camera_err("start camera"))
}

fn normalized(camera: &Camera, px: &Vector2<f64>) -> Option<Vector2<f64>> {
    camera.unproject_normalized(px).ok()
}

fn resect(
    camera: &Camera,
    marks: &ImageMarks,
    known: &BTreeMap<u32, Vector3<f64>>,
    threshold: f64,
) -> Option<Rigid3> {
    let (w, q): (Vec<Vector3<f64>>, Vec<Vector2<f64>>) = marks
        .iter()
        .filter_map(|(id, px)| Some((*known.get(id)?, normalized(camera, px)?)))
        .unzip();
    if w.len() < 4 {
        return None;
    }
    if w.len() < MIN_RESECTION_POINTS {
        return solve_pnp(&w, &q).ok();
    }
    ransac_pnp(&w, &q, threshold, &RansacOptions::default())
        .ok()
        .map(|(pose, _)| pose)
}

fn triangulate_new(
    camera: &Camera,
    images: &[ImageMarks],
    poses: &[Option<Rigid3>],
    points: &mut BTreeMap<u32, Vector3<f64>>,
) -> usize {
    let mut rays: HashMap<u32, (Vec<Rigid3>, Vec<Vector2<f64>>)> = HashMap::new();
    for (marks, pose) in images.iter().zip(poses) {
        let Some(pose) = pose else { continue };
        for (id, px) in marks {
            if points.contains_key(id) {
                continue;
            }
            if let Some(q) = normalized(camera, px) {
                let e = rays.entry(*id).or_default();
                e.0.push(*pose);
                e.1.push(q);
            }
        }
    }
    let mut added = 0;
    for (id, (cams, qs)) in rays {
        if cams.len() < 2 || widest_ray_angle_deg(&cams, &qs) < MIN_TRIANGULATION_ANGLE_DEG {
            continue;
        }
        let Ok(x) = triangulate_linear(&cams, &qs) else {
            continue;
        };
        if cams.iter().all(|c| c.apply(&x).z > 0.0) {
            points.insert(id, x);
            added += 1;
        }
    }
    added
}

/// Widest angle between two rays of a point to triangulate it at the start, degrees: nearly
/// parallel rays put it at an arbitrary depth (and later resections on it), so it waits for a
/// ray from farther away; incremental SfM uses 1-2 degrees.
pub const MIN_TRIANGULATION_ANGLE_DEG: f64 = 1.0;

/// The widest angle between any two of the rays (normalized image points `qs` of the cameras
/// `cams`), in world directions, degrees.
fn widest_ray_angle_deg(cams: &[Rigid3], qs: &[Vector2<f64>]) -> f64 {
    let directions: Vec<Vector3<f64>> = cams
        .iter()
        .zip(qs)
        .map(|(c, q)| (c.rotation.transpose() * Vector3::new(q.x, q.y, 1.0)).normalize())
        .collect();
    let mut widest: f64 = 0.0;
    for (i, a) in directions.iter().enumerate() {
        for b in &directions[i + 1..] {
            widest = widest.max(a.dot(b).clamp(-1.0, 1.0).acos());
        }
    }
    widest.to_degrees()
}

/// Fewest points two images must share to start a network by relative orientation.
pub const MIN_RELATIVE_POINTS: usize = 15;

/// Median angle between the two rays of the shared points below which a pair is too short a
/// baseline to start from, degrees.
const MIN_START_PARALLAX_DEG: f64 = 3.0;

/// Image pairs (most shared points first) whose relative orientation is tried at most.
const MAX_START_PAIRS: usize = 20;

/// The principal distance a network without usable control starts from, relative to the
/// larger image side: a normal lens (about 53 degrees across). The adjustment's first stage
/// frees it.
pub const FREE_START_FOCAL: f64 = 1.0;

/// The start of a network that no control can orient: the pair of images with the most shared
/// points whose relative orientation succeeds with enough parallax, image `first` at the world
/// origin and `second` one (arbitrary) unit away. `None` when no pair qualifies.
fn relative_start(
    camera: &Camera,
    images: &[ImageMarks],
    threshold: f64,
) -> Option<(usize, usize, Rigid3)> {
    // Ordered maps: the correspondences, and so RANSAC's samples, are the same every run.
    let rays: Vec<BTreeMap<u32, Vector2<f64>>> = images
        .iter()
        .map(|m| {
            m.iter()
                .filter_map(|(id, px)| Some((*id, normalized(camera, px)?)))
                .collect()
        })
        .collect();
    let mut pairs: Vec<(usize, usize, usize)> = Vec::new();
    for i in 0..rays.len() {
        for j in i + 1..rays.len() {
            let shared = rays[i].keys().filter(|id| rays[j].contains_key(id)).count();
            if shared >= MIN_RELATIVE_POINTS {
                pairs.push((shared, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    pairs.truncate(MAX_START_PAIRS);
    pairs.into_iter().find_map(|(_, i, j)| {
        let (x1, x2): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = rays[i]
            .iter()
            .filter_map(|(id, q)| Some((*q, *rays[j].get(id)?)))
            .unzip();
        let options = RansacOptions {
            threshold,
            ..RansacOptions::default()
        };
        let rel = relative_pose(&x1, &x2, &options).ok()?;
        if rel.num_inliers < MIN_RELATIVE_POINTS {
            return None;
        }
        let r = rel.cam2_from_cam1.rotation;
        let angles: Vec<f64> = x1
            .iter()
            .zip(&x2)
            .zip(&rel.inliers)
            .filter(|(_, ok)| **ok)
            .map(|((p, q), _)| {
                let a = Vector3::new(p.x, p.y, 1.0).normalize();
                let b = r.transpose() * Vector3::new(q.x, q.y, 1.0).normalize();
                a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees()
            })
            .collect();
        let parallax = median(&angles)?;
        (parallax >= MIN_START_PARALLAX_DEG).then_some((i, j, rel.cam2_from_cam1))
    })
}

/// Start values for the adjustment (see the module documentation). `initial`, when given,
/// replaces the focal-length step; `initial_poses` give the start of the images they name
/// (the others are resected). With `allow_relative` (a free network) a network whose control
/// orients fewer than two images starts from the relative orientation of its best image pair
/// instead, in an arbitrary frame and scale, and, without a camera guess, from a principal
/// distance of [`FREE_START_FOCAL`] times the larger image side.
pub(crate) fn initialise(
    images: &[ImageMarks],
    control: &HashMap<u32, Vector3<f64>>,
    model: LensModel,
    size: collinear_camera::ImageSize,
    (initial, initial_poses): (Option<&Camera>, Option<&[Option<Rigid3>]>),
    allow_relative: bool,
) -> Result<Start> {
    let camera = match (initial, focal_guess(images, control, size.center())) {
        (Some(c), _) => c.clone(),
        (None, Ok(f)) => start_camera(model, f, size)?,
        (None, Err(_)) if allow_relative => start_camera(
            model,
            FREE_START_FOCAL * f64::from(size.width.max(size.height)),
            size,
        )?,
        (None, Err(NetworkError::Initialisation(why))) => {
            return Err(NetworkError::Initialisation(format!(
                "{why}; or adjust a free network (ControlUse::FreeNetwork, --free-network), \
                 which starts from the images alone"
            )))
        }
        (None, Err(e)) => return Err(e),
    };
    // Unmodelled distortion reaches a few percent of the image at the corners before the
    // adjustment; the inlier bound must tolerate it.
    let diagonal = f64::from(size.width).hypot(f64::from(size.height));
    let threshold = (0.03 * diagonal).max(10.0) / camera.params[0];

    let mut points: BTreeMap<u32, Vector3<f64>> = control.iter().map(|(id, x)| (*id, *x)).collect();
    let given = |i: usize| initial_poses.and_then(|p| p.get(i).copied().flatten());
    let mut poses: Vec<Option<Rigid3>> = images
        .iter()
        .enumerate()
        .map(|(i, m)| given(i).or_else(|| resect(&camera, m, &points, threshold)))
        .collect();
    let mut from_control = (0..poses.len())
        .filter(|&i| poses[i].is_some() && given(i).is_none())
        .count();
    let oriented = poses.iter().flatten().count();
    // One oriented image cannot triangulate anything: a free network starts over from a pair.
    let restart = allow_relative && oriented < 2 && initial_poses.is_none();
    if oriented == 0 || restart {
        let start = allow_relative
            .then(|| relative_start(&camera, images, threshold))
            .flatten();
        let Some((first, second, cam2_from_cam1)) = start else {
            return Err(NetworkError::Initialisation(if allow_relative {
                format!(
                    "no image sees 4 or more control points, and no two images share \
                     {MIN_RELATIVE_POINTS} points with {MIN_START_PARALLAX_DEG} degrees of \
                     parallax for a relative orientation; take convergent images that overlap"
                )
            } else {
                "no image sees 4 or more control points, so none can be resected; add control \
                 points, measure them in more images, or adjust a free network"
                    .into()
            }));
        };
        // The relative frame replaces the control's: control no image could orient is not a
        // start value in it.
        points.clear();
        from_control = 0;
        poses.iter_mut().for_each(|p| *p = None);
        poses[first] = Some(Rigid3::identity());
        poses[second] = Some(cam2_from_cam1);
    }
    triangulate_new(&camera, images, &poses, &mut points);
    let mut rounds = 0;
    loop {
        let mut changed = false;
        for (i, marks) in images.iter().enumerate() {
            if poses[i].is_none() {
                poses[i] = resect(&camera, marks, &points, threshold);
                changed |= poses[i].is_some();
            }
        }
        let added = triangulate_new(&camera, images, &poses, &mut points);
        if !changed && added == 0 {
            break;
        }
        rounds += 1;
    }
    Ok(Start {
        camera,
        poses,
        points,
        from_control,
        rounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two cameras 1 apart looking along z at a point 10 away (and one 100 away): the rays
    /// meet at 2 atan(0.5 / 10) = 5.7 degrees (0.57): the near point is triangulated, the far
    /// one waits for a wider ray.
    #[test]
    fn the_widest_ray_angle_decides_triangulation() {
        let cams = [
            Rigid3 {
                rotation: Matrix3::identity(),
                translation: Vector3::new(0.5, 0.0, 0.0),
            },
            Rigid3 {
                rotation: Matrix3::identity(),
                translation: Vector3::new(-0.5, 0.0, 0.0),
            },
        ];
        let seen = |depth: f64| -> Vec<Vector2<f64>> {
            cams.iter()
                .map(|c| {
                    let x = c.apply(&Vector3::new(0.0, 0.0, depth));
                    Vector2::new(x.x / x.z, x.y / x.z)
                })
                .collect()
        };
        let near = widest_ray_angle_deg(&cams, &seen(10.0));
        assert!(
            (near - 2.0 * 0.05f64.atan().to_degrees()).abs() < 1e-9,
            "{near}"
        );
        let far = widest_ray_angle_deg(&cams, &seen(100.0));
        assert!(near > MIN_TRIANGULATION_ANGLE_DEG && far < MIN_TRIANGULATION_ANGLE_DEG);
        let mut points = BTreeMap::new();
        let images: Vec<ImageMarks> = (0..2)
            .map(|k| {
                vec![
                    (1, Vector2::new(seen(10.0)[k].x, seen(10.0)[k].y)),
                    (2, Vector2::new(seen(100.0)[k].x, seen(100.0)[k].y)),
                ]
            })
            .collect();
        let camera = Camera::new(
            LensModel::Pinhole { skew: false },
            vec![1.0, 1.0, 0.0, 0.0],
            collinear_camera::ImageSize {
                width: 100,
                height: 100,
            },
        )
        .unwrap();
        let poses = cams.map(Some);
        assert_eq!(triangulate_new(&camera, &images, &poses, &mut points), 1);
        assert!((points[&1] - Vector3::new(0.0, 0.0, 10.0)).norm() < 1e-9);
    }

    #[test]
    fn principal_frame_detects_planes() {
        let pts: Vec<Vector3<f64>> = (0..10)
            .map(|i| Vector3::new(i as f64, (i * i % 7) as f64, 0.001 * (i % 2) as f64))
            .collect();
        let (frame, planar) = principal_frame(&pts).unwrap();
        assert!(planar);
        for p in &pts {
            assert!(frame.apply(p).z.abs() < 0.01);
        }
        let cube: Vec<Vector3<f64>> = (0..8)
            .map(|i| Vector3::new((i & 1) as f64, ((i >> 1) & 1) as f64, (i >> 2) as f64))
            .collect();
        assert!(!principal_frame(&cube).unwrap().1);
        assert!(principal_frame(&cube[..2]).is_none());
    }
}
