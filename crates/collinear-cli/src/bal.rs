//! `collinear bal`: bundle adjustment of a Bundle Adjustment in the Large problem, reported as
//! Ceres reports it (cost = half the sum of squared residuals, in BAL pixel units), so the
//! numbers compare directly with Ceres's on the same file.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use collinear_solve::bal::read_bal_with_limit;
use collinear_solve::{solve, Datum, LinearSolverKind, SolverOptions, Summary, Termination};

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
    /// Refuse (exit 2, before allocating) a problem whose estimated memory, from its header's
    /// counts and the file's size, is above this many GiB.
    #[arg(long, default_value_t = 8.0)]
    max_memory_gb: f64,
}

/// Why a solve's result is unusable: the cost is not finite, was not reduced (and the start was
/// not already the optimum), or the solver stopped without converging; None otherwise.
fn no_progress(summary: &Summary) -> Option<String> {
    let (initial, last) = (summary.initial_cost, summary.final_cost);
    if !initial.is_finite() || !last.is_finite() {
        return Some(format!(
            "the cost is not finite (initial {initial:e}, final {last:e}); check the file's cameras and points"
        ));
    }
    // A start already at the optimum stops on the gradient test without a step: that is not
    // a solver stuck.
    let at_optimum = matches!(summary.termination, Termination::GradientTolerance);
    if initial > 0.0 && last >= initial && !at_optimum {
        return Some(format!(
            "the solver made no progress: the cost stayed at {last:e} (initial {initial:e}), so the result is the start; check the file's cameras and points"
        ));
    }
    if !summary.termination.converged() {
        return Some(format!(
            "the solver stopped without converging ({:?}; cost {initial:e} -> {last:e}); raise --max-iterations or check the problem",
            summary.termination
        ));
    }
    None
}

#[derive(Clone, Copy, ValueEnum)]
enum SolverArg {
    Auto,
    DenseSchur,
    SparseSchur,
    IterativeSchur,
}

pub fn run(args: &BalArgs) -> anyhow::Result<ExitCode> {
    let max_memory_bytes = crate::limits::memory_limit_bytes(args.max_memory_gb)?;
    let start = Instant::now();
    let bal = read_bal_with_limit(&args.file, max_memory_bytes)?;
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
    let unusable = no_progress(&summary);
    if let Some(reason) = &unusable {
        eprintln!("RESULT UNUSABLE: {reason}");
        if !args.json {
            println!("RESULT UNUSABLE: {reason}");
        }
    }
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
            "usable": unusable.is_none(),
            "unusable_reason": unusable,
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
    Ok(if unusable.is_none() {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_memory_limit_is_a_positive_number_of_gib() {
        assert_eq!(memory_limit_bytes(8.0).unwrap(), 8 << 30);
        assert_eq!(memory_limit_bytes(1e30).unwrap(), u64::MAX);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = memory_limit_bytes(bad).unwrap_err().to_string();
            assert!(e.contains("--max-memory-gb"), "{e}");
        }
    }
}
