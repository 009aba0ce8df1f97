//! Runs collinear's detector on images and prints one JSON object per image (one per line):
//! `{"image": PATH, "found": bool, "ms": detection time, "decode_ms": image loading time, "ids":
//! [...], "points": [[u, v], ...]}`
//! or `{"image": PATH, "error": MESSAGE}`. Pixel convention: (0, 0) is the centre of the
//! top-left pixel. Used by bench/detect_vs_opencv.py.
//!
//! `cargo run --release -p collinear-detect --example detect_json -- SPEC IMAGE...`

use std::time::Instant;

use collinear_detect::{detect_target, load_gray};
use collinear_io::parse_target_spec;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((spec, images)) = args.split_first() else {
        eprintln!("usage: detect_json SPEC IMAGE...");
        std::process::exit(2);
    };
    let geometry = match parse_target_spec(spec) {
        Ok((g, _)) => g,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    for path in images {
        let loading = Instant::now();
        let loaded = load_gray(path);
        let decode_ms = loading.elapsed().as_secs_f64() * 1e3;
        let line = match loaded {
            Err(e) => serde_json::json!({"image": path, "error": e.to_string()}),
            Ok(image) => {
                let start = Instant::now();
                let result = detect_target(&image, &geometry);
                let ms = start.elapsed().as_secs_f64() * 1e3;
                match result {
                    Err(e) => serde_json::json!({"image": path, "error": e.to_string()}),
                    Ok(None) => serde_json::json!({
                        "image": path,
                        "found": false,
                        "ms": ms,
                        "decode_ms": decode_ms,
                    }),
                    Ok(Some(d)) => serde_json::json!({
                        "image": path,
                        "found": true,
                        "ms": ms,
                        "decode_ms": decode_ms,
                        "ids": d.ids,
                        "points": d.pixels.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
                    }),
                }
            }
        };
        println!("{line}");
    }
}
