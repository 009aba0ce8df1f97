//! Kannala-Brandt models (`kannala-brandt` = `cv::fisheye`, and `kb-k{n}[-p]`), valid beyond
//! 90 degrees.
//!
//! Parameters `fx fy cx cy k1..kn [p1 p2]`, n in 1..=6. For a camera-frame point
//! p = (x, y, z) (x right, y down, z forward), with r = sqrt(x^2 + y^2) of the 3D point (not
//! divided by z):
//!
//! ```text
//! theta   = atan2(r, z)                     (angle from the optical axis, 0 <= theta < pi)
//! theta_d = theta (1 + k1 theta^2 + k2 theta^4 + ... + kn theta^(2n))
//! (xd, yd) = theta_d (x, y) / r             (limit (x, y) / z on the axis)
//! with decentering (OpenCV's radtan tangential terms on (xd, yd), rd^2 = xd^2 + yd^2):
//!   xd' = xd + 2 p1 xd yd + p2 (rd^2 + 2 xd^2),  yd' = yd + p1 (rd^2 + 2 yd^2) + 2 p2 xd yd
//! u = fx xd' + cx,  v = fy yd' + cy         (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! Valid for theta < pi, where the radial mapping is monotonic (d theta_d / d theta > 0) and,
//! with decentering, where the tangential map does not fold (det d (xd', yd') / d (xd, yd) > 0);
//! elsewhere projection fails with `OutsideValidRegion`.
//!
//! Stable form used for values and Jacobians: with rho = |p| and sin(theta) = r / rho,
//! (xd, yd) = G(theta) (x, y) / rho, where G = A P, A(theta) = theta / sin(theta) and
//! P(theta) = 1 + k1 theta^2 + ... . Then d G / d p = H (x z, y z, -r^2) / rho^3 with
//! H = G'(theta) / sin(theta) = B P + A^2 Q, B = (sin theta - theta cos theta) / sin^3 theta and
//! Q = P'(theta) / theta = 2 k1 + 4 k2 theta^2 + ... . A, B and H are smooth at theta = 0
//! (evaluated there by their Taylor series), so the Jacobian has no 0/0 on the optical axis, and
//! the formulas hold unchanged for z < 0 (theta > 90 degrees).
//!
//! Unprojection undoes the decentering by 2-D Newton on (xd, yd), then inverts
//! theta_d(theta) in one dimension by a bracketed Newton iteration on the monotonic branch
//! starting at theta = 0, and rebuilds the ray (sin theta (xd, yd) / theta_d, cos theta).

use nalgebra::{DMatrix, Matrix2, Matrix2x3, Vector2, Vector3};

use crate::error::{CameraError, Result};
use crate::model::{LensModel, KB_MAX_RADIAL};

const MAX_K: usize = KB_MAX_RADIAL as usize;

/// Kannala-Brandt parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coeffs {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// k1..kn in the first `n` entries, the rest zero.
    k: [f64; MAX_K],
    /// Number of radial terms, 1..=6.
    n: usize,
    /// Decentering p1, p2, when the model has them.
    p: Option<[f64; 2]>,
}

#[inline]
pub(crate) fn coeffs(model: &LensModel, params: &[f64]) -> Result<Coeffs> {
    let wrong = || CameraError::WrongParameterCount {
        model: model.name(),
        expected: model.num_params(),
        got: params.len(),
    };
    let LensModel::KannalaBrandt {
        radial,
        decentering,
    } = *model
    else {
        return Err(CameraError::OutsideValidRegion {
            what: format!("{model} is not a Kannala-Brandt model"),
        });
    };
    let n = usize::from(radial);
    if !(1..=MAX_K).contains(&n) {
        return Err(CameraError::UnknownModel {
            name: model.name(),
            known: format!("kannala-brandt radial terms 1..={MAX_K}"),
        });
    }
    if params.len() != model.num_params() {
        return Err(wrong());
    }
    let (&[fx, fy, cx, cy], rest) = params.split_first_chunk::<4>().ok_or_else(wrong)?;
    let mut k = [0.0; MAX_K];
    k[..n].copy_from_slice(&rest[..n]);
    let p = match (decentering, &rest[n..]) {
        (false, []) => None,
        (true, &[p1, p2]) => Some([p1, p2]),
        _ => return Err(wrong()),
    };
    Ok(Coeffs {
        fx,
        fy,
        cx,
        cy,
        k,
        n,
        p,
    })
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

/// P(theta), Q(theta) (= P'(theta) / theta) and d theta_d / d theta, by Horner's rule in
/// theta^2 over k1..kn (the same operations, in the same order, for every n).
fn polys(c: &Coeffs, theta: f64) -> (f64, f64, f64) {
    let t2 = theta * theta;
    let n = c.n;
    let kn = c.k[n - 1];
    let (mut p, mut q, mut slope) = (
        t2 * kn,
        t2 * (2 * n) as f64 * kn,
        t2 * (2 * n + 1) as f64 * kn,
    );
    for i in (1..n).rev() {
        // k_i is c.k[i - 1]; its coefficients in P, Q and the slope are 1, 2i and 2i + 1
        let ki = c.k[i - 1];
        p = t2 * (ki + p);
        slope = t2 * ((2 * i + 1) as f64 * ki + slope);
        if i >= 2 {
            q = t2 * ((2 * i) as f64 * ki + q);
        }
    }
    if n == 1 {
        q = 0.0;
    }
    (1.0 + p, 2.0 * c.k[0] + q, 1.0 + slope)
}

/// Angle from the optical axis, checked against the valid region.
fn angle(p: &Vector3<f64>) -> Result<(f64, f64, f64)> {
    let r = p.x.hypot(p.y);
    let rho = r.hypot(p.z);
    if !(rho > 0.0) {
        return Err(CameraError::centre_has_no_direction());
    }
    let theta = r.atan2(p.z);
    if theta >= std::f64::consts::PI {
        return Err(CameraError::OutsideValidRegion {
            what: format!("theta = {theta} rad >= pi (the backward optical axis)"),
        });
    }
    Ok((r, rho, theta))
}

/// OpenCV's tangential terms applied to (xd, yd): the moved point and its 2 x 2 Jacobian
/// d (xd', yd') / d (xd, yd).
pub(crate) fn decenter(p: &[f64; 2], xd: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
    let [p1, p2] = *p;
    let (x, y) = (xd.x, xd.y);
    let r2 = x * x + y * y;
    let moved = Vector2::new(
        x + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    );
    let jac = Matrix2::new(
        1.0 + 2.0 * p1 * y + 6.0 * p2 * x,
        2.0 * p1 * x + 2.0 * p2 * y,
        2.0 * p1 * x + 2.0 * p2 * y,
        1.0 + 6.0 * p1 * y + 2.0 * p2 * x,
    );
    (moved, jac)
}

/// d (xd', yd') / d (p1, p2) at (xd, yd).
pub(crate) fn decenter_d_p(xd: &Vector2<f64>) -> Matrix2<f64> {
    let (x, y) = (xd.x, xd.y);
    let r2 = x * x + y * y;
    Matrix2::new(2.0 * x * y, r2 + 2.0 * x * x, r2 + 2.0 * y * y, 2.0 * x * y)
}

/// The tangential map folds where its Jacobian determinant is not positive.
pub(crate) fn check_decentering_unfolds(jac: &Matrix2<f64>, xd: &Vector2<f64>) -> Result<()> {
    let det = jac.determinant();
    if !(det > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "decentering folds over at ({}, {}): det d(xd', yd')/d(xd, yd) = {det} <= 0",
                xd.x, xd.y
            ),
        });
    }
    Ok(())
}

/// Pixel and d px / d p of a camera-frame point; `d_params` (zeroed, 2 x num_params)
/// receives d px / d params.
#[inline]
pub(crate) fn project(
    c: &Coeffs,
    p: &Vector3<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    let (r, rho, theta) = angle(p)?;
    let (poly, q, slope) = polys(c, theta);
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
    let Some(dec) = &c.p else {
        let px = Vector2::new(c.fx * xd.x + c.cx, c.fy * xd.y + c.cy);
        if let Some(j) = d_params {
            j[(0, 0)] = xd.x;
            j[(1, 1)] = xd.y;
            j[(0, 2)] = 1.0;
            j[(1, 3)] = 1.0;
            let mut t_pow = theta * theta;
            for i in 0..c.n {
                j[(0, 4 + i)] = c.fx * dir.x * a * t_pow;
                j[(1, 4 + i)] = c.fy * dir.y * a * t_pow;
                t_pow *= theta * theta;
            }
        }
        return Ok((px, f * d_xd));
    };
    let (moved, t) = decenter(dec, &xd);
    check_decentering_unfolds(&t, &xd)?;
    let px = Vector2::new(c.fx * moved.x + c.cx, c.fy * moved.y + c.cy);
    if let Some(j) = d_params {
        j[(0, 0)] = moved.x;
        j[(1, 1)] = moved.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        let ft = f * t;
        let mut t_pow = theta * theta;
        for i in 0..c.n {
            // d xd / d k_i = dir A theta^(2i)
            let col = ft * (dir * (a * t_pow));
            j[(0, 4 + i)] = col.x;
            j[(1, 4 + i)] = col.y;
            t_pow *= theta * theta;
        }
        let d_p = f * decenter_d_p(&xd);
        for k in 0..2 {
            j[(0, 4 + c.n + k)] = d_p[(0, k)];
            j[(1, 4 + c.n + k)] = d_p[(1, k)];
        }
    }
    Ok((px, f * t * d_xd))
}

/// Most iterations of the 1-D inverse (and of the 2-D decentering inverse).
const MAX_ITERATIONS: usize = 100;

/// Unit ray for a pixel, and the iterations used. The caller verifies the result by
/// reprojection.
pub(crate) fn unproject(c: &Coeffs, px: &Vector2<f64>) -> Result<(Vector3<f64>, usize)> {
    let moved = Vector2::new((px.x - c.cx) / c.fx, (px.y - c.cy) / c.fy);
    if !moved.iter().all(|v| v.is_finite()) {
        return Err(CameraError::NonFiniteInput {
            what: format!(
                "pixel ({}, {}) gives ({}, {})",
                px.x, px.y, moved.x, moved.y
            ),
        });
    }
    let (xd, dec_iterations) = match &c.p {
        None => (moved, 0),
        Some(dec) => undo_decentering(dec, &moved)?,
    };
    let theta_d = xd.norm();
    if !theta_d.is_finite() {
        return Err(CameraError::NonFiniteInput {
            what: format!("pixel ({}, {}) gives theta_d = {theta_d}", px.x, px.y),
        });
    }
    if theta_d == 0.0 {
        return Ok((Vector3::z(), dec_iterations));
    }
    let (theta, iterations) = solve_theta(c, theta_d);
    let (s, cth) = theta.sin_cos();
    Ok((
        Vector3::new(s * xd.x / theta_d, s * xd.y / theta_d, cth),
        dec_iterations + iterations,
    ))
}

/// Solve decenter(xd) = `moved` for xd (see [`invert_2d`]); errors where the result lies on a
/// fold of the tangential map.
pub(crate) fn undo_decentering(
    dec: &[f64; 2],
    moved: &Vector2<f64>,
) -> Result<(Vector2<f64>, usize)> {
    let (xd, jac, iterations) = invert_2d(moved, |x| decenter(dec, x));
    check_decentering_unfolds(&jac, &xd)?;
    Ok((xd, iterations))
}

/// Solve f(x) = `target` for x by Newton's method from x = `target` (the distortion-free
/// guess), with step halving whenever a step would not reduce |f(x) - target| or would cross a
/// fold (det f' <= 0). Returns x, f'(x) and the iterations; stops at the rounding floor, and the
/// caller's reprojection check decides whether the result is good enough.
pub(crate) fn invert_2d(
    target: &Vector2<f64>,
    f: impl Fn(&Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>),
) -> (Vector2<f64>, Matrix2<f64>, usize) {
    invert_2d_from(target, target, f)
}

/// [`invert_2d`] from the start `start` instead of `target`.
pub(crate) fn invert_2d_from(
    start: &Vector2<f64>,
    target: &Vector2<f64>,
    f: impl Fn(&Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>),
) -> (Vector2<f64>, Matrix2<f64>, usize) {
    let mut x = *start;
    let (mut fx, mut jac) = f(&x);
    let mut residual = (fx - target).norm();
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS && residual > 0.0 {
        iterations += 1;
        let Some(step) = jac.lu().solve(&(target - fx)) else {
            break;
        };
        let mut scale = 1.0;
        let mut accepted = false;
        for _ in 0..40 {
            let trial = x + step * scale;
            let (tf, tj) = f(&trial);
            let tr = (tf - target).norm();
            if tr < residual && tj.determinant() > 0.0 {
                (x, fx, jac, residual) = (trial, tf, tj, tr);
                accepted = true;
                break;
            }
            scale *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    (x, jac, iterations)
}

/// Solve theta (1 + k1 theta^2 + ...) = theta_d on the monotonic branch from 0, keeping a
/// bracket [lo, hi] so a Newton step that leaves it (or lands where the slope is not positive)
/// is replaced by bisection.
fn solve_theta(c: &Coeffs, theta_d: f64) -> (f64, usize) {
    let (mut lo, mut hi) = (0.0, std::f64::consts::PI);
    let mut theta = theta_d.min(0.5 * (lo + hi));
    for it in 1..=MAX_ITERATIONS {
        let (p, _, slope) = polys(c, theta);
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
            .find(|c| c.model == LensModel::KB4)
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

    /// Decentering folds where det d(xd', yd')/d(xd, yd) <= 0: with p1 = 0.5, p2 = 0 on the
    /// -y axis, det = (1 + 2 p1 yd)(1 + 6 p1 yd) vanishes at yd = -1 / (6 p1) = -1/3
    /// (equidistant, k1 = 0: theta = 1/3 rad). Beyond it projection is refused.
    #[test]
    fn folding_decentering_is_outside_the_valid_region() {
        let cam = Camera::new(
            LensModel::KannalaBrandt {
                radial: 1,
                decentering: true,
            },
            vec![300.0, 300.0, 640.0, 480.0, 0.0, 0.5, 0.0],
            crate::test_models::FISHEYE,
        )
        .unwrap();
        let at = |t: f64| Vector3::new(0.0, -t.sin(), t.cos());
        assert!(cam.project(&at(1.0 / 3.0 - 1e-6)).is_ok());
        assert!(matches!(
            cam.project(&at(1.0 / 3.0 + 1e-6)),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        let ray = cam.unproject(&cam.project(&at(0.3)).unwrap()).unwrap();
        assert!((ray - at(0.3)).norm() < 1e-12);
    }

    #[test]
    fn radial_terms_outside_one_to_six_are_refused() {
        for radial in [0, 7] {
            let model = LensModel::KannalaBrandt {
                radial,
                decentering: false,
            };
            let params = vec![300.0; model.num_params()];
            assert!(Camera::new(model, params, crate::test_models::FISHEYE).is_err());
        }
    }
}
