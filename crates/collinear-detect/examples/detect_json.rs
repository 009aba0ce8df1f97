//! Runs collinear's detector on images and prints one JSON object per image (one per line):
//! `{"image": PATH, "found": bool, "ms": detection time, "decode_ms": image loading time, "ids":
//! [...], "points": [[u, v], ...]}`
//! or `{"image": PATH, "error": MESSAGE}`. Pixel convention: (0, 0) is the centre of the
//! top-left pixel. Used by bench/detect_vs_opencv.py.
//!
//! `cargo run --release -p collinear-detect --example detect_json -- SPEC IMAGE...`
//! (SPEC: a target spec such as `chessboard:9x6:25mm`, or a `.json` collinear-target file, e.g.
//! a dot field).

use std::time::Instant;

use collinear_detect::{detect_target, load_gray};
use collinear_io::{parse_target_spec, read_json, TargetField};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((spec, images)) = args.split_first() else {
        eprintln!("usage: detect_json SPEC IMAGE...");
        std::process::exit(2);
    };
    let target = if spec.ends_with(".json") {
        read_json::<TargetField>(std::path::Path::new(spec)).map_err(|e| e.to_string())
    } else {
        parse_target_spec(spec).map(|(geometry, units)| TargetField {
            units,
            geometry,
            points: Vec::new(),
            scale_bars: Vec::new(),
        })
    };
    let target = match target {
        Ok(t) => t,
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
                let result = detect_target(&image, &target);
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
