//! Bouguet's rectification of a calibrated stereo pair (the rotations of OpenCV's
//! `stereoRectify`).
//!
//! The relative rotation is split in two halves so that both cameras turn by the same amount,
//! then both are turned together about the axis that brings the baseline onto the image x axis
//! (or y, for a vertical rig, whichever baseline component is larger). The rectified cameras
//! share one square-pixel focal length and the principal-point coordinate across the baseline,
//! so corresponding points have the same row (horizontal rig) or column (vertical rig).
//!
//! The new cameras follow the alpha rule of [`crate::optimal_new_camera`] applied to both
//! cameras at once: alpha = 0 is the largest focal length for which every rectified pixel of
//! both images sees its source, alpha = 1 the smallest for which every source pixel of both
//! is kept, interpolated linearly, each region centred in the new image. OpenCV scales its
//! cameras differently (it centres on the projected image corners and then scales), so the
//! focal lengths and principal points differ from `stereoRectify`'s while the rotations agree.

use collinear_camera::{Camera, ImageSize};
use collinear_geom::rotation::angle_axis_to_matrix;
use collinear_geom::Rigid3;
use nalgebra::{Matrix3, Matrix4, Vector2, Vector3};

use crate::error::{RectifyError, Result};
use crate::map::check_rotation;
use crate::new_camera::{check_alpha, pinhole, undistorted_bounds, Rect, UndistortedBounds};
use crate::view::{View, ViewProjection};
use crate::UndistortMap;

/// The result of [`stereo_rectify`].
///
/// Frames: `left`/`right` are the calibrated camera frames, `left_rect`/`right_rect` the
/// rectified ones (parallel axes, baseline along x or y). Pixels: (0, 0) = centre of the
/// top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoRectification {
    /// Rotation `left_rect_from_left` (OpenCV's `R1`), for [`crate::UndistortMap::new`].
    pub left_rect_from_left: Matrix3<f64>,
    /// Rotation `right_rect_from_right` (OpenCV's `R2`).
    pub right_rect_from_right: Matrix3<f64>,
    /// Rectified left camera: square-pixel pinhole, left's image size.
    pub left_camera: Camera,
    /// Rectified right camera: same focal length, and the same principal-point coordinate
    /// across the baseline (cy for a horizontal rig).
    pub right_camera: Camera,
    /// `right_rect_from_left_rect`: identity rotation, translation along x (horizontal rig) or
    /// y (vertical rig), in the units of the input translation (negative x for a right camera
    /// to the right of the left one).
    pub right_rect_from_left_rect: Rigid3,
    /// The 4 x 4 disparity-to-depth matrix Q (OpenCV's convention): for a left-rectified pixel
    /// (u, v) with disparity d = u_left - u_right (v_left - v_right for a vertical rig),
    /// Q (u, v, d, 1)^T = (X, Y, Z, W) and (X, Y, Z) / W is the point in `left_rect`.
    pub disparity_to_depth: Matrix4<f64>,
    /// Whether the baseline is vertical (y) rather than horizontal (x).
    pub vertical: bool,
}

impl StereoRectification {
    /// The two undistortion-rectification maps (OpenCV's `initUndistortRectifyMap` with
    /// `R1, P1` and `R2, P2`): for every pixel of the rectified left (right) image, the pixel
    /// of the original `left` (`right`) image it samples. Pass the cameras given to
    /// [`stereo_rectify`]; resample each image with [`crate::remap`]. Errors as
    /// [`UndistortMap::new`].
    pub fn maps(&self, left: &Camera, right: &Camera) -> Result<(UndistortMap, UndistortMap)> {
        Ok((
            UndistortMap::new(left, &self.left_camera, Some(&self.left_rect_from_left))?,
            UndistortMap::new(right, &self.right_camera, Some(&self.right_rect_from_right))?,
        ))
    }
}

/// The rotations of a rectification without its cameras ([`stereo_rotations`]): enough for
/// rectified views that a pinhole cannot hold ([`StereoRotations::view_maps`]).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoRotations {
    /// Rotation `left_rect_from_left` (OpenCV's `R1`).
    pub left_rect_from_left: Matrix3<f64>,
    /// Rotation `right_rect_from_right` (OpenCV's `R2`).
    pub right_rect_from_right: Matrix3<f64>,
    /// The translation of `right_rect_from_left_rect` (whose rotation is the identity): along
    /// x, or y for a vertical rig, in the units of the input translation.
    pub baseline: Vector3<f64>,
    /// Whether the baseline is vertical (y) rather than horizontal (x).
    pub vertical: bool,
}

impl StereoRotations {
    /// The two maps through one output `view` instead of the pinhole cameras, with the same
    /// rotations: a [`crate::ViewProjection::LatLon`] view gives rectified images of a fisheye
    /// pair beyond the 180 degrees a pinhole can hold, with every epipolar plane on one row of
    /// both (column differences are angular disparities, [`crate::latlon_range`]).
    ///
    /// Errors: `InvalidArgument` for a latlon view of a vertical rig (its rows are planes
    /// through the x axis, and the baseline is on y); otherwise as [`UndistortMap::new`].
    pub fn view_maps(
        &self,
        left: &Camera,
        right: &Camera,
        view: &View,
    ) -> Result<(UndistortMap, UndistortMap)> {
        if self.vertical && view.projection == ViewProjection::LatLon {
            return Err(RectifyError::InvalidArgument {
                name: "view",
                value: view.projection.name().into(),
                reason: "latlon rows are planes through the x axis; a vertical rig's baseline is on y (use a pinhole view)".into(),
            });
        }
        Ok((
            UndistortMap::for_view(left, view, Some(&self.left_rect_from_left))?,
            UndistortMap::for_view(right, view, Some(&self.right_rect_from_right))?,
        ))
    }
}

/// Bouguet's rotations of the pair (module header) for `right_from_left` as in
/// [`stereo_rectify`]. Errors: `InvalidArgument` for a rotation that is not one, `Degenerate`
/// for a zero baseline.
pub fn stereo_rotations(right_from_left: &Rigid3) -> Result<StereoRotations> {
    let rotation = check_rotation(&right_from_left.rotation)?;
    let t = right_from_left.translation;
    if !(t.norm() > 0.0) {
        return Err(RectifyError::Degenerate {
            what: format!(
                "the stereo baseline {t:?} has zero length (or is not finite): the two \
                 cameras must be at different positions"
            ),
        });
    }
    // Half of the relative rotation, applied with opposite signs to the two cameras.
    let half_back =
        angle_axis_to_matrix(&(-0.5 * collinear_geom::rotation::matrix_to_angle_axis(&rotation)));
    let t_half = half_back * t;
    let vertical = t_half.y.abs() > t_half.x.abs();
    let mut target = Vector3::zeros();
    target[usize::from(vertical)] = t_half[usize::from(vertical)].signum();
    let align = align_rotation(&t_half, &target);
    let right_rect_from_right = align * half_back;
    Ok(StereoRotations {
        left_rect_from_left: align * half_back.transpose(),
        right_rect_from_right,
        baseline: right_rect_from_right * t,
        vertical,
    })
}

/// Rectifies the stereo pair `left`, `right` with `right_from_left`
/// (`p_in_right = R p_in_left + t`, the R, T of OpenCV's `stereoCalibrate`); `alpha` in [0, 1] as in
/// [`crate::optimal_new_camera`]. Both rectified images have the left image's size.
///
/// Errors: `InvalidArgument` for alpha outside [0, 1] or a rotation that is not one;
/// `Degenerate` for a zero baseline; `NotInvertible` when a border pixel cannot be unprojected
/// or looks 90 degrees or more away from the rectified axis; `InvalidCamera`.
pub fn stereo_rectify(
    left: &Camera,
    right: &Camera,
    right_from_left: &Rigid3,
    alpha: f64,
) -> Result<StereoRectification> {
    check_alpha(alpha)?;
    let StereoRotations {
        left_rect_from_left,
        right_rect_from_right,
        baseline,
        vertical,
    } = stereo_rotations(right_from_left)?;
    let axis = usize::from(vertical);

    let size = left.image_size;
    let bounds = [
        undistorted_bounds(left, Some(&left_rect_from_left), None)?,
        undistorted_bounds(right, Some(&right_rect_from_right), None)?,
    ];
    let (f, centres) = shared_cameras(&bounds, axis, size, alpha)?;
    let left_camera = pinhole(Vector2::new(f, f), centres[0], size)?;
    let right_camera = pinhole(Vector2::new(f, f), centres[1], size)?;
    let mut q = Matrix4::zeros();
    q[(0, 0)] = 1.0;
    q[(1, 1)] = 1.0;
    q[(0, 3)] = -centres[0].x;
    q[(1, 3)] = -centres[0].y;
    q[(2, 3)] = f;
    q[(3, 2)] = -1.0 / baseline[axis];
    q[(3, 3)] = (centres[0][axis] - centres[1][axis]) / baseline[axis];
    Ok(StereoRectification {
        left_rect_from_left,
        right_rect_from_right,
        left_camera,
        right_camera,
        right_rect_from_left_rect: Rigid3::new(Matrix3::identity(), baseline),
        disparity_to_depth: q,
        vertical,
    })
}

/// The smallest rotation taking direction `from` onto direction `to` (both non-zero).
fn align_rotation(from: &Vector3<f64>, to: &Vector3<f64>) -> Matrix3<f64> {
    let axis = from.cross(to);
    let sin = axis.norm();
    if !(sin > 0.0) {
        return Matrix3::identity();
    }
    let cos = from.dot(to) / from.norm();
    angle_axis_to_matrix(&(axis * (sin / from.norm()).atan2(cos) / sin))
}

/// The shared focal length and the two principal points. `axis` is the baseline axis (0 = x):
/// along it each camera is centred on its own region; across it both share one interval
/// (intersection of the inner regions, union of the outer ones), so rows stay aligned.
fn shared_cameras(
    bounds: &[UndistortedBounds; 2],
    axis: usize,
    size: ImageSize,
    alpha: f64,
) -> Result<(f64, [Vector2<f64>; 2])> {
    let span = |r: &Rect, a: usize| if a == 0 { (r.x0, r.x1) } else { (r.y0, r.y1) };
    let across = 1 - axis;
    let pixels = [f64::from(size.width) - 1.0, f64::from(size.height) - 1.0];
    let (i0, i1) = (
        span(&bounds[0].inner, across),
        span(&bounds[1].inner, across),
    );
    let (o0, o1) = (
        span(&bounds[0].outer, across),
        span(&bounds[1].outer, across),
    );
    let inner_across = (i0.0.max(i1.0), i0.1.min(i1.1));
    let outer_across = (o0.0.min(o1.0), o0.1.max(o1.1));
    let inner_along = [span(&bounds[0].inner, axis), span(&bounds[1].inner, axis)];
    let outer_along = [span(&bounds[0].outer, axis), span(&bounds[1].outer, axis)];
    let focal = |s: (f64, f64), a: usize| -> Result<f64> {
        let len = s.1 - s.0;
        if !(len > 0.0) {
            return Err(RectifyError::Degenerate {
                what: format!(
                    "the rectified images do not overlap across the baseline (interval \
                     [{:.6}, {:.6}] in normalised coordinates): the cameras look in too \
                     different directions to be rectified",
                    s.0, s.1
                ),
            });
        }
        Ok(pixels[a].max(1.0) / len)
    };
    let f_inner = focal(inner_across, across)?
        .max(focal(inner_along[0], axis)?)
        .max(focal(inner_along[1], axis)?);
    let f_outer = focal(outer_across, across)?
        .min(focal(outer_along[0], axis)?)
        .min(focal(outer_along[1], axis)?);
    let f = f_inner * (1.0 - alpha) + f_outer * alpha;
    let mid = |s: (f64, f64)| 0.5 * (s.0 + s.1);
    let lerp = |a: f64, b: f64| a * (1.0 - alpha) + b * alpha;
    let centre = |k: usize| {
        let mut c = Vector2::zeros();
        c[axis] = 0.5 * pixels[axis] - f * lerp(mid(inner_along[k]), mid(outer_along[k]));
        c[across] = 0.5 * pixels[across] - f * lerp(mid(inner_across), mid(outer_across));
        c
    };
    Ok((f, [centre(0), centre(1)]))
}
