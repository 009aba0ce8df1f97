//! Blob tools shared by the circle-grid and dot-field detectors: grey-level percentiles, box
//! means, 4-connected regions of a mask with their moments, the grey-weighted centroid and an
//! ellipse fit to sub-pixel edge points.
//!
//! Pixel coordinates follow collinear's convention: (0, 0) is the centre of the top-left pixel.

use nalgebra::{DMatrix, Matrix2, Vector2};

use crate::raster::Raster;

/// An elliptical blob: centroid, area and second moments of its pixels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Blob {
    pub(crate) centre: Vector2<f64>,
    pub(crate) area: f64,
    /// Second moments (covariance) of the blob's pixels (as squares, not points).
    pub(crate) cov: Matrix2<f64>,
    /// `area / (pi a b)` for the semi-axes a, b of the moment ellipse: 1 for a filled ellipse.
    pub(crate) fill: f64,
}

impl Blob {
    /// The blob of a region; None for a degenerate one (a line of pixels).
    pub(crate) fn from_region(r: &Region) -> Option<Blob> {
        let eig = r.cov.symmetric_eigenvalues();
        let (l1, l2) = (eig.max(), eig.min());
        if l2 <= 0.0 {
            return None;
        }
        // A filled ellipse with semi-axes a, b has variances a^2/4 and b^2/4.
        let (a, b) = (2.0 * l1.sqrt(), 2.0 * l2.sqrt());
        Some(Blob {
            centre: r.centre,
            area: r.area,
            cov: r.cov,
            fill: r.area / (std::f64::consts::PI * a * b),
        })
    }

    /// Major over minor axis of the moment ellipse.
    pub(crate) fn axis_ratio(&self) -> f64 {
        let eig = self.cov.symmetric_eigenvalues();
        (eig.max() / eig.min()).sqrt()
    }
}

/// A 4-connected region of a mask.
#[derive(Clone, Debug)]
pub(crate) struct Region {
    pub(crate) area: f64,
    pub(crate) centre: Vector2<f64>,
    /// Covariance of the region's pixel squares (pixel centres' covariance plus 1/12 per axis).
    pub(crate) cov: Matrix2<f64>,
    /// Whether a pixel lies on the image border (the region may be cut by it).
    pub(crate) touches: bool,
    /// Its pixels' indices (row-major), if asked for.
    pub(crate) pixels: Vec<usize>,
}

/// The 4-connected regions of `mask` (`w x h`, row-major) with `min_area <= area <= max_area`
/// pixels, in the raster order of their first pixel; with `collect_pixels` each keeps its pixel
/// list.
///
/// Labelled by runs: each row's runs of set pixels are joined (union-find) to the overlapping
/// runs of the row above, and a region's moments are summed per run in closed form, so the cost
/// follows the number of runs, not of pixels.
pub(crate) fn label_regions(
    mask: &[bool],
    w: usize,
    h: usize,
    collect_pixels: bool,
    min_area: f64,
    max_area: f64,
) -> Vec<Region> {
    struct Run {
        y: usize,
        x0: usize,
        x1: usize,
    }
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    if w == 0 || mask.len() < w * h {
        return Vec::new();
    }
    let mut runs: Vec<Run> = Vec::new();
    let mut parent: Vec<usize> = Vec::new();
    let mut previous = 0..0;
    for y in 0..h {
        let row = &mask[y * w..(y + 1) * w];
        let start = runs.len();
        let mut x = 0;
        while x < w {
            if !row[x] {
                x += 1;
                continue;
            }
            let x0 = x;
            while x < w && row[x] {
                x += 1;
            }
            runs.push(Run { y, x0, x1: x - 1 });
            parent.push(runs.len() - 1);
        }
        // Join with the overlapping runs of the row above (both lists sorted by x).
        let mut j = previous.start;
        for i in start..runs.len() {
            while j < previous.end && runs[j].x1 < runs[i].x0 {
                j += 1;
            }
            let mut k = j;
            while k < previous.end && runs[k].x0 <= runs[i].x1 {
                let (a, b) = (root(&mut parent, i), root(&mut parent, k));
                if a != b {
                    // The earlier run is the root, so a region's root is its first run.
                    parent[a.max(b)] = a.min(b);
                }
                k += 1;
            }
        }
        previous = start..runs.len();
    }
    // Moments per root, in closed form per run: sum x = n (x0 + x1) / 2, sum x^2 by S2.
    let s2 = |k: f64| k * (k + 1.0) * (2.0 * k + 1.0) / 6.0;
    let mut slot: Vec<usize> = vec![usize::MAX; runs.len()];
    let mut acc: Vec<([f64; 6], bool, Vec<usize>)> = Vec::new();
    for (i, run) in runs.iter().enumerate() {
        let r = root(&mut parent, i);
        if slot[r] == usize::MAX {
            slot[r] = acc.len();
            acc.push(([0.0; 6], false, Vec::new()));
        }
        let (x0, x1, y) = (run.x0 as f64, run.x1 as f64, run.y as f64);
        let n = x1 - x0 + 1.0;
        let sx = n * (x0 + x1) / 2.0;
        let entry = &mut acc[slot[r]];
        let m = &mut entry.0;
        m[0] += n;
        m[1] += sx;
        m[2] += n * y;
        m[3] += s2(x1) - s2(x0 - 1.0);
        m[4] += sx * y;
        m[5] += n * y * y;
        if run.y == 0 || run.y + 1 == h || run.x0 == 0 || run.x1 + 1 == w {
            entry.1 = true;
        }
        if collect_pixels {
            entry.2.push(i);
        }
    }
    let mut out = Vec::new();
    for (m, touches, members) in acc {
        let [n, sx, sy, sxx, sxy, syy] = m;
        if n < min_area || n > max_area {
            continue;
        }
        let (mx, my) = (sx / n, sy / n);
        // Pixel variance 1/12 per axis: the moments of the pixels' squares, not their centres.
        let cov = Matrix2::new(
            sxx / n - mx * mx + 1.0 / 12.0,
            sxy / n - mx * my,
            sxy / n - mx * my,
            syy / n - my * my + 1.0 / 12.0,
        );
        let pixels = members
            .iter()
            .flat_map(|&i| {
                let run = &runs[i];
                (run.x0..=run.x1).map(move |x| run.y * w + x)
            })
            .collect();
        out.push(Region {
            area: n,
            centre: Vector2::new(mx, my),
            cov,
            touches,
            pixels,
        });
    }
    out
}

/// Histogram of the grey levels (clamped to 0..255, truncated) of `raster`.
pub(crate) fn grey_histogram(raster: &Raster) -> [usize; 256] {
    let mut hist = [0usize; 256];
    for &v in &raster.data {
        // `as u8` saturates (and maps NaN to 0): the same bin as clamping to 0..255 first.
        hist[usize::from(v as u8)] += 1;
    }
    hist
}

/// The grey level below which a fraction `q` of the histogram's pixels lie.
pub(crate) fn histogram_percentile(hist: &[usize; 256], q: f64) -> f64 {
    let total: usize = hist.iter().sum();
    let target = (q * total as f64) as usize;
    let mut acc = 0;
    for (g, &n) in hist.iter().enumerate() {
        acc += n;
        if acc > target {
            return g as f64;
        }
    }
    255.0
}

/// Mean of the `(2k+1)^2` box around every pixel (clipped at the borders).
///
/// Separable sliding sums in f64: each row's window sums, then a running sum of those down the
/// columns (one row added and one dropped per step), so every pixel costs a few additions
/// whatever k, and the memory is read in order.
pub(crate) fn box_mean(raster: &Raster, k: usize) -> Vec<f32> {
    let (w, h) = (raster.width, raster.height);
    let mut out = vec![0.0f32; w * h];
    if w == 0 || h == 0 || raster.data.len() < w * h {
        return out;
    }
    // Row window sums.
    let mut rows = vec![0.0f64; w * h];
    for (src, dst) in raster.data.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
        let mut sum: f64 = src[..(k + 1).min(w)].iter().map(|&v| f64::from(v)).sum();
        for x in 0..w {
            dst[x] = sum;
            if x + k + 1 < w {
                sum += f64::from(src[x + k + 1]);
            }
            if x >= k {
                sum -= f64::from(src[x - k]);
            }
        }
    }
    let counts_x: Vec<f64> = (0..w)
        .map(|x| ((x + k + 1).min(w) - x.saturating_sub(k)) as f64)
        .collect();
    let mut column = vec![0.0f64; w];
    for row in rows.chunks_exact(w).take((k + 1).min(h)) {
        for (c, &r) in column.iter_mut().zip(row) {
            *c += r;
        }
    }
    for y in 0..h {
        let count_y = ((y + k + 1).min(h) - y.saturating_sub(k)) as f64;
        let dst = &mut out[y * w..(y + 1) * w];
        for ((o, &c), &cx) in dst.iter_mut().zip(&column).zip(&counts_x) {
            *o = (c / (cx * count_y)) as f32;
        }
        if y + k + 1 < h {
            let add = &rows[(y + k + 1) * w..(y + k + 2) * w];
            for (c, &r) in column.iter_mut().zip(add) {
                *c += r;
            }
        }
        if y >= k {
            let drop = &rows[(y - k) * w..(y - k + 1) * w];
            for (c, &r) in column.iter_mut().zip(drop) {
                *c -= r;
            }
        }
    }
    out
}

/// Scale of the moment ellipse (Mahalanobis radius 2 is the blob's edge) that the measuring
/// window reaches: up to 1.5, less where a neighbour `step` pixels away would enter it.
fn window_scale(major: f64, step: f64) -> f64 {
    if step.is_finite() && major > 0.0 {
        (0.9 * (step - major) / major).clamp(1.05, 1.5)
    } else {
        1.5
    }
}

/// Grey-weighted centroid of a blob (moment ellipse `cov` around `centre`) over its ellipse
/// scaled by up to 1.5 (kept clear of neighbours `step` away): the weights are the contrast to
/// the surround, `g - dark` for a light blob (`dark` the 10th grey-level percentile of the
/// window) or `light - g` for a dark one (`light` the 90th); two iterations. Blur and
/// anti-aliasing preserve this centroid. None if the window leaves the image.
pub(crate) fn weighted_centroid(
    raster: &Raster,
    centre: Vector2<f64>,
    cov: &Matrix2<f64>,
    step: f64,
    light_blob: bool,
) -> Option<Vector2<f64>> {
    let inv = cov.try_inverse()?;
    let major = 2.0 * cov.symmetric_eigenvalues().max().max(0.0).sqrt();
    let reach = 2.0 * window_scale(major, step);
    let mut c = centre;
    for _ in 0..2 {
        let half = (reach * major / 2.0 + 1.0).ceil() as isize;
        let (cx, cy) = (c.x.round() as isize, c.y.round() as isize);
        if cx - half < 0
            || cy - half < 0
            || cx + half >= raster.width as isize
            || cy + half >= raster.height as isize
        {
            return None;
        }
        let mut samples: Vec<(f64, f64, f64)> = Vec::new();
        for y in cy - half..=cy + half {
            for x in cx - half..=cx + half {
                let d = Vector2::new(x as f64 - c.x, y as f64 - c.y);
                if (d.transpose() * inv * d)[0] <= reach * reach {
                    samples.push((x as f64, y as f64, f64::from(raster.at(x, y))));
                }
            }
        }
        let mut greys: Vec<f64> = samples.iter().map(|s| s.2).collect();
        greys.sort_by(f64::total_cmp);
        let (mut sw, mut swx, mut swy) = (0.0, 0.0, 0.0);
        if light_blob {
            let dark = *greys.get(greys.len() / 10)?;
            for (x, y, g) in samples {
                let w = (g - dark).max(0.0);
                sw += w;
                swx += w * x;
                swy += w * y;
            }
        } else {
            let light = *greys.get(greys.len() * 9 / 10)?;
            for (x, y, g) in samples {
                let w = (light - g).max(0.0);
                sw += w;
                swx += w * x;
                swy += w * y;
            }
        }
        if sw <= 0.0 {
            return None;
        }
        c = Vector2::new(swx / sw, swy / sw);
    }
    Some(c)
}

/// Centre of an ellipse fitted to sub-pixel edge points of a light blob (moment ellipse `cov`
/// around `centre`): along 48 rays from the centre, through the moment ellipse's shape, the
/// edge is where the grey level falls through half-way between the blob's level (70th
/// percentile inside half its radius) and the ground's (30th percentile of the ring 1.5..2.0
/// radii out, or less where a neighbour `step` away is near); a conic is fitted to the edge
/// points by algebraic least squares on normalised coordinates; the points farther than three
/// times the median from it are dropped and it is refitted; two iterations with the centre
/// moved. A blurred edge's half-level crossing moves inwards by a curvature term, evenly all
/// round, so the centre is not biased. None if the window leaves the image or the fit is not an
/// ellipse.
pub(crate) fn ellipse_fit_centre(
    raster: &Raster,
    centre: Vector2<f64>,
    cov: &Matrix2<f64>,
    step: f64,
) -> Option<Vector2<f64>> {
    let eig = cov.symmetric_eigen();
    let major = 2.0 * eig.eigenvalues.max().max(0.0).sqrt();
    if major.is_nan() || major <= 0.0 || eig.eigenvalues.min() <= 0.0 {
        return None;
    }
    // Maps the unit circle onto the moment ellipse's edge (Mahalanobis radius 2).
    let shape = eig.eigenvectors
        * Matrix2::from_diagonal(&eig.eigenvalues.map(|l| 2.0 * l.sqrt()))
        * eig.eigenvectors.transpose();
    let wanted = window_scale(major, step).clamp(1.1, 2.0);
    let mut c = centre;
    for _ in 0..2 {
        // Near the image border the window shrinks, down to 1.25 radii (the ground ring then
        // starts at 1.19 radii, still clear of a blurred edge).
        let room = [
            c.x,
            c.y,
            raster.width as f64 - 1.0 - c.x,
            raster.height as f64 - 1.0 - c.y,
        ]
        .into_iter()
        .fold(f64::INFINITY, f64::min);
        let outer = wanted.min((room - 2.0) / major);
        if outer < 1.25 {
            return None;
        }
        let margin = outer * major + 2.0;
        let inv = cov.try_inverse()?;
        let (mut inside, mut ring) = (Vec::new(), Vec::new());
        let half = margin.ceil() as isize;
        let (cx, cy) = (c.x.round() as isize, c.y.round() as isize);
        let ring_in = (1.5f64).min(outer * 0.95);
        for y in cy - half..=cy + half {
            for x in cx - half..=cx + half {
                let d = Vector2::new(x as f64 - c.x, y as f64 - c.y);
                let m = (d.transpose() * inv * d)[0].sqrt() / 2.0;
                let g = f64::from(raster.at(x, y));
                if m <= 0.5 {
                    inside.push(g);
                } else if m >= ring_in && m <= outer {
                    ring.push(g);
                }
            }
        }
        inside.sort_by(f64::total_cmp);
        ring.sort_by(f64::total_cmp);
        let level = *inside.get(inside.len() * 7 / 10)?;
        let ground = *ring.get(ring.len() * 3 / 10)?;
        if level <= ground {
            return None;
        }
        let mid = 0.5 * (level + ground);
        let mut edge = Vec::with_capacity(48);
        for k in 0..48 {
            let a = std::f64::consts::TAU * f64::from(k) / 48.0;
            let dir = shape * Vector2::new(a.cos(), a.sin());
            let mut prev = (0.3, raster.sample(c.x + 0.3 * dir.x, c.y + 0.3 * dir.y));
            let mut t = 0.3;
            while t < outer {
                t += 0.02;
                let g = raster.sample(c.x + t * dir.x, c.y + t * dir.y);
                if g < mid && prev.1 >= mid {
                    let s = prev.0 + (prev.1 - mid) / (prev.1 - g) * (t - prev.0);
                    edge.push(c + dir * s);
                    break;
                }
                prev = (t, g);
            }
        }
        if edge.len() < 24 {
            return None;
        }
        let mut fit = fit_conic_centre(&edge)?;
        let residuals: Vec<f64> = edge.iter().map(|p| fit.1(p)).collect();
        let mut sorted = residuals.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let kept: Vec<Vector2<f64>> = edge
            .iter()
            .zip(&residuals)
            .filter(|(_, r)| **r <= 3.0 * median.max(1e-3))
            .map(|(p, _)| *p)
            .collect();
        if kept.len() < edge.len() && kept.len() >= 24 {
            fit = fit_conic_centre(&kept)?;
        }
        c = fit.0;
    }
    Some(c)
}

/// Centre of the conic fitted to `points` (algebraic distance, Hartley-normalised coordinates)
/// and a function giving a point's approximate geometric distance from it (Sampson). None if the
/// conic is not an ellipse.
#[allow(clippy::type_complexity)]
fn fit_conic_centre(
    points: &[Vector2<f64>],
) -> Option<(Vector2<f64>, Box<dyn Fn(&Vector2<f64>) -> f64>)> {
    let n = points.len() as f64;
    let mean = points.iter().sum::<Vector2<f64>>() / n;
    let spread = points.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    if spread.is_nan() || spread <= 0.0 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / spread;
    let mut d = DMatrix::zeros(points.len(), 6);
    for (i, p) in points.iter().enumerate() {
        let (x, y) = ((p.x - mean.x) * s, (p.y - mean.y) * s);
        for (j, v) in [x * x, x * y, y * y, x, y, 1.0].into_iter().enumerate() {
            d[(i, j)] = v;
        }
    }
    let scatter = d.transpose() * &d;
    let eig = scatter.symmetric_eigen();
    let (k, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let q = eig.eigenvectors.column(k).clone_owned();
    let (a, b, c, dd, e, f) = (q[0], q[1], q[2], q[3], q[4], q[5]);
    let det = 4.0 * a * c - b * b;
    if det <= 0.0 {
        return None;
    }
    let x0 = (b * e - 2.0 * c * dd) / det;
    let y0 = (b * dd - 2.0 * a * e) / det;
    let centre = Vector2::new(x0 / s + mean.x, y0 / s + mean.y);
    if !(centre.x.is_finite() && centre.y.is_finite()) {
        return None;
    }
    let distance = move |p: &Vector2<f64>| {
        let (x, y) = ((p.x - mean.x) * s, (p.y - mean.y) * s);
        let value = a * x * x + b * x * y + c * y * y + dd * x + e * y + f;
        let gx = 2.0 * a * x + b * y + dd;
        let gy = b * x + 2.0 * c * y + e;
        value.abs() / gx.hypot(gy).max(1e-12) / s
    };
    Some((centre, Box::new(distance)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An anti-aliased light ellipse (semi-axes 7 and 4.5 px, rotated 0.5 rad) on a dark ground,
    /// 16 x 16 samples per pixel, blurred by 0.8 px (optics). The sampling quantises each edge
    /// pixel's coverage to 1/256 and the 8-bit rounding adds 0.5 / 180 grey levels: far below
    /// 0.01 px, the bound for the grey-weighted centroid. The ellipse fit's edge points are
    /// bilinear interpolations of the edge profile, off by an amount that follows the edge's
    /// sub-pixel phase round the outline; on this elongated ellipse that leaves 0.014 px
    /// (measured; 0.04 px without the blur), so its bound is 0.02 px.
    #[test]
    fn centroid_and_ellipse_fit_find_an_ellipse_centre() {
        let (w, h) = (48usize, 40usize);
        let (cx, cy, a, b, t) = (23.37, 19.81, 7.0, 4.5, 0.5f64);
        let mut data = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut inside = 0;
                for sy in 0..16 {
                    for sx in 0..16 {
                        let u = x as f64 + (f64::from(sx) + 0.5) / 16.0 - 0.5 - cx;
                        let v = y as f64 + (f64::from(sy) + 0.5) / 16.0 - 0.5 - cy;
                        let (p, q) = (u * t.cos() + v * t.sin(), -u * t.sin() + v * t.cos());
                        if (p / a).powi(2) + (q / b).powi(2) <= 1.0 {
                            inside += 1;
                        }
                    }
                }
                data[y * w + x] = (30.0 + 180.0 * f64::from(inside) / 256.0).round() as f32;
            }
        }
        let raster = Raster {
            width: w,
            height: h,
            data,
        }
        .blurred(0.8);
        let mask: Vec<bool> = raster.data.iter().map(|&g| g > 120.0).collect();
        let regions = label_regions(&mask, w, h, false, 1.0, 1e9);
        assert_eq!(regions.len(), 1);
        let r = &regions[0];
        let truth = Vector2::new(cx, cy);
        let g = weighted_centroid(&raster, r.centre, &r.cov, f64::INFINITY, true).unwrap();
        let e = ellipse_fit_centre(&raster, r.centre, &r.cov, f64::INFINITY).unwrap();
        assert!(
            (g - truth).norm() < 0.01,
            "weighted centroid {g} vs {truth}"
        );
        assert!((e - truth).norm() < 0.02, "ellipse fit {e} vs {truth}");
    }

    /// The run-based labelling against a pixel flood fill on random masks: same regions, same
    /// order, same areas, touches, moments (to rounding) and pixel sets.
    #[test]
    fn run_labelling_matches_a_flood_fill() {
        let (w, h) = (37usize, 23usize);
        let mut state = 12345u64;
        for density in [0.2, 0.45, 0.6] {
            let mask: Vec<bool> = (0..w * h)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((state >> 33) as f64 / f64::from(1u32 << 31)) < density
                })
                .collect();
            let regions = label_regions(&mask, w, h, true, 1.0, 1e9);
            let mut seen = vec![false; w * h];
            let mut expected = Vec::new();
            for start in 0..w * h {
                if !mask[start] || seen[start] {
                    continue;
                }
                let mut stack = vec![start];
                seen[start] = true;
                let mut pixels = Vec::new();
                while let Some(i) = stack.pop() {
                    pixels.push(i);
                    let (x, y) = (i % w, i / w);
                    let mut next = Vec::new();
                    if x > 0 {
                        next.push(i - 1);
                    }
                    if x + 1 < w {
                        next.push(i + 1);
                    }
                    if y > 0 {
                        next.push(i - w);
                    }
                    if y + 1 < h {
                        next.push(i + w);
                    }
                    for j in next {
                        if mask[j] && !seen[j] {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
                pixels.sort_unstable();
                expected.push(pixels);
            }
            assert_eq!(regions.len(), expected.len());
            for (r, px) in regions.iter().zip(&expected) {
                let mut got = r.pixels.clone();
                got.sort_unstable();
                assert_eq!(&got, px);
                let n = px.len() as f64;
                let mx = px.iter().map(|&i| (i % w) as f64).sum::<f64>() / n;
                let my = px.iter().map(|&i| (i / w) as f64).sum::<f64>() / n;
                let vxy = px
                    .iter()
                    .map(|&i| ((i % w) as f64 - mx) * ((i / w) as f64 - my))
                    .sum::<f64>()
                    / n;
                let vxx = px
                    .iter()
                    .map(|&i| ((i % w) as f64 - mx).powi(2))
                    .sum::<f64>()
                    / n
                    + 1.0 / 12.0;
                assert_eq!(r.area, n);
                assert!((r.centre - Vector2::new(mx, my)).norm() < 1e-9);
                assert!((r.cov[(0, 1)] - vxy).abs() < 1e-9 && (r.cov[(0, 0)] - vxx).abs() < 1e-9);
                let touches = px
                    .iter()
                    .any(|&i| i % w == 0 || i / w == 0 || i % w == w - 1 || i / w == h - 1);
                assert_eq!(r.touches, touches);
            }
        }
    }

    #[test]
    fn box_mean_matches_a_direct_mean() {
        let (w, h) = (13usize, 9usize);
        let data: Vec<f32> = (0..w * h).map(|i| ((i * 37) % 101) as f32).collect();
        let raster = Raster {
            width: w,
            height: h,
            data: data.clone(),
        };
        for k in [0usize, 1, 3, 20] {
            let m = box_mean(&raster, k);
            for y in 0..h {
                for x in 0..w {
                    let (x0, x1) = (x.saturating_sub(k), (x + k).min(w - 1));
                    let (y0, y1) = (y.saturating_sub(k), (y + k).min(h - 1));
                    let mut sum = 0.0f64;
                    for yy in y0..=y1 {
                        for xx in x0..=x1 {
                            sum += f64::from(data[yy * w + xx]);
                        }
                    }
                    let direct = sum / ((x1 - x0 + 1) * (y1 - y0 + 1)) as f64;
                    assert!(
                        (f64::from(m[y * w + x]) - direct).abs() < 1e-4,
                        "k {k} ({x}, {y})"
                    );
                }
            }
        }
    }
}
