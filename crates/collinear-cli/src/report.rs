//! `collinear report RESULT`: (re)makes the HTML report from a result file alone; with
//! `--reference CALIB`, a "compared with" section tests whether the two are the same camera
//! ([`collinear_calib::compare_calibrations`], the reference as A).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_calib::{compare_calibrations, CompareOptions, ParameterEstimate};
use collinear_io::{read_json, CalibrationResult};
use collinear_report::{write_report, ComparedWith, ReportOptions};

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
    /// A calibration.json of the same camera to compare with (a "compared with" section).
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Significance level of the comparison's verdict.
    #[arg(long, default_value_t = 0.01)]
    alpha: f64,
}

/// The comparison of `result` (B) with the reference calibration (A).
fn compared_with(
    reference: &std::path::Path,
    result: &CalibrationResult,
    result_path: &std::path::Path,
    alpha: f64,
) -> anyhow::Result<ComparedWith> {
    if !(alpha > 0.0 && alpha < 1.0) {
        bail!("--alpha {alpha}: give a significance level between 0 and 1, e.g. 0.01");
    }
    let reference_result: CalibrationResult = read_json(reference).with_context(|| {
        format!(
            "--reference {}: give a collinear calibration.json (it carries the covariances)",
            reference.display()
        )
    })?;
    let a = ParameterEstimate::from_result(&reference_result, &reference.display().to_string())?;
    let b = ParameterEstimate::from_result(result, &result_path.display().to_string())?;
    let comparison = compare_calibrations(
        &a,
        &b,
        &CompareOptions {
            alpha,
            ..CompareOptions::default()
        },
    )
    .with_context(|| format!("comparing with --reference {}", reference.display()))?;
    let size = b.camera.image_size;
    Ok(ComparedWith {
        reference: reference.display().to_string(),
        image_size: (size.width, size.height),
        comparison,
    })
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
    if let Some(reference) = &args.reference {
        plan.input(reference, "--reference");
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
    let compared_with = match &args.reference {
        Some(reference) => Some(compared_with(reference, &result, &args.result, args.alpha)?),
        None => None,
    };
    let options = ReportOptions {
        overlay_images,
        pixel_pitch_mm: args.pixel_pitch_mm,
        compared_with,
        ..ReportOptions::default()
    };
    write_report(&output, &result, &options)
        .with_context(|| format!("writing the report {}", output.display()))?;
    println!("wrote {}", output.display());
    Ok(ExitCode::SUCCESS)
}
