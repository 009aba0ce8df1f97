//! Observations as a plain CSV table, as a user writes it from Python or a spreadsheet.
//!
//! The first line is a header naming the columns (any order, case-insensitive, spaces
//! trimmed): `image` (the image name), `u` and `v` (pixels, origin at the centre of the
//! top-left pixel; `x` and `y` are accepted as names too), optionally `id` (the target point
//! id) and `sigma` (or `sigma_px`: the a priori standard deviation of u and v in pixels; an
//! empty cell means "use the default"). Two variants:
//! - with an `id` column: `image,id,u,v[,sigma]`, rows in any order;
//! - without: `image,u,v[,sigma]`, the points of each image in board order, so the k-th row of
//!   an image is point id k (the order of OpenCV's `findChessboardCorners`).
//!
//! Images appear in the order of their first row. Lines that are empty or start with `#` are
//! skipped. The file has no image size; the caller supplies it. Errors name the line.

use std::path::Path;

use collinear_camera::ImageSize;

use crate::{CameraInfo, ImageObservations, IoError, ObservationSet, PointObservation, Result};

fn invalid(path: &Path, line: usize, what: String) -> IoError {
    IoError::Invalid {
        path: path.to_path_buf(),
        what: format!("line {line}: {what}"),
    }
}

struct Columns {
    image: usize,
    id: Option<usize>,
    u: usize,
    v: usize,
    sigma: Option<usize>,
    count: usize,
}

fn columns(header: &str, path: &Path, line: usize) -> Result<Columns> {
    let names: Vec<String> = header
        .split(',')
        .map(|c| c.trim().to_ascii_lowercase())
        .collect();
    let find = |options: &[&str]| names.iter().position(|n| options.contains(&n.as_str()));
    let required = |options: &[&str]| {
        find(options).ok_or_else(|| {
            invalid(
                path,
                line,
                format!(
                    "the header {header:?} has no {:?} column; the header must name image, u, v and optionally id and sigma (e.g. `image,id,u,v,sigma`)",
                    options[0]
                ),
            )
        })
    };
    Ok(Columns {
        image: required(&["image"])?,
        id: find(&["id"]),
        u: required(&["u", "x"])?,
        v: required(&["v", "y"])?,
        sigma: find(&["sigma", "sigma_px"]),
        count: names.len(),
    })
}

/// Parses a CSV observation table (see the module documentation); `path` names the file in
/// errors. The camera's image size is `image_size` (0 x 0 when unknown).
pub fn parse_observation_csv(
    text: &str,
    path: &Path,
    image_size: Option<ImageSize>,
) -> Result<ObservationSet> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((header_line, header)) = lines.next() else {
        return Err(invalid(
            path,
            1,
            "the file holds no header and no rows".into(),
        ));
    };
    let cols = columns(header, path, header_line)?;
    let mut images: Vec<ImageObservations> = Vec::new();
    for (line, row) in lines {
        let cells: Vec<&str> = row.split(',').map(str::trim).collect();
        if cells.len() != cols.count {
            return Err(invalid(
                path,
                line,
                format!(
                    "{} cells, the header has {} columns",
                    cells.len(),
                    cols.count
                ),
            ));
        }
        let number = |i: usize, what: &str| -> Result<f64> {
            cells[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    invalid(
                        path,
                        line,
                        format!("{what} {:?} is not a finite number", cells[i]),
                    )
                })
        };
        let name = cells[cols.image];
        if name.is_empty() {
            return Err(invalid(path, line, "the image name is empty".into()));
        }
        let index = match images.iter().position(|i| i.name == name) {
            Some(i) => i,
            None => {
                images.push(ImageObservations {
                    name: name.to_string(),
                    camera: 0,
                    points: Vec::new(),
                });
                images.len() - 1
            }
        };
        let image = &mut images[index];
        let id = match cols.id {
            Some(i) => cells[i].parse::<u32>().map_err(|_| {
                invalid(
                    path,
                    line,
                    format!("id {:?} is not a whole number >= 0", cells[i]),
                )
            })?,
            None => image.points.len() as u32,
        };
        if image.points.iter().any(|p| p.id == id) {
            return Err(invalid(
                path,
                line,
                format!("image \"{name}\" already has point {id}"),
            ));
        }
        let sigma_px = match cols.sigma {
            Some(i) if !cells[i].is_empty() => {
                let s = number(i, "sigma")?;
                if s <= 0.0 {
                    return Err(invalid(
                        path,
                        line,
                        format!("sigma {s} must be positive (or the cell empty)"),
                    ));
                }
                Some(s)
            }
            _ => None,
        };
        let (u, v) = (number(cols.u, "u")?, number(cols.v, "v")?);
        image.points.push(PointObservation { id, u, v, sigma_px });
    }
    if images.is_empty() {
        return Err(invalid(
            path,
            header_line,
            "the header is followed by no rows".into(),
        ));
    }
    Ok(ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: image_size.unwrap_or(ImageSize {
                width: 0,
                height: 0,
            }),
        }],
        images,
    })
}

/// Reads a CSV observation table (see [`parse_observation_csv`]).
pub fn read_observation_csv(path: &Path, image_size: Option<ImageSize>) -> Result<ObservationSet> {
    let text = std::fs::read_to_string(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_observation_csv(&text, path, image_size)
}

/// `observations` as a CSV table with the `image,id,u,v,sigma` header (an empty sigma cell
/// where a point has none); numbers in Rust's shortest round-trip form, so it reads back
/// exactly. Image names must not contain commas.
pub fn observation_csv_text(observations: &ObservationSet) -> String {
    let mut out = String::from("image,id,u,v,sigma\n");
    for image in &observations.images {
        for p in &image.points {
            out.push_str(&format!(
                "{},{},{:?},{:?},{}\n",
                image.name,
                p.id,
                p.u,
                p.v,
                p.sigma_px.map_or(String::new(), |s| format!("{s:?}"))
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path() -> &'static Path {
        Path::new("obs.csv")
    }

    #[test]
    fn written_tables_read_back_exactly() {
        let set = ObservationSet {
            cameras: vec![CameraInfo {
                name: "camera".into(),
                image_size: ImageSize {
                    width: 640,
                    height: 480,
                },
            }],
            images: (0..2)
                .map(|i| ImageObservations {
                    name: format!("img_{i}.png"),
                    camera: 0,
                    points: (0..4)
                        .map(|k| PointObservation {
                            id: 3 * k + i,
                            u: 100.0 / 3.0 + f64::from(k),
                            v: 0.1 * f64::from(i),
                            sigma_px: (k % 2 == 0).then_some(0.25),
                        })
                        .collect(),
                })
                .collect(),
        };
        let text = observation_csv_text(&set);
        let size = set.cameras[0].image_size;
        assert_eq!(
            parse_observation_csv(&text, path(), Some(size)).unwrap(),
            set
        );
    }

    /// Without an id column the rows of an image are its points in board order; columns may
    /// come in any order and be named x, y.
    #[test]
    fn rows_in_board_order_get_their_index_as_id() {
        let text = "# from python\ny, x, image\n2.5,1.5,a\n4,3,a\n\n6,5,b\n";
        let set = parse_observation_csv(text, path(), None).unwrap();
        assert_eq!(set.images.len(), 2);
        let a = &set.images[0].points;
        assert_eq!((a[1].id, a[1].u, a[1].v), (1, 3.0, 4.0));
        assert_eq!(set.images[1].points[0].id, 0);
        assert_eq!(set.cameras[0].image_size.width, 0);
    }

    #[test]
    fn malformed_tables_name_the_line() {
        for (text, needle) in [
            ("", "line 1"),
            ("image,id,u\n", "line 1: the header"),
            (
                "image,id,u,v\na,0,1,2\na,0,3,4\n",
                "line 3: image \"a\" already has point 0",
            ),
            ("image,id,u,v\na,0,1\n", "line 2: 3 cells"),
            ("image,id,u,v\na,-1,1,2\n", "line 2: id"),
            ("image,id,u,v\n\na,0,1,nan\n", "line 3: v"),
            ("image,u,v,sigma\na,1,2,0\n", "line 2: sigma 0"),
            ("image,u,v\n", "no rows"),
        ] {
            let err = parse_observation_csv(text, path(), None)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(needle) && err.contains("obs.csv"),
                "{text:?}: {err}"
            );
        }
    }
}
