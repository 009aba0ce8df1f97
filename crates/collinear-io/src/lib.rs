//! File formats and the plain data passed between collinear's stages.
//!
//! Every JSON file collinear writes has a top-level `"format"` naming its kind and an integer
//! `"version"`; readers refuse other kinds and newer versions with an error that says so. Files are
//! written whole or not at all ([`write_atomic`]). Cameras are stored with named parameters, never
//! bare indices (`{"model": "opencv5", "parameters": {"fx": 800.0, ...}}`), and poses as
//! `cam_from_world` angle-axis + translation. See `docs/formats.md` for every field.

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod atomic;
mod calibration;
mod camera_record;
mod checks;
mod csv;
mod csv_text;
mod error;
mod json;
mod limits;
mod observations;
mod photomodeler;
mod pose_record;
mod rig;
mod target;
mod text;
mod truth;
mod vnl;

pub use atomic::write_atomic;
pub use calibration::{
    BoardWarpRecord, CalibratedImage, CalibrationResult, CaptureDiagnostics, CheckPointReport,
    CheckPointResidual, CorrelationMatrix, CrossValidation, DistanceCheck, ImageGrid,
    ImageLevelCovariance, ModelTrialRecord, PointResidual, ProjectionUncertainty, RadialBinRecord,
    RejectedRecord, SagEstimate, ScaleBarCheck, ScaleBarReport, ScaleFactor, Sigma0Test, Verdict,
    Warning, WarpHalvesRecord,
};
pub use camera_record::{camera_as_record, CameraRecord};
pub use checks::check_observations_against_target;
pub use csv::{observation_csv_text, parse_observation_csv, read_observation_csv};
pub use error::{IoError, Result};
pub use json::{
    from_json_str, read_json, read_json_value, to_json_string, write_json, JsonDocument,
};
pub use limits::{MAX_GRID_SIDE, MAX_IMAGE_SIDE, MAX_JSON_DEPTH, MAX_TARGET_POINTS};
pub use observations::{CameraInfo, ImageObservations, ObservationSet, PointObservation};
pub use photomodeler::{
    parse_control_points, parse_pm_2d_points, parse_pm_3d_points, parse_pm_export,
    parse_report_summary, read_control_points, read_pm_2d_points, read_pm_3d_points,
    read_pm_export, read_pm_export_sized, read_report_summary, PmCamera, PmExport, PmMark, PmPhoto,
    PmPoint, ReportSummary, ReportValue, PM_PIXEL_OFFSET,
};
pub use pose_record::PoseRecord;
pub use rig::{
    RigCameraRecord, RigFrameRecord, RigImageRecord, RigPairRecord, RigRejectedRecord, RigResult,
};
pub use target::{
    parse_target_spec, FieldMarker, MarkerShape, PointRole, ScaleBar, TargetField, TargetGeometry,
    TargetPoint,
};
pub use truth::{Outlier, SimulationTruth, TrueImage, TruePoint};
pub use vnl::{
    corners_vnl_text, parse_corners_vnl, read_corners_vnl, vnl_name_problem, write_corners_vnl,
    VnlOptions,
};
