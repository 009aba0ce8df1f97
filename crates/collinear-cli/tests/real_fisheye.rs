//! `collinear detect` and `collinear calibrate` with their defaults on a real fisheye capture
//! (fisheye_stereo_sourishg: 29 views of a 9 x 6 chessboard per camera, 960 x 600, about 230 px
//! focal length), as a user runs them. Skipped when ../shared/data lacks the set.

mod common;

use common::{
    chessboard_9x6_corners, collinear, row_differences, s, scratch_dir, shared_data, stderr, stdout,
};

use std::path::Path;
use std::process::Output;

use collinear_io::{read_json, write_json, CalibrationResult, ObservationSet};

/// The largest rms projection sigma over the image a determined calibration has (the verdict's
/// precision limit, collinear_calib::verdict::MAX_PROJECTION_SIGMA_PX).
const DETERMINED_PX: f64 = 2.0;

/// psc's choice on each camera, and on half of its views: a projection determined over the
/// image, and (full set) halves whose difference is within the bound of the field-of-view
/// sweep (2.5 times the prediction plus 0.05 px; docs/fov-sweep.md). Before the precision rule psc took opencv8 on both, with a
/// projection sigma of 6.1 and 2.4 px, halves 13 px apart on the right camera and halves that
/// could not be compared on the left one.
#[test]
fn psc_on_real_fisheye_pairs_gives_halves_that_agree_as_predicted() {
    let Some(dir) = shared_data("fisheye_stereo_sourishg/imgs") else {
        return;
    };
    let work = scratch_dir("real-fisheye");
    for side in ["left", "right"] {
        let images = jpgs(&dir, side);
        assert_eq!(images.len(), 29, "{side} images");
        let observations = work.join(format!("{side}_obs.json"));
        let target = work.join("target.json");
        let mut args = vec!["detect", "--target", "chessboard:9x6:24.23mm"];
        args.extend(images.iter().map(String::as_str));
        args.extend(["-o", s(&observations), "--write-target", s(&target)]);
        let out = collinear(&args);
        assert!(out.status.success(), "{}", stderr(&out));

        let (out, result) = calibrate(&observations, &target, &work.join(side));
        let table = stdout(&out);
        assert_determined(side, &result, &table);
        let cv = result
            .cross_validation
            .as_ref()
            .unwrap_or_else(|| panic!("{side}: no cross-validation\n{table}"));
        let predicted = cv.predicted_rms_px.expect("a predicted difference");
        assert!(
            cv.rms_px <= 2.5 * predicted + 0.05,
            "{side}: {} halves differ by {} px, predicted {predicted} px\n{table}",
            result.camera.model,
            cv.rms_px
        );

        // Half of the views (the analysis's alternating half A): opencv8 alone used to pass
        // every test there on the right camera, at 8 px of projection sigma over the image,
        // and the two halves calibrated on their own differed by 62 px.
        let mut half: ObservationSet = read_json(&observations).expect("the observations");
        half.images.sort_by(|a, b| a.name.cmp(&b.name));
        half.images = half.images.into_iter().step_by(2).collect();
        let half_path = work.join(format!("{side}_half_obs.json"));
        write_json(&half_path, &half).expect("the half is written");
        let (out, result) = calibrate(&half_path, &target, &work.join(format!("{side}_half")));
        assert_determined(&format!("{side}, half A"), &result, &stdout(&out));
    }
}

/// The paths of the .jpg files of `dir` whose names start with `prefix`, sorted.
fn jpgs(dir: &Path, prefix: &str) -> Vec<String> {
    let mut images: Vec<String> = std::fs::read_dir(dir)
        .expect("the image folder is readable")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(".jpg"))
        })
        .map(|p| p.display().to_string())
        .collect();
    images.sort();
    images
}

/// `collinear calibrate` with its defaults; asserts exit 0 and reads the result.
fn calibrate(observations: &Path, target: &Path, dir: &Path) -> (Output, CalibrationResult) {
    let out = collinear(&[
        "calibrate",
        "--observations",
        s(observations),
        "--target",
        s(target),
        "-o",
        s(dir),
    ]);
    assert!(out.status.success(), "{}: {}", dir.display(), stderr(&out));
    let result = read_json(&dir.join("calibration.json")).expect("calibration.json");
    (out, result)
}

/// A usable verdict and a projection determined over the image.
fn assert_determined(what: &str, result: &CalibrationResult, table: &str) {
    assert!(
        result.verdict.as_ref().is_some_and(|v| v.usable),
        "{what}: {table}"
    );
    let precision = result
        .projection_uncertainty
        .as_ref()
        .expect("a projection uncertainty");
    assert!(
        precision.rms_px <= DETERMINED_PX,
        "{what}: {} chosen, projection sigma {} px over the image\n{table}",
        result.camera.model,
        precision.rms_px
    );
}

/// `calibrate --rig` then `rectify --projection latlon` on the real fisheye pairs: the same
/// corner lies on the same row of both rectified images. The rows' difference is predicted
/// from the rig's own residual: each row carries the per-coordinate rms (rms / sqrt 2) scaled
/// by the view's pixels per radian over the lens's focal length, and a difference sqrt 2
/// times that. The test allows twice the prediction. (The rig's residual, 0.47 px, is 2.7 times
/// the single cameras': the pairs' frames are not taken at one instant.)
#[test]
fn latlon_rectification_of_the_real_fisheye_pair_aligns_rows() {
    let Some(dir) = shared_data("fisheye_stereo_sourishg/imgs") else {
        return;
    };
    let work = scratch_dir("real-fisheye-latlon");
    let images = jpgs(&dir, "");
    let rig_dir = work.join("rig");
    let mut args = vec![
        "calibrate",
        "--rig",
        "left,right",
        "--target",
        "chessboard:9x6:24.23mm",
        "-o",
        s(&rig_dir),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let rig: collinear_io::RigResult = read_json(&rig_dir.join("rig.json")).expect("rig.json");

    let rectified = work.join("rectified");
    let rig_path = rig_dir.join("rig.json");
    let mut args = vec![
        "rectify",
        s(&rig_path),
        "--projection",
        "latlon",
        "-o",
        s(&rectified),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let printed = stdout(&out);
    let px_per_radian: f64 = printed
        .split(" px per radian")
        .next()
        .and_then(|head| head.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no px per radian in {printed}"));

    let mut differences = Vec::new();
    for frame in 1..=29 {
        let corners =
            |side: &str| chessboard_9x6_corners(&rectified.join(format!("{side}{frame}.png")));
        if let (Some(left), Some(right)) = (corners("left"), corners("right")) {
            differences.extend(row_differences(&left, &right));
        }
    }
    assert!(
        differences.len() > 20 * 54,
        "{} corners compared",
        differences.len()
    );
    let rms = (differences.iter().map(|d| d * d).sum::<f64>() / differences.len() as f64).sqrt();
    let focal = rig
        .cameras
        .iter()
        .map(|c| c.camera.parameters["fx"].as_f64().expect("a focal length"))
        .sum::<f64>()
        / rig.cameras.len() as f64;
    let predicted = rig.rms_px * px_per_radian / focal;
    assert!(
        rms <= 2.0 * predicted,
        "rows differ by {rms:.3} px rms, predicted {predicted:.3} px"
    );
}
