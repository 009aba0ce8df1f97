//! `collinear undistort CALIB IMAGES... -o DIR`: undistorted images through the pinhole camera
//! of OpenCV's getOptimalNewCameraMatrix (alpha 0: only valid pixels, 1: every source pixel
//! kept), or through a view of a chosen projection and field of view (`--projection`,
//! `--fov-deg`: equirectangular, cylindrical, stereographic, latlon, pinhole) for wide lenses.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_camera::ImageSize;
use collinear_export::read_camera_file;
use collinear_rectify::{
    horizontal_fov_deg, optimal_new_camera, remap, UndistortMap, View, ViewProjection,
};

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
    /// where there is none). As OpenCV's getOptimalNewCameraMatrix; pinhole views without
    /// --fov-deg only [default: 0].
    #[arg(long)]
    alpha: Option<f64>,
    /// The output view: pinhole (straight lines straight, below 180 degrees across),
    /// stereographic, equirectangular or cylindrical (panoramas, up to 360), latlon (up to
    /// 180; rows are planes through the x axis).
    #[arg(long, default_value = "pinhole", value_parser = parse_projection)]
    projection: ViewProjection,
    /// Horizontal field of view of the output, degrees [default: pinhole: by --alpha; the
    /// other projections: the lens's own, measured along the principal point's row].
    #[arg(long)]
    fov_deg: Option<f64>,
    /// Image size WxH for calibration files that do not store it.
    #[arg(long, value_parser = parse_size)]
    image_size: Option<ImageSize>,
}

/// A `--projection` value.
pub fn parse_projection(text: &str) -> Result<ViewProjection, String> {
    ViewProjection::from_name(text).ok_or_else(|| {
        let names: Vec<&str> = ViewProjection::ALL.iter().map(|p| p.name()).collect();
        format!(
            "unknown projection {text:?}: give one of {}",
            names.join(", ")
        )
    })
}

/// How the output's focal length is chosen.
enum OutputView {
    /// OpenCV's alpha rule, pinhole.
    Alpha(f64),
    /// A projection with a horizontal field of view (None: the lens's own).
    Fov(ViewProjection, Option<f64>),
}

fn output_view(args: &UndistortArgs) -> anyhow::Result<OutputView> {
    if let Some(alpha) = args.alpha {
        if !(0.0..=1.0).contains(&alpha) {
            bail!("--alpha {alpha} is outside 0..1 (0: only valid pixels, 1: all source pixels)");
        }
        if args.projection != ViewProjection::Pinhole || args.fov_deg.is_some() {
            bail!(
                "--alpha chooses a pinhole view's focal length; with --projection {} or --fov-deg give the field of view instead (drop --alpha)",
                args.projection.name()
            );
        }
    }
    if let Some(fov) = args.fov_deg {
        check_fov_arg(args.projection, fov)?;
    }
    Ok(match (args.projection, args.fov_deg) {
        (ViewProjection::Pinhole, None) => OutputView::Alpha(args.alpha.unwrap_or(0.0)),
        (projection, fov) => OutputView::Fov(projection, fov),
    })
}

/// The map and its description for the output view of `camera`.
fn undistort_map(
    camera: &collinear_camera::Camera,
    view: OutputView,
) -> anyhow::Result<(UndistortMap, String)> {
    let size = camera.image_size;
    match view {
        OutputView::Alpha(alpha) => {
            let rectified = optimal_new_camera(camera, alpha, size).with_context(|| {
                match horizontal_fov_deg(camera) {
                    Ok(fov) if fov >= 150.0 => format!(
                        "computing the undistorted camera: this lens sees {fov:.0} degrees across, more than a pinhole view holds; give --projection equirectangular (or stereographic, cylindrical), or a pinhole --fov-deg below 180"
                    ),
                    _ => "computing the undistorted camera".to_string(),
                }
            })?;
            let map =
                UndistortMap::new(camera, &rectified, None).context("computing the pixel map")?;
            let p = &rectified.params;
            Ok((
                map,
                format!(
                    "undistorted camera (pinhole, alpha {alpha}): fx {:.3} fy {:.3} cx {:.3} cy {:.3}, {}x{} px",
                    p[0], p[1], p[2], p[3], size.width, size.height
                ),
            ))
        }
        OutputView::Fov(projection, fov) => {
            let fov = match fov {
                Some(f) => f,
                None => lens_fov_for(camera, projection)?,
            };
            let view = View::with_fov(projection, fov, size).context("the output view")?;
            let map =
                UndistortMap::for_view(camera, &view, None).context("computing the pixel map")?;
            Ok((
                map,
                format!(
                    "undistorted view ({}, {fov:.1} degrees across): fx {:.3} fy {:.3} cx {:.3} cy {:.3} px per radian or plane unit, {}x{} px",
                    projection.name(),
                    view.fx,
                    view.fy,
                    view.cx,
                    view.cy,
                    size.width,
                    size.height
                ),
            ))
        }
    }
}

/// A `--fov-deg` value `projection` can span, or the error naming the option.
pub(crate) fn check_fov_arg(projection: ViewProjection, fov: f64) -> anyhow::Result<()> {
    projection
        .check_fov(fov)
        .with_context(|| format!("--fov-deg {fov}"))
}

/// The lens's horizontal field of view, at most a degree inside what `projection` can hold.
pub(crate) fn lens_fov_for(
    camera: &collinear_camera::Camera,
    projection: ViewProjection,
) -> anyhow::Result<f64> {
    let lens = horizontal_fov_deg(camera).context("measuring the lens's field of view")?;
    Ok(lens.min(projection.max_fov_deg() - 1.0))
}

pub fn run(args: &UndistortArgs) -> anyhow::Result<ExitCode> {
    let view = output_view(args)?;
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
    let (map, description) = undistort_map(&camera, view)?;
    println!("{description}");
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
