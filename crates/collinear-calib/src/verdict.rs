//! The verdict on a calibration: usable, or unusable with the reasons, from the program's own
//! checks (docs/verdict.md gives the derivation of each limit). First the data, then the
//! result. A result is unusable when
//!
//! 1. *copies*: images repeat one another's measurements exactly;
//! 2. *identical views*: fewer than [`MIN_DISTINCT_VIEWS`] poses differ;
//! 3. *noise*: the corner noise measured from each point's neighbours (crate::local_noise:
//!    trimmed local quadratics on its nearest target points, over the pixels or over the
//!    fitted camera's residuals, whichever fits better) exceeds [`MAX_CORNER_NOISE_PX`];
//! 4. *gross errors*: more than [`MAX_GROSS_ERROR_FRACTION`] of the points adjusted lie beyond
//!    5 noise sigmas of their own image from their neighbours' fit, a count that no fitted
//!    camera can hide (an image's noise is its own, shrunk toward the capture's and at most
//!    [`MAX_IMAGE_NOISE_RATIO`] times it: blur varies the noise between images; an image at
//!    that cap is named by [`noisy_images_warning`], which is no reason of the verdict);
//! 5. *not converged*: the adjustment stopped at its iteration limit;
//! 6. *fold*: the lens model has no ray at some pixel of the observed region (the observed
//!    pixels and the segments from the principal point to the outermost of them in every
//!    5-degree sector);
//! 7. *cross-validation*: the halves' calibrations differ by more than [`FAR_FACTOR`] times the
//!    upper end of the range their own covariances predict;
//! 8. *lack of fit*: the per-coordinate rms residual exceeds [`FAR_FACTOR`] times the measured
//!    corner noise;
//! 9. *precision*: the rms projection standard deviation over the observed region (the cells of
//!    the uncertainty grid that hold an observation) exceeds [`MAX_PROJECTION_SIGMA_PX`].
//!
//! Under a correct model with thousands of residuals, statistics 7 and 8 are within 10-30% of
//! 1 (of the prediction and of the noise); a factor 3 in rms (9 in variance) is no chance event.

use collinear_camera::Camera;
use collinear_io::{CalibrationResult, ObservationSet, TargetField, Verdict, Warning};
use nalgebra::Vector2;

use crate::degenerate::{copied_images, distinct_views, MIN_DISTINCT_VIEWS};
use crate::diagnostics::used_pixels;
use crate::local_noise::{
    gross_error_threshold_px, measure_local_noise, measure_local_noise_about, LocalNoise,
    GROSS_ERROR_SIGMAS, MAX_IMAGE_NOISE_RATIO, MIN_GROSS_ERROR_PX,
};
use crate::Calibration;

/// How far beyond its prediction (rms ratio) a cross-validation difference or a residual may be.
pub const FAR_FACTOR: f64 = 3.0;
/// Largest rms projection standard deviation over the image of a usable calibration, pixels.
pub const MAX_PROJECTION_SIGMA_PX: f64 = 2.0;
/// Largest corner noise of usable observations, pixels per coordinate: corner and dot
/// detectors measure to 0.02-0.5 px, and a few pixels mean blur, the wrong points or gross
/// errors everywhere.
pub const MAX_CORNER_NOISE_PX: f64 = 3.0;
/// Largest fraction of gross errors among the observations an adjustment kept: psc's snooping
/// leaves none it can find, the least-squares modes (joint, opencv) reject none and each pulls
/// the solution, and clean points at a board's edge count as gross in up to 1% of cases.
pub const MAX_GROSS_ERROR_FRACTION: f64 = 0.02;
/// Angular sectors of the fold check.
const FOLD_SECTORS: usize = 72;
/// Samples along each segment of the fold check.
const FOLD_SAMPLES: usize = 32;

/// The verdict on `result`, the analysis of `calibration` on the observations `used` (those
/// adjusted); `measured` holds every observation, those psc rejected included.
pub fn verdict(
    measured: &ObservationSet,
    used: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    result: &CalibrationResult,
) -> Verdict {
    let observed = used_pixels(used, target, &calibration.into());
    let noise = corner_noise(used, target, calibration);
    let reasons = [
        copies_reason(measured),
        distinct_views_reason(calibration),
        noise.as_ref().and_then(noise_reason),
        noise
            .as_ref()
            .and_then(|n| gross_error_reason(n, &result.mode)),
        convergence_reason(calibration),
        fold_reason(&calibration.camera, &observed),
        cross_validation_reason(result),
        noise
            .as_ref()
            .and_then(|n| lack_of_fit_reason(n.noise_px, result)),
        precision_reason(&observed, result),
    ];
    verdict_of(
        reasons,
        format!(
            "unusable when images are copies of one another, fewer than {MIN_DISTINCT_VIEWS} views differ in pose, the corner noise measured from each point's neighbours exceeds {MAX_CORNER_NOISE_PX} px, more than {:.0}% of the points kept are gross errors by that measure, the adjustment did not converge, the model folds inside the observed region, the cross-validation difference exceeds {FAR_FACTOR} times the upper end of its predicted range, the rms residual exceeds {FAR_FACTOR} times the measured corner noise, or the rms projection sigma over the observed region exceeds {MAX_PROJECTION_SIGMA_PX} px",
            100.0 * MAX_GROSS_ERROR_FRACTION
        ),
    )
}

/// The verdict of the checks that fired among `reasons` (usable when none did), with the
/// `rules` in words.
fn verdict_of(reasons: impl IntoIterator<Item = Option<Warning>>, rules: String) -> Verdict {
    let reasons: Vec<Warning> = reasons.into_iter().flatten().collect();
    Verdict {
        usable: reasons.is_empty(),
        reasons,
        rules,
    }
}

/// The verdict on a network adjustment's `result` with its `camera` (a 3D field: no board
/// neighbours to measure the noise from), with the pixels it adjusted (`observed`), whether its bundle
/// `converged`, and the a priori sigma of its marks (`sigma_px`). Checks 5, 6 and 9 as for a
/// board, and lack of fit against the a priori sigma: the rms residual per coordinate beyond
/// [`FAR_FACTOR`] times that sigma and beyond [`MAX_CORNER_NOISE_PX`], residuals no mark
/// measurement makes and that only a wrong start, wrong ids or a wrong model leave. The
/// cross-validation (check 7) stays a warning here: on DBAT's prague2016 D4 network, which
/// DBAT and PhotoModeler adjust to the same parameters, the halves differ by 8.0 px against
/// the 0.79 px their covariances allow, so the network halves' prediction is not yet one a
/// refusal can rest on (docs/verdict.md).
pub fn network_verdict(
    result: &CalibrationResult,
    camera: &Camera,
    observed: &[Vector2<f64>],
    converged: bool,
    sigma_px: f64,
) -> Verdict {
    let reasons = [
        (!converged).then(|| Warning {
            code: "unusable-not-converged".into(),
            message: "the bundle adjustment stopped without converging: the result is not a minimum of the cost".into(),
            remedy: "the start was far from the solution: give control points that orient the images, an initial camera (--hold-camera or a calibration file), or check the point ids".into(),
        }),
        fold_reason(camera, observed),
        network_lack_of_fit_reason(result, sigma_px),
        precision_reason(observed, result),
    ];
    verdict_of(
        reasons,
        format!(
            "unusable when the adjustment did not converge, the model folds inside the observed region, the rms residual per coordinate exceeds both {FAR_FACTOR} times the marks' a priori sigma and {MAX_CORNER_NOISE_PX} px, or the rms projection sigma over the observed region exceeds {MAX_PROJECTION_SIGMA_PX} px"
        ),
    )
}

fn network_lack_of_fit_reason(result: &CalibrationResult, sigma_px: f64) -> Option<Warning> {
    let per_coordinate = result.rms_px / std::f64::consts::SQRT_2;
    (per_coordinate > FAR_FACTOR * sigma_px && per_coordinate > MAX_CORNER_NOISE_PX).then(|| Warning {
        code: "unusable-lack-of-fit".into(),
        message: format!(
            "the residuals (rms {per_coordinate:.3} px per coordinate, sigma0 {:.3}) are far beyond what marks measure ({sigma_px} px a priori): the adjustment sits in a wrong minimum or the marks do not belong together",
            result.sigma0
        ),
        remedy: "check the point ids and the control file (does it belong to these images?), give control that orients at least two images, or start from a known camera".into(),
    })
}

/// The local measure of the corner noise and gross errors (check 3 and 4), on the observed
/// pixels and on the calibration's residual field, whichever reads the smaller noise: the two
/// differ only by a smooth function, so both count the same gross errors, and the smaller
/// noise is the one whose local quadratics follow the field better (a wide lens's curvature
/// inflates the first; a camera far from the data could inflate the second).
fn corner_noise(
    used: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
) -> Option<LocalNoise> {
    let raw = measure_local_noise(used, target);
    let about = measure_local_noise_about(
        used,
        target,
        &calibration.camera,
        &calibration.cam_from_target,
    );
    match (raw, about) {
        (Some(raw), Some(about)) if about.noise_px < raw.noise_px => Some(about),
        (raw, about) => raw.or(about),
    }
}

/// A warning naming the images of `measured` (every observation, those psc rejected included)
/// whose own corner noise exceeds [`MAX_IMAGE_NOISE_RATIO`] times the capture's: tested at that
/// cap, their larger errors count as gross errors, but an image whose points snooping removed
/// is in no count of the verdict and would pass unseen.
pub fn noisy_images_warning(
    measured: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
) -> Option<Warning> {
    let noise = corner_noise(measured, target, calibration)?;
    let capped: Vec<String> = noise
        .capped_images()
        .map(|i| {
            let name = measured
                .images
                .get(i.image)
                .map_or("?", |m| m.name.as_str());
            format!("{name} ({:.2} px)", i.own_px)
        })
        .collect();
    (!capped.is_empty()).then(|| Warning {
        code: "noisy-images".into(),
        message: format!(
            "{} image(s) have a corner noise, measured from each point's neighbours, more than {MAX_IMAGE_NOISE_RATIO} times the capture's {:.3} px: {}; their points are tested for gross errors at {MAX_IMAGE_NOISE_RATIO} times the capture's noise",
            capped.len(),
            noise.noise_px,
            capped.join(", ")
        ),
        remedy: "look at these images: motion blur, defocus or a wrong detection; remove them if they are not sharp views of the target".into(),
    })
}

fn copies_reason(measured: &ObservationSet) -> Option<Warning> {
    let copies = copied_images(measured);
    let (copy, original) = copies.first()?;
    let name = |i: usize| {
        measured
            .images
            .get(i)
            .map_or("?", |image| image.name.as_str())
    };
    Some(Warning {
        code: "unusable-copies".into(),
        message: format!(
            "{} image(s) repeat the measurements of another exactly (first: {} = {}): copies are not independent views, so the uncertainties would be too small and the copied view would weigh several times",
            copies.len(),
            name(*copy),
            name(*original)
        ),
        remedy: "remove the repeated images (the same file given twice, or under two names) and calibrate again".into(),
    })
}

fn distinct_views_reason(calibration: &Calibration) -> Option<Warning> {
    let posed = calibration.cam_from_target.iter().flatten().count();
    let distinct = distinct_views(&calibration.cam_from_target);
    (distinct < MIN_DISTINCT_VIEWS).then(|| Warning {
        code: "unusable-identical-views".into(),
        message: format!(
            "the {posed} images show the target from only {distinct} distinct pose(s): views that repeat one pose do not determine the focal length and principal point, whatever their number"
        ),
        remedy: "move or tilt the target (or the camera) between images: at least three poses, tilted by 20-45 degrees in different directions".into(),
    })
}

fn noise_reason(noise: &LocalNoise) -> Option<Warning> {
    (noise.noise_px > MAX_CORNER_NOISE_PX).then(|| Warning {
        code: "unusable-noise".into(),
        message: format!(
            "the corner noise, measured from each point's neighbours by local fits that no lens model can absorb, is {:.2} px, far above the 0.02-0.5 px a detector gives (limit {MAX_CORNER_NOISE_PX} px): the observations are not clean measurements of this target's points",
            noise.noise_px
        ),
        remedy: "check that the point ids and the target file belong together (rows and columns, the origin corner), that the images are in focus, and that most observations are not gross errors".into(),
    })
}

fn gross_error_reason(noise: &LocalNoise, mode: &str) -> Option<Warning> {
    let fraction = noise.gross_error_fraction();
    let (what, remedy) = if mode == "psc" {
        (
            "data snooping did not find them",
            "check the point ids against the target (a mirrored or shifted numbering makes most points wrong) and the detection: psc removes gross errors only while they are a minority",
        )
    } else {
        (
            "this mode rejects none",
            "use psc mode (the default), which finds and removes gross errors, or clean the observations",
        )
    };
    let (lo, hi) = noise
        .images
        .iter()
        .map(|i| i.noise_px)
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), n| {
            (lo.min(n), hi.max(n))
        });
    (fraction > MAX_GROSS_ERROR_FRACTION).then(|| Warning {
        code: "unusable-gross-errors".into(),
        message: format!(
            "{:.1}% of the observations adjusted are gross errors (farther from their neighbours' fit than {GROSS_ERROR_SIGMAS} times the corner noise of their image measured from the neighbours, and at least {MIN_GROSS_ERROR_PX} px: {:.2}-{:.2} px over images of {lo:.3}-{hi:.3} px noise, the capture's {:.3} px; limit {:.0}%): {what}",
            100.0 * fraction,
            gross_error_threshold_px(lo),
            gross_error_threshold_px(hi),
            noise.noise_px,
            100.0 * MAX_GROSS_ERROR_FRACTION
        ),
        remedy: remedy.into(),
    })
}

fn convergence_reason(calibration: &Calibration) -> Option<Warning> {
    (!calibration.converged).then(|| Warning {
        code: "unusable-not-converged".into(),
        message: format!(
            "the adjustment stopped at its iteration limit ({} iterations) without converging: the result is not a minimum of the cost",
            calibration.iterations
        ),
        remedy: "the start was far from the solution or the problem is ill-posed: try psc's default candidates, fewer lens parameters, or more varied views".into(),
    })
}

/// The first pixel without a ray of the region `observed` (the observed pixels) covers: check 1
/// of the module header.
pub fn first_fold_in_observed_region(
    camera: &Camera,
    observed: &[Vector2<f64>],
) -> Option<Vector2<f64>> {
    let pp = camera.model.principal_point_indices();
    let centre = Vector2::new(*camera.params.get(pp[0])?, *camera.params.get(pp[1])?);
    let mut outermost: Vec<Option<Vector2<f64>>> = vec![None; FOLD_SECTORS];
    for px in observed {
        if camera.unproject(px).is_err() {
            return Some(*px);
        }
        let d = px - centre;
        let sector = ((d.y.atan2(d.x) + std::f64::consts::PI) / std::f64::consts::TAU
            * FOLD_SECTORS as f64) as usize;
        let slot = &mut outermost[sector.min(FOLD_SECTORS - 1)];
        if slot.is_none_or(|o| (o - centre).norm() < d.norm()) {
            *slot = Some(*px);
        }
    }
    outermost.into_iter().flatten().find_map(|end| {
        (1..FOLD_SAMPLES)
            .map(|k| centre + (end - centre) * (k as f64 / FOLD_SAMPLES as f64))
            .find(|px| camera.unproject(px).is_err())
    })
}

fn fold_reason(camera: &Camera, observed: &[Vector2<f64>]) -> Option<Warning> {
    let px = first_fold_in_observed_region(camera, observed)?;
    Some(Warning {
        code: "unusable-fold".into(),
        message: format!(
            "the lens model {} folds over inside the observed region: pixel ({:.1}, {:.1}) has no ray",
            camera.model, px.x, px.y
        ),
        remedy: "use a lens model that stays one-to-one there: psc's default candidates include fisheye families (kannala-brandt, double-sphere, eucm, mei); with --mode joint name one with --model".into(),
    })
}

fn cross_validation_reason(result: &CalibrationResult) -> Option<Warning> {
    let cv = result.cross_validation.as_ref()?;
    let [_, hi] = cv.expected_range_px?;
    (cv.rms_px > FAR_FACTOR * hi).then(|| Warning {
        code: "unusable-cross-validation".into(),
        message: format!(
            "the two halves of the images give calibrations that differ by {:.3} px rms over the image, more than {FAR_FACTOR} times the {hi:.3} px their uncertainties allow",
            cv.rms_px
        ),
        remedy: "the model or the start is wrong for this lens, or the capture is too weak: try psc with its default candidates, add views that reach the image corners at several tilts, and check the target file".into(),
    })
}

fn lack_of_fit_reason(noise_px: f64, result: &CalibrationResult) -> Option<Warning> {
    let per_coordinate = result.rms_px / std::f64::consts::SQRT_2;
    (per_coordinate > FAR_FACTOR * noise_px).then(|| Warning {
        code: "unusable-lack-of-fit".into(),
        message: format!(
            "the residuals (rms {per_coordinate:.3} px per coordinate) are more than {FAR_FACTOR} times the corner noise ({noise_px:.3} px, measured from each point's neighbours): the lens model leaves systematic errors"
        ),
        remedy: "use a lens model with more terms or another family (psc chooses among them), check that the target file matches the printed target, and estimate the target points if the board is not flat".into(),
    })
}

/// The rms projection standard deviation over the cells of the result's uncertainty grid that
/// hold one of the `observed` pixels (the observed region; beyond it a model extrapolates, and
/// a small board in the image centre leaves the corners unknown without making the calibration
/// unusable where it was measured).
pub fn observed_projection_sigma_px(
    observed: &[Vector2<f64>],
    result: &CalibrationResult,
) -> Option<f64> {
    let grid = &result.projection_uncertainty.as_ref()?.grid;
    let size = result.camera.image_size;
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let mut covered = vec![false; grid.cols * grid.rows];
    for px in observed {
        let col = ((px.x + 0.5) / w * grid.cols as f64).floor();
        let row = ((px.y + 0.5) / h * grid.rows as f64).floor();
        if col >= 0.0 && row >= 0.0 && (col as usize) < grid.cols && (row as usize) < grid.rows {
            covered[row as usize * grid.cols + col as usize] = true;
        }
    }
    let values: Vec<f64> = grid
        .values
        .iter()
        .zip(&covered)
        .filter(|(_, o)| **o)
        .map(|(v, _)| v.unwrap_or(f64::INFINITY))
        .collect();
    if values.is_empty() {
        return None;
    }
    Some((values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt())
}

fn precision_reason(observed: &[Vector2<f64>], result: &CalibrationResult) -> Option<Warning> {
    let sigma = observed_projection_sigma_px(observed, result)?;
    (sigma > MAX_PROJECTION_SIGMA_PX).then(|| Warning {
        code: "unusable-precision".into(),
        message: format!(
            "the calibration is not determined by the capture: the rms projection standard deviation over the observed region is {sigma:.2} px (limit {MAX_PROJECTION_SIGMA_PX} px)"
        ),
        remedy: "add views: the target tilted by 20-45 degrees in different directions, and covering the whole image, corners included".into(),
    })
}
