//! True cameras of a given diagonal field of view, for every lens family.
//!
//! Each family keeps one typical shape (its distortion or projection parameters); the focal
//! length is then solved so that the image corner farthest from the principal point sees
//! `diagonal_fov_deg / 2` off the axis. The result is checked to be one-to-one out to that
//! angle (the image radius grows with the angle), so the image holds no fold.

use collinear_camera::{Camera, ImageSize, LensModel};
use nalgebra::Vector3;

use crate::{Result, SimError};

/// Samples of the one-to-one check between the axis and the corner angle.
const MONOTONE_SAMPLES: usize = 400;
/// The widest diagonal field of view of a perspective (rectilinear) truth: beyond it the
/// image radius tan(theta) runs away, and no real rectilinear lens goes there.
pub const MAX_PERSPECTIVE_FOV_DEG: f64 = 150.0;

/// A camera of family `model` whose diagonal field of view (twice the angle off the axis at
/// the corner farthest from the principal point) is `diagonal_fov_deg`, on `size`, with the
/// principal point 1% of the size off the centre and fy = 0.999 fx.
///
/// Shapes: OpenCV (perspective) k1..k3 give 12% barrel distortion at the corner, decentering
/// 1e-4; Kannala-Brandt k1..k4 = 0.021, -0.0032, 4.1e-4, -2.8e-5 (further terms 0); Double
/// Sphere xi -0.18, alpha 0.59 (Usenko et al.'s fits of real fisheyes); EUCM alpha 0.62,
/// beta 1.05; Mei xi 1.0, k1 -0.05, k2 0.01, p 1e-4. Brown and pinhole models are perspective
/// with the same radial shape as OpenCV's where they have the terms.
pub fn camera_with_fov(model: LensModel, diagonal_fov_deg: f64, size: ImageSize) -> Result<Camera> {
    let half_angle = 0.5 * diagonal_fov_deg.to_radians();
    let widest = if model.is_perspective() {
        MAX_PERSPECTIVE_FOV_DEG
    } else {
        // Every fisheye family here is one-to-one to at least 110 degrees off the axis with
        // the shapes above; the check below refuses what is not.
        220.0
    };
    if !(1.0..=widest).contains(&diagonal_fov_deg) {
        return Err(SimError::InvalidSpec(format!(
            "diagonal field of view {diagonal_fov_deg} degrees is outside 1..{widest} for a {model} lens"
        )));
    }
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let (cx, cy) = (0.51 * (w - 1.0), 0.49 * (h - 1.0));
    // The corner farthest from the principal point.
    let corner = (cx.max(w - 1.0 - cx), cy.max(h - 1.0 - cy));
    let corner_radius = corner.0.hypot(corner.1);
    let shape = shape_params(model, half_angle)?;
    let unit = Camera::new(model, with_core(model, 1.0, 0.0, 0.0, &shape), size)?;
    let direction = (corner.0 / corner_radius, corner.1 / corner_radius);
    let radius_at = |theta: f64| -> Result<f64> {
        let ray = Vector3::new(
            theta.sin() * direction.0,
            theta.sin() * direction.1,
            theta.cos(),
        );
        Ok(unit.project(&ray)?.norm())
    };
    let mut previous = 0.0;
    for i in 1..=MONOTONE_SAMPLES {
        let theta = half_angle * i as f64 / MONOTONE_SAMPLES as f64;
        let r = radius_at(theta).map_err(|_| not_one_to_one(model, theta))?;
        if r.is_nan() || r <= previous {
            return Err(not_one_to_one(model, theta));
        }
        previous = r;
    }
    // Exact for radially symmetric lenses; decentering turns the corner's ray slightly, which
    // a few fixed-point steps on the focal length take out.
    let mut focal = corner_radius / previous;
    let corner_px = nalgebra::Vector2::new(
        if cx > 0.5 * (w - 1.0) { 0.0 } else { w - 1.0 },
        if cy > 0.5 * (h - 1.0) { 0.0 } else { h - 1.0 },
    );
    for _ in 0..FOCAL_STEPS {
        let camera = Camera::new(model, with_core(model, focal, cx, cy, &shape), size)?;
        let seen = camera.unproject(&corner_px)?.angle(&Vector3::z());
        focal *= radius_at(seen)? / previous;
    }
    Ok(Camera::new(
        model,
        with_core(model, focal, cx, cy, &shape),
        size,
    )?)
}

/// Fixed-point steps of the focal length (each gains about four digits).
const FOCAL_STEPS: usize = 4;

fn not_one_to_one(model: LensModel, theta: f64) -> SimError {
    SimError::InvalidSpec(format!(
        "a {model} lens of this shape folds or has no image {:.1} degrees off the axis; choose a narrower field of view",
        theta.to_degrees()
    ))
}

/// The parameters after the core (focal lengths and principal point) of the family's shape;
/// perspective radial terms are scaled by the corner's normalised radius tan(half_angle) so
/// that the distortion at the corner does not depend on the field of view.
fn shape_params(model: LensModel, half_angle: f64) -> Result<Vec<f64>> {
    let r2 = half_angle.tan().powi(2);
    let radial = [-0.15 / r2, 0.035 / (r2 * r2), -0.003 / (r2 * r2 * r2)];
    let names = model.param_names();
    names[model.focal_indices().len() + 2..]
        .iter()
        .map(|name| shape_value(model, name, &radial))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| {
            SimError::InvalidSpec(format!("no typical shape is defined for a {model} lens"))
        })
}

fn shape_value(model: LensModel, name: &str, radial: &[f64; 3]) -> Option<f64> {
    let value = match (model, name) {
        (LensModel::DoubleSphere, "xi") => -0.18,
        (LensModel::DoubleSphere, "alpha") => 0.59,
        (LensModel::Eucm, "alpha") => 0.62,
        (LensModel::Eucm, "beta") => 1.05,
        (LensModel::Mei, "xi") => 1.0,
        (LensModel::Mei, "k1") => -0.05,
        (LensModel::Mei, "k2") => 0.01,
        (LensModel::KannalaBrandt { .. }, name) => match name {
            "k1" => 0.021,
            "k2" => -0.0032,
            "k3" => 4.1e-4,
            "k4" => -2.8e-5,
            "p1" | "p2" => 1e-4,
            _ => 0.0,
        },
        (_, "k1" | "K1") => radial[0],
        (_, "k2" | "K2") => radial[1],
        (_, "k3" | "K3") => radial[2],
        (_, "p1" | "p2" | "P1" | "P2") => 1e-4,
        (_, "skew" | "B1" | "B2") => 0.0,
        (_, name) if name.starts_with('k') || name.starts_with('K') => 0.0,
        (_, name) if name.starts_with('s') || name.starts_with("tau") => 0.0,
        _ => return None,
    };
    Some(value)
}

/// The full parameter vector: focal length(s), principal point, then the shape.
fn with_core(model: LensModel, focal: f64, cx: f64, cy: f64, shape: &[f64]) -> Vec<f64> {
    let mut params = match model.focal_indices().len() {
        1 => vec![focal],
        _ => vec![focal, 0.999 * focal],
    };
    params.extend([cx, cy]);
    params.extend_from_slice(shape);
    params
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIZE: ImageSize = ImageSize {
        width: 1280,
        height: 960,
    };

    fn corner_angle_deg(camera: &Camera) -> f64 {
        let (cx, cy) = (camera.params[2], camera.params[3]);
        let corner = nalgebra::Vector2::new(0.0, 959.0);
        let far = if cx > 639.5 {
            corner
        } else {
            nalgebra::Vector2::new(1279.0, 959.0)
        };
        let far = if cy < 479.5 {
            far
        } else {
            nalgebra::Vector2::new(far.x, 0.0)
        };
        let ray = camera.unproject(&far).unwrap();
        ray.angle(&Vector3::z()).to_degrees()
    }

    #[test]
    fn every_family_sees_the_asked_field_of_view() {
        let families = [
            (LensModel::KB4, vec![40.0, 120.0, 200.0]),
            (LensModel::DoubleSphere, vec![40.0, 120.0, 200.0]),
            (LensModel::Eucm, vec![40.0, 120.0, 200.0]),
            (LensModel::Mei, vec![40.0, 120.0, 200.0]),
            (
                LensModel::OpenCv(collinear_camera::OpenCvTerms {
                    k3: true,
                    rational: false,
                    thin_prism: false,
                    tilt: false,
                }),
                vec![40.0, 90.0, 140.0],
            ),
        ];
        for (model, fovs) in families {
            for fov in fovs {
                let camera = camera_with_fov(model, fov, SIZE).unwrap();
                let seen = 2.0 * corner_angle_deg(&camera);
                assert!((seen - fov).abs() < 1e-6 * fov, "{model} {fov}: {seen}");
            }
        }
    }

    #[test]
    fn a_perspective_lens_cannot_see_half_the_sphere() {
        let model = LensModel::Pinhole { skew: false };
        assert!(camera_with_fov(model, 180.0, SIZE).is_err());
        assert!(camera_with_fov(model, f64::NAN, SIZE).is_err());
    }
}
