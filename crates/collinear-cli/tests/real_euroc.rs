//! `collinear calibrate` with its defaults on the real EuRoC AprilGrid captures (yac's
//! imu_april corner files, cam0 and cam1, 752 x 480; every 4th file: 71 views, about 9,000
//! corners), whose per-image rms residual (2D) varies from 0.14 to 0.88 px with motion blur.
//! Skipped when ../shared/data lacks the set.

mod common;

use common::{collinear, s, scratch_dir, shared_data, stderr, stdout};

use std::fmt::Write as _;
use std::path::Path;

use collinear_io::{read_json, CalibrationResult, TargetField};

/// The corner files of `camera` as collinear CSV observations (`image,id,u,v`, id = 4 tag id +
/// corner, yac's AprilGrid numbering), every 4th file; each point's board position in the file
/// (metres) is checked against `target` (millimetres).
fn observations(dir: &Path, target: &TargetField) -> String {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .expect("the corner folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    files.sort();
    let mut csv = String::from("image,id,u,v\n");
    for file in files.iter().step_by(4) {
        let name = file.file_stem().and_then(|n| n.to_str()).expect("a name");
        let text = std::fs::read_to_string(file).expect("a corner file");
        for line in text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.is_empty())
        {
            let c: Vec<&str> = line.split(',').collect();
            let value = |i: usize| c[i].trim().parse::<f64>().expect("a number");
            let id =
                4 * c[10].trim().parse::<u32>().unwrap() + c[11].trim().parse::<u32>().unwrap();
            let xyz = target.point(id).expect("the id is the target's").xyz;
            assert!((xyz[0] - 1000.0 * value(7)).abs() < 1e-6, "{name} {id}");
            assert!((xyz[1] - 1000.0 * value(8)).abs() < 1e-6, "{name} {id}");
            writeln!(csv, "{name},{id},{},{}", c[5].trim(), c[6].trim()).unwrap();
        }
    }
    csv
}

/// Both cameras calibrate to a usable result (exit 0): before each image was tested at its own
/// noise, cam0's blurred views' clean corners made 5.0% of the points gross errors (cam1:
/// 3.3%) and the result was refused. The residual is about the published 0.3 px noise, and
/// psc's snooping removes under 1% of the points.
#[test]
fn psc_on_real_euroc_aprilgrids_is_usable() {
    let Some(data) = shared_data("yac_euroc_aprilgrid/yac/tests/test_data/calib") else {
        return;
    };
    let work = scratch_dir("real-euroc");
    let target = work.join("target.json");
    let grid_png = data.join("aprilgrid/aprilgrid.png");
    let out = collinear(&[
        "detect",
        "--target",
        "aprilgrid:6x6:88mm:0.3",
        s(&grid_png),
        "-o",
        s(&work.join("grid.json")),
        "--write-target",
        s(&target),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let field: TargetField = read_json(&target).expect("the target");
    for camera in ["cam0", "cam1"] {
        let obs = work.join(format!("{camera}.csv"));
        std::fs::write(
            &obs,
            observations(&data.join("imu_april").join(camera), &field),
        )
        .expect("the observations are written");
        let dir = work.join(camera);
        let out = collinear(&[
            "calibrate",
            "--observations",
            s(&obs),
            "--target",
            s(&target),
            "--image-size",
            "752x480",
            "-o",
            s(&dir),
        ]);
        let result: CalibrationResult =
            read_json(&dir.join("calibration.json")).expect("the result");
        let verdict = result.verdict.as_ref().expect("a verdict");
        assert!(
            out.status.success() && verdict.usable,
            "{camera}: {:?}\n{}\n{}",
            verdict.reasons,
            stdout(&out),
            stderr(&out)
        );
        let points: usize = result.images.iter().map(|i| i.num_points).sum();
        eprintln!(
            "{camera}: {} rms {:.4} px, {} rejected of {points}",
            result.camera.model,
            result.rms_px,
            result.rejected.len()
        );
        assert!(result.rms_px < 0.6, "{camera}: rms {}", result.rms_px);
        assert!(
            (result.rejected.len() as f64) < 0.01 * points as f64,
            "{camera}: {} rejected",
            result.rejected.len()
        );
    }
}
