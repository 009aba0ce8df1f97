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
                m.param_names().join(" ")
            );
        }
        println!("\nOther OpenCV combinations are named like opencv(k3,rational,thin_prism,tilt); Brown models like brown-k4-p-b.");
    }
    Ok(ExitCode::SUCCESS)
}
