use collinear_geom::rotation::{angle_axis_to_matrix, matrix_to_angle_axis};
use collinear_geom::transform::Rigid3;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A `cam_from_world` pose as stored in files: `p_in_cam = R(angle_axis) * p_in_world + translation`,
/// angle-axis in radians, translation in object-space units.
/// The default is the identity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    pub angle_axis: [f64; 3],
    pub translation: [f64; 3],
}

impl From<&Rigid3> for PoseRecord {
    fn from(pose: &Rigid3) -> Self {
        let r = matrix_to_angle_axis(&pose.rotation);
        PoseRecord {
            angle_axis: [r.x, r.y, r.z],
            translation: [pose.translation.x, pose.translation.y, pose.translation.z],
        }
    }
}

impl From<&PoseRecord> for Rigid3 {
    fn from(rec: &PoseRecord) -> Self {
        Rigid3 {
            rotation: angle_axis_to_matrix(&Vector3::from(rec.angle_axis)),
            translation: Vector3::from(rec.translation),
        }
    }
}
