//! Hostile input: every reader refuses 200 KB of nesting with an error (no stack overflow).

use collinear_export::*;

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
