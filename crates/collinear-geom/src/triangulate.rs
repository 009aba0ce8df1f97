//! Triangulation of a world point from two or more calibrated views.
//!
//! Each view is a pose `cam_from_world` and the point's normalised image coordinates
//! `(x/z, y/z)` in that camera. For a pinhole camera these are `((u - cx)/fx, (v - cy)/fy)`, so
//! the normalised-plane reprojection error minimised by [`triangulate_refined`] is the pixel
//! reprojection error divided by the focal length; users with distorted lenses unproject the
//! pixels with the lens model first. The returned point is in world units.

use nalgebra::{DMatrix, DVector, Matrix2x3, Vector2, Vector3};

use crate::error::{check_count, check_same_len, degenerate, non_finite, Result};
use crate::linalg::{all_finite, check_finite_points2, null_vector};
use crate::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use crate::transform::Rigid3;

/// Smallest parallax angle (radians) between any two viewing rays that triangulation accepts:
/// the relative depth error is about `sigma / parallax` (`sigma` in normalised units), so below
/// 1 mrad even 0.1 px of noise at a 1000 px focal length gives a depth uncertain by more than 10%.
pub const MIN_PARALLAX_RAD: f64 = 1e-3;

fn check_views(cams_from_world: &[Rigid3], normalized: &[Vector2<f64>]) -> Result<()> {
    check_same_len(
        cams_from_world.len(),
        normalized.len(),
        "poses and image points",
    )?;
    check_count(cams_from_world.len(), 2)?;
    check_finite_points2(normalized, "normalised image points")?;
    let poses_finite = cams_from_world
        .iter()
        .all(|c| all_finite(c.rotation.iter()) && all_finite(c.translation.iter()));
    if !poses_finite {
        return Err(non_finite("camera poses"));
    }
    check_parallax(cams_from_world, normalized)
}

/// The largest angle between two viewing rays (world directions of the observations).
fn max_parallax(cams_from_world: &[Rigid3], normalized: &[Vector2<f64>]) -> f64 {
    let rays: Vec<Vector3<f64>> = cams_from_world
        .iter()
        .zip(normalized)
        .map(|(c, q)| (c.rotation.transpose() * Vector3::new(q.x, q.y, 1.0)).normalize())
        .collect();
    let mut best: f64 = 0.0;
    for (i, a) in rays.iter().enumerate() {
        for b in rays.iter().skip(i + 1) {
            best = best.max(a.cross(b).norm().atan2(a.dot(b)));
        }
    }
    best
}

fn check_parallax(cams_from_world: &[Rigid3], normalized: &[Vector2<f64>]) -> Result<()> {
    let parallax = max_parallax(cams_from_world, normalized);
    if parallax < MIN_PARALLAX_RAD {
        return Err(degenerate(format!(
            "largest parallax between viewing rays is {:.3e} rad ({:.4} deg), below {:.0e} rad: \
             the point is too far for the baseline; add views with a wider baseline",
            parallax,
            parallax.to_degrees(),
            MIN_PARALLAX_RAD
        )));
    }
    Ok(())
}

fn check_in_front(cams_from_world: &[Rigid3], p_in_world: &Vector3<f64>) -> Result<()> {
    for (i, cam) in cams_from_world.iter().enumerate() {
        let depth = cam.apply(p_in_world).z;
        if !(depth.is_finite() && depth > 0.0) {
            return Err(degenerate(format!(
                "triangulated point is behind camera {i} (depth {depth:e}); the \
                 correspondences or poses are inconsistent"
            )));
        }
    }
    Ok(())
}

/// Linear (homogeneous DLT) triangulation: the point minimising the algebraic error of
/// `x * (P3 . X) - P1 . X` and `y * (P3 . X) - P2 . X` over all views, with each row scaled to
/// unit norm and the world shifted and scaled to the cameras' centroid and spread for
/// conditioning.
///
/// Errors: fewer than 2 views, mismatched lengths, non-finite values, parallax below
/// [`MIN_PARALLAX_RAD`] (the message gives the angle), all camera centres equal, or a point
/// behind any camera.
pub fn triangulate_linear(
    cams_from_world: &[Rigid3],
    normalized: &[Vector2<f64>],
) -> Result<Vector3<f64>> {
    check_views(cams_from_world, normalized)?;
    let n = cams_from_world.len() as f64;
    let centres: Vec<Vector3<f64>> = cams_from_world.iter().map(Rigid3::center).collect();
    let centroid = centres.iter().fold(Vector3::zeros(), |a, c| a + c) / n;
    let spread = centres.iter().map(|c| (c - centroid).norm()).sum::<f64>() / n;
    if !(spread.is_finite() && spread > 0.0) {
        return Err(degenerate(
            "all views share one camera centre (zero baseline): depth is undetermined",
        ));
    }
    // With X = centroid + spread * X', R X + t = spread * (R X' + (R centroid + t) / spread).
    let mut a = DMatrix::zeros(2 * cams_from_world.len(), 4);
    for (i, (cam, q)) in cams_from_world.iter().zip(normalized).enumerate() {
        let t = (cam.rotation * centroid + cam.translation) / spread;
        let row = |k: usize| cam.rotation.row(k).transpose().push(t[k]);
        let rows = [row(0) - row(2) * q.x, row(1) - row(2) * q.y];
        for (j, r) in rows.iter().enumerate() {
            let norm = r.norm();
            let r = if norm > 0.0 { r / norm } else { *r };
            a.row_mut(2 * i + j).copy_from(&r.transpose());
        }
    }
    let (x, _) = null_vector(&a)?;
    let w = x[3];
    let xyz = Vector3::new(x[0], x[1], x[2]);
    if w.abs() <= 1e-12 * xyz.norm() || w == 0.0 {
        return Err(degenerate(
            "the triangulated point is at infinity: the rays are parallel",
        ));
    }
    let p = centroid + xyz * (spread / w);
    check_in_front(cams_from_world, &p)?;
    Ok(p)
}

struct TriangulationProblem<'a> {
    cams_from_world: &'a [Rigid3],
    normalized: &'a [Vector2<f64>],
}

impl LeastSquaresProblem for TriangulationProblem<'_> {
    fn num_params(&self) -> usize {
        3
    }
    fn num_residuals(&self) -> usize {
        2 * self.cams_from_world.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<()> {
        let p = Vector3::new(x[0], x[1], x[2]);
        for (i, (cam, q)) in self.cams_from_world.iter().zip(self.normalized).enumerate() {
            let c = cam.apply(&p);
            if c.z <= 0.0 {
                return Err(degenerate("the point is behind a camera"));
            }
            let inv_z = 1.0 / c.z;
            let (u, v) = (c.x * inv_z, c.y * inv_z);
            residuals[2 * i] = u - q.x;
            residuals[2 * i + 1] = v - q.y;
            if let Some(jac) = jacobian.as_deref_mut() {
                let d_uv_d_c = Matrix2x3::new(inv_z, 0.0, -u * inv_z, 0.0, inv_z, -v * inv_z);
                jac.fixed_view_mut::<2, 3>(2 * i, 0)
                    .copy_from(&(d_uv_d_c * cam.rotation));
            }
        }
        Ok(())
    }
}

/// Triangulation minimising the normalised-plane reprojection error over all views by
/// Levenberg-Marquardt (the maximum-likelihood point for isotropic pixel noise with equal focal
/// lengths), starting from `initial` or, when `None`, from [`triangulate_linear`].
///
/// Errors as [`triangulate_linear`], and when the start or result is behind a camera.
pub fn triangulate_refined(
    cams_from_world: &[Rigid3],
    normalized: &[Vector2<f64>],
    initial: Option<Vector3<f64>>,
) -> Result<Vector3<f64>> {
    check_views(cams_from_world, normalized)?;
    let start = match initial {
        Some(p) if all_finite(p.iter()) => p,
        Some(_) => return Err(non_finite("initial point")),
        None => triangulate_linear(cams_from_world, normalized)?,
    };
    check_in_front(cams_from_world, &start)?;
    let problem = TriangulationProblem {
        cams_from_world,
        normalized,
    };
    let x0 = DVector::from_column_slice(start.as_slice());
    let summary = levenberg_marquardt(&problem, x0, &LmOptions::default())?;
    let p = Vector3::new(summary.x[0], summary.x[1], summary.x[2]);
    check_in_front(cams_from_world, &p)?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::finite_difference_jacobian;
    use crate::GeomError;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// Two cameras looking along world +z, the second displaced by baseline `b` along +x.
    fn stereo(b: f64) -> Vec<Rigid3> {
        vec![
            Rigid3::identity(),
            Rigid3::new(nalgebra::Matrix3::identity(), Vector3::new(-b, 0.0, 0.0)),
        ]
    }

    fn observe(cams: &[Rigid3], p: &Vector3<f64>) -> Vec<Vector2<f64>> {
        cams.iter()
            .map(|c| {
                let q = c.apply(p);
                q.xy() / q.z
            })
            .collect()
    }

    #[test]
    fn exact_observations_triangulate_exactly() {
        let cams = vec![
            Rigid3::look_at(
                &Vector3::new(-1.0, 0.0, -5.0),
                &Vector3::zeros(),
                &Vector3::new(0.0, -1.0, 0.0),
            )
            .unwrap(),
            Rigid3::look_at(
                &Vector3::new(1.5, 0.3, -4.0),
                &Vector3::zeros(),
                &Vector3::new(0.0, -1.0, 0.0),
            )
            .unwrap(),
            Rigid3::look_at(
                &Vector3::new(0.0, 2.0, -6.0),
                &Vector3::zeros(),
                &Vector3::new(0.0, -1.0, 0.0),
            )
            .unwrap(),
        ];
        let p = Vector3::new(0.2, -0.3, 0.4);
        let q = observe(&cams, &p);
        assert!((triangulate_linear(&cams, &q).unwrap() - p).amax() < 1e-10);
        assert!((triangulate_refined(&cams, &q, None).unwrap() - p).amax() < 1e-10);
        // Large world coordinates (mm, far from the origin) stay well conditioned.
        let offset = Vector3::new(1e5, -2e5, 3e4);
        // world_mm = (world + offset) * 1000, so t_mm = 1000 (t - R offset).
        let cams_mm: Vec<_> = cams
            .iter()
            .map(|c| Rigid3::new(c.rotation, (c.translation - c.rotation * offset) * 1000.0))
            .collect();
        let p_mm = (p + offset) * 1000.0;
        let q_mm = observe(&cams_mm, &p_mm);
        // Cancellation in R X + t with |X| ~ 2e8 mm at depth ~5e3 mm costs eps * 4e4 ~ 1e-11.
        assert!((q_mm[0] - q[0]).amax() < 1e-10);
        let est = triangulate_linear(&cams_mm, &q_mm).unwrap();
        assert!((est - p_mm).norm() < 1e-9 * p_mm.norm());
    }

    #[test]
    fn noisy_depth_error_matches_stereo_geometry() {
        let mut rng = StdRng::seed_from_u64(60);
        let (f_px, sigma_px, baseline) = (1000.0, 0.5, 0.5);
        let sigma = sigma_px / f_px;
        let noise = Normal::new(0.0, sigma).unwrap();
        let cams = stereo(baseline);
        for _ in 0..20 {
            let p = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(4.0..6.0),
            );
            let mut q = observe(&cams, &p);
            for v in &mut q {
                *v += Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
            }
            let est = triangulate_refined(&cams, &q, None).unwrap();
            // Depth from disparity d = x1 - x2 = B / Z, var(d) = 2 sigma^2, so
            // sigma_Z = sqrt(2) sigma Z^2 / B (= sqrt 2 * sigma_px Z^2 / (f B)); 4 sigma_Z bound.
            let sigma_z = 2f64.sqrt() * sigma * p.z * p.z / baseline;
            assert!(
                (est.z - p.z).abs() < 4.0 * sigma_z,
                "depth {} vs {} (sd {sigma_z})",
                est.z,
                p.z
            );
            // The linear estimate is near-ML for two well-separated views: same order of error.
            let lin = triangulate_linear(&cams, &q).unwrap();
            assert!((lin.z - p.z).abs() < 5.0 * sigma_z);
            // The refined point reprojects at least as well as the linear one.
            let cost = |x: &Vector3<f64>| -> f64 {
                observe(&cams, x)
                    .iter()
                    .zip(&q)
                    .map(|(a, b)| (a - b).norm_squared())
                    .sum()
            };
            assert!(cost(&est) <= cost(&lin) * (1.0 + 1e-9));
        }
    }

    #[test]
    fn stereo_depth_formula_matches_linearised_covariance() {
        // Cross-check of the bound above: at X = 0 the covariance sigma^2 (J^T J)^-1 of the
        // refined point has sd(Z) = sqrt(2) sigma Z^2 / B to first order.
        let cams = stereo(0.5);
        let p = Vector3::new(0.25, 0.0, 5.0);
        let q = observe(&cams, &p);
        let problem = TriangulationProblem {
            cams_from_world: &cams,
            normalized: &q,
        };
        let x = DVector::from_column_slice(p.as_slice());
        let mut r = DVector::zeros(4);
        let mut j = DMatrix::zeros(4, 3);
        problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        let cov = (j.transpose() * &j).try_inverse().unwrap();
        let sd_z = cov[(2, 2)].sqrt();
        let formula = 2f64.sqrt() * 25.0 / 0.5;
        assert!((sd_z / formula - 1.0).abs() < 0.01, "{sd_z} vs {formula}");
        let fd = finite_difference_jacobian(&problem, &x, 1e-6).unwrap();
        assert!((j - fd).amax() < 1e-9);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let cams = stereo(0.5);
        let p = Vector3::new(0.1, 0.2, 5.0);
        let q = observe(&cams, &p);
        assert!(matches!(
            triangulate_linear(&cams[..1], &q[..1]),
            Err(GeomError::TooFewPoints { needed: 2, got: 1 })
        ));
        assert!(matches!(
            triangulate_linear(&cams, &q[..1]),
            Err(GeomError::InvalidInput { .. })
        ));
        // A point 1 km away with a 0.5 m baseline: parallax 0.5 mrad.
        let far = observe(&cams, &Vector3::new(0.0, 0.0, 1000.0));
        let err = triangulate_linear(&cams, &far).unwrap_err();
        assert!(
            matches!(&err, GeomError::Degenerate { what } if what.contains("rad")),
            "{err}"
        );
        // Same centre: no parallax either.
        let same = vec![Rigid3::identity(), Rigid3::identity()];
        assert!(triangulate_linear(&same, &observe(&same, &p)).is_err());
        // Rays that meet behind the cameras.
        let behind = observe(&cams, &Vector3::new(0.1, 0.2, -5.0));
        assert!(matches!(
            triangulate_linear(&cams, &behind),
            Err(GeomError::Degenerate { .. })
        ));
        assert!(triangulate_refined(&cams, &q, Some(Vector3::new(f64::NAN, 0.0, 1.0))).is_err());
        assert!(triangulate_refined(&cams, &q, Some(Vector3::new(0.0, 0.0, -1.0))).is_err());
        let mut nan = q.clone();
        nan[0].x = f64::NAN;
        assert!(matches!(
            triangulate_linear(&cams, &nan),
            Err(GeomError::NonFinite { .. })
        ));
    }
}
