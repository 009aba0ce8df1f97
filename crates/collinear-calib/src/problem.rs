//! The joint least-squares problem of a single-camera calibration with a known target:
//! state x = [free intrinsics (in the model's parameter order) | board warp x_sag, y_sag (when
//! estimated, [`crate::BoardWarp`]) | per image: angle-axis (3), translation (3) of
//! cam_from_target], residuals (u - u_obs, v - v_obs) / sigma per observation.
//! Jacobians are analytic: lens-model Jacobians chained with the angle-axis derivative; the warp
//! moves a target point along the target's +z by dz, so its columns are
//! d px / d p_in_cam * R * e_z * d dz / d sag.

use collinear_camera::{Camera, Projector};
use collinear_geom::rotation::{rotation_with_left_jacobian, skew};
use collinear_geom::transform::Rigid3;
use collinear_geom::{ArrowLayout, LeastSquaresProblem};

use crate::warp::BoardWarp;
use nalgebra::{DMatrix, DVector, Matrix2x3, Matrix3, Vector2, Vector3};

/// One observation resolved against the target: which posed image, where the point is on the
/// target, where it was measured, and its weight.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Observation {
    pub pose: usize,
    pub p_in_target: Vector3<f64>,
    pub px: Vector2<f64>,
    pub sigma_px: f64,
}

pub(crate) struct CalibrationProblem<'a> {
    pub camera: &'a Camera,
    /// Intrinsics (model indices, increasing) that are unknowns of the state.
    pub free_intrinsics: Vec<usize>,
    /// OpenCV's FIX_ASPECT_RATIO tie: `Some(a)` derives fx = a * fy from the state, so fx (index
    /// 0) must not be in `free_intrinsics`; fy (index 1) carries both focal lengths when free.
    /// The tie is a reduced parameterisation, not a fixed value: fx follows fy at every step.
    pub fx_from_fy: Option<f64>,
    /// `Some`: the board warp is an unknown (two columns after the intrinsics) over this warp's
    /// span, starting at its sags; `None`: the target is taken as it is.
    pub board_warp: Option<BoardWarp>,
    pub num_poses: usize,
    pub observations: &'a [Observation],
}

pub(crate) const POSE_DOF: usize = 6;
/// Unknowns of a board warp: x_sag, y_sag.
pub(crate) const WARP_DOF: usize = 2;

impl CalibrationProblem<'_> {
    /// The state vector for a camera and poses.
    pub fn pack(&self, camera: &Camera, poses: &[Rigid3]) -> DVector<f64> {
        let mut x = DVector::zeros(self.num_params());
        for (slot, &index) in self.free_intrinsics.iter().enumerate() {
            x[slot] = camera.params[index];
        }
        if let Some(warp) = &self.board_warp {
            let first = self.free_intrinsics.len();
            x[first] = warp.x_sag;
            x[first + 1] = warp.y_sag;
        }
        for (i, pose) in poses.iter().enumerate() {
            let base = self.pose_offset(i);
            x.fixed_rows_mut::<3>(base).copy_from(&pose.angle_axis());
            x.fixed_rows_mut::<3>(base + 3).copy_from(&pose.translation);
        }
        x
    }

    /// Camera parameters and poses from a state vector.
    pub fn unpack(&self, x: &DVector<f64>) -> (Vec<f64>, Vec<Rigid3>) {
        let params = self.intrinsics(x);
        let poses = (0..self.num_poses)
            .map(|i| {
                let base = self.pose_offset(i);
                Rigid3::from_angle_axis(
                    &x.fixed_rows::<3>(base).into_owned(),
                    &x.fixed_rows::<3>(base + 3).into_owned(),
                )
            })
            .collect();
        (params, poses)
    }

    /// Camera parameters (model order) of a state vector: the free ones from `x`, fx from the
    /// tie, the others as in `camera`.
    fn intrinsics(&self, x: &DVector<f64>) -> Vec<f64> {
        let mut params = self.camera.params.clone();
        for (slot, &index) in self.free_intrinsics.iter().enumerate() {
            params[index] = x[slot];
        }
        if let Some(aspect) = self.fx_from_fy {
            params[0] = aspect * params[1];
        }
        params
    }

    /// The board warp of a state vector (`None` when it is not an unknown).
    pub fn warp(&self, x: &DVector<f64>) -> Option<BoardWarp> {
        let first = self.free_intrinsics.len();
        self.board_warp.map(|span| BoardWarp {
            x_sag: x[first],
            y_sag: x[first + 1],
            ..span
        })
    }

    /// Number of board-warp unknowns (0 or [`WARP_DOF`]).
    pub fn warp_dof(&self) -> usize {
        if self.board_warp.is_some() {
            WARP_DOF
        } else {
            0
        }
    }

    fn pose_offset(&self, pose: usize) -> usize {
        self.free_intrinsics.len() + self.warp_dof() + POSE_DOF * pose
    }
}

impl LeastSquaresProblem for CalibrationProblem<'_> {
    fn num_params(&self) -> usize {
        self.free_intrinsics.len() + self.warp_dof() + POSE_DOF * self.num_poses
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
        let camera = Camera {
            params: self.intrinsics(x),
            ..self.camera.clone()
        };
        let Some(projectors) = projectors_or_nan([&camera], residuals) else {
            return Ok(());
        };
        // One buffer for every point's d px / d params (the buffer the trait hands over is
        // zero-filled, so only the non-zero entries are written).
        let mut d_px_d_params = Vec::with_capacity(2 * camera.params.len());
        // Per pose once: R, the left Jacobian of the angle-axis, and t.
        let poses = pose_factors(x, (0..self.num_poses).map(|pose| self.pose_offset(pose)));
        let columns = IntrinsicColumns {
            free: &self.free_intrinsics,
            fx_from_fy: self.fx_from_fy,
            first_column: 0,
        };
        let warp = self.warp(x);
        let warp_column = self.free_intrinsics.len();
        for (k, obs) in self.observations.iter().enumerate() {
            let rows = ObservationRows {
                row: 2 * k,
                pose_column: self.pose_offset(obs.pose),
                observed: &obs.px,
                sigma_px: obs.sigma_px,
            };
            let p_in_target = warp.map_or(obs.p_in_target, |w| w.apply(&obs.p_in_target));
            let d_px_d_p = write_reprojection(
                &projectors[0],
                &poses[obs.pose],
                &p_in_target,
                &rows,
                &columns,
                residuals,
                jacobian.as_deref_mut(),
                &mut d_px_d_params,
            );
            if let (Some(w), Some(d_px_d_p), Some(j)) = (warp, d_px_d_p, jacobian.as_deref_mut()) {
                // dz moves the point along the target's +z: d px / d p_in_target * e_z * basis.
                let d_px_d_dz = d_px_d_p.column(2);
                for (slot, b) in w.basis(&obs.p_in_target).into_iter().enumerate() {
                    j[(rows.row, warp_column + slot)] = d_px_d_dz[0] * b;
                    j[(rows.row + 1, warp_column + slot)] = d_px_d_dz[1] * b;
                }
            }
        }
        Ok(())
    }

    /// Intrinsics and warp shared, one block per pose, when the observations come grouped by
    /// pose (as [`crate::refine`] resolves them).
    fn arrow_layout(&self) -> Option<ArrowLayout> {
        let rows = self
            .observations
            .iter()
            .flat_map(|obs| [Some(obs.pose), Some(obs.pose)]);
        ArrowLayout::from_row_blocks(
            self.free_intrinsics.len() + self.warp_dof(),
            POSE_DOF,
            self.num_poses,
            rows,
        )
    }
}

/// The free intrinsics' Jacobian columns of a calibration problem: `free[slot]` is the model
/// parameter of column `first_column + slot`; with `fx_from_fy`, fx is tied to fy
/// (fx = a * fy). `first_column` is 0 for one camera; a rig puts each camera's block after the
/// previous camera's.
pub(crate) struct IntrinsicColumns<'a> {
    pub free: &'a [usize],
    pub fx_from_fy: Option<f64>,
    pub first_column: usize,
}

/// Where one observation goes in the residual vector and the Jacobian.
pub(crate) struct ObservationRows<'a> {
    /// First of its two rows.
    pub row: usize,
    /// First of its pose's six columns (angle-axis, then translation).
    pub pose_column: usize,
    pub observed: &'a Vector2<f64>,
    pub sigma_px: f64,
}

/// Writes one observation's weighted residual (projected - observed) / sigma and, when asked,
/// its intrinsics and pose Jacobian entries; `pose` is [`pose_factors`]'s (R, left Jacobian, t),
/// `camera` the camera validated once per evaluation.
/// Returns the weighted d px / d p_in_cam times R (d px / d p_in_target), for problems with
/// further columns for the target point; `None` without a Jacobian or when the projection failed
/// (then the residuals are NaN: a step that moves a point behind the camera is a bad step, and a
/// NaN cost makes the minimiser reject it and shorten the step).
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_reprojection(
    camera: &Projector,
    pose: &(Matrix3<f64>, Matrix3<f64>, Vector3<f64>),
    p_in_target: &Vector3<f64>,
    rows: &ObservationRows,
    columns: &IntrinsicColumns,
    residuals: &mut DVector<f64>,
    jacobian: Option<&mut DMatrix<f64>>,
    d_px_d_params: &mut Vec<f64>,
) -> Option<Matrix2x3<f64>> {
    let (rotation, left_jacobian, translation) = pose;
    let row = rows.row;
    // The numbers of `rotate_point_with_jacobians`, without redoing R per point.
    let rotated = rotation * p_in_target;
    let p_in_cam = rotated + translation;
    let projection = match jacobian {
        Some(_) => camera
            .project_with_jacobians_into(&p_in_cam, d_px_d_params)
            .map(|(px, d_px_d_point)| (px, Some(d_px_d_point))),
        None => camera.project(&p_in_cam).map(|px| (px, None)),
    };
    let Ok((px, d_px_d_point)) = projection else {
        residuals[row] = f64::NAN;
        residuals[row + 1] = f64::NAN;
        return None;
    };
    let weight = 1.0 / rows.sigma_px;
    residuals[row] = (px.x - rows.observed.x) * weight;
    residuals[row + 1] = (px.y - rows.observed.y) * weight;
    let (Some(j), Some(d_px_d_point)) = (jacobian, d_px_d_point) else {
        return None;
    };
    // Column-major 2 x num_params: entry (row, param) at 2 * param + row.
    let d = |r: usize, index: usize| d_px_d_params[2 * index + r];
    for (slot, &index) in columns.free.iter().enumerate() {
        let (mut du, mut dv) = (d(0, index), d(1, index));
        // Chain rule through the tie fx = a * fy: d/dfy gains a * d/dfx.
        if let (Some(aspect), 1) = (columns.fx_from_fy, index) {
            du += aspect * d(0, 0);
            dv += aspect * d(1, 0);
        }
        j[(row, columns.first_column + slot)] = du * weight;
        j[(row + 1, columns.first_column + slot)] = dv * weight;
    }
    let d_rotated_d_aa = -skew(&rotated) * left_jacobian;
    let d_px_d_aa = d_px_d_point * d_rotated_d_aa * weight;
    let d_px_d_t = d_px_d_point * weight;
    j.fixed_view_mut::<2, 3>(row, rows.pose_column)
        .copy_from(&d_px_d_aa);
    j.fixed_view_mut::<2, 3>(row, rows.pose_column + 3)
        .copy_from(&d_px_d_t);
    Some(d_px_d_point * rotation * weight)
}

/// The cameras validated for projection ([`Camera::projector`]), or `None` with every residual
/// set to NaN when one rejects its parameters (a focal length stepped below zero): a bad step,
/// as a point that does not project is.
pub(crate) fn projectors_or_nan<'a>(
    cameras: impl IntoIterator<Item = &'a Camera>,
    residuals: &mut DVector<f64>,
) -> Option<Vec<Projector<'a>>> {
    let projectors: Option<Vec<Projector<'a>>> = cameras
        .into_iter()
        .map(|camera| camera.projector().ok())
        .collect();
    if projectors.is_none() {
        residuals.fill(f64::NAN);
    }
    projectors
}

/// R, the left Jacobian of the angle-axis, and t of every pose, from the angle-axis and
/// translation at `offsets` in `x` (once per pose, not per point).
pub(crate) fn pose_factors(
    x: &DVector<f64>,
    offsets: impl Iterator<Item = usize>,
) -> Vec<(Matrix3<f64>, Matrix3<f64>, Vector3<f64>)> {
    offsets
        .map(|base| {
            let angle_axis = x.fixed_rows::<3>(base).into_owned();
            let (rotation, left_jacobian) = rotation_with_left_jacobian(&angle_axis);
            (
                rotation,
                left_jacobian,
                x.fixed_rows::<3>(base + 3).into_owned(),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel, OpenCvTerms};

    fn fixture() -> (Camera, Vec<Observation>, [Rigid3; 2]) {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        let camera = Camera::new(
            model,
            vec![800.0, 790.0, 320.0, 240.0, -0.2, 0.05, 1e-3, -5e-4, 0.01],
            ImageSize {
                width: 640,
                height: 480,
            },
        )
        .unwrap();
        let observations: Vec<Observation> = (0..12)
            .map(|i| Observation {
                pose: i % 2,
                p_in_target: Vector3::new(0.03 * (i % 4) as f64, 0.02 * (i / 4) as f64, 0.0),
                px: Vector2::new(300.0, 200.0),
                sigma_px: 0.5,
            })
            .collect();
        let poses = [
            Rigid3::from_angle_axis(
                &Vector3::new(0.1, -0.2, 0.05),
                &Vector3::new(-0.05, -0.03, 0.5),
            ),
            Rigid3::from_angle_axis(
                &Vector3::new(-0.3, 0.1, 1.2),
                &Vector3::new(0.02, -0.01, 0.6),
            ),
        ];
        (camera, observations, poses)
    }

    /// All intrinsics free and a board warp over the fixture's 4 x 3 grid (0.09 x 0.04).
    fn warped_problem<'a>(
        camera: &'a Camera,
        observations: &'a [Observation],
    ) -> CalibrationProblem<'a> {
        CalibrationProblem {
            camera,
            free_intrinsics: (0..camera.params.len()).collect(),
            fx_from_fy: None,
            board_warp: Some(BoardWarp {
                x_sag: 2e-3,
                y_sag: -1e-3,
                centre: [0.045, 0.02],
                half_span: [0.045, 0.02],
            }),
            num_poses: 2,
            observations,
        }
    }

    fn analytic_jacobian(problem: &CalibrationProblem, x: &DVector<f64>) -> DMatrix<f64> {
        let (m, n) = (problem.num_residuals(), problem.num_params());
        let mut r = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, n);
        problem.evaluate(x, &mut r, Some(&mut j)).unwrap();
        j
    }

    /// Asserts the analytic Jacobian of `problem` at `x` equals central differences.
    fn assert_matches_finite_differences(problem: &CalibrationProblem, x: &DVector<f64>) {
        let j = analytic_jacobian(problem, x);
        let (m, n) = (problem.num_residuals(), problem.num_params());
        for col in 0..n {
            let h = 1e-6 * x[col].abs().max(1e-3);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[col] += h;
            xm[col] -= h;
            let (mut rp, mut rm) = (DVector::zeros(m), DVector::zeros(m));
            problem.evaluate(&xp, &mut rp, None).unwrap();
            problem.evaluate(&xm, &mut rm, None).unwrap();
            let fd = (rp - rm) / (2.0 * h);
            let analytic = j.column(col);
            // Central differences are accurate to O(h^2) truncation plus ~1e-16 |r| / h rounding.
            let scale = analytic.amax().max(1.0);
            assert!(
                (fd - analytic).amax() < 1e-5 * scale,
                "column {col}: analytic and numeric Jacobians differ"
            );
        }
    }

    /// The assembled Jacobian (lens model chained with the pose) against central differences.
    #[test]
    fn jacobian_matches_finite_differences() {
        let (camera, observations, poses) = fixture();
        let problem = CalibrationProblem {
            camera: &camera,
            free_intrinsics: (0..camera.params.len()).collect(),
            fx_from_fy: None,
            board_warp: None,
            num_poses: 2,
            observations: &observations,
        };
        let x = problem.pack(&camera, &poses);
        assert_matches_finite_differences(&problem, &x);
    }

    /// Observations grouped by pose declare the arrow layout, and the Jacobian (warp columns
    /// included) stays inside it; interleaved poses declare none.
    #[test]
    fn grouped_observations_declare_an_arrow_layout_that_holds() {
        let (camera, observations, poses) = fixture();
        let interleaved = warped_problem(&camera, &observations);
        assert_eq!(interleaved.arrow_layout(), None);
        let mut sorted = observations.clone();
        sorted.sort_by_key(|obs| obs.pose);
        let grouped = CalibrationProblem {
            observations: &sorted,
            ..interleaved
        };
        let layout = grouped.arrow_layout().unwrap();
        assert_eq!(layout.shared, camera.params.len() + WARP_DOF);
        assert_eq!(layout.block_rows, vec![(0, 12), (12, 24)]);
        layout.check(24, grouped.num_params()).unwrap();
        let j = analytic_jacobian(&grouped, &grouped.pack(&camera, &poses));
        assert!(layout.holds(&j));
    }

    /// The tied parameterisation fx = a * fy (OpenCV's FIX_ASPECT_RATIO): the fy column against
    /// central differences, and equal to d/dfy + a * d/dfx of the untied problem.
    #[test]
    fn tied_aspect_ratio_jacobian_matches_finite_differences() {
        let (mut camera, observations, poses) = fixture();
        let aspect = 1.013;
        camera.params[0] = aspect * camera.params[1];
        let tied = CalibrationProblem {
            camera: &camera,
            free_intrinsics: (1..camera.params.len()).collect(),
            fx_from_fy: Some(aspect),
            board_warp: None,
            num_poses: 2,
            observations: &observations,
        };
        let x = tied.pack(&camera, &poses);
        assert_eq!(x.len(), camera.params.len() - 1 + 12);
        assert_matches_finite_differences(&tied, &x);
        // fx follows fy exactly when fy moves.
        let mut moved = x.clone();
        moved[0] += 7.0;
        let (params, _) = tied.unpack(&moved);
        assert_eq!(params[0], aspect * params[1]);

        let untied = CalibrationProblem {
            camera: &camera,
            free_intrinsics: (0..camera.params.len()).collect(),
            fx_from_fy: None,
            board_warp: None,
            num_poses: 2,
            observations: &observations,
        };
        let j_tied = analytic_jacobian(&tied, &x);
        let j_full = analytic_jacobian(&untied, &untied.pack(&camera, &poses));
        let expected = j_full.column(1) + aspect * j_full.column(0);
        assert!((j_tied.column(0) - &expected).amax() < 1e-12 * expected.amax());
        for col in 1..j_tied.ncols() {
            assert_eq!(j_tied.column(col), j_full.column(col + 1));
        }
    }

    /// The board-warp columns (d px / d p_in_cam * R * e_z * d dz / d sag) against central
    /// differences, on points spread over the span so that both bases vary.
    #[test]
    fn board_warp_jacobian_matches_finite_differences() {
        // The fixture's points are a flat 4 x 3 grid spanning 0.09 x 0.04.
        let (camera, observations, poses) = fixture();
        let problem = warped_problem(&camera, &observations);
        let warp = problem.board_warp.unwrap();
        let x = problem.pack(&camera, &poses);
        assert_eq!(x.len(), camera.params.len() + WARP_DOF + 12);
        assert_eq!(problem.warp(&x), Some(warp));
        assert_matches_finite_differences(&problem, &x);
        // The warp columns are not zero (the test above would pass on two zero columns only if
        // the residuals ignored the warp too).
        let j = analytic_jacobian(&problem, &x);
        let first = camera.params.len();
        assert!(j.column(first).amax() > 1.0 && j.column(first + 1).amax() > 1.0);
    }
}
