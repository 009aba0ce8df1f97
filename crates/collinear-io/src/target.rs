use serde::{Deserialize, Serialize};

use crate::JsonDocument;

/// The object-space points the images measure: a planar board or a 3D field, in `units`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetField {
    /// Units of the coordinates ("mm" or "m").
    pub units: String,
    pub geometry: TargetGeometry,
    pub points: Vec<TargetPoint>,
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
}

impl TargetGeometry {
    /// Number of points of a planar board (0 for a 3D field, whose points are listed).
    pub fn num_points(&self) -> u32 {
        match *self {
            TargetGeometry::Chessboard { cols, rows, .. }
            | TargetGeometry::CircleGrid { cols, rows, .. } => cols.saturating_mul(rows),
            TargetGeometry::AprilGrid { cols, rows, .. } => {
                cols.saturating_mul(rows).saturating_mul(4)
            }
            TargetGeometry::Field3d => 0,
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
            TargetGeometry::Field3d => None,
        }
    }
}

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
    /// The point with this id.
    pub fn point(&self, id: u32) -> Option<&TargetPoint> {
        self.points.iter().find(|p| p.id == id)
    }

    /// Checks unique ids and finite coordinates; the message names the point.
    pub fn validate(&self) -> Result<(), String> {
        let mut seen = std::collections::HashSet::new();
        for p in &self.points {
            if !p.xyz.iter().all(|c| c.is_finite()) {
                return Err(format!("target point {}: coordinates are not finite", p.id));
            }
            if !seen.insert(p.id) {
                return Err(format!("target point {} is listed twice", p.id));
            }
        }
        Ok(())
    }
}

/// Parses a target spec a user can type: `chessboard:COLSxROWS:SQUARE` (inner corners) or
/// `circles:COLSxROWS:SPACING[:RADIUS]` (circle centres; the radius matters only for rendering
/// and defaults to a quarter of the spacing). Lengths may carry a unit, `mm` or `m`
/// (`chessboard:9x6:25mm`); without one they are millimetres. Returns the geometry and the
/// units; the error says what is wrong and shows the syntax.
pub fn parse_target_spec(spec: &str) -> Result<(TargetGeometry, String), String> {
    let syntax = "use chessboard:COLSxROWS:SQUARE (e.g. chessboard:9x6:25mm), circles:COLSxROWS:SPACING[:RADIUS] (e.g. circles:7x5:30mm:8mm) or aprilgrid:COLSxROWS:TAG_SIZE:SPACING_RATIO (e.g. aprilgrid:6x6:88mm:0.3)";
    let parts: Vec<&str> = spec.trim().split(':').collect();
    let grid = |s: &str| -> Result<(u32, u32), String> {
        let (c, r) = s.split_once('x').ok_or_else(|| {
            format!("target \"{spec}\": grid \"{s}\" should look like 9x6; {syntax}")
        })?;
        let n = |t: &str| {
            t.parse::<u32>()
                .ok()
                .filter(|v| *v >= 2)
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
    Ok((geometry, units.unwrap_or("mm").to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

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
        ] {
            let err = parse_target_spec(bad).unwrap_err();
            assert!(err.contains(bad), "{bad}: {err}");
        }
    }
}
