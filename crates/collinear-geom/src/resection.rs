//! Camera resection: the 3x4 projection matrix from 3D-2D correspondences (DLT), its
//! maximum-likelihood refinement, and its decomposition into `K [R | -R C]`.
//!
//! `P` maps homogeneous world points to homogeneous pixels: `px ~ P (X, 1)`, with
//! `P = K [R | t]`, `R` = rotation of `cam_from_world`, `t = -R C`, `C` the camera centre in world
//! coordinates. Pixel units follow `docs/conventions.md` ((0, 0) = centre of the top-left pixel);
//! the DLT itself works for any consistent 2D units (e.g. normalised coordinates, K = I).

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Vector2, Vector3, Vector4};

use crate::error::{check_count, check_same_len, degenerate, non_finite, Result};
use crate::linalg::{
    check_finite_points2, check_finite_points3, normalize_points2, normalize_points3, null_vector,
    principal_spread,
};
use crate::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};

fn check_inputs(p_in_world: &[Vector3<f64>], px: &[Vector2<f64>]) -> Result<()> {
    check_same_len(p_in_world.len(), px.len(), "world points and pixels")?;
    check_count(p_in_world.len(), 6)?;
    check_finite_points3(p_in_world, "world points")?;
    check_finite_points2(px, "pixels")?;
    let spread = principal_spread(p_in_world)?;
    if spread[2] <= 1e-9 * spread[0] {
        return Err(degenerate(
            "world points are coplanar (or collinear): a planar target does not determine the \
             3x4 projection matrix; use a 3D point field, or a homography / PnP with known \
             intrinsics for planar targets",
        ));
    }
    Ok(())
}

/// The projection matrix `P` (3x4, `px ~ P (X, 1)`) by the normalised DLT from at least 6
/// non-coplanar world points `p_in_world` and their image points `px`.
///
/// `P` is scaled so that the first three entries of its last row have unit norm (then
/// `P (X, 1)`'s third entry is the depth of `X` in the camera) and signed so that the points lie
/// in front of the camera (positive depth) for the majority of them.
///
/// Errors: fewer than 6 points, mismatched lengths, non-finite values, coplanar points, or a
/// rank-deficient system.
pub fn dlt_projection_matrix(
    p_in_world: &[Vector3<f64>],
    px: &[Vector2<f64>],
) -> Result<Matrix3x4<f64>> {
    check_inputs(p_in_world, px)?;
    let (t3, nw) = normalize_points3(p_in_world)?;
    let (t2, ni) = normalize_points2(px)?;
    let mut a = DMatrix::zeros(2 * nw.len(), 12);
    for (i, (w, q)) in nw.iter().zip(&ni).enumerate() {
        let x = [w.x, w.y, w.z, 1.0];
        for k in 0..4 {
            a[(2 * i, k)] = x[k];
            a[(2 * i, 8 + k)] = -q.x * x[k];
            a[(2 * i + 1, 4 + k)] = x[k];
            a[(2 * i + 1, 8 + k)] = -q.y * x[k];
        }
    }
    let (p, singular_values) = null_vector(&a)?;
    let second_smallest = singular_values.get(10).copied().unwrap_or(0.0);
    if second_smallest <= 1e-10 * singular_values.first().copied().unwrap_or(0.0) {
        return Err(degenerate(
            "the DLT system has more than one solution: the points lie on a degenerate \
             configuration (e.g. a twisted cubic through the camera centre); add points",
        ));
    }
    let pn = Matrix3x4::from_row_slice(p.as_slice());
    let t2_inv = t2
        .try_inverse()
        .ok_or_else(|| degenerate("image point normalisation is singular"))?;
    let p = t2_inv * pn * t3;
    normalize_projection(&p, p_in_world)
}

/// Scales `P` to unit-norm `P[2, 0..3]` and positive depth for most points.
fn normalize_projection(p: &Matrix3x4<f64>, p_in_world: &[Vector3<f64>]) -> Result<Matrix3x4<f64>> {
    let scale = p.fixed_view::<1, 3>(2, 0).norm();
    if !(scale.is_finite() && scale > 0.0) {
        return Err(degenerate(
            "the projection matrix has a zero principal-axis row: the camera is at infinity",
        ));
    }
    let p = p / scale;
    let in_front = p_in_world
        .iter()
        .filter(|x| (p.row(2) * x.push(1.0))[0] > 0.0)
        .count();
    Ok(if 2 * in_front >= p_in_world.len() {
        p
    } else {
        -p
    })
}

/// RQ decomposition `m = K R` with `K` upper triangular with non-negative diagonal and `R`
/// orthogonal.
///
/// `det(R)` has the sign of `det(m)`: pass a matrix with positive determinant (as
/// [`decompose_projection`] does) to get a rotation. Computed from the QR decomposition of the
/// row-reversed transpose. A non-finite `m` gives non-finite factors.
pub fn rq_decomposition(m: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    // With E the exchange matrix, (E m)^T = Q U gives m = (E U^T E)(E Q^T), and E U^T E is
    // upper triangular.
    let e = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (e * m).transpose().qr();
    let (q, u) = (qr.q(), qr.r());
    let mut k = e * u.transpose() * e;
    let mut r = e * q.transpose();
    // Make K's diagonal non-negative: K D D R with D = diag(+-1).
    for i in 0..3 {
        if k[(i, i)] < 0.0 {
            k.column_mut(i).neg_mut();
            r.row_mut(i).neg_mut();
        }
    }
    (k, r)
}

/// Splits `P ~ K [R | -R C]` into the camera matrix `K` (upper triangular, positive diagonal,
/// `K[(2,2)] = 1`, pixels), the rotation `R` of `cam_from_world` (det +1) and the camera centre
/// `C` in world coordinates.
///
/// The overall sign of `P` is irrelevant. Errors when `P` is not finite or its left 3x3 block is
/// singular (a camera at infinity).
pub fn decompose_projection(
    p: &Matrix3x4<f64>,
) -> Result<(Matrix3<f64>, Matrix3<f64>, Vector3<f64>)> {
    if !p.iter().all(|v| v.is_finite()) {
        return Err(non_finite("projection matrix"));
    }
    let mut m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into();
    let mut p4: Vector3<f64> = p.column(3).into();
    let det = m.determinant();
    if det.abs() <= 1e-12 * m.norm().powi(3) || det == 0.0 {
        return Err(degenerate(
            "the left 3x3 block of P is singular: the camera centre is at infinity (affine \
             camera), which K [R | t] cannot represent",
        ));
    }
    if det < 0.0 {
        m = -m;
        p4 = -p4;
    }
    let center = -(m
        .try_inverse()
        .ok_or_else(|| degenerate("the left 3x3 block of P is not invertible"))?
        * p4);
    let (k, r) = rq_decomposition(&m);
    let k22 = k[(2, 2)];
    if !(k22.is_finite() && k22 > 0.0) {
        return Err(degenerate("K[(2,2)] vanished in the RQ decomposition of P"));
    }
    Ok((k / k22, r, center))
}

/// The reprojection problem over the 11 free entries of `P` (one entry held fixed for scale).
struct ProjectionProblem<'a> {
    p_in_world: &'a [Vector3<f64>],
    px: &'a [Vector2<f64>],
    fixed: usize,
    fixed_value: f64,
}

impl ProjectionProblem<'_> {
    fn matrix(&self, x: &DVector<f64>) -> Matrix3x4<f64> {
        let mut entries = [0.0; 12];
        let mut free = x.iter();
        for (k, e) in entries.iter_mut().enumerate() {
            *e = if k == self.fixed {
                self.fixed_value
            } else {
                free.next().copied().unwrap_or(0.0)
            };
        }
        Matrix3x4::from_row_slice(&entries)
    }
}

impl LeastSquaresProblem for ProjectionProblem<'_> {
    fn num_params(&self) -> usize {
        11
    }
    fn num_residuals(&self) -> usize {
        2 * self.px.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<()> {
        let p = self.matrix(x);
        for (i, (w, q)) in self.p_in_world.iter().zip(self.px).enumerate() {
            let xh = Vector4::new(w.x, w.y, w.z, 1.0);
            let h = p * xh;
            if h.z <= 0.0 {
                return Err(degenerate("a point is behind the camera"));
            }
            let (u, v) = (h.x / h.z, h.y / h.z);
            residuals[2 * i] = u - q.x;
            residuals[2 * i + 1] = v - q.y;
            let Some(jac) = jacobian.as_deref_mut() else {
                continue;
            };
            let mut col = 0;
            for entry in 0..12 {
                if entry == self.fixed {
                    continue;
                }
                let (row, k) = (entry / 4, entry % 4);
                let xk = xh[k] / h.z;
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

/// Refines `initial` by Levenberg-Marquardt on the reprojection error
/// `sum |px_i - P(X_i)|^2` (pixels): the maximum-likelihood `P` for isotropic Gaussian pixel
/// noise, with `P` normalised as in [`dlt_projection_matrix`].
///
/// Errors as [`dlt_projection_matrix`], and when a point is behind the camera under `initial`.
pub fn refine_projection_matrix(
    p_in_world: &[Vector3<f64>],
    px: &[Vector2<f64>],
    initial: &Matrix3x4<f64>,
) -> Result<Matrix3x4<f64>> {
    check_inputs(p_in_world, px)?;
    let initial = normalize_projection(initial, p_in_world)?;
    let row_major: Vec<f64> = initial.transpose().iter().copied().collect();
    let fixed = (0..12)
        .max_by(|&a, &b| row_major[a].abs().total_cmp(&row_major[b].abs()))
        .unwrap_or(11);
    let problem = ProjectionProblem {
        p_in_world,
        px,
        fixed,
        fixed_value: row_major[fixed],
    };
    let x0 = DVector::from_iterator(
        11,
        row_major
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != fixed)
            .map(|(_, v)| *v),
    );
    let summary = levenberg_marquardt(&problem, x0, &LmOptions::default())?;
    normalize_projection(&problem.matrix(&summary.x), p_in_world)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lm::finite_difference_jacobian;
    use crate::rotation::{angle_axis_to_matrix, matrix_to_angle_axis};
    use crate::GeomError;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    fn camera() -> (Matrix3<f64>, Matrix3<f64>, Vector3<f64>) {
        let k = Matrix3::new(1200.0, 0.0, 640.0, 0.0, 1180.0, 480.0, 0.0, 0.0, 1.0);
        let r = angle_axis_to_matrix(&Vector3::new(0.1, -0.2, 0.05));
        let c = Vector3::new(0.3, -0.2, -6.0);
        (k, r, c)
    }

    fn projection(k: &Matrix3<f64>, r: &Matrix3<f64>, c: &Vector3<f64>) -> Matrix3x4<f64> {
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
        rt.set_column(3, &(-(r * c)));
        k * rt
    }

    fn project(p: &Matrix3x4<f64>, x: &Vector3<f64>) -> Vector2<f64> {
        let h = p * x.push(1.0);
        h.xy() / h.z
    }

    /// A 3D field: a cube of half-width 1 around the world origin, 6 units in front.
    fn field(rng: &mut StdRng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)))
            .collect()
    }

    #[test]
    fn rq_recovers_upper_triangular_and_rotation() {
        let (_, r, _) = camera();
        let k = Matrix3::new(1200.0, 3.0, 640.0, 0.0, 1180.0, 480.0, 0.0, 0.0, 1.0);
        let (k2, r2) = rq_decomposition(&(k * r * 2.5));
        assert!((k2 / k2[(2, 2)] - k).amax() < 1e-9);
        assert!((r2 - r).amax() < 1e-12);
        assert!((r2.determinant() - 1.0).abs() < 1e-12);
        assert!(k2[(1, 0)] == 0.0 && k2[(2, 0)] == 0.0 && k2[(2, 1)].abs() == 0.0);
    }

    #[test]
    fn exact_dlt_recovers_the_camera() {
        let mut rng = StdRng::seed_from_u64(40);
        let (k, r, c) = camera();
        let p = projection(&k, &r, &c);
        let world = field(&mut rng, 6);
        let px: Vec<_> = world.iter().map(|x| project(&p, x)).collect();
        let est = dlt_projection_matrix(&world, &px).unwrap();
        let (k2, r2, c2) = decompose_projection(&est).unwrap();
        assert!((k2 - k).amax() < 1e-6, "{k2}");
        assert!((r2 - r).amax() < 1e-9);
        assert!((c2 - c).amax() < 1e-9);
        // The sign does not matter to the decomposition.
        let (k3, r3, _) = decompose_projection(&(-est)).unwrap();
        assert!((k3 - k2).amax() < 1e-9 && (r3 - r2).amax() < 1e-12);
    }

    /// Parameters (fx, fy, skew, cx, cy, r (3), C (3)) to a projection matrix.
    fn params_to_p(x: &DVector<f64>) -> Matrix3x4<f64> {
        let k = Matrix3::new(x[0], x[2], x[3], 0.0, x[1], x[4], 0.0, 0.0, 1.0);
        let r = angle_axis_to_matrix(&Vector3::new(x[5], x[6], x[7]));
        projection(&k, &r, &Vector3::new(x[8], x[9], x[10]))
    }

    struct Pixels<'a>(&'a [Vector3<f64>]);

    impl LeastSquaresProblem for Pixels<'_> {
        fn num_params(&self) -> usize {
            11
        }
        fn num_residuals(&self) -> usize {
            2 * self.0.len()
        }
        fn evaluate(
            &self,
            x: &DVector<f64>,
            r: &mut DVector<f64>,
            _: Option<&mut DMatrix<f64>>,
        ) -> Result<()> {
            let p = params_to_p(x);
            for (i, w) in self.0.iter().enumerate() {
                let q = project(&p, w);
                r[2 * i] = q.x;
                r[2 * i + 1] = q.y;
            }
            Ok(())
        }
    }

    #[test]
    fn noisy_resection_is_within_predicted_standard_errors() {
        let mut rng = StdRng::seed_from_u64(41);
        let sigma = 0.5;
        let noise = Normal::new(0.0, sigma).unwrap();
        let (k, r, c) = camera();
        let p = projection(&k, &r, &c);
        let world = field(&mut rng, 60);
        let px: Vec<_> = world
            .iter()
            .map(|x| project(&p, x) + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
            .collect();
        let dlt = dlt_projection_matrix(&world, &px).unwrap();
        let ml = refine_projection_matrix(&world, &px, &dlt).unwrap();
        // Predicted precision: linearise pixels in (fx, fy, s, cx, cy, r, C); with isotropic
        // noise the ML covariance is sigma^2 (J^T J)^-1. Each ML parameter lies within 4
        // standard errors (two-sided probability 6e-5 per parameter).
        let truth = DVector::from_vec(vec![
            k[(0, 0)],
            k[(1, 1)],
            0.0,
            k[(0, 2)],
            k[(1, 2)],
            0.1,
            -0.2,
            0.05,
            c.x,
            c.y,
            c.z,
        ]);
        let j = finite_difference_jacobian(&Pixels(&world), &truth, 1e-6).unwrap();
        let cov = (j.transpose() * &j).try_inverse().unwrap() * (sigma * sigma);
        let (k2, r2, c2) = decompose_projection(&ml).unwrap();
        let rvec = matrix_to_angle_axis(&r2);
        let est = [
            k2[(0, 0)],
            k2[(1, 1)],
            k2[(0, 1)],
            k2[(0, 2)],
            k2[(1, 2)],
            rvec.x,
            rvec.y,
            rvec.z,
            c2.x,
            c2.y,
            c2.z,
        ];
        for (i, e) in est.iter().enumerate() {
            let se = cov[(i, i)].sqrt();
            assert!(
                (e - truth[i]).abs() < 4.0 * se,
                "param {i}: {e} vs {} (se {se})",
                truth[i]
            );
        }
        // Predicted pixels at the data: sum |P_est X - P_true X|^2 / sigma^2 ~ chi2(11) for
        // ML; 99.9% quantile 31.3. The DLT is near-ML after normalisation; allow twice that.
        let chi2 = |q: &Matrix3x4<f64>| -> f64 {
            world
                .iter()
                .map(|x| (project(q, x) - project(&p, x)).norm_squared())
                .sum::<f64>()
                / (sigma * sigma)
        };
        assert!(chi2(&ml) < 31.3, "ml chi2 {}", chi2(&ml));
        assert!(chi2(&dlt) < 2.0 * 31.3, "dlt chi2 {}", chi2(&dlt));
    }

    #[test]
    fn projection_jacobian_matches_finite_differences() {
        let mut rng = StdRng::seed_from_u64(42);
        let (k, r, c) = camera();
        let p = projection(&k, &r, &c) / 1000.0;
        let world = field(&mut rng, 7);
        let px: Vec<_> = world.iter().map(|x| project(&p, x)).collect();
        let row_major: Vec<f64> = p.transpose().iter().copied().collect();
        let problem = ProjectionProblem {
            p_in_world: &world,
            px: &px,
            fixed: 11,
            fixed_value: row_major[11],
        };
        let x = DVector::from_row_slice(&row_major[..11]);
        let mut res = DVector::zeros(14);
        let mut jac = DMatrix::zeros(14, 11);
        problem.evaluate(&x, &mut res, Some(&mut jac)).unwrap();
        let fd = finite_difference_jacobian(&problem, &x, 1e-7).unwrap();
        for (a, b) in jac.iter().zip(fd.iter()) {
            assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn coplanar_and_bad_inputs_are_errors() {
        let mut rng = StdRng::seed_from_u64(43);
        let (k, r, c) = camera();
        let p = projection(&k, &r, &c);
        let mut world = field(&mut rng, 10);
        for w in &mut world {
            w.z = 0.5 * w.x - 0.2 * w.y;
        }
        let px: Vec<_> = world.iter().map(|x| project(&p, x)).collect();
        assert!(matches!(
            dlt_projection_matrix(&world, &px),
            Err(GeomError::Degenerate { .. })
        ));
        assert!(matches!(
            dlt_projection_matrix(&world[..5], &px[..5]),
            Err(GeomError::TooFewPoints { needed: 6, got: 5 })
        ));
        assert!(matches!(
            dlt_projection_matrix(&world, &px[..9]),
            Err(GeomError::InvalidInput { .. })
        ));
        let mut bad = px.clone();
        bad[0].x = f64::INFINITY;
        assert!(dlt_projection_matrix(&world, &bad).is_err());
        assert!(decompose_projection(&Matrix3x4::zeros()).is_err());
        assert!(decompose_projection(&Matrix3x4::from_element(f64::NAN)).is_err());
    }
}
