//! The report's tables: summary, warnings, model choice, parameters with sigmas (and the
//! photogrammetric view), sigma0 test, strong correlations, per-image statistics, outliers and
//! check points.

use std::fmt::Write as _;

use collinear_camera::{photogrammetric, Camera, LensModel};
use collinear_io::{CalibrationResult, CameraRecord, Warning};

use crate::distortion::PinholeCore;
use crate::html::{absent, escape, sig, table, value_with_sigma};
use crate::plots::strong_pairs;

/// Unit and meaning of a lens-model parameter, by its collinear-camera name.
pub fn parameter_unit(name: &str) -> (&'static str, &'static str) {
    match name {
        "fx" | "fy" => ("px", "focal length"),
        "c" => ("px", "principal distance"),
        "cx" | "cy" => ("px", "principal point"),
        "skew" => ("px", "skew"),
        "tau_x" | "tau_y" => ("rad", "sensor tilt"),
        "p1" | "p2" | "P1" | "P2" => ("1", "decentering (normalised coordinates)"),
        "s1" | "s2" | "s3" | "s4" => ("1", "thin prism (normalised coordinates)"),
        "B1" | "B2" => ("1", "affinity / shear"),
        "k4" | "k5" | "k6" => ("1", "rational radial (denominator)"),
        _ if name.starts_with('k') || name.starts_with('K') => {
            ("1", "radial (normalised coordinates)")
        }
        _ => ("", ""),
    }
}

fn number(value: &serde_json::Value) -> f64 {
    value.as_f64().unwrap_or(f64::NAN)
}

/// The headline numbers.
pub fn summary(result: &CalibrationResult) -> String {
    let used = result
        .images
        .iter()
        .filter(|i| i.cam_from_world.is_some())
        .count();
    let points: usize = result.images.iter().map(|i| i.num_points).sum();
    let mut rows = vec![
        vec!["lens model".to_string(), result.camera.model.clone()],
        vec![
            "image size".to_string(),
            format!(
                "{} x {} px",
                result.camera.image_size.width, result.camera.image_size.height
            ),
        ],
        vec![
            "images used".to_string(),
            format!("{used} of {}", result.images.len()),
        ],
        vec!["observations".to_string(), format!("{points}")],
        vec![
            "RMS reprojection error".to_string(),
            format!("{} px", sig(result.rms_px, 4)),
        ],
        vec!["sigma0 (a posteriori)".to_string(), sig(result.sigma0, 4)],
        vec!["redundancy".to_string(), format!("{}", result.redundancy)],
        vec![
            "outliers removed".to_string(),
            format!("{}", result.rejected.len()),
        ],
    ];
    if !result.mode.is_empty() {
        rows.insert(0, vec!["mode".to_string(), result.mode.clone()]);
    }
    if !result.target.is_empty() {
        rows.insert(0, vec!["target".to_string(), result.target.clone()]);
    }
    if !result.units.is_empty() {
        rows.push(vec!["object-space units".to_string(), result.units.clone()]);
    }
    table(&["", ""], &rows, &[])
}

/// The warnings, in plain words with the remedy.
pub fn warnings(result: &CalibrationResult) -> String {
    warning_list(&result.warnings)
}

/// A list of warnings with their remedies; a sentence saying there are none when empty.
pub fn warning_list(warnings: &[Warning]) -> String {
    if warnings.is_empty() {
        return "<p class=\"ok\">No warnings: the calibration found nothing to warn about.</p>"
            .to_string();
    }
    let mut out = String::from("<ul class=\"warnings\">");
    for w in warnings {
        let _ = write!(
            out,
            "<li data-code=\"{}\"><strong>{}</strong> <span class=\"remedy\">What to do: {}</span></li>",
            escape(&w.code),
            escape(&w.message),
            escape(&w.remedy)
        );
    }
    out.push_str("</ul>");
    out
}

/// Model chosen and why, and the table of models tried.
pub fn model_choice(result: &CalibrationResult) -> String {
    let mut out = String::new();
    if result.model_choice.is_empty() {
        let _ = write!(
            out,
            "<p>Model <strong>{}</strong>. {}</p>",
            escape(&result.camera.model),
            if result.models_tried.is_empty() {
                "It was given, not chosen by model selection (the result file has no table of models tried)."
            } else {
                "The result file does not say why it was chosen."
            }
        );
    } else {
        let _ = write!(
            out,
            "<p>Model <strong>{}</strong>: {}</p>",
            escape(&result.camera.model),
            escape(&result.model_choice)
        );
    }
    if result.models_tried.is_empty() {
        return out;
    }
    let rows: Vec<Vec<String>> = result
        .models_tried
        .iter()
        .map(|m| {
            vec![
                if m.chosen {
                    format!("{} (chosen)", m.model)
                } else {
                    m.model.clone()
                },
                m.num_intrinsics.to_string(),
                m.sigma0.map_or("failed".to_string(), |s| sig(s, 4)),
                sig(m.rms_px, 4),
                format!("{:.1}", m.aic),
                format!("{:.1}", m.bic),
                yes_no(m.radial_test_passed),
                yes_no(m.terms_significant),
                m.max_correlation
                    .as_ref()
                    .map_or(String::new(), |(a, b, rho)| format!("{a}-{b} {rho:.3}")),
                m.note.clone(),
            ]
        })
        .collect();
    let chosen: Vec<bool> = result.models_tried.iter().map(|m| m.chosen).collect();
    out.push_str(&table(
        &[
            "model",
            "intrinsics",
            "sigma0",
            "RMS (px)",
            "AIC",
            "BIC",
            "radial test",
            "terms significant",
            "largest correlation",
            "note",
        ],
        &rows,
        &chosen,
    ));
    out.push_str("<p class=\"note\">AIC, BIC: Akaike's and the Bayesian information criterion, smaller is better; the choice ranks by the one named in the model choice (AIC unless --criterion bic). Radial test: no ring of the binned radial residual is off zero by more than its standard errors allow.</p>");
    out
}

fn yes_no(b: bool) -> String {
    if b { "passed" } else { "failed" }.to_string()
}

/// Every parameter with its value, sigma and unit, then the photogrammetric view.
pub fn parameters(
    result: &CalibrationResult,
    camera: Option<&Camera>,
    pixel_pitch_mm: Option<f64>,
) -> String {
    parameter_table(&result.camera, &result.sigmas, camera, pixel_pitch_mm)
}

/// The parameters of one camera record with their sigmas (by parameter name; 0: held fixed),
/// then its photogrammetric view; `camera` is the record rebuilt, `None` when it could not be.
pub fn parameter_table(
    record: &CameraRecord,
    sigmas: &serde_json::Map<String, serde_json::Value>,
    camera: Option<&Camera>,
    pixel_pitch_mm: Option<f64>,
) -> String {
    let names: Vec<String> = match camera {
        Some(c) => c
            .model
            .param_names()
            .iter()
            .map(|s| s.to_string())
            .collect(),
        None => record.parameters.keys().cloned().collect(),
    };
    let mut rows = Vec::new();
    let mut fixed = Vec::new();
    for name in &names {
        let value = record.parameters.get(name).map_or(f64::NAN, number);
        let sigma = sigmas.get(name).map_or(f64::NAN, number);
        let (v, s) = value_with_sigma(value, sigma);
        let (unit, meaning) = parameter_unit(name);
        let t = if sigma > 0.0 {
            format!("{:.1}", (value / sigma).abs())
        } else {
            String::new()
        };
        fixed.push(sigma == 0.0);
        rows.push(vec![
            name.clone(),
            v,
            s,
            unit.to_string(),
            t,
            meaning.to_string(),
        ]);
    }
    let mut out = String::new();
    if camera.is_none() {
        out.push_str(&absent(&format!(
            "The camera in the result file could not be rebuilt (model \"{}\"), so the \
             parameters are listed as stored and the camera-model plots are left out.",
            record.model
        )));
    }
    out.push_str(&table(
        &[
            "parameter",
            "value",
            "sigma",
            "unit",
            "|value / sigma|",
            "meaning",
        ],
        &rows,
        &fixed,
    ));
    out.push_str("<p class=\"note\">Sigma: a posteriori standard deviation (scaled by sigma0); \"fixed\": held at its value. Pixel origin: centre of the top-left pixel, v down.</p>");
    if let Some(cam) = camera {
        out.push_str(&photogrammetric_view(sigmas, cam, pixel_pitch_mm));
    }
    out
}

/// c, x0, y0 as photogrammetry states them: principal distance, and principal point relative
/// to the image centre with y up; in mm when the pixel pitch is known.
fn photogrammetric_view(
    sigmas: &serde_json::Map<String, serde_json::Value>,
    camera: &Camera,
    pixel_pitch_mm: Option<f64>,
) -> String {
    let Some(core) = PinholeCore::of(camera) else {
        return String::new();
    };
    let centre = camera.image_size.center();
    let sigma_of = |name: &str| sigmas.get(name).map_or(f64::NAN, number);
    let focal_sigma = match camera.model {
        LensModel::PinholeSquare | LensModel::Brown { .. } => sigma_of("c"),
        _ => 0.5 * (sigma_of("fx") + sigma_of("fy")),
    };
    let pitch = pixel_pitch_mm.filter(|p| p.is_finite() && *p > 0.0);
    let (scale, unit) = match pitch {
        Some(p) => (p, "mm"),
        None => (1.0, "px"),
    };
    let entries = [
        (
            "c",
            0.5 * (core.fx + core.fy),
            focal_sigma,
            "principal distance",
        ),
        (
            "x0",
            core.cx - centre.x,
            sigma_of("cx"),
            "principal point from the image centre, x right",
        ),
        (
            "y0",
            -(core.cy - centre.y),
            sigma_of("cy"),
            "principal point from the image centre, y UP",
        ),
    ];
    let mut rows: Vec<Vec<String>> = entries
        .iter()
        .map(|(name, v, s, meaning)| {
            let (v, s) = value_with_sigma(v * scale, s * scale);
            vec![
                name.to_string(),
                v,
                s,
                unit.to_string(),
                meaning.to_string(),
            ]
        })
        .collect();
    if let (Some(p), LensModel::Brown { .. }) = (pitch, camera.model) {
        if let Ok(pp) = photogrammetric::to_photogrammetric(camera, p) {
            for (i, k) in pp.k_mm.iter().enumerate() {
                let power = 2 * (i + 1);
                rows.push(vec![
                    format!("k{}", i + 1),
                    format!("{k:.6e}"),
                    String::new(),
                    format!("mm^-{power}"),
                    "radial".to_string(),
                ]);
            }
            for (i, v) in pp.p_mm.iter().enumerate() {
                rows.push(vec![
                    format!("p{}", i + 1),
                    format!("{v:.6e}"),
                    String::new(),
                    "mm^-1".to_string(),
                    "decentering".to_string(),
                ]);
            }
            for (i, v) in pp.b.iter().enumerate() {
                rows.push(vec![
                    format!("b{}", i + 1),
                    format!("{v:.6e}"),
                    String::new(),
                    "1".to_string(),
                    "affinity / shear".to_string(),
                ]);
            }
        }
    }
    let pitch_note = match pitch {
        Some(p) => format!("pixel pitch {p} mm"),
        None => "in pixels: give the pixel pitch with --pixel-pitch-mm (calibrate or report) for millimetres"
            .to_string(),
    };
    format!(
        "<h3>Photogrammetric view</h3>{}<p class=\"note\">The same camera as photogrammetry states it ({}).</p>",
        table(&["", "value", "sigma", "unit", "meaning"], &rows, &[]),
        escape(&pitch_note)
    )
}

/// sigma0 and its chi-square test.
pub fn sigma0_test(result: &CalibrationResult) -> String {
    let head = format!(
        "<p>sigma0 = {} (a posteriori standard deviation of unit weight, redundancy {}).</p>",
        sig(result.sigma0, 4),
        result.redundancy
    );
    let Some(t) = &result.sigma0_test else {
        return head + &absent("No test of sigma0 in this result file (sigma0_test): its a priori value was not stated.");
    };
    let verdict = if t.passed {
        "passed: the residuals are as large as the a priori precision of the observations says"
    } else if result.sigma0 > t.upper {
        "failed: sigma0 is too large; the observations are less precise than assumed, or the model does not fit"
    } else {
        "failed: sigma0 is too small; the a priori standard deviation of the observations is too pessimistic"
    };
    head + &table(
        &[
            "a priori",
            "chi-square",
            "dof",
            "acceptance interval of sigma0",
            "alpha",
            "result",
        ],
        &[vec![
            sig(t.a_priori, 4),
            sig(t.chi_square, 5),
            t.dof.to_string(),
            format!("[{}, {}]", sig(t.lower, 4), sig(t.upper, 4)),
            sig(t.alpha, 3),
            verdict.to_string(),
        ]],
        &[!t.passed],
    )
}

/// The strong correlations as a list (the heat map shows them all).
pub fn strong_correlations(result: &CalibrationResult) -> String {
    let Some(c) = &result.correlations else {
        return String::new();
    };
    let strong = strong_pairs(c);
    if strong.is_empty() {
        return String::new();
    }
    let rows: Vec<Vec<String>> = strong
        .iter()
        .map(|&(i, j, rho)| vec![c.names[i].clone(), c.names[j].clone(), format!("{rho:.4}")])
        .collect();
    format!(
        "<p class=\"warn\">Strong correlations (|rho| &gt; {}):</p>{}",
        crate::plots::STRONG_CORRELATION,
        table(&["parameter", "parameter", "rho"], &rows, &[])
    )
}

/// Per-image statistics, with tilt and roll of the target when the diagnostics have them.
pub fn per_image(result: &CalibrationResult) -> String {
    let diag = result.diagnostics.as_ref().filter(|d| {
        d.tilt_deg.len() == result.images.len() && d.roll_deg.len() == result.images.len()
    });
    let rows: Vec<Vec<String>> = result
        .images
        .iter()
        .enumerate()
        .map(|(k, im)| {
            let mut row = vec![
                im.name.clone(),
                im.num_points.to_string(),
                if im.cam_from_world.is_some() {
                    sig(im.rms_px, 4)
                } else {
                    "left out".to_string()
                },
            ];
            if let Some(d) = diag {
                row.push(format!("{:.1}", d.tilt_deg[k]));
                row.push(format!("{:.1}", d.roll_deg[k]));
            }
            row
        })
        .collect();
    let bad: Vec<bool> = result
        .images
        .iter()
        .map(|i| i.rms_px > 2.0 * result.rms_px)
        .collect();
    let header: &[&str] = if diag.is_some() {
        &["image", "points", "RMS (px)", "tilt (deg)", "roll (deg)"]
    } else {
        &["image", "points", "RMS (px)"]
    };
    table(header, &rows, &bad)
}

/// The observations removed as gross errors.
pub fn outliers(result: &CalibrationResult) -> String {
    if result.rejected.is_empty() {
        return "<p>No observation was removed as a gross error.</p>".to_string();
    }
    let rows: Vec<Vec<String>> = result
        .rejected
        .iter()
        .map(|r| {
            vec![
                r.image.clone(),
                r.id.to_string(),
                format!("({:.2}, {:.2})", r.observed_px[0], r.observed_px[1]),
                format!("({:.3}, {:.3})", r.residual_px[0], r.residual_px[1]),
                sig(r.residual_px[0].hypot(r.residual_px[1]), 3),
                sig(r.test_value, 4),
                sig(r.critical_value, 4),
            ]
        })
        .collect();
    format!(
        "<p>{} observations were removed as gross errors (data snooping), in the order removed:</p>{}",
        result.rejected.len(),
        table(&["image", "point id", "observed (px)", "residual (px)", "|residual| (px)", "test value", "critical value"], &rows, &[])
    )
}

/// Check points and distances, when the capture had them.
pub fn check_points(result: &CalibrationResult) -> String {
    let Some(cp) = &result.check_points else {
        return absent("No check points in this result file (a planar calibration has none; a network with surveyed check points does).");
    };
    let u = &result.units;
    let rows: Vec<Vec<String>> = cp
        .points
        .iter()
        .map(|p| {
            let [x, y, z] = p.residual;
            vec![
                p.id.to_string(),
                sig(x, 3),
                sig(y, 3),
                sig(z, 3),
                sig((x * x + y * y + z * z).sqrt(), 3),
            ]
        })
        .collect();
    let mut out = format!(
        "<p>Adjusted network transformed onto {} control points ({}); RMSE at the check points: X {}, Y {}, Z {}, 3D {} {}.</p>",
        cp.num_control,
        if result.scale_bars.as_ref().is_some_and(|b| b.scale.is_some()) {
            "a rigid motion: the scale bars set the scale"
        } else {
            "a similarity"
        },
        sig(cp.rmse_xyz[0], 3),
        sig(cp.rmse_xyz[1], 3),
        sig(cp.rmse_xyz[2], 3),
        sig(cp.rmse_3d, 3),
        escape(u)
    );
    out.push_str(&table(
        &[
            "point",
            &format!("dX ({u})"),
            &format!("dY ({u})"),
            &format!("dZ ({u})"),
            &format!("|d| ({u})"),
        ],
        &rows,
        &[],
    ));
    if !cp.distances.is_empty() {
        let rows: Vec<Vec<String>> = cp
            .distances
            .iter()
            .map(|d| {
                vec![
                    format!("{} - {}", d.from, d.to),
                    sig(d.surveyed, 6),
                    sig(d.estimated, 6),
                    sig(d.estimated - d.surveyed, 3),
                ]
            })
            .collect();
        out.push_str(&table(
            &["points", "surveyed", "estimated", "difference"],
            &rows,
            &[],
        ));
    }
    out
}

/// The scale bars, when the target had any: the scale they set, or their check of the
/// control's, with each bar's residual.
pub fn scale_bars(result: &CalibrationResult) -> String {
    let Some(report) = &result.scale_bars else {
        return String::new();
    };
    let u = &result.units;
    let mut out = match &report.scale {
        Some(s) => format!(
            "<p>The {} scale bars set the free network's scale: factor {} &plusmn; {} (relative {}).</p>",
            report.bars.len(),
            sig(s.factor, 9),
            sig(s.sigma, 3),
            sig(s.relative_sigma, 3)
        ),
        None => format!(
            "<p>The {} scale bars check the scale the control gave the network.</p>",
            report.bars.len()
        ),
    };
    if let (Some(chi2), Some(q)) = (report.chi_square, report.critical_value) {
        out.push_str(&format!(
            "<p>Test of the bars: chi-square {} on {} degrees of freedom, 95% critical value {}: {}.</p>",
            sig(chi2, 3),
            report.dof,
            sig(q, 3),
            if chi2 <= q { "passed" } else { "<b>failed</b>" }
        ));
    }
    let rows: Vec<Vec<String>> = report
        .bars
        .iter()
        .map(|b| {
            vec![
                format!("{} - {}", b.from, b.to),
                sig(b.calibrated, 8),
                sig(b.adjusted, 8),
                sig(b.calibrated - b.adjusted, 3),
                sig(b.residual_sigma, 3),
                sig(b.normalised_residual, 3),
            ]
        })
        .collect();
    out.push_str(&table(
        &[
            "bar",
            &format!("calibrated ({u})"),
            &format!("adjusted ({u})"),
            &format!("residual ({u})"),
            &format!("sigma ({u})"),
            "w",
        ],
        &rows,
        &[],
    ));
    out
}

/// The two cross-validation cameras side by side.
pub fn cross_validation_cameras(result: &CalibrationResult) -> String {
    let Some(cv) = &result.cross_validation else {
        return String::new();
    };
    let [a, b] = &cv.cameras;
    let rows: Vec<Vec<String>> = a
        .parameters
        .iter()
        .map(|(name, va)| {
            let va = number(va);
            let vb = b.parameters.get(name).map_or(f64::NAN, number);
            vec![name.clone(), sig(va, 6), sig(vb, 6), sig(vb - va, 3)]
        })
        .collect();
    table(&["parameter", "half A", "half B", "B - A"], &rows, &[])
}
