use collinear_camera::Camera;
use collinear_geom::rotation::{angle_axis_to_matrix, rz};
use collinear_geom::transform::Rigid3;
use collinear_io::{
    CameraInfo, CameraRecord, ImageObservations, ObservationSet, PointObservation, PoseRecord,
    SimulationTruth, TargetGeometry, TrueImage, TruePoint,
};
use nalgebra::{Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::board::{board_grid, board_outline, board_target};
use crate::{BoardWarp, NoiseSpec, Result, SimError, Simulation};

/// A planar-board capture: one camera, one board seen from `num_images` poses.
///
/// Poses follow good calibration practice (paper 001's network design): the board centre is put
/// at a 3 x 3 pattern of places over the sensor, tilted about a random in-plane axis by up to
/// `max_tilt_deg` from facing the camera along its line of sight, rolled by 0/90/180/270 degrees
/// when `rolls` is set, and placed at the distance where it spans a fraction in `fill` of the
/// horizontal field of view. Every pose shows all points and the pattern around them (the white border may be cut).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlanarSpec {
    /// The true camera.
    #[serde(with = "collinear_io::camera_as_record")]
    pub camera: Camera,
    /// The board (chessboard or circle grid).
    pub board: TargetGeometry,
    /// Units of the board ("mm" or "m").
    pub units: String,
    /// The board's non-flatness; the target file stays flat, the truth is warped.
    pub warp: BoardWarp,
    pub num_images: usize,
    pub max_tilt_deg: f64,
    pub rolls: bool,
    /// Range of the fraction of the horizontal field of view the board spans.
    pub fill: (f64, f64),
    pub noise: NoiseSpec,
    pub seed: u64,
}

impl PlanarSpec {
    /// The capture the tests share: `num_images` views of a flat 9 x 6 chessboard of 30 mm
    /// squares ("mm"), tilted by up to 45 degrees, rolled, spanning 0.5 to 0.8 of the field of
    /// view. Change a field with struct update syntax for a variant.
    pub fn chessboard_capture(
        camera: Camera,
        noise: NoiseSpec,
        num_images: usize,
        seed: u64,
    ) -> PlanarSpec {
        PlanarSpec {
            camera,
            board: TargetGeometry::Chessboard {
                cols: 9,
                rows: 6,
                square: 30.0,
            },
            units: "mm".into(),
            warp: BoardWarp::default(),
            num_images,
            max_tilt_deg: 45.0,
            rolls: true,
            fill: (0.5, 0.8),
            noise,
            seed,
        }
    }

    fn validate(&self) -> Result<()> {
        board_grid(&self.board)?;
        self.noise.validate()?;
        if self.num_images == 0 {
            return Err(SimError::InvalidSpec(
                "num_images must be at least 1".into(),
            ));
        }
        if !(0.0..89.0).contains(&self.max_tilt_deg) {
            return Err(SimError::InvalidSpec(format!(
                "max_tilt_deg must be in [0, 89), got {}",
                self.max_tilt_deg
            )));
        }
        let (lo, hi) = self.fill;
        if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
            return Err(SimError::InvalidSpec(format!(
                "fill must satisfy 0 < min <= max <= 1, got ({lo}, {hi})"
            )));
        }
        if !(self.warp.x_sag.is_finite() && self.warp.y_sag.is_finite()) {
            return Err(SimError::InvalidSpec("board warp must be finite".into()));
        }
        Ok(())
    }
}

/// Simulates a planar-board capture. The world frame is the board frame.
pub fn simulate_planar(spec: &PlanarSpec) -> Result<Simulation> {
    spec.validate()?;
    let (cols, rows, pitch) = board_grid(&spec.board)?;
    let target = board_target(&spec.board, &spec.units)?;
    let span = (f64::from(cols - 1) * pitch, f64::from(rows - 1) * pitch);
    let true_points: Vec<TruePoint> = target
        .points
        .iter()
        .map(|p| {
            let [x, y, _] = p.xyz;
            TruePoint {
                id: p.id,
                xyz: [x, y, spec.warp.dz(x, y, span.0, span.1)],
            }
        })
        .collect();

    let mut rng = StdRng::seed_from_u64(spec.seed);
    let mut gross_rng = StdRng::seed_from_u64(crate::noise::gross_error_seed(spec.seed));
    let placer = Placer::new(spec, cols, rows, pitch)?;
    let mut images = Vec::with_capacity(spec.num_images);
    let mut true_images = Vec::with_capacity(spec.num_images);
    let mut outliers = Vec::new();
    for index in 0..spec.num_images {
        let cam_from_board = placer.place(index, &true_points, &mut rng)?;
        let name = format!("img_{index:03}.png");
        let mut points = project_points(&spec.camera, &cam_from_board, &true_points)?;
        outliers.extend(
            spec.noise
                .corrupt(&name, &mut points, &mut rng, &mut gross_rng),
        );
        true_images.push(TrueImage {
            name: name.clone(),
            cam_from_world: PoseRecord::from(&cam_from_board),
        });
        images.push(ImageObservations {
            name,
            camera: 0,
            points,
        });
    }
    let observations = ObservationSet {
        cameras: vec![CameraInfo {
            name: "camera".into(),
            image_size: spec.camera.image_size,
        }],
        images,
    };
    let truth = SimulationTruth {
        units: spec.units.clone(),
        cameras: vec![CameraRecord::from(&spec.camera)],
        images: true_images,
        points: true_points,
        noise_sigma_px: spec.noise.sigma_px,
        outliers,
        seed: spec.seed,
    };
    Ok(Simulation {
        observations,
        target,
        truth,
    })
}

/// Exact projections of the points visible in an image (in front and inside the sensor).
pub(crate) fn project_points(
    camera: &Camera,
    cam_from_world: &Rigid3,
    points: &[TruePoint],
) -> Result<Vec<PointObservation>> {
    let mut out = Vec::with_capacity(points.len());
    for p in points {
        let p_in_cam = cam_from_world.apply(&Vector3::from(p.xyz));
        let Ok(px) = camera.project(&p_in_cam) else {
            continue;
        };
        if inside_image(camera, &px, 0.0) {
            out.push(PointObservation {
                id: p.id,
                u: px.x,
                v: px.y,
                sigma_px: None,
            });
        }
    }
    Ok(out)
}

fn inside_image(camera: &Camera, px: &Vector2<f64>, margin: f64) -> bool {
    let w = f64::from(camera.image_size.width);
    let h = f64::from(camera.image_size.height);
    px.x >= margin - 0.5
        && px.y >= margin - 0.5
        && px.x <= w - 0.5 - margin
        && px.y <= h - 0.5 - margin
}

/// The smallest rotation that turns the camera's +z onto `ray` (a unit vector in front).
fn facing(ray: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let axis = Vector3::z().cross(ray);
    let sin = axis.norm();
    if sin < 1e-12 {
        return nalgebra::Matrix3::identity();
    }
    angle_axis_to_matrix(&(axis / sin * sin.atan2(ray.z)))
}

/// Chooses board poses that satisfy the spec.
struct Placer<'a> {
    spec: &'a PlanarSpec,
    outline: [f64; 4],
    pattern_extent: [f64; 4],
    centre: Vector3<f64>,
    horizontal_fov: f64,
}

const ATTEMPTS: usize = 60;
/// Where the board centre is aimed, as fractions of the image size. The outer places lie beyond
/// where a whole board fits; placement pulls them in until it does, so boards reach the sensor's
/// corners and edges, where distortion is largest and least constrained.
const PLACES: [(f64, f64); 9] = [
    (0.5, 0.5),
    (0.1, 0.1),
    (0.9, 0.9),
    (0.9, 0.1),
    (0.1, 0.9),
    (0.5, 0.1),
    (0.5, 0.9),
    (0.1, 0.5),
    (0.9, 0.5),
];

impl<'a> Placer<'a> {
    fn new(spec: &'a PlanarSpec, cols: u32, rows: u32, pitch: f64) -> Result<Self> {
        let outline = board_outline(cols, rows, pitch);
        let centre = Vector3::new(
            0.5 * (outline[0] + outline[2]),
            0.5 * (outline[1] + outline[3]),
            0.0,
        );
        let size = spec.camera.image_size;
        let mid_v = 0.5 * (f64::from(size.height) - 1.0);
        let left = spec.camera.unproject(&Vector2::new(0.0, mid_v))?;
        let right = spec
            .camera
            .unproject(&Vector2::new(f64::from(size.width) - 1.0, mid_v))?;
        let horizontal_fov = left.angle(&right);
        let half = 0.5 * pitch;
        let pattern_extent = [
            -half,
            -half,
            f64::from(cols - 1) * pitch + half,
            f64::from(rows - 1) * pitch + half,
        ];
        Ok(Placer {
            spec,
            outline,
            pattern_extent,
            centre,
            horizontal_fov,
        })
    }

    fn place(&self, index: usize, points: &[TruePoint], rng: &mut StdRng) -> Result<Rigid3> {
        let size = self.spec.camera.image_size;
        let (w, h) = (f64::from(size.width), f64::from(size.height));
        let (fu, fv) = PLACES[index % PLACES.len()];
        let (fill_lo, fill_hi) = self.spec.fill;
        let mut fill = rng.random_range(fill_lo..=fill_hi);
        let mut pull = 1.0;
        for _ in 0..ATTEMPTS {
            let jitter_u = 0.04 * (2.0 * rng.random::<f64>() - 1.0);
            let jitter_v = 0.04 * (2.0 * rng.random::<f64>() - 1.0);
            let u = (0.5 + (fu - 0.5) * pull + jitter_u) * (w - 1.0);
            let v = (0.5 + (fv - 0.5) * pull + jitter_v) * (h - 1.0);
            let tilted = self.rotation(index, rng);
            let width = self.outline[2] - self.outline[0];
            let distance = width / (2.0 * (0.5 * fill * self.horizontal_fov).tan());
            let ray = self.spec.camera.unproject(&Vector2::new(u, v))?.normalize();
            if ray.z <= 0.0 {
                pull *= 0.9;
                continue;
            }
            // Face the board towards the camera along its line of sight, so that a board in the
            // periphery of a wide lens is tilted by the chosen amount, not seen edge-on.
            let rotation = facing(&ray) * tilted;
            let centre_in_cam = ray * distance;
            let pose = Rigid3 {
                rotation,
                translation: centre_in_cam - rotation * self.centre,
            };
            if self.fully_visible(&pose, points) {
                return Ok(pose);
            }
            fill *= 0.95;
            pull *= 0.93;
        }
        Err(SimError::CannotPlaceBoard {
            image: index,
            attempts: ATTEMPTS,
            hint: "use a smaller fill fraction, a smaller tilt, or a wider lens",
        })
    }

    /// The board's rotation relative to facing the camera squarely: rolled about the line of
    /// sight, then tilted about a random in-plane axis.
    fn rotation(&self, index: usize, rng: &mut StdRng) -> nalgebra::Matrix3<f64> {
        let roll_steps = if self.spec.rolls { (index / 3) % 4 } else { 0 };
        let roll = roll_steps as f64 * std::f64::consts::FRAC_PI_2
            + 0.1 * (2.0 * rng.random::<f64>() - 1.0);
        let axis_angle = rng.random::<f64>() * std::f64::consts::TAU;
        // Spread tilts over the range rather than clustering them at small angles.
        let tilt = self.spec.max_tilt_deg.to_radians() * rng.random::<f64>().sqrt();
        let axis = Vector3::new(axis_angle.cos(), axis_angle.sin(), 0.0);
        rz(roll) * angle_axis_to_matrix(&(axis * tilt))
    }

    /// Every target point, and the pattern half a pitch beyond the outer points (where a
    /// detector needs to see the squares or circles end), inside the image and in front.
    fn fully_visible(&self, pose: &Rigid3, points: &[TruePoint]) -> bool {
        let camera = &self.spec.camera;
        let margin_px = 2.0;
        let [x0, y0, x1, y1] = self.pattern_extent;
        let corners =
            [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(|[x, y]| Vector3::new(x, y, 0.0));
        let all_points = points.iter().map(|p| Vector3::from(p.xyz));
        corners.into_iter().chain(all_points).all(|p| {
            let p_in_cam = pose.apply(&p);
            p_in_cam.z > 0.0
                && camera
                    .project(&p_in_cam)
                    .is_ok_and(|px| inside_image(camera, &px, margin_px))
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel, OpenCvTerms};

    pub(crate) fn test_camera() -> Camera {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        Camera::new(
            model,
            vec![640.0, 638.0, 650.0, 470.0, -0.25, 0.08, 3e-4, -2e-4, -0.01],
            ImageSize {
                width: 1280,
                height: 960,
            },
        )
        .unwrap()
    }

    pub(crate) fn test_spec() -> PlanarSpec {
        PlanarSpec {
            camera: test_camera(),
            board: TargetGeometry::Chessboard {
                cols: 9,
                rows: 6,
                square: 30.0,
            },
            units: "mm".into(),
            warp: BoardWarp {
                x_sag: 1.5,
                y_sag: -0.5,
            },
            num_images: 12,
            max_tilt_deg: 40.0,
            rolls: true,
            fill: (0.35, 0.6),
            noise: NoiseSpec {
                sigma_px: 0.5,
                outlier_fraction: 0.05,
                ..NoiseSpec::default()
            },
            seed: 3,
        }
    }

    #[test]
    fn observations_are_noisy_projections_of_the_truth() {
        let spec = test_spec();
        let sim = simulate_planar(&spec).unwrap();
        assert_eq!(sim.observations.images.len(), 12);
        let outliers: std::collections::HashSet<(String, u32)> = sim
            .truth
            .outliers
            .iter()
            .map(|o| (o.image.clone(), o.id))
            .collect();
        let mut sum_sq = 0.0;
        let mut count = 0usize;
        for (image, truth) in sim.observations.images.iter().zip(&sim.truth.images) {
            // The whole board is visible in every image.
            assert_eq!(image.points.len(), 54);
            let pose = Rigid3::from(&truth.cam_from_world);
            for obs in &image.points {
                let p = sim.truth.points[obs.id as usize];
                let px = spec
                    .camera
                    .project(&pose.apply(&Vector3::from(p.xyz)))
                    .unwrap();
                let d = Vector2::new(obs.u, obs.v) - px;
                if outliers.contains(&(image.name.clone(), obs.id)) {
                    assert!(d.norm() > 5.0 - 4.0 * 0.5 * 2.0_f64.sqrt());
                } else {
                    sum_sq += d.norm_squared();
                    count += 1;
                }
            }
        }
        // Per-coordinate variance estimate from 2 * count samples: its relative standard error
        // is sqrt(2 / (2 count)) ~ 2.6% here; 4 of those bound the test.
        let sigma = (sum_sq / (2 * count) as f64).sqrt();
        let rel_se = (1.0 / count as f64).sqrt();
        assert!(
            (sigma / 0.5 - 1.0).abs() < 4.0 * rel_se,
            "noise sigma {sigma}"
        );
        // About 5% outliers: binomial with n = 648, sd ~ 5.5.
        let n = sim.observations.num_observations() as f64;
        let expected = 0.05 * n;
        assert!(
            (sim.truth.outliers.len() as f64 - expected).abs() < 4.0 * (n * 0.05 * 0.95).sqrt()
        );
    }

    #[test]
    fn poses_vary_tilt_roll_and_cover_the_sensor() {
        let sim = simulate_planar(&test_spec()).unwrap();
        let mut rolls = std::collections::HashSet::new();
        let mut max_tilt: f64 = 0.0;
        let mut quadrants = [false; 4];
        for (image, truth) in sim.observations.images.iter().zip(&sim.truth.images) {
            let pose = Rigid3::from(&truth.cam_from_world);
            // Tilt: the board normal against the line of sight to the board's centre.
            let normal = pose.rotation * Vector3::z();
            let centre = pose.apply(&Vector3::new(120.0, 75.0, 0.0));
            let sight = centre.normalize();
            max_tilt = max_tilt.max(normal.dot(&sight).clamp(-1.0, 1.0).acos().to_degrees());
            let x_axis = pose.rotation * Vector3::x();
            let roll = x_axis.y.atan2(x_axis.x).to_degrees();
            rolls.insert(((roll / 90.0).round() as i64).rem_euclid(4));
            for p in &image.points {
                let q = usize::from(p.u > 640.0) + 2 * usize::from(p.v > 480.0);
                quadrants[q] = true;
            }
        }
        assert!(rolls.len() >= 3, "rolls {rolls:?}");
        assert!(
            max_tilt > 20.0 && max_tilt <= 40.0 + 1e-9,
            "max tilt {max_tilt}"
        );
        assert!(quadrants.iter().all(|q| *q));
    }

    #[test]
    fn same_seed_same_simulation() {
        let a = simulate_planar(&test_spec()).unwrap();
        let b = simulate_planar(&test_spec()).unwrap();
        assert_eq!(a.observations, b.observations);
        assert_eq!(a.truth, b.truth);
    }

    #[test]
    fn warp_moves_the_true_points_not_the_target() {
        let sim = simulate_planar(&test_spec()).unwrap();
        assert!(sim.target.points.iter().all(|p| p.xyz[2] == 0.0));
        // Corners do not move. With x_sag = 1.5 and y_sag = -0.5 the highest points are in the
        // middle column (xr = 0) on the first and last rows (yr = +-1): 1.5. The lowest are on
        // the first and last columns (xr = +-1) in the two middle rows (yr = +-0.2):
        // -0.5 * (1 - 0.04) = -0.48.
        assert_eq!(sim.truth.points[0].xyz[2], 0.0);
        let z = sim.truth.points.iter().map(|p| p.xyz[2]);
        let max_z = z.clone().fold(f64::MIN, f64::max);
        let min_z = z.fold(f64::MAX, f64::min);
        assert!((max_z - 1.5).abs() < 1e-12, "max z {max_z}");
        assert!((min_z + 0.48).abs() < 1e-12, "min z {min_z}");
    }

    #[test]
    fn bad_specs_are_rejected_with_a_reason() {
        let mut spec = test_spec();
        spec.num_images = 0;
        assert!(matches!(
            simulate_planar(&spec),
            Err(SimError::InvalidSpec(_))
        ));
        let mut spec = test_spec();
        spec.noise.sigma_px = f64::NAN;
        assert!(matches!(
            simulate_planar(&spec),
            Err(SimError::InvalidSpec(_))
        ));
        let mut spec = test_spec();
        spec.board = TargetGeometry::Chessboard {
            cols: 1,
            rows: 6,
            square: 30.0,
        };
        assert!(matches!(
            simulate_planar(&spec),
            Err(SimError::InvalidSpec(_))
        ));
        let mut spec = test_spec();
        spec.fill = (0.9, 0.2);
        assert!(matches!(
            simulate_planar(&spec),
            Err(SimError::InvalidSpec(_))
        ));
    }
}
