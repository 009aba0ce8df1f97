//! OpenCV calibration YAML, as `cv::FileStorage` writes it and OpenCV's calibration sample
//! (`samples/cpp/tutorial_code/calib3d/camera_calibration`) saves it: `image_width`,
//! `image_height`, `camera_matrix` and `distortion_coefficients` as `!!opencv-matrix`,
//! `avg_reprojection_error`, `per_view_reprojection_errors` and the N x 6 `extrinsic_parameters`
//! (rvec | tvec, `cam_from_world` of each view, translations in the target's units).
//!
//! A Kannala-Brandt KB4 camera is written for cv::fisheye (`fisheye_model: 1`, a 4 x 1
//! `distortion_coefficients` k1..k4); a Mei camera for cv::omnidir, in the layout of
//! opencv_contrib's `omni_calibration` sample: `camera_matrix` (skew 0), a 1 x 4
//! `distortion_coefficients` k1 k2 p1 p2 and `xi` as its own scalar node.

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::CalibrationResult;

use crate::numbers::float_text;
use crate::opencv_form::{from_opencv_form, opencv_form, OpenCvForm};
use crate::yaml_subset::{self, parse_error, quoted, Node, Value};
use crate::{result_camera, Result};

/// The OpenCV YAML of a calibration result. Views without a pose are left out of
/// `per_view_reprojection_errors` and `extrinsic_parameters`; `image_names` lists the views
/// that are in, in the same order. A Kannala-Brandt KB4 camera is written as cv::fisheye
/// (`fisheye_model: 1`, 4 coefficients), a Mei camera as cv::omnidir (`xi`, 4 coefficients).
pub fn opencv_yaml(result: &CalibrationResult) -> Result<String> {
    let camera = result_camera(result)?;
    let (form, xi) = match camera.model {
        LensModel::Mei => omnidir_form(&camera)?,
        _ => (opencv_form(&camera)?, None),
    };
    let posed: Vec<_> = result
        .images
        .iter()
        .filter_map(|image| image.cam_from_world.as_ref().map(|pose| (image, pose)))
        .collect();
    let mut out = String::from("%YAML:1.0\n---\n");
    out.push_str(&format!(
        "# collinear calibration (mode {}), lens model {}\n# pixel (0,0) is the centre of the top-left pixel; translations in {}\n",
        quoted(if result.mode.is_empty() { "unknown" } else { &result.mode }),
        camera.model.name(),
        quoted(if result.units.is_empty() { "target units" } else { &result.units })
    ));
    out.push_str(&format!("nr_of_frames: {}\n", posed.len()));
    out.push_str(&format!("image_width: {}\n", form.image_size.width));
    out.push_str(&format!("image_height: {}\n", form.image_size.height));
    if xi.is_none() {
        out.push_str(&format!("fisheye_model: {}\n", u8::from(form.fisheye)));
    }
    push_matrix(&mut out, "camera_matrix", 3, 3, &form.camera_matrix());
    // cv::omnidir's D is a 1 x 4 row, the others' a column.
    let (rows, cols) = match xi {
        Some(_) => (1, form.distortion.len()),
        None => (form.distortion.len(), 1),
    };
    push_matrix(
        &mut out,
        "distortion_coefficients",
        rows,
        cols,
        &form.distortion,
    );
    if let Some(xi) = xi {
        out.push_str("# cv::omnidir (Mei): the unified model's xi\n");
        out.push_str(&format!("xi: {}\n", float_text(xi)));
    }
    out.push_str(&format!(
        "avg_reprojection_error: {}\n",
        float_text(result.rms_px)
    ));
    if !posed.is_empty() {
        let errors: Vec<f64> = posed.iter().map(|(image, _)| image.rms_px).collect();
        push_matrix(
            &mut out,
            "per_view_reprojection_errors",
            errors.len(),
            1,
            &errors,
        );
        let extrinsics: Vec<f64> = posed
            .iter()
            .flat_map(|(_, pose)| pose.angle_axis.iter().chain(&pose.translation).copied())
            .collect();
        out.push_str("# a set of 6-tuples (rotation vector + translation vector) for each view\n");
        push_matrix(
            &mut out,
            "extrinsic_parameters",
            posed.len(),
            6,
            &extrinsics,
        );
        out.push_str("image_names:\n");
        for (image, _) in &posed {
            out.push_str(&format!("   - {}\n", quoted(&image.name)));
        }
    }
    Ok(out)
}

/// A Mei camera as cv::omnidir states it: K without skew, D = k1 k2 p1 p2 and xi.
fn omnidir_form(camera: &Camera) -> Result<(OpenCvForm, Option<f64>)> {
    camera.validate()?;
    let p = &camera.params;
    Ok((
        OpenCvForm {
            fx_fy_cx_cy: [p[0], p[1], p[2], p[3]],
            distortion: p[5..9].to_vec(),
            fisheye: false,
            image_size: camera.image_size,
        },
        Some(p[4]),
    ))
}

/// A `!!opencv-matrix` of doubles, data wrapped as FileStorage wraps it.
pub(crate) fn push_matrix(out: &mut String, key: &str, rows: usize, cols: usize, data: &[f64]) {
    out.push_str(&format!(
        "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: ["
    ));
    let mut width = 12;
    for (i, v) in data.iter().enumerate() {
        let text = float_text(*v);
        if width + text.len() > 70 {
            out.push_str("\n      ");
            width = 6;
        }
        out.push(' ');
        out.push_str(&text);
        width += text.len() + 2;
        if i + 1 < data.len() {
            out.push(',');
        }
    }
    out.push_str(" ]\n");
}

/// What an OpenCV calibration YAML holds. Besides the calibration sample's names it accepts the
/// keys OpenCV's other tools use: `cameraMatrix`/`K`/`M1`, `dist_coeffs`/`distCoeffs`/`D`/`D1`,
/// `image_size`/`imageSize` as `[w, h]`. A file with an `xi` node is cv::omnidir's (Mei).
#[derive(Clone, Debug, PartialEq)]
pub struct OpenCvYaml {
    /// fx, fy, cx, cy in pixels.
    pub fx_fy_cx_cy: [f64; 4],
    pub distortion: Vec<f64>,
    pub fisheye: bool,
    /// cv::omnidir's xi (the file is a Mei camera, `distortion` k1 k2 p1 p2).
    pub xi: Option<f64>,
    /// Absent in files that store only the matrices.
    pub image_size: Option<ImageSize>,
    pub avg_reprojection_error: Option<f64>,
    pub per_view_reprojection_errors: Vec<f64>,
    /// rvec | tvec of each view.
    pub extrinsics: Vec<[f64; 6]>,
    pub image_names: Vec<String>,
}

impl OpenCvYaml {
    /// The camera, with `image_size` standing in when the file has none. Errors when neither
    /// gives a size (the fix: pass the image size).
    pub fn camera(&self, image_size: Option<ImageSize>) -> Result<Camera> {
        let image_size = self.image_size.or(image_size).ok_or_else(|| {
            parse_error(
                0,
                "the file has no image_width/image_height; give the image size (e.g. --image-size 640x480)"
                    .into(),
            )
        })?;
        if let Some(xi) = self.xi {
            let n = self.distortion.len();
            if n != 4 || self.fisheye {
                return Err(parse_error(
                    0,
                    format!(
                        "a cv::omnidir file (with xi) takes 4 distortion coefficients k1 k2 p1 p2 and no fisheye_model, the file has {n}{}",
                        if self.fisheye { " and fisheye_model: 1" } else { "" }
                    ),
                ));
            }
            let [fx, fy, cx, cy] = self.fx_fy_cx_cy;
            let mut params = vec![fx, fy, cx, cy, xi];
            params.extend(&self.distortion);
            return Ok(Camera::new(LensModel::Mei, params, image_size)?);
        }
        from_opencv_form(&OpenCvForm {
            fx_fy_cx_cy: self.fx_fy_cx_cy,
            distortion: self.distortion.clone(),
            fisheye: self.fisheye,
            image_size,
        })
    }
}

fn first<'a>(doc: &'a Node, keys: &[&str]) -> Option<&'a Node> {
    keys.iter().find_map(|k| doc.get(k))
}

/// A `!!opencv-matrix` as (rows, cols, row-major data); the data length must be rows x cols
/// (x the channels of a multi-channel `dt`).
fn matrix(node: &Node) -> Result<(usize, usize, Vec<f64>)> {
    let (rows, cols, _, data) = matrix_with_channels(node)?;
    Ok((rows, cols, data))
}

/// A `!!opencv-matrix` as (rows, cols, channels, row-major data with the channels of an
/// element together); `dt` "2f" has 2 channels, "d" or no `dt` one. The data length must be
/// rows x cols x channels. Used by the readers of OpenCV's YAML and XML FileStorage.
pub(crate) fn matrix_with_channels(node: &Node) -> Result<(usize, usize, usize, Vec<f64>)> {
    let dimension = |key: &str| -> Result<usize> {
        let value = node
            .get(key)
            .ok_or_else(|| parse_error(node.line, format!("the matrix has no `{key}`")))?
            .as_f64()?;
        if !(0.0..=f64::from(u32::MAX)).contains(&value) || value.fract() != 0.0 {
            return Err(parse_error(
                node.line,
                format!("`{key}: {value}` is not a count (0 to {})", u32::MAX),
            ));
        }
        Ok(value as usize)
    };
    let channels = match node.get("dt").map(|n| &n.value) {
        Some(Value::Scalar(dt)) => {
            let digits: String = dt.chars().take_while(char::is_ascii_digit).collect();
            match digits.parse::<usize>() {
                Ok(c) if c >= 1 => c,
                _ => 1,
            }
        }
        _ => 1,
    };
    let data = node
        .get("data")
        .ok_or_else(|| parse_error(node.line, "the matrix has no `data`".into()))?;
    let (rows, cols, values) = (dimension("rows")?, dimension("cols")?, data.as_f64_list()?);
    let expected = rows.checked_mul(cols).and_then(|n| n.checked_mul(channels));
    if expected != Some(values.len()) {
        let shape = if channels == 1 {
            String::new()
        } else {
            format!(" of {channels} channels")
        };
        return Err(parse_error(
            data.line,
            format!(
                "{rows} x {cols} matrix{shape} with {} values (expected {})",
                values.len(),
                expected.map_or("more than a file can hold".into(), |n| n.to_string())
            ),
        ));
    }
    Ok((rows, cols, channels, values))
}

/// Reads an OpenCV calibration YAML (see [`OpenCvYaml`]). Errors name the line and the key:
/// a camera matrix that is not 3x3 or has skew, a distortion matrix that is not a vector.
pub fn parse_opencv_yaml(text: &str) -> Result<OpenCvYaml> {
    let doc = yaml_subset::parse(text)?;
    let k_node =
        first(&doc, &["camera_matrix", "cameraMatrix", "K", "M1", "M"]).ok_or_else(|| {
            parse_error(
                0,
                "no camera_matrix (nor cameraMatrix, K, M1) in the file".into(),
            )
        })?;
    let (rows, cols, k) = matrix(k_node)?;
    if (rows, cols) != (3, 3) {
        return Err(parse_error(
            k_node.line,
            format!("the camera matrix is {rows} x {cols}, not 3 x 3"),
        ));
    }
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(parse_error(
            k_node.line,
            format!(
                "the camera matrix {k:?} is not [fx 0 cx; 0 fy cy; 0 0 1] (skew is not supported)"
            ),
        ));
    }
    let distortion = match first(
        &doc,
        &[
            "distortion_coefficients",
            "dist_coeffs",
            "distCoeffs",
            "D",
            "D1",
        ],
    ) {
        Some(node) => {
            let (rows, cols, d) = matrix(node)?;
            if rows != 1 && cols != 1 {
                return Err(parse_error(
                    node.line,
                    format!(
                        "the distortion coefficients are a {rows} x {cols} matrix, not a vector"
                    ),
                ));
            }
            d
        }
        None => vec![0.0; 4],
    };
    let fisheye = doc
        .get("fisheye_model")
        .map(Node::as_f64)
        .transpose()?
        .is_some_and(|v| v != 0.0);
    let extrinsics = match doc.get("extrinsic_parameters") {
        Some(node) => {
            let (_, cols, data) = matrix(node)?;
            if cols != 6 {
                return Err(parse_error(
                    node.line,
                    format!("extrinsic_parameters has {cols} columns, not 6 (rvec | tvec)"),
                ));
            }
            data.chunks(6)
                .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
                .collect()
        }
        None => Vec::new(),
    };
    let per_view_reprojection_errors = match doc.get("per_view_reprojection_errors") {
        Some(node) => matrix(node)?.2,
        None => Vec::new(),
    };
    let image_names = match doc.get("image_names").map(|n| &n.value) {
        Some(Value::Seq(items)) => items
            .iter()
            .map(|n| match &n.value {
                Value::Scalar(s) => Ok(s.clone()),
                _ => Err(parse_error(n.line, "an image name is not text".into())),
            })
            .collect::<Result<_>>()?,
        _ => Vec::new(),
    };
    Ok(OpenCvYaml {
        fx_fy_cx_cy: [k[0], k[4], k[2], k[5]],
        distortion,
        fisheye,
        xi: doc.get("xi").map(Node::as_f64).transpose()?,
        image_size: image_size(&doc)?,
        avg_reprojection_error: doc
            .get("avg_reprojection_error")
            .map(Node::as_f64)
            .transpose()?,
        per_view_reprojection_errors,
        extrinsics,
        image_names,
    })
}

/// `image_width`/`image_height` (or an `image_size` pair) of a FileStorage document.
pub(crate) fn image_size(doc: &Node) -> Result<Option<ImageSize>> {
    let pixels = |node: &Node| -> Result<u32> {
        let v = node.as_f64()?;
        if v < 1.0 || v.fract() != 0.0 || v > f64::from(u32::MAX) {
            return Err(parse_error(
                node.line,
                format!("{v} is not an image dimension in pixels"),
            ));
        }
        Ok(v as u32)
    };
    if let (Some(w), Some(h)) = (doc.get("image_width"), doc.get("image_height")) {
        return Ok(Some(ImageSize {
            width: pixels(w)?,
            height: pixels(h)?,
        }));
    }
    if let Some(node) = first(doc, &["image_size", "imageSize"]) {
        if let Value::Seq(items) = &node.value {
            if let [w, h] = items.as_slice() {
                return Ok(Some(ImageSize {
                    width: pixels(w)?,
                    height: pixels(h)?,
                }));
            }
        }
        return Err(parse_error(
            node.line,
            "the image size is not [width, height]".into(),
        ));
    }
    Ok(None)
}
