//! The long fuzz run: batches of inputs in child processes (this binary re-executed) under an
//! address-space limit and a per-input time limit, so that aborts (stack overflow, allocation
//! failure) and hangs are caught, their input re-found, minimised and saved, and the run goes on.
//!
//! ```text
//! fuzz [--seconds S] [--target NAME]... [--seed S] [--out DIR] [--batch N] [--mem-mib M]
//!      [--input-timeout-ms T] [--in-process-profile]
//! fuzz --list
//! fuzz --replay TARGET FILE [--mem-mib M]        one input: prints ok / err / panic
//! fuzz --write-corpus DIR                        the writer-made seeds, as files
//! ```

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use collinear_fuzz::known;
use collinear_fuzz::mutate::Profile;
use collinear_fuzz::runner::{
    self, generalise, limit_address_space, minimise, save_crash, InputStream, Outcome, Stats,
};
use collinear_fuzz::targets::{self, Target};

/// The stack of the thread that runs inputs (a reader runs on the CLI's main thread, 8 MiB on
/// Linux by default).
const STACK_BYTES: usize = 8 << 20;
/// Exit status of a replay whose input panicked.
const PANIC_STATUS: u8 = 3;

struct Options {
    seconds: f64,
    targets: Vec<String>,
    seed: u64,
    out: PathBuf,
    batch: u64,
    mem_mib: u64,
    input_timeout: Duration,
    in_process_profile: bool,
}

fn usage() -> String {
    "usage: fuzz [--seconds S] [--target NAME]... [--seed S] [--out DIR] [--batch N] [--mem-mib M] [--input-timeout-ms T] [--in-process-profile]\n       fuzz --list | --replay TARGET FILE [--mem-mib M] | --write-corpus DIR".into()
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("fuzz: {e}");
            ExitCode::from(2)
        }
    }
}

fn value<'a>(args: &'a [String], i: &mut usize, name: &str) -> Result<&'a str, String> {
    *i += 1;
    args.get(*i)
        .map(String::as_str)
        .ok_or_else(|| format!("{name} needs a value\n{}", usage()))
}

fn number<T: std::str::FromStr>(s: &str, name: &str) -> Result<T, String> {
    s.parse()
        .map_err(|_| format!("{name}: {s:?} is not a number"))
}

fn run(args: &[String]) -> Result<ExitCode, String> {
    let mut o = Options {
        seconds: 60.0,
        targets: Vec::new(),
        seed: 1,
        out: std::env::temp_dir().join("collinear-fuzz-out"),
        batch: 200,
        mem_mib: 2048,
        input_timeout: Duration::from_secs(10),
        in_process_profile: false,
    };
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--list" => {
                for t in targets::all() {
                    println!("{:<20} {}", t.name, t.reader);
                }
                return Ok(ExitCode::SUCCESS);
            }
            "--child" => return child(&args[i + 1..]),
            "--replay" => {
                let target = value(args, &mut i, "--replay")?.to_string();
                let file = PathBuf::from(value(args, &mut i, "--replay")?);
                let mut mem = o.mem_mib;
                if args.get(i + 1).map(String::as_str) == Some("--mem-mib") {
                    i += 1;
                    mem = number(value(args, &mut i, "--mem-mib")?, "--mem-mib")?;
                }
                return replay(&target, &file, mem);
            }
            "--write-corpus" => {
                let dir = PathBuf::from(value(args, &mut i, "--write-corpus")?);
                return write_corpus(&dir);
            }
            "--seconds" => o.seconds = number(value(args, &mut i, "--seconds")?, "--seconds")?,
            "--target" => o.targets.push(value(args, &mut i, "--target")?.to_string()),
            "--seed" => o.seed = number(value(args, &mut i, "--seed")?, "--seed")?,
            "--out" => o.out = PathBuf::from(value(args, &mut i, "--out")?),
            "--batch" => o.batch = number(value(args, &mut i, "--batch")?, "--batch")?,
            "--mem-mib" => o.mem_mib = number(value(args, &mut i, "--mem-mib")?, "--mem-mib")?,
            "--input-timeout-ms" => {
                let ms: u64 = number(
                    value(args, &mut i, "--input-timeout-ms")?,
                    "--input-timeout-ms",
                )?;
                o.input_timeout = Duration::from_millis(ms);
            }
            "--in-process-profile" => o.in_process_profile = true,
            "-h" | "--help" => {
                println!("{}", usage());
                return Ok(ExitCode::SUCCESS);
            }
            other => return Err(format!("unknown argument {other:?}\n{}", usage())),
        }
        i += 1;
    }
    campaign(&o)
}

fn profile_for(target: &str, in_process: bool) -> Profile {
    if in_process {
        known::in_process_profile(target)
    } else {
        Profile::full()
    }
}

/// Runs `f` on a thread with the input stack, returning what it returns (None if it panicked,
/// which the silent hook has recorded already).
fn on_input_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Option<T> {
    std::thread::Builder::new()
        .name("fuzz-input".into())
        .stack_size(STACK_BYTES)
        .spawn(f)
        .ok()?
        .join()
        .ok()
}

/// Child: `--child TARGET SEED START COUNT MEM_MIB IN_PROCESS(0|1)`. Prints `start i` before
/// and `done i ok|err|panic ...` after each input, `end` at the end.
fn child(args: &[String]) -> Result<ExitCode, String> {
    let [target, seed, start, count, mem, in_process] = args else {
        return Err("--child needs TARGET SEED START COUNT MEM_MIB IN_PROCESS".into());
    };
    let target = target.clone();
    let seed: u64 = number(seed, "seed")?;
    let start: u64 = number(start, "start")?;
    let count: u64 = number(count, "count")?;
    let mem: u64 = number(mem, "mem")?;
    let in_process = in_process == "1";
    limit_address_space(mem << 20);
    runner::silence_panics();
    let done = on_input_thread(move || -> Result<(), String> {
        let t = targets::by_name(&target).ok_or_else(|| format!("no target {target}"))?;
        let stream = InputStream::new(&t, profile_for(t.name, in_process), seed);
        let mut out = std::io::stdout().lock();
        for i in start..start + count {
            let input = stream.input(i);
            let _ = writeln!(out, "start {i}");
            let _ = out.flush();
            let line = match runner::run_one(&t, &input) {
                Outcome::Ok => "ok".to_string(),
                Outcome::Err(_) => "err".to_string(),
                Outcome::Panic { signature, message } => {
                    format!("panic {}\t{}", one_line(&signature), one_line(&message))
                }
            };
            let _ = writeln!(out, "done {i} {line}");
            let _ = out.flush();
        }
        let _ = writeln!(out, "end");
        let _ = out.flush();
        Ok(())
    });
    targets::remove_scratch();
    match done {
        Some(Ok(())) => Ok(ExitCode::SUCCESS),
        Some(Err(e)) => Err(e),
        None => Err("the child's input thread panicked".into()),
    }
}

fn one_line(s: &str) -> String {
    s.chars()
        .take(400)
        .map(|c| if c == '\n' || c == '\t' { ' ' } else { c })
        .collect()
}

/// One input in this process, under the memory limit: prints `ok`, `err MESSAGE` or
/// `panic SIGNATURE\tMESSAGE`; exits 0 for ok and err, [`PANIC_STATUS`] for a panic.
fn replay(target: &str, file: &Path, mem_mib: u64) -> Result<ExitCode, String> {
    let t = targets::by_name(target).ok_or_else(|| format!("no target {target:?} (see --list)"))?;
    let input = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    limit_address_space(mem_mib << 20);
    runner::silence_panics();
    let outcome =
        on_input_thread(move || runner::run_one(&t, &input)).ok_or("the input thread failed")?;
    targets::remove_scratch();
    match outcome {
        Outcome::Ok => {
            println!("ok");
            Ok(ExitCode::SUCCESS)
        }
        Outcome::Err(e) => {
            println!("err {}", one_line(&e));
            Ok(ExitCode::SUCCESS)
        }
        Outcome::Panic { signature, message } => {
            println!("panic {}\t{}", one_line(&signature), one_line(&message));
            Ok(ExitCode::from(PANIC_STATUS))
        }
    }
}

fn write_corpus(dir: &Path) -> Result<ExitCode, String> {
    for t in targets::all() {
        let folder = dir.join(t.name);
        std::fs::create_dir_all(&folder).map_err(|e| format!("{}: {e}", folder.display()))?;
        for (k, seed) in (t.seeds)().iter().enumerate() {
            let path = folder.join(format!("seed-{k:02}.{}", t.ext));
            std::fs::write(&path, seed).map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    println!("wrote the writer-made seeds under {}", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// What a child run of one input did, seen from outside.
#[derive(Clone, Debug, PartialEq)]
enum Verdict {
    Clean,
    Panic(String, String),
    Abort(String, String),
    Timeout,
}

impl Verdict {
    fn signature(&self) -> Option<&str> {
        match self {
            Verdict::Clean => None,
            Verdict::Panic(s, _) | Verdict::Abort(s, _) => Some(s),
            Verdict::Timeout => Some("timeout"),
        }
    }
}

fn exe() -> Result<PathBuf, String> {
    std::env::current_exe().map_err(|e| format!("cannot find this executable: {e}"))
}

/// Whether an abort's signature is an allocation failure (the runtime's "memory allocation of
/// N bytes failed" under the address-space limit).
fn is_oom(signature: &str) -> bool {
    signature.contains("memory allocation of")
}

/// The signature of a dead child: its signal and the first line of its stderr.
fn abort_signature(status: std::process::ExitStatus, stderr: &str) -> (String, String) {
    use std::os::unix::process::ExitStatusExt;
    let how = match status.signal() {
        Some(sig) => format!("signal {sig}"),
        None => format!("exit {}", status.code().unwrap_or(-1)),
    };
    let first = stderr
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("(no message)");
    (
        format!("abort ({how}): {}", generalise(first)),
        stderr.trim().to_string(),
    )
}

fn wait_with_timeout(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let start = Instant::now();
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Replays one input in a child process.
fn replay_in_child(o: &Options, target: &Target, input: &[u8]) -> Result<Verdict, String> {
    let scratch = o.out.join(".scratch");
    std::fs::create_dir_all(&scratch).map_err(|e| format!("{}: {e}", scratch.display()))?;
    let file = scratch.join(format!("candidate.{}", target.ext));
    std::fs::write(&file, input).map_err(|e| format!("{}: {e}", file.display()))?;
    let mut child = Command::new(exe()?)
        .args(["--replay", target.name])
        .arg(&file)
        .args(["--mem-mib", &o.mem_mib.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start a child: {e}"))?;
    let (mut out, mut err) = (child.stdout.take(), child.stderr.take());
    let readers = std::thread::spawn(move || {
        let (mut a, mut b) = (String::new(), String::new());
        if let Some(o) = out.as_mut() {
            let _ = o.read_to_string(&mut a);
        }
        if let Some(e) = err.as_mut() {
            let _ = e.read_to_string(&mut b);
        }
        (a, b)
    });
    let pid = child.id();
    let status = wait_with_timeout(&mut child, o.input_timeout + Duration::from_secs(2));
    let _ = std::fs::remove_dir_all(std::env::temp_dir().join(format!("collinear-fuzz-{pid}")));
    let Some(status) = status else {
        return Ok(Verdict::Timeout);
    };
    let (stdout, stderr) = readers.join().unwrap_or_default();
    if status.success() {
        return Ok(Verdict::Clean);
    }
    if status.code() == Some(i32::from(PANIC_STATUS)) {
        let rest = stdout.trim().strip_prefix("panic ").unwrap_or("");
        let (sig, msg) = rest.split_once('\t').unwrap_or((rest, ""));
        return Ok(Verdict::Panic(sig.to_string(), msg.to_string()));
    }
    let (sig, msg) = abort_signature(status, &stderr);
    Ok(Verdict::Abort(sig, msg))
}

/// The crashes of a campaign: signature -> (kind, saved input).
type Found = BTreeMap<(String, String), (String, PathBuf)>;

struct Campaign<'a> {
    o: &'a Options,
    found: Found,
}

impl Campaign<'_> {
    /// Confirms, minimises and saves a crash of `input`, once per signature.
    fn record(&mut self, target: &Target, input: &[u8], verdict: &Verdict, stats: &mut Stats) {
        let Some(sig) = verdict.signature().map(str::to_string) else {
            return;
        };
        *stats.signatures.entry(sig.clone()).or_default() += 1;
        let key = (target.name.to_string(), sig.clone());
        if self.found.contains_key(&key) {
            return;
        }
        let (kind, message) = match verdict {
            Verdict::Panic(_, m) => ("panic", m.clone()),
            Verdict::Abort(s, m) if is_oom(s) => ("oom", m.clone()),
            Verdict::Abort(_, m) => ("abort", m.clone()),
            Verdict::Timeout => (
                "timeout",
                format!("no result within {:?}", self.o.input_timeout),
            ),
            Verdict::Clean => return,
        };
        // Timeouts take the whole limit per try; they are saved as found.
        let small = if kind == "timeout" {
            input.to_vec()
        } else {
            let o = self.o;
            minimise(input, 150, |c| {
                replay_in_child(o, target, c)
                    .ok()
                    .as_ref()
                    .and_then(Verdict::signature)
                    == Some(&sig)
            })
        };
        match save_crash(&self.o.out, target, kind, &small, &sig, &message) {
            Ok(path) => {
                println!("  {kind}: {} -> {}", sig, path.display());
                self.found.insert(key, (kind.to_string(), path));
            }
            Err(e) => eprintln!("fuzz: cannot save a crash: {e}"),
        }
    }

    /// Runs inputs `start..start + count` of a target in child processes, restarting after
    /// each crash.
    fn batch(
        &mut self,
        target: &Target,
        stream: &InputStream,
        start: u64,
        count: u64,
        stats: &mut Stats,
    ) -> Result<(), String> {
        let o = self.o;
        let mut next = start;
        let end = start + count;
        while next < end {
            let mut child = Command::new(exe()?)
                .arg("--child")
                .args([
                    target.name.to_string(),
                    stream.seed.to_string(),
                    next.to_string(),
                    (end - next).to_string(),
                    o.mem_mib.to_string(),
                    if o.in_process_profile { "1" } else { "0" }.to_string(),
                ])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .map_err(|e| format!("cannot start a child: {e}"))?;
            let pid = child.id();
            let stdout = child.stdout.take().ok_or("no child stdout")?;
            let mut stderr = child.stderr.take().ok_or("no child stderr")?;
            let err_reader = std::thread::spawn(move || {
                let mut s = String::new();
                let _ = stderr.read_to_string(&mut s);
                s
            });
            let (tx, rx) = mpsc::channel();
            std::thread::spawn(move || {
                for line in BufReader::new(stdout).lines() {
                    let Ok(line) = line else { break };
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
            let mut in_flight: Option<u64> = None;
            let mut finished = false;
            let mut timed_out = false;
            loop {
                // Starting a child (corpus, seeds) may take longer than one input.
                let limit = if in_flight.is_some() {
                    o.input_timeout
                } else {
                    o.input_timeout.max(Duration::from_secs(60))
                };
                match rx.recv_timeout(limit) {
                    Ok(line) => {
                        let mut parts = line.splitn(3, ' ');
                        match (parts.next(), parts.next(), parts.next()) {
                            (Some("start"), Some(i), _) => in_flight = i.parse().ok(),
                            (Some("done"), Some(i), Some(rest)) => {
                                let i: u64 = i.parse().unwrap_or(next);
                                in_flight = None;
                                next = i + 1;
                                stats.tried += 1;
                                if rest == "ok" {
                                    stats.ok += 1;
                                } else if rest == "err" {
                                    stats.err += 1;
                                } else {
                                    stats.panics += 1;
                                    let body = rest.strip_prefix("panic ").unwrap_or(rest);
                                    let (sig, msg) = body.split_once('\t').unwrap_or((body, ""));
                                    let verdict = Verdict::Panic(sig.to_string(), msg.to_string());
                                    let input = stream.input(i);
                                    self.record(target, &input, &verdict, stats);
                                }
                            }
                            (Some("end"), _, _) => {
                                finished = true;
                                break;
                            }
                            _ => {}
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        timed_out = true;
                        let _ = child.kill();
                        break;
                    }
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                }
            }
            let status = child.wait().map_err(|e| format!("child: {e}"))?;
            let stderr = err_reader.join().unwrap_or_default();
            let _ =
                std::fs::remove_dir_all(std::env::temp_dir().join(format!("collinear-fuzz-{pid}")));
            if finished && status.success() {
                return Ok(());
            }
            let Some(i) = in_flight else {
                if !timed_out && !finished {
                    return Err(format!(
                        "a child died between inputs ({status}): {}",
                        stderr.trim()
                    ));
                }
                if timed_out {
                    return Err("a child started no input within 60 s".into());
                }
                return Ok(());
            };
            stats.tried += 1;
            next = i + 1;
            let input = stream.input(i);
            let first_try = if timed_out {
                Verdict::Timeout
            } else {
                let (sig, msg) = abort_signature(status, &stderr);
                Verdict::Abort(sig, msg)
            };
            // Re-find the input: alone first, then every input of the batch up to it, one by one.
            let mut culprit = None;
            match replay_in_child(o, target, &input)? {
                Verdict::Clean | Verdict::Panic(..) => {
                    for j in start..i {
                        let candidate = stream.input(j);
                        let v = replay_in_child(o, target, &candidate)?;
                        if matches!(v, Verdict::Abort(..) | Verdict::Timeout) {
                            culprit = Some((candidate, v));
                            break;
                        }
                    }
                }
                v => culprit = Some((input.clone(), v)),
            }
            let (bytes, verdict) = culprit.unwrap_or((input, first_try));
            match &verdict {
                Verdict::Timeout => stats.timeouts += 1,
                Verdict::Abort(sig, _) if is_oom(sig) => stats.ooms += 1,
                _ => stats.aborts += 1,
            }
            self.record(target, &bytes, &verdict, stats);
        }
        Ok(())
    }
}

fn campaign(o: &Options) -> Result<ExitCode, String> {
    let all = targets::all();
    let chosen: Vec<&Target> = if o.targets.is_empty() {
        all.iter().collect()
    } else {
        let mut v = Vec::new();
        for name in &o.targets {
            v.push(
                all.iter()
                    .find(|t| t.name == name)
                    .ok_or_else(|| format!("no target {name:?} (see --list)"))?,
            );
        }
        v
    };
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    println!(
        "fuzz: {} target(s), {:.0} s, seed {}, batches of {}, {} MiB address space, {:?} per input, crashes under {}",
        chosen.len(),
        o.seconds,
        o.seed,
        o.batch,
        o.mem_mib,
        o.input_timeout,
        o.out.display()
    );
    let per_target = Duration::from_secs_f64(o.seconds / chosen.len() as f64);
    let mut campaign = Campaign {
        o,
        found: Found::new(),
    };
    let mut totals: Vec<(&str, Stats)> = Vec::new();
    for target in chosen {
        let began = Instant::now();
        let stream = InputStream::new(
            target,
            profile_for(target.name, o.in_process_profile),
            o.seed,
        );
        let mut stats = Stats::default();
        let mut start = 0;
        while began.elapsed() < per_target {
            campaign.batch(target, &stream, start, o.batch, &mut stats)?;
            start += o.batch;
        }
        stats.seconds = began.elapsed().as_secs_f64();
        println!("{}", runner::stats_row(target.name, &stats));
        totals.push((target.name, stats));
    }
    let _ = std::fs::remove_dir_all(o.out.join(".scratch"));
    println!("\n{}", runner::STATS_HEADER);
    let mut sum = Stats::default();
    for (name, s) in &totals {
        println!("{}", runner::stats_row(name, s));
        sum.add(s);
    }
    println!("{}", runner::stats_row("total", &sum));
    if campaign.found.is_empty() {
        println!("\nno crashes");
    } else {
        println!("\ncrashes (one saved input per signature):");
        for ((target, sig), (kind, path)) in &campaign.found {
            println!("  {target} [{kind}] {sig}\n      {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
