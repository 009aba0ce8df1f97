//! Output views for wide lenses, the projections of mrcal-reproject-image: a [`View`] maps an
//! output pixel (u, v) to a ray through the angles or plane coordinates
//! a = (u - cx) / fx, b = (v - cy) / fy:
//!
//! | projection | ray | a, b of a ray (x, y, z) |
//! |---|---|---|
//! | pinhole | (a, b, 1) | x / z, y / z |
//! | stereographic | (a, b, 1 - (a^2 + b^2) / 4) | 2 (x, y) / (\|p\| + z) |
//! | equirectangular | (cos b sin a, sin b, cos b cos a) | atan2(x, z), asin(y / \|p\|) |
//! | cylindrical | (sin a, b, cos a) | atan2(x, z), y / sqrt(x^2 + z^2) |
//! | latlon | (sin a, cos a sin b, cos a cos b) | asin(x / \|p\|), atan2(y, z) |
//!
//! Equirectangular is longitude-latitude about the camera's y axis (a panorama's view);
//! latlon turns about the x axis instead, so every plane through the x axis is one row: after a
//! stereo rotation that puts the baseline on x, every epipolar plane is a row of both images
//! and the column difference is an angular disparity ([`latlon_range`]), valid up to 180
//! degrees across, where a pinhole rectification cannot go.

use collinear_camera::{Camera, ImageSize};
use nalgebra::{Vector2, Vector3};

use crate::error::{RectifyError, Result};

/// How a [`View`] maps its pixels to rays (module header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewProjection {
    /// Central perspective: straight lines stay straight; below 180 degrees across.
    Pinhole,
    /// Conformal (angles and small circles kept); below 360 degrees across.
    Stereographic,
    /// Longitude-latitude about the y axis; up to 360 degrees across.
    Equirectangular,
    /// Longitude about the y axis, perspective height; up to 360 degrees across.
    Cylindrical,
    /// Longitude-latitude about the x axis: rows are planes through the x axis (the baseline
    /// of a rectified stereo pair); up to 180 degrees across.
    LatLon,
}

impl ViewProjection {
    /// Every projection, in the order of the module header.
    pub const ALL: [ViewProjection; 5] = [
        ViewProjection::Pinhole,
        ViewProjection::Stereographic,
        ViewProjection::Equirectangular,
        ViewProjection::Cylindrical,
        ViewProjection::LatLon,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ViewProjection::Pinhole => "pinhole",
            ViewProjection::Stereographic => "stereographic",
            ViewProjection::Equirectangular => "equirectangular",
            ViewProjection::Cylindrical => "cylindrical",
            ViewProjection::LatLon => "latlon",
        }
    }

    /// The projection called `name` ([`ViewProjection::name`]).
    pub fn from_name(name: &str) -> Option<ViewProjection> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Largest horizontal field of view, degrees (exclusive for pinhole and stereographic).
    pub fn max_fov_deg(self) -> f64 {
        match self {
            ViewProjection::Pinhole | ViewProjection::LatLon => 180.0,
            _ => 360.0,
        }
    }

    /// Whether a view of this projection can span `horizontal_fov_deg` across: more than 0
    /// and below [`ViewProjection::max_fov_deg`], or up to it where the maximum is 360 and the
    /// projection holds the whole circle (all but stereographic). Errors: `InvalidArgument`.
    pub fn check_fov(self, horizontal_fov_deg: f64) -> Result<()> {
        let max = self.max_fov_deg();
        let closed = max == 360.0 && self != ViewProjection::Stereographic;
        let within = horizontal_fov_deg > 0.0
            && (horizontal_fov_deg < max || (closed && horizontal_fov_deg == max));
        if within {
            return Ok(());
        }
        Err(RectifyError::InvalidArgument {
            name: "horizontal_fov_deg",
            value: horizontal_fov_deg.to_string(),
            reason: format!(
                "a {} view spans more than 0 and {} {max} degrees",
                self.name(),
                if closed { "at most" } else { "less than" }
            ),
        })
    }

    /// The ray of the coordinates (a, b); `None` outside the projection's domain.
    fn ray(self, a: f64, b: f64) -> Option<Vector3<f64>> {
        use std::f64::consts::{FRAC_PI_2, PI};
        let ray = match self {
            ViewProjection::Pinhole => Vector3::new(a, b, 1.0),
            ViewProjection::Stereographic => Vector3::new(a, b, 1.0 - (a * a + b * b) / 4.0),
            ViewProjection::Equirectangular if a.abs() <= PI && b.abs() <= FRAC_PI_2 => {
                Vector3::new(b.cos() * a.sin(), b.sin(), b.cos() * a.cos())
            }
            ViewProjection::Cylindrical if a.abs() <= PI => Vector3::new(a.sin(), b, a.cos()),
            ViewProjection::LatLon if a.abs() <= FRAC_PI_2 && b.abs() <= PI => {
                Vector3::new(a.sin(), a.cos() * b.sin(), a.cos() * b.cos())
            }
            _ => return None,
        };
        ray.iter().all(|c| c.is_finite()).then_some(ray)
    }

    /// The coordinates (a, b) of `ray`; `None` where the projection has none (behind a
    /// pinhole, the back pole of a stereographic view, the poles of a cylinder).
    fn coordinates(self, ray: &Vector3<f64>) -> Option<(f64, f64)> {
        let (x, y, z) = (ray.x, ray.y, ray.z);
        let norm = ray.norm();
        if !(norm > 0.0) || !norm.is_finite() {
            return None;
        }
        let ab = match self {
            ViewProjection::Pinhole if z > 0.0 => (x / z, y / z),
            ViewProjection::Stereographic if norm + z > 0.0 => {
                (2.0 * x / (norm + z), 2.0 * y / (norm + z))
            }
            ViewProjection::Equirectangular => (x.atan2(z), (y / norm).asin()),
            ViewProjection::Cylindrical if x.hypot(z) > 0.0 => (x.atan2(z), y / x.hypot(z)),
            ViewProjection::LatLon => ((x / norm).asin(), y.atan2(z)),
            _ => return None,
        };
        Some(ab)
    }

    /// The coordinate a of a ray `theta` radians off the axis in the x-z plane.
    fn coordinate_at(self, theta: f64) -> f64 {
        match self {
            ViewProjection::Pinhole => theta.tan(),
            ViewProjection::Stereographic => 2.0 * (theta / 2.0).tan(),
            _ => theta,
        }
    }
}

/// An output view: a projection with its focal lengths and centre, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// The projection.
    pub projection: ViewProjection,
    /// Pixels per unit of a and of b (module header).
    pub fx: f64,
    /// As `fx`, for b.
    pub fy: f64,
    /// The pixel of a = 0.
    pub cx: f64,
    /// The pixel of b = 0.
    pub cy: f64,
    /// Output image size.
    pub size: ImageSize,
}

impl View {
    /// The view of `size` whose width spans `horizontal_fov_deg` symmetrically about the axis,
    /// with fy = fx and the centre in the middle of the image.
    ///
    /// Errors: `InvalidArgument` for a field of view [`ViewProjection::check_fov`] refuses or
    /// an empty size.
    pub fn with_fov(
        projection: ViewProjection,
        horizontal_fov_deg: f64,
        size: ImageSize,
    ) -> Result<View> {
        projection.check_fov(horizontal_fov_deg)?;
        if size.width == 0 || size.height == 0 {
            return Err(RectifyError::InvalidArgument {
                name: "size",
                value: format!("{}x{}", size.width, size.height),
                reason: "a view needs at least one pixel".into(),
            });
        }
        let half = horizontal_fov_deg.to_radians() / 2.0;
        let f = f64::from(size.width) / 2.0 / projection.coordinate_at(half);
        Ok(View {
            projection,
            fx: f,
            fy: f,
            cx: (f64::from(size.width) - 1.0) / 2.0,
            cy: (f64::from(size.height) - 1.0) / 2.0,
            size,
        })
    }

    /// The ray (camera frame of the view, not normalised) of pixel `px`; `None` outside the
    /// projection's domain.
    pub fn ray(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.projection
            .ray((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy)
    }

    /// The pixel of `ray`; `None` where the projection has none.
    pub fn project(&self, ray: &Vector3<f64>) -> Option<Vector2<f64>> {
        let (a, b) = self.projection.coordinates(ray)?;
        Some(Vector2::new(self.fx * a + self.cx, self.fy * b + self.cy))
    }
}

/// The horizontal field of view of `camera`, degrees: from the farthest pixel left of the
/// principal point to the farthest right of it, on the principal point's row, that has a ray
/// (a circular fisheye has none in its black corners). More than 180 for a fisheye that sees
/// behind itself.
///
/// Errors: `NotInvertible` when no pixel of that row on one side has a ray (reported at the
/// principal point), `Degenerate` when the principal point is outside the image.
pub fn horizontal_fov_deg(camera: &Camera) -> Result<f64> {
    let pp = camera.model.principal_point_indices();
    let (cx, cy) = match (camera.params.get(pp[0]), camera.params.get(pp[1])) {
        (Some(&cx), Some(&cy)) => (cx, cy),
        _ => (
            (f64::from(camera.image_size.width) - 1.0) / 2.0,
            (f64::from(camera.image_size.height) - 1.0) / 2.0,
        ),
    };
    let width = f64::from(camera.image_size.width);
    let steps = camera.image_size.width.max(2);
    let off_axis = |u: f64| -> Option<f64> {
        let ray = camera.unproject(&Vector2::new(u, cy)).ok()?;
        Some((ray.z / ray.norm()).clamp(-1.0, 1.0).acos())
    };
    let widest = |from: f64, to: f64| -> Option<f64> {
        (0..=steps)
            .map(|k| from + (to - from) * f64::from(k) / f64::from(steps))
            .find_map(off_axis)
    };
    let side = |edge: f64| {
        widest(edge, cx).ok_or_else(|| {
            // No pixel of the half row has a ray: report the one at the principal point.
            let px = Vector2::new(cx, cy);
            match camera.unproject(&px) {
                Err(source) => RectifyError::NotInvertible {
                    u: px.x,
                    v: px.y,
                    model: camera.model.name(),
                    source,
                },
                Ok(_) => RectifyError::Degenerate {
                    what: format!("the principal point ({cx:.1}, {cy:.1}) lies outside the image"),
                },
            }
        })
    };
    let (left, right) = (side(-0.5)?, side(width - 0.5)?);
    Ok((left + right).to_degrees())
}

/// Range from the left camera of the point seen at latlon columns `a_left` and `a_right`
/// (radians, [`ViewProjection::LatLon`] views of a rectified pair) with the right camera
/// `baseline` along +x of the left one: r = baseline cos(a_right) / sin(a_left - a_right),
/// from the triangle in the epipolar plane. `None` for parallel rays (no positive range).
pub fn latlon_range(a_left: f64, a_right: f64, baseline: f64) -> Option<f64> {
    let r = baseline * a_right.cos() / (a_left - a_right).sin();
    (r.is_finite() && r > 0.0).then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size() -> ImageSize {
        ImageSize {
            width: 800,
            height: 600,
        }
    }

    #[test]
    fn rays_and_pixels_are_inverse_over_each_projection() {
        for projection in ViewProjection::ALL {
            let fov = projection.max_fov_deg() - 20.0;
            let view = View::with_fov(projection, fov, size()).unwrap();
            for (u, v) in [(0.0, 0.0), (399.5, 299.5), (799.0, 10.0), (123.0, 599.0)] {
                let px = Vector2::new(u, v);
                let Some(ray) = view.ray(&px) else {
                    continue;
                };
                let back = view.project(&(ray * 3.7)).unwrap();
                assert!((back - px).norm() < 1e-9, "{projection:?} {px} -> {back}");
            }
        }
    }

    #[test]
    fn the_field_of_view_reaches_the_image_edges() {
        for projection in ViewProjection::ALL {
            let fov: f64 = 150.0;
            let view = View::with_fov(projection, fov, size()).unwrap();
            let edge = view.ray(&Vector2::new(799.5, view.cy)).unwrap();
            let theta = (edge.x.atan2(edge.z)).to_degrees();
            assert!((theta - fov / 2.0).abs() < 1e-9, "{projection:?}: {theta}");
        }
        assert!(View::with_fov(ViewProjection::Pinhole, 180.0, size()).is_err());
        assert!(View::with_fov(ViewProjection::Equirectangular, 360.0, size()).is_ok());
        assert!(View::with_fov(ViewProjection::Stereographic, 360.0, size()).is_err());
        assert!(View::with_fov(ViewProjection::LatLon, f64::NAN, size()).is_err());
    }

    #[test]
    fn latlon_rows_are_planes_through_the_x_axis() {
        let view = View::with_fov(ViewProjection::LatLon, 170.0, size()).unwrap();
        // Two points in one plane through the x axis, moved along x (a baseline): one row.
        let plane_angle = 0.4_f64;
        let point = |x: f64, d: f64| Vector3::new(x, d * plane_angle.sin(), d * plane_angle.cos());
        let p = point(0.3, 2.0);
        let rows: Vec<f64> = [0.0, -0.12, 5.0]
            .iter()
            .map(|shift| {
                view.project(&(p + Vector3::new(*shift, 0.0, 0.0)))
                    .unwrap()
                    .y
            })
            .collect();
        assert!(rows.iter().all(|r| (r - rows[0]).abs() < 1e-9), "{rows:?}");
    }

    fn fisheye_190() -> Camera {
        // A Kannala-Brandt lens that sees 95 degrees off the axis at the image's left and
        // right edges: r = f theta with f = 640 / (95 degrees).
        let f = 640.0 / 95f64.to_radians();
        Camera::new(
            collinear_camera::LensModel::from_name("kannala-brandt").unwrap(),
            vec![f, f, 639.5, 479.5, 0.0, 0.0, 0.0, 0.0],
            ImageSize {
                width: 1280,
                height: 960,
            },
        )
        .unwrap()
    }

    #[test]
    fn the_field_of_view_of_a_fisheye_is_measured_past_180_degrees() {
        let fov = horizontal_fov_deg(&fisheye_190()).unwrap();
        // The edges are 640 px (x -0.5 and 1279.5) from the centre 639.5: 95 degrees each.
        assert!((fov - 190.0).abs() < 1e-6, "{fov}");
    }

    #[test]
    fn a_view_map_samples_the_lens_where_its_rays_land() {
        let camera = fisheye_190();
        for projection in [ViewProjection::Equirectangular, ViewProjection::LatLon] {
            let view = View::with_fov(projection, 179.0, size()).unwrap();
            let map = crate::UndistortMap::for_view(&camera, &view, None).unwrap();
            for (col, row) in [(0, 0), (5, 300), (400, 299), (799, 599), (620, 17)] {
                let ray = view.ray(&Vector2::new(f64::from(col), f64::from(row)));
                let expected = ray
                    .and_then(|r| camera.project(&r).ok())
                    .filter(|p| (-0.5..=1279.5).contains(&p.x) && (-0.5..=959.5).contains(&p.y));
                let got = map.get(col, row).filter(|p| p[0].is_finite());
                match (expected, got) {
                    (Some(e), Some(g)) => {
                        assert!((e.x - f64::from(g[0])).abs() < 1e-3, "{projection:?}");
                        assert!((e.y - f64::from(g[1])).abs() < 1e-3, "{projection:?}");
                    }
                    (None, None) => {}
                    (e, g) => panic!("{projection:?} ({col}, {row}): {e:?} against {g:?}"),
                }
            }
            // The view's left column looks 89.4 degrees off the axis, where a pinhole view has
            // no pixel: the lens images it f theta left of its centre (row 299 is half a pixel
            // off the axis: 1e-3 px).
            let theta = (0.0 - view.cx) / view.fx;
            let edge = map.get(0, 299).unwrap();
            let expected = 639.5 + camera.params[0] * theta;
            assert!(
                (f64::from(edge[0]) - expected).abs() < 0.01 && theta < -1.56,
                "{projection:?}: {edge:?} against {expected}"
            );
        }
    }

    #[test]
    fn latlon_range_inverts_the_two_angles() {
        let baseline = 0.12;
        let p = Vector3::<f64>::new(0.7, -0.4, 1.9);
        let a_left = (p.x / p.norm()).asin();
        let right = p - Vector3::new(baseline, 0.0, 0.0);
        let a_right = (right.x / right.norm()).asin();
        let r = latlon_range(a_left, a_right, baseline).unwrap();
        assert!((r - p.norm()).abs() < 1e-12, "{r} against {}", p.norm());
        assert!(latlon_range(0.3, 0.3, baseline).is_none());
    }
}
