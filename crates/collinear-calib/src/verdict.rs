//! The verdict on a calibration: usable, or unusable with the reasons, from the program's own
//! checks (docs/verdict.md gives the derivation of each limit). A result is unusable when
//!
//! 1. *fold*: the lens model has no ray at some pixel of the observed region (the observed
//!    pixels and the segments from the principal point to the outermost of them in every
//!    5-degree sector): the model folds over where the data are, so it maps two directions to
//!    one pixel there;
//! 2. *cross-validation*: the halves' calibrations differ by more than [`FAR_FACTOR`] times the
//!    upper end of the range their own covariances predict (at the analysis's alpha): the
//!    precision claimed is not what the data reproduce;
//! 3. *lack of fit*: the per-coordinate rms residual exceeds [`FAR_FACTOR`] times the corner
//!    noise measured without any lens model, by local homographies on the nine nearest target
//!    points of each point (a 3 x 3 neighbourhood of a grid, over which a lens is a projective
//!    map to far below the noise): the model leaves systematic errors many times the noise;
//! 4. *precision*: the rms projection standard deviation over the image exceeds
//!    [`MAX_PROJECTION_SIGMA_PX`]: the capture does not determine the camera.
//!
//! Under a correct model with thousands of residuals, statistics 2 and 3 are within 10-30% of
//! 1 (of the prediction and of the noise); a factor 3 in rms (9 in variance) is no chance event.

use collinear_geom::homography::{apply_homography, estimate_homography};
use collinear_io::{CalibrationResult, ObservationSet, TargetField, Verdict, Warning};
use nalgebra::Vector2;

use crate::Calibration;

/// How far beyond its prediction (rms ratio) a cross-validation difference or a residual may be.
pub const FAR_FACTOR: f64 = 3.0;
/// Largest rms projection standard deviation over the image of a usable calibration, pixels.
pub const MAX_PROJECTION_SIGMA_PX: f64 = 2.0;
/// Points of a local neighbourhood of the noise estimate (the point and its 8 nearest).
const NEIGHBOURHOOD: usize = 9;
/// Median of chi-square(10) / 10: a neighbourhood's homography leaves 2 * 9 - 8 = 10 degrees of
/// freedom, and the median of their variance estimates is this fraction of the variance.
const MEDIAN_CHI2_10_OVER_10: f64 = 0.9342;
/// Angular sectors of the fold check.
const FOLD_SECTORS: usize = 72;
/// Samples along each segment of the fold check.
const FOLD_SAMPLES: usize = 32;

/// The verdict on `result`, the analysis of `calibration` on the observations `used`.
pub fn verdict(
    used: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    result: &CalibrationResult,
) -> Verdict {
    let reasons: Vec<Warning> = [
        fold_reason(used, calibration),
        cross_validation_reason(result),
        lack_of_fit_reason(used, target, result),
        precision_reason(result),
    ]
    .into_iter()
    .flatten()
    .collect();
    Verdict {
        usable: reasons.is_empty(),
        reasons,
        rules: format!(
            "unusable when the model folds inside the observed region, the cross-validation difference exceeds {FAR_FACTOR} times the upper end of its predicted range, the rms residual exceeds {FAR_FACTOR} times the corner noise measured by local homographies, or the rms projection sigma over the image exceeds {MAX_PROJECTION_SIGMA_PX} px"
        ),
    }
}

fn observed_pixels(used: &ObservationSet) -> Vec<Vector2<f64>> {
    used.images
        .iter()
        .filter(|image| image.camera == 0)
        .flat_map(|image| image.points.iter().map(|p| Vector2::new(p.u, p.v)))
        .collect()
}

/// The first pixel of the observed region without a ray (check 1 of the module header).
pub fn first_fold_in_observed_region(
    used: &ObservationSet,
    calibration: &Calibration,
) -> Option<Vector2<f64>> {
    let camera = &calibration.camera;
    let pp = camera.model.principal_point_indices();
    let centre = Vector2::new(
        *camera.params.get(pp[0])?,
        *camera.params.get(pp[1])?,
    );
    let pixels = observed_pixels(used);
    let mut outermost: Vec<Option<Vector2<f64>>> = vec![None; FOLD_SECTORS];
    for px in &pixels {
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

fn fold_reason(used: &ObservationSet, calibration: &Calibration) -> Option<Warning> {
    let px = first_fold_in_observed_region(used, calibration)?;
    Some(Warning {
        code: "unusable-fold".into(),
        message: format!(
            "the lens model {} folds over inside the observed region: pixel ({:.1}, {:.1}) has no ray",
            calibration.camera.model, px.x, px.y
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

fn lack_of_fit_reason(
    used: &ObservationSet,
    target: &TargetField,
    result: &CalibrationResult,
) -> Option<Warning> {
    let noise = local_noise_px(used, target)?;
    let per_coordinate = result.rms_px / std::f64::consts::SQRT_2;
    (per_coordinate > FAR_FACTOR * noise).then(|| Warning {
        code: "unusable-lack-of-fit".into(),
        message: format!(
            "the residuals (rms {per_coordinate:.3} px per coordinate) are more than {FAR_FACTOR} times the corner noise ({noise:.3} px, measured by local homographies without any lens model): the lens model leaves systematic errors"
        ),
        remedy: "use a lens model with more terms or another family (psc chooses among them), check that the target file matches the printed target, and estimate the target points if the board is not flat".into(),
    })
}

fn precision_reason(result: &CalibrationResult) -> Option<Warning> {
    let u = result.projection_uncertainty.as_ref()?;
    (u.rms_px > MAX_PROJECTION_SIGMA_PX).then(|| Warning {
        code: "unusable-precision".into(),
        message: format!(
            "the calibration is not determined by the capture: the rms projection standard deviation over the image is {:.2} px (limit {MAX_PROJECTION_SIGMA_PX} px)",
            u.rms_px
        ),
        remedy: "add views: the target tilted by 20-45 degrees in different directions, and covering the whole image, corners included".into(),
    })
}

/// The corner noise per coordinate in pixels, without any lens model: for each point with at
/// least [`NEIGHBOURHOOD`] - 1 other points of its image, the homography from its nine nearest
/// target-plane points to their pixels, and its residual variance over 10 degrees of freedom;
/// the median over all neighbourhoods, divided by the median of chi-square(10)/10. `None` for a
/// target that is not planar or a capture without such neighbourhoods.
pub fn local_noise_px(used: &ObservationSet, target: &TargetField) -> Option<f64> {
    if target.points.iter().any(|p| p.xyz[2] != 0.0) {
        return None;
    }
    let mut variances = Vec::new();
    for image in used.images.iter().filter(|image| image.camera == 0) {
        let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = image
            .points
            .iter()
            .filter_map(|p| {
                let t = target.point(p.id)?;
                Some((Vector2::new(t.xyz[0], t.xyz[1]), Vector2::new(p.u, p.v)))
            })
            .collect();
        if pairs.len() < NEIGHBOURHOOD {
            continue;
        }
        for (plane, _) in &pairs {
            let mut nearest: Vec<&(Vector2<f64>, Vector2<f64>)> = pairs.iter().collect();
            nearest.sort_by(|a, b| (a.0 - plane).norm().total_cmp(&(b.0 - plane).norm()));
            nearest.truncate(NEIGHBOURHOOD);
            let src: Vec<Vector2<f64>> = nearest.iter().map(|p| p.0).collect();
            let dst: Vec<Vector2<f64>> = nearest.iter().map(|p| p.1).collect();
            let Ok(h) = estimate_homography(&src, &dst) else {
                continue;
            };
            let rss: Option<f64> = src
                .iter()
                .zip(&dst)
                .map(|(s, d)| apply_homography(&h, s).ok().map(|m| (m - d).norm_squared()))
                .sum();
            if let Some(rss) = rss {
                variances.push(rss / (2 * NEIGHBOURHOOD - 8) as f64);
            }
        }
    }
    if variances.is_empty() {
        return None;
    }
    variances.sort_by(f64::total_cmp);
    let median = variances[variances.len() / 2];
    Some((median / MEDIAN_CHI2_10_OVER_10).sqrt())
}
