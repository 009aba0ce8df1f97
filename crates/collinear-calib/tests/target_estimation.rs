//! psc with the target points estimated: a sagging board with gross errors, against the truth.

mod common;

use collinear_calib::{
    analyse_psc, calibrate_psc, projection_difference, AnalysisOptions, PscOptions,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::ObservationSet;
use collinear_sim::{simulate_planar, BoardWarp, NoiseSpec, PlanarSpec, Simulation};

fn truth() -> Camera {
    Camera::new(
        LensModel::Brown {
            radial: 2,
            decentering: false,
            affinity: false,
        },
        vec![760.0, 652.0, 471.0, -0.2, 0.06],
        ImageSize {
            width: 1280,
            height: 960,
        },
    )
    .unwrap()
}

/// Exact observations of 20 views of a 9 x 6 board, 30 mm squares, warped by `warp`.
fn exact(warp: BoardWarp) -> Simulation {
    let exact = NoiseSpec {
        sigma_px: 0.0,
        ..NoiseSpec::default()
    };
    simulate_planar(&PlanarSpec {
        warp,
        ..PlanarSpec::chessboard_capture(truth(), exact, 20, 21)
    })
    .unwrap()
}

/// Every 50th observation (2%) displaced by 5 to 30 px in a direction that turns with its index.
fn with_outliers(obs: &ObservationSet) -> ObservationSet {
    let mut out = obs.clone();
    let mut k = 0usize;
    for image in &mut out.images {
        for p in &mut image.points {
            if k % 50 == 17 {
                let length = 5.0 + 25.0 * ((k * 37) % 100) as f64 / 100.0;
                let angle = k as f64 * 2.4;
                p.u += length * angle.cos();
                p.v += length * angle.sin();
            }
            k += 1;
        }
    }
    out
}

/// The true model as the only candidate: this test is about the target, not model selection
/// (and one candidate keeps it fast). Without target estimation the board is taken as flat
/// (psc's two-parameter warp off: tests/board_warp.rs covers it), so that the comparison shows
/// what an unmodelled sag costs.
fn options(estimate_target: bool) -> PscOptions {
    PscOptions {
        sigma_px: Some(0.3),
        estimate_target,
        board_warp: false,
        candidates: vec![truth().model],
        ..PscOptions::default()
    }
}

/// A board sagging 1 mm at its centre (0.5 mm along each axis) and 2% gross errors (5 to 30 px),
/// with the same 0.3 px noise as a clean capture of the same poses, over 2 noise draws.
/// Estimating the target keeps the projection difference to the truth within 1.5x of the clean
/// captures' (pooled rms over the draws; the 150 extra point unknowns raise the predicted
/// uncertainty by ~1.16x, and a single draw's rms scatters by a factor up to ~2 because one error mode,
/// the focal length, dominates: hence the pooling); without it the sag biases the intrinsics
/// and the difference is many times larger.
#[test]
fn estimating_the_target_absorbs_a_sagging_board() {
    let clean = exact(BoardWarp::default());
    let sag = exact(BoardWarp {
        x_sag: 0.5,
        y_sag: 0.5,
    });
    for (a, b) in clean
        .observations
        .images
        .iter()
        .zip(&sag.observations.images)
    {
        assert_eq!(a.points.len(), b.points.len(), "same poses, same points");
    }
    let truth = truth();
    let diff = |obs: &ObservationSet, estimate: bool| {
        let psc = calibrate_psc(obs, &clean.target, &options(estimate)).unwrap();
        let d = projection_difference(&truth, &psc.calibration.camera, 16, 12, true).unwrap();
        (d.rms_px, psc)
    };
    let (mut clean_sq, mut plain_sq, mut estimated_sq) = (0.0, 0.0, 0.0);
    let mut last = None;
    for seed in [77, 78] {
        let clean_obs = common::with_noise(&clean, 0.3, seed);
        let dirty_obs = with_outliers(&common::with_noise(&sag, 0.3, seed));
        let (clean_rms, _) = diff(&clean_obs, false);
        let (plain_rms, plain) = diff(&dirty_obs, false);
        // The sag is seen as extra residual: sigma0 above 1 without estimation.
        assert!(plain.calibration.sigma0 > 1.05);
        let (estimated_rms, estimated) = diff(&dirty_obs, true);
        eprintln!(
            "seed {seed}: projection difference to the truth: clean {clean_rms:.4} px, sag + outliers {plain_rms:.4} px, with target estimation {estimated_rms:.4} px; rejected {} / {}",
            plain.rejected.len(),
            estimated.rejected.len(),
        );
        clean_sq += clean_rms * clean_rms;
        plain_sq += plain_rms * plain_rms;
        estimated_sq += estimated_rms * estimated_rms;
        last = Some((dirty_obs, estimated));
    }
    let ratio = (estimated_sq / clean_sq).sqrt();
    let plain_ratio = (plain_sq / clean_sq).sqrt();
    eprintln!("pooled: with estimation {ratio:.2}x the clean value, without {plain_ratio:.1}x");
    assert!(ratio < 1.5);
    assert!(plain_ratio > 3.0);
    let Some((dirty_obs, estimated)) = last else {
        unreachable!()
    };
    // The estimated board has the sag: centre (ids 22, 31) minus the mean of the four corners,
    // 1 mm in the truth. A plausibility check, not a precision one: the board's bowl trades
    // against the radial distortion, so its shape is known to a few tenths of a mm only.
    let target = estimated.target.as_ref().unwrap();
    let z = |id: u32| target.point(id).unwrap().xyz[2];
    let sag_mm = 0.5 * (z(22) + z(31)) - 0.25 * (z(0) + z(8) + z(45) + z(53));
    eprintln!("estimated sag {sag_mm:.3} mm (truth 1 mm)");
    assert!((sag_mm - 1.0).abs() < 0.3);
    // The analysis runs on the estimated target, and the sigma0 test passes.
    let r = analyse_psc(
        &dirty_obs,
        &clean.target,
        &estimated,
        &AnalysisOptions::default(),
    )
    .unwrap();
    for w in &r.warnings {
        eprintln!("warning {}: {}", w.code, w.message);
    }
    assert!(r.sigma0_test.as_ref().unwrap().passed);
}

/// The estimated board points' sigmas (relative to the datum points, which sit at corners the
/// sag does not move, so the truth is in the same frame) against Monte Carlo: over noise
/// draws on the same poses, the mean of ((estimate - truth) / sigma)^2 over every estimated
/// coordinate is 1 within the issue's ~20% in sigma ([0.64, 1.44] in variance). The result
/// file carries the points with those sigmas.
#[test]
fn estimated_point_sigmas_match_monte_carlo() {
    let sag = exact(BoardWarp {
        x_sag: 0.5,
        y_sag: 0.5,
    });
    let truth_xyz = |id: u32| sag.truth.points.iter().find(|p| p.id == id).unwrap().xyz;
    let mut sum = 0.0;
    let mut count = 0usize;
    let seeds = 12;
    for seed in 0..seeds {
        let obs = common::with_noise(&sag, 0.3, 900 + seed);
        let psc = calibrate_psc(&obs, &sag.target, &options(true)).unwrap();
        let target = psc.target.as_ref().unwrap();
        for p in &target.points {
            let sigma = p.sigma.unwrap();
            let t = truth_xyz(p.id);
            for axis in 0..3 {
                if sigma[axis] > 0.0 {
                    sum += ((p.xyz[axis] - t[axis]) / sigma[axis]).powi(2);
                    count += 1;
                }
            }
        }
        if seed == 0 {
            let r = analyse_psc(&obs, &sag.target, &psc, &AnalysisOptions::default()).unwrap();
            assert_eq!(r.estimated_points.len(), sag.target.points.len());
            assert_eq!(r.estimated_points, target.points);
            // 54 points x 3 coordinates less the 7 of the datum.
            assert_eq!(
                r.estimated_points
                    .iter()
                    .flat_map(|p| p.sigma.unwrap())
                    .filter(|s| *s > 0.0)
                    .count(),
                54 * 3 - 7
            );
        }
    }
    let mean = sum / count as f64;
    eprintln!("estimated points: mean z^2 {mean:.3} over {count} coordinates, {seeds} draws");
    assert!((0.64..1.44).contains(&mean), "{mean}");
}
