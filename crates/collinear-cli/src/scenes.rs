//! The default cameras and captures of the demo and of `collinear simulate`, and the parsing of
//! the few flags that change them.

use anyhow::Context;
use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::TargetGeometry;
use collinear_sim::{BoardWarp, NetworkSpec, NoiseSpec, PlanarSpec};

/// A realistic parameter set for `model` on an image of `size`: a lens with about 80 degrees of
/// horizontal field of view and noticeable barrel distortion that stays invertible out to the
/// image corners (a fisheye: about 190 degrees across the diagonal).
pub fn default_camera(model: LensModel, size: ImageSize) -> anyhow::Result<Camera> {
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let fisheye = !model.is_perspective();
    let f = if fisheye { 0.31 * w } else { 0.6 * w };
    // The unified families' focal parameters are the on-axis focal length times (1 + xi).
    let xi = match model {
        LensModel::DoubleSphere => -0.18,
        LensModel::Mei => 1.1,
        _ => 0.0,
    };
    let f_unified = f * (1.0 + xi);
    let params = model
        .param_names()
        .iter()
        .map(|name| match (*name, fisheye) {
            ("fx", _) => f_unified * 1.002,
            ("fy" | "c", _) => f_unified,
            ("cx", _) => 0.5 * (w - 1.0) + 0.013 * w,
            ("cy", _) => 0.5 * (h - 1.0) - 0.009 * h,
            ("xi", _) => xi,
            ("alpha", _) if model == LensModel::DoubleSphere => 0.59,
            ("alpha", _) => 0.62,
            ("beta", _) => 1.05,
            ("k1", true) if model == LensModel::Mei => -0.08,
            ("k2", true) if model == LensModel::Mei => 0.01,
            ("k1", true) => 0.02,
            ("k2", true) => -0.01,
            ("k3", true) => 0.003,
            ("k4", true) => -0.0005,
            ("k1" | "K1", false) => -0.18,
            ("k2" | "K2", false) => 0.05,
            ("k3" | "K3", false) => -0.005,
            ("p1" | "P2", false) => 4e-4,
            ("p2" | "P1", false) => -2.5e-4,
            _ => 0.0,
        })
        .collect();
    Camera::new(model, params, size).context("building the default camera")
}

/// Applies `name=value,name=value` overrides to a camera's parameters.
pub fn override_params(camera: &mut Camera, overrides: &str) -> anyhow::Result<()> {
    let names = camera.model.param_names();
    for item in overrides.split(',').filter(|s| !s.trim().is_empty()) {
        let (name, value) = item
            .split_once('=')
            .with_context(|| format!("--params: \"{item}\" is not name=value"))?;
        let index = names
            .iter()
            .position(|n| *n == name.trim())
            .with_context(|| {
                format!(
                    "--params: model {} has no parameter \"{}\" (it has {})",
                    camera.model.name(),
                    name.trim(),
                    names.join(", ")
                )
            })?;
        camera.params[index] = value
            .trim()
            .parse()
            .with_context(|| format!("--params: \"{value}\" is not a number"))?;
    }
    *camera = Camera::new(camera.model, camera.params.clone(), camera.image_size)
        .context("--params gave an invalid camera")?;
    Ok(())
}

/// The demo's capture: a 10 x 7 chessboard of 25 mm squares, 20 views with tilts up to 45
/// degrees and 90-degree rolls, 0.2 px noise.
pub fn default_planar(camera: Camera, seed: u64) -> PlanarSpec {
    PlanarSpec {
        camera,
        board: TargetGeometry::Chessboard {
            cols: 10,
            rows: 7,
            square: 25.0,
        },
        units: "mm".into(),
        warp: BoardWarp::default(),
        num_images: 20,
        max_tilt_deg: 45.0,
        rolls: true,
        fill: (0.5, 0.8),
        noise: NoiseSpec {
            sigma_px: 0.2,
            ..NoiseSpec::default()
        },
        seed,
    }
}

/// A convergent network: 12 stations at 45 degrees elevation, 4 m from a 3 m x 2 m field with
/// 0.5 m relief; 8 control and 8 check points surveyed to 0.5 mm.
pub fn default_network(camera: Camera, seed: u64) -> NetworkSpec {
    NetworkSpec {
        camera,
        units: "mm".into(),
        num_points: 150,
        extent: [3000.0, 2000.0],
        relief: 500.0,
        num_stations: 12,
        distance: 4000.0,
        elevation_deg: 45.0,
        rolls: true,
        num_control: 8,
        num_check: 8,
        survey_sigma: 0.5,
        free_approx_sigma: 50.0,
        noise: NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        },
        seed,
    }
}
