//! collinear-network: photogrammetric network adjustment with self-calibration, for 3D target
//! fields with control, check and free points (PhotoModeler/DBAT-style projects).
//!
//! - [`adjust_network`]: one camera (a Brown model with a chosen set of free parameters), every
//!   image pose and every object point, from nothing but the image size and the control points
//!   ([`init`]); control as weighted priors, fixed, or a free network with inner constraints
//!   ([`ControlUse`]).
//! - [`NetworkResult`]: sigma0, redundancy, the camera's sigmas in pixels and in the
//!   photogrammetric millimetre view, point sigmas, and the check-point analysis
//!   ([`CheckAnalysis`]: similarity onto control, check residuals and RMSE, distances);
//!   [`NetworkResult::to_check_point_report`] gives collinear-io's record.
//! - [`snooping`]: data snooping after the robust stage (on by default): gross errors
//!   removed and listed in [`NetworkResult::rejected`] ([`NetworkRejection`]), with how they
//!   were tested in [`NetworkResult::snooping`].
//! - [`scale`]: scale bars set the scale of a free network (generalised least squares with
//!   the network's covariance of the bar lengths) or check the control's scale
//!   ([`NetworkResult::scale_bars`]).
//! - [`select_network_model`]: the lens model chosen among Brown candidates by AIC (or BIC) and the
//!   significance of their terms, with the table of what was tried;
//!   [`NetworkResult::image_residuals`] gives every observation's residual.
//! - [`cross_validate_network`]: the chosen model on two halves of the images, compared over
//!   the image against the halves' predicted uncertainty.
//! - [`correction`]: cameras in PhotoModeler's and DBAT's correction convention and their
//!   conversion to and from collinear's distorting Brown model.
//! - [`dbat`]: the bundle in DBAT's own formulation (correction camera, corrected-mm residual,
//!   dense normal equations), which reproduces DBAT's published self-calibration of
//!   prague2016/cam to its printed digits (tests/prague2016.rs, examples/prague2016.rs).
//! - [`network_from_pm`], [`PmProject`]: the input from PhotoModeler exports (collinear-io
//!   reads the files).
//!
//! Frames and units follow `docs/conventions.md`: poses are `cam_from_world`, pixels have
//! (0, 0) at the centre of the top-left pixel, object space is in the target's units.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
// Small dense kernels index several arrays by the same row/column; iterator zips read worse.
#![allow(clippy::needless_range_loop)]
// `!(x > 0.0)` is the deliberate NaN-rejecting form of the range checks.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod correction;
mod crossval;
pub mod dbat;
pub mod error;
pub mod init;
mod network;
mod photomodeler;
pub mod scale;
mod selection;
pub mod snooping;
mod stats;

pub use correction::{
    correction_param_names, from_brown, to_brown, ConversionReport, CorrectionCamera,
};
pub use crossval::{cross_validate_network, MIN_HALF_IMAGES};
pub use dbat::{correction_bundle, CorrectionBundleOptions, CorrectionBundleResult};
pub use error::{NetworkError, Result};
pub use network::{
    adjust_network, millimetre_view, poses_in_input_order, AdjustedPoint, ControlUse, NetworkInput,
    NetworkOptions, NetworkResult,
};
pub use photomodeler::{network_from_pm, PmProject};
pub use selection::{select_network_model, NetworkResidual, NetworkSelection};
pub use snooping::{familywise_critical_value, NetworkRejection, SnoopingReport};
// The test kind is psc's, so that both routes report it alike.
pub use collinear_calib::SnoopingTest;
pub use stats::{distance_stats, CheckAnalysis, ControlScale, DistanceStats};
