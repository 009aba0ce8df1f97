//! Undistortion and rectification: new camera matrices, pixel maps, and resampling.
//!
//! - [`optimal_new_camera`]: the pinhole camera of OpenCV's `getOptimalNewCameraMatrix` for
//!   any lens model (alpha 0: only valid pixels, 1: every source pixel kept).
//! - [`UndistortMap`]: for every rectified pixel, the distorted pixel it samples (OpenCV's
//!   `initUndistortRectifyMap`).
//! - [`View`]: output views for wide lenses (equirectangular, cylindrical, stereographic,
//!   latlon, pinhole at a chosen field of view), mapped by [`UndistortMap::for_view`].
//! - [`remap`]: bilinear resampling of 8/16-bit grey or colour images through a map.
//! - [`stereo_rectify`]: Bouguet's rectification of a calibrated stereo pair (OpenCV's
//!   `stereoRectify`); [`StereoRectification::maps`] gives both rectification maps
//!   (`initUndistortRectifyMap` with `R1, P1` and `R2, P2`) for [`remap`].
//!
//! Conventions (`docs/conventions.md`): camera frame x right, y down, z forward; pixel (0, 0)
//! is the centre of the top-left pixel (as in OpenCV's maps); a rotation named
//! `rectified_from_distorted` maps camera-frame vectors of the distorted camera into the
//! rectified camera's frame (OpenCV's `R` / `R1` / `R2`).

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
// `!(x > 0.0)` is the deliberate NaN-rejecting form of the range checks.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]

mod error;
mod map;
mod new_camera;
mod remap;
mod stereo;
mod view;

pub use error::{RectifyError, Result};
pub use map::UndistortMap;
pub use new_camera::{optimal_new_camera, optimal_new_camera_with, NewCameraOptions};
pub use remap::remap;
pub use stereo::{stereo_rectify, stereo_rotations, StereoRectification, StereoRotations};
pub use view::{horizontal_fov_deg, latlon_range, View, ViewProjection};
