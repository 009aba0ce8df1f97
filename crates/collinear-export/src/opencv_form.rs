//! A camera as OpenCV states it: a 3x3 camera matrix and a distortion-coefficient vector of
//! one of OpenCV's lengths (4, 5, 8, 12, 14), or cv::fisheye's 4 coefficients.

use collinear_camera::convert::brown_to_opencv;
use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};

use crate::{ExportError, Result};

/// A camera in OpenCV's terms. Pixel (0, 0) is the centre of the top-left pixel (as in
/// collinear).
#[derive(Clone, Debug, PartialEq)]
pub struct OpenCvForm {
    /// fx, fy, cx, cy in pixels (the camera matrix has no skew).
    pub fx_fy_cx_cy: [f64; 4],
    /// `k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tau_x tau_y]]]]`, or `k1 k2 k3 k4` when `fisheye`.
    pub distortion: Vec<f64>,
    /// cv::fisheye (Kannala-Brandt) rather than the perspective distortion model.
    pub fisheye: bool,
    pub image_size: ImageSize,
}

impl OpenCvForm {
    /// The camera matrix, row-major.
    pub fn camera_matrix(&self) -> [f64; 9] {
        let [fx, fy, cx, cy] = self.fx_fy_cx_cy;
        [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    }
}

fn not_representable(camera: &Camera, reason: String) -> ExportError {
    ExportError::NotRepresentable {
        format: "OpenCV",
        model: camera.model.name(),
        reason,
    }
}

/// `camera` in OpenCV's terms, exactly: pinhole models get zero distortion (4 coefficients),
/// Brown converts by [`collinear_camera::convert::brown_to_opencv`], an OpenCV coefficient
/// combination that is not one of OpenCV's lengths is padded with zeros to the next one, and
/// Kannala-Brandt KB4 (`kannala-brandt`) is cv::fisheye. Errors: a non-zero skew, a Brown
/// camera with K4.. or B2, any other Kannala-Brandt variant, Double Sphere, EUCM and Mei.
pub fn opencv_form(camera: &Camera) -> Result<OpenCvForm> {
    camera.validate()?;
    let p = &camera.params;
    let image_size = camera.image_size;
    let perspective = |k: [f64; 4], distortion: Vec<f64>| OpenCvForm {
        fx_fy_cx_cy: k,
        distortion,
        fisheye: false,
        image_size,
    };
    match camera.model {
        LensModel::Pinhole { skew } => {
            if skew && p[4] != 0.0 {
                return Err(not_representable(
                    camera,
                    format!(
                        "skew = {} is non-zero; OpenCV's projection ignores skew",
                        p[4]
                    ),
                ));
            }
            Ok(perspective([p[0], p[1], p[2], p[3]], vec![0.0; 4]))
        }
        LensModel::PinholeSquare => Ok(perspective([p[0], p[0], p[1], p[2]], vec![0.0; 4])),
        LensModel::OpenCv(terms) => Ok(perspective(
            [p[0], p[1], p[2], p[3]],
            padded_coefficients(camera, terms),
        )),
        LensModel::Brown { .. } => {
            let converted =
                brown_to_opencv(camera).map_err(|e| not_representable(camera, e.to_string()))?;
            opencv_form(&converted)
        }
        LensModel::KB4 => Ok(OpenCvForm {
            fx_fy_cx_cy: [p[0], p[1], p[2], p[3]],
            distortion: p[4..8].to_vec(),
            fisheye: true,
            image_size,
        }),
        LensModel::KannalaBrandt { .. } => Err(not_representable(
            camera,
            "cv::fisheye holds exactly k1..k4 and no decentering".to_string(),
        )),
        LensModel::DoubleSphere | LensModel::Eucm | LensModel::Mei => Err(not_representable(
            camera,
            "neither OpenCV's perspective model nor cv::fisheye holds this lens model".to_string(),
        )),
        LensModel::SplinedStereographic { .. } => Err(not_representable(
            camera,
            "OpenCV has no splined model (only mrcal's .cameramodel holds one)".to_string(),
        )),
    }
}

/// The distortion vector of an OpenCV camera at the smallest of OpenCV's lengths that holds
/// all its groups, absent coefficients zero.
fn padded_coefficients(camera: &Camera, terms: OpenCvTerms) -> Vec<f64> {
    let names = camera.model.param_names();
    let value = |name: &str| {
        names
            .iter()
            .position(|n| *n == name)
            .map_or(0.0, |i| camera.params[i])
    };
    let length = if terms.tilt {
        14
    } else if terms.thin_prism {
        12
    } else if terms.rational {
        8
    } else if terms.k3 {
        5
    } else {
        4
    };
    [
        "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y",
    ]
    .iter()
    .take(length)
    .map(|name| value(name))
    .collect()
}

/// The camera of an OpenCV form: `opencv4/5/8/12/14` by the vector's length, or
/// `kannala-brandt` for cv::fisheye. Errors name the length when it is not one of OpenCV's.
pub fn from_opencv_form(form: &OpenCvForm) -> Result<Camera> {
    let [fx, fy, cx, cy] = form.fx_fy_cx_cy;
    let mut params = vec![fx, fy, cx, cy];
    params.extend(&form.distortion);
    let n = form.distortion.len();
    let model = if form.fisheye {
        if n != 4 {
            return Err(ExportError::Parse {
                format: "OpenCV",
                line: 0,
                message: format!(
                    "cv::fisheye takes 4 distortion coefficients (k1..k4), the file has {n}"
                ),
            });
        }
        LensModel::KB4
    } else {
        let terms = OpenCvTerms::from_num_coeffs(n).ok_or_else(|| ExportError::Parse {
            format: "OpenCV",
            line: 0,
            message: format!("{n} distortion coefficients; OpenCV's models have 4, 5, 8, 12 or 14"),
        })?;
        LensModel::OpenCv(terms)
    };
    Ok(Camera::new(model, params, form.image_size)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size() -> ImageSize {
        ImageSize {
            width: 1280,
            height: 960,
        }
    }

    #[test]
    fn brown_converts_exactly_and_back_reads_as_opencv5() {
        let brown = Camera::new(
            LensModel::from_name("brown-k3-p-b").unwrap(),
            vec![
                900.0, 641.2, 478.9, -0.21, 0.07, -0.01, 1e-4, -2e-4, 3e-4, 0.0,
            ],
            size(),
        )
        .unwrap();
        let form = opencv_form(&brown).unwrap();
        assert_eq!(
            form.fx_fy_cx_cy,
            [900.0 * (1.0 + 3e-4), 900.0, 641.2, 478.9]
        );
        // Brown's P1 is OpenCV's p2.
        assert_eq!(form.distortion, vec![-0.21, 0.07, -2e-4, 1e-4, -0.01]);
        let back = from_opencv_form(&form).unwrap();
        assert_eq!(back.model.name(), "opencv5");
        let p = nalgebra::Vector3::new(0.3, -0.2, 1.0);
        assert!((back.project(&p).unwrap() - brown.project(&p).unwrap()).norm() < 1e-9);
    }

    #[test]
    fn shear_and_skew_are_refused_with_the_parameter_named() {
        let brown = Camera::new(
            LensModel::from_name("brown-k3-p-b").unwrap(),
            vec![900.0, 641.2, 478.9, -0.21, 0.07, -0.01, 0.0, 0.0, 0.0, 1e-4],
            size(),
        )
        .unwrap();
        let err = opencv_form(&brown).unwrap_err().to_string();
        assert!(err.contains("B2"), "{err}");
        let skewed = Camera::new(
            LensModel::Pinhole { skew: true },
            vec![900.0, 900.0, 640.0, 480.0, 0.5],
            size(),
        )
        .unwrap();
        assert!(opencv_form(&skewed)
            .unwrap_err()
            .to_string()
            .contains("skew"));
    }

    #[test]
    fn an_unusual_group_combination_is_padded_to_an_opencv_length() {
        let model = LensModel::from_name("opencv(rational)").unwrap();
        let camera = Camera::new(
            model,
            vec![
                900.0, 901.0, 640.0, 480.0, -0.2, 0.05, 1e-4, 2e-4, 0.01, 0.02, 0.03,
            ],
            size(),
        )
        .unwrap();
        let form = opencv_form(&camera).unwrap();
        assert_eq!(
            form.distortion,
            vec![-0.2, 0.05, 1e-4, 2e-4, 0.0, 0.01, 0.02, 0.03]
        );
        let back = from_opencv_form(&form).unwrap();
        let p = nalgebra::Vector3::new(0.4, 0.25, 1.0);
        assert!((back.project(&p).unwrap() - camera.project(&p).unwrap()).norm() < 1e-12);
    }
}
