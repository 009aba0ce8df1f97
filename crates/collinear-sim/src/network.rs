use collinear_camera::Camera;
use collinear_geom::rotation::rz;
use collinear_geom::transform::Rigid3;
use collinear_io::{
    CameraInfo, CameraRecord, ImageObservations, ObservationSet, PointRole, PoseRecord,
    SimulationTruth, TargetField, TargetGeometry, TargetPoint, TrueImage, TruePoint,
};
use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::planar::project_points;
use crate::{NoiseSpec, Result, SimError, Simulation};

/// A photogrammetric network: a 3D target field (points over a rectangle `extent` with heights up
/// to `relief`, z up) and `num_stations` convergent stations on a ring around it, all aimed at the
/// field's centre from `distance` away at `elevation_deg` above the field plane. With `rolls`,
/// every second station is rolled by 90 degrees, as self-calibration needs.
///
/// Roles: `num_control` control and `num_check` check points are picked spread over the field
/// (farthest-point order). Their target coordinates are the truth plus Gaussian survey noise of
/// `survey_sigma`, which the target file states; free points get approximate coordinates (truth
/// plus noise of `free_approx_sigma`), as an initial triangulation would give. Occlusion is not
/// modelled: every point in front of a camera and inside its sensor is observed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NetworkSpec {
    #[serde(with = "collinear_io::camera_as_record")]
    pub camera: Camera,
    pub units: String,
    pub num_points: usize,
    pub extent: [f64; 2],
    pub relief: f64,
    pub num_stations: usize,
    pub distance: f64,
    pub elevation_deg: f64,
    pub rolls: bool,
    pub num_control: usize,
    pub num_check: usize,
    pub survey_sigma: f64,
    pub free_approx_sigma: f64,
    pub noise: NoiseSpec,
    pub seed: u64,
}

impl NetworkSpec {
    fn validate(&self) -> Result<()> {
        self.noise.validate()?;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        let problems = [
            (self.num_points < 4, "num_points must be at least 4"),
            (self.num_stations < 2, "num_stations must be at least 2"),
            (
                self.num_control + self.num_check > self.num_points,
                "num_control + num_check must not exceed num_points",
            ),
            (
                !(positive(self.extent[0]) && positive(self.extent[1])),
                "extent must be positive",
            ),
            (!non_negative(self.relief), "relief must be >= 0"),
            (!positive(self.distance), "distance must be positive"),
            (
                !(self.elevation_deg > 0.0 && self.elevation_deg <= 90.0),
                "elevation_deg must be in (0, 90]",
            ),
            (
                !(non_negative(self.survey_sigma) && non_negative(self.free_approx_sigma)),
                "survey_sigma and free_approx_sigma must be >= 0",
            ),
        ];
        match problems.iter().find(|(bad, _)| *bad) {
            Some((_, what)) => Err(SimError::InvalidSpec((*what).into())),
            None => Ok(()),
        }
    }
}

/// Simulates a convergent photogrammetric network. The world frame is the field's: z up.
pub fn simulate_network(spec: &NetworkSpec) -> Result<Simulation> {
    spec.validate()?;
    let mut rng = StdRng::seed_from_u64(spec.seed);
    let mut gross_rng = StdRng::seed_from_u64(crate::noise::gross_error_seed(spec.seed));
    let true_points: Vec<TruePoint> = (0..spec.num_points)
        .map(|i| TruePoint {
            id: i as u32,
            xyz: [
                (rng.random::<f64>() - 0.5) * spec.extent[0],
                (rng.random::<f64>() - 0.5) * spec.extent[1],
                rng.random::<f64>() * spec.relief,
            ],
        })
        .collect();
    let roles = assign_roles(&true_points, spec.num_control, spec.num_check);
    let target = nominal_target(spec, &true_points, &roles, &mut rng)?;

    let centre = Vector3::new(0.0, 0.0, 0.5 * spec.relief);
    let elevation = spec.elevation_deg.to_radians();
    let mut images = Vec::new();
    let mut true_images = Vec::new();
    let mut outliers = Vec::new();
    for station in 0..spec.num_stations {
        let azimuth = std::f64::consts::TAU * station as f64 / spec.num_stations as f64;
        let eye = centre
            + spec.distance
                * Vector3::new(
                    azimuth.cos() * elevation.cos(),
                    azimuth.sin() * elevation.cos(),
                    elevation.sin(),
                );
        // At 90 degrees elevation "up" is along the view direction; any horizontal hint works.
        let up_hint = if elevation > 1.5 {
            Vector3::new(-azimuth.sin(), azimuth.cos(), 0.0)
        } else {
            Vector3::z()
        };
        let mut cam_from_world = Rigid3::look_at(&eye, &centre, &up_hint)?;
        if spec.rolls && station % 2 == 1 {
            let roll = Rigid3 {
                rotation: rz(std::f64::consts::FRAC_PI_2),
                translation: Vector3::zeros(),
            };
            cam_from_world = roll.compose(&cam_from_world);
        }
        let name = format!("station_{station:03}");
        let mut points = project_points(&spec.camera, &cam_from_world, &true_points)?;
        outliers.extend(
            spec.noise
                .corrupt(&name, &mut points, &mut rng, &mut gross_rng),
        );
        true_images.push(TrueImage {
            name: name.clone(),
            cam_from_world: PoseRecord::from(&cam_from_world),
        });
        images.push(ImageObservations {
            name,
            camera: 0,
            points,
        });
    }
    Ok(Simulation {
        observations: ObservationSet {
            cameras: vec![CameraInfo {
                name: "camera".into(),
                image_size: spec.camera.image_size,
            }],
            images,
        },
        target,
        truth: SimulationTruth {
            units: spec.units.clone(),
            cameras: vec![CameraRecord::from(&spec.camera)],
            images: true_images,
            points: true_points,
            noise_sigma_px: spec.noise.sigma_px,
            outliers,
            seed: spec.seed,
        },
    })
}

/// Control first, then check points, each chosen as the point farthest from all chosen so far,
/// so both sets spread over the field; the rest are free.
fn assign_roles(points: &[TruePoint], num_control: usize, num_check: usize) -> Vec<PointRole> {
    let mut roles = vec![PointRole::Free; points.len()];
    let position = |i: usize| Vector3::from(points[i].xyz);
    let mut chosen: Vec<usize> = Vec::new();
    // Start from the point farthest from the centroid: a corner of the field.
    let centroid = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + Vector3::from(p.xyz))
        / points.len() as f64;
    for k in 0..(num_control + num_check) {
        let next = (0..points.len())
            .filter(|i| !chosen.contains(i))
            .max_by(|&a, &b| {
                let score = |i: usize| {
                    if chosen.is_empty() {
                        (position(i) - centroid).norm()
                    } else {
                        chosen
                            .iter()
                            .map(|&c| (position(i) - position(c)).norm())
                            .fold(f64::INFINITY, f64::min)
                    }
                };
                score(a).total_cmp(&score(b))
            });
        let Some(next) = next else { break };
        chosen.push(next);
        roles[next] = if k < num_control {
            PointRole::Control
        } else {
            PointRole::Check
        };
    }
    roles
}

fn nominal_target(
    spec: &NetworkSpec,
    points: &[TruePoint],
    roles: &[PointRole],
    rng: &mut StdRng,
) -> Result<TargetField> {
    let normal = |sigma: f64| {
        Normal::new(0.0, sigma).map_err(|e| SimError::InvalidSpec(format!("noise sigma: {e}")))
    };
    let survey = normal(spec.survey_sigma)?;
    let approx = normal(spec.free_approx_sigma)?;
    let target_points = points
        .iter()
        .zip(roles)
        .map(|(p, &role)| {
            let (noise, sigma) = match role {
                PointRole::Control | PointRole::Check => (&survey, Some([spec.survey_sigma; 3])),
                PointRole::Free => (&approx, None),
            };
            TargetPoint {
                id: p.id,
                xyz: p.xyz.map(|c| c + noise.sample(rng)),
                sigma,
                role,
            }
        })
        .collect();
    Ok(TargetField {
        units: spec.units.clone(),
        geometry: TargetGeometry::Field3d,
        points: target_points,
        scale_bars: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planar::tests::test_camera;

    fn spec() -> NetworkSpec {
        NetworkSpec {
            camera: test_camera(),
            units: "mm".into(),
            num_points: 80,
            extent: [3000.0, 2000.0],
            relief: 500.0,
            num_stations: 8,
            distance: 4000.0,
            elevation_deg: 45.0,
            rolls: true,
            num_control: 6,
            num_check: 5,
            survey_sigma: 0.5,
            free_approx_sigma: 20.0,
            noise: NoiseSpec {
                sigma_px: 0.0,
                ..NoiseSpec::default()
            },
            seed: 11,
        }
    }

    #[test]
    fn stations_converge_on_the_field_and_see_most_points() {
        let spec = spec();
        let sim = simulate_network(&spec).unwrap();
        assert_eq!(sim.observations.images.len(), 8);
        for (image, truth) in sim.observations.images.iter().zip(&sim.truth.images) {
            let pose = Rigid3::from(&truth.cam_from_world);
            // The field centre is on the optical axis.
            let centre = pose.apply(&Vector3::new(0.0, 0.0, 250.0));
            assert!(centre.x.abs() < 1e-9 * centre.z && centre.y.abs() < 1e-9 * centre.z);
            assert!(((pose.center() - Vector3::new(0.0, 0.0, 250.0)).norm() - 4000.0).abs() < 1e-6);
            assert!(
                image.points.len() > 40,
                "{} sees {}",
                image.name,
                image.points.len()
            );
            // Zero noise: observations are the exact projections.
            for obs in &image.points {
                let p = Vector3::from(sim.truth.points[obs.id as usize].xyz);
                let px = spec.camera.project(&pose.apply(&p)).unwrap();
                assert!((px - nalgebra::Vector2::new(obs.u, obs.v)).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn roles_and_survey_noise() {
        let sim = simulate_network(&spec()).unwrap();
        let count = |role| sim.target.points.iter().filter(|p| p.role == role).count();
        assert_eq!(count(PointRole::Control), 6);
        assert_eq!(count(PointRole::Check), 5);
        assert_eq!(count(PointRole::Free), 69);
        // Surveyed points deviate from the truth by the survey sigma (0.5 mm): 33 coordinates,
        // all within 5 sigma; free points by ~20 mm.
        for (p, t) in sim.target.points.iter().zip(&sim.truth.points) {
            let d = (Vector3::from(p.xyz) - Vector3::from(t.xyz)).amax();
            match p.role {
                PointRole::Control | PointRole::Check => assert!(d < 2.5, "{d}"),
                PointRole::Free => assert!(d < 100.0),
            }
        }
    }

    #[test]
    fn invalid_network_specs_are_rejected() {
        let mut s = spec();
        s.num_control = 70;
        s.num_check = 20;
        assert!(matches!(
            simulate_network(&s),
            Err(SimError::InvalidSpec(_))
        ));
        let mut s = spec();
        s.elevation_deg = 0.0;
        assert!(matches!(
            simulate_network(&s),
            Err(SimError::InvalidSpec(_))
        ));
    }
}
