//! `collinear`: metrically rigorous camera calibration and photogrammetric bundle adjustment.
//!
//! Exit codes: 0 success; 1 the command ran but its result is unusable; 2 error (bad input,
//! I/O). Errors print their whole cause chain and, where one exists, the fix.

mod bal;
mod calibrate;
mod compare;
mod dates;
mod demo;
mod detect;
mod field;
mod history;
mod limits;
mod models;
mod output_set;
mod outputs;
mod paths;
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
    /// Compare two calibrations: their projection difference over the image and, with
    /// covariances, whether they are the same camera (Hotelling's T^2, z-scores).
    Compare(compare::CompareArgs),
    /// A series of calibrations of one camera: control charts, step and drift per parameter.
    History(history::HistoryArgs),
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
        Command::History(args) => history::run(&args),
        Command::Undistort(args) => undistort::run(&args),
        Command::Rectify(args) => rectify::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Models(args) => models::run(&args),
        Command::Bal(args) => bal::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {}", error_text(&err));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes, "a: b: c", leaving out a cause whose text the message before it
/// already carries (library errors often say their source's message and also expose it as
/// the source, which would print it twice).
fn error_text(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Inner;
    impl std::fmt::Display for Inner {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "point 21 is behind the camera")
        }
    }
    impl std::error::Error for Inner {}

    #[derive(Debug)]
    struct Outer(Inner);
    impl std::fmt::Display for Outer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "bundle adjustment: {}", self.0)
        }
    }
    impl std::error::Error for Outer {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let err = anyhow::Error::new(Outer(Inner)).context("adjusting the field network");
        assert_eq!(
            error_text(&err),
            "adjusting the field network: bundle adjustment: point 21 is behind the camera"
        );
    }
}
