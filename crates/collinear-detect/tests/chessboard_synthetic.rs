//! Chessboard detection on boards rendered by collinear-sim, against their exact projections.
//!
//! Accuracy bounds. The renderer averages n x n samples per pixel, so each pixel an edge crosses
//! has its coverage quantised to 1/n^2 of its area; the edge's position in that pixel is off by
//! up to about 1/(2n) px (0.06 px at n = 8, 0.08 px at n = 6), pseudo-randomly from pixel to
//! pixel. The saddle fit averages some 20..50 edge pixels per corner, which brings the corner
//! error to a few hundredths of a pixel; 8-bit rounding (0.5 / 205 of a level step) and the
//! second-order asymmetry of perspective and distortion over the fit window add far less.
//! Grey noise sigma_n adds about sigma_n / (A sqrt(N)) px (contrast A = 205, N ~ 100 samples of
//! the window): 0.003 px per grey level. Bounds: clean (n = 8) RMS 0.03 px, max 0.08 px;
//! blurred or distorted (n = 6) RMS 0.04 px; noise 5 levels RMS 0.06 px; max 0.15 px throughout.
//! The ordering is checked by the same comparison: a permuted id would be off by a square.

mod common;

use collinear_detect::{detect_chessboard, ChessboardOptions, DetectError};
use collinear_io::TargetGeometry;
use collinear_sim::{render_board, BoardWarp, RayMap, RenderOptions};
use common::*;

const BOARD: TargetGeometry = TargetGeometry::Chessboard {
    cols: 9,
    rows: 6,
    square: 30.0,
};

fn rendered(
    rays: &RayMap,
    board: &TargetGeometry,
    pose: &collinear_geom::transform::Rigid3,
    supersample: u32,
    blur: f64,
    noise: f64,
    seed: u64,
) -> image::GrayImage {
    render_board(
        board,
        &BoardWarp::default(),
        rays,
        pose,
        &RenderOptions {
            supersample,
            blur_sigma_px: blur,
            noise_sigma: noise,
            seed,
            ..RenderOptions::default()
        },
    )
    .unwrap()
}

/// Detects the 9 x 6 board in `n` simulated views; returns (RMS, max) over all corners.
fn scenario(
    name: &str,
    distort: bool,
    supersample: u32,
    blur: f64,
    noise: f64,
    n: usize,
) -> (f64, f64) {
    let camera = if distort {
        distorted(640, 480, 520.0)
    } else {
        pinhole(640, 480, 520.0)
    };
    let rays = RayMap::new(&camera);
    let (mut sum2, mut count, mut worst) = (0.0, 0, 0.0f64);
    for (k, view) in views(&camera, &BOARD, n, 45.0, true, 11).iter().enumerate() {
        let img = rendered(
            &rays,
            &BOARD,
            &view.cam_from_board,
            supersample,
            blur,
            noise,
            k as u64,
        );
        let det = detect_chessboard(&img, 9, 6, &ChessboardOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("{name}: board not found in view {k}"));
        let (rms, max) = errors(&det.corners, &view.truth);
        sum2 += rms * rms * det.corners.len() as f64;
        count += det.corners.len();
        worst = worst.max(max);
    }
    let rms = (sum2 / count as f64).sqrt();
    eprintln!("{name}: {n} views, RMS {rms:.4} px, max {worst:.4} px");
    (rms, worst)
}

#[test]
fn clean_renders_are_located_to_hundredths_of_a_pixel() {
    let (rms, max) = scenario("clean, 8x8 supersampling", false, 8, 0.0, 0.0, 3);
    assert!(rms < 0.03 && max < 0.08, "rms {rms} max {max}");
}

#[test]
fn blur_keeps_sub_pixel_accuracy() {
    for blur in [0.7, 1.5] {
        let (rms, max) = scenario(&format!("blur {blur} px"), false, 6, blur, 0.0, 2);
        assert!(rms < 0.04 && max < 0.15, "blur {blur}: rms {rms} max {max}");
    }
}

#[test]
fn grey_noise_costs_little_accuracy() {
    for (blur, noise) in [(0.5, 2.0), (1.0, 5.0)] {
        let (rms, max) = scenario(
            &format!("blur {blur} px, noise {noise} levels"),
            false,
            6,
            blur,
            noise,
            2,
        );
        assert!(
            rms < 0.06 && max < 0.15,
            "noise {noise}: rms {rms} max {max}"
        );
    }
}

#[test]
fn strong_barrel_distortion_is_handled() {
    let (rms, max) = scenario("OpenCV k1 = -0.2, blur 0.5, noise 1", true, 6, 0.5, 1.0, 3);
    assert!(rms < 0.04 && max < 0.15, "rms {rms} max {max}");
}

/// Squares of 12..20 px in a 320 x 240 image (like OpenCV's chess1..7 test images): the fit
/// window shrinks with the squares, the accuracy barely.
#[test]
fn small_squares_in_a_small_image() {
    let camera = pinhole(320, 240, 260.0);
    let rays = RayMap::new(&camera);
    let board = TargetGeometry::Chessboard {
        cols: 7,
        rows: 5,
        square: 30.0,
    };
    let mut worst_rms: f64 = 0.0;
    for (k, view) in views(&camera, &board, 3, 35.0, true, 2).iter().enumerate() {
        let img = rendered(&rays, &board, &view.cam_from_board, 6, 0.7, 1.0, k as u64);
        let det = detect_chessboard(&img, 7, 5, &ChessboardOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("small squares: view {k} not found"));
        let step = (view.truth[1] - view.truth[0]).norm();
        let (rms, max) = errors(&det.corners, &view.truth);
        eprintln!("small squares ({step:.1} px): view {k} RMS {rms:.4} max {max:.4}");
        worst_rms = worst_rms.max(rms);
        assert!(max < 0.15, "view {k}: max {max}");
    }
    assert!(worst_rms < 0.05, "{worst_rms}");
}

/// 9 + 6 is odd, so the dark-square rule fixes the start corner on the board: the labels follow
/// the board through any roll. For an 8 x 6 board (8 + 6 even) both ends look alike and a 180
/// degree roll moves id 0 to the corner nearest the image's top-left.
#[test]
fn rolled_boards_keep_their_labels() {
    let camera = pinhole(640, 480, 520.0);
    let rays = RayMap::new(&camera);
    for roll_deg in [0.0f64, 90.0, 180.0, -135.0] {
        let p = pose(
            roll_deg.to_radians(),
            0.2,
            -0.3,
            [10.0, -5.0, 600.0],
            (240.0, 150.0),
        );
        let img = rendered(&rays, &BOARD, &p, 4, 0.5, 1.0, 1);
        let det = detect_chessboard(&img, 9, 6, &ChessboardOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("roll {roll_deg}: not found"));
        let truth = project_board(&camera, &p, 9, 6, 30.0);
        let (rms, max) = errors(&det.corners, &truth);
        eprintln!("roll {roll_deg} deg: RMS {rms:.4} max {max:.4}");
        assert!(
            rms < 0.05 && max < 0.15,
            "roll {roll_deg}: rms {rms} max {max}"
        );
    }
    let even = TargetGeometry::Chessboard {
        cols: 8,
        rows: 6,
        square: 30.0,
    };
    for roll_deg in [0.0f64, 180.0] {
        let p = pose(
            roll_deg.to_radians(),
            0.1,
            0.2,
            [0.0, 0.0, 600.0],
            (210.0, 150.0),
        );
        let img = rendered(&rays, &even, &p, 4, 0.5, 0.0, 1);
        let det = detect_chessboard(&img, 8, 6, &ChessboardOptions::default())
            .unwrap()
            .expect("8x6 board");
        let mut truth = project_board(&camera, &p, 8, 6, 30.0);
        if truth[0].norm() > truth[47].norm() {
            truth.reverse();
        }
        let (rms, _) = errors(&det.corners, &truth);
        assert!(rms < 0.05, "8x6 roll {roll_deg}: rms {rms}");
        assert!(det.corners[0].norm() < det.corners[47].norm());
    }
}

#[test]
fn boards_touching_the_image_border_are_found_without_panics() {
    let camera = pinhole(640, 480, 520.0);
    let rays = RayMap::new(&camera);
    // Corner 0 about 5 px from the left and top borders; the outer squares leave the image.
    for (u0, v0) in [(5.0, 5.0), (634.0, 474.0), (4.0, 470.0)] {
        let mut p = pose(0.0, 0.05, -0.05, [0.0, 0.0, 600.0], (240.0, 150.0));
        let truth0 = project_board(&camera, &p, 9, 6, 30.0);
        let (lo, hi) = truth0.iter().fold(
            (
                nalgebra::Vector2::repeat(f64::INFINITY),
                nalgebra::Vector2::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), q| (lo.inf(q), hi.sup(q)),
        );
        // Shift the board (in the camera frame, approximately in pixels * Z / f) towards the corner.
        let du = if u0 < 320.0 { u0 - lo.x } else { u0 - hi.x };
        let dv = if v0 < 240.0 { v0 - lo.y } else { v0 - hi.y };
        p.translation.x += du * p.translation.z / 520.0;
        p.translation.y += dv * p.translation.z / 520.0;
        let truth = project_board(&camera, &p, 9, 6, 30.0);
        let img = rendered(&rays, &BOARD, &p, 4, 0.5, 0.0, 2);
        let det = detect_chessboard(&img, 9, 6, &ChessboardOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("board at the border ({u0}, {v0}) not found"));
        let (rms, max) = errors(&det.corners, &truth);
        eprintln!("border ({u0}, {v0}): RMS {rms:.4} max {max:.4}");
        assert!(
            rms < 0.06 && max < 0.2,
            "border ({u0}, {v0}): rms {rms} max {max}"
        );
    }
}

#[test]
fn no_false_boards() {
    let camera = pinhole(640, 480, 520.0);
    let rays = RayMap::new(&camera);
    let p = pose(0.3, 0.2, 0.1, [0.0, 0.0, 600.0], (240.0, 150.0));
    let board = rendered(&rays, &BOARD, &p, 4, 0.5, 1.0, 3);
    // A window of a larger board, or a larger board than the image holds, is not the board.
    for (c, r) in [(8, 6), (9, 5), (7, 4), (10, 6), (9, 7)] {
        let det = detect_chessboard(&board, c, r, &ChessboardOptions::default()).unwrap();
        assert!(det.is_none(), "a {c}x{r} board reported in a 9x6 image");
    }
    // A circle grid, a noise field and a flat image hold no chessboard.
    let circles = TargetGeometry::CircleGrid {
        cols: 9,
        rows: 6,
        spacing: 30.0,
        radius: 8.0,
    };
    let img = rendered(&rays, &circles, &p, 4, 0.5, 1.0, 3);
    assert!(detect_chessboard(&img, 9, 6, &ChessboardOptions::default())
        .unwrap()
        .is_none());
    let noise = image::GrayImage::from_fn(320, 240, |x, y| {
        image::Luma([((x.wrapping_mul(2_654_435_761) ^ y.wrapping_mul(40_503)) % 251) as u8])
    });
    assert!(
        detect_chessboard(&noise, 9, 6, &ChessboardOptions::default())
            .unwrap()
            .is_none()
    );
    let flat = image::GrayImage::from_pixel(64, 48, image::Luma([128]));
    assert!(
        detect_chessboard(&flat, 9, 6, &ChessboardOptions::default())
            .unwrap()
            .is_none()
    );
    let tiny = image::GrayImage::from_pixel(1, 1, image::Luma([0]));
    assert!(
        detect_chessboard(&tiny, 2, 2, &ChessboardOptions::default())
            .unwrap()
            .is_none()
    );
}

#[test]
fn bad_input_is_a_typed_error() {
    let empty = image::GrayImage::new(0, 0);
    let e = detect_chessboard(&empty, 9, 6, &ChessboardOptions::default()).unwrap_err();
    assert!(matches!(e, DetectError::InvalidInput(_)), "{e}");
    assert!(e.to_string().contains("empty"), "{e}");
    let img = image::GrayImage::new(10, 10);
    assert!(matches!(
        detect_chessboard(&img, 1, 6, &ChessboardOptions::default()),
        Err(DetectError::InvalidInput(_))
    ));
    let bad = ChessboardOptions {
        detection_scales_px: vec![],
        ..ChessboardOptions::default()
    };
    assert!(matches!(
        detect_chessboard(&img, 9, 6, &bad),
        Err(DetectError::InvalidInput(_))
    ));
}

#[test]
fn detections_become_observations_in_id_order() {
    let camera = pinhole(640, 480, 520.0);
    let rays = RayMap::new(&camera);
    let p = pose(0.0, 0.1, 0.1, [0.0, 0.0, 600.0], (240.0, 150.0));
    let img = rendered(&rays, &BOARD, &p, 4, 0.5, 0.0, 4);
    let det = detect_chessboard(&img, 9, 6, &ChessboardOptions::default())
        .unwrap()
        .unwrap();
    let obs = det.to_observations("left01.png", 0, Some(0.1));
    assert_eq!(obs.name, "left01.png");
    assert_eq!(obs.camera, 0);
    assert_eq!(obs.points.len(), 54);
    for (k, (o, c)) in obs.points.iter().zip(&det.corners).enumerate() {
        assert_eq!(o.id, k as u32);
        assert_eq!((o.u, o.v, o.sigma_px), (c.x, c.y, Some(0.1)));
    }
}

/// Tiny, thin and textured images through every detector: answers, never panics.
#[test]
fn tiny_and_odd_images_do_not_panic() {
    use collinear_detect::{detect_asymmetric_circle_grid, detect_circle_grid, CircleGridOptions};
    for (w, h) in [
        (1, 1),
        (2, 3),
        (3, 2),
        (5, 5),
        (1, 40),
        (40, 1),
        (17, 9),
        (64, 48),
    ] {
        for pattern in 0..3u32 {
            let img = image::GrayImage::from_fn(w, h, |x, y| {
                let v = match pattern {
                    0 => (x * 37 + y * 91) % 256,
                    1 => ((x / 3 + y / 3) % 2) * 255,
                    _ => u32::from(x % 7 < 3) * 200 + 20,
                };
                image::Luma([v as u8])
            });
            for (c, r) in [(2, 2), (3, 2), (9, 6)] {
                let _ = detect_chessboard(&img, c, r, &ChessboardOptions::default()).unwrap();
                let _ = detect_circle_grid(&img, c, r, &CircleGridOptions::default()).unwrap();
                let _ = detect_asymmetric_circle_grid(&img, c, r, &CircleGridOptions::default())
                    .unwrap();
            }
        }
    }
}
