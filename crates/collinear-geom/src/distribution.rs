//! The chi-square distribution: CDF through the regularised incomplete gamma function, and
//! quantiles by Newton's method started from the Wilson-Hilferty approximation.
//!
//! ```text
//! P(a, x) = gamma(a, x) / Gamma(a)          (regularised lower incomplete gamma)
//! F_chi2(x; r) = P(r / 2, x / 2)
//! ```
//!
//! `P` is summed as its power series for `x < a + 1` and as the continued fraction of
//! `Q = 1 - P` otherwise (both converge fast there; Numerical Recipes section 6.2). `ln Gamma`
//! is the Stirling series after shifting the argument above 15 (absolute error below 1e-15).
//! Quantiles: Wilson-Hilferty `x0 = r (1 - 2/(9r) + z sqrt(2/(9r)))^3` with the normal
//! quantile `z` of Abramowitz-Stegun 26.2.23, then safeguarded Newton steps on
//! `F(x) - p` (bisection whenever a step leaves the bracket), to a relative 1e-14.

// `!(x > 0.0)` is the deliberate NaN-rejecting form of the range checks.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::f64::consts::PI;

/// `ln Gamma(x)` for `x > 0` (NaN otherwise).
pub fn ln_gamma(x: f64) -> f64 {
    if !(x > 0.0) || !x.is_finite() {
        return f64::NAN;
    }
    // Gamma(x) = Gamma(x + n) / (x (x + 1) ... (x + n - 1)).
    let mut shift = 0.0;
    let mut z = x;
    while z < 15.0 {
        shift += z.ln();
        z += 1.0;
    }
    let z2 = z * z;
    // Stirling's series: the Bernoulli terms B_2k / (2k (2k - 1) z^(2k - 1)), k = 1..6.
    let coef = [
        1.0 / 12.0,
        -1.0 / 360.0,
        1.0 / 1260.0,
        -1.0 / 1680.0,
        1.0 / 1188.0,
        -691.0 / 360_360.0,
    ];
    let mut zp = z;
    let mut series = 0.0;
    for c in coef {
        series += c / zp;
        zp *= z2;
    }
    (z - 0.5) * z.ln() - z + 0.5 * (2.0 * PI).ln() + series - shift
}

/// Regularised lower incomplete gamma `P(a, x)`, `a > 0`, `x >= 0`.
pub fn regularized_gamma_p(a: f64, x: f64) -> f64 {
    if !(a > 0.0) || !(x >= 0.0) {
        return f64::NAN;
    }
    if x == 0.0 {
        return 0.0;
    }
    if x.is_infinite() {
        return 1.0;
    }
    if x < a + 1.0 {
        gamma_series(a, x)
    } else {
        1.0 - gamma_continued_fraction(a, x)
    }
}

/// Regularised upper incomplete gamma `Q(a, x) = 1 - P(a, x)`, accurate in the far tail.
pub fn regularized_gamma_q(a: f64, x: f64) -> f64 {
    if !(a > 0.0) || !(x >= 0.0) {
        return f64::NAN;
    }
    if x == 0.0 {
        return 1.0;
    }
    if x.is_infinite() {
        return 0.0;
    }
    if x < a + 1.0 {
        1.0 - gamma_series(a, x)
    } else {
        gamma_continued_fraction(a, x)
    }
}

/// `e^-x x^a / Gamma(a)`, the common prefactor of both expansions.
fn prefactor(a: f64, x: f64) -> f64 {
    (a * x.ln() - x - ln_gamma(a)).exp()
}

/// `P(a, x) = e^-x x^a / Gamma(a + 1) * sum_n x^n / ((a + 1) ... (a + n))`.
fn gamma_series(a: f64, x: f64) -> f64 {
    let mut term = 1.0 / a;
    let mut sum = term;
    let mut ap = a;
    for _ in 0..10_000 {
        ap += 1.0;
        term *= x / ap;
        sum += term;
        if term.abs() < sum.abs() * 1e-17 {
            break;
        }
    }
    sum * prefactor(a, x)
}

/// `Q(a, x)` by the modified Lentz evaluation of its continued fraction.
fn gamma_continued_fraction(a: f64, x: f64) -> f64 {
    let tiny = 1e-300;
    let mut b = x + 1.0 - a;
    let mut c = 1.0 / tiny;
    let mut d = 1.0 / b;
    let mut h = d;
    for i in 1..10_000 {
        let an = -(i as f64) * (i as f64 - a);
        b += 2.0;
        d = an * d + b;
        if d.abs() < tiny {
            d = tiny;
        }
        c = b + an / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    prefactor(a, x) * h
}

/// `P(X <= x)` for `X ~ chi2(dof)`.
pub fn chi2_cdf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    regularized_gamma_p(0.5 * dof, 0.5 * x)
}

/// `P(X > x)` for `X ~ chi2(dof)` (no cancellation in the upper tail).
pub fn chi2_sf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    regularized_gamma_q(0.5 * dof, 0.5 * x)
}

/// Density of chi2(dof) at `x > 0`.
fn chi2_pdf(x: f64, dof: f64) -> f64 {
    let k = 0.5 * dof;
    ((k - 1.0) * x.ln() - 0.5 * x - k * 2f64.ln() - ln_gamma(k)).exp()
}

/// Standard normal quantile, Abramowitz-Stegun 26.2.23 (absolute error < 4.5e-4): only the
/// starting value of the Newton iteration.
fn normal_quantile_approx(p: f64) -> f64 {
    let (q, sign) = if p < 0.5 { (p, -1.0) } else { (1.0 - p, 1.0) };
    let t = (-2.0 * q.ln()).sqrt();
    let num = 2.515_517 + 0.802_853 * t + 0.010_328 * t * t;
    let den = 1.0 + 1.432_788 * t + 0.189_269 * t * t + 0.001_308 * t * t * t;
    sign * (t - num / den)
}

/// The `p` quantile of chi2(dof): `x` with `P(X <= x) = p`. `p` in (0, 1), `dof > 0`; NaN
/// otherwise (0 for p = 0, infinity for p = 1).
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    if !(dof > 0.0) || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return 0.0;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    let z = normal_quantile_approx(p);
    let a = 2.0 / (9.0 * dof);
    let wh = dof * (1.0 - a + z * a.sqrt()).powi(3);
    // Small dof, lower tail: Wilson-Hilferty fails; F(x) ~ (x/2)^k / Gamma(k + 1) there.
    let k = 0.5 * dof;
    let small = 2.0 * (p * (ln_gamma(k + 1.0)).exp()).powf(1.0 / k);
    let mut x = if wh > 0.0 && wh.is_finite() {
        wh
    } else {
        small
    };
    // Bracket [lo, hi] of the root, widened until it holds it.
    let (mut lo, mut hi) = (0.0, x.max(1.0));
    while chi2_cdf(hi, dof) < p {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..200 {
        let f = chi2_cdf(x, dof) - p;
        if f < 0.0 {
            lo = lo.max(x);
        } else {
            hi = hi.min(x);
        }
        // Tail-accurate residual: in the upper tail compare survival functions.
        let f = if p > 0.5 {
            (1.0 - p) - chi2_sf(x, dof)
        } else {
            f
        };
        let d = chi2_pdf(x, dof);
        let mut next = x - f / d;
        if !(next > lo && next < hi && next.is_finite()) {
            next = 0.5 * (lo + hi);
        }
        if (next - x).abs() <= 1e-14 * x.abs() {
            return next;
        }
        x = next;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials_and_half_integers() {
        let mut fact = 1.0f64;
        for n in 1..30 {
            // Gamma(n) = (n - 1)!
            let got = ln_gamma(n as f64);
            assert!(
                (got - fact.ln()).abs() < 1e-13 * fact.ln().max(1.0),
                "{n}: {got} vs {}",
                fact.ln()
            );
            fact *= n as f64;
        }
        // Gamma(1/2) = sqrt(pi), Gamma(7/2) = 15 sqrt(pi) / 8.
        assert!((ln_gamma(0.5) - PI.sqrt().ln()).abs() < 1e-14);
        assert!((ln_gamma(3.5) - (15.0 * PI.sqrt() / 8.0).ln()).abs() < 1e-14);
    }

    #[test]
    fn cdf_matches_closed_forms() {
        for &x in &[0.01, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 80.0] {
            // chi2(2) is exponential with mean 2.
            let want = 1.0 - (-x / 2.0f64).exp();
            assert!(
                (chi2_cdf(x, 2.0) - want).abs() < 1e-14,
                "{x}: {} vs {want}",
                chi2_cdf(x, 2.0)
            );
            assert!(
                (chi2_sf(x, 2.0) - (-x / 2.0f64).exp()).abs()
                    < 1e-14 * (-x / 2.0f64).exp() + 1e-300
            );
            // chi2(4): 1 - e^(-x/2) (1 + x/2).
            let want4 = 1.0 - (-x / 2.0f64).exp() * (1.0 + x / 2.0);
            assert!((chi2_cdf(x, 4.0) - want4).abs() < 1e-14, "{x}");
        }
    }

    /// Quantiles against printed tables (values to the digits printed).
    #[test]
    fn quantiles_match_tables() {
        let table = [
            (0.95, 1.0, 3.841_459),
            (0.975, 1.0, 5.023_886),
            (0.025, 1.0, 0.000_982_069),
            (0.005, 1.0, 0.000_039_270_4),
            (0.95, 2.0, 5.991_465),
            (0.99, 2.0, 9.210_340),
            (0.5, 3.0, 2.365_974),
            (0.999, 5.0, 20.515_006),
            (0.05, 10.0, 3.940_299),
            (0.95, 10.0, 18.307_038),
            (0.025, 100.0, 74.221_927),
            (0.975, 100.0, 129.561_197),
            (0.999_999, 2.0, 27.631_021),
            (0.025, 1000.0, 914.257_219),
            (0.975, 1000.0, 1_089.531_293),
        ];
        for (p, r, want) in table {
            let got = chi2_quantile(p, r);
            assert!(
                (got - want).abs() < 2e-6 * want.max(1e-3),
                "q({p}, {r}) = {got}, table {want}"
            );
            // And the CDF inverts it.
            assert!((chi2_cdf(got, r) - p).abs() < 1e-12, "F(q({p}, {r}))");
        }
    }

    #[test]
    fn bad_arguments_give_nan() {
        assert!(chi2_quantile(1.5, 3.0).is_nan());
        assert!(chi2_quantile(0.5, 0.0).is_nan());
        assert!(regularized_gamma_p(-1.0, 1.0).is_nan());
        assert_eq!(chi2_quantile(1.0, 3.0), f64::INFINITY);
    }
}
