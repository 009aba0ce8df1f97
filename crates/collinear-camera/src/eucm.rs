//! Extended Unified Camera Model, EUCM (Khomenko, Wang, Hafner 2016), valid beyond 90 degrees.
//!
//! Parameters `fx fy cx cy alpha beta`, alpha in [0, 1], beta > 0. For a camera-frame point
//! p = (x, y, z) (x right, y down, z forward):
//!
//! ```text
//! d = sqrt(beta (x^2 + y^2) + z^2),   D = alpha d + (1 - alpha) z
//! u = fx x / D + cx,   v = fy y / D + cy      (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! Valid where z > -w d, w = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha
//! (as in Basalt: beyond it D <= 0 or the mapping folds); elsewhere projection fails with
//! `OutsideValidRegion`. alpha = 0 is the pinhole camera; beta = 1 is the unified model with
//! xi = alpha / (1 - alpha) (see [`crate::convert::eucm_to_mei`]).
//!
//! Unprojection is closed form: with m = ((u - cx) / fx, (v - cy) / fy), r^2 = |m|^2,
//! mz = (1 - beta alpha^2 r^2) / (alpha sqrt(1 - (2 alpha - 1) beta r^2) + 1 - alpha), the ray
//! is (mx, my, mz) normalised; defined for alpha <= 0.5 or beta r^2 < 1 / (2 alpha - 1).

use nalgebra::{DMatrix, Matrix2x3, RowVector3, Vector2, Vector3};

use crate::error::{CameraError, Result};

/// EUCM parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coeffs {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    alpha: f64,
    beta: f64,
}

#[inline]
pub(crate) fn coeffs(params: &[f64]) -> Result<Coeffs> {
    match params {
        &[fx, fy, cx, cy, alpha, beta] => Ok(Coeffs {
            fx,
            fy,
            cx,
            cy,
            alpha,
            beta,
        }),
        _ => Err(CameraError::WrongParameterCount {
            model: "eucm".to_string(),
            expected: 6,
            got: params.len(),
        }),
    }
}

/// w of the valid region z > -w d; the same bound of alpha is double sphere's w1.
pub(crate) fn valid_bound(alpha: f64) -> f64 {
    if alpha <= 0.5 {
        alpha / (1.0 - alpha)
    } else {
        (1.0 - alpha) / alpha
    }
}

/// Pixel and d px / d p of a camera-frame point; `d_params` (zeroed, 2 x 6) receives
/// d px / d params.
#[inline]
pub(crate) fn project(
    c: &Coeffs,
    p: &Vector3<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    let r2 = p.x * p.x + p.y * p.y;
    let d = (c.beta * r2 + p.z * p.z).sqrt();
    if !(d > 0.0) {
        return Err(CameraError::centre_has_no_direction());
    }
    let w = valid_bound(c.alpha);
    if !(p.z > -w * d) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "eucm: ({}, {}, {}) is beyond the valid region z > -{w} d (d = {d})",
                p.x, p.y, p.z
            ),
        });
    }
    let den = c.alpha * d + (1.0 - c.alpha) * p.z;
    let m = Vector2::new(p.x / den, p.y / den);
    let px = Vector2::new(c.fx * m.x + c.cx, c.fy * m.y + c.cy);
    let d_d = RowVector3::new(c.beta * p.x, c.beta * p.y, p.z) / d;
    let d_den = d_d * c.alpha + RowVector3::new(0.0, 0.0, 1.0 - c.alpha);
    let d_m = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0) / den - m * d_den / den;
    let d_point = Matrix2x3::from_rows(&[d_m.row(0) * c.fx, d_m.row(1) * c.fy]);
    if let Some(j) = d_params {
        j[(0, 0)] = m.x;
        j[(1, 1)] = m.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        let d_den_d_alpha = d - p.z;
        let d_den_d_beta = c.alpha * r2 / (2.0 * d);
        for (col, d_den_d) in [(4, d_den_d_alpha), (5, d_den_d_beta)] {
            j[(0, col)] = -c.fx * m.x * d_den_d / den;
            j[(1, col)] = -c.fy * m.y * d_den_d / den;
        }
    }
    Ok((px, d_point))
}

/// Unit ray for a pixel (closed form). The caller verifies the result by reprojection.
pub(crate) fn unproject(c: &Coeffs, px: &Vector2<f64>) -> Result<Vector3<f64>> {
    let m = Vector2::new((px.x - c.cx) / c.fx, (px.y - c.cy) / c.fy);
    let r2 = m.norm_squared();
    if !r2.is_finite() {
        return Err(CameraError::NonFiniteInput {
            what: format!("pixel ({}, {}) gives r^2 = {r2}", px.x, px.y),
        });
    }
    let s = 1.0 - (2.0 * c.alpha - 1.0) * c.beta * r2;
    if !(s > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "eucm: pixel ({}, {}) is outside the image of the valid region \
                 (beta r^2 = {} >= 1 / (2 alpha - 1) = {})",
                px.x,
                px.y,
                c.beta * r2,
                1.0 / (2.0 * c.alpha - 1.0)
            ),
        });
    }
    let mz = (1.0 - c.beta * c.alpha * c.alpha * r2) / (c.alpha * s.sqrt() + 1.0 - c.alpha);
    Ok(Vector3::new(m.x, m.y, mz).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::FISHEYE;
    use crate::{Camera, LensModel};

    /// alpha = 0 is the pinhole camera whatever beta.
    #[test]
    fn zero_alpha_is_the_pinhole() {
        let cam = Camera::new(
            LensModel::Eucm,
            vec![400.0, 401.0, 640.0, 480.0, 0.0, 1.3],
            FISHEYE,
        )
        .unwrap();
        let p = Vector3::new(0.3, -0.2, 1.7);
        let pinhole = Vector2::new(400.0 * 0.3 / 1.7 + 640.0, 401.0 * -0.2 / 1.7 + 480.0);
        assert!((cam.project(&p).unwrap() - pinhole).amax() < 1e-12);
        assert!(matches!(
            cam.project(&Vector3::new(1.0, 0.0, -1e-3)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
    }

    #[test]
    fn valid_region_boundary() {
        let (alpha, beta) = (0.62, 1.05);
        let cam = Camera::new(
            LensModel::Eucm,
            vec![483.5, 483.1, 639.2, 481.4, alpha, beta],
            FISHEYE,
        )
        .unwrap();
        // boundary z = -w d on the ray (sin t, 0, cos t): tan t = -1 / (w sqrt(beta)) ...
        // solved here by bisection on the sign of z + w d
        let w = (1.0 - alpha) / alpha;
        let g = |t: f64| t.cos() + w * (beta * t.sin().powi(2) + t.cos().powi(2)).sqrt();
        let (mut lo, mut hi) = (1.6f64, 3.1f64);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if g(mid) > 0.0 {
                lo = mid
            } else {
                hi = mid
            }
        }
        let dir = |t: f64| Vector3::new(t.sin(), 0.0, t.cos());
        assert!(cam.project(&dir(lo - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&dir(hi + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        let r_max = 1.0 / ((2.0 * alpha - 1.0) * beta).sqrt();
        assert!(matches!(
            cam.unproject(&Vector2::new(639.2, 481.4 + 483.1 * r_max * 1.001)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        assert!(cam
            .unproject(&Vector2::new(639.2, 481.4 + 483.1 * r_max * 0.99))
            .is_ok());
    }
}
