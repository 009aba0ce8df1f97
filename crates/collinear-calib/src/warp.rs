//! The board-warp unknown of a planar target: mrcal's parabolic warp,
//! dz = x_sag (1 - xr^2) + y_sag (1 - yr^2), with xr, yr in [-1, 1] across the span of the
//! target's points, so a sag of (s, s) lifts the board centre by 2 s and leaves the corners
//! where they are. dz is along the target frame's +z (the target's own axes, the frame of
//! `cam_from_target`), in the target's units; a positive sag bends the centre away from a camera
//! that sees the board's front (z = 0 plane, camera on -z).
//!
//! Two numbers absorb the usual non-flatness of a printed board on a stand (a bow along each
//! axis) at the price of two unknowns, against 3 per point for a free target
//! ([`crate::PscOptions::estimate_target`]).

use collinear_io::TargetField;
use nalgebra::Vector3;

/// A parabolic board warp over a planar target (module header): the two sags and the span they
/// are defined over.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardWarp {
    /// Sag along the target's x axis (the bow of each row), target units, along +z.
    pub x_sag: f64,
    /// Sag along the target's y axis, target units, along +z.
    pub y_sag: f64,
    /// Centre of the bounding box of the target points (x, y), target units.
    pub centre: [f64; 2],
    /// Half widths of that box (x, y), target units; both positive.
    pub half_span: [f64; 2],
}

impl BoardWarp {
    /// The flat (zero-sag) warp spanning `target`'s points, or `None` when the target is not a
    /// planar board in its z = 0 plane with extent along both x and y (a 3-D field or a single
    /// row of points has no such warp).
    pub fn flat_over(target: &TargetField) -> Option<BoardWarp> {
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        let mut max_abs_z = 0.0f64;
        for p in &target.points {
            for axis in 0..2 {
                min[axis] = min[axis].min(p.xyz[axis]);
                max[axis] = max[axis].max(p.xyz[axis]);
            }
            max_abs_z = max_abs_z.max(p.xyz[2].abs());
        }
        let half_span = [0.5 * (max[0] - min[0]), 0.5 * (max[1] - min[1])];
        // Printed boards have z = 0 exactly; anything above round-off is a 3-D target.
        let planar = max_abs_z <= 1e-9 * half_span[0].max(half_span[1]);
        let spans = half_span.iter().all(|h| h.is_finite() && *h > 0.0);
        (planar && spans).then_some(BoardWarp {
            x_sag: 0.0,
            y_sag: 0.0,
            centre: [0.5 * (max[0] + min[0]), 0.5 * (max[1] + min[1])],
            half_span,
        })
    }

    /// d dz / d (x_sag, y_sag) at a target point: (1 - xr^2, 1 - yr^2).
    pub fn basis(&self, p_in_target: &Vector3<f64>) -> [f64; 2] {
        let xr = (p_in_target.x - self.centre[0]) / self.half_span[0];
        let yr = (p_in_target.y - self.centre[1]) / self.half_span[1];
        [1.0 - xr * xr, 1.0 - yr * yr]
    }

    /// The warped position of a nominal target point: z raised by dz.
    pub fn apply(&self, p_in_target: &Vector3<f64>) -> Vector3<f64> {
        let [bx, by] = self.basis(p_in_target);
        p_in_target + Vector3::z() * (self.x_sag * bx + self.y_sag * by)
    }

    /// A copy of `target` with every point warped (same ids, order and roles).
    pub fn warped_target(&self, target: &TargetField) -> TargetField {
        let mut out = target.clone();
        for p in &mut out.points {
            let w = self.apply(&Vector3::from(p.xyz));
            p.xyz = [w.x, w.y, w.z];
        }
        out
    }
}

/// An estimated board warp with its precision (from sigma0^2 N^-1, marginal over the poses and
/// intrinsics).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardWarpEstimate {
    pub warp: BoardWarp,
    /// Standard deviations of x_sag and y_sag, target units.
    pub sigmas: [f64; 2],
    /// Correlation of x_sag and y_sag.
    pub correlation: f64,
}

impl BoardWarpEstimate {
    /// The Wald statistic of "these two independent estimates are of the same warp":
    /// d^T (C_a + C_b)^-1 d for d their difference; chi-square with 2 dof when both estimate one
    /// warp (infinite when the summed covariance is singular and d is not zero).
    pub fn difference_test_value(&self, other: &BoardWarpEstimate) -> f64 {
        let cov = |e: &BoardWarpEstimate| {
            let [sx, sy] = e.sigmas;
            [sx * sx, e.correlation * sx * sy, sy * sy]
        };
        let (a, b) = (cov(self), cov(other));
        let (cxx, cxy, cyy) = (a[0] + b[0], a[1] + b[1], a[2] + b[2]);
        let (dx, dy) = (
            self.warp.x_sag - other.warp.x_sag,
            self.warp.y_sag - other.warp.y_sag,
        );
        let det = cxx * cyy - cxy * cxy;
        let t = (cyy * dx * dx - 2.0 * cxy * dx * dy + cxx * dy * dy) / det;
        if t.is_finite() {
            t
        } else {
            f64::INFINITY
        }
    }

    /// The Wald statistic of "the board is flat": s^T C^-1 s for s = (x_sag, y_sag) and C their
    /// covariance; chi-square with 2 dof when the board is flat (infinite when C is singular
    /// and s is not zero).
    pub fn flatness_test_value(&self) -> f64 {
        let [sx, sy] = self.sigmas;
        let rho = self.correlation;
        let det = 1.0 - rho * rho;
        let (x, y) = (self.warp.x_sag / sx, self.warp.y_sag / sy);
        let t = (x * x - 2.0 * rho * x * y + y * y) / det;
        if t.is_finite() {
            t
        } else {
            f64::INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn difference_test_of_independent_estimates() {
        let estimate = |x_sag, y_sag, sigmas, correlation| BoardWarpEstimate {
            warp: BoardWarp {
                x_sag,
                y_sag,
                centre: [0.0, 0.0],
                half_span: [1.0, 1.0],
            },
            sigmas,
            correlation,
        };
        // Uncorrelated: the sum of the squared differences over the summed variances.
        let a = estimate(0.3, -0.1, [0.1, 0.2], 0.0);
        let b = estimate(0.0, 0.2, [0.2, 0.2], 0.0);
        let expected = 0.09 / 0.05 + 0.09 / 0.08;
        assert!((a.difference_test_value(&b) - expected).abs() < 1e-12);
        assert!((b.difference_test_value(&a) - expected).abs() < 1e-12);
        // Correlated: equals the flatness statistic of the difference with the summed covariance.
        let c = estimate(0.2, 0.1, [0.1, 0.1], 0.6);
        let d = estimate(0.0, 0.0, [0.1, 0.1], 0.6);
        let summed = estimate(0.2, 0.1, [0.1 * 2f64.sqrt(), 0.1 * 2f64.sqrt()], 0.6);
        assert!((c.difference_test_value(&d) - summed.flatness_test_value()).abs() < 1e-9);
        assert_eq!(a.difference_test_value(&a), 0.0);
    }
    use collinear_io::TargetGeometry;

    fn grid(z: f64) -> TargetField {
        let board = TargetGeometry::Chessboard {
            cols: 5,
            rows: 4,
            square: 30.0,
        };
        let mut target = collinear_sim::board_target(&board, "mm").unwrap();
        for p in &mut target.points {
            p.xyz[2] = z;
        }
        target
    }

    /// The span matches mrcal's (and collinear-sim's) convention: zero at the extreme points,
    /// x_sag + y_sag at the centre.
    #[test]
    fn warp_is_zero_at_the_corners_and_the_sum_of_sags_at_the_centre() {
        let mut warp = BoardWarp::flat_over(&grid(0.0)).unwrap();
        assert_eq!(warp.centre, [60.0, 45.0]);
        assert_eq!(warp.half_span, [60.0, 45.0]);
        warp.x_sag = 0.4;
        warp.y_sag = 0.7;
        assert!(warp.apply(&Vector3::new(0.0, 0.0, 0.0)).z.abs() < 1e-15);
        assert!(warp.apply(&Vector3::new(120.0, 90.0, 0.0)).z.abs() < 1e-15);
        assert!((warp.apply(&Vector3::new(60.0, 45.0, 0.0)).z - 1.1).abs() < 1e-15);
        // Along the x centre line only y_sag's bow remains at the edge.
        assert!((warp.apply(&Vector3::new(60.0, 0.0, 0.0)).z - 0.4).abs() < 1e-15);
    }

    #[test]
    fn a_3d_target_has_no_board_warp() {
        assert!(BoardWarp::flat_over(&grid(5.0)).is_none());
    }

    #[test]
    fn flatness_test_is_the_chi_square_of_independent_t_values() {
        let warp = BoardWarp {
            x_sag: 0.3,
            y_sag: -0.4,
            ..BoardWarp::flat_over(&grid(0.0)).unwrap()
        };
        let estimate = BoardWarpEstimate {
            warp,
            sigmas: [0.1, 0.1],
            correlation: 0.0,
        };
        assert!((estimate.flatness_test_value() - 25.0).abs() < 1e-12);
    }
}
