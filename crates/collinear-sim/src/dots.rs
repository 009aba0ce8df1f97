//! Stepped dot fields like paper 003's 3D calibration field, and their rendered images.
//!
//! The field ([`dot_field_target`]): light dots on a dark ground, on a square lattice of
//! `spacing` (2.5 mm in the paper), on `levels` height levels `level_step` apart (0.5 mm): the
//! nodes of ring `max(|i|, |j|)` (node (i, j) at field (i, j) * spacing) lie on level
//! `levels - 1 - min(levels - 1, ring / ring_width)`, so the centre is a plateau, the highest, with
//! lower square rings around it. Steps run along the lines half-way between node rings, so no dot
//! crosses one. Three special markers replace the dots of three nodes near the centre: a square
//! at node (0, 0) (the origin), an equilateral triangle at node (1, 0) pointing along +x (the
//! orientation) and a cross at node (0, 1). Field z points towards a camera that sees the field
//! from its front (the normal case: camera looking along field -z).
//!
//! [`render_dot_field`] draws it through any [`Camera`] with uneven light (vignetting and a
//! gradient), blur, noise and optional artefacts (dust specks, a scratch, a reflection); dots
//! beyond the field's lattice are cut by the image border where the field extends past it.
//!
//! **Truth.** [`DotTruth::pixel`] is the projection of the dot's 3D centre. The imaged dot is
//! (close to) an ellipse whose centre is *not* that projection: the half of the disc nearer the
//! camera is magnified more, so the centre of the imaged outline ([`DotTruth::outline_centroid`])
//! is shifted towards it by a second-order amount, about `f (R / Z)^2 tan(tilt)` for a disc of
//! radius R at depth Z (plus a similar term from lens distortion). For paper-003-like views
//! (R / Z ~ 1 / 250, tilts of a few degrees) it is a few thousandths of a pixel; both are given
//! so that tests can tell the detector's error from the perspective bias.
//!
//! The step walls are not drawn: the ray meets the first plateau top whose region contains the
//! hit. A wall would only hide ground (dark, like a wall) or, under steep views, the edge of a
//! lower dot; dots keep `spacing / 2 - dot_diameter / 2` from every step, which covers the wall's
//! `level_step * tan(view angle)` shadow for view angles up to about 55 degrees.

use collinear_camera::Camera;
use collinear_geom::transform::Rigid3;
use collinear_io::{FieldMarker, MarkerShape, PointRole, TargetField, TargetGeometry, TargetPoint};
use nalgebra::{Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::render::{finish_image, sample_grey};
use crate::{RayMap, RenderOptions, Result, SimError};

/// Layout of a stepped dot field (see the module docs). Lengths in the field's units (mm).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DotFieldSpec {
    /// Nodes per row and per column, both odd: node indices run over `-cols/2..=cols/2`.
    pub cols: u32,
    pub rows: u32,
    /// Lattice spacing on each level.
    pub spacing: f64,
    pub dot_diameter: f64,
    /// Number of height levels and their height difference.
    pub levels: u32,
    pub level_step: f64,
    /// Node rings per level (the centre plateau holds rings `0..ring_width`).
    pub ring_width: u32,
    /// Side of the square and of the triangle; tip-to-tip length of each bar of the cross, whose
    /// bars are `marker_size / 5` wide.
    pub marker_size: f64,
}

impl Default for DotFieldSpec {
    /// Paper 003's field: 2.5 mm spacing, 3 levels 0.5 mm apart, 0.8 mm dots.
    fn default() -> Self {
        DotFieldSpec {
            cols: 21,
            rows: 17,
            spacing: 2.5,
            dot_diameter: 0.8,
            levels: 3,
            level_step: 0.5,
            ring_width: 3,
            marker_size: 1.6,
        }
    }
}

impl DotFieldSpec {
    fn validate(&self) -> Result<()> {
        let ok = self.cols % 2 == 1
            && self.rows % 2 == 1
            && self.cols >= 3
            && self.rows >= 3
            && self.cols <= 1001
            && self.rows <= 1001
            && self.spacing.is_finite()
            && self.spacing > 0.0
            && self.dot_diameter > 0.0
            && self.dot_diameter < 0.8 * self.spacing
            && self.marker_size > 0.0
            && self.marker_size < 0.9 * self.spacing
            && self.levels >= 1
            && self.level_step.is_finite()
            && self.level_step >= 0.0
            && self.ring_width >= 1;
        if ok {
            Ok(())
        } else {
            Err(SimError::InvalidSpec(format!(
                "a dot field needs odd cols and rows in 3..=1001, spacing > 0, dot_diameter and marker_size below 0.8 and 0.9 spacing, levels >= 1, level_step >= 0, ring_width >= 1: {self:?}"
            )))
        }
    }

    fn half(&self) -> (i64, i64) {
        (i64::from(self.cols / 2), i64::from(self.rows / 2))
    }

    /// Height of the plateau of node ring `ring`.
    fn ring_height(&self, ring: i64) -> f64 {
        let top = i64::from(self.levels) - 1;
        let level = top - (ring / i64::from(self.ring_width)).min(top);
        level as f64 * self.level_step
    }

    /// Height of the field surface at (x, y), None outside the field body (one spacing beyond
    /// the outer nodes).
    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        let (hc, hr) = self.half();
        let (i, j) = ((x / self.spacing).round(), (y / self.spacing).round());
        if i.abs() > (hc + 1) as f64 || j.abs() > (hr + 1) as f64 {
            return None;
        }
        Some(self.ring_height((i.abs() as i64).max(j.abs() as i64)))
    }

    fn marker_nodes() -> [((i64, i64), MarkerShape); 3] {
        [
            ((0, 0), MarkerShape::Square),
            ((1, 0), MarkerShape::Triangle),
            ((0, 1), MarkerShape::Cross),
        ]
    }

    /// Id of node (i, j): its row-major index over the whole lattice.
    fn node_id(&self, i: i64, j: i64) -> u32 {
        let (hc, hr) = self.half();
        ((j + hr) * i64::from(self.cols) + i + hc) as u32
    }
}

/// The target of a stepped dot field: one point per dot (id: the node's row-major index over
/// the `cols x rows` lattice, so the three marker nodes leave gaps), centres in field
/// coordinates on their level, and the markers in the geometry.
pub fn dot_field_target(spec: &DotFieldSpec, units: &str) -> Result<TargetField> {
    spec.validate()?;
    let (hc, hr) = spec.half();
    let markers = DotFieldSpec::marker_nodes()
        .iter()
        .map(|&((i, j), shape)| FieldMarker {
            shape,
            centre: [
                i as f64 * spec.spacing,
                j as f64 * spec.spacing,
                spec.ring_height(i.abs().max(j.abs())),
            ],
            size: spec.marker_size,
        })
        .collect();
    let mut points = Vec::new();
    for j in -hr..=hr {
        for i in -hc..=hc {
            if DotFieldSpec::marker_nodes()
                .iter()
                .any(|(n, _)| *n == (i, j))
            {
                continue;
            }
            points.push(TargetPoint {
                id: spec.node_id(i, j),
                xyz: [
                    i as f64 * spec.spacing,
                    j as f64 * spec.spacing,
                    spec.ring_height(i.abs().max(j.abs())),
                ],
                sigma: None,
                role: PointRole::Free,
            });
        }
    }
    Ok(TargetField {
        units: units.to_string(),
        geometry: TargetGeometry::DotField {
            dot_diameter: spec.dot_diameter,
            light_dots: true,
            markers,
        },
        points,
        scale_bars: Vec::new(),
    })
}

/// Imperfections of a rendered dot-field image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DotFieldRenderOptions {
    /// Sampling, blur, noise; `light` is the dots' and markers' grey level, `dark` the ground's
    /// and `background` that of whatever lies beyond the field.
    pub render: RenderOptions,
    /// Fractional loss of light at the image corners (radial, quadratic in the distance from
    /// the image centre); 0: none.
    pub vignetting: f64,
    /// Fractional change of light from the image centre to its right edge (linear in u).
    pub gradient: f64,
    /// Number of dust specks: light discs of 0.12 dot diameters at random places clear of the
    /// dots and markers.
    pub dust_specks: u32,
    /// A light scratch 0.08 dot diameters wide, 3.2 spacings long, between two rows of dots.
    pub scratch: bool,
    /// A specular reflection: a saturated disc of 30 px radius at 70 % of the image width and
    /// 30 % of its height, in a glow of 40 px sigma and 60 grey levels.
    pub reflection: bool,
}

impl Default for DotFieldRenderOptions {
    fn default() -> Self {
        DotFieldRenderOptions {
            render: RenderOptions {
                supersample: 2,
                dark: 30.0,
                light: 210.0,
                background: 60.0,
                ..RenderOptions::default()
            },
            vignetting: 0.0,
            gradient: 0.0,
            dust_specks: 0,
            scratch: false,
            reflection: false,
        }
    }
}

/// One dot of a rendered field whose centre projects into the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DotTruth {
    pub id: u32,
    /// Projection of the dot's 3D centre, pixels ((0, 0) the centre of the top-left pixel).
    pub pixel: Vector2<f64>,
    /// Area centroid of the projected outline (a 360-gon): what an unbiased ellipse-centre
    /// estimator measures; minus `pixel`, the perspective (and distortion) bias.
    pub outline_centroid: Vector2<f64>,
    /// Equivalent radius of the projected outline, pixels.
    pub radius_px: f64,
    /// Whether the whole outline lies inside the image (more than a pixel from the border).
    pub whole: bool,
}

/// A rendered dot-field image and the truth of its dots.
#[derive(Clone, Debug)]
pub struct DotFieldImage {
    pub image: image::GrayImage,
    /// Dots in id order.
    pub dots: Vec<DotTruth>,
}

/// Renders an 8-bit image of the field `spec` (the target [`dot_field_target`] makes) seen by
/// `camera` (whose pixel rays are `rays`) posed at `cam_from_field`. Errors for an invalid spec
/// or render options, or a camera and ray map of different sizes.
pub fn render_dot_field(
    spec: &DotFieldSpec,
    camera: &Camera,
    rays: &RayMap,
    cam_from_field: &Rigid3,
    options: &DotFieldRenderOptions,
) -> Result<DotFieldImage> {
    spec.validate()?;
    let r = &options.render;
    if r.supersample == 0 || r.supersample > 16 {
        return Err(SimError::InvalidSpec(format!(
            "supersample must be in 1..=16, got {}",
            r.supersample
        )));
    }
    if !(0.0..1.0).contains(&options.vignetting) || !(-1.0..1.0).contains(&options.gradient) {
        return Err(SimError::InvalidSpec(format!(
            "vignetting must be in [0, 1) and |gradient| below 1, got {} and {}",
            options.vignetting, options.gradient
        )));
    }
    let (width, height) = (rays.width, rays.height);
    if camera.image_size.width as usize != width || camera.image_size.height as usize != height {
        return Err(SimError::InvalidSpec(
            "the ray map was made for a camera of another image size".into(),
        ));
    }
    let shader = FieldShader::new(spec, cam_from_field, options);
    let mut grey = sample_grey(rays, r.supersample, &|ray| shader.shade(ray));
    let (cu, cv) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let half_diagonal = cu.hypot(cv).max(1.0);
    let (ru, rv) = (0.7 * width as f64, 0.3 * height as f64);
    for (k, g) in grey.iter_mut().enumerate() {
        let (u, v) = ((k % width) as f64, (k / width) as f64);
        let rho = (u - cu).hypot(v - cv) / half_diagonal;
        let light = (1.0 - options.vignetting * rho * rho)
            * (1.0 + options.gradient * (u - cu) / cu.max(1.0));
        let mut value = f64::from(*g) * light;
        if options.reflection {
            let d2 = (u - ru).powi(2) + (v - rv).powi(2);
            value += 60.0 * (-d2 / (2.0 * 40.0 * 40.0)).exp();
            if d2 < 30.0 * 30.0 {
                value = 255.0;
            }
        }
        *g = value as f32;
    }
    let image = finish_image(grey, rays, r)?;
    let target = dot_field_target(spec, "mm")?;
    let radius = spec.dot_diameter / 2.0;
    let mut dots = Vec::new();
    for p in &target.points {
        let centre = Vector3::from(p.xyz);
        let Ok(pixel) = camera.project(&cam_from_field.apply(&centre)) else {
            continue;
        };
        let inside = |q: &Vector2<f64>, margin: f64| {
            q.x >= margin
                && q.y >= margin
                && q.x <= width as f64 - 1.0 - margin
                && q.y <= height as f64 - 1.0 - margin
        };
        if !inside(&pixel, 0.0) {
            continue;
        }
        let outline: Option<Vec<Vector2<f64>>> = (0..360)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 360.0;
                let q = centre + radius * Vector3::new(a.cos(), a.sin(), 0.0);
                camera.project(&cam_from_field.apply(&q)).ok()
            })
            .collect();
        let Some(outline) = outline else {
            continue;
        };
        let (mut area, mut cx, mut cy) = (0.0, 0.0, 0.0);
        for (k, a) in outline.iter().enumerate() {
            let b = outline[(k + 1) % outline.len()];
            let cross = a.x * b.y - b.x * a.y;
            area += cross;
            cx += (a.x + b.x) * cross;
            cy += (a.y + b.y) * cross;
        }
        if area.abs() < 1e-12 {
            continue;
        }
        dots.push(DotTruth {
            id: p.id,
            pixel,
            outline_centroid: Vector2::new(cx / (3.0 * area), cy / (3.0 * area)),
            radius_px: (0.5 * area.abs() / std::f64::consts::PI).sqrt(),
            whole: outline.iter().all(|q| inside(q, 1.0)),
        });
    }
    Ok(DotFieldImage { image, dots })
}

struct FieldShader {
    spec: DotFieldSpec,
    field_from_cam: Rigid3,
    /// Distinct plateau heights, highest first (the first a downward ray can meet).
    heights: Vec<f64>,
    dust: Vec<Vector2<f64>>,
    scratch: Option<(Vector2<f64>, Vector2<f64>)>,
    light: f64,
    dark: f64,
    background: f64,
}

impl FieldShader {
    fn new(spec: &DotFieldSpec, cam_from_field: &Rigid3, options: &DotFieldRenderOptions) -> Self {
        let mut heights: Vec<f64> = (0..spec.levels)
            .map(|l| f64::from(l) * spec.level_step)
            .collect();
        heights.reverse();
        heights.dedup();
        let (hc, hr) = spec.half();
        let (sx, sy) = (hc as f64 * spec.spacing, hr as f64 * spec.spacing);
        let mut rng = StdRng::seed_from_u64(options.render.seed ^ 0x5eed_d057);
        let mut dust = Vec::new();
        let clear = 0.5 * spec.dot_diameter.max(spec.marker_size) + 0.1 * spec.dot_diameter;
        let mut tries = 0;
        while dust.len() < options.dust_specks as usize && tries < 100_000 {
            tries += 1;
            let p = Vector2::new(rng.random_range(-sx..=sx), rng.random_range(-sy..=sy));
            let node = (p / spec.spacing).map(f64::round) * spec.spacing;
            if (p - node).norm() > clear {
                dust.push(p);
            }
        }
        // Half-way between node rows 1 and 2 above the origin, clear of dots and markers.
        let scratch = options.scratch.then(|| {
            let y = -1.5 * spec.spacing;
            (
                Vector2::new(-1.2 * spec.spacing, y),
                Vector2::new(2.0 * spec.spacing, y),
            )
        });
        FieldShader {
            spec: *spec,
            field_from_cam: cam_from_field.inverse(),
            heights,
            dust,
            scratch,
            light: options.render.light,
            dark: options.render.dark,
            background: options.render.background,
        }
    }

    fn shade(&self, ray_in_cam: &Vector3<f64>) -> f64 {
        if !ray_in_cam.iter().all(|c| c.is_finite()) {
            return self.background;
        }
        let origin = self.field_from_cam.translation;
        let direction = self.field_from_cam.rotation * ray_in_cam;
        if direction.z.abs() < 1e-12 {
            return self.background;
        }
        for &h in &self.heights {
            let lambda = (h - origin.z) / direction.z;
            if lambda <= 0.0 {
                continue;
            }
            let p = origin + direction * lambda;
            match self.spec.height_at(p.x, p.y) {
                Some(surface) if (surface - h).abs() < 1e-12 => {
                    return if self.is_light(p.x, p.y) {
                        self.light
                    } else {
                        self.dark
                    };
                }
                _ => {}
            }
        }
        self.background
    }

    fn is_light(&self, x: f64, y: f64) -> bool {
        let s = &self.spec;
        let (hc, hr) = s.half();
        let (i, j) = ((x / s.spacing).round(), (y / s.spacing).round());
        let (du, dv) = (x - i * s.spacing, y - j * s.spacing);
        let (ii, jj) = (i as i64, j as i64);
        if ii.abs() <= hc && jj.abs() <= hr {
            let marker = DotFieldSpec::marker_nodes()
                .iter()
                .find(|(n, _)| *n == (ii, jj))
                .map(|(_, shape)| *shape);
            let a = s.marker_size;
            let inside = match marker {
                None => du.hypot(dv) <= s.dot_diameter / 2.0,
                Some(MarkerShape::Square) => du.abs() <= a / 2.0 && dv.abs() <= a / 2.0,
                Some(MarkerShape::Triangle) => {
                    // Centroid at the node, apex along +x.
                    let h = a * 3f64.sqrt() / 2.0;
                    du >= -h / 3.0 && dv.abs() <= (2.0 * h / 3.0 - du) * (a / 2.0) / h
                }
                Some(MarkerShape::Cross) => {
                    let b = a / 5.0;
                    (du.abs() <= a / 2.0 && dv.abs() <= b / 2.0)
                        || (dv.abs() <= a / 2.0 && du.abs() <= b / 2.0)
                }
            };
            if inside {
                return true;
            }
        }
        let p = Vector2::new(x, y);
        let speck = 0.06 * s.dot_diameter;
        if self.dust.iter().any(|d| (d - p).norm() <= speck) {
            return true;
        }
        if let Some((a, b)) = self.scratch {
            let ab = b - a;
            let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            if (a + ab * t - p).norm() <= 0.04 * s.dot_diameter {
                return true;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel};
    use nalgebra::Matrix3;

    #[test]
    fn the_field_has_levels_markers_and_unique_ids() {
        let spec = DotFieldSpec::default();
        let target = dot_field_target(&spec, "mm").unwrap();
        assert!(target.validate().is_ok());
        assert_eq!(target.points.len(), (spec.cols * spec.rows - 3) as usize);
        let z_of = |i: i64, j: i64| {
            target
                .point(spec.node_id(i, j))
                .map(|p| p.xyz[2])
                .unwrap_or(f64::NAN)
        };
        assert_eq!(z_of(2, 2), 1.0);
        assert_eq!(z_of(3, 0), 0.5);
        assert_eq!(z_of(-6, 1), 0.0);
        assert!(
            target.point(spec.node_id(0, 0)).is_none(),
            "the square's node"
        );
        let TargetGeometry::DotField { markers, .. } = &target.geometry else {
            panic!("not a dot field");
        };
        assert_eq!(markers[1].shape, MarkerShape::Triangle);
        assert_eq!(markers[1].centre, [2.5, 0.0, 1.0]);
        assert!(dot_field_target(&DotFieldSpec { cols: 4, ..spec }, "mm").is_err());
    }

    /// A top view at 100 mm (f = 1000 px: 10 px per mm): dot centres light, the ground between
    /// them dark, the truth pixel the projection of the 3D centre on its level.
    #[test]
    fn a_top_view_shows_dots_where_the_truth_says() {
        let camera = Camera::new(
            LensModel::Pinhole { skew: false },
            vec![1000.0, 1000.0, 159.5, 119.5],
            ImageSize {
                width: 320,
                height: 240,
            },
        )
        .unwrap();
        let rays = RayMap::new(&camera);
        let rotation = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let pose = Rigid3 {
            rotation,
            translation: -(rotation * Vector3::new(0.0, 0.0, 100.0)),
        };
        let spec = DotFieldSpec::default();
        let out = render_dot_field(
            &spec,
            &camera,
            &rays,
            &pose,
            &DotFieldRenderOptions::default(),
        )
        .unwrap();
        let id = spec.node_id(-1, 1);
        let dot = out.dots.iter().find(|d| d.id == id).unwrap();
        // (-2.5, 2.5, 1.0) at depth 99 mm: 2.5 / 99 * 1000 = 25.25 px left of and above the
        // principal point (field y up in the image).
        assert!((dot.pixel - Vector2::new(159.5 - 25.2525, 119.5 - 25.2525)).norm() < 1e-3);
        assert!((dot.radius_px - 0.4 / 99.0 * 1000.0).abs() < 0.01);
        assert!((dot.outline_centroid - dot.pixel).norm() < 1e-3);
        let at = |u: f64, v: f64| out.image.get_pixel(u.round() as u32, v.round() as u32)[0];
        assert_eq!(at(dot.pixel.x, dot.pixel.y), 210);
        assert_eq!(at(dot.pixel.x + 12.6, dot.pixel.y + 12.6), 30);
        // The square covers the principal point.
        assert_eq!(at(159.5, 119.5), 210);
        let bad = DotFieldRenderOptions {
            vignetting: 1.5,
            ..DotFieldRenderOptions::default()
        };
        assert!(render_dot_field(&spec, &camera, &rays, &pose, &bad).is_err());
    }
}
