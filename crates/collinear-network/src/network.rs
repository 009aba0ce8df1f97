//! The network adjustment: input, options, the two-stage bundle and its result.

use std::collections::HashMap;

use collinear_calib::SnoopingTest;
use collinear_camera::photogrammetric::{to_photogrammetric, PhotogrammetricParams};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::Rigid3;
use collinear_io::{ObservationSet, PointRole, ScaleBarReport, TargetField};
use collinear_solve::statistics::MAX_SNOOPING_CAMERA_PARAMS;
use collinear_solve::{
    solve, CovarianceRequest, Datum, IntrinsicsBlock, Loss, Observation, PointBlock, PointPrior,
    PoseBlock, Problem, SolverOptions, Summary,
};
use nalgebra::{DMatrix, Vector2, Vector3};

use crate::correction::CorrectionCamera;
use crate::error::{camera as camera_err, NetworkError, Result};
use crate::init::{initialise, ImageMarks, Start};
use crate::scale::{check_bars, scale_to_bars, BarContext};
use crate::snooping::{
    leave_out_undetermined, snoop, undetermined_points, NetworkRejection, SnoopingReport,
};
use crate::stats::{check_analysis, CheckAnalysis};

/// What is measured: the images of one camera and the target field with point roles.
#[derive(Clone, Debug)]
pub struct NetworkInput {
    /// Image measurements; exactly one camera.
    pub observations: ObservationSet,
    /// Object points with roles: `Control` (surveyed, fixes the datum), `Check` (surveyed,
    /// withheld from the adjustment, compared afterwards), `Free` (estimated; coordinates,
    /// if any, are not used); and scale bars, which scale a free network and check the scale
    /// of any other (see [`crate::scale`]).
    pub target: TargetField,
    /// Pixel sigma of the observations that state none, pixels.
    pub default_sigma_px: f64,
}

/// How control points enter the adjustment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ControlUse {
    /// As surveyed: a control point with sigmas is a weighted prior, one without is fixed.
    #[default]
    AsSurveyed,
    /// Every control point is held fixed.
    Fixed,
    /// Free network with inner constraints; control serves initialisation and the similarity
    /// transform onto the surveyed frame only. With scale bars the bars set the scale, and
    /// the transform onto control is a rigid motion.
    FreeNetwork,
}

/// How to adjust.
#[derive(Clone, Debug)]
pub struct NetworkOptions {
    /// The lens model (Brown; e.g. c, x0, y0, K1-K3, P1, P2 as PhotoModeler and DBAT use).
    pub model: LensModel,
    /// Parameter names (`model.param_names()`) held at their start values, e.g. `["B2"]`.
    pub fixed_parameters: Vec<String>,
    /// Start camera (its model must be `model`); `None` = from the image size and control.
    pub initial_camera: Option<Camera>,
    /// Hold every intrinsic parameter at `initial_camera` (no self-calibration).
    pub hold_camera: bool,
    /// Start poses (`cam_from_world`, world = the target's frame), one per image of the input
    /// in its order; images with `None` (or beyond the list) are resected as usual. For
    /// networks where no image sees enough control to be resected (a PhotoModeler export's
    /// exterior orientations, for example).
    pub initial_poses: Option<Vec<Option<Rigid3>>>,
    pub control: ControlUse,
    /// Pixel pitch for the millimetre view of the result (square pixels), mm.
    pub pixel_mm: Option<f64>,
    /// Loss of the full-model stage (the first stage always uses Cauchy at 3 sigma-scaled px).
    /// Without snooping that stage is the final one; with snooping it is the robust start of
    /// the snooping (`Trivial` then means the first stage's Cauchy) and the final adjustment
    /// is least squares.
    pub loss: Loss,
    /// Iteration limit of each stage.
    pub max_iterations: usize,
    /// Point pairs for the distance check; `None` = every pair of check points.
    pub distance_pairs: Option<Vec<(u32, u32)>>,
    /// Weight each observation as DBAT's corrected-space residual does: its sigma is divided
    /// by this camera's [`CorrectionCamera::residual_scale`] at the measured pixel.
    pub correction_weights: Option<CorrectionCamera>,
    /// Run data snooping after the robust stage (see [`crate::snooping`]); off, no
    /// observation is rejected and the final stage uses [`NetworkOptions::loss`].
    pub snooping: bool,
    /// Familywise significance level of snooping: the probability that a network without
    /// gross errors loses any observation (each is tested at `alpha / n`, n observations).
    pub snooping_alpha: f64,
    /// The reference standard deviation of the test: `Baarda` when the pixel sigmas are
    /// asserted (s0 = 1), `Tau` when they are only relative weights (s0 = the robust stage's
    /// scale estimate).
    pub snooping_test: SnoopingTest,
    /// Snooping gives up with [`NetworkError::TooManyOutliers`] beyond this fraction of
    /// rejected observations (a wrong model, ids or sigmas rather than gross errors).
    pub max_rejected_fraction: f64,
    /// `initial_camera` and `initial_poses` are a converged adjustment of these observations
    /// (another candidate model's): the distortion-free first stage, which only gives the
    /// full model a start, is skipped.
    pub warm_start: bool,
}

impl Default for NetworkOptions {
    fn default() -> Self {
        NetworkOptions {
            model: LensModel::Brown {
                radial: 3,
                decentering: true,
                affinity: false,
            },
            fixed_parameters: Vec::new(),
            initial_camera: None,
            hold_camera: false,
            initial_poses: None,
            control: ControlUse::AsSurveyed,
            pixel_mm: None,
            loss: Loss::Trivial,
            max_iterations: 100,
            distance_pairs: None,
            correction_weights: None,
            snooping: true,
            snooping_alpha: 1e-3,
            snooping_test: SnoopingTest::Tau,
            max_rejected_fraction: 0.2,
            warm_start: false,
        }
    }
}

/// An adjusted object point.
#[derive(Clone, Debug, PartialEq)]
pub struct AdjustedPoint {
    pub id: u32,
    pub role: PointRole,
    /// World coordinates, target units.
    pub xyz: Vector3<f64>,
    /// A posteriori standard deviations (None for a free network, whose point precision
    /// depends on the datum, and for fixed points).
    pub sigma: Option<[f64; 3]>,
}

/// The result of [`adjust_network`].
#[derive(Clone, Debug)]
pub struct NetworkResult {
    /// The adjusted camera.
    pub camera: Camera,
    /// Names of the adjusted images and their poses `cam_from_world`; images that could not
    /// be oriented are listed in `warnings` and left out.
    pub images: Vec<(String, Rigid3)>,
    pub points: Vec<AdjustedPoint>,
    /// A posteriori sigma0 (dimensionless: relative to the a priori pixel sigmas).
    pub sigma0: f64,
    /// Redundancy r = observations - unknowns (priors count as observations).
    pub redundancy: usize,
    /// Image observations used (points, each two coordinates).
    pub num_image_points: usize,
    /// A posteriori standard deviations of the camera parameters (param order; 0 = fixed).
    pub intrinsics_sigma: Vec<f64>,
    /// A posteriori covariance of the camera parameters (param order), when free ones exist.
    pub intrinsics_covariance: Option<DMatrix<f64>>,
    /// The millimetre view and its sigmas (same field layout), when `pixel_mm` was given.
    pub photogrammetric: Option<(PhotogrammetricParams, PhotogrammetricParams)>,
    /// Check points and distances, when there are at least 3 control points.
    pub check: Option<CheckAnalysis>,
    /// The final bundle's summary (before a free network's scale bars update it: its
    /// covariance is not reduced by them; `intrinsics_covariance` is).
    pub summary: Summary,
    /// Images resected from control alone at the start, and the resection/triangulation
    /// rounds that oriented the rest.
    pub images_from_control: usize,
    pub init_rounds: usize,
    pub warnings: Vec<String>,
    /// Observations removed by data snooping, in rejection order (empty with snooping off).
    pub rejected: Vec<NetworkRejection>,
    /// How snooping tested (`None` when it was off, or skipped: `warnings` then says why).
    pub snooping: Option<SnoopingReport>,
    /// The target's scale bars: the scale they gave a free network, or the check of the
    /// control's scale (`None` without bars).
    pub scale_bars: Option<ScaleBarReport>,
}

fn validate(input: &NetworkInput, options: &NetworkOptions) -> Result<ImageSize> {
    input
        .observations
        .validate()
        .map_err(NetworkError::InvalidInput)?;
    input
        .target
        .validate()
        .map_err(NetworkError::InvalidInput)?;
    if input.observations.cameras.len() != 1 {
        return Err(NetworkError::InvalidInput(format!(
            "{} cameras listed; the network adjustment calibrates exactly one",
            input.observations.cameras.len()
        )));
    }
    if !(input.default_sigma_px > 0.0 && input.default_sigma_px.is_finite()) {
        return Err(NetworkError::InvalidInput(format!(
            "default_sigma_px = {} must be finite and > 0",
            input.default_sigma_px
        )));
    }
    if !matches!(options.model, LensModel::Brown { .. }) {
        return Err(NetworkError::InvalidInput(format!(
            "model {} is not a Brown model",
            options.model.name()
        )));
    }
    let names = options.model.param_names();
    if let Some(bad) = options
        .fixed_parameters
        .iter()
        .find(|n| !names.contains(&n.as_str()))
    {
        return Err(NetworkError::InvalidInput(format!(
            "fixed parameter {bad:?} is not a parameter of {} ({})",
            options.model.name(),
            names.join(", ")
        )));
    }
    if let Some(c) = &options.initial_camera {
        if c.model != options.model {
            return Err(NetworkError::InvalidInput(format!(
                "initial camera is {} but the model is {}",
                c.model.name(),
                options.model.name()
            )));
        }
    } else if options.hold_camera {
        return Err(NetworkError::InvalidInput(
            "hold_camera needs an initial_camera to hold".into(),
        ));
    }
    if !(options.snooping_alpha > 0.0 && options.snooping_alpha < 1.0) {
        return Err(NetworkError::InvalidInput(format!(
            "snooping_alpha = {} must be in (0, 1) (e.g. 0.001)",
            options.snooping_alpha
        )));
    }
    if !(options.max_rejected_fraction >= 0.0 && options.max_rejected_fraction < 1.0) {
        return Err(NetworkError::InvalidInput(format!(
            "max_rejected_fraction = {} must be in [0, 1) (e.g. 0.2)",
            options.max_rejected_fraction
        )));
    }
    let size = input.observations.cameras[0].image_size;
    if let Some(c) = &options.initial_camera {
        if c.image_size != size {
            return Err(NetworkError::InvalidInput(format!(
                "initial camera is {}x{} but the images are {}x{}",
                c.image_size.width, c.image_size.height, size.width, size.height
            )));
        }
    }
    Ok(size)
}

/// The marks of every image, and the sigma of each, in image order.
fn image_marks(input: &NetworkInput) -> (Vec<ImageMarks>, Vec<Vec<f64>>) {
    input
        .observations
        .images
        .iter()
        .map(|img| {
            img.points
                .iter()
                .map(|p| {
                    (
                        (p.id, Vector2::new(p.u, p.v)),
                        p.sigma_px.unwrap_or(input.default_sigma_px),
                    )
                })
                .unzip()
        })
        .unzip()
}

pub(crate) struct Layout {
    /// Problem pose index -> input image index.
    pub images: Vec<usize>,
    /// Problem point index -> id.
    pub ids: Vec<u32>,
}

fn build_problem(
    input: &NetworkInput,
    options: &NetworkOptions,
    start: &Start,
    marks: &[ImageMarks],
    sigmas: &[Vec<f64>],
    free_intrinsics: &[bool],
) -> (Problem, Layout) {
    let mut problem = Problem::default();
    let mut block = IntrinsicsBlock::free(start.camera.clone());
    block.fixed = free_intrinsics.iter().map(|f| !f).collect();
    problem.intrinsics.push(block);
    let mut layout = Layout {
        images: Vec::new(),
        ids: Vec::new(),
    };
    let mut pose_index = HashMap::new();
    for (i, pose) in start.poses.iter().enumerate() {
        if let Some(p) = pose {
            pose_index.insert(i, problem.poses.len());
            problem.poses.push(PoseBlock::free(*p));
            layout.images.push(i);
        }
    }
    let mut point_index = HashMap::new();
    let target_points = input.target.points_by_id();
    for (id, x) in &start.points {
        let mut block = PointBlock::free(*x);
        if let Some(tp) = target_points.get(id) {
            if tp.role == PointRole::Control {
                let surveyed = Vector3::from(tp.xyz);
                match (options.control, tp.sigma) {
                    (ControlUse::FreeNetwork, _) => {}
                    (ControlUse::AsSurveyed, Some(s)) => {
                        block.p_in_world = surveyed;
                        block.prior = Some(PointPrior {
                            mean: surveyed,
                            sigma: Vector3::from(s),
                        });
                    }
                    _ => {
                        block.p_in_world = surveyed;
                        block.fixed = [true; 3];
                    }
                }
            }
        }
        point_index.insert(*id, problem.points.len());
        problem.points.push(block);
        layout.ids.push(*id);
    }
    for (i, (img, sig)) in marks.iter().zip(sigmas).enumerate() {
        let Some(&pose) = pose_index.get(&i) else {
            continue;
        };
        for ((id, px), s) in img.iter().zip(sig) {
            let Some(&point) = point_index.get(id) else {
                continue;
            };
            let scale = options
                .correction_weights
                .as_ref()
                .map_or(1.0, |cc| cc.residual_scale(px));
            problem.observations.push(Observation {
                intrinsics: 0,
                pose,
                point,
                px: *px,
                sigma_px: s / scale,
            });
        }
    }
    (problem, layout)
}

fn free_mask(options: &NetworkOptions, stage_one: bool) -> Vec<bool> {
    let names = options.model.param_names();
    names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            !options.hold_camera
                && !options.fixed_parameters.iter().any(|f| f == n)
                && (!stage_one || i < 3)
        })
        .collect()
}

/// The poses of `named` (image name, `cam_from_world`) in the order of `input`'s images, as
/// [`NetworkOptions::initial_poses`] takes them (`None` for an image `named` lacks).
pub fn poses_in_input_order(
    named: &[(String, Rigid3)],
    input: &NetworkInput,
) -> Vec<Option<Rigid3>> {
    input
        .observations
        .images
        .iter()
        .map(|image| {
            named
                .iter()
                .find(|(name, _)| *name == image.name)
                .map(|(_, pose)| *pose)
        })
        .collect()
}

pub(crate) fn solver_options(
    options: &NetworkOptions,
    loss: Loss,
    covariance: CovarianceRequest,
) -> SolverOptions {
    SolverOptions {
        max_iterations: options.max_iterations,
        loss,
        datum: if options.control == ControlUse::FreeNetwork {
            Datum::InnerConstraints
        } else {
            Datum::AsGiven
        },
        covariance,
        ..SolverOptions::default()
    }
}

/// Adjusts the network: initialisation from the image size and the control points (see
/// [`crate::init`]), a first bundle with only c, cx, cy free under a Cauchy loss (the start has
/// no distortion), then the bundle with every free parameter of `options.model`, then the
/// statistics and the check-point analysis. With [`NetworkOptions::snooping`] (the default)
/// that bundle runs under a robust loss (`options.loss`, or Cauchy as the first when it is
/// `Trivial`), data snooping ([`crate::snooping`]) removes the gross errors, and the final
/// adjustment is least squares on the remaining observations (`rejected` lists the removed
/// ones); without snooping it runs once under `options.loss`.
///
/// Errors: invalid input (the message names the option, image or point), no start (too little
/// control), a failed bundle, or more rejections than `max_rejected_fraction` allows. Images
/// that cannot be oriented and points seen in fewer than two oriented images are dropped and
/// listed in `warnings`.
pub fn adjust_network(input: &NetworkInput, options: &NetworkOptions) -> Result<NetworkResult> {
    let size = validate(input, options)?;
    let (marks, sigmas) = image_marks(input);
    let control: HashMap<u32, Vector3<f64>> = input
        .target
        .points
        .iter()
        .filter(|p| p.role == PointRole::Control)
        .map(|p| (p.id, Vector3::from(p.xyz)))
        .collect();
    let mut start = initialise(
        &marks,
        &control,
        options.model,
        size,
        (
            options.initial_camera.as_ref(),
            options.initial_poses.as_deref(),
        ),
        options.control == ControlUse::FreeNetwork,
    )?;
    let mut warnings = Vec::new();
    let (marks, sigmas) = without_marks_behind(input, &start, marks, sigmas, &mut warnings)?;
    // Control held or weighted is placed by the survey; any other point needs two rays.
    let target_points = input.target.points_by_id();
    let anchored = |id: u32| {
        options.control != ControlUse::FreeNetwork
            && target_points
                .get(&id)
                .is_some_and(|p| p.role == PointRole::Control)
    };
    drop_weak_points(&mut start, &marks, anchored, &mut warnings);
    for (i, pose) in start.poses.iter().enumerate() {
        if pose.is_none() {
            warnings.push(format!(
                "image \"{}\" could not be oriented (too few known points) and is left out",
                input.observations.images[i].name
            ));
        }
    }

    // Stage 1: no distortion yet, so a robust loss keeps the corners from dragging the start.
    let stage_one_free = free_mask(options, true);
    let (mut problem, mut layout) =
        build_problem(input, options, &start, &marks, &sigmas, &stage_one_free);
    let scale = 3.0 * input.default_sigma_px.max(1.0);
    if !(options.warm_start && options.initial_camera.is_some()) {
        solve(
            &mut problem,
            &solver_options(options, Loss::Cauchy(scale), CovarianceRequest::default()),
        )?;
    }

    // Stage 2: the full model.
    for (block, free) in problem.intrinsics[0]
        .fixed
        .iter_mut()
        .zip(free_mask(options, false))
    {
        *block = !free;
    }
    // With snooping: the full model under a robust loss first, so that gross errors do not
    // drag the solution the tests start from, then least squares while snooping removes them.
    let (final_loss, snooping) = if options.snooping {
        let robust = match options.loss {
            Loss::Trivial => Loss::Cauchy(scale),
            other => other,
        };
        let robust_summary = solve(
            &mut problem,
            &solver_options(options, robust, CovarianceRequest::default()),
        )?;
        // The tests need all of S^-1 (camera-side parameters: 6 per image + intrinsics).
        let camera_params = 6 * problem.poses.len() + problem.intrinsics[0].camera.params.len();
        if camera_params > MAX_SNOOPING_CAMERA_PARAMS {
            warnings.push(format!(
                "data snooping skipped: {} images are more than it can test at once ({} \
                 camera-side parameters, at most {MAX_SNOOPING_CAMERA_PARAMS}); the result is \
                 the robust adjustment and no observation is rejected",
                problem.poses.len(),
                camera_params
            ));
            (robust, None)
        } else {
            let report = snoop(
                input,
                options,
                &mut problem,
                &mut layout,
                (robust, &robust_summary),
                &mut warnings,
            )?;
            (Loss::Trivial, Some(report))
        }
    } else {
        (options.loss, None)
    };
    let (summary, final_solver) = loop {
        let covariance = CovarianceRequest {
            intrinsics: true,
            poses: Vec::new(),
            points: if options.control == ControlUse::FreeNetwork {
                Vec::new()
            } else {
                (0..problem.points.len()).collect()
            },
        };
        let final_solver = solver_options(options, final_loss, covariance);
        match solve(&mut problem, &final_solver) {
            Ok(summary) => break (summary, final_solver),
            Err(e) => {
                let Some(points) = undetermined_points(&e, &problem) else {
                    return Err(e.into());
                };
                leave_out_undetermined(&mut problem, &mut layout, &points, &mut warnings);
            }
        }
    };
    if !summary.termination.converged() {
        warnings.push(format!(
            "the bundle stopped without converging ({:?}); the statistics describe the last \
             iterate",
            summary.termination
        ));
    }
    warnings.extend(summary.warnings.iter().cloned());
    let bars = &input.target.scale_bars;
    let ids = layout.ids.clone();
    let context = BarContext {
        ids: &ids,
        dropped: snooping
            .as_ref()
            .map_or(&[], |(report, _)| report.dropped_points.as_slice()),
        sigma0: summary.sigma0,
    };
    let (scale_bars, intrinsics_reduction) = match options.control {
        _ if bars.is_empty() => (None, None),
        ControlUse::FreeNetwork => {
            match scale_to_bars(&mut problem, &final_solver, bars, &context, &mut warnings)? {
                Some(update) => (Some(update.report), update.intrinsics_reduction),
                None => (None, None),
            }
        }
        _ => (
            check_bars(&problem, &final_solver, bars, &context, &mut warnings)?,
            None,
        ),
    };
    finish(
        input,
        options,
        (problem, layout, summary),
        (start.from_control, start.rounds),
        warnings,
        AfterAdjustment {
            snooping,
            scale_bars,
            intrinsics_reduction,
        },
    )
}

/// What the stages after the final bundle found, for [`finish`]: the snooping report and
/// its rejections, the scale bars' report, and the reduction of the intrinsics' a posteriori
/// covariance by the bars' shape information.
struct AfterAdjustment {
    snooping: Option<(SnoopingReport, Vec<NetworkRejection>)>,
    scale_bars: Option<ScaleBarReport>,
    intrinsics_reduction: Option<DMatrix<f64>>,
}

/// Most marks behind their camera at the start that are left out as mistakes; more, or more
/// than [`MAX_BEHIND_FRACTION`] of the marks, mean the start itself is wrong.
const MAX_BEHIND_MARKS: usize = 10;
const MAX_BEHIND_FRACTION: f64 = 0.01;

/// The marks whose point lies behind the oriented camera at the start (a wrong id, or a
/// control point that disagrees with the resection) are left out with a warning: the
/// adjustment cannot start from them. Many such marks are an error that lists them: the
/// start, not a few marks, is wrong then.
fn without_marks_behind(
    input: &NetworkInput,
    start: &Start,
    mut marks: Vec<ImageMarks>,
    mut sigmas: Vec<Vec<f64>>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<ImageMarks>, Vec<Vec<f64>>)> {
    let total: usize = marks.iter().map(Vec::len).sum();
    let mut behind = Vec::new();
    for (i, (image, sigma)) in marks.iter_mut().zip(&mut sigmas).enumerate() {
        let Some(pose) = start.poses[i] else {
            continue;
        };
        let keep: Vec<bool> = image
            .iter()
            .map(|(id, _)| start.points.get(id).is_none_or(|x| pose.apply(x).z > 0.0))
            .collect();
        for ((id, _), _) in image.iter().zip(&keep).filter(|(_, k)| !**k) {
            behind.push(format!(
                "point {id} in \"{}\"",
                input.observations.images[i].name
            ));
        }
        let mut k = keep.iter();
        image.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        sigma.retain(|_| *k.next().unwrap_or(&true));
    }
    if behind.is_empty() {
        return Ok((marks, sigmas));
    }
    let listed = format!(
        "{}{}",
        behind
            .iter()
            .take(10)
            .cloned()
            .collect::<Vec<_>>()
            .join(", "),
        if behind.len() > 10 { ", ..." } else { "" }
    );
    if behind.len() > MAX_BEHIND_MARKS || behind.len() as f64 > MAX_BEHIND_FRACTION * total as f64 {
        return Err(NetworkError::Initialisation(format!(
            "the start puts {} of {total} marks behind their camera ({listed}): the point ids \
             or the control coordinates disagree with the images (a mirrored or renumbered \
             control file, say)",
            behind.len()
        )));
    }
    warnings.push(format!(
        "{} mark(s) lie behind their camera at the start and are left out ({listed}): check \
         their ids, or the surveyed coordinates of those points",
        behind.len()
    ));
    Ok((marks, sigmas))
}

/// A point that nothing but its rays places (any point of a free network; a free or check
/// point otherwise) needs two rays in oriented images: one seen in fewer is left out, with a
/// warning when it was seen once (a point no oriented image measures is simply unused).
fn drop_weak_points(
    start: &mut Start,
    marks: &[ImageMarks],
    anchored: impl Fn(u32) -> bool,
    warnings: &mut Vec<String>,
) {
    let mut rays: HashMap<u32, usize> = HashMap::new();
    for (image, pose) in marks.iter().zip(&start.poses) {
        if pose.is_some() {
            for (id, _) in image {
                *rays.entry(*id).or_default() += 1;
            }
        }
    }
    let weak: Vec<u32> = start
        .points
        .keys()
        .copied()
        .filter(|&id| !anchored(id) && rays.get(&id).copied().unwrap_or(0) < 2)
        .collect();
    let seen_once: Vec<String> = weak
        .iter()
        .filter(|id| rays.contains_key(id))
        .map(u32::to_string)
        .collect();
    for id in &weak {
        start.points.remove(id);
    }
    if !seen_once.is_empty() {
        warnings.push(format!(
            "point(s) {} are measured in only one oriented image and are left out (a point \
             that no survey places needs two rays)",
            seen_once.join(", ")
        ));
    }
}

fn finish(
    input: &NetworkInput,
    options: &NetworkOptions,
    (problem, layout, summary): (Problem, Layout, Summary),
    (from_control, init_rounds): (usize, usize),
    warnings: Vec<String>,
    after: AfterAdjustment,
) -> Result<NetworkResult> {
    let AfterAdjustment {
        snooping,
        scale_bars,
        intrinsics_reduction,
    } = after;
    let (snooping, rejected) = match snooping {
        Some((report, rejected)) => (Some(report), rejected),
        None => (None, Vec::new()),
    };
    let camera = problem.intrinsics[0].camera.clone();
    let cov = summary.covariance.as_ref();
    // The bars' shape information (a free network's scale bars) shrinks the covariance.
    let intrinsics_covariance = match (
        cov.and_then(|c| c.intrinsics.first().cloned().flatten())
            .map(|m| m * summary.sigma0 * summary.sigma0),
        intrinsics_reduction,
    ) {
        (Some(m), Some(r)) if r.shape() == m.shape() => Some(m - r),
        (Some(_), Some(r)) => {
            return Err(NetworkError::InvalidInput(format!(
                "the scale bars' covariance update is {}x{} for {} camera parameters",
                r.nrows(),
                r.ncols(),
                problem.intrinsics[0].camera.params.len()
            )))
        }
        (m, _) => m,
    };
    let n = camera.params.len();
    let intrinsics_sigma = intrinsics_covariance.as_ref().map_or(vec![0.0; n], |m| {
        (0..n).map(|i| m[(i, i)].max(0.0).sqrt()).collect()
    });
    let point_cov: HashMap<usize, [f64; 3]> = cov.map_or_else(HashMap::new, |c| {
        c.points
            .iter()
            .map(|(i, m)| {
                let s2 = summary.sigma0 * summary.sigma0;
                (*i, [0, 1, 2].map(|k| (m[(k, k)] * s2).max(0.0).sqrt()))
            })
            .collect()
    });
    let target_points = input.target.points_by_id();
    let points: Vec<AdjustedPoint> = problem
        .points
        .iter()
        .enumerate()
        .map(|(i, b)| AdjustedPoint {
            id: layout.ids[i],
            role: target_points
                .get(&layout.ids[i])
                .map_or(PointRole::Free, |p| p.role),
            xyz: b.p_in_world,
            sigma: point_cov
                .get(&i)
                .copied()
                .filter(|_| !b.fixed.iter().all(|f| *f)),
        })
        .collect();
    let photogrammetric = match options.pixel_mm {
        Some(s) => Some(millimetre_view(&camera, intrinsics_covariance.as_ref(), s)?),
        None => None,
    };
    let scaled_by_bars = scale_bars.as_ref().is_some_and(|b| b.scale.is_some());
    let check = check_analysis(
        &input.target,
        &points,
        options.distance_pairs.as_deref(),
        !scaled_by_bars,
    )?;
    let images = layout
        .images
        .iter()
        .zip(&problem.poses)
        .map(|(i, p)| (input.observations.images[*i].name.clone(), p.cam_from_world))
        .collect();
    Ok(NetworkResult {
        camera,
        images,
        points,
        sigma0: summary.sigma0,
        redundancy: summary.redundancy,
        num_image_points: problem.observations.len(),
        intrinsics_sigma,
        intrinsics_covariance,
        photogrammetric,
        check,
        summary,
        images_from_control: from_control,
        init_rounds,
        warnings,
        rejected,
        snooping,
        scale_bars,
    })
}

impl NetworkResult {
    /// The correlation matrix of the camera parameters (param order): 1 on the diagonal, 0
    /// where a parameter is held; `None` without a covariance.
    pub fn intrinsics_correlations(&self) -> Option<DMatrix<f64>> {
        let c = self.intrinsics_covariance.as_ref()?;
        let n = c.nrows();
        Some(DMatrix::from_fn(n, n, |i, j| {
            let rho = c[(i, j)] / (c[(i, i)] * c[(j, j)]).sqrt();
            if i == j {
                1.0
            } else if rho.is_finite() {
                rho
            } else {
                0.0
            }
        }))
    }
}

/// Values of the millimetre view in a fixed order: c, x0, y0, k.., p1, p2, b1, b2.
fn mm_vector(pp: &PhotogrammetricParams) -> Vec<f64> {
    let mut v = vec![pp.c_mm, pp.x0_mm, pp.y0_mm];
    v.extend(&pp.k_mm);
    v.extend(pp.p_mm);
    v.extend(pp.b);
    v
}

fn mm_from_vector(template: &PhotogrammetricParams, v: &[f64]) -> PhotogrammetricParams {
    let n = template.k_mm.len();
    PhotogrammetricParams {
        c_mm: v[0],
        x0_mm: v[1],
        y0_mm: v[2],
        k_mm: v[3..3 + n].to_vec(),
        p_mm: [v[3 + n], v[4 + n]],
        b: [v[5 + n], v[6 + n]],
        ..template.clone()
    }
}

/// The millimetre view of `camera` and the standard deviations of its values, propagated
/// from the pixel covariance through the (central-difference) Jacobian of the conversion.
pub fn millimetre_view(
    camera: &Camera,
    covariance: Option<&DMatrix<f64>>,
    pixel_mm: f64,
) -> Result<(PhotogrammetricParams, PhotogrammetricParams)> {
    let context = "millimetre view";
    let view = to_photogrammetric(camera, pixel_mm).map_err(camera_err(context))?;
    let base = mm_vector(&view);
    let n = camera.params.len();
    let mut jac = DMatrix::zeros(base.len(), n);
    for j in 0..n {
        let h = 1e-6 * camera.params[j].abs().max(1e-3);
        let mut plus = camera.clone();
        let mut minus = camera.clone();
        plus.params[j] += h;
        minus.params[j] -= h;
        let vp = mm_vector(&to_photogrammetric(&plus, pixel_mm).map_err(camera_err(context))?);
        let vm = mm_vector(&to_photogrammetric(&minus, pixel_mm).map_err(camera_err(context))?);
        for i in 0..base.len() {
            jac[(i, j)] = (vp[i] - vm[i]) / (2.0 * h);
        }
    }
    let sigmas: Vec<f64> = match covariance {
        Some(c) => {
            let m = &jac * c * jac.transpose();
            (0..base.len()).map(|i| m[(i, i)].max(0.0).sqrt()).collect()
        }
        None => vec![0.0; base.len()],
    };
    Ok((view.clone(), mm_from_vector(&view, &sigmas)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::ImageSize;
    use collinear_io::{CameraInfo, ImageObservations, PointObservation, TargetGeometry};

    /// Two cameras looking down +z at points 0..n; point 999 sits behind them.
    fn start_and_input(n: u32, behind_marks: usize) -> (Start, NetworkInput) {
        let camera = Camera::new(
            LensModel::PinholeSquare,
            vec![1000.0, 500.0, 500.0],
            ImageSize {
                width: 1000,
                height: 1000,
            },
        )
        .unwrap();
        let mut points: std::collections::BTreeMap<u32, Vector3<f64>> = (0..n)
            .map(|i| (i, Vector3::new(f64::from(i % 10), f64::from(i / 10), 10.0)))
            .collect();
        points.insert(999, Vector3::new(0.0, 0.0, -5.0));
        let poses = vec![Some(Rigid3::identity()); 2];
        let images = (0..2)
            .map(|k| ImageObservations {
                name: format!("img{k}"),
                camera: 0,
                points: (0..n)
                    .chain(std::iter::repeat_n(999, usize::from(k < behind_marks)))
                    .map(|id| PointObservation {
                        id,
                        u: 1.0,
                        v: 2.0,
                        sigma_px: None,
                    })
                    .collect(),
            })
            .collect();
        let input = NetworkInput {
            observations: ObservationSet {
                cameras: vec![CameraInfo {
                    name: "cam".into(),
                    image_size: camera.image_size,
                }],
                images,
            },
            target: TargetField {
                units: "mm".into(),
                geometry: TargetGeometry::Field3d,
                points: Vec::new(),
                scale_bars: Vec::new(),
            },
            default_sigma_px: 1.0,
        };
        let start = Start {
            camera,
            poses,
            points,
            from_control: 0,
            rounds: 0,
        };
        (start, input)
    }

    #[test]
    fn a_mark_behind_its_camera_is_left_out_and_named() {
        let (mut start, input) = start_and_input(200, 1);
        let (marks, sigmas) = image_marks(&input);
        let mut warnings = Vec::new();
        let (marks, sigmas) =
            without_marks_behind(&input, &start, marks, sigmas, &mut warnings).unwrap();
        assert_eq!(
            (marks[0].len(), sigmas[0].len(), marks[1].len()),
            (200, 200, 200)
        );
        assert!(
            warnings[0].contains("point 999 in \"img0\""),
            "{warnings:?}"
        );
        // Point 999 is left with no ray: it is dropped, silently (no oriented image sees it).
        drop_weak_points(&mut start, &marks, |_| false, &mut warnings);
        assert!(!start.points.contains_key(&999));
        assert_eq!(warnings.len(), 1);
    }

    #[test]
    fn many_marks_behind_their_cameras_are_an_error() {
        let (start, input) = start_and_input(20, 2);
        let (marks, sigmas) = image_marks(&input);
        let mut warnings = Vec::new();
        // 2 of 42 marks: above 1%.
        let err = without_marks_behind(&input, &start, marks, sigmas, &mut warnings).unwrap_err();
        assert!(err.to_string().contains("2 of 42 marks"), "{err}");
    }
}
