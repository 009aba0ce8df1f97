//! Time per Levenberg-Marquardt iteration on synthetic BAL-like problems of growing size.
//!
//! Cameras on a square grid above a field of points, each point seen by `obs_per_point`
//! cameras of its neighbourhood (BAL model: angle-axis, t, f, k1, k2), observations with
//! 0.5 px noise, initial values perturbed. Nothing is written to disk.
//!
//! ```sh
//! cargo run --release -p collinear-solve --example bal_scaling -- [OBSERVATIONS...]
//! ```
//!
//! Default sizes: 100k, 300k and 1M observations (10 per point, 100 points per camera).

use std::time::Instant;

use collinear_solve::bal::{bal_project, BalObservation, BalProblem};
use collinear_solve::{solve, Datum, LinearSolverKind, SolverOptions};
use nalgebra::{Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

fn synthetic(num_obs: usize, seed: u64) -> BalProblem {
    let obs_per_point = 10;
    let num_points = num_obs / obs_per_point;
    let grid = ((num_points as f64 / 100.0).sqrt().round() as usize).max(4);
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!());
    let mut truth = BalProblem::default();
    // Camera (i, j) at (i, j, 6) looking down (BAL: in front when P.z < 0), slightly tilted.
    for i in 0..grid {
        for j in 0..grid {
            let r = [
                0.02 * noise.sample(&mut rng),
                0.02 * noise.sample(&mut rng),
                0.1 * noise.sample(&mut rng),
            ];
            let rot = collinear_geom::rotation::angle_axis_to_matrix(&Vector3::from(r));
            let t = -(rot * Vector3::new(i as f64, j as f64, 6.0));
            truth
                .cameras
                .push([r[0], r[1], r[2], t.x, t.y, t.z, 800.0, -0.05, 0.01]);
        }
    }
    let mut out = truth.clone();
    let radius = 3i64;
    while truth.points.len() < num_points {
        let x = Vector3::new(
            rng.random_range(0.0..(grid - 1) as f64),
            rng.random_range(0.0..(grid - 1) as f64),
            rng.random_range(-1.0..1.0),
        );
        let (ci, cj) = (x.x.round() as i64, x.y.round() as i64);
        let mut cams = Vec::new();
        while cams.len() < obs_per_point {
            let i = ci + rng.random_range(-radius..=radius);
            let j = cj + rng.random_range(-radius..=radius);
            if i < 0 || j < 0 || i >= grid as i64 || j >= grid as i64 {
                continue;
            }
            let c = (i as usize) * grid + j as usize;
            if !cams.contains(&c) {
                cams.push(c);
            }
        }
        let point = truth.points.len();
        for &c in &cams {
            if let Some(px) = bal_project(&truth.cameras[c], &x) {
                let xy = px + 0.5 * Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                out.observations.push(BalObservation {
                    camera: c,
                    point,
                    xy,
                });
            }
        }
        truth.points.push(x);
        out.points
            .push(x + 0.02 * Vector3::from_fn(|_, _| noise.sample(&mut rng)));
    }
    for c in &mut out.cameras {
        for v in c.iter_mut().take(6) {
            *v += 1e-3 * noise.sample(&mut rng);
        }
        c[6] *= 1.0 + 1e-3 * noise.sample(&mut rng);
    }
    out
}

fn main() {
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![100_000, 300_000, 1_000_000]
    } else {
        sizes
    };
    println!("| observations | cameras | points | solver | iterations | median s/iteration | s/iteration per 1M obs | jacobian s/it | linear s/it | other s/it | solve s | final cost |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &n in &sizes {
        let bal = synthetic(n, 7);
        for (name, kind) in [
            ("sparse", LinearSolverKind::SparseSchur),
            ("iterative", LinearSolverKind::IterativeSchur),
        ] {
            let Ok(mut problem) = bal.to_problem() else {
                eprintln!("cannot map the synthetic problem");
                return;
            };
            let options = SolverOptions {
                max_iterations: 10,
                threads: 2,
                linear_solver: kind,
                datum: Datum::InnerConstraints,
                ..SolverOptions::default()
            };
            let t = Instant::now();
            let summary = match solve(&mut problem, &options) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{n} {name}: {e}");
                    continue;
                }
            };
            let solve_s = t.elapsed().as_secs_f64();
            let mut times: Vec<f64> = summary.iterations.iter().map(|i| i.time_s).collect();
            times.sort_by(f64::total_cmp);
            let median = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
            let num_obs = problem.observations.len();
            let per_it = |t: f64| t / summary.iterations.len().max(1) as f64;
            println!(
                "| {num_obs} | {} | {} | {name} | {} | {median:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {solve_s:.2} | {:.6e} |",
                bal.cameras.len(),
                bal.points.len(),
                summary.iterations.len(),
                median * 1e6 / num_obs as f64,
                per_it(summary.time_jacobian_s),
                per_it(summary.time_linear_s),
                per_it(summary.time_other_s),
                summary.final_cost
            );
        }
    }
}
