//! Calibrates a camera rig from per-camera observation files and prints the result as JSON.
//!
//! ```sh
//! cargo run --release -p collinear-calib --example rig -- TARGET.json CAM0_OBS.json CAM1_OBS.json... \
//!     [--model NAME] [--cameras CAM0.json,CAM1.json,...] [--fix-intrinsics] [--sigma PX] [--repeat N]
//! ```
//!
//! Each observation file holds one camera's images (as `collinear detect -o` writes them); file
//! k becomes camera k, and an image's frame is the last run of digits in its name (`left07.jpg`
//! and `right07.jpg` are frame 7). Per camera the start is psc (default), `--model NAME` for every
//! camera, or `--cameras` camera records (bare `{"model", "image_size", "parameters"}` objects),
//! which `--fix-intrinsics` holds (OpenCV's CALIB_FIX_INTRINSIC). `--repeat N` runs the
//! calibration N times and reports the median wall time. Prints per camera the camera record,
//! rms and `cam_from_rig`, and `cam1_from_cam0` as OpenCV's stereoCalibrate R (row-major) and T
//! with the baseline and rotation angle and their sigmas. Used by `bench/rig_vs_opencv.py`.

use std::path::Path;

use collinear_calib::{calibrate_rig, RigCameraStart, RigOptions};
use collinear_camera::LensModel;
use collinear_io::{read_json, read_json_value, CameraRecord, ObservationSet, TargetField};
use serde_json::json;

fn flag_value<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// The last run of ASCII digits in a name, as a frame number.
fn frame_of(name: &str) -> Option<usize> {
    let stem = Path::new(name).file_stem()?.to_str()?;
    // Byte positions of ASCII digits are character boundaries, whatever else the name holds.
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let digits = stem.as_bytes()[..end]
        .iter()
        .rev()
        .take_while(|b| b.is_ascii_digit())
        .count();
    stem[end - digits..end].parse().ok()
}

fn run(args: &[String]) -> Result<serde_json::Value, Box<dyn std::error::Error>> {
    let value_flags = ["--model", "--cameras", "--sigma", "--repeat"];
    let mut positional = Vec::new();
    let mut skip = false;
    for a in args {
        if skip {
            skip = false;
        } else if value_flags.contains(&a.as_str()) {
            skip = true;
        } else if !a.starts_with("--") {
            positional.push(a.as_str());
        }
    }
    let [target_path, observation_paths @ ..] = positional.as_slice() else {
        return Err("give TARGET.json and one observation file per camera".into());
    };
    let target: TargetField = read_json(Path::new(target_path))?;
    let mut observations = ObservationSet {
        cameras: Vec::new(),
        images: Vec::new(),
    };
    let mut frames = Vec::new();
    for (c, path) in observation_paths.iter().enumerate() {
        let set: ObservationSet = read_json(Path::new(path))?;
        let info = set
            .cameras
            .first()
            .ok_or_else(|| format!("{path}: no camera"))?;
        observations.cameras.push(info.clone());
        for mut image in set.images {
            frames.push(
                frame_of(&image.name).ok_or_else(|| {
                    format!("{path}: no frame number in image name {}", image.name)
                })?,
            );
            image.camera = c;
            observations.images.push(image);
        }
    }
    let num_cameras = observations.cameras.len();
    let mut options = RigOptions {
        fix_intrinsics: args.iter().any(|a| a == "--fix-intrinsics"),
        ..RigOptions::default()
    };
    if let Some(s) = flag_value(args, "--sigma") {
        options.sigma_px = Some(s.parse()?);
    }
    if let Some(name) = flag_value(args, "--model") {
        let model = LensModel::from_name(name)?;
        options.cameras = vec![RigCameraStart::Model(model); num_cameras];
    }
    if let Some(list) = flag_value(args, "--cameras") {
        options.cameras = list
            .split(',')
            .map(|p| -> Result<RigCameraStart, Box<dyn std::error::Error>> {
                let record: CameraRecord = read_json_value(Path::new(p))?;
                Ok(RigCameraStart::Camera(record.to_camera()?))
            })
            .collect::<Result<_, _>>()?;
    }
    let repeat: usize = flag_value(args, "--repeat").map_or(Ok(1), str::parse)?;
    let mut times = Vec::new();
    let mut result = None;
    for _ in 0..repeat.max(1) {
        let start = std::time::Instant::now();
        result = Some(calibrate_rig(&observations, &frames, &target, &options)?);
        times.push(start.elapsed().as_secs_f64());
    }
    let rig = result.ok_or("no run")?;
    times.sort_by(f64::total_cmp);
    let cameras: Vec<serde_json::Value> = rig
        .cameras
        .iter()
        .map(|c| {
            json!({
                "name": c.name,
                "camera": CameraRecord::from(&c.camera),
                "param_sigmas": c.param_sigmas,
                "rms_px": c.rms_px,
                "num_points": c.num_points,
                "rejected": c.rejected.len(),
                "cam_from_rig_angle_axis": c.cam_from_rig.angle_axis().as_slice(),
                "cam_from_rig_translation": c.cam_from_rig.translation.as_slice(),
                "cam_from_rig_sigmas": c.cam_from_rig_sigmas,
            })
        })
        .collect();
    let mut out = json!({
        "cameras": cameras,
        "rms_px": rig.rms_px,
        "sigma0": rig.sigma0,
        "redundancy": rig.redundancy,
        "iterations": rig.iterations,
        "frames": rig.frames.len(),
        "per_image": rig
            .per_image
            .iter()
            .map(|i| json!({"name": i.name, "num_points": i.num_points, "rms_px": i.rms_px}))
            .collect::<Vec<_>>(),
        "time_s": times[times.len() / 2],
    });
    if num_cameras >= 2 {
        let pose = rig.cam_b_from_cam_a(0, 1)?;
        let covariance = rig.cam_b_from_cam_a_covariance(0, 1)?;
        let (baseline, baseline_sigma) = rig.baseline(0, 1)?;
        let aa = pose.angle_axis();
        let angle = aa.norm();
        let angle_sigma = if angle > 0.0 {
            let g = aa / angle;
            (g.transpose() * covariance.fixed_view::<3, 3>(0, 0) * g)[(0, 0)].sqrt()
        } else {
            0.0
        };
        let r = pose.rotation;
        out["cam1_from_cam0"] = json!({
            "R": (0..3).flat_map(|i| (0..3).map(move |j| r[(i, j)])).collect::<Vec<_>>(),
            "T": pose.translation.as_slice(),
            "baseline": baseline,
            "baseline_sigma": baseline_sigma,
            "angle_deg": angle.to_degrees(),
            "angle_sigma_deg": angle_sigma.to_degrees(),
        });
    }
    Ok(out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    println!("{}", run(&args)?);
    Ok(())
}
