//! Perspective-n-point: the pose `cam_from_world` of a calibrated camera from world points and
//! their normalised image coordinates.
//!
//! Inputs are normalised image coordinates `(x/z, y/z)` in the camera frame (x right, y down, z
//! forward): for a pinhole camera `((u - cx)/fx, (v - cy)/fy)`; with a distorted lens,
//! unproject the pixels with the lens model first. The cost minimised is the squared
//! reprojection error on the normalised plane, which is the pixel error divided by the focal
//! length.
//!
//! Initialisation: [EPnP](mod@crate::epnp) for every set of 4 or more points, coplanar or not,
//! and in addition, for coplanar points (a calibration board), the homography between the
//! board plane and the image, `H ~ [r1 r2 t]`, and for non-coplanar sets of 6 or more points
//! the DLT with `K = I` (sets of 4 or 5 non-coplanar points also try the homography of their
//! best-fitting plane). Every candidate is refined by Levenberg-Marquardt and the one with the
//! lowest cost is kept, so adding EPnP can only lower the cost reached. EPnP is what makes 4
//! or 5 points far from coplanar work: the plane-fit start alone often converges to a wrong
//! pose there.
//!
use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};

use crate::epnp::epnp_candidates;
use crate::error::{check_count, check_same_len, degenerate, Result};
use crate::homography::estimate_homography;
use crate::linalg::{check_finite_points2, check_finite_points3, svd3};
use crate::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use crate::ransac::{ransac, Estimator, RansacOptions};
use crate::resection::dlt_projection_matrix;
use crate::rotation::{nearest_rotation, rotate_point_with_jacobians};
use crate::transform::Rigid3;

/// Above this ratio, 6 or more points are non-planar enough for a well-conditioned DLT.
const DLT_RATIO: f64 = 0.05;

fn check_inputs(p_in_world: &[Vector3<f64>], normalized: &[Vector2<f64>]) -> Result<()> {
    check_same_len(
        p_in_world.len(),
        normalized.len(),
        "world points and image points",
    )?;
    check_count(p_in_world.len(), 4)?;
    check_finite_points3(p_in_world, "world points")?;
    check_finite_points2(normalized, "normalised image points")
}

/// Principal frame of the world points: `plane_from_world` (rows = principal axes, the last
/// one the plane normal) and the spread along each axis.
fn principal_frame(p_in_world: &[Vector3<f64>]) -> Result<(Rigid3, Vector3<f64>)> {
    let n = p_in_world.len() as f64;
    let centroid = p_in_world.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let scatter = p_in_world.iter().fold(Matrix3::zeros(), |acc, p| {
        let d = p - centroid;
        acc + d * d.transpose()
    });
    let (u, s, _) = svd3(&scatter)?;
    let spread = s.map(|v| (v.max(0.0) / n).sqrt());
    if spread[1] <= 1e-9 * spread[0] || spread[0] == 0.0 {
        return Err(degenerate(
            "world points are collinear (or coincide): the rotation about their line is \
             undetermined; use points spread over a plane or a volume",
        ));
    }
    let a1: Vector3<f64> = u.column(0).into();
    let a2: Vector3<f64> = u.column(1).into();
    let rotation = Matrix3::from_rows(&[a1.transpose(), a2.transpose(), a1.cross(&a2).transpose()]);
    Ok((Rigid3::new(rotation, -(rotation * centroid)), spread))
}

/// Pose from the homography between the (best-fit) plane of the points and the image.
fn init_from_plane(
    plane_from_world: &Rigid3,
    p_in_world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
) -> Result<Rigid3> {
    let in_plane: Vec<Vector2<f64>> = p_in_world
        .iter()
        .map(|p| plane_from_world.apply(p).xy())
        .collect();
    let h = estimate_homography(&in_plane, normalized)?;
    let (h1, h2, h3): (Vector3<f64>, Vector3<f64>, Vector3<f64>) =
        (h.column(0).into(), h.column(1).into(), h.column(2).into());
    // H = lambda [r1 r2 t]; the sign makes the plane's centre (t) lie in front of the camera.
    let mut lambda = 2.0 / (h1.norm() + h2.norm());
    if h3.z * lambda < 0.0 {
        lambda = -lambda;
    }
    let (r1, r2) = (h1 * lambda, h2 * lambda);
    let rotation = nearest_rotation(&Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]))?;
    let cam_from_plane = Rigid3::new(rotation, h3 * lambda);
    Ok(cam_from_plane.compose(plane_from_world))
}

/// Pose from the DLT projection matrix with `K = I`: `P ~ [R | t]`.
fn init_from_dlt(p_in_world: &[Vector3<f64>], normalized: &[Vector2<f64>]) -> Result<Rigid3> {
    let p = dlt_projection_matrix(p_in_world, normalized)?;
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into();
    let (_, s, _) = svd3(&m)?;
    let scale = s.mean();
    if !(scale.is_finite() && scale > 0.0) {
        return Err(degenerate("DLT gave a singular rotation block"));
    }
    let rotation = nearest_rotation(&(m / scale))?;
    let translation: Vector3<f64> = p.column(3).into();
    Ok(Rigid3::new(rotation, translation / scale))
}

/// Normalised reprojection error of world points under the pose `(r, t)` (angle-axis, translation).
struct PnpProblem<'a> {
    p_in_world: &'a [Vector3<f64>],
    normalized: &'a [Vector2<f64>],
}

fn pose_from_params(x: &DVector<f64>) -> Rigid3 {
    Rigid3::from_angle_axis(
        &Vector3::new(x[0], x[1], x[2]),
        &Vector3::new(x[3], x[4], x[5]),
    )
}

fn params_from_pose(pose: &Rigid3) -> DVector<f64> {
    let r = pose.angle_axis();
    DVector::from_vec(vec![
        r.x,
        r.y,
        r.z,
        pose.translation.x,
        pose.translation.y,
        pose.translation.z,
    ])
}

impl LeastSquaresProblem for PnpProblem<'_> {
    fn num_params(&self) -> usize {
        6
    }
    fn num_residuals(&self) -> usize {
        2 * self.p_in_world.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<()> {
        let r = Vector3::new(x[0], x[1], x[2]);
        let t = Vector3::new(x[3], x[4], x[5]);
        for (i, (p, q)) in self.p_in_world.iter().zip(self.normalized).enumerate() {
            let (rp, d_rp_d_r, _) = rotate_point_with_jacobians(&r, p);
            let c = rp + t;
            if c.z <= 0.0 {
                return Err(degenerate("a point is behind the camera"));
            }
            let inv_z = 1.0 / c.z;
            let (u, v) = (c.x * inv_z, c.y * inv_z);
            residuals[2 * i] = u - q.x;
            residuals[2 * i + 1] = v - q.y;
            let Some(jac) = jacobian.as_deref_mut() else {
                continue;
            };
            // d(u, v)/d(c) = [[1/z, 0, -u/z], [0, 1/z, -v/z]]; d(c)/d(r) from Rodrigues, d(c)/d(t) = I.
            let d_uv_d_c = nalgebra::Matrix2x3::new(inv_z, 0.0, -u * inv_z, 0.0, inv_z, -v * inv_z);
            let d_uv_d_r = d_uv_d_c * d_rp_d_r;
            jac.fixed_view_mut::<2, 3>(2 * i, 0).copy_from(&d_uv_d_r);
            jac.fixed_view_mut::<2, 3>(2 * i, 3).copy_from(&d_uv_d_c);
        }
        Ok(())
    }
}

/// Refines `initial` (`cam_from_world`) by Levenberg-Marquardt on the normalised reprojection
/// error; returns the refined pose and its cost `0.5 * sum |residual|^2`.
///
/// Errors: invalid inputs as for [`solve_pnp`], or a point behind the camera at `initial`.
pub fn refine_pnp(
    p_in_world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
    initial: &Rigid3,
) -> Result<(Rigid3, f64)> {
    check_inputs(p_in_world, normalized)?;
    let problem = PnpProblem {
        p_in_world,
        normalized,
    };
    let summary = levenberg_marquardt(&problem, params_from_pose(initial), &LmOptions::default())?;
    Ok((pose_from_params(&summary.x), summary.final_cost))
}

/// The pose `cam_from_world` from at least 4 world points and their normalised image
/// coordinates, coplanar or not (see the module documentation for the method and its limits).
///
/// Errors: fewer than 4 points, mismatched lengths, non-finite values, collinear world points,
/// or no initialisation that puts all points in front of the camera.
pub fn solve_pnp(p_in_world: &[Vector3<f64>], normalized: &[Vector2<f64>]) -> Result<Rigid3> {
    check_inputs(p_in_world, normalized)?;
    let (plane_from_world, spread) = principal_frame(p_in_world)?;
    // EPnP gives up to a dozen distinct poses (see `epnp_candidates`); each is refined, since
    // the one nearest the optimum is not always the one whose linear estimate fits best.
    let mut candidates: Vec<Result<Rigid3>> = match epnp_candidates(p_in_world, normalized) {
        Ok(poses) => poses.into_iter().map(Ok).collect(),
        Err(e) => vec![Err(e)],
    };
    if p_in_world.len() >= 6 && spread[2] > DLT_RATIO * spread[0] {
        candidates.push(init_from_dlt(p_in_world, normalized));
    }
    let dlt_failed = p_in_world.len() >= 6
        && spread[2] > DLT_RATIO * spread[0]
        && candidates.last().is_some_and(|c| c.is_err());
    if spread[2] <= DLT_RATIO * spread[0] || p_in_world.len() < 6 || dlt_failed {
        candidates.push(init_from_plane(&plane_from_world, p_in_world, normalized));
    }
    let mut best: Option<(Rigid3, f64)> = None;
    let mut last_error = None;
    for init in candidates {
        match init.and_then(|pose| refine_pnp(p_in_world, normalized, &pose)) {
            Ok((pose, cost)) => {
                if best.is_none_or(|(_, c)| cost < c) {
                    best = Some((pose, cost));
                }
            }
            Err(e) => last_error = Some(e),
        }
    }
    match (best, last_error) {
        (Some((pose, _)), _) => Ok(pose),
        (None, Some(e)) => Err(e),
        (None, None) => Err(degenerate("no PnP initialisation was possible")),
    }
}

/// Points in a minimal RANSAC sample: EPnP and the homography both solve 4.
const MIN_SAMPLES: usize = 4;

struct PnpEstimator<'a> {
    p_in_world: &'a [Vector3<f64>],
    normalized: &'a [Vector2<f64>],
    min_samples: usize,
}

impl PnpEstimator<'_> {
    fn gather(&self, indices: &[usize]) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>) {
        indices
            .iter()
            .filter_map(|&i| Some((*self.p_in_world.get(i)?, *self.normalized.get(i)?)))
            .unzip()
    }
}

impl Estimator for PnpEstimator<'_> {
    type Model = Rigid3;
    fn min_samples(&self) -> usize {
        self.min_samples
    }
    fn num_data(&self) -> usize {
        self.p_in_world.len()
    }
    fn estimate(&self, sample: &[usize]) -> Vec<Rigid3> {
        let (w, q) = self.gather(sample);
        solve_pnp(&w, &q).into_iter().collect()
    }
    fn residual(&self, pose: &Rigid3, index: usize) -> f64 {
        let (Some(p), Some(q)) = (self.p_in_world.get(index), self.normalized.get(index)) else {
            return f64::INFINITY;
        };
        let c = pose.apply(p);
        if c.z <= 0.0 {
            return f64::INFINITY;
        }
        (c.xy() / c.z - q).norm()
    }
    fn refine(&self, pose: &Rigid3, inliers: &[usize]) -> Option<Rigid3> {
        let (w, q) = self.gather(inliers);
        refine_pnp(&w, &q, pose).ok().map(|(p, _)| p)
    }
}

/// Robust PnP by LO-RANSAC. `threshold` is the inlier bound on the normalised reprojection error
/// (pixels divided by the focal length) and replaces `options.threshold`. Minimal samples are 4
/// points, coplanar or not (EPnP solves 4 non-coplanar points; the DLT needed 6), which cuts
/// the samples needed at inlier ratio `w` by a factor of about `w^-2`. Returns
/// `cam_from_world`, refined on the inliers, and the inlier mask.
pub fn ransac_pnp(
    p_in_world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
    threshold: f64,
    options: &RansacOptions,
) -> Result<(Rigid3, Vec<bool>)> {
    check_inputs(p_in_world, normalized)?;
    // Rejects collinear world points before sampling, with the message that says so.
    principal_frame(p_in_world)?;
    let estimator = PnpEstimator {
        p_in_world,
        normalized,
        min_samples: MIN_SAMPLES,
    };
    let options = RansacOptions {
        threshold,
        ..options.clone()
    };
    let report = ransac(&estimator, &options)?;
    let inliers: Vec<usize> = (0..p_in_world.len())
        .filter(|&i| report.inliers[i])
        .collect();
    let pose = estimator
        .refine(&report.model, &inliers)
        .unwrap_or(report.model);
    let mask = (0..p_in_world.len())
        .map(|i| estimator.residual(&pose, i) < threshold)
        .collect();
    Ok((pose, mask))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::finite_difference_jacobian;
    use crate::GeomError;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// A 9 x 7 board with 30 mm squares in its z = 0 plane (units: m).
    fn board() -> Vec<Vector3<f64>> {
        (0..7)
            .flat_map(|r| (0..9).map(move |c| Vector3::new(c as f64 * 0.03, r as f64 * 0.03, 0.0)))
            .collect()
    }

    fn field(rng: &mut StdRng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5)))
            .collect()
    }

    fn board_pose() -> Rigid3 {
        // Board about 0.5 m away, tilted by ~25 degrees.
        Rigid3::from_angle_axis(
            &Vector3::new(0.35, -0.25, 0.1),
            &Vector3::new(-0.12, -0.09, 0.5),
        )
    }

    fn field_pose() -> Rigid3 {
        Rigid3::from_angle_axis(&Vector3::new(-0.2, 0.4, 1.0), &Vector3::new(0.1, 0.05, 3.0))
    }

    fn project_all(pose: &Rigid3, pts: &[Vector3<f64>]) -> Vec<Vector2<f64>> {
        pts.iter()
            .map(|p| {
                let c = pose.apply(p);
                c.xy() / c.z
            })
            .collect()
    }

    fn add_noise(rng: &mut StdRng, q: &mut [Vector2<f64>], sigma: f64) {
        let noise = Normal::new(0.0, sigma).unwrap();
        for v in q {
            *v += Vector2::new(noise.sample(rng), noise.sample(rng));
        }
    }

    #[test]
    fn exact_planar_and_3d_poses_are_recovered() {
        let mut rng = StdRng::seed_from_u64(50);
        for (pose, pts) in [(board_pose(), board()), (field_pose(), field(&mut rng, 20))] {
            let q = project_all(&pose, &pts);
            let est = solve_pnp(&pts, &q).unwrap();
            assert!((est.rotation - pose.rotation).amax() < 1e-9);
            assert!((est.translation - pose.translation).amax() < 1e-9);
        }
        // Four board corners are enough.
        let corners: Vec<_> = [0, 8, 54, 62].iter().map(|&i| board()[i]).collect();
        let q = project_all(&board_pose(), &corners);
        let est = solve_pnp(&corners, &q).unwrap();
        assert!((est.translation - board_pose().translation).amax() < 1e-9);
    }

    /// Checks each of the 6 pose parameters against its standard error from the linearised
    /// covariance sigma^2 (J^T J)^-1 at the truth; 4 standard errors two-sided is p = 6e-5.
    fn assert_within_standard_errors(
        est: &Rigid3,
        truth: &Rigid3,
        pts: &[Vector3<f64>],
        sigma: f64,
    ) {
        let q = project_all(truth, pts);
        let problem = PnpProblem {
            p_in_world: pts,
            normalized: &q,
        };
        let x_true = params_from_pose(truth);
        let mut r = DVector::zeros(2 * pts.len());
        let mut j = DMatrix::zeros(2 * pts.len(), 6);
        problem.evaluate(&x_true, &mut r, Some(&mut j)).unwrap();
        let cov = (j.transpose() * &j).try_inverse().unwrap() * (sigma * sigma);
        let x_est = params_from_pose(est);
        for k in 0..6 {
            let se = cov[(k, k)].sqrt();
            assert!(
                (x_est[k] - x_true[k]).abs() < 4.0 * se,
                "param {k}: {} vs {} (se {se})",
                x_est[k],
                x_true[k]
            );
        }
    }

    #[test]
    fn noisy_pnp_is_within_predicted_standard_errors() {
        let mut rng = StdRng::seed_from_u64(51);
        // 0.5 px on a 1000 px focal length.
        let sigma = 0.5 / 1000.0;
        for (pose, pts) in [(board_pose(), board()), (field_pose(), field(&mut rng, 40))] {
            let mut q = project_all(&pose, &pts);
            add_noise(&mut rng, &mut q, sigma);
            let est = solve_pnp(&pts, &q).unwrap();
            assert_within_standard_errors(&est, &pose, &pts, sigma);
        }
    }

    #[test]
    fn pnp_jacobian_matches_finite_differences() {
        let mut rng = StdRng::seed_from_u64(52);
        let pts = field(&mut rng, 8);
        let pose = field_pose();
        let q = project_all(&pose, &pts);
        let problem = PnpProblem {
            p_in_world: &pts,
            normalized: &q,
        };
        let x = params_from_pose(&pose);
        let mut r = DVector::zeros(16);
        let mut j = DMatrix::zeros(16, 6);
        problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
        let fd = finite_difference_jacobian(&problem, &x, 1e-6).unwrap();
        // Truncation h^2 * |f'''| with |f'''| ~ 1 and round-off eps / h: both below 1e-9.
        assert!((j - fd).amax() < 1e-8);
    }

    fn corrupt(rng: &mut StdRng, q: &mut [Vector2<f64>]) -> Vec<bool> {
        // Every fifth point (20%) is replaced by a random position in a +-0.3 field of view.
        q.iter_mut()
            .enumerate()
            .map(|(i, v)| {
                if i % 5 == 2 {
                    *v = Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
                    true
                } else {
                    false
                }
            })
            .collect()
    }

    #[test]
    fn ransac_pnp_with_20_percent_outliers() {
        let mut rng = StdRng::seed_from_u64(53);
        let sigma = 0.5 / 1000.0;
        for (pose, pts) in [(board_pose(), board()), (field_pose(), field(&mut rng, 60))] {
            let mut q = project_all(&pose, &pts);
            add_noise(&mut rng, &mut q, sigma);
            let outlier = corrupt(&mut rng, &mut q);
            // 2D Gaussian: P(|e| > 3 sigma) = exp(-4.5) = 1.1% of inliers lost.
            let (est, inliers) =
                ransac_pnp(&pts, &q, 3.0 * sigma, &RansacOptions::default()).unwrap();
            let n_out = outlier.iter().filter(|o| **o).count();
            let accepted = outlier
                .iter()
                .zip(&inliers)
                .filter(|(o, i)| **o && **i)
                .count();
            let missed = outlier
                .iter()
                .zip(&inliers)
                .filter(|(o, i)| !**o && !**i)
                .count();
            assert_eq!(accepted, 0, "{n_out} outliers");
            assert!(missed <= 3, "missed {missed}");
            let clean: Vec<_> = (0..pts.len())
                .filter(|&i| !outlier[i])
                .map(|i| pts[i])
                .collect();
            assert_within_standard_errors(&est, &pose, &clean, sigma);
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let pts = board();
        let q = project_all(&board_pose(), &pts);
        assert!(matches!(
            solve_pnp(&pts[..3], &q[..3]),
            Err(GeomError::TooFewPoints { needed: 4, got: 3 })
        ));
        assert!(matches!(
            solve_pnp(&pts, &q[..10]),
            Err(GeomError::InvalidInput { .. })
        ));
        let line: Vec<_> = (0..6).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            solve_pnp(&line, &q[..6]),
            Err(GeomError::Degenerate { .. })
        ));
        let mut nan = q.clone();
        nan[4].y = f64::NAN;
        assert!(matches!(
            solve_pnp(&pts, &nan),
            Err(GeomError::NonFinite { .. })
        ));
    }

    /// 4 and 5 points spanning a tetrahedron (thickness equal to their extent) from random
    /// poses: every pose is recovered exactly. The initialisations before EPnP (the homography
    /// of the best-fitting plane, as the DLT needs 6 points) led to a wrong pose in most of
    /// these cases; the test checks that it still does, so that it tests what it claims.
    #[test]
    fn four_and_five_non_coplanar_points_are_solved() {
        let tetrahedron = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.4, 0.0, 0.0),
            Vector3::new(0.0, 0.4, 0.0),
            Vector3::new(0.0, 0.0, 0.4),
            Vector3::new(0.3, 0.25, 0.2),
        ];
        let mut rng = StdRng::seed_from_u64(54);
        for n in [4, 5] {
            let pts = &tetrahedron[..n];
            let (mut solved, mut old_wrong) = (0, 0);
            while solved < 50 {
                let r = Vector3::from_fn(|_, _| rng.random_range(-1.5..1.5));
                let t = Vector3::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(1.0..2.0),
                );
                let pose = Rigid3::from_angle_axis(&r, &t);
                if pts.iter().any(|p| pose.apply(p).z < 0.3) {
                    continue;
                }
                let q = project_all(&pose, pts);
                let est = solve_pnp(pts, &q).unwrap();
                assert!(
                    (est.rotation - pose.rotation).amax() < 1e-9
                        && (est.translation - pose.translation).amax() < 1e-9,
                    "n {n}: {est:?} vs {pose:?}"
                );
                solved += 1;
                let (plane_from_world, _) = principal_frame(pts).unwrap();
                let old = init_from_plane(&plane_from_world, pts, &q)
                    .and_then(|init| refine_pnp(pts, &q, &init));
                if old.is_err()
                    || old.is_ok_and(|(p, _)| (p.rotation - pose.rotation).amax() > 1e-6)
                {
                    old_wrong += 1;
                }
            }
            assert!(
                old_wrong > 10,
                "n {n}: the old start failed only {old_wrong} of 50"
            );
        }
    }
}
