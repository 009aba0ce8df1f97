//! Network-design diagnostics of a capture, and the warnings that say what to add.
//!
//! - Coverage: observations per cell of a grid over the sensor, and the fraction of cells hit.
//!   Distortion is largest and least constrained at the sensor's edges and corners, so each of
//!   the four corner regions and four edge regions (the outer `region_fraction` of the width or
//!   height) with fewer than `min_region_points` observations gets a warning naming it.
//! - Tilt and roll per image, from `cam_from_target`: tilt is the angle between the target's
//!   normal and the optical axis, roll the angle of the target's x axis about the optical axis.
//!   The focal length is determined by the *difference* of the board orientations (Zhang: views
//!   of parallel planes leave it free), so the warning is on the largest angle between any two
//!   target normals.
//! - Too few images for the number of intrinsics (a rule of thumb: at least
//!   max(6, number of free intrinsics) posed images, so that every parameter is seen from
//!   several independent views).
//! - Parameters the data cannot determine: pairs with |correlation| above a threshold, and free
//!   parameters whose standard deviation exceeds their magnitude.
//! - The sigma0 test, when it failed.

use collinear_camera::Camera;
use collinear_geom::Rigid3;
use collinear_io::{
    CaptureDiagnostics, ImageGrid, ObservationSet, Sigma0Test, TargetField, Warning,
};
use nalgebra::{DMatrix, Vector2, Vector3};

use crate::Calibration;

/// Thresholds of the diagnostics.
#[derive(Clone, Debug)]
pub struct DiagnosticsOptions {
    /// Coverage grid (columns, rows).
    pub coverage_grid: (usize, usize),
    /// Width of the corner and edge regions, as a fraction of the image width / height.
    pub region_fraction: f64,
    /// A region with fewer observations than this gets a warning.
    pub min_region_points: usize,
    /// The largest angle between two target normals below which the views count as parallel.
    pub min_tilt_spread_deg: f64,
    /// |rho| above which two parameters are flagged as not separable.
    pub max_abs_correlation: f64,
}

impl Default for DiagnosticsOptions {
    fn default() -> Self {
        DiagnosticsOptions {
            coverage_grid: (8, 6),
            region_fraction: 0.2,
            min_region_points: 5,
            min_tilt_spread_deg: 10.0,
            max_abs_correlation: 0.95,
        }
    }
}

/// Tilt and roll of one `cam_from_target` rotation, degrees.
pub fn tilt_roll_deg(cam_from_target: &collinear_geom::transform::Rigid3) -> (f64, f64) {
    let r = &cam_from_target.rotation;
    let normal: Vector3<f64> = r.column(2).into_owned();
    let x_axis: Vector3<f64> = r.column(0).into_owned();
    let tilt = normal.z.abs().min(1.0).acos().to_degrees();
    let roll = x_axis.y.atan2(x_axis.x).to_degrees();
    (tilt, roll)
}

/// What the diagnostics read of a calibrated camera: the planar route's [`Calibration`] or a
/// network adjustment's result.
#[derive(Clone, Copy, Debug)]
pub struct DiagnosedCamera<'a> {
    pub camera: &'a Camera,
    /// Per image of the observations (same order): `cam_from_target`, `None` if not posed.
    /// The target frame's z axis is the normal the tilt is measured from.
    pub cam_from_target: &'a [Option<Rigid3>],
    /// Standard deviations of the camera parameters (model order; 0 = held).
    pub param_sigmas: &'a [f64],
    /// Their correlations (model order).
    pub correlations: &'a DMatrix<f64>,
}

impl<'a> From<&'a Calibration> for DiagnosedCamera<'a> {
    fn from(c: &'a Calibration) -> Self {
        DiagnosedCamera {
            camera: &c.camera,
            cam_from_target: &c.cam_from_target,
            param_sigmas: &c.param_sigmas,
            correlations: &c.correlations,
        }
    }
}

/// Observed pixels of the observations that resolve against the target in posed images.
pub(crate) fn used_pixels(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &DiagnosedCamera,
) -> Vec<Vector2<f64>> {
    let ids: std::collections::HashSet<u32> = target.points.iter().map(|p| p.id).collect();
    observations
        .images
        .iter()
        .enumerate()
        .filter(|(i, _)| matches!(calibration.cam_from_target.get(*i), Some(Some(_))))
        .flat_map(|(_, image)| image.points.iter())
        .filter(|p| ids.contains(&p.id))
        .map(|p| Vector2::new(p.u, p.v))
        .collect()
}

fn warning(code: &str, message: String, remedy: String) -> Warning {
    Warning {
        code: code.into(),
        message,
        remedy,
    }
}

/// The diagnostics of a calibrated capture and their warnings (the sigma0 test's warning too,
/// when `sigma0_test` is given and failed).
pub fn capture_diagnostics(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    sigma0_test: Option<&Sigma0Test>,
    options: &DiagnosticsOptions,
) -> (CaptureDiagnostics, Vec<Warning>) {
    capture_diagnostics_of(
        observations,
        target,
        &DiagnosedCamera::from(calibration),
        sigma0_test,
        options,
    )
}

/// [`capture_diagnostics`] of any calibrated camera (a network's, say): sensor coverage and
/// its regions, tilt and roll of every posed image, the number of images for the free
/// parameters, correlations and undetermined parameters, and the sigma0 test.
pub fn capture_diagnostics_of(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &DiagnosedCamera,
    sigma0_test: Option<&Sigma0Test>,
    options: &DiagnosticsOptions,
) -> (CaptureDiagnostics, Vec<Warning>) {
    let size = calibration.camera.image_size;
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let pixels = used_pixels(observations, target, calibration);
    let mut warnings = Vec::new();

    let (cols, rows) = (
        options.coverage_grid.0.max(1),
        options.coverage_grid.1.max(1),
    );
    let mut counts = vec![0usize; cols * rows];
    for p in &pixels {
        // Pixel centres run from -0.5 to w - 0.5: shift by half a pixel to the cell.
        let c = (((p.x + 0.5) / w * cols as f64).floor().max(0.0) as usize).min(cols - 1);
        let r = (((p.y + 0.5) / h * rows as f64).floor().max(0.0) as usize).min(rows - 1);
        counts[r * cols + c] += 1;
    }
    let covered = counts.iter().filter(|&&c| c > 0).count();
    let coverage = ImageGrid {
        cols,
        rows,
        values: counts.iter().map(|&c| Some(c as f64)).collect(),
    };

    region_warnings(&pixels, w, h, options, &mut warnings);

    let mut tilt_deg = Vec::new();
    let mut roll_deg = Vec::new();
    let mut normals = Vec::new();
    for pose in calibration.cam_from_target.iter().flatten() {
        let (t, r) = tilt_roll_deg(pose);
        tilt_deg.push(t);
        roll_deg.push(r);
        normals.push(pose.rotation.column(2).into_owned());
    }
    tilt_warning(&normals, calibration, options, &mut warnings);

    let free: Vec<usize> = (0..calibration.param_sigmas.len())
        .filter(|&i| calibration.param_sigmas[i] > 0.0)
        .collect();
    let needed = free.len().max(6);
    if normals.len() < needed {
        warnings.push(warning(
            "few-images",
            format!(
                "only {} images for a model with {} free intrinsics ({}): each parameter is seen from too few independent views",
                normals.len(),
                free.len(),
                calibration.camera.model.name()
            ),
            format!(
                "add images (at least {needed}, better 15-25), with the target at different places, tilts and rolls; or choose a model with fewer terms"
            ),
        ));
    }
    determinability_warnings(calibration, &free, options, &mut warnings);

    if let Some(t) = sigma0_test.filter(|t| !t.passed) {
        let sigma0 = t.a_priori * (t.chi_square / t.dof as f64).sqrt();
        let (message, remedy) = if sigma0 > t.upper {
            (
                format!(
                    "sigma0 = {sigma0:.3} is above its acceptance interval [{:.3}, {:.3}] (a priori {}, chi-square test at alpha {}): the residuals are larger than the a priori sigmas say",
                    t.lower, t.upper, t.a_priori, t.alpha
                ),
                "check for a too small lens model, a non-flat target, remaining gross errors, or give a larger a priori sigma for the corners".to_string(),
            )
        } else {
            (
                format!(
                    "sigma0 = {sigma0:.3} is below its acceptance interval [{:.3}, {:.3}] (a priori {}, chi-square test at alpha {}): the observations are more precise than the a priori sigmas say",
                    t.lower, t.upper, t.a_priori, t.alpha
                ),
                format!(
                    "give the corners' real precision as the a priori sigma (--sigma-px; about {sigma0:.2} times the one used), so that the standard deviations and tests mean what they say"
                ),
            )
        };
        warnings.push(warning("sigma0-test", message, remedy));
    }

    let diagnostics = CaptureDiagnostics {
        coverage,
        coverage_fraction: covered as f64 / (cols * rows) as f64,
        tilt_deg,
        roll_deg,
    };
    (diagnostics, warnings)
}

fn region_warnings(
    pixels: &[Vector2<f64>],
    w: f64,
    h: f64,
    options: &DiagnosticsOptions,
    warnings: &mut Vec<Warning>,
) {
    let f = options.region_fraction;
    // -1: the low side, 1: the high side, 0: the middle, for each axis.
    let side = |x: f64, extent: f64| {
        let t = (x + 0.5) / extent;
        if t < f {
            -1
        } else if t >= 1.0 - f {
            1
        } else {
            0
        }
    };
    let regions: [((i32, i32), &str); 8] = [
        ((-1, -1), "top-left corner"),
        ((1, -1), "top-right corner"),
        ((-1, 1), "bottom-left corner"),
        ((1, 1), "bottom-right corner"),
        ((-1, 0), "left edge"),
        ((1, 0), "right edge"),
        ((0, -1), "top edge"),
        ((0, 1), "bottom edge"),
    ];
    for ((sx, sy), name) in regions {
        let count = pixels
            .iter()
            .filter(|p| side(p.x, w) == sx && side(p.y, h) == sy)
            .count();
        if count < options.min_region_points {
            let code = if sx != 0 && sy != 0 {
                "coverage-corner"
            } else {
                "coverage-edge"
            };
            warnings.push(warning(
                code,
                format!(
                    "the {name} of the sensor (outer {:.0}%) has {count} observations: the lens distortion there is extrapolated, not measured",
                    100.0 * f
                ),
                format!(
                    "add images with the target near the {name}, so that its points reach the outer {:.0}% of the image",
                    100.0 * f
                ),
            ));
        }
    }
}

fn tilt_warning(
    normals: &[Vector3<f64>],
    calibration: &DiagnosedCamera,
    options: &DiagnosticsOptions,
    warnings: &mut Vec<Warning>,
) {
    if normals.len() < 2 {
        return;
    }
    let mut spread = 0.0f64;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            spread = spread.max(a.dot(b).abs().min(1.0).acos().to_degrees());
        }
    }
    if spread >= options.min_tilt_spread_deg {
        return;
    }
    let focal: Vec<String> = calibration
        .camera
        .model
        .focal_indices()
        .iter()
        .map(|&i| {
            let value = calibration.camera.params[i];
            format!(
                "{} = {value:.1} +- {:.1} px",
                calibration.camera.model.param_names()[i],
                calibration.param_sigmas[i]
            )
        })
        .collect();
    warnings.push(warning(
        "tilt-diversity",
        format!(
            "all views are nearly parallel: the largest angle between two target orientations is {spread:.1} deg (< {} deg), a degenerate configuration for the focal length ({})",
            options.min_tilt_spread_deg,
            focal.join(", ")
        ),
        "add images with the target tilted by 20-45 degrees about different axes (left/right and up/down)".into(),
    ));
}

fn determinability_warnings(
    calibration: &DiagnosedCamera,
    free: &[usize],
    options: &DiagnosticsOptions,
    warnings: &mut Vec<Warning>,
) {
    let names = calibration.camera.model.param_names();
    let mut pairs = Vec::new();
    for (a, &i) in free.iter().enumerate() {
        for &j in &free[a + 1..] {
            let rho = calibration.correlations[(i, j)];
            if rho.abs() > options.max_abs_correlation {
                pairs.push(format!("{}-{} {rho:+.3}", names[i], names[j]));
            }
        }
    }
    if !pairs.is_empty() {
        warnings.push(warning(
            "high-correlation",
            format!(
                "parameters the data cannot separate (|rho| > {}): {}",
                options.max_abs_correlation,
                pairs.join(", ")
            ),
            "add images that cover the sensor corners and vary tilt and distance, or hold one parameter of each pair fixed (a smaller lens model)".into(),
        ));
    }
    let weak: Vec<String> = free
        .iter()
        .filter(|&&i| calibration.param_sigmas[i] > calibration.camera.params[i].abs())
        .map(|&i| {
            format!(
                "{} = {:.3e} +- {:.3e}",
                names[i], calibration.camera.params[i], calibration.param_sigmas[i]
            )
        })
        .collect();
    if !weak.is_empty() {
        warnings.push(warning(
            "undetermined-parameter",
            format!(
                "parameters smaller than their standard deviation, i.e. not determined by the data: {}",
                weak.join(", ")
            ),
            "fix them (leave them out of the lens model) or add images that constrain them: the target in the corners, tilted, at several distances".into(),
        ));
    }
}
