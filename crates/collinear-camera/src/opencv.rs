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

#[inline(always)]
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

/// The distorted point (x'', y'') and d (x'', y'') / d (x', y').
struct Distorted {
    xy: Vector2<f64>,
    d_xy: Matrix2<f64>,
}

/// The arithmetic of the distortion at (x', y'), unchecked: shared by [`distort`] and the
/// batch kernel so that both compute the same bits.
struct Terms {
    r2: f64,
    /// The rational denominator; the model is valid only where it is > 0.
    den: f64,
    xd: f64,
    yd: f64,
    /// d (x'', y'') / d (x', y'), row-major.
    d_xy: [f64; 4],
}

#[inline(always)]
fn distortion_terms(c: &Coeffs, x: f64, y: f64) -> Terms {
    let r2 = x * x + y * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let [k1, k2, k3, k4, k5, k6] = c.k;
    let [p1, p2] = c.p;
    let [s1, s2, s3, s4] = c.s;
    let num = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
    let den = 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
    let d_num = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4;
    let d_den = k4 + 2.0 * k5 * r2 + 3.0 * k6 * r4;
    let d_radial_num = d_num * den - num * d_den;
    // d radial / d r2
    let (radial, d_radial) = if k4 == 0.0 && k5 == 0.0 && k6 == 0.0 {
        // Without the rational term den is exactly 1 (or NaN, when r6 overflows, which the
        // den > 0 check rejects), and a division by 1 is exact: skipping the two divisions
        // changes no bit of a valid result, and they are most of the cost of a projection.
        (num, d_radial_num)
    } else {
        (num / den, d_radial_num / (den * den))
    };
    let prism_x = s1 + 2.0 * s2 * r2; // d (s1 r2 + s2 r4) / d r2
    let prism_y = s3 + 2.0 * s4 * r2;

    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4;
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4;

    let d_xy = [
        radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x + 2.0 * x * prism_x,
        2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y + 2.0 * y * prism_x,
        2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y + 2.0 * x * prism_y,
        radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x + 2.0 * y * prism_y,
    ];
    Terms {
        r2,
        den,
        xd,
        yd,
        d_xy,
    }
}

#[inline]
fn distort(c: &Coeffs, xy: &Vector2<f64>) -> Result<Distorted> {
    let t = distortion_terms(c, xy.x, xy.y);
    if !(t.den > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "rational distortion denominator 1 + k4 r2 + k5 r4 + k6 r6 = {} <= 0 at r2 = {}",
                t.den, t.r2
            ),
        });
    }
    let [a, b, c, d] = t.d_xy;
    Ok(Distorted {
        xy: Vector2::new(t.xd, t.yd),
        d_xy: Matrix2::new(a, b, c, d),
    })
}

/// d (x'', y'') / d (k1..k6, p1, p2, s1..s4), columns in that order: only the parameter
/// Jacobian needs it, so projection alone skips it. Same expressions as [`distort`].
fn distortion_coeff_jacobian(c: &Coeffs, xy: &Vector2<f64>) -> nalgebra::SMatrix<f64, 2, 12> {
    let (x, y) = (xy.x, xy.y);
    let r2 = x * x + y * y;
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let [k1, k2, k3, k4, k5, k6] = c.k;
    let num = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
    let den = 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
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
    d_coeffs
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

/// The tilted point (x''', y''') with d / d (x'', y''), and what d / d (tau_x, tau_y) needs.
struct Tilted {
    xy: Vector2<f64>,
    d_xy: Matrix2<f64>,
    /// d (a/w, b/w) / d (a, b, w) (zero without tilt).
    d_dehom: Matrix2x3<f64>,
    /// The homogeneous point (x'', y'', 1) the tilt matrix multiplies.
    h: Vector3<f64>,
}

#[inline]
fn tilt(t: &Matrix3<f64>, xy: &Vector2<f64>) -> Result<Tilted> {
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
    Ok(Tilted {
        xy: Vector2::new(q.x / q.z, q.y / q.z),
        d_xy,
        d_dehom,
        h,
    })
}

/// The coefficients of one camera unpacked once: the parameter vector's layout and the tilt
/// matrix (its sines and cosines are the costliest part of a tilted projection; its
/// derivatives, needed only for the parameter Jacobian, are recomputed there so that this
/// stays small to build on every `Camera::project`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Prepared {
    c: Coeffs,
    layout: OpenCvLayout,
    /// `tilt_matrix(tau_x, tau_y).0`, `None` without the tilt group.
    tilt: Option<Matrix3<f64>>,
}

#[inline(always)]
pub(crate) fn prepare(terms: &OpenCvTerms, params: &[f64]) -> Result<Prepared> {
    let (c, layout) = coeffs(terms, params)?;
    let tilt = terms.tilt.then(|| tilt_matrix(c.tau[0], c.tau[1]).0);
    Ok(Prepared { c, layout, tilt })
}

#[inline]
pub(crate) fn image_from_normalized(
    prepared: &Prepared,
    xy: &Vector2<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<FromNormalized> {
    let Prepared { c, layout, tilt: t } = prepared;
    let d = distort(c, xy)?;
    let tilted = match t {
        Some(t) => tilt(t, &d.xy)?,
        None => Tilted {
            xy: d.xy,
            d_xy: Matrix2::identity(),
            d_dehom: Matrix2x3::zeros(),
            h: Vector3::zeros(),
        },
    };
    let f = Matrix2::new(c.fx, 0.0, 0.0, c.fy);
    let px = Vector2::new(c.fx * tilted.xy.x + c.cx, c.fy * tilted.xy.y + c.cy);
    let d_px_d_dist = f * tilted.d_xy; // d px / d (x'', y'')
    if let Some(j) = d_params {
        let d_coeffs = d_px_d_dist * distortion_coeff_jacobian(c, xy);
        write_param_jacobian(c, layout, &tilted, &d_coeffs, &f, j);
    }
    Ok(FromNormalized {
        px,
        d_px_d_xy: d_px_d_dist * d.d_xy,
    })
}

fn write_param_jacobian(
    c: &Coeffs,
    layout: &OpenCvLayout,
    tilted: &Tilted,
    d_coeffs: &nalgebra::SMatrix<f64, 2, 12>,
    f: &Matrix2<f64>,
    j: &mut DMatrix<f64>,
) {
    j[(0, 0)] = tilted.xy.x;
    j[(1, 1)] = tilted.xy.y;
    j[(0, 2)] = 1.0;
    j[(1, 3)] = 1.0;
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
        let (_, dt_x, dt_y) = tilt_matrix(c.tau[0], c.tau[1]);
        let d_tau_x = tilted.d_dehom * (dt_x * tilted.h);
        let d_tau_y = tilted.d_dehom * (dt_y * tilted.h);
        let d_tau = f * Matrix2::from_columns(&[d_tau_x, d_tau_y]);
        for i in 0..2 {
            j[(0, s + i)] = d_tau[(0, i)];
            j[(1, s + i)] = d_tau[(1, i)];
        }
    }
}

/// Distortion-free guess: undo fx fy cx cy and the tilt, ignore the distortion.
pub(crate) fn initial_normalized(prepared: &Prepared, px: &Vector2<f64>) -> Vector2<f64> {
    let c = &prepared.c;
    let xt = Vector2::new((px.x - c.cx) / c.fx, (px.y - c.cy) / c.fy);
    let Some(t) = &prepared.tilt else {
        return xt;
    };
    let h = t
        .try_inverse()
        .map(|ti| ti * Vector3::new(xt.x, xt.y, 1.0))
        .filter(|h| h.z != 0.0);
    h.map_or(xt, |h| Vector2::new(h.x / h.z, h.y / h.z))
}

/// Points per step of the batch kernel: enough independent points for the compiler to fill
/// SIMD registers (4 f64 with AVX2) across them, few enough to stay in registers.
const LANES: usize = 8;

/// Largest magnitude for which the kernel's cheap test proves d px / d point finite: with
/// z >= 1 / BIG and |x/z|, |y/z|, |d px / d (x', y')| <= BIG every term of the product is at
/// most BIG^3 = 1e300 and every two-term sum below f64::MAX.
const BIG: f64 = 1e100;

/// What the kernel knows about one point.
#[derive(Clone, Copy, PartialEq)]
enum Lane {
    /// A check of the generic path fails: `Camera::project` errs.
    Invalid,
    /// Every check passes: the pixel is `Camera::project`'s.
    Valid,
    /// Only the finiteness of d px / d point is unproven (magnitudes beyond [`BIG`]): ask the
    /// generic path.
    Unsure,
}

/// `Camera::project` of the points `point(0)`, ..., `point(n - 1)` of an untilted OpenCV
/// camera, each result handed to `sink(i, pixel)` in order of `i` (`None` where
/// `Camera::project` errs); `fallback` is the generic projection, used for the points the
/// cheap tests cannot decide and for a last partial group. `false` (nothing called) for a
/// tilted camera. The points are generated and the pixels consumed inside the kernel, so
/// a caller that computes its points (the rays of a pixel grid) needs no buffer of them.
///
/// Bit-identical by construction: the pixel is computed by the same [`distortion_terms`] and
/// the same expressions as [`image_from_normalized`]; each check of the generic path
/// (finite input, z > 0, den > 0, finite pixel, finite det d px / d (x', y') > 0 with
/// nalgebra's operand order, finite d px / d point) is evaluated as a flag instead of a
/// branch, so the compiler can vectorise across points.
pub(crate) fn project_each<P, S>(
    prepared: &Prepared,
    n: usize,
    point: P,
    sink: S,
    fallback: &dyn Fn(&Vector3<f64>) -> Option<Vector2<f64>>,
) -> bool
where
    P: Fn(usize) -> Vector3<f64>,
    S: FnMut(usize, Option<Vector2<f64>>),
{
    if prepared.tilt.is_some() {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of a
        // `target_feature(enable = "avx2")` function. AVX2 without FMA changes no result:
        // the compiler never contracts a * b + c into a fused operation.
        unsafe { project_each_avx2(&prepared.c, n, point, sink, fallback) };
        return true;
    }
    project_each_lanes(&prepared.c, n, point, sink, fallback);
    true
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn project_each_avx2<P, S>(
    c: &Coeffs,
    n: usize,
    point: P,
    sink: S,
    fallback: &dyn Fn(&Vector3<f64>) -> Option<Vector2<f64>>,
) where
    P: Fn(usize) -> Vector3<f64>,
    S: FnMut(usize, Option<Vector2<f64>>),
{
    project_each_lanes(c, n, point, sink, fallback);
}

#[inline(always)]
fn project_each_lanes<P, S>(
    c: &Coeffs,
    n: usize,
    point: P,
    mut sink: S,
    fallback: &dyn Fn(&Vector3<f64>) -> Option<Vector2<f64>>,
) where
    P: Fn(usize) -> Vector3<f64>,
    S: FnMut(usize, Option<Vector2<f64>>),
{
    let full = n - n % LANES;
    for start in (0..full).step_by(LANES) {
        // Coordinates in separate arrays (not an array of points): the kernel then loads
        // them as vectors instead of shuffling them out of the points.
        let (mut xs, mut ys, mut zs) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
        for l in 0..LANES {
            let p = point(start + l);
            (xs[l], ys[l], zs[l]) = (p.x, p.y, p.z);
        }
        // Invalid lanes get a NaN pixel (a valid pixel is finite, so nothing is lost) and the
        // rare undecided ones set one flag: no per-lane state to branch on in the common case.
        let (mut us, mut vs) = ([f64::NAN; LANES], [f64::NAN; LANES]);
        let mut unsure = false;
        // A loop of its own, free of the generation and the sink, vectorises across lanes.
        for l in 0..LANES {
            let (p, checks, small) = project_lane_flags(c, xs[l], ys[l], zs[l]);
            let valid = checks & small;
            us[l] = if valid { p[0] } else { f64::NAN };
            vs[l] = if valid { p[1] } else { f64::NAN };
            unsure |= checks & !small;
        }
        if unsure {
            for l in 0..LANES {
                let result = match project_lane(c, xs[l], ys[l], zs[l]) {
                    (p, Lane::Valid) => Some(Vector2::new(p[0], p[1])),
                    (_, Lane::Invalid) => None,
                    (_, Lane::Unsure) => fallback(&Vector3::new(xs[l], ys[l], zs[l])),
                };
                sink(start + l, result);
            }
        } else {
            for l in 0..LANES {
                let (u, v) = (us[l], vs[l]);
                sink(start + l, u.is_finite().then(|| Vector2::new(u, v)));
            }
        }
    }
    for i in full..n {
        sink(i, fallback(&point(i)));
    }
}

/// [`project_each`] over a slice of points into a slice of results of the same length.
#[cfg(test)]
fn project_batch_lanes(
    c: &Coeffs,
    points: &[Vector3<f64>],
    out: &mut [Option<Vector2<f64>>],
    fallback: &dyn Fn(&Vector3<f64>) -> Option<Vector2<f64>>,
) {
    project_each_lanes(
        c,
        points.len(),
        |i| points[i],
        |i, px| out[i] = px,
        fallback,
    );
}

/// One point of the kernel: the expressions of `project_perspective`, [`image_from_normalized`]
/// (untilted: d px / d (x'', y'') = diag(fx, fy) exactly) and `check_one_to_one`. Returns
/// the pixel, whether every check of the generic path passes, and whether the magnitudes
/// are small enough for the checks to be conclusive (see [`Lane`]).
#[inline(always)]
fn project_lane_flags(c: &Coeffs, x: f64, y: f64, z: f64) -> ([f64; 2], bool, bool) {
    // x and y need no test of their own: with z finite, a non-finite x (y) makes x' (y')
    // non-finite, hence r2, the radial factor and x'' (y'') (every product with an infinity
    // is infinite or NaN, every sum with one too), hence u (v), since fx, fy are finite
    // and positive: `u.is_finite()` rejects it as the generic path's input check does.
    let finite_in = z.is_finite();
    let (xp, yp) = (x / z, y / z);
    let t = distortion_terms(c, xp, yp);
    let u = c.fx * t.xd + c.cx;
    let v = c.fy * t.yd + c.cy;
    // diag(fx, fy) * d_xy as nalgebra multiplies it (the zero products are kept: they turn an
    // infinite entry into NaN exactly as the generic path does).
    let [a, b, cc, d] = t.d_xy;
    let m00 = c.fx * a + 0.0 * cc;
    let m01 = c.fx * b + 0.0 * d;
    let m10 = 0.0 * a + c.fy * cc;
    let m11 = 0.0 * b + c.fy * d;
    let det = m00 * m11 - m10 * m01;
    let checks = finite_in
        & (z > 0.0)
        & (t.den > 0.0)
        & u.is_finite()
        & v.is_finite()
        & det.is_finite()
        & (det > 0.0);
    let small = (z >= 1.0 / BIG)
        & (xp.abs() <= BIG)
        & (yp.abs() <= BIG)
        & (m00.abs() <= BIG)
        & (m01.abs() <= BIG)
        & (m10.abs() <= BIG)
        & (m11.abs() <= BIG);
    ([u, v], checks, small)
}

/// [`project_lane_flags`] with the two flags as one [`Lane`].
#[inline(always)]
fn project_lane(c: &Coeffs, x: f64, y: f64, z: f64) -> ([f64; 2], Lane) {
    let (px, checks, small) = project_lane_flags(c, x, y, z);
    let lane = match (checks, small) {
        (false, _) => Lane::Invalid,
        (true, true) => Lane::Valid,
        (true, false) => Lane::Unsure,
    };
    (px, lane)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::representative_cameras;
    use crate::Camera;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// Both builds of the kernel (the dispatched one, AVX2 on this CPU, and the baseline
    /// one) against `Camera::project`, bit for bit, over points the cheap tests decide
    /// (valid, behind, folded, non-finite) and points they leave to the fallback (z below
    /// 1e-100, normalised coordinates beyond 1e100); 8k + 6 points, not a multiple of the
    /// lane width, so the partial last group is covered too.
    #[test]
    fn batch_kernel_is_bit_identical_to_project() {
        let mut rng = StdRng::seed_from_u64(21);
        let untilted: Vec<Camera> = representative_cameras()
            .into_iter()
            .filter(|c| matches!(c.model, LensModel::OpenCv(t) if !t.tilt))
            .collect();
        assert_eq!(untilted.len(), 4);
        for cam in untilted {
            let LensModel::OpenCv(terms) = cam.model else {
                unreachable!()
            };
            let prepared = prepare(&terms, &cam.params).unwrap();
            let mut points: Vec<Vector3<f64>> = (0..8000)
                .map(|_| {
                    let d = rng.random_range(0.1..10.0);
                    Vector3::new(
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-1.5..1.5),
                        rng.random_range(-0.2..1.0),
                    ) * d
                })
                .collect();
            // First, so that the undecided ones fall in a full group of the kernel (its
            // fallback branch) rather than in the partial last one.
            points.splice(
                0..0,
                [
                    Vector3::new(1e-300, 0.0, 1e-310),
                    Vector3::new(1e-120, -1e-121, 1e-110),
                    Vector3::new(f64::NAN, 0.0, 1.0),
                    Vector3::new(f64::INFINITY, 0.0, 1.0),
                    Vector3::new(0.1, f64::NEG_INFINITY, 1.0),
                    Vector3::new(0.1, 0.2, f64::INFINITY),
                ],
            );
            let generic = |p: &Vector3<f64>| cam.project(p).ok();
            let mut dispatched = vec![None; points.len()];
            assert!(project_each(
                &prepared,
                points.len(),
                |i| points[i],
                |i, px| dispatched[i] = px,
                &generic
            ));
            let mut baseline = vec![None; points.len()];
            project_batch_lanes(&prepared.c, &points, &mut baseline, &generic);
            let key = |v: &Option<Vector2<f64>>| v.map(|v| [v.x.to_bits(), v.y.to_bits()]);
            let mut valid = 0;
            for (i, p) in points.iter().enumerate() {
                let want = key(&generic(p));
                assert_eq!(key(&dispatched[i]), want, "{} {p:?}", cam.model);
                assert_eq!(key(&baseline[i]), want, "{} {p:?}", cam.model);
                valid += usize::from(want.is_some());
            }
            assert!(valid > 2000 && valid < 7000, "{}: {valid} valid", cam.model);
            // The tiny points are valid (their x/z, y/z are ordinary) but reach the
            // fallback.
            let tiny = &points[0..2];
            for p in tiny {
                let (_, lane) = project_lane(&prepared.c, p.x, p.y, p.z);
                assert!(lane == Lane::Unsure, "{p:?}");
            }
        }
    }
}
