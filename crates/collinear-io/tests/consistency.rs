//! Checks across files (observations against their target) and the checked vnl writer.

use std::path::Path;

use collinear_camera::ImageSize;
use collinear_io::{
    check_observations_against_target, parse_corners_vnl, parse_target_spec, vnl_name_problem,
    write_corners_vnl, CameraInfo, ImageObservations, IoError, ObservationSet, PointObservation,
    PointRole, TargetField, TargetGeometry, TargetPoint, VnlOptions,
};

fn observations(images: &[(&str, &[u32])]) -> ObservationSet {
    ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: ImageSize {
                width: 640,
                height: 480,
            },
        }],
        images: images
            .iter()
            .map(|(name, ids)| ImageObservations {
                name: name.to_string(),
                camera: 0,
                points: ids
                    .iter()
                    .map(|&id| PointObservation {
                        id,
                        u: 10.0 + f64::from(id),
                        v: 20.0,
                        sigma_px: None,
                    })
                    .collect(),
            })
            .collect(),
    }
}

fn field(ids: &[u32]) -> TargetField {
    TargetField {
        units: "mm".into(),
        geometry: TargetGeometry::Field3d,
        points: ids
            .iter()
            .map(|&id| TargetPoint {
                id,
                xyz: [f64::from(id), 0.0, 0.0],
                sigma: None,
                role: PointRole::Free,
            })
            .collect(),
        scale_bars: Vec::new(),
    }
}

#[test]
fn unknown_point_ids_name_both_files_the_images_and_the_ids() {
    let (obs_path, target_path) = (Path::new("obs.json"), Path::new("target.json"));
    let target = field(&[0, 1, 2, 3]);
    let good = observations(&[("a.png", &[0, 1]), ("b.png", &[2, 3])]);
    check_observations_against_target(&good, obs_path, &target, target_path).unwrap();

    let bad = observations(&[
        ("a.png", &[0, 1]),
        ("b.png", &[2, 60, 61]),
        ("c.png", &[70, 71, 72, 73, 74]),
    ]);
    let err = check_observations_against_target(&bad, obs_path, &target, target_path).unwrap_err();
    let IoError::UnknownPointIds {
        count, examples, ..
    } = &err
    else {
        panic!("{err}")
    };
    assert_eq!(*count, 7);
    assert_eq!(examples.len(), 5);
    assert_eq!(examples[0], ("b.png".to_string(), 60));
    let message = err.to_string();
    for needle in [
        "obs.json",
        "target.json",
        "7 observation(s)",
        "ids 0 to 3",
        "point 60 in image \"b.png\"",
        "point 72 in image \"c.png\"",
        "matches the board",
    ] {
        assert!(message.contains(needle), "{needle}: {message}");
    }
    assert!(!message.contains("point 73"), "{message}");
    // Ids that are not a run are counted and bounded.
    let sparse = field(&[1001, 1002, 1500]);
    let err = check_observations_against_target(&good, obs_path, &sparse, target_path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("3 ids from 1001 to 1500"), "{err}");
}

#[test]
fn a_board_listed_without_points_knows_its_ids_from_the_geometry() {
    let (geometry, units) = parse_target_spec("chessboard:3x2:25mm").unwrap();
    let target = TargetField {
        units,
        geometry,
        points: Vec::new(),
        scale_bars: Vec::new(),
    };
    let p = Path::new("x");
    let ok = observations(&[("a.png", &[0, 5])]);
    check_observations_against_target(&ok, p, &target, Path::new("chessboard:3x2:25mm")).unwrap();
    let bad = observations(&[("a.png", &[0, 6])]);
    let err = check_observations_against_target(&bad, p, &target, Path::new("chessboard:3x2:25mm"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("chessboard:3x2:25mm") && err.contains("ids 0 to 5"),
        "{err}"
    );
}

#[test]
fn the_vnl_writer_refuses_names_vnl_cannot_hold() {
    let dir = std::env::temp_dir().join(format!("collinear-io-vnl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("corners.vnl");
    for name in [
        "two words.png",
        "tab\t.png",
        "line\n.png",
        "#1.png",
        "-",
        "",
    ] {
        assert!(vnl_name_problem(name).is_some(), "{name:?}");
        let err = write_corners_vnl(&path, &observations(&[(name, &[0])]), 2, 1)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("corners.vnl") && err.contains("--format json"),
            "{name:?}: {err}"
        );
        assert!(!path.exists(), "nothing is written for {name:?}");
    }
    let names = ["a,b.png", "q\"q.png", "back\\slash", "denoisées/漢字.png"];
    let set = observations(&names.map(|n| (n, &[0u32, 1][..])));
    write_corners_vnl(&path, &set, 2, 1).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let options = VnlOptions {
        cols: 2,
        rows: 1,
        base_sigma_px: 0.5,
        image_size: set.cameras[0].image_size,
    };
    let back = parse_corners_vnl(&text, &path, &options).unwrap();
    let back_names: Vec<&str> = back.images.iter().map(|i| i.name.as_str()).collect();
    assert_eq!(back_names, names);
    std::fs::remove_dir_all(&dir).unwrap();
}
