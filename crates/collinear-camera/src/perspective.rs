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

/// A perspective model with its coefficients unpacked once (see [`crate::Projector`]): the
/// Newton inverse evaluates the forward map several times per pixel, and a batch of
/// projections shares one unpacking.
// Built on the stack by every `Camera::project` call: boxing the large OpenCV variant (its
// precomputed tilt matrices) would allocate on each call instead.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub(crate) enum Perspective {
    Pinhole(pinhole::Intrinsics),
    OpenCv(opencv::Prepared),
    Brown(brown::Prepared),
}

impl Perspective {
    /// Unpacks `params` of `model`; errors for a wrong parameter count or a model that is not
    /// perspective. The values are not range-checked here (see `Camera::validate`).
    #[inline(always)]
    pub(crate) fn new(model: &LensModel, params: &[f64]) -> Result<Perspective> {
        Ok(match model {
            LensModel::Pinhole { .. } | LensModel::PinholeSquare => {
                Perspective::Pinhole(pinhole::intrinsics(model, params)?)
            }
            LensModel::OpenCv(terms) => Perspective::OpenCv(opencv::prepare(terms, params)?),
            LensModel::Brown {
                radial,
                decentering,
                affinity,
            } => Perspective::Brown(brown::prepare(*radial, *decentering, *affinity, params)?),
            LensModel::KannalaBrandt { .. }
            | LensModel::DoubleSphere
            | LensModel::Eucm
            | LensModel::Mei
            | LensModel::SplinedStereographic { .. } => {
                return Err(CameraError::OutsideValidRegion {
                    what: format!("{model} is not a perspective model"),
                })
            }
        })
    }

    /// Pixel from normalised coordinates; `d_params`, when given, is a zeroed
    /// 2 x num_params matrix that receives d px / d params.
    ///
    /// Errors when the mapping folds over at (x, y) (det d px/d(x,y) <= 0: the distortion is
    /// not one-to-one there), or when anything is non-finite.
    #[inline]
    pub(crate) fn image_from_normalized(
        &self,
        xy: &Vector2<f64>,
        d_params: Option<&mut DMatrix<f64>>,
    ) -> Result<FromNormalized> {
        let out = match self {
            Perspective::Pinhole(k) => pinhole::image_from_normalized(k, xy, d_params),
            Perspective::OpenCv(c) => opencv::image_from_normalized(c, xy, d_params)?,
            Perspective::Brown(c) => brown::image_from_normalized(c, xy, d_params),
        };
        check_one_to_one(&out, xy)?;
        Ok(out)
    }

    /// Distortion-free starting point for the inverse.
    fn initial_normalized(&self, px: &Vector2<f64>) -> Vector2<f64> {
        match self {
            Perspective::Pinhole(k) => pinhole::normalized_from_image(k, px),
            Perspective::OpenCv(c) => opencv::initial_normalized(c, px),
            Perspective::Brown(c) => brown::initial_normalized(c, px),
        }
    }

    /// Newton inverse of [`Perspective::image_from_normalized`] for pixel `px`.
    pub(crate) fn normalized_from_image(&self, px: &Vector2<f64>) -> Result<Inverse> {
        let mut xy = self.initial_normalized(px);
        let Some((mut residual, mut f)) = self.residual_at(&xy, px) else {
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
            let Some((next_xy, next_residual, next_f)) = self.line_search(px, &xy, &step, residual)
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

    /// Residual of a trial point; a point where the forward map fails counts as infinitely
    /// bad, so that the line search backs away from invalid regions instead of failing.
    fn residual_at(&self, xy: &Vector2<f64>, px: &Vector2<f64>) -> Option<(f64, FromNormalized)> {
        let f = self.image_from_normalized(xy, None).ok()?;
        Some(((f.px - px).norm(), f))
    }

    fn line_search(
        &self,
        px: &Vector2<f64>,
        xy: &Vector2<f64>,
        step: &Vector2<f64>,
        residual: f64,
    ) -> Option<(Vector2<f64>, f64, FromNormalized)> {
        let mut scale = 1.0;
        for _ in 0..MAX_HALVINGS {
            let trial = xy + step * scale;
            if let Some((r, f)) = self.residual_at(&trial, px) {
                if r < residual {
                    return Some((trial, r, f));
                }
            }
            scale *= 0.5;
        }
        None
    }
}

#[inline]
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
