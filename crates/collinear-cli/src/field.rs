//! `collinear calibrate` with a 3D target field (`field3d` or `dot_field` geometry): the
//! photogrammetric network adjustment of collinear-network instead of the planar route.
//!
//! Control points fix the datum as surveyed (a point with sigmas is a weighted prior, one
//! without is held fixed), check points are estimated as free points and compared with their
//! surveyed coordinates only afterwards (after the similarity of the adjusted control onto the
//! surveyed), free points are estimated. The start comes from nothing but the image size and
//! the control (DLT or Zhang for the principal distance, PnP, triangulation: see
//! `collinear_network::init`). In psc mode the lens model is chosen among Brown candidates by
//! `collinear_network::select_network_model`; in joint mode `--model` is adjusted alone.
//! `--free-network` replaces the control datum by inner constraints, with the scale from the
//! scale bars. The analysis then mirrors the planar route's: cross-validation on two halves
//! (`collinear_network::cross_validate_network`), capture diagnostics, the sigma0 test and the
//! projection uncertainty.

use std::collections::HashSet;

use anyhow::{bail, Context};
use collinear_calib::{
    capture_diagnostics_of, network_verdict, projection_uncertainty, sigma0_test, AnalysisOptions,
    DiagnosedCamera, DiagnosticsOptions, PscOptions,
};
use collinear_camera::LensModel;
use collinear_io::{
    CalibratedImage, CalibrationResult, CameraRecord, CorrelationMatrix, CrossValidation,
    ImageGrid, PointResidual, PointRole, PoseRecord, ProjectionUncertainty, RejectedRecord,
    ScaleBarReport, TargetField, TargetGeometry, Warning,
};
use collinear_network::{
    cross_validate_network, poses_in_input_order, select_network_model, ControlUse, NetworkError,
    NetworkInput, NetworkOptions, NetworkResult, NetworkSelection, SnoopingTest, MIN_HALF_IMAGES,
};
use nalgebra::Vector2;

use crate::calibrate::{print_model_table, Inputs, Mode, ModelRow, Settings};

/// The field route's candidates: the Brown models of psc's planar default, in its order
/// (smallest first), so that both routes choose among the same models.
fn field_candidates() -> Vec<LensModel> {
    PscOptions::default()
        .candidates
        .into_iter()
        .filter(|m| matches!(m, LensModel::Brown { .. }))
        .collect()
}

/// Lens model of `--mode joint` on a field when `--model` is not given.
pub const FIELD_DEFAULT_MODEL: &str = "brown-k3-p";

/// Control points below which no start is possible: the DLT needs 6 non-coplanar ones in one
/// image, Zhang's focal constraints 4 coplanar ones in each of 2 images.
const MIN_CONTROL: usize = 4;

/// Whether `target` is a 3D field (its points listed with roles) rather than a planar board.
pub fn is_field(target: &TargetField) -> bool {
    matches!(
        target.geometry,
        TargetGeometry::Field3d | TargetGeometry::DotField { .. }
    )
}

/// Checks what the network adjustment cannot repair, with the fix: one camera, two images or
/// more, every observed id listed in the field, and enough control points unless the network
/// is free.
fn check_field_inputs(inputs: &Inputs, free_network: bool) -> anyhow::Result<()> {
    let (observations, target) = (&inputs.observations, &inputs.target);
    if observations.cameras.len() != 1 {
        bail!(
            "the observations list {} cameras; a field calibration calibrates one camera: keep the images of one camera",
            observations.cameras.len()
        );
    }
    if observations.images.len() < 2 {
        bail!(
            "{} image(s): a field calibration needs at least 2 images (better 8 or more, convergent and some rolled by 90 degrees)",
            observations.images.len()
        );
    }
    let listed: HashSet<u32> = target.points.iter().map(|p| p.id).collect();
    for image in &observations.images {
        if let Some(p) = image.points.iter().find(|p| !listed.contains(&p.id)) {
            bail!(
                "image \"{}\" measures point {} which the target {} does not list; add it to the target's points (role \"free\" if it was not surveyed) or remove the observation",
                image.name,
                p.id,
                inputs.target_spec
            );
        }
    }
    let control = target
        .points
        .iter()
        .filter(|p| p.role == PointRole::Control)
        .count();
    // A free network starts from the images alone (relative orientation).
    if free_network {
        return Ok(());
    }
    if control < MIN_CONTROL {
        bail!(
            "the target {} has {control} control point(s); a field calibration needs at least {MIN_CONTROL} (6 or more not in one plane for the DLT start), so mark more surveyed points \"control\", or adjust a free network (--free-network, with scale bars for the scale)",
            inputs.target_spec
        );
    }
    let observed: HashSet<u32> = observations
        .images
        .iter()
        .flat_map(|i| i.points.iter().map(|p| p.id))
        .collect();
    let seen_control = target
        .points
        .iter()
        .filter(|p| p.role == PointRole::Control && observed.contains(&p.id))
        .count();
    if seen_control < MIN_CONTROL {
        bail!(
            "only {seen_control} of the target's control points are measured in any image; at least {MIN_CONTROL} must be, so measure more control points, or adjust a free network (--free-network)"
        );
    }
    Ok(())
}

/// The candidates of psc mode, or the one model of joint mode (Brown models only).
fn field_models(settings: &Settings) -> anyhow::Result<Vec<LensModel>> {
    let name = match (settings.mode, settings.model.as_deref()) {
        (Mode::Opencv, _) => bail!(
            "--mode opencv is cv::calibrateCamera's planar method; a 3D field is calibrated with --mode psc (model chosen) or --mode joint --model brown-..."
        ),
        (Mode::Psc, None) => return Ok(field_candidates()),
        (_, Some(name)) => name,
        (Mode::Joint, None) => FIELD_DEFAULT_MODEL,
    };
    let model = LensModel::from_name(name)?;
    if !matches!(model, LensModel::Brown { .. }) {
        bail!(
            "--model {name}: a field calibration uses Brown models (brown-k<0..7>[-p][-b], e.g. {FIELD_DEFAULT_MODEL})"
        );
    }
    Ok(vec![model])
}

/// Choices that exist only on the field route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldSettings {
    /// Hold the camera at the start camera of the inputs (a PhotoModeler export's) instead of
    /// self-calibrating it: PhotoModeler's and DBAT's "Calibration: off".
    pub hold_camera: bool,
    /// Data snooping after the robust stage (on by default); off, every observation is
    /// adjusted, as PhotoModeler and DBAT do.
    pub snooping: bool,
    /// A free network (inner constraints), scaled by the target's scale bars when it has
    /// any; the control only starts it and is compared afterwards.
    pub free_network: bool,
}

impl Default for FieldSettings {
    fn default() -> Self {
        FieldSettings {
            hold_camera: false,
            snooping: true,
            free_network: false,
        }
    }
}

/// The Brown model a PhotoModeler camera is converted to (the start, and the held camera of
/// `--hold-camera`): its correction polynomial
/// (K1-K3 of the measured radius, P1, P2) and its non-square format (B1) inverted into the
/// distorting direction over the image, with two radial terms more than it has, because the
/// inverse of a cubic-in-r² correction needs higher powers.
pub const PM_CAMERA_MODEL: &str = "brown-k5-p-b";

/// Adjusts the field network and turns it into the calibration result the outputs are made
/// from (tables on stdout, progress on stderr).
pub fn calibrate_field(
    inputs: &Inputs,
    settings: &Settings,
    field: &FieldSettings,
) -> anyhow::Result<CalibrationResult> {
    check_field_inputs(inputs, field.free_network)?;
    let models = if field.hold_camera {
        if settings.model.is_some() || !settings.fix.is_empty() {
            bail!("--hold-camera holds every camera parameter at the export's values: leave out --model and --fix");
        }
        let Some((camera, source)) = &inputs.start_camera else {
            bail!("--hold-camera needs a camera to hold: give a PhotoModeler export (*-pmexport.txt) as --observations");
        };
        if source.contains("with square pixels") {
            bail!("--hold-camera: the export's pixels are not square ({source}); collinear holds PhotoModeler cameras with square pixels only, so self-calibrate instead");
        }
        eprintln!("holding {source}");
        vec![camera.model]
    } else {
        field_models(settings)?
    };
    if settings.estimate_target {
        bail!("--estimate-target is for planar boards; a field's free and check points are always estimated");
    }
    let input = NetworkInput {
        observations: inputs.observations.clone(),
        target: inputs.target.clone(),
        default_sigma_px: settings.sigma_px.unwrap_or(1.0),
    };
    let options = NetworkOptions {
        model: models[0],
        fixed_parameters: settings
            .fix
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(String::from)
            .collect(),
        control: if field.free_network {
            ControlUse::FreeNetwork
        } else {
            ControlUse::AsSurveyed
        },
        snooping: field.snooping,
        hold_camera: field.hold_camera,
        initial_camera: if field.hold_camera {
            inputs.start_camera.as_ref().map(|(c, _)| c.clone())
        } else {
            None
        },
        // A stated pixel sigma is a claim the w-test can use; the 1 px fallback is only a
        // relative weight, so the test then takes its scale from the data (tau).
        snooping_test: if settings.sigma_px.is_some() {
            SnoopingTest::Baarda
        } else {
            SnoopingTest::Tau
        },
        ..NetworkOptions::default()
    };
    eprintln!(
        "adjusting the field network ({} images, {} points, {} model{})...",
        input.observations.images.len(),
        input.observations.num_observations(),
        models.len(),
        if models.len() == 1 { "" } else { "s" }
    );
    let mut start_note = None;
    let cross_validation_options = options.clone();
    let rule = settings.model_rule;
    let selection = match select_network_model(&input, &options, &models, &rule) {
        Err(NetworkError::Initialisation(why)) if inputs.start_camera.is_some() => {
            let Some((camera, source)) = &inputs.start_camera else {
                bail!("cannot initialise the network: {why}");
            };
            eprintln!("the control alone gives no start ({why}); starting from {source}");
            start_note = Some(format!(
                "the control alone gave no start ({why}); the adjustment started from {source}"
            ));
            // The export's orientations start the images, where it gives them.
            let initial_poses = (!inputs.start_poses.is_empty())
                .then(|| poses_in_input_order(&inputs.start_poses, &input));
            let with_camera = NetworkOptions {
                initial_camera: Some(camera.clone()),
                ..options
            };
            // The export's orientation convention is not the same in every PhotoModeler
            // version: when its poses do not give a start (points behind a camera), the images
            // are resected from the start camera instead.
            let with_poses = NetworkOptions {
                initial_poses,
                ..with_camera.clone()
            };
            match select_network_model(&input, &with_poses, &models, &rule) {
                Ok(selection) => Ok(selection),
                Err(_) if with_poses.initial_poses.is_some() => {
                    eprintln!("the export's orientations give no start; resecting the images from its camera");
                    select_network_model(&input, &with_camera, &models, &rule)
                }
                Err(e) => Err(e),
            }
        }
        other => other,
    }
    .context("adjusting the field network")?;
    print_selection(&selection);
    let mut result = field_result(inputs, settings, &input, &selection)?;
    if settings.cross_validation && !field.hold_camera {
        eprintln!("cross-validating on two halves of the images...");
        match field_cross_validation(&input, &cross_validation_options, &selection) {
            Ok(cv) => {
                if cv.consistent == Some(false) {
                    result.warnings.push(Warning {
                        code: "cross-validation-inconsistent".into(),
                        message: format!(
                            "the two halves' cameras differ by rms {:.4} px, outside the {:.4}..{:.4} px their uncertainties predict",
                            cv.rms_px,
                            cv.expected_range_px.map_or(f64::NAN, |r| r[0]),
                            cv.expected_range_px.map_or(f64::NAN, |r| r[1])
                        ),
                        remedy: "look for a lens model that is too small, a point field that moved between images, or too optimistic pixel sigmas".into(),
                    });
                }
                result.cross_validation = Some(cv);
            }
            Err(w) => result.warnings.push(w),
        }
    }
    result.warnings.extend(scale_bar_warnings(
        &selection.result,
        &inputs.target,
        field.free_network,
    ));
    if let Some(note) = start_note {
        result.warnings.push(Warning {
            code: "network-start-camera".into(),
            message: note,
            remedy: "for a start from the image size alone, survey 6 or more control points off one plane, or take convergent, tilted images".into(),
        });
    }
    let observed: Vec<Vector2<f64>> = selection
        .result
        .image_residuals(&input)
        .into_iter()
        .flatten()
        .map(|r| r.observed_px)
        .collect();
    result.verdict = Some(network_verdict(
        &result,
        &selection.result.camera,
        &observed,
        selection.result.summary.termination.converged(),
        input.default_sigma_px,
    ));
    Ok(result)
}

fn print_selection(selection: &NetworkSelection) {
    println!("models tried:");
    let rows = selection
        .trials
        .iter()
        .enumerate()
        .map(|(i, t)| ModelRow::of(t, i == selection.chosen));
    print_model_table(rows);
    println!("chosen: {}", selection.reason);
    let r = &selection.result;
    println!(
        "{} images oriented ({} from control alone), {} points adjusted, {} image points; sigma0 {:.4}, redundancy {}",
        r.images.len(),
        r.images_from_control,
        r.points.len(),
        r.num_image_points,
        r.sigma0,
        r.redundancy
    );
    if let Some(snooping) = &r.snooping {
        println!(
            "data snooping ({:?} test, critical value {:.2}, {} rounds) rejected {} observations",
            snooping.test,
            snooping.critical_value,
            snooping.rounds,
            r.rejected.len()
        );
    }
    println!("{:<8} {:>16} {:>12}", "param", "value", "sigma");
    for (i, name) in r.camera.model.param_names().iter().enumerate() {
        let sigma = r.intrinsics_sigma[i];
        let sigma_text = if sigma > 0.0 {
            format!("{sigma:.3e}")
        } else {
            "fixed".into()
        };
        println!("{name:<8} {:>16.8} {sigma_text:>12}", r.camera.params[i]);
    }
    match &r.check {
        Some(c) if c.check_residuals.is_empty() => println!(
            "check points: none measured ({} control points fit the survey with rms {:.4})",
            c.num_control, c.control_rmse_3d
        ),
        Some(c) => println!(
            "check points: {} against {} control (control fit rms {:.4}): RMSE x {:.4}, y {:.4}, z {:.4}, 3D {:.4}{}{}",
            c.check_residuals.len(),
            c.num_control,
            c.control_rmse_3d,
            c.rmse_xyz[0],
            c.rmse_xyz[1],
            c.rmse_xyz[2],
            c.rmse_3d,
            c.predicted_rmse_xyz.map_or(String::new(), |p| format!(
                " (predicted 3D {:.4})",
                (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
            )),
            c.distance_stats.as_ref().map_or(String::new(), |d| format!(
                "; {} distances: MAE {:.4}, RMSE {:.4}, mean relative {:.2e}",
                d.count, d.mae, d.rmse, d.mean_relative
            ))
        ),
        None => println!("check points: none analysed (fewer than 3 adjusted control points)"),
    }
    if let Some(bars) = &r.scale_bars {
        print_scale_bars(bars);
    }
    for w in &r.warnings {
        println!("warning: {w}");
    }
}

fn print_scale_bars(report: &ScaleBarReport) {
    match &report.scale {
        Some(s) => println!(
            "scale bars: {} set the free network's scale, factor {:.8} +- {:.2e} (relative {:.2e})",
            report.bars.len(),
            s.factor,
            s.sigma,
            s.relative_sigma
        ),
        None => println!(
            "scale bars: {} check the control's scale",
            report.bars.len()
        ),
    }
    println!(
        "{:>8} {:>8} {:>14} {:>14} {:>11} {:>11} {:>7}",
        "from", "to", "calibrated", "adjusted", "residual", "sigma", "w"
    );
    for b in &report.bars {
        println!(
            "{:>8} {:>8} {:>14.4} {:>14.4} {:>11.4} {:>11.4} {:>7.2}",
            b.from,
            b.to,
            b.calibrated,
            b.adjusted,
            b.calibrated - b.adjusted,
            b.residual_sigma,
            b.normalised_residual
        );
    }
    if let (Some(chi2), Some(q)) = (report.chi_square, report.critical_value) {
        println!(
            "scale-bar test: chi-square {chi2:.2} on {} dof, 95% critical value {q:.2}: {}",
            report.dof,
            if chi2 <= q { "passed" } else { "FAILED" }
        );
    }
}

/// The warnings of the scale bars: a failed test, or a free network left without scale.
fn scale_bar_warnings(r: &NetworkResult, target: &TargetField, free_network: bool) -> Vec<Warning> {
    let mut out = Vec::new();
    match &r.scale_bars {
        Some(report) if report.passed == Some(false) => {
            let worst = report.bars.iter().max_by(|a, b| {
                a.normalised_residual
                    .abs()
                    .total_cmp(&b.normalised_residual.abs())
            });
            let suspect = match worst {
                Some(b) if report.dof > 1 || report.scale.is_none() => format!(
                    "; the largest |w| is bar {}-{} (w = {:.1}, residual {:.4})",
                    b.from,
                    b.to,
                    b.normalised_residual,
                    b.calibrated - b.adjusted
                ),
                _ => "; with two bars setting the scale either may be wrong (a third would tell)"
                    .into(),
            };
            out.push(Warning {
                code: "scale-bars-inconsistent".into(),
                message: format!(
                    "the scale bars disagree with {} beyond their sigmas (chi-square {:.2} on {} dof, critical {:.2}){suspect}",
                    if report.scale.is_some() { "each other" } else { "the control" },
                    report.chi_square.unwrap_or(f64::NAN),
                    report.dof,
                    report.critical_value.unwrap_or(f64::NAN)
                ),
                remedy: "check the bars' end-point ids and calibrated lengths, and that their sigmas are not too small".into(),
            });
        }
        Some(report) if report.scale.is_some() => {
            if let Some(w) = bars_against_control(report, r) {
                out.push(w);
            }
        }
        None if free_network => out.push(Warning {
            code: "free-network-unscaled".into(),
            message: if target.scale_bars.is_empty() {
                "the free network has no scale bar, so its size is only that of its start; the check points are compared after a similarity onto the control".into()
            } else {
                "none of the free network's scale bars could be used (the warnings above name them), so its size is only that of its start; the check points are compared after a similarity onto the control".into()
            },
            remedy: "give scale bars whose end points are measured in at least two images (--scale-bar FROM,TO,LENGTH[,SIGMA], or \"scale_bars\" in the target file)".into(),
        }),
        _ => {}
    }
    out
}

/// Sigmas beyond which the bars' scale and the control's differ (one-sided tails of 3e-5: a
/// correct capture essentially never warns, while a wrong bar length or unit always does).
const SCALE_DISAGREEMENT_SIGMAS: f64 = 4.0;

/// A warning when the control, fitted by a similarity after the bars set the scale, would
/// scale the network by more than its and the bars' sigmas allow: a wrong bar length or unit,
/// which a single bar (no redundancy among the bars) cannot reveal by itself.
fn bars_against_control(report: &ScaleBarReport, r: &NetworkResult) -> Option<Warning> {
    let bars = report.scale.as_ref()?;
    let control = r.check.as_ref()?.control_scale?;
    let sigma = control.sigma.hypot(bars.relative_sigma);
    let off = control.factor - 1.0;
    (off.abs() > SCALE_DISAGREEMENT_SIGMAS * sigma).then(|| Warning {
        code: "scale-bars-disagree-with-control".into(),
        message: format!(
            "the control would scale the network by {:.6} after the scale bars set it (the bars' size is {:+.3}% off the control's, {:.1} sigma of {:.2e})",
            control.factor,
            -100.0 * off / control.factor,
            off.abs() / sigma,
            sigma
        ),
        remedy: "check the bars' calibrated lengths and their units against the control's (mm vs m), and the bars' end-point ids".into(),
    })
}

/// The capture diagnostics of the planar route for the network's camera: coverage, tilt and
/// roll (about the field's z axis), image count, correlations, undetermined parameters.
fn field_diagnostics(
    inputs: &Inputs,
    r: &NetworkResult,
    sigma0_test: Option<&collinear_io::Sigma0Test>,
) -> (collinear_io::CaptureDiagnostics, Vec<Warning>) {
    let cam_from_target: Vec<Option<collinear_geom::Rigid3>> = inputs
        .observations
        .images
        .iter()
        .map(|image| {
            r.images
                .iter()
                .find(|(name, _)| *name == image.name)
                .map(|(_, pose)| *pose)
        })
        .collect();
    let n = r.camera.params.len();
    let correlations = r
        .intrinsics_correlations()
        .unwrap_or_else(|| nalgebra::DMatrix::identity(n, n));
    let view = DiagnosedCamera {
        camera: &r.camera,
        cam_from_target: &cam_from_target,
        param_sigmas: &r.intrinsics_sigma,
        correlations: &correlations,
    };
    capture_diagnostics_of(
        &inputs.observations,
        &inputs.target,
        &view,
        sigma0_test,
        &DiagnosticsOptions::default(),
    )
}

/// The cross-validation of the chosen model on two halves of the images, or the warning that
/// says why there is none.
fn field_cross_validation(
    input: &NetworkInput,
    options: &NetworkOptions,
    selection: &NetworkSelection,
) -> Result<CrossValidation, Warning> {
    let analysis = AnalysisOptions::default();
    // The halves fit the chosen model as chosen: with its shear held when the choice held it.
    let mut options = options.clone();
    if selection.shear_test.is_some_and(|t| t.held)
        && !options.fixed_parameters.iter().any(|f| f == "B2")
    {
        options.fixed_parameters.push("B2".into());
    }
    cross_validate_network(input, &options, &selection.result, analysis.grid, analysis.alpha)
        .map_err(|e| Warning {
            code: "cross-validation-skipped".into(),
            message: format!("no cross-validation: {e}"),
            remedy: format!(
                "take more images (at least {}, convergent and overlapping, each half seeing enough control unless the network is free) for two halves that can each be calibrated",
                2 * MIN_HALF_IMAGES
            ),
        })
}

/// The calibration result of an adjusted field network.
fn field_result(
    inputs: &Inputs,
    settings: &Settings,
    input: &NetworkInput,
    selection: &NetworkSelection,
) -> anyhow::Result<CalibrationResult> {
    let r = &selection.result;
    let names = r.camera.model.param_names();
    let mut images = Vec::new();
    let mut sum_sq = 0.0;
    let mut count = 0usize;
    let residuals = r.image_residuals(input);
    for ((name, pose), res) in r.images.iter().zip(&residuals) {
        let ss: f64 = res.iter().map(|p| p.residual_px.norm_squared()).sum();
        sum_sq += ss;
        count += res.len();
        images.push(CalibratedImage {
            name: name.clone(),
            cam_from_world: Some(PoseRecord::from(pose)),
            num_points: res.len(),
            rms_px: if res.is_empty() {
                0.0
            } else {
                (ss / res.len() as f64).sqrt()
            },
            residuals: res
                .iter()
                .map(|p| PointResidual {
                    id: p.id,
                    observed_px: [p.observed_px.x, p.observed_px.y],
                    residual_px: [p.residual_px.x, p.residual_px.y],
                })
                .collect(),
        });
    }
    // Images the network could not orient stay listed, without a pose.
    for image in &inputs.observations.images {
        if !r.images.iter().any(|(n, _)| n == &image.name) {
            images.push(CalibratedImage {
                name: image.name.clone(),
                cam_from_world: None,
                num_points: 0,
                rms_px: 0.0,
                residuals: Vec::new(),
            });
        }
    }
    let correlations = r.intrinsics_correlations().map(|rho| CorrelationMatrix {
        names: names.iter().map(|s| s.to_string()).collect(),
        // Row-major (the matrix is symmetric, so nalgebra's column order is the same).
        values: rho.iter().copied().collect(),
    });
    let all_have_sigmas = inputs
        .observations
        .images
        .iter()
        .all(|i| i.points.iter().all(|p| p.sigma_px.is_some()));
    let analysis = AnalysisOptions::default();
    let sigma0_test = (settings.sigma_px.is_some() || all_have_sigmas)
        .then(|| sigma0_test(r.sigma0, r.redundancy, 1.0, analysis.alpha))
        .transpose()
        .context("the sigma0 test")?;
    let mut warnings: Vec<Warning> = r
        .warnings
        .iter()
        .map(|w| Warning {
            code: "network".into(),
            message: w.clone(),
            remedy: "measure the point or image in more images, or remove it".into(),
        })
        .collect();
    let (diagnostics, diagnostic_warnings) = field_diagnostics(inputs, r, sigma0_test.as_ref());
    warnings.extend(diagnostic_warnings);
    let (cols, rows) = analysis.grid;
    let projection_uncertainty = match r.intrinsics_covariance.as_ref() {
        Some(cov) => match projection_uncertainty(&r.camera, cov, cols, rows) {
            Ok(map) => Some(ProjectionUncertainty {
                distance: 0.0,
                method: "intrinsics covariance of the network adjustment (marginal over poses and points) propagated to the projection of points at infinity, with the best-fitting rotation of the camera frame over the grid removed; camera_frame_rms_px keeps it".into(),
                grid: ImageGrid {
                    cols,
                    rows,
                    values: map.sigma_px.clone(),
                },
                rms_px: map.rms_px,
                max_px: map.max_px,
                monte_carlo_rms_px: None,
                camera_frame_rms_px: Some(map.camera_frame_rms_px),
            }),
            Err(e) => {
                warnings.push(Warning {
                    code: "projection-uncertainty-skipped".into(),
                    message: format!("the projection uncertainty could not be computed: {e}"),
                    remedy: "check the lens model: it must be valid (one-to-one) over the image"
                        .into(),
                });
                None
            }
        },
        None => None,
    };
    if r.check.is_none() {
        warnings.push(Warning {
            code: "no-check-points".into(),
            message: "no check-point analysis: fewer than 3 control points were adjusted".into(),
            remedy: "measure at least 3 control points in the images".into(),
        });
    } else if r
        .check
        .as_ref()
        .is_some_and(|c| c.check_residuals.is_empty())
    {
        warnings.push(Warning {
            code: "no-check-points".into(),
            message: "the target has no measured check points, so the accuracy in object space is not validated".into(),
            remedy: "mark some surveyed points \"check\" instead of \"control\" (they are withheld from the datum and compared afterwards)".into(),
        });
    }
    let models_tried = selection
        .trials
        .iter()
        .enumerate()
        .map(|(i, t)| t.to_record(i == selection.chosen))
        .collect();
    Ok(CalibrationResult {
        verdict: None,
        units: inputs.target.units.clone(),
        camera: CameraRecord::from(&r.camera),
        sigmas: names
            .iter()
            .zip(&r.intrinsics_sigma)
            .map(|(n, s)| (n.to_string(), serde_json::Value::from(*s)))
            .collect(),
        sigma0: r.sigma0,
        redundancy: r.redundancy,
        rms_px: if count > 0 {
            (sum_sq / count as f64).sqrt()
        } else {
            0.0
        },
        images,
        mode: "network".into(),
        target: inputs.target_spec.clone(),
        correlations,
        sigma0_test,
        models_tried,
        model_choice: selection.reason.clone(),
        rejected: r
            .rejected
            .iter()
            .map(|x| RejectedRecord {
                image: x.image.clone(),
                id: x.id,
                observed_px: x.observed_px,
                residual_px: x.residual_px,
                test_value: x.test_value,
                critical_value: x.critical_value,
            })
            .collect(),
        projection_uncertainty,
        diagnostics: Some(diagnostics),
        cross_validation: None,
        check_points: r.to_check_point_report(),
        board_warp: None,
        estimated_points: Vec::new(),
        scale_bars: r.scale_bars.clone(),
        warnings,
        image_level: None,
        date: None,
        capture_date: None,
    })
}
