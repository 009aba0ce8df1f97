//! `collinear report RESULT`: (re)makes the HTML report from a result file alone.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_io::{read_json, CalibrationResult};
use collinear_report::{write_report, ReportOptions};

use crate::paths::PathPlan;

#[derive(Args)]
pub struct ReportArgs {
    /// A calibration.json written by `collinear calibrate`.
    result: PathBuf,
    /// The report to write; default: report.html beside the result.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Folder of the calibrated images, for the reprojection overlays (files matched by name).
    #[arg(long)]
    images: Option<PathBuf>,
    /// Pixel pitch of the sensor in mm, for the photogrammetric view in millimetres.
    #[arg(long)]
    pixel_pitch_mm: Option<f64>,
}

pub fn run(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let output = args.output.clone().unwrap_or_else(|| {
        args.result
            .parent()
            .map_or_else(|| PathBuf::from("report.html"), |p| p.join("report.html"))
    });
    let mut plan = PathPlan::new();
    plan.input(&args.result, "result")
        .output_file(&output, "-o");
    if let Some(dir) = &args.images {
        plan.input(dir, "--images");
    }
    plan.check()?;
    if output.is_dir() {
        bail!(
            "-o {} is a folder; give the report's file path",
            output.display()
        );
    }
    let result: CalibrationResult = read_json(&args.result)?;
    let overlay_images = match &args.images {
        Some(dir) => {
            let entries = std::fs::read_dir(dir)
                .with_context(|| format!("reading the image folder {}", dir.display()))?;
            let mut paths: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| result.images.iter().any(|i| i.name == n))
                })
                .collect();
            paths.sort();
            if paths.is_empty() {
                eprintln!(
                    "note: no file in {} has the name of a calibrated image; the report has no overlays",
                    dir.display()
                );
            }
            paths
        }
        None => Vec::new(),
    };
    let options = ReportOptions {
        overlay_images,
        pixel_pitch_mm: args.pixel_pitch_mm,
        ..ReportOptions::default()
    };
    write_report(&output, &result, &options)
        .with_context(|| format!("writing the report {}", output.display()))?;
    println!("wrote {}", output.display());
    Ok(ExitCode::SUCCESS)
}
