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
//! rotation fit measures, and a Monte Carlo test checks it. Points are at infinity (distance 0):
//! at a finite distance the translation uncertainty of the poses would add to it.
//!
//! Per pixel the reported value is sqrt(trace / 2): the standard deviation of one coordinate,
//! as mrcal reports it.

use collinear_camera::Camera;
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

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
    /// d px / d intrinsics, stacked (2 V x n).
    pub g: DMatrix<f64>,
    /// P = I - R (R^T R)^-1 R^T (2 V x 2 V).
    pub rotation_projector: DMatrix<f64>,
}

impl GridLinearisation {
    /// Stacked covariance G Sigma G^T, optionally with the rotation removed.
    pub fn covariance(&self, sigma: &DMatrix<f64>, compensate_rotation: bool) -> DMatrix<f64> {
        let c = &self.g * sigma * self.g.transpose();
        if compensate_rotation {
            &self.rotation_projector * c * &self.rotation_projector
        } else {
            c
        }
    }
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
    let rtr_inv = (r.transpose() * &r)
        .try_inverse()
        .ok_or_else(|| CalibError::Undetermined("the grid does not determine a rotation".into()))?;
    let rotation_projector = DMatrix::identity(m, m) - &r * rtr_inv * r.transpose();
    Ok(GridLinearisation {
        pixels,
        valid,
        g,
        rotation_projector,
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
    let effective_dof = effective_dof(&compensated);
    let sigma_px = cell_sigmas(&lin, &compensated);
    let camera_frame_sigma_px = cell_sigmas(&lin, &lin.covariance(covariance, false));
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
