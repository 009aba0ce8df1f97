//! ChArUco boards: ArUco markers locate the board, its chessboard corners are measured in the
//! image.
//!
//! # The board ([`collinear_io::TargetGeometry::Charuco`], OpenCV's current layout)
//! `squares_x x squares_y` squares, square (i, j) black when `i + j` is even (the top-left one
//! black), marker `k` in the `k`-th white square counted row by row, centred, side `marker`.
//! Corner `id = row * (squares_x - 1) + col` is the inner corner at the top-left of square
//! `(col + 1, row + 1)`, at board `(col, row) * square` (y down the print).
//!
//! # Method
//! 1. Markers: [`detect_aruco_markers`] with the board's dictionary; ids beyond the board's
//!    markers are ignored.
//! 2. Prediction: each inner corner touches two white squares (diagonally opposite), whose
//!    markers are its *adjacent* markers. For a corner with at least
//!    [`CharucoOptions::min_adjacent_markers`] of them decoded, a homography from the board to the
//!    image is fitted to the corners of every decoded marker within 1.5 squares of it (4 to 24
//!    points): local, so lens distortion over the rest of the board does not bias it.
//! 3. Refinement in the image: the saddle-point fit of `saddle.rs` from the prediction. Around
//!    an inner corner the board is point-symmetric out to the first data bit of the adjacent
//!    markers (the markers' black borders are symmetric), `sqrt(2) (margin + cell)` with
//!    `margin = (square - marker) / 2`, `cell = marker / (n + 2)`; the fit's disc takes 0.7 of
//!    that, measured in pixels through the local homography, so the fit is unbiased under
//!    perspective, blur and distortion. A corner whose fit fails or moves more than a quarter of
//!    that radius from the prediction is dropped, not reported at the predicted position.
//! 4. Growth ([`CharucoOptions::grow`]): corners whose markers were not decoded (too small or
//!    blurred to read, covered) are predicted by a homography through the measured corners
//!    and decoded marker corners within two squares of them (at least 5 points, 2 of them
//!    neighbouring corners; to start, also the corners
//!    within 1.5 squares of a decoded marker) and measured the same way,
//!    until no more are added. Their ids come from the decoded markers' frame, so one decoded
//!    marker and a few corners around it can give the whole visible board.

use collinear_geom::homography::{apply_homography, estimate_homography};
use collinear_io::TargetGeometry;
use image::GrayImage;
use std::collections::BTreeMap;

use nalgebra::{Matrix3, Vector2};

use crate::raster::Raster;
use crate::saddle::SaddleFit;
use crate::{
    aruco_dictionary, detect_aruco_markers, ArucoDictionary, ArucoMarker, ArucoOptions,
    DetectError, Result,
};

/// A ChArUco board (see the module docs for the layout).
#[derive(Clone, Debug, PartialEq)]
pub struct CharucoSpec {
    pub squares_x: u32,
    pub squares_y: u32,
    /// Square and marker sides, in the board's units.
    pub square: f64,
    pub marker: f64,
    /// OpenCV's dictionary name, e.g. `DICT_6X6_250`.
    pub dictionary: String,
}

impl CharucoSpec {
    /// The spec of a [`TargetGeometry::Charuco`]; an input error for other kinds.
    pub fn from_geometry(geometry: &TargetGeometry) -> Result<CharucoSpec> {
        match geometry {
            TargetGeometry::Charuco {
                squares_x,
                squares_y,
                square,
                marker,
                dictionary,
            } => Ok(CharucoSpec {
                squares_x: *squares_x,
                squares_y: *squares_y,
                square: *square,
                marker: *marker,
                dictionary: dictionary.clone(),
            }),
            other => Err(DetectError::InvalidInput(format!(
                "not a ChArUco board: {other:?}"
            ))),
        }
    }

    /// Number of markers on the board (one per white square).
    pub fn num_markers(&self) -> u32 {
        self.squares_x * self.squares_y / 2
    }

    /// The square (i, j) that holds marker `k` (inverse of the row-by-row count).
    fn marker_square(&self, k: u32) -> (u32, u32) {
        let sx = self.squares_x;
        // Each pair of rows holds sx white squares: floor(sx / 2) in the even row, the rest in
        // the odd one.
        let (pair, rest) = (k / sx, k % sx);
        let even = sx / 2;
        if rest < even {
            (2 * rest + 1, 2 * pair)
        } else {
            (2 * (rest - even), 2 * pair + 1)
        }
    }

    /// Board coordinates (collinear's: corner 0 at the origin) of marker `k`'s corners, in
    /// OpenCV's order (top-left, then clockwise on the print).
    fn marker_corners(&self, k: u32) -> [Vector2<f64>; 4] {
        let (i, j) = self.marker_square(k);
        let m = 0.5 * (self.square - self.marker);
        let x0 = (f64::from(i) - 1.0) * self.square + m;
        let y0 = (f64::from(j) - 1.0) * self.square + m;
        let s = self.marker;
        [
            Vector2::new(x0, y0),
            Vector2::new(x0 + s, y0),
            Vector2::new(x0 + s, y0 + s),
            Vector2::new(x0, y0 + s),
        ]
    }

    /// The markers of the two white squares that touch inner corner (col, row).
    fn adjacent_markers(&self, col: u32, row: u32) -> [u32; 2] {
        // The corner is the top-left of square (col + 1, row + 1); the white ones among the
        // four squares around it are the diagonal pair with i + j odd.
        let squares = if (col + row) % 2 == 0 {
            // (col, row) is black (even sum): the white ones are (col + 1, row), (col, row + 1).
            [(col + 1, row), (col, row + 1)]
        } else {
            [(col, row), (col + 1, row + 1)]
        };
        squares.map(|(i, j)| self.marker_index(i, j))
    }

    fn marker_index(&self, i: u32, j: u32) -> u32 {
        let sx = self.squares_x;
        (j / 2) * sx + (j % 2) * (sx / 2) + i / 2
    }

    fn check(&self, dictionary: &ArucoDictionary) -> Result<()> {
        if self.squares_x < 2
            || self.squares_y < 2
            || u64::from(self.squares_x) * u64::from(self.squares_y) > 100_000
            || !(self.square.is_finite() && self.marker > 0.0 && self.marker < self.square)
        {
            return Err(DetectError::InvalidInput(format!(
                "a ChArUco board needs at least 2 x 2 squares and 0 < marker < square: {self:?}"
            )));
        }
        if (self.num_markers() as usize) > dictionary.codes.len() {
            return Err(DetectError::InvalidInput(format!(
                "a {}x{} ChArUco board has {} markers but {} only {}; use a larger dictionary",
                self.squares_x,
                self.squares_y,
                self.num_markers(),
                dictionary.name,
                dictionary.codes.len()
            )));
        }
        Ok(())
    }
}

/// Options of [`detect_charuco`].
#[derive(Clone, Debug, PartialEq)]
pub struct CharucoOptions {
    pub markers: ArucoOptions,
    /// Adjacent markers (of 2) that must be decoded for a corner to be measured (OpenCV: 2).
    pub min_adjacent_markers: usize,
    /// Gaussian smoothing before the saddle fit, pixels.
    pub refine_smoothing_px: f64,
    /// The least number of corners for a detection; fewer is "not found".
    pub min_corners: usize,
    /// Also measure corners whose markers were not decoded, from the measured corners around
    /// them (see the module docs).
    pub grow: bool,
}

impl Default for CharucoOptions {
    fn default() -> Self {
        CharucoOptions {
            markers: ArucoOptions::default(),
            min_adjacent_markers: 1,
            refine_smoothing_px: 0.7,
            min_corners: 4,
            grow: true,
        }
    }
}

/// One measured inner corner.
#[derive(Clone, Debug, PartialEq)]
pub struct CharucoCorner {
    /// OpenCV's ChArUco corner id, `row * (squares_x - 1) + col`.
    pub id: u32,
    pub pixel: Vector2<f64>,
}

/// What [`detect_charuco`] found: refined corners by increasing id, and the board's decoded
/// markers.
#[derive(Clone, Debug, PartialEq)]
pub struct CharucoDetection {
    pub corners: Vec<CharucoCorner>,
    pub markers: Vec<ArucoMarker>,
}

/// Finds a ChArUco board (whole or partly in view) and measures its inner corners in the image
/// (see the module docs). `Ok(None)`: fewer than [`CharucoOptions::min_corners`] corners.
/// Errors only for bad input (an empty image, an impossible board, an unknown dictionary).
pub fn detect_charuco(
    image: &GrayImage,
    spec: &CharucoSpec,
    options: &CharucoOptions,
) -> Result<Option<CharucoDetection>> {
    let dictionary = aruco_dictionary(&spec.dictionary)?;
    spec.check(&dictionary)?;
    if !(options.refine_smoothing_px.is_finite()
        && options.refine_smoothing_px >= 0.0
        && (1..=2).contains(&options.min_adjacent_markers))
    {
        return Err(DetectError::InvalidInput(format!(
            "ChArUco options need refine_smoothing_px >= 0 and min_adjacent_markers 1 or 2: {options:?}"
        )));
    }
    let mut markers = detect_aruco_markers(image, &dictionary, &options.markers)?;
    markers.retain(|m| m.id < spec.num_markers());
    let raster = Raster::from_gray(image).blurred(options.refine_smoothing_px);
    let n = f64::from(dictionary.bits_per_side);
    let margin = 0.5 * (spec.square - spec.marker);
    let safe_radius = std::f64::consts::SQRT_2 * (margin + spec.marker / (n + 2.0));
    let by_id = |id: u32| markers.iter().find(|m| m.id == id);
    let (cols, rows) = (spec.squares_x - 1, spec.squares_y - 1);
    let mut found: BTreeMap<(u32, u32), Vector2<f64>> = BTreeMap::new();
    for row in 0..rows {
        for col in 0..cols {
            let adjacent = spec.adjacent_markers(col, row);
            let seen = adjacent.iter().filter(|&&k| by_id(k).is_some()).count();
            if seen < options.min_adjacent_markers {
                continue;
            }
            let board = Vector2::new(f64::from(col), f64::from(row)) * spec.square;
            let Some(h) = marker_homography(spec, &markers, board) else {
                continue;
            };
            if let Some(pixel) = refine_corner(&raster, &h, board, spec.square, safe_radius) {
                found.insert((col, row), pixel);
            }
        }
    }
    if options.grow {
        grow_corners(&raster, spec, &markers, safe_radius, &mut found);
    }
    let corners: Vec<CharucoCorner> = found
        .iter()
        .map(|(&(col, row), &pixel)| CharucoCorner {
            id: row * cols + col,
            pixel,
        })
        .collect();
    let mut corners = corners;
    corners.sort_by_key(|c| c.id);
    if corners.len() < options.min_corners.max(1) {
        return Ok(None);
    }
    Ok(Some(CharucoDetection { corners, markers }))
}

/// Adds the corners whose markers were not decoded (small, blurred, covered) from the measured
/// ones around them: a homography through the measured corners within two squares (at least 4,
/// two of them next to the corner) predicts it, the saddle fit measures it; repeated until
/// nothing more is added. The ids stay those of the decoded markers' frame.
fn grow_corners(
    raster: &Raster,
    spec: &CharucoSpec,
    markers: &[ArucoMarker],
    safe_radius: f64,
    found: &mut BTreeMap<(u32, u32), Vector2<f64>>,
) {
    let (cols, rows) = (spec.squares_x - 1, spec.squares_y - 1);
    // Seeds: corners near a decoded marker that is not one of their own two (a lone marker on
    // the board's edge touches only two inner corners).
    for row in 0..rows {
        for col in 0..cols {
            let board = Vector2::new(f64::from(col), f64::from(row)) * spec.square;
            if found.contains_key(&(col, row)) {
                continue;
            }
            if let Some(p) = marker_homography(spec, markers, board)
                .and_then(|h| refine_corner(raster, &h, board, spec.square, safe_radius))
            {
                found.insert((col, row), p);
            }
        }
    }
    loop {
        let mut added = Vec::new();
        for row in 0..rows {
            for col in 0..cols {
                if found.contains_key(&(col, row)) {
                    continue;
                }
                let near = |reach: u32| {
                    found.iter().filter(move |(&(c, r), _)| {
                        c.abs_diff(col) <= reach && r.abs_diff(row) <= reach
                    })
                };
                let board = Vector2::new(f64::from(col), f64::from(row)) * spec.square;
                let (mut src, mut dst): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = near(2)
                    .map(|(&(c, r), p)| {
                        (Vector2::new(f64::from(c), f64::from(r)) * spec.square, *p)
                    })
                    .unzip();
                // Decoded markers nearby anchor the fit too (a lone marker and two corners).
                for m in markers {
                    let corners = spec.marker_corners(m.id);
                    let centre = corners.iter().sum::<Vector2<f64>>() / 4.0;
                    if (centre - board).norm() <= 2.0 * spec.square {
                        src.extend_from_slice(&corners);
                        dst.extend_from_slice(&m.corners);
                    }
                }
                if near(1).count() < 2 || src.len() < 5 {
                    continue;
                }
                let Ok(h) = estimate_homography(&src, &dst) else {
                    continue;
                };
                if let Some(p) = refine_corner(raster, &h, board, spec.square, safe_radius) {
                    added.push(((col, row), p));
                }
            }
        }
        if added.is_empty() {
            return;
        }
        found.extend(added);
    }
}

/// A homography board -> image through the corners of the decoded markers within 1.5 squares of
/// `board`.
fn marker_homography(
    spec: &CharucoSpec,
    markers: &[ArucoMarker],
    board: Vector2<f64>,
) -> Option<Matrix3<f64>> {
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for m in markers {
        let corners = spec.marker_corners(m.id);
        let centre = corners.iter().sum::<Vector2<f64>>() / 4.0;
        if (centre - board).norm() <= 1.5 * spec.square {
            src.extend_from_slice(&corners);
            dst.extend_from_slice(&m.corners);
        }
    }
    if src.len() < 4 {
        return None;
    }
    estimate_homography(&src, &dst).ok()
}

/// Refines the corner at `board`, predicted by the local homography `h`, with the saddle fit.
fn refine_corner(
    raster: &Raster,
    h: &Matrix3<f64>,
    board: Vector2<f64>,
    square: f64,
    safe_radius: f64,
) -> Option<Vector2<f64>> {
    let predicted = apply_homography(h, &board).ok()?;
    // Pixels per board unit around the corner, the smaller of the two directions.
    let step = 0.1 * square;
    let dx = (apply_homography(h, &(board + Vector2::new(step, 0.0))).ok()? - predicted).norm();
    let dy = (apply_homography(h, &(board + Vector2::new(0.0, step))).ok()? - predicted).norm();
    let scale = dx.min(dy) / step;
    let radius = (0.7 * safe_radius * scale).min(15.0);
    if radius < 2.0 || !raster.inside(predicted.x, predicted.y, radius + 1.0) {
        return None;
    }
    let fit = SaddleFit::new(radius)?;
    let refined = fit.refine(raster, predicted, 0.25 * safe_radius * scale)?;
    raster
        .inside(refined.x, refined.y, radius + 1.0)
        .then_some(refined)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(sx: u32, sy: u32) -> CharucoSpec {
        CharucoSpec {
            squares_x: sx,
            squares_y: sy,
            square: 40.0,
            marker: 20.0,
            dictionary: "DICT_6X6_250".into(),
        }
    }

    /// OpenCV's 5x7 board: marker 0 in square (1, 0), marker 2 in (0, 1), marker 3 in (2, 1)
    /// (its objPoints: marker 0 at (0.05, 0.01), marker 2 at (0.01, 0.05) for 40/20 mm).
    #[test]
    fn marker_squares_follow_opencvs_layout_for_odd_and_even_widths() {
        for sx in [4u32, 5] {
            let s = spec(sx, 7);
            for k in 0..s.num_markers() {
                let (i, j) = s.marker_square(k);
                assert_eq!((i + j) % 2, 1, "marker {k} on a black square");
                assert_eq!(s.marker_index(i, j), k);
            }
        }
        let s = spec(5, 7);
        assert_eq!(s.marker_square(0), (1, 0));
        assert_eq!(s.marker_square(2), (0, 1));
        // OpenCV's (0.05, 0.01) m is (10, -30) mm from corner 0 at (0.04, 0.04) m.
        assert_eq!(s.marker_corners(0)[0], Vector2::new(10.0, -30.0));
        // Corner (0, 0) touches squares (1, 0) and (0, 1): markers 0 and 2.
        assert_eq!(s.adjacent_markers(0, 0), [0, 2]);
        assert_eq!(s.adjacent_markers(1, 0), [0, 3]);
    }
}
