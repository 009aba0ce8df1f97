use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use collinear_camera::{ImageSize, LensModel};
use collinear_geom::transform::Rigid3;
use collinear_io::{read_json_value, to_json_string};
use collinear_sim::{
    render_board, simulate_network, simulate_planar, BoardWarp, NetworkSpec, PlanarSpec, RayMap,
    RenderOptions, Simulation,
};

use crate::limits;
use crate::output_set::OutputSet;
use crate::paths::PathPlan;
use crate::scenes;

#[derive(Args)]
pub struct SimulateArgs {
    #[command(subcommand)]
    kind: SimulateKind,
}

#[derive(Subcommand)]
enum SimulateKind {
    /// A planar board (chessboard or circle grid) seen from N poses.
    Planar(PlanarArgs),
    /// A convergent photogrammetric network around a 3D field with control and check points.
    Network(NetworkArgs),
}

/// Flags shared by both kinds of simulation.
#[derive(Args)]
struct CommonArgs {
    /// Output folder (created if missing; its parent must exist; replaced as a whole, so it
    /// must hold nothing collinear did not write). Receives observations.json,
    /// target.json, truth.json and spec.json (the full spec, editable and reusable with --spec).
    #[arg(short, long)]
    output: PathBuf,
    /// Read the whole simulation spec from this JSON file (as written to spec.json); the other
    /// scene flags are then ignored.
    #[arg(long)]
    spec: Option<PathBuf>,
    /// Lens model of the true camera (see `collinear models`).
    #[arg(long, default_value = "opencv5")]
    model: String,
    /// Override true camera parameters by name, e.g. "fx=900,k1=-0.3".
    #[arg(long, default_value = "")]
    params: String,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1280)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 960)]
    height: u32,
    /// Standard deviation of the Gaussian pixel noise [default: 0.2 planar, 0.3 network].
    #[arg(long)]
    noise_px: Option<f64>,
    /// Fraction of observations replaced by gross errors of 5 to 30 px.
    #[arg(long, default_value_t = 0.0)]
    outliers: f64,
    /// Random seed: the same seed gives the same simulation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

#[derive(Args)]
struct PlanarArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// The board: chessboard:COLSxROWS:SQUARE (inner corners) or circles:COLSxROWS:SPACING[:RADIUS],
    /// lengths in mm unless they end in m (e.g. chessboard:9x6:0.025m).
    #[arg(long, default_value = "chessboard:10x7:25")]
    board: String,
    /// Number of images.
    #[arg(long, default_value_t = 20)]
    images: usize,
    /// Largest tilt of the board from fronto-parallel, degrees.
    #[arg(long, default_value_t = 45.0)]
    max_tilt_deg: f64,
    /// Do not roll the board by 90 degrees between images.
    #[arg(long)]
    no_rolls: bool,
    /// Board non-flatness: sag along x and along y in mm, e.g. "0.5,0.2".
    #[arg(long)]
    warp: Option<String>,
    /// Also render 8-bit PNG images of the board (img_000.png, ...).
    #[arg(long)]
    render: bool,
    /// Gaussian blur of the rendered images, pixels.
    #[arg(long, default_value_t = 0.0)]
    blur_px: f64,
    /// Grey-level noise of the rendered images.
    #[arg(long, default_value_t = 0.0)]
    image_noise: f64,
}

#[derive(Args)]
struct NetworkArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Number of camera stations on the ring.
    #[arg(long, default_value_t = 12)]
    stations: usize,
    /// Number of target points.
    #[arg(long, default_value_t = 150)]
    points: usize,
    /// Number of control points and of check points.
    #[arg(long, default_value_t = 8)]
    control: usize,
    #[arg(long, default_value_t = 8)]
    check: usize,
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<ExitCode> {
    match &args.kind {
        SimulateKind::Planar(a) => run_planar(a),
        SimulateKind::Network(a) => run_network(a),
    }
}

fn true_camera(common: &CommonArgs) -> anyhow::Result<collinear_camera::Camera> {
    let model = LensModel::from_name(&common.model)?;
    let size = ImageSize {
        width: common.width,
        height: common.height,
    };
    let mut camera = scenes::default_camera(model, size)?;
    scenes::override_params(&mut camera, &common.params)?;
    Ok(camera)
}

fn run_planar(args: &PlanarArgs) -> anyhow::Result<ExitCode> {
    let common = &args.common;
    check_common(common)?;
    let spec: PlanarSpec = match &common.spec {
        Some(path) => read_json_value(path)?,
        None => {
            let mut spec = scenes::default_planar(true_camera(common)?, common.seed);
            let (board, units) =
                collinear_io::parse_target_spec(&args.board).map_err(anyhow::Error::msg)?;
            spec.board = board;
            spec.units = units;
            spec.num_images = args.images;
            spec.max_tilt_deg = args.max_tilt_deg;
            spec.rolls = !args.no_rolls;
            spec.noise.outlier_fraction = common.outliers;
            if let Some(sigma) = common.noise_px {
                spec.noise.sigma_px = sigma;
            }
            if let Some(w) = &args.warp {
                spec.warp = parse_warp(w)?;
            }
            spec
        }
    };
    check_planar(&spec, args)?;
    let mut set = OutputSet::begin(&common.output, "simulate planar")?;
    let sim = simulate_planar(&spec)?;
    let images = if args.render {
        let options = RenderOptions {
            blur_sigma_px: args.blur_px,
            noise_sigma: args.image_noise,
            seed: spec.seed,
            ..RenderOptions::default()
        };
        render_all(&spec, &sim, &options)?
    } else {
        Vec::new()
    };
    write_simulation(&mut set, &sim, &serde_json::to_string_pretty(&spec)?)?;
    write_pngs(&mut set, &images)?;
    set.commit()?;
    print_summary(&common.output, &sim, images.len());
    Ok(ExitCode::SUCCESS)
}

fn run_network(args: &NetworkArgs) -> anyhow::Result<ExitCode> {
    let common = &args.common;
    check_common(common)?;
    let spec: NetworkSpec = match &common.spec {
        Some(path) => read_json_value(path)?,
        None => {
            let mut spec = scenes::default_network(true_camera(common)?, common.seed);
            spec.num_stations = args.stations;
            spec.num_points = args.points;
            spec.num_control = args.control;
            spec.num_check = args.check;
            spec.noise.outlier_fraction = common.outliers;
            if let Some(sigma) = common.noise_px {
                spec.noise.sigma_px = sigma;
            }
            spec
        }
    };
    check_network(&spec)?;
    let mut set = OutputSet::begin(&common.output, "simulate network")?;
    let sim = simulate_network(&spec)?;
    write_simulation(&mut set, &sim, &serde_json::to_string_pretty(&spec)?)?;
    set.commit()?;
    print_summary(&common.output, &sim, 0);
    Ok(ExitCode::SUCCESS)
}

fn parse_warp(text: &str) -> anyhow::Result<BoardWarp> {
    let (x, y) = text
        .split_once(',')
        .with_context(|| format!("--warp \"{text}\" should be X_SAG,Y_SAG, e.g. 0.5,0.2"))?;
    Ok(BoardWarp {
        x_sag: x.trim().parse().context("--warp x sag")?,
        y_sag: y.trim().parse().context("--warp y sag")?,
    })
}

/// Renders every image of a planar simulation, in memory, named as in the truth, on all cores
/// (each image has its own seed, so the result does not depend on the number of threads).
pub fn render_all(
    spec: &PlanarSpec,
    sim: &Simulation,
    options: &RenderOptions,
) -> anyhow::Result<Vec<(String, image::GrayImage)>> {
    let rays = RayMap::new(&spec.camera);
    let render =
        |i: usize, image: &collinear_io::TrueImage| -> anyhow::Result<(String, image::GrayImage)> {
            let pose = Rigid3::from(&image.cam_from_world);
            let options = RenderOptions {
                seed: options.seed.wrapping_add(i as u64),
                ..*options
            };
            let grey = render_board(&spec.board, &spec.warp, &rays, &pose, &options)?;
            Ok((image.name.clone(), grey))
        };
    let images: Vec<(usize, &collinear_io::TrueImage)> =
        sim.truth.images.iter().enumerate().collect();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, images.len().max(1));
    let chunk = images.len().div_ceil(threads).max(1);
    let rendered: Vec<anyhow::Result<Vec<(String, image::GrayImage)>>> =
        std::thread::scope(|scope| {
            let handles: Vec<_> = images
                .chunks(chunk)
                .map(|part| {
                    scope.spawn(|| part.iter().map(|(i, image)| render(*i, image)).collect())
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(anyhow::anyhow!("a rendering thread failed")))
                })
                .collect()
        });
    let mut out = Vec::with_capacity(images.len());
    for part in rendered {
        out.extend(part?);
    }
    Ok(out)
}

/// Adds rendered images as PNG files to the output set.
pub fn write_pngs(
    set: &mut OutputSet,
    images: &[(String, image::GrayImage)],
) -> anyhow::Result<()> {
    for (name, grey) in images {
        let mut png = Vec::new();
        grey.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .with_context(|| format!("encoding {name}"))?;
        set.add(name, &png)?;
    }
    Ok(())
}

/// Adds observations.json, target.json, truth.json and spec.json to the output set.
pub fn write_simulation(
    set: &mut OutputSet,
    sim: &Simulation,
    spec_json: &str,
) -> anyhow::Result<()> {
    let json = |text: String| format!("{text}\n").into_bytes();
    set.add(
        "observations.json",
        &json(to_json_string(&sim.observations)),
    )?;
    set.add("target.json", &json(to_json_string(&sim.target)))?;
    set.add("truth.json", &json(to_json_string(&sim.truth)))?;
    set.add("spec.json", format!("{spec_json}\n").as_bytes())?;
    Ok(())
}

/// The flags' limits and the spec file's path (it must not be inside the output folder),
/// before any work.
fn check_common(common: &CommonArgs) -> anyhow::Result<()> {
    let mut plan = PathPlan::new();
    plan.output_folder(&common.output, "-o");
    if let Some(spec) = &common.spec {
        plan.input(spec, "--spec");
    }
    plan.check()?;
    let size = ImageSize {
        width: common.width,
        height: common.height,
    };
    limits::check_image_size(size, "--width/--height")?;
    if let Some(sigma) = common.noise_px {
        limits::check_range(sigma, 0.0, 1000.0, "--noise-px")?;
    }
    limits::check_range(common.outliers, 0.0, 1.0, "--outliers")
}

/// Most images of a planar simulation, and most stations and points of a network.
const MAX_IMAGES: usize = 10_000;
const MAX_STATIONS: usize = 10_000;
const MAX_POINTS: usize = 1_000_000;

/// The planar spec's sizes (from the flags or --spec): images, image size, and with --render
/// the pixels all rendered images hold.
fn check_planar(spec: &PlanarSpec, args: &PlanarArgs) -> anyhow::Result<()> {
    limits::check_count(spec.num_images, MAX_IMAGES, "--images", false)?;
    let size = spec.camera.image_size;
    limits::check_image_size(size, "the camera of the simulation")?;
    if !args.render {
        return Ok(());
    }
    limits::check_range(args.blur_px, 0.0, 100.0, "--blur-px")?;
    limits::check_range(args.image_noise, 0.0, 255.0, "--image-noise")?;
    let pixels = spec.num_images as u64 * u64::from(size.width) * u64::from(size.height);
    if pixels > limits::MAX_RENDERED_PIXELS {
        bail!(
            "--render: {} images of {}x{} px are {} Mpx, beyond the limit of {} Mpx rendered at once; render fewer or smaller images",
            spec.num_images,
            size.width,
            size.height,
            pixels >> 20,
            limits::MAX_RENDERED_PIXELS >> 20
        );
    }
    Ok(())
}

fn check_network(spec: &NetworkSpec) -> anyhow::Result<()> {
    limits::check_count(spec.num_stations, MAX_STATIONS, "--stations", false)?;
    limits::check_count(spec.num_points, MAX_POINTS, "--points", false)?;
    limits::check_count(spec.num_control, spec.num_points, "--control", true)?;
    limits::check_count(spec.num_check, spec.num_points, "--check", true)?;
    limits::check_image_size(spec.camera.image_size, "the camera of the simulation")
}

fn print_summary(dir: &Path, sim: &Simulation, rendered: usize) {
    println!(
        "simulated {} images, {} observations of {} target points ({} gross outliers, noise {} px)",
        sim.observations.images.len(),
        sim.observations.num_observations(),
        sim.target.points.len(),
        sim.truth.outliers.len(),
        sim.truth.noise_sigma_px
    );
    println!(
        "wrote {}/{{observations,target,truth,spec}}.json{}",
        dir.display(),
        if rendered > 0 {
            format!(" and {rendered} PNG images")
        } else {
            String::new()
        }
    );
}
