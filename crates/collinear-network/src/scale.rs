//! Scale bars: calibrated distances between pairs of target points.
//!
//! Image measurements fix a network's shape but not its size. With control the size comes
//! from the survey, and the bars only check it. A free network ([`ControlUse::FreeNetwork`])
//! gets its size from the bars: the adjustment runs with the inner-constraint datum, whose
//! scale is the size of the point cloud, and the bars then estimate one factor `s` for it by
//! generalised least squares,
//!
//! ```text
//! d_k = s L_k + e_k,        cov(e) = Sigma = s^2 sigma0^2 A Q A^T + diag(sigma_k^2)
//! s   = (L^T W d) / (L^T W L),   var(s) = 1 / (L^T W L),   W = Sigma^-1
//! ```
//!
//! with `d_k` the calibrated lengths, `L_k` the adjusted ones, `A` the Jacobian of the
//! lengths in the end points and `Q` the inner-datum cofactor of those points (with their
//! cross covariances), so that a bar whose length the network measures poorly counts less.
//! `vᵀ W v` with `v = d - s L` tests the bars against each other (chi-square, bars - 1 dof).
//!
//! With two or more bars, the bars also reshape the network, as a combined adjustment (bars
//! as distance observations in the bundle) would, linearised at the free solution: with
//! `r = d - s L` the bars' residuals after the fit of s and `Q_xe` the cofactor of every
//! unknown with the end points,
//!
//! ```text
//! dx = s sigma0^2 Q_xe A^T W r                      (every unknown: camera, poses, points)
//! C_intrinsics -= g W~ g^T,   g = s sigma0^2 Q_ie A^T,   W~ = W - W L var(s) L^T W
//! ```
//!
//! (the sequential least-squares update, with the scale estimated jointly). Each bar's
//! residual after it is `v = R W r` with covariance `R W~ R` (R the bars' variances), so its
//! Baarda w is `(W r)_k / sqrt(W~_kk)`, defined for exact bars too; the set is tested by
//! `r^T W r` (chi-square, bars - 1 dof). The update needs `Q_xe`, formed from the full dense
//! cofactor matrix, so a network with more than [`MAX_RESHAPE_UNKNOWNS`] unknowns is only
//! scaled (with a warning). The image residuals, sigma0 and the statistics of the adjustment
//! are those before the update (it moves the images' fit by far less than their noise).
//! The GLS factor depends slightly on the scale datum of `Q` (the inner datum here, which
//! treats no point as special).
//!
//! In a controlled network a bar between two held control points without a sigma has no
//! variance at all (it checks the survey, not the network): it is left out with a warning
//! that gives its residual.
//!
//! [`ControlUse::FreeNetwork`]: crate::ControlUse::FreeNetwork

use std::collections::HashMap;

use collinear_geom::distribution::chi2_quantile;
use collinear_io::{ScaleBar, ScaleBarCheck, ScaleBarReport, ScaleFactor};
use collinear_solve::{BlockId, Problem, SolverOptions, Statistics};
use nalgebra::{DMatrix, DVector, Vector3};

use crate::error::{NetworkError, Result};

/// Significance level of the bars' chi-square test.
const BAR_TEST_ALPHA: f64 = 0.05;

/// A bar whose two ends were adjusted: problem point indices and the bar.
#[derive(Clone)]
struct PlacedBar {
    a: usize,
    b: usize,
    bar: ScaleBar,
}

/// Where the scale bars land: the adjusted points' ids (problem order) and the points data
/// snooping dropped (so that a warning can say why a bar is unused).
pub(crate) struct BarContext<'a> {
    pub ids: &'a [u32],
    pub dropped: &'a [u32],
    pub sigma0: f64,
}

/// Places the bars on the adjusted points; a bar with an end that was not adjusted is left
/// out with a warning.
fn place(bars: &[ScaleBar], context: &BarContext, warnings: &mut Vec<String>) -> Vec<PlacedBar> {
    let index: HashMap<u32, usize> = context
        .ids
        .iter()
        .enumerate()
        .map(|(i, id)| (*id, i))
        .collect();
    bars.iter()
        .filter_map(|bar| match (index.get(&bar.from), index.get(&bar.to)) {
            (Some(&a), Some(&b)) => Some(PlacedBar { a, b, bar: *bar }),
            _ => {
                let missing = if index.contains_key(&bar.from) {
                    bar.to
                } else {
                    bar.from
                };
                let why = if context.dropped.contains(&missing) {
                    "data snooping removed its observations"
                } else {
                    "it is not measured in two oriented images"
                };
                warnings.push(format!(
                    "scale bar {}-{} is not used: end point {missing} was not adjusted ({why})",
                    bar.from, bar.to
                ));
                None
            }
        })
        .collect()
}

/// The a posteriori reference variance the bars' network term uses: sigma0^2, or 1 when the
/// adjustment has no redundancy to estimate it.
fn reference_variance(context: &BarContext) -> f64 {
    if context.sigma0.is_finite() && context.sigma0 > 0.0 {
        context.sigma0.powi(2)
    } else {
        1.0
    }
}

/// The bars on the adjusted network: their lengths, the Jacobian of the lengths in the end
/// points' coordinates (a row per bar, 3 columns per end point in `ends` order) and the end
/// points (problem point indices, increasing).
struct BarGeometry {
    lengths: DVector<f64>,
    jacobian: DMatrix<f64>,
    ends: Vec<usize>,
}

fn bar_geometry(problem: &Problem, bars: &[PlacedBar]) -> BarGeometry {
    let mut ends: Vec<usize> = bars.iter().flat_map(|b| [b.a, b.b]).collect();
    ends.sort_unstable();
    ends.dedup();
    let slot = |p: usize| 3 * ends.binary_search(&p).unwrap_or(0);
    let mut jacobian = DMatrix::<f64>::zeros(bars.len(), 3 * ends.len());
    let mut lengths = DVector::<f64>::zeros(bars.len());
    for (k, bar) in bars.iter().enumerate() {
        let diff: Vector3<f64> =
            problem.points[bar.a].p_in_world - problem.points[bar.b].p_in_world;
        lengths[k] = diff.norm();
        let u = diff / lengths[k];
        for c in 0..3 {
            jacobian[(k, slot(bar.a) + c)] += u[c];
            jacobian[(k, slot(bar.b) + c)] -= u[c];
        }
    }
    BarGeometry {
        lengths,
        jacobian,
        ends,
    }
}

/// The cofactor of the end points' coordinates (`ends` order), from the solved problem.
fn end_point_cofactor(
    problem: &Problem,
    solver: &SolverOptions,
    ends: &[usize],
) -> Result<DMatrix<f64>> {
    let ids: Vec<BlockId> = ends.iter().map(|&i| BlockId::Point(i)).collect();
    Ok(Statistics::new(problem, solver)?.covariance(&ids)?)
}

/// Most unknowns for which the bars also reshape a free network: the update needs the
/// covariance of every unknown with the bars' end points, formed here as the full dense
/// cofactor matrix.
pub const MAX_RESHAPE_UNKNOWNS: usize = 4000;

/// Every block of the problem in state order, with the offset of each block's first
/// parameter in the joint covariance.
fn all_blocks(problem: &Problem) -> (Vec<BlockId>, usize) {
    let mut blocks = Vec::new();
    let mut size = 0;
    for (i, b) in problem.intrinsics.iter().enumerate() {
        blocks.push(BlockId::Intrinsics(i));
        size += b.camera.params.len();
    }
    for i in 0..problem.poses.len() {
        blocks.push(BlockId::Pose(i));
        size += 6;
    }
    for i in 0..problem.points.len() {
        blocks.push(BlockId::Point(i));
        size += 3;
    }
    (blocks, size)
}

fn inverse(sigma: DMatrix<f64>) -> Result<DMatrix<f64>> {
    sigma.cholesky().map(|c| c.inverse()).ok_or_else(|| {
        NetworkError::InvalidInput(
            "the scale bars' covariance is not positive definite: their lengths are not \
             independent of each other without their own sigmas (more bars than the points' \
             shape determines, say), or a bar's values are not finite; give each bar its \
             calibrated sigma"
                .into(),
        )
    })
}

/// The report of `bars`: their `adjusted` lengths, each residual's standard deviation and
/// Baarda's w, and the bars' chi-square (`None` without redundancy) against its 95% value.
fn report(
    bars: &[PlacedBar],
    adjusted: &DVector<f64>,
    (residual_sigma, w): (&DVector<f64>, &DVector<f64>),
    chi_square: Option<f64>,
    scale: Option<ScaleFactor>,
) -> ScaleBarReport {
    let dof = bars.len() - usize::from(scale.is_some());
    let critical_value = (dof > 0).then(|| chi2_quantile(1.0 - BAR_TEST_ALPHA, dof as f64));
    ScaleBarReport {
        scale,
        bars: bars
            .iter()
            .enumerate()
            .map(|(k, b)| ScaleBarCheck {
                from: b.bar.from,
                to: b.bar.to,
                calibrated: b.bar.length,
                calibrated_sigma: b.bar.sigma,
                adjusted: adjusted[k],
                residual_sigma: residual_sigma[k],
                normalised_residual: w[k],
            })
            .collect(),
        chi_square: chi_square.filter(|_| dof > 0),
        dof,
        critical_value,
        passed: chi_square
            .filter(|_| dof > 0)
            .zip(critical_value)
            .map(|(c, q)| c <= q),
    }
}

/// Baarda's w of residuals `v` with covariance `q`: `v_k / sqrt(q_kk)`, with 0 where the
/// residual has no variance relative to the bar's adjusted length `lengths_k` (a single bar setting the scale: its residual is zero by
/// construction); and those standard deviations.
fn normalised(
    v: &DVector<f64>,
    q: &DMatrix<f64>,
    lengths: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let sigma = DVector::from_fn(v.len(), |k, _| q[(k, k)].max(0.0).sqrt());
    let w = DVector::from_fn(v.len(), |k, _| {
        if sigma[k] > 1e-12 * lengths[k] {
            v[k] / sigma[k]
        } else {
            0.0
        }
    });
    (w, sigma)
}

fn chi_square(v: &DVector<f64>, weight: &DMatrix<f64>) -> f64 {
    (v.transpose() * weight * v)[(0, 0)]
}

fn bar_variances(bars: &[PlacedBar]) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_iterator(
        bars.len(),
        bars.iter().map(|b| b.bar.sigma.unwrap_or(0.0).powi(2)),
    ))
}

/// The bars as checks of a network whose scale the control fixed: adjusted lengths against
/// calibrated ones. `None` when no bar has both ends adjusted.
pub(crate) fn check_bars(
    problem: &Problem,
    solver: &SolverOptions,
    bars: &[ScaleBar],
    context: &BarContext,
    warnings: &mut Vec<String>,
) -> Result<Option<ScaleBarReport>> {
    let mut placed = place(bars, context, warnings);
    if placed.is_empty() {
        return Ok(None);
    }
    let geometry = bar_geometry(problem, &placed);
    let q = end_point_cofactor(problem, solver, &geometry.ends)?;
    let cofactor = &geometry.jacobian * q * geometry.jacobian.transpose();
    let lengths = geometry.lengths;
    let sigma = cofactor * reference_variance(context) + bar_variances(&placed);
    // A bar between two held points without a sigma has no variance: it checks the survey.
    // Relative to the adjusted length: the network's own units, whatever the bar claims.
    let testable: Vec<usize> = (0..placed.len())
        .filter(|&k| sigma[(k, k)] > (1e-12 * lengths[k]).powi(2))
        .collect();
    for k in (0..placed.len()).filter(|k| !testable.contains(k)) {
        warnings.push(format!(
            "scale bar {}-{} joins two held control points and has no sigma, so it checks the \
             survey rather than the network: surveyed distance {:.6}, calibrated {:.6}; it is \
             left out of the bars' test",
            placed[k].bar.from, placed[k].bar.to, lengths[k], placed[k].bar.length
        ));
    }
    if testable.is_empty() {
        return Ok(None);
    }
    let sigma = sigma.select_rows(&testable).select_columns(&testable);
    let lengths = lengths.select_rows(&testable);
    placed = testable.iter().map(|&k| placed[k].clone()).collect();
    let weight = inverse(sigma.clone())?;
    let calibrated = DVector::from_iterator(placed.len(), placed.iter().map(|b| b.bar.length));
    let v = &calibrated - &lengths;
    let (w, residual_sigma) = normalised(&v, &sigma, &lengths);
    Ok(Some(report(
        &placed,
        &lengths,
        (&residual_sigma, &w),
        Some(chi_square(&v, &weight)),
        None,
    )))
}

/// What the bars did to a free network besides the report: the reduction of the intrinsics'
/// a posteriori covariance by the bars' shape information (`None` when they only scaled).
pub(crate) struct BarUpdate {
    pub report: ScaleBarReport,
    pub intrinsics_reduction: Option<DMatrix<f64>>,
}

/// Scales a free network to its bars and, up to [`MAX_RESHAPE_UNKNOWNS`] unknowns, lets them
/// reshape it (see the module notes): the shape update `dx = s sigma0^2 Q_xe A^T W r` (r the
/// bars' residuals after the scale's fit) is applied to every unknown, then every point is
/// moved to `c + s (X - c)` about the points' centroid `c` and every pose `cam_from_world`
/// becomes `[R | s t + (s - 1) R c]`. Returns `None` when no bar has both ends adjusted (the
/// network is then left as it is).
pub(crate) fn scale_to_bars(
    problem: &mut Problem,
    solver: &SolverOptions,
    bars: &[ScaleBar],
    context: &BarContext,
    warnings: &mut Vec<String>,
) -> Result<Option<BarUpdate>> {
    let placed = place(bars, context, warnings);
    if placed.is_empty() {
        return Ok(None);
    }
    let geometry = bar_geometry(problem, &placed);
    let (blocks, unknowns) = all_blocks(problem);
    let e_slots = end_slots(problem, &geometry.ends);
    // The joint cofactor of every unknown with the end points, when affordable.
    let (q_ee, q_xe) = if placed.len() > 1 && unknowns <= MAX_RESHAPE_UNKNOWNS {
        let full = Statistics::new(problem, solver)?.covariance(&blocks)?;
        let q_xe = full.select_columns(&e_slots);
        (q_xe.select_rows(&e_slots), Some(q_xe))
    } else {
        if placed.len() > 1 {
            warnings.push(format!(
                "the scale bars set the scale of this network but do not reshape it: its {unknowns} unknowns are more than the {MAX_RESHAPE_UNKNOWNS} for which the update is formed"
            ));
        }
        (end_point_cofactor(problem, solver, &geometry.ends)?, None)
    };
    let a = &geometry.jacobian;
    let lengths = &geometry.lengths;
    let s0_sq = reference_variance(context);
    let network = a * &q_ee * a.transpose() * s0_sq;
    let variances = bar_variances(&placed);
    let calibrated = DVector::from_iterator(placed.len(), placed.iter().map(|b| b.bar.length));
    let fit = |s: f64| -> Result<(DMatrix<f64>, DMatrix<f64>, f64)> {
        let sigma = &network * (s * s) + &variances;
        let weight = inverse(sigma.clone())?;
        let wl = &weight * lengths;
        Ok((sigma, weight, wl.dot(&calibrated) / wl.dot(lengths)))
    };
    // Sigma depends on s through the network term (relative changes of about 1e-4 on
    // s^2): re-weight until s settles, then take Sigma and W at the final s.
    let mut s = calibrated.sum() / lengths.sum();
    for _ in 0..5 {
        let next = fit(s)?.2;
        let settled = (next - s).abs() <= 1e-14 * s.abs();
        s = next;
        if settled {
            break;
        }
    }
    let (sigma, weight, _) = fit(s)?;
    let var_s = (&weight * lengths).dot(lengths).recip();
    let residual = &calibrated - lengths * s;
    // Covariance of the residuals after the fit of s, and W restricted to what s leaves.
    let q_fit = &sigma - lengths * lengths.transpose() * var_s;
    // W Q_fit W = W - (W L)(W L)^T var(s), formed without the cancellation of W Sigma W.
    let wl = &weight * lengths;
    let w_fit = &weight - &wl * wl.transpose() * var_s;
    let mut intrinsics_reduction = None;
    let (adjusted, w, residual_sigma) = match &q_xe {
        Some(q_xe) => {
            // The bars' share of the shape (module notes): dx = s sigma0^2 Q_xe A^T W r.
            let gain = q_xe * a.transpose() * (s * s0_sq);
            let wr = &weight * &residual;
            apply_update(problem, &(&gain * &wr));
            let n_intr = problem
                .intrinsics
                .first()
                .map_or(0, |b| b.camera.params.len());
            let g_i = gain.rows(0, n_intr);
            // W Q_fit W = W - W L var(s) L^T W: the information the fit of s leaves to the
            // shape, so the intrinsics' covariance shrinks by g W~ g^T.
            intrinsics_reduction = Some(g_i * &w_fit * g_i.transpose());
            // The bar residual after the update is v = R W r, with covariance R W~ R; its w
            // is (W r)_k / sqrt(W~_kk), defined also for exact bars (R = 0).
            // W~_kk Sigma_kk is dimensionless: 0 only for a residual without redundancy.
            let w = DVector::from_fn(placed.len(), |k, _| {
                if w_fit[(k, k)] * sigma[(k, k)] > 1e-20 {
                    wr[k] / w_fit[(k, k)].sqrt()
                } else {
                    0.0
                }
            });
            let sigma_v = DVector::from_fn(placed.len(), |k, _| {
                variances[(k, k)] * w_fit[(k, k)].max(0.0).sqrt()
            });
            (bar_geometry(problem, &placed).lengths * s, w, sigma_v)
        }
        None => {
            let (w, sigma_v) = normalised(&residual, &q_fit, &(lengths * s));
            (lengths * s, w, sigma_v)
        }
    };
    apply_scale(problem, s);
    let report = report(
        &placed,
        &adjusted,
        (&residual_sigma, &w),
        Some(chi_square(&residual, &weight)),
        Some(ScaleFactor {
            factor: s,
            sigma: var_s.sqrt(),
            relative_sigma: var_s.sqrt() / s,
        }),
    );
    Ok(Some(BarUpdate {
        report,
        intrinsics_reduction,
    }))
}

/// The columns of the end points' coordinates in the joint covariance of [`all_blocks`].
fn end_slots(problem: &Problem, ends: &[usize]) -> Vec<usize> {
    let first_point = problem
        .intrinsics
        .iter()
        .map(|b| b.camera.params.len())
        .sum::<usize>()
        + 6 * problem.poses.len();
    ends.iter()
        .flat_map(|&p| (0..3).map(move |c| first_point + 3 * p + c))
        .collect()
}

/// Adds `dx` (the joint numbering of [`all_blocks`]: intrinsics, poses as angle-axis and
/// translation, points) to the problem's values.
fn apply_update(problem: &mut Problem, dx: &DVector<f64>) {
    let mut k = 0;
    for block in &mut problem.intrinsics {
        for p in &mut block.camera.params {
            *p += dx[k];
            k += 1;
        }
    }
    for pose in &mut problem.poses {
        let r = pose.cam_from_world.angle_axis() + Vector3::new(dx[k], dx[k + 1], dx[k + 2]);
        let t = pose.cam_from_world.translation + Vector3::new(dx[k + 3], dx[k + 4], dx[k + 5]);
        pose.cam_from_world = collinear_geom::Rigid3::from_angle_axis(&r, &t);
        k += 6;
    }
    for point in &mut problem.points {
        point.p_in_world += Vector3::new(dx[k], dx[k + 1], dx[k + 2]);
        k += 3;
    }
}

fn apply_scale(problem: &mut Problem, s: f64) {
    let n = problem.points.len().max(1) as f64;
    let centroid = problem
        .points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.p_in_world)
        / n;
    for p in &mut problem.points {
        p.p_in_world = centroid + (p.p_in_world - centroid) * s;
    }
    for pose in &mut problem.poses {
        let t = &mut pose.cam_from_world;
        t.translation = t.translation * s + t.rotation * centroid * (s - 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_geom::Rigid3;
    use collinear_solve::{PointBlock, PoseBlock};

    #[test]
    fn scaling_leaves_camera_coordinates_scaled_by_s() {
        let mut problem = Problem::default();
        let rotation = *nalgebra::Rotation3::from_euler_angles(0.1, -0.2, 0.3).matrix();
        problem.poses.push(PoseBlock::free(Rigid3::new(
            rotation,
            Vector3::new(0.5, -1.0, 4.0),
        )));
        for x in [[0.0, 0.0, 0.0], [1.0, 0.2, 0.1], [0.3, 1.4, -0.2]] {
            problem.points.push(PointBlock::free(Vector3::from(x)));
        }
        let before: Vec<Vector3<f64>> = problem
            .points
            .iter()
            .map(|p| problem.poses[0].cam_from_world.apply(&p.p_in_world))
            .collect();
        apply_scale(&mut problem, 1.7);
        for (p, b) in problem.points.iter().zip(&before) {
            let after = problem.poses[0].cam_from_world.apply(&p.p_in_world);
            assert!((after - b * 1.7).norm() < 1e-12);
        }
        assert_eq!(problem.poses[0].cam_from_world.rotation, rotation);
    }
}
