//! `collinear detect`: images -> observations of a target, the first stage of the main job.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use collinear_camera::ImageSize;
use collinear_detect::{
    detect_aprilgrid, detect_chessboard, detect_circle_grid, load_gray, AprilGridOptions,
    AprilGridSpec, ChessboardOptions, CircleGridOptions,
};
use collinear_io::{
    corners_vnl_text, parse_target_spec, write_atomic, write_json, CameraInfo, ImageObservations,
    ObservationSet, TargetGeometry,
};
use collinear_sim::board_target;

#[derive(Args)]
pub struct DetectArgs {
    /// The target: chessboard:COLSxROWS:SQUARE (inner corners, e.g. chessboard:9x6:25mm),
    /// circles:COLSxROWS:SPACING (symmetric grid of dark circles) or
    /// aprilgrid:COLSxROWS:TAG_SIZE:SPACING_RATIO (Kalibr's, e.g. aprilgrid:6x6:88mm:0.3).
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
    /// Exit with an error if any image fails to load or shows no target.
    #[arg(long)]
    all_required: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Vnl,
}

/// What happened to one image.
enum Outcome {
    Found(ImageObservations, ImageSize),
    NotFound(ImageSize),
    Failed(String),
}

pub fn run(args: &DetectArgs) -> anyhow::Result<ExitCode> {
    let (geometry, units) = parse_target_spec(&args.target).map_err(anyhow::Error::msg)?;
    let outcomes = detect_all(&args.images, &geometry, args.sigma_px);
    let mut size: Option<(ImageSize, &Path)> = None;
    let mut found = Vec::new();
    let mut problems = 0;
    for (path, outcome) in args.images.iter().zip(outcomes) {
        let image_size = match &outcome {
            Outcome::Found(_, s) | Outcome::NotFound(s) => Some(*s),
            Outcome::Failed(_) => None,
        };
        if let Some(s) = image_size {
            match size {
                None => size = Some((s, path.as_path())),
                Some((first, first_path)) if first != s => bail!(
                    "mixed image sizes: {} is {}x{} but {} is {}x{}; images of one camera must share a size (calibrate each camera separately)",
                    first_path.display(), first.width, first.height, path.display(), s.width, s.height
                ),
                Some(_) => {}
            }
        }
        match outcome {
            Outcome::Found(obs, _) => {
                println!("{}: {} points", path.display(), obs.points.len());
                found.push(obs);
            }
            Outcome::NotFound(_) => {
                problems += 1;
                println!("{}: no {} found", path.display(), args.target);
            }
            Outcome::Failed(message) => {
                problems += 1;
                eprintln!("{}: {message}", path.display());
            }
        }
    }
    let Some((image_size, _)) = size else {
        bail!("none of the {} images could be read", args.images.len());
    };
    if found.is_empty() {
        bail!(
            "no {} was found in any of the {} images; check the target's size (inner corners for a chessboard) and that the whole target is visible",
            args.target,
            args.images.len()
        );
    }
    println!(
        "found the target in {} of {} images ({}x{} px)",
        found.len(),
        args.images.len(),
        image_size.width,
        image_size.height
    );
    let observations = ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size,
        }],
        images: found,
    };
    match args.format {
        Format::Json => write_json(&args.output, &observations)?,
        Format::Vnl => {
            let (cols, rows) = grid_of(&geometry);
            write_atomic(
                &args.output,
                corners_vnl_text(&observations, cols, rows).as_bytes(),
            )?
        }
    }
    if let Some(path) = &args.write_target {
        write_json(path, &board_target(&geometry, &units)?)?;
    }
    println!("wrote {}", args.output.display());
    Ok(if args.all_required && problems > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// A corners.vnl lists a board's points in id order as cols x rows; an AprilGrid's 4 corners per
/// tag are written as rows of 4.
fn grid_of(geometry: &TargetGeometry) -> (u32, u32) {
    match *geometry {
        TargetGeometry::Chessboard { cols, rows, .. }
        | TargetGeometry::CircleGrid { cols, rows, .. } => (cols, rows),
        TargetGeometry::AprilGrid { cols, rows, .. } => (4, cols * rows),
        TargetGeometry::Field3d => (0, 0),
    }
}

/// Detects the target in every image, on all cores; results in the order of `paths`.
fn detect_all(paths: &[PathBuf], geometry: &TargetGeometry, sigma_px: Option<f64>) -> Vec<Outcome> {
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new((0..paths.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(paths.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(path) = paths.get(i) else { break };
                let outcome = detect_one(path, geometry, sigma_px);
                if let Ok(mut r) = results.lock() {
                    r[i] = Some(outcome);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_default()
        .into_iter()
        .map(|o| o.unwrap_or(Outcome::Failed("not processed".into())))
        .collect()
}

fn detect_one(path: &Path, geometry: &TargetGeometry, sigma_px: Option<f64>) -> Outcome {
    let image = match load_gray(path) {
        Ok(image) => image,
        Err(e) => return Outcome::Failed(e.to_string()),
    };
    let size = ImageSize {
        width: image.width(),
        height: image.height(),
    };
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let result = match *geometry {
        TargetGeometry::Chessboard { cols, rows, .. } => {
            detect_chessboard(&image, cols, rows, &ChessboardOptions::default())
                .map(|d| d.map(|d| d.to_observations(&name, 0, sigma_px)))
        }
        TargetGeometry::CircleGrid { cols, rows, .. } => {
            detect_circle_grid(&image, cols, rows, &CircleGridOptions::default())
                .map(|d| d.map(|d| d.to_observations(&name, 0, sigma_px)))
        }
        TargetGeometry::AprilGrid {
            cols,
            rows,
            tag_size,
            spacing_ratio,
        } => {
            let spec = AprilGridSpec {
                cols,
                rows,
                tag_size,
                tag_spacing_ratio: spacing_ratio,
                first_id: 0,
            };
            detect_aprilgrid(&image, &spec, &AprilGridOptions::default())
                .map(|d| d.map(|d| d.to_observations(&name, 0, sigma_px)))
        }
        TargetGeometry::Field3d => {
            return Outcome::Failed("3D fields are not detected from images".into())
        }
    };
    match result.with_context(|| format!("detecting in {}", path.display())) {
        Ok(Some(obs)) => Outcome::Found(obs, size),
        Ok(None) => Outcome::NotFound(size),
        Err(e) => Outcome::Failed(format!("{e:#}")),
    }
}
