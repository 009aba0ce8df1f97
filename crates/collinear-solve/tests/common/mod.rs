//! A small synthetic photogrammetric network for the tests: a 3D target field seen by a ring
//! of convergent cameras, half of them rolled by 90 degrees, sharing one Brown-k2 camera.
#![allow(dead_code)]

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::rotation::angle_axis_to_matrix;
use collinear_geom::Rigid3;
use collinear_solve::{IntrinsicsBlock, Observation, PointBlock, PoseBlock, Problem};
use nalgebra::{Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

pub struct Scene {
    /// The problem at the true values with noisy observations.
    pub truth: Problem,
    /// The problem with perturbed initial values (same observations).
    pub start: Problem,
}

pub fn brown_k2(params: [f64; 5]) -> Camera {
    Camera::new(
        LensModel::Brown {
            radial: 2,
            decentering: false,
            affinity: false,
        },
        params.to_vec(),
        ImageSize {
            width: 640,
            height: 480,
        },
    )
    .unwrap()
}

pub const TRUE_INTRINSICS: [f64; 5] = [800.0, 320.0, 240.0, -0.12, 0.05];

/// `n_cams` cameras at distance 4 around a 2 x 2 x 0.6 field of `n_points` points.
pub fn scene(n_cams: usize, n_points: usize, sigma_px: f64, seed: u64) -> Scene {
    let mut rng = StdRng::seed_from_u64(seed);
    let camera = brown_k2(TRUE_INTRINSICS);
    let points: Vec<Vector3<f64>> = (0..n_points)
        .map(|_| {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-0.3..0.3),
            )
        })
        .collect();
    let mut poses = Vec::new();
    for k in 0..n_cams {
        let a = 2.0 * std::f64::consts::PI * k as f64 / n_cams as f64;
        let eye = Vector3::new(2.6 * a.cos(), 2.6 * a.sin(), -3.0);
        let up = if k % 2 == 0 {
            Vector3::new(0.0, 0.0, -1.0)
        } else {
            Vector3::new(-a.sin(), a.cos(), 0.0)
        };
        poses.push(Rigid3::look_at(&eye, &Vector3::zeros(), &up).unwrap());
    }
    let noise = Normal::new(0.0, sigma_px).unwrap();
    let mut observations = Vec::new();
    for (pi, pose) in poses.iter().enumerate() {
        for (xi, x) in points.iter().enumerate() {
            let px = camera.project(&pose.apply(x)).unwrap();
            if px.x < 0.0 || px.y < 0.0 || px.x > 639.0 || px.y > 479.0 {
                continue;
            }
            observations.push(Observation {
                intrinsics: 0,
                pose: pi,
                point: xi,
                px: px + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)),
                sigma_px,
            });
        }
    }
    let truth = Problem {
        intrinsics: vec![IntrinsicsBlock::free(camera.clone())],
        poses: poses.iter().map(|p| PoseBlock::free(*p)).collect(),
        points: points.iter().map(|p| PointBlock::free(*p)).collect(),
        observations,
    };
    let mut start = truth.clone();
    let k = &mut start.intrinsics[0].camera.params;
    k[0] *= 1.02;
    k[1] += 3.0;
    k[2] -= 2.0;
    k[3] = 0.0;
    k[4] = 0.0;
    for p in &mut start.poses {
        let d = Vector3::new(
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.01..0.01),
        );
        p.cam_from_world.rotation = angle_axis_to_matrix(&d) * p.cam_from_world.rotation;
        p.cam_from_world.translation += Vector3::new(
            rng.random_range(-0.03..0.03),
            rng.random_range(-0.03..0.03),
            rng.random_range(-0.03..0.03),
        );
    }
    for p in &mut start.points {
        p.p_in_world += Vector3::new(
            rng.random_range(-0.02..0.02),
            rng.random_range(-0.02..0.02),
            rng.random_range(-0.02..0.02),
        );
    }
    Scene { truth, start }
}

/// Fixes the datum minimally: pose 0 entirely and the x translation of pose 1... chosen as
/// the component that carries the scale (largest |R1 (C0 - C1)|).
pub fn minimal_datum(problem: &mut Problem) {
    problem.poses[0].fixed = [true; 6];
    let c0 = problem.poses[0].cam_from_world.center();
    let p1 = &problem.poses[1].cam_from_world;
    let d = p1.rotation * (c0 - p1.center());
    let k = d.iamax();
    problem.poses[1].fixed[3 + k] = true;
}

/// New noise on every observation of `scene` (true projection + N(0, sigma)), same geometry.
pub fn renoise(scene: &Scene, seed: u64) -> Scene {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut truth = scene.truth.clone();
    let cam = truth.intrinsics[0].camera.clone();
    for o in &mut truth.observations {
        let noise = Normal::new(0.0, o.sigma_px).unwrap();
        let p = truth.poses[o.pose]
            .cam_from_world
            .apply(&truth.points[o.point].p_in_world);
        o.px =
            cam.project(&p).unwrap() + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
    }
    let mut start = scene.start.clone();
    start.observations = truth.observations.clone();
    Scene { truth, start }
}
