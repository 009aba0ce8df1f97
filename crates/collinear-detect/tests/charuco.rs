//! ChArUco detection on rendered boards (known truth) and on OpenCV's tutorial images.

mod common;

use collinear_detect::{
    aruco_dictionary, detect_aruco_markers, detect_charuco, detect_target, load_gray, ArucoOptions,
    CharucoOptions, CharucoSpec,
};
use collinear_geom::homography::{apply_homography, estimate_homography};
use collinear_io::parse_target_spec;
use collinear_sim::{render_coded_board, BoardWarp, MarkerCodes, RayMap, RenderOptions};
use common::{distorted, errors, pinhole, views};

/// The target of a planar board: `detect_target` reads only its geometry.
fn field_of(geometry: &collinear_io::TargetGeometry) -> collinear_io::TargetField {
    collinear_io::TargetField {
        units: "mm".into(),
        geometry: geometry.clone(),
        points: Vec::new(),
        scale_bars: Vec::new(),
    }
}
use nalgebra::Vector2;

const SPEC: &str = "charuco:5x7:40mm:20mm:DICT_6X6_250";

fn codes() -> MarkerCodes {
    let d = aruco_dictionary("DICT_6X6_250").unwrap();
    MarkerCodes {
        bits_per_side: d.bits_per_side,
        codes: d.codes,
    }
}

/// Tilted, rolled views through a pinhole and a strongly distorting lens, blurred and noisy:
/// every inner corner in view is found with its own id, to a few hundredths of a pixel. With
/// 2 grey levels of noise on a ~200-level edge and a ~10 px fit window the saddle's noise is
/// ~0.01 px; the rest is the 6 x 6 supersampling of the renderer (<= 0.02 px) and perspective
/// over the window.
#[test]
fn rendered_charuco_corners_are_found_with_their_ids_to_hundredths_of_a_pixel() {
    let (geometry, _) = parse_target_spec(SPEC).unwrap();
    let codes = codes();
    for (camera, seed) in [
        (pinhole(640, 480, 560.0), 3),
        (distorted(640, 480, 560.0), 4),
    ] {
        let rays = RayMap::new(&camera);
        // Views with the whole board inside the image (the truth lists only points in view).
        let whole: Vec<_> = views(&camera, &geometry, 4, 45.0, true, seed)
            .into_iter()
            .filter(|v| v.truth.len() == 24)
            .collect();
        assert!(whole.len() >= 2);
        for (k, view) in whole.iter().enumerate() {
            let options = RenderOptions {
                supersample: 6,
                blur_sigma_px: 0.8,
                noise_sigma: 2.0,
                seed: k as u64,
                ..RenderOptions::default()
            };
            let image = render_coded_board(
                &geometry,
                Some(&codes),
                &BoardWarp::default(),
                &rays,
                &view.cam_from_board,
                &options,
            )
            .unwrap();
            let found = detect_target(&image, &field_of(&geometry))
                .unwrap()
                .expect("board found");
            // Markers of under ~2.5 px per bit (the far side of a tilted view) may not decode;
            // their corners grow from the measured ones, so every corner in view is found.
            assert_eq!(found.ids, (0..24).collect::<Vec<u32>>(), "view {k}");
            let truth: Vec<Vector2<f64>> = found
                .ids
                .iter()
                .map(|&id| view.truth[id as usize])
                .collect();
            let (rms, max) = errors(&found.pixels, &truth);
            assert!(rms < 0.06 && max < 0.2, "view {k}: rms {rms} max {max}");
        }
    }
}

/// Half the board hidden: the visible corners keep their ids (coded targets work in part).
#[test]
fn a_partly_covered_charuco_board_gives_the_visible_corners() {
    let (geometry, _) = parse_target_spec(SPEC).unwrap();
    let camera = pinhole(640, 480, 560.0);
    let rays = RayMap::new(&camera);
    let view = &views(&camera, &geometry, 1, 20.0, false, 9)[0];
    let mut image = render_coded_board(
        &geometry,
        Some(&codes()),
        &BoardWarp::default(),
        &rays,
        &view.cam_from_board,
        &RenderOptions::default(),
    )
    .unwrap();
    // Cover everything right of corner 1's column midway to corner 2 with mid grey.
    let cut = 0.5 * (view.truth[1].x + view.truth[2].x);
    for (x, _, p) in image.enumerate_pixels_mut() {
        if f64::from(x) > cut {
            p[0] = 110;
        }
    }
    let found = detect_target(&image, &field_of(&geometry))
        .unwrap()
        .expect("part of the board");
    assert!(found.ids.len() >= 8, "{:?}", found.ids);
    for (id, p) in found.ids.iter().zip(&found.pixels) {
        assert!(id % 4 <= 1, "corner {id} is under the cover");
        assert!((p - view.truth[*id as usize]).norm() < 0.1, "corner {id}");
    }
}

#[test]
fn blank_images_and_bad_boards_are_not_found_or_input_errors() {
    let blank = image::GrayImage::from_pixel(200, 100, image::Luma([128]));
    let spec = CharucoSpec {
        squares_x: 5,
        squares_y: 7,
        square: 40.0,
        marker: 20.0,
        dictionary: "DICT_6X6_250".into(),
    };
    assert_eq!(
        detect_charuco(&blank, &spec, &CharucoOptions::default()).unwrap(),
        None
    );
    let too_many = CharucoSpec {
        squares_x: 20,
        squares_y: 20,
        dictionary: "DICT_4X4_50".into(),
        ..spec.clone()
    };
    assert!(detect_charuco(&blank, &too_many, &CharucoOptions::default()).is_err());
    let unknown = CharucoSpec {
        dictionary: "DICT_3X3_9".into(),
        ..spec
    };
    assert!(detect_charuco(&blank, &unknown, &CharucoOptions::default()).is_err());
}

fn tutorial_images() -> Option<Vec<std::path::PathBuf>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/opencv_contrib_charuco_omni/modules/aruco/tutorials/aruco_calibration/images");
    let images: Vec<_> = (0..4).map(|k| dir.join(format!("img_0{k}.jpg"))).collect();
    if images.iter().all(|p| p.exists()) {
        Some(images)
    } else {
        eprintln!(
            "skipping: OpenCV's ChArUco tutorial images are not in {}",
            dir.display()
        );
        None
    }
}

/// OpenCV's calibration tutorial images (5x7 squares, 40/20 mm, DICT_6X6_250): OpenCV 4.12's
/// CharucoDetector finds all 17 markers and all 24 corners in each. So must we, and the corners
/// must be a consistent board: a homography through all of them (this lens distorts mildly)
/// leaves residuals of about a pixel at most, and none of a square.
#[test]
fn opencv_tutorial_charuco_images_give_all_markers_and_corners() {
    let Some(images) = tutorial_images() else {
        return;
    };
    let (geometry, _) = parse_target_spec(SPEC).unwrap();
    let dictionary = aruco_dictionary("DICT_6X6_250").unwrap();
    for path in images {
        let image = load_gray(&path).unwrap();
        let markers = detect_aruco_markers(&image, &dictionary, &ArucoOptions::default()).unwrap();
        let mut ids: Vec<u32> = markers.iter().map(|m| m.id).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..17).collect::<Vec<u32>>(), "{}", path.display());
        let found = detect_target(&image, &field_of(&geometry))
            .unwrap()
            .expect("board");
        assert_eq!(
            found.ids,
            (0..24).collect::<Vec<u32>>(),
            "{}",
            path.display()
        );
        let board: Vec<Vector2<f64>> = found
            .ids
            .iter()
            .map(|&id| Vector2::new(f64::from(id % 4), f64::from(id / 4)))
            .collect();
        let h = estimate_homography(&board, &found.pixels).unwrap();
        let worst = board
            .iter()
            .zip(&found.pixels)
            .map(|(b, p)| (apply_homography(&h, b).unwrap() - p).norm())
            .fold(0.0, f64::max);
        assert!(
            worst < 2.0,
            "{}: homography residual {worst}",
            path.display()
        );
    }
}

/// Only marker 0 readable (every other marker printed solid black): the corners around it are
/// measured from it and the rest of the board grows from them, every corner with its own id.
#[test]
fn one_readable_marker_gives_the_whole_board_by_growth() {
    let (geometry, _) = parse_target_spec(SPEC).unwrap();
    let camera = pinhole(640, 480, 560.0);
    let rays = RayMap::new(&camera);
    let view = views(&camera, &geometry, 3, 35.0, true, 21)
        .into_iter()
        .find(|v| v.truth.len() == 24)
        .unwrap();
    let mut codes = codes();
    for c in codes.codes.iter_mut().skip(1) {
        *c = 0;
    }
    let options = RenderOptions {
        blur_sigma_px: 0.7,
        noise_sigma: 2.0,
        ..RenderOptions::default()
    };
    let image = render_coded_board(
        &geometry,
        Some(&codes),
        &BoardWarp::default(),
        &rays,
        &view.cam_from_board,
        &options,
    )
    .unwrap();
    let dictionary = aruco_dictionary("DICT_6X6_250").unwrap();
    let markers = detect_aruco_markers(&image, &dictionary, &ArucoOptions::default()).unwrap();
    assert_eq!(markers.iter().map(|m| m.id).collect::<Vec<_>>(), vec![0]);
    let found = detect_target(&image, &field_of(&geometry))
        .unwrap()
        .expect("board");
    assert_eq!(found.ids, (0..24).collect::<Vec<u32>>());
    let (rms, max) = errors(&found.pixels, &view.truth);
    assert!(rms < 0.05 && max < 0.15, "rms {rms} max {max}");
    let spec = CharucoSpec::from_geometry(&geometry).unwrap();
    let no_growth = CharucoOptions {
        grow: false,
        ..CharucoOptions::default()
    };
    // Without growth only marker 0's two corners: fewer than the 4 a detection needs.
    assert_eq!(detect_charuco(&image, &spec, &no_growth).unwrap(), None);
}
