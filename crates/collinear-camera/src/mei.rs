//! Unified camera model with radial-tangential distortion (Mei; OpenCV's `cv::omnidir` with
//! skew 0), valid beyond 90 degrees.
//!
//! Parameters `fx fy cx cy xi k1 k2 p1 p2`, xi > -1. For a camera-frame point p = (x, y, z)
//! (x right, y down, z forward):
//!
//! ```text
//! (xs, ys) = (x, y) / (z + xi |p|)                  (point on the unit sphere, then unified)
//! rs^2 = xs^2 + ys^2,   radial = 1 + k1 rs^2 + k2 rs^4
//! xd = xs radial + 2 p1 xs ys + p2 (rs^2 + 2 xs^2)
//! yd = ys radial + p1 (rs^2 + 2 ys^2) + 2 p2 xs ys
//! u = fx xd + cx,   v = fy yd + cy                  (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! Valid where z + xi |p| > 0 and, for xi > 1, where the unified map is still one-to-one,
//! z > -|p| / xi (together: z > -w |p|, w = min(xi, 1 / xi)), and where the distortion does not
//! fold (det d (xd, yd) / d (xs, ys) > 0, as for OpenCV); elsewhere projection fails with
//! `OutsideValidRegion`. With xi = 0 it is OpenCV's 4-coefficient perspective model; with
//! k = p = 0 it is the unified model, equal to EUCM with beta = 1.
//!
//! Unprojection: Newton on the distortion for (xs, ys), then the closed-form lift to the sphere
//! ray = (f xs, f ys, f - xi), f = (xi + sqrt(1 + (1 - xi^2) rs^2)) / (rs^2 + 1), defined where
//! 1 + (1 - xi^2) rs^2 > 0.

use nalgebra::{DMatrix, Matrix2, Matrix2x3, RowVector3, Vector2, Vector3};

use crate::error::{CameraError, Result};
use crate::kannala_brandt::{decenter, decenter_d_p, invert_2d};

/// Mei parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coeffs {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    xi: f64,
    k: [f64; 2],
    p: [f64; 2],
}

#[inline]
pub(crate) fn coeffs(params: &[f64]) -> Result<Coeffs> {
    match params {
        &[fx, fy, cx, cy, xi, k1, k2, p1, p2] => Ok(Coeffs {
            fx,
            fy,
            cx,
            cy,
            xi,
            k: [k1, k2],
            p: [p1, p2],
        }),
        _ => Err(CameraError::WrongParameterCount {
            model: "mei".to_string(),
            expected: 9,
            got: params.len(),
        }),
    }
}

/// Radial-tangential distortion of (xs, ys) and its 2 x 2 Jacobian.
fn distort(c: &Coeffs, s: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    let r2 = s.norm_squared();
    let [k1, k2] = c.k;
    let radial_minus_1 = r2 * (k1 + k2 * r2);
    let (t, t_jac) = decenter(&c.p, s);
    let d_radial = s.transpose() * (2.0 * k1 + 4.0 * k2 * r2);
    (
        t + s * radial_minus_1,
        t_jac + Matrix2::identity() * radial_minus_1 + s * d_radial,
    )
}

fn check_unfolded(jac: &Matrix2<f64>, s: &Vector2<f64>) -> Result<()> {
    let det = jac.determinant();
    if !(det > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "mei: distortion folds over at ({}, {}): det d(xd, yd)/d(xs, ys) = {det} <= 0",
                s.x, s.y
            ),
        });
    }
    Ok(())
}

/// Pixel and d px / d p of a camera-frame point; `d_params` (zeroed, 2 x 9) receives
/// d px / d params.
#[inline]
pub(crate) fn project(
    c: &Coeffs,
    p: &Vector3<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    let d = p.norm();
    if !(d > 0.0) {
        return Err(CameraError::centre_has_no_direction());
    }
    let w = if c.xi <= 1.0 { c.xi } else { 1.0 / c.xi };
    if !(p.z > -w * d) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "mei: ({}, {}, {}) is beyond the valid region z > -{w} |p| (xi = {})",
                p.x, p.y, p.z, c.xi
            ),
        });
    }
    let zs = p.z + c.xi * d;
    let s = Vector2::new(p.x / zs, p.y / zs);
    let (xd, dist_jac) = distort(c, &s);
    check_unfolded(&dist_jac, &s)?;
    let px = Vector2::new(c.fx * xd.x + c.cx, c.fy * xd.y + c.cy);
    let d_zs = p.transpose() * (c.xi / d) + RowVector3::new(0.0, 0.0, 1.0);
    let d_s = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0) / zs - s * d_zs / zs;
    let f = Matrix2::new(c.fx, 0.0, 0.0, c.fy);
    let f_dist = f * dist_jac;
    if let Some(j) = d_params {
        j[(0, 0)] = xd.x;
        j[(1, 1)] = xd.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        let r2 = s.norm_squared();
        let d_xi = f_dist * (s * (-d / zs));
        let d_k1 = f * (s * r2);
        let d_k2 = f * (s * (r2 * r2));
        let d_p = f * decenter_d_p(&s);
        for (col, v) in [(4, d_xi), (5, d_k1), (6, d_k2)] {
            j[(0, col)] = v.x;
            j[(1, col)] = v.y;
        }
        for k in 0..2 {
            j[(0, 7 + k)] = d_p[(0, k)];
            j[(1, 7 + k)] = d_p[(1, k)];
        }
    }
    Ok((px, f_dist * d_s))
}

/// Unit ray for a pixel, and the Newton iterations used. The caller verifies the result by
/// reprojection.
pub(crate) fn unproject(c: &Coeffs, px: &Vector2<f64>) -> Result<(Vector3<f64>, usize)> {
    let md = Vector2::new((px.x - c.cx) / c.fx, (px.y - c.cy) / c.fy);
    if !md.iter().all(|v| v.is_finite()) {
        return Err(CameraError::NonFiniteInput {
            what: format!("pixel ({}, {}) gives ({}, {})", px.x, px.y, md.x, md.y),
        });
    }
    let (s, jac, iterations) = invert_2d(&md, |s| distort(c, s));
    check_unfolded(&jac, &s)?;
    let r2 = s.norm_squared();
    let disc = 1.0 + (1.0 - c.xi * c.xi) * r2;
    if !(disc > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "mei: pixel ({}, {}) is outside the image of the valid region \
                 (rs^2 = {r2} >= 1 / (xi^2 - 1))",
                px.x, px.y
            ),
        });
    }
    let factor = (c.xi + disc.sqrt()) / (r2 + 1.0);
    let ray = Vector3::new(factor * s.x, factor * s.y, factor - c.xi);
    Ok((ray.normalize(), iterations))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{opencv, FISHEYE};
    use crate::{Camera, LensModel};

    /// xi = 0 is OpenCV's 4-coefficient model.
    #[test]
    fn zero_xi_is_opencv4() {
        let dist = [-0.12, 0.03, 2.1e-4, -1.4e-4];
        let mut p = vec![400.0, 401.0, 640.0, 480.0, 0.0];
        p.extend(dist);
        let mei = Camera::new(LensModel::Mei, p, FISHEYE).unwrap();
        let mut q = vec![400.0, 401.0, 640.0, 480.0];
        q.extend(dist);
        let ocv = Camera::new(opencv(4), q, FISHEYE).unwrap();
        for pt in [Vector3::new(0.3, -0.2, 1.7), Vector3::new(-0.5, 0.4, 1.0)] {
            let (a, b) = (mei.project(&pt).unwrap(), ocv.project(&pt).unwrap());
            assert!((a - b).amax() < 1e-12, "{a:?} vs {b:?}");
        }
        let zero = Camera::new(
            LensModel::Mei,
            vec![400.0, 401.0, 640.0, 480.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            FISHEYE,
        )
        .unwrap();
        assert!(matches!(
            zero.project(&Vector3::new(1.0, 0.0, -1e-3)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
    }

    #[test]
    fn valid_region_boundaries() {
        let mk = |xi: f64, k1: f64| {
            Camera::new(
                LensModel::Mei,
                vec![948.4, 947.9, 639.2, 481.4, xi, k1, 0.0, 0.0, 0.0],
                FISHEYE,
            )
            .unwrap()
        };
        let dir = |t: f64| Vector3::new(t.sin() * 0.8, t.sin() * -0.6, t.cos());
        // xi <= 1: the boundary is z + xi |p| = 0, theta = acos(-xi)
        let cam = mk(0.8, 0.0);
        let t = (-0.8f64).acos();
        assert!(cam.project(&dir(t - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&dir(t + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        // xi > 1: the unified map folds at theta = acos(-1 / xi), rs^2 = 1 / (xi^2 - 1)
        let cam = mk(1.2, 0.0);
        let t = (-1.0f64 / 1.2).acos();
        assert!(cam.project(&dir(t - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&dir(t + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        let rs_max = 1.0 / (1.2f64 * 1.2 - 1.0).sqrt();
        assert!(matches!(
            cam.unproject(&Vector2::new(639.2 + 948.4 * rs_max * 1.001, 481.4)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        // k1 = -0.2 with xi = 0.5: rs (1 - 0.2 rs^2) folds at rs^2 = 1 / 0.6, i.e. where
        // tan(theta/?)... found on the ray as the first theta with rs^2 > 1 / 0.6
        let cam = mk(0.5, -0.2);
        let fold_rs = (1.0f64 / 0.6).sqrt();
        let rs = |t: f64| t.sin() / (t.cos() + 0.5);
        let (mut lo, mut hi) = (0.1f64, 2.0f64);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if rs(mid) < fold_rs {
                lo = mid
            } else {
                hi = mid
            }
        }
        assert!(cam.project(&dir(lo - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&dir(hi + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        // beyond the distorted image's largest radius (rs (1 - 0.2 rs^2) <= 0.861) no pixel
        // has a preimage
        let err = cam
            .unproject(&Vector2::new(639.2 + 948.4 * 0.9, 481.4))
            .unwrap_err();
        assert!(
            matches!(
                err,
                CameraError::OutsideValidRegion { .. }
                    | CameraError::UnprojectionDidNotConverge { .. }
            ),
            "{err}"
        );
    }
}
