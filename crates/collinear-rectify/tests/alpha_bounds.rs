//! The alpha rule at its two ends, on simulated cameras with strong distortion and on the
//! cameras of OpenCV's stereo sample: alpha 0 leaves no invalid (unmapped) pixel in either
//! rectified image, alpha 1 keeps every source pixel inside the rectified image.
//!
//! Black pixels in `collinear rectify`'s output of left01/right01 are not unmapped pixels:
//! those two JPEGs hold value-0 pixels themselves (row 0 of left01 around x 330-345, row
//! 479 of right01 around x 295-305), which the maps sample. Hence the white-image check
//! below, which separates "unmapped" from "dark content".
// The real cameras' values are copied verbatim from a calibration's rig.json.
#![allow(clippy::excessive_precision)]

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_geom::rotation::angle_axis_to_matrix;
use collinear_geom::Rigid3;
use collinear_rectify::{
    optimal_new_camera_with, remap, stereo_rectify, NewCameraOptions, UndistortMap,
};
use image::{DynamicImage, GrayImage, Luma};
use nalgebra::{Matrix3, Vector2, Vector3};

const VGA: ImageSize = ImageSize {
    width: 640,
    height: 480,
};

fn opencv(params: &[f64]) -> Camera {
    let terms = OpenCvTerms::from_num_coeffs(params.len() - 4).unwrap();
    Camera::new(LensModel::OpenCv(terms), params.to_vec(), VGA).unwrap()
}

/// The cameras and `right_from_left` of OpenCV's stereo sample, from
/// `target/release/collinear calibrate --rig left,right --target chessboard:9x6:1
/// ../shared/data/opencv_chessboard_stereo/{left,right}*.jpg -o /tmp/rig` (rig.json: the
/// right camera's `cam_from_rig`, the left one's being the identity; units: squares).
fn sample_rig() -> (Camera, Camera, Rigid3) {
    let left = opencv(&[
        534.5162738032056,
        534.536251926073,
        342.04946870940887,
        235.09061180405268,
        -0.28983098966197596,
        0.10463739141303467,
        0.0012651177052191516,
        0.00011775868560402919,
    ]);
    let right = opencv(&[
        537.7576858018073,
        537.1950288659527,
        326.62083078170497,
        249.60504692927722,
        -0.28748145115515106,
        0.10393557781257078,
        -0.0002468871137950608,
        0.000668370890015551,
    ]);
    let rig = Rigid3::new(
        angle_axis_to_matrix(&Vector3::new(
            0.005976095207569695,
            0.004718797012198345,
            -0.0034711068769773625,
        )),
        Vector3::new(
            -3.3265102171390972,
            0.037858516165283275,
            -0.007482285006344801,
        ),
    );
    (left, right, rig)
}

/// A simulated wide pair with strong barrel distortion (the image corners undistort to
/// about 1.4 times their distorted radius) and decentred principal points, 5.5 degrees of
/// relative rotation; `vertical` puts the baseline along y.
fn strong_rig(vertical: bool) -> (Camera, Camera, Rigid3) {
    let left = opencv(&[
        500.0, 502.0, 331.0, 228.0, -0.42, 0.2, 0.002, -0.0015, -0.04,
    ]);
    let right = opencv(&[
        497.0, 495.0, 309.0, 251.0, -0.39, 0.17, -0.001, 0.002, -0.03,
    ]);
    let t = if vertical {
        Vector3::new(0.01, 0.12, -0.006)
    } else {
        Vector3::new(-0.12, 0.008, 0.005)
    };
    let r = angle_axis_to_matrix(&Vector3::new(0.05, -0.08, 0.03));
    (left, right, Rigid3::new(r, t))
}

/// The rigs under test, named for the messages.
fn rigs() -> Vec<(&'static str, (Camera, Camera, Rigid3))> {
    vec![
        ("opencv sample", sample_rig()),
        ("strong, horizontal", strong_rig(false)),
        ("strong, vertical", strong_rig(true)),
    ]
}

/// Every source pixel centre of `cam` on the border, plus an interior grid (the border is
/// enough, since the lens map is a homeomorphism, but the check should not rely on it).
fn source_pixels(cam: &Camera) -> Vec<Vector2<f64>> {
    let (w, h) = (cam.image_size.width, cam.image_size.height);
    let mut px = Vec::new();
    for u in 0..w {
        px.push(Vector2::new(f64::from(u), 0.0));
        px.push(Vector2::new(f64::from(u), f64::from(h - 1)));
    }
    for v in 0..h {
        px.push(Vector2::new(0.0, f64::from(v)));
        px.push(Vector2::new(f64::from(w - 1), f64::from(v)));
    }
    for v in (0..h).step_by(16) {
        for u in (0..w).step_by(16) {
            px.push(Vector2::new(f64::from(u), f64::from(v)));
        }
    }
    px
}

/// Largest distance (px) by which a source pixel centre of `cam`, seen by `rectified`
/// through `rectified_from_cam`, falls outside the rectified pixel-centre rectangle
/// [0, W-1] x [0, H-1] (0 when all are inside), and the smallest distance of any of them
/// to that rectangle's border (how tight the alpha-1 camera is).
fn outside_and_slack(
    cam: &Camera,
    rectified: &Camera,
    rectified_from_cam: &Matrix3<f64>,
) -> (f64, f64) {
    let (w, h) = (
        f64::from(rectified.image_size.width) - 1.0,
        f64::from(rectified.image_size.height) - 1.0,
    );
    let (mut outside, mut slack) = (0.0_f64, f64::INFINITY);
    for px in source_pixels(cam) {
        let q = rectified
            .project(&(rectified_from_cam * cam.unproject(&px).unwrap()))
            .unwrap();
        let margin = q.x.min(w - q.x).min(q.y).min(h - q.y);
        outside = outside.max(-margin);
        slack = slack.min(margin.abs());
    }
    (outside, slack)
}

/// Remapping an all-white image: every output pixel must be white; an unmapped pixel
/// would be black. Bilinear weights of one constant sum to it up to f32 rounding, far below
/// the 0.5 that would change the rounded u8.
fn assert_remap_is_white(map: &UndistortMap, what: &str) {
    let s = map.source_size();
    let white = DynamicImage::ImageLuma8(GrayImage::from_pixel(s.width, s.height, Luma([255])));
    let out = remap(&white, map).unwrap().into_luma8();
    let dark = out.pixels().filter(|p| p.0[0] != 255).count();
    assert_eq!(dark, 0, "{what}: {dark} non-white pixels");
}

/// Alpha 0: the maps of both rectified cameras are valid at every pixel. The maps mark a
/// pixel invalid when its source lies beyond the half-pixel border of the source image;
/// the rule bounds the rectified image by the source's pixel-centre rectangle, so it has
/// half a pixel of margin against the f32 rounding (4e-5 px) and the bulge of the
/// undistorted edge between border samples one pixel apart (~1e-3 px here).
#[test]
fn stereo_alpha_zero_leaves_no_invalid_pixel() {
    for (name, (left, right, right_from_left)) in rigs() {
        let s = stereo_rectify(&left, &right, &right_from_left, 0.0).unwrap();
        let (map_l, map_r) = s.maps(&left, &right).unwrap();
        for (which, map) in [("left", &map_l), ("right", &map_r)] {
            assert_eq!(map.num_invalid(), 0, "{name}, {which}");
            assert_remap_is_white(map, &format!("{name}, {which}"));
        }
    }
}

/// Alpha 1: every source pixel of both cameras lands inside its rectified image (1e-6 px:
/// the rule maps the outermost border sample exactly onto the border, up to the rounding of
/// the unprojection, ~1e-9 px), and the shared focal length is the largest that does so
/// (some source pixel touches the border within 1e-6 px).
#[test]
fn stereo_alpha_one_keeps_every_source_pixel() {
    for (name, (left, right, right_from_left)) in rigs() {
        let s = stereo_rectify(&left, &right, &right_from_left, 1.0).unwrap();
        let (out_l, slack_l) = outside_and_slack(&left, &s.left_camera, &s.left_rect_from_left);
        let (out_r, slack_r) = outside_and_slack(&right, &s.right_camera, &s.right_rect_from_right);
        assert!(out_l < 1e-6 && out_r < 1e-6, "{name}: {out_l:e}, {out_r:e}");
        assert!(slack_l.min(slack_r) < 1e-6, "{name}: not tight");
    }
}

/// The single-camera rule under the same tests, with and without a rotation of the rays
/// (each rig's left rectifying rotation): alpha 0 has no invalid pixel, alpha 1 keeps every
/// source pixel and is tight.
#[test]
fn single_camera_alpha_zero_and_one() {
    for (name, (left, right, right_from_left)) in rigs() {
        let rotation = stereo_rectify(&left, &right, &right_from_left, 0.0)
            .unwrap()
            .left_rect_from_left;
        for cam in [&left, &right] {
            for r in [None, Some(rotation)] {
                let options = NewCameraOptions {
                    rectified_from_distorted: r,
                    samples_per_edge: None,
                };
                let what = format!("{name}, {}, rotated: {}", cam.model.name(), r.is_some());
                let new0 = optimal_new_camera_with(cam, 0.0, VGA, &options).unwrap();
                let map = UndistortMap::new(cam, &new0, r.as_ref()).unwrap();
                assert_eq!(map.num_invalid(), 0, "{what}");
                assert_remap_is_white(&map, &what);
                let new1 = optimal_new_camera_with(cam, 1.0, VGA, &options).unwrap();
                let (outside, slack) =
                    outside_and_slack(cam, &new1, &r.unwrap_or_else(Matrix3::identity));
                assert!(outside < 1e-6, "{what}: {outside:e}");
                assert!(slack < 1e-6, "{what}: not tight ({slack:e})");
            }
        }
    }
}

/// The zero-invalid checks above can fail: a bound taken before the rays are rotated (the
/// rectifying rotation of the strong rig, 4 degrees) leaves unmapped pixels, and so does
/// one from the four corners alone (the barrel edges bulge inwards between them).
#[test]
fn looser_bounds_leave_invalid_pixels() {
    let (left, right, right_from_left) = strong_rig(false);
    let rotation = stereo_rectify(&left, &right, &right_from_left, 0.0)
        .unwrap()
        .left_rect_from_left;
    let options = |samples| NewCameraOptions {
        rectified_from_distorted: None,
        samples_per_edge: samples,
    };
    let unrotated = optimal_new_camera_with(&left, 0.0, VGA, &options(None)).unwrap();
    let map = UndistortMap::new(&left, &unrotated, Some(&rotation)).unwrap();
    let corners = optimal_new_camera_with(&left, 0.0, VGA, &options(Some(2))).unwrap();
    let map2 = UndistortMap::new(&left, &corners, None).unwrap();
    println!(
        "bound before the rotation: {} invalid pixels; corners only: {}",
        map.num_invalid(),
        map2.num_invalid()
    );
    assert!(map.num_invalid() > 100 && map2.num_invalid() > 100);
}
