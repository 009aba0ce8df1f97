//! One entry point for every target kind, a parallel driver over image files and overlays.
//!
//! [`detect_target`] dispatches on the [`TargetGeometry`] of a [`TargetField`] to the detector of
//! that kind and returns its points with their ids: board ids
//! ([`TargetGeometry::point_in_board`]'s numbering) for planar boards, the listed points' ids for
//! dot fields.
//! [`detect_files`] loads and detects a list of files on all cores (rayon), one result per file
//! in input order, so one bad file never stops the others. [`draw_overlay`] draws what was found
//! for checking by eye.

use std::path::{Path, PathBuf};

use collinear_io::{ImageObservations, PointObservation, TargetField, TargetGeometry};
use image::{GrayImage, Rgb, RgbImage};
use nalgebra::Vector2;
use rayon::prelude::*;

use crate::{
    detect_aprilgrid, detect_asymmetric_circle_grid, detect_charuco, detect_chessboard,
    detect_circle_grid, detect_dot_field, load_gray, AprilGridOptions, AprilGridSpec,
    CharucoOptions, CharucoSpec, ChessboardOptions, CircleGridOptions, DetectError,
    DotFieldOptions, Result,
};

/// The points of a target found in one image: board point ids (increasing) and their pixels
/// (collinear's convention, (0, 0) the centre of the top-left pixel).
#[derive(Clone, Debug, PartialEq)]
pub struct TargetDetection {
    pub ids: Vec<u32>,
    pub pixels: Vec<Vector2<f64>>,
}

impl TargetDetection {
    /// The points as observations of image `name` by camera `camera`, with an optional a
    /// priori sigma (pixels).
    pub fn to_observations(
        &self,
        name: &str,
        camera: usize,
        sigma_px: Option<f64>,
    ) -> ImageObservations {
        ImageObservations {
            name: name.to_string(),
            camera,
            points: self
                .ids
                .iter()
                .zip(&self.pixels)
                .map(|(&id, p)| PointObservation {
                    id,
                    u: p.x,
                    v: p.y,
                    sigma_px,
                })
                .collect(),
        }
    }

    fn in_board_order(points: &[Vector2<f64>]) -> TargetDetection {
        TargetDetection {
            ids: (0..points.len() as u32).collect(),
            pixels: points.to_vec(),
        }
    }
}

/// Finds `target` in `image` with each detector's default options: planar boards by their
/// geometry, dot fields by their listed points and markers ([`detect_dot_field`]). `Ok(None)`:
/// no target (or, for coded targets and dot fields, too little of it) was found. Errors only for
/// bad input: an empty image, an impossible board or field, or a plain 3D field (no image
/// detector knows its look).
pub fn detect_target(image: &GrayImage, target: &TargetField) -> Result<Option<TargetDetection>> {
    let geometry = &target.geometry;
    match geometry {
        TargetGeometry::Chessboard { cols, rows, .. } => Ok(detect_chessboard(
            image,
            *cols,
            *rows,
            &ChessboardOptions::default(),
        )?
        .map(|d| TargetDetection::in_board_order(&d.corners))),
        TargetGeometry::CircleGrid { cols, rows, .. } => Ok(detect_circle_grid(
            image,
            *cols,
            *rows,
            &CircleGridOptions::default(),
        )?
        .map(|d| TargetDetection::in_board_order(&d.centres))),
        TargetGeometry::AsymmetricCircleGrid { cols, rows, .. } => {
            Ok(detect_asymmetric_circle_grid(
                image,
                *cols,
                *rows,
                &CircleGridOptions::default(),
            )?
            .map(|d| TargetDetection::in_board_order(&d.centres)))
        }
        TargetGeometry::AprilGrid {
            cols,
            rows,
            tag_size,
            spacing_ratio,
        } => {
            let spec = AprilGridSpec {
                cols: *cols,
                rows: *rows,
                tag_size: *tag_size,
                tag_spacing_ratio: *spacing_ratio,
                first_id: 0,
            };
            Ok(
                detect_aprilgrid(image, &spec, &AprilGridOptions::default())?.map(|d| {
                    let refined = d.corners.iter().filter(|c| c.refined);
                    TargetDetection {
                        ids: refined.clone().map(|c| c.id).collect(),
                        pixels: refined.map(|c| c.pixel).collect(),
                    }
                }),
            )
        }
        TargetGeometry::Charuco { .. } => {
            let spec = CharucoSpec::from_geometry(geometry)?;
            Ok(
                detect_charuco(image, &spec, &CharucoOptions::default())?.map(|d| {
                    TargetDetection {
                        ids: d.corners.iter().map(|c| c.id).collect(),
                        pixels: d.corners.iter().map(|c| c.pixel).collect(),
                    }
                }),
            )
        }
        TargetGeometry::DotField { .. } => Ok(detect_dot_field(
            image,
            target,
            &DotFieldOptions::default(),
        )?
        .map(|d| TargetDetection {
            ids: d.ids,
            pixels: d.pixels,
        })),
        TargetGeometry::Field3d => Err(DetectError::InvalidInput(
            "a 3D field without a described look is not detected from images; give a planar target (chessboard, circles, acircles, charuco, aprilgrid) or a dot field".into(),
        )),
    }
}

/// What [`detect_files`] found in one file that could be read.
#[derive(Clone, Debug, PartialEq)]
pub struct FileDetection {
    pub path: PathBuf,
    pub width: u32,
    pub height: u32,
    /// None: the image was read but shows no target.
    pub detection: Option<TargetDetection>,
    /// The overlay written for this image, if overlays were asked for.
    pub overlay: Option<PathBuf>,
}

/// Where [`detect_files`] writes the overlay of `image`: `DIR/<file stem>.overlay.png` (two
/// inputs with the same stem in different folders share one overlay; the later wins).
pub fn overlay_path(dir: &Path, image: &Path) -> PathBuf {
    let stem = image
        .file_stem()
        .map_or_else(|| "image".into(), |s| s.to_string_lossy().into_owned());
    dir.join(format!("{stem}.overlay.png"))
}

/// Loads and searches every file of `paths` for `target` ([`detect_target`]), in parallel (rayon's pool), and
/// returns one result per path in the same order: the error names the file (unreadable,
/// corrupt, zero-size, too large: see [`load_gray`]). With `overlay_dir`, an overlay
/// ([`draw_overlay`]) of every readable image is written there ([`overlay_path`]); the folder
/// must exist. `on_done` is called once per file as it finishes (from worker threads), e.g. to
/// advance a progress bar.
pub fn detect_files(
    paths: &[PathBuf],
    target: &TargetField,
    overlay_dir: Option<&Path>,
    on_done: &(dyn Fn() + Sync),
) -> Vec<Result<FileDetection>> {
    paths
        .par_iter()
        .map(|path| {
            let result = detect_file(path, target, overlay_dir);
            on_done();
            result
        })
        .collect()
}

fn detect_file(
    path: &Path,
    target: &TargetField,
    overlay_dir: Option<&Path>,
) -> Result<FileDetection> {
    let image = load_gray(path)?;
    let detection = detect_target(&image, target)?;
    let overlay = match overlay_dir {
        Some(dir) => {
            let out = overlay_path(dir, path);
            draw_overlay(&image, detection.as_ref())
                .save(&out)
                .map_err(|e| DetectError::Write {
                    path: out.clone(),
                    message: e.to_string(),
                })?;
            Some(out)
        }
        None => None,
    };
    Ok(FileDetection {
        path: path.to_path_buf(),
        width: image.width(),
        height: image.height(),
        detection,
        overlay,
    })
}

const GREEN: Rgb<u8> = Rgb([0, 230, 0]);
const RED: Rgb<u8> = Rgb([255, 40, 40]);
const YELLOW: Rgb<u8> = Rgb([255, 220, 0]);

/// The image in colour with the detection drawn on it: a line through the points in id order
/// (yellow: it shows the ordering and orientation, as OpenCV's drawChessboardCorners), a green
/// cross on each point and its id in red beside it. Without a detection, a red frame says "not
/// found".
pub fn draw_overlay(image: &GrayImage, detection: Option<&TargetDetection>) -> RgbImage {
    let mut out = RgbImage::from_fn(image.width(), image.height(), |x, y| {
        let g = image.get_pixel(x, y)[0];
        Rgb([g, g, g])
    });
    let Some(d) = detection else {
        let (w, h) = (f64::from(image.width()), f64::from(image.height()));
        let corners = [
            (1.0, 1.0),
            (w - 2.0, 1.0),
            (w - 2.0, h - 2.0),
            (1.0, h - 2.0),
        ];
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            draw_line(&mut out, a, b, RED);
        }
        return out;
    };
    // Digits 2 px per bitmap cell from 640 px wide images up, so ids stay readable.
    let scale = 1 + i64::from(image.width()) / 640;
    for pair in d.pixels.windows(2) {
        draw_line(
            &mut out,
            (pair[0].x, pair[0].y),
            (pair[1].x, pair[1].y),
            YELLOW,
        );
    }
    for (id, p) in d.ids.iter().zip(&d.pixels) {
        let (u, v) = (p.x.round() as i64, p.y.round() as i64);
        for k in -4..=4 {
            put(&mut out, u + k, v, GREEN);
            put(&mut out, u, v + k, GREEN);
        }
        draw_number(&mut out, u + 4, v + 3, *id, scale);
    }
    out
}

fn put(image: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    if x >= 0 && y >= 0 && x < i64::from(image.width()) && y < i64::from(image.height()) {
        image.put_pixel(x as u32, y as u32, colour);
    }
}

fn draw_line(image: &mut RgbImage, a: (f64, f64), b: (f64, f64), colour: Rgb<u8>) {
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().min(1e5) as i64;
    for s in 0..=steps.max(1) {
        let t = s as f64 / steps.max(1) as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        put(image, x.round() as i64, y.round() as i64, colour);
    }
}

/// Digits 0-9 as 3 x 5 bitmaps, one row per 3 bits (most significant bit left).
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

/// Writes `value` in red digits whose top-left is (x, y), each bitmap cell `scale` pixels.
fn draw_number(image: &mut RgbImage, x: i64, y: i64, value: u32, scale: i64) {
    for (k, ch) in value.to_string().bytes().enumerate() {
        let digit = &DIGITS[usize::from(ch - b'0')];
        for (row, bits) in digit.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                let (cx, cy) = (x + scale * (4 * k as i64 + col), y + scale * row as i64);
                for dy in 0..scale {
                    for dx in 0..scale {
                        put(image, cx + dx, cy + dy, RED);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_draws_points_ids_and_a_frame_when_nothing_was_found() {
        let image = GrayImage::from_pixel(60, 30, image::Luma([100]));
        let d = TargetDetection {
            ids: vec![0, 17],
            pixels: vec![Vector2::new(10.0, 10.0), Vector2::new(30.0, 20.0)],
        };
        let out = draw_overlay(&image, Some(&d));
        assert_eq!(out.get_pixel(10, 10), &GREEN);
        assert_eq!(out.get_pixel(10 + 3, 10), &GREEN);
        // "17": the 1's top-middle cell and the 7's top row, right of the second point.
        assert_eq!(out.get_pixel(34 + 1, 23), &RED);
        assert_eq!(out.get_pixel(38 + 2, 23), &RED);
        // The ordering line between the points.
        assert_eq!(out.get_pixel(20, 15), &YELLOW);
        assert_eq!(out.get_pixel(5, 25), &Rgb([100, 100, 100]));
        let none = draw_overlay(&image, None);
        assert_eq!(none.get_pixel(1, 1), &RED);
        assert_eq!(none.get_pixel(20, 15), &Rgb([100, 100, 100]));
    }

    #[test]
    fn a_3d_field_is_an_input_error_not_a_panic() {
        let image = GrayImage::from_pixel(8, 8, image::Luma([0]));
        let field = TargetField {
            units: "mm".into(),
            geometry: TargetGeometry::Field3d,
            points: Vec::new(),
            scale_bars: Vec::new(),
        };
        assert!(matches!(
            detect_target(&image, &field),
            Err(DetectError::InvalidInput(_))
        ));
    }
}
