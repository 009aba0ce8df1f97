//! `collinear calibrate`: observations + target -> a calibrated camera with its precision.
//! Planar targets, three modes: photogrammetric self-calibration (`--mode psc`, the default:
//! robust start, data snooping that lists the rejected points, the lens model chosen by
//! statistics from a table of candidates), the joint refinement of one given model (`--mode
//! joint`), or exactly what cv::calibrateCamera does with the same flags (`--mode opencv`), so a
//! user can switch from OpenCV and compare like with like.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, ValueEnum};
use collinear_calib::{
    calibrate_opencv, calibrate_planar, calibrate_psc, Calibration, OpenCvFlags, PscCalibration,
    PscOptions, RefineOptions,
};
use collinear_camera::LensModel;
use collinear_io::{parse_target_spec, read_json, write_json, ObservationSet, TargetField};
use collinear_sim::board_target;

use crate::simulate::prepare_output;

#[derive(Args)]
pub struct CalibrateArgs {
    /// Observations JSON (from `collinear detect` or `collinear simulate`).
    #[arg(long)]
    observations: PathBuf,
    /// The target: a target JSON file, or a spec such as chessboard:9x6:25mm.
    #[arg(long)]
    target: String,
    /// psc: robust photogrammetric self-calibration with data snooping and model selection;
    /// joint: the chosen --model refined jointly with all poses, weighted by --sigma-px;
    /// opencv: cv::calibrateCamera's model, flags, cost and figures (--flags).
    #[arg(long, value_enum, default_value_t = Mode::Psc)]
    mode: Mode,
    /// Lens model for --mode joint (see `collinear models`).
    #[arg(long, default_value = "opencv5")]
    model: String,
    /// cv::calibrateCamera flags for --mode opencv, e.g. "FIX_ASPECT_RATIO|ZERO_TANGENT_DIST"
    /// (names with or without CALIB_, or OpenCV's numeric mask).
    #[arg(long, default_value = "0")]
    flags: String,
    /// Parameters to hold at their initial value, e.g. "k3,p1,p2".
    #[arg(long, default_value = "")]
    fix: String,
    /// A priori standard deviation of points without their own, pixels. In psc mode, giving it
    /// makes snooping use Baarda's test with it; otherwise psc estimates it (tau test).
    #[arg(long)]
    sigma_px: Option<f64>,
    /// Output folder for calibration.json (created if missing; its parent must exist).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    Psc,
    Joint,
    Opencv,
}

pub fn run(args: &CalibrateArgs) -> anyhow::Result<ExitCode> {
    let observations: ObservationSet = read_json(&args.observations)?;
    observations
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.observations.display()))?;
    let target = load_target(&args.target)?;
    let context = || format!("calibrating {}", args.observations.display());
    let calibration = match args.mode {
        Mode::Psc => {
            let options = PscOptions {
                sigma_px: args.sigma_px,
                ..PscOptions::default()
            };
            let result = calibrate_psc(&observations, &target, &options).with_context(context)?;
            print_psc(&result);
            print_summary(&observations, &result.calibration, "psc");
            result.calibration
        }
        Mode::Joint => {
            let model = LensModel::from_name(&args.model)?;
            let sigma_px = args.sigma_px.unwrap_or(1.0);
            let options = RefineOptions {
                fixed: args
                    .fix
                    .split(',')
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(String::from)
                    .collect(),
                default_sigma_px: sigma_px,
                ..RefineOptions::default()
            };
            let calibration =
                calibrate_planar(&observations, &target, model, &options).with_context(context)?;
            print_summary(
                &observations,
                &calibration,
                &format!("joint, a priori {sigma_px} px"),
            );
            calibration
        }
        Mode::Opencv => {
            let flags: OpenCvFlags = OpenCvFlags::parse(&args.flags)?;
            let result =
                calibrate_opencv(&observations, &target, &flags, None).with_context(context)?;
            print_summary(
                &observations,
                &result.calibration,
                &format!("opencv, flags {}", args.flags),
            );
            println!(
                "OpenCV's figures: rms {:.6} px; per-view errors (px):",
                result.rms
            );
            for (image, error) in observations.images.iter().zip(&result.per_view_errors) {
                println!("  {:<24} {error:.4}", image.name);
            }
            result.calibration
        }
    };
    let dir = prepare_output(&args.output)?;
    let path = dir.join("calibration.json");
    write_json(&path, &calibration.to_result(&observations, &target.units))?;
    println!("wrote {}", path.display());
    Ok(ExitCode::SUCCESS)
}

fn print_psc(result: &PscCalibration) {
    println!(
        "robust stage sigma0 {:.4}; data snooping ({:?} test, critical value {:.2}) rejected {} points, {} remain",
        result.robust_stage_sigma0,
        result.snooping_test,
        result.critical_value,
        result.rejected.len(),
        result.num_observations
    );
    for r in &result.rejected {
        println!(
            "  rejected {:<24} point {:>4}: residual ({:+.2}, {:+.2}) px, test {:.1}",
            r.image, r.id, r.residual_px[0], r.residual_px[1], r.test_value
        );
    }
    println!("models tried (on the cleaned data):");
    println!(
        "  {:<14} {:>3} {:>8} {:>10} {:>7} {:>7}  strongest correlation",
        "model", "n", "sigma0", "BIC", "radial", "signif"
    );
    for (i, t) in result.model_table.iter().enumerate() {
        let correlation = t
            .max_correlation
            .as_ref()
            .map_or(String::new(), |(a, b, rho)| format!("{a}-{b} {rho:+.3}"));
        println!(
            "  {:<14} {:>3} {:>8} {:>10.1} {:>7} {:>7}  {correlation}{}",
            t.model.name(),
            t.num_intrinsics,
            t.sigma0.map_or("-".into(), |s| format!("{s:.4}")),
            t.bic,
            if t.radial_test_passed { "pass" } else { "FAIL" },
            if t.terms_significant { "yes" } else { "no" },
            if i == result.chosen {
                "  <- chosen"
            } else {
                ""
            }
        );
    }
    println!("chosen: {}", result.chosen_reason);
}

fn print_summary(observations: &ObservationSet, calibration: &Calibration, mode: &str) {
    let model = calibration.camera.model;
    println!(
        "{} images, {} points; model {}; mode {mode}; {} iterations",
        observations.images.len(),
        observations.num_observations(),
        model.name(),
        calibration.iterations
    );
    println!(
        "RMS reprojection error {:.4} px; sigma0 {:.4}; redundancy {}",
        calibration.rms_px, calibration.sigma0, calibration.redundancy
    );
    println!("{:<8} {:>16} {:>12}", "param", "value", "sigma");
    for (i, name) in model.param_names().iter().enumerate() {
        let sigma = calibration.param_sigmas[i];
        let sigma_text = if sigma > 0.0 {
            format!("{sigma:.3e}")
        } else {
            "fixed".into()
        };
        println!(
            "{name:<8} {:>16.8} {sigma_text:>12}",
            calibration.camera.params[i]
        );
    }
    println!("per-image RMS (px):");
    for image in &calibration.per_image {
        println!(
            "  {:<24} {:>4} points  {:.4}",
            image.name, image.num_points, image.rms_px
        );
    }
}

fn load_target(spec: &str) -> anyhow::Result<TargetField> {
    if spec.ends_with(".json") {
        let target: TargetField = read_json(std::path::Path::new(spec))?;
        target
            .validate()
            .map_err(|e| anyhow::anyhow!("{spec}: {e}"))?;
        return Ok(target);
    }
    let (geometry, units) = parse_target_spec(spec).map_err(anyhow::Error::msg)?;
    Ok(board_target(&geometry, &units)?)
}
