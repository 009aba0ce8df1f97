//! `collinear calibrate`: images (or observations) + target -> a calibrated camera with its
//! precision, its analysis, the exports and the report. Planar targets, three modes:
//! photogrammetric self-calibration (`--mode psc`, the default: robust start, data snooping that
//! lists the rejected points, the lens model chosen by statistics from a table of candidates),
//! the joint refinement of one given model (`--mode joint`), or exactly what cv::calibrateCamera
//! does with the same flags (`--mode opencv`), so a user can switch from OpenCV and compare like
//! with like. Everything is computed before anything is written, and the output folder gets
//! all its files or none.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use collinear_calib::{
    analyse_calibration, analyse_psc, calibrate_opencv, calibrate_planar, calibrate_psc,
    AnalysisOptions, Calibration, OpenCvFlags, PscCalibration, PscOptions, RefineOptions,
};
use collinear_camera::{ImageSize, LensModel};
use collinear_io::{
    parse_target_spec, read_corners_vnl, read_json, CalibrationResult, ObservationSet, TargetField,
    VnlOptions,
};
use collinear_sim::board_target;

use crate::detect::{detect_images, grid_of, DetectOptions};
use crate::outputs::{
    build_outputs, check_output_dir, print_written, write_outputs, OutputOptions,
};

#[derive(Args)]
pub struct CalibrateArgs {
    /// Images of the target (PNG, JPEG, TIFF), all from one camera; or give --observations.
    images: Vec<PathBuf>,
    /// Observations instead of images: JSON (from `collinear detect` or `collinear simulate`) or
    /// mrcal's corners.vnl (needs --image-size).
    #[arg(long)]
    observations: Option<PathBuf>,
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
    /// Image size WxH, for observations that do not record it (mrcal's corners.vnl).
    #[arg(long, value_parser = parse_size)]
    image_size: Option<ImageSize>,
    /// Pixel pitch of the sensor in mm, for the photogrammetric summary and the report in
    /// millimetres (without it they are in pixels).
    #[arg(long)]
    pixel_pitch_mm: Option<f64>,
    /// Skip the cross-validation (calibrating disjoint halves of the images), which costs two
    /// more calibrations.
    #[arg(long)]
    no_cross_validation: bool,
    /// psc: estimate the target's points too (a board that is not flat or not printed to
    /// scale), with a minimal datum on three board points, as calibrateCameraRO does.
    #[arg(long)]
    estimate_target: bool,
    /// Check the predicted projection uncertainty by N Monte Carlo recalibrations with
    /// simulated noise (0: off). Costs N calibrations.
    #[arg(long, default_value_t = 0)]
    monte_carlo: usize,
    /// Output folder (created if missing; its parent must exist): calibration.json, camera.yml
    /// (OpenCV), cameras.txt (COLMAP), camera.cameramodel (mrcal), camchain.yaml (Kalibr),
    /// summary.txt and report.html.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    Psc,
    Joint,
    Opencv,
}

/// `WIDTHxHEIGHT` in pixels, e.g. `640x480`.
pub fn parse_size(text: &str) -> Result<ImageSize, String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{text:?} is not WIDTHxHEIGHT, e.g. 640x480"))?;
    let pixels = |s: &str| {
        s.trim()
            .parse::<u32>()
            .ok()
            .filter(|v| *v > 0)
            .ok_or_else(|| format!("{text:?}: {s:?} is not a positive whole number of pixels"))
    };
    Ok(ImageSize {
        width: pixels(w)?,
        height: pixels(h)?,
    })
}

/// How one calibration is made, whatever its input.
#[derive(Clone, Debug)]
pub struct Settings {
    pub mode: Mode,
    pub model: String,
    pub flags: String,
    pub fix: String,
    pub sigma_px: Option<f64>,
    pub cross_validation: bool,
    pub estimate_target: bool,
    pub monte_carlo_runs: usize,
}

/// Observations with the target they measure, and the images they came from (if any).
pub struct Inputs {
    pub observations: ObservationSet,
    pub target: TargetField,
    /// The target as the user gave it (a spec or a file name), recorded in the result.
    pub target_spec: String,
    pub images: Vec<PathBuf>,
}

pub fn run(args: &CalibrateArgs) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    check_output_dir(&args.output)?;
    let inputs = match (&args.observations, args.images.is_empty()) {
        (Some(_), false) => bail!(
            "give either images or --observations, not both (the images would be detected again)"
        ),
        (None, true) => bail!(
            "nothing to calibrate: give the images (collinear calibrate --target SPEC IMAGES... -o OUT) or --observations FILE"
        ),
        (Some(path), true) => observation_inputs(path, &args.target, args.image_size)?,
        (None, false) => image_inputs(&args.images, &args.target, args.sigma_px)?,
    };
    let settings = Settings {
        mode: args.mode,
        model: args.model.clone(),
        flags: args.flags.clone(),
        fix: args.fix.clone(),
        sigma_px: args.sigma_px,
        cross_validation: !args.no_cross_validation,
        estimate_target: args.estimate_target,
        monte_carlo_runs: args.monte_carlo,
    };
    if args.estimate_target && args.mode != Mode::Psc {
        bail!("--estimate-target needs --mode psc");
    }
    let result = calibrate(&inputs, &settings)?;
    let options = OutputOptions {
        pixel_pitch_mm: args.pixel_pitch_mm,
        images: inputs.images.clone(),
    };
    let outputs = build_outputs(&result, &options)?;
    write_outputs(&args.output, &outputs.files)?;
    print_written(&args.output, &outputs);
    eprintln!("done in {:.2} s", start.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

/// Reads an observations file (JSON, or corners.vnl with the image size) and the target.
pub fn observation_inputs(
    path: &Path,
    target_spec: &str,
    image_size: Option<ImageSize>,
) -> anyhow::Result<Inputs> {
    let target = load_target(target_spec)?;
    let is_vnl = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vnl"));
    let mut observations: ObservationSet = if is_vnl {
        let Some(image_size) = image_size else {
            bail!(
                "{}: corners.vnl files do not record the image size; give it with --image-size WxH",
                path.display()
            );
        };
        let (cols, rows) = grid_of(&target.geometry);
        if cols == 0 || rows == 0 {
            bail!(
                "{}: a corners.vnl needs a board target (chessboard, circles, acircles, charuco, aprilgrid), not a 3D field",
                path.display()
            );
        }
        read_corners_vnl(
            path,
            &VnlOptions {
                cols,
                rows,
                base_sigma_px: 1.0,
                image_size,
            },
        )?
    } else {
        read_json(path)?
    };
    if let Some(size) = image_size {
        for camera in &mut observations.cameras {
            camera.image_size = size;
        }
    }
    if let Some(camera) = observations
        .cameras
        .iter()
        .find(|c| c.image_size.width == 0 || c.image_size.height == 0)
    {
        bail!(
            "{}: camera \"{}\" has no image size; give it with --image-size WxH",
            path.display(),
            camera.name
        );
    }
    observations
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(Inputs {
        observations,
        target,
        target_spec: target_spec.to_string(),
        images: Vec::new(),
    })
}

/// Detects the target in the images (progress on stderr). Errors when no image shows it.
pub fn image_inputs(
    images: &[PathBuf],
    target_spec: &str,
    sigma_px: Option<f64>,
) -> anyhow::Result<Inputs> {
    let target = load_target(target_spec)?;
    let geometry = target.geometry.clone();
    let stage = Instant::now();
    eprintln!("detecting {target_spec} in {} images...", images.len());
    let options = DetectOptions {
        sigma_px,
        progress: true,
        overlay_dir: None,
    };
    let run = detect_images(images, &target, &geometry, &options)?;
    for (path, why) in &run.failures {
        eprintln!("  {}: {why}", path.display());
    }
    let found = run.observations.images.len();
    if found == 0 {
        if run.not_found == 0 {
            bail!(
                "none of the {} images could be read (see the messages above); give PNG, JPEG or TIFF files",
                images.len()
            );
        }
        bail!(
            "no {target_spec} was found in any of the {} images (first: {}); check the target's size (inner corners for a chessboard, squares for ChArUco) and that the whole target is visible (`collinear detect --overlays DIR` shows what was seen)",
            images.len(),
            images[0].display()
        );
    }
    let size = run.observations.cameras[0].image_size;
    eprintln!(
        "found the target in {found} of {} images ({}x{} px) in {:.2} s",
        images.len(),
        size.width,
        size.height,
        stage.elapsed().as_secs_f64()
    );
    let used = images
        .iter()
        .filter(|p| !run.failures.iter().any(|(f, _)| f == *p))
        .cloned()
        .collect();
    Ok(Inputs {
        observations: run.observations,
        target,
        target_spec: target_spec.to_string(),
        images: used,
    })
}

/// Calibrates and analyses (progress on stderr, the tables on stdout).
pub fn calibrate(inputs: &Inputs, settings: &Settings) -> anyhow::Result<CalibrationResult> {
    let (observations, target) = (&inputs.observations, &inputs.target);
    let context = || format!("calibrating {} images", observations.images.len());
    let analysis = AnalysisOptions {
        sigma_px: settings.sigma_px,
        cross_validation: settings.cross_validation,
        monte_carlo_runs: settings.monte_carlo_runs,
        ..AnalysisOptions::default()
    };
    let stage = Instant::now();
    eprintln!(
        "calibrating ({} mode)...",
        format!("{:?}", settings.mode).to_lowercase()
    );
    let mut result = match settings.mode {
        Mode::Psc => {
            let options = PscOptions {
                sigma_px: settings.sigma_px,
                estimate_target: settings.estimate_target,
                ..PscOptions::default()
            };
            let psc = calibrate_psc(observations, target, &options).with_context(context)?;
            print_psc(&psc);
            print_summary(observations, &psc.calibration, "psc");
            eprintln!(
                "analysing (statistics, uncertainty, diagnostics{})...",
                if settings.cross_validation {
                    ", cross-validation"
                } else {
                    ""
                }
            );
            analyse_psc(observations, target, &psc, &analysis)
                .context("analysing the calibration")?
        }
        Mode::Joint => {
            let model = LensModel::from_name(&settings.model)?;
            let sigma_px = settings.sigma_px.unwrap_or(1.0);
            let options = RefineOptions {
                fixed: settings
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
                calibrate_planar(observations, target, model, &options).with_context(context)?;
            print_summary(
                observations,
                &calibration,
                &format!("joint, a priori {sigma_px} px"),
            );
            eprintln!("analysing...");
            let analysis = AnalysisOptions {
                sigma_px: Some(sigma_px),
                ..analysis
            };
            analyse_calibration(observations, target, &calibration, "joint", &analysis)
                .context("analysing the calibration")?
        }
        Mode::Opencv => {
            let flags: OpenCvFlags = OpenCvFlags::parse(&settings.flags)?;
            let opencv =
                calibrate_opencv(observations, target, &flags, None).with_context(context)?;
            print_summary(
                observations,
                &opencv.calibration,
                &format!("opencv, flags {}", settings.flags),
            );
            println!(
                "OpenCV's figures: rms {:.6} px; per-view errors (px):",
                opencv.rms
            );
            for (image, error) in observations.images.iter().zip(&opencv.per_view_errors) {
                println!("  {:<24} {error:.4}", image.name);
            }
            eprintln!("analysing...");
            analyse_calibration(
                observations,
                target,
                &opencv.calibration,
                "opencv",
                &analysis,
            )
            .context("analysing the calibration")?
        }
    };
    result.target = inputs.target_spec.clone();
    print_analysis(&result);
    eprintln!(
        "calibrated and analysed in {:.2} s",
        stage.elapsed().as_secs_f64()
    );
    Ok(result)
}

/// The analysis in a few lines: the sigma0 test, uncertainty, cross-validation, warnings.
fn print_analysis(result: &CalibrationResult) {
    if let Some(t) = &result.sigma0_test {
        println!(
            "sigma0 test: sigma0 {:.4} against {} ({} at {:.0}%: accepted range {:.4}..{:.4})",
            result.sigma0,
            t.a_priori,
            if t.passed { "passed" } else { "FAILED" },
            100.0 * (1.0 - t.alpha),
            t.lower,
            t.upper
        );
    }
    if let Some(u) = &result.projection_uncertainty {
        println!(
            "projection uncertainty over the image: rms {:.4} px, max {:.4} px",
            u.rms_px, u.max_px
        );
    }
    if let Some(cv) = &result.cross_validation {
        println!(
            "cross-validation ({}): halves differ by rms {:.4} px, max {:.4} px{}",
            cv.split,
            cv.rms_px,
            cv.max_px,
            cv.predicted_rms_px
                .map_or(String::new(), |p| format!(" (predicted {p:.4} px)"))
        );
    }
    for w in &result.warnings {
        println!("warning: {}\n    what to do: {}", w.message, w.remedy);
    }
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
