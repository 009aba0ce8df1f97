//! Detection on real images from `../shared/data` (skipped, with a message, where it is absent).

use std::path::{Path, PathBuf};

use collinear_detect::{
    detect_asymmetric_circle_grid, detect_chessboard, detect_circle_grid, load_gray,
    ChessboardOptions, CircleGridOptions,
};
use nalgebra::Vector2;

fn data_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: real data not found at {}", dir.display());
        None
    }
}

/// An OpenCV FileStorage `.dat` of detected corners: (isFound, points).
fn read_dat(path: &Path) -> (bool, Vec<Vector2<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let found = text.contains("isFound: 1");
    let values: Vec<f64> = match text.split_once("data:") {
        Some((_, rest)) => rest
            .trim()
            .trim_start_matches('[')
            .split(']')
            .next()
            .unwrap_or("")
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect(),
        None => Vec::new(),
    };
    let points = values.chunks(2).map(|c| Vector2::new(c[0], c[1])).collect();
    (found, points)
}

/// RMS distance from each detected point to its nearest reference point (order-free: OpenCV's
/// labelling rule differs from collinear's).
fn nearest_rms(detected: &[Vector2<f64>], reference: &[Vector2<f64>]) -> (f64, f64) {
    let offsets: Vec<Vector2<f64>> = detected
        .iter()
        .map(|p| {
            let q = reference
                .iter()
                .min_by(|a, b| (*a - p).norm().total_cmp(&(*b - p).norm()))
                .unwrap();
            p - q
        })
        .collect();
    let mean = offsets.iter().sum::<Vector2<f64>>() / offsets.len() as f64;
    eprintln!(
        "  mean offset (ours - OpenCV) ({:.3}, {:.3}) px",
        mean.x, mean.y
    );
    let d: Vec<f64> = offsets.iter().map(|o| o.norm()).collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().cloned().fold(0.0, f64::max))
}

#[test]
fn opencv_stereo_9x6_boards_are_found() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("opencv_chessboard_stereo");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".jpg"))
        .collect();
    names.sort();
    let mut found = 0;
    let mut detections = std::collections::HashMap::new();
    for name in &names {
        let img = load_gray(dir.join(name)).unwrap();
        let t = std::time::Instant::now();
        let det = detect_chessboard(&img, 9, 6, &ChessboardOptions::default()).unwrap();
        eprintln!(
            "{name}: {} in {:?}",
            if det.is_some() { "found" } else { "NOT FOUND" },
            t.elapsed()
        );
        if let Some(det) = det {
            found += 1;
            assert_eq!(det.corners.len(), 54);
            detections.insert(name.clone(), det);
        }
    }
    // 9 + 6 is odd: the dark-square rule labels the physical board, so both cameras of a
    // rectified-ish stereo pair see id 0 at about the same row and the board's axes alike.
    for (name, left) in &detections {
        let Some(right) = detections.get(&name.replace("left", "right")) else {
            continue;
        };
        if !name.starts_with("left") {
            continue;
        }
        let dv = (left.corners[0].y - right.corners[0].y).abs();
        let axis = |d: &collinear_detect::ChessboardDetection| d.corners[8] - d.corners[0];
        let cos = axis(left).normalize().dot(&axis(right).normalize());
        assert!(
            dv < 30.0 && cos > 0.8,
            "{name}: labels differ between the cameras (dv {dv}, cos {cos})"
        );
    }
    eprintln!(
        "opencv_chessboard_stereo: found {found} of {} boards (OpenCV: 26)",
        names.len()
    );
    assert_eq!(found, names.len(), "found only {found}");
}

#[test]
fn opencv_extra_chessboards_match_opencv_corners() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration");
    let cases: Vec<(String, String, u32, u32)> = (1..=9)
        .map(|k| {
            let (c, r) = match k {
                1..=7 => (7, 5),
                8 => (6, 4),
                _ => (21, 19),
            };
            (
                format!("chess{k}.png"),
                format!("chess_corners{k}.dat"),
                c,
                r,
            )
        })
        .chain((1..=3).map(|k| {
            (
                format!("small_chessboard{k}.png"),
                format!("small_chessboard{k}.dat"),
                4,
                3,
            )
        }))
        .collect();
    let mut found = 0;
    let mut sum2 = 0.0;
    let mut n = 0;
    for (image, dat, cols, rows) in &cases {
        let (ref_found, reference) = read_dat(&dir.join(dat));
        let img = load_gray(dir.join(image)).unwrap();
        let t = std::time::Instant::now();
        let det = detect_chessboard(&img, *cols, *rows, &ChessboardOptions::default()).unwrap();
        match det {
            Some(det) => {
                found += 1;
                let (rms, max) = nearest_rms(&det.corners, &reference);
                eprintln!("{image}: found in {:?}, vs OpenCV rms {rms:.3} max {max:.3} px (OpenCV found: {ref_found})", t.elapsed());
                if ref_found {
                    sum2 += rms * rms * det.corners.len() as f64;
                    n += det.corners.len();
                }
            }
            None => eprintln!("{image}: NOT FOUND (OpenCV found: {ref_found})"),
        }
    }
    let rms = (sum2 / n.max(1) as f64).sqrt();
    eprintln!(
        "opencv_extra chessboards: found {found} of {}; rms difference to OpenCV {rms:.3} px",
        cases.len()
    );
    // OpenCV's corners are cornerSubPix output, not truth; on the 320 x 240 images (squares of
    // 15..25 px) the two refinements differ by 0.1..0.4 px.
    assert_eq!(found, cases.len());
    assert!(rms < 0.35, "rms difference to OpenCV {rms}");
}

#[test]
fn negative_images_give_no_board() {
    let Some(data) = data_dir() else { return };
    let dir = data.join("opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration");
    for k in 1..=3 {
        let img = load_gray(dir.join(format!("negative_{k}.png"))).unwrap();
        for (c, r) in [(7, 6), (9, 6), (7, 5)] {
            let det = detect_chessboard(&img, c, r, &ChessboardOptions::default()).unwrap();
            assert!(det.is_none(), "negative_{k}.png: false {c}x{r} board");
            let det = detect_circle_grid(&img, c, r, &CircleGridOptions::default()).unwrap();
            assert!(det.is_none(), "negative_{k}.png: false {c}x{r} circle grid");
        }
    }
}

#[test]
fn opencv_extra_circle_grids_match_opencv_centres() {
    let Some(data) = data_dir() else { return };
    let dir =
        data.join("opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration/circles");
    let (mut found, mut sum2, mut n) = (0, 0.0, 0);
    for k in 1..=14 {
        let (ref_found, reference) = read_dat(&dir.join(format!("circles_corners{k}.dat")));
        let img = load_gray(dir.join(format!("circles{k}.png"))).unwrap();
        let t = std::time::Instant::now();
        let chess = detect_chessboard(&img, 7, 7, &ChessboardOptions::default()).unwrap();
        assert!(chess.is_none(), "circles{k}.png: a chessboard reported");
        match detect_circle_grid(&img, 7, 7, &CircleGridOptions::default()).unwrap() {
            Some(det) => {
                found += 1;
                let (rms, max) = nearest_rms(&det.centres, &reference);
                eprintln!("circles{k}.png: found in {:?}, vs OpenCV rms {rms:.3} max {max:.3} px (OpenCV found: {ref_found})", t.elapsed());
                if ref_found {
                    sum2 += rms * rms * det.centres.len() as f64;
                    n += det.centres.len();
                }
            }
            None => eprintln!("circles{k}.png: NOT FOUND (OpenCV found: {ref_found})"),
        }
    }
    let rms = (sum2 / n.max(1) as f64).sqrt();
    eprintln!(
        "opencv_extra circle grids: found {found} of 14; rms difference to OpenCV {rms:.3} px"
    );
    assert!(found >= 13, "found only {found} of 14");
    assert!(rms < 0.2, "rms difference to OpenCV {rms}");
}

#[test]
fn opencv_extra_asymmetric_circle_grids_match_opencv_centres() {
    let Some(data) = data_dir() else { return };
    let dir = data.join(
        "opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration/asymmetric_circles",
    );
    let (mut found, mut sum2, mut n, mut same) = (0, 0.0, 0, 0);
    for k in 1..=9 {
        let (ref_found, reference) = read_dat(&dir.join(format!("acircles_corners{k}.dat")));
        let img = load_gray(dir.join(format!("acircles{k}.png"))).unwrap();
        let sizes: &[(u32, u32)] = match k {
            1..=3 => &[(7, 13), (13, 7)],
            4..=6 => &[(5, 5)],
            _ => &[(3, 9), (9, 3)],
        };
        let det = sizes.iter().find_map(|&(c, r)| {
            detect_asymmetric_circle_grid(&img, c, r, &CircleGridOptions::default())
                .unwrap()
                .map(|d| (c, r, d))
        });
        match det {
            Some((c, r, det)) => {
                found += 1;
                let (rms, max) = nearest_rms(&det.centres, &reference);
                let same_order = det.centres.len() == reference.len()
                    && det
                        .centres
                        .iter()
                        .zip(&reference)
                        .all(|(p, q)| (p - q).norm() < 1.0);
                same += usize::from(same_order);
                eprintln!("acircles{k}.png: {c}x{r} found, vs OpenCV rms {rms:.3} max {max:.3} px (OpenCV found: {ref_found}); same ids as OpenCV: {same_order}");
                if ref_found {
                    sum2 += rms * rms * det.centres.len() as f64;
                    n += det.centres.len();
                }
            }
            None => eprintln!("acircles{k}.png: NOT FOUND (OpenCV found: {ref_found})"),
        }
    }
    let rms = (sum2 / n.max(1) as f64).sqrt();
    eprintln!("opencv_extra asymmetric grids: found {found} of 9 ({same} with OpenCV's ids); rms difference to OpenCV {rms:.3} px");
    assert_eq!(found, 9);
    assert_eq!(same, 9, "ids differ from OpenCV's");
    assert!(rms < 0.15, "rms difference to OpenCV {rms}");
}
