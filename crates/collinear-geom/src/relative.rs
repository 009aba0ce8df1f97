//! Relative orientation of two calibrated views: the essential matrix from normalised image
//! coordinates (the linear eight-point algorithm, Hartley-normalised, with the two equal
//! singular values enforced), its four decompositions, and the pose chosen by cheirality,
//! inside RANSAC with the Sampson distance.
//!
//! Convention: `x2^T E x1 = 0` for the homogeneous normalised coordinates `x1`, `x2` of one
//! point in views 1 and 2, and `E = [t]x R` for `cam2_from_cam1 = [R | t]`. The baseline's
//! length is not observable: the returned `t` has unit norm.

use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

use crate::error::{check_count, check_same_len, degenerate, Result};
use crate::homography::{apply_homography, estimate_homography};
use crate::ransac::{ransac, Estimator, RansacOptions};
use crate::robust::median;
use crate::rotation::skew;
use crate::transform::Rigid3;
use crate::triangulate::triangulate_linear;

/// Points of the eight-point algorithm's minimal sample.
pub const EIGHT_POINTS: usize = 8;

/// The similarity that centres `points` and scales their mean distance to sqrt(2).
fn conditioning(points: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let spread = points.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    let s = if spread > 0.0 {
        std::f64::consts::SQRT_2 / spread
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0)
}

/// The essential matrix of at least 8 correspondences (normalised coordinates) by the linear
/// eight-point algorithm, projected onto the essential manifold (singular values 1, 1, 0).
/// Errors: fewer than 8 points, mismatched lengths, non-finite values, or a configuration
/// whose linear system has no unique solution (noise-free coplanar points, whatever the
/// parallax: the linear system then has rank 6 at most; identical views; collinear points).
/// Noisy near-planar scenes pass this test: [`relative_pose`] rejects them by a homography
/// test.
pub fn essential_eight_point(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    check_same_len(x1.len(), x2.len(), "the two views' points")?;
    check_count(x1.len(), EIGHT_POINTS)?;
    if !x1
        .iter()
        .chain(x2)
        .all(|p| p.x.is_finite() && p.y.is_finite())
    {
        return Err(crate::error::non_finite("essential matrix: a coordinate"));
    }
    let (t1, t2) = (conditioning(x1), conditioning(x2));
    let mut a = DMatrix::zeros(x1.len().max(9), 9);
    for (i, (p, q)) in x1.iter().zip(x2).enumerate() {
        let p = t1 * Vector3::new(p.x, p.y, 1.0);
        let q = t2 * Vector3::new(q.x, q.y, 1.0);
        for r in 0..3 {
            for c in 0..3 {
                a[(i, 3 * r + c)] = q[r] * p[c];
            }
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd
        .v_t
        .ok_or_else(|| degenerate("essential matrix: the SVD failed"))?;
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]));
    // A unique null vector: the second smallest singular value must stand clear of zero.
    let (smallest, second) = (order[0], order[1]);
    if svd.singular_values[second] <= 1e-9 * svd.singular_values[order[8]] {
        return Err(degenerate(
            "essential matrix: the correspondences do not determine it (too few distinct \
             points, or a planar scene without parallax)",
        ));
    }
    let e = v_t.row(smallest);
    let conditioned = Matrix3::new(e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8]);
    let e = t2.transpose() * conditioned * t1;
    Ok(project_to_essential(&e))
}

/// The closest essential matrix (Frobenius) to `e`, with unit singular values.
fn project_to_essential(e: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = e.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return *e;
    };
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let mut d = Matrix3::zeros();
    d[(order[0], order[0])] = 1.0;
    d[(order[1], order[1])] = 1.0;
    u * d * v_t
}

/// The four `cam2_from_cam1` poses of an essential matrix (unit baseline): `R = U W V^T` or
/// `U W^T V^T` (made proper), `t = +-u3`.
pub fn decompose_essential(e: &Matrix3<f64>) -> Result<[Rigid3; 4]> {
    let svd = e.svd(true, true);
    let (Some(mut u), Some(mut v_t)) = (svd.u, svd.v_t) else {
        return Err(degenerate("essential matrix: the SVD failed"));
    };
    // Order the singular values decreasingly so that the null direction is the third.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let u_sorted =
        Matrix3::from_columns(&[u.column(order[0]), u.column(order[1]), u.column(order[2])]);
    let v_sorted = Matrix3::from_rows(&[v_t.row(order[0]), v_t.row(order[1]), v_t.row(order[2])]);
    u = u_sorted;
    v_t = v_sorted;
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v_t.determinant() < 0.0 {
        v_t = -v_t;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let (ra, rb) = (u * w * v_t, u * w.transpose() * v_t);
    let t: Vector3<f64> = u.column(2).into_owned();
    Ok([
        Rigid3::new(ra, t),
        Rigid3::new(ra, -t),
        Rigid3::new(rb, t),
        Rigid3::new(rb, -t),
    ])
}

/// The Sampson distance of one correspondence to `x2^T E x1 = 0`, in normalised units: the
/// first-order geometric distance in the joint image space.
pub fn sampson_distance(e: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let p = Vector3::new(x1.x, x1.y, 1.0);
    let q = Vector3::new(x2.x, x2.y, 1.0);
    let ep = e * p;
    let etq = e.transpose() * q;
    let num = q.dot(&ep);
    let den = ep.x * ep.x + ep.y * ep.y + etq.x * etq.x + etq.y * etq.y;
    if den > 0.0 {
        num.abs() / den.sqrt()
    } else {
        f64::INFINITY
    }
}

/// Of the four decompositions, the one that puts most of the points in front of both views.
fn by_cheirality(
    e: &Matrix3<f64>,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
) -> Option<(Rigid3, usize)> {
    let candidates = decompose_essential(e).ok()?;
    candidates
        .into_iter()
        .map(|pose| {
            let cams = [Rigid3::identity(), pose];
            let in_front = x1
                .iter()
                .zip(x2)
                .filter(|(p, q)| triangulate_linear(&cams, &[**p, **q]).is_ok())
                .count();
            (pose, in_front)
        })
        .max_by_key(|(_, n)| *n)
}

/// A relative orientation and the correspondences it explains.
#[derive(Clone, Debug)]
pub struct RelativePose {
    /// `cam2_from_cam1`, unit baseline.
    pub cam2_from_cam1: Rigid3,
    /// Per correspondence: Sampson distance below the threshold and triangulated in front of
    /// both views.
    pub inliers: Vec<bool>,
    /// Number of `true` entries in `inliers`.
    pub num_inliers: usize,
}

struct EssentialEstimator<'a> {
    x1: &'a [Vector2<f64>],
    x2: &'a [Vector2<f64>],
}

impl Estimator for EssentialEstimator<'_> {
    type Model = Matrix3<f64>;

    fn min_samples(&self) -> usize {
        EIGHT_POINTS
    }

    fn num_data(&self) -> usize {
        self.x1.len()
    }

    fn estimate(&self, sample: &[usize]) -> Vec<Matrix3<f64>> {
        let a: Vec<Vector2<f64>> = sample.iter().map(|&i| self.x1[i]).collect();
        let b: Vec<Vector2<f64>> = sample.iter().map(|&i| self.x2[i]).collect();
        essential_eight_point(&a, &b).into_iter().collect()
    }

    fn residual(&self, model: &Matrix3<f64>, index: usize) -> f64 {
        sampson_distance(model, &self.x1[index], &self.x2[index])
    }
}

/// Share of the essential inliers that a homography may explain before the pair counts as
/// planar (or rotation only), which the eight-point algorithm cannot orient.
pub const MAX_HOMOGRAPHY_SHARE: f64 = 0.9;

/// A homography "explains" a correspondence when its transfer error is within this many
/// times the median Sampson distance of the epipolar fit.
const HOMOGRAPHY_ERROR_RATIO: f64 = 3.0;

/// The relative orientation of two views from their correspondences (normalised coordinates;
/// at least 8, ideally dozens): RANSAC over eight-point samples with the Sampson distance
/// against `options.threshold` (normalised units: pixels / focal length), then the
/// decomposition that puts most inliers in front of both views. Errors: too few
/// correspondences, no consensus, a scene the eight-point algorithm cannot orient (one
/// homography maps more than [`MAX_HOMOGRAPHY_SHARE`] of the inliers within 3 times the
/// median Sampson distance of the epipolar fit: a planar scene, or views that only rotate),
/// or a baseline the points cannot see (no decomposition puts at least half the inliers in
/// front).
pub fn relative_pose(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    options: &RansacOptions,
) -> Result<RelativePose> {
    check_same_len(x1.len(), x2.len(), "the two views' points")?;
    check_count(x1.len(), EIGHT_POINTS)?;
    let report = ransac(&EssentialEstimator { x1, x2 }, options)?;
    let (i1, i2): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = (0..x1.len())
        .filter(|&i| report.inliers[i])
        .map(|i| (x1[i], x2[i]))
        .unzip();
    if let Ok(h) = estimate_homography(&i1, &i2) {
        // Planar (or rotation only) when a homography fits about as well as the epipolar
        // geometry: its transfer errors are then of the size of the Sampson distances (noise,
        // unmodelled distortion), where depth would add parallax to them.
        let sampson: Vec<f64> = i1
            .iter()
            .zip(&i2)
            .map(|(p, q)| sampson_distance(&report.model, p, q))
            .collect();
        let tolerance = (HOMOGRAPHY_ERROR_RATIO * median(&sampson).unwrap_or(0.0)).max(1e-12);
        let explained = i1
            .iter()
            .zip(&i2)
            .filter(|(p, q)| apply_homography(&h, p).is_ok_and(|m| (m - **q).norm() <= tolerance))
            .count();
        if explained as f64 > MAX_HOMOGRAPHY_SHARE * i1.len() as f64 {
            return Err(degenerate(format!(
                "relative orientation: one homography explains {explained} of the {} \
                 consistent points as well as the epipolar geometry does, so the scene is \
                 planar or the views only rotate, which the eight-point algorithm cannot \
                 orient; use control points or views of a field with depth",
                i1.len()
            )));
        }
    }
    // The final essential matrix from every inlier.
    let e = essential_eight_point(&i1, &i2).unwrap_or(report.model);
    let Some((pose, in_front)) = by_cheirality(&e, &i1, &i2) else {
        return Err(degenerate(
            "relative orientation: the essential matrix has no decomposition",
        ));
    };
    if 2 * in_front < i1.len() {
        return Err(degenerate(format!(
            "relative orientation: only {in_front} of {} consistent points lie in front of both \
             views; the baseline is too short or the views do not overlap",
            i1.len()
        )));
    }
    let cams = [Rigid3::identity(), pose];
    let inliers: Vec<bool> = (0..x1.len())
        .map(|i| {
            sampson_distance(&e, &x1[i], &x2[i]) <= options.threshold
                && triangulate_linear(&cams, &[x1[i], x2[i]]).is_ok()
        })
        .collect();
    let num_inliers = inliers.iter().filter(|b| **b).count();
    Ok(RelativePose {
        cam2_from_cam1: pose,
        inliers,
        num_inliers,
    })
}

/// `[t]x R`, the essential matrix of a pose (for tests and for callers that hold a pose).
pub fn essential_of(cam2_from_cam1: &Rigid3) -> Matrix3<f64> {
    skew(&cam2_from_cam1.translation) * cam2_from_cam1.rotation
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::angle_axis_to_matrix;

    /// Two views of a random 3D cloud 4-8 units in front, the second moved by a known pose.
    fn views(n: usize, outlier_every: usize) -> (Rigid3, Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let r = angle_axis_to_matrix(&Vector3::new(0.05, -0.2, 0.03));
        let pose = Rigid3::new(r, Vector3::new(-1.0, 0.1, 0.2));
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut x1, mut x2) = (Vec::new(), Vec::new());
        for i in 0..n {
            let p = Vector3::new(4.0 * next() - 2.0, 3.0 * next() - 1.5, 4.0 + 4.0 * next());
            let q = pose.apply(&p);
            x1.push(Vector2::new(p.x / p.z, p.y / p.z));
            let mut b = Vector2::new(q.x / q.z, q.y / q.z);
            if outlier_every > 0 && i % outlier_every == 0 {
                b += Vector2::new(0.05 * next() - 0.025, 0.05);
            }
            x2.push(b);
        }
        (pose, x1, x2)
    }

    fn assert_pose_close(got: &Rigid3, truth: &Rigid3, tol: f64) {
        let dr = (got.rotation - truth.rotation).norm();
        let dt = (got.translation - truth.translation.normalize()).norm();
        assert!(
            dr < tol && dt < tol,
            "rotation off by {dr}, direction by {dt}"
        );
    }

    #[test]
    fn exact_correspondences_give_the_pose_and_satisfy_the_constraint() {
        let (pose, x1, x2) = views(30, 0);
        let e = essential_eight_point(&x1, &x2).unwrap();
        for (p, q) in x1.iter().zip(&x2) {
            assert!(sampson_distance(&e, p, q) < 1e-10);
        }
        // Up to scale and sign, the pose's own essential matrix.
        let truth = essential_of(&pose).normalize();
        let e = e.normalize();
        assert!((e - truth).norm().min((e + truth).norm()) < 1e-8);
        let r = relative_pose(
            &x1,
            &x2,
            &RansacOptions {
                threshold: 1e-4,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.num_inliers, 30);
        assert_pose_close(&r.cam2_from_cam1, &pose, 1e-8);
    }

    #[test]
    fn ransac_rejects_outliers() {
        let (pose, x1, x2) = views(120, 5);
        let r = relative_pose(
            &x1,
            &x2,
            &RansacOptions {
                threshold: 1e-4,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.num_inliers, 96);
        assert!((0..120).all(|i| r.inliers[i] == (i % 5 != 0)));
        assert_pose_close(&r.cam2_from_cam1, &pose, 1e-6);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let (_, x1, x2) = views(7, 0);
        assert!(essential_eight_point(&x1, &x2).is_err());
        // Identical views: every skew-symmetric E fits, so no sample gives a unique one.
        let (_, x1, _) = views(20, 0);
        assert!(relative_pose(&x1, &x1, &RansacOptions::default()).is_err());
        // A plane seen from two places, with noise (which hides the rank deficiency from the
        // linear system): the homography test refuses it.
        let pose = Rigid3::new(
            angle_axis_to_matrix(&Vector3::new(0.0, -0.2, 0.0)),
            Vector3::new(-1.0, 0.0, 0.2),
        );
        let (mut p1, mut p2) = (Vec::new(), Vec::new());
        for i in 0..60 {
            let p = Vector3::new(
                (i % 10) as f64 * 0.4 - 2.0,
                (i / 10) as f64 * 0.5 - 1.5,
                6.0,
            );
            let q = pose.apply(&p);
            let wiggle = 2e-5 * ((i * 7919) % 13) as f64;
            p1.push(Vector2::new(p.x / p.z + wiggle, p.y / p.z));
            p2.push(Vector2::new(q.x / q.z, q.y / q.z - wiggle));
        }
        let options = RansacOptions {
            threshold: 1e-3,
            ..Default::default()
        };
        let err = relative_pose(&p1, &p2, &options).unwrap_err().to_string();
        assert!(err.contains("planar"), "{err}");
        let mut bad = x1.clone();
        bad[3].x = f64::NAN;
        assert!(essential_eight_point(&bad, &x1).is_err());
    }
}
