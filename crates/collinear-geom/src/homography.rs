//! Plane-to-plane homographies: normalised DLT, maximum-likelihood refinement, RANSAC, and the
//! homography of a purely rotating camera.
//!
//! A homography `H` maps `src` to `dst` points in homogeneous coordinates:
//! `dst ~ H * (x, y, 1)`. The points can be pixels or normalised image coordinates; the
//! estimates here are in whatever units the inputs use. Returned homographies are scaled so that
//! `H[(2, 2)] = 1`, except when that entry is (nearly) zero, in which case `H` has unit Frobenius
//! norm (see [`normalize_homography`]).

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};

use crate::error::{check_count, check_same_len, degenerate, non_finite, Result};
use crate::linalg::{check_finite_points2, normalize_points2, null_vector};
use crate::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use crate::ransac::{ransac, Estimator, RansacOptions};

/// Relative size below which `H[(2,2)]` is treated as zero and a singular value as null.
const RELATIVE_ZERO: f64 = 1e-12;

/// Scales `h` so that `h[(2, 2)] = 1`, or to unit Frobenius norm (sign chosen to make the
/// largest-magnitude entry positive) when `|h[(2,2)]| <= 1e-12 * |h|`, as for a homography that
/// maps the source origin to infinity.
pub fn normalize_homography(h: &Matrix3<f64>) -> Matrix3<f64> {
    let norm = h.norm();
    let h22 = h[(2, 2)];
    if h22.abs() > RELATIVE_ZERO * norm {
        return h / h22;
    }
    let largest = h.iamax_full();
    let sign = if h[largest] < 0.0 { -1.0 } else { 1.0 };
    h * (sign / norm)
}

/// `H * (p, 1)` dehomogenised. Errors when the result is at infinity (`w ~ 0`) or not finite.
pub fn apply_homography(h: &Matrix3<f64>, p: &Vector2<f64>) -> Result<Vector2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    if !q.iter().all(|v| v.is_finite()) {
        return Err(non_finite("homography applied to a point"));
    }
    if q.z.abs() <= RELATIVE_ZERO * q.x.abs().max(q.y.abs()) || q.z == 0.0 {
        return Err(degenerate(format!(
            "point {p:?} maps to infinity under the homography (w = {:e})",
            q.z
        )));
    }
    Ok(Vector2::new(q.x / q.z, q.y / q.z))
}

fn check_pairs(src: &[Vector2<f64>], dst: &[Vector2<f64>]) -> Result<()> {
    check_same_len(src.len(), dst.len(), "src and dst points")?;
    check_count(src.len(), 4)?;
    check_finite_points2(src, "source points")?;
    check_finite_points2(dst, "destination points")
}

/// The homography `dst ~ H src` by the normalised DLT (Hartley): both point sets are moved to
/// zero mean and mean distance sqrt(2), the homogeneous system is solved by SVD, and the
/// normalisation is undone. Minimises an algebraic error, not the geometric one; see
/// [`refine_homography`].
///
/// Errors: fewer than 4 pairs, mismatched lengths, non-finite input, or a degenerate
/// configuration (all points, or 3 of 4, collinear in either image), or a singular result.
pub fn estimate_homography(src: &[Vector2<f64>], dst: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    check_pairs(src, dst)?;
    let (t_src, ns) = normalize_points2(src)?;
    let (t_dst, nd) = normalize_points2(dst)?;
    let mut a = DMatrix::zeros(2 * ns.len(), 9);
    for (i, (s, d)) in ns.iter().zip(&nd).enumerate() {
        let x = [s.x, s.y, 1.0];
        for k in 0..3 {
            a[(2 * i, 3 + k)] = -x[k];
            a[(2 * i, 6 + k)] = d.y * x[k];
            a[(2 * i + 1, k)] = x[k];
            a[(2 * i + 1, 6 + k)] = -d.x * x[k];
        }
    }
    let (h, singular_values) = null_vector(&a)?;
    // A unique solution needs a one-dimensional null space: the second-smallest singular value
    // must be clearly non-zero.
    let second_smallest = singular_values.get(7).copied().unwrap_or(0.0);
    let largest = singular_values.first().copied().unwrap_or(0.0);
    if second_smallest <= 1e-10 * largest {
        return Err(degenerate(
            "homography is not unique: the points (or 3 of 4 of them) are collinear in one \
             image; use points spread over the plane with no 3 of any 4 on a line",
        ));
    }
    let hn = Matrix3::from_row_slice(h.as_slice());
    let t_dst_inv = t_dst
        .try_inverse()
        .ok_or_else(|| degenerate("destination normalisation is singular"))?;
    let h = t_dst_inv * hn * t_src;
    check_nonsingular(&h)?;
    Ok(normalize_homography(&h))
}

/// The homography from a plane to the rays of a central camera, `ray ~ H (x, y, 1)` with
/// `H (x, y, 1)` pointing along each ray (not against it), by DLT on the cross-product
/// constraints `ray x H (x, y, 1) = 0` (all three rows, so a ray in any direction, beyond 90
/// degrees off the optical axis included, constrains it equally). The plane points are
/// normalised as in [`estimate_homography`]; rays are used as unit vectors. Returned with unit
/// Frobenius norm. For rays of a camera with K = I this is [r1 r2 t] of `cam_from_plane` up to
/// a positive scale.
///
/// Errors: as [`estimate_homography`], and when the rays are zero or not finite.
pub fn estimate_ray_homography(
    plane: &[Vector2<f64>],
    rays: &[Vector3<f64>],
) -> Result<Matrix3<f64>> {
    check_same_len(plane.len(), rays.len(), "plane points and rays")?;
    check_count(plane.len(), 4)?;
    check_finite_points2(plane, "plane points")?;
    if !rays
        .iter()
        .all(|r| r.iter().all(|v| v.is_finite()) && r.norm() > 0.0)
    {
        return Err(non_finite("rays (each must be a finite, non-zero vector)"));
    }
    let (t_plane, np) = normalize_points2(plane)?;
    let mut a = DMatrix::zeros(3 * np.len(), 9);
    for (i, (p, ray)) in np.iter().zip(rays).enumerate() {
        let d = ray.normalize();
        let x = [p.x, p.y, 1.0];
        for k in 0..3 {
            // row 0: dy (h3 . x) - dz (h2 . x); row 1: dz (h1 . x) - dx (h3 . x);
            // row 2: dx (h2 . x) - dy (h1 . x).
            a[(3 * i, 6 + k)] = d.y * x[k];
            a[(3 * i, 3 + k)] = -d.z * x[k];
            a[(3 * i + 1, k)] = d.z * x[k];
            a[(3 * i + 1, 6 + k)] = -d.x * x[k];
            a[(3 * i + 2, 3 + k)] = d.x * x[k];
            a[(3 * i + 2, k)] = -d.y * x[k];
        }
    }
    let (h, singular_values) = null_vector(&a)?;
    let second_smallest = singular_values.get(7).copied().unwrap_or(0.0);
    let largest = singular_values.first().copied().unwrap_or(0.0);
    if second_smallest <= 1e-10 * largest {
        return Err(degenerate(
            "plane-to-ray homography is not unique: the plane points are collinear",
        ));
    }
    let h = Matrix3::from_row_slice(h.as_slice()) * t_plane;
    check_nonsingular(&h)?;
    let along: f64 = plane
        .iter()
        .zip(rays)
        .map(|(p, r)| r.normalize().dot(&(h * Vector3::new(p.x, p.y, 1.0))))
        .sum();
    let sign = if along < 0.0 { -1.0 } else { 1.0 };
    Ok(h * (sign / h.norm()))
}

fn check_nonsingular(h: &Matrix3<f64>) -> Result<()> {
    if !h.iter().all(|v| v.is_finite()) {
        return Err(non_finite("estimated homography"));
    }
    let scale = h.norm();
    if h.determinant().abs() <= 1e-12 * scale * scale * scale {
        return Err(degenerate(
            "estimated homography is singular (it maps the plane onto a line); \
             the correspondences are inconsistent or collinear",
        ));
    }
    Ok(())
}

/// The homography mapping pixels of image 1 to pixels of image 2 for a camera that only
/// rotates (or for points at infinity): `H = K2 * R * K1^-1` with `R = cam2_from_cam1`.
///
/// `k1`, `k2` are pinhole camera matrices (pixels). A singular `k1` gives a NaN matrix.
pub fn homography_from_rotation(
    k1: &Matrix3<f64>,
    cam2_from_cam1: &Matrix3<f64>,
    k2: &Matrix3<f64>,
) -> Matrix3<f64> {
    let k1_inv = k1
        .try_inverse()
        .unwrap_or_else(|| Matrix3::from_element(f64::NAN));
    k2 * cam2_from_cam1 * k1_inv
}

/// The inverse of [`homography_from_rotation`], mapping pixels of image 2 to image 1:
/// `H = K1 * R^T * K2^-1` with `R = cam2_from_cam1`. A singular `k2` gives a NaN matrix.
pub fn rotation_homography_inverse(
    k1: &Matrix3<f64>,
    cam2_from_cam1: &Matrix3<f64>,
    k2: &Matrix3<f64>,
) -> Matrix3<f64> {
    let k2_inv = k2
        .try_inverse()
        .unwrap_or_else(|| Matrix3::from_element(f64::NAN));
    k1 * cam2_from_cam1.transpose() * k2_inv
}

/// The transfer-error problem: 8 free entries of `H`, the one at `fixed` held at `fixed_value`
/// to remove the scale freedom.
struct TransferProblem<'a> {
    src: &'a [Vector2<f64>],
    dst: &'a [Vector2<f64>],
    fixed: usize,
    fixed_value: f64,
}

impl TransferProblem<'_> {
    fn matrix(&self, x: &DVector<f64>) -> Matrix3<f64> {
        let mut entries = [0.0; 9];
        let mut free = x.iter();
        for (k, e) in entries.iter_mut().enumerate() {
            *e = if k == self.fixed {
                self.fixed_value
            } else {
                free.next().copied().unwrap_or(0.0)
            };
        }
        Matrix3::from_row_slice(&entries)
    }

    fn params(&self, h: &Matrix3<f64>) -> DVector<f64> {
        let row_major: Vec<f64> = h.transpose().iter().copied().collect();
        DVector::from_iterator(
            8,
            row_major
                .iter()
                .enumerate()
                .filter(|(k, _)| *k != self.fixed)
                .map(|(_, v)| *v),
        )
    }
}

impl LeastSquaresProblem for TransferProblem<'_> {
    fn num_params(&self) -> usize {
        8
    }
    fn num_residuals(&self) -> usize {
        2 * self.src.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<()> {
        let h = self.matrix(x);
        for (i, (s, d)) in self.src.iter().zip(self.dst).enumerate() {
            let p = h * Vector3::new(s.x, s.y, 1.0);
            if p.z.abs() < f64::EPSILON * (p.x.abs() + p.y.abs()) || p.z == 0.0 {
                return Err(degenerate("a source point maps to infinity"));
            }
            let (u, v) = (p.x / p.z, p.y / p.z);
            residuals[2 * i] = u - d.x;
            residuals[2 * i + 1] = v - d.y;
            let Some(jac) = jacobian.as_deref_mut() else {
                continue;
            };
            let xs = [s.x, s.y, 1.0];
            // du/dH[0][k] = x_k / w, du/dH[2][k] = -u x_k / w; likewise v with row 1.
            let mut col = 0;
            for entry in 0..9 {
                if entry == self.fixed {
                    continue;
                }
                let (row, k) = (entry / 3, entry % 3);
                let xk = xs[k] / p.z;
                let (du, dv) = match row {
                    0 => (xk, 0.0),
                    1 => (0.0, xk),
                    _ => (-u * xk, -v * xk),
                };
                jac[(2 * i, col)] = du;
                jac[(2 * i + 1, col)] = dv;
                col += 1;
            }
        }
        Ok(())
    }
}

/// Refines `initial` by Levenberg-Marquardt on the transfer error in `dst`,
/// `sum_i |dst_i - H(src_i)|^2`: the maximum-likelihood estimate when only `dst` is noisy
/// (isotropic Gaussian). Returns the normalised result (see [`normalize_homography`]).
///
/// Errors as [`estimate_homography`], and when a point maps to infinity under `initial`.
pub fn refine_homography(
    src: &[Vector2<f64>],
    dst: &[Vector2<f64>],
    initial: &Matrix3<f64>,
) -> Result<Matrix3<f64>> {
    check_pairs(src, dst)?;
    check_nonsingular(initial)?;
    // Hold the largest entry fixed: it cannot be zero, so the remaining 8 are a valid chart.
    let row_major: Vec<f64> = initial.transpose().iter().copied().collect();
    let fixed = (0..9)
        .max_by(|&a, &b| row_major[a].abs().total_cmp(&row_major[b].abs()))
        .unwrap_or(8);
    let fixed_value = row_major[fixed];
    let problem = TransferProblem {
        src,
        dst,
        fixed,
        fixed_value,
    };
    let x0 = problem.params(initial);
    let summary = levenberg_marquardt(&problem, x0, &LmOptions::default())?;
    let h = problem.matrix(&summary.x);
    check_nonsingular(&h)?;
    Ok(normalize_homography(&h))
}

struct HomographyEstimator<'a> {
    src: &'a [Vector2<f64>],
    dst: &'a [Vector2<f64>],
}

impl Estimator for HomographyEstimator<'_> {
    type Model = Matrix3<f64>;
    fn min_samples(&self) -> usize {
        4
    }
    fn num_data(&self) -> usize {
        self.src.len()
    }
    fn estimate(&self, sample: &[usize]) -> Vec<Matrix3<f64>> {
        let (s, d) = gather(self.src, self.dst, sample);
        estimate_homography(&s, &d).into_iter().collect()
    }
    fn residual(&self, h: &Matrix3<f64>, index: usize) -> f64 {
        let (Some(s), Some(d)) = (self.src.get(index), self.dst.get(index)) else {
            return f64::INFINITY;
        };
        apply_homography(h, s).map_or(f64::INFINITY, |p| (p - d).norm())
    }
    fn refine(&self, h: &Matrix3<f64>, inliers: &[usize]) -> Option<Matrix3<f64>> {
        let (s, d) = gather(self.src, self.dst, inliers);
        refine_homography(&s, &d, h).ok()
    }
}

fn gather(
    src: &[Vector2<f64>],
    dst: &[Vector2<f64>],
    indices: &[usize],
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    indices
        .iter()
        .filter_map(|&i| Some((*src.get(i)?, *dst.get(i)?)))
        .unzip()
}

/// Robust homography `dst ~ H src` by LO-RANSAC on the transfer error in `dst` (units of
/// `dst`; `options.threshold` is in those units), refined by [`refine_homography`] on the
/// inliers. Returns `H` and the inlier mask.
pub fn ransac_homography(
    src: &[Vector2<f64>],
    dst: &[Vector2<f64>],
    options: &RansacOptions,
) -> Result<(Matrix3<f64>, Vec<bool>)> {
    check_pairs(src, dst)?;
    let estimator = HomographyEstimator { src, dst };
    let report = ransac(&estimator, options)?;
    let inliers: Vec<usize> = (0..src.len()).filter(|&i| report.inliers[i]).collect();
    let refined = estimator
        .refine(&report.model, &inliers)
        .unwrap_or(report.model);
    let mask = (0..src.len())
        .map(|i| estimator.residual(&refined, i) < options.threshold)
        .collect();
    Ok((refined, mask))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::finite_difference_jacobian;
    use crate::rotation::angle_axis_to_matrix;
    use crate::GeomError;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// A plane beside the camera, its points from 40 to 130 degrees off the optical axis
    /// (behind the image plane for some): the ray homography is [r1 r2 t] up to a positive
    /// scale, exactly without noise and to the noise level with it.
    #[test]
    fn ray_homography_recovers_the_pose_beyond_90_degrees() {
        let rotation = angle_axis_to_matrix(&Vector3::new(0.2, -1.4, 0.3));
        let translation = Vector3::new(0.9, 0.1, 0.05);
        let plane: Vec<Vector2<f64>> = (0..49)
            .map(|i| Vector2::new(f64::from(i % 7) * 0.1 - 0.3, f64::from(i / 7) * 0.1 - 0.3))
            .collect();
        let rays: Vec<Vector3<f64>> = plane
            .iter()
            .map(|p| rotation * Vector3::new(p.x, p.y, 0.0) + translation)
            .collect();
        let max_angle = rays
            .iter()
            .map(|r| r.angle(&Vector3::z()))
            .fold(0.0, f64::max);
        assert!(max_angle > 100f64.to_radians(), "{max_angle}");
        let expected = Matrix3::from_columns(&[
            rotation.column(0).into_owned(),
            rotation.column(1).into_owned(),
            translation,
        ]);
        let expected = expected / expected.norm();
        let h = estimate_ray_homography(&plane, &rays).unwrap();
        assert!((h - expected).norm() < 1e-12, "{h} vs {expected}");
        // 1 mrad of angular noise: the estimate moves by about that much.
        let mut rng = StdRng::seed_from_u64(3);
        let noise = Normal::new(0.0, 1e-3).unwrap();
        let noisy: Vec<Vector3<f64>> = rays
            .iter()
            .map(|r| {
                let n = r.normalize();
                (n + Vector3::from_fn(|_, _| noise.sample(&mut rng))).normalize()
            })
            .collect();
        let h = estimate_ray_homography(&plane, &noisy).unwrap();
        assert!((h - expected).norm() < 1e-2, "{}", (h - expected).norm());
        let err = estimate_ray_homography(&plane[..3], &rays[..3]).unwrap_err();
        assert!(matches!(err, GeomError::TooFewPoints { .. }), "{err}");
    }

    fn true_homography() -> Matrix3<f64> {
        Matrix3::new(1.1, 0.05, 30.0, -0.08, 0.95, 12.0, 2e-4, -1e-4, 1.0)
    }

    fn pixels(rng: &mut StdRng, n: usize) -> Vec<Vector2<f64>> {
        (0..n)
            .map(|_| Vector2::new(rng.random_range(0.0..1000.0), rng.random_range(0.0..1000.0)))
            .collect()
    }

    fn transfer(h: &Matrix3<f64>, pts: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
        pts.iter()
            .map(|p| apply_homography(h, p).unwrap())
            .collect()
    }

    #[test]
    fn exact_correspondences_give_the_exact_homography() {
        let mut rng = StdRng::seed_from_u64(30);
        let src = pixels(&mut rng, 4);
        let h = true_homography();
        let dst = transfer(&h, &src);
        let est = estimate_homography(&src, &dst).unwrap();
        assert!((est - h).amax() < 1e-9 * h.amax(), "{est}");
        assert_eq!(est[(2, 2)], 1.0);
    }

    /// Sum over the data points of |H_est(src) - H_true(src)|^2, divided by sigma^2. For the
    /// maximum-likelihood estimate of a model with 8 parameters this is chi-square with 8
    /// degrees of freedom (the fitted values are the projection of the noise on the 8-dim
    /// tangent space); its 99.9% quantile is 26.1.
    fn prediction_chi2(
        est: &Matrix3<f64>,
        truth: &Matrix3<f64>,
        src: &[Vector2<f64>],
        sigma: f64,
    ) -> f64 {
        src.iter()
            .map(|p| {
                (apply_homography(est, p).unwrap() - apply_homography(truth, p).unwrap())
                    .norm_squared()
            })
            .sum::<f64>()
            / (sigma * sigma)
    }

    #[test]
    fn noisy_homography_error_matches_chi_square_bound() {
        let mut rng = StdRng::seed_from_u64(31);
        let sigma = 0.5;
        let noise = Normal::new(0.0, sigma).unwrap();
        let src = pixels(&mut rng, 100);
        let h = true_homography();
        let dst: Vec<_> = transfer(&h, &src)
            .into_iter()
            .map(|p| p + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
            .collect();
        let dlt = estimate_homography(&src, &dst).unwrap();
        let refined = refine_homography(&src, &dst, &dlt).unwrap();
        let chi2_refined = prediction_chi2(&refined, &h, &src, sigma);
        assert!(chi2_refined < 26.1, "refined chi2 {chi2_refined}");
        // The normalised DLT is not ML but close to it (Hartley & Zisserman, sec. 4.4.4); allow
        // twice the ML bound.
        let chi2_dlt = prediction_chi2(&dlt, &h, &src, sigma);
        assert!(chi2_dlt < 2.0 * 26.1, "dlt chi2 {chi2_dlt}");
        let cost = |m: &Matrix3<f64>| -> f64 {
            src.iter()
                .zip(&dst)
                .map(|(s, d)| (apply_homography(m, s).unwrap() - d).norm_squared())
                .sum()
        };
        assert!(cost(&refined) <= cost(&dlt) * (1.0 + 1e-12));
        // Residual variance: E[cost] = sigma^2 (2n - 8); sd of the ratio sqrt(2/(2n-8)) = 0.1.
        let ratio = cost(&refined) / (sigma * sigma * 192.0);
        assert!((ratio - 1.0).abs() < 0.4, "{ratio}");
    }

    #[test]
    fn transfer_jacobian_matches_finite_differences() {
        let mut rng = StdRng::seed_from_u64(32);
        let src = pixels(&mut rng, 6);
        let dst = pixels(&mut rng, 6);
        let h = true_homography();
        for fixed in [8, 2, 0] {
            let problem = TransferProblem {
                src: &src,
                dst: &dst,
                fixed,
                fixed_value: h.transpose().as_slice()[fixed],
            };
            let x = problem.params(&h);
            let mut r = DVector::zeros(12);
            let mut j = DMatrix::zeros(12, 8);
            problem.evaluate(&x, &mut r, Some(&mut j)).unwrap();
            let fd = finite_difference_jacobian(&problem, &x, 1e-7).unwrap();
            // Entries scale with |x| up to 1000 px; relative agreement to ~1e-6.
            for (a, b) in j.iter().zip(fd.iter()) {
                assert!(
                    (a - b).abs() <= 1e-6 * (1.0 + a.abs()),
                    "fixed {fixed}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn rotation_homography_maps_pixels_between_rotated_views() {
        let k1 = Matrix3::new(800.0, 0.0, 320.0, 0.0, 810.0, 240.0, 0.0, 0.0, 1.0);
        let k2 = Matrix3::new(900.0, 0.0, 330.0, 0.0, 900.0, 250.0, 0.0, 0.0, 1.0);
        let cam2_from_cam1 = angle_axis_to_matrix(&Vector3::new(0.05, -0.1, 0.02));
        let h = homography_from_rotation(&k1, &cam2_from_cam1, &k2);
        let h_inv = rotation_homography_inverse(&k1, &cam2_from_cam1, &k2);
        let p_in_cam1 = Vector3::new(0.3, -0.2, 5.0);
        let px1 = (k1 * p_in_cam1).xy() / p_in_cam1.z;
        let p_in_cam2 = cam2_from_cam1 * p_in_cam1;
        let px2 = (k2 * p_in_cam2).xy() / p_in_cam2.z;
        assert!((apply_homography(&h, &px1).unwrap() - px2).amax() < 1e-9);
        assert!((apply_homography(&h_inv, &px2).unwrap() - px1).amax() < 1e-9);
        assert!((h * h_inv - Matrix3::identity()).amax() < 1e-12);
    }

    #[test]
    fn ransac_homography_with_outliers() {
        let mut rng = StdRng::seed_from_u64(33);
        let sigma = 0.5;
        let noise = Normal::new(0.0, sigma).unwrap();
        let src = pixels(&mut rng, 100);
        let h = true_homography();
        let mut dst = transfer(&h, &src);
        let mut is_outlier = [false; 100];
        for (i, d) in dst.iter_mut().enumerate() {
            if i % 10 < 3 {
                *d = Vector2::new(rng.random_range(0.0..1000.0), rng.random_range(0.0..1000.0));
                is_outlier[i] = true;
            } else {
                *d += Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
            }
        }
        // 2D Gaussian residuals: P(|e| > 3 sigma) = exp(-4.5) = 1.1%.
        let options = RansacOptions {
            threshold: 3.0 * sigma,
            ..RansacOptions::default()
        };
        let (est, inliers) = ransac_homography(&src, &dst, &options).unwrap();
        let missed = (0..100).filter(|&i| !is_outlier[i] && !inliers[i]).count();
        let accepted = (0..100).filter(|&i| is_outlier[i] && inliers[i]).count();
        assert!(missed <= 3, "missed {missed}");
        assert_eq!(accepted, 0);
        let in_src: Vec<_> = (0..100)
            .filter(|&i| !is_outlier[i])
            .map(|i| src[i])
            .collect();
        // ML on the 70 inliers: chi-square(8) bound as above.
        assert!(prediction_chi2(&est, &h, &in_src, sigma) < 26.1);
    }

    #[test]
    fn degenerate_and_bad_inputs_are_errors() {
        let p = |x: f64, y: f64| Vector2::new(x, y);
        let square = vec![p(0.0, 0.0), p(1.0, 0.0), p(1.0, 1.0), p(0.0, 1.0)];
        assert!(matches!(
            estimate_homography(&square[..3], &square[..3]),
            Err(GeomError::TooFewPoints { needed: 4, got: 3 })
        ));
        assert!(matches!(
            estimate_homography(&square, &square[..3]),
            Err(GeomError::InvalidInput { .. })
        ));
        let collinear = vec![
            p(0.0, 0.0),
            p(1.0, 1.0),
            p(2.0, 2.0),
            p(3.0, 3.0),
            p(4.0, 4.0),
        ];
        assert!(matches!(
            estimate_homography(&collinear, &collinear),
            Err(GeomError::Degenerate { .. })
        ));
        let three_collinear = vec![p(0.0, 0.0), p(1.0, 0.0), p(2.0, 0.0), p(0.0, 1.0)];
        assert!(matches!(
            estimate_homography(&three_collinear, &square),
            Err(GeomError::Degenerate { .. })
        ));
        let mut nan = square.clone();
        nan[2].y = f64::NAN;
        assert!(matches!(
            estimate_homography(&nan, &square),
            Err(GeomError::NonFinite { .. })
        ));
        assert!(apply_homography(&Matrix3::zeros(), &p(1.0, 1.0)).is_err());
        assert!(refine_homography(&square, &square, &Matrix3::zeros()).is_err());
    }
}
