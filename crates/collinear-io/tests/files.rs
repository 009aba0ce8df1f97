//! Reading and writing collinear's files: round trips, and bad files with clear errors.

use std::path::{Path, PathBuf};

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_io::{
    from_json_str, read_json, to_json_string, write_json, CameraInfo, CameraRecord,
    ImageObservations, IoError, ObservationSet, PointObservation, PointRole, TargetField,
    TargetGeometry, TargetPoint,
};

fn observations() -> ObservationSet {
    ObservationSet {
        cameras: vec![CameraInfo {
            name: "cam".into(),
            image_size: ImageSize {
                width: 640,
                height: 480,
            },
        }],
        images: vec![ImageObservations {
            name: "a.png".into(),
            camera: 0,
            points: vec![
                PointObservation {
                    id: 0,
                    u: 10.5,
                    v: 20.25,
                    sigma_px: None,
                },
                PointObservation {
                    id: 1,
                    u: 11.5,
                    v: 21.25,
                    sigma_px: Some(0.3),
                },
            ],
        }],
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("collinear-io-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn observations_round_trip_through_a_file() {
    let dir = temp_dir("obs");
    let path = dir.join("observations.json");
    write_json(&path, &observations()).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    // The tag comes first, so a person (or `head`) sees what the file is.
    assert!(text
        .trim_start()
        .starts_with("{\n  \"format\": \"collinear-observations\",\n  \"version\": 1"));
    let back: ObservationSet = read_json(&path).unwrap();
    assert_eq!(back, observations());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn target_round_trips_with_roles_and_sigmas() {
    let target = TargetField {
        units: "mm".into(),
        geometry: TargetGeometry::Field3d,
        points: vec![
            TargetPoint {
                id: 3,
                xyz: [1.0, 2.0, 3.0],
                sigma: Some([0.1, 0.1, 0.2]),
                role: PointRole::Control,
            },
            TargetPoint {
                id: 4,
                xyz: [4.0, 5.0, 6.0],
                sigma: None,
                role: PointRole::Free,
            },
        ],
        scale_bars: Vec::new(),
    };
    let text = to_json_string(&target);
    assert!(text.contains("\"role\": \"control\"") && text.contains("\"kind\": \"field3d\""));
    let back: TargetField = from_json_str(&text, Path::new("t.json")).unwrap();
    assert_eq!(back, target);
}

#[test]
fn wrong_kind_of_file_is_named() {
    let text = to_json_string(&observations());
    let err = from_json_str::<TargetField>(&text, Path::new("obs.json")).unwrap_err();
    assert!(matches!(err, IoError::WrongFormat { .. }));
    let message = err.to_string();
    assert!(
        message.contains("obs.json") && message.contains("collinear-target"),
        "{message}"
    );
}

#[test]
fn newer_version_asks_for_an_upgrade() {
    let text = to_json_string(&observations()).replace("\"version\": 1", "\"version\": 7");
    let err = from_json_str::<ObservationSet>(&text, Path::new("new.json")).unwrap_err();
    assert!(matches!(
        err,
        IoError::NewerVersion {
            found: 7,
            supported: 1,
            ..
        }
    ));
    assert!(err.to_string().contains("upgrade"));
}

#[test]
fn syntax_errors_give_file_line_and_column() {
    let text =
        "{\n  \"format\": \"collinear-observations\",\n  \"version\": 1,\n  \"cameras\": [,]\n}";
    let err = from_json_str::<ObservationSet>(text, Path::new("bad.json")).unwrap_err();
    let IoError::Parse { line, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(*line, 4);
    assert!(err.to_string().starts_with("bad.json:4:"), "{err}");
    let missing = "{\"format\": \"collinear-observations\", \"version\": 1, \"cameras\": []}";
    let err = from_json_str::<ObservationSet>(missing, Path::new("m.json")).unwrap_err();
    assert!(err.to_string().contains("images"), "{err}");
    let err = read_json::<ObservationSet>(Path::new("/nonexistent/x.json")).unwrap_err();
    assert!(matches!(err, IoError::Read { .. }) && err.to_string().contains("/nonexistent/x.json"));
}

#[test]
fn camera_records_use_names_and_reject_unknown_or_missing_ones() {
    let camera = Camera::new(
        LensModel::from_name("opencv5").unwrap(),
        vec![500.0, 501.0, 320.0, 240.0, -0.1, 0.01, 0.0, 0.0, 0.001],
        ImageSize {
            width: 640,
            height: 480,
        },
    )
    .unwrap();
    let record = CameraRecord::from(&camera);
    let keys: Vec<&String> = record.parameters.keys().collect();
    assert_eq!(keys, ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]);
    assert_eq!(record.to_camera().unwrap(), camera);

    let mut unknown = record.clone();
    unknown.parameters.insert("k7".into(), 0.0.into());
    assert!(unknown.to_camera().unwrap_err().contains("\"k7\""));
    let mut missing = record.clone();
    missing.parameters.remove("fy");
    assert!(missing.to_camera().unwrap_err().contains("\"fy\""));
    let mut bad_model = record.clone();
    bad_model.model = "opencv99".into();
    assert!(bad_model.to_camera().is_err());
    let mut negative = record;
    negative.parameters.insert("fx".into(), (-5.0).into());
    assert!(negative.to_camera().is_err());
}

#[test]
fn validation_names_the_image_and_the_point() {
    let mut obs = observations();
    obs.images[0].points[1].id = 0;
    assert!(obs
        .validate()
        .unwrap_err()
        .contains("\"a.png\": point 0 is measured twice"));
    let mut obs = observations();
    obs.images[0].camera = 3;
    assert!(obs.validate().unwrap_err().contains("camera 3"));
    let mut obs = observations();
    obs.images[0].points[0].sigma_px = Some(0.0);
    assert!(obs.validate().unwrap_err().contains("sigma_px"));
    let mut obs = observations();
    obs.images[0].points[0].u = f64::NAN;
    // NaN is not representable in JSON, but in-memory data can carry it.
    assert!(obs.validate().unwrap_err().contains("not finite"));
    assert!(observations().validate().is_ok());
}
