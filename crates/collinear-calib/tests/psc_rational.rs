//! opencv8 (OpenCV's rational model) as a psc candidate: the selection rules choose it for a
//! wide-angle lens whose distortion a polynomial in r^2 cannot follow, and not for an ordinary
//! opencv5 lens.

mod common;

use collinear_calib::{calibrate_psc, PscOptions};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::rotation::angle_axis_to_matrix;
use collinear_sim::Simulation;
use nalgebra::{DMatrix, DVector, Vector2, Vector3};

fn simulate(truth: Camera, num_images: usize, seed: u64) -> Simulation {
    common::simulate_capture(truth, 0.3, 0.0, num_images, seed)
}

/// A wide-angle lens (1280 x 960, fx = 650, corners 63 degrees off axis, diagonal field of view
/// about 127 degrees) with a strong rational denominator: the best k1..k3 polynomial leaves up
/// to ~2 px of radial error at the corners (checked offline by a least-squares fit of the
/// distortion curve), far above the 0.3 px noise, so opencv5 fails the radial test and opencv8
/// is chosen.
#[test]
fn psc_chooses_opencv8_for_a_wide_rational_lens() {
    let opencv8 = LensModel::from_name("opencv8").unwrap();
    let truth = Camera::new(
        opencv8,
        vec![
            600.0, 599.0, 641.3, 478.2, 0.5, 0.05, 4e-4, -3e-4, 0.001, 0.8, 0.15, 0.005,
        ],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap();
    let sim = simulate(truth.clone(), 20, 5);
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    common::print_table(&psc);
    assert_eq!(
        psc.calibration.camera.model, opencv8,
        "{}",
        psc.chosen_reason
    );
    // Chosen by the rule, not as the fallback: its k1..k6 group is not t-tested, and no
    // polynomial passes the radial test.
    assert!(
        psc.model_table[psc.chosen].acceptable,
        "{}",
        psc.chosen_reason
    );
    assert!(
        !psc.chosen_reason.contains("NO candidate"),
        "{}",
        psc.chosen_reason
    );
    let opencv5 = LensModel::from_name("opencv5").unwrap();
    let row5 = psc.model_table.iter().find(|t| t.model == opencv5).unwrap();
    assert!(!row5.acceptable, "{}", row5.note);
    // The projection difference to the truth, where the data are: every observed pixel's true
    // ray projected by the estimate (the fitted rational model is not meant to extrapolate
    // beyond the covered radius, where its denominator may even vanish). 20 images of 54 points
    // at 0.3 px determine the projection there to a few hundredths of a pixel; 0.1 px rms is
    // several predicted sigmas and a third of the noise.
    // As `projection_difference`, the rotation between the two camera frames is fitted first
    // (a principal-point error that a rotation of every pose absorbs moves no reconstruction;
    // here it is ~0.36 px, one sigma of cx, cy). Gauss-Newton on the angle-axis, numeric
    // Jacobian: a 3-parameter fit of a smooth function.
    let estimate = &psc.calibration.camera;
    let samples: Vec<(Vector3<f64>, Vector2<f64>)> = sim
        .observations
        .images
        .iter()
        .flat_map(|image| image.points.iter())
        .map(|p| {
            let px = Vector2::new(p.u, p.v);
            (truth.unproject(&px).unwrap(), px)
        })
        .collect();
    let residuals = |w: &Vector3<f64>| -> DVector<f64> {
        let r = angle_axis_to_matrix(w);
        let mut out = DVector::zeros(2 * samples.len());
        for (k, (ray, px)) in samples.iter().enumerate() {
            let d = estimate.project(&(r * ray)).unwrap() - px;
            out[2 * k] = d.x;
            out[2 * k + 1] = d.y;
        }
        out
    };
    let mut w = Vector3::zeros();
    for _ in 0..5 {
        let r0 = residuals(&w);
        let mut j = DMatrix::zeros(r0.len(), 3);
        for c in 0..3 {
            let mut step = w;
            step[c] += 1e-7;
            j.set_column(c, &((residuals(&step) - &r0) / 1e-7));
        }
        let dw = (j.transpose() * &j)
            .lu()
            .solve(&(-j.transpose() * &r0))
            .unwrap();
        w += Vector3::new(dw[0], dw[1], dw[2]);
    }
    let r = residuals(&w);
    let d2: Vec<f64> = (0..samples.len())
        .map(|k| r[2 * k].powi(2) + r[2 * k + 1].powi(2))
        .collect();
    let rms = (d2.iter().sum::<f64>() / d2.len() as f64).sqrt();
    let max = d2.iter().cloned().fold(0.0, f64::max).sqrt();
    eprintln!(
        "projection difference to truth over the observed pixels (rotation fitted): rms {rms:.4} px, max {max:.4} px; rejected {}",
        psc.rejected.len()
    );
    assert!(rms < 0.1, "rms {rms}");
}

/// The opencv5 truth of the other calibration tests: polynomial models pass the radial test,
/// so the rational candidate is not acceptable whatever its criterion, and psc does not
/// choose it.
#[test]
fn psc_does_not_choose_opencv8_for_an_opencv5_lens() {
    let sim = simulate(common::true_camera(), 12, 17);
    let psc = calibrate_psc(&sim.observations, &sim.target, &PscOptions::default()).unwrap();
    common::print_table(&psc);
    let opencv8 = LensModel::from_name("opencv8").unwrap();
    let row8 = psc.model_table.iter().find(|t| t.model == opencv8).unwrap();
    assert!(!row8.acceptable, "{}", row8.note);
    assert!(psc
        .model_table
        .iter()
        .any(|t| t.model != opencv8 && t.radial_test_passed));
    if row8.radial_test_passed && row8.terms_significant {
        assert!(row8.note.contains("not needed"), "{}", row8.note);
    }
    assert_ne!(
        psc.calibration.camera.model, opencv8,
        "{}",
        psc.chosen_reason
    );
}
