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
//!
//! The image size is carried over unchanged.

use crate::error::{CameraError, Result};
use crate::model::{LensModel, OpenCvLayout, OpenCvTerms};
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
}
