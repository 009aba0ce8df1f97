//! Per-pixel undistortion/rectification maps (OpenCV's `initUndistortRectifyMap`).

use collinear_camera::{Camera, ImageSize, LensModel, Projector};
use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::{RectifyError, Result};
use crate::view::View;

/// Largest accepted deviation of a rotation matrix from orthonormality (max |R^T R - I|).
const ROTATION_TOLERANCE: f64 = 1e-9;

/// For every pixel of the rectified image, the pixel of the distorted (source) image it samples.
///
/// Pixels use collinear's convention, (0, 0) = centre of the top-left pixel, u right, v down;
/// OpenCV's `map1`/`map2` (CV_32FC1) use the same, so [`UndistortMap::to_opencv_maps`] can be
/// handed to `cv::remap` unchanged. Entries are row-major; a pixel whose ray the distorted
/// camera cannot image, or whose source lies outside the distorted image
/// ([-0.5, W-0.5] x [-0.5, H-0.5]), is `[NaN, NaN]`.
#[derive(Clone, Debug, PartialEq)]
pub struct UndistortMap {
    size: ImageSize,
    source_size: ImageSize,
    data: Vec<[f32; 2]>,
}

impl UndistortMap {
    /// The map from `rectified` pixels to `distorted` pixels: a rectified pixel is unprojected
    /// by `rectified` (any lens model, usually the pinhole of
    /// [`crate::optimal_new_camera`]), rotated into the distorted camera's frame by the
    /// inverse of `rectified_from_distorted` (identity when `None`; OpenCV's `R`) and
    /// projected by `distorted`. The map has `rectified.image_size`; rows are computed in
    /// parallel.
    ///
    /// Errors: `InvalidCamera` for an invalid camera, `InvalidArgument` for a matrix that is
    /// not a rotation (|R^T R - I| > 1e-9 or det < 0). Pixels that cannot be mapped are
    /// invalid entries, not errors.
    pub fn new(
        distorted: &Camera,
        rectified: &Camera,
        rectified_from_distorted: Option<&Matrix3<f64>>,
    ) -> Result<UndistortMap> {
        for (which, cam) in [("distorted", distorted), ("rectified", rectified)] {
            cam.validate()
                .map_err(|source| RectifyError::InvalidCamera { which, source })?;
        }
        let rays = RectifiedRays::new(rectified, inverse_rotation(rectified_from_distorted)?)?;
        Self::from_rays(distorted, &rays, rectified.image_size)
    }

    /// The map from the pixels of `view` (any [`crate::ViewProjection`]: equirectangular,
    /// cylindrical, stereographic, latlon, pinhole) to `distorted` pixels, with the rotation
    /// as in [`UndistortMap::new`]. The map has `view.size`. Errors as [`UndistortMap::new`].
    pub fn for_view(
        distorted: &Camera,
        view: &View,
        rectified_from_distorted: Option<&Matrix3<f64>>,
    ) -> Result<UndistortMap> {
        distorted
            .validate()
            .map_err(|source| RectifyError::InvalidCamera {
                which: "distorted",
                source,
            })?;
        let rays = RectifiedRays::View {
            view: *view,
            rotation: inverse_rotation(rectified_from_distorted)?,
        };
        Self::from_rays(distorted, &rays, view.size)
    }

    /// For every pixel of an image of `size`, the `distorted` pixel that its ray in `rays`
    /// projects to.
    fn from_rays(
        distorted: &Camera,
        rays: &RectifiedRays,
        size: ImageSize,
    ) -> Result<UndistortMap> {
        // Validated once here: per-pixel `Camera::project` re-validates and re-unpacks the
        // parameters, which was most of the cost of a map. Same pixels bit for bit.
        let source = distorted
            .projector()
            .map_err(|source| RectifyError::InvalidCamera {
                which: "distorted",
                source,
            })?;
        let source_size = distorted.image_size;
        let width = size.width as usize;
        let mut data = vec![[f32::NAN; 2]; width * size.height as usize];
        // The rays are generated and the pixels stored inside the projection kernel: no
        // per-row buffer of rays or of `Option` pixels (about an eighth of the time of a map).
        data.par_chunks_mut(width)
            .enumerate()
            .for_each(|(row, out)| {
                let v = row as f64;
                // An unconditional store (NaN for an invalid pixel) keeps the sink free of
                // branches.
                let store = |col: usize, px: Option<Vector2<f64>>| {
                    out[col] = match px.filter(|px| inside(px, source_size)) {
                        Some(src) => [src.x as f32, src.y as f32],
                        None => [f32::NAN; 2],
                    };
                };
                match rays {
                    // The pinhole case as its own closure, free of the per-pixel match,
                    // vectorises.
                    RectifiedRays::Pinhole(m) => source.project_each(
                        width,
                        |col| m * Vector3::new(col as f64, v, 1.0),
                        store,
                    ),
                    // A pixel without a ray gets a NaN point, which projects to `None`.
                    RectifiedRays::General { .. } | RectifiedRays::View { .. } => source
                        .project_each(
                            width,
                            |col| {
                                rays.ray(&Vector2::new(col as f64, v))
                                    .unwrap_or(Vector3::repeat(f64::NAN))
                            },
                            store,
                        ),
                }
            });
        Ok(UndistortMap {
            size,
            source_size: distorted.image_size,
            data,
        })
    }

    /// Size of the rectified image (the map's size).
    pub fn size(&self) -> ImageSize {
        self.size
    }

    /// Size of the distorted image the map samples.
    pub fn source_size(&self) -> ImageSize {
        self.source_size
    }

    /// The source pixel of rectified pixel (`col`, `row`); `None` when it is invalid or
    /// outside the map.
    pub fn get(&self, col: u32, row: u32) -> Option<[f32; 2]> {
        if col >= self.size.width || row >= self.size.height {
            return None;
        }
        let e = self.data[row as usize * self.size.width as usize + col as usize];
        e[0].is_finite().then_some(e)
    }

    /// All entries, row-major, `[u, v]` of the source pixel or `[NaN, NaN]`.
    pub fn as_slice(&self) -> &[[f32; 2]] {
        &self.data
    }

    /// The map as OpenCV's two CV_32FC1 planes (`map1` = u, `map2` = v, row-major). Invalid
    /// entries become -1, which `cv::remap` with `BORDER_CONSTANT` treats as outside (black),
    /// as [`crate::remap`] does.
    pub fn to_opencv_maps(&self) -> (Vec<f32>, Vec<f32>) {
        let plane = |i: usize| -> Vec<f32> {
            self.data
                .iter()
                .map(|e| if e[0].is_finite() { e[i] } else { -1.0 })
                .collect()
        };
        (plane(0), plane(1))
    }

    /// Number of invalid entries.
    pub fn num_invalid(&self) -> usize {
        self.data.iter().filter(|e| !e[0].is_finite()).count()
    }
}

/// Rays of the rectified pixels, in the distorted camera's frame.
// Built once per map, so the size of the projector in `General` does not matter.
#[allow(clippy::large_enum_variant)]
enum RectifiedRays<'a> {
    /// A pinhole is affine in the pixel: the ray of (u, v) is `m (u, v, 1)`, which skips the
    /// per-pixel unprojection (it is most of the cost of a map otherwise).
    Pinhole(Matrix3<f64>),
    /// Any other model unprojects every pixel.
    General {
        camera: Projector<'a>,
        rotation: Option<Matrix3<f64>>,
    },
    /// An output view ([`View`]).
    View {
        view: View,
        rotation: Option<Matrix3<f64>>,
    },
}

impl<'a> RectifiedRays<'a> {
    fn new(camera: &'a Camera, rotation: Option<Matrix3<f64>>) -> Result<Self> {
        if !matches!(
            camera.model,
            LensModel::Pinhole { .. } | LensModel::PinholeSquare
        ) {
            let camera = camera
                .projector()
                .map_err(|source| RectifyError::InvalidCamera {
                    which: "rectified",
                    source,
                })?;
            return Ok(RectifiedRays::General { camera, rotation });
        }
        // Columns: d xy / du, d xy / dv and the normalised coordinates of pixel (0, 0).
        let xy = |u: f64, v: f64| {
            camera
                .unproject_normalized(&Vector2::new(u, v))
                .map_err(|source| RectifyError::InvalidCamera {
                    which: "rectified",
                    source,
                })
        };
        let (o, du, dv) = (xy(0.0, 0.0)?, xy(1.0, 0.0)?, xy(0.0, 1.0)?);
        let k_inv = Matrix3::from_columns(&[
            Vector3::new(du.x - o.x, du.y - o.y, 0.0),
            Vector3::new(dv.x - o.x, dv.y - o.y, 0.0),
            Vector3::new(o.x, o.y, 1.0),
        ]);
        Ok(RectifiedRays::Pinhole(
            rotation.unwrap_or_else(Matrix3::identity) * k_inv,
        ))
    }

    fn ray(&self, px: &Vector2<f64>) -> Option<Vector3<f64>> {
        match self {
            RectifiedRays::Pinhole(m) => Some(m * Vector3::new(px.x, px.y, 1.0)),
            RectifiedRays::General { camera, rotation } => {
                let ray = camera.unproject(px).ok()?;
                Some(rotation.map_or(ray, |r| r * ray))
            }
            RectifiedRays::View { view, rotation } => {
                let ray = view.ray(px)?;
                Some(rotation.map_or(ray, |r| r * ray))
            }
        }
    }
}

/// `distorted_from_rectified` from `rectified_from_distorted`, checked to be a rotation.
fn inverse_rotation(
    rectified_from_distorted: Option<&Matrix3<f64>>,
) -> Result<Option<Matrix3<f64>>> {
    rectified_from_distorted
        .map(|r| check_rotation(r).map(|r| r.transpose()))
        .transpose()
}

/// Whether a distorted pixel lies in the image area [-0.5, W-0.5] x [-0.5, H-0.5].
fn inside(px: &Vector2<f64>, size: ImageSize) -> bool {
    let within = |x: f64, n: u32| (-0.5..=f64::from(n) - 0.5).contains(&x);
    within(px.x, size.width) && within(px.y, size.height)
}

/// `r` if it is a proper rotation within [`ROTATION_TOLERANCE`].
pub(crate) fn check_rotation(r: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let err = (r.transpose() * r - Matrix3::identity()).amax();
    if !(err <= ROTATION_TOLERANCE && r.determinant() > 0.0) {
        return Err(RectifyError::InvalidArgument {
            name: "rectified_from_distorted",
            value: format!("{r:?}"),
            reason: format!(
                "must be a rotation matrix (|R^T R - I| = {err:.3e} must be <= \
                 {ROTATION_TOLERANCE:e}, det > 0)"
            ),
        });
    }
    Ok(*r)
}
