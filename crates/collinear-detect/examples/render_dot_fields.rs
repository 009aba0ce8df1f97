//! Renders dot-field benchmark images with known truth (collinear-sim), for
//! bench/detect_dots_vs_opencv.py: paper 003's stepped field (3 levels, 2.5 mm lattice, 0.8 mm
//! dots) in 720 x 540 normal-case views, per scenario several camera positions.
//!
//! `cargo run --release -p collinear-detect --example render_dot_fields -- OUTDIR [N]`
//! writes `OUTDIR/field.json` (the collinear-target), `OUTDIR/<scenario>/view_KK.png` and
//! `OUTDIR/truth.json`: `[{"scenario", "images": [{"file", "ids": [...], "points": [[u, v],
//! ...], "whole": [bool, ...]}]}]`, the projected 3D centre of every dot in view (pixel (0, 0) =
//! centre of the top-left pixel).

use std::path::PathBuf;

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_geom::transform::Rigid3;
use collinear_io::write_json;
use collinear_sim::{
    dot_field_target, render_dot_field, DotFieldRenderOptions, DotFieldSpec, RayMap, RenderOptions,
};
use nalgebra::{Matrix3, Rotation3, Vector3};

fn camera(distorted: bool) -> Camera {
    let (w, h, f) = (720u32, 540u32, 1500.0);
    let size = ImageSize {
        width: w,
        height: h,
    };
    let (cx, cy) = (f64::from(w - 1) / 2.0 + 4.0, f64::from(h - 1) / 2.0 - 3.0);
    if distorted {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: false,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        Camera::new(model, vec![f, f, cx, cy, -0.2, 0.03, 2e-4, -1e-4], size)
    } else {
        Camera::new(LensModel::Pinhole { skew: false }, vec![f, f, cx, cy], size)
    }
    .expect("valid camera")
}

/// Camera above field point (x, y) at height z, looking down field -z, tilted (radians).
fn pose(x: f64, y: f64, z: f64, tilt_x: f64, tilt_y: f64) -> Rigid3 {
    let down = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let rotation = Rotation3::from_euler_angles(tilt_x, tilt_y, 0.03).into_inner() * down;
    Rigid3 {
        rotation,
        translation: -(rotation * Vector3::new(x, y, z)),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first().map(PathBuf::from) else {
        eprintln!("usage: render_dot_fields OUTDIR [N]");
        std::process::exit(2);
    };
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(4);
    let spec = DotFieldSpec::default();
    std::fs::create_dir_all(&out).expect("output folder");
    write_json(
        &out.join("field.json"),
        &dot_field_target(&spec, "mm").expect("field"),
    )
    .expect("field.json");
    let plain = DotFieldRenderOptions::default();
    let rough = DotFieldRenderOptions {
        render: RenderOptions {
            blur_sigma_px: 1.0,
            noise_sigma: 3.0,
            ..plain.render
        },
        vignetting: 0.4,
        gradient: 0.25,
        ..plain
    };
    let artefacts = DotFieldRenderOptions {
        dust_specks: 60,
        scratch: true,
        reflection: true,
        ..rough
    };
    // (name, distorted lens, options, height mm, tilt rad)
    let scenarios = [
        ("clean", false, plain, 110.0, 0.0),
        ("shaded_blur_noise", false, rough, 110.0, 0.0),
        ("artefacts", false, artefacts, 110.0, 0.0),
        ("distorted_tilt", true, rough, 110.0, 0.12),
        ("large_dots", false, rough, 40.0, 0.0),
    ];
    let mut truth = Vec::new();
    for (name, distorted, options, z, tilt) in scenarios {
        let cam = camera(distorted);
        let rays = RayMap::new(&cam);
        std::fs::create_dir_all(out.join(name)).expect("scenario folder");
        let mut images = Vec::new();
        for k in 0..n {
            let a = k as f64 * 2.4;
            let view = pose(
                1.1 * a.cos(),
                0.9 * a.sin(),
                z,
                tilt * a.sin(),
                -tilt * a.cos(),
            );
            let options = DotFieldRenderOptions {
                render: RenderOptions {
                    seed: k as u64 + 1,
                    ..options.render
                },
                ..options
            };
            let img = render_dot_field(&spec, &cam, &rays, &view, &options).expect("render");
            let file = out.join(name).join(format!("view_{k:02}.png"));
            img.image.save(&file).expect("png");
            images.push(serde_json::json!({
                "file": file,
                "ids": img.dots.iter().map(|d| d.id).collect::<Vec<_>>(),
                "points": img.dots.iter().map(|d| [d.pixel.x, d.pixel.y]).collect::<Vec<_>>(),
                "whole": img.dots.iter().map(|d| d.whole).collect::<Vec<_>>(),
            }));
        }
        truth.push(serde_json::json!({"scenario": name, "images": images}));
    }
    std::fs::write(
        out.join("truth.json"),
        serde_json::to_string(&truth).expect("json"),
    )
    .expect("truth.json");
}
