//! Validation against surveyed points: the similarity of the adjusted network onto control,
//! residuals and RMSE at check points, and distances between point pairs vs surveyed.

use collinear_geom::{estimate_rigid, estimate_similarity, Similarity3};
use collinear_io::{CheckPointReport, CheckPointResidual, DistanceCheck, PointRole, TargetField};
use nalgebra::Vector3;

use crate::error::{geom, Result};
use crate::network::{AdjustedPoint, NetworkResult};

/// Statistics of distance errors `estimated - surveyed` over point pairs (target units).
#[derive(Clone, Debug, PartialEq)]
pub struct DistanceStats {
    pub count: usize,
    /// Mean absolute error.
    pub mae: f64,
    pub rmse: f64,
    /// Sample standard deviation of the errors (n - 1).
    pub std: f64,
    /// Mean and largest |error| / surveyed distance.
    pub mean_relative: f64,
    pub max_relative: f64,
}

/// The check-point analysis of an adjusted network.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckAnalysis {
    /// `surveyed_from_adjusted`: the similarity that best maps the adjusted control points
    /// onto their surveyed coordinates (least squares, equal weights); a rigid motion (scale
    /// 1) when scale bars set the network's scale, so that the check points test that scale.
    pub surveyed_from_adjusted: Similarity3,
    pub num_control: usize,
    /// RMS 3D distance of the transformed control points to their surveyed coordinates.
    pub control_rmse_3d: f64,
    /// Per check point: id and transformed - surveyed, target units.
    pub check_residuals: Vec<(u32, Vector3<f64>)>,
    /// RMSE over check points in X, Y, Z and in 3D (zero when there are none).
    pub rmse_xyz: [f64; 3],
    pub rmse_3d: f64,
    /// RMSE in X, Y, Z predicted from the a posteriori sigmas of the adjusted check points and
    /// their surveyed sigmas, sqrt(mean(sigma_adjusted^2 + sigma_surveyed^2)) per axis; `None`
    /// when there are no check points or one lacks a sigma. It leaves out the similarity onto
    /// control, which absorbs a little of the error, so the measured RMSE tends to lie slightly
    /// below it.
    pub predicted_rmse_xyz: Option<[f64; 3]>,
    pub distances: Vec<DistanceCheck>,
    pub distance_stats: Option<DistanceStats>,
    /// When scale bars set the scale (a rigid fit): the scale factor a similarity onto the
    /// control would apply on top of it (surveyed / adjusted size), and its standard deviation
    /// from that fit's residuals. 1 within a few sigmas when the bars and the control agree.
    pub control_scale: Option<ControlScale>,
}

/// The scale of the control relative to the adjusted network: see
/// [`CheckAnalysis::control_scale`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlScale {
    pub factor: f64,
    /// sqrt(rss / (3 n - 7) / sum |x_i - centroid|^2): the least-squares sigma of the scale of
    /// a similarity fitted to n points with equal weights.
    pub sigma: f64,
}

/// The similarity fit's scale and its sigma (see [`ControlScale`]); `None` with fewer than 3
/// points or a failed fit.
fn control_scale(adjusted: &[Vector3<f64>], truth: &[Vector3<f64>]) -> Option<ControlScale> {
    let n = adjusted.len();
    if n < 3 {
        return None;
    }
    let sim = estimate_similarity(adjusted, truth, None).ok()?;
    let rss: f64 = adjusted
        .iter()
        .zip(truth)
        .map(|(a, t)| (sim.apply(a) - t).norm_squared())
        .sum();
    let centroid = adjusted.iter().sum::<Vector3<f64>>() / n as f64;
    let spread: f64 = adjusted.iter().map(|a| (a - centroid).norm_squared()).sum();
    let dof = (3 * n).saturating_sub(7).max(1) as f64;
    let sigma = (rss / dof / spread).sqrt() * sim.scale;
    (sigma.is_finite() && spread > 0.0).then_some(ControlScale {
        factor: sim.scale,
        sigma,
    })
}

/// Error statistics of `errors` (estimated - surveyed) with their surveyed lengths.
pub fn distance_stats(errors: &[(f64, f64)]) -> Option<DistanceStats> {
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    let mean = errors.iter().map(|e| e.0).sum::<f64>() / n;
    let var = if errors.len() > 1 {
        errors.iter().map(|e| (e.0 - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    let relative: Vec<f64> = errors.iter().map(|(e, d)| e.abs() / d.abs()).collect();
    Some(DistanceStats {
        count: errors.len(),
        mae: errors.iter().map(|e| e.0.abs()).sum::<f64>() / n,
        rmse: (errors.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt(),
        std: var.sqrt(),
        mean_relative: relative.iter().sum::<f64>() / n,
        max_relative: relative.iter().copied().fold(0.0, f64::max),
    })
}

/// The analysis (None with fewer than 3 adjusted control points, which cannot fix a
/// similarity). `pairs` = None takes every pair of adjusted check points. `fit_scale` =
/// false fits a rigid motion instead of a similarity (the scale is already known).
pub(crate) fn check_analysis(
    target: &TargetField,
    points: &[AdjustedPoint],
    pairs: Option<&[(u32, u32)]>,
    fit_scale: bool,
) -> Result<Option<CheckAnalysis>> {
    let surveyed = |p: &AdjustedPoint| target.point(p.id).map(|t| Vector3::from(t.xyz));
    let (adjusted, truth): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = points
        .iter()
        .filter(|p| p.role == PointRole::Control)
        .filter_map(|p| Some((p.xyz, surveyed(p)?)))
        .unzip();
    if adjusted.len() < 3 {
        return Ok(None);
    }
    let sim = if fit_scale {
        estimate_similarity(&adjusted, &truth, None)
            .map_err(geom("similarity of the adjusted control onto the surveyed"))?
    } else {
        let rigid = estimate_rigid(&adjusted, &truth, None).map_err(geom(
            "rigid motion of the adjusted control onto the surveyed",
        ))?;
        Similarity3::new(1.0, rigid.rotation, rigid.translation)
    };
    let control_rmse_3d = (adjusted
        .iter()
        .zip(&truth)
        .map(|(a, t)| (sim.apply(a) - t).norm_squared())
        .sum::<f64>()
        / adjusted.len() as f64)
        .sqrt();
    let checks: Vec<&AdjustedPoint> = points
        .iter()
        .filter(|p| p.role == PointRole::Check)
        .collect();
    let check_residuals: Vec<(u32, Vector3<f64>)> = checks
        .iter()
        .filter_map(|p| Some((p.id, sim.apply(&p.xyz) - surveyed(p)?)))
        .collect();
    let (rmse_xyz, rmse_3d) = if check_residuals.is_empty() {
        ([0.0; 3], 0.0)
    } else {
        let n = check_residuals.len() as f64;
        let r = [0, 1, 2].map(|k| {
            (check_residuals
                .iter()
                .map(|(_, e)| e[k] * e[k])
                .sum::<f64>()
                / n)
                .sqrt()
        });
        (r, (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt())
    };
    let variances: Option<Vec<[f64; 3]>> = checks
        .iter()
        .map(|p| {
            let adjusted = p.sigma?;
            let surveyed = target.point(p.id)?.sigma?;
            Some([0, 1, 2].map(|k| adjusted[k].powi(2) + surveyed[k].powi(2)))
        })
        .collect();
    let predicted_rmse_xyz = variances.filter(|v| !v.is_empty()).map(|v| {
        let n = v.len() as f64;
        [0, 1, 2].map(|k| (v.iter().map(|s| s[k]).sum::<f64>() / n).sqrt())
    });
    let all_pairs: Vec<(u32, u32)>;
    let pairs = match pairs {
        Some(p) => p,
        None => {
            all_pairs = checks
                .iter()
                .enumerate()
                .flat_map(|(i, a)| checks[i + 1..].iter().map(move |b| (a.id, b.id)))
                .collect();
            &all_pairs
        }
    };
    let find = |id: u32| points.iter().find(|p| p.id == id);
    let distances: Vec<DistanceCheck> = pairs
        .iter()
        .filter_map(|&(a, b)| {
            let (pa, pb) = (find(a)?, find(b)?);
            let surveyed = (surveyed(pa)? - surveyed(pb)?).norm();
            Some(DistanceCheck {
                from: a,
                to: b,
                surveyed,
                estimated: (sim.apply(&pa.xyz) - sim.apply(&pb.xyz)).norm(),
            })
        })
        .filter(|d| d.surveyed > 0.0)
        .collect();
    let errors: Vec<(f64, f64)> = distances
        .iter()
        .map(|d| (d.estimated - d.surveyed, d.surveyed))
        .collect();
    Ok(Some(CheckAnalysis {
        control_scale: (!fit_scale)
            .then(|| control_scale(&adjusted, &truth))
            .flatten(),
        surveyed_from_adjusted: sim,
        num_control: adjusted.len(),
        control_rmse_3d,
        check_residuals,
        rmse_xyz,
        rmse_3d,
        predicted_rmse_xyz,
        distances,
        distance_stats: distance_stats(&errors),
    }))
}

impl NetworkResult {
    /// The check-point part of a calibration result file (`None` without the analysis).
    pub fn to_check_point_report(&self) -> Option<CheckPointReport> {
        let c = self.check.as_ref()?;
        Some(CheckPointReport {
            num_control: c.num_control,
            points: c
                .check_residuals
                .iter()
                .map(|(id, e)| CheckPointResidual {
                    id: *id,
                    residual: [e.x, e.y, e.z],
                })
                .collect(),
            rmse_xyz: c.rmse_xyz,
            rmse_3d: c.rmse_3d,
            predicted_rmse_xyz: c.predicted_rmse_xyz,
            distances: c.distances.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_io::{TargetGeometry, TargetPoint};
    use nalgebra::Matrix3;

    #[test]
    fn distance_statistics() {
        let s = distance_stats(&[(0.1, 10.0), (-0.3, 5.0)]).unwrap();
        assert!((s.mae - 0.2).abs() < 1e-12);
        assert!((s.rmse - 0.05f64.sqrt()).abs() < 1e-12);
        assert!((s.std - 0.08f64.sqrt()).abs() < 1e-12);
        assert!((s.mean_relative - 0.035).abs() < 1e-12);
        assert!((s.max_relative - 0.06).abs() < 1e-12);
        assert!(distance_stats(&[]).is_none());
    }

    /// A network that is an exact similarity of the surveyed one, with one check point moved:
    /// the analysis undoes the similarity and finds exactly that displacement.
    #[test]
    fn similarity_is_undone_and_check_errors_found() {
        let roles = [
            PointRole::Control,
            PointRole::Control,
            PointRole::Control,
            PointRole::Control,
            PointRole::Check,
            PointRole::Check,
        ];
        let xyz = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.2],
            [1.0, 1.0, 0.0],
            [0.5, 0.5, 0.3],
            [0.2, 0.8, 0.1],
        ];
        let target = TargetField {
            units: "m".into(),
            geometry: TargetGeometry::Field3d,
            points: (0..6)
                .map(|i| TargetPoint {
                    id: i as u32,
                    xyz: xyz[i],
                    sigma: None,
                    role: roles[i],
                })
                .collect(),
            scale_bars: Vec::new(),
        };
        let rot = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let adjusted_from_surveyed = Similarity3::new(2.0, rot, Vector3::new(3.0, -1.0, 0.5));
        let shift = Vector3::new(0.01, -0.02, 0.005);
        let points: Vec<AdjustedPoint> = (0..6)
            .map(|i| {
                let mut s = Vector3::from(xyz[i]);
                if i == 5 {
                    s += shift;
                }
                AdjustedPoint {
                    id: i as u32,
                    role: roles[i],
                    xyz: adjusted_from_surveyed.apply(&s),
                    sigma: None,
                }
            })
            .collect();
        let a = check_analysis(&target, &points, None, true)
            .unwrap()
            .unwrap();
        assert_eq!(a.num_control, 4);
        assert!(a.control_rmse_3d < 1e-12);
        assert!((a.surveyed_from_adjusted.scale - 0.5).abs() < 1e-12);
        assert!(a.check_residuals[0].1.norm() < 1e-12);
        assert!((a.check_residuals[1].1 - shift).norm() < 1e-12);
        assert!((a.rmse_3d - shift.norm() / 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(a.distances.len(), 1);
        let d = &a.distances[0];
        let expected = (Vector3::from(xyz[5]) + shift - Vector3::from(xyz[4])).norm();
        assert!((d.estimated - expected).abs() < 1e-12);
        // Too little control: no analysis.
        let few: Vec<AdjustedPoint> = points[2..].to_vec();
        assert!(check_analysis(&target, &few, None, true).unwrap().is_none());
    }
}
