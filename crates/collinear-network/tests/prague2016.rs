//! Real data: DBAT's prague2016/cam calibration project (21 images of a PhotoModeler sheet,
//! 100 points, 4 control points). Skips with a note when ../shared/data is absent.
//!
//! - DBAT's self-calibration (manual appendix D.4) is reproduced by collinear's
//!   initialisation and bundle followed by the bundle in DBAT's own formulation: sigma0,
//!   redundancy and all nine camera parameters with their deviations.
//! - collinear's native (distorting Brown) self-calibration agrees with DBAT's c, x0, y0.
//! - PhotoModeler's and DBAT's fixed-camera bundles: sigma0 within its standard error.
//! - Data snooping (off in the reproductions above, which adjust every observation as DBAT
//!   and PhotoModeler do) finds the control point that disagrees with the images.

mod common;

use collinear_camera::LensModel;
use collinear_network::{
    adjust_network, correction_bundle, from_brown, to_brown, ControlUse, CorrectionBundleOptions,
    NetworkOptions, PmProject,
};
use common::{dbat_sign, prague_cam, DBAT_D4};

fn load(config: &str) -> Option<PmProject> {
    let dir = prague_cam()?;
    Some(
        PmProject::load(
            dir.join(format!("pmexports/{config}-no-orient-pmexport.txt")),
            dir.join(format!("ref/ctrlpts-{config}.txt")),
        )
        .unwrap(),
    )
}

/// Brown K1-K3, P1, P2 and B1 (B2 held): the nine parameters DBAT estimates.
fn dbat_like_options(pixel_mm: f64) -> NetworkOptions {
    NetworkOptions {
        model: LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: true,
        },
        fixed_parameters: vec!["B2".into()],
        control: ControlUse::Fixed,
        pixel_mm: Some(pixel_mm),
        // DBAT adjusts every observation: its D.4 result is reproduced without snooping
        // (`snooping_finds_the_inconsistent_control_point` covers the snooped adjustment).
        snooping: false,
        ..NetworkOptions::default()
    }
}

#[test]
fn dbat_self_calibration_is_reproduced() {
    let Some(project) = load("fixed") else {
        return;
    };
    let input = project.network(&[]).unwrap();
    let d4 = &DBAT_D4;
    let native = adjust_network(&input, &dbat_like_options(d4.pixel_mm)).unwrap();
    assert!(native.warnings.is_empty(), "{:?}", native.warnings);
    assert_eq!(native.images.len(), 21);
    assert_eq!(native.num_image_points, 2074);
    assert_eq!(native.redundancy, d4.redundancy);

    // Native model: c, x0, y0 in DBAT's mm (PhotoModeler pixel coordinates times the pixel
    // height) within 1.5 of DBAT's sigmas; B1 is DBAT's aspect with the opposite sign.
    let s = d4.pixel_mm;
    let p = &native.camera.params;
    let native_mm = [p[0] * s, p[1] * s, p[2] * s];
    for (i, mm) in native_mm.iter().enumerate() {
        let z = (mm - d4.values[i]) / d4.sigmas[i];
        assert!(
            z.abs() < 1.5,
            "native {}: {} vs {} ({z:.2} sigma)",
            d4.names[i],
            native_mm[i],
            d4.values[i]
        );
        let ours = native.intrinsics_sigma[i] * s;
        assert!(
            (ours / d4.sigmas[i] - 1.0).abs() < 0.1,
            "native sigma of {}: {ours}",
            d4.names[i]
        );
    }
    assert!(
        (-p[8] - d4.values[8]).abs() < 1.5 * d4.sigmas[8],
        "B1 {}",
        p[8]
    );

    // DBAT's formulation, started from the native result.
    let (start, _) = from_brown(&native.camera, s, 3, true).unwrap();
    let options = CorrectionBundleOptions {
        free: vec![true; 9],
        control: ControlUse::Fixed,
        max_iterations: 50,
    };
    let cb = correction_bundle(&input, &native, &start, &options).unwrap();
    assert_eq!(cb.redundancy, d4.redundancy);
    // DBAT prints 5 significant digits of sigma0.
    assert!((cb.sigma0 - d4.sigma0).abs() < 1e-4, "sigma0 {}", cb.sigma0);
    for (i, v) in cb.camera.params().iter().enumerate() {
        let v = v * dbat_sign(i);
        let z = (v - d4.values[i]) / d4.sigmas[i];
        // Printed to 6 digits: agreement to a small fraction of a sigma.
        assert!(
            z.abs() < 0.05,
            "{}: {v} vs {} ({z:.3} sigma)",
            d4.names[i],
            d4.values[i]
        );
        // Deviations are printed to 3 digits.
        let ratio = cb.sigma[i] / d4.sigmas[i];
        assert!(
            (ratio - 1.0).abs() < 0.01,
            "sigma of {}: {} vs {}",
            d4.names[i],
            cb.sigma[i],
            d4.sigmas[i]
        );
    }
}

/// PhotoModeler's (and DBAT 0.5's) bundles with the camera held at PhotoModeler's
/// calibration: collinear's image-space bundle with that camera reproduces their sigma0
/// within its standard error sigma0 / sqrt(2 r).
#[test]
fn photomodeler_fixed_camera_sigma0_is_reproduced() {
    let Some(dir) = prague_cam() else {
        return;
    };
    for config in ["weighted", "fixed"] {
        let project = load(config).unwrap();
        let input = project.network(&[]).unwrap();
        let pm = collinear_io::read_report_summary(
            dir.join(format!("pmexports/{config}-no-orient-pmreport.txt")),
        )
        .unwrap();
        let dbat = collinear_io::read_report_summary(
            dir.join(format!("dbatexports/{config}-dbatreport.txt")),
        )
        .unwrap();
        let model = LensModel::Brown {
            radial: 5,
            decentering: true,
            affinity: false,
        };
        let (camera, conversion) = to_brown(&project.camera, model).unwrap();
        assert!(conversion.rms_px < 0.02, "{conversion:?}");
        let options = NetworkOptions {
            model,
            initial_camera: Some(camera),
            hold_camera: true,
            // PhotoModeler and DBAT adjust every observation.
            snooping: false,
            ..NetworkOptions::default()
        };
        let r = adjust_network(&input, &options).unwrap();
        let se = r.sigma0 / (2.0 * r.redundancy as f64).sqrt();
        for (who, reported) in [("PhotoModeler", pm.sigma0), ("DBAT", dbat.sigma0)] {
            let reported = reported.unwrap();
            assert!(
                (r.sigma0 - reported).abs() < se,
                "{config}: sigma0 {} vs {who} {reported} (standard error {se})",
                r.sigma0
            );
        }
        // Every adjusted point near PhotoModeler's adjusted coordinates in units of
        // PhotoModeler's precision (same camera, same control: the same adjustment up to the
        // 0.01 px lens-model conversion). With fixed control the precisions lack the datum
        // part and are 25 times smaller (40 um), so that conversion shows: there the bound is
        // "within PhotoModeler's sigmas" (RMS below 1).
        let (max_z, max_rms) = if config == "weighted" {
            (0.25, 0.05)
        } else {
            (2.5, 1.0)
        };
        let pm_points = collinear_io::read_pm_3d_points(
            dir.join(format!("pmexports/{config}-no-orient-3dpts.txt")),
        )
        .unwrap();
        let mut sum_z2 = 0.0;
        let mut worst: f64 = 0.0;
        let mut compared = 0;
        for p in &r.points {
            let t = pm_points.iter().find(|t| t.id == p.id).unwrap();
            let d = p.xyz - nalgebra::Vector3::from(t.xyz);
            if let Some(s) = t.sigma {
                for k in 0..3 {
                    sum_z2 += (d[k] / s[k]).powi(2);
                    worst = worst.max((d[k] / s[k]).abs());
                    assert!(
                        d[k].abs() < max_z * s[k],
                        "{config}: point {} {k}: {} vs {s:?}",
                        p.id,
                        d[k]
                    );
                }
                compared += 1;
            }
        }
        assert_eq!(compared, if config == "weighted" { 100 } else { 96 });
        let rms = (sum_z2 / (3 * compared) as f64).sqrt();
        eprintln!(
            "{config}: point differences RMS {rms:.3}, max {worst:.3} of PhotoModeler's sigmas"
        );
        assert!(
            rms < max_rms,
            "{config}: RMS point difference {rms} of PhotoModeler's sigmas"
        );
        // The weighted control moves by about its sigma (1 mm), no more; and DBAT's
        // corrected-mm residual, approximated in the image-space engine by per-observation
        // weights, gives the sigma0 of the exact formulation within 1%.
        if config == "weighted" {
            let weighted = NetworkOptions {
                correction_weights: Some(project.camera.clone()),
                ..options.clone()
            };
            let rw = adjust_network(&input, &weighted).unwrap();
            let exact = correction_bundle(
                &input,
                &r,
                &project.camera,
                &CorrectionBundleOptions {
                    free: vec![false; 9],
                    control: ControlUse::AsSurveyed,
                    max_iterations: 30,
                },
            )
            .unwrap();
            assert!(
                (rw.sigma0 / exact.sigma0 - 1.0).abs() < 0.01,
                "weighted {} vs exact {}",
                rw.sigma0,
                exact.sigma0
            );
            assert!(
                exact.sigma0 > r.sigma0 * 1.02,
                "the corrected-mm residual is larger"
            );
            for p in r
                .points
                .iter()
                .filter(|p| p.role == collinear_io::PointRole::Control)
            {
                let t = input.target.point(p.id).unwrap();
                let d = (p.xyz - nalgebra::Vector3::from(t.xyz)).norm();
                assert!(d < 3e-3, "control {} moved {d} m", p.id);
            }
        }
    }
}

/// Data snooping (tau test, familywise alpha = 0.001) on the D.4 self-calibration. With the
/// 4 control points held fixed, control point 1004 disagrees with the images: every one of
/// its 21 observations fails (|v| ~ 0.7 px against s0 ~ 1.26 of DBAT's sigma) and a warning
/// names it; the other rejections are single marks, and sigma0 falls from 1.55 to 1.34.
/// With the control weighted by its survey sigmas the point can move and only a handful of
/// single marks (points 8, 75, 90) fail.
#[test]
fn snooping_finds_the_inconsistent_control_point() {
    let d4 = &DBAT_D4;
    let Some(fixed) = load("fixed") else {
        return;
    };
    let input = fixed.network(&[]).unwrap();
    let options = NetworkOptions {
        snooping: true,
        ..dbat_like_options(d4.pixel_mm)
    };
    let r = adjust_network(&input, &options).unwrap();
    let report = r.snooping.as_ref().unwrap();
    let of_1004 = r.rejected.iter().filter(|x| x.id == 1004).count();
    eprintln!(
        "fixed control: {} rejected ({of_1004} of point 1004) in {} rounds, sigma0 {:.4} -> {:.4}",
        r.rejected.len(),
        report.rounds,
        report.sigma0_before,
        r.sigma0
    );
    assert_eq!(of_1004, 21);
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("point 1004") && w.contains("surveyed coordinates")),
        "{:?}",
        r.warnings
    );
    // Beyond point 1004, at most 1% of the 2074 observations.
    assert!(r.rejected.len() - of_1004 <= 21, "{}", r.rejected.len());
    assert!(r.rejected.iter().all(|x| x.test_value > x.critical_value));
    assert!(r.sigma0 < 0.9 * report.sigma0_before);
    assert_eq!(r.num_image_points, 2074 - r.rejected.len());

    let Some(weighted) = load("weighted") else {
        return;
    };
    let input = weighted.network(&[]).unwrap();
    let options = NetworkOptions {
        control: ControlUse::AsSurveyed,
        ..options
    };
    let w = adjust_network(&input, &options).unwrap();
    let report = w.snooping.as_ref().unwrap();
    eprintln!(
        "weighted control: {} rejected {:?}, sigma0 {:.4} -> {:.4}",
        w.rejected.len(),
        w.rejected.iter().map(|x| x.id).collect::<Vec<_>>(),
        report.sigma0_before,
        w.sigma0
    );
    assert!(w.rejected.len() <= 10);
    assert!(w.rejected.iter().all(|x| x.id < 1000), "{:?}", w.rejected);
    assert!(!w.warnings.iter().any(|m| m.contains("snooping")));
}
