//! Targets: planar boards and 3D fields, their spec syntax (`chessboard:9x6:25mm`) and checks.

use serde::{Deserialize, Serialize};

use crate::{JsonDocument, MAX_GRID_SIDE, MAX_TARGET_POINTS};

/// The object-space points the images measure: a planar board or a 3D field, in `units`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetField {
    /// Units of the coordinates ("mm" or "m").
    pub units: String,
    pub geometry: TargetGeometry,
    pub points: Vec<TargetPoint>,
    /// Calibrated distances between pairs of points (scale bars), which set the scale of a
    /// free network and check the scale of any other.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scale_bars: Vec<ScaleBar>,
}

/// A scale bar: the calibrated distance between the centres of two target points.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleBar {
    /// Ids of its two end points (points of the target, usually of role `free`).
    pub from: u32,
    pub to: u32,
    /// Calibrated length, target `units`.
    pub length: f64,
    /// Standard deviation of `length`, target `units`; absent = exact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
}

impl JsonDocument for TargetField {
    const FORMAT: &'static str = "collinear-target";
    const VERSION: u32 = 1;
}

/// What kind of target this is. Board coordinates: x along the columns, y along the rows, z = 0 on
/// the nominal board plane; the first corner or circle centre is the origin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TargetGeometry {
    /// Inner corners of a chessboard, `cols` x `rows`, `square` apart.
    Chessboard { cols: u32, rows: u32, square: f64 },
    /// Dark circles on a light board, centres `spacing` apart, of radius `radius`.
    CircleGrid {
        cols: u32,
        rows: u32,
        spacing: f64,
        radius: f64,
    },
    /// OpenCV's asymmetric circle grid: `rows` rows of `cols` dark circles, odd rows shifted by
    /// half the in-row distance. Point `id = row * cols + col` at `((2 col + row % 2) spacing,
    /// row spacing)`: rows are `spacing` apart and circles in a row `2 spacing` apart (OpenCV's
    /// object points with `squareSize = spacing`).
    AsymmetricCircleGrid {
        cols: u32,
        rows: u32,
        spacing: f64,
        radius: f64,
    },
    /// OpenCV's ChArUco board (current layout, not the pre-4.6 "legacy" one): `squares_x` x
    /// `squares_y` chessboard squares of side `square`, the top-left one black, an ArUco marker of
    /// side `marker` centred in every white square, marker ids 0, 1, ... row by row. The points
    /// are the `(squares_x - 1) x (squares_y - 1)` inner corners, `id = row * (squares_x - 1) +
    /// col` (OpenCV's ChArUco corner ids) at `(col * square, row * square)`: OpenCV's board
    /// coordinates shifted by one square so that corner 0 is the origin, y down the print.
    Charuco {
        squares_x: u32,
        squares_y: u32,
        square: f64,
        marker: f64,
        /// OpenCV's name of the ArUco dictionary, e.g. `DICT_6X6_250`.
        dictionary: String,
    },
    /// Kalibr's AprilGrid: `cols` x `rows` tag36h11 tags of side `tag_size`, `spacing_ratio *
    /// tag_size` apart. Board frame as Kalibr's: x right and y UP on the print, tag 0 bottom-left,
    /// tag ids along x then up; point id `4 * tag + corner`, corners counter-clockwise from the
    /// tag's (x0, y0) corner (see [`TargetGeometry::point_in_board`]).
    AprilGrid {
        cols: u32,
        rows: u32,
        tag_size: f64,
        spacing_ratio: f64,
    },
    /// Points in 3D, e.g. a photogrammetric test field.
    Field3d,
    /// A field of circular dots with surveyed 3D centres (the listed points), such as paper
    /// 003's stepped calibration field: dots of diameter `dot_diameter`, light on a dark ground
    /// when `light_dots`, and special `markers` that fix the field's origin and orientation in
    /// an image. Field coordinates: z towards the camera of a normal-case view.
    DotField {
        dot_diameter: f64,
        light_dots: bool,
        markers: Vec<FieldMarker>,
    },
}

/// A special marker of a [`TargetGeometry::DotField`]: not a measured point, but what lets a
/// detector find the origin and the orientation of the field in an image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldMarker {
    pub shape: MarkerShape,
    /// Centre (centroid of the shape) in field coordinates, the target's units.
    pub centre: [f64; 3],
    /// Side of the square or triangle, arm length of the cross, in the target's units.
    pub size: f64,
}

/// Shape of a [`FieldMarker`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerShape {
    Square,
    Triangle,
    Cross,
}

impl TargetGeometry {
    /// Number of points of a planar board (0 for a 3D field or dot field, whose points are
    /// listed); `u32::MAX` when the count overflows (see [`TargetGeometry::checked_num_points`]).
    pub fn num_points(&self) -> u32 {
        self.checked_num_points().unwrap_or(u32::MAX)
    }

    /// Number of points of a planar board, or None when it does not fit a u32.
    pub fn checked_num_points(&self) -> Option<u32> {
        match *self {
            TargetGeometry::Chessboard { cols, rows, .. }
            | TargetGeometry::CircleGrid { cols, rows, .. }
            | TargetGeometry::AsymmetricCircleGrid { cols, rows, .. } => cols.checked_mul(rows),
            TargetGeometry::Charuco {
                squares_x,
                squares_y,
                ..
            } => squares_x
                .saturating_sub(1)
                .checked_mul(squares_y.saturating_sub(1)),
            TargetGeometry::AprilGrid { cols, rows, .. } => {
                cols.checked_mul(rows).and_then(|n| n.checked_mul(4))
            }
            TargetGeometry::Field3d | TargetGeometry::DotField { .. } => Some(0),
        }
    }

    /// The board's grid (columns, rows of corners, circles, squares or tags) and its named
    /// lengths, for the checks; None for a 3D field or dot field.
    fn grid_and_lengths(&self) -> Option<((u32, u32), NamedLengths)> {
        Some(match *self {
            TargetGeometry::Chessboard { cols, rows, square } => {
                ((cols, rows), vec![("square", square)])
            }
            TargetGeometry::CircleGrid {
                cols,
                rows,
                spacing,
                radius,
            }
            | TargetGeometry::AsymmetricCircleGrid {
                cols,
                rows,
                spacing,
                radius,
            } => ((cols, rows), vec![("spacing", spacing), ("radius", radius)]),
            TargetGeometry::Charuco {
                squares_x,
                squares_y,
                square,
                marker,
                ..
            } => (
                (squares_x, squares_y),
                vec![("square", square), ("marker", marker)],
            ),
            TargetGeometry::AprilGrid {
                cols,
                rows,
                tag_size,
                spacing_ratio,
            } => (
                (cols, rows),
                vec![("tag size", tag_size), ("spacing ratio", spacing_ratio)],
            ),
            TargetGeometry::Field3d | TargetGeometry::DotField { .. } => return None,
        })
    }

    /// Checks sizes and lengths: at most [`MAX_GRID_SIDE`] along each side and
    /// [`MAX_TARGET_POINTS`] points in all (checked arithmetic), lengths finite and > 0. The
    /// message says what is wrong and the limit.
    pub fn validate(&self) -> Result<(), String> {
        if let TargetGeometry::DotField {
            dot_diameter,
            markers,
            ..
        } = self
        {
            if !(dot_diameter.is_finite() && *dot_diameter > 0.0) {
                return Err(format!(
                    "dot_diameter {dot_diameter} must be finite and > 0"
                ));
            }
            return match markers.iter().position(|m| {
                !(m.size.is_finite() && m.size > 0.0 && m.centre.iter().all(|c| c.is_finite()))
            }) {
                Some(k) => Err(format!(
                    "marker {}: its centre must be finite and its size finite and > 0",
                    k + 1
                )),
                None => Ok(()),
            };
        }
        let Some(((cols, rows), lengths)) = self.grid_and_lengths() else {
            return Ok(());
        };
        let limits = format!(
            "collinear reads boards of at most {MAX_GRID_SIDE} per side and {MAX_TARGET_POINTS} points in all"
        );
        if cols == 0 || rows == 0 || cols > MAX_GRID_SIDE || rows > MAX_GRID_SIDE {
            return Err(format!(
                "a board of {cols} x {rows} is not possible; {limits} (is the grid mistyped?)"
            ));
        }
        match self.checked_num_points() {
            Some(n) if (1..=MAX_TARGET_POINTS).contains(&n) => {}
            n => {
                let n = n.map_or("more than 4294967295".into(), |n| n.to_string());
                return Err(format!(
                    "a board of {cols} x {rows} has {n} points; {limits}"
                ));
            }
        }
        match lengths.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            Some((name, v)) => Err(format!("the {name} {v} must be finite and > 0")),
            None => Ok(()),
        }
    }

    /// The kind's name as in a target spec.
    fn kind_name(&self) -> &'static str {
        match self {
            TargetGeometry::Chessboard { .. } => "chessboard",
            TargetGeometry::CircleGrid { .. } => "circles",
            TargetGeometry::AsymmetricCircleGrid { .. } => "acircles",
            TargetGeometry::Charuco { .. } => "charuco",
            TargetGeometry::AprilGrid { .. } => "aprilgrid",
            TargetGeometry::Field3d => "field3d",
            TargetGeometry::DotField { .. } => "dot_field",
        }
    }

    /// The smallest distance between neighbouring points of a planar board.
    fn pitch(&self) -> Option<f64> {
        match *self {
            TargetGeometry::Chessboard { square, .. } | TargetGeometry::Charuco { square, .. } => {
                Some(square)
            }
            TargetGeometry::CircleGrid { spacing, .. }
            | TargetGeometry::AsymmetricCircleGrid { spacing, .. } => Some(spacing),
            TargetGeometry::AprilGrid {
                tag_size,
                spacing_ratio,
                ..
            } => Some(tag_size * spacing_ratio.min(1.0)),
            TargetGeometry::Field3d | TargetGeometry::DotField { .. } => None,
        }
    }

    /// Board coordinates (z = 0, the target's units) of point `id` of a planar board, or None
    /// when the board has no such point. Chessboards and circle grids: `id = row * cols + col`
    /// at (col * pitch, row * pitch). AprilGrids: `id = 4 * tag + corner` with tag at column
    /// `tag % cols`, row `tag / cols`, its corner origin at (col, row) * tag_size * (1 + spacing)
    /// and corners 0..3 at (0, 0), (s, 0), (s, s), (0, s) from it (Kalibr's convention).
    pub fn point_in_board(&self, id: u32) -> Option<[f64; 3]> {
        if id >= self.num_points() {
            return None;
        }
        match *self {
            TargetGeometry::Charuco {
                squares_x, square, ..
            } => {
                let cols = squares_x.checked_sub(1).filter(|c| *c > 0)?;
                Some([
                    f64::from(id % cols) * square,
                    f64::from(id / cols) * square,
                    0.0,
                ])
            }
            TargetGeometry::AsymmetricCircleGrid { cols, spacing, .. } => {
                let (col, row) = (id % cols, id / cols);
                Some([
                    (2.0 * f64::from(col) + f64::from(row % 2)) * spacing,
                    f64::from(row) * spacing,
                    0.0,
                ])
            }
            TargetGeometry::Chessboard {
                cols,
                square: pitch,
                ..
            }
            | TargetGeometry::CircleGrid {
                cols,
                spacing: pitch,
                ..
            } => Some([
                f64::from(id % cols) * pitch,
                f64::from(id / cols) * pitch,
                0.0,
            ]),
            TargetGeometry::AprilGrid {
                cols,
                tag_size,
                spacing_ratio,
                ..
            } => {
                let tag = id / 4;
                let pitch = tag_size * (1.0 + spacing_ratio);
                let (x0, y0) = (f64::from(tag % cols) * pitch, f64::from(tag / cols) * pitch);
                let (dx, dy) = match id % 4 {
                    0 => (0.0, 0.0),
                    1 => (tag_size, 0.0),
                    2 => (tag_size, tag_size),
                    _ => (0.0, tag_size),
                };
                Some([x0 + dx, y0 + dy, 0.0])
            }
            TargetGeometry::Field3d | TargetGeometry::DotField { .. } => None,
        }
    }
}

/// Named lengths of a board (e.g. `("square", 25.0)`).
type NamedLengths = Vec<(&'static str, f64)>;

/// Role of a target point in adjustment and validation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointRole {
    /// Coordinates known (with `sigma`) and used to fix the datum.
    Control,
    /// Coordinates known but withheld from the adjustment, for validation.
    Check,
    /// Coordinates estimated (or nominal, for boards).
    Free,
}

/// One target point with its nominal coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetPoint {
    pub id: u32,
    pub xyz: [f64; 3],
    /// Standard deviations of x, y, z in `units`, where surveyed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<[f64; 3]>,
    pub role: PointRole,
}

impl TargetField {
    /// The point with this id (a linear search: use [`TargetField::points_by_id`] in loops).
    pub fn point(&self, id: u32) -> Option<&TargetPoint> {
        self.points.iter().find(|p| p.id == id)
    }

    /// The listed points by id (the first where an id repeats, as [`TargetField::point`]).
    pub fn points_by_id(&self) -> std::collections::HashMap<u32, &TargetPoint> {
        let mut by_id = std::collections::HashMap::with_capacity(self.points.len());
        for p in &self.points {
            by_id.entry(p.id).or_insert(p);
        }
        by_id
    }

    /// The ids observations may measure: the listed points', or, for a board listed without
    /// points, the board's own.
    pub fn point_ids(&self) -> std::collections::HashSet<u32> {
        if self.points.is_empty() {
            (0..self.geometry.num_points().min(MAX_TARGET_POINTS)).collect()
        } else {
            self.points.iter().map(|p| p.id).collect()
        }
    }

    /// That a listed point of a planar board is where the board's geometry puts it.
    fn check_on_board(&self, p: &TargetPoint) -> Result<(), String> {
        let Some(pitch) = self.geometry.pitch() else {
            return Ok(());
        };
        let n = self.geometry.num_points();
        let Some(nominal) = self.geometry.point_in_board(p.id) else {
            return Err(format!(
                "target point {} is not a point of its {} board (ids 0 to {}); the geometry and the points contradict each other: fix the grid size or remove the point",
                p.id,
                self.geometry.kind_name(),
                n.saturating_sub(1)
            ));
        };
        let off = (p.xyz[0] - nominal[0]).hypot(p.xyz[1] - nominal[1]);
        if off > 0.25 * pitch {
            return Err(format!(
                "target point {} is at ({}, {}) but its {} board puts it at ({}, {}), {off} {} away (more than a quarter of the pitch {pitch}); the geometry and the points contradict each other: fix the square size or spacing, or the points",
                p.id, p.xyz[0], p.xyz[1], self.geometry.kind_name(), nominal[0], nominal[1], self.units
            ));
        }
        Ok(())
    }

    /// Checks the geometry ([`TargetGeometry::validate`]), finite coordinates and sigmas, and
    /// unique ids: an id listed twice is refused even at the same coordinates. A planar board's
    /// listed points must be its own: ids below its point count, x and y within a quarter of
    /// its pitch of their nominal place (z is free, for a warped board). The message names the
    /// point and the fix.
    pub fn validate(&self) -> Result<(), String> {
        self.geometry.validate()?;
        let mut seen = std::collections::HashMap::new();
        for p in &self.points {
            if !p.xyz.iter().all(|c| c.is_finite()) {
                return Err(format!(
                    "target point {}: coordinates {:?} are not finite",
                    p.id, p.xyz
                ));
            }
            if let Some(s) = p
                .sigma
                .filter(|s| !s.iter().all(|v| v.is_finite() && *v >= 0.0))
            {
                return Err(format!(
                    "target point {}: sigma {s:?} must be finite and >= 0",
                    p.id
                ));
            }
            if let Some(first) = seen.insert(p.id, p.xyz) {
                let same = if first == p.xyz {
                    "at the same coordinates"
                } else {
                    "at different coordinates"
                };
                return Err(format!(
                    "target point {} is listed twice, {same} ({:?} and {:?}); keep one entry per id",
                    p.id, first, p.xyz
                ));
            }
            self.check_on_board(p)?;
        }
        let mut pairs = std::collections::HashSet::new();
        for (k, bar) in self.scale_bars.iter().enumerate() {
            let name = format!("scale bar {} ({}-{})", k + 1, bar.from, bar.to);
            if bar.from == bar.to {
                return Err(format!("{name}: its two ends are the same point"));
            }
            if !pairs.insert((bar.from.min(bar.to), bar.from.max(bar.to))) {
                return Err(format!(
                    "{name}: the same pair of points is listed twice; give each bar once (the mean of repeated calibrations, with its sigma)"
                ));
            }
            if let Some(id) = [bar.from, bar.to]
                .into_iter()
                .find(|id| !seen.contains_key(id))
            {
                return Err(format!(
                    "{name}: point {id} is not one of the target's points; list it (role \"free\" if it was not surveyed)"
                ));
            }
            if !(bar.length.is_finite() && bar.length > 0.0) {
                return Err(format!(
                    "{name}: length {} must be finite and > 0",
                    bar.length
                ));
            }
            if let Some(s) = bar.sigma {
                if !(s.is_finite() && s >= 0.0) {
                    return Err(format!("{name}: sigma {s} must be finite and >= 0"));
                }
            }
        }
        Ok(())
    }
}

/// The ArUco dictionaries a ChArUco spec may name (OpenCV's predefined dictionaries).
const ARUCO_DICTIONARIES: &[&str] = &[
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
];

/// Parses a target spec a user can type: `chessboard:COLSxROWS:SQUARE` (inner corners),
/// `circles:COLSxROWS:SPACING[:RADIUS]` (circle centres; the radius matters only for rendering
/// and defaults to a quarter of the spacing), `acircles:COLSxROWS:SPACING[:RADIUS]` (OpenCV's
/// asymmetric grid, COLS circles per row, rows SPACING apart; radius default 0.35 SPACING),
/// `charuco:SQUARESxSQUARES:SQUARE:MARKER:DICTIONARY` (squares, not inner corners, e.g.
/// `charuco:5x7:40mm:20mm:DICT_6X6_250`) or `aprilgrid:COLSxROWS:TAG_SIZE:SPACING_RATIO`.
/// Lengths may carry a unit, `mm` or `m`
/// (`chessboard:9x6:25mm`); without one they are millimetres. Returns the geometry and the
/// units; the error says what is wrong and shows the syntax.
pub fn parse_target_spec(spec: &str) -> Result<(TargetGeometry, String), String> {
    let syntax = "use chessboard:COLSxROWS:SQUARE (e.g. chessboard:9x6:25mm), circles:COLSxROWS:SPACING[:RADIUS] (e.g. circles:7x5:30mm:8mm), acircles:COLSxROWS:SPACING[:RADIUS] (e.g. acircles:4x11:20mm), charuco:SQUARESxSQUARES:SQUARE:MARKER:DICTIONARY (e.g. charuco:5x7:40mm:20mm:DICT_6X6_250) or aprilgrid:COLSxROWS:TAG_SIZE:SPACING_RATIO (e.g. aprilgrid:6x6:88mm:0.3)";
    let parts: Vec<&str> = spec.trim().split(':').collect();
    let grid = |s: &str| -> Result<(u32, u32), String> {
        let (c, r) = s.split_once('x').ok_or_else(|| {
            format!("target \"{spec}\": grid \"{s}\" should look like 9x6; {syntax}")
        })?;
        // Sizes too large for a u32 saturate; the geometry's check then names the limit.
        let n = |t: &str| {
            t.parse::<u128>()
                .ok()
                .filter(|v| *v >= 2)
                .map(|v| u32::try_from(v).unwrap_or(u32::MAX))
                .ok_or_else(|| format!("target \"{spec}\": \"{t}\" must be a whole number >= 2"))
        };
        Ok((n(c)?, n(r)?))
    };
    let mut units: Option<&'static str> = None;
    let mut length = |s: &str| -> Result<f64, String> {
        let (number, unit) = if let Some(n) = s.strip_suffix("mm") {
            (n, "mm")
        } else if let Some(n) = s.strip_suffix('m') {
            (n, "m")
        } else {
            (s, "mm")
        };
        if units.is_some_and(|u| u != unit) {
            return Err(format!(
                "target \"{spec}\": mixed units; give every length in mm or every length in m"
            ));
        }
        units = Some(unit);
        number
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v > 0.0)
            .ok_or_else(|| format!("target \"{spec}\": \"{s}\" is not a positive length"))
    };
    let geometry = match parts.as_slice() {
        ["chessboard", g, square] => {
            let (cols, rows) = grid(g)?;
            TargetGeometry::Chessboard {
                cols,
                rows,
                square: length(square)?,
            }
        }
        ["circles", g, spacing, rest @ ..] if rest.len() <= 1 => {
            let (cols, rows) = grid(g)?;
            let spacing = length(spacing)?;
            let radius = match rest.first() {
                Some(r) => length(r)?,
                None => 0.25 * spacing,
            };
            TargetGeometry::CircleGrid {
                cols,
                rows,
                spacing,
                radius,
            }
        }
        ["acircles", g, spacing, rest @ ..] if rest.len() <= 1 => {
            let (cols, rows) = grid(g)?;
            let spacing = length(spacing)?;
            let radius = match rest.first() {
                Some(r) => length(r)?,
                None => 0.35 * spacing,
            };
            // Nearest neighbours are sqrt(2) spacing apart (diagonal).
            if 2.0 * radius >= std::f64::consts::SQRT_2 * spacing {
                return Err(format!(
                    "target \"{spec}\": circles of radius {radius} overlap at spacing {spacing} (neighbours are sqrt(2) x spacing apart)"
                ));
            }
            TargetGeometry::AsymmetricCircleGrid {
                cols,
                rows,
                spacing,
                radius,
            }
        }
        ["charuco", g, square, marker, dictionary] => {
            let (squares_x, squares_y) = grid(g)?;
            let (square, marker) = (length(square)?, length(marker)?);
            if marker >= square {
                return Err(format!(
                    "target \"{spec}\": the marker ({marker}) must be smaller than the square ({square})"
                ));
            }
            let upper = dictionary.trim().to_ascii_uppercase();
            let name = if upper.starts_with("DICT_") {
                upper
            } else {
                format!("DICT_{upper}")
            };
            if !ARUCO_DICTIONARIES.contains(&name.as_str()) {
                return Err(format!(
                    "target \"{spec}\": unknown ArUco dictionary \"{dictionary}\"; use one of {}",
                    ARUCO_DICTIONARIES.join(", ")
                ));
            }
            TargetGeometry::Charuco {
                squares_x,
                squares_y,
                square,
                marker,
                dictionary: name,
            }
        }
        ["aprilgrid", g, tag_size, ratio] => {
            let (cols, rows) = grid(g)?;
            let spacing_ratio = ratio
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| {
                    format!(
                        "target \"{spec}\": spacing ratio \"{ratio}\" must be a positive number"
                    )
                })?;
            TargetGeometry::AprilGrid {
                cols,
                rows,
                tag_size: length(tag_size)?,
                spacing_ratio,
            }
        }
        _ => return Err(format!("unknown target \"{spec}\": {syntax}")),
    };
    geometry
        .validate()
        .map_err(|e| format!("target \"{spec}\": {e}"))?;
    Ok((geometry, units.unwrap_or("mm").to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_bars_read_back_and_are_checked() {
        let point = |id| TargetPoint {
            id,
            xyz: [0.0; 3],
            sigma: None,
            role: PointRole::Free,
        };
        let bar = ScaleBar {
            from: 1,
            to: 2,
            length: 1500.0,
            sigma: Some(0.01),
        };
        let mut field = TargetField {
            units: "mm".into(),
            geometry: TargetGeometry::Field3d,
            points: vec![point(1), point(2)],
            scale_bars: vec![bar],
        };
        field.validate().unwrap();
        let text = serde_json::to_string(&field).unwrap();
        assert!(text.contains("\"scale_bars\""));
        assert_eq!(serde_json::from_str::<TargetField>(&text).unwrap(), field);
        // A target file without bars has none.
        let bare = text.replace(
            r#","scale_bars":[{"from":1,"to":2,"length":1500.0,"sigma":0.01}]"#,
            "",
        );
        assert!(serde_json::from_str::<TargetField>(&bare)
            .unwrap()
            .scale_bars
            .is_empty());
        for (change, needle) in [
            (ScaleBar { to: 1, ..bar }, "same point"),
            (
                ScaleBar { to: 7, ..bar },
                "point 7 is not one of the target's points",
            ),
            (
                ScaleBar {
                    length: -1.0,
                    ..bar
                },
                "must be finite and > 0",
            ),
            (
                ScaleBar {
                    sigma: Some(f64::NAN),
                    ..bar
                },
                "sigma NaN",
            ),
        ] {
            field.scale_bars = vec![change];
            let e = field.validate().unwrap_err();
            assert!(e.contains("scale bar 1") && e.contains(needle), "{e}");
        }
        // The same pair twice, in either direction.
        field.scale_bars = vec![
            bar,
            ScaleBar {
                from: 2,
                to: 1,
                ..bar
            },
        ];
        let e = field.validate().unwrap_err();
        assert!(
            e.contains("scale bar 2") && e.contains("listed twice"),
            "{e}"
        );
    }

    #[test]
    fn asymmetric_and_charuco_specs_parse_and_place_points() {
        let (g, _) = parse_target_spec("acircles:4x11:20mm").unwrap();
        assert_eq!(g.num_points(), 44);
        // Row 1 is shifted by one spacing; in-row neighbours are two spacings apart.
        assert_eq!(g.point_in_board(4 + 1), Some([60.0, 20.0, 0.0]));
        assert_eq!(g.point_in_board(44), None);
        let (g, units) = parse_target_spec("charuco:5x7:0.04m:0.02m:dict_6x6_250").unwrap();
        assert_eq!(units, "m");
        assert_eq!(
            g,
            TargetGeometry::Charuco {
                squares_x: 5,
                squares_y: 7,
                square: 0.04,
                marker: 0.02,
                dictionary: "DICT_6X6_250".into()
            }
        );
        // 4 x 6 inner corners; corner 5 is column 1 of row 1.
        assert_eq!(g.num_points(), 24);
        let p = g.point_in_board(5).unwrap();
        assert!((p[0] - 0.04).abs() < 1e-15 && (p[1] - 0.04).abs() < 1e-15);
        assert_eq!(g.point_in_board(24), None);
    }

    #[test]
    fn target_specs_parse_with_units() {
        assert_eq!(
            parse_target_spec("chessboard:9x6:25mm").unwrap(),
            (
                TargetGeometry::Chessboard {
                    cols: 9,
                    rows: 6,
                    square: 25.0
                },
                "mm".into()
            )
        );
        assert_eq!(parse_target_spec("chessboard:9x6:0.025m").unwrap().1, "m");
        let (g, _) = parse_target_spec("circles:7x5:30").unwrap();
        assert_eq!(
            g,
            TargetGeometry::CircleGrid {
                cols: 7,
                rows: 5,
                spacing: 30.0,
                radius: 7.5
            }
        );
        let (g, units) = parse_target_spec("aprilgrid:6x6:0.088m:0.3").unwrap();
        assert_eq!(units, "m");
        // Tag 7 is at column 1, row 1; its corner 2 is one tag side up and right of its origin.
        let p = g.point_in_board(4 * 7 + 2).unwrap();
        assert!(
            (p[0] - (0.088 * 1.3 + 0.088)).abs() < 1e-12
                && (p[1] - (0.088 * 1.3 + 0.088)).abs() < 1e-12
        );
        assert_eq!(g.point_in_board(144), None);
        for bad in [
            "hex:3x3:1",
            "chessboard:9:25",
            "chessboard:1x6:25",
            "chessboard:9x6:-2",
            "circles:7x5:30mm:0.01m",
            "chessboard:9x6:abc",
            "acircles:4x11:20mm:15mm",
            "charuco:5x7:40mm:40mm:DICT_6X6_250",
            "charuco:5x7:40mm:20mm:DICT_9X9_9",
            "charuco:5x7:40mm:20mm",
        ] {
            let err = parse_target_spec(bad).unwrap_err();
            assert!(err.contains(bad), "{bad}: {err}");
        }
    }
}
