//! Joint estimation of the target points with the intrinsics and poses, for boards that are not
//! flat or not printed exactly (OpenCV's calibrateCameraRO, the field correction of paper 003).
//!
//! Unknowns: the free intrinsics, 6 per posed image, and the free point coordinates. The
//! points and the poses together are determined only up to a similarity (7 dof: the board frame and its
//! scale are arbitrary), so 7 coordinates are held at their nominal values, the minimal datum:
//! point A (the target's first point) in x, y, z, point B (the one farthest from A) in x, y, z,
//! and point C (the one farthest from the line AB) in z. A and B fix the origin, the direction of
//! AB and, through their nominal distance, the scale; C's height fixes the rotation about AB.
//! Holding B's full nominal position rather than only the distance |AB| costs nothing for a
//! board whose printed x, y are right and only its shape (z) is off, the usual case; the
//! standard deviations of the intrinsics do not depend on the datum.
//!
//! Every point must be observed at least twice (in the posed images) to be estimated; points
//! observed fewer times keep their nominal coordinates.
//!
//! The adjustment is a bundle adjustment, so it runs on collinear-solve's engine: the points
//! are eliminated by the Schur complement, leaving a reduced system of the intrinsics and the
//! poses (9 + 6 x 20 unknowns for 20 images, where the dense state had 332 with a 10 x 7
//! board), and the points' and intrinsics' covariances come from it without forming N^-1.

use std::collections::HashMap;

use collinear_geom::LmOptions;
use collinear_io::{ObservationSet, TargetField};
use collinear_solve::{
    correlation, solve, BlockId, CovarianceRequest, IntrinsicsBlock, Observation, PointBlock,
    PoseBlock, Problem, SolveError, SolverOptions,
};
use nalgebra::{DMatrix, Vector2, Vector3};

use crate::refine::rms_from_sums;
use crate::{CalibError, Calibration, Result};

/// A calibration with the target points estimated.
#[derive(Clone, Debug)]
pub(crate) struct TargetFit {
    pub calibration: Calibration,
    /// The target with the estimated coordinates (same ids, order and roles) and their
    /// standard deviations relative to the datum points (the datum's held coordinates: 0;
    /// points observed fewer than twice keep their nominal place and have none; none at all
    /// when [`estimate_target`] was asked for no point sigmas).
    pub target: TargetField,
}

/// Largest sigma, relative to the median one, of an observation that counts towards a datum
/// point's two images: Tukey's rejections (weight 1e-12, sigma x 1e6) do not.
const DATUM_SIGMA_FACTOR: f64 = 1e3;

/// The datum of the module header: indices of A, B, C.
fn datum(points: &[Vector3<f64>], seen: &[usize]) -> Result<(usize, usize, usize)> {
    let candidates: Vec<usize> = (0..points.len()).filter(|&p| seen[p] >= 2).collect();
    let a = *candidates
        .first()
        .ok_or_else(|| CalibError::Undetermined("no target point is seen in two images".into()))?;
    let farthest = |key: &dyn Fn(usize) -> f64| {
        candidates
            .iter()
            .copied()
            .max_by(|&p, &q| key(p).total_cmp(&key(q)))
    };
    let b = farthest(&|p| (points[p] - points[a]).norm())
        .filter(|&b| (points[b] - points[a]).norm() > 0.0)
        .ok_or_else(|| CalibError::Undetermined("all target points coincide".into()))?;
    let ab = (points[b] - points[a]).normalize();
    let off_line = |p: usize| {
        let d = points[p] - points[a];
        (d - ab * d.dot(&ab)).norm()
    };
    let c = farthest(&off_line)
        .filter(|&c| off_line(c) > 1e-9 * (points[b] - points[a]).norm())
        .ok_or_else(|| {
            CalibError::Undetermined(
                "the target points are collinear: their shape cannot be estimated".into(),
            )
        })?;
    Ok((a, b, c))
}

/// Adjusts the intrinsics `free_intrinsics` (the others held), the posed images' poses and the
/// target points (module notes) on `observations` from `start`, least squares weighted by the
/// observations' sigmas (1 px without), with `lm`'s iteration limit and tolerances. Without
/// `point_sigmas` the estimated points carry no sigmas (their covariances are most of the
/// statistics' cost, and the robust stage's reweighting needs only the coordinates).
pub(crate) fn estimate_target(
    observations: &ObservationSet,
    target: &TargetField,
    start: &Calibration,
    free_intrinsics: &[usize],
    lm: &LmOptions,
    point_sigmas: bool,
) -> Result<TargetFit> {
    let index: HashMap<u32, usize> = target
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| (p.id, i))
        .collect();
    let nominal: Vec<Vector3<f64>> = target.points.iter().map(|p| Vector3::from(p.xyz)).collect();
    let mut problem = Problem::default();
    let num_params = start.camera.params.len();
    problem.intrinsics.push(IntrinsicsBlock {
        camera: start.camera.clone(),
        fixed: (0..num_params)
            .map(|i| !free_intrinsics.contains(&i))
            .collect(),
        prior: None,
    });
    let mut image_of_pose = Vec::new();
    let mut seen = vec![0usize; nominal.len()];
    let mut marks = Vec::new();
    for (image_index, image) in observations.images.iter().enumerate() {
        let Some(Some(pose)) = start.cam_from_target.get(image_index) else {
            continue;
        };
        let pose_index = problem.poses.len();
        image_of_pose.push(image_index);
        problem.poses.push(PoseBlock::free(*pose));
        for p in &image.points {
            if let Some(&point) = index.get(&p.id) {
                seen[point] += 1;
                marks.push((pose_index, point, Vector2::new(p.u, p.v), p.sigma_px));
            }
        }
    }
    // The datum's points must carry weight: the robust stage gives a rejected observation a
    // sigma ~1e6 times its own, and a datum point seen only through such rays leaves the
    // similarity to the engine's gauge check, which then finds it free.
    let mut sigmas: Vec<f64> = marks.iter().map(|m| m.3.unwrap_or(1.0)).collect();
    sigmas.sort_by(f64::total_cmp);
    let typical = sigmas.get(sigmas.len() / 2).copied().unwrap_or(1.0);
    let mut weighted_seen = vec![0usize; nominal.len()];
    for &(_, point, _, sigma) in &marks {
        if sigma.unwrap_or(1.0) <= DATUM_SIGMA_FACTOR * typical {
            weighted_seen[point] += 1;
        }
    }
    let (a, b, c) = datum(&nominal, &weighted_seen)?;
    // Only observed points enter the problem; `block_of[point]` is its block.
    let mut block_of = vec![None; nominal.len()];
    for (point, xyz) in nominal.iter().enumerate().filter(|(p, _)| seen[*p] > 0) {
        let held =
            |axis: usize| seen[point] < 2 || point == a || point == b || (point == c && axis == 2);
        block_of[point] = Some(problem.points.len());
        problem.points.push(PointBlock {
            p_in_world: *xyz,
            fixed: [held(0), held(1), held(2)],
            prior: None,
        });
    }
    problem.observations = marks
        .iter()
        .filter_map(|&(pose, point, px, sigma)| {
            Some(Observation {
                intrinsics: 0,
                pose,
                point: block_of[point]?,
                px,
                sigma_px: sigma.unwrap_or(1.0),
            })
        })
        .collect();
    let num_free_coords: usize = problem
        .points
        .iter()
        .map(|p| p.fixed.iter().filter(|f| !**f).count())
        .sum();
    let (m, n) = (
        2 * problem.observations.len(),
        free_intrinsics.len() + 6 * problem.poses.len() + num_free_coords,
    );
    if m <= n {
        return Err(CalibError::TooFewImages {
            usable: problem.poses.len(),
            total: observations.images.len(),
            needed: 3,
            hint: format!(
                "{m} residuals cannot determine {n} unknowns (intrinsics, poses and target points)"
            ),
        });
    }
    let estimated: Vec<usize> = (0..problem.points.len())
        .filter(|&k| problem.points[k].fixed.iter().any(|f| !f))
        .collect();
    let options = SolverOptions {
        max_iterations: lm.max_iterations,
        function_tolerance: lm.function_tolerance,
        gradient_tolerance: lm.gradient_tolerance,
        parameter_tolerance: lm.parameter_tolerance,
        initial_lambda: lm.initial_lambda,
        covariance: CovarianceRequest {
            intrinsics: true,
            poses: Vec::new(),
            points: if point_sigmas { estimated } else { Vec::new() },
        },
        // Inside a parallel caller the engine's own pool would oversubscribe the cores.
        threads: usize::from(rayon::current_thread_index().is_some()),
        ..SolverOptions::default()
    };
    let summary = solve(&mut problem, &options).map_err(|e| match e {
        SolveError::RankDeficient { blocks, .. } if !blocks.is_empty() => {
            let names: Vec<String> = blocks
                .iter()
                .map(|block| match *block {
                    BlockId::Pose(k) => format!("the pose of {}", observations.images[image_of_pose[k]].name),
                    BlockId::Point(k) => {
                        let point = block_of.iter().position(|b| *b == Some(k)).unwrap_or(k);
                        format!("target point {}", target.points[point].id)
                    }
                    BlockId::Intrinsics(_) => "the intrinsics".to_string(),
                })
                .collect();
            CalibError::Undetermined(format!(
                "with the target points free the data do not determine {}; add images that see them from other directions, or calibrate with the target as given (without --estimate-target)",
                names.join(", ")
            ))
        }
        e => CalibError::Undetermined(format!("the adjustment with the target points free: {e}")),
    })?;
    let no_covariance =
        || CalibError::Undetermined("the target adjustment returned no covariance".into());
    let covariance = summary.covariance.clone().ok_or_else(no_covariance)?;
    let sigma0 = summary.sigma0;
    let intrinsics = match covariance.intrinsics.first() {
        Some(Some(c)) => c.clone(),
        // Every intrinsic held: nothing to report.
        Some(None) if free_intrinsics.is_empty() => DMatrix::zeros(num_params, num_params),
        _ => return Err(no_covariance()),
    };
    let param_sigmas: Vec<f64> = (0..num_params)
        .map(|i| sigma0 * intrinsics[(i, i)].max(0.0).sqrt())
        .collect();
    let correlations = correlation(&intrinsics);
    let camera = problem.intrinsics[0].camera.clone();
    let mut cam_from_target = vec![None; observations.images.len()];
    for (pose, &image) in problem.poses.iter().zip(&image_of_pose) {
        cam_from_target[image] = Some(pose.cam_from_world);
    }
    let mut sums = vec![(0usize, 0.0f64); observations.images.len()];
    for o in &problem.observations {
        let pose = &problem.poses[o.pose].cam_from_world;
        if let Ok(px) = camera.project(&pose.apply(&problem.points[o.point].p_in_world)) {
            let image = image_of_pose[o.pose];
            sums[image].0 += 1;
            sums[image].1 += (px - o.px).norm_squared();
        }
    }
    let (rms_px, per_image) = rms_from_sums(observations, &sums);
    let point_sigma: HashMap<usize, [f64; 3]> = covariance
        .points
        .iter()
        .map(|(k, c)| (*k, [0, 1, 2].map(|i| sigma0 * c[(i, i)].max(0.0).sqrt())))
        .collect();
    let mut fitted = target.clone();
    for (point, p) in fitted.points.iter_mut().enumerate() {
        let Some(k) = block_of[point] else {
            p.sigma = None;
            continue;
        };
        let xyz = problem.points[k].p_in_world;
        p.xyz = [xyz.x, xyz.y, xyz.z];
        let held = problem.points[k].fixed.iter().all(|f| *f);
        p.sigma = match (point_sigmas && seen[point] >= 2, point_sigma.get(&k)) {
            (false, _) => None,
            (true, Some(sigma)) => Some(*sigma),
            // The datum's A and B: every coordinate held.
            (true, None) if held => Some([0.0; 3]),
            (true, None) => return Err(no_covariance()),
        };
    }
    Ok(TargetFit {
        calibration: Calibration {
            camera,
            cam_from_target,
            param_sigmas,
            correlations,
            board_warp: None,
            sigma0,
            redundancy: summary.redundancy,
            rms_px,
            per_image,
            initial_cost: summary.initial_cost,
            final_cost: summary.final_cost,
            iterations: summary.iterations.len(),
            converged: summary.termination.converged(),
        },
        target: fitted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datum_picks_a_far_pair_and_an_off_line_point() {
        let points: Vec<Vector3<f64>> = (0..12)
            .map(|i| Vector3::new((i % 4) as f64, (i / 4) as f64, 0.0))
            .collect();
        let seen = vec![3; 12];
        let (a, b, c) = datum(&points, &seen).unwrap();
        assert_eq!((a, b), (0, 11));
        assert!(c == 3 || c == 8, "{c}");
        let line: Vec<Vector3<f64>> = (0..4).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(datum(&line, &[3; 4]).is_err());
    }

    /// Six simulated images of a 9 x 6 board (brown-k2, 0.3 px) and a calibration of them.
    fn capture() -> (collinear_sim::Simulation, Calibration) {
        use collinear_camera::{Camera, ImageSize, LensModel};
        use collinear_sim::{simulate_planar, NoiseSpec, PlanarSpec};
        let model = LensModel::from_name("brown-k2").unwrap();
        let size = ImageSize {
            width: 1280,
            height: 960,
        };
        let camera = Camera::new(model, vec![760.0, 652.0, 471.0, -0.2, 0.06], size).unwrap();
        let noise = NoiseSpec {
            sigma_px: 0.3,
            ..NoiseSpec::default()
        };
        let sim = simulate_planar(&PlanarSpec::chessboard_capture(camera, noise, 6, 4)).unwrap();
        let start = crate::calibrate_planar(
            &sim.observations,
            &sim.target,
            model,
            &crate::RefineOptions::default(),
        )
        .unwrap();
        (sim, start)
    }

    /// [`estimate_target`] with every intrinsic free and the point sigmas.
    fn fit_all(
        observations: &ObservationSet,
        target: &TargetField,
        start: &Calibration,
    ) -> Result<TargetFit> {
        let free: Vec<usize> = (0..start.camera.params.len()).collect();
        estimate_target(
            observations,
            target,
            start,
            &free,
            &LmOptions::default(),
            true,
        )
    }

    /// An image left with two points cannot be posed: the engine's undetermined pose comes back
    /// naming the image, not the engine's block number.
    #[test]
    fn an_undetermined_pose_is_named_by_its_image() {
        let (sim, start) = capture();
        let mut observations = sim.observations.clone();
        observations.images[2].points.truncate(2);
        let err = fit_all(&observations, &sim.target, &start)
            .unwrap_err()
            .to_string();
        let name = &observations.images[2].name;
        assert!(
            err.contains(&format!("the pose of {name}")) && err.contains("--estimate-target"),
            "{err}"
        );
    }

    /// The robust stage gives a rejected observation a sigma a million times its own. When every
    /// ray of the target's first point is so rejected, the datum moves to points the data see,
    /// and the adjustment still runs.
    #[test]
    fn the_datum_avoids_points_whose_every_ray_is_rejected() {
        let (sim, start) = capture();
        let mut observations = sim.observations.clone();
        let first = sim.target.points[0].id;
        for image in &mut observations.images {
            for p in &mut image.points {
                p.sigma_px = Some(if p.id == first { 0.3e6 } else { 0.3 });
            }
        }
        let fit = fit_all(&observations, &sim.target, &start).unwrap();
        assert!(fit.calibration.sigma0 < 2.0, "{}", fit.calibration.sigma0);
    }
}
