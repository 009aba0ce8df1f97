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
    // sigma0 estimates the simulated noise (0.2 px) against the 1 px a priori sigma; with about
    // 2700 degrees of freedom its relative standard error is 1.4%.
    assert!(
        (result.sigma0 / 0.2 - 1.0).abs() < 0.06,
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
