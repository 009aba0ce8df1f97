//! Generic RANSAC with MSAC scoring and local optimisation (LO-RANSAC).
//!
//! An [`Estimator`] supplies minimal solvers, residuals and a least-squares refit; [`ransac`]
//! draws minimal samples, scores every candidate by the truncated quadratic (MSAC) cost
//! `sum_i min(r_i^2, threshold^2)`, and whenever a sample beats the best model so far, refits on
//! its inliers until the score stops improving (the LO step). The number of iterations adapts
//! to the best inlier ratio `w`: `k = log(1 - confidence) / log(1 - w^m)` for samples of size
//! `m`, bounded by `min_iterations` and `max_iterations`.
//!
//! Sampling uses an internal SplitMix64 generator, so results are reproducible given the seed
//! on every platform and without depending on `rand`.

use crate::error::{check_count, degenerate, invalid, Result};

/// A model family that RANSAC can fit.
pub trait Estimator {
    /// The fitted model.
    type Model: Clone;
    /// Size of a minimal sample.
    fn min_samples(&self) -> usize;
    /// Number of data items; samples index into `0..num_data()`.
    fn num_data(&self) -> usize;
    /// All models consistent with the minimal sample (empty when the sample is degenerate).
    fn estimate(&self, sample: &[usize]) -> Vec<Self::Model>;
    /// Residual of item `index` under `model`, as a distance in the units of
    /// [`RansacOptions::threshold`] (not squared). Non-finite residuals count as outliers.
    fn residual(&self, model: &Self::Model, index: usize) -> f64;
    /// Refit on all inliers (least squares); default: estimate on them and keep the first
    /// model. `None` when the refit fails; RANSAC then keeps `model`.
    fn refine(&self, model: &Self::Model, inliers: &[usize]) -> Option<Self::Model> {
        let _ = model;
        self.estimate(inliers).into_iter().next()
    }
}

/// Settings of [`ransac`].
#[derive(Clone, Debug)]
pub struct RansacOptions {
    /// Inlier threshold on the residual (same units as [`Estimator::residual`]), > 0.
    pub threshold: f64,
    /// Probability, in (0, 1), of having drawn at least one all-inlier sample when stopping.
    pub confidence: f64,
    /// Hard cap on the number of samples drawn (>= 1).
    pub max_iterations: usize,
    /// Samples drawn at least, whatever the inlier ratio.
    pub min_iterations: usize,
    /// Seed of the sampler; equal seeds give equal results.
    pub seed: u64,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            threshold: 1.0,
            confidence: 0.999,
            max_iterations: 10_000,
            min_iterations: 10,
            seed: 0x5eed_c011_1ea2,
        }
    }
}

impl RansacOptions {
    /// Checks the threshold, confidence and iteration bounds.
    pub fn validate(&self) -> Result<()> {
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(invalid(format!(
                "RansacOptions::threshold must be finite and > 0, got {}",
                self.threshold
            )));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(invalid(format!(
                "RansacOptions::confidence must be in (0, 1), got {}",
                self.confidence
            )));
        }
        if self.max_iterations == 0 || self.min_iterations > self.max_iterations {
            return Err(invalid(format!(
                "RansacOptions needs 1 <= max_iterations and min_iterations <= max_iterations, \
                 got min {} max {}",
                self.min_iterations, self.max_iterations
            )));
        }
        Ok(())
    }
}

/// Result of [`ransac`].
#[derive(Clone, Debug)]
pub struct RansacReport<M> {
    /// The best model, after local optimisation.
    pub model: M,
    /// `inliers[i]` is true when item `i` has residual below the threshold under `model`.
    pub inliers: Vec<bool>,
    /// Number of `true` entries in `inliers`.
    pub num_inliers: usize,
    /// Samples drawn.
    pub iterations: usize,
}

/// Most refits per LO step; refits stop earlier as soon as the score stops improving.
const MAX_LO_STEPS: usize = 5;

/// Robustly fits `estimator`'s model; see the module documentation.
///
/// Errors: invalid options, fewer data than `min_samples`, a zero `min_samples`, or no sample
/// producing a model with at least `min_samples` inliers.
pub fn ransac<E: Estimator>(
    estimator: &E,
    options: &RansacOptions,
) -> Result<RansacReport<E::Model>> {
    options.validate()?;
    let m = estimator.min_samples();
    let n = estimator.num_data();
    if m == 0 {
        return Err(invalid("Estimator::min_samples must be at least 1"));
    }
    check_count(n, m)?;
    let scorer = Scorer {
        estimator,
        threshold_sq: options.threshold * options.threshold,
    };
    let mut rng = SplitMix64::new(options.seed);
    let mut pool: Vec<usize> = (0..n).collect();
    let mut best: Option<Scored<E::Model>> = None;
    let mut required = options.max_iterations;
    let mut iterations = 0;
    while iterations
        < options
            .max_iterations
            .min(required.max(options.min_iterations))
    {
        iterations += 1;
        let sample = rng.sample(&mut pool, m);
        for model in estimator.estimate(sample) {
            let candidate = scorer.score(model);
            if best.as_ref().is_none_or(|b| candidate.cost < b.cost) {
                let improved = scorer.local_optimise(candidate);
                required = required_iterations(improved.num_inliers, n, m, options.confidence);
                best = Some(improved);
            }
        }
    }
    let best = best.filter(|b| b.num_inliers >= m).ok_or_else(|| {
        degenerate(format!(
            "RANSAC found no model with at least {m} inliers in {iterations} samples; \
                 raise the threshold or check the data"
        ))
    })?;
    let num_inliers = best.num_inliers;
    Ok(RansacReport {
        inliers: scorer.inlier_mask(&best.model),
        model: best.model,
        num_inliers,
        iterations,
    })
}

/// Samples needed to draw an all-inlier sample with probability `confidence`.
fn required_iterations(inliers: usize, n: usize, m: usize, confidence: f64) -> usize {
    let w = inliers as f64 / n as f64;
    let p_good = w.powi(i32::try_from(m).unwrap_or(i32::MAX));
    if p_good >= 1.0 {
        return 0;
    }
    let k = (1.0 - confidence).ln() / (-p_good).ln_1p();
    if k.is_finite() && k >= 0.0 {
        // Saturating conversion: huge k means "as many as allowed".
        k.ceil().min(usize::MAX as f64) as usize
    } else {
        usize::MAX
    }
}

struct Scored<M> {
    model: M,
    cost: f64,
    num_inliers: usize,
}

struct Scorer<'a, E: Estimator> {
    estimator: &'a E,
    threshold_sq: f64,
}

impl<E: Estimator> Scorer<'_, E> {
    fn is_inlier(&self, residual: f64) -> bool {
        residual.is_finite() && residual * residual < self.threshold_sq
    }

    fn score(&self, model: E::Model) -> Scored<E::Model> {
        let mut cost = 0.0;
        let mut num_inliers = 0;
        for i in 0..self.estimator.num_data() {
            let r = self.estimator.residual(&model, i);
            if self.is_inlier(r) {
                cost += r * r;
                num_inliers += 1;
            } else {
                cost += self.threshold_sq;
            }
        }
        Scored {
            model,
            cost,
            num_inliers,
        }
    }

    fn inlier_indices(&self, model: &E::Model) -> Vec<usize> {
        (0..self.estimator.num_data())
            .filter(|&i| self.is_inlier(self.estimator.residual(model, i)))
            .collect()
    }

    fn inlier_mask(&self, model: &E::Model) -> Vec<bool> {
        (0..self.estimator.num_data())
            .map(|i| self.is_inlier(self.estimator.residual(model, i)))
            .collect()
    }

    /// Refits on the inliers while that lowers the MSAC cost.
    fn local_optimise(&self, mut best: Scored<E::Model>) -> Scored<E::Model> {
        for _ in 0..MAX_LO_STEPS {
            let inliers = self.inlier_indices(&best.model);
            if inliers.len() < self.estimator.min_samples() {
                break;
            }
            let Some(refit) = self.estimator.refine(&best.model, &inliers) else {
                break;
            };
            let scored = self.score(refit);
            if scored.cost < best.cost {
                best = scored;
            } else {
                break;
            }
        }
        best
    }
}

/// SplitMix64 (Steele, Lea, Flood 2014): tiny, fast, and good enough for sampling.
struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..bound` (bound > 0), by Lemire's multiply-shift; its bias
    /// (< bound / 2^64) is irrelevant for sampling.
    fn below(&mut self, bound: usize) -> usize {
        let wide = u128::from(self.next_u64()) * bound as u128;
        (wide >> 64) as usize
    }

    /// `m` distinct indices by a partial Fisher-Yates shuffle of `pool` (kept a permutation).
    fn sample<'p>(&mut self, pool: &'p mut [usize], m: usize) -> &'p [usize] {
        let n = pool.len();
        let m = m.min(n);
        for i in 0..m {
            let j = i + self.below(n - i);
            pool.swap(i, j);
        }
        &pool[..m]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GeomError;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// Line `n . p = d` with unit normal `n`.
    #[derive(Clone, Debug)]
    struct Line {
        normal: [f64; 2],
        offset: f64,
    }

    struct LineEstimator {
        points: Vec<[f64; 2]>,
    }

    /// Total least squares: the normal is the direction of least spread of the points.
    fn fit_line(points: &[[f64; 2]]) -> Option<Line> {
        let n = points.len() as f64;
        let (mx, my) = points
            .iter()
            .fold((0.0, 0.0), |(a, b), p| (a + p[0], b + p[1]));
        let (mx, my) = (mx / n, my / n);
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in points {
            let (dx, dy) = (p[0] - mx, p[1] - my);
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        }
        // Direction of largest spread at angle a with tan(2a) = 2 sxy / (sxx - syy).
        let a = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        if sxx + syy == 0.0 {
            return None;
        }
        let normal = [-a.sin(), a.cos()];
        Some(Line {
            normal,
            offset: normal[0] * mx + normal[1] * my,
        })
    }

    impl Estimator for LineEstimator {
        type Model = Line;
        fn min_samples(&self) -> usize {
            2
        }
        fn num_data(&self) -> usize {
            self.points.len()
        }
        fn estimate(&self, sample: &[usize]) -> Vec<Line> {
            let pts: Vec<[f64; 2]> = sample.iter().map(|&i| self.points[i]).collect();
            fit_line(&pts).into_iter().collect()
        }
        fn residual(&self, line: &Line, i: usize) -> f64 {
            let p = self.points[i];
            (line.normal[0] * p[0] + line.normal[1] * p[1] - line.offset).abs()
        }
    }

    /// y = 0.5 x + 1 for x in [0, 10], with sigma noise normal to it, plus uniform outliers.
    fn line_data(seed: u64, n_in: usize, n_out: usize, sigma: f64) -> (Vec<[f64; 2]>, Vec<bool>) {
        let mut rng = StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).unwrap();
        let normal = [-0.5 / 1.25f64.sqrt(), 1.0 / 1.25f64.sqrt()];
        let mut pts = Vec::new();
        let mut truth: Vec<bool> = Vec::new();
        for i in 0..(n_in + n_out) {
            if i % 5 < 2 && truth.iter().filter(|t| !**t).count() < n_out {
                pts.push([rng.random_range(0.0..10.0), rng.random_range(-5.0..10.0)]);
                truth.push(false);
            } else {
                let x: f64 = rng.random_range(0.0..10.0);
                let e = noise.sample(&mut rng);
                pts.push([x + e * normal[0], 0.5 * x + 1.0 + e * normal[1]]);
                truth.push(true);
            }
        }
        (pts, truth)
    }

    #[test]
    fn line_with_40_percent_outliers() {
        let sigma = 0.05;
        let (points, truth) = line_data(21, 60, 40, sigma);
        assert_eq!(truth.iter().filter(|t| !**t).count(), 40);
        let est = LineEstimator {
            points: points.clone(),
        };
        let options = RansacOptions {
            threshold: 3.0 * sigma,
            ..RansacOptions::default()
        };
        let report = ransac(&est, &options).unwrap();
        // Slope error of a TLS fit on 60 points with x uniform on [0, 10]: standard error
        // sigma / sqrt(sum (x - mean)^2) ~ 0.05 / sqrt(60 * 100 / 12) = 2.2e-3 in angle; allow
        // 4 of those (outliers within the band could add a little, they are rare).
        let angle = report.model.normal[1].atan2(-report.model.normal[0]);
        let true_angle = 1.0f64.atan2(-(-0.5));
        let angle_err = (angle - true_angle)
            .abs()
            .min((angle - true_angle + std::f64::consts::PI).abs());
        let angle_err = angle_err.min((angle - true_angle - std::f64::consts::PI).abs());
        assert!(angle_err < 4.0 * 2.2e-3, "angle error {angle_err}");
        // A true inlier lies beyond 3 sigma with probability 0.27%, so ~0.16 of 60 are missed;
        // an outlier falls inside the +-3 sigma band (width 0.3 in a 15-high box) with
        // probability ~2%, so ~0.8 of 40 are accepted. Allow a few of each.
        let missed = truth
            .iter()
            .zip(&report.inliers)
            .filter(|(t, r)| **t && !**r)
            .count();
        let false_pos = truth
            .iter()
            .zip(&report.inliers)
            .filter(|(t, r)| !**t && **r)
            .count();
        assert!(missed <= 2, "missed {missed}");
        assert!(false_pos <= 4, "false positives {false_pos}");
        assert_eq!(
            report.num_inliers,
            report.inliers.iter().filter(|b| **b).count()
        );
        // With w = 0.6 and m = 2, log(0.001)/log(1 - 0.36) = 16 samples suffice.
        assert!(report.iterations < 100, "{} iterations", report.iterations);
    }

    #[test]
    fn same_seed_same_result_and_other_seed_still_works() {
        let (points, _) = line_data(22, 30, 20, 0.05);
        let est = LineEstimator { points };
        let options = RansacOptions {
            threshold: 0.15,
            ..RansacOptions::default()
        };
        let a = ransac(&est, &options).unwrap();
        let b = ransac(&est, &options).unwrap();
        assert_eq!(a.inliers, b.inliers);
        assert_eq!(a.iterations, b.iterations);
        assert_eq!(a.model.offset, b.model.offset);
        let c = ransac(
            &est,
            &RansacOptions {
                seed: 99,
                ..options
            },
        )
        .unwrap();
        assert!((c.num_inliers as i64 - a.num_inliers as i64).abs() <= 2);
    }

    #[test]
    fn errors_for_bad_options_and_too_little_data() {
        let est = LineEstimator {
            points: vec![[0.0, 0.0]],
        };
        assert!(matches!(
            ransac(&est, &RansacOptions::default()),
            Err(GeomError::TooFewPoints { needed: 2, got: 1 })
        ));
        let est = LineEstimator {
            points: vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]],
        };
        for bad in [
            RansacOptions {
                threshold: 0.0,
                ..RansacOptions::default()
            },
            RansacOptions {
                threshold: f64::NAN,
                ..RansacOptions::default()
            },
            RansacOptions {
                confidence: 1.0,
                ..RansacOptions::default()
            },
            RansacOptions {
                max_iterations: 0,
                min_iterations: 0,
                ..RansacOptions::default()
            },
        ] {
            assert!(matches!(
                ransac(&est, &bad),
                Err(GeomError::InvalidInput { .. })
            ));
        }
        // All-identical points give no model at all.
        let est = LineEstimator {
            points: vec![[1.0, 1.0]; 5],
        };
        assert!(matches!(
            ransac(&est, &RansacOptions::default()),
            Err(GeomError::Degenerate { .. })
        ));
    }

    #[test]
    fn sampler_draws_distinct_indices_uniformly() {
        let mut rng = SplitMix64::new(5);
        let mut pool: Vec<usize> = (0..10).collect();
        let mut counts = [0usize; 10];
        for _ in 0..10_000 {
            let s = rng.sample(&mut pool, 3).to_vec();
            assert!(s[0] != s[1] && s[1] != s[2] && s[0] != s[2]);
            for i in s {
                counts[i] += 1;
            }
        }
        // Each index is drawn with probability 0.3: mean 3000, sd sqrt(10000 * 0.3 * 0.7) = 46.
        for c in counts {
            assert!((c as f64 - 3000.0).abs() < 5.0 * 46.0, "{counts:?}");
        }
    }

    #[test]
    fn required_iterations_formula() {
        assert_eq!(required_iterations(10, 10, 4, 0.99), 0);
        // w = 0.5, m = 2: ln(0.01) / ln(0.75) = 16.01 -> 17.
        assert_eq!(required_iterations(5, 10, 2, 0.99), 17);
        assert_eq!(required_iterations(0, 10, 2, 0.99), usize::MAX);
    }
}
