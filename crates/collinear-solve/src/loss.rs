//! Robust loss functions and the Triggs correction of residuals and Jacobians.
//!
//! A residual block with whitened residual `e` (pixels divided by its sigma) contributes
//! `0.5 * rho(s)` with `s = |e|^2` to the cost. Each loss has a scale `a` in **pixels**; for an
//! observation with sigma `sigma_px` it acts on whitened residuals with `b = (a / sigma_px)^2`:
//!
//! ```text
//! Trivial   rho = s
//! Huber     rho = s                        s <= b
//!                 2 sqrt(b s) - b          s >  b
//! SoftL1    rho = 2 b (sqrt(1 + s/b) - 1)
//! Cauchy    rho = b ln(1 + s/b)
//! Tukey     rho = b/3 (1 - (1 - s/b)^3)    s <= b
//!                 b/3                      s >  b
//! ```
//!
//! All are `rho(s) ~ s` for small `s`, so inliers are weighted as by least squares.
//!
//! The Gauss-Newton model of `0.5 rho(|e(x)|^2)` uses the *corrected* residual and Jacobian
//! (Triggs et al. 2000, section 4.3, as Ceres Solver does):
//!
//! ```text
//! alpha = 1 - sqrt(1 + 2 s rho''/rho')   when rho'' > 0 and s > 0, else 0
//! e~ = sqrt(rho') / (1 - alpha) e
//! J~ = sqrt(rho') (I - alpha e e^T / s) J
//! ```
//!
//! so that `J~^T e~ = rho' J^T e` is the exact gradient. For every loss here `rho'' <= 0`, where
//! the full correction would add negative curvature and can make the model indefinite; alpha is
//! then 0 and the step is the IRLS step with weight `rho'(s)`.

/// A robust loss with its scale in pixels (see the module documentation for the formulas).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Loss {
    /// Plain least squares.
    #[default]
    Trivial,
    /// Huber: quadratic up to `scale` pixels, linear beyond.
    Huber(f64),
    /// Cauchy (Lorentzian): logarithmic beyond `scale` pixels.
    Cauchy(f64),
    /// Soft L1 (pseudo-Huber).
    SoftL1(f64),
    /// Tukey's biweight: residuals beyond `scale` pixels get zero weight.
    Tukey(f64),
}

/// `rho(s)`, `rho'(s)` and `rho''(s)` of a loss at one squared whitened residual norm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossValue {
    /// `rho(s)`.
    pub rho: f64,
    /// `d rho / d s`.
    pub d1: f64,
    /// `d^2 rho / d s^2`.
    pub d2: f64,
}

impl Loss {
    /// The scale in pixels, `None` for [`Loss::Trivial`].
    pub fn scale_px(&self) -> Option<f64> {
        match *self {
            Loss::Trivial => None,
            Loss::Huber(a) | Loss::Cauchy(a) | Loss::SoftL1(a) | Loss::Tukey(a) => Some(a),
        }
    }

    /// Evaluates the loss at `s = |e|^2` of a whitened residual whose sigma is `sigma_px`
    /// pixels (the scale then is `scale / sigma_px` in whitened units).
    pub fn evaluate(&self, s: f64, sigma_px: f64) -> LossValue {
        let Some(a) = self.scale_px() else {
            return LossValue {
                rho: s,
                d1: 1.0,
                d2: 0.0,
            };
        };
        let a_w = a / sigma_px;
        let b = a_w * a_w;
        match self {
            Loss::Trivial => LossValue {
                rho: s,
                d1: 1.0,
                d2: 0.0,
            },
            Loss::Huber(_) => {
                if s <= b {
                    LossValue {
                        rho: s,
                        d1: 1.0,
                        d2: 0.0,
                    }
                } else {
                    let r = s.sqrt();
                    let d1 = a_w / r;
                    LossValue {
                        rho: 2.0 * a_w * r - b,
                        d1,
                        d2: -0.5 * d1 / s,
                    }
                }
            }
            Loss::SoftL1(_) => {
                let t = 1.0 + s / b;
                let d1 = 1.0 / t.sqrt();
                LossValue {
                    rho: 2.0 * b * (t.sqrt() - 1.0),
                    d1,
                    d2: -0.5 * d1 / (b * t),
                }
            }
            Loss::Cauchy(_) => {
                let t = 1.0 + s / b;
                let d1 = 1.0 / t;
                LossValue {
                    rho: b * t.ln(),
                    d1,
                    d2: -d1 * d1 / b,
                }
            }
            Loss::Tukey(_) => {
                if s <= b {
                    let v = 1.0 - s / b;
                    LossValue {
                        rho: b / 3.0 * (1.0 - v * v * v),
                        d1: v * v,
                        d2: -2.0 * v / b,
                    }
                } else {
                    LossValue {
                        rho: b / 3.0,
                        d1: 0.0,
                        d2: 0.0,
                    }
                }
            }
        }
    }
}

/// The Triggs correction of one 2-vector residual: returns `(residual_scale, alpha)` so that
/// `e~ = residual_scale * e` and `J~ = sqrt(rho') (I - alpha e e^T / s) J`, and the value.
pub(crate) fn correction(loss: &Loss, e: &[f64; 2], sigma_px: f64) -> (f64, f64, f64, LossValue) {
    let s = e[0] * e[0] + e[1] * e[1];
    let v = loss.evaluate(s, sigma_px);
    let sqrt_d1 = v.d1.max(0.0).sqrt();
    if s == 0.0 || v.d2 <= 0.0 {
        return (sqrt_d1, sqrt_d1, 0.0, v);
    }
    let d = 1.0 + 2.0 * s * v.d2 / v.d1;
    let alpha = 1.0 - d.sqrt();
    (sqrt_d1 / (1.0 - alpha), sqrt_d1, alpha, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> Vec<Loss> {
        vec![
            Loss::Trivial,
            Loss::Huber(1.5),
            Loss::Cauchy(1.5),
            Loss::SoftL1(1.5),
            Loss::Tukey(1.5),
        ]
    }

    /// rho' and rho'' agree with central differences of rho, and rho ~ s near 0.
    #[test]
    fn derivatives_match_finite_differences() {
        for loss in all() {
            for &sigma in &[0.5, 1.0, 2.0] {
                for &s in &[1e-3f64, 0.3, 1.0, 2.0, 7.0, 40.0] {
                    let h = 1e-6 * s.max(1.0);
                    let f = |x: f64| loss.evaluate(x, sigma);
                    let v = f(s);
                    let d1 = (f(s + h).rho - f(s - h).rho) / (2.0 * h);
                    let d2 = (f(s + h).d1 - f(s - h).d1) / (2.0 * h);
                    // Skip the kinks of Huber and Tukey, where a derivative is discontinuous.
                    let b = (1.5f64 / sigma).powi(2);
                    if (s - b).abs() < 10.0 * h {
                        continue;
                    }
                    assert!(
                        (v.d1 - d1).abs() < 1e-6 * (1.0 + d1.abs()),
                        "{loss:?} s={s}"
                    );
                    assert!(
                        (v.d2 - d2).abs() < 1e-5 * (1.0 + d2.abs()),
                        "{loss:?} s={s}"
                    );
                }
                let small = loss.evaluate(1e-10, sigma);
                assert!((small.rho - 1e-10).abs() < 1e-15 && (small.d1 - 1.0).abs() < 1e-6);
            }
        }
    }

    /// The corrected residual and Jacobian give the exact gradient rho' J^T e of 0.5 rho.
    #[test]
    fn corrected_gradient_is_exact() {
        use nalgebra::{Matrix2x3, Vector2, Vector3};
        let jac = Matrix2x3::new(1.0, 0.3, -0.2, 0.1, -0.7, 0.4);
        let x0 = Vector3::new(0.4, -1.2, 2.1);
        let e_of = |x: &Vector3<f64>| Vector2::new(x.x * x.y + x.z, x.y - 0.5 * x.z * x.x);
        for loss in all() {
            let cost = |x: &Vector3<f64>| 0.5 * loss.evaluate(e_of(x).norm_squared(), 1.0).rho;
            let e = e_of(&x0);
            let jac_e = Matrix2x3::new(x0.y, x0.x, 1.0, -0.5 * x0.z, 1.0, -0.5 * x0.x);
            let _ = jac;
            let (rs, sqrt_d1, alpha, _) = correction(&loss, &[e.x, e.y], 1.0);
            let s = e.norm_squared();
            let jt =
                (nalgebra::Matrix2::identity() - e * e.transpose() * (alpha / s)) * jac_e * sqrt_d1;
            let g = jt.transpose() * (e * rs);
            for k in 0..3 {
                let mut xp = x0;
                let mut xm = x0;
                xp[k] += 1e-6;
                xm[k] -= 1e-6;
                let fd = (cost(&xp) - cost(&xm)) / 2e-6;
                assert!((g[k] - fd).abs() < 1e-6 * (1.0 + fd.abs()), "{loss:?} {k}");
            }
        }
    }
}
