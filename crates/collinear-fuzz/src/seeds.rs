//! Seeds written by collinear's own writers, so that they stay valid files as the formats
//! evolve. Hand-written seeds (formats without a writer) are files under `corpus/<target>/`.

use collinear_camera::Camera;
use collinear_io::{
    CalibratedImage, CalibrationResult, CameraRecord, ObservationSet, PoseRecord, RigCameraRecord,
    RigFrameRecord, RigImageRecord, RigPairRecord, RigResult,
};
use collinear_sim::{PlanarSpec, Simulation};

use crate::targets::camera;

/// Cameras of the lens families the writers cover.
fn cameras() -> Vec<Camera> {
    [
        ("pinhole", &[500.0, 501.0, 320.0, 240.0][..]),
        (
            "opencv5",
            &[500.0, 501.0, 319.5, 239.5, -0.2, 0.05, 1e-4, -2e-4, 0.01],
        ),
        (
            "opencv8",
            &[
                500.0, 501.0, 319.5, 239.5, -0.2, 0.05, 1e-4, -2e-4, 0.01, 0.1, -0.02, 0.003,
            ],
        ),
        (
            "kannala-brandt",
            &[300.0, 300.5, 320.1, 239.2, 0.012, 0.0026, -0.0058, 0.0012],
        ),
        ("double-sphere", &[300.0, 300.0, 320.0, 240.0, -0.2, 0.6]),
        ("eucm", &[300.0, 300.0, 320.0, 240.0, 0.6, 1.1]),
        (
            "mei",
            &[700.0, 700.0, 320.0, 240.0, 0.9, -0.1, 0.01, 1e-4, -1e-4],
        ),
    ]
    .iter()
    .filter_map(|(m, p)| camera(m, p))
    .collect()
}

/// A small simulated capture (3 views of a 4 x 3 chessboard), or None should the simulator
/// refuse (then the corpus files still seed the targets).
fn simulation() -> Option<Simulation> {
    let cam = camera(
        "opencv5",
        &[500.0, 501.0, 319.5, 239.5, -0.1, 0.01, 0.0, 0.0, 0.0],
    )?;
    let spec = PlanarSpec {
        board: collinear_io::TargetGeometry::Chessboard {
            cols: 4,
            rows: 3,
            square: 30.0,
        },
        ..PlanarSpec::chessboard_capture(cam, collinear_sim::NoiseSpec::default(), 3, 1)
    };
    collinear_sim::simulate_planar(&spec).ok()
}

fn observations() -> Option<ObservationSet> {
    simulation().map(|s| s.observations)
}

fn result_of(camera: &Camera) -> CalibrationResult {
    let sigmas = camera
        .model
        .param_names()
        .iter()
        .enumerate()
        .map(|(i, n)| (n.to_string(), (1e-3 * (i + 1) as f64).into()))
        .collect();
    let images = (0..3)
        .map(|i| CalibratedImage {
            name: format!("img_{i:03}.png"),
            cam_from_world: (i != 1).then_some(PoseRecord {
                angle_axis: [0.1 * f64::from(i), -0.2, 0.05],
                translation: [-100.0, 50.0 + f64::from(i), 800.0],
            }),
            num_points: 12,
            rms_px: 0.2,
            residuals: Vec::new(),
        })
        .collect();
    CalibrationResult {
        units: "mm".into(),
        camera: CameraRecord::from(camera),
        sigmas,
        sigma0: 0.98,
        redundancy: 30,
        rms_px: 0.19,
        images,
        mode: "psc".into(),
        ..Default::default()
    }
}

fn text(s: String) -> Vec<u8> {
    s.into_bytes()
}

pub fn observations_json() -> Vec<Vec<u8>> {
    observations()
        .map(|o| text(collinear_io::to_json_string(&o)))
        .into_iter()
        .collect()
}

pub fn target_json() -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = simulation()
        .map(|s| text(collinear_io::to_json_string(&s.target)))
        .into_iter()
        .collect();
    for spec in ["acircles:4x5:20mm", "charuco:4x3:40mm:20mm:DICT_4X4_50"] {
        if let Ok((g, units)) = collinear_io::parse_target_spec(spec) {
            if let Ok(t) = collinear_sim::board_target(&g, &units) {
                out.push(text(collinear_io::to_json_string(&t)));
            }
        }
    }
    out
}

pub fn truth_json() -> Vec<Vec<u8>> {
    simulation()
        .map(|s| text(collinear_io::to_json_string(&s.truth)))
        .into_iter()
        .collect()
}

pub fn calibration_json() -> Vec<Vec<u8>> {
    cameras()
        .iter()
        .take(3)
        .map(|c| text(collinear_io::to_json_string(&result_of(c))))
        .collect()
}

pub fn rig_json() -> Vec<Vec<u8>> {
    let cams = cameras();
    let record = |i: usize, c: &Camera| RigCameraRecord {
        name: format!("cam{i}"),
        camera: CameraRecord::from(c),
        cam_from_rig: PoseRecord {
            angle_axis: [0.0, 0.01 * i as f64, 0.0],
            translation: [-100.0 * i as f64, 0.0, 0.0],
        },
        cam_from_rig_covariance: vec![0.0; 36],
        num_images: 2,
        num_points: 24,
        rms_px: 0.2,
        ..Default::default()
    };
    let rig = RigResult {
        units: "mm".into(),
        target: "chessboard:4x3:30mm".into(),
        mode: "psc".into(),
        cameras: cams
            .iter()
            .take(2)
            .enumerate()
            .map(|(i, c)| record(i, c))
            .collect(),
        frames: vec![RigFrameRecord {
            key: "01".into(),
            ..Default::default()
        }],
        images: vec![RigImageRecord {
            name: "cam0-01.png".into(),
            ..Default::default()
        }],
        rms_px: 0.2,
        sigma0: 1.0,
        redundancy: 20,
        pairs: vec![RigPairRecord::default()],
    };
    vec![text(collinear_io::to_json_string(&rig))]
}

pub fn observations_csv() -> Vec<Vec<u8>> {
    observations()
        .map(|o| text(collinear_io::observation_csv_text(&o)))
        .into_iter()
        .collect()
}

pub fn corners_vnl() -> Vec<Vec<u8>> {
    observations()
        .map(|o| text(collinear_io::corners_vnl_text(&o, 3, 2)))
        .into_iter()
        .collect()
}

pub fn opencv_yaml() -> Vec<Vec<u8>> {
    cameras()
        .iter()
        .filter_map(|c| collinear_export::opencv_yaml(&result_of(c)).ok())
        .map(text)
        .collect()
}

pub fn opencv_points_yaml() -> Vec<Vec<u8>> {
    observations()
        .and_then(|o| collinear_export::opencv_points_yaml(&o, Some((4, 3))).ok())
        .map(text)
        .into_iter()
        .collect()
}

pub fn mrcal() -> Vec<Vec<u8>> {
    cameras()
        .iter()
        .filter_map(|c| collinear_export::mrcal_cameramodel(c).ok())
        .map(text)
        .collect()
}

pub fn basalt() -> Vec<Vec<u8>> {
    cameras()
        .iter()
        .filter_map(|c| collinear_export::basalt_calibration(c).ok())
        .map(text)
        .collect()
}

pub fn colmap() -> Vec<Vec<u8>> {
    cameras()
        .iter()
        .enumerate()
        .filter_map(|(i, c)| collinear_export::colmap_camera_line(c, i as u32 + 1).ok())
        .map(text)
        .collect()
}

/// Every kind `read_camera_file` tells apart by content.
pub fn camera_files() -> Vec<Vec<u8>> {
    let mut out = calibration_json();
    out.truncate(1);
    out.extend(mrcal().into_iter().take(1));
    out.extend(basalt().into_iter().take(1));
    out.extend(opencv_yaml().into_iter().take(2));
    out
}

pub fn bal() -> Vec<Vec<u8>> {
    use collinear_solve::bal::{BalObservation, BalProblem};
    use nalgebra::{Vector2, Vector3};
    let problem = BalProblem {
        cameras: vec![
            [0.01, -0.02, 0.003, 0.1, -0.2, -5.0, 500.0, -1e-7, 1e-13],
            [0.02, 0.01, -0.004, -0.1, 0.2, -5.5, 480.0, 2e-7, -1e-13],
        ],
        points: (0..4)
            .map(|i| Vector3::new(0.3 * f64::from(i), -0.2, 0.1 * f64::from(i)))
            .collect(),
        observations: (0..8)
            .map(|k| BalObservation {
                camera: k % 2,
                point: k / 2,
                xy: Vector2::new(10.0 * k as f64 - 30.0, 5.0 - k as f64),
            })
            .collect(),
    };
    vec![text(problem.to_text())]
}

/// Small grey, RGB, 16-bit and alpha images in one format.
pub fn images(format: image::ImageFormat) -> Vec<Vec<u8>> {
    use image::{DynamicImage, ImageBuffer, Luma, Rgb, Rgba};
    let (w, h) = (12u32, 8u32);
    let grey = ImageBuffer::from_fn(w, h, |x, y| Luma([(x * 20 + y * 7) as u8]));
    let rgb = ImageBuffer::from_fn(w, h, |x, y| Rgb([(x * 20) as u8, (y * 30) as u8, 128]));
    let rgba = ImageBuffer::from_fn(w, h, |x, y| Rgba([(x * 20) as u8, (y * 30) as u8, 9, 200]));
    let grey16 = ImageBuffer::from_fn(w, h, |x, y| Luma([(x * 5000 + y * 300) as u16]));
    let all = [
        DynamicImage::ImageLuma8(grey),
        DynamicImage::ImageRgb8(rgb),
        DynamicImage::ImageRgba8(rgba),
        DynamicImage::ImageLuma16(grey16),
    ];
    all.iter()
        .filter_map(|img| {
            let mut bytes = std::io::Cursor::new(Vec::new());
            img.write_to(&mut bytes, format).ok()?;
            Some(bytes.into_inner())
        })
        .collect()
}
