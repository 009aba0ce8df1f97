//! Runs collinear's OpenCV-compatible calibration and prints the result as JSON on stdout.
//!
//! ```sh
//! cargo run --release -p collinear-calib --example opencv_mode -- OBS.json TARGET.json FLAGS \
//!     [--max-iterations N]
//! ```
//!
//! FLAGS are OpenCV names joined by `|` (e.g. `FIX_ASPECT_RATIO|ZERO_TANGENT_DIST`, or `0`).
//! Used by `bench/opencv_parity.py`; poses are `cam_from_target` as OpenCV's rvec/tvec.

use std::path::Path;

use collinear_calib::{calibrate_opencv_with, OpenCvFlags, OPENCV_INTRINSIC_NAMES};
use collinear_geom::LmOptions;
use collinear_io::{read_json, ObservationSet, TargetField};
use serde_json::json;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: opencv_mode OBS.json TARGET.json FLAGS [--max-iterations N]".into());
    }
    let mut lm = LmOptions::default();
    if let Some(i) = args.iter().position(|a| a == "--max-iterations") {
        lm.max_iterations = args
            .get(i + 1)
            .ok_or("--max-iterations needs a value")?
            .parse()?;
    }
    let observations: ObservationSet = read_json(Path::new(&args[0]))?;
    let target: TargetField = read_json(Path::new(&args[1]))?;
    let flags = OpenCvFlags::parse(&args[2])?;
    let start = std::time::Instant::now();
    let result = calibrate_opencv_with(&observations, &target, &flags, None, &lm)?;
    let wall_s = start.elapsed().as_secs_f64();
    let c = &result.calibration;
    let names = c.camera.model.param_names();
    let params: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(&c.camera.params)
        .map(|(n, v)| (n.to_string(), json!(v)))
        .collect();
    let std_intrinsics: serde_json::Map<String, serde_json::Value> = OPENCV_INTRINSIC_NAMES
        .iter()
        .zip(&result.std_deviations_intrinsics)
        .map(|(n, v)| (n.to_string(), json!(v)))
        .collect();
    let views: Vec<serde_json::Value> = observations
        .images
        .iter()
        .enumerate()
        .map(|(i, image)| {
            let pose = c.cam_from_target[i];
            json!({
                "name": image.name,
                "per_view_error": result.per_view_errors[i],
                "rvec": pose.map(|p| p.angle_axis().as_slice().to_vec()),
                "tvec": pose.map(|p| p.translation.as_slice().to_vec()),
                "std_extrinsics": result.std_deviations_extrinsics[i].map(|s| s.to_vec()),
            })
        })
        .collect();
    let out = json!({
        "flags": args[2],
        "flag_bits": flags.bits(),
        "model": c.camera.model.name(),
        "params": params,
        "rms": result.rms,
        "sum_squared_px": result.sum_squared_px,
        "num_points": result.num_points,
        "num_free_params": result.num_free_params,
        "aspect_ratio": result.aspect_ratio,
        "std_deviations_intrinsics": std_intrinsics,
        "gauss_markov_sigmas": names.iter().zip(&c.param_sigmas)
            .map(|(n, v)| (n.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "iterations": c.iterations,
        "initial_cost": c.initial_cost,
        "final_cost": c.final_cost,
        "wall_s": wall_s,
        "views": views,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
