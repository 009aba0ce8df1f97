//! The cases of issue 16 (hardening against bad input, faults and concurrency), end to end
//! through the binary: each asserts the exit code, that the message names the file, and that
//! no input changed. Then runs killed at random moments and concurrent runs into one folder.

mod common;

use common::{collinear, files_in, opencv_stereo, s, scratch_dir, simulate_small_capture, stderr};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Every file under `dir` (recursively, symbolic links as links) with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            let meta = std::fs::symlink_metadata(&path).unwrap();
            if meta.is_dir() {
                stack.push(path);
            } else if meta.is_file() {
                files.insert(path.clone(), std::fs::read(&path).unwrap());
            } else {
                let link = std::fs::read_link(&path).unwrap();
                files.insert(path, link.to_string_lossy().into_owned().into_bytes());
            }
        }
    }
    files
}

/// Exit code 2 and an error message (the last thing on stderr, after any progress lines)
/// that contains each of `names`.
fn assert_refused(out: &Output, names: &[&str], case: &str) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{case}: {err}");
    assert!(!err.contains("panicked"), "{case}: {err}");
    let at = if err.starts_with("error: ") {
        0
    } else {
        err.rfind("\nerror: ")
            .map(|i| i + 1)
            .unwrap_or_else(|| panic!("{case}: no error message in: {err}"))
    };
    let message = &err[at..];
    for name in names {
        assert!(
            message.contains(name),
            "{case}: {name:?} not named in: {message}"
        );
    }
}

/// Runs `args` and asserts it is refused, naming `names`, with nothing under `root` changed.
fn refused_unchanged(root: &Path, args: &[&str], names: &[&str]) {
    let before = snapshot(root);
    let out = collinear(args);
    assert_refused(&out, names, &format!("{args:?}"));
    assert!(
        snapshot(root) == before,
        "{args:?} changed files under {}",
        root.display()
    );
}

/// A quick calibration of a simulation's observations into `out`.
fn calibrate_args(sim: &Path, out: &Path) -> Vec<String> {
    [
        "calibrate",
        "--mode",
        "joint",
        "--model",
        "opencv4",
        "--no-cross-validation",
        "--observations",
        s(&sim.join("observations.json")),
        "--target",
        s(&sim.join("target.json")),
        "-o",
        s(out),
    ]
    .map(String::from)
    .to_vec()
}

fn calibrate(sim: &Path, out: &Path) -> Output {
    let args = calibrate_args(sim, out);
    collinear(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The folder `name` in `parent` after a run: no staging folder, set aside or lock beside it.
fn assert_nothing_beside(parent: &Path, name: &str) {
    let left: Vec<String> = std::fs::read_dir(parent)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!(".{name}.collinear-")))
        .collect();
    assert!(left.is_empty(), "left beside {name}: {left:?}");
}

/// Item 1: an output that is, or resolves to, an input (or another output), by every command.
#[test]
fn an_output_that_is_an_input_is_refused_by_every_command() {
    let root = scratch_dir("hard-same");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 3, 4, true);
    let result_dir = root.join("R");
    assert!(calibrate(&sim, &result_dir).status.success());
    let result = result_dir.join("calibration.json");
    let yml = result_dir.join("camera.yml");
    std::os::unix::fs::symlink(&result, root.join("link.json")).unwrap();
    std::fs::hard_link(&result, root.join("hard.json")).unwrap();
    let img = sim.join("img_000.png");
    let img2 = sim.join("img_001.png");
    let dotted = format!("{}/./calibration.json", s(&result_dir));
    let up = format!("{}/../R/calibration.json", s(&result_dir));
    for alias in [
        s(&result),
        &dotted,
        &up,
        s(&root.join("link.json")),
        s(&root.join("hard.json")),
    ] {
        refused_unchanged(
            &root,
            &["report", s(&result), "-o", alias],
            &["calibration.json", "-o"],
        );
    }
    let board = "chessboard:10x7:25mm";
    refused_unchanged(
        &root,
        &["detect", "--target", board, s(&img), "-o", s(&img)],
        &["img_000.png"],
    );
    let x = root.join("x.json");
    refused_unchanged(
        &root,
        &[
            "detect",
            "--target",
            board,
            s(&img),
            "-o",
            s(&x),
            "--write-target",
            s(&x),
        ],
        &["x.json", "--write-target"],
    );
    refused_unchanged(
        &root,
        &[
            "calibrate",
            "--target",
            s(&sim.join("target.json")),
            s(&img),
            s(&img2),
            "-o",
            s(&sim),
        ],
        &["img_000.png", "inside the output folder"],
    );
    let mut args = calibrate_args(&sim, &root);
    if let Some(o) = args.last_mut() {
        *o = format!("{}/..", s(&sim));
    }
    refused_unchanged(
        &root,
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        &["observations.json"],
    );
    refused_unchanged(
        &root,
        &["compare", s(&result), s(&yml), "--map", s(&yml)],
        &["camera.yml", "--map"],
    );
    refused_unchanged(
        &root,
        &["undistort", s(&yml), s(&img), "-o", s(&sim)],
        &["img_000.png"],
    );
    refused_unchanged(
        &root,
        &[
            "rectify",
            s(&root.join("rig.json")),
            s(&img),
            s(&img2),
            "-o",
            s(&sim),
        ],
        &["img_000.png"],
    );
    refused_unchanged(
        &root,
        &[
            "simulate",
            "planar",
            "--spec",
            s(&sim.join("spec.json")),
            "-o",
            s(&sim),
        ],
        &["spec.json"],
    );
    refused_unchanged(
        &root,
        &[
            "detect",
            "--target",
            board,
            s(&img),
            "-o",
            s(&x),
            "--overlays",
            s(&sim),
        ],
        &["img_000.png", "--overlays"],
    );
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 2: an output folder holding files collinear did not write is refused, and kept.
#[test]
fn foreign_files_in_an_output_folder_are_refused_and_kept() {
    let root = scratch_dir("hard-foreign");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 4, 6, false);
    let out = root.join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("IMG_0001.jpg"), "the user's photo").unwrap();
    std::fs::write(out.join("calibration.json"), "an older result").unwrap();
    let args = calibrate_args(&sim, &out);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused_unchanged(&root, &args, &["IMG_0001.jpg", "empty or new folder"]);
    refused_unchanged(
        &root,
        &["simulate", "planar", "-o", s(&out)],
        &["IMG_0001.jpg"],
    );
    refused_unchanged(&root, &["demo", "-o", s(&out)], &["IMG_0001.jpg"]);
    assert_nothing_beside(&root, "out");
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 2: the new set replaces the old one whole: no member of an earlier set (of another
/// command, or of an older collinear without a manifest) is left.
#[test]
fn a_rerun_leaves_no_member_of_the_earlier_set() {
    let root = scratch_dir("hard-stale");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 5, 6, false);
    let out = root.join("out");
    simulate_small_capture(&out, 6, 6, false);
    assert!(files_in(&out).contains(&"observations.json".to_string()));
    let first = calibrate(&sim, &out);
    assert!(first.status.success(), "{}", stderr(&first));
    let calibrated = files_in(&out);
    assert!(
        !calibrated.contains(&"observations.json".to_string()),
        "{calibrated:?}"
    );
    assert!(
        calibrated.contains(&"camchain.yaml".to_string()),
        "{calibrated:?}"
    );
    // An older collinear's rig folder: its members are known names, replaced without a manifest.
    let older = root.join("older");
    std::fs::create_dir(&older).unwrap();
    for name in ["rig.json", "stereo.yml", "camchain.yaml", "report.html"] {
        std::fs::write(older.join(name), "old").unwrap();
    }
    assert!(calibrate(&sim, &older).status.success());
    assert_eq!(files_in(&older), calibrated);
    assert_ne!(std::fs::read(older.join("camchain.yaml")).unwrap(), b"old");
    let manifest = std::fs::read_to_string(older.join(".collinear-set.json")).unwrap();
    assert!(
        manifest.contains("\"calibrate\"") && !manifest.contains("rig.json"),
        "{manifest}"
    );
    assert_nothing_beside(&root, "out");
    assert_nothing_beside(&root, "older");
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 3: when an input fails, nothing is written.
#[test]
fn nothing_is_written_when_an_input_fails() {
    let root = scratch_dir("hard-partial");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 7, 4, true);
    let corrupt = sim.join("corrupt.png");
    std::fs::write(&corrupt, "not a png").unwrap();
    let img = sim.join("img_000.png");
    let obs = root.join("obs.json");
    let overlays = root.join("overlays");
    refused_unchanged(
        &root,
        &[
            "detect",
            "--target",
            "chessboard:10x7:25mm",
            "--require-all",
            s(&img),
            s(&corrupt),
            "-o",
            s(&obs),
            "--overlays",
            s(&overlays),
        ],
        &["corrupt.png", "--require-all"],
    );
    assert!(!obs.exists() && !overlays.exists());
    let out = root.join("out");
    refused_unchanged(
        &root,
        &[
            "calibrate",
            "--target",
            s(&sim.join("target.json")),
            "--require-all",
            s(&img),
            s(&sim.join("img_001.png")),
            s(&corrupt),
            "-o",
            s(&out),
        ],
        &["corrupt.png", "--require-all"],
    );
    assert!(!out.exists());
    let other = root.join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::copy(&img, other.join("img_000.png")).unwrap();
    let result_dir = root.join("R");
    assert!(calibrate(&sim, &result_dir).status.success());
    refused_unchanged(
        &root,
        &[
            "undistort",
            s(&result_dir.join("camera.yml")),
            s(&img),
            s(&other.join("img_000.png")),
            "-o",
            s(&out),
        ],
        &[s(&img), s(&other.join("img_000.png"))],
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 3: rectify checks every pair before writing any: a broken image writes nothing.
#[test]
fn rectify_writes_no_half_pair() {
    let Some(data) = opencv_stereo() else { return };
    let root = scratch_dir("hard-rectify");
    let rig_dir = root.join("rig");
    let mut args = vec![
        "calibrate",
        "--rig",
        "left,right",
        "--target",
        "chessboard:9x6:1",
        "-o",
        s(&rig_dir),
    ];
    let images: Vec<String> = [
        "left01", "left02", "left03", "left04", "left05", "left06", "right01", "right02",
        "right03", "right04", "right05", "right06",
    ]
    .iter()
    .map(|n| data.join(format!("{n}.jpg")).to_string_lossy().into_owned())
    .collect();
    args.extend(images.iter().map(String::as_str));
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let pairs = root.join("pairs");
    std::fs::create_dir(&pairs).unwrap();
    std::fs::copy(data.join("left01.jpg"), pairs.join("left01.jpg")).unwrap();
    std::fs::copy(data.join("left02.jpg"), pairs.join("left02.jpg")).unwrap();
    std::fs::copy(data.join("right01.jpg"), pairs.join("right01.jpg")).unwrap();
    std::fs::write(pairs.join("right02.jpg"), "truncated").unwrap();
    let rectified = root.join("rectified");
    let list: Vec<String> = ["left01", "left02", "right01", "right02"]
        .iter()
        .map(|n| {
            pairs
                .join(format!("{n}.jpg"))
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    let rig = rig_dir.join("rig.json");
    let mut args = vec!["rectify", s(&rig), "-o", s(&rectified)];
    args.extend(list.iter().map(String::as_str));
    refused_unchanged(&root, &args, &["right02.jpg"]);
    assert!(!rectified.exists());
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 4: sizes beyond the limits are errors that name the limit, before any allocation.
#[test]
fn sizes_beyond_the_limits_are_refused() {
    let root = scratch_dir("hard-limits");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 8, 6, false);
    let r = root.join("R");
    assert!(calibrate(&sim, &r).status.success());
    let (result, yml) = (r.join("calibration.json"), r.join("camera.yml"));
    let out = root.join("out");
    refused_unchanged(
        &root,
        &["compare", s(&result), s(&yml), "--grid", "100000x100000"],
        &["--grid", "4096x4096"],
    );
    refused_unchanged(
        &root,
        &[
            "compare",
            s(&result),
            s(&yml),
            "--grid",
            "1000x1000",
            "--map",
            s(&root.join("m.svg")),
        ],
        &["m.svg", "256x256"],
    );
    refused_unchanged(
        &root,
        &["simulate", "planar", "-o", s(&out), "--width", "100000"],
        &["--width", "65536"],
    );
    refused_unchanged(
        &root,
        &["simulate", "planar", "-o", s(&out), "--images", "100000000"],
        &["--images"],
    );
    refused_unchanged(
        &root,
        &[
            "simulate",
            "planar",
            "-o",
            s(&out),
            "--render",
            "--images",
            "5000",
            "--width",
            "4000",
            "--height",
            "3000",
        ],
        &["--render", "Mpx"],
    );
    refused_unchanged(
        &root,
        &[
            "simulate",
            "network",
            "-o",
            s(&out),
            "--points",
            "100000000",
        ],
        &["--points"],
    );
    let mut args = calibrate_args(&sim, &out);
    args.extend(["--image-size".into(), "100000x100000".into()]);
    refused_unchanged(
        &root,
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        &["--image-size"],
    );
    refused_unchanged(
        &root,
        &[
            "undistort",
            s(&yml),
            s(&sim.join("spec.json")),
            "-o",
            s(&out),
            "--image-size",
            "70000x70000",
        ],
        &["--image-size"],
    );
    // An adjustment beyond --max-memory-gb, in every mode, is refused before it allocates.
    for mode in ["psc", "joint", "opencv"] {
        let mut args = calibrate_args(&sim, &out);
        let at = args.iter().position(|a| a == "--mode").unwrap();
        args[at + 1] = mode.into();
        if mode != "joint" {
            let at = args.iter().position(|a| a == "--model").unwrap();
            args.drain(at..at + 2);
        }
        args.extend(["--max-memory-gb", "0.00001"].map(String::from));
        refused_unchanged(
            &root,
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            &["--max-memory-gb", "GiB", "residuals"],
        );
    }
    // BAL headers: counts a short file cannot hold, a count of 2^64-1, and a real problem
    // beyond a small --max-memory-gb.
    let bal = root.join("problem-huge.txt");
    std::fs::write(&bal, "1000 10000000 1000000000\n0 0 1.0 2.0\n").unwrap();
    refused_unchanged(&root, &["bal", s(&bal)], &["problem-huge.txt"]);
    let overflow = root.join("problem-overflow.txt");
    std::fs::write(&overflow, "18446744073709551615 1 1\n0 0 1.0 2.0\n").unwrap();
    refused_unchanged(&root, &["bal", s(&overflow)], &["problem-overflow.txt"]);
    let stuck = root.join("problem-stuck.txt");
    std::fs::write(&stuck, stuck_bal()).unwrap();
    refused_unchanged(
        &root,
        &["bal", s(&stuck), "--max-memory-gb", "0.000001"],
        &["problem-stuck.txt", "--max-memory-gb", "GiB"],
    );
    refused_unchanged(
        &root,
        &["bal", s(&stuck), "--max-memory-gb", "0"],
        &["--max-memory-gb 0"],
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 5: a BAL problem whose cost does not move is not a result: exit 1, the reason first.
#[test]
fn bal_without_progress_exits_1_with_the_reason() {
    let root = scratch_dir("hard-bal");
    let bal = root.join("problem-stuck.txt");
    std::fs::write(&bal, stuck_bal()).unwrap();
    let before = snapshot(&root);
    let out = collinear(&["bal", s(&bal)]);
    let err = stderr(&out);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{err}\n{}",
        common::stdout(&out)
    );
    assert!(err.starts_with("RESULT UNUSABLE: "), "{err}");
    assert!(
        err.contains("no progress") || err.contains("not finite"),
        "{err}"
    );
    assert!(snapshot(&root) == before);
    std::fs::remove_dir_all(root).unwrap();
}

/// Two cameras and three points whose observations are 1e33 px off and whose points are so far
/// that no step can move them: the cost starts near 1e66 and stays.
fn stuck_bal() -> String {
    let mut text = String::from("2 3 6\n");
    for camera in 0..2 {
        for point in 0..3 {
            text.push_str(&format!("{camera} {point} 1e33 -1e33\n"));
        }
    }
    for camera in 0..2 {
        for v in [0.0, 0.0, 0.0, f64::from(camera), 0.0, 0.0, 500.0, 0.0, 0.0] {
            text.push_str(&format!("{v}\n"));
        }
    }
    for point in 0..3 {
        for v in [f64::from(point), 0.0, -1e300] {
            text.push_str(&format!("{v}\n"));
        }
    }
    text
}

/// Item 6: an image file name that is not UTF-8 is refused with its lossy form and the fix.
#[test]
fn a_non_utf8_image_name_is_refused() {
    use std::os::unix::ffi::OsStrExt;
    let root = scratch_dir("hard-utf8");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 9, 2, true);
    let bad = root.join(std::ffi::OsStr::from_bytes(b"caf\xe9.png"));
    std::fs::copy(sim.join("img_000.png"), &bad).unwrap();
    let bad_text = bad.to_string_lossy().into_owned();
    let before = snapshot(&root);
    for args in [
        vec![
            "detect",
            "--target",
            "chessboard:10x7:25mm",
            "-o",
            s(&root.join("o.json")),
        ],
        vec![
            "calibrate",
            "--target",
            "chessboard:10x7:25mm",
            "-o",
            s(&root.join("out")),
        ],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_collinear"))
            .args(&args)
            .arg(&bad)
            .arg(sim.join("img_001.png"))
            .output()
            .unwrap();
        assert_refused(&out, &["caf\u{FFFD}.png", "UTF-8", "rename"], &bad_text);
    }
    assert!(snapshot(&root) == before);
    std::fs::remove_dir_all(root).unwrap();
}

/// The files of a set (its manifest left out) with their bytes; the result file without its
/// run date, the one thing two runs on the same inputs write differently.
fn set_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    files_in(dir)
        .into_iter()
        .map(|n| {
            let mut bytes = std::fs::read(dir.join(&n)).unwrap();
            if n == "calibration.json" {
                let mut json: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                assert!(json["date"].is_string(), "{n} has no run date");
                json.as_object_mut().unwrap().remove("date");
                bytes = serde_json::to_vec(&json).unwrap();
            }
            (n, bytes)
        })
        .collect()
}

/// Whether `out` is exactly one of `references` (or absent when `absent_ok`): every file from
/// the same run, and the manifest listing exactly those files.
fn whole_set(
    out: &Path,
    references: &[BTreeMap<String, Vec<u8>>],
    absent_ok: bool,
) -> Option<(usize, String)> {
    if !out.exists() {
        assert!(absent_ok, "{} vanished", out.display());
        return None;
    }
    let files = set_files(out);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join(".collinear-set.json")).unwrap())
            .unwrap();
    let listed: Vec<String> = serde_json::from_value(manifest["files"].clone()).unwrap();
    assert_eq!(
        listed,
        files.keys().cloned().collect::<Vec<_>>(),
        "manifest vs files"
    );
    let which = references.iter().position(|r| *r == files);
    assert!(
        which.is_some(),
        "{} is a mixed set: {:?}",
        out.display(),
        files.keys()
    );
    Some((which?, manifest["run_id"].as_str().unwrap().to_string()))
}

/// A deterministic sequence in 0..1 (a linear congruential generator).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn spawn_calibrate(sim: &Path, out: &Path, pause_ms: u64) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_collinear"))
        .args(calibrate_args(sim, out))
        .env(
            "COLLINEAR_TEST_PAUSE_BEFORE_SWITCH_MS",
            pause_ms.to_string(),
        )
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Item 2: 20 runs, each killed with SIGKILL at a random moment (seeded): after every kill the
/// folder is exactly one whole earlier set, and the next run cleans up what the kill left.
#[test]
fn killed_runs_leave_one_whole_set() {
    let root = scratch_dir("hard-kill");
    let sims = [root.join("simA"), root.join("simB")];
    simulate_small_capture(&sims[0], 11, 8, false);
    simulate_small_capture(&sims[1], 12, 8, false);
    let refs: Vec<BTreeMap<String, Vec<u8>>> = sims
        .iter()
        .enumerate()
        .map(|(i, sim)| {
            let r = root.join(format!("ref{i}"));
            let t = Instant::now();
            assert!(calibrate(sim, &r).status.success());
            println!(
                "reference run {i}: {:.0} ms",
                t.elapsed().as_secs_f64() * 1e3
            );
            set_files(&r)
        })
        .collect();
    assert_ne!(refs[0], refs[1]);
    // The runs are deterministic: a second run gives the same bytes.
    assert!(calibrate(&sims[0], &root.join("again")).status.success());
    assert_eq!(
        set_files(&root.join("again")),
        refs[0],
        "calibrate is not deterministic"
    );
    let t = Instant::now();
    assert!(calibrate(&sims[1], &root.join("timing")).status.success());
    let run_ms = t.elapsed().as_secs_f64() * 1e3;
    let pause_ms = 300;
    let out = root.join("out");
    let mut rng = Lcg(16);
    let mut current: Option<(usize, String)> = None;
    let (mut before_staging, mut staged_window, mut after_switch, mut finished) = (0, 0, 0, 0);
    let mut left_behind = 0;
    for run in 0..20 {
        let input = run % 2;
        let delay = rng.next() * (run_ms + pause_ms as f64) * 1.1;
        let mut child = spawn_calibrate(&sims[input], &out, pause_ms);
        std::thread::sleep(Duration::from_micros((delay * 1e3) as u64));
        let done = child.try_wait().unwrap().is_some();
        let _ = child.kill();
        let status = child.wait().unwrap();
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        let now = whole_set(&out, &refs, current.is_none());
        let switched = now.as_ref().map(|n| &n.1) != current.as_ref().map(|c| &c.1);
        let phase = if done {
            assert!(status.success(), "{err}");
            finished += 1;
            "finished"
        } else if switched {
            after_switch += 1;
            "killed after the switch"
        } else if err.contains("test hook") {
            staged_window += 1;
            "killed staged, before the switch"
        } else {
            before_staging += 1;
            "killed before staging"
        };
        if switched || done {
            assert_eq!(now.as_ref().map(|n| n.0), Some(input), "run {run}");
        } else {
            assert_eq!(now, current, "run {run}: a killed run changed the set");
        }
        current = now;
        let beside = std::fs::read_dir(&root)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .starts_with(".out.")
            })
            .count();
        left_behind += usize::from(beside > 0);
        println!(
            "run {run}: input {input}, kill at {delay:.0} ms: {phase}; {beside} left beside OUT"
        );
    }
    println!(
        "20 runs ({run_ms:.0} ms each + {pause_ms} ms pause): {before_staging} killed before staging, {staged_window} killed staged before the switch, {after_switch} killed after the switch, {finished} finished; {left_behind} runs left a lock or staging folder beside OUT (removed by the next run); every kill left one whole set"
    );
    assert!(
        before_staging > 0 && staged_window > 0,
        "the kills missed a phase"
    );
    // A last run cleans up whatever the kills left.
    assert!(calibrate(&sims[0], &out).status.success());
    assert_eq!(whole_set(&out, &refs, false).map(|w| w.0), Some(0));
    assert_nothing_beside(&root, "out");
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 2: two runs at once into one folder: one writes its whole set, the other exits 2
/// naming the folder and the writer's pid, and writes nothing.
#[test]
fn a_second_concurrent_run_fails_and_the_set_stays_whole() {
    let root = scratch_dir("hard-concurrent");
    let sims = [root.join("simA"), root.join("simB")];
    simulate_small_capture(&sims[0], 21, 6, false);
    simulate_small_capture(&sims[1], 22, 6, false);
    let refs: Vec<_> = sims
        .iter()
        .enumerate()
        .map(|(i, sim)| {
            let r = root.join(format!("ref{i}"));
            assert!(calibrate(sim, &r).status.success());
            set_files(&r)
        })
        .collect();
    let out = root.join("out");
    for round in 0..3 {
        let children: Vec<_> = sims
            .iter()
            .map(|sim| spawn_calibrate(sim, &out, 1000))
            .collect();
        let results: Vec<(u32, Output)> = children
            .into_iter()
            .map(|c| (c.id(), c.wait_with_output().unwrap()))
            .collect();
        let winners: Vec<usize> = (0..2).filter(|&i| results[i].1.status.success()).collect();
        assert_eq!(
            winners.len(),
            1,
            "round {round}: {:?}",
            results.iter().map(|r| stderr(&r.1)).collect::<Vec<_>>()
        );
        let (winner, loser) = (winners[0], 1 - winners[0]);
        let err = stderr(&results[loser].1);
        assert_eq!(results[loser].1.status.code(), Some(2), "{err}");
        assert!(
            err.contains("another collinear run is writing")
                && err.contains(s(&out))
                && err.contains(&format!("pid {}", results[winner].0)),
            "{err}"
        );
        assert_eq!(whole_set(&out, &refs, false).map(|w| w.0), Some(winner));
        assert_nothing_beside(&root, "out");
    }
    std::fs::remove_dir_all(root).unwrap();
}

/// `calibrate --observations OBS --target TARGET -o OUT` plus `extra`, as owned arguments.
fn observation_args(obs: &Path, target: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "calibrate",
        "--observations",
        s(obs),
        "--target",
        s(target),
        "-o",
        s(out),
    ]
    .map(String::from)
    .to_vec();
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

/// `src` (JSON) edited by `edit`, written as `dst`.
fn edited_json(src: &Path, dst: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src).unwrap()).unwrap();
    edit(&mut value);
    std::fs::write(dst, serde_json::to_string_pretty(&value).unwrap()).unwrap();
}

/// Item 6 (consistency): inconsistent input is refused before any work, exit 2, naming the
/// file and the image or point (and the fix where there is one); nothing is written. Through
/// `calibrate` and `calibrate --rig`.
#[test]
fn inconsistent_input_is_refused_naming_the_file_and_the_point() {
    let root = scratch_dir("hard-consistency");
    let sim = root.join("sim");
    simulate_small_capture(&sim, 13, 4, false);
    let (obs, target) = (sim.join("observations.json"), sim.join("target.json"));
    let out = root.join("out");
    let refuse = |obs: &Path, target: &Path, extra: &[&str], names: &[&str]| {
        let args = observation_args(obs, target, &out, extra);
        refused_unchanged(
            &root,
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            names,
        );
    };
    // The unedited files calibrate: each case below is refused for its own edit.
    let args = observation_args(&obs, &target, &root.join("ok"), &[]);
    let ok = collinear(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok.status.success(), "{}", stderr(&ok));

    let unknown = root.join("unknown-id.json");
    edited_json(&obs, &unknown, |o| {
        o["images"][1]["points"][0]["id"] = 9999.into();
    });
    refuse(
        &unknown,
        &target,
        &[],
        &[
            "unknown-id.json",
            "target.json",
            "point 9999 in image \"img_001.png\"",
            "Check that the target matches",
        ],
    );

    let twice = root.join("image-twice.json");
    edited_json(&obs, &twice, |o| {
        let first = o["images"][0].clone();
        o["images"].as_array_mut().unwrap().push(first);
    });
    refuse(
        &twice,
        &target,
        &[],
        &["image-twice.json", "img_000.png", "listed twice"],
    );

    let outside = root.join("outside.json");
    edited_json(&obs, &outside, |o| {
        o["cameras"][0]["image_size"] = serde_json::json!({"width": 40, "height": 30});
    });
    refuse(
        &outside,
        &target,
        &[],
        &[
            "outside.json",
            "img_000.png",
            "outside the 40 x 30 image",
            "--image-size",
        ],
    );
    // The same through --image-size, which overrides the file's size.
    refuse(
        &obs,
        &target,
        &["--image-size", "40x30"],
        &["observations.json", "outside the 40 x 30 image"],
    );

    let duplicate = root.join("duplicate-id.json");
    edited_json(&target, &duplicate, |t| {
        let mut again = t["points"][5].clone();
        again["xyz"][2] = 3.0.into();
        t["points"].as_array_mut().unwrap().push(again);
    });
    refuse(
        &obs,
        &duplicate,
        &[],
        &[
            "duplicate-id.json",
            "target point 5 is listed twice, at different coordinates",
            "keep one entry per id",
        ],
    );

    // JSON cannot hold a NaN; a CSV table can: the reader names the file and the line.
    let csv = root.join("nan.csv");
    let mut table = String::from("image,id,u,v\n");
    for id in 0..70 {
        let u = if id == 7 {
            "nan".to_string()
        } else {
            format!("{}", 100.0 + f64::from(id % 10) * 20.0)
        };
        table.push_str(&format!("a.png,{id},{u},{}\n", 100 + (id / 10) * 20));
    }
    std::fs::write(&csv, table).unwrap();
    refuse(
        &csv,
        &target,
        &["--image-size", "640x480"],
        // point 7 is on line 9 (after the header and points 0 to 6)
        &["nan.csv", "line 9", "not a finite number"],
    );

    // calibrate --rig reads its observations through the same checks.
    let rig = root.join("rig-unknown-id.json");
    edited_json(&obs, &rig, |o| {
        let mut left = o["cameras"][0].clone();
        left["name"] = "left".into();
        let mut right = left.clone();
        right["name"] = "right".into();
        o["cameras"] = serde_json::json!([left, right]);
        let mut images = Vec::new();
        for image in o["images"].as_array().unwrap() {
            for (camera, name) in [(0, "left"), (1, "right")] {
                let mut copy = image.clone();
                copy["camera"] = camera.into();
                copy["name"] = format!("{name}_{}", image["name"].as_str().unwrap()).into();
                images.push(copy);
            }
        }
        images[3]["points"][2]["id"] = 4242.into();
        o["images"] = images.into();
    });
    refuse(
        &rig,
        &target,
        &["--rig", "left,right"],
        &[
            "rig-unknown-id.json",
            "point 4242 in image \"right_img_001.png\"",
        ],
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(root).unwrap();
}

/// Item 4 (degenerate data): with 40% gross errors psc's data snooping gives up
/// (`CalibError::TooManyOutliers`): exit 1, not 2 (the input is well formed; the data cannot
/// give a calibration), the reason first, and nothing written.
#[test]
fn too_many_outliers_exit_1_with_the_reason_first() {
    let root = scratch_dir("hard-outliers");
    let sim = root.join("sim");
    let out = collinear(&[
        "simulate",
        "planar",
        "--outliers",
        "0.4",
        "--images",
        "14",
        "--seed",
        "3",
        "-o",
        s(&sim),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let result = root.join("out");
    let before = snapshot(&root);
    let out = collinear(&[
        "calibrate",
        "--observations",
        s(&sim.join("observations.json")),
        "--target",
        s(&sim.join("target.json")),
        "-o",
        s(&result),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        !err.contains("error:") && !err.contains("panicked"),
        "{err}"
    );
    // Progress lines may come before it; the verdict is the first thing after the work.
    let verdict = err
        .lines()
        .position(|l| l.starts_with("RESULT UNUSABLE: too many outliers"))
        .unwrap_or_else(|| panic!("no verdict in: {err}"));
    assert!(
        err.lines()
            .take(verdict)
            .all(|l| l.starts_with("calibrating") || l.starts_with("  ")),
        "{err}"
    );
    let message: String = err.lines().skip(verdict).collect::<Vec<_>>().join("\n");
    assert!(
        message.contains("data snooping rejected")
            && message.contains("nothing was written")
            && message.contains(s(&result)),
        "{message}"
    );
    assert!(snapshot(&root) == before && !result.exists());
    assert_nothing_beside(&root, "out");
    std::fs::remove_dir_all(root).unwrap();
}
