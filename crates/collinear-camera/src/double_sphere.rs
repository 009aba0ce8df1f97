//! Double Sphere model (Usenko, Demmel, Cremers 2018), valid beyond 90 degrees.
//!
//! Parameters `fx fy cx cy xi alpha`, xi in (-1, 1), alpha in [0, 1]. For a camera-frame point
//! p = (x, y, z) (x right, y down, z forward):
//!
//! ```text
//! d1 = |p|,  zeta = xi d1 + z,  d2 = sqrt(x^2 + y^2 + zeta^2)
//! D  = alpha d2 + (1 - alpha) zeta
//! u  = fx x / D + cx,   v = fy y / D + cy      (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! Valid where zeta > -w1 d2, w1 = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha:
//! the second sphere's unified projection is one-to-one there (for alpha <= 0.5 it is D > 0,
//! for alpha > 0.5 the fold of the unified map), and the first stage is monotonic for
//! |xi| < 1; elsewhere projection fails with `OutsideValidRegion`. The paper states this region
//! as z > -w2 d1, w2 = (w1 + xi) / sqrt(2 w1 xi + xi^2 + 1), but that closed form is not the
//! exact boundary: it is slightly narrower for xi > 0 and wider for xi < 0, where it admits
//! points with D < 0 (alpha = 0, xi = -0.5: it accepts 63.4 degrees, D = 0 at 60), so the exact
//! condition is used. With xi = alpha = 0 it is the pinhole camera.
//!
//! Unprojection is the paper's closed form: with m = ((u - cx) / fx, (v - cy) / fy), r^2 = |m|^2,
//! mz = (1 - alpha^2 r^2) / (alpha sqrt(1 - (2 alpha - 1) r^2) + 1 - alpha),
//! ray = k (mx, my, mz) - (0, 0, xi), k = (mz xi + sqrt(mz^2 + (1 - xi^2) r^2)) / (mz^2 + r^2);
//! defined for alpha <= 0.5 or r^2 < 1 / (2 alpha - 1).

use nalgebra::{DMatrix, Matrix2x3, RowVector3, Vector2, Vector3};

use crate::error::{CameraError, Result};

/// Double Sphere parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coeffs {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    xi: f64,
    alpha: f64,
}

#[inline]
pub(crate) fn coeffs(params: &[f64]) -> Result<Coeffs> {
    match params {
        &[fx, fy, cx, cy, xi, alpha] => Ok(Coeffs {
            fx,
            fy,
            cx,
            cy,
            xi,
            alpha,
        }),
        _ => Err(CameraError::WrongParameterCount {
            model: "double-sphere".to_string(),
            expected: 6,
            got: params.len(),
        }),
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
    let d1 = p.norm();
    if !(d1 > 0.0) {
        return Err(CameraError::centre_has_no_direction());
    }
    let zeta = c.xi * d1 + p.z;
    let d2 = (p.x * p.x + p.y * p.y + zeta * zeta).sqrt();
    // w1 of the valid region zeta > -w1 d2.
    let w1 = crate::eucm::valid_bound(c.alpha);
    if !(zeta > -w1 * d2) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "double sphere: ({}, {}, {}) is {:.3} degrees off-axis, beyond the valid \
                 region xi |p| + z > -{w1} d2",
                p.x,
                p.y,
                p.z,
                (p.z / d1).clamp(-1.0, 1.0).acos().to_degrees()
            ),
        });
    }
    let den = c.alpha * d2 + (1.0 - c.alpha) * zeta;
    let m = Vector2::new(p.x / den, p.y / den);
    let px = Vector2::new(c.fx * m.x + c.cx, c.fy * m.y + c.cy);
    // d zeta / d p, d d2 / d p, d D / d p
    let d_zeta = p.transpose() * (c.xi / d1) + RowVector3::new(0.0, 0.0, 1.0);
    let d_d2 = (RowVector3::new(p.x, p.y, 0.0) + d_zeta * zeta) / d2;
    let d_den = d_d2 * c.alpha + d_zeta * (1.0 - c.alpha);
    let d_m = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0) / den - m * d_den / den;
    let d_point = Matrix2x3::from_rows(&[d_m.row(0) * c.fx, d_m.row(1) * c.fy]);
    if let Some(j) = d_params {
        j[(0, 0)] = m.x;
        j[(1, 1)] = m.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        // D depends on xi through zeta (d zeta / d xi = d1) and on alpha directly
        let d_den_d_xi = (c.alpha * zeta / d2 + 1.0 - c.alpha) * d1;
        let d_den_d_alpha = d2 - zeta;
        for (col, d_den_d) in [(4, d_den_d_xi), (5, d_den_d_alpha)] {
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
    let s = 1.0 - (2.0 * c.alpha - 1.0) * r2;
    if !(s > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "double sphere: pixel ({}, {}) is outside the image of the valid region \
                 (r^2 = {r2} >= 1 / (2 alpha - 1) = {})",
                px.x,
                px.y,
                1.0 / (2.0 * c.alpha - 1.0)
            ),
        });
    }
    let mz = (1.0 - c.alpha * c.alpha * r2) / (c.alpha * s.sqrt() + 1.0 - c.alpha);
    let k = (mz * c.xi + (mz * mz + (1.0 - c.xi * c.xi) * r2).sqrt()) / (mz * mz + r2);
    let ray = Vector3::new(k * m.x, k * m.y, k * mz - c.xi);
    Ok(ray.normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::FISHEYE;
    use crate::{Camera, LensModel};

    /// xi = alpha = 0 is the pinhole camera.
    #[test]
    fn zero_xi_and_alpha_is_the_pinhole() {
        let cam = Camera::new(
            LensModel::DoubleSphere,
            vec![400.0, 401.0, 640.0, 480.0, 0.0, 0.0],
            FISHEYE,
        )
        .unwrap();
        let p = Vector3::new(0.3, -0.2, 1.7);
        let px = cam.project(&p).unwrap();
        let pinhole = Vector2::new(400.0 * 0.3 / 1.7 + 640.0, 401.0 * -0.2 / 1.7 + 480.0);
        assert!((px - pinhole).amax() < 1e-12, "{px:?} vs {pinhole:?}");
        assert!(matches!(
            cam.project(&Vector3::new(1.0, 0.0, -1e-3)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
    }

    fn dir(t: f64) -> Vector3<f64> {
        Vector3::new(t.sin() * 0.6, t.sin() * 0.8, t.cos())
    }

    /// Largest angle off-axis that alpha, xi see, from the boundary zeta = -w1 d2 solved for
    /// cos(theta) = c on the unit sphere: (xi + c)^2 = k^2 (1 - c^2), k = w1 / sqrt(1 - w1^2),
    /// on the branch xi + c < 0: c = (-xi - k sqrt(1 + k^2 - xi^2)) / (1 + k^2).
    fn theta_max(xi: f64, alpha: f64) -> f64 {
        let w1 = if alpha <= 0.5 {
            alpha / (1.0 - alpha)
        } else {
            (1.0 - alpha) / alpha
        };
        let k = w1 / (1.0 - w1 * w1).sqrt();
        ((-xi - k * (1.0 + k * k - xi * xi).sqrt()) / (1.0 + k * k)).acos()
    }

    /// The valid region's boundary: just inside projects, just outside is refused, and a pixel
    /// beyond the image of the valid region (alpha > 0.5) has no ray.
    #[test]
    fn valid_region_boundary() {
        let (xi, alpha) = (-0.18, 0.59);
        let cam = Camera::new(
            LensModel::DoubleSphere,
            vec![401.0, 400.6, 639.2, 481.4, xi, alpha],
            FISHEYE,
        )
        .unwrap();
        let t_max = theta_max(xi, alpha);
        // 126.6 degrees, where the image radius peaks (the paper's w2 says 125.6)
        assert!(
            (t_max.to_degrees() - 126.6).abs() < 0.05,
            "{}",
            t_max.to_degrees()
        );
        assert!(cam.project(&dir(t_max - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&dir(t_max + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        // r_max = 1 / sqrt(2 alpha - 1) = 2.357 on normalised coordinates: 946 px from cx
        let r_max = 1.0 / (2.0 * alpha - 1.0f64).sqrt();
        let px = Vector2::new(639.2 + 401.0 * r_max * 1.001, 481.4);
        assert!(matches!(
            cam.unproject(&px),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        assert!(cam
            .unproject(&Vector2::new(639.2 + 401.0 * r_max * 0.99, 481.4))
            .is_ok());
    }

    /// alpha = 0, xi = -0.5 sees to 60 degrees (D = xi |p| + z = 0 there); the paper's w2 would
    /// accept up to 63.4 degrees, where D < 0 gives a pixel on the opposite side. Such a point
    /// must be refused, not projected.
    #[test]
    fn negative_xi_refuses_points_with_negative_denominator() {
        let cam = Camera::new(
            LensModel::DoubleSphere,
            vec![401.0, 400.6, 639.2, 481.4, -0.5, 0.0],
            FISHEYE,
        )
        .unwrap();
        assert!((theta_max(-0.5, 0.0).to_degrees() - 60.0).abs() < 1e-9);
        assert!(cam.project(&dir(59.9f64.to_radians())).is_ok());
        assert!(matches!(
            cam.project(&dir(62.0f64.to_radians())),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        // and the same boundary with alpha > 0 (D > 0 throughout, fold of the second stage)
        let cam = Camera::new(
            LensModel::DoubleSphere,
            vec![401.0, 400.6, 639.2, 481.4, -0.5, 0.7],
            FISHEYE,
        )
        .unwrap();
        let t = theta_max(-0.5, 0.7);
        assert!(cam.project(&dir(t - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&dir(t + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
    }
}
