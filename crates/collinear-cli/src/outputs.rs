//! The files a calibration writes into its output folder, made in memory first and then
//! written all or nothing as one output set (`output_set`).
//!
//! calibration.json (the result), camera.yml (OpenCV), cameras.txt (COLMAP),
//! camera.cameramodel (mrcal), camchain.yaml (Kalibr), basalt.json (Basalt), summary.txt
//! (photogrammetric, mm) and report.html.
//!
//! Each export asks [`ExportFormat`] whether it holds the calibrated camera exactly. When it
//! does not (a Brown shear B2 in OpenCV, a Double Sphere camera in COLMAP, ...), the export
//! holds the closest model the format has, fitted to the camera over the valid region (the
//! image pixels whose rays the fitted model can represent), and a warning in the result says
//! which model and how close (RMS and max px). An export is left out, with a warning that says
//! why, when no model of the format can be fitted: the image has rays its models cannot
//! represent (a perspective model cannot see at or beyond 90 degrees), or (mrcal's OPENCV8)
//! the fit is off by more than [`ACCEPT_MAX_PX`]; every
//! other failure stops the run before anything is written. [`ExportCameras`] is the one piece
//! of code that makes this choice, for every format.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use collinear_camera::fit::{fit_model, grid_pixels, FitOptions, FitReport};
use collinear_camera::{Camera, LensModel};
use collinear_export::{ExportError, ExportFormat};
use collinear_io::{to_json_string, CalibrationResult, CameraRecord, Warning};
use collinear_report::{render_report, ReportOptions};

use crate::output_set::OutputSet;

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

/// Largest projection difference (pixels, over the image) at which a fitted model is taken
/// without trying the format's next model.
const FIT_TOLERANCE_PX: f64 = 0.01;

/// Largest projection difference (pixels, the maximum over the valid region) of a fitted
/// OPENCV8 model that the mrcal export still holds; a worse fit leaves camera.cameramodel out.
/// The other exports hold their closest model however close it is, with the warning.
pub(crate) const ACCEPT_MAX_PX: f64 = 0.3;

/// The largest maximum difference of a fitted camera that `format`'s file holds.
fn accept_max_px(format: ExportFormat) -> f64 {
    match format {
        ExportFormat::Mrcal => ACCEPT_MAX_PX,
        _ => f64::INFINITY,
    }
}

/// What one export holds.
#[derive(Clone, Debug)]
pub(crate) enum ExportChoice {
    /// The camera itself.
    Exact(Camera),
    /// A model the format holds, fitted to the camera: `reason` why the camera itself is not
    /// held, the fit's residual over the valid region.
    Fitted {
        camera: Camera,
        reason: String,
        rms_px: f64,
        max_px: f64,
    },
    /// Nothing the format holds is close enough: why.
    LeftOut(String),
}

/// Chooses the camera of each export for one calibrated camera, fitting each model once
/// however many formats ask for it.
pub(crate) struct ExportCameras<'a> {
    source: &'a Camera,
    fits: HashMap<LensModel, Result<FitReport, String>>,
    /// Sample pixels (of the fit's grid) whose rays point at or behind the image plane, and
    /// the samples the source unprojects.
    behind: Option<(usize, usize)>,
}

impl<'a> ExportCameras<'a> {
    pub(crate) fn new(source: &'a Camera) -> Self {
        ExportCameras {
            source,
            fits: HashMap::new(),
            behind: None,
        }
    }

    /// The fit of `model` to the source over the image (its valid region), cached.
    fn fit(&mut self, model: LensModel) -> Result<FitReport, String> {
        let source = self.source;
        self.fits
            .entry(model)
            .or_insert_with(|| {
                fit_model(source, model, &FitOptions::default()).map_err(|e| e.to_string())
            })
            .clone()
    }

    /// (pixels with rays at or beyond 90 degrees, pixels with a ray) over the fit's grid.
    fn rays_behind(&mut self) -> (usize, usize) {
        let source = self.source;
        *self.behind.get_or_insert_with(|| {
            let rays: Vec<_> = grid_pixels(source.image_size, &FitOptions::default())
                .iter()
                .filter_map(|px| source.unproject(px).ok())
                .collect();
            let behind = rays.iter().filter(|ray| ray.z <= 0.0).count();
            (behind, rays.len())
        })
    }

    /// The camera `format` holds: the source when it holds it exactly, else the best of its
    /// [`ExportFormat::fit_models`] (the first within [`FIT_TOLERANCE_PX`], or the smallest
    /// maximum), kept when its maximum is within `accept_max_px`.
    pub(crate) fn choose(
        &mut self,
        format: ExportFormat,
        accept_max_px: f64,
    ) -> anyhow::Result<ExportChoice> {
        let reason = match format.holds(self.source) {
            Ok(()) => return Ok(ExportChoice::Exact(self.source.clone())),
            Err(ExportError::NotRepresentable { reason, .. }) => reason,
            Err(e) => return Err(e.into()),
        };
        let mut best: Option<FitReport> = None;
        let mut notes = Vec::new();
        for model in format.fit_models(self.source) {
            if model.is_perspective() {
                let (behind, seen) = self.rays_behind();
                if behind > 0 {
                    notes.push(format!(
                        "{behind} of {seen} sample pixels see rays at or beyond 90 degrees, which {} (a perspective model) cannot represent",
                        model.name()
                    ));
                    continue;
                }
            }
            let fit = match self.fit(model) {
                Ok(fit) => fit,
                Err(e) => {
                    notes.push(format!("fitting {}: {e}", model.name()));
                    continue;
                }
            };
            if let Err(e) = format.holds(&fit.camera) {
                notes.push(format!("the fitted {}: {e}", model.name()));
                continue;
            }
            if best.as_ref().is_none_or(|b| fit.max_px < b.max_px) {
                best = Some(fit);
            }
            if best.as_ref().is_some_and(|b| b.max_px <= FIT_TOLERANCE_PX) {
                break;
            }
        }
        Ok(match best {
            Some(fit) if fit.max_px <= accept_max_px => ExportChoice::Fitted {
                camera: fit.camera,
                reason,
                rms_px: fit.rms_px,
                max_px: fit.max_px,
            },
            Some(fit) => {
                notes.insert(
                    0,
                    format!(
                        "the closest model it holds, {} fitted over the valid region, is off by rms {:.5} px, max {:.5} px (more than {accept_max_px} px)",
                        fit.camera.model.name(),
                        fit.rms_px,
                        fit.max_px
                    ),
                );
                ExportChoice::LeftOut(format!("{reason}; {}", notes.join("; ")))
            }
            None => ExportChoice::LeftOut(format!(
                "{reason}; no model {} holds fits it: {}",
                format.name(),
                notes.join("; ")
            )),
        })
    }
}

/// The "exports-fitted" warning of the files `files` holding `fitted` instead of `source`.
fn fitted_warning(
    source: &Camera,
    fitted: &Camera,
    files: &[&str],
    reason: &str,
    rms_px: f64,
    max_px: f64,
) -> Warning {
    let (holds, files_hold) = if files.len() == 1 {
        ("it holds", "the file holds")
    } else {
        ("they hold", "the files hold")
    };
    Warning {
        code: "exports-fitted".into(),
        message: format!(
            "{} has no exact form in {} ({reason}); {holds} {} fitted to it over the valid region, which projects within rms {rms_px:.5} px, max {max_px:.5} px of it.",
            source.model.name(),
            files.join(", "),
            fitted.model.name(),
        ),
        remedy: format!(
            "Use calibration.json where collinear reads it, or calibrate with a --model that {files_hold} exactly (opencv4 suits every format but Basalt, kannala-brandt every format but mrcal)."
        ),
    }
}

/// The camera the OpenCV exports of a rig hold (stereo.yml, and camchain.yaml after it):
/// `camera` itself when OpenCV's perspective models or cv::fisheye hold it exactly, otherwise
/// the closest of them fitted over the valid region, with the warning that says so.
pub(crate) fn export_camera(camera: &Camera) -> anyhow::Result<(Camera, Option<Warning>)> {
    match ExportCameras::new(camera).choose(ExportFormat::OpenCvStereo, f64::INFINITY)? {
        ExportChoice::Exact(camera) => Ok((camera, None)),
        ExportChoice::Fitted {
            camera: fitted,
            reason,
            rms_px,
            max_px,
        } => {
            let warning = fitted_warning(
                camera,
                &fitted,
                &["the OpenCV exports"],
                &reason,
                rms_px,
                max_px,
            );
            Ok((fitted, Some(warning)))
        }
        ExportChoice::LeftOut(why) => bail!(
            "no OpenCV model can stand for {}: {why}",
            camera.model.name()
        ),
    }
}

/// The single-camera exports: file name and format.
const EXPORTS: [(&str, ExportFormat); 5] = [
    ("camera.yml", ExportFormat::OpenCvYaml),
    ("cameras.txt", ExportFormat::Colmap),
    ("camera.cameramodel", ExportFormat::Mrcal),
    ("camchain.yaml", ExportFormat::Kalibr),
    ("basalt.json", ExportFormat::Basalt),
];

/// The text of one export of `camera` (the result's camera replaced by it).
fn write_export(
    format: ExportFormat,
    result: &CalibrationResult,
    camera: &Camera,
) -> collinear_export::Result<String> {
    let mut result = result.clone();
    result.camera = CameraRecord::from(camera);
    match format {
        ExportFormat::OpenCvYaml | ExportFormat::OpenCvStereo => {
            collinear_export::opencv_yaml(&result)
        }
        ExportFormat::Colmap => collinear_export::colmap_cameras_txt(&result),
        ExportFormat::Mrcal => collinear_export::mrcal_cameramodel(camera),
        ExportFormat::Kalibr => collinear_export::kalibr_camchain(&result),
        ExportFormat::Basalt => collinear_export::basalt_calibration(camera),
    }
}

/// Builds every output of `result` in memory, adding to the result a warning for each fitted
/// export camera and for each export left out.
pub fn build_outputs(
    result: &CalibrationResult,
    options: &OutputOptions,
) -> anyhow::Result<Outputs> {
    let camera = collinear_export::result_camera(result)?;
    let mut chooser = ExportCameras::new(&camera);
    let mut exports = Vec::new();
    let mut skipped: Vec<(&'static str, String)> = Vec::new();
    // Fitted cameras by model, with the files that hold them, for one warning each.
    let mut fitted: Vec<(Camera, Vec<&'static str>, String, f64, f64)> = Vec::new();
    for (name, format) in EXPORTS {
        let held = match chooser
            .choose(format, accept_max_px(format))
            .with_context(|| format!("choosing the camera of {name}"))?
        {
            ExportChoice::Exact(camera) => camera,
            ExportChoice::Fitted {
                camera,
                reason,
                rms_px,
                max_px,
            } => {
                match fitted.iter_mut().find(|f| f.0 == camera) {
                    Some(entry) => entry.1.push(name),
                    None => fitted.push((camera.clone(), vec![name], reason, rms_px, max_px)),
                }
                camera
            }
            ExportChoice::LeftOut(why) => {
                skipped.push((name, why));
                continue;
            }
        };
        match write_export(format, result, &held) {
            Ok(text) => exports.push(OutputFile {
                name,
                bytes: text.into_bytes(),
            }),
            Err(e @ ExportError::NotRepresentable { .. }) => skipped.push((name, e.to_string())),
            Err(e) => return Err(e).with_context(|| format!("making {name}")),
        }
    }
    let mut result = result.clone();
    for (fit, files, reason, rms_px, max_px) in &fitted {
        let w = fitted_warning(&camera, fit, files, reason, *rms_px, *max_px);
        println!("note: {}\n    what to do: {}", w.message, w.remedy);
        result.warnings.push(w);
    }
    for (name, why) in &skipped {
        result.warnings.push(Warning {
            code: "export-left-out".into(),
            message: format!("{name} was not written: {why}"),
            remedy: "Calibrate with a lens model that the format holds, or use calibration.json where collinear reads it.".into(),
        });
    }
    let result = &result;
    let mut outputs = Outputs {
        files: vec![OutputFile {
            name: "calibration.json",
            bytes: to_json_string(result).into_bytes(),
        }],
        skipped,
    };
    outputs.files.extend(exports);
    match collinear_export::photogrammetric_summary(result, options.pixel_pitch_mm) {
        Ok(text) => outputs.files.push(OutputFile {
            name: "summary.txt",
            bytes: text.into_bytes(),
        }),
        Err(e @ ExportError::NotRepresentable { .. }) => {
            outputs.skipped.push(("summary.txt", e.to_string()))
        }
        Err(e) => return Err(e).context("making summary.txt"),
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

/// Writes `files` as the set of `set` (see [`OutputSet`]): all of them replace OUT's earlier
/// set in one step, or nothing changes.
pub fn write_outputs(mut set: OutputSet, files: &[OutputFile]) -> anyhow::Result<()> {
    for file in files {
        set.add(file.name, &file.bytes)?;
    }
    set.commit()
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
        assert!(collinear_export::opencv_form(&exported).is_ok());
        let warning = warning.unwrap();
        assert!(warning.message.contains("B2") && warning.message.contains(&exported.model.name()));
        let d = collinear_calib::projection_difference(&brown, &exported, 32, 24, false).unwrap();
        assert!(d.max_px < FIT_TOLERANCE_PX, "{}", d.max_px);
        let (same, none) = export_camera(&exported).unwrap();
        assert_eq!(same, exported);
        assert!(none.is_none());
    }

    fn wide(model: &str, params: &[f64]) -> Camera {
        Camera::new(
            LensModel::from_name(model).unwrap(),
            params.to_vec(),
            collinear_camera::ImageSize {
                width: 1280,
                height: 960,
            },
        )
        .unwrap()
    }

    fn file<'a>(outputs: &'a Outputs, name: &str) -> Option<&'a str> {
        outputs
            .files
            .iter()
            .find(|f| f.name == name)
            .map(|f| std::str::from_utf8(&f.bytes).unwrap())
    }

    /// The rms and max of a warning's "rms X px, max Y px".
    fn rms_max(message: &str) -> (f64, f64) {
        let after = |key: &str| -> f64 {
            let rest = &message[message.find(key).unwrap() + key.len()..];
            rest.split(' ').next().unwrap().parse().unwrap()
        };
        (after("rms "), after("max "))
    }

    /// RMS and max projection difference between `source` and `fitted` over the fit's grid:
    /// the pixels the source unprojects (and, for a perspective `fitted`, whose rays are in
    /// front of the camera), each ray projected by `fitted`.
    fn recompute(source: &Camera, fitted: &Camera) -> (f64, f64) {
        let options = FitOptions::default();
        let (mut sum, mut max, mut n) = (0.0, 0.0_f64, 0);
        for row in 0..options.grid_rows {
            for col in 0..options.grid_cols {
                let px = nalgebra::Vector2::new(
                    1279.0 * col as f64 / (options.grid_cols - 1) as f64,
                    959.0 * row as f64 / (options.grid_rows - 1) as f64,
                );
                let Ok(ray) = source.unproject(&px) else {
                    continue;
                };
                if fitted.model.is_perspective() && ray.z <= 0.0 {
                    continue;
                }
                let d = (fitted.project(&ray).unwrap() - px).norm();
                sum += d * d;
                max = max.max(d);
                n += 1;
            }
        }
        ((sum / n as f64).sqrt(), max)
    }

    /// Every output of a camera of each new model: the files that hold it exactly read back to
    /// it; a fitted file reads back to a camera whose difference from it, recomputed, is the
    /// warning's RMS and max; a file left out has a warning that says why.
    #[test]
    fn the_wide_angle_models_are_exported_exactly_fitted_or_left_out_with_why() {
        let kb4 = wide(
            "kannala-brandt",
            &[420.5, 421.0, 640.1, 479.2, 0.012, 0.0026, -0.0058, 0.0012],
        );
        let ds = wide(
            "double-sphere",
            &[352.5, 351.75, 640.7, 480.2, -0.21, 0.585],
        );
        let eucm = wide("eucm", &[455.25, 454.5, 639.6, 479.3, 0.625, 1.07]);
        let mei = wide(
            "mei",
            &[
                1105.5, 1104.25, 641.3, 478.9, 1.35, -0.18, 0.042, 2.5e-4, -1.5e-4,
            ],
        );
        for source in [kb4, ds, eucm, mei] {
            let name = source.model.name();
            let result = CalibrationResult {
                camera: CameraRecord::from(&source),
                ..Default::default()
            };
            let outputs = build_outputs(&result, &OutputOptions::default()).unwrap();
            let back: CalibrationResult =
                serde_json::from_str(file(&outputs, "calibration.json").unwrap()).unwrap();
            let fitted_warnings: Vec<&Warning> = back
                .warnings
                .iter()
                .filter(|w| w.code == "exports-fitted")
                .collect();
            let read_back = |file_name: &str, text: &str| -> Camera {
                match file_name {
                    "camera.yml" => collinear_export::parse_opencv_yaml(text)
                        .unwrap()
                        .camera(None)
                        .unwrap(),
                    "camera.cameramodel" => {
                        collinear_export::parse_mrcal_cameramodel(text).unwrap()
                    }
                    "basalt.json" => {
                        collinear_export::parse_basalt_calibration(text).unwrap()[0].clone()
                    }
                    "cameras.txt" => {
                        collinear_export::parse_colmap_camera_line(text.lines().last().unwrap())
                            .unwrap()
                            .1
                    }
                    _ => unreachable!(),
                }
            };
            for export in [
                "camera.yml",
                "cameras.txt",
                "camera.cameramodel",
                "basalt.json",
            ] {
                let warning = fitted_warnings
                    .iter()
                    .find(|w| w.message.contains(&format!(" {export}")));
                let Some(text) = file(&outputs, export) else {
                    let why = back
                        .warnings
                        .iter()
                        .find(|w| w.code == "export-left-out" && w.message.starts_with(export))
                        .unwrap_or_else(|| panic!("{name}: {export} left out without a warning"));
                    assert!(outputs.skipped.iter().any(|(n, _)| *n == export));
                    println!("{name}: {}", why.message);
                    continue;
                };
                let camera = read_back(export, text);
                match warning {
                    None => {
                        // Exact: the same projection everywhere (the COLMAP camera is in
                        // collinear's pixel origin again after reading).
                        let d =
                            collinear_calib::projection_difference(&source, &camera, 32, 24, false)
                                .unwrap();
                        assert!(d.max_px < 1e-9, "{name} {export}: {}", d.max_px);
                        println!("{name}: {export} exact as {}", camera.model.name());
                    }
                    Some(w) => {
                        assert!(w.message.contains(&camera.model.name()), "{}", w.message);
                        let (rms, max) = rms_max(&w.message);
                        let (rms2, max2) = recompute(&source, &camera);
                        assert!(
                            (rms - rms2).abs() <= 1e-5 && (max - max2).abs() <= 1e-5,
                            "{name} {export}: warning {rms} {max}, recomputed {rms2} {max2}"
                        );
                        if export == "camera.cameramodel" {
                            assert!(max <= ACCEPT_MAX_PX, "{}", w.message);
                        }
                        println!("{name}: {export}: {}", w.message);
                    }
                }
            }
            // Kalibr holds every one of these models exactly.
            assert!(file(&outputs, "camchain.yaml").is_some(), "{name}");
            assert!(!fitted_warnings
                .iter()
                .any(|w| w.message.contains("camchain.yaml")));
        }
    }

    /// A splined camera (fitted to a fisheye): camera.cameramodel holds it exactly and reads
    /// back to it bit for bit; every other export holds a fitted model, or is left out, with
    /// the warning that says how close (recomputed here) or why.
    #[test]
    fn a_splined_camera_is_exported_exactly_to_mrcal_and_fitted_elsewhere() {
        let kb4 = wide(
            "kannala-brandt",
            &[420.5, 421.0, 640.1, 479.2, 0.012, 0.0026, -0.0058, 0.0012],
        );
        let model = LensModel::from_name("splined-stereographic-o3-16x12-fov200").unwrap();
        let source = fit_model(&kb4, model, &FitOptions::default())
            .unwrap()
            .camera;
        let result = CalibrationResult {
            camera: CameraRecord::from(&source),
            ..Default::default()
        };
        let outputs = build_outputs(&result, &OutputOptions::default()).unwrap();
        let mrcal = collinear_export::parse_mrcal_cameramodel(
            file(&outputs, "camera.cameramodel").unwrap(),
        )
        .unwrap();
        assert_eq!(mrcal, source);
        let back: CalibrationResult =
            serde_json::from_str(file(&outputs, "calibration.json").unwrap()).unwrap();
        assert!(!back
            .warnings
            .iter()
            .any(|w| w.message.contains("camera.cameramodel")));
        let yml = file(&outputs, "camera.yml").unwrap();
        let fitted = collinear_export::parse_opencv_yaml(yml)
            .unwrap()
            .camera(None)
            .unwrap();
        let warning = back
            .warnings
            .iter()
            .find(|w| w.code == "exports-fitted" && w.message.contains(" camera.yml"))
            .unwrap();
        assert!(
            warning.message.contains(&fitted.model.name()),
            "{}",
            warning.message
        );
        let (rms, max) = rms_max(&warning.message);
        let (rms2, max2) = recompute(&source, &fitted);
        assert!(
            (rms - rms2).abs() <= 1e-5 && (max - max2).abs() <= 1e-5,
            "warning {rms} {max}, recomputed {rms2} {max2}"
        );
        println!("splined: camera.yml: {}", warning.message);
        for export in ["cameras.txt", "basalt.json", "camchain.yaml"] {
            let said = back.warnings.iter().any(|w| {
                (w.code == "exports-fitted" || w.code == "export-left-out")
                    && w.message.contains(export)
            });
            assert!(said, "{export}: no warning");
        }
    }

    /// A lens that sees beyond 90 degrees inside the image cannot be an OPENCV8 camera: no
    /// camera.cameramodel, and the reason says so.
    #[test]
    fn a_lens_seeing_beyond_90_degrees_has_no_mrcal_file() {
        // KB4 with f = 300 px: the image corner (800 px off the centre) is ~150 degrees.
        let source = wide(
            "kannala-brandt",
            &[300.0, 300.0, 640.0, 480.0, 0.0, 0.0, 0.0, 0.0],
        );
        let mut chooser = ExportCameras::new(&source);
        let ExportChoice::LeftOut(why) =
            chooser.choose(ExportFormat::Mrcal, ACCEPT_MAX_PX).unwrap()
        else {
            panic!("an mrcal camera for a 150-degree lens");
        };
        assert!(
            why.contains("90 degrees") && why.contains("opencv8"),
            "{why}"
        );
        assert!(matches!(
            chooser.choose(ExportFormat::Basalt, ACCEPT_MAX_PX).unwrap(),
            ExportChoice::Exact(_)
        ));
        // A 48-degree (half-angle) KB4 lens: mrcal gets opencv8 fitted over the image.
        let narrow = wide(
            "kannala-brandt",
            &[900.0, 901.0, 640.0, 480.0, 0.01, -0.002, 0.001, 0.0],
        );
        let ExportChoice::Fitted {
            camera,
            rms_px,
            max_px,
            ..
        } = ExportCameras::new(&narrow)
            .choose(ExportFormat::Mrcal, ACCEPT_MAX_PX)
            .unwrap()
        else {
            panic!("no mrcal camera for a 48-degree lens");
        };
        assert_eq!(camera.model.name(), "opencv8");
        let (rms, max) = recompute(&narrow, &camera);
        assert!((rms - rms_px).abs() < 1e-12 && (max - max_px).abs() < 1e-12);
        assert!(max_px <= ACCEPT_MAX_PX, "{max_px}");
    }
}
