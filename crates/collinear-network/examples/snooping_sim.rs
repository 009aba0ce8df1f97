//! Data snooping on simulated convergent networks (12 stations, 120 points, 0.3 px noise):
//! with planted gross errors (2%, 5-30 px) and on clean captures, per seed, the planted and
//! rejected counts, misses and false alarms, and the intrinsics' chi-square against the truth
//! (in the snooped adjustment's covariance) with and without snooping. Markdown on stdout.
//!
//! Run: `cargo run --release -p collinear-network --example snooping_sim [seeds]`

use collinear_camera::Camera;
use collinear_network::{adjust_network, NetworkInput, NetworkOptions};
use collinear_sim::{simulate_network, NoiseSpec, Simulation};
use nalgebra::{DMatrix, DVector};

#[path = "../tests/common/mod.rs"]
mod common;

type Error = Box<dyn std::error::Error>;

fn simulate(seed: u64, outlier_fraction: f64) -> Result<Simulation, Error> {
    Ok(simulate_network(&common::network_spec(
        seed,
        NoiseSpec {
            sigma_px: 0.3,
            outlier_fraction,
            outlier_min_px: 5.0,
            outlier_max_px: 30.0,
        },
    ))?)
}

/// `d^T C^-1 d` of the intrinsics against the truth; `None` without a covariance.
fn chi2(est: &Camera, cov: Option<&DMatrix<f64>>, truth: &Camera) -> Option<f64> {
    let d = DVector::from_iterator(
        est.params.len(),
        est.params.iter().zip(&truth.params).map(|(a, b)| a - b),
    );
    let inv = cov?.clone().try_inverse()?;
    Some((d.transpose() * inv * &d)[(0, 0)])
}

fn main() -> Result<(), Error> {
    let seeds: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(10);
    let snooping = NetworkOptions::default();
    let plain = NetworkOptions {
        snooping: false,
        ..NetworkOptions::default()
    };
    for fraction in [0.02, 0.0] {
        println!(
            "\n## {}% gross errors (5-30 px), 0.3 px noise, alpha = 0.001 familywise\n",
            100.0 * fraction
        );
        println!("| seed | observations | planted | rejected | missed | false | rounds | s0 (tau) | sigma0 after | chi2 snooped | chi2 no snooping |");
        println!("|---|---|---|---|---|---|---|---|---|---|---|");
        let (mut planted, mut missed, mut false_alarms) = (0, 0, 0);
        let (mut sum_chi2, mut sum_plain) = (0.0, 0.0);
        for seed in 1000..1000 + seeds {
            let sim = simulate(seed, fraction)?;
            let input = NetworkInput {
                observations: sim.observations.clone(),
                target: sim.target.clone(),
                default_sigma_px: 0.3,
            };
            let truth = sim.truth.cameras[0].to_camera()?;
            let r = adjust_network(&input, &snooping)?;
            let p = adjust_network(&input, &plain)?;
            let cov = r.intrinsics_covariance.as_ref();
            let (c, cp) = (
                chi2(&r.camera, cov, &truth).unwrap_or(f64::NAN),
                chi2(&p.camera, cov, &truth).unwrap_or(f64::NAN),
            );
            let (m, f) = common::misses_and_false_alarms(&sim, &r, 0.0);
            let report = r.snooping.as_ref();
            planted += sim.truth.outliers.len();
            missed += m;
            false_alarms += f;
            sum_chi2 += c;
            sum_plain += cp;
            println!(
                "| {seed} | {} | {} | {} | {m} | {f} | {} | {:.3} | {:.4} | {c:.2} | {cp:.1} |",
                sim.observations.num_observations(),
                sim.truth.outliers.len(),
                r.rejected.len(),
                report.map_or(0, |s| s.rounds),
                report.map_or(f64::NAN, |s| s.s0),
                r.sigma0
            );
        }
        let n = seeds as f64;
        println!(
            "\nTotal: {planted} planted, {missed} missed, {false_alarms} false alarms over {seeds} \
             captures; mean intrinsics chi2 (8 dof, expected 8) {:.2} snooped, {:.1} without.",
            sum_chi2 / n,
            sum_plain / n
        );
    }
    Ok(())
}
