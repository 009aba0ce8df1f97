//! Pinhole models (no distortion).
//!
//! With (x, y) = (X/Z, Y/Z) the normalised coordinates of a camera-frame point (x right, y down,
//! z forward) and pixels with (0, 0) at the centre of the top-left pixel:
//!
//! - `pinhole` / `pinhole-skew` (`fx fy cx cy [skew]`):  u = fx x + skew y + cx,  v = fy y + cy
//! - `pinhole-square` (`c cx cy`, square pixels):        u = c x + cx,            v = c y + cy
//!
//! The map is affine, so its inverse is closed-form:
//! y = (v - cy) / fy, x = (u - cx - skew y) / fx.

use nalgebra::{DMatrix, Matrix2, Vector2};

use crate::error::{CameraError, Result};
use crate::model::LensModel;
use crate::perspective::FromNormalized;

/// The intrinsic matrix entries of a pinhole model (skew = 0 and fx = fy = c where absent).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Intrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    skew: f64,
    square: bool,
    has_skew: bool,
}

#[inline(always)]
pub(crate) fn intrinsics(model: &LensModel, p: &[f64]) -> Result<Intrinsics> {
    let wrong = || CameraError::WrongParameterCount {
        model: model.name(),
        expected: model.num_params(),
        got: p.len(),
    };
    match (model, p) {
        (LensModel::PinholeSquare, &[c, cx, cy]) => Ok(Intrinsics {
            fx: c,
            fy: c,
            cx,
            cy,
            skew: 0.0,
            square: true,
            has_skew: false,
        }),
        (LensModel::Pinhole { skew: false }, &[fx, fy, cx, cy]) => Ok(Intrinsics {
            fx,
            fy,
            cx,
            cy,
            skew: 0.0,
            square: false,
            has_skew: false,
        }),
        (LensModel::Pinhole { skew: true }, &[fx, fy, cx, cy, skew]) => Ok(Intrinsics {
            fx,
            fy,
            cx,
            cy,
            skew,
            square: false,
            has_skew: true,
        }),
        _ => Err(wrong()),
    }
}

#[inline]
pub(crate) fn image_from_normalized(
    k: &Intrinsics,
    xy: &Vector2<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> FromNormalized {
    let px = Vector2::new(k.fx * xy.x + k.skew * xy.y + k.cx, k.fy * xy.y + k.cy);
    if let Some(j) = d_params {
        write_param_jacobian(k, xy, j);
    }
    FromNormalized {
        px,
        d_px_d_xy: Matrix2::new(k.fx, k.skew, 0.0, k.fy),
    }
}

fn write_param_jacobian(k: &Intrinsics, xy: &Vector2<f64>, j: &mut DMatrix<f64>) {
    if k.square {
        j[(0, 0)] = xy.x;
        j[(1, 0)] = xy.y;
        j[(0, 1)] = 1.0;
        j[(1, 2)] = 1.0;
        return;
    }
    j[(0, 0)] = xy.x;
    j[(1, 1)] = xy.y;
    j[(0, 2)] = 1.0;
    j[(1, 3)] = 1.0;
    if k.has_skew {
        j[(0, 4)] = xy.y;
    }
}

/// Exact inverse of the affine pinhole map.
pub(crate) fn normalized_from_image(k: &Intrinsics, px: &Vector2<f64>) -> Vector2<f64> {
    let y = (px.y - k.cy) / k.fy;
    let x = (px.x - k.cx - k.skew * y) / k.fx;
    Vector2::new(x, y)
}
