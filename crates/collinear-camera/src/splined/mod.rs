//! mrcal's splined stereographic model (`LENSMODEL_SPLINED_STEREOGRAPHIC`), valid beyond 90
//! degrees: the stereographic projection of the ray plus a B-spline correction.
//!
//! ```text
//! u     = 2 tan(theta / 2) (x, y) / |(x, y)| = 2 (x, y) / (|p| + z)   (stereographic plane)
//! d(u)  = sum_ab B_a(gx) B_b(gy) s_(i0+a, j0+b)      (B-spline surface, one for dx, one for dy)
//! px    = (fx (u_x + d_x) + cx, fy (u_y + d_y) + cy)
//! ```
//!
//! The knots sit on a square grid in u, centred on u = 0, with spacing
//! h = 2 u_edge / (nx - 1 - m), u_edge = 2 tan(fov_x / 4), m = 1 (order 2) or 2 (order 3), so
//! the in-bounds patches span u_x in [-u_edge, u_edge]; ny knots at the same spacing cover the
//! vertical. In knot units g = u / h + (n - 1) / 2; a cubic patch takes the 4 x 4 knots around
//! floor(g), a quadratic one the 3 x 3 around round(g), both clamped to the grid (beyond it the
//! edge patch is extrapolated, as mrcal does). Valid except straight back (|p| + z = 0) and
//! where the correction folds (det(I + d d / d u) <= 0). Unprojection: 2-D Newton on
//! u + d(u) = ((px - c) / f), then ray = (u, 1 - |u|^2 / 4) / (1 + |u|^2 / 4).
//! Details, the regulariser and the knot rule: `docs/splined.md`.

pub(crate) mod fit;
pub mod knots;
pub mod regularization;

use nalgebra::{DMatrix, Matrix2, Matrix2x3, Matrix2x4, Vector2, Vector3};

use crate::error::{CameraError, Result};
use crate::kannala_brandt::{invert_2d, invert_2d_from};
use crate::model::LensModel;

/// Steps of the continuation [`unproject`] falls back on when Newton's method from the
/// uncorrected value ends on a fold.
const UNPROJECT_CONTINUATION_STEPS: u32 = 16;

/// Largest support of one patch along one axis (cubic: 4 knots).
const MAX_SUPPORT: usize = 4;

/// The knot grid of a splined model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// B-spline degree, 2 or 3.
    pub order: u8,
    /// Knots across.
    pub nx: usize,
    /// Knots down.
    pub ny: usize,
    /// Knot spacing h in the stereographic plane (unitless, u = 2 tan(theta / 2)).
    pub spacing: f64,
}

impl Grid {
    /// The grid of `model`; `None` for a model that is not splined or an invalid
    /// configuration.
    pub fn of(model: &LensModel) -> Option<Grid> {
        let LensModel::SplinedStereographic {
            order,
            nx,
            ny,
            fov_x_deg,
        } = *model
        else {
            return None;
        };
        model.check_config().ok()?;
        let margin = if order == 2 { 1.0 } else { 2.0 };
        let u_edge = 2.0 * (f64::from(fov_x_deg).to_radians() / 4.0).tan();
        Some(Grid {
            order,
            nx: usize::from(nx),
            ny: usize::from(ny),
            spacing: 2.0 * u_edge / (f64::from(nx) - 1.0 - margin),
        })
    }

    /// Knot positions along x and along y in the stereographic plane, as mrcal's
    /// `knots_for_splined_models` gives them.
    pub fn knot_positions(&self) -> (Vec<f64>, Vec<f64>) {
        let axis = |n: usize| {
            (0..n)
                .map(|i| (i as f64 - (n as f64 - 1.0) / 2.0) * self.spacing)
                .collect()
        };
        (axis(self.nx), axis(self.ny))
    }

    /// Knots per patch along one axis: order + 1.
    pub fn support(&self) -> usize {
        usize::from(self.order) + 1
    }

    /// The in-bounds region of the grid, |u_x| <= x_edge and |u_y| <= y_edge: where each
    /// patch has its knots around it rather than extrapolating the edge patch.
    pub fn edges(&self) -> (f64, f64) {
        let margin = self.support() as f64 - 2.0;
        let edge = |n: usize| 0.5 * (n as f64 - 1.0 - margin) * self.spacing;
        (edge(self.nx), edge(self.ny))
    }

    /// Parameter index of `sx` at knot column `i`, row `j` (`sy` is the next one).
    pub fn param_index(&self, i: usize, j: usize) -> usize {
        4 + 2 * (j * self.nx + i)
    }

    /// The patch that evaluates the spline at `u`.
    pub(crate) fn patch(&self, u: &Vector2<f64>) -> Patch {
        let g = |v: f64, n: usize| v / self.spacing + (n as f64 - 1.0) / 2.0;
        let (i0, wx, dwx) = weights_1d(self.order, g(u.x, self.nx), self.nx);
        let (j0, wy, dwy) = weights_1d(self.order, g(u.y, self.ny), self.ny);
        let per_u = 1.0 / self.spacing;
        Patch {
            i0,
            j0,
            len: self.support(),
            wx,
            wy,
            dwx: dwx.map(|d| d * per_u),
            dwy: dwy.map(|d| d * per_u),
        }
    }
}

/// The knots of one patch and their tensor-product B-spline weights.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Patch {
    /// First knot column and row.
    pub i0: usize,
    pub j0: usize,
    /// Knots along each axis (order + 1).
    pub len: usize,
    /// 1-D weights along x and y, and their derivatives with respect to u_x and u_y.
    pub wx: [f64; MAX_SUPPORT],
    pub wy: [f64; MAX_SUPPORT],
    pub dwx: [f64; MAX_SUPPORT],
    pub dwy: [f64; MAX_SUPPORT],
}

impl Patch {
    /// (knot column, knot row, weight) of every knot of the patch.
    pub(crate) fn knots(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.len).flat_map(move |b| {
            (0..self.len).map(move |a| (self.i0 + a, self.j0 + b, self.wx[a] * self.wy[b]))
        })
    }
}

/// `v` rounded down to an index, clamped to [lo, hi] (NaN gives lo).
fn clamp_index(v: f64, lo: usize, hi: usize) -> usize {
    if !(v >= lo as f64) {
        lo
    } else if v >= hi as f64 {
        hi
    } else {
        v as usize
    }
}

/// First control index, weights and their derivatives d / d g of the uniform B-spline of
/// `order` at knot coordinate `g` on `n` knots. Cubic: the segment [i, i + 1) with
/// i = floor(g) in 1..=n-3 and knots i-1..=i+2; quadratic: the nearest knot i in 1..=n-2 and
/// its neighbours.
fn weights_1d(order: u8, g: f64, n: usize) -> (usize, [f64; 4], [f64; 4]) {
    if order == 2 {
        let i = clamp_index((g + 0.5).floor(), 1, n.saturating_sub(2).max(1));
        let t = g - i as f64;
        let (a, b) = (0.5 - t, 0.5 + t);
        (
            i - 1,
            [0.5 * a * a, 0.75 - t * t, 0.5 * b * b, 0.0],
            [-a, -2.0 * t, b, 0.0],
        )
    } else {
        let i = clamp_index(g.floor(), 1, n.saturating_sub(3).max(1));
        let t = g - i as f64;
        let s = 1.0 - t;
        let (t2, t3) = (t * t, t * t * t);
        (
            i - 1,
            [
                s * s * s / 6.0,
                (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
                (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0,
                t3 / 6.0,
            ],
            [
                -0.5 * s * s,
                1.5 * t2 - 2.0 * t,
                -1.5 * t2 + t + 0.5,
                0.5 * t2,
            ],
        )
    }
}

/// A splined model with its parameters unpacked (not range-checked: `Camera::validate` does
/// that).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Coeffs<'a> {
    f: Vector2<f64>,
    c: Vector2<f64>,
    grid: Grid,
    /// sx, sy per knot, row by row.
    values: &'a [f64],
}

#[inline]
pub(crate) fn coeffs<'a>(model: &LensModel, params: &'a [f64]) -> Result<Coeffs<'a>> {
    let grid = Grid::of(model).ok_or_else(|| CameraError::UnknownModel {
        name: model.name(),
        known: model
            .check_config()
            .err()
            .unwrap_or_else(|| "a splined-stereographic model".to_string()),
    })?;
    match params {
        [fx, fy, cx, cy, values @ ..] if values.len() == 2 * grid.nx * grid.ny => Ok(Coeffs {
            f: Vector2::new(*fx, *fy),
            c: Vector2::new(*cx, *cy),
            grid,
            values,
        }),
        _ => Err(CameraError::WrongParameterCount {
            model: model.name(),
            expected: model.num_params(),
            got: params.len(),
        }),
    }
}

impl Coeffs<'_> {
    /// The correction d(u) and d d / d u at the patch `p`.
    fn delta(&self, p: &Patch) -> (Vector2<f64>, Matrix2<f64>) {
        let mut d = Vector2::zeros();
        let mut jac = Matrix2::zeros();
        for b in 0..p.len {
            for a in 0..p.len {
                let k = self.grid.param_index(p.i0 + a, p.j0 + b) - 4;
                let s = Vector2::new(self.values[k], self.values[k + 1]);
                d += s * (p.wx[a] * p.wy[b]);
                jac += s * nalgebra::RowVector2::new(p.dwx[a] * p.wy[b], p.wx[a] * p.dwy[b]);
            }
        }
        (d, jac)
    }

    /// u + d(u) and its Jacobian I + d d / d u, with the patch used.
    fn corrected(&self, u: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>, Patch) {
        let patch = self.grid.patch(u);
        let (d, jac) = self.delta(&patch);
        (u + d, Matrix2::identity() + jac, patch)
    }
}

/// The stereographic plane point u of `p` and d u / d p.
fn stereographic(p: &Vector3<f64>) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    let n = p.norm();
    if !(n > 0.0) {
        return Err(CameraError::centre_has_no_direction());
    }
    let r2 = p.x * p.x + p.y * p.y;
    // |p| + z without cancellation behind the camera
    let s = if p.z >= 0.0 { n + p.z } else { r2 / (n - p.z) };
    if !(s > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "splined stereographic: ({}, {}, {}) looks straight back, where the \
                 stereographic plane ends",
                p.x, p.y, p.z
            ),
        });
    }
    let u = Vector2::new(p.x, p.y) * (2.0 / s);
    let ds = p.transpose() / n + nalgebra::RowVector3::new(0.0, 0.0, 1.0);
    let du = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0) * (2.0 / s) - u * ds / s;
    Ok((u, du))
}

fn check_unfolded(jac: &Matrix2<f64>, u: &Vector2<f64>) -> Result<()> {
    let det = jac.determinant();
    if !(det > 0.0) {
        return Err(CameraError::OutsideValidRegion {
            what: format!(
                "splined stereographic: the correction folds over at u = ({}, {}): \
                 det(I + d delta / d u) = {det} <= 0",
                u.x, u.y
            ),
        });
    }
    Ok(())
}

/// A projection before its parameter Jacobian is laid out.
struct Parts {
    px: Vector2<f64>,
    d_point: Matrix2x3<f64>,
    patch: Patch,
    /// u + d(u), the corrected plane point.
    q: Vector2<f64>,
}

/// Pixel, d px / d p, the patch and u + d of a camera-frame point.
fn project_parts(c: &Coeffs, p: &Vector3<f64>) -> Result<Parts> {
    let (u, du_dp) = stereographic(p)?;
    let (q, jac, patch) = c.corrected(&u);
    check_unfolded(&jac, &u)?;
    Ok(Parts {
        px: c.f.component_mul(&q) + c.c,
        d_point: Matrix2::from_diagonal(&c.f) * jac * du_dp,
        patch,
        q,
    })
}

/// d px / d (fx, fy, cx, cy) at corrected plane point `q`.
fn d_core(q: &Vector2<f64>) -> Matrix2x4<f64> {
    Matrix2x4::new(q.x, 0.0, 1.0, 0.0, 0.0, q.y, 0.0, 1.0)
}

/// Pixel and d px / d p of a camera-frame point; `d_params` (zeroed, 2 x num_params) receives
/// d px / d params, of which only the core and the (order + 1)^2 knots of the patch are
/// non-zero (and only those are written).
#[inline]
pub(crate) fn project(
    c: &Coeffs,
    p: &Vector3<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    let Parts {
        px,
        d_point,
        patch,
        q,
    } = project_parts(c, p)?;
    if let Some(j) = d_params {
        j.columns_mut(0, 4).copy_from(&d_core(&q));
        for (i, jj, w) in patch.knots() {
            let k = c.grid.param_index(i, jj);
            j[(0, k)] = c.f.x * w;
            j[(1, k + 1)] = c.f.y * w;
        }
    }
    Ok((px, d_point))
}

/// Unit ray for a pixel and the Newton iterations used; the caller verifies it by
/// reprojection.
pub(crate) fn unproject(c: &Coeffs, px: &Vector2<f64>) -> Result<(Vector3<f64>, usize)> {
    let m = (px - c.c).component_div(&c.f);
    if !m.iter().all(|v| v.is_finite()) {
        return Err(CameraError::NonFiniteInput {
            what: format!("pixel ({}, {}) gives ({}, {})", px.x, px.y, m.x, m.y),
        });
    }
    let corrected = |u: &Vector2<f64>| {
        let (q, jac, _) = c.corrected(u);
        (q, jac)
    };
    let (mut u, mut jac, mut iterations) = invert_2d(&m, corrected);
    if !(jac.determinant() > 0.0 && (corrected(&u).0 - m).norm() <= 1e-12 * (1.0 + m.norm())) {
        // The uncorrected start lies beyond a fold (a correction that is large where the edge
        // patch is extrapolated): continue from the centre along the segment to m instead,
        // each solve starting from the last, which stays on the unfolded sheet.
        u = Vector2::zeros();
        for k in 1..=UNPROJECT_CONTINUATION_STEPS {
            let target = m * (f64::from(k) / f64::from(UNPROJECT_CONTINUATION_STEPS));
            let (next, next_jac, used) = invert_2d_from(&u, &target, corrected);
            (u, jac) = (next, next_jac);
            iterations += used;
        }
    }
    check_unfolded(&jac, &u)?;
    let h = 0.25 * u.norm_squared();
    let ray = Vector3::new(u.x, u.y, 1.0 - h) / (1.0 + h);
    Ok((ray.normalize(), iterations))
}

/// A projection by a splined model with its parameter Jacobian in sparse form, for an
/// adjustment that keeps the Jacobian sparse: d px / d params is zero except for the core and
/// the knots of [`SplinedProjection::knots`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplinedProjection {
    /// Pixel (u, v), (0, 0) = centre of the top-left pixel.
    pub px: Vector2<f64>,
    /// d (u, v) / d (x, y, z) of the camera-frame point, 2 x 3.
    pub d_px_d_point: Matrix2x3<f64>,
    /// d (u, v) / d (fx, fy, cx, cy), 2 x 4 (parameters 0..4).
    pub d_px_d_core: Matrix2x4<f64>,
    /// Number of entries of `knots` in use: (order + 1)^2.
    pub num_knots: usize,
    /// (parameter index of `sx`, weight w) of each knot of the patch: d u / d sx = fx w and
    /// d v / d sy = fy w at index + 1; the cross terms are zero.
    pub knots: [(usize, f64); MAX_SUPPORT * MAX_SUPPORT],
}

impl SplinedProjection {
    /// The knots in use (see the field).
    pub fn knots(&self) -> &[(usize, f64)] {
        &self.knots[..self.num_knots]
    }
}

pub(crate) fn project_sparse(c: &Coeffs, p: &Vector3<f64>) -> Result<SplinedProjection> {
    let Parts {
        px,
        d_point: d_px_d_point,
        patch,
        q,
    } = project_parts(c, p)?;
    let mut knots = [(0, 0.0); MAX_SUPPORT * MAX_SUPPORT];
    let mut num_knots = 0;
    for ((i, j, w), slot) in patch.knots().zip(knots.iter_mut()) {
        *slot = (c.grid.param_index(i, j), w);
        num_knots += 1;
    }
    Ok(SplinedProjection {
        px,
        d_px_d_point,
        d_px_d_core: d_core(&q),
        num_knots,
        knots,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{jitter, splined, splined_cameras};
    use crate::{Camera, ImageSize};

    fn grid(order: u8, nx: u16, ny: u16, fov_x_deg: u16) -> Grid {
        Grid::of(&LensModel::SplinedStereographic {
            order,
            nx,
            ny,
            fov_x_deg,
        })
        .unwrap()
    }

    /// mrcal's documentation of `knots_for_splined_models` prints these knots for
    /// order=2_Nx=4_Ny=3_fov_x_deg=200.
    #[test]
    fn knots_match_mrcal_documentation() {
        let (x, y) = grid(2, 4, 3, 200).knot_positions();
        let want_x = [-3.57526078, -1.19175359, 1.19175359, 3.57526078];
        let want_y = [-2.38350719, 0.0, 2.38350719];
        for (got, want) in x.iter().zip(want_x).chain(y.iter().zip(want_y)) {
            assert!((got - want).abs() < 1e-8, "{got} vs {want}");
        }
        // the in-bounds region ends at the stereographic image of fov_x / 2
        let g = grid(3, 16, 12, 150);
        let u_edge = 2.0 * (75.0f64.to_radians() / 2.0).tan();
        assert!((g.edges().0 - u_edge).abs() < 1e-12);
    }

    /// The weights are a partition of unity and reproduce linear functions (the B-spline of
    /// control values a + b i is a + b g), the properties that make the core identifiable
    /// only through the affine part of the correction.
    #[test]
    fn weights_partition_unity_and_reproduce_lines() {
        for order in [2u8, 3] {
            for k in 0..200 {
                let g = 0.8 + 10.4 * f64::from(k) / 199.0;
                let (i0, w, dw) = weights_1d(order, g, 13);
                let sum: f64 = w.iter().sum();
                let line: f64 = w.iter().enumerate().map(|(a, w)| (i0 + a) as f64 * w).sum();
                let slope: f64 = dw
                    .iter()
                    .enumerate()
                    .map(|(a, d)| (i0 + a) as f64 * d)
                    .sum();
                assert!((sum - 1.0).abs() < 1e-14, "order {order} g {g}: {sum}");
                assert!((line - g).abs() < 1e-12, "order {order} g {g}: {line}");
                assert!((slope - 1.0).abs() < 1e-12 && dw.iter().sum::<f64>().abs() < 1e-14);
            }
        }
    }

    /// Value and slope are continuous where the patch changes (C1 for both orders).
    #[test]
    fn patches_join_continuously() {
        for (order, joins) in [(2u8, [1.5, 2.5, 3.5]), (3, [2.0, 3.0, 4.0])] {
            let values: Vec<f64> = (0..7).map(|i| f64::from(i * i % 5) - 1.3).collect();
            let eval = |g: f64| {
                let (i0, w, dw) = weights_1d(order, g, 7);
                let v: f64 = (0..4)
                    .map(|a| w[a] * values.get(i0 + a).unwrap_or(&0.0))
                    .sum();
                let d: f64 = (0..4)
                    .map(|a| dw[a] * values.get(i0 + a).unwrap_or(&0.0))
                    .sum();
                (v, d)
            };
            for g in joins {
                let (l, r) = (eval(g - 1e-12), eval(g + 1e-12));
                assert!(
                    (l.0 - r.0).abs() < 1e-10 && (l.1 - r.1).abs() < 1e-10,
                    "{g}"
                );
            }
        }
    }

    /// The sparse form holds exactly the non-zero columns of the dense Jacobian, with the same
    /// pixel and point Jacobian (bit for bit: same code).
    #[test]
    fn sparse_jacobian_equals_dense() {
        for cam in splined_cameras() {
            let projector = cam.projector().unwrap();
            let mut buf = Vec::new();
            for k in 0..200 {
                let px = Vector2::new(
                    (0.5 + 0.5 * jitter(3 * k)) * f64::from(cam.image_size.width),
                    (0.5 + 0.5 * jitter(3 * k + 1)) * f64::from(cam.image_size.height),
                );
                let p = cam.unproject(&px).unwrap() * (2.0 + jitter(3 * k + 2));
                let (dense_px, d_point) = cam.project_with_jacobians_into(&p, &mut buf).unwrap();
                let sparse = projector.project_splined_sparse(&p).unwrap();
                assert_eq!((sparse.px, sparse.d_px_d_point), (dense_px, d_point));
                let mut rebuilt = vec![0.0; buf.len()];
                for col in 0..4 {
                    rebuilt[2 * col] = sparse.d_px_d_core[(0, col)];
                    rebuilt[2 * col + 1] = sparse.d_px_d_core[(1, col)];
                }
                let order = Grid::of(&cam.model).unwrap().support();
                assert_eq!(sparse.knots().len(), order * order);
                for &(i, w) in sparse.knots() {
                    rebuilt[2 * i] = cam.params[0] * w;
                    rebuilt[2 * (i + 1) + 1] = cam.params[1] * w;
                }
                assert_eq!(rebuilt, buf, "{}", cam.model);
            }
        }
        let pinhole = Camera::new(
            LensModel::PinholeSquare,
            vec![100.0, 50.0, 50.0],
            ImageSize {
                width: 100,
                height: 100,
            },
        )
        .unwrap();
        let err = pinhole
            .projector()
            .unwrap()
            .project_splined_sparse(&Vector3::z());
        assert!(matches!(err, Err(CameraError::UnknownModel { .. })));
    }

    /// A 250-degree lens (square image, its edge midpoints ~125 degrees off-axis, its corners
    /// ~136): every pixel unprojects and projects back to rounding (Newton from the
    /// stereographic inverse stops at the floor, ~1e-12 px; asserted 1e-9 px, the generic
    /// harness's bound), and the rays behind the camera are really behind it.
    #[test]
    fn unprojection_round_trips_beyond_180_degrees() {
        let size = ImageSize {
            width: 1000,
            height: 1000,
        };
        // u at 125 degrees is 2 tan(62.5 deg) = 3.84, at the edge 500 px from the centre
        let cam = splined((3, 20, 20, 250), 500.0 / 3.84, size, |x, y, k| {
            (
                0.004 * x * (x * x + y * y) + 2e-3 * jitter(2 * k),
                0.004 * y * (x * x + y * y) + 2e-3 * jitter(2 * k + 1),
            )
        });
        let (mut worst, mut behind, mut widest): (f64, usize, f64) = (0.0, 0, 0.0);
        for row in 0..=50 {
            for col in 0..=50 {
                let px = Vector2::new(
                    -0.5 + 1000.0 * f64::from(col) / 50.0,
                    -0.5 + 1000.0 * f64::from(row) / 50.0,
                );
                let ray = cam.unproject(&px).unwrap();
                worst = worst.max((cam.project(&ray).unwrap() - px).norm());
                behind += usize::from(ray.z < 0.0);
                widest = widest.max(ray.z.acos().to_degrees());
            }
        }
        println!("250-degree splined: worst round trip {worst:.2e} px, widest {widest:.1} deg");
        assert!(worst < 1e-9, "{worst}");
        assert!(widest > 125.0 && behind > 500, "{widest} {behind}");
        // straight back and the centre have no pixel
        for p in [Vector3::new(0.0, 0.0, -1.0), Vector3::zeros()] {
            assert!(matches!(
                cam.project(&p),
                Err(CameraError::OutsideValidRegion { .. })
            ));
        }
    }

    /// A correction that folds (d delta_x / d u_x < -1) is outside the valid region, both
    /// ways.
    #[test]
    fn folding_correction_is_refused() {
        let size = ImageSize {
            width: 1000,
            height: 800,
        };
        // delta_x ~ -0.6 u_x^3: 1 + d delta_x / d u_x ~ 1 - 1.8 u_x^2, negative beyond
        // u_x = 0.75; (1.2, 0, 1) is at u_x = 2 tan(25.1 deg) = 0.94
        let cam = splined((3, 10, 8, 120), 400.0, size, |x, _, _| {
            (-0.6 * x * x * x, 0.0)
        });
        let far = Vector3::new(1.2, 0.0, 1.0);
        assert!(matches!(
            cam.project(&far),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        assert!(cam.project(&Vector3::new(0.2, 0.1, 1.0)).is_ok());
    }
}
