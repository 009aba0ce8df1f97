//! `collinear compare A B`: how far apart two calibrations of one camera project, over the
//! image, optionally after fitting the rotation between the two camera frames (as mrcal's
//! projection diff does). A and B: collinear results, OpenCV YAML or mrcal .cameramodel.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_calib::{projection_difference, ProjectionDifference};
use collinear_camera::{Camera, ImageSize};
use collinear_export::read_camera_file;
use collinear_io::write_atomic;

use crate::calibrate::parse_size;
use crate::limits;
use crate::paths::PathPlan;

#[derive(Args)]
pub struct CompareArgs {
    /// First calibration: calibration.json, OpenCV YAML (camera.yml) or mrcal .cameramodel.
    a: PathBuf,
    /// Second calibration, of the same camera (same image size).
    b: PathBuf,
    /// Fit the rotation between the two camera frames first: what a reconstruction sees.
    #[arg(long)]
    fit_rotation: bool,
    /// Grid of sampled pixels, COLSxROWS.
    #[arg(long, default_value = "32x24", value_parser = parse_size)]
    grid: ImageSize,
    /// Image size WxH for files that do not store it (OpenCV's plain matrix files).
    #[arg(long, value_parser = parse_size)]
    image_size: Option<ImageSize>,
    /// Write the difference over the image as a heat map (.svg or .png).
    #[arg(long)]
    map: Option<PathBuf>,
}

/// Reads both cameras; a file without an image size takes the other's.
fn read_pair(args: &CompareArgs) -> anyhow::Result<(Camera, Camera)> {
    let first = read_camera_file(&args.a, args.image_size);
    let second = read_camera_file(&args.b, args.image_size);
    let (a, b) = match (first, second) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(_), Ok(b)) => (read_camera_file(&args.a, Some(b.image_size))?, b),
        (Ok(a), Err(_)) => {
            let b = read_camera_file(&args.b, Some(a.image_size))?;
            (a, b)
        }
        (Err(e), Err(_)) => return Err(e.into()),
    };
    if a.image_size != b.image_size {
        bail!(
            "{} is for {}x{} images but {} for {}x{}; compare calibrations of the same camera",
            args.a.display(),
            a.image_size.width,
            a.image_size.height,
            args.b.display(),
            b.image_size.width,
            b.image_size.height
        );
    }
    Ok((a, b))
}

/// rms, median and max of `values`.
fn stats(values: &[f64]) -> (f64, f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let rms = (values.iter().map(|d| d * d).sum::<f64>() / values.len() as f64).sqrt();
    let median = collinear_geom::robust::median(values).unwrap_or(f64::NAN);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (rms, median, max)
}

/// The differences at pixels inside the central 80% of the image in both directions.
fn inner(d: &ProjectionDifference, size: ImageSize) -> Vec<f64> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let centre = size.center();
    d.pixels
        .iter()
        .zip(&d.differences_px)
        .filter(|(p, _)| (p.x - centre.x).abs() <= 0.4 * w && (p.y - centre.y).abs() <= 0.4 * h)
        .map(|(_, v)| *v)
        .collect()
}

/// The limits of the flags and the map's path, checked before any work.
fn check_args(args: &CompareArgs) -> anyhow::Result<()> {
    limits::check_grid(args.grid)?;
    if let Some(size) = args.image_size {
        limits::check_image_size(size, "--image-size")?;
    }
    let Some(map) = &args.map else {
        return Ok(());
    };
    PathPlan::new()
        .input(&args.a, "calibration")
        .input(&args.b, "calibration")
        .output_file(map, "--map")
        .check()?;
    let svg = map
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    let side = limits::MAX_SVG_GRID_SIDE;
    if svg && (args.grid.width > side || args.grid.height > side) {
        bail!(
            "--map {}: an SVG map draws one rectangle per grid cell, at most {side}x{side} (--grid is {}x{}); give a .png map or a smaller --grid",
            map.display(),
            args.grid.width,
            args.grid.height
        );
    }
    Ok(())
}

pub fn run(args: &CompareArgs) -> anyhow::Result<ExitCode> {
    check_args(args)?;
    let (a, b) = read_pair(args)?;
    let (cols, rows) = (args.grid.width as usize, args.grid.height as usize);
    let d = projection_difference(&a, &b, cols, rows, args.fit_rotation)
        .context("comparing the projections")?;
    println!(
        "A: {} ({}), B: {} ({}), {}x{} px, {} x {} grid ({} pixels compared)",
        args.a.display(),
        a.model.name(),
        args.b.display(),
        b.model.name(),
        a.image_size.width,
        a.image_size.height,
        cols,
        rows,
        d.pixels.len()
    );
    if args.fit_rotation {
        let r = d.b_from_a;
        let angle = ((r.trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        println!("fitted rotation b_from_a: {angle:.4} degrees");
    }
    println!(
        "{:<22} {:>10} {:>10} {:>10}",
        "projection difference", "rms px", "median px", "max px"
    );
    for (label, values) in [
        ("whole image", d.differences_px.clone()),
        ("inner 80%", inner(&d, a.image_size)),
    ] {
        let (rms, median, max) = stats(&values);
        println!("{label:<22} {rms:>10.4} {median:>10.4} {max:>10.4}");
    }
    if let Some(path) = &args.map {
        write_map(path, &d, a.image_size)?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Grid cell values (row-major, NaN where a pixel could not be compared) from the sampled pixels.
fn cells(d: &ProjectionDifference, size: ImageSize) -> Vec<f64> {
    let (cols, rows) = d.grid;
    let mut values = vec![f64::NAN; cols * rows];
    for (p, v) in d.pixels.iter().zip(&d.differences_px) {
        let c = ((p.x + 0.5) / f64::from(size.width) * cols as f64 - 0.5).round();
        let r = ((p.y + 0.5) / f64::from(size.height) * rows as f64 - 0.5).round();
        if c >= 0.0 && r >= 0.0 && (c as usize) < cols && (r as usize) < rows {
            values[r as usize * cols + c as usize] = *v;
        }
    }
    values
}

/// Dark blue (0) through green to yellow (1): a perceptually ordered ramp.
fn colour(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let mut out = [0u8; 3];
    for (k, o) in out.iter_mut().enumerate() {
        *o = (STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k])).round() as u8;
    }
    out
}

fn write_map(path: &Path, d: &ProjectionDifference, size: ImageSize) -> anyhow::Result<()> {
    let values = cells(d, size);
    let max = d.max_px.max(1e-12);
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let bytes = match extension.as_str() {
        "svg" => svg_map(&values, d.grid, size, max).into_bytes(),
        "png" => png_map(&values, d.grid, max)?,
        _ => bail!("{}: the map is written as .svg or .png", path.display()),
    };
    Ok(write_atomic(path, &bytes)?)
}

fn svg_map(values: &[f64], (cols, rows): (usize, usize), size: ImageSize, max: f64) -> String {
    let width = 640.0;
    let cell = width / cols as f64;
    let height = width * f64::from(size.height) / f64::from(size.width);
    let cell_h = height / rows as f64;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" font-family=\"sans-serif\" font-size=\"12\">\n",
        width + 90.0,
        height + 30.0
    );
    for r in 0..rows {
        for c in 0..cols {
            let v = values[r * cols + c];
            let fill = if v.is_finite() {
                let [red, green, blue] = colour(v / max);
                format!("rgb({red},{green},{blue})")
            } else {
                "#ccc".into()
            };
            svg.push_str(&format!(
                "<rect x=\"{:.2}\" y=\"{:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"{fill}\"><title>{}</title></rect>\n",
                c as f64 * cell,
                r as f64 * cell_h,
                cell + 0.3,
                cell_h + 0.3,
                if v.is_finite() { format!("{v:.4} px") } else { "not compared".into() }
            ));
        }
    }
    for k in 0..=10 {
        let t = f64::from(k) / 10.0;
        let [red, green, blue] = colour(t);
        svg.push_str(&format!(
            "<rect x=\"{}\" y=\"{:.2}\" width=\"16\" height=\"{:.2}\" fill=\"rgb({red},{green},{blue})\"/>\n",
            width + 10.0,
            height * (1.0 - t) - height / 22.0,
            height / 11.0
        ));
    }
    svg.push_str(&format!(
        "<text x=\"{}\" y=\"12\">{max:.3} px</text><text x=\"{}\" y=\"{:.0}\">0 px</text>\n<text x=\"0\" y=\"{:.0}\">|projection difference| over the {}x{} image</text>\n</svg>\n",
        width + 30.0,
        width + 30.0,
        height,
        height + 22.0,
        size.width,
        size.height
    ));
    svg
}

fn png_map(values: &[f64], (cols, rows): (usize, usize), max: f64) -> anyhow::Result<Vec<u8>> {
    // 16 px per cell for small grids, fewer for large ones (the map stays near 1024 px).
    let cell = (1024 / cols.max(rows).max(1)).clamp(1, 16) as u32;
    let mut img = image::RgbImage::new(cols as u32 * cell, rows as u32 * cell);
    for (x, y, pixel) in img.enumerate_pixels_mut() {
        let v = values[(y / cell) as usize * cols + (x / cell) as usize];
        pixel.0 = if v.is_finite() {
            colour(v / max)
        } else {
            [200, 200, 200]
        };
    }
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding the map")?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_odd_and_even_counts() {
        assert_eq!(stats(&[3.0, 1.0, 2.0]).1, 2.0);
        let (rms, median, max) = stats(&[1.0, 3.0]);
        assert_eq!((median, max), (2.0, 3.0));
        assert!((rms - 5.0f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn colour_ramp_ends() {
        assert_eq!(colour(0.0), [68, 1, 84]);
        assert_eq!(colour(1.0), [253, 231, 37]);
        assert_eq!(colour(f64::NAN), [68, 1, 84]);
    }
}
