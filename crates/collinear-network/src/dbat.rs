//! The bundle in DBAT's own formulation, to reproduce its numbers: the camera in the
//! correction convention ([`CorrectionCamera`], DBAT's "backward Brown" lens model 3 with the
//! off-unit aspect) and the residual in corrected millimetres,
//!
//! ```text
//! e = (corrected(measured px; c, x0, y0, K, P, as) - c (x/z, y/z)) / (sigma_px s)
//! ```
//!
//! with (x, y, z) = R X + t the point in the camera frame (`cam_from_world`, angle-axis r and
//! t), and `s` the pixel height, DBAT's `sz` that turns pixel sigmas into mm. Weighted
//! control points are pseudo-observations `(X - mean) / sigma`, fixed ones are constants.
//!
//! The normal equations are dense (a few hundred unknowns for a DBAT-sized project): this is a
//! reference formulation for comparison with DBAT, not the production solver (that is
//! [`crate::adjust_network`] on collinear-solve). It starts from a [`NetworkResult`].

use std::collections::HashMap;

use collinear_geom::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use collinear_geom::rotation::rotate_point_with_jacobians;
use collinear_io::PointRole;
use nalgebra::{DMatrix, DVector, Matrix2x3, Vector2, Vector3};

use crate::correction::CorrectionCamera;
use crate::error::{geom, NetworkError, Result};
use collinear_geom::Rigid3;

use crate::network::{AdjustedPoint, ControlUse, NetworkInput, NetworkResult};

/// What the correction-model bundle estimates.
#[derive(Clone, Debug)]
pub struct CorrectionBundleOptions {
    /// Per camera parameter ([`crate::correction_param_names`] order): estimated or held.
    pub free: Vec<bool>,
    /// `AsSurveyed` or `Fixed` (a free network is not supported here).
    pub control: ControlUse,
    pub max_iterations: usize,
}

/// The result of [`correction_bundle`].
#[derive(Clone, Debug)]
pub struct CorrectionBundleResult {
    pub camera: CorrectionCamera,
    /// A posteriori standard deviations of the camera parameters (0 for held ones).
    pub sigma: Vec<f64>,
    pub sigma0: f64,
    pub redundancy: usize,
    /// Unknowns: free camera parameters, 6 per pose, 3 per free or weighted point.
    pub num_unknowns: usize,
    pub iterations: usize,
}

struct Obs {
    pose: usize,
    point: usize,
    px: Vector2<f64>,
    sigma_px: f64,
}

enum PointParam {
    Fixed(Vector3<f64>),
    Free(usize),
}

struct Bundle<'a> {
    camera: &'a CorrectionCamera,
    free_io: Vec<usize>,
    num_poses: usize,
    points: Vec<PointParam>,
    priors: Vec<(usize, Vector3<f64>, Vector3<f64>)>,
    obs: Vec<Obs>,
    num_params: usize,
}

impl Bundle<'_> {
    fn io_offset(&self) -> usize {
        self.free_io.len()
    }

    fn camera_at(&self, x: &DVector<f64>) -> CorrectionCamera {
        let mut p = self.camera.params();
        for (k, &i) in self.free_io.iter().enumerate() {
            p[i] = x[k];
        }
        self.camera.with_params(&p)
    }

    fn point(&self, x: &DVector<f64>, i: usize) -> (Vector3<f64>, Option<usize>) {
        match self.points[i] {
            PointParam::Fixed(p) => (p, None),
            PointParam::Free(o) => (Vector3::new(x[o], x[o + 1], x[o + 2]), Some(o)),
        }
    }
}

impl LeastSquaresProblem for Bundle<'_> {
    fn num_params(&self) -> usize {
        self.num_params
    }
    fn num_residuals(&self) -> usize {
        2 * self.obs.len() + 3 * self.priors.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let cam = self.camera_at(x);
        let sz = cam.pixel_mm;
        let mut jac = jacobian;
        for (i, o) in self.obs.iter().enumerate() {
            let po = self.io_offset() + 6 * o.pose;
            let r = Vector3::new(x[po], x[po + 1], x[po + 2]);
            let t = Vector3::new(x[po + 3], x[po + 4], x[po + 5]);
            let (xw, point_offset) = self.point(x, o.point);
            let (rx, d_rx_d_r, rot) = rotate_point_with_jacobians(&r, &xw);
            let pc = rx + t;
            if !(pc.z > 0.0) {
                return Err(collinear_geom::GeomError::InvalidInput {
                    what: format!("point {} behind camera {}", o.point, o.pose),
                });
            }
            let ray = Vector2::new(pc.x / pc.z, pc.y / pc.z);
            let (res, d_io) = cam.sample_residual(&o.px, &ray);
            let w = 1.0 / (o.sigma_px * sz);
            residuals[2 * i] = res.x * w;
            residuals[2 * i + 1] = res.y * w;
            let Some(j) = jac.as_deref_mut() else {
                continue;
            };
            for (k, &c) in self.free_io.iter().enumerate() {
                j[(2 * i, k)] = d_io[(0, c)] * w;
                j[(2 * i + 1, k)] = d_io[(1, c)] * w;
            }
            // d e / d pc = -c d(ray)/d pc, scaled.
            let iz = 1.0 / pc.z;
            let d_ray = Matrix2x3::new(iz, 0.0, -pc.x * iz * iz, 0.0, iz, -pc.y * iz * iz);
            let d_pc = d_ray * (-cam.c_mm * w);
            let d_r = d_pc * d_rx_d_r;
            for a in 0..2 {
                for b in 0..3 {
                    j[(2 * i + a, po + b)] = d_r[(a, b)];
                    j[(2 * i + a, po + 3 + b)] = d_pc[(a, b)];
                }
            }
            if let Some(off) = point_offset {
                let d_x = d_pc * rot;
                for a in 0..2 {
                    for b in 0..3 {
                        j[(2 * i + a, off + b)] = d_x[(a, b)];
                    }
                }
            }
        }
        let base = 2 * self.obs.len();
        for (k, (point, mean, sigma)) in self.priors.iter().enumerate() {
            let (xw, off) = self.point(x, *point);
            for a in 0..3 {
                residuals[base + 3 * k + a] = (xw[a] - mean[a]) / sigma[a];
                if let (Some(j), Some(off)) = (jac.as_deref_mut(), off) {
                    j[(base + 3 * k + a, off + a)] = 1.0 / sigma[a];
                }
            }
        }
        Ok(())
    }
}

fn setup<'a>(
    input: &NetworkInput,
    start_images: &[(String, Rigid3)],
    start_points: &[AdjustedPoint],
    camera: &'a CorrectionCamera,
    options: &CorrectionBundleOptions,
) -> Result<(Bundle<'a>, DVector<f64>)> {
    let np = camera.params().len();
    if options.free.len() != np {
        return Err(NetworkError::InvalidInput(format!(
            "free has {} entries; the correction camera has {np} parameters",
            options.free.len()
        )));
    }
    if options.control == ControlUse::FreeNetwork {
        return Err(NetworkError::InvalidInput(
            "the correction-model bundle needs control (AsSurveyed or Fixed), not a free network"
                .into(),
        ));
    }
    let free_io: Vec<usize> = (0..np).filter(|&i| options.free[i]).collect();
    let io = camera.params();
    let mut x: Vec<f64> = free_io.iter().map(|&i| io[i]).collect();
    let image_index: HashMap<&str, usize> = start_images
        .iter()
        .enumerate()
        .map(|(k, (name, _))| (name.as_str(), k))
        .collect();
    for (_, pose) in start_images {
        x.extend(pose.angle_axis().iter());
        x.extend(pose.translation.iter());
    }
    let mut points = Vec::new();
    let mut priors = Vec::new();
    let mut point_index = HashMap::new();
    for (k, p) in start_points.iter().enumerate() {
        point_index.insert(p.id, k);
        let tp = input
            .target
            .point(p.id)
            .filter(|t| t.role == PointRole::Control);
        let fixed = match tp {
            Some(t) if options.control == ControlUse::Fixed || t.sigma.is_none() => {
                Some(Vector3::from(t.xyz))
            }
            _ => None,
        };
        if let Some(f) = fixed {
            points.push(PointParam::Fixed(f));
            continue;
        }
        points.push(PointParam::Free(x.len()));
        x.extend(p.xyz.iter());
        if let Some(t) = tp {
            if let Some(s) = t.sigma {
                priors.push((k, Vector3::from(t.xyz), Vector3::from(s)));
            }
        }
    }
    let mut obs = Vec::new();
    for img in &input.observations.images {
        let Some(&pose) = image_index.get(img.name.as_str()) else {
            continue;
        };
        for m in &img.points {
            if let Some(&point) = point_index.get(&m.id) {
                obs.push(Obs {
                    pose,
                    point,
                    px: Vector2::new(m.u, m.v),
                    sigma_px: m.sigma_px.unwrap_or(input.default_sigma_px),
                });
            }
        }
    }
    let bundle = Bundle {
        camera,
        free_io,
        num_poses: start_images.len(),
        points,
        priors,
        obs,
        num_params: x.len(),
    };
    Ok((bundle, DVector::from_vec(x)))
}

/// Re-adjusts the network `start` in DBAT's formulation (see the module documentation) from
/// the camera `camera`. Errors: inconsistent options, a free network, or a failed solve.
pub fn correction_bundle(
    input: &NetworkInput,
    start: &NetworkResult,
    camera: &CorrectionCamera,
    options: &CorrectionBundleOptions,
) -> Result<CorrectionBundleResult> {
    let (bundle, x0) = setup(input, &start.images, &start.points, camera, options)?;
    debug_assert_eq!(bundle.num_poses, start.images.len());
    let lm = LmOptions {
        max_iterations: options.max_iterations,
        ..LmOptions::default()
    };
    let fit = levenberg_marquardt(&bundle, x0, &lm).map_err(geom("correction-model bundle"))?;
    let m = bundle.num_residuals();
    let n = bundle.num_params;
    let redundancy = m.saturating_sub(n);
    if redundancy == 0 {
        return Err(NetworkError::InvalidInput(format!(
            "{m} observations for {n} unknowns: no redundancy"
        )));
    }
    let sigma0 = (2.0 * fit.final_cost / redundancy as f64).sqrt();
    let cov = fit.normal_matrix.clone().try_inverse().ok_or_else(|| {
        NetworkError::InvalidInput(
            "the normal matrix is singular: the datum or a camera parameter is undetermined".into(),
        )
    })?;
    let mut sigma = vec![0.0; camera.params().len()];
    for (k, &i) in bundle.free_io.iter().enumerate() {
        sigma[i] = sigma0 * cov[(k, k)].max(0.0).sqrt();
    }
    Ok(CorrectionBundleResult {
        camera: bundle.camera_at(&fit.x),
        sigma,
        sigma0,
        redundancy,
        num_unknowns: n,
        iterations: fit.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::ImageSize;
    use collinear_geom::lm::finite_difference_jacobian;
    use collinear_io::{
        CameraInfo, ImageObservations, ObservationSet, PointObservation, TargetField,
        TargetGeometry, TargetPoint,
    };

    /// The analytic Jacobian of the whole bundle (camera, poses, points, priors) against
    /// central differences, on a small network with a weighted and a fixed control point.
    #[test]
    fn bundle_jacobian_matches_finite_differences() {
        let camera = CorrectionCamera {
            c_mm: 7.46,
            x0_mm: 3.62,
            y0_mm: 2.61,
            k: vec![4.6e-3, -4.5e-5, -2e-6],
            p: [-6e-5, 4e-5],
            aspect: 4e-4,
            pixel_mm: 0.0032,
            image_size: ImageSize {
                width: 2272,
                height: 1704,
            },
        };
        let pts = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.4, 0.1, 0.05),
            Vector3::new(-0.3, 0.35, -0.02),
        ];
        let poses = [
            Rigid3::from_angle_axis(&Vector3::new(0.1, -0.2, 0.05), &Vector3::new(0.1, 0.0, 2.0)),
            Rigid3::from_angle_axis(&Vector3::new(-0.3, 0.1, 1.2), &Vector3::new(-0.2, 0.1, 2.2)),
        ];
        let target = TargetField {
            units: "m".into(),
            geometry: TargetGeometry::Field3d,
            points: vec![
                TargetPoint {
                    id: 0,
                    xyz: [0.0; 3],
                    sigma: Some([1e-3; 3]),
                    role: PointRole::Control,
                },
                TargetPoint {
                    id: 1,
                    xyz: [0.4, 0.1, 0.05],
                    sigma: None,
                    role: PointRole::Control,
                },
            ],
            scale_bars: Vec::new(),
        };
        let images: Vec<ImageObservations> = (0..2)
            .map(|i| ImageObservations {
                name: format!("im{i}"),
                camera: 0,
                points: (0..3)
                    .map(|k| PointObservation {
                        id: k as u32,
                        u: 1000.0 + 100.0 * k as f64,
                        v: 800.0 - 50.0 * i as f64,
                        sigma_px: None,
                    })
                    .collect(),
            })
            .collect();
        let input = NetworkInput {
            observations: ObservationSet {
                cameras: vec![CameraInfo {
                    name: "c".into(),
                    image_size: camera.image_size,
                }],
                images,
            },
            target,
            default_sigma_px: 0.1,
        };
        let start_images: Vec<(String, Rigid3)> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("im{i}"), *p))
            .collect();
        let start_points: Vec<AdjustedPoint> = pts
            .iter()
            .enumerate()
            .map(|(k, p)| AdjustedPoint {
                id: k as u32,
                role: PointRole::Free,
                xyz: *p,
                sigma: None,
            })
            .collect();
        let options = CorrectionBundleOptions {
            free: vec![true; 9],
            control: ControlUse::AsSurveyed,
            max_iterations: 10,
        };
        let (bundle, x) = setup(&input, &start_images, &start_points, &camera, &options).unwrap();
        assert_eq!(bundle.priors.len(), 1);
        let m = bundle.num_residuals();
        let mut r = DVector::zeros(m);
        let mut analytic = DMatrix::zeros(m, bundle.num_params);
        bundle.evaluate(&x, &mut r, Some(&mut analytic)).unwrap();
        let numeric = finite_difference_jacobian(&bundle, &x, 1e-7).unwrap();
        for i in 0..m {
            for j in 0..bundle.num_params {
                let (a, n) = (analytic[(i, j)], numeric[(i, j)]);
                assert!(
                    (a - n).abs() <= 1e-5 * (1.0 + a.abs()),
                    "row {i} col {j}: {a} vs {n}"
                );
            }
        }
    }
}
