//! Cross-validation: the same model calibrated on two disjoint halves of the images, compared
//! over the image, against what the halves' own uncertainties predict.
//!
//! Halves: the posed images alternately (1st, 3rd, ... and 2nd, 4th, ...), so that both see
//! the sensor alike. Each half starts from the full solution (camera and its own poses) and is
//! adjusted with the same free intrinsics and weighting.
//!
//! Prediction. To first order the rotation-compensated difference over the grid is
//! d = P (G_B e_B - G_A e_A) with e the two (independent) intrinsics errors and P, G as in
//! [`crate::uncertainty`]; its covariance is C = P G (Sigma_A + Sigma_B) G^T P. The measured
//! mean square over the V grid cells is d^T d / V, with expectation tr(C) / V: the predicted
//! rms is sqrt(tr C / V). d^T d is a weighted sum of chi-square(1) variables (weights the
//! eigenvalues of C); Satterthwaite's approximation treats it as tr(C) / nu * chi-square(nu)
//! with nu = tr(C)^2 / tr(C^2) (the effective number of independent error modes, a few: the
//! intrinsics' errors move the grid coherently). So the measured rms lies in
//! predicted * sqrt(q / nu) for q between the alpha/2 and 1 - alpha/2 quantiles of
//! chi-square(nu), with probability 1 - alpha when the model and the sigmas are right. A
//! difference above that range says the halves disagree by more than noise: a too small lens
//! model, a non-rigid or non-flat target, or too optimistic sigmas.

use collinear_camera::Camera;
use collinear_geom::LmOptions;
use collinear_io::{CameraRecord, CrossValidation, ImageGrid, ObservationSet, TargetField};
use nalgebra::DMatrix;

use crate::refine::{refine_core, RefineSetup, Weighting};
use crate::stats::chi_square_quantile;
use crate::uncertainty::{effective_dof, intrinsic_covariance, linearise_grid};
use crate::{projection_difference_where_valid, CalibError, Calibration, Result};

/// Fewest posed images per half.
const MIN_HALF: usize = 3;

#[allow(clippy::too_many_arguments)]
pub(crate) fn cross_validate(
    observations: &ObservationSet,
    target: &TargetField,
    calibration: &Calibration,
    weighting: Weighting,
    grid: (usize, usize),
    alpha: f64,
    lm: &LmOptions,
) -> Result<CrossValidation> {
    let posed: Vec<usize> = (0..calibration.cam_from_target.len())
        .filter(|&i| calibration.cam_from_target[i].is_some())
        .collect();
    if posed.len() < 2 * MIN_HALF {
        return Err(CalibError::TooFewImages {
            usable: posed.len(),
            total: observations.images.len(),
            needed: 2 * MIN_HALF,
            hint: "cross-validation splits the images into two halves that are each calibrated"
                .into(),
        });
    }
    let free: Vec<usize> = (0..calibration.param_sigmas.len())
        .filter(|&i| calibration.param_sigmas[i] > 0.0)
        .collect();
    let setup = RefineSetup {
        free_intrinsics: free,
        fx_from_fy: None,
        // Each half estimates its own warp of the board, as the full calibration did.
        board_warp: calibration.board_warp.map(|e| e.warp),
        weighting,
        lm,
    };
    let half = |parity: usize| -> Result<Calibration> {
        let mut poses = vec![None; calibration.cam_from_target.len()];
        for (rank, &i) in posed.iter().enumerate() {
            if rank % 2 == parity {
                poses[i] = calibration.cam_from_target[i];
            }
        }
        Ok(refine_core(
            observations,
            target,
            calibration.camera.clone(),
            &poses,
            &setup,
        )?
        .calibration)
    };
    // Independent adjustments: one per core.
    let (a, b) = rayon::join(|| half(0), || half(1));
    let (a, b) = (a?, b?);
    let names = |parity: usize| -> Vec<String> {
        posed
            .iter()
            .enumerate()
            .filter(|(rank, _)| rank % 2 == parity)
            .map(|(_, &i)| observations.images[i].name.clone())
            .collect()
    };
    compare_halves(
        [
            (&a.camera, &intrinsic_covariance(&a)),
            (&b.camera, &intrinsic_covariance(&b)),
        ],
        &calibration.camera,
        grid,
        alpha,
        format!(
            "alternating images: {} and {} of {} posed images",
            posed.len().div_ceil(2),
            posed.len() / 2,
            posed.len()
        ),
        [names(0), names(1)],
    )
}

/// The cross-validation record of two cameras calibrated on disjoint halves of the images
/// (each with its a posteriori intrinsics covariance, model order): their rotation-compensated
/// projection difference over a `grid` of the image where both map, against the prediction of
/// the module notes, linearised at `reference` (the calibration on all images). `split`
/// describes how the images were divided and `halves` names them. Errors: cameras of
/// different models or sizes, or a covariance of the wrong size.
pub fn compare_halves(
    [(a, cov_a), (b, cov_b)]: [(&Camera, &DMatrix<f64>); 2],
    reference: &Camera,
    grid: (usize, usize),
    alpha: f64,
    split: String,
    halves: [Vec<String>; 2],
) -> Result<CrossValidation> {
    if a.model != reference.model || b.model != reference.model {
        return Err(CalibError::InvalidInput(format!(
            "cross-validation: the halves are {} and {}, the reference {}; compare one model",
            a.model.name(),
            b.model.name(),
            reference.model.name()
        )));
    }
    let n = reference.params.len();
    for cov in [cov_a, cov_b] {
        if cov.shape() != (n, n) {
            return Err(CalibError::InvalidInput(format!(
                "cross-validation: a {}x{} covariance for the {n} parameters of {}",
                cov.nrows(),
                cov.ncols(),
                reference.model.name()
            )));
        }
    }
    let (cols, rows) = grid;
    // The halves extrapolate to the sensor corners differently: compare where both can map.
    let diff = projection_difference_where_valid(a, b, cols, rows, true)?;
    let grid_px = crate::uncertainty::grid_pixels(a, cols, rows);
    let values = grid_px
        .iter()
        .map(|q| {
            diff.pixels
                .iter()
                .position(|p| (p - q).norm() < 1e-9)
                .map(|k| diff.differences_px[k])
        })
        .collect();

    let lin = linearise_grid(reference, cols, rows)?;
    let c = lin.covariance(&(cov_a + cov_b), true);
    let cells = lin.valid.len() as f64;
    let predicted = (c.trace().max(0.0) / cells).sqrt();
    let nu = effective_dof(&c);
    let (effective_dof, expected_range_px, consistent) = if nu.is_finite() {
        let lo = predicted * (chi_square_quantile(0.5 * alpha, nu)? / nu).sqrt();
        let hi = predicted * (chi_square_quantile(1.0 - 0.5 * alpha, nu)? / nu).sqrt();
        (
            Some(nu),
            Some([lo, hi]),
            Some(diff.rms_px >= lo && diff.rms_px <= hi),
        )
    } else {
        (None, None, None)
    };
    Ok(CrossValidation {
        split,
        halves,
        cameras: [CameraRecord::from(a), CameraRecord::from(b)],
        difference: ImageGrid { cols, rows, values },
        fit_rotation: true,
        rms_px: diff.rms_px,
        max_px: diff.max_px,
        predicted_rms_px: Some(predicted),
        effective_dof,
        expected_range_px,
        consistent,
    })
}
