//! `collinear demo`: the main job on an embedded default. Simulate a chessboard capture with a
//! known camera, render its images, and run on them exactly what `collinear calibrate --target
//! target.json IMAGES... -o DIR` runs (detect, calibrate, analyse, export, report), then say how
//! close the result came to the truth.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;
use clap::Args;
use collinear_calib::{projection_difference, ModelRule};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::{CalibrationResult, ObservationSet, TargetGeometry};
use collinear_sim::{simulate_planar, NoiseSpec, RenderOptions, Simulation};
use nalgebra::Vector2;

use crate::calibrate::{calibrate, image_inputs, Mode, Settings};
use crate::output_set::OutputSet;
use crate::outputs::{build_outputs, print_written, write_outputs, OutputOptions};
use crate::scenes;
use crate::simulate::{render_all, write_pngs, write_simulation};

#[derive(Args)]
pub struct DemoArgs {
    /// Write the rendered images, the simulation files and the calibration's outputs here
    /// (default: a new folder in the system's temporary folder).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Random seed of the simulated capture.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Lens model of the simulated camera (see `collinear models`); with --mode joint also the
    /// model calibrated.
    #[arg(long, default_value = "opencv5")]
    model: String,
    /// How to calibrate, as `collinear calibrate --mode`. psc (the default) chooses the lens
    /// model itself, as a user's calibration would; joint refines the true model, so every
    /// parameter can be compared with the truth.
    #[arg(long, value_enum, default_value_t = Mode::Psc)]
    mode: Mode,
}

pub fn run(args: &DemoArgs) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let dir = args.output.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("collinear-demo-{}", std::process::id()))
    });
    let mut set = OutputSet::begin(&dir, "demo")?;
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
        supersample: 2,
        blur_sigma_px: 0.7,
        noise_sigma: 2.0,
        ..RenderOptions::default()
    };
    let images = render_all(&spec, &sim, &render_options)?;
    write_simulation(&mut set, &sim, &serde_json::to_string_pretty(&spec)?)?;
    write_pngs(&mut set, &images)?;
    println!(
        "rendered:  {} 8-bit images (anti-aliased, 0.7 px blur, 2 grey levels of noise) in {:.2} s, for {}",
        images.len(),
        stage.elapsed().as_secs_f64(),
        dir.display()
    );

    // From here on: what `collinear calibrate --target target.json IMAGES... -o DIR` does, on
    // the files staged for DIR; the result names DIR's target file.
    let staged = set.dir()?;
    let paths: Vec<PathBuf> = images.iter().map(|(name, _)| staged.join(name)).collect();
    let stage = Instant::now();
    let mut inputs = image_inputs(
        &paths,
        &staged.join("target.json").to_string_lossy(),
        None,
        false,
    )?;
    inputs.target_spec = dir.join("target.json").to_string_lossy().into_owned();
    let (error_rms, error_max) = detection_error(&inputs.observations, &sim);
    println!(
        "detected:  the board in {} of {} images in {:.2} s; corner error against the truth RMS {error_rms:.4} px, max {error_max:.4} px",
        inputs.observations.images.len(),
        images.len(),
        stage.elapsed().as_secs_f64()
    );
    let settings = Settings {
        mode: args.mode,
        model: Some(args.model.clone()),
        flags: "0".into(),
        fix: String::new(),
        sigma_px: None,
        cross_validation: true,
        estimate_target: false,
        monte_carlo_runs: 0,
        board_warp: true,
        model_rule: ModelRule::default(),
        uncertainty_distance: None,
        max_memory_bytes: collinear_geom::DEFAULT_MAX_MEMORY_BYTES,
    };
    let stage = Instant::now();
    let result = calibrate(&inputs, &settings)?;
    println!(
        "calibrated: {} mode, model {}, in {:.2} s, RMS reprojection error {:.4} px, sigma0 {:.4}, redundancy {}",
        result.mode,
        result.camera.model,
        stage.elapsed().as_secs_f64(),
        result.rms_px,
        result.sigma0,
        result.redundancy
    );
    let outputs = build_outputs(
        &result,
        &OutputOptions {
            pixel_pitch_mm: None,
            images: inputs.images.clone(),
        },
    )?;
    write_outputs(set, &outputs.files)?;
    println!();
    let estimate = result.camera.to_camera().map_err(anyhow::Error::msg)?;
    print_parameter_table(&truth, &estimate, &result);
    let raw = projection_difference(&truth, &estimate, 32, 24, false)?;
    let fitted = projection_difference(&truth, &estimate, 32, 24, true)?;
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
    println!();
    print_written(&dir, &outputs);
    println!("done in {:.2} s", start.elapsed().as_secs_f64());
    Ok(crate::calibrate::verdict_exit_code(&result))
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

/// Truth, estimate and error in predicted sigmas, parameter by parameter, when the calibration
/// chose the true model; otherwise the projection difference below is the comparison.
fn print_parameter_table(truth: &Camera, estimate: &Camera, result: &CalibrationResult) {
    if estimate.model != truth.model {
        println!(
            "the calibration chose {} (the truth is {}): the projection difference compares them",
            estimate.model.name(),
            truth.model.name()
        );
        return;
    }
    println!(
        "{:<8} {:>14} {:>14} {:>12} {:>10}",
        "param", "truth", "estimate", "sigma", "err/sigma"
    );
    for (i, name) in truth.model.param_names().iter().enumerate() {
        let (t, e) = (truth.params[i], estimate.params[i]);
        let s = result
            .sigmas
            .get(*name)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0);
        let ratio = if s > 0.0 {
            format!("{:.2}", (e - t) / s)
        } else {
            "fixed".into()
        };
        println!("{name:<8} {t:>14.6} {e:>14.6} {s:>12.2e} {ratio:>10}");
    }
}
