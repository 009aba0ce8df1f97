//! Reproduces DBAT's and PhotoModeler's adjustments of the prague2016/cam calibration project
//! and prints the comparison tables (markdown).
//!
//! Run: `cargo run --release -p collinear-network --example prague2016`
//! (the folder defaults to ../shared/data/dbat/data/prague2016/cam; COLLINEAR_PRAGUE_CAM
//! overrides it).

#[path = "../tests/common/mod.rs"]
mod common;

use collinear_camera::LensModel;
use collinear_io::read_report_summary;
use collinear_network::{
    adjust_network, correction_bundle, correction_param_names, from_brown, to_brown, ControlUse,
    CorrectionBundleOptions, NetworkOptions, PmProject,
};
use common::{dbat_sign, prague_cam, DBAT_D4};

type Error = Box<dyn std::error::Error>;

fn load(dir: &std::path::Path, config: &str) -> Result<PmProject, Error> {
    Ok(PmProject::load(
        dir.join(format!("pmexports/{config}-no-orient-pmexport.txt")),
        dir.join(format!("ref/ctrlpts-{config}.txt")),
    )?)
}

/// Fixed camera (PhotoModeler's calibration): sigma0 against both reports.
fn fixed_camera_table(dir: &std::path::Path) -> Result<(), Error> {
    println!("## Fixed camera (PhotoModeler's calibration held), sigma0\n");
    println!("| control | PhotoModeler | DBAT 0.5.0 | collinear (image space) | diff / se | collinear, DBAT's corrected-mm residual |");
    println!("|---|---|---|---|---|---|");
    for config in ["weighted", "fixed"] {
        let project = load(dir, config)?;
        let input = project.network(&[])?;
        let pm =
            read_report_summary(dir.join(format!("pmexports/{config}-no-orient-pmreport.txt")))?;
        let dbat = read_report_summary(dir.join(format!("dbatexports/{config}-dbatreport.txt")))?;
        let model = LensModel::Brown {
            radial: 5,
            decentering: true,
            affinity: false,
        };
        let (camera, conversion) = to_brown(&project.camera, model)?;
        let options = NetworkOptions {
            model,
            initial_camera: Some(camera),
            hold_camera: true,
            // PhotoModeler and DBAT adjust every observation.
            snooping: false,
            ..NetworkOptions::default()
        };
        let r = adjust_network(&input, &options)?;
        let se = r.sigma0 / (2.0 * r.redundancy as f64).sqrt();
        let control = if config == "weighted" {
            ControlUse::AsSurveyed
        } else {
            ControlUse::Fixed
        };
        let cb = correction_bundle(
            &input,
            &r,
            &project.camera,
            &CorrectionBundleOptions {
                free: vec![false; 9],
                control,
                max_iterations: 50,
            },
        )?;
        let (p, d) = (
            pm.sigma0.unwrap_or(f64::NAN),
            dbat.sigma0.unwrap_or(f64::NAN),
        );
        println!(
            "| {config} | {p:.3} | {d:.5} | {:.5} (r = {}) | {:+.2} / {:+.2} | {:.5} |",
            r.sigma0,
            r.redundancy,
            (r.sigma0 - p) / se,
            (r.sigma0 - d) / se,
            cb.sigma0
        );
        eprintln!(
            "  ({config}: PhotoModeler camera as Brown K1-K5: {:.4} px RMS, {:.4} px max)",
            conversion.rms_px, conversion.max_px
        );
    }
    println!("\nse = sigma0 / sqrt(2 r), the standard error of sigma0; diff / se against PhotoModeler / DBAT.\n");
    Ok(())
}

/// Self-calibration against DBAT's published result (manual appendix D.4).
fn self_calibration_table(dir: &std::path::Path) -> Result<(), Error> {
    let project = load(dir, "fixed")?;
    let input = project.network(&[])?;
    let d4 = &DBAT_D4;
    let options = NetworkOptions {
        model: LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: true,
        },
        fixed_parameters: vec!["B2".into()],
        control: ControlUse::Fixed,
        pixel_mm: Some(d4.pixel_mm),
        // DBAT adjusts every observation; `snooping_table` shows what snooping changes.
        snooping: false,
        ..NetworkOptions::default()
    };
    let t0 = std::time::Instant::now();
    let native = adjust_network(&input, &options)?;
    let t_native = t0.elapsed().as_secs_f64();
    let (start, _) = from_brown(&native.camera, d4.pixel_mm, 3, true)?;
    let t1 = std::time::Instant::now();
    let cb = correction_bundle(
        &input,
        &native,
        &start,
        &CorrectionBundleOptions {
            free: vec![true; 9],
            control: ControlUse::Fixed,
            max_iterations: 50,
        },
    )?;
    let t_dbat = t1.elapsed().as_secs_f64();
    println!("## Self-calibration, fixed control: DBAT 0.9.2 (manual D.4) vs collinear\n");
    println!(
        "Initialised from the image size and the 4 control points ({} images resected from control). \
         sigma0: DBAT {} | collinear, DBAT's formulation {:.5} | collinear native {:.5}; \
         redundancy {} | {} | {}. Time: native {:.2} s, DBAT formulation {:.2} s.\n",
        native.images_from_control,
        d4.sigma0,
        cb.sigma0,
        native.sigma0,
        d4.redundancy,
        cb.redundancy,
        native.redundancy,
        t_native,
        t_dbat
    );
    println!("| param | DBAT | sigma | collinear (DBAT's model) | sigma | diff / DBAT sigma | collinear native | sigma | diff / DBAT sigma |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let s = d4.pixel_mm;
    let p = &native.camera.params;
    let ps = &native.intrinsics_sigma;
    // Native c, x0, y0 in DBAT's mm; B1 is DBAT's aspect with the opposite sign.
    let native_view = [
        Some((p[0] * s, ps[0] * s)),
        Some((p[1] * s, ps[1] * s)),
        Some((p[2] * s, ps[2] * s)),
        None,
        None,
        None,
        None,
        None,
        Some((-p[8], ps[8])),
    ];
    let names = correction_param_names(3);
    for (i, v) in cb.camera.params().iter().enumerate() {
        let v = v * dbat_sign(i);
        let native_cells = match native_view[i] {
            Some((nv, ns)) => format!(
                "{nv:.6e} | {ns:.2e} | {:+.2}",
                (nv - d4.values[i]) / d4.sigmas[i]
            ),
            None => "(other model) | | ".to_string(),
        };
        println!(
            "| {} | {:.6e} | {:.2e} | {v:.6e} | {:.2e} | {:+.3} | {native_cells} |",
            names[i],
            d4.values[i],
            d4.sigmas[i],
            cb.sigma[i],
            (v - d4.values[i]) / d4.sigmas[i]
        );
    }
    println!(
        "\nNative: collinear's Brown model (distorting direction, c cx cy K1-K3 P1 P2 B1), whose \
         K and P are not DBAT's correction coefficients; its principal distance and point are.\n"
    );
    Ok(())
}

/// The D.4 self-calibration with data snooping (tau test, familywise alpha = 0.001): what it
/// rejects, and sigma0 and the camera in DBAT's formulation on the cleaned observations.
fn snooping_table(dir: &std::path::Path, config: &str) -> Result<(), Error> {
    let project = load(dir, config)?;
    let input = project.network(&[])?;
    let d4 = &DBAT_D4;
    let options = NetworkOptions {
        model: LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: true,
        },
        fixed_parameters: vec!["B2".into()],
        control: if config == "fixed" {
            ControlUse::Fixed
        } else {
            ControlUse::AsSurveyed
        },
        pixel_mm: Some(d4.pixel_mm),
        ..NetworkOptions::default()
    };
    let snooped = adjust_network(&input, &options)?;
    let Some(report) = snooped.snooping.as_ref() else {
        return Ok(());
    };
    let cleaned = snooped.cleaned_input(&input);
    let (start, _) = from_brown(&snooped.camera, d4.pixel_mm, 3, true)?;
    let cb = correction_bundle(
        &cleaned,
        &snooped,
        &start,
        &CorrectionBundleOptions {
            free: vec![true; 9],
            control: options.control,
            max_iterations: 50,
        },
    )?;
    println!("## Self-calibration, {config} control, with data snooping\n");
    println!(
        "{:?} test, alpha = {} familywise over {} observations: critical T = {:.2}, s0 = {:.4} \
         (robust scale), {} rounds; {} observations rejected, {} points left out{}.\n",
        report.test,
        report.alpha,
        report.num_tested,
        report.critical_value,
        report.s0,
        report.rounds,
        snooped.rejected.len(),
        report.dropped_points.len(),
        if report.dropped_points.is_empty() {
            String::new()
        } else {
            format!(" ({:?})", report.dropped_points)
        }
    );
    println!("| | observations | redundancy | sigma0 native | sigma0 DBAT's formulation |");
    println!("|---|---|---|---|---|");
    println!(
        "| DBAT D.4 (fixed control, no snooping) | {} | {} | | {} |",
        2074, d4.redundancy, d4.sigma0
    );
    println!(
        "| collinear, snooped | {} | {} | {:.4} (before: {:.4}) | {:.4} |\n",
        snooped.num_image_points, cb.redundancy, snooped.sigma0, report.sigma0_before, cb.sigma0
    );
    println!("| param | DBAT D.4 | collinear snooped, DBAT's model | sigma | diff / DBAT sigma |");
    println!("|---|---|---|---|---|");
    for (i, (v, name)) in cb
        .camera
        .params()
        .iter()
        .zip(correction_param_names(3))
        .enumerate()
    {
        let v = v * dbat_sign(i);
        println!(
            "| {name} | {:.6e} | {v:.6e} | {:.2e} | {:+.2} |",
            d4.values[i],
            cb.sigma[i],
            (v - d4.values[i]) / d4.sigmas[i]
        );
    }
    println!("\n| round | image | point | observed px | residual px | redundancy u, v | T |");
    println!("|---|---|---|---|---|---|---|");
    for r in &snooped.rejected {
        println!(
            "| {} | {} | {} | {:.2}, {:.2} | {:+.2}, {:+.2} | {:.2}, {:.2} | {:.1} |",
            r.round,
            r.image,
            r.id,
            r.observed_px[0],
            r.observed_px[1],
            r.residual_px[0],
            r.residual_px[1],
            r.redundancy[0],
            r.redundancy[1],
            r.test_value
        );
    }
    for w in snooped.warnings.iter().filter(|w| w.contains("snooping")) {
        println!("\nWarning: {w}");
    }
    println!();
    Ok(())
}

/// The fixed-camera bundle with weighted control, its other 96 points compared with
/// PhotoModeler's adjusted coordinates (`*-3dpts.txt`) as check points, and the distances
/// between them.
fn check_point_table(dir: &std::path::Path) -> Result<(), Error> {
    let project = load(dir, "weighted")?;
    let pm_points =
        collinear_io::read_pm_3d_points(dir.join("pmexports/weighted-no-orient-3dpts.txt"))?;
    let mut surveyed = project.control.clone();
    let mut check_ids = Vec::new();
    for p in &pm_points {
        if !surveyed.iter().any(|c| c.id == p.id) {
            check_ids.push(p.id);
            surveyed.push(p.clone());
        }
    }
    let input = collinear_network::network_from_pm(
        &project.export.marks,
        &surveyed,
        &check_ids,
        &project
            .export
            .photos
            .iter()
            .map(|p| p.path.clone())
            .collect::<Vec<_>>(),
        project.export.camera.image_size,
        "m",
        0.1,
    )?;
    let model = LensModel::Brown {
        radial: 5,
        decentering: true,
        affinity: false,
    };
    let (camera, _) = to_brown(&project.camera, model)?;
    let options = NetworkOptions {
        model,
        initial_camera: Some(camera),
        hold_camera: true,
        snooping: false,
        ..NetworkOptions::default()
    };
    let r = adjust_network(&input, &options)?;
    let Some(check) = r.check.as_ref() else {
        return Ok(());
    };
    let pm_rms: [f64; 3] = [0, 1, 2].map(|k| {
        (pm_points
            .iter()
            .filter_map(|p| p.sigma.map(|s| s[k] * s[k]))
            .sum::<f64>()
            / pm_points.len() as f64)
            .sqrt()
    });
    println!("## Weighted control, PhotoModeler's camera held: points vs PhotoModeler's\n");
    println!("| | X | Y | Z | 3D |");
    println!("|---|---|---|---|---|");
    println!(
        "| RMSE vs PhotoModeler (mm), {} points | {:.4} | {:.4} | {:.4} | {:.4} |",
        check.check_residuals.len(),
        check.rmse_xyz[0] * 1e3,
        check.rmse_xyz[1] * 1e3,
        check.rmse_xyz[2] * 1e3,
        check.rmse_3d * 1e3
    );
    println!(
        "| PhotoModeler's RMS precision (mm) | {:.4} | {:.4} | {:.4} | |",
        pm_rms[0] * 1e3,
        pm_rms[1] * 1e3,
        pm_rms[2] * 1e3
    );
    if let Some(d) = &check.distance_stats {
        println!(
            "\nDistances between all {} pairs vs PhotoModeler's: MAE {:.4} mm, RMSE {:.4} mm, \
             std {:.4} mm, mean relative {:.2e}, max relative {:.2e}.\n",
            d.count,
            d.mae * 1e3,
            d.rmse * 1e3,
            d.std * 1e3,
            d.mean_relative,
            d.max_relative
        );
    }
    Ok(())
}

fn main() -> Result<(), Error> {
    let Some(dir) = prague_cam() else {
        return Ok(());
    };
    fixed_camera_table(&dir)?;
    self_calibration_table(&dir)?;
    snooping_table(&dir, "fixed")?;
    snooping_table(&dir, "weighted")?;
    check_point_table(&dir)?;
    Ok(())
}
