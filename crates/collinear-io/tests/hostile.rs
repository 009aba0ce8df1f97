//! Careless and hostile input (issue 16): byte-order marks, CSV quoting, huge target specs,
//! deep JSON, inconsistent and non-finite values, truncated PhotoModeler files, and names
//! that every writer must carry through to its reader exactly.

use std::path::{Path, PathBuf};

use collinear_camera::ImageSize;
use collinear_io::{
    corners_vnl_text, from_json_str, observation_csv_text, parse_control_points, parse_corners_vnl,
    parse_observation_csv, parse_pm_2d_points, parse_pm_3d_points, parse_pm_export,
    parse_report_summary, parse_target_spec, read_json, read_json_value, read_observation_csv,
    read_pm_export, to_json_string, write_json, CalibratedImage, CalibrationResult, CameraInfo,
    ImageObservations, IoError, ObservationSet, Outlier, PointObservation, PointRole,
    RigImageRecord, RigResult, SimulationTruth, TargetField, TargetGeometry, TargetPoint,
    TrueImage, VnlOptions,
};

const BOM: &str = "\u{feff}";

/// A scratch file of this test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str, bytes: &[u8]) -> Scratch {
        let dir = std::env::temp_dir().join(format!(
            "collinear-io-hostile-{}-{name}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        Scratch(path)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if let Some(dir) = self.0.parent() {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

fn size(width: u32, height: u32) -> ImageSize {
    ImageSize { width, height }
}

fn point(id: u32, u: f64, v: f64) -> PointObservation {
    PointObservation {
        id,
        u,
        v,
        sigma_px: None,
    }
}

fn observations(names: &[&str]) -> ObservationSet {
    ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: size(640, 480),
        }],
        images: names
            .iter()
            .enumerate()
            .map(|(k, name)| ImageObservations {
                name: name.to_string(),
                camera: 0,
                points: vec![
                    point(0, 10.0 + k as f64, 20.0),
                    PointObservation {
                        sigma_px: Some(0.25),
                        ..point(1, 1.0 / 3.0, 479.0)
                    },
                ],
            })
            .collect(),
    }
}

/// Names that break naive writers: separators, quotes, escapes, control characters, white
/// space at the ends, comment markers and non-ASCII text.
const HOSTILE: &[&str] = &[
    "left01.jpg",
    "a,b.png",
    "say \"hi\".png",
    "\"quoted\"",
    "line\nbreak.png",
    "crlf\r\n.png",
    "back\\slash\\",
    "tab\there",
    "\ttab first",
    " spaced ",
    "#not a comment",
    "bell\u{7}nul\u{0}esc\u{1b}del\u{7f}",
    "denoisées/漢字/📷.png",
    "\u{feff}bom inside",
    ",",
    "\"",
];

fn tagged_observations() -> String {
    to_json_string(&observations(&["a.png"]))
}

fn chessboard_target() -> TargetField {
    TargetField {
        units: "mm".into(),
        geometry: TargetGeometry::Chessboard {
            cols: 3,
            rows: 2,
            square: 25.0,
        },
        points: (0..6)
            .map(|id| TargetPoint {
                id,
                xyz: [f64::from(id % 3) * 25.0, f64::from(id / 3) * 25.0, 0.0],
                sigma: None,
                role: PointRole::Free,
            })
            .collect(),
        scale_bars: Vec::new(),
    }
}

// ---- byte-order marks ----------------------------------------------------------------------

#[test]
fn json_with_a_byte_order_mark_reads() {
    let text = format!("{BOM}{}", tagged_observations());
    let set: ObservationSet = from_json_str(&text, Path::new("bom.json")).unwrap();
    assert_eq!(set, observations(&["a.png"]));
    let file = Scratch::new("bom.json", text.as_bytes());
    assert_eq!(read_json::<ObservationSet>(&file.0).unwrap(), set);
    let value: serde_json::Value = read_json_value(&file.0).unwrap();
    assert_eq!(value["format"], "collinear-observations");
}

#[test]
fn csv_and_vnl_with_a_byte_order_mark_read() {
    let csv = format!("{BOM}image,u,v\na.png,1,2\n");
    let set = parse_observation_csv(&csv, Path::new("o.csv"), None).unwrap();
    assert_eq!(set.images[0].points[0].u, 1.0);
    let file = Scratch::new("o.csv", csv.as_bytes());
    assert_eq!(read_observation_csv(&file.0, None).unwrap(), set);
    let vnl = format!("{BOM}a.png 1 2 0\na.png 3 4 0\n");
    let options = VnlOptions {
        cols: 2,
        rows: 1,
        base_sigma_px: 0.5,
        image_size: size(640, 480),
    };
    let set = parse_corners_vnl(&vnl, Path::new("c.vnl"), &options).unwrap();
    assert_eq!(set.images[0].name, "a.png");
}

const EXPORT: &str = "Proj\n0.0005 20 100 80\n1 2 3 4 5 6 7 8 9\n\
                      7 3 2 7.2 5.4 0.005 0 0 0 0\n0 0 0 0 0 0 0 0 0 0\n0 a/b.jpg\n\
                      0 1 2 3 4 5 6\n0 .1 .1 .1 .1 .1 .1\n0 7 3 2 7.2 5.4 0.005 0 0 0 0\n\
                      0 0 0 0 0 0 0 0 0 0 0\n5 0.1 0.2 0.3 0.001 0.001 0.001\n\
                      0 5 10.5 20.5 0.1 0.1\n";

#[test]
fn photomodeler_files_with_a_byte_order_mark_read() {
    let p = Path::new("pm.txt");
    let two_d = format!("{BOM}Object Point ID,Photo #,X (pixels),Y (pixels)\n2,1,10.5,20.25\n");
    assert_eq!(parse_pm_2d_points(&two_d, p).unwrap().len(), 1);
    let three_d = format!(
        "{BOM}Id,Name,X,Y,Z,X Precision,Y Precision,Z Precision\n1,\" \",0,1,0,fixed,fixed,fixed\n"
    );
    assert_eq!(parse_pm_3d_points(&three_d, p).unwrap().len(), 1);
    let control = format!("{BOM}1001, CP1, 0.00, 1.00, 0.00\n");
    assert_eq!(parse_control_points(&control, p).unwrap()[0].id, 1001);
    assert_eq!(
        parse_pm_export(&format!("{BOM}{EXPORT}"), p, None)
            .unwrap()
            .project_name,
        "Proj"
    );
    let report = format!("{BOM}Sigma0: 1.5\n");
    assert_eq!(parse_report_summary(&report, p).unwrap().sigma0, Some(1.5));
    // A BOM in a file that is not UTF-8 (read as Latin-1) is skipped as well.
    let mut bytes = b"\xEF\xBB\xBF".to_vec();
    bytes.extend(
        EXPORT
            .replace("a/b.jpg", "caf\u{e9}.jpg")
            .chars()
            .map(|c| c as u8),
    );
    let file = Scratch::new("latin1-pmexport.txt", &bytes);
    let export = read_pm_export(&file.0).unwrap();
    assert_eq!(
        (export.project_name.as_str(), export.photos[0].path.as_str()),
        ("Proj", "caf\u{e9}.jpg")
    );
}

// ---- CSV quoting -----------------------------------------------------------------------------

#[test]
fn csv_quotes_are_not_part_of_names() {
    let text =
        "\"image\",\"u\",\"v\"\n\"left01.jpg\",1,2\n \"a, b.png\" ,3,4\n\"say \"\"hi\"\"\",5,6\n";
    let set = parse_observation_csv(text, Path::new("q.csv"), None).unwrap();
    let names: Vec<&str> = set.images.iter().map(|i| i.name.as_str()).collect();
    assert_eq!(names, ["left01.jpg", "a, b.png", "say \"hi\""]);
    assert_eq!(set.images[1].points[0].u, 3.0);
}

#[test]
fn csv_line_breaks_inside_quotes_are_part_of_the_name_and_lines_still_count() {
    let text = "image,u,v\n\"two\nlines.png\",1,2\nb.png,x,4\n";
    let err = parse_observation_csv(text, Path::new("n.csv"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("n.csv") && err.contains("line 4"), "{err}");
    let ok = text.replace(",x,", ",3,");
    let set = parse_observation_csv(&ok, Path::new("n.csv"), None).unwrap();
    assert_eq!(set.images[0].name, "two\nlines.png");
}

#[test]
fn csv_broken_quotes_name_the_file_and_line() {
    for (text, needle) in [
        ("image,u,v\na.png,1,2\n\"b.png,3,4\n", "line 3"),
        ("image,u,v\n\"b\"x.png,3,4\n", "line 2"),
    ] {
        let err = parse_observation_csv(text, Path::new("b.csv"), None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("b.csv") && err.contains(needle) && err.contains("quote"),
            "{text:?}: {err}"
        );
    }
}

// ---- round trips of hostile names ------------------------------------------------------------

#[test]
fn every_name_round_trips_through_the_csv_writer() {
    let set = observations(HOSTILE);
    let text = observation_csv_text(&set);
    let back = parse_observation_csv(&text, Path::new("w.csv"), Some(size(640, 480))).unwrap();
    assert_eq!(back, set, "{text}");
}

#[test]
fn every_name_round_trips_through_the_json_writers() {
    let set = observations(HOSTILE);
    let back: ObservationSet = from_json_str(&to_json_string(&set), Path::new("o.json")).unwrap();
    assert_eq!(back, set);
    // Through a file too.
    let file = Scratch::new("names.json", b"");
    write_json(&file.0, &set).unwrap();
    assert_eq!(read_json::<ObservationSet>(&file.0).unwrap(), set);

    let result = CalibrationResult {
        target: HOSTILE.join("|"),
        images: HOSTILE
            .iter()
            .map(|n| CalibratedImage {
                name: n.to_string(),
                ..CalibratedImage::default()
            })
            .collect(),
        ..CalibrationResult::default()
    };
    let back: CalibrationResult =
        from_json_str(&to_json_string(&result), Path::new("r.json")).unwrap();
    assert_eq!(back, result);

    let rig = RigResult {
        target: HOSTILE.join("\n"),
        images: HOSTILE
            .iter()
            .map(|n| RigImageRecord {
                name: n.to_string(),
                frame: n.to_string(),
                ..RigImageRecord::default()
            })
            .collect(),
        ..RigResult::default()
    };
    let back: RigResult = from_json_str(&to_json_string(&rig), Path::new("rig.json")).unwrap();
    assert_eq!(back, rig);

    let truth = SimulationTruth {
        units: "mm".into(),
        cameras: Vec::new(),
        images: HOSTILE
            .iter()
            .map(|n| TrueImage {
                name: n.to_string(),
                cam_from_world: Default::default(),
            })
            .collect(),
        points: Vec::new(),
        noise_sigma_px: 0.1,
        outliers: HOSTILE
            .iter()
            .map(|n| Outlier {
                image: n.to_string(),
                id: 1,
                error_px: 5.0,
            })
            .collect(),
        seed: 7,
    };
    let back: SimulationTruth =
        from_json_str(&to_json_string(&truth), Path::new("t.json")).unwrap();
    assert_eq!(back, truth);

    let mut target = chessboard_target();
    target.units = HOSTILE.concat();
    let back: TargetField = from_json_str(&to_json_string(&target), Path::new("g.json")).unwrap();
    assert_eq!(back, target);
}

#[test]
fn names_without_white_space_round_trip_through_vnl() {
    let names: Vec<&str> = HOSTILE
        .iter()
        .copied()
        .filter(|n| !n.contains(|c: char| c.is_whitespace() || c.is_control() || c == '#'))
        .collect();
    assert!(names.len() >= 6, "{names:?}");
    let set = observations(&names);
    let text = corners_vnl_text(&set, 2, 1);
    let options = VnlOptions {
        cols: 2,
        rows: 1,
        base_sigma_px: 0.25,
        image_size: size(640, 480),
    };
    let back = parse_corners_vnl(&text, Path::new("w.vnl"), &options).unwrap();
    let back_names: Vec<&str> = back.images.iter().map(|i| i.name.as_str()).collect();
    assert_eq!(back_names, names);
}

// ---- limits ----------------------------------------------------------------------------------

#[test]
fn huge_target_specs_are_refused_with_the_limit() {
    for spec in [
        "chessboard:100000x100000:1",
        "chessboard:9x99999999999999999999:25mm",
        "circles:100000x100000:1",
        "acircles:100000x100000:1",
        "charuco:100000x100000:40mm:20mm:DICT_6X6_250",
        "aprilgrid:100000x100000:88mm:0.3",
        "chessboard:501x6:25mm",
        // Each side within the limit, the total above it.
        "aprilgrid:300x300:88mm:0.3",
    ] {
        let err = parse_target_spec(spec).unwrap_err();
        assert!(
            err.contains(spec) && err.contains("at most 500 per side and 250000 points"),
            "{spec}: {err}"
        );
    }
    let (g, _) = parse_target_spec("chessboard:500x500:1").unwrap();
    assert_eq!(g.num_points(), 250_000);
}

#[test]
fn board_counts_and_coordinates_do_not_overflow() {
    let g = TargetGeometry::AprilGrid {
        cols: u32::MAX,
        rows: u32::MAX,
        tag_size: 1.0,
        spacing_ratio: 0.5,
    };
    assert_eq!(g.num_points(), u32::MAX);
    let g = TargetGeometry::AsymmetricCircleGrid {
        cols: u32::MAX,
        rows: 1,
        spacing: 1.0,
        radius: 0.1,
    };
    let x = g.point_in_board(u32::MAX - 1).unwrap()[0];
    assert_eq!(x, 2.0 * f64::from(u32::MAX - 1));
    let g = TargetGeometry::Charuco {
        squares_x: 1,
        squares_y: 9,
        square: 1.0,
        marker: 0.5,
        dictionary: "DICT_6X6_250".into(),
    };
    assert_eq!(g.point_in_board(0), None);
}

#[test]
fn a_target_file_with_a_huge_board_is_refused() {
    let mut target = chessboard_target();
    target.geometry = TargetGeometry::Chessboard {
        cols: 100_000,
        rows: 100_000,
        square: 25.0,
    };
    let err = target.validate().unwrap_err();
    assert!(err.contains("at most 500 per side"), "{err}");
}

#[test]
fn a_vnl_board_option_beyond_the_limit_is_refused() {
    let options = VnlOptions {
        cols: 100_000,
        rows: 100_000,
        base_sigma_px: 0.5,
        image_size: size(640, 480),
    };
    let err = parse_corners_vnl("a.png 1 2 0\n", Path::new("c.vnl"), &options)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("c.vnl") && err.contains("at most 500"),
        "{err}"
    );
}

#[test]
fn a_photomodeler_image_size_beyond_the_limit_is_refused() {
    let text = EXPORT.replace("0.0005 20 100 80", "0.0005 20 4000000000 80");
    let err = parse_pm_export(&text, Path::new("e.txt"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("line 2") && err.contains("1 to 1000000 pixels"),
        "{err}"
    );
}

#[test]
fn deeply_nested_json_is_an_error_naming_the_file_not_a_stack_overflow() {
    for (name, text) in [
        ("brackets.json", "[".repeat(200_000)),
        ("objects.json", "{\"a\":".repeat(50_000)),
        (
            "inside.json",
            format!(
                "{{\"format\": \"collinear-observations\", \"version\": 1, \"cameras\": {}",
                "[".repeat(200_000)
            ),
        ),
    ] {
        let file = Scratch::new(name, text.as_bytes());
        let err = read_json::<ObservationSet>(&file.0).unwrap_err();
        assert!(matches!(err, IoError::Parse { .. }), "{name}: {err}");
        assert!(err.to_string().contains(name), "{err}");
        let err = read_json_value::<serde_json::Value>(&file.0).unwrap_err();
        let message = err.to_string();
        assert!(
            message.contains(name) && message.contains("recursion limit"),
            "{name}: {message}"
        );
    }
}

// ---- inconsistent input ----------------------------------------------------------------------

#[test]
fn an_image_listed_twice_is_refused() {
    let set = observations(&["a.png", "b.png", "a.png"]);
    let err = set.validate().unwrap_err();
    assert!(err.contains("\"a.png\" is listed twice"), "{err}");
    // Two cameras of a rig may use the same name.
    let mut rig = observations(&["01.png", "01.png"]);
    rig.cameras.push(rig.cameras[0].clone());
    rig.images[1].camera = 1;
    rig.validate().unwrap();
}

#[test]
fn an_image_whose_points_all_lie_outside_the_image_size_is_refused() {
    let mut set = observations(&["a.png", "b.png"]);
    set.images[1].points = vec![point(0, 700.0, 20.0), point(1, 10.0, -3.0)];
    let err = set.validate().unwrap_err();
    assert!(
        err.contains("\"b.png\"") && err.contains("640 x 480") && err.contains("--image-size"),
        "{err}"
    );
    // Some points outside (a corner at the edge) is allowed.
    set.images[1].points[1].v = 3.0;
    set.validate().unwrap();
    // An unknown size is not checked.
    set.images[1].points[1].v = -3.0;
    set.cameras[0].image_size = size(0, 0);
    set.validate().unwrap();
    // The CSV reader checks against the size it is given.
    let text = "image,u,v\na.png,1,2\nb.png,1000,2000\n";
    let err = parse_observation_csv(text, Path::new("o.csv"), Some(size(640, 480)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("o.csv") && err.contains("\"b.png\""), "{err}");
}

#[test]
fn target_points_listed_twice_are_refused_naming_both_places() {
    let mut target = chessboard_target();
    target.points.push(target.points[4]);
    let err = target.validate().unwrap_err();
    assert!(
        err.contains("point 4 is listed twice, at the same coordinates"),
        "{err}"
    );
    let mut target = chessboard_target();
    target.points.push(TargetPoint {
        xyz: [26.0, 25.0, 0.0],
        ..target.points[4]
    });
    let err = target.validate().unwrap_err();
    assert!(
        err.contains("at different coordinates") && err.contains("[26.0, 25.0, 0.0]"),
        "{err}"
    );
}

#[test]
fn a_target_whose_geometry_contradicts_its_points_is_refused() {
    // The points are 30 mm apart; the geometry says 25 mm.
    let mut target = chessboard_target();
    for p in &mut target.points {
        p.xyz = [f64::from(p.id % 3) * 30.0, f64::from(p.id / 3) * 30.0, 0.0];
    }
    let err = target.validate().unwrap_err();
    assert!(
        err.contains("target point 2") && err.contains("contradict"),
        "{err}"
    );
    // A point the board does not have.
    let mut target = chessboard_target();
    target.points[5].id = 6;
    let err = target.validate().unwrap_err();
    assert!(
        err.contains("point 6 is not a point of its chessboard board (ids 0 to 5)"),
        "{err}"
    );
    // A warped board (z off the plane, x and y a little off) is fine.
    let mut target = chessboard_target();
    target.points[4].xyz = [25.3, 24.8, 1.5];
    target.validate().unwrap();
}

#[test]
fn non_finite_values_name_the_file_and_the_point_or_line() {
    let mut target = chessboard_target();
    target.points[2].sigma = Some([0.1, f64::INFINITY, 0.1]);
    let err = target.validate().unwrap_err();
    assert!(
        err.contains("target point 2") && err.contains("sigma"),
        "{err}"
    );
    let mut target = chessboard_target();
    target.points[3].xyz[1] = f64::NAN;
    assert!(target.validate().unwrap_err().contains("target point 3"));
    let mut target = chessboard_target();
    target.geometry = TargetGeometry::Chessboard {
        cols: 3,
        rows: 2,
        square: f64::NAN,
    };
    assert!(target.validate().unwrap_err().contains("square NaN"));

    let csv = "image,u,v\na.png,1,2\na.png,inf,2\n";
    let err = parse_observation_csv(csv, Path::new("o.csv"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("o.csv") && err.contains("line 3"), "{err}");
    let options = VnlOptions {
        cols: 2,
        rows: 1,
        base_sigma_px: 0.5,
        image_size: size(640, 480),
    };
    let err = parse_corners_vnl("a.png 1 2 0\na.png NaN 2 0\n", Path::new("c.vnl"), &options)
        .unwrap_err()
        .to_string();
    assert!(err.contains("c.vnl") && err.contains("line 2"), "{err}");
    // JSON has no NaN; a number too large for f64 is a parse error naming the file.
    let json = tagged_observations().replace("\"u\": 10.0", "\"u\": 1e999");
    assert_ne!(json, tagged_observations());
    let err = from_json_str::<ObservationSet>(&json, Path::new("big.json")).unwrap_err();
    assert!(matches!(err, IoError::Parse { .. }) && err.to_string().contains("big.json"));
    let export = EXPORT.replace("0 5 10.5 20.5", "0 5 nan 20.5");
    let err = parse_pm_export(&export, Path::new("e.txt"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("e.txt") && err.contains("line 12"), "{err}");
}

// ---- PhotoModeler files cut short -----------------------------------------------------------

#[test]
fn a_photomodeler_export_cut_short_says_it_looks_truncated() {
    let lines: Vec<&str> = EXPORT.lines().collect();
    let upto = |n: usize| lines[..n].join("\n");
    for (text, line) in [
        // Ends after the camera line, inside a photo block, after the object points.
        (upto(4), 4),
        (upto(7), 7),
        (upto(11), 11),
        // The last mark cut in the middle of its line.
        (format!("{}\n0 5 10.5", upto(11)), 12),
        // The last line of a photo block cut short.
        (format!("{}\n0 7 3 2", upto(8)), 9),
    ] {
        let err = parse_pm_export(&text, Path::new("cut.txt"), None).unwrap_err();
        let message = err.to_string();
        assert!(
            matches!(err, IoError::Truncated { .. })
                && message.contains("cut.txt")
                && message.contains(&format!("line {line}"))
                && message.contains("looks truncated"),
            "{text:?}: {message}"
        );
    }
    // A bad line that is not the last is a plain error, not a truncation.
    let bad = EXPORT.replace("0 .1 .1 .1 .1 .1 .1", "0 .1 .1");
    let err = parse_pm_export(&bad, Path::new("e.txt"), None).unwrap_err();
    assert!(matches!(err, IoError::Invalid { .. }), "{err}");
}

#[test]
fn photomodeler_tables_cut_short_say_they_look_truncated() {
    let p = Path::new("cut.txt");
    let two_d = "Object Point ID,Photo #,X (pixels),Y (pixels)\n2,1,10.5,20.25\n3,1,10";
    let three_d = "Id,Name,X,Y,Z,X Precision,Y Precision,Z Precision\n\
                   1,\" \",0,1,0,fixed,fixed,fixed\n2,\" \",0,1";
    let control = "1001, CP1, 0.00, 1.00, 0.00\n1002, CP2, 1, 1";
    for err in [
        parse_pm_2d_points(two_d, p).unwrap_err(),
        parse_pm_3d_points(three_d, p).unwrap_err(),
        parse_control_points(control, p).unwrap_err(),
    ] {
        assert!(
            matches!(err, IoError::Truncated { line: 2 | 3, .. })
                && err.to_string().contains("looks truncated"),
            "{err}"
        );
    }
}

#[test]
fn control_points_listed_twice_at_other_coordinates_are_refused() {
    let p = Path::new("ctrl.txt");
    let text = "1, a, 0, 0, 0\n2, b, 1, 0, 0\n1, c, 0, 1, 0\n";
    let err = parse_control_points(text, p).unwrap_err().to_string();
    assert!(
        err.contains("ctrl.txt") && err.contains("line 3") && err.contains("line 1"),
        "{err}"
    );
    // The same coordinates again are a repeat, kept as listed.
    let repeat = "1, a, 0, 0, 0\n1, a, 0, 0, 0\n";
    assert_eq!(parse_control_points(repeat, p).unwrap().len(), 2);
    let table = "Id,Name,X,Y,Z,X Precision,Y Precision,Z Precision\n\
                 7,\" \",0,1,0,fixed,fixed,fixed\n7,\" \",0,2,0,fixed,fixed,fixed\n";
    let err = parse_pm_3d_points(table, p).unwrap_err().to_string();
    assert!(err.contains("line 3") && err.contains("point 7"), "{err}");
}

#[test]
fn a_photo_whose_marks_all_lie_outside_the_image_is_refused() {
    let text = EXPORT.replace("0 5 10.5 20.5", "0 5 1000.5 20.5");
    let err = parse_pm_export(&text, Path::new("e.txt"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("e.txt") && err.contains("a/b.jpg") && err.contains("100 x 80"),
        "{err}"
    );
}

// ---- odds and ends -------------------------------------------------------------------------

#[test]
fn a_vnl_level_too_large_for_a_sigma_names_the_line() {
    let options = VnlOptions {
        cols: 1,
        rows: 1,
        base_sigma_px: 0.5,
        image_size: size(640, 480),
    };
    let err = parse_corners_vnl("a.png 1 2 5000\n", Path::new("c.vnl"), &options)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("c.vnl") && err.contains("line 1") && err.contains("level 5000"),
        "{err}"
    );
}

#[test]
fn report_numbers_must_be_finite() {
    for text in ["Sigma0: nan\n", "Sigma0: 1\nK1\nValue: inf\n"] {
        let err = parse_report_summary(text, Path::new("r.txt"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("r.txt") && err.contains("cannot read"),
            "{err}"
        );
    }
}

#[test]
fn a_csv_header_naming_a_column_twice_is_refused() {
    let err = parse_observation_csv("image,u,v,u\na,1,2,3\n", Path::new("h.csv"), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("h.csv") && err.contains("line 1") && err.contains("\"u\" twice"),
        "{err}"
    );
    let err = parse_observation_csv("image,x,u,v\na,1,2,3\n", Path::new("h.csv"), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("\"u\" twice"), "{err}");
}

#[test]
fn a_json_file_that_is_not_utf8_is_named() {
    let file = Scratch::new("latin1.json", b"{\"format\": \"caf\xe9\"}");
    let err = read_json::<ObservationSet>(&file.0)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("latin1.json") && err.contains("not UTF-8"),
        "{err}"
    );
}
