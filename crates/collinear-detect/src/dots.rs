//! Dot fields: circular dots with surveyed 3D centres and three special markers (a square at
//! the origin, a triangle and a cross), such as paper 003's stepped calibration field of light
//! dots on a dark anodised ground.
//!
//! 1. **Scales.** The image (inverted for dark dots, so dots are light) is searched at up to
//!    [`DotFieldOptions::max_scales`] scales, each half the size of the previous (Gaussian blur of
//!    0.8 px, then 2 x 2 means); the first scale at which the markers and at least
//!    [`DotFieldOptions::min_dots`] dots are found wins. A scale sees features up to about the
//!    background window (below) across; larger dots are found at a coarser scale.
//! 2. **Shading correction.** The ground is estimated by a grey-level opening (minimum, then
//!    maximum filter over a `(2k+1)^2` square, k = 16 px: larger than any dot or marker the
//!    scale is meant for, so they vanish from it) smoothed by a box mean of the same size. The
//!    image is divided by it (flat field: uneven light multiplies ground and dots alike) after
//!    subtracting it, `(I - B) / max(B, floor)`, so the ground is 0 and a dot's value is its
//!    contrast ratio everywhere.
//! 3. **Threshold and regions.** Otsu's threshold on the corrected image, then 4-connected
//!    regions.
//! 4. **Artefact filters** (dust, scratches, reflections, cut dots): regions below
//!    [`DotFieldOptions::min_area_px`] (paper 003: 10 px) are dust; regions touching the border
//!    may be cut (their centroid is not their centre); a moment-ellipse axis ratio above
//!    [`DotFieldOptions::max_axis_ratio`] is a scratch. Dots must also fill their moment
//!    ellipse (`area / (pi a b)` in 0.85..1.15) and be convex (solidity, the area over that of
//!    the convex hull of the pixel squares, above 0.8: a digitised disc of 100 px has 0.9), with areas
//!    0.5..1.8 times the median dot area; a reflection or a smear is larger or not elliptical.
//! 5. **Markers.** Regions larger than 1.3 median dots are classified by shape: the cross is
//!    not convex (solidity below 0.7; a plus with bars a fifth of their length as wide has
//!    0.53), the triangle is convex (above 0.8) and skewed (normalised third moment along its most skewed
//!    direction above 0.25; an equilateral triangle has 0.57, a square or disc 0), the square
//!    convex and not skewed; each must have 0.5..2 times the area that the target's marker
//!    size and dot diameter predict (the cross's bars are taken as 1/8..1/3 of their length
//!    wide). Every triple (or pair, if one is missing) of candidates is tried: the map from
//!    field (x, y) to the image it gives (affine from three, a similarity from two) must show
//!    the field from its front (field z towards the camera: a negative determinant in (u, v)),
//!    and the triple that predicts most dots wins. A pair is not used while a candidate of the
//!    third shape lies near it (that is a mirror image, which the pair would label mirrored).
//! 6. **Assignment.** From the markers outwards: every target point next to an assigned one
//!    (within 1.5 lattice spacings in field x, y) is predicted by a homography fitted to the
//!    assigned points within 3.2 spacings, those of its own height level if there are four
//!    (height parallax makes levels differ by a few pixels), else all; lens distortion is
//!    smooth at that scale. The nearest dot is accepted within 0.25 of the local image
//!    spacing, if no other dot is within twice that. This repeats until nothing is added.
//!    Finally every assigned point is predicted again from its neighbours without itself and
//!    dropped unless it lies within the same tolerance: no id is reported that its neighbours
//!    do not confirm.
//! 7. **Centres** are measured at full resolution by [`CentreMethod`]: an ellipse fitted to
//!    sub-pixel edge points (the default: it is not pulled by a shading gradient or a reflection's
//!    glow across the dot) or the grey-weighted centroid.
//!
//! **Perspective bias.** Like the circle grids' centres these are centres of the imaged ellipse,
//! not projections of the dots' centres; for the small dots of a normal-case view the
//! difference is a few thousandths of a pixel (see `collinear_sim::DotTruth`).
//!
//! Pixel coordinates follow collinear's convention: (0, 0) is the centre of the top-left pixel.

use collinear_geom::homography::{apply_homography, estimate_homography};
use collinear_io::{MarkerShape, TargetField, TargetGeometry};
use image::GrayImage;
use nalgebra::{Matrix2, Matrix3, Vector2};

use crate::blobs::{ellipse_fit_centre, label_regions, weighted_centroid, Region};
use crate::grid::PointIndex;
use crate::raster::Raster;
use crate::{DetectError, Result};

/// How a dot's centre is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CentreMethod {
    /// Centre of an ellipse fitted to sub-pixel edge points (half-level crossings).
    EllipseFit,
    /// Centroid of the contrast to the local ground over the dot's neighbourhood.
    GreyCentroid,
}

/// How [`detect_dot_field`] searches.
#[derive(Clone, Debug, PartialEq)]
pub struct DotFieldOptions {
    /// Scales to try (1: the full resolution only; each further one halves the image).
    pub max_scales: usize,
    /// Smallest region kept, pixels at the scale searched (smaller ones are dust).
    pub min_area_px: f64,
    /// Largest moment-ellipse axis ratio of a dot (a dot seen at 70 degrees is 2.9).
    pub max_axis_ratio: f64,
    /// Dots (besides the markers) needed to accept a scale.
    pub min_dots: usize,
    /// Largest distance of a dot from its predicted position, as a fraction of the local image
    /// spacing of the lattice.
    pub match_tolerance: f64,
    pub centre_method: CentreMethod,
}

impl Default for DotFieldOptions {
    fn default() -> Self {
        DotFieldOptions {
            max_scales: 5,
            min_area_px: 10.0,
            max_axis_ratio: 3.0,
            min_dots: 8,
            match_tolerance: 0.25,
            centre_method: CentreMethod::EllipseFit,
        }
    }
}

/// A dot field found in an image.
#[derive(Clone, Debug, PartialEq)]
pub struct DotFieldDetection {
    /// Target point ids, increasing.
    pub ids: Vec<u32>,
    /// Centres of the imaged dots, same order, pixels ((0, 0) the centre of the top-left pixel).
    pub pixels: Vec<Vector2<f64>>,
    /// Equivalent radius sqrt(area / pi) of each dot's region, full-resolution pixels.
    pub radii_px: Vec<f64>,
    /// The markers found: shape and the centroid of its region, pixels.
    pub markers: Vec<(MarkerShape, Vector2<f64>)>,
    /// The scale the field was found at (0: full resolution; s: 2^s times smaller).
    pub scale: u32,
}

/// Finds the dot field `target` (its geometry must be [`TargetGeometry::DotField`]) in `image`
/// (see the module docs). `Ok(None)`: no field, or fewer than `min_dots` dots, was found.
/// Errors for bad input: an empty image, another kind of target, a field without a square
/// marker and at least one other, bad options.
pub fn detect_dot_field(
    image: &GrayImage,
    target: &TargetField,
    options: &DotFieldOptions,
) -> Result<Option<DotFieldDetection>> {
    let TargetGeometry::DotField {
        dot_diameter,
        light_dots,
        markers,
    } = &target.geometry
    else {
        return Err(DetectError::InvalidInput(
            "detect_dot_field needs a target of kind dot_field".into(),
        ));
    };
    if image.width() < 8 || image.height() < 8 {
        return Err(DetectError::InvalidInput(format!(
            "the image is {} x {} pixels; a dot field needs at least 8 x 8",
            image.width(),
            image.height()
        )));
    }
    if !(options.max_scales >= 1
        && options.max_scales <= 12
        && options.min_area_px >= 1.0
        && options.max_axis_ratio >= 1.0
        && options.match_tolerance > 0.0
        && options.match_tolerance < 0.5)
    {
        return Err(DetectError::InvalidInput(format!(
            "dot field options need 1 <= max_scales <= 12, min_area_px >= 1, max_axis_ratio >= 1 and 0 < match_tolerance < 0.5: {options:?}"
        )));
    }
    let field = Field::new(target, *dot_diameter, markers)?;
    let mut raster = Raster::from_gray(image);
    if !light_dots {
        for v in raster.data.iter_mut() {
            *v = 255.0 - *v;
        }
    }
    let mut level = raster.clone();
    for scale in 0..options.max_scales as u32 {
        if scale > 0 {
            if level.width < 32 || level.height < 32 {
                break;
            }
            level = half_size(&level);
        }
        if let Some(found) = search_scale(&level, &field, options) {
            let factor = f64::from(1u32 << scale);
            let to_full = |p: Vector2<f64>| (p.add_scalar(0.5)) * factor - Vector2::repeat(0.5);
            let mut ids = Vec::new();
            let mut pixels = Vec::new();
            let mut radii_px = Vec::new();
            let assigned_points: Vec<Vector2<f64>> = found
                .assigned
                .iter()
                .map(|&(_, k)| to_full(found.dots[k].centre))
                .collect();
            let index = PointIndex::new(&assigned_points, 32.0);
            for (n, &(t, k)) in found.assigned.iter().enumerate() {
                let region = &found.dots[k];
                let centre = assigned_points[n];
                let cov = region.cov * factor * factor;
                let major = 2.0 * cov.symmetric_eigenvalues().max().max(0.0).sqrt();
                // Only a neighbour within a few diameters can enter the measuring window.
                let step = index
                    .within(&assigned_points, &centre, 8.0 * major)
                    .into_iter()
                    .filter(|&j| j != n)
                    .filter_map(|j| assigned_points.get(j).map(|q| (q - centre).norm()))
                    .next()
                    .unwrap_or(f64::INFINITY);
                let refined = match options.centre_method {
                    CentreMethod::EllipseFit => ellipse_fit_centre(&raster, centre, &cov, step),
                    CentreMethod::GreyCentroid => {
                        weighted_centroid(&raster, centre, &cov, step, true)
                    }
                };
                if let Some(p) = refined {
                    ids.push(field.ids[t]);
                    pixels.push(p);
                    radii_px.push((region.area / std::f64::consts::PI).sqrt() * factor);
                }
            }
            let mut order: Vec<usize> = (0..ids.len()).collect();
            order.sort_by_key(|&i| ids[i]);
            return Ok(Some(DotFieldDetection {
                ids: order.iter().map(|&i| ids[i]).collect(),
                pixels: order.iter().map(|&i| pixels[i]).collect(),
                radii_px: order.iter().map(|&i| radii_px[i]).collect(),
                markers: found
                    .markers
                    .iter()
                    .map(|&(shape, p)| (shape, to_full(p)))
                    .collect(),
                scale,
            }));
        }
    }
    Ok(None)
}

/// The target in the form the search needs.
struct Field {
    ids: Vec<u32>,
    xy: Vec<Vector2<f64>>,
    z: Vec<f64>,
    /// Lattice spacing in field units: the median nearest-neighbour distance in (x, y).
    spacing: f64,
    markers: Vec<(MarkerShape, Vector2<f64>)>,
    /// Expected area of each marker shape over a dot's: (low, high) bounds.
    area_ratio: [(MarkerShape, f64, f64); 3],
}

impl Field {
    fn new(
        target: &TargetField,
        dot_diameter: f64,
        markers: &[collinear_io::FieldMarker],
    ) -> Result<Field> {
        let find = |shape: MarkerShape| markers.iter().filter(|m| m.shape == shape).count();
        if find(MarkerShape::Square) != 1
            || find(MarkerShape::Triangle) > 1
            || find(MarkerShape::Cross) > 1
            || markers.len() < 2
        {
            return Err(DetectError::InvalidInput(
                "a dot field needs exactly one square marker (the origin) and one triangle and/or one cross; fix the target file's markers".into(),
            ));
        }
        if !(dot_diameter.is_finite() && dot_diameter > 0.0)
            || markers.iter().any(|m| {
                !(m.size.is_finite() && m.size > 0.0 && m.centre.iter().all(|c| c.is_finite()))
            })
        {
            return Err(DetectError::InvalidInput(
                "a dot field needs a positive dot_diameter and markers of positive size at finite centres".into(),
            ));
        }
        if target.points.len() < 4 {
            return Err(DetectError::InvalidInput(format!(
                "the dot field lists {} points; it needs at least 4",
                target.points.len()
            )));
        }
        let xy: Vec<Vector2<f64>> = target
            .points
            .iter()
            .map(|p| Vector2::new(p.xyz[0], p.xyz[1]))
            .collect();
        if !target
            .points
            .iter()
            .all(|p| p.xyz.iter().all(|c| c.is_finite()))
        {
            return Err(DetectError::InvalidInput(
                "the dot field has a point with non-finite coordinates".into(),
            ));
        }
        let mut nearest: Vec<f64> = xy
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                xy.iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, q)| (q - p).norm())
                    .filter(|d| *d > 0.0)
                    .min_by(f64::total_cmp)
            })
            .collect();
        nearest.sort_by(f64::total_cmp);
        let spacing = nearest.get(nearest.len() / 2).copied().unwrap_or(0.0);
        if spacing.is_nan() || spacing <= dot_diameter {
            return Err(DetectError::InvalidInput(format!(
                "the dot field's points are {spacing} apart, not more than the dot diameter {dot_diameter}; check the target file"
            )));
        }
        let disc = std::f64::consts::PI * dot_diameter * dot_diameter / 4.0;
        let size_of = |shape: MarkerShape| {
            markers
                .iter()
                .find(|m| m.shape == shape)
                .map_or(1.0, |m| m.size * m.size)
        };
        let square = size_of(MarkerShape::Square) / disc;
        let triangle = 3f64.sqrt() / 4.0 * size_of(MarkerShape::Triangle) / disc;
        let cross = size_of(MarkerShape::Cross) / disc;
        Ok(Field {
            ids: target.points.iter().map(|p| p.id).collect(),
            xy,
            z: target.points.iter().map(|p| p.xyz[2]).collect(),
            spacing,
            markers: markers
                .iter()
                .map(|m| (m.shape, Vector2::new(m.centre[0], m.centre[1])))
                .collect(),
            area_ratio: [
                (MarkerShape::Square, 0.5 * square, 2.0 * square),
                (MarkerShape::Triangle, 0.5 * triangle, 2.0 * triangle),
                // Bars 1/8..1/3 of their length wide: 2w/L - (w/L)^2 of the square L^2.
                (MarkerShape::Cross, 0.5 * 0.234 * cross, 2.0 * 0.556 * cross),
            ],
        })
    }
}

/// (target index, dot index) pairs.
type Assignment = Vec<(usize, usize)>;
/// Marker shapes with their region centroids.
type Markers = Vec<(MarkerShape, Vector2<f64>)>;

/// What one scale found: dot regions, the assignment (target index, dot index) and markers.
struct ScaleResult {
    dots: Vec<Region>,
    assigned: Vec<(usize, usize)>,
    markers: Vec<(MarkerShape, Vector2<f64>)>,
}

/// Shape descriptors of a region.
struct Shape {
    region: Region,
    fill: f64,
    solidity: f64,
    skew: f64,
    axis_ratio: f64,
}

fn search_scale(raster: &Raster, field: &Field, options: &DotFieldOptions) -> Option<ScaleResult> {
    let (w, h) = (raster.width, raster.height);
    let flat = shading_corrected(raster, 16);
    let threshold = otsu(&flat)?;
    let mask: Vec<bool> = flat.iter().map(|&v| v > threshold).collect();
    let regions = label_regions(
        &mask,
        w,
        h,
        true,
        options.min_area_px,
        (w * h) as f64 / 16.0,
    );
    let shapes: Vec<Shape> = regions
        .into_iter()
        .filter(|r| !r.touches)
        .filter_map(|r| describe(r, w))
        .filter(|s| s.axis_ratio <= options.max_axis_ratio)
        .collect();
    let round: Vec<&Shape> = shapes
        .iter()
        .filter(|s| (0.85..=1.15).contains(&s.fill) && s.solidity > 0.8)
        .collect();
    let mut areas: Vec<f64> = round.iter().map(|s| s.region.area).collect();
    areas.sort_by(f64::total_cmp);
    let median = *areas.get(areas.len() / 2)?;
    let dots: Vec<Region> = round
        .iter()
        .filter(|s| (0.5..=1.8).contains(&(s.region.area / median)))
        .map(|s| s.region.clone())
        .collect();
    if dots.len() < options.min_dots {
        return None;
    }
    let mut candidates: Vec<(MarkerShape, Vector2<f64>)> = Vec::new();
    for s in &shapes {
        let ratio = s.region.area / median;
        if ratio < 1.3 {
            continue;
        }
        let shape = if s.solidity < 0.7 {
            MarkerShape::Cross
        } else if s.solidity > 0.8 && s.skew > 0.25 {
            MarkerShape::Triangle
        } else if s.solidity > 0.8 && s.skew < 0.15 {
            MarkerShape::Square
        } else {
            continue;
        };
        let fits = field
            .area_ratio
            .iter()
            .any(|&(m, lo, hi)| m == shape && (lo..=hi).contains(&ratio));
        if fits {
            candidates.push((shape, s.region.centre));
        }
    }
    let points: Vec<Vector2<f64>> = dots.iter().map(|d| d.centre).collect();
    let index = PointIndex::new(&points, 16.0);
    let mut best: Option<(usize, Assignment, Markers)> = None;
    for combo in marker_combinations(field, &candidates) {
        let Some(start) = marker_map(field, &combo) else {
            continue;
        };
        // A marker left out of the combination although one of its shape is in view near the
        // others means the full set did not show the field from its front (a mirror image):
        // the pair alone would label it mirrored.
        let pitch = (start.fixed_view::<2, 2>(0, 0) * Vector2::new(field.spacing, 0.0)).norm();
        let Some(&(_, origin)) = combo.iter().find(|(s, _)| *s == MarkerShape::Square) else {
            continue;
        };
        let left_out_seen = field.markers.iter().any(|(shape, _)| {
            !combo.iter().any(|(s, _)| s == shape)
                && candidates
                    .iter()
                    .any(|(s, p)| s == shape && (p - origin).norm() < 4.0 * pitch)
        });
        if left_out_seen {
            continue;
        }
        let assigned = grow(field, &points, &index, &combo, &start, options);
        if assigned.len() >= options.min_dots && best.as_ref().is_none_or(|b| assigned.len() > b.0)
        {
            best = Some((assigned.len(), assigned, combo));
        }
    }
    let (_, assigned, markers) = best?;
    Some(ScaleResult {
        dots,
        assigned,
        markers,
    })
}

/// Shape descriptors; None for a degenerate region.
fn describe(region: Region, width: usize) -> Option<Shape> {
    let eig = region.cov.symmetric_eigen();
    let (l1, l2) = (eig.eigenvalues.max(), eig.eigenvalues.min());
    if l2 <= 0.0 {
        return None;
    }
    let fill = region.area / (std::f64::consts::PI * 4.0 * (l1 * l2).sqrt());
    // Convex hull of the pixels' squares: the outer corners of each row's run ends.
    let mut rows: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
    for &i in &region.pixels {
        let (x, y) = (i % width, i / width);
        let e = rows.entry(y).or_insert((x, x));
        e.0 = e.0.min(x);
        e.1 = e.1.max(x);
    }
    let mut corners = Vec::with_capacity(rows.len() * 4);
    for (&y, &(x0, x1)) in &rows {
        for dy in [-0.5, 0.5] {
            corners.push(Vector2::new(x0 as f64 - 0.5, y as f64 + dy));
            corners.push(Vector2::new(x1 as f64 + 0.5, y as f64 + dy));
        }
    }
    let hull = convex_hull_area(&mut corners);
    let solidity = if hull > 0.0 { region.area / hull } else { 0.0 };
    // Largest normalised third moment over 16 directions (0 for shapes with a centre of
    // symmetry, 0.57 along an equilateral triangle's axis).
    let c = region.centre;
    let mut skew: f64 = 0.0;
    for k in 0..16 {
        let a = std::f64::consts::PI * f64::from(k) / 16.0;
        let dir = Vector2::new(a.cos(), a.sin());
        let (mut m2, mut m3) = (0.0, 0.0);
        for &i in &region.pixels {
            let t = (Vector2::new((i % width) as f64, (i / width) as f64) - c).dot(&dir);
            m2 += t * t;
            m3 += t * t * t;
        }
        let n = region.area;
        let var = m2 / n + 1.0 / 12.0;
        skew = skew.max((m3 / n).abs() / var.powf(1.5));
    }
    Some(Shape {
        fill,
        solidity,
        skew,
        axis_ratio: (l1 / l2).sqrt(),
        region,
    })
}

/// Area of the convex hull of `points` (Andrew's monotone chain; reorders them).
fn convex_hull_area(points: &mut [Vector2<f64>]) -> f64 {
    points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(points.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    let mut area = 0.0;
    for k in 0..hull.len() {
        let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
        area += a.x * b.y - b.x * a.y;
    }
    0.5 * area.abs()
}

/// Every assignment of candidate regions to the target's markers: all of them, or all but one
/// (at least two, one the square), each marker at most once.
fn marker_combinations(
    field: &Field,
    candidates: &[(MarkerShape, Vector2<f64>)],
) -> Vec<Vec<(MarkerShape, Vector2<f64>)>> {
    let mut out: Vec<Vec<(MarkerShape, Vector2<f64>)>> = vec![Vec::new()];
    for &(shape, _) in &field.markers {
        let options: Vec<Option<Vector2<f64>>> = std::iter::once(None)
            .chain(
                candidates
                    .iter()
                    .filter(|(s, _)| *s == shape)
                    .map(|(_, p)| Some(*p)),
            )
            .collect();
        let mut next = Vec::new();
        for partial in &out {
            for o in &options {
                let mut p = partial.clone();
                if let Some(q) = o {
                    p.push((shape, *q));
                }
                next.push(p);
            }
        }
        out = next;
        if out.len() > 4096 {
            break;
        }
    }
    out.retain(|c| c.len() >= 2 && c.iter().any(|(s, _)| *s == MarkerShape::Square));
    out
}

/// The affine map field (x, y) -> image of a marker combination: exact from three markers, a
/// similarity from two (a front view: negative determinant); None if it does not show the
/// field from its front or is degenerate.
fn marker_map(field: &Field, combo: &[(MarkerShape, Vector2<f64>)]) -> Option<Matrix3<f64>> {
    let pairs: Vec<(Vector2<f64>, Vector2<f64>)> = combo
        .iter()
        .filter_map(|&(shape, px)| {
            field
                .markers
                .iter()
                .find(|(s, _)| *s == shape)
                .map(|(_, xy)| (*xy, px))
        })
        .collect();
    let (x0, p0) = *pairs.first()?;
    let m = if pairs.len() >= 3 {
        let (x1, p1) = pairs[1];
        let (x2, p2) = pairs[2];
        let a = Matrix2::from_columns(&[x1 - x0, x2 - x0]);
        let b = Matrix2::from_columns(&[p1 - p0, p2 - p0]);
        b * a.try_inverse()?
    } else {
        let (x1, p1) = *pairs.get(1)?;
        let (e, f) = (x1 - x0, p1 - p0);
        // M = [[a, b], [b, -a]] (a scaled reflection), M e = f.
        let s = Matrix2::new(e.x, e.y, -e.y, e.x);
        let ab = s.try_inverse()? * f;
        Matrix2::new(ab.x, ab.y, ab.y, -ab.x)
    };
    if m.determinant().is_nan() || m.determinant() >= 0.0 {
        return None;
    }
    let t = p0 - m * x0;
    Some(Matrix3::new(
        m[(0, 0)],
        m[(0, 1)],
        t.x,
        m[(1, 0)],
        m[(1, 1)],
        t.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Assigns dots to target points from the markers outwards (see the module docs, step 6).
/// Returns (target index, dot index) pairs.
fn grow(
    field: &Field,
    points: &[Vector2<f64>],
    index: &PointIndex,
    markers: &[(MarkerShape, Vector2<f64>)],
    start: &Matrix3<f64>,
    options: &DotFieldOptions,
) -> Vec<(usize, usize)> {
    let n = field.xy.len();
    let mut of_target: Vec<Option<usize>> = vec![None; n];
    let mut taken = vec![false; points.len()];
    // Marker correspondences support every prediction near them.
    let anchors: Vec<(Vector2<f64>, Vector2<f64>)> = markers
        .iter()
        .filter_map(|&(shape, px)| {
            field
                .markers
                .iter()
                .find(|(s, _)| *s == shape)
                .map(|(_, xy)| (*xy, px))
        })
        .collect();
    let near = 1.5 * field.spacing;
    let support_radius = 3.2 * field.spacing;
    let predict = |t: usize, of_target: &[Option<usize>], exclude: Option<usize>| {
        predict_point(
            field,
            points,
            of_target,
            &anchors,
            start,
            t,
            exclude,
            support_radius,
        )
    };
    loop {
        let mut added = 0;
        for t in 0..n {
            if of_target[t].is_some() {
                continue;
            }
            let xy = field.xy[t];
            let next_to_known = anchors.iter().any(|(a, _)| (a - xy).norm() <= near)
                || (0..n).any(|s| of_target[s].is_some() && (field.xy[s] - xy).norm() <= near);
            if !next_to_known {
                continue;
            }
            let Some((p, pitch)) = predict(t, &of_target, None) else {
                continue;
            };
            let tol = options.match_tolerance * pitch;
            let found = index.within(points, &p, 2.0 * tol);
            let Some(&k) = found.first() else { continue };
            if taken[k] || (points[k] - p).norm() > tol {
                continue;
            }
            if found
                .iter()
                .skip(1)
                .any(|&j| (points[j] - p).norm() <= 2.0 * tol)
            {
                continue;
            }
            of_target[t] = Some(k);
            taken[k] = true;
            added += 1;
        }
        if added == 0 {
            break;
        }
    }
    // Leave-one-out confirmation by the neighbours.
    let mut confirmed = Vec::new();
    for t in 0..n {
        let Some(k) = of_target[t] else { continue };
        let Some((p, pitch)) = predict(t, &of_target, Some(t)) else {
            continue;
        };
        if (points[k] - p).norm() <= options.match_tolerance * pitch {
            confirmed.push((t, k));
        }
    }
    confirmed
}

/// Predicted image position of target point `t` and the local image spacing of the lattice
/// there, from a homography fitted to the assigned points (and markers) near it, or from the
/// markers' affine map while fewer than four are near.
#[allow(clippy::too_many_arguments)]
fn predict_point(
    field: &Field,
    points: &[Vector2<f64>],
    of_target: &[Option<usize>],
    anchors: &[(Vector2<f64>, Vector2<f64>)],
    start: &Matrix3<f64>,
    t: usize,
    exclude: Option<usize>,
    radius: f64,
) -> Option<(Vector2<f64>, f64)> {
    let xy = field.xy[t];
    let z = field.z[t];
    let mut same: Vec<(Vector2<f64>, Vector2<f64>)> = Vec::new();
    let mut all: Vec<(Vector2<f64>, Vector2<f64>)> = Vec::new();
    for (s, k) in of_target.iter().enumerate() {
        let Some(k) = k else { continue };
        if Some(s) == exclude || (field.xy[s] - xy).norm() > radius {
            continue;
        }
        let pair = (field.xy[s], points[*k]);
        if (field.z[s] - z).abs() < 1e-9 {
            same.push(pair);
        }
        all.push(pair);
    }
    all.extend(anchors.iter().filter(|(a, _)| (a - xy).norm() <= radius));
    let h = [&same, &all]
        .into_iter()
        .filter(|set| set.len() >= 4)
        .find_map(|set| {
            let (src, dst): (Vec<_>, Vec<_>) = set.iter().copied().unzip();
            estimate_homography(&src, &dst).ok()
        })
        .unwrap_or(*start);
    let at = |q: Vector2<f64>| apply_homography(&h, &q).ok();
    let p = at(xy)?;
    let dx = at(xy + Vector2::new(field.spacing, 0.0))?;
    let dy = at(xy + Vector2::new(0.0, field.spacing))?;
    let pitch = 0.5 * ((dx - p).norm() + (dy - p).norm());
    (pitch.is_finite() && pitch > 0.0).then_some((p, pitch))
}

/// `(I - B) / max(B, floor)` with B the smoothed grey-level opening of size `2k+1` (see the
/// module docs, step 2).
fn shading_corrected(raster: &Raster, k: usize) -> Vec<f32> {
    let (w, h) = (raster.width, raster.height);
    let eroded = separable_filter(&raster.data, w, h, k, f32::min);
    let opened = separable_filter(&eroded, w, h, k, f32::max);
    let background = crate::blobs::box_mean(
        &Raster {
            width: w,
            height: h,
            data: opened,
        },
        k,
    );
    let mut scratch = background.clone();
    let median = if scratch.is_empty() {
        0.0
    } else {
        let mid = scratch.len() / 2;
        *scratch.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    // A near-black ground would turn its noise into contrast: divide by at least a quarter of
    // the typical ground (and 4 grey levels).
    let floor = (0.25 * median).max(4.0);
    raster
        .data
        .iter()
        .zip(&background)
        .map(|(&g, &b)| (g - b) / b.max(floor))
        .collect()
}

/// Running minimum or maximum (`pick`) over a `(2k+1)^2` square, clamped at the borders, by the
/// van Herk / Gil-Werman scheme (three comparisons per pixel and pass, whatever k).
fn separable_filter<F: Fn(f32, f32) -> f32 + Copy>(
    data: &[f32],
    w: usize,
    h: usize,
    k: usize,
    pick: F,
) -> Vec<f32> {
    let mut tmp = vec![0.0f32; data.len()];
    let mut line = Vec::new();
    let mut out_line = Vec::new();
    for y in 0..h {
        line.clear();
        line.extend_from_slice(&data[y * w..(y + 1) * w]);
        running(&line, k, pick, &mut out_line);
        tmp[y * w..(y + 1) * w].copy_from_slice(&out_line);
    }
    let mut out = vec![0.0f32; data.len()];
    for x in 0..w {
        line.clear();
        line.extend((0..h).map(|y| tmp[y * w + x]));
        running(&line, k, pick, &mut out_line);
        for (y, v) in out_line.iter().enumerate() {
            out[y * w + x] = *v;
        }
    }
    out
}

/// `out[i] = pick over line[i-k..=i+k]` (clipped to the line), van Herk / Gil-Werman.
fn running<F: Fn(f32, f32) -> f32>(line: &[f32], k: usize, pick: F, out: &mut Vec<f32>) {
    let n = line.len();
    out.clear();
    if n == 0 {
        return;
    }
    let m = 2 * k + 1;
    // Pad by repeating the end pixels: a repeated value cannot change the min or max of a
    // window that already holds it, so the padded windows equal the windows clipped to the line.
    let padded: Vec<f32> = (0..n + 2 * k)
        .map(|i| line[i.saturating_sub(k).min(n - 1)])
        .collect();
    let len = padded.len();
    let mut prefix = padded.clone();
    let mut suffix = padded.clone();
    for i in 1..len {
        if i % m != 0 {
            prefix[i] = pick(prefix[i - 1], padded[i]);
        }
    }
    for i in (0..len.saturating_sub(1)).rev() {
        if (i + 1) % m != 0 {
            suffix[i] = pick(suffix[i + 1], padded[i]);
        }
    }
    for i in 0..n {
        // Window [i, i + 2k] of the padded line.
        out.push(pick(suffix[i], prefix[i + 2 * k]));
    }
}

/// Otsu's threshold of `values` (256 bins between their 0.1 and 99.9 percentiles); None for a
/// flat image.
fn otsu(values: &[f32]) -> Option<f32> {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    let (n, tail) = (sorted.len(), sorted.len() / 1000);
    let lo = *sorted.select_nth_unstable_by(tail, f32::total_cmp).1;
    let hi = *sorted
        .select_nth_unstable_by(n - 1 - tail, f32::total_cmp)
        .1;
    if hi.is_nan() || hi <= lo {
        return None;
    }
    let bins = 256usize;
    let mut hist = vec![0.0f64; bins];
    let scale = (bins as f32 - 1.0) / (hi - lo);
    for &v in &sorted {
        let b = ((v - lo) * scale).clamp(0.0, bins as f32 - 1.0) as usize;
        hist[b] += 1.0;
    }
    let total: f64 = hist.iter().sum();
    let sum_all: f64 = hist.iter().enumerate().map(|(i, c)| i as f64 * c).sum();
    let (mut w0, mut sum0) = (0.0, 0.0);
    let mut best = (0.0, 0usize);
    for (i, &c) in hist.iter().enumerate() {
        w0 += c;
        sum0 += i as f64 * c;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1).powi(2);
        if between > best.0 {
            best = (between, i);
        }
    }
    Some(lo + (best.1 as f32 + 0.5) / scale)
}

/// Half-size image: Gaussian blur of 0.8 px, then the mean of each 2 x 2 block; pixel (x, y) of
/// the result is centred on (2x + 0.5, 2y + 0.5) of the input.
fn half_size(raster: &Raster) -> Raster {
    let blurred = raster.blurred(0.8);
    let (w, h) = (raster.width / 2, raster.height / 2);
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let at = |dx: usize, dy: usize| blurred.data[(2 * y + dy) * raster.width + 2 * x + dx];
            data.push(0.25 * (at(0, 0) + at(1, 0) + at(0, 1) + at(1, 1)));
        }
    }
    Raster {
        width: w,
        height: h,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_min_and_max_match_a_direct_window() {
        let line: Vec<f32> = (0..37).map(|i| ((i * 7919) % 23) as f32).collect();
        for k in [0usize, 1, 3, 8, 40] {
            let mut out = Vec::new();
            running(&line, k, f32::min, &mut out);
            for (i, v) in out.iter().enumerate() {
                let lo = i.saturating_sub(k);
                let hi = (i + k).min(line.len() - 1);
                let direct = line[lo..=hi].iter().copied().fold(f32::INFINITY, f32::min);
                assert_eq!(*v, direct, "k {k} at {i}");
            }
            running(&line, k, f32::max, &mut out);
            for (i, v) in out.iter().enumerate() {
                let lo = i.saturating_sub(k);
                let hi = (i + k).min(line.len() - 1);
                let direct = line[lo..=hi]
                    .iter()
                    .copied()
                    .fold(f32::NEG_INFINITY, f32::max);
                assert_eq!(*v, direct, "k {k} at {i}");
            }
        }
    }

    #[test]
    fn otsu_splits_two_populations() {
        let mut values = vec![0.1f32; 900];
        values.extend(std::iter::repeat_n(5.0f32, 100));
        let t = otsu(&values).unwrap();
        assert!(t > 0.1 && t < 5.0, "{t}");
    }

    #[test]
    fn hull_of_a_square_and_a_plus() {
        let mut square: Vec<Vector2<f64>> =
            [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (1.0, 1.0)]
                .iter()
                .map(|&(x, y)| Vector2::new(x, y))
                .collect();
        assert!((convex_hull_area(&mut square) - 4.0).abs() < 1e-12);
    }
}
