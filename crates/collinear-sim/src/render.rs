use collinear_camera::Camera;
use collinear_geom::transform::Rigid3;
use collinear_io::TargetGeometry;
use nalgebra::{Vector2, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::board::{board_grid, board_outline};
use crate::{BoardWarp, Result, SimError};

/// How to render a target image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderOptions {
    /// Samples per pixel along each axis (anti-aliasing): the grey level is the mean of
    /// `supersample^2` samples spread evenly over the pixel's square.
    pub supersample: u32,
    /// Standard deviation of a Gaussian blur applied after sampling (optics/defocus), pixels; 0: none.
    pub blur_sigma_px: f64,
    /// Standard deviation of Gaussian grey-level noise added last, in grey levels; 0: none.
    pub noise_sigma: f64,
    /// Grey levels of the dark and light parts of the target and of the background.
    pub dark: f64,
    pub light: f64,
    pub background: f64,
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            supersample: 4,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            dark: 25.0,
            light: 230.0,
            background: 110.0,
            seed: 0,
        }
    }
}

/// The camera-frame ray of every pixel centre of one camera, computed once and shared by all the
/// images it renders. Rays at sub-pixel positions are interpolated bilinearly between pixel
/// centres; lens distortion is smooth at that scale, so the error is far below a thousandth of a
/// pixel for any realistic lens. Pixels that cannot be unprojected hold NaN and render as
/// background.
#[derive(Clone, Debug)]
pub struct RayMap {
    pub(crate) width: usize,
    pub(crate) height: usize,
    rays: Vec<Vector3<f64>>,
}

impl RayMap {
    /// Unprojects every pixel centre of `camera` (using both cores).
    pub fn new(camera: &Camera) -> RayMap {
        let width = camera.image_size.width as usize;
        let height = camera.image_size.height as usize;
        let mut rays = vec![Vector3::repeat(f64::NAN); width * height];
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let rows_per_chunk = height.div_ceil(threads).max(1);
        std::thread::scope(|scope| {
            for (chunk_index, chunk) in rays.chunks_mut(rows_per_chunk * width.max(1)).enumerate() {
                scope.spawn(move || {
                    for (i, ray) in chunk.iter_mut().enumerate() {
                        let v = chunk_index * rows_per_chunk + i / width;
                        let u = i % width;
                        if let Ok(r) = camera.unproject(&Vector2::new(u as f64, v as f64)) {
                            *ray = r;
                        }
                    }
                });
            }
        });
        RayMap {
            width,
            height,
            rays,
        }
    }

    /// Interpolated ray at pixel position (u, v) (not normalised).
    pub(crate) fn ray_at(&self, u: f64, v: f64) -> Vector3<f64> {
        if self.width < 2 || self.height < 2 {
            return self
                .rays
                .first()
                .copied()
                .unwrap_or(Vector3::repeat(f64::NAN));
        }
        let u0 = (u.floor().max(0.0) as usize).min(self.width - 2);
        let v0 = (v.floor().max(0.0) as usize).min(self.height - 2);
        let (a, b) = (u - u0 as f64, v - v0 as f64);
        let at = |du: usize, dv: usize| self.rays[(v0 + dv) * self.width + u0 + du];
        (at(0, 0) * (1.0 - a) + at(1, 0) * a) * (1.0 - b)
            + (at(0, 1) * (1.0 - a) + at(1, 1) * a) * b
    }
}

/// The codes of square fiducial markers (ArUco) to print on a coded board: marker `i` has
/// `bits_per_side^2` data bits, row-major from the top-left, the first in the most significant
/// place of `codes[i]` (bit `bits_per_side^2 - 1`); a 1 bit is white. One black border cell
/// surrounds the data bits, as OpenCV prints its markers (`borderBits = 1`).
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerCodes {
    pub bits_per_side: u32,
    pub codes: Vec<u64>,
}

/// Renders an 8-bit grey image of a planar board (chessboard, circle grid or asymmetric circle
/// grid) seen by the camera whose pixel rays are `rays`, posed at `cam_from_board`, with the
/// board bent by `warp`. Pixel (0, 0) is the centre of the top-left pixel, as everywhere in
/// collinear. ChArUco boards need their markers' codes: [`render_coded_board`].
pub fn render_board(
    geometry: &TargetGeometry,
    warp: &BoardWarp,
    rays: &RayMap,
    cam_from_board: &Rigid3,
    options: &RenderOptions,
) -> Result<image::GrayImage> {
    render_coded_board(geometry, None, warp, rays, cam_from_board, options)
}

/// [`render_board`] for boards with coded markers too: a ChArUco board
/// ([`TargetGeometry::Charuco`]) with the codes of its dictionary, marker `i` in the `i`-th
/// white square (row by row), centred, side `marker`, one border cell of black around its bits.
pub fn render_coded_board(
    geometry: &TargetGeometry,
    markers: Option<&MarkerCodes>,
    warp: &BoardWarp,
    rays: &RayMap,
    cam_from_board: &Rigid3,
    options: &RenderOptions,
) -> Result<image::GrayImage> {
    let (cols, rows, pitch) = board_grid(geometry)?;
    if let TargetGeometry::Charuco {
        squares_x,
        squares_y,
        ..
    } = geometry
    {
        let needed = (squares_x * squares_y / 2) as usize;
        match markers {
            Some(m) if m.codes.len() >= needed && (1..=8).contains(&m.bits_per_side) => {}
            _ => {
                return Err(SimError::InvalidSpec(format!(
                    "a {squares_x}x{squares_y} ChArUco board needs the codes of {needed} markers of at most 8x8 bits"
                )))
            }
        }
    }
    if options.supersample == 0 || options.supersample > 16 {
        return Err(SimError::InvalidSpec(format!(
            "supersample must be in 1..=16, got {}",
            options.supersample
        )));
    }
    let shader = Shader {
        geometry: geometry.clone(),
        markers: markers.cloned(),
        outline: board_outline(cols, rows, pitch),
        span: (f64::from(cols - 1) * pitch, f64::from(rows - 1) * pitch),
        warp: *warp,
        board_from_cam: cam_from_board.inverse(),
        options: *options,
    };
    let grey = sample_grey(rays, options.supersample, &|ray| shader.shade(ray));
    finish_image(grey, rays, options)
}

/// The mean of `supersample^2` samples of `shade` (grey level along a camera-frame ray) spread
/// evenly over each pixel's square, row-major, on all cores. Shared by every renderer.
pub(crate) fn sample_grey(
    rays: &RayMap,
    supersample: u32,
    shade: &(dyn Fn(&Vector3<f64>) -> f64 + Sync),
) -> Vec<f32> {
    let mut grey = vec![0.0f32; rays.width * rays.height];
    let n = supersample.max(1) as usize;
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    let rows_per_chunk = rays.height.div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        for (chunk_index, chunk) in grey
            .chunks_mut(rows_per_chunk * rays.width.max(1))
            .enumerate()
        {
            scope.spawn(move || {
                for (i, value) in chunk.iter_mut().enumerate() {
                    let v = (chunk_index * rows_per_chunk + i / rays.width) as f64;
                    let u = (i % rays.width) as f64;
                    let mut sum = 0.0;
                    for sv in 0..n {
                        for su in 0..n {
                            let du = (su as f64 + 0.5) / n as f64 - 0.5;
                            let dv = (sv as f64 + 0.5) / n as f64 - 0.5;
                            sum += shade(&rays.ray_at(u + du, v + dv));
                        }
                    }
                    *value = (sum / (n * n) as f64) as f32;
                }
            });
        }
    });
    grey
}

/// Blur, noise and 8-bit quantisation of sampled grey levels (row-major, the ray map's size).
pub(crate) fn finish_image(
    mut grey: Vec<f32>,
    rays: &RayMap,
    options: &RenderOptions,
) -> Result<image::GrayImage> {
    if options.blur_sigma_px > 0.0 {
        gaussian_blur(&mut grey, rays.width, rays.height, options.blur_sigma_px);
    }
    if options.noise_sigma > 0.0 {
        let normal = Normal::new(0.0, options.noise_sigma)
            .map_err(|e| SimError::InvalidSpec(format!("noise_sigma: {e}")))?;
        let mut rng = StdRng::seed_from_u64(options.seed);
        for g in grey.iter_mut() {
            *g += normal.sample(&mut rng) as f32;
        }
    }
    let bytes = grey
        .iter()
        .map(|g| g.round().clamp(0.0, 255.0) as u8)
        .collect();
    image::GrayImage::from_raw(rays.width as u32, rays.height as u32, bytes)
        .ok_or_else(|| SimError::InvalidSpec("image buffer size mismatch".into()))
}

struct Shader {
    geometry: TargetGeometry,
    markers: Option<MarkerCodes>,
    outline: [f64; 4],
    span: (f64, f64),
    warp: BoardWarp,
    board_from_cam: Rigid3,
    options: RenderOptions,
}

impl Shader {
    /// Grey level seen along a camera-frame ray from the projection centre.
    fn shade(&self, ray_in_cam: &Vector3<f64>) -> f64 {
        match self.intersect(ray_in_cam) {
            Some((x, y)) if self.on_board(x, y) => {
                if self.is_dark(x, y) {
                    self.options.dark
                } else {
                    self.options.light
                }
            }
            _ => self.options.background,
        }
    }

    /// Board coordinates where the ray meets the (warped) board surface, by fixed-point
    /// iteration on the height: the warp is a gentle bow, so three steps converge far below
    /// the rendering's resolution.
    fn intersect(&self, ray_in_cam: &Vector3<f64>) -> Option<(f64, f64)> {
        if !ray_in_cam.iter().all(|c| c.is_finite()) {
            return None;
        }
        let origin = self.board_from_cam.translation;
        let direction = self.board_from_cam.rotation * ray_in_cam;
        if direction.z.abs() < 1e-12 {
            return None;
        }
        let mut height = 0.0;
        let mut hit = None;
        for _ in 0..3 {
            let lambda = (height - origin.z) / direction.z;
            if lambda <= 0.0 {
                return None;
            }
            let p = origin + direction * lambda;
            height = self.warp.dz(p.x, p.y, self.span.0, self.span.1);
            hit = Some((p.x, p.y));
        }
        hit
    }

    fn on_board(&self, x: f64, y: f64) -> bool {
        let [x0, y0, x1, y1] = self.outline;
        x >= x0 && x <= x1 && y >= y0 && y <= y1
    }

    fn is_dark(&self, x: f64, y: f64) -> bool {
        match self.geometry {
            TargetGeometry::Chessboard { cols, rows, square } => {
                let (i, j) = ((x / square).floor(), (y / square).floor());
                let inside = i >= -1.0 && j >= -1.0 && i < f64::from(cols) && j < f64::from(rows);
                inside && (i + j).rem_euclid(2.0) == 0.0
            }
            TargetGeometry::CircleGrid {
                cols,
                rows,
                spacing,
                radius,
            } => {
                let c = (x / spacing).round().clamp(0.0, f64::from(cols - 1));
                let r = (y / spacing).round().clamp(0.0, f64::from(rows - 1));
                (x - c * spacing).hypot(y - r * spacing) < radius
            }
            TargetGeometry::AsymmetricCircleGrid {
                cols,
                rows,
                spacing,
                radius,
            } => {
                let near_row = (y / spacing).floor();
                [near_row, near_row + 1.0].iter().any(|&r| {
                    let r = r.clamp(0.0, f64::from(rows - 1));
                    let shift = r.rem_euclid(2.0);
                    let c = ((x / spacing - shift) / 2.0)
                        .round()
                        .clamp(0.0, f64::from(cols - 1));
                    (x - (2.0 * c + shift) * spacing).hypot(y - r * spacing) < radius
                })
            }
            TargetGeometry::Charuco {
                squares_x,
                squares_y,
                square,
                marker,
                ..
            } => self.charuco_is_dark(x, y, squares_x, squares_y, square, marker),
            TargetGeometry::AprilGrid { .. }
            | TargetGeometry::Field3d
            | TargetGeometry::DotField { .. } => false,
        }
    }
}

impl Shader {
    /// ChArUco: square (i, j) (OpenCV's, corner 0 at its square (1, 1)'s top-left) is black when
    /// i + j is even; white squares carry marker number `rank among white squares`, row by row.
    fn charuco_is_dark(&self, x: f64, y: f64, sx: u32, sy: u32, square: f64, side: f64) -> bool {
        let (fi, fj) = ((x / square).floor() + 1.0, (y / square).floor() + 1.0);
        if fi < 0.0 || fj < 0.0 || fi >= f64::from(sx) || fj >= f64::from(sy) {
            return false;
        }
        let (i, j) = (fi as u32, fj as u32);
        if (i + j) % 2 == 0 {
            return true;
        }
        let Some(markers) = &self.markers else {
            return false;
        };
        // White squares in the rows above: rows of even j hold floor(sx / 2), odd ones the rest.
        let above = (j / 2) * sx + (j % 2) * (sx / 2);
        let index = (above + i / 2) as usize;
        let n = markers.bits_per_side;
        let cell = side / f64::from(n + 2);
        let margin = 0.5 * (square - side);
        let mx = x - (fi - 1.0) * square - margin;
        let my = y - (fj - 1.0) * square - margin;
        if mx < 0.0 || my < 0.0 || mx >= side || my >= side {
            return false;
        }
        let (cx, cy) = ((mx / cell) as u32, (my / cell) as u32);
        if cx == 0 || cy == 0 || cx > n || cy > n {
            return true;
        }
        let bit = (cy - 1) * n + (cx - 1);
        let code = markers.codes.get(index).copied().unwrap_or(0);
        (code >> (n * n - 1 - bit)) & 1 == 0
    }
}

/// Separable Gaussian blur with the kernel cut at 3 sigma and edges clamped.
fn gaussian_blur(grey: &mut [f32], width: usize, height: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let mut tmp = vec![0.0f32; grey.len()];
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    for y in 0..height {
        for x in 0..width {
            tmp[y * width + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * grey[y * width + clamp(x as isize + k as isize - radius, width)])
                .sum();
        }
    }
    for y in 0..height {
        for x in 0..width {
            grey[y * width + x] = kernel
                .iter()
                .enumerate()
                .map(|(k, w)| w * tmp[clamp(y as isize + k as isize - radius, height) * width + x])
                .sum();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel};

    fn pinhole() -> Camera {
        Camera::new(
            LensModel::Pinhole { skew: false },
            vec![500.0, 500.0, 159.5, 119.5],
            ImageSize {
                width: 320,
                height: 240,
            },
        )
        .unwrap()
    }

    /// A fronto-parallel chessboard 1 m away: the board's x = 0 corner column projects to
    /// u = 150.3. A pixel's grey level is the mean of its samples, so along a row the dark
    /// coverage summed over pixels measures how far the dark square extends: the edge sits at
    /// (right end of the window) - (summed dark fraction). With 10 x 10 samples the edge pixel's
    /// coverage is quantised to 0.1 px steps (sample offsets 0.05 px from the edge at worst) and
    /// the 8-bit rounding adds at most 0.5 / 205 px: 0.053 px bounds the error.
    #[test]
    fn edges_are_rendered_at_their_projected_sub_pixel_position() {
        let camera = pinhole();
        let rays = RayMap::new(&camera);
        let board = TargetGeometry::Chessboard {
            cols: 4,
            rows: 3,
            square: 40.0,
        };
        let x_shift = (150.3 - 159.5) / 500.0 * 1000.0;
        let pose = Rigid3 {
            rotation: nalgebra::Matrix3::identity(),
            translation: Vector3::new(x_shift, -20.0, 1000.0),
        };
        let options = RenderOptions {
            supersample: 10,
            ..RenderOptions::default()
        };
        let img = render_board(&board, &BoardWarp::default(), &rays, &pose, &options).unwrap();
        // Row 119 crosses the first row of squares (board y ~ 19 mm); from u = 140 (board
        // x = -20.6 mm, a light square) to u = 159 (x = 19.4 mm, a dark one).
        let dark_extent: f64 = (140..160)
            .map(|u| {
                let g = f64::from(img.get_pixel(u, 119)[0]);
                (options.light - g) / (options.light - options.dark)
            })
            .sum();
        let edge = 159.5 - dark_extent;
        assert!((edge - 150.3).abs() < 0.053, "edge at {edge}");
    }

    #[test]
    fn blur_and_noise_keep_the_mean_and_stay_in_range() {
        let camera = pinhole();
        let rays = RayMap::new(&camera);
        let board = TargetGeometry::CircleGrid {
            cols: 4,
            rows: 3,
            spacing: 40.0,
            radius: 12.0,
        };
        let pose = Rigid3 {
            rotation: nalgebra::Matrix3::identity(),
            translation: Vector3::new(-60.0, -40.0, 800.0),
        };
        let plain = render_board(
            &board,
            &BoardWarp::default(),
            &rays,
            &pose,
            &RenderOptions::default(),
        )
        .unwrap();
        let noisy_options = RenderOptions {
            blur_sigma_px: 1.0,
            noise_sigma: 3.0,
            ..RenderOptions::default()
        };
        let noisy =
            render_board(&board, &BoardWarp::default(), &rays, &pose, &noisy_options).unwrap();
        let mean = |img: &image::GrayImage| {
            img.pixels().map(|p| f64::from(p[0])).sum::<f64>() / img.len() as f64
        };
        // Blur preserves the mean (edges clamped); zero-mean noise shifts it by ~3/sqrt(76800).
        assert!((mean(&plain) - mean(&noisy)).abs() < 0.5);
        // A circle centre is dark, the space between circles light.
        let centre = camera
            .project(&pose.apply(&Vector3::new(40.0, 40.0, 0.0)))
            .unwrap();
        let between = camera
            .project(&pose.apply(&Vector3::new(20.0, 20.0, 0.0)))
            .unwrap();
        let at = |p: Vector2<f64>| plain.get_pixel(p.x.round() as u32, p.y.round() as u32)[0];
        assert_eq!(at(centre), 25);
        assert_eq!(at(between), 230);
    }

    #[test]
    fn invalid_supersample_is_an_error() {
        let camera = pinhole();
        let rays = RayMap::new(&camera);
        let board = TargetGeometry::Chessboard {
            cols: 4,
            rows: 3,
            square: 40.0,
        };
        let options = RenderOptions {
            supersample: 0,
            ..RenderOptions::default()
        };
        let pose = Rigid3 {
            rotation: nalgebra::Matrix3::identity(),
            translation: Vector3::new(0.0, 0.0, 500.0),
        };
        assert!(render_board(&board, &BoardWarp::default(), &rays, &pose, &options).is_err());
    }
}
