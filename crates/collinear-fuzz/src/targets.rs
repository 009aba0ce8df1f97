//! The fuzz targets: one per reader, each a function from bytes to Ok/Err, with its corpus
//! folder, the seeds collinear's own writers produce, a dictionary and the format's nestings.

use std::path::{Path, PathBuf};

use collinear_camera::{Camera, ImageSize};
use collinear_io::{
    CalibrationResult, JsonDocument, ObservationSet, RigResult, SimulationTruth, TargetField,
    VnlOptions,
};

use crate::mutate::Nest;
use crate::seeds;

/// A reader under test.
pub struct Target {
    /// The target's name, also its corpus folder (`corpus/<name>/`).
    pub name: &'static str,
    /// The public entry point it drives.
    pub reader: &'static str,
    /// The file extension of its inputs, for saved crashes.
    pub ext: &'static str,
    /// Runs the reader on one input: `Ok` for a read, `Err` with the reader's message.
    pub run: fn(&[u8]) -> Result<(), String>,
    /// Seeds written by collinear's writers (valid files that follow the format as it evolves).
    pub seeds: fn() -> Vec<Vec<u8>>,
    /// Tokens the mutator inserts.
    pub dictionary: &'static [&'static str],
    /// The format's own nestings, beside [`crate::mutate::COMMON_NESTS`].
    pub nests: &'static [Nest],
}

const PY_NESTS: &[Nest] = &[
    Nest {
        open: "{'a':",
        close: "}",
        indented: false,
    },
    Nest {
        open: "(",
        close: ")",
        indented: false,
    },
];

const YAML_NESTS: &[Nest] = &[
    Nest {
        open: "a:",
        close: "",
        indented: true,
    },
    Nest {
        open: "-",
        close: "",
        indented: true,
    },
    Nest {
        open: "- [",
        close: "]",
        indented: false,
    },
];

const XML_NESTS: &[Nest] = &[Nest {
    open: "<a type_id=\"opencv-matrix\">",
    close: "</a>",
    indented: false,
}];

const JSON_WORDS: &[&str] = &[
    "\"format\":",
    "\"version\":",
    "\"collinear-observations\"",
    "\"collinear-target\"",
    "\"collinear-calibration\"",
    "\"collinear-rig\"",
    "\"model\":",
    "\"parameters\":",
    "\"image_size\":",
    "null",
    "true",
    "[]",
    "{}",
    "\"\\u0000\"",
    "\"\\ud800\"",
    "1e999",
];

const YAML_WORDS: &[&str] = &[
    "%YAML:1.0\n",
    "---\n",
    "!!opencv-matrix",
    "rows:",
    "cols:",
    "dt: d",
    "dt: \"2f\"",
    "data: [",
    "camera_matrix:",
    "distortion_coefficients:",
    "image_width:",
    "image_height:",
    "image_points:",
    "nframes:",
    "corners:",
    "isFound:",
    "&a ",
    "*a",
    "{ }",
    "\"",
    "'",
    "# ",
    "\t",
];

const XML_WORDS: &[&str] = &[
    "<?xml version=\"1.0\"?>",
    "<opencv_storage>",
    "</opencv_storage>",
    "type_id=\"opencv-matrix\"",
    "<rows>",
    "</rows>",
    "<cols>",
    "<dt>",
    "<data>",
    "</data>",
    "<_>",
    "</_>",
    "<!--",
    "-->",
    "&amp;",
    "&#x10FFFF;",
    "&#99999999999;",
    "&lt",
    "<![CDATA[",
];

const PY_WORDS: &[&str] = &[
    "'lensmodel':",
    "'LENSMODEL_OPENCV8'",
    "'LENSMODEL_PINHOLE'",
    "'LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=100'",
    "'intrinsics':",
    "'extrinsics':",
    "'imagersize':",
    "np.array(",
    "None",
    "True",
    "# ",
    "\"\"\"",
    "\\",
];

const CSV_WORDS: &[&str] = &[
    "image,id,u,v,sigma\n",
    "image,u,v\n",
    "\"a,b.png\"",
    "\"",
    "\"\"",
    ",,",
    "# ",
    "sigma_px",
];

const PM_WORDS: &[&str] = &[
    "Object Point ID,Photo #,X (pixels),Y (pixels)\n",
    "Id,Name,Photos (used),X,Y,Z,X Precision,Y Precision,Z Precision\n",
    "fixed",
    "\"1,2,3\"",
    "\"",
    "Sigma0:",
    "Sigma0 (pixels):",
    "Last Error:",
    "Value:",
    "Deviation:",
    "# ",
];

const SPEC_WORDS: &[&str] = &[
    "chessboard:",
    "circles:",
    "acircles:",
    "charuco:",
    "aprilgrid:",
    "x",
    ":",
    "mm",
    "m",
    "DICT_6X6_250",
    "DICT_ARUCO_ORIGINAL",
];

const BAL_WORDS: &[&str] = &["\n", " ", "-", "e-", "1e300", "0 0 "];

const COLMAP_WORDS: &[&str] = &[
    "SIMPLE_PINHOLE",
    "PINHOLE",
    "OPENCV",
    "FULL_OPENCV",
    "OPENCV_FISHEYE",
    "SIMPLE_RADIAL",
    "# ",
];

const IMAGE_WORDS: &[&str] = &["IHDR", "IDAT", "IEND", "\u{ff}\u{d8}", "II*\0", "MM\0*"];

/// Every target, in the order runs report them. PLY has no reader in collinear yet (it is
/// planned in another issue); its target goes here when it lands.
pub fn all() -> Vec<Target> {
    vec![
        Target {
            name: "json-observations",
            reader: "collinear_io::from_json_str::<ObservationSet> + validate",
            ext: "json",
            run: |b| {
                let obs: ObservationSet = json(b)?;
                obs.validate()
            },
            seeds: seeds::observations_json,
            dictionary: JSON_WORDS,
            nests: &[],
        },
        Target {
            name: "json-target",
            reader: "collinear_io::from_json_str::<TargetField> + validate",
            ext: "json",
            run: |b| {
                let t: TargetField = json(b)?;
                let n = t.geometry.num_points();
                for id in [0, 1, n / 2, n.saturating_sub(1), n] {
                    let _ = t.geometry.point_in_board(id);
                }
                t.validate()
            },
            seeds: seeds::target_json,
            dictionary: JSON_WORDS,
            nests: &[],
        },
        Target {
            name: "json-calibration",
            reader: "collinear_io::from_json_str::<CalibrationResult> + CameraRecord::to_camera",
            ext: "json",
            run: |b| {
                let r: CalibrationResult = json(b)?;
                r.camera.to_camera().map(|_| ())
            },
            seeds: seeds::calibration_json,
            dictionary: JSON_WORDS,
            nests: &[],
        },
        Target {
            name: "json-rig",
            reader: "collinear_io::from_json_str::<RigResult>",
            ext: "json",
            run: |b| json::<RigResult>(b).map(|_| ()),
            seeds: seeds::rig_json,
            dictionary: JSON_WORDS,
            nests: &[],
        },
        Target {
            name: "json-truth",
            reader: "collinear_io::from_json_str::<SimulationTruth>",
            ext: "json",
            run: |b| json::<SimulationTruth>(b).map(|_| ()),
            seeds: seeds::truth_json,
            dictionary: JSON_WORDS,
            nests: &[],
        },
        Target {
            name: "csv-observations",
            reader: "collinear_io::parse_observation_csv",
            ext: "csv",
            run: |b| {
                outcome(collinear_io::parse_observation_csv(
                    &text(b),
                    Path::new("fuzz.csv"),
                    None,
                ))
            },
            seeds: seeds::observations_csv,
            dictionary: CSV_WORDS,
            nests: &[],
        },
        Target {
            name: "vnl-corners",
            reader: "collinear_io::parse_corners_vnl",
            ext: "vnl",
            run: |b| {
                let options = VnlOptions {
                    cols: 3,
                    rows: 2,
                    base_sigma_px: 0.5,
                    image_size: ImageSize {
                        width: 640,
                        height: 480,
                    },
                };
                outcome(collinear_io::parse_corners_vnl(
                    &text(b),
                    Path::new("corners.vnl"),
                    &options,
                ))
            },
            seeds: seeds::corners_vnl,
            dictionary: &["- - -", "# filename x y level\n", "#"],
            nests: &[],
        },
        Target {
            name: "pm-2d",
            reader: "collinear_io::parse_pm_2d_points",
            ext: "txt",
            run: |b| {
                outcome(collinear_io::parse_pm_2d_points(
                    &text(b),
                    Path::new("x-2dpts.txt"),
                ))
            },
            seeds: Vec::new,
            dictionary: PM_WORDS,
            nests: &[],
        },
        Target {
            name: "pm-3d",
            reader: "collinear_io::parse_pm_3d_points",
            ext: "txt",
            run: |b| {
                outcome(collinear_io::parse_pm_3d_points(
                    &text(b),
                    Path::new("x-3dpts.txt"),
                ))
            },
            seeds: Vec::new,
            dictionary: PM_WORDS,
            nests: &[],
        },
        Target {
            name: "pm-control",
            reader: "collinear_io::parse_control_points",
            ext: "txt",
            run: |b| {
                outcome(collinear_io::parse_control_points(
                    &text(b),
                    Path::new("ctrlpts.txt"),
                ))
            },
            seeds: Vec::new,
            dictionary: PM_WORDS,
            nests: &[],
        },
        Target {
            name: "pm-export",
            reader: "collinear_io::parse_pm_export",
            ext: "txt",
            run: |b| {
                outcome(collinear_io::parse_pm_export(
                    &text(b),
                    Path::new("x-pmexport.txt"),
                    None,
                ))
            },
            seeds: Vec::new,
            dictionary: PM_WORDS,
            nests: &[],
        },
        Target {
            name: "pm-report",
            reader: "collinear_io::parse_report_summary",
            ext: "txt",
            run: |b| {
                outcome(collinear_io::parse_report_summary(
                    &text(b),
                    Path::new("report.txt"),
                ))
            },
            seeds: Vec::new,
            dictionary: PM_WORDS,
            nests: &[],
        },
        Target {
            name: "target-spec",
            reader: "collinear_io::parse_target_spec + collinear_sim::board_target",
            ext: "txt",
            run: |b| {
                let (geometry, units) = collinear_io::parse_target_spec(&text(b))?;
                outcome(collinear_sim::board_target(&geometry, &units))
            },
            seeds: Vec::new,
            dictionary: SPEC_WORDS,
            nests: &[],
        },
        Target {
            name: "opencv-yaml",
            reader: "collinear_export::parse_opencv_yaml + OpenCvYaml::camera",
            ext: "yml",
            run: |b| {
                let yaml =
                    collinear_export::parse_opencv_yaml(&text(b)).map_err(|e| e.to_string())?;
                outcome(yaml.camera(None))
            },
            seeds: seeds::opencv_yaml,
            dictionary: YAML_WORDS,
            nests: YAML_NESTS,
        },
        Target {
            name: "opencv-points-yaml",
            reader: "collinear_export::parse_opencv_points (YAML subset reader)",
            ext: "yml",
            run: opencv_points,
            seeds: seeds::opencv_points_yaml,
            dictionary: YAML_WORDS,
            nests: YAML_NESTS,
        },
        Target {
            name: "opencv-points-xml",
            reader: "collinear_export::parse_opencv_points (XML subset reader)",
            ext: "xml",
            run: opencv_points,
            seeds: Vec::new,
            dictionary: XML_WORDS,
            nests: XML_NESTS,
        },
        Target {
            name: "mrcal",
            reader: "collinear_export::parse_mrcal_cameramodel",
            ext: "cameramodel",
            run: |b| outcome(collinear_export::parse_mrcal_cameramodel(&text(b))),
            seeds: seeds::mrcal,
            dictionary: PY_WORDS,
            nests: PY_NESTS,
        },
        Target {
            name: "basalt",
            reader: "collinear_export::parse_basalt_calibration",
            ext: "json",
            run: |b| outcome(collinear_export::parse_basalt_calibration(&text(b))),
            seeds: seeds::basalt,
            dictionary: &[
                "\"camera_type\":",
                "\"intrinsics\":",
                "\"resolution\":",
                "\"kb4\"",
                "\"ds\"",
                "\"eucm\"",
                "\"ucm\"",
                "\"pinhole\"",
            ],
            nests: &[],
        },
        Target {
            name: "colmap",
            reader: "collinear_export::parse_colmap_camera_line (each line)",
            ext: "txt",
            run: |b| {
                let text = text(b);
                let mut lines = text
                    .lines()
                    .filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
                let Some(first) = lines.next() else {
                    return Err("no camera line".into());
                };
                for line in std::iter::once(first).chain(lines) {
                    collinear_export::parse_colmap_camera_line(line).map_err(|e| e.to_string())?;
                }
                Ok(())
            },
            seeds: seeds::colmap,
            dictionary: COLMAP_WORDS,
            nests: &[],
        },
        Target {
            name: "camera-file",
            reader: "collinear_export::read_camera_file (any camera file compare accepts)",
            ext: "txt",
            run: |b| {
                let path = scratch_file(b, "txt")?;
                let out = outcome(collinear_export::read_camera_file(&path, None));
                let _ = std::fs::remove_file(&path);
                out
            },
            seeds: seeds::camera_files,
            dictionary: PY_WORDS,
            nests: PY_NESTS,
        },
        Target {
            name: "bal",
            reader: "collinear_solve::bal::parse_bal + BalProblem::to_problem",
            ext: "bal",
            run: |b| {
                let problem = collinear_solve::bal::parse_bal(Path::new("fuzz.bal"), &text(b))
                    .map_err(|e| e.to_string())?;
                outcome(problem.to_problem())
            },
            seeds: seeds::bal,
            dictionary: BAL_WORDS,
            nests: &[],
        },
        Target {
            name: "image-png",
            reader: "collinear_detect::load_gray (PNG; chunk CRCs recomputed first)",
            ext: "png",
            run: |b| image(&fix_png_crcs(b), "png"),
            seeds: || seeds::images(image::ImageFormat::Png),
            dictionary: IMAGE_WORDS,
            nests: &[],
        },
        Target {
            name: "image-jpeg",
            reader: "collinear_detect::load_gray (JPEG)",
            ext: "jpg",
            run: |b| image(b, "jpg"),
            seeds: || seeds::images(image::ImageFormat::Jpeg),
            dictionary: IMAGE_WORDS,
            nests: &[],
        },
        Target {
            name: "image-tiff",
            reader: "collinear_detect::load_gray (TIFF)",
            ext: "tif",
            run: |b| image(b, "tif"),
            seeds: || seeds::images(image::ImageFormat::Tiff),
            dictionary: IMAGE_WORDS,
            nests: &[],
        },
    ]
}

/// The target of this name.
pub fn by_name(name: &str) -> Option<Target> {
    all().into_iter().find(|t| t.name == name)
}

/// The text a reader sees: the bytes as UTF-8, invalid sequences replaced (the `read_*`
/// functions refuse invalid UTF-8 before parsing; replacing keeps the mutated text reachable).
fn text(bytes: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(bytes)
}

/// A reader's result as a target's: Ok or the error's message.
fn outcome<T, E: std::fmt::Display>(result: Result<T, E>) -> Result<(), String> {
    result.map(|_| ()).map_err(|e| e.to_string())
}

fn json<T: JsonDocument>(bytes: &[u8]) -> Result<T, String> {
    collinear_io::from_json_str(&text(bytes), Path::new("fuzz.json")).map_err(|e| e.to_string())
}

fn opencv_points(bytes: &[u8]) -> Result<(), String> {
    outcome(collinear_export::parse_opencv_points(&text(bytes), "image"))
}

fn image(bytes: &[u8], ext: &str) -> Result<(), String> {
    let path = scratch_file(bytes, ext)?;
    let out = outcome(collinear_detect::load_gray(&path));
    let _ = std::fs::remove_file(&path);
    out
}

/// The PNG with every chunk's CRC recomputed where the chunk structure holds, so that mutated
/// chunks reach the decoder instead of failing their checksum.
pub fn fix_png_crcs(bytes: &[u8]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    let mut at = 8;
    while at + 12 <= out.len() {
        let len = u32::from_be_bytes([out[at], out[at + 1], out[at + 2], out[at + 3]]) as usize;
        let Some(end) = (at + 8).checked_add(len).filter(|e| e + 4 <= out.len()) else {
            break;
        };
        let crc = crc32(&out[at + 4..end]);
        out[end..end + 4].copy_from_slice(&crc.to_be_bytes());
        at = end + 4;
    }
    out
}

/// CRC-32 (IEEE, as PNG uses it), bitwise.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// Writes `bytes` to a file of this process and thread under the system's temp folder, for
/// readers that take a path.
fn scratch_file(bytes: &[u8], ext: &str) -> Result<PathBuf, String> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    thread_local! {
        static SLOT: usize = NEXT.fetch_add(1, Ordering::Relaxed);
    }
    let dir = std::env::temp_dir().join(format!("collinear-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("harness: {}: {e}", dir.display()))?;
    let path = dir.join(format!("input-{}.{ext}", SLOT.with(|s| *s)));
    std::fs::write(&path, bytes).map_err(|e| format!("harness: {}: {e}", path.display()))?;
    Ok(path)
}

/// Removes this process's scratch folder (see the image and camera-file targets).
pub fn remove_scratch() {
    let dir = std::env::temp_dir().join(format!("collinear-fuzz-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(dir);
}

/// A camera for the writers, by model name and parameters (None when the camera is refused).
pub(crate) fn camera(model: &str, params: &[f64]) -> Option<Camera> {
    let size = ImageSize {
        width: 640,
        height: 480,
    };
    Camera::new(
        collinear_camera::LensModel::from_name(model).ok()?,
        params.to_vec(),
        size,
    )
    .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_crcs_are_recomputed() {
        assert_eq!(crc32(b"IEND"), 0xae42_6082);
        let png = &crate::seeds::images(image::ImageFormat::Png)[0];
        let mut broken = png.clone();
        let n = broken.len();
        broken[n - 1] ^= 0xff;
        assert_eq!(&fix_png_crcs(&broken), png);
    }
}
