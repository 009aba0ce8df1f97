//! What every CLI test file needs: running the binary, its output, scratch folders and the
//! shared data sets (each test skips cleanly when its data folder is absent).

// Each test file uses its own subset of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the `collinear` binary built for these tests.
pub fn collinear(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_collinear"))
        .args(args)
        .output()
        .expect("the collinear binary runs")
}

/// A path as a command-line argument (the tests' paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `collinear simulate planar -o DIR --images N --seed SEED` (640x480 opencv4, rendered
/// images with `render`).
pub fn simulate_small_capture(dir: &Path, seed: u64, images: usize, render: bool) {
    let (seed, images) = (seed.to_string(), images.to_string());
    let mut args = vec![
        "simulate",
        "planar",
        "-o",
        s(dir),
        "--images",
        &images,
        "--seed",
        &seed,
        "--width",
        "640",
        "--height",
        "480",
        "--model",
        "opencv4",
    ];
    if render {
        args.push("--render");
    }
    let out = collinear(&args);
    assert!(out.status.success(), "{}", stderr(&out));
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A path in the temporary folder, unique to this test process, that does not exist yet.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("collinear-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// [`scratch`], created empty.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = scratch(name);
    std::fs::create_dir_all(&dir).expect("the temporary folder is writable");
    dir
}

/// Names of the files in `dir` a user sees (not the hidden ones, such as an output set's
/// manifest `.collinear-set.json`), sorted.
pub fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with('.'))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// A folder of ../shared/data, or None (with a note) when this machine lacks it.
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(relative);
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: {} is absent", dir.display());
        None
    }
}

/// OpenCV's left/right chessboard sample (13 pairs, 9 x 6 inner corners).
pub fn opencv_stereo() -> Option<PathBuf> {
    shared_data("opencv_chessboard_stereo")
}

/// The corners (board order) of the 9 x 6 chessboard found in the image at `path`, or None.
pub fn chessboard_9x6_corners(path: &Path) -> Option<Vec<nalgebra::Vector2<f64>>> {
    let image = collinear_detect::load_gray(path).expect("a readable image");
    collinear_detect::detect_chessboard(
        &image,
        9,
        6,
        &collinear_detect::ChessboardOptions::default(),
    )
    .expect("detection runs")
    .map(|d| d.corners)
}

/// v_left - v_right of each corner of a rectified pair, for the pairing of the two corner lists
/// with the smaller sum of squares: a symmetric board may be numbered from the other corner in
/// one image, and the wrong pairing differs by the board's height.
pub fn row_differences(
    left: &[nalgebra::Vector2<f64>],
    right: &[nalgebra::Vector2<f64>],
) -> Vec<f64> {
    let n = left.len().min(right.len());
    let rows = |flip: bool| -> Vec<f64> {
        (0..n)
            .map(|k| left[k].y - right[if flip { n - 1 - k } else { k }].y)
            .collect()
    };
    let sum_sq = |d: &[f64]| d.iter().map(|x| x * x).sum::<f64>();
    let (straight, flipped) = (rows(false), rows(true));
    if sum_sq(&straight) <= sum_sq(&flipped) {
        straight
    } else {
        flipped
    }
}
