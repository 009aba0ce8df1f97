//! mrcal's corner files (`corners.vnl`): one row per board corner, in board order (row-major,
//! x along the board's width), grouped by image:
//!
//! ```text
//! # filename x y level
//! frame000-cam0.png 1009.558 1190.205 1
//! frame000-cam0.png - - -
//! ```
//!
//! `x y` are pixels with mrcal's origin, the centre of the top-left pixel, as collinear's.
//! `level` is the decimation level the corner was found at: its weight is 2^-level, so its
//! standard deviation is `base_sigma_px * 2^level`. A `-` level (or coordinates) marks a corner
//! not seen; a negative level is one mrcal ignores. Every image has exactly cols x rows rows.
//! A leading byte-order mark is skipped. Names are whitespace-separated and unquoted, so
//! [`write_corners_vnl`] refuses a name that vnl cannot hold.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use collinear_camera::ImageSize;

use crate::text::{read_utf8, strip_bom};
use crate::{
    write_atomic, CameraInfo, ImageObservations, IoError, ObservationSet, PointObservation, Result,
    TargetGeometry,
};

/// How to read a `corners.vnl`.
#[derive(Clone, Debug)]
pub struct VnlOptions {
    /// Board size in corners (width, height).
    pub cols: u32,
    pub rows: u32,
    /// Standard deviation of a level-0 corner, pixels.
    pub base_sigma_px: f64,
    /// The image size of the camera that took every image (vnl files do not record it).
    pub image_size: ImageSize,
}

/// Parses a `corners.vnl` text; `origin` names the file in errors.
pub fn parse_corners_vnl(
    text: &str,
    origin: &Path,
    options: &VnlOptions,
) -> Result<ObservationSet> {
    let invalid = |line: usize, what: String| IoError::Invalid {
        path: origin.to_path_buf(),
        what: format!("line {line}: {what}"),
    };
    // The board's size limits, as for a chessboard target of that grid.
    let board = TargetGeometry::Chessboard {
        cols: options.cols,
        rows: options.rows,
        square: 1.0,
    };
    board
        .validate()
        .map_err(|e| invalid(0, format!("the board (--board): {e}")))?;
    let per_image = board.num_points() as usize;
    if !(options.base_sigma_px.is_finite() && options.base_sigma_px > 0.0) {
        return Err(invalid(0, "the base sigma must be finite and > 0".into()));
    }
    let mut images: Vec<ImageObservations> = Vec::new();
    let mut names: HashSet<String> = HashSet::new();
    let mut rows_in_current = 0usize;
    for (index, raw) in strip_bom(text).lines().enumerate() {
        let line = index + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fields: Vec<&str> = content.split_whitespace().collect();
        let [name, x, y, level] = fields[..] else {
            return Err(invalid(
                line,
                format!(
                    "expected 4 fields (filename x y level), found {}",
                    fields.len()
                ),
            ));
        };
        let starts_new =
            images.last().is_none_or(|i| i.name != name) || rows_in_current == per_image;
        if starts_new {
            if rows_in_current != per_image && !images.is_empty() {
                return Err(invalid(
                    line,
                    incomplete(
                        images.last().map(|i| i.name.as_str()),
                        rows_in_current,
                        per_image,
                    ),
                ));
            }
            if !names.insert(name.to_string()) {
                return Err(invalid(
                    line,
                    format!("image \"{name}\" appears twice; its rows must be consecutive"),
                ));
            }
            images.push(ImageObservations {
                name: name.to_string(),
                camera: 0,
                points: Vec::new(),
            });
            rows_in_current = 0;
        }
        let id = rows_in_current as u32;
        rows_in_current += 1;
        if [x, y, level].contains(&"-") {
            continue;
        }
        let number = |s: &str, what: &str| {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| invalid(line, format!("{what} \"{s}\" is not a finite number")))
        };
        let (u, v, level) = (number(x, "x")?, number(y, "y")?, number(level, "level")?);
        if level < 0.0 {
            continue;
        }
        let Some(image) = images.last_mut() else {
            continue;
        };
        let sigma_px = options.base_sigma_px * 2f64.powf(level);
        if !sigma_px.is_finite() {
            return Err(invalid(
                line,
                format!("level {level} makes a sigma of {} px x 2^{level}, which is not finite: a level is a decimation level, 0 for full resolution", options.base_sigma_px),
            ));
        }
        image.points.push(PointObservation {
            id,
            u,
            v,
            sigma_px: Some(sigma_px),
        });
    }
    if rows_in_current != per_image && !images.is_empty() {
        return Err(IoError::Invalid {
            path: origin.to_path_buf(),
            what: incomplete(
                images.last().map(|i| i.name.as_str()),
                rows_in_current,
                per_image,
            ),
        });
    }
    let set = ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: options.image_size,
        }],
        images,
    };
    set.validate().map_err(|what| IoError::Invalid {
        path: origin.to_path_buf(),
        what,
    })?;
    Ok(set)
}

fn incomplete(name: Option<&str>, found: usize, expected: usize) -> String {
    format!(
        "image \"{}\" has {found} corner rows but the board has {expected}; check --board (cols x rows)",
        name.unwrap_or("?")
    )
}

/// Reads a `corners.vnl` file.
pub fn read_corners_vnl(path: &Path, options: &VnlOptions) -> Result<ObservationSet> {
    parse_corners_vnl(&read_utf8(path)?, path, options)
}

/// Why vnl cannot hold this image name, if it cannot: vnl fields are separated by white
/// space, `#` starts a comment and `-` alone means "no value".
pub fn vnl_name_problem(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        Some("it is empty")
    } else if name.contains(|c: char| c.is_whitespace() || c.is_control()) {
        Some("it holds white space or a control character")
    } else if name.contains('#') {
        Some("it holds '#', which starts a vnl comment")
    } else if name == "-" {
        Some("'-' alone means \"no value\" in vnl")
    } else {
        None
    }
}

/// Writes [`corners_vnl_text`] to `path` whole or not at all, after checking that vnl can hold
/// every image name (see [`vnl_name_problem`]); the error names the image and suggests JSON.
pub fn write_corners_vnl(
    path: &Path,
    observations: &ObservationSet,
    cols: u32,
    rows: u32,
) -> Result<()> {
    for image in &observations.images {
        if let Some(why) = vnl_name_problem(&image.name) {
            return Err(IoError::Invalid {
                path: path.to_path_buf(),
                what: format!(
                    "image name {:?} cannot be written to a vnl file: {why}; rename the image or write JSON (--format json)",
                    image.name
                ),
            });
        }
    }
    write_atomic(path, corners_vnl_text(observations, cols, rows).as_bytes())
}

/// Writes observations as a `corners.vnl` for a `cols` x `rows` board: every corner of every
/// image in board order, `- - -` where it was not seen. Levels are written as 0 (mrcal reads
/// the weights only from them; collinear's sigmas have no exact level equivalent). Names are
/// written as they are: see [`write_corners_vnl`] for the checked file writer.
pub fn corners_vnl_text(observations: &ObservationSet, cols: u32, rows: u32) -> String {
    let mut out = String::from("# filename x y level\n");
    for image in &observations.images {
        let by_id: HashMap<u32, &PointObservation> =
            image.points.iter().map(|p| (p.id, p)).collect();
        for id in 0..cols.saturating_mul(rows) {
            match by_id.get(&id) {
                Some(p) => out.push_str(&format!("{} {:.4} {:.4} 0\n", image.name, p.u, p.v)),
                None => out.push_str(&format!("{} - - -\n", image.name)),
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> VnlOptions {
        VnlOptions {
            cols: 2,
            rows: 2,
            base_sigma_px: 0.5,
            image_size: ImageSize {
                width: 640,
                height: 480,
            },
        }
    }

    #[test]
    fn reads_levels_as_sigmas_and_skips_unseen_corners() {
        let text = "# filename x y level\na.png 1 2 0\na.png 3 4 1\na.png - - -\na.png 7 8 -1\nb.png 1 1 2\nb.png 2 2 0\nb.png 3 3 0\nb.png 4 4 0\n";
        let obs = parse_corners_vnl(text, Path::new("c.vnl"), &options()).unwrap();
        assert_eq!(obs.images.len(), 2);
        let a = &obs.images[0];
        assert_eq!(a.points.len(), 2);
        assert_eq!(
            (a.points[1].id, a.points[1].u, a.points[1].sigma_px),
            (1, 3.0, Some(1.0))
        );
        assert_eq!(obs.images[1].points[0].sigma_px, Some(2.0));
        // Round trip through the writer keeps every seen corner.
        let again = parse_corners_vnl(
            &corners_vnl_text(&obs, 2, 2),
            Path::new("w.vnl"),
            &options(),
        )
        .unwrap();
        assert_eq!(again.images[0].points.len(), 2);
        assert_eq!(again.images[1].points[3].u, 4.0);
    }

    #[test]
    fn malformed_files_name_the_line() {
        let short = "a.png 1 2 0\na.png 3 4 0\na.png 5 6 0\nb.png 1 1 0\n";
        let err = parse_corners_vnl(short, Path::new("c.vnl"), &options())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("line 4") && err.contains("has 3 corner rows"),
            "{err}"
        );
        let bad = "a.png 1 x 0\n";
        let err = parse_corners_vnl(bad, Path::new("c.vnl"), &options())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("c.vnl") && err.contains("line 1") && err.contains("\"x\""),
            "{err}"
        );
        let fields = "a.png 1 2\n";
        assert!(parse_corners_vnl(fields, Path::new("c.vnl"), &options())
            .unwrap_err()
            .to_string()
            .contains("4 fields"));
        let truncated = "a.png 1 2 0\n";
        assert!(parse_corners_vnl(truncated, Path::new("c.vnl"), &options()).is_err());
    }
}
