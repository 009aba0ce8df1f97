//! Distributions the statistical tests need: the chi-square distribution function and its
//! quantile, for any positive (also non-integer) number of degrees of freedom.
//!
//! The chi-square(k) CDF is the regularised lower incomplete gamma function P(k/2, x/2).
//! P(a, x) is summed as its power series for x < a + 1 and as the continued fraction of
//! Q = 1 - P otherwise (both converge there in O(sqrt(a)) terms); ln Gamma comes from the
//! Lanczos approximation (g = 7, 9 terms; relative error ~1e-15). The quantile is found by
//! bisection on the CDF: monotone, so it cannot fail, and 200 halvings reach full precision.

use crate::{CalibError, Result};

/// ln Gamma(x) for x > 0 (Lanczos, g = 7).
pub(crate) fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const COEFFS: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection keeps the series in its accurate range.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut sum = COEFFS[0];
    for (i, c) in COEFFS.iter().enumerate().skip(1) {
        sum += c / (x + i as f64);
    }
    let t = x + G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// Regularised lower incomplete gamma function P(a, x), a > 0, x >= 0.
fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let max_terms = 1000 + (50.0 * a.sqrt()) as usize;
    let log_prefactor = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        let mut term = 1.0 / a;
        let mut sum = term;
        for n in 1..max_terms {
            term *= x / (a + n as f64);
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum.ln() + log_prefactor).exp().min(1.0)
    } else {
        // Modified Lentz evaluation of the continued fraction of Q(a, x).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..max_terms {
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
        (1.0 - (h.ln() + log_prefactor).exp()).max(0.0)
    }
}

/// P(X <= x) for X ~ chi-square(dof).
pub fn chi_square_cdf(x: f64, dof: f64) -> f64 {
    gamma_p(0.5 * dof, 0.5 * x)
}

/// The `p` quantile of chi-square(`dof`): the x with P(X <= x) = p.
pub fn chi_square_quantile(p: f64, dof: f64) -> Result<f64> {
    if !(p > 0.0 && p < 1.0 && dof.is_finite() && dof > 0.0) {
        return Err(CalibError::InvalidInput(format!(
            "chi-square quantile needs 0 < p < 1 and dof > 0, got p = {p}, dof = {dof}"
        )));
    }
    let mut hi = dof.max(1.0);
    while chi_square_cdf(hi, dof) < p {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi_square_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-14 * hi {
            break;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Two-sided chi-square test of an a posteriori sigma0 against its a priori value `a_priori`
/// (same units): under H0, dof * sigma0^2 / a_priori^2 ~ chi-square(dof). `lower`/`upper` are
/// the sigma0 values at the alpha/2 and 1 - alpha/2 quantiles.
pub fn sigma0_test(
    sigma0: f64,
    dof: usize,
    a_priori: f64,
    alpha: f64,
) -> Result<collinear_io::Sigma0Test> {
    if dof == 0 || !(a_priori.is_finite() && a_priori > 0.0) || !sigma0.is_finite() {
        return Err(CalibError::InvalidInput(format!(
            "sigma0 test needs dof > 0, a positive a priori sigma and a finite sigma0 (dof {dof}, a priori {a_priori}, sigma0 {sigma0})"
        )));
    }
    let k = dof as f64;
    let chi_square = k * (sigma0 / a_priori).powi(2);
    let q_lo = chi_square_quantile(0.5 * alpha, k)?;
    let q_hi = chi_square_quantile(1.0 - 0.5 * alpha, k)?;
    Ok(collinear_io::Sigma0Test {
        a_priori,
        chi_square,
        dof,
        lower: a_priori * (q_lo / k).sqrt(),
        upper: a_priori * (q_hi / k).sqrt(),
        alpha,
        passed: (q_lo..=q_hi).contains(&chi_square),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials() {
        let mut factorial = 1.0f64;
        for n in 1..30 {
            // Gamma(n) = (n - 1)!
            assert!((ln_gamma(n as f64) - factorial.ln()).abs() < 1e-12 * factorial.ln().max(1.0));
            factorial *= n as f64;
        }
        // Gamma(1/2) = sqrt(pi).
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-14);
    }

    /// Against printed tables (Abramowitz & Stegun 26.8 / NIST), 3-4 significant digits,
    /// and the closed form for 2 dof.
    #[test]
    fn quantiles_match_tables() {
        let table = [
            (0.95, 1.0, 3.841),
            (0.05, 1.0, 0.003932),
            (0.975, 10.0, 20.483),
            (0.025, 10.0, 3.247),
            (0.99, 5.0, 15.086),
            (0.999, 2.0, 13.816),
            (0.975, 100.0, 129.561),
            (0.025, 100.0, 74.222),
            (0.5, 1000.0, 999.333),
            (0.95, 30.0, 43.773),
        ];
        for (p, dof, expected) in table {
            let q = chi_square_quantile(p, dof).unwrap();
            assert!(
                (q - expected).abs() < 5e-4 * expected,
                "p {p} dof {dof}: {q} vs {expected}"
            );
        }
        for p in [0.001, 0.3, 0.9, 0.9999] {
            let q = chi_square_quantile(p, 2.0).unwrap();
            assert!((q + 2.0 * (1.0 - p).ln()).abs() < 1e-10 * q.max(1.0));
        }
        assert!(chi_square_quantile(0.0, 3.0).is_err());
        assert!(chi_square_quantile(0.5, 0.0).is_err());
    }

    /// 100 dof at alpha 0.05: sigma0 is accepted in [sqrt(74.222 / 100), sqrt(129.561 / 100)].
    #[test]
    fn sigma0_test_uses_the_two_sided_interval() {
        let t = sigma0_test(1.0, 100, 1.0, 0.05).unwrap();
        assert!(t.passed && (t.chi_square - 100.0).abs() < 1e-12);
        assert!((t.lower - 0.74222f64.sqrt()).abs() < 1e-4);
        assert!((t.upper - 1.29561f64.sqrt()).abs() < 1e-4);
        assert!(!sigma0_test(1.15, 100, 1.0, 0.05).unwrap().passed);
        assert!(!sigma0_test(0.85, 100, 1.0, 0.05).unwrap().passed);
        assert!(sigma0_test(1.1, 100, 1.0, 0.05).unwrap().passed);
        // Units: a 0.3 px a priori with sigma0 in pixels.
        let px = sigma0_test(0.33, 100, 0.3, 0.05).unwrap();
        assert!(px.passed && (px.upper - 0.3 * 1.29561f64.sqrt()).abs() < 1e-4);
        assert!(sigma0_test(1.0, 0, 1.0, 0.05).is_err());
    }

    /// Large redundancies (thousands of residuals) stay accurate: the Wilson-Hilferty
    /// approximation is good to ~1e-4 relative there.
    #[test]
    fn large_dof_agrees_with_wilson_hilferty() {
        for dof in [2000.0, 20000.0] {
            for (p, z) in [(0.025, -1.959_964), (0.975, 1.959_964)] {
                let h: f64 = 2.0 / (9.0 * dof);
                let wh = dof * (1.0 - h + z * h.sqrt()).powi(3);
                let q = chi_square_quantile(p, dof).unwrap();
                assert!((q - wh).abs() < 1e-4 * wh, "dof {dof}: {q} vs {wh}");
            }
        }
    }
}
