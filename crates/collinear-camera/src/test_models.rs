//! Representative cameras for the tests: one per lens-model family member the acceptance tests
//! name, with realistic parameters (a 4000 x 3000 sensor for the perspective models, a
//! 1280 x 960 fisheye whose corners look about 106 degrees off-axis for the Kannala-Brandt
//! models).

use crate::model::{LensModel, OpenCvTerms};
use crate::{Camera, ImageSize};

pub(crate) const BIG: ImageSize = ImageSize {
    width: 4000,
    height: 3000,
};
pub(crate) const FISHEYE: ImageSize = ImageSize {
    width: 1280,
    height: 960,
};

pub(crate) fn opencv(n: usize) -> LensModel {
    LensModel::OpenCv(OpenCvTerms::from_num_coeffs(n).unwrap_or(OpenCvTerms {
        k3: false,
        rational: false,
        thin_prism: false,
        tilt: false,
    }))
}

pub(crate) fn brown(radial: u8, decentering: bool, affinity: bool) -> LensModel {
    LensModel::Brown {
        radial,
        decentering,
        affinity,
    }
}

pub(crate) fn kb(radial: u8, decentering: bool) -> LensModel {
    LensModel::KannalaBrandt {
        radial,
        decentering,
    }
}

/// A splined camera whose spline values are `delta(ux, uy)` at the knots (u in the
/// stereographic plane), principal point slightly off the image centre.
pub(crate) fn splined(
    (order, nx, ny, fov_x_deg): (u8, u16, u16, u16),
    f: f64,
    size: ImageSize,
    delta: impl Fn(f64, f64, usize) -> (f64, f64),
) -> Camera {
    let model = LensModel::SplinedStereographic {
        order,
        nx,
        ny,
        fov_x_deg,
    };
    let grid = crate::splined::Grid::of(&model).unwrap();
    let (xs, ys) = grid.knot_positions();
    let c = size.center();
    let mut params = vec![f, f * 1.0007, c.x + 3.2, c.y - 1.9];
    for (j, &uy) in ys.iter().enumerate() {
        for (i, &ux) in xs.iter().enumerate() {
            let (dx, dy) = delta(ux, uy, j * xs.len() + i);
            params.extend([dx, dy]);
        }
    }
    Camera::new(model, params, size).unwrap()
}

/// A deterministic pseudo-random number in [-1, 1) from an index (splitmix64's finaliser,
/// so that consecutive indices are unrelated).
pub(crate) fn jitter(k: usize) -> f64 {
    let mut x = (k as u64)
        .wrapping_add(1)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^= x >> 31;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// The splined cameras of the generic table: a cubic fisheye seeing ~106 degrees in the
/// corners of a 1280 x 960 image (barrel-like cubic correction plus 1e-3 of jitter per knot)
/// and a quadratic narrow-angle camera on a 4000 x 3000 sensor whose correction is a
/// quadratic polynomial (so that its edge patches, extrapolated out to the 112 degrees the
/// wide-angle tests reach, stay unfolded).
pub(crate) fn splined_cameras() -> [Camera; 2] {
    [
        splined((3, 16, 12, 200), 301.0, FISHEYE, |x, y, k| {
            let r2 = x * x + y * y;
            (
                -0.012 * x * r2 + 0.003 * y + 1e-3 * jitter(2 * k),
                -0.011 * y * r2 + 0.002 * x * y + 1e-3 * jitter(2 * k + 1),
            )
        }),
        splined((2, 10, 8, 90), 3010.0, BIG, |x, y, _| {
            (
                0.01 + 0.03 * x + 0.02 * x * y - 0.01 * y * y,
                -0.02 + 0.02 * y + 0.015 * x * x,
            )
        }),
    ]
}

/// The model table of the generic tests.
pub(crate) fn representative_cameras() -> Vec<Camera> {
    let core = [3021.5, 3018.2, 2003.7, 1497.1];
    let ocv = |n: usize, dist: &[f64]| {
        let mut p = core.to_vec();
        p.extend_from_slice(dist);
        Camera::new(opencv(n), p, BIG).unwrap()
    };
    let ocv4 = [-0.118, 0.052, 4.1e-4, -2.7e-4];
    let ocv5 = [-0.118, 0.052, 4.1e-4, -2.7e-4, -0.011];
    let ocv8 = [0.31, -0.048, 4.1e-4, -2.7e-4, 0.012, 0.43, -0.031, 0.021];
    let mut ocv12 = ocv8.to_vec();
    ocv12.extend_from_slice(&[1.1e-3, -2.3e-4, -5.2e-4, 1.4e-4]);
    let mut ocv14 = ocv12.clone();
    ocv14.extend_from_slice(&[0.012, -0.0065]);
    let bc = [3019.0, 2003.7, 1497.1];
    let brown_cam = |m: LensModel, extra: &[f64]| {
        let mut p = bc.to_vec();
        p.extend_from_slice(extra);
        Camera::new(m, p, BIG).unwrap()
    };
    vec![
        Camera::new(LensModel::Pinhole { skew: false }, core.to_vec(), BIG).unwrap(),
        Camera::new(
            LensModel::Pinhole { skew: true },
            vec![3021.5, 3018.2, 2003.7, 1497.1, 2.3],
            BIG,
        )
        .unwrap(),
        Camera::new(LensModel::PinholeSquare, bc.to_vec(), BIG).unwrap(),
        ocv(4, &ocv4),
        ocv(5, &ocv5),
        ocv(8, &ocv8),
        ocv(12, &ocv12),
        ocv(14, &ocv14),
        brown_cam(brown(3, false, false), &[-0.121, 0.047, -0.0093]),
        brown_cam(
            brown(5, true, true),
            &[
                -0.121, 0.047, -0.0093, 0.0021, -3.1e-4, -2.9e-4, 3.8e-4, 1.2e-4, -6.0e-5,
            ],
        ),
        brown_cam(
            brown(7, true, true),
            &[
                -0.121, 0.047, -0.0093, 0.0021, -3.1e-4, 4.0e-5, -3.0e-6, -2.9e-4, 3.8e-4, 1.2e-4,
                -6.0e-5,
            ],
        ),
        Camera::new(
            LensModel::KB4,
            vec![401.3, 400.6, 639.2, 481.4, 0.021, -0.0032, 4.1e-4, -2.8e-5],
            FISHEYE,
        )
        .unwrap(),
        Camera::new(
            kb(6, true),
            vec![
                401.3, 400.6, 639.2, 481.4, 0.021, -0.0032, 4.1e-4, -2.8e-5, 3.0e-6, -2.0e-7,
                2.1e-4, -1.4e-4,
            ],
            FISHEYE,
        )
        .unwrap(),
        Camera::new(
            kb(2, false),
            vec![401.3, 400.6, 639.2, 481.4, 0.019, -0.0021],
            FISHEYE,
        )
        .unwrap(),
        // ~95 degrees off-axis in the corners (~190 degrees across the diagonal); valid to
        // about 125, 128 and 146 degrees
        Camera::new(
            LensModel::DoubleSphere,
            vec![401.0, 400.6, 639.2, 481.4, -0.18, 0.59],
            FISHEYE,
        )
        .unwrap(),
        Camera::new(
            LensModel::Eucm,
            vec![483.5, 483.1, 639.2, 481.4, 0.62, 1.05],
            FISHEYE,
        )
        .unwrap(),
        Camera::new(
            LensModel::Mei,
            vec![
                948.4, 947.9, 639.2, 481.4, 1.2, -0.08, 0.01, 2.1e-4, -1.4e-4,
            ],
            FISHEYE,
        )
        .unwrap(),
    ]
    .into_iter()
    .chain(splined_cameras())
    .collect()
}
