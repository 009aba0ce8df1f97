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
//!   [`GROSS_ERROR_SIGMAS`] times its image's noise sigma and [`MIN_GROSS_ERROR_PX`]; a noise
//!   is the median of z^2 over the other points over the median of chi-square(2), 2 ln 2,
//!   which holds for any layout of points: the capture's over all images' points, an image's
//!   own over its points.
//! - Blur and defocus vary the noise between the images of one capture, so each image's
//!   points are tested at its own noise, s_i^2 = (n own^2 + [`PRIOR_PATCHES`] capture^2) /
//!   (n + [`PRIOR_PATCHES`]) over its n clean centres (shrunk toward the capture's where its
//!   own median rests on few points), at most [`MAX_IMAGE_NOISE_RATIO`] times the capture's:
//!   an image of gross errors or of a wrong detection cannot hide them by inflating its own
//!   scale, and is named ([`LocalNoise::capped_images`]). The refits still choose their inliers
//!   at the capture's noise: at an image's own, raised by its gross errors, they let them in
//!   (30% planted then read 36%).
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
/// Patches' worth of weight the capture's noise has in an image's: with n clean centres the
/// image's own median-based variance has a relative standard deviation of about 1.44 / sqrt(n)
/// (the median of an exponential sample), 46% at n = 10, so an image of a few tested points is
/// held near the capture's noise and one of 36 (EuRoC, 144 points sampled one in four) is 78%
/// its own.
const PRIOR_PATCHES: f64 = 10.0;
/// Largest ratio of an image's noise scale to the capture's: blur and defocus vary a
/// detector's noise between the images of one capture (EuRoC cam0: 0.10-1.13 px per image
/// against 0.26 px for the capture, three images above 3 times), but an image whose
/// own scale is more than 3 times the capture's (9 times in variance, no estimation scatter
/// at tens of patches) is not measured like the others, or is mostly gross errors, and must not
/// hide them by inflating its own scale: it is tested at the cap and named.
pub const MAX_IMAGE_NOISE_RATIO: f64 = 3.0;

/// The residual beyond which a point is a gross error, for corner noise `noise_px`.
pub fn gross_error_threshold_px(noise_px: f64) -> f64 {
    (GROSS_ERROR_SIGMAS * noise_px).max(MIN_GROSS_ERROR_PX)
}

/// What the patches measured.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalNoise {
    /// Corner noise per pixel coordinate over the whole capture (all images' clean centres
    /// pooled), pixels.
    pub noise_px: f64,
    /// Patches measured (one per sampled point).
    pub patches: usize,
    /// Of the sampled points, those whose residual exceeds [`gross_error_threshold_px`] of
    /// their image's noise ([`ImageNoise::noise_px`]).
    pub gross_errors: usize,
    /// Each image measured (those with more than [`PATCH`] points), in the observations' order.
    pub images: Vec<ImageNoise>,
}

impl LocalNoise {
    /// The fraction of the sampled points that are gross errors.
    pub fn gross_error_fraction(&self) -> f64 {
        self.gross_errors as f64 / self.patches.max(1) as f64
    }

    /// The images whose noise (their own, shrunk toward the capture's) exceeds
    /// [`MAX_IMAGE_NOISE_RATIO`] times the capture's.
    pub fn capped_images(&self) -> impl Iterator<Item = &ImageNoise> {
        self.images.iter().filter(|i| i.capped)
    }
}

/// One image's share of [`LocalNoise`].
#[derive(Clone, Debug, PartialEq)]
pub struct ImageNoise {
    /// The image's index in the observation set.
    pub image: usize,
    /// Its sampled points whose centre residual was tested.
    pub tested: usize,
    /// Of those, the gross errors.
    pub gross_errors: usize,
    /// The image's own noise estimate (median of its clean centres), pixels.
    pub own_px: f64,
    /// The noise its points are tested at: `own_px` shrunk toward the capture's and capped at
    /// [`MAX_IMAGE_NOISE_RATIO`] times it, pixels.
    pub noise_px: f64,
    /// Whether the cap held the image's noise down.
    pub capped: bool,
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

/// One image's (target x y, pixel) pairs, with the image's index in the observation set.
type ImagePairs = (usize, Vec<(Vector2<f64>, Vector2<f64>)>);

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
                let pairs = image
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
                    .collect::<Vec<_>>();
                (index, pairs)
            })
            .filter(|(_, pairs)| pairs.len() > PATCH)
            .collect(),
    )
}

/// The noise and gross errors of the (target, pixel) pairs of each image (module header).
fn measure_pairs(images: &[ImagePairs]) -> Option<LocalNoise> {
    let patches = sample_patches(images);
    let mut first: Vec<f64> = patches.iter().map(|(_, p)| p.trimmed_variance).collect();
    let mut global_px = (median(&mut first)? * CONSISTENCY).sqrt();
    let mut states: Vec<ImageState> = (0..images.len())
        .map(|slot| ImageState::first(slot, &patches, global_px))
        .collect();
    let mut tests = Vec::new();
    for _ in 0..REFINEMENTS {
        tests = patches
            .iter()
            .filter_map(|(slot, p)| {
                let z2 = p.centre_z2(global_px)?;
                let limit = gross_error_threshold_px(states[*slot].tested_px(global_px));
                Some((*slot, z2, z2 > limit * limit))
            })
            .collect();
        let mut clean: Vec<f64> = tests.iter().filter(|t| !t.2).map(|t| t.1).collect();
        global_px = (median(&mut clean)? / MEDIAN_CHI2_2).sqrt();
        for state in &mut states {
            state.refine(&tests);
        }
    }
    let images: Vec<ImageNoise> = states
        .iter()
        .zip(images)
        .map(|(state, (index, _))| state.report(*index, &tests, global_px))
        .collect();
    Some(LocalNoise {
        noise_px: global_px,
        patches: patches.len(),
        gross_errors: images.iter().map(|i| i.gross_errors).sum(),
        images,
    })
}

/// The trimmed patch fits of the points sampled (at most [`MAX_PATCHES`], evenly spread), each
/// with its image's slot in `images`.
fn sample_patches(images: &[ImagePairs]) -> Vec<(usize, PatchFit)> {
    let total: usize = images.iter().map(|(_, pairs)| pairs.len()).sum();
    let stride = total.div_ceil(MAX_PATCHES).max(1);
    let mut random = SplitMix64::new(SEED);
    let mut patches = Vec::new();
    let mut k = 0usize;
    for (slot, (_, pairs)) in images.iter().enumerate() {
        for centre in 0..pairs.len() {
            k += 1;
            if k % stride != 0 {
                continue;
            }
            if let Some(patch) = trimmed_patch_fit(pairs, centre, &mut random) {
                patches.push((slot, patch));
            }
        }
    }
    patches
}

/// A classified centre: its image's slot, z^2, and whether it is a gross error.
type CentreTest = (usize, f64, bool);

/// One image's own noise while it is refined.
struct ImageState {
    slot: usize,
    /// The image's own estimate (no shrinkage, no clamp), pixels.
    own_px: f64,
    /// The centres it rests on.
    support: usize,
}

impl ImageState {
    /// The start from the trimmed variances of the image's patches (the capture's noise for an
    /// image without one).
    fn first(slot: usize, patches: &[(usize, PatchFit)], global_px: f64) -> Self {
        let mut variances: Vec<f64> = patches
            .iter()
            .filter(|(s, _)| *s == slot)
            .map(|(_, p)| p.trimmed_variance * CONSISTENCY)
            .collect();
        ImageState {
            slot,
            own_px: median(&mut variances).map_or(global_px, f64::sqrt),
            support: variances.len(),
        }
    }

    /// A new own estimate from the image's clean centres in `tests` (kept when it has none:
    /// an image whose patches no refit could predict).
    fn refine(&mut self, tests: &[CentreTest]) {
        let mut clean: Vec<f64> = tests
            .iter()
            .filter(|t| t.0 == self.slot && !t.2)
            .map(|t| t.1)
            .collect();
        if let Some(m) = median(&mut clean) {
            self.own_px = (m / MEDIAN_CHI2_2).sqrt();
            self.support = clean.len();
        }
    }

    /// The own noise shrunk toward the capture's `global_px` in variance,
    /// (n own^2 + [`PRIOR_PATCHES`] global^2) / (n + [`PRIOR_PATCHES`]) over its n centres.
    fn shrunk_px(&self, global_px: f64) -> f64 {
        let n = self.support as f64;
        let own = self.own_px;
        ((n * own * own + PRIOR_PATCHES * global_px * global_px) / (n + PRIOR_PATCHES)).sqrt()
    }

    /// The noise the image's points are tested at: [`ImageState::shrunk_px`], at most
    /// [`MAX_IMAGE_NOISE_RATIO`] times the capture's `global_px` (module header).
    fn tested_px(&self, global_px: f64) -> f64 {
        self.shrunk_px(global_px)
            .min(MAX_IMAGE_NOISE_RATIO * global_px)
    }

    fn report(&self, image: usize, tests: &[CentreTest], global_px: f64) -> ImageNoise {
        let mine = tests.iter().filter(|t| t.0 == self.slot);
        ImageNoise {
            image,
            tested: mine.clone().count(),
            gross_errors: mine.filter(|t| t.2).count(),
            own_px: self.own_px,
            noise_px: self.tested_px(global_px),
            capped: self.shrunk_px(global_px) > MAX_IMAGE_NOISE_RATIO * global_px,
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn state(own_px: f64, support: usize) -> ImageState {
        ImageState {
            slot: 0,
            own_px,
            support,
        }
    }

    /// 36 centres at 0.9 px against a capture of 0.3 px: 36 / 46 of the variance its own
    /// (0.80 px), and likewise below the capture's; far above, at the cap, and flagged; with no
    /// centres of its own, at the capture's.
    #[test]
    fn an_image_is_tested_at_its_own_noise_shrunk_and_clamped() {
        let expected = ((36.0 * 0.81 + 10.0 * 0.09) / 46.0_f64).sqrt();
        assert!((state(0.9, 36).tested_px(0.3) - expected).abs() < 1e-12);
        let sharp = ((36.0 * 0.01 + 10.0 * 0.09) / 46.0_f64).sqrt();
        assert!((state(0.1, 36).tested_px(0.3) - sharp).abs() < 1e-12);
        assert!((state(0.9, 0).tested_px(0.3) - 0.3).abs() < 1e-12);
        let bad = state(5.0, 36);
        assert!((bad.tested_px(0.3) - MAX_IMAGE_NOISE_RATIO * 0.3).abs() < 1e-12);
        assert!(bad.report(4, &[], 0.3).capped);
        assert!(!state(0.9, 36).report(4, &[], 0.3).capped);
    }
}
