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
//! Cells follow RFC 4180: a cell in double quotes may hold commas, line breaks and doubled
//! quotes (`"a ""b"", c.png"`); the quotes are not part of the name. A leading byte-order mark
//! is skipped. Images appear in the order of their first row. Lines that are empty or start
//! with `#` are skipped. The file has no image size; the caller supplies it. Errors name the line.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use collinear_camera::ImageSize;

use crate::csv_text::{quote, records, Record};
use crate::text::{read_utf8, strip_bom};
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

fn columns(header: &[String], path: &Path, line: usize) -> Result<Columns> {
    let names: Vec<String> = header.iter().map(|c| c.to_ascii_lowercase()).collect();
    for role in [
        &["image"][..],
        &["id"],
        &["u", "x"],
        &["v", "y"],
        &["sigma", "sigma_px"],
    ] {
        if names.iter().filter(|n| role.contains(&n.as_str())).count() > 1 {
            return Err(invalid(
                path,
                line,
                format!(
                    "the header {:?} names {:?} twice (as one of {role:?}): name each column once",
                    header.join(","),
                    role[0]
                ),
            ));
        }
    }
    let find = |options: &[&str]| names.iter().position(|n| options.contains(&n.as_str()));
    let required = |options: &[&str]| {
        find(options).ok_or_else(|| {
            invalid(
                path,
                line,
                format!(
                    "the header {:?} has no {:?} column; the header must name image, u, v and optionally id and sigma (e.g. `image,id,u,v,sigma`)",
                    header.join(","),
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
/// errors. The camera's image size is `image_size` (0 x 0 when unknown); with a size, the
/// table is checked as [`ObservationSet::validate`] checks (no image wholly outside it).
pub fn parse_observation_csv(
    text: &str,
    path: &Path,
    image_size: Option<ImageSize>,
) -> Result<ObservationSet> {
    let records =
        records(strip_bom(text), true).map_err(|(line, what)| invalid(path, line, what))?;
    let mut records = records.into_iter();
    let Some(header) = records.next() else {
        return Err(invalid(
            path,
            1,
            "the file holds no header and no rows".into(),
        ));
    };
    let cols = columns(&header.cells, path, header.line)?;
    let mut images: Vec<ImageObservations> = Vec::new();
    let mut index_of: HashMap<String, usize> = HashMap::new();
    let mut measured: HashSet<(usize, u32)> = HashSet::new();
    for Record { line, cells } in records {
        if cells.len() != cols.count {
            return Err(invalid(
                path,
                line,
                format!(
                    "{} cells, the header has {} columns (quote a cell that holds a comma: \"a,b.png\")",
                    cells.len(),
                    cols.count
                ),
            ));
        }
        let cell = |i: usize| cells.get(i).map_or("", String::as_str);
        let number = |i: usize, what: &str| -> Result<f64> {
            cell(i)
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    invalid(
                        path,
                        line,
                        format!("{what} {:?} is not a finite number", cell(i)),
                    )
                })
        };
        let name = cell(cols.image);
        if name.is_empty() {
            return Err(invalid(path, line, "the image name is empty".into()));
        }
        let index = *index_of.entry(name.to_string()).or_insert_with(|| {
            images.push(ImageObservations {
                name: name.to_string(),
                camera: 0,
                points: Vec::new(),
            });
            images.len() - 1
        });
        let Some(image) = images.get_mut(index) else {
            continue;
        };
        let id = match cols.id {
            Some(i) => cell(i).parse::<u32>().map_err(|_| {
                invalid(
                    path,
                    line,
                    format!("id {:?} is not a whole number >= 0", cell(i)),
                )
            })?,
            None => u32::try_from(image.points.len())
                .map_err(|_| invalid(path, line, format!("image {name:?} has too many rows")))?,
        };
        if !measured.insert((index, id)) {
            return Err(invalid(
                path,
                line,
                format!("image {name:?} already has point {id}"),
            ));
        }
        let sigma_px = match cols.sigma {
            Some(i) if !cell(i).is_empty() => {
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
            header.line,
            "the header is followed by no rows".into(),
        ));
    }
    let set = ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: image_size.unwrap_or(ImageSize {
                width: 0,
                height: 0,
            }),
        }],
        images,
    };
    set.validate().map_err(|what| IoError::Invalid {
        path: path.to_path_buf(),
        what,
    })?;
    Ok(set)
}

/// Reads a CSV observation table (see [`parse_observation_csv`]).
pub fn read_observation_csv(path: &Path, image_size: Option<ImageSize>) -> Result<ObservationSet> {
    parse_observation_csv(&read_utf8(path)?, path, image_size)
}

/// `observations` as a CSV table with the `image,id,u,v,sigma` header (an empty sigma cell
/// where a point has none); numbers in Rust's shortest round-trip form, so it reads back
/// exactly. Image names are quoted where they need it (RFC 4180), so any name reads back.
pub fn observation_csv_text(observations: &ObservationSet) -> String {
    let mut out = String::from("image,id,u,v,sigma\n");
    for image in &observations.images {
        let name = quote(&image.name);
        for p in &image.points {
            out.push_str(&format!(
                "{},{},{:?},{:?},{}\n",
                name,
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
