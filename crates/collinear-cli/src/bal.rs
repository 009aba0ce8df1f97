//! `collinear bal`: bundle adjustment of a Bundle Adjustment in the Large problem, reported as
//! Ceres reports it (cost = half the sum of squared residuals, in BAL pixel units), so the
//! numbers compare directly with Ceres's on the same file.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use collinear_solve::bal::read_bal;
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
    /// Refuse a problem whose estimated memory (from the counts in its header, before it is
    /// read) is above this many GiB.
    #[arg(long, default_value_t = 8.0)]
    max_memory_gb: f64,
}

/// Peak memory of a solve per byte of the problem's own numbers (the text, the Jacobian blocks,
/// the Schur complement, residuals and trial copies). Measured (peak resident memory over 8
/// bytes per number): 35 on problem-16-22106, 45 on problem-49-7776; 64 leaves room. A dense
/// reduced system of thousands of cameras grows faster than this counts.
const SOLVER_FACTOR: f64 = 64.0;

/// Estimated peak memory (bytes) of solving a problem of `cameras` cameras (9 numbers each),
/// `points` points (3) and `observations` observations (2 indices and 2 coordinates).
fn estimated_bytes(cameras: u64, points: u64, observations: u64) -> f64 {
    let numbers = 9.0 * cameras as f64 + 3.0 * points as f64 + 4.0 * observations as f64;
    8.0 * numbers * SOLVER_FACTOR
}

/// The three counts of a BAL header (its first line), or None when it has none (reading the
/// file then reports the error with its line).
fn header_counts(path: &Path) -> Option<(u64, u64, u64)> {
    use std::io::BufRead;
    let file = std::fs::File::open(path).ok()?;
    let mut line = String::new();
    std::io::BufReader::new(file)
        .take(4096)
        .read_line(&mut line)
        .ok()?;
    let counts: Vec<u64> = line
        .split_whitespace()
        .map(|t| t.parse().ok())
        .collect::<Option<_>>()?;
    match counts[..] {
        [c, p, o] => Some((c, p, o)),
        _ => None,
    }
}

/// Refuses, before reading, a problem whose estimated memory is above `--max-memory-gb`.
fn check_memory(args: &BalArgs) -> anyhow::Result<()> {
    if !(args.max_memory_gb.is_finite() && args.max_memory_gb > 0.0) {
        bail!(
            "--max-memory-gb {} is not a positive number of GiB",
            args.max_memory_gb
        );
    }
    let Some((cameras, points, observations)) = header_counts(&args.file) else {
        return Ok(());
    };
    let gib = estimated_bytes(cameras, points, observations) / f64::from(1u32 << 30);
    if gib > args.max_memory_gb {
        bail!(
            "{}: its header ({cameras} cameras, {points} points, {observations} observations) means about {gib:.1} GiB to solve, more than --max-memory-gb {}; raise --max-memory-gb if this machine has the memory, or check the header",
            args.file.display(),
            args.max_memory_gb
        );
    }
    Ok(())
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
    check_memory(args)?;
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
    fn the_estimate_grows_with_the_observations() {
        // problem-16-22106 peaks at 114 MiB: the estimate is above that, not far above.
        let small = estimated_bytes(16, 22_106, 83_718) / f64::from(1u32 << 20);
        assert!((114.0..500.0).contains(&small), "{small} MiB");
        let huge = estimated_bytes(1_000, 10_000_000, 1_000_000_000);
        assert!(huge > 8.0 * f64::from(1u32 << 30), "{huge}");
    }
}
