//! OpenCV's lens model (`cv::projectPoints`), with all optional groups.
//!
//! Parameters `fx fy cx cy k1 k2 p1 p2 [k3] [k4 k5 k6] [s1 s2 s3 s4] [tau_x tau_y]`; absent
//! groups are zero. With x' = X/Z, y' = Y/Z (camera frame x right, y down, z forward, Z > 0):
//!
//! ```text
//! r2 = x'^2 + y'^2
//! radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
//! x'' = x' radial + 2 p1 x' y' + p2 (r2 + 2 x'^2) + s1 r2 + s2 r2^2
//! y'' = y' radial + p1 (r2 + 2 y'^2) + 2 p2 x' y' + s3 r2 + s4 r2^2
//! (a, b, w) = T(tau_x, tau_y) (x'', y'', 1),   x''' = a / w,  y''' = b / w
//! u = fx x''' + cx,   v = fy y''' + cy       (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! The tilt matrix is OpenCV's `computeTiltProjectionMatrix`, a projective map of the sensor
//! plane tilted by R = Ry(tau_y) Rx(tau_x), with (rows)
//! `Rx = [1 0 0; 0 cx sx; 0 -sx cx]`, `Ry = [cy 0 -sy; 0 1 0; sy 0 cy]` (c., s. = cos, sin of
//! tau_.) and `T = [R22 0 -R02; 0 R22 -R12; 0 0 1] R`. Without tilt T = I.
//!
//! The denominator of the rational term must stay positive (its zero is a pole) and w must be
//! positive (otherwise the point is behind the tilted sensor); both are errors. All Jacobians,
//! including d / d tau, are analytic.

use nalgebra::{DMatrix, Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};

use crate::error::{CameraError, Result};
use crate::model::{LensModel, OpenCvLayout, OpenCvTerms};
use crate::perspective::FromNormalized;

/// All 18 OpenCV coefficients, absent ones zero.
#[derive(Clone, Copy, Debug, Default)]
struct Coeffs {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    k: [f64; 6],
    p: [f64; 2],
    s: [f64; 4],
    tau: [f64; 2],
}

fn coeffs(terms: &OpenCvTerms, params: &[f64]) -> Result<(Coeffs, OpenCvLayout)> {
    let model = LensModel::OpenCv(*terms);
    if params.len() != model.num_params() {
        return Err(CameraError::WrongParameterCount {
            model: model.name(),
            expected: model.num_params(),
            got: params.len(),
        });
    }
    let l = OpenCvLayout::new(terms);
    let at = |i: usize| params.get(i).copied().unwrap_or(0.0);
    let group = |start: Option<usize>, out: &mut [f64]| {
        if let Some(s) = start {
            for (i, o) in out.iter_mut().enumerate() {
                *o = at(s + i);
            }
        }
    };
    let mut c = Coeffs {
        fx: at(0),
        fy: at(1),
        cx: at(2),
        cy: at(3),
        k: [at(4), at(5), 0.0, 0.0, 0.0, 0.0],
        p: [at(6), at(7)],
        ..Coeffs::default()
    };
    group(l.k3, &mut c.k[2..3]);
    group(l.rational, &mut c.k[3..6]);
    group(l.thin_prism, &mut c.s);
    group(l.tilt, &mut c.tau);
    Ok((c, l))
}

/// The distorted point (x'', y'') and its Jacobians.
struct Distorted {
    xy: Vector2<f64>,
    d_xy: Matrix2<f64>,
    /// d (x'', y'') / d (k1..k6, p1, p2, s1..s4), columns in that order.
    d_coeffs: nalgebra::SMatrix<f64, 2, 12>,
}

fn distort(c: &Coeffs, xy: &Vector2<f64>) -> Result<Distorted> {
    let (x, y) = (xy.x, xy.y);
    let r2 = x * x + y * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let [k1, k2, k3, k4, k5, k6] = c.k;
    let [p1, p2] = c.p;
    let [s1, s2, s3, s4] = c.s;
    let num = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
    let den = 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
    if !(den > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "rational distortion denominator 1 + k4 r2 + k5 r4 + k6 r6 = {den} <= 0 at r2 = {r2}"
            ),
        });
    }
    let radial = num / den;
    let d_num = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4;
    let d_den = k4 + 2.0 * k5 * r2 + 3.0 * k6 * r4;
    let d_radial = (d_num * den - num * d_den) / (den * den); // d radial / d r2
    let prism_x = s1 + 2.0 * s2 * r2; // d (s1 r2 + s2 r4) / d r2
    let prism_y = s3 + 2.0 * s4 * r2;

    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4;
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4;

    let d_xy = Matrix2::new(
        radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x + 2.0 * x * prism_x,
        2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y + 2.0 * y * prism_x,
        2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y + 2.0 * x * prism_y,
        radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x + 2.0 * y * prism_y,
    );

    let mut d_coeffs = nalgebra::SMatrix::<f64, 2, 12>::zeros();
    let powers = [r2, r4, r6];
    for (i, rp) in powers.iter().enumerate() {
        // numerator terms k1..k3 and denominator terms k4..k6
        d_coeffs[(0, i)] = x * rp / den;
        d_coeffs[(1, i)] = y * rp / den;
        d_coeffs[(0, 3 + i)] = -x * num * rp / (den * den);
        d_coeffs[(1, 3 + i)] = -y * num * rp / (den * den);
    }
    d_coeffs[(0, 6)] = 2.0 * x * y;
    d_coeffs[(1, 6)] = r2 + 2.0 * y * y;
    d_coeffs[(0, 7)] = r2 + 2.0 * x * x;
    d_coeffs[(1, 7)] = 2.0 * x * y;
    d_coeffs[(0, 8)] = r2;
    d_coeffs[(0, 9)] = r4;
    d_coeffs[(1, 10)] = r2;
    d_coeffs[(1, 11)] = r4;
    Ok(Distorted {
        xy: Vector2::new(xd, yd),
        d_xy,
        d_coeffs,
    })
}

/// OpenCV's tilt matrix T(tau_x, tau_y) and its derivatives d T / d tau_x, d T / d tau_y.
pub(crate) fn tilt_matrix(tau_x: f64, tau_y: f64) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (sx, cx) = tau_x.sin_cos();
    let (sy, cy) = tau_y.sin_cos();
    let rot_x = Matrix3::new(1.0, 0.0, 0.0, 0.0, cx, sx, 0.0, -sx, cx);
    let rot_y = Matrix3::new(cy, 0.0, -sy, 0.0, 1.0, 0.0, sy, 0.0, cy);
    let d_rot_x = Matrix3::new(0.0, 0.0, 0.0, 0.0, -sx, cx, 0.0, -cx, -sx);
    let d_rot_y = Matrix3::new(-sy, 0.0, -cy, 0.0, 0.0, 0.0, cy, 0.0, -sy);
    let r = rot_y * rot_x;
    let proj_z = |r: &Matrix3<f64>, one: f64| {
        Matrix3::new(
            r[(2, 2)],
            0.0,
            -r[(0, 2)],
            0.0,
            r[(2, 2)],
            -r[(1, 2)],
            0.0,
            0.0,
            one,
        )
    };
    let t = proj_z(&r, 1.0) * r;
    // product rule on T = P(R) R, with P linear in R (its constant 1 differentiates to 0)
    let dt = |dr: Matrix3<f64>| proj_z(&r, 1.0) * dr + proj_z(&dr, 0.0) * r;
    (t, dt(rot_y * d_rot_x), dt(d_rot_y * rot_x))
}

/// The tilted point (x''', y''') with d / d (x'', y'') and d / d (tau_x, tau_y).
struct Tilted {
    xy: Vector2<f64>,
    d_xy: Matrix2<f64>,
    d_tau: Matrix2<f64>,
}

fn tilt(tau: &[f64; 2], xy: &Vector2<f64>) -> Result<Tilted> {
    let (t, dt_x, dt_y) = tilt_matrix(tau[0], tau[1]);
    let h = Vector3::new(xy.x, xy.y, 1.0);
    let q = t * h;
    if !(q.z > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!("point is behind the tilted sensor plane (w = {})", q.z),
        });
    }
    // d (a/w, b/w) / d (a, b, w)
    let d_dehom = Matrix2x3::new(
        1.0 / q.z,
        0.0,
        -q.x / (q.z * q.z),
        0.0,
        1.0 / q.z,
        -q.y / (q.z * q.z),
    );
    let d_xy = d_dehom * t.fixed_view::<3, 2>(0, 0);
    let d_tau_x = d_dehom * (dt_x * h);
    let d_tau_y = d_dehom * (dt_y * h);
    Ok(Tilted {
        xy: Vector2::new(q.x / q.z, q.y / q.z),
        d_xy,
        d_tau: Matrix2::from_columns(&[d_tau_x, d_tau_y]),
    })
}

pub(crate) fn image_from_normalized(
    terms: &OpenCvTerms,
    params: &[f64],
    xy: &Vector2<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<FromNormalized> {
    let (c, layout) = coeffs(terms, params)?;
    let d = distort(&c, xy)?;
    let tilted = if terms.tilt {
        tilt(&c.tau, &d.xy)?
    } else {
        Tilted {
            xy: d.xy,
            d_xy: Matrix2::identity(),
            d_tau: Matrix2::zeros(),
        }
    };
    let f = Matrix2::new(c.fx, 0.0, 0.0, c.fy);
    let px = Vector2::new(c.fx * tilted.xy.x + c.cx, c.fy * tilted.xy.y + c.cy);
    let d_px_d_dist = f * tilted.d_xy; // d px / d (x'', y'')
    if let Some(j) = d_params {
        write_param_jacobian(&layout, &tilted, &d_px_d_dist, &d, &f, j);
    }
    Ok(FromNormalized {
        px,
        d_px_d_xy: d_px_d_dist * d.d_xy,
    })
}

fn write_param_jacobian(
    layout: &OpenCvLayout,
    tilted: &Tilted,
    d_px_d_dist: &Matrix2<f64>,
    d: &Distorted,
    f: &Matrix2<f64>,
    j: &mut DMatrix<f64>,
) {
    j[(0, 0)] = tilted.xy.x;
    j[(1, 1)] = tilted.xy.y;
    j[(0, 2)] = 1.0;
    j[(1, 3)] = 1.0;
    let d_coeffs = d_px_d_dist * d.d_coeffs;
    let mut put = |param: usize, coeff: usize| {
        j[(0, param)] = d_coeffs[(0, coeff)];
        j[(1, param)] = d_coeffs[(1, coeff)];
    };
    // columns of d_coeffs: k1..k6 = 0..5, p1 p2 = 6 7, s1..s4 = 8..11
    put(4, 0);
    put(5, 1);
    put(6, 6);
    put(7, 7);
    if let Some(s) = layout.k3 {
        put(s, 2);
    }
    if let Some(s) = layout.rational {
        (0..3).for_each(|i| put(s + i, 3 + i));
    }
    if let Some(s) = layout.thin_prism {
        (0..4).for_each(|i| put(s + i, 8 + i));
    }
    if let Some(s) = layout.tilt {
        let d_tau = f * tilted.d_tau;
        for i in 0..2 {
            j[(0, s + i)] = d_tau[(0, i)];
            j[(1, s + i)] = d_tau[(1, i)];
        }
    }
}

/// Distortion-free guess: undo fx fy cx cy and the tilt, ignore the distortion.
pub(crate) fn initial_normalized(
    terms: &OpenCvTerms,
    params: &[f64],
    px: &Vector2<f64>,
) -> Result<Vector2<f64>> {
    let (c, _) = coeffs(terms, params)?;
    let xt = Vector2::new((px.x - c.cx) / c.fx, (px.y - c.cy) / c.fy);
    if !terms.tilt {
        return Ok(xt);
    }
    let (t, _, _) = tilt_matrix(c.tau[0], c.tau[1]);
    let h = t
        .try_inverse()
        .map(|ti| ti * Vector3::new(xt.x, xt.y, 1.0))
        .filter(|h| h.z != 0.0);
    Ok(h.map_or(xt, |h| Vector2::new(h.x / h.z, h.y / h.z)))
}
