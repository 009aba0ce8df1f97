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
//!    noise measured without any lens model, by local quadratics on the nine nearest target
//!    points of each point (a 3 x 3 neighbourhood of a grid, over which lens and perspective are
//!    second-order to well below the noise): the model leaves systematic errors many times it;
//! 4. *precision*: the rms projection standard deviation over the observed region (the cells of
//!    the uncertainty grid that hold an observation) exceeds
//!    [`MAX_PROJECTION_SIGMA_PX`]: the capture does not determine the camera.
//!
//! Under a correct model with thousands of residuals, statistics 2 and 3 are within 10-30% of
//! 1 (of the prediction and of the noise); a factor 3 in rms (9 in variance) is no chance event.

use collinear_io::{CalibrationResult, ObservationSet, TargetField, Verdict, Warning};
use nalgebra::{DMatrix, DVector, Vector2};

use crate::diagnostics::used_pixels;
use crate::Calibration;
use collinear_camera::Camera;

/// How far beyond its prediction (rms ratio) a cross-validation difference or a residual may be.
pub const FAR_FACTOR: f64 = 3.0;
/// Largest rms projection standard deviation over the image of a usable calibration, pixels.
pub const MAX_PROJECTION_SIGMA_PX: f64 = 2.0;
/// Points of a local neighbourhood of the noise estimate (the point and its 8 nearest).
const NEIGHBOURHOOD: usize = 9;
/// Terms of the local model of each pixel coordinate: 1, x, y, x^2, x y, y^2.
const LOCAL_TERMS: usize = 6;
/// Median of chi-square(6) / 6: a neighbourhood's quadratic leaves 2 (9 - 6) = 6 degrees of
/// freedom, and the median of their variance estimates is this fraction of the variance.
const MEDIAN_CHI2_6_OVER_6: f64 = 0.8914;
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
    let observed = used_pixels(used, target, &calibration.into());
    let reasons: Vec<Warning> = [
        fold_reason(&calibration.camera, &observed),
        cross_validation_reason(result),
        lack_of_fit_reason(used, target, result),
        precision_reason(&observed, result),
    ]
    .into_iter()
    .flatten()
    .collect();
    Verdict {
        usable: reasons.is_empty(),
        reasons,
        rules: format!(
            "unusable when the model folds inside the observed region, the cross-validation difference exceeds {FAR_FACTOR} times the upper end of its predicted range, the rms residual exceeds {FAR_FACTOR} times the corner noise measured by local quadratic fits, or the rms projection sigma over the observed region exceeds {MAX_PROJECTION_SIGMA_PX} px"
        ),
    }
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
            "the residuals (rms {per_coordinate:.3} px per coordinate) are more than {FAR_FACTOR} times the corner noise ({noise:.3} px, measured by local quadratic fits without any lens model): the lens model leaves systematic errors"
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

/// The corner noise per coordinate in pixels, without any lens model: for each point with at
/// least [`NEIGHBOURHOOD`] - 1 other points of its image, the quadratic from its nine nearest
/// target-plane points to their pixels (each coordinate, 6 terms: a lens and perspective to
/// second order), and its residual variance over 6 degrees of freedom; the median over all
/// neighbourhoods, divided by the median of chi-square(6)/6. `None` for a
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
            if let Some(rss) = quadratic_rss(&nearest, plane) {
                variances.push(rss / (2 * (NEIGHBOURHOOD - LOCAL_TERMS)) as f64);
            }
        }
    }
    if variances.is_empty() {
        return None;
    }
    variances.sort_by(f64::total_cmp);
    let median = variances[variances.len() / 2];
    Some((median / MEDIAN_CHI2_6_OVER_6).sqrt())
}

/// The residual sum of squares (both coordinates) of the least-squares quadratic from target
/// plane to pixels over one neighbourhood, centred at `centre`; `None` when it is singular
/// (collinear points).
fn quadratic_rss(points: &[&(Vector2<f64>, Vector2<f64>)], centre: &Vector2<f64>) -> Option<f64> {
    let scale = points
        .iter()
        .map(|p| (p.0 - centre).norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let a = DMatrix::from_fn(points.len(), LOCAL_TERMS, |i, j| {
        let d = (points[i].0 - centre) / scale;
        [1.0, d.x, d.y, d.x * d.x, d.x * d.y, d.y * d.y][j]
    });
    let svd = a.clone().svd(true, true);
    if svd.singular_values.min() < 1e-9 * svd.singular_values.max() {
        return None;
    }
    let mut rss = 0.0;
    for axis in 0..2 {
        let b = DVector::from_fn(points.len(), |i, _| points[i].1[axis]);
        let x = svd.solve(&b, 1e-12).ok()?;
        rss += (&a * x - b).norm_squared();
    }
    Some(rss)
}
