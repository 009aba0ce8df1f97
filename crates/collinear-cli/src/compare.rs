//! `collinear compare A B`: how far apart two calibrations of one camera project, over the
//! image, optionally after fitting the rotation between the two camera frames (as mrcal's
//! projection diff does). A and B: collinear results, OpenCV YAML or mrcal .cameramodel.
//! When both are collinear calibration.json files (they carry covariances), the statistics of
//! [`collinear_calib::compare_calibrations`] too: Hotelling's T^2, z-scores, Jennrich's
//! correlation test and the projection difference against its predicted sigma. The
//! statistics are the library's; here they are only printed (`--json`: one JSON object).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use collinear_calib::{
    compare_calibrations, projection_difference, CalibrationComparison, CompareOptions,
    ParameterEstimate, ProjectionDifference,
};
use collinear_camera::{Camera, ImageSize};
use collinear_export::read_camera_file;
use collinear_io::{read_json, write_atomic, CalibrationResult};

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
    /// Write the difference in units of its predicted sigma (sqrt of each point's Mahalanobis
    /// distance) as a heat map (.svg or .png); needs both files' covariances.
    #[arg(long)]
    sigma_map: Option<PathBuf>,
    /// Significance level of the verdict "the cameras differ".
    #[arg(long, default_value_t = 0.01)]
    alpha: f64,
    /// Print one JSON object (projection difference and statistics) instead of the text.
    #[arg(long)]
    json: bool,
}

/// Largest side of the grid the statistics are computed on.
const MAX_STATS_GRID_SIDE: usize = 64;

/// The grid of the statistics: `cols` x `rows` scaled down, aspect kept, to at most
/// [`MAX_STATS_GRID_SIDE`] a side.
fn stats_grid(cols: usize, rows: usize) -> (usize, usize) {
    let side = cols.max(rows);
    if side <= MAX_STATS_GRID_SIDE {
        return (cols, rows);
    }
    let scale = |n: usize| (n * MAX_STATS_GRID_SIDE).div_ceil(side).max(2);
    (scale(cols), scale(rows))
}

/// A calibration's estimate with its formal covariance and, when the file carries one, with
/// its image-level covariance ([`ParameterEstimate::image_level_from_result`]), or why there
/// is none.
pub(crate) fn read_estimate(
    path: &Path,
) -> Result<(ParameterEstimate, Option<ParameterEstimate>), String> {
    let result: CalibrationResult = read_json(path).map_err(|_| {
        format!(
            "{} is not a collinear calibration.json, which carries the covariances",
            path.display()
        )
    })?;
    let what = path.display().to_string();
    let formal = ParameterEstimate::from_result(&result, &what).map_err(|e| e.to_string())?;
    let image_level =
        ParameterEstimate::image_level_from_result(&result, &what).map_err(|e| e.to_string())?;
    Ok((formal, image_level))
}

/// The comparison the verdict rests on and, when that is the image-level one, the comparison
/// with the formal covariances alone.
struct Statistics {
    verdict: CalibrationComparison,
    formal: Option<CalibrationComparison>,
}

/// The statistics of a comparison when both files carry covariances, else the reason. When
/// both also carry an image-level covariance the verdict rests on it.
fn statistics(
    args: &CompareArgs,
    options: &CompareOptions,
) -> anyhow::Result<Result<Statistics, String>> {
    let ((a, a_image), (b, b_image)) = match (read_estimate(&args.a), read_estimate(&args.b)) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => return Ok(Err(e)),
    };
    let context = || {
        format!(
            "comparing {} and {} with their covariances",
            args.a.display(),
            args.b.display()
        )
    };
    let formal = compare_calibrations(&a, &b, options).with_context(context)?;
    Ok(Ok(match (a_image, b_image) {
        (Some(a_image), Some(b_image)) => {
            let mut verdict =
                compare_calibrations(&a_image, &b_image, options).with_context(context)?;
            verdict.notes.insert(
                0,
                format!(
                    "image-level covariances: each parameter's sigma is the larger of its formal and its jackknife (leave-one-image-out) sigma, the formal correlations kept, Hotelling's F on the jackknife's n - 1 dof; with the formal covariances alone Hotelling's p = {:.3e}, the projection test's p = {:.3e}",
                    formal.parameters.as_ref().map_or(f64::NAN, |p| p.hotelling.p_value),
                    formal.projection.p_value
                ),
            );
            Statistics {
                verdict,
                formal: Some(formal),
            }
        }
        _ => {
            let mut verdict = formal;
            verdict.notes.push(
                "formal covariances only (a file lacks the image-level covariance: recalibrate with this version of collinear calibrate); they leave out errors shared by the corners of one image".into(),
            );
            Statistics {
                verdict,
                formal: None,
            }
        }
    }))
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
fn stats_of(values: &[f64]) -> (f64, f64, f64) {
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
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        bail!(
            "--alpha {}: give a significance level between 0 and 1, e.g. 0.01",
            args.alpha
        );
    }
    let mut plan = PathPlan::new();
    plan.input(&args.a, "calibration")
        .input(&args.b, "calibration");
    for (map, flag) in [(&args.map, "--map"), (&args.sigma_map, "--sigma-map")] {
        if let Some(map) = map {
            plan.output_file(map, flag);
        }
    }
    plan.check()?;
    for (map, flag) in [(&args.map, "--map"), (&args.sigma_map, "--sigma-map")] {
        if let Some(map) = map {
            check_map(map, flag, args.grid)?;
        }
    }
    Ok(())
}

/// A map's format and, for SVG, the grid's size limit.
fn check_map(map: &Path, flag: &str, grid: ImageSize) -> anyhow::Result<()> {
    let svg = map
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    let side = limits::MAX_SVG_GRID_SIDE;
    if svg && (grid.width > side || grid.height > side) {
        bail!(
            "{flag} {}: an SVG map draws one rectangle per grid cell, at most {side}x{side} (--grid is {}x{}); give a .png map or a smaller --grid",
            map.display(),
            grid.width,
            grid.height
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
    // The statistics linearise every grid point (a 2 x parameters block each, then an SVD):
    // a finer grid than this adds nothing to a test of a few parameters.
    let options = CompareOptions {
        grid: stats_grid(cols, rows),
        fit_rotation: args.fit_rotation,
        alpha: args.alpha,
    };
    let statistics = statistics(args, &options)?;
    let formal = statistics.as_ref().ok().and_then(|s| s.formal.clone());
    let mut stats = statistics.map(|s| s.verdict);
    if let Ok(c) = &mut stats {
        if options.grid != (cols, rows) {
            c.notes.push(format!(
                "the statistics use a {}x{} grid (at most {MAX_STATS_GRID_SIDE} a side)",
                options.grid.0, options.grid.1
            ));
        }
    }
    if args.sigma_map.is_some() {
        if let Err(why) = &stats {
            bail!("--sigma-map needs both files' covariances: {why}");
        }
    }
    if args.json {
        println!("{}", json_report(args, &a, &b, &d, &stats, formal.as_ref()));
    } else {
        print_text(args, &a, &b, &d, &stats);
        if let Some(f) = &formal {
            print_formal(f);
        }
    }
    if let Some(path) = &args.map {
        let values = cells(&d.pixels, &d.differences_px, d.grid, a.image_size);
        write_map(
            path,
            &values,
            d.grid,
            a.image_size,
            "|projection difference|",
            "px",
        )?;
        if !args.json {
            println!("wrote {}", path.display());
        }
    }
    if let (Some(path), Ok(c)) = (&args.sigma_map, &stats) {
        let pt = &c.projection;
        let pixels: Vec<_> = pt
            .pixels
            .iter()
            .map(|p| nalgebra::Vector2::new(p[0], p[1]))
            .collect();
        let sigmas: Vec<f64> = pt.mahalanobis.iter().map(|m| m.sqrt()).collect();
        let values = cells(&pixels, &sigmas, pt.grid, a.image_size);
        write_map(
            path,
            &values,
            pt.grid,
            a.image_size,
            "projection difference / predicted sigma",
            "sigma",
        )?;
        if !args.json {
            println!("wrote {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The rotation angle of a rotation matrix, degrees.
fn angle_deg(r: &nalgebra::Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn print_text(
    args: &CompareArgs,
    a: &Camera,
    b: &Camera,
    d: &ProjectionDifference,
    stats: &Result<CalibrationComparison, String>,
) {
    println!(
        "A: {} ({}), B: {} ({}), {}x{} px, {} x {} grid ({} pixels compared)",
        args.a.display(),
        a.model.name(),
        args.b.display(),
        b.model.name(),
        a.image_size.width,
        a.image_size.height,
        d.grid.0,
        d.grid.1,
        d.pixels.len()
    );
    if args.fit_rotation {
        println!(
            "fitted rotation b_from_a: {:.4} degrees",
            angle_deg(&d.b_from_a)
        );
    }
    println!(
        "{:<22} {:>10} {:>10} {:>10}",
        "projection difference", "rms px", "median px", "max px"
    );
    for (label, values) in [
        ("whole image", d.differences_px.clone()),
        ("inner 80%", inner(d, a.image_size)),
    ] {
        let (rms, median, max) = stats_of(&values);
        println!("{label:<22} {rms:>10.4} {median:>10.4} {max:>10.4}");
    }
    match stats {
        Ok(c) => print_statistics(c),
        Err(why) => println!("statistics: none ({why})"),
    }
}

fn p_text(p: f64) -> String {
    if p < 1e-4 {
        format!("{p:.2e}")
    } else {
        format!("{p:.4}")
    }
}

fn print_statistics(c: &CalibrationComparison) {
    if let Some(p) = &c.parameters {
        println!(
            "{:<10} {:>14} {:>14} {:>12} {:>10} {:>7}",
            "parameter", "A", "B", "B - A", "sigma", "z"
        );
        for d in &p.parameters {
            println!(
                "{:<10} {:>14.6} {:>14.6} {:>12.4e} {:>10.3e} {:>+7.2}",
                d.name, d.a, d.b, d.difference, d.sigma, d.z
            );
        }
        if !p.not_compared.is_empty() {
            println!("held, not compared: {}", p.not_compared.join(", "));
        }
        let h = &p.hotelling;
        match h.dof2 {
            Some(nu) => println!(
                "Hotelling T^2 {:.3}, F {:.3} on ({}, {:.1}) dof, p = {}",
                h.t2,
                h.f,
                h.dof1,
                nu,
                p_text(h.p_value)
            ),
            None => println!(
                "Hotelling T^2 {:.3} on chi-square({}) (a redundancy is unknown), p = {}",
                h.t2,
                h.dof1,
                p_text(h.p_value)
            ),
        }
        if let Some(r) = &p.correlation {
            println!(
                "Jennrich correlation test chi2 {:.3} on {} dof (n {} and {} images), p = {} (network geometry; not in the verdict)",
                r.chi_square, r.dof, r.n_a, r.n_b, p_text(r.p_value)
            );
        }
    }
    let pt = &c.projection;
    println!(
        "projection: rms {:.4} px against {:.4} px predicted; chi2 {:.3} on {} dof, p = {}; unexplained rms {:.2e} px; points beyond chi2(2) 99%: {} of {}",
        pt.rms_px,
        pt.predicted_rms_px,
        pt.chi_square,
        pt.dof,
        p_text(pt.p_value),
        pt.unexplained_rms_px,
        pt.mahalanobis.iter().filter(|m| **m > 9.21).count(),
        pt.mahalanobis.len()
    );
    for note in &c.notes {
        println!("note: {note}");
    }
    println!(
        "verdict: {} (p = {}, alpha {})",
        if c.different {
            "the calibrations differ"
        } else {
            "consistent with one camera"
        },
        p_text(c.p_value),
        c.alpha
    );
}

/// The formal-only Hotelling and projection tests, below an image-level verdict.
fn print_formal(c: &CalibrationComparison) {
    if let Some(p) = &c.parameters {
        println!(
            "formal covariances only: Hotelling T^2 {:.3}, p = {}",
            p.hotelling.t2,
            p_text(p.hotelling.p_value)
        );
    }
    println!(
        "formal covariances only: projection chi2 {:.3} on {} dof, p = {}",
        c.projection.chi_square,
        c.projection.dof,
        p_text(c.projection.p_value)
    );
}

/// The JSON object: `statistics` is the comparison the verdict rests on, with `covariance`
/// naming it ("image-level" or "formal"); with image-level covariances `statistics.formal` is
/// the comparison with the formal ones alone and `statistics.image_level` repeats the
/// verdict's tests.
fn json_report(
    args: &CompareArgs,
    a: &Camera,
    b: &Camera,
    d: &ProjectionDifference,
    stats: &Result<CalibrationComparison, String>,
    formal: Option<&CalibrationComparison>,
) -> String {
    let (rms, median, max) = stats_of(&d.differences_px);
    let mut object = serde_json::json!({
        "a": args.a.display().to_string(),
        "b": args.b.display().to_string(),
        "model_a": a.model.name(),
        "model_b": b.model.name(),
        "image_size": [a.image_size.width, a.image_size.height],
        "projection_difference": {
            "grid": [d.grid.0, d.grid.1],
            "fit_rotation": args.fit_rotation,
            "rotation_deg": angle_deg(&d.b_from_a),
            "pixels_compared": d.pixels.len(),
            "rms_px": rms,
            "median_px": median,
            "max_px": max,
        },
    });
    match stats {
        Ok(c) => {
            let with_hotelling = |c: &CalibrationComparison| {
                let mut value = serde_json::to_value(c).unwrap_or(serde_json::Value::Null);
                if let (Some(map), Some(p)) = (value.as_object_mut(), &c.parameters) {
                    // The names at the top level too: hotelling {t2, f, dof1, dof2,
                    // p_value}.
                    map.insert(
                        "hotelling".into(),
                        serde_json::to_value(&p.hotelling).unwrap_or_default(),
                    );
                }
                value
            };
            let mut value = with_hotelling(c);
            if let Some(map) = value.as_object_mut() {
                map.insert(
                    "covariance".into(),
                    if formal.is_some() {
                        "image-level"
                    } else {
                        "formal"
                    }
                    .into(),
                );
                if let Some(f) = formal {
                    map.insert("formal".into(), with_hotelling(f));
                    map.insert("image_level".into(), with_hotelling(c));
                }
            }
            object["statistics"] = value;
        }
        Err(why) => {
            object["statistics"] = serde_json::Value::Null;
            object["statistics_note"] = why.clone().into();
        }
    }
    serde_json::to_string_pretty(&finite(object)).unwrap_or_default()
}

/// JSON has no NaN or infinity: such numbers become null.
fn finite(value: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match value {
        Value::Array(items) => Value::Array(items.into_iter().map(finite).collect()),
        Value::Object(map) => Value::Object(map.into_iter().map(|(k, v)| (k, finite(v))).collect()),
        other => other,
    }
}

/// Grid cell values (row-major, NaN where a pixel could not be compared) from the sampled
/// pixels and their values.
fn cells(
    pixels: &[nalgebra::Vector2<f64>],
    values_at: &[f64],
    (cols, rows): (usize, usize),
    size: ImageSize,
) -> Vec<f64> {
    let mut values = vec![f64::NAN; cols * rows];
    for (p, v) in pixels.iter().zip(values_at) {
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

fn write_map(
    path: &Path,
    values: &[f64],
    grid: (usize, usize),
    size: ImageSize,
    what: &str,
    unit: &str,
) -> anyhow::Result<()> {
    let max = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-12);
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let bytes = match extension.as_str() {
        "svg" => svg_map(values, grid, size, max, what, unit).into_bytes(),
        "png" => png_map(values, grid, max)?,
        _ => bail!("{}: the map is written as .svg or .png", path.display()),
    };
    Ok(write_atomic(path, &bytes)?)
}

fn svg_map(
    values: &[f64],
    (cols, rows): (usize, usize),
    size: ImageSize,
    max: f64,
    what: &str,
    unit: &str,
) -> String {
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
                if v.is_finite() { format!("{v:.4} {unit}") } else { "not compared".into() }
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
        "<text x=\"{}\" y=\"12\">{max:.3} {unit}</text><text x=\"{}\" y=\"{:.0}\">0 {unit}</text>\n<text x=\"0\" y=\"{:.0}\">{what} over the {}x{} image</text>\n</svg>\n",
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
        assert_eq!(stats_of(&[3.0, 1.0, 2.0]).1, 2.0);
        let (rms, median, max) = stats_of(&[1.0, 3.0]);
        assert_eq!((median, max), (2.0, 3.0));
        assert!((rms - 5.0f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn stats_grid_keeps_small_grids_and_the_aspect_of_large_ones() {
        assert_eq!(stats_grid(32, 24), (32, 24));
        assert_eq!(stats_grid(1000, 800), (64, 52));
        assert_eq!(stats_grid(4096, 2), (64, 2));
    }

    #[test]
    fn colour_ramp_ends() {
        assert_eq!(colour(0.0), [68, 1, 84]);
        assert_eq!(colour(1.0), [253, 231, 37]);
        assert_eq!(colour(f64::NAN), [68, 1, 84]);
    }
}
