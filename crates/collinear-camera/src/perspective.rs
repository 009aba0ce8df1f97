//! Shared machinery of the perspective models (pinhole, OpenCV, Brown).
//!
//! A perspective model first forms normalised image coordinates (x, y) = (X/Z, Y/Z) of a
//! camera-frame point (X right, Y down, Z forward, Z > 0), then maps (x, y) to a pixel
//! ((0, 0) = centre of the top-left pixel) with a model-specific function `f(x, y; params)`.
//! This module holds the dispatch to that function and its iterative inverse.
//!
//! Inverse: Newton's method on (x, y) with the analytic 2x2 Jacobian d px / d (x, y), started
//! from the distortion-free guess, with step halving whenever a step would increase the pixel
//! residual (so each accepted step is a descent step). It stops at the rounding floor of the
//! pixel residual; the caller decides whether the residual is small enough.

use nalgebra::{DMatrix, Matrix2, Vector2};

use crate::error::{CameraError, Result};
use crate::model::LensModel;
use crate::{brown, opencv, pinhole};

/// A pixel and its derivative with respect to the normalised coordinates.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FromNormalized {
    pub px: Vector2<f64>,
    pub d_px_d_xy: Matrix2<f64>,
}

/// Pixel from normalised coordinates; `d_params`, when given, is a zeroed 2 x num_params
/// matrix that receives d px / d params.
///
/// Errors when the mapping folds over at (x, y) (det d px/d(x,y) <= 0: the distortion is not
/// one-to-one there), or when anything is non-finite.
pub(crate) fn image_from_normalized(
    model: &LensModel,
    params: &[f64],
    xy: &Vector2<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<FromNormalized> {
    let out = match model {
        LensModel::Pinhole { .. } | LensModel::PinholeSquare => {
            pinhole::image_from_normalized(model, params, xy, d_params)?
        }
        LensModel::OpenCv(terms) => opencv::image_from_normalized(terms, params, xy, d_params)?,
        LensModel::Brown {
            radial,
            decentering,
            affinity,
        } => brown::image_from_normalized(*radial, *decentering, *affinity, params, xy, d_params)?,
        LensModel::KannalaBrandt => {
            return Err(CameraError::OutsideValidRegion {
                what: "kannala-brandt is not a perspective model".to_string(),
            })
        }
    };
    check_one_to_one(&out, xy)?;
    Ok(out)
}

fn check_one_to_one(out: &FromNormalized, xy: &Vector2<f64>) -> Result<()> {
    let det = out.d_px_d_xy.determinant();
    if !(out.px.iter().all(|v| v.is_finite()) && det.is_finite()) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "projection of normalised point ({}, {}) is not finite",
                xy.x, xy.y
            ),
        });
    }
    if det <= 0.0 {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "distortion folds over at normalised point ({}, {}): \
                 det(d px / d xy) = {det} <= 0, so the model is not one-to-one there",
                xy.x, xy.y
            ),
        });
    }
    Ok(())
}

/// Distortion-free starting point for the inverse.
fn initial_normalized(
    model: &LensModel,
    params: &[f64],
    px: &Vector2<f64>,
) -> Result<Vector2<f64>> {
    match model {
        LensModel::Pinhole { .. } | LensModel::PinholeSquare => {
            pinhole::normalized_from_image(model, params, px)
        }
        LensModel::OpenCv(terms) => opencv::initial_normalized(terms, params, px),
        LensModel::Brown {
            radial,
            decentering,
            affinity,
        } => brown::initial_normalized(*radial, *decentering, *affinity, params, px),
        LensModel::KannalaBrandt => Err(CameraError::OutsideValidRegion {
            what: "kannala-brandt is not a perspective model".to_string(),
        }),
    }
}

/// Most Newton iterations before giving up.
const MAX_ITERATIONS: usize = 50;
/// Most step halvings within one iteration.
const MAX_HALVINGS: usize = 40;

/// Result of the Newton inverse: best point, its pixel residual and the iterations used.
pub(crate) struct Inverse {
    pub xy: Vector2<f64>,
    pub residual_px: f64,
    pub iterations: usize,
}

/// Residual of a trial point; a point where the forward map fails counts as infinitely bad, so
/// that the line search backs away from invalid regions instead of failing.
fn residual_at(
    model: &LensModel,
    params: &[f64],
    xy: &Vector2<f64>,
    px: &Vector2<f64>,
) -> Option<(f64, FromNormalized)> {
    let f = image_from_normalized(model, params, xy, None).ok()?;
    Some(((f.px - px).norm(), f))
}

/// Newton inverse of [`image_from_normalized`] for pixel `px`.
pub(crate) fn normalized_from_image(
    model: &LensModel,
    params: &[f64],
    px: &Vector2<f64>,
) -> Result<Inverse> {
    let mut xy = initial_normalized(model, params, px)?;
    let Some((mut residual, mut f)) = residual_at(model, params, &xy, px) else {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "distortion-free starting point ({}, {}) for pixel ({}, {}) is outside the valid region",
                xy.x, xy.y, px.x, px.y
            ),
        });
    };
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS && residual > 0.0 {
        iterations += 1;
        let Some(step) = f.d_px_d_xy.lu().solve(&(px - f.px)) else {
            break;
        };
        let Some((next_xy, next_residual, next_f)) =
            line_search(model, params, px, &xy, &step, residual)
        else {
            break; // no decrease possible: at the rounding floor (or stuck)
        };
        xy = next_xy;
        residual = next_residual;
        f = next_f;
    }
    Ok(Inverse {
        xy,
        residual_px: residual,
        iterations,
    })
}

fn line_search(
    model: &LensModel,
    params: &[f64],
    px: &Vector2<f64>,
    xy: &Vector2<f64>,
    step: &Vector2<f64>,
    residual: f64,
) -> Option<(Vector2<f64>, f64, FromNormalized)> {
    let mut scale = 1.0;
    for _ in 0..MAX_HALVINGS {
        let trial = xy + step * scale;
        if let Some((r, f)) = residual_at(model, params, &trial, px) {
            if r < residual {
                return Some((trial, r, f));
            }
        }
        scale *= 0.5;
    }
    None
}
