//! The rig calibration result file (`collinear-rig`): cameras rigidly mounted together (a
//! stereo pair, a multi-camera head) calibrated from synchronised views of one target.
//!
//! Frames (a_from_b maps points of b into a): world = the target frame; rig = camera 0's
//! frame. A target point p seen by camera c in frame f is at
//! `cam_from_rig_c * rig_from_world_f * p` in camera c. Pixel coordinates: origin at the centre
//! of the top-left pixel, x right, y down. Translations are in the target's units.

use serde::{Deserialize, Serialize};

use crate::{CameraRecord, JsonDocument, PoseRecord};

/// The result of a rig calibration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigResult {
    /// Units of object space (the target's), also of every translation and baseline.
    pub units: String,
    /// The target as the user gave it (a spec such as `chessboard:9x6:25mm`, or a file name).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub target: String,
    /// How the cameras were started: "psc", "joint" (one given model) or "fixed-intrinsics".
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub mode: String,
    /// Per camera; camera 0 defines the rig frame.
    pub cameras: Vec<RigCameraRecord>,
    /// The adjusted frames (instants), in increasing frame order.
    pub frames: Vec<RigFrameRecord>,
    /// Every image of the input, adjusted or not.
    pub images: Vec<RigImageRecord>,
    /// RMS of all pixel residual lengths sqrt(sum |d|^2 / N).
    pub rms_px: f64,
    /// A posteriori standard deviation of unit weight.
    pub sigma0: f64,
    /// Degrees of freedom m - n of the joint adjustment.
    pub redundancy: usize,
    /// Camera 0 against each other camera k: `cam_k_from_cam_0`.
    pub pairs: Vec<RigPairRecord>,
}

impl JsonDocument for RigResult {
    const FORMAT: &'static str = "collinear-rig";
    const VERSION: u32 = 1;
}

/// One camera of a rig.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigCameraRecord {
    /// The camera's name (the image-name prefix of its images).
    pub name: String,
    pub camera: CameraRecord,
    /// Standard deviation of each intrinsic, by parameter name; 0 for a parameter held fixed.
    pub sigmas: serde_json::Map<String, serde_json::Value>,
    /// `cam_from_rig` (the identity for camera 0).
    pub cam_from_rig: PoseRecord,
    /// Standard deviations of (angle-axis x y z (rad), translation x y z) of `cam_from_rig`.
    pub cam_from_rig_sigmas: [f64; 6],
    /// Their 6 x 6 covariance, row-major (zero for camera 0, which defines the rig frame).
    pub cam_from_rig_covariance: Vec<f64>,
    pub num_images: usize,
    pub num_points: usize,
    /// RMS of this camera's pixel residual lengths, pixels.
    pub rms_px: f64,
    /// Observations removed as gross errors before the joint adjustment.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rejected: Vec<RigRejectedRecord>,
    /// Why its lens model was chosen (empty when the model was given).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub model_choice: String,
}

/// An observation the camera's own photogrammetric self-calibration removed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigRejectedRecord {
    pub image: String,
    pub id: u32,
    /// Observed position, pixels.
    pub observed_px: [f64; 2],
    /// Observed - projected at the adjustment that rejected it, pixels.
    pub residual_px: [f64; 2],
    /// The test statistic that exceeded its critical value.
    pub test_value: f64,
}

/// One instant of the capture.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigFrameRecord {
    /// The frame's key: the part of the image names after the camera name (e.g. "01").
    pub key: String,
    /// `rig_from_world` (world = the target frame).
    pub rig_from_world: PoseRecord,
    /// Names of the frame's images in the adjustment.
    pub images: Vec<String>,
}

/// One image of the input.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigImageRecord {
    pub name: String,
    /// Index into [`RigResult::cameras`].
    pub camera: usize,
    /// Its frame key.
    pub frame: String,
    /// Points adjusted (0 when the image was left out).
    pub num_points: usize,
    pub rms_px: f64,
}

/// The relative pose of two cameras of the rig.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RigPairRecord {
    /// Camera indices (a, b) into [`RigResult::cameras`]; the pose is `cam_b_from_cam_a`.
    pub cameras: [usize; 2],
    /// Rotation of `cam_b_from_cam_a`, row-major 3 x 3 (OpenCV's stereoCalibrate R for a = 0,
    /// b = 1: X_b = R X_a + T).
    pub rotation: [f64; 9],
    /// Translation T, target units.
    pub translation: [f64; 3],
    /// Covariance of (angle-axis (rad), translation) of `cam_b_from_cam_a`, row-major 6 x 6.
    pub covariance: Vec<f64>,
    /// |T| and its standard deviation, target units.
    pub baseline: f64,
    pub baseline_sigma: f64,
    /// Angle of the relative rotation and its standard deviation, degrees.
    pub rotation_deg: f64,
    pub rotation_sigma_deg: f64,
}

impl RigResult {
    /// The pair record of cameras (a, b), if the file has it.
    pub fn pair(&self, a: usize, b: usize) -> Option<&RigPairRecord> {
        self.pairs.iter().find(|p| p.cameras == [a, b])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{from_json_str, to_json_string};
    use std::path::Path;

    /// Every field survives a write and a read, and another format's file is refused by name.
    #[test]
    fn rig_document_round_trips() {
        let doc = RigResult {
            units: "mm".into(),
            target: "chessboard:9x6:25mm".into(),
            mode: "psc".into(),
            cameras: vec![RigCameraRecord {
                name: "left".into(),
                cam_from_rig_sigmas: [1e-4, 2e-4, 3e-4, 0.1, 0.2, 0.3],
                // Dyadic values: serde_json without its float_roundtrip feature may read other
                // decimals 1 ulp off.
                cam_from_rig_covariance: (0..36).map(|i| f64::from(i) / 1024.0).collect(),
                num_images: 3,
                num_points: 150,
                rms_px: 0.1875,
                rejected: vec![RigRejectedRecord {
                    image: "left01.png".into(),
                    id: 7,
                    observed_px: [10.25, 20.5],
                    residual_px: [1.5, -2.0],
                    test_value: 40.0,
                }],
                model_choice: "smallest BIC".into(),
                ..RigCameraRecord::default()
            }],
            frames: vec![RigFrameRecord {
                key: "01".into(),
                rig_from_world: PoseRecord {
                    angle_axis: [0.1, -0.2, 0.3],
                    translation: [1.0, 2.0, 300.0],
                },
                images: vec!["left01.png".into()],
            }],
            images: vec![RigImageRecord {
                name: "left01.png".into(),
                camera: 0,
                frame: "01".into(),
                num_points: 54,
                rms_px: 0.2,
            }],
            rms_px: 0.19,
            sigma0: 0.14,
            redundancy: 2709,
            pairs: vec![RigPairRecord {
                cameras: [0, 1],
                rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                translation: [-3.3, 0.04, -0.007],
                covariance: vec![0.0; 36],
                baseline: 3.3,
                baseline_sigma: 0.0015,
                rotation_deg: 0.48,
                rotation_sigma_deg: 0.047,
            }],
        };
        let text = to_json_string(&doc);
        assert!(text.contains("\"format\": \"collinear-rig\""));
        let back: RigResult = from_json_str(&text, Path::new("rig.json")).unwrap();
        assert_eq!(back, doc);
        assert!(back.pair(0, 1).is_some() && back.pair(1, 0).is_none());
        let other = text.replace("collinear-rig", "collinear-calibration");
        let err = from_json_str::<RigResult>(&other, Path::new("rig.json")).unwrap_err();
        assert!(err.to_string().contains("collinear-rig"), "{err}");
    }
}
