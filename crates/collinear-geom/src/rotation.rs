//! Rotations: angle-axis (Rodrigues), unit quaternions, axis rotations and omega-phi-kappa.
//!
//! All rotations are active and right-handed: `R * p` rotates the vector `p`; it does not
//! re-express a fixed vector in a rotated frame. A rotation used as a frame change is named
//! `a_from_b` and maps coordinates in frame `b` to frame `a` (`docs/conventions.md`).
//!
//! Angle-axis vectors `r` encode the rotation by `|r|` radians about `r / |r|`. Unit
//! quaternions are stored `[w, x, y, z]` with `w >= 0`. Angles are radians.

use nalgebra::{Matrix3, Vector3};

use crate::error::{non_finite, Result};

/// Below this angle (radians) the Rodrigues coefficients switch to their Taylor series, whose
/// truncation error `theta^4 / 120 ~ 1e-18` is then below round-off.
const SMALL_ANGLE: f64 = 1e-4;

/// The cross-product matrix: `skew(a) * b = a x b`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `sin(t)/t`, `(1 - cos t)/t^2` and `(t - sin t)/t^3` for `t = |r|`, exact at `t = 0`.
fn rodrigues_coefficients(theta: f64) -> (f64, f64, f64) {
    if theta < SMALL_ANGLE {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let (s, c) = theta.sin_cos();
        let t2 = theta * theta;
        (s / theta, (1.0 - c) / t2, (theta - s) / (t2 * theta))
    }
}

/// The rotation matrix of the angle-axis vector `r` (Rodrigues' formula; radians).
///
/// Accurate and NaN-free at and near `r = 0`. A non-finite `r` gives a non-finite matrix.
pub fn angle_axis_to_matrix(r: &Vector3<f64>) -> Matrix3<f64> {
    let (a, b, _) = rodrigues_coefficients(r.norm());
    let k = skew(r);
    Matrix3::identity() + k * a + k * k * b
}

/// The angle-axis vector of the rotation matrix `m`, with angle in `[0, pi]`.
///
/// `m` should be a rotation (orthonormal, det +1); small departures are tolerated. Accurate near
/// 0 (series) and near pi (the axis is read from the symmetric part, whose sign is fixed by the
/// antisymmetric part). At exactly pi both `r` and `-r` are valid; which one comes back depends
/// on the last bits of `m`.
pub fn matrix_to_angle_axis(m: &Matrix3<f64>) -> Vector3<f64> {
    // sin(theta) * axis, from the antisymmetric part.
    let w = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5;
    let cos_theta = ((m.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let sin_theta = w.norm();
    let theta = sin_theta.atan2(cos_theta);
    if cos_theta > -0.5 {
        // Away from pi: theta / sin(theta) is well conditioned (and ~1 + theta^2 / 6 near 0).
        let scale = if theta < SMALL_ANGLE {
            1.0 + theta * theta / 6.0
        } else {
            theta / sin_theta
        };
        return w * scale;
    }
    // Near pi, sin(theta) is small and inaccurate as a scale, but the symmetric part
    // (m + m^T)/2 - cos(theta) I = (1 - cos(theta)) a a^T gives the axis a up to sign.
    let sym = (m + m.transpose()) * 0.5 - Matrix3::identity() * cos_theta;
    let d = sym.diagonal();
    let k = if d.x >= d.y && d.x >= d.z {
        0
    } else if d.y >= d.z {
        1
    } else {
        2
    };
    let col: Vector3<f64> = sym.column(k).into();
    let mut axis = col / col.norm();
    if axis.dot(&w) < 0.0 {
        axis = -axis;
    }
    axis * theta
}

/// `R p`, its derivative with respect to the angle-axis components `r` (3x3, rows = components
/// of `R p`), and its derivative with respect to `p` (which is `R`).
///
/// The derivative is exact, not the small-perturbation approximation `-[R p]x`:
/// `d(R p)/dr = -[R p]x J_l(r)` with the left Jacobian of SO(3)
/// `J_l = I + (1 - cos t)/t^2 [r]x + (t - sin t)/t^3 [r]x^2`, `t = |r|`, evaluated by series
/// near `t = 0`.
pub fn rotate_point_with_jacobians(
    r: &Vector3<f64>,
    p: &Vector3<f64>,
) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (rot, left_jacobian) = rotation_with_left_jacobian(r);
    let rp = rot * p;
    let d_rp_d_r = -skew(&rp) * left_jacobian;
    (rp, d_rp_d_r, rot)
}

/// `R(r)` and the left Jacobian `J_l(r)` of [`rotate_point_with_jacobians`], the parts that
/// depend on the angle-axis vector only: with them, `R p` and `d(R p)/dr = -[R p]x J_l` of many
/// points cost a few products each, with the very numbers that function gives.
pub fn rotation_with_left_jacobian(r: &Vector3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let (a, b, c) = rodrigues_coefficients(r.norm());
    let k = skew(r);
    let k2 = k * k;
    let rot = Matrix3::identity() + k * a + k2 * b;
    let left_jacobian = Matrix3::identity() + k * b + k2 * c;
    (rot, left_jacobian)
}

/// Rotation about the x axis by `a` radians (right-handed, active).
pub fn rx(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about the y axis by `a` radians (right-handed, active).
pub fn ry(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about the z axis by `a` radians (right-handed, active).
pub fn rz(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// The rotation matrix of the unit quaternion `[w, x, y, z]`.
///
/// The quaternion is normalised first, so any non-zero multiple works; a zero or non-finite
/// quaternion gives a non-finite matrix.
pub fn quaternion_to_matrix(q: [f64; 4]) -> Matrix3<f64> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// The unit quaternion `[w, x, y, z]` (with `w >= 0`) of the rotation matrix `m`.
///
/// Shepperd's method: the largest of `w, x, y, z` is computed from the diagonal and the others
/// from off-diagonal sums, which stays accurate for every rotation.
pub fn matrix_to_quaternion(m: &Matrix3<f64>) -> [f64; 4] {
    let t = m.trace();
    let (m00, m11, m22) = (m[(0, 0)], m[(1, 1)], m[(2, 2)]);
    let q = if t >= m00 && t >= m11 && t >= m22 {
        let s = 2.0 * (1.0 + t).sqrt();
        [
            0.25 * s,
            (m[(2, 1)] - m[(1, 2)]) / s,
            (m[(0, 2)] - m[(2, 0)]) / s,
            (m[(1, 0)] - m[(0, 1)]) / s,
        ]
    } else if m00 >= m11 && m00 >= m22 {
        let s = 2.0 * (1.0 + m00 - m11 - m22).sqrt();
        [
            (m[(2, 1)] - m[(1, 2)]) / s,
            0.25 * s,
            (m[(0, 1)] + m[(1, 0)]) / s,
            (m[(0, 2)] + m[(2, 0)]) / s,
        ]
    } else if m11 >= m22 {
        let s = 2.0 * (1.0 + m11 - m00 - m22).sqrt();
        [
            (m[(0, 2)] - m[(2, 0)]) / s,
            (m[(0, 1)] + m[(1, 0)]) / s,
            0.25 * s,
            (m[(1, 2)] + m[(2, 1)]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + m22 - m00 - m11).sqrt();
        [
            (m[(1, 0)] - m[(0, 1)]) / s,
            (m[(0, 2)] + m[(2, 0)]) / s,
            (m[(1, 2)] + m[(2, 1)]) / s,
            0.25 * s,
        ]
    };
    canonical_quaternion(q)
}

/// Normalises `q` and flips its sign so that `w >= 0`.
fn canonical_quaternion(q: [f64; 4]) -> [f64; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// The unit quaternion `[w, x, y, z]` (with `w >= 0`) of the angle-axis vector `r`.
pub fn angle_axis_to_quaternion(r: &Vector3<f64>) -> [f64; 4] {
    let theta = r.norm();
    let half = 0.5 * theta;
    // sin(theta/2) / theta, with its series near 0.
    let k = if theta < SMALL_ANGLE {
        0.5 - theta * theta / 48.0
    } else {
        half.sin() / theta
    };
    canonical_quaternion([half.cos(), r.x * k, r.y * k, r.z * k])
}

/// The angle-axis vector (angle in `[0, pi]`) of the quaternion `[w, x, y, z]` (normalised
/// first; either sign).
pub fn quaternion_to_angle_axis(q: [f64; 4]) -> Vector3<f64> {
    let [w, x, y, z] = canonical_quaternion(q);
    let v = Vector3::new(x, y, z);
    let s = v.norm();
    // theta = 2 atan2(s, w); theta / s -> 2 / w as s -> 0.
    let scale = if s < 1e-8 {
        2.0 / w
    } else {
        2.0 * s.atan2(w) / s
    };
    v * scale
}

/// `R = Rx(omega) * Ry(phi) * Rz(kappa)` (radians), as a plain matrix.
///
/// Applied to a vector, this rotates first by kappa about z, then by phi about y, then by
/// omega about x, all about the fixed axes. In the classical photogrammetric convention (Kraus)
/// this `R` is `world_from_photo`, where the photo frame has x right, y up and z pointing back
/// out of the camera; [`cam_from_world_from_omega_phi_kappa`] turns it into collinear's
/// `cam_from_world` (x right, y down, z forward).
pub fn omega_phi_kappa_to_matrix(omega: f64, phi: f64, kappa: f64) -> Matrix3<f64> {
    rx(omega) * ry(phi) * rz(kappa)
}

/// Inverse of [`omega_phi_kappa_to_matrix`]: `(omega, phi, kappa)` with omega and kappa in
/// `(-pi, pi]` and phi in `[-pi/2, pi/2]`.
///
/// Omega is read first; kappa and phi are then read from `Rx(-omega) * m`, so the returned
/// angles reproduce `m` even close to gimbal lock. At gimbal lock (phi = +-pi/2, where only
/// omega + kappa or omega - kappa is defined) omega is set to 0 and the whole rotation about
/// the common axis goes into kappa.
pub fn matrix_to_omega_phi_kappa(m: &Matrix3<f64>) -> (f64, f64, f64) {
    // R12 = -sin(omega) cos(phi), R22 = cos(omega) cos(phi).
    let (r12, r22) = (m[(1, 2)], m[(2, 2)]);
    let omega = if r12.hypot(r22) < 1e-12 {
        0.0
    } else {
        (-r12).atan2(r22)
    };
    // Rx(-omega) m = Ry(phi) Rz(kappa) = [[cp ck, -cp sk, sp], [sk, ck, 0], [-sp ck, sp sk, cp]].
    let n = rx(-omega) * m;
    let kappa = n[(1, 0)].atan2(n[(1, 1)]);
    let cos_phi = n[(0, 0)].hypot(n[(0, 1)]).max(n[(2, 2)]);
    let phi = n[(0, 2)].atan2(cos_phi.max(0.0));
    (omega, phi, kappa)
}

/// Rotation from collinear's camera frame (x right, y down, z forward) to the classical
/// photogrammetric photo frame (x right, y up, z backward); it is its own inverse.
pub fn photo_from_cam() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// `cam_from_world` for photogrammetric angles `(omega, phi, kappa)` (radians), where
/// `Rx(omega) Ry(phi) Rz(kappa)` is `world_from_photo` (Kraus' convention; see
/// [`omega_phi_kappa_to_matrix`]).
pub fn cam_from_world_from_omega_phi_kappa(omega: f64, phi: f64, kappa: f64) -> Matrix3<f64> {
    let world_from_photo = omega_phi_kappa_to_matrix(omega, phi, kappa);
    photo_from_cam() * world_from_photo.transpose()
}

/// Inverse of [`cam_from_world_from_omega_phi_kappa`].
pub fn omega_phi_kappa_from_cam_from_world(cam_from_world: &Matrix3<f64>) -> (f64, f64, f64) {
    let world_from_photo = (photo_from_cam() * cam_from_world).transpose();
    matrix_to_omega_phi_kappa(&world_from_photo)
}

/// The rotation nearest to `m` in the Frobenius norm (`U V^T` from its SVD, with the sign of the
/// last singular vector flipped when needed so that det = +1).
///
/// Errors when `m` is not finite or the SVD does not converge.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(non_finite("matrix to orthonormalise"));
    }
    let svd = m
        .try_svd(true, true, f64::EPSILON, 1000)
        .ok_or_else(|| non_finite("SVD of the matrix to orthonormalise did not converge"))?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(non_finite("SVD did not return singular vectors"));
    };
    // Flip the direction of the smallest singular value: that is the cheapest fix in Frobenius norm.
    let k = svd.singular_values.imin();
    let mut d = Vector3::new(1.0, 1.0, 1.0);
    if (u * v_t).determinant() < 0.0 {
        d[k] = -1.0;
    }
    Ok(u * Matrix3::from_diagonal(&d) * v_t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::PI;

    fn random_unit(rng: &mut StdRng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }

    fn random_angle_axis(rng: &mut StdRng) -> Vector3<f64> {
        random_unit(rng) * rng.random_range(0.0..PI)
    }

    fn assert_orthonormal(m: &Matrix3<f64>) {
        assert!((m.transpose() * m - Matrix3::identity()).amax() < 1e-14);
        assert!((m.determinant() - 1.0).abs() < 1e-14);
    }

    #[test]
    fn rodrigues_matches_axis_rotations() {
        let a = 0.7;
        assert!((angle_axis_to_matrix(&Vector3::new(a, 0.0, 0.0)) - rx(a)).amax() < 1e-15);
        assert!((angle_axis_to_matrix(&Vector3::new(0.0, a, 0.0)) - ry(a)).amax() < 1e-15);
        assert!((angle_axis_to_matrix(&Vector3::new(0.0, 0.0, a)) - rz(a)).amax() < 1e-15);
        // Right-handed: rotating x by +90 degrees about z gives y.
        let y = rz(PI / 2.0) * Vector3::x();
        assert!((y - Vector3::y()).amax() < 1e-15);
    }

    #[test]
    fn angle_axis_round_trips_for_random_small_and_near_pi_rotations() {
        let mut rng = StdRng::seed_from_u64(1);
        let mut cases: Vec<Vector3<f64>> = (0..200).map(|_| random_angle_axis(&mut rng)).collect();
        for scale in [0.0, 1e-12, 1e-8, 1e-5, 1e-4, 2e-4, 1e-2] {
            cases.push(random_unit(&mut rng) * scale);
        }
        for delta in [1e-3, 1e-6, 1e-9] {
            cases.push(random_unit(&mut rng) * (PI - delta));
        }
        for r in cases {
            let m = angle_axis_to_matrix(&r);
            assert_orthonormal(&m);
            let back = matrix_to_angle_axis(&m);
            // Near pi, theta is recovered from atan2 with error ~ eps / sin(theta) in the axis,
            // but the rotation itself is always accurate to ~ eps: compare matrices there.
            if r.norm() < PI - 1e-4 {
                assert!((back - r).amax() < 1e-12, "{r:?} -> {back:?}");
            }
            assert!((angle_axis_to_matrix(&back) - m).amax() < 1e-13, "{r:?}");
        }
    }

    #[test]
    fn angle_axis_at_exactly_pi_is_a_valid_axis() {
        for axis in [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, 2.0, -2.0) / 3.0,
        ] {
            let m = angle_axis_to_matrix(&(axis * PI));
            let r = matrix_to_angle_axis(&m);
            assert!((r.norm() - PI).abs() < 1e-12);
            assert!((r.normalize().cross(&axis)).norm() < 1e-12);
        }
    }

    fn fd_rotation_jacobian(r: &Vector3<f64>, p: &Vector3<f64>) -> Matrix3<f64> {
        let h = 1e-6;
        let mut j = Matrix3::zeros();
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = h;
            let col = (angle_axis_to_matrix(&(r + e)) * p - angle_axis_to_matrix(&(r - e)) * p)
                / (2.0 * h);
            j.set_column(k, &col);
        }
        j
    }

    /// The per-rotation parts give exactly the numbers of the per-point function.
    #[test]
    fn rotation_with_left_jacobian_reproduces_rotate_point() {
        let mut rng = StdRng::seed_from_u64(3);
        for r in [
            Vector3::zeros(),
            random_unit(&mut rng) * 1e-9,
            random_angle_axis(&mut rng),
        ] {
            let (rot, left_jacobian) = rotation_with_left_jacobian(&r);
            for _ in 0..5 {
                let p = random_unit(&mut rng) * 3.0;
                let (rp, d_r, d_p) = rotate_point_with_jacobians(&r, &p);
                assert_eq!(rot * p, rp);
                assert_eq!(-skew(&rp) * left_jacobian, d_r);
                assert_eq!(rot, d_p);
            }
        }
    }

    #[test]
    fn rotate_point_jacobian_matches_finite_differences() {
        let mut rng = StdRng::seed_from_u64(2);
        let mut cases: Vec<Vector3<f64>> = (0..50).map(|_| random_angle_axis(&mut rng)).collect();
        cases.push(Vector3::zeros());
        cases.push(random_unit(&mut rng) * 1e-9);
        cases.push(random_unit(&mut rng) * 5e-5);
        cases.push(random_unit(&mut rng) * (PI - 1e-3));
        cases.push(random_unit(&mut rng) * PI);
        cases.push(random_unit(&mut rng) * 4.0);
        for r in cases {
            let p = random_unit(&mut rng) * 3.0;
            let (rp, d_r, d_p) = rotate_point_with_jacobians(&r, &p);
            let m = angle_axis_to_matrix(&r);
            assert!((rp - m * p).amax() < 1e-14);
            assert!((d_p - m).amax() < 1e-15);
            // Central differences with h = 1e-6: truncation h^2 |p| / 6 ~ 1e-12 plus round-off
            // eps |p| / h ~ 1e-9.
            let fd = fd_rotation_jacobian(&r, &p);
            assert!((d_r - fd).amax() < 1e-8, "r = {r:?}\n{d_r}\n{fd}");
        }
    }

    #[test]
    fn quaternions_round_trip_and_agree_with_angle_axis() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut cases: Vec<Vector3<f64>> = (0..200).map(|_| random_angle_axis(&mut rng)).collect();
        cases.push(Vector3::zeros());
        cases.push(random_unit(&mut rng) * 1e-10);
        cases.push(random_unit(&mut rng) * (PI - 1e-7));
        for r in cases {
            let m = angle_axis_to_matrix(&r);
            let q = angle_axis_to_quaternion(&r);
            assert!(q[0] >= 0.0);
            let qm = matrix_to_quaternion(&m);
            assert!(qm[0] >= 0.0);
            for k in 0..4 {
                assert!((q[k] - qm[k]).abs() < 1e-12, "{q:?} {qm:?}");
            }
            assert_orthonormal(&quaternion_to_matrix(q));
            assert!((quaternion_to_matrix(q) - m).amax() < 1e-14);
            let back = quaternion_to_angle_axis(q);
            assert!((angle_axis_to_matrix(&back) - m).amax() < 1e-13);
        }
        // The sign and scale of the stored quaternion do not matter.
        let q = [-0.5, 1.0, -2.0, 0.3];
        let q2 = q.map(|v| -3.0 * v);
        assert!((quaternion_to_matrix(q) - quaternion_to_matrix(q2)).amax() < 1e-15);
    }

    #[test]
    fn omega_phi_kappa_round_trips() {
        let mut rng = StdRng::seed_from_u64(4);
        for _ in 0..200 {
            let (o, p, k) = (
                rng.random_range(-3.1..3.1),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.1..3.1),
            );
            let m = omega_phi_kappa_to_matrix(o, p, k);
            assert_orthonormal(&m);
            assert!((m - rx(o) * ry(p) * rz(k)).amax() < 1e-15);
            let (o2, p2, k2) = matrix_to_omega_phi_kappa(&m);
            assert!((o - o2).abs() < 1e-12 && (p - p2).abs() < 1e-12 && (k - k2).abs() < 1e-12);
            let c = cam_from_world_from_omega_phi_kappa(o, p, k);
            let (o3, p3, k3) = omega_phi_kappa_from_cam_from_world(&c);
            assert!((o - o3).abs() < 1e-12 && (p - p3).abs() < 1e-12 && (k - k3).abs() < 1e-12);
        }
    }

    #[test]
    fn omega_phi_kappa_at_and_near_gimbal_lock_reproduces_the_matrix() {
        for phi in [PI / 2.0, -PI / 2.0, PI / 2.0 - 1e-9, -PI / 2.0 + 1e-13] {
            let m = omega_phi_kappa_to_matrix(0.4, phi, -1.1);
            let (o, p, k) = matrix_to_omega_phi_kappa(&m);
            assert!(
                (omega_phi_kappa_to_matrix(o, p, k) - m).amax() < 1e-12,
                "phi {phi}"
            );
        }
        let m = omega_phi_kappa_to_matrix(0.4, PI / 2.0, -1.1);
        let (o, _, _) = matrix_to_omega_phi_kappa(&m);
        assert_eq!(o, 0.0, "gimbal lock puts the common rotation into kappa");
    }

    #[test]
    fn nadir_photo_looks_down() {
        // omega = phi = kappa = 0: the photo's z axis (backward) is world up, so the camera looks
        // along world -z and its image y (down) is world -y.
        let c = cam_from_world_from_omega_phi_kappa(0.0, 0.0, 0.0);
        assert!((c * Vector3::new(0.0, 0.0, -1.0) - Vector3::z()).amax() < 1e-15);
        assert!((c * Vector3::new(0.0, -1.0, 0.0) - Vector3::y()).amax() < 1e-15);
    }

    #[test]
    fn nearest_rotation_fixes_noise_and_reflections() {
        let r = angle_axis_to_matrix(&Vector3::new(0.3, -0.2, 0.9));
        let noisy = r + Matrix3::new(1e-3, 0.0, -2e-3, 0.0, 1e-3, 0.0, 5e-4, 0.0, 0.0);
        let fixed = nearest_rotation(&noisy).unwrap();
        assert_orthonormal(&fixed);
        assert!((fixed - r).amax() < 3e-3);
        assert!(nearest_rotation(&(r * -1.0)).unwrap().determinant() > 0.0);
        assert!(nearest_rotation(&Matrix3::from_element(f64::NAN)).is_err());
    }
}
