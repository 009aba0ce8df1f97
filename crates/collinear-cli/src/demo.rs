//! `collinear demo`: the main job on an embedded default. Today: simulate a chessboard capture
//! with a known camera, render its images, calibrate from the simulated correspondences
//! (closed form, then joint refinement), and say how close the estimate is to the truth.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use collinear_calib::{calibrate_planar, projection_difference, Calibration, RefineOptions};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::write_atomic;
use collinear_sim::{simulate_planar, RenderOptions};

use crate::scenes;
use crate::simulate::{prepare_output, render_all, write_simulation};

#[derive(Args)]
pub struct DemoArgs {
    /// Keep the rendered images, the simulation files and the calibration in this folder.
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
    let spec = scenes::default_planar(truth.clone(), args.seed);
    let sim = simulate_planar(&spec)?;
    println!(
        "simulated: {} images of a {} chessboard, {} corners, {} px noise, camera {} {}x{}",
        sim.observations.images.len(),
        board_text(&spec.board),
        sim.observations.num_observations(),
        spec.noise.sigma_px,
        truth.model.name(),
        size.width,
        size.height
    );

    let render_start = Instant::now();
    let render_options = RenderOptions {
        supersample: 3,
        blur_sigma_px: 0.5,
        noise_sigma: 1.5,
        ..RenderOptions::default()
    };
    let images = render_all(&spec, &sim, &render_options)?;
    println!(
        "rendered:  {} anti-aliased 8-bit images in {:.2} s",
        images.len(),
        render_start.elapsed().as_secs_f64()
    );

    let calib_start = Instant::now();
    let calibration = calibrate_planar(
        &sim.observations,
        &sim.target,
        model,
        &RefineOptions::default(),
    )
    .context("calibrating the simulated capture")?;
    println!(
        "calibrated: {} iterations in {:.3} s, RMS reprojection error {:.3} px, sigma0 {:.3} (a priori 1 px), redundancy {}",
        calibration.iterations,
        calib_start.elapsed().as_secs_f64(),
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
        for (name, png) in &images {
            write_atomic(&dir.join(name), png)?;
        }
        let result = calibration.to_result(&sim.observations, &sim.target.units);
        collinear_io::write_json(&dir.join("calibration.json"), &result)?;
        println!(
            "wrote the images, observations, target, truth and calibration.json to {}",
            dir.display()
        );
    } else {
        println!("(pass -o DIR to keep the rendered images and the JSON files)");
    }
    println!("done in {:.2} s", start.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

fn board_text(board: &collinear_io::TargetGeometry) -> String {
    match board {
        collinear_io::TargetGeometry::Chessboard { cols, rows, square } => {
            format!("{cols}x{rows} ({square} mm squares)")
        }
        collinear_io::TargetGeometry::CircleGrid {
            cols,
            rows,
            spacing,
            ..
        } => {
            format!("{cols}x{rows} circle grid ({spacing} mm spacing)")
        }
        collinear_io::TargetGeometry::Field3d => "3D field".into(),
    }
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
