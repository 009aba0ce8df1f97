//! The `collinear` binary as a user runs it: output, files, exit codes, and bad input.

mod common;

use common::{collinear, files_in, opencv_stereo, scratch, simulate_small_capture, stderr, stdout};

use std::path::{Path, PathBuf};

use collinear_io::{read_json, CalibrationResult, ObservationSet, SimulationTruth, TargetField};

#[test]
fn demo_calibrates_and_compares_with_the_truth() {
    let dir = scratch("demo");
    let out = collinear(&["demo", "-o", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for expected in [
        "simulated:",
        "rendered:",
        "models tried",
        "calibrated: psc mode",
        "projection difference",
    ] {
        assert!(text.contains(expected), "missing {expected:?} in\n{text}");
    }
    let files = files_in(&dir);
    assert_eq!(files.iter().filter(|f| f.ends_with(".png")).count(), 20);
    // The same outputs as `collinear calibrate` with images (opencv5 has k3, which Kalibr's
    // radtan lacks: camchain.yaml holds a fitted camera, and a note says so).
    for name in [
        "basalt.json",
        "camchain.yaml",
        "calibration.json",
        "camera.yml",
        "cameras.txt",
        "camera.cameramodel",
        "summary.txt",
        "report.html",
    ] {
        assert!(
            files.contains(&name.to_string()),
            "{name} missing: {files:?}"
        );
    }
    assert!(
        text.contains(&format!("report: {}", dir.join("report.html").display())),
        "{text}"
    );
    assert!(
        text.lines()
            .any(|l| l.starts_with("note: ") && l.contains("camchain.yaml") && l.contains("k3")),
        "{text}"
    );
    let result: CalibrationResult = read_json(&dir.join("calibration.json")).unwrap();
    let truth: SimulationTruth = read_json(&dir.join("truth.json")).unwrap();
    // psc chose its own model: compare projections. The rms length of the difference is
    // expected near sqrt(2) times the predicted per-coordinate projection uncertainty (plus the
    // renderer's and detector's small systematic error); 4 times that says the pipeline is off.
    assert_eq!(result.mode, "psc");
    let estimate = result.camera.to_camera().unwrap();
    let true_camera = truth.cameras[0].to_camera().unwrap();
    let diff =
        collinear_calib::projection_difference(&true_camera, &estimate, 32, 24, true).unwrap();
    let predicted = result.projection_uncertainty.as_ref().unwrap().rms_px;
    assert!(
        diff.rms_px < 4.0 * std::f64::consts::SQRT_2 * predicted,
        "projection difference to the truth {} px, predicted uncertainty {} px",
        diff.rms_px,
        predicted
    );
    // The corners come from the rendered images: sigma0 (relative to the 1 px the weights use
    // without a stated sigma) is the detector's per-coordinate error, a small fraction of a pixel.
    assert!(
        result.sigma0 > 0.0 && result.sigma0 < 0.1,
        "sigma0 {}",
        result.sigma0
    );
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
            "--images 0",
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
    // The default mode, psc, lists the models it tried and what it rejected. It may choose a
    // smaller model than opencv5 (here brown-k2-p: 7 parameters instead of 9, k3 insignificant);
    // dropping insignificant terms may raise the rms only marginally: at most 1%.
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
        psc.rms_px <= 1.01 * result.rms_px,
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

/// Unreadable images are reported and skipped; --all-required makes that an error; no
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
    let written = std::fs::read(&obs).unwrap();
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
    // --all-required: bad input, exit 2, naming the image; the earlier file is left as it was.
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("bogus.png"), "{}", stderr(&out));
    assert_eq!(std::fs::read(&obs).unwrap(), written);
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

const ALL_OUTPUTS: [&str; 8] = [
    "basalt.json",
    "calibration.json",
    "camchain.yaml",
    "camera.cameramodel",
    "camera.yml",
    "cameras.txt",
    "report.html",
    "summary.txt",
];

fn pngs_in(dir: &Path) -> Vec<String> {
    files_in(dir)
        .into_iter()
        .filter(|f| f.ends_with(".png"))
        .map(|f| dir.join(f).to_string_lossy().into_owned())
        .collect()
}

/// Renders `n` images of a 10x7 board seen by an opencv4 camera (Kalibr can hold it), 640x480.
fn rendered_capture(name: &str, n: usize) -> PathBuf {
    let dir = scratch(name);
    simulate_small_capture(&dir, 1, n, true);
    dir
}

/// Images in, every output out; then `report`, `compare` and `undistort` on those outputs.
#[test]
fn calibrate_images_then_report_compare_undistort() {
    let dir = rendered_capture("images-in", 8);
    let images = pngs_in(&dir);
    let target = dir.join("target.json");
    let out_dir = dir.join("out");
    let mut args = vec![
        "calibrate",
        "--mode",
        "joint",
        "--model",
        "opencv4",
        "--target",
        target.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(files_in(&out_dir), ALL_OUTPUTS);
    assert!(
        stderr(&out).contains("found the target in 8 of 8 images"),
        "{}",
        stderr(&out)
    );
    let result: CalibrationResult = read_json(&out_dir.join("calibration.json")).unwrap();
    assert_eq!(result.mode, "joint");
    assert_eq!(result.images.len(), 8);
    // The OpenCV export holds exactly the result's camera.
    let yaml = collinear_export::parse_opencv_yaml(
        &std::fs::read_to_string(out_dir.join("camera.yml")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        yaml.camera(None).unwrap(),
        result.camera.to_camera().unwrap()
    );
    assert_eq!(yaml.extrinsics.len(), 8);

    let report = dir.join("again.html");
    let out = collinear(&[
        "report",
        out_dir.join("calibration.json").to_str().unwrap(),
        "-o",
        report.to_str().unwrap(),
        "--images",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(std::fs::read_to_string(&report).unwrap().contains("<html"));

    // A camera against its own exports: no difference; against the truth: a small one.
    let map = dir.join("map.svg");
    let out = collinear(&[
        "compare",
        out_dir.join("calibration.json").to_str().unwrap(),
        out_dir.join("camera.cameramodel").to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let rms = |text: &str, row: &str| -> f64 {
        text.lines()
            .find(|l| l.starts_with(row))
            .and_then(|l| l.split_whitespace().nth(2))
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {row} row in\n{text}"))
    };
    assert_eq!(rms(&text, "whole image"), 0.0, "{text}");
    assert!(std::fs::read_to_string(&map).unwrap().contains("<svg"));
    let truth: SimulationTruth = read_json(&dir.join("truth.json")).unwrap();
    let truth_yaml = dir.join("truth.yml");
    let truth_result = CalibrationResult {
        camera: truth.cameras[0].clone(),
        ..Default::default()
    };
    std::fs::write(
        &truth_yaml,
        collinear_export::opencv_yaml(&truth_result).unwrap(),
    )
    .unwrap();
    let out = collinear(&[
        "compare",
        truth_yaml.to_str().unwrap(),
        out_dir.join("camera.yml").to_str().unwrap(),
        "--fit-rotation",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let (whole, inner) = (rms(&text, "whole image"), rms(&text, "inner 80%"));
    assert!(whole > 0.0 && whole < 0.5, "{text}");
    assert!(inner <= whole, "{text}");

    let undistorted = dir.join("undistorted");
    let out = collinear(&[
        "undistort",
        out_dir.join("camera.yml").to_str().unwrap(),
        &images[0],
        dir.join("missing.png").to_str().unwrap(),
        "-o",
        undistorted.to_str().unwrap(),
        "--alpha",
        "1",
    ]);
    // One image fails (named), the other is written with the same type and size.
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("missing.png"), "{}", stderr(&out));
    let name = Path::new(&images[0]).file_name().unwrap();
    let written = image::open(undistorted.join(name)).unwrap();
    assert_eq!((written.width(), written.height()), (640, 480));

    // Views of other projections: written at the image size; the focal length is chosen one
    // way only, and out-of-range fields of view are named.
    let camera = out_dir.join("camera.yml");
    let view = |extra: &[&str]| {
        let target = dir.join("view");
        let mut args = vec!["undistort", camera.to_str().unwrap(), &images[0], "-o"];
        args.push(target.to_str().unwrap());
        args.extend_from_slice(extra);
        (collinear(&args), target)
    };
    for projection in ["equirectangular", "cylindrical", "stereographic", "latlon"] {
        let (out, target) = view(&["--projection", projection, "--fov-deg", "100"]);
        assert!(out.status.success(), "{projection}: {}", stderr(&out));
        assert!(stdout(&out).contains(projection), "{}", stdout(&out));
        let written = image::open(target.join(name)).unwrap();
        assert_eq!((written.width(), written.height()), (640, 480));
    }
    for (extra, says) in [
        (
            &["--projection", "cylindrical", "--alpha", "0.5"][..],
            "--alpha",
        ),
        (&["--fov-deg", "180"][..], "--fov-deg 180"),
        (&["--projection", "fisheye"][..], "unknown projection"),
    ] {
        let (out, _) = view(extra);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(says), "{extra:?}: {}", stderr(&out));
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// mrcal's corners.vnl carries no image size: --image-size supplies it.
#[test]
fn calibrate_corners_vnl_needs_the_image_size() {
    let dir = rendered_capture("vnl", 6);
    let vnl = dir.join("corners.vnl");
    let mut args = vec![
        "detect",
        "--target",
        "chessboard:10x7:25mm",
        "--format",
        "vnl",
        "-o",
        vnl.to_str().unwrap(),
    ];
    let images = pngs_in(&dir);
    args.extend(images.iter().map(String::as_str));
    assert!(collinear(&args).status.success());
    let base = [
        "calibrate",
        "--mode",
        "joint",
        "--observations",
        vnl.to_str().unwrap(),
        "--target",
        "chessboard:10x7:25mm",
    ];
    let out_dir = dir.join("out");
    let mut args = base.to_vec();
    args.extend(["-o", out_dir.to_str().unwrap()]);
    let out = collinear(&args);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--image-size"), "{}", stderr(&out));
    assert!(!out_dir.exists());
    args.extend(["--image-size", "640x480", "--no-cross-validation"]);
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let result: CalibrationResult = read_json(&out_dir.join("calibration.json")).unwrap();
    assert_eq!(result.camera.image_size.width, 640);
    std::fs::remove_dir_all(dir).unwrap();
}

/// No target in any image, mixed sizes, a result file from a newer collinear, a missing output
/// parent: exit 2, a message naming the file and the fix, nothing written.
#[test]
fn calibrate_bad_input_writes_nothing() {
    let dir = scratch("calibrate-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let blank = dir.join("blank.png");
    image::GrayImage::from_pixel(320, 240, image::Luma([128]))
        .save(&blank)
        .unwrap();
    let small = dir.join("small.png");
    image::GrayImage::new(32, 32).save(&small).unwrap();
    let newer = dir.join("newer.json");
    std::fs::write(
        &newer,
        r#"{"format": "collinear-observations", "version": 99, "cameras": [], "images": []}"#,
    )
    .unwrap();
    let newer_result = dir.join("newer-result.json");
    std::fs::write(
        &newer_result,
        r#"{"format": "collinear-calibration", "version": 99}"#,
    )
    .unwrap();
    let r = newer_result.to_str().unwrap();
    let out_dir = dir.join("out");
    let o = out_dir.to_str().unwrap();
    let (b, s, n) = (
        blank.to_str().unwrap(),
        small.to_str().unwrap(),
        newer.to_str().unwrap(),
    );
    let spec = "chessboard:9x6:25mm";
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["calibrate", "--target", spec, "-o", o, b],
            vec!["no chessboard:9x6:25mm was found", "blank.png"],
        ),
        (
            vec!["calibrate", "--target", spec, "-o", o, b, s],
            vec!["mixed image sizes", "small.png"],
        ),
        (
            vec!["calibrate", "--target", spec, "-o", o, "--observations", n],
            vec!["newer.json", "newer", "upgrade"],
        ),
        (
            vec![
                "calibrate",
                "--target",
                spec,
                "-o",
                "/nonexistent-collinear/out",
                b,
            ],
            vec!["does not exist", "/nonexistent-collinear"],
        ),
        (
            vec!["calibrate", "--target", spec, "-o", o],
            vec!["IMAGES", "--observations"],
        ),
        (vec!["report", r], vec!["newer-result.json", "upgrade"]),
        (vec!["compare", r, r], vec!["newer-result.json", "upgrade"]),
    ];
    for (args, needles) in cases {
        let out = collinear(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        for needle in needles {
            assert!(
                stderr(&out).contains(needle),
                "{args:?}: {needle:?} not in {}",
                stderr(&out)
            );
        }
        assert!(!stderr(&out).contains("panicked"), "{args:?}");
        assert!(!out_dir.exists(), "{args:?} left an output folder");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// The README's command on OpenCV's 13 left images: every output, in about a second.
#[test]
fn calibrate_opencv_left_images_writes_every_output() {
    let Some(data) = opencv_stereo() else { return };
    let dir = scratch("left-images");
    let mut images: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path().to_string_lossy().into_owned())
        .filter(|p| p.contains("/left") && p.ends_with(".jpg"))
        .collect();
    images.sort();
    let mut args = vec![
        "calibrate",
        "--target",
        "chessboard:9x6:1",
        "-o",
        dir.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let start = std::time::Instant::now();
    let out = collinear(&args);
    let seconds = start.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}", stderr(&out));
    eprintln!("collinear calibrate on 13 left images: {seconds:.2} s");
    assert_eq!(files_in(&dir), ALL_OUTPUTS, "{}", stdout(&out));
    let result: CalibrationResult = read_json(&dir.join("calibration.json")).unwrap();
    assert_eq!(result.mode, "psc");
    assert!(!result.models_tried.is_empty() && result.cross_validation.is_some());
    // OpenCV's published K for these images (flags 0) is within a few pixels of psc's.
    let camera = collinear_export::read_camera_file(&dir.join("camera.yml"), None).unwrap();
    let reference = [532.80992189, 532.93346422, 342.4952186, 233.8879292];
    let l1: f64 = camera.params[..4]
        .iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .sum();
    assert!(l1 < 10.0, "{:?}", &camera.params[..4]);
    std::fs::remove_dir_all(dir).unwrap();
}
