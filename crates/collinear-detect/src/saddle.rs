//! Sub-pixel chessboard corners: the saddle point of a quadratic fitted to the smoothed image.
//!
//! Around an ideal X-junction (two straight edges crossing) the image is point-symmetric about
//! the junction, `I(c + d) = I(c - d)`: reflecting both edge lines through their crossing swaps
//! the sides of each, and the colour, a product of the two sides, is unchanged. For an affine
//! chessboard this holds over the whole board (reflection through a corner maps the squares onto
//! squares of the same colour). Gaussian blur (optics, our smoothing) keeps the symmetry. Fit
//!
//! `I(c + d) ~ a dx^2 + b dx dy + c dy^2 + d dx + e dy + f`
//!
//! by weighted least squares over a disc of offsets `d` centred at the estimate. Over a window
//! symmetric about the true junction the odd terms (d, e) vanish, so the fixed point of
//! "move to the fitted saddle `-H^-1 (d, e)`, `H = [2a b; b 2c]`, and refit" is the junction
//! itself, whatever the angle between the edges (perspective), the blur or the window size: the
//! fit needs no model of the corner's profile. Perspective and lens curvature break the symmetry
//! only at second order over the window. The window's offsets are the same every iteration, so
//! the normal matrix is inverted once.

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

use crate::raster::Raster;

type Mat6 = SMatrix<f64, 6, 6>;
type Vec6 = SVector<f64, 6>;

/// The precomputed weighted least-squares fit over one window.
pub(crate) struct SaddleFit {
    offsets: Vec<(f64, f64, f64)>,
    /// (Phi^T W Phi)^-1: maps the weighted moments to the 6 coefficients.
    inverse: Mat6,
}

impl SaddleFit {
    /// A fit over the integer offsets within `radius` (>= 1.5) with Gaussian weights of sigma
    /// `radius / 2`.
    pub(crate) fn new(radius: f64) -> Option<SaddleFit> {
        let radius = radius.max(1.5);
        let n = radius.ceil() as i32;
        let sw = (radius / 2.0).max(1.0);
        let mut offsets = Vec::new();
        let mut normal = Mat6::zeros();
        for dy in -n..=n {
            for dx in -n..=n {
                let (x, y) = (f64::from(dx), f64::from(dy));
                let r2 = x * x + y * y;
                if r2 > radius * radius {
                    continue;
                }
                let w = (-r2 / (2.0 * sw * sw)).exp();
                let phi = Vec6::from([x * x, x * y, y * y, x, y, 1.0]);
                normal += w * phi * phi.transpose();
                offsets.push((x, y, w));
            }
        }
        let inverse = normal.try_inverse()?;
        Some(SaddleFit { offsets, inverse })
    }

    /// Iterates the saddle fit from `start`. None if the fitted surface is not a saddle or the
    /// estimate wanders more than `max_shift` pixels from `start`.
    pub(crate) fn refine(
        &self,
        image: &Raster,
        start: Vector2<f64>,
        max_shift: f64,
    ) -> Option<Vector2<f64>> {
        let mut p = start;
        for _ in 0..30 {
            let mut moments = Vec6::zeros();
            for &(x, y, w) in &self.offsets {
                let i = image.sample(p.x + x, p.y + y);
                moments += (w * i) * Vec6::from([x * x, x * y, y * y, x, y, 1.0]);
            }
            let k = self.inverse * moments;
            let h = Matrix2::new(2.0 * k[0], k[1], k[1], 2.0 * k[2]);
            if h.determinant() >= 0.0 {
                return None;
            }
            let mut delta = -(h.try_inverse()? * Vector2::new(k[3], k[4]));
            if !(delta.x.is_finite() && delta.y.is_finite()) {
                return None;
            }
            let norm = delta.norm();
            if norm > 1.0 {
                delta /= norm;
            }
            p += delta;
            if (p - start).norm() > max_shift {
                return None;
            }
            if norm < 1e-4 {
                break;
            }
        }
        Some(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A blurred X-junction with edges at 20 and 100 degrees through (30.3, 20.7).
    #[test]
    fn saddle_of_a_skewed_blurred_junction_is_found_to_a_hundredth_of_a_pixel() {
        let (cu, cv) = (30.3, 20.7);
        let (a1, a2) = (20f64.to_radians(), 100f64.to_radians());
        let n = 8;
        let img = image::GrayImage::from_fn(64, 48, |x, y| {
            let mut s = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    let u = f64::from(x) + (f64::from(sx) + 0.5) / f64::from(n) - 0.5 - cu;
                    let v = f64::from(y) + (f64::from(sy) + 0.5) / f64::from(n) - 0.5 - cv;
                    let l1 = -a1.sin() * u + a1.cos() * v;
                    let l2 = -a2.sin() * u + a2.cos() * v;
                    s += if l1 * l2 > 0.0 { 220.0 } else { 30.0 };
                }
            }
            image::Luma([(s / f64::from(n * n)).round() as u8])
        });
        let raster = Raster::from_gray(&img).blurred(1.0);
        let fit = SaddleFit::new(5.0).unwrap();
        let p = fit.refine(&raster, Vector2::new(31.0, 20.0), 3.0).unwrap();
        let err = (p - Vector2::new(cu, cv)).norm();
        assert!(err < 0.01, "error {err} at {p:?}");
    }
}
