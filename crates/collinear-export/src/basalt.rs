//! Basalt's `calibration.json` (the cereal JSON of `basalt::Calibration`): `"value0"` holding
//! `T_imu_cam` (one pose per camera, `px py pz qx qy qz qw`), `intrinsics` (one
//! `{"camera_type", "intrinsics": {...}}` per camera), `resolution` (`[[w, h]]`), and the IMU
//! fields cereal expects (`calib_accel_bias`, `calib_gyro_bias`, `imu_update_rate`, the noise
//! standard deviations, `cam_time_offset_ns`, `vignette`).
//!
//! Camera types written: `pinhole` (`fx fy cx cy`), `kb4` (`fx fy cx cy k1 k2 k3 k4`, cv::fisheye's
//! model), `ds` (`fx fy cx cy xi alpha`, Usenko's Double Sphere), `eucm` (`fx fy cx cy alpha
//! beta`). Basalt's pixel origin is collinear's (the centre of the top-left pixel).
//!
//! A collinear result has no IMU: `T_imu_cam` is the identity, the biases are zero, and the
//! IMU rate and noise values are placeholders (those of Basalt's EuRoC example) to replace with
//! the IMU's own before visual-inertial use.
//!
//! The reader refuses JSON nested more than [`crate::MAX_NESTING_DEPTH`] levels deep.

use collinear_camera::convert::{kannala_brandt_to, mei_to_eucm};
use collinear_camera::{Camera, ImageSize, LensModel};
use serde_json::{json, Value};

use crate::error::check_depth;
use crate::opencv_form::opencv_form;
use crate::{ExportError, Result};

fn not_representable(camera: &Camera, reason: String) -> ExportError {
    ExportError::NotRepresentable {
        format: "Basalt",
        model: camera.model.name(),
        reason,
    }
}

/// Basalt's camera type and its named intrinsics for `camera`, converted exactly: a camera of
/// OpenCV's family with zero distortion is `pinhole`, a Kannala-Brandt camera whose terms
/// beyond k4 are zero is `kb4`, Double Sphere `ds`, EUCM `eucm`, and a Mei camera without
/// distortion and with xi >= 0 is the `eucm` camera with beta = 1. Errors say what Basalt
/// cannot hold (distortion of a perspective model, Mei's radtan terms, ...).
pub(crate) fn basalt_model(camera: &Camera) -> Result<(&'static str, Vec<(&'static str, f64)>)> {
    camera.validate()?;
    let named = |names: &[&'static str], values: &[f64]| -> Vec<(&'static str, f64)> {
        names.iter().copied().zip(values.iter().copied()).collect()
    };
    match camera.model {
        LensModel::KannalaBrandt { .. } => {
            let kb4 = kannala_brandt_to(camera, LensModel::KB4).map_err(|e| {
                not_representable(camera, format!("Basalt's kb4 has k1..k4 only: {e}"))
            })?;
            Ok((
                "kb4",
                named(
                    &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"],
                    &kb4.params,
                ),
            ))
        }
        LensModel::DoubleSphere => Ok((
            "ds",
            named(&["fx", "fy", "cx", "cy", "xi", "alpha"], &camera.params),
        )),
        LensModel::Eucm => Ok((
            "eucm",
            named(&["fx", "fy", "cx", "cy", "alpha", "beta"], &camera.params),
        )),
        LensModel::Mei => {
            let eucm = mei_to_eucm(camera).map_err(|e| {
                not_representable(
                    camera,
                    format!("Basalt has no unified model with radial-tangential distortion: {e}"),
                )
            })?;
            Ok((
                "eucm",
                named(&["fx", "fy", "cx", "cy", "alpha", "beta"], &eucm.params),
            ))
        }
        _ => {
            let form = opencv_form(camera).map_err(|e| match e {
                ExportError::NotRepresentable { reason, .. } => not_representable(camera, reason),
                other => other,
            })?;
            const NAMES: [&str; 14] = [
                "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x",
                "tau_y",
            ];
            if let Some((i, v)) = form.distortion.iter().enumerate().find(|(_, v)| **v != 0.0) {
                return Err(not_representable(
                    camera,
                    format!(
                        "OpenCV's {} = {v}: Basalt's pinhole has no distortion (its distorted models are kb4, ds and eucm)",
                        NAMES.get(i).copied().unwrap_or("?")
                    ),
                ));
            }
            Ok((
                "pinhole",
                named(&["fx", "fy", "cx", "cy"], &form.fx_fy_cx_cy),
            ))
        }
    }
}

/// The `calibration.json` of `camera` as Basalt's camera 0 (see the module notes for the IMU
/// fields).
pub fn basalt_calibration(camera: &Camera) -> Result<String> {
    let (camera_type, intrinsics) = basalt_model(camera)?;
    if let Some((name, v)) = intrinsics.iter().find(|(_, v)| !v.is_finite()) {
        return Err(not_representable(
            camera,
            format!("{name} = {v} is not a finite number, which JSON cannot hold"),
        ));
    }
    let mut values = serde_json::Map::new();
    for (name, v) in intrinsics {
        values.insert(name.to_string(), json!(v));
    }
    let calibration = json!({
        "value0": {
            "T_imu_cam": [
                {"px": 0.0, "py": 0.0, "pz": 0.0, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0}
            ],
            "intrinsics": [
                {"camera_type": camera_type, "intrinsics": Value::Object(values)}
            ],
            "resolution": [[camera.image_size.width, camera.image_size.height]],
            "calib_accel_bias": vec![0.0; 9],
            "calib_gyro_bias": vec![0.0; 12],
            "imu_update_rate": 200.0,
            "accel_noise_std": [0.016, 0.016, 0.016],
            "gyro_noise_std": [0.000282, 0.000282, 0.000282],
            "accel_bias_std": [0.001, 0.001, 0.001],
            "gyro_bias_std": [0.0001, 0.0001, 0.0001],
            "cam_time_offset_ns": 0,
            "vignette": []
        }
    });
    let mut text = serde_json::to_string_pretty(&calibration)
        .map_err(|e| not_representable(camera, format!("the JSON could not be made: {e}")))?;
    text.push('\n');
    Ok(text)
}

const FORMAT: &str = "Basalt calibration.json";

fn basalt_error(message: String) -> ExportError {
    ExportError::Parse {
        format: FORMAT,
        line: 0,
        message,
    }
}

/// Refuses JSON text whose arrays and objects nest deeper than [`crate::MAX_NESTING_DEPTH`],
/// naming the line, before it is parsed.
fn check_nesting(text: &str) -> Result<()> {
    let (mut depth, mut line) = (0, 1);
    let (mut in_string, mut escaped) = (false, false);
    for c in text.chars() {
        match c {
            _ if escaped => escaped = false,
            '\\' if in_string => escaped = true,
            '"' => in_string = !in_string,
            '[' | '{' if !in_string => {
                depth += 1;
                check_depth(FORMAT, line, depth)?;
            }
            ']' | '}' if !in_string => depth = usize::saturating_sub(depth, 1),
            '\n' => line += 1,
            _ => {}
        }
    }
    Ok(())
}

/// Reads the cameras of a Basalt `calibration.json`: `pinhole` -> pinhole, `kb4` ->
/// kannala-brandt, `ds` -> double-sphere, `eucm` -> eucm, `ucm` -> eucm with beta = 1. Other
/// camera types (`fov`, `bal`, ...) are an error that names them; the poses are not returned.
pub fn parse_basalt_calibration(text: &str) -> Result<Vec<Camera>> {
    check_nesting(text)?;
    let doc: Value =
        serde_json::from_str(text).map_err(|e| basalt_error(format!("not JSON: {e}")))?;
    let root = doc.get("value0").unwrap_or(&doc);
    let list = |key: &str| -> Result<&Vec<Value>> {
        root.get(key)
            .and_then(Value::as_array)
            .ok_or_else(|| basalt_error(format!("no \"{key}\" list in the file")))
    };
    let (intrinsics, resolution) = (list("intrinsics")?, list("resolution")?);
    if intrinsics.len() != resolution.len() {
        return Err(basalt_error(format!(
            "{} intrinsics but {} resolutions",
            intrinsics.len(),
            resolution.len()
        )));
    }
    intrinsics
        .iter()
        .zip(resolution)
        .enumerate()
        .map(|(i, (camera, size))| {
            let camera_type = camera
                .get("camera_type")
                .and_then(Value::as_str)
                .ok_or_else(|| basalt_error(format!("camera {i} has no camera_type")))?;
            let values = camera
                .get("intrinsics")
                .ok_or_else(|| basalt_error(format!("camera {i} has no intrinsics")))?;
            let get = |name: &str| {
                values.get(name).and_then(Value::as_f64).ok_or_else(|| {
                    basalt_error(format!(
                        "camera {i} ({camera_type}) has no number \"{name}\""
                    ))
                })
            };
            let (model, names): (LensModel, &[&str]) = match camera_type {
                "pinhole" => (
                    LensModel::Pinhole { skew: false },
                    &["fx", "fy", "cx", "cy"],
                ),
                "kb4" => (
                    LensModel::KB4,
                    &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"],
                ),
                "ds" => (
                    LensModel::DoubleSphere,
                    &["fx", "fy", "cx", "cy", "xi", "alpha"],
                ),
                "eucm" => (LensModel::Eucm, &["fx", "fy", "cx", "cy", "alpha", "beta"]),
                "ucm" => (LensModel::Eucm, &["fx", "fy", "cx", "cy", "alpha"]),
                other => {
                    return Err(basalt_error(format!(
                        "camera type {other} is not read (pinhole, kb4, ds, eucm, ucm are)"
                    )))
                }
            };
            let mut params = names.iter().map(|n| get(n)).collect::<Result<Vec<f64>>>()?;
            if camera_type == "ucm" {
                params.push(1.0);
            }
            let pixels = |v: &Value| {
                v.as_u64()
                    .filter(|n| *n >= 1 && *n <= u64::from(u32::MAX))
                    .map(|n| n as u32)
            };
            let image_size = match size.as_array().map(Vec::as_slice) {
                Some([w, h]) => match (pixels(w), pixels(h)) {
                    (Some(width), Some(height)) => ImageSize { width, height },
                    _ => {
                        return Err(basalt_error(format!(
                            "resolution {size} of camera {i} is not a pixel count"
                        )))
                    }
                },
                _ => {
                    return Err(basalt_error(format!(
                        "resolution {size} of camera {i} is not [width, height]"
                    )))
                }
            };
            Ok(Camera::new(model, params, image_size)?)
        })
        .collect()
}
