//! Calibration workflows built on the geometry and lens-model crates.
//!
//! Today: the planar-target path of the main job,
//! observations + target -> [`initialise_planar`] (a start for any lens: equidistant focal
//! search on plane-to-ray homographies, a Kannala-Brandt probe, the model fitted to it) -> [`refine_calibration`] (joint Levenberg-Marquardt over intrinsics and poses,
//! with a posteriori sigma0 and parameter standard deviations) -> [`Calibration`].
//! [`calibrate_planar`] runs the two in a line. Each stage takes and returns plain data.
//! [`calibrate_opencv`] is the drop-in for `cv::calibrateCamera`: OpenCV's model, flags
//! ([`OpenCvFlags`]), unweighted cost and reported statistics.
//! [`calibrate_psc`] is photogrammetric self-calibration: a robust first stage, data snooping
//! that removes and lists gross errors, and model selection over candidate lens models with
//! the table of what was tried ([`ModelTrial`]); a sagging board is detected and modelled by
//! a two-parameter warp ([`BoardWarp`], [`BoardWarpTest`]).
//! [`analyse_psc`] and [`analyse_calibration`] turn a calibration into the result file's
//! [`collinear_io::CalibrationResult`]: residuals, correlations, the sigma0 test
//! ([`sigma0_test`]), projection uncertainty ([`projection_uncertainty`]), capture diagnostics
//! with warnings ([`capture_diagnostics`]) and cross-validation on halves of the images.
//! [`calibrate_rig`] calibrates cameras rigidly mounted together (stereo pairs, multi-camera
//! heads) from synchronised views, as OpenCV's `stereoCalibrate`.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod analysis;
mod compare;
mod compare_stats;
mod crossval;
mod degenerate;
mod diagnostics;
mod error;
mod history;
mod init;
mod jackknife;
mod local_noise;
mod opencv;
mod problem;
mod psc;
mod random;
mod refine;
mod rig;
mod selection;
mod stats;
mod target_fit;
mod uncertainty;
mod verdict;
mod warp;
mod zhang;

pub use analysis::{analyse_calibration, analyse_psc, AnalysisOptions};
pub use compare::{
    projection_difference, projection_difference_at_pixels, projection_difference_where_valid,
    ProjectionDifference,
};
pub use compare_stats::{
    compare_calibrations, compare_parameters, f_sf, hotelling, jennrich_test,
    normal_two_sided_critical, projection_test, regularized_beta, CalibrationComparison,
    CompareOptions, CorrelationTest, HotellingTest, ParameterComparison, ParameterDifference,
    ParameterEstimate, ProjectionTest,
};
pub use crossval::compare_halves;
pub use degenerate::{copied_images, distinct_views, MIN_DISTINCT_VIEWS};
pub use diagnostics::{
    capture_diagnostics, capture_diagnostics_of, tilt_roll_deg, DiagnosedCamera, DiagnosticsOptions,
};
pub use error::{CalibError, Result};
pub use history::{
    analyse_history, analyse_parameter, DriftTest, History, HistoryOptions, ParameterHistory,
    StepTest, Trend,
};
pub use init::{
    camera_from_pinhole, initialise_planar, initialise_planar_closed_form,
    initialise_planar_holding, PlanarInit, PlanarStarts, PROBE_MODEL,
};
pub use jackknife::{
    understated_limit, JACKKNIFE_SCATTER_FACTOR, MIN_JACKKNIFE_IMAGES, UNDERSTATED_ALPHA,
};
pub use local_noise::{
    gross_error_threshold_px, measure_local_noise, measure_local_noise_about, ImageNoise,
    LocalNoise, GROSS_ERROR_SIGMAS, MAX_IMAGE_NOISE_RATIO, MIN_GROSS_ERROR_PX,
};
pub use opencv::{
    calibrate_opencv, calibrate_opencv_with, OpenCvCalibration, OpenCvFlags, OPENCV_INTRINSIC_NAMES,
};
pub use psc::{
    calibrate_psc, radial_residual_bins, BoardWarpTest, PscCalibration, PscOptions, RadialBin,
    RejectedObservation, SnoopingTest, WarpHalvesTest,
};
pub use refine::{
    check_adjustable, refine_calibration, Calibration, ImageResidualStats, RefineOptions,
};
pub use rig::{calibrate_rig, RigCalibration, RigCamera, RigCameraStart, RigFrame, RigOptions};
pub use selection::{
    first_pixel_without_ray, fold_note, group_significance, is_rational, pick_candidate,
    radial_verdict, strongest_correlation, t_values, term_groups, InformationCriterion, ModelRule,
    ModelTrial, Pick, ShearTest, TermTests, MIN_EFFECT_SIGMAS, RATIONAL_GROUP,
};
pub use stats::{chi_square_cdf, chi_square_quantile, sigma0_test};
pub use uncertainty::{
    calibration_uncertainty, intrinsic_covariance, projection_uncertainty,
    projection_uncertainty_at_distance, ProjectionUncertaintyMap,
};
pub use verdict::{
    first_fold_in_observed_region, network_verdict, noisy_images_warning,
    observed_projection_sigma_px, verdict, FAR_FACTOR, MAX_CORNER_NOISE_PX,
    MAX_GROSS_ERROR_FRACTION, MAX_PROJECTION_SIGMA_PX,
};
pub use warp::{BoardWarp, BoardWarpEstimate};
pub use zhang::{
    focal_from_homographies, intrinsics_from_homographies, pose_from_homography,
    pose_from_ray_homography,
};

use collinear_camera::LensModel;
use collinear_io::{ObservationSet, TargetField};

use crate::refine::check_adjustment_memory;

/// Calibrates one camera from observations of a planar target: closed-form initialisation, then
/// a joint refinement of the chosen lens model and all poses.
pub fn calibrate_planar(
    observations: &ObservationSet,
    target: &TargetField,
    model: LensModel,
    options: &RefineOptions,
) -> Result<Calibration> {
    refine::check_adjustable(&model)?;
    let names = model.param_names();
    let held: Vec<usize> = (0..names.len())
        .filter(|&i| options.fixed.iter().any(|f| f == names[i]))
        .collect();
    check_adjustment_memory(observations, model.num_params(), &options.lm)?;
    let init = initialise_planar_holding(observations, target, 0, model, &held)?;
    refine_calibration(
        observations,
        target,
        init.camera,
        &init.cam_from_target,
        options,
    )
}
