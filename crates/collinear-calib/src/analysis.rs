//! The analysis of a finished calibration, as the result file reports it: per-point residuals,
//! correlations, the sigma0 test, projection uncertainty, capture diagnostics with warnings,
//! cross-validation, and for psc the model table and the rejected observations.
//!
//! sigma0 and its test. The weighted modes ("psc", "joint") divide every residual by its
//! a priori sigma, so their sigma0 is relative (1 when the sigmas are right) and is tested
//! against 1. The unit-weighted "opencv" mode reports sigma0 in pixels; it is tested against
//! [`AnalysisOptions::sigma_px`]. The test needs an a priori sigma stated by someone: when
//! neither the options (or psc's options) nor any observation give one, the 1 px the weights
//! fall back on is a placeholder, and testing sigma0 against it would only say that corners are
//! not measured to 1 px; then there is no test (and no warning), and the report says so.

use collinear_geom::LmOptions;
use collinear_io::{
    CalibrationResult, CorrelationMatrix, ImageGrid, ObservationSet, PointResidual,
    ProjectionUncertainty, RejectedRecord, TargetField, Warning,
};

use crate::compare::projection_difference_at_distance;
use crate::crossval::cross_validate;
use crate::diagnostics::{capture_diagnostics, DiagnosticsOptions};
use crate::jackknife::{image_level_covariance, MIN_JACKKNIFE_IMAGES};
use crate::random::SplitMix64;
use crate::refine::{linearise, refine_core, RefineSetup, Weighting};
use crate::stats::sigma0_test;
use crate::uncertainty::{
    calibration_uncertainty, calibration_uncertainty_at_distance, centre_displacement,
    UNCERTAINTY_GRID,
};
use crate::verdict::{noisy_images_warning, verdict};
use crate::{projection_difference, CalibError, Calibration, PscCalibration, Result};

/// What to analyse and how.
#[derive(Clone, Debug)]
pub struct AnalysisOptions {
    /// Grid (columns, rows) of the projection uncertainty and the cross-validation difference.
    pub grid: (usize, usize),
    /// A priori standard deviation of observations without their own, pixels. For "opencv"
    /// mode it is what sigma0 is tested against; for the weighted modes it is the default
    /// weight of the cross-validation halves (psc results carry their own).
    pub sigma_px: Option<f64>,
    /// Significance level of the sigma0 test and the cross-validation range.
    pub alpha: f64,
    /// Calibrate disjoint halves and compare them.
    pub cross_validation: bool,
    /// Re-calibrate without each image in turn for the image-level (jackknife) covariance
    /// ([`crate::jackknife`]), and warn when the formal one understates it.
    pub image_level: bool,
    /// Thresholds of the capture diagnostics.
    pub diagnostics: DiagnosticsOptions,
    /// Number of Monte Carlo re-calibrations that check the projection uncertainty (0: none):
    /// the fitted model's exact projections get fresh Gaussian noise of the a posteriori
    /// level (sigma0 times each observation's sigma), are re-adjusted from the solution, and
    /// the rms of their projection differences to it (rotation fitted, per coordinate) goes to
    /// `monte_carlo_rms_px`. Its own scatter is about 0.5 sqrt(2 / (runs nu)) relative, nu a
    /// few (the focal length dominates), so 30-50 runs check the prediction to ~10%.
    pub monte_carlo_runs: usize,
    /// Seed of the Monte Carlo noise.
    pub monte_carlo_seed: u64,
    /// Range from the camera centre (target units) of the points whose projection uncertainty
    /// is reported; `None`: points at infinity. At a finite distance the camera centre's
    /// uncertainty relative to the boards (the poses' covariance, mapped through them as mrcal
    /// does) adds to the intrinsics', with the rotation still fitted
    /// ([`crate::projection_uncertainty_at_distance`]); the Monte Carlo check then applies the
    /// same definition to each re-calibration. The covariance then comes from the fixed-board
    /// problem linearised at the solution (the problem the Monte Carlo check re-adjusts): with
    /// an estimated target (psc's target estimation) it leaves out the target points'
    /// uncertainty, and an OpenCV fx = a fy tie is treated as two free focal lengths.
    pub uncertainty_distance: Option<f64>,
    pub lm: LmOptions,
}

impl Default for AnalysisOptions {
    fn default() -> Self {
        AnalysisOptions {
            grid: UNCERTAINTY_GRID,
            sigma_px: None,
            alpha: 0.05,
            cross_validation: true,
            image_level: true,
            diagnostics: DiagnosticsOptions::default(),
            monte_carlo_runs: 0,
            monte_carlo_seed: 1,
            uncertainty_distance: None,
            lm: LmOptions::default(),
        }
    }
}

impl AnalysisOptions {
    fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(CalibError::InvalidInput(format!("AnalysisOptions: {what}")));
        if self.grid.0 < 2 || self.grid.1 < 2 {
            return bad("the grid needs at least 2 x 2 cells");
        }
        if let Some(s) = self.sigma_px {
            if !(s.is_finite() && s > 0.0) {
                return bad("sigma_px must be positive");
            }
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return bad("alpha must be in (0, 1)");
        }
        if let Some(d) = self.uncertainty_distance {
            if !(d.is_finite() && d > 0.0) {
                return bad("uncertainty_distance must be a positive number of target units (leave it unset for points at infinity)");
            }
        }
        Ok(())
    }
}

/// The full result of a psc calibration: the chosen model's analysis on the cleaned
/// observations, plus the model table and the rejected observations.
pub fn analyse_psc(
    observations: &ObservationSet,
    target: &TargetField,
    psc: &PscCalibration,
    options: &AnalysisOptions,
) -> Result<CalibrationResult> {
    options.validate()?;
    let mut used = observations.clone();
    for r in &psc.rejected {
        if let Some(image) = used.images.get_mut(r.image_index) {
            image.points.retain(|p| p.id != r.id);
        }
    }
    let default_sigma_px = psc.sigma_px.unwrap_or(1.0);
    let stated = psc.sigma_px.is_some() || has_point_sigmas(observations);
    let mut result = analyse(
        Observed {
            measured: observations,
            used: &used,
        },
        psc.target.as_ref().unwrap_or(target),
        &psc.calibration,
        Weighting::PerObservation { default_sigma_px },
        "psc",
        stated.then_some(1.0),
        options,
    )?;
    result.models_tried = psc
        .model_table
        .iter()
        .enumerate()
        .map(|(i, t)| t.to_record(i == psc.chosen))
        .collect();
    result.model_choice = psc.chosen_reason.clone();
    result.board_warp = psc
        .board_warp_test
        .as_ref()
        .map(|t| t.to_record(psc.calibration.board_warp.as_ref()));
    result.estimated_points = psc
        .target
        .as_ref()
        .map_or_else(Vec::new, |t| t.points.clone());
    // A kept warp is also a warning, since it says the target is not what its file describes.
    if let Some(test) = psc.board_warp_test.as_ref().filter(|t| t.kept) {
        let units = &target.units;
        let warp = psc.calibration.board_warp.unwrap_or(test.estimate);
        result.warnings.push(Warning {
            code: "board-warp".into(),
            message: format!(
                "the board is not flat: estimated sag x_sag = {:.4} +- {:.4} {units}, y_sag = {:.4} +- {:.4} {units} (mrcal's parabolic warp along the target's +z; {:.4} {units} at the centre), test value {:.1} > {:.1}; the calibration estimates it",
                warp.warp.x_sag,
                warp.sigmas[0],
                warp.warp.y_sag,
                warp.sigmas[1],
                warp.warp.x_sag + warp.warp.y_sag,
                test.test_value,
                test.critical_value,
            ),
            remedy: "nothing is needed for a bow; for other deformations or a misprinted board estimate the target points (--estimate-target), and mount the board on a flat rigid backing".into(),
        });
    }
    if let Some(test) = psc.board_warp_test.as_ref().filter(|t| t.not_reproduced()) {
        result.warnings.push(Warning {
            code: "board-not-flat-irregular".into(),
            message: format!(
                "the board deviates from flat, but not as a sag both halves of the images agree on; it was not estimated: {}",
                test.describe(&target.units)
            ),
            remedy: "check that the board is flat and rigid, or estimate its points (--estimate-target) if it cannot be made flat".into(),
        });
    }
    result.rejected = psc
        .rejected
        .iter()
        .map(|r| RejectedRecord {
            image: r.image.clone(),
            id: r.id,
            observed_px: observations
                .images
                .get(r.image_index)
                .and_then(|image| image.points.iter().find(|p| p.id == r.id))
                .map_or([f64::NAN; 2], |p| [p.u, p.v]),
            residual_px: r.residual_px,
            test_value: r.test_value,
            critical_value: psc.critical_value,
        })
        .collect();
    Ok(result)
}

/// The result of any calibration of camera 0 of `observations` on `target`: `mode` is
/// "opencv" (unit weights, sigma0 in pixels), or "psc" / "joint" (weighted by the a priori
/// sigmas, `options.sigma_px` or 1 px where an observation has none).
pub fn analyse_calibration(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    mode: &str,
    options: &AnalysisOptions,
) -> Result<CalibrationResult> {
    options.validate()?;
    let (weighting, a_priori) = match mode {
        "opencv" => (Weighting::Unit, options.sigma_px.unwrap_or(1.0)),
        "psc" | "joint" => (
            Weighting::PerObservation {
                default_sigma_px: options.sigma_px.unwrap_or(1.0),
            },
            1.0,
        ),
        other => {
            return Err(CalibError::InvalidInput(format!(
                "unknown calibration mode \"{other}\": use opencv, psc or joint"
            )))
        }
    };
    // OpenCV's unit weights ignore per-point sigmas: only an explicit sigma is its a priori.
    let stated = options.sigma_px.is_some() || (mode != "opencv" && has_point_sigmas(observations));
    analyse(
        Observed {
            measured: observations,
            used: observations,
        },
        target,
        calibration,
        weighting,
        mode,
        stated.then_some(a_priori),
        options,
    )
}

/// Whether any observation carries its own a priori sigma.
fn has_point_sigmas(observations: &ObservationSet) -> bool {
    observations
        .images
        .iter()
        .flat_map(|image| &image.points)
        .any(|p| p.sigma_px.is_some())
}

fn default_sigma(weighting: Weighting) -> f64 {
    match weighting {
        Weighting::PerObservation { default_sigma_px } => default_sigma_px,
        Weighting::Unit => 1.0,
    }
}

/// The observations of an adjustment: those `measured`, and those `used` after psc's
/// rejections (the same set in the least-squares modes).
#[derive(Clone, Copy)]
struct Observed<'a> {
    measured: &'a ObservationSet,
    used: &'a ObservationSet,
}

/// The result of `calibration` on the observations it used.
fn analyse(
    observed: Observed,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    mode: &str,
    a_priori: Option<f64>,
    options: &AnalysisOptions,
) -> Result<CalibrationResult> {
    let Observed { measured, used } = observed;
    let mut result = calibration.to_result(used, &target.units);
    result.mode = mode.to_string();
    fill_residuals(used, target, calibration, weighting, &mut result)?;
    result.correlations = Some(correlation_matrix(calibration));
    let test = a_priori
        .filter(|_| calibration.redundancy > 0)
        .map(|a_priori| {
            sigma0_test(
                calibration.sigma0,
                calibration.redundancy,
                a_priori,
                options.alpha,
            )
        })
        .transpose()?;

    let (cols, rows) = options.grid;
    let mut uncertainty_warning = None;
    let map = match options.uncertainty_distance {
        None => calibration_uncertainty(calibration, cols, rows),
        Some(d) => {
            calibration_uncertainty_at_distance(used, target, calibration, weighting, d, cols, rows)
        }
    };
    match map {
        Ok(map) => {
            result.projection_uncertainty = Some(ProjectionUncertainty {
                distance: options.uncertainty_distance.unwrap_or(0.0),
                method: match options.uncertainty_distance {
                    None => "intrinsics covariance (marginal over the poses) propagated to the projection of points at infinity, with the best-fitting rotation of the camera frame over the grid removed (as projection_difference with fit_rotation); camera_frame_rms_px keeps it".into(),
                    Some(_) => "joint covariance of the intrinsics and the camera centre's displacement relative to the boards (mean over the images of the perturbed poses applied to the nominal ones, as mrcal) propagated to the projection of points at this range along the rays, with the best-fitting rotation of the camera frame over the grid removed; camera_frame_rms_px is the intrinsics' part alone without the rotation removed".into(),
                },
                grid: ImageGrid {
                    cols,
                    rows,
                    values: map.sigma_px.clone(),
                },
                rms_px: map.rms_px,
                max_px: map.max_px,
                monte_carlo_rms_px: (options.monte_carlo_runs > 0)
                    .then(|| monte_carlo_rms(used, target, calibration, weighting, options))
                    .transpose()?,
                camera_frame_rms_px: Some(map.camera_frame_rms_px),
            })
        }
        Err(e) => {
            uncertainty_warning = Some(Warning {
                code: "projection-uncertainty-skipped".into(),
                message: format!("the projection uncertainty could not be computed: {e}"),
                remedy: "check the lens model: it must be valid (one-to-one) over the image"
                    .into(),
            })
        }
    }

    let (diagnostics, mut warnings) = capture_diagnostics(
        used,
        target,
        calibration,
        test.as_ref(),
        &options.diagnostics,
    );
    warnings.extend(uncertainty_warning);
    result.diagnostics = Some(diagnostics);
    result.sigma0_test = test;

    if options.cross_validation {
        match cross_validate(
            used,
            target,
            calibration,
            weighting,
            options.grid,
            options.alpha,
            &options.lm,
        ) {
            Ok(run) => {
                if let (Some(false), Some([_, hi])) = (run.consistent, run.expected_range_px) {
                    if run.rms_px > hi {
                        warnings.push(Warning {
                            code: "cross-validation".into(),
                            message: format!(
                                "the two halves of the images disagree by {:.3} px rms over the image, more than their uncertainties allow ({:.3} px predicted, up to {hi:.3} px expected at alpha {})",
                                run.rms_px,
                                run.predicted_rms_px.unwrap_or(f64::NAN),
                                options.alpha
                            ),
                            remedy: "try a lens model with more terms, check that the target is flat and rigid (or estimate its points), and check the a priori sigmas".into(),
                        });
                    }
                }
                let full_px = result.projection_uncertainty.as_ref().map(|u| u.rms_px);
                warnings.extend(uninformative_cross_validation(
                    run.predicted_rms_px,
                    full_px,
                ));
                result.cross_validation = Some(run);
            }
            Err(e) => warnings.push(Warning {
                code: "cross-validation-skipped".into(),
                message: format!("cross-validation was not possible: {e}"),
                remedy: "add images: each half of the capture must calibrate on its own".into(),
            }),
        }
    }
    if options.image_level {
        match image_level_covariance(used, target, calibration, weighting, &options.lm) {
            Ok((covariance, warning)) => {
                result.image_level = Some(covariance);
                warnings.extend(warning);
            }
            Err(e) => warnings.push(Warning {
                code: "image-level-covariance-skipped".into(),
                message: format!("the image-level (jackknife) covariance was not computed: {e}"),
                remedy: format!(
                    "it needs at least {MIN_JACKKNIFE_IMAGES} posed images, each of which the others can do without"
                ),
            }),
        }
    }
    warnings.extend(noisy_images_warning(measured, target, calibration));
    result.warnings = warnings;
    result.verdict = Some(verdict(measured, used, target, calibration, &result));
    Ok(result)
}

/// How far (rms ratio) the halves' predicted difference may exceed what the full set's own
/// precision implies before the cross-validation is called uninformative.
const UNINFORMATIVE_FACTOR: f64 = 3.0;

/// A warning when the halves' predicted difference (`predicted_px`, from their own
/// covariances) is more than [`UNINFORMATIVE_FACTOR`] times what the full set implies: each
/// half has about half the data, so about twice the full set's covariance, and the difference
/// of two halves four times it, an rms of 2 `full_px` (the full set's rms projection sigma over
/// the image). A half whose own covariance is far larger does not determine the model alone
/// (a valley its adjustment wandered along), and the verdict's cross-validation check, judged
/// against that prediction, then has no power.
fn uninformative_cross_validation(
    predicted_px: Option<f64>,
    full_px: Option<f64>,
) -> Option<Warning> {
    let (predicted, full) = (predicted_px?, full_px?);
    let implied = 2.0 * full;
    (predicted > UNINFORMATIVE_FACTOR * implied).then(|| Warning {
        code: "cross-validation-uninformative".into(),
        message: format!(
            "the cross-validation cannot judge this result: the halves' own covariances predict {predicted:.3} px between them, where the full set's precision implies {implied:.3} px; a half alone does not determine the lens model, so the halves' agreement says little"
        ),
        remedy: "use a lens model with fewer terms (psc chooses among them), or add views so that each half determines the model".into(),
    })
}

/// A small deterministic normal generator (splitmix64 and Box-Muller) for the Monte Carlo
/// check, so that the library needs no random-number dependency.
struct Normal {
    random: SplitMix64,
    spare: Option<f64>,
}

impl Normal {
    fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let (u1, u2) = (self.random.uniform(), self.random.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let (sin, cos) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * sin);
        r * cos
    }
}

/// The Monte Carlo check of [`AnalysisOptions::monte_carlo_runs`]: per-coordinate rms over the
/// grid and the runs of the projection difference (rotation fitted) between each
/// re-calibration and the solution; at [`AnalysisOptions::uncertainty_distance`], of points at
/// that range moved by the camera centre's displacement the re-calibrated poses give.
fn monte_carlo_rms(
    used: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    options: &AnalysisOptions,
) -> Result<f64> {
    let lin = linearise(
        used,
        target,
        calibration,
        &[],
        default_sigma(weighting),
        false,
    )?;
    let free: Vec<usize> = (0..calibration.param_sigmas.len())
        .filter(|&i| calibration.param_sigmas[i] > 0.0)
        .collect();
    let setup = RefineSetup {
        free_intrinsics: free,
        fx_from_fy: None,
        // Each sample re-estimates the board warp, as the calibration did.
        board_warp: calibration.board_warp.map(|e| e.warp),
        weighting,
        lm: &options.lm,
    };
    let mut index = std::collections::HashMap::with_capacity(lin.keys.len());
    for (k, key) in lin.keys.iter().enumerate() {
        index.insert(*key, k);
    }
    let mut normal = Normal {
        random: SplitMix64::new(options.monte_carlo_seed),
        spare: None,
    };
    let (cols, rows) = options.grid;
    let (mut sum_sq, mut count) = (0.0, 0usize);
    for _ in 0..options.monte_carlo_runs {
        let mut sample = used.clone();
        for (image_index, image) in sample.images.iter_mut().enumerate() {
            for p in &mut image.points {
                let Some(&k) = index.get(&(image_index, p.id)) else {
                    continue;
                };
                let sigma = lin.sigma_px[k];
                let (ru, rv) = (lin.residuals[2 * k], lin.residuals[2 * k + 1]);
                if !(ru.is_finite() && rv.is_finite()) {
                    continue;
                }
                // projected = observed + r sigma; noise at the a posteriori level.
                let noise = match weighting {
                    Weighting::PerObservation { .. } => calibration.sigma0 * sigma,
                    Weighting::Unit => calibration.sigma0,
                };
                p.u = lin.observed_px[k].x + ru * sigma + noise * normal.sample();
                p.v = lin.observed_px[k].y + rv * sigma + noise * normal.sample();
            }
        }
        let refit = refine_core(
            &sample,
            target,
            calibration.camera.clone(),
            &calibration.cam_from_target,
            &setup,
        )?
        .calibration;
        let d = match options.uncertainty_distance {
            None => projection_difference(&calibration.camera, &refit.camera, cols, rows, true)?,
            Some(distance) => {
                let offset =
                    centre_displacement(&calibration.cam_from_target, &refit.cam_from_target)
                        .ok_or_else(|| {
                            CalibError::Undetermined(
                                "a Monte Carlo re-calibration kept none of the poses".into(),
                            )
                        })?;
                projection_difference_at_distance(
                    &calibration.camera,
                    &refit.camera,
                    cols,
                    rows,
                    distance,
                    offset,
                )?
            }
        };
        sum_sq += d.differences_px.iter().map(|x| x * x).sum::<f64>();
        count += d.differences_px.len();
    }
    Ok((sum_sq / count.max(1) as f64 / 2.0).sqrt())
}

/// Every used observation's residual (observed - projected, pixels), per image.
fn fill_residuals(
    used: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    result: &mut CalibrationResult,
) -> Result<()> {
    let lin = linearise(
        used,
        target,
        calibration,
        &[],
        default_sigma(weighting),
        false,
    )?;
    for (k, &(image, id)) in lin.keys.iter().enumerate() {
        let sigma = lin.sigma_px[k];
        let (ru, rv) = (lin.residuals[2 * k], lin.residuals[2 * k + 1]);
        if let Some(record) = result.images.get_mut(image) {
            record.residuals.push(PointResidual {
                id,
                observed_px: [lin.observed_px[k].x, lin.observed_px[k].y],
                residual_px: [-ru * sigma, -rv * sigma],
            });
        }
    }
    Ok(())
}

/// The correlation matrix of the estimated (not held) intrinsics.
fn correlation_matrix(calibration: &Calibration) -> CorrelationMatrix {
    let names = calibration.camera.model.param_names();
    let free: Vec<usize> = (0..names.len())
        .filter(|&i| calibration.param_sigmas[i] > 0.0)
        .collect();
    let values = free
        .iter()
        .flat_map(|&i| free.iter().map(move |&j| (i, j)))
        .map(|(i, j)| calibration.correlations[(i, j)])
        .collect();
    CorrelationMatrix {
        names: free.iter().map(|&i| names[i].to_string()).collect(),
        values,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cross_validation_predicted_far_beyond_the_full_set_is_uninformative() {
        // EuRoC cam0 with opencv8: the halves predicted 1158 px, the full set 0.146 px.
        let w = uninformative_cross_validation(Some(1158.0), Some(0.146)).unwrap();
        assert_eq!(w.code, "cross-validation-uninformative");
        // sourishg right with kb-k1: 0.73 px predicted, 0.25 px over the image.
        assert!(uninformative_cross_validation(Some(0.73), Some(0.25)).is_none());
        // At the factor: 3 x 2 x full.
        assert!(uninformative_cross_validation(Some(5.9), Some(1.0)).is_none());
        assert!(uninformative_cross_validation(Some(6.1), Some(1.0)).is_some());
        assert!(uninformative_cross_validation(None, Some(1.0)).is_none());
    }
}
