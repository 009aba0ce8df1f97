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
//! parameter to zero, except that a Double Sphere, EUCM or Mei target starts as the unified
//! model (Mei without distortion, EUCM beta = 1, Double Sphere xi = 0) of the same effective
//! focal length whose shape xi, among a few from the pinhole (0) through the stereographic
//! projection (1) to 5, best matches the samples: their zero parameters would be a pinhole,
//! which cannot see z <= 0, and one fixed shape can leave Mei's xi-k1 trade-off in a local
//! minimum. The fit is exact (to rounding) when the target family contains the
//! source; otherwise the report's RMS and maximum residual say how well the target can mimic it.
//!
//! A splined target is fitted as mrcal fits one: its stereographic core by LM with the spline
//! held at zero, then its spline values with the core held, by regularised linear least
//! squares ([`crate::splined::fit`]), which also fills the knots no sample reaches.

use collinear_geom::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use collinear_geom::GeomError;
use nalgebra::{DMatrix, DVector, Vector2, Vector3};

use crate::error::{CameraError, Result};
use crate::model::LensModel;
use crate::{Camera, ImageSize};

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
    /// The start; its held parameters keep their values.
    target: Camera,
    /// Indices of the parameters the fit moves (all but the held ones), increasing.
    free: Vec<usize>,
    samples: &'a [Sample],
}

impl FitProblem<'_> {
    fn camera_at(&self, x: &DVector<f64>) -> Camera {
        let mut params = self.target.params.clone();
        for (&i, &value) in self.free.iter().zip(x.iter()) {
            params[i] = value;
        }
        Camera {
            model: self.target.model,
            params,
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
        self.free.len()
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
                for (col, &p) in self.free.iter().enumerate() {
                    jac[(2 * i, col)] = d[(0, p)];
                    jac[(2 * i + 1, col)] = d[(1, p)];
                }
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

/// The pixels a fit over the image samples: a `grid_cols` x `grid_rows` grid whose first and
/// last rows and columns lie on the outermost pixel centres (module header).
pub fn grid_pixels(size: ImageSize, options: &FitOptions) -> Vec<Vector2<f64>> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let (cols, rows) = (options.grid_cols, options.grid_rows);
    (0..rows)
        .flat_map(|row| {
            (0..cols).map(move |col| {
                Vector2::new(
                    (w - 1.0) * col as f64 / (cols - 1) as f64,
                    (h - 1.0) * row as f64 / (rows - 1) as f64,
                )
            })
        })
        .collect()
}

fn grid_samples(source: &Camera, target: &LensModel, options: &FitOptions) -> Vec<Sample> {
    let cos_max = options.max_angle_deg.to_radians().cos();
    grid_pixels(source.image_size, options)
        .into_iter()
        .filter_map(|px| {
            let ray = source.unproject(&px).ok()?;
            let too_wide = ray.z < cos_max;
            let unreachable = target.is_perspective() && ray.z <= 0.0;
            (!(too_wide || unreachable)).then_some(Sample { ray, px })
        })
        .collect()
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

fn initial_params(source: &Camera, target: &LensModel) -> Result<Vec<f64>> {
    let (fx, fy, cx, cy) = effective_core(source)?;
    let mut params = vec![0.0; target.num_params()];
    let focal = target.focal_indices();
    let single = focal.len() == 1;
    for (k, i) in focal.into_iter().enumerate() {
        let value = if single {
            fy
        } else if k == 0 {
            fx
        } else {
            fy
        };
        if let Some(p) = params.get_mut(i) {
            *p = value;
        }
    }
    for (i, value) in target.principal_point_indices().into_iter().zip([cx, cy]) {
        if let Some(p) = params.get_mut(i) {
            *p = value;
        }
    }
    Ok(params)
}

/// Unified-model shapes xi tried for the start of a Double Sphere, EUCM or Mei fit: from the
/// pinhole (0) through the stereographic projection (1) to strongly wide-angle (5).
const UNIFIED_STARTS: [f64; 8] = [0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0];

/// `core` (focal lengths and principal point, the rest zero) turned into the unified camera
/// of shape `xi` with the same effective focal length: Mei xi with fx, fy times (1 + xi);
/// EUCM alpha = xi / (1 + xi), beta = 1; Double Sphere xi = 0, alpha = xi / (1 + xi). `None`
/// for the other models, which start from `core`.
fn unified_start(target: &LensModel, core: &[f64], xi: f64) -> Option<Vec<f64>> {
    let mut p = core.to_vec();
    let alpha = xi / (1.0 + xi);
    match target {
        LensModel::Mei => {
            for i in target.focal_indices() {
                *p.get_mut(i)? *= 1.0 + xi;
            }
            *p.get_mut(4)? = xi;
        }
        LensModel::Eucm => {
            *p.get_mut(4)? = alpha;
            *p.get_mut(5)? = 1.0;
        }
        LensModel::DoubleSphere => *p.get_mut(5)? = alpha,
        _ => return None,
    }
    Some(p)
}

/// The start of the fit: [`initial_params`], and for Double Sphere, EUCM and Mei the unified
/// shape of [`UNIFIED_STARTS`] with the lowest RMS over the samples among those that image
/// every sample (the stereographic shape when none does).
fn start_params(source: &Camera, target: &LensModel, samples: &[Sample]) -> Result<Vec<f64>> {
    let core = initial_params(source, target)?;
    let mut best: Option<(f64, Vec<f64>)> = None;
    for xi in UNIFIED_STARTS {
        let Some(params) = unified_start(target, &core, xi) else {
            return Ok(core);
        };
        let cam = Camera {
            model: *target,
            params,
            image_size: source.image_size,
        };
        let Ok(r) = report(cam, samples, 0) else {
            continue;
        };
        if best.as_ref().is_none_or(|(rms, _)| r.rms_px < *rms) {
            best = Some((r.rms_px, r.camera.params));
        }
    }
    Ok(match best {
        Some((_, params)) => params,
        None => unified_start(target, &core, 1.0).unwrap_or(core),
    })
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
    let options = &sampling_for(&target_model, options);
    let samples = grid_samples(source, &target_model, options);
    fit_samples(source, target_model, &samples, &[], options.max_iterations)
}

/// Samples per knot along each axis that [`fit_model`] takes at least for a splined target:
/// with fewer, the spline values between samples are the regulariser's, not the source's
/// (a 23 x 17 cubic grid fitted at 30 x 20 samples to a perspective lens matches its samples
/// to 0.005 px and is off by 0.05 px between them).
pub const SPLINE_SAMPLES_PER_KNOT: usize = 4;

/// `options` with the sample grid made dense enough for a splined `target`
/// ([`SPLINE_SAMPLES_PER_KNOT`]); as they are for any other model.
fn sampling_for(target: &LensModel, options: &FitOptions) -> FitOptions {
    match *target {
        LensModel::SplinedStereographic { nx, ny, .. } => FitOptions {
            grid_cols: options
                .grid_cols
                .max(SPLINE_SAMPLES_PER_KNOT * usize::from(nx)),
            grid_rows: options
                .grid_rows
                .max(SPLINE_SAMPLES_PER_KNOT * usize::from(ny)),
            ..options.clone()
        },
        _ => options.clone(),
    }
}

/// Fit `target_model` to `source` at the given pixels (for example where a calibration's
/// observations lie, the region its data constrain) instead of a grid over the whole image:
/// each pixel is unprojected with `source` and the target must project the ray back to it.
/// Pixels without a ray, and rays a perspective target cannot see (z <= 0), are left out.
/// `held` lists (parameter index, value) pairs the fit keeps at those values (a calibration's
/// fixed parameters).
///
/// Errors: as [`fit_model`], and a held index beyond the model's parameters.
pub fn fit_model_at_pixels(
    source: &Camera,
    target_model: LensModel,
    pixels: &[Vector2<f64>],
    held: &[(usize, f64)],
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
    fit_samples(source, target_model, &samples, held, max_iterations)
}

fn fit_samples(
    source: &Camera,
    target_model: LensModel,
    samples: &[Sample],
    held: &[(usize, f64)],
    max_iterations: usize,
) -> Result<FitReport> {
    let n = target_model.num_params();
    if let Some(&(i, _)) = held.iter().find(|(i, _)| *i >= n) {
        return Err(CameraError::FitFailed {
            reason: format!("held parameter {i} is beyond the {n} parameters of {target_model}"),
        });
    }
    let task = FitTask {
        source,
        target_model,
        samples,
        max_iterations,
    };
    match target_model {
        LensModel::SplinedStereographic { .. } => task.splined(held),
        _ => task.lm(held, n),
    }
}

/// Regularisation of a splined fit, as a fraction of the cost (see
/// [`crate::splined::regularization`]): the samples are exact, so the roughness penalty is
/// there only to fill knots without samples (whatever its weight, that is its linear
/// extrapolation of the samples). Its bias where there are samples grows with it (at 30 x 20
/// samples a 16 x 12 cubic fit to a fisheye was off by max 0.05 px at 1e-4, 0.0055 px at
/// 1e-7).
const SPLINE_FIT_FRACTION: f64 = 1e-6;

/// One fit: what to fit, to which samples.
struct FitTask<'a> {
    source: &'a Camera,
    target_model: LensModel,
    samples: &'a [Sample],
    max_iterations: usize,
}

impl FitTask<'_> {
    /// A splined target, as mrcal fits one: the stereographic core first (the spline held at
    /// zero, with LM), then the spline values with the core held, by regularised linear least
    /// squares ([`crate::splined::fit`]). `held` may hold core parameters only.
    fn splined(&self, held: &[(usize, f64)]) -> Result<FitReport> {
        let model = self.target_model;
        if let Some(&(i, _)) = held.iter().find(|(i, _)| *i >= 4) {
            return Err(CameraError::FitFailed {
                reason: format!(
                    "a splined fit holds only fx fy cx cy, not parameter {i} ({})",
                    model.param_names().get(i).copied().unwrap_or("?")
                ),
            });
        }
        let mut core_held = held.to_vec();
        core_held.extend((4..model.num_params()).map(|i| (i, 0.0)));
        let core = self.lm(&core_held, 4)?;
        let pairs: Vec<_> = self.samples.iter().map(|s| (s.ray, s.px)).collect();
        let camera =
            crate::splined::fit::fit_spline_values(&core.camera, &pairs, SPLINE_FIT_FRACTION)?;
        report(camera, self.samples, core.iterations)
    }

    /// The Levenberg-Marquardt fit of every parameter not in `held` (`fitted` of them).
    fn lm(&self, held: &[(usize, f64)], fitted: usize) -> Result<FitReport> {
        let (source, target_model, samples) = (self.source, self.target_model, self.samples);
        let n = target_model.num_params();
        if 2 * samples.len() < fitted {
            return Err(CameraError::FitFailed {
                reason: format!(
                    "only {} usable samples for {fitted} parameters; enlarge the grid or \
                     max_angle_deg",
                    samples.len(),
                ),
            });
        }
        let mut start = start_params(source, &target_model, samples)?;
        for &(i, value) in held {
            start[i] = value;
        }
        let target = Camera::new(target_model, start, source.image_size)?;
        let free: Vec<usize> = (0..n)
            .filter(|i| !held.iter().any(|(h, _)| h == i))
            .collect();
        let problem = FitProblem {
            target,
            free,
            samples,
        };
        let lm = LmOptions {
            max_iterations: self.max_iterations,
            ..LmOptions::default()
        };
        let x0 = DVector::from_iterator(
            problem.free.len(),
            problem.free.iter().map(|&i| problem.target.params[i]),
        );
        let summary =
            levenberg_marquardt(&problem, x0, &lm).map_err(|e| CameraError::FitFailed {
                reason: format!("Levenberg-Marquardt failed: {e}"),
            })?;
        let camera = problem.camera_at(&summary.x);
        camera.validate()?;
        report(camera, samples, summary.iterations)
    }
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
    use crate::convert::{
        double_sphere_to_eucm, double_sphere_to_mei, eucm_to_mei, kannala_brandt_to, mei_to_eucm,
    };
    use crate::test_models::{brown, kb, opencv, representative_cameras, BIG, FISHEYE};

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

    fn splined_model(order: u8, nx: u16, ny: u16, fov_x_deg: u16) -> LensModel {
        LensModel::SplinedStereographic {
            order,
            nx,
            ny,
            fov_x_deg,
        }
    }

    /// A splined model fitted to a fisheye and to a perspective camera mimics them to well
    /// below a pixel (rounding aside, the misfit is the spline's resolution and the 1e-6
    /// regularisation), over every sample, and the fisheye's own family fitted back to the
    /// splined camera recovers it to that misfit.
    #[test]
    fn splined_models_fit_and_are_fitted() {
        let fisheye = named("kannala-brandt");
        let spline = fit_model(&fisheye, splined_model(3, 16, 12, 200), &half_sphere()).unwrap();
        let back = fit_model(&spline.camera, LensModel::KB4, &half_sphere()).unwrap();
        let narrow = named("opencv5");
        let options = FitOptions::default();
        let spline_narrow = fit_model(&narrow, splined_model(3, 12, 10, 80), &options).unwrap();
        let to_opencv8 = fit_model(&spline_narrow.camera, opencv(8), &options).unwrap();
        let quadratic = fit_model(&narrow, splined_model(2, 12, 10, 80), &options).unwrap();
        for (label, r) in [
            ("kannala-brandt -> splined o3", &spline),
            ("  -> kannala-brandt", &back),
            ("opencv5 -> splined o3", &spline_narrow),
            ("  -> opencv8", &to_opencv8),
            ("opencv5 -> splined o2", &quadratic),
        ] {
            println!(
                "{label}: rms {:.3e} px, max {:.3e} px, {} samples",
                r.rms_px, r.max_px, r.num_samples
            );
            assert!(r.num_samples > 500 && r.rms_px <= r.max_px, "{label}");
            // measured (at 4 samples per knot): fisheye 0.013 px, opencv5 0.124 px (its
            // image corners, where the edge knots have samples on one side only), quadratic
            // 0.26 px; asserted twice that. The convergence test above is the stricter one.
            let bound = match label {
                "kannala-brandt -> splined o3" | "  -> kannala-brandt" => 0.03,
                "opencv5 -> splined o2" => 0.6,
                _ => 0.25,
            };
            assert!(r.max_px < bound, "{label}: {}", r.max_px);
        }
        // the refitted fisheye is the original to within the spline's misfit
        for (got, want) in back.camera.params.iter().zip(&fisheye.params).take(4) {
            assert!((got - want).abs() < 0.05, "{got} vs {want}");
        }
        // holding a spline value is refused; holding the core is not
        let held_value = fit_model_at_pixels(&fisheye, spline.camera.model, &[], &[(9, 0.0)], 10);
        assert!(matches!(held_value, Err(CameraError::FitFailed { .. })));
        let pixels = grid_pixels(fisheye.image_size, &FitOptions::default());
        let held_core = fit_model_at_pixels(
            &fisheye,
            spline.camera.model,
            &pixels,
            &[(2, 639.2), (3, 481.4)],
            50,
        )
        .unwrap();
        assert_eq!(held_core.camera.params[2..4], [639.2, 481.4]);
        assert!(held_core.max_px < 0.05, "{}", held_core.max_px);
    }

    /// Largest pixel distance between `source` and `fitted` over a 97 x 73 grid of pixels
    /// (none of them a fit sample), each unprojected by the source and projected by the fit.
    fn dense_misfit(source: &Camera, fitted: &Camera, max_angle_deg: f64) -> f64 {
        let options = FitOptions {
            grid_cols: 97,
            grid_rows: 73,
            ..FitOptions::default()
        };
        let mut max: f64 = 0.0;
        for px in grid_pixels(source.image_size, &options) {
            let ray = source.unproject(&px).unwrap();
            if ray.z.acos().to_degrees() > max_angle_deg {
                continue;
            }
            max = max.max((fitted.project(&ray).unwrap() - px).norm());
        }
        max
    }

    /// A B-spline of order k approximates a smooth map to O(h^(k+1)) in the knot spacing h.
    /// Halving h (same field of view, (nx - 1 - m) doubled) must shrink the RMS misfit by
    /// more than 4, i.e. better than second order, for both orders and for a perspective lens
    /// and a fisheye (measured per halving: cubic 6.7 to 19, quadratic 6.1 to 8.4); a wrong
    /// basis, knot layout or parameter order stalls at first order or does not converge.
    /// Between the samples the fit is as close as at them (the dense grid's maximum within
    /// 1.5 times the samples'), so the spline does not wiggle where no sample is.
    #[test]
    fn splined_fit_converges_with_the_knot_spacing() {
        let fisheye = named("kannala-brandt");
        let narrow = named("opencv5");
        let cubic = [(8u16, 7u16), (13, 10), (23, 17)];
        let quadratic = [(7u16, 6u16), (12, 9), (22, 16)];
        for (source, options, fov) in [
            (&narrow, FitOptions::default(), 80u16),
            (&fisheye, FitOptions::default(), 200),
        ] {
            for (order, grids) in [(3u8, cubic), (2, quadratic)] {
                let mut last_rms: Option<f64> = None;
                for (nx, ny) in grids {
                    let model = splined_model(order, nx, ny, fov);
                    let r = fit_model(source, model, &options).unwrap();
                    let dense = dense_misfit(source, &r.camera, options.max_angle_deg);
                    println!(
                        "{} -> {model}: {} samples, rms {:.3e} px, max {:.3e} px, dense max \
                         {dense:.3e} px",
                        source.model, r.num_samples, r.rms_px, r.max_px
                    );
                    assert!(
                        r.num_samples >= SPLINE_SAMPLES_PER_KNOT.pow(2) * usize::from(nx * ny) / 2
                    );
                    assert!(dense <= 1.5 * r.max_px, "{model}: {dense} vs {}", r.max_px);
                    if let Some(last) = last_rms {
                        let ratio = last / r.rms_px;
                        assert!(ratio > 4.0, "{} -> {model}: ratio {ratio}", source.model);
                    }
                    last_rms = Some(r.rms_px);
                }
            }
        }
    }

    /// A splined model fitted to a splined camera of the same grid is that camera wherever the
    /// image sees: the core differs, but an affine correction is exactly representable and
    /// not rough, and every knot a pixel's patch uses has samples. Without the roughness pull
    /// (fraction 1e-12, the linear solve alone) the fit is exact to the conditioning of the
    /// least-sampled knots (measured 6e-11 and 1.2e-9 of f, asserted 1e-8 of f over a dense
    /// grid); with the fit's 1e-6 pull it is biased where a knot has few
    /// samples, most in the image corners (measured 3.9e-3 px on the fisheye with 1e-3 of
    /// jitter per knot, the roughest correction; asserted 1e-2 px).
    #[test]
    fn splined_fit_to_a_splined_camera_is_exact() {
        for source in crate::test_models::splined_cameras() {
            let options = FitOptions::default();
            let r = fit_model(&source, source.model, &options).unwrap();
            let dense = dense_misfit(&source, &r.camera, 180.0);
            let pairs: Vec<_> = grid_samples(
                &source,
                &source.model,
                &sampling_for(&source.model, &options),
            )
            .iter()
            .map(|s| (s.ray, s.px))
            .collect();
            let linear = crate::splined::fit::fit_spline_values(&r.camera, &pairs, 1e-12).unwrap();
            let exact = dense_misfit(&source, &linear, 180.0);
            println!(
                "{} -> itself: rms {:.2e} px, max {:.2e} px, dense max {dense:.2e} px; \
                 unregularised dense max {exact:.2e} px",
                source.model, r.rms_px, r.max_px
            );
            assert!(dense < 1e-2 && r.max_px < 1e-2, "{}: {dense}", source.model);
            assert!(exact < 1e-8 * source.params[0], "{}: {exact}", source.model);
        }
    }

    /// The four wide-angle families over a 180-degree field (rays within 90 degrees of the
    /// axis; the representative cameras see ~95-106 degrees in their corners).
    const WIDE: [LensModel; 4] = [
        LensModel::KB4,
        LensModel::DoubleSphere,
        LensModel::Eucm,
        LensModel::Mei,
    ];

    fn half_sphere() -> FitOptions {
        FitOptions {
            max_angle_deg: 90.0,
            ..FitOptions::default()
        }
    }

    /// RMS of the start camera of the fit (the stereographic or equidistant start).
    fn start_rms(source: &Camera, target: LensModel, options: &FitOptions) -> f64 {
        let samples = grid_samples(source, &target, options);
        let start = Camera::new(
            target,
            start_params(source, &target, &samples).unwrap(),
            source.image_size,
        )
        .unwrap();
        report(start, &samples, 0).unwrap().rms_px
    }

    /// Every family fitted to every other: the misfit is reported (with --nocapture); the fit
    /// must run over nearly the whole image and improve on its start, which LM guarantees only
    /// when it works (each accepted step lowers the cost).
    #[test]
    fn wide_angle_families_fit_each_other() {
        let options = half_sphere();
        for source in WIDE.map(|m| named(&m.name())) {
            for target in WIDE.into_iter().filter(|t| *t != source.model) {
                let start = start_rms(&source, target, &options);
                let r = fit_model(&source, target, &options).unwrap();
                println!(
                    "{} -> {}: rms {:.3e} px, max {:.3e} px (start rms {:.3e} px), {} samples, \
                     {} iterations",
                    source.model, target, r.rms_px, r.max_px, start, r.num_samples, r.iterations
                );
                assert!(r.num_samples > 500, "{}", r.num_samples);
                assert!(r.rms_px.is_finite() && r.rms_px <= r.max_px);
                assert!(
                    r.rms_px < start,
                    "{} -> {target}: no progress",
                    source.model
                );
            }
        }
    }

    /// Where the target family contains the source (EUCM beta = 1 = Mei without distortion,
    /// Double Sphere xi = 0 = EUCM beta = 1, Double Sphere alpha = 0 = Mei without distortion,
    /// fewer Kannala-Brandt terms in more), the fit is exact: the misfit is at the level of
    /// LM's convergence (the projections agree to ~1e-12 px at the exact parameters), and the
    /// parameters are those of the exact conversion.
    #[test]
    fn wide_angle_containments_are_fitted_exactly() {
        let cam = |m: LensModel, p: &[f64]| Camera::new(m, p.to_vec(), FISHEYE).unwrap();
        let eucm = cam(LensModel::Eucm, &[483.5, 483.1, 639.2, 481.4, 0.62, 1.0]);
        let mei = cam(
            LensModel::Mei,
            &[948.4, 947.9, 639.2, 481.4, 1.2, 0.0, 0.0, 0.0, 0.0],
        );
        let ds_xi0 = cam(
            LensModel::DoubleSphere,
            &[401.0, 400.6, 639.2, 481.4, 0.0, 0.59],
        );
        let ds_alpha0 = cam(
            LensModel::DoubleSphere,
            &[401.0, 400.6, 639.2, 481.4, 0.6, 0.0],
        );
        let kb2 = named("kb-k2");
        let kb4 = named("kannala-brandt");
        let cases = [
            (&eucm, eucm_to_mei(&eucm).unwrap()),
            (&mei, mei_to_eucm(&mei).unwrap()),
            (&ds_xi0, double_sphere_to_eucm(&ds_xi0).unwrap()),
            (&ds_alpha0, double_sphere_to_mei(&ds_alpha0).unwrap()),
            (&kb2, kannala_brandt_to(&kb2, LensModel::KB4).unwrap()),
            (&kb4, kannala_brandt_to(&kb4, kb(6, true)).unwrap()),
        ];
        for (source, exact) in cases {
            let r = fit_model(source, exact.model, &half_sphere()).unwrap();
            println!(
                "{} -> {}: rms {:.3e} px, max {:.3e} px, {} iterations; params {:?}",
                source.model, exact.model, r.rms_px, r.max_px, r.iterations, r.camera.params
            );
            // the exact parameters reproject to ~1e-12 px and LM stops at a 1e-12 relative cost
            // decrease; 1e-8 px is still 1e4 below the closest inexact family pair above
            assert!(
                r.max_px < 1e-8,
                "{} -> {}: {}",
                source.model,
                exact.model,
                r.max_px
            );
            for (i, (got, want)) in r.camera.params.iter().zip(&exact.params).enumerate() {
                // pixel scale: a parameter error that moves no sample by 1e-6 px
                assert!(
                    (got - want).abs() < 1e-6 * want.abs().max(1e-3),
                    "{} -> {}: {} = {got}, exact {want}",
                    source.model,
                    exact.model,
                    exact.model.param_names()[i]
                );
            }
        }
    }
}
