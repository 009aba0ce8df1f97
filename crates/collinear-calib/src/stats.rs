//! The statistical tests of a calibration: the chi-square test of sigma0, on the chi-square
//! distribution of [`collinear_geom::distribution`] (the one implementation the workspace
//! shares with collinear-solve).

use collinear_geom::distribution::{chi2_cdf, chi2_quantile};

use crate::{CalibError, Result};

/// P(X <= x) for X ~ chi-square(dof).
pub fn chi_square_cdf(x: f64, dof: f64) -> f64 {
    chi2_cdf(x, dof)
}

/// The `p` quantile of chi-square(`dof`): the x with P(X <= x) = p. Errors unless 0 < p < 1
/// and dof is finite and positive.
pub fn chi_square_quantile(p: f64, dof: f64) -> Result<f64> {
    if !(p > 0.0 && p < 1.0 && dof.is_finite() && dof > 0.0) {
        return Err(CalibError::InvalidInput(format!(
            "chi-square quantile needs 0 < p < 1 and dof > 0, got p = {p}, dof = {dof}"
        )));
    }
    let q = chi2_quantile(p, dof);
    if q.is_finite() {
        Ok(q)
    } else {
        Err(CalibError::InvalidInput(format!(
            "chi-square quantile of p = {p}, dof = {dof} is not finite"
        )))
    }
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
