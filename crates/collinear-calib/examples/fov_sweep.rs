//! The field-of-view sweep of issue 15: psc with its defaults on simulated captures of every
//! lens family, from narrow to beyond a hemisphere. A benchmark, not a test: it asserts
//! nothing and CI doesn't run it (a few of its cases are tests in tests/psc_fisheye.rs).
//!
//! ```sh
//! cargo run --release -p collinear-calib --example fov_sweep -- \
//!     [--families opencv5,kannala-brandt,double-sphere,eucm,mei] [--fovs 40:200:10] \
//!     [--seeds 1,2,3] [--views 20] [--noise 0.3] [--jsonl FILE] [--table]
//! ```
//!
//! Each case: the truth is `collinear_sim::camera_with_fov` (1280 x 960; perspective families
//! stop at 150 degrees), 20 views of a 9 x 6 chessboard (spanning 50-80% of the horizontal
//! field of view up to 100 degrees, 25-45% beyond, as a board held at arm's length), 0.3 px
//! noise. psc runs with the defaults, then its analysis (cross-validation and the verdict).
//! The chosen model is compared with the truth over the observed pixels of the images it posed (rotation fitted:
//! beyond them a model extrapolates) and the difference set against the rms projection
//! standard deviation the result predicts over the observed region. A case is a *wrong
//! minimum* when the difference exceeds 2.5 times the prediction plus 0.05 px (the bound of
//! tests/psc_fisheye.rs). The true model alone (psc with one candidate, the truth's family and
//! terms) gives the reference accuracy the choice must not lose.
//!
//! Prints a Markdown table per family and a summary; `--jsonl` also writes one JSON object
//! per case.

use std::io::Write;
use std::time::Instant;

use collinear_calib::{
    analyse_psc, calibrate_psc, observed_projection_sigma_px, projection_difference_at_pixels,
    AnalysisOptions, PscOptions,
};
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_sim::{camera_with_fov, simulate_planar, NoiseSpec, PlanarSpec};
use nalgebra::Vector2;
use serde_json::json;

type AnyError = Box<dyn std::error::Error>;

const SIZE: ImageSize = ImageSize {
    width: 1280,
    height: 960,
};

struct Args {
    families: Vec<LensModel>,
    fovs: Vec<f64>,
    seeds: Vec<u64>,
    views: usize,
    noise_px: f64,
    jsonl: Option<String>,
    /// Print psc's model table of every case on stderr.
    table: bool,
}

fn parse_args() -> Result<Args, AnyError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let families = value("--families")
        .unwrap_or_else(|| "opencv5,kannala-brandt,double-sphere,eucm,mei".into())
        .split(',')
        .map(LensModel::from_name)
        .collect::<Result<Vec<_>, _>>()?;
    let fovs = value("--fovs").unwrap_or_else(|| "40:200:10".into());
    let range: Vec<f64> = fovs.split(':').map(str::parse).collect::<Result<_, _>>()?;
    let [from, to, step] = range[..] else {
        return Err("--fovs takes FROM:TO:STEP in degrees".into());
    };
    let fovs = (0..)
        .map(|i| from + step * f64::from(i))
        .take_while(|f| *f <= to + 1e-9)
        .collect();
    let seeds = value("--seeds")
        .unwrap_or_else(|| "1,2,3".into())
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    Ok(Args {
        families,
        fovs,
        seeds,
        views: value("--views").map_or(Ok(20), |v| v.parse())?,
        noise_px: value("--noise").map_or(Ok(0.3), |v| v.parse())?,
        jsonl: value("--jsonl"),
        table: args.iter().any(|a| a == "--table"),
    })
}

/// One case's outcome.
struct Case {
    chosen: String,
    usable: bool,
    reasons: Vec<String>,
    difference_px: f64,
    predicted_px: f64,
    true_model_px: f64,
    cross_validation_px: f64,
    images_posed: usize,
    seconds: f64,
}

impl Case {
    fn wrong_minimum(&self) -> bool {
        // NaN (no prediction) counts as wrong.
        self.difference_px.is_nan()
            || self.difference_px > 2.5 * self.predicted_px + 0.05
            || self.predicted_px.is_nan()
    }
}

fn spec(truth: &Camera, fov: f64, args: &Args, seed: u64) -> PlanarSpec {
    let noise = NoiseSpec {
        sigma_px: args.noise_px,
        ..NoiseSpec::default()
    };
    let mut spec = PlanarSpec::chessboard_capture(truth.clone(), noise, args.views, seed);
    if fov > 100.0 {
        spec.fill = (0.25, 0.45);
    }
    spec
}

fn run_case(truth: &Camera, fov: f64, args: &Args, seed: u64) -> Result<Case, AnyError> {
    let sim = simulate_planar(&spec(truth, fov, args, seed))?;
    let (observations, target) = (&sim.observations, &sim.target);
    let start = Instant::now();
    let psc = calibrate_psc(observations, target, &PscOptions::default())?;
    if args.table {
        for t in &psc.model_table {
            eprintln!(
                "  {:16} sigma0 {:8.4} aic {:10.1} acceptable {:5} | {}",
                t.model.name(),
                t.sigma0.unwrap_or(f64::NAN),
                t.aic,
                t.acceptable,
                t.note
            );
        }
        eprintln!("  cleaning {}: {}", psc.cleaning_model, psc.chosen_reason);
    }
    let result = analyse_psc(observations, target, &psc, &AnalysisOptions::default())?;
    let seconds = start.elapsed().as_secs_f64();
    // The pixels of the images the calibration posed (an image it left out says nothing of
    // the region the result claims).
    let posed = &psc.calibration.cam_from_target;
    let observed: Vec<Vector2<f64>> = observations
        .images
        .iter()
        .zip(posed)
        .filter(|(_, pose)| pose.is_some())
        .flat_map(|(image, _)| image.points.iter().map(|p| Vector2::new(p.u, p.v)))
        .collect();
    let images_posed = posed.iter().flatten().count();
    let chosen = &psc.calibration.camera;
    let difference = projection_difference_at_pixels(truth, chosen, &observed, true)?;
    let true_only = PscOptions {
        candidates: vec![truth.model],
        ..PscOptions::default()
    };
    // The true family alone may be undetermined (a double sphere's xi and alpha on a narrow
    // lens): then there is no reference figure, not a failed case.
    let true_model_px = calibrate_psc(observations, target, &true_only)
        .ok()
        .and_then(|reference| {
            projection_difference_at_pixels(truth, &reference.calibration.camera, &observed, true)
                .ok()
        })
        .map_or(f64::NAN, |d| d.rms_px);
    let verdict = result.verdict.as_ref();
    Ok(Case {
        chosen: chosen.model.name(),
        usable: verdict.is_none_or(|v| v.usable),
        reasons: verdict.map_or_else(Vec::new, |v| {
            v.reasons.iter().map(|r| r.code.clone()).collect()
        }),
        difference_px: difference.rms_px,
        predicted_px: observed_projection_sigma_px(&observed, &result).unwrap_or(f64::NAN),
        true_model_px,
        cross_validation_px: result
            .cross_validation
            .as_ref()
            .map_or(f64::NAN, |c| c.rms_px),
        images_posed,
        seconds,
    })
}

fn main() -> Result<(), AnyError> {
    let args = parse_args()?;
    let mut jsonl = match &args.jsonl {
        Some(path) => Some(std::fs::File::create(path)?),
        None => None,
    };
    let (mut cases, mut wrong, mut refused, mut worse) = (0, 0, 0, 0);
    for &family in &args.families {
        println!("\n### truth {family}\n");
        println!("| fov | seed | chosen | verdict | diff px | predicted px | true model px | cv px | images | s |");
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for &fov in &args.fovs {
            let Ok(truth) = camera_with_fov(family, fov, SIZE) else {
                continue;
            };
            for &seed in &args.seeds {
                let row = match run_case(&truth, fov, &args, seed) {
                    Ok(case) => {
                        cases += 1;
                        wrong += usize::from(case.wrong_minimum());
                        refused += usize::from(!case.usable);
                        worse += usize::from(case.difference_px > 1.5 * case.true_model_px + 0.02);
                        if let Some(file) = jsonl.as_mut() {
                            writeln!(
                                file,
                                "{}",
                                json!({
                                    "truth": family.name(), "fov_deg": fov, "seed": seed,
                                    "truth_params": truth.params,
                                    "chosen": case.chosen, "usable": case.usable,
                                    "reasons": case.reasons, "difference_px": case.difference_px,
                                    "predicted_px": case.predicted_px,
                                    "true_model_px": case.true_model_px,
                                    "cross_validation_px": case.cross_validation_px,
                                    "images_posed": case.images_posed,
                                    "wrong_minimum": case.wrong_minimum(), "seconds": case.seconds,
                                })
                            )?;
                        }
                        format!(
                            "| {fov} | {seed} | {} | {} | {:.3}{} | {:.3} | {:.3} | {:.3} | {} | {:.1} |",
                            case.chosen,
                            if case.usable { "usable".to_string() } else { case.reasons.join(" ") },
                            case.difference_px,
                            if case.wrong_minimum() { " **wrong**" } else { "" },
                            case.predicted_px,
                            case.true_model_px,
                            case.cross_validation_px,
                            case.images_posed,
                            case.seconds
                        )
                    }
                    Err(e) => format!("| {fov} | {seed} | error: {e} | | | | | | | |"),
                };
                println!("{row}");
            }
        }
    }
    println!(
        "\n{cases} cases: {wrong} wrong minima, {refused} judged unusable, {worse} more than 1.5x (+0.02 px) off the true model's accuracy"
    );
    Ok(())
}
