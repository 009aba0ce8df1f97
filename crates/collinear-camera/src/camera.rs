//! A calibrated camera: a lens model, its parameters and the image size.
//!
//! Frames and units: camera frame x right, y down, z forward; pixels with (0, 0) at the centre
//! of the top-left pixel, u right, v down, so a W x H image covers u in [-0.5, W - 0.5] and
//! v in [-0.5, H - 0.5]. Jacobians have the dependent variables (u, v) on the rows and
//! parameters in `LensModel::param_names` order.

use nalgebra::{DMatrix, Matrix2x3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CameraError, Result};
use crate::model::{BrownLayout, LensModel, OpenCvLayout};
use crate::projector::PreparedModel;

/// Largest accepted reprojection residual of [`Camera::unproject`], in pixels: an unprojection
/// whose ray does not project back to within this distance of the pixel is an error. Newton's
/// method normally ends at the rounding floor: the tests measure at most 1.1e-12 px over whole
/// 4000 x 3000 images, extreme corners included, for every representative model (OpenCV 4..14,
/// Brown up to K7 with P and B), and 4e-13 px over a 1280 x 960 fisheye out to ~106 degrees.
pub const UNPROJECT_TOLERANCE_PX: f64 = 1e-10;

/// Image size in pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageSize {
    /// Number of pixel columns (u direction).
    pub width: u32,
    /// Number of pixel rows (v direction).
    pub height: u32,
}

impl ImageSize {
    /// The image centre ((W - 1) / 2, (H - 1) / 2) in pixels ((0, 0) = centre of the top-left
    /// pixel).
    pub fn center(&self) -> Vector2<f64> {
        Vector2::new(
            (f64::from(self.width) - 1.0) / 2.0,
            (f64::from(self.height) - 1.0) / 2.0,
        )
    }
}

/// A camera: lens model, parameters (in `model.param_names()` order, pixels / normalised
/// coordinates) and image size.
///
/// The fields are public for (de)serialisation; every operation re-validates them, so a camera
/// edited into an invalid state gives errors rather than wrong numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// The lens model.
    pub model: LensModel,
    /// Parameter values in `model.param_names()` order.
    pub params: Vec<f64>,
    /// Image size in pixels.
    pub image_size: ImageSize,
}

/// A projected pixel with its analytic Jacobians.
#[derive(Clone, Debug, PartialEq)]
pub struct Projection {
    /// Pixel (u, v), (0, 0) = centre of the top-left pixel.
    pub px: Vector2<f64>,
    /// d (u, v) / d (x, y, z) of the camera-frame point, 2 x 3.
    pub d_px_d_point: Matrix2x3<f64>,
    /// d (u, v) / d params, 2 x num_params, columns in `param_names()` order.
    pub d_px_d_params: DMatrix<f64>,
}

impl Camera {
    /// A validated camera. Errors: wrong parameter count, a non-finite parameter, a focal length
    /// (fx, fy or c) <= 0, Brown 1 + B1 <= 0, an OpenCV tilt angle with |tau| >= pi/2,
    /// Kannala-Brandt radial terms outside 1..=6, Double Sphere xi outside (-1, 1) or alpha
    /// outside [0, 1], EUCM alpha outside [0, 1] or beta <= 0, Mei xi <= -1, or a zero image
    /// dimension.
    pub fn new(model: LensModel, params: Vec<f64>, image_size: ImageSize) -> Result<Camera> {
        let camera = Camera {
            model,
            params,
            image_size,
        };
        camera.validate()?;
        Ok(camera)
    }

    /// Checks the invariants that [`Camera::new`] establishes.
    pub fn validate(&self) -> Result<()> {
        let ImageSize { width, height } = self.image_size;
        if width == 0 || height == 0 {
            return Err(CameraError::InvalidImageSize { width, height });
        }
        self.validate_params()
    }

    /// Runs on every projection, so it allocates nothing unless it fails.
    pub(crate) fn validate_params(&self) -> Result<()> {
        let expected = self.model.num_params();
        if self.params.len() != expected {
            return Err(CameraError::WrongParameterCount {
                model: self.model.name(),
                expected,
                got: self.params.len(),
            });
        }
        let invalid = |i: usize, value: f64, reason: &str| CameraError::InvalidParameter {
            name: self
                .model
                .param_names()
                .get(i)
                .copied()
                .unwrap_or("?")
                .to_string(),
            value,
            reason: reason.to_string(),
        };
        if let Some((i, &v)) = self.params.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(invalid(i, v, "parameters must be finite"));
        }
        let num_focal = self.model.num_focal();
        if let Some((i, &v)) = self
            .params
            .iter()
            .take(num_focal)
            .enumerate()
            .find(|(_, v)| !(**v > 0.0))
        {
            return Err(invalid(i, v, "focal length in pixels must be > 0"));
        }
        self.validate_model_specific(&invalid)
    }

    fn validate_model_specific(
        &self,
        invalid: &dyn Fn(usize, f64, &str) -> CameraError,
    ) -> Result<()> {
        let at = |i: usize| self.params.get(i).copied().unwrap_or(f64::NAN);
        if let Err(known) = self.model.check_config() {
            return Err(CameraError::UnknownModel {
                name: self.model.name(),
                known,
            });
        }
        match self.model {
            LensModel::Brown {
                radial,
                decentering,
                affinity,
            } => {
                if let Some(i) = BrownLayout::new(radial, decentering, affinity).affinity {
                    if !(1.0 + at(i) > 0.0) {
                        return Err(invalid(i, at(i), "B1 must be > -1 so that c (1 + B1) > 0"));
                    }
                }
            }
            LensModel::OpenCv(terms) => {
                if let Some(s) = OpenCvLayout::new(&terms).tilt {
                    for i in [s, s + 1] {
                        if !(at(i).abs() < std::f64::consts::FRAC_PI_2) {
                            return Err(invalid(
                                i,
                                at(i),
                                "tilt angles (radians) must satisfy |tau| < pi/2",
                            ));
                        }
                    }
                }
            }
            LensModel::DoubleSphere => {
                if !(at(4) > -1.0 && at(4) < 1.0) {
                    return Err(invalid(4, at(4), "double sphere xi must be in (-1, 1)"));
                }
                if !(0.0..=1.0).contains(&at(5)) {
                    return Err(invalid(5, at(5), "double sphere alpha must be in [0, 1]"));
                }
            }
            LensModel::Eucm => {
                if !(0.0..=1.0).contains(&at(4)) {
                    return Err(invalid(4, at(4), "eucm alpha must be in [0, 1]"));
                }
                if !(at(5) > 0.0) {
                    return Err(invalid(5, at(5), "eucm beta must be > 0"));
                }
            }
            LensModel::Mei if !(at(4) > -1.0) => {
                return Err(invalid(
                    4,
                    at(4),
                    "mei xi must be > -1 (otherwise no direction is in the valid region)",
                ));
            }
            _ => {}
        }
        Ok(())
    }

    /// The value of the parameter called `name` (see `LensModel::param_names`), if the model
    /// has one.
    pub fn param(&self, name: &str) -> Option<f64> {
        let i = self.model.param_names().iter().position(|n| *n == name)?;
        self.params.get(i).copied()
    }

    /// Project a camera-frame point (x right, y down, z forward; any unit) to pixels
    /// ((0, 0) = centre of the top-left pixel).
    ///
    /// Errors: `PointBehindCamera` when z <= 0 for a perspective model; `NonFiniteInput` for a
    /// non-finite point; `OutsideValidRegion` where the model is not one-to-one (Kannala-Brandt
    /// theta >= pi or non-monotonic distortion, beyond the valid angle of Double Sphere, EUCM or
    /// Mei, distortion that folds over, a pole of the rational term); parameter errors as in
    /// [`Camera::new`].
    pub fn project(&self, p_in_cam: &Vector3<f64>) -> Result<Vector2<f64>> {
        self.project_impl(p_in_cam, None).map(|(px, _)| px)
    }

    /// [`Camera::project`] with the analytic Jacobians d px / d point (2 x 3) and
    /// d px / d params (2 x num_params, `param_names()` order).
    pub fn project_with_jacobians(&self, p_in_cam: &Vector3<f64>) -> Result<Projection> {
        let mut buf = Vec::new();
        let (px, d_px_d_point) = self.project_with_jacobians_into(p_in_cam, &mut buf)?;
        Ok(Projection {
            px,
            d_px_d_point,
            d_px_d_params: DMatrix::from_vec(2, self.model.num_params(), buf),
        })
    }

    /// [`Camera::project_with_jacobians`] without allocating once `d_px_d_params` has grown:
    /// returns the pixel and d px / d point, and writes d px / d params into `d_px_d_params`
    /// (resized to 2 x num_params, column-major: entry (row, param) at `2 * param + row`).
    /// Same code and numbers as the allocating method. On error the buffer's contents are
    /// unspecified.
    pub fn project_with_jacobians_into(
        &self,
        p_in_cam: &Vector3<f64>,
        d_px_d_params: &mut Vec<f64>,
    ) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
        self.projector()?
            .project_with_jacobians_into(p_in_cam, d_px_d_params)
    }

    #[inline]
    fn project_impl(
        &self,
        p: &Vector3<f64>,
        d_params: Option<&mut DMatrix<f64>>,
    ) -> Result<(Vector2<f64>, Matrix2x3<f64>)> {
        self.validate_params()?;
        PreparedModel::new(&self.model, &self.params)?.project(p, d_params)
    }

    /// Unit ray in the camera frame (x right, y down, z forward) for pixel `px`
    /// ((0, 0) = centre of the top-left pixel).
    ///
    /// Distorted perspective models: Newton on the normalised coordinates with the analytic
    /// Jacobian; Kannala-Brandt: 2-D Newton on the decentering (if any), then bracketed Newton
    /// on theta; Double Sphere and EUCM: closed form; Mei: Newton on the radial-tangential
    /// distortion, then the closed-form lift to the sphere. The ray is accepted only if it reprojects to
    /// within [`UNPROJECT_TOLERANCE_PX`] of `px` (normally it is ~1e-12 px); otherwise
    /// `UnprojectionDidNotConverge`, or `OutsideValidRegion` when the pixel has no preimage in
    /// the valid region.
    pub fn unproject(&self, px: &Vector2<f64>) -> Result<Vector3<f64>> {
        self.projector()?.unproject(px)
    }

    /// Normalised coordinates (x/z, y/z) of the ray of pixel `px`. Errors as
    /// [`Camera::unproject`], and `OutsideValidRegion` for a fisheye ray at or beyond 90 degrees
    /// (z <= 0), which has no normalised coordinates.
    pub fn unproject_normalized(&self, px: &Vector2<f64>) -> Result<Vector2<f64>> {
        self.projector()?.unproject_normalized(px)
    }
}

#[cfg(test)]
mod tests {
    //! The generic harness: every test here runs over the whole table of
    //! `test_models::representative_cameras`.

    use super::*;
    use crate::test_models::{representative_cameras, BIG};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    const EPS: f64 = f64::EPSILON;

    /// Random pixels over the whole image [-0.5, W-0.5] x [-0.5, H-0.5]; every fifth one lies in
    /// one of the four corner boxes (1% of the image size), where distortion is largest.
    fn random_pixel(rng: &mut StdRng, size: &ImageSize, i: usize) -> Vector2<f64> {
        let (w, h) = (f64::from(size.width), f64::from(size.height));
        if i % 5 == 0 {
            let (fu, fv) = (rng.random_range(0.0..0.01), rng.random_range(0.0..0.01));
            let u = if (i / 5) % 2 == 0 {
                -0.5 + fu * w
            } else {
                w - 0.5 - fu * w
            };
            let v = if (i / 10) % 2 == 0 {
                -0.5 + fv * h
            } else {
                h - 0.5 - fv * h
            };
            Vector2::new(u, v)
        } else {
            Vector2::new(
                rng.random_range(-0.5..w - 0.5),
                rng.random_range(-0.5..h - 0.5),
            )
        }
    }

    /// Points seen across the whole image: unproject random pixels and scale by a random depth.
    fn points_across_image(cam: &Camera, rng: &mut StdRng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let ray = cam
                    .unproject(&random_pixel(rng, &cam.image_size, i))
                    .unwrap();
                ray * rng.random_range(0.5..20.0)
            })
            .collect()
    }

    /// Fisheye points from 80 to 112 degrees off-axis at random azimuth and distance.
    fn wide_angle_points(rng: &mut StdRng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                let theta = rng.random_range(80.0f64..112.0).to_radians();
                let phi = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                let d = rng.random_range(0.5..20.0);
                Vector3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ) * d
            })
            .collect()
    }

    fn test_points(cam: &Camera, rng: &mut StdRng) -> Vec<Vector3<f64>> {
        let mut pts = points_across_image(cam, rng, 200);
        pts.push(Vector3::new(0.0, 0.0, 1.0)); // on the optical axis
        pts.push(Vector3::new(1e-9, -2e-9, 3.0)); // just off it
        if cam.model.can_project_behind_camera() {
            pts.extend(wide_angle_points(rng, 100));
            pts.push(Vector3::new(1.0, 0.5, 0.0)); // exactly 90 degrees
        }
        pts
    }

    /// Central-difference tolerance. The error of (f(x+h) - f(x-h)) / 2h is
    /// h^2 |f'''| / 6 (truncation) plus about eps |f| / h (rounding of f). With h = 1e-6 times
    /// the scale of x, the truncation is ~1e-12 relative to the derivative for these smooth
    /// maps, so we allow 1e-7 of the largest derivative entry (generous over 1e-12 but far
    /// below any real Jacobian mistake, which is O(1) relative) plus 100x the rounding bound.
    fn fd_tol(scale: f64, px_mag: f64, h: f64) -> f64 {
        1e-7 * scale + 100.0 * EPS * px_mag.max(1.0) / h
    }

    /// Returns the largest error relative to the Jacobian's largest entry.
    fn check_point_jacobian(cam: &Camera, p: &Vector3<f64>) -> f64 {
        let j = cam.project_with_jacobians(p).unwrap();
        let h = 1e-6 * p.norm();
        let scale = j.d_px_d_point.amax();
        let mut worst: f64 = 0.0;
        for k in 0..3 {
            let mut dp = Vector3::zeros();
            dp[k] = h;
            let fd =
                (cam.project(&(p + dp)).unwrap() - cam.project(&(p - dp)).unwrap()) / (2.0 * h);
            let tol = fd_tol(scale, j.px.amax(), h);
            let err = (fd - j.d_px_d_point.column(k)).amax();
            assert!(
                err <= tol,
                "{}: d px/d p[{k}] at {p:?}: analytic {:?} fd {fd:?} (err {err:e} > tol {tol:e})",
                cam.model,
                j.d_px_d_point.column(k).clone_owned()
            );
            worst = worst.max(err / scale);
        }
        worst
    }

    /// Returns the largest error relative to each column's largest entry, over the columns
    /// that are well above the finite-difference rounding floor.
    fn check_param_jacobian(cam: &Camera, p: &Vector3<f64>) -> f64 {
        let j = cam.project_with_jacobians(p).unwrap();
        let names = cam.model.param_names();
        let mut worst: f64 = 0.0;
        for (k, name) in names.iter().enumerate() {
            let h = 1e-6 * cam.params[k].abs().max(1.0);
            let shifted = |s: f64| {
                let mut c = cam.clone();
                c.params[k] += s * h;
                c.project(p).unwrap()
            };
            let fd = (shifted(1.0) - shifted(-1.0)) / (2.0 * h);
            let col = j.d_px_d_params.column(k);
            let tol = fd_tol(col.amax(), j.px.amax(), h) + 1e-12;
            let err = (fd - col).amax();
            assert!(
                err <= tol,
                "{}: d px/d {} at {p:?}: analytic {:?} fd {fd:?} (err {err:e} > tol {tol:e})",
                cam.model,
                name,
                col.clone_owned()
            );
            // relative error only where the column is well above the rounding floor
            if col.amax() > 1e4 * (tol - 1e-7 * col.amax()) {
                worst = worst.max(err / col.amax());
            }
        }
        worst
    }

    #[test]
    fn jacobians_match_central_differences() {
        let mut rng = StdRng::seed_from_u64(7);
        for cam in representative_cameras() {
            let (mut worst_point, mut worst_param): (f64, f64) = (0.0, 0.0);
            for p in test_points(&cam, &mut rng) {
                worst_point = worst_point.max(check_point_jacobian(&cam, &p));
                worst_param = worst_param.max(check_param_jacobian(&cam, &p));
                let j = cam.project_with_jacobians(&p).unwrap();
                assert_eq!(j.px, cam.project(&p).unwrap());
                assert_eq!(j.d_px_d_params.shape(), (2, cam.model.num_params()));
            }
            println!(
                "{}: worst relative FD error d_px_d_point {worst_point:.1e}, d_px_d_params {worst_param:.1e}",
                cam.model
            );
        }
    }

    /// Pixels on the border of the image (edges and the four extreme corners).
    fn border_pixels(size: &ImageSize) -> Vec<Vector2<f64>> {
        let (w, h) = (f64::from(size.width) - 0.5, f64::from(size.height) - 0.5);
        let mut out = Vec::new();
        for i in 0..=40 {
            let t = f64::from(i) / 40.0;
            let u = -0.5 + t * (w + 0.5);
            let v = -0.5 + t * (h + 0.5);
            out.extend([
                Vector2::new(u, -0.5),
                Vector2::new(u, h),
                Vector2::new(-0.5, v),
                Vector2::new(w, v),
            ]);
        }
        out
    }

    /// Round trip project(unproject(px)) == px. Achieved (printed with --nocapture):
    /// ~1e-12 px everywhere, including the extreme corners; asserted < 1e-9 px in the interior
    /// and at the border.
    #[test]
    fn unproject_then_project_round_trips() {
        let mut rng = StdRng::seed_from_u64(11);
        for cam in representative_cameras() {
            let interior: Vec<Vector2<f64>> = (0..300)
                .map(|i| random_pixel(&mut rng, &cam.image_size, i + 1))
                .collect();
            for (label, pixels) in [
                ("interior", interior),
                ("border", border_pixels(&cam.image_size)),
            ] {
                let mut worst: f64 = 0.0;
                for px in &pixels {
                    let ray = cam.unproject(px).unwrap();
                    assert!((ray.norm() - 1.0).abs() < 1e-14);
                    let back = cam.project(&ray).unwrap();
                    worst = worst.max((back - px).norm());
                }
                println!("{}: worst {label} round trip {worst:.2e} px", cam.model);
                assert!(worst < 1e-9, "{} {label}: {worst:e} px", cam.model);
            }
        }
    }

    #[test]
    fn project_with_jacobians_into_equals_allocating() {
        let mut rng = StdRng::seed_from_u64(29);
        let mut buf = vec![7.0; 3]; // wrong size and stale values: must be overwritten
        for cam in representative_cameras() {
            for p in test_points(&cam, &mut rng) {
                match (
                    cam.project_with_jacobians(&p),
                    cam.project_with_jacobians_into(&p, &mut buf),
                ) {
                    (Ok(a), Ok((px, d_point))) => {
                        assert_eq!(a.px, px, "{:?}", cam.model);
                        assert_eq!(a.d_px_d_point, d_point, "{:?}", cam.model);
                        assert_eq!(a.d_px_d_params.as_slice(), &buf[..], "{:?}", cam.model);
                    }
                    (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
                    (a, b) => panic!("{:?}: {a:?} vs {b:?}", cam.model),
                }
            }
        }
    }

    #[test]
    fn project_then_unproject_is_parallel() {
        let mut rng = StdRng::seed_from_u64(13);
        for cam in representative_cameras() {
            for p in test_points(&cam, &mut rng) {
                let px = cam.project(&p).unwrap();
                let ray = cam.unproject(&px).unwrap();
                let sin_angle = ray.cross(&p.normalize()).norm();
                assert!(sin_angle < 1e-10, "{}: {p:?} -> {ray:?}", cam.model);
                assert!(ray.dot(&p) > 0.0);
            }
        }
    }

    #[test]
    fn unproject_normalized_matches_ray() {
        let mut rng = StdRng::seed_from_u64(17);
        for cam in representative_cameras() {
            for i in 0..50 {
                let px = random_pixel(&mut rng, &cam.image_size, i);
                let ray = cam.unproject(&px).unwrap();
                match cam.unproject_normalized(&px) {
                    Ok(xy) => {
                        assert!(ray.z > 0.0);
                        assert!((xy - Vector2::new(ray.x / ray.z, ray.y / ray.z)).amax() < 1e-9);
                    }
                    Err(CameraError::OutsideValidRegion { .. }) => assert!(ray.z <= 0.0),
                    Err(e) => panic!("{}: {e}", cam.model),
                }
            }
        }
    }

    fn opencv5() -> Camera {
        representative_cameras()
            .into_iter()
            .find(|c| c.model.name() == "opencv5")
            .unwrap()
    }

    #[test]
    fn invalid_parameters_are_rejected() {
        let good = opencv5();
        for (i, value) in [
            (0, 0.0),
            (1, -5.0),
            (0, f64::NAN),
            (6, f64::NAN),
            (4, f64::INFINITY),
        ] {
            let mut p = good.params.clone();
            p[i] = value;
            let err = Camera::new(good.model, p, BIG).unwrap_err();
            assert!(matches!(err, CameraError::InvalidParameter { .. }), "{err}");
        }
        let err = Camera::new(good.model, vec![1.0; 4], BIG).unwrap_err();
        assert_eq!(
            err,
            CameraError::WrongParameterCount {
                model: "opencv5".into(),
                expected: 9,
                got: 4
            }
        );
        let zero = ImageSize {
            width: 0,
            height: 10,
        };
        assert!(matches!(
            Camera::new(good.model, good.params.clone(), zero),
            Err(CameraError::InvalidImageSize { .. })
        ));
        let sq = Camera::new(LensModel::PinholeSquare, vec![-1.0, 0.0, 0.0], BIG).unwrap_err();
        assert!(matches!(sq, CameraError::InvalidParameter { ref name, .. } if name == "c"));
    }

    #[test]
    fn edited_cameras_fail_instead_of_returning_numbers() {
        let mut cam = opencv5();
        cam.params[5] = f64::NAN;
        let p = Vector3::new(0.1, 0.2, 1.0);
        assert!(matches!(
            cam.project(&p),
            Err(CameraError::InvalidParameter { .. })
        ));
        assert!(matches!(
            cam.unproject(&Vector2::new(10.0, 10.0)),
            Err(CameraError::InvalidParameter { .. })
        ));
        cam.params.pop();
        assert!(matches!(
            cam.project(&p),
            Err(CameraError::WrongParameterCount { .. })
        ));
    }

    #[test]
    fn bad_points_and_pixels_are_typed_errors() {
        for cam in representative_cameras() {
            let nan = Vector3::new(f64::NAN, 0.0, 1.0);
            assert!(matches!(
                cam.project(&nan),
                Err(CameraError::NonFiniteInput { .. })
            ));
            assert!(matches!(
                cam.project_with_jacobians(&Vector3::new(0.0, f64::INFINITY, 1.0)),
                Err(CameraError::NonFiniteInput { .. })
            ));
            assert!(matches!(
                cam.unproject(&Vector2::new(f64::NAN, 1.0)),
                Err(CameraError::NonFiniteInput { .. })
            ));
            let behind = Vector3::new(0.1, 0.1, -1.0);
            let on_plane = Vector3::new(0.1, 0.1, 0.0);
            if cam.model.can_project_behind_camera() {
                // Kannala-Brandt sees to theta < pi (here 172 degrees); the representative
                // Double Sphere, EUCM and Mei cameras to 124 degrees or more (here 100).
                if matches!(cam.model, LensModel::KannalaBrandt { .. }) {
                    assert!(cam.project(&behind).is_ok(), "{}", cam.model);
                }
                assert!(
                    cam.project(&Vector3::new(0.8, 0.6, -0.176)).is_ok(),
                    "{}",
                    cam.model
                );
                let back_axis = Vector3::new(0.0, 0.0, -1.0);
                assert!(matches!(
                    cam.project(&back_axis),
                    Err(CameraError::OutsideValidRegion { .. })
                ));
                assert!(matches!(
                    cam.project(&Vector3::zeros()),
                    Err(CameraError::OutsideValidRegion { .. })
                ));
            } else {
                assert_eq!(
                    cam.project(&behind),
                    Err(CameraError::PointBehindCamera { z: -1.0 })
                );
                assert_eq!(
                    cam.project(&on_plane),
                    Err(CameraError::PointBehindCamera { z: 0.0 })
                );
            }
        }
    }

    #[test]
    fn folding_distortion_is_outside_the_valid_region() {
        // r (1 + k1 r^2) with k1 = -0.5 peaks at r^2 = 2/3 (r_d = 0.544): beyond that the
        // distortion folds back, and pixels beyond r_d = 0.544 have no preimage.
        let cam = Camera::new(
            crate::test_models::opencv(4),
            vec![1000.0, 1000.0, 500.0, 500.0, -0.5, 0.0, 0.0, 0.0],
            ImageSize {
                width: 1000,
                height: 1000,
            },
        )
        .unwrap();
        let err = cam.project(&Vector3::new(0.9, 0.0, 1.0)).unwrap_err();
        assert!(
            matches!(err, CameraError::OutsideValidRegion { .. }),
            "{err}"
        );
        assert!(cam.project(&Vector3::new(0.7, 0.0, 1.0)).is_ok());
        let err = cam
            .unproject(&Vector2::new(500.0 + 700.0, 500.0))
            .unwrap_err();
        assert!(
            matches!(
                err,
                CameraError::UnprojectionDidNotConverge { .. }
                    | CameraError::OutsideValidRegion { .. }
            ),
            "{err}"
        );
    }

    #[test]
    fn fisheye_outside_valid_region() {
        // k1 = -0.2: d theta_d / d theta = 1 - 0.6 theta^2 vanishes at theta = 1.29 rad.
        let cam = Camera::new(
            LensModel::KB4,
            vec![300.0, 300.0, 640.0, 480.0, -0.2, 0.0, 0.0, 0.0],
            crate::test_models::FISHEYE,
        )
        .unwrap();
        let far = Vector3::new(1.5f64.sin(), 0.0, 1.5f64.cos());
        assert!(matches!(
            cam.project(&far),
            Err(CameraError::OutsideValidRegion { .. })
        ));
        // theta_d max = 1.29 (1 - 0.2 * 1.29^2) = 0.86 rad, i.e. 258 px from the centre
        let err = cam
            .unproject(&Vector2::new(640.0 + 300.0, 480.0))
            .unwrap_err();
        assert!(
            matches!(
                err,
                CameraError::UnprojectionDidNotConverge { .. }
                    | CameraError::OutsideValidRegion { .. }
            ),
            "{err}"
        );
        assert!(cam.unproject(&Vector2::new(640.0 + 200.0, 480.0)).is_ok());
    }

    #[test]
    fn params_by_name_and_image_center() {
        let cam = opencv5();
        assert_eq!(cam.param("k3"), Some(-0.011));
        assert_eq!(cam.param("fx"), Some(3021.5));
        assert_eq!(cam.param("tau_x"), None);
        assert_eq!(BIG.center(), Vector2::new(1999.5, 1499.5));
    }

    #[test]
    fn serde_derives_compile() {
        fn assert_serde<T: Serialize + for<'de> Deserialize<'de>>() {}
        assert_serde::<Camera>();
        assert_serde::<LensModel>();
    }
}
