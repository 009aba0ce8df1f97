//! Zhang's closed-form intrinsics from plane-to-image homographies.
//!
//! Each homography H = K [r1 r2 t] (up to scale) of a plane z = 0 gives two linear constraints on
//! the symmetric B = K^-T K^-1 (h1^T B h2 = 0, h1^T B h1 = h2^T B h2). Stacked for all images,
//! b = (B11, B12, B22, B13, B23, B33) is the null vector of V, and K follows from B in closed form.
//! With two images only, zero skew (B12 = 0) is added as a constraint.

use collinear_geom::transform::Rigid3;
use nalgebra::{DMatrix, Matrix3, Vector3, Vector6};

use crate::{CalibError, Result};

fn v_row(h: &Matrix3<f64>, i: usize, j: usize) -> Vector6<f64> {
    let (hi, hj) = (h.column(i), h.column(j));
    Vector6::new(
        hi[0] * hj[0],
        hi[0] * hj[1] + hi[1] * hj[0],
        hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2],
        hi[2] * hj[1] + hi[1] * hj[2],
        hi[2] * hj[2],
    )
}

/// Upper-triangular K (pixels, K[(2,2)] = 1) from the homographies (target plane -> pixels) of at
/// least two images of a plane in different orientations.
pub fn intrinsics_from_homographies(homographies: &[Matrix3<f64>]) -> Result<Matrix3<f64>> {
    if homographies.len() < 2 {
        return Err(CalibError::TooFewImages {
            usable: homographies.len(),
            total: homographies.len(),
            needed: 2,
            hint:
                "a planar target needs at least two (better ten or more) views at different tilts"
                    .into(),
        });
    }
    let zero_skew_rows = usize::from(homographies.len() < 3);
    let mut v = DMatrix::zeros(2 * homographies.len() + zero_skew_rows, 6);
    for (k, h) in homographies.iter().enumerate() {
        // Scale each homography to unit norm so that every image weighs the same.
        let h = h / h.norm();
        v.row_mut(2 * k).copy_from(&v_row(&h, 0, 1).transpose());
        v.row_mut(2 * k + 1)
            .copy_from(&(v_row(&h, 0, 0) - v_row(&h, 1, 1)).transpose());
    }
    if zero_skew_rows == 1 {
        v[(2 * homographies.len(), 1)] = 1.0;
    }
    let b = null_vector(&v)?;
    k_from_b(&b)
}

fn null_vector(v: &DMatrix<f64>) -> Result<Vector6<f64>> {
    let vtv = v.transpose() * v;
    let eig = vtv.symmetric_eigen();
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or_else(|| CalibError::Undetermined("empty constraint system".into()))?;
    let col = eig.eigenvectors.column(imin);
    Ok(Vector6::new(col[0], col[1], col[2], col[3], col[4], col[5]))
}

fn k_from_b(b: &Vector6<f64>) -> Result<Matrix3<f64>> {
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let undetermined = || {
        CalibError::Undetermined(
            "the views of the plane do not constrain the focal length (are they all parallel to each other? tilt the target by 20 degrees or more in different directions)"
                .into(),
        )
    };
    let denom = b11 * b22 - b12 * b12;
    if denom.abs() < f64::EPSILON * (b11 * b22).abs() || b11 == 0.0 {
        return Err(undetermined());
    }
    let v0 = (b12 * b13 - b11 * b23) / denom;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha_sq = lambda / b11;
    let beta_sq = lambda * b11 / denom;
    if !(alpha_sq > 0.0 && beta_sq > 0.0) {
        return Err(undetermined());
    }
    let (alpha, beta) = (alpha_sq.sqrt(), beta_sq.sqrt());
    let gamma = -b12 * alpha * alpha * beta / lambda;
    let u0 = gamma * v0 / beta - b13 * alpha * alpha / lambda;
    let k = Matrix3::new(alpha, gamma, u0, 0.0, beta, v0, 0.0, 0.0, 1.0);
    if k.iter().all(|x| x.is_finite()) {
        Ok(k)
    } else {
        Err(undetermined())
    }
}

/// `cam_from_target` from K and the homography (target plane z = 0 -> pixels), with the rotation
/// projected onto the nearest orthonormal matrix and the plane in front of the camera.
pub fn pose_from_homography(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Result<Rigid3> {
    let k_inv = k
        .try_inverse()
        .ok_or_else(|| CalibError::InvalidInput("the camera matrix K is singular".into()))?;
    let m = k_inv * h;
    // The target must lie in front of the camera (t_z > 0); pick the sign of the scale for that.
    let sign = if m[(2, 2)] < 0.0 { -1.0 } else { 1.0 };
    pose_from_ray_homography(&(m * sign))
}

/// `cam_from_target` from M = s [r1 r2 t] with s > 0, such as a plane-to-ray homography whose
/// sign is that of the rays ([`collinear_geom::homography::estimate_ray_homography`]), so the
/// plane may lie anywhere around the camera, behind its image plane included: s from the mean
/// length of the first two columns, the rotation the nearest orthonormal matrix to
/// [r1 r2 r1 x r2].
pub fn pose_from_ray_homography(m: &Matrix3<f64>) -> Result<Rigid3> {
    let scale = 2.0 / (m.column(0).norm() + m.column(1).norm());
    if !scale.is_finite() {
        return Err(CalibError::Undetermined("degenerate homography".into()));
    }
    let r1: Vector3<f64> = m.column(0) * scale;
    let r2: Vector3<f64> = m.column(1) * scale;
    let t: Vector3<f64> = m.column(2) * scale;
    let approx = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = approx.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(CalibError::Undetermined("degenerate homography".into()));
    };
    let mut rotation = u * v_t;
    if rotation.determinant() < 0.0 {
        let mut u = u;
        u.column_mut(2).neg_mut();
        rotation = u * v_t;
    }
    Ok(Rigid3 {
        rotation,
        translation: t,
    })
}

/// Focal lengths (fx, fy) from the homographies with the principal point held at `principal_point`
/// and zero skew, as OpenCV's initialisation does: with B = K^-T K^-1 = diag(1/fx^2, 1/fy^2, 1)
/// after moving the principal point to the origin, Zhang's two constraints per image are linear
/// in (1/fx^2, 1/fy^2). Far steadier than the full closed form when the images are distorted, so
/// it is the starting point of refinement; the principal point is then estimated there.
pub fn focal_from_homographies(
    homographies: &[Matrix3<f64>],
    principal_point: (f64, f64),
) -> Result<Matrix3<f64>> {
    let (cx, cy) = principal_point;
    let shift = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    let mut a = DMatrix::zeros(2 * homographies.len(), 2);
    let mut b = nalgebra::DVector::zeros(2 * homographies.len());
    for (k, h) in homographies.iter().enumerate() {
        let h = shift * h;
        let h = h / h.norm();
        let (h1, h2) = (h.column(0), h.column(1));
        a[(2 * k, 0)] = h1[0] * h2[0];
        a[(2 * k, 1)] = h1[1] * h2[1];
        b[2 * k] = -h1[2] * h2[2];
        a[(2 * k + 1, 0)] = h1[0] * h1[0] - h2[0] * h2[0];
        a[(2 * k + 1, 1)] = h1[1] * h1[1] - h2[1] * h2[1];
        b[2 * k + 1] = -(h1[2] * h1[2] - h2[2] * h2[2]);
    }
    let undetermined = || {
        CalibError::Undetermined(
            "the views of the plane do not constrain the focal length (are they all parallel to the image? tilt the target by 20 degrees or more in different directions)"
                .into(),
        )
    };
    let solution = (a.transpose() * &a)
        .cholesky()
        .map(|c| c.solve(&(a.transpose() * b)))
        .ok_or_else(undetermined)?;
    let (inv_fx2, inv_fy2) = (solution[0], solution[1]);
    if !(inv_fx2 > 0.0 && inv_fy2 > 0.0) {
        return Err(undetermined());
    }
    Ok(Matrix3::new(
        inv_fx2.sqrt().recip(),
        0.0,
        cx,
        0.0,
        inv_fy2.sqrt().recip(),
        cy,
        0.0,
        0.0,
        1.0,
    ))
}
