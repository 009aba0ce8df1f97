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
    analyse_calibration, analyse_psc, calibrate_opencv_with, calibrate_planar, calibrate_psc,
    AnalysisOptions, CalibError, Calibration, InformationCriterion, ModelRule, ModelTrial,
    OpenCvFlags, PscCalibration, PscOptions, RefineOptions,
};
use collinear_camera::{ImageSize, LensModel};
use collinear_export::read_opencv_points;
use collinear_geom::LmOptions;
use collinear_io::{
    check_observations_against_target, read_corners_vnl, read_json, read_observation_csv,
    CalibrationResult, ObservationSet, ScaleBar, TargetField, VnlOptions,
};
use collinear_io::{read_control_points, read_pm_export_sized};
use collinear_network::{network_from_pm, to_brown, CorrectionCamera, NetworkError};
use collinear_solve::{BlockId, SolveError};

use crate::detect::{detect_images, grid_of, load_target, DetectOptions};
use crate::field::{calibrate_field, is_field, FieldSettings, PM_CAMERA_MODEL};
use crate::output_set::OutputSet;
use crate::outputs::{build_outputs, print_written, write_outputs, OutputOptions};
use crate::paths::PathPlan;

#[derive(Args)]
pub struct CalibrateArgs {
    /// Images of the target (PNG, JPEG, TIFF), all from one camera (with --rig: of every camera,
    /// in one list); or give --observations.
    images: Vec<PathBuf>,
    /// Observations instead of images, by extension or content: collinear JSON (from `collinear
    /// detect` or `collinear simulate`), mrcal's corners.vnl (needs --image-size), CSV
    /// (`image,id,u,v[,sigma]` with a header, or `image,u,v[,sigma]` in board order), or OpenCV
    /// FileStorage YAML/XML (the calibration sample's image_points, OpenCV's corner files and
    /// lists, one 2-channel matrix per image). The image size is the file's, else --image-size,
    /// else that of the images the file names beside it.
    #[arg(long)]
    observations: Option<PathBuf>,
    /// The target: a spec such as chessboard:9x6:25mm, or a target JSON file. A JSON target with
    /// `field3d` or `dot_field` geometry (points with roles control, check, free) is calibrated by
    /// the photogrammetric network adjustment (self-calibration, control as surveyed, check
    /// points withheld and compared).
    #[arg(long)]
    target: String,
    /// psc: robust photogrammetric self-calibration with data snooping and model selection;
    /// joint: the chosen --model refined jointly with all poses, weighted by --sigma-px;
    /// opencv: cv::calibrateCamera's model, flags, cost and figures (--flags).
    #[arg(long, value_enum, default_value_t = Mode::Psc)]
    mode: Mode,
    /// Lens model (see `collinear models`): for --mode joint [default: opencv5 for a board,
    /// brown-k3-p for a 3D field]; for a 3D field in --mode psc it replaces the candidates
    /// (psc's Brown candidates: brown-k1, -k2, -k3, -k2-p, -k2-b, -k3-p, -k3-b, -k2-p-b,
    /// -k3-p-b) with this one model.
    #[arg(long)]
    model: Option<String>,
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
    /// Image size WxH, for observations that do not record it (corners.vnl, CSV, OpenCV corner
    /// files); it overrides the file's.
    #[arg(long, value_parser = parse_size)]
    image_size: Option<ImageSize>,
    /// Pixel pitch of the sensor in mm, for the photogrammetric summary and the report in
    /// millimetres (without it they are in pixels).
    #[arg(long)]
    pixel_pitch_mm: Option<f64>,
    /// Refuse (exit 2, before allocating) an adjustment whose dense Jacobian and normal matrix
    /// need more than this many GiB; the message gives the estimate.
    #[arg(long, default_value_t = 8.0, value_name = "GIB")]
    max_memory_gb: f64,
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
    /// psc: do not test for (and estimate) a sagging board (mrcal's two-parameter parabolic
    /// warp); by default a warp is estimated when it is significant, moves the points by at
    /// least the noise and both halves of the images agree on it.
    #[arg(long)]
    no_board_warp: bool,
    /// psc (boards and 3D fields): the information criterion that ranks the acceptable lens
    /// models [possible values: aic, bic; default aic]: aic has the smallest expected prediction
    /// error, bic looks for the most probable model and drops small real terms more often.
    #[arg(long, value_parser = parse_criterion)]
    criterion: Option<InformationCriterion>,
    /// psc: |t| above which an additional parameter group is significant [default: 2]; with
    /// --criterion bic and 3 the rule of collinear before AIC became the default.
    #[arg(long, value_name = "T")]
    t_critical: Option<f64>,
    /// Give the projection uncertainty for points at this distance from the camera (target
    /// units, e.g. 1000 for 1 m with a target in mm) instead of at infinity.
    #[arg(long, value_name = "D")]
    uncertainty_distance: Option<f64>,
    /// Calibrate cameras rigidly mounted together (a stereo pair, a multi-camera head) from
    /// synchronised views: the camera names, e.g. left,right. An image belongs to the camera
    /// whose name its file name starts with, and the rest of the name is its frame
    /// (left01.jpg, right01.jpg: frame 01 of cameras left and right). Writes rig.json,
    /// stereo.yml (OpenCV, two cameras), camchain.yaml (Kalibr), summary.txt and report.html.
    #[arg(long, value_name = "NAMES")]
    rig: Option<String>,
    /// With --rig: hold each camera's intrinsics at these calibrations (one file per camera, in
    /// --rig order: calibration.json, OpenCV YAML or mrcal .cameramodel) and adjust only the
    /// rig (OpenCV's CALIB_FIX_INTRINSIC).
    #[arg(long, value_name = "FILES", requires = "rig")]
    fix_intrinsics: Option<String>,
    /// 3D field: hold the camera at the values of the PhotoModeler export given as
    /// --observations (PhotoModeler's and DBAT's "Calibration: off") and adjust only the
    /// orientations and points.
    #[arg(long)]
    hold_camera: bool,
    /// 3D field: no data snooping; every observation is adjusted (as PhotoModeler and DBAT do).
    #[arg(long)]
    no_snooping: bool,
    /// 3D field: adjust a free network (inner constraints): the control points only start
    /// the adjustment and are compared with it afterwards, so the survey cannot strain the
    /// network. Its scale comes from the scale bars when there are any.
    #[arg(long)]
    free_network: bool,
    /// 3D field: a scale bar, the calibrated distance between two target points:
    /// FROM,TO,LENGTH[,SIGMA] in target units, e.g. 101,102,1500.012,0.005. Repeat for more
    /// bars; they add to the target file's "scale_bars". In a free network the bars set the
    /// scale (and, two or more, adjust its shape as distance observations); otherwise they
    /// check the control's.
    #[arg(long, value_name = "FROM,TO,LENGTH[,SIGMA]", value_parser = parse_scale_bar)]
    scale_bar: Vec<ScaleBar>,
    /// Output folder (created if missing; its parent must exist): calibration.json, camera.yml
    /// (OpenCV), cameras.txt (COLMAP), camera.cameramodel (mrcal), camchain.yaml (Kalibr),
    /// summary.txt and report.html.
    #[arg(short, long)]
    output: PathBuf,
    /// Fail (exit 2, nothing written), naming the images, when any image cannot be read or
    /// shows no target, instead of calibrating with the others.
    #[arg(long, alias = "all-required")]
    require_all: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    Psc,
    Joint,
    Opencv,
}

/// The model rule of `--criterion` and `--t-critical`, psc's defaults where not given; refused
/// outside psc mode, where no model is chosen.
fn model_rule(args: &CalibrateArgs) -> anyhow::Result<ModelRule> {
    let given = args.criterion.is_some() || args.t_critical.is_some();
    if given && args.mode != Mode::Psc {
        bail!("--criterion and --t-critical choose among lens models, which only --mode psc does (give --model for one model)");
    }
    let default = ModelRule::default();
    let rule = ModelRule {
        criterion: args.criterion.unwrap_or(default.criterion),
        t_critical: args.t_critical.unwrap_or(default.t_critical),
    };
    if let Some(problem) = rule.problem() {
        bail!("--t-critical: {problem}");
    }
    Ok(rule)
}

fn parse_criterion(text: &str) -> Result<InformationCriterion, String> {
    InformationCriterion::from_name(text)
        .ok_or_else(|| format!("{text:?} is not a criterion: give aic or bic"))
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

/// `FROM,TO,LENGTH[,SIGMA]`: a scale bar between two target points, in target units.
pub fn parse_scale_bar(text: &str) -> Result<ScaleBar, String> {
    let syntax = "a scale bar is FROM,TO,LENGTH[,SIGMA] (two point ids, the calibrated length and its sigma in target units), e.g. 101,102,1500.012,0.005";
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if !(3..=4).contains(&parts.len()) {
        return Err(format!("{text:?}: {syntax}"));
    }
    let id = |s: &str| {
        s.parse::<u32>()
            .map_err(|_| format!("{text:?}: {s:?} is not a point id; {syntax}"))
    };
    let number = |s: &str, what: &str, ok: fn(f64) -> bool| {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && ok(*v))
            .ok_or_else(|| format!("{text:?}: {s:?} is not {what}; {syntax}"))
    };
    Ok(ScaleBar {
        from: id(parts[0])?,
        to: id(parts[1])?,
        length: number(parts[2], "a length > 0", |v| v > 0.0)?,
        sigma: parts
            .get(3)
            .map(|s| number(s, "a sigma >= 0", |v| v >= 0.0))
            .transpose()?,
    })
}

/// How one calibration is made, whatever its input.
#[derive(Clone, Debug)]
pub struct Settings {
    pub mode: Mode,
    /// `--model`, when given.
    pub model: Option<String>,
    pub flags: String,
    pub fix: String,
    pub sigma_px: Option<f64>,
    pub cross_validation: bool,
    pub estimate_target: bool,
    pub monte_carlo_runs: usize,
    /// psc: test for a sagging board and estimate it when it is found.
    pub board_warp: bool,
    pub model_rule: ModelRule,
    /// Distance of the projection uncertainty (target units); `None`: infinity.
    pub uncertainty_distance: Option<f64>,
    /// The adjustment's memory limit (`--max-memory-gb`), bytes.
    pub max_memory_bytes: u64,
}

/// Observations with the target they measure, and the images they came from (if any).
pub struct Inputs {
    pub observations: ObservationSet,
    pub target: TargetField,
    /// The target as the user gave it (a spec or a file name), recorded in the result.
    pub target_spec: String,
    pub images: Vec<PathBuf>,
    /// A camera to start a field network from when the control alone gives no start (the
    /// camera of a PhotoModeler export), with where it came from.
    pub start_camera: Option<(collinear_camera::Camera, String)>,
    /// Start poses by image name (`cam_from_world`: a PhotoModeler export's exterior
    /// orientations), used with `start_camera` when the control alone gives no start.
    pub start_poses: Vec<(String, collinear_geom::Rigid3)>,
}

pub fn run(args: &CalibrateArgs) -> anyhow::Result<ExitCode> {
    if let Some(size) = args.image_size {
        crate::limits::check_image_size(size, "--image-size")?;
    }
    crate::paths::check_image_names(&args.images)?;
    let max_memory_bytes = crate::limits::memory_limit_bytes(args.max_memory_gb)?;
    if let Some(names) = &args.rig {
        for (given, flag) in [
            (args.estimate_target, "--estimate-target"),
            (args.monte_carlo > 0, "--monte-carlo"),
            (!args.fix.is_empty(), "--fix"),
            (args.flags != "0", "--flags"),
            (args.pixel_pitch_mm.is_some(), "--pixel-pitch-mm"),
            (args.hold_camera, "--hold-camera"),
            (args.no_snooping, "--no-snooping"),
            (args.free_network, "--free-network"),
            (!args.scale_bar.is_empty(), "--scale-bar"),
            (args.no_board_warp, "--no-board-warp"),
            (args.criterion.is_some(), "--criterion"),
            (args.t_critical.is_some(), "--t-critical"),
            (
                args.uncertainty_distance.is_some(),
                "--uncertainty-distance",
            ),
            (args.no_cross_validation, "--no-cross-validation"),
        ] {
            if given {
                bail!("{flag} is not available with --rig");
            }
        }
        let set = begin_output(args)?;
        return crate::rig::run(crate::rig::RigRequest {
            names,
            images: &args.images,
            observations: args.observations.as_deref(),
            target_spec: &args.target,
            image_size: args.image_size,
            mode: args.mode,
            model: args.model.as_deref(),
            fix_intrinsics: args.fix_intrinsics.as_deref(),
            sigma_px: args.sigma_px,
            require_all: args.require_all,
            max_memory_bytes,
            output: &args.output,
            set,
        });
    }
    let start = Instant::now();
    let set = begin_output(args)?;
    let mut inputs = match (&args.observations, args.images.is_empty()) {
        (Some(_), false) => bail!(
            "give either images or --observations, not both (the images would be detected again)"
        ),
        (None, true) => bail!(
            "nothing to calibrate: give the images (collinear calibrate --target SPEC IMAGES... -o OUT) or --observations FILE"
        ),
        (Some(path), true) => observation_inputs(path, &args.target, args.image_size)?,
        (None, false) => {
            image_inputs(&args.images, &args.target, args.sigma_px, args.require_all)?
        }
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
        board_warp: !args.no_board_warp,
        model_rule: model_rule(args)?,
        uncertainty_distance: args.uncertainty_distance,
        max_memory_bytes,
    };
    if args.estimate_target && args.mode != Mode::Psc {
        bail!("--estimate-target needs --mode psc");
    }
    let field = FieldSettings {
        hold_camera: args.hold_camera,
        snooping: !args.no_snooping,
        free_network: args.free_network,
    };
    let field_only = args.hold_camera
        || args.no_snooping
        || args.free_network
        || !args.scale_bar.is_empty()
        || !inputs.target.scale_bars.is_empty();
    if field_only && !is_field(&inputs.target) {
        bail!("--hold-camera, --no-snooping, --free-network and scale bars are for 3D fields (a field3d or dot_field target, or a PhotoModeler export with a DBAT control file)");
    }
    inputs
        .target
        .scale_bars
        .extend(args.scale_bar.iter().copied());
    inputs
        .target
        .validate()
        .map_err(|e| anyhow::anyhow!("target {}: {e}", inputs.target_spec))?;
    let mut result = match calibrate_with(&inputs, &settings, &field) {
        Ok(result) => result,
        Err(err) => return unusable_data(err, &args.output),
    };
    result.date = Some(crate::dates::now_rfc3339_utc());
    result.capture_date = crate::dates::capture_date(&inputs.images);
    let options = OutputOptions {
        pixel_pitch_mm: args.pixel_pitch_mm,
        images: inputs.images.clone(),
    };
    let outputs = build_outputs(&result, &options)?;
    write_outputs(set, &outputs.files)?;
    print_written(&args.output, &outputs);
    eprintln!("done in {:.2} s", start.elapsed().as_secs_f64());
    Ok(verdict_exit_code(&result))
}

/// Checks that the output folder holds none of the inputs, then begins its output set (its
/// lock taken before any work, so a second run into the same folder fails at once).
fn begin_output(args: &CalibrateArgs) -> anyhow::Result<OutputSet> {
    let mut plan = PathPlan::new();
    plan.inputs(&args.images, "image");
    if let Some(path) = &args.observations {
        plan.input(path, "--observations");
    }
    plan.input_if_exists(&args.target, "--target")
        .output_folder(&args.output, "-o");
    for file in args.fix_intrinsics.iter().flat_map(|f| f.split(',')) {
        plan.input_if_exists(file.trim(), "--fix-intrinsics");
    }
    plan.check()?;
    let command = if args.rig.is_some() {
        "calibrate --rig"
    } else {
        "calibrate"
    };
    OutputSet::begin(&args.output, command)
}

/// Exit code 1, with the reasons on stderr, when the result's own checks call it unusable (its
/// files are written for inspection); 0 otherwise.
pub(crate) fn verdict_exit_code(result: &CalibrationResult) -> ExitCode {
    match &result.verdict {
        Some(v) if !v.usable => {
            eprintln!("{}", verdict_text(v));
            ExitCode::from(1)
        }
        _ => ExitCode::SUCCESS,
    }
}

/// Exit code 1, the reason first on stderr, when the data were read but cannot give a usable
/// calibration (psc's data snooping found more gross errors than it tolerates, on a board or
/// a network; a network adjustment that ended with image orientations undetermined, a start
/// that led nowhere): there is no result, so nothing is written and `output` is left as it
/// was. Any other error stays an error (exit 2).
fn unusable_data(err: anyhow::Error, output: &Path) -> anyhow::Result<ExitCode> {
    let reason = match (
        err.downcast_ref::<CalibError>(),
        err.downcast_ref::<NetworkError>(),
    ) {
        (Some(reason @ CalibError::TooManyOutliers { .. }), _) => reason.to_string(),
        (_, Some(reason @ NetworkError::TooManyOutliers { .. })) => reason.to_string(),
        (
            _,
            Some(NetworkError::Solve(SolveError::RankDeficient {
                blocks, details, ..
            })),
        ) if blocks.iter().any(|b| matches!(b, BlockId::Pose(_))) => {
            format!(
                "the network adjustment reached no determined solution from its start: {details}; \
                 the start was probably wrong (resections chained from a guessed camera): give \
                 control that orients more of the images, an initial camera, or orientations \
                 (a PhotoModeler export's), and check the point ids"
            )
        }
        _ => return Err(err),
    };
    eprintln!(
        "RESULT UNUSABLE: {reason}\n  no calibration to write: nothing was written to {}",
        output.display()
    );
    Ok(ExitCode::from(1))
}

/// The verdict in words: "RESULT UNUSABLE" and each reason with its remedy.
pub(crate) fn verdict_text(verdict: &collinear_io::Verdict) -> String {
    if verdict.usable {
        return format!("verdict: usable ({})", verdict.rules);
    }
    let mut text = String::from("RESULT UNUSABLE: the calibration's own checks reject it");
    for r in &verdict.reasons {
        text.push_str(&format!(
            "\n  - {}\n    what to do: {}",
            r.message, r.remedy
        ));
    }
    text
}

/// The observation formats `--observations` accepts, for the error that lists them.
const OBSERVATION_FORMATS: &str = "collinear observations JSON (.json, from `collinear detect` or `collinear simulate`), mrcal corners.vnl (.vnl, needs --image-size), a CSV table (.csv: header image,id,u,v[,sigma] or image,u,v[,sigma] with each image's rows in board order), or OpenCV FileStorage YAML/XML (.yml, .yaml, .xml, .dat: the calibration sample's image_points, OpenCV's test corner files and their lists, or one 2-channel matrix per image), or a PhotoModeler export for DBAT (*-pmexport.txt, with --target a DBAT control-point file)";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ObservationFormat {
    Json,
    Vnl,
    Csv,
    OpenCv,
    PhotoModeler,
}

/// The format of an observations file: by its extension, else by its first characters.
fn observation_format(path: &Path) -> anyhow::Result<ObservationFormat> {
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match extension.as_str() {
        "json" => return Ok(ObservationFormat::Json),
        "vnl" => return Ok(ObservationFormat::Vnl),
        "csv" => return Ok(ObservationFormat::Csv),
        "yml" | "yaml" | "xml" | "dat" => return Ok(ObservationFormat::OpenCv),
        "txt"
            if path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().ends_with("pmexport.txt")) =>
        {
            return Ok(ObservationFormat::PhotoModeler)
        }
        _ => {}
    }
    // Bytes, not UTF-8 text: PhotoModeler exports may hold Latin-1 file names.
    let bytes = std::fs::read(path)
        .with_context(|| format!("reading the observations {}", path.display()))?;
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
    let start = text.trim_start();
    if start.starts_with('{') {
        Ok(ObservationFormat::Json)
    } else if start.starts_with("%YAML") || start.starts_with('<') {
        Ok(ObservationFormat::OpenCv)
    } else if start.starts_with("# filename") {
        Ok(ObservationFormat::Vnl)
    } else if start.starts_with("Bundle Soln") {
        // PhotoModeler names the project of every DBAT export so (riva2014's net*.txt are
        // exports without the -pmexport suffix).
        Ok(ObservationFormat::PhotoModeler)
    } else {
        bail!(
            "{}: not a known observations format; give one of: {OBSERVATION_FORMATS}",
            path.display()
        )
    }
}

/// The common size of the images the observations name, where those images lie beside the
/// observations file (OpenCV's corner lists and CSV tables name their images). Errors when
/// they differ: a calibration is of one camera.
fn size_of_named_images(
    folder: &Path,
    observations: &ObservationSet,
) -> anyhow::Result<Option<ImageSize>> {
    let mut found: Option<(String, ImageSize)> = None;
    for image in &observations.images {
        let path = folder.join(&image.name);
        if !path.is_file() {
            continue;
        }
        let Ok((width, height)) = image::image_dimensions(&path) else {
            continue;
        };
        let size = ImageSize { width, height };
        match &found {
            None => found = Some((image.name.clone(), size)),
            Some((first, s)) if *s != size => bail!(
                "the images have different sizes ({first} is {}x{}, {} is {width}x{height}); calibrate the images of one camera at a time",
                s.width,
                s.height,
                image.name
            ),
            Some(_) => {}
        }
    }
    Ok(found.map(|(_, s)| s))
}

/// A PhotoModeler export for DBAT (`*-pmexport.txt`: camera, photos, marks with sigmas) with
/// a DBAT control-point file as the target (`id, name, X, Y, Z[, sX, sY, sZ]`, units m as in
/// DBAT's projects): every control point is control, every other marked point free; the field
/// route calibrates it. Mark pixels keep their values: PhotoModeler's origin is collinear's
/// (see `collinear_io::PM_PIXEL_OFFSET`). `image_size` stands in for a size the export does
/// not state, and overrides the export's otherwise.
fn photomodeler_inputs(
    path: &Path,
    target_spec: &str,
    image_size: Option<ImageSize>,
) -> anyhow::Result<Inputs> {
    if !Path::new(target_spec)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("txt"))
    {
        bail!(
            "{}: a PhotoModeler export needs --target a DBAT control-point file (.txt: id, name, X, Y, Z[, sX, sY, sZ]), not {target_spec}",
            path.display()
        );
    }
    let export = read_pm_export_sized(path, image_size)?;
    let control = read_control_points(target_spec)?;
    let names: Vec<String> = export
        .photos
        .iter()
        .map(|p| p.file_name().to_string())
        .collect();
    let size = image_size.unwrap_or(export.camera.image_size);
    // A point marked twice in one photo at different places (riva2014's net5: point 6 in
    // three photos, 470 px apart) cannot be told apart: both marks are left out, said so.
    let mut count = std::collections::HashMap::new();
    for m in &export.marks {
        *count.entry((m.photo, m.id)).or_insert(0usize) += 1;
    }
    let mut ambiguous: Vec<(usize, u32)> = count
        .into_iter()
        .filter(|(_, n)| *n > 1)
        .map(|(k, _)| k)
        .collect();
    ambiguous.sort_unstable();
    for (photo, id) in &ambiguous {
        eprintln!(
            "warning: {}: point {id} is marked more than once in photo {photo} ({}); those marks are left out",
            path.display(),
            names[*photo]
        );
    }
    let marks: Vec<_> = export
        .marks
        .iter()
        .filter(|m| ambiguous.binary_search(&(m.photo, m.id)).is_err())
        .copied()
        .collect();
    let mut input = network_from_pm(&marks, &control, &[], &names, size, "m", 1.0)
        .with_context(|| format!("reading {} with {target_spec}", path.display()))?;
    // Points PhotoModeler marked but the control file does not list are free points.
    let mut free: Vec<u32> = input
        .observations
        .images
        .iter()
        .flat_map(|i| i.points.iter().map(|p| p.id))
        .filter(|id| input.target.point(*id).is_none())
        .collect();
    free.sort_unstable();
    free.dedup();
    input
        .target
        .points
        .extend(free.into_iter().map(|id| collinear_io::TargetPoint {
            id,
            xyz: [0.0; 3],
            sigma: None,
            role: collinear_io::PointRole::Free,
        }));
    input
        .observations
        .validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    // collinear's correction camera has square pixels; PhotoModeler's field calibration may
    // have adjusted the format width (hamburg2017's C5: 9.9658 mm for 7152 px of 1.4 um, an
    // aspect of 0.995). As a start the square-pixel camera of the format height will do.
    let [pixel_w, pixel_h] = export.camera.pixel_size_mm();
    let square = (pixel_w / pixel_h - 1.0).abs() < 1e-6;
    let mut start = export.camera.clone();
    start.format_mm[0] = pixel_h * f64::from(start.image_size.width);
    let start_camera = CorrectionCamera::from_pm(&start)
        .and_then(|cc| {
            to_brown(
                &cc,
                LensModel::from_name(PM_CAMERA_MODEL)
                    .map_err(|e| collinear_network::NetworkError::InvalidInput(e.to_string()))?,
            )
        })
        .ok()
        .map(|(camera, fit)| {
            (
                camera,
                format!(
                    "the camera of {}{} (as {PM_CAMERA_MODEL}: rms {:.3} px, max {:.3} px from PhotoModeler's model over the image)",
                    path.display(),
                    if square {
                        String::new()
                    } else {
                        format!(
                            " with square pixels of {pixel_h} mm (the export's are {pixel_w} x {pixel_h} mm)"
                        )
                    },
                    fit.rms_px,
                    fit.max_px
                ),
            )
        });
    let start_poses = export
        .photos
        .iter()
        .zip(&names)
        .map(|(photo, name)| (name.clone(), pm_cam_from_world(&photo.exterior)))
        .collect();
    Ok(Inputs {
        observations: input.observations,
        target: input.target,
        target_spec: target_spec.to_string(),
        images: Vec::new(),
        start_camera,
        start_poses,
    })
}

/// `cam_from_world` of a PhotoModeler export's exterior orientation `[X, Y, Z, a1, a2, a3]`
/// (camera centre in project units, angles in degrees as the file lists them): the
/// photogrammetric rotation `Rx(a3) Ry(a2) Rz(a1)` transposed, into a camera that looks
/// along -z with y up, turned into collinear's (+z forward, y down). The convention was
/// found by projecting hamburg2017's C5_reduced control with its export's orientations (the
/// one of the 2304 axis orders and signs that fits; median 47 px with the 40 px of its
/// distortion ignored); it serves only as a start.
fn pm_cam_from_world(exterior: &[f64; 6]) -> collinear_geom::Rigid3 {
    use nalgebra::{Matrix3, Rotation3, Vector3};
    let axis_angle = |axis: Vector3<f64>, degrees: f64| {
        Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), -degrees.to_radians())
            .into_inner()
    };
    let photogrammetric = axis_angle(Vector3::z(), exterior[3])
        * axis_angle(Vector3::y(), exterior[4])
        * axis_angle(Vector3::x(), exterior[5]);
    let rotation = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)) * photogrammetric;
    let centre = Vector3::new(exterior[0], exterior[1], exterior[2]);
    collinear_geom::Rigid3::new(rotation, -rotation * centre)
}

/// Reads an observations file (any of [`OBSERVATION_FORMATS`]) and the target. The image size
/// is the file's, else `image_size`, else that of the images the file names beside it.
pub fn observation_inputs(
    path: &Path,
    target_spec: &str,
    image_size: Option<ImageSize>,
) -> anyhow::Result<Inputs> {
    let format = observation_format(path)?;
    if format == ObservationFormat::PhotoModeler {
        return photomodeler_inputs(path, target_spec, image_size);
    }
    let target = load_target(target_spec)?;
    let (cols, rows) = grid_of(&target.geometry);
    let mut observations: ObservationSet = match format {
        ObservationFormat::PhotoModeler => {
            return photomodeler_inputs(path, target_spec, image_size)
        }
        ObservationFormat::Vnl => {
            let Some(image_size) = image_size else {
                bail!(
                    "{}: corners.vnl files do not record the image size; give it with --image-size WxH",
                    path.display()
                );
            };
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
        }
        ObservationFormat::Json => read_json(path)?,
        ObservationFormat::Csv => read_observation_csv(path, image_size)?,
        ObservationFormat::OpenCv => {
            let points = read_opencv_points(path)?;
            if let Some((w, h)) = points.board_size {
                if cols > 0 && (w, h) != (cols, rows) {
                    bail!(
                        "{}: the file's board is {w} x {h} points but the target {target_spec} is {cols} x {rows}; give the target the file was made with",
                        path.display()
                    );
                }
            }
            if points.observations.images.is_empty() {
                bail!(
                    "{}: the file holds no image points (OpenCV found no board: isFound 0)",
                    path.display()
                );
            }
            points.observations
        }
    };
    let unsized_camera = observations
        .cameras
        .iter()
        .any(|c| c.image_size.width == 0 || c.image_size.height == 0);
    if image_size.is_none() && unsized_camera {
        let folder = path.parent().unwrap_or(Path::new("."));
        if let Some(size) = size_of_named_images(folder, &observations)? {
            for camera in &mut observations.cameras {
                camera.image_size = size;
            }
        }
    }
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
    check_observations_against_target(&observations, path, &target, Path::new(target_spec))?;
    Ok(Inputs {
        observations,
        target,
        target_spec: target_spec.to_string(),
        images: Vec::new(),
        start_camera: None,
        start_poses: Vec::new(),
    })
}

/// Detects the target in the images (progress on stderr). Errors when no image shows it.
pub fn image_inputs(
    images: &[PathBuf],
    target_spec: &str,
    sigma_px: Option<f64>,
    require_all: bool,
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
    if require_all {
        crate::detect::require_all(&run.failures, images.len())?;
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
        start_camera: None,
        start_poses: Vec::new(),
    })
}

/// Calibrates and analyses (progress on stderr, the tables on stdout).
pub fn calibrate(inputs: &Inputs, settings: &Settings) -> anyhow::Result<CalibrationResult> {
    calibrate_with(inputs, settings, &FieldSettings::default())
}

/// [`calibrate`] with the field route's own choices (`field` is ignored for planar targets,
/// which [`run`] rejects beforehand).
pub fn calibrate_with(
    inputs: &Inputs,
    settings: &Settings,
    field: &FieldSettings,
) -> anyhow::Result<CalibrationResult> {
    if is_field(&inputs.target) {
        let stage = Instant::now();
        let result = calibrate_field(inputs, settings, field)?;
        print_analysis(&result);
        eprintln!(
            "calibrated and analysed in {:.2} s",
            stage.elapsed().as_secs_f64()
        );
        return Ok(result);
    }
    let (observations, target) = (&inputs.observations, &inputs.target);
    let context = || format!("calibrating {} images", observations.images.len());
    let analysis = AnalysisOptions {
        sigma_px: settings.sigma_px,
        cross_validation: settings.cross_validation,
        monte_carlo_runs: settings.monte_carlo_runs,
        uncertainty_distance: settings.uncertainty_distance,
        ..AnalysisOptions::default()
    };
    let stage = Instant::now();
    eprintln!(
        "calibrating ({} mode)...",
        format!("{:?}", settings.mode).to_lowercase()
    );
    let mut result = match settings.mode {
        Mode::Psc => {
            let mut options = PscOptions {
                sigma_px: settings.sigma_px,
                estimate_target: settings.estimate_target,
                board_warp: settings.board_warp,
                model_rule: settings.model_rule,
                ..PscOptions::default()
            };
            options.lm.max_memory_bytes = settings.max_memory_bytes;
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
            let model = LensModel::from_name(settings.model.as_deref().unwrap_or("opencv5"))?;
            let sigma_px = settings.sigma_px.unwrap_or(1.0);
            let mut options = RefineOptions {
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
            options.lm.max_memory_bytes = settings.max_memory_bytes;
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
            let lm = LmOptions {
                max_memory_bytes: settings.max_memory_bytes,
                ..LmOptions::default()
            };
            let opencv = calibrate_opencv_with(observations, target, &flags, None, &lm)
                .with_context(context)?;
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

/// The analysis in a few lines: the verdict first, the sigma0 test, uncertainty,
/// cross-validation, warnings.
fn print_analysis(result: &CalibrationResult) {
    if let Some(v) = &result.verdict {
        println!("{}", verdict_text(v));
    }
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
    if let Some(jk) = &result.image_level {
        println!(
            "image-level (jackknife over {} images) sigma / formal sigma: {} (largest {:.2}, limit {:.2})",
            jk.num_images,
            jk.ratio_to_formal
                .iter()
                .map(|(name, r)| format!("{name} {:.2}", r.as_f64().unwrap_or(f64::NAN)))
                .collect::<Vec<_>>()
                .join(", "),
            jk.max_ratio,
            jk.limit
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
    let rows = result
        .model_table
        .iter()
        .enumerate()
        .map(|(i, t)| ModelRow::of(t, i == result.chosen));
    print_model_table(rows);
    println!("chosen: {}", result.chosen_reason);
}

/// One row of the table of lens models tried, as psc and the field route print it.
pub(crate) struct ModelRow<'a> {
    pub name: String,
    pub num_intrinsics: usize,
    pub sigma0: Option<f64>,
    pub aic: f64,
    pub bic: f64,
    /// The binned radial test (`None`: not run).
    pub radial_test_passed: Option<bool>,
    pub terms_significant: bool,
    /// RMS projection sigma over the image (`None`: not computed).
    pub image_sigma_px: Option<f64>,
    pub max_correlation: Option<&'a (String, String, f64)>,
    pub chosen: bool,
}

impl<'a> ModelRow<'a> {
    /// The row of a trial; `chosen` marks the chosen model.
    pub fn of(t: &'a ModelTrial, chosen: bool) -> Self {
        ModelRow {
            name: t.model.name(),
            num_intrinsics: t.num_intrinsics,
            sigma0: t.sigma0,
            aic: t.aic,
            bic: t.bic,
            radial_test_passed: Some(t.radial_test_passed),
            terms_significant: t.terms_significant,
            image_sigma_px: t.image_sigma_px,
            max_correlation: t.max_correlation.as_ref(),
            chosen,
        }
    }
}

/// Prints the table of lens models tried; the radial and projection-sigma columns only when
/// some row has them.
pub(crate) fn print_model_table<'a>(rows: impl Iterator<Item = ModelRow<'a>>) {
    let rows: Vec<ModelRow> = rows.collect();
    let radial = rows.iter().any(|r| r.radial_test_passed.is_some());
    let precision = rows.iter().any(|r| r.image_sigma_px.is_some());
    let heading = |shown: bool, name: &str| {
        if shown {
            format!(" {name:>7}")
        } else {
            String::new()
        }
    };
    println!(
        "  {:<14} {:>3} {:>8} {:>10} {:>10}{}{} {:>7}  strongest correlation",
        "model",
        "n",
        "sigma0",
        "AIC",
        "BIC",
        heading(radial, "radial"),
        heading(precision, "img.sig"),
        "signif"
    );
    for row in &rows {
        let correlation = row
            .max_correlation
            .map_or(String::new(), |(a, b, rho)| format!("{a}-{b} {rho:+.3}"));
        let radial_cell = match (radial, row.radial_test_passed) {
            (false, _) => String::new(),
            (true, Some(true)) => format!(" {:>7}", "pass"),
            (true, Some(false)) => format!(" {:>7}", "FAIL"),
            (true, None) => format!(" {:>7}", "-"),
        };
        let precision_cell = match (precision, row.image_sigma_px) {
            (false, _) => String::new(),
            (true, Some(s)) => format!(" {s:>7.3}"),
            (true, None) => format!(" {:>7}", "-"),
        };
        println!(
            "  {:<14} {:>3} {:>8} {:>10.1} {:>10.1}{radial_cell}{precision_cell} {:>7}  {correlation}{}",
            row.name,
            row.num_intrinsics,
            row.sigma0.map_or("-".into(), |s| format!("{s:.4}")),
            row.aic,
            row.bic,
            if row.terms_significant { "yes" } else { "no" },
            if row.chosen { "  <- chosen" } else { "" }
        );
    }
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
