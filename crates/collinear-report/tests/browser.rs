//! The report in a real browser: headless Chromium loads it from a file, the page's own script
//! counts the plots (and that they have a caption and a drawn size) and records script errors
//! on <body>; the DOM dump shows them. Skips with a note when /usr/bin/chromium is absent.
//! `COLLINEAR_SCREENSHOT=path.png` also writes a screenshot of the page (and the page beside it,
//! as path.html).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use collinear_report::{
    write_report, write_rig_report, ReportOptions, DEFAULT_OVERLAYS, PLOT_NAMES,
};

const CHROMIUM: &str = "/usr/bin/chromium";

fn chromium(profile: &Path, extra: &[String], page: &Path) -> std::process::Output {
    Command::new(CHROMIUM)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs")
}

/// The value of attribute `name` on the dumped <body> tag.
fn body_attribute(dom: &str, name: &str) -> Option<String> {
    let start = dom.find("<body")?;
    let tag = &dom[start..start + dom[start..].find('>')?];
    let key = format!("{name}=\"");
    let at = tag.find(&key)? + key.len();
    Some(tag[at..at + tag[at..].find('"')?].to_string())
}

#[test]
fn the_report_renders_in_headless_chromium_without_script_errors() {
    if !Path::new(CHROMIUM).exists() {
        println!("SKIPPED: {CHROMIUM} is absent (apt-get install chromium)");
        return;
    }
    let sim = common::simulate("x\"><img src=x onerror=boom()>.png");
    let result = common::full_result(&sim);
    let dir: PathBuf =
        std::env::temp_dir().join(format!("collinear-report-browser-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let page = dir.join("report.html");
    write_report(&page, &result, &ReportOptions::default()).unwrap();

    let out = chromium(
        &dir.join("profile-dump"),
        &["--dump-dom".to_string()],
        &page,
    );
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let expected = (PLOT_NAMES.len() - 1 + DEFAULT_OVERLAYS).to_string();
    assert_eq!(
        body_attribute(&dom, "data-plots").as_deref(),
        Some(expected.as_str()),
        "plots counted by the page"
    );
    assert_eq!(
        body_attribute(&dom, "data-captioned").as_deref(),
        Some(expected.as_str())
    );
    assert_eq!(
        body_attribute(&dom, "data-drawn").as_deref(),
        Some(expected.as_str()),
        "every plot has a drawn size"
    );
    assert_eq!(
        body_attribute(&dom, "data-errors").as_deref(),
        Some(""),
        "script errors"
    );

    if let Ok(shot) = std::env::var("COLLINEAR_SCREENSHOT") {
        let out = chromium(
            &dir.join("profile-shot"),
            &[
                format!("--screenshot={shot}"),
                "--window-size=1200,4000".to_string(),
                "--hide-scrollbars".to_string(),
            ],
            &page,
        );
        assert!(
            out.status.success() && Path::new(&shot).exists(),
            "screenshot: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // The page itself beside the screenshot, to look at in a browser.
        let html = Path::new(&shot).with_extension("html");
        std::fs::copy(&page, &html).unwrap();
        println!(
            "screenshot written to {shot}, the page to {}",
            html.display()
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The rig report of a three-camera rig: every plot counted, captioned and drawn by the page's
/// own script, no script error. `COLLINEAR_RIG_SCREENSHOT=path.png` also writes a screenshot.
#[test]
fn the_rig_report_renders_in_headless_chromium_without_script_errors() {
    if !Path::new(CHROMIUM).exists() {
        println!("SKIPPED: {CHROMIUM} is absent (apt-get install chromium)");
        return;
    }
    let rig = common::rig::rig(3, "x\"><img src=x onerror=boom()>");
    let dir: PathBuf =
        std::env::temp_dir().join(format!("collinear-rig-browser-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let page = dir.join("rig.html");
    write_rig_report(&page, &rig, &ReportOptions::default()).unwrap();
    let out = chromium(
        &dir.join("profile-dump"),
        &["--dump-dom".to_string()],
        &page,
    );
    assert!(
        out.status.success(),
        "chromium failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dom = String::from_utf8_lossy(&out.stdout);
    // Top view and per-image RMS, and two distortion plots per camera.
    let expected = (2 + 2 * rig.cameras.len()).to_string();
    for attribute in ["data-plots", "data-captioned", "data-drawn"] {
        assert_eq!(
            body_attribute(&dom, attribute).as_deref(),
            Some(expected.as_str()),
            "{attribute}"
        );
    }
    assert_eq!(
        body_attribute(&dom, "data-errors").as_deref(),
        Some(""),
        "script errors"
    );
    if let Ok(shot) = std::env::var("COLLINEAR_RIG_SCREENSHOT") {
        let out = chromium(
            &dir.join("profile-shot"),
            &[
                format!("--screenshot={shot}"),
                "--window-size=1200,9000".to_string(),
                "--hide-scrollbars".to_string(),
            ],
            &page,
        );
        assert!(out.status.success() && Path::new(&shot).exists());
        std::fs::copy(&page, Path::new(&shot).with_extension("html")).unwrap();
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
