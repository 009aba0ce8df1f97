//! The prague2016/cam project and DBAT's published results on it (shared by the real-data
//! test and the example).
#![allow(dead_code)]

use std::path::PathBuf;

/// The project folder, or None (with a note) when the shared data are absent.
pub fn prague_cam() -> Option<PathBuf> {
    let dir = std::env::var_os("COLLINEAR_PRAGUE_CAM")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../../shared/data/dbat/data/prague2016/cam")
        });
    if dir.join("pmexports").is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "note: {} is absent; skipping the prague2016 comparison",
            dir.display()
        );
        None
    }
}

/// DBAT 0.9.2's self-calibration of this data set with fixed control (DBAT manual,
/// appendix D.4, "Successful result file example"): sigma0, redundancy, pixel height (format
/// height 5.43764 mm / 1704 px), and c, px, py, K1, K2, K3, P1, P2, as with their deviations
/// as printed (mm units; P2 with DBAT's y-up sign).
pub struct DbatSelfCal {
    pub sigma0: f64,
    pub redundancy: usize,
    pub pixel_mm: f64,
    pub names: [&'static str; 9],
    pub values: [f64; 9],
    pub sigmas: [f64; 9],
}

pub const DBAT_D4: DbatSelfCal = DbatSelfCal {
    sigma0: 1.6148,
    redundancy: 3725,
    pixel_mm: 5.43764 / 1704.0,
    names: ["c", "px", "py", "K1", "K2", "K3", "P1", "P2", "as"],
    values: [
        7.457,
        3.61546,
        2.61329,
        4.58861e-3,
        -4.51351e-5,
        -2.05253e-6,
        -6.12803e-5,
        -4.41172e-5,
        3.89598e-4,
    ],
    sigmas: [
        0.00105, 0.00082, 0.00098, 2.21e-5, 2.65e-6, 1.01e-7, 3.52e-6, 3.94e-6, 2.08e-5,
    ],
};

/// Our correction-camera parameter `i` in DBAT's printed sign convention (P2 flips).
pub fn dbat_sign(i: usize) -> f64 {
    if i == 7 {
        -1.0
    } else {
        1.0
    }
}

/// The simulated convergent network of the tests and examples: a brown-k3-p camera (2000 x
/// 1500 px, c 2400), 12 stations at 4 m and 45 degrees elevation with rolls around a 3 x 2 m
/// field with 0.6 m relief, 120 points of which 8 control and 8 check (surveyed to 0.3 mm).
pub fn network_spec(seed: u64, noise: collinear_sim::NoiseSpec) -> collinear_sim::NetworkSpec {
    collinear_sim::NetworkSpec {
        camera: network_camera(),
        units: "mm".into(),
        num_points: 120,
        extent: [3000.0, 2000.0],
        relief: 600.0,
        num_stations: 12,
        distance: 4000.0,
        elevation_deg: 45.0,
        rolls: true,
        num_control: 8,
        num_check: 8,
        survey_sigma: 0.3,
        free_approx_sigma: 50.0,
        noise,
        seed,
    }
}

/// The true camera of [`network_spec`].
pub fn network_camera() -> collinear_camera::Camera {
    collinear_camera::Camera::new(
        collinear_camera::LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: false,
        },
        vec![2400.0, 1010.0, 740.0, -0.12, 0.05, 0.0, 2e-4, -1e-4],
        collinear_camera::ImageSize {
            width: 2000,
            height: 1500,
        },
    )
    .unwrap_or_else(|e| panic!("the test camera is valid: {e}"))
}

/// (planted gross errors of at least `min_error_px` that snooping did not reject,
/// rejections of good observations).
pub fn misses_and_false_alarms(
    sim: &collinear_sim::Simulation,
    r: &collinear_network::NetworkResult,
    min_error_px: f64,
) -> (usize, usize) {
    let planted = &sim.truth.outliers;
    let missed = planted
        .iter()
        .filter(|o| o.error_px >= min_error_px)
        .filter(|o| {
            !r.rejected
                .iter()
                .any(|x| x.image == o.image && x.id == o.id)
        })
        .count();
    let false_alarms = r
        .rejected
        .iter()
        .filter(|x| !planted.iter().any(|o| o.image == x.image && o.id == x.id))
        .count();
    (missed, false_alarms)
}
