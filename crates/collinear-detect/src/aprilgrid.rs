//! Kalibr AprilGrid detection: tag36h11 tags decoded by kornia-apriltag, corners refined in the
//! image by a saddle-point fit.
//!
//! # The board (Kalibr's convention, as yac's CSV files and Kalibr's `GridCalibrationTargetAprilgrid`)
//! - `cols x rows` tags of side `tag_size` (the black square, edge to edge, including a black
//!   border of [`AprilGridOptions::black_border_bits`] bits: Kalibr prints 2), separated by gaps of
//!   `tag_spacing_ratio * tag_size`. A small black square fills every gap crossing, including
//!   those outside the outer tags, so every tag corner is an X-junction.
//! - Board frame: x to the right and y *up* on the printed board, z out of the print towards the
//!   viewer. Tag `first_id + i` sits at column `i % cols`, row `i / cols`: tag `first_id` at the
//!   bottom left, ids increase along x, then along y.
//! - Tag `i`'s lower-left corner is at `(col * pitch, row * pitch, 0)`, `pitch = tag_size * (1 +
//!   tag_spacing_ratio)`; its corners are numbered counter-clockwise from there (as seen on the
//!   print): 0 = (x0, y0), 1 = (x0 + s, y0), 2 = (x0 + s, y0 + s), 3 = (x0, y0 + s).
//! - Point id `4 * i + corner` (`i = tag_id - first_id`): yac's `tag_id, corner_idx`, and the
//!   AprilTag C library's corner order `p[0..3]` of an upright tag (tag coordinates (-1, 1), (1, 1),
//!   (1, -1), (-1, -1) with the tag's y down), which Kalibr uses.
//!
//! Seen from the camera (z towards it) the board's x cross y points *towards* the camera, unlike
//! collinear's chessboard convention; the coordinates are Kalibr's so that files agree.
//!
//! # Method
//! 1. kornia-apriltag finds quads and decodes them against tag36h11 with a wide black border (a
//!    custom family: the code bits sit `black_border_bits` cells in from the quad's edge). It
//!    runs once per [`AprilGridOptions::decimations`] factor (coarse passes find large blurred
//!    tags, full resolution the small ones); the passes are merged per id. Ids outside the board
//!    are ignored; an id seen at two separate places is ambiguous and dropped.
//! 2. Each tag's corners come from the decoded homography (which carries the tag's rotation),
//!    converted from kornia's pixel convention ((0, 0) = top-left *corner* of the top-left pixel,
//!    as in the C library) to collinear's ((0, 0) = its centre): subtract 0.5.
//! 3. Refinement: each corner moves to the saddle of a quadratic fitted to the smoothed image
//!    (`saddle.rs`). Within the tag's black border and the gap's corner square the junction is
//!    point-symmetric, so the fit is unbiased whatever the perspective or blur; its disc stays
//!    inside that zone (0.7 of the border width or the gap, whichever is smaller). A corner whose
//!    fit fails (no saddle: a board printed without corner squares, occlusion, the image border)
//!    keeps the quad's estimate and is marked `refined: false`.
//!
//! Pixel coordinates follow collinear's convention: (0, 0) is the centre of the top-left pixel.

use std::sync::Arc;

use image::GrayImage;
use kornia_apriltag::family::{TagFamily, TagFamilyKind};
use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig};
use nalgebra::{Vector2, Vector3};

use crate::raster::Raster;
use crate::saddle::SaddleFit;
use crate::{DetectError, Result};

/// A Kalibr AprilGrid (see the module docs for the layout and the id convention).
#[derive(Clone, Debug, PartialEq)]
pub struct AprilGridSpec {
    /// Tags per row and per column.
    pub cols: u32,
    pub rows: u32,
    /// Side of a tag's black square, in the target's units (Kalibr: `tagSize`).
    pub tag_size: f64,
    /// Gap between tags as a fraction of `tag_size` (Kalibr: `tagSpacing`).
    pub tag_spacing_ratio: f64,
    /// The id of the bottom-left tag (0 on Kalibr's boards).
    pub first_id: u32,
}

impl Default for AprilGridSpec {
    /// Kalibr's example board: 6 x 6 tags of 0.088 m, spacing 0.3, ids from 0.
    fn default() -> Self {
        AprilGridSpec {
            cols: 6,
            rows: 6,
            tag_size: 0.088,
            tag_spacing_ratio: 0.3,
            first_id: 0,
        }
    }
}

impl AprilGridSpec {
    /// Number of points (4 per tag).
    pub fn num_points(&self) -> usize {
        4 * self.cols as usize * self.rows as usize
    }

    /// Board coordinates (z = 0) of point `id = 4 * (tag_id - first_id) + corner`, or None if the
    /// id is off the board.
    pub fn point_in_board(&self, id: u32) -> Option<Vector3<f64>> {
        self.geometry().point_in_board(id).map(Vector3::from)
    }

    /// The board as a target geometry (ids and coordinates are defined there, once).
    pub fn geometry(&self) -> collinear_io::TargetGeometry {
        collinear_io::TargetGeometry::AprilGrid {
            cols: self.cols,
            rows: self.rows,
            tag_size: self.tag_size,
            spacing_ratio: self.tag_spacing_ratio,
        }
    }

    fn check(&self) -> Result<()> {
        let tags = u64::from(self.cols) * u64::from(self.rows);
        if self.cols == 0
            || self.rows == 0
            || tags > 100_000
            || u64::from(self.first_id) + tags > 587
            || !(self.tag_size.is_finite() && self.tag_size > 0.0)
            || !(self.tag_spacing_ratio.is_finite() && self.tag_spacing_ratio > 0.0)
        {
            return Err(DetectError::InvalidInput(format!(
                "an AprilGrid needs at least 1 x 1 tags with ids within tag36h11's 587 (first_id + cols * rows <= 587), tag_size > 0 and tag_spacing_ratio > 0: {self:?}"
            )));
        }
        Ok(())
    }
}

/// How [`detect_aprilgrid`] searches and refines.
#[derive(Clone, Debug, PartialEq)]
pub struct AprilGridOptions {
    /// Decimation factors of the tag search passes (kornia-apriltag's `downscale_factor`), merged.
    pub decimations: Vec<usize>,
    /// Most bit errors accepted when decoding a tag (0..=2; tag36h11's codes are 11 apart).
    pub max_hamming: u8,
    /// Width of a tag's black border in code bits (Kalibr: 2; the AprilTag library's tags: 1).
    pub black_border_bits: u32,
    /// Gaussian smoothing (pixels) before the sub-pixel saddle fit.
    pub refine_smoothing_px: f64,
    /// The fewest decoded tags that make a detection.
    pub min_tags: usize,
    /// The smallest grey-level difference between the light gaps and the dark tag / corner
    /// square around a refined corner; a corner below it stays unrefined.
    pub min_contrast: f64,
}

impl Default for AprilGridOptions {
    fn default() -> Self {
        AprilGridOptions {
            decimations: vec![1, 2, 3],
            max_hamming: 2,
            black_border_bits: 2,
            refine_smoothing_px: 1.0,
            min_tags: 1,
            min_contrast: 10.0,
        }
    }
}

/// One tag corner found in the image.
#[derive(Clone, Debug, PartialEq)]
pub struct AprilGridCorner {
    /// Point id `4 * (tag_id - first_id) + corner`.
    pub id: u32,
    /// The decoded tag id.
    pub tag_id: u32,
    /// 0..4, counter-clockwise from the tag's lower-left corner (module docs).
    pub corner: u8,
    /// Pixel position, (0, 0) at the centre of the top-left pixel.
    pub pixel: Vector2<f64>,
    /// Whether the saddle fit succeeded; otherwise `pixel` is the quad fit's corner.
    pub refined: bool,
}

/// The tags of one AprilGrid seen in an image (all of the board or part of it).
#[derive(Clone, Debug, PartialEq)]
pub struct AprilGridDetection {
    pub spec: AprilGridSpec,
    /// The corners of every decoded tag, by increasing point id.
    pub corners: Vec<AprilGridCorner>,
    /// The decoded tag ids, increasing.
    pub tag_ids: Vec<u32>,
}

impl AprilGridDetection {
    /// The refined corners as observations of image `name` taken by camera `camera`, point ids
    /// `4 * (tag_id - first_id) + corner`, with an optional a priori sigma. Corners whose
    /// refinement failed are left out: their quad-fit position is not accurate enough.
    pub fn to_observations(
        &self,
        name: &str,
        camera: usize,
        sigma_px: Option<f64>,
    ) -> collinear_io::ImageObservations {
        collinear_io::ImageObservations {
            name: name.to_string(),
            camera,
            points: self
                .corners
                .iter()
                .filter(|c| c.refined)
                .map(|c| collinear_io::PointObservation {
                    id: c.id,
                    u: c.pixel.x,
                    v: c.pixel.y,
                    sigma_px,
                })
                .collect(),
        }
    }
}

/// tag36h11 with a black border `border` bits wide: the quad is `6 + 2 border` bits across and
/// the code bits sit `border - 1` cells further in than on the library's 1-bit-border tags.
fn tag36h11_with_border(border: u32) -> Result<TagFamily> {
    let mut family = TagFamily::tag36_h11()
        .map_err(|e| DetectError::InvalidInput(format!("kornia-apriltag tag36h11: {e}")))?;
    let shift = i8::try_from(border).unwrap_or(1) - 1;
    family.name = format!("tag36h11_border{border}");
    family.width_at_border = 6 + 2 * border as usize;
    family.total_width = family.width_at_border + 2;
    family.bit_x = family.bit_x.iter().map(|b| b + shift).collect();
    family.bit_y = family.bit_y.iter().map(|b| b + shift).collect();
    // The decoder's scratch holds total_width^2 values.
    family.sharpening_buffer =
        kornia_apriltag::decoder::SharpeningBuffer::new(family.total_width * family.total_width);
    Ok(family)
}

/// A decoded tag: id, corners 0..4 in collinear's pixel convention, quality.
struct Tag {
    id: u32,
    corners: [Vector2<f64>; 4],
    hamming: u8,
}

impl Tag {
    fn centre(&self) -> Vector2<f64> {
        self.corners.iter().sum::<Vector2<f64>>() / 4.0
    }
    fn side(&self) -> f64 {
        (0..4)
            .map(|k| (self.corners[(k + 1) % 4] - self.corners[k]).norm())
            .sum::<f64>()
            / 4.0
    }
}

fn decode_tags(image: &GrayImage, options: &AprilGridOptions) -> Result<Vec<Tag>> {
    let size = kornia_image::ImageSize {
        width: image.width() as usize,
        height: image.height() as usize,
    };
    let src = kornia_image::Image::<u8, 1>::new(size, image.as_raw().clone())
        .map_err(|e| DetectError::InvalidInput(format!("image for kornia-apriltag: {e}")))?;
    let mut family = tag36h11_with_border(options.black_border_bits)?;
    family
        .set_max_hamming(options.max_hamming)
        .map_err(|e| DetectError::InvalidInput(format!("max_hamming: {e}")))?;
    let kind = TagFamilyKind::Custom(Arc::new(family));
    let mut tags: Vec<Tag> = Vec::new();
    for &factor in &options.decimations {
        let mut config = DecodeTagsConfig::new(vec![kind.clone()])
            .map_err(|e| DetectError::InvalidInput(format!("kornia-apriltag config: {e}")))?;
        config.downscale_factor = factor;
        config.min_tag_width = (config.min_tag_width / factor.max(1)).max(3);
        let mut decoder = AprilTagDecoder::new(config, size)
            .map_err(|e| DetectError::InvalidInput(format!("kornia-apriltag: {e}")))?;
        let detections = decoder
            .decode(&src)
            .map_err(|e| DetectError::InvalidInput(format!("kornia-apriltag: {e}")))?;
        for d in detections {
            // The homography carries the decoded rotation (the quad's corners do not): corner k
            // is the C library's p[k], tag coordinates (-1, 1), (1, 1), (1, -1), (-1, -1).
            let mut corners = [Vector2::zeros(); 4];
            for (c, (tx, ty)) in
                corners
                    .iter_mut()
                    .zip([(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)])
            {
                let p = d.quad.homography_project(tx, ty);
                // kornia (like the C library) puts (0, 0) at the top-left pixel's corner.
                *c = Vector2::new(f64::from(p.x) - 0.5, f64::from(p.y) - 0.5);
            }
            if corners
                .iter()
                .any(|c| !(c.x.is_finite() && c.y.is_finite()))
            {
                continue;
            }
            let tag = Tag {
                id: u32::from(d.id),
                corners,
                hamming: d.hamming,
            };
            // The same tag from another pass: keep the earlier pass's (finer passes come first in
            // the default and fit quads to more pixels) unless this decode has fewer bit errors.
            let near = tags.iter().position(|t| {
                t.id == tag.id && (t.centre() - tag.centre()).norm() < 0.5 * t.side()
            });
            match near {
                Some(k) => {
                    if tag.hamming < tags[k].hamming {
                        tags[k] = tag;
                    }
                }
                None => tags.push(tag),
            }
        }
    }
    Ok(tags)
}

/// Finds the tags of the AprilGrid `grid` in `image` and refines their corners (see the module
/// docs for the board convention and the method). Partial views are fine: every decoded tag of
/// the board contributes its four corners. `Ok(None)`: fewer than
/// [`AprilGridOptions::min_tags`] tags of this board were found. Errors only for bad input (an
/// empty image, an impossible board or options).
pub fn detect_aprilgrid(
    image: &GrayImage,
    grid: &AprilGridSpec,
    options: &AprilGridOptions,
) -> Result<Option<AprilGridDetection>> {
    if image.width() == 0 || image.height() == 0 {
        return Err(DetectError::InvalidInput(format!(
            "the image is empty ({} x {} pixels); load a real image",
            image.width(),
            image.height()
        )));
    }
    grid.check()?;
    if options.decimations.is_empty()
        || options.decimations.iter().any(|&f| f == 0 || f > 8)
        || options.max_hamming > 2
        || !(1..=4).contains(&options.black_border_bits)
        || !(options.refine_smoothing_px.is_finite() && options.refine_smoothing_px >= 0.0)
        || !(options.min_contrast.is_finite() && options.min_contrast >= 0.0)
    {
        return Err(DetectError::InvalidInput(format!(
            "AprilGrid options need decimations in 1..=8, max_hamming <= 2, black_border_bits in 1..=4 and refine_smoothing_px >= 0, min_contrast >= 0: {options:?}"
        )));
    }
    // A tag needs some 10 x 10 pixels; smaller images hold none (and are not worth decoding).
    if image.width() < 12 || image.height() < 12 {
        return Ok(None);
    }
    let tags = decode_tags(image, options)?;
    let n_tags = grid.cols * grid.rows;
    let on_board = |t: &Tag| t.id >= grid.first_id && t.id - grid.first_id < n_tags;
    let mut board: Vec<&Tag> = tags.iter().filter(|t| on_board(t)).collect();
    // An id at two places (two identical boards, a false decode): neither can be trusted.
    let mut ids: Vec<u32> = board.iter().map(|t| t.id).collect();
    ids.sort_unstable();
    let repeated: Vec<u32> = ids
        .windows(2)
        .filter(|w| w[0] == w[1])
        .map(|w| w[0])
        .collect();
    board.retain(|t| !repeated.contains(&t.id));
    if board.len() < options.min_tags.max(1) {
        return Ok(None);
    }
    board.sort_by_key(|t| t.id);

    let smooth = Raster::from_gray(image).blurred(options.refine_smoothing_px);
    // The zone around a corner where the pattern is point-symmetric: the tag's black border and
    // the gap's corner square, as fractions of the tag side.
    let border_fraction =
        f64::from(options.black_border_bits) / f64::from(6 + 2 * options.black_border_bits);
    let zone = border_fraction.min(grid.tag_spacing_ratio);
    let mut corners = Vec::with_capacity(4 * board.len());
    for tag in &board {
        let side = tag.side();
        let wanted = (0.7 * zone * side).clamp(1.5, 15.0);
        for (k, start) in tag.corners.iter().enumerate() {
            let refined = refine_corner(&smooth, start, wanted, side)
                .filter(|p| is_tag_corner(&smooth, p, &tag.centre(), zone * side, options));
            let i = tag.id - grid.first_id;
            corners.push(AprilGridCorner {
                id: 4 * i + k as u32,
                tag_id: tag.id,
                corner: k as u8,
                pixel: refined.unwrap_or(*start),
                refined: refined.is_some(),
            });
        }
    }
    Ok(Some(AprilGridDetection {
        spec: grid.clone(),
        corners,
        tag_ids: board.iter().map(|t| t.id).collect(),
    }))
}

/// The saddle fit from the quad's corner: a first pass over the wanted disc (which may clamp at
/// the image border), then one over a disc that stays inside the image. None if either finds no
/// saddle or wanders off the corner.
fn refine_corner(
    image: &Raster,
    start: &Vector2<f64>,
    wanted: f64,
    side: f64,
) -> Option<Vector2<f64>> {
    // The quad fit is good to a pixel or so; a fit that runs further found something else.
    let max_shift = (0.08 * side).clamp(1.5, 3.0);
    let rough = SaddleFit::new(wanted)?.refine(image, *start, max_shift)?;
    let border = rough
        .x
        .min(rough.y)
        .min(image.width as f64 - 1.0 - rough.x)
        .min(image.height as f64 - 1.0 - rough.y);
    let radius = wanted.min(border);
    if radius < 1.5 {
        return None;
    }
    let p = SaddleFit::new(radius)?.refine(image, rough, 1.0)?;
    ((p - start).norm() <= max_shift).then_some(p)
}

/// Whether `p` looks like the corner of the tag centred at `centre`: half-way out in the
/// symmetric zone (`zone_px`), the diagonal towards the tag centre (inside the tag's black border)
/// and away from it (the gap's corner square) are dark, the two directions across it (the
/// white gaps) light. Rejects a fit that slid onto another junction (a code bit's, a square's
/// far corner).
fn is_tag_corner(
    image: &Raster,
    p: &Vector2<f64>,
    centre: &Vector2<f64>,
    zone_px: f64,
    options: &AprilGridOptions,
) -> bool {
    let d = centre - p;
    let len = d.norm();
    if len < 1.0 {
        return false;
    }
    let r = (0.5 * zone_px).max(1.0);
    let d = d * (r / len);
    let n = Vector2::new(-d.y, d.x);
    let at = |q: Vector2<f64>| image.sample(q.x, q.y);
    let dark = at(p + d).max(at(p - d));
    let light = at(p + n).min(at(p - n));
    light - dark >= options.min_contrast
}
