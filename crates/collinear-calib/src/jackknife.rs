//! The image-level covariance of the intrinsics: a leave-one-image-out jackknife.
//!
//! The formal covariance `sigma0^2 (J^T J)^-1` treats every corner as an independent
//! measurement. Errors shared by the corners of one image (board flex, a per-image detection
//! bias, lighting) are not independent: they average down over images, not over corners, and
//! the formal covariance understates them. The jackknife measures the scatter that whole
//! images cause. With `n` posed images, `theta_i` the intrinsics re-adjusted without image `i`
//! (warm-started from the full solution: same model, same free parameters, same cleaned
//! observations, same weighting and board warp; no model choice or snooping inside),
//!
//! `C_jack = (n - 1) / n sum_i (theta_i - mean)(theta_i - mean)^T`.
//!
//! For a smooth estimator of independent images `C_jack` estimates the covariance of the full
//! solution whatever the error within an image; when the corners' errors are independent and
//! sigma0 is right it agrees with the formal covariance. Its rank is at most `n - 1`, and each
//! variance has about `n - 1` degrees of freedom, so it is noisy: it is reported per parameter
//! as `ratio = sigma_jack / sigma_formal`, and [`understated_limit`] is the largest ratio a
//! correct formal covariance gives with probability `1 - alpha` (derivation and the Monte
//! Carlo check in docs/compare.md).

use collinear_geom::distribution::chi2_quantile;
use collinear_geom::LmOptions;
use collinear_io::{CorrelationMatrix, ImageLevelCovariance, ObservationSet, TargetField, Warning};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::refine::{refine_core, RefineSetup, Weighting};
use crate::{CalibError, Calibration, Result};

/// Fewest posed images for a jackknife: below it the `n - 1` degrees of freedom of its
/// variances make it too noisy to say anything.
pub const MIN_JACKKNIFE_IMAGES: usize = 6;

/// Probability that a correct formal covariance raises the `covariance-understated` warning.
pub const UNDERSTATED_ALPHA: f64 = 0.01;

/// Multiplier of the chi-square quantile in [`understated_limit`], from the Monte Carlo of
/// docs/compare.md: a jackknife variance scatters more than chi-square(n - 1) / (n - 1)
/// (its pseudo-values are not Gaussian), which the chi-square quantile alone does not allow.
pub const JACKKNIFE_SCATTER_FACTOR: f64 = 2.3;

/// The largest jackknife / formal sigma ratio, over `num_params` parameters, that a correct
/// formal covariance exceeds with probability about `alpha`, for `num_images` images: each
/// ratio^2 is taken as chi-square(n - 1) / (n - 1), with a Bonferroni split of `alpha` over the
/// parameters, `sqrt(chi2_quantile(1 - alpha / p, n - 1) / (n - 1))`, times
/// [`JACKKNIFE_SCATTER_FACTOR`].
pub fn understated_limit(num_images: usize, num_params: usize, alpha: f64) -> f64 {
    let dof = num_images.saturating_sub(1).max(1) as f64;
    let p = num_params.max(1) as f64;
    JACKKNIFE_SCATTER_FACTOR * (chi2_quantile(1.0 - alpha / p, dof) / dof).sqrt()
}

/// The jackknife covariance of the free intrinsics of `calibration` (model indices `free`,
/// increasing) from its `observations` (the cleaned ones it used) on `target`.
pub(crate) fn jackknife_covariance(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    lm: &LmOptions,
) -> Result<(Vec<usize>, DMatrix<f64>, usize)> {
    let posed: Vec<usize> = (0..calibration.cam_from_target.len())
        .filter(|&i| calibration.cam_from_target[i].is_some())
        .collect();
    if posed.len() < MIN_JACKKNIFE_IMAGES {
        return Err(CalibError::TooFewImages {
            usable: posed.len(),
            total: observations.images.len(),
            needed: MIN_JACKKNIFE_IMAGES,
            hint: "the image-level (jackknife) covariance re-calibrates without each image in turn"
                .into(),
        });
    }
    let free: Vec<usize> = (0..calibration.param_sigmas.len())
        .filter(|&i| calibration.param_sigmas[i] > 0.0)
        .collect();
    let setup = RefineSetup {
        free_intrinsics: free.clone(),
        fx_from_fy: None,
        board_warp: calibration.board_warp.map(|e| e.warp),
        weighting,
        lm,
    };
    let replicates: Vec<Result<DVector<f64>>> = posed
        .par_iter()
        .map(|&left_out| {
            let mut poses = calibration.cam_from_target.clone();
            poses[left_out] = None;
            let refit = refine_core(
                observations,
                target,
                calibration.camera.clone(),
                &poses,
                &setup,
            )?
            .calibration;
            Ok(DVector::from_iterator(
                free.len(),
                free.iter().map(|&i| refit.camera.params[i]),
            ))
        })
        .collect();
    let replicates = replicates.into_iter().collect::<Result<Vec<_>>>()?;
    let n = replicates.len();
    let mean = replicates
        .iter()
        .fold(DVector::zeros(free.len()), |sum, t| sum + t)
        / n as f64;
    let mut covariance = DMatrix::zeros(free.len(), free.len());
    for t in &replicates {
        let d = t - &mean;
        covariance += &d * d.transpose();
    }
    covariance *= (n as f64 - 1.0) / n as f64;
    Ok((free, covariance, n))
}

/// The result file's image-level covariance of `calibration`, and the
/// `covariance-understated` warning when its largest ratio to the formal sigmas exceeds
/// [`understated_limit`].
pub(crate) fn image_level_covariance(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    lm: &LmOptions,
) -> Result<(ImageLevelCovariance, Option<Warning>)> {
    let (free, covariance, n) =
        jackknife_covariance(observations, target, calibration, weighting, lm)?;
    let names = calibration.camera.model.param_names();
    let sd: Vec<f64> = (0..free.len())
        .map(|a| covariance[(a, a)].max(0.0).sqrt())
        .collect();
    let ratios: Vec<f64> = free
        .iter()
        .zip(&sd)
        .map(|(&i, s)| s / calibration.param_sigmas[i])
        .collect();
    let (worst, max_ratio) =
        ratios
            .iter()
            .copied()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (k, r)| {
                if r > best.1 {
                    (k, r)
                } else {
                    best
                }
            });
    let limit = understated_limit(n, free.len(), UNDERSTATED_ALPHA);
    let by_name = |values: &[f64]| -> serde_json::Map<String, serde_json::Value> {
        free.iter()
            .zip(values)
            .map(|(&i, v)| (names[i].to_string(), serde_json::Value::from(*v)))
            .collect()
    };
    let correlations = CorrelationMatrix {
        names: free.iter().map(|&i| names[i].to_string()).collect(),
        values: (0..free.len())
            .flat_map(|a| (0..free.len()).map(move |b| (a, b)))
            .map(|(a, b)| {
                let denominator = sd[a] * sd[b];
                if a == b {
                    1.0
                } else if denominator > 0.0 {
                    covariance[(a, b)] / denominator
                } else {
                    0.0
                }
            })
            .collect(),
    };
    let worst_name = names[free[worst]].to_string();
    let warning = (max_ratio > limit).then(|| Warning {
        code: "covariance-understated".into(),
        message: format!(
            "the formal covariance understates the scatter between images: leaving out one image at a time moves {worst_name} by {max_ratio:.2} times its formal sigma (limit {limit:.2}: a correct covariance exceeds it with probability {UNDERSTATED_ALPHA} for {n} images and {} parameters); ratios {}",
            free.len(),
            free.iter()
                .zip(&ratios)
                .map(|(&i, r)| format!("{} {r:.2}", names[i]))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        remedy: "errors shared by the corners of one image (a flexing or non-flat board, per-image detection bias, motion blur, lighting) are not in the formal sigmas; compare uses the image-level covariance the file carries; check the board's flatness and rigidity and the detections of the images with the largest residuals".into(),
    });
    Ok((
        ImageLevelCovariance {
            method: format!(
                "leave-one-image-out jackknife over the {n} posed images, each replicate warm-started from the full solution with the same model, free parameters, weighting and observations; covariance (n - 1) / n sum (theta_i - mean)(theta_i - mean)^T"
            ),
            num_images: n,
            sigmas: by_name(&sd),
            correlations,
            ratio_to_formal: by_name(&ratios),
            max_ratio,
            max_ratio_parameter: worst_name,
            limit,
            limit_alpha: UNDERSTATED_ALPHA,
        },
        warning,
    ))
}
