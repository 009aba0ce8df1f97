//! Target detection: images in, 2D observations of planar calibration targets out.
//!
//! - [`load_gray`] reads PNG/JPEG/TIFF (8/16-bit, grey or colour) as 8-bit grey, with errors that
//!   name the file.
//! - [`detect_chessboard`] finds the inner corners of a chessboard and refines them to sub-pixel
//!   accuracy with a saddle-point fit.
//! - [`detect_circle_grid`] finds the centres of a symmetric grid of dark circles,
//!   [`detect_asymmetric_circle_grid`] those of OpenCV's asymmetric (staggered) layout.
//! - [`detect_aprilgrid`] finds the tags of a Kalibr AprilGrid (tag36h11, whole or partly in
//!   view) and refines their corners with the same saddle fit; point ids `4 * tag + corner`.
//! - [`detect_charuco`] finds OpenCV ChArUco boards from their ArUco markers
//!   ([`detect_aruco_markers`], OpenCV's predefined dictionaries embedded: [`aruco_dictionary`])
//!   and measures the chessboard corners in the image with the saddle fit.
//! - [`detect_dot_field`] finds dot fields (paper 003's stepped 3D field: light dots, square,
//!   triangle and cross markers) with shading correction, multi-scale search and artefact
//!   filters, and assigns the dots their field ids.
//! - [`detect_target`] dispatches on a [`collinear_io::TargetField`]'s geometry; [`detect_files`] runs it
//!   over image files in parallel; [`draw_overlay`] draws a detection for checking by eye.
//! - [`image_observations`] (and the detections' `to_observations`) turn a detection into
//!   [`collinear_io::ImageObservations`].
//!
//! Not here (yet): partial chessboards and coded dot fields.
//!
//! All pixel coordinates follow collinear's convention: (0, 0) is the centre of the top-left
//! pixel, u right, v down (as OpenCV's `cornerSubPix` output and mrcal). Points come in board-id
//! order, `id = row * cols + col`, board x along the columns and y along the rows.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod aprilgrid;
mod aruco;
mod blobs;
mod charuco;
mod chessboard;
mod circles;
mod dots;
mod error;
mod grid;
mod load;
mod observations;
mod raster;
mod saddle;
mod target;

pub use aprilgrid::{
    detect_aprilgrid, AprilGridCorner, AprilGridDetection, AprilGridOptions, AprilGridSpec,
};
pub use aruco::{
    aruco_dictionary, detect_aruco_markers, ArucoDictionary, ArucoMarker, ArucoOptions,
};
pub use charuco::{detect_charuco, CharucoCorner, CharucoDetection, CharucoOptions, CharucoSpec};
pub use chessboard::{detect_chessboard, ChessboardDetection, ChessboardOptions};
pub use circles::{
    detect_asymmetric_circle_grid, detect_circle_grid, CircleGridDetection, CircleGridOptions,
};
pub use dots::{detect_dot_field, CentreMethod, DotFieldDetection, DotFieldOptions};
pub use error::{DetectError, Result};
pub use load::{load_gray, MAX_IMAGE_PIXELS};
pub use observations::image_observations;
pub use target::{
    detect_files, detect_target, draw_overlay, overlay_path, FileDetection, TargetDetection,
};
