//! The bundle-adjustment problem: parameter blocks, observations and priors.
//!
//! An observation `o` of point `X` (world frame, object-space units) in an image with pose
//! `cam_from_world = (R, t)` and camera (lens model with parameters `k`) has the residual
//!
//! ```text
//! e_o = (project_k(R X + t) - px_o) / sigma_px_o          (whitened, dimensionless)
//! ```
//!
//! in pixels ((0, 0) = centre of the top-left pixel, u right, v down) divided by its standard
//! deviation. A prior on a block is the pseudo-observation `(x - mean) / sigma` per parameter;
//! priors are never robustified.
//!
//! The state of a pose is `[r, t]` with `r` the angle-axis vector of `R` (radians) and `t` the
//! translation (object-space units); updates are additive in `r`. Parameter indices of a pose
//! are 0..3 for `r` and 3..6 for `t`; of a point 0..3 for x, y, z; of intrinsics the lens
//! model's `param_names()` order.

use collinear_camera::Camera;
use collinear_geom::Rigid3;
use nalgebra::{Vector2, Vector3};

use crate::error::{invalid, BlockId, Result, SolveError};

/// The camera model and parameters of one or more images.
#[derive(Clone, Debug)]
pub struct IntrinsicsBlock {
    /// Lens model, parameters (pixels, normalised coordinates) and image size.
    pub camera: Camera,
    /// Per parameter (in `param_names()` order): true = held at its current value.
    pub fixed: Vec<bool>,
    /// Optional prior on the parameters.
    pub prior: Option<IntrinsicsPrior>,
}

/// A prior on intrinsics: `(k_i - mean_i) / sigma_i` for every parameter with a finite sigma.
#[derive(Clone, Debug)]
pub struct IntrinsicsPrior {
    /// Prior values, `param_names()` order.
    pub mean: Vec<f64>,
    /// Standard deviations in the parameters' units; `f64::INFINITY` = no prior on that one.
    pub sigma: Vec<f64>,
}

/// The pose of one image.
#[derive(Clone, Debug)]
pub struct PoseBlock {
    /// `p_in_cam = R p_in_world + t`.
    pub cam_from_world: Rigid3,
    /// Per parameter `[rx, ry, rz, tx, ty, tz]` (angle-axis, translation): true = held fixed.
    pub fixed: [bool; 6],
    /// Optional prior on the pose.
    pub prior: Option<PosePrior>,
}

/// A prior on a pose: `(r - r_mean) / sigma_rotation_rad` (angle-axis difference, valid for
/// rotations well away from pi) and `(t - t_mean) / sigma_translation`.
#[derive(Clone, Debug)]
pub struct PosePrior {
    /// The prior pose `cam_from_world`.
    pub mean: Rigid3,
    /// Standard deviations of the angle-axis components, radians (`INFINITY` = none).
    pub sigma_rotation_rad: Vector3<f64>,
    /// Standard deviations of the translation, object-space units (`INFINITY` = none).
    pub sigma_translation: Vector3<f64>,
}

/// An object point.
#[derive(Clone, Debug)]
pub struct PointBlock {
    /// Coordinates in the world frame, object-space units.
    pub p_in_world: Vector3<f64>,
    /// Per coordinate: true = held fixed.
    pub fixed: [bool; 3],
    /// Optional prior (for example a control point).
    pub prior: Option<PointPrior>,
}

/// A prior on a point: `(X - mean) / sigma` per coordinate.
#[derive(Clone, Debug)]
pub struct PointPrior {
    /// Prior coordinates (world frame).
    pub mean: Vector3<f64>,
    /// Standard deviations, object-space units (`INFINITY` = none).
    pub sigma: Vector3<f64>,
}

/// One image measurement of one point.
#[derive(Clone, Debug)]
pub struct Observation {
    /// Index into [`Problem::intrinsics`].
    pub intrinsics: usize,
    /// Index into [`Problem::poses`].
    pub pose: usize,
    /// Index into [`Problem::points`].
    pub point: usize,
    /// Measured pixel (u right, v down, (0, 0) = centre of the top-left pixel).
    pub px: Vector2<f64>,
    /// Standard deviation of each pixel coordinate, pixels (> 0).
    pub sigma_px: f64,
}

/// A bundle-adjustment problem: what is estimated and what was measured. How to solve it is
/// [`crate::SolverOptions`].
#[derive(Clone, Debug, Default)]
pub struct Problem {
    /// Camera intrinsics blocks, shared by any number of images.
    pub intrinsics: Vec<IntrinsicsBlock>,
    /// Image poses.
    pub poses: Vec<PoseBlock>,
    /// Object points.
    pub points: Vec<PointBlock>,
    /// Image observations.
    pub observations: Vec<Observation>,
}

impl IntrinsicsBlock {
    /// A block with every parameter free and no prior.
    pub fn free(camera: Camera) -> Self {
        let n = camera.params.len();
        Self {
            camera,
            fixed: vec![false; n],
            prior: None,
        }
    }
}

impl PoseBlock {
    /// A free pose without prior.
    pub fn free(cam_from_world: Rigid3) -> Self {
        Self {
            cam_from_world,
            fixed: [false; 6],
            prior: None,
        }
    }
    /// A pose held entirely fixed.
    pub fn fixed(cam_from_world: Rigid3) -> Self {
        Self {
            cam_from_world,
            fixed: [true; 6],
            prior: None,
        }
    }
}

impl PointBlock {
    /// A free point without prior.
    pub fn free(p_in_world: Vector3<f64>) -> Self {
        Self {
            p_in_world,
            fixed: [false; 3],
            prior: None,
        }
    }
}

fn check_sigmas(what: String, sigma: &[f64]) -> Result<()> {
    for (k, s) in sigma.iter().enumerate() {
        if !(*s > 0.0) {
            return Err(invalid(
                format!("{what} sigma[{k}]"),
                format!("must be > 0 (INFINITY for no prior), got {s}"),
            ));
        }
    }
    Ok(())
}

fn check_finite(what: String, values: &[f64]) -> Result<()> {
    if let Some((k, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(invalid(
            format!("{what}[{k}]"),
            format!("must be finite, got {v}"),
        ));
    }
    Ok(())
}

impl Problem {
    /// Number of residuals (2 per observation plus one per finite prior sigma).
    pub fn num_residuals(&self) -> usize {
        let finite = |s: &[f64]| s.iter().filter(|v| v.is_finite()).count();
        let mut m = 2 * self.observations.len();
        for b in &self.intrinsics {
            m += b.prior.as_ref().map_or(0, |p| finite(&p.sigma));
        }
        for b in &self.poses {
            m += b.prior.as_ref().map_or(0, |p| {
                finite(p.sigma_rotation_rad.as_slice()) + finite(p.sigma_translation.as_slice())
            });
        }
        for b in &self.points {
            m += b.prior.as_ref().map_or(0, |p| finite(p.sigma.as_slice()));
        }
        m
    }

    /// Number of free (not fixed) parameters.
    pub fn num_free_params(&self) -> usize {
        let free = |f: &[bool]| f.iter().filter(|v| !**v).count();
        self.intrinsics
            .iter()
            .map(|b| free(&b.fixed))
            .sum::<usize>()
            + self.poses.iter().map(|b| free(&b.fixed)).sum::<usize>()
            + self.points.iter().map(|b| free(&b.fixed)).sum::<usize>()
    }

    /// Checks indices, finiteness, sigmas, camera parameters, and that every observed point
    /// projects at the initial values. The error names the offending block or observation.
    pub fn validate(&self) -> Result<()> {
        for (i, b) in self.intrinsics.iter().enumerate() {
            b.camera
                .validate()
                .map_err(|e| invalid(format!("intrinsics block {i}"), e.to_string()))?;
            let n = b.camera.params.len();
            if b.fixed.len() != n {
                return Err(invalid(
                    format!("intrinsics block {i} fixed"),
                    format!(
                        "has {} flags but the lens model has {n} parameters",
                        b.fixed.len()
                    ),
                ));
            }
            if let Some(p) = &b.prior {
                if p.mean.len() != n || p.sigma.len() != n {
                    return Err(invalid(
                        format!("intrinsics block {i} prior"),
                        format!("mean and sigma need {n} entries each"),
                    ));
                }
                check_finite(format!("intrinsics block {i} prior mean"), &p.mean)?;
                check_sigmas(format!("intrinsics block {i} prior"), &p.sigma)?;
            }
        }
        for (i, b) in self.poses.iter().enumerate() {
            let pose = &b.cam_from_world;
            check_finite(format!("pose {i} rotation"), pose.rotation.as_slice())?;
            check_finite(format!("pose {i} translation"), pose.translation.as_slice())?;
            let orth =
                (pose.rotation.transpose() * pose.rotation - nalgebra::Matrix3::identity()).norm();
            if !(orth < 1e-6 && pose.rotation.determinant() > 0.0) {
                return Err(invalid(
                    format!("pose {i} rotation"),
                    "is not a rotation (orthonormal, det +1); orthonormalise it",
                ));
            }
            if let Some(p) = &b.prior {
                check_finite(
                    format!("pose {i} prior rotation"),
                    p.mean.rotation.as_slice(),
                )?;
                check_finite(
                    format!("pose {i} prior translation"),
                    p.mean.translation.as_slice(),
                )?;
                check_sigmas(
                    format!("pose {i} prior rotation"),
                    p.sigma_rotation_rad.as_slice(),
                )?;
                check_sigmas(
                    format!("pose {i} prior translation"),
                    p.sigma_translation.as_slice(),
                )?;
            }
        }
        for (i, b) in self.points.iter().enumerate() {
            check_finite(format!("point {i}"), b.p_in_world.as_slice())?;
            if let Some(p) = &b.prior {
                check_finite(format!("point {i} prior mean"), p.mean.as_slice())?;
                check_sigmas(format!("point {i} prior"), p.sigma.as_slice())?;
            }
        }
        for (o, obs) in self.observations.iter().enumerate() {
            let check = |what: &'static str, index: usize, len: usize| {
                if index >= len {
                    Err(SolveError::UnknownIndex {
                        observation: o,
                        what,
                        index,
                        len,
                    })
                } else {
                    Ok(())
                }
            };
            check("intrinsics", obs.intrinsics, self.intrinsics.len())?;
            check("pose", obs.pose, self.poses.len())?;
            check("point", obs.point, self.points.len())?;
            check_finite(format!("observation {o} pixel"), obs.px.as_slice())?;
            if !(obs.sigma_px > 0.0 && obs.sigma_px.is_finite()) {
                return Err(invalid(
                    format!("observation {o} sigma_px"),
                    format!("must be finite and > 0, got {}", obs.sigma_px),
                ));
            }
            let (Some(cam), Some(pose), Some(point)) = (
                self.intrinsics.get(obs.intrinsics),
                self.poses.get(obs.pose),
                self.points.get(obs.point),
            ) else {
                continue;
            };
            let p_in_cam = pose.cam_from_world.apply(&point.p_in_world);
            cam.camera
                .project(&p_in_cam)
                .map_err(|source| SolveError::NotProjectable {
                    observation: o,
                    pose: obs.pose,
                    point: obs.point,
                    source,
                })?;
        }
        Ok(())
    }

    /// Blocks that no observation and no prior touches while having free parameters: they are
    /// undetermined. Also points with free coordinates seen by fewer than two images and
    /// without prior (their depth is undetermined).
    pub fn undetermined_blocks(&self) -> Vec<BlockId> {
        let mut seen_i = vec![0usize; self.intrinsics.len()];
        let mut seen_c = vec![0usize; self.poses.len()];
        let mut seen_p: Vec<Vec<usize>> = vec![Vec::new(); self.points.len()];
        for o in &self.observations {
            if let Some(v) = seen_i.get_mut(o.intrinsics) {
                *v += 1;
            }
            if let Some(v) = seen_c.get_mut(o.pose) {
                *v += 1;
            }
            if let Some(v) = seen_p.get_mut(o.point) {
                if !v.contains(&o.pose) {
                    v.push(o.pose);
                }
            }
        }
        let mut out = Vec::new();
        for (i, b) in self.intrinsics.iter().enumerate() {
            if seen_i[i] == 0 && b.prior.is_none() && b.fixed.iter().any(|f| !f) {
                out.push(BlockId::Intrinsics(i));
            }
        }
        for (i, b) in self.poses.iter().enumerate() {
            // A pose needs at least 3 points to be determined; fewer is certainly singular.
            if seen_c[i] < 3 && b.prior.is_none() && b.fixed.iter().any(|f| !f) {
                out.push(BlockId::Pose(i));
            }
        }
        for (i, b) in self.points.iter().enumerate() {
            if seen_p[i].len() < 2 && b.prior.is_none() && b.fixed.iter().any(|f| !f) {
                out.push(BlockId::Point(i));
            }
        }
        out
    }
}
