//! The DBAT / PhotoModeler data sets of ../shared/data/dbat through `collinear calibrate`
//! (the field route), against the DBAT and PhotoModeler reports beside them. Each test skips
//! with a note when the data are absent.
//!
//! Tolerance of a sigma0 comparison: one standard error of sigma0, sigma0 / sqrt(2 r) (r the
//! redundancy), the spread of the estimate between two adjustments of data with the same
//! noise; the reports and collinear adjust the same marks, so they must agree to that.

mod common;

use std::path::{Path, PathBuf};

use collinear_io::read_report_summary;
use common::{collinear, scratch, shared_data, stderr};

/// The result of one calibration: sigma0, redundancy, number of rejected observations, the
/// camera's parameters and sigmas by name.
struct Run {
    sigma0: f64,
    redundancy: usize,
    rejected: usize,
    json: serde_json::Value,
}

impl Run {
    fn param(&self, name: &str) -> (f64, f64) {
        (
            self.json["camera"]["parameters"][name].as_f64().unwrap(),
            self.json["sigmas"][name].as_f64().unwrap(),
        )
    }
}

fn calibrate(name: &str, export: &Path, control: &Path, extra: &[&str]) -> Run {
    let out = scratch(name);
    let mut args = vec![
        "calibrate",
        "--observations",
        export.to_str().unwrap(),
        "--target",
        control.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let result = collinear(&args);
    assert!(
        result.status.success(),
        "{name}: {args:?} failed: {}",
        stderr(&result)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("calibration.json")).unwrap())
            .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    Run {
        sigma0: json["sigma0"].as_f64().unwrap(),
        redundancy: json["redundancy"].as_u64().unwrap() as usize,
        rejected: json
            .get("rejected")
            .and_then(|r| r.as_array())
            .map_or(0, |r| r.len()),
        json,
    }
}

fn reported(path: PathBuf) -> f64 {
    read_report_summary(&path).unwrap().sigma0.unwrap()
}

fn standard_error(run: &Run) -> f64 {
    run.sigma0 / (2.0 * run.redundancy as f64).sqrt()
}

/// prague2016/cam (21 images, PhotoModeler sheet, 4 control points) and prague2016/sxb (5
/// aerial images; marked points, or smart points in `wsmart`), camera held at the export's
/// values ("Calibration: off" in every report), no snooping: sigma0 within one standard error
/// of DBAT's, redundancy equal to DBAT's. PhotoModeler's "Last Error" agrees as well except
/// for sxb's f-op0 (0.787 against DBAT's 1.0419 and ours 1.0419: see the report of this
/// work), so it is compared only where it matches DBAT's to the standard error.
#[test]
fn held_camera_sigma0_matches_dbat_and_photomodeler() {
    let Some(root) = shared_data("dbat/data/prague2016") else {
        return;
    };
    let cases = [
        ("cam", "fixed", "fixed", 3734),
        ("cam", "weighted", "weighted", 3734),
        ("sxb", "f-op0", "fixed", 64),
        ("sxb", "w-op0", "weighted", 64),
        ("sxb", "w-op1", "weighted", 69),
        ("sxb", "wsmart", "weighted", 1267),
    ];
    for (set, config, control, redundancy) in cases {
        let dir = root.join(set);
        let run = calibrate(
            &format!("dbat-{set}-{config}"),
            &dir.join(format!("pmexports/{config}-no-orient-pmexport.txt")),
            &dir.join(format!("ref/ctrlpts-{control}.txt")),
            &["--hold-camera", "--no-snooping"],
        );
        let se = standard_error(&run);
        let dbat = reported(dir.join(format!("dbatexports/{config}-no-orient-dbatreport.txt")));
        let pm = reported(dir.join(format!("pmexports/{config}-no-orient-pmreport.txt")));
        eprintln!(
            "{set}/{config}: sigma0 {:.4} (DBAT {dbat}, PhotoModeler {pm}, standard error {se:.4}), r {}",
            run.sigma0, run.redundancy
        );
        assert_eq!(run.redundancy, redundancy, "{set}/{config}");
        assert_eq!(
            run.rejected, 0,
            "{set}/{config}: nothing rejected without snooping"
        );
        assert!(
            (run.sigma0 - dbat).abs() < se,
            "{set}/{config}: sigma0 {} vs DBAT {dbat} (standard error {se})",
            run.sigma0
        );
        if (pm - dbat).abs() < se {
            assert!(
                (run.sigma0 - pm).abs() < se,
                "{set}/{config}: sigma0 {} vs PhotoModeler {pm}",
                run.sigma0
            );
        }
    }
}

/// The `with-orient` exports (PhotoModeler's orientation on) hold the same marks and camera:
/// the same sigma0 as the `no-orient` ones, to the printed digits, as DBAT finds too.
#[test]
fn with_orient_exports_give_the_same_adjustment() {
    let Some(dir) = shared_data("dbat/data/prague2016/sxb") else {
        return;
    };
    let control = dir.join("ref/ctrlpts-weighted.txt");
    let runs: Vec<Run> = ["no", "with"]
        .iter()
        .map(|o| {
            calibrate(
                &format!("dbat-w-op1-{o}"),
                &dir.join(format!("pmexports/w-op1-{o}-orient-pmexport.txt")),
                &control,
                &["--hold-camera", "--no-snooping"],
            )
        })
        .collect();
    assert!((runs[0].sigma0 - runs[1].sigma0).abs() < 1e-6);
    let dbat = reported(dir.join("dbatexports/w-op1-with-orient-dbatreport.txt"));
    assert!((runs[1].sigma0 - dbat).abs() < standard_error(&runs[1]));
}

/// Snooping on (the default) on prague2016/cam with the camera held at PhotoModeler's: with
/// fixed control most rejections are marks of the control points (1003: 20 of its 21, 1004: 4,
/// 1002: 3 when measured), which the held camera cannot reconcile with the fixed survey;
/// sigma0 falls below the unsnooped one by more than its standard error, and the redundancy
/// by two per rejected mark at least.
#[test]
fn snooping_lowers_sigma0_with_held_camera() {
    let Some(dir) = shared_data("dbat/data/prague2016/cam") else {
        return;
    };
    for config in ["fixed", "weighted"] {
        let export = dir.join(format!("pmexports/{config}-no-orient-pmexport.txt"));
        let control = dir.join(format!("ref/ctrlpts-{config}.txt"));
        let off = calibrate(
            &format!("dbat-snoop-off-{config}"),
            &export,
            &control,
            &["--hold-camera", "--no-snooping"],
        );
        let on = calibrate(
            &format!("dbat-snoop-on-{config}"),
            &export,
            &control,
            &["--hold-camera"],
        );
        eprintln!(
            "{config}: snooping off {:.4} (r {}), on {:.4} (r {}, {} rejected)",
            off.sigma0, off.redundancy, on.sigma0, on.redundancy, on.rejected
        );
        assert!(on.rejected > 0, "{config}");
        assert!(
            on.redundancy + 2 * on.rejected <= off.redundancy,
            "{config}"
        );
        assert!(
            on.sigma0 < off.sigma0 - standard_error(&off),
            "{config}: {} vs {}",
            on.sigma0,
            off.sigma0
        );
    }
}

/// riva2014 (no reference reports): the PhotoModeler-sheet networks and the 3D-control
/// network self-calibrate from the control alone; sigma0 of the unsnooped adjustment is
/// between 0.2 and 5 (the marks' 1 px a priori sigma is PhotoModeler's default, so sigma0
/// says how good the marking was, not whether it matches a report).
#[test]
fn riva2014_networks_self_calibrate() {
    let Some(dir) = shared_data("dbat/data/riva2014") else {
        return;
    };
    for (net, control) in [("net1-C404Z-2d", "2d"), ("net4-canon7d-3d", "3d-1")] {
        let run = calibrate(
            &format!("dbat-{net}"),
            &dir.join(format!("pmexports/{net}.txt")),
            &dir.join(format!("ctrlpts-{control}.txt")),
            &["--no-snooping"],
        );
        eprintln!("{net}: sigma0 {:.4}, r {}", run.sigma0, run.redundancy);
        assert!(
            run.sigma0 > 0.2 && run.sigma0 < 5.0,
            "{net}: {}",
            run.sigma0
        );
        assert!(run.redundancy > 500, "{net}");
    }
}

/// riva2014 net5 with the control file of another network (`ctrlpts-3d-1.txt`, whose ids
/// match a few of net5's by chance) lands in a wrong minimum, sigma0 about 400: the network
/// verdict calls it unusable (lack of fit, fold, precision), exit 1, and says so first on
/// stderr; the files are still written, the result file leading with the reasons.
#[test]
fn a_network_in_a_wrong_minimum_is_unusable() {
    let Some(dir) = shared_data("dbat/data/riva2014") else {
        return;
    };
    let out = scratch("dbat-riva-net5-wrong-control");
    net5_with_net4_control_is_unusable(
        &dir,
        &out,
        &["--mode", "joint", "--model", "brown-k2", "--no-snooping"],
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("calibration.json")).unwrap())
            .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    let verdict = &json["verdict"];
    assert_eq!(verdict["usable"], false);
    let codes: Vec<&str> = verdict["reasons"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|r| r["code"].as_str())
        .collect();
    assert!(codes.contains(&"unusable-lack-of-fit"), "{codes:?}");
}

/// The same in psc's default mode: snooping and the model trials start from that wrong
/// start, and the adjustment ends with image orientations undetermined. There is no result:
/// exit 1, the reason first, nothing written (an error of the start, not of the input).
#[test]
fn a_network_start_that_leads_nowhere_is_unusable_not_an_input_error() {
    let Some(dir) = shared_data("dbat/data/riva2014") else {
        return;
    };
    let out = scratch("dbat-riva-net5-psc");
    net5_with_net4_control_is_unusable(&dir, &out, &[]);
    assert!(!out.exists());
}

/// `calibrate --free-network` of riva2014 net5 against ctrlpts-3d-1.txt (with `extra` flags)
/// into `out` exits 1 and says "RESULT UNUSABLE" on stderr.
fn net5_with_net4_control_is_unusable(riva: &Path, out: &Path, extra: &[&str]) {
    let (export, control) = (
        riva.join("pmexports/net5-canon5d-3d.txt"),
        riva.join("ctrlpts-3d-1.txt"),
    );
    let mut args = vec![
        "calibrate",
        "--observations",
        export.to_str().unwrap(),
        "--target",
        control.to_str().unwrap(),
        "--free-network",
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let result = collinear(&args);
    let err = stderr(&result);
    assert_eq!(result.status.code(), Some(1), "{err}");
    assert!(err.contains("RESULT UNUSABLE"), "{err}");
}

/// hamburg2017's C5_reduced export states no image size: without --image-size the error
/// names the file, the line and the fix.
#[test]
fn export_without_image_size_asks_for_it() {
    let Some(dir) = shared_data("dbat/data/hamburg2017/stpierre") else {
        return;
    };
    let out = scratch("dbat-c5");
    let result = collinear(&[
        "calibrate",
        "--observations",
        dir.join("pmexports/C5_reduced-pmexport.txt")
            .to_str()
            .unwrap(),
        "--target",
        dir.join("ctrl_StPierre_weighted.txt").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!result.status.success());
    let err = stderr(&result);
    assert!(
        err.contains("C5_reduced-pmexport.txt")
            && err.contains("line 2")
            && err.contains("--image-size"),
        "{err}"
    );
}

/// DBAT's self-calibration of prague2016/cam (manual appendix D.4: fixed control, c, px, py,
/// K1-K3, P1, P2 and the aspect, redundancy 3725) through the CLI: `--mode joint --model
/// brown-k3-p-b --fix B2 --no-snooping`. c and the principal point in mm (pixels times the
/// pixel height 5.43764 mm / 1704) within 1.5 of DBAT's sigmas (measured 0.0, 0.7, 0.9) and
/// their sigmas within 10%; the same redundancy. sigma0 is lower than DBAT's 1.6148 (measured
/// 1.5488, ratio 0.959): DBAT 0.9 measures the residual in corrected image millimetres, whose
/// scale is the correction's local Jacobian, collinear in pixels; collinear-network's
/// `correction_bundle` reproduces DBAT's figure exactly in that formulation
/// (crates/collinear-network/tests/prague2016.rs). The band 0.93-0.99 guards that relation.
#[test]
fn self_calibration_matches_dbat_d4() {
    let Some(dir) = shared_data("dbat/data/prague2016/cam") else {
        return;
    };
    let run = calibrate(
        "dbat-d4",
        &dir.join("pmexports/fixed-no-orient-pmexport.txt"),
        &dir.join("ref/ctrlpts-fixed.txt"),
        &[
            "--mode",
            "joint",
            "--model",
            "brown-k3-p-b",
            "--fix",
            "B2",
            "--no-snooping",
        ],
    );
    assert_eq!(run.redundancy, 3725);
    let pixel_mm = 5.43764 / 1704.0;
    for (name, dbat, dbat_sigma) in [
        ("c", 7.457, 0.00105),
        ("cx", 3.61546, 0.00082),
        ("cy", 2.61329, 0.00098),
    ] {
        let (value, sigma) = run.param(name);
        let z = (value * pixel_mm - dbat) / dbat_sigma;
        eprintln!(
            "{name}: {:.5} mm (sigma {:.5}) vs DBAT {dbat} ({dbat_sigma}): {z:.2} sigma",
            value * pixel_mm,
            sigma * pixel_mm
        );
        assert!(z.abs() < 1.5, "{name}: {z} sigma");
        assert!(
            (sigma * pixel_mm / dbat_sigma - 1.0).abs() < 0.1,
            "sigma of {name}"
        );
    }
    let ratio = run.sigma0 / 1.6148;
    assert!(
        ratio > 0.93 && ratio < 0.99,
        "sigma0 {} ({ratio})",
        run.sigma0
    );
}
