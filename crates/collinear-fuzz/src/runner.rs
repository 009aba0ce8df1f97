//! Running a target on inputs in this process: `catch_unwind` with a silent panic hook, the
//! counts of a run, crash signatures, saving crashing inputs, and a simple minimiser.

use std::collections::BTreeMap;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, Once};

use crate::corpus;
use crate::mutate::{mix, name_hash, Mutator, Profile};
use crate::targets::Target;

/// What one input did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Outcome {
    Ok,
    /// The reader returned an error (its message).
    Err(String),
    /// The reader panicked: signature (the panic's location) and message.
    Panic {
        signature: String,
        message: String,
    },
}

/// The counts of a run of one target.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stats {
    pub tried: u64,
    pub ok: u64,
    pub err: u64,
    pub panics: u64,
    /// Child processes that died (abort, stack overflow, a signal), allocation failures apart.
    pub aborts: u64,
    /// Child processes that died of an allocation failure under the address-space limit.
    pub ooms: u64,
    /// Inputs that ran past the per-input time limit.
    pub timeouts: u64,
    /// Wall-clock seconds the run took.
    pub seconds: f64,
    /// Distinct crash signatures, with how often each was seen.
    pub signatures: BTreeMap<String, u64>,
}

impl Stats {
    pub fn add(&mut self, other: &Stats) {
        self.tried += other.tried;
        self.ok += other.ok;
        self.err += other.err;
        self.panics += other.panics;
        self.aborts += other.aborts;
        self.ooms += other.ooms;
        self.timeouts += other.timeouts;
        self.seconds += other.seconds;
        for (s, n) in &other.signatures {
            *self.signatures.entry(s.clone()).or_default() += n;
        }
    }

    pub fn count(&mut self, outcome: &Outcome) {
        self.tried += 1;
        match outcome {
            Outcome::Ok => self.ok += 1,
            Outcome::Err(_) => self.err += 1,
            Outcome::Panic { signature, .. } => {
                self.panics += 1;
                *self.signatures.entry(signature.clone()).or_default() += 1;
            }
        }
    }
}

/// The table header of [`stats_row`].
pub const STATS_HEADER: &str =
    "target                    tried       ok      err  panics  aborts  ooms  timeouts  signatures   time_s";

/// One line of the totals table.
pub fn stats_row(name: &str, s: &Stats) -> String {
    format!(
        "{name:<22} {:>8} {:>8} {:>8} {:>7} {:>7} {:>5} {:>9} {:>11} {:>8.1}",
        s.tried,
        s.ok,
        s.err,
        s.panics,
        s.aborts,
        s.ooms,
        s.timeouts,
        s.signatures.len(),
        s.seconds
    )
}

static LAST_PANIC: Mutex<Option<(String, String)>> = Mutex::new(None);
static HOOK: Once = Once::new();

/// Replaces the panic hook, once per process, by one that records the panic's location and
/// message for [`run_one`] instead of printing them.
pub fn silence_panics() {
    HOOK.call_once(|| {
        panic::set_hook(Box::new(|info| {
            let at = info.location().map_or_else(
                || "unknown".to_string(),
                |l| short_path(&format!("{}:{}", l.file(), l.line())),
            );
            // Where the panic left collinear's code: one site per bug even when the panic
            // itself is in the standard library (capacity overflow, slice index, ...).
            let trace = std::backtrace::Backtrace::force_capture().to_string();
            let location = match reader_frame(&trace) {
                Some(frame) if frame != at => format!("{frame} ({at})"),
                _ => at,
            };
            let message = if let Some(s) = info.payload().downcast_ref::<&str>() {
                (*s).to_string()
            } else if let Some(s) = info.payload().downcast_ref::<String>() {
                s.clone()
            } else {
                "(no message)".to_string()
            };
            if let Ok(mut last) = LAST_PANIC.lock() {
                *last = Some((location, message));
            }
        }));
    });
}

/// Runs the target on one input, catching a panic.
pub fn run_one(target: &Target, input: &[u8]) -> Outcome {
    silence_panics();
    match panic::catch_unwind(AssertUnwindSafe(|| (target.run)(input))) {
        Ok(Ok(())) => Outcome::Ok,
        Ok(Err(e)) => Outcome::Err(e),
        Err(payload) => {
            let recorded = LAST_PANIC.lock().ok().and_then(|mut l| l.take());
            let (location, message) = recorded.unwrap_or_else(|| {
                let m = payload
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                ("unknown".into(), m)
            });
            Outcome::Panic {
                signature: format!("panic at {location}: {}", generalise(&message)),
                message,
            }
        }
    }
}

/// The first frame of a backtrace (as `Backtrace` or the runtime prints it) in one of
/// collinear's crates other than this one, as `crates/<crate>/src/<file>:<line>`.
pub fn reader_frame(trace: &str) -> Option<String> {
    trace
        .lines()
        .map(str::trim)
        .filter_map(|l| l.strip_prefix("at "))
        .filter_map(|l| l.find("crates/collinear-").map(|i| &l[i..]))
        .find(|l| !l.starts_with("crates/collinear-fuzz/"))
        .map(|l| {
            // Drop the column.
            match l.rsplit_once(':') {
                Some((head, col))
                    if head.contains(':') && col.bytes().all(|b| b.is_ascii_digit()) =>
                {
                    head.to_string()
                }
                _ => l.to_string(),
            }
        })
}

/// A source path without the toolchain's or the checkout's prefix.
fn short_path(path: &str) -> String {
    for marker in ["library/", "crates/"] {
        if let Some(i) = path.find(marker) {
            return path[i..].to_string();
        }
    }
    path.to_string()
}

/// A message with its numbers replaced by `N`, so that one bug is one signature.
pub fn generalise(message: &str) -> String {
    let first = message.lines().next().unwrap_or("");
    let mut out = String::new();
    let mut in_number = false;
    for c in first.chars().take(160) {
        if c.is_ascii_digit() {
            if !in_number {
                out.push('N');
            }
            in_number = true;
        } else {
            in_number = false;
            out.push(c);
        }
    }
    out
}

/// The inputs of one run: input `index` of target `target` from `seed` depends on nothing else.
pub struct InputStream<'a> {
    pub target: &'a Target,
    pub corpus: Vec<Vec<u8>>,
    pub profile: Profile,
    pub seed: u64,
}

impl<'a> InputStream<'a> {
    /// The stream of a target with its corpus (seeds and corpus files).
    pub fn new(target: &'a Target, profile: Profile, seed: u64) -> Self {
        InputStream {
            target,
            corpus: corpus::load(target),
            profile,
            seed,
        }
    }

    pub fn input(&self, index: u64) -> Vec<u8> {
        let s = mix(self.seed ^ mix(name_hash(self.target.name)) ^ mix(index.wrapping_add(1)));
        let mut m = Mutator::new(
            s,
            &self.corpus,
            self.target.dictionary,
            self.target.nests,
            &self.profile,
        );
        m.generate()
    }
}

/// A crash saved to disk.
#[derive(Clone, Debug)]
pub struct SavedCrash {
    pub input: PathBuf,
    pub signature: String,
}

/// Saves a crashing input under `dir/<target>/` as `<kind>-<hash>.<ext>` and its description
/// beside it (`<input>.note`): target, reader, signature and message. Returns the input's path.
pub fn save_crash(
    dir: &Path,
    target: &Target,
    kind: &str,
    input: &[u8],
    signature: &str,
    message: &str,
) -> std::io::Result<PathBuf> {
    let folder = dir.join(target.name);
    std::fs::create_dir_all(&folder)?;
    let hash = input.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x100_0000_01b3)
    });
    let path = folder.join(format!("{kind}-{hash:016x}.{}", target.ext));
    std::fs::write(&path, input)?;
    let note = format!(
        "target: {}\nreader: {}\nkind: {kind}\nsignature: {signature}\nsize: {} bytes\nmessage:\n{message}\n",
        target.name,
        target.reader,
        input.len()
    );
    std::fs::write(note_path(&path), note)?;
    Ok(path)
}

/// The note saved beside a crashing input: `<input>.note`.
pub fn note_path(input: &Path) -> PathBuf {
    let mut name = input.as_os_str().to_os_string();
    name.push(".note");
    PathBuf::from(name)
}

/// Shrinks `input` while `still_crashes` holds: deletes chunks of halving size, then lines.
/// `budget` bounds the number of tries.
pub fn minimise(
    input: &[u8],
    budget: usize,
    mut still_crashes: impl FnMut(&[u8]) -> bool,
) -> Vec<u8> {
    let mut best = input.to_vec();
    let mut tries = 0;
    let mut chunk = best.len() / 2;
    while chunk >= 1 && tries < budget {
        let mut start = 0;
        let mut shrunk = false;
        while start < best.len() && tries < budget {
            let end = (start + chunk).min(best.len());
            let mut candidate = best[..start].to_vec();
            candidate.extend_from_slice(&best[end..]);
            tries += 1;
            if still_crashes(&candidate) {
                best = candidate;
                shrunk = true;
            } else {
                start += chunk;
            }
        }
        if !shrunk {
            chunk /= 2;
        }
    }
    best
}

/// Runs `count` inputs of a target in this process (the short run). Panics are saved under
/// `crash_dir` when given.
pub fn run_in_process(
    target: &Target,
    profile: Profile,
    seed: u64,
    count: u64,
    crash_dir: Option<&Path>,
) -> (Stats, Vec<SavedCrash>) {
    let began = std::time::Instant::now();
    let stream = InputStream::new(target, profile, seed);
    let mut stats = Stats::default();
    let mut crashes = Vec::new();
    for i in 0..count {
        let input = stream.input(i);
        let outcome = run_one(target, &input);
        if let Outcome::Panic { signature, message } = &outcome {
            if let Some(dir) = crash_dir {
                let small = minimise(
                    &input,
                    500,
                    |c| matches!(run_one(target, c), Outcome::Panic { signature: s, .. } if &s == signature),
                );
                if let Ok(path) = save_crash(dir, target, "panic", &small, signature, message) {
                    crashes.push(SavedCrash {
                        input: path,
                        signature: signature.clone(),
                    });
                }
            }
        }
        stats.count(&outcome);
    }
    stats.seconds = began.elapsed().as_secs_f64();
    (stats, crashes)
}

/// Limits this process's address space (`RLIMIT_AS`), so that a runaway allocation fails
/// (and aborts) instead of exhausting the machine. Returns false where it cannot be set.
pub fn limit_address_space(bytes: u64) -> bool {
    let limit = libc::rlimit {
        rlim_cur: bytes as libc::rlim_t,
        rlim_max: bytes as libc::rlim_t,
    };
    // SAFETY: setrlimit reads the struct we pass and changes only this process's limits.
    unsafe { libc::setrlimit(libc::RLIMIT_AS, &limit) == 0 }
}
