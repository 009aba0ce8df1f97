//! An OpenCV-compatible calibration mode: `cv::calibrateCamera`'s lens model, flags, cost and
//! reported statistics, so that collinear can stand in for it.
//!
//! What is the same as OpenCV (checked against `modules/calib3d/src/calibration.cpp`, 4.x):
//! - Model: OpenCV's distortion model with 5 coefficients (k1 k2 p1 p2 k3) by default;
//!   `RATIONAL_MODEL` adds k4 k5 k6, `THIN_PRISM_MODEL` s1..s4, `TILTED_MODEL` tau_x tau_y.
//! - Cost: the plain, unweighted sum of squared pixel residuals over all points (per-point
//!   sigmas in the observations are ignored).
//! - Start: without `USE_INTRINSIC_GUESS`, principal point at the image centre ((W-1)/2, (H-1)/2
//!   in collinear's and OpenCV's common convention: pixel centres at integer coordinates), zero
//!   distortion, focal lengths from the closed form; with `FIX_ASPECT_RATIO`, fx = a * fy with
//!   fy = (fx0 + fy0) / (a + 1), a the ratio fx/fy of the initial camera (1 without one).
//! - Flags: which parameters are held (see [`OpenCvFlags`]); `FIX_ASPECT_RATIO` is a tie
//!   fx = a * fy inside the problem, not a fixed value.
//! - Statistics: rms = sqrt(sum |d|^2 / N) over the N points, per-view errors
//!   sqrt(sum_view |d|^2 / n_view), standard deviations sqrt(diag((J^T J)^-1) * s^2) with
//!   s^2 = sum |d|^2 / (2N - n), n the number of free parameters including 6 per view: the
//!   Gauss-Markov estimate, as OpenCV computes it since 4.7 (opencv/opencv#22992). OpenCV 4.6 and
//!   older divided by N - n instead (points, not residuals) and so reported deviations about
//!   sqrt(2) times larger. For free parameters these are [`Calibration::param_sigmas`]; they
//!   differ only where OpenCV masks a parameter out (fx under the aspect tie).
//!
//! What differs: the minimiser (collinear's Levenberg-Marquardt, run to its tolerances rather
//! than OpenCV's 30 iterations) and the initial poses (homographies, then a pose-only
//! refinement, instead of `solvePnP`). Both only change the path, not the optimum, as long as
//! the two reach the same minimum.

use std::str::FromStr;

use collinear_camera::{Camera, LensModel, OpenCvTerms};
use collinear_geom::LmOptions;
use collinear_io::{ObservationSet, TargetField};

use crate::refine::{refine_core, RefineSetup, Weighting};
use crate::{initialise_planar_closed_form, CalibError, Calibration, Result};

/// OpenCV's intrinsic parameter order (`CALIB_NINTRINSIC` = 18), that of
/// [`OpenCvCalibration::std_deviations_intrinsics`].
pub const OPENCV_INTRINSIC_NAMES: [&str; 18] = [
    "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4",
    "tau_x", "tau_y",
];

/// Flags of `cv::calibrateCamera` (the `CALIB_*` constants), as booleans.
///
/// Held parameters stay at their initial values: zero for distortion without
/// `USE_INTRINSIC_GUESS`, the guess with it (`ZERO_TANGENT_DIST` sets p1 = p2 = 0 in both cases).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenCvFlags {
    /// `CALIB_USE_INTRINSIC_GUESS`: start from the initial camera instead of the closed form.
    pub use_intrinsic_guess: bool,
    /// `CALIB_FIX_ASPECT_RATIO`: fx = a * fy throughout, a = fx/fy of the initial camera (1
    /// without one). fy is estimated, fx follows it.
    pub fix_aspect_ratio: bool,
    /// `CALIB_FIX_PRINCIPAL_POINT`: cx, cy held (at the image centre unless guessed).
    pub fix_principal_point: bool,
    /// `CALIB_ZERO_TANGENT_DIST`: p1 = p2 = 0, held.
    pub zero_tangent_dist: bool,
    /// `CALIB_FIX_TANGENT_DIST`: p1, p2 held at their initial values.
    pub fix_tangent_dist: bool,
    /// `CALIB_FIX_FOCAL_LENGTH`: fx, fy held at their initial values.
    pub fix_focal_length: bool,
    /// `CALIB_FIX_K1` .. `CALIB_FIX_K6`: k1..k6 held.
    pub fix_k: [bool; 6],
    /// `CALIB_RATIONAL_MODEL`: estimate k4 k5 k6.
    pub rational_model: bool,
    /// `CALIB_THIN_PRISM_MODEL`: estimate s1..s4.
    pub thin_prism_model: bool,
    /// `CALIB_FIX_S1_S2_S3_S4`: s1..s4 held.
    pub fix_s1_s2_s3_s4: bool,
    /// `CALIB_TILTED_MODEL`: estimate tau_x, tau_y (radians).
    pub tilted_model: bool,
    /// `CALIB_FIX_TAUX_TAUY`: tau_x, tau_y held.
    pub fix_taux_tauy: bool,
}

/// OpenCV's flag values (from `calib3d.hpp`), with the name each is parsed from.
const FLAG_BITS: [(&str, u32); 19] = [
    ("USE_INTRINSIC_GUESS", 0x1),
    ("FIX_ASPECT_RATIO", 0x2),
    ("FIX_PRINCIPAL_POINT", 0x4),
    ("ZERO_TANGENT_DIST", 0x8),
    ("FIX_FOCAL_LENGTH", 0x10),
    ("FIX_K1", 0x20),
    ("FIX_K2", 0x40),
    ("FIX_K3", 0x80),
    ("FIX_K4", 0x800),
    ("FIX_K5", 0x1000),
    ("FIX_K6", 0x2000),
    ("RATIONAL_MODEL", 0x4000),
    ("THIN_PRISM_MODEL", 0x8000),
    ("FIX_S1_S2_S3_S4", 0x10000),
    ("USE_LU", 0x20000),
    ("TILTED_MODEL", 0x40000),
    ("FIX_TAUX_TAUY", 0x80000),
    ("USE_QR", 0x100000),
    ("FIX_TANGENT_DIST", 0x200000),
];

const ACCEPTED: &str = "USE_INTRINSIC_GUESS, FIX_ASPECT_RATIO, FIX_PRINCIPAL_POINT, \
    ZERO_TANGENT_DIST, FIX_TANGENT_DIST, FIX_FOCAL_LENGTH, FIX_K1..FIX_K6, RATIONAL_MODEL, \
    THIN_PRISM_MODEL, FIX_S1_S2_S3_S4, TILTED_MODEL, FIX_TAUX_TAUY, USE_LU, USE_QR \
    (each optionally prefixed CALIB_), or 0";

impl OpenCvFlags {
    /// Parses OpenCV-style names joined by `|` (also `+` or `,`), e.g.
    /// `"FIX_ASPECT_RATIO|ZERO_TANGENT_DIST"` or `"CALIB_RATIONAL_MODEL"`; case-insensitive, the
    /// `CALIB_` prefix optional. `""` and `"0"` are no flags; a decimal or `0x` number is read as
    /// OpenCV's bit mask. `USE_LU` and `USE_QR` only choose OpenCV's linear solver and are
    /// accepted without effect. An unknown name is an error naming it.
    pub fn parse(text: &str) -> Result<OpenCvFlags> {
        let trimmed = text.trim();
        if let Some(bits) = parse_number(trimmed) {
            return OpenCvFlags::from_bits(bits);
        }
        let mut bits = 0;
        for part in trimmed.split(['|', '+', ',']) {
            let part = part.trim();
            if part.is_empty() || part == "0" {
                continue;
            }
            let upper = part.to_ascii_uppercase();
            let name = upper.strip_prefix("CALIB_").unwrap_or(&upper);
            let bit = FLAG_BITS
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, b)| *b)
                .ok_or_else(|| {
                    let why = match name {
                        "FIX_INTRINSIC" | "SAME_FOCAL_LENGTH" | "ZERO_DISPARITY" => {
                            " (a stereoCalibrate flag)"
                        }
                        "USE_EXTRINSIC_GUESS" => " (not supported: poses are always initialised)",
                        _ => "",
                    };
                    CalibError::InvalidInput(format!(
                        "unknown OpenCV calibration flag \"{part}\"{why}; accepted: {ACCEPTED}"
                    ))
                })?;
            bits |= bit;
        }
        OpenCvFlags::from_bits(bits)
    }

    /// From OpenCV's bit mask (`cv2.CALIB_*` values or-ed together). Unknown bits are an error.
    pub fn from_bits(bits: u32) -> Result<OpenCvFlags> {
        let known = FLAG_BITS.iter().fold(0, |acc, (_, b)| acc | b);
        if bits & !known != 0 {
            return Err(CalibError::InvalidInput(format!(
                "OpenCV calibration flags 0x{:x} include unknown bits 0x{:x}; accepted: {ACCEPTED}",
                bits,
                bits & !known
            )));
        }
        let has = |name: &str| FLAG_BITS.iter().any(|(n, b)| *n == name && bits & b != 0);
        Ok(OpenCvFlags {
            use_intrinsic_guess: has("USE_INTRINSIC_GUESS"),
            fix_aspect_ratio: has("FIX_ASPECT_RATIO"),
            fix_principal_point: has("FIX_PRINCIPAL_POINT"),
            zero_tangent_dist: has("ZERO_TANGENT_DIST"),
            fix_tangent_dist: has("FIX_TANGENT_DIST"),
            fix_focal_length: has("FIX_FOCAL_LENGTH"),
            fix_k: [
                has("FIX_K1"),
                has("FIX_K2"),
                has("FIX_K3"),
                has("FIX_K4"),
                has("FIX_K5"),
                has("FIX_K6"),
            ],
            rational_model: has("RATIONAL_MODEL"),
            thin_prism_model: has("THIN_PRISM_MODEL"),
            fix_s1_s2_s3_s4: has("FIX_S1_S2_S3_S4"),
            tilted_model: has("TILTED_MODEL"),
            fix_taux_tauy: has("FIX_TAUX_TAUY"),
        })
    }

    /// OpenCV's bit mask for these flags (`USE_LU`/`USE_QR` are not represented).
    pub fn bits(&self) -> u32 {
        let set = [
            ("USE_INTRINSIC_GUESS", self.use_intrinsic_guess),
            ("FIX_ASPECT_RATIO", self.fix_aspect_ratio),
            ("FIX_PRINCIPAL_POINT", self.fix_principal_point),
            ("ZERO_TANGENT_DIST", self.zero_tangent_dist),
            ("FIX_TANGENT_DIST", self.fix_tangent_dist),
            ("FIX_FOCAL_LENGTH", self.fix_focal_length),
            ("FIX_K1", self.fix_k[0]),
            ("FIX_K2", self.fix_k[1]),
            ("FIX_K3", self.fix_k[2]),
            ("FIX_K4", self.fix_k[3]),
            ("FIX_K5", self.fix_k[4]),
            ("FIX_K6", self.fix_k[5]),
            ("RATIONAL_MODEL", self.rational_model),
            ("THIN_PRISM_MODEL", self.thin_prism_model),
            ("FIX_S1_S2_S3_S4", self.fix_s1_s2_s3_s4),
            ("TILTED_MODEL", self.tilted_model),
            ("FIX_TAUX_TAUY", self.fix_taux_tauy),
        ];
        set.iter()
            .filter(|(_, on)| *on)
            .filter_map(|(name, _)| FLAG_BITS.iter().find(|(n, _)| n == name))
            .fold(0, |acc, (_, b)| acc | b)
    }

    /// The lens model these flags calibrate: OpenCV's coefficient vector is 5 long by default,
    /// 8 with `RATIONAL_MODEL`, 12 with `THIN_PRISM_MODEL`, 14 with `TILTED_MODEL`; groups that
    /// OpenCV carries only as held zeros (k4..k6 under `THIN_PRISM_MODEL` alone, say) are left
    /// out, which changes nothing (an intrinsic guess's values for them are dropped, where OpenCV
    /// would hold them).
    pub fn lens_model(&self) -> LensModel {
        LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: self.rational_model,
            thin_prism: self.thin_prism_model,
            tilt: self.tilted_model,
        })
    }

    /// Whether the model parameter `name` is estimated (before any tie: fx is reported free
    /// here unless the focal length is fixed; the aspect tie is handled separately).
    fn estimates(&self, name: &str) -> bool {
        match name {
            "fx" | "fy" => !self.fix_focal_length,
            "cx" | "cy" => !self.fix_principal_point,
            "p1" | "p2" => !(self.zero_tangent_dist || self.fix_tangent_dist),
            "k1" => !self.fix_k[0],
            "k2" => !self.fix_k[1],
            "k3" => !self.fix_k[2],
            "k4" => self.rational_model && !self.fix_k[3],
            "k5" => self.rational_model && !self.fix_k[4],
            "k6" => self.rational_model && !self.fix_k[5],
            "s1" | "s2" | "s3" | "s4" => self.thin_prism_model && !self.fix_s1_s2_s3_s4,
            "tau_x" | "tau_y" => self.tilted_model && !self.fix_taux_tauy,
            _ => false,
        }
    }
}

impl FromStr for OpenCvFlags {
    type Err = CalibError;
    fn from_str(s: &str) -> Result<OpenCvFlags> {
        OpenCvFlags::parse(s)
    }
}

fn parse_number(text: &str) -> Option<u32> {
    if let Some(hex) = text.strip_prefix("0x").or_else(|| text.strip_prefix("0X")) {
        return u32::from_str_radix(hex, 16).ok();
    }
    text.parse().ok()
}

/// The result of [`calibrate_opencv`], with the statistics `cv::calibrateCamera` returns.
#[derive(Clone, Debug)]
pub struct OpenCvCalibration {
    /// collinear's view: camera (model [`OpenCvFlags::lens_model`]), poses, Gauss-Markov
    /// sigmas (fx's under the aspect tie is a * sigma_fy) and correlations.
    pub calibration: Calibration,
    /// OpenCV's returned value: sqrt(sum |d|^2 / N) over all N points, pixels.
    pub rms: f64,
    /// OpenCV's perViewErrors, per image of the observation set: sqrt(sum |d|^2 / n) over the
    /// view's n points, pixels; NaN for an image that was left out (no pose).
    pub per_view_errors: Vec<f64>,
    /// OpenCV's stdDeviationsIntrinsics (OpenCV >= 4.7), in [`OPENCV_INTRINSIC_NAMES`] order, in
    /// each parameter's units: 0 for held or absent parameters, and for fx under the aspect tie
    /// (OpenCV masks it out; [`Calibration::param_sigmas`] has its a * sigma_fy).
    pub std_deviations_intrinsics: Vec<f64>,
    /// OpenCV's stdDeviationsExtrinsics per image: (rx, ry, rz) of the angle-axis vector in
    /// radians and (tx, ty, tz) in target units, of `cam_from_target`; `None` for an image
    /// that was left out.
    pub std_deviations_extrinsics: Vec<Option<[f64; 6]>>,
    /// The aspect ratio a = fx / fy held under `FIX_ASPECT_RATIO`.
    pub aspect_ratio: Option<f64>,
    /// sum |d|^2 over all points at the optimum, pixels^2 (OpenCV's cost, twice collinear's).
    pub sum_squared_px: f64,
    /// N, the number of points.
    pub num_points: usize,
    /// n, the number of free parameters (intrinsics after ties, plus 6 per posed image).
    pub num_free_params: usize,
}

/// OpenCV's bounds on a held aspect ratio.
const MIN_ASPECT: f64 = 0.01;
const MAX_ASPECT: f64 = 100.0;

/// Calibrates camera 0 of `observations` from its views of the planar `target` the way
/// `cv::calibrateCamera(objectPoints, imagePoints, imageSize, cameraMatrix, distCoeffs, ...,
/// flags)` does (see the module documentation for what is and is not the same).
///
/// `initial` plays the role of OpenCV's input cameraMatrix/distCoeffs: required with
/// `USE_INTRINSIC_GUESS` (parameters are taken by name, fx fy cx cy k1 ...; absent ones are
/// zero); otherwise only its fx/fy matter, as the aspect ratio under `FIX_ASPECT_RATIO`.
/// Pixels follow collinear's convention, which is OpenCV's: (0, 0) is the centre of the
/// top-left pixel.
pub fn calibrate_opencv(
    observations: &ObservationSet,
    target: &TargetField,
    flags: &OpenCvFlags,
    initial: Option<Camera>,
) -> Result<OpenCvCalibration> {
    calibrate_opencv_with(observations, target, flags, initial, &LmOptions::default())
}

/// [`calibrate_opencv`] with explicit minimiser settings (for example `max_iterations` to
/// compare with OpenCV's default of 30).
pub fn calibrate_opencv_with(
    observations: &ObservationSet,
    target: &TargetField,
    flags: &OpenCvFlags,
    initial: Option<Camera>,
    lm: &LmOptions,
) -> Result<OpenCvCalibration> {
    let model = flags.lens_model();
    crate::refine::check_adjustment_memory(observations, model.num_params(), lm)?;
    let size = observations
        .cameras
        .first()
        .ok_or_else(|| CalibError::InvalidInput("the observations have no camera".into()))?
        .image_size;
    let aspect = if flags.fix_aspect_ratio {
        let a = match &initial {
            Some(camera) => focal_of(camera, "fx")? / focal_of(camera, "fy")?,
            None => 1.0,
        };
        if !(MIN_ASPECT..=MAX_ASPECT).contains(&a) {
            return Err(CalibError::InvalidInput(format!(
                "FIX_ASPECT_RATIO: the initial camera's aspect ratio fx/fy = {a} is outside [{MIN_ASPECT}, {MAX_ASPECT}]"
            )));
        }
        Some(a)
    } else {
        None
    };
    let init = initialise_planar_closed_form(observations, target, 0, model)?;
    let mut params = if flags.use_intrinsic_guess {
        let guess = initial.as_ref().ok_or_else(|| {
            CalibError::InvalidInput(
                "USE_INTRINSIC_GUESS needs an initial camera (OpenCV's input cameraMatrix and distCoeffs)"
                    .into(),
            )
        })?;
        guess_params(guess, model, size)?
    } else {
        let mut p = init.camera.params.clone();
        if let Some(a) = aspect {
            // initIntrinsicParams2D: keep the mean focal length, impose the ratio.
            let fy = (p[0] + p[1]) / (a + 1.0);
            p[0] = a * fy;
            p[1] = fy;
        }
        p
    };
    let names = model.param_names();
    if flags.zero_tangent_dist {
        for (value, name) in params.iter_mut().zip(&names) {
            if matches!(*name, "p1" | "p2") {
                *value = 0.0;
            }
        }
    }
    let camera = Camera::new(model, params, size)?;

    // Poses for this camera first (intrinsics held): the closed-form poses belong to the
    // closed-form focal length, not to the aspect-tied or guessed camera.
    let pose_setup = RefineSetup {
        free_intrinsics: Vec::new(),
        fx_from_fy: None,
        board_warp: None,
        weighting: Weighting::Unit,
        lm,
    };
    let posed = refine_core(
        observations,
        target,
        camera.clone(),
        &init.cam_from_target,
        &pose_setup,
    )?;

    let free_intrinsics: Vec<usize> = (0..names.len())
        .filter(|&i| flags.estimates(names[i]) && !(aspect.is_some() && i == 0))
        .collect();
    let setup = RefineSetup {
        free_intrinsics: free_intrinsics.clone(),
        fx_from_fy: aspect,
        board_warp: None,
        weighting: Weighting::Unit,
        lm,
    };
    let refined = refine_core(
        observations,
        target,
        camera,
        &posed.calibration.cam_from_target,
        &setup,
    )?;

    let normal = &refined.normal_matrix;
    let num_free_params = normal.nrows();
    let inverse = normal
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .ok_or_else(|| {
            CalibError::Undetermined("the normal matrix is singular; hold more parameters".into())
        })?;
    // Residuals (2 per point) minus parameters, as OpenCV >= 4.7 (see the module documentation).
    let dof = 2.0 * refined.num_points as f64 - num_free_params as f64;
    let sigma2 = if dof > 0.0 {
        refined.sum_squared_px / dof
    } else {
        f64::INFINITY
    };
    let std_of = |slot: usize| (inverse[(slot, slot)] * sigma2).sqrt();
    let mut std_deviations_intrinsics = vec![0.0; OPENCV_INTRINSIC_NAMES.len()];
    for (slot, &index) in free_intrinsics.iter().enumerate() {
        if let Some(k) = OPENCV_INTRINSIC_NAMES
            .iter()
            .position(|n| *n == names[index])
        {
            std_deviations_intrinsics[k] = std_of(slot);
        }
    }
    let calibration = refined.calibration;
    let mut std_deviations_extrinsics = vec![None; observations.images.len()];
    for (pose, &image) in refined.image_of_pose.iter().enumerate() {
        let base = free_intrinsics.len() + 6 * pose;
        let mut s = [0.0; 6];
        for (k, value) in s.iter_mut().enumerate() {
            *value = std_of(base + k);
        }
        std_deviations_extrinsics[image] = Some(s);
    }
    let per_view_errors = calibration
        .per_image
        .iter()
        .zip(&calibration.cam_from_target)
        .map(|(stats, pose)| {
            if pose.is_some() && stats.num_points > 0 {
                stats.rms_px
            } else {
                f64::NAN
            }
        })
        .collect();
    Ok(OpenCvCalibration {
        rms: calibration.rms_px,
        calibration,
        per_view_errors,
        std_deviations_intrinsics,
        std_deviations_extrinsics,
        aspect_ratio: aspect,
        sum_squared_px: refined.sum_squared_px,
        num_points: refined.num_points,
        num_free_params,
    })
}

fn focal_of(camera: &Camera, name: &str) -> Result<f64> {
    let names = camera.model.param_names();
    let index = names
        .iter()
        .position(|n| *n == name)
        .or_else(|| names.iter().position(|n| *n == "c"))
        .ok_or_else(|| {
            CalibError::InvalidInput(format!(
                "the initial camera (model {}) has no focal length {name}",
                camera.model
            ))
        })?;
    Ok(camera.params[index])
}

/// The guess as parameters of `model`, by name, with OpenCV's checks of an intrinsic guess.
fn guess_params(
    guess: &Camera,
    model: LensModel,
    size: collinear_camera::ImageSize,
) -> Result<Vec<f64>> {
    let guess_names = guess.model.param_names();
    let value = |name: &str| {
        guess_names
            .iter()
            .position(|n| *n == name)
            .map(|i| guess.params[i])
    };
    if value("skew").is_some_and(|s| s.abs() > 1e-5) {
        return Err(CalibError::InvalidInput(
            "USE_INTRINSIC_GUESS: non-zero skew is not supported (as in OpenCV)".into(),
        ));
    }
    let fx = focal_of(guess, "fx")?;
    let fy = focal_of(guess, "fy")?;
    let (cx, cy) = match (value("cx"), value("cy")) {
        (Some(cx), Some(cy)) => (cx, cy),
        _ => {
            return Err(CalibError::InvalidInput(format!(
                "USE_INTRINSIC_GUESS: the initial camera (model {}) has no principal point",
                guess.model
            )))
        }
    };
    if !(fx > 0.0 && fy > 0.0) {
        return Err(CalibError::InvalidInput(format!(
            "USE_INTRINSIC_GUESS: focal lengths must be positive, got fx = {fx}, fy = {fy}"
        )));
    }
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    if !((0.0..w).contains(&cx) && (0.0..h).contains(&cy)) {
        return Err(CalibError::InvalidInput(format!(
            "USE_INTRINSIC_GUESS: the principal point ({cx}, {cy}) must be within the {w} x {h} image"
        )));
    }
    Ok(model
        .param_names()
        .iter()
        .map(|name| match *name {
            "fx" => fx,
            "fy" => fy,
            "cx" => cx,
            "cy" => cy,
            other => value(other).unwrap_or(0.0),
        })
        .collect())
}
