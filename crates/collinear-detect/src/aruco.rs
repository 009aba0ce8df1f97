//! ArUco markers: OpenCV's predefined dictionaries (embedded data) and square-marker detection.
//!
//! # Dictionaries
//! `data/aruco_dicts.bin` is written by `bench/tools/dump_aruco_dicts.py` from opencv-python's
//! `getPredefinedDictionary(...).bytesList` (rotation 0 of every marker); see that script for
//! the format. A code holds the `n x n` data bits row-major from the marker's top-left, the first
//! bit most significant; 1 is white.
//!
//! # Detection ([`detect_aruco_markers`])
//! 1. Adaptive thresholds: a pixel is dark when it is `adaptive_offset` grey levels below the
//!    mean of a square window around it, for each window of [`ArucoOptions::threshold_windows`]
//!    (OpenCV's adaptiveThreshWinSize range, 3 to 23 px by 10, by default).
//! 2. Quad candidates: 4-connected dark components that do not touch the image border; the
//!    convex hull of each, and the quadrilateral of its four extreme hull points (the diameter and
//!    the farthest point on each side of it). A candidate is kept if the hull fills the quad
//!    (area ratio 0.85..1.15: convex, not a triangle or a blob), its sides are at least
//!    `min_side_px` and it is not too elongated.
//! 3. Bits: the `(n + 2)^2` cells of the marker (one cell of black border) are sampled through
//!    the quad's homography (the mean of 3 x 3 points in the central half of each cell) and split
//!    dark/light at the best two-class (Otsu) threshold of the cell means. Candidates whose border
//!    has more than [`ArucoOptions::max_border_errors`] light cells, or too little contrast, go.
//! 4. Identification: the code, in its 4 rotations, is matched against the dictionary; the best
//!    match within `max_correction_bits` (OpenCV's `0.6 * maxCorrectionBits` by default) wins and
//!    the rotation orders the corners (marker corner 0 = the code's top-left, then clockwise in
//!    the image, as OpenCV's).
//! 5. Across threshold windows the same id at (about) the same place is one marker; the same id
//!    in two places is ambiguous and dropped.
//!
//! Corners: the quad's hull vertices, then the intersections of lines fitted to the four edges'
//! grey-level steps (a few tenths of a pixel): enough to decode small markers and to seed the
//! sub-pixel refinement of the targets built on markers ([`crate::detect_charuco`]).

use std::sync::OnceLock;

use collinear_geom::homography::{apply_homography, estimate_homography};
use image::GrayImage;
use nalgebra::Vector2;

use crate::blobs::box_mean;
use crate::raster::Raster;
use crate::{DetectError, Result};

static DATA: &[u8] = include_bytes!("../data/aruco_dicts.bin");

/// One of OpenCV's predefined ArUco dictionaries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ArucoDictionary {
    /// OpenCV's name, e.g. `DICT_6X6_250`.
    pub name: String,
    /// Data bits per side of a marker (`n`, the marker has `n + 2` cells per side with the border).
    pub bits_per_side: u32,
    /// OpenCV's `maxCorrectionBits`: half the minimum Hamming distance between codes, minus 1.
    pub max_correction_bits: u32,
    /// Marker `i`'s code (see the module docs for the bit order).
    pub codes: Vec<u64>,
}

fn parse_dictionaries(data: &[u8]) -> Option<Vec<ArucoDictionary>> {
    let rest = data.strip_prefix(b"CLNARUCO")?;
    let (&version, rest) = rest.split_first()?;
    let (&count, mut rest) = rest.split_first()?;
    if version != 1 {
        return None;
    }
    let mut out = Vec::with_capacity(usize::from(count));
    for _ in 0..count {
        let (&len, r) = rest.split_first()?;
        let (name, r) = r.split_at_checked(usize::from(len))?;
        let (head, r) = r.split_at_checked(4)?;
        let n = u32::from(head[0]);
        let max_correction_bits = u32::from(head[1]);
        let markers = usize::from(u16::from_le_bytes([head[2], head[3]]));
        let (body, r) = r.split_at_checked(8 * markers)?;
        let codes = body
            .chunks_exact(8)
            .map(|c| {
                let mut b = [0u8; 8];
                b.copy_from_slice(c);
                u64::from_le_bytes(b)
            })
            .collect();
        out.push(ArucoDictionary {
            name: String::from_utf8(name.to_vec()).ok()?,
            bits_per_side: n,
            max_correction_bits,
            codes,
        });
        rest = r;
    }
    Some(out)
}

fn dictionaries() -> &'static [ArucoDictionary] {
    static DICTS: OnceLock<Vec<ArucoDictionary>> = OnceLock::new();
    DICTS.get_or_init(|| parse_dictionaries(DATA).unwrap_or_default())
}

/// The predefined dictionary called `name` (OpenCV's names, case-insensitive, `DICT_` optional).
pub fn aruco_dictionary(name: &str) -> Result<ArucoDictionary> {
    let upper = name.trim().to_ascii_uppercase();
    let full = if upper.starts_with("DICT_") {
        upper
    } else {
        format!("DICT_{upper}")
    };
    dictionaries()
        .iter()
        .find(|d| d.name == full)
        .cloned()
        .ok_or_else(|| {
            let names: Vec<&str> = dictionaries().iter().map(|d| d.name.as_str()).collect();
            DetectError::InvalidInput(format!(
                "unknown ArUco dictionary \"{name}\"; use one of {}",
                names.join(", ")
            ))
        })
}

impl ArucoDictionary {
    /// The marker whose code, in one of its 4 rotations, is nearest to `bits` (n x n bits as a
    /// code, read from the candidate's corner 0): `(id, rotation, distance)` with `distance <=
    /// max_distance`, the smallest distance first and the lowest id among ties. `rotation` k
    /// means the code matched after k clockwise quarter turns of the observed bits.
    pub fn identify(&self, bits: u64, max_distance: u32) -> Option<(u32, u32, u32)> {
        let n = self.bits_per_side;
        let mut rotated = bits;
        let mut best: Option<(u32, u32, u32)> = None;
        for rotation in 0..4 {
            for (id, &code) in self.codes.iter().enumerate() {
                let d = (code ^ rotated).count_ones();
                if d <= max_distance && best.is_none_or(|b| d < b.2) {
                    best = Some((id as u32, rotation, d));
                }
            }
            rotated = rotate_cw(rotated, n);
        }
        best
    }
}

/// The n x n bit grid turned a quarter clockwise: new (x, y) = old (y, n - 1 - x).
fn rotate_cw(bits: u64, n: u32) -> u64 {
    let get = |x: u32, y: u32| (bits >> (n * n - 1 - (y * n + x))) & 1;
    let mut out = 0u64;
    for y in 0..n {
        for x in 0..n {
            out = (out << 1) | get(y, n - 1 - x);
        }
    }
    out
}

/// Options of [`detect_aruco_markers`].
#[derive(Clone, Debug, PartialEq)]
pub struct ArucoOptions {
    /// Half-widths of the adaptive-threshold windows, pixels (window `2k + 1`).
    pub threshold_windows: Vec<usize>,
    /// How far below the local mean a dark pixel is, grey levels (OpenCV's adaptiveThreshConstant).
    pub adaptive_offset: f64,
    /// The shortest quad side accepted, pixels.
    pub min_side_px: f64,
    /// Bits corrected at most; None: `floor(0.6 * max_correction_bits)` of the dictionary.
    pub max_correction_bits: Option<u32>,
    /// Light cells tolerated in the black border (of `4 (n + 1)`).
    pub max_border_errors: u32,
    /// The least grey-level difference between the dark and light cells of a marker.
    pub min_contrast: f64,
}

impl Default for ArucoOptions {
    fn default() -> Self {
        ArucoOptions {
            threshold_windows: vec![2, 7, 12, 20],
            adaptive_offset: 7.0,
            min_side_px: 8.0,
            max_correction_bits: None,
            max_border_errors: 2,
            min_contrast: 20.0,
        }
    }
}

/// A decoded marker: its id and its corners in the image, corner 0 the marker's top-left, then
/// clockwise as seen on the print (pixel accuracy; see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct ArucoMarker {
    pub id: u32,
    pub corners: [Vector2<f64>; 4],
    /// Bits corrected to match the dictionary.
    pub hamming: u32,
}

impl ArucoMarker {
    fn centre(&self) -> Vector2<f64> {
        self.corners.iter().sum::<Vector2<f64>>() / 4.0
    }
}

/// Finds and decodes the markers of `dictionary` in `image` (see the module docs). Errors only
/// for an empty image or bad options; no markers is an empty list.
pub fn detect_aruco_markers(
    image: &GrayImage,
    dictionary: &ArucoDictionary,
    options: &ArucoOptions,
) -> Result<Vec<ArucoMarker>> {
    if image.width() == 0 || image.height() == 0 {
        return Err(DetectError::InvalidInput(
            "the image is empty; load a real image".into(),
        ));
    }
    if options.threshold_windows.is_empty()
        || options.threshold_windows.iter().any(|&k| k == 0 || k > 200)
        || !(options.adaptive_offset.is_finite() && options.min_side_px >= 4.0)
        || !(1..=8).contains(&dictionary.bits_per_side)
    {
        return Err(DetectError::InvalidInput(format!(
            "ArUco options need threshold windows in 1..=200 px, a finite offset and min_side_px >= 4: {options:?}"
        )));
    }
    let raster = Raster::from_gray(image);
    let max_bits = options
        .max_correction_bits
        .unwrap_or((0.6 * f64::from(dictionary.max_correction_bits)).floor() as u32);
    let mut found: Vec<ArucoMarker> = Vec::new();
    for &k in &options.threshold_windows {
        let mean = box_mean(&raster, k);
        let mask: Vec<bool> = raster
            .data
            .iter()
            .zip(&mean)
            .map(|(&v, &m)| f64::from(v) < f64::from(m) - options.adaptive_offset)
            .collect();
        for quad in quad_candidates(&mask, raster.width, raster.height, options) {
            let quad = refine_quad(&raster, &quad).unwrap_or(quad);
            if let Some(m) = decode(&raster, &quad, dictionary, max_bits, options) {
                found.push(m);
            }
        }
    }
    Ok(merge(found))
}

/// Keeps one marker per id: copies at the same place (within a fifth of the marker's size) are
/// one, the one with fewest corrected bits kept; an id seen in two places is dropped.
fn merge(mut found: Vec<ArucoMarker>) -> Vec<ArucoMarker> {
    found.sort_by_key(|m| (m.id, m.hamming));
    let mut out: Vec<ArucoMarker> = Vec::new();
    let mut ambiguous = Vec::new();
    for m in found {
        if let Some(kept) = out.iter().find(|k| k.id == m.id) {
            let size = (kept.corners[0] - kept.corners[2]).norm();
            if (kept.centre() - m.centre()).norm() > 0.2 * size {
                ambiguous.push(m.id);
            }
            continue;
        }
        out.push(m);
    }
    out.retain(|m| !ambiguous.contains(&m.id));
    out
}

/// Quads (corners clockwise in the image, as u right, v down) around dark components.
fn quad_candidates(
    mask: &[bool],
    w: usize,
    h: usize,
    options: &ArucoOptions,
) -> Vec<[Vector2<f64>; 4]> {
    let mut seen = vec![false; mask.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    let min_pixels = (options.min_side_px * options.min_side_px * 0.25) as usize;
    let max_pixels = w * h / 4;
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut boundary: Vec<Vector2<f64>> = Vec::new();
        let mut count = 0usize;
        let mut touches = false;
        while let Some(i) = stack.pop() {
            count += 1;
            let (x, y) = (i % w, i / w);
            if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
                touches = true;
                continue;
            }
            let neighbours = [i - 1, i + 1, i - w, i + w];
            if neighbours.iter().any(|&j| !mask[j]) {
                boundary.push(Vector2::new(x as f64, y as f64));
            }
            for j in neighbours {
                if mask[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        if touches || count < min_pixels || count > max_pixels {
            continue;
        }
        if let Some(q) = quad_of(&boundary, options.min_side_px) {
            out.push(q);
        }
    }
    out
}

/// The quadrilateral of a component's boundary pixels, or None if the hull is not one.
fn quad_of(points: &[Vector2<f64>], min_side: f64) -> Option<[Vector2<f64>; 4]> {
    let hull = convex_hull(points);
    if hull.len() < 4 {
        return None;
    }
    let hull_area = polygon_area(&hull);
    // Opposite corners: the hull's diameter.
    let (mut a, mut c, mut best) = (0, 0, -1.0);
    for i in 0..hull.len() {
        for j in i + 1..hull.len() {
            let d = (hull[i] - hull[j]).norm_squared();
            if d > best {
                (a, c, best) = (i, j, d);
            }
        }
    }
    let (pa, pc) = (hull[a], hull[c]);
    let side = |p: &Vector2<f64>| {
        let (e, q) = (pc - pa, p - pa);
        e.x * q.y - e.y * q.x
    };
    let pick = |range: &mut dyn Iterator<Item = usize>, sign: f64| {
        range
            .map(|k| (k, sign * side(&hull[k])))
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .filter(|(_, s)| *s > 0.0)
            .map(|(k, _)| k)
    };
    let b = pick(&mut (a + 1..c), -1.0)?;
    let d = pick(&mut (c + 1..hull.len()).chain(0..a), 1.0)?;
    let quad = [hull[a], hull[b], hull[c], hull[d]];
    let quad_area = polygon_area(&quad);
    // Boundary pixel centres sit half a pixel inside the component's outline.
    let sides: Vec<f64> = (0..4)
        .map(|k| (quad[k] - quad[(k + 1) % 4]).norm())
        .collect();
    let (shortest, longest) = sides.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| {
        (lo.min(s), hi.max(s))
    });
    if quad_area <= 0.0
        || !(0.85..=1.15).contains(&(hull_area / quad_area))
        || shortest < min_side
        || longest > 6.0 * shortest
    {
        return None;
    }
    // Grow by half a pixel along the diagonals: from boundary-pixel centres to the outline.
    let centre = quad.iter().sum::<Vector2<f64>>() / 4.0;
    let grown = quad.map(|p| {
        let d = p - centre;
        p + d * (0.5 * std::f64::consts::SQRT_2 / d.norm().max(1.0))
    });
    // Image y points down: a positive signed area (x right, y down) is clockwise on screen.
    Some(if polygon_area_signed(&grown) > 0.0 {
        grown
    } else {
        [grown[0], grown[3], grown[2], grown[1]]
    })
}

/// Moves a quad's corners to the intersections of lines fitted to its four edges, each edge
/// point the steepest grey-level step along the edge's normal (within 2 px of the hull's edge,
/// parabola-interpolated): the hull of thresholded pixels is only good to a pixel, and bits of
/// small markers are sampled a couple of pixels apart. None (keep the hull's corners) when an
/// edge has too few points or two lines do not cross near the old corner.
fn refine_quad(raster: &Raster, quad: &[Vector2<f64>; 4]) -> Option<[Vector2<f64>; 4]> {
    let mut lines = Vec::with_capacity(4);
    for k in 0..4 {
        let (p, q) = (quad[k], quad[(k + 1) % 4]);
        let length = (q - p).norm();
        let along = (q - p) / length;
        let normal = Vector2::new(-along.y, along.x);
        let samples = (length / 1.5).floor().clamp(4.0, 40.0) as usize;
        let mut points = Vec::with_capacity(samples);
        for s in 0..samples {
            // Stay clear of the corners, where the other edges bend the profile.
            let t = 0.15 + 0.7 * (s as f64 + 0.5) / samples as f64;
            let base = p + (q - p) * t;
            let profile: Vec<f64> = (-10..=10)
                .map(|i| {
                    let c = base + normal * (0.2 * f64::from(i));
                    raster.sample(c.x, c.y)
                })
                .collect();
            let grad: Vec<f64> = profile.windows(3).map(|w| (w[2] - w[0]).abs()).collect();
            let (best, &g) = grad.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
            if best == 0 || best + 1 == grad.len() || g < 10.0 {
                continue;
            }
            let (a, c) = (grad[best - 1], grad[best + 1]);
            let denom = a - 2.0 * g + c;
            let offset = if denom < 0.0 {
                0.5 * (a - c) / denom
            } else {
                0.0
            };
            // grad[i] is centred on profile[i + 1], i.e. at 0.2 (i + 1 - 10) px.
            let d = 0.2 * (best as f64 + 1.0 + offset - 10.0);
            points.push(base + normal * d);
        }
        if points.len() < 4 {
            return None;
        }
        lines.push(fit_line(&points)?);
    }
    let mut out = *quad;
    for k in 0..4 {
        let (a, b) = (&lines[(k + 3) % 4], &lines[k]);
        let corner = intersect(a, b)?;
        if (corner - quad[k]).norm() > 2.5 {
            return None;
        }
        out[k] = corner;
    }
    Some(out)
}

/// Total least squares line through points: (a point on it, its unit direction).
fn fit_line(points: &[Vector2<f64>]) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector2<f64>>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = Vector2::new(angle.cos(), angle.sin());
    dir.iter().all(|v| v.is_finite()).then_some((c, dir))
}

fn intersect(
    a: &(Vector2<f64>, Vector2<f64>),
    b: &(Vector2<f64>, Vector2<f64>),
) -> Option<Vector2<f64>> {
    let (p, r) = *a;
    let (q, s) = *b;
    let cross = r.x * s.y - r.y * s.x;
    if cross.abs() < 1e-3 {
        return None;
    }
    let d = q - p;
    let t = (d.x * s.y - d.y * s.x) / cross;
    Some(p + r * t)
}

/// Andrew's monotone chain; counter-clockwise in (x, y) axes, without collinear points.
fn convex_hull(points: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut p: Vec<Vector2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull
}

fn polygon_area_signed(poly: &[Vector2<f64>]) -> f64 {
    let n = poly.len();
    0.5 * (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a.x * b.y - a.y * b.x
        })
        .sum::<f64>()
}

fn polygon_area(poly: &[Vector2<f64>]) -> f64 {
    polygon_area_signed(poly).abs()
}

/// Samples the marker cells of `quad`, thresholds them and looks the code up.
fn decode(
    raster: &Raster,
    quad: &[Vector2<f64>; 4],
    dictionary: &ArucoDictionary,
    max_bits: u32,
    options: &ArucoOptions,
) -> Option<ArucoMarker> {
    let n = dictionary.bits_per_side;
    let cells = n + 2;
    let c = f64::from(cells);
    let unit = [
        Vector2::new(0.0, 0.0),
        Vector2::new(c, 0.0),
        Vector2::new(c, c),
        Vector2::new(0.0, c),
    ];
    let h = estimate_homography(&unit, quad).ok()?;
    let mut means = Vec::with_capacity((cells * cells) as usize);
    for cy in 0..cells {
        for cx in 0..cells {
            let mut s = 0.0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let p = Vector2::new(
                        f64::from(cx) + 0.25 + 0.25 * f64::from(sx),
                        f64::from(cy) + 0.25 + 0.25 * f64::from(sy),
                    );
                    let q = apply_homography(&h, &p).ok()?;
                    s += raster.sample(q.x, q.y);
                }
            }
            means.push(s / 9.0);
        }
    }
    let threshold = otsu(&means)?;
    let (dark_mean, light_mean) = class_means(&means, threshold);
    if light_mean - dark_mean < options.min_contrast {
        return None;
    }
    let is_border = |cx: u32, cy: u32| cx == 0 || cy == 0 || cx == cells - 1 || cy == cells - 1;
    let mut border_errors = 0;
    let mut bits = 0u64;
    for cy in 0..cells {
        for cx in 0..cells {
            let light = means[(cy * cells + cx) as usize] > threshold;
            if is_border(cx, cy) {
                border_errors += u32::from(light);
            } else {
                bits = (bits << 1) | u64::from(light);
            }
        }
    }
    if border_errors > options.max_border_errors {
        return None;
    }
    let (id, rotation, hamming) = dictionary.identify(bits, max_bits)?;
    // After `rotation` clockwise turns the code's top-left is observed corner (4 - rotation) % 4.
    let r = rotation as usize;
    let corners = [0, 1, 2, 3].map(|j| quad[(j + 4 - r) % 4]);
    Some(ArucoMarker {
        id,
        corners,
        hamming,
    })
}

/// The threshold between two classes of values that maximises the between-class variance.
fn otsu(values: &[f64]) -> Option<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len() as f64;
    let total: f64 = v.iter().sum();
    let (mut best, mut split, mut below) = (-1.0, None, 0.0);
    for k in 1..v.len() {
        below += v[k - 1];
        let (w0, w1) = (k as f64, n - k as f64);
        let (m0, m1) = (below / w0, (total - below) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best && v[k] > v[k - 1] {
            best = between;
            split = Some(0.5 * (v[k - 1] + v[k]));
        }
    }
    split
}

fn class_means(values: &[f64], threshold: f64) -> (f64, f64) {
    let (mut d, mut nd, mut l, mut nl) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for &v in values {
        if v > threshold {
            l += v;
            nl += 1.0;
        } else {
            d += v;
            nd += 1.0;
        }
    }
    (d / nd.max(1.0), l / nl.max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_dictionaries_parse_with_opencvs_sizes() {
        let d = aruco_dictionary("DICT_6X6_250").unwrap();
        assert_eq!((d.bits_per_side, d.max_correction_bits), (6, 5));
        assert_eq!(d.codes.len(), 250);
        // Marker 0 of DICT_6X6_250, first row 0 0 0 1 1 1 (from OpenCV's getBitsFromByteList).
        assert_eq!(d.codes[0] >> 30, 0b000111);
        let d4 = aruco_dictionary("4x4_50").unwrap();
        assert_eq!((d4.bits_per_side, d4.codes.len()), (4, 50));
        assert_eq!(
            aruco_dictionary("DICT_ARUCO_ORIGINAL").unwrap().codes.len(),
            1024
        );
        assert!(aruco_dictionary("DICT_9X9_1").is_err());
        assert!(parse_dictionaries(b"CLNARUCO\x01\x05").is_none());
    }

    #[test]
    fn identification_undoes_rotation_and_corrects_bit_errors() {
        let d = aruco_dictionary("DICT_6X6_250").unwrap();
        let code = d.codes[37];
        assert_eq!(d.identify(code, 0), Some((37, 0, 0)));
        // Observed a quarter turn anticlockwise: three clockwise turns restore it.
        let seen = rotate_cw(rotate_cw(rotate_cw(code, 6), 6), 6);
        assert_eq!(rotate_cw(seen, 6), code);
        assert_eq!(d.identify(seen, 0), Some((37, 1, 0)));
        let flipped = code ^ (1 << 3) ^ (1 << 20);
        assert_eq!(d.identify(flipped, 3), Some((37, 0, 2)));
        assert_eq!(d.identify(flipped, 1), None);
    }
}
