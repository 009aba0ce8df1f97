use collinear_io::{PointRole, TargetField, TargetGeometry, TargetPoint};
use serde::{Deserialize, Serialize};

use crate::{Result, SimError};

/// Non-flatness of a board, as mrcal models it: a bowl (or dome) along each axis,
/// `dz = x_sag * (1 - xr^2) + y_sag * (1 - yr^2)` with `xr`, `yr` in [-1, 1] across the span of the
/// points. `dz` is along the board's +z (away from a camera that faces it); units of the board.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BoardWarp {
    pub x_sag: f64,
    pub y_sag: f64,
}

impl BoardWarp {
    /// Height of the warped board at board coordinates (x, y), for points spanning
    /// [0, span_x] x [0, span_y].
    pub fn dz(&self, x: f64, y: f64, span_x: f64, span_y: f64) -> f64 {
        let xr = if span_x > 0.0 {
            2.0 * x / span_x - 1.0
        } else {
            0.0
        };
        let yr = if span_y > 0.0 {
            2.0 * y / span_y - 1.0
        } else {
            0.0
        };
        self.x_sag * (1.0 - xr * xr) + self.y_sag * (1.0 - yr * yr)
    }
}

/// The nominal (flat) target of a planar board: its points in id order, in the board frame
/// (z = 0; see [`TargetGeometry::point_in_board`] for each kind's ids and coordinates).
pub fn board_target(geometry: &TargetGeometry, units: &str) -> Result<TargetField> {
    if !matches!(geometry, TargetGeometry::AprilGrid { .. }) {
        board_grid(geometry)?;
    }
    let points: Vec<TargetPoint> = (0..geometry.num_points())
        .filter_map(|id| {
            Some(TargetPoint {
                id,
                xyz: geometry.point_in_board(id)?,
                sigma: None,
                role: PointRole::Free,
            })
        })
        .collect();
    if points.is_empty() {
        return Err(SimError::InvalidSpec("the target has no points".into()));
    }
    Ok(TargetField {
        units: units.to_string(),
        geometry: geometry.clone(),
        points,
        scale_bars: Vec::new(),
    })
}

/// (cols, rows, pitch) of a planar board, validated.
pub(crate) fn board_grid(geometry: &TargetGeometry) -> Result<(u32, u32, f64)> {
    let (cols, rows, pitch) = match *geometry {
        TargetGeometry::Chessboard { cols, rows, square } => (cols, rows, square),
        TargetGeometry::CircleGrid {
            cols,
            rows,
            spacing,
            radius,
        } => {
            if !(radius > 0.0 && 2.0 * radius < spacing) {
                return Err(SimError::InvalidSpec(format!(
                    "circle radius {radius} must be positive and less than half the spacing {spacing}"
                )));
            }
            (cols, rows, spacing)
        }
        // The points of an asymmetric grid lie on a lattice of pitch `spacing` with 2 cols
        // columns (every other one used per row).
        TargetGeometry::AsymmetricCircleGrid {
            cols,
            rows,
            spacing,
            radius,
        } => {
            if !(radius > 0.0 && 2.0 * radius < std::f64::consts::SQRT_2 * spacing) {
                return Err(SimError::InvalidSpec(format!(
                    "circle radius {radius} must be positive and less than sqrt(2)/2 of the spacing {spacing}"
                )));
            }
            (cols.saturating_mul(2), rows, spacing)
        }
        TargetGeometry::Charuco {
            squares_x,
            squares_y,
            square,
            marker,
            ..
        } => {
            if !(marker > 0.0 && marker < square) {
                return Err(SimError::InvalidSpec(format!(
                    "the ChArUco marker side {marker} must be positive and less than the square {square}"
                )));
            }
            (squares_x.saturating_sub(1), squares_y.saturating_sub(1), square)
        }
        TargetGeometry::AprilGrid { .. } => {
            return Err(SimError::InvalidSpec(
                "simulating and rendering AprilGrids is not supported yet; use a chessboard or circle grid".into(),
            ))
        }
        TargetGeometry::Field3d | TargetGeometry::DotField { .. } => {
            return Err(SimError::InvalidSpec(
                "a planar board is needed here, not a 3D field".into(),
            ))
        }
    };
    if cols < 2 || rows < 2 {
        return Err(SimError::InvalidSpec(format!(
            "a board needs at least 2 x 2 points, got {cols} x {rows}"
        )));
    }
    if !(pitch.is_finite() && pitch > 0.0) {
        return Err(SimError::InvalidSpec(format!(
            "the board's square size / spacing must be positive, got {pitch}"
        )));
    }
    Ok((cols, rows, pitch))
}

/// The printed board's outline in board coordinates (x_min, y_min, x_max, y_max): one pitch of
/// pattern plus one pitch of white border beyond the outer points.
pub(crate) fn board_outline(cols: u32, rows: u32, pitch: f64) -> [f64; 4] {
    let margin = 2.0 * pitch;
    [
        -margin,
        -margin,
        f64::from(cols - 1) * pitch + margin,
        f64::from(rows - 1) * pitch + margin,
    ]
}
