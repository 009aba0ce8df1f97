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
