//! Are two calibrations the same camera? The comparison's tests on real calibrations of
//! simulated captures (planar chessboard, OpenCV5 camera, 0.3 px noise): its false-alarm rate
//! and its power against known changes of the focal length, the principal point and k1.
//! Release mode (each test calibrates a few dozen small captures).

mod common;

use collinear_calib::{
    analyse_calibration, calibrate_planar, compare_calibrations, compare_parameters,
    AnalysisOptions, CompareOptions, ParameterEstimate, RefineOptions,
};
use collinear_camera::Camera;

/// Images per capture: small, so that a few dozen calibrations stay cheap.
const IMAGES: usize = 8;

/// A calibration of a fresh capture (poses and noise from `seed`) of `truth`.
fn calibrate(truth: &Camera, seed: u64) -> ParameterEstimate {
    let sim = common::simulate_capture(truth.clone(), 0.3, 0.0, IMAGES, seed);
    let calibration = calibrate_planar(
        &sim.observations,
        &sim.target,
        common::OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    ParameterEstimate::from_calibration(&calibration)
}

/// Binomial bound: |rate - alpha| < 3 sqrt(alpha (1 - alpha) / N).
fn assert_rate(hits: usize, n: usize, alpha: f64, what: &str) {
    let rate = hits as f64 / n as f64;
    let bound = 3.0 * (alpha * (1.0 - alpha) / n as f64).sqrt();
    assert!(
        (rate - alpha).abs() < bound,
        "{what}: rate {rate} vs {alpha} +- {bound}"
    );
}

/// 40 pairs of independent captures of one camera: Hotelling's rejections at alpha 0.2 and
/// the projection test's are 20% within three binomial sigmas (+-19%), and the mean p-value
/// is 0.5 within three of its standard errors (0.289 / sqrt(40)). Covariances understated by
/// a factor 2 in sigma (sigma0 not applied, say) would reject in most pairs and fail this.
#[test]
fn same_camera_false_alarm_rate_is_alpha() {
    if cfg!(debug_assertions) {
        eprintln!("skipped in debug mode (calibrates 80 captures); run with --release");
        return;
    }
    let truth = common::true_camera();
    let n = 40;
    let alpha = 0.2;
    let (mut hotelling, mut projection, mut sum_p) = (0, 0, 0.0);
    for k in 0..n {
        let a = calibrate(&truth, 1000 + 2 * k as u64);
        let b = calibrate(&truth, 1001 + 2 * k as u64);
        let c = compare_calibrations(&a, &b, &CompareOptions::default()).unwrap();
        let h = &c.parameters.as_ref().unwrap().hotelling;
        hotelling += usize::from(h.p_value < alpha);
        projection += usize::from(c.projection.p_value < alpha);
        sum_p += h.p_value;
    }
    eprintln!(
        "same camera, {n} pairs: Hotelling rejects {hotelling}, projection {projection}, mean p {:.3}",
        sum_p / n as f64
    );
    assert_rate(hotelling, n, alpha, "Hotelling");
    assert_rate(projection, n, alpha, "projection");
    let mean_p = sum_p / n as f64;
    assert!(
        (mean_p - 0.5).abs() < 3.0 * 0.289 / (n as f64).sqrt(),
        "mean p {mean_p}"
    );
}

/// Known changes of one camera: fx and fy together, cx, and k1, each by 7 sqrt(2) sigmas of
/// a pilot calibration (sigma of that parameter in an 8-image capture), so that the changed
/// parameter's z is about 7 and T^2 >= z^2 ~ 49: on 9 dof at 1% (critical 21.7) the
/// noncentral chi-square's power is above 0.99, so at least 18 of 20 pairs must find it. The
/// unchanged parameters' z stay N(0, 1) (each estimate is unbiased for its own truth), so the
/// largest |z| names the changed parameter (fx or fy for the focal length) in at least 18.
#[test]
fn known_changes_are_found_and_named() {
    if cfg!(debug_assertions) {
        eprintln!("skipped in debug mode; run with --release");
        return;
    }
    let truth = common::true_camera();
    let pilot = calibrate(&truth, 4999);
    let n = 20;
    let cases: [(&str, &[usize], &[&str]); 3] = [
        ("focal length", &[0, 1], &["fx", "fy"]),
        ("principal point", &[2], &["cx"]),
        ("k1", &[4], &["k1"]),
    ];
    for (what, indices, names) in cases {
        let mut b_truth = truth.clone();
        for &i in indices {
            b_truth.params[i] += 7.0 * 2f64.sqrt() * pilot.sigma_of(i);
        }
        let (mut found, mut named) = (0, 0);
        for k in 0..n {
            let a = calibrate(&truth, 5000 + 2 * k as u64);
            let b = calibrate(&b_truth, 5001 + 2 * k as u64);
            let c = compare_parameters(&a, &b).unwrap();
            found += usize::from(c.hotelling.p_value < 0.01);
            let top = c
                .parameters
                .iter()
                .max_by(|x, y| x.z.abs().total_cmp(&y.z.abs()))
                .unwrap();
            named += usize::from(names.contains(&top.name.as_str()));
        }
        eprintln!("{what}: found {found}/{n}, named {named}/{n}");
        assert!(found >= 18, "{what}: found in {found} of {n}");
        assert!(named >= 18, "{what}: named in {named} of {n}");
    }
}

/// The estimate read from a result file equals the one from the calibration in memory (the
/// file stores sigmas and correlations; the covariance is rebuilt from them), so the
/// command-line comparison sees what these tests see.
#[test]
fn a_result_file_carries_the_covariance() {
    let truth = common::true_camera();
    let sim = common::simulate_capture(truth, 0.3, 0.0, IMAGES, 77);
    let calibration = calibrate_planar(
        &sim.observations,
        &sim.target,
        common::OPENCV5,
        &RefineOptions::default(),
    )
    .unwrap();
    let options = AnalysisOptions {
        cross_validation: false,
        ..AnalysisOptions::default()
    };
    let result = analyse_calibration(
        &sim.observations,
        &sim.target,
        &calibration,
        "joint",
        &options,
    )
    .unwrap();
    let from_file = ParameterEstimate::from_result(&result, "calibration.json").unwrap();
    let in_memory = ParameterEstimate::from_calibration(&calibration);
    assert_eq!(from_file.free, in_memory.free);
    assert_eq!(from_file.redundancy, in_memory.redundancy);
    let scale = in_memory.covariance.abs().max();
    assert!((&from_file.covariance - &in_memory.covariance).abs().max() < 1e-9 * scale);
}

/// A history of 12 real calibrations (fresh 8-image captures): of the camera as it is, the
/// camera-level verdict is "no change" (a false alarm has probability at most alpha = 0.01);
/// with cx moved by 6 sqrt(2) pilot sigmas from calibration 6 on, cx is a step located at 6,
/// its sequential alarm fires at 6 or 7, and at most one of the 8 other parameters is called
/// non-stable (each at most alpha = 0.01: P(two or more) < 0.3%).
#[test]
fn history_of_real_calibrations_finds_a_step() {
    if cfg!(debug_assertions) {
        eprintln!("skipped in debug mode; run with --release");
        return;
    }
    use collinear_calib::{analyse_history, HistoryOptions, Trend};
    let truth = common::true_camera();
    let pilot = calibrate(&truth, 8999);
    let mut moved = truth.clone();
    moved.params[2] += 6.0 * 2f64.sqrt() * pilot.sigma_of(2);
    let labels: Vec<String> = (0..12).map(|k| format!("c{k}")).collect();
    let options = HistoryOptions::default();
    let stable: Vec<_> = (0..12).map(|k| calibrate(&truth, 9000 + k)).collect();
    let h = analyse_history(&labels, &stable, &options).unwrap();
    assert!(
        !h.camera_changed,
        "{:?}",
        h.parameters.iter().map(|p| p.verdict).collect::<Vec<_>>()
    );
    let stepped: Vec<_> = (0..12)
        .map(|k| calibrate(if k >= 6 { &moved } else { &truth }, 9100 + k))
        .collect();
    let h = analyse_history(&labels, &stepped, &options).unwrap();
    let cx = h.parameters.iter().find(|p| p.name == "cx").unwrap();
    assert_eq!(cx.verdict, Trend::Step);
    assert_eq!(cx.step.as_ref().unwrap().index, 6);
    assert!(
        matches!(cx.first_alarm, Some(6 | 7)),
        "{:?}",
        cx.first_alarm
    );
    let others = h
        .parameters
        .iter()
        .filter(|p| p.name != "cx" && p.verdict != Trend::Stable)
        .count();
    assert!(others <= 1, "{others} other parameters flagged");
}
