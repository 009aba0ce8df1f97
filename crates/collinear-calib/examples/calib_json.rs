//! Calibrates with psc (and the full analysis) or compares two cameras, printing JSON on stdout.
//!
//! ```sh
//! cargo run --release -p collinear-calib --example calib_json -- psc OBS.json TARGET.json \
//!     [--sigma PX] [--estimate-target] [--model NAME] [--no-snooping] [--alpha A] [--per-point] [--no-warp] [--no-analysis]
//! cargo run --release -p collinear-calib --example calib_json -- diff A.json B.json
//! ```
//!
//! `psc` prints the chosen camera (a `CameraRecord`), wall times of the calibration and of the
//! analysis, the rejected observations (count, and image, id and test value of each) with the critical value, and the predicted projection uncertainty.
//! `--model` fixes the lens model (one candidate); `--no-snooping` turns data snooping off (to
//! see what its rejections cost on clean data); `--alpha` sets the snooping level and `--per-point`
//! makes it a per-observation level instead of the familywise one; `--no-warp` turns the
//! board-warp test off (the board taken as flat). `board_warp` is the warp test (estimate, sigmas,
//! test value, decision), `final_board_warp` the warp of the result when kept. `diff` reads two camera records (bare JSON
//! objects `{"model", "image_size", "parameters"}`) and prints their projection difference
//! over a 16 x 12 grid, with the rotation between the camera frames fitted. Used by
//! `bench/calib_vs_peers.py`; independent of the CLI.

use std::path::Path;

use collinear_calib::{
    analyse_psc, calibrate_psc, projection_difference, AnalysisOptions, PscOptions,
};
use collinear_camera::LensModel;
use collinear_io::{read_json, read_json_value, CameraRecord, ObservationSet, TargetField};
use serde_json::json;

fn flag_value<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

fn psc(args: &[String]) -> Result<serde_json::Value, Box<dyn std::error::Error>> {
    let observations: ObservationSet = read_json(Path::new(&args[0]))?;
    let target: TargetField = read_json(Path::new(&args[1]))?;
    let mut options = PscOptions {
        estimate_target: args.iter().any(|a| a == "--estimate-target"),
        ..PscOptions::default()
    };
    if let Some(s) = flag_value(args, "--sigma") {
        options.sigma_px = Some(s.parse()?);
    }
    options.snooping = !args.iter().any(|a| a == "--no-snooping");
    options.board_warp = !args.iter().any(|a| a == "--no-warp");
    if let Some(a) = flag_value(args, "--alpha") {
        options.alpha = a.parse()?;
    }
    options.familywise = !args.iter().any(|a| a == "--per-point");
    if let Some(m) = flag_value(args, "--model") {
        options.candidates = vec![LensModel::from_name(m)?];
    }
    let start = std::time::Instant::now();
    let result = calibrate_psc(&observations, &target, &options)?;
    let calibrate_s = start.elapsed().as_secs_f64();
    let mut out = json!({
        "camera": CameraRecord::from(&result.calibration.camera),
        "calibrate_s": calibrate_s,
        "rejected": result.rejected.len(),
        "rejected_points": result
            .rejected
            .iter()
            .map(|r| json!({"image": r.image, "id": r.id, "test_value": r.test_value}))
            .collect::<Vec<_>>(),
        "critical_value": result.critical_value,
        "sigma0": result.calibration.sigma0,
        "board_warp": result.board_warp_test.as_ref().map(|t| json!({
            "kept": t.kept,
            "test_value": t.test_value,
            "critical_value": t.critical_value,
            "x_sag": t.estimate.warp.x_sag,
            "y_sag": t.estimate.warp.y_sag,
            "sigmas": t.estimate.sigmas,
        })),
        "final_board_warp": result.calibration.board_warp.map(|e| json!({
            "x_sag": e.warp.x_sag,
            "y_sag": e.warp.y_sag,
            "sigmas": e.sigmas,
        })),
    });
    if !args.iter().any(|a| a == "--no-analysis") {
        let start = std::time::Instant::now();
        let analysis = analyse_psc(&observations, &target, &result, &AnalysisOptions::default())?;
        out["analysis_s"] = json!(start.elapsed().as_secs_f64());
        out["predicted_uncertainty_px"] = json!(analysis.projection_uncertainty.map(|p| p.rms_px));
        out["cross_validation_px"] = json!(analysis.cross_validation.map(|c| c.rms_px));
        out["warnings"] = json!(analysis
            .warnings
            .iter()
            .map(|w| w.code.clone())
            .collect::<Vec<_>>());
    }
    Ok(out)
}

fn diff(args: &[String]) -> Result<serde_json::Value, Box<dyn std::error::Error>> {
    let a: CameraRecord = read_json_value(Path::new(&args[0]))?;
    let b: CameraRecord = read_json_value(Path::new(&args[1]))?;
    let d = projection_difference(&a.to_camera()?, &b.to_camera()?, 16, 12, true)?;
    Ok(json!({ "rms_px": d.rms_px, "max_px": d.max_px }))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = match (args.first().map(String::as_str), args.len()) {
        (Some("psc"), n) if n >= 3 => psc(&args[1..])?,
        (Some("diff"), 3) => diff(&args[1..])?,
        _ => return Err("usage: calib_json psc OBS.json TARGET.json [--sigma PX] [--estimate-target] [--model NAME] [--no-snooping] [--alpha A] [--per-point] [--no-warp] [--no-analysis] | calib_json diff A.json B.json".into()),
    };
    println!("{out}");
    Ok(())
}
