//! `collinear bal`: bundle adjustment of a Bundle Adjustment in the Large problem, reported as
//! Ceres reports it (cost = half the sum of squared residuals, in BAL pixel units), so the
//! numbers compare directly with Ceres's on the same file.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use collinear_solve::bal::read_bal;
use collinear_solve::{solve, Datum, LinearSolverKind, SolverOptions};

#[derive(Args)]
pub struct BalArgs {
    /// A BAL text file (problem-*.txt).
    file: PathBuf,
    /// Reduced camera system solver.
    #[arg(long, value_enum, default_value_t = SolverArg::Auto)]
    solver: SolverArg,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    #[arg(long, default_value_t = 50)]
    max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction (Ceres's
    /// function_tolerance).
    #[arg(long, default_value_t = 1e-6)]
    function_tolerance: f64,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum SolverArg {
    Auto,
    DenseSchur,
    SparseSchur,
    IterativeSchur,
}

pub fn run(args: &BalArgs) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let bal = read_bal(&args.file)?;
    let mut problem = bal
        .to_problem()
        .with_context(|| format!("converting {}", args.file.display()))?;
    let read_s = start.elapsed().as_secs_f64();
    let options = SolverOptions {
        max_iterations: args.max_iterations,
        function_tolerance: args.function_tolerance,
        threads: args.threads,
        linear_solver: match args.solver {
            SolverArg::Auto => LinearSolverKind::Auto,
            SolverArg::DenseSchur => LinearSolverKind::DenseSchur,
            SolverArg::SparseSchur => LinearSolverKind::SparseSchur,
            SolverArg::IterativeSchur => LinearSolverKind::IterativeSchur,
        },
        // BAL scenes carry no datum: adjust them as a free network.
        datum: Datum::InnerConstraints,
        ..SolverOptions::default()
    };
    let summary = solve(&mut problem, &options)?;
    let wall_s = start.elapsed().as_secs_f64();
    let peak_mib = peak_memory_mib();
    let dropped = bal.observations.len() - problem.observations.len();
    if args.json {
        let json = serde_json::json!({
            "file": args.file.display().to_string(),
            "cameras": bal.cameras.len(),
            "points": bal.points.len(),
            "observations": bal.observations.len(),
            "observations_left_out": dropped,
            "initial_cost": summary.initial_cost,
            "final_cost": summary.final_cost,
            "iterations": summary.iterations.len(),
            "termination": format!("{:?}", summary.termination),
            "linear_solver": format!("{:?}", summary.linear_solver),
            "threads": summary.threads,
            "wall_s": wall_s,
            "read_s": read_s,
            "jacobian_s": summary.time_jacobian_s,
            "linear_s": summary.time_linear_s,
            "other_s": summary.time_other_s,
            "peak_memory_mib": peak_mib,
        });
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        println!(
            "{}: {} cameras, {} points, {} observations",
            args.file.display(),
            bal.cameras.len(),
            bal.points.len(),
            bal.observations.len()
        );
        if dropped > 0 {
            println!(
                "  {dropped} observations left out (behind the camera, or the last one of a point); Ceres keeps them, so costs differ by their share"
            );
        }
        print!("{}", summary.full_report());
        println!(
            "  wall {wall_s:.3} s (reading {read_s:.3} s), peak memory {}",
            peak_mib.map_or("unknown".into(), |m| format!("{m:.1} MiB"))
        );
    }
    Ok(if summary.termination.converged() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Peak resident memory of this process (Linux's VmHWM), MiB.
fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}
