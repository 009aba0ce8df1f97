//! Projection of many points with the camera validated and its coefficients unpacked once.
//!
//! [`Camera::project`] re-validates the parameters and unpacks them into the model's
//! coefficients on every call, because the fields of a [`Camera`] are public and may have been
//! edited into an invalid state. A [`Projector`] does both once and borrows the camera, so the
//! parameters cannot change while it exists. Every `Camera` projection and unprojection runs
//! through the same [`PreparedModel`] code, so a `Projector` returns bit-identical pixels, rays
//! and errors.

use nalgebra::{DMatrix, Matrix2x3, Vector2, Vector3};

use crate::camera::UNPROJECT_TOLERANCE_PX;
use crate::error::{CameraError, Result};
use crate::model::LensModel;
use crate::perspective::Perspective;
use crate::splined::{self, SplinedProjection};
use crate::Camera;
use crate::{double_sphere, eucm, kannala_brandt, mei, opencv};

/// A lens model with its parameters unpacked into the model's coefficients (not
/// range-checked: [`Camera::validate`] does that).
// Built on the stack by every `Camera::project` call: boxing the large OpenCV variant (its
// precomputed tilt matrices) would allocate on each call instead.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub(crate) enum PreparedModel<'a> {
    Perspective(Perspective),
    KannalaBrandt(kannala_brandt::Coeffs),
    DoubleSphere(double_sphere::Coeffs),
    Eucm(eucm::Coeffs),
    Mei(mei::Coeffs),
    /// Borrows the spline values from the parameters.
    Splined(splined::Coeffs<'a>),
}

impl<'a> PreparedModel<'a> {
    #[inline(always)]
    pub(crate) fn new(model: &LensModel, params: &'a [f64]) -> Result<PreparedModel<'a>> {
        match model {
            LensModel::KannalaBrandt { .. } => Ok(PreparedModel::KannalaBrandt(
                kannala_brandt::coeffs(model, params)?,
            )),
            LensModel::DoubleSphere => {
                Ok(PreparedModel::DoubleSphere(double_sphere::coeffs(params)?))
            }
            LensModel::Eucm => Ok(PreparedModel::Eucm(eucm::coeffs(params)?)),
            LensModel::Mei => Ok(PreparedModel::Mei(mei::coeffs(params)?)),
            LensModel::SplinedStereographic { .. } => {
                Ok(PreparedModel::Splined(splined::coeffs(model, params)?))
            }
            _ => Ok(PreparedModel::Perspective(Perspective::new(model, params)?)),
        }
    }

    /// Pixel and d px / d point of camera-frame point `p`; `d_params` (zeroed,
    /// 2 x num_params) receives d px / d params.
    #[inline]
    pub(crate) fn project(
        &self,
        p: &Vector3<f64>,
        d_params: Option<&mut DMatrix<f64>>,
    ) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFiniteInput {
                what: format!("camera-frame point ({}, {}, {})", p.x, p.y, p.z),
            });
        }
        let (px, d_point) = match self {
            PreparedModel::Perspective(m) => project_perspective(m, p, d_params)?,
            PreparedModel::KannalaBrandt(c) => kannala_brandt::project(c, p, d_params)?,
            PreparedModel::DoubleSphere(c) => double_sphere::project(c, p, d_params)?,
            PreparedModel::Eucm(c) => eucm::project(c, p, d_params)?,
            PreparedModel::Mei(c) => mei::project(c, p, d_params)?,
            PreparedModel::Splined(c) => splined::project(c, p, d_params)?,
        };
        if !(px.iter().all(|v| v.is_finite()) && d_point.iter().all(|v| v.is_finite())) {
            return Err(CameraError::OutsideValidRegion {
                what: format!("projection of ({}, {}, {}) is not finite", p.x, p.y, p.z),
            });
        }
        Ok((px, d_point))
    }

    /// Unit ray of pixel `px`, which the caller has checked to be finite.
    pub(crate) fn unproject(&self, px: &Vector2<f64>) -> Result<Vector3<f64>> {
        match self {
            PreparedModel::Perspective(m) => {
                let xy = unproject_perspective(m, px)?;
                Ok(Vector3::new(xy.x, xy.y, 1.0).normalize())
            }
            PreparedModel::KannalaBrandt(c) => {
                let (ray, iterations) = kannala_brandt::unproject(c, px)?;
                self.verified(px, ray, iterations)
            }
            PreparedModel::DoubleSphere(c) => {
                self.verified(px, double_sphere::unproject(c, px)?, 0)
            }
            PreparedModel::Eucm(c) => self.verified(px, eucm::unproject(c, px)?, 0),
            PreparedModel::Mei(c) => {
                let (ray, iterations) = mei::unproject(c, px)?;
                self.verified(px, ray, iterations)
            }
            PreparedModel::Splined(c) => {
                let (ray, iterations) = splined::unproject(c, px)?;
                self.verified(px, ray, iterations)
            }
        }
    }

    /// `ray`, unprojected from `px` (in `iterations`, 0 for a closed form), if it lies in the
    /// valid region and projects back to within [`UNPROJECT_TOLERANCE_PX`] of `px`.
    fn verified(
        &self,
        px: &Vector2<f64>,
        ray: Vector3<f64>,
        iterations: usize,
    ) -> Result<Vector3<f64>> {
        let (back, _) = self.project(&ray, None)?;
        let residual_px = (back - px).norm();
        if !(residual_px <= UNPROJECT_TOLERANCE_PX) {
            return Err(CameraError::UnprojectionDidNotConverge {
                u: px.x,
                v: px.y,
                iterations,
                residual_px,
            });
        }
        Ok(ray)
    }

    /// Normalised coordinates of the ray of pixel `px` (checked finite by the caller).
    pub(crate) fn unproject_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>> {
        if let PreparedModel::Perspective(m) = self {
            return unproject_perspective(m, px);
        }
        let ray = self.unproject(px)?;
        if !(ray.z > 0.0) {
            return Err(CameraError::OutsideValidRegion {
                what: format!(
                    "pixel ({}, {}) looks at {:.3} degrees from the optical axis; normalised \
                     coordinates exist only below 90 degrees",
                    px.x,
                    px.y,
                    ray.z.clamp(-1.0, 1.0).acos().to_degrees()
                ),
            });
        }
        Ok(Vector2::new(ray.x / ray.z, ray.y / ray.z))
    }
}

#[inline]
fn project_perspective(
    model: &Perspective,
    p: &Vector3<f64>,
    d_params: Option<&mut DMatrix<f64>>,
) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
    if !(p.z > 0.0) {
        return Err(CameraError::PointBehindCamera { z: p.z });
    }
    let xy = Vector2::new(p.x / p.z, p.y / p.z);
    let d_xy_d_p = Matrix2x3::new(1.0 / p.z, 0.0, -xy.x / p.z, 0.0, 1.0 / p.z, -xy.y / p.z);
    let f = model.image_from_normalized(&xy, d_params)?;
    Ok((f.px, f.d_px_d_xy * d_xy_d_p))
}

fn unproject_perspective(model: &Perspective, px: &Vector2<f64>) -> Result<Vector2<f64>> {
    let inv = model.normalized_from_image(px)?;
    if !(inv.residual_px <= UNPROJECT_TOLERANCE_PX) {
        return Err(CameraError::UnprojectionDidNotConverge {
            u: px.x,
            v: px.y,
            iterations: inv.iterations,
            residual_px: inv.residual_px,
        });
    }
    Ok(inv.xy)
}

fn check_finite_pixel(px: &Vector2<f64>) -> Result<()> {
    if !px.iter().all(|v| v.is_finite()) {
        return Err(CameraError::NonFiniteInput {
            what: format!("pixel ({}, {})", px.x, px.y),
        });
    }
    Ok(())
}

/// A [`Camera`] whose parameters have been validated once, for projecting (and unprojecting)
/// many points: per-point calls skip the validation and unpacking that every [`Camera`]
/// method repeats.
///
/// Results are bit-identical to the `Camera` methods of the same name, errors included (same
/// variant and message), because those methods run the same code. The projector borrows the
/// camera, so its parameters cannot be edited while it exists. Frames and pixels as in
/// [`Camera::project`]: camera frame x right, y down, z forward; pixel (0, 0) = centre of the
/// top-left pixel. `Projector` is `Sync`, so one can serve many threads.
///
/// ```
/// # use collinear_camera::{Camera, ImageSize, LensModel};
/// # use nalgebra::{Vector2, Vector3};
/// let size = ImageSize { width: 640, height: 480 };
/// let cam = Camera::new(LensModel::PinholeSquare, vec![500.0, 319.5, 239.5], size)?;
/// let projector = cam.projector()?;
/// let points = [Vector3::new(0.1, 0.0, 1.0), Vector3::new(0.0, 0.0, -1.0)];
/// let mut pixels = [None; 2];
/// projector.project_batch(&points, &mut pixels)?;
/// assert_eq!(pixels, [Some(Vector2::new(369.5, 239.5)), None]); // the second is behind
/// # Ok::<(), collinear_camera::CameraError>(())
/// ```
#[derive(Clone, Debug)]
pub struct Projector<'a> {
    camera: &'a Camera,
    model: PreparedModel<'a>,
}

impl Camera {
    /// A [`Projector`] for this camera. Validates what [`Camera::project`] validates (the
    /// parameters, not the image size) and fails with the same errors.
    pub fn projector(&self) -> Result<Projector<'_>> {
        self.validate_params()?;
        Ok(Projector {
            camera: self,
            model: PreparedModel::new(&self.model, &self.params)?,
        })
    }

    /// Projects every point of `points` (camera frame) into `out` (pixels), validating the
    /// parameters once: `out[i]` is `Some(pixel)` where [`Camera::project`] succeeds for
    /// `points[i]`, bit-identical to it, and `None` where it errs (behind the camera, outside
    /// the valid region, non-finite). See [`Projector::project_batch`].
    ///
    /// Errors: the parameter errors of [`Camera::new`] (before any point is projected), and
    /// `BatchLengthMismatch` when the slices differ in length.
    pub fn project_batch(
        &self,
        points: &[Vector3<f64>],
        out: &mut [Option<Vector2<f64>>],
    ) -> Result<()> {
        self.projector()?.project_batch(points, out)
    }
}

impl<'a> Projector<'a> {
    /// The camera this projector was made from.
    pub fn camera(&self) -> &'a Camera {
        self.camera
    }

    /// [`Camera::project`] without the per-call validation: the pixel of camera-frame point
    /// `p_in_cam`, or the same error.
    #[inline]
    pub fn project(&self, p_in_cam: &Vector3<f64>) -> Result<Vector2<f64>> {
        self.model.project(p_in_cam, None).map(|(px, _)| px)
    }

    /// [`Camera::project_with_jacobians_into`] without the per-call validation: the pixel and
    /// d px / d point of `p_in_cam`, with d px / d params written into `d_px_d_params`
    /// (resized to 2 x num_params, column-major: entry (row, param) at `2 * param + row`).
    /// On error the buffer's contents are unspecified.
    pub fn project_with_jacobians_into(
        &self,
        p_in_cam: &Vector3<f64>,
        d_px_d_params: &mut Vec<f64>,
    ) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
        let n = self.camera.model.num_params();
        let mut buf = std::mem::take(d_px_d_params);
        buf.clear();
        buf.resize(2 * n, 0.0);
        let mut jac = DMatrix::from_vec(2, n, buf);
        let result = self.model.project(p_in_cam, Some(&mut jac));
        *d_px_d_params = jac.data.into();
        let (px, d_px_d_point) = result?;
        if !d_px_d_params.iter().all(|v| v.is_finite()) {
            return Err(CameraError::OutsideValidRegion {
                what: "parameter Jacobian is not finite".to_string(),
            });
        }
        Ok((px, d_px_d_point))
    }

    /// Projects `points[i]` into `out[i]`: `Some(pixel)` bit-identical to
    /// [`Camera::project`], `None` where that errs (the reason is dropped; call
    /// [`Projector::project`] on the point for it). Errors only with `BatchLengthMismatch`
    /// when the slices differ in length, before writing anything.
    ///
    /// Untilted OpenCV cameras (the common case) run a branch-free kernel that evaluates the
    /// same expressions for several points at once, vectorised with AVX2 where the CPU has
    /// it; several times faster than a loop over [`Projector::project`]. Other models loop.
    pub fn project_batch(
        &self,
        points: &[Vector3<f64>],
        out: &mut [Option<Vector2<f64>>],
    ) -> Result<()> {
        if points.len() != out.len() {
            return Err(CameraError::BatchLengthMismatch {
                points: points.len(),
                out: out.len(),
            });
        }
        self.project_each(points.len(), |i| points[i], |i, px| out[i] = px);
        Ok(())
    }

    /// [`Projector::project_batch`] without the slices: projects the camera-frame points
    /// `point(0)`, ..., `point(n - 1)` and calls `sink(i, pixel)` for each, in order of `i`,
    /// with `Some(pixel)` bit-identical to [`Camera::project`] and `None` where that errs.
    /// For callers that compute their points (the rays of a pixel grid) and consume the
    /// pixels at once: no buffer of points or results is needed, and the untilted OpenCV
    /// kernel of `project_batch` runs on the points as they are generated.
    #[inline]
    pub fn project_each(
        &self,
        n: usize,
        point: impl Fn(usize) -> Vector3<f64>,
        mut sink: impl FnMut(usize, Option<Vector2<f64>>),
    ) {
        let generic = |p: &Vector3<f64>| self.project(p).ok();
        if let PreparedModel::Perspective(Perspective::OpenCv(m)) = &self.model {
            if opencv::project_each(m, n, &point, &mut sink, &generic) {
                return;
            }
        }
        for i in 0..n {
            sink(i, generic(&point(i)));
        }
    }

    /// The projection of `p_in_cam` by a splined camera with its parameter Jacobian in sparse
    /// form (the core and the (order + 1)^2 knots of its patch): the same pixel and
    /// d px / d point as [`Projector::project_with_jacobians_into`], and its non-zero
    /// d px / d params entries. Errors: as [`Projector::project`], and `UnknownModel` for a
    /// camera that is not splined.
    pub fn project_splined_sparse(&self, p_in_cam: &Vector3<f64>) -> Result<SplinedProjection> {
        let PreparedModel::Splined(c) = &self.model else {
            return Err(CameraError::UnknownModel {
                name: self.camera.model.name(),
                known: "a splined-stereographic model (the only one with a sparse Jacobian)"
                    .to_string(),
            });
        };
        if !p_in_cam.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFiniteInput {
                what: format!(
                    "camera-frame point ({}, {}, {})",
                    p_in_cam.x, p_in_cam.y, p_in_cam.z
                ),
            });
        }
        splined::project_sparse(c, p_in_cam)
    }

    /// [`Camera::unproject`] without the per-call validation: the unit ray (camera frame) of
    /// pixel `px`, or the same error.
    pub fn unproject(&self, px: &Vector2<f64>) -> Result<Vector3<f64>> {
        check_finite_pixel(px)?;
        self.model.unproject(px)
    }

    /// [`Camera::unproject_normalized`] without the per-call validation.
    pub fn unproject_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>> {
        check_finite_pixel(px)?;
        self.model.unproject_normalized(px)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_models::{opencv, representative_cameras, FISHEYE};
    use crate::ImageSize;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// The model table plus one folding camera of each kind (the folding tests of
    /// `camera.rs`), so that every error branch of the projection is reached.
    fn cameras() -> Vec<Camera> {
        let mut cams = representative_cameras();
        cams.push(
            Camera::new(
                opencv(4),
                vec![1000.0, 1000.0, 500.0, 500.0, -0.5, 0.0, 0.0, 0.0],
                ImageSize {
                    width: 1000,
                    height: 1000,
                },
            )
            .unwrap(),
        );
        cams.push(
            Camera::new(
                LensModel::KB4,
                vec![300.0, 300.0, 640.0, 480.0, -0.2, 0.0, 0.0, 0.0],
                FISHEYE,
            )
            .unwrap(),
        );
        cams
    }

    /// Directions over the whole sphere (behind the camera, on the z = 0 plane, beyond the
    /// fold) and normalised coordinates out to |x| 1.5, plus the special points.
    fn points(rng: &mut StdRng) -> Vec<Vector3<f64>> {
        let mut pts = Vec::new();
        for _ in 0..1500 {
            let theta: f64 = rng.random_range(0.0..3.2);
            let phi: f64 = rng.random_range(-3.2..3.2);
            let d: f64 = rng.random_range(0.1..10.0);
            pts.push(
                Vector3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ) * d,
            );
            let xy = Vector2::new(rng.random_range(-1.5..1.5), rng.random_range(-1.2..1.2));
            pts.push(Vector3::new(xy.x, xy.y, 1.0) * d);
        }
        pts.extend([
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.5, 0.0),
            Vector3::new(f64::NAN, 0.0, 1.0),
            Vector3::new(0.0, f64::INFINITY, 1.0),
        ]);
        pts
    }

    fn bits(v: &Vector2<f64>) -> [u64; 2] {
        [v.x.to_bits(), v.y.to_bits()]
    }

    /// Bit-identical (not merely within an ulp): the projector and `Camera::project` must
    /// agree on every pixel and on every error, message included.
    #[test]
    fn projector_and_batch_are_bit_identical_to_project() {
        let mut rng = StdRng::seed_from_u64(3);
        for cam in cameras() {
            let pts = points(&mut rng);
            let projector = cam.projector().unwrap();
            let mut batch = vec![Some(Vector2::new(7.0, 7.0)); pts.len()]; // stale: overwritten
            cam.project_batch(&pts, &mut batch).unwrap();
            let (mut ok, mut err) = (0, 0);
            for (p, b) in pts.iter().zip(&batch) {
                let single = projector.project(p);
                match (cam.project(p), &single) {
                    (Ok(a), Ok(c)) => {
                        assert_eq!(bits(&a), bits(c), "{} {p:?}", cam.model);
                        ok += 1;
                    }
                    (Err(a), Err(c)) => {
                        assert_eq!(&a, c, "{} {p:?}", cam.model);
                        err += 1;
                    }
                    (a, c) => panic!("{} {p:?}: {a:?} vs {c:?}", cam.model),
                }
                assert_eq!(single.ok().as_ref().map(bits), b.as_ref().map(bits));
            }
            // Both outcomes must be exercised for the comparison to mean anything (the
            // representative fisheye fails only at the special points: it sees to theta < pi).
            assert!(ok > 100 && err >= 3, "{}: {ok} ok, {err} errors", cam.model);
        }
    }

    #[test]
    fn projector_unprojection_is_bit_identical() {
        let mut rng = StdRng::seed_from_u64(4);
        for cam in cameras() {
            let projector = cam.projector().unwrap();
            let (w, h) = (
                f64::from(cam.image_size.width),
                f64::from(cam.image_size.height),
            );
            for i in 0..300 {
                // out to 30% beyond the image, where the folding cameras have no preimage
                let px = if i == 0 {
                    Vector2::new(f64::NAN, 1.0)
                } else {
                    Vector2::new(
                        rng.random_range(-0.3 * w..1.3 * w),
                        rng.random_range(-0.3 * h..1.3 * h),
                    )
                };
                let key = |r: &Vector3<f64>| [r.x.to_bits(), r.y.to_bits(), r.z.to_bits()];
                assert_eq!(
                    cam.unproject(&px).as_ref().map(key),
                    projector.unproject(&px).as_ref().map(key),
                    "{} {px:?}",
                    cam.model
                );
                assert_eq!(
                    cam.unproject_normalized(&px).as_ref().map(bits),
                    projector.unproject_normalized(&px).as_ref().map(bits),
                    "{} {px:?}",
                    cam.model
                );
            }
        }
    }

    /// Pixels computed by `Camera::project` as it was before the projector existed (it
    /// validated and unpacked per call), bit for bit: the refactoring that made it share the
    /// projector's code must not have moved any number.
    #[test]
    fn pixels_equal_the_pre_projector_implementation() {
        let golden: [(&str, [u64; 2]); 12] = [
            ("pinhole", [0x40a3d1cfcfcfcfd0, 0x4091d81212121212]),
            ("pinhole-skew", [0x40a3d14545454546, 0x4091d81212121212]),
            ("pinhole-square", [0x40a3d0ededededee, 0x4091d7b1b1b1b1b1]),
            ("opencv4", [0x40a3cbfc50cb1765, 0x4091dff4893588d2]),
            ("opencv5", [0x40a3cbfc0ad1db16, 0x4091dff4e667c344]),
            ("opencv8", [0x40a3cbd979661cc6, 0x4091e022f0bf1156]),
            ("opencv12", [0x40a3cc254d3c78e2, 0x4091dfdb85d8ed7d]),
            ("opencv14", [0x40a3cbe3a1312ac7, 0x4091e04ae380af92]),
            ("brown-k3", [0x40a3cb3af2bfedc4, 0x4091df4b0099b1ea]),
            ("brown-k5-p-b", [0x40a3cb1de04a14e1, 0x4091dfc5967826ff]),
            ("brown-k7-p-b", [0x40a3cb1de04a1663, 0x4091dfc5967824fb]),
            ("kannala-brandt", [0x409530c51ebf8931, 0x4088fc0f513058d8]),
        ];
        for (cam, (name, want)) in representative_cameras().iter().zip(golden) {
            assert_eq!(cam.model.name(), name);
            let p = if cam.model == LensModel::KB4 {
                Vector3::new(0.9, 0.4, -0.3)
            } else {
                Vector3::new(0.3, -0.2, 1.7)
            };
            let projector = cam.projector().unwrap();
            assert_eq!(bits(&projector.project(&p).unwrap()), want, "{name}");
            assert_eq!(bits(&cam.project(&p).unwrap()), want, "{name}");
        }
    }

    #[test]
    fn bad_cameras_and_lengths_are_typed_errors() {
        let mut cam = representative_cameras().swap_remove(4);
        let p = [Vector3::new(0.1, 0.2, 1.0); 3];
        let mut out = [None; 2];
        assert_eq!(
            cam.project_batch(&p, &mut out),
            Err(CameraError::BatchLengthMismatch { points: 3, out: 2 })
        );
        cam.params[5] = f64::NAN;
        assert!(matches!(
            cam.projector(),
            Err(CameraError::InvalidParameter { .. })
        ));
        let mut out = [None; 3];
        assert!(matches!(
            cam.project_batch(&p, &mut out),
            Err(CameraError::InvalidParameter { .. })
        ));
        cam.params.pop();
        assert!(matches!(
            cam.projector(),
            Err(CameraError::WrongParameterCount { .. })
        ));
    }
}
