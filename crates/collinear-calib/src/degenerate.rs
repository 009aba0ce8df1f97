//! Degenerate captures: images that are copies of one another, and views that repeat one pose.
//! A copy repeats the same noise, so the adjustment counts one measurement several times and
//! its covariance shrinks without cause; views of one pose, however many, leave the focal
//! length and principal point undetermined (one homography gives two constraints on five).

use std::collections::HashMap;

use collinear_geom::Rigid3;
use collinear_io::ObservationSet;

/// Fewest distinct poses of a planar calibration (Zhang: two constraints per view on the five
/// intrinsics of a pinhole).
pub const MIN_DISTINCT_VIEWS: usize = 3;
/// Poses closer than this in rotation (degrees) and [`SAME_POSE_DISTANCE`] in translation are
/// the same view.
const SAME_POSE_DEG: f64 = 1.0;
/// Translation difference, as a fraction of the distance to the target, within which two
/// poses are the same view.
const SAME_POSE_DISTANCE: f64 = 0.01;

/// The images (index, index of the earlier image it copies) whose observations, ids and pixel
/// coordinates bit for bit, repeat an earlier image's; images with no points are left out.
pub fn copied_images(observations: &ObservationSet) -> Vec<(usize, usize)> {
    let mut first_of: HashMap<Vec<(u32, u64, u64)>, usize> = HashMap::new();
    let mut copies = Vec::new();
    for (i, image) in observations.images.iter().enumerate() {
        if image.points.is_empty() {
            continue;
        }
        let mut key: Vec<(u32, u64, u64)> = image
            .points
            .iter()
            .map(|p| (p.id, p.u.to_bits(), p.v.to_bits()))
            .collect();
        key.sort_unstable();
        match first_of.get(&key) {
            Some(&original) => copies.push((i, original)),
            None => {
                first_of.insert(key, i);
            }
        }
    }
    copies
}

/// The number of distinct poses among `cam_from_target`, counted up to
/// [`MIN_DISTINCT_VIEWS`] (enough to know whether the capture has that many); linear in the
/// number of images.
pub fn distinct_views(cam_from_target: &[Option<Rigid3>]) -> usize {
    let mut distinct: Vec<&Rigid3> = Vec::with_capacity(MIN_DISTINCT_VIEWS);
    for pose in cam_from_target.iter().flatten() {
        if distinct.iter().all(|d| !same_view(d, pose)) {
            distinct.push(pose);
            if distinct.len() == MIN_DISTINCT_VIEWS {
                break;
            }
        }
    }
    distinct.len()
}

/// Whether two poses are the same view (within [`SAME_POSE_DEG`] and [`SAME_POSE_DISTANCE`]).
fn same_view(a: &Rigid3, b: &Rigid3) -> bool {
    let relative = a.rotation.transpose() * b.rotation;
    let cos = ((relative.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let distance = 0.5 * (a.translation.norm() + b.translation.norm());
    cos.acos().to_degrees() < SAME_POSE_DEG
        && (a.translation - b.translation).norm() < SAME_POSE_DISTANCE * distance
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_io::{ImageObservations, PointObservation};
    use nalgebra::{Matrix3, Rotation3, Vector3};

    fn image(name: &str, shift: f64) -> ImageObservations {
        ImageObservations {
            name: name.into(),
            camera: 0,
            points: (0..4)
                .map(|id| PointObservation {
                    id,
                    u: 10.0 * f64::from(id) + shift,
                    v: 5.0,
                    sigma_px: None,
                })
                .collect(),
        }
    }

    #[test]
    fn copies_are_exact_repeats_in_any_point_order() {
        let mut reordered = image("c", 0.0);
        reordered.points.reverse();
        let set = ObservationSet {
            cameras: vec![],
            images: vec![image("a", 0.0), image("b", 1e-9), reordered],
        };
        assert_eq!(copied_images(&set), vec![(2, 0)]);
    }

    fn pose(angle_deg: f64, x: f64) -> Option<Rigid3> {
        let rotation: Matrix3<f64> =
            Rotation3::from_axis_angle(&Vector3::x_axis(), angle_deg.to_radians()).into();
        Some(Rigid3 {
            rotation,
            translation: Vector3::new(x, 0.0, 1000.0),
        })
    }

    #[test]
    fn views_within_a_degree_and_a_percent_are_one_pose() {
        let same = [pose(0.0, 0.0), pose(0.5, 3.0), None, pose(0.9, 0.0)];
        assert_eq!(distinct_views(&same), 1);
        let tilted = [
            pose(0.0, 0.0),
            pose(0.5, 3.0),
            pose(20.0, 0.0),
            pose(0.0, 50.0),
        ];
        assert_eq!(distinct_views(&tilted), 3);
    }
}
