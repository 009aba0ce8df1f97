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
    /// Points in 3D, e.g. a photogrammetric test field.
    Field3d,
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
    let syntax = "use chessboard:COLSxROWS:SQUARE (e.g. chessboard:9x6:25mm) or circles:COLSxROWS:SPACING[:RADIUS] (e.g. circles:7x5:30mm:8mm)";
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
