//! `collinear`: metrically rigorous camera calibration and photogrammetric bundle adjustment.
//!
//! Exit codes: 0 success; 1 the command ran but its result is unusable; 2 error (bad input,
//! I/O). Errors print their whole cause chain and, where one exists, the fix.

mod bal;
mod calibrate;
mod compare;
mod demo;
mod detect;
mod field;
mod models;
mod outputs;
mod rectify;
mod report;
mod rig;
mod scenes;
mod simulate;
mod undistort;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "collinear",
    version,
    about = "Metrically rigorous camera calibration and photogrammetric bundle adjustment",
    long_about = "Metrically rigorous camera calibration and photogrammetric bundle adjustment.\n\n\
        Start with `collinear demo`: it simulates a capture, calibrates it, and compares the result with the truth.\n\
        Conventions: pixel (0,0) is the centre of the top-left pixel; camera x right, y down, z forward;\n\
        poses are cam_from_world (p_cam = R p_world + t); angles in radians inside, degrees when printed."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a chessboard capture (rendered images), calibrate it, and compare with the truth.
    Demo(demo::DemoArgs),
    /// Find a target (chessboard, circle grid) in images and write its observations.
    Detect(detect::DetectArgs),
    /// Calibrate a camera (or, with --rig, cameras mounted together) from images or observations
    /// of a target: result, exports, report.
    Calibrate(calibrate::CalibrateArgs),
    /// (Re)make the HTML report of a calibration result.
    Report(report::ReportArgs),
    /// Compare two calibrations: their projection difference over the image.
    Compare(compare::CompareArgs),
    /// Write undistorted images.
    Undistort(undistort::UndistortArgs),
    /// Write rectified stereo pairs (rows aligned) with a rig calibration (rig.json).
    Rectify(rectify::RectifyArgs),
    /// Make calibration problems with known truth: observations, target and truth as JSON.
    Simulate(simulate::SimulateArgs),
    /// List the lens models and their parameters.
    Models(models::ModelsArgs),
    /// Bundle-adjust a Bundle Adjustment in the Large (BAL) problem and report as Ceres does.
    Bal(bal::BalArgs),
}

/// Output piped into a program that stops reading (`collinear ... | head`) ends collinear
/// quietly, as Unix tools do, instead of failing on the broken pipe.
#[cfg(unix)]
fn restore_default_sigpipe() {
    // SAFETY: called once at start-up, before any other thread exists; SIG_DFL is a valid
    // disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_default_sigpipe() {}

fn main() -> ExitCode {
    restore_default_sigpipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Detect(args) => detect::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Compare(args) => compare::run(&args),
        Command::Undistort(args) => undistort::run(&args),
        Command::Rectify(args) => rectify::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Models(args) => models::run(&args),
        Command::Bal(args) => bal::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
