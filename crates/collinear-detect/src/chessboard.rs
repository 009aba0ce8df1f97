//! Chessboard detection: saddle candidates, grid growth, deterministic labelling, sub-pixel
//! saddle refinement.
//!
//! 1. **Candidates.** At each detection scale sigma the image is smoothed and the scale-normalised
//!    saddle response `sigma^4 (Ixy^2 - Ixx Iyy)` (minus the Hessian determinant) computed. For an
//!    ideal X-junction of contrast A it equals `A^2 / pi^2` at the junction at every scale, so
//!    one threshold, from [`ChessboardOptions::min_contrast`], serves all scales. Local maxima
//!    (non-maximum suppression) of all scales are merged.
//! 2. **Vetting.** A candidate is a chessboard corner if a ring around it (radius 0.35 of the
//!    local square size) crosses exactly four dark/light sectors, and neighbouring corners are
//!    joined by an edge: the two sides of the midpoint of the segment between them differ in
//!    grey level. Plain T-junctions, blobs, lines and square centres fail.
//! 3. **Grid.** From a seed (a corner and two non-parallel neighbours) the grid grows cell by
//!    cell (see `grid.rs`), to at most `max(cols, rows) + 4` cells per axis: a white margin on
//!    a darker backing makes the outline's T-junctions look like X-junctions, so the grid may
//!    overshoot the board. Of its complete `cols x rows` windows, those whose squares alternate
//!    dark/light and whose pattern *ends* (a quarter square beyond the outer squares, samples
//!    along each side inside the image do not alternate: margin, not more squares) compete, and
//!    the one with the strongest corner responses wins. So a window of a larger board (or of a
//!    board cut by the image border, where the cut side can be checked) is not reported; only
//!    complete boards are (no partial detections yet).
//! 4. **Labelling** (ids `row * cols + col`, board x along columns, y along rows):
//!    - handedness: the board is seen from its front, so board x cross board y points away from
//!      the camera: in the image, `dx_u dy_v - dx_v dy_u > 0` (v down);
//!    - colour: the square between ids 0, 1, cols and cols + 1 is dark (as collinear-sim
//!      renders boards: the square diagonally outside corner 0 is dark too). This fixes the
//!      start corner physically when `cols + rows` is odd (e.g. OpenCV's 9 x 6 board), so the
//!      labels follow the board, not the view, even upside down;
//!    - otherwise (both ends alike: `cols + rows` even, or a square board) the remaining
//!      candidates differ by 180 degrees (or 90): the one whose corner 0 is nearest the image's
//!      top-left pixel (0, 0) wins. That rule flips for boards seen near 45 degrees of roll.
//! 5. **Refinement.** Each corner moves to the saddle of a quadratic fitted to the image
//!    smoothed by [`ChessboardOptions::refine_smoothing_px`] (see `saddle.rs`), over a disc of
//!    radius 0.45 of the local square size (clamped to 2..12 px). A first pass may use samples
//!    clamped at the image border; the second, from its result, shrinks the disc to stay inside
//!    the image, and a corner closer than 1.5 px to the border makes the board not found.
//!
//! Pixel coordinates follow collinear's convention: (0, 0) is the centre of the top-left pixel.

use image::GrayImage;
use nalgebra::Vector2;

use crate::grid::{
    front_facing_labellings, search_seeded_grids, Grid, PointIndex, Prediction, SeedSearch,
};
use crate::raster::Raster;
use crate::saddle::SaddleFit;
use crate::{DetectError, Result};

/// How [`detect_chessboard`] searches.
#[derive(Clone, Debug, PartialEq)]
pub struct ChessboardOptions {
    /// The smallest dark/light difference of a corner, in grey levels (0..255).
    pub min_contrast: f64,
    /// Gaussian smoothing scales (pixels) of the corner response; small scales find small squares,
    /// large scales blurred or noisy images.
    pub detection_scales_px: Vec<f64>,
    /// Gaussian smoothing (pixels) before the sub-pixel saddle fit.
    pub refine_smoothing_px: f64,
    /// The smallest square side in pixels that is searched for.
    pub min_square_px: f64,
    /// How many seeds to try before giving up.
    pub max_seeds: usize,
}

impl Default for ChessboardOptions {
    fn default() -> Self {
        ChessboardOptions {
            min_contrast: 20.0,
            detection_scales_px: vec![1.0, 2.0, 3.5],
            refine_smoothing_px: 1.0,
            min_square_px: 5.0,
            max_seeds: 400,
        }
    }
}

/// A complete chessboard found in an image.
#[derive(Clone, Debug, PartialEq)]
pub struct ChessboardDetection {
    /// Inner corners per row and per column.
    pub cols: u32,
    pub rows: u32,
    /// Sub-pixel corner positions in board-id order (`id = row * cols + col`), pixels, (0, 0) at
    /// the centre of the top-left pixel.
    pub corners: Vec<Vector2<f64>>,
    /// Median dark/light contrast around the corners, grey levels.
    pub contrast: f64,
}

impl ChessboardDetection {
    /// The corners as observations of image `name` taken by camera `camera`, ids 0.. in board
    /// order, with an optional a priori sigma.
    pub fn to_observations(
        &self,
        name: &str,
        camera: usize,
        sigma_px: Option<f64>,
    ) -> collinear_io::ImageObservations {
        crate::observations::image_observations(name, camera, &self.corners, sigma_px)
    }
}

pub(crate) fn check_pattern(image: &GrayImage, cols: u32, rows: u32, what: &str) -> Result<()> {
    if image.width() == 0 || image.height() == 0 {
        return Err(DetectError::InvalidInput(format!(
            "the image is empty ({} x {} pixels); load a real image",
            image.width(),
            image.height()
        )));
    }
    if cols < 2 || rows < 2 || u64::from(cols) * u64::from(rows) > 100_000 {
        return Err(DetectError::InvalidInput(format!(
            "a {what} needs 2..=100000 points and at least 2 x 2, got {cols} x {rows}"
        )));
    }
    Ok(())
}

/// Finds the `cols x rows` inner corners of a chessboard (see the module docs for the method and
/// the labelling rule). `Ok(None)`: no complete board was found. Errors only for bad input (an
/// empty image, fewer than 2 x 2 corners, non-positive options).
pub fn detect_chessboard(
    image: &GrayImage,
    cols: u32,
    rows: u32,
    options: &ChessboardOptions,
) -> Result<Option<ChessboardDetection>> {
    check_pattern(image, cols, rows, "chessboard")?;
    if !(options.min_contrast > 0.0
        && options.refine_smoothing_px >= 0.0
        && options.min_square_px >= 2.0
        && !options.detection_scales_px.is_empty()
        && options
            .detection_scales_px
            .iter()
            .all(|s| s.is_finite() && *s > 0.0 && *s < 50.0))
    {
        return Err(DetectError::InvalidInput(format!(
            "chessboard options need min_contrast > 0, min_square_px >= 2, refine_smoothing_px >= 0 and detection scales in (0, 50) px: {options:?}"
        )));
    }
    let raster = Raster::from_gray(image);
    let smooth = raster.blurred(options.refine_smoothing_px);
    let candidates = corner_candidates(&raster, &smooth, options);
    // Keep the candidates that look like X-junctions at some small radius.
    let (points, scores): (Vec<Vector2<f64>>, Vec<f64>) = candidates
        .into_iter()
        .filter(|(p, _)| {
            [2.5, 4.0, 6.0]
                .iter()
                .any(|&r| ring_test(&smooth, p, r, options.min_contrast).is_some())
        })
        .unzip();
    let (cols, rows) = (cols as usize, rows as usize);
    let Some(grid) = find_grid(&smooth, &points, &scores, cols, rows, options) else {
        return Ok(None);
    };
    Ok(label_and_refine(&smooth, &grid, cols, rows))
}

/// Saddle-response maxima over all scales, strongest first: (position, response). `smooth` is
/// `raster` blurred by `options.refine_smoothing_px`, reused at a detection scale equal to it.
fn corner_candidates(
    raster: &Raster,
    smooth: &Raster,
    options: &ChessboardOptions,
) -> Vec<(Vector2<f64>, f64)> {
    let (w, h) = (raster.width, raster.height);
    // Allow corners at 60 degrees and some blur: half the ideal response.
    let threshold = 0.5 * (options.min_contrast / std::f64::consts::PI).powi(2);
    let mut all: Vec<(Vector2<f64>, f64)> = Vec::new();
    let mut scratch = Vec::new();
    let mut blurred = Raster {
        width: w,
        height: h,
        data: Vec::new(),
    };
    let mut resp = Vec::new();
    for &sigma in &options.detection_scales_px {
        let b = if sigma == options.refine_smoothing_px {
            smooth
        } else {
            raster.blur_into(sigma, &mut scratch, &mut blurred);
            &blurred
        };
        let norm = (sigma * sigma * sigma * sigma) as f32;
        saddle_response(b, norm, &mut resp);
        let r = (1.5 * sigma).round().max(2.0) as isize;
        response_peaks(&resp, w, h, threshold, r, &mut all);
    }
    // Unstable sort: elements that compare equal are equal, so the order is the stable one.
    all.sort_unstable_by(|a, b| {
        b.1.total_cmp(&a.1)
            .then(a.0.y.total_cmp(&b.0.y))
            .then(a.0.x.total_cmp(&b.0.x))
    });
    // Merge the scales: keep the strongest of candidates closer than 2 px.
    let mut kept: Vec<(Vector2<f64>, f64)> = Vec::new();
    let mut merged = MergeIndex::new(w, h);
    for (p, s) in all {
        if merged.insert_if_apart(p) {
            kept.push((p, s));
        }
        if kept.len() >= 20_000 {
            break;
        }
    }
    kept
}

/// Appends the local maxima of `resp` (`w x h`) of at least `threshold` (windows of radius `r`,
/// see [`is_peak`]) to `out`, with parabolic sub-pixel positions: (position, response).
fn response_peaks(
    resp: &[f32],
    w: usize,
    h: usize,
    threshold: f64,
    r: isize,
    out: &mut Vec<(Vector2<f64>, f64)>,
) {
    // The smallest f32 >= threshold: for an f32 v, `v < t32` iff `f64::from(v) < threshold`
    // (NaN passes both tests, as before).
    let t32 = f32_at_least(threshold);
    let get = |x: isize, y: isize| -> f64 {
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
            0.0
        } else {
            resp.get(y as usize * w + x as usize)
                .map_or(0.0, |&v| f64::from(v))
        }
    };
    const BLOCK: usize = 16;
    for y in 1..h.saturating_sub(1) {
        let Some(row) = resp.get(y * w + 1..(y + 1) * w - 1) else {
            continue;
        };
        for (b, block) in row.chunks(BLOCK).enumerate() {
            // Most of the image is below threshold: skip a block with one branch.
            if block
                .iter()
                .fold(false, |any, &v| any | (v >= t32 || v.is_nan()))
            {
                for (i, &v) in block.iter().enumerate() {
                    let x = 1 + b * BLOCK + i;
                    if v < t32 || !is_peak(resp, w, h, x, y, r) {
                        continue;
                    }
                    let (xi, yi) = (x as isize, y as isize);
                    let fx = |d: isize| get(xi + d, yi);
                    let fy = |d: isize| get(xi, yi + d);
                    let off = |m: f64, c: f64, p: f64| {
                        let den = m - 2.0 * c + p;
                        if den < 0.0 {
                            (0.5 * (m - p) / den).clamp(-0.5, 0.5)
                        } else {
                            0.0
                        }
                    };
                    let p = Vector2::new(
                        x as f64 + off(fx(-1), fx(0), fx(1)),
                        y as f64 + off(fy(-1), fy(0), fy(1)),
                    );
                    out.push((p, f64::from(v)));
                }
            }
        }
    }
}

/// The smallest f32 that is >= `t` (for finite `t` within the f32 range).
fn f32_at_least(t: f64) -> f32 {
    let t32 = t as f32;
    if f64::from(t32) >= t || t.is_nan() {
        t32
    } else if t32 == 0.0 {
        f32::from_bits(1)
    } else if t32 > 0.0 {
        f32::from_bits(t32.to_bits() + 1)
    } else {
        f32::from_bits(t32.to_bits() - 1)
    }
}

/// The points kept so far when merging candidates, in 4 px buckets over the image (2 px apart
/// means at most one bucket apart); points outside the image go in a list scanned in full.
struct MergeIndex {
    cols: usize,
    rows: usize,
    buckets: Vec<Vec<Vector2<f64>>>,
    outside: Vec<Vector2<f64>>,
}

impl MergeIndex {
    const CELL: f64 = 4.0;
    const APART: f64 = 2.0;

    fn new(w: usize, h: usize) -> MergeIndex {
        // One spare bucket on each side, so a bucket's neighbours always exist.
        let (cols, rows) = (w.div_ceil(4) + 2, h.div_ceil(4) + 2);
        MergeIndex {
            cols,
            rows,
            buckets: vec![Vec::new(); cols * rows],
            outside: Vec::new(),
        }
    }

    /// The bucket (column, row) of `p`, if it has neighbours on all sides.
    fn bucket(&self, p: &Vector2<f64>) -> Option<(usize, usize)> {
        let c = crate::raster::floor(p.x / Self::CELL) + 1.0;
        let r = crate::raster::floor(p.y / Self::CELL) + 1.0;
        let inside = |v: f64, n: usize| v >= 1.0 && v <= n as f64 - 2.0;
        (inside(c, self.cols) && inside(r, self.rows)).then_some((c as usize, r as usize))
    }

    /// Adds `p` unless a kept point lies closer than 2 px; whether it was added.
    fn insert_if_apart(&mut self, p: Vector2<f64>) -> bool {
        let close = |q: &Vector2<f64>| (q - p).norm() < Self::APART;
        let near = match self.bucket(&p) {
            Some((c, r)) => {
                self.outside.iter().any(close)
                    || (r - 1..=r + 1).any(|rr| {
                        (c - 1..=c + 1).any(|cc| {
                            self.buckets
                                .get(rr * self.cols + cc)
                                .is_some_and(|b| b.iter().any(close))
                        })
                    })
            }
            None => self
                .outside
                .iter()
                .chain(self.buckets.iter().flatten())
                .any(close),
        };
        if near {
            return false;
        }
        match self.bucket(&p) {
            Some((c, r)) => {
                if let Some(b) = self.buckets.get_mut(r * self.cols + c) {
                    b.push(p);
                }
            }
            None => self.outside.push(p),
        }
        true
    }
}

/// Whether `resp[(x, y)] = v` is the maximum of the `(2 r + 1)^2` window around it (r >= 1),
/// ties going to the first pixel in raster order and pixels outside the image counting as 0.
fn is_peak(resp: &[f32], w: usize, h: usize, x: usize, y: usize, r: isize) -> bool {
    let Some(&v) = resp.get(y * w + x) else {
        return false;
    };
    let r = r.max(1) as usize;
    // A neighbour beats the centre if it is larger, or equal and earlier in raster order.
    let beats_before = |row: &[f32]| row.iter().any(|&o| o >= v);
    let beats_after = |row: &[f32]| row.iter().any(|&o| o > v);
    let window = |half: usize| -> Option<bool> {
        let span = |yy: usize| resp.get(yy * w + x - half..=yy * w + x + half);
        for yy in y - half..y {
            if beats_before(span(yy)?) {
                return Some(false);
            }
        }
        let row = span(y)?;
        if beats_before(&row[..half]) || beats_after(&row[half + 1..]) {
            return Some(false);
        }
        for yy in y + 1..=y + half {
            if beats_after(span(yy)?) {
                return Some(false);
            }
        }
        Some(true)
    };
    if x >= r && y >= r && x + r < w && y + r < h {
        // The 3 x 3 neighbourhood (part of the window) rejects most pixels cheaply.
        return window(1) == Some(true) && window(r) == Some(true);
    }
    // Near the border: the window reaches outside the image, where the response is 0.
    let get = |xx: isize, yy: isize| -> f32 {
        if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
            0.0
        } else {
            resp.get(yy as usize * w + xx as usize)
                .copied()
                .unwrap_or(0.0)
        }
    };
    let (xi, yi, r) = (x as isize, y as isize, r as isize);
    for dy in -r..=r {
        for dx in -r..=r {
            let o = get(xi + dx, yi + dy);
            if o > v || (o == v && (dy < 0 || (dy == 0 && dx < 0))) {
                return false;
            }
        }
    }
    true
}

/// The scale-normalised saddle response `norm (Ixy^2 - Ixx Iyy)` of `b` from central
/// differences, into `resp`; 0 on the one-pixel border.
fn saddle_response(b: &Raster, norm: f32, resp: &mut Vec<f32>) {
    let (w, h) = (b.width, b.height);
    resp.clear();
    resp.resize(w * h, 0.0);
    if w < 3 || h < 3 {
        return;
    }
    let rows = b.data.chunks_exact(w);
    for (((up, mid), down), out) in rows
        .clone()
        .zip(rows.clone().skip(1))
        .zip(rows.skip(2))
        .zip(resp.chunks_exact_mut(w).skip(1))
    {
        let taps = up.windows(3).zip(mid.windows(3)).zip(down.windows(3));
        for (o, ((u, m), d)) in out[1..w - 1].iter_mut().zip(taps) {
            let c = m[1];
            let ixx = m[2] - 2.0 * c + m[0];
            let iyy = d[1] - 2.0 * c + u[1];
            let ixy = 0.25 * (d[2] - u[2] - d[0] + u[0]);
            *o = norm * (ixy * ixy - ixx * iyy);
        }
    }
}

/// Unit vectors at the `N` ring angles `2 pi k / N` of [`ring_test`], computed once.
fn ring_directions() -> &'static [(f64, f64); RING_SAMPLES] {
    static DIRECTIONS: std::sync::OnceLock<[(f64, f64); RING_SAMPLES]> = std::sync::OnceLock::new();
    DIRECTIONS.get_or_init(|| {
        let mut d = [(0.0, 0.0); RING_SAMPLES];
        for (k, e) in d.iter_mut().enumerate() {
            let a = std::f64::consts::TAU * k as f64 / RING_SAMPLES as f64;
            *e = (a.cos(), a.sin());
        }
        d
    })
}

const RING_SAMPLES: usize = 32;

/// Contrast of the four-sector pattern on a ring of radius `r` around `p`, if the ring crosses
/// exactly four alternating dark/light sectors.
fn ring_test(image: &Raster, p: &Vector2<f64>, r: f64, min_contrast: f64) -> Option<f64> {
    const N: usize = RING_SAMPLES;
    let r = r.max(1.5);
    let mut samples = [0.0f64; N];
    for (s, &(c, si)) in samples.iter_mut().zip(ring_directions()) {
        *s = image.sample(p.x + r * c, p.y + r * si);
    }
    let (lo, hi) = samples
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
    let contrast = hi - lo;
    if contrast < min_contrast {
        return None;
    }
    let mid = 0.5 * (hi + lo);
    let band = 0.15 * contrast;
    let labels: [i8; N] = samples.map(|s| {
        if s > mid + band {
            1
        } else if s < mid - band {
            -1
        } else {
            0
        }
    });
    let first = labels.iter().position(|&l| l != 0)?;
    let mut state = labels[first];
    let mut changes = 0;
    for k in 1..=N {
        let l = labels[(first + k) % N];
        if l != 0 && l != state {
            changes += 1;
            state = l;
        }
    }
    (changes == 4).then_some(contrast)
}

/// Whether the segment p-q runs along an edge between a dark and a light square.
fn edge_test(image: &Raster, p: &Vector2<f64>, q: &Vector2<f64>, min_contrast: f64) -> bool {
    let d = q - p;
    let len = d.norm();
    if len < 1.0 {
        return false;
    }
    let m = 0.5 * (p + q);
    let n = Vector2::new(-d.y, d.x) * (0.2 * len.max(5.0).min(4.0 * len) / len);
    let a = image.sample(m.x + n.x, m.y + n.y);
    let b = image.sample(m.x - n.x, m.y - n.y);
    (a - b).abs() >= 0.5 * min_contrast
}

/// The dense grid (row-major in the grid's own axes): (grid cols, grid rows, points).
struct FoundGrid {
    gc: usize,
    gr: usize,
    points: Vec<Vector2<f64>>,
}

fn find_grid(
    image: &Raster,
    points: &[Vector2<f64>],
    scores: &[f64],
    cols: usize,
    rows: usize,
    options: &ChessboardOptions,
) -> Option<FoundGrid> {
    let n = points.len();
    if n < cols * rows {
        return None;
    }
    let diag = (image.width as f64).hypot(image.height as f64);
    let index = PointIndex::new(points, 16.0);
    let mc = options.min_contrast;
    let ring_ok = |k: usize, step: f64| {
        points
            .get(k)
            .is_some_and(|p| ring_test(image, p, 0.35 * step, mc).is_some())
    };
    // A seed: a corner and two neighbours along non-parallel edges of similar length, all three
    // X-junctions at the scale of that step.
    let mut seed = |s: usize| {
        let ps = *points.get(s)?;
        // Neighbours by distance, up to a quarter of the image diagonal.
        let near: Vec<usize> = index
            .within(points, &ps, 0.25 * diag)
            .into_iter()
            .filter(|&k| k != s)
            .take(8)
            .collect();
        for &a in near.iter().take(4) {
            let step = (points[a] - ps).norm();
            if step < options.min_square_px
                || !ring_ok(s, step)
                || !ring_ok(a, step)
                || !edge_test(image, &ps, &points[a], mc)
            {
                continue;
            }
            let ea = points[a] - ps;
            for &b in &near {
                if b == a {
                    continue;
                }
                let eb = points[b] - ps;
                let ratio = eb.norm() / step;
                let cos = ea.dot(&eb) / (step * eb.norm());
                if (0.4..=2.5).contains(&ratio)
                    && cos.abs() <= 0.77
                    && ring_ok(b, eb.norm().min(step))
                    && edge_test(image, &ps, &points[b], mc)
                {
                    return Some((a, b));
                }
            }
        }
        None
    };
    let mut accept = |k: usize, pred: &Prediction| {
        let Some(pk) = points.get(k) else {
            return false;
        };
        ring_ok(k, pred.step)
            && pred
                .neighbours
                .iter()
                .all(|&m| points.get(m).is_some_and(|pm| edge_test(image, pm, pk, mc)))
    };
    // The grid may have grown past the board onto junctions of its outline (a white margin on a
    // darker backing makes X-like T-junctions) or into the background: of the complete windows
    // that end where the squares end, take the one whose corners respond best. A window of a
    // larger board fails.
    let mut judge = |grid: &Grid| {
        let mut best: Option<(f64, FoundGrid)> = None;
        for (gc, gr, cells) in grid.complete_windows(cols, rows) {
            let grid_points: Vec<Vector2<f64>> = cells
                .iter()
                .filter_map(|&k| points.get(k).copied())
                .collect();
            if grid_points.len() != gc * gr
                || !squares_alternate(image, &grid_points, gc, gr)
                || continues_beyond(image, &grid_points, gc, gr)
            {
                continue;
            }
            let score: f64 = cells.iter().filter_map(|&k| scores.get(k)).sum();
            if best.as_ref().is_none_or(|b| score > b.0) {
                best = Some((
                    score,
                    FoundGrid {
                        gc,
                        gr,
                        points: grid_points,
                    },
                ));
            }
        }
        best.map(|(_, found)| found)
    };
    let limits = SeedSearch {
        max_seeds: options.max_seeds,
        // Room to grow a little past the board (its outline) before giving up on a seed.
        max_span: cols.max(rows) as i32 + 4,
        search: 0.35,
    };
    search_seeded_grids(points, &index, limits, &mut seed, &mut accept, &mut judge)
}

/// Signed darkness vote of the squares: sum over squares (c, r) of (-1)^(c+r) (grey at the
/// square's centre - mean); negative when the square at (0, 0) and its like are dark. Also the
/// fraction of squares that agree with the vote's sign.
fn square_vote(image: &Raster, pts: &[Vector2<f64>], cols: usize, rows: usize) -> (f64, f64) {
    let mut centres = Vec::new();
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols.saturating_sub(1) {
            let corner = |cc: usize, rr: usize| pts.get(rr * cols + cc).copied();
            if let (Some(a), Some(b), Some(d), Some(e)) = (
                corner(c, r),
                corner(c + 1, r),
                corner(c, r + 1),
                corner(c + 1, r + 1),
            ) {
                let m = 0.25 * (a + b + d + e);
                let sign = if (c + r) % 2 == 0 { 1.0 } else { -1.0 };
                centres.push((sign, image.sample(m.x, m.y)));
            }
        }
    }
    if centres.is_empty() {
        return (0.0, 0.0);
    }
    let mean = centres.iter().map(|c| c.1).sum::<f64>() / centres.len() as f64;
    let vote: f64 = centres.iter().map(|(s, g)| s * (g - mean)).sum();
    let agree = centres
        .iter()
        .filter(|(s, g)| s * (g - mean) * vote.signum() > 0.0)
        .count();
    (vote, agree as f64 / centres.len() as f64)
}

/// Whether the chessboard pattern goes on past the outer squares on some side (a larger board,
/// of which this is a window): just beyond the outer squares (a quarter square past their outer
/// edge) a board has its plain margin, a larger board another row of alternating squares.
fn continues_beyond(image: &Raster, pts: &[Vector2<f64>], cols: usize, rows: usize) -> bool {
    let (vote, _) = square_vote(image, pts, cols, rows);
    let n_cells = ((cols - 1) * (rows - 1)).max(1) as f64;
    // Half the dark/light difference, from the vote (mean |grey - mean| over squares).
    let half_contrast = vote.abs() / n_cells;
    if half_contrast <= 0.0 {
        return false;
    }
    let at = |c: usize, r: usize| pts.get(r * cols + c).copied();
    // (corner on the side, its inward neighbour) for each point along each of the four sides.
    let sides: [Vec<(Vector2<f64>, Vector2<f64>)>; 4] = [
        (0..cols)
            .filter_map(|c| Some((at(c, 0)?, at(c, 1)?)))
            .collect(),
        (0..cols)
            .filter_map(|c| Some((at(c, rows - 1)?, at(c, rows - 2)?)))
            .collect(),
        (0..rows)
            .filter_map(|r| Some((at(0, r)?, at(1, r)?)))
            .collect(),
        (0..rows)
            .filter_map(|r| Some((at(cols - 1, r)?, at(cols - 2, r)?)))
            .collect(),
    ];
    for side in &sides {
        let mut samples = Vec::new();
        for (k, w) in side.windows(2).enumerate() {
            let [(p0, q0), (p1, q1)] = [w[0], w[1]];
            // 1.25 squares outward from the side, half-way along the segment.
            let m = 0.5 * ((p0 + 1.25 * (p0 - q0)) + (p1 + 1.25 * (p1 - q1)));
            if image.inside(m.x, m.y, 1.0) {
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                samples.push((sign, image.sample(m.x, m.y)));
            }
        }
        if samples.len() < 2 {
            continue;
        }
        let mean = samples.iter().map(|s| s.1).sum::<f64>() / samples.len() as f64;
        let alternation =
            samples.iter().map(|(s, g)| s * (g - mean)).sum::<f64>() / samples.len() as f64;
        if alternation.abs() > 0.5 * half_contrast {
            return true;
        }
    }
    false
}

/// Whether (nearly) all squares alternate dark/light as on a chessboard.
fn squares_alternate(image: &Raster, pts: &[Vector2<f64>], cols: usize, rows: usize) -> bool {
    let (_, agree) = square_vote(image, pts, cols, rows);
    agree >= 0.95
}

fn label_and_refine(
    image: &Raster,
    grid: &FoundGrid,
    cols: usize,
    rows: usize,
) -> Option<ChessboardDetection> {
    let labellings = front_facing_labellings(&grid.points, grid.gc, grid.gr, cols, rows);
    let dark_first: Vec<&Vec<Vector2<f64>>> = labellings
        .iter()
        .filter(|pts| square_vote(image, pts, cols, rows).0 < 0.0)
        .collect();
    let pool: Vec<&Vec<Vector2<f64>>> = if dark_first.is_empty() {
        labellings.iter().collect()
    } else {
        dark_first
    };
    let mut best: Option<&Vec<Vector2<f64>>> = None;
    for pts in pool {
        let d = pts.first().map_or(f64::INFINITY, |p| p.norm());
        if best.is_none_or(|b| d < b.first().map_or(f64::INFINITY, |p| p.norm())) {
            best = Some(pts);
        }
    }
    let pts = best?;
    let mut corners = Vec::with_capacity(pts.len());
    let mut contrasts = Vec::with_capacity(pts.len());
    for r in 0..rows {
        for c in 0..cols {
            let p = *pts.get(r * cols + c)?;
            let mut step = f64::INFINITY;
            for (dc, dr) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                if cc >= 0 && rr >= 0 && (cc as usize) < cols && (rr as usize) < rows {
                    if let Some(q) = pts.get(rr as usize * cols + cc as usize) {
                        step = step.min((q - p).norm());
                    }
                }
            }
            // The window must stay inside the image: clamped samples would bias the fit. A
            // first pass from the candidate (whose position the border may have pulled) may
            // clamp; the second, from its result, does not.
            let border = |q: &Vector2<f64>| {
                q.x.min(q.y)
                    .min(image.width as f64 - 1.0 - q.x)
                    .min(image.height as f64 - 1.0 - q.y)
            };
            let wanted = (0.45 * step).clamp(2.0, 12.0);
            let first = SaddleFit::new(wanted)?;
            let max_shift = (0.3 * step).max(1.5);
            let rough = match first.refine(image, p, max_shift) {
                Some(q) => q,
                None => {
                    // Near a border the candidate may sit too close to it for the first fit:
                    // start again from a point pulled inside.
                    let inside = Vector2::new(
                        p.x.clamp(3.0, (image.width as f64 - 4.0).max(3.0)),
                        p.y.clamp(3.0, (image.height as f64 - 4.0).max(3.0)),
                    );
                    SaddleFit::new(2.5)?.refine(image, inside, max_shift)?
                }
            };
            let radius = wanted.min(border(&rough));
            if radius < 1.5 {
                return None;
            }
            // Away from the border the second pass uses the same window as the first.
            let second = if radius == wanted {
                first
            } else {
                SaddleFit::new(radius)?
            };
            let refined = second.refine(image, rough, 1.0)?;
            contrasts.push(ring_test(image, &refined, 0.35 * step, 0.0).unwrap_or(0.0));
            corners.push(refined);
        }
    }
    contrasts.sort_by(f64::total_cmp);
    let contrast = contrasts.get(contrasts.len() / 2).copied().unwrap_or(0.0);
    Some(ChessboardDetection {
        cols: cols as u32,
        rows: rows as u32,
        corners,
        contrast,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_threshold_matches_the_f64_comparison() {
        for t in [20.26, 1e-30, 3.0, 0.1, 1e-45, 123456.789] {
            let t32 = f32_at_least(t);
            assert!(f64::from(t32) >= t, "{t}");
            for v in [
                t32,
                f32::from_bits(t32.to_bits().saturating_sub(1)),
                t as f32,
            ] {
                assert_eq!(v < t32, f64::from(v) < t, "t {t}, v {v}");
            }
        }
    }

    /// The definition: the maximum of the window, ties to the first pixel in raster order,
    /// outside pixels 0.
    fn reference_peak(resp: &[f32], w: usize, h: usize, x: usize, y: usize, r: isize) -> bool {
        let v = resp[y * w + x];
        for dy in -r..=r {
            for dx in -r..=r {
                let (xx, yy) = (x as isize + dx, y as isize + dy);
                let o = if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                    0.0
                } else {
                    resp[yy as usize * w + xx as usize]
                };
                if o > v || (o == v && (dy < 0 || (dy == 0 && dx < 0))) {
                    return false;
                }
            }
        }
        true
    }

    #[test]
    fn peaks_follow_the_window_definition_with_ties_and_borders() {
        let (w, h) = (23, 17);
        // Coarse values make ties common; zeros test the outside-is-zero rule at the border.
        let resp: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919 + (i / w) * 31) % 5) as f32)
            .collect();
        for r in [1, 2, 3, 5] {
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(
                        is_peak(&resp, w, h, x, y, r),
                        reference_peak(&resp, w, h, x, y, r),
                        "({x}, {y}), r {r}"
                    );
                }
            }
        }
    }

    #[test]
    fn merging_keeps_a_candidate_only_if_no_kept_one_is_within_2_px() {
        let mut index = MergeIndex::new(40, 30);
        let mut kept: Vec<Vector2<f64>> = Vec::new();
        for k in 0..600 {
            // Points over the image and a little outside it.
            let p = Vector2::new(
                -6.0 + (k as f64 * 0.618_034 % 1.0) * 52.0,
                -6.0 + (k as f64 * 0.414_214 % 1.0) * 42.0,
            );
            let expected = kept.iter().all(|q| (q - p).norm() >= 2.0);
            assert_eq!(index.insert_if_apart(p), expected, "{p:?}");
            if expected {
                kept.push(p);
            }
        }
        assert!(kept.len() > 50);
    }
}
