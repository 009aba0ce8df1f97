//! Joint refinement of intrinsics and poses, with the precision of the result.
//!
//! Gauss-Markov statistics: residuals are weighted by 1/sigma_px, so with cost = 0.5 r^T r,
//! the a posteriori variance factor is sigma0^2 = 2 cost / (m - n) (m residuals, n unknowns) and
//! the covariance of the estimates is sigma0^2 (J^T J)^-1.

use collinear_camera::{Camera, LensModel};
use collinear_geom::transform::Rigid3;
use collinear_geom::{levenberg_marquardt, ArrowLayout, LmOptions};
use collinear_io::{ObservationSet, TargetField};
use nalgebra::{DMatrix, Vector2, Vector3};

use crate::problem::{CalibrationProblem, Observation};
use crate::warp::{BoardWarp, BoardWarpEstimate};
use crate::{CalibError, Result};

/// How to refine.
#[derive(Clone, Debug)]
pub struct RefineOptions {
    /// Names of intrinsic parameters held at their initial values (e.g. `["k3"]`).
    pub fixed: Vec<String>,
    /// Standard deviation assumed for observations without their own sigma, pixels.
    pub default_sigma_px: f64,
    pub lm: LmOptions,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            fixed: Vec::new(),
            default_sigma_px: 1.0,
            lm: LmOptions::default(),
        }
    }
}

/// Residual statistics of one image.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageResidualStats {
    pub name: String,
    pub num_points: usize,
    pub rms_px: f64,
}

/// A refined calibration with its precision.
#[derive(Clone, Debug)]
pub struct Calibration {
    pub camera: Camera,
    /// `cam_from_target` per image of the observation set (`None`: left out).
    pub cam_from_target: Vec<Option<Rigid3>>,
    /// Standard deviation of each intrinsic parameter (model order; 0 for fixed ones), in the
    /// parameter's units, from sigma0^2 (J^T J)^-1.
    pub param_sigmas: Vec<f64>,
    /// Correlation matrix of the intrinsic parameters (model order; fixed ones have 0 rows).
    /// With a board warp estimated, sigmas and correlations are marginal over it.
    pub correlations: DMatrix<f64>,
    /// The board warp when it was estimated with the intrinsics (`None`: the target was taken
    /// as given). Every residual of this calibration is of the warped target.
    pub board_warp: Option<BoardWarpEstimate>,
    /// A posteriori standard deviation of unit weight (1 when the sigmas were right).
    pub sigma0: f64,
    /// Degrees of freedom m - n.
    pub redundancy: usize,
    /// RMS of the unweighted pixel residual lengths over all observations,
    /// sqrt(sum |d|^2 / N) as OpenCV's calibrateCamera reports it.
    pub rms_px: f64,
    pub per_image: Vec<ImageResidualStats>,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub iterations: usize,
    /// Whether the adjustment converged (stopped by a tolerance, not by its iteration limit
    /// or for want of a cost-reducing step).
    pub converged: bool,
}

/// Whether the adjustments here can calibrate `model`: every model but the splined
/// stereographic one, whose hundreds of local parameters need a sparse adjustment with the
/// regulariser of `collinear_camera::splined::regularization`, which these dense adjustments
/// do not have. Errors: [`CalibError::UnsupportedModel`], naming the way round.
pub fn check_adjustable(model: &LensModel) -> Result<()> {
    match model {
        LensModel::SplinedStereographic { .. } => Err(CalibError::UnsupportedModel {
            model: model.name(),
            reason: "a splined model needs a regularised sparse adjustment, which collinear's \
                     calibrations do not have yet; calibrate with a parametric model instead \
                     (psc's default candidates, or --model kannala-brandt); a splined model can \
                     be fitted to the result with the library's collinear_camera::fit::fit_model, \
                     not yet with a command"
                .to_string(),
        }),
        _ => Ok(()),
    }
}

/// Refines `camera` and the initial poses (one per image, `None` to leave an image out) on the
/// observations of `target`.
pub fn refine_calibration(
    observations: &ObservationSet,
    target: &TargetField,
    camera: Camera,
    initial_poses: &[Option<Rigid3>],
    options: &RefineOptions,
) -> Result<Calibration> {
    let names = camera.model.param_names();
    if let Some(unknown) = options.fixed.iter().find(|f| !names.contains(&f.as_str())) {
        return Err(CalibError::InvalidInput(format!(
            "cannot fix \"{unknown}\": model {} has parameters {}",
            camera.model.name(),
            names.join(", ")
        )));
    }
    if !(options.default_sigma_px.is_finite() && options.default_sigma_px > 0.0) {
        return Err(CalibError::InvalidInput(
            "default_sigma_px must be positive".into(),
        ));
    }
    let free_intrinsics: Vec<usize> = (0..names.len())
        .filter(|&i| !options.fixed.iter().any(|f| f == names[i]))
        .collect();
    let setup = RefineSetup {
        free_intrinsics,
        fx_from_fy: None,
        board_warp: None,
        weighting: Weighting::PerObservation {
            default_sigma_px: options.default_sigma_px,
        },
        lm: &options.lm,
    };
    Ok(refine_core(observations, target, camera, initial_poses, &setup)?.calibration)
}

/// How the residuals are weighted.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Weighting {
    /// By 1 / sigma of each observation, `default_sigma_px` where it has none.
    PerObservation { default_sigma_px: f64 },
    /// Not at all: the cost is the plain sum of squared pixel residuals (OpenCV's).
    Unit,
}

/// What [`refine_core`] solves for.
pub(crate) struct RefineSetup<'a> {
    /// Model indices of the free intrinsics, increasing.
    pub free_intrinsics: Vec<usize>,
    /// fx = a * fy tie (see `CalibrationProblem::fx_from_fy`).
    pub fx_from_fy: Option<f64>,
    /// Estimate this board warp (its span, from its sags) with the intrinsics.
    pub board_warp: Option<BoardWarp>,
    pub weighting: Weighting,
    pub lm: &'a LmOptions,
}

/// A refinement with what the OpenCV view of it needs beyond [`Calibration`].
pub(crate) struct Refined {
    pub calibration: Calibration,
    /// J^T J at the solution, in state order (free intrinsics, the warp when estimated, then
    /// 6 per posed image).
    pub normal_matrix: DMatrix<f64>,
    /// Image index of each pose of the state.
    pub image_of_pose: Vec<usize>,
    /// Squared residual lengths summed over all observations, pixels^2 (unweighted).
    pub sum_squared_px: f64,
    /// Number of observations (points) in the problem.
    pub num_points: usize,
}

/// The shared refinement: validated inputs in, refined camera and poses with precision out.
pub(crate) fn refine_core(
    observations: &ObservationSet,
    target: &TargetField,
    camera: Camera,
    initial_poses: &[Option<Rigid3>],
    setup: &RefineSetup,
) -> Result<Refined> {
    check_adjustable(&camera.model)?;
    let names = camera.model.param_names();
    let default_sigma_px = match setup.weighting {
        Weighting::PerObservation { default_sigma_px } => default_sigma_px,
        Weighting::Unit => 1.0,
    };
    let (image_of_pose, poses, mut resolved, _) =
        resolve_observations(observations, target, initial_poses, default_sigma_px);
    if let Weighting::Unit = setup.weighting {
        for obs in &mut resolved {
            obs.sigma_px = 1.0;
        }
    }
    let problem = CalibrationProblem {
        camera: &camera,
        free_intrinsics: setup.free_intrinsics.clone(),
        fx_from_fy: setup.fx_from_fy,
        board_warp: setup.board_warp,
        num_poses: poses.len(),
        observations: &resolved,
    };
    let (m, n) = (
        collinear_geom::LeastSquaresProblem::num_residuals(&problem),
        collinear_geom::LeastSquaresProblem::num_params(&problem),
    );
    if m <= n {
        return Err(CalibError::TooFewImages {
            usable: poses.len(),
            total: observations.images.len(),
            needed: 3,
            hint: format!("{m} residuals cannot determine {n} unknowns"),
        });
    }
    let x0 = problem.pack(&camera, &poses);
    let summary = levenberg_marquardt(&problem, x0, setup.lm)?;
    let (params, refined_poses) = problem.unpack(&summary.x);
    let warp = problem.warp(&summary.x);
    let refined = Camera {
        params,
        ..camera.clone()
    };
    let redundancy = m - n;
    let sigma0 = (2.0 * summary.final_cost / redundancy as f64).sqrt();
    // One factorisation for the intrinsics' and the warp's precision (the leading unknowns).
    let shared = problem.free_intrinsics.len() + problem.warp_dof();
    let covariance = match collinear_geom::LeastSquaresProblem::arrow_layout(&problem) {
        Some(layout) => layout
            .shared_inverse(&summary.normal_matrix)
            .ok_or_else(singular_normal_matrix)?,
        None => leading_columns_of_inverse(&summary.normal_matrix, shared)?
            .rows(0, shared)
            .into_owned(),
    };
    let (mut param_sigmas, mut correlations) =
        intrinsic_precision(&covariance, &problem.free_intrinsics, names.len(), sigma0);
    if let Some(aspect) = setup.fx_from_fy {
        // fx = a fy: its sigma is a times fy's, and it correlates with everything as fy does.
        param_sigmas[0] = aspect.abs() * param_sigmas[1];
        let sign = aspect.signum();
        for i in 0..names.len() {
            let c = sign * correlations[(1, i)];
            correlations[(0, i)] = c;
            correlations[(i, 0)] = c;
        }
        if param_sigmas[1] > 0.0 {
            correlations[(0, 0)] = 1.0;
        }
    }
    let board_warp = match warp {
        Some(warp) => Some(warp_precision(
            &covariance,
            problem.free_intrinsics.len(),
            warp,
            sigma0,
        )),
        None => None,
    };
    let mut cam_from_target = vec![None; observations.images.len()];
    for (pose, &image) in refined_poses.iter().zip(&image_of_pose) {
        cam_from_target[image] = Some(*pose);
    }
    let (rms_px, per_image) = residual_stats(
        observations,
        &refined,
        &cam_from_target,
        &resolved,
        &image_of_pose,
        warp.as_ref(),
    );
    let num_points = resolved.len();
    let sum_squared_px = rms_px * rms_px * num_points as f64;
    Ok(Refined {
        calibration: Calibration {
            camera: refined,
            cam_from_target,
            param_sigmas,
            correlations,
            board_warp,
            sigma0,
            redundancy,
            rms_px,
            per_image,
            initial_cost: summary.initial_cost,
            final_cost: summary.final_cost,
            iterations: summary.iterations,
            converged: summary.termination != collinear_geom::Termination::MaxIterations,
        },
        normal_matrix: summary.normal_matrix,
        image_of_pose,
        sum_squared_px,
        num_points,
    })
}

/// Image index (into the observation set) and point id of each resolved observation.
pub(crate) type ObservationKey = (usize, u32);

/// Observations of initialised images whose ids are in the target, numbered by pose, with the
/// key of each (same order).
fn resolve_observations(
    observations: &ObservationSet,
    target: &TargetField,
    initial_poses: &[Option<Rigid3>],
    default_sigma_px: f64,
) -> (
    Vec<usize>,
    Vec<Rigid3>,
    Vec<Observation>,
    Vec<ObservationKey>,
) {
    let mut image_of_pose = Vec::new();
    let mut poses = Vec::new();
    let mut resolved = Vec::new();
    let mut keys = Vec::new();
    for (image_index, image) in observations.images.iter().enumerate() {
        let Some(Some(pose)) = initial_poses.get(image_index) else {
            continue;
        };
        let pose_index = poses.len();
        image_of_pose.push(image_index);
        poses.push(*pose);
        for obs in &image.points {
            if let Some(p) = target.point(obs.id) {
                resolved.push(Observation {
                    pose: pose_index,
                    p_in_target: Vector3::from(p.xyz),
                    px: Vector2::new(obs.u, obs.v),
                    sigma_px: obs.sigma_px.unwrap_or(default_sigma_px),
                });
                keys.push((image_index, obs.id));
            }
        }
    }
    (image_of_pose, poses, resolved, keys)
}

/// The weighted problem linearised at a calibration: what data snooping and the residual
/// analyses of [`crate::psc`] need, per observation in the order of the residual vector.
pub(crate) struct Linearisation {
    pub keys: Vec<ObservationKey>,
    /// Measured pixel of each observation.
    pub observed_px: Vec<Vector2<f64>>,
    /// Standard deviation the residuals were divided by, pixels.
    pub sigma_px: Vec<f64>,
    /// (projected - observed) / sigma, u then v per observation (NaN where a point does not
    /// project).
    pub residuals: nalgebra::DVector<f64>,
    /// d residuals / d state (free intrinsics, the warp's two when estimated, then 6 per posed
    /// image) when asked for.
    pub jacobian: Option<DMatrix<f64>>,
    /// The Jacobian's arrow layout: the intrinsics (and warp) shared, one block per posed
    /// image (the observations are grouped by image, so it always exists).
    pub layout: Option<ArrowLayout>,
    /// Pose (block of `layout`) of each observation.
    pub pose: Vec<usize>,
}

/// Residuals (and the Jacobian) of the same problem [`refine_core`] solves, evaluated at
/// `calibration`'s camera, poses and board warp, with `free_intrinsics` as the intrinsic
/// unknowns and, when `calibration` has one, the warp's two (after the intrinsics).
pub(crate) fn linearise(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    free_intrinsics: &[usize],
    default_sigma_px: f64,
    with_jacobian: bool,
) -> Result<Linearisation> {
    let (_, poses, resolved, keys) = resolve_observations(
        observations,
        target,
        &calibration.cam_from_target,
        default_sigma_px,
    );
    let problem = CalibrationProblem {
        camera: &calibration.camera,
        free_intrinsics: free_intrinsics.to_vec(),
        fx_from_fy: None,
        board_warp: calibration.board_warp.map(|e| e.warp),
        num_poses: poses.len(),
        observations: &resolved,
    };
    let (m, n) = (
        collinear_geom::LeastSquaresProblem::num_residuals(&problem),
        collinear_geom::LeastSquaresProblem::num_params(&problem),
    );
    let x = problem.pack(&calibration.camera, &poses);
    let mut residuals = nalgebra::DVector::zeros(m);
    let mut jacobian = with_jacobian.then(|| collinear_geom::lm::zeroed_matrix(m, n));
    collinear_geom::LeastSquaresProblem::evaluate(&problem, &x, &mut residuals, jacobian.as_mut())?;
    Ok(Linearisation {
        keys,
        observed_px: resolved.iter().map(|o| o.px).collect(),
        sigma_px: resolved.iter().map(|o| o.sigma_px).collect(),
        residuals,
        jacobian,
        layout: collinear_geom::LeastSquaresProblem::arrow_layout(&problem),
        pose: resolved.iter().map(|o| o.pose).collect(),
    })
}

/// Standard deviations and correlations of the intrinsics from `covariance`, N^-1 restricted
/// to (at least) the leading unknowns, whose first `free.len()` are the free intrinsics.
pub(crate) fn intrinsic_precision(
    covariance: &DMatrix<f64>,
    free: &[usize],
    num_intrinsics: usize,
    sigma0: f64,
) -> (Vec<f64>, DMatrix<f64>) {
    let mut sigmas = vec![0.0; num_intrinsics];
    let mut correlations = DMatrix::zeros(num_intrinsics, num_intrinsics);
    for (a, &ia) in free.iter().enumerate() {
        sigmas[ia] = sigma0 * covariance[(a, a)].sqrt();
        for (b, &ib) in free.iter().enumerate() {
            correlations[(ia, ib)] =
                covariance[(a, b)] / (covariance[(a, a)] * covariance[(b, b)]).sqrt();
        }
    }
    (sigmas, correlations)
}

/// Standard deviations and correlation of the warp, whose two unknowns follow the
/// `num_free` free intrinsics in `covariance` (N^-1 restricted to the leading unknowns).
fn warp_precision(
    covariance: &DMatrix<f64>,
    num_free: usize,
    warp: BoardWarp,
    sigma0: f64,
) -> BoardWarpEstimate {
    let (a, b) = (num_free, num_free + 1);
    BoardWarpEstimate {
        warp,
        sigmas: [
            sigma0 * covariance[(a, a)].sqrt(),
            sigma0 * covariance[(b, b)].sqrt(),
        ],
        correlation: covariance[(a, b)] / (covariance[(a, a)] * covariance[(b, b)]).sqrt(),
    }
}

/// The first `k` columns of N^-1, N^-1 [I_k; 0]: the covariance block of the leading unknowns
/// (intrinsics, rig extrinsics) without inverting all n of them (n = k + 6 per image or frame).
///
/// The factorisation is of the Jacobi-scaled S = D^-1 N D^-1, D = diag(sqrt(N_ii)), and
/// N^-1 = D^-1 S^-1 D^-1: the units of the unknowns (a focal length in pixels beside a
/// distortion coefficient of r^6) spread N's diagonal over many orders of magnitude, which
/// alone can make an unscaled Cholesky fail although the scaled problem is well posed.
pub(crate) fn leading_columns_of_inverse(normal: &DMatrix<f64>, k: usize) -> Result<DMatrix<f64>> {
    let n = normal.nrows();
    let k = k.min(n);
    inverse_times(
        normal,
        &DMatrix::from_fn(n, k, |i, j| f64::from(u8::from(i == j))),
    )
}

/// N^-1 B for a normal matrix N (n x n) and B (n x k), by the Jacobi-scaled Cholesky of
/// [`leading_columns_of_inverse`]: the covariance of linear functions B^T x of the unknowns is
/// sigma0^2 B^T N^-1 B, without inverting N.
pub(crate) fn inverse_times(normal: &DMatrix<f64>, rhs: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = normal.nrows();
    let k = rhs.ncols();
    let d = collinear_geom::arrow::jacobi_scales(normal);
    let scaled = DMatrix::from_fn(n, n, |i, j| normal[(i, j)] / (d[i] * d[j]));
    let scaled_rhs = DMatrix::from_fn(n, k, |i, j| rhs[(i, j)] / d[i]);
    let solved = scaled.cholesky().map(|c| c.solve(&scaled_rhs));
    solved
        .map(|y| DMatrix::from_fn(n, k, |i, j| y[(i, j)] / d[i]))
        .ok_or_else(singular_normal_matrix)
}

fn singular_normal_matrix() -> CalibError {
    CalibError::Undetermined(
        "the normal matrix is singular: some parameters are not determined by these images; fix them (e.g. k3, the tilt terms) or add images with more tilt and coverage of the sensor corners"
            .into(),
    )
}

fn residual_stats(
    observations: &ObservationSet,
    camera: &Camera,
    cam_from_target: &[Option<Rigid3>],
    resolved: &[Observation],
    image_of_pose: &[usize],
    warp: Option<&BoardWarp>,
) -> (f64, Vec<ImageResidualStats>) {
    let mut sums = vec![(0usize, 0.0f64); observations.images.len()];
    for obs in resolved {
        let image = image_of_pose[obs.pose];
        let Some(pose) = cam_from_target[image] else {
            continue;
        };
        let p_in_target = warp.map_or(obs.p_in_target, |w| w.apply(&obs.p_in_target));
        if let Ok(px) = camera.project(&pose.apply(&p_in_target)) {
            let entry = &mut sums[image];
            entry.0 += 1;
            entry.1 += (px - obs.px).norm_squared();
        }
    }
    rms_from_sums(observations, &sums)
}

/// The overall and per-image RMS from per-image (count, sum of squared residual lengths), in
/// observation-set image order; 0 where an image has no residual.
pub(crate) fn rms_from_sums(
    observations: &ObservationSet,
    sums: &[(usize, f64)],
) -> (f64, Vec<ImageResidualStats>) {
    let rms = |count: usize, sum: f64| {
        if count > 0 {
            (sum / count as f64).sqrt()
        } else {
            0.0
        }
    };
    let per_image = observations
        .images
        .iter()
        .zip(sums)
        .map(|(image, &(count, sum))| ImageResidualStats {
            name: image.name.clone(),
            num_points: count,
            rms_px: rms(count, sum),
        })
        .collect();
    let (count, sum) = sums
        .iter()
        .fold((0, 0.0), |acc, s| (acc.0 + s.0, acc.1 + s.1));
    (rms(count, sum), per_image)
}

impl Calibration {
    /// The result file's view of this calibration.
    pub fn to_result(
        &self,
        observations: &ObservationSet,
        units: &str,
    ) -> collinear_io::CalibrationResult {
        let sigmas = self
            .camera
            .model
            .param_names()
            .iter()
            .zip(&self.param_sigmas)
            .map(|(name, sigma)| (name.to_string(), serde_json::Value::from(*sigma)))
            .collect();
        let images = observations
            .images
            .iter()
            .zip(&self.per_image)
            .zip(&self.cam_from_target)
            .map(|((image, stats), pose)| collinear_io::CalibratedImage {
                name: image.name.clone(),
                cam_from_world: pose.as_ref().map(collinear_io::PoseRecord::from),
                num_points: stats.num_points,
                rms_px: stats.rms_px,
                residuals: Vec::new(),
            })
            .collect();
        collinear_io::CalibrationResult {
            verdict: None,
            units: units.to_string(),
            camera: collinear_io::CameraRecord::from(&self.camera),
            sigmas,
            sigma0: self.sigma0,
            redundancy: self.redundancy,
            rms_px: self.rms_px,
            images,
            ..Default::default()
        }
    }
}

/// Refuses, before any work, a capture whose adjustment (2 residuals per observation; the
/// `shared_unknowns` and 6 per image) would exceed the minimiser's memory limit.
pub(crate) fn check_adjustment_memory(
    observations: &ObservationSet,
    shared_unknowns: usize,
    lm: &LmOptions,
) -> Result<()> {
    let points: usize = observations.images.iter().map(|i| i.points.len()).sum();
    let unknowns = shared_unknowns.saturating_add(observations.images.len().saturating_mul(6));
    collinear_geom::check_dense_memory(points.saturating_mul(2), unknowns, lm.max_memory_bytes)?;
    Ok(())
}
