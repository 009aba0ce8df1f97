//! Exports of a rig calibration ([`collinear_io::RigResult`]): OpenCV's stereo files in one
//! FileStorage YAML, Kalibr's multi-camera camchain, and a readable summary.

use std::borrow::Cow;

use collinear_camera::Camera;
use collinear_io::RigResult;
use nalgebra::{Matrix3, Vector3};

use crate::kalibr::kalibr_camera_block;
use crate::numbers::float_text;
use crate::opencv_form::opencv_form;
use crate::opencv_yaml::push_matrix;
use crate::yaml_subset::quoted;
use crate::{ExportError, Result};

/// A stereo rectification as OpenCV's `stereoRectify` returns it, row-major: rotations
/// `R1 = left_rect_from_left`, `R2 = right_rect_from_right`, projections `P1`, `P2` (3 x 4, the
/// rectified cameras, `P2[0][3] = f Tx` for a horizontal rig) and the 4 x 4 disparity-to-depth
/// matrix `Q`. Pixels: (0, 0) = centre of the top-left pixel, as in OpenCV.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoMatrices {
    pub r1: [f64; 9],
    pub r2: [f64; 9],
    pub p1: [f64; 12],
    pub p2: [f64; 12],
    pub q: [f64; 16],
    /// The alpha the rectified cameras were made with (0: only valid pixels, 1: all kept).
    pub alpha: f64,
}

/// OpenCV's stereo calibration of cameras 0 (left) and 1 (right) of `rig` in one FileStorage
/// YAML: what `samples/cpp/stereo_calib.cpp` writes to intrinsics.yml (`M1 D1 M2 D2`) and
/// extrinsics.yml (`R T R1 R2 P1 P2 Q`), plus `E`, `F`, `image_width`, `image_height` and the
/// rms. `left`, `right` are the cameras to write (of OpenCV's family: the rig's own or OpenCV
/// models fitted to them). R, T: `right_from_left` (X_right = R X_left + T, target units);
/// E = [T]x R; F = M2^-T E M1^-1. D is a 1 x N row as stereoCalibrate returns it.
/// Errors: fewer than two cameras, a camera without OpenCV form, a pair record missing.
pub fn opencv_stereo_yaml(
    rig: &RigResult,
    left: &Camera,
    right: &Camera,
    rectification: &StereoMatrices,
) -> Result<String> {
    let pair = rig.pair(0, 1).ok_or_else(|| {
        ExportError::Record(format!(
            "the rig has no camera pair (0, 1) ({} camera(s)); stereo.yml needs two cameras",
            rig.cameras.len()
        ))
    })?;
    let forms = [opencv_form(left)?, opencv_form(right)?];
    let k = |i: usize| Matrix3::from_row_slice(&forms[i].camera_matrix());
    let r = Matrix3::from_row_slice(&pair.rotation);
    let t = Vector3::from(pair.translation);
    let e = t.cross_matrix() * r;
    let inverse = |m: Matrix3<f64>| {
        m.try_inverse().ok_or_else(|| {
            ExportError::Record("a camera matrix is not invertible (fx or fy is 0)".into())
        })
    };
    let f = inverse(k(1))?.transpose() * e * inverse(k(0))?;
    let row_major = |m: &Matrix3<f64>| -> Vec<f64> { m.transpose().as_slice().to_vec() };
    let size = forms[0].image_size;
    let camera_name = |i: usize| rig.cameras.get(i).map_or("", |c| c.name.as_str());
    let mut out = String::from("%YAML:1.0\n---\n");
    out.push_str(&format!(
        "# collinear rig calibration: left = camera {} ({}), right = camera {} ({})\n\
         # X_right = R X_left + T; translations in {}; pixel (0,0) is the centre of the top-left pixel\n\
         # R1 R2 P1 P2 Q: collinear's rectification with alpha {} (the maps of `collinear rectify`)\n",
        quoted(camera_name(0)),
        left.model.name(),
        quoted(camera_name(1)),
        right.model.name(),
        quoted(if rig.units.is_empty() { "target units" } else { &rig.units }),
        float_text(rectification.alpha)
    ));
    out.push_str(&format!("image_width: {}\n", size.width));
    out.push_str(&format!("image_height: {}\n", size.height));
    if forms[1].image_size != size {
        out.push_str(&format!(
            "image_width_2: {}\nimage_height_2: {}\n",
            forms[1].image_size.width, forms[1].image_size.height
        ));
    }
    out.push_str(&format!(
        "fisheye_model: {}\n",
        u8::from(forms[0].fisheye || forms[1].fisheye)
    ));
    out.push_str(&format!("rms: {}\n", float_text(rig.rms_px)));
    push_matrix(&mut out, "M1", 3, 3, &forms[0].camera_matrix());
    push_matrix(
        &mut out,
        "D1",
        1,
        forms[0].distortion.len(),
        &forms[0].distortion,
    );
    push_matrix(&mut out, "M2", 3, 3, &forms[1].camera_matrix());
    push_matrix(
        &mut out,
        "D2",
        1,
        forms[1].distortion.len(),
        &forms[1].distortion,
    );
    push_matrix(&mut out, "R", 3, 3, &pair.rotation);
    push_matrix(&mut out, "T", 3, 1, &pair.translation);
    push_matrix(&mut out, "E", 3, 3, &row_major(&e));
    push_matrix(&mut out, "F", 3, 3, &row_major(&f));
    push_matrix(&mut out, "R1", 3, 3, &rectification.r1);
    push_matrix(&mut out, "R2", 3, 3, &rectification.r2);
    push_matrix(&mut out, "P1", 3, 4, &rectification.p1);
    push_matrix(&mut out, "P2", 3, 4, &rectification.p2);
    push_matrix(&mut out, "Q", 4, 4, &rectification.q);
    Ok(out)
}

/// Kalibr's camchain of every camera of a rig: `cam0`, `cam1`, ... with, for n >= 1,
/// `T_cn_cnm1` = cam_n_from_cam_(n-1) (4 x 4, row-major, in metres as Kalibr expects: the
/// caller converts from the target's units). `cameras` are the cameras to write (the rig's, or OpenCV
/// models fitted to them) and `t_cn_cnm1[n - 1]` the transform of camera n.
/// Errors as [`crate::kalibr_camchain`] for a camera Kalibr cannot hold.
pub fn kalibr_rig_camchain(cameras: &[Camera], t_cn_cnm1: &[[f64; 16]]) -> Result<String> {
    if t_cn_cnm1.len() + 1 != cameras.len() {
        return Err(ExportError::Record(format!(
            "{} cameras need {} T_cn_cnm1 transforms, got {}",
            cameras.len(),
            cameras.len().saturating_sub(1),
            t_cn_cnm1.len()
        )));
    }
    let mut out = String::from(
        "# generated by collinear from a rig calibration; set each rostopic to the camera's topic\n",
    );
    for (n, camera) in cameras.iter().enumerate() {
        let overlaps: Vec<usize> = (0..cameras.len()).filter(|&m| m != n).collect();
        let transform = n.checked_sub(1).map(|i| &t_cn_cnm1[i]);
        out.push_str(&kalibr_camera_block(n, camera, transform, &overlaps)?);
    }
    Ok(out)
}

/// `s` as the summary shows a name: as it is when it is plain (not empty, no white space at its
/// ends, nothing that Rust's `{:?}` escapes: no control character, quote or backslash), else
/// quoted with Rust's escapes (`"a\nb"`), so that each name stays on its line and reads back
/// unambiguously.
fn summary_text(s: &str) -> Cow<'_, str> {
    let debug = format!("{s:?}");
    let plain = !s.is_empty() && s.trim() == s && debug.get(1..debug.len() - 1) == Some(s);
    if plain {
        Cow::Borrowed(s)
    } else {
        Cow::Owned(debug)
    }
}

/// A readable summary of a rig calibration: per camera its model, focal length, principal
/// point and rms; per pair the baseline with its sigma and the rotation angle. Names, model,
/// mode, target and units are shown as [`summary_text`] says.
pub fn rig_summary(rig: &RigResult) -> String {
    let units = summary_text(if rig.units.is_empty() {
        "target units"
    } else {
        &rig.units
    });
    let mut out = format!(
        "collinear rig calibration ({} mode{}): {} cameras, {} frames\n\
         RMS reprojection error {:.4} px; sigma0 {:.4}; redundancy {}\n\n",
        summary_text(if rig.mode.is_empty() {
            "unknown"
        } else {
            &rig.mode
        }),
        if rig.target.is_empty() {
            String::new()
        } else {
            format!(", target {}", summary_text(&rig.target))
        },
        rig.cameras.len(),
        rig.frames.len(),
        rig.rms_px,
        rig.sigma0,
        rig.redundancy
    );
    out.push_str(&format!(
        "{:<12} {:<14} {:>6} {:>6} {:>32} {:>30} {:>8}\n",
        "camera", "model", "images", "points", "c / f (px)", "principal point (px)", "rms px"
    ));
    for c in &rig.cameras {
        let value = |name: &str| c.camera.parameters.get(name).and_then(|v| v.as_f64());
        let sigma = |name: &str| c.sigmas.get(name).and_then(|v| v.as_f64()).unwrap_or(0.0);
        let with_sigma = |name: &str| match (value(name), sigma(name)) {
            (None, _) => "-".to_string(),
            (Some(v), s) if s > 0.0 => format!("{v:.2} +- {s:.2}"),
            (Some(v), _) => format!("{v:.2} (held)"),
        };
        let focal = if value("c").is_some() {
            with_sigma("c")
        } else {
            format!("{} / {}", with_sigma("fx"), with_sigma("fy"))
        };
        out.push_str(&format!(
            "{:<12} {:<14} {:>6} {:>6} {:>32} {:>30} {:>8.4}\n",
            summary_text(&c.name),
            summary_text(&c.camera.model),
            c.num_images,
            c.num_points,
            focal,
            format!("{}, {}", with_sigma("cx"), with_sigma("cy")),
            c.rms_px
        ));
        if !c.rejected.is_empty() {
            out.push_str(&format!(
                "{:<12} {} observations rejected as gross errors\n",
                "",
                c.rejected.len()
            ));
        }
    }
    out.push_str(&format!(
        "\n{:<24} {:>26} {:>20}  T ({units})\n",
        "pair", "baseline", "rotation (deg)"
    ));
    for p in &rig.pairs {
        let name = |i: usize| {
            rig.cameras
                .get(i)
                .map_or("?".into(), |c| summary_text(&c.name))
        };
        out.push_str(&format!(
            "{:<24} {:>26} {:>20}  [{:.5}, {:.5}, {:.5}]\n",
            format!("{} -> {}", name(p.cameras[0]), name(p.cameras[1])),
            format!("{:.5} +- {:.5} {units}", p.baseline, p.baseline_sigma),
            format!("{:.4} +- {:.4}", p.rotation_deg, p.rotation_sigma_deg),
            p.translation[0],
            p.translation[1],
            p.translation[2]
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::opencv_yaml::matrix_with_channels;
    use crate::yaml_subset;
    use collinear_camera::{ImageSize, LensModel};
    use collinear_io::{CameraRecord, RigCameraRecord, RigPairRecord};
    use nalgebra::Rotation3;

    fn camera(name: &str, params: Vec<f64>) -> Camera {
        let size = ImageSize {
            width: 640,
            height: 480,
        };
        Camera::new(LensModel::from_name(name).unwrap(), params, size).unwrap()
    }

    fn rig(left: &Camera, right: &Camera, r: &Matrix3<f64>, t: [f64; 3]) -> RigResult {
        let record = |name: &str, c: &Camera| RigCameraRecord {
            name: name.into(),
            camera: CameraRecord::from(c),
            ..RigCameraRecord::default()
        };
        RigResult {
            units: "mm".into(),
            cameras: vec![record("left", left), record("right", right)],
            pairs: vec![RigPairRecord {
                cameras: [0, 1],
                rotation: r.transpose().as_slice().try_into().unwrap(),
                translation: t,
                baseline: Vector3::from(t).norm(),
                ..RigPairRecord::default()
            }],
            ..RigResult::default()
        }
    }

    fn read(doc: &yaml_subset::Node, key: &str) -> (usize, usize, Vec<f64>) {
        let (rows, cols, _, data) = matrix_with_channels(doc.get(key).unwrap()).unwrap();
        (rows, cols, data)
    }

    /// The file's F satisfies the epipolar constraint x2^T F x1 = 0 for the pixel images of
    /// scene points through the file's M1, M2, R, T (distortion-free cameras, so the pixels are
    /// exact); relative to |x2| |F x1| the residual is rounding only (1e-12 leaves room for
    /// the 17-digit text). R, T, M and D read back bit for bit.
    #[test]
    fn stereo_yaml_reads_back_and_its_f_is_epipolar() {
        let left = camera(
            "opencv5",
            vec![530.0, 531.0, 320.5, 240.2, -0.2, 0.05, 1e-3, -2e-4, 0.01],
        );
        let right = camera("pinhole", vec![525.0, 524.0, 318.0, 243.0]);
        let r = Rotation3::from_euler_angles(0.01, -0.02, 0.005).into_inner();
        let t = [-120.0, 1.5, -0.7];
        let rectification = StereoMatrices {
            r1: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            r2: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p1: [0.0; 12],
            p2: [0.0; 12],
            q: [0.0; 16],
            alpha: 0.0,
        };
        let text =
            opencv_stereo_yaml(&rig(&left, &right, &r, t), &left, &right, &rectification).unwrap();
        let doc = yaml_subset::parse(&text).unwrap();
        assert_eq!(read(&doc, "T"), (3, 1, t.to_vec()));
        assert_eq!(read(&doc, "R").2, r.transpose().as_slice().to_vec());
        assert_eq!(
            read(&doc, "D1"),
            (1, 5, vec![-0.2, 0.05, 1e-3, -2e-4, 0.01])
        );
        assert_eq!(read(&doc, "D2"), (1, 4, vec![0.0; 4]));
        let m = |key: &str| Matrix3::from_row_slice(&read(&doc, key).2);
        let (m1, m2, f) = (m("M1"), m("M2"), m("F"));
        assert_eq!(m1[(0, 0)], 530.0);
        for x in [
            Vector3::new(100.0, -50.0, 900.0),
            Vector3::new(-300.0, 200.0, 2500.0),
            Vector3::new(10.0, 5.0, 400.0),
        ] {
            let x1 = m1 * x;
            let x2 = m2 * (r * x + Vector3::from(t));
            let residual = (x2.transpose() * f * x1)[(0, 0)];
            assert!(
                residual.abs() < 1e-12 * x2.norm() * (f * x1).norm(),
                "{residual}"
            );
        }
        assert!(text.contains("image_width: 640\n") && !text.contains("image_width_2"));
        // The camera readers of `compare` and `undistort` take the left camera from it.
        assert_eq!(
            crate::parse_opencv_yaml(&text)
                .unwrap()
                .camera(None)
                .unwrap(),
            left
        );
    }

    #[test]
    fn stereo_yaml_needs_a_pair() {
        let c = camera("pinhole", vec![525.0, 524.0, 318.0, 243.0]);
        let mut one = rig(&c, &c, &Matrix3::identity(), [1.0, 0.0, 0.0]);
        one.pairs.clear();
        let rectification = StereoMatrices {
            r1: [0.0; 9],
            r2: [0.0; 9],
            p1: [0.0; 12],
            p2: [0.0; 12],
            q: [0.0; 16],
            alpha: 0.0,
        };
        let err = opencv_stereo_yaml(&one, &c, &c, &rectification)
            .unwrap_err()
            .to_string();
        assert!(err.contains("two cameras"), "{err}");
    }

    /// cam1 carries T_cn_cnm1 row by row; a camera with k3 is refused by name.
    #[test]
    fn kalibr_rig_writes_each_camera_and_refuses_k3() {
        let a = camera(
            "opencv4",
            vec![530.0, 531.0, 320.5, 240.2, -0.2, 0.05, 1e-3, -2e-4],
        );
        let t = [
            1.0, 0.0, 0.0, -0.12, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ];
        let text = kalibr_rig_camchain(&[a.clone(), a.clone()], &[t]).unwrap();
        assert!(text.contains("cam0:\n  camera_model: pinhole"), "{text}");
        assert!(
            text.contains("cam1:\n  T_cn_cnm1:\n  - [ 1.0, 0.0, 0.0, -0.12 ]\n"),
            "{text}"
        );
        assert!(text.contains("cam_overlaps: [0]") && text.contains("/cam1/image_raw"));
        assert!(kalibr_rig_camchain(std::slice::from_ref(&a), &[t]).is_err());
        let k3 = camera(
            "opencv5",
            vec![530.0, 531.0, 320.5, 240.2, -0.2, 0.05, 0.0, 0.0, 0.01],
        );
        let err = kalibr_rig_camchain(&[a, k3], &[t]).unwrap_err();
        assert!(
            matches!(err, ExportError::NotRepresentable { .. }) && err.to_string().contains("k3"),
            "{err}"
        );
    }
}
