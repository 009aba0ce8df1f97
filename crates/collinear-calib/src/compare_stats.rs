//! Are two calibrations the same camera? Tests of the difference of two calibrations against
//! the covariances both carry (derivations and approximations in docs/compare.md).
//!
//! Each calibration gives intrinsics `x` with covariance `Sigma = s0^2 Q` (the a posteriori
//! variance factor `s0^2` times the cofactor matrix; `s0^2 ~ chi2(r) / r` with `r` the
//! redundancy). For two independent calibrations of one camera, `d = x_A - x_B ~ N(0, S)`,
//! `S = Sigma_A + Sigma_B`.
//!
//! - Hotelling's `T^2 = d^T S^-1 d` over the `p` parameters free in both. With the cofactors
//!   known and only the two variance factors estimated, `T^2 / p ~ F(p, nu)` where `nu` is the
//!   Satterthwaite dof of the pooled variance factor, `1 / nu = w_A^2 / r_A + w_B^2 / r_B`,
//!   `w_A = tr(S^-1 Sigma_A) / p`, `w_B = 1 - w_A` (exact when `Sigma_A` is proportional to
//!   `Sigma_B`). Without a redundancy the test falls back to `T^2 ~ chi2(p)`.
//! - Per-parameter `z_i = d_i / sqrt(S_ii)`, each N(0, 1) under H0.
//! - Jennrich's (1970) chi-square test of equal correlation matrices (Lawley's 1963 test is of
//!   equal correlations within one matrix, not of two matrices). It treats each matrix as the
//!   sample correlation of `n` draws; a calibration's parameter correlations are set by its
//!   network (poses), so `n` is the number of posed images and the test compares the two
//!   networks' geometry, not the camera: it is reported, not part of the verdict.
//! - Projections in a common space (models may differ): grid pixels `q_k` of A's image,
//!   `v_k = unproject_A(q_k)`, `e_k = project_B(v_k) - q_k`. To first order
//!   `de_k = G_B,k dx_B - M_k G_A,k dx_A`, `G` = d px / d intrinsics,
//!   `M_k = J_B,k J_A,k^+` (J = d px / d point; both vanish along `v_k`). Stacking,
//!   `e ~ N(0, H Sigma H^T)`, `H = [-M G_A | G_B]`, `Sigma = diag(Sigma_A, Sigma_B)` (for one
//!   model, `G_B (Sigma_A + Sigma_B) G_B^T`, of the rank of the free parameters); with a
//!   rotation fit, `e` and `H` are first multiplied by `P = I - R (R^T R)^-1 R^T` (R: d e /
//!   d rotation). With `K = H Sigma^(1/2) = U s V^T`, the summary `e^T (K K^T)^+ e =
//!   sum (u_i^T e / s_i)^2 ~ chi2(rank K)`; per point `e_k^T C_k^-1 e_k ~ chi2(2)`, `C_k` its
//!   2 x 2 block. What of `e` lies outside the span of `K` no parameter change explains
//!   (a model difference); it is reported as an rms, not tested.

use collinear_camera::Camera;
use collinear_geom::distribution::{chi2_quantile, chi2_sf, ln_gamma};
use collinear_io::CalibrationResult;
use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};
use serde::Serialize;

use crate::compare::grid_pixels;
use crate::{CalibError, Calibration, Result};

/// A calibration's intrinsics with their covariance (sigma0-scaled), over the free parameters.
#[derive(Clone, Debug)]
pub struct ParameterEstimate {
    pub camera: Camera,
    /// Indices (model order) of the estimated parameters; the others were held.
    pub free: Vec<usize>,
    /// Covariance of the free parameters, in the order of `free`.
    pub covariance: DMatrix<f64>,
    /// Redundancy of the adjustment (the dof of its sigma0); `None` when not known.
    pub redundancy: Option<usize>,
    /// Number of posed images (the `n` of the correlation test); `None` when not known.
    pub num_images: Option<usize>,
}

impl ParameterEstimate {
    /// From a result file: `sigmas` (sigma0-scaled, 0 for a held parameter) and the
    /// correlation matrix. `what` names the file in errors.
    pub fn from_result(result: &CalibrationResult, what: &str) -> Result<ParameterEstimate> {
        let camera = result
            .camera
            .to_camera()
            .map_err(|e| CalibError::InvalidInput(format!("{what}: {e}")))?;
        let names = camera.model.param_names();
        let sigma_of = |name: &str| -> Result<f64> {
            result
                .sigmas
                .get(name)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| {
                    CalibError::InvalidInput(format!(
                        "{what}: no standard deviation of parameter \"{name}\"; recalibrate with collinear calibrate to get a file with covariances"
                    ))
                })
        };
        let sigmas = names
            .iter()
            .map(|n| sigma_of(n))
            .collect::<Result<Vec<f64>>>()?;
        let free: Vec<usize> = (0..names.len())
            .filter(|&i| sigmas[i].is_finite() && sigmas[i] > 0.0)
            .collect();
        let correlations = result.correlations.as_ref().ok_or_else(|| {
            CalibError::InvalidInput(format!(
                "{what} has no correlation matrix; recalibrate with collinear calibrate to get a file with covariances"
            ))
        })?;
        let position = |name: &str| correlations.names.iter().position(|n| n == name);
        if correlations.values.len() != correlations.names.len().pow(2) {
            return Err(CalibError::InvalidInput(format!(
                "{what}: the correlation matrix has {} values for {} names",
                correlations.values.len(),
                correlations.names.len()
            )));
        }
        let mut covariance = DMatrix::zeros(free.len(), free.len());
        for (a, &i) in free.iter().enumerate() {
            for (b, &j) in free.iter().enumerate() {
                let rho = if i == j {
                    1.0
                } else {
                    match (position(names[i]), position(names[j])) {
                        (Some(pi), Some(pj)) => correlations.get(pi, pj),
                        _ => {
                            return Err(CalibError::InvalidInput(format!(
                                "{what}: the correlation matrix lacks \"{}\" or \"{}\"",
                                names[i], names[j]
                            )))
                        }
                    }
                };
                covariance[(a, b)] = sigmas[i] * sigmas[j] * rho;
            }
        }
        let posed = result
            .images
            .iter()
            .filter(|i| i.cam_from_world.is_some())
            .count();
        Ok(ParameterEstimate {
            camera,
            free,
            covariance,
            redundancy: (result.redundancy > 0).then_some(result.redundancy),
            num_images: (posed > 0).then_some(posed),
        })
    }

    /// The image-level estimate of a result file, when it carries one ([`CalibrationResult`]'s
    /// `image_level`, a leave-one-image-out jackknife): the formal covariance with each free
    /// parameter's sigma scaled by `max(1, ratio)`, `ratio` the jackknife sigma over the formal
    /// one, so `Sigma' = D Sigma D`, `D = diag(max(1, ratio_i))`. The formal correlations are
    /// kept: the jackknife's own have rank at most n - 1 (fewer than the parameters of a
    /// capture of a dozen images) and would make `S` singular; the larger of the two sigmas
    /// per parameter never makes a correct formal covariance smaller. The redundancy becomes
    /// `n - 1`, the degrees of freedom of a jackknife variance, so that Hotelling's F
    /// reference allows for how well the scaled sigmas are known. `Ok(None)` without one.
    pub fn image_level_from_result(
        result: &CalibrationResult,
        what: &str,
    ) -> Result<Option<ParameterEstimate>> {
        let Some(image_level) = &result.image_level else {
            return Ok(None);
        };
        let mut estimate = ParameterEstimate::from_result(result, what)?;
        let names = estimate.camera.model.param_names();
        let scale: Vec<f64> = estimate
            .free
            .iter()
            .map(|&i| {
                image_level
                    .ratio_to_formal
                    .get(names[i])
                    .and_then(serde_json::Value::as_f64)
                    .filter(|r| r.is_finite())
                    .map_or(1.0, |r| r.max(1.0))
            })
            .collect();
        let m = estimate.free.len();
        for a in 0..m {
            for b in 0..m {
                estimate.covariance[(a, b)] *= scale[a] * scale[b];
            }
        }
        estimate.redundancy = (image_level.num_images > 1).then(|| image_level.num_images - 1);
        Ok(Some(estimate))
    }

    /// From a calibration in memory.
    pub fn from_calibration(calibration: &Calibration) -> ParameterEstimate {
        let s = &calibration.param_sigmas;
        let free: Vec<usize> = (0..s.len())
            .filter(|&i| s[i].is_finite() && s[i] > 0.0)
            .collect();
        let covariance = DMatrix::from_fn(free.len(), free.len(), |a, b| {
            let (i, j) = (free[a], free[b]);
            let rho = if i == j {
                1.0
            } else {
                calibration.correlations[(i, j)]
            };
            s[i] * s[j] * rho
        });
        let posed = calibration
            .cam_from_target
            .iter()
            .filter(|p| p.is_some())
            .count();
        ParameterEstimate {
            camera: calibration.camera.clone(),
            free,
            covariance,
            redundancy: (calibration.redundancy > 0).then_some(calibration.redundancy),
            num_images: Some(posed),
        }
    }

    /// The full covariance over all parameters (model order), zero for held ones.
    fn full_covariance(&self) -> DMatrix<f64> {
        let n = self.camera.params.len();
        let mut full = DMatrix::zeros(n, n);
        for (a, &i) in self.free.iter().enumerate() {
            for (b, &j) in self.free.iter().enumerate() {
                full[(i, j)] = self.covariance[(a, b)];
            }
        }
        full
    }
}

/// Hotelling's T^2 of a parameter difference.
#[derive(Clone, Debug, Serialize)]
pub struct HotellingTest {
    pub t2: f64,
    /// T^2 / dof1 (the F statistic; with `dof2` absent it is referred to chi2(dof1) / dof1).
    pub f: f64,
    pub dof1: usize,
    /// Satterthwaite dof of the pooled variance factor; `None`: a redundancy is unknown and
    /// the p-value is chi-square's.
    pub dof2: Option<f64>,
    pub p_value: f64,
    /// "F" or "chi-square".
    pub distribution: String,
}

/// One compared parameter.
#[derive(Clone, Debug, Serialize)]
pub struct ParameterDifference {
    pub name: String,
    pub a: f64,
    pub b: f64,
    /// b - a.
    pub difference: f64,
    /// sqrt(sigma_a^2 + sigma_b^2).
    pub sigma: f64,
    pub z: f64,
}

/// Jennrich's test of equal correlation matrices.
#[derive(Clone, Debug, Serialize)]
pub struct CorrelationTest {
    pub chi_square: f64,
    pub dof: usize,
    pub p_value: f64,
    /// The sample sizes used (posed images of each calibration).
    pub n_a: usize,
    pub n_b: usize,
}

/// The two calibrations' parameters compared (same model).
#[derive(Clone, Debug, Serialize)]
pub struct ParameterComparison {
    pub parameters: Vec<ParameterDifference>,
    /// Parameters held in one or both calibrations, left out.
    pub not_compared: Vec<String>,
    pub hotelling: HotellingTest,
    /// `None` when an image count is unknown or fewer than 2 parameters are compared.
    pub correlation: Option<CorrelationTest>,
}

/// The projection difference over a grid against its propagated covariance.
#[derive(Clone, Debug, Serialize)]
pub struct ProjectionTest {
    /// Grid (columns, rows) over A's image.
    pub grid: (usize, usize),
    pub fit_rotation: bool,
    /// Compared pixels of A's image, their difference (B's projection of A's ray minus the
    /// pixel, rotation removed when fitted), its predicted sd of one coordinate, and its
    /// Mahalanobis distance squared (chi2(2) under H0).
    pub pixels: Vec<[f64; 2]>,
    pub difference_px: Vec<[f64; 2]>,
    pub predicted_sigma_px: Vec<f64>,
    pub mahalanobis: Vec<f64>,
    /// RMS over the grid of |difference| and of its predicted value sqrt(2) * sigma.
    pub rms_px: f64,
    pub predicted_rms_px: f64,
    /// The summary statistic e^T C^+ e, its dof (rank of C) and p-value.
    pub chi_square: f64,
    pub dof: usize,
    pub p_value: f64,
    /// RMS of the part of the difference no parameter change explains (outside C's span).
    pub unexplained_rms_px: f64,
}

/// Everything `compare` says about two calibrations with covariances.
#[derive(Clone, Debug, Serialize)]
pub struct CalibrationComparison {
    pub model_a: String,
    pub model_b: String,
    /// `None` when the models differ (then only the projections are compared).
    pub parameters: Option<ParameterComparison>,
    pub projection: ProjectionTest,
    pub alpha: f64,
    /// The p-value the verdict rests on: Hotelling's when the models agree, else the
    /// projection test's.
    pub p_value: f64,
    /// Whether the difference is significant at `alpha` (the cameras differ).
    pub different: bool,
    /// How the p-values were obtained, in words (approximations, fallbacks).
    pub notes: Vec<String>,
}

/// Options of [`compare_calibrations`].
#[derive(Clone, Copy, Debug)]
pub struct CompareOptions {
    pub grid: (usize, usize),
    pub fit_rotation: bool,
    pub alpha: f64,
}

impl Default for CompareOptions {
    fn default() -> Self {
        CompareOptions {
            grid: (16, 12),
            fit_rotation: false,
            alpha: 0.01,
        }
    }
}

/// Compares two calibrations with their covariances: parameters (same model) and projections.
pub fn compare_calibrations(
    a: &ParameterEstimate,
    b: &ParameterEstimate,
    options: &CompareOptions,
) -> Result<CalibrationComparison> {
    if !(options.alpha > 0.0 && options.alpha < 1.0) {
        return Err(CalibError::InvalidInput(format!(
            "alpha must be in (0, 1), got {}",
            options.alpha
        )));
    }
    if a.camera.image_size != b.camera.image_size {
        return Err(CalibError::InvalidInput(
            "the two calibrations are for different image sizes".into(),
        ));
    }
    let mut notes = Vec::new();
    let same_model = a.camera.model == b.camera.model;
    let parameters = if same_model {
        let p = compare_parameters(a, b)?;
        if p.hotelling.dof2.is_none() {
            notes.push(
                "a file lacks its redundancy: Hotelling's T^2 is referred to chi-square(p) (covariances taken as known)".into(),
            );
        } else {
            notes.push(
                "Hotelling's T^2 / p ~ F(p, nu), nu the Satterthwaite dof of the two sigma0^2 (docs/compare.md)".into(),
            );
        }
        Some(p)
    } else {
        notes.push(format!(
            "the models differ ({} vs {}): compared in projection space only",
            a.camera.model.name(),
            b.camera.model.name()
        ));
        None
    };
    let projection = projection_test(a, b, options.grid, options.fit_rotation)?;
    let p_value = parameters
        .as_ref()
        .map_or(projection.p_value, |p| p.hotelling.p_value);
    Ok(CalibrationComparison {
        model_a: a.camera.model.name(),
        model_b: b.camera.model.name(),
        parameters,
        projection,
        alpha: options.alpha,
        p_value,
        different: p_value < options.alpha,
        notes,
    })
}

/// Parameter comparison of two calibrations of one model.
pub fn compare_parameters(
    a: &ParameterEstimate,
    b: &ParameterEstimate,
) -> Result<ParameterComparison> {
    if a.camera.model != b.camera.model {
        return Err(CalibError::InvalidInput(
            "the parameters of different lens models cannot be compared".into(),
        ));
    }
    let names = a.camera.model.param_names();
    let common: Vec<usize> = a
        .free
        .iter()
        .copied()
        .filter(|i| b.free.contains(i))
        .collect();
    if common.is_empty() {
        return Err(CalibError::InvalidInput(
            "no parameter is estimated in both calibrations".into(),
        ));
    }
    let not_compared = (0..names.len())
        .filter(|i| !common.contains(i))
        .map(|i| names[i].to_string())
        .collect();
    let (full_a, full_b) = (a.full_covariance(), b.full_covariance());
    let pick = |m: &DMatrix<f64>| {
        DMatrix::from_fn(common.len(), common.len(), |r, c| m[(common[r], common[c])])
    };
    let (sigma_a, sigma_b) = (pick(&full_a), pick(&full_b));
    let d = DVector::from_iterator(
        common.len(),
        common
            .iter()
            .map(|&i| b.camera.params[i] - a.camera.params[i]),
    );
    let hotelling = hotelling(&d, &sigma_a, &sigma_b, a.redundancy, b.redundancy)?;
    let parameters = common
        .iter()
        .enumerate()
        .map(|(k, &i)| {
            let sigma = (sigma_a[(k, k)] + sigma_b[(k, k)]).sqrt();
            ParameterDifference {
                name: names[i].to_string(),
                a: a.camera.params[i],
                b: b.camera.params[i],
                difference: d[k],
                sigma,
                z: d[k] / sigma,
            }
        })
        .collect();
    let correlation = match (a.num_images, b.num_images) {
        (Some(n_a), Some(n_b)) if common.len() >= 2 => Some(jennrich_test(
            &correlation_of(&sigma_a),
            n_a,
            &correlation_of(&sigma_b),
            n_b,
        )?),
        _ => None,
    };
    Ok(ParameterComparison {
        parameters,
        not_compared,
        hotelling,
        correlation,
    })
}

/// Hotelling's T^2 of `d ~ N(0, sigma_a + sigma_b)`, with the F reference of the module header
/// when both redundancies are known, else chi-square.
pub fn hotelling(
    d: &DVector<f64>,
    sigma_a: &DMatrix<f64>,
    sigma_b: &DMatrix<f64>,
    redundancy_a: Option<usize>,
    redundancy_b: Option<usize>,
) -> Result<HotellingTest> {
    let p = d.len();
    let s = sigma_a + sigma_b;
    let chol = s.clone().cholesky().ok_or_else(|| {
        CalibError::Undetermined(
            "the summed covariance of the two calibrations is not positive definite".into(),
        )
    })?;
    let t2 = d.dot(&chol.solve(d));
    let f = t2 / p as f64;
    let (dof2, p_value, distribution) = match (redundancy_a, redundancy_b) {
        (Some(r_a), Some(r_b)) => {
            let w_a = chol.solve(sigma_a).trace() / p as f64;
            let w_b = 1.0 - w_a;
            let nu = 1.0 / (w_a * w_a / r_a as f64 + w_b * w_b / r_b as f64);
            (Some(nu), f_sf(f, p as f64, nu), "F")
        }
        _ => (None, chi2_sf(t2, p as f64), "chi-square"),
    };
    Ok(HotellingTest {
        t2,
        f,
        dof1: p,
        dof2,
        p_value,
        distribution: distribution.into(),
    })
}

/// The correlation matrix of a covariance.
fn correlation_of(sigma: &DMatrix<f64>) -> DMatrix<f64> {
    let n = sigma.nrows();
    DMatrix::from_fn(n, n, |i, j| {
        sigma[(i, j)] / (sigma[(i, i)] * sigma[(j, j)]).sqrt()
    })
}

/// Jennrich's (1970) test that two p x p correlation matrices, of samples of `n_a` and `n_b`
/// draws, are of one population: with `R = (n_a R_a + n_b R_b) / (n_a + n_b)`,
/// `c = n_a n_b / (n_a + n_b)`, `Z = sqrt(c) R^-1 (R_a - R_b)`, `S = I + R o R^-1`
/// (elementwise product), `chi2 = tr(Z^2) / 2 - dg(Z)^T S^-1 dg(Z)` ~ chi2(p (p - 1) / 2).
pub fn jennrich_test(
    r_a: &DMatrix<f64>,
    n_a: usize,
    r_b: &DMatrix<f64>,
    n_b: usize,
) -> Result<CorrelationTest> {
    let p = r_a.nrows();
    if p < 2 || r_b.nrows() != p || n_a == 0 || n_b == 0 {
        return Err(CalibError::InvalidInput(
            "the correlation test needs two matrices of the same size (at least 2 x 2) and positive sample sizes".into(),
        ));
    }
    let (na, nb) = (n_a as f64, n_b as f64);
    let pooled = (r_a * na + r_b * nb) / (na + nb);
    let inverse = pooled.clone().try_inverse().ok_or_else(|| {
        CalibError::Undetermined("the pooled correlation matrix is singular".into())
    })?;
    let c = na * nb / (na + nb);
    let z = (&inverse * (r_a - r_b)) * c.sqrt();
    let s = DMatrix::identity(p, p) + pooled.component_mul(&inverse);
    let dg = z.diagonal();
    let s_inv_dg = s
        .lu()
        .solve(&dg)
        .ok_or_else(|| CalibError::Undetermined("Jennrich's S matrix is singular".into()))?;
    let chi_square = 0.5 * (&z * &z).trace() - dg.dot(&s_inv_dg);
    let dof = p * (p - 1) / 2;
    Ok(CorrelationTest {
        chi_square,
        dof,
        p_value: chi2_sf(chi_square.max(0.0), dof as f64),
        n_a,
        n_b,
    })
}

/// Relative singular value below which a mode of the projection covariance counts as absent.
const RANK_TOLERANCE: f64 = 1e-6;

/// The same for two models: linearised at two different cameras, directions the two spans
/// share at the truth differ by about the relative parameter difference (~1e-3), and would
/// enter with a spuriously small variance; modes below this fraction of the largest are left
/// out (their part of the difference goes to the unexplained rms).
const MODEL_SPAN_TOLERANCE: f64 = 1e-2;

/// The projection difference of A and B over a grid of A's image against the covariance
/// propagated from both (module header).
pub fn projection_test(
    a: &ParameterEstimate,
    b: &ParameterEstimate,
    (cols, rows): (usize, usize),
    fit_rotation: bool,
) -> Result<ProjectionTest> {
    let lin = linearise_pair(a, b, cols, rows)?;
    let r = &lin.rotation;
    let gram_inv = (r.transpose() * r)
        .try_inverse()
        .ok_or_else(|| CalibError::Undetermined("the grid does not determine a rotation".into()))?;
    // P m = m - R (R^T R)^-1 R^T m: what a rotation of B's frame cannot explain.
    let project_rotation = |m: &DMatrix<f64>| m - r * (&gram_inv * (r.transpose() * m));
    let (e, h) = if fit_rotation {
        let e = DMatrix::from_column_slice(lin.difference.len(), 1, lin.difference.as_slice());
        (project_rotation(&e).column(0).into(), lin.h.clone())
    } else {
        (lin.difference.clone(), lin.h.clone())
    };
    let (k, tolerance) = if a.camera.model == b.camera.model {
        // One model: both differences act through B's Jacobian (A's equals it to first order),
        // so the covariance is G_B (Sigma_A + Sigma_B) G_B^T, of rank the parameters free in
        // either: no nearly-shared direction of two spans enters.
        let s = a.full_covariance() + b.full_covariance();
        (&lin.g_b * symmetric_sqrt(&s), RANK_TOLERANCE)
    } else {
        let sigma = block_diagonal(&a.covariance, &b.covariance);
        (&h * symmetric_sqrt(&sigma), MODEL_SPAN_TOLERANCE)
    };
    let k = if fit_rotation {
        project_rotation(&k)
    } else {
        k
    };
    let (chi_square, dof, unexplained) = pseudo_mahalanobis(&k, &e, tolerance)?;
    let v = lin.pixels.len();
    let mut mahalanobis = Vec::with_capacity(v);
    let mut predicted_sigma_px = Vec::with_capacity(v);
    for i in 0..v {
        let rows_k = k.rows(2 * i, 2);
        let c: Matrix2<f64> = (rows_k * rows_k.transpose())
            .fixed_view::<2, 2>(0, 0)
            .into();
        let ei = Vector2::new(e[2 * i], e[2 * i + 1]);
        predicted_sigma_px.push((0.5 * c.trace()).sqrt());
        mahalanobis.push(match c.try_inverse() {
            Some(ci) => ei.dot(&(ci * ei)),
            None => f64::NAN,
        });
    }
    let rms = |x: f64| (x / v as f64).sqrt();
    Ok(ProjectionTest {
        grid: (cols, rows),
        fit_rotation,
        pixels: lin.pixels.iter().map(|p| [p.x, p.y]).collect(),
        difference_px: (0..v).map(|i| [e[2 * i], e[2 * i + 1]]).collect(),
        rms_px: rms(e.norm_squared()),
        predicted_rms_px: rms(predicted_sigma_px.iter().map(|s| 2.0 * s * s).sum()),
        predicted_sigma_px,
        mahalanobis,
        chi_square,
        dof,
        p_value: chi2_sf(chi_square, dof as f64),
        unexplained_rms_px: rms(unexplained * unexplained),
    })
}

/// The stacked difference and its Jacobians over the grid.
struct PairLinearisation {
    pixels: Vec<Vector2<f64>>,
    /// e, 2 per pixel (u then v).
    difference: DVector<f64>,
    /// d e / d (free params of A, free params of B).
    h: DMatrix<f64>,
    /// d project_B / d (all params of B), model order.
    g_b: DMatrix<f64>,
    /// d e / d rotation of B's frame.
    rotation: DMatrix<f64>,
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn linearise_pair(
    a: &ParameterEstimate,
    b: &ParameterEstimate,
    cols: usize,
    rows: usize,
) -> Result<PairLinearisation> {
    let (na, nb) = (a.free.len(), b.free.len());
    let mut pixels = Vec::new();
    let mut blocks = Vec::new();
    for q in grid_pixels(&a.camera, cols, rows)? {
        let Ok(ray) = a.camera.unproject(&q) else {
            continue;
        };
        let (Ok(pa), Ok(pb)) = (
            a.camera.project_with_jacobians(&ray),
            b.camera.project_with_jacobians(&ray),
        ) else {
            continue;
        };
        let ja = pa.d_px_d_point;
        let Some(gram_inv) = (ja * ja.transpose()).try_inverse() else {
            continue;
        };
        let m = pb.d_px_d_point * ja.transpose() * gram_inv;
        let mut hk = DMatrix::zeros(2, na + nb);
        for (c, &i) in a.free.iter().enumerate() {
            let col = -(m * pa.d_px_d_params.column(i));
            hk.fixed_view_mut::<2, 1>(0, c).copy_from(&col);
        }
        for (c, &i) in b.free.iter().enumerate() {
            hk.fixed_view_mut::<2, 1>(0, na + c)
                .copy_from(&pb.d_px_d_params.column(i));
        }
        let rk = pb.d_px_d_point * (-skew(&ray));
        blocks.push((pb.px - q, hk, rk, pb.d_px_d_params.clone()));
        pixels.push(q);
    }
    if 2 * pixels.len() < cols * rows {
        return Err(CalibError::InvalidInput(format!(
            "only {} of the {} grid pixels can be mapped by both cameras",
            pixels.len(),
            cols * rows
        )));
    }
    let v = pixels.len();
    let mut difference = DVector::zeros(2 * v);
    let mut h = DMatrix::zeros(2 * v, na + nb);
    let mut rotation = DMatrix::zeros(2 * v, 3);
    let n_b = b.camera.params.len();
    let mut g_b = DMatrix::zeros(2 * v, n_b);
    for (i, (e, hk, rk, gk)) in blocks.iter().enumerate() {
        g_b.view_mut((2 * i, 0), (2, n_b)).copy_from(gk);
        difference[2 * i] = e.x;
        difference[2 * i + 1] = e.y;
        h.view_mut((2 * i, 0), (2, na + nb)).copy_from(hk);
        rotation.view_mut((2 * i, 0), (2, 3)).copy_from(rk);
    }
    Ok(PairLinearisation {
        pixels,
        difference,
        h,
        g_b,
        rotation,
    })
}

fn block_diagonal(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let (na, nb) = (a.nrows(), b.nrows());
    let mut m = DMatrix::zeros(na + nb, na + nb);
    m.view_mut((0, 0), (na, na)).copy_from(a);
    m.view_mut((na, na), (nb, nb)).copy_from(b);
    m
}

/// The symmetric square root of a positive semi-definite matrix (negative eigenvalues, from
/// rounding, clipped to 0).
fn symmetric_sqrt(m: &DMatrix<f64>) -> DMatrix<f64> {
    let eig = m.clone().symmetric_eigen();
    let roots = eig.eigenvalues.map(|l| l.max(0.0).sqrt());
    &eig.eigenvectors * DMatrix::from_diagonal(&roots) * eig.eigenvectors.transpose()
}

/// `e^T (K K^T)^+ e`, the rank of K, and the norm of the part of `e` outside K's span.
fn pseudo_mahalanobis(
    k: &DMatrix<f64>,
    e: &DVector<f64>,
    tolerance: f64,
) -> Result<(f64, usize, f64)> {
    let svd = k.clone().svd(true, false);
    let u = svd
        .u
        .ok_or_else(|| CalibError::Undetermined("SVD of the projection covariance".into()))?;
    let s_max = svd.singular_values.iter().copied().fold(0.0, f64::max);
    if s_max <= 0.0 {
        return Err(CalibError::Undetermined(
            "the covariances give the projections no uncertainty".into(),
        ));
    }
    let mut chi_square = 0.0;
    let mut rank = 0;
    let mut explained = DVector::zeros(e.len());
    for (i, &s) in svd.singular_values.iter().enumerate() {
        if s > tolerance * s_max {
            let ui = u.column(i);
            let c = ui.dot(e);
            chi_square += (c / s).powi(2);
            explained += ui * c;
            rank += 1;
        }
    }
    Ok((chi_square, rank, (e - explained).norm()))
}

/// Regularised incomplete beta `I_x(a, b)` (Numerical Recipes 6.4: the continued fraction,
/// on the side of the symmetry `I_x(a, b) = 1 - I_{1-x}(b, a)` where it converges fast).
pub fn regularized_beta(x: f64, a: f64, b: f64) -> f64 {
    if !(a > 0.0 && b > 0.0 && (0.0..=1.0).contains(&x)) {
        return f64::NAN;
    }
    if x == 0.0 || x == 1.0 {
        return x;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_continued_fraction(x, a, b) / a
    } else {
        1.0 - front * beta_continued_fraction(1.0 - x, b, a) / b
    }
}

/// The continued fraction of the incomplete beta (modified Lentz).
fn beta_continued_fraction(x: f64, a: f64, b: f64) -> f64 {
    let tiny = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..10_000 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    h
}

/// `P(X > f)` for `X ~ F(d1, d2)`: `I_{d2 / (d2 + d1 f)}(d2 / 2, d1 / 2)`.
pub fn f_sf(f: f64, d1: f64, d2: f64) -> f64 {
    if f <= 0.0 {
        return 1.0;
    }
    if d2.is_infinite() {
        return chi2_sf(f * d1, d1);
    }
    regularized_beta(d2 / (d2 + d1 * f), 0.5 * d2, 0.5 * d1)
}

/// The two-sided standard-normal critical value at level `alpha`.
pub fn normal_two_sided_critical(alpha: f64) -> f64 {
    chi2_quantile(1.0 - alpha, 1.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel, OpenCvTerms};
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// F upper quantiles from printed tables (NIST/SEMATECH e-Handbook 1.3.6.7.3): the
    /// survival function at the tabled value is the table's level, to its 4 digits.
    #[test]
    fn f_survival_matches_tables() {
        let table = [
            (3.708, 3.0, 10.0, 0.05),
            (4.171, 1.0, 30.0, 0.05),
            (2.534, 5.0, 30.0, 0.05),
            (4.103, 5.0, 20.0, 0.01),
            (2.323, 10.0, 10.0, 0.10),
            (6.552, 3.0, 10.0, 0.01),
        ];
        for (f, d1, d2, alpha) in table {
            let p = f_sf(f, d1, d2);
            assert!((p - alpha).abs() < 0.01 * alpha, "F({d1},{d2}) at {f}: {p}");
        }
        // I_x(a, 1) = x^a and the chi-square limit.
        assert!((regularized_beta(0.3, 2.5, 1.0) - 0.3f64.powf(2.5)).abs() < 1e-13);
        let big = f_sf(2.0, 4.0, 1e7);
        assert!((big - chi2_sf(8.0, 4.0)).abs() < 1e-5);
    }

    fn camera() -> Camera {
        Camera::new(
            LensModel::OpenCv(OpenCvTerms {
                k3: false,
                rational: false,
                thin_prism: false,
                tilt: false,
            }),
            vec![600.0, 600.0, 512.0, 380.0, -0.18, 0.05, 0.0, 0.0],
            ImageSize {
                width: 1024,
                height: 768,
            },
        )
        .unwrap()
    }

    /// A covariance with realistic correlations (fx-fy, f-k1, k1-k2) and sigmas: a
    /// two-factor correlation `rho_ij = l_i . l_j` (i != j), positive definite as every
    /// |l_i| < 1.
    fn covariance(scale: f64) -> DMatrix<f64> {
        let s = [0.8, 0.8, 0.5, 0.5, 2e-3, 4e-3, 1e-4, 1e-4];
        let l = [
            [0.9, 0.3],
            [0.85, 0.35],
            [0.0, 0.2],
            [0.1, 0.0],
            [0.5, -0.6],
            [-0.4, 0.7],
            [0.0, 0.1],
            [0.1, 0.0],
        ];
        DMatrix::from_fn(8, 8, |i, j| {
            let rho = if i == j {
                1.0
            } else {
                l[i][0] * l[j][0] + l[i][1] * l[j][1]
            };
            scale * s[i] * s[j] * rho
        })
    }

    /// A draw of the camera's parameters from N(truth, sigma) (the estimate's covariance
    /// scaled by a sigma0^2 ~ chi2(r) / r when `redundancy` is given).
    fn draw(
        sigma: &DMatrix<f64>,
        redundancy: Option<usize>,
        rng: &mut StdRng,
    ) -> ParameterEstimate {
        let truth = camera();
        let l = sigma.clone().cholesky().unwrap().l();
        let z = DVector::<f64>::from_fn(8, |_, _| StandardNormal.sample(rng));
        let params = DVector::from_vec(truth.params.clone()) + l * z;
        let s0_sq = redundancy.map_or(1.0, |r| {
            (0..r)
                .map(|_| {
                    let x: f64 = StandardNormal.sample(rng);
                    x * x
                })
                .sum::<f64>()
                / r as f64
        });
        ParameterEstimate {
            camera: Camera::new(truth.model, params.as_slice().to_vec(), truth.image_size).unwrap(),
            free: (0..8).collect(),
            covariance: sigma * s0_sq,
            redundancy,
            num_images: None,
        }
    }

    /// Binomial bound: |rate - alpha| < 3 sqrt(alpha (1 - alpha) / N).
    fn assert_rate(hits: usize, n: usize, alpha: f64, what: &str) {
        let rate = hits as f64 / n as f64;
        let bound = 3.0 * (alpha * (1.0 - alpha) / n as f64).sqrt();
        assert!(
            (rate - alpha).abs() < bound,
            "{what}: rate {rate} vs {alpha} +- {bound}"
        );
    }

    /// Parameters drawn from known covariances (sigma0 estimated with 8 and 12 dof, so the F
    /// reference matters): Hotelling's false-alarm rate at alpha 0.05 and 0.2 is alpha within
    /// three binomial sigmas over 2000 pairs; the chi-square reference with the same draws
    /// rejects too often (a check that the test can tell the two apart).
    #[test]
    fn hotelling_false_alarm_rate_is_alpha() {
        let mut rng = StdRng::seed_from_u64(7);
        let (sa, sb) = (covariance(1.0), covariance(2.0));
        let n = 2000;
        let (mut f05, mut f20, mut chi05) = (0, 0, 0);
        for _ in 0..n {
            let a = draw(&sa, Some(8), &mut rng);
            let b = draw(&sb, Some(12), &mut rng);
            let c = compare_parameters(&a, &b).unwrap();
            let h = &c.hotelling;
            f05 += usize::from(h.p_value < 0.05);
            f20 += usize::from(h.p_value < 0.2);
            chi05 += usize::from(chi2_sf(h.t2, 8.0) < 0.05);
        }
        assert_rate(f05, n, 0.05, "F at 0.05");
        assert_rate(f20, n, 0.2, "F at 0.2");
        assert!(
            chi05 as f64 / n as f64 > 0.08,
            "chi-square at 0.05: {chi05}"
        );
    }

    /// z-scores are N(0, 1): their rate beyond 1.96 is 5% within binomial error, and a 2 px
    /// shift of cx (sigma 0.5 * sqrt(2)) gives z = 2.83 on average.
    #[test]
    fn z_scores_are_standard_normal_and_see_a_shift() {
        let mut rng = StdRng::seed_from_u64(8);
        let sigma = covariance(1.0);
        let (mut beyond, mut total) = (0, 0);
        let mut shifted_z = 0.0;
        let n = 500;
        for _ in 0..n {
            let a = draw(&sigma, None, &mut rng);
            let mut b = draw(&sigma, None, &mut rng);
            let c = compare_parameters(&a, &b).unwrap();
            for p in &c.parameters {
                beyond += usize::from(p.z.abs() > 1.959_964);
                total += 1;
            }
            b.camera.params[2] += 2.0;
            shifted_z += compare_parameters(&a, &b).unwrap().parameters[2].z / n as f64;
        }
        assert_rate(beyond, total, 0.05, "|z| > 1.96");
        let expected = 2.0 / (0.5 * 2f64.sqrt());
        assert!(
            (shifted_z - expected).abs() < 3.0 / (n as f64).sqrt(),
            "{shifted_z}"
        );
    }

    /// Jennrich's test on sample correlation matrices of Gaussian data of one population
    /// (n = 60 and 80, p = 4): false alarms at 5% within binomial error over 1000 pairs; the
    /// chi-square approximation is asymptotic, so the bound is 3 sigma. A second population
    /// with one correlation changed from 0.5 to 0: Fisher's z of the change is 0.549 with a
    /// standard error of sqrt(1/57 + 1/77) = 0.175, a noncentrality of about 9.8 on 6 dof,
    /// whose power at 5% is about 0.68; 3 binomial sigmas below it is 0.63.
    #[test]
    fn jennrich_false_alarms_and_power() {
        let mut rng = StdRng::seed_from_u64(9);
        let mut truth = DMatrix::<f64>::identity(4, 4);
        for (i, j, r) in [(0, 1, 0.5), (1, 2, -0.3), (0, 3, 0.2)] {
            truth[(i, j)] = r;
            truth[(j, i)] = r;
        }
        let mut other = truth.clone();
        other[(0, 1)] = 0.0;
        other[(1, 0)] = 0.0;
        let sample = |r: &DMatrix<f64>, n: usize, rng: &mut StdRng| {
            let l = r.clone().cholesky().unwrap().l();
            let x =
                DMatrix::<f64>::from_fn(n, 4, |_, _| StandardNormal.sample(rng)) * l.transpose();
            let mean = x.row_mean();
            let centred = DMatrix::from_fn(n, 4, |i, j| x[(i, j)] - mean[j]);
            correlation_of(&(centred.transpose() * centred))
        };
        let n = 1000;
        let (mut alarms, mut found) = (0, 0);
        for _ in 0..n {
            let ra = sample(&truth, 60, &mut rng);
            let rb = sample(&truth, 80, &mut rng);
            alarms += usize::from(jennrich_test(&ra, 60, &rb, 80).unwrap().p_value < 0.05);
            let rc = sample(&other, 80, &mut rng);
            found += usize::from(jennrich_test(&ra, 60, &rc, 80).unwrap().p_value < 0.05);
        }
        assert_rate(alarms, n, 0.05, "Jennrich");
        assert!(found as f64 / n as f64 > 0.63, "power {found}");
    }

    /// The projection test on parameter draws: its p-values are uniform (5% and 20% rates
    /// within binomial error over 400 pairs, with and without the rotation fit), and the per-point
    /// Mahalanobis distances average 2 (chi2(2)).
    #[test]
    fn projection_test_is_calibrated() {
        let mut rng = StdRng::seed_from_u64(10);
        let sigma = covariance(1.0);
        let n = 400;
        for fit_rotation in [false, true] {
            let (mut r05, mut r20, mut mean_m) = (0, 0, 0.0);
            for _ in 0..n {
                let a = draw(&sigma, None, &mut rng);
                let b = draw(&sigma, None, &mut rng);
                let t = projection_test(&a, &b, (12, 9), fit_rotation).unwrap();
                r05 += usize::from(t.p_value < 0.05);
                r20 += usize::from(t.p_value < 0.2);
                mean_m += t.mahalanobis.iter().sum::<f64>() / t.mahalanobis.len() as f64;
                // Only second-order terms leave the span: a small fraction of the difference.
                assert!(
                    t.unexplained_rms_px < 0.05 * t.predicted_rms_px,
                    "{} of {}",
                    t.unexplained_rms_px,
                    t.predicted_rms_px
                );
            }
            assert_rate(r05, n, 0.05, "projection 5%");
            assert_rate(r20, n, 0.2, "projection 20%");
            // Each point's mean of chi2(2) draws, averaged: correlated over the grid, so the
            // bound is the one of n independent chi2(2) (sd 2 / sqrt(n)) times 3.
            let mean_m = mean_m / n as f64;
            assert!(
                (mean_m - 2.0).abs() < 3.0 * 2.0 / (n as f64).sqrt(),
                "{mean_m}"
            );
        }
    }

    /// Different models are compared in projection space: a Brown-free OpenCV camera against
    /// the same lens in OpenCV5 (k3 = 0 added) is no difference.
    #[test]
    fn different_models_compare_in_projection_space() {
        let mut rng = StdRng::seed_from_u64(11);
        let sigma = covariance(1.0);
        let a = draw(&sigma, Some(500), &mut rng);
        let mut params = a.camera.params.clone();
        params.push(0.0);
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        let mut cov9 = DMatrix::zeros(9, 9);
        cov9.view_mut((0, 0), (8, 8)).copy_from(&sigma);
        cov9[(8, 8)] = 1e-6;
        let b = ParameterEstimate {
            camera: Camera::new(model, params, a.camera.image_size).unwrap(),
            free: (0..9).collect(),
            covariance: cov9,
            redundancy: Some(500),
            num_images: None,
        };
        let c = compare_calibrations(&a, &b, &CompareOptions::default()).unwrap();
        assert!(c.parameters.is_none());
        assert!(
            c.projection.chi_square < 1e-6 && !c.different,
            "{:?}",
            c.projection.chi_square
        );
    }
}
