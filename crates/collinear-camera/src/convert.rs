//! Exact conversions between lens models where they describe the same mapping.
//!
//! Every function here returns a camera that projects every point to the same pixel (up to
//! floating-point rounding, ~1e-12 relative) or an error `NotConvertible` that says which
//! parameter prevents it. For approximate conversions between families use [`crate::fit`].
//!
//! - Brown (`c cx cy K1..K3 [P1 P2] [B1 B2]`, B2 = 0) <-> OpenCV4/5 (`fx fy cx cy k1 k2 p1 p2 [k3]`):
//!   fx = c (1 + B1), fy = c, k1..k3 = K1..K3, p1 = P2, p2 = P1 (Brown's photogrammetric
//!   decentering names are swapped relative to OpenCV's), and back c = fy, B1 = fx / fy - 1.
//! - pinhole (`fx fy cx cy`, fx = fy) <-> pinhole-square (`c cx cy`).
//! - pinhole (no skew) <-> OpenCV with all distortion zero.
//! - EUCM with beta = 1 (`fx fy cx cy alpha 1`, alpha < 1) <-> Mei with k1 = k2 = p1 = p2 = 0
//!   and xi >= 0 (the unified model): xi = alpha / (1 - alpha), f_mei = f_eucm / (1 - alpha),
//!   and back alpha = xi / (1 + xi), f_eucm = f_mei / (1 + xi).
//! - Double Sphere with xi = 0 <-> EUCM with beta = 1 (same fx fy cx cy alpha), and Double
//!   Sphere with alpha = 0 <-> Mei with k = p = 0 and |xi| < 1 (same fx fy cx cy xi).
//! - Kannala-Brandt with fewer radial terms (or without decentering) -> more (or with):
//!   the added coefficients are zero; and back when the dropped ones are zero.
//!
//! The image size is carried over unchanged.

use crate::error::{CameraError, Result};
use crate::model::{LensModel, OpenCvLayout, OpenCvTerms, KB_MAX_RADIAL};
use crate::{brown, Camera};

/// Relative difference of fx and fy still treated as equal (rounding of earlier conversions).
const SQUARE_TOLERANCE: f64 = 1e-12;

fn not_convertible(cam: &Camera, to: &str, reason: String) -> CameraError {
    CameraError::NotConvertible {
        from: cam.model.name(),
        to: to.to_string(),
        reason,
    }
}

fn wrong_source(cam: &Camera, to: &str, expected: &str) -> CameraError {
    not_convertible(
        cam,
        to,
        format!("this conversion takes a {expected} camera"),
    )
}

/// Brown (radial <= 3, B2 = 0) to the equal OpenCV model: opencv5 when radial = 3, opencv4
/// otherwise. Errors when radial > 3 (OpenCV has no K4..K7 in the polynomial numerator) or
/// B2 != 0 (OpenCV has no shear).
pub fn brown_to_opencv(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    let LensModel::Brown {
        radial,
        decentering,
        affinity,
    } = cam.model
    else {
        return Err(wrong_source(cam, "opencv", "Brown"));
    };
    let target = if radial == 3 { "opencv5" } else { "opencv4" };
    if radial > 3 {
        return Err(not_convertible(
            cam,
            "opencv5",
            format!("radial terms K4..K{radial} have no OpenCV counterpart (OpenCV's numerator stops at k3)"),
        ));
    }
    let (c, _) = brown::coeffs(radial, decentering, affinity, &cam.params)?;
    if c.b[1] != 0.0 {
        return Err(not_convertible(
            cam,
            target,
            format!("B2 = {} is a shear, which OpenCV cannot represent", c.b[1]),
        ));
    }
    let mut params = vec![
        c.c * (1.0 + c.b[0]),
        c.c,
        c.cx,
        c.cy,
        c.k[0],
        c.k[1],
        c.p[1],
        c.p[0],
    ];
    if radial == 3 {
        params.push(c.k[2]);
    }
    let terms = OpenCvTerms {
        k3: radial == 3,
        rational: false,
        thin_prism: false,
        tilt: false,
    };
    Camera::new(LensModel::OpenCv(terms), params, cam.image_size)
}

/// OpenCV to the equal Brown model `brown-k{2|3}-p-b` (k3 present -> K3): c = fy,
/// B1 = fx / fy - 1, B2 = 0, K_i = k_i, P1 = p2, P2 = p1. Errors when a rational (k4..k6),
/// thin-prism (s1..s4) or tilt (tau) coefficient is non-zero: Brown has no such terms.
pub fn opencv_to_brown(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    let LensModel::OpenCv(terms) = cam.model else {
        return Err(wrong_source(cam, "brown", "OpenCV"));
    };
    let radial: u8 = if terms.k3 { 3 } else { 2 };
    let target = LensModel::Brown {
        radial,
        decentering: true,
        affinity: true,
    };
    reject_nonzero_groups(cam, &terms, &target.name())?;
    let p = &cam.params;
    let at = |i: usize| p.get(i).copied().unwrap_or(0.0);
    let (fx, fy) = (at(0), at(1));
    let mut params = vec![fy, at(2), at(3), at(4), at(5)];
    if let Some(i) = OpenCvLayout::new(&terms).k3 {
        params.push(at(i));
    }
    params.extend([at(7), at(6), fx / fy - 1.0, 0.0]);
    Camera::new(target, params, cam.image_size)
}

fn reject_nonzero_groups(cam: &Camera, terms: &OpenCvTerms, to: &str) -> Result<()> {
    let l = OpenCvLayout::new(terms);
    let names = cam.model.param_names();
    let groups = [(l.rational, 3), (l.thin_prism, 4), (l.tilt, 2)];
    for (start, len) in groups {
        let Some(s) = start else { continue };
        for i in s..s + len {
            let v = cam.params.get(i).copied().unwrap_or(0.0);
            if v != 0.0 {
                let name = names.get(i).copied().unwrap_or("?");
                return Err(not_convertible(
                    cam,
                    to,
                    format!("{name} = {v} is non-zero and has no counterpart in {to}"),
                ));
            }
        }
    }
    Ok(())
}

/// Pinhole (no skew, |fx - fy| <= 1e-12 fy) to pinhole-square with c = (fx + fy) / 2.
pub fn pinhole_to_square(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    let LensModel::Pinhole { skew } = cam.model else {
        return Err(wrong_source(cam, "pinhole-square", "pinhole"));
    };
    let at = |i: usize| cam.params.get(i).copied().unwrap_or(0.0);
    if skew && at(4) != 0.0 {
        return Err(not_convertible(
            cam,
            "pinhole-square",
            format!("skew = {} is non-zero", at(4)),
        ));
    }
    let (fx, fy) = (at(0), at(1));
    if (fx - fy).abs() > SQUARE_TOLERANCE * fy {
        return Err(not_convertible(
            cam,
            "pinhole-square",
            format!("fx = {fx} and fy = {fy} differ: the pixels are not square"),
        ));
    }
    Camera::new(
        LensModel::PinholeSquare,
        vec![0.5 * (fx + fy), at(2), at(3)],
        cam.image_size,
    )
}

/// Pinhole-square (`c cx cy`) to pinhole (`fx fy cx cy`, fx = fy = c). Always exact.
pub fn square_to_pinhole(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::PinholeSquare {
        return Err(wrong_source(cam, "pinhole", "pinhole-square"));
    }
    let at = |i: usize| cam.params.get(i).copied().unwrap_or(0.0);
    Camera::new(
        LensModel::Pinhole { skew: false },
        vec![at(0), at(0), at(1), at(2)],
        cam.image_size,
    )
}

/// Pinhole (skew absent or zero) to an OpenCV model with the given groups and all distortion
/// coefficients zero.
pub fn pinhole_to_opencv(cam: &Camera, terms: OpenCvTerms) -> Result<Camera> {
    cam.validate()?;
    let target = LensModel::OpenCv(terms);
    let LensModel::Pinhole { skew } = cam.model else {
        return Err(wrong_source(cam, &target.name(), "pinhole"));
    };
    let at = |i: usize| cam.params.get(i).copied().unwrap_or(0.0);
    if skew && at(4) != 0.0 {
        return Err(not_convertible(
            cam,
            &target.name(),
            format!("skew = {} is non-zero; OpenCV has no skew", at(4)),
        ));
    }
    let mut params = vec![at(0), at(1), at(2), at(3)];
    params.resize(target.num_params(), 0.0);
    Camera::new(target, params, cam.image_size)
}

/// OpenCV with all distortion coefficients zero to pinhole (`fx fy cx cy`).
pub fn opencv_to_pinhole(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    let LensModel::OpenCv(_) = cam.model else {
        return Err(wrong_source(cam, "pinhole", "OpenCV"));
    };
    let names = cam.model.param_names();
    for i in cam.model.distortion_indices() {
        let v = cam.params.get(i).copied().unwrap_or(0.0);
        if v != 0.0 {
            let name = names.get(i).copied().unwrap_or("?");
            return Err(not_convertible(
                cam,
                "pinhole",
                format!("distortion {name} = {v} is non-zero"),
            ));
        }
    }
    Camera::new(
        LensModel::Pinhole { skew: false },
        cam.params.iter().take(4).copied().collect(),
        cam.image_size,
    )
}

fn at(cam: &Camera, i: usize) -> f64 {
    cam.params.get(i).copied().unwrap_or(f64::NAN)
}

/// Errors unless the parameters of `cam` at `indices` are all zero.
fn require_zero(cam: &Camera, indices: &[usize], to: &str) -> Result<()> {
    let names = cam.model.param_names();
    for &i in indices {
        let v = at(cam, i);
        if v != 0.0 {
            let name = names.get(i).copied().unwrap_or("?");
            return Err(not_convertible(
                cam,
                to,
                format!("{name} = {v} is non-zero and has no counterpart in {to}"),
            ));
        }
    }
    Ok(())
}

fn require_beta_one(cam: &Camera, to: &str) -> Result<()> {
    let beta = at(cam, 5);
    if (beta - 1.0).abs() > SQUARE_TOLERANCE {
        return Err(not_convertible(
            cam,
            to,
            format!("beta = {beta} is not 1: only the spherical EUCM is a unified model"),
        ));
    }
    Ok(())
}

/// EUCM with beta = 1 (|beta - 1| <= 1e-12) and alpha < 1 to the equal Mei camera with zero
/// distortion: xi = alpha / (1 - alpha), fx, fy divided by 1 - alpha.
pub fn eucm_to_mei(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::Eucm {
        return Err(wrong_source(cam, "mei", "EUCM"));
    }
    require_beta_one(cam, "mei")?;
    let alpha = at(cam, 4);
    if !(alpha < 1.0) {
        return Err(not_convertible(
            cam,
            "mei",
            format!("alpha = {alpha} would need xi = alpha / (1 - alpha) = infinity"),
        ));
    }
    let g = 1.0 - alpha;
    Camera::new(
        LensModel::Mei,
        vec![
            at(cam, 0) / g,
            at(cam, 1) / g,
            at(cam, 2),
            at(cam, 3),
            alpha / g,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        cam.image_size,
    )
}

/// Mei with k1 = k2 = p1 = p2 = 0 and xi >= 0 to the equal EUCM camera: alpha = xi / (1 + xi),
/// beta = 1, fx, fy divided by 1 + xi.
pub fn mei_to_eucm(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::Mei {
        return Err(wrong_source(cam, "eucm", "Mei"));
    }
    require_zero(cam, &[5, 6, 7, 8], "eucm")?;
    let xi = at(cam, 4);
    if !(xi >= 0.0) {
        return Err(not_convertible(
            cam,
            "eucm",
            format!("xi = {xi} < 0 would need alpha = xi / (1 + xi) < 0"),
        ));
    }
    let s = 1.0 + xi;
    Camera::new(
        LensModel::Eucm,
        vec![
            at(cam, 0) / s,
            at(cam, 1) / s,
            at(cam, 2),
            at(cam, 3),
            xi / s,
            1.0,
        ],
        cam.image_size,
    )
}

/// Double Sphere with xi = 0 to the equal EUCM camera (same parameters, beta = 1).
pub fn double_sphere_to_eucm(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::DoubleSphere {
        return Err(wrong_source(cam, "eucm", "Double Sphere"));
    }
    require_zero(cam, &[4], "eucm")?;
    let mut params: Vec<f64> = cam.params.iter().take(4).copied().collect();
    params.extend([at(cam, 5), 1.0]);
    Camera::new(LensModel::Eucm, params, cam.image_size)
}

/// EUCM with beta = 1 (|beta - 1| <= 1e-12) to the equal Double Sphere camera (xi = 0, same
/// alpha).
pub fn eucm_to_double_sphere(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::Eucm {
        return Err(wrong_source(cam, "double-sphere", "EUCM"));
    }
    require_beta_one(cam, "double-sphere")?;
    let mut params: Vec<f64> = cam.params.iter().take(4).copied().collect();
    params.extend([0.0, at(cam, 4)]);
    Camera::new(LensModel::DoubleSphere, params, cam.image_size)
}

/// Double Sphere with alpha = 0 to the equal Mei camera (same fx fy cx cy xi, zero
/// distortion).
pub fn double_sphere_to_mei(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::DoubleSphere {
        return Err(wrong_source(cam, "mei", "Double Sphere"));
    }
    require_zero(cam, &[5], "mei")?;
    let mut params: Vec<f64> = cam.params.iter().take(5).copied().collect();
    params.extend([0.0; 4]);
    Camera::new(LensModel::Mei, params, cam.image_size)
}

/// Mei with k1 = k2 = p1 = p2 = 0 and |xi| < 1 to the equal Double Sphere camera (alpha = 0).
pub fn mei_to_double_sphere(cam: &Camera) -> Result<Camera> {
    cam.validate()?;
    if cam.model != LensModel::Mei {
        return Err(wrong_source(cam, "double-sphere", "Mei"));
    }
    require_zero(cam, &[5, 6, 7, 8], "double-sphere")?;
    let xi = at(cam, 4);
    if !(xi.abs() < 1.0) {
        return Err(not_convertible(
            cam,
            "double-sphere",
            format!("xi = {xi} is outside the Double Sphere range (-1, 1)"),
        ));
    }
    let mut params: Vec<f64> = cam.params.iter().take(5).copied().collect();
    params.push(0.0);
    Camera::new(LensModel::DoubleSphere, params, cam.image_size)
}

/// A Kannala-Brandt camera as another Kannala-Brandt variant (`target`, e.g. "kb-k6-p" from
/// "kannala-brandt"): coefficients the source lacks are zero, and coefficients the target lacks
/// (k beyond its radial terms, p1 p2 without decentering) must be zero.
pub fn kannala_brandt_to(cam: &Camera, target: LensModel) -> Result<Camera> {
    cam.validate()?;
    let LensModel::KannalaBrandt {
        radial: from_radial,
        decentering: from_dec,
    } = cam.model
    else {
        return Err(wrong_source(cam, &target.name(), "Kannala-Brandt"));
    };
    let LensModel::KannalaBrandt {
        radial: to_radial,
        decentering: to_dec,
    } = target
    else {
        return Err(not_convertible(
            cam,
            &target.name(),
            "the target is not a Kannala-Brandt model".to_string(),
        ));
    };
    if !(1..=KB_MAX_RADIAL).contains(&to_radial) {
        return Err(not_convertible(
            cam,
            &target.name(),
            format!("Kannala-Brandt has 1..={KB_MAX_RADIAL} radial terms"),
        ));
    }
    let (from_n, to_n) = (usize::from(from_radial), usize::from(to_radial));
    let dropped_k: Vec<usize> = (4 + to_n.min(from_n)..4 + from_n).collect();
    require_zero(cam, &dropped_k, &target.name())?;
    let dec_at = 4 + from_n;
    if from_dec && !to_dec {
        require_zero(cam, &[dec_at, dec_at + 1], &target.name())?;
    }
    let mut params: Vec<f64> = cam
        .params
        .iter()
        .take(4 + to_n.min(from_n))
        .copied()
        .collect();
    params.resize(4 + to_n, 0.0);
    if to_dec {
        if from_dec {
            params.extend([at(cam, dec_at), at(cam, dec_at + 1)]);
        } else {
            params.extend([0.0, 0.0]);
        }
    }
    Camera::new(target, params, cam.image_size)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{brown as brown_model, opencv, BIG};
    use nalgebra::Vector3;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// Both cameras give the same pixel (to 1e-9 px, i.e. ~1e-13 relative) over the field.
    fn assert_same_projection(a: &Camera, b: &Camera) {
        let mut rng = StdRng::seed_from_u64(3);
        for _ in 0..200 {
            let p = Vector3::new(
                rng.random_range(-0.7..0.7),
                rng.random_range(-0.5..0.5),
                1.0,
            );
            let (pa, pb) = (a.project(&p).unwrap(), b.project(&p).unwrap());
            assert!(
                (pa - pb).amax() < 1e-9,
                "{} vs {}: {pa:?} {pb:?}",
                a.model,
                b.model
            );
        }
    }

    fn assert_params_close(a: &Camera, b: &Camera) {
        assert_eq!(a.model, b.model);
        for (x, y) in a.params.iter().zip(&b.params) {
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(1.0),
                "{:?} vs {:?}",
                a.params,
                b.params
            );
        }
    }

    fn brown_cam() -> Camera {
        Camera::new(
            brown_model(3, true, true),
            vec![
                3019.0, 2003.7, 1497.1, -0.121, 0.047, -0.0093, -2.9e-4, 3.8e-4, 1.2e-4, 0.0,
            ],
            BIG,
        )
        .unwrap()
    }

    #[test]
    fn brown_opencv_round_trip_is_exact() {
        let b = brown_cam();
        let o = brown_to_opencv(&b).unwrap();
        assert_eq!(o.model.name(), "opencv5");
        assert_eq!(o.param("p1"), b.param("P2"));
        assert_eq!(o.param("p2"), b.param("P1"));
        assert_same_projection(&b, &o);
        let back = opencv_to_brown(&o).unwrap();
        assert_params_close(&b, &back);
        // and from the OpenCV side
        let o2 = brown_to_opencv(&back).unwrap();
        assert_params_close(&o, &o2);
    }

    #[test]
    fn brown_without_groups_converts_to_opencv4() {
        let b = Camera::new(
            brown_model(2, false, false),
            vec![3000.0, 2000.0, 1500.0, -0.1, 0.02],
            BIG,
        )
        .unwrap();
        let o = brown_to_opencv(&b).unwrap();
        assert_eq!(o.model, opencv(4));
        assert_same_projection(&b, &o);
    }

    #[test]
    fn opencv_with_zero_extra_groups_converts() {
        let mut p = vec![
            3021.5, 3018.2, 2003.7, 1497.1, -0.118, 0.052, 4.1e-4, -2.7e-4, -0.011,
        ];
        p.resize(opencv(14).num_params(), 0.0);
        let o = Camera::new(opencv(14), p, BIG).unwrap();
        let b = opencv_to_brown(&o).unwrap();
        assert_same_projection(&o, &b);
    }

    #[test]
    fn inexact_conversions_say_why() {
        let mut b = brown_cam();
        b.params[9] = 1e-5; // B2
        let err = brown_to_opencv(&b).unwrap_err();
        assert!(
            matches!(&err, CameraError::NotConvertible { reason, .. } if reason.contains("B2")),
            "{err}"
        );
        let k5 = Camera::new(
            brown_model(5, false, false),
            vec![3000.0, 2000.0, 1500.0, 0.1, 0.0, 0.0, 0.0, 0.0],
            BIG,
        )
        .unwrap();
        assert!(matches!(
            brown_to_opencv(&k5),
            Err(CameraError::NotConvertible { .. })
        ));
        let mut p = vec![
            3021.5, 3018.2, 2003.7, 1497.1, -0.118, 0.052, 4.1e-4, -2.7e-4, -0.011, 0.0, 0.01, 0.0,
        ];
        let o8 = Camera::new(opencv(8), p.clone(), BIG).unwrap();
        let err = opencv_to_brown(&o8).unwrap_err();
        assert!(
            matches!(&err, CameraError::NotConvertible { reason, .. } if reason.contains("k5")),
            "{err}"
        );
        p.truncate(8);
        let o4 = Camera::new(opencv(4), p, BIG).unwrap();
        assert!(matches!(
            opencv_to_pinhole(&o4),
            Err(CameraError::NotConvertible { .. })
        ));
        let rect = Camera::new(
            LensModel::Pinhole { skew: false },
            vec![3000.0, 3001.0, 1.0, 2.0],
            BIG,
        )
        .unwrap();
        assert!(matches!(
            pinhole_to_square(&rect),
            Err(CameraError::NotConvertible { .. })
        ));
        assert!(matches!(
            square_to_pinhole(&rect),
            Err(CameraError::NotConvertible { .. })
        ));
    }

    #[test]
    fn pinhole_conversions_are_exact() {
        let sq = Camera::new(LensModel::PinholeSquare, vec![3019.0, 2003.7, 1497.1], BIG).unwrap();
        let ph = square_to_pinhole(&sq).unwrap();
        assert_same_projection(&sq, &ph);
        assert_params_close(&pinhole_to_square(&ph).unwrap(), &sq);
        let skew0 = Camera::new(
            LensModel::Pinhole { skew: true },
            vec![3019.0, 3019.0, 2003.7, 1497.1, 0.0],
            BIG,
        )
        .unwrap();
        assert_params_close(&pinhole_to_square(&skew0).unwrap(), &sq);
        for n in [4, 5, 8, 12, 14] {
            let LensModel::OpenCv(terms) = opencv(n) else {
                unreachable!()
            };
            let o = pinhole_to_opencv(&ph, terms).unwrap();
            assert_eq!(o.model.num_params(), 4 + n);
            assert_same_projection(&ph, &o);
            assert_params_close(&opencv_to_pinhole(&o).unwrap(), &ph);
        }
    }

    /// Both cameras give the same pixel (to 1e-9 px, ~1e-12 relative) for directions out to
    /// `max_deg` off-axis, and refuse the same directions (their valid regions coincide).
    fn assert_same_wide_projection(a: &Camera, b: &Camera, max_deg: f64) {
        let mut rng = StdRng::seed_from_u64(5);
        let mut ok = 0;
        for _ in 0..400 {
            let t = rng.random_range(0.0..max_deg).to_radians();
            let phi: f64 = rng.random_range(-3.2..3.2);
            let p = Vector3::new(t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos())
                * rng.random_range(0.5..20.0);
            match (a.project(&p), b.project(&p)) {
                (Ok(pa), Ok(pb)) => {
                    assert!(
                        (pa - pb).amax() < 1e-9,
                        "{} vs {} at {p:?}: {pa:?} {pb:?}",
                        a.model,
                        b.model
                    );
                    ok += 1;
                }
                (Err(_), Err(_)) => {}
                (ra, rb) => panic!("{} vs {} at {p:?}: {ra:?} vs {rb:?}", a.model, b.model),
            }
        }
        assert!(ok > 200, "{ok} of 400 projected");
    }

    fn fisheye(model: LensModel, params: &[f64]) -> Camera {
        Camera::new(model, params.to_vec(), crate::test_models::FISHEYE).unwrap()
    }

    #[test]
    fn eucm_with_beta_one_is_mei_without_distortion() {
        let e = fisheye(LensModel::Eucm, &[483.5, 483.1, 639.2, 481.4, 0.62, 1.0]);
        let m = eucm_to_mei(&e).unwrap();
        assert_eq!(m.model, LensModel::Mei);
        assert!((m.param("xi").unwrap() - 0.62 / 0.38).abs() < 1e-15);
        assert!((m.param("fx").unwrap() - 483.5 / 0.38).abs() < 1e-12);
        // valid to acos(-(1 - alpha) / alpha) = 127.8 degrees: both sides of it are sampled
        assert_same_wide_projection(&e, &m, 170.0);
        assert_params_close(&mei_to_eucm(&m).unwrap(), &e);
        // alpha <= 0.5 (xi <= 1), where the boundary is z + xi |p| = 0
        let e = fisheye(LensModel::Eucm, &[300.0, 301.0, 639.2, 481.4, 0.4, 1.0]);
        let m = eucm_to_mei(&e).unwrap();
        assert_same_wide_projection(&e, &m, 170.0);
        assert_params_close(&mei_to_eucm(&m).unwrap(), &e);
    }

    #[test]
    fn double_sphere_special_cases_are_eucm_and_mei() {
        let ds = fisheye(
            LensModel::DoubleSphere,
            &[401.0, 400.6, 639.2, 481.4, 0.0, 0.59],
        );
        let e = double_sphere_to_eucm(&ds).unwrap();
        assert_eq!(e.params[4..], [0.59, 1.0]);
        assert_same_wide_projection(&ds, &e, 170.0);
        assert_params_close(&eucm_to_double_sphere(&e).unwrap(), &ds);
        for xi in [0.6, -0.3] {
            let ds = fisheye(
                LensModel::DoubleSphere,
                &[401.0, 400.6, 639.2, 481.4, xi, 0.0],
            );
            let m = double_sphere_to_mei(&ds).unwrap();
            // xi = -0.3 sees to acos(0.3) = 72.5 degrees
            assert_same_wide_projection(&ds, &m, if xi > 0.0 { 170.0 } else { 100.0 });
            assert_params_close(&mei_to_double_sphere(&m).unwrap(), &ds);
        }
    }

    #[test]
    fn kannala_brandt_variants_widen_and_narrow_exactly() {
        let kb4 = fisheye(
            LensModel::KB4,
            &[401.3, 400.6, 639.2, 481.4, 0.021, -0.0032, 4.1e-4, -2.8e-5],
        );
        let wide = LensModel::KannalaBrandt {
            radial: 6,
            decentering: true,
        };
        let k6p = kannala_brandt_to(&kb4, wide).unwrap();
        assert_eq!(k6p.params[8..], [0.0; 4]);
        assert_same_wide_projection(&kb4, &k6p, 179.0);
        assert_params_close(&kannala_brandt_to(&k6p, LensModel::KB4).unwrap(), &kb4);
        let kb2 = fisheye(
            LensModel::KannalaBrandt {
                radial: 2,
                decentering: false,
            },
            &[401.3, 400.6, 639.2, 481.4, 0.019, -0.0021],
        );
        let as_kb4 = kannala_brandt_to(&kb2, LensModel::KB4).unwrap();
        assert_same_wide_projection(&kb2, &as_kb4, 179.0);
        // dropping a non-zero coefficient is refused and names it
        let mut bad = k6p.clone();
        bad.params[9] = 1e-7; // k6
        let err = kannala_brandt_to(&bad, LensModel::KB4).unwrap_err();
        assert!(
            matches!(&err, CameraError::NotConvertible { reason, .. } if reason.contains("k6")),
            "{err}"
        );
        let mut bad = k6p.clone();
        bad.params[10] = 1e-5; // p1
        let narrow = LensModel::KannalaBrandt {
            radial: 6,
            decentering: false,
        };
        let err = kannala_brandt_to(&bad, narrow).unwrap_err();
        assert!(
            matches!(&err, CameraError::NotConvertible { reason, .. } if reason.contains("p1")),
            "{err}"
        );
        assert!(kannala_brandt_to(&kb4, LensModel::Mei).is_err());
    }

    #[test]
    fn inexact_wide_angle_conversions_say_why() {
        let e = fisheye(LensModel::Eucm, &[483.5, 483.1, 639.2, 481.4, 0.62, 1.05]);
        for result in [eucm_to_mei(&e), eucm_to_double_sphere(&e)] {
            let err = result.unwrap_err();
            assert!(
                matches!(&err, CameraError::NotConvertible { reason, .. } if reason.contains("beta")),
                "{err}"
            );
        }
        let m = fisheye(
            LensModel::Mei,
            &[948.4, 947.9, 639.2, 481.4, 1.2, -0.08, 0.0, 0.0, 0.0],
        );
        let err = mei_to_eucm(&m).unwrap_err();
        assert!(
            matches!(&err, CameraError::NotConvertible { reason, .. } if reason.contains("k1")),
            "{err}"
        );
        let m = fisheye(
            LensModel::Mei,
            &[948.4, 947.9, 639.2, 481.4, 1.2, 0.0, 0.0, 0.0, 0.0],
        );
        assert!(matches!(
            mei_to_double_sphere(&m),
            Err(CameraError::NotConvertible { .. })
        ));
        assert!(mei_to_eucm(&m).is_ok());
        let ds = fisheye(
            LensModel::DoubleSphere,
            &[401.0, 400.6, 639.2, 481.4, -0.18, 0.59],
        );
        assert!(double_sphere_to_eucm(&ds).is_err() && double_sphere_to_mei(&ds).is_err());
        let e1 = fisheye(LensModel::Eucm, &[483.5, 483.1, 639.2, 481.4, 1.0, 1.0]);
        assert!(matches!(
            eucm_to_mei(&e1),
            Err(CameraError::NotConvertible { .. })
        ));
        assert!(matches!(
            eucm_to_mei(&m),
            Err(CameraError::NotConvertible { .. })
        ));
    }
}
