//! Regularisation of a splined model, for an adjustment to append to its residuals.
//!
//! Per component c (x, y) of the spline values s_c(i, j) at knot column i, row j, in pixels
//! (times f_c = fx or fy):
//!
//! ```text
//! roughness  w_r f_c (s(i-1,j) - 2 s(i,j) + s(i+1,j)),  w_r f_c (s(i,j-1) - 2 s(i,j) + s(i,j+1)),
//!            w_r f_c sqrt(2) (s(i+1,j+1) - s(i+1,j) - s(i,j+1) + s(i,j))     (thin-plate energy)
//! affine     w_a f_c a_c, w_a f_c b_c, w_a f_c g_c   where s_c ~ a_c + b_c xi + g_c eta is the
//!            least-squares plane over the knots, xi, eta = knot position / largest |x| knot
//! ```
//!
//! The roughness terms vanish exactly for an affine correction, which the core (fx fy cx cy)
//! and, in a calibration, the roll of the poses reproduce; the affine terms pull that part to
//! zero so the core stays identifiable (mrcal instead holds the core fixed or pulls every
//! value to zero). Weight rule ([`Regularization::for_observations`]): each group costs
//! rho = 1% of the measurement cost when its residuals are as large as the measurement noise:
//! w = sqrt(rho 2 N_obs / M_group).

use nalgebra::DMatrix;

use super::Grid;
use crate::error::{CameraError, Result};
use crate::Camera;

/// Fraction of the measurement cost each group of regularisation residuals costs when its
/// residuals are at the noise level (the weight rule).
pub const REGULARIZATION_FRACTION: f64 = 0.01;

/// Weights of the regularisation residuals (dimensionless: the residuals are in pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Regularization {
    /// Multiplies the roughness (second-difference) residuals, w_r.
    pub roughness_weight: f64,
    /// Multiplies the affine-part residuals, w_a.
    pub affine_weight: f64,
}

impl Regularization {
    /// The weight rule for an adjustment of `num_observations` 2-D observations of a camera
    /// with `grid`: w = sqrt(rho 2 N_obs / M) per group of M residuals, rho =
    /// [`REGULARIZATION_FRACTION`], so that each group adds rho to the cost when its
    /// residuals are at the noise level, whatever the noise.
    pub fn for_observations(grid: &Grid, num_observations: usize) -> Regularization {
        let budget = REGULARIZATION_FRACTION * 2.0 * num_observations as f64;
        Regularization {
            roughness_weight: (budget / num_roughness_rows(grid).max(1) as f64).sqrt(),
            affine_weight: (budget / 6.0).sqrt(),
        }
    }
}

/// One residual per component: w * sum of (knot number, coefficient) over its stencil.
pub(crate) type Stencil = Vec<(usize, f64)>;

/// The roughness stencils over knot numbers j nx + i, unweighted.
pub(crate) fn roughness_stencils(grid: &Grid) -> Vec<Stencil> {
    let (nx, ny) = (grid.nx, grid.ny);
    let k = |i: usize, j: usize| j * nx + i;
    let mut rows = Vec::with_capacity(num_roughness_rows(grid) / 2);
    for j in 0..ny {
        for i in 1..nx - 1 {
            rows.push(vec![
                (k(i - 1, j), 1.0),
                (k(i, j), -2.0),
                (k(i + 1, j), 1.0),
            ]);
        }
    }
    for j in 1..ny - 1 {
        for i in 0..nx {
            rows.push(vec![
                (k(i, j - 1), 1.0),
                (k(i, j), -2.0),
                (k(i, j + 1), 1.0),
            ]);
        }
    }
    let r2 = std::f64::consts::SQRT_2;
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            rows.push(vec![
                (k(i + 1, j + 1), r2),
                (k(i + 1, j), -r2),
                (k(i, j + 1), -r2),
                (k(i, j), r2),
            ]);
        }
    }
    rows
}

/// The stencils giving the coefficients (a, b, g) of the least-squares plane
/// s ~ a + b xi + g eta over the knots.
fn affine_stencils(grid: &Grid) -> [Stencil; 3] {
    let (xs, ys) = grid.knot_positions();
    let scale = xs
        .last()
        .copied()
        .unwrap_or(1.0)
        .abs()
        .max(f64::MIN_POSITIVE);
    let n = (grid.nx * grid.ny) as f64;
    let mean_sq = |v: &[f64]| v.iter().map(|x| (x / scale).powi(2)).sum::<f64>() / v.len() as f64;
    let (sxx, syy) = (mean_sq(&xs), mean_sq(&ys));
    let mut rows: [Stencil; 3] = Default::default();
    for (j, y) in ys.iter().enumerate() {
        for (i, x) in xs.iter().enumerate() {
            let knot = j * grid.nx + i;
            rows[0].push((knot, 1.0 / n));
            rows[1].push((knot, x / scale / (n * sxx)));
            rows[2].push((knot, y / scale / (n * syy)));
        }
    }
    rows
}

/// Number of roughness residuals of `grid` (both components).
pub fn num_roughness_rows(grid: &Grid) -> usize {
    let (nx, ny) = (grid.nx, grid.ny);
    2 * (ny * (nx - 2) + nx * (ny - 2) + (nx - 1) * (ny - 1))
}

/// Number of residuals [`residuals`] returns for `grid`: the roughness rows and 6 affine
/// rows.
pub fn num_residuals(grid: &Grid) -> usize {
    num_roughness_rows(grid) + 6
}

/// Regularisation residuals (pixels) and their Jacobian with respect to the camera's
/// parameters (`param_names` order).
#[derive(Clone, Debug, PartialEq)]
pub struct RegularizationTerms {
    /// Roughness residuals (x, y interleaved per stencil: x-stencils' x component first, see
    /// the module header) then the 6 affine ones (a_x, a_y, b_x, b_y, g_x, g_y).
    pub residuals: Vec<f64>,
    /// The non-zero Jacobian entries as (residual row, parameter index, value); the rows
    /// depend on the spline values and on fx (x rows) or fy (y rows).
    pub jacobian: Vec<(usize, usize, f64)>,
}

impl RegularizationTerms {
    /// The Jacobian as a dense residuals x `num_params` matrix.
    pub fn dense_jacobian(&self, num_params: usize) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(self.residuals.len(), num_params);
        for &(row, col, v) in &self.jacobian {
            if row < j.nrows() && col < num_params {
                j[(row, col)] += v;
            }
        }
        j
    }
}

/// The regularisation residuals of a splined `camera` with weights `reg` (module header).
/// Errors: a camera that is not splined, or invalid parameters.
pub fn residuals(camera: &Camera, reg: &Regularization) -> Result<RegularizationTerms> {
    camera.validate_params()?;
    let grid = Grid::of(&camera.model).ok_or_else(|| CameraError::UnknownModel {
        name: camera.model.name(),
        known: "a splined-stereographic model (the only one with a regulariser)".to_string(),
    })?;
    let mut out = RegularizationTerms {
        residuals: Vec::with_capacity(num_residuals(&grid)),
        jacobian: Vec::new(),
    };
    let affine = affine_stencils(&grid);
    let groups = [
        (roughness_stencils(&grid), reg.roughness_weight),
        (affine.to_vec(), reg.affine_weight),
    ];
    for (stencils, weight) in &groups {
        for stencil in stencils {
            for component in 0..2 {
                push_row(&mut out, camera, stencil, component, *weight);
            }
        }
    }
    Ok(out)
}

/// Appends the residual w f_c sum(coef s_c) of `stencil` for `component` (0 = x, 1 = y).
fn push_row(
    out: &mut RegularizationTerms,
    camera: &Camera,
    stencil: &Stencil,
    component: usize,
    weight: f64,
) {
    let row = out.residuals.len();
    let f = camera.params[component];
    let index = |knot: usize| 4 + 2 * knot + component;
    let sum: f64 = stencil
        .iter()
        .map(|&(knot, coef)| coef * camera.params[index(knot)])
        .sum();
    out.residuals.push(weight * f * sum);
    out.jacobian.push((row, component, weight * sum));
    out.jacobian.extend(
        stencil
            .iter()
            .map(|&(knot, coef)| (row, index(knot), weight * f * coef)),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{jitter, splined, FISHEYE};

    fn camera(delta: impl Fn(f64, f64, usize) -> (f64, f64)) -> Camera {
        splined((3, 12, 9, 180), 300.0, FISHEYE, delta)
    }

    /// An affine correction has no roughness; its affine residuals are w f times its plane
    /// coefficients (knot positions scaled by the largest x knot).
    #[test]
    fn affine_corrections_are_smooth_and_measured() {
        let cam = camera(|x, y, _| (0.01 + 0.02 * x - 0.03 * y, -0.02 + 0.04 * y));
        let grid = Grid::of(&cam.model).unwrap();
        let reg = Regularization {
            roughness_weight: 2.0,
            affine_weight: 3.0,
        };
        let terms = residuals(&cam, &reg).unwrap();
        assert_eq!(terms.residuals.len(), num_residuals(&grid));
        let rough = num_roughness_rows(&grid);
        assert!(terms.residuals[..rough].iter().all(|r| r.abs() < 1e-12));
        let scale = grid.knot_positions().0.last().copied().unwrap();
        let (fx, fy) = (cam.params[0], cam.params[1]);
        let want = [
            0.01 * fx,
            -0.02 * fy,
            0.02 * scale * fx,
            0.0,
            -0.03 * scale * fx,
            0.04 * scale * fy,
        ];
        for (got, want) in terms.residuals[rough..].iter().zip(want) {
            assert!((got - 3.0 * want).abs() < 1e-9, "{got} vs {}", 3.0 * want);
        }
    }

    /// The residuals are linear in the spline values (bilinear with f): the Jacobian matches
    /// central differences to rounding.
    #[test]
    fn jacobian_matches_central_differences() {
        let cam = camera(|x, y, k| (0.01 * x * y + 1e-3 * jitter(k), 0.02 * x * x));
        let reg = Regularization {
            roughness_weight: 1.5,
            affine_weight: 0.7,
        };
        let j = residuals(&cam, &reg)
            .unwrap()
            .dense_jacobian(cam.model.num_params());
        for k in [0, 1, 4, 5, 27, 100, cam.model.num_params() - 1] {
            let h = 1e-6 * cam.params[k].abs().max(1.0);
            let at = |s: f64| {
                let mut c = cam.clone();
                c.params[k] += s * h;
                nalgebra::DVector::from_vec(residuals(&c, &reg).unwrap().residuals)
            };
            let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
            let err = (fd - j.column(k)).amax();
            // bilinear: central differences are exact up to the rounding of residuals of
            // ~1e2 px over h (~1e-13 * 1e2 / 1e-6)
            assert!(err < 1e-5 * j.column(k).amax().max(1.0), "param {k}: {err}");
        }
    }

    /// Roughness plus the affine pull leave no direction of the spline values free: the
    /// regulariser alone determines them (full column rank over the spline values).
    #[test]
    fn regulariser_has_full_rank_over_the_spline() {
        let cam = camera(|_, _, _| (0.0, 0.0));
        let reg = Regularization {
            roughness_weight: 1.0,
            affine_weight: 1.0,
        };
        let j = residuals(&cam, &reg)
            .unwrap()
            .dense_jacobian(cam.model.num_params());
        let spline = j.columns(4, j.ncols() - 4).into_owned();
        let sv = spline.singular_values();
        let (max, min) = (sv.max(), sv.min());
        assert!(min > 1e-6 * max, "singular values {min:e} .. {max:e}");
        let grid = Grid::of(&cam.model).unwrap();
        let rule = Regularization::for_observations(&grid, 1000);
        let budget = REGULARIZATION_FRACTION * 2000.0;
        assert!(
            (rule.roughness_weight.powi(2) * num_roughness_rows(&grid) as f64 - budget).abs()
                < 1e-9
        );
        assert!((rule.affine_weight.powi(2) * 6.0 - budget).abs() < 1e-9);
    }
}
