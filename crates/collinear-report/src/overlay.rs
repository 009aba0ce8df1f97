//! Reprojection overlays: detected vs reprojected points on a few images, over a downscaled
//! greyscale copy of the image when its file is at hand (embedded as a PNG data URI), else on
//! a blank sensor frame.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use collinear_io::{CalibratedImage, CalibrationResult};

use crate::html::{absent, base64, figure, short, sig};
use crate::plots::{quantile, round_scale, PLOT_WIDTH};
use crate::svg::{Margins, Plot};

/// Width of the embedded copy of an image, pixels: enough to see the target, small enough to
/// keep the page at a few hundred kB per overlay.
pub const OVERLAY_IMAGE_WIDTH: u32 = 640;

/// The images to overlay: the `count` with the largest RMS among those with residuals, worst
/// first (the ones worth a look).
pub fn choose_images(result: &CalibrationResult, count: usize) -> Vec<&CalibratedImage> {
    let mut images: Vec<&CalibratedImage> = result
        .images
        .iter()
        .filter(|i| !i.residuals.is_empty())
        .collect();
    images.sort_by(|a, b| b.rms_px.total_cmp(&a.rms_px));
    images.truncate(count);
    images
}

/// The file among `paths` whose file name is the image's (image names may carry folders).
pub fn find_image_file<'a>(name: &str, paths: &'a [PathBuf]) -> Option<&'a PathBuf> {
    let wanted = Path::new(name).file_name()?;
    paths.iter().find(|p| p.file_name() == Some(wanted))
}

/// A greyscale PNG of the image at `path`, downscaled to at most [`OVERLAY_IMAGE_WIDTH`] wide,
/// as a data URI. The error says why the file could not be used.
pub fn embedded_png(path: &Path, expected: (u32, u32)) -> Result<String, String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if (img.width(), img.height()) != expected {
        return Err(format!(
            "{} is {} x {} px but the calibration is of {} x {} px images",
            path.display(),
            img.width(),
            img.height(),
            expected.0,
            expected.1
        ));
    }
    let grey = img.to_luma8();
    let width = OVERLAY_IMAGE_WIDTH.min(grey.width()).max(1);
    let height = ((u64::from(grey.height()) * u64::from(width)) / u64::from(grey.width().max(1)))
        .max(1) as u32;
    let small =
        image::imageops::resize(&grey, width, height, image::imageops::FilterType::Triangle);
    let mut png = Vec::new();
    image::DynamicImage::ImageLuma8(small)
        .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| format!("{}: cannot encode the overlay PNG: {e}", path.display()))?;
    Ok(format!("data:image/png;base64,{}", base64(&png)))
}

/// One overlay figure per chosen image.
pub fn overlays(result: &CalibrationResult, image_files: &[PathBuf], count: usize) -> String {
    let size = result.camera.image_size;
    if size.width == 0 || size.height == 0 {
        return absent("Reprojection overlays: the camera has no image size.");
    }
    let chosen = choose_images(result, count);
    if chosen.is_empty() {
        return absent(
            "Reprojection overlays: this result file has no per-point residuals \
             (images[].residuals), so detected and reprojected points are unknown.",
        );
    }
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    chosen
        .iter()
        .map(|image| overlay(image, image_files, (w, h), (size.width, size.height)))
        .collect()
}

fn overlay(
    image: &CalibratedImage,
    image_files: &[PathBuf],
    (w, h): (f64, f64),
    size: (u32, u32),
) -> String {
    let margins = Margins {
        top: 20.0,
        ..Margins::default()
    };
    let mut plot = Plot::sensor(PLOT_WIDTH, margins, w, h);
    let background = match find_image_file(&image.name, image_files) {
        Some(path) => embedded_png(path, size).map(Some),
        None => Ok(None),
    };
    let backdrop_note = match &background {
        Ok(Some(uri)) => {
            let (x0, y0) = plot.at(-0.5, -0.5);
            let (x1, y1) = plot.at(w - 0.5, h - 0.5);
            plot.raw(&format!(
                "<image href=\"{uri}\" x=\"{x0:.1}\" y=\"{y0:.1}\" width=\"{:.1}\" height=\"{:.1}\" \
                 preserveAspectRatio=\"none\"/>",
                x1 - x0,
                y1 - y0
            ));
            "over a greyscale copy of the image".to_string()
        }
        Ok(None) => {
            plot.rect(-0.5, -0.5, w - 0.5, h - 0.5, "#f4f4f4", "none");
            "on a blank sensor frame (the image file was not given to the report)".to_string()
        }
        Err(why) => {
            plot.rect(-0.5, -0.5, w - 0.5, h - 0.5, "#f4f4f4", "none");
            format!("on a blank sensor frame (the image could not be used: {why})")
        }
    };
    let lengths: Vec<f64> = image
        .residuals
        .iter()
        .map(|p| p.residual_px[0].hypot(p.residual_px[1]))
        .collect();
    let max = lengths.iter().copied().fold(0.0, f64::max);
    let p95 = quantile(&lengths, 0.95).unwrap_or(1.0).max(1e-12);
    let scale = round_scale(0.03 * w / p95);
    for p in &image.residuals {
        let [u, v] = p.observed_px;
        let [du, dv] = p.residual_px;
        // projected = observed - residual.
        let (pu, pv) = (u - du, v - dv);
        plot.circle(u, v, 3.0, "none", "#00c000");
        plot.plus(pu, pv, 3.0, "#e00000");
        plot.arrow(pu, pv, du, dv, scale, "#ffb000");
    }
    plot.axes("u (px)", "v (px)");
    plot.screen_text(
        plot.margins.left,
        14.0,
        &format!(
            "{}: green o detected, red + reprojected, orange: residual x{}",
            image.name,
            short(scale, 3)
        ),
        11.0,
        "start",
        "#000",
    );
    let caption = format!(
        "Reprojection overlay of {} ({} points, RMS {} px, largest residual {} px), {backdrop_note}: \
         detected corners (green circles), where the calibration projects them (red crosses), and \
         the residual from reprojected to detected drawn {}x longer (orange).",
        image.name,
        image.residuals.len(),
        sig(image.rms_px, 3),
        sig(max, 3),
        short(scale, 3)
    );
    figure("overlay", &plot.finish(), &caption)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_files_are_matched_by_file_name() {
        let files = vec![
            PathBuf::from("/data/a/left01.jpg"),
            PathBuf::from("right01.jpg"),
        ];
        assert_eq!(find_image_file("left01.jpg", &files), Some(&files[0]));
        assert_eq!(
            find_image_file("other/dir/right01.jpg", &files),
            Some(&files[1])
        );
        assert_eq!(find_image_file("left02.jpg", &files), None);
        assert_eq!(find_image_file("", &files), None);
    }

    #[test]
    fn an_embedded_image_is_a_decodable_downscaled_greyscale_png() {
        let dir =
            std::env::temp_dir().join(format!("collinear-report-overlay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("im.png");
        let rgb = image::RgbImage::from_fn(1280, 960, |x, y| {
            image::Rgb([(x % 256) as u8, (y % 256) as u8, 7])
        });
        rgb.save(&path).unwrap();
        let uri = embedded_png(&path, (1280, 960)).unwrap();
        let b64 = uri.strip_prefix("data:image/png;base64,").unwrap();
        let bytes = decode_base64(b64);
        let back = image::load_from_memory(&bytes).unwrap();
        assert_eq!((back.width(), back.height()), (640, 480));
        assert!(matches!(back, image::DynamicImage::ImageLuma8(_)));
        let err = embedded_png(&path, (640, 480)).unwrap_err();
        assert!(
            err.contains("1280 x 960") && err.contains("640 x 480"),
            "{err}"
        );
        let missing = embedded_png(&dir.join("nope.png"), (1, 1)).unwrap_err();
        assert!(missing.contains("nope.png"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn decode_base64(s: &str) -> Vec<u8> {
        let table = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut out = Vec::new();
        let (mut acc, mut bits) = (0u32, 0);
        for c in s.bytes().filter(|c| *c != b'=') {
            acc = (acc << 6) | table.iter().position(|t| *t == c).unwrap() as u32;
            bits += 6;
            if bits >= 8 {
                bits -= 8;
                out.push((acc >> bits) as u8);
                acc &= (1 << bits) - 1;
            }
        }
        out
    }
}
