//! Undistortion of one camera: new camera, map and resampling.
// The sample camera's values are copied verbatim from OpenCV's left_intrinsics.yml.
#![allow(clippy::excessive_precision)]

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_rectify::{
    optimal_new_camera, optimal_new_camera_with, remap, NewCameraOptions, RectifyError,
    UndistortMap,
};
use image::{DynamicImage, ImageBuffer, Luma, Rgb};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const VGA: ImageSize = ImageSize {
    width: 640,
    height: 480,
};

fn opencv5(params: Vec<f64>, size: ImageSize) -> Camera {
    let terms = OpenCvTerms::from_num_coeffs(5).unwrap();
    Camera::new(LensModel::OpenCv(terms), params, size).unwrap()
}

/// OpenCV's sample camera (samples/data/left_intrinsics.yml, 640 x 480, strong barrel).
fn opencv_sample() -> Camera {
    opencv5(
        vec![
            535.91573396163199,
            535.91573396163199,
            342.28315473308373,
            235.57082909788173,
            -0.26637260909660682,
            -0.038588898922304653,
            0.0017831947042852964,
            -0.00028122100441115472,
            0.23839153080878486,
        ],
        VGA,
    )
}

/// One camera per lens-model family, each with realistic distortion.
fn cameras() -> Vec<Camera> {
    let rational = OpenCvTerms::from_num_coeffs(8).unwrap();
    vec![
        opencv_sample(),
        Camera::new(
            LensModel::OpenCv(rational),
            vec![
                610.0, 612.0, 318.0, 244.0, 0.31, -0.048, 4e-4, -3e-4, 0.012, 0.43, -0.031, 0.021,
            ],
            VGA,
        )
        .unwrap(),
        Camera::new(
            LensModel::Brown {
                radial: 3,
                decentering: true,
                affinity: true,
            },
            vec![
                700.0, 322.0, 236.0, 0.12, -0.05, 0.01, 2e-4, -1e-4, 1e-4, 5e-5,
            ],
            VGA,
        )
        .unwrap(),
        Camera::new(
            LensModel::KB4,
            vec![330.0, 331.0, 321.0, 238.0, 0.02, -0.004, 0.001, -0.0002],
            VGA,
        )
        .unwrap(),
    ]
}

fn pinhole(f: f64, size: ImageSize) -> Camera {
    let c = size.center();
    Camera::new(
        LensModel::Pinhole { skew: false },
        vec![f, f * 1.01, c.x + 3.0, c.y - 2.0],
        size,
    )
    .unwrap()
}

/// Bilinear interpolation of the map at a non-integer rectified pixel.
fn interpolate(map: &UndistortMap, px: &Vector2<f64>) -> Option<Vector2<f64>> {
    let (c, r) = (px.x.floor() as u32, px.y.floor() as u32);
    let (fx, fy) = (px.x - f64::from(c), px.y - f64::from(r));
    let at = |dc: u32, dr: u32| {
        map.get(c + dc, r + dr)
            .map(|e| Vector2::new(f64::from(e[0]), f64::from(e[1])))
    };
    let (a, b, d, e) = (at(0, 0)?, at(1, 0)?, at(0, 1)?, at(1, 1)?);
    Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (d * (1.0 - fx) + e * fx) * fy)
}

#[test]
fn identity_map_is_the_identity() {
    let cam = pinhole(500.0, VGA);
    let map = UndistortMap::new(&cam, &cam, None).unwrap();
    assert_eq!(map.size(), VGA);
    assert_eq!(map.num_invalid(), 0);
    let (mx, my) = map.to_opencv_maps();
    assert_eq!(
        (mx[641], my[641]),
        (map.as_slice()[641][0], map.as_slice()[641][1])
    );
    for (i, e) in map.as_slice().iter().enumerate() {
        let (u, v) = ((i % 640) as f32, (i / 640) as f32);
        // f32 holds 639 to 6e-5 px.
        assert!(
            (e[0] - u).abs() < 1e-4 && (e[1] - v).abs() < 1e-4,
            "{i}: {e:?}"
        );
    }
}

#[test]
fn undistorted_point_lands_where_the_pinhole_projects_it() {
    let mut rng = StdRng::seed_from_u64(3);
    let rotation =
        collinear_geom::rotation::angle_axis_to_matrix(&Vector3::new(0.01, -0.02, 0.005));
    for cam in cameras() {
        for r in [None, Some(rotation)] {
            let options = NewCameraOptions {
                rectified_from_distorted: r,
                samples_per_edge: None,
            };
            let new = optimal_new_camera_with(&cam, 0.5, VGA, &options).unwrap();
            let map = UndistortMap::new(&cam, &new, r.as_ref()).unwrap();
            let mut checked = 0;
            for _ in 0..300 {
                let px_new =
                    Vector2::new(rng.random_range(1.0..638.0), rng.random_range(1.0..478.0));
                // A camera-frame point (distorted frame) that the new camera sees at px_new.
                let ray_new = new.unproject(&px_new).unwrap() * rng.random_range(0.5..20.0);
                let p = r.map_or(ray_new, |r| r.transpose() * ray_new);
                let Ok(px_distorted) = cam.project(&p) else {
                    continue;
                };
                let Some(mapped) = interpolate(&map, &px_new) else {
                    continue;
                };
                let err = (mapped - px_distorted).norm();
                assert!(
                    err < 1e-3,
                    "{}: {px_new:?}: error {err} px",
                    cam.model.name()
                );
                checked += 1;
            }
            assert!(
                checked > 200,
                "{}: only {checked} points checked",
                cam.model.name()
            );
        }
    }
}

#[test]
fn map_at_integer_pixels_is_the_projection() {
    for cam in cameras() {
        let new = optimal_new_camera(&cam, 1.0, VGA).unwrap();
        let map = UndistortMap::new(&cam, &new, None).unwrap();
        for (col, row) in [(0, 0), (639, 0), (320, 240), (17, 401), (639, 479)] {
            let p = new
                .unproject(&Vector2::new(f64::from(col), f64::from(row)))
                .unwrap();
            let expected = cam.project(&(p * 3.0)).unwrap();
            let inside = expected.x >= -0.5
                && expected.x <= 639.5
                && expected.y >= -0.5
                && expected.y <= 479.5;
            match map.get(col, row) {
                Some(e) => {
                    assert!(inside);
                    let got = Vector2::new(f64::from(e[0]), f64::from(e[1]));
                    // f32 rounding: 640 * 2^-24 = 4e-5 px.
                    assert!((got - expected).norm() < 1e-4, "{got:?} vs {expected:?}");
                }
                None => assert!(
                    !inside,
                    "{}: ({col}, {row}) -> {expected:?}",
                    cam.model.name()
                ),
            }
        }
    }
}

#[test]
fn alpha_zero_has_no_invalid_pixel_and_stays_inside() {
    for cam in cameras() {
        for new_size in [
            VGA,
            ImageSize {
                width: 800,
                height: 500,
            },
        ] {
            let new = optimal_new_camera(&cam, 0.0, new_size).unwrap();
            let map = UndistortMap::new(&cam, &new, None).unwrap();
            assert_eq!(map.num_invalid(), 0, "{}", cam.model.name());
            // Every source sample point lies within the pixel-centre rectangle (no sample
            // reaches into the half-pixel border), up to the f32 rounding of the map.
            for e in map.as_slice() {
                assert!(
                    e[0] >= -1e-3 && e[0] <= 639.001,
                    "{}: {e:?}",
                    cam.model.name()
                );
                assert!(
                    e[1] >= -1e-3 && e[1] <= 479.001,
                    "{}: {e:?}",
                    cam.model.name()
                );
            }
        }
    }
}

#[test]
fn alpha_one_keeps_every_source_pixel_and_is_tight() {
    for cam in cameras() {
        let new = optimal_new_camera(&cam, 1.0, VGA).unwrap();
        let (w, h) = (639.0, 479.0);
        let mut border = Vec::new();
        for i in 0..=639 {
            border.push(Vector2::new(f64::from(i), 0.0));
            border.push(Vector2::new(f64::from(i), h));
        }
        for i in 0..=479 {
            border.push(Vector2::new(0.0, f64::from(i)));
            border.push(Vector2::new(w, f64::from(i)));
        }
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for px in &border {
            let q = new.project(&cam.unproject(px).unwrap()).unwrap();
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
        let name = cam.model.name();
        assert!(
            lo.x > -1e-6 && lo.y > -1e-6 && hi.x < w + 1e-6 && hi.y < h + 1e-6,
            "{name}"
        );
        assert!(
            lo.x < 1e-6 && lo.y < 1e-6 && hi.x > w - 1e-6 && hi.y > h - 1e-6,
            "{name}: not tight"
        );
        // Corners and edge midpoints of the source, explicitly.
        let map = UndistortMap::new(&cam, &new, None).unwrap();
        for px in [
            (0.0, 0.0),
            (w, 0.0),
            (0.0, h),
            (w, h),
            (w / 2.0, 0.0),
            (0.0, h / 2.0),
            (w, h / 2.0),
            (w / 2.0, h),
        ] {
            let q = new
                .project(&cam.unproject(&Vector2::new(px.0, px.1)).unwrap())
                .unwrap();
            assert!(
                (-0.5..=639.5).contains(&q.x) && (-0.5..=479.5).contains(&q.y),
                "{name}: {px:?} -> {q:?}"
            );
            let nearest = map.get(q.x.round() as u32, q.y.round() as u32);
            assert!(nearest.is_some(), "{name}: {px:?} lost");
        }
    }
}

/// Reference: OpenCV's getOptimalNewCameraMatrix rule (9 x 9 samples, inner/outer
/// rectangles, linear interpolation) evaluated in Python with OpenCV 4.12's
/// `undistortPointsIter` run to convergence (1000 iterations, eps 1e-15). OpenCV's own
/// `getOptimalNewCameraMatrix` stops `undistortPoints` after 5 iterations, which leaves
/// 5e-3 px of reprojection error at the corners of this camera, and returns fx = 479.79145 at
/// alpha 0 (0.0038 px more); see bench/rectify_vs_opencv.py.
#[test]
fn nine_samples_reproduce_opencv_rule() {
    let cam = opencv_sample();
    let nine = NewCameraOptions {
        rectified_from_distorted: None,
        samples_per_edge: Some(9),
    };
    let cases: [(f64, ImageSize, [f64; 4]); 4] = [
        (
            0.0,
            VGA,
            [
                479.7876895197082,
                503.8460708068472,
                346.2056937786819,
                235.7791759103257,
            ],
        ),
        (
            0.5,
            VGA,
            [
                474.2070412027417,
                486.554644660296,
                344.0852665491078,
                236.23644540968922,
            ],
        ),
        (
            1.0,
            VGA,
            [
                468.6263928857753,
                469.2632185137448,
                341.96483931953367,
                236.69371490905277,
            ],
        ),
        (
            0.3,
            ImageSize {
                width: 800,
                height: 600,
            },
            [
                595.7355260142302,
                617.096571724908,
                431.30174728530363,
                295.1901232324767,
            ],
        ),
    ];
    for (alpha, size, expected) in cases {
        let new = optimal_new_camera_with(&cam, alpha, size, &nine).unwrap();
        assert_eq!(new.model, LensModel::Pinhole { skew: false });
        assert_eq!(new.image_size, size);
        for (got, want) in new.params.iter().zip(expected) {
            assert!(
                (got - want).abs() < 1e-7,
                "alpha {alpha}: {:?} vs {expected:?}",
                new.params
            );
        }
        // Dense sampling moves the inner rectangle by at most a fraction of a pixel here.
        let dense = optimal_new_camera(&cam, alpha, size).unwrap();
        for (d, n) in dense.params.iter().zip(&new.params) {
            assert!(
                (d - n).abs() < 0.5,
                "{:?} vs {:?}",
                dense.params,
                new.params
            );
        }
    }
}

#[test]
fn pinhole_source_gives_the_same_or_scaled_camera() {
    let cam = pinhole(500.0, VGA);
    for alpha in [0.0, 0.4, 1.0] {
        let new = optimal_new_camera(&cam, alpha, VGA).unwrap();
        for (a, b) in new.params.iter().zip(&cam.params) {
            assert!((a - b).abs() < 1e-9, "{:?}", new.params);
        }
    }
    // Twice the pixel-centre span: focal lengths scale by 1279 / 639, principal points with them.
    let big = optimal_new_camera(
        &cam,
        0.0,
        ImageSize {
            width: 1280,
            height: 959,
        },
    )
    .unwrap();
    let s = 1279.0 / 639.0;
    let expected = [
        cam.params[0] * s,
        cam.params[1] * 2.0,
        cam.params[2] * s,
        cam.params[3] * 2.0,
    ];
    for (a, b) in big.params.iter().zip(expected) {
        assert!((a - b).abs() < 1e-9, "{:?} vs {expected:?}", big.params);
    }
}

#[test]
fn bad_arguments_are_typed_errors() {
    let cam = opencv_sample();
    for alpha in [-0.1, 1.5, f64::NAN] {
        assert!(matches!(
            optimal_new_camera(&cam, alpha, VGA),
            Err(RectifyError::InvalidArgument { name: "alpha", .. })
        ));
    }
    assert!(matches!(
        optimal_new_camera(
            &cam,
            0.0,
            ImageSize {
                width: 0,
                height: 5
            }
        ),
        Err(RectifyError::InvalidArgument {
            name: "new_size",
            ..
        })
    ));
    let not_rotation = Matrix3::new(1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(matches!(
        UndistortMap::new(&cam, &cam, Some(&not_rotation)),
        Err(RectifyError::InvalidArgument { .. })
    ));
    let mut broken = cam.clone();
    broken.params[0] = -1.0;
    assert!(matches!(
        UndistortMap::new(&broken, &cam, None),
        Err(RectifyError::InvalidCamera {
            which: "distorted",
            ..
        })
    ));
}

#[test]
fn folding_distortion_is_reported_with_the_pixel() {
    // r (1 + k1 r^2) with k1 = -0.5 folds back beyond r_d = 0.544: the corners of this
    // 1000 x 1000 image (r_d = 0.707) have no preimage.
    let cam = Camera::new(
        LensModel::OpenCv(OpenCvTerms::from_num_coeffs(4).unwrap()),
        vec![1000.0, 1000.0, 499.5, 499.5, -0.5, 0.0, 0.0, 0.0],
        ImageSize {
            width: 1000,
            height: 1000,
        },
    )
    .unwrap();
    let err = optimal_new_camera(&cam, 0.0, cam.image_size).unwrap_err();
    let RectifyError::NotInvertible { u, v, .. } = &err else {
        panic!("{err}");
    };
    assert!(Vector2::new(u - 499.5, v - 499.5).norm() > 544.0, "{err}");
    assert!(err.to_string().contains("cannot unproject pixel"), "{err}");
    // A fisheye that sees beyond 90 degrees has no pinhole image of its corners.
    let wide = Camera::new(
        LensModel::KB4,
        vec![200.0, 200.0, 319.5, 239.5, 0.0, 0.0, 0.0, 0.0],
        VGA,
    )
    .unwrap();
    assert!(matches!(
        optimal_new_camera(&wide, 1.0, VGA),
        Err(RectifyError::NotInvertible { .. })
    ));
}

/// A 16-bit RGB image whose channels are affine in (u, v) with integer values, which bilinear
/// interpolation reproduces exactly.
fn ramp16(size: ImageSize) -> ImageBuffer<Rgb<u16>, Vec<u16>> {
    ImageBuffer::from_fn(size.width, size.height, |u, v| {
        Rgb([
            (10 * u + 20 * v + 100) as u16,
            (30 * u + 7 * v) as u16,
            (60000 - 50 * u - 40 * v) as u16,
        ])
    })
}

fn ramp_value(channel: usize, u: f64, v: f64) -> f64 {
    match channel {
        0 => 10.0 * u + 20.0 * v + 100.0,
        1 => 30.0 * u + 7.0 * v,
        _ => 60000.0 - 50.0 * u - 40.0 * v,
    }
}

#[test]
fn remap_of_a_known_image_keeps_16_bit_and_blacks_out_invalid_pixels() {
    let cam = opencv_sample();
    let new = optimal_new_camera(&cam, 1.0, VGA).unwrap();
    let map = UndistortMap::new(&cam, &new, None).unwrap();
    let (mx, _) = map.to_opencv_maps();
    assert_eq!(mx.iter().filter(|v| **v == -1.0).count(), map.num_invalid());
    assert!(
        map.num_invalid() > 1000,
        "alpha 1 of a barrel lens has black corners"
    );
    let out = remap(&DynamicImage::ImageRgb16(ramp16(VGA)), &map).unwrap();
    let DynamicImage::ImageRgb16(out) = out else {
        panic!("pixel type changed to {:?}", out.color());
    };
    let (mut valid, mut invalid) = (0, 0);
    for (col, row, px) in out.enumerate_pixels() {
        match map.get(col, row) {
            Some(e) => {
                // Clamped to the pixel-centre rectangle, as the resampling does.
                let (u, v) = (
                    f64::from(e[0]).clamp(0.0, 639.0),
                    f64::from(e[1]).clamp(0.0, 479.0),
                );
                for c in 0..3 {
                    // Rounding to an integer (0.5) plus f32 interpolation (6e4 * 2^-24 * few).
                    let err = (f64::from(px[c]) - ramp_value(c, u, v)).abs();
                    assert!(err <= 0.52, "({col}, {row}) channel {c}: error {err}");
                }
                valid += 1;
            }
            None => {
                assert_eq!(px.0, [0, 0, 0]);
                invalid += 1;
            }
        }
    }
    assert!(valid > 250_000 && invalid > 1000, "{valid} {invalid}");
}

#[test]
fn remap_grey_8_bit_and_size_mismatch() {
    let size = ImageSize {
        width: 100,
        height: 80,
    };
    let cam = opencv5(
        vec![80.0, 80.0, 50.2, 39.1, -0.2, 0.05, 0.0, 0.0, 0.0],
        size,
    );
    let new = optimal_new_camera(&cam, 0.0, size).unwrap();
    let map = UndistortMap::new(&cam, &new, None).unwrap();
    let grey: ImageBuffer<Luma<u8>, Vec<u8>> =
        ImageBuffer::from_fn(100, 80, |u, v| Luma([(u + v) as u8]));
    let DynamicImage::ImageLuma8(out) = remap(&DynamicImage::ImageLuma8(grey), &map).unwrap()
    else {
        panic!("pixel type changed");
    };
    for (col, row, px) in out.enumerate_pixels() {
        let e = map.get(col, row).unwrap();
        let expected = f64::from(e[0]).clamp(0.0, 99.0) + f64::from(e[1]).clamp(0.0, 79.0);
        assert!(
            (f64::from(px[0]) - expected).abs() <= 0.501,
            "({col}, {row})"
        );
    }
    let wrong = DynamicImage::ImageLuma8(ImageBuffer::new(101, 80));
    assert!(matches!(
        remap(&wrong, &map),
        Err(RectifyError::Image { .. })
    ));
}
