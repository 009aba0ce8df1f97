//! Hostile input: every reader refuses 200 KB of nesting with an error (no stack overflow),
//! and every writer of names holds any name, read back exactly by collinear (and, with
//! `COLLINEAR_HOSTILE_OUT=DIR`, written for `bench/exports_check.py --hostile DIR`, which
//! reads them with OpenCV).

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_export::*;
use collinear_io::{
    CalibratedImage, CalibrationResult, CameraInfo, CameraRecord, ImageObservations,
    ObservationSet, PointObservation, PoseRecord, RigCameraRecord, RigPairRecord, RigResult,
};

/// 200 KB of text.
const SIZE: usize = 200_000;

/// `open` `times` times, then `close` as often: nesting that is closed again.
fn nested(open: &str, close: &str, times: usize) -> String {
    open.repeat(times) + &close.repeat(times)
}

fn assert_too_deep(what: &str, result: Result<impl std::fmt::Debug>) {
    let err = result.expect_err(what);
    let text = err.to_string();
    assert!(
        text.contains(&MAX_NESTING_DEPTH.to_string()) && text.contains("line"),
        "{what}: {text}"
    );
}

#[test]
fn opencv_yaml_flow_and_block_nesting_is_refused() {
    let flow = format!("%YAML:1.0\na: {}\n", nested("[", "]", SIZE / 2));
    assert_too_deep("flow", parse_opencv_yaml(&flow));
    let lines = format!("%YAML:1.0\na: {}\n", nested("[\n", "]\n", SIZE / 4));
    assert_too_deep("flow over lines", parse_opencv_yaml(&lines));
    let block: String = (0..600).map(|i| format!("{}a:\n", " ".repeat(i))).collect();
    assert_too_deep("block", parse_opencv_yaml(&block));
    let dashes: String = (0..600).map(|i| format!("{}-\n", " ".repeat(i))).collect();
    assert_too_deep(
        "block sequence",
        parse_opencv_yaml(&format!("a:\n{dashes}")),
    );
}

#[test]
fn opencv_points_yaml_and_xml_nesting_is_refused() {
    let yaml = format!("%YAML:1.0\nimage_points: {}\n", nested("[", "]", SIZE / 2));
    assert_too_deep("yaml", parse_opencv_points(&yaml, "x"));
    let xml = format!("<opencv_storage>\n{}", nested("<a>", "</a>", SIZE / 7));
    assert_too_deep("xml", parse_opencv_points(&xml, "x"));
}

#[test]
fn mrcal_nesting_is_refused() {
    for (open, close) in [("[", "]"), ("(", ")"), ("{'a':", "}")] {
        let text = format!(
            "{{'lensmodel': {}",
            nested(open, close, SIZE / (open.len() + 1))
        );
        assert_too_deep(open, parse_mrcal_cameramodel(&text));
    }
}

#[test]
fn basalt_nesting_is_refused() {
    let text = format!("{{\"camera_type\": {}", nested("[", "]", SIZE / 2));
    assert_too_deep("basalt", parse_basalt_calibration(&text));
}

#[test]
fn read_camera_file_names_the_file() {
    let dir = std::env::temp_dir().join(format!("collinear-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("deep.cameramodel");
    std::fs::write(
        &path,
        format!("{{'lensmodel': {}", nested("[", "]", SIZE / 2)),
    )
    .unwrap();
    let err = read_camera_file(&path, None).unwrap_err().to_string();
    assert!(
        err.contains("deep.cameramodel") && err.contains("line 1"),
        "{err}"
    );
    let path = dir.join("deep.xml");
    std::fs::write(
        &path,
        format!("<opencv_storage>\n{}", nested("<a>\n", "</a>\n", SIZE / 9)),
    )
    .unwrap();
    let err = read_opencv_points(&path).unwrap_err().to_string();
    assert!(
        err.contains("deep.xml") && err.contains(&format!("line {}", MAX_NESTING_DEPTH + 1)),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// SplitMix64: a small deterministic generator, so that the names are the same on every run.
struct Names(u64);

impl Names {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    /// A name of up to 12 pieces: the characters and sequences that break writers (line
    /// breaks, quotes, escapes, YAML and XML syntax, control characters, non-ASCII), leading
    /// and trailing spaces, and plain letters.
    fn name(&mut self) -> String {
        const PIECES: &[&str] = &[
            "\n",
            "\r",
            "\r\n",
            "\t",
            "\"",
            "'",
            "''",
            "\\",
            "\\n",
            "\\x41",
            ":",
            ": ",
            "#",
            " #",
            " ",
            "  ",
            "<",
            ">",
            "&",
            "&amp;",
            "&#x0a;",
            "]]>",
            "<![CDATA[",
            "<!--",
            "[",
            "]",
            "{",
            "}",
            ",",
            "- ",
            "-",
            "%",
            "!",
            "!!opencv-matrix",
            "*",
            "|",
            "---",
            "...",
            "?",
            "@",
            "`",
            "\u{7f}",
            "é",
            "✓",
            "𝄞",
            "日本",
            "\u{85}",
            "\u{a0}",
            "\u{2028}",
            "\u{feff}",
            "\u{200b}",
            "a",
            "img",
            "_01",
            ".png",
            "0",
            "1e5",
            "null",
            "~",
            "true",
        ];
        let pieces = self.below(13);
        let mut name: String = (0..pieces)
            .map(|_| {
                if self.below(30) == 0 {
                    char::from(self.below(32) as u8).to_string()
                } else {
                    PIECES[self.below(PIECES.len())].to_string()
                }
            })
            .collect();
        match self.below(4) {
            0 => name.insert(0, ' '),
            1 => name.push(' '),
            _ => {}
        }
        name
    }
}

/// Names every test draws from: the generated ones and the hand-picked worst cases.
fn hostile_names(count: usize) -> Vec<String> {
    let mut names: Vec<String> = [
        "",
        " ",
        "a\nb",
        "a\r\nb",
        "tab\there",
        "q\"uote",
        "s'ingle",
        "back\\slash",
        "c:\\x41",
        "col: on",
        "# hash",
        "a # b",
        " lead",
        "trail ",
        "<lt>&amp;]]>",
        "ctl\u{1}\u{1f}\u{7f}",
        "\u{0}nul",
        "ünï©ødé ✓ 𝄞",
        "\u{2028}ls\u{85}nel",
        "- item",
        "[a, b]",
        "\"quoted\"",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut generator = Names(0x5eed);
    names.extend((0..count).map(|_| generator.name()));
    names
}

fn pinhole() -> Camera {
    let size = ImageSize {
        width: 640,
        height: 480,
    };
    Camera::new(
        LensModel::from_name("opencv5").unwrap(),
        vec![530.0, 531.0, 320.5, 240.2, -0.2, 0.05, 1e-3, -2e-4, 0.01],
        size,
    )
    .unwrap()
}

/// A calibration whose images have `names`, all posed, with a hostile mode and units.
fn result_named(names: &[String], mode: &str, units: &str) -> CalibrationResult {
    CalibrationResult {
        units: units.into(),
        mode: mode.into(),
        camera: CameraRecord::from(&pinhole()),
        rms_px: 0.25,
        images: names
            .iter()
            .enumerate()
            .map(|(i, name)| CalibratedImage {
                name: name.clone(),
                cam_from_world: Some(PoseRecord {
                    angle_axis: [0.1, -0.2, 0.01 * i as f64],
                    translation: [-100.0, 50.0, 800.0],
                }),
                num_points: 4,
                rms_px: 0.2,
                residuals: Vec::new(),
            })
            .collect(),
        ..Default::default()
    }
}

/// Observations of 4 points in images named `names`.
fn points_named(names: &[String]) -> ObservationSet {
    ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: ImageSize {
                width: 640,
                height: 480,
            },
        }],
        images: names
            .iter()
            .map(|name| ImageObservations {
                name: name.clone(),
                camera: 0,
                points: (0..4)
                    .map(|id| PointObservation {
                        id,
                        u: 10.5 * f64::from(id),
                        v: 20.25,
                        sigma_px: None,
                    })
                    .collect(),
            })
            .collect(),
    }
}

/// A two-camera rig with hostile camera names, model names, mode, target and units.
fn rig_named(left: &str, right: &str, extra: &str) -> RigResult {
    let record = |name: &str| RigCameraRecord {
        name: name.into(),
        camera: CameraRecord::from(&pinhole()),
        ..RigCameraRecord::default()
    };
    let mut rig = RigResult {
        units: extra.into(),
        mode: extra.into(),
        target: extra.into(),
        cameras: vec![record(left), record(right)],
        pairs: vec![RigPairRecord {
            cameras: [0, 1],
            rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            translation: [-120.0, 1.5, -0.7],
            ..RigPairRecord::default()
        }],
        ..RigResult::default()
    };
    rig.cameras[1].camera.model = extra.into();
    rig
}

fn identity_rectification() -> StereoMatrices {
    let i3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    StereoMatrices {
        r1: i3,
        r2: i3,
        p1: [0.0; 12],
        p2: [0.0; 12],
        q: [0.0; 16],
        alpha: 0.0,
    }
}

/// camera.yml's image names, one per image and one file with all of them, read back exactly;
/// the hostile mode and units stay inside their comment lines.
#[test]
fn opencv_yaml_holds_any_image_name() {
    let names = hostile_names(400);
    for (k, name) in names.iter().enumerate() {
        let one = [name.clone(), format!("{name}{name}")];
        let text = opencv_yaml(&result_named(&one, name, name)).unwrap();
        let back = parse_opencv_yaml(&text).unwrap_or_else(|e| panic!("{name:?}: {e}\n{text}"));
        assert_eq!(back.image_names, one, "name {k}: {text}");
        assert_eq!(back.extrinsics.len(), 2);
    }
    let text = opencv_yaml(&result_named(&names, "psc", "mm")).unwrap();
    assert_eq!(parse_opencv_yaml(&text).unwrap().image_names, names);
    write_for_the_bench("camera.yml", &text, &names);
}

/// The calibration sample's image_names of opencv_points_yaml read back exactly, from text
/// and from a file.
#[test]
fn opencv_points_yaml_holds_any_image_name() {
    let names = hostile_names(400);
    let set = points_named(&names);
    let text = opencv_points_yaml(&set, Some((2, 2))).unwrap();
    assert_eq!(parse_opencv_points(&text, "x").unwrap().observations, set);
    for name in &names {
        let one = points_named(std::slice::from_ref(name));
        let text = opencv_points_yaml(&one, None).unwrap();
        let back = parse_opencv_points(&text, "x").unwrap_or_else(|e| panic!("{name:?}: {e}"));
        assert_eq!(back.observations, one, "{text}");
    }
    write_for_the_bench("points.yml", &text, &names);
}

/// stereo.yml holds hostile camera names and units in its comments: the file reads as before
/// (the left camera and every matrix), with exactly its three comment lines.
#[test]
fn stereo_yaml_comments_hold_any_name() {
    let names = hostile_names(200);
    let camera = pinhole();
    let rectification = identity_rectification();
    for pair in names.windows(2) {
        let rig = rig_named(&pair[0], &pair[1], &pair[1]);
        let text = opencv_stereo_yaml(&rig, &camera, &camera, &rectification).unwrap();
        let comments = text.lines().filter(|l| l.starts_with('#')).count();
        assert_eq!(comments, 3, "{text}");
        let back = parse_opencv_yaml(&text).unwrap_or_else(|e| panic!("{pair:?}: {e}\n{text}"));
        assert_eq!(back.camera(None).unwrap(), camera);
    }
    let rig = rig_named(&names[2], &names[4], &names[5]);
    let text = opencv_stereo_yaml(&rig, &camera, &camera, &rectification).unwrap();
    write_for_the_bench("stereo.yml", &text, &[]);
}

/// The rig summary shows every name on its own line: as it is when plain, else as Rust's
/// `{:?}` quotes it (which reads back to the name), so the table keeps its lines.
#[test]
fn rig_summary_keeps_any_name_on_its_line() {
    let names = hostile_names(300);
    let plain_lines = rig_summary(&rig_named("left", "right", "mm"))
        .lines()
        .count();
    for pair in names.windows(2) {
        let text = rig_summary(&rig_named(&pair[0], &pair[1], &pair[1]));
        assert_eq!(text.lines().count(), plain_lines, "{pair:?}:\n{text}");
        for name in pair {
            let shown = format!("{name:?}");
            let plain =
                !name.is_empty() && name.trim() == name && shown[1..shown.len() - 1] == **name;
            assert!(
                text.contains(&shown) || (plain && text.contains(name.as_str())),
                "{name:?}:\n{text}"
            );
        }
    }
}

/// With `COLLINEAR_HOSTILE_OUT=DIR`, the file and its names (`DIR/FILE.names.json`) for
/// `bench/exports_check.py --hostile DIR`.
fn write_for_the_bench(file: &str, text: &str, names: &[String]) {
    let Some(dir) = std::env::var_os("COLLINEAR_HOSTILE_OUT") else {
        return;
    };
    let dir = std::path::Path::new(&dir);
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(file), text).unwrap();
    let json = serde_json::to_string(names).unwrap();
    std::fs::write(dir.join(format!("{file}.names.json")), json).unwrap();
}
