//! COLMAP's `cameras.txt`: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]`.
//!
//! COLMAP's pixel (0, 0) is the top-left corner of the top-left pixel, collinear's is its
//! centre: COLMAP's cx, cy are collinear's + 0.5. Models: SIMPLE_PINHOLE (`f cx cy`), PINHOLE
//! (`fx fy cx cy`), OPENCV (`fx fy cx cy k1 k2 p1 p2`), FULL_OPENCV (`... k3 k4 k5 k6`),
//! OPENCV_FISHEYE (`fx fy cx cy k1 k2 k3 k4`).

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::CalibrationResult;

use crate::numbers::float_text;
use crate::opencv_form::{from_opencv_form, opencv_form, OpenCvForm};
use crate::{result_camera, ExportError, Result};

/// Shift from collinear's pixel origin to COLMAP's.
const HALF_PIXEL: f64 = 0.5;

/// The model name and parameters (COLMAP's pixel origin) COLMAP uses for `camera`.
pub(crate) fn colmap_model(camera: &Camera) -> Result<(&'static str, Vec<f64>)> {
    let p = &camera.params;
    match camera.model {
        LensModel::PinholeSquare => {
            return Ok((
                "SIMPLE_PINHOLE",
                vec![p[0], p[1] + HALF_PIXEL, p[2] + HALF_PIXEL],
            ))
        }
        LensModel::Pinhole { skew: false } => {
            return Ok((
                "PINHOLE",
                vec![p[0], p[1], p[2] + HALF_PIXEL, p[3] + HALF_PIXEL],
            ))
        }
        _ => {}
    }
    let form = opencv_form(camera).map_err(|e| retag(e, camera))?;
    let [fx, fy, cx, cy] = form.fx_fy_cx_cy;
    let mut params = vec![fx, fy, cx + HALF_PIXEL, cy + HALF_PIXEL];
    if form.fisheye {
        params.extend(&form.distortion);
        return Ok(("OPENCV_FISHEYE", params));
    }
    let d = &form.distortion;
    if let Some((i, v)) = d.iter().enumerate().skip(8).find(|(_, v)| **v != 0.0) {
        let name = ["s1", "s2", "s3", "s4", "tau_x", "tau_y"][i - 8];
        return Err(ExportError::NotRepresentable {
            format: "COLMAP",
            model: camera.model.name(),
            reason: format!(
                "{name} = {v}: COLMAP's OpenCV models have no thin-prism or tilt terms"
            ),
        });
    }
    if d.len() == 4 {
        params.extend(d);
        return Ok(("OPENCV", params));
    }
    params.extend(d.iter().take(8));
    params.resize(12, 0.0);
    Ok(("FULL_OPENCV", params))
}

fn retag(e: ExportError, camera: &Camera) -> ExportError {
    match e {
        ExportError::NotRepresentable { reason, .. } => ExportError::NotRepresentable {
            format: "COLMAP",
            model: camera.model.name(),
            reason,
        },
        other => other,
    }
}

/// One `cameras.txt` data line for `camera` with id `camera_id`.
pub fn colmap_camera_line(camera: &Camera, camera_id: u32) -> Result<String> {
    camera.validate()?;
    let (model, params) = colmap_model(camera)?;
    let params: Vec<String> = params.iter().map(|v| float_text(*v)).collect();
    Ok(format!(
        "{camera_id} {model} {} {} {}",
        camera.image_size.width,
        camera.image_size.height,
        params.join(" ")
    ))
}

/// A whole `cameras.txt` (COLMAP's header comments and camera 1).
pub fn colmap_cameras_txt(result: &CalibrationResult) -> Result<String> {
    let line = colmap_camera_line(&result_camera(result)?, 1)?;
    Ok(format!(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n\
         # Number of cameras: 1\n{line}\n"
    ))
}

fn colmap_error(message: String) -> ExportError {
    ExportError::Parse {
        format: "COLMAP cameras.txt",
        line: 0,
        message,
    }
}

/// Reads one `cameras.txt` data line back into a collinear camera (collinear's pixel origin):
/// SIMPLE_PINHOLE -> pinhole-square, PINHOLE -> pinhole, OPENCV -> opencv4,
/// FULL_OPENCV -> opencv8, OPENCV_FISHEYE -> kannala-brandt. Returns the camera id too.
pub fn parse_colmap_camera_line(line: &str) -> Result<(u32, Camera)> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    let [id, model, width, height, params @ ..] = fields.as_slice() else {
        return Err(colmap_error(format!(
            "{line:?} is not `CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]`"
        )));
    };
    let number = |s: &str| {
        s.parse::<f64>()
            .map_err(|_| colmap_error(format!("{s:?} is not a number")))
    };
    let count = |s: &str| {
        s.parse::<u32>()
            .map_err(|_| colmap_error(format!("{s:?} is not a whole number")))
    };
    let p = params
        .iter()
        .map(|s| number(s))
        .collect::<Result<Vec<f64>>>()?;
    let image_size = ImageSize {
        width: count(width)?,
        height: count(height)?,
    };
    let expected = match *model {
        "SIMPLE_PINHOLE" => 3,
        "PINHOLE" => 4,
        "OPENCV" | "OPENCV_FISHEYE" => 8,
        "FULL_OPENCV" => 12,
        other => {
            return Err(colmap_error(format!(
                "model {other} is not read (SIMPLE_PINHOLE, PINHOLE, OPENCV, FULL_OPENCV, OPENCV_FISHEYE are)"
            )))
        }
    };
    if p.len() != expected {
        return Err(colmap_error(format!(
            "{model} takes {expected} parameters, the line has {}",
            p.len()
        )));
    }
    let camera = match *model {
        "SIMPLE_PINHOLE" => Camera::new(
            LensModel::PinholeSquare,
            vec![p[0], p[1] - HALF_PIXEL, p[2] - HALF_PIXEL],
            image_size,
        )?,
        "PINHOLE" => Camera::new(
            LensModel::Pinhole { skew: false },
            vec![p[0], p[1], p[2] - HALF_PIXEL, p[3] - HALF_PIXEL],
            image_size,
        )?,
        _ => from_opencv_form(&OpenCvForm {
            fx_fy_cx_cy: [p[0], p[1], p[2] - HALF_PIXEL, p[3] - HALF_PIXEL],
            distortion: p[4..].to_vec(),
            fisheye: *model == "OPENCV_FISHEYE",
            image_size,
        })?,
    };
    Ok((count(id)?, camera))
}
