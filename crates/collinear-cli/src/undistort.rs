//! `collinear undistort CALIB IMAGES... -o DIR`: undistorted images through the pinhole camera
//! of OpenCV's getOptimalNewCameraMatrix (alpha 0: only valid pixels, 1: every source pixel
//! kept).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_camera::ImageSize;
use collinear_export::read_camera_file;
use collinear_rectify::{optimal_new_camera, remap, UndistortMap};

use crate::calibrate::parse_size;
use crate::limits;
use crate::output_set::OutputSet;
use crate::paths::{check_distinct_output_names, check_image_names, image_name, PathPlan};

#[derive(Args)]
pub struct UndistortArgs {
    /// The calibration: calibration.json, OpenCV YAML or mrcal .cameramodel.
    calibration: PathBuf,
    /// Images taken with that camera (same size); each is written under its own name.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Output folder (created if missing; its parent must exist), replaced as a whole: it must
    /// hold none of the inputs and nothing collinear did not write.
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
    if let Some(size) = args.image_size {
        limits::check_image_size(size, "--image-size")?;
    }
    check_image_names(&args.images)?;
    check_distinct_names(&args.images)?;
    PathPlan::new()
        .input(&args.calibration, "calibration")
        .inputs(&args.images, "image")
        .output_folder(&args.output, "-o")
        .check()?;
    let mut set = OutputSet::begin(&args.output, "undistort")?;
    let camera = read_camera_file(&args.calibration, args.image_size)?;
    limits::check_image_size(camera.image_size, &args.calibration.display().to_string())?;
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
    let mut written = Vec::new();
    for path in &args.images {
        let format = image::ImageFormat::from_path(path)
            .context("unknown image type (give .png, .jpg or .tif files)");
        match format.and_then(|f| remap_image(path, &map, camera.image_size, f)) {
            Ok(bytes) => {
                let name = image_name(path)?;
                set.add(&name, &bytes)?;
                written.push((path, set.final_path(&name)));
            }
            Err(e) => eprintln!("{}: {e:#}", path.display()),
        }
    }
    let failed = args.images.len() - written.len();
    if written.is_empty() {
        bail!(
            "none of the {} images could be undistorted (see above); nothing was written",
            failed
        );
    }
    set.commit()?;
    for (path, out) in written {
        println!("{} -> {}", path.display(), out.display());
    }
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Each image is written under its own file name: two inputs with one name (cam0/001.png and
/// cam1/001.png) are refused, naming both, before anything is written.
fn check_distinct_names(images: &[PathBuf]) -> anyhow::Result<()> {
    check_distinct_output_names(
        images,
        image_name,
        "rename one of them or undistort them into separate folders",
    )
}

/// Resamples the image at `path` (of `size`, the map's source size) through `map`, encoded in
/// `format`.
pub fn remap_image(
    path: &Path,
    map: &UndistortMap,
    size: ImageSize,
    format: image::ImageFormat,
) -> anyhow::Result<Vec<u8>> {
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
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_inputs_with_one_name_are_refused_naming_both() {
        let images = vec![PathBuf::from("cam0/001.png"), PathBuf::from("cam1/001.png")];
        let e = check_distinct_names(&images).unwrap_err().to_string();
        assert!(
            e.contains("cam0/001.png") && e.contains("cam1/001.png"),
            "{e}"
        );
        assert!(check_distinct_names(&images[..1]).is_ok());
    }
}
