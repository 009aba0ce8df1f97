//! `collinear undistort CALIB IMAGES... -o DIR`: undistorted images through the pinhole camera
//! of OpenCV's getOptimalNewCameraMatrix (alpha 0: only valid pixels, 1: every source pixel
//! kept).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_camera::ImageSize;
use collinear_export::read_camera_file;
use collinear_io::write_atomic;
use collinear_rectify::{optimal_new_camera, remap, UndistortMap};

use crate::calibrate::parse_size;
use crate::simulate::prepare_output;

#[derive(Args)]
pub struct UndistortArgs {
    /// The calibration: calibration.json, OpenCV YAML or mrcal .cameramodel.
    calibration: PathBuf,
    /// Images taken with that camera (same size); each is written under its own name.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Output folder (created if missing; its parent must exist). It must not be the folder of
    /// the images: the originals would be overwritten.
    #[arg(short, long)]
    output: PathBuf,
    /// 0: the undistorted image shows only valid pixels; 1: it keeps every source pixel (black
    /// where there is none). As OpenCV's getOptimalNewCameraMatrix.
    #[arg(long, default_value_t = 0.0)]
    alpha: f64,
    /// Image size WxH for calibration files that do not store it.
    #[arg(long, value_parser = parse_size)]
    image_size: Option<ImageSize>,
}

pub fn run(args: &UndistortArgs) -> anyhow::Result<ExitCode> {
    if !(0.0..=1.0).contains(&args.alpha) {
        bail!(
            "--alpha {} is outside 0..1 (0: only valid pixels, 1: all source pixels)",
            args.alpha
        );
    }
    let camera = read_camera_file(&args.calibration, args.image_size)?;
    let rectified = optimal_new_camera(&camera, args.alpha, camera.image_size)
        .context("computing the undistorted camera")?;
    let map = UndistortMap::new(&camera, &rectified, None).context("computing the pixel map")?;
    println!(
        "undistorted camera (pinhole, alpha {}): fx {:.3} fy {:.3} cx {:.3} cy {:.3}, {}x{} px",
        args.alpha,
        rectified.params[0],
        rectified.params[1],
        rectified.params[2],
        rectified.params[3],
        rectified.image_size.width,
        rectified.image_size.height
    );
    let dir = prepare_output(&args.output)?;
    let mut failed = 0;
    for path in &args.images {
        match undistort_one(path, &dir, &map, camera.image_size) {
            Ok(out) => println!("{} -> {}", path.display(), out.display()),
            Err(e) => {
                failed += 1;
                eprintln!("{}: {e:#}", path.display());
            }
        }
    }
    if failed == args.images.len() {
        bail!(
            "none of the {} images could be undistorted (see above)",
            failed
        );
    }
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn undistort_one(
    path: &Path,
    dir: &Path,
    map: &UndistortMap,
    size: ImageSize,
) -> anyhow::Result<PathBuf> {
    let name = path.file_name().context("the path names no file")?;
    let out = dir.join(name);
    let format = image::ImageFormat::from_path(path)
        .context("unknown image type (give .png, .jpg or .tif files)")?;
    remap_file(path, &out, map, size, format)?;
    Ok(out)
}

/// Resamples the image at `path` (of `size`, the map's source size) through `map` and writes
/// it to `out` in `format`. Refuses to overwrite the original.
pub fn remap_file(
    path: &Path,
    out: &Path,
    map: &UndistortMap,
    size: ImageSize,
    format: image::ImageFormat,
) -> anyhow::Result<()> {
    if std::fs::canonicalize(out).ok() == std::fs::canonicalize(path).ok() && out.exists() {
        bail!("the output would overwrite the original; choose another -o");
    }
    let image = image::open(path).context("cannot read the image")?;
    if (image.width(), image.height()) != (size.width, size.height) {
        bail!(
            "the image is {}x{} but the calibration is for {}x{} images",
            image.width(),
            image.height(),
            size.width,
            size.height
        );
    }
    let resampled = remap(&image, map).context("resampling")?;
    let mut bytes = Vec::new();
    resampled
        .write_to(&mut std::io::Cursor::new(&mut bytes), format)
        .context("encoding the resampled image")?;
    write_atomic(out, &bytes)?;
    Ok(())
}
