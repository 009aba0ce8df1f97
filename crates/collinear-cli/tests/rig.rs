//! `collinear calibrate --rig` and `collinear rectify` as a user runs them: outputs, the rig
//! against the library's figures on OpenCV's stereo sample, row alignment of the rectified
//! pairs, and bad input.

mod common;

use common::{chessboard_9x6_corners, collinear, opencv_stereo, row_differences, scratch, stderr};

use std::path::Path;

use collinear_io::{
    read_json, to_json_string, write_json, CalibrationResult, ObservationSet, RigCameraRecord,
    RigResult,
};

/// The sample's left*.jpg then right*.jpg, sorted.
fn stereo_images(data: &Path) -> Vec<String> {
    let mut images = Vec::new();
    for side in ["left", "right"] {
        let mut these: Vec<String> = std::fs::read_dir(data)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path().to_string_lossy().into_owned())
            .filter(|p| p.contains(&format!("/{side}")) && p.ends_with(".jpg"))
            .collect();
        these.sort();
        assert_eq!(these.len(), 13, "{side}");
        images.extend(these);
    }
    images
}

/// The library's figures for this data (crates/collinear-calib/tests/rig.rs, from
/// bench/rig_vs_opencv.py on the same detections): baseline 3.3268 squares with a predicted
/// sigma of 0.0015 (cv2.stereoCalibrate gives 3.3267).
const LIBRARY_BASELINE: f64 = 3.3268;

fn check_rig(rig: &RigResult) {
    assert_eq!(rig.cameras.len(), 2);
    assert_eq!(rig.frames.len(), 13);
    let pair = rig.pair(0, 1).expect("pair (0, 1)");
    // Three of the file's own sigmas (0.0015): the CLI must reproduce the library's rig on
    // the same detections, so anything beyond the sigma is a wrong assembly of the inputs.
    assert!(
        (pair.baseline - LIBRARY_BASELINE).abs() < 3.0 * pair.baseline_sigma,
        "baseline {} +- {}",
        pair.baseline,
        pair.baseline_sigma
    );
    assert!(
        pair.baseline_sigma > 0.0005 && pair.baseline_sigma < 0.003,
        "{}",
        pair.baseline_sigma
    );
    for camera in &rig.cameras {
        assert!(
            camera.rms_px < 0.3,
            "{}: rms {}",
            camera.name,
            camera.rms_px
        );
        assert_eq!(camera.cam_from_rig_covariance.len(), 36);
    }
    assert!(rig.cameras[1].cam_from_rig_sigmas.iter().all(|s| *s > 0.0));
}

/// The same JSON tree, numbers within 4 ulp: serde_json (built without its float_roundtrip
/// feature) may read a shortest-form decimal 1 ulp off, so a read-and-write is not always
/// byte-identical, though every field and every value survives.
fn same_json(a: &serde_json::Value, b: &serde_json::Value, at: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(y.abs()),
                "{at}: {x} != {y}"
            );
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                same_json(x, y, &format!("{at}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                same_json(v, &y[k], &format!("{at}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// calibrate --rig on OpenCV's 13 pairs writes every output with the library's rig; rig.json
/// reads back and writes out identically; `rectify` then gives 26 images whose rows align.
#[test]
fn calibrate_rig_then_rectify_the_opencv_pairs() {
    let Some(data) = opencv_stereo() else { return };
    let dir = scratch("calib");
    let images = stereo_images(&data);
    let mut args = vec![
        "calibrate",
        "--rig",
        "left,right",
        "--target",
        "chessboard:9x6:1",
        "-o",
        dir.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("left -> right"), "{text}");
    for name in ["rig.json", "stereo.yml", "camchain.yaml", "summary.txt"] {
        assert!(dir.join(name).is_file(), "{name} missing; stdout:\n{text}");
    }
    let rig_path = dir.join("rig.json");
    let rig: RigResult = read_json(&rig_path).unwrap();
    check_rig(&rig);
    same_json(
        &serde_json::from_str(&to_json_string(&rig)).unwrap(),
        &serde_json::from_str(&std::fs::read_to_string(&rig_path).unwrap()).unwrap(),
        "rig.json",
    );
    let camchain = std::fs::read_to_string(dir.join("camchain.yaml")).unwrap();
    assert!(camchain.contains("cam1:\n  T_cn_cnm1:"), "{camchain}");
    let stereo = std::fs::read_to_string(dir.join("stereo.yml")).unwrap();
    for key in [
        "M1:", "D1:", "M2:", "D2:", "R:", "T:", "E:", "F:", "R1:", "R2:", "P1:", "P2:", "Q:",
    ] {
        assert!(
            stereo.contains(&format!("\n{key} !!opencv-matrix")),
            "{key}"
        );
    }

    // --fix-intrinsics with the cameras just found: they come back unchanged with zero sigmas,
    // and the rig stays within the sigmas of the free one.
    let mut files = Vec::new();
    for camera in &rig.cameras {
        let file = dir.join(format!("{}-camera.json", camera.name));
        let result = CalibrationResult {
            camera: camera.camera.clone(),
            ..CalibrationResult::default()
        };
        write_json(&file, &result).unwrap();
        files.push(file.to_string_lossy().into_owned());
    }
    let fixed_dir = scratch("fixed");
    let fixed_files = files.join(",");
    let mut args = vec![
        "calibrate",
        "--rig",
        "left,right",
        "--fix-intrinsics",
        &fixed_files,
        "--target",
        "chessboard:9x6:1",
        "-o",
        fixed_dir.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let fixed: RigResult = read_json(&fixed_dir.join("rig.json")).unwrap();
    assert_eq!(fixed.mode, "fixed-intrinsics");
    for (held, free) in fixed.cameras.iter().zip(&rig.cameras) {
        assert_eq!(held.camera, free.camera);
        assert!(held.sigmas.values().all(|s| s.as_f64() == Some(0.0)));
    }
    let (p, q) = (fixed.pair(0, 1).unwrap(), rig.pair(0, 1).unwrap());
    assert!(
        (p.baseline - q.baseline).abs() < 3.0 * q.baseline_sigma,
        "{} vs {}",
        p.baseline,
        q.baseline
    );
    std::fs::remove_dir_all(fixed_dir).unwrap();

    let rectified = scratch("rectified");
    let mut args = vec![
        "rectify",
        rig_path.to_str().unwrap(),
        "-o",
        rectified.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let (mut sum, mut count, mut pairs) = (0.0, 0usize, 0);
    for frame in [
        "01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14",
    ] {
        let corners = |side: &str| {
            let path = rectified.join(format!("{side}{frame}.png"));
            let size = image::image_dimensions(&path).expect("a rectified image");
            assert_eq!(size, (640, 480));
            chessboard_9x6_corners(&path)
        };
        let (Some(left), Some(right)) = (corners("left"), corners("right")) else {
            continue;
        };
        let differences = row_differences(&left, &right);
        sum += differences.iter().map(|d| d * d).sum::<f64>();
        count += differences.len();
        pairs += 1;
    }
    let rms = (sum / count as f64).sqrt();
    eprintln!("rectified rows: rms |v_left - v_right| {rms:.4} px over {pairs} pairs");
    assert!(
        pairs >= 10,
        "the board was found in only {pairs} rectified pairs"
    );
    // The corners' own noise is ~0.1-0.2 px (the calibration rms); a wrong rotation of even
    // 0.05 degrees would shift rows by ~0.5 px at f = 517 px.
    assert!(rms < 0.5, "rms row difference {rms} px");
    std::fs::remove_dir_all(dir).unwrap();
    std::fs::remove_dir_all(rectified).unwrap();
}

/// The same calibration from one observation file with two cameras: by the image names, and
/// by the order when the names carry no camera prefix.
#[test]
fn calibrate_rig_from_an_observation_file() {
    let Some(data) = opencv_stereo() else { return };
    let dir = scratch("obs");
    std::fs::create_dir_all(&dir).unwrap();
    let images = stereo_images(&data);
    let mut merged: Option<ObservationSet> = None;
    for (c, side) in ["left", "right"].iter().enumerate() {
        let file = dir.join(format!("{side}.json"));
        let mut args = vec![
            "detect",
            "--target",
            "chessboard:9x6:1",
            "-o",
            file.to_str().unwrap(),
        ];
        args.extend(images[13 * c..13 * (c + 1)].iter().map(String::as_str));
        let out = collinear(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        let mut set: ObservationSet = read_json(&file).unwrap();
        set.cameras[0].name = side.to_string();
        for image in &mut set.images {
            image.camera = c;
        }
        match &mut merged {
            None => merged = Some(set),
            Some(m) => {
                m.cameras.extend(set.cameras);
                m.images.extend(set.images);
            }
        }
    }
    let mut merged = merged.unwrap();
    let by_order = |set: &mut ObservationSet| {
        for image in &mut set.images {
            image.name = format!("view{}", &image.name[image.name.len() - 6..]);
        }
    };
    let named = dir.join("named.json");
    write_json(&named, &merged).unwrap();
    by_order(&mut merged);
    let ordered = dir.join("ordered.json");
    write_json(&ordered, &merged).unwrap();
    for (file, rule) in [(&named, "image names"), (&ordered, "image order")] {
        let out_dir = dir.join(format!("out-{}", rule.replace(' ', "-")));
        let out = collinear(&[
            "calibrate",
            "--rig",
            "right,left",
            "--target",
            "chessboard:9x6:1",
            "--observations",
            file.to_str().unwrap(),
            "-o",
            out_dir.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains(&format!("frames from the {rule}")), "{text}");
        let rig: RigResult = read_json(&out_dir.join("rig.json")).unwrap();
        // --rig right,left: camera 0 is right, so T is the reverse of the image run's.
        assert_eq!(rig.cameras[0].name, "right");
        let pair = rig.pair(0, 1).unwrap();
        assert!(pair.translation[0] > 3.0, "{:?}", pair.translation);
        assert!(
            (pair.baseline - LIBRARY_BASELINE).abs() < 3.0 * pair.baseline_sigma,
            "{rule}: baseline {} +- {}",
            pair.baseline,
            pair.baseline_sigma
        );
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Bad input exits with 2 and writes nothing; the message names the problem. None of these
/// needs the images to exist: the names are checked before anything is read.
#[test]
fn rig_bad_input_exits_2_and_writes_nothing() {
    let dir = scratch("bad");
    let out_dir = dir.join("out");
    std::fs::create_dir_all(&dir).unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &[
                "--rig",
                "left,right",
                "left01.jpg",
                "right01.jpg",
                "centre01.jpg",
            ],
            "centre01.jpg",
        ),
        (&["--rig", "left", "left01.jpg", "left02.jpg"], "one camera"),
        (
            &[
                "--rig",
                "left,right",
                "left01.jpg",
                "right01.jpg",
                "x/left01.jpg",
            ],
            "both camera left frame \"01\"",
        ),
        (
            &["--rig", "left,right", "left01.jpg", "left02.jpg"],
            "no image belongs to camera right",
        ),
    ];
    for (extra, expected) in cases {
        let mut args = vec![
            "calibrate",
            "--target",
            "chessboard:9x6:1",
            "-o",
            out_dir.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = collinear(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(expected),
            "{args:?}: {}",
            stderr(&out)
        );
        assert!(!out_dir.exists(), "{args:?} left an output folder");
    }

    // A rig file with one camera cannot be rectified.
    let one = dir.join("one.json");
    write_json(
        &one,
        &RigResult {
            units: "mm".into(),
            cameras: vec![RigCameraRecord {
                name: "left".into(),
                ..RigCameraRecord::default()
            }],
            ..RigResult::default()
        },
    )
    .unwrap();
    let out = collinear(&[
        "rectify",
        one.to_str().unwrap(),
        "left01.jpg",
        "right01.jpg",
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("1 camera(s)"), "{}", stderr(&out));
    assert!(!out_dir.exists());
    std::fs::remove_dir_all(dir).unwrap();
}
