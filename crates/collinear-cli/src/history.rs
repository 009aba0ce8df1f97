//! `collinear history CALIB...`: a series of calibrations of one camera, in time order, tested
//! for stability per parameter ([`collinear_calib::analyse_history`]: control charts against
//! a baseline, a sequential alarm, step and drift tests); a table, `--json`, and an HTML page
//! with a control chart per parameter. The order is the files' top-level `"date"` strings
//! (ISO 8601, sorted as text) when every file has one, else the order of the arguments.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use collinear_calib::{analyse_history, History, HistoryOptions, ParameterEstimate, Trend};
use collinear_io::{read_json, read_json_value, CalibrationResult};

use crate::paths::PathPlan;

/// How the calibrations are put in time order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Order {
    /// By the files' "date" when every file has one, else as given.
    Auto,
    /// By the files' "date" (an error names a file without one).
    Date,
    /// As given on the command line.
    Args,
}

#[derive(Args)]
pub struct HistoryArgs {
    /// Calibrations of one camera (collinear calibration.json files, same lens model), at least 3.
    #[arg(required = true, num_args = 3..)]
    calibrations: Vec<PathBuf>,
    /// Time order of the calibrations.
    #[arg(long, value_enum, default_value_t = Order::Auto)]
    order: Order,
    /// Number of leading calibrations (in time order) whose weighted mean is the reference.
    #[arg(long, default_value_t = 1)]
    baseline: usize,
    /// Significance level per parameter (false-alarm rate of a stable parameter, at most).
    #[arg(long, default_value_t = 0.01)]
    alpha: f64,
    /// The HTML page with the control charts.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

/// One input: its label (the path as given), date, and estimate.
struct Entry {
    label: String,
    date: Option<String>,
    estimate: ParameterEstimate,
}

fn read_entry(path: &Path) -> anyhow::Result<Entry> {
    let result: CalibrationResult = read_json(path)?;
    let label = path.display().to_string();
    let estimate = ParameterEstimate::from_result(&result, &label)?;
    let raw: serde_json::Value = read_json_value(path)?;
    let date = raw.get("date").and_then(|d| d.as_str()).map(str::to_string);
    Ok(Entry {
        label,
        date,
        estimate,
    })
}

/// The entries in time order, and how that order was found.
fn ordered(mut entries: Vec<Entry>, order: Order) -> anyhow::Result<(Vec<Entry>, &'static str)> {
    let undated = entries
        .iter()
        .find(|e| e.date.is_none())
        .map(|e| e.label.clone());
    match (order, undated) {
        (Order::Args, _) | (Order::Auto, Some(_)) => Ok((entries, "argument order")),
        (Order::Date, Some(label)) => bail!(
            "--order date: {label} has no top-level \"date\" (e.g. \"date\": \"2026-12-01\"); add one or give --order args"
        ),
        (_, None) => {
            entries.sort_by(|a, b| a.date.cmp(&b.date));
            Ok((entries, "by date"))
        }
    }
}

pub fn run(args: &HistoryArgs) -> anyhow::Result<ExitCode> {
    let mut plan = PathPlan::new();
    for path in &args.calibrations {
        plan.input(path, "calibration");
    }
    if let Some(out) = &args.output {
        plan.output_file(out, "-o");
    }
    plan.check()?;
    if !(args.alpha > 0.0 && args.alpha < 1.0) {
        bail!(
            "--alpha {}: give a significance level between 0 and 1, e.g. 0.01",
            args.alpha
        );
    }
    let entries = args
        .calibrations
        .iter()
        .map(|p| read_entry(p))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (entries, how) = ordered(entries, args.order)?;
    let labels: Vec<String> = entries.iter().map(|e| e.label.clone()).collect();
    let series: Vec<ParameterEstimate> = entries.iter().map(|e| e.estimate.clone()).collect();
    let options = HistoryOptions {
        alpha: args.alpha,
        baseline: args.baseline,
    };
    let history = analyse_history(&labels, &series, &options).context("analysing the series")?;
    if let Some(out) = &args.output {
        let title = format!("collinear history: {} calibrations", labels.len());
        collinear_report::write_history_page(out, &history, &title)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        let dates: Vec<Option<String>> = entries.iter().map(|e| e.date.clone()).collect();
        let mut value = serde_json::to_value(&history)?;
        value["order"] = how.into();
        value["dates"] = serde_json::to_value(dates)?;
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        print_table(&history, how);
        if let Some(out) = &args.output {
            println!("wrote {}", out.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn verdict_word(t: Trend) -> &'static str {
    match t {
        Trend::Stable => "stable",
        Trend::Step => "step",
        Trend::Drift => "drift",
    }
}

fn print_table(h: &History, how: &str) {
    println!(
        "{} calibrations ({how}), model {}, reference: the first {}, alpha {} per parameter",
        h.labels.len(),
        h.model,
        h.baseline,
        h.alpha
    );
    println!(
        "{:<8} {:>14} {:>10} {:>8} {:>22} {:>24} {:>12} verdict",
        "param", "reference", "sigma", "disp", "step at (p)", "drift/calib (p)", "1st alarm"
    );
    for p in &h.parameters {
        let step = p.step.as_ref().map_or("-".to_string(), |s| {
            format!("{} ({:.2e})", s.index, s.p_value)
        });
        let drift = p.drift.as_ref().map_or("-".to_string(), |d| {
            format!("{:.3e} ({:.2e})", d.slope, d.p_value)
        });
        let alarm = p.first_alarm.map_or("-".to_string(), |k| k.to_string());
        println!(
            "{:<8} {:>14.6} {:>10.3e} {:>8.2} {:>22} {:>24} {:>12} {}",
            p.name,
            p.reference,
            p.reference_sigma,
            p.dispersion,
            step,
            drift,
            alarm,
            verdict_word(p.verdict)
        );
    }
    for (k, label) in h.labels.iter().enumerate() {
        println!("  {k}: {label}");
    }
    println!(
        "camera: {} (any parameter beyond alpha / {} = Bonferroni over the parameters); disp = chi2 / dof of the constant model (far above 1: the sigmas understate the scatter)",
        if h.camera_changed { "changed" } else { "no change found" },
        h.parameters.len()
    );
}
