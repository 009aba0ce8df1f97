//! Image points in OpenCV's FileStorage files (YAML or XML, told apart by content), for
//! `collinear calibrate --observations`:
//!
//! 1. What OpenCV's calibration sample writes with image points saved: `image_points`, an
//!    `nframes x npoints` 2-channel float matrix (a 1-channel matrix of `2 npoints` columns
//!    also reads), with `nframes`, `image_width`, `image_height`, `board_width`,
//!    `board_height`; the frames are named by `image_names` when it lists one per frame, else
//!    `frame_000`, `frame_001`, ...
//! 2. One image's corners as OpenCV's calibration tests store them (`*.dat` or `*.yml` beside
//!    the image: `isFound`, and `corners`, a 2-channel matrix of any shape); `isFound: 0`
//!    means no image.
//! 3. A list of (image, corner file) pairs (`boards` or `images`, as opencv_extra's
//!    `*_list.dat`), read with [`read_opencv_points`]: the corner files are read relative to the
//!    list's folder.
//! 4. Generally, a FileStorage with one point matrix per image: every top-level matrix that is
//!    2-channel, or 1-channel with 2 columns (N x 2), is one image named by its key; other
//!    entries are ignored.
//!
//! Point ids are the order of the points in their matrix: OpenCV's board order, which is
//! collinear's `id = row * cols + col` for chessboards and circle grids. Pixel (0, 0) is the
//! centre of the top-left pixel in both. Errors name the line (0 when no line is at fault).

use std::path::Path;

use collinear_camera::ImageSize;
use collinear_io::{CameraInfo, ImageObservations, ObservationSet, PointObservation};

use crate::opencv_yaml::{image_size, matrix_with_channels};
use crate::yaml_subset::{self, parse_error, Node, Value};
use crate::{xml_subset, ExportError, Result};

/// Image points read from an OpenCV file.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenCvPoints {
    /// One camera; its image size is the file's, or 0 x 0 when the file has none (then the
    /// caller must supply it).
    pub observations: ObservationSet,
    /// The image size the file states (`image_width`, `image_height`).
    pub image_size: Option<ImageSize>,
    /// `board_width` x `board_height` (points per row, rows) where the file states them.
    pub board_size: Option<(u32, u32)>,
}

/// The document of a FileStorage text, YAML or XML by its first character.
fn document(text: &str) -> Result<Node> {
    if text.trim_start().starts_with('<') {
        xml_subset::parse(text)
    } else {
        yaml_subset::parse(text)
    }
}

/// (u, v) pairs of a point matrix: 2 channels (any shape), or 1 channel with 2 columns.
fn point_pairs(node: &Node) -> Result<Option<Vec<[f64; 2]>>> {
    if node.get("data").is_none() || node.get("rows").is_none() {
        return Ok(None);
    }
    let (_, cols, channels, data) = matrix_with_channels(node)?;
    if channels == 2 || (channels == 1 && cols == 2) {
        return Ok(Some(data.chunks(2).map(|c| [c[0], c[1]]).collect()));
    }
    Ok(None)
}

fn image_of(name: String, pairs: &[[f64; 2]]) -> ImageObservations {
    ImageObservations {
        name,
        camera: 0,
        points: pairs
            .iter()
            .enumerate()
            .map(|(id, [u, v])| PointObservation {
                id: id as u32,
                u: *u,
                v: *v,
                sigma_px: None,
            })
            .collect(),
    }
}

fn count(node: &Node, key: &str) -> Result<Option<u32>> {
    node.get(key)
        .map(|n| {
            let v = n.as_f64()?;
            if v < 0.0 || v.fract() != 0.0 || v > f64::from(u32::MAX) {
                return Err(parse_error(n.line, format!("`{key}: {v}` is not a count")));
            }
            Ok(v as u32)
        })
        .transpose()
}

fn strings(node: &Node) -> Option<Vec<String>> {
    match &node.value {
        Value::Seq(items) => items
            .iter()
            .map(|n| match &n.value {
                Value::Scalar(s) => Some(s.clone()),
                _ => None,
            })
            .collect(),
        _ => None,
    }
}

/// Reads forms 1, 2 and 4 of the module documentation from `text`; `name` names the image of a
/// single-image corner file (form 2). A list (form 3) is an error here: it needs the files it
/// names, see [`read_opencv_points`].
pub fn parse_opencv_points(text: &str, name: &str) -> Result<OpenCvPoints> {
    let doc = document(text)?;
    let size = image_size(&doc)?;
    let board_size = match (count(&doc, "board_width")?, count(&doc, "board_height")?) {
        (Some(w), Some(h)) => Some((w, h)),
        _ => None,
    };
    let mut images = Vec::new();
    if let Some(node) = doc.get("image_points") {
        let (rows, cols, channels, data) = matrix_with_channels(node)?;
        let per_frame = match channels {
            2 => cols,
            1 if cols % 2 == 0 => cols / 2,
            _ => {
                return Err(parse_error(
                    node.line,
                    format!("image_points has {channels} channel(s) and {cols} columns; expected nframes x npoints of 2 channels (u, v)"),
                ))
            }
        };
        if let Some(n) = count(&doc, "nframes")? {
            if n as usize != rows {
                return Err(parse_error(
                    node.line,
                    format!("nframes is {n} but image_points has {rows} rows (one per frame)"),
                ));
            }
        }
        if let Some((w, h)) = board_size {
            let points = u64::from(w) * u64::from(h);
            if points != per_frame as u64 {
                return Err(parse_error(
                    node.line,
                    format!("board_width x board_height = {w} x {h} = {points} points, but image_points has {per_frame} per frame"),
                ));
            }
        }
        let names = doc
            .get("image_names")
            .and_then(strings)
            .filter(|n| n.len() == rows);
        for (i, frame) in data
            .chunks(per_frame.max(1).saturating_mul(2))
            .enumerate()
            .take(rows)
        {
            let pairs: Vec<[f64; 2]> = frame.chunks(2).map(|c| [c[0], c[1]]).collect();
            let name = names
                .as_ref()
                .map_or_else(|| format!("frame_{i:03}"), |n| n[i].clone());
            images.push(image_of(name, &pairs));
        }
    } else if let Some(node) = doc.get("corners") {
        let found = doc.get("isFound").map(Node::as_f64).transpose()?;
        if found != Some(0.0) {
            let pairs = point_pairs(node)?.ok_or_else(|| {
                parse_error(
                    node.line,
                    "`corners` is not a 2-channel (or N x 2) matrix of pixel coordinates".into(),
                )
            })?;
            images.push(image_of(name.to_string(), &pairs));
        }
    } else if first_list(&doc).is_some() {
        return Err(parse_error(
            0,
            "this is a list of images and corner files; read it with its folder (read_opencv_points)".into(),
        ));
    } else {
        let Value::Map(entries) = &doc.value else {
            return Err(parse_error(
                doc.line,
                "the top level is not a mapping".into(),
            ));
        };
        for (key, node) in entries {
            if let Some(pairs) = point_pairs(node)? {
                images.push(image_of(key.clone(), &pairs));
            }
        }
        if images.is_empty() {
            return Err(parse_error(
                0,
                "no image points found: expected `image_points` (OpenCV's calibration sample), `corners` (a corner file of OpenCV's tests), a `boards`/`images` list of image and corner files, or one 2-channel (or N x 2) matrix per image".into(),
            ));
        }
    }
    Ok(OpenCvPoints {
        observations: ObservationSet {
            cameras: vec![CameraInfo {
                name: "camera".into(),
                image_size: size.unwrap_or(ImageSize {
                    width: 0,
                    height: 0,
                }),
            }],
            images,
        },
        image_size: size,
        board_size,
    })
}

/// The (image, corner file) pairs of a list document, when it is one.
fn first_list(doc: &Node) -> Option<Vec<(String, String)>> {
    let items = ["boards", "images"]
        .iter()
        .find_map(|k| doc.get(k).and_then(strings))?;
    let is_points = |s: &str| {
        let lower = s.to_ascii_lowercase();
        [".dat", ".yml", ".yaml", ".xml"]
            .iter()
            .any(|e| lower.ends_with(e))
    };
    if items.len() < 2 || items.len() % 2 != 0 {
        return None;
    }
    let pairs: Vec<(String, String)> = items
        .chunks(2)
        .map(|c| (c[0].clone(), c[1].clone()))
        .collect();
    pairs
        .iter()
        .all(|(_, corners)| is_points(corners))
        .then_some(pairs)
}

/// Reads any form of the module documentation from a file. A corner file's image is named by
/// the file's stem; a list's images by the names the list gives, each read from its corner
/// file (relative to the list's folder). Errors name the file and the line.
pub fn read_opencv_points(path: &Path) -> Result<OpenCvPoints> {
    let read = |p: &Path| {
        std::fs::read_to_string(p).map_err(|error| ExportError::Read {
            path: p.to_path_buf(),
            error,
        })
    };
    let text = read(path)?;
    let doc = document(&text).map_err(|e| e.in_file(path))?;
    if let Some(pairs) = first_list(&doc) {
        let folder = path.parent().unwrap_or(Path::new("."));
        let mut images = Vec::new();
        let mut size = None;
        for (image, corners) in pairs {
            let corner_path = folder.join(&corners);
            let one = parse_opencv_points(&read(&corner_path)?, &image)
                .map_err(|e| e.in_file(&corner_path))?;
            size = size.or(one.image_size);
            images.extend(one.observations.images);
        }
        return Ok(OpenCvPoints {
            observations: ObservationSet {
                cameras: vec![CameraInfo {
                    name: "camera".into(),
                    image_size: size.unwrap_or(ImageSize {
                        width: 0,
                        height: 0,
                    }),
                }],
                images,
            },
            image_size: size,
            board_size: None,
        });
    }
    let stem = path
        .file_stem()
        .map_or_else(|| "image".to_string(), |s| s.to_string_lossy().into_owned());
    parse_opencv_points(&text, &stem).map_err(|e| e.in_file(path))
}

/// The image points of `observations` as OpenCV's calibration sample writes them (form 1, in
/// YAML): one frame per image, every image with the same ids `0..npoints` in order. Errors
/// when an image lacks a point of the first image or has others (OpenCV's matrix needs the
/// full board in every frame).
pub fn opencv_points_yaml(
    observations: &ObservationSet,
    board_size: Option<(u32, u32)>,
) -> Result<String> {
    let first = observations
        .images
        .first()
        .ok_or_else(|| ExportError::Collinear("no images to write".into()))?;
    let n = first.points.len();
    let mut data = Vec::new();
    for image in &observations.images {
        let ordered = image.points.len() == n
            && image
                .points
                .iter()
                .enumerate()
                .all(|(i, p)| p.id == i as u32);
        if !ordered {
            return Err(ExportError::Collinear(format!(
                "image \"{}\" does not hold points 0..{n} in order; OpenCV's image_points needs the whole board in every frame",
                image.name
            )));
        }
        data.extend(image.points.iter().flat_map(|p| [p.u, p.v]));
    }
    let size = observations
        .cameras
        .first()
        .map(|c| c.image_size)
        .unwrap_or(ImageSize {
            width: 0,
            height: 0,
        });
    let mut out = String::from("%YAML:1.0\n---\n");
    out.push_str(&format!("nframes: {}\n", observations.images.len()));
    out.push_str(&format!(
        "image_width: {}\nimage_height: {}\n",
        size.width, size.height
    ));
    if let Some((w, h)) = board_size {
        out.push_str(&format!("board_width: {w}\nboard_height: {h}\n"));
    }
    out.push_str("image_names:\n");
    for image in &observations.images {
        out.push_str(&format!("  - {}\n", yaml_subset::quoted(&image.name)));
    }
    out.push_str(&format!(
        "image_points: !!opencv-matrix\n   rows: {}\n   cols: {n}\n   dt: \"2d\"\n   data: [ ",
        observations.images.len()
    ));
    let numbers: Vec<String> = data
        .iter()
        .map(|v| crate::numbers::float_text(*v))
        .collect();
    out.push_str(&numbers.join(", "));
    out.push_str(" ]\n");
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_set() -> ObservationSet {
        let images = (0..3)
            .map(|i| {
                let pairs: Vec<[f64; 2]> = (0..6)
                    .map(|k| [10.0 * k as f64 + 0.125 * i as f64, 20.5 - k as f64 / 3.0])
                    .collect();
                image_of(format!("left{i:02}.jpg"), &pairs)
            })
            .collect();
        ObservationSet {
            cameras: vec![CameraInfo {
                name: "camera".into(),
                image_size: ImageSize {
                    width: 640,
                    height: 480,
                },
            }],
            images,
        }
    }

    /// What the calibration sample writes reads back exactly (numbers are written at full
    /// precision), with the image size and the board size.
    #[test]
    fn calibration_sample_points_round_trip() {
        let set = sample_set();
        let text = opencv_points_yaml(&set, Some((3, 2))).unwrap();
        let back = parse_opencv_points(&text, "x").unwrap();
        assert_eq!(back.observations, set);
        assert_eq!(back.board_size, Some((3, 2)));
        // The same frames as a 1-channel matrix of 2 npoints columns, without names.
        let text = "%YAML:1.0\nnframes: 1\nimage_points: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n   data: [ 1., 2., 3., 4. ]\n";
        let back = parse_opencv_points(text, "x").unwrap();
        assert_eq!(back.observations.images[0].name, "frame_000");
        assert_eq!(back.observations.images[0].points[1].u, 3.0);
        assert_eq!(back.image_size, None);
    }

    #[test]
    fn one_matrix_per_image_in_yaml_and_xml() {
        let yaml = "%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n\
                    img1: !!opencv-matrix\n   rows: 2\n   cols: 1\n   dt: \"2f\"\n   data: [ 1., 2., 3., 4. ]\n\
                    img2: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 5., 6., 7., 8. ]\n";
        let xml = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>640</image_width>\n<image_height>480</image_height>\n\
                   <img1 type_id=\"opencv-matrix\"><rows>2</rows><cols>1</cols><dt>\"2f\"</dt>\n<data>\n 1. 2. 3. 4.</data></img1>\n\
                   <img2 type_id=\"opencv-matrix\"><rows>2</rows><cols>2</cols><dt>d</dt>\n<data>\n 5. 6. 7. 8.</data></img2>\n</opencv_storage>\n";
        for (text, size) in [(yaml, None), (xml, Some((640, 480)))] {
            let p = parse_opencv_points(text, "x").unwrap();
            let names: Vec<&str> = p
                .observations
                .images
                .iter()
                .map(|i| i.name.as_str())
                .collect();
            assert_eq!(names, ["img1", "img2"]);
            let img2 = &p.observations.images[1].points;
            assert_eq!((img2[1].id, img2[1].u, img2[1].v), (1, 7.0, 8.0));
            assert_eq!(p.image_size.map(|s| (s.width, s.height)), size);
        }
    }

    /// A matrix's errors name the line of its first field (`rows`), or of `data` for the data.
    #[test]
    fn malformed_files_name_the_line() {
        for (text, needle) in [
            ("%YAML:1.0\nnframes: 2\nimage_points: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: \"2f\"\n   data: [ 1., 2., 3., 4. ]\n", "line 4"),
            ("%YAML:1.0\nimage_points: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: \"2f\"\n   data: [ 1., 2., 3. ]\n", "line 6"),
            ("%YAML:1.0\nboard_width: 3\nboard_height: 3\nimage_points: !!opencv-matrix\n   rows: 1\n   cols: 2\n   dt: \"2f\"\n   data: [ 1., 2., 3., 4. ]\n", "line 5"),
            ("%YAML:1.0\ncorners: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: f\n   data: [ 1., 2., 3. ]\n", "line 3"),
            ("%YAML:1.0\nk: 3\n", "no image points"),
            ("<opencv_storage>\n<corners type_id=\"opencv-matrix\"><rows>1</rows><cols>1</cols><dt>\"2f\"</dt>\n<data>1. x</data></corners>\n</opencv_storage>\n", "line 3"),
        ] {
            let err = parse_opencv_points(text, "x").unwrap_err().to_string();
            assert!(err.contains(needle), "{text:?}: {err}");
        }
    }

    /// OpenCV's own FileStorage YAML and XML of hostile names (tests/data, written by
    /// `bench/exports_check.py --opencv-writes` with OpenCV 5.1) read back as the names, but
    /// where OpenCV's writer itself loses them: it writes `trail ` unquoted in YAML (its space
    /// is gone for any reader) and `"quoted"` as it is (its quotes then quote it).
    #[test]
    fn reads_the_names_opencv_writes_in_yaml_and_xml() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        let read = |file: &str| std::fs::read_to_string(data.join(file)).unwrap();
        let names: Vec<String> = serde_json::from_str(&read("opencv_names.json")).unwrap();
        for (file, lost) in [
            (
                "opencv_names.yml",
                &[("trail ", "trail"), ("\"quoted\"", "quoted")][..],
            ),
            ("opencv_names.xml", &[("\"quoted\"", "quoted")][..]),
        ] {
            let doc = document(&read(file)).unwrap();
            let got = strings(doc.get("image_names").unwrap()).unwrap();
            let expected: Vec<&str> = names
                .iter()
                .map(|n| {
                    lost.iter()
                        .find(|(a, _)| a == n)
                        .map_or(n.as_str(), |(_, b)| b)
                })
                .collect();
            assert_eq!(got, expected, "{file}");
        }
    }

    fn opencv_extra() -> Option<std::path::PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/opencv_extra_2013_cameracalibration/testdata/cv/cameracalibration");
        if dir.is_dir() {
            Some(dir)
        } else {
            eprintln!("skipping: {} is absent", dir.display());
            None
        }
    }

    /// OpenCV's own corner files: chess1 is a 7 x 5 board (35 corners), the circles list names
    /// 14 images of a 7 x 7 grid, and a negative reference holds no image.
    #[test]
    fn reads_the_corner_files_and_lists_of_opencv_extra() {
        let Some(dir) = opencv_extra() else { return };
        let one = read_opencv_points(&dir.join("chess_corners1.dat")).unwrap();
        let image = &one.observations.images[0];
        assert_eq!(image.name, "chess_corners1");
        assert_eq!(image.points.len(), 35);
        assert!((image.points[0].u - 167.328247).abs() < 1e-4);
        assert!((image.points[0].v - 203.041122).abs() < 1e-4);
        let list = read_opencv_points(&dir.join("circles/circles_list.dat")).unwrap();
        assert_eq!(list.observations.images.len(), 14);
        assert_eq!(list.observations.images[0].name, "circles1.png");
        assert!(list
            .observations
            .images
            .iter()
            .all(|i| i.points.len() == 49));
        let negative = read_opencv_points(&dir.join("negative_1.dat")).unwrap();
        assert!(negative.observations.images.is_empty());
    }
}
