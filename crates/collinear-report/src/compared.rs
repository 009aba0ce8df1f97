//! A calibration compared with a reference (the report's "compared with" section) and the
//! page of a series of calibrations (`collinear history`): tables and inline-SVG plots of the
//! statistics of [`collinear_calib::compare_calibrations`] and
//! [`collinear_calib::analyse_history`], which are computed there, not here.

use std::path::Path;

use collinear_calib::{CalibrationComparison, History, ParameterHistory, Trend};

use crate::html::{escape, figure, sig, table};
use crate::svg::{ColourMap, ColourScale, Margins, Plot};
use crate::ReportError;

/// A comparison with the calibration it was made against.
#[derive(Clone, Debug)]
pub struct ComparedWith {
    /// The reference calibration's file, as given.
    pub reference: String,
    /// The image size (width, height), for the map.
    pub image_size: (u32, u32),
    /// A = the reference, B = this calibration.
    pub comparison: CalibrationComparison,
}

fn p_text(p: f64) -> String {
    if p < 1e-4 {
        format!("{p:.1e}")
    } else {
        sig(p, 3)
    }
}

/// The "compared with" section: verdict, the tests, the parameter table and the map.
pub fn compared_with_section(c: &ComparedWith) -> String {
    let cmp = &c.comparison;
    let verdict = if cmp.different {
        format!(
            "<p class=\"warn\">Differs from {} (p = {} &lt; alpha {}).</p>",
            escape(&c.reference),
            p_text(cmp.p_value),
            sig(cmp.alpha, 2)
        )
    } else {
        format!(
            "<p class=\"ok\">Consistent with {} (p = {}, alpha {}).</p>",
            escape(&c.reference),
            p_text(cmp.p_value),
            sig(cmp.alpha, 2)
        )
    };
    let mut rows = Vec::new();
    if let Some(p) = &cmp.parameters {
        let h = &p.hotelling;
        rows.push(vec![
            "Hotelling T^2 (parameters)".into(),
            format!(
                "T^2 {} (F {} on {}, {})",
                sig(h.t2, 4),
                sig(h.f, 4),
                h.dof1,
                h.dof2.map_or("chi-square".into(), |d| sig(d, 4))
            ),
            p_text(h.p_value),
        ]);
        if let Some(r) = &p.correlation {
            rows.push(vec![
                "Jennrich (correlation matrices; network geometry, not in the verdict)".into(),
                format!(
                    "chi2 {} on {} (n {} and {})",
                    sig(r.chi_square, 4),
                    r.dof,
                    r.n_a,
                    r.n_b
                ),
                p_text(r.p_value),
            ]);
        }
    }
    let pt = &cmp.projection;
    rows.push(vec![
        format!(
            "Projection difference ({}x{} grid{})",
            pt.grid.0,
            pt.grid.1,
            if pt.fit_rotation {
                ", rotation fitted"
            } else {
                ""
            }
        ),
        format!(
            "rms {} px against {} px predicted; chi2 {} on {}; unexplained {} px",
            sig(pt.rms_px, 3),
            sig(pt.predicted_rms_px, 3),
            sig(pt.chi_square, 4),
            pt.dof,
            sig(pt.unexplained_rms_px, 2)
        ),
        p_text(pt.p_value),
    ]);
    let mut out = verdict + &table(&["test", "statistic", "p-value"], &rows, &[]);
    if let Some(p) = &cmp.parameters {
        let rows: Vec<Vec<String>> = p
            .parameters
            .iter()
            .map(|d| {
                vec![
                    d.name.clone(),
                    sig(d.a, 7),
                    sig(d.b, 7),
                    sig(d.difference, 3),
                    sig(d.sigma, 3),
                    format!("{:+.2}", d.z),
                ]
            })
            .collect();
        let hi: Vec<bool> = p.parameters.iter().map(|d| d.z.abs() > 3.0).collect();
        out += &table(
            &["parameter", "reference", "this", "difference", "sigma", "z"],
            &rows,
            &hi,
        );
    }
    out += &mahalanobis_map(c);
    for note in &cmp.notes {
        out += &format!("<p class=\"note\">{}</p>", escape(note));
    }
    out
}

/// sqrt of each grid point's Mahalanobis distance (sigmas) over the image.
fn mahalanobis_map(c: &ComparedWith) -> String {
    let pt = &c.comparison.projection;
    let (cols, rows) = pt.grid;
    let (w, h) = (f64::from(c.image_size.0), f64::from(c.image_size.1));
    let mut values = vec![None; cols * rows];
    for (p, m) in pt.pixels.iter().zip(&pt.mahalanobis) {
        let i = ((p[0] + 0.5) / w * cols as f64 - 0.5).round();
        let j = ((p[1] + 0.5) / h * rows as f64 - 0.5).round();
        if i >= 0.0 && j >= 0.0 && (i as usize) < cols && (j as usize) < rows {
            values[j as usize * cols + i as usize] = Some(m.sqrt());
        }
    }
    let scale = ColourScale::over(ColourMap::Viridis, values.iter().flatten().copied());
    let margins = Margins {
        right: 90.0,
        ..Margins::default()
    };
    let mut plot = Plot::sensor(640.0, margins, w, h);
    plot.heatmap(
        cols,
        rows,
        &values,
        ((-0.5, w - 0.5), (-0.5, h - 0.5)),
        &scale,
    );
    plot.axes("u (px)", "v (px)");
    plot.colour_bar(&scale, "sigmas");
    figure(
        "comparison-mahalanobis",
        &plot.finish(),
        "Projection difference at each grid point in units of its predicted standard deviation \
         (sqrt of the Mahalanobis distance of the 2-vector, from both calibrations' \
         covariances). Under the same camera most points lie below 2.5 (chi-square(2) 95%: \
         sqrt(5.99)).",
    )
}

/// One parameter's control chart: values with 1 sigma bars, the reference, the alarm limits
/// and the fitted step or drift.
fn control_chart(h: &History, p: &ParameterHistory) -> String {
    let t = p.values.len();
    let limit = |k: usize| h.z_critical * (p.sigmas[k].powi(2) + p.reference_sigma.powi(2)).sqrt();
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for k in 0..t {
        lo = lo
            .min(p.values[k] - p.sigmas[k])
            .min(p.reference - limit(k));
        hi = hi
            .max(p.values[k] + p.sigmas[k])
            .max(p.reference + limit(k));
    }
    // A tenth of the span (or of the value, for a constant series) of room above and below.
    let pad = 0.1 * (hi - lo).max(1e-12 * p.reference.abs().max(1.0));
    let (lo, hi) = (lo - pad, hi + pad);
    let mut plot = Plot::new(
        640.0,
        240.0,
        Margins::default(),
        (-0.5, t as f64 - 0.5),
        (lo, hi),
    );
    let xs: Vec<f64> = (0..t).map(|k| k as f64).collect();
    let upper: Vec<(f64, f64)> = xs
        .iter()
        .map(|&x| (x, p.reference + limit(x as usize)))
        .collect();
    let lower: Vec<(f64, f64)> = xs
        .iter()
        .map(|&x| (x, p.reference - limit(x as usize)))
        .collect();
    plot.line(&upper, "#d55e00", 1.0, true);
    plot.line(&lower, "#d55e00", 1.0, true);
    plot.line(
        &[(-0.5, p.reference), (t as f64 - 0.5, p.reference)],
        "#555",
        1.0,
        false,
    );
    for k in 0..t {
        let x = k as f64;
        plot.line(
            &[
                (x, p.values[k] - p.sigmas[k]),
                (x, p.values[k] + p.sigmas[k]),
            ],
            "#0072b2",
            1.5,
            false,
        );
        let alarm = p.z[k].is_some_and(|z| z.abs() > h.z_critical);
        plot.circle(
            x,
            p.values[k],
            3.5,
            if alarm { "#d55e00" } else { "#0072b2" },
            "none",
        );
    }
    match p.verdict {
        Trend::Step => {
            if let Some(s) = &p.step {
                let edge = s.index as f64 - 0.5;
                plot.line(&[(-0.5, s.before), (edge, s.before)], "#009e73", 2.0, false);
                plot.line(
                    &[(edge, s.after), (t as f64 - 0.5, s.after)],
                    "#009e73",
                    2.0,
                    false,
                );
            }
        }
        Trend::Drift => {
            if let Some(d) = &p.drift {
                let w: Vec<f64> = p.sigmas.iter().map(|s| 1.0 / (s * s)).collect();
                let sw: f64 = w.iter().sum();
                let tm = xs.iter().zip(&w).map(|(x, w)| x * w).sum::<f64>() / sw;
                let xm = p.values.iter().zip(&w).map(|(x, w)| x * w).sum::<f64>() / sw;
                let at = |x: f64| xm + d.slope * (x - tm);
                plot.line(
                    &[(0.0, at(0.0)), ((t - 1) as f64, at((t - 1) as f64))],
                    "#009e73",
                    2.0,
                    false,
                );
            }
        }
        Trend::Stable => {}
    }
    plot.axes("calibration (in order)", &p.name);
    let caption = format!(
        "{}: each calibration with its 1-sigma bar (orange: beyond the alarm limit), the \
         reference (grey, weighted mean of the first {}), the alarm limits at |z| = {} \
         (dashed){}. Verdict: {}.",
        p.name,
        h.baseline,
        sig(h.z_critical, 3),
        match p.verdict {
            Trend::Step => " and the fitted step (green)",
            Trend::Drift => " and the fitted drift (green)",
            Trend::Stable => "",
        },
        verdict_word(p.verdict)
    );
    figure(&format!("history-{}", p.name), &plot.finish(), &caption)
}

fn verdict_word(t: Trend) -> &'static str {
    match t {
        Trend::Stable => "stable",
        Trend::Step => "step",
        Trend::Drift => "drift",
    }
}

/// The history page: the summary table and a control chart per parameter.
pub fn render_history_page(h: &History, title: &str) -> String {
    let rows: Vec<Vec<String>> = h
        .parameters
        .iter()
        .map(|p| {
            vec![
                p.name.clone(),
                format!("{} ± {}", sig(p.reference, 7), sig(p.reference_sigma, 2)),
                sig(p.dispersion, 3),
                p.step.as_ref().map_or("-".into(), |s| {
                    format!("at {} ({})", h.labels[s.index], p_text(s.p_value))
                }),
                p.drift.as_ref().map_or("-".into(), |d| {
                    format!(
                        "{} ± {} ({})",
                        sig(d.slope, 3),
                        sig(d.slope_sigma, 2),
                        p_text(d.p_value)
                    )
                }),
                p.first_alarm.map_or("-".into(), |k| h.labels[k].clone()),
                verdict_word(p.verdict).into(),
            ]
        })
        .collect();
    let hi: Vec<bool> = h
        .parameters
        .iter()
        .map(|p| p.verdict != Trend::Stable)
        .collect();
    let mut body = format!(
        "<p>{} calibrations of model {}, in this order: {}.</p><p class=\"{}\">{}</p>",
        h.labels.len(),
        escape(&h.model),
        escape(&h.labels.join(", ")),
        if h.camera_changed { "warn" } else { "ok" },
        if h.camera_changed {
            "The camera changed: some parameter is not stable at alpha / (number of parameters)."
        } else {
            "No parameter changed at alpha / (number of parameters)."
        }
    );
    body += &table(
        &[
            "parameter",
            "reference",
            "dispersion",
            "step (p)",
            "drift per calibration (p)",
            "first alarm",
            "verdict",
        ],
        &rows,
        &hi,
    );
    body += &format!(
        "<p class=\"note\">Alpha {} per parameter: step (likelihood ratio, Bonferroni over the \
         splits) and drift (weighted slope) each at alpha / 2; the sequential alarm at |z| &gt; {} \
         (Bonferroni over the series). Dispersion is chi-square per dof of the constant model: far \
         above 1 means the calibrations scatter more than their sigmas say.</p>",
        sig(h.alpha, 2),
        sig(h.z_critical, 3)
    );
    if !h.not_analysed.is_empty() {
        body += &format!(
            "<p class=\"note\">Held in some calibration, not analysed: {}.</p>",
            escape(&h.not_analysed.join(", "))
        );
    }
    for p in &h.parameters {
        body += &control_chart(h, p);
    }
    crate::page(
        title,
        &[("history", "Parameters over time", body)],
        "Made by collinear history.",
    )
}

/// Writes the history page whole or not at all.
pub fn write_history_page(path: &Path, h: &History, title: &str) -> Result<(), ReportError> {
    collinear_io::write_atomic(path, render_history_page(h, title).as_bytes())
        .map_err(|e| ReportError::Invalid(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_calib::{analyse_history, HistoryOptions, ParameterEstimate};
    use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
    use nalgebra::DMatrix;

    fn estimate(fx: f64, name_marker: &str) -> (String, ParameterEstimate) {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: false,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        let camera = Camera::new(
            model,
            vec![fx, 600.0, 320.0, 240.0, -0.1, 0.01, 0.0, 0.0],
            ImageSize {
                width: 640,
                height: 480,
            },
        )
        .unwrap();
        let sigmas: [f64; 8] = [0.5, 0.5, 0.4, 0.4, 1e-3, 2e-3, 1e-4, 1e-4];
        let covariance =
            DMatrix::from_fn(8, 8, |i, j| if i == j { sigmas[i].powi(2) } else { 0.0 });
        (
            format!("<{name_marker}>.json"),
            ParameterEstimate {
                camera,
                free: (0..8).collect(),
                covariance,
                redundancy: Some(500),
                num_images: Some(10),
            },
        )
    }

    /// Every SVG of the page parses as XML, names from files are escaped, and a stepped fx
    /// gets its chart with the step drawn.
    #[test]
    fn history_page_is_well_formed_and_escaped() {
        let (labels, series): (Vec<String>, Vec<ParameterEstimate>) = (0..8)
            .map(|k| estimate(if k >= 4 { 605.0 } else { 600.0 }, &format!("c{k}")))
            .unzip();
        let h = analyse_history(&labels, &series, &HistoryOptions::default()).unwrap();
        let page = render_history_page(&h, "t");
        assert!(page.contains("&lt;c0&gt;.json") && !page.contains("<c0>"));
        let mut count = 0;
        for part in page.split("<svg").skip(1) {
            let svg = format!("<svg{}</svg>", part.split("</svg>").next().unwrap());
            roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{e}"));
            count += 1;
        }
        assert_eq!(count, 8, "one chart per parameter");
        assert!(page.contains("data-plot=\"history-fx\""));
    }

    /// The compared-with section shows the verdict, the tests and a well-formed map.
    #[test]
    fn compared_with_section_is_well_formed() {
        let (_, a) = estimate(600.0, "a");
        let (_, b) = estimate(606.0, "b");
        let comparison =
            collinear_calib::compare_calibrations(&a, &b, &Default::default()).unwrap();
        let html = compared_with_section(&ComparedWith {
            reference: "ref<1>.json".into(),
            image_size: (640, 480),
            comparison,
        });
        assert!(html.contains("Differs from ref&lt;1&gt;.json") && html.contains("Hotelling"));
        let part = html.split("<svg").nth(1).unwrap();
        let svg = format!("<svg{}</svg>", part.split("</svg>").next().unwrap());
        roxmltree::Document::parse(&svg).unwrap();
    }
}
