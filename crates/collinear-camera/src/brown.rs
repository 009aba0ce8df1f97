//! Brown-Conrady model in the projection (distorting) direction, on normalised coordinates.
//!
//! Parameters `c cx cy K1..K{n} [P1 P2] [B1 B2]`, n = `radial` in 0..=7, c in pixels.
//! With (x, y) = (X/Z, Y/Z) of a camera-frame point (x right, y DOWN, z forward, Z > 0):
//!
//! ```text
//! r2 = x^2 + y^2
//! dr = K1 r2 + K2 r2^2 + ... + Kn r2^n
//! dx = P1 (r2 + 2 x^2) + 2 P2 x y          (photogrammetric decentering convention)
//! dy = 2 P1 x y + P2 (r2 + 2 y^2)
//! xd = x (1 + dr) + dx,   yd = y (1 + dr) + dy
//! u = cx + c (1 + B1) xd + c B2 yd,   v = cy + c yd     (pixels, (0,0) = centre of top-left pixel)
//! ```
//!
//! Decentering naming: Brown's P1 multiplies (r2 + 2x^2) in the x equation, which is OpenCV's
//! p2, and Brown's P2 is OpenCV's p1 (P1 = p2, P2 = p1). With B2 = 0 and n <= 3 the model is
//! exactly OpenCV5 with fx = c (1 + B1), fy = c, k1..k3 = K1..K3, p1 = P2, p2 = P1
//! (see [`crate::convert`]).
//!
//! The coefficients act on normalised coordinates and v grows downwards, so the values are not
//! those of a photogrammetric y-up millimetre formulation; [`crate::photogrammetric`] converts.

use nalgebra::{DMatrix, Matrix2, Vector2};

use crate::error::{CameraError, Result};
use crate::model::{BrownLayout, LensModel};
use crate::perspective::FromNormalized;

/// Brown coefficients, absent ones zero.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Coeffs {
    pub c: f64,
    pub cx: f64,
    pub cy: f64,
    pub k: [f64; 7],
    pub p: [f64; 2],
    pub b: [f64; 2],
}

#[inline]
pub(crate) fn coeffs(
    radial: u8,
    decentering: bool,
    affinity: bool,
    params: &[f64],
) -> Result<(Coeffs, BrownLayout)> {
    let model = LensModel::Brown {
        radial,
        decentering,
        affinity,
    };
    if params.len() != model.num_params() || radial > crate::model::BROWN_MAX_RADIAL {
        return Err(CameraError::WrongParameterCount {
            model: model.name(),
            expected: model.num_params(),
            got: params.len(),
        });
    }
    let l = BrownLayout::new(radial, decentering, affinity);
    let at = |i: usize| params.get(i).copied().unwrap_or(0.0);
    let mut c = Coeffs {
        c: at(0),
        cx: at(1),
        cy: at(2),
        ..Coeffs::default()
    };
    for (i, k) in c.k.iter_mut().enumerate().take(l.radial) {
        *k = at(BrownLayout::RADIAL_START + i);
    }
    if let Some(s) = l.decentering {
        c.p = [at(s), at(s + 1)];
    }
    if let Some(s) = l.affinity {
        c.b = [at(s), at(s + 1)];
    }
    Ok((c, l))
}

/// The coefficients of one camera unpacked once.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Prepared {
    c: Coeffs,
    layout: BrownLayout,
}

#[inline(always)]
pub(crate) fn prepare(
    radial: u8,
    decentering: bool,
    affinity: bool,
    params: &[f64],
) -> Result<Prepared> {
    let (c, layout) = coeffs(radial, decentering, affinity, params)?;
    Ok(Prepared { c, layout })
}

#[inline]
pub(crate) fn image_from_normalized(
    prepared: &Prepared,
    xy: &Vector2<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> FromNormalized {
    let Prepared { c, layout } = prepared;
    let (x, y) = (xy.x, xy.y);
    let r2 = x * x + y * y;
    // dr = r2 q(r2) with q(t) = K1 + K2 t + ... + Kn t^(n-1)
    let (mut q, mut dq) = (0.0, 0.0);
    for &k in c.k.iter().take(layout.radial).rev() {
        dq = dq * r2 + q;
        q = q * r2 + k;
    }
    let dr = r2 * q;
    let d_dr = q + r2 * dq;
    let [p1, p2] = c.p;
    let xd = x * (1.0 + dr) + p1 * (r2 + 2.0 * x * x) + 2.0 * p2 * x * y;
    let yd = y * (1.0 + dr) + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * y * y);
    let d_dist = Matrix2::new(
        1.0 + dr + 2.0 * x * x * d_dr + 6.0 * p1 * x + 2.0 * p2 * y,
        2.0 * x * y * d_dr + 2.0 * p1 * y + 2.0 * p2 * x,
        2.0 * x * y * d_dr + 2.0 * p1 * y + 2.0 * p2 * x,
        1.0 + dr + 2.0 * y * y * d_dr + 2.0 * p1 * x + 6.0 * p2 * y,
    );
    let [b1, b2] = c.b;
    let lin = Matrix2::new(c.c * (1.0 + b1), c.c * b2, 0.0, c.c);
    let px = Vector2::new(c.cx + lin[(0, 0)] * xd + lin[(0, 1)] * yd, c.cy + c.c * yd);
    if let Some(j) = d_params {
        let dist = Vector2::new(xd, yd);
        write_param_jacobian(c, layout, xy, r2, &dist, &lin, j);
    }
    FromNormalized {
        px,
        d_px_d_xy: lin * d_dist,
    }
}

fn write_param_jacobian(
    c: &Coeffs,
    layout: &BrownLayout,
    xy: &Vector2<f64>,
    r2: f64,
    dist: &Vector2<f64>,
    lin: &Matrix2<f64>,
    j: &mut DMatrix<f64>,
) {
    let [b1, b2] = c.b;
    j[(0, 0)] = (1.0 + b1) * dist.x + b2 * dist.y;
    j[(1, 0)] = dist.y;
    j[(0, 1)] = 1.0;
    j[(1, 2)] = 1.0;
    let mut put = |col: usize, d: Vector2<f64>| {
        let v = lin * d;
        j[(0, col)] = v.x;
        j[(1, col)] = v.y;
    };
    let mut rp = r2;
    for i in 0..layout.radial {
        put(BrownLayout::RADIAL_START + i, xy * rp);
        rp *= r2;
    }
    let (x, y) = (xy.x, xy.y);
    if let Some(s) = layout.decentering {
        put(s, Vector2::new(r2 + 2.0 * x * x, 2.0 * x * y));
        put(s + 1, Vector2::new(2.0 * x * y, r2 + 2.0 * y * y));
    }
    if let Some(s) = layout.affinity {
        j[(0, s)] = c.c * dist.x;
        j[(0, s + 1)] = c.c * dist.y;
    }
}

/// Distortion-free guess: undo c, B1, B2 and the principal point.
pub(crate) fn initial_normalized(prepared: &Prepared, px: &Vector2<f64>) -> Vector2<f64> {
    let c = &prepared.c;
    let yd = (px.y - c.cy) / c.c;
    let xd = (px.x - c.cx - c.c * c.b[1] * yd) / (c.c * (1.0 + c.b[0]));
    Vector2::new(xd, yd)
}
