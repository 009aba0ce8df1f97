//! The maps are byte-identical to those of the implementation that buffered the rays and
//! the projected pixels of each row (before the rays were generated inside the projection
//! kernel): FNV-1a hashes of every entry's f32 bits, recorded from that implementation.

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_geom::rotation::angle_axis_to_matrix;
use collinear_rectify::{optimal_new_camera_with, NewCameraOptions, UndistortMap};
use nalgebra::Vector3;

fn fnv1a(map: &UndistortMap) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for e in map.as_slice() {
        for b in e.iter().flat_map(|v| v.to_bits().to_le_bytes()) {
            h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// Maps through every path: OpenCV 4/5/8/14 (the batch kernel; the 14-coefficient one is
/// tilted, so it loops), Kannala-Brandt and a distorted rectified camera (the general
/// path), with and without a rotation, at alpha 0 and 1 (invalid pixels included), and an
/// odd width (a partial last group of the kernel).
fn maps() -> Vec<(String, UndistortMap)> {
    let size = |width, height| ImageSize { width, height };
    let cv = |p: &[f64], s| {
        let terms = OpenCvTerms::from_num_coeffs(p.len() - 4).unwrap();
        Camera::new(LensModel::OpenCv(terms), p.to_vec(), s).unwrap()
    };
    let cams = [
        cv(
            &[534.5, 534.5, 342.0, 235.1, -0.29, 0.105, 0.0013, 0.0001],
            size(640, 480),
        ),
        cv(
            &[
                535.9, 535.9, 342.3, 235.6, -0.266, -0.0386, 0.0018, -0.0003, 0.238,
            ],
            size(643, 481),
        ),
        cv(
            &[
                610.0, 612.0, 318.0, 244.0, 0.31, -0.048, 4e-4, -3e-4, 0.012, 0.43, -0.031, 0.021,
            ],
            size(640, 480),
        ),
        cv(
            &[
                600.0, 601.0, 320.0, 240.0, -0.2, 0.05, 1e-4, -2e-4, 0.0, 0.0, 0.0, 0.0, 1e-4,
                -1e-4, 2e-4, 1e-4, 0.01, -0.02,
            ],
            size(640, 480),
        ),
        Camera::new(
            LensModel::KB4,
            vec![330.0, 331.0, 321.0, 238.0, 0.02, -0.004, 0.001, -0.0002],
            size(640, 480),
        )
        .unwrap(),
    ];
    let rotation = angle_axis_to_matrix(&Vector3::new(0.03, -0.02, 0.01));
    let mut out = Vec::new();
    for (k, cam) in cams.iter().enumerate() {
        for r in [None, Some(rotation)] {
            for alpha in [0.0, 1.0] {
                let options = NewCameraOptions {
                    rectified_from_distorted: r,
                    samples_per_edge: None,
                };
                let new = optimal_new_camera_with(cam, alpha, cam.image_size, &options).unwrap();
                let map = UndistortMap::new(cam, &new, r.as_ref()).unwrap();
                out.push((
                    format!("camera {k}, rotated {}, alpha {alpha}", r.is_some()),
                    map,
                ));
            }
        }
    }
    // A distorted rectified camera (a model other than the pinhole): the general path.
    let map = UndistortMap::new(&cams[0], &cams[1], Some(&rotation)).unwrap();
    out.push(("opencv4 from opencv5".into(), map));
    out
}

#[test]
fn maps_are_byte_identical_to_the_buffered_implementation() {
    let got: Vec<(String, u64, usize)> = maps()
        .into_iter()
        .map(|(name, m)| (name, fnv1a(&m), m.num_invalid()))
        .collect();
    // Recorded from the buffered implementation (three of them also checked against
    // `rectify_bench --map-out` of a build from before the change).
    let want: [(&str, u64, usize); 21] = [
        ("camera 0, rotated false, alpha 0", 0x5590edd2bd27da4b, 0),
        (
            "camera 0, rotated false, alpha 1",
            0x0cd0ec1de8e23e4a,
            37055,
        ),
        ("camera 0, rotated true, alpha 0", 0xdb941eb2b6d96b85, 0),
        ("camera 0, rotated true, alpha 1", 0x2ed2ccb68bad12cf, 45079),
        ("camera 1, rotated false, alpha 0", 0xa6532fac895f5053, 0),
        (
            "camera 1, rotated false, alpha 1",
            0x3956ffa32a9790db,
            14879,
        ),
        ("camera 1, rotated true, alpha 0", 0x0f5d1c396b840e44, 0),
        ("camera 1, rotated true, alpha 1", 0x92c5b9422d02c958, 22302),
        ("camera 2, rotated false, alpha 0", 0x1c82fcedae90597d, 0),
        (
            "camera 2, rotated false, alpha 1",
            0x3925927305a88a57,
            11356,
        ),
        ("camera 2, rotated true, alpha 0", 0xa382091f43a8126a, 0),
        ("camera 2, rotated true, alpha 1", 0x749ab1c845150183, 18733),
        ("camera 3, rotated false, alpha 0", 0x762f215f8fd3eede, 0),
        (
            "camera 3, rotated false, alpha 1",
            0x293c5ae4e4194542,
            25058,
        ),
        ("camera 3, rotated true, alpha 0", 0x944ce7d5ae85d409, 0),
        ("camera 3, rotated true, alpha 1", 0x2697cb43f4c2d688, 31953),
        ("camera 4, rotated false, alpha 0", 0x9774e0e341df26f4, 0),
        (
            "camera 4, rotated false, alpha 1",
            0xb7db14319fd57549,
            132214,
        ),
        ("camera 4, rotated true, alpha 0", 0xd15f485619ee05ba, 0),
        (
            "camera 4, rotated true, alpha 1",
            0x78383fa1d5f7589e,
            144671,
        ),
        ("opencv4 from opencv5", 0x1460002249049f48, 14607),
    ];
    assert_eq!(got.len(), want.len());
    for ((name, h, invalid), (w_name, w_h, w_invalid)) in got.iter().zip(want) {
        assert_eq!(name, w_name);
        assert_eq!((*h, *invalid), (w_h, w_invalid), "{name}: {h:#018x}");
    }
}
