//! Least-squares fit of one lens model to another over the image area.
//!
//! Sample a `grid_cols` x `grid_rows` grid of pixels spanning the whole image (first and last
//! rows/columns on the outermost pixel centres, 0 and W-1 / H-1; (0, 0) = centre of the top-left
//! pixel), unproject each with the source camera into a camera-frame ray, drop rays more than
//! `max_angle_deg` off the optical axis (and, for a perspective target, rays with z <= 0), then
//! minimise
//!
//! ```text
//! sum_i | target.project(ray_i; params) - px_i |^2        (pixels)
//! ```
//!
//! over all target parameters with `collinear_geom::lm`, using the analytic parameter
//! Jacobian. The start copies the source's effective focal lengths and principal point (the
//! projection of the optical axis and d px / d (x/z, y/z) there) and sets every other
//! parameter to zero. The fit is exact (to rounding) when the target family contains the
//! source; otherwise the report's RMS and maximum residual say how well the target can mimic it.

use collinear_geom::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use collinear_geom::GeomError;
use nalgebra::{DMatrix, DVector, Vector2, Vector3};

use crate::error::{CameraError, Result};
use crate::model::LensModel;
use crate::Camera;

/// Settings of [`fit_model`].
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Sample columns across the image width (>= 2).
    pub grid_cols: usize,
    /// Sample rows across the image height (>= 2).
    pub grid_rows: usize,
    /// Skip rays more than this many degrees off the optical axis (e.g. 60 for a fisheye to
    /// pinhole fit). 180 keeps every ray.
    pub max_angle_deg: f64,
    /// Levenberg-Marquardt iterations before giving up.
    pub max_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            grid_cols: 30,
            grid_rows: 20,
            max_angle_deg: 180.0,
            max_iterations: 200,
        }
    }
}

/// Result of [`fit_model`].
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    /// The fitted camera (target model, same image size as the source).
    pub camera: Camera,
    /// Root-mean-square pixel distance between source and fitted projections over the samples.
    pub rms_px: f64,
    /// Largest pixel distance over the samples.
    pub max_px: f64,
    /// Number of samples used.
    pub num_samples: usize,
    /// Levenberg-Marquardt iterations used.
    pub iterations: usize,
}

struct Sample {
    ray: Vector3<f64>,
    px: Vector2<f64>,
}

struct FitProblem<'a> {
    target: Camera,
    samples: &'a [Sample],
}

impl FitProblem<'_> {
    fn camera_at(&self, x: &DVector<f64>) -> Camera {
        Camera {
            model: self.target.model,
            params: x.iter().copied().collect(),
            image_size: self.target.image_size,
        }
    }
}

fn to_geom(e: CameraError) -> GeomError {
    GeomError::InvalidInput {
        what: e.to_string(),
    }
}

impl LeastSquaresProblem for FitProblem<'_> {
    fn num_params(&self) -> usize {
        self.target.model.num_params()
    }

    fn num_residuals(&self) -> usize {
        2 * self.samples.len()
    }

    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let m = self.num_residuals();
        let shape_ok = residuals.len() == m
            && jacobian
                .as_deref()
                .is_none_or(|j| j.shape() == (m, self.num_params()));
        if !shape_ok {
            return Err(GeomError::InvalidInput {
                what: "residual or Jacobian buffer has the wrong size".to_string(),
            });
        }
        let cam = self.camera_at(x);
        for (i, s) in self.samples.iter().enumerate() {
            let (px, d_params) = if jacobian.is_some() {
                let j = cam.project_with_jacobians(&s.ray).map_err(to_geom)?;
                (j.px, Some(j.d_px_d_params))
            } else {
                (cam.project(&s.ray).map_err(to_geom)?, None)
            };
            let r = px - s.px;
            residuals[2 * i] = r.x;
            residuals[2 * i + 1] = r.y;
            if let (Some(jac), Some(d)) = (jacobian.as_deref_mut(), d_params) {
                jac.rows_mut(2 * i, 2).copy_from(&d);
            }
        }
        Ok(())
    }
}

fn check_options(options: &FitOptions) -> Result<()> {
    let bad = |name: &str, value: f64, reason: &str| CameraError::InvalidParameter {
        name: name.to_string(),
        value,
        reason: reason.to_string(),
    };
    if options.grid_cols < 2 || options.grid_rows < 2 {
        let n = options.grid_cols.min(options.grid_rows) as f64;
        return Err(bad(
            "grid_cols/grid_rows",
            n,
            "the sample grid needs at least 2 x 2 points",
        ));
    }
    if !(options.max_angle_deg > 0.0 && options.max_angle_deg <= 180.0) {
        return Err(bad(
            "max_angle_deg",
            options.max_angle_deg,
            "must be in (0, 180] degrees",
        ));
    }
    Ok(())
}

fn grid_samples(source: &Camera, target: &LensModel, options: &FitOptions) -> Vec<Sample> {
    let (w, h) = (
        f64::from(source.image_size.width),
        f64::from(source.image_size.height),
    );
    let cos_max = options.max_angle_deg.to_radians().cos();
    let mut out = Vec::with_capacity(options.grid_cols * options.grid_rows);
    for row in 0..options.grid_rows {
        for col in 0..options.grid_cols {
            let u = (w - 1.0) * col as f64 / (options.grid_cols - 1) as f64;
            let v = (h - 1.0) * row as f64 / (options.grid_rows - 1) as f64;
            let px = Vector2::new(u, v);
            let Ok(ray) = source.unproject(&px) else {
                continue;
            };
            let too_wide = ray.z < cos_max;
            let unreachable = target.is_perspective() && ray.z <= 0.0;
            if !(too_wide || unreachable) {
                out.push(Sample { ray, px });
            }
        }
    }
    out
}

/// Source focal lengths and principal point as seen on the optical axis.
fn effective_core(source: &Camera) -> Result<(f64, f64, f64, f64)> {
    let j = source.project_with_jacobians(&Vector3::z())?;
    // at (0, 0, 1), d px / d point's first two columns are d px / d (x/z, y/z)
    Ok((
        j.d_px_d_point[(0, 0)],
        j.d_px_d_point[(1, 1)],
        j.px.x,
        j.px.y,
    ))
}

/// The start of a fit: the source's effective focal lengths and principal point, every other
/// parameter zero, except that a non-perspective family whose zero member is a pinhole (the
/// unified and double-sphere families) starts from its stereographic member when some sample
/// ray is 90 degrees or more off the axis, where a pinhole has no projection: alpha = 0.5
/// (beta = 1) for double sphere and EUCM, xi = 1 (with twice the focal length, so that the
/// effective focal length on the axis stays the source's) for the unified model.
fn initial_params(source: &Camera, target: &LensModel, samples: &[Sample]) -> Result<Vec<f64>> {
    let (fx, fy, cx, cy) = effective_core(source)?;
    let names = target.param_names();
    let has = |n: &str| names.contains(&n);
    let wide = !target.is_perspective() && samples.iter().any(|s| s.ray.z <= 0.0);
    let (alpha, beta, xi, focal_scale) = match (wide, has("alpha"), has("xi")) {
        (true, true, _) => (0.5, 1.0, 0.0, 1.0),
        (true, false, true) => (0.0, 1.0, 1.0, 2.0),
        _ => (0.0, 1.0, 0.0, 1.0),
    };
    let single = target.focal_indices().len() == 1;
    let params = names
        .iter()
        .enumerate()
        .map(|(i, name)| match *name {
            "fx" if !single => fx * focal_scale,
            "fy" if !single => fy * focal_scale,
            _ if target.focal_indices() == [i] => fy * focal_scale,
            "cx" => cx,
            "cy" => cy,
            "alpha" => alpha,
            "beta" => beta,
            "xi" => xi,
            _ => 0.0,
        })
        .collect();
    Ok(params)
}

/// Fit `target_model` to `source` over the image (see the module documentation).
///
/// Errors: invalid options or source camera, too few usable samples (fewer residuals than
/// parameters), or a solver failure.
pub fn fit_model(
    source: &Camera,
    target_model: LensModel,
    options: &FitOptions,
) -> Result<FitReport> {
    source.validate()?;
    check_options(options)?;
    let samples = grid_samples(source, &target_model, options);
    fit_samples(source, target_model, &samples, options.max_iterations)
}

/// Fit `target_model` to `source` at the given pixels (for example where a calibration's
/// observations lie, the region its data constrain) instead of a grid over the whole image:
/// each pixel is unprojected with `source` and the target must project the ray back to it.
/// Pixels without a ray, and rays a perspective target cannot see (z <= 0), are left out.
///
/// Errors: as [`fit_model`].
pub fn fit_model_at_pixels(
    source: &Camera,
    target_model: LensModel,
    pixels: &[Vector2<f64>],
    max_iterations: usize,
) -> Result<FitReport> {
    source.validate()?;
    let samples: Vec<Sample> = pixels
        .iter()
        .filter_map(|px| {
            let ray = source.unproject(px).ok()?;
            let unreachable = target_model.is_perspective() && ray.z <= 0.0;
            (!unreachable).then_some(Sample { ray, px: *px })
        })
        .collect();
    fit_samples(source, target_model, &samples, max_iterations)
}

fn fit_samples(
    source: &Camera,
    target_model: LensModel,
    samples: &[Sample],
    max_iterations: usize,
) -> Result<FitReport> {
    if 2 * samples.len() < target_model.num_params() {
        return Err(CameraError::FitFailed {
            reason: format!(
                "only {} usable samples for {} parameters; enlarge the grid or max_angle_deg",
                samples.len(),
                target_model.num_params()
            ),
        });
    }
    let target = Camera::new(
        target_model,
        initial_params(source, &target_model, samples)?,
        source.image_size,
    )?;
    let problem = FitProblem { target, samples };
    let lm = LmOptions {
        max_iterations,
        ..LmOptions::default()
    };
    let x0 = DVector::from_vec(problem.target.params.clone());
    let summary = levenberg_marquardt(&problem, x0, &lm).map_err(|e| CameraError::FitFailed {
        reason: format!("Levenberg-Marquardt failed: {e}"),
    })?;
    let camera = problem.camera_at(&summary.x);
    camera.validate()?;
    report(camera, samples, summary.iterations)
}

fn report(camera: Camera, samples: &[Sample], iterations: usize) -> Result<FitReport> {
    let mut sum_sq = 0.0;
    let mut max_px: f64 = 0.0;
    for s in samples {
        let d = (camera.project(&s.ray)? - s.px).norm();
        sum_sq += d * d;
        max_px = max_px.max(d);
    }
    Ok(FitReport {
        rms_px: (sum_sq / samples.len() as f64).sqrt(),
        max_px,
        num_samples: samples.len(),
        iterations,
        camera,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{brown, opencv, representative_cameras, BIG};

    fn named(name: &str) -> Camera {
        representative_cameras()
            .into_iter()
            .find(|c| c.model.name() == name)
            .unwrap()
    }

    fn assert_recovers(source: &Camera, target: LensModel) -> FitReport {
        let r = fit_model(source, target, &FitOptions::default()).unwrap();
        println!(
            "{} -> {}: rms {:.2e} px, max {:.2e} px, {} samples, {} iterations",
            source.model, target, r.rms_px, r.max_px, r.num_samples, r.iterations
        );
        assert_eq!(r.num_samples, 600);
        assert!(
            r.rms_px < 1e-3,
            "{} -> {}: rms {} px",
            source.model,
            target,
            r.rms_px
        );
        r
    }

    #[test]
    fn contained_families_are_recovered() {
        let brown_k3p = Camera::new(
            brown(3, true, false),
            vec![
                3019.0, 2003.7, 1497.1, -0.121, 0.047, -0.0093, -2.9e-4, 3.8e-4,
            ],
            BIG,
        )
        .unwrap();
        let r = assert_recovers(&brown_k3p, opencv(8));
        // the exact OpenCV equivalent: p1 = P2, p2 = P1
        assert!((r.camera.param("p1").unwrap() - 3.8e-4).abs() < 1e-6);
        assert_recovers(&named("pinhole-square"), brown(3, true, true));
        let r = assert_recovers(&named("opencv5"), opencv(8));
        assert!((r.camera.param("fx").unwrap() - 3021.5).abs() < 1e-3);
    }

    #[test]
    fn different_families_report_a_finite_misfit() {
        let fisheye = named("kannala-brandt");
        let options = FitOptions {
            max_angle_deg: 50.0,
            ..FitOptions::default()
        };
        let r = fit_model(&fisheye, opencv(8), &options).unwrap();
        println!(
            "kannala-brandt -> opencv8 within 50 deg: rms {:.3e} px, max {:.3e} px, {} samples",
            r.rms_px, r.max_px, r.num_samples
        );
        assert!(r.rms_px.is_finite() && r.max_px.is_finite());
        assert!(r.num_samples > 20 && r.num_samples < 600);
    }

    #[test]
    fn bad_options_and_too_few_samples() {
        let cam = named("opencv5");
        let tiny = FitOptions {
            grid_cols: 1,
            ..FitOptions::default()
        };
        assert!(matches!(
            fit_model(&cam, opencv(8), &tiny),
            Err(CameraError::InvalidParameter { .. })
        ));
        let narrow = FitOptions {
            max_angle_deg: 0.001,
            ..FitOptions::default()
        };
        assert!(matches!(
            fit_model(&cam, opencv(8), &narrow),
            Err(CameraError::FitFailed { .. })
        ));
    }
}
