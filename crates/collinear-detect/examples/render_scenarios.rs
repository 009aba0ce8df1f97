//! Renders benchmark images of calibration targets with known truth (collinear-sim), for
//! bench/detect_vs_opencv.py: per scenario N views of varied pose (tilt up to 50 degrees, rolls),
//! optionally blurred, noisy and through a distorting lens.
//!
//! `cargo run --release -p collinear-detect --example render_scenarios -- OUTDIR [N]`
//! writes `OUTDIR/<scenario>/view_KK.png` and `OUTDIR/truth.json`:
//! `[{"scenario", "spec", "images": [{"file", "ids": [...], "points": [[u, v], ...]}]}]`, the
//! exact projections of every board point inside the image (pixel (0, 0) = centre of the
//! top-left pixel).

use std::path::PathBuf;

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_detect::aruco_dictionary;
use collinear_geom::transform::Rigid3;
use collinear_io::parse_target_spec;
use collinear_sim::{
    render_coded_board, simulate_planar, BoardWarp, MarkerCodes, NoiseSpec, PlanarSpec, RayMap,
    RenderOptions,
};

fn camera(distorted: bool) -> Camera {
    let (w, h, f) = (640u32, 480u32, 560.0);
    let size = ImageSize {
        width: w,
        height: h,
    };
    let centre = [f64::from(w - 1) / 2.0 + 4.0, f64::from(h - 1) / 2.0 - 3.0];
    if distorted {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: false,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        let p = vec![f, f * 1.002, centre[0], centre[1], -0.25, 0.07, 2e-4, -1e-4];
        Camera::new(model, p, size).expect("camera")
    } else {
        Camera::new(
            LensModel::Pinhole { skew: false },
            vec![f, f, centre[0], centre[1]],
            size,
        )
        .expect("camera")
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = PathBuf::from(args.first().map_or("bench_out", String::as_str));
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(8);
    // (name, spec, distorted, blur sigma px, noise sigma grey levels)
    let scenarios = [
        ("chess_clean", "chessboard:9x6:30mm", false, 0.0, 0.0),
        ("chess_blur_noise", "chessboard:9x6:30mm", false, 1.5, 4.0),
        ("chess_distorted", "chessboard:9x6:30mm", true, 0.7, 2.0),
        ("circles_clean", "circles:7x6:30mm:8mm", false, 0.0, 0.0),
        (
            "acircles_blur_noise",
            "acircles:4x11:20mm:7mm",
            false,
            1.0,
            3.0,
        ),
        (
            "charuco_clean",
            "charuco:5x7:40mm:20mm:DICT_6X6_250",
            false,
            0.0,
            0.0,
        ),
        (
            "charuco_blur_noise",
            "charuco:5x7:40mm:20mm:DICT_6X6_250",
            false,
            1.2,
            3.0,
        ),
        (
            "charuco_distorted",
            "charuco:5x7:40mm:20mm:DICT_6X6_250",
            true,
            0.7,
            2.0,
        ),
    ];
    let dict = aruco_dictionary("DICT_6X6_250").expect("dictionary");
    let codes = MarkerCodes {
        bits_per_side: dict.bits_per_side,
        codes: dict.codes.clone(),
    };
    let mut all = Vec::new();
    for (k, (name, spec, distorted, blur, noise)) in scenarios.iter().enumerate() {
        let (geometry, units) = parse_target_spec(spec).expect("spec");
        let cam = camera(*distorted);
        let rays = RayMap::new(&cam);
        let sim = simulate_planar(&PlanarSpec {
            camera: cam.clone(),
            board: geometry.clone(),
            units,
            warp: BoardWarp::default(),
            num_images: n,
            max_tilt_deg: 50.0,
            rolls: true,
            fill: (0.45, 0.75),
            noise: NoiseSpec {
                sigma_px: 0.0,
                outlier_fraction: 0.0,
                ..NoiseSpec::default()
            },
            seed: 100 + k as u64,
        })
        .expect("simulation");
        let dir = out.join(name);
        std::fs::create_dir_all(&dir).expect("output folder");
        let mut images = Vec::new();
        for (i, (t, o)) in sim
            .truth
            .images
            .iter()
            .zip(&sim.observations.images)
            .enumerate()
        {
            let pose = Rigid3::from(&t.cam_from_world);
            let options = RenderOptions {
                supersample: 6,
                blur_sigma_px: *blur,
                noise_sigma: *noise,
                seed: 1000 * k as u64 + i as u64,
                ..RenderOptions::default()
            };
            let img = render_coded_board(
                &geometry,
                Some(&codes),
                &BoardWarp::default(),
                &rays,
                &pose,
                &options,
            )
            .expect("render");
            let file = dir.join(format!("view_{i:02}.png"));
            img.save(&file).expect("write png");
            let mut pts = o.points.clone();
            pts.sort_by_key(|p| p.id);
            images.push(serde_json::json!({
                "file": file,
                "ids": pts.iter().map(|p| p.id).collect::<Vec<_>>(),
                "points": pts.iter().map(|p| [p.u, p.v]).collect::<Vec<_>>(),
            }));
        }
        all.push(serde_json::json!({"scenario": name, "spec": spec, "images": images}));
        eprintln!("rendered {name}");
    }
    std::fs::write(
        out.join("truth.json"),
        serde_json::to_string_pretty(&all).expect("json"),
    )
    .expect("write truth");
}
