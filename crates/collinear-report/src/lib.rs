//! The calibration report: one self-contained HTML file (plots inline as SVG, no network, no
//! script libraries) made from a [`CalibrationResult`] alone, so `collinear report RESULT` can
//! remake it at any time.
//!
//! Each plot sits in a `<figure data-plot="NAME">` with a `<figcaption>` ([`PLOT_NAMES`]); a
//! section of the result file that is absent is said so in words instead. A few lines of
//! inline script count the plots and record script errors on `<body>` (`data-plots`,
//! `data-errors`), so a headless browser's DOM dump shows both. Every string taken from the
//! result is HTML-escaped. [`render_rig_report`] makes the same kind of page from a rig
//! calibration's `rig.json` ([`collinear_io::RigResult`]). Pixel coordinates: (0, 0) is the centre of the top-left pixel,
//! u right, v down.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod compared;
mod distortion;
pub mod html;
mod numbers;
mod overlay;
mod plots;
mod rig;
pub mod svg;

use std::path::{Path, PathBuf};

use collinear_io::CalibrationResult;

use crate::html::escape;

pub use crate::compared::{
    compared_with_section, render_history_page, write_history_page, ComparedWith,
};
pub use crate::rig::{render_rig_report, write_rig_report, RIG_PLOT_NAMES};

/// What can go wrong making a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Invalid(String),
}

/// Options of [`render_report`].
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// Page title; empty: derived from the result.
    pub title: String,
    /// Images (by path) whose file names match `result.images[].name`, for the overlays of
    /// detected vs reprojected points; images not found are skipped.
    pub overlay_images: Vec<PathBuf>,
    /// How many images get a reprojection overlay (those with the largest RMS);
    /// `None`: [`DEFAULT_OVERLAYS`].
    pub max_overlays: Option<usize>,
    /// Pixel pitch of the sensor, mm per pixel, for the photogrammetric view in millimetres;
    /// `None`: that view is given in pixels.
    pub pixel_pitch_mm: Option<f64>,
    /// The comparison with a reference calibration (`--reference`): a "compared with"
    /// section.
    pub compared_with: Option<ComparedWith>,
}

/// Number of reprojection overlays when [`ReportOptions::max_overlays`] is `None`.
pub const DEFAULT_OVERLAYS: usize = 4;

/// The `data-plot` names of the report's figures. Every one appears once when its data is in
/// the result, except "overlay", which appears once per overlaid image.
pub const PLOT_NAMES: [&str; 10] = [
    "residual-vectors",
    "radial-residuals",
    "distortion-profile",
    "distortion-field",
    "coverage",
    "projection-uncertainty",
    "per-image-rms",
    "correlations",
    "overlay",
    "cross-validation",
];

const STYLE: &str = "body{font-family:sans-serif;max-width:1000px;margin:1em auto;padding:0 1em;\
color:#222;line-height:1.4}h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;margin-top:1.6em}\
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}td,th{border:1px solid #ccc;\
padding:2px 8px;text-align:left}th{background:#f0f0f0}tr.hi td{background:#fff3d6}\
figure{margin:1em 0}figure svg,figure img{max-width:100%;height:auto}\
figcaption{font-size:.9em;color:#444;max-width:760px}.absent{color:#777;font-style:italic}\
.warnings li{margin:.3em 0}.warnings{background:#fff3d6;border:1px solid #e0b040;\
padding:.5em 1em .5em 2em}.remedy{display:block}.note{font-size:.85em;color:#555}\
.ok{color:#1a7f37}.warn{color:#b35900}nav a{margin-right:.8em}";

// Records script errors from the start, then counts the plots once the page is built: a
// headless browser's DOM dump then shows both on <body>.
const SCRIPT_HEAD: &str = "<script>window.__errors=[];window.addEventListener('error',\
function(e){window.__errors.push(String(e.message));if(document.body){document.body.\
setAttribute('data-errors',window.__errors.join(' | '));}});</script>";

const SCRIPT_TAIL: &str = "<script>(function(){var b=document.body;var f=document.\
querySelectorAll('figure[data-plot]');var c=0,s=0;for(var i=0;i<f.length;i++){\
if(f[i].querySelector('figcaption')){c++;}var g=f[i].querySelector('svg');if(g){var r=g.\
getBoundingClientRect();if(r.width>0&&r.height>0){s++;}}}b.setAttribute('data-plots',f.length);\
b.setAttribute('data-captioned',c);b.setAttribute('data-drawn',s);b.setAttribute('data-errors',\
window.__errors.join(' | '));})();</script>";

/// The report as one HTML document.
pub fn render_report(
    result: &CalibrationResult,
    options: &ReportOptions,
) -> Result<String, ReportError> {
    let title = if options.title.is_empty() {
        format!("collinear calibration: {}", result.camera.model)
    } else {
        options.title.clone()
    };
    check_pixel_pitch(options)?;
    let camera = result.camera.to_camera().ok();
    let overlays = options.max_overlays.unwrap_or(DEFAULT_OVERLAYS);
    let camera_plots = |f: fn(&collinear_camera::Camera) -> String, what: &str| match &camera {
        Some(c) => f(c),
        None => html::absent(&format!(
            "{what}: the camera in the result file could not be rebuilt (model \"{}\").",
            result.camera.model
        )),
    };
    let mut sections: Vec<(&str, &str, String)> = vec![
        ("warnings", "Warnings", numbers::warnings(result)),
        ("summary", "Summary", numbers::summary(result)),
        (
            "model",
            "Lens model: chosen and why",
            numbers::model_choice(result),
        ),
        (
            "parameters",
            "Parameters",
            numbers::parameters(result, camera.as_ref(), options.pixel_pitch_mm),
        ),
        (
            "sigma0",
            "sigma0 and its test",
            numbers::sigma0_test(result),
        ),
        (
            "correlations",
            "Correlations",
            plots::correlations(result) + &numbers::strong_correlations(result),
        ),
        (
            "residuals",
            "Residuals",
            plots::residual_vectors(result) + &plots::radial_residuals(result, camera.as_ref()),
        ),
        (
            "images",
            "Per-image RMS",
            plots::per_image_rms(result) + &numbers::per_image(result),
        ),
        ("outliers", "Outliers removed", numbers::outliers(result)),
        (
            "distortion",
            "Distortion",
            camera_plots(plots::distortion_profile, "Distortion profile")
                + &camera_plots(plots::distortion_field, "Distortion field"),
        ),
        ("coverage", "Sensor coverage", plots::coverage(result)),
        (
            "uncertainty",
            "Projection uncertainty",
            plots::projection_uncertainty(result),
        ),
        (
            "overlays",
            "Reprojection overlays",
            overlay::overlays(result, &options.overlay_images, overlays),
        ),
        (
            "cross-validation",
            "Cross-validation",
            plots::cross_validation(result) + &numbers::cross_validation_cameras(result),
        ),
        (
            "check-points",
            "Check points",
            numbers::check_points(result) + &numbers::scale_bars(result),
        ),
    ];
    if let Some(compared) = &options.compared_with {
        sections.insert(
            2,
            (
                "compared-with",
                "Compared with",
                compared::compared_with_section(compared),
            ),
        );
    }
    Ok(page(
        &title,
        &sections,
        "Made by collinear from the calibration result file alone. Pixel coordinates: (0, 0) \
         is the centre of the top-left pixel, u right, v down.",
    ))
}

/// Refuses a pixel pitch that is not a positive number.
fn check_pixel_pitch(options: &ReportOptions) -> Result<(), ReportError> {
    match options.pixel_pitch_mm {
        Some(p) if !(p.is_finite() && p > 0.0) => Err(ReportError::Invalid(format!(
            "pixel pitch {p} mm: it must be a positive number of mm per pixel"
        ))),
        _ => Ok(()),
    }
}

/// The HTML page: title, a navigation bar, the sections (id, heading, content markup), a
/// footnote, and the script that counts the plots.
fn page<I: AsRef<str>, H: AsRef<str>>(
    title: &str,
    sections: &[(I, H, String)],
    footnote: &str,
) -> String {
    let mut page = format!(
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{t}</title><style>{STYLE}</style>{SCRIPT_HEAD}</head><body><h1>{t}</h1><nav>",
        t = escape(title)
    );
    for (id, heading, _) in sections {
        page.push_str(&format!(
            "<a href=\"#{}\">{}</a>",
            escape(id.as_ref()),
            escape(heading.as_ref())
        ));
    }
    page.push_str("</nav>");
    for (id, heading, content) in sections {
        page.push_str(&format!(
            "<section id=\"{}\"><h2>{}</h2>{content}</section>",
            escape(id.as_ref()),
            escape(heading.as_ref())
        ));
    }
    page.push_str(&format!("<p class=\"note\">{}</p>", escape(footnote)));
    page.push_str(SCRIPT_TAIL);
    page.push_str("</body></html>");
    page
}

/// Renders the report and writes it to `path` whole or not at all.
pub fn write_report(
    path: &Path,
    result: &CalibrationResult,
    options: &ReportOptions,
) -> Result<(), ReportError> {
    let html = render_report(result, options)?;
    collinear_io::write_atomic(path, html.as_bytes())
        .map_err(|e| ReportError::Invalid(e.to_string()))
}
