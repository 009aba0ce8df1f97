//! psc on wide and fisheye lenses, from nothing but the image size: the default candidates
//! include the fisheye families, the start assumes no lens type, and the chosen model's
//! projection agrees with the truth within what its own covariance predicts.

mod common;

use collinear_calib::{
    calibrate_psc, calibration_uncertainty, projection_difference_at_pixels, PscOptions,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use nalgebra::Vector2;

const SIZE: ImageSize = ImageSize {
    width: 1280,
    height: 960,
};

/// psc with the defaults on 20 simulated views (0.3 px noise, no outliers) of `truth`: the
/// chosen model, and its projection difference to the truth over the observed pixels (rotation
/// fitted; beyond them a fisheye model extrapolates, and families differ there by pixels),
/// against the rms projection uncertainty its covariance predicts over a 16 x 12 grid (which
/// includes the less constrained image corners, so it is the larger of the two).
fn calibrate(truth: &Camera, seed: u64) -> (LensModel, f64, f64) {
    let mut spec = common::capture_spec(truth.clone(), 0.3, 0.0, 20, seed);
    // A board spans a smaller share of a fisheye's field of view, as in a real capture.
    if !truth.model.is_perspective() {
        spec.fill = (0.25, 0.45);
    }
    let sim = collinear_sim::simulate_planar(&spec).unwrap();
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    common::print_table(&psc);
    let chosen = &psc.calibration;
    let observed: Vec<Vector2<f64>> = sim
        .observations
        .images
        .iter()
        .flat_map(|image| image.points.iter().map(|p| Vector2::new(p.u, p.v)))
        .collect();
    let difference =
        projection_difference_at_pixels(truth, &chosen.camera, &observed, true).unwrap();
    let predicted = calibration_uncertainty(chosen, 16, 12).unwrap();
    eprintln!(
        "{} truth: chose {}, difference rms {:.4} px, predicted {:.4} px",
        truth.model, chosen.camera.model, difference.rms_px, predicted.rms_px
    );
    (chosen.camera.model, difference.rms_px, predicted.rms_px)
}

/// The rms of a projection difference whose coordinates are Gaussian with the predicted rms
/// exceeds 2.5 times it with negligible probability for hundreds of grid points, even with
/// their correlations; a small model error of a near family (a fraction of the noise) is
/// allowed on top.
fn assert_within_prediction(truth: &Camera, difference: f64, predicted: f64) {
    let bound = 2.5 * predicted + 0.05;
    assert!(
        difference < bound,
        "{}: difference {difference:.4} px > {bound:.4} px (predicted {predicted:.4} px)",
        truth.model
    );
}

/// A Kannala-Brandt fisheye seeing about 210 degrees across the diagonal: no perspective model
/// can hold it, psc picks a fisheye family by itself and lands in the right minimum.
#[test]
fn psc_chooses_a_fisheye_model_for_a_fisheye_lens() {
    let truth = Camera::new(
        LensModel::KB4,
        vec![401.3, 400.6, 639.2, 481.4, 0.021, -0.0032, 4.1e-4, -2.8e-5],
        SIZE,
    )
    .unwrap();
    let (model, difference, predicted) = calibrate(&truth, 11);
    assert!(!model.is_perspective(), "chose {model}");
    assert_within_prediction(&truth, difference, predicted);
}

/// A double-sphere lens (Usenko et al.'s model, about 190 degrees): again a fisheye family, and
/// the right minimum.
#[test]
fn psc_chooses_a_fisheye_model_for_a_double_sphere_lens() {
    let truth = Camera::new(
        LensModel::DoubleSphere,
        vec![330.0, 329.4, 644.8, 476.6, -0.18, 0.59],
        SIZE,
    )
    .unwrap();
    let (model, difference, predicted) = calibrate(&truth, 12);
    assert!(!model.is_perspective(), "chose {model}");
    assert_within_prediction(&truth, difference, predicted);
}

/// An ordinary perspective lens (about 80 degrees, barrel distortion) keeps a perspective
/// model: the fisheye candidates, adjusted because the corners reach beyond 45 degrees, do not
/// beat it by the family margin.
#[test]
fn psc_keeps_a_perspective_model_for_a_perspective_lens() {
    let truth = common::true_camera();
    let (model, difference, predicted) = calibrate(&truth, 13);
    assert!(model.is_perspective(), "chose {model}");
    assert_within_prediction(&truth, difference, predicted);
}

/// The case of the field-of-view sweep (examples/fov_sweep.rs, seed 1) that used to end 1.8 px
/// from the truth: a 110-degree Kannala-Brandt lens on which opencv5 fits the observations to
/// the noise. Its fisheye candidates were never adjusted (a perspective model passed every
/// test), and the fisheye families' insignificant fx - fy ruled them all out; now the fisheye
/// families compete and the result lies within its own prediction.
#[test]
fn psc_finds_the_right_minimum_on_a_110_degree_fisheye() {
    let truth = collinear_sim::camera_with_fov(LensModel::KB4, 110.0, SIZE).unwrap();
    let (model, difference, predicted) = calibrate(&truth, 1);
    assert!(!model.is_perspective(), "chose {model}");
    assert_within_prediction(&truth, difference, predicted);
}
