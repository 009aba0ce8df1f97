//! Model selection for a simulated network with known truth, and the residuals of the result.

use collinear_calib::ModelRule;
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_network::{select_network_model, NetworkInput, NetworkOptions};
use collinear_sim::{simulate_network, NetworkSpec, NoiseSpec};

/// A network whose images reach the sensor's corners (radius up to ~0.9 of the half
/// diagonal), so K2 and the decentering of the true brown-k2-p camera are determinable.
fn input(camera: Camera) -> NetworkInput {
    let sim = simulate_network(&NetworkSpec {
        camera,
        units: "mm".into(),
        num_points: 120,
        extent: [3000.0, 2000.0],
        relief: 500.0,
        num_stations: 12,
        distance: 2200.0,
        elevation_deg: 45.0,
        rolls: true,
        num_control: 8,
        num_check: 8,
        survey_sigma: 0.5,
        free_approx_sigma: 50.0,
        noise: NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        },
        seed: 3,
    })
    .unwrap();
    NetworkInput {
        observations: sim.observations,
        target: sim.target,
        default_sigma_px: 0.3,
    }
}

/// The true model is brown-k2-p: brown-k1 leaves a radial error (much larger BIC), brown-k3
/// and brown-k3-p add an insignificant K3 (true value 0), so the rule picks brown-k2-p. The
/// chosen adjustment's image residuals have the rms that sigma0 implies: sum |v|^2 =
/// sigma0^2 * sigma^2 * redundancy (up to the control priors' small share), to 5%.
#[test]
fn the_true_model_is_chosen_and_residuals_match_sigma0() {
    let truth = Camera::new(
        LensModel::from_name("brown-k2-p").unwrap(),
        vec![768.0, 646.0, 475.0, -0.18, 0.05, 3e-4, -4e-4],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap();
    let input = input(truth);
    let candidates: Vec<LensModel> = ["brown-k1", "brown-k2-p", "brown-k3", "brown-k3-p"]
        .iter()
        .map(|n| LensModel::from_name(n).unwrap())
        .collect();
    let selection = select_network_model(
        &input,
        &NetworkOptions::default(),
        &candidates,
        &ModelRule::default(),
    )
    .unwrap();
    let names: Vec<String> = selection.trials.iter().map(|t| t.model.name()).collect();
    assert_eq!(
        selection.trials[selection.chosen].model.name(),
        "brown-k2-p",
        "{:?}",
        selection
            .trials
            .iter()
            .map(|t| (t.model.name(), t.bic, t.terms_significant, t.note.clone()))
            .collect::<Vec<_>>()
    );
    assert_eq!(names, ["brown-k1", "brown-k2-p", "brown-k3", "brown-k3-p"]);
    assert!(selection.trials[0].bic > selection.trials[1].bic + 100.0);
    assert!(!selection.trials[2].terms_significant);
    assert!(selection.reason.contains("brown-k2-p"));
    // The binned radial test: K1 alone leaves the K2 pattern (-0.05 at the corners' radius is
    // several pixels), which bins of a few hundred residuals at 0.3 px resolve many times
    // over; the true model leaves none.
    let k1 = &selection.trials[0];
    assert!(!k1.radial_test_passed && !k1.acceptable, "{}", k1.note);
    assert_eq!(k1.radial_bins.len(), 10);
    let chosen = &selection.trials[selection.chosen];
    assert!(chosen.radial_test_passed, "{}", chosen.note);

    let r = &selection.result;
    let residuals = r.image_residuals(&input);
    let count: usize = residuals.iter().map(Vec::len).sum();
    assert_eq!(count, r.num_image_points);
    let sum_sq: f64 = residuals
        .iter()
        .flatten()
        .map(|p| p.residual_px.norm_squared())
        .sum();
    // The trial's rms is that of these residuals, as OpenCV reports it.
    let rms = (sum_sq / count as f64).sqrt();
    assert!(
        (chosen.rms_px - rms).abs() < 1e-12 * rms,
        "{} vs {rms}",
        chosen.rms_px
    );
    let expected = r.sigma0 * r.sigma0 * 0.09 * r.redundancy as f64;
    assert!(
        (sum_sq / expected - 1.0).abs() < 0.05,
        "sum of squares {sum_sq} vs {expected}"
    );
}

#[test]
fn bad_selection_options_are_errors() {
    let truth = Camera::new(
        LensModel::from_name("brown-k1").unwrap(),
        vec![768.0, 646.0, 475.0, -0.1],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap();
    let input = input(truth);
    let options = NetworkOptions::default();
    let err = select_network_model(&input, &options, &[], &ModelRule::default()).unwrap_err();
    assert!(err.to_string().contains("no candidate"), "{err}");
    let k1 = [LensModel::from_name("brown-k1").unwrap()];
    let err = select_network_model(
        &input,
        &options,
        &k1,
        &ModelRule {
            t_critical: 0.0,
            ..ModelRule::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("t_critical"), "{err}");
    // A candidate that is not Brown fails; with no other candidate its error is returned.
    let err = select_network_model(
        &input,
        &options,
        &[LensModel::PinholeSquare],
        &ModelRule::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("not a Brown model"), "{err}");
}

/// Brown's shear is estimated only when the largest candidate's B2 moves the observations by
/// at least the noise (psc's rule): a true B2 = 3e-3 (0.3 px at 100 px from cy, at 0.3 px
/// noise) is kept and estimated within 4 sigma; with no shear the B2 candidate is adjusted
/// again with B2 held at 0 and its terms are tested without it.
#[test]
fn the_shear_is_held_unless_it_moves_the_observations_beyond_the_noise() {
    let candidates: Vec<LensModel> = ["brown-k2-p", "brown-k2-p-b"]
        .iter()
        .map(|n| LensModel::from_name(n).unwrap())
        .collect();
    let sheared = candidates[1];
    for shear in [3e-3, 0.0] {
        let truth = Camera::new(
            sheared,
            vec![768.0, 646.0, 475.0, -0.18, 0.05, 3e-4, -4e-4, 0.0, shear],
            ImageSize {
                width: 1280,
                height: 960,
            },
        )
        .unwrap();
        let selection = select_network_model(
            &input(truth),
            &NetworkOptions::default(),
            &candidates,
            &ModelRule::default(),
        )
        .unwrap();
        let test = selection.shear_test.expect("the largest candidate has B2");
        let trial = &selection.trials[1];
        let names: Vec<&str> = trial.t_values.iter().map(|(n, _)| n.as_str()).collect();
        if shear != 0.0 {
            assert!(!test.held && test.effect_sigmas > 1.5, "{test:?}");
            assert_eq!(selection.trials[selection.chosen].model, sheared);
            let r = &selection.result;
            let (b2, sigma) = (r.camera.params[8], r.intrinsics_sigma[8]);
            assert!((b2 - shear).abs() < 4.0 * sigma, "B2 {b2} +- {sigma}");
            assert!(names.contains(&"B2"), "{names:?}");
        } else {
            assert!(test.held && test.effect_sigmas < 0.5, "{test:?}");
            assert!(trial.note.starts_with("B2 held at 0"), "{}", trial.note);
            assert!(!names.contains(&"B2"), "{names:?}");
            assert!(
                selection.reason.contains("B2 held at 0"),
                "{}",
                selection.reason
            );
        }
    }
}
