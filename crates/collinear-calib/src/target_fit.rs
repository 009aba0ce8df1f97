//! Joint estimation of the target points with the intrinsics and poses, for boards that are not
//! flat or not printed exactly (OpenCV's calibrateCameraRO, the field correction of paper 003).
//!
//! State: [free intrinsics | 6 per posed image | free point coordinates]. The points and
//! the poses together are determined only up to a similarity (7 dof: the board frame and its
//! scale are arbitrary), so 7 coordinates are held at their nominal values, the minimal datum:
//! point A (the target's first point) in x, y, z, point B (the one farthest from A) in x, y, z,
//! and point C (the one farthest from the line AB) in z. A and B fix the origin, the direction of
//! AB and, through their nominal distance, the scale; C's height fixes the rotation about AB.
//! Holding B's full nominal position rather than only the distance |AB| costs nothing for a
//! board whose printed x, y are right and only its shape (z) is off, the usual case; the
//! standard deviations of the intrinsics do not depend on the datum.
//!
//! Every point must be seen in at least two posed images to be estimated; points seen fewer
//! times keep their nominal coordinates.

use std::collections::HashMap;

use collinear_camera::Camera;
use collinear_geom::transform::Rigid3;
use collinear_geom::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use collinear_io::{ObservationSet, TargetField};
use nalgebra::{DMatrix, DVector, Vector2, Vector3};

use crate::problem::{
    pose_factors, projectors_or_nan, write_reprojection, IntrinsicColumns, ObservationRows,
};
use crate::refine::{intrinsic_precision, leading_columns_of_inverse, rms_from_sums};
use crate::{CalibError, Calibration, Result};

/// A posteriori standard deviations of every point's coordinates, in the minimal datum of the
/// module notes (0 for the datum's held coordinates; `None` for a point seen too rarely to be
/// estimated): the diagonal of sigma0^2 N^-1 over the coordinate unknowns, which follow the
/// intrinsics and the poses in the state.
fn point_sigmas(
    problem: &TargetProblem,
    normal: &DMatrix<f64>,
    sigma0: f64,
    estimated: &[bool],
) -> Result<Vec<Option<[f64; 3]>>> {
    let first = problem.coords_offset();
    let n = normal.nrows();
    let selector = DMatrix::from_fn(n, problem.free_coords.len(), |i, j| {
        f64::from(u8::from(i == first + j))
    });
    let columns = crate::refine::inverse_times(normal, &selector)?;
    let mut sigmas = vec![[0.0; 3]; problem.points.len()];
    for (j, &(point, axis)) in problem.free_coords.iter().enumerate() {
        sigmas[point][axis] = sigma0 * columns[(first + j, j)].max(0.0).sqrt();
    }
    Ok(sigmas
        .into_iter()
        .zip(estimated)
        .map(|(s, &e)| e.then_some(s))
        .collect())
}

/// A calibration with the target points estimated.
#[derive(Clone, Debug)]
pub(crate) struct TargetFit {
    pub calibration: Calibration,
    /// The target with the estimated coordinates (same ids, order and roles) and their
    /// standard deviations relative to the datum points (the datum's held coordinates: 0;
    /// points seen in fewer than two images keep their nominal place and have none).
    pub target: TargetField,
}

struct PointObs {
    pose: usize,
    point: usize,
    px: Vector2<f64>,
    sigma_px: f64,
}

struct TargetProblem<'a> {
    camera: &'a Camera,
    free_intrinsics: &'a [usize],
    num_poses: usize,
    points: &'a [Vector3<f64>],
    /// (point index, axis) of each free coordinate, state order.
    free_coords: Vec<(usize, usize)>,
    /// Slot of each point's axes in the state (None: held).
    coord_slot: Vec<[Option<usize>; 3]>,
    observations: &'a [PointObs],
}

impl TargetProblem<'_> {
    fn pose_offset(&self, pose: usize) -> usize {
        self.free_intrinsics.len() + 6 * pose
    }

    fn coords_offset(&self) -> usize {
        self.free_intrinsics.len() + 6 * self.num_poses
    }

    fn pack(&self, camera: &Camera, poses: &[Rigid3]) -> DVector<f64> {
        let mut x = DVector::zeros(self.num_params());
        for (slot, &i) in self.free_intrinsics.iter().enumerate() {
            x[slot] = camera.params[i];
        }
        for (i, pose) in poses.iter().enumerate() {
            let base = self.pose_offset(i);
            x.fixed_rows_mut::<3>(base).copy_from(&pose.angle_axis());
            x.fixed_rows_mut::<3>(base + 3).copy_from(&pose.translation);
        }
        let offset = self.coords_offset();
        for (k, &(p, axis)) in self.free_coords.iter().enumerate() {
            x[offset + k] = self.points[p][axis];
        }
        x
    }

    fn unpack(&self, x: &DVector<f64>) -> (Vec<f64>, Vec<Rigid3>, Vec<Vector3<f64>>) {
        let (params, points) = self.intrinsics_and_points(x);
        let poses = (0..self.num_poses)
            .map(|i| {
                let base = self.pose_offset(i);
                Rigid3::from_angle_axis(
                    &x.fixed_rows::<3>(base).into_owned(),
                    &x.fixed_rows::<3>(base + 3).into_owned(),
                )
            })
            .collect();
        (params, poses, points)
    }

    /// Camera parameters and target points of a state vector (the held ones as given).
    fn intrinsics_and_points(&self, x: &DVector<f64>) -> (Vec<f64>, Vec<Vector3<f64>>) {
        let mut params = self.camera.params.clone();
        for (slot, &i) in self.free_intrinsics.iter().enumerate() {
            params[i] = x[slot];
        }
        let mut points = self.points.to_vec();
        let offset = self.coords_offset();
        for (k, &(p, axis)) in self.free_coords.iter().enumerate() {
            points[p][axis] = x[offset + k];
        }
        (params, points)
    }
}

impl LeastSquaresProblem for TargetProblem<'_> {
    fn num_params(&self) -> usize {
        self.coords_offset() + self.free_coords.len()
    }

    fn num_residuals(&self) -> usize {
        2 * self.observations.len()
    }

    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let (params, points) = self.intrinsics_and_points(x);
        let camera = Camera {
            params,
            ..self.camera.clone()
        };
        let Some(projectors) = projectors_or_nan([&camera], residuals) else {
            return Ok(());
        };
        let mut d_px_d_params = Vec::with_capacity(2 * camera.params.len());
        // Per pose once: R, the left Jacobian of the angle-axis, and t.
        let poses = pose_factors(x, (0..self.num_poses).map(|pose| self.pose_offset(pose)));
        let columns = IntrinsicColumns {
            free: self.free_intrinsics,
            fx_from_fy: None,
            first_column: 0,
        };
        for (k, obs) in self.observations.iter().enumerate() {
            let rows = ObservationRows {
                row: 2 * k,
                pose_column: self.pose_offset(obs.pose),
                observed: &obs.px,
                sigma_px: obs.sigma_px,
            };
            let d_px_d_p = write_reprojection(
                &projectors[0],
                &poses[obs.pose],
                &points[obs.point],
                &rows,
                &columns,
                residuals,
                jacobian.as_deref_mut(),
                &mut d_px_d_params,
            );
            let (Some(j), Some(d_px_d_p)) = (jacobian.as_deref_mut(), d_px_d_p) else {
                continue;
            };
            for (axis, slot) in self.coord_slot[obs.point].iter().enumerate() {
                if let Some(s) = slot {
                    let col = self.coords_offset() + s;
                    j[(rows.row, col)] = d_px_d_p[(0, axis)];
                    j[(rows.row + 1, col)] = d_px_d_p[(1, axis)];
                }
            }
        }
        Ok(())
    }
}

/// The datum of the module header: indices of A, B, C.
fn datum(points: &[Vector3<f64>], seen: &[usize]) -> Result<(usize, usize, usize)> {
    let candidates: Vec<usize> = (0..points.len()).filter(|&p| seen[p] >= 2).collect();
    let a = *candidates
        .first()
        .ok_or_else(|| CalibError::Undetermined("no target point is seen in two images".into()))?;
    let farthest = |key: &dyn Fn(usize) -> f64| {
        candidates
            .iter()
            .copied()
            .max_by(|&p, &q| key(p).total_cmp(&key(q)))
    };
    let b = farthest(&|p| (points[p] - points[a]).norm())
        .filter(|&b| (points[b] - points[a]).norm() > 0.0)
        .ok_or_else(|| CalibError::Undetermined("all target points coincide".into()))?;
    let ab = (points[b] - points[a]).normalize();
    let off_line = |p: usize| {
        let d = points[p] - points[a];
        (d - ab * d.dot(&ab)).norm()
    };
    let c = farthest(&off_line)
        .filter(|&c| off_line(c) > 1e-9 * (points[b] - points[a]).norm())
        .ok_or_else(|| {
            CalibError::Undetermined(
                "the target points are collinear: their shape cannot be estimated".into(),
            )
        })?;
    Ok((a, b, c))
}

/// Adjusts the free intrinsics, the poses and the target points together, from `start`
/// (observations weighted by their own sigma, 1 px where absent).
pub(crate) fn estimate_target(
    observations: &ObservationSet,
    target: &TargetField,
    start: &Calibration,
    free_intrinsics: &[usize],
    lm: &LmOptions,
) -> Result<TargetFit> {
    let index: HashMap<u32, usize> = target
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| (p.id, i))
        .collect();
    let points: Vec<Vector3<f64>> = target.points.iter().map(|p| Vector3::from(p.xyz)).collect();
    let mut image_of_pose = Vec::new();
    let mut poses = Vec::new();
    let mut obs = Vec::new();
    let mut seen = vec![0usize; points.len()];
    for (image_index, image) in observations.images.iter().enumerate() {
        let Some(Some(pose)) = start.cam_from_target.get(image_index) else {
            continue;
        };
        let pose_index = poses.len();
        image_of_pose.push(image_index);
        poses.push(*pose);
        for p in &image.points {
            if let Some(&point) = index.get(&p.id) {
                seen[point] += 1;
                obs.push(PointObs {
                    pose: pose_index,
                    point,
                    px: Vector2::new(p.u, p.v),
                    sigma_px: p.sigma_px.unwrap_or(1.0),
                });
            }
        }
    }
    let (a, b, c) = datum(&points, &seen)?;
    let mut free_coords = Vec::new();
    let mut coord_slot = vec![[None; 3]; points.len()];
    for (p, slots) in coord_slot.iter_mut().enumerate() {
        for (axis, slot) in slots.iter_mut().enumerate() {
            let held = seen[p] < 2 || p == a || p == b || (p == c && axis == 2);
            if !held {
                *slot = Some(free_coords.len());
                free_coords.push((p, axis));
            }
        }
    }
    let problem = TargetProblem {
        camera: &start.camera,
        free_intrinsics,
        num_poses: poses.len(),
        points: &points,
        free_coords,
        coord_slot,
        observations: &obs,
    };
    let (m, n) = (problem.num_residuals(), problem.num_params());
    if m <= n {
        return Err(CalibError::TooFewImages {
            usable: poses.len(),
            total: observations.images.len(),
            needed: 3,
            hint: format!(
                "{m} residuals cannot determine {n} unknowns (intrinsics, poses and target points)"
            ),
        });
    }
    let summary = levenberg_marquardt(&problem, problem.pack(&start.camera, &poses), lm)?;
    let (params, refined_poses, refined_points) = problem.unpack(&summary.x);
    let redundancy = m - n;
    let sigma0 = (2.0 * summary.final_cost / redundancy as f64).sqrt();
    let (param_sigmas, correlations) = intrinsic_precision(
        &leading_columns_of_inverse(&summary.normal_matrix, free_intrinsics.len())?,
        free_intrinsics,
        params.len(),
        sigma0,
    );
    let camera = Camera {
        params,
        ..start.camera.clone()
    };
    let mut cam_from_target = vec![None; observations.images.len()];
    for (pose, &image) in refined_poses.iter().zip(&image_of_pose) {
        cam_from_target[image] = Some(*pose);
    }
    let mut sums = vec![(0usize, 0.0f64); observations.images.len()];
    for o in &obs {
        let image = image_of_pose[o.pose];
        if let Ok(px) = camera.project(&refined_poses[o.pose].apply(&refined_points[o.point])) {
            sums[image].0 += 1;
            sums[image].1 += (px - o.px).norm_squared();
        }
    }
    let (rms_px, per_image) = rms_from_sums(observations, &sums);
    let estimated_points: Vec<bool> = seen.iter().map(|&n| n >= 2).collect();
    let point_sigmas = point_sigmas(&problem, &summary.normal_matrix, sigma0, &estimated_points)?;
    let mut estimated = target.clone();
    for ((p, xyz), sigma) in estimated
        .points
        .iter_mut()
        .zip(&refined_points)
        .zip(point_sigmas)
    {
        p.xyz = [xyz.x, xyz.y, xyz.z];
        p.sigma = sigma;
    }
    Ok(TargetFit {
        calibration: Calibration {
            camera,
            cam_from_target,
            param_sigmas,
            correlations,
            board_warp: None,
            sigma0,
            redundancy,
            rms_px,
            per_image,
            initial_cost: summary.initial_cost,
            final_cost: summary.final_cost,
            iterations: summary.iterations,
        },
        target: estimated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel};

    /// The assembled Jacobian (intrinsics, poses, free point coordinates) against central
    /// differences.
    #[test]
    fn jacobian_matches_finite_differences() {
        let camera = Camera::new(
            LensModel::Brown {
                radial: 2,
                decentering: true,
                affinity: false,
            },
            vec![800.0, 320.0, 240.0, -0.2, 0.05, 1e-3, -5e-4],
            ImageSize {
                width: 640,
                height: 480,
            },
        )
        .unwrap();
        let points: Vec<Vector3<f64>> = (0..6)
            .map(|i| Vector3::new(30.0 * (i % 3) as f64, 30.0 * (i / 3) as f64, 0.3 * i as f64))
            .collect();
        let observations: Vec<PointObs> = (0..12)
            .map(|k| PointObs {
                pose: k % 2,
                point: k % 6,
                px: Vector2::new(300.0, 200.0),
                sigma_px: 0.5,
            })
            .collect();
        let free_coords = vec![(1, 0), (1, 2), (4, 1), (5, 2)];
        let mut coord_slot = vec![[None; 3]; 6];
        for (s, &(p, axis)) in free_coords.iter().enumerate() {
            coord_slot[p][axis] = Some(s);
        }
        let free: Vec<usize> = (0..camera.params.len()).collect();
        let problem = TargetProblem {
            camera: &camera,
            free_intrinsics: &free,
            num_poses: 2,
            points: &points,
            free_coords,
            coord_slot,
            observations: &observations,
        };
        let poses = [
            Rigid3::from_angle_axis(
                &Vector3::new(0.1, -0.2, 0.05),
                &Vector3::new(-30.0, -20.0, 500.0),
            ),
            Rigid3::from_angle_axis(
                &Vector3::new(-0.3, 0.1, 1.2),
                &Vector3::new(20.0, -10.0, 600.0),
            ),
        ];
        let x = problem.pack(&camera, &poses);
        let (m, n) = (problem.num_residuals(), problem.num_params());
        let mut r = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, n);
        problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        for col in 0..n {
            let h = 1e-6 * x[col].abs().max(1e-3);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[col] += h;
            xm[col] -= h;
            let (mut rp, mut rm) = (DVector::zeros(m), DVector::zeros(m));
            problem.evaluate(&xp, &mut rp, None).unwrap();
            problem.evaluate(&xm, &mut rm, None).unwrap();
            let fd = (rp - rm) / (2.0 * h);
            let scale = j.column(col).amax().max(1.0);
            assert!(
                (fd - j.column(col)).amax() < 1e-5 * scale,
                "column {col}: analytic and numeric Jacobians differ"
            );
        }
    }

    #[test]
    fn datum_picks_a_far_pair_and_an_off_line_point() {
        let points: Vec<Vector3<f64>> = (0..12)
            .map(|i| Vector3::new((i % 4) as f64, (i / 4) as f64, 0.0))
            .collect();
        let seen = vec![3; 12];
        let (a, b, c) = datum(&points, &seen).unwrap();
        assert_eq!((a, b), (0, 11));
        assert!(c == 3 || c == 8, "{c}");
        let line: Vec<Vector3<f64>> = (0..4).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(datum(&line, &[3; 4]).is_err());
    }
}
