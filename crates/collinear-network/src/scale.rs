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
//! Each bar's residual is tested with its own standard deviation after the fit,
//! `Qvv = Sigma - L var(s) L^T` (Baarda's w), and the set by `v^T W v`.
//!
//! The bars set the scale only: they do not reshape the network. With one bar this is the
//! combined adjustment's answer exactly (its length has no redundancy). With several it is
//! not: the combined adjustment (bars as distance observations in a 6-parameter free
//! datum) would also move the shape towards the bars, and the GLS factor depends a little on
//! the scale datum of `Q` (the inner datum here, which treats no point as special; a datum
//! scaled by one bar would fit that bar exactly). The difference is of the order of the
//! bars' own residuals, which the test reports.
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

/// Adjusted lengths and the network's cofactor of them, `A Q A^T` (not yet times sigma0^2).
fn lengths_and_cofactor(
    problem: &Problem,
    solver: &SolverOptions,
    bars: &[PlacedBar],
) -> Result<(DVector<f64>, DMatrix<f64>)> {
    let mut blocks: Vec<usize> = bars.iter().flat_map(|b| [b.a, b.b]).collect();
    blocks.sort_unstable();
    blocks.dedup();
    let ids: Vec<BlockId> = blocks.iter().map(|&i| BlockId::Point(i)).collect();
    let q = Statistics::new(problem, solver)?.covariance(&ids)?;
    let slot = |p: usize| 3 * blocks.binary_search(&p).unwrap_or(0);
    let mut a = DMatrix::<f64>::zeros(bars.len(), q.nrows());
    let mut lengths = DVector::<f64>::zeros(bars.len());
    for (k, bar) in bars.iter().enumerate() {
        let diff: Vector3<f64> =
            problem.points[bar.a].p_in_world - problem.points[bar.b].p_in_world;
        lengths[k] = diff.norm();
        let u = diff / lengths[k];
        for c in 0..3 {
            a[(k, slot(bar.a) + c)] += u[c];
            a[(k, slot(bar.b) + c)] -= u[c];
        }
    }
    Ok((lengths, &a * q * a.transpose()))
}

fn inverse(sigma: DMatrix<f64>) -> Result<DMatrix<f64>> {
    sigma.cholesky().map(|c| c.inverse()).ok_or_else(|| {
        NetworkError::InvalidInput(
            "the scale bars' lengths are not independent of each other without their own \
             sigmas (more bars than the points' shape determines, say); give each bar its \
             calibrated sigma"
                .into(),
        )
    })
}

/// The report of `bars` over `residuals = calibrated - adjusted`: `sigma` is their
/// covariance before the fit, `qvv` after it (equal when the bars only check).
fn report(
    bars: &[PlacedBar],
    adjusted: &DVector<f64>,
    (qvv, weight): (&DMatrix<f64>, &DMatrix<f64>),
    scale: Option<ScaleFactor>,
) -> ScaleBarReport {
    let calibrated = DVector::from_iterator(bars.len(), bars.iter().map(|b| b.bar.length));
    let residuals = &calibrated - adjusted;
    let dof = bars.len() - usize::from(scale.is_some());
    let chi_square = (dof > 0).then(|| (residuals.transpose() * weight * &residuals)[(0, 0)]);
    let critical_value = (dof > 0).then(|| chi2_quantile(1.0 - BAR_TEST_ALPHA, dof as f64));
    ScaleBarReport {
        scale,
        bars: bars
            .iter()
            .enumerate()
            .map(|(k, b)| {
                let residual_sigma = qvv[(k, k)].max(0.0).sqrt();
                // A residual without redundancy (one bar setting the scale) is zero by
                // construction: nothing to normalise.
                let untestable = residual_sigma <= 1e-12 * b.bar.length;
                ScaleBarCheck {
                    from: b.bar.from,
                    to: b.bar.to,
                    calibrated: b.bar.length,
                    calibrated_sigma: b.bar.sigma,
                    adjusted: adjusted[k],
                    residual_sigma: if untestable { 0.0 } else { residual_sigma },
                    normalised_residual: if untestable {
                        0.0
                    } else {
                        residuals[k] / residual_sigma
                    },
                }
            })
            .collect(),
        chi_square,
        dof,
        critical_value,
        passed: chi_square.zip(critical_value).map(|(c, q)| c <= q),
    }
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
    let (lengths, cofactor) = lengths_and_cofactor(problem, solver, &placed)?;
    let sigma = cofactor * reference_variance(context) + bar_variances(&placed);
    // A bar between two held points without a sigma has no variance: it checks the survey.
    let testable: Vec<usize> = (0..placed.len())
        .filter(|&k| sigma[(k, k)] > (1e-12 * placed[k].bar.length).powi(2))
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
    Ok(Some(report(&placed, &lengths, (&sigma, &weight), None)))
}

/// Scales a free network to its bars (see the module notes): every point is moved to
/// `c + s (X - c)` about the points' centroid `c` and every pose `cam_from_world` becomes
/// `[R | s t + (s - 1) R c]`, which leaves every image residual unchanged. Returns the
/// report, `None` when no bar has both ends adjusted (the network is then left as it is).
pub(crate) fn scale_to_bars(
    problem: &mut Problem,
    solver: &SolverOptions,
    bars: &[ScaleBar],
    context: &BarContext,
    warnings: &mut Vec<String>,
) -> Result<Option<ScaleBarReport>> {
    let placed = place(bars, context, warnings);
    if placed.is_empty() {
        return Ok(None);
    }
    let (lengths, cofactor) = lengths_and_cofactor(problem, solver, &placed)?;
    let network = cofactor * reference_variance(context);
    let variances = bar_variances(&placed);
    let calibrated = DVector::from_iterator(placed.len(), placed.iter().map(|b| b.bar.length));
    let fit = |s: f64| -> Result<(DMatrix<f64>, DMatrix<f64>, f64)> {
        let sigma = &network * (s * s) + &variances;
        let weight = inverse(sigma.clone())?;
        let wl = &weight * &lengths;
        Ok((sigma, weight, wl.dot(&calibrated) / wl.dot(&lengths)))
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
    let information = (&weight * &lengths).dot(&lengths);
    let var_s = information.recip();
    let scaled = &lengths * s;
    // Residual covariance after the fit of s: Sigma - (s-scaled lengths' direction) var(s).
    let qvv = &sigma - &lengths * lengths.transpose() * var_s;
    apply_scale(problem, s);
    Ok(Some(report(
        &placed,
        &scaled,
        (&qvv, &weight),
        Some(ScaleFactor {
            factor: s,
            sigma: var_s.sqrt(),
            relative_sigma: var_s.sqrt() / s,
        }),
    )))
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
