//! Projection uncertainty: how far the projection of a fixed direction moves when the
//! intrinsics move within their covariance, over a grid of pixels.
//!
//! For grid pixel q_k the ray v_k = unproject(q_k) (estimated camera) is held fixed and projected
//! again; to first order the pixel moves by G_k d_theta, G_k = d project(v_k) / d intrinsics
//! (2 x n). With Sigma the covariance of the intrinsics (marginal over the poses, so the pose
//! uncertainty and its correlation with the intrinsics are already in it), the pixel's
//! covariance is G_k Sigma G_k^T ("camera frame": the ray is fixed in the camera frame).
//!
//! That number over-states what matters: a change of the intrinsics that looks like a rotation
//! of the camera (a principal point shift against a rotation) is absorbed by the poses and moves
//! nothing in any reconstruction. mrcal removes it by mapping the ray through the estimated
//! board poses into the reference frame and back (its `projection_uncertainty`); a point at
//! infinity only feels the rotation part of that. Here the best-fitting rotation over the whole
//! grid is removed instead, exactly the alignment [`crate::projection_difference`] fits with
//! `fit_rotation`: stacking the G_k into G (2P x n) and the rotation derivatives
//! R_k = d project(exp(w) v_k) / d w (2 x 3) into R (2P x 3), the least-squares rotation leaves
//! P G d_theta with P = I - R (R^T R)^-1 R^T, so the covariance is P G Sigma G^T P. This
//! "rotation-compensated" figure is the one reported; it is what a cross-validation with a
//! rotation fit measures, and a Monte Carlo test checks it. Points are at infinity (distance 0
//! in the result file) unless a distance is asked for.
//!
//! At a finite distance d (target units, [`projection_uncertainty_at_distance`]) the point is
//! p_k = d v_k / |v_k|: range d (not depth z) from the nominal camera centre along the ray of
//! q_k, in the nominal camera frame. Another calibration of the same capture has another camera
//! frame; what ties the two frames together is the board, seen through each calibration's
//! poses. As mrcal does, the point goes through the nominal cam_from_target_i into each board
//! frame and back out through the perturbed poses, averaged over the N posed images:
//! p' = (1/N) sum_i T'_i T_i^-1 p. To first order p' = p + w x p + tau with
//! w = mean_i J_l(a_i) d a_i (a_i the angle-axis of pose i, J_l its left Jacobian) and
//! tau = (1/N) sum_i (d t_i + [t_i]x J_l(a_i) d a_i): tau is where the nominal camera centre
//! lands in the perturbed frame, the camera centre's displacement relative to the boards
//! (target units). The translation is kept as the poses give it, since it is what a point at
//! a finite distance feels; the rotation w is replaced by the best-fitting rotation over the
//! grid, exactly as at infinity. The pixel moves by P (G d_theta + T tau), T_k the 2 x 3
//! d project(p_k) / d point, and the covariance is P H Sigma_z H^T P with H = [G | T] and
//! Sigma_z the joint covariance of (intrinsics, tau): the pose blocks of the full covariance
//! are no longer marginalised out but mapped to tau, with their correlation to the intrinsics.
//! As d -> infinity, T_k ~ f / d -> 0 (a central projection of s p has d px / d point scaled
//! by 1 / s) while G and P do not depend on d, so the figure tends to the one at infinity; a
//! finite d adds the camera centre's uncertainty (and its correlation with the intrinsics can
//! take some away near the board distances, where the observations pin projections down).
//! The camera-frame figure stays G Sigma G^T at every distance. Replacing w by the fitted
//! rotation can only lower the figure against mrcal's (the fit minimises over w), and keeps
//! it continuous with the figure at infinity, which mrcal's mean rotation would not.
//!
//! Per pixel the reported value is sqrt(trace / 2): the standard deviation of one coordinate,
//! as mrcal reports it.

use collinear_camera::Camera;
use collinear_geom::rotation::rotation_with_left_jacobian;
use collinear_geom::transform::Rigid3;
use collinear_io::{ObservationSet, TargetField};
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

use crate::problem::POSE_DOF;
use crate::refine::{inverse_times, linearise, Weighting};
use crate::{CalibError, Calibration, Result};

/// Projection uncertainty on a grid of pixel centres.
#[derive(Clone, Debug)]
pub struct ProjectionUncertaintyMap {
    pub cols: usize,
    pub rows: usize,
    /// Cell centres, row-major: (i + 0.5) width / cols - 0.5, (j + 0.5) height / rows - 0.5.
    pub pixels: Vec<Vector2<f64>>,
    /// Rotation-compensated standard deviation of one coordinate, pixels (`None` where the
    /// pixel does not unproject).
    pub sigma_px: Vec<Option<f64>>,
    /// The same with the ray held fixed in the camera frame (no rotation removed).
    pub camera_frame_sigma_px: Vec<Option<f64>>,
    /// RMS over the grid of `sigma_px` and its maximum.
    pub rms_px: f64,
    pub max_px: f64,
    /// RMS over the grid of `camera_frame_sigma_px`.
    pub camera_frame_rms_px: f64,
    /// tr(C)^2 / tr(C^2) of the rotation-compensated stacked covariance C: the effective number
    /// of independent error modes over the grid. The mean square of one draw of the errors over
    /// the grid scatters about its expectation with relative standard deviation sqrt(2 / nu).
    pub effective_dof: f64,
}

/// Cells (columns, rows) of the projection-uncertainty grid of the analysis and of psc's
/// precision rule.
pub const UNCERTAINTY_GRID: (usize, usize) = (16, 12);

/// Covariance of the intrinsics (model order) from a calibration's standard deviations and
/// correlations; held parameters have zero rows and columns.
pub fn intrinsic_covariance(calibration: &Calibration) -> DMatrix<f64> {
    let s = &calibration.param_sigmas;
    let n = s.len();
    DMatrix::from_fn(n, n, |i, j| {
        let rho = calibration.correlations[(i, j)];
        let v = s[i] * s[j] * if i == j { 1.0 } else { rho };
        if v.is_finite() {
            v
        } else {
            0.0
        }
    })
}

/// The linearised projections of a grid: which cells unproject, and the stacked covariance of
/// their projected pixels (2 per valid cell, u then v), rotation-compensated or not.
pub(crate) struct GridLinearisation {
    pub pixels: Vec<Vector2<f64>>,
    /// Index into `pixels` of each valid cell, in stacking order.
    pub valid: Vec<usize>,
    /// Unprojected ray of each valid cell (stacking order).
    pub rays: Vec<Vector3<f64>>,
    /// d px / d intrinsics, stacked (2 V x n).
    pub g: DMatrix<f64>,
    /// R: d px / d rotation of the camera frame, stacked (2 V x 3).
    rotation: DMatrix<f64>,
    /// (R^T R)^-1.
    rotation_gram_inverse: DMatrix<f64>,
}

impl GridLinearisation {
    /// Stacked covariance G Sigma G^T, optionally with the rotation removed.
    pub fn covariance(&self, sigma: &DMatrix<f64>, compensate_rotation: bool) -> DMatrix<f64> {
        if compensate_rotation {
            stacked_covariance(&self.without_rotation(&self.g), sigma)
        } else {
            stacked_covariance(&self.g, sigma)
        }
    }

    /// P a, with P = I - R (R^T R)^-1 R^T the projector that removes what a rotation of the
    /// camera frame explains, for a stacked 2 V x k matrix `a`. P is never formed (it is
    /// 2 V x 2 V); P C P = (P A) Sigma (P A)^T for C = A Sigma A^T, P being symmetric and
    /// idempotent.
    fn without_rotation(&self, a: &DMatrix<f64>) -> DMatrix<f64> {
        a - &self.rotation * (&self.rotation_gram_inverse * (self.rotation.transpose() * a))
    }
}

/// A Sigma A^T.
fn stacked_covariance(a: &DMatrix<f64>, sigma: &DMatrix<f64>) -> DMatrix<f64> {
    a * (sigma * a.transpose())
}

/// Grid pixels of `camera`'s image, the order [`crate::projection_difference`] uses.
pub(crate) fn grid_pixels(camera: &Camera, cols: usize, rows: usize) -> Vec<Vector2<f64>> {
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    (0..rows)
        .flat_map(|r| {
            (0..cols).map(move |c| {
                Vector2::new(
                    (c as f64 + 0.5) / cols as f64 * w - 0.5,
                    (r as f64 + 0.5) / rows as f64 * h - 0.5,
                )
            })
        })
        .collect()
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

pub(crate) fn linearise_grid(
    camera: &Camera,
    cols: usize,
    rows: usize,
) -> Result<GridLinearisation> {
    if cols < 2 || rows < 2 {
        return Err(CalibError::InvalidInput(
            "the uncertainty grid needs at least 2 x 2 cells".into(),
        ));
    }
    let pixels = grid_pixels(camera, cols, rows);
    let n = camera.params.len();
    let mut valid = Vec::new();
    let mut rays = Vec::new();
    let mut g_blocks = Vec::new();
    let mut r_blocks = Vec::new();
    for (k, px) in pixels.iter().enumerate() {
        let Ok(ray) = camera.unproject(px) else {
            continue;
        };
        let Ok(p) = camera.project_with_jacobians(&ray) else {
            continue;
        };
        valid.push(k);
        g_blocks.push(p.d_px_d_params.clone());
        // exp(w) v ~ v + w x v = v - [v]x w.
        r_blocks.push(p.d_px_d_point * (-skew(&ray)));
        rays.push(ray);
    }
    if valid.len() < 3 {
        return Err(CalibError::InvalidInput(
            "fewer than 3 grid pixels can be unprojected: the camera model is invalid over the image"
                .into(),
        ));
    }
    let m = 2 * valid.len();
    let mut g = DMatrix::zeros(m, n);
    let mut r = DMatrix::zeros(m, 3);
    for (i, (gb, rb)) in g_blocks.iter().zip(&r_blocks).enumerate() {
        g.view_mut((2 * i, 0), (2, n)).copy_from(gb);
        r.view_mut((2 * i, 0), (2, 3)).copy_from(rb);
    }
    let rotation_gram_inverse = (r.transpose() * &r)
        .try_inverse()
        .ok_or_else(|| CalibError::Undetermined("the grid does not determine a rotation".into()))?;
    Ok(GridLinearisation {
        pixels,
        valid,
        rays,
        g,
        rotation: r,
        rotation_gram_inverse,
    })
}

/// Per-cell sqrt(trace / 2) of the 2 x 2 diagonal blocks of a stacked covariance.
pub(crate) fn cell_sigmas(lin: &GridLinearisation, c: &DMatrix<f64>) -> Vec<Option<f64>> {
    let mut out = vec![None; lin.pixels.len()];
    for (i, &k) in lin.valid.iter().enumerate() {
        let trace = c[(2 * i, 2 * i)] + c[(2 * i + 1, 2 * i + 1)];
        out[k] = Some((0.5 * trace.max(0.0)).sqrt());
    }
    out
}

/// (rms, max) of the defined values.
pub(crate) fn rms_max(values: &[Option<f64>]) -> (f64, f64) {
    let defined: Vec<f64> = values.iter().flatten().copied().collect();
    if defined.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let rms = (defined.iter().map(|v| v * v).sum::<f64>() / defined.len() as f64).sqrt();
    (rms, defined.iter().copied().fold(0.0, f64::max))
}

/// Projection uncertainty of `camera` with intrinsics covariance `covariance` (model order,
/// n x n) at infinity on a `cols` x `rows` grid (see the module documentation).
pub fn projection_uncertainty(
    camera: &Camera,
    covariance: &DMatrix<f64>,
    cols: usize,
    rows: usize,
) -> Result<ProjectionUncertaintyMap> {
    let n = camera.params.len();
    if covariance.nrows() != n || covariance.ncols() != n {
        return Err(CalibError::InvalidInput(format!(
            "covariance is {} x {}, the model has {n} parameters",
            covariance.nrows(),
            covariance.ncols()
        )));
    }
    let lin = linearise_grid(camera, cols, rows)?;
    let compensated = lin.covariance(covariance, true);
    map_from(lin, &compensated, covariance, cols, rows)
}

/// Satterthwaite's effective degrees of freedom tr(C)^2 / tr(C^2) of a covariance (NaN when
/// it is zero).
pub(crate) fn effective_dof(c: &DMatrix<f64>) -> f64 {
    let trace = c.trace();
    let trace_sq = c.component_mul(c).sum();
    if trace > 0.0 && trace_sq > 0.0 {
        trace * trace / trace_sq
    } else {
        f64::NAN
    }
}

/// [`projection_uncertainty`] of a calibration's camera with its own covariance.
pub fn calibration_uncertainty(
    calibration: &Calibration,
    cols: usize,
    rows: usize,
) -> Result<ProjectionUncertaintyMap> {
    projection_uncertainty(
        &calibration.camera,
        &intrinsic_covariance(calibration),
        cols,
        rows,
    )
}

/// Projection uncertainty of `camera` at range `distance` (target units, > 0) on a `cols` x
/// `rows` grid (see the module documentation). `covariance` is the joint covariance of the
/// intrinsics (model order, n) and the camera centre's displacement tau relative to the boards
/// (3, target units, camera frame): (n + 3) x (n + 3), as the analysis
/// ([`crate::AnalysisOptions::uncertainty_distance`]) computes it from the full covariance of
/// the intrinsics and the poses. `camera_frame_sigma_px` uses the intrinsics'
/// block only, as at infinity.
pub fn projection_uncertainty_at_distance(
    camera: &Camera,
    covariance: &DMatrix<f64>,
    distance: f64,
    cols: usize,
    rows: usize,
) -> Result<ProjectionUncertaintyMap> {
    let n = camera.params.len();
    if covariance.nrows() != n + 3 || covariance.ncols() != n + 3 {
        return Err(CalibError::InvalidInput(format!(
            "covariance is {} x {}; at a finite distance it must be (intrinsics + camera centre) {} x {}",
            covariance.nrows(),
            covariance.ncols(),
            n + 3,
            n + 3
        )));
    }
    if !(distance.is_finite() && distance > 0.0) {
        return Err(CalibError::InvalidInput(format!(
            "the uncertainty distance must be a positive number of target units, not {distance}"
        )));
    }
    let lin = linearise_grid(camera, cols, rows)?;
    let mut h = DMatrix::zeros(lin.g.nrows(), n + 3);
    h.view_mut((0, 0), (lin.g.nrows(), n)).copy_from(&lin.g);
    for (i, ray) in lin.rays.iter().enumerate() {
        let point = ray * (distance / ray.norm());
        let p = camera.project_with_jacobians(&point)?;
        h.view_mut((2 * i, n), (2, 3)).copy_from(&p.d_px_d_point);
    }
    let compensated = stacked_covariance(&lin.without_rotation(&h), covariance);
    let intrinsics = covariance.view((0, 0), (n, n)).into_owned();
    map_from(lin, &compensated, &intrinsics, cols, rows)
}

/// The map's figures from the rotation-compensated stacked covariance and the intrinsics'
/// covariance (for the camera-frame figure).
fn map_from(
    lin: GridLinearisation,
    compensated: &DMatrix<f64>,
    intrinsics: &DMatrix<f64>,
    cols: usize,
    rows: usize,
) -> Result<ProjectionUncertaintyMap> {
    let effective_dof = effective_dof(compensated);
    let sigma_px = cell_sigmas(&lin, compensated);
    let camera_frame_sigma_px = cell_sigmas(&lin, &lin.covariance(intrinsics, false));
    let (rms_px, max_px) = rms_max(&sigma_px);
    let (camera_frame_rms_px, _) = rms_max(&camera_frame_sigma_px);
    Ok(ProjectionUncertaintyMap {
        cols,
        rows,
        pixels: lin.pixels,
        sigma_px,
        camera_frame_sigma_px,
        rms_px,
        max_px,
        camera_frame_rms_px,
        effective_dof,
    })
}

/// Displacement tau of the camera centre relative to the boards between a nominal and a
/// perturbed set of `cam_from_target` poses: where the nominal centre lands in the perturbed
/// camera frame through each board, (1/N) sum_i (t'_i - R'_i R_i^T t_i), over the N images
/// posed in both (target units; `None` when there is none).
pub(crate) fn centre_displacement(
    nominal: &[Option<Rigid3>],
    perturbed: &[Option<Rigid3>],
) -> Option<Vector3<f64>> {
    let (sum, count) = nominal
        .iter()
        .zip(perturbed)
        .filter_map(|(a, b)| Some((a.as_ref()?, b.as_ref()?)))
        .fold((Vector3::zeros(), 0usize), |(sum, count), (a, b)| {
            (
                sum + b.translation - b.rotation * (a.rotation.transpose() * a.translation),
                count + 1,
            )
        });
    (count > 0).then(|| sum / count as f64)
}

/// d tau / d (angle-axis, translation) of each pose, at the nominal poses (3 x 6 per pose, in
/// the order given): (1/N) [[t_i]x J_l(a_i) | I].
pub(crate) fn centre_displacement_jacobian(poses: &[Rigid3]) -> Vec<nalgebra::Matrix3x6<f64>> {
    let scale = 1.0 / poses.len().max(1) as f64;
    poses
        .iter()
        .map(|pose| {
            let (_, left_jacobian) = rotation_with_left_jacobian(&pose.angle_axis());
            let mut block = nalgebra::Matrix3x6::zeros();
            block
                .fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(skew(&pose.translation) * left_jacobian * scale));
            block
                .fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(Matrix3::identity() * scale));
            block
        })
        .collect()
}

/// Joint covariance of the intrinsics (model order; held ones, those with a zero sigma, have
/// zero rows) and the camera centre's displacement tau ([`centre_displacement`]), (n + 3) x
/// (n + 3), from the problem the calibration solved with the board fixed (its warp estimated
/// when the calibration has one), linearised at the solution: sigma0^2 L N^-1 L^T, L mapping
/// the state to (free intrinsics, tau). Every pose block of N takes part, with its
/// correlation to the intrinsics.
pub(crate) fn intrinsics_and_centre_covariance(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
) -> Result<DMatrix<f64>> {
    let n = calibration.camera.params.len();
    let free: Vec<usize> = (0..n)
        .filter(|&i| calibration.param_sigmas[i] > 0.0)
        .collect();
    let default_sigma = match weighting {
        Weighting::PerObservation { default_sigma_px } => default_sigma_px,
        Weighting::Unit => 1.0,
    };
    let lin = linearise(
        observations,
        target,
        calibration,
        &free,
        default_sigma,
        true,
    )?;
    let Some(mut jacobian) = lin.jacobian else {
        return Err(CalibError::Undetermined(
            "the calibration problem could not be linearised".into(),
        ));
    };
    if let Weighting::Unit = weighting {
        // Unit weights, as the refinement used them: undo the per-point sigmas.
        for (k, sigma) in lin.sigma_px.iter().enumerate() {
            for row in [2 * k, 2 * k + 1] {
                jacobian.row_mut(row).scale_mut(*sigma);
            }
        }
    }
    // A point that does not project has NaN residuals and zero Jacobian rows: it would drop
    // out of J^T J silently.
    let non_finite = |v: &f64| !v.is_finite();
    if lin.residuals.iter().any(non_finite) || jacobian.iter().any(non_finite) {
        return Err(CalibError::Undetermined(
            "a target point does not project with the calibration: the uncertainty at a distance cannot be computed".into(),
        ));
    }
    // The state's poses: the posed images of the observation set, in order.
    let poses: Vec<Rigid3> = (0..observations.images.len())
        .filter_map(|i| calibration.cam_from_target.get(i).copied().flatten())
        .collect();
    let num_state = jacobian.ncols();
    let first_pose = num_state
        .checked_sub(POSE_DOF * poses.len())
        .filter(|&first| first >= free.len())
        .ok_or_else(|| {
            CalibError::InvalidInput(
                "the calibration's poses do not match the observation set it is analysed with"
                    .into(),
            )
        })?;
    let k = free.len();
    let mut l_t = DMatrix::zeros(num_state, k + 3);
    for slot in 0..k {
        l_t[(slot, slot)] = 1.0;
    }
    for (i, block) in centre_displacement_jacobian(&poses).iter().enumerate() {
        l_t.view_mut((first_pose + POSE_DOF * i, k), (POSE_DOF, 3))
            .copy_from(&block.transpose());
    }
    // Scaling rows keeps the zero pattern, so the layout still describes the Jacobian.
    let normal = match &lin.layout {
        Some(layout) => layout.normal_matrix(&jacobian),
        None => jacobian.transpose() * &jacobian,
    };
    let z = l_t.transpose() * inverse_times(&normal, &l_t)? * calibration.sigma0.powi(2);
    // Back to model order, tau last.
    let index = |slot: usize| if slot < k { free[slot] } else { n + slot - k };
    let mut out = DMatrix::zeros(n + 3, n + 3);
    for a in 0..k + 3 {
        for b in 0..k + 3 {
            out[(index(a), index(b))] = z[(a, b)];
        }
    }
    Ok(out)
}

/// [`projection_uncertainty_at_distance`] of a calibration of `observations` on `target`, with
/// the covariance of [`intrinsics_and_centre_covariance`].
pub(crate) fn calibration_uncertainty_at_distance(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    distance: f64,
    cols: usize,
    rows: usize,
) -> Result<ProjectionUncertaintyMap> {
    let covariance =
        intrinsics_and_centre_covariance(observations, target, calibration, weighting)?;
    projection_uncertainty_at_distance(&calibration.camera, &covariance, distance, cols, rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poses() -> Vec<Rigid3> {
        vec![
            Rigid3::from_angle_axis(
                &Vector3::new(0.3, -0.2, 0.1),
                &Vector3::new(-40.0, 25.0, 400.0),
            ),
            Rigid3::from_angle_axis(
                &Vector3::new(-0.1, 0.5, 1.4),
                &Vector3::new(60.0, -10.0, 550.0),
            ),
        ]
    }

    /// The linear map of the poses' (angle-axis, translation) to the camera centre's
    /// displacement against central differences of [`centre_displacement`]. The step (1e-6 rad,
    /// 1e-4 mm) leaves a truncation error of order h^2 times the second derivative
    /// (|t| ~ 500 mm): ~1e-9, so 1e-6 absolute is a strict bound.
    #[test]
    fn centre_displacement_jacobian_matches_finite_differences() {
        let nominal: Vec<Option<Rigid3>> = poses().into_iter().map(Some).collect();
        let analytic = centre_displacement_jacobian(&poses());
        for (i, pose) in poses().iter().enumerate() {
            for column in 0..6 {
                let h = if column < 3 { 1e-6 } else { 1e-4 };
                let moved = |sign: f64| {
                    let (mut a, mut t) = (pose.angle_axis(), pose.translation);
                    if column < 3 {
                        a[column] += sign * h;
                    } else {
                        t[column - 3] += sign * h;
                    }
                    let mut perturbed = nominal.clone();
                    perturbed[i] = Some(Rigid3::from_angle_axis(&a, &t));
                    centre_displacement(&nominal, &perturbed).unwrap()
                };
                let numeric = (moved(1.0) - moved(-1.0)) / (2.0 * h);
                let error = (numeric - analytic[i].column(column)).norm();
                assert!(error < 1e-6, "pose {i} column {column}: {error}");
            }
        }
        // Identical poses do not displace the centre.
        assert!(centre_displacement(&nominal, &nominal).unwrap().norm() < 1e-12);
    }
}
