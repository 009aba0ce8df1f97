//! Assembling detected points (chessboard corners or blob centres) into a regular grid.
//!
//! A seed (a point, one neighbour along each of two grid directions) is grown cell by cell:
//! the position of an empty cell next to the grid is predicted from its filled neighbours
//! (linear extrapolation `2 p1 - p2` along a row or column, or the parallelogram rule
//! `p(i-1, j) + p(i, j-1) - p(i-1, j-1)`), which follows perspective and gentle lens distortion
//! well over one step. The nearest unused point within a fraction of the local step is taken if
//! the caller's test accepts it (corner polarity, edges between corners, blob size...). Growth
//! stops when no cell can be filled or the grid outgrows the pattern.

use std::collections::{BTreeMap, HashMap};

use nalgebra::Vector2;

/// Buckets of point indices for radius queries.
pub(crate) struct PointIndex {
    cell: f64,
    buckets: HashMap<(i64, i64), Vec<usize>>,
}

impl PointIndex {
    pub(crate) fn new(points: &[Vector2<f64>], cell: f64) -> PointIndex {
        let cell = cell.max(1.0);
        let mut buckets: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            buckets
                .entry(((p.x / cell).floor() as i64, (p.y / cell).floor() as i64))
                .or_default()
                .push(i);
        }
        PointIndex { cell, buckets }
    }

    /// Indices of the points within `radius` of `p`, nearest first (ties by index).
    pub(crate) fn within(
        &self,
        points: &[Vector2<f64>],
        p: &Vector2<f64>,
        radius: f64,
    ) -> Vec<usize> {
        if !(radius.is_finite() && p.x.is_finite() && p.y.is_finite()) {
            return Vec::new();
        }
        let reach = (radius / self.cell).ceil() as i64;
        let (bx, by) = (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        );
        let mut found: Vec<(f64, usize)> = Vec::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                if let Some(bucket) = self.buckets.get(&(bx + dx, by + dy)) {
                    for &i in bucket {
                        if let Some(q) = points.get(i) {
                            let d = (q - p).norm();
                            if d <= radius {
                                found.push((d, i));
                            }
                        }
                    }
                }
            }
        }
        found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        found.into_iter().map(|(_, i)| i).collect()
    }
}

/// A partially grown grid: cell (i, j) -> point index.
#[derive(Clone, Debug, Default)]
pub(crate) struct Grid {
    pub(crate) cells: BTreeMap<(i32, i32), usize>,
}

/// Prediction of an empty cell: position and the local step length.
pub(crate) struct Prediction {
    pub(crate) position: Vector2<f64>,
    pub(crate) step: f64,
    /// Filled 4-neighbours of the cell (point indices).
    pub(crate) neighbours: Vec<usize>,
}

impl Grid {
    pub(crate) fn extent(&self) -> Option<(i32, i32, i32, i32)> {
        let mut it = self.cells.keys();
        let &(i0, j0) = it.next()?;
        let (mut imin, mut imax, mut jmin, mut jmax) = (i0, i0, j0, j0);
        for &(i, j) in self.cells.keys() {
            imin = imin.min(i);
            imax = imax.max(i);
            jmin = jmin.min(j);
            jmax = jmax.max(j);
        }
        Some((imin, imax, jmin, jmax))
    }

    fn predict(&self, points: &[Vector2<f64>], i: i32, j: i32) -> Option<Prediction> {
        let get = |a: i32, b: i32| self.cells.get(&(a, b)).and_then(|&k| points.get(k));
        let mut sum = Vector2::zeros();
        let mut n = 0.0;
        let mut step = f64::INFINITY;
        let mut neighbours = Vec::new();
        for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            if let Some(&k) = self.cells.get(&(i - di, j - dj)) {
                neighbours.push(k);
            }
            if let (Some(p1), Some(p2)) = (get(i - di, j - dj), get(i - 2 * di, j - 2 * dj)) {
                sum += 2.0 * p1 - p2;
                n += 1.0;
                step = step.min((p1 - p2).norm());
            }
        }
        for (di, dj) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
            if let (Some(a), Some(b), Some(c)) =
                (get(i - di, j), get(i, j - dj), get(i - di, j - dj))
            {
                sum += a + b - c;
                n += 1.0;
                step = step.min((a - c).norm()).min((b - c).norm());
            }
        }
        if n == 0.0 || !step.is_finite() {
            return None;
        }
        Some(Prediction {
            position: sum / n,
            step,
            neighbours,
        })
    }

    /// Grows the grid from its current cells. `accept(point, prediction)` vets a candidate;
    /// `search` is the search radius as a fraction of the local step. The grid never spans more
    /// than `max_span` cells along either axis. Returns false if it had no cell to start from.
    pub(crate) fn grow(
        &mut self,
        points: &[Vector2<f64>],
        index: &PointIndex,
        used: &mut [bool],
        max_span: i32,
        search: f64,
        accept: &mut dyn FnMut(usize, &Prediction) -> bool,
    ) -> bool {
        loop {
            let Some((imin, imax, jmin, jmax)) = self.extent() else {
                return false;
            };
            let mut frontier: Vec<(i32, i32)> = Vec::new();
            for j in jmin - 1..=jmax + 1 {
                for i in imin - 1..=imax + 1 {
                    let span_i = imax.max(i) - imin.min(i) + 1;
                    let span_j = jmax.max(j) - jmin.min(j) + 1;
                    if self.cells.contains_key(&(i, j)) || span_i > max_span || span_j > max_span {
                        continue;
                    }
                    let touches = [(1, 0), (-1, 0), (0, 1), (0, -1)]
                        .iter()
                        .any(|(di, dj)| self.cells.contains_key(&(i + di, j + dj)));
                    if touches {
                        frontier.push((i, j));
                    }
                }
            }
            let mut added = false;
            for (i, j) in frontier {
                let Some(pred) = self.predict(points, i, j) else {
                    continue;
                };
                for k in index.within(points, &pred.position, search * pred.step) {
                    if used.get(k).copied().unwrap_or(true) {
                        continue;
                    }
                    if accept(k, &pred) {
                        self.cells.insert((i, j), k);
                        if let Some(u) = used.get_mut(k) {
                            *u = true;
                        }
                        added = true;
                        break;
                    }
                }
            }
            if !added {
                return true;
            }
        }
    }

    /// The complete `w x h` or `h x w` windows of the grid: (grid width, grid height, point
    /// indices row-major), in scan order.
    pub(crate) fn complete_windows(&self, w: usize, h: usize) -> Vec<(usize, usize, Vec<usize>)> {
        let mut out = Vec::new();
        let Some((imin, imax, jmin, jmax)) = self.extent() else {
            return out;
        };
        let mut shapes = vec![(w, h)];
        if w != h {
            shapes.push((h, w));
        }
        for (ww, hh) in shapes {
            for j0 in jmin..=jmax - hh as i32 + 1 {
                'window: for i0 in imin..=imax - ww as i32 + 1 {
                    let mut cells = Vec::with_capacity(ww * hh);
                    for j in j0..j0 + hh as i32 {
                        for i in i0..i0 + ww as i32 {
                            match self.cells.get(&(i, j)) {
                                Some(&k) => cells.push(k),
                                None => continue 'window,
                            }
                        }
                    }
                    out.push((ww, hh, cells));
                }
            }
        }
        out
    }
}

/// The limits of [`search_seeded_grids`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct SeedSearch {
    /// Seeds (grids grown) to try before giving up.
    pub(crate) max_seeds: usize,
    /// The most cells a grid may span along either axis.
    pub(crate) max_span: i32,
    /// Search radius for the next point, a fraction of the local step (see [`Grid::grow`]).
    pub(crate) search: f64,
}

/// The seed-and-grow search shared by the detectors: for each point `s` (in index order) not yet
/// part of a grown grid, `seed(s)` picks two neighbours `(a, b)` along two grid directions (or
/// none); the grid `s -> (0, 0)`, `a -> (1, 0)`, `b -> (0, 1)` is grown with `accept` (see
/// [`Grid::grow`]) and handed to `judge`. The first grid `judge` accepts is returned. Points of
/// a grown grid seed no further grids, so each grid is grown about once.
pub(crate) fn search_seeded_grids<T>(
    points: &[Vector2<f64>],
    index: &PointIndex,
    limits: SeedSearch,
    seed: &mut dyn FnMut(usize) -> Option<(usize, usize)>,
    accept: &mut dyn FnMut(usize, &Prediction) -> bool,
    judge: &mut dyn FnMut(&Grid) -> Option<T>,
) -> Option<T> {
    let n = points.len();
    let mut tried = vec![false; n];
    let mut seeds = 0;
    for s in 0..n {
        if tried[s] {
            continue;
        }
        tried[s] = true;
        let Some((a, b)) = seed(s) else {
            continue;
        };
        if a >= n || b >= n || a == s || b == s || a == b {
            continue;
        }
        seeds += 1;
        let mut grid = Grid::default();
        grid.cells.insert((0, 0), s);
        grid.cells.insert((1, 0), a);
        grid.cells.insert((0, 1), b);
        let mut used = vec![false; n];
        for k in [s, a, b] {
            used[k] = true;
        }
        grid.grow(
            points,
            index,
            &mut used,
            limits.max_span,
            limits.search,
            accept,
        );
        for &k in grid.cells.values() {
            tried[k] = true;
        }
        if let Some(found) = judge(&grid) {
            return Some(found);
        }
        if seeds >= limits.max_seeds {
            break;
        }
    }
    None
}

/// The orientations of a dense `gc x gr` grid that label it as a `cols x rows` board: for each,
/// the grid index of board point (c, r) is `map(c, r)`. A dihedral transform of the grid.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Orientation {
    transpose: bool,
    flip_c: bool,
    flip_r: bool,
}

impl Orientation {
    pub(crate) fn all() -> [Orientation; 8] {
        let mut out = [Orientation {
            transpose: false,
            flip_c: false,
            flip_r: false,
        }; 8];
        for (k, o) in out.iter_mut().enumerate() {
            *o = Orientation {
                transpose: k & 4 != 0,
                flip_c: k & 1 != 0,
                flip_r: k & 2 != 0,
            };
        }
        out
    }

    /// Whether this orientation turns a `gc x gr` grid into a `cols x rows` board.
    pub(crate) fn fits(&self, gc: usize, gr: usize, cols: usize, rows: usize) -> bool {
        if self.transpose {
            gc == rows && gr == cols
        } else {
            gc == cols && gr == rows
        }
    }

    /// Grid index (row-major in a `gc`-wide grid) of board point (c, r) of a `cols x rows` board.
    pub(crate) fn map(&self, c: usize, r: usize, cols: usize, rows: usize, gc: usize) -> usize {
        let c = if self.flip_c { cols - 1 - c } else { c };
        let r = if self.flip_r { rows - 1 - r } else { r };
        let (gi, gj) = if self.transpose { (r, c) } else { (c, r) };
        gj * gc + gi
    }
}

/// Reorders the dense grid `grid` (`gc x gr`, row-major) into every `cols x rows` labelling whose
/// handedness is that of a board seen from its front (board x cross board y points into the image,
/// i.e. `du_x dv_y - dv_x du_y > 0` with v down). Each result is row-major in board ids.
pub(crate) fn front_facing_labellings(
    grid_points: &[Vector2<f64>],
    gc: usize,
    gr: usize,
    cols: usize,
    rows: usize,
) -> Vec<Vec<Vector2<f64>>> {
    let mut out = Vec::new();
    for o in Orientation::all() {
        if !o.fits(gc, gr, cols, rows) {
            continue;
        }
        let mut pts = Vec::with_capacity(cols * rows);
        for r in 0..rows {
            for c in 0..cols {
                match grid_points.get(o.map(c, r, cols, rows, gc)) {
                    Some(p) => pts.push(*p),
                    None => return Vec::new(),
                }
            }
        }
        if handedness(&pts, cols, rows) > 0.0 {
            out.push(pts);
        }
    }
    out
}

/// Sum over cells of the cross product of the column and row steps (positive for a front view).
pub(crate) fn handedness(pts: &[Vector2<f64>], cols: usize, rows: usize) -> f64 {
    let mut s = 0.0;
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols.saturating_sub(1) {
            let (Some(p), Some(px), Some(py)) = (
                pts.get(r * cols + c),
                pts.get(r * cols + c + 1),
                pts.get((r + 1) * cols + c),
            ) else {
                continue;
            };
            let a = px - p;
            let b = py - p;
            s += a.x * b.y - a.y * b.x;
        }
    }
    s
}
