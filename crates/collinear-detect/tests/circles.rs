//! Circle-grid detection on rendered boards. Two references: the projection of each circle's
//! centre, and the area centroid of its projected outline (what an unbiased ellipse-centre
//! estimator measures). Their difference is the perspective bias (see `circles.rs`).

mod common;

use collinear_detect::{
    detect_asymmetric_circle_grid, detect_circle_grid, CircleGridOptions, DetectError,
};
use collinear_io::TargetGeometry;
use collinear_sim::{render_board, BoardWarp, RayMap, RenderOptions};
use common::*;
use nalgebra::{Vector2, Vector3};

const COLS: u32 = 7;
const ROWS: u32 = 5;
const SPACING: f64 = 30.0;
const RADIUS: f64 = 8.0;
const BOARD: TargetGeometry = TargetGeometry::CircleGrid {
    cols: COLS,
    rows: ROWS,
    spacing: SPACING,
    radius: RADIUS,
};

/// Area centroid of each circle's projected outline (720-gon), in id order.
fn outline_centroids(
    camera: &collinear_camera::Camera,
    pose: &collinear_geom::transform::Rigid3,
) -> Vec<Vector2<f64>> {
    let mut out = Vec::new();
    for r in 0..ROWS {
        for c in 0..COLS {
            let centre = Vector3::new(f64::from(c) * SPACING, f64::from(r) * SPACING, 0.0);
            let poly: Vec<Vector2<f64>> = (0..720)
                .map(|k| {
                    let a = std::f64::consts::TAU * f64::from(k) / 720.0;
                    let p = centre + RADIUS * Vector3::new(a.cos(), a.sin(), 0.0);
                    camera.project(&pose.apply(&p)).unwrap()
                })
                .collect();
            let (mut area, mut cx, mut cy) = (0.0, 0.0, 0.0);
            for i in 0..poly.len() {
                let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
                let cross = p.x * q.y - q.x * p.y;
                area += cross;
                cx += (p.x + q.x) * cross;
                cy += (p.y + q.y) * cross;
            }
            out.push(Vector2::new(cx / (3.0 * area), cy / (3.0 * area)));
        }
    }
    out
}

fn run(name: &str, distort: bool, blur: f64, noise: f64, n: usize) -> (f64, f64) {
    let camera = if distort {
        distorted(640, 480, 520.0)
    } else {
        pinhole(640, 480, 520.0)
    };
    let rays = RayMap::new(&camera);
    let (mut s2_ellipse, mut s2_centre, mut count) = (0.0, 0.0, 0);
    for (k, view) in views(&camera, &BOARD, n, 40.0, true, 5).iter().enumerate() {
        let img = render_board(
            &BOARD,
            &BoardWarp::default(),
            &rays,
            &view.cam_from_board,
            &RenderOptions {
                supersample: 6,
                blur_sigma_px: blur,
                noise_sigma: noise,
                seed: k as u64,
                ..RenderOptions::default()
            },
        )
        .unwrap();
        let det = detect_circle_grid(&img, COLS, ROWS, &CircleGridOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("{name}: grid not found in view {k}"));
        // Symmetric grids are labelled by the view: compare with the truth or its reverse.
        let mut truth = view.truth.clone();
        let mut ellipse = outline_centroids(&camera, &view.cam_from_board);
        if (det.centres[0] - truth[0]).norm() > (det.centres[0] - truth[truth.len() - 1]).norm() {
            truth.reverse();
            ellipse.reverse();
        }
        let (re, _) = errors(&det.centres, &ellipse);
        let (rc, _) = errors(&det.centres, &truth);
        s2_ellipse += re * re * det.centres.len() as f64;
        s2_centre += rc * rc * det.centres.len() as f64;
        count += det.centres.len();
    }
    let re = (s2_ellipse / count as f64).sqrt();
    let rc = (s2_centre / count as f64).sqrt();
    eprintln!("{name}: RMS vs ellipse centroids {re:.4} px, vs projected centres {rc:.4} px");
    (re, rc)
}

/// The darkness centroid of an n x n supersampled, 8-bit rendering: coverage quantisation
/// averages out over the ~200 edge pixels of a circle; the bound 0.03 px leaves room for the
/// 90th-percentile light level's noise. Noise of 3 levels adds ~3 / 205 / sqrt(#pixels).
#[test]
fn rendered_circle_grids_are_located_to_hundredths_of_a_pixel() {
    let (re, _) = run("circles, clean", false, 0.0, 0.0, 2);
    assert!(re < 0.03, "{re}");
    let (re, _) = run("circles, blur 1.0, noise 3", false, 1.0, 3.0, 2);
    assert!(re < 0.05, "{re}");
    let (re, _) = run("circles, k1 = -0.2, blur 0.5", true, 0.5, 1.0, 2);
    assert!(re < 0.05, "{re}");
}

#[test]
fn circle_grid_absent_or_wrong_size_gives_none() {
    let camera = pinhole(640, 480, 520.0);
    let rays = RayMap::new(&camera);
    let p = pose(0.2, 0.2, 0.1, [0.0, 0.0, 600.0], (180.0, 120.0));
    let img = render_board(
        &BOARD,
        &BoardWarp::default(),
        &rays,
        &p,
        &RenderOptions::default(),
    )
    .unwrap();
    assert!(
        detect_circle_grid(&img, COLS, ROWS, &CircleGridOptions::default())
            .unwrap()
            .is_some()
    );
    for (c, r) in [(6, 5), (7, 4), (8, 5), (7, 6)] {
        assert!(
            detect_circle_grid(&img, c, r, &CircleGridOptions::default())
                .unwrap()
                .is_none(),
            "{c}x{r} reported in a 7x5 grid"
        );
    }
    let chess = TargetGeometry::Chessboard {
        cols: 7,
        rows: 5,
        square: 30.0,
    };
    let img = render_board(
        &chess,
        &BoardWarp::default(),
        &rays,
        &p,
        &RenderOptions::default(),
    )
    .unwrap();
    assert!(
        detect_circle_grid(&img, COLS, ROWS, &CircleGridOptions::default())
            .unwrap()
            .is_none()
    );
    let e = detect_circle_grid(
        &image::GrayImage::new(0, 3),
        7,
        5,
        &CircleGridOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, DetectError::InvalidInput(_)), "{e}");
}

/// OpenCV's classic asymmetric layout, 4 x 11, rendered here (collinear-sim draws symmetric
/// grids only): circle (row r, col c) at ((2c + r % 2) d, r d). 11 rows: one labelling fits.
#[test]
fn asymmetric_grids_are_found_and_labelled() {
    let (cols, rows, d, radius) = (4u32, 11u32, 15.0, 5.0);
    let camera = pinhole(640, 480, 520.0);
    let centre_of = |id: u32| {
        let (r, c) = (id / cols, id % cols);
        Vector3::new(f64::from(2 * c + r % 2) * d, f64::from(r) * d, 0.0)
    };
    for (roll_deg, tilt) in [(0.0f64, 0.3f64), (90.0, 0.5), (200.0, 0.2)] {
        let pose = pose(
            roll_deg.to_radians(),
            tilt,
            0.2,
            [5.0, 0.0, 500.0],
            (f64::from(2 * cols - 1) * d, f64::from(rows - 1) * d),
        );
        let board_from_cam = pose.inverse();
        let n = 4;
        let img = image::GrayImage::from_fn(640, 480, |x, y| {
            let mut sum = 0.0;
            for sy in 0..n {
                for sx in 0..n {
                    let u = f64::from(x) + (f64::from(sx) + 0.5) / f64::from(n) - 0.5;
                    let v = f64::from(y) + (f64::from(sy) + 0.5) / f64::from(n) - 0.5;
                    // The pinhole's own inverse (fx = fy = 520, principal point as in `pinhole`).
                    let ray = Vector3::new((u - 322.7) / 520.0, (v - 237.4) / 520.0, 1.0);
                    let dir = board_from_cam.rotation * ray;
                    let o = board_from_cam.translation;
                    let p = o + dir * (-o.z / dir.z);
                    let r0 = (p.y / d).round().clamp(0.0, f64::from(rows - 1)) as i64;
                    let dark = (r0 - 1..=r0 + 1)
                        .filter(|r| (0..i64::from(rows)).contains(r))
                        .any(|r| {
                            let c = ((p.x / d - (r % 2) as f64) / 2.0)
                                .round()
                                .clamp(0.0, f64::from(cols - 1));
                            let q = Vector3::new((2.0 * c + (r % 2) as f64) * d, r as f64 * d, 0.0);
                            (p - q).norm() < radius
                        });
                    sum += if dark { 25.0 } else { 230.0 };
                }
            }
            image::Luma([(sum / f64::from(n * n)).round() as u8])
        });
        let det = detect_asymmetric_circle_grid(&img, cols, rows, &CircleGridOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("roll {roll_deg}: asymmetric grid not found"));
        let truth: Vec<Vector2<f64>> = (0..cols * rows)
            .map(|id| {
                // Area centroid of the projected outline.
                let poly: Vec<Vector2<f64>> = (0..720)
                    .map(|k| {
                        let a = std::f64::consts::TAU * f64::from(k) / 720.0;
                        let p = centre_of(id) + radius * Vector3::new(a.cos(), a.sin(), 0.0);
                        camera.project(&pose.apply(&p)).unwrap()
                    })
                    .collect();
                let (mut area, mut cx, mut cy) = (0.0, 0.0, 0.0);
                for i in 0..poly.len() {
                    let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
                    let cross = p.x * q.y - q.x * p.y;
                    area += cross;
                    cx += (p.x + q.x) * cross;
                    cy += (p.y + q.y) * cross;
                }
                Vector2::new(cx / (3.0 * area), cy / (3.0 * area))
            })
            .collect();
        let (rms, max) = errors(&det.centres, &truth);
        eprintln!("asymmetric 4x11, roll {roll_deg}: RMS {rms:.4} max {max:.4} px");
        assert!(
            rms < 0.04 && max < 0.12,
            "roll {roll_deg}: rms {rms} max {max}"
        );
        // A symmetric search or another size finds nothing.
        assert!(
            detect_asymmetric_circle_grid(&img, rows, cols, &CircleGridOptions::default())
                .unwrap()
                .is_none()
        );
    }
}
