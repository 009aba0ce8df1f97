//! Rigid and similarity transforms, homogeneous 4x4 builders, and their estimation from point
//! pairs.
//!
//! A transform named `b_from_a` maps coordinates in frame `a` to frame `b`:
//! `p_in_b = b_from_a.apply(&p_in_a)`, and `a_from_c = a_from_b.compose(&b_from_c)`.
//! Units of translation are those of the points (m or mm).

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_count, check_same_len, degenerate, invalid, non_finite, Result};
use crate::linalg::{check_finite_points3, principal_spread, svd3};
use crate::rotation::{angle_axis_to_matrix, matrix_to_angle_axis};

/// A rigid transform `b_from_a`: `p_in_b = rotation * p_in_a + translation`.
///
/// As a camera pose (`cam_from_world`) the translation is the world origin in camera
/// coordinates, not the camera centre; see [`Rigid3::center`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rigid3 {
    /// Rotation part (orthonormal, det +1).
    pub rotation: Matrix3<f64>,
    /// Translation part, in the units of the target frame `b`.
    pub translation: Vector3<f64>,
}

impl Rigid3 {
    /// `b_from_a` from its rotation and translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self::new(Matrix3::identity(), Vector3::zeros())
    }

    /// From an angle-axis rotation `r` (radians) and translation `t`.
    pub fn from_angle_axis(r: &Vector3<f64>, t: &Vector3<f64>) -> Self {
        Self::new(angle_axis_to_matrix(r), *t)
    }

    /// The angle-axis vector of the rotation (radians, angle in `[0, pi]`).
    pub fn angle_axis(&self) -> Vector3<f64> {
        matrix_to_angle_axis(&self.rotation)
    }

    /// `rotation * p + translation`: maps a point of frame `a` into frame `b`.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// `a_from_b`, the inverse transform.
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self::new(rt, -(rt * self.translation))
    }

    /// `self * other`: `a_from_c = a_from_b.compose(&b_from_c)`.
    pub fn compose(&self, other: &Rigid3) -> Self {
        Self::new(
            self.rotation * other.rotation,
            self.rotation * other.translation + self.translation,
        )
    }

    /// The 4x4 matrix `[R t; 0 1]` acting on homogeneous points `(x, y, z, 1)`.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The origin of frame `b` expressed in frame `a`, `-R^T t`. For a `cam_from_world` pose
    /// this is the camera centre in world coordinates.
    pub fn center(&self) -> Vector3<f64> {
        -(self.rotation.transpose() * self.translation)
    }

    /// `cam_from_world` for a camera at `eye` (world) looking at `target`: camera +z points
    /// from `eye` to `target`, camera +y (down in the image) is as close as possible to
    /// `-up_hint`, and +x = y cross z (right in the image).
    ///
    /// Errors when an input is not finite, `eye == target`, or `up_hint` is (nearly) parallel to
    /// the viewing direction.
    pub fn look_at(
        eye: &Vector3<f64>,
        target: &Vector3<f64>,
        up_hint: &Vector3<f64>,
    ) -> Result<Rigid3> {
        if ![eye, target, up_hint]
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
        {
            return Err(non_finite("look_at eye, target or up_hint"));
        }
        let view = target - eye;
        let distance = view.norm();
        if distance == 0.0 {
            return Err(degenerate(
                "look_at: eye and target coincide; the viewing direction is undefined",
            ));
        }
        let z = view / distance;
        let x_unnormalized = (-up_hint).cross(&z);
        let up_norm = up_hint.norm();
        if x_unnormalized.norm() <= 1e-9 * up_norm || up_norm == 0.0 {
            return Err(degenerate(
                "look_at: up_hint is zero or parallel to the viewing direction; \
                 pass an up vector that is not along target - eye",
            ));
        }
        let x = x_unnormalized.normalize();
        let y = z.cross(&x);
        let rotation = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        Ok(Rigid3::new(rotation, -(rotation * eye)))
    }
}

impl Default for Rigid3 {
    fn default() -> Self {
        Self::identity()
    }
}

/// A similarity `b_from_a`: `p_in_b = scale * rotation * p_in_a + translation`, scale > 0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Similarity3 {
    /// Scale factor (dimensionless ratio of `b` units to `a` units), > 0.
    pub scale: f64,
    /// Rotation part (orthonormal, det +1).
    pub rotation: Matrix3<f64>,
    /// Translation, in the units of frame `b`.
    pub translation: Vector3<f64>,
}

impl Similarity3 {
    /// `b_from_a` from its parts.
    pub fn new(scale: f64, rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            scale,
            rotation,
            translation,
        }
    }

    /// The identity similarity.
    pub fn identity() -> Self {
        Self::new(1.0, Matrix3::identity(), Vector3::zeros())
    }

    /// `scale * rotation * p + translation`.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }

    /// `a_from_b`. A zero scale gives infinite entries (the estimators never return one).
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        let inv_scale = 1.0 / self.scale;
        Self::new(inv_scale, rt, -(rt * self.translation) * inv_scale)
    }

    /// `self * other`: `a_from_c = a_from_b.compose(&b_from_c)`.
    pub fn compose(&self, other: &Similarity3) -> Self {
        Self::new(
            self.scale * other.scale,
            self.rotation * other.rotation,
            self.rotation * other.translation * self.scale + self.translation,
        )
    }

    /// The 4x4 matrix `[s R t; 0 1]`.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(self.rotation * self.scale));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

impl From<Rigid3> for Similarity3 {
    fn from(r: Rigid3) -> Self {
        Self::new(1.0, r.rotation, r.translation)
    }
}

/// The 4x4 homogeneous matrix of a 3x3 linear map (rotation, reflection, scale).
pub fn homogeneous_rotation(rotation: Matrix3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rotation);
    m
}

/// The 4x4 homogeneous translation by `t`.
pub fn homogeneous_translation(t: Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

/// Reflection across the plane through the origin with the given normal (any length):
/// `I - 2 n n^T / |n|^2`. The XZ plane has normal Y, and its reflection negates y.
/// A zero normal gives a NaN matrix.
pub fn homogeneous_reflection(normal: Vector3<f64>) -> Matrix4<f64> {
    let reflection =
        Matrix3::identity() - normal * normal.transpose() * (2.0 / normal.norm_squared());
    homogeneous_rotation(reflection)
}

/// Applies a 4x4 homogeneous matrix to the point `p` (`w = 1`) and divides by the resulting
/// `w`. Errors when `w` is (nearly) zero, i.e. the point maps to infinity, or not finite.
pub fn apply_homogeneous(m: &Matrix4<f64>, p: &Vector3<f64>) -> Result<Vector3<f64>> {
    let h = m * p.push(1.0);
    let xyz = h.xyz();
    if !h.iter().all(|v| v.is_finite()) {
        return Err(non_finite("homogeneous transform of a point"));
    }
    if h.w.abs() <= 1e-12 * xyz.amax() || h.w == 0.0 {
        return Err(degenerate(format!(
            "point {p:?} maps to infinity (w = {:e}) under the homogeneous matrix",
            h.w
        )));
    }
    Ok(xyz / h.w)
}

/// Weighted centroids and cross-covariance of matched 3D points.
struct PairStatistics {
    mean_src: Vector3<f64>,
    mean_dst: Vector3<f64>,
    /// `sum w (dst - mean_dst)(src - mean_src)^T / sum w`.
    cross: Matrix3<f64>,
    /// `sum w |src - mean_src|^2 / sum w`.
    var_src: f64,
}

fn validated_weights(weights: Option<&[f64]>, n: usize) -> Result<Vec<f64>> {
    let Some(w) = weights else {
        return Ok(vec![1.0; n]);
    };
    check_same_len(w.len(), n, "weights and points")?;
    if let Some(bad) = w.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
        return Err(invalid(format!(
            "weights must be finite and >= 0, found {bad}"
        )));
    }
    let positive = w.iter().filter(|v| **v > 0.0).count();
    check_count(positive, 3)?;
    Ok(w.to_vec())
}

fn pair_statistics(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<PairStatistics> {
    check_same_len(src.len(), dst.len(), "src and dst points")?;
    check_count(src.len(), 3)?;
    check_finite_points3(src, "source points")?;
    check_finite_points3(dst, "destination points")?;
    let w = validated_weights(weights, src.len())?;
    let total: f64 = w.iter().sum();
    let mean = |pts: &[Vector3<f64>]| {
        pts.iter()
            .zip(&w)
            .fold(Vector3::zeros(), |acc, (p, wi)| acc + p * *wi)
            / total
    };
    let mean_src = mean(src);
    let mean_dst = mean(dst);
    let mut cross = Matrix3::zeros();
    let mut var_src = 0.0;
    for ((s, d), wi) in src.iter().zip(dst).zip(&w) {
        let ds = s - mean_src;
        cross += (d - mean_dst) * ds.transpose() * *wi;
        var_src += wi * ds.norm_squared();
    }
    let used: Vec<Vector3<f64>> = src
        .iter()
        .zip(&w)
        .filter(|(_, wi)| **wi > 0.0)
        .map(|(p, _)| *p)
        .collect();
    let spread = principal_spread(&used)?;
    if spread[1] <= 1e-10 * spread[0] || spread[0] == 0.0 {
        return Err(degenerate(
            "source points are collinear (or coincide), so the rotation about their line is \
             undetermined; add a point off the line",
        ));
    }
    Ok(PairStatistics {
        mean_src,
        mean_dst,
        cross: cross / total,
        var_src: var_src / total,
    })
}

/// The rotation maximising `tr(R^T cross)` (Umeyama), and the trace term used for the scale.
fn umeyama_rotation(stats: &PairStatistics) -> Result<(Matrix3<f64>, f64)> {
    let (u, s, v_t) = svd3(&stats.cross)?;
    if s[1] <= 1e-12 * s[0] || s[0] == 0.0 {
        return Err(degenerate(
            "destination points are collinear or coincide, so no unique rotation maps the \
             source onto them; check the correspondences",
        ));
    }
    // A reflection would fit better when det(U V^T) < 0; the best proper rotation flips the
    // direction of the smallest singular value.
    let d = if (u * v_t).determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let correction = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let trace = s[0] + s[1] + d * s[2];
    Ok((u * correction * v_t, trace))
}

/// The rigid transform `dst_from_src` minimising `sum w_i |dst_i - (R src_i + t)|^2`
/// (Horn/Umeyama via SVD, never a reflection).
///
/// Errors: fewer than 3 points (or 3 with positive weight), mismatched lengths, negative or
/// non-finite weights, non-finite points, collinear source or destination points.
pub fn estimate_rigid(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<Rigid3> {
    let stats = pair_statistics(src, dst, weights)?;
    let (rotation, _) = umeyama_rotation(&stats)?;
    let translation = stats.mean_dst - rotation * stats.mean_src;
    Ok(Rigid3::new(rotation, translation))
}

/// The similarity `dst_from_src` minimising `sum w_i |dst_i - (s R src_i + t)|^2` (Umeyama),
/// with the same errors as [`estimate_rigid`].
pub fn estimate_similarity(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<Similarity3> {
    let stats = pair_statistics(src, dst, weights)?;
    let (rotation, trace) = umeyama_rotation(&stats)?;
    let scale = trace / stats.var_src;
    if !(scale.is_finite() && scale > 0.0) {
        return Err(degenerate(format!(
            "estimated scale {scale} is not positive; the correspondences are inconsistent"
        )));
    }
    let translation = stats.mean_dst - rotation * stats.mean_src * scale;
    Ok(Similarity3::new(scale, rotation, translation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::{rx, ry};
    use crate::GeomError;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};
    use std::f64::consts::PI;

    fn random_pose(rng: &mut StdRng) -> Rigid3 {
        let r = Vector3::new(
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.5..1.5),
            rng.random_range(-1.5..1.5),
        );
        let t = Vector3::new(
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
        );
        Rigid3::from_angle_axis(&r, &t)
    }

    fn random_points(rng: &mut StdRng, n: usize, half_width: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-half_width..half_width),
                    rng.random_range(-half_width..half_width),
                    rng.random_range(-half_width..half_width),
                )
            })
            .collect()
    }

    #[test]
    fn inverse_compose_and_homogeneous_agree() {
        let mut rng = StdRng::seed_from_u64(10);
        let a_from_b = random_pose(&mut rng);
        let b_from_c = random_pose(&mut rng);
        let p = Vector3::new(0.3, -1.2, 2.0);
        let a_from_c = a_from_b.compose(&b_from_c);
        assert!((a_from_c.apply(&p) - a_from_b.apply(&b_from_c.apply(&p))).amax() < 1e-12);
        assert!((a_from_b.inverse().apply(&a_from_b.apply(&p)) - p).amax() < 1e-12);
        let h = a_from_c.to_homogeneous();
        assert!((h - a_from_b.to_homogeneous() * b_from_c.to_homogeneous()).amax() < 1e-12);
        assert!((apply_homogeneous(&h, &p).unwrap() - a_from_c.apply(&p)).amax() < 1e-12);
        // The centre maps to the origin of the target frame.
        assert!(a_from_b.apply(&a_from_b.center()).amax() < 1e-12);
        let r = a_from_b.angle_axis();
        assert!(
            (Rigid3::from_angle_axis(&r, &a_from_b.translation).rotation - a_from_b.rotation)
                .amax()
                < 1e-12
        );
    }

    #[test]
    fn similarity_inverse_and_compose() {
        let mut rng = StdRng::seed_from_u64(11);
        let s1 = Similarity3::new(
            2.5,
            random_pose(&mut rng).rotation,
            Vector3::new(1.0, 2.0, 3.0),
        );
        let s2 = Similarity3::new(
            0.3,
            random_pose(&mut rng).rotation,
            Vector3::new(-1.0, 0.0, 4.0),
        );
        let p = Vector3::new(0.5, -0.7, 1.1);
        assert!((s1.compose(&s2).apply(&p) - s1.apply(&s2.apply(&p))).amax() < 1e-12);
        assert!((s1.inverse().apply(&s1.apply(&p)) - p).amax() < 1e-12);
        assert!((s1.to_homogeneous() * p.push(1.0) - s1.apply(&p).push(1.0)).amax() < 1e-12);
    }

    #[test]
    fn look_at_points_z_at_target_and_y_down() {
        let eye = Vector3::new(1.0, 2.0, 10.0);
        let target = Vector3::new(1.0, 2.0, 0.0);
        let up = Vector3::new(0.0, 1.0, 0.0);
        let cam_from_world = Rigid3::look_at(&eye, &target, &up).unwrap();
        let t_cam = cam_from_world.apply(&target);
        assert!(t_cam.x.abs() < 1e-12 && t_cam.y.abs() < 1e-12 && (t_cam.z - 10.0).abs() < 1e-12);
        // A point above the target (world +y) appears up in the image: negative camera y.
        assert!(cam_from_world.apply(&(target + up)).y < 0.0);
        assert!((cam_from_world.center() - eye).amax() < 1e-12);
        assert!((cam_from_world.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!(Rigid3::look_at(&eye, &eye, &up).is_err());
        assert!(Rigid3::look_at(&eye, &target, &Vector3::new(0.0, 0.0, 1.0)).is_err());
        assert!(Rigid3::look_at(&eye, &target, &Vector3::new(f64::NAN, 0.0, 1.0)).is_err());
    }

    #[test]
    fn homogeneous_worked_example() {
        // Rotate about Y by -pi/6, then about X by pi/4, reflect across the XZ plane, translate
        // by (1, 0, -2): M = T * F * Rx(pi/4) * Ry(-pi/6).
        let m = homogeneous_translation(Vector3::new(1.0, 0.0, -2.0))
            * homogeneous_reflection(Vector3::y())
            * homogeneous_rotation(rx(PI / 4.0))
            * homogeneous_rotation(ry(-PI / 6.0));
        // By hand for p = (1, 2, 3):
        //   Ry(-pi/6) p = (sqrt3/2 - 3/2, 2, 1/2 + 3 sqrt3/2)
        //   Rx(pi/4):  y' = (sqrt2/2)(2 - 1/2 - 3 sqrt3/2) = 3 sqrt2 (1 - sqrt3) / 4
        //              z' = (sqrt2/2)(2 + 1/2 + 3 sqrt3/2) = sqrt2 (5 + 3 sqrt3) / 4
        //   reflect:   y'' = -y' = 3 sqrt2 (sqrt3 - 1) / 4
        //   translate: ((sqrt3 - 1)/2, 3 sqrt2 (sqrt3 - 1)/4, sqrt2 (5 + 3 sqrt3)/4 - 2)
        //            = (0.3660254, 0.7764571, 1.6048843)
        let p = Vector3::new(1.0, 2.0, 3.0);
        let expected = Vector3::new(0.366_025_403_8, 0.776_457_135_3, 1.604_884_260_6);
        let got = apply_homogeneous(&m, &p).unwrap();
        assert!((got - expected).amax() < 1e-9, "{got:?}");
        // The origin is moved only by the translation.
        let origin = apply_homogeneous(&m, &Vector3::zeros()).unwrap();
        assert!((origin - Vector3::new(1.0, 0.0, -2.0)).amax() < 1e-15);
        // A direction (w = 0) is not translated: (sqrt3/2 - 3/2, 0.7764571, 3.6048843, 0).
        let dir = m * Vector3::new(1.0, 2.0, 3.0).push(0.0);
        let expected_dir = Vector3::new(-0.633_974_596_2, 0.776_457_135_3, 3.604_884_260_6);
        assert!((dir.xyz() - expected_dir).amax() < 1e-9 && dir.w == 0.0);
        // Reflections are improper.
        assert!((m.fixed_view::<3, 3>(0, 0).determinant() + 1.0).abs() < 1e-12);
    }

    #[test]
    fn apply_homogeneous_rejects_points_at_infinity() {
        let mut m = Matrix4::identity();
        m[(3, 3)] = 0.0;
        assert!(matches!(
            apply_homogeneous(&m, &Vector3::new(1.0, 2.0, 3.0)),
            Err(GeomError::Degenerate { .. })
        ));
        assert!(
            apply_homogeneous(&Matrix4::identity(), &Vector3::new(f64::NAN, 0.0, 0.0)).is_err()
        );
    }

    /// Standard errors of a rigid fit with isotropic noise sigma on dst: the small rotation
    /// theta has information sum_i [q_i]x^T [q_i]x / sigma^2 with q_i = R (src_i - mean), and the
    /// fitted position of the centroid has per-axis standard error sigma / sqrt(n).
    fn rotation_standard_errors(
        src: &[Vector3<f64>],
        r: &Matrix3<f64>,
        sigma: f64,
    ) -> Vector3<f64> {
        let mean = src.iter().fold(Vector3::zeros(), |a, p| a + p) / src.len() as f64;
        let info = src.iter().fold(Matrix3::zeros(), |acc, p| {
            let q = crate::rotation::skew(&(r * (p - mean)));
            acc + q.transpose() * q
        });
        let cov = info.try_inverse().unwrap() * sigma * sigma;
        cov.diagonal().map(f64::sqrt)
    }

    #[test]
    fn estimate_rigid_with_noise_is_within_predicted_errors() {
        let mut rng = StdRng::seed_from_u64(12);
        let sigma = 0.01;
        let noise = Normal::new(0.0, sigma).unwrap();
        let truth = random_pose(&mut rng);
        let src = random_points(&mut rng, 50, 2.0);
        let dst: Vec<_> = src
            .iter()
            .map(|p| truth.apply(p) + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
            .collect();
        let est = estimate_rigid(&src, &dst, None).unwrap();
        // Rotation error as a small angle in the dst frame; 4 standard errors per component.
        let err =
            crate::rotation::matrix_to_angle_axis(&(est.rotation * truth.rotation.transpose()));
        let se = rotation_standard_errors(&src, &truth.rotation, sigma);
        for k in 0..3 {
            assert!(
                err[k].abs() < 4.0 * se[k],
                "rotation {k}: {} vs se {}",
                err[k],
                se[k]
            );
        }
        let mean = src.iter().fold(Vector3::zeros(), |a, p| a + p) / 50.0;
        let centroid_err = est.apply(&mean) - truth.apply(&mean);
        assert!(centroid_err.amax() < 4.0 * sigma / 50f64.sqrt());
        assert!((est.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn estimate_similarity_with_noise_is_within_predicted_errors() {
        let mut rng = StdRng::seed_from_u64(13);
        let sigma = 0.01;
        let noise = Normal::new(0.0, sigma).unwrap();
        let pose = random_pose(&mut rng);
        let truth = Similarity3::new(3.7, pose.rotation, pose.translation);
        let src = random_points(&mut rng, 40, 1.0);
        let dst: Vec<_> = src
            .iter()
            .map(|p| truth.apply(p) + Vector3::from_fn(|_, _| noise.sample(&mut rng)))
            .collect();
        let est = estimate_similarity(&src, &dst, None).unwrap();
        // The scale is a regression of the projected dst on s |src_i - mean|: its standard error
        // is sigma / sqrt(sum |src_i - mean|^2).
        let mean = src.iter().fold(Vector3::zeros(), |a, p| a + p) / 40.0;
        let spread: f64 = src.iter().map(|p| (p - mean).norm_squared()).sum();
        assert!((est.scale - truth.scale).abs() < 4.0 * sigma / spread.sqrt());
        // Rotation standard errors as for the rigid case, with the lever arms scaled by s.
        let err =
            crate::rotation::matrix_to_angle_axis(&(est.rotation * truth.rotation.transpose()));
        let se = rotation_standard_errors(&src, &truth.rotation, sigma / truth.scale);
        for k in 0..3 {
            assert!(err[k].abs() < 4.0 * se[k]);
        }
        assert!((est.apply(&mean) - truth.apply(&mean)).amax() < 4.0 * sigma / 40f64.sqrt());
    }

    #[test]
    fn estimate_rigid_exact_with_weights_ignores_zero_weighted_outlier() {
        let mut rng = StdRng::seed_from_u64(14);
        let truth = random_pose(&mut rng);
        let src = random_points(&mut rng, 10, 1.0);
        let mut dst: Vec<_> = src.iter().map(|p| truth.apply(p)).collect();
        dst[3] += Vector3::new(5.0, 0.0, 0.0);
        let mut w = vec![1.0; 10];
        w[3] = 0.0;
        let est = estimate_rigid(&src, &dst, Some(&w)).unwrap();
        assert!((est.rotation - truth.rotation).amax() < 1e-12);
        assert!((est.translation - truth.translation).amax() < 1e-12);
    }

    #[test]
    fn reflection_is_never_returned() {
        // Mirror images of a point set: the best proper rotation, not the reflection.
        let src = vec![
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 1.0, 1.0),
        ];
        let dst: Vec<_> = src.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
        let est = estimate_rigid(&src, &dst, None).unwrap();
        assert!((est.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn estimate_rigid_errors() {
        let p = |x: f64, y: f64, z: f64| Vector3::new(x, y, z);
        let three = vec![p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0), p(0.0, 1.0, 0.0)];
        assert!(matches!(
            estimate_rigid(&three[..2], &three[..2], None),
            Err(GeomError::TooFewPoints { needed: 3, got: 2 })
        ));
        assert!(matches!(
            estimate_rigid(&three, &three[..2], None),
            Err(GeomError::InvalidInput { .. })
        ));
        let collinear = vec![
            p(0.0, 0.0, 0.0),
            p(1.0, 1.0, 1.0),
            p(2.0, 2.0, 2.0),
            p(3.0, 3.0, 3.0),
        ];
        assert!(matches!(
            estimate_rigid(&collinear, &collinear, None),
            Err(GeomError::Degenerate { .. })
        ));
        assert!(matches!(
            estimate_similarity(&three, &three, Some(&[1.0, -1.0, 1.0])),
            Err(GeomError::InvalidInput { .. })
        ));
        assert!(estimate_similarity(&three, &three, Some(&[1.0, f64::NAN, 1.0])).is_err());
        let mut nan = three.clone();
        nan[1].x = f64::NAN;
        assert!(matches!(
            estimate_rigid(&nan, &three, None),
            Err(GeomError::NonFinite { .. })
        ));
        assert!(estimate_rigid(&[], &[], None).is_err());
    }
}
