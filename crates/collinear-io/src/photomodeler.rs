//! PhotoModeler text exports and DBAT control-point files, as the Damped Bundle Adjustment
//! Toolbox (DBAT) reads them, and the headline numbers of PhotoModeler and DBAT reports.
//!
//! - `*-2dpts.txt` (PhotoModeler "2D points" table, CSV): `Object Point ID, Photo #, X (pixels),
//!   Y (pixels), ...`; photos numbered from 1. [`read_pm_2d_points`].
//! - `*-3dpts.txt` (PhotoModeler "3D points" table, CSV with quoted photo lists): `Id, Name,
//!   Photos (used), X, Y, Z, X Precision, Y Precision, Z Precision, ...`; a precision of `fixed`
//!   marks a point held fixed. [`read_pm_3d_points`].
//! - `*-pmexport.txt` (PhotoModeler's DBAT export): project name, image size, the camera (c,
//!   x0, y0, format width and height in mm, K1 K2 K3 P1 P2), per photo its file name, exterior
//!   orientation and camera, then object points and image marks with their sigmas.
//!   [`read_pm_export`].
//! - DBAT control points (`ref/ctrlpts-*.txt`): `id, name, X, Y, Z[, sX, sY, sZ]`, `#` comments;
//!   without sigmas the points are fixed. [`read_control_points`].
//! - Reports: [`read_report_summary`] takes sigma0 and every `Value:` / `Deviation:` pair of a
//!   DBAT result file or a PhotoModeler status report.
//!
//! Pixel coordinates: PhotoModeler's origin is the centre of the top-left pixel, as
//! collinear's (DBAT adds 0.5 px when it hands PhotoModeler marks to PhotoScan, whose origin is
//! the image corner), so `u = x - PM_PIXEL_OFFSET` with [`PM_PIXEL_OFFSET`] = 0. DBAT scales
//! these coordinates by the pixel size, so the camera's x0, y0 are in mm from that origin, y
//! down (see [`PmCamera`]); reproducing DBAT's self-calibration to its printed digits confirms
//! the convention (crates/collinear-network, tests/prague2016.rs).
//! Every error names the file and the line; a file that ends inside a record or section is
//! reported as [`IoError::Truncated`]. A leading byte-order mark is skipped. In 3D tables and
//! control files a point id listed again at other coordinates is refused (an adjustment could
//! keep only one), at the same coordinates kept as listed. An export's object points are
//! PhotoModeler's estimates and kept as listed, repeats included (its control points come
//! twice; riva2014's net5 has point 6 at two places), as are marks of points it does not list
//! (hamburg2017's `camcal_exom`); a photo whose marks all lie outside the image is refused.

use std::collections::HashMap;
use std::path::Path;

use collinear_camera::ImageSize;

use crate::text::{read_bytes, strip_bom};
use crate::{IoError, Result, MAX_IMAGE_SIDE};

/// collinear pixel = PhotoModeler pixel - `PM_PIXEL_OFFSET` (both origins are the centre of
/// the top-left pixel; the constant names the convention where it is used).
pub const PM_PIXEL_OFFSET: f64 = 0.0;

/// One image measurement of a PhotoModeler 2D-point table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PmMark {
    /// Object point id.
    pub id: u32,
    /// Photo index, 0-based (the file's `Photo #` minus one, or the export's photo index).
    pub photo: usize,
    /// PhotoModeler pixel coordinates (origin at the centre of the top-left pixel, y down).
    pub x_px: f64,
    pub y_px: f64,
    /// A priori standard deviation of x and y, pixels (the export states it, or writes 0 for
    /// "not stated", read as `None`; the 2D table never states it).
    pub sigma_px: Option<f64>,
}

/// One object point of a PhotoModeler 3D-point table, export, or DBAT control file.
#[derive(Clone, Debug, PartialEq)]
pub struct PmPoint {
    pub id: u32,
    /// Name or label (empty when the file has none).
    pub name: String,
    /// Coordinates in project units.
    pub xyz: [f64; 3],
    /// Standard deviations in project units; `None` when the file says `fixed` or gives none.
    pub sigma: Option<[f64; 3]>,
}

/// The camera of a PhotoModeler export, in PhotoModeler's (and DBAT's) convention: image
/// coordinates in mm, pixel coordinates times the pixel size, x right, y down; the correction
/// model is applied to *measured* coordinates (the inverse of collinear's distorting direction):
///
/// ```text
/// x̄ = x_mm - x0, ȳ = y_mm - y0, r² = x̄² + ȳ²
/// x_ideal = x̄ + x̄ (K1 r² + K2 r⁴ + K3 r⁶) + P1 (r² + 2 x̄²) + 2 P2 x̄ ȳ
/// y_ideal = ȳ + ȳ (K1 r² + K2 r⁴ + K3 r⁶) + 2 P1 x̄ ȳ + P2 (r² + 2 ȳ²)
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct PmCamera {
    /// Principal distance, mm.
    pub c_mm: f64,
    /// Principal point, mm from the centre of the top-left pixel (x right, y down).
    pub x0_mm: f64,
    pub y0_mm: f64,
    /// Format (sensor) width and height, mm.
    pub format_mm: [f64; 2],
    /// Radial K1 (mm^-2), K2 (mm^-4), K3 (mm^-6).
    pub k: [f64; 3],
    /// Decentering P1, P2 (mm^-1).
    pub p: [f64; 2],
    /// Image size, pixels.
    pub image_size: ImageSize,
}

impl PmCamera {
    /// Pixel width and height, mm.
    pub fn pixel_size_mm(&self) -> [f64; 2] {
        [
            self.format_mm[0] / f64::from(self.image_size.width),
            self.format_mm[1] / f64::from(self.image_size.height),
        ]
    }
}

/// One photo of a PhotoModeler export.
#[derive(Clone, Debug, PartialEq)]
pub struct PmPhoto {
    /// 0-based photo index.
    pub index: usize,
    /// Image path as written (for example `data/prague2016/cam/images/P8250021.JPG`).
    pub path: String,
    /// The exterior orientation line: camera centre X, Y, Z (project units) and three angles
    /// in degrees, in the file's order.
    pub exterior: [f64; 6],
    /// Their standard deviations.
    pub exterior_sigma: [f64; 6],
}

impl PmPhoto {
    /// The image's file name: its path without folders (`/` or `\\` separated).
    pub fn file_name(&self) -> &str {
        self.path.rsplit(['/', '\\']).next().unwrap_or(&self.path)
    }
}

/// A PhotoModeler export (`*-pmexport.txt`).
#[derive(Clone, Debug, PartialEq)]
pub struct PmExport {
    pub project_name: String,
    pub camera: PmCamera,
    /// Standard deviations of the camera line's ten values, same order.
    pub camera_sigma: [f64; 10],
    pub photos: Vec<PmPhoto>,
    pub points: Vec<PmPoint>,
    pub marks: Vec<PmMark>,
}

/// Sigma0 and the named values with deviations of a DBAT or PhotoModeler report.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ReportSummary {
    /// DBAT's `Sigma0:` or PhotoModeler's `Last Error:` (dimensionless, relative to the a
    /// priori image sigma).
    pub sigma0: Option<f64>,
    /// DBAT's `Sigma0 (pixels):`.
    pub sigma0_px: Option<f64>,
    /// Every `Value:` with the heading line above it (e.g. `Camera Constant`, `K1 - radial
    /// distortion 1`, `Omega`), the number and the following `Deviation:` when present, in file
    /// order. Units as printed (mm for DBAT's camera).
    pub values: Vec<ReportValue>,
}

/// One `Value:` entry of a report.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportValue {
    /// The heading line, trimmed, without a trailing `:`.
    pub name: String,
    pub value: f64,
    pub deviation: Option<f64>,
}

impl ReportSummary {
    /// The first value whose heading starts with `prefix` (e.g. `"K1"`, `"Camera Constant"`).
    pub fn value(&self, prefix: &str) -> Option<&ReportValue> {
        self.values.iter().find(|v| v.name.starts_with(prefix))
    }
}

fn invalid(path: &Path, line: usize, what: impl Into<String>) -> IoError {
    IoError::Invalid {
        path: path.to_path_buf(),
        what: format!("line {line}: {}", what.into()),
    }
}

/// The file's text: UTF-8 when it is valid UTF-8, else Latin-1 (ISO 8859-1), which maps every
/// byte to one character and so loses nothing. PhotoModeler on Windows writes file names in
/// the ANSI code page (hamburg2017's `camcal_exom` export has an `é` as the byte 0xE9); the
/// numbers are ASCII either way.
fn read_text(path: &Path) -> Result<String> {
    Ok(decode_text(read_bytes(path)?))
}

/// UTF-8, else Latin-1 (see [`read_text`]).
fn decode_text(bytes: Vec<u8>) -> String {
    match String::from_utf8(bytes) {
        Ok(text) => text,
        Err(e) => e.into_bytes().iter().map(|&b| char::from(b)).collect(),
    }
}

/// The error for a record of `line` that lacks fields: [`IoError::Truncated`] when it is the
/// file's last, where a cut-short file ends, else [`IoError::Invalid`].
fn short_record(path: &Path, line: usize, last: bool, what: String) -> IoError {
    if last {
        IoError::Truncated {
            path: path.to_path_buf(),
            line,
            what,
        }
    } else {
        invalid(path, line, what)
    }
}

/// Splits one CSV line (RFC 4180 quoting, see [`crate::csv_text`]); every field is trimmed,
/// PhotoModeler pads its quoted names with spaces.
fn split_csv(path: &Path, line: usize, text: &str) -> Result<Vec<String>> {
    let cells = crate::csv_text::cells(text, line).map_err(|(l, what)| invalid(path, l, what))?;
    Ok(cells.into_iter().map(|c| c.trim().to_string()).collect())
}

/// Refuses a point id seen before in the file at other coordinates (`seen` maps ids to their
/// first line and coordinates); the same coordinates again are a repeat, not a contradiction.
fn check_unique(
    path: &Path,
    seen: &mut HashMap<u32, (usize, [f64; 3])>,
    line: usize,
    point: &PmPoint,
) -> Result<()> {
    match seen.get(&point.id) {
        Some(&(first, xyz)) if xyz != point.xyz => Err(invalid(
            path,
            line,
            format!(
                "point {} is at {:?} here but at {:?} on line {first}; keep one of the two",
                point.id, point.xyz, xyz
            ),
        )),
        Some(_) => Ok(()),
        None => {
            seen.insert(point.id, (line, point.xyz));
            Ok(())
        }
    }
}

fn number(path: &Path, line: usize, what: &str, text: &str) -> Result<f64> {
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| {
            invalid(
                path,
                line,
                format!("{what}: expected a number, found {text:?}"),
            )
        })
}

fn integer(path: &Path, line: usize, what: &str, text: &str) -> Result<u32> {
    text.trim().parse::<u32>().map_err(|_| {
        invalid(
            path,
            line,
            format!("{what}: expected a non-negative integer, found {text:?}"),
        )
    })
}

/// The data rows of a PhotoModeler CSV table: the rows after the header row that starts with
/// `first_column`, with their 1-based line numbers. Blank lines are skipped.
fn table_rows<'a>(path: &Path, text: &'a str, first_column: &str) -> Result<Vec<(usize, &'a str)>> {
    Ok(table(path, text, first_column)?.1)
}

/// The header row (split into its column names, with its line number) and the data rows of a
/// PhotoModeler CSV table (see [`table_rows`]).
#[allow(clippy::type_complexity)]
fn table<'a>(
    path: &Path,
    text: &'a str,
    first_column: &str,
) -> Result<((usize, Vec<String>), Vec<(usize, &'a str)>)> {
    let mut lines = text.lines().enumerate();
    let (header_index, header) = lines
        .by_ref()
        .find(|(_, l)| l.trim_start().starts_with(first_column))
        .ok_or_else(|| {
            invalid(
                path,
                0,
                format!(
                    "no header row starting with \"{first_column}\": is this a PhotoModeler \
                     table export of the right kind?"
                ),
            )
        })?;
    let rows = lines
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, l))
        .collect();
    let header_line = header_index + 1;
    Ok(((header_line, split_csv(path, header_line, header)?), rows))
}

/// Parses a PhotoModeler 2D-point table; `origin` names the file in errors.
pub fn parse_pm_2d_points(text: &str, origin: &Path) -> Result<Vec<PmMark>> {
    let mut marks = Vec::new();
    let rows = table_rows(origin, strip_bom(text), "Object Point ID")?;
    let last = rows.last().map_or(0, |r| r.0);
    for (line, row) in rows {
        let f = split_csv(origin, line, row)?;
        if f.len() < 4 {
            return Err(short_record(
                origin,
                line,
                line == last,
                format!(
                    "expected at least 4 fields (id, photo, x, y), found {}",
                    f.len()
                ),
            ));
        }
        let photo = integer(origin, line, "Photo #", &f[1])?;
        if photo == 0 {
            return Err(invalid(origin, line, "Photo # must start at 1"));
        }
        marks.push(PmMark {
            id: integer(origin, line, "Object Point ID", &f[0])?,
            photo: photo as usize - 1,
            x_px: number(origin, line, "X (pixels)", &f[2])?,
            y_px: number(origin, line, "Y (pixels)", &f[3])?,
            sigma_px: None,
        });
    }
    Ok(marks)
}

/// Reads a PhotoModeler 2D-point table (`*-2dpts.txt`).
pub fn read_pm_2d_points(path: impl AsRef<Path>) -> Result<Vec<PmMark>> {
    let path = path.as_ref();
    parse_pm_2d_points(&read_text(path)?, path)
}

fn precision(path: &Path, line: usize, fields: &[String]) -> Result<Option<[f64; 3]>> {
    if fields.iter().all(|f| f.eq_ignore_ascii_case("fixed")) {
        return Ok(None);
    }
    let mut s = [0.0; 3];
    for (k, f) in fields.iter().enumerate() {
        s[k] = number(path, line, "precision", f)?;
        if s[k] <= 0.0 {
            return Err(invalid(
                path,
                line,
                format!("precision {} must be > 0", s[k]),
            ));
        }
    }
    Ok(Some(s))
}

/// Parses a PhotoModeler 3D-point table; `origin` names the file in errors. The columns are
/// found by their header names (`Id`, `Name`, `X (project units)` or `X`, ..., `X Precision`,
/// ...), because PhotoModeler orders them differently in its point and smart-point tables.
pub fn parse_pm_3d_points(text: &str, origin: &Path) -> Result<Vec<PmPoint>> {
    let ((header_line, header), rows) = table(origin, strip_bom(text), "Id,")?;
    let column = |names: &[&str]| {
        header
            .iter()
            .position(|h| names.iter().any(|n| h.eq_ignore_ascii_case(n)))
            .ok_or_else(|| {
                invalid(
                    origin,
                    header_line,
                    format!("the header has no column {:?}", names[0]),
                )
            })
    };
    let id_col = column(&["Id"])?;
    let name_col = column(&["Name"]).ok();
    let mut xyz_cols = [0; 3];
    let mut sigma_cols = [0; 3];
    for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
        xyz_cols[k] = column(&[&format!("{axis} (project units)"), axis])?;
        sigma_cols[k] = column(&[&format!("{axis} Precision")])?;
    }
    let needed = 1 + xyz_cols
        .iter()
        .chain(&sigma_cols)
        .chain([&id_col])
        .max()
        .unwrap_or(&0);
    let mut points = Vec::new();
    let mut seen = HashMap::new();
    let last = rows.last().map_or(0, |r| r.0);
    for (line, row) in rows {
        let f = split_csv(origin, line, row)?;
        if f.len() < needed {
            return Err(short_record(
                origin,
                line,
                line == last,
                format!(
                    "expected at least {needed} fields (up to the coordinates and their \
                     precisions), found {}",
                    f.len()
                ),
            ));
        }
        let mut xyz = [0.0; 3];
        for k in 0..3 {
            xyz[k] = number(origin, line, "coordinate", &f[xyz_cols[k]])?;
        }
        let sigma_fields: Vec<String> = sigma_cols.iter().map(|&c| f[c].clone()).collect();
        let point = PmPoint {
            id: integer(origin, line, "Id", &f[id_col])?,
            name: name_col.map(|c| f[c].clone()).unwrap_or_default(),
            xyz,
            sigma: precision(origin, line, &sigma_fields)?,
        };
        check_unique(origin, &mut seen, line, &point)?;
        points.push(point);
    }
    Ok(points)
}

/// Reads a PhotoModeler 3D-point table (`*-3dpts.txt`).
pub fn read_pm_3d_points(path: impl AsRef<Path>) -> Result<Vec<PmPoint>> {
    let path = path.as_ref();
    parse_pm_3d_points(&read_text(path)?, path)
}

/// Parses a DBAT control-point file (`id, name, X, Y, Z[, sX, sY, sZ]`, `#` comments).
pub fn parse_control_points(text: &str, origin: &Path) -> Result<Vec<PmPoint>> {
    let mut points = Vec::new();
    let mut seen = HashMap::new();
    let rows: Vec<(usize, &str)> = strip_bom(text)
        .lines()
        .enumerate()
        .map(|(i, raw)| (i + 1, raw.split('#').next().unwrap_or("").trim()))
        .filter(|(_, content)| !content.is_empty())
        .collect();
    let last = rows.last().map_or(0, |r| r.0);
    for (line, content) in rows {
        let f = split_csv(origin, line, content)?;
        if f.len() != 5 && f.len() != 8 {
            return Err(short_record(
                origin,
                line,
                line == last && f.len() < 8,
                format!(
                    "expected 5 fields (id, name, X, Y, Z) or 8 (with sX, sY, sZ), found {}",
                    f.len()
                ),
            ));
        }
        let mut xyz = [0.0; 3];
        for k in 0..3 {
            xyz[k] = number(origin, line, "coordinate", &f[2 + k])?;
        }
        let sigma = if f.len() == 8 {
            precision(origin, line, &f[5..8])?
        } else {
            None
        };
        let point = PmPoint {
            id: integer(origin, line, "id", &f[0])?,
            name: f[1].clone(),
            xyz,
            sigma,
        };
        check_unique(origin, &mut seen, line, &point)?;
        points.push(point);
    }
    if points.is_empty() {
        return Err(invalid(origin, 0, "no control points in the file"));
    }
    Ok(points)
}

/// Reads a DBAT control-point file.
pub fn read_control_points(path: impl AsRef<Path>) -> Result<Vec<PmPoint>> {
    let path = path.as_ref();
    parse_control_points(&read_text(path)?, path)
}

/// The numbers of a whitespace-separated line, or `None` when a token is not a number.
fn numbers(line: &str) -> Option<Vec<f64>> {
    line.split_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect()
}

struct Lines<'a> {
    items: Vec<(usize, &'a str)>,
    next: usize,
}

impl<'a> Lines<'a> {
    fn peek(&self) -> Option<(usize, &'a str)> {
        self.items.get(self.next).copied()
    }
    /// Whether `line` is the file's last non-blank line.
    fn is_last(&self, line: usize) -> bool {
        self.items.last().is_some_and(|l| l.0 == line)
    }
    fn take(&mut self, path: &Path, what: &str) -> Result<(usize, &'a str)> {
        let item = self.peek().ok_or_else(|| IoError::Truncated {
            path: path.to_path_buf(),
            line: self.items.last().map_or(0, |l| l.0),
            what: format!("the file ends before {what}"),
        })?;
        self.next += 1;
        Ok(item)
    }
    fn numbers(&mut self, path: &Path, what: &str, count: usize) -> Result<Vec<f64>> {
        let (line, text) = self.take(path, what)?;
        match numbers(text) {
            Some(v) if v.len() == count => Ok(v),
            found => {
                let short = found.is_some_and(|v| v.len() < count);
                Err(short_record(
                    path,
                    line,
                    short && self.is_last(line),
                    format!("{what}: expected {count} numbers, found {text:?}"),
                ))
            }
        }
    }
}

fn camera_from(values: &[f64], width: f64, height: f64) -> PmCamera {
    PmCamera {
        c_mm: values[0],
        x0_mm: values[1],
        y0_mm: values[2],
        format_mm: [values[3], values[4]],
        k: [values[5], values[6], values[7]],
        p: [values[8], values[9]],
        image_size: ImageSize {
            width: width as u32,
            height: height as u32,
        },
    }
}

fn image_size_from(path: &Path, line: usize, w: f64, h: f64) -> Result<(f64, f64)> {
    let ok = |v: f64| v >= 1.0 && v.fract() == 0.0 && v <= f64::from(MAX_IMAGE_SIDE);
    if ok(w) && ok(h) {
        Ok((w, h))
    } else {
        Err(invalid(
            path,
            line,
            format!(
                "image size {w} x {h} is not two whole numbers from 1 to {MAX_IMAGE_SIDE} pixels"
            ),
        ))
    }
}

/// Parses a PhotoModeler DBAT export; `origin` names the file in errors. `image_size` is used
/// only when the file's image-size line lacks the width and height (else it is an error).
///
/// Layout (line by line): project name; `? ? width height` (or only `? ?`); a line of 9 numbers (PhotoModeler's
/// processing settings, not used); the camera (10 numbers, see [`PmCamera`]) and its sigmas;
/// then per photo `index path`, `index X Y Z a1 a2 a3`, `index` and six sigmas, `index` and
/// the photo's camera and its sigmas; then object points `id X Y Z sX sY sZ`, marks
/// `photo id x y sx sy`, and trailing integer lists (`feature photo id` and `photo id`: which
/// points and marks PhotoModeler used), which are checked for form only.
pub fn parse_pm_export(
    text: &str,
    origin: &Path,
    image_size: Option<ImageSize>,
) -> Result<PmExport> {
    let mut lines = Lines {
        items: strip_bom(text)
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty())
            .collect(),
        next: 0,
    };
    let project_name = lines.take(origin, "the project name")?.1.to_string();
    let (size_line, size_text) = lines.take(origin, "the image-size line")?;
    let (width, height) = match numbers(size_text).as_deref() {
        Some([_, _, w, h]) => image_size_from(origin, size_line, *w, *h)?,
        // Some PhotoModeler versions write only the first two numbers (hamburg2017's
        // C5_reduced: "0.000500 20"); the size must then come from the caller.
        Some([_, _]) => match image_size {
            Some(size) => image_size_from(
                origin,
                size_line,
                f64::from(size.width),
                f64::from(size.height),
            )?,
            None => {
                return Err(invalid(
                    origin,
                    size_line,
                    format!(
                        "the image-size line {size_text:?} gives no width and height; give the \
                         image size (collinear calibrate --image-size WxH)"
                    ),
                ))
            }
        },
        _ => {
            return Err(invalid(
                origin,
                size_line,
                format!(
                    "the image-size line: expected 4 numbers (`? ? width height`) or 2, found \
                     {size_text:?}"
                ),
            ))
        }
    };
    lines.numbers(origin, "the settings line", 9)?;
    let camera = camera_from(
        &lines.numbers(origin, "the camera line", 10)?,
        width,
        height,
    );
    let sig = lines.numbers(origin, "the camera sigma line", 10)?;
    let mut camera_sigma = [0.0; 10];
    camera_sigma.copy_from_slice(&sig);

    let mut photos = Vec::new();
    while let Some((line, text)) = lines.peek() {
        // `index path`; the path may hold spaces (hamburg2017's `jpeg denoisées` folder).
        let (first, path) = text.split_once(char::is_whitespace).unwrap_or((text, ""));
        let path = path.trim();
        let is_photo = !path.is_empty() && numbers(path).is_none();
        if !is_photo {
            break;
        }
        lines.next += 1;
        let index = integer(origin, line, "photo index", first)? as usize;
        if index != photos.len() {
            return Err(invalid(
                origin,
                line,
                format!(
                    "photo index {index} out of order (expected {})",
                    photos.len()
                ),
            ));
        }
        let eo = lines.numbers(origin, "the exterior orientation", 7)?;
        let eo_sigma = lines.numbers(origin, "the exterior orientation sigmas", 7)?;
        lines.numbers(origin, "the photo's camera", 11)?;
        lines.numbers(origin, "the photo's camera sigmas", 11)?;
        let mut exterior = [0.0; 6];
        let mut exterior_sigma = [0.0; 6];
        exterior.copy_from_slice(&eo[1..]);
        exterior_sigma.copy_from_slice(&eo_sigma[1..]);
        photos.push(PmPhoto {
            index,
            path: path.to_string(),
            exterior,
            exterior_sigma,
        });
    }
    if photos.is_empty() {
        let line = lines.peek().map_or(0, |l| l.0);
        return Err(invalid(origin, line, "expected a photo line `index path`"));
    }

    let mut points = Vec::new();
    let mut marks = Vec::new();
    while let Some((line, text)) = lines.peek() {
        lines.next += 1;
        let last = lines.is_last(line);
        let v = numbers(text)
            .ok_or_else(|| invalid(origin, line, format!("expected numbers, found {text:?}")))?;
        let as_index = |x: f64, what: &str| {
            if x >= 0.0 && x.fract() == 0.0 && x < f64::from(u32::MAX) {
                Ok(x as u32)
            } else {
                Err(invalid(
                    origin,
                    line,
                    format!("{what} {x} is not a non-negative integer"),
                ))
            }
        };
        match v.len() {
            7 if marks.is_empty() => points.push(PmPoint {
                id: as_index(v[0], "point id")?,
                name: String::new(),
                xyz: [v[1], v[2], v[3]],
                sigma: Some([v[4], v[5], v[6]]),
            }),
            6 => {
                let photo = as_index(v[0], "photo index")? as usize;
                if photo >= photos.len() {
                    return Err(invalid(
                        origin,
                        line,
                        format!("mark names photo {photo} but only {} photos", photos.len()),
                    ));
                }
                if v[4] < 0.0 || v[5] < 0.0 || (v[4] == 0.0) != (v[5] == 0.0) {
                    return Err(invalid(
                        origin,
                        line,
                        "mark sigmas must both be > 0, or both 0 (not stated)",
                    ));
                }
                marks.push(PmMark {
                    id: as_index(v[1], "point id")?,
                    photo,
                    x_px: v[2],
                    y_px: v[3],
                    // Isotropic in every export seen; the larger keeps the weight conservative.
                    // PhotoModeler writes 0 0 for marks it states no precision for (most of
                    // hamburg2017's C5_reduced): the caller's default applies to those.
                    sigma_px: (v[4] > 0.0).then(|| v[4].max(v[5])),
                });
            }
            2 | 3 if !marks.is_empty() => {
                for x in &v {
                    as_index(*x, "index")?;
                }
            }
            n => {
                return Err(short_record(
                    origin,
                    line,
                    last && n < 7,
                    format!(
                        "a line of {n} numbers: expected an object point (7), a mark (6) or, \
                         after the marks, an index list (2 or 3)"
                    ),
                ))
            }
        }
    }
    if marks.is_empty() {
        return Err(IoError::Truncated {
            path: origin.to_path_buf(),
            line: lines.items.last().map_or(0, |l| l.0),
            what: format!(
                "the file ends after {} photo(s) and {} object point(s) but before any image mark",
                photos.len(),
                points.len()
            ),
        });
    }
    check_marks_inside(origin, &camera.image_size, &photos, &marks)?;
    Ok(PmExport {
        project_name,
        camera,
        camera_sigma,
        photos,
        points,
        marks,
    })
}

/// Refuses a photo whose marks all lie outside the image (PhotoModeler pixels, origin at the
/// centre of the top-left pixel).
fn check_marks_inside(
    origin: &Path,
    size: &ImageSize,
    photos: &[PmPhoto],
    marks: &[PmMark],
) -> Result<()> {
    let (w, h) = (f64::from(size.width) - 0.5, f64::from(size.height) - 0.5);
    let mut inside = vec![false; photos.len()];
    let mut marked = vec![false; photos.len()];
    for m in marks {
        let u = m.x_px - PM_PIXEL_OFFSET;
        let v = m.y_px - PM_PIXEL_OFFSET;
        if let (Some(i), Some(k)) = (inside.get_mut(m.photo), marked.get_mut(m.photo)) {
            *i |= (-0.5..=w).contains(&u) && (-0.5..=h).contains(&v);
            *k = true;
        }
    }
    match photos
        .iter()
        .zip(inside.iter().zip(&marked))
        .find(|(_, (&i, &k))| k && !i)
    {
        Some((photo, _)) => Err(IoError::Invalid {
            path: origin.to_path_buf(),
            what: format!(
                "photo {} ({}): all its marks lie outside the {} x {} image; the image size is wrong (give --image-size WxH) or the marks are not pixels",
                photo.index, photo.path, size.width, size.height
            ),
        }),
        None => Ok(()),
    }
}

/// Reads a PhotoModeler DBAT export (`*-pmexport.txt`) that states its image size.
pub fn read_pm_export(path: impl AsRef<Path>) -> Result<PmExport> {
    let path = path.as_ref();
    parse_pm_export(&read_text(path)?, path, None)
}

/// Reads a PhotoModeler DBAT export; `image_size` stands in for a size the file does not
/// state (a file that states one keeps its own).
pub fn read_pm_export_sized(
    path: impl AsRef<Path>,
    image_size: Option<ImageSize>,
) -> Result<PmExport> {
    let path = path.as_ref();
    parse_pm_export(&read_text(path)?, path, image_size)
}

/// The finite number after the last `:` of a line (units after it ignored).
fn value_after_colon(line: &str) -> Option<f64> {
    let rest = line.rsplit(':').next()?;
    let value = rest.split_whitespace().next()?.parse::<f64>().ok()?;
    value.is_finite().then_some(value)
}

/// Parses the headline numbers of a DBAT result file or a PhotoModeler status report.
pub fn parse_report_summary(text: &str, origin: &Path) -> Result<ReportSummary> {
    let mut summary = ReportSummary::default();
    let lines: Vec<&str> = strip_bom(text).lines().map(str::trim).collect();
    for (i, line) in lines.iter().enumerate() {
        let bad = |what: &str| invalid(origin, i + 1, format!("{what}: cannot read {line:?}"));
        if line.starts_with("Sigma0 (pixels):") {
            summary.sigma0_px = Some(value_after_colon(line).ok_or_else(|| bad("Sigma0"))?);
        } else if line.starts_with("Sigma0:") || line.starts_with("Last Error:") {
            summary.sigma0 = Some(value_after_colon(line).ok_or_else(|| bad("Sigma0"))?);
        } else if line.starts_with("Value:") && i > 0 {
            let value = value_after_colon(line).ok_or_else(|| bad("Value"))?;
            let deviation = lines
                .get(i + 1)
                .filter(|l| l.starts_with("Deviation:"))
                .and_then(|l| value_after_colon(l));
            summary.values.push(ReportValue {
                name: lines[i - 1].trim_end_matches(':').trim().to_string(),
                value,
                deviation,
            });
        }
    }
    if summary.sigma0.is_none() {
        return Err(invalid(
            origin,
            0,
            "no `Sigma0:` or `Last Error:` line: is this a DBAT result file or a PhotoModeler \
             status report?",
        ));
    }
    Ok(summary)
}

/// Reads a DBAT result file or a PhotoModeler status report.
pub fn read_report_summary(path: impl AsRef<Path>) -> Result<ReportSummary> {
    let path = path.as_ref();
    parse_report_summary(&read_text(path)?, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    const CAM: &str = "../../../shared/data/dbat/data/prague2016/cam";

    fn data(rel: &str) -> Option<PathBuf> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(CAM).join(rel);
        if p.exists() {
            Some(p)
        } else {
            eprintln!("note: {} is absent; skipping", p.display());
            None
        }
    }

    #[test]
    fn csv_split_keeps_quoted_commas() {
        assert_eq!(
            split_csv(Path::new("t"), 1, "2,\" \",\"1,2,3\",0.5").unwrap(),
            vec!["2", "", "1,2,3", "0.5"]
        );
    }

    #[test]
    fn two_d_table_errors_name_the_line() {
        let text = "Project Units: meters\n\nObject Point ID,Photo #,X (pixels),Y (pixels)\n\
                    2,1,10.5,20.25\n3,0,1,2\n";
        let err = parse_pm_2d_points(text, Path::new("t.txt")).unwrap_err();
        assert!(err.to_string().contains("line 5"), "{err}");
        let ok = parse_pm_2d_points(&text.replace("3,0,1,2\n", ""), Path::new("t")).unwrap();
        assert_eq!(ok[0].photo, 0);
        assert_eq!(ok[0].y_px, 20.25);
        let err = parse_pm_2d_points("Id,x\n", Path::new("t")).unwrap_err();
        assert!(err.to_string().contains("header"), "{err}");
        let err = parse_pm_2d_points("Object Point ID\n2,1,x,3\n", Path::new("t")).unwrap_err();
        assert!(err.to_string().contains("line 2") && err.to_string().contains("X (pixels)"));
    }

    #[test]
    fn three_d_table_fixed_and_weighted() {
        let text = "Id,Name,Photos (used),X,Y,Z,X Precision,Y Precision,Z Precision\n\
                    1001,\" \",\"1,2\",0,1,0,fixed,fixed,fixed,fixed\n\
                    2,\" \",\"1,2\",0.28,1.14,-0.001,0.001,0.001,0.0013\n";
        let p = parse_pm_3d_points(text, Path::new("t")).unwrap();
        assert_eq!(p[0].sigma, None);
        assert_eq!(p[1].sigma, Some([0.001, 0.001, 0.0013]));
        let err = parse_pm_3d_points(&text.replace("0.0013", "-1"), Path::new("t")).unwrap_err();
        assert!(err.to_string().contains("line 3"), "{err}");
        // The smart-point table's order: coordinates before the photo list.
        let smart = "Id,Name,X (project units),Y (project units),Z (project units),X Precision,\
                     Y Precision,Z Precision,Photos (used)\n\
                     65234,\" \",1000458.43,112391.07,135.56,0.078,0.050,0.380,\"2,3,4,5\"\n";
        let p = parse_pm_3d_points(smart, Path::new("t")).unwrap();
        assert_eq!(p[0].xyz, [1000458.43, 112391.07, 135.56]);
        assert_eq!(p[0].sigma, Some([0.078, 0.050, 0.380]));
        let err = parse_pm_3d_points("Id,Name,X,Y,Z\n", Path::new("t")).unwrap_err();
        assert!(
            err.to_string().contains("line 1") && err.to_string().contains("X Precision"),
            "{err}"
        );
    }

    #[test]
    fn control_points_with_and_without_sigmas() {
        let text = "# Id, name, X, Y, Z, sigmaX, sigmaY, sigmaZ\n1001, CP1, 0.00, 1.00, 0.00\n\
                    1002, CP2, 1, 1, 0, 0.001, 0.001, 0.002\n";
        let p = parse_control_points(text, Path::new("c")).unwrap();
        assert_eq!(p[0].sigma, None);
        assert_eq!(p[1].sigma, Some([0.001, 0.001, 0.002]));
        assert_eq!(p[1].name, "CP2");
        let err = parse_control_points("1, a, 1, 2\n", Path::new("c")).unwrap_err();
        assert!(err.to_string().contains("line 1"), "{err}");
        assert!(parse_control_points("# nothing\n", Path::new("c")).is_err());
    }

    #[test]
    fn export_errors_name_the_line() {
        let good = "Proj\n0.0005 20 100 80\n1 2 3 4 5 6 7 8 9\n\
                    7 3 2 7.2 5.4 0.005 0 0 0 0\n0 0 0 0 0 0 0 0 0 0\n0 a/b.jpg\n\
                    0 1 2 3 4 5 6\n0 .1 .1 .1 .1 .1 .1\n0 7 3 2 7.2 5.4 0.005 0 0 0 0\n\
                    0 0 0 0 0 0 0 0 0 0 0\n5 0.1 0.2 0.3 0.001 0.001 0.001\n\
                    0 5 10.5 20.5 0.1 0.1\n0 5\n";
        let e = parse_pm_export(good, Path::new("e"), None).unwrap();
        assert_eq!(e.photos.len(), 1);
        assert_eq!(e.camera.image_size.width, 100);
        assert_eq!(e.points[0].id, 5);
        assert_eq!(e.marks[0].sigma_px, Some(0.1));
        let bad = good.replace("0 5 10.5 20.5 0.1 0.1", "3 5 10.5 20.5 0.1 0.1");
        let err = parse_pm_export(&bad, Path::new("e"), None).unwrap_err();
        assert!(err.to_string().contains("line 12"), "{err}");
        let bad = good.replace("0 1 2 3 4 5 6\n", "0 1 2 3\n");
        let err = parse_pm_export(&bad, Path::new("e"), None).unwrap_err();
        assert!(err.to_string().contains("line 7"), "{err}");
    }

    /// The layout of hamburg2017's exports: CRLF lines, a photo path with a space and a
    /// Latin-1 byte (0xE9), and (C5_reduced) an image-size line of two numbers.
    #[test]
    fn export_variants_of_hamburg2017() {
        let good = "Proj \r\n 0.0005 20 100 80\r\n1 2 3 4 5 6 7 8 9\r\n\
                    7 3 2 7.2 5.4 0.005 0 0 0 0\r\n0 0 0 0 0 0 0 0 0 0\r\n\
                    0 g:\\cal\\jpeg denois\u{e9}es\\ex 01.jpg\r\n\
                    0 1 2 3 4 5 6\r\n0 .1 .1 .1 .1 .1 .1\r\n\r\n0 7 3 2 7.2 5.4 0.005 0 0 0 0\r\n\
                    0 0 0 0 0 0 0 0 0 0 0\r\n5 0.1 0.2 0.3 0.001 0.001 0.001\r\n\
                    0 5 10.5 20.5 0.1 0.1\r\n0 5 11 21 0 0\r\n0 5\r\n3 0 5\r\n";
        // Latin-1 bytes, as PhotoModeler writes them on Windows: not valid UTF-8.
        let bytes: Vec<u8> = good.chars().map(|c| c as u8).collect();
        assert!(String::from_utf8(bytes.clone()).is_err());
        let text = decode_text(bytes);
        assert_eq!(text, good, "Latin-1 decoding is lossless");
        let e = parse_pm_export(&text, Path::new("e"), None).unwrap();
        assert_eq!(e.photos[0].path, "g:\\cal\\jpeg denois\u{e9}es\\ex 01.jpg");
        assert_eq!(e.photos[0].file_name(), "ex 01.jpg");
        assert_eq!(e.project_name, "Proj");
        assert_eq!(e.marks.len(), 2);
        assert_eq!(e.marks[1].sigma_px, None, "0 0 is no stated sigma");
        let bad = good.replace("11 21 0 0", "11 21 0 0.1");
        let err = parse_pm_export(&bad, Path::new("e"), None).unwrap_err();
        assert!(err.to_string().contains("line 14"), "{err}");
        // UTF-8 stays UTF-8.
        assert_eq!(
            decode_text("denois\u{e9}es".as_bytes().to_vec()),
            "denois\u{e9}es"
        );

        let short = good.replace(" 0.0005 20 100 80", " 0.000500 20");
        let err = parse_pm_export(&short, Path::new("e"), None).unwrap_err();
        assert!(
            err.to_string().contains("line 2") && err.to_string().contains("--image-size"),
            "{err}"
        );
        let size = ImageSize {
            width: 7152,
            height: 5368,
        };
        let e = parse_pm_export(&short, Path::new("e"), Some(size)).unwrap();
        assert_eq!(e.camera.image_size, size);
        // A stated size wins over the caller's.
        let e = parse_pm_export(&text, Path::new("e"), Some(size)).unwrap();
        assert_eq!(e.camera.image_size.width, 100);
        let bad = good.replace(" 0.0005 20 100 80", " 0.0005 20 100");
        let err = parse_pm_export(&bad, Path::new("e"), None).unwrap_err();
        assert!(err.to_string().contains("line 2"), "{err}");
    }

    /// Every export, control file and report of ../shared/data/dbat reads (skips when absent);
    /// C5_reduced, which states no image size, with its camera's 7152 x 5368 (the eXom's size
    /// in hamburg2017's DBAT report of the same camera).
    #[test]
    fn reads_every_dbat_file() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/dbat/data");
        if !root.exists() {
            eprintln!("note: {} is absent; skipping", root.display());
            return;
        }
        let mut files = Vec::new();
        let mut stack = vec![root.clone()];
        while let Some(dir) = stack.pop() {
            for entry in std::fs::read_dir(&dir).unwrap() {
                let path = entry.unwrap().path();
                if path.is_dir() {
                    stack.push(path);
                } else {
                    files.push(path);
                }
            }
        }
        files.sort();
        let exom = ImageSize {
            width: 7152,
            height: 5368,
        };
        let mut counts = [0usize; 5];
        for path in &files {
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            let folder = path
                .parent()
                .unwrap()
                .file_name()
                .unwrap()
                .to_string_lossy();
            if name.ends_with("pmexport.txt")
                || folder == "pmexports" && !name.contains("pts") && !name.contains("report")
            {
                let size = name.starts_with("C5_reduced").then_some(exom);
                let e = read_pm_export_sized(path, size).unwrap();
                assert!(!e.photos.is_empty() && !e.marks.is_empty(), "{name}");
                assert!(e.marks.iter().all(|m| m.photo < e.photos.len()), "{name}");
                counts[0] += 1;
            } else if name.ends_with("-2dpts.txt") || name.ends_with("-2dsmartpts.txt") {
                assert!(!read_pm_2d_points(path).unwrap().is_empty(), "{name}");
                counts[1] += 1;
            } else if name.ends_with("-3dpts.txt") || name.ends_with("-3dsmartpts.txt") {
                assert!(!read_pm_3d_points(path).unwrap().is_empty(), "{name}");
                counts[2] += 1;
            } else if name == "ctrlpts-3d-2.txt" {
                // riva2014 lists id 0 for three different points: refused, since an
                // adjustment could keep only one of them.
                let e = read_control_points(path).unwrap_err().to_string();
                assert!(e.contains("line 26: point 0 is at"), "{e}");
                counts[3] += 1;
            } else if name.starts_with("ctrl") || name.ends_with("-control.txt") {
                read_control_points(path).unwrap();
                counts[3] += 1;
            } else if name.ends_with("report.txt") || folder == "pmreports" {
                let r = read_report_summary(path).unwrap();
                assert!(r.sigma0.unwrap() > 0.0, "{name}");
                counts[4] += 1;
            }
        }
        eprintln!("exports, 2D tables, 3D tables, control files, reports: {counts:?}");
        // 8 prague2016/sxb + 4 cam + 2 hamburg2017 + 5 riva2014 exports, 14 2D and 14 3D
        // tables, 11 control files (riva2014 3, hamburg2017 2, prague2016 2 + 3, script 1),
        // 38 DBAT and PhotoModeler reports.
        assert_eq!(counts, [19, 14, 14, 11, 38]);
    }

    #[test]
    fn reads_the_prague2016_cam_exports() {
        let (Some(p2), Some(p3), Some(px), Some(c), Some(rd), Some(rp)) = (
            data("pmexports/weighted-no-orient-2dpts.txt"),
            data("pmexports/weighted-no-orient-3dpts.txt"),
            data("pmexports/weighted-no-orient-pmexport.txt"),
            data("ref/ctrlpts-weighted.txt"),
            data("dbatexports/weighted-dbatreport.txt"),
            data("pmexports/weighted-no-orient-pmreport.txt"),
        ) else {
            return;
        };
        let marks = read_pm_2d_points(p2).unwrap();
        assert_eq!(marks.len(), 2074);
        assert_eq!(marks.iter().map(|m| m.photo).max(), Some(20));
        let points = read_pm_3d_points(p3).unwrap();
        assert_eq!(points.len(), 100);
        let export = read_pm_export(px).unwrap();
        assert_eq!(export.photos.len(), 21);
        // The export lists 4 more points than the 3D table: ones no photo measures.
        assert_eq!(export.points.len(), 104);
        assert_eq!(export.marks.len(), 2074);
        assert!(export
            .marks
            .iter()
            .all(|m| export.points.iter().any(|p| p.id == m.id)));
        assert_eq!(export.camera.image_size.width, 2272);
        assert!((export.camera.c_mm - 7.4693).abs() < 1e-12);
        assert!((export.camera.k[0] - 4.981e-3).abs() < 1e-15);
        // The export's marks are the 2D table's, rounded to 4 decimals.
        let m = export
            .marks
            .iter()
            .find(|m| m.id == 26 && m.photo == 0)
            .unwrap();
        let t = marks.iter().find(|t| t.id == 26 && t.photo == 0).unwrap();
        assert!((m.x_px - t.x_px).abs() < 1e-4 && (m.y_px - t.y_px).abs() < 1e-4);
        let ctrl = read_control_points(c).unwrap();
        assert_eq!(ctrl.len(), 4);
        assert_eq!(ctrl[0].sigma, Some([0.001; 3]));
        let dbat = read_report_summary(rd).unwrap();
        assert_eq!(dbat.sigma0, Some(1.60984));
        assert_eq!(dbat.sigma0_px, Some(0.160984));
        let omega = dbat.value("Omega").unwrap();
        assert!((omega.value + 39.437121).abs() < 1e-9);
        assert_eq!(omega.deviation, Some(0.0923));
        let pm = read_report_summary(rp).unwrap();
        assert_eq!(pm.sigma0, Some(1.609));
    }
}
