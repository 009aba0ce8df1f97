//! How far apart two calibrations of the same camera project: sample pixels over the image,
//! unproject them with one camera, project with the other, and measure the pixel difference.
//!
//! Intrinsics trade off against the pose: a principal point shifted by 2 px is largely absorbed
//! by a rotation of the camera frame, and so is invisible in any reconstruction. Like mrcal's
//! projection diff, the comparison can first fit the rotation `b_from_a` that best aligns the two
//! camera frames (least squares over the grid), and report what remains.

use collinear_camera::Camera;
use collinear_geom::rotation::{angle_axis_to_matrix, rotate_point_with_jacobians};
use collinear_geom::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};

use crate::{CalibError, Result};

/// The projection difference of two cameras over the image.
#[derive(Clone, Debug)]
pub struct ProjectionDifference {
    /// RMS of |project_b(R ray_a(px)) - px| over the grid, pixels.
    pub rms_px: f64,
    pub max_px: f64,
    /// The rotation `b_from_a` used (identity when not fitted).
    pub b_from_a: Matrix3<f64>,
    /// Grid size (columns, rows) and the pixels it sampled.
    pub grid: (usize, usize),
    pub pixels: Vec<Vector2<f64>>,
    /// Difference at each sampled pixel, in the order of `pixels`.
    pub differences_px: Vec<f64>,
}

/// Compares `a` and `b` on a `cols` x `rows` grid of pixel centres spread over a's image.
/// With `fit_rotation`, the rotation between the two camera frames is fitted first.
pub fn projection_difference(
    a: &Camera,
    b: &Camera,
    cols: usize,
    rows: usize,
    fit_rotation: bool,
) -> Result<ProjectionDifference> {
    difference_core(
        a,
        b,
        grid_pixels(a, cols, rows)?,
        (cols, rows),
        fit_rotation,
        None,
        false,
    )
}

/// [`projection_difference`] over the pixels both cameras can map: a pixel whose ray `b` cannot
/// project (its distortion folds over there, typically in a sensor corner that one calibration
/// extrapolates to) is left out of the grid instead of failing the comparison. At least half of
/// the grid must remain. The pixels compared are in [`ProjectionDifference::pixels`].
pub fn projection_difference_where_valid(
    a: &Camera,
    b: &Camera,
    cols: usize,
    rows: usize,
    fit_rotation: bool,
) -> Result<ProjectionDifference> {
    difference_core(
        a,
        b,
        grid_pixels(a, cols, rows)?,
        (cols, rows),
        fit_rotation,
        None,
        true,
    )
}

/// [`projection_difference`] of points at range `distance` (a's units) along a's rays, each
/// moved by `offset` (b's frame) before the fitted rotation is applied:
/// |project_b(R d ray/|ray| + offset) - px|, R fitted. It is the Monte Carlo counterpart of
/// [`crate::uncertainty`]'s finite-distance definition, `offset` the displacement of the
/// camera centre that the poses give.
pub(crate) fn projection_difference_at_distance(
    a: &Camera,
    b: &Camera,
    cols: usize,
    rows: usize,
    distance: f64,
    offset: Vector3<f64>,
) -> Result<ProjectionDifference> {
    difference_core(
        a,
        b,
        grid_pixels(a, cols, rows)?,
        (cols, rows),
        true,
        Some((distance, offset)),
        false,
    )
}

/// [`projection_difference_where_valid`] at the given pixels of `a` instead of a grid (for
/// example the observed pixels of a calibration: the region its data constrain); the result's
/// `grid` is (number of pixels, 1).
pub fn projection_difference_at_pixels(
    a: &Camera,
    b: &Camera,
    pixels: &[Vector2<f64>],
    fit_rotation: bool,
) -> Result<ProjectionDifference> {
    difference_core(
        a,
        b,
        pixels.to_vec(),
        (pixels.len(), 1),
        fit_rotation,
        None,
        true,
    )
}

/// The cell centres of a `cols` x `rows` grid over the image.
pub(crate) fn grid_pixels(camera: &Camera, cols: usize, rows: usize) -> Result<Vec<Vector2<f64>>> {
    if cols < 2 || rows < 2 {
        return Err(CalibError::InvalidInput(
            "the comparison grid needs at least 2 x 2 pixels".into(),
        ));
    }
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    Ok((0..rows)
        .flat_map(|r| {
            (0..cols).map(move |c| {
                Vector2::new(
                    (c as f64 + 0.5) / cols as f64 * w - 0.5,
                    (r as f64 + 0.5) / rows as f64 * h - 0.5,
                )
            })
        })
        .collect())
}

fn difference_core(
    a: &Camera,
    b: &Camera,
    candidates: Vec<Vector2<f64>>,
    (cols, rows): (usize, usize),
    fit_rotation: bool,
    at: Option<(f64, Vector3<f64>)>,
    skip_invalid: bool,
) -> Result<ProjectionDifference> {
    let mut pixels = Vec::with_capacity(candidates.len());
    let mut rays = Vec::with_capacity(candidates.len());
    for px in candidates {
        // Pixels outside a's valid region have no ray to compare.
        if let Ok(ray) = a.unproject(&px) {
            pixels.push(px);
            rays.push(match at {
                Some((distance, _)) => ray * (distance / ray.norm()),
                None => ray,
            });
        }
    }
    if pixels.len() < 3 {
        return Err(CalibError::InvalidInput(
            "fewer than 3 pixels of the grid can be unprojected with the first camera".into(),
        ));
    }
    // A ray b cannot project (its model folds over, or the point is behind it) would otherwise
    // surface as an opaque non-finite residual inside the rotation fit: name the cause first.
    let offset = at.map(|(_, offset)| offset);
    let moved = |p: Vector3<f64>| offset.map_or(p, |t| p + t);
    if skip_invalid {
        let keep: Vec<bool> = rays.iter().map(|r| b.project(&moved(*r)).is_ok()).collect();
        let mut flags = keep.iter();
        pixels.retain(|_| *flags.next().unwrap_or(&false));
        let mut flags = keep.iter();
        rays.retain(|_| *flags.next().unwrap_or(&false));
        if 2 * pixels.len() < cols * rows {
            return Err(CalibError::InvalidInput(format!(
                "only {} of the {} grid pixels can be mapped by both cameras",
                pixels.len(),
                cols * rows
            )));
        }
    }
    for ray in &rays {
        b.project(&moved(*ray))?;
    }
    let b_from_a = if fit_rotation {
        let problem = RotationFit {
            camera: b,
            pixels: &pixels,
            rays: &rays,
            offset,
        };
        let summary = levenberg_marquardt(&problem, DVector::zeros(3), &LmOptions::default())?;
        angle_axis_to_matrix(&Vector3::new(summary.x[0], summary.x[1], summary.x[2]))
    } else {
        Matrix3::identity()
    };
    let mut differences_px = Vec::with_capacity(pixels.len());
    let mut compared = Vec::with_capacity(pixels.len());
    for (px, ray) in pixels.iter().zip(&rays) {
        match b.project(&moved(b_from_a * ray)) {
            Ok(q) => {
                differences_px.push((q - px).norm());
                compared.push(*px);
            }
            // The fitted rotation moved this ray just past b's valid region.
            Err(_) if skip_invalid => {}
            Err(e) => return Err(e.into()),
        }
    }
    let pixels = compared;
    if skip_invalid && 2 * pixels.len() < cols * rows {
        return Err(CalibError::InvalidInput(format!(
            "only {} of the {} grid pixels can be mapped by both cameras",
            pixels.len(),
            cols * rows
        )));
    }
    let rms_px =
        (differences_px.iter().map(|d| d * d).sum::<f64>() / differences_px.len() as f64).sqrt();
    let max_px = differences_px.iter().copied().fold(0.0, f64::max);
    Ok(ProjectionDifference {
        rms_px,
        max_px,
        b_from_a,
        grid: (cols, rows),
        pixels,
        differences_px,
    })
}

struct RotationFit<'a> {
    camera: &'a Camera,
    pixels: &'a [Vector2<f64>],
    rays: &'a [Vector3<f64>],
    /// Added after the rotation (`None`: directions, nothing added).
    offset: Option<Vector3<f64>>,
}

impl LeastSquaresProblem for RotationFit<'_> {
    fn num_params(&self) -> usize {
        3
    }

    fn num_residuals(&self) -> usize {
        2 * self.pixels.len()
    }

    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> collinear_geom::Result<()> {
        let r = Vector3::new(x[0], x[1], x[2]);
        for (k, (px, ray)) in self.pixels.iter().zip(self.rays).enumerate() {
            let (rotated, d_rotated_d_r, _) = rotate_point_with_jacobians(&r, ray);
            let moved = self.offset.map_or(rotated, |t| rotated + t);
            match self.camera.project_with_jacobians(&moved) {
                Ok(p) => {
                    residuals[2 * k] = p.px.x - px.x;
                    residuals[2 * k + 1] = p.px.y - px.y;
                    if let Some(j) = jacobian.as_deref_mut() {
                        j.fixed_view_mut::<2, 3>(2 * k, 0)
                            .copy_from(&(p.d_px_d_point * d_rotated_d_r));
                    }
                }
                Err(_) => {
                    residuals[2 * k] = f64::NAN;
                    residuals[2 * k + 1] = f64::NAN;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel, OpenCvTerms};

    fn camera(cx: f64) -> Camera {
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        Camera::new(
            model,
            vec![600.0, 600.0, cx, 380.0, -0.18, 0.05, 0.0, 0.0, -0.005],
            ImageSize {
                width: 1024,
                height: 768,
            },
        )
        .unwrap()
    }

    #[test]
    fn identical_cameras_do_not_differ() {
        let d = projection_difference(&camera(512.0), &camera(512.0), 16, 12, true).unwrap();
        assert!(d.rms_px < 1e-9 && d.max_px < 1e-9);
    }

    /// A principal point moved by 2 px differs by ~2 px without the rotation fit, and mostly
    /// vanishes with it: what is left is the distortion now centred 2 px away, which over this
    /// lens changes projections by a few hundredths of a pixel.
    #[test]
    fn a_rotation_absorbs_most_of_a_principal_point_shift() {
        let raw = projection_difference(&camera(512.0), &camera(514.0), 16, 12, false).unwrap();
        let fitted = projection_difference(&camera(512.0), &camera(514.0), 16, 12, true).unwrap();
        assert!((raw.rms_px - 2.0).abs() < 0.1, "raw {}", raw.rms_px);
        assert!(fitted.rms_px < 0.2 * raw.rms_px, "fitted {}", fitted.rms_px);
    }

    #[test]
    fn a_focal_length_change_is_not_absorbed() {
        let mut b = camera(512.0);
        b.params[0] = 606.0;
        let d = projection_difference(&camera(512.0), &b, 16, 12, true).unwrap();
        // fx 1% larger: at the image edge (|u - cx| ~ 500 px) about 5 px, less after the fit.
        assert!(d.max_px > 1.0, "{}", d.max_px);
    }

    /// A camera whose k3 makes its distortion fold over inside a's sensor corners: the plain
    /// comparison names the fold; the valid-only one compares the rest of the grid, and agrees
    /// with the plain one where both cameras are valid.
    #[test]
    fn where_valid_leaves_out_the_pixels_b_folds_over() {
        let a = camera(512.0);
        let mut b = camera(512.0);
        b.params[8] = -0.6;
        assert!(projection_difference(&a, &b, 16, 12, false).is_err());
        let d = projection_difference_where_valid(&a, &b, 16, 12, false).unwrap();
        let compared = d.pixels.len();
        assert!(compared < 16 * 12 && 2 * compared >= 16 * 12, "{compared}");
        // Without the fold (k3 as a's), every pixel is compared and nothing differs.
        let same = projection_difference_where_valid(&a, &a, 16, 12, true).unwrap();
        assert_eq!(same.pixels.len(), 16 * 12);
        assert!(same.rms_px < 1e-9);
    }
}
