//! Geometry for collinear: rotations, poses, similarity transforms, triangulation,
//! homographies, resection (DLT), PnP, RANSAC and a small dense Levenberg-Marquardt solver.
//!
//! # Conventions (`docs/conventions.md`)
//!
//! - A transform named `b_from_a` maps coordinates in frame `a` to frame `b`:
//!   `p_in_b = b_from_a.apply(&p_in_a)`, and `a_from_c = a_from_b.compose(&b_from_c)`.
//! - A camera pose is `cam_from_world`: `p_in_cam = R p_in_world + t`. The camera frame has
//!   x right, y down, z forward; the camera centre is [`Rigid3::center`] `= -R^T t`.
//! - "Normalised image coordinates" are `(x/z, y/z)` of a camera-frame point. Triangulation
//!   and PnP work on them, so they are independent of the lens model: unproject pixels first.
//! - Pixels: (0, 0) is the centre of the top-left pixel, u right, v down.
//! - Angles are radians; angle-axis vectors are right-handed; quaternions are `[w, x, y, z]`
//!   with `w >= 0`.
//! - Jacobians put the dependent variables on the rows (`d(Rp)/dr` is 3x3, one row per
//!   component of `R p`).
//! - Object-space units are whatever the inputs use (m or mm); nothing here assumes one.
//!
//! # Modules
//!
//! - [`distribution`]: the chi-square distribution (CDF, survival function, quantile) and the
//!   regularised incomplete gamma function behind it, for the statistical tests of the
//!   adjustments (collinear-solve re-exports it; collinear-calib's tests use it).
//! - [`error`]: [`GeomError`] and [`Result`]. No function in this crate panics on user input;
//!   degenerate geometry is an error that says what is degenerate and how to fix it.
//! - [`lm`]: [`levenberg_marquardt`] for dense problems up to a few thousand parameters, and
//!   [`lm::finite_difference_jacobian`] for testing analytic Jacobians.
//! - [`normal`]: [`ColumnSupport`], `J^T J` and `J^T r` over the row ranges where each Jacobian
//!   column is non-zero (the block structure of calibration and small adjustments), used by
//!   [`levenberg_marquardt`].
//! - [`arrow`](mod@arrow): [`ArrowLayout`], the declared structure of problems whose unknowns are
//!   a few shared ones and per-image blocks (a calibration), for which [`levenberg_marquardt`]
//!   neither scans the Jacobian nor factorises the full normal matrix.
//! - [`rotation`]: Rodrigues, quaternions, axis rotations, omega-phi-kappa, and
//!   [`rotate_point_with_jacobians`] with the exact derivative in the angle-axis components.
//! - [`transform`]: [`Rigid3`], [`Similarity3`], homogeneous 4x4 builders, and
//!   [`estimate_rigid`] / [`estimate_similarity`] (weighted Umeyama).
//! - [`triangulate`]: linear and refined multi-view triangulation.
//! - [`homography`]: normalised DLT, ML refinement, RANSAC, and rotation-only homographies.
//! - [`resection`]: DLT projection matrix, its refinement, RQ and `K [R | -R C]` decomposition.
//! - [`epnp`](mod@epnp): EPnP, the linear pose from n >= 4 points, coplanar or not, used to start PnP.
//! - [`pnp`]: calibrated pose from 3D-2D correspondences, planar or not, and its RANSAC.
//! - [`relative`]: relative orientation of two calibrated views (eight-point essential matrix,
//!   its decompositions, cheirality, RANSAC with the Sampson distance).
//! - [`ransac`](mod@ransac): generic LO-RANSAC with MSAC scoring and a deterministic internal sampler.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
#![warn(missing_docs)]

pub mod arrow;
pub mod distribution;
pub mod epnp;
pub mod error;
pub mod homography;
mod linalg;
pub mod lm;
pub mod normal;
pub mod pnp;
pub mod ransac;
pub mod relative;
pub mod resection;
pub mod robust;
pub mod rotation;
pub mod transform;
pub mod triangulate;

pub use arrow::{ArrowInverse, ArrowLayout};
pub use epnp::{epnp, epnp_candidates};
pub use error::{GeomError, Result};
pub use homography::{
    apply_homography, estimate_homography, homography_from_rotation, ransac_homography,
    refine_homography, rotation_homography_inverse,
};
pub use lm::{
    check_dense_memory, dense_memory_bytes, levenberg_marquardt, LeastSquaresProblem, LmOptions,
    LmSummary, Termination, DEFAULT_MAX_MEMORY_BYTES,
};
pub use normal::ColumnSupport;
pub use pnp::{ransac_pnp, refine_pnp, solve_pnp};
pub use ransac::{ransac, Estimator, RansacOptions, RansacReport};
pub use relative::{
    decompose_essential, essential_eight_point, essential_of, relative_pose, sampson_distance,
    RelativePose,
};
pub use resection::{
    decompose_projection, dlt_projection_matrix, refine_projection_matrix, rq_decomposition,
};
pub use rotation::{
    angle_axis_to_matrix, angle_axis_to_quaternion, matrix_to_angle_axis,
    matrix_to_omega_phi_kappa, matrix_to_quaternion, omega_phi_kappa_to_matrix,
    quaternion_to_angle_axis, quaternion_to_matrix, rotate_point_with_jacobians,
    rotation_with_left_jacobian, rx, ry, rz,
};
pub use transform::{
    apply_homogeneous, estimate_rigid, estimate_similarity, homogeneous_reflection,
    homogeneous_rotation, homogeneous_translation, Rigid3, Similarity3,
};
pub use triangulate::{triangulate_linear, triangulate_refined};

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix3x4, Vector2, Vector3};

    /// Every estimator returns an error, never panics, on empty, NaN, infinite and mismatched
    /// input.
    #[test]
    fn estimators_reject_empty_nan_and_mismatched_input() {
        let nan3 = vec![Vector3::new(f64::NAN, 0.0, 1.0); 8];
        let inf2 = [Vector2::new(f64::INFINITY, 0.0); 8];
        let ok3: Vec<_> = (0..8)
            .map(|i| Vector3::new(i as f64, (i * i) as f64, (i % 3) as f64 + 5.0))
            .collect();
        let ok2: Vec<_> = (0..8)
            .map(|i| Vector2::new(i as f64, (i * 7 % 5) as f64))
            .collect();
        let poses = vec![Rigid3::identity(); 8];
        let opts = RansacOptions::default();
        for (p3, p2) in [
            (&ok3[..0], &ok2[..0]),
            (&nan3[..], &ok2[..]),
            (&ok3[..], &inf2[..]),
            (&ok3[..], &ok2[..5]),
        ] {
            assert!(dlt_projection_matrix(p3, p2).is_err());
            assert!(solve_pnp(p3, p2).is_err());
            assert!(ransac_pnp(p3, p2, 1e-3, &opts).is_err());
            assert!(triangulate_linear(&poses[..p2.len()], p2).is_err());
            assert!(triangulate_refined(&poses[..p2.len()], p2, None).is_err());
        }
        for (a, b) in [
            (&ok2[..0], &ok2[..0]),
            (&inf2[..], &ok2[..]),
            (&ok2[..], &ok2[..5]),
        ] {
            assert!(estimate_homography(a, b).is_err());
            assert!(refine_homography(a, b, &Matrix3::identity()).is_err());
            assert!(ransac_homography(a, b, &opts).is_err());
        }
        assert!(estimate_rigid(&nan3, &nan3, None).is_err());
        assert!(estimate_similarity(&[], &[], None).is_err());
        assert!(decompose_projection(&Matrix3x4::from_element(f64::INFINITY)).is_err());
        assert!(apply_homography(&Matrix3::from_element(f64::NAN), &Vector2::zeros()).is_err());
        // Functions without a Result propagate NaN instead of panicking.
        assert!(matrix_to_angle_axis(&Matrix3::from_element(f64::NAN))
            .x
            .is_nan());
        assert!(matrix_to_quaternion(&Matrix3::from_element(f64::NAN))[0].is_nan());
        let _ = rq_decomposition(&Matrix3::from_element(f64::NAN));
        let _ = matrix_to_omega_phi_kappa(&Matrix3::from_element(f64::NAN));
        let _ = rotate_point_with_jacobians(&Vector3::from_element(f64::NAN), &Vector3::zeros());
    }
}
