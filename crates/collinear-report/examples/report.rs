//! Makes the report of a result file: `cargo run --release -p collinear-report --example report
//! -- RESULT.json OUT.html [IMAGES...]` (the images, when given, are overlaid).

use std::path::{Path, PathBuf};

use collinear_io::{read_json, CalibrationResult};
use collinear_report::{write_report, ReportOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [result, out, images @ ..] = args.as_slice() else {
        return Err("usage: report RESULT.json OUT.html [IMAGES...]".into());
    };
    let result: CalibrationResult = read_json(Path::new(result))?;
    let options = ReportOptions {
        overlay_images: images.iter().map(PathBuf::from).collect(),
        ..ReportOptions::default()
    };
    write_report(Path::new(out), &result, &options)?;
    println!("wrote {out}");
    Ok(())
}
