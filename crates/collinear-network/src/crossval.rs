//! Cross-validation of a network calibration: the chosen model adjusted on two disjoint halves
//! of the images, the two cameras compared over the image against what their own
//! uncertainties predict (`collinear_calib::compare_halves`, the planar route's comparison).
//!
//! Halves: the oriented images alternately, in the order of the result, so that both halves
//! see the field from all around. Each half starts from the full adjustment (its camera and
//! its poses), uses the same control, free parameters and weights, and the observations that
//! survived data snooping, adjusted by least squares without snooping again.
//!
//! Control used as surveyed is held fixed in the halves. Both halves rest on the same survey,
//! so its errors are common to them and largely cancel in the difference; with the survey as
//! weighted priors each half's covariance would carry that share, and the prediction would
//! count it twice. Simulated (tests/simulated.rs with CV_RUNS=30: 30 captures of 12 images,
//! 8 control points surveyed to 0.3 mm), mean (rms / predicted)^2 is 0.45 with weighted
//! control in the halves, 0.81 with it fixed (this module's choice), and 1.53 with free
//! network halves. Those are weak: a free network of 6 convergent images hardly determines
//! the principal distance (from scratch, c wanders by 50-300 px over captures and the bundle
//! often stops at its iteration limit; tests/simulated.rs), so its linearised covariance
//! understates the spread, while the full 12-image free network's matches Monte Carlo. A free
//! network's cross-validation therefore reports the difference and the prediction but no
//! expected range and no verdict.

use collinear_calib::compare_halves;
use collinear_io::CrossValidation;

use crate::error::{NetworkError, Result};
use crate::network::{
    adjust_network, poses_in_input_order, ControlUse, NetworkInput, NetworkOptions, NetworkResult,
};
use crate::selection::candidate_options;

/// Fewest oriented images per half: with fewer, a half's camera is too weak to compare.
pub const MIN_HALF_IMAGES: usize = 3;

/// The cross-validation of `full`, the adjustment of `input` with `options` (its control use
/// and weighting; the fixed parameters apply where `full`'s model has them, and must include
/// any the model choice held: B2 when [`crate::NetworkSelection::shear_test`] held it). `grid`
/// is the comparison grid (columns, rows) and
/// `alpha` the two-sided level of the expected range. Errors: fewer than
/// [`MIN_HALF_IMAGES`] oriented images per half, a half that cannot be adjusted (it sees too
/// little control, say), or a camera held fixed (nothing to compare).
pub fn cross_validate_network(
    input: &NetworkInput,
    options: &NetworkOptions,
    full: &NetworkResult,
    grid: (usize, usize),
    alpha: f64,
) -> Result<CrossValidation> {
    if full.images.len() < 2 * MIN_HALF_IMAGES {
        return Err(NetworkError::InvalidInput(format!(
            "cross-validation needs at least {} oriented images ({MIN_HALF_IMAGES} per half); the network has {}",
            2 * MIN_HALF_IMAGES,
            full.images.len()
        )));
    }
    if options.hold_camera {
        return Err(NetworkError::InvalidInput(
            "cross-validation compares self-calibrated cameras; this one was held".into(),
        ));
    }
    if full.intrinsics_covariance.is_none() {
        return Err(NetworkError::InvalidInput(
            "cross-validation needs the adjustment's intrinsics covariance, which it lacks".into(),
        ));
    }
    let cleaned = full.cleaned_input(input);
    let half = |parity: usize| -> Result<(NetworkResult, Vec<String>)> {
        let names: Vec<String> = full
            .images
            .iter()
            .enumerate()
            .filter(|(rank, _)| rank % 2 == parity)
            .map(|(_, (name, _))| name.clone())
            .collect();
        let mut half_input = cleaned.clone();
        half_input
            .observations
            .images
            .retain(|image| names.contains(&image.name));
        let initial_poses = poses_in_input_order(&full.images, &half_input);
        // The chosen model's fixed parameters (the caller adds any the model choice held, such
        // as a shear B2 below the noise) and the cleaned data's cost, as the model choice
        // fitted it, from the full solution.
        let chosen = candidate_options(options, full.camera.model)?;
        let half_options = NetworkOptions {
            initial_camera: Some(full.camera.clone()),
            initial_poses: Some(initial_poses),
            control: match options.control {
                ControlUse::AsSurveyed => ControlUse::Fixed,
                other => other,
            },
            ..chosen
        };
        let result = adjust_network(&half_input, &half_options).map_err(|e| {
            NetworkError::InvalidInput(format!(
                "cross-validation: half {} ({} images) could not be adjusted: {e}",
                parity + 1,
                names.len()
            ))
        })?;
        Ok((result, names))
    };
    let (a, names_a) = half(0)?;
    let (b, names_b) = half(1)?;
    let covariance = |r: &NetworkResult| {
        r.intrinsics_covariance.clone().ok_or_else(|| {
            NetworkError::InvalidInput(
                "cross-validation: a half has no intrinsics covariance".into(),
            )
        })
    };
    let (cov_a, cov_b) = (covariance(&a)?, covariance(&b)?);
    let split = format!(
        "alternating images: {} and {} of {} oriented images",
        names_a.len(),
        names_b.len(),
        full.images.len()
    );
    let mut record = compare_halves(
        [(&a.camera, &cov_a), (&b.camera, &cov_b)],
        &full.camera,
        grid,
        alpha,
        split,
        [names_a, names_b],
    )
    .map_err(|e| NetworkError::InvalidInput(format!("cross-validation: {e}")))?;
    // Free-network halves differ by more than their covariances predict (module notes): the
    // numbers stand, the verdict would raise false alarms.
    if options.control == ControlUse::FreeNetwork {
        record.expected_range_px = None;
        record.consistent = None;
    }
    Ok(record)
}
