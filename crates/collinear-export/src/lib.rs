//! Exports of a calibration to other tools' formats, and readers for the ones `collinear compare`
//! accepts.
//!
//! | format | writer | reader |
//! | --- | --- | --- |
//! | OpenCV YAML (`cv::FileStorage`, as OpenCV's calibration sample saves it; cv::fisheye for KB4, cv::omnidir for Mei) | [`opencv_yaml`] | [`parse_opencv_yaml`] |
//! | COLMAP `cameras.txt` line | [`colmap_cameras_txt`], [`colmap_camera_line`] | [`parse_colmap_camera_line`] |
//! | mrcal `.cameramodel` (pinhole, OpenCV 4..12, splined stereographic) | [`mrcal_cameramodel`] | [`parse_mrcal_cameramodel`] |
//! | OpenCV image points (FileStorage YAML or XML: the calibration sample's `image_points`, OpenCV's test corner files and lists, one matrix per image) | [`opencv_points_yaml`] | [`read_opencv_points`], [`parse_opencv_points`] |
//! | Kalibr camchain YAML | [`kalibr_camchain`], [`kalibr_rig_camchain`] (rigs) | - |
//! | Basalt `calibration.json` | [`basalt_calibration`] | [`parse_basalt_calibration`] |
//! | OpenCV stereo YAML (stereo_calib.cpp's M1 D1 M2 D2 R T E F R1 R2 P1 P2 Q) | [`opencv_stereo_yaml`] | [`parse_opencv_yaml`] (the left camera) |
//! | rig summary | [`rig_summary`] | - |
//! | photogrammetric summary (mm, with sigmas) | [`photogrammetric_summary`] | - |
//!
//! Every writer is exact or refuses: a camera another tool cannot represent (a Brown shear B2,
//! radial terms beyond k3 for OpenCV's numerator, a Kannala-Brandt camera in mrcal, ...) is an
//! [`ExportError::NotRepresentable`] that names the parameter, never a silently changed camera.
//! [`ExportFormat`] says which lens models each format holds and which to fit when it holds
//! none of a camera's (the fitting itself is the caller's).
//! Numbers are written with the shortest decimal form that reads back to the same `f64`, so a
//! written camera reads back bit for bit (COLMAP's half-pixel shift aside).
//!
//! Pixel conventions: collinear, OpenCV, mrcal, Kalibr and Basalt put (0, 0) at the centre of the
//! top-left pixel; COLMAP puts it at that pixel's top-left corner, so its principal point is
//! collinear's + 0.5 px in both coordinates.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod basalt;
mod colmap;
mod error;
mod format;
mod kalibr;
mod mrcal;
mod numbers;
mod opencv_form;
mod opencv_points;
mod opencv_yaml;
mod rig;
mod summary;
mod xml_subset;
mod yaml_subset;

pub use basalt::{basalt_calibration, parse_basalt_calibration};
pub use colmap::{colmap_camera_line, colmap_cameras_txt, parse_colmap_camera_line};
pub use error::{ExportError, Result};

/// How deeply the readers let values nest (lists in lists, mappings in mappings, XML elements
/// in elements) before they refuse the file with [`ExportError::TooDeep`]. The files they read
/// nest a few levels; the limit keeps hostile input from exhausting the stack.
pub const MAX_NESTING_DEPTH: usize = 64;
pub use format::ExportFormat;
pub use kalibr::kalibr_camchain;
pub use mrcal::{mrcal_cameramodel, parse_mrcal_cameramodel};
pub use opencv_form::{from_opencv_form, opencv_form, OpenCvForm};
pub use opencv_points::{
    opencv_points_yaml, parse_opencv_points, read_opencv_points, OpenCvPoints,
};
pub use opencv_yaml::{opencv_yaml, parse_opencv_yaml, OpenCvYaml};
pub use rig::{kalibr_rig_camchain, opencv_stereo_yaml, rig_summary, StereoMatrices};
pub use summary::photogrammetric_summary;

use collinear_camera::Camera;
use collinear_io::CalibrationResult;

/// The camera of a result file, with the error an export reports when the record is broken.
pub fn result_camera(result: &CalibrationResult) -> Result<Camera> {
    result.camera.to_camera().map_err(ExportError::Record)
}

/// Reads a camera from any file `compare` accepts, by its content: a collinear result JSON
/// (`"format": "collinear-calibration"`), an mrcal `.cameramodel` (a Python dict with
/// `'lensmodel'`), a Basalt `calibration.json` (its camera 0), or OpenCV YAML (`%YAML` header or `camera_matrix`). `image_size` fills in
/// the size when the file has none (OpenCV's plain `camera_matrix`/`dist_coeffs` files).
pub fn read_camera_file(
    path: &std::path::Path,
    image_size: Option<collinear_camera::ImageSize>,
) -> Result<Camera> {
    let text = std::fs::read_to_string(path).map_err(|error| ExportError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    let with_path = |e: ExportError| e.in_file(path);
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') && text.contains("\"collinear-calibration\"") {
        let result: CalibrationResult = collinear_io::from_json_str(&text, path)
            .map_err(|e| ExportError::Collinear(e.to_string()))?;
        return result_camera(&result).map_err(with_path);
    }
    if trimmed.starts_with('{') && text.contains("\"camera_type\"") {
        let cameras = parse_basalt_calibration(&text).map_err(with_path)?;
        return cameras.into_iter().next().ok_or_else(|| {
            ExportError::Parse {
                format: "Basalt calibration.json",
                line: 0,
                message: "the file has no camera".into(),
            }
            .in_file(path)
        });
    }
    if text.contains("lensmodel") {
        return parse_mrcal_cameramodel(&text).map_err(with_path);
    }
    if trimmed.starts_with("<?xml") || trimmed.starts_with("<opencv_storage") {
        return Err(ExportError::Parse {
            format: "OpenCV XML",
            line: 1,
            message: "collinear reads OpenCV camera files as YAML only: save this one with \
                      cv::FileStorage under a .yml name"
                .into(),
        }
        .in_file(path));
    }
    parse_opencv_yaml(&text)
        .and_then(|yaml| yaml.camera(image_size))
        .map_err(with_path)
}
