//! Symmetric circle grids: dark circles on a light board, `cols x rows` centres.
//!
//! 1. **Blobs.** The image is thresholded at three global levels (30, 50 and 70 % of the way
//!    from its 2nd to its 98th grey-level percentile) and once adaptively (darker than the local
//!    mean by half [`CircleGridOptions::min_contrast`]); the dark 4-connected components that do
//!    not touch the border are kept if their area is in range and their second moments describe
//!    an ellipse they fill (`area / (pi a b)` in 0.8..1.25, axis ratio below 5). Blobs of the
//!    different thresholds closer than their minor semi-axis are one blob.
//! 2. **Grid.** Grown from seeds like the chessboard's (see `grid.rs`); neighbours must have
//!    similar areas (ratio 0.4..2.5). Exactly one complete `cols x rows` window, and no larger
//!    complete grid, must result.
//! 3. **Labelling.** Handedness of a board seen from its front (board x cross y away from the
//!    camera). A symmetric grid has no mark telling its ends apart, so of the remaining
//!    labellings (2, or 4 for a square grid) the one with centre 0 nearest the image's top-left
//!    pixel wins: ids follow the view, not the board, and a 180-degree roll relabels them.
//! 4. **Centres.** The centroid of "darkness" `max(0, L - I)` over the blob's ellipse scaled by
//!    up to 1.5 (less where neighbours are close), with L the light level there (its 90th
//!    percentile), iterated twice. Blur and anti-aliasing preserve that centroid.
//!
//! **Perspective bias.** The centroid is the centre of the imaged *ellipse*, which is not the
//! image of the circle's centre. Along the tilt, the half of the circle nearer the camera is
//! magnified more than the farther half, so the ellipse's centre lies towards the nearer part,
//! off the projected centre by an amount second order in R/Z (R the circle radius, Z its depth):
//! roughly `f (R/Z)^2 sin(tilt) cos(tilt) * (lateral offset / Z)`-type terms plus one in the
//! tilt alone, zero for a fronto-parallel board. Lens distortion adds a similar second-order
//! term. With R/Z ~ 1/75, f = 520 px and up to 45 degrees of tilt it is a few hundredths of a
//! pixel (the tests measure it); it reaches tenths of a pixel for large circles seen obliquely.
//! Calibration that needs better should model the circle (project its outline) rather than its
//! centre; the detections here are ellipse centres.
//!
//! Pixel coordinates follow collinear's convention: (0, 0) is the centre of the top-left pixel.

use image::GrayImage;
use nalgebra::Vector2;

use crate::blobs::{
    box_mean, grey_histogram, histogram_percentile, label_regions, weighted_centroid, Blob,
};
use crate::chessboard::check_pattern;
use crate::grid::{
    front_facing_labellings, search_seeded_grids, Grid, PointIndex, Prediction, SeedSearch,
};
use crate::raster::Raster;
use crate::{DetectError, Result};

/// How [`detect_circle_grid`] searches.
#[derive(Clone, Debug, PartialEq)]
pub struct CircleGridOptions {
    /// The smallest circle/background grey-level difference (0..255).
    pub min_contrast: f64,
    /// Blob area limits in pixels (the area below the threshold).
    pub min_area_px: f64,
    pub max_area_px: f64,
    /// How many seeds to try before giving up.
    pub max_seeds: usize,
}

impl Default for CircleGridOptions {
    fn default() -> Self {
        CircleGridOptions {
            min_contrast: 20.0,
            min_area_px: 8.0,
            max_area_px: 1.0e6,
            max_seeds: 200,
        }
    }
}

/// A complete symmetric circle grid found in an image.
#[derive(Clone, Debug, PartialEq)]
pub struct CircleGridDetection {
    pub cols: u32,
    pub rows: u32,
    /// Centres of the imaged ellipses in board-id order (`id = row * cols + col`), pixels,
    /// (0, 0) at the centre of the top-left pixel. See the module docs on perspective bias.
    pub centres: Vec<Vector2<f64>>,
    /// Equivalent radius sqrt(area / pi) of each blob, pixels, same order.
    pub radii_px: Vec<f64>,
}

impl CircleGridDetection {
    /// The centres as observations of image `name` taken by camera `camera`.
    pub fn to_observations(
        &self,
        name: &str,
        camera: usize,
        sigma_px: Option<f64>,
    ) -> collinear_io::ImageObservations {
        crate::observations::image_observations(name, camera, &self.centres, sigma_px)
    }
}

/// Finds a symmetric `cols x rows` grid of dark circles on a light background (see the module
/// docs). `Ok(None)`: no complete grid was found. Errors only for bad input.
pub fn detect_circle_grid(
    image: &GrayImage,
    cols: u32,
    rows: u32,
    options: &CircleGridOptions,
) -> Result<Option<CircleGridDetection>> {
    check_pattern(image, cols, rows, "circle grid")?;
    check_options(options)?;
    let raster = Raster::from_gray(image);
    let blobs = find_blobs(&raster, options);
    let (cols, rows) = (cols as usize, rows as usize);
    let max_span = cols.max(rows) as i32 + 2;
    let mut judge = |grid: &Grid, points: &[Vector2<f64>]| {
        let mut windows = grid.complete_windows(cols, rows);
        let larger = !grid.complete_windows(cols + 1, rows).is_empty()
            || !grid.complete_windows(cols, rows + 1).is_empty();
        if windows.len() != 1 || larger {
            return None;
        }
        let (gc, gr, cells) = windows.pop()?;
        // Label grid positions (indices into `cells`), then map them back to blobs.
        let positions: Vec<Vector2<f64>> = cells
            .iter()
            .filter_map(|&k| points.get(k).copied())
            .collect();
        let labellings = front_facing_labellings(&positions, gc, gr, cols, rows);
        let best = labellings.into_iter().min_by(|a, b| {
            let da = a.first().map_or(f64::INFINITY, |p| p.norm());
            let db = b.first().map_or(f64::INFINITY, |p| p.norm());
            da.total_cmp(&db)
        })?;
        let ordered: Vec<usize> = best
            .iter()
            .map(|p| cells.iter().copied().find(|&k| points.get(k) == Some(p)))
            .collect::<Option<_>>()?;
        Some(ordered)
    };
    let Some(ordered) = search_grids(&blobs, cols * rows, max_span, options, &mut judge) else {
        return Ok(None);
    };
    Ok(
        refine_all(&raster, &blobs, &ordered).map(|(centres, radii_px)| CircleGridDetection {
            cols: cols as u32,
            rows: rows as u32,
            centres,
            radii_px,
        }),
    )
}

/// Finds an *asymmetric* grid of dark circles (OpenCV's `CALIB_CB_ASYMMETRIC_GRID` layout):
/// `rows` rows of `cols` circles, odd rows shifted by half the in-row spacing. Ids are
/// `row * cols + col` with board position `((2 col + row % 2) d, row d)`, `d` half the in-row
/// spacing (OpenCV's object points `((2j + i % 2) s, i s)`); board x along the rows.
///
/// Nearest neighbours are diagonal, so the grid grows on the (diagonal) lattice of the pattern and
/// is accepted if its cells are exactly the pattern's under a lattice map with the handedness of
/// a front view. With `rows` odd that leaves one labelling; with `rows` even the 180-degree
/// turn fits too, and centre 0 nearest the image's top-left wins. Centres as for
/// [`detect_circle_grid`] (with the same perspective bias).
pub fn detect_asymmetric_circle_grid(
    image: &GrayImage,
    cols: u32,
    rows: u32,
    options: &CircleGridOptions,
) -> Result<Option<CircleGridDetection>> {
    check_pattern(image, cols, rows, "circle grid")?;
    check_options(options)?;
    let raster = Raster::from_gray(image);
    let blobs = find_blobs(&raster, options);
    let (cols, rows) = (cols as usize, rows as usize);
    let max_span = (2 * cols + rows + 2) as i32;
    let mut judge = |grid: &Grid, points: &[Vector2<f64>]| {
        if grid.cells.len() != cols * rows {
            return None;
        }
        // Mean image steps along the two lattice axes.
        let (mut ea, mut eb) = (Vector2::zeros(), Vector2::zeros());
        for (&(i, j), &k) in &grid.cells {
            let p = points.get(k)?;
            if let Some(q) = grid.cells.get(&(i + 1, j)).and_then(|&m| points.get(m)) {
                ea += q - p;
            }
            if let Some(q) = grid.cells.get(&(i, j + 1)).and_then(|&m| points.get(m)) {
                eb += q - p;
            }
        }
        let image_det = ea.x * eb.y - ea.y * eb.x;
        let mut labellings: Vec<Vec<usize>> = Vec::new();
        // The grid's two axes are lattice vectors of the pattern, in board units of d: the
        // diagonal neighbours (+-1, +-1) or, if a seed took one, the in-row (+-2, 0) or in-column
        // (0, +-2) ones; any pair spanning the lattice (|det| = 2) is tried.
        const STEPS: [(i32, i32); 8] = [
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
            (2, 0),
            (-2, 0),
            (0, 2),
            (0, -2),
        ];
        for (ax, ay) in STEPS {
            for (bx, by) in STEPS {
                let board_det = ax * by - ay * bx;
                if board_det.abs() != 2 || image_det * f64::from(board_det) <= 0.0 {
                    continue;
                }
                let xy: Vec<((i32, i32), usize)> = grid
                    .cells
                    .iter()
                    .map(|(&(i, j), &k)| ((ax * i + bx * j, ay * i + by * j), k))
                    .collect();
                let xmin = xy.iter().map(|((x, _), _)| *x).min()?;
                let ymin = xy.iter().map(|((_, y), _)| *y).min()?;
                let mut ordered = vec![usize::MAX; cols * rows];
                let mut ok = true;
                for ((x, y), k) in xy {
                    let (x, y) = ((x - xmin) as usize, (y - ymin) as usize);
                    let shifted = x.wrapping_sub(y % 2);
                    if y >= rows || shifted % 2 != 0 || shifted / 2 >= cols {
                        ok = false;
                        break;
                    }
                    match ordered.get_mut(y * cols + shifted / 2) {
                        Some(slot) if *slot == usize::MAX => *slot = k,
                        _ => {
                            ok = false;
                            break;
                        }
                    }
                }
                if ok && ordered.iter().all(|&k| k != usize::MAX) {
                    labellings.push(ordered);
                }
            }
        }
        labellings.into_iter().min_by(|a, b| {
            let d = |l: &Vec<usize>| {
                l.first()
                    .and_then(|&k| points.get(k))
                    .map_or(f64::INFINITY, |p| p.norm())
            };
            d(a).total_cmp(&d(b))
        })
    };
    let Some(ordered) = search_grids(&blobs, cols * rows, max_span, options, &mut judge) else {
        return Ok(None);
    };
    Ok(
        refine_all(&raster, &blobs, &ordered).map(|(centres, radii_px)| CircleGridDetection {
            cols: cols as u32,
            rows: rows as u32,
            centres,
            radii_px,
        }),
    )
}

fn check_options(options: &CircleGridOptions) -> Result<()> {
    if !(options.min_contrast > 0.0
        && options.min_area_px >= 1.0
        && options.max_area_px > options.min_area_px)
    {
        return Err(DetectError::InvalidInput(format!(
            "circle grid options need min_contrast > 0 and 1 <= min_area_px < max_area_px: {options:?}"
        )));
    }
    Ok(())
}

/// Sub-pixel centres (and equivalent radii) of the blobs `ordered`, each region kept clear of the
/// nearest other blob of the pattern.
fn refine_all(
    raster: &Raster,
    blobs: &[Blob],
    ordered: &[usize],
) -> Option<(Vec<Vector2<f64>>, Vec<f64>)> {
    let pts: Vec<Vector2<f64>> = ordered
        .iter()
        .map(|&k| blobs.get(k).map(|b| b.centre))
        .collect::<Option<_>>()?;
    let index = PointIndex::new(&pts, 16.0);
    let mut centres = Vec::with_capacity(pts.len());
    let mut radii = Vec::with_capacity(pts.len());
    for (&k, p) in ordered.iter().zip(&pts) {
        let blob = *blobs.get(k)?;
        let major = 2.0 * blob.cov.symmetric_eigenvalues().max().max(0.0).sqrt();
        let step = index
            .within(&pts, p, 20.0 * major.max(1.0))
            .into_iter()
            .filter_map(|j| pts.get(j).map(|q| (q - p).norm()))
            .find(|d| *d > 0.0)
            .unwrap_or(f64::INFINITY);
        centres.push(refine_centre(raster, &blob, step)?);
        radii.push((blob.area / std::f64::consts::PI).sqrt());
    }
    Some((centres, radii))
}

fn find_blobs(raster: &Raster, options: &CircleGridOptions) -> Vec<Blob> {
    let (w, h) = (raster.width, raster.height);
    let hist = grey_histogram(raster);
    let lo = histogram_percentile(&hist, 0.02);
    let hi = histogram_percentile(&hist, 0.98);
    let mut all: Vec<Blob> = Vec::new();
    if hi - lo >= options.min_contrast {
        for f in [0.3, 0.5, 0.7] {
            let t = (lo + f * (hi - lo)) as f32;
            let mask: Vec<bool> = raster.data.iter().map(|&v| v < t).collect();
            all.extend(components(&mask, w, h, options));
        }
    }
    // Adaptive: darker than the mean of a (2k+1)^2 box by half the minimum contrast.
    let k = (w.min(h) / 20).max(7);
    let mean = box_mean(raster, k);
    let offset = (0.5 * options.min_contrast) as f32;
    let mask: Vec<bool> = raster
        .data
        .iter()
        .zip(&mean)
        .map(|(&v, &m)| v < m - offset)
        .collect();
    all.extend(components(&mask, w, h, options));
    // Merge blobs of different thresholds: keep the most elliptical of each cluster.
    all.sort_by(|a, b| {
        (a.fill - 1.0)
            .abs()
            .total_cmp(&(b.fill - 1.0).abs())
            .then(a.centre.y.total_cmp(&b.centre.y))
            .then(a.centre.x.total_cmp(&b.centre.x))
    });
    let mut kept: Vec<Blob> = Vec::new();
    for b in all {
        let minor = 2.0 * b.cov.symmetric_eigenvalues().min().max(0.0).sqrt();
        if !kept
            .iter()
            .any(|k| (k.centre - b.centre).norm() < minor.max(1.0))
        {
            kept.push(b);
        }
    }
    kept
}

/// Elliptical 4-connected components of `mask` that do not touch the image border.
fn components(mask: &[bool], w: usize, h: usize, options: &CircleGridOptions) -> Vec<Blob> {
    label_regions(mask, w, h, false, options.min_area_px, options.max_area_px)
        .iter()
        .filter(|r| !r.touches)
        .filter_map(|r| {
            let blob = Blob::from_region(r)?;
            ((0.8..=1.25).contains(&blob.fill) && blob.axis_ratio() <= 5.0).then_some(blob)
        })
        .collect()
}

/// Decides whether a grown grid (cells -> indices into the blob centres) is the pattern.
type GridJudge<'a, T> = dyn FnMut(&Grid, &[Vector2<f64>]) -> Option<T> + 'a;

/// Grows grids of similar blobs from seeds until `judge` accepts one.
fn search_grids<T>(
    blobs: &[Blob],
    min_points: usize,
    max_span: i32,
    options: &CircleGridOptions,
    judge: &mut GridJudge<'_, T>,
) -> Option<T> {
    let points: Vec<Vector2<f64>> = blobs.iter().map(|b| b.centre).collect();
    let n = points.len();
    if n < min_points {
        return None;
    }
    let index = PointIndex::new(&points, 16.0);
    let similar = |a: usize, b: usize| match (blobs.get(a), blobs.get(b)) {
        (Some(x), Some(y)) => (0.4..=2.5).contains(&(x.area / y.area)),
        _ => false,
    };
    let mut seed = |s: usize| {
        let ps = points[s];
        let radius = 2.0 * blobs[s].area.sqrt();
        let near: Vec<usize> = index
            .within(&points, &ps, (30.0 * radius).max(50.0))
            .into_iter()
            .filter(|&k| k != s && similar(s, k))
            .take(8)
            .collect();
        let &a = near.first()?;
        let ea = points[a] - ps;
        let step = ea.norm();
        // The gap between circles must exceed their size: no touching blobs.
        if step < 1.5 * (blobs[s].area / std::f64::consts::PI).sqrt() * 2.0 / 1.5 {
            return None;
        }
        let &b = near.iter().find(|&&b| {
            let eb = points[b] - ps;
            let ratio = eb.norm() / step;
            let cos = ea.dot(&eb) / (step * eb.norm());
            b != a && (0.4..=2.5).contains(&ratio) && cos.abs() < 0.77
        })?;
        Some((a, b))
    };
    let mut accept = |k: usize, pred: &Prediction| pred.neighbours.iter().all(|&m| similar(k, m));
    let limits = SeedSearch {
        max_seeds: options.max_seeds,
        max_span,
        search: 0.3,
    };
    search_seeded_grids(
        &points,
        &index,
        limits,
        &mut seed,
        &mut accept,
        &mut |grid: &Grid| judge(grid, &points),
    )
}

/// Centroid of darkness over the blob's ellipse (see [`weighted_centroid`]).
fn refine_centre(raster: &Raster, blob: &Blob, step: f64) -> Option<Vector2<f64>> {
    weighted_centroid(raster, blob.centre, &blob.cov, step, false)
}
