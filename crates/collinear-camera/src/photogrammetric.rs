//! The photogrammetric millimetre view of a Brown camera, for reporting.
//!
//! collinear's Brown model works in pixels on normalised coordinates with v down
//! (see [`crate::brown`]). Photogrammetric reports state the same model in millimetres on the
//! sensor, with the origin at the image centre and the y axis UP. With pixel pitch `s` (mm/px,
//! square pixels) and image centre (u_c, v_c) = ((W-1)/2, (H-1)/2) in pixels
//! ((0, 0) = centre of the top-left pixel), the image coordinates are
//!
//! ```text
//! x_mm = s (u - u_c),        y_mm = -s (v - v_c)             (y up)
//! ```
//!
//! and the parameters become
//!
//! ```text
//! c_mm  = s c                         principal distance
//! x0_mm = s (cx - u_c)                principal point offset from the image centre, x right
//! y0_mm = -s (cy - v_c)               ... y UP (a principal point below the centre has y0 < 0)
//! k_mm[i-1] = K_i / c_mm^(2i)         so that sum K_i r^(2i) = sum k_mm[i-1] r_mm^(2i), r_mm = c_mm r
//! p_mm  = [P1 / c_mm, -P2 / c_mm]     decentering in mm^-1; P2 changes sign with the y flip
//! b     = [B1, -B2]                   affinity and shear (dimensionless); B2 flips with y
//! ```
//!
//! With x̄ = x_mm - x0_mm and ȳ = y_mm - y0_mm the ideal (undistorted) image point c_mm (x, -y)
//! and r̄^2 = x̄^2 + ȳ^2, this gives the familiar form in the distorting direction:
//! Δx = x̄ Σ k_i r̄^(2i) + p1 (r̄^2 + 2 x̄^2) + 2 p2 x̄ ȳ + b1 x̄ + b2 ȳ and
//! Δy = ȳ Σ k_i r̄^(2i) + 2 p1 x̄ ȳ + p2 (r̄^2 + 2 ȳ^2), where the affinity terms act on the
//! distorted point. Note that packages such as Australis apply the same form as a *correction*
//! of measured coordinates (the inverse direction); their values are not these and need
//! [`crate::fit`] to convert.

use serde::{Deserialize, Serialize};

use crate::error::{CameraError, Result};
use crate::model::{LensModel, BROWN_MAX_RADIAL};
use crate::{brown, Camera, ImageSize};

/// A Brown camera in millimetres, y axis up, principal point relative to the image centre.
/// See the module documentation for the exact sign conventions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhotogrammetricParams {
    /// Principal distance in mm.
    pub c_mm: f64,
    /// Principal point x offset from the image centre ((W-1)/2 px), mm, x right.
    pub x0_mm: f64,
    /// Principal point y offset from the image centre ((H-1)/2 px), mm, y UP.
    pub y0_mm: f64,
    /// Radial coefficients for the image radius in mm: k_mm[i-1] = K_i / c_mm^(2i), unit mm^-2i.
    pub k_mm: Vec<f64>,
    /// Decentering p1, p2 in mm^-1 (zero when the model has none): [P1 / c_mm, -P2 / c_mm].
    pub p_mm: [f64; 2],
    /// Affinity and shear b1, b2, dimensionless (zero when absent): [B1, -B2].
    pub b: [f64; 2],
    /// Pixel pitch in mm per pixel (square pixels).
    pub pixel_pitch_mm: f64,
    /// Image size in pixels, which fixes the image centre.
    pub image_size: ImageSize,
    /// The Brown model the values came from (which groups are present).
    pub model: LensModel,
}

fn check_pitch(pixel_pitch_mm: f64) -> Result<()> {
    if pixel_pitch_mm.is_finite() && pixel_pitch_mm > 0.0 {
        return Ok(());
    }
    Err(CameraError::InvalidParameter {
        name: "pixel_pitch_mm".to_string(),
        value: pixel_pitch_mm,
        reason: "the pixel pitch must be finite and > 0 (mm per pixel)".to_string(),
    })
}

/// The millimetre view of a Brown camera with square pixels of `pixel_pitch_mm` mm.
pub fn to_photogrammetric(cam: &Camera, pixel_pitch_mm: f64) -> Result<PhotogrammetricParams> {
    cam.validate()?;
    check_pitch(pixel_pitch_mm)?;
    let LensModel::Brown {
        radial,
        decentering,
        affinity,
    } = cam.model
    else {
        return Err(CameraError::NotConvertible {
            from: cam.model.name(),
            to: "photogrammetric".to_string(),
            reason: "the millimetre view is defined for Brown cameras; convert or fit first"
                .to_string(),
        });
    };
    let (c, _) = brown::coeffs(radial, decentering, affinity, &cam.params)?;
    let centre = cam.image_size.center();
    let c_mm = pixel_pitch_mm * c.c;
    let c2 = c_mm * c_mm;
    let mut scale = 1.0;
    let k_mm =
        c.k.iter()
            .take(usize::from(radial))
            .map(|k| {
                scale *= c2;
                k / scale
            })
            .collect();
    Ok(PhotogrammetricParams {
        c_mm,
        x0_mm: pixel_pitch_mm * (c.cx - centre.x),
        y0_mm: -pixel_pitch_mm * (c.cy - centre.y),
        k_mm,
        p_mm: [c.p[0] / c_mm, -c.p[1] / c_mm],
        b: [c.b[0], -c.b[1]],
        pixel_pitch_mm,
        image_size: cam.image_size,
        model: cam.model,
    })
}

/// The Brown camera of a millimetre view (inverse of [`to_photogrammetric`]). Errors when
/// `model` is not Brown, `k_mm` does not have `radial` entries, a group absent from the model
/// has non-zero values, or the values are invalid.
pub fn from_photogrammetric(pp: &PhotogrammetricParams) -> Result<Camera> {
    check_pitch(pp.pixel_pitch_mm)?;
    let LensModel::Brown {
        radial,
        decentering,
        affinity,
    } = pp.model
    else {
        return Err(CameraError::NotConvertible {
            from: "photogrammetric".to_string(),
            to: pp.model.name(),
            reason: "the millimetre view describes Brown cameras only".to_string(),
        });
    };
    if pp.k_mm.len() != usize::from(radial) || radial > BROWN_MAX_RADIAL {
        return Err(CameraError::WrongParameterCount {
            model: pp.model.name(),
            expected: usize::from(radial),
            got: pp.k_mm.len(),
        });
    }
    reject_absent(!decentering, pp.p_mm, "p_mm", pp)?;
    reject_absent(!affinity, pp.b, "b", pp)?;
    let centre = pp.image_size.center();
    let c = pp.c_mm / pp.pixel_pitch_mm;
    let mut params = vec![
        c,
        centre.x + pp.x0_mm / pp.pixel_pitch_mm,
        centre.y - pp.y0_mm / pp.pixel_pitch_mm,
    ];
    let c2 = pp.c_mm * pp.c_mm;
    let mut scale = 1.0;
    for k in &pp.k_mm {
        scale *= c2;
        params.push(k * scale);
    }
    if decentering {
        params.extend([pp.p_mm[0] * pp.c_mm, -pp.p_mm[1] * pp.c_mm]);
    }
    if affinity {
        params.extend([pp.b[0], -pp.b[1]]);
    }
    Camera::new(pp.model, params, pp.image_size)
}

fn reject_absent(
    absent: bool,
    values: [f64; 2],
    name: &str,
    pp: &PhotogrammetricParams,
) -> Result<()> {
    if absent && values.iter().any(|v| *v != 0.0) {
        return Err(CameraError::NotConvertible {
            from: "photogrammetric".to_string(),
            to: pp.model.name(),
            reason: format!("{name} = {values:?} is non-zero but the model has no such group"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{brown as brown_model, representative_cameras};
    use nalgebra::{Vector2, Vector3};

    fn brown_cams() -> Vec<Camera> {
        representative_cameras()
            .into_iter()
            .filter(|c| matches!(c.model, LensModel::Brown { .. }))
            .collect()
    }

    #[test]
    fn round_trip_is_exact() {
        for cam in brown_cams() {
            let pp = to_photogrammetric(&cam, 0.00345).unwrap();
            let back = from_photogrammetric(&pp).unwrap();
            assert_eq!(back.model, cam.model);
            for (a, b) in cam.params.iter().zip(&back.params) {
                assert!((a - b).abs() <= 1e-12 * a.abs().max(1e-300), "{a} vs {b}");
            }
        }
    }

    #[test]
    fn signs_and_units() {
        let size = ImageSize {
            width: 4000,
            height: 3000,
        };
        // principal point 10 px right of and 20 px below the centre (1999.5, 1499.5)
        let cam = Camera::new(
            brown_model(1, true, true),
            vec![4000.0, 2009.5, 1519.5, -0.2, 1e-4, 2e-4, 1e-3, 5e-4],
            size,
        )
        .unwrap();
        let pp = to_photogrammetric(&cam, 0.005).unwrap();
        assert!((pp.c_mm - 20.0).abs() < 1e-12);
        assert!((pp.x0_mm - 0.05).abs() < 1e-12);
        assert!(
            (pp.y0_mm + 0.1).abs() < 1e-12,
            "below the centre is negative y0 (y up)"
        );
        assert!((pp.k_mm[0] + 0.2 / 400.0).abs() < 1e-15);
        assert_eq!(pp.p_mm, [1e-4 / 20.0, -2e-4 / 20.0]);
        assert_eq!(pp.b, [1e-3, -5e-4]);
    }

    /// The mm formulation in the module header predicts the same image point as the pixel model.
    #[test]
    fn millimetre_formula_matches_projection() {
        for cam in brown_cams() {
            let pp = to_photogrammetric(&cam, 0.00345).unwrap();
            let centre = cam.image_size.center();
            let p = Vector3::new(0.31, -0.22, 1.0);
            let px = cam.project(&p).unwrap();
            let measured = Vector2::new(
                pp.pixel_pitch_mm * (px.x - centre.x) - pp.x0_mm,
                -pp.pixel_pitch_mm * (px.y - centre.y) - pp.y0_mm,
            );
            let ideal = Vector2::new(pp.c_mm * p.x, -pp.c_mm * p.y);
            let r2 = ideal.norm_squared();
            let mut radial = 0.0;
            let mut rp = 1.0;
            for k in &pp.k_mm {
                rp *= r2;
                radial += k * rp;
            }
            let [p1, p2] = pp.p_mm;
            let (x, y) = (ideal.x, ideal.y);
            let xd = x + x * radial + p1 * (r2 + 2.0 * x * x) + 2.0 * p2 * x * y;
            let yd = y + y * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * y * y);
            let predicted = Vector2::new(xd + pp.b[0] * xd + pp.b[1] * yd, yd);
            assert!((predicted - measured).amax() < 1e-12, "{}", cam.model);
        }
    }

    #[test]
    fn bad_inputs() {
        let cam = brown_cams().remove(0);
        assert!(matches!(
            to_photogrammetric(&cam, 0.0),
            Err(CameraError::InvalidParameter { .. })
        ));
        assert!(matches!(
            to_photogrammetric(&cam, f64::NAN),
            Err(CameraError::InvalidParameter { .. })
        ));
        let mut pp = to_photogrammetric(&cam, 0.004).unwrap();
        pp.k_mm.push(0.0);
        assert!(matches!(
            from_photogrammetric(&pp),
            Err(CameraError::WrongParameterCount { .. })
        ));
        pp.k_mm.pop();
        pp.p_mm = [1e-5, 0.0]; // brown-k3 has no decentering
        assert!(matches!(
            from_photogrammetric(&pp),
            Err(CameraError::NotConvertible { .. })
        ));
        let ocv = representative_cameras().remove(3);
        assert!(matches!(
            to_photogrammetric(&ocv, 0.004),
            Err(CameraError::NotConvertible { .. })
        ));
    }
}
