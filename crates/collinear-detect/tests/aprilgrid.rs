//! AprilGrid detection: rendered Kalibr boards with exact truth, real images, bad input.
//!
//! The renderer here is test-only (collinear-sim renders chessboards and circle grids): it prints
//! Kalibr's layout (tag36h11 codes from kornia-apriltag's codebook, 2-bit black border, black
//! squares at every gap crossing) in the board frame of the module docs (x right, y up, tag image
//! "up" = board +y), supersampled through a `collinear_camera::Camera`. That the printed
//! orientation is Kalibr's is checked on real Kalibr prints (EuRoC.png: the labelled corners fit
//! one smooth board-to-image map), and the render/label agreement by the RMS test itself (a
//! permuted corner would be off by a tag side).
//!
//! Accuracy bounds: as for the chessboard (tests/chessboard_synthetic.rs), supersampling n x n
//! quantises each edge pixel's coverage, a few hundredths of a pixel after the fit averages a
//! window; the window here is smaller (0.14 of the tag side, a few pixels) so the bounds are
//! looser: RMS 0.05 px clean, 0.08 px with blur, noise or distortion; max 0.3 px. Measured
//! (4 views, 144 corners each): clean n = 6 RMS 0.015 px; blur 1 + noise 3 RMS 0.022 px;
//! k1 = -0.2 + blur 0.7 RMS 0.015 px; partial views RMS 0.011 px; kornia's quad corners
//! (the start points) RMS 1.5 px.

mod common;

use std::path::{Path, PathBuf};

use collinear_camera::Camera;
use collinear_detect::{
    detect_aprilgrid, load_gray, AprilGridDetection, AprilGridOptions, AprilGridSpec, DetectError,
};
use collinear_geom::transform::Rigid3;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Kalibr's board shading in board coordinates.
struct Board {
    spec: AprilGridSpec,
    codes: Vec<usize>,
    bit_x: Vec<i8>,
    bit_y: Vec<i8>,
    /// White paper around the outer corner squares, board units.
    margin: f64,
}

impl Board {
    fn new(spec: AprilGridSpec) -> Board {
        let f = kornia_apriltag::family::TagFamily::tag36_h11().unwrap();
        let margin = spec.tag_size * 0.5;
        Board {
            spec,
            codes: f.code_data.clone(),
            bit_x: f.bit_x.clone(),
            bit_y: f.bit_y.clone(),
            margin,
        }
    }

    /// Grey level at board point (x, y): 25 black, 230 white, 110 off the board.
    fn shade(&self, x: f64, y: f64) -> f64 {
        let s = &self.spec;
        let gap = s.tag_size * s.tag_spacing_ratio;
        let pitch = s.tag_size + gap;
        let (cols, rows) = (i64::from(s.cols), i64::from(s.rows));
        let c = (x / pitch).floor() as i64;
        let r = (y / pitch).floor() as i64;
        let (lx, ly) = (x - c as f64 * pitch, y - r as f64 * pitch);
        let (black, white) = (25.0, 230.0);
        if lx < s.tag_size && ly < s.tag_size && (0..cols).contains(&c) && (0..rows).contains(&r) {
            let cx = ((lx / s.tag_size * 10.0).floor() as i64).clamp(0, 9);
            // Tag image rows run down, board y up.
            let cy = 9 - ((ly / s.tag_size * 10.0).floor() as i64).clamp(0, 9);
            if !(2..8).contains(&cx) || !(2..8).contains(&cy) {
                return black;
            }
            let id = s.first_id as usize + (r * cols + c) as usize;
            let code = self.codes[id];
            for i in 0..36 {
                if i64::from(self.bit_x[i]) + 1 == cx && i64::from(self.bit_y[i]) + 1 == cy {
                    return if (code >> (35 - i)) & 1 == 1 {
                        white
                    } else {
                        black
                    };
                }
            }
            return black;
        }
        if lx >= s.tag_size
            && ly >= s.tag_size
            && (-1..cols).contains(&c)
            && (-1..rows).contains(&r)
        {
            return black;
        }
        let (w, h) = (cols as f64 * pitch, rows as f64 * pitch);
        let m = self.margin;
        if x >= -gap - m && y >= -gap - m && x <= w + m && y <= h + m {
            white
        } else {
            110.0
        }
    }
}

/// The ray of every pixel centre, per camera (a distorted camera's unprojection iterates: compute
/// each map once).
fn ray_map(camera: &Camera) -> std::sync::Arc<Vec<Vector3<f64>>> {
    use std::sync::{Arc, Mutex, OnceLock};
    type Maps = Vec<(Vec<f64>, Arc<Vec<Vector3<f64>>>)>;
    static CACHE: OnceLock<Mutex<Maps>> = OnceLock::new();
    let key = camera.params.clone();
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    if let Some((_, r)) = cache.lock().unwrap().iter().find(|(k, _)| *k == key) {
        return r.clone();
    }
    let (w, h) = (
        camera.image_size.width as usize,
        camera.image_size.height as usize,
    );
    use rayon::prelude::*;
    let rays: Vec<Vector3<f64>> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            camera
                .unproject(&Vector2::new((i % w) as f64, (i / w) as f64))
                .unwrap_or(Vector3::repeat(f64::NAN))
        })
        .collect();
    let rays = Arc::new(rays);
    cache.lock().unwrap().push((key, rays.clone()));
    rays
}

/// Renders `board` through `camera` at `cam_from_board`: n x n samples per pixel, rays
/// interpolated bilinearly between unprojected pixel centres (as collinear-sim's RayMap), then
/// Gaussian blur and noise.
fn render(
    board: &Board,
    camera: &Camera,
    cam_from_board: &Rigid3,
    n: u32,
    blur: f64,
    noise: f64,
    seed: u64,
) -> image::GrayImage {
    let (w, h) = (
        camera.image_size.width as usize,
        camera.image_size.height as usize,
    );
    let rays = ray_map(camera);
    let ray_at = |u: f64, v: f64| {
        let u0 = (u.floor().max(0.0) as usize).min(w - 2);
        let v0 = (v.floor().max(0.0) as usize).min(h - 2);
        let (a, b) = (u - u0 as f64, v - v0 as f64);
        let at = |du: usize, dv: usize| rays[(v0 + dv) * w + u0 + du];
        (at(0, 0) * (1.0 - a) + at(1, 0) * a) * (1.0 - b)
            + (at(0, 1) * (1.0 - a) + at(1, 1) * a) * b
    };
    let board_from_cam = cam_from_board.inverse();
    let origin = board_from_cam.translation;
    let mut grey = vec![0.0f32; w * h];
    use rayon::prelude::*;
    grey.par_iter_mut().enumerate().for_each(|(i, g)| {
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let mut sum = 0.0;
        for sv in 0..n {
            for su in 0..n {
                let du = (f64::from(su) + 0.5) / f64::from(n) - 0.5;
                let dv = (f64::from(sv) + 0.5) / f64::from(n) - 0.5;
                let d = board_from_cam.rotation * ray_at(u + du, v + dv);
                let lambda = -origin.z / d.z;
                sum += if lambda.is_finite() && lambda > 0.0 {
                    board.shade(origin.x + lambda * d.x, origin.y + lambda * d.y)
                } else {
                    110.0
                };
            }
        }
        *g = (sum / f64::from(n * n)) as f32;
    });
    if blur > 0.0 {
        let r = raster_blur(&grey, w, h, blur);
        grey = r;
    }
    if noise > 0.0 {
        let normal = Normal::new(0.0, noise).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        for g in grey.iter_mut() {
            *g += normal.sample(&mut rng) as f32;
        }
    }
    image::GrayImage::from_raw(
        w as u32,
        h as u32,
        grey.iter()
            .map(|g| g.round().clamp(0.0, 255.0) as u8)
            .collect(),
    )
    .unwrap()
}

fn raster_blur(data: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-radius..=radius)
        .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let total: f32 = k.iter().sum();
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0f32; src.len()];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (j, kv) in k.iter().enumerate() {
                    let o = j as isize - radius;
                    let (xx, yy) = if horizontal {
                        ((x as isize + o).clamp(0, w as isize - 1) as usize, y)
                    } else {
                        (x, (y as isize + o).clamp(0, h as isize - 1) as usize)
                    };
                    s += kv * src[yy * w + xx];
                }
                out[y * w + x] = s / total;
            }
        }
        out
    };
    pass(&pass(data, true), false)
}

/// The board's centre at `centre_in_cam`, facing the camera (board z towards it), rotated by
/// `roll` about the optical axis after tilts about x and y (radians).
fn pose(
    spec: &AprilGridSpec,
    roll: f64,
    tilt_x: f64,
    tilt_y: f64,
    centre_in_cam: [f64; 3],
) -> Rigid3 {
    let facing = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), roll)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt_x)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), tilt_y);
    let r = r.matrix() * facing;
    let pitch = spec.tag_size * (1.0 + spec.tag_spacing_ratio);
    let centre_in_board = Vector3::new(
        (f64::from(spec.cols) * pitch - spec.tag_size * spec.tag_spacing_ratio) / 2.0,
        (f64::from(spec.rows) * pitch - spec.tag_size * spec.tag_spacing_ratio) / 2.0,
        0.0,
    );
    Rigid3::new(r, Vector3::from(centre_in_cam) - r * centre_in_board)
}

/// Distances of the refined corners to their exact projections.
fn corner_errors(det: &AprilGridDetection, camera: &Camera, cam_from_board: &Rigid3) -> Vec<f64> {
    det.corners
        .iter()
        .filter(|c| c.refined)
        .map(|c| {
            let p = det.spec.point_in_board(c.id).unwrap();
            let truth = camera.project(&cam_from_board.apply(&p)).unwrap();
            (c.pixel - truth).norm()
        })
        .collect()
}

fn rms(d: &[f64]) -> f64 {
    (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt()
}

fn spec() -> AprilGridSpec {
    AprilGridSpec {
        cols: 6,
        rows: 6,
        tag_size: 30.0,
        tag_spacing_ratio: 0.3,
        first_id: 0,
    }
}

/// Renders the 6 x 6 board in a few poses (at least `min_tags` tags decoded in each) and returns
/// (RMS, max) of the refined corners against their exact projections. On perfectly sharp
/// renders kornia-apriltag misses a few tags (a tag's black square and the gap's corner squares
/// meet in single pixels there); with 0.7 px of blur it finds all.
fn scenario(
    name: &str,
    camera: &Camera,
    n: u32,
    blur: f64,
    noise: f64,
    min_tags: usize,
) -> (f64, f64) {
    let spec = spec();
    let board = Board::new(spec.clone());
    let poses = [
        (0.1, 0.3, -0.2, [5.0, -3.0, 420.0]),
        (2.0, -0.5, 0.3, [-10.0, 8.0, 450.0]),
        (-1.0, 0.2, 0.6, [0.0, 0.0, 470.0]),
        (3.0, 0.6, 0.1, [12.0, -6.0, 440.0]),
    ];
    let mut all = Vec::new();
    let mut unrefined = 0;
    for (k, &(roll, tx, ty, centre)) in poses.iter().enumerate() {
        let cam_from_board = pose(&spec, roll, tx, ty, centre);
        let img = render(&board, camera, &cam_from_board, n, blur, noise, k as u64);
        let det = detect_aprilgrid(&img, &spec, &AprilGridOptions::default())
            .unwrap()
            .unwrap_or_else(|| panic!("{name}: no tags in view {k}"));
        eprintln!("{name} view {k}: {} of 36 tags", det.tag_ids.len());
        assert!(
            det.tag_ids.len() >= min_tags,
            "{name} view {k}: tags {:?}",
            det.tag_ids
        );
        unrefined += det.corners.iter().filter(|c| !c.refined).count();
        all.extend(corner_errors(&det, camera, &cam_from_board));
    }
    let max = all.iter().cloned().fold(0.0, f64::max);
    let r = rms(&all);
    eprintln!(
        "{name}: {} refined corners ({unrefined} not), RMS {r:.4} px, max {max:.4} px",
        all.len()
    );
    // A corner may stay unrefined (its fit refused); at most 2 %.
    assert!(
        unrefined * 50 <= all.len() + unrefined,
        "{name}: {unrefined} corners left unrefined"
    );
    (r, max)
}

#[test]
fn rendered_boards_clean_are_found_to_hundredths_of_a_pixel() {
    let camera = common::pinhole(640, 480, 520.0);
    let (r, max) = scenario("pinhole clean n=6", &camera, 6, 0.0, 0.0, 30);
    assert!(r < 0.05 && max < 0.3, "RMS {r}, max {max}");
}

#[test]
fn rendered_boards_blurred_noisy_and_distorted() {
    let camera = common::pinhole(640, 480, 520.0);
    let (r, max) = scenario("pinhole blur 1.0 noise 3", &camera, 6, 1.0, 3.0, 36);
    assert!(r < 0.08 && max < 0.3, "RMS {r}, max {max}");
    let camera = common::distorted(640, 480, 520.0);
    let (r, max) = scenario("distorted (k1 -0.2) blur 0.7", &camera, 6, 0.7, 0.0, 36);
    assert!(r < 0.08 && max < 0.3, "RMS {r}, max {max}");
}

/// The quad fit's corners (kornia-apriltag, converted to collinear's pixel convention) against the
/// truth: checks the -0.5 px conversion (the mean offset would be +0.5 px per axis without it)
/// and shows what the saddle refinement gains.
#[test]
fn kornia_pixel_convention_is_converted() {
    let camera = common::pinhole(640, 480, 520.0);
    let spec = spec();
    let board = Board::new(spec.clone());
    let cam_from_board = pose(&spec, 0.4, 0.3, -0.2, [0.0, 0.0, 430.0]);
    let img = render(&board, &camera, &cam_from_board, 8, 0.0, 0.0, 0);
    let det = detect_aprilgrid(&img, &spec, &AprilGridOptions::default())
        .unwrap()
        .unwrap();
    let mut mean = Vector2::zeros();
    let mut quad = Vec::new();
    let mut refined = Vec::new();
    for c in &det.corners {
        let p = spec.point_in_board(c.id).unwrap();
        let truth = camera.project(&cam_from_board.apply(&p)).unwrap();
        refined.push((c.pixel - truth).norm());
    }
    for c in collinear_detect_quad_corners(&img, &spec) {
        let p = spec.point_in_board(c.0).unwrap();
        let truth = camera.project(&cam_from_board.apply(&p)).unwrap();
        mean += c.1 - truth;
        quad.push((c.1 - truth).norm());
    }
    mean /= quad.len() as f64;
    eprintln!(
        "quad-fit corners: RMS {:.3} px, mean offset ({:.3}, {:.3}) px; refined: RMS {:.4} px",
        rms(&quad),
        mean.x,
        mean.y,
        rms(&refined)
    );
    assert!(mean.norm() < 0.15, "mean offset {mean:?}: pixel convention");
    assert!(rms(&refined) < rms(&quad));
}

/// The quad-fit corners (kornia-apriltag's homography, corner k at the C library's p[k]) in
/// collinear's convention, as the library computes its start points.
fn collinear_detect_quad_corners(
    img: &image::GrayImage,
    spec: &AprilGridSpec,
) -> Vec<(u32, Vector2<f64>)> {
    use kornia_apriltag::family::{TagFamily, TagFamilyKind};
    let mut f = TagFamily::tag36_h11().unwrap();
    f.width_at_border = 10;
    f.total_width = 12;
    f.bit_x = f.bit_x.iter().map(|b| b + 1).collect();
    f.bit_y = f.bit_y.iter().map(|b| b + 1).collect();
    f.sharpening_buffer = kornia_apriltag::decoder::SharpeningBuffer::new(144);
    let size = kornia_image::ImageSize {
        width: img.width() as usize,
        height: img.height() as usize,
    };
    let src = kornia_image::Image::<u8, 1>::new(size, img.as_raw().clone()).unwrap();
    let cfg =
        kornia_apriltag::DecodeTagsConfig::new(vec![TagFamilyKind::Custom(f.into())]).unwrap();
    let mut dec = kornia_apriltag::AprilTagDecoder::new(cfg, size).unwrap();
    let mut out = Vec::new();
    for d in dec.decode(&src).unwrap() {
        let id = u32::from(d.id) - spec.first_id;
        for (k, (tx, ty)) in [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]
            .into_iter()
            .enumerate()
        {
            let p = d.quad.homography_project(tx, ty);
            out.push((
                4 * id + k as u32,
                Vector2::new(f64::from(p.x) - 0.5, f64::from(p.y) - 0.5),
            ));
        }
    }
    out
}

#[test]
fn partial_views_give_the_tags_in_view_with_correct_ids() {
    let camera = common::pinhole(640, 480, 520.0);
    let spec = spec();
    let board = Board::new(spec.clone());
    // Board centre far to the right and below: about half of it is outside the image.
    for (k, centre) in [[150.0, 40.0, 420.0], [-140.0, -90.0, 400.0]]
        .iter()
        .enumerate()
    {
        let cam_from_board = pose(&spec, 0.3, 0.2, 0.1, *centre);
        let img = render(&board, &camera, &cam_from_board, 6, 0.7, 2.0, k as u64);
        let det = detect_aprilgrid(&img, &spec, &AprilGridOptions::default())
            .unwrap()
            .unwrap();
        // Tags wholly inside the image (with a 2 px margin) must all be found.
        let inside = (0..36u32)
            .filter(|&t| {
                (0..4).all(|c| {
                    let p = spec.point_in_board(4 * t + c).unwrap();
                    let q = camera.project(&cam_from_board.apply(&p)).unwrap();
                    q.x > 2.0 && q.y > 2.0 && q.x < 637.0 && q.y < 477.0
                })
            })
            .count();
        let d = corner_errors(&det, &camera, &cam_from_board);
        let unrefined = det.corners.iter().filter(|c| !c.refined).count();
        eprintln!(
            "partial view {k}: {} tags found ({inside} wholly inside), {} refined corners ({unrefined} not), RMS {:.4} px, max {:.4} px",
            det.tag_ids.len(),
            d.len(),
            rms(&d),
            d.iter().cloned().fold(0.0, f64::max)
        );
        assert!(det.tag_ids.len() >= inside && det.tag_ids.len() < 36);
        assert!(rms(&d) < 0.08, "RMS {}", rms(&d));
        assert!(d.iter().all(|&e| e < 0.3));
        let obs = det.to_observations("partial", 0, Some(0.1));
        assert_eq!(obs.points.len(), d.len());
        assert!(obs.points.windows(2).all(|w| w[0].id < w[1].id));
    }
}

#[test]
fn blank_tiny_and_wrong_inputs() {
    let spec = AprilGridSpec::default();
    let o = AprilGridOptions::default();
    for (w, h) in [(1, 1), (5, 3), (11, 40), (64, 64), (640, 480)] {
        for value in [0u8, 128, 255] {
            let img = image::GrayImage::from_pixel(w, h, image::Luma([value]));
            assert!(detect_aprilgrid(&img, &spec, &o).unwrap().is_none());
        }
    }
    // A chessboard has quads but no codes.
    let chess = image::GrayImage::from_fn(320, 240, |x, y| {
        image::Luma([if (x / 20 + y / 20) % 2 == 0 { 30 } else { 220 }])
    });
    assert!(detect_aprilgrid(&chess, &spec, &o).unwrap().is_none());
    let empty = image::GrayImage::new(0, 0);
    assert!(matches!(
        detect_aprilgrid(&empty, &spec, &o),
        Err(DetectError::InvalidInput(_))
    ));
    let bad = AprilGridSpec {
        cols: 0,
        ..spec.clone()
    };
    let img = image::GrayImage::new(64, 64);
    assert!(detect_aprilgrid(&img, &bad, &o).is_err());
    let too_many = AprilGridSpec {
        cols: 30,
        rows: 30,
        ..spec.clone()
    };
    assert!(detect_aprilgrid(&img, &too_many, &o).is_err());
    let bad_options = AprilGridOptions {
        decimations: vec![],
        ..o.clone()
    };
    assert!(detect_aprilgrid(&img, &spec, &bad_options).is_err());
}

#[test]
fn kalibr_board_coordinates_match_yac_csv() {
    // yac's CSV rows give (tag_id, corner_idx) with their board points: check ours on every row.
    let Some(dir) = data_dir() else { return };
    let csv = dir.join(
        "yac_euroc_aprilgrid/yac/tests/test_data/calib/cam_april/cam0/1403709385487836928.csv",
    );
    let text = std::fs::read_to_string(csv).unwrap();
    let spec = AprilGridSpec {
        tag_size: 0.088,
        ..AprilGridSpec::default()
    };
    let mut rows = 0;
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<f64> = line.split(',').map(|s| s.trim().parse().unwrap()).collect();
        let (tag, corner) = (f[10] as u32, f[11] as u32);
        let p = spec.point_in_board(4 * tag + corner).unwrap();
        assert!((p - Vector3::new(f[7], f[8], f[9])).norm() < 1e-6, "{line}");
        rows += 1;
    }
    assert!(rows > 0);
}

fn data_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: real data not found at {}", dir.display());
        None
    }
}

/// RMS residual of a homography (DLT) from board to image over the detected corners.
fn homography_rms(det: &AprilGridDetection) -> f64 {
    let pts: Vec<(Vector2<f64>, Vector2<f64>)> = det
        .corners
        .iter()
        .filter(|c| c.refined)
        .map(|c| {
            let p = det.spec.point_in_board(c.id).unwrap();
            (Vector2::new(p.x, p.y), c.pixel)
        })
        .collect();
    let mut a = nalgebra::DMatrix::<f64>::zeros(2 * pts.len(), 9);
    for (i, (b, q)) in pts.iter().enumerate() {
        let (x, y, u, v) = (b.x, b.y, q.x, q.y);
        a.row_mut(2 * i)
            .copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u]);
        a.row_mut(2 * i + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v]);
    }
    let svd = (a.transpose() * &a).symmetric_eigen();
    let k = svd.eigenvalues.imin();
    let h = svd.eigenvectors.column(k);
    let d: Vec<f64> = pts
        .iter()
        .map(|(b, q)| {
            let w = h[6] * b.x + h[7] * b.y + h[8];
            let p = Vector2::new(
                (h[0] * b.x + h[1] * b.y + h[2]) / w,
                (h[3] * b.x + h[4] * b.y + h[5]) / w,
            );
            (p - q).norm()
        })
        .collect();
    rms(&d)
}

#[test]
fn real_aprilgrid_images() {
    let Some(dir) = data_dir() else { return };
    let dir = dir.join("aprilgrid_rs_testimages/tests/data");
    let spec = AprilGridSpec::default();
    let o = AprilGridOptions::default();
    let mut found = std::collections::BTreeMap::new();
    for name in [
        "EuRoC",
        "TUM_VI",
        "iphone",
        "r45",
        "right",
        "top",
        "top_right",
        "two_boards",
    ] {
        let img = load_gray(dir.join(format!("{name}.png"))).unwrap();
        let t = std::time::Instant::now();
        let det = detect_aprilgrid(&img, &spec, &o).unwrap();
        let (tags, refined, total) = det.as_ref().map_or((0, 0, 0), |d| {
            (
                d.tag_ids.len(),
                d.corners.iter().filter(|c| c.refined).count(),
                d.corners.len(),
            )
        });
        eprintln!(
            "{name}: {tags} tags, {refined} of {total} corners refined, in {:?}",
            t.elapsed()
        );
        found.insert(name, det);
    }
    // EuRoC.png is a whole, sharp Kalibr print: all tags, and the labels fit one board-to-image
    // map (the lens' distortion is mild near the centre): a corner labelled with another id
    // would be off by a tag side (~35 px).
    let euroc = found["EuRoC"].as_ref().unwrap();
    assert_eq!(euroc.tag_ids.len(), 36);
    let h = homography_rms(euroc);
    eprintln!("EuRoC: homography residual {h:.3} px");
    assert!(h < 3.0, "homography residual {h}");
    for name in ["TUM_VI", "iphone", "right"] {
        let n = found[name].as_ref().map_or(0, |d| d.tag_ids.len());
        assert!(n >= 20, "{name}: only {n} tags");
    }
    // r45.png: the board rolled by 45 degrees (and small tags under a fisheye): rotation is no
    // obstacle to decoding.
    let r45 = found["r45"].as_ref().map_or(0, |d| d.tag_ids.len());
    assert!(r45 >= 10, "r45: only {r45} tags");
    // two_boards.png: two 6 x 6 boards, ids 0..35 and 36..71: one spec per board.
    let left = found["two_boards"].as_ref().unwrap();
    let img = load_gray(dir.join("two_boards.png")).unwrap();
    let right = detect_aprilgrid(
        &img,
        &AprilGridSpec {
            first_id: 36,
            ..spec.clone()
        },
        &o,
    )
    .unwrap()
    .unwrap();
    eprintln!(
        "two_boards: first_id 0 -> {} tags, first_id 36 -> {} tags",
        left.tag_ids.len(),
        right.tag_ids.len()
    );
    assert!(left.tag_ids.iter().all(|&t| t < 36));
    assert!(right.tag_ids.iter().all(|&t| (36..72).contains(&t)));
    assert!(right.corners.iter().all(|c| c.id < 144));
    let cl = left.corners.iter().map(|c| c.pixel.x).sum::<f64>() / left.corners.len() as f64;
    let cr = right.corners.iter().map(|c| c.pixel.x).sum::<f64>() / right.corners.len() as f64;
    assert!((cl - cr).abs() > 300.0, "the boards are side by side");
}
