//! Calibration problems with known truth, for tests, benchmarks and users.
//!
//! - [`simulate_planar`]: a planar board (chessboard or circle grid), optionally warped, seen from
//!   N poses that vary tilt and roll and cover the sensor.
//! - [`camera_with_fov`]: a true camera of any lens family with a given diagonal field of
//!   view (up to 220 degrees for the fisheye families).
//! - [`simulate_network`]: a photogrammetric network: convergent stations around a 3D target field
//!   with control and check points.
//! - [`render_board`]: 8-bit grey images of a planar target as a camera sees it (anti-aliased by
//!   supersampling, optional blur and noise), for sub-pixel detection tests;
//!   [`render_coded_board`] for ChArUco boards, given their markers' [`MarkerCodes`].
//! - [`dot_field_target`] and [`render_dot_field`]: a stepped 3D dot field like paper 003's
//!   (light dots on three height levels, square/triangle/cross markers) and its images, with
//!   uneven light, blur, noise and artefacts, and the true pixel of every dot.
//!
//! Both simulators return a [`Simulation`]: the observations and target a user would have, and,
//! separately, the truth. Noise is Gaussian on u and v; gross outliers are listed in the truth.
//! Everything is reproducible from the spec's seed.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod board;
mod dots;
mod error;
mod lens;
mod network;
mod noise;
mod planar;
mod render;

pub use board::{board_target, BoardWarp};
pub use dots::{
    dot_field_target, render_dot_field, DotFieldImage, DotFieldRenderOptions, DotFieldSpec,
    DotTruth,
};
pub use error::{Result, SimError};
pub use lens::{camera_with_fov, MAX_PERSPECTIVE_FOV_DEG};
pub use network::{simulate_network, NetworkSpec};
pub use noise::NoiseSpec;
pub use planar::{simulate_planar, PlanarSpec};
pub use render::{render_board, render_coded_board, MarkerCodes, RayMap, RenderOptions};

use collinear_io::{ObservationSet, SimulationTruth, TargetField};

/// A simulated capture: what an estimator may read (`observations`, `target`) and what it must
/// not (`truth`).
#[derive(Clone, Debug)]
pub struct Simulation {
    pub observations: ObservationSet,
    pub target: TargetField,
    pub truth: SimulationTruth,
}
