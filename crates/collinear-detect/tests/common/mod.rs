//! Shared helpers of the integration tests: cameras, rendered boards and their exact truth.
#![allow(dead_code)]

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_geom::transform::Rigid3;
use collinear_io::TargetGeometry;
use collinear_sim::{simulate_planar, BoardWarp, NoiseSpec, PlanarSpec};
use nalgebra::Vector2;

pub fn pinhole(width: u32, height: u32, f: f64) -> Camera {
    Camera::new(
        LensModel::Pinhole { skew: false },
        vec![
            f,
            f,
            (f64::from(width) - 1.0) / 2.0 + 3.2,
            (f64::from(height) - 1.0) / 2.0 - 2.1,
        ],
        ImageSize { width, height },
    )
    .unwrap()
}

/// An OpenCV-model camera with strong barrel distortion (k1 = -0.2).
pub fn distorted(width: u32, height: u32, f: f64) -> Camera {
    let model = LensModel::OpenCv(OpenCvTerms {
        k3: false,
        rational: false,
        thin_prism: false,
        tilt: false,
    });
    Camera::new(
        model,
        vec![
            f,
            f * 1.002,
            (f64::from(width) - 1.0) / 2.0 + 4.0,
            (f64::from(height) - 1.0) / 2.0 - 3.0,
            -0.2,
            0.03,
            2e-4,
            -1e-4,
        ],
        ImageSize { width, height },
    )
    .unwrap()
}

/// Poses of a simulated planar capture and the exact projections of the board points.
pub struct View {
    pub cam_from_board: Rigid3,
    pub truth: Vec<Vector2<f64>>,
}

pub fn views(
    camera: &Camera,
    board: &TargetGeometry,
    n: usize,
    max_tilt_deg: f64,
    rolls: bool,
    seed: u64,
) -> Vec<View> {
    let spec = PlanarSpec {
        camera: camera.clone(),
        board: board.clone(),
        units: "mm".into(),
        warp: BoardWarp::default(),
        num_images: n,
        max_tilt_deg,
        rolls,
        fill: (0.45, 0.7),
        noise: NoiseSpec {
            sigma_px: 0.0,
            outlier_fraction: 0.0,
            ..NoiseSpec::default()
        },
        seed,
    };
    let sim = simulate_planar(&spec).unwrap();
    sim.truth
        .images
        .iter()
        .zip(&sim.observations.images)
        .map(|(t, o)| {
            let mut pts = o.points.clone();
            pts.sort_by_key(|p| p.id);
            View {
                cam_from_board: Rigid3::from(&t.cam_from_world),
                truth: pts.iter().map(|p| Vector2::new(p.u, p.v)).collect(),
            }
        })
        .collect()
}

/// RMS and maximum of the distances between detected and true points, id by id.
pub fn errors(detected: &[Vector2<f64>], truth: &[Vector2<f64>]) -> (f64, f64) {
    assert_eq!(detected.len(), truth.len());
    let d: Vec<f64> = detected
        .iter()
        .zip(truth)
        .map(|(a, b)| (a - b).norm())
        .collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().cloned().fold(0.0, f64::max))
}

/// Exact projections of the `cols x rows` board points, `pitch` apart, in id order.
pub fn project_board(
    camera: &Camera,
    pose: &Rigid3,
    cols: u32,
    rows: u32,
    pitch: f64,
) -> Vec<Vector2<f64>> {
    (0..rows)
        .flat_map(|r| (0..cols).map(move |c| (c, r)))
        .map(|(c, r)| {
            let p = nalgebra::Vector3::new(f64::from(c) * pitch, f64::from(r) * pitch, 0.0);
            camera.project(&pose.apply(&p)).unwrap()
        })
        .collect()
}

/// A board pose: rotation `roll` about the optical axis after tilts about x and y (radians),
/// the board's centre at `centre_in_cam`.
pub fn pose(
    roll: f64,
    tilt_x: f64,
    tilt_y: f64,
    centre_in_cam: [f64; 3],
    span: (f64, f64),
) -> Rigid3 {
    use nalgebra::{Rotation3, Vector3};
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), roll)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt_x)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), tilt_y);
    let centre_in_board = Vector3::new(span.0 / 2.0, span.1 / 2.0, 0.0);
    let t = Vector3::from(centre_in_cam) - r * centre_in_board;
    Rigid3::new(*r.matrix(), t)
}
