//! A time-ordered series of calibrations of one camera: is each parameter stable, did it step,
//! or does it drift? (Derivations in docs/compare.md.)
//!
//! Per parameter the series is `x_t` with standard deviations `s_t` (t = 0..T-1, independent
//! calibrations), weights `w_t = 1 / s_t^2`.
//!
//! - Reference: the weighted mean `m_ref` of the first `baseline` calibrations, variance
//!   `1 / sum w`. Control chart: `z_t = (x_t - m_ref) / sqrt(s_t^2 + var(m_ref))` for
//!   t >= baseline. Sequential alarm: the first t with `|z_t| > z_crit`, `z_crit` two-sided
//!   at `alpha / (T - baseline)` (Bonferroni: the chance of any false alarm over the series
//!   is at most alpha).
//! - Step (change point): for each split k = 1..T-1 the likelihood ratio of one weighted mean
//!   against two, `LR_k = chi2_0 - chi2_left(k) - chi2_right(k)`, each `~ chi2(1)` under H0;
//!   the maximum is referred to chi2(1) with a Bonferroni factor T - 1 (conservative).
//! - Drift: the weighted least-squares slope `b` on the time index, `b^2 / var(b) ~ chi2(1)`.
//! - Verdict at level alpha: step and drift are each tested at alpha / 2 (the union bound keeps
//!   the false-alarm rate of a stable parameter at most alpha); neither: stable; one: that one;
//!   both: the alternative with the smaller p-value (the step's Bonferroni-corrected).
//! - Dispersion: `chi2_0 / (T - 1)` of the constant model; about 1 when the sigmas describe
//!   the scatter between calibrations, far above when they understate it (then every test
//!   here alarms too often, and the sigmas, not the camera, are what to question).

use serde::Serialize;

use crate::compare_stats::{normal_two_sided_critical, ParameterEstimate};
use crate::{CalibError, Result};
use collinear_geom::distribution::chi2_sf;

/// What a parameter's series shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Trend {
    Stable,
    Step,
    Drift,
}

/// The step test of one series.
#[derive(Clone, Debug, Serialize)]
pub struct StepTest {
    /// Index of the first calibration after the most likely step.
    pub index: usize,
    /// Means before and after it.
    pub before: f64,
    pub after: f64,
    pub statistic: f64,
    /// Bonferroni-corrected over the T - 1 splits.
    pub p_value: f64,
    /// chi-square left after fitting the step.
    pub residual_chi_square: f64,
}

/// The drift test of one series.
#[derive(Clone, Debug, Serialize)]
pub struct DriftTest {
    /// Change per calibration (per step of the order).
    pub slope: f64,
    pub slope_sigma: f64,
    pub statistic: f64,
    pub p_value: f64,
    pub residual_chi_square: f64,
}

/// One parameter over the series.
#[derive(Clone, Debug, Serialize)]
pub struct ParameterHistory {
    pub name: String,
    pub values: Vec<f64>,
    pub sigmas: Vec<f64>,
    pub reference: f64,
    pub reference_sigma: f64,
    /// Control-chart z of each calibration against the reference (`None` inside the baseline).
    pub z: Vec<Option<f64>>,
    /// Index of the first sequential alarm.
    pub first_alarm: Option<usize>,
    pub step: Option<StepTest>,
    pub drift: Option<DriftTest>,
    /// chi2_0 / (T - 1) of the constant model.
    pub dispersion: f64,
    pub verdict: Trend,
}

/// The series analysed.
#[derive(Clone, Debug, Serialize)]
pub struct History {
    pub labels: Vec<String>,
    pub model: String,
    pub alpha: f64,
    pub baseline: usize,
    /// The sequential alarm's |z| limit.
    pub z_critical: f64,
    pub parameters: Vec<ParameterHistory>,
    /// Whether any parameter is not stable at alpha / (number of parameters) (Bonferroni over
    /// the parameters: the camera-level false-alarm rate is at most alpha).
    pub camera_changed: bool,
    /// Parameters held in some calibration, left out.
    pub not_analysed: Vec<String>,
}

/// Options of [`analyse_history`].
#[derive(Clone, Copy, Debug)]
pub struct HistoryOptions {
    pub alpha: f64,
    /// Number of leading calibrations whose weighted mean is the reference (at least 1).
    pub baseline: usize,
}

impl Default for HistoryOptions {
    fn default() -> Self {
        HistoryOptions {
            alpha: 0.01,
            baseline: 1,
        }
    }
}

/// Analyses a series of calibrations of one camera, in time order.
pub fn analyse_history(
    labels: &[String],
    series: &[ParameterEstimate],
    options: &HistoryOptions,
) -> Result<History> {
    check_series(labels, series, options)?;
    let model = &series[0].camera.model;
    let names = model.param_names();
    let free: Vec<usize> = (0..names.len())
        .filter(|i| series.iter().all(|e| e.free.contains(i)))
        .collect();
    let not_analysed = (0..names.len())
        .filter(|i| !free.contains(i))
        .map(|i| names[i].to_string())
        .collect();
    let t = series.len();
    let z_critical = normal_two_sided_critical(options.alpha / (t - options.baseline) as f64);
    let parameters: Vec<ParameterHistory> = free
        .iter()
        .map(|&i| {
            let values: Vec<f64> = series.iter().map(|e| e.camera.params[i]).collect();
            let sigmas: Vec<f64> = series.iter().map(|e| e.sigma_of(i)).collect();
            analyse_parameter(names[i], values, sigmas, options, z_critical)
        })
        .collect();
    let per_parameter = options.alpha / parameters.len().max(1) as f64;
    let camera_changed = parameters.iter().any(|p| {
        let step = p.step.as_ref().map_or(1.0, |s| s.p_value);
        let drift = p.drift.as_ref().map_or(1.0, |d| d.p_value);
        step.min(drift) < 0.5 * per_parameter
    });
    Ok(History {
        labels: labels.to_vec(),
        model: model.name(),
        alpha: options.alpha,
        baseline: options.baseline,
        z_critical,
        parameters,
        camera_changed,
        not_analysed,
    })
}

fn check_series(
    labels: &[String],
    series: &[ParameterEstimate],
    options: &HistoryOptions,
) -> Result<()> {
    if series.len() < 3 || labels.len() != series.len() {
        return Err(CalibError::InvalidInput(format!(
            "a history needs at least 3 calibrations with a label each (got {})",
            series.len()
        )));
    }
    if !(options.alpha > 0.0 && options.alpha < 1.0) {
        return Err(CalibError::InvalidInput(format!(
            "alpha must be in (0, 1), got {}",
            options.alpha
        )));
    }
    if options.baseline == 0 || options.baseline >= series.len() {
        return Err(CalibError::InvalidInput(format!(
            "the baseline must be 1 to {} calibrations (got {})",
            series.len() - 1,
            options.baseline
        )));
    }
    let first = &series[0].camera;
    for (label, e) in labels.iter().zip(series) {
        if e.camera.model != first.model {
            return Err(CalibError::InvalidInput(format!(
                "{label} uses lens model {} but {} uses {}; a history compares calibrations of one model",
                e.camera.model.name(),
                labels[0],
                first.model.name()
            )));
        }
        if e.camera.image_size != first.image_size {
            return Err(CalibError::InvalidInput(format!(
                "{label} is for another image size than {}",
                labels[0]
            )));
        }
    }
    Ok(())
}

impl ParameterEstimate {
    /// Standard deviation of parameter `i` (model order), 0 when held.
    pub fn sigma_of(&self, i: usize) -> f64 {
        self.free
            .iter()
            .position(|&f| f == i)
            .map_or(0.0, |k| self.covariance[(k, k)].sqrt())
    }
}

/// Weighted mean and its chi-square about it.
fn weighted_mean(values: &[f64], weights: &[f64]) -> (f64, f64) {
    let sw: f64 = weights.iter().sum();
    let mean = values.iter().zip(weights).map(|(x, w)| w * x).sum::<f64>() / sw;
    let chi2 = values
        .iter()
        .zip(weights)
        .map(|(x, w)| w * (x - mean).powi(2))
        .sum();
    (mean, chi2)
}

/// The tests of one parameter's series (module header).
pub fn analyse_parameter(
    name: &str,
    values: Vec<f64>,
    sigmas: Vec<f64>,
    options: &HistoryOptions,
    z_critical: f64,
) -> ParameterHistory {
    let t = values.len();
    let weights: Vec<f64> = sigmas.iter().map(|s| 1.0 / (s * s)).collect();
    let b = options.baseline;
    let (reference, _) = weighted_mean(&values[..b], &weights[..b]);
    let reference_var = 1.0 / weights[..b].iter().sum::<f64>();
    let z: Vec<Option<f64>> = (0..t)
        .map(|k| {
            (k >= b).then(|| (values[k] - reference) / (sigmas[k].powi(2) + reference_var).sqrt())
        })
        .collect();
    let first_alarm = z
        .iter()
        .position(|z| z.is_some_and(|z| z.abs() > z_critical));
    let (_, chi2_0) = weighted_mean(&values, &weights);
    let step = step_test(&values, &weights, chi2_0);
    let drift = drift_test(&values, &weights, chi2_0);
    let verdict = verdict(step.as_ref(), drift.as_ref(), options.alpha);
    ParameterHistory {
        name: name.to_string(),
        values,
        sigmas,
        reference,
        reference_sigma: reference_var.sqrt(),
        z,
        first_alarm,
        step,
        drift,
        dispersion: chi2_0 / (t - 1) as f64,
        verdict,
    }
}

fn verdict(step: Option<&StepTest>, drift: Option<&DriftTest>, alpha: f64) -> Trend {
    let step_hit = step.filter(|s| s.p_value < 0.5 * alpha);
    let drift_hit = drift.filter(|d| d.p_value < 0.5 * alpha);
    match (step_hit, drift_hit) {
        (None, None) => Trend::Stable,
        (Some(_), None) => Trend::Step,
        (None, Some(_)) => Trend::Drift,
        (Some(s), Some(d)) => {
            // Both 1-dof likelihood ratios against the same null: the more significant after
            // the step's multiplicity correction (its free location would otherwise make a
            // step fit a drift's middle nearly as well).
            if s.p_value < d.p_value {
                Trend::Step
            } else {
                Trend::Drift
            }
        }
    }
}

/// The most likely single step and its Bonferroni-corrected likelihood-ratio p-value.
fn step_test(values: &[f64], weights: &[f64], chi2_0: f64) -> Option<StepTest> {
    let t = values.len();
    let mut best: Option<StepTest> = None;
    for k in 1..t {
        let (before, chi2_left) = weighted_mean(&values[..k], &weights[..k]);
        let (after, chi2_right) = weighted_mean(&values[k..], &weights[k..]);
        let residual = chi2_left + chi2_right;
        let statistic = (chi2_0 - residual).max(0.0);
        if best.as_ref().is_none_or(|b| statistic > b.statistic) {
            best = Some(StepTest {
                index: k,
                before,
                after,
                statistic,
                p_value: 0.0,
                residual_chi_square: residual,
            });
        }
    }
    best.map(|mut b| {
        b.p_value = ((t - 1) as f64 * chi2_sf(b.statistic, 1.0)).min(1.0);
        b
    })
}

/// The weighted least-squares slope on the time index and its chi-square(1) test.
fn drift_test(values: &[f64], weights: &[f64], chi2_0: f64) -> Option<DriftTest> {
    let times: Vec<f64> = (0..values.len()).map(|k| k as f64).collect();
    let (t_mean, stt) = weighted_mean(&times, weights);
    if stt <= 0.0 {
        return None;
    }
    let (x_mean, _) = weighted_mean(values, weights);
    let sxt: f64 = values
        .iter()
        .zip(&times)
        .zip(weights)
        .map(|((x, t), w)| w * (x - x_mean) * (t - t_mean))
        .sum();
    let slope = sxt / stt;
    let statistic = slope * slope * stt;
    Some(DriftTest {
        slope,
        slope_sigma: 1.0 / stt.sqrt(),
        statistic,
        p_value: chi2_sf(statistic, 1.0),
        residual_chi_square: (chi2_0 - statistic).max(0.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// A series of `t` values with unit sigma around `truth(k)`.
    fn series(t: usize, truth: impl Fn(usize) -> f64, rng: &mut StdRng) -> (Vec<f64>, Vec<f64>) {
        let values = (0..t)
            .map(|k| {
                let e: f64 = StandardNormal.sample(rng);
                truth(k) + e
            })
            .collect();
        (values, vec![1.0; t])
    }

    fn analyse(values: Vec<f64>, sigmas: Vec<f64>, alpha: f64) -> ParameterHistory {
        let options = HistoryOptions { alpha, baseline: 1 };
        let z = normal_two_sided_critical(alpha / (values.len() - 1) as f64);
        analyse_parameter("x", values, sigmas, &options, z)
    }

    /// Stable series of 12: the verdict's and the sequential alarm's false-alarm rates are at
    /// most alpha (Bonferroni bounds) within 3 binomial sigmas over 2000 series, at 5%; the
    /// step test alone, being conservative, stays above alpha / 3 (it is not vacuous).
    #[test]
    fn stable_series_raise_at_most_alpha_false_alarms() {
        let mut rng = StdRng::seed_from_u64(21);
        let n = 2000;
        let alpha = 0.05;
        let (mut verdicts, mut alarms, mut steps) = (0, 0, 0);
        for _ in 0..n {
            let (v, s) = series(12, |_| 5.0, &mut rng);
            let h = analyse(v, s, alpha);
            verdicts += usize::from(h.verdict != Trend::Stable);
            alarms += usize::from(h.first_alarm.is_some());
            steps += usize::from(h.step.unwrap().p_value < alpha);
        }
        let bound = alpha + 3.0 * (alpha * (1.0 - alpha) / n as f64).sqrt();
        let (v, a, s) = (
            verdicts as f64 / n as f64,
            alarms as f64 / n as f64,
            steps as f64 / n as f64,
        );
        assert!(v < bound && a < bound && s < bound, "{v} {a} {s}");
        assert!(s > alpha / 3.0, "step test never alarms: {s}");
    }

    /// A 5 sigma step after calibration 6 of 12: found as a step at index 6 in at least 95%
    /// of 500 series (its LR noncentrality is 25 * 6 * 6 / 12 = 75, far above the 1% level's
    /// ~13), and the sequential alarm's median delay is 0 (|z| > 3.32 limit with a mean of
    /// 5 / sqrt(2) = 3.54 sigmas: it fires at the first calibration after the step about
    /// half the time, within 2 in most series).
    #[test]
    fn a_step_is_found_where_it_is() {
        let mut rng = StdRng::seed_from_u64(22);
        let n = 500;
        let (mut found, mut at, mut delays) = (0, 0, Vec::new());
        for _ in 0..n {
            let (v, s) = series(12, |k| if k >= 6 { 5.0 } else { 0.0 }, &mut rng);
            let h = analyse(v, s, 0.01);
            found += usize::from(h.verdict == Trend::Step);
            at += usize::from(h.step.as_ref().unwrap().index == 6);
            if let Some(k) = h.first_alarm {
                delays.push(k as i64 - 6);
            }
        }
        assert!(found as f64 / n as f64 > 0.95, "found {found}");
        assert!(at as f64 / n as f64 > 0.8, "located {at}");
        delays.sort_unstable();
        let early = delays.iter().filter(|d| **d < 0).count();
        // Before the step the alarm is a false one: at most alpha of the series.
        assert!(early as f64 / n as f64 <= 0.01 + 3.0 * (0.01f64 * 0.99 / n as f64).sqrt());
        let late: Vec<_> = delays.iter().filter(|d| **d >= 0).collect();
        assert!(
            *late[late.len() / 2] <= 1,
            "median delay {}",
            late[late.len() / 2]
        );
    }

    /// A linear drift of 0.5 sigma per calibration over 12 (slope statistic
    /// 0.25 * 143 = 36 on average, far above the 0.5% level's 7.9) is called a drift, not a
    /// step, in at least 90% of 500 series.
    #[test]
    fn a_drift_is_called_a_drift() {
        let mut rng = StdRng::seed_from_u64(23);
        let n = 500;
        let mut drift = 0;
        for _ in 0..n {
            let (v, s) = series(12, |k| 0.5 * k as f64, &mut rng);
            drift += usize::from(analyse(v, s, 0.01).verdict == Trend::Drift);
        }
        assert!(drift as f64 / n as f64 > 0.9, "drift {drift}");
    }

    /// Dispersion is the chi-square per dof: about 1 for right sigmas, about 4 when they are
    /// half the scatter.
    #[test]
    fn dispersion_measures_understated_sigmas() {
        let mut rng = StdRng::seed_from_u64(24);
        let (v, _) = series(400, |_| 0.0, &mut rng);
        let right = analyse(v.clone(), vec![1.0; 400], 0.01).dispersion;
        let half = analyse(v, vec![0.5; 400], 0.01).dispersion;
        // chi2(399) / 399 has sd sqrt(2 / 399) = 0.071.
        assert!(
            (right - 1.0).abs() < 0.21 && (half - 4.0).abs() < 0.85,
            "{right} {half}"
        );
    }
}
