//! `collinear demo`: the main job on an embedded default. Simulate a chessboard capture with a
//! known camera, render its images, detect the corners in them, calibrate (closed form, then
//! joint refinement), and say how close each stage came to the truth.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use collinear_calib::{calibrate_planar, projection_difference, Calibration, RefineOptions};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_detect::{detect_chessboard, ChessboardOptions};
use collinear_io::{ObservationSet, TargetGeometry};
use collinear_sim::{simulate_planar, NoiseSpec, RenderOptions, Simulation};
use nalgebra::Vector2;

use crate::scenes;
use crate::simulate::{prepare_output, render_all, write_pngs, write_simulation};

#[derive(Args)]
pub struct DemoArgs {
    /// Keep the rendered images, the simulation files, the detections and the calibration here.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Random seed of the simulated capture.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Lens model of the simulated camera and of the calibration (see `collinear models`).
    #[arg(long, default_value = "opencv5")]
    model: String,
}

pub fn run(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let model = LensModel::from_name(&args.model)?;
    let size = ImageSize {
        width: 1024,
        height: 768,
    };
    let truth = scenes::default_camera(model, size)?;
    // Exact projections: the only measurement error is what rendering and detection make.
    let spec = collinear_sim::PlanarSpec {
        noise: NoiseSpec {
            sigma_px: 0.0,
            ..NoiseSpec::default()
        },
        ..scenes::default_planar(truth.clone(), args.seed)
    };
    let sim = simulate_planar(&spec)?;
    let TargetGeometry::Chessboard { cols, rows, square } = spec.board else {
        bail!("the demo renders a chessboard");
    };
    println!(
        "simulated: {} views of a {cols}x{rows} chessboard ({square} {} squares), camera {} {}x{}",
        sim.observations.images.len(),
        spec.units,
        truth.model.name(),
        size.width,
        size.height
    );

    let stage = Instant::now();
    let render_options = RenderOptions {
        supersample: 3,
        blur_sigma_px: 0.7,
        noise_sigma: 2.0,
        ..RenderOptions::default()
    };
    let images = render_all(&spec, &sim, &render_options)?;
    println!(
        "rendered:  {} 8-bit images (anti-aliased, 0.7 px blur, 2 grey levels of noise) in {:.2} s",
        images.len(),
        stage.elapsed().as_secs_f64()
    );

    let stage = Instant::now();
    let detected = detect_all(&images, cols, rows, &sim)?;
    let (error_rms, error_max) = detection_error(&detected, &sim);
    println!(
        "detected:  the board in {} of {} images in {:.2} s; corner error against the truth RMS {error_rms:.4} px, max {error_max:.4} px",
        detected.images.len(),
        images.len(),
        stage.elapsed().as_secs_f64()
    );

    let stage = Instant::now();
    let calibration = calibrate_planar(&detected, &sim.target, model, &RefineOptions::default())
        .context("calibrating the detected corners")?;
    println!(
        "calibrated: {} iterations in {:.3} s, RMS reprojection error {:.4} px, sigma0 {:.4} (a priori 1 px), redundancy {}",
        calibration.iterations,
        stage.elapsed().as_secs_f64(),
        calibration.rms_px,
        calibration.sigma0,
        calibration.redundancy
    );
    println!();
    print_parameter_table(&truth, &calibration);
    let raw = projection_difference(&truth, &calibration.camera, 32, 24, false)?;
    let fitted = projection_difference(&truth, &calibration.camera, 32, 24, true)?;
    println!();
    println!("projection difference, estimate vs truth, over a 32 x 24 grid covering the image:");
    println!(
        "  after fitting the rotation between the camera frames (what reconstructions see): RMS {:.4} px, max {:.4} px",
        fitted.rms_px, fitted.max_px
    );
    println!(
        "  intrinsics alone (includes principal-point shifts a rotation absorbs):           RMS {:.4} px, max {:.4} px",
        raw.rms_px, raw.max_px
    );

    if let Some(dir) = &args.output {
        let dir = prepare_output(dir)?;
        write_simulation(&dir, &sim, &serde_json::to_string_pretty(&spec)?)?;
        write_pngs(&dir, &images)?;
        collinear_io::write_json(&dir.join("detections.json"), &detected)?;
        let result = calibration.to_result(&detected, &sim.target.units);
        collinear_io::write_json(&dir.join("calibration.json"), &result)?;
        println!(
            "wrote the images, observations.json (exact), detections.json, target, truth and calibration.json to {}",
            dir.display()
        );
    } else {
        println!("(pass -o DIR to keep the rendered images and the JSON files)");
    }
    println!("done in {:.2} s", start.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

/// Detects the chessboard in every rendered image (on all cores).
fn detect_all(
    images: &[(String, image::GrayImage)],
    cols: u32,
    rows: u32,
    sim: &Simulation,
) -> anyhow::Result<ObservationSet> {
    let options = ChessboardOptions::default();
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = images
            .iter()
            .map(|(name, grey)| {
                let options = &options;
                scope.spawn(move || {
                    detect_chessboard(grey, cols, rows, options)
                        .map(|d| d.map(|d| d.to_observations(name, 0, None)))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join()).collect()
    });
    let mut found = Vec::new();
    for result in results {
        match result {
            Ok(Ok(Some(obs))) => found.push(obs),
            Ok(Ok(None)) => {}
            Ok(Err(e)) => return Err(e.into()),
            Err(_) => bail!("a detection thread failed"),
        }
    }
    Ok(ObservationSet {
        cameras: sim.observations.cameras.clone(),
        images: found,
    })
}

/// RMS and maximum distance of detected corners from their exact projections.
fn detection_error(detected: &ObservationSet, sim: &Simulation) -> (f64, f64) {
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    let mut count = 0usize;
    for image in &detected.images {
        let Some(exact) = sim
            .observations
            .images
            .iter()
            .find(|i| i.name == image.name)
        else {
            continue;
        };
        for p in &image.points {
            if let Some(q) = exact.points.iter().find(|q| q.id == p.id) {
                let d = (Vector2::new(p.u, p.v) - Vector2::new(q.u, q.v)).norm();
                sum += d * d;
                max = max.max(d);
                count += 1;
            }
        }
    }
    if count == 0 {
        return (f64::NAN, f64::NAN);
    }
    ((sum / count as f64).sqrt(), max)
}

fn print_parameter_table(truth: &Camera, calibration: &Calibration) {
    println!(
        "{:<8} {:>14} {:>14} {:>12} {:>10}",
        "param", "truth", "estimate", "sigma", "err/sigma"
    );
    for (i, name) in truth.model.param_names().iter().enumerate() {
        let (t, e, s) = (
            truth.params[i],
            calibration.camera.params[i],
            calibration.param_sigmas[i],
        );
        let ratio = if s > 0.0 {
            format!("{:.2}", (e - t) / s)
        } else {
            "fixed".into()
        };
        println!("{name:<8} {t:>14.6} {e:>14.6} {s:>12.2e} {ratio:>10}");
    }
}
