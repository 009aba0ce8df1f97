//! The CI fuzz run: a fixed seed and a fixed number of inputs per target, in this process,
//! asserting that no reader panics. Mutation classes of known crashes (which abort the
//! process) are switched off per target; see `collinear_fuzz::known`.

use std::time::Instant;

use collinear_fuzz::runner::{self, limit_address_space, Stats};
use collinear_fuzz::{corpus, known, targets};

const SEED: u64 = 20_261_222;
const INPUTS_PER_TARGET: u64 = 1500;

#[test]
fn no_reader_panics_on_mutated_inputs() {
    // A runaway allocation fails (and aborts this test) instead of exhausting the machine.
    limit_address_space(4 << 30);
    let crash_dir =
        std::env::temp_dir().join(format!("collinear-fuzz-short-{}", std::process::id()));
    let began = Instant::now();
    let mut lines = vec![runner::STATS_HEADER.to_string()];
    let mut total = Stats::default();
    let mut crashes = Vec::new();
    for target in targets::all() {
        let profile = known::in_process_profile(target.name);
        let (stats, saved) =
            runner::run_in_process(&target, profile, SEED, INPUTS_PER_TARGET, Some(&crash_dir));
        lines.push(runner::stats_row(target.name, &stats));
        total.add(&stats);
        crashes.extend(saved);
    }
    targets::remove_scratch();
    lines.push(runner::stats_row("total", &total));
    println!(
        "{}\n{:.1} s",
        lines.join("\n"),
        began.elapsed().as_secs_f64()
    );
    assert_eq!(total.tried, INPUTS_PER_TARGET * targets::all().len() as u64);
    assert!(
        crashes.is_empty(),
        "readers panicked; minimised inputs saved:\n{}",
        crashes
            .iter()
            .map(|c| format!("  {} ({})", c.input.display(), c.signature))
            .collect::<Vec<_>>()
            .join("\n")
    );
    assert_eq!(total.panics, 0);
}

/// Every seed (writer-made and corpus file) reads: the fuzzer starts from valid files.
#[test]
fn every_seed_reads() {
    let mut failures = Vec::new();
    for target in targets::all() {
        let seeds = (target.seeds)();
        let files = corpus::corpus_files(&target);
        assert!(
            !seeds.is_empty() || !files.is_empty(),
            "target {} has no seeds and no corpus files",
            target.name
        );
        let named = seeds
            .into_iter()
            .enumerate()
            .map(|(k, s)| (format!("writer seed {k}"), s))
            .chain(
                files
                    .iter()
                    .filter_map(|p| Some((p.display().to_string(), std::fs::read(p).ok()?))),
            );
        for (name, bytes) in named {
            match runner::run_one(&target, &bytes) {
                runner::Outcome::Ok => {}
                other => failures.push(format!("{} {name}: {other:?}", target.name)),
            }
        }
    }
    assert!(
        failures.is_empty(),
        "seeds that do not read:\n{}",
        failures.join("\n")
    );
}
