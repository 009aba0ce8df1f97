//! What the lens model does to the image, from the camera alone: the displacement of each pixel
//! from where an ideal pinhole camera with the same focal length(s) and principal point would
//! put it.
//!
//! For a normalised point (x, y) (a ray (x, y, 1), camera frame x right, y down, z forward) the
//! ideal pixel is (cx + fx x, cy + fy y) (fx = fy = c for the one-focal models) and the actual
//! pixel is the model's projection; the displacement is actual - ideal, pixels.

use collinear_camera::Camera;
use nalgebra::{Vector2, Vector3};

/// The pinhole core of a camera: focal lengths and principal point, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCore {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl PinholeCore {
    /// The focal length(s) and principal point of any lens model (the parameter groups of
    /// `collinear_camera::LensModel`).
    pub fn of(camera: &Camera) -> Option<PinholeCore> {
        let f = camera.model.focal_indices();
        let c = camera.model.principal_point_indices();
        let get = |i: usize| camera.params.get(i).copied();
        let fx = get(*f.first()?)?;
        let fy = match f.get(1) {
            Some(&i) => get(i)?,
            None => fx,
        };
        Some(PinholeCore {
            fx,
            fy,
            cx: get(*c.first()?)?,
            cy: get(*c.get(1)?)?,
        })
    }

    /// The ideal pixel of a normalised point.
    pub fn ideal(&self, xy: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.cx + self.fx * xy.x, self.cy + self.fy * xy.y)
    }

    /// The normalised point whose ideal pixel is `px`.
    pub fn normalised(&self, px: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy)
    }
}

/// Displacement (actual - ideal, pixels) of the ray whose ideal pinhole pixel is `ideal_px`;
/// `None` where the model cannot project it.
pub fn displacement_at_ideal(
    camera: &Camera,
    core: &PinholeCore,
    ideal_px: &Vector2<f64>,
) -> Option<Vector2<f64>> {
    let xy = core.normalised(ideal_px);
    let actual = camera.project(&Vector3::new(xy.x, xy.y, 1.0)).ok()?;
    Some(actual - ideal_px)
}

/// Displacement (actual - ideal, pixels) of the ray seen at image pixel `px`; `None` where the
/// pixel has no ray in front of the camera.
pub fn displacement_at_pixel(
    camera: &Camera,
    core: &PinholeCore,
    px: &Vector2<f64>,
) -> Option<Vector2<f64>> {
    let xy = camera.unproject_normalized(px).ok()?;
    Some(px - core.ideal(&xy))
}

/// The distortion profile: at ideal radii `radii_px` from the principal point, the radial
/// component of the displacement (positive outwards) over `directions` equally spaced
/// directions: (mean, min, max) per radius, `None` where no direction projects.
pub fn radial_profile(
    camera: &Camera,
    core: &PinholeCore,
    radii_px: &[f64],
    directions: usize,
) -> Vec<Option<(f64, f64, f64)>> {
    radii_px
        .iter()
        .map(|&radius| {
            let values: Vec<f64> = (0..directions.max(1))
                .filter_map(|k| {
                    let phi = std::f64::consts::TAU * k as f64 / directions.max(1) as f64;
                    let dir = Vector2::new(phi.cos(), phi.sin());
                    let ideal = Vector2::new(core.cx, core.cy) + dir * radius;
                    displacement_at_ideal(camera, core, &ideal).map(|d| d.dot(&dir))
                })
                .collect();
            if values.is_empty() {
                return None;
            }
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            let min = values.iter().copied().fold(f64::INFINITY, f64::min);
            let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            Some((mean, min, max))
        })
        .collect()
}

/// Largest distance from the principal point to a corner of the sensor, pixels.
pub fn corner_radius(camera: &Camera, core: &PinholeCore) -> f64 {
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    [
        (-0.5, -0.5),
        (w - 0.5, -0.5),
        (-0.5, h - 0.5),
        (w - 0.5, h - 0.5),
    ]
    .iter()
    .map(|&(u, v)| ((u - core.cx).powi(2) + (v - core.cy).powi(2)).sqrt())
    .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel};

    fn size() -> ImageSize {
        ImageSize {
            width: 1280,
            height: 960,
        }
    }

    #[test]
    fn a_pinhole_has_no_distortion() {
        let cam = Camera::new(
            LensModel::Pinhole { skew: false },
            vec![800.0, 790.0, 640.0, 470.0],
            size(),
        )
        .unwrap();
        let core = PinholeCore::of(&cam).unwrap();
        assert_eq!(
            (core.fx, core.fy, core.cx, core.cy),
            (800.0, 790.0, 640.0, 470.0)
        );
        for px in [
            Vector2::new(0.0, 0.0),
            Vector2::new(1279.0, 959.0),
            Vector2::new(300.0, 700.0),
        ] {
            assert!(displacement_at_pixel(&cam, &core, &px).unwrap().norm() < 1e-9);
            assert!(displacement_at_ideal(&cam, &core, &px).unwrap().norm() < 1e-9);
        }
    }

    #[test]
    fn brown_k1_displacement_is_the_closed_form_radial_term() {
        // Brown on normalised coordinates: x_d = x (1 + K1 r^2), so the radial displacement at
        // ideal radius R px is c K1 (R / c)^3.
        let (c, k1) = (760.0, -0.2);
        let model = LensModel::Brown {
            radial: 1,
            decentering: false,
            affinity: false,
        };
        let cam = Camera::new(model, vec![c, 640.0, 480.0, k1], size()).unwrap();
        let core = PinholeCore::of(&cam).unwrap();
        assert_eq!(core.fx, core.fy);
        let radii = [0.0, 200.0, 400.0, 600.0];
        let profile = radial_profile(&cam, &core, &radii, 8);
        for (&radius, p) in radii.iter().zip(&profile) {
            let (mean, min, max) = p.unwrap();
            let expected = c * k1 * (radius / c).powi(3);
            assert!(
                (mean - expected).abs() < 1e-9,
                "{radius}: {mean} vs {expected}"
            );
            // Radially symmetric: every direction agrees.
            assert!(max - min < 1e-9);
        }
        // The two directions of evaluation agree: from the pixel seen (unprojection) and from
        // the ideal pixel (projection).
        let ideal = Vector2::new(640.0 + 300.0, 480.0 + 200.0);
        let d = displacement_at_ideal(&cam, &core, &ideal).unwrap();
        let back = displacement_at_pixel(&cam, &core, &(ideal + d)).unwrap();
        assert!((back - d).norm() < 1e-8);
        let corner = corner_radius(&cam, &core);
        assert!((corner - (640.5f64.powi(2) + 480.5f64.powi(2)).sqrt()).abs() < 1e-9);
    }
}
