//! The rig report made from a rig result built from known truth: every plot present with its
//! caption, the SVG well-formed, the top view drawing the camera centres where the poses put
//! them, user strings escaped, and malformed or missing parts said in words, not panicked on.

mod common;

use collinear_io::{from_json_str, to_json_string, RigResult};
use collinear_report::{render_rig_report, write_rig_report, ReportOptions, RIG_PLOT_NAMES};

use common::rig::{rig, truth};

const HOSTILE: &str = "r\"><img src=x onerror=boom()>&amp;";

fn count(html: &str, name: &str) -> usize {
    html.matches(&format!("<figure data-plot=\"{name}\">"))
        .count()
}

/// Every inline SVG of the page, parsed back as XML.
fn svgs(html: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = html;
    while let Some(start) = rest.find("<svg") {
        let end = rest[start..].find("</svg>").expect("unclosed svg") + start + "</svg>".len();
        let svg = &rest[start..end];
        roxmltree::Document::parse(svg)
            .unwrap_or_else(|e| panic!("svg {} is not well-formed: {e}", out.len()));
        out.push(svg);
        rest = &rest[end..];
    }
    out
}

/// The SVG of the figure `name` (the first one).
fn plot_svg<'a>(html: &'a str, name: &str) -> &'a str {
    let at = html
        .find(&format!("<figure data-plot=\"{name}\">"))
        .unwrap_or_else(|| panic!("no {name}"));
    let start = at + html[at..].find("<svg").unwrap();
    let end = start + html[start..].find("</svg>").unwrap() + "</svg>".len();
    &html[start..end]
}

#[test]
fn two_and_three_camera_rigs_get_every_plot_with_its_caption() {
    for n in [2, 3] {
        let result = rig(n, HOSTILE);
        let html = render_rig_report(&result, &ReportOptions::default()).unwrap();
        for name in RIG_PLOT_NAMES {
            let expected = if name.starts_with("rig-") { 1 } else { n };
            assert_eq!(count(&html, name), expected, "{n} cameras: plot {name}");
        }
        let figures = html.matches("<figure data-plot=").count();
        assert_eq!(figures, 2 + 2 * n);
        assert_eq!(html.matches("<figcaption>").count(), figures);
        assert_eq!(svgs(&html).len(), figures);
        // The fixture is complete: nothing is said to be absent.
        assert_eq!(html.matches("<p class=\"absent\">").count(), 0, "{n}");
        // The hostile camera name is shown escaped, never as markup.
        assert!(!html.contains("<img src=x"));
        assert!(html.contains("r&quot;&gt;&lt;img src=x onerror=boom()&gt;&amp;amp;"));
        // The pair table: baseline |C_1| = 120 mm to the sigma's decimal, rotation angle 3 deg.
        assert!(html.contains("<td>120.000 ± 0.050</td>"), "{n}");
        assert!(html.contains("<td>3.000 ± 0.010</td>"), "{n}");
        assert!(
            html.contains("3.000° about (0.0000, 1.0000, 0.0000)"),
            "{n}"
        );
        if n == 3 {
            let (c, _) = truth(2);
            let baseline = format!("<td>{:.3} ± 0.050</td>", c.norm());
            assert!(html.contains(&baseline), "{baseline}");
        }
        // Every camera has its section with its parameters and its pose.
        for k in 0..n {
            assert!(html.contains(&format!("<section id=\"camera-{k}\">")));
        }
        assert!(html.contains("smallest BIC of the models tried"));
        assert!(html.contains("It was given, not chosen by model selection."));
        // The left-out image and the image far above the rest are both called out.
        assert!(html.contains("data-code=\"rig-images-left-out\""));
        assert!(html.contains("1 observations were removed"));
        assert!(!html.contains("NaN"));
    }
}

#[test]
fn the_top_view_draws_the_cameras_where_their_poses_put_them() {
    let result = rig(3, "right");
    let html = render_rig_report(&result, &ReportOptions::default()).unwrap();
    let svg = plot_svg(&html, "rig-top-view");
    let doc = roxmltree::Document::parse(svg).unwrap();
    let marker = |k: usize| {
        let node = doc
            .descendants()
            .find(|n| n.attribute("data-camera") == Some(&k.to_string()))
            .unwrap_or_else(|| panic!("no marker of camera {k}"));
        let get = |a: &str| node.attribute(a).unwrap().parse::<f64>().unwrap();
        (get("cx"), get("cy"))
    };
    let m0 = marker(0);
    let offset = |k: usize| {
        let m = marker(k);
        (m.0 - m0.0, m.1 - m0.1)
    };
    // Seen from above: x right, z up the page (screen y down), one scale for both.
    let (c1, _) = truth(1);
    let (d1x, d1y) = offset(1);
    let px_per_mm = d1x / c1.x;
    assert!(px_per_mm > 0.0 && d1y.abs() < 0.01, "{d1x} {d1y}");
    let (c2, _) = truth(2);
    let (d2x, d2y) = offset(2);
    // Markers are written to 0.01 px, so each offset is good to 0.01 px, and the scale from a
    // ~50 px offset to 2e-4; 0.03 px covers both.
    assert!(
        (d2x - px_per_mm * c2.x).abs() < 0.03,
        "{d2x} vs {}",
        px_per_mm * c2.x
    );
    assert!(
        (d2y + px_per_mm * c2.z).abs() < 0.03,
        "{d2y} vs {}",
        -px_per_mm * c2.z
    );
    // Optical axes: the shaft of each camera's arrow (in its colour) runs along R^T z in
    // x-z. Shaft ends are rounded to 0.1 px over a shaft of > 40 px: directions to 0.005.
    for (k, colour) in [(0, "#0072b2"), (1, "#d55e00"), (2, "#009e73")] {
        let d = doc
            .descendants()
            .find(|n| n.has_tag_name("path") && n.attribute("stroke") == Some(colour))
            .and_then(|n| n.attribute("d"))
            .unwrap();
        let v: Vec<f64> = d
            .trim_start_matches('M')
            .split(['L', ' '])
            .map(|t| t.parse().unwrap())
            .collect();
        let (sx, sy) = (v[2] - v[0], -(v[3] - v[1]));
        let len = sx.hypot(sy);
        assert!(len > 40.0, "{k}: {d}");
        let (_, r) = truth(k);
        let axis = r.transpose() * nalgebra::Vector3::z();
        let want = nalgebra::Vector2::new(axis.x, axis.z).normalize();
        assert!((sx / len - want.x).abs() < 0.005, "{k}: {d} vs {want}");
        assert!((sy / len - want.y).abs() < 0.005, "{k}: {d} vs {want}");
    }
    // One board outline per frame, labelled with its key.
    let boards = doc
        .descendants()
        .filter(|n| n.has_tag_name("polygon") && n.attribute("fill") == Some("#999"))
        .count();
    assert_eq!(boards, result.frames.len());
    for f in &result.frames {
        assert!(doc
            .descendants()
            .any(|n| n.has_tag_name("text") && n.text() == Some(&format!(" {}", f.key))));
    }
    assert!(html.contains("Coloured dots: camera centres"));
}

#[test]
fn per_image_bars_are_grouped_by_frame_and_coloured_by_camera() {
    let result = rig(2, "right");
    let html = render_rig_report(&result, &ReportOptions::default()).unwrap();
    let svg = plot_svg(&html, "rig-per-image-rms");
    let doc = roxmltree::Document::parse(svg).unwrap();
    let rects: Vec<roxmltree::Node> = doc
        .descendants()
        .filter(|n| n.has_tag_name("rect"))
        .collect();
    let with_fill = |c: &str| {
        rects
            .iter()
            .filter(|n| n.attribute("fill") == Some(c))
            .count()
    };
    // Six adjusted images per camera (the left-out one has no bar), plus one legend swatch.
    assert_eq!(with_fill("#0072b2"), 6 + 1);
    assert_eq!(with_fill("#d55e00"), 6 + 1);
    // Frames 02, 04, 06 on grey bands; the left-out frame 99 is the 7th group (index 6).
    assert_eq!(with_fill("#f0f0f0"), 3);
    // The image far above the rest (left03, 1.4 px) is outlined.
    assert_eq!(
        rects
            .iter()
            .filter(|n| n.attribute("stroke") == Some("#d00"))
            .count(),
        1
    );
    let texts: Vec<&str> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .filter_map(|n| n.text())
        .collect();
    assert!(texts.contains(&" left out"));
    // Rows in frame order, camera 0 before camera 1 within a frame.
    let rows: Vec<&str> = texts
        .iter()
        .copied()
        .filter(|t| t.ends_with(".png"))
        .collect();
    assert_eq!(
        &rows[..4],
        &["left01.png", "right01.png", "left02.png", "right02.png"]
    );
    assert_eq!(rows.last(), Some(&"left99.png"));
}

#[test]
fn malformed_and_missing_parts_are_noted_not_panicked_on() {
    let mut result = rig(3, "right");
    result.cameras[1].camera.model = "no-such-model".into();
    result.cameras[2].cam_from_rig_covariance.truncate(5);
    result.pairs[0].covariance.truncate(5);
    result.pairs[0].rotation[0] = 3.0;
    result.pairs.pop();
    result.images[0].camera = 7;
    result.frames[2].rig_from_world.translation[0] = f64::NAN;
    result.cameras[2].cam_from_rig.angle_axis[1] = f64::INFINITY;
    result.target = "board<1>.json".into();
    let html = render_rig_report(&result, &ReportOptions::default()).unwrap();
    for phrase in [
        "lens model &quot;no-such-model&quot; could not be rebuilt",
        "the covariance has 5 values instead of 36",
        "The pose&#39;s covariance in the file has 5 values instead of 36",
        "R in the file is not a rotation",
        "no relative pose of cameras 0 and 2 (top)",
        "1 image(s) name a camera index the file does not have",
        "Frames with a non-finite rig_from_world, not drawn: 03.",
        "1 camera(s) have a non-finite cam_from_rig and are not drawn.",
        "the target &quot;board&lt;1&gt;.json&quot; is not a spec",
    ] {
        assert!(html.contains(phrase), "{phrase}");
    }
    // Camera 1 cannot be rebuilt: its distortion plots are replaced by a note.
    assert_eq!(count(&html, "distortion-profile"), 2);
    assert_eq!(count(&html, "rig-top-view"), 1);
    svgs(&html);
    assert!(!html.contains("NaN") && !html.contains("inf\""));

    // An empty file still gives a page that says what is missing.
    let html = render_rig_report(&RigResult::default(), &ReportOptions::default()).unwrap();
    assert!(html.contains("The rig file has no cameras."));
    assert!(html.contains("the rig file has no pairs section"));
    assert!(html.contains("Per-image RMS: the rig file has no images."));
    assert_eq!(html.matches("<figure").count(), 0);

    let bad = ReportOptions {
        pixel_pitch_mm: Some(f64::NAN),
        ..ReportOptions::default()
    };
    assert!(render_rig_report(&rig(2, "right"), &bad).is_err());
}

#[test]
fn the_rig_report_is_a_function_of_the_file_and_is_written_whole() {
    let result = rig(2, "right");
    let opts = ReportOptions {
        pixel_pitch_mm: Some(0.0048),
        ..ReportOptions::default()
    };
    let back: RigResult =
        from_json_str(&to_json_string(&result), std::path::Path::new("rig.json")).unwrap();
    let html = render_rig_report(&result, &opts).unwrap();
    assert_eq!(render_rig_report(&back, &opts).unwrap(), html);
    assert!(html.contains("pixel pitch 0.0048 mm"));
    let dir = std::env::temp_dir().join(format!("collinear-rig-report-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("rig.html");
    write_rig_report(&out, &result, &opts).unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), html);
    assert!(write_rig_report(&dir.join("missing/dir/rig.html"), &result, &opts).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}
