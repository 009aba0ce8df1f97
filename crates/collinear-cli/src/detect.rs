//! `collinear detect`: images -> observations of a target, the first stage of the main job.
//!
//! [`detect_images`] is the library-style entry point (also used by `collinear calibrate
//! --target SPEC IMAGES...`); [`run`] is the command: it prints a summary, writes the
//! observations (JSON or mrcal's corners.vnl) and decides the exit code.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use collinear_camera::ImageSize;
use collinear_detect::detect_files;
use collinear_io::{
    corners_vnl_text, parse_target_spec, read_json, write_atomic, write_json, CameraInfo,
    ImageObservations, ObservationSet, TargetField, TargetGeometry,
};
use collinear_sim::board_target;

use crate::output_set::OutputSet;
use crate::paths::PathPlan;

#[derive(Args)]
pub struct DetectArgs {
    /// The target: chessboard:COLSxROWS:SQUARE (inner corners, e.g. chessboard:9x6:25mm),
    /// circles:COLSxROWS:SPACING[:RADIUS] (symmetric grid of dark circles),
    /// acircles:COLSxROWS:SPACING[:RADIUS] (OpenCV's asymmetric grid, e.g. acircles:4x11:20mm),
    /// charuco:SQUARESxSQUARES:SQUARE:MARKER:DICT (e.g. charuco:5x7:40mm:20mm:DICT_6X6_250) or
    /// aprilgrid:COLSxROWS:TAG_SIZE:SPACING_RATIO (Kalibr's, e.g. aprilgrid:6x6:88mm:0.3), or
    /// a target JSON file (FILE.json: a board, a 3D field or a dot field).
    #[arg(long)]
    target: String,
    /// The images (PNG, JPEG, TIFF; 8/16-bit, grey or colour). All must have the same size.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Output file: collinear observations JSON, or mrcal corners.vnl with --format vnl.
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, value_enum, default_value_t = Format::Json)]
    format: Format,
    /// Also write the target (point ids and board coordinates) as JSON, for `collinear calibrate`.
    #[arg(long)]
    write_target: Option<PathBuf>,
    /// A priori standard deviation to record with every detected point, pixels.
    #[arg(long)]
    sigma_px: Option<f64>,
    /// Write an overlay PNG per image (detected points, their ids and order) into this folder
    /// (created if missing), to check the detections by eye.
    #[arg(long)]
    overlays: Option<PathBuf>,
    /// Fail (exit 2, nothing written), naming the images, if any image fails to load or shows
    /// no target.
    #[arg(long, alias = "all-required")]
    require_all: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Vnl,
}

/// How [`detect_images`] runs.
#[derive(Clone, Debug, Default)]
pub struct DetectOptions {
    /// A priori standard deviation recorded with every point, pixels.
    pub sigma_px: Option<f64>,
    /// Draw a progress bar on stderr (only when stderr is a terminal).
    pub progress: bool,
    /// Write an overlay PNG per readable image here (created if missing).
    pub overlay_dir: Option<PathBuf>,
}

/// What [`detect_images`] found.
#[derive(Clone, Debug)]
pub struct DetectionRun {
    /// One camera (named "camera", the images' common size) and one entry per image in which
    /// the target was found, in input order, named by file name.
    pub observations: ObservationSet,
    /// One entry per image that gave no observations, with why: unreadable, corrupt, zero-size,
    /// or "no ... found" for a readable image without the target.
    pub failures: Vec<(PathBuf, String)>,
    /// Images read but without the target (also in `failures`); the rest of `failures` could not
    /// be read.
    pub not_found: usize,
    /// Overlays written (with `overlay_dir`).
    pub overlays: Vec<PathBuf>,
}

/// Detects `geometry` in every image of `paths` (in parallel) and collects the observations.
/// Points whose id `target` does not list are dropped (a target file may list a subset).
/// Errors only when the images disagree on their size (one camera per run: calibrate each
/// camera separately) or the overlay folder cannot be created; per-image problems go to
/// [`DetectionRun::failures`] and the other images are still processed.
pub fn detect_images(
    paths: &[PathBuf],
    target: &TargetField,
    geometry: &TargetGeometry,
    options: &DetectOptions,
) -> anyhow::Result<DetectionRun> {
    crate::paths::check_image_names(paths)?;
    if let Some(dir) = &options.overlay_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the overlay folder {}", dir.display()))?;
    }
    let progress = Progress::new(paths.len(), options.progress);
    let field = TargetField {
        geometry: geometry.clone(),
        ..target.clone()
    };
    let results = detect_files(paths, &field, options.overlay_dir.as_deref(), &|| {
        progress.tick()
    });
    progress.finish();
    let known: std::collections::HashSet<u32> = target.points.iter().map(|p| p.id).collect();
    let mut size: Option<(ImageSize, PathBuf)> = None;
    let mut images: Vec<ImageObservations> = Vec::new();
    let mut failures = Vec::new();
    let mut not_found = 0;
    let mut overlays = Vec::new();
    for (path, result) in paths.iter().zip(results) {
        let found = match result {
            Ok(found) => found,
            Err(e) => {
                failures.push((path.clone(), e.to_string()));
                continue;
            }
        };
        overlays.extend(found.overlay);
        let s = ImageSize {
            width: found.width,
            height: found.height,
        };
        match &size {
            None => size = Some((s, path.clone())),
            Some((first, first_path)) if *first != s => bail!(
                "mixed image sizes: {} is {}x{} but {} is {}x{}; images of one camera must share a size (calibrate each camera separately)",
                first_path.display(), first.width, first.height, path.display(), s.width, s.height
            ),
            Some(_) => {}
        }
        let name = crate::paths::image_name(path)?;
        let mut obs = match found.detection {
            Some(d) => d.to_observations(&name, 0, options.sigma_px),
            None => {
                not_found += 1;
                failures.push((path.clone(), "no target found".to_string()));
                continue;
            }
        };
        obs.points.retain(|p| known.contains(&p.id));
        if obs.points.is_empty() {
            not_found += 1;
            failures.push((
                path.clone(),
                "the detected points are not in the target file".to_string(),
            ));
            continue;
        }
        images.push(obs);
    }
    let image_size = size.map_or(
        ImageSize {
            width: 0,
            height: 0,
        },
        |(s, _)| s,
    );
    Ok(DetectionRun {
        observations: ObservationSet {
            cameras: vec![CameraInfo {
                name: "camera".into(),
                image_size,
            }],
            images,
        },
        failures,
        not_found,
        overlays,
    })
}

/// A progress bar on stderr (indicatif), drawn only when stderr is a terminal.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(total: usize, wanted: bool) -> Progress {
        let enabled = wanted && total > 1 && std::io::stderr().is_terminal();
        let bar = enabled.then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) =
                indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} images, {eta} left")
            {
                bar.set_style(style);
            }
            bar
        });
        Progress { bar }
    }

    fn tick(&self) {
        if let Some(bar) = &self.bar {
            bar.inc(1);
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// The target of `--target`, for `detect` and `calibrate` alike: a `collinear-target` JSON file
/// (any geometry, a 3D field or dot field included; its points validated) when the argument
/// ends in `.json`, otherwise a board spec such as `chessboard:9x6:25mm`.
pub fn load_target(spec: &str) -> anyhow::Result<TargetField> {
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

/// `--require-all`: fails, naming the images and why, when any image gave no observations.
pub fn require_all(failures: &[(PathBuf, String)], total: usize) -> anyhow::Result<()> {
    if failures.is_empty() {
        return Ok(());
    }
    let named: Vec<String> = failures
        .iter()
        .take(10)
        .map(|(path, why)| format!("{} ({why})", path.display()))
        .collect();
    bail!(
        "--require-all: {} of {total} images gave no observations: {}{}; fix or leave out those images, or drop --require-all (nothing was written)",
        failures.len(),
        named.join(", "),
        if failures.len() > named.len() { ", ..." } else { "" }
    )
}

/// The outputs destroy no input and no other output; the overlay folder's set is begun.
fn check_paths(args: &DetectArgs) -> anyhow::Result<Option<OutputSet>> {
    let mut plan = PathPlan::new();
    plan.inputs(&args.images, "image")
        .input_if_exists(&args.target, "--target")
        .output_file(&args.output, "-o");
    if let Some(path) = &args.write_target {
        plan.output_file(path, "--write-target");
    }
    if let Some(dir) = &args.overlays {
        plan.output_folder(dir, "--overlays");
    }
    plan.check()?;
    for (path, flag) in std::iter::once((&args.output, "-o"))
        .chain(args.write_target.iter().map(|p| (p, "--write-target")))
    {
        if path.is_dir() {
            bail!("{flag} {} is a folder; give a file path", path.display());
        }
    }
    args.overlays
        .as_deref()
        .map(|dir| OutputSet::begin(dir, "detect --overlays"))
        .transpose()
}

pub fn run(args: &DetectArgs) -> anyhow::Result<ExitCode> {
    let mut overlay_set = check_paths(args)?;
    let target = load_target(&args.target)?;
    let geometry = target.geometry.clone();
    if matches!(args.format, Format::Vnl) && grid_of(&geometry).0 == 0 {
        bail!(
            "--format vnl writes board corners in grid order; {} is a 3D field, so write JSON (--format json)",
            args.target
        );
    }
    let options = DetectOptions {
        sigma_px: args.sigma_px,
        progress: true,
        overlay_dir: overlay_set.as_mut().map(OutputSet::dir).transpose()?,
    };
    let run = detect_images(&args.images, &target, &geometry, &options)?;
    print_summary(args, &target, &run);
    let found = run.observations.images.len();
    if found == 0 {
        if run.failures.len() - run.not_found == args.images.len() {
            bail!("none of the {} images could be read", args.images.len());
        }
        bail!(
            "no {} was found in any of the {} images; check the target's size (inner corners for a chessboard, squares for ChArUco) and that enough of it is visible (an --overlays folder shows what was seen)",
            args.target,
            args.images.len()
        );
    }
    if args.require_all {
        require_all(&run.failures, args.images.len())?;
    }
    match args.format {
        Format::Json => write_json(&args.output, &run.observations)?,
        Format::Vnl => {
            let (cols, rows) = grid_of(&geometry);
            write_atomic(
                &args.output,
                corners_vnl_text(&run.observations, cols, rows).as_bytes(),
            )?
        }
    }
    if let Some(path) = &args.write_target {
        write_json(path, &target)?;
    }
    if let Some(set) = overlay_set {
        set.commit()?;
    }
    println!("wrote {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}

/// Per image: what was found (points of how many), or why nothing was; then the totals.
fn print_summary(args: &DetectArgs, target: &TargetField, run: &DetectionRun) {
    let total = target.points.len();
    let mut found = run.observations.images.iter();
    let failures: std::collections::HashMap<&PathBuf, &String> =
        run.failures.iter().map(|(p, m)| (p, m)).collect();
    for path in &args.images {
        match failures.get(path) {
            Some(message) => eprintln!("{}: {message}", path.display()),
            None => {
                if let Some(obs) = found.next() {
                    println!("{}: {} of {total} points", path.display(), obs.points.len());
                }
            }
        }
    }
    let size = run
        .observations
        .cameras
        .first()
        .map_or((0, 0), |c| (c.image_size.width, c.image_size.height));
    let unreadable = run.failures.len() - run.not_found;
    println!(
        "found the target in {} of {} images ({}x{} px); {} without it, {} unreadable",
        run.observations.images.len(),
        args.images.len(),
        size.0,
        size.1,
        run.not_found,
        unreadable
    );
    if let Some(dir) = &args.overlays {
        println!("{} overlays in {}", run.overlays.len(), dir.display());
    }
}

/// A corners.vnl lists a board's points in id order as cols x rows; an AprilGrid's 4 corners per
/// tag are written as rows of 4.
pub fn grid_of(geometry: &TargetGeometry) -> (u32, u32) {
    match *geometry {
        TargetGeometry::Chessboard { cols, rows, .. }
        | TargetGeometry::CircleGrid { cols, rows, .. }
        | TargetGeometry::AsymmetricCircleGrid { cols, rows, .. } => (cols, rows),
        TargetGeometry::Charuco {
            squares_x,
            squares_y,
            ..
        } => (squares_x - 1, squares_y - 1),
        TargetGeometry::AprilGrid { cols, rows, .. } => (4, cols * rows),
        TargetGeometry::Field3d | TargetGeometry::DotField { .. } => (0, 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{Camera, LensModel};
    use collinear_geom::transform::Rigid3;
    use collinear_sim::{render_board, BoardWarp, RayMap, RenderOptions};
    use nalgebra::{Matrix3, Vector3};

    /// A rendered board, a corrupt file and a blank image: the board becomes observations with
    /// the image size, the other two failures that say why, and overlays are written.
    #[test]
    fn detect_images_keeps_going_past_bad_files_and_reports_each() {
        let dir = std::env::temp_dir().join(format!("collinear-detect-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let camera = Camera::new(
            LensModel::Pinhole { skew: false },
            vec![500.0, 500.0, 159.5, 119.5],
            ImageSize {
                width: 320,
                height: 240,
            },
        )
        .unwrap();
        let (geometry, units) = parse_target_spec("chessboard:6x4:20mm").unwrap();
        let pose = Rigid3 {
            rotation: Matrix3::identity(),
            translation: Vector3::new(-50.0, -30.0, 500.0),
        };
        let rays = RayMap::new(&camera);
        let board = dir.join("board.png");
        render_board(
            &geometry,
            &BoardWarp::default(),
            &rays,
            &pose,
            &RenderOptions::default(),
        )
        .unwrap()
        .save(&board)
        .unwrap();
        let corrupt = dir.join("corrupt.png");
        std::fs::write(&corrupt, b"not a png").unwrap();
        let blank = dir.join("blank.png");
        image::GrayImage::from_pixel(320, 240, image::Luma([128]))
            .save(&blank)
            .unwrap();
        let target = board_target(&geometry, &units).unwrap();
        let options = DetectOptions {
            overlay_dir: Some(dir.join("overlays")),
            ..DetectOptions::default()
        };
        let paths = vec![corrupt.clone(), board, blank.clone()];
        let run = detect_images(&paths, &target, &geometry, &options).unwrap();
        assert_eq!(run.observations.images.len(), 1);
        assert_eq!(run.observations.images[0].name, "board.png");
        assert_eq!(run.observations.images[0].points.len(), 24);
        assert_eq!(run.observations.cameras[0].image_size, camera.image_size);
        assert_eq!(run.failures.len(), 2);
        assert_eq!(run.failures[0].0, corrupt);
        assert!(
            run.failures[0].1.contains("corrupt.png"),
            "{}",
            run.failures[0].1
        );
        assert_eq!(run.failures[1], (blank, "no target found".to_string()));
        assert_eq!(run.not_found, 1);
        assert_eq!(run.overlays.len(), 2);
        assert!(run.overlays.iter().all(|p| p.exists()));
        let _ = std::fs::remove_dir_all(dir);
    }
}
