//! `collinear compare` with statistics, `collinear history` and `report --reference`, on
//! calibrations of simulated captures (the statistics' own calibration is tested in
//! collinear-calib; here: that the commands carry them, order, flag and fail cleanly).

mod common;

use std::path::{Path, PathBuf};

use common::{collinear, s, scratch_dir, simulate_small_capture, stderr, stdout};
use serde_json::Value;

/// A joint opencv4 calibration of a fresh 10-image simulated capture (seed `seed`) in
/// `dir/name`; returns its calibration.json.
fn calibrated(dir: &Path, name: &str, seed: u64) -> PathBuf {
    let sim = dir.join(format!("sim-{name}"));
    simulate_small_capture(&sim, seed, 10, false);
    let out_dir = dir.join(name);
    let out = collinear(&[
        "calibrate",
        "--observations",
        s(&sim.join("observations.json")),
        "--target",
        s(&sim.join("target.json")),
        "--mode",
        "joint",
        "--model",
        "opencv4",
        "--no-cross-validation",
        "-o",
        s(&out_dir),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    out_dir.join("calibration.json")
}

fn json_of(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A copy of calibration `from` at `to` with `edit` applied to its JSON.
fn edited(from: &Path, to: &Path, edit: impl FnOnce(&mut Value)) -> PathBuf {
    let mut value = json_of(from);
    edit(&mut value);
    std::fs::write(to, serde_json::to_string_pretty(&value).unwrap()).unwrap();
    to.to_path_buf()
}

fn compare_json(a: &Path, b: &Path) -> Value {
    let out = collinear(&["compare", "--json", s(a), s(b)]);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_str(&stdout(&out)).expect("compare --json prints one JSON object")
}

/// Two captures of one camera: Hotelling's p-value is not small (a false alarm at 1e-4 has
/// probability 1e-4; the seeds are fixed) and the JSON has the fields. The same file
/// with cx moved by 20 of its combined sigmas: a tiny p-value, the verdict "different", and cx
/// has the largest |z|. A YAML camera has no covariance: statistics null, with the reason.
#[test]
fn compare_json_tells_one_camera_from_a_changed_one() {
    let dir = scratch_dir("compare-stats");
    let a = calibrated(&dir, "a", 11);
    let b = calibrated(&dir, "b", 12);
    let same = compare_json(&a, &b);
    let h = &same["statistics"]["hotelling"];
    for key in ["t2", "f", "dof1", "dof2", "p_value"] {
        assert!(h[key].is_number(), "hotelling.{key} missing: {h}");
    }
    assert!(h["p_value"].as_f64().unwrap() > 1e-4, "{h}");
    assert_eq!(same["statistics"]["different"], Value::Bool(false));
    let projection = &same["statistics"]["projection"];
    assert!(
        projection["p_value"].as_f64().unwrap() > 1e-4,
        "{projection}"
    );
    // The files carry the image-level covariance: the verdict rests on it, the formal-only
    // comparison is kept beside it.
    assert!(json_of(&a)["image_level"]["ratio_to_formal"]["fx"].is_number());
    assert_eq!(same["statistics"]["covariance"], "image-level");
    assert!(same["statistics"]["formal"]["hotelling"]["p_value"].is_number());
    assert_eq!(
        same["statistics"]["image_level"]["p_value"],
        same["statistics"]["p_value"]
    );

    let sigma_a = json_of(&a)["sigmas"]["cx"].as_f64().unwrap();
    let sigma_b = json_of(&b)["sigmas"]["cx"].as_f64().unwrap();
    let shift = 20.0 * (sigma_a * sigma_a + sigma_b * sigma_b).sqrt();
    let moved = edited(&b, &dir.join("moved.json"), |v| {
        let cx = v["camera"]["parameters"]["cx"].as_f64().unwrap();
        v["camera"]["parameters"]["cx"] = (cx + shift).into();
    });
    let changed = compare_json(&a, &moved);
    assert!(changed["statistics"]["p_value"].as_f64().unwrap() < 1e-6);
    assert_eq!(changed["statistics"]["different"], Value::Bool(true));
    let parameters = changed["statistics"]["parameters"]["parameters"]
        .as_array()
        .unwrap();
    let top = parameters
        .iter()
        .max_by(|x, y| {
            x["z"]
                .as_f64()
                .unwrap()
                .abs()
                .total_cmp(&y["z"].as_f64().unwrap().abs())
        })
        .unwrap();
    assert_eq!(top["name"], "cx");

    let yml = a.with_file_name("camera.yml");
    let plain = compare_json(&yml, &b);
    assert!(plain["statistics"].is_null());
    assert!(plain["statistics_note"]
        .as_str()
        .unwrap()
        .contains("camera.yml"));
}

/// Bad input exits 2 with the file and the fix named; no partial map is left.
#[test]
fn compare_and_history_refuse_bad_input() {
    let dir = scratch_dir("compare-bad");
    let a = calibrated(&dir, "a", 21);
    let yml = a.with_file_name("camera.yml");
    let map = dir.join("sigmas.svg");
    let out = collinear(&["compare", "--sigma-map", s(&map), s(&yml), s(&a)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("camera.yml") && stderr(&out).contains("covariances"));
    assert!(!map.exists());
    let out = collinear(&["compare", "--alpha", "1.5", s(&a), s(&a)]);
    assert_eq!(out.status.code(), Some(2));
    // history: a file without a date under --order date (calibrate writes one: removed
    // here); a YAML camera; too few files.
    let mut undated: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&a).unwrap()).unwrap();
    assert!(undated["date"].as_str().is_some_and(|d| d.ends_with('Z')));
    undated.as_object_mut().unwrap().remove("date");
    let undated_file = dir.join("undated-calibration.json");
    std::fs::write(&undated_file, undated.to_string()).unwrap();
    let out = collinear(&["history", "--order", "date", s(&a), s(&undated_file), s(&a)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("date") && stderr(&out).contains("undated-calibration.json"));
    let out = collinear(&["history", s(&a), s(&yml), s(&a)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("camera.yml"), "{}", stderr(&out));
    let out = collinear(&["history", s(&a), s(&a)]);
    assert_eq!(out.status.code(), Some(2));
    let out = collinear(&[
        "report",
        s(&a),
        "--reference",
        s(&yml),
        "-o",
        s(&dir.join("r.html")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--reference") && !dir.join("r.html").exists());
}

/// A series of 8 copies of one calibration, dated in the reverse of the argument order, with
/// fx moved by 10 sigma from the fifth date on: ordered by date, fx is a step at index 4
/// (first alarm there too), every other parameter stable (identical values), and the page
/// has a control chart per parameter.
#[test]
fn history_orders_by_date_and_finds_a_step() {
    let dir = scratch_dir("history");
    let a = calibrated(&dir, "a", 31);
    let sigma = json_of(&a)["sigmas"]["fx"].as_f64().unwrap();
    let files: Vec<PathBuf> = (0..8)
        .map(|k| {
            edited(&a, &dir.join(format!("c{k}.json")), |v| {
                // Argument k has date 7 - k: the time order is the reverse.
                let t = 7 - k;
                v["date"] = format!("2026-0{}-01", t + 1).into();
                if t >= 4 {
                    let fx = v["camera"]["parameters"]["fx"].as_f64().unwrap();
                    v["camera"]["parameters"]["fx"] = (fx + 10.0 * sigma).into();
                }
            })
        })
        .collect();
    let page = dir.join("history.html");
    let mut args = vec!["history", "--json", "-o", s(&page)];
    args.extend(files.iter().map(|f| s(f)));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let h: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert_eq!(h["order"], "by date");
    assert!(h["labels"][0].as_str().unwrap().ends_with("c7.json"));
    for p in h["parameters"].as_array().unwrap() {
        if p["name"] == "fx" {
            assert_eq!(p["verdict"], "step", "{p}");
            assert_eq!(p["step"]["index"], 4);
            assert_eq!(p["first_alarm"], 4);
        } else {
            assert_eq!(p["verdict"], "stable", "{p}");
        }
    }
    assert_eq!(h["camera_changed"], Value::Bool(true));
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("data-plot=\"history-fx\"") && html.contains("data-plot=\"history-k1\""));
}

/// `report --reference` adds the "compared with" section with its map.
#[test]
fn report_reference_adds_the_compared_with_section() {
    let dir = scratch_dir("report-reference");
    let a = calibrated(&dir, "a", 41);
    let b = calibrated(&dir, "b", 42);
    let page = dir.join("report.html");
    let out = collinear(&["report", s(&b), "--reference", s(&a), "-o", s(&page)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("id=\"compared-with\"") && html.contains("Hotelling"));
    assert!(html.contains("data-plot=\"comparison-mahalanobis\""));
}
