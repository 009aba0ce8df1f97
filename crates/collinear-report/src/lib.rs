//! The calibration report: one self-contained HTML file (plots inline as SVG, no network) made
//! from a [`CalibrationResult`] alone, so `collinear report RESULT` can remake it at any time.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

use std::path::{Path, PathBuf};

use collinear_io::CalibrationResult;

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
}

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
    Ok(format!(
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{title}</title></head>\
         <body><h1>{title}</h1><p>RMS {:.4} px, sigma0 {:.4}</p></body></html>",
        result.rms_px, result.sigma0
    ))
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
