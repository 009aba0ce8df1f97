//! The new (rectified, distortion-free) camera of `getOptimalNewCameraMatrix`.
//!
//! The distorted image's pixel-centre rectangle [0, W-1] x [0, H-1] is unprojected to
//! normalised coordinates (x/z, y/z) of the optionally rotated camera frame. Its *outer*
//! rectangle (bounding box of the whole undistorted region) and *inner* rectangle (bounded by
//! the innermost point of each image edge; it lies inside the undistorted region whenever each
//! undistorted edge is a graph over its axis, i.e. for radial/tangential distortion and
//! rotations well below 45 degrees, the same assumption OpenCV makes) give two pinhole cameras: the inner one maps the inner rectangle
//! onto the new image's pixel-centre rectangle (alpha = 0, every new pixel sees the source),
//! the outer one the outer rectangle (alpha = 1, every source pixel is kept). alpha
//! interpolates the focal lengths and principal points linearly, as OpenCV does.
//!
//! The lens map is a homeomorphism of the image, so the extremes of the undistorted region lie
//! on the image of the border: sampling the four edges is enough. OpenCV samples 9 points per
//! edge; the default here samples every pixel so that alpha = 0 gives no invalid pixel even
//! when the undistorted edge bulges between OpenCV's samples.

use collinear_camera::{Camera, ImageSize, LensModel, Projector};
use nalgebra::{Matrix3, Vector2};

use crate::error::{RectifyError, Result};

/// How [`optimal_new_camera_with`] samples the image border.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NewCameraOptions {
    /// Rotation `rectified_from_distorted` applied to the rays before they are bounded (the
    /// `R` of OpenCV's `initUndistortRectifyMap`); `None` is the identity.
    pub rectified_from_distorted: Option<Matrix3<f64>>,
    /// Samples per image edge, corners included (at least 2). `None` samples every pixel of
    /// each edge; `Some(9)` reproduces OpenCV's `getOptimalNewCameraMatrix` exactly.
    pub samples_per_edge: Option<usize>,
}

/// An axis-aligned rectangle in normalised image coordinates (x/z, y/z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

/// Inner and outer rectangles of the undistorted image region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct UndistortedBounds {
    pub inner: Rect,
    pub outer: Rect,
}

/// The pinhole camera of OpenCV's `getOptimalNewCameraMatrix(K, dist, size, alpha, new_size)`
/// for any lens model: `LensModel::Pinhole { skew: false }` with `fx fy cx cy` in pixels of an
/// image of `new_size` ((0, 0) = centre of the top-left pixel).
///
/// `alpha` in [0, 1]: 0 keeps only valid pixels (no black border), 1 keeps every source pixel,
/// values between interpolate. Samples every pixel of the border (see
/// [`optimal_new_camera_with`]).
///
/// Errors: `NotInvertible` naming the first border pixel the lens model cannot unproject (or
/// whose ray is at 90 degrees or more from the axis, which no pinhole can image);
/// `InvalidArgument` for alpha outside [0, 1] or a zero `new_size`; `InvalidCamera`.
pub fn optimal_new_camera(camera: &Camera, alpha: f64, new_size: ImageSize) -> Result<Camera> {
    optimal_new_camera_with(camera, alpha, new_size, &NewCameraOptions::default())
}

/// [`optimal_new_camera`] with a rotation of the rays and a chosen border sampling.
pub fn optimal_new_camera_with(
    camera: &Camera,
    alpha: f64,
    new_size: ImageSize,
    options: &NewCameraOptions,
) -> Result<Camera> {
    check_alpha(alpha)?;
    let bounds = undistorted_bounds(
        camera,
        options.rectified_from_distorted.as_ref(),
        options.samples_per_edge,
    )?;
    let (f_inner, c_inner) = fit_rect(&bounds.inner, new_size)?;
    let (f_outer, c_outer) = fit_rect(&bounds.outer, new_size)?;
    let f = f_inner * (1.0 - alpha) + f_outer * alpha;
    let c = c_inner * (1.0 - alpha) + c_outer * alpha;
    pinhole(f, c, new_size)
}

pub(crate) fn check_alpha(alpha: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&alpha) {
        return Err(RectifyError::InvalidArgument {
            name: "alpha",
            value: alpha.to_string(),
            reason: "must be in [0, 1] (0: only valid pixels, 1: all source pixels)".into(),
        });
    }
    Ok(())
}

/// A zero-skew pinhole camera with focal lengths `f` and principal point `c` (pixels).
pub(crate) fn pinhole(f: Vector2<f64>, c: Vector2<f64>, size: ImageSize) -> Result<Camera> {
    Camera::new(
        LensModel::Pinhole { skew: false },
        vec![f.x, f.y, c.x, c.y],
        size,
    )
    .map_err(|source| RectifyError::InvalidCamera {
        which: "new pinhole",
        source,
    })
}

/// Focal lengths and principal point that map `rect` onto the pixel-centre rectangle
/// [0, W-1] x [0, H-1] of `size`.
pub(crate) fn fit_rect(rect: &Rect, size: ImageSize) -> Result<(Vector2<f64>, Vector2<f64>)> {
    check_size(size)?;
    let (w, h) = (rect.x1 - rect.x0, rect.y1 - rect.y0);
    if !(w > 0.0 && h > 0.0) {
        return Err(RectifyError::Degenerate {
            what: format!(
                "the undistorted rectangle x in [{:.6}, {:.6}], y in [{:.6}, {:.6}] (normalised \
                 coordinates) is empty: the distortion folds the image onto itself",
                rect.x0, rect.x1, rect.y0, rect.y1
            ),
        });
    }
    let f = Vector2::new(
        (f64::from(size.width) - 1.0).max(1.0) / w,
        (f64::from(size.height) - 1.0).max(1.0) / h,
    );
    Ok((f, Vector2::new(-f.x * rect.x0, -f.y * rect.y0)))
}

pub(crate) fn check_size(size: ImageSize) -> Result<()> {
    if size.width == 0 || size.height == 0 {
        return Err(RectifyError::InvalidArgument {
            name: "new_size",
            value: format!("{} x {}", size.width, size.height),
            reason: "both dimensions must be at least 1 pixel".into(),
        });
    }
    Ok(())
}

/// Normalised coordinates of pixel `px` in the frame rotated by `rotation`.
pub(crate) fn rotated_normalized(
    camera: &Projector<'_>,
    rotation: Option<&Matrix3<f64>>,
    px: &Vector2<f64>,
) -> Result<Vector2<f64>> {
    let not_invertible = |source| RectifyError::NotInvertible {
        u: px.x,
        v: px.y,
        model: camera.camera().model.name(),
        source,
    };
    let ray = camera.unproject(px).map_err(not_invertible)?;
    let ray = rotation.map_or(ray, |r| r * ray);
    if !(ray.z > 0.0) {
        return Err(not_invertible(
            collinear_camera::CameraError::OutsideValidRegion {
                what: format!(
                    "its ray (rotated: {}) is {:.2} degrees from the new optical axis; a \
                     pinhole images only rays below 90 degrees",
                    rotation.is_some(),
                    ray.z.clamp(-1.0, 1.0).acos().to_degrees()
                ),
            },
        ));
    }
    Ok(Vector2::new(ray.x / ray.z, ray.y / ray.z))
}

/// Inner and outer rectangles of the undistorted border of `camera`'s image.
pub(crate) fn undistorted_bounds(
    camera: &Camera,
    rotation: Option<&Matrix3<f64>>,
    samples_per_edge: Option<usize>,
) -> Result<UndistortedBounds> {
    camera
        .validate()
        .map_err(|source| RectifyError::InvalidCamera {
            which: "distorted",
            source,
        })?;
    // Validated and unpacked once (per-pixel `Camera::unproject` repeats both, most of the
    // cost of the bounds); the same rays bit for bit.
    let projector = camera
        .projector()
        .map_err(|source| RectifyError::InvalidCamera {
            which: "distorted",
            source,
        })?;
    let (w, h) = (
        f64::from(camera.image_size.width) - 1.0,
        f64::from(camera.image_size.height) - 1.0,
    );
    // Every pixel of the edge by default: the edge length in pixels plus the far corner.
    let n = |len: f64| samples_per_edge.unwrap_or(len as usize + 1);
    let (nu, nv) = (n(w), n(h));
    if nu < 2 || nv < 2 {
        return Err(RectifyError::InvalidArgument {
            name: "samples_per_edge",
            value: format!("{samples_per_edge:?}"),
            reason: "at least 2 samples (the corners) per edge".into(),
        });
    }
    let at = |i: usize, n: usize, len: f64| i as f64 * len / (n - 1) as f64;
    let mut inner = Rect {
        x0: f64::NEG_INFINITY,
        y0: f64::NEG_INFINITY,
        x1: f64::INFINITY,
        y1: f64::INFINITY,
    };
    let mut outer = Rect {
        x0: f64::INFINITY,
        y0: f64::INFINITY,
        x1: f64::NEG_INFINITY,
        y1: f64::NEG_INFINITY,
    };
    let mut grow = |p: Vector2<f64>| {
        outer.x0 = outer.x0.min(p.x);
        outer.x1 = outer.x1.max(p.x);
        outer.y0 = outer.y0.min(p.y);
        outer.y1 = outer.y1.max(p.y);
    };
    for i in 0..nu {
        let u = at(i, nu, w);
        let top = rotated_normalized(&projector, rotation, &Vector2::new(u, 0.0))?;
        let bottom = rotated_normalized(&projector, rotation, &Vector2::new(u, h))?;
        inner.y0 = inner.y0.max(top.y);
        inner.y1 = inner.y1.min(bottom.y);
        grow(top);
        grow(bottom);
    }
    for i in 0..nv {
        let v = at(i, nv, h);
        let left = rotated_normalized(&projector, rotation, &Vector2::new(0.0, v))?;
        let right = rotated_normalized(&projector, rotation, &Vector2::new(w, v))?;
        inner.x0 = inner.x0.max(left.x);
        inner.x1 = inner.x1.min(right.x);
        grow(left);
        grow(right);
    }
    Ok(UndistortedBounds { inner, outer })
}
