//! Rig calibration: cameras rigidly mounted together (a stereo pair, a multi-camera head),
//! calibrated from synchronised views of one target, as OpenCV's `stereoCalibrate` for two.
//!
//! Frames (a_from_b maps points of b into a): world = the target frame; rig = camera 0's frame.
//! Each frame (instant) f has one `rig_from_world_f`; each camera c one `cam_from_rig_c`, the
//! identity for c = 0. A target point p seen by camera c in frame f lands at
//! p_in_cam = cam_from_rig_c (rig_from_world_f p). There is no gauge freedom left: camera 0
//! fixes the rig frame and the target fixes the world frame and the scale.
//!
//! State x = [free intrinsics of camera 0 (model order) | of camera 1 | ... |
//! per camera 1..K-1: angle-axis (3), translation (3) of cam_from_rig |
//! per frame: angle-axis, translation of rig_from_world]. Residuals
//! (projected - observed) / sigma per observation, ordered by frame, so a frame's columns are
//! non-zero on one block of rows: the problem declares that arrow layout
//! ([`collinear_geom::ArrowLayout`]), and the Levenberg-Marquardt solver forms the normal
//! matrix by block and eliminates the frames.
//!
//! Jacobian: camera 0's rows are the single-camera kernel ([`crate::problem`]) with the frame's
//! pose. For camera c > 0 the kernel runs with cam_from_rig_c as the pose and the point in the
//! rig frame q = R_f p + t_f as the "target point": it writes the intrinsics and cam_from_rig
//! columns and returns d px / d q, which the chain rule carries to the frame:
//! d q / d aa_f = -[R_f p]x J_l(aa_f), d q / d t_f = I.
//!
//! Method. (1) Each camera alone: by default photogrammetric self-calibration
//! ([`crate::calibrate_psc`]: robust stage, data snooping, model selection), whose rejected
//! observations are removed and whose chosen model is kept; or a given model or camera.
//! (2) cam_from_rig_c from the frames both camera 0 and camera c saw: each gives
//! cam_c_from_target (cam_0_from_target)^-1; their rotations are averaged by the geodesic L1
//! median (Weiszfeld's iteration on SO(3), from the sample closest to all others) and their
//! translations by the geometric median, so a few bad single-camera poses do not move the
//! start. A frame whose relative pose is far from that median (the images were not taken at
//! the same instant, or the frame numbers are wrong) is an error. (3) rig_from_world_f from
//! camera 0's pose of the frame, or from another camera's through its cam_from_rig. Frames seen
//! by one camera only stay in: they constrain that camera's intrinsics. (4) One joint
//! Levenberg-Marquardt adjustment of everything. Covariance sigma0^2 N^-1, sigma0^2 =
//! r^T r / (m - n); only the leading block of N^-1 (intrinsics and extrinsics) is formed.

use std::collections::{BTreeMap, HashSet};

use collinear_camera::{Camera, LensModel};
use collinear_geom::robust::median;
use collinear_geom::rotation::{angle_axis_to_matrix, matrix_to_angle_axis, skew};
use collinear_geom::transform::Rigid3;
use collinear_geom::{levenberg_marquardt, ArrowLayout, LeastSquaresProblem, LmOptions};
use collinear_io::{ObservationSet, TargetField};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, SMatrix, Vector2, Vector3, Vector6};

use crate::problem::{
    pose_factors, projectors_or_nan, write_reprojection, IntrinsicColumns, ObservationRows,
    POSE_DOF,
};
use crate::refine::{leading_columns_of_inverse, rms_from_sums};
use crate::{
    calibrate_psc, initialise_planar, refine_calibration, CalibError, ImageResidualStats,
    PscOptions, RefineOptions, RejectedObservation, Result,
};

/// How one camera of a rig is initialised (and which lens model it keeps).
#[derive(Clone, Debug)]
pub enum RigCameraStart {
    /// Photogrammetric self-calibration of the camera alone ([`crate::calibrate_psc`] with
    /// [`RigOptions::psc`]): it chooses the lens model and removes gross errors.
    Psc,
    /// This lens model, initialised in closed form and refined alone; no outlier removal.
    Model(LensModel),
    /// This camera (model and parameters, e.g. an earlier calibration): the start of the joint
    /// adjustment, and its value with [`RigOptions::fix_intrinsics`]; no outlier removal.
    Camera(Camera),
}

/// Settings of [`calibrate_rig`]; the default: psc for every camera, intrinsics adjusted, 1 px
/// relative weights, psc's and the solver's defaults.
#[derive(Clone, Debug, Default)]
pub struct RigOptions {
    /// Per camera (index as in the observation set); empty: [`RigCameraStart::Psc`] for all.
    pub cameras: Vec<RigCameraStart>,
    /// Hold every camera's intrinsics at the start value and adjust only the extrinsics and the
    /// frame poses (OpenCV's `CALIB_FIX_INTRINSIC`).
    pub fix_intrinsics: bool,
    /// A priori standard deviation of observations without their own, pixels; `None`: 1 px
    /// as a relative weight (then the sigmas come from the a posteriori sigma0 alone). Also the
    /// [`PscOptions::sigma_px`] of the per-camera psc runs.
    pub sigma_px: Option<f64>,
    /// The per-camera psc settings (candidates, robust stage, snooping level); its `sigma_px`
    /// is replaced by [`RigOptions::sigma_px`], and its board warp and target estimation are
    /// off (the joint adjustment keeps the target as given).
    pub psc: PscOptions,
    /// The joint adjustment's solver settings.
    pub lm: LmOptions,
}

/// One camera of a calibrated rig.
#[derive(Clone, Debug)]
pub struct RigCamera {
    /// The camera's name in the observation set.
    pub name: String,
    pub camera: Camera,
    /// The lens model's name (`LensModel::name`).
    pub model_name: String,
    /// Standard deviation of each intrinsic (model order, the parameter's units; 0 when held).
    pub param_sigmas: Vec<f64>,
    /// `cam_from_rig` (identity for camera 0): rotation, and translation in target units.
    pub cam_from_rig: Rigid3,
    /// Covariance of (angle-axis (rad), translation (target units)) of `cam_from_rig`; zero
    /// for camera 0, which defines the rig frame.
    pub cam_from_rig_covariance: Matrix6<f64>,
    /// Square roots of its diagonal.
    pub cam_from_rig_sigmas: [f64; 6],
    /// Images and observations of this camera in the joint adjustment.
    pub num_images: usize,
    pub num_points: usize,
    /// RMS of its pixel residual lengths, sqrt(sum |d|^2 / N).
    pub rms_px: f64,
    /// Observations its psc run removed (image indices into the rig's observation set).
    pub rejected: Vec<RejectedObservation>,
    /// Why psc chose its model (`None` when the model was given).
    pub model_choice: Option<String>,
}

/// One instant of the capture.
#[derive(Clone, Debug)]
pub struct RigFrame {
    /// The frame number of `frame_of_image`.
    pub frame: usize,
    /// `rig_from_world` (world = target frame).
    pub rig_from_world: Rigid3,
    /// Indices of the frame's images in the observation set that were adjusted.
    pub images: Vec<usize>,
}

/// Result of [`calibrate_rig`]; plain data.
#[derive(Clone, Debug)]
pub struct RigCalibration {
    /// Per camera, in observation-set order.
    pub cameras: Vec<RigCamera>,
    /// Adjusted frames, by increasing frame number.
    pub frames: Vec<RigFrame>,
    /// Per image of the observation set (0 points for images left out).
    pub per_image: Vec<ImageResidualStats>,
    /// RMS of all pixel residual lengths.
    pub rms_px: f64,
    /// A posteriori standard deviation of unit weight.
    pub sigma0: f64,
    /// Degrees of freedom m - n.
    pub redundancy: usize,
    /// Joint covariance of the extrinsics of cameras 1..K-1, 6 (K - 1) square, in camera order,
    /// each (angle-axis, translation) as in [`RigCamera::cam_from_rig_covariance`].
    pub extrinsics_covariance: DMatrix<f64>,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub iterations: usize,
}

impl RigCalibration {
    /// `cam_b_from_cam_a = cam_b_from_rig (cam_a_from_rig)^-1`: maps points of camera a's frame
    /// into camera b's. For a = 0, b = 1 it is OpenCV's `stereoCalibrate` R, T (X2 = R X1 + T),
    /// which `collinear_rectify::stereo_rectify` takes.
    pub fn cam_b_from_cam_a(&self, a: usize, b: usize) -> Result<Rigid3> {
        let (ta, tb) = (self.extrinsic(a)?, self.extrinsic(b)?);
        Ok(tb.compose(&ta.inverse()))
    }

    /// Covariance of (angle-axis (rad), translation) of [`Self::cam_b_from_cam_a`], propagated
    /// from [`Self::extrinsics_covariance`] (the cross-covariance of a and b included). The
    /// 6 x 12 Jacobian of the composition is taken by central differences: the map is smooth and
    /// linear in the translations, so with steps of 1e-6 its error (~1e-12 relative) is far
    /// below the precision of the covariance itself.
    pub fn cam_b_from_cam_a_covariance(&self, a: usize, b: usize) -> Result<Matrix6<f64>> {
        self.extrinsic(a)?;
        self.extrinsic(b)?;
        // Extrinsic parameters of the cameras involved (camera 0 has none).
        let involved: Vec<usize> = [a, b].into_iter().filter(|&c| c != 0).collect();
        let mut x = DVector::zeros(6 * involved.len());
        for (slot, &c) in involved.iter().enumerate() {
            let pose = &self.cameras[c].cam_from_rig;
            x.fixed_rows_mut::<3>(6 * slot)
                .copy_from(&pose.angle_axis());
            x.fixed_rows_mut::<3>(6 * slot + 3)
                .copy_from(&pose.translation);
        }
        let relative = |x: &DVector<f64>| -> Vector6<f64> {
            let pose_of = |c: usize| match involved.iter().position(|&i| i == c) {
                Some(slot) => Rigid3::from_angle_axis(
                    &x.fixed_rows::<3>(6 * slot).into_owned(),
                    &x.fixed_rows::<3>(6 * slot + 3).into_owned(),
                ),
                None => Rigid3::identity(),
            };
            let t = pose_of(b).compose(&pose_of(a).inverse());
            let r = matrix_to_angle_axis(&t.rotation);
            Vector6::new(
                r.x,
                r.y,
                r.z,
                t.translation.x,
                t.translation.y,
                t.translation.z,
            )
        };
        let mut jacobian = DMatrix::zeros(6, x.len());
        for col in 0..x.len() {
            let h = 1e-6 * x[col].abs().max(1.0);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[col] += h;
            xm[col] -= h;
            jacobian
                .column_mut(col)
                .copy_from(&((relative(&xp) - relative(&xm)) / (2.0 * h)));
        }
        let mut covariance = DMatrix::zeros(x.len(), x.len());
        for (sa, &ca) in involved.iter().enumerate() {
            for (sb, &cb) in involved.iter().enumerate() {
                covariance.view_mut((6 * sa, 6 * sb), (6, 6)).copy_from(
                    &self
                        .extrinsics_covariance
                        .view((6 * (ca - 1), 6 * (cb - 1)), (6, 6)),
                );
            }
        }
        let propagated = &jacobian * covariance * jacobian.transpose();
        Ok(Matrix6::from_fn(|i, j| propagated[(i, j)]))
    }

    /// Length of the baseline between cameras a and b (|translation of cam_b_from_cam_a|,
    /// target units) and its standard deviation.
    pub fn baseline(&self, a: usize, b: usize) -> Result<(f64, f64)> {
        let t = self.cam_b_from_cam_a(a, b)?.translation;
        let covariance = self.cam_b_from_cam_a_covariance(a, b)?;
        let length = t.norm();
        if length == 0.0 {
            return Ok((0.0, 0.0));
        }
        let g = t / length;
        let variance = (g.transpose() * covariance.fixed_view::<3, 3>(3, 3) * g)[(0, 0)];
        Ok((length, variance.max(0.0).sqrt()))
    }

    fn extrinsic(&self, c: usize) -> Result<&Rigid3> {
        self.cameras
            .get(c)
            .map(|camera| &camera.cam_from_rig)
            .ok_or_else(|| {
                CalibError::InvalidInput(format!(
                    "camera {c} is not in the rig (it has {} cameras, 0..{})",
                    self.cameras.len(),
                    self.cameras.len().saturating_sub(1)
                ))
            })
    }
}

/// Calibrates cameras rigidly mounted together from synchronised views of one target.
/// `observations.images[i].camera` is the camera index (0..observations.cameras.len()),
/// `frame_of_image[i]` the instant (frame) image i was taken at: images of different cameras with
/// the same frame index saw the target in the same pose. Camera 0 defines the rig frame.
///
/// See the module documentation for the method; errors name the camera, frame or image and
/// what to add or change.
pub fn calibrate_rig(
    observations: &ObservationSet,
    frame_of_image: &[usize],
    target: &TargetField,
    options: &RigOptions,
) -> Result<RigCalibration> {
    validate(observations, frame_of_image, options)?;
    let num_cameras = observations.cameras.len();
    let default_sigma_px = options.sigma_px.unwrap_or(1.0);

    // (1) Each camera alone.
    let mut working = observations.clone();
    let mut singles = Vec::with_capacity(num_cameras);
    for c in 0..num_cameras {
        let start = options.cameras.get(c).unwrap_or(&RigCameraStart::Psc);
        let single = calibrate_single(observations, target, c, start, options)?;
        for r in &single.rejected {
            working.images[r.image_index]
                .points
                .retain(|p| p.id != r.id);
        }
        singles.push(single);
    }
    let pose_of = |image: usize| singles[observations.images[image].camera].poses[image];

    // Images per (frame, camera) with a single-camera pose.
    let mut frames: BTreeMap<usize, BTreeMap<usize, usize>> = BTreeMap::new();
    for (image, &frame) in frame_of_image.iter().enumerate() {
        if pose_of(image).is_some() {
            frames
                .entry(frame)
                .or_default()
                .insert(observations.images[image].camera, image);
        }
    }

    // (2) cam_from_rig by robust averaging of the per-frame relative poses.
    let mut cam_from_rig = vec![Rigid3::identity(); num_cameras];
    for (c, slot) in cam_from_rig.iter_mut().enumerate().skip(1) {
        let shared: Vec<(usize, Rigid3)> = frames
            .iter()
            .filter_map(|(&frame, images)| {
                let p0 = pose_of(*images.get(&0)?)?;
                let pc = pose_of(*images.get(&c)?)?;
                Some((frame, pc.compose(&p0.inverse())))
            })
            .collect();
        if shared.is_empty() {
            return Err(CalibError::Undetermined(format!(
                "camera {c} (\"{}\") shares no frame with camera 0 (\"{}\"): add synchronised image pairs in which both cameras see the target (same frame number), or check frame_of_image",
                observations.cameras[c].name, observations.cameras[0].name
            )));
        }
        *slot = robust_mean_pose(&shared, c, observations, &frames, &target.units)?;
    }

    // (3) rig_from_world per frame, from camera 0 or through another camera's cam_from_rig.
    let mut frame_numbers = Vec::new();
    let mut rig_from_world = Vec::new();
    for (&frame, images) in &frames {
        let Some((&c, &image)) = images.iter().next() else {
            continue;
        };
        let Some(pose) = pose_of(image) else { continue };
        frame_numbers.push(frame);
        rig_from_world.push(cam_from_rig[c].inverse().compose(&pose));
    }

    // (4) The joint adjustment.
    let mut resolved = Vec::new();
    let mut image_of_observation = Vec::new();
    for (state_frame, frame) in frame_numbers.iter().enumerate() {
        for (&c, &image) in &frames[frame] {
            for obs in &working.images[image].points {
                let Some(p) = target.point(obs.id) else {
                    continue;
                };
                resolved.push(RigObservation {
                    camera: c,
                    frame: state_frame,
                    p_in_target: Vector3::from(p.xyz),
                    px: Vector2::new(obs.u, obs.v),
                    sigma_px: obs.sigma_px.unwrap_or(default_sigma_px),
                });
                image_of_observation.push(image);
            }
        }
    }
    let cameras: Vec<Camera> = singles.iter().map(|s| s.camera.clone()).collect();
    let problem = RigProblem::new(
        &cameras,
        options.fix_intrinsics,
        frame_numbers.len(),
        &resolved,
    );
    let (m, n) = (problem.num_residuals(), problem.num_params());
    if m <= n {
        return Err(CalibError::TooFewImages {
            usable: frame_numbers.len(),
            total: observations.images.len(),
            needed: 3,
            hint: format!("{m} residuals cannot determine {n} rig unknowns; add frames"),
        });
    }
    let x0 = problem.pack(&cameras, &cam_from_rig, &rig_from_world);
    let summary = levenberg_marquardt(&problem, x0, &options.lm)?;
    let (cameras, cam_from_rig, rig_from_world) = problem.unpack(&summary.x);
    let redundancy = m - n;
    let sigma0 = (2.0 * summary.final_cost / redundancy as f64).sqrt();

    // Precision: the leading block of N^-1 (all intrinsics, then the extrinsics).
    let num_intrinsics = problem.num_intrinsics();
    let num_extrinsics = POSE_DOF * (num_cameras - 1);
    let leading = num_intrinsics + num_extrinsics;
    let inverse = leading_columns_of_inverse(&summary.normal_matrix, leading)?;
    let variance = sigma0 * sigma0;
    let extrinsics_covariance = inverse.view(
        (num_intrinsics, num_intrinsics),
        (num_extrinsics, num_extrinsics),
    ) * variance;

    // Residual statistics per image and camera, in pixels.
    let mut residuals = DVector::zeros(m);
    problem.evaluate(&summary.x, &mut residuals, None)?;
    let mut sums = vec![(0usize, 0.0f64); observations.images.len()];
    for (k, (obs, &image)) in resolved.iter().zip(&image_of_observation).enumerate() {
        let d = Vector2::new(residuals[2 * k], residuals[2 * k + 1]) * obs.sigma_px;
        if d.x.is_finite() && d.y.is_finite() {
            sums[image].0 += 1;
            sums[image].1 += d.norm_squared();
        }
    }
    let (rms_px, per_image) = rms_from_sums(observations, &sums);

    let rig_cameras = cameras
        .into_iter()
        .zip(singles)
        .enumerate()
        .map(|(c, (camera, single))| {
            let mut param_sigmas = vec![0.0; camera.params.len()];
            for (slot, &index) in problem.free[c].iter().enumerate() {
                let col = problem.intrinsic_offsets[c] + slot;
                param_sigmas[index] = sigma0 * inverse[(col, col)].max(0.0).sqrt();
            }
            let cam_from_rig_covariance = if c == 0 {
                Matrix6::zeros()
            } else {
                let base = POSE_DOF * (c - 1);
                Matrix6::from_fn(|i, j| extrinsics_covariance[(base + i, base + j)])
            };
            let sigmas = std::array::from_fn(|i| cam_from_rig_covariance[(i, i)].max(0.0).sqrt());
            let images: Vec<usize> = (0..observations.images.len())
                .filter(|&i| observations.images[i].camera == c && per_image[i].num_points > 0)
                .collect();
            let (count, sum) = images
                .iter()
                .fold((0, 0.0), |acc, &i| (acc.0 + sums[i].0, acc.1 + sums[i].1));
            RigCamera {
                name: observations.cameras[c].name.clone(),
                model_name: camera.model.name(),
                camera,
                param_sigmas,
                cam_from_rig: cam_from_rig[c],
                cam_from_rig_covariance,
                cam_from_rig_sigmas: sigmas,
                num_images: images.len(),
                num_points: count,
                rms_px: if count > 0 {
                    (sum / count as f64).sqrt()
                } else {
                    0.0
                },
                rejected: single.rejected,
                model_choice: single.model_choice,
            }
        })
        .collect();
    let frames_out = frame_numbers
        .iter()
        .zip(rig_from_world)
        .map(|(frame, pose)| RigFrame {
            frame: *frame,
            rig_from_world: pose,
            images: frames[frame].values().copied().collect(),
        })
        .collect();
    Ok(RigCalibration {
        cameras: rig_cameras,
        frames: frames_out,
        per_image,
        rms_px,
        sigma0,
        redundancy,
        extrinsics_covariance,
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        iterations: summary.iterations,
    })
}

fn validate(
    observations: &ObservationSet,
    frame_of_image: &[usize],
    options: &RigOptions,
) -> Result<()> {
    observations
        .validate()
        .map_err(|e| CalibError::InvalidInput(format!("observations: {e}")))?;
    let num_cameras = observations.cameras.len();
    if num_cameras == 0 {
        return Err(CalibError::InvalidInput(
            "the observation set lists no camera".into(),
        ));
    }
    if frame_of_image.len() != observations.images.len() {
        return Err(CalibError::InvalidInput(format!(
            "frame_of_image has {} entries but there are {} images: give one frame number per image, in observation-set order",
            frame_of_image.len(),
            observations.images.len()
        )));
    }
    if !options.cameras.is_empty() && options.cameras.len() != num_cameras {
        return Err(CalibError::InvalidInput(format!(
            "RigOptions::cameras has {} entries for {num_cameras} cameras: give one per camera or none",
            options.cameras.len()
        )));
    }
    if let Some(s) = options.sigma_px {
        if !(s.is_finite() && s > 0.0) {
            return Err(CalibError::InvalidInput(
                "RigOptions::sigma_px must be positive".into(),
            ));
        }
    }
    for (c, info) in observations.cameras.iter().enumerate() {
        if !observations.images.iter().any(|i| i.camera == c) {
            return Err(CalibError::InvalidInput(format!(
                "camera {c} (\"{}\") has no image: add its images of the target, or remove it from the observation set",
                info.name
            )));
        }
        if let Some(RigCameraStart::Camera(camera)) = options.cameras.get(c) {
            if camera.image_size != info.image_size {
                return Err(CalibError::InvalidInput(format!(
                    "the start camera given for camera {c} (\"{}\") is {}x{} but its images are {}x{}",
                    info.name,
                    camera.image_size.width,
                    camera.image_size.height,
                    info.image_size.width,
                    info.image_size.height
                )));
            }
        }
    }
    let mut seen: HashSet<(usize, usize)> = HashSet::new();
    for (i, (image, &frame)) in observations.images.iter().zip(frame_of_image).enumerate() {
        if !seen.insert((image.camera, frame)) {
            return Err(CalibError::InvalidInput(format!(
                "image {i} (\"{}\") is a second image of camera {} in frame {frame}: each camera has at most one image per frame; check frame_of_image",
                image.name, image.camera
            )));
        }
    }
    Ok(())
}

/// A camera calibrated alone: its camera, the pose of each of its images (indexed by the rig
/// observation set's image index; `None` for other cameras' images and failed ones), and what
/// psc removed.
struct SingleCamera {
    camera: Camera,
    poses: Vec<Option<Rigid3>>,
    rejected: Vec<RejectedObservation>,
    model_choice: Option<String>,
}

fn calibrate_single(
    observations: &ObservationSet,
    target: &TargetField,
    c: usize,
    start: &RigCameraStart,
    options: &RigOptions,
) -> Result<SingleCamera> {
    let indices: Vec<usize> = (0..observations.images.len())
        .filter(|&i| observations.images[i].camera == c)
        .collect();
    let subset = ObservationSet {
        cameras: vec![observations.cameras[c].clone()],
        images: indices
            .iter()
            .map(|&i| {
                let mut image = observations.images[i].clone();
                image.camera = 0;
                image
            })
            .collect(),
    };
    let name = &observations.cameras[c].name;
    let context =
        |e: CalibError| CalibError::Undetermined(format!("camera {c} (\"{name}\") alone: {e}"));
    let refine_options = RefineOptions {
        default_sigma_px: options.sigma_px.unwrap_or(1.0),
        lm: options.lm.clone(),
        ..RefineOptions::default()
    };
    let (camera, subset_poses, rejected, model_choice) = match start {
        RigCameraStart::Psc => {
            // The joint adjustment uses the target as given (flat, nominal points), so each
            // camera's model is chosen on that same target: no warp, no estimated points.
            let psc_options = PscOptions {
                sigma_px: options.sigma_px,
                board_warp: false,
                estimate_target: false,
                ..options.psc.clone()
            };
            let psc = calibrate_psc(&subset, target, &psc_options).map_err(context)?;
            let rejected = psc
                .rejected
                .into_iter()
                .map(|r| RejectedObservation {
                    image_index: indices[r.image_index],
                    ..r
                })
                .collect();
            (
                psc.calibration.camera,
                psc.calibration.cam_from_target,
                rejected,
                Some(psc.chosen_reason),
            )
        }
        RigCameraStart::Model(model) => {
            let init = initialise_planar(&subset, target, 0, *model).map_err(context)?;
            let fit = refine_calibration(
                &subset,
                target,
                init.camera,
                &init.cam_from_target,
                &refine_options,
            )
            .map_err(context)?;
            (fit.camera, fit.cam_from_target, Vec::new(), None)
        }
        RigCameraStart::Camera(camera) => {
            // Poses with the given camera held: the closed-form start, then a refinement of the
            // poses alone.
            let init = initialise_planar(&subset, target, 0, camera.model).map_err(context)?;
            let held = RefineOptions {
                fixed: camera
                    .model
                    .param_names()
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                ..refine_options
            };
            let fit = refine_calibration(
                &subset,
                target,
                camera.clone(),
                &init.cam_from_target,
                &held,
            )
            .map_err(context)?;
            (camera.clone(), fit.cam_from_target, Vec::new(), None)
        }
    };
    let mut poses = vec![None; observations.images.len()];
    for (&i, pose) in indices.iter().zip(subset_poses) {
        poses[i] = pose;
    }
    Ok(SingleCamera {
        camera,
        poses,
        rejected,
        model_choice,
    })
}

/// The geodesic L1 median of rotations: Weiszfeld's iteration in the tangent space, started
/// at the sample with the smallest sum of angles to all others. A sample at (numerically) the
/// current estimate is skipped in an update, the usual guard of the iteration.
fn rotation_median(rotations: &[Matrix3<f64>]) -> Matrix3<f64> {
    let angle =
        |a: &Matrix3<f64>, b: &Matrix3<f64>| matrix_to_angle_axis(&(a.transpose() * b)).norm();
    let Some(mut estimate) = rotations
        .iter()
        .map(|r| (r, rotations.iter().map(|s| angle(r, s)).sum::<f64>()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(r, _)| *r)
    else {
        return Matrix3::identity();
    };
    for _ in 0..100 {
        let (mut sum, mut weight) = (Vector3::zeros(), 0.0);
        for r in rotations {
            let v = matrix_to_angle_axis(&(estimate.transpose() * r));
            let d = v.norm();
            if d > 1e-12 {
                sum += v / d;
                weight += 1.0 / d;
            }
        }
        if weight == 0.0 {
            break;
        }
        let step = sum / weight;
        estimate *= angle_axis_to_matrix(&step);
        if step.norm() < 1e-12 {
            break;
        }
    }
    estimate
}

/// The geometric median of points (Weiszfeld), started at the coordinate-wise mean.
fn geometric_median(points: &[Vector3<f64>]) -> Vector3<f64> {
    let mut estimate = points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64;
    for _ in 0..200 {
        let (mut sum, mut weight) = (Vector3::zeros(), 0.0);
        for p in points {
            let d = (p - estimate).norm();
            if d > 1e-12 {
                sum += p / d;
                weight += 1.0 / d;
            }
        }
        if weight == 0.0 {
            break;
        }
        let next = sum / weight;
        let moved = (next - estimate).norm();
        estimate = next;
        if moved <= 1e-12 * estimate.norm().max(1e-12) {
            break;
        }
    }
    estimate
}

/// A frame's relative pose this many times the median deviation from the robust mean (and
/// beyond the absolute floors below) is not noise: the single-camera poses of one frame have
/// errors of similar size, so ten medians of them is far in the tail of any plausible spread.
const INCONSISTENT_FACTOR: f64 = 10.0;
/// Deviations below these floors are never called inconsistent: 2 degrees, and 10% of the
/// baseline (a handful of frames can give a median deviation close to zero).
const INCONSISTENT_ROTATION_RAD: f64 = 0.035;
const INCONSISTENT_TRANSLATION_FRACTION: f64 = 0.1;

/// cam_c_from_rig from the relative poses of the frames camera c shares with camera 0
/// (rotation median, translation geometric median), after checking each frame against it.
fn robust_mean_pose(
    samples: &[(usize, Rigid3)],
    c: usize,
    observations: &ObservationSet,
    frames: &BTreeMap<usize, BTreeMap<usize, usize>>,
    units: &str,
) -> Result<Rigid3> {
    let rotations: Vec<Matrix3<f64>> = samples.iter().map(|(_, p)| p.rotation).collect();
    let translations: Vec<Vector3<f64>> = samples.iter().map(|(_, p)| p.translation).collect();
    let mean = Rigid3::new(rotation_median(&rotations), geometric_median(&translations));
    let rotation_dev: Vec<f64> = rotations
        .iter()
        .map(|r| matrix_to_angle_axis(&(mean.rotation.transpose() * r)).norm())
        .collect();
    let translation_dev: Vec<f64> = translations
        .iter()
        .map(|t| (t - mean.translation).norm())
        .collect();
    let rotation_limit =
        (INCONSISTENT_FACTOR * median(&rotation_dev).unwrap_or(0.0)).max(INCONSISTENT_ROTATION_RAD);
    let translation_limit = (INCONSISTENT_FACTOR * median(&translation_dev).unwrap_or(0.0))
        .max(INCONSISTENT_TRANSLATION_FRACTION * mean.translation.norm());
    for (k, (frame, _)) in samples.iter().enumerate() {
        if rotation_dev[k] > rotation_limit || translation_dev[k] > translation_limit {
            let names: Vec<&str> = frames[frame]
                .values()
                .filter(|&&i| {
                    let cam = observations.images[i].camera;
                    cam == 0 || cam == c
                })
                .map(|&i| observations.images[i].name.as_str())
                .collect();
            return Err(CalibError::InvalidInput(format!(
                "frame {frame} ({}) is inconsistent with the other {} frames: camera {c}'s pose relative to camera 0 in it differs from their median by {:.2} deg and {:.4} {units} (limits {:.2} deg, {:.4} {units}); the images of one frame must show the target in the same pose (taken at the same instant): check frame_of_image or leave the frame out",
                names.join(", "),
                samples.len() - 1,
                rotation_dev[k].to_degrees(),
                translation_dev[k],
                rotation_limit.to_degrees(),
                translation_limit
            )));
        }
    }
    Ok(mean)
}

/// One observation of the rig problem: which camera, which (state) frame.
#[derive(Clone, Copy, Debug)]
struct RigObservation {
    camera: usize,
    frame: usize,
    p_in_target: Vector3<f64>,
    px: Vector2<f64>,
    sigma_px: f64,
}

/// The joint least-squares problem of the module header.
struct RigProblem<'a> {
    cameras: &'a [Camera],
    /// Free intrinsics (model indices, increasing) per camera.
    free: Vec<Vec<usize>>,
    /// First state column of each camera's intrinsics.
    intrinsic_offsets: Vec<usize>,
    num_frames: usize,
    observations: &'a [RigObservation],
}

impl<'a> RigProblem<'a> {
    fn new(
        cameras: &'a [Camera],
        fix_intrinsics: bool,
        num_frames: usize,
        observations: &'a [RigObservation],
    ) -> Self {
        let free: Vec<Vec<usize>> = cameras
            .iter()
            .map(|c| {
                if fix_intrinsics {
                    Vec::new()
                } else {
                    (0..c.params.len()).collect()
                }
            })
            .collect();
        let intrinsic_offsets = free
            .iter()
            .scan(0, |offset, f| {
                let start = *offset;
                *offset += f.len();
                Some(start)
            })
            .collect();
        RigProblem {
            cameras,
            free,
            intrinsic_offsets,
            num_frames,
            observations,
        }
    }

    fn num_intrinsics(&self) -> usize {
        self.free.iter().map(Vec::len).sum()
    }

    /// First column of camera c's cam_from_rig (c >= 1).
    fn extrinsic_offset(&self, c: usize) -> usize {
        self.num_intrinsics() + POSE_DOF * (c - 1)
    }

    fn frame_offset(&self, frame: usize) -> usize {
        self.num_intrinsics() + POSE_DOF * (self.cameras.len() - 1 + frame)
    }

    fn pack(
        &self,
        cameras: &[Camera],
        cam_from_rig: &[Rigid3],
        rig_from_world: &[Rigid3],
    ) -> DVector<f64> {
        let mut x = DVector::zeros(self.num_params());
        for (c, camera) in cameras.iter().enumerate() {
            for (slot, &index) in self.free[c].iter().enumerate() {
                x[self.intrinsic_offsets[c] + slot] = camera.params[index];
            }
        }
        let mut put = |base: usize, pose: &Rigid3| {
            x.fixed_rows_mut::<3>(base).copy_from(&pose.angle_axis());
            x.fixed_rows_mut::<3>(base + 3).copy_from(&pose.translation);
        };
        for (c, pose) in cam_from_rig.iter().enumerate().skip(1) {
            put(self.extrinsic_offset(c), pose);
        }
        for (f, pose) in rig_from_world.iter().enumerate() {
            put(self.frame_offset(f), pose);
        }
        x
    }

    fn cameras_at(&self, x: &DVector<f64>) -> Vec<Camera> {
        self.cameras
            .iter()
            .enumerate()
            .map(|(c, camera)| {
                let mut params = camera.params.clone();
                for (slot, &index) in self.free[c].iter().enumerate() {
                    params[index] = x[self.intrinsic_offsets[c] + slot];
                }
                Camera {
                    params,
                    ..camera.clone()
                }
            })
            .collect()
    }

    fn unpack(&self, x: &DVector<f64>) -> (Vec<Camera>, Vec<Rigid3>, Vec<Rigid3>) {
        let pose = |base: usize| {
            Rigid3::from_angle_axis(
                &x.fixed_rows::<3>(base).into_owned(),
                &x.fixed_rows::<3>(base + 3).into_owned(),
            )
        };
        let cam_from_rig = (0..self.cameras.len())
            .map(|c| {
                if c == 0 {
                    Rigid3::identity()
                } else {
                    pose(self.extrinsic_offset(c))
                }
            })
            .collect();
        let rig_from_world = (0..self.num_frames)
            .map(|f| pose(self.frame_offset(f)))
            .collect();
        (self.cameras_at(x), cam_from_rig, rig_from_world)
    }
}

impl LeastSquaresProblem for RigProblem<'_> {
    fn num_params(&self) -> usize {
        self.num_intrinsics() + POSE_DOF * (self.cameras.len() - 1 + self.num_frames)
    }

    /// Every camera's intrinsics and cam_from_rig shared, one block per frame
    /// (rig_from_world), when the observations come grouped by frame (as the rig calibration
    /// resolves them).
    fn arrow_layout(&self) -> Option<ArrowLayout> {
        let rows = self
            .observations
            .iter()
            .flat_map(|obs| [Some(obs.frame), Some(obs.frame)]);
        ArrowLayout::from_row_blocks(self.frame_offset(0), POSE_DOF, self.num_frames, rows)
    }

    fn num_residuals(&self) -> usize {
        2 * self.observations.len()
    }

    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let cameras = self.cameras_at(x);
        let Some(projectors) = projectors_or_nan(&cameras, residuals) else {
            return Ok(());
        };
        let extrinsics = pose_factors(x, (1..self.cameras.len()).map(|c| self.extrinsic_offset(c)));
        let frames = pose_factors(x, (0..self.num_frames).map(|f| self.frame_offset(f)));
        let mut d_px_d_params = Vec::new();
        for (k, obs) in self.observations.iter().enumerate() {
            let c = obs.camera;
            let columns = IntrinsicColumns {
                free: &self.free[c],
                fx_from_fy: None,
                first_column: self.intrinsic_offsets[c],
            };
            let frame_column = self.frame_offset(obs.frame);
            let frame = &frames[obs.frame];
            if c == 0 {
                let rows = ObservationRows {
                    row: 2 * k,
                    pose_column: frame_column,
                    observed: &obs.px,
                    sigma_px: obs.sigma_px,
                };
                write_reprojection(
                    &projectors[0],
                    frame,
                    &obs.p_in_target,
                    &rows,
                    &columns,
                    residuals,
                    jacobian.as_deref_mut(),
                    &mut d_px_d_params,
                );
                continue;
            }
            let (rotation, left_jacobian, translation) = frame;
            let rotated = rotation * obs.p_in_target;
            let p_in_rig = rotated + translation;
            let rows = ObservationRows {
                row: 2 * k,
                pose_column: self.extrinsic_offset(c),
                observed: &obs.px,
                sigma_px: obs.sigma_px,
            };
            let d_px_d_rig = write_reprojection(
                &projectors[c],
                &extrinsics[c - 1],
                &p_in_rig,
                &rows,
                &columns,
                residuals,
                jacobian.as_deref_mut(),
                &mut d_px_d_params,
            );
            if let (Some(j), Some(d)) = (jacobian.as_deref_mut(), d_px_d_rig) {
                let d_aa: SMatrix<f64, 2, 3> = d * (-skew(&rotated) * left_jacobian);
                j.fixed_view_mut::<2, 3>(2 * k, frame_column)
                    .copy_from(&d_aa);
                j.fixed_view_mut::<2, 3>(2 * k, frame_column + 3)
                    .copy_from(&d);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, OpenCvTerms};

    fn camera(params: Vec<f64>) -> Camera {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        Camera::new(
            model,
            params,
            ImageSize {
                width: 640,
                height: 480,
            },
        )
        .unwrap()
    }

    /// Three cameras, two frames, points of a small board seen by all: the analytic Jacobian of
    /// the composed residual (both the direct camera-0 rows and the chained rows of cameras 1
    /// and 2) against central differences.
    #[test]
    fn jacobian_matches_finite_differences() {
        let cameras = vec![
            camera(vec![
                800.0, 790.0, 320.0, 240.0, -0.2, 0.05, 1e-3, -5e-4, 0.01,
            ]),
            camera(vec![
                700.0, 705.0, 330.0, 230.0, -0.1, 0.02, -1e-3, 4e-4, 0.004,
            ]),
            camera(vec![
                650.0, 640.0, 300.0, 250.0, 0.05, -0.01, 2e-4, 1e-4, 0.002,
            ]),
        ];
        let cam_from_rig = vec![
            Rigid3::identity(),
            Rigid3::from_angle_axis(
                &Vector3::new(0.02, -0.05, 0.01),
                &Vector3::new(-0.12, 0.003, 0.01),
            ),
            Rigid3::from_angle_axis(
                &Vector3::new(-0.03, 0.1, -0.02),
                &Vector3::new(0.1, -0.02, -0.005),
            ),
        ];
        let rig_from_world = vec![
            Rigid3::from_angle_axis(
                &Vector3::new(0.1, -0.2, 0.05),
                &Vector3::new(-0.05, -0.03, 0.5),
            ),
            Rigid3::from_angle_axis(
                &Vector3::new(-0.3, 0.1, 1.2),
                &Vector3::new(0.02, -0.01, 0.6),
            ),
        ];
        let observations: Vec<RigObservation> = (0..24)
            .map(|i| RigObservation {
                camera: i % 3,
                frame: (i / 3) % 2,
                p_in_target: Vector3::new(0.03 * (i % 4) as f64, 0.02 * (i / 4) as f64, 0.0),
                px: Vector2::new(300.0, 200.0),
                sigma_px: 0.5,
            })
            .collect();
        let problem = RigProblem::new(&cameras, false, 2, &observations);
        assert_eq!(problem.num_params(), 27 + 12 + 12);
        let x = problem.pack(&cameras, &cam_from_rig, &rig_from_world);
        let (m, n) = (problem.num_residuals(), problem.num_params());
        let mut r = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, n);
        problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        for col in 0..n {
            // Steps of at least 1e-6: the distortion coefficients are small, and a step
            // relative to them would leave the difference to round-off (|r| ~ 1e3 here).
            let h = 1e-6 * x[col].abs().max(1.0);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[col] += h;
            xm[col] -= h;
            let (mut rp, mut rm) = (DVector::zeros(m), DVector::zeros(m));
            problem.evaluate(&xp, &mut rp, None).unwrap();
            problem.evaluate(&xm, &mut rm, None).unwrap();
            let fd = (rp - rm) / (2.0 * h);
            // Central differences: O(h^2) truncation plus ~1e-16 |r| / h rounding.
            let scale = j.column(col).amax().max(1.0);
            let error = (fd - j.column(col)).amax();
            assert!(
                error < 1e-5 * scale,
                "column {col}: analytic and numeric Jacobians differ by {error} (scale {scale})"
            );
        }
        // The round trip of the state.
        let (c2, e2, f2) = problem.unpack(&x);
        assert_eq!(c2[1].params, cameras[1].params);
        assert!((e2[2].translation - cam_from_rig[2].translation).norm() < 1e-15);
        assert!((f2[1].rotation - rig_from_world[1].rotation).amax() < 1e-12);
        // Held intrinsics: only the extrinsic and frame columns remain.
        let held = RigProblem::new(&cameras, true, 2, &observations);
        assert_eq!(held.num_params(), 24);
        // Frames interleaved declare no arrow layout; grouped by frame they do, and the
        // Jacobian stays inside it.
        assert_eq!(problem.arrow_layout(), None);
        let mut grouped = observations.clone();
        grouped.sort_by_key(|obs| obs.frame);
        let problem = RigProblem::new(&cameras, false, 2, &grouped);
        let layout = problem.arrow_layout().unwrap();
        assert_eq!(layout.shared, 27 + 12);
        layout.check(m, n).unwrap();
        let mut j = DMatrix::zeros(m, n);
        problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        assert!(layout.holds(&j));
    }

    #[test]
    fn robust_means_ignore_a_minority_of_outliers() {
        let truth = angle_axis_to_matrix(&Vector3::new(0.01, -0.2, 0.03));
        let mut rotations: Vec<Matrix3<f64>> = (0..7)
            .map(|i| {
                let e = 1e-3 * Vector3::new((i as f64).sin(), (2.0 * i as f64).cos(), 0.5);
                truth * angle_axis_to_matrix(&e)
            })
            .collect();
        rotations.push(truth * angle_axis_to_matrix(&Vector3::new(0.5, 0.0, 0.0)));
        let m = rotation_median(&rotations);
        // The outlier, 0.5 rad away, moves the L1 median by less than the 1 mrad noise.
        assert!(matrix_to_angle_axis(&(truth.transpose() * m)).norm() < 2e-3);
        let mut points: Vec<Vector3<f64>> = (0..7)
            .map(|i| Vector3::new(0.1, 0.0, 0.0) + 1e-3 * Vector3::new((i as f64).cos(), 0.0, 0.0))
            .collect();
        points.push(Vector3::new(5.0, 5.0, 5.0));
        assert!((geometric_median(&points) - Vector3::new(0.1, 0.0, 0.0)).norm() < 2e-3);
    }
}
