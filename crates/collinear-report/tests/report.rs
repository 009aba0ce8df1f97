//! The report made from a realistic calibration result: every plot present when its data is,
//! every absent section said in words, user strings escaped, the SVG well-formed, and the page
//! a function of the result file alone.

mod common;

use collinear_io::{from_json_str, to_json_string, CalibrationResult, ImageGrid};
use collinear_report::{render_report, write_report, ReportOptions, DEFAULT_OVERLAYS, PLOT_NAMES};

const HOSTILE: &str = "x\"><img src=x onerror=boom()>&amp;.png";

fn count(html: &str, name: &str) -> usize {
    html.matches(&format!("<figure data-plot=\"{name}\">"))
        .count()
}

/// Every inline SVG of the page, parsed back as XML.
fn check_svgs(html: &str) -> usize {
    let mut n = 0;
    let mut rest = html;
    while let Some(start) = rest.find("<svg") {
        let end = rest[start..].find("</svg>").expect("unclosed svg") + start + "</svg>".len();
        let svg = &rest[start..end];
        roxmltree::Document::parse(svg)
            .unwrap_or_else(|e| panic!("svg {n} is not well-formed: {e}"));
        n += 1;
        rest = &rest[end..];
    }
    n
}

#[test]
fn a_full_result_gets_every_plot_and_escapes_user_strings() {
    let sim = common::simulate(HOSTILE);
    let result = common::full_result(&sim);
    assert!(
        !result.rejected.is_empty(),
        "the simulated gross errors should be found"
    );
    let html = render_report(&result, &ReportOptions::default()).unwrap();
    for name in PLOT_NAMES {
        let expected = if name == "overlay" {
            DEFAULT_OVERLAYS
        } else {
            1
        };
        assert_eq!(count(&html, name), expected, "plot {name}");
    }
    let figures = html.matches("<figure data-plot=").count();
    assert_eq!(figures, PLOT_NAMES.len() - 1 + DEFAULT_OVERLAYS);
    assert_eq!(html.matches("<figcaption>").count(), figures);
    assert_eq!(check_svgs(&html), figures);
    // A planar capture has no check points; nothing else is absent.
    let absent: Vec<&str> = html
        .match_indices("<p class=\"absent\">")
        .map(|(i, _)| &html[i..i + 60])
        .collect();
    assert_eq!(absent.len(), 1, "{absent:?}");
    assert!(html.contains("No check points in this result file"));
    // The hostile image name is shown, escaped, and never as markup.
    assert!(!html.contains("<img src=x"));
    assert!(html.contains("x&quot;&gt;&lt;img src=x onerror=boom()&gt;&amp;amp;.png"));
    // The numbers: every parameter, the warning with its remedy, the chosen model, outliers.
    for name in ["c", "cx", "cy", "K1", "K2", "K3", "P1", "P2"] {
        assert!(
            html.contains(&format!("<tr><td>{name}</td>"))
                || html.contains(&format!("<tr class=\"hi\"><td>{name}</td>")),
            "{name}"
        );
    }
    assert!(html.contains("What to do: Add images with the target near the corners &amp; edges."));
    assert!(html.contains("(chosen)"));
    assert!(html.contains(&format!(
        "{} observations were removed",
        result.rejected.len()
    )));
    // Warnings come first.
    assert!(html.find("id=\"warnings\"").unwrap() < html.find("id=\"summary\"").unwrap());
    assert!(!html.contains("NaN"));
}

#[test]
fn the_report_is_a_function_of_the_result_file_alone() {
    let sim = common::simulate("left01.png");
    let result = common::full_result(&sim);
    let text = to_json_string(&result);
    let back: CalibrationResult =
        from_json_str(&text, std::path::Path::new("result.json")).unwrap();
    let opts = ReportOptions::default();
    assert_eq!(
        render_report(&result, &opts).unwrap(),
        render_report(&back, &opts).unwrap()
    );
}

#[test]
fn a_bare_result_says_what_is_missing_and_draws_what_it_can() {
    let sim = common::simulate("left01.png");
    let result = common::bare_result(&sim);
    let html = render_report(&result, &ReportOptions::default()).unwrap();
    for name in ["distortion-profile", "distortion-field", "per-image-rms"] {
        assert_eq!(count(&html, name), 1, "{name}");
    }
    for name in [
        "residual-vectors",
        "radial-residuals",
        "coverage",
        "projection-uncertainty",
        "correlations",
        "overlay",
        "cross-validation",
    ] {
        assert_eq!(count(&html, name), 0, "{name}");
    }
    for phrase in [
        "no per-point residuals",
        "no projection_uncertainty section",
        "no correlations section",
        "no cross_validation section",
        "No test of sigma0",
        "No warnings",
    ] {
        assert!(html.contains(phrase), "{phrase}");
    }
    check_svgs(&html);
}

#[test]
fn residuals_alone_give_coverage_and_radial_plots_computed_by_the_report() {
    let sim = common::simulate("left01.png");
    let mut result = common::full_result(&sim);
    result.models_tried.clear();
    result.diagnostics = None;
    let html = render_report(&result, &ReportOptions::default()).unwrap();
    assert_eq!(count(&html, "coverage"), 1);
    assert_eq!(count(&html, "radial-residuals"), 1);
    assert!(html.contains("counted by the report from the observed positions"));
    assert!(html.contains("for the final model only"));
}

#[test]
fn malformed_sections_are_reported_not_panicked_on() {
    let sim = common::simulate("left01.png");
    let mut result = common::full_result(&sim);
    if let Some(c) = result.correlations.as_mut() {
        c.values.pop();
    }
    if let Some(p) = result.projection_uncertainty.as_mut() {
        p.grid = ImageGrid {
            cols: 3,
            rows: 3,
            values: vec![Some(1.0)],
        };
    }
    result.camera.model = "no-such-model".into();
    let html = render_report(&result, &ReportOptions::default()).unwrap();
    assert!(html.contains("Correlation matrix: malformed"));
    assert!(html.contains("grid in the result file is malformed (3 x 3 cells but 1 values)"));
    assert!(html.contains("could not be rebuilt (model &quot;no-such-model&quot;)"));
    assert_eq!(count(&html, "distortion-profile"), 0);
    check_svgs(&html);
    let bad = ReportOptions {
        pixel_pitch_mm: Some(-1.0),
        ..ReportOptions::default()
    };
    assert!(render_report(&result, &bad).is_err());
}

#[test]
fn overlays_embed_the_image_files_given_and_the_mm_view_uses_the_pitch() {
    let sim = common::simulate("left01.png");
    let result = common::full_result(&sim);
    let dir = std::env::temp_dir().join(format!("collinear-report-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // One image file (a grey ramp of the calibrated size), one of the wrong size.
    let size = result.camera.image_size;
    let good = dir.join(&result.images[1].name);
    image::GrayImage::from_fn(size.width, size.height, |x, _| {
        image::Luma([(x % 256) as u8])
    })
    .save(&good)
    .unwrap();
    let wrong = dir.join(&result.images[2].name);
    image::GrayImage::new(64, 48).save(&wrong).unwrap();
    let opts = ReportOptions {
        overlay_images: vec![good, wrong],
        max_overlays: Some(result.images.len()),
        pixel_pitch_mm: Some(0.0048),
        ..ReportOptions::default()
    };
    let html = render_report(&result, &opts).unwrap();
    assert_eq!(count(&html, "overlay"), result.images.len());
    assert_eq!(html.matches("href=\"data:image/png;base64,").count(), 1);
    assert!(html.contains("is 64 x 48 px but the calibration is of 1280 x 960 px images"));
    // Photogrammetric view in mm: c = 0.0048 * c_px.
    let c_px = result.camera.parameters["c"].as_f64().unwrap();
    assert!(html.contains("pixel pitch 0.0048 mm"));
    assert!(
        html.contains(&format!("<td>{:.4}</td>", 0.0048 * c_px))
            || html.contains(&format!("<td>{:.5}</td>", 0.0048 * c_px))
            || html.contains(&format!("<td>{:.3}</td>", 0.0048 * c_px))
    );
    // write_report: whole file or an error naming the place.
    let out = dir.join("report.html");
    write_report(&out, &result, &opts).unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), html);
    assert!(write_report(&dir.join("missing/dir/report.html"), &result, &opts).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_lens_model_family_gets_its_distortion_plots() {
    use collinear_camera::{Camera, LensModel};
    use collinear_io::CameraRecord;
    let sim = common::simulate("left01.png");
    let mut result = common::bare_result(&sim);
    let size = result.camera.image_size;
    for name in [
        "pinhole",
        "pinhole-skew",
        "opencv8",
        "opencv14",
        "brown-k3-p-b",
        "kannala-brandt",
    ] {
        let model = LensModel::from_name(name).unwrap();
        let mut params = vec![0.0; model.num_params()];
        for i in model.focal_indices() {
            params[i] = 600.0;
        }
        let pp = model.principal_point_indices();
        params[pp[0]] = 641.0;
        params[pp[1]] = 478.0;
        if let Some(&k1) = model.distortion_indices().first() {
            // A mild first distortion term (k1 / K1 / skew), valid for every family.
            params[k1] = if name == "kannala-brandt" {
                0.02
            } else {
                -0.05
            };
        }
        result.camera = CameraRecord::from(&Camera::new(model, params, size).unwrap());
        let html = render_report(&result, &ReportOptions::default()).unwrap();
        assert_eq!(count(&html, "distortion-profile"), 1, "{name}");
        assert_eq!(count(&html, "distortion-field"), 1, "{name}");
        check_svgs(&html);
        assert!(!html.contains("NaN"), "{name}");
    }
}
