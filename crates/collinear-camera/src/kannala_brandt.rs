//! Kannala-Brandt / OpenCV fisheye model (`cv::fisheye`), valid beyond 90 degrees.
//!
//! Parameters `fx fy cx cy k1 k2 k3 k4`. For a camera-frame point p = (x, y, z) (x right,
//! y down, z forward), with r = sqrt(x^2 + y^2) of the 3D point (not divided by z):
//!
//! ```text
//! theta   = atan2(r, z)                     (angle from the optical axis, 0 <= theta < pi)
//! theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
//! (xd, yd) = theta_d (x, y) / r             (limit (x, y) / z on the axis)
//! u = fx xd + cx,   v = fy yd + cy          (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! Valid for theta < pi and where the mapping is monotonic, d theta_d / d theta > 0; elsewhere
//! projection fails with `OutsideValidRegion`.
//!
//! Stable form used for values and Jacobians: with rho = |p| and sin(theta) = r / rho,
//! (xd, yd) = G(theta) (x, y) / rho, where G = A P, A(theta) = theta / sin(theta) and
//! P(theta) = 1 + k1 theta^2 + ... . Then d G / d p = H (x z, y z, -r^2) / rho^3 with
//! H = G'(theta) / sin(theta) = B P + A^2 Q, B = (sin theta - theta cos theta) / sin^3 theta and
//! Q = 2 k1 + 4 k2 theta^2 + 6 k3 theta^4 + 8 k4 theta^6. A, B and H are smooth at theta = 0
//! (evaluated there by their Taylor series), so the Jacobian has no 0/0 on the optical axis, and
//! the formulas hold unchanged for z < 0 (theta > 90 degrees).
//!
//! Unprojection inverts theta_d(theta) in one dimension by a bracketed Newton iteration on the
//! monotonic branch starting at theta = 0, then rebuilds the ray
//! (sin theta (xd, yd) / theta_d, cos theta).

use nalgebra::{DMatrix, Matrix2, Matrix2x3, Vector2, Vector3};

use crate::error::{CameraError, Result};

/// Kannala-Brandt parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coeffs {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k: [f64; 4],
}

#[inline]
pub(crate) fn coeffs(params: &[f64]) -> Result<Coeffs> {
    match params {
        &[fx, fy, cx, cy, k1, k2, k3, k4] => Ok(Coeffs {
            fx,
            fy,
            cx,
            cy,
            k: [k1, k2, k3, k4],
        }),
        _ => Err(CameraError::WrongParameterCount {
            model: "kannala-brandt".to_string(),
            expected: 8,
            got: params.len(),
        }),
    }
}

/// theta / sin(theta), smooth at 0.
fn a_of(theta: f64) -> f64 {
    if theta < 1e-4 {
        1.0 + theta * theta / 6.0
    } else {
        theta / theta.sin()
    }
}

/// (sin t - t cos t) / sin^3 t = A'(t) / sin t, by its Taylor series near 0 where the closed
/// form cancels (series truncation and closed-form rounding are both ~1e-14 at t = 0.1).
fn b_of(theta: f64) -> f64 {
    if theta < 0.1 {
        let t2 = theta * theta;
        1.0 / 3.0 + t2 * (2.0 / 15.0 + t2 * (2.0 / 63.0 + t2 * (4.0 / 675.0 + t2 * 2.0 / 2079.0)))
    } else {
        let (s, c) = theta.sin_cos();
        (s - theta * c) / (s * s * s)
    }
}

/// P(theta), Q(theta) (= P'(theta) / theta) and d theta_d / d theta.
fn polys(k: &[f64; 4], theta: f64) -> (f64, f64, f64) {
    let t2 = theta * theta;
    let [k1, k2, k3, k4] = *k;
    let p = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
    let q = 2.0 * k1 + t2 * (4.0 * k2 + t2 * (6.0 * k3 + t2 * 8.0 * k4));
    let slope = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
    (p, q, slope)
}

/// Angle from the optical axis, checked against the valid region.
fn angle(p: &Vector3<f64>) -> Result<(f64, f64, f64)> {
    let r = p.x.hypot(p.y);
    let rho = r.hypot(p.z);
    if !(rho > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: "the camera centre (0, 0, 0) has no direction".to_string(),
        });
    }
    let theta = r.atan2(p.z);
    if theta >= std::f64::consts::PI {
        return Err(CameraError::OutsideValidRegion {
            what: format!("theta = {theta} rad >= pi (the backward optical axis)"),
        });
    }
    Ok((r, rho, theta))
}

/// Pixel and d px / d p of a camera-frame point; `d_params` (zeroed, 2 x 8) receives
/// d px / d params.
#[inline]
pub(crate) fn project(
    c: &Coeffs,
    p: &Vector3<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    let (r, rho, theta) = angle(p)?;
    let (poly, q, slope) = polys(&c.k, theta);
    if !(slope > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "fisheye distortion is not monotonic at theta = {theta} rad \
                 (d theta_d / d theta = {slope} <= 0)"
            ),
        });
    }
    let a = a_of(theta);
    let g = a * poly;
    let h = b_of(theta) * poly + a * a * q;
    let dir = Vector2::new(p.x / rho, p.y / rho);
    let xd = dir * g;
    let rho3 = rho * rho * rho;
    let d_g = nalgebra::RowVector3::new(p.x * p.z, p.y * p.z, -r * r) * (h / rho3);
    let d_dir =
        Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0) / rho - dir * p.transpose() / (rho * rho);
    let d_xd = d_dir * g + dir * d_g;
    let f = Matrix2::new(c.fx, 0.0, 0.0, c.fy);
    let px = Vector2::new(c.fx * xd.x + c.cx, c.fy * xd.y + c.cy);
    if let Some(j) = d_params {
        j[(0, 0)] = xd.x;
        j[(1, 1)] = xd.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        let mut t_pow = theta * theta;
        for i in 0..4 {
            j[(0, 4 + i)] = c.fx * dir.x * a * t_pow;
            j[(1, 4 + i)] = c.fy * dir.y * a * t_pow;
            t_pow *= theta * theta;
        }
    }
    Ok((px, f * d_xd))
}

/// Most iterations of the 1-D inverse.
const MAX_ITERATIONS: usize = 100;

/// Unit ray for a pixel, and the iterations used. The caller verifies the result by
/// reprojection.
pub(crate) fn unproject(c: &Coeffs, px: &Vector2<f64>) -> Result<(Vector3<f64>, usize)> {
    let xd = Vector2::new((px.x - c.cx) / c.fx, (px.y - c.cy) / c.fy);
    let theta_d = xd.norm();
    if !theta_d.is_finite() {
        return Err(CameraError::NonFiniteInput {
            what: format!("pixel ({}, {}) gives theta_d = {theta_d}", px.x, px.y),
        });
    }
    if theta_d == 0.0 {
        return Ok((Vector3::z(), 0));
    }
    let (theta, iterations) = solve_theta(&c.k, theta_d);
    let (s, cth) = theta.sin_cos();
    Ok((
        Vector3::new(s * xd.x / theta_d, s * xd.y / theta_d, cth),
        iterations,
    ))
}

/// Solve theta (1 + k1 theta^2 + ...) = theta_d on the monotonic branch from 0, keeping a
/// bracket [lo, hi] so a Newton step that leaves it (or lands where the slope is not positive)
/// is replaced by bisection.
fn solve_theta(k: &[f64; 4], theta_d: f64) -> (f64, usize) {
    let (mut lo, mut hi) = (0.0, std::f64::consts::PI);
    let mut theta = theta_d.min(0.5 * (lo + hi));
    for it in 1..=MAX_ITERATIONS {
        let (p, _, slope) = polys(k, theta);
        let resid = theta * p - theta_d;
        if resid == 0.0 {
            return (theta, it);
        }
        if slope <= 0.0 || resid > 0.0 {
            hi = theta;
        } else {
            lo = theta;
        }
        let newton = theta - resid / slope;
        let next = if slope > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - theta).abs() <= 1e-16 * theta.max(1.0) {
            return (next, it);
        }
        theta = next;
    }
    (theta, MAX_ITERATIONS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::representative_cameras;
    use crate::{Camera, LensModel};

    fn fisheye() -> Camera {
        representative_cameras()
            .into_iter()
            .find(|c| c.model == LensModel::KannalaBrandt)
            .unwrap()
    }

    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        for t in [0.0999999, 0.1, 0.1000001] {
            let (s, c) = f64::sin_cos(t);
            let closed = (s - t * c) / (s * s * s);
            assert!((b_of(t) - closed).abs() < 1e-12, "{t}");
        }
        assert!((a_of(0.99e-4) - 0.99e-4 / f64::sin(0.99e-4)).abs() < 1e-15);
        assert_eq!(a_of(0.0), 1.0);
    }

    /// On the optical axis the model is locally the pinhole fx, fy: d u / d x = fx / z,
    /// d u / d z = 0, with no 0/0 in the Jacobian.
    #[test]
    fn jacobian_on_the_optical_axis() {
        let cam = fisheye();
        let j = cam
            .project_with_jacobians(&Vector3::new(0.0, 0.0, 2.0))
            .unwrap();
        let (fx, fy) = (cam.params[0], cam.params[1]);
        let expected = Matrix2x3::new(fx / 2.0, 0.0, 0.0, 0.0, fy / 2.0, 0.0);
        assert!((j.d_px_d_point - expected).amax() < 1e-12);
        assert_eq!(j.px, Vector2::new(cam.params[2], cam.params[3]));
        assert!(j.d_px_d_params.iter().all(|v| v.is_finite()));
    }

    /// The table's fisheye sees beyond 90 degrees in its corners, so the generic tests cover
    /// z < 0 through the image as well as through the explicit wide-angle points.
    #[test]
    fn representative_fisheye_corners_look_behind() {
        let cam = fisheye();
        let ray = cam.unproject(&Vector2::new(-0.5, -0.5)).unwrap();
        let deg = ray.z.acos().to_degrees();
        assert!(deg > 100.0 && deg < 112.0, "{deg}");
    }
}
