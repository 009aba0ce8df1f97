use std::process::ExitCode;

use clap::Args;
use collinear_camera::LensModel;

#[derive(Args)]
pub struct ModelsArgs {
    /// Print as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &ModelsArgs) -> anyhow::Result<ExitCode> {
    let models = LensModel::all();
    if args.json {
        let list: Vec<_> = models
            .iter()
            .map(|m| serde_json::json!({"name": m.name(), "parameters": m.param_names()}))
            .collect();
        println!("{}", serde_json::to_string_pretty(&list)?);
    } else {
        println!("{:<18} {:>3}  parameters", "model", "n");
        for m in &models {
            println!(
                "{:<18} {:>3}  {}",
                m.name(),
                m.num_params(),
                shown_names(&m.param_names())
            );
        }
        println!("\nOther OpenCV combinations are named like opencv(k3,rational,thin_prism,tilt); Brown models like brown-k4-p-b; splined models like splined-stereographic-o3-16x12-fov150 (any valid grid).");
    }
    Ok(ExitCode::SUCCESS)
}

/// The parameter names, with the middle of a splined model's hundreds elided.
fn shown_names(names: &[&str]) -> String {
    match names {
        [head @ .., tail_a, tail_b] if head.len() > 14 => {
            format!("{} ... {tail_a} {tail_b}", head[..8].join(" "))
        }
        _ => names.join(" "),
    }
}
