//! Rig (stereo / multi-camera) calibration on simulated rigs with known truth, a Monte Carlo
//! check of the predicted extrinsic sigmas, the input errors, and OpenCV's stereo pairs.

mod common;

use std::path::PathBuf;

use collinear_calib::{calibrate_rig, CalibError, RigCalibration, RigCameraStart, RigOptions};
use collinear_camera::{Camera, ImageSize};
use collinear_geom::transform::Rigid3;
use collinear_io::{
    CameraInfo, ImageObservations, ObservationSet, PointObservation, TargetField, TargetGeometry,
};
use collinear_sim::{simulate_planar, NoiseSpec, PlanarSpec};
use nalgebra::{Vector2, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const NOISE_PX: f64 = 0.3;

fn opencv5(params: [f64; 9]) -> Camera {
    Camera::new(
        common::OPENCV5,
        params.to_vec(),
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap()
}

/// Three different opencv5 cameras: camera 0 the shared test camera, camera 1 60 mm to its
/// right and toed in by ~3 degrees, camera 2 50 mm below it and tilted by ~2 degrees.
fn rig_truth() -> (Vec<Camera>, Vec<Rigid3>) {
    let cameras = vec![
        common::true_camera(),
        opencv5([740.0, 741.0, 640.0, 480.0, -0.18, 0.05, -2e-4, 3e-4, -0.005]),
        opencv5([780.0, 779.0, 630.0, 470.0, -0.22, 0.07, 1e-4, -2e-4, -0.01]),
    ];
    let cam_from_rig = vec![
        Rigid3::identity(),
        Rigid3::from_angle_axis(
            &Vector3::new(0.01, -0.05, 0.005),
            &Vector3::new(-60.0, 0.5, 1.0),
        ),
        Rigid3::from_angle_axis(
            &Vector3::new(0.035, 0.01, -0.01),
            &Vector3::new(0.4, -50.0, -0.8),
        ),
    ];
    (cameras, cam_from_rig)
}

/// A simulated rig capture: exact observations, frame of each image, the target.
struct RigCapture {
    exact: ObservationSet,
    frames: Vec<usize>,
    target: TargetField,
}

/// The board poses of a planar capture of camera 0 are the frames (rig = camera 0); every
/// camera projects the board's points itself, keeping those inside its image. An image with
/// fewer than 20 points is left out, so some frames are seen by one camera only.
fn simulate_rig(
    cameras: &[Camera],
    cam_from_rig: &[Rigid3],
    num_frames: usize,
    seed: u64,
) -> RigCapture {
    let exact = NoiseSpec {
        sigma_px: 0.0,
        ..NoiseSpec::default()
    };
    let sim = simulate_planar(&PlanarSpec {
        max_tilt_deg: 40.0,
        fill: (0.45, 0.7),
        ..PlanarSpec::chessboard_capture(cameras[0].clone(), exact, num_frames, seed)
    })
    .unwrap();
    let mut exact = ObservationSet {
        cameras: cameras
            .iter()
            .enumerate()
            .map(|(c, camera)| CameraInfo {
                name: format!("cam{c}"),
                image_size: camera.image_size,
            })
            .collect(),
        images: Vec::new(),
    };
    let mut frames = Vec::new();
    for (f, image) in sim.truth.images.iter().enumerate() {
        let rig_from_world = Rigid3::from(&image.cam_from_world);
        for (c, camera) in cameras.iter().enumerate() {
            let cam_from_world = cam_from_rig[c].compose(&rig_from_world);
            let (w, h) = (
                f64::from(camera.image_size.width),
                f64::from(camera.image_size.height),
            );
            let points: Vec<PointObservation> = sim
                .target
                .points
                .iter()
                .filter_map(|p| {
                    let p_in_cam = cam_from_world.apply(&Vector3::from(p.xyz));
                    if p_in_cam.z <= 0.0 {
                        return None;
                    }
                    let px = camera.project(&p_in_cam).ok()?;
                    let inside = px.x > 2.0 && px.y > 2.0 && px.x < w - 3.0 && px.y < h - 3.0;
                    inside.then_some(PointObservation {
                        id: p.id,
                        u: px.x,
                        v: px.y,
                        sigma_px: None,
                    })
                })
                .collect();
            if points.len() >= 20 {
                exact.images.push(ImageObservations {
                    name: format!("cam{c}_{f:02}"),
                    camera: c,
                    points,
                });
                frames.push(f);
            }
        }
    }
    RigCapture {
        exact,
        frames,
        target: sim.target,
    }
}

fn with_noise(exact: &ObservationSet, seed: u64) -> ObservationSet {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, NOISE_PX).unwrap();
    let mut obs = exact.clone();
    for image in &mut obs.images {
        for p in &mut image.points {
            p.u += normal.sample(&mut rng);
            p.v += normal.sample(&mut rng);
        }
    }
    obs
}

/// Asserts each of the 6 (angle-axis, translation) components of `estimate` is within `k`
/// predicted sigmas of `truth`; the rotation error is the angle-axis of truth^-1 estimate, the
/// first-order error of the estimated angle-axis for small rotations.
fn assert_pose_within(estimate: &Rigid3, truth: &Rigid3, sigmas: &[f64; 6], k: f64, what: &str) {
    let dr = (truth.inverse().compose(estimate)).angle_axis();
    let dt = estimate.translation - truth.translation;
    for i in 0..3 {
        assert!(
            dr[i].abs() < k * sigmas[i],
            "{what}: rotation component {i} off by {:.2e} rad, sigma {:.2e}",
            dr[i],
            sigmas[i]
        );
        assert!(
            dt[i].abs() < k * sigmas[3 + i],
            "{what}: translation component {i} off by {:.4}, sigma {:.4}",
            dt[i],
            sigmas[3 + i]
        );
    }
}

fn sigmas_of(covariance: &nalgebra::Matrix6<f64>) -> [f64; 6] {
    std::array::from_fn(|i| covariance[(i, i)].sqrt())
}

fn model_options(num_cameras: usize) -> RigOptions {
    RigOptions {
        cameras: vec![RigCameraStart::Model(common::OPENCV5); num_cameras],
        ..RigOptions::default()
    }
}

/// Three cameras in opencv5: every intrinsic, cam_from_rig and the camera 1 -> camera 2
/// transform within 4 predicted sigmas of the truth (each of 27 + 12 + 6 components; with
/// correct sigmas a 4-sigma miss has probability 6e-5 each, 3e-3 for all), sigma0 near 1 for
/// the 0.3 px noise given as sigma_px, and fixing the true intrinsics recovers cam_from_rig
/// with smaller sigmas.
#[test]
fn three_camera_rig_recovers_the_truth() {
    let (cameras, cam_from_rig) = rig_truth();
    let mut capture = simulate_rig(&cameras, &cam_from_rig, 12, 41);
    // Frame 0 without camera 2, frame 1 seen by camera 0 alone.
    let keep: Vec<bool> = capture
        .exact
        .images
        .iter()
        .zip(&capture.frames)
        .map(|(image, &f)| !((f == 0 && image.camera == 2) || (f == 1 && image.camera > 0)))
        .collect();
    let mut flags = keep.iter();
    capture.exact.images.retain(|_| *flags.next().unwrap());
    let mut flags = keep.iter();
    capture.frames.retain(|_| *flags.next().unwrap());
    let observations = with_noise(&capture.exact, 7);
    let options = RigOptions {
        sigma_px: Some(NOISE_PX),
        ..model_options(3)
    };
    let rig = calibrate_rig(&observations, &capture.frames, &capture.target, &options).unwrap();
    // sigma0 of m - n ~ 5000 degrees of freedom: +-1% is 1 standard deviation, 5% is far.
    assert!((rig.sigma0 - 1.0).abs() < 0.05, "sigma0 {}", rig.sigma0);
    assert!((rig.rms_px / (NOISE_PX * 2f64.sqrt()) - 1.0).abs() < 0.05);
    // The frames seen by fewer than three cameras stay in.
    assert_eq!(rig.frames[0].images.len(), 2);
    assert_eq!(rig.frames[1].images.len(), 1);
    assert_eq!(rig.frames.len(), 12);
    for (c, truth) in cameras.iter().enumerate() {
        let estimate = &rig.cameras[c];
        assert_eq!(estimate.model_name, "opencv5");
        for (i, name) in truth.model.param_names().iter().enumerate() {
            let err = estimate.camera.params[i] - truth.params[i];
            assert!(
                err.abs() < 4.0 * estimate.param_sigmas[i],
                "camera {c} {name}: error {err:.3e}, sigma {:.3e}",
                estimate.param_sigmas[i]
            );
        }
        assert!((estimate.rms_px / (NOISE_PX * 2f64.sqrt()) - 1.0).abs() < 0.1);
        if c > 0 {
            assert_pose_within(
                &estimate.cam_from_rig,
                &cam_from_rig[c],
                &estimate.cam_from_rig_sigmas,
                4.0,
                &format!("cam{c}_from_rig"),
            );
        }
    }
    let truth_2_from_1 = cam_from_rig[2].compose(&cam_from_rig[1].inverse());
    let sigmas = sigmas_of(&rig.cam_b_from_cam_a_covariance(1, 2).unwrap());
    assert_pose_within(
        &rig.cam_b_from_cam_a(1, 2).unwrap(),
        &truth_2_from_1,
        &sigmas,
        4.0,
        "cam2_from_cam1",
    );
    // cam_b_from_cam_a(0, b) is cam_from_rig of b, with its covariance.
    let direct = rig.cam_b_from_cam_a_covariance(0, 1).unwrap();
    assert!((direct - rig.cameras[1].cam_from_rig_covariance).amax() < 1e-9 * direct.amax());
    assert!(rig.cam_b_from_cam_a(0, 3).is_err());

    let fixed = RigOptions {
        cameras: cameras
            .iter()
            .map(|c| RigCameraStart::Camera(c.clone()))
            .collect(),
        fix_intrinsics: true,
        sigma_px: Some(NOISE_PX),
        ..RigOptions::default()
    };
    let held = calibrate_rig(&observations, &capture.frames, &capture.target, &fixed).unwrap();
    for c in 1..3 {
        assert_eq!(held.cameras[c].camera.params, cameras[c].params);
        assert!(held.cameras[c].param_sigmas.iter().all(|&s| s == 0.0));
        let s = &held.cameras[c].cam_from_rig_sigmas;
        assert_pose_within(
            &held.cameras[c].cam_from_rig,
            &cam_from_rig[c],
            s,
            4.0,
            "held",
        );
        // Holding the intrinsics can only shrink the extrinsics' uncertainty.
        for (held_sigma, joint_sigma) in s.iter().zip(&rig.cameras[c].cam_from_rig_sigmas) {
            assert!(*held_sigma <= joint_sigma * 1.0001);
        }
    }
}

/// The default path (psc per camera chooses each model and cleans): a stereo pair whose
/// extrinsics come out within 4 sigmas; the chosen models are reported.
#[test]
fn stereo_pair_with_psc_models() {
    let (_, cam_from_rig) = rig_truth();
    // Decentering and k3 large enough to be significant over 12 images (psc has no candidate
    // with fx != fy but without decentering, so the pixel affinity needs opencv5 to be chosen).
    let cameras = [
        opencv5([761.5, 760.0, 652.0, 471.0, -0.2, 0.06, -8e-4, 1.2e-3, -0.02]),
        opencv5([741.5, 740.0, 640.0, 480.0, -0.18, 0.05, 1e-3, -9e-4, -0.015]),
    ];
    let capture = simulate_rig(&cameras, &cam_from_rig[..2], 12, 5);
    let observations = with_noise(&capture.exact, 11);
    let rig = calibrate_rig(
        &observations,
        &capture.frames,
        &capture.target,
        &RigOptions::default(),
    )
    .unwrap();
    eprintln!(
        "models {} / {}, rms {:.3} px, sigma0 {:.3} (1 px a priori), baseline {:?}",
        rig.cameras[0].model_name,
        rig.cameras[1].model_name,
        rig.rms_px,
        rig.sigma0,
        rig.baseline(0, 1).unwrap()
    );
    assert!(rig.cameras.iter().all(|c| c.model_choice.is_some()));
    // No gross errors simulated: at most a rare false rejection (familywise alpha 0.001).
    assert!(rig.cameras.iter().map(|c| c.rejected.len()).sum::<usize>() <= 1);
    assert_pose_within(
        &rig.cameras[1].cam_from_rig,
        &cam_from_rig[1],
        &rig.cameras[1].cam_from_rig_sigmas,
        4.0,
        "cam1_from_rig",
    );
    let (baseline, sigma) = rig.baseline(0, 1).unwrap();
    assert!((baseline - cam_from_rig[1].translation.norm()).abs() < 4.0 * sigma);
}

fn rotation_angle_and_sigma(rig: &RigCalibration) -> (f64, f64) {
    let aa = rig.cam_b_from_cam_a(0, 1).unwrap().angle_axis();
    let covariance = rig.cam_b_from_cam_a_covariance(0, 1).unwrap();
    let g = aa.normalize();
    let variance = (g.transpose() * covariance.fixed_view::<3, 3>(0, 0) * g)[(0, 0)];
    (aa.norm(), variance.sqrt())
}

/// Monte Carlo over 60 noise draws of one stereo geometry: the empirical standard deviations of
/// the baseline length and of the rotation angle against the RMS predicted sigma. The sample
/// standard deviation of n Gaussian draws has a relative standard error of 1 / sqrt(2 (n - 1)):
/// 13% for n = 30, too close to a 25% tolerance (the first 30 draws here gave a baseline ratio
/// of 0.76, a 3% tail event; 120 draws gave 0.94 and 0.95), so n = 60 (9.2%), and 25% is 2.7
/// standard errors. The seeds are fixed, so the test is deterministic; a sigma wrong by a
/// factor 1.4 fails it.
#[test]
fn predicted_extrinsic_sigmas_match_monte_carlo() {
    let (cameras, cam_from_rig) = rig_truth();
    let capture = simulate_rig(&cameras[..2], &cam_from_rig[..2], 10, 23);
    let options = RigOptions {
        sigma_px: Some(NOISE_PX),
        ..model_options(2)
    };
    let draws = 60;
    let (mut baselines, mut angles) = (Vec::new(), Vec::new());
    let (mut baseline_var, mut angle_var) = (0.0, 0.0);
    for seed in 0..draws {
        let observations = with_noise(&capture.exact, 1000 + seed);
        let rig = calibrate_rig(&observations, &capture.frames, &capture.target, &options).unwrap();
        let (b, sb) = rig.baseline(0, 1).unwrap();
        let (a, sa) = rotation_angle_and_sigma(&rig);
        baselines.push(b);
        angles.push(a);
        baseline_var += sb * sb / draws as f64;
        angle_var += sa * sa / draws as f64;
    }
    let spread = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    };
    let (eb, ea) = (spread(&baselines), spread(&angles));
    let (pb, pa) = (baseline_var.sqrt(), angle_var.sqrt());
    eprintln!(
        "baseline: empirical {eb:.4} mm, predicted {pb:.4} mm (ratio {:.3}); angle: empirical {:.5} deg, predicted {:.5} deg (ratio {:.3})",
        eb / pb,
        ea.to_degrees(),
        pa.to_degrees(),
        ea / pa
    );
    assert!((eb / pb - 1.0).abs() < 0.25, "baseline ratio {}", eb / pb);
    assert!((ea / pa - 1.0).abs() < 0.25, "angle ratio {}", ea / pa);
}

#[test]
fn bad_input_is_a_clear_error() {
    let (cameras, cam_from_rig) = rig_truth();
    let capture = simulate_rig(&cameras[..2], &cam_from_rig[..2], 8, 5);
    let observations = with_noise(&capture.exact, 3);
    let options = model_options(2);
    let message = |r: Result<RigCalibration, CalibError>| match r {
        Ok(_) => panic!("accepted bad input"),
        Err(e) => e.to_string(),
    };
    let m = message(calibrate_rig(
        &observations,
        &capture.frames[1..],
        &capture.target,
        &options,
    ));
    assert!(m.contains("frame_of_image") && m.contains("images"), "{m}");

    // A camera without images.
    let mut lonely = observations.clone();
    lonely.cameras.push(CameraInfo {
        name: "spare".into(),
        image_size: cameras[0].image_size,
    });
    let m = message(calibrate_rig(
        &lonely,
        &capture.frames,
        &capture.target,
        &RigOptions::default(),
    ));
    assert!(
        m.contains("camera 2") && m.contains("spare") && m.contains("no image"),
        "{m}"
    );

    // Camera 1's frames renumbered so that none is shared with camera 0.
    let apart: Vec<usize> = capture
        .frames
        .iter()
        .zip(&observations.images)
        .map(|(&f, image)| if image.camera == 1 { f + 100 } else { f })
        .collect();
    let m = message(calibrate_rig(
        &observations,
        &apart,
        &capture.target,
        &options,
    ));
    assert!(
        m.contains("camera 1") && m.contains("shares no frame"),
        "{m}"
    );

    // Two of camera 1's images swapped between frames: those frames are inconsistent.
    let cam1: Vec<usize> = (0..observations.images.len())
        .filter(|&i| observations.images[i].camera == 1)
        .collect();
    let mut swapped = capture.frames.clone();
    swapped.swap(cam1[0], cam1[1]);
    let m = message(calibrate_rig(
        &observations,
        &swapped,
        &capture.target,
        &options,
    ));
    assert!(m.contains("inconsistent") && m.contains("frame"), "{m}");

    // Two images of one camera in one frame.
    let mut twice = capture.frames.clone();
    twice[cam1[1]] = twice[cam1[0]];
    let m = message(calibrate_rig(
        &observations,
        &twice,
        &capture.target,
        &options,
    ));
    assert!(m.contains("second image of camera 1"), "{m}");
}

/// OpenCV's left/right sample pairs (13 pairs, 9 x 6, square 1.0): detected here, calibrated as
/// a rig. Skipped when the shared data folder is absent.
#[test]
fn opencv_stereo_pairs() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/opencv_chessboard_stereo");
    if !dir.is_dir() {
        eprintln!("skipped: {} not found", dir.display());
        return;
    }
    let geometry = TargetGeometry::Chessboard {
        cols: 9,
        rows: 6,
        square: 1.0,
    };
    let target = collinear_sim::board_target(&geometry, "squares").unwrap();
    let mut observations = ObservationSet {
        cameras: Vec::new(),
        images: Vec::new(),
    };
    let mut frames = Vec::new();
    for (c, side) in ["left", "right"].iter().enumerate() {
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(side) && n.ends_with(".jpg"))
            .collect();
        names.sort();
        for name in names {
            let image = collinear_detect::load_gray(dir.join(&name)).unwrap();
            if observations.cameras.len() == c {
                observations.cameras.push(CameraInfo {
                    name: side.to_string(),
                    image_size: ImageSize {
                        width: image.width(),
                        height: image.height(),
                    },
                });
            }
            let Some(det) = collinear_detect::detect_chessboard(
                &image,
                9,
                6,
                &collinear_detect::ChessboardOptions::default(),
            )
            .unwrap() else {
                continue;
            };
            let corners: Vec<Vector2<f64>> = det.corners.clone();
            observations
                .images
                .push(collinear_detect::image_observations(
                    &name, c, &corners, None,
                ));
            frames.push(name[side.len()..side.len() + 2].parse::<usize>().unwrap());
        }
    }
    let rig = calibrate_rig(&observations, &frames, &target, &RigOptions::default()).unwrap();
    let (baseline, sigma) = rig.baseline(0, 1).unwrap();
    let (angle, angle_sigma) = rotation_angle_and_sigma(&rig);
    eprintln!(
        "models {} / {}, rms {:.3} / {:.3} px, baseline {baseline:.4} +- {sigma:.4} squares, rotation {:.3} +- {:.3} deg, T {:?}",
        rig.cameras[0].model_name,
        rig.cameras[1].model_name,
        rig.cameras[0].rms_px,
        rig.cameras[1].rms_px,
        angle.to_degrees(),
        angle_sigma.to_degrees(),
        rig.cam_b_from_cam_a(0, 1).unwrap().translation.as_slice()
    );
    assert_eq!(rig.frames.len(), 13);
    for c in &rig.cameras {
        assert!(c.rms_px < 0.3, "{}: rms {}", c.name, c.rms_px);
    }
    // bench/rig_vs_opencv.py on the same detections: 3.3268 squares for this default path
    // (brown-k2-p / opencv4), 3.3267 for collinear and for cv2.stereoCalibrate (flags 0) both
    // in opencv5, with a predicted sigma of 0.0015. 5 sigmas leave room for detector changes
    // that move the corners by a few hundredths of a pixel, not for a wrong rig.
    assert!(
        (sigma - 0.0015).abs() < 0.0005,
        "baseline sigma {sigma} (bench: 0.0015)"
    );
    assert!(
        (baseline - 3.3268).abs() < 5.0 * 0.0015,
        "baseline {baseline}"
    );
    assert!(
        (angle.to_degrees() - 0.479).abs() < 5.0 * 0.047,
        "angle {angle}"
    );
}
