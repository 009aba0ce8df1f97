//! The photogrammetric summary: the interior orientation in millimetres (c, x0, y0, K1.., P1,
//! P2, B1, B2, y axis up, origin at the image centre; see
//! [`collinear_camera::photogrammetric`]) with a posteriori standard deviations.

use collinear_camera::convert::{opencv_to_brown, pinhole_to_opencv, square_to_pinhole};
use collinear_camera::photogrammetric::to_photogrammetric;
use collinear_camera::{Camera, LensModel, OpenCvTerms};
use collinear_io::CalibrationResult;

use crate::numbers::float_text;
use crate::{result_camera, ExportError, Result};

/// OpenCV's 4-coefficient model, the one a pinhole camera converts to with zeros.
const NO_DISTORTION: OpenCvTerms = OpenCvTerms {
    k3: false,
    rational: false,
    thin_prism: false,
    tilt: false,
};

/// The same camera as a Brown model (exact conversions only).
fn as_brown(camera: &Camera) -> Result<Camera> {
    let refuse = |reason: String| ExportError::NotRepresentable {
        format: "the photogrammetric summary",
        model: camera.model.name(),
        reason,
    };
    let converted = match camera.model {
        LensModel::Brown { .. } => return Ok(camera.clone()),
        LensModel::OpenCv(_) => opencv_to_brown(camera),
        LensModel::Pinhole { .. } => {
            pinhole_to_opencv(camera, NO_DISTORTION).and_then(|c| opencv_to_brown(&c))
        }
        LensModel::PinholeSquare => square_to_pinhole(camera)
            .and_then(|c| pinhole_to_opencv(&c, NO_DISTORTION))
            .and_then(|c| opencv_to_brown(&c)),
        LensModel::KannalaBrandt { .. }
        | LensModel::DoubleSphere
        | LensModel::Eucm
        | LensModel::Mei => {
            return Err(refuse(
                "a fisheye (Kannala-Brandt, Double Sphere, EUCM or Mei) camera has no Brown form; the summary describes perspective cameras".into(),
            ))
        }
        LensModel::SplinedStereographic { .. } => {
            return Err(refuse(
                "a splined (mrcal) camera has no Brown form; the summary describes parametric perspective cameras".into(),
            ))
        }
    };
    converted.map_err(|e| refuse(e.to_string()))
}

/// Names, units (for a pitch unit `u`) and values of the millimetre view, in print order.
fn mm_view(camera: &Camera, pitch: f64, unit: &str) -> Result<Vec<(String, String, f64)>> {
    let pp = to_photogrammetric(&as_brown(camera)?, pitch)?;
    let (decentering, affinity) = match pp.model {
        LensModel::Brown {
            decentering,
            affinity,
            ..
        } => (decentering, affinity),
        _ => (false, false),
    };
    let mut rows = vec![
        ("c".to_string(), unit.to_string(), pp.c_mm),
        ("x0".to_string(), unit.to_string(), pp.x0_mm),
        ("y0".to_string(), unit.to_string(), pp.y0_mm),
    ];
    for (i, k) in pp.k_mm.iter().enumerate() {
        rows.push((
            format!("K{}", i + 1),
            format!("{unit}^-{}", 2 * (i + 1)),
            *k,
        ));
    }
    if decentering {
        rows.push(("P1".into(), format!("{unit}^-1"), pp.p_mm[0]));
        rows.push(("P2".into(), format!("{unit}^-1"), pp.p_mm[1]));
    }
    if affinity {
        rows.push(("B1".into(), "-".into(), pp.b[0]));
        rows.push(("B2".into(), "-".into(), pp.b[1]));
    }
    Ok(rows)
}

/// Covariance of the camera's parameters from the result's sigmas and, when present, its
/// correlation matrix (names matched); a parameter without a sigma counts as fixed.
fn covariance(result: &CalibrationResult, names: &[&str]) -> (Vec<Vec<f64>>, bool) {
    let sigma: Vec<f64> = names
        .iter()
        .map(|n| {
            result
                .sigmas
                .get(*n)
                .and_then(serde_json::Value::as_f64)
                .filter(|s| s.is_finite())
                .unwrap_or(0.0)
        })
        .collect();
    let index = |name: &str| {
        result
            .correlations
            .as_ref()
            .and_then(|c| c.names.iter().position(|n| n == name))
    };
    let correlated = result
        .correlations
        .as_ref()
        .is_some_and(|c| c.values.len() == c.names.len() * c.names.len());
    let rho = |i: usize, j: usize| -> f64 {
        if i == j {
            return 1.0;
        }
        match (correlated, index(names[i]), index(names[j])) {
            (true, Some(a), Some(b)) => result.correlations.as_ref().map_or(0.0, |c| c.get(a, b)),
            _ => 0.0,
        }
    };
    let n = names.len();
    let cov = (0..n)
        .map(|i| (0..n).map(|j| sigma[i] * sigma[j] * rho(i, j)).collect())
        .collect();
    (cov, correlated)
}

/// The summary text. `pixel_pitch_mm`: the sensor's pixel pitch; without it lengths are in
/// pixels (pitch 1) and the text says so. Sigmas are propagated to first order through the
/// conversion (numerical derivatives of this exact, smooth map) with the full correlation matrix
/// when the result has one. Errors: a fisheye camera, or an OpenCV camera with rational,
/// thin-prism or tilt terms (no Brown equivalent).
pub fn photogrammetric_summary(
    result: &CalibrationResult,
    pixel_pitch_mm: Option<f64>,
) -> Result<String> {
    let camera = result_camera(result)?;
    let (pitch, unit) = match pixel_pitch_mm {
        Some(p) => (p, "mm"),
        None => (1.0, "px"),
    };
    let rows = mm_view(&camera, pitch, unit)?;
    let names = camera.model.param_names();
    let (cov, correlated) = covariance(result, &names);
    // d(mm view)/d(params) by central differences.
    let mut jacobian = vec![vec![0.0; names.len()]; rows.len()];
    for j in 0..names.len() {
        let h = 1e-6 * camera.params[j].abs().max(1e-3);
        let shifted = |delta: f64| -> Result<Vec<f64>> {
            let mut c = camera.clone();
            c.params[j] += delta;
            Ok(mm_view(&c, pitch, unit)?.into_iter().map(|r| r.2).collect())
        };
        let (plus, minus) = (shifted(h)?, shifted(-h)?);
        for (i, row) in jacobian.iter_mut().enumerate() {
            row[j] = (plus[i] - minus[i]) / (2.0 * h);
        }
    }
    let sigma_of = |row: &[f64]| -> f64 {
        let mut v = 0.0;
        for (a, ra) in row.iter().enumerate() {
            for (b, rb) in row.iter().enumerate() {
                v += ra * cov[a][b] * rb;
            }
        }
        v.max(0.0).sqrt()
    };
    let centre = camera.image_size.center();
    let brown = as_brown(&camera)?.model.name();
    let mut out = String::from("collinear photogrammetric summary\n");
    out.push_str(&format!(
        "camera: {}, image {} x {} px, {}\n",
        if brown == camera.model.name() {
            brown
        } else {
            format!("{} (as {brown})", camera.model.name())
        },
        camera.image_size.width,
        camera.image_size.height,
        match pixel_pitch_mm {
            Some(p) => format!("pixel pitch {} mm", float_text(p)),
            None =>
                "pixel pitch not given: lengths in pixels (pass the pitch for millimetres)".into(),
        }
    ));
    out.push_str(&format!(
        "image frame: x right, y UP, origin at the image centre ({}, {}) px; distortion in the distorting direction\n",
        centre.x, centre.y
    ));
    out.push_str(&format!(
        "sigma0 {:.4}, redundancy {}, RMS reprojection error {:.4} px\n",
        result.sigma0, result.redundancy, result.rms_px
    ));
    out.push_str(if correlated {
        "sigmas: a posteriori, propagated with the full correlation matrix of the intrinsics\n"
    } else {
        "sigmas: a posteriori, propagated without correlations (the result has no correlation matrix)\n"
    });
    out.push_str(&format!(
        "\n{:<6} {:<8} {:>24} {:>14}\n",
        "param", "unit", "value", "sigma"
    ));
    for ((name, unit, value), row) in rows.iter().zip(&jacobian) {
        out.push_str(&format!(
            "{name:<6} {unit:<8} {value:>24.12e} {:>14.4e}\n",
            sigma_of(row)
        ));
    }
    out.push_str(if rows.iter().any(|r| r.0 == "P1") {
        ""
    } else {
        "(no decentering P1 P2 in this model)\n"
    });
    out.push_str(if rows.iter().any(|r| r.0 == "B1") {
        ""
    } else {
        "(no affinity B1 B2 in this model)\n"
    });
    Ok(out)
}
