//! `collinear rectify RIG.json IMAGES... -o DIR`: rectified stereo pairs (Bouguet's
//! rectification, the maps of OpenCV's stereoRectify + initUndistortRectifyMap), in which a
//! scene point has the same row in both images (the same column for a vertical rig).
//! `--projection latlon` rectifies into latitude-longitude views about the baseline instead,
//! which hold fisheye pairs beyond 180 degrees (rows are epipolar planes; a column difference
//! is an angular disparity).
//!
//! Pairs: when every image name starts with one of the two cameras' names, images pair up by
//! frame key as in `collinear calibrate --rig` (left01.jpg with right01.jpg); otherwise the
//! first half of the list is the left camera's and the second half the right one's, in order.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_io::{read_json, RigResult};
use collinear_rectify::{stereo_rotations, UndistortMap, View, ViewProjection};

use crate::limits;
use crate::output_set::OutputSet;
use crate::paths::{check_distinct_output_names, check_image_names, image_name, PathPlan};
use crate::rig::{camera_and_frame, relative_pose, rig_cameras, stereo_matrices};
use crate::undistort::{check_fov_arg, lens_fov_for, parse_projection, remap_image};

#[derive(Args)]
pub struct RectifyArgs {
    /// The rig calibration (rig.json of `collinear calibrate --rig`).
    rig: PathBuf,
    /// The images: left01.jpg right01.jpg ... (paired by name), or all left images then all
    /// right images in the same order. Each is written as DIR/<name>.png.
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// Output folder (created if missing; its parent must exist), replaced as a whole. Every
    /// image is checked before any is written: one that cannot be rectified writes nothing.
    #[arg(short, long)]
    output: PathBuf,
    /// 0: the rectified images show only valid pixels; 1: they keep every source pixel (black
    /// where there is none). As OpenCV's stereoRectify; pinhole views only [default: 0].
    #[arg(long)]
    alpha: Option<f64>,
    /// pinhole (OpenCV's rectification) or latlon (latitude about the baseline, longitude
    /// across it: fisheye pairs up to 180 degrees of longitude).
    #[arg(long, default_value = "pinhole", value_parser = parse_projection)]
    projection: ViewProjection,
    /// Longitude range of a latlon view, degrees [default: the left lens's horizontal field of
    /// view, at most 179].
    #[arg(long)]
    fov_deg: Option<f64>,
    /// The two cameras of the pair, by name, left first [default: the rig's first two].
    #[arg(long, value_name = "LEFT,RIGHT")]
    cameras: Option<String>,
}

/// The (left, right) image pairs of `images` by the rule of the module header.
fn pairs(images: &[PathBuf], names: [&str; 2]) -> anyhow::Result<Vec<(PathBuf, PathBuf)>> {
    let owned = [names[0].to_string(), names[1].to_string()];
    let assigned: Vec<Option<(usize, String)>> = images
        .iter()
        .map(|p| Ok(camera_and_frame(&image_name(p)?, &owned)))
        .collect::<anyhow::Result<_>>()?;
    if assigned.iter().all(Option::is_none) {
        if images.len() % 2 != 0 {
            bail!(
                "{} images do not split into left and right halves, and their names do not start with the camera names {} and {}; give LEFT... RIGHT... in the same order, or name them {}01.png, {}01.png, ...",
                images.len(),
                names[0],
                names[1],
                names[0],
                names[1]
            );
        }
        let half = images.len() / 2;
        return Ok(images[..half]
            .iter()
            .cloned()
            .zip(images[half..].iter().cloned())
            .collect());
    }
    if let Some(unmatched) = images.iter().zip(&assigned).find(|(_, a)| a.is_none()) {
        bail!(
            "{} belongs to neither camera {} nor {} (its name starts with neither); rename it or leave it out",
            unmatched.0.display(),
            names[0],
            names[1]
        );
    }
    let mut by_frame: BTreeMap<String, [Option<PathBuf>; 2]> = BTreeMap::new();
    for (path, (camera, key)) in images.iter().zip(assigned.into_iter().flatten()) {
        let slot = &mut by_frame.entry(key.clone()).or_default()[camera];
        if let Some(first) = slot {
            bail!(
                "{} and {} are both camera {} frame {key:?}; leave one out",
                first.display(),
                path.display(),
                names[camera]
            );
        }
        *slot = Some(path.clone());
    }
    by_frame
        .into_iter()
        .map(|(key, [left, right])| match (left, right) {
            (Some(l), Some(r)) => Ok((l, r)),
            (Some(p), None) | (None, Some(p)) => bail!(
                "{} (frame {key:?}) has no partner image of the other camera; give both images of every frame",
                p.display()
            ),
            (None, None) => bail!("frame {key:?} has no images"),
        })
        .collect()
}

/// The rectified view: `Some(fov)` for latlon, `None` for pinhole with its alpha.
fn rectified_view(args: &RectifyArgs) -> anyhow::Result<Option<Option<f64>>> {
    match args.projection {
        ViewProjection::Pinhole => {
            if args.fov_deg.is_some() {
                bail!("--fov-deg sets a latlon view's longitude range; a pinhole rectification takes --alpha");
            }
            let alpha = args.alpha.unwrap_or(0.0);
            if !(0.0..=1.0).contains(&alpha) {
                bail!(
                    "--alpha {alpha} is outside 0..1 (0: only valid pixels, 1: all source pixels)"
                );
            }
            Ok(None)
        }
        ViewProjection::LatLon => {
            if args.alpha.is_some() {
                bail!("--alpha applies to pinhole rectification; a latlon view takes --fov-deg");
            }
            if let Some(fov) = args.fov_deg {
                check_fov_arg(ViewProjection::LatLon, fov)?;
            }
            Ok(Some(args.fov_deg))
        }
        other => bail!(
            "--projection {}: stereo pairs are rectified into pinhole or latlon views (rows must be epipolar planes)",
            other.name()
        ),
    }
}

/// The two maps and their description, pinhole (alpha) or latlon.
fn rectification_maps(
    left: &collinear_camera::Camera,
    right: &collinear_camera::Camera,
    right_from_left: &collinear_geom::Rigid3,
    view: Option<Option<f64>>,
    alpha: f64,
    units: &str,
) -> anyhow::Result<(UndistortMap, UndistortMap, String)> {
    let Some(fov) = view else {
        let (_, rect) = stereo_matrices(left, right, right_from_left, alpha)
            .context("rectifying the pair (for a fisheye pair, --projection latlon)")?;
        let (left_map, right_map) = rect
            .maps(left, right)
            .context("computing the rectification maps")?;
        let p = &rect.left_camera.params;
        let text = format!(
            "(pinhole, alpha {alpha}): f {:.3}, left principal point ({:.3}, {:.3}), right ({:.3}, {:.3}), baseline {:.5} {units}{}",
            p[0],
            p[2],
            p[3],
            rect.right_camera.params[2],
            rect.right_camera.params[3],
            rect.right_rect_from_left_rect.translation.norm(),
            if rect.vertical { " (vertical rig: columns align)" } else { "" }
        );
        return Ok((left_map, right_map, text));
    };
    let rotations = stereo_rotations(right_from_left).context("rectifying the pair")?;
    let fov = match fov {
        Some(f) => f,
        None => lens_fov_for(left, ViewProjection::LatLon)?,
    };
    let view =
        View::with_fov(ViewProjection::LatLon, fov, left.image_size).context("the latlon view")?;
    let (left_map, right_map) = rotations
        .view_maps(left, right, &view)
        .context("computing the rectification maps")?;
    let text = format!(
        "(latlon, {fov:.1} degrees of longitude): {:.3} px per radian, centre ({:.3}, {:.3}), baseline {:.5} {units}; a column difference d px is an angular disparity d / {:.3} rad",
        view.fx,
        view.cx,
        view.cy,
        rotations.baseline.norm(),
        view.fx
    );
    Ok((left_map, right_map, text))
}

pub fn run(args: &RectifyArgs) -> anyhow::Result<ExitCode> {
    let view = rectified_view(args)?;
    check_image_names(&args.images)?;
    PathPlan::new()
        .input(&args.rig, "rig")
        .inputs(&args.images, "image")
        .output_folder(&args.output, "-o")
        .check()?;
    let rig: RigResult = read_json(&args.rig)?;
    if rig.cameras.len() < 2 {
        bail!(
            "{} has {} camera(s); rectification needs a stereo pair: calibrate two cameras with `collinear calibrate --rig left,right ...`",
            args.rig.display(),
            rig.cameras.len()
        );
    }
    let (a, b) = match &args.cameras {
        None => (0, 1),
        Some(text) => {
            let index = |name: &str| {
                rig.cameras
                    .iter()
                    .position(|c| c.name == name.trim())
                    .with_context(|| {
                        format!(
                            "--cameras: {} has no camera {name:?} (its cameras: {})",
                            args.rig.display(),
                            rig.cameras
                                .iter()
                                .map(|c| c.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        )
                    })
            };
            match text.split_once(',') {
                Some((l, r)) if l.trim() != r.trim() => (index(l)?, index(r)?),
                _ => bail!("--cameras {text:?} is not two different names LEFT,RIGHT"),
            }
        }
    };
    let names = [rig.cameras[a].name.as_str(), rig.cameras[b].name.as_str()];
    let pairs = pairs(&args.images, names)?;
    check_distinct_outputs(&pairs)?;
    let mut set = OutputSet::begin(&args.output, "rectify")?;
    let cameras = rig_cameras(&rig).with_context(|| args.rig.display().to_string())?;
    for camera in &cameras {
        limits::check_image_size(camera.image_size, &args.rig.display().to_string())?;
    }
    let (left, right) = (&cameras[a], &cameras[b]);
    let (left_map, right_map, description) = rectification_maps(
        left,
        right,
        &relative_pose(&rig, a, b),
        view,
        args.alpha.unwrap_or(0.0),
        &rig.units,
    )?;
    println!(
        "rectified cameras {} | {} {description}",
        names[0], names[1]
    );
    let mut written = Vec::new();
    let mut failures = Vec::new();
    for (l, r) in &pairs {
        for (path, map, size) in [
            (l, &left_map, left.image_size),
            (r, &right_map, right.image_size),
        ] {
            match rectify_one(path, map, size) {
                Ok((name, bytes)) => {
                    set.add(&name, &bytes)?;
                    written.push((path, set.final_path(&name)));
                }
                Err(e) => failures.push(format!("{}: {e:#}", path.display())),
            }
        }
    }
    if !failures.is_empty() {
        bail!(
            "{} of the {} images could not be rectified, so no pair was written (a pair is written whole or not at all): {}",
            failures.len(),
            2 * pairs.len(),
            failures.join("; ")
        );
    }
    set.commit()?;
    for (path, out) in written {
        println!("{} -> {}", path.display(), out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Every rectified image is written as `DIR/<stem>.png`: two inputs with one stem (cam0/001.png
/// and cam1/001.png) would overwrite each other, so they are refused before anything is written.
fn check_distinct_outputs(pairs: &[(PathBuf, PathBuf)]) -> anyhow::Result<()> {
    check_distinct_output_names(
        pairs.iter().flat_map(|(l, r)| [l, r]),
        rectified_name,
        "rename one of them (or put the camera name at the start of each file name)",
    )
}

/// The name a rectified image is written under: `<stem>.png`.
fn rectified_name(path: &Path) -> anyhow::Result<String> {
    let stem = path.file_stem().context("the path names no file")?;
    Ok(format!("{}.png", stem.to_string_lossy()))
}

/// The rectified image of `path`: its output name (`<stem>.png`) and PNG bytes.
fn rectify_one(
    path: &Path,
    map: &UndistortMap,
    size: collinear_camera::ImageSize,
) -> anyhow::Result<(String, Vec<u8>)> {
    let name = rectified_name(path)?;
    Ok((name, remap_image(path, map, size, image::ImageFormat::Png)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paths(names: &[&str]) -> Vec<PathBuf> {
        names.iter().map(PathBuf::from).collect()
    }

    #[test]
    fn inputs_with_one_stem_are_refused() {
        let same = vec![(PathBuf::from("cam0/001.png"), PathBuf::from("cam1/001.png"))];
        let e = check_distinct_outputs(&same).unwrap_err().to_string();
        assert!(
            e.contains("cam0/001.png") && e.contains("cam1/001.png"),
            "{e}"
        );
        let distinct = vec![(PathBuf::from("left01.png"), PathBuf::from("right01.png"))];
        assert!(check_distinct_outputs(&distinct).is_ok());
    }

    #[test]
    fn pairs_by_name_or_by_halves() {
        let by_name = pairs(
            &paths(&[
                "a/right02.jpg",
                "a/left01.jpg",
                "a/left02.jpg",
                "a/right01.jpg",
            ]),
            ["left", "right"],
        )
        .unwrap();
        assert_eq!(
            by_name,
            vec![
                (
                    PathBuf::from("a/left01.jpg"),
                    PathBuf::from("a/right01.jpg")
                ),
                (
                    PathBuf::from("a/left02.jpg"),
                    PathBuf::from("a/right02.jpg")
                ),
            ]
        );
        let halves = pairs(
            &paths(&["l1.png", "l2.png", "r1.png", "r2.png"]),
            ["left", "right"],
        )
        .unwrap();
        assert_eq!(
            halves[1],
            (PathBuf::from("l2.png"), PathBuf::from("r2.png"))
        );
        for (bad, expected) in [
            (&["l1.png", "l2.png", "r1.png"][..], "halves"),
            (&["left01.png", "right01.png", "x.png"][..], "x.png"),
            (
                &["left01.png", "right01.png", "left02.png"][..],
                "left02.png",
            ),
        ] {
            let err = pairs(&paths(bad), ["left", "right"])
                .unwrap_err()
                .to_string();
            assert!(err.contains(expected), "{bad:?}: {err}");
        }
    }
}
