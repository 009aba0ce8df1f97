//! `collinear calibrate` on the observation formats of other tools (OpenCV FileStorage, CSV)
//! and on 3D target fields (the network route), as a user runs it.

mod common;

use common::{collinear, s, scratch_dir as scratch, shared_data, stderr, stdout};

use std::path::{Path, PathBuf};
use std::process::Output;

use collinear_io::{
    observation_csv_text, read_json, write_json, CalibrationResult, ObservationSet, PointRole,
    SimulationTruth, TargetField,
};

/// A simulated planar capture (6 views of a 9 x 6 board, 640 x 480).
fn planar(dir: &Path) -> ObservationSet {
    let out = collinear(&[
        "simulate",
        "planar",
        "-o",
        s(dir),
        "--images",
        "6",
        "--width",
        "640",
        "--height",
        "480",
        "--board",
        "chessboard:9x6:25",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    read_json(&dir.join("observations.json")).unwrap()
}

fn calibrate_opencv(observations: &Path, extra: &[&str], out: &Path) -> Output {
    let mut args = vec![
        "calibrate",
        "--mode",
        "opencv",
        "--no-cross-validation",
        "--target",
        "chessboard:9x6:25",
        "--observations",
        s(observations),
        "-o",
        s(out),
    ];
    args.extend(extra);
    collinear(&args)
}

/// The same corners as collinear JSON, as OpenCV's calibration-sample YAML (image size and
/// board in the file) and as CSV (both variants, size from --image-size) give the same camera:
/// every reader hands calibrate the same numbers.
#[test]
fn opencv_yaml_and_csv_observations_calibrate_like_json() {
    let dir = scratch("formats");
    let sim = dir.join("sim");
    let set = planar(&sim);
    let reference = dir.join("from-json");
    let out = calibrate_opencv(&sim.join("observations.json"), &[], &reference);
    assert!(out.status.success(), "{}", stderr(&out));
    let expected: CalibrationResult = read_json(&reference.join("calibration.json")).unwrap();

    let yaml = dir.join("points.yml");
    std::fs::write(
        &yaml,
        collinear_export::opencv_points_yaml(&set, Some((9, 6))).unwrap(),
    )
    .unwrap();
    let csv = dir.join("points.csv");
    std::fs::write(&csv, observation_csv_text(&set)).unwrap();
    // The board-order variant: no id column (the simulation sees every corner of every view).
    let ordered = dir.join("ordered.csv");
    let mut text = String::from("image,u,v\n");
    for image in &set.images {
        assert_eq!(image.points.len(), 54);
        for p in &image.points {
            text.push_str(&format!("{},{:?},{:?}\n", image.name, p.u, p.v));
        }
    }
    std::fs::write(&ordered, text).unwrap();
    for (file, extra) in [
        (&yaml, vec![]),
        (&csv, vec!["--image-size", "640x480"]),
        (&ordered, vec!["--image-size", "640x480"]),
    ] {
        let out_dir = dir.join(format!(
            "from-{}",
            file.file_name().unwrap().to_string_lossy()
        ));
        let out = calibrate_opencv(file, &extra, &out_dir);
        assert!(out.status.success(), "{}: {}", file.display(), stderr(&out));
        let result: CalibrationResult = read_json(&out_dir.join("calibration.json")).unwrap();
        assert_eq!(result.camera, expected.camera, "{}", file.display());
    }
    // A CSV has no image size: without --image-size (and no images beside it) it is refused.
    let out_dir = dir.join("no-size");
    let out = calibrate_opencv(&csv, &[], &out_dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--image-size"), "{}", stderr(&out));
    assert!(!out_dir.exists());
    // The file's board must be the target's.
    let out = collinear(&[
        "calibrate",
        "--target",
        "chessboard:6x9:25",
        "--observations",
        s(&yaml),
        "-o",
        s(&out_dir),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("9 x 6"), "{}", stderr(&out));
    assert!(!out_dir.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

/// Broken files: exit 2 with the file and the line named, no output folder; an unknown format
/// lists the accepted ones.
#[test]
fn malformed_observation_files_name_the_line() {
    let dir = scratch("malformed");
    let cases = [
        ("bad.csv", "image,id,u,v\na,0,1,2\na,1,x,2\n", "line 3"),
        (
            "bad.yml",
            "%YAML:1.0\nimage_points: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: \"2f\"\n   data: [ 1., 2., 3. ]\n",
            "line 6",
        ),
        (
            "bad.xml",
            "<?xml version=\"1.0\"?>\n<opencv_storage>\n<a>1</b>\n</opencv_storage>\n",
            "line 3",
        ),
        ("bad.txt", "hello\n", "CSV table"),
    ];
    for (name, text, needle) in cases {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out_dir = dir.join("out");
        let out = collinear(&[
            "calibrate",
            "--target",
            "chessboard:9x6:25",
            "--image-size",
            "640x480",
            "--observations",
            s(&path),
            "-o",
            s(&out_dir),
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(needle) && err.contains(name), "{name}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out_dir.exists());
    }
    std::fs::remove_dir_all(dir).unwrap();
}

fn opencv_extra() -> Option<PathBuf> {
    shared_data("opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration")
}

/// OpenCV's own corner files: the 17 m-0 views of the subpixel list (4 x 5 corners, 640 x 480,
/// the size read from the PNGs the list names) calibrate in opencv mode to OpenCV's RMS
/// (cv2.calibrateCamera on the same corners, flags 0, square 1: 0.23531 px; the intrinsics of
/// this small board are ill-determined, so only the optimum's cost is compared, to 0.005 px).
/// The circles list mixes 640 x 480 images with one 3908 x 2602 image: refused, both named.
#[test]
fn opencv_extra_corner_lists_calibrate_and_mixed_sizes_are_refused() {
    let Some(data) = opencv_extra() else { return };
    let dir = scratch("opencv-extra");
    let list = std::fs::read_to_string(data.join("chessboard_list_subpixel.dat")).unwrap();
    let mut text = String::from("<?xml version=\"1.0\"?>\n<opencv_storage>\n<boards>\n");
    for line in list.lines().filter(|l| l.contains("m-0-")) {
        text.push_str(&line.replace("\"subpixel/", &format!("\"{}/subpixel/", data.display())));
        text.push('\n');
    }
    text.push_str("</boards></opencv_storage>\n");
    let m0 = dir.join("m0_list.xml");
    std::fs::write(&m0, text).unwrap();
    let out_dir = dir.join("m0");
    let out = collinear(&[
        "calibrate",
        "--mode",
        "opencv",
        "--no-cross-validation",
        "--target",
        "chessboard:4x5:1",
        "--observations",
        s(&m0),
        "-o",
        s(&out_dir),
    ]);
    // 17 views of a 4 x 5 board leave the projection far less determined than its 0.235 px
    // residuals suggest: the verdict calls it unusable for precision (exit 1), and the files
    // are written all the same.
    let result: CalibrationResult = read_json(&out_dir.join("calibration.json")).unwrap();
    let verdict = result.verdict.as_ref().unwrap();
    let codes: Vec<&str> = verdict.reasons.iter().map(|r| r.code.as_str()).collect();
    match out.status.code() {
        Some(0) => assert!(verdict.usable),
        // The weak geometry can also keep OpenCV's Levenberg-Marquardt from converging
        // within its iteration limit; that is said first (docs/verdict.md's order).
        Some(1) => assert!(
            codes == ["unusable-precision"]
                || codes == ["unusable-not-converged", "unusable-precision"],
            "{codes:?}: {}",
            stderr(&out)
        ),
        other => panic!("exit {other:?}: {}", stderr(&out)),
    }
    assert_eq!(result.images.len(), 17);
    assert_eq!(result.camera.image_size.width, 640);
    assert!(
        (result.rms_px - 0.23531).abs() < 0.005,
        "rms {} vs OpenCV's 0.23531",
        result.rms_px
    );

    let out_dir = dir.join("circles");
    let out = collinear(&[
        "calibrate",
        "--target",
        "circles:7x7:1",
        "--observations",
        s(&data.join("circles/circles_list.dat")),
        "-o",
        s(&out_dir),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("different sizes") && err.contains("circles12.png"),
        "{err}"
    );
    assert!(!out_dir.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

/// A simulated field network whose images reach the sensor's corners (16 stations at 2.2 m
/// around a 3 x 2 m field with 0.5 m relief, 150 points, 8 control, 8 check, 0.3 px noise,
/// surveyed to 0.5 mm).
fn field(dir: &Path) -> (PathBuf, PathBuf, serde_json::Value) {
    let first = dir.join("first");
    let out = collinear(&[
        "simulate",
        "network",
        "--model",
        "brown-k3-p",
        "-o",
        s(&first),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let mut spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(first.join("spec.json")).unwrap()).unwrap();
    spec["distance"] = 2200.0.into();
    spec["num_stations"] = 16.into();
    let spec_path = dir.join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let sim = dir.join("sim");
    let out = collinear(&[
        "simulate",
        "network",
        "--spec",
        s(&spec_path),
        "-o",
        s(&sim),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let truth = spec["camera"]["parameters"].clone();
    (
        sim.join("target.json"),
        sim.join("observations.json"),
        truth,
    )
}

/// The field route from nothing but the image size: model selection picks the true model
/// (brown-k3-p), every parameter is within 4 of its sigmas of the truth (8 parameters: a
/// false failure has probability about 5e-4), sigma0 is near 1 with the true 0.3 px given, and
/// the check-point RMSE agrees with its prediction: 8 points x 3 coordinates make the mean
/// square a chi-square(24) / 24 with relative std sqrt(2/24) = 0.29, so the 3-sigma range of
/// the RMSE ratio is sqrt(1 -+ 0.87) = 0.36 .. 1.37. Every output is written.
#[test]
fn calibrate_a_simulated_field_recovers_the_truth() {
    let dir = scratch("field");
    let (target, observations, truth) = field(&dir);
    let out_dir = dir.join("out");
    let out = collinear(&[
        "calibrate",
        "--target",
        s(&target),
        "--observations",
        s(&observations),
        "--sigma-px",
        "0.3",
        "--pixel-pitch-mm",
        "0.005",
        "-o",
        s(&out_dir),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("models tried") && text.contains("check points"),
        "{text}"
    );
    let result: CalibrationResult = read_json(&out_dir.join("calibration.json")).unwrap();
    assert_eq!(result.mode, "network");
    assert_eq!(result.camera.model, "brown-k3-p");
    // psc's nine Brown candidates.
    assert_eq!(result.models_tried.len(), 9);
    for (name, value) in result.camera.parameters.iter() {
        let t = truth[name].as_f64().unwrap();
        let v = value.as_f64().unwrap();
        let sigma = result.sigmas[name].as_f64().unwrap();
        assert!(sigma > 0.0, "{name}");
        assert!(
            (v - t).abs() < 4.0 * sigma,
            "{name}: {v} vs truth {t}, sigma {sigma}"
        );
    }
    assert!(
        (result.sigma0 - 1.0).abs() < 0.1,
        "sigma0 {}",
        result.sigma0
    );
    // The planar route's analyses on the field route too: the binned radial test in the
    // model table, cross-validation on two halves, capture diagnostics.
    assert!(result
        .models_tried
        .iter()
        .all(|t| t.radial_bins.len() == 10));
    let chosen = result.models_tried.iter().find(|t| t.chosen).unwrap();
    assert!(chosen.radial_test_passed, "{}", chosen.note);
    let cv = result.cross_validation.as_ref().unwrap();
    assert_eq!(cv.halves[0].len() + cv.halves[1].len(), 16);
    assert_eq!(cv.consistent, Some(true), "{cv:?}");
    let diagnostics = result.diagnostics.as_ref().unwrap();
    assert_eq!(diagnostics.tilt_deg.len(), 16);
    let check = result.check_points.as_ref().unwrap();
    assert_eq!(check.points.len(), 8);
    assert_eq!(check.num_control, 8);
    let predicted = check.predicted_rmse_xyz.unwrap();
    let predicted_3d = predicted.iter().map(|p| p * p).sum::<f64>().sqrt();
    let ratio = check.rmse_3d / predicted_3d;
    assert!(
        (0.36..1.37).contains(&ratio),
        "check RMSE {} vs predicted {predicted_3d}",
        check.rmse_3d
    );
    // The files a user sees (not the set's hidden manifest).
    let mut files: Vec<String> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    files.sort();
    // brown-k3-p has K3, which Kalibr's radtan cannot hold, and distortion, which Basalt's
    // pinhole cannot: camchain.yaml and basalt.json hold fitted cameras.
    assert_eq!(
        files,
        [
            "basalt.json",
            "calibration.json",
            "camchain.yaml",
            "camera.cameramodel",
            "camera.yml",
            "cameras.txt",
            "report.html",
            "summary.txt"
        ]
    );
    let summary = std::fs::read_to_string(out_dir.join("summary.txt")).unwrap();
    assert!(summary.contains("mm"), "{summary}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Two free points of the field about 1.5-2.5 m apart, and their true distance.
fn bar_ends(target: &TargetField, truth: &SimulationTruth, skip: &[u32]) -> (u32, u32, f64) {
    let xyz =
        |id: u32| nalgebra::Vector3::from(truth.points.iter().find(|p| p.id == id).unwrap().xyz);
    let free: Vec<u32> = target
        .points
        .iter()
        .filter(|p| p.role == PointRole::Free && !skip.contains(&p.id))
        .map(|p| p.id)
        .collect();
    free.iter()
        .flat_map(|&a| free.iter().map(move |&b| (a, b)))
        .map(|(a, b)| (a, b, (xyz(a) - xyz(b)).norm()))
        .find(|(_, _, d)| (1500.0..2500.0).contains(d))
        .unwrap()
}

/// A free network scaled by two scale bars (`--free-network --scale-bar`): the bars set the
/// scale, the check points (after a rigid motion onto control, no scale) agree with their
/// survey, and the result lists the bars; bars that agree with each other but not with the
/// control get a warning. A bar 5 mm too long (about 25 of its residual
/// sigmas) fails the bars' test and gets a warning (with two bars it cannot say which).
#[test]
fn free_network_takes_its_scale_from_scale_bars() {
    let dir = scratch("field-bars");
    let (target_path, observations, truth_camera) = field(&dir);
    let target: TargetField = read_json(&target_path).unwrap();
    let truth: SimulationTruth = read_json(&dir.join("sim").join("truth.json")).unwrap();
    let (a, b, d1) = bar_ends(&target, &truth, &[]);
    let (c, e, d2) = bar_ends(&target, &truth, &[a, b]);
    let run_on = |target: &Path, factor: f64, error_mm: f64, out_dir: &Path| {
        let bar1 = format!("{a},{b},{},0.01", d1 * factor);
        let bar2 = format!("{c},{e},{},0.01", d2 * factor + error_mm);
        collinear(&[
            "calibrate",
            "--target",
            s(target),
            "--observations",
            s(&observations),
            "--sigma-px",
            "0.3",
            "--free-network",
            "--scale-bar",
            &bar1,
            "--scale-bar",
            &bar2,
            "-o",
            s(out_dir),
        ])
    };
    let run = |factor: f64, error_mm: f64, out_dir: &Path| {
        run_on(&target_path, factor, error_mm, out_dir)
    };
    let good = dir.join("good");
    let out = run(1.0, 0.0, &good);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("set the free network's scale"),
        "{}",
        stdout(&out)
    );
    let result: CalibrationResult = read_json(&good.join("calibration.json")).unwrap();
    let bars = result.scale_bars.as_ref().unwrap();
    let scale = bars.scale.as_ref().unwrap();
    assert_eq!((bars.bars.len(), bars.dof), (2, 1));
    assert!(
        scale.relative_sigma > 0.0 && scale.relative_sigma < 1e-3,
        "{scale:?}"
    );
    assert_eq!(bars.passed, Some(true), "{bars:?}");
    // Check points surveyed to 0.5 mm per axis: a 3D RMSE of 0.87 mm, plus the network's and
    // the scale's share; 3 times that is a generous bound that a wrong scale (the start's
    // size is only that of the control's survey) or a similarity would not explain away.
    let check = result.check_points.as_ref().unwrap();
    assert!(check.rmse_3d < 3.0 * 0.87, "{check:?}");
    assert!(!result
        .warnings
        .iter()
        .any(|w| w.code.starts_with("scale-bars")));
    let report = std::fs::read_to_string(good.join("report.html")).unwrap();
    assert!(
        report.contains("scale bars set the free network"),
        "report lacks the bars"
    );
    // The bars do set the scale: bars calibrated 0.2% long (consistent with each other)
    // make the network 0.2% too large, which the rigid fit onto control cannot absorb; the
    // check points, about 1 m from the centroid, move by about 2 mm.
    let long = dir.join("long");
    let out = run(1.002, 0.0, &long);
    assert!(out.status.success(), "{}", stderr(&out));
    let scaled: CalibrationResult = read_json(&long.join("calibration.json")).unwrap();
    let long_check = scaled.check_points.as_ref().unwrap();
    assert!(
        long_check.rmse_3d > check.rmse_3d + 0.5,
        "{} vs {}",
        long_check.rmse_3d,
        check.rmse_3d
    );
    let factor = |r: &CalibrationResult| {
        r.scale_bars
            .as_ref()
            .unwrap()
            .scale
            .as_ref()
            .unwrap()
            .factor
    };
    // The two adjustments differ only where the solver stops (each candidate from its own
    // warm start): a small fraction of the scale's precision.
    assert!(
        (factor(&scaled) / factor(&result) - 1.002).abs() < 0.1 * scale.relative_sigma,
        "{} / {} (relative sigma {}; {} / {})",
        factor(&scaled),
        factor(&result),
        scale.relative_sigma,
        scaled.camera.model,
        result.camera.model
    );
    // Bars 1% long agree with each other, so only the control can tell: about 20 sigmas of
    // the control's and the bars' scale, a warning that names the disagreement.
    let wrong_unit = dir.join("one-percent");
    let out = run(1.01, 0.0, &wrong_unit);
    assert!(out.status.success(), "{}", stderr(&out));
    let wrong: CalibrationResult = read_json(&wrong_unit.join("calibration.json")).unwrap();
    let warning = wrong
        .warnings
        .iter()
        .find(|w| w.code == "scale-bars-disagree-with-control")
        .unwrap_or_else(|| panic!("{:?}", wrong.warnings));
    assert!(
        warning.message.contains("% off the control"),
        "{}",
        warning.message
    );

    // No control at all: the free network starts from a relative orientation and still
    // takes its size from the bars.
    let mut uncontrolled = target.clone();
    for p in &mut uncontrolled.points {
        p.role = PointRole::Free;
        p.sigma = None;
    }
    let uncontrolled_path = dir.join("uncontrolled.json");
    write_json(&uncontrolled_path, &uncontrolled).unwrap();
    let free_out = dir.join("no-control");
    let out = run_on(&uncontrolled_path, 1.0, 0.0, &free_out);
    assert!(out.status.success(), "{}", stderr(&out));
    let free: CalibrationResult = read_json(&free_out.join("calibration.json")).unwrap();
    assert!(free.check_points.is_none());
    assert_eq!(free.scale_bars.as_ref().unwrap().passed, Some(true));
    // Self-calibrated from the images alone: every parameter within 4 sigma of the truth.
    for (name, value) in free.camera.parameters.iter() {
        let (v, t) = (
            value.as_f64().unwrap(),
            truth_camera[name].as_f64().unwrap(),
        );
        let sigma = free.sigmas[name].as_f64().unwrap();
        assert!((v - t).abs() < 4.0 * sigma, "{name}: {v} vs {t} +- {sigma}");
    }
    // Its cross-validation reports numbers but no verdict (see collinear-network crossval).
    let cv = free.cross_validation.as_ref().unwrap();
    assert!(cv.consistent.is_none() && cv.predicted_rms_px.is_some());
    // Without --free-network the same target is refused with the remedy.
    let out = collinear(&[
        "calibrate",
        "--target",
        s(&uncontrolled_path),
        "--observations",
        s(&observations),
        "-o",
        s(&dir.join("refused")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--free-network"), "{}", stderr(&out));

    let bad = dir.join("bad");
    let out = run(1.0, 5.0, &bad);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("FAILED"), "{}", stdout(&out));
    let result: CalibrationResult = read_json(&bad.join("calibration.json")).unwrap();
    assert!(
        result
            .warnings
            .iter()
            .any(|w| w.code == "scale-bars-inconsistent"),
        "{:?}",
        result.warnings
    );
    std::fs::remove_dir_all(dir).unwrap();
}

/// Field inputs the adjustment cannot use: exit 2, the cause and the fix named, no output.
#[test]
fn field_bad_input_writes_nothing() {
    let dir = scratch("field-bad");
    let (target_path, observations_path, _) = field(&dir);
    let target: TargetField = read_json(&target_path).unwrap();
    let observations: ObservationSet = read_json(&observations_path).unwrap();
    // Only 3 control points.
    let mut few = target.clone();
    let mut kept = 0;
    for p in &mut few.points {
        if p.role == PointRole::Control {
            kept += 1;
            if kept > 3 {
                p.role = PointRole::Free;
            }
        }
    }
    let few_path = dir.join("few_control.json");
    write_json(&few_path, &few).unwrap();
    // An observed id the target does not list.
    let mut unknown = observations.clone();
    unknown.images[2].points[0].id = 9999;
    let unknown_path = dir.join("unknown_id.json");
    write_json(&unknown_path, &unknown).unwrap();
    // One image.
    let mut one = observations.clone();
    one.images.truncate(1);
    let one_path = dir.join("one_image.json");
    write_json(&one_path, &one).unwrap();
    let cases: [(&Path, &Path, &[&str], &str); 8] = [
        (&few_path, &observations_path, &[], "3 control point"),
        (&target_path, &unknown_path, &[], "point 9999"),
        (&target_path, &one_path, &[], "at least 2 images"),
        (
            &target_path,
            &observations_path,
            &["--mode", "opencv"],
            "--mode psc",
        ),
        (
            &target_path,
            &observations_path,
            &["--model", "opencv5"],
            "Brown models",
        ),
        (
            &target_path,
            &observations_path,
            &["--scale-bar", "1,2"],
            "FROM,TO,LENGTH",
        ),
        (
            &target_path,
            &observations_path,
            &["--scale-bar", "1,123456,1000"],
            "point 123456 is not one of the target's points",
        ),
        (
            &target_path,
            &observations_path,
            &["--scale-bar", "1,2,0"],
            "is not a length > 0",
        ),
    ];
    for (target, observations, extra, needle) in cases {
        let out_dir = dir.join("out");
        let mut args = vec![
            "calibrate",
            "--target",
            s(target),
            "--observations",
            s(observations),
            "-o",
            s(&out_dir),
        ];
        args.extend(extra);
        let out = collinear(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{needle}: {err}");
        assert!(err.contains(needle), "{needle}: {err}");
        assert!(!out_dir.exists(), "{needle}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// `detect` takes a target JSON file as `calibrate` does (one loader): a board's target file
/// written by `simulate planar` finds the board in its rendered images, a missing file is named,
/// and corners.vnl of a 3D field is refused with the fix.
#[test]
fn detect_accepts_a_target_file() {
    let dir = scratch("detect-target");
    let sim = dir.join("sim");
    let out = collinear(&[
        "simulate",
        "planar",
        "-o",
        s(&sim),
        "--images",
        "2",
        "--width",
        "640",
        "--height",
        "480",
        "--board",
        "chessboard:9x6:25",
        "--render",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let target = sim.join("target.json");
    let found = dir.join("found.json");
    let out = collinear(&[
        "detect",
        "--target",
        s(&target),
        "-o",
        s(&found),
        s(&sim.join("img_000.png")),
        s(&sim.join("img_001.png")),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let detected: ObservationSet = read_json(&found).unwrap();
    assert_eq!(detected.images.len(), 2);
    assert_eq!(detected.images[0].points.len(), 54);

    let out = collinear(&[
        "detect",
        "--target",
        s(&dir.join("missing.json")),
        "-o",
        s(&found),
        s(&sim.join("img_000.png")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("missing.json"), "{}", stderr(&out));

    let (field_target, _, _) = field(&dir);
    let out = collinear(&[
        "detect",
        "--target",
        s(&field_target),
        "--format",
        "vnl",
        "-o",
        s(&dir.join("c.vnl")),
        s(&sim.join("img_000.png")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--format json"), "{}", stderr(&out));
    std::fs::remove_dir_all(dir).unwrap();
}

/// A PhotoModeler export for DBAT with DBAT's control file (prague2016/sxb: 5 nadir images, 16
/// control points nearly in one plane) goes through the field route. Nadir views of a planar
/// control field cannot give the principal distance, so the start falls back to the export's
/// camera, and the result says so; the self-calibration they give is unusable (its projection
/// sigma over the observed region is hundreds of pixels): exit 1, the files written.
#[test]
fn photomodeler_exports_calibrate_through_the_field_route() {
    let data =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/dbat/data/prague2016/sxb");
    if !data.is_dir() {
        eprintln!("skipping: {} is absent", data.display());
        return;
    }
    let dir = scratch("photomodeler");
    let out_dir = dir.join("out");
    let out = collinear(&[
        "calibrate",
        "--observations",
        s(&data.join("pmexports/w-op0-no-orient-pmexport.txt")),
        "--target",
        s(&data.join("ref/ctrlpts-weighted.txt")),
        "-o",
        s(&out_dir),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let result: CalibrationResult = read_json(&out_dir.join("calibration.json")).unwrap();
    let verdict = result.verdict.as_ref().unwrap();
    assert!(
        verdict
            .reasons
            .iter()
            .any(|r| r.code == "unusable-precision"),
        "{verdict:?}"
    );
    assert_eq!(result.mode, "network");
    assert_eq!(result.images.len(), 5);
    assert!(result.images.iter().all(|i| i.cam_from_world.is_some()));
    assert!(result
        .warnings
        .iter()
        .any(|w| w.code == "network-start-camera"));
    assert_eq!(result.check_points.as_ref().unwrap().num_control, 16);
    // A PhotoModeler export with a board spec as the target is refused with the fix.
    let out = collinear(&[
        "calibrate",
        "--observations",
        s(&data.join("pmexports/w-op0-no-orient-pmexport.txt")),
        "--target",
        "chessboard:9x6:25",
        "-o",
        s(&dir.join("bad")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("control-point file"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.join("bad").exists());
    std::fs::remove_dir_all(dir).unwrap();
}
