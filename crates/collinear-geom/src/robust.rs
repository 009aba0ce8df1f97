//! Robust location and scale: the sample median, and the noise level of 2-D residuals from the
//! median of their lengths.
//!
//! The length of a 2-D residual with independent N(0, s^2) components is Rayleigh distributed,
//! with median `s sqrt(2 ln 2)`. A fit with `n` unknowns from `m` residual components leaves
//! residuals smaller than the noise by about `sqrt(r / m)` (redundancy `r = m - n`), so the
//! scale is corrected by `sqrt(m / r)`, as sigma0 is.

/// The sample median (the mean of the two middle values for an even count); `None` when
/// `values` is empty. NaNs are ordered by `f64::total_cmp` (negative ones first, positive ones
/// last) and so shift the median: filter them out first where they can occur.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(sorted[n / 2]),
        _ => Some(0.5 * (sorted[n / 2 - 1] + sorted[n / 2])),
    }
}

/// The noise level `s` of 2-D residuals from the median of their lengths (module header),
/// `num_residuals` components of which `redundancy` are redundant. `None` without lengths,
/// without redundancy, or when the result is not a positive finite number (all residuals zero).
pub fn rayleigh_scale(lengths: &[f64], num_residuals: usize, redundancy: usize) -> Option<f64> {
    if redundancy == 0 {
        return None;
    }
    let s = median(lengths)? / (2.0 * std::f64::consts::LN_2).sqrt()
        * (num_residuals as f64 / redundancy as f64).sqrt();
    (s.is_finite() && s > 0.0).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
    }

    #[test]
    fn rayleigh_scale_of_simulated_residuals_is_the_noise() {
        // Deterministic standard normal pairs by Box-Muller on a low-discrepancy sequence.
        let n = 20_000;
        let lengths: Vec<f64> = (0..n)
            .map(|i| {
                let u = (i as f64 + 0.5) / n as f64;
                0.7 * (-2.0 * (1.0 - u).ln()).sqrt()
            })
            .collect();
        let s = rayleigh_scale(&lengths, 2 * n, 2 * n).unwrap();
        assert!((s - 0.7).abs() < 1e-3, "{s}");
        let corrected = rayleigh_scale(&lengths, 2 * n, n).unwrap();
        assert!((corrected / s - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(rayleigh_scale(&[0.0; 5], 10, 4), None);
        assert_eq!(rayleigh_scale(&lengths, 10, 0), None);
    }
}
