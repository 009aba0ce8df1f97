//! The calibration result file (`collinear-calibration`): everything a calibration found, in a
//! form the report, `compare` and the exports read without re-running anything.
//!
//! Version 2 added the analysis sections (correlations, sigma0 test, models tried, rejected
//! observations, per-point residuals, projection uncertainty, capture diagnostics,
//! cross-validation, check points). They are all optional so version-1 files still read.
//! Pixel coordinates: origin at the centre of the top-left pixel, x right, y down.

use serde::{Deserialize, Serialize};

use crate::{CameraRecord, JsonDocument, PoseRecord};

/// The result of a calibration: the camera, the precision of each parameter, the fit, the pose of
/// every image, and the analysis that says how far to trust it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibrationResult {
    /// Whether the program's own checks find the result usable, and why not (absent in files
    /// written before the verdict existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdict: Option<Verdict>,
    /// Units of object space (the target's).
    pub units: String,
    pub camera: CameraRecord,
    /// Standard deviation of each estimated parameter (a posteriori, scaled by sigma0), by name;
    /// 0 for a parameter held fixed.
    pub sigmas: serde_json::Map<String, serde_json::Value>,
    /// A posteriori standard deviation of unit weight.
    pub sigma0: f64,
    /// Degrees of freedom.
    pub redundancy: usize,
    /// RMS reprojection error sqrt(sum |d|^2 / N), pixels.
    pub rms_px: f64,
    pub images: Vec<CalibratedImage>,
    /// How the calibration was made: "psc", "joint" or "opencv" (empty in version-1 files).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub mode: String,
    /// The target as given by the user (a spec such as `chessboard:9x6:25mm`, or a file name).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub target: String,
    /// Correlation matrix of the estimated intrinsics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correlations: Option<CorrelationMatrix>,
    /// Chi-square test of sigma0 against its a priori value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma0_test: Option<Sigma0Test>,
    /// Lens models tried by model selection, in the order tried (empty when the model was given).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub models_tried: Vec<ModelTrialRecord>,
    /// Why the chosen model was chosen, in words.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub model_choice: String,
    /// Observations removed as gross errors, in rejection order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rejected: Vec<RejectedRecord>,
    /// Standard deviation of a projected pixel over the image (mrcal's projection uncertainty).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub projection_uncertainty: Option<ProjectionUncertainty>,
    /// Network-design diagnostics of the capture, with warnings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<CaptureDiagnostics>,
    /// Calibrations on disjoint halves of the images, compared.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_validation: Option<CrossValidation>,
    /// The intrinsics' covariance from the scatter of leave-one-image-out re-calibrations (a
    /// jackknife): it includes errors shared by the corners of one image (board flex, per-image
    /// detection bias), which the formal covariance, of independent corners, leaves out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_level: Option<ImageLevelCovariance>,
    /// Check points and distances against their surveyed values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check_points: Option<CheckPointReport>,
    /// psc's test for a sagging planar board and, when kept, its estimate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_warp: Option<BoardWarpRecord>,
    /// With `--estimate-target`: the estimated target points (the target's ids and roles),
    /// `sigma` relative to the datum points the estimate holds (0 for their held coordinates;
    /// absent for a point seen in fewer than two images, which keeps its nominal place).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub estimated_points: Vec<crate::TargetPoint>,
    /// Scale bars (3D fields that list them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale_bars: Option<ScaleBarReport>,
    /// Every warning of the run, in plain words with the remedy.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<Warning>,
    /// When the calibration was run (RFC 3339, UTC); `collinear history` orders by it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub date: Option<String>,
    /// When the images were taken: the earliest EXIF DateTimeOriginal among them, as the
    /// camera's clock wrote it (local time, no zone), `YYYY-MM-DDTHH:MM:SS`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capture_date: Option<String>,
}

impl JsonDocument for CalibrationResult {
    const FORMAT: &'static str = "collinear-calibration";
    const VERSION: u32 = 2;
}

/// One image of a calibration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibratedImage {
    pub name: String,
    /// `cam_from_world` (world: the target frame); absent when the image was left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cam_from_world: Option<PoseRecord>,
    pub num_points: usize,
    pub rms_px: f64,
    /// Every observation used, with its residual at the solution (observed - projected).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub residuals: Vec<PointResidual>,
}

/// One observation and its residual, pixels.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PointResidual {
    /// Target point id.
    pub id: u32,
    /// Observed position.
    pub observed_px: [f64; 2],
    /// Observed - projected.
    pub residual_px: [f64; 2],
}

/// A symmetric correlation matrix with its row names (parameter names, model order).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CorrelationMatrix {
    pub names: Vec<String>,
    /// Row-major, `names.len()` squared values.
    pub values: Vec<f64>,
}

impl CorrelationMatrix {
    /// rho(i, j).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.values[i * self.names.len() + j]
    }
}

/// Chi-square test of the a posteriori variance factor: H0 sigma0 = `a_priori`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sigma0Test {
    pub a_priori: f64,
    /// Redundancy * sigma0^2 / a_priori^2.
    pub chi_square: f64,
    pub dof: usize,
    /// Two-sided acceptance interval of sigma0 at the test's level.
    pub lower: f64,
    pub upper: f64,
    /// Significance level, e.g. 0.05.
    pub alpha: f64,
    pub passed: bool,
}

/// One candidate lens model of model selection.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelTrialRecord {
    pub model: String,
    pub num_intrinsics: usize,
    /// Absent when the adjustment failed (`note` says why).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma0: Option<f64>,
    pub rms_px: f64,
    /// Akaike information criterion, `m ln(r^T r / m) + 2 n`; smaller is better. Infinite
    /// for a candidate whose adjustment failed, stored as `null` (JSON has no infinity) and read
    /// back as infinity (also when absent: files written before it was recorded).
    #[serde(with = "infinite_as_null", default = "infinity")]
    pub aic: f64,
    /// Bayesian information criterion, `m ln(r^T r / m) + n ln m`; as `aic`.
    #[serde(with = "infinite_as_null")]
    pub bic: f64,
    pub radial_test_passed: bool,
    pub terms_significant: bool,
    /// Whether every pixel of the image border has a ray (the distortion does not fold over
    /// inside the image); absent in files written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub one_to_one: Option<bool>,
    /// Whether the candidate met every condition of the rule (the chosen one is the acceptable
    /// candidate with the smallest criterion, unless none is); absent as `one_to_one`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceptable: Option<bool>,
    /// RMS over the image of the projection's standard deviation from the candidate's own
    /// covariance, pixels (psc); absent where it was not computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_sigma_px: Option<f64>,
    /// Largest |correlation| between two intrinsics: (name, name, rho).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_correlation: Option<(String, String, f64)>,
    /// Binned radial residual (paper 001's test).
    #[serde(default)]
    pub radial_bins: Vec<RadialBinRecord>,
    pub chosen: bool,
    #[serde(default)]
    pub note: String,
}

/// Mean radial residual in one ring around the principal point.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RadialBinRecord {
    pub r_min_px: f64,
    pub r_max_px: f64,
    pub count: usize,
    /// Mean radial residual (positive outwards), pixels.
    pub mean_px: f64,
    /// Standard error of the mean, pixels.
    pub std_error_px: f64,
}

/// An observation removed as a gross error.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RejectedRecord {
    pub image: String,
    pub id: u32,
    /// Observed position, pixels.
    #[serde(default)]
    pub observed_px: [f64; 2],
    /// Observed - projected at the adjustment that rejected it.
    pub residual_px: [f64; 2],
    /// The test statistic and the critical value it exceeded.
    pub test_value: f64,
    pub critical_value: f64,
}

/// Values on a regular grid over the image: cell (i, j) (column i, row j) is centred at pixel
/// ((i + 0.5) width / cols - 0.5, (j + 0.5) height / rows - 0.5).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageGrid {
    pub cols: usize,
    pub rows: usize,
    /// Row-major, `cols * rows` values; NaN is serialised as null (no value there).
    pub values: Vec<Option<f64>>,
}

/// Projection uncertainty: the standard deviation (pixels, one coordinate, sqrt of half the trace
/// of the 2x2 covariance) of the projection of a point at `distance` in front of the camera,
/// propagated from the intrinsics' covariance (and the poses', as mrcal does, when `method` says so).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProjectionUncertainty {
    /// Object-space distance of the projected points, target units; 0 means at infinity.
    pub distance: f64,
    pub method: String,
    pub grid: ImageGrid,
    /// Summary over the grid, pixels.
    pub rms_px: f64,
    pub max_px: f64,
    /// Monte Carlo check when one was run: empirical rms over the same grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monte_carlo_rms_px: Option<f64>,
    /// RMS over the grid with the ray held fixed in the camera frame (no rotation removed):
    /// the larger, naive figure, for comparison.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_frame_rms_px: Option<f64>,
}

/// Network-design diagnostics of a capture.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CaptureDiagnostics {
    /// Observations per cell of the sensor.
    pub coverage: ImageGrid,
    /// Fraction of the cells with at least one observation.
    pub coverage_fraction: f64,
    /// Per image (observation-set order): angle between the target normal and the optical axis,
    /// degrees, and roll of the target about the optical axis, degrees.
    pub tilt_deg: Vec<f64>,
    pub roll_deg: Vec<f64>,
}

/// The verdict on a result: usable, or unusable with each failed check as a reason (a
/// [`Warning`]: what is wrong and what to do). An unusable result is still written whole, for
/// inspection; the command that made it exits with code 1.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub usable: bool,
    /// The failed checks, most important first (empty when usable).
    pub reasons: Vec<Warning>,
    /// The rules in words, with their limits.
    pub rules: String,
}

/// A warning for the user: what is wrong and what to do about it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Warning {
    /// Stable machine-readable code, e.g. "coverage-corners".
    pub code: String,
    pub message: String,
    pub remedy: String,
}

/// Two calibrations on disjoint halves of the images, compared over the image.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CrossValidation {
    /// How the images were split, in words.
    pub split: String,
    /// Image names of each half.
    pub halves: [Vec<String>; 2],
    /// The two cameras.
    pub cameras: [CameraRecord; 2],
    /// |projection difference| over the image, pixels (after fitting a rotation when
    /// `fit_rotation`).
    pub difference: ImageGrid,
    pub fit_rotation: bool,
    pub rms_px: f64,
    pub max_px: f64,
    /// What the predicted uncertainties of the two halves say the rms difference should be.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_rms_px: Option<f64>,
    /// Effective number of independent error modes of the predicted difference
    /// (Satterthwaite: tr(C)^2 / tr(C^2)), which sets how far the measured rms may stray.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effective_dof: Option<f64>,
    /// Range of `rms_px` expected with probability 1 - alpha when the model and sigmas are
    /// right, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected_range_px: Option<[f64; 2]>,
    /// Whether `rms_px` lies in `expected_range_px`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub consistent: Option<bool>,
}

/// The image-level (jackknife) covariance of the intrinsics: the calibration re-adjusted
/// without each posed image in turn (warm-started, same model and observations), `theta_i`
/// the intrinsics without image i, covariance `(n - 1) / n sum (theta_i - mean)(theta_i -
/// mean)^T` over the `num_images` replicates.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageLevelCovariance {
    /// How it was obtained, in words.
    pub method: String,
    /// Number of posed images (leave-one-out replicates).
    pub num_images: usize,
    /// Jackknife standard deviation of each estimated parameter, by name.
    pub sigmas: serde_json::Map<String, serde_json::Value>,
    /// Jackknife correlation matrix of the estimated parameters (of rank at most
    /// `num_images - 1`).
    pub correlations: CorrelationMatrix,
    /// Jackknife sigma / formal sigma, by parameter name.
    pub ratio_to_formal: serde_json::Map<String, serde_json::Value>,
    /// The largest ratio and its parameter.
    pub max_ratio: f64,
    pub max_ratio_parameter: String,
    /// The largest ratio a correct formal covariance exceeds with probability `limit_alpha`
    /// (the jackknife's own scatter for this many images and parameters); above it the
    /// `covariance-understated` warning is given.
    pub limit: f64,
    pub limit_alpha: f64,
}

/// Check points and distances: the free network transformed onto control, residuals at checks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckPointReport {
    /// Number of control points the similarity was fitted on.
    pub num_control: usize,
    pub points: Vec<CheckPointResidual>,
    /// RMSE over check points in X, Y, Z and in 3D, target units.
    pub rmse_xyz: [f64; 3],
    pub rmse_3d: f64,
    /// The RMSE in X, Y, Z that the adjustment's precision predicts: the root mean square over
    /// the check points of the a posteriori sigma of each adjusted coordinate combined with the
    /// surveyed sigma of that coordinate (absent when a check point lacks either). The 3D value
    /// is the root sum of squares of the three.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_rmse_xyz: Option<[f64; 3]>,
    /// Distances between point pairs vs their surveyed values.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub distances: Vec<DistanceCheck>,
}

/// Estimated - surveyed coordinates of one check point, target units.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckPointResidual {
    pub id: u32,
    pub residual: [f64; 3],
}

/// A distance between two points vs its surveyed value.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DistanceCheck {
    pub from: u32,
    pub to: u32,
    pub surveyed: f64,
    pub estimated: f64,
}

/// psc's board-warp test: mrcal's parabolic sag `dz = x_sag (1 - xr^2) + y_sag (1 - yr^2)`
/// along the target's +z, `xr`, `yr` in [-1, 1] over the points' bounding box (`centre`,
/// `half_span`), target units.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BoardWarpRecord {
    /// The sag estimated for the test (cleaning model, before snooping).
    pub tested: SagEstimate,
    /// Wald statistic of the two sags and its chi-square(2) critical value.
    pub test_value: f64,
    pub critical_value: f64,
    /// RMS displacement of the observations the tested sag makes, in noise sigmas.
    pub effect_sigmas: f64,
    /// The two halves of the images' estimates and their agreement test (when the sag was
    /// significant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halves: Option<WarpHalvesRecord>,
    /// Whether the sag was estimated in the calibration.
    pub kept: bool,
    /// The calibration's own estimate, when kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate: Option<SagEstimate>,
    pub centre: [f64; 2],
    pub half_span: [f64; 2],
}

/// Two sags with their standard deviations and correlation, target units.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SagEstimate {
    pub x_sag: f64,
    pub y_sag: f64,
    pub sigmas: [f64; 2],
    pub correlation: f64,
}

/// The halves test of a significant sag: each half's estimate, the Wald statistic of their
/// difference and its 99% chi-square(2) critical value.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WarpHalvesRecord {
    pub halves: [SagEstimate; 2],
    pub test_value: f64,
    pub critical_value: f64,
}

/// The scale bars of a network: each bar's adjusted length against its calibrated one, and, in
/// a free network, the scale the bars gave it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScaleBarReport {
    /// The scale factor applied to the free network (absent when control fixed the scale and
    /// the bars only check it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<ScaleFactor>,
    pub bars: Vec<ScaleBarCheck>,
    /// `v^T Sigma^-1 v` over the bars' residuals (Sigma: the network's covariance of the bar
    /// lengths plus the bars' own variances) and its degrees of freedom (bars, less one when
    /// they set the scale); absent when dof is 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chi_square: Option<f64>,
    pub dof: usize,
    /// The 95% critical value of `chi_square` and whether it stays below it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critical_value: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passed: Option<bool>,
}

/// The factor that scaled a free network to its scale bars (generalised least squares over the
/// bars), with its standard deviation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScaleFactor {
    pub factor: f64,
    pub sigma: f64,
    /// `sigma / factor`: the relative precision of the network's overall size (its points'
    /// spread about their centroid). A distance near a bar is known better than this, one far
    /// from every bar about this well.
    pub relative_sigma: f64,
}

/// One scale bar: calibrated and adjusted length (target units), and the residual's test.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ScaleBarCheck {
    pub from: u32,
    pub to: u32,
    pub calibrated: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibrated_sigma: Option<f64>,
    pub adjusted: f64,
    /// Standard deviation of `calibrated - adjusted`. Checking a controlled network: the
    /// bar's own sigma and the network's precision of its length combined. In a free network
    /// the bars set the scale and reshape it, and this is the residual's sigma after that
    /// adjustment (0 for exact bars and for a single bar, whose residual is zero by
    /// construction).
    pub residual_sigma: f64,
    /// Baarda's w of the bar's residual (`(calibrated - adjusted) / residual_sigma`, computed so
    /// that it is defined for exact bars too; 0 for a single bar setting the scale). With two
    /// bars setting the scale both have the same |w|: a bad bar needs a third to be found.
    pub normalised_residual: f64,
}

/// The value of a criterion that was not recorded.
fn infinity() -> f64 {
    f64::INFINITY
}

/// An `f64` that may be +infinity, stored as `null` (JSON has no infinity).
mod infinite_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            s.serialize_f64(*value)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A failed candidate's infinite BIC survives a write and a read (as `null` in between).
    #[test]
    fn an_infinite_bic_reads_back() {
        let result = CalibrationResult {
            verdict: None,
            models_tried: vec![
                ModelTrialRecord {
                    bic: f64::INFINITY,
                    ..ModelTrialRecord::default()
                },
                ModelTrialRecord {
                    bic: -12.5,
                    ..ModelTrialRecord::default()
                },
            ],
            ..CalibrationResult::default()
        };
        let text = crate::to_json_string(&result);
        assert!(text.contains("\"bic\": null"), "{text}");
        let back: CalibrationResult =
            crate::from_json_str(&text, std::path::Path::new("r.json")).unwrap();
        assert_eq!(back.models_tried[0].bic, f64::INFINITY);
        assert_eq!(back.models_tried[1].bic, -12.5);
    }
}
