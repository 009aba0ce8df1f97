//! Lens-model selection for a network, and the image residuals of an adjusted network.
//!
//! Every candidate Brown model is adjusted with [`adjust_network`] and reported
//! ([`ModelTrial`]): sigma0, redundancy, AIC = m ln(r^T r / m) + 2 n and
//! BIC = m ln(r^T r / m) + n ln m (m normalised residuals, including the control priors,
//! r^T r = sigma0^2 * redundancy, n = m - redundancy unknowns), t = value / sigma of each additional parameter (beyond c, x0, y0), and the largest
//! |correlation| of the intrinsics. The rule is the one `collinear_calib::calibrate_psc`
//! documents for planar targets ([`ModelRule`]): a candidate is *acceptable* when its model
//! is one-to-one over the image (`collinear_calib::first_pixel_without_ray`; required only
//! when the candidate with the most parameters is), every group of
//! its additional parameters is significant (`collinear_calib::group_significance` > the rule's
//! `t_critical`: a single term's |t|, a group's Wald statistic at the same p-value; each K_i alone,
//! P1 P2 one group, B1 B2 one group) and it passes the binned radial residual test of paper
//! 001 (`collinear_calib::radial_residual_bins`, psc's bins and factor: no bin's mean radial
//! residual beyond 3 standard errors); among the acceptable candidates the smallest value of
//! the rule's criterion (AIC by default) wins; when none is acceptable, the smallest among the
//! candidates the one-to-one requirement leaves (any candidate when it leaves none), and the
//! reason says so.
//!
//! Brown's shear B2 is estimated only when, in the fit with the largest candidate (the
//! cleaning one when the data are snooped), it moves the observations by at least the noise
//! (`collinear_calib::ShearTest`, psc's rule); otherwise every candidate with B2 is adjusted
//! again with B2 held at 0, from its own free solution, and tested without it. Parameters
//! held fixed (`fixed_parameters`, or B2 so held) are not t-tested: a held term is no
//! evidence against a candidate.

use collinear_calib::{
    first_pixel_without_ray, fold_note, is_rational, pick_candidate, radial_residual_bins,
    radial_verdict, strongest_correlation, t_values, InformationCriterion, ModelRule, ModelTrial,
    Pick, PscOptions, RadialBin, ShearTest, TermTests,
};
use std::collections::{HashMap, HashSet};

use collinear_camera::{Camera, LensModel};
use collinear_geom::Rigid3;
use collinear_io::ImageObservations;
use collinear_solve::Loss;
use nalgebra::{DMatrix, Vector2, Vector3};

use crate::error::{camera as camera_err, NetworkError, Result};
use crate::network::{
    adjust_network, poses_in_input_order, NetworkInput, NetworkOptions, NetworkResult,
};
use crate::snooping::{NetworkRejection, SnoopingReport};

/// The radial test of `result` on its image `residuals`: bins and whether it passed, with the
/// worst bin in words.
fn radial_test(
    result: &NetworkResult,
    residuals: &[NetworkResidual],
) -> (Vec<RadialBin>, bool, String) {
    let psc = PscOptions::default();
    let pp_indices = result.camera.model.principal_point_indices();
    let pp = Vector2::new(
        result.camera.params[pp_indices[0]],
        result.camera.params[pp_indices[1]],
    );
    let samples = residuals.iter().map(|r| (r.observed_px, r.residual_px));
    let bins = radial_residual_bins(pp, samples, psc.radial_bins);
    let (passed, note) = radial_verdict(&bins, psc.radial_factor);
    (bins, passed, note)
}

/// The result of [`select_network_model`]: every trial, the chosen one and its adjustment.
#[derive(Clone, Debug)]
pub struct NetworkSelection {
    pub trials: Vec<ModelTrial>,
    /// Index of the chosen trial.
    pub chosen: usize,
    /// Why it was chosen, in words.
    pub reason: String,
    /// The adjustment with the chosen model.
    pub result: NetworkResult,
    /// Whether B2 was held at 0 (`None` when the fit it is decided on, the cleaning one or
    /// else the largest candidate's, has no B2, and when the camera or B2 is held anyway).
    pub shear_test: Option<ShearTest>,
}

/// The table row of `model`'s adjustment `result`; the `fixed` parameters are not tested.
fn trial_of(
    model: LensModel,
    result: &NetworkResult,
    input: &NetworkInput,
    t_critical: f64,
    fixed: &[String],
) -> ModelTrial {
    let names = model.param_names();
    let m = result.summary.num_residuals;
    let rss = result.sigma0 * result.sigma0 * result.redundancy as f64;
    let n = m.saturating_sub(result.redundancy);
    let extra: Vec<usize> = model
        .distortion_indices()
        .into_iter()
        .filter(|&i| !fixed.iter().any(|f| f == names[i]))
        .collect();
    let t_values = t_values(&result.camera, &result.intrinsics_sigma, &extra);
    let correlations = result.intrinsics_correlations();
    let term_correlations = correlations
        .as_ref()
        .map(|rho| DMatrix::from_fn(extra.len(), extra.len(), |a, b| rho[(extra[a], extra[b])]));
    let terms = TermTests::new(
        &t_values,
        term_correlations.as_ref(),
        t_critical,
        is_rational(&model),
    );
    let max_correlation = correlations
        .as_ref()
        .and_then(|rho| strongest_correlation(&names, rho));
    let residuals: Vec<NetworkResidual> = result
        .image_residuals(input)
        .into_iter()
        .flatten()
        .collect();
    let rms_px = if residuals.is_empty() {
        0.0
    } else {
        (residuals
            .iter()
            .map(|r| r.residual_px.norm_squared())
            .sum::<f64>()
            / residuals.len() as f64)
            .sqrt()
    };
    let (radial_bins, radial_test_passed, radial_note) = radial_test(result, &residuals);
    let fold = first_pixel_without_ray(&result.camera);
    let note = match fold {
        Some(px) => format!("{}; {radial_note}; {}", fold_note(&px), terms.note),
        None => format!("{radial_note}; {}", terms.note),
    };
    ModelTrial {
        model,
        num_intrinsics: names.len(),
        sigma0: Some(result.sigma0),
        redundancy: result.redundancy,
        rms_px,
        aic: InformationCriterion::Aic.value(m, rss, n),
        bic: InformationCriterion::Bic.value(m, rss, n),
        t_values,
        added_terms: Vec::new(),
        terms_significant: terms.significant,
        max_correlation,
        radial_bins,
        radial_test_passed,
        one_to_one: fold.is_none(),
        image_sigma_px: None,
        acceptable: false,
        note,
    }
}

/// Adjusts the network with every model of `candidates` (Brown models; `options.model` is
/// replaced by each in turn, `options.fixed_parameters` applies to the candidates that have
/// them, an `options.initial_camera` is carried into each candidate's model by parameter
/// name) and picks one by the rule of the module documentation.
///
/// With `options.snooping` the data are snooped once, before the trials, with the candidate
/// with the most parameters (as `collinear_calib::calibrate_psc` cleans with its largest
/// model), and every candidate is then adjusted without snooping on the cleaned observations;
/// the chosen result carries that cleaning's `rejected` list and `snooping` report, and its
/// warnings.
///
/// Errors: no candidates, a `rule` whose `t_critical` is not positive, snooping failing with every candidate,
/// or every candidate failing (the error of the first is returned, since the input, not the
/// model, is then at fault).
pub fn select_network_model(
    input: &NetworkInput,
    options: &NetworkOptions,
    candidates: &[LensModel],
    rule: &ModelRule,
) -> Result<NetworkSelection> {
    if candidates.is_empty() {
        return Err(NetworkError::InvalidInput(
            "no candidate lens models to choose from".into(),
        ));
    }
    if let Some(problem) = rule.problem() {
        return Err(NetworkError::InvalidInput(problem));
    }
    // Snooping once, with the largest candidate (a too small model leaves systematic
    // residuals that the tests would take for gross errors), then every candidate on the
    // cleaned observations without it, so that all are compared on the same data.
    let cleaning = if options.snooping {
        Some(clean(input, options, candidates)?)
    } else {
        None
    };
    let cleaned_input = cleaning
        .as_ref()
        .map(|c| without(input, &c.rejected, c.snooping.as_ref()));
    let trial_input = cleaned_input.as_ref().unwrap_or(input);
    // The candidates start from the cleaning fit, which is close to each of their solutions.
    let trial_options = cleaning.as_ref().map_or_else(
        || options.clone(),
        |c| started_from(options, &c.result, trial_input),
    );
    let Trials {
        mut trials,
        mut results,
        mut first_error,
    } = adjust_candidates(
        trial_input,
        &trial_options,
        candidates,
        cleaning.as_ref(),
        rule,
        false,
    )?;
    // Brown's shear is estimated only where it matters (`ShearTest`, as psc decides it), on
    // the fit with the largest candidate, the cleaning one where the data were snooped; not
    // when the camera or B2 is held anyway.
    let shear_free = !options.hold_camera && !options.fixed_parameters.iter().any(|f| f == "B2");
    let reference = match &cleaning {
        Some(c) => Some(&c.result),
        // The first of the largest, as `clean` picks it.
        None => trials
            .iter()
            .zip(&results)
            .filter_map(|(t, r)| Some((t.num_intrinsics, r.as_ref()?)))
            .rev()
            .max_by_key(|(n, _)| *n)
            .map(|(_, r)| r),
    };
    let shear_test = reference
        .filter(|_| shear_free)
        .and_then(|r| shear_test(r, trial_input));
    if shear_test.is_some_and(|t| t.held) {
        // Each candidate with B2 again, held at 0, from its own free solution: a start from
        // the control alone can fail where the cleaning fit was reused (module notes).
        for (i, &model) in candidates.iter().enumerate() {
            if !model.param_names().contains(&"B2") {
                continue;
            }
            let Some(free) = results[i].as_ref() else {
                continue;
            };
            let held_options = started_from(options, free, trial_input);
            let held = adjust_candidates(trial_input, &held_options, &[model], None, rule, true)?;
            if let (Some(trial), Some(result)) = (
                held.trials.into_iter().next(),
                held.results.into_iter().next(),
            ) {
                trials[i] = trial;
                results[i] = result;
            }
            if let Some(e) = held.first_error {
                first_error.get_or_insert(e);
            }
        }
    }
    // A fold inside the image disqualifies only when the largest candidate, the most flexible
    // fit, has none: then the data do not ask for it.
    let fold_disqualifies = trials
        .iter()
        .filter(|t| t.sigma0.is_some())
        .max_by_key(|t| t.num_intrinsics)
        .is_some_and(|t| t.one_to_one);
    for t in &mut trials {
        t.acceptable = t.sigma0.is_some()
            && t.terms_significant
            && t.radial_test_passed
            && (t.one_to_one || !fold_disqualifies);
    }
    let criterion = rule.criterion;
    let pick = pick_candidate(
        &trials,
        |t| t.sigma0.is_some(),
        |t| t.score(criterion),
        |t| t.acceptable,
        |t| t.one_to_one || !fold_disqualifies,
    );
    let (chosen, reason) = match pick {
        Some(Pick::Acceptable(i)) => (
            i,
            format!(
                "{}: the smallest {} ({:.1}) among the candidates {}whose additional terms are all significant (|t| > {}) and that pass the radial test{}",
                trials[i].model.name(),
                criterion.name(),
                trials[i].score(criterion),
                if fold_disqualifies {
                    "that are one-to-one over the image, "
                } else {
                    ""
                },
                rule.t_critical,
                shear_sentence(shear_test.as_ref()),
            ),
        ),
        Some(Pick::Fallback(i)) => (
            i,
            format!(
                "{}: the smallest {} ({:.1}); no candidate is one-to-one over the image, has all its terms significant and passes the radial test, so the network may not determine the distortion well (add convergent and rolled images) or needs a larger lens model{}",
                trials[i].model.name(),
                criterion.name(),
                trials[i].score(criterion),
                shear_sentence(shear_test.as_ref()),
            ),
        ),
        None => {
            return Err(first_error.unwrap_or_else(|| {
                NetworkError::InvalidInput("every candidate model failed".into())
            }))
        }
    };
    let mut result = results[chosen].take().ok_or_else(|| {
        NetworkError::InvalidInput("the chosen candidate has no adjustment".into())
    })?;
    if let Some(c) = cleaning {
        // Every candidate started from the cleaning fit: how the network was first oriented
        // is the cleaning's.
        result.images_from_control = c.result.images_from_control;
        result.init_rounds = c.result.init_rounds;
        result.rejected = c.rejected;
        result.snooping = c.snooping;
        let mut warnings = c.warnings;
        warnings.append(&mut result.warnings);
        result.warnings = warnings;
    }
    Ok(NetworkSelection {
        trials,
        chosen,
        reason,
        result,
        shear_test,
    })
}

/// `options` started from the adjustment `from` of `input`: its camera (carried into each
/// candidate's model by [`candidate_options`]) and its poses, the user's where it has none.
/// A free network that scale bars scaled by s starts at its size before that (translations
/// divided by s: the same rays), so that each candidate's bar factor is measured from the
/// same size as the first adjustment's.
fn started_from(
    options: &NetworkOptions,
    from: &NetworkResult,
    input: &NetworkInput,
) -> NetworkOptions {
    let bar_factor = from
        .scale_bars
        .as_ref()
        .and_then(|b| b.scale.as_ref())
        .map_or(1.0, |s| s.factor);
    let unscaled = |mut pose: Rigid3| {
        pose.translation /= bar_factor;
        pose
    };
    let user_poses = options.initial_poses.as_deref().unwrap_or(&[]);
    let poses = poses_in_input_order(&from.images, input)
        .into_iter()
        .enumerate()
        .map(|(k, pose)| {
            pose.map(unscaled)
                .or_else(|| user_poses.get(k).copied().flatten())
        })
        .collect();
    NetworkOptions {
        initial_camera: Some(from.camera.clone()),
        initial_poses: Some(poses),
        warm_start: true,
        ..options.clone()
    }
}

/// The trials of [`adjust_candidates`], in the candidates' order.
struct Trials {
    trials: Vec<ModelTrial>,
    /// Each trial's adjustment; `None` where it failed.
    results: Vec<Option<NetworkResult>>,
    first_error: Option<NetworkError>,
}

/// The trials of `candidates` on `input` (snooping off). The `cleaning` candidate reuses its
/// snooped adjustment. With `hold_shear` every candidate holds B2 at 0.
fn adjust_candidates(
    input: &NetworkInput,
    options: &NetworkOptions,
    candidates: &[LensModel],
    cleaning: Option<&Cleaning>,
    rule: &ModelRule,
    hold_shear: bool,
) -> Result<Trials> {
    let mut trials = Vec::new();
    let mut results = Vec::new();
    let mut first_error = None;
    for &model in candidates {
        let mut candidate_options = candidate_options(options, model)?;
        if hold_shear {
            hold_at_zero(&mut candidate_options, "B2")?;
        }
        // The cleaning candidate's snooped adjustment ends in least squares on the cleaned
        // observations: it is this trial already. Re-adjusting it would also have to start
        // again from the control, which can fail when snooping dropped a control point (the
        // prague2016 fixed control with the camera held).
        let reused = cleaning.filter(|c| c.model == model).map(|c| {
            let mut r = c.result.clone();
            r.warnings.retain(|w| !w.contains("data snooping"));
            r
        });
        match reused.map_or_else(|| adjust_network(input, &candidate_options), Ok) {
            Ok(result) => {
                let mut trial = trial_of(
                    model,
                    &result,
                    input,
                    rule.t_critical,
                    &candidate_options.fixed_parameters,
                );
                if hold_shear {
                    trial.note = format!("B2 held at 0; {}", trial.note);
                }
                trials.push(trial);
                results.push(Some(result));
            }
            Err(e) => {
                trials.push(ModelTrial::unadjusted(
                    model,
                    format!(
                        "{}adjustment failed: {e}",
                        if hold_shear { "B2 held at 0; " } else { "" }
                    ),
                ));
                results.push(None);
                first_error.get_or_insert(e);
            }
        }
    }
    Ok(Trials {
        trials,
        results,
        first_error,
    })
}

/// `options` with the parameter `name` held at 0 (also in its initial camera).
fn hold_at_zero(options: &mut NetworkOptions, name: &str) -> Result<()> {
    if let Some(camera) = &mut options.initial_camera {
        if let Some(i) = camera.model.param_names().iter().position(|n| *n == name) {
            let mut params = camera.params.clone();
            params[i] = 0.0;
            *camera = Camera::new(camera.model, params, camera.image_size)
                .map_err(camera_err("start camera"))?;
        }
    }
    if !options.fixed_parameters.iter().any(|f| f == name) {
        options.fixed_parameters.push(name.to_string());
    }
    Ok(())
}

/// The [`ShearTest`] of an adjusted network on its image observations.
fn shear_test(result: &NetworkResult, input: &NetworkInput) -> Option<ShearTest> {
    let observations = result
        .image_residuals(input)
        .into_iter()
        .flatten()
        .map(|r| (r.observed_px.y, r.sigma_px));
    ShearTest::of(&result.camera, observations, result.sigma0)
}

/// ". " and the shear decision's sentence, or nothing.
fn shear_sentence(test: Option<&ShearTest>) -> String {
    test.map_or_else(String::new, |t| format!(". {}", t.describe()))
}

/// `options` for the candidate `model` (see [`select_network_model`]), snooping off; also
/// the halves' options of the cross-validation.
pub(crate) fn candidate_options(
    options: &NetworkOptions,
    model: LensModel,
) -> Result<NetworkOptions> {
    let names = model.param_names();
    let initial_camera = match &options.initial_camera {
        Some(c) => Some(carried_over(c, model)?),
        None => None,
    };
    Ok(NetworkOptions {
        model,
        initial_camera,
        fixed_parameters: options
            .fixed_parameters
            .iter()
            .filter(|n| names.contains(&n.as_str()))
            .cloned()
            .collect(),
        snooping: false,
        // Snooping ends in least squares on the cleaned observations; every candidate must be
        // fitted with that same cost for their sigma0 and criteria to compare.
        loss: if options.snooping {
            Loss::Trivial
        } else {
            options.loss
        },
        ..options.clone()
    })
}

/// The snooping of [`select_network_model`]: its rejections, report and warnings.
struct Cleaning {
    /// The candidate that cleaned, and its snooped adjustment.
    model: LensModel,
    result: NetworkResult,
    rejected: Vec<NetworkRejection>,
    snooping: Option<SnoopingReport>,
    warnings: Vec<String>,
}

/// Snooping with the candidate with the most parameters (the next largest when its
/// adjustment fails; the first error when every one fails).
fn clean(
    input: &NetworkInput,
    options: &NetworkOptions,
    candidates: &[LensModel],
) -> Result<Cleaning> {
    let mut order: Vec<LensModel> = candidates.to_vec();
    // Stable: among equally large candidates the first listed cleans.
    order.sort_by_key(|m| std::cmp::Reverse(m.num_params()));
    let mut first_error = None;
    for model in order {
        let cleaning_options = NetworkOptions {
            snooping: true,
            ..candidate_options(options, model)?
        };
        match adjust_network(input, &cleaning_options) {
            Ok(r) => {
                let warnings = r
                    .warnings
                    .iter()
                    .filter(|w| w.contains("data snooping"))
                    .map(|w| format!("{w} (snooping with {})", model.name()))
                    .collect();
                return Ok(Cleaning {
                    model,
                    rejected: r.rejected.clone(),
                    snooping: r.snooping.clone(),
                    warnings,
                    result: r,
                });
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    Err(first_error
        .unwrap_or_else(|| NetworkError::InvalidInput("no candidate lens models".into())))
}

/// `camera` as a camera of `model`, parameters carried over by name (c, cx, cy, K1.., P1, P2,
/// B1, B2 mean the same in every Brown model), those `camera` lacks zero.
fn carried_over(camera: &Camera, model: LensModel) -> Result<Camera> {
    let from = camera.model.param_names();
    let params = model
        .param_names()
        .iter()
        .map(|name| {
            from.iter()
                .position(|n| n == name)
                .map_or(0.0, |i| camera.params[i])
        })
        .collect();
    Camera::new(model, params, camera.image_size).map_err(camera_err("start camera"))
}

/// One image observation of an adjusted network and its residual.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkResidual {
    pub id: u32,
    /// Measured pixel, origin at the centre of the top-left pixel.
    pub observed_px: Vector2<f64>,
    /// Observed - projected, pixels.
    pub residual_px: Vector2<f64>,
    /// The observation's a priori standard deviation (its own, else the input's default), pixels.
    pub sigma_px: f64,
}

/// `input` without the `rejected` observations and those of the points snooping dropped.
fn without(
    input: &NetworkInput,
    rejected: &[NetworkRejection],
    snooping: Option<&SnoopingReport>,
) -> NetworkInput {
    let dropped: HashSet<u32> = snooping
        .map(|s| s.dropped_points.iter().copied().collect())
        .unwrap_or_default();
    // Ids are unique per image, so (image, id) names exactly one observation.
    let rejected: HashSet<(usize, u32)> = rejected.iter().map(|r| (r.image_index, r.id)).collect();
    let mut out = input.clone();
    for (i, image) in out.observations.images.iter_mut().enumerate() {
        image
            .points
            .retain(|p| !dropped.contains(&p.id) && !rejected.contains(&(i, p.id)));
    }
    out
}

impl NetworkResult {
    /// `input` (the input of this adjustment) without the observations data snooping
    /// removed: the rejected ones and those of the points it left out
    /// ([`SnoopingReport::dropped_points`]). Adjusting it with snooping off repeats the final
    /// least-squares adjustment; it is also the input for [`crate::correction_bundle`] with
    /// this result as the start.
    pub fn cleaned_input(&self, input: &NetworkInput) -> NetworkInput {
        without(input, &self.rejected, self.snooping.as_ref())
    }

    /// Residuals of every observation of `input` that the adjustment used (its image oriented,
    /// its point adjusted, not rejected by snooping), per adjusted image in
    /// [`NetworkResult::images`] order.
    pub fn image_residuals(&self, input: &NetworkInput) -> Vec<Vec<NetworkResidual>> {
        let adjusted: HashMap<u32, &Vector3<f64>> =
            self.points.iter().map(|a| (a.id, &a.xyz)).collect();
        let rejected: HashSet<(&str, u32)> = self
            .rejected
            .iter()
            .map(|r| (r.image.as_str(), r.id))
            .collect();
        let images: HashMap<&str, &ImageObservations> = input
            .observations
            .images
            .iter()
            .rev()
            .map(|i| (i.name.as_str(), i))
            .collect();
        self.images
            .iter()
            .map(|(name, cam_from_world)| {
                let Some(image) = images.get(name.as_str()) else {
                    return Vec::new();
                };
                image
                    .points
                    .iter()
                    .filter(|p| !rejected.contains(&(name.as_str(), p.id)))
                    .filter_map(|p| {
                        let xyz = adjusted.get(&p.id)?;
                        let projected = self.camera.project(&cam_from_world.apply(xyz)).ok()?;
                        let observed_px = Vector2::new(p.u, p.v);
                        Some(NetworkResidual {
                            id: p.id,
                            observed_px,
                            residual_px: observed_px - projected,
                            sigma_px: p.sigma_px.unwrap_or(input.default_sigma_px),
                        })
                    })
                    .collect()
            })
            .collect()
    }
}
