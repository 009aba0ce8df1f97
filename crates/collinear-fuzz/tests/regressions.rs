//! Replays every input under `corpus/regressions/<target>/` in a child process (the `fuzz`
//! binary's `--replay`, under a 2 GiB address-space limit and a time limit). An input listed in
//! `collinear_fuzz::known::KNOWN_CRASHES` must still crash (when it no longer does, unlist
//! it); any other must exit cleanly: Ok or Err, and Err where its name has `.err.`.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use collinear_fuzz::{corpus, known};

const LIMIT: Duration = Duration::from_secs(60);

/// What the replay did: `ok`, `err ...`, `panic ...`, or a description of the crash.
fn replay(target: &str, file: &str) -> (bool, String) {
    let path = corpus::root().join("regressions").join(file);
    let mut child = Command::new(env!("CARGO_BIN_EXE_fuzz"))
        .args(["--replay", target])
        .arg(&path)
        .args(["--mem-mib", "2048"])
        .env("RUST_BACKTRACE", "0")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the fuzz binary starts");
    let began = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("waiting for the child") {
            break Some(status);
        }
        if began.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut out = String::new();
    let mut err = String::new();
    if let Some(mut s) = child.stdout.take() {
        let _ = s.read_to_string(&mut out);
    }
    if let Some(mut s) = child.stderr.take() {
        let _ = s.read_to_string(&mut err);
    }
    match status {
        None => (false, format!("timeout after {LIMIT:?}")),
        Some(s) if s.success() => (true, out.trim().to_string()),
        Some(s) => (
            false,
            format!(
                "crash ({s}): {} {}",
                out.trim(),
                err.lines().next().unwrap_or("")
            ),
        ),
    }
}

#[test]
fn regression_inputs_exit_cleanly_or_are_known_crashes() {
    let inputs = corpus::regressions();
    assert!(!inputs.is_empty(), "no regression inputs found");
    let mut problems = Vec::new();
    let mut report = Vec::new();
    for (target, file) in &inputs {
        let (clean, what) = replay(target, file);
        report.push(format!("{file}: {what}"));
        match (known::known(file), clean) {
            (Some(k), true) => problems.push(format!(
                "{file} no longer crashes ({what}): its fix ({}) landed; remove it from KNOWN_CRASHES in crates/collinear-fuzz/src/known.rs and from docs/fuzzing.md",
                k.owner
            )),
            (Some(_), false) => {}
            (None, false) => problems.push(format!("{file}: {what}")),
            (None, true) => {
                if file.contains(".err.") && !what.starts_with("err") {
                    problems.push(format!("{file} must be read as an error, got: {what}"));
                }
            }
        }
    }
    println!("{}", report.join("\n"));
    for k in known::KNOWN_CRASHES {
        if !inputs.iter().any(|(_, f)| f == k.file) {
            problems.push(format!(
                "KNOWN_CRASHES lists {} but there is no such file",
                k.file
            ));
        }
    }
    assert!(problems.is_empty(), "regressions:\n{}", problems.join("\n"));
}
