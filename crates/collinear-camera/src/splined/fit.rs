//! The spline values of a splined camera fitted to rays and their pixels with the core held:
//! regularised linear least squares (the correction is linear in the values).
//!
//! Per component c, with B the B-spline weights of the samples' plane points u_k,
//! m_k = (px_k - c) / f - u_k the correction each sample needs, and D the roughness stencils
//! of [`super::regularization`]: minimise |B s_c - m_c|^2 + w^2 |D s_c|^2 (both terms in
//! pixels once multiplied by f_c, which cancels), w from
//! [`super::regularization::Regularization::for_observations`] with `fraction` in place of
//! its 1%, plus a ridge of 1e-12 of the mean diagonal that only matters for knots no sample and
//! no stencil reaches.

use nalgebra::{DMatrix, Vector2, Vector3};

use super::regularization::{num_roughness_rows, roughness_stencils};
use super::{stereographic, Grid};
use crate::error::{CameraError, Result};
use crate::Camera;

/// The normal equations: (B^T B + w^2 D^T D) s_c = B^T m_c for c = x, y (columns of `rhs`).
struct Normal {
    a: DMatrix<f64>,
    rhs: DMatrix<f64>,
}

fn accumulate_samples(
    normal: &mut Normal,
    core: &Camera,
    grid: &Grid,
    samples: &[(Vector3<f64>, Vector2<f64>)],
) -> usize {
    let f = Vector2::new(core.params[0], core.params[1]);
    let c = Vector2::new(core.params[2], core.params[3]);
    let mut used = 0;
    for (ray, px) in samples {
        let Ok((u, _)) = stereographic(ray) else {
            continue;
        };
        let m = (px - c).component_div(&f) - u;
        let patch = grid.patch(&u);
        for (i, j, wk) in patch.knots() {
            let k = j * grid.nx + i;
            normal.rhs[(k, 0)] += wk * m.x;
            normal.rhs[(k, 1)] += wk * m.y;
            for (i2, j2, wl) in patch.knots() {
                normal.a[(k, j2 * grid.nx + i2)] += wk * wl;
            }
        }
        used += 1;
    }
    used
}

/// `core` (a splined camera; its spline values are ignored) with the spline values that best
/// map each sample's ray to its pixel, regularised with `fraction` (see the module header).
/// Errors: a camera that is not splined, fewer than 3 samples with a plane point, or a
/// singular system.
pub(crate) fn fit_spline_values(
    core: &Camera,
    samples: &[(Vector3<f64>, Vector2<f64>)],
    fraction: f64,
) -> Result<Camera> {
    let grid = Grid::of(&core.model).ok_or_else(|| CameraError::FitFailed {
        reason: format!("{} is not a splined model", core.model),
    })?;
    core.validate()?;
    let n = grid.nx * grid.ny;
    let mut normal = Normal {
        a: DMatrix::zeros(n, n),
        rhs: DMatrix::zeros(n, 2),
    };
    let used = accumulate_samples(&mut normal, core, &grid, samples);
    if used < 3 {
        return Err(CameraError::FitFailed {
            reason: format!("only {used} samples map to the stereographic plane"),
        });
    }
    let w2 = fraction * 2.0 * used as f64 / num_roughness_rows(&grid).max(1) as f64;
    for stencil in roughness_stencils(&grid) {
        for &(k, ck) in &stencil {
            for &(l, cl) in &stencil {
                normal.a[(k, l)] += w2 * ck * cl;
            }
        }
    }
    let ridge = 1e-12 * normal.a.trace() / n as f64;
    for k in 0..n {
        normal.a[(k, k)] += ridge;
    }
    let values = normal
        .a
        .cholesky()
        .ok_or_else(|| CameraError::FitFailed {
            reason: "the regularised spline system is singular".to_string(),
        })?
        .solve(&normal.rhs);
    let mut params = core.params.clone();
    for k in 0..n {
        params[4 + 2 * k] = values[(k, 0)];
        params[5 + 2 * k] = values[(k, 1)];
    }
    Camera::new(core.model, params, core.image_size)
}
