//! Data snooping in the network adjustment: gross errors found, removed and listed.
//!
//! It runs inside [`crate::adjust_network`] after the full-model bundle under a robust loss,
//! on the statistics of `collinear_solve` ([`Statistics::observation_tests`]): every image
//! observation k is tested with T_k = v_k^T Qvv_k^-1 v_k / s0^2, chi-square with 2 degrees of
//! freedom when it carries no gross error (v_k the whitened residual of the least-squares
//! adjustment, Qvv_k its 2 x 2 cofactor; a mark's gross error has an arbitrary direction, so
//! both coordinates are tested together, as `collinear_calib::calibrate_psc` does).
//!
//! - Level: familywise ([`NetworkOptions::snooping_alpha`] = alpha over all n observations,
//!   Bonferroni): each is tested at alpha / n, critical value c = -2 ln(alpha / n)
//!   ([`familywise_critical_value`]; 28.3 for alpha = 0.001, n = 1400), so a network without
//!   gross errors loses any observation with probability at most alpha, whatever its size.
//! - Reference s0 ([`NetworkOptions::snooping_test`]): `Baarda`, s0 = 1, when the pixel sigmas
//!   are asserted; `Tau`, s0 = the robust stage's scale, when they are relative weights. That
//!   scale is median(|v_k|) / sqrt(2 ln 2) * sqrt(m / r) over the robust bundle's whitened
//!   residual lengths |v_k| (Rayleigh for 2-D Gaussian noise, median sqrt(2 ln 2) s; the factor
//!   with m residuals and redundancy r undoes the fit's shrinking of the residuals): the
//!   median ignores the gross errors that the least-squares sigma0 would include.
//! - Screening (round 0): the tests at the robust solution, with the least-squares Qvv there.
//!   An observation the robust loss weights below a tenth hardly shaped that solution, so its
//!   gross error stays in its own residual instead of spreading into its image's: every such
//!   failed observation goes at once. An error the robust fit does not isolate (an
//!   inconsistent control point's 0.7 px, within the loss's scale) is left to the rounds. A
//!   free point loses its failed rays when they are a minority that leaves it two or more;
//!   otherwise (half its rays failed: a point in two or three images) the robust fit may have
//!   shared one error between them and cannot say which is wrong; least squares can (below),
//!   so such points wait for the rounds. This leaves the rounds a few errors whatever the
//!   network's size: without it each error cost a round of its image (a 60-image network
//!   with 1000 errors took 32).
//! - Rounds: least squares on the remaining observations, the tests, and every observation
//!   removed whose T exceeds c and is the largest T both of its image and of its point (the
//!   latter only for a point with free coordinates); until no T exceeds c. A gross error
//!   inflates the other residuals of its image (through the pose) and, in a network, the
//!   other observations of its point (through the point's coordinates: a 25 px error in one
//!   of 12 images moves a free point by ~2 px, ~40 T in the others), so a second rejection in
//!   either within one round could remove a good observation; a fixed control point does not
//!   move, and across images and points the coupling is only through the intrinsics and is
//!   weak. With one gross error among the observations coupled to it, the erroneous one has
//!   the largest T (Cauchy-Schwarz on Qvv: T_j <= T_k for every j sharing k's point or
//!   image), which the robust fit does not guarantee. The largest T of all always qualifies,
//!   so each round rejects at least one.
//!   Observations whose Qvv is singular (an uncontrolled coordinate) cannot be tested and are
//!   skipped.
//!   A rejected observation is not re-admitted (with known sigmas its test against the
//!   solution without it is, to first order, the test that rejected it).
//! - A point that loses at least 3 and at least half of its observations is named in a
//!   warning: that is a wrong point rather than isolated gross errors, typically a control
//!   point whose surveyed coordinates disagree with the images.
//! - A free point that the rejections leave in fewer than two images can no longer be
//!   intersected: its remaining observation goes too, the point is left out, and
//!   [`SnoopingReport::dropped_points`] and the warnings list it. Control points stay (their
//!   survey determines them).

use std::collections::{BTreeMap, HashMap, HashSet};

use collinear_calib::SnoopingTest;
use collinear_solve::{
    solve, BlockId, CovarianceRequest, Loss, ObservationTest, Problem, SolveError, SolverOptions,
    Statistics, Summary,
};

use crate::error::{NetworkError, Result};
use crate::network::{solver_options, Layout, NetworkInput, NetworkOptions};

/// An image observation removed by data snooping.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkRejection {
    /// Image name and its index in the input's `observations.images`.
    pub image: String,
    pub image_index: usize,
    /// Point id.
    pub id: u32,
    /// Measured pixel, origin at the centre of the top-left pixel.
    pub observed_px: [f64; 2],
    /// Observed - projected, pixels, at the adjustment that rejected it.
    pub residual_px: [f64; 2],
    /// Redundancy numbers of u and v at that adjustment (diag Qvv, each in [0, 1]).
    pub redundancy: [f64; 2],
    /// T = v^T Qvv^-1 v / s0^2 (chi-square, 2 dof) and the critical value it exceeded.
    pub test_value: f64,
    pub critical_value: f64,
    /// 0 for the screening of the robust solution, else the 1-based least-squares round (at
    /// most one rejection per image and round).
    pub round: usize,
}

/// How data snooping tested (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct SnoopingReport {
    pub test: SnoopingTest,
    /// s0 in T: 1 (Baarda) or the robust scale (tau), dimensionless.
    pub s0: f64,
    /// The familywise level.
    pub alpha: f64,
    /// Observations tested in the first round (n of alpha / n).
    pub num_tested: usize,
    /// -2 ln(alpha / num_tested).
    pub critical_value: f64,
    /// Least-squares adjustments made (the last rejected nothing).
    pub rounds: usize,
    /// The robust stage's scale estimate, dimensionless (relative to the a priori sigmas).
    pub robust_sigma0: f64,
    /// Least-squares sigma0 with every observation, before any rejection.
    pub sigma0_before: f64,
    /// Ids of free points left out because the rejections left them in fewer than two images,
    /// or because their rays were too nearly parallel to test them (their remaining
    /// observations were removed with them and are not in `rejected`).
    pub dropped_points: Vec<u32>,
}

/// The chi-square(2) critical value at the per-observation level alpha / n: its quantile has
/// the closed form -2 ln(alpha / n).
pub fn familywise_critical_value(alpha: f64, num_tested: usize) -> f64 {
    -2.0 * (alpha / num_tested.max(1) as f64).ln()
}

/// The robust scale of the module documentation, `None` without residuals or redundancy.
fn robust_scale(problem: &Problem, summary: &Summary) -> Option<f64> {
    let lengths: Vec<f64> = problem
        .observations
        .iter()
        .filter_map(|o| {
            let camera = &problem.intrinsics.get(o.intrinsics)?.camera;
            let point = problem.points.get(o.point)?.p_in_world;
            let pose = problem.poses.get(o.pose)?.cam_from_world;
            let projected = camera.project(&pose.apply(&point)).ok()?;
            Some((projected - o.px).norm() / o.sigma_px)
        })
        .filter(|e| e.is_finite())
        .collect();
    collinear_geom::robust::rayleigh_scale(&lengths, summary.num_residuals, summary.redundancy)
}

/// Which failed tests a pass of snooping rejects (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pass {
    /// At the solution of the `robust` loss: every failed test of an observation that loss
    /// weights below [`MAX_SCREENED_WEIGHT`], when its free point's failed rays are fewer
    /// than half of its rays and leave it two.
    Screening { robust: Loss },
    /// After least squares: the largest T of its image and of its free point.
    Round,
}

/// Largest robust weight (rho') of an observation the screening rejects: the robust fit gave
/// it at most a tenth of a least-squares weight, so it hardly shaped that solution (Cauchy:
/// a residual beyond 3 scales).
const MAX_SCREENED_WEIGHT: f64 = 0.1;

/// The tests above `critical_value` that `pass` rejects, in decreasing T. In a round the
/// largest T of all always qualifies, so every round with a failed test rejects something.
fn worst_per_point(
    problem: &Problem,
    tests: Vec<ObservationTest>,
    critical_value: f64,
    pass: Pass,
) -> Vec<ObservationTest> {
    // NaN (untestable) fails the comparison and is skipped.
    let failed: Vec<ObservationTest> = tests.into_iter().filter(|t| t.t > critical_value).collect();
    let ignored_by_robust_fit = |t: &ObservationTest| match pass {
        Pass::Screening { robust } => {
            let sigma_px = problem.observations[t.observation].sigma_px;
            robust.evaluate(t.residual.norm_squared(), sigma_px).d1 < MAX_SCREENED_WEIGHT
        }
        Pass::Round => true,
    };
    let mut image_worst: HashMap<usize, f64> = HashMap::new();
    let mut point_worst: HashMap<usize, (f64, usize)> = HashMap::new();
    for t in &failed {
        let o = &problem.observations[t.observation];
        if pass == Pass::Round {
            let wi = image_worst.entry(o.pose).or_insert(t.t);
            *wi = wi.max(t.t);
        }
        // A fixed point does not move, so its observations are coupled only through the
        // poses and the intrinsics: no per-point limit.
        if !problem.points[o.point].fixed.iter().all(|f| *f) {
            let (wp, count) = point_worst.entry(o.point).or_insert((t.t, 0));
            *wp = wp.max(t.t);
            *count += 1;
        }
    }
    let mut rays = vec![0usize; problem.points.len()];
    if pass != Pass::Round {
        for o in &problem.observations {
            rays[o.point] += 1;
        }
    }
    // In the screening a free point may lose all its failed rays when they are a minority
    // that leaves it two or more: the robust fit then rests the point on the others.
    let isolated =
        |point: usize, failed: usize| 2 * failed < rays[point] && rays[point] >= failed + 2;
    let mut worst: Vec<ObservationTest> = failed
        .into_iter()
        .filter(|t| {
            let o = &problem.observations[t.observation];
            ignored_by_robust_fit(t)
                && image_worst.get(&o.pose).is_none_or(|w| *w == t.t)
                && point_worst
                    .get(&o.point)
                    .is_none_or(|(w, count)| match pass {
                        Pass::Round => *w == t.t,
                        Pass::Screening { .. } => isolated(o.point, *count),
                    })
        })
        .collect();
    worst.sort_by(|a, b| b.t.total_cmp(&a.t));
    // Exact ties of T within one image or point (never seen in practice) keep the first.
    let mut seen_images = HashSet::new();
    let mut seen_points = HashSet::new();
    worst.retain(|t| {
        let o = &problem.observations[t.observation];
        let limited = point_worst.contains_key(&o.point);
        let new_image = seen_images.insert(o.pose) || pass != Pass::Round;
        let new_point = seen_points.insert(o.point) || !limited || pass != Pass::Round;
        new_image && new_point
    });
    worst
}

/// Removes the free points among `touched` that have fewer than two observations left,
/// with those observations; returns their ids and observation counts.
fn drop_unintersectable(
    problem: &mut Problem,
    layout: &mut Layout,
    touched: &[usize],
) -> Vec<(u32, usize)> {
    let mut count = vec![0usize; problem.points.len()];
    for o in &problem.observations {
        count[o.point] += 1;
    }
    let weak: Vec<usize> = touched
        .iter()
        .copied()
        .filter(|&j| {
            let b = &problem.points[j];
            count[j] < 2 && b.prior.is_none() && !b.fixed.iter().all(|f| *f)
        })
        .collect();
    remove_points(problem, layout, &weak)
}

/// Removes the points `indices` (problem indices, in any order) and their observations;
/// returns their ids and how many observations each had, in index order.
pub(crate) fn remove_points(
    problem: &mut Problem,
    layout: &mut Layout,
    indices: &[usize],
) -> Vec<(u32, usize)> {
    let gone: std::collections::BTreeSet<usize> = indices.iter().copied().collect();
    if gone.is_empty() {
        return Vec::new();
    }
    let mut count = vec![0usize; problem.points.len()];
    for o in &problem.observations {
        count[o.point] += 1;
    }
    // New index of every kept point.
    let mut new_index = vec![usize::MAX; problem.points.len()];
    let mut next = 0;
    for (j, slot) in new_index.iter_mut().enumerate() {
        if !gone.contains(&j) {
            *slot = next;
            next += 1;
        }
    }
    problem.observations.retain(|o| !gone.contains(&o.point));
    for o in &mut problem.observations {
        o.point = new_index[o.point];
    }
    let dropped = gone.iter().map(|&j| (layout.ids[j], count[j])).collect();
    let mut j = 0;
    problem.points.retain(|_| {
        j += 1;
        !gone.contains(&(j - 1))
    });
    let mut j = 0;
    layout.ids.retain(|_| {
        j += 1;
        !gone.contains(&(j - 1))
    });
    dropped
}

/// The free points of a rank-deficiency error that names only points (their normal blocks
/// singular at the solution: rays nearly parallel); `None` for any other error.
pub(crate) fn undetermined_points(error: &SolveError, problem: &Problem) -> Option<Vec<usize>> {
    let SolveError::RankDeficient { blocks, .. } = error else {
        return None;
    };
    let points: Vec<usize> = blocks
        .iter()
        .map(|b| match b {
            BlockId::Point(j) if *j < problem.points.len() => Some(*j),
            _ => None,
        })
        .collect::<Option<_>>()?;
    let droppable = !points.is_empty()
        && points.len() <= MAX_UNDETERMINED_POINTS.max(problem.points.len() / 100)
        && points.iter().all(|&j| {
            let b = &problem.points[j];
            b.prior.is_none() && !b.fixed.iter().all(|f| *f)
        });
    droppable.then_some(points)
}

/// Undetermined free points that are left out (with a warning each) rather than stopping
/// the adjustment: a few weak points among many; beyond that (or 1% of the points) the
/// network itself is weak and the error stands.
pub(crate) const MAX_UNDETERMINED_POINTS: usize = 20;

/// Leaves out the `points` (undetermined at the solution) with a warning each.
pub(crate) fn leave_out_undetermined(
    problem: &mut Problem,
    layout: &mut Layout,
    points: &[usize],
    warnings: &mut Vec<String>,
) -> Vec<u32> {
    remove_points(problem, layout, points)
        .into_iter()
        .map(|(id, rays)| {
            warnings.push(format!(
                "point {id} is left out: its {rays} rays are too nearly parallel to intersect it \
                 (its coordinates are undetermined at the solution); check its marks or add an \
                 image that sees it from another direction"
            ));
            id
        })
        .collect()
}

/// Warnings for the points that lost at least 3 and at least half of their observations: not
/// isolated gross errors but a wrong point, most often a control point whose surveyed
/// coordinates disagree with the images (held fixed, every observation of it fails).
fn suspicious_points(input: &NetworkInput, rejected: &[NetworkRejection]) -> Vec<String> {
    let mut lost: BTreeMap<u32, usize> = BTreeMap::new();
    for r in rejected {
        *lost.entry(r.id).or_default() += 1;
    }
    // Images seeing each point that lost any (a point is counted once per image).
    let mut seen_in: BTreeMap<u32, usize> = BTreeMap::new();
    for image in &input.observations.images {
        let ids: std::collections::BTreeSet<u32> = image
            .points
            .iter()
            .map(|p| p.id)
            .filter(|id| lost.contains_key(id))
            .collect();
        for id in ids {
            *seen_in.entry(id).or_default() += 1;
        }
    }
    lost.into_iter()
        .filter_map(|(id, k)| {
            let seen = seen_in.get(&id).copied().unwrap_or(0);
            (k >= 3 && 2 * k >= seen).then(|| {
                let role = input.target.point(id).map(|p| p.role);
                let advice = if role == Some(collinear_io::PointRole::Control) {
                    "its surveyed coordinates disagree with the images: check them, give the \
                     control sigmas (weighted control) or make it a check point"
                } else {
                    "its marks may belong to different physical points: check the point ids"
                };
                format!(
                    "data snooping rejected {k} of the {seen} observations of point {id}: {advice}"
                )
            })
        })
        .collect()
}

/// The observations snooping removed so far, and the points it left out with them.
struct Removed {
    critical_value: f64,
    rejected: Vec<NetworkRejection>,
    dropped_points: Vec<u32>,
}

impl Removed {
    /// Removes the `failed` observations of `round` from `problem`, listing them, then the
    /// free points they leave in fewer than two images (with a warning each).
    fn take(
        &mut self,
        input: &NetworkInput,
        problem: &mut Problem,
        layout: &mut Layout,
        failed: &[ObservationTest],
        round: usize,
        warnings: &mut Vec<String>,
    ) {
        let mut touched = Vec::new();
        for t in failed {
            let o = &problem.observations[t.observation];
            let image_index = layout.images[o.pose];
            self.rejected.push(NetworkRejection {
                image: input.observations.images[image_index].name.clone(),
                image_index,
                id: layout.ids[o.point],
                observed_px: [o.px.x, o.px.y],
                // The whitened residual is (projected - measured) / sigma.
                residual_px: [-t.residual.x * o.sigma_px, -t.residual.y * o.sigma_px],
                redundancy: t.redundancy,
                test_value: t.t,
                critical_value: self.critical_value,
                round,
            });
            touched.push(o.point);
        }
        let remove: std::collections::HashSet<usize> =
            failed.iter().map(|t| t.observation).collect();
        let mut k = 0;
        problem.observations.retain(|_| {
            k += 1;
            !remove.contains(&(k - 1))
        });
        for (id, left) in drop_unintersectable(problem, layout, &touched) {
            warnings.push(format!(
                "point {id} is left out: after data snooping it is observed in {left} image(s), \
                 too few to intersect it"
            ));
            self.dropped_points.push(id);
        }
    }

    /// The observation tests of the least-squares adjustment `problem`, leaving out (with a
    /// warning, listed as dropped) free points that are undetermined at the solution.
    fn tests(
        &mut self,
        problem: &mut Problem,
        layout: &mut Layout,
        least_squares: &SolverOptions,
        s0: f64,
        warnings: &mut Vec<String>,
    ) -> Result<Vec<ObservationTest>> {
        loop {
            let tests =
                Statistics::new(problem, least_squares).and_then(|s| s.observation_tests(s0));
            match tests {
                Ok(t) => return Ok(t),
                Err(e) => {
                    let Some(points) = undetermined_points(&e, problem) else {
                        return Err(e.into());
                    };
                    self.dropped_points
                        .extend(leave_out_undetermined(problem, layout, &points, warnings));
                    solve(problem, least_squares)?;
                }
            }
        }
    }
}

/// Iterative data snooping (module documentation) on `problem`, which holds the robust
/// solution (`robust` its summary); on return `problem` holds the least-squares solution
/// without the rejected observations, and `layout` matches it.
pub(crate) fn snoop(
    input: &NetworkInput,
    options: &NetworkOptions,
    problem: &mut Problem,
    layout: &mut Layout,
    (robust, robust_summary): (Loss, &Summary),
    warnings: &mut Vec<String>,
) -> Result<(SnoopingReport, Vec<NetworkRejection>)> {
    let robust_sigma0 = robust_scale(problem, robust_summary).ok_or_else(|| {
        NetworkError::InvalidInput(
            "data snooping needs redundancy and residuals, and the network has none: add images \
             or points, or set snooping off"
                .into(),
        )
    })?;
    let s0 = match options.snooping_test {
        SnoopingTest::Baarda => 1.0,
        SnoopingTest::Tau => robust_sigma0,
    };
    let num_tested = problem.observations.len();
    let critical_value = familywise_critical_value(options.snooping_alpha, num_tested);
    let max_rejections = (options.max_rejected_fraction * num_tested as f64).floor() as usize;
    let least_squares = solver_options(options, Loss::Trivial, CovarianceRequest::default());
    let mut removed = Removed {
        critical_value,
        rejected: Vec::new(),
        dropped_points: Vec::new(),
    };
    let too_many = |count: usize| NetworkError::TooManyOutliers {
        rejected: count,
        total: num_tested,
        hint: format!(
            "more than {:.0}% of the observations fail the test at T > {critical_value:.1}: \
             check the point ids of the images, the lens model, and the pixel sigma ({})",
            100.0 * options.max_rejected_fraction,
            match options.snooping_test {
                SnoopingTest::Baarda => "asserted by the Baarda test: try the tau test".to_string(),
                SnoopingTest::Tau => format!("robust estimate {robust_sigma0:.3}"),
            }
        ),
    };
    // Screening (round 0): the failed observations the robust solution isolates go at once.
    let screened = {
        let tests = removed.tests(problem, layout, &least_squares, s0, warnings)?;
        worst_per_point(problem, tests, critical_value, Pass::Screening { robust })
    };
    let mut sigma0_before = f64::NAN;
    if !screened.is_empty() {
        if screened.len() > max_rejections {
            return Err(too_many(screened.len()));
        }
        sigma0_before = solve(&mut problem.clone(), &least_squares)?.sigma0;
        removed.take(input, problem, layout, &screened, 0, warnings);
    }
    let mut rounds = 0;
    loop {
        rounds += 1;
        let summary = solve(problem, &least_squares)?;
        if sigma0_before.is_nan() {
            sigma0_before = summary.sigma0;
        }
        let tests = removed.tests(problem, layout, &least_squares, s0, warnings)?;
        let worst = worst_per_point(problem, tests, critical_value, Pass::Round);
        if worst.is_empty() {
            break;
        }
        if removed.rejected.len() + worst.len() > max_rejections {
            return Err(too_many(removed.rejected.len() + worst.len()));
        }
        removed.take(input, problem, layout, &worst, rounds, warnings);
    }
    let Removed {
        rejected,
        dropped_points,
        ..
    } = removed;
    warnings.extend(suspicious_points(input, &rejected));
    Ok((
        SnoopingReport {
            test: options.snooping_test,
            s0,
            alpha: options.snooping_alpha,
            num_tested,
            critical_value,
            rounds,
            robust_sigma0,
            sigma0_before,
            dropped_points,
        },
        rejected,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{Camera, ImageSize, LensModel};
    use collinear_geom::Rigid3;
    use collinear_solve::{IntrinsicsBlock, Observation, PointBlock, PointPrior, PoseBlock};
    use nalgebra::{Matrix2, Vector2, Vector3};

    /// Two images; points 0 and 1 free, 2 fixed, 3 with a prior; `obs` as (pose, point).
    fn problem(obs: &[(usize, usize)]) -> (Problem, Layout) {
        let camera = Camera::new(
            LensModel::from_name("brown-k1").unwrap(),
            vec![1000.0, 500.0, 400.0, 0.0],
            ImageSize {
                width: 1000,
                height: 800,
            },
        )
        .unwrap();
        let mut points: Vec<PointBlock> = (0..4)
            .map(|i| PointBlock::free(Vector3::new(i as f64, 0.0, 5.0)))
            .collect();
        points[2].fixed = [true; 3];
        points[3].prior = Some(PointPrior {
            mean: points[3].p_in_world,
            sigma: Vector3::repeat(0.01),
        });
        let problem = Problem {
            intrinsics: vec![IntrinsicsBlock::free(camera)],
            poses: vec![PoseBlock::free(Rigid3::identity()); 2],
            points,
            observations: obs
                .iter()
                .map(|&(pose, point)| Observation {
                    intrinsics: 0,
                    pose,
                    point,
                    px: Vector2::new(10.0 * point as f64, pose as f64),
                    sigma_px: 1.0,
                })
                .collect(),
        };
        let layout = Layout {
            images: vec![0, 1],
            ids: vec![10, 11, 12, 13],
        };
        (problem, layout)
    }

    fn test_of(observation: usize, t: f64) -> ObservationTest {
        ObservationTest {
            observation,
            residual: Vector2::zeros(),
            qvv: Matrix2::identity(),
            redundancy: [1.0; 2],
            w: [0.0; 2],
            t,
            p_value: 0.0,
        }
    }

    /// One rejection per image and per free point; a fixed point is not limited; NaN and
    /// values at or below the critical value never qualify.
    #[test]
    fn worst_is_per_image_and_per_free_point() {
        // 0: (pose 0, free 0)  1: (pose 1, free 0)  2: (pose 0, fixed 2)  3: (pose 1, fixed 2)
        // 4: (pose 1, free 1)
        let (p, _) = problem(&[(0, 0), (1, 0), (0, 2), (1, 2), (1, 1)]);
        let chosen = |t: [f64; 5], c: f64| -> Vec<usize> {
            let tests = t.iter().enumerate().map(|(k, &t)| test_of(k, t)).collect();
            worst_per_point(&p, tests, c, Pass::Round)
                .iter()
                .map(|t| t.observation)
                .collect()
        };
        // Observation 1 is the largest of image 1 but not of its free point 0 (0 is, and
        // pulls the point): image 1 loses nothing this round.
        assert_eq!(chosen([100.0, 90.0, 50.0, 80.0, f64::NAN], 30.0), vec![0]);
        assert_eq!(
            chosen([100.0, 90.0, 50.0, 95.0, f64::NAN], 30.0),
            vec![0, 3]
        );
        // The fixed point 2 loses an observation in each image at once.
        assert_eq!(chosen([10.0, 10.0, 50.0, 95.0, 1.0], 30.0), vec![3, 2]);
        assert!(chosen([100.0, 90.0, 50.0, 95.0, f64::NAN], 100.0).is_empty());
    }

    /// A free point left in one image goes with its observation; fixed and prior points stay;
    /// the observations' point indices follow the removal.
    #[test]
    fn unintersectable_free_points_are_dropped() {
        // Point 0 in one image, point 1 in two, point 2 (fixed) and 3 (prior) in one each.
        let (mut p, mut layout) = problem(&[(0, 0), (0, 1), (1, 1), (0, 2), (1, 3)]);
        let dropped = drop_unintersectable(&mut p, &mut layout, &[0, 1, 2, 3]);
        assert_eq!(dropped, vec![(10, 1)]);
        assert_eq!(layout.ids, vec![11, 12, 13]);
        assert_eq!(p.points.len(), 3);
        let pairs: Vec<(usize, u32)> = p
            .observations
            .iter()
            .map(|o| (o.pose, layout.ids[o.point]))
            .collect();
        assert_eq!(pairs, vec![(0, 11), (1, 11), (0, 12), (1, 13)]);
        // Untouched points are not examined.
        let (mut p, mut layout) = problem(&[(0, 0)]);
        assert!(drop_unintersectable(&mut p, &mut layout, &[]).is_empty());
    }

    /// A rank defect that names only free points lets them go (with their observations and
    /// a warning naming their ids); one that names a fixed or prior point, a pose, or no
    /// blocks (a datum direction) stands.
    #[test]
    fn only_undetermined_free_points_are_left_out() {
        let (mut p, mut layout) = problem(&[(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 3)]);
        let defect = |blocks: Vec<BlockId>| SolveError::RankDeficient {
            details: String::new(),
            fix: String::new(),
            blocks,
        };
        assert_eq!(
            undetermined_points(&defect(vec![BlockId::Point(1)]), &p),
            Some(vec![1])
        );
        for blocks in [
            vec![BlockId::Point(2)],
            vec![BlockId::Point(3)],
            vec![BlockId::Point(1), BlockId::Pose(0)],
            vec![BlockId::Point(9)],
            vec![],
        ] {
            assert_eq!(
                undetermined_points(&defect(blocks.clone()), &p),
                None,
                "{blocks:?}"
            );
        }
        let mut warnings = Vec::new();
        let gone = leave_out_undetermined(&mut p, &mut layout, &[1], &mut warnings);
        assert_eq!(gone, vec![11]);
        assert!(
            warnings[0].contains("point 11 is left out: its 2 rays"),
            "{warnings:?}"
        );
        assert_eq!(layout.ids, vec![10, 12, 13]);
        let pairs: Vec<(usize, u32)> = p
            .observations
            .iter()
            .map(|o| (o.pose, layout.ids[o.point]))
            .collect();
        assert_eq!(pairs, vec![(0, 10), (1, 10), (0, 12), (1, 13)]);
    }

    /// -2 ln(alpha / n) is the upper alpha / n quantile of chi-square(2), whose survival
    /// function is exp(-x / 2).
    #[test]
    fn critical_value_is_the_chi2_2_quantile() {
        let c = familywise_critical_value(1e-3, 1400);
        assert!((c - 28.3).abs() < 0.05, "{c}");
        assert!(((-c / 2.0).exp() - 1e-3 / 1400.0).abs() < 1e-15);
        assert_eq!(familywise_critical_value(0.01, 0), -2.0 * 0.01f64.ln());
    }
}
