//! The files a calibration writes into its output folder, made in memory first and then
//! written all or nothing.
//!
//! calibration.json (the result), camera.yml (OpenCV), cameras.txt (COLMAP),
//! camera.cameramodel (mrcal), camchain.yaml (Kalibr), summary.txt (photogrammetric, mm) and
//! report.html.
//!
//! The exports to other tools need a camera of OpenCV's family. When the chosen model has no
//! exact OpenCV form (a Brown shear B2, radial terms beyond K3), they hold the OpenCV model
//! fitted to it over the image, and a warning in the result says so with the fit's residual.
//! An export whose format still cannot hold the camera (Kalibr has no k3, mrcal no
//! Kannala-Brandt, ...) is left out with a note that says why; every other failure stops the
//! run before anything is written.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use collinear_camera::fit::{fit_model, FitOptions};
use collinear_camera::{Camera, LensModel};
use collinear_export::{opencv_form, ExportError};
use collinear_io::{to_json_string, write_atomic, CalibrationResult, CameraRecord, Warning};
use collinear_report::{render_report, ReportOptions};

/// One output file, in memory.
pub struct OutputFile {
    pub name: &'static str,
    pub bytes: Vec<u8>,
}

/// Everything a calibration writes, and the exports left out with the reason.
pub struct Outputs {
    pub files: Vec<OutputFile>,
    pub skipped: Vec<(&'static str, String)>,
}

/// How the report and the summary are made.
#[derive(Clone, Debug, Default)]
pub struct OutputOptions {
    pub pixel_pitch_mm: Option<f64>,
    /// The calibrated images, for the report's reprojection overlays.
    pub images: Vec<PathBuf>,
}

/// Largest projection difference (pixels, over the image) accepted for the fitted OpenCV
/// camera of the exports before a larger model is tried.
const FIT_TOLERANCE_PX: f64 = 0.01;

/// The camera the exports hold: `camera` itself when OpenCV's family represents it exactly,
/// otherwise the closest of opencv5 and opencv8 fitted over the image, with the warning that
/// says so.
pub(crate) fn export_camera(camera: &Camera) -> anyhow::Result<(Camera, Option<Warning>)> {
    let reason = match opencv_form(camera) {
        Ok(_) => return Ok((camera.clone(), None)),
        Err(ExportError::NotRepresentable { reason, .. }) => reason,
        Err(e) => return Err(e.into()),
    };
    let mut best: Option<collinear_camera::fit::FitReport> = None;
    for name in ["opencv5", "opencv8"] {
        let fit = fit_model(camera, LensModel::from_name(name)?, &FitOptions::default())
            .with_context(|| {
                format!("fitting {name} to {} for the exports", camera.model.name())
            })?;
        let better = best.as_ref().is_none_or(|b| fit.max_px < b.max_px);
        if better {
            best = Some(fit);
        }
        if best.as_ref().is_some_and(|b| b.max_px <= FIT_TOLERANCE_PX) {
            break;
        }
    }
    let Some(fit) = best else {
        bail!("no OpenCV model could be fitted to {}", camera.model.name());
    };
    let warning = Warning {
        code: "exports-fitted".into(),
        message: format!(
            "{} has no exact OpenCV form ({reason}); camera.yml, cameras.txt, camera.cameramodel and camchain.yaml hold {} fitted to it over the image, which projects within rms {:.5} px, max {:.5} px of it.",
            camera.model.name(),
            fit.camera.model.name(),
            fit.rms_px,
            fit.max_px
        ),
        remedy: "Use calibration.json where collinear reads it, or calibrate with --mode joint --model opencv5 for an exact OpenCV camera.".into(),
    };
    Ok((fit.camera, Some(warning)))
}

/// Builds every output of `result` in memory (adding the warning of a fitted export camera to
/// the result).
pub fn build_outputs(
    result: &CalibrationResult,
    options: &OutputOptions,
) -> anyhow::Result<Outputs> {
    let camera = collinear_export::result_camera(result)?;
    let (exported, warning) = export_camera(&camera)?;
    let mut result = result.clone();
    let mut for_exports = result.clone();
    if let Some(w) = warning {
        println!("note: {}\n    what to do: {}", w.message, w.remedy);
        result.warnings.push(w);
        for_exports.camera = CameraRecord::from(&exported);
    }
    let result = &result;
    let mut outputs = Outputs {
        files: vec![OutputFile {
            name: "calibration.json",
            bytes: to_json_string(result).into_bytes(),
        }],
        skipped: Vec::new(),
    };
    let exports: [(&'static str, collinear_export::Result<String>); 5] = [
        ("camera.yml", collinear_export::opencv_yaml(&for_exports)),
        (
            "cameras.txt",
            collinear_export::colmap_cameras_txt(&for_exports),
        ),
        (
            "camera.cameramodel",
            collinear_export::mrcal_cameramodel(&exported),
        ),
        (
            "camchain.yaml",
            collinear_export::kalibr_camchain(&for_exports),
        ),
        (
            "summary.txt",
            collinear_export::photogrammetric_summary(result, options.pixel_pitch_mm),
        ),
    ];
    for (name, made) in exports {
        match made {
            Ok(text) => outputs.files.push(OutputFile {
                name,
                bytes: text.into_bytes(),
            }),
            Err(e @ ExportError::NotRepresentable { .. }) => {
                outputs.skipped.push((name, e.to_string()))
            }
            Err(e) => return Err(e).with_context(|| format!("making {name}")),
        }
    }
    let report = render_report(
        result,
        &ReportOptions {
            overlay_images: options.images.clone(),
            pixel_pitch_mm: options.pixel_pitch_mm,
            ..ReportOptions::default()
        },
    )
    .context("making report.html")?;
    outputs.files.push(OutputFile {
        name: "report.html",
        bytes: report.into_bytes(),
    });
    Ok(outputs)
}

/// Fails early, before any work, when `dir` cannot be an output folder: it is a file, or its
/// parent does not exist.
pub fn check_output_dir(dir: &Path) -> anyhow::Result<()> {
    if dir.exists() {
        if !dir.is_dir() {
            bail!(
                "the output {} exists and is not a folder; choose another -o",
                dir.display()
            );
        }
        return Ok(());
    }
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        if !parent.is_dir() {
            bail!(
                "the folder {} (parent of the output {}) does not exist; create it first or choose another -o",
                parent.display(),
                dir.display()
            );
        }
    }
    Ok(())
}

/// Writes `files` into `dir` all or nothing: each goes whole into a staging folder inside
/// `dir` first, and only when all are there are they renamed into place. On any failure the
/// staging folder is removed, and so is `dir` when this call created it; files already in `dir`
/// from an earlier run are left as they were.
pub fn write_outputs(dir: &Path, files: &[OutputFile]) -> anyhow::Result<()> {
    check_output_dir(dir)?;
    // A folder where a file should go would make a rename fail half-way: refuse it up front.
    if let Some(file) = files.iter().find(|f| dir.join(f.name).is_dir()) {
        bail!(
            "{} is a folder; remove it or choose another -o (nothing was written)",
            dir.join(file.name).display()
        );
    }
    let created = !dir.exists();
    if created {
        std::fs::create_dir(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let staging = dir.join(format!(".collinear-staging-{}", std::process::id()));
    let staged = (|| -> anyhow::Result<()> {
        std::fs::create_dir(&staging).with_context(|| format!("creating {}", staging.display()))?;
        for file in files {
            write_atomic(&staging.join(file.name), &file.bytes)?;
        }
        for file in files {
            std::fs::rename(staging.join(file.name), dir.join(file.name))
                .with_context(|| format!("moving {} into {}", file.name, dir.display()))?;
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&staging);
    if let Err(e) = staged {
        if created {
            let _ = std::fs::remove_dir_all(dir);
        }
        return Err(e.context(format!("nothing was written to {}", dir.display())));
    }
    Ok(())
}

/// Prints what was written and what was left out.
pub fn print_written(dir: &Path, outputs: &Outputs) {
    let names: Vec<&str> = outputs.files.iter().map(|f| f.name).collect();
    println!("wrote {} into {}", names.join(", "), dir.display());
    for (name, why) in &outputs.skipped {
        println!("not written: {name}: {why}");
    }
    if names.contains(&"report.html") {
        println!("report: {}", dir.join("report.html").display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("collinear-outputs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn files() -> Vec<OutputFile> {
        ["a.txt", "b.txt"]
            .into_iter()
            .map(|name| OutputFile {
                name,
                bytes: name.as_bytes().to_vec(),
            })
            .collect()
    }

    #[test]
    fn writes_every_file_and_leaves_no_staging_folder() {
        let dir = scratch("ok");
        write_outputs(&dir, &files()).unwrap();
        let mut names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["a.txt", "b.txt"]);
        assert_eq!(std::fs::read(dir.join("b.txt")).unwrap(), b"b.txt");
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// b.txt cannot be written (a folder of that name is in the way): a.txt is not written
    /// either, and the earlier content of the folder is untouched.
    #[test]
    fn a_failing_file_means_no_file_is_written() {
        let dir = scratch("fail");
        std::fs::create_dir_all(dir.join("b.txt")).unwrap();
        std::fs::write(dir.join("a.txt"), "old").unwrap();
        let err = write_outputs(&dir, &files()).unwrap_err().to_string();
        assert!(
            err.contains("b.txt") && err.contains("nothing was written"),
            "{err}"
        );
        assert_eq!(std::fs::read(dir.join("a.txt")).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2);
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// A Brown camera with a small shear: the exports get the OpenCV model fitted to it, within
    /// the fit tolerance, and a warning that names both models; an OpenCV camera is exported as
    /// it is.
    #[test]
    fn a_camera_without_an_opencv_form_is_fitted_for_the_exports() {
        let size = collinear_camera::ImageSize {
            width: 1024,
            height: 768,
        };
        let brown = Camera::new(
            LensModel::from_name("brown-k3-p-b").unwrap(),
            vec![
                614.4, 524.8, 376.6, -0.18, 0.05, -0.005, -2.5e-4, 4e-4, 2e-3, -8e-6,
            ],
            size,
        )
        .unwrap();
        let (exported, warning) = export_camera(&brown).unwrap();
        assert!(opencv_form(&exported).is_ok());
        let warning = warning.unwrap();
        assert!(warning.message.contains("B2") && warning.message.contains(&exported.model.name()));
        let d = collinear_calib::projection_difference(&brown, &exported, 32, 24, false).unwrap();
        assert!(d.max_px < FIT_TOLERANCE_PX, "{}", d.max_px);
        let (same, none) = export_camera(&exported).unwrap();
        assert_eq!(same, exported);
        assert!(none.is_none());
    }

    #[test]
    fn a_missing_parent_is_reported_before_anything_is_made() {
        let err = write_outputs(Path::new("/nonexistent-collinear/out"), &files())
            .unwrap_err()
            .to_string();
        assert!(err.contains("does not exist"), "{err}");
    }
}
