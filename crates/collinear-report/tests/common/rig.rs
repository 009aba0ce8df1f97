//! A rig result built from known truth (camera centres, rotations, board poses), written the
//! way `collinear calibrate --rig` writes `rig.json`, so the rig report can be checked against
//! the geometry it must draw.

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::rotation::{matrix_to_angle_axis, rx, ry};
use collinear_geom::transform::Rigid3;
use collinear_io::{
    CameraRecord, PoseRecord, RigCameraRecord, RigFrameRecord, RigImageRecord, RigPairRecord,
    RigRejectedRecord, RigResult,
};
use nalgebra::{Matrix3, Vector3};

/// Baseline sigma and rotation-angle sigma written into every pair, mm and degrees.
pub const BASELINE_SIGMA: f64 = 0.05;
pub const ANGLE_SIGMA_DEG: f64 = 0.01;

/// Camera centres in the rig frame (camera 0's), mm, and their `cam_from_rig` rotations.
pub fn truth(k: usize) -> (Vector3<f64>, Matrix3<f64>) {
    match k {
        0 => (Vector3::zeros(), Matrix3::identity()),
        1 => (Vector3::new(120.0, 0.0, 0.0), ry(3f64.to_radians())),
        _ => (
            Vector3::new(60.0, -40.0, 15.0),
            rx(5f64.to_radians()) * ry(-10f64.to_radians()),
        ),
    }
}

fn camera(k: usize) -> Camera {
    let size = ImageSize {
        width: 1280,
        height: 960,
    };
    match k {
        0 => Camera::new(
            LensModel::Brown {
                radial: 3,
                decentering: true,
                affinity: false,
            },
            vec![760.0, 652.0, 471.0, -0.2, 0.06, -0.02, 1.2e-3, -8e-4],
            size,
        ),
        1 => Camera::new(
            LensModel::from_name("opencv8").unwrap(),
            vec![
                905.0, 903.0, 633.0, 488.0, -0.28, 0.09, 3e-4, -2e-4, -0.01, 0.0, 0.0, 0.0,
            ][..LensModel::from_name("opencv8").unwrap().num_params()]
                .to_vec(),
            size,
        ),
        _ => Camera::new(
            LensModel::from_name("kannala-brandt").unwrap(),
            {
                let model = LensModel::from_name("kannala-brandt").unwrap();
                let mut p = vec![0.0; model.num_params()];
                for i in model.focal_indices() {
                    p[i] = 420.0;
                }
                let pp = model.principal_point_indices();
                p[pp[0]] = 640.0;
                p[pp[1]] = 480.0;
                p[model.distortion_indices()[0]] = 0.02;
                p
            },
            size,
        ),
    }
    .unwrap()
}

/// The board poses (`rig_from_world`) of the frames: a 9 x 6 chessboard of 30 mm squares
/// (240 x 150 mm) centred 700-1100 mm in front of the rig, tilted.
pub fn board_pose(f: usize) -> Rigid3 {
    let t = f as f64;
    let rotation =
        ry((25.0 * (t * 1.3).sin()).to_radians()) * rx((20.0 * (t * 0.7).cos()).to_radians());
    let centre = Vector3::new(-200.0 + 80.0 * t, 30.0 * (t * 2.1).sin(), 700.0 + 80.0 * t);
    Rigid3::new(rotation, centre - rotation * Vector3::new(120.0, 75.0, 0.0))
}

pub const NUM_FRAMES: usize = 6;

/// A rig of `n` cameras (2 or 3); camera 1 is called `camera_1_name` (user input the report
/// must escape). Frame "03" of camera 0 has an RMS far above the rest; an extra frame "99" was
/// seen by camera 0 alone and left out.
pub fn rig(n: usize, camera_1_name: &str) -> RigResult {
    let names = ["left", camera_1_name, "top"];
    let mut cameras = Vec::new();
    let mut images = Vec::new();
    for k in 0..n {
        let cam = camera(k);
        let (centre, rotation) = truth(k);
        let pose = Rigid3::new(rotation, -(rotation * centre));
        let sigmas = cam
            .model
            .param_names()
            .iter()
            .zip(&cam.params)
            .map(|(name, v)| (name.to_string(), (1e-3 * v.abs() + 1e-5).into()))
            .collect();
        let sd = if k == 0 {
            [0.0; 6]
        } else {
            [2e-4, 3e-4, 1e-4, 0.04, 0.03, 0.06]
        };
        let mut covariance = vec![0.0; 36];
        for i in 0..6 {
            covariance[i * 7] = sd[i] * sd[i];
        }
        let mut rms_sum = 0.0;
        for f in 0..NUM_FRAMES {
            let rms = if k == 0 && f == 3 {
                1.4
            } else {
                0.2 + 0.03 * k as f64 + 0.02 * f as f64
            };
            rms_sum += rms * rms;
            images.push(RigImageRecord {
                name: format!("{}{:02}.png", names[k], f + 1),
                camera: k,
                frame: format!("{:02}", f + 1),
                num_points: 54,
                rms_px: rms,
            });
        }
        cameras.push(RigCameraRecord {
            name: names[k].to_string(),
            camera: CameraRecord::from(&cam),
            sigmas,
            cam_from_rig: PoseRecord::from(&pose),
            cam_from_rig_sigmas: sd,
            cam_from_rig_covariance: covariance,
            num_images: NUM_FRAMES,
            num_points: 54 * NUM_FRAMES,
            rms_px: (rms_sum / NUM_FRAMES as f64).sqrt(),
            rejected: if k == 0 {
                vec![RigRejectedRecord {
                    image: format!("{}01.png", names[1]),
                    id: 17,
                    observed_px: [412.5, 300.25],
                    residual_px: [6.0, -8.0],
                    test_value: 52.0,
                }]
            } else {
                Vec::new()
            },
            model_choice: if k == 0 {
                "smallest BIC of the models tried; radial test passed".to_string()
            } else {
                String::new()
            },
        });
    }
    images.push(RigImageRecord {
        name: "left99.png".into(),
        camera: 0,
        frame: "99".into(),
        num_points: 0,
        rms_px: 0.0,
    });
    let frames = (0..NUM_FRAMES)
        .map(|f| RigFrameRecord {
            key: format!("{:02}", f + 1),
            rig_from_world: PoseRecord::from(&board_pose(f)),
            images: (0..n)
                .map(|k| format!("{}{:02}.png", names[k], f + 1))
                .collect(),
        })
        .collect();
    let pairs = (1..n)
        .map(|b| {
            let (centre, rotation) = truth(b);
            let t = -(rotation * centre);
            let mut covariance = vec![0.0; 36];
            for (i, s) in cameras[b].cam_from_rig_sigmas.iter().enumerate() {
                covariance[i * 7] = s * s;
            }
            RigPairRecord {
                cameras: [0, b],
                rotation: {
                    let r = rotation.transpose();
                    let mut a = [0.0; 9];
                    // Row-major: the transpose's column-major storage.
                    a.copy_from_slice(r.as_slice());
                    a
                },
                translation: [t.x, t.y, t.z],
                covariance,
                baseline: t.norm(),
                baseline_sigma: BASELINE_SIGMA,
                rotation_deg: matrix_to_angle_axis(&rotation).norm().to_degrees(),
                rotation_sigma_deg: ANGLE_SIGMA_DEG,
            }
        })
        .collect();
    let total: f64 = cameras.iter().map(|c| c.rms_px * c.rms_px).sum();
    RigResult {
        units: "mm".into(),
        target: "chessboard:9x6:30mm".into(),
        mode: "psc".into(),
        rms_px: (total / n as f64).sqrt(),
        sigma0: 0.9,
        redundancy: 54 * NUM_FRAMES * n * 2 - 100,
        cameras,
        frames,
        images,
        pairs,
    }
}
