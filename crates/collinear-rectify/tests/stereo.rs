//! Stereo rectification on a simulated pair.
// The sample camera's values are copied verbatim from OpenCV's left_intrinsics.yml.
#![allow(clippy::excessive_precision)]

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_geom::rotation::angle_axis_to_matrix;
use collinear_geom::Rigid3;
use collinear_rectify::{
    latlon_range, stereo_rectify, stereo_rotations, RectifyError, UndistortMap, View,
    ViewProjection,
};
use nalgebra::{Vector2, Vector3, Vector4};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const VGA: ImageSize = ImageSize {
    width: 640,
    height: 480,
};

fn opencv5(params: [f64; 9]) -> Camera {
    let terms = OpenCvTerms::from_num_coeffs(5).unwrap();
    Camera::new(LensModel::OpenCv(terms), params.to_vec(), VGA).unwrap()
}

fn pair() -> (Camera, Camera) {
    let left = opencv5([
        535.91573396163199,
        535.91573396163199,
        342.28315473308373,
        235.57082909788173,
        -0.26637260909660682,
        -0.038588898922304653,
        0.0017831947042852964,
        -0.00028122100441115472,
        0.23839153080878486,
    ]);
    let right = opencv5([
        530.1, 531.7, 330.2, 244.9, -0.17, -0.11, 0.0004, -0.0002, 0.05,
    ]);
    (left, right)
}

fn rig(t: Vector3<f64>) -> Rigid3 {
    Rigid3::new(angle_axis_to_matrix(&Vector3::new(0.02, -0.03, 0.01)), t)
}

#[test]
fn corresponding_points_share_a_row_and_q_recovers_depth() {
    let (left, right) = pair();
    let mut rng = StdRng::seed_from_u64(5);
    for (t, vertical) in [
        (Vector3::new(-0.12, 0.004, 0.002), false),
        (Vector3::new(0.003, 0.1, -0.004), true),
    ] {
        let right_from_left = rig(t);
        for alpha in [0.0, 1.0] {
            let s = stereo_rectify(&left, &right, &right_from_left, alpha).unwrap();
            assert_eq!(s.vertical, vertical);
            let (along, across) = if vertical { (1, 0) } else { (0, 1) };
            let b = s.right_rect_from_left_rect.translation;
            assert!(b[across].abs() < 1e-12 && b.z.abs() < 1e-12, "{b:?}");
            assert!((b.norm() - t.norm()).abs() < 1e-12);
            for _ in 0..200 {
                let p_left = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.8..0.8),
                    rng.random_range(1.0..4.0),
                );
                let p_right = right_from_left.apply(&p_left);
                let q_left = s.left_rect_from_left * p_left;
                let q_right = s.right_rect_from_right * p_right;
                // Both rectified frames are parallel and offset by the baseline.
                assert!((s.right_rect_from_left_rect.apply(&q_left) - q_right).norm() < 1e-12);
                let ul = s.left_camera.project(&q_left).unwrap();
                let ur = s.right_camera.project(&q_right).unwrap();
                assert!((ul[across] - ur[across]).abs() < 1e-6, "{ul:?} {ur:?}");
                let d = ul[along] - ur[along];
                let h = s.disparity_to_depth * Vector4::new(ul.x, ul.y, d, 1.0);
                let x = h.xyz() / h.w;
                assert!(
                    (x - q_left).norm() < 1e-9 * q_left.norm(),
                    "{x:?} vs {q_left:?}"
                );
            }
        }
    }
}

/// Reference: OpenCV 4.12 `cv2.stereoRectify(K1, d1, K2, d2, (640, 480), R, T, flags=0,
/// alpha=0)` for this pair (R = Rodrigues(0.02, -0.03, 0.01), T = (-0.12, 0.004, 0.002)).
#[test]
fn rotations_match_opencv() {
    let (left, right) = pair();
    let s = stereo_rectify(&left, &right, &rig(Vector3::new(-0.12, 0.004, 0.002)), 0.0).unwrap();
    let r1 = [
        0.9979824488950717,
        -0.04392289722812228,
        -0.04584551010168239,
        0.0434523984271048,
        0.9989926073968717,
        -0.01120979202893437,
        0.04629169221715482,
        0.00919507832960821,
        0.998885643988432,
    ];
    let r2 = [
        0.9993062780989564,
        -0.03331020926996608,
        -0.0166551046349833,
        0.03347851113839374,
        0.9993901015891401,
        0.00993046512529305,
        0.01631416084166212,
        -0.0104811642501815,
        0.9998119790000484,
    ];
    for (m, want) in [(s.left_rect_from_left, r1), (s.right_rect_from_right, r2)] {
        for (i, w) in want.iter().enumerate() {
            // nalgebra indexes column-major; the reference is row-major.
            assert!((m[(i / 3, i % 3)] - w).abs() < 1e-12, "{m} vs {want:?}");
        }
    }
}

#[test]
fn alpha_zero_maps_are_fully_valid_and_alpha_one_keeps_the_corners() {
    let (left, right) = pair();
    let right_from_left = rig(Vector3::new(-0.12, 0.004, 0.002));
    let s0 = stereo_rectify(&left, &right, &right_from_left, 0.0).unwrap();
    let s1 = stereo_rectify(&left, &right, &right_from_left, 1.0).unwrap();
    assert!(s1.left_camera.params[0] < s0.left_camera.params[0]);
    let views = [
        (
            &left,
            &s0.left_camera,
            &s0.left_rect_from_left,
            &s1.left_camera,
            &s1.left_rect_from_left,
        ),
        (
            &right,
            &s0.right_camera,
            &s0.right_rect_from_right,
            &s1.right_camera,
            &s1.right_rect_from_right,
        ),
    ];
    for (cam, new0, r0, new1, r1) in views {
        let map = UndistortMap::new(cam, new0, Some(r0)).unwrap();
        assert_eq!(map.num_invalid(), 0);
        for (u, v) in [
            (0.0, 0.0),
            (639.0, 0.0),
            (0.0, 479.0),
            (639.0, 479.0),
            (319.5, 0.0),
            (0.0, 239.5),
        ] {
            let ray = r1 * cam.unproject(&Vector2::new(u, v)).unwrap();
            let q = new1.project(&ray).unwrap();
            assert!(
                q.x > -1e-6 && q.x < 639.0 + 1e-6 && q.y > -1e-6 && q.y < 479.0 + 1e-6,
                "{q:?}"
            );
        }
    }
}

#[test]
fn zero_baseline_is_an_error() {
    let (left, right) = pair();
    assert!(matches!(
        stereo_rectify(&left, &right, &rig(Vector3::zeros()), 0.5),
        Err(RectifyError::Degenerate { .. })
    ));
    assert!(matches!(
        stereo_rectify(&left, &right, &rig(Vector3::new(-0.1, 0.0, 0.0)), 2.0),
        Err(RectifyError::InvalidArgument { .. })
    ));
}

/// OpenCV's 5-coefficient model written out (cv::projectPoints), independent of
/// collinear-camera: the distorted pixel of camera-frame point `p`.
fn opencv5_by_hand(cam: &Camera, p: &Vector3<f64>) -> Vector2<f64> {
    let [fx, fy, cx, cy, k1, k2, p1, p2, k3] = cam.params[..] else {
        panic!("not opencv5")
    };
    let (x, y) = (p.x / p.z, p.y / p.z);
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    Vector2::new(fx * xd + cx, fy * yd + cy)
}

/// The rectification maps are OpenCV's initUndistortRectifyMap(K, dist, R, P): the ray of
/// rectified pixel (u, v) is R^T ((u - cx) / f, (v - cy) / f, 1), imaged by the distorted
/// camera. Computed here by hand; the maps store f32, whose rounding at 640 px is
/// 640 * 2^-24 = 4e-5 px, so 1e-4 px is the tolerance.
#[test]
fn rectification_maps_follow_the_rectified_rays() {
    let (left, right) = pair();
    let s = stereo_rectify(&left, &right, &rig(Vector3::new(-0.12, 0.004, 0.002)), 0.5).unwrap();
    let (map_l, map_r) = s.maps(&left, &right).unwrap();
    let mut worst: f64 = 0.0;
    for (cam, rect, r, map) in [
        (&left, &s.left_camera, &s.left_rect_from_left, &map_l),
        (&right, &s.right_camera, &s.right_rect_from_right, &map_r),
    ] {
        let [f, fy, cx, cy] = rect.params[..] else {
            panic!("rectified camera is not a 4-parameter pinhole")
        };
        assert_eq!(f, fy);
        let mut checked = 0;
        for row in (0..480).step_by(7) {
            for col in (0..640).step_by(11) {
                let (u, v) = (f64::from(col), f64::from(row));
                let ray = r.transpose() * Vector3::new((u - cx) / f, (v - cy) / f, 1.0);
                let want = opencv5_by_hand(cam, &ray);
                let inside = (-0.5..=639.5).contains(&want.x) && (-0.5..=479.5).contains(&want.y);
                match map.get(col, row) {
                    Some(e) => {
                        assert!(inside, "({col}, {row}) -> {want:?}");
                        let got = Vector2::new(f64::from(e[0]), f64::from(e[1]));
                        worst = worst.max((got - want).norm());
                        checked += 1;
                    }
                    None => assert!(!inside, "({col}, {row}) -> {want:?} marked invalid"),
                }
            }
        }
        assert!(checked > 3000, "{checked}");
    }
    println!("worst |map - by hand| {worst:.1e} px");
    assert!(worst < 1e-4, "{worst:e}");
}

/// End to end on simulated views: a point seen at an integer pixel of the rectified left
/// image is where the left map says the left camera sees it, and its right observation,
/// rectified, lies on the same row (noise-free: |dv| < 1e-6 px, far above the ~1e-12 px
/// of the unprojection) and where the right map points back to it (bilinear interpolation
/// of the map between pixel centres errs by at most |map''| / 8 ~ 3e-4 px at this
/// distortion, plus the f32 rounding of 4e-5 px: tolerance 1e-3 px).
#[test]
fn rectified_simulated_views_share_rows() {
    let (left, right) = pair();
    let right_from_left = rig(Vector3::new(-0.12, 0.004, 0.002));
    let s = stereo_rectify(&left, &right, &right_from_left, 0.0).unwrap();
    let (map_l, map_r) = s.maps(&left, &right).unwrap();
    let rect_l = s.left_camera.projector().unwrap();
    let mut rng = StdRng::seed_from_u64(9);
    let (mut worst_dv, mut worst_map): (f64, f64) = (0.0, 0.0);
    let mut compared = 0;
    for _ in 0..300 {
        let (col, row) = (rng.random_range(40..600u32), rng.random_range(30..450u32));
        let depth = rng.random_range(1.0..6.0);
        let ray = rect_l
            .unproject(&Vector2::new(f64::from(col), f64::from(row)))
            .unwrap();
        let p_left = s.left_rect_from_left.transpose() * (ray * (depth / ray.z));
        // The simulated observations in the original (distorted) images.
        let obs_l = left.project(&p_left).unwrap();
        let obs_r = right.project(&right_from_left.apply(&p_left)).unwrap();
        let e = map_l.get(col, row).unwrap();
        assert!((Vector2::new(f64::from(e[0]), f64::from(e[1])) - obs_l).norm() < 1e-4);
        // Rectify the right observation: its ray, turned into the rectified frame.
        let q = s
            .right_camera
            .project(&(s.right_rect_from_right * right.unproject(&obs_r).unwrap()))
            .unwrap();
        worst_dv = worst_dv.max((q.y - f64::from(row)).abs());
        if let Some(back) = bilinear(&map_r, &q) {
            worst_map = worst_map.max((back - obs_r).norm());
            compared += 1;
        }
    }
    println!("worst |dv| {worst_dv:.1e} px, worst |map_r(q) - obs_r| {worst_map:.1e} px");
    assert!(worst_dv < 1e-6, "{worst_dv:e}");
    assert!(worst_map < 1e-3, "{worst_map:e}");
    assert!(compared > 200, "{compared}"); // most points are seen by both cameras
}

/// The map interpolated at `px`; `None` outside the pixel-centre rectangle or next to an
/// invalid entry.
fn bilinear(map: &UndistortMap, px: &Vector2<f64>) -> Option<Vector2<f64>> {
    if !(px.x >= 0.0 && px.y >= 0.0) {
        return None; // `as u32` would clamp a negative coordinate to 0
    }
    let (c, r) = (px.x.floor() as u32, px.y.floor() as u32);
    let (fx, fy) = (px.x - f64::from(c), px.y - f64::from(r));
    let at = |dc: u32, dr: u32| {
        map.get(c + dc, r + dr)
            .map(|e| Vector2::new(f64::from(e[0]), f64::from(e[1])))
    };
    let (a, b, d, e) = (at(0, 0)?, at(1, 0)?, at(0, 1)?, at(1, 1)?);
    Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (d * (1.0 - fx) + e * fx) * fy)
}

/// A fisheye pair that sees 200 degrees across (Kannala-Brandt, r = f theta), 10 cm apart with
/// a small relative rotation.
fn fisheye_pair() -> (Camera, Camera, Rigid3) {
    let size = ImageSize {
        width: 1000,
        height: 1000,
    };
    let f = 500.0 / 100f64.to_radians();
    let kb = |cx: f64, k1: f64| {
        Camera::new(
            LensModel::from_name("kannala-brandt").unwrap(),
            vec![f, f * 1.001, cx, 499.0, k1, 0.0, 0.0, 0.0],
            size,
        )
        .unwrap()
    };
    let right_from_left = Rigid3::new(
        angle_axis_to_matrix(&Vector3::new(0.02, -0.03, 0.01)),
        Vector3::new(-0.1, 0.004, 0.002),
    );
    (kb(501.0, 0.01), kb(497.0, -0.01), right_from_left)
}

#[test]
fn latlon_rectification_puts_epipolar_planes_on_rows_beyond_180_degrees() {
    let (left, right, right_from_left) = fisheye_pair();
    let rotations = stereo_rotations(&right_from_left).unwrap();
    let view = View::with_fov(ViewProjection::LatLon, 179.0, left.image_size).unwrap();
    let (left_map, right_map) = rotations.view_maps(&left, &right, &view).unwrap();
    let baseline = rotations.baseline.norm();
    let mut rng = StdRng::seed_from_u64(5);
    let mut checked = 0;
    while checked < 50 {
        // Points all round the front hemisphere and beyond, 0.5-5 m away.
        let direction = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.3..1.0),
        );
        let p_left = direction.normalize() * rng.random_range(0.5..5.0);
        let p_right = right_from_left.apply(&p_left);
        let (Some(l), Some(r)) = (
            view.project(&(rotations.left_rect_from_left * p_left)),
            view.project(&(rotations.right_rect_from_right * p_right)),
        ) else {
            continue;
        };
        assert!((l.y - r.y).abs() < 1e-9, "rows {} and {}", l.y, r.y);
        // The column difference gives the range (the triangle in the epipolar plane).
        let a = |px: &Vector2<f64>| (px.x - view.cx) / view.fx;
        let range = latlon_range(a(&l), a(&r), baseline).unwrap();
        assert!(
            (range - p_left.norm()).abs() < 1e-9 * p_left.norm(),
            "{range}"
        );
        // The maps sample the original images where the point lies there.
        for (map, camera, px, p) in [
            (&left_map, &left, l, p_left),
            (&right_map, &right, r, p_right),
        ] {
            let (col, row) = (px.x.round(), px.y.round());
            if !(0.0..f64::from(view.size.width)).contains(&col)
                || !(0.0..f64::from(view.size.height)).contains(&row)
            {
                continue;
            }
            let Some(sample) = map.get(col as u32, row as u32).filter(|s| s[0].is_finite()) else {
                continue;
            };
            let source = camera.project(&p).unwrap();
            // Within the pixel of rounding, scaled by the local magnification (below 2).
            let offset = Vector2::new(f64::from(sample[0]), f64::from(sample[1])) - source;
            assert!(offset.norm() < 2.0, "{offset}");
        }
        checked += 1;
    }
    // Rays more than 90 degrees off both axes exist on a 200-degree lens: a pinhole
    // rectification refuses the pair, latlon does not.
    assert!(stereo_rectify(&left, &right, &right_from_left, 0.0).is_err());
}

#[test]
fn latlon_views_of_a_vertical_rig_are_refused() {
    let rotations = stereo_rotations(&Rigid3::new(
        angle_axis_to_matrix(&Vector3::zeros()),
        Vector3::new(0.0, -0.1, 0.0),
    ))
    .unwrap();
    assert!(rotations.vertical);
    let (left, right, _) = fisheye_pair();
    let view = View::with_fov(ViewProjection::LatLon, 170.0, left.image_size).unwrap();
    assert!(matches!(
        rotations.view_maps(&left, &right, &view),
        Err(RectifyError::InvalidArgument { .. })
    ));
}
