//! The `collinear` binary as a user runs it: output, files, exit codes, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use collinear_io::{read_json, CalibrationResult, ObservationSet, SimulationTruth, TargetField};

fn collinear(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_collinear"))
        .args(args)
        .output()
        .expect("the collinear binary runs")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("collinear-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

#[test]
fn demo_calibrates_and_compares_with_the_truth() {
    let dir = scratch("demo");
    let out = collinear(&["demo", "-o", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for expected in [
        "simulated:",
        "rendered:",
        "calibrated:",
        "err/sigma",
        "projection difference",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }
    let files = files_in(&dir);
    assert_eq!(files.iter().filter(|f| f.ends_with(".png")).count(), 20);
    let result: CalibrationResult = read_json(&dir.join("calibration.json")).unwrap();
    let truth: SimulationTruth = read_json(&dir.join("truth.json")).unwrap();
    assert_eq!(result.camera.model, truth.cameras[0].model);
    // The corners come from the rendered images; against the 1 px a priori sigma, sigma0 is the
    // detector's per-coordinate error, which must be a small fraction of a pixel.
    assert!(
        result.sigma0 > 0.0 && result.sigma0 < 0.1,
        "sigma0 {}",
        result.sigma0
    );
    assert!(files.contains(&"detections.json".to_string()));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn simulate_planar_writes_files_and_its_spec_reproduces_it() {
    let dir = scratch("planar");
    let d = dir.to_str().unwrap();
    let out = collinear(&[
        "simulate",
        "planar",
        "-o",
        d,
        "--images",
        "4",
        "--width",
        "400",
        "--height",
        "300",
        "--board",
        "circles:6x4:30:8",
        "--render",
        "--outliers",
        "0.05",
        "--warp",
        "0.5,0.2",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        files_in(&dir),
        [
            "img_000.png",
            "img_001.png",
            "img_002.png",
            "img_003.png",
            "observations.json",
            "spec.json",
            "target.json",
            "truth.json"
        ]
    );
    let image = image::open(dir.join("img_000.png")).unwrap();
    assert_eq!((image.width(), image.height()), (400, 300));
    let first: ObservationSet = read_json(&dir.join("observations.json")).unwrap();
    let target: TargetField = read_json(&dir.join("target.json")).unwrap();
    assert_eq!(target.points.len(), 24);

    let again = scratch("planar-again");
    let spec = dir.join("spec.json");
    let out = collinear(&[
        "simulate",
        "planar",
        "-o",
        again.to_str().unwrap(),
        "--spec",
        spec.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let second: ObservationSet = read_json(&again.join("observations.json")).unwrap();
    assert_eq!(first, second);
    std::fs::remove_dir_all(dir).unwrap();
    std::fs::remove_dir_all(again).unwrap();
}

#[test]
fn simulate_network_writes_control_and_check_points() {
    let dir = scratch("network");
    let out = collinear(&[
        "simulate",
        "network",
        "-o",
        dir.to_str().unwrap(),
        "--stations",
        "6",
        "--points",
        "60",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let target: TargetField = read_json(&dir.join("target.json")).unwrap();
    let controls = target
        .points
        .iter()
        .filter(|p| p.role == collinear_io::PointRole::Control)
        .count();
    assert_eq!(controls, 8);
    let obs: ObservationSet = read_json(&dir.join("observations.json")).unwrap();
    assert_eq!(obs.images.len(), 6);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn models_lists_names_and_parameters() {
    let out = collinear(&["models"]);
    assert!(out.status.success());
    let text = stdout(&out);
    assert!(text.contains("opencv14") && text.contains("kannala-brandt") && text.contains("tau_x"));
}

#[test]
fn help_explains_the_conventions() {
    let out = collinear(&["--help"]);
    assert!(out.status.success());
    let text = stdout(&out);
    assert!(text.contains("demo") && text.contains("simulate") && text.contains("top-left pixel"));
}

/// Each bad input: exit code 2, a message that names the problem, and no output folder.
#[test]
fn bad_input_fails_clearly_without_partial_output() {
    let dir = scratch("bad");
    let d = dir.to_str().unwrap();
    let bad_spec =
        std::env::temp_dir().join(format!("collinear-bad-spec-{}.json", std::process::id()));
    std::fs::write(&bad_spec, "{\n  \"camera\": 3,\n").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["simulate", "planar", "-o", d, "--model", "nope"],
            "nope",
        ),
        (
            vec!["simulate", "planar", "-o", d, "--params", "zz=1"],
            "zz",
        ),
        (
            vec!["simulate", "planar", "-o", d, "--params", "fx=-3"],
            "fx",
        ),
        (
            vec!["simulate", "planar", "-o", d, "--board", "hexagons:3x3:1"],
            "chessboard:COLSxROWS",
        ),
        (
            vec!["simulate", "planar", "-o", d, "--images", "0"],
            "num_images",
        ),
        (
            vec![
                "simulate",
                "planar",
                "-o",
                d,
                "--spec",
                bad_spec.to_str().unwrap(),
            ],
            ":2:",
        ),
        (
            vec![
                "simulate",
                "planar",
                "-o",
                "/nonexistent-collinear/deeper/out",
            ],
            "does not exist",
        ),
        (vec!["demo", "--model", "opencv99"], "opencv99"),
    ];
    for (args, needle) in cases {
        let out = collinear(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
        assert!(!stderr(&out).contains("panicked"), "{args:?}");
        assert!(!dir.exists(), "{args:?} left an output folder");
    }
    std::fs::remove_file(bad_spec).unwrap();
}

fn opencv_stereo() -> Option<PathBuf> {
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/opencv_chessboard_stereo");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: {} is absent", dir.display());
        None
    }
}

/// The README's real-data workflow on OpenCV's 13 left images: every board found, and a
/// calibration that agrees with OpenCV's published one (modules/python/test/test_calibration.py,
/// REFERENCE_VALUES.md) to OpenCV's own regression tolerance (L1 of fx, fy, cx, cy < 10 px),
/// with a reprojection RMS no worse than OpenCV's 0.196 px.
#[test]
fn detect_then_calibrate_opencv_left_images() {
    let Some(data) = opencv_stereo() else { return };
    let dir = scratch("left");
    std::fs::create_dir_all(&dir).unwrap();
    let mut images: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path().to_string_lossy().into_owned())
        .filter(|p| p.contains("/left") && p.ends_with(".jpg"))
        .collect();
    images.sort();
    assert_eq!(images.len(), 13);
    let obs = dir.join("obs.json");
    let target = dir.join("target.json");
    let mut args = vec![
        "detect",
        "--target",
        "chessboard:9x6:25mm",
        "-o",
        obs.to_str().unwrap(),
        "--write-target",
        target.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("found the target in 13 of 13 images"));
    let out = collinear(&[
        "calibrate",
        "--mode",
        "joint",
        "--observations",
        obs.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "-o",
        dir.join("calib").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let result: CalibrationResult = read_json(&dir.join("calib/calibration.json")).unwrap();
    let camera = result.camera.to_camera().unwrap();
    let reference = [532.80992189, 532.93346422, 342.4952186, 233.8879292];
    let l1: f64 = camera.params[..4]
        .iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .sum();
    assert!(
        l1 < 10.0,
        "K differs from OpenCV's by {l1} px (L1): {:?}",
        &camera.params[..4]
    );
    assert!(result.rms_px <= 0.196, "rms {}", result.rms_px);
    // OpenCV's mode with flags 0 has the same model and, with uniform weights, the same cost:
    // the same optimum.
    let out = collinear(&[
        "calibrate",
        "--observations",
        obs.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "--mode",
        "opencv",
        "--flags",
        "0",
        "-o",
        dir.join("ocv").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let opencv: CalibrationResult = read_json(&dir.join("ocv/calibration.json")).unwrap();
    // The default mode, psc, lists the models it tried and what it rejected, and fits at least
    // as well per point as the fixed OpenCV model on the points it kept.
    let out = collinear(&[
        "calibrate",
        "--observations",
        obs.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "-o",
        dir.join("psc").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("models tried")
            && text.contains("<- chosen")
            && text.contains("data snooping"),
        "{text}"
    );
    let psc: CalibrationResult = read_json(&dir.join("psc/calibration.json")).unwrap();
    assert!(
        psc.rms_px <= result.rms_px,
        "psc rms {} vs {}",
        psc.rms_px,
        result.rms_px
    );
    assert!(
        (opencv.rms_px / result.rms_px - 1.0).abs() < 1e-9,
        "{} vs {}",
        opencv.rms_px,
        result.rms_px
    );
    std::fs::remove_dir_all(dir).unwrap();
}

/// Rendered images with known truth through detect and calibrate: the true intrinsics within 4
/// predicted standard deviations.
#[test]
fn detect_then_calibrate_rendered_images_recovers_the_truth() {
    let dir = scratch("rendered");
    let d = dir.to_str().unwrap();
    let out = collinear(&[
        "simulate",
        "planar",
        "-o",
        d,
        "--render",
        "--images",
        "12",
        "--width",
        "800",
        "--height",
        "600",
        "--blur-px",
        "0.6",
        "--image-noise",
        "1.5",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let mut images: Vec<String> = files_in(&dir)
        .into_iter()
        .filter(|f| f.ends_with(".png"))
        .map(|f| dir.join(f).to_string_lossy().into_owned())
        .collect();
    images.sort();
    let obs = dir.join("detected.json");
    let mut args = vec![
        "detect",
        "--target",
        "chessboard:10x7:25mm",
        "-o",
        obs.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let target = dir.join("target.json");
    let out = collinear(&[
        "calibrate",
        "--mode",
        "joint",
        "--observations",
        obs.to_str().unwrap(),
        "--target",
        target.to_str().unwrap(),
        "-o",
        dir.join("calib").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let result: CalibrationResult = read_json(&dir.join("calib/calibration.json")).unwrap();
    let truth: SimulationTruth = read_json(&dir.join("truth.json")).unwrap();
    let (estimate, true_camera) = (
        result.camera.to_camera().unwrap(),
        truth.cameras[0].to_camera().unwrap(),
    );
    for (i, name) in estimate.model.param_names().iter().enumerate() {
        let sigma = result.sigmas[*name].as_f64().unwrap();
        let err = estimate.params[i] - true_camera.params[i];
        assert!(
            err.abs() < 4.0 * sigma,
            "{name}: error {err}, sigma {sigma}"
        );
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Unreadable images are reported and skipped; --all-required makes that an exit code; no
/// target anywhere, or mixed sizes, is an error with no output file.
#[test]
fn detect_reports_bad_images_and_writes_nothing_when_nothing_is_found() {
    let Some(data) = opencv_stereo() else { return };
    let dir = scratch("detect-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let bogus = dir.join("bogus.png");
    std::fs::write(&bogus, "not an image").unwrap();
    let good = data.join("left01.jpg");
    let obs = dir.join("obs.json");
    let (g, b, o) = (
        good.to_str().unwrap(),
        bogus.to_str().unwrap(),
        obs.to_str().unwrap(),
    );
    let out = collinear(&["detect", "--target", "chessboard:9x6:25mm", "-o", o, g, b]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("bogus.png"), "{}", stderr(&out));
    let out = collinear(&[
        "detect",
        "--target",
        "chessboard:9x6:25mm",
        "-o",
        o,
        "--all-required",
        g,
        b,
    ]);
    assert_eq!(out.status.code(), Some(1));
    std::fs::remove_file(&obs).unwrap();
    let out = collinear(&["detect", "--target", "chessboard:7x5:25mm", "-o", o, g]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("no chessboard:7x5:25mm was found"),
        "{}",
        stderr(&out)
    );
    assert!(!obs.exists());
    let small = dir.join("small.png");
    image::GrayImage::new(32, 32).save(&small).unwrap();
    let out = collinear(&[
        "detect",
        "--target",
        "chessboard:9x6:25mm",
        "-o",
        o,
        g,
        small.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("mixed image sizes"),
        "{}",
        stderr(&out)
    );
    assert!(!obs.exists());
    let out = collinear(&[
        "calibrate",
        "--observations",
        dir.join("missing.json").to_str().unwrap(),
        "--target",
        "chessboard:9x6:25mm",
        "-o",
        dir.join("c").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("missing.json"));
    std::fs::remove_dir_all(dir).unwrap();
}

/// Kalibr's AprilGrid on a real EuRoC image, and mrcal's vnl output of a chessboard detection.
#[test]
fn detect_aprilgrid_and_write_vnl() {
    let Some(data) = opencv_stereo() else { return };
    let dir = scratch("april");
    std::fs::create_dir_all(&dir).unwrap();
    let euroc = data.join("../aprilgrid_rs_testimages/tests/data/EuRoC.png");
    if euroc.exists() {
        let obs = dir.join("april.json");
        let target = dir.join("april-target.json");
        let out = collinear(&[
            "detect",
            "--target",
            "aprilgrid:6x6:88mm:0.3",
            "-o",
            obs.to_str().unwrap(),
            "--write-target",
            target.to_str().unwrap(),
            euroc.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let found: ObservationSet = read_json(&obs).unwrap();
        // All 36 tags are decoded and every corner refined in this image.
        assert_eq!(found.images[0].points.len(), 144);
        let target: TargetField = read_json(&target).unwrap();
        assert_eq!(target.points.len(), 144);
    }
    let vnl = dir.join("corners.vnl");
    let left = data.join("left01.jpg");
    let out = collinear(&[
        "detect",
        "--target",
        "chessboard:9x6:25mm",
        "--format",
        "vnl",
        "-o",
        vnl.to_str().unwrap(),
        left.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let options = collinear_io::VnlOptions {
        cols: 9,
        rows: 6,
        base_sigma_px: 1.0,
        image_size: collinear_camera::ImageSize {
            width: 640,
            height: 480,
        },
    };
    let back = collinear_io::read_corners_vnl(&vnl, &options).unwrap();
    assert_eq!(back.images[0].points.len(), 54);
    std::fs::remove_dir_all(dir).unwrap();
}
