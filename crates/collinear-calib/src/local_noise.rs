//! Corner noise and gross errors measured from each point's neighbours, without trusting a
//! lens model's fit.
//!
//! Over a small patch of a planar target, lens and perspective map target-plane points to
//! pixels by a smooth function: to second order, a quadratic in the plane coordinates (6 terms
//! per pixel coordinate). Each observed point's patch is the [`PATCH`] other points of its
//! image nearest to it on the target; the quadratic is fitted to the patch by least trimmed squares
//! over its best [`KEPT`] points (FAST-LTS: exact fits to random 6-point subsets, then
//! concentration steps), so that up to `PATCH - KEPT` gross errors leave the fit clean.
//!
//! - A first noise scale is the median over patches of the trimmed variance, made consistent
//!   for Gaussian noise by [`CONSISTENCY`] (measured by simulation on chessboards).
//! - Then, [`REFINEMENTS`] times: each patch is refitted by least squares on its points within
//!   [`INLIER_SIGMAS`] of the trimmed fit, and the centre's prediction
//!   residual e, with leverage h, gives z^2 = |e|^2 / (1 + h), distributed as noise^2
//!   chi-square(2) for a clean point. A point is a *gross error* when z exceeds
//!   [`GROSS_ERROR_SIGMAS`] noise sigmas and [`MIN_GROSS_ERROR_PX`]; the noise is the median of z^2 over the other points
//!   over the median of chi-square(2), 2 ln 2, which holds for any layout of points.
//!
//! No camera is fitted, so neither number can be inflated by the errors it counts while most
//! patches hold at most `PATCH - KEPT` of them (up to about 35% gross errors); beyond that the
//! noise itself comes out far above a detector's, which the verdict refuses too.

use collinear_camera::Camera;
use collinear_geom::transform::Rigid3;
use collinear_io::{ObservationSet, TargetField};
use nalgebra::{Matrix6, SMatrix, Vector2, Vector3, Vector6};

use crate::random::SplitMix64;

/// Points of a patch: the [`PATCH`] nearest to its centre on the target, the centre left out
/// so that its own error cannot pull the fit that predicts it.
const PATCH: usize = 12;
/// Points a patch's trimmed fit keeps.
const KEPT: usize = 8;
/// Terms of the local quadratic: 1, x, y, x^2, x y, y^2.
const TERMS: usize = 6;
/// Random 6-point starts per patch.
const STARTS: usize = 24;
/// Concentration steps after each start.
const C_STEPS: usize = 2;
/// Patches measured at most (evenly spread over the capture): the estimate's spread is then
/// about 2% and its cost bounded whatever the capture's size.
const MAX_PATCHES: usize = 3000;
/// The seed of the random starts: fixed, so that a capture always measures the same.
const SEED: u64 = 0x5eed_10ca_1000_0001;
/// Refinements of the first noise scale by the centres' prediction residuals.
const REFINEMENTS: usize = 3;
/// A patch point within this many noise sigmas (2D length over per-coordinate sigma) of the
/// trimmed fit is an inlier of the refit.
const INLIER_SIGMAS: f64 = 4.0;
/// Median of chi-square with 2 degrees of freedom.
const MEDIAN_CHI2_2: f64 = 2.0 * std::f64::consts::LN_2;
/// Gaussian noise of standard deviation s per coordinate gives a median trimmed variance of
/// `s^2 / CONSISTENCY`.
const CONSISTENCY: f64 = 53.0;
/// Residual, in noise standard deviations (per coordinate, of the 2D length), beyond which a
/// point is counted as a gross error.
pub const GROSS_ERROR_SIGMAS: f64 = 5.0;
/// A residual this small is never a gross error, however small the noise: below about 0.1 px
/// a detector's corner errors are systematic (aliasing, blur, the pattern's phase against the
/// pixels) rather than Gaussian, and their tail is no mistake that could spoil a calibration.
pub const MIN_GROSS_ERROR_PX: f64 = 0.5;

/// The residual beyond which a point is a gross error, for corner noise `noise_px`.
pub fn gross_error_threshold_px(noise_px: f64) -> f64 {
    (GROSS_ERROR_SIGMAS * noise_px).max(MIN_GROSS_ERROR_PX)
}

/// What the patches measured.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalNoise {
    /// Corner noise per pixel coordinate, pixels.
    pub noise_px: f64,
    /// Patches measured (one per sampled point).
    pub patches: usize,
    /// Of the sampled points, those whose residual exceeds [`gross_error_threshold_px`].
    pub gross_errors: usize,
}

impl LocalNoise {
    /// The fraction of the sampled points that are gross errors.
    pub fn gross_error_fraction(&self) -> f64 {
        self.gross_errors as f64 / self.patches.max(1) as f64
    }
}

/// The corner noise and gross-error count of `observations` of a planar `target` (all points
/// with z = 0); `None` for a target that is not planar or a capture with no image of more than
/// [`PATCH`] points.
pub fn measure_local_noise(
    observations: &ObservationSet,
    target: &TargetField,
) -> Option<LocalNoise> {
    measure_pairs(&target_pixel_pairs(observations, target, |_, _| {
        Some(Vector2::zeros())
    })?)
}

/// [`measure_local_noise`] on the residual field of a fitted camera: each observed pixel less
/// `camera`'s projection of its target point at the image's pose in `cam_from_target` (images
/// without a pose are left out). The prediction is smooth, so it hides no gross error from its
/// neighbours, and it takes out a wide lens's curvature, which a quadratic over a patch
/// cannot follow (a fisheye's patches otherwise count clean points as gross errors where gross
/// errors were trimmed from them and the patch spans farther).
pub fn measure_local_noise_about(
    observations: &ObservationSet,
    target: &TargetField,
    camera: &Camera,
    cam_from_target: &[Option<Rigid3>],
) -> Option<LocalNoise> {
    let pairs = target_pixel_pairs(observations, target, |image, xyz| {
        let pose = cam_from_target.get(image)?.as_ref()?;
        camera.project(&pose.apply(&Vector3::from(*xyz))).ok()
    })?;
    measure_pairs(&pairs)
}

/// One image's (target x y, pixel) pairs.
type ImagePairs = Vec<(Vector2<f64>, Vector2<f64>)>;

/// Per image with more than [`PATCH`] usable points, (target x y, pixel - `prediction`) of each
/// point; `prediction(image index, target xyz)` returning `None` leaves the point out. `None`
/// for a target that is not planar.
fn target_pixel_pairs(
    observations: &ObservationSet,
    target: &TargetField,
    prediction: impl Fn(usize, &[f64; 3]) -> Option<Vector2<f64>>,
) -> Option<Vec<ImagePairs>> {
    if target.points.iter().any(|p| p.xyz[2] != 0.0) {
        return None;
    }
    Some(
        observations
            .images
            .iter()
            .enumerate()
            .map(|(index, image)| {
                image
                    .points
                    .iter()
                    .filter_map(|p| {
                        let t = target.point(p.id)?;
                        let predicted = prediction(index, &t.xyz)?;
                        Some((
                            Vector2::new(t.xyz[0], t.xyz[1]),
                            Vector2::new(p.u, p.v) - predicted,
                        ))
                    })
                    .collect::<Vec<_>>()
            })
            .filter(|pairs| pairs.len() > PATCH)
            .collect(),
    )
}

/// The noise and gross errors of the (target, pixel) pairs of each image.
fn measure_pairs(images: &[ImagePairs]) -> Option<LocalNoise> {
    let total: usize = images.iter().map(Vec::len).sum();
    if total == 0 {
        return None;
    }
    let stride = total.div_ceil(MAX_PATCHES);
    let mut random = SplitMix64::new(SEED);
    let mut patches = Vec::new();
    let mut k = 0usize;
    for pairs in images {
        for centre in 0..pairs.len() {
            k += 1;
            if k % stride != 0 {
                continue;
            }
            if let Some(patch) = trimmed_patch_fit(pairs, centre, &mut random) {
                patches.push(patch);
            }
        }
    }
    let mut variances: Vec<f64> = patches.iter().map(|p| p.trimmed_variance).collect();
    let mut noise_px = (median(&mut variances)? * CONSISTENCY).sqrt();
    let mut gross_errors = 0;
    for _ in 0..REFINEMENTS {
        let z2: Vec<f64> = patches
            .iter()
            .filter_map(|p| p.centre_z2(noise_px))
            .collect();
        let limit = gross_error_threshold_px(noise_px).powi(2);
        let mut clean: Vec<f64> = z2.iter().copied().filter(|z| *z <= limit).collect();
        gross_errors = z2.len() - clean.len();
        noise_px = (median(&mut clean)? / MEDIAN_CHI2_2).sqrt();
    }
    Some(LocalNoise {
        noise_px,
        patches: patches.len(),
        gross_errors,
    })
}

/// The median of `values` (reordered); `None` when empty.
fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

/// One patch: its centre's and its points' rows (terms and pixel) and trimmed fit.
struct PatchFit {
    centre: (Vector6<f64>, Vector2<f64>),
    rows: Vec<(Vector6<f64>, Vector2<f64>)>,
    coefficients: SMatrix<f64, TERMS, 2>,
    /// Sum of the kept squared residual lengths over 2 * KEPT coordinates.
    trimmed_variance: f64,
}

impl PatchFit {
    /// The centre's squared prediction residual over 1 + its leverage, from the least-squares
    /// refit of the other points within [`INLIER_SIGMAS`] `noise_px` of the trimmed fit;
    /// `None` when fewer than [`KEPT`] remain or their fit is singular.
    fn centre_z2(&self, noise_px: f64) -> Option<f64> {
        let limit = (INLIER_SIGMAS * noise_px).powi(2);
        let inliers: Vec<usize> = (0..self.rows.len())
            .filter(|&i| squared_residual(&self.rows[i], &self.coefficients) <= limit)
            .collect();
        if inliers.len() < KEPT {
            return None;
        }
        let (coefficients, inverse_normal) = least_squares_with_inverse(&self.rows, &inliers)?;
        let leverage = (self.centre.0.transpose() * inverse_normal * self.centre.0)[(0, 0)];
        Some(squared_residual(&self.centre, &coefficients) / (1.0 + leverage))
    }
}

/// The least-trimmed-squares quadratic of the patch of `pairs[centre]`; `None` when no
/// well-conditioned fit exists (points on a line or a conic).
fn trimmed_patch_fit(
    pairs: &[(Vector2<f64>, Vector2<f64>)],
    centre: usize,
    random: &mut SplitMix64,
) -> Option<PatchFit> {
    let patch = nearest_on_target(pairs, centre);
    let origin = pairs[centre].0;
    let scale = patch
        .iter()
        .map(|&i| (pairs[i].0 - origin).norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let rows: Vec<(Vector6<f64>, Vector2<f64>)> = patch
        .iter()
        .map(|&i| {
            let d = (pairs[i].0 - origin) / scale;
            let terms = Vector6::new(1.0, d.x, d.y, d.x * d.x, d.x * d.y, d.y * d.y);
            (terms, pairs[i].1)
        })
        .collect();
    let mut best: Option<(f64, SMatrix<f64, TERMS, 2>)> = None;
    let all: Vec<usize> = (0..rows.len()).collect();
    let starts = (0..STARTS).map(|_| random_subset(rows.len(), random));
    for subset in std::iter::once(all).chain(starts) {
        let Some(mut coefficients) = least_squares(&rows, &subset) else {
            continue;
        };
        let mut kept = smallest_residuals(&rows, &coefficients);
        for _ in 0..C_STEPS {
            match least_squares(&rows, &kept) {
                Some(c) => coefficients = c,
                None => break,
            }
            kept = smallest_residuals(&rows, &coefficients);
        }
        let cost: f64 = kept
            .iter()
            .map(|&i| squared_residual(&rows[i], &coefficients))
            .sum();
        if best.as_ref().is_none_or(|(b, _)| cost < *b) {
            best = Some((cost, coefficients));
        }
    }
    let (cost, coefficients) = best?;
    Some(PatchFit {
        centre: (Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0), pairs[centre].1),
        rows,
        coefficients,
        trimmed_variance: cost / (2 * KEPT) as f64,
    })
}

/// Indices of the [`PATCH`] pairs other than `pairs[centre]` nearest to it on the target
/// (`pairs` has more than [`PATCH`]).
fn nearest_on_target(pairs: &[(Vector2<f64>, Vector2<f64>)], centre: usize) -> Vec<usize> {
    let at = pairs[centre].0;
    let distance = |i: usize| (pairs[i].0 - at).norm_squared();
    let mut order: Vec<usize> = (0..pairs.len()).filter(|&i| i != centre).collect();
    order.select_nth_unstable_by(PATCH - 1, |&a, &b| distance(a).total_cmp(&distance(b)));
    order.truncate(PATCH);
    order
}

/// `TERMS` distinct indices below `n`.
fn random_subset(n: usize, random: &mut SplitMix64) -> Vec<usize> {
    let mut subset = Vec::with_capacity(TERMS);
    while subset.len() < TERMS {
        let i = random.below(n);
        if !subset.contains(&i) {
            subset.push(i);
        }
    }
    subset
}

/// The least-squares quadratic (both coordinates) through `rows[subset]`; `None` when its
/// normal matrix is singular to working precision (the points lie on a conic).
fn least_squares(
    rows: &[(Vector6<f64>, Vector2<f64>)],
    subset: &[usize],
) -> Option<SMatrix<f64, TERMS, 2>> {
    least_squares_with_inverse(rows, subset).map(|(coefficients, _)| coefficients)
}

/// [`least_squares`] and the inverse of its normal matrix.
fn least_squares_with_inverse(
    rows: &[(Vector6<f64>, Vector2<f64>)],
    subset: &[usize],
) -> Option<(SMatrix<f64, TERMS, 2>, Matrix6<f64>)> {
    let mut normal = Matrix6::zeros();
    let mut rhs = SMatrix::<f64, TERMS, 2>::zeros();
    for &i in subset {
        let (terms, pixel) = rows.get(i)?;
        normal += terms * terms.transpose();
        rhs += terms * pixel.transpose();
    }
    let cholesky = normal.cholesky()?;
    let largest = normal.diagonal().max();
    let smallest_pivot = cholesky.l_dirty().diagonal().min();
    if smallest_pivot * smallest_pivot < 1e-9 * largest {
        return None;
    }
    Some((cholesky.solve(&rhs), cholesky.inverse()))
}

/// Indices of the [`KEPT`] rows with the smallest residuals under `coefficients`.
fn smallest_residuals(
    rows: &[(Vector6<f64>, Vector2<f64>)],
    coefficients: &SMatrix<f64, TERMS, 2>,
) -> Vec<usize> {
    let residual: Vec<f64> = rows
        .iter()
        .map(|row| squared_residual(row, coefficients))
        .collect();
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by(|&a, &b| residual[a].total_cmp(&residual[b]));
    order.truncate(KEPT);
    order
}

fn squared_residual(
    (terms, pixel): &(Vector6<f64>, Vector2<f64>),
    coefficients: &SMatrix<f64, TERMS, 2>,
) -> f64 {
    (coefficients.transpose() * terms - pixel).norm_squared()
}
