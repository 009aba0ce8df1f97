//! Cameras in the *correction* convention of PhotoModeler and DBAT, and their conversion to
//! and from collinear's Brown model (which distorts ideal points instead).
//!
//! PhotoModeler and DBAT ("backward Brown", DBAT's lens model 3) correct the *measured* image
//! point. With a measured pixel (u, v) (collinear's origin, the centre of the top-left pixel)
//! the image coordinates in mm (PhotoModeler's pixel coordinates times the pixel size), x
//! right, y down, are
//!
//! ```text
//! x = (u + o) s,   y = (v + o) s                    s: pixel height (DBAT's sz), mm
//! x̄ = (1 + a) (x - x0),  ȳ = y - y0,                 a: DBAT's off-unit aspect "as" (0 in PM)
//! r² = x̄² + ȳ²,  D = K1 r² + K2 r⁴ + K3 r⁶ + ...
//! x_ideal = x̄ (1 + D) + P1 (r² + 2 x̄²) + 2 P2 x̄ ȳ
//! y_ideal = ȳ (1 + D) + 2 P1 x̄ ȳ + P2 (r² + 2 ȳ²)
//! ```
//!
//! and the ray of the camera frame (x right, y down, z forward) is (x_ideal / c, y_ideal / c, 1).
//! `o` converts collinear's pixel origin to PhotoModeler's ([`collinear_io::PM_PIXEL_OFFSET`]).
//! DBAT prints the same values except P2, whose sign it flips (its image y axis points up).
//! DBAT's bundle minimises the corrected-minus-projected residual in mm, so its sigma0 weights
//! each observation by the local scale of the correction; [`CorrectionCamera::residual_scale`]
//! gives that factor so an image-space adjustment can use the same weights.
//!
//! The two conventions describe the same family of lenses only approximately (a polynomial
//! correction is not a polynomial distortion); [`to_brown`] and [`from_brown`] fit one to the
//! other over the image by least squares and report how well they agree.

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use collinear_io::{PmCamera, PM_PIXEL_OFFSET};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2, Vector3};

use crate::error::{camera as camera_err, geom, NetworkError, Result};

/// A camera in the correction convention (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct CorrectionCamera {
    /// Principal distance, mm.
    pub c_mm: f64,
    /// Principal point in mm (PhotoModeler pixel coordinates times `s`), x right, y down;
    /// x0 in units before the aspect scaling, as DBAT prints it.
    pub x0_mm: f64,
    pub y0_mm: f64,
    /// Radial correction K1 (mm^-2), K2 (mm^-4), ...
    pub k: Vec<f64>,
    /// Decentering P1, P2, mm^-1.
    pub p: [f64; 2],
    /// DBAT's off-unit aspect `as`: the pixel width is `s (1 + a)` (0 for square pixels).
    pub aspect: f64,
    /// Pixel height `s` (DBAT's `sz`), mm.
    pub pixel_mm: f64,
    pub image_size: ImageSize,
}

/// How well one convention reproduces the other over the image.
#[derive(Clone, Debug, PartialEq)]
pub struct ConversionReport {
    /// RMS and largest image-point difference over the sample grid, pixels.
    pub rms_px: f64,
    pub max_px: f64,
    pub num_samples: usize,
}

/// Names of [`CorrectionCamera::params`] in order, for `n` radial terms.
pub fn correction_param_names(n: usize) -> Vec<String> {
    let mut v: Vec<String> = ["c", "x0", "y0"].iter().map(|s| s.to_string()).collect();
    v.extend((1..=n).map(|i| format!("K{i}")));
    v.extend(["P1", "P2", "as"].iter().map(|s| s.to_string()));
    v
}

impl CorrectionCamera {
    /// The camera of a PhotoModeler export (square pixels: the format width over the image
    /// width; the format height is checked against it).
    pub fn from_pm(cam: &PmCamera) -> Result<CorrectionCamera> {
        let [sw, sh] = cam.pixel_size_mm();
        if !(sw > 0.0 && ((sw - sh) / sw).abs() < 1e-3) {
            return Err(NetworkError::InvalidInput(format!(
                "PhotoModeler camera: pixel width {sw} mm and height {sh} mm differ; only \
                 square pixels are supported"
            )));
        }
        Ok(CorrectionCamera {
            c_mm: cam.c_mm,
            x0_mm: cam.x0_mm,
            y0_mm: cam.y0_mm,
            k: cam.k.to_vec(),
            p: cam.p,
            aspect: 0.0,
            pixel_mm: sh,
            image_size: cam.image_size,
        })
    }

    /// Parameters `[c, x0, y0, K1.., P1, P2, as]` ([`correction_param_names`]).
    pub fn params(&self) -> Vec<f64> {
        let mut v = vec![self.c_mm, self.x0_mm, self.y0_mm];
        v.extend(&self.k);
        v.extend([self.p[0], self.p[1], self.aspect]);
        v
    }

    /// The same camera with parameters `params` (layout of [`CorrectionCamera::params`]).
    pub fn with_params(&self, params: &[f64]) -> CorrectionCamera {
        let n = self.k.len();
        CorrectionCamera {
            c_mm: params[0],
            x0_mm: params[1],
            y0_mm: params[2],
            k: params[3..3 + n].to_vec(),
            p: [params[3 + n], params[4 + n]],
            aspect: params[5 + n],
            ..self.clone()
        }
    }

    fn reduced(&self, px: &Vector2<f64>) -> Vector2<f64> {
        let s = self.pixel_mm;
        Vector2::new(
            ((px.x + PM_PIXEL_OFFSET) * s - self.x0_mm) * (1.0 + self.aspect),
            (px.y + PM_PIXEL_OFFSET) * s - self.y0_mm,
        )
    }

    /// The corrected (ideal) image point in mm relative to the principal point, and its
    /// Jacobian with respect to the reduced coordinates (x̄, ȳ).
    fn correct(&self, xb: f64, yb: f64) -> (Vector2<f64>, Matrix2<f64>) {
        let r2 = xb * xb + yb * yb;
        let (mut d, mut d_r2, mut pow) = (0.0, 0.0, 1.0);
        for (i, k) in self.k.iter().enumerate() {
            d_r2 += (i + 1) as f64 * k * pow;
            pow *= r2;
            d += k * pow;
        }
        let [p1, p2] = self.p;
        let ideal = Vector2::new(
            xb * (1.0 + d) + p1 * (r2 + 2.0 * xb * xb) + 2.0 * p2 * xb * yb,
            yb * (1.0 + d) + 2.0 * p1 * xb * yb + p2 * (r2 + 2.0 * yb * yb),
        );
        let cross = 2.0 * xb * yb * d_r2 + 2.0 * p1 * yb + 2.0 * p2 * xb;
        let jac = Matrix2::new(
            1.0 + d + 2.0 * xb * xb * d_r2 + 6.0 * p1 * xb + 2.0 * p2 * yb,
            cross,
            cross,
            1.0 + d + 2.0 * yb * yb * d_r2 + 2.0 * p1 * xb + 6.0 * p2 * yb,
        );
        (ideal, jac)
    }

    /// Normalised coordinates (x/z, y/z) of the ray of collinear pixel `px`.
    pub fn ray(&self, px: &Vector2<f64>) -> Vector2<f64> {
        let r = self.reduced(px);
        self.correct(r.x, r.y).0 / self.c_mm
    }

    /// The scale of the correction at measured pixel `px`: the RMS singular value of
    /// d(corrected mm)/d(measured mm) (the aspect included). An image residual of e pixels is
    /// a corrected residual of about `residual_scale * e * s` mm; dividing a pixel sigma by it
    /// gives the weight DBAT's corrected-space residual carries.
    pub fn residual_scale(&self, px: &Vector2<f64>) -> f64 {
        let r = self.reduced(px);
        let (_, j) = self.correct(r.x, r.y);
        let j = j * Matrix2::new(1.0 + self.aspect, 0.0, 0.0, 1.0);
        (0.5 * j.norm_squared()).sqrt()
    }

    /// The residual (mm) `corrected(px) - c ray` of one measured pixel and the normalised
    /// ray of its point, and its Jacobian (2 x params) with respect to
    /// [`CorrectionCamera::params`].
    pub fn sample_residual(
        &self,
        px: &Vector2<f64>,
        ray: &Vector2<f64>,
    ) -> (Vector2<f64>, DMatrix<f64>) {
        let n = self.k.len();
        let mut jac = DMatrix::zeros(2, 6 + n);
        let red = self.reduced(px);
        let (xb, yb) = (red.x, red.y);
        let (ideal, j) = self.correct(xb, yb);
        let res = ideal - self.c_mm * ray;
        let r2 = xb * xb + yb * yb;
        for row in 0..2 {
            jac[(row, 0)] = -ray[row];
            // x̄ = (1 + a) (x - x0), ȳ = y - y0
            jac[(row, 1)] = -j[(row, 0)] * (1.0 + self.aspect);
            jac[(row, 2)] = -j[(row, 1)];
            jac[(row, 5 + n)] = j[(row, 0)] * xb / (1.0 + self.aspect);
        }
        let mut pow = 1.0;
        for k in 0..n {
            pow *= r2;
            jac[(0, 3 + k)] = xb * pow;
            jac[(1, 3 + k)] = yb * pow;
        }
        jac[(0, 3 + n)] = r2 + 2.0 * xb * xb;
        jac[(1, 3 + n)] = 2.0 * xb * yb;
        jac[(0, 4 + n)] = 2.0 * xb * yb;
        jac[(1, 4 + n)] = r2 + 2.0 * yb * yb;
        (res, jac)
    }

    /// Residuals and Jacobian of [`CorrectionCamera::sample_residual`] stacked over samples.
    fn residuals(&self, samples: &[(Vector2<f64>, Vector2<f64>)]) -> (DVector<f64>, DMatrix<f64>) {
        let np = 6 + self.k.len();
        let mut r = DVector::zeros(2 * samples.len());
        let mut jac = DMatrix::zeros(2 * samples.len(), np);
        for (i, (px, ray)) in samples.iter().enumerate() {
            let (res, j) = self.sample_residual(px, ray);
            r[2 * i] = res.x;
            r[2 * i + 1] = res.y;
            jac.view_mut((2 * i, 0), (2, np)).copy_from(&j);
        }
        (r, jac)
    }
}

/// A grid of `cols` x `rows` pixels spanning the image (outermost pixel centres included).
fn pixel_grid(size: ImageSize, cols: usize, rows: usize) -> Vec<Vector2<f64>> {
    let (w, h) = (f64::from(size.width) - 1.0, f64::from(size.height) - 1.0);
    let mut v = Vec::with_capacity(cols * rows);
    for j in 0..rows {
        for i in 0..cols {
            v.push(Vector2::new(
                w * i as f64 / (cols - 1) as f64,
                h * j as f64 / (rows - 1) as f64,
            ));
        }
    }
    v
}

const GRID: (usize, usize) = (40, 30);

struct BrownFit<'a> {
    template: Camera,
    free: Vec<usize>,
    samples: &'a [(Vector2<f64>, Vector2<f64>)],
}

impl BrownFit<'_> {
    fn camera(&self, x: &DVector<f64>) -> Camera {
        let mut cam = self.template.clone();
        for (k, &i) in self.free.iter().enumerate() {
            cam.params[i] = x[k];
        }
        cam
    }
}

impl LeastSquaresProblem for BrownFit<'_> {
    fn num_params(&self) -> usize {
        self.free.len()
    }
    fn num_residuals(&self) -> usize {
        2 * self.samples.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let cam = self.camera(x);
        let mut jac = jacobian;
        for (i, (px, ray)) in self.samples.iter().enumerate() {
            let p = cam
                .project_with_jacobians(&Vector3::new(ray.x, ray.y, 1.0))
                .map_err(|e| collinear_geom::GeomError::InvalidInput {
                    what: e.to_string(),
                })?;
            residuals[2 * i] = p.px.x - px.x;
            residuals[2 * i + 1] = p.px.y - px.y;
            if let Some(j) = jac.as_deref_mut() {
                for (k, &c) in self.free.iter().enumerate() {
                    j[(2 * i, k)] = p.d_px_d_params[(0, c)];
                    j[(2 * i + 1, k)] = p.d_px_d_params[(1, c)];
                }
            }
        }
        Ok(())
    }
}

/// The collinear Brown camera (`model`, which must be Brown) closest to `cc` over the image:
/// least squares in pixels over a grid of measured pixels and their corrected rays. B1 and B2
/// (when the model has them) are fitted too, so DBAT's aspect is carried by B1.
pub fn to_brown(cc: &CorrectionCamera, model: LensModel) -> Result<(Camera, ConversionReport)> {
    if !matches!(model, LensModel::Brown { .. }) {
        return Err(NetworkError::InvalidInput(format!(
            "to_brown needs a Brown model, got {}",
            model.name()
        )));
    }
    let samples: Vec<(Vector2<f64>, Vector2<f64>)> = pixel_grid(cc.image_size, GRID.0, GRID.1)
        .into_iter()
        .map(|px| (px, cc.ray(&px)))
        .collect();
    let mut params = vec![0.0; model.num_params()];
    params[0] = cc.c_mm / cc.pixel_mm;
    params[1] = cc.x0_mm / cc.pixel_mm - PM_PIXEL_OFFSET;
    params[2] = cc.y0_mm / cc.pixel_mm - PM_PIXEL_OFFSET;
    let template = Camera::new(model, params, cc.image_size).map_err(camera_err("to_brown"))?;
    let problem = BrownFit {
        free: (0..template.params.len()).collect(),
        template,
        samples: &samples,
    };
    let x0 = DVector::from_vec(problem.template.params.clone());
    let options = LmOptions {
        max_iterations: 200,
        ..LmOptions::default()
    };
    let fit = levenberg_marquardt(&problem, x0, &options).map_err(geom("to_brown fit"))?;
    let cam = problem.camera(&fit.x);
    let report = report_from(&cam, cc, &samples)?;
    Ok((cam, report))
}

fn report_from(
    cam: &Camera,
    cc: &CorrectionCamera,
    samples: &[(Vector2<f64>, Vector2<f64>)],
) -> Result<ConversionReport> {
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    for (px, _) in samples {
        let ray = cc.ray(px);
        let back = cam
            .project(&Vector3::new(ray.x, ray.y, 1.0))
            .map_err(camera_err("conversion check"))?;
        let d = (back - px).norm();
        sum += d * d;
        max = max.max(d);
    }
    Ok(ConversionReport {
        rms_px: (sum / samples.len() as f64).sqrt(),
        max_px: max,
        num_samples: samples.len(),
    })
}

struct CorrectionFit<'a> {
    template: &'a CorrectionCamera,
    free: &'a [bool],
    samples: &'a [(Vector2<f64>, Vector2<f64>)],
}

impl CorrectionFit<'_> {
    fn full(&self, x: &DVector<f64>) -> Vec<f64> {
        let mut p = self.template.params();
        let mut k = 0;
        for (i, free) in self.free.iter().enumerate() {
            if *free {
                p[i] = x[k];
                k += 1;
            }
        }
        p
    }
}

impl LeastSquaresProblem for CorrectionFit<'_> {
    fn num_params(&self) -> usize {
        self.free.iter().filter(|f| **f).count()
    }
    fn num_residuals(&self) -> usize {
        2 * self.samples.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let cam = self.template.with_params(&self.full(x));
        let (r, j) = cam.residuals(self.samples);
        residuals.copy_from(&r);
        if let Some(out) = jacobian {
            let mut k = 0;
            for (i, free) in self.free.iter().enumerate() {
                if *free {
                    out.set_column(k, &j.column(i));
                    k += 1;
                }
            }
        }
        Ok(())
    }
}

/// The correction camera with `radial` terms closest to the collinear camera `cam` over the
/// image, in DBAT's corrected-mm residual; `pixel_mm` is the pixel height (DBAT's `sz`). With `fit_aspect`
/// DBAT's `as` is estimated, otherwise held at 0. The report compares image points.
pub fn from_brown(
    cam: &Camera,
    pixel_mm: f64,
    radial: usize,
    fit_aspect: bool,
) -> Result<(CorrectionCamera, ConversionReport)> {
    if !(pixel_mm > 0.0 && pixel_mm.is_finite()) {
        return Err(NetworkError::InvalidInput(format!(
            "pixel size {pixel_mm} mm must be finite and > 0"
        )));
    }
    let mut samples = Vec::new();
    for px in pixel_grid(cam.image_size, GRID.0, GRID.1) {
        let ray = cam
            .unproject_normalized(&px)
            .map_err(camera_err("from_brown: unprojecting the sample grid"))?;
        samples.push((px, ray));
    }
    let f = cam.params[0];
    let start = CorrectionCamera {
        c_mm: f * pixel_mm,
        x0_mm: (cam.params[1] + PM_PIXEL_OFFSET) * pixel_mm,
        y0_mm: (cam.params[2] + PM_PIXEL_OFFSET) * pixel_mm,
        k: vec![0.0; radial],
        p: [0.0; 2],
        aspect: 0.0,
        pixel_mm,
        image_size: cam.image_size,
    };
    let mut free = vec![true; 6 + radial];
    free[5 + radial] = fit_aspect;
    let problem = CorrectionFit {
        template: &start,
        free: &free,
        samples: &samples,
    };
    let x0 = DVector::from_iterator(
        problem.num_params(),
        start
            .params()
            .into_iter()
            .zip(&free)
            .filter(|(_, f)| **f)
            .map(|(v, _)| v),
    );
    let options = LmOptions {
        max_iterations: 200,
        ..LmOptions::default()
    };
    let fit = levenberg_marquardt(&problem, x0, &options).map_err(geom("from_brown fit"))?;
    let result = start.with_params(&problem.full(&fit.x));
    let report = report_from(cam, &result, &samples)?;
    Ok((result, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_geom::lm::finite_difference_jacobian;

    fn pm_like() -> CorrectionCamera {
        CorrectionCamera {
            c_mm: 7.4693,
            x0_mm: 3.6178,
            y0_mm: 2.6087,
            k: vec![4.981e-3, -9.814e-5, 1e-6],
            p: [-6.587e-5, -2.806e-5],
            aspect: 3.9e-4,
            pixel_mm: 7.2532 / 2272.0,
            image_size: ImageSize {
                width: 2272,
                height: 1704,
            },
        }
    }

    #[test]
    fn correction_jacobian_matches_finite_differences() {
        let cc = pm_like();
        let samples: Vec<_> = pixel_grid(cc.image_size, 5, 4)
            .into_iter()
            .map(|px| (px, Vector2::new(0.1, -0.2)))
            .collect();
        let free = vec![true; 9];
        let problem = CorrectionFit {
            template: &cc,
            free: &free,
            samples: &samples,
        };
        let x = DVector::from_vec(cc.params());
        let (_, analytic) = cc.residuals(&samples);
        let numeric = finite_difference_jacobian(&problem, &x, 1e-7).unwrap();
        for i in 0..analytic.nrows() {
            for j in 0..analytic.ncols() {
                let (a, n) = (analytic[(i, j)], numeric[(i, j)]);
                assert!(
                    (a - n).abs() <= 1e-6 * (1.0 + a.abs()),
                    "({i},{j}) {a} vs {n}"
                );
            }
        }
    }

    /// The correction maps measured pixels to rays; the scale is the Jacobian's RMS singular
    /// value (checked by finite differences of the correction along two directions).
    #[test]
    fn residual_scale_is_the_local_scale_of_the_correction() {
        let cc = pm_like();
        let px = Vector2::new(2100.0, 1600.0);
        let h = 1e-3;
        let d = |dp: Vector2<f64>| {
            (cc.ray(&(px + dp)) - cc.ray(&(px - dp))) * cc.c_mm / (2.0 * h * cc.pixel_mm)
        };
        let j =
            nalgebra::Matrix2::from_columns(&[d(Vector2::new(h, 0.0)), d(Vector2::new(0.0, h))]);
        let expected = (0.5 * j.norm_squared()).sqrt();
        assert!(
            (cc.residual_scale(&px) - expected).abs() < 1e-6,
            "{expected}"
        );
        assert!(
            expected > 1.05,
            "the corner of this lens is strongly corrected: {expected}"
        );
    }

    /// Round trip: correction camera -> Brown (5 radial terms) -> correction camera gives back
    /// the parameters, and both fits mimic their source to a small fraction of a pixel.
    #[test]
    fn conversions_round_trip() {
        let mut cc = pm_like();
        cc.aspect = 0.0;
        let model = LensModel::Brown {
            radial: 5,
            decentering: true,
            affinity: false,
        };
        let (brown, report) = to_brown(&cc, model).unwrap();
        assert!(report.rms_px < 0.02 && report.max_px < 0.1, "{report:?}");
        let (back, report2) = from_brown(&brown, cc.pixel_mm, 3, false).unwrap();
        assert!(report2.rms_px < 0.02, "{report2:?}");
        assert!(
            (back.c_mm - cc.c_mm).abs() < 1e-4,
            "{} vs {}",
            back.c_mm,
            cc.c_mm
        );
        assert!((back.x0_mm - cc.x0_mm).abs() < 1e-4);
        assert!((back.y0_mm - cc.y0_mm).abs() < 1e-4);
        assert!(
            (back.k[0] - cc.k[0]).abs() < 1e-3 * cc.k[0].abs() + 2e-6,
            "{:?}",
            back.k
        );
        assert!((back.p[0] - cc.p[0]).abs() < 2e-6 && (back.p[1] - cc.p[1]).abs() < 2e-6);
        assert!(to_brown(&cc, LensModel::PinholeSquare).is_err());
        assert!(from_brown(&brown, 0.0, 3, false).is_err());
    }
}
