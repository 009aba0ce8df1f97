//! Choosing a splined model's configuration (knot grid and field of view) from the data.
//!
//! Rule ([`propose_configuration`]): map the image border and the observed pixels to the
//! stereographic plane with a first camera (a parametric calibration of the same lens), take
//! fov_x_deg as the smallest whole number of degrees whose knots cover the image's horizontal
//! extent (max |u_x| over the border), and for each nx from `max_knots` down take the
//! spacing it gives, the fewest ny that cover the vertical extent, and count the observations
//! in each in-bounds cell (one knot spacing square; observations beyond are counted in the
//! edge cell). The densest grid is chosen in which at least three quarters of the occupied
//! cells hold `min_per_cell` observations or more (with 2 spline values per knot, roughly
//! one knot per cell, `min_per_cell` = 8 is 8-fold redundancy); the sparsest grid when none
//! does.

use nalgebra::Vector2;

use super::Grid;
use crate::error::{CameraError, Result};
use crate::model::{LensModel, SPLINED_MAX_KNOTS};
use crate::Camera;

/// Settings of [`propose_configuration`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KnotRule {
    /// B-spline order, 2 or 3 (mrcal recommends 3).
    pub order: u8,
    /// Observations at least three quarters of the occupied cells must hold.
    pub min_per_cell: usize,
    /// Most knots across (mrcal's dense example has 30).
    pub max_knots: u16,
}

impl Default for KnotRule {
    fn default() -> Self {
        KnotRule {
            order: 3,
            min_per_cell: 8,
            max_knots: 30,
        }
    }
}

/// The configuration [`propose_configuration`] chose and the counts behind it.
#[derive(Clone, Debug, PartialEq)]
pub struct KnotProposal {
    /// The splined model (order, nx, ny, fov_x_deg).
    pub model: LensModel,
    /// Knot spacing in the stereographic plane.
    pub spacing: f64,
    /// In-bounds cells holding at least one observation.
    pub occupied_cells: usize,
    /// Observations in the cell at the lower quartile of the occupied cells (the number the
    /// rule compares with `min_per_cell`).
    pub lower_quartile_per_cell: usize,
    /// Whether the rule was met (false: the sparsest grid, which still falls short).
    pub rule_met: bool,
    /// Observations that mapped to the stereographic plane.
    pub observations: usize,
}

fn border_pixels(camera: &Camera) -> Vec<Vector2<f64>> {
    let (w, h) = (
        f64::from(camera.image_size.width) - 1.0,
        f64::from(camera.image_size.height) - 1.0,
    );
    (0..=64)
        .flat_map(|k| {
            let t = f64::from(k) / 64.0;
            [
                Vector2::new(t * w, 0.0),
                Vector2::new(t * w, h),
                Vector2::new(0.0, t * h),
                Vector2::new(w, t * h),
            ]
        })
        .collect()
}

/// The stereographic plane points of `pixels` under `camera` (those that unproject).
fn plane_points(camera: &Camera, pixels: &[Vector2<f64>]) -> Result<Vec<Vector2<f64>>> {
    let projector = camera.projector()?;
    Ok(pixels
        .iter()
        .filter_map(|px| {
            let ray = projector.unproject(px).ok()?;
            super::stereographic(&ray).ok().map(|(u, _)| u)
        })
        .collect())
}

/// Observations per in-bounds cell of `grid` (counts of the occupied cells).
fn cell_counts(grid: &Grid, points: &[Vector2<f64>]) -> Vec<usize> {
    let (x_edge, y_edge) = grid.edges();
    let cells = |edge: f64| ((2.0 * edge / grid.spacing).round() as usize).max(1);
    let (cx, cy) = (cells(x_edge), cells(y_edge));
    let index = |v: f64, edge: f64, n: usize| {
        let c = ((v + edge) / grid.spacing).floor();
        if c >= 0.0 {
            (c as usize).min(n - 1)
        } else {
            0
        }
    };
    let mut counts = vec![0usize; cx * cy];
    for p in points {
        counts[index(p.y, y_edge, cy) * cx + index(p.x, x_edge, cx)] += 1;
    }
    counts.retain(|&c| c > 0);
    counts
}

/// The grid of order `order`, `nx` knots over `fov_x_deg`, with the fewest rows whose
/// in-bounds region reaches `y_reach`; `None` when that takes more than the largest grid.
fn grid_for(order: u8, nx: u16, fov_x_deg: u16, y_reach: f64) -> Option<(LensModel, Grid)> {
    let probe = LensModel::SplinedStereographic {
        order,
        nx,
        ny: nx,
        fov_x_deg,
    };
    let spacing = Grid::of(&probe)?.spacing;
    let margin = f64::from(order) - 1.0;
    let rows = (2.0 * y_reach / spacing).ceil() + 1.0 + margin;
    let min = f64::from(order) + 1.0;
    let ny = rows.max(min);
    if !(ny <= f64::from(SPLINED_MAX_KNOTS)) {
        return None;
    }
    let model = LensModel::SplinedStereographic {
        order,
        nx,
        ny: ny as u16,
        fov_x_deg,
    };
    Some((model, Grid::of(&model)?))
}

/// Proposes a splined configuration for the lens that `camera` (a first calibration of it,
/// whose image size is the image's) describes, from the `observed` pixels (module header).
///
/// Errors: the camera's errors, an invalid `rule` (order not 2 or 3, `max_knots` below the
/// order's minimum or above [`SPLINED_MAX_KNOTS`]), or an image border that does not map to
/// the stereographic plane (an image seeing 360 degrees).
pub fn propose_configuration(
    camera: &Camera,
    observed: &[Vector2<f64>],
    rule: &KnotRule,
) -> Result<KnotProposal> {
    let min_knots = u16::from(rule.order) + 1;
    let config_error = |known: String| CameraError::UnknownModel {
        name: format!(
            "splined order {} up to {} knots",
            rule.order, rule.max_knots
        ),
        known,
    };
    if !matches!(rule.order, 2 | 3) || !(min_knots..=SPLINED_MAX_KNOTS).contains(&rule.max_knots) {
        return Err(config_error(format!(
            "order 2 or 3 and max_knots in {min_knots}..={SPLINED_MAX_KNOTS}"
        )));
    }
    let border = plane_points(camera, &border_pixels(camera))?;
    let reach = |f: fn(&Vector2<f64>) -> f64| border.iter().map(f).fold(0.0, f64::max);
    let (x_reach, y_reach) = (reach(|p| p.x.abs()), reach(|p| p.y.abs()));
    let fov = (4.0 * (0.5 * x_reach).atan()).to_degrees().ceil();
    if border.is_empty() || !(1.0..=359.0).contains(&fov) {
        return Err(config_error(format!(
            "an image border that maps to the stereographic plane within 359 degrees (this one \
             needs {fov} degrees across)"
        )));
    }
    let points = plane_points(camera, observed)?;
    let mut sparsest = None;
    for nx in (min_knots..=rule.max_knots).rev() {
        let Some((model, grid)) = grid_for(rule.order, nx, fov as u16, y_reach) else {
            continue;
        };
        let mut counts = cell_counts(&grid, &points);
        counts.sort_unstable();
        let quartile = counts.get(counts.len() / 4).copied().unwrap_or(0);
        let proposal = KnotProposal {
            model,
            spacing: grid.spacing,
            occupied_cells: counts.len(),
            lower_quartile_per_cell: quartile,
            rule_met: quartile >= rule.min_per_cell,
            observations: points.len(),
        };
        if proposal.rule_met {
            return Ok(proposal);
        }
        sparsest = Some(proposal);
    }
    sparsest.ok_or_else(|| {
        config_error(format!(
            "a grid of at most {SPLINED_MAX_KNOTS} rows covering the image's height"
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{jitter, representative_cameras};
    use crate::ImageSize;

    fn observations(size: ImageSize, n: usize) -> Vec<Vector2<f64>> {
        let (w, h) = (f64::from(size.width), f64::from(size.height));
        (0..n)
            .map(|k| {
                Vector2::new(
                    (0.5 + 0.5 * jitter(2 * k)) * (w - 1.0),
                    (0.5 + 0.5 * jitter(2 * k + 1)) * (h - 1.0),
                )
            })
            .collect()
    }

    fn named(name: &str) -> Camera {
        representative_cameras()
            .into_iter()
            .find(|c| c.model.name() == name)
            .unwrap()
    }

    /// The fisheye (corners ~106 degrees, its horizontal edges ~97) gets a field of view
    /// covering its width, knots covering its height, and a denser grid for more data.
    #[test]
    fn proposal_covers_the_image_and_follows_the_data() {
        let cam = named("kannala-brandt");
        let rule = KnotRule::default();
        let few = propose_configuration(&cam, &observations(cam.image_size, 500), &rule).unwrap();
        let many =
            propose_configuration(&cam, &observations(cam.image_size, 20000), &rule).unwrap();
        println!("{few:?}\n{many:?}");
        for p in [&few, &many] {
            let LensModel::SplinedStereographic { fov_x_deg, .. } = p.model else {
                panic!("{:?}", p.model)
            };
            // the corners reach furthest horizontally: 4 atan(max |u_x| / 2) rounds up to 194
            assert_eq!(fov_x_deg, 194);
            assert!(p.rule_met && p.lower_quartile_per_cell >= rule.min_per_cell);
            // the knots cover the border: every border pixel is inside the in-bounds region
            let grid = Grid::of(&p.model).unwrap();
            let (xe, ye) = grid.edges();
            for q in plane_points(&cam, &border_pixels(&cam)).unwrap() {
                assert!(q.x.abs() <= xe + 1e-12 && q.y.abs() <= ye + 1e-12, "{q:?}");
            }
        }
        // the densest grid that meets the rule: one more knot across does not
        let border = plane_points(&cam, &border_pixels(&cam)).unwrap();
        let y_reach = border.iter().map(|p| p.y.abs()).fold(0.0, f64::max);
        // (the 20000 observations would fill a denser grid than max_knots: capped there)
        assert_eq!(grid_nx(&many), rule.max_knots);
        let medium =
            propose_configuration(&cam, &observations(cam.image_size, 3000), &rule).unwrap();
        assert!(grid_nx(&medium) > grid_nx(&few) && grid_nx(&medium) < rule.max_knots);
        for p in [&few, &medium] {
            let (_, denser) = grid_for(3, grid_nx(p) + 1, 194, y_reach).unwrap();
            let points = plane_points(&cam, &observations(cam.image_size, p.observations)).unwrap();
            let mut counts = cell_counts(&denser, &points);
            counts.sort_unstable();
            assert!(counts[counts.len() / 4] < rule.min_per_cell, "{p:?}");
            // and the chosen one's count is what the proposal says
            let mut counts = cell_counts(&Grid::of(&p.model).unwrap(), &points);
            counts.sort_unstable();
            assert_eq!(counts[counts.len() / 4], p.lower_quartile_per_cell);
            assert_eq!(counts.iter().sum::<usize>(), p.observations);
        }
        assert!(
            grid_nx(&many) > grid_nx(&few),
            "{:?} {:?}",
            many.model,
            few.model
        );
        // too little data for any grid: the sparsest, flagged
        let none = propose_configuration(&cam, &observations(cam.image_size, 5), &rule).unwrap();
        assert!(!none.rule_met && grid_nx(&none) == 4);
        let bad = KnotRule { order: 4, ..rule };
        assert!(propose_configuration(&cam, &[], &bad).is_err());
    }

    fn grid_nx(p: &KnotProposal) -> u16 {
        match p.model {
            LensModel::SplinedStereographic { nx, .. } => nx,
            _ => 0,
        }
    }
}
