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
