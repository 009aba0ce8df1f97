//! BAL reader, adapter and real-data runs.

use std::path::{Path, PathBuf};

use collinear_solve::bal::{
    bal_memory_estimate, bal_project, parse_bal, parse_bal_with_limit, read_bal,
    read_bal_with_limit, BalProblem, MAX_BAL_COUNT, MAX_BAL_MEMORY_BYTES,
};
use collinear_solve::{solve, SolveError, SolverOptions};

const TINY: &str = "2 3 6
0 0 -1.0e+01 2.0e+01
0 1 3.5 -4.25
1 0 1.0 2.0
1 1 -7.5 0.5
1 2 8.0 -3.0
0 2 5.0 1.0
0.01
-0.02
0.03
0.1
-0.2
-5.0
500.0
-1.0e-1
2.0e-2
-0.02
0.015
-0.01
1.0
0.2
-6.0
520.0
-0.05
0.01
0.1 0.2 0.3
-0.4 0.1 0.05
0.3 -0.2 -0.1
";

#[test]
fn reads_a_tiny_file() {
    let b = parse_bal(Path::new("tiny.txt"), TINY).unwrap();
    assert_eq!(
        (b.cameras.len(), b.points.len(), b.observations.len()),
        (2, 3, 6)
    );
    assert_eq!(b.observations[1].camera, 0);
    assert_eq!(b.observations[1].point, 1);
    assert_eq!(b.observations[1].xy.y, -4.25);
    assert_eq!(b.cameras[0][6], 500.0);
    assert_eq!(b.cameras[1][8], 0.01);
    assert_eq!(b.points[2].z, -0.1);
    // Round trip through the text writer.
    let again = parse_bal(Path::new("again"), &b.to_text()).unwrap();
    assert_eq!(again, b);
}

fn err_line(text: &str) -> (usize, String) {
    match parse_bal(Path::new("bad.txt"), text) {
        Err(SolveError::Bal { line, reason, .. }) => (line, reason),
        other => panic!("expected a BAL error, got {other:?}"),
    }
}

#[test]
fn malformed_files_name_the_line() {
    // A bad number on line 3.
    let bad = TINY.replacen("3.5 -4.25", "3.5 x4.25", 1);
    let (line, reason) = err_line(&bad);
    assert_eq!(line, 3, "{reason}");
    assert!(reason.contains("observation 1 y"), "{reason}");
    // Non-finite numbers are bad numbers too.
    for word in ["nan", "inf", "-inf"] {
        let (line, reason) = err_line(&TINY.replacen("3.5 -4.25", &format!("3.5 {word}"), 1));
        assert_eq!(line, 3, "{reason}");
        assert!(reason.contains("not a finite number"), "{reason}");
    }
    // A camera index out of range on line 4.
    let (line, _) = err_line(&TINY.replacen("1 0 1.0 2.0", "7 0 1.0 2.0", 1));
    assert_eq!(line, 4);
    // Truncated: the last point is missing.
    let cut: String = TINY
        .lines()
        .take(TINY.lines().count() - 1)
        .collect::<Vec<_>>()
        .join("\n");
    let (line, reason) = err_line(&cut);
    assert!(
        reason.contains("ends early") && reason.contains("point 2"),
        "{reason}"
    );
    assert_eq!(line, TINY.lines().count() - 1);
    // Wrong counts: more data than announced.
    let (line, reason) = err_line(&TINY.replacen("2 3 6", "2 3 5", 1));
    assert!(
        reason.contains("after the last point") || reason.contains("not"),
        "{line}: {reason}"
    );
    // Bad header.
    let (line, _) = err_line("2 three 5\n");
    assert_eq!(line, 1);
    assert!(matches!(
        read_bal("/nonexistent/file.txt"),
        Err(SolveError::Bal { line: 0, .. })
    ));
}

/// A count beyond MAX_BAL_COUNT (2^64 - 1 used to abort with "capacity overflow") names the
/// file, the count's line and the limit; one beyond any integer is a bad header.
#[test]
fn absurd_header_counts_are_refused() {
    let max = u64::MAX;
    for (header, what, line) in [
        (format!("2 3\n{max}\n"), "observations", 2),
        (format!("{max} 3 6\n"), "cameras", 1),
        (
            format!("2\n\n{} 6\n", MAX_BAL_COUNT as u64 + 1),
            "points",
            3,
        ),
    ] {
        let text = format!("{header}{}", TINY.split_once('\n').unwrap().1);
        match parse_bal(Path::new("huge.txt"), &text) {
            Err(e @ SolveError::BalCount { .. }) => {
                let message = e.to_string();
                assert!(
                    message.starts_with(&format!("huge.txt:{line}:"))
                        && message.contains(what)
                        && message.contains(&MAX_BAL_COUNT.to_string()),
                    "{message}"
                );
            }
            other => panic!("{header:?}: expected BalCount, got {other:?}"),
        }
    }
    let (line, reason) = err_line(&format!("2 3 {}\n", "9".repeat(50)));
    assert_eq!(line, 1);
    assert!(reason.contains("not a non-negative integer"), "{reason}");
}

/// Counts the text cannot hold are refused before anything is allocated: 4 numbers per
/// observation, 9 per camera, 3 per point, each at least one character and a separator.
#[test]
fn counts_beyond_the_text_are_refused() {
    let (line, reason) = err_line("1000000 3 4000000000\n0 0 1 2\n");
    assert_eq!(line, 1);
    assert!(reason.contains("bytes follow the header"), "{reason}");
    // 51 one-character numbers hold 2 cameras, 3 points and 6 observations; not 7.
    let short: String = (0..4 * 6 + 9 * 2 + 3 * 3).map(|_| "0\n").collect();
    assert!(parse_bal(Path::new("s"), &format!("2 3 6\n{}", short.trim_end())).is_ok());
    let (line, reason) = err_line(&format!("2 3 7\n{}", short.trim_end()));
    assert_eq!(line, 1, "{reason}");
}

/// The memory estimate is checked before allocating: over the limit, the error names the
/// estimate, the limit and the CLI flag that raises it; at the estimate it reads.
#[test]
fn memory_limit_is_checked_before_allocating() {
    let need = bal_memory_estimate(2, 3, 6) + TINY.len() as u64;
    assert!(need > 0 && need < MAX_BAL_MEMORY_BYTES);
    assert!(parse_bal_with_limit(Path::new("tiny.txt"), TINY, need).is_ok());
    match parse_bal_with_limit(Path::new("tiny.txt"), TINY, need - 1) {
        Err(e @ SolveError::BalMemory { .. }) => {
            let message = e.to_string();
            for part in [
                "tiny.txt",
                &format!("({need} bytes)"),
                &format!("({} bytes)", need - 1),
                "--max-memory-gb",
                "2 cameras, 3 points, 6 observations",
            ] {
                assert!(message.contains(part), "{part}: {message}");
            }
        }
        other => panic!("expected BalMemory, got {other:?}"),
    }
    assert_eq!(
        bal_memory_estimate(usize::MAX, usize::MAX, usize::MAX),
        u64::MAX
    );
    // read_bal_with_limit refuses a file larger than the limit before reading it.
    let path = std::env::temp_dir().join(format!("collinear-bal-{}.txt", std::process::id()));
    std::fs::write(&path, TINY).unwrap();
    assert!(read_bal_with_limit(&path, need).is_ok());
    let err = read_bal_with_limit(&path, 10).unwrap_err();
    assert!(
        matches!(err, SolveError::BalMemory { estimate_bytes, .. } if estimate_bytes == TINY.len() as u64),
        "{err}"
    );
    std::fs::remove_file(&path).unwrap();
}

/// Every non-finite value (nan, inf, and a number that overflows to inf) is an error naming
/// the file and its line, in observations, cameras and points alike.
#[test]
fn non_finite_values_name_the_file_and_line() {
    for (from, to, line) in [
        ("3.5 -4.25", "3.5 1e999", 3),
        ("500.0", "NaN", 14),
        ("0.3 -0.2 -0.1", "0.3 -inf -0.1", 28),
    ] {
        let text = TINY.replacen(from, to, 1);
        let err = parse_bal(Path::new("bad.txt"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with(&format!("bad.txt:{line}:")) && err.contains("not a finite number"),
            "{err}"
        );
    }
}

/// The adapter's Brown-k2 problem reproduces BAL's own projection formula exactly.
#[test]
fn adapter_matches_the_bal_formula() {
    let b = parse_bal(Path::new("tiny.txt"), TINY).unwrap();
    let p = b.to_problem().unwrap();
    let lin =
        collinear_solve::testing::debug_linearization(&p, &collinear_solve::Loss::Trivial).unwrap();
    for (k, o) in b.observations.iter().enumerate() {
        let pred = bal_project(&b.cameras[o.camera], &b.points[o.point]).unwrap();
        let bal_res = pred - o.xy;
        // collinear's residual is (u - u_obs, v - v_obs) with v = -y.
        assert!((lin.0[2 * k] - bal_res.x).abs() < 1e-9 * (1.0 + bal_res.x.abs()));
        assert!((lin.0[2 * k + 1] + bal_res.y).abs() < 1e-9 * (1.0 + bal_res.y.abs()));
    }
    assert!((lin.2 - b.reprojection_cost()).abs() < 1e-9 * lin.2);
    // And back.
    let back = BalProblem::from_problem(&p).unwrap();
    for (c, d) in back.cameras.iter().zip(&b.cameras) {
        for k in 0..9 {
            assert!((c[k] - d[k]).abs() < 1e-12, "{c:?} vs {d:?}");
        }
    }
}

fn data_file(rel: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/bal")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: {} not found", p.display());
        None
    }
}

fn run_bal(rel: &str, threads: usize) -> Option<(f64, f64, collinear_solve::Summary)> {
    let path = data_file(rel)?;
    let b = read_bal(&path).unwrap();
    let behind = b.behind_camera().len();
    let mut p = b.to_problem().unwrap();
    eprintln!("{rel}: BAL-formula cost of the whole file {:.6e}; {behind} observations behind the camera left out", b.reprojection_cost_all());
    let opts = SolverOptions {
        threads,
        max_iterations: 50,
        datum: collinear_solve::Datum::InnerConstraints,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let s = solve(&mut p, &opts).unwrap();
    eprintln!("{}", s.full_report());
    eprintln!(
        "{rel}: {} cameras, {} points, {} observations; initial cost {:.6e}, final cost {:.6e}, {} iterations, {:.2} s wall, {threads} threads",
        b.cameras.len(),
        b.points.len(),
        b.observations.len(),
        s.initial_cost,
        s.final_cost,
        s.iterations.len(),
        t.elapsed().as_secs_f64()
    );
    // The cost that BAL's own formula gives on the written-back solution agrees.
    let out = BalProblem::from_problem(&p).unwrap();
    let check = out.reprojection_cost();
    assert!(
        (check - s.final_cost).abs() < 1e-6 * s.final_cost + 1e-9,
        "{check} vs {}",
        s.final_cost
    );
    Some((s.initial_cost, s.final_cost, s))
}

#[test]
fn problem_49_7776_converges() {
    let Some((c0, c1, s)) = run_bal("minisam/examples/data/problem-49-7776-pre.txt", 2) else {
        return;
    };
    assert!(c1 < 0.05 * c0, "cost {c0} -> {c1}");
    assert!(s.termination.converged(), "{:?}", s.termination);
}

#[test]
#[ignore = "about 3 s; run for timings"]
fn problem_16_22106_converges() {
    let Some((c0, c1, s)) = run_bal("ceres_debian_2.1.0/problem-16-22106-pre.txt", 2) else {
        return;
    };
    assert!(c1 < 0.05 * c0, "cost {c0} -> {c1}");
    assert!(s.termination.converged(), "{:?}", s.termination);
}

#[test]
#[ignore = "timings of the dubrovnik files"]
fn dubrovnik_converge() {
    for f in [
        "gtsam/dubrovnik-3-7-pre.txt",
        "gtsam/dubrovnik-3-7-18-pre.txt",
    ] {
        let _ = run_bal(f, 2);
    }
}
