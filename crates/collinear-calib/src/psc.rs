//! Photogrammetric self-calibration ("psc"): robust estimation, data snooping and model
//! selection on a planar target, in three stages.
//!
//! Notation: observation k is a 2-D pixel measurement with a priori standard deviation
//! sigma_k (its own `sigma_px`, else [`PscOptions::sigma_px`], else 1 px). The problem is the
//! one [`crate::refine_calibration`] solves; its normalised residual is
//! r_k = (projected - observed) / sigma_k (2-vector), the normalised Jacobian is J, N = J^T J,
//! m = 2 K residuals for K points, n unknowns (free intrinsics + 6 per image).
//!
//! 1. Robust stage (IRLS). Each iteration gives point k a weight w_k from its normalised residual
//!    length e_k = |r_k| / s and solves the weighted problem with sigma_k / sqrt(w_k), i.e. the
//!    residual and Jacobian rows multiplied by sqrt(w_k) (the same problem code). The scale s is
//!    re-estimated every iteration from the median: for a 2-D Gaussian |r| / s is Rayleigh with
//!    median sqrt(2 ln 2), so s = median|r_k| / sqrt(2 ln 2) * sqrt(m / (m - n)), the last factor
//!    undoing the average shrinking of residuals by the fit. First one unweighted solution, then
//!    Huber weights (w = 1 for e <= 2.5, else 2.5 / e: convex, so it cannot jump to a wrong
//!    minimum), then Tukey's biweight (w = (1 - (e/5)^2)^2 for e < 5, else 0), which gives
//!    gross errors no weight at all, so they no longer bias the solution. The stage's
//!    a posteriori sigma0 is the plain sigma0^2 = sum |r_k|^2 / (2 K_in - n) over the K_in points
//!    Tukey kept (e < 5; truncating a chi-square(2) there loses a fraction e^-12.5 of its mass).
//! 2. Data snooping (Baarda). Unweighted least squares again, from the robust solution. The
//!    cofactor matrix of the normalised residuals is Qvv = I - J N^-1 J^T (that is
//!    P^-1 - A (A^T P A)^-1 A^T in the normalised system, P = I). Each point is tested with the
//!    2-dof statistic T_k = r_k^T Qvv_k^-1 r_k / s0^2 ~ chi-square(2), Qvv_k the 2 x 2 diagonal block
//!    of point k: a gross error of a corner has an arbitrary direction, so both coordinates are
//!    tested together. chi-square(2) has the closed-form quantile c = -2 ln(alpha') at level
//!    alpha'. By default ([`PscOptions::familywise`]) alpha is the familywise level of the test
//!    of all n observations, split evenly over them (Bonferroni): alpha' = alpha / n, so a
//!    capture without gross errors loses a good point with probability at most alpha whatever
//!    its size (c = 28.3 for alpha = 0.001, n = 1400). A fixed per-point level instead
//!    (alpha' = alpha, c = 13.8 for 0.001) rejects n alpha good points on average, which are
//!    the largest residuals of the sample, so removing them biases the solution (simulated
//!    20-view captures, 0.3 px noise, 1400 points: 1.35 false rejections per capture and 0.279 px
//!    mean projection difference to the truth over 20 seeds, against none and 0.270 px, the
//!    value without snooping, familywise). The price is a larger minimal detectable error: at
//!    power 0.8 and redundancy 0.9, 6.4 sigma for n = 1400 instead of 4.7 sigma, still far
//!    below a misdetected corner's. A rejected point is not tested again for re-admission: with
//!    known sigmas its test against the solution without it (predicted residual, cofactor
//!    I + J_k N^-1 J_k^T) is, to first order, the same T as the test that rejected it, so
//!    re-admission would only undo rejections made while other errors were still present.
//!    s0 = 1 when the a priori sigmas are asserted ([`PscOptions::sigma_px`] set: Baarda's test);
//!    otherwise s0 is the robust stage's sigma0 (the "tau test" variant, because
//!    a default 1 px says nothing about the real noise). In each image the point with the
//!    largest T_k > c is removed (one per image and round: a gross error inflates the other
//!    residuals of its own image through the pose, while across images the coupling is only
//!    through the intrinsics and weak), the adjustment repeated, until no T_k exceeds c. Points with a redundancy block
//!    det(Qvv_k) ~ 0 cannot be tested and are skipped. Every rejection is listed.
//! 3. Model selection, on the cleaned observations. Every candidate lens model is adjusted and
//!    reported ([`ModelTrial`]): sigma0, redundancy, AIC = m ln(r^T r / m) + 2 n and
//!    BIC = m ln(r^T r / m) + n ln m (the Gaussian likelihood with the variance factor
//!    estimated, so the values do not depend on the a priori sigma; [`ModelRule`] says which
//!    ranks, AIC by default, and why), t = value / sigma of each additional parameter, the largest |correlation|
//!    of the intrinsics, and the binned radial residual test: the radial component of the pixel
//!    residuals (observed - projected, along the direction from the principal point) is binned by
//!    radial distance into equal-count bins; a bin mean beyond `radial_factor` standard errors
//!    (the bin's sample standard deviation / sqrt(count)) is a systematic radial error, i.e. a
//!    too small radial model (paper 001's identification loop). A candidate is *acceptable* when
//!    its model is one-to-one over the image (every pixel of the image border has a
//!    ray: a fitted k3 or rational term may fold the distortion over in a sensor corner the
//!    board never reached; this is required only when the cleaning model's fit (the largest
//!    polynomial candidate, or the rational one or `cleaning_model` where that cleaned) is
//!    one-to-one: when it folds too, the corners are beyond what the data
//!    constrain or the lens itself needs more than a polynomial there), it passes the radial test and every group of its additional
//!    parameters is significant (|t| > `t_critical`, 2 by default, for a single term; for a group
//!    of d, its Wald statistic t^T R^-1 t (R the terms' correlations) beyond the chi-square(d)
//!    quantile of the same p-value, [`group_significance`]: the largest |t| of a group is no test
//!    of it; K_i are single groups, P1 P2 one group, B1 B2 one
//!    group, likewise OpenCV's p, s and tau groups; in a rational model (opencv8) k1..k6 are
//!    one group, the radial function as a whole: numerator and denominator can trade a common
//!    factor (1 + a r^2) almost freely, so their single t say nothing, and whether the
//!    denominator is needed is decided by the radial test of the polynomial models: a rational
//!    candidate is acceptable only when no polynomial candidate passes it, and its k1..k6 group
//!    is not t-tested). The rule: among the acceptable candidates the one with the smallest
//!    criterion; if none is acceptable, the smallest criterion among the models the one-to-one
//!    requirement leaves (any model when it leaves none), and the reason says so. The default candidates span two families: Brown (one principal distance c; the
//!    affinity and shear B1 B2 one group, with or without decentering, so that a lens with
//!    non-square pixels but no decentering has a candidate that holds all its terms
//!    significant) and OpenCV (fx and fy, no shear). A pixel affinity
//!    without shear costs OpenCV one parameter (fx != fy) and Brown two (one when the shear
//!    is held, below), so the criterion picks
//!    the family the data need; fx - fy is tested like a term group ("fx-fy": its value over
//!    its sigma from the fit's covariance), as Brown's B1 B2 are, so that neither family's
//!    affinity enters on the criterion alone (AIC's penalty admits a parameter from |t| ~ 1.4). Every trial starts from the cleaning solution carried
//!    into its model (exactly where the cleaning model contains it: fx = c (1 + B1), fy = c,
//!    K_i = k_i, P1 = p2, P2 = p1), and its added terms are listed against the previous
//!    candidate of its own family (all its parameters for a family's first).
//!
//! Target estimation ([`PscOptions::estimate_target`], for a board that is not flat or not
//! printed exactly, as OpenCV's calibrateCameraRO and paper 003's field correction): the board
//! points become unknowns of the robust stage's Tukey adjustments (so a sag is absorbed before the
//! tests see it), snooping and model selection hold them at that estimate (their Qvv ignores
//! the point unknowns, which inflates T slightly: each point is seen in many images), and the
//! chosen model is adjusted once more with the points free, so its standard deviations include
//! the board's uncertainty.
//!
//! Shear ([`ShearTest`]): Brown's B2 (u gains c B2 yd) has no counterpart in OpenCV, Kalibr,
//! COLMAP or mrcal, and a digital sensor's axes are square to far below a pixel, so a fitted
//! shear is mostly a stand-in for another small deformation. The trials estimate it only when
//! the cleaning solution's B2 (the default cleaning model, the largest polynomial candidate,
//! contains every polynomial one) moves the
//! observations by at least the noise, [`MIN_EFFECT_SIGMAS`] (RMS of the displacement against
//! B2 = 0 at the same camera and poses, over sigma0 times each a priori sigma: the rule of the
//! board warp); otherwise every Brown candidate with B holds B2 at 0, its B1 alone carrying
//! the pixel affinity as OpenCV's fx/fy does, and its t tests count B1 only. On OpenCV's
//! right stereo sample the cleaning shear moves the corners by 0.8 sigma, yet it is
//! significant (|t| ~ 8) with the decentering: estimated, it chose brown-k2-p-b, which no
//! exchange format holds, and the halves' calibrations disagreed on it (B2 -1.7e-3 against
//! -0.7e-3); held, the model is opencv4 and the export exact. Holding a significant shear has
//! a price: on that sample cy moves by 2.7 sigma and p1 by 2.4 sigma against the brown-k2-p-b
//! fit, and the sigmas do not include it. The effect is taken over the observations, as the
//! warp's is, so it depends on where the board was (the same B2 is 1.2 sigma RMS over a
//! uniform image grid there); and a fixed effect size, unlike a t test, does not grow with the
//! number of corners. When the cleaning model has no B2 (a rational cleaning on a wide-angle
//! lens, or a [`PscOptions::cleaning_model`] without it) no decision is made and the trials
//! estimate B2 as before. `--model brown-k2-p-b` in `--mode joint` adjusts the shear whatever
//! its size.
//!
//! Board warp ([`PscOptions::board_warp`], on by default; not with `estimate_target`): a printed
//! board on a stand sags, and a flat model cannot absorb even 1 mm of it (on 20 views of a
//! 10 x 7 board the intrinsics move by many sigma, ~6 px of projection difference). The warp is
//! mrcal's parabola [`BoardWarp`], two unknowns x_sag, y_sag along the target's +z. Between
//! stages 1 and 2 the cleaning model is adjusted once more, unweighted, on the points the
//! robust stage keeps (|r| < 5 s) with the warp free, and the two sags are tested together: the
//! Wald statistic T = s^T C^-1 s, C = sigma0^2 N^-1 restricted to the sags (sigma0 the fit's
//! a posteriori value, so the test holds when the a priori sigmas are off; with a redundancy of
//! thousands chi-square(2) and 2 F(2, r) coincide), against the chi-square(2) quantile
//! -2 ln(alpha) at psc's level alpha ([`PscOptions::alpha`], 0.001: a flat board keeps a warp
//! with probability 0.001). It is one test of one 2-parameter group, like a term group of
//! stage 3, but a joint one (two sags of one bent sheet), and it is made with the cleaning
//! model because that model contains every candidate, so no missing lens term is taken for a
//! bow. A significant warp is kept only when it also matters and is reproducible: its RMS
//! displacement of the observations (at the fitted camera and poses) is at least the noise
//! (the robust stage's sigma0), and the warps of the two alternating halves of the images agree
//! (their difference's chi-square(2) statistic below its 99% quantile). On OpenCV's real 9 x 6
//! sample the sag is significant (T ~ 170) but moves the corners by 0.5-0.8 sigma, and
//! estimating it made the halves' calibrations disagree 1.5-3x more: a deformation below the
//! noise trades with the distortion terms. When the warp is kept, the Tukey iterations are
//! repeated from that fit with the warp estimated, before snooping: a sag puts systematic residuals of 1-2 px at the board
//! centre of near views, which snooping with a flat board rejects as gross errors. Snooping,
//! every model trial (so the criterion's n counts the warp) and the result then estimate it
//! ([`Calibration::board_warp`], [`PscCalibration::board_warp_test`], and a sentence of the
//! model-choice text). A warp not kept leaves the flat result exactly as it was: the test fit is
//! the only extra work.
//!
//! Fisheye families (Kannala-Brandt kb-k1 .. kb-k6-p, double sphere, EUCM, Mei) are adjusted
//! when no perspective candidate is acceptable, or when the observations reach beyond
//! [`WIDE_FIELD_DEG`] off the axis: there a perspective polynomial can fit the observations to
//! the noise and still project pixels off the lens (examples/fov_sweep.rs). A fisheye
//! candidate is then chosen over an acceptable perspective one only when its criterion is
//! better by [`FAMILY_MARGIN`] (the families do not nest, and their criteria differ by chance
//! by a few units on a lens both hold; kb-k6-p's 12 parameters otherwise won over the true
//! brown-k3-p's 8 on a simulated capture). Neither a fisheye family
//! nor the rational model has a square-pixel candidate, so their fx - fy is not tested. Their
//! trials start from the cleaning camera fitted into the family at the observed
//! pixels. The cleaning model is tried as a ladder: the largest perspective polynomial, then the
//! rational candidate, then the largest fisheye candidate, the first whose solution passes the
//! radial test cleaning (a perspective model cannot even see rays beyond 90 degrees).
//!
//! Precision: each trial's rms projection standard deviation over the image (its own
//! covariance, the analysis's grid) is computed. When some acceptable candidate's is within
//! the verdict's limit [`MAX_PROJECTION_SIGMA_PX`], the acceptable ones beyond it are not
//! accepted; when none is, a determined candidate that fails only the radial test, by a bias
//! (largest |bin mean|) below the acceptable ones' smallest sigma, is accepted in their place.
//! The criterion measures the fit where the points are, not what a model does beyond them
//! (docs/fov-sweep.md, "Real fisheye pairs": opencv8 along a valley of its six coefficients).
//!
//! Snooping uses the largest candidate without the rational denominator (or
//! [`PscOptions::cleaning_model`]): a too small model leaves systematic residuals at the image
//! corners, which the test would take for gross errors. When that cleaning solution fails the
//! radial test and a rational candidate is offered (a wide-angle lens), stages 1 and 2 are run
//! again with the rational candidate and its cleaning is used.

use collinear_camera::{Camera, LensModel, OpenCvTerms};
use collinear_geom::robust::rayleigh_scale;
use collinear_geom::transform::Rigid3;
use collinear_geom::LmOptions;
use collinear_io::{ObservationSet, TargetField};
use nalgebra::{DMatrix, Matrix2, Vector2, Vector3};
use rayon::prelude::*;

use crate::diagnostics::used_pixels;
use crate::problem::WARP_DOF;
use crate::refine::{
    check_adjustment_memory, linearise, refine_core, Linearisation, RefineSetup, Weighting,
};
use crate::selection::{
    first_pixel_without_ray, fold_note, is_rational, pick_candidate, radial_verdict,
    strongest_correlation, t_values, InformationCriterion, ModelRule, ModelTrial, Pick, ShearTest,
    TermTests, MIN_EFFECT_SIGMAS,
};
use crate::target_fit::estimate_target;
use crate::uncertainty::{calibration_uncertainty, UNCERTAINTY_GRID};
use crate::verdict::MAX_PROJECTION_SIGMA_PX;
use crate::warp::{BoardWarp, BoardWarpEstimate};
use crate::{CalibError, Calibration, PlanarStarts, Result};

/// Settings of [`calibrate_psc`].
#[derive(Clone, Debug)]
pub struct PscOptions {
    /// Lens models to try, each family smallest first (the "added terms" of a trial are those
    /// not in the previous candidate of the same family). Default: Brown K1; K1 K2; K1..K3;
    /// K1 K2 + P; K1 K2 + B; K1..K3 + P; K1..K3 + B; K1 K2 + P + B; K1..K3 + P + B; then OpenCV
    /// opencv4 (fx fy, k1 k2 p1 p2) and opencv5 (+ k3): an affinity without shear is OpenCV's
    /// fx != fy, one parameter fewer than Brown's B1 B2 (the same count when the shear is held,
    /// module header "Shear"), so the data choose between the families by the criterion; last opencv8
    /// (+ the rational denominator k4 k5 k6), for wide-angle lenses whose distortion a
    /// polynomial in r^2 cannot follow to the image corners.
    pub candidates: Vec<LensModel>,
    /// Model used for the robust stage and data snooping; `None`: the candidate with the most
    /// parameters among those without the rational denominator (by default Brown
    /// K1..K3 + P + B, which contains opencv5 as B2 = 0, so it leaves no systematic residuals
    /// for either family); the rational model is nearly singular on an ordinary lens (at zero
    /// distortion d/dk4 = -d/dk1), so it cleans only when named here or the only kind offered.
    pub cleaning_model: Option<LensModel>,
    /// A priori standard deviation of observations without their own, pixels. `Some`: the
    /// sigmas are asserted and snooping is Baarda's test; `None`: 1 px is used as a relative
    /// weight and snooping is the tau test with the robust stage's sigma0.
    pub sigma_px: Option<f64>,
    /// Run the robust (IRLS) stage; off, snooping starts from the plain least-squares solution.
    pub robust: bool,
    /// Huber iterations after the first unweighted solution.
    pub huber_iterations: usize,
    /// Tukey biweight iterations after the Huber ones.
    pub tukey_iterations: usize,
    /// Run data snooping; off, no observation is rejected.
    pub snooping: bool,
    /// Significance level of the snooping test (chi-square, 2 dof): familywise over all the
    /// observations tested ([`PscOptions::familywise`]) or per observation.
    pub alpha: f64,
    /// `true`: `alpha` is the probability that a capture without gross errors loses any point,
    /// each point tested at alpha / n for n observations (Bonferroni; module header).
    /// `false`: each point is tested at `alpha` (Baarda's classic per-observation level).
    pub familywise: bool,
    /// Largest fraction of the observations snooping may reject before giving up with
    /// [`CalibError::TooManyOutliers`].
    pub max_rejected_fraction: f64,
    /// The information criterion and the significance level of the added terms
    /// ([`ModelRule`]; default AIC and |t| > 2).
    pub model_rule: ModelRule,
    /// Number of equal-count radial-distance bins of the radial residual test.
    pub radial_bins: usize,
    /// A bin mean beyond this many standard errors fails the radial test.
    pub radial_factor: f64,
    /// Estimate the target points jointly (a non-flat or imprecise board), in the Tukey
    /// iterations of the robust stage and again for the chosen model on the cleaned observations; snooping and the
    /// model trials hold the points at the robust stage's estimate. Datum (the minimal 7
    /// constraints of a similarity): the first point held in x, y, z, the point farthest from
    /// it in x, y, z (origin, direction and the nominal scale), and the point farthest from
    /// their line in z. Points seen in fewer than two images keep their nominal coordinates.
    pub estimate_target: bool,
    /// Test whether the board is warped ([`BoardWarp`], mrcal's parabolic sag) after the robust
    /// stage and, when the warp is significant at `alpha`, estimate it from there on (module
    /// header, "Board warp"). Not with `estimate_target`, whose free points hold any deformation.
    pub board_warp: bool,
    pub lm: LmOptions,
}

impl Default for PscOptions {
    fn default() -> Self {
        let brown = |radial, decentering, affinity| LensModel::Brown {
            radial,
            decentering,
            affinity,
        };
        let kb = |radial, decentering| LensModel::KannalaBrandt {
            radial,
            decentering,
        };
        let opencv = |k3, rational| {
            LensModel::OpenCv(OpenCvTerms {
                k3,
                rational,
                thin_prism: false,
                tilt: false,
            })
        };
        PscOptions {
            candidates: vec![
                brown(1, false, false),
                brown(2, false, false),
                brown(3, false, false),
                brown(2, true, false),
                brown(2, false, true),
                brown(3, true, false),
                brown(3, false, true),
                brown(2, true, true),
                brown(3, true, true),
                opencv(false, false),
                opencv(true, false),
                opencv(true, true),
                kb(1, false),
                kb(2, false),
                kb(3, false),
                LensModel::KB4,
                kb(4, true),
                kb(6, true),
                LensModel::DoubleSphere,
                LensModel::Eucm,
                LensModel::Mei,
            ],
            cleaning_model: None,
            sigma_px: None,
            robust: true,
            huber_iterations: 3,
            tukey_iterations: 3,
            snooping: true,
            alpha: 1e-3,
            familywise: true,
            max_rejected_fraction: 0.2,
            model_rule: ModelRule::default(),
            radial_bins: 10,
            radial_factor: 3.0,
            estimate_target: false,
            board_warp: true,
            lm: LmOptions {
                function_tolerance: PSC_FUNCTION_TOLERANCE,
                ..LmOptions::default()
            },
        }
    }
}

impl PscOptions {
    fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(CalibError::InvalidInput(format!("PscOptions: {what}")));
        if self.candidates.is_empty() {
            return bad("no candidate lens models");
        }
        for model in self.candidates.iter().chain(&self.cleaning_model) {
            crate::refine::check_adjustable(model)?;
        }
        if let Some(s) = self.sigma_px {
            if !(s.is_finite() && s > 0.0) {
                return bad("sigma_px must be positive");
            }
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return bad("alpha must be in (0, 1)");
        }
        if !(self.max_rejected_fraction >= 0.0 && self.max_rejected_fraction < 1.0) {
            return bad("max_rejected_fraction must be in [0, 1)");
        }
        if let Some(problem) = self.model_rule.problem() {
            return bad(&problem);
        }
        if self.radial_bins == 0 || !(self.radial_factor.is_finite() && self.radial_factor > 0.0) {
            return bad("radial_bins must be >= 1 and radial_factor positive");
        }
        Ok(())
    }
}

/// Which reference standard deviation the snooping test used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnoopingTest {
    /// Baarda's data snooping: the a priori sigmas (s0 = 1).
    Baarda,
    /// The tau-test variant: s0 = the robust stage's a posteriori sigma0.
    Tau,
}

/// An observation removed by data snooping.
#[derive(Clone, Debug, PartialEq)]
pub struct RejectedObservation {
    /// Image name and index in the observation set.
    pub image: String,
    pub image_index: usize,
    /// Target point id.
    pub id: u32,
    /// Observed - projected, pixels, at the adjustment that rejected it.
    pub residual_px: [f64; 2],
    /// Test statistic T = r^T Qvv^-1 r / s0^2 (chi-square, 2 dof).
    pub test_value: f64,
    /// 1-based snooping round (at most one rejection per image and round).
    pub round: usize,
}

/// One bin of the radial residual test.
#[derive(Clone, Debug, PartialEq)]
pub struct RadialBin {
    /// Radial distance range from the principal point, pixels.
    pub r_min_px: f64,
    pub r_max_px: f64,
    pub count: usize,
    /// Mean radial residual (observed - projected, positive outwards), pixels.
    pub mean_px: f64,
    /// Standard error of the mean, pixels.
    pub std_error_px: f64,
}

impl From<&RadialBin> for collinear_io::RadialBinRecord {
    fn from(b: &RadialBin) -> Self {
        collinear_io::RadialBinRecord {
            r_min_px: b.r_min_px,
            r_max_px: b.r_max_px,
            count: b.count,
            mean_px: b.mean_px,
            std_error_px: b.std_error_px,
        }
    }
}

impl RadialBin {
    /// |mean| / standard error (infinite for a non-zero mean with zero spread).
    pub fn ratio(&self) -> f64 {
        if self.std_error_px > 0.0 {
            self.mean_px.abs() / self.std_error_px
        } else if self.mean_px == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    }
}

/// Result of [`calibrate_psc`].
#[derive(Clone, Debug)]
pub struct PscCalibration {
    /// The chosen model adjusted on the cleaned observations.
    pub calibration: Calibration,
    /// Every candidate tried, in [`PscOptions::candidates`] order.
    pub model_table: Vec<ModelTrial>,
    /// Index of the chosen trial in `model_table`.
    pub chosen: usize,
    pub chosen_reason: String,
    /// Observations removed by snooping, in rejection order.
    pub rejected: Vec<RejectedObservation>,
    /// A posteriori sigma0 of the robust stage (relative to the a priori sigmas).
    pub robust_stage_sigma0: f64,
    pub snooping_test: SnoopingTest,
    /// Critical value of T used by snooping, -2 ln(alpha / n) ([`PscOptions::familywise`], n
    /// observations tested) or -2 ln(alpha).
    pub critical_value: f64,
    /// The cleaning model and its calibration after snooping.
    pub cleaning_model: LensModel,
    pub cleaned: Calibration,
    /// Observations used by the model trials (all that resolve against the target, minus the
    /// rejected).
    pub num_observations: usize,
    /// [`PscOptions::sigma_px`] of the run: the a priori sigma of observations without one.
    pub sigma_px: Option<f64>,
    /// With [`PscOptions::estimate_target`]: the target with its estimated points, the one
    /// `calibration` belongs to.
    pub target: Option<TargetField>,
    /// The board-warp test and decision (`None` when it was not made: a target estimated
    /// point by point, or one that is not a planar board). When the warp is kept,
    /// `calibration.board_warp` (and `cleaned.board_warp`) hold its final estimate.
    pub board_warp_test: Option<BoardWarpTest>,
    /// Whether Brown's shear B2 was held at 0 in the model trials (`None` when the cleaning
    /// model has no B2, so none was held): module header, "Shear".
    pub shear_test: Option<ShearTest>,
}

/// The test whether a planar board is warped ([`BoardWarp`]), made with the cleaning model
/// between the robust stage and snooping (module header, "Board warp").
#[derive(Clone, Debug, PartialEq)]
pub struct BoardWarpTest {
    /// The warp estimated with the cleaning model on the observations the robust stage kept.
    pub estimate: BoardWarpEstimate,
    /// The Wald statistic s^T C^-1 s of the two sags (chi-square, 2 dof, on a flat board).
    pub test_value: f64,
    /// -2 ln(alpha): the chi-square(2) quantile at [`PscOptions::alpha`].
    pub critical_value: f64,
    /// RMS displacement of the observations that the estimated warp makes, in units of the
    /// robust stage's sigma0 (a significant warp is estimated only from 1 on).
    pub effect_sigmas: f64,
    /// For a significant warp: whether the two halves of the images agree on it (`None` when
    /// the warp was not significant or a half could not be adjusted).
    pub halves: Option<WarpHalvesTest>,
    /// Whether the warp is significant and reproduced by both halves, and therefore estimated
    /// in the robust stage's Tukey iterations (again), snooping, every model trial and the
    /// result.
    pub kept: bool,
}

impl From<&BoardWarpEstimate> for collinear_io::SagEstimate {
    fn from(e: &BoardWarpEstimate) -> Self {
        collinear_io::SagEstimate {
            x_sag: e.warp.x_sag,
            y_sag: e.warp.y_sag,
            sigmas: e.sigmas,
            correlation: e.correlation,
        }
    }
}

impl BoardWarpTest {
    /// The result file's record of this test; `kept_estimate` is the calibration's own
    /// estimate when the warp was kept.
    pub fn to_record(
        &self,
        kept_estimate: Option<&BoardWarpEstimate>,
    ) -> collinear_io::BoardWarpRecord {
        collinear_io::BoardWarpRecord {
            tested: (&self.estimate).into(),
            test_value: self.test_value,
            critical_value: self.critical_value,
            effect_sigmas: self.effect_sigmas,
            halves: self
                .halves
                .as_ref()
                .map(|h| collinear_io::WarpHalvesRecord {
                    halves: [(&h.halves[0]).into(), (&h.halves[1]).into()],
                    test_value: h.test_value,
                    critical_value: h.critical_value,
                }),
            kept: self.kept,
            estimate: kept_estimate.filter(|_| self.kept).map(Into::into),
            centre: self.estimate.warp.centre,
            half_span: self.estimate.warp.half_span,
        }
    }

    /// Whether the warp was significant but the two halves of the images disagree on it: the
    /// board (or the corners) deviates from flat in a way the parabolic sag does not describe.
    pub fn not_reproduced(&self) -> bool {
        self.test_value > self.critical_value && !self.kept && self.halves.is_some()
    }

    /// Whether the warp was significant but moves the points by less than the noise.
    pub fn below_noise(&self) -> bool {
        self.test_value > self.critical_value && self.effect_sigmas < MIN_EFFECT_SIGMAS
    }

    /// The decision in words, with the estimate (`units`: the target's).
    pub fn describe(&self, units: &str) -> String {
        let w = &self.estimate;
        let decision = if self.kept {
            "estimated, the board is not flat"
        } else if self.below_noise() {
            "significant but smaller than the noise, so not estimated"
        } else if self.not_reproduced() {
            "significant but not reproduced by the two halves of the images, so not estimated"
        } else {
            "not significant, the board is taken as flat"
        };
        let halves = self.halves.map_or(String::new(), |h| {
            format!(
                "; halves x_sag {:.4} / {:.4}, y_sag {:.4} / {:.4} {units}, difference T = {:.1} {} {:.1}",
                h.halves[0].warp.x_sag,
                h.halves[1].warp.x_sag,
                h.halves[0].warp.y_sag,
                h.halves[1].warp.y_sag,
                h.test_value,
                if h.test_value <= h.critical_value { "<=" } else { ">" },
                h.critical_value
            )
        });
        format!(
            "{decision} (x_sag = {:.4} +- {:.4} {units}, y_sag = {:.4} +- {:.4} {units} along the target's +z, T = {:.1} {} chi-square(2) critical value {:.1}; it moves the points by {:.2} sigma rms{halves})",
            w.warp.x_sag,
            w.sigmas[0],
            w.warp.y_sag,
            w.sigmas[1],
            self.test_value,
            if self.test_value > self.critical_value { ">" } else { "<=" },
            self.critical_value,
            self.effect_sigmas,
        )
    }
}

/// Photogrammetric self-calibration of camera 0 of `observations` on the planar `target`:
/// robust stage, data snooping, model selection (see the module documentation).
pub fn calibrate_psc(
    observations: &ObservationSet,
    target: &TargetField,
    options: &PscOptions,
) -> Result<PscCalibration> {
    options.validate()?;
    let most_intrinsics = options.candidates.iter().map(LensModel::num_params).max();
    let target_unknowns = if options.estimate_target {
        3 * target.points.len()
    } else {
        2
    };
    check_adjustment_memory(
        observations,
        most_intrinsics.unwrap_or(0) + target_unknowns,
        &options.lm,
    )?;
    let base = with_explicit_sigmas(observations, options.sigma_px.unwrap_or(1.0));
    let starts = PlanarStarts::new(&base, target, 0)?;
    let (cleaning_model, stage) = match options.cleaning_model {
        Some(model) => (model, clean(&base, target, &starts, model, options)?),
        None => clean_by_ladder(&base, target, &starts, &options.candidates, options)?,
    };
    let (
        Cleaning {
            robust_sigma0,
            estimated_target,
            snooping_test,
            critical_value,
            cleaned_set,
            cleaned,
            rejected,
        },
        board_warp_test,
    ) = stage;
    let target = estimated_target.as_ref().unwrap_or(target);
    let lm = &options.lm;
    let num_observations = linearise(&cleaned_set, target, &cleaned, &[], 1.0, false)?
        .keys
        .len();

    // A fold inside the image disqualifies a candidate only when the cleaning model, the
    // most flexible fit, has none: then the data do not ask for it (module header).
    let fold_disqualifies = first_pixel_without_ray(&cleaned.camera).is_none();
    let shear_test = shear_test(&cleaned_set, target, &cleaned);
    let hold_shear = shear_test.is_some_and(|t| t.held);
    // The trials are independent adjustments from the same cleaned solution, and half of
    // psc's time (profiled): they run in parallel, in the candidates' order. Fisheye
    // candidates are adjusted only when no perspective one is acceptable (module header,
    // "Fisheye families").
    let trial = |i: usize| {
        let model = options.candidates[i];
        let twin = hold_shear
            .then(|| opencv_twin(&model, &options.candidates))
            .flatten();
        if let Some(twin) = twin {
            return (not_tried(model, twin), None);
        }
        let candidate = Candidate {
            model,
            previous: previous_candidate(&options.candidates[..i], &model),
            fold_disqualifies,
            hold_shear,
        };
        try_model(&cleaned_set, target, &cleaned, candidate, options)
    };
    let run = |perspective: bool| -> Vec<(usize, (ModelTrial, Option<Calibration>))> {
        (0..options.candidates.len())
            .filter(|&i| options.candidates[i].is_perspective() == perspective)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|i| (i, trial(i)))
            .collect()
    };
    let mut rows: Vec<(ModelTrial, Option<Calibration>)> = options
        .candidates
        .iter()
        .map(|&m| (ModelTrial::unadjusted(m, String::new()), None))
        .collect();
    for (i, row) in run(true) {
        rows[i] = row;
    }
    let (mut model_table, mut fits): (Vec<ModelTrial>, Vec<Option<Calibration>>) =
        rows.into_iter().unzip();
    let rational_ruled_out =
        reserve_rational_for_failed_polynomials(&mut model_table, fold_disqualifies);
    prefer_determined(&mut model_table);
    let accepted_perspective = model_table
        .iter()
        .find(|t| t.acceptable && t.model.is_perspective())
        .map(|t| t.model.name());
    let widest_deg = widest_observed_angle_deg(&cleaned.camera, &cleaned_set, target);
    match accepted_perspective {
        Some(name) if widest_deg <= WIDE_FIELD_DEG => {
            for t in model_table.iter_mut().filter(|t| !t.model.is_perspective()) {
                t.note = format!(
                    "not adjusted: {name}, a perspective model, passes every test and the observations reach only {widest_deg:.0} degrees off the axis (fisheye models are tried beyond {WIDE_FIELD_DEG})"
                );
            }
        }
        _ => {
            for (i, (trial, fit)) in run(false) {
                model_table[i] = trial;
                fits[i] = fit;
            }
        }
    }
    accept_determined_near_misses(&mut model_table, fold_disqualifies);
    prefer_determined(&mut model_table);
    prefer_perspective_on_a_tie(&mut model_table, options.model_rule.criterion);
    let (chosen, mut chosen_reason) =
        choose(&model_table, options, fold_disqualifies, rational_ruled_out)?;
    if let Some(test) = &board_warp_test {
        chosen_reason.push_str(&format!(". Board warp: {}", test.describe(&target.units)));
    }
    if let Some(test) = &shear_test {
        chosen_reason.push_str(&format!(". {}", test.describe()));
    }
    let mut calibration = fits
        .get_mut(chosen)
        .and_then(Option::take)
        .ok_or_else(|| CalibError::Undetermined("no candidate model could be adjusted".into()))?;
    let mut final_target = None;
    if options.estimate_target {
        let held = shear_index(&calibration.camera.model).filter(|_| hold_shear);
        let free: Vec<usize> = (0..calibration.camera.model.num_params())
            .filter(|&i| Some(i) != held)
            .collect();
        let fit = estimate_target(&cleaned_set, target, &calibration, &free, lm, true)?;
        calibration = fit.calibration;
        final_target = Some(fit.target);
    }
    Ok(PscCalibration {
        calibration,
        model_table,
        chosen,
        chosen_reason,
        rejected,
        robust_stage_sigma0: robust_sigma0,
        snooping_test,
        critical_value,
        cleaning_model,
        cleaned,
        num_observations,
        sigma_px: options.sigma_px,
        target: final_target,
        board_warp_test,
        shear_test,
    })
}

/// How far off the axis (degrees) the observations must reach for the fisheye candidates to
/// be adjusted beside an acceptable perspective one: beyond it tan(theta) outgrows theta by
/// over 20%, and a perspective polynomial that fits the observations to the noise may still
/// project several pixels off the lens (the sweep of examples/fov_sweep.rs: opencv5 chosen for
/// 110-120 degree fisheyes, 1.7-4.3 px from the truth over the observed pixels).
const WIDE_FIELD_DEG: f64 = 45.0;

/// The largest angle off the optical axis, degrees, of the rays `camera` gives the observed
/// pixels of `observations` (of target points); 0 when none has a ray.
fn widest_observed_angle_deg(
    camera: &Camera,
    observations: &ObservationSet,
    target: &TargetField,
) -> f64 {
    let ids: std::collections::HashSet<u32> = target.points.iter().map(|p| p.id).collect();
    observations
        .images
        .iter()
        .flat_map(|image| image.points.iter())
        .filter(|p| ids.contains(&p.id))
        .filter_map(|p| camera.unproject(&Vector2::new(p.u, p.v)).ok())
        .map(|ray| ray.angle(&Vector3::z()).to_degrees())
        .fold(0.0, f64::max)
}

/// The cleaning models tried in turn when none is named ([`PscOptions::cleaning_model`]): the
/// default (the largest perspective polynomial candidate), then the largest rational
/// candidate (a wide angle whose distortion no polynomial in r^2 follows to the corners), then
/// the largest fisheye candidate (a lens whose field of view no perspective model holds). The
/// first whose solution passes the radial test cleans; when none does, the one with the
/// smallest robust sigma0; a cleaning that fails (a perspective model cannot see a ray
/// beyond 90 degrees) is passed over, and the first error is returned when all fail.
fn clean_by_ladder(
    base: &ObservationSet,
    target: &TargetField,
    starts: &PlanarStarts,
    candidates: &[LensModel],
    options: &PscOptions,
) -> Result<(LensModel, (Cleaning, Option<BoardWarpTest>))> {
    let largest = |keep: &dyn Fn(&LensModel) -> bool| {
        candidates
            .iter()
            .copied()
            .filter(|m| keep(m))
            .max_by_key(LensModel::num_params)
    };
    let mut ladder: Vec<LensModel> = [
        default_cleaning_model(candidates),
        largest(&|m| is_rational(m)),
        largest(&|m| !m.is_perspective()),
    ]
    .into_iter()
    .flatten()
    .collect();
    ladder.dedup();
    let mut errors = Vec::new();
    let mut best: Option<(LensModel, (Cleaning, Option<BoardWarpTest>))> = None;
    for model in ladder {
        let stage = match clean(base, target, starts, model, options) {
            Ok(stage) => stage,
            Err(e) => {
                errors.push(e);
                continue;
            }
        };
        if passes_radial_test(&stage.0, target, options)? {
            return Ok((model, stage));
        }
        let better = best
            .as_ref()
            .is_none_or(|(_, b)| stage.0.robust_sigma0 < b.0.robust_sigma0);
        if better {
            best = Some((model, stage));
        }
    }
    match best {
        Some(best) => Ok(best),
        None => Err(ladder_error(errors)),
    }
}

/// The error of a ladder on which no cleaning model got through: a snooping verdict of too
/// many outliers when a rung reached it (a model that started and fitted; its verdict is the
/// data's), else the first rung's error (on a fisheye, a perspective rung may not even start).
fn ladder_error(mut errors: Vec<CalibError>) -> CalibError {
    if errors.is_empty() {
        return CalibError::InvalidInput("no candidate lens models".into());
    }
    let i = errors
        .iter()
        .position(|e| matches!(e, CalibError::TooManyOutliers { .. }))
        .unwrap_or(0);
    errors.swap_remove(i)
}

/// The outcome of the robust stage and data snooping with one cleaning model.
struct Cleaning {
    robust_sigma0: f64,
    /// With [`PscOptions::estimate_target`].
    estimated_target: Option<TargetField>,
    snooping_test: SnoopingTest,
    critical_value: f64,
    cleaned_set: ObservationSet,
    cleaned: Calibration,
    rejected: Vec<RejectedObservation>,
}

/// Stages 1 and 2 of the module header with `model`, with the board-warp decision between
/// them (module header, "Board warp"): the robust stage with the target as given, the warp's
/// test on the points it keeps and, when the warp is significant, the Tukey iterations again
/// with the warp estimated, then snooping (with the warp, when kept). Without a kept warp the
/// cleaning is exactly the flat one; the test fit is the only extra work.
fn clean(
    base: &ObservationSet,
    target: &TargetField,
    starts: &PlanarStarts,
    model: LensModel,
    options: &PscOptions,
) -> Result<(Cleaning, Option<BoardWarpTest>)> {
    let init = starts.start(model, &[])?;
    let all_free: Vec<usize> = (0..model.num_params()).collect();
    let start = refine_from(
        base,
        target,
        init.camera,
        &init.cam_from_target,
        &all_free,
        None,
        &options.lm,
    )?;
    let mut robust = robust_stage(base, target, start, options.huber_iterations, options)?;
    let span = if options.board_warp && !options.estimate_target {
        BoardWarp::flat_over(target)
    } else {
        None
    };
    // A warp fit that fails (a degenerate capture) leaves the board flat.
    let warp = span.and_then(|span| warp_test(base, target, &robust, span, options).ok());
    let board_warp_test = match warp {
        Some((test, fit)) => {
            if test.kept {
                // The fit is near the warped optimum with the gross errors out, so Tukey's
                // weights can be taken from it directly (Huber's convex start is not needed).
                robust = robust_stage(base, target, fit, 0, options)?;
            }
            Some(test)
        }
        None => None,
    };
    let estimated_target = robust.target.clone();
    let target = estimated_target.as_ref().unwrap_or(target);
    let (snooping_test, s0) = match options.sigma_px {
        Some(_) => (SnoopingTest::Baarda, 1.0),
        None => (SnoopingTest::Tau, robust.sigma0),
    };
    let num_tested = linearise(base, target, &robust.calibration, &[], 1.0, false)?
        .keys
        .len();
    let critical_value = snooping_critical_value(options, num_tested);
    let robust_sigma0 = robust.sigma0;
    let (cleaned_set, cleaned, rejected) = if options.snooping {
        snoop(
            base,
            target,
            robust.calibration,
            s0,
            critical_value,
            num_tested,
            options,
        )?
    } else {
        let c = refine(base, target, &robust.calibration, &all_free, &options.lm)?;
        (base.clone(), c, Vec::new())
    };
    let cleaning = Cleaning {
        robust_sigma0,
        estimated_target,
        snooping_test,
        critical_value,
        cleaned_set,
        cleaned,
        rejected,
    };
    Ok((cleaning, board_warp_test))
}

/// The warp's test on the robust stage: the cleaning model adjusted with the warp over `span`
/// on the points Tukey keeps (unweighted; keeping |r| < 5 s drops exp(-12.5) of a
/// chi-square(2)'s mass, so on a flat board the sags' Wald statistic is chi-square(2)), against
/// -2 ln(alpha); with that adjustment.
fn warp_test(
    base: &ObservationSet,
    target: &TargetField,
    robust: &RobustStage,
    span: BoardWarp,
    options: &PscOptions,
) -> Result<(BoardWarpTest, Calibration)> {
    let calibration = &robust.calibration;
    let lin = linearise(base, target, calibration, &[], 1.0, false)?;
    let lengths = point_lengths(&lin);
    let kept: Vec<bool> = match robust.scale {
        Some(s) => lengths.iter().map(|&l| l < TUKEY_C * s).collect(),
        None => lengths.iter().map(|l| l.is_finite()).collect(),
    };
    let mut set = base.clone();
    let dropped: std::collections::HashSet<_> = lin
        .keys
        .iter()
        .zip(&kept)
        .filter(|(_, k)| !**k)
        .map(|(key, _)| *key)
        .collect();
    for (image_index, image) in set.images.iter_mut().enumerate() {
        image
            .points
            .retain(|p| !dropped.contains(&(image_index, p.id)));
    }
    let free: Vec<usize> = (0..calibration.camera.model.num_params()).collect();
    let fit = refine_from(
        &set,
        target,
        calibration.camera.clone(),
        &calibration.cam_from_target,
        &free,
        Some(span),
        &options.lm,
    )?;
    let estimate = fit
        .board_warp
        .ok_or_else(|| CalibError::Undetermined("the board warp was not estimated".into()))?;
    let test_value = estimate.flatness_test_value();
    let critical_value = -2.0 * options.alpha.ln();
    let significant = test_value > critical_value;
    // A sag that moves the points by less than the noise (RMS, at the fitted camera and poses)
    // cannot be told apart from the noise in any one image; two such unknowns mostly trade with
    // the distortion terms. On OpenCV's real 9 x 6 sample boards a significant sag moved them
    // by 0.5-0.8 noise sigma and made the two halves' calibrations disagree twice as much; a
    // 1 mm sag of a 10 x 7 board at 0.3 px noise moves them by about 2 sigma.
    let effect_sigmas = warp_effect(&set, target, &fit) / robust.sigma0;
    let visible = effect_sigmas >= MIN_EFFECT_SIGMAS;
    // A significant sag must also be the same sag in two independent halves of the images; a
    // deformation the parabola does not describe (or a systematic error of the corners) gives
    // halves that disagree, and estimating it then trades with the focal length and the
    // distortion and makes the calibration worse, not better.
    let halves = if significant && visible {
        warp_halves_test(&set, target, &fit, span, options)
    } else {
        None
    };
    let test = BoardWarpTest {
        estimate,
        test_value,
        critical_value,
        effect_sigmas,
        halves,
        kept: significant && visible && halves.is_none_or(|h| h.test_value <= h.critical_value),
    };
    Ok((test, fit))
}

/// The warp estimated on the alternating halves of the posed images (as cross-validation splits
/// them), from the full set's solution `fit`, and the chi-square(2) test that both halves see one
/// warp, at 1 - `HALVES_CONFIDENCE`. `None` when a half cannot be adjusted (too few images).
fn warp_halves_test(
    set: &ObservationSet,
    target: &TargetField,
    fit: &Calibration,
    span: BoardWarp,
    options: &PscOptions,
) -> Option<WarpHalvesTest> {
    let posed: Vec<usize> = (0..set.images.len())
        .filter(|&i| fit.cam_from_target.get(i).is_some_and(|p| p.is_some()))
        .collect();
    let free: Vec<usize> = (0..fit.camera.model.num_params()).collect();
    let half = |parity: usize| -> Option<BoardWarpEstimate> {
        let chosen: Vec<usize> = posed
            .iter()
            .enumerate()
            .filter(|(rank, _)| rank % 2 == parity)
            .map(|(_, &i)| i)
            .collect();
        let mut subset = set.clone();
        subset.images = chosen.iter().map(|&i| set.images[i].clone()).collect();
        let poses: Vec<Option<Rigid3>> = chosen.iter().map(|&i| fit.cam_from_target[i]).collect();
        let start = fit.camera.clone();
        refine_from(
            &subset,
            target,
            start,
            &poses,
            &free,
            Some(span),
            &options.lm,
        )
        .ok()?
        .board_warp
    };
    let (a, b) = (half(0)?, half(1)?);
    Some(WarpHalvesTest {
        halves: [a, b],
        test_value: a.difference_test_value(&b),
        critical_value: -2.0 * (1.0 - HALVES_CONFIDENCE).ln(),
    })
}

/// RMS over the observations of `set` of the pixel displacement the fitted warp of `fit` makes
/// at fit's camera and poses, each in units of its a priori sigma.
fn warp_effect(set: &ObservationSet, target: &TargetField, fit: &Calibration) -> f64 {
    let Some(estimate) = fit.board_warp else {
        return 0.0;
    };
    let (mut sum, mut count) = (0.0, 0usize);
    for (image, pose) in set.images.iter().zip(&fit.cam_from_target) {
        let Some(pose) = pose else { continue };
        for p in &image.points {
            let Some(point) = target.point(p.id) else {
                continue;
            };
            let flat = Vector3::from(point.xyz);
            let warped = estimate.warp.apply(&flat);
            let (Ok(a), Ok(b)) = (
                fit.camera.project(&pose.apply(&flat)),
                fit.camera.project(&pose.apply(&warped)),
            ) else {
                continue;
            };
            let sigma = p.sigma_px.unwrap_or(1.0);
            sum += ((a - b) / sigma).norm_squared();
            count += 1;
        }
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64).sqrt()
    }
}

/// [`ShearTest`] of the cleaning solution `fit` on the posed observations of `set` of points
/// that `target` has.
fn shear_test(set: &ObservationSet, target: &TargetField, fit: &Calibration) -> Option<ShearTest> {
    let samples = set
        .images
        .iter()
        .zip(&fit.cam_from_target)
        .filter(|(_, pose)| pose.is_some())
        .flat_map(|(image, _)| image.points.iter())
        .filter(|p| target.point(p.id).is_some())
        .map(|p| (p.v, p.sigma_px.unwrap_or(1.0)));
    ShearTest::of(&fit.camera, samples, fit.sigma0)
}

/// Index of Brown's shear B2 among `model`'s parameters.
fn shear_index(model: &LensModel) -> Option<usize> {
    model.param_names().iter().position(|n| *n == "B2")
}

/// Confidence of the test that the two halves of the images see the same board warp: a true
/// sag is dropped with probability 1 - this.
const HALVES_CONFIDENCE: f64 = 0.99;

/// The warp of each half of the images and the test that they are one warp
/// ([`BoardWarpEstimate::difference_test_value`], chi-square with 2 dof).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WarpHalvesTest {
    pub halves: [BoardWarpEstimate; 2],
    pub test_value: f64,
    /// The chi-square(2) quantile at 99%.
    pub critical_value: f64,
}

/// The binned radial residual test of stage 3 on a cleaning solution.
fn passes_radial_test(
    stage: &Cleaning,
    target: &TargetField,
    options: &PscOptions,
) -> Result<bool> {
    let target = stage.estimated_target.as_ref().unwrap_or(target);
    let lin = linearise(&stage.cleaned_set, target, &stage.cleaned, &[], 1.0, false)?;
    Ok(radial_bins(&stage.cleaned, &lin, options.radial_bins)
        .iter()
        .all(|b| b.ratio() <= options.radial_factor))
}

/// A copy of the observations where every point carries its a priori sigma explicitly, so that
/// IRLS can scale it and snooping can drop points without changing anyone's weight.
fn with_explicit_sigmas(observations: &ObservationSet, default_sigma_px: f64) -> ObservationSet {
    let mut out = observations.clone();
    for image in &mut out.images {
        for p in &mut image.points {
            p.sigma_px = Some(p.sigma_px.unwrap_or(default_sigma_px));
        }
    }
    out
}

/// Unweighted (a priori sigmas) refinement with the intrinsics in `free` free, from `start`
/// (its board warp estimated again when it has one).
fn refine(
    observations: &ObservationSet,
    target: &TargetField,
    start: &Calibration,
    free: &[usize],
    lm: &LmOptions,
) -> Result<Calibration> {
    refine_from(
        observations,
        target,
        start.camera.clone(),
        &start.cam_from_target,
        free,
        start.board_warp.map(|e| e.warp),
        lm,
    )
}

/// Refinement of `camera` and `poses` with every intrinsic in `free` free and, when `warp` is
/// given, the board warp estimated from its sags.
fn refine_from(
    observations: &ObservationSet,
    target: &TargetField,
    camera: Camera,
    poses: &[Option<Rigid3>],
    free: &[usize],
    warp: Option<BoardWarp>,
    lm: &LmOptions,
) -> Result<Calibration> {
    let setup = RefineSetup {
        free_intrinsics: free.to_vec(),
        fx_from_fy: None,
        board_warp: warp,
        // Every point carries an explicit sigma (see `with_explicit_sigmas`).
        weighting: Weighting::PerObservation {
            default_sigma_px: 1.0,
        },
        lm,
    };
    Ok(refine_core(observations, target, camera, poses, &setup)?.calibration)
}

struct RobustStage {
    calibration: Calibration,
    sigma0: f64,
    /// The estimated target, with [`PscOptions::estimate_target`].
    target: Option<TargetField>,
    /// The robust scale s at the solution (`None` without the robust iterations): Tukey keeps
    /// the points with |r| < 5 s.
    scale: Option<f64>,
}

/// psc's Levenberg-Marquardt stops when a step lowers the cost by less than this fraction
/// (the generic 1e-12 costs one or two more iterations per adjustment, of dozens). With whitened
/// residuals the cost is about m / 2; a step that small, taken near Gauss-Newton (the damping
/// has shrunk by then), leaves the point about sqrt(1e-10 m) standard deviations from the
/// optimum (5e-4 for 2800 residuals, 3e-3 for 1e5) and an information criterion about 1e-10 m
/// from its value.
const PSC_FUNCTION_TOLERANCE: f64 = 1e-10;
/// Huber's and Tukey's thresholds on e = |r| / s (see the module header).
const HUBER_C: f64 = 2.5;
const TUKEY_C: f64 = 5.0;

/// Stage 1 from `start` (an unweighted solution of all of `base`, or one near the robust
/// optimum), with `huber_iterations` Huber steps before the Tukey ones; the board warp is
/// estimated throughout when `start` has one.
fn robust_stage(
    base: &ObservationSet,
    target: &TargetField,
    start: Calibration,
    huber_iterations: usize,
    options: &PscOptions,
) -> Result<RobustStage> {
    let free: Vec<usize> = (0..start.camera.model.num_params()).collect();
    let warp = start.board_warp;
    let mut calibration = start;
    let mut estimated: Option<TargetField> = None;
    // One refit of the (re)weighted observations, with the target points when asked for.
    // The Huber iterations keep the nominal points (a sag of a few tenths of a pixel is
    // harmless to them, and each target adjustment is costly); the Tukey ones estimate them.
    let refit = |set: &ObservationSet,
                 current: &TargetField,
                 start: &Calibration,
                 tukey: bool|
     -> Result<(Calibration, Option<TargetField>)> {
        if options.estimate_target && tukey {
            let fit = estimate_target(set, current, start, &free, &options.lm, false)?;
            Ok((fit.calibration, Some(fit.target)))
        } else {
            Ok((refine(set, current, start, &free, &options.lm)?, None))
        }
    };
    if options.estimate_target && !options.robust {
        (calibration, estimated) = refit(base, target, &calibration, true)?;
    }
    let warp_dof = if warp.is_some() { WARP_DOF } else { 0 };
    let n = free.len() + warp_dof + 6 * calibration.cam_from_target.iter().flatten().count();
    if options.robust {
        let schedule = std::iter::repeat_n(false, huber_iterations)
            .chain(std::iter::repeat_n(true, options.tukey_iterations));
        for tukey in schedule {
            let current = estimated.as_ref().unwrap_or(target);
            let lin = linearise(base, current, &calibration, &[], 1.0, false)?;
            let lengths = point_lengths(&lin);
            let s = robust_scale(&lengths, n)?;
            let weights: Vec<f64> = lengths
                .iter()
                .map(|&l| {
                    let e = l / s;
                    match (tukey, l.is_finite()) {
                        (_, false) => 0.0,
                        (false, true) if e <= HUBER_C => 1.0,
                        (false, true) => HUBER_C / e,
                        (true, true) if e < TUKEY_C => (1.0 - (e / TUKEY_C).powi(2)).powi(2),
                        (true, true) => 0.0,
                    }
                })
                .collect();
            let weighted = reweighted(base, &lin, &weights);
            let (c, t) = refit(&weighted, current, &calibration, tukey)?;
            calibration = c;
            if t.is_some() {
                estimated = t;
            }
        }
    }
    // sigma0 over the points Tukey keeps at the final solution (all when not robust).
    let current = estimated.as_ref().unwrap_or(target);
    let lin = linearise(base, current, &calibration, &[], 1.0, false)?;
    let lengths = point_lengths(&lin);
    let s = robust_scale(&lengths, n)?;
    let kept: Vec<f64> = lengths
        .iter()
        .copied()
        .filter(|&l| l.is_finite() && (!options.robust || l < TUKEY_C * s))
        .collect();
    let dof = (2 * kept.len()).saturating_sub(n);
    if dof == 0 {
        return Err(too_few_points(kept.len(), n));
    }
    let sigma0 = (kept.iter().map(|l| l * l).sum::<f64>() / dof as f64).sqrt();
    if !(sigma0.is_finite() && sigma0 > 0.0) {
        return Err(CalibError::Undetermined(
            "the residuals of the robust stage are zero or not finite: the observations are exact or corrupt".into(),
        ));
    }
    Ok(RobustStage {
        calibration,
        sigma0,
        target: estimated,
        scale: options.robust.then_some(s),
    })
}

fn too_few_points(points: usize, unknowns: usize) -> CalibError {
    CalibError::Undetermined(format!(
        "{points} usable points give {} residuals for {unknowns} unknowns; add images or points",
        2 * points
    ))
}

/// |r_k| of each point (normalised units; NaN where it does not project).
fn point_lengths(lin: &Linearisation) -> Vec<f64> {
    (0..lin.keys.len())
        .map(|k| Vector2::new(lin.residuals[2 * k], lin.residuals[2 * k + 1]).norm())
        .collect()
}

/// Median-based scale of normalised 2-D residual lengths, corrected for the fit's average
/// redundancy (module header).
fn robust_scale(lengths: &[f64], num_unknowns: usize) -> Result<f64> {
    let finite: Vec<f64> = lengths.iter().copied().filter(|l| l.is_finite()).collect();
    let m = 2 * finite.len();
    if m <= num_unknowns {
        return Err(too_few_points(finite.len(), num_unknowns));
    }
    rayleigh_scale(&finite, m, m - num_unknowns).ok_or_else(|| {
        CalibError::Undetermined(
            "the residuals are all zero: nothing to estimate a noise level from".into(),
        )
    })
}

/// `base` with each linearised point's sigma divided by sqrt(weight) (IRLS: the residual and
/// Jacobian rows scale by sqrt(w)). A zero weight becomes a tiny one so that the point stays in
/// the problem's bookkeeping without influencing it.
fn reweighted(base: &ObservationSet, lin: &Linearisation, weights: &[f64]) -> ObservationSet {
    let mut out = base.clone();
    let mut index = std::collections::HashMap::with_capacity(lin.keys.len());
    for (k, key) in lin.keys.iter().enumerate() {
        index.insert(*key, k);
    }
    for (image_index, image) in out.images.iter_mut().enumerate() {
        for p in &mut image.points {
            if let Some(&k) = index.get(&(image_index, p.id)) {
                let w = weights.get(k).copied().unwrap_or(1.0).max(1e-12);
                p.sigma_px = Some(lin.sigma_px[k] / w.sqrt());
            }
        }
    }
    out
}

/// The chi-square(2) critical value of the snooping test on `num_tested` observations: the
/// quantile -2 ln(alpha') at the per-point level alpha' = alpha / n (familywise) or alpha.
fn snooping_critical_value(options: &PscOptions, num_tested: usize) -> f64 {
    let per_point = if options.familywise {
        options.alpha / num_tested.max(1) as f64
    } else {
        options.alpha
    };
    -2.0 * per_point.ln()
}

/// Baarda's iterative data snooping (module header), one rejection per image and round.
fn snoop(
    base: &ObservationSet,
    target: &TargetField,
    start: Calibration,
    s0: f64,
    critical_value: f64,
    total: usize,
    options: &PscOptions,
) -> Result<(ObservationSet, Calibration, Vec<RejectedObservation>)> {
    let free: Vec<usize> = (0..start.camera.model.num_params()).collect();
    let mut working = base.clone();
    let max_rejections = (options.max_rejected_fraction * total as f64).floor() as usize;
    let mut calibration = start;
    let mut rejected: Vec<RejectedObservation> = Vec::new();
    for round in 1.. {
        calibration = refine(&working, target, &calibration, &free, &options.lm)?;
        let lin = linearise(&working, target, &calibration, &free, 1.0, true)?;
        let worst = worst_per_image(&lin, &test_values(&lin, s0)?, critical_value);
        if worst.is_empty() {
            break;
        }
        if rejected.len() + worst.len() > max_rejections {
            return Err(CalibError::TooManyOutliers {
                rejected: rejected.len() + worst.len(),
                total,
                hint: format!(
                    "more than {:.0}% of the observations fail the test: check the point ids against the target, the lens model, and the a priori sigma ({})",
                    100.0 * options.max_rejected_fraction,
                    match options.sigma_px {
                        Some(s) => format!("{s} px"),
                        None => "the tau test's robust estimate".into(),
                    }
                ),
            });
        }
        for (k, t) in worst {
            let (image_index, id) = lin.keys[k];
            let sigma = lin.sigma_px[k];
            rejected.push(RejectedObservation {
                image: working.images[image_index].name.clone(),
                image_index,
                id,
                residual_px: [
                    -lin.residuals[2 * k] * sigma,
                    -lin.residuals[2 * k + 1] * sigma,
                ],
                test_value: t,
                round,
            });
            // Ids are unique per image, so removing by id removes exactly this observation.
            working.images[image_index].points.retain(|p| p.id != id);
        }
    }
    Ok((working, calibration, rejected))
}

/// The observation with the largest T in each image, where that T exceeds the critical value,
/// in decreasing T. One per image: a gross error also inflates the other residuals of its image
/// (through the pose), which a second rejection in the same round could mistake for errors;
/// across images the coupling is only through the intrinsics and is weak, so the rounds, each
/// a full re-adjustment, are fewer without the test changing.
fn worst_per_image(
    lin: &Linearisation,
    tests: &[Option<f64>],
    critical_value: f64,
) -> Vec<(usize, f64)> {
    let mut per_image: std::collections::BTreeMap<usize, (usize, f64)> = Default::default();
    for (k, t) in tests.iter().enumerate() {
        let Some(t) = *t else { continue };
        if t <= critical_value {
            continue;
        }
        let image = lin.keys[k].0;
        let entry = per_image.entry(image).or_insert((k, t));
        if t > entry.1 {
            *entry = (k, t);
        }
    }
    let mut worst: Vec<(usize, f64)> = per_image.into_values().collect();
    worst.sort_by(|a, b| b.1.total_cmp(&a.1));
    worst
}

/// The snooping statistic T_k = r_k^T Qvv_k^-1 r_k / s0^2 of every point, with
/// Qvv_k = I - J_k N^-1 J_k^T; `None` for a point that cannot be tested.
///
/// Only the 2 x 2 diagonal blocks of Qvv are needed, and the two rows J_k of point k are
/// non-zero only on the intrinsics and that image's pose (the linearisation's arrow layout), so
/// each block needs only the intrinsics' and that pose's blocks of N^-1: neither N^-1 nor an
/// m x n product is formed.
fn test_values(lin: &Linearisation, s0: f64) -> Result<Vec<Option<f64>>> {
    let (Some(j), Some(layout)) = (lin.jacobian.as_ref(), lin.layout.as_ref()) else {
        return Err(CalibError::InvalidInput(
            "snooping needs the Jacobian of observations grouped by image".into(),
        ));
    };
    let inverse = layout
        .inverse_blocks(&layout.normal_matrix(j))
        .ok_or_else(|| {
            CalibError::Undetermined(
                "the normal matrix is singular during data snooping: too few points remain in some image"
                    .into(),
            )
        })?;
    let shared = layout.shared;
    Ok((0..lin.keys.len())
        .map(|k| {
            let (ru, rv) = (lin.residuals[2 * k], lin.residuals[2 * k + 1]);
            if !(ru.is_finite() && rv.is_finite()) {
                return None;
            }
            let pose = lin.pose[k];
            let j_shared = j.view((2 * k, 0), (2, shared));
            let j_pose = j.view(
                (2 * k, shared + layout.block_size * pose),
                (2, layout.block_size),
            );
            // H = J_k N^-1 J_k^T, with J_k = [J_shared J_pose].
            let cross = j_shared * &inverse.cross[pose] * j_pose.transpose();
            let h = j_shared * &inverse.shared * j_shared.transpose()
                + j_pose * &inverse.diagonal[pose] * j_pose.transpose()
                + &cross
                + cross.transpose();
            let h = Matrix2::new(h[(0, 0)], h[(0, 1)], h[(1, 0)], h[(1, 1)]);
            let q = Matrix2::identity() - h;
            // An observation with (almost) no redundancy cannot be checked by the others.
            if q.determinant() < 1e-8 {
                return None;
            }
            let q_inv = q.try_inverse()?;
            let r = Vector2::new(ru, rv);
            Some(r.dot(&(q_inv * r)) / (s0 * s0))
        })
        .collect())
}

/// The default cleaning model of [`PscOptions::cleaning_model`]: the perspective candidate with
/// the most parameters among those without OpenCV's rational denominator, or the largest of
/// all when there is none. On an ordinary lens the rational model is nearly singular (at zero
/// distortion d/dk4 = -d/dk1), which would leave the snooping test's Qvv to round-off.
fn default_cleaning_model(candidates: &[LensModel]) -> Option<LensModel> {
    candidates
        .iter()
        .copied()
        .filter(|m| !is_rational(m) && m.is_perspective())
        .max_by_key(LensModel::num_params)
        .or_else(|| candidates.iter().copied().max_by_key(LensModel::num_params))
}

/// Whether a model has OpenCV's rational denominator k4 k5 k6.
/// Whether two lens models belong to the same family (Brown, OpenCV, ...), whose members
/// nest, so that the terms one adds over the other are meaningful.
fn same_family(a: &LensModel, b: &LensModel) -> bool {
    std::mem::discriminant(a) == std::mem::discriminant(b)
}

/// The candidate `model`'s terms are listed against: the latest earlier one of its family
/// whose parameters it all has (brown-k3-p against brown-k2-p, not against brown-k2-b), else
/// the latest of its family.
fn previous_candidate(earlier: &[LensModel], model: &LensModel) -> Option<LensModel> {
    let names = model.param_names();
    let family = || {
        earlier
            .iter()
            .rev()
            .copied()
            .filter(|p| same_family(p, model))
    };
    family()
        .find(|p| p.param_names().iter().all(|n| names.contains(n)))
        .or_else(|| family().next())
}

/// The start of a trial of `model` from the cleaning camera: [`transfer`] within a
/// family and between perspective families (their parameters correspond by name), otherwise
/// `model` fitted to `from` at the observed pixels (a fisheye family from a perspective
/// cleaning, or the reverse, where same-named terms mean different things).
fn start_camera(
    set: &ObservationSet,
    target: &TargetField,
    cleaned: &Calibration,
    model: LensModel,
) -> Result<Camera> {
    let from = &cleaned.camera;
    if same_family(&from.model, &model) || (from.model.is_perspective() && model.is_perspective()) {
        return transfer(from, model);
    }
    let pixels = used_pixels(set, target, &cleaned.into());
    Ok(collinear_camera::fit::fit_model_at_pixels(
        from,
        model,
        &pixels,
        &[],
        WARM_START_ITERATIONS,
    )?
    .camera)
}

/// Iterations of a cross-family warm start's fit (the trial's adjustment goes on from it).
const WARM_START_ITERATIONS: usize = 100;

/// Starting camera of `model` from a calibration of another model: same-named parameters,
/// Brown's K_i for OpenCV's k_i and P1 = p2, P2 = p1, and the focal lengths through the affinity
/// fx = c (1 + B1), fy = c, back c = fy, B1 = fx / fy - 1 (the exact relations of
/// collinear-camera's convert module, which also holds when the source has terms the target
/// lacks: those are dropped, e.g. the shear B2, as the target cannot hold them); a focal length
/// with no counterpart is the mean focal length; everything else zero (and the radial terms
/// when the source is rational and the target is not).
fn transfer(from: &Camera, model: LensModel) -> Result<Camera> {
    let names = from.model.param_names();
    let get = |name: &str| {
        names
            .iter()
            .position(|n| *n == name)
            .and_then(|i| from.params.get(i).copied())
    };
    let focal_indices = from.model.focal_indices();
    let focal = focal_indices
        .iter()
        .filter_map(|&i| from.params.get(i))
        .sum::<f64>()
        / focal_indices.len().max(1) as f64;
    let alias = |name: &str| -> Option<&'static str> {
        Some(match name {
            "K1" => "k1",
            "K2" => "k2",
            "K3" => "k3",
            "k1" => "K1",
            "k2" => "K2",
            "k3" => "K3",
            "P1" => "p2",
            "P2" => "p1",
            "p1" => "P2",
            "p2" => "P1",
            _ => return None,
        })
    };
    let b1 = get("B1").unwrap_or(0.0);
    let params = model
        .param_names()
        .iter()
        .map(|&name| match name {
            "fx" => get("fx")
                .or_else(|| get("c").map(|c| c * (1.0 + b1)))
                .unwrap_or(focal),
            "fy" | "c" => get(name)
                .or_else(|| get(if name == "c" { "fy" } else { "c" }))
                .unwrap_or(focal),
            "B1" => get("B1")
                .or_else(|| Some(get("fx")? / get("fy")? - 1.0))
                .unwrap_or(0.0),
            // A rational model's numerator alone is no approximation of a polynomial radial
            // function (the denominator cancels much of it): such a target starts undistorted.
            "k1" | "k2" | "k3" | "K1" | "K2" | "K3"
                if is_rational(&from.model) && !is_rational(&model) =>
            {
                0.0
            }
            _ => get(name)
                .or_else(|| alias(name).and_then(get))
                .unwrap_or(0.0),
        })
        .collect();
    Ok(Camera::new(model, params, from.image_size)?)
}

/// The rational denominator's terms cannot be tested singly (module header), so its need is
/// shown by the polynomials: while some usable polynomial candidate (one-to-one where that is
/// required) passes the radial test, a rational candidate is not acceptable (AIC would
/// otherwise admit it on a normal lens, where it overfits the sensor corners: on OpenCV's
/// right stereo sample it could not even be determined from half of the images). Returns
/// whether rational candidates are ruled out.
fn reserve_rational_for_failed_polynomials(
    table: &mut [ModelTrial],
    fold_disqualifies: bool,
) -> bool {
    let polynomial_passes = table.iter().any(|t| {
        t.sigma0.is_some()
            && !is_rational(&t.model)
            && t.radial_test_passed
            && (t.one_to_one || !fold_disqualifies)
    });
    if polynomial_passes {
        for t in table.iter_mut().filter(|t| is_rational(&t.model)) {
            t.acceptable = false;
            t.note.push_str(
                "; not accepted: a polynomial model passes the radial test, so the rational denominator is not needed",
            );
        }
    }
    polynomial_passes
}

/// How much smaller (better) a fisheye candidate's criterion must be than the best acceptable
/// perspective one's to be chosen over it: the families do not nest, so their criteria differ
/// by chance by a few units when both hold the lens (on a simulated 80-degree brown-k2 lens
/// KB4 came out 0.4 below brown-k2), and a difference above 10 leaves the other model
/// "essentially no support" (Burnham and Anderson's rule for AIC differences). On the
/// 110-degree fisheyes of examples/fov_sweep.rs the fisheye families lead by 30 or more.
const FAMILY_MARGIN: f64 = 10.0;

/// A perspective model is exchanged by every format and extrapolates as a real rectilinear
/// lens does; a fisheye family is chosen over an acceptable perspective candidate only when
/// it is better by [`FAMILY_MARGIN`]. Marks the fisheye candidates not acceptable otherwise.
fn prefer_perspective_on_a_tie(table: &mut [ModelTrial], criterion: InformationCriterion) {
    let score = |t: &ModelTrial| criterion.of(t.aic, t.bic);
    let best = |perspective: bool| {
        table
            .iter()
            .filter(|t| t.acceptable && t.model.is_perspective() == perspective)
            .min_by(|a, b| score(a).total_cmp(&score(b)))
            .map(|t| (t.model.name(), score(t)))
    };
    let (Some((name, perspective)), Some((_, fisheye))) = (best(true), best(false)) else {
        return;
    };
    if fisheye > perspective - FAMILY_MARGIN {
        for t in table
            .iter_mut()
            .filter(|t| t.acceptable && !t.model.is_perspective())
        {
            t.acceptable = false;
            t.note.push_str(&format!(
                "; not accepted: {name}, a perspective model, passes every test and its {} is within {FAMILY_MARGIN} of the best fisheye model's",
                criterion.name()
            ));
        }
    }
}

/// Whether a trial's projection is determined over the image: its rms projection standard
/// deviation there is at most the verdict's precision limit.
fn determined(t: &ModelTrial) -> bool {
    t.image_sigma_px
        .is_some_and(|s| s <= MAX_PROJECTION_SIGMA_PX)
}

/// The largest |mean| of a trial's radial bins: the size of the systematic radial error its
/// radial test measures, pixels (0 without bins).
fn radial_bias_px(t: &ModelTrial) -> f64 {
    t.radial_bins
        .iter()
        .map(|b| b.mean_px.abs())
        .fold(0.0, f64::max)
}

/// The precision rule's first half (module header, "Precision"): when some acceptable
/// candidate's projection is determined over the image, the acceptable ones whose projection
/// is not are not accepted.
fn prefer_determined(table: &mut [ModelTrial]) {
    let Some(best) = table
        .iter()
        .find(|t| t.acceptable && determined(t))
        .map(|t| t.model.name())
    else {
        return;
    };
    for t in table.iter_mut().filter(|t| t.acceptable && !determined(t)) {
        t.acceptable = false;
        let sigma = t
            .image_sigma_px
            .map_or("unknown".to_string(), |s| format!("{s:.2} px"));
        t.note.push_str(&format!(
            "; not accepted: its projection is not determined over the image (rms sigma {sigma}, limit {MAX_PROJECTION_SIGMA_PX} px) and {best}'s is"
        ));
    }
}

/// The precision rule's second half, once every family has been adjusted: when no acceptable
/// candidate is determined over the image, a determined one that fails the radial test only,
/// by a radial bias smaller than the smallest projection sigma of the acceptable ones, is
/// accepted (its error is the smaller one); [`prefer_determined`] then rules out the others.
fn accept_determined_near_misses(table: &mut [ModelTrial], fold_disqualifies: bool) {
    if table.iter().any(|t| t.acceptable && determined(t)) {
        return;
    }
    let Some(undetermined_px) = table
        .iter()
        .filter(|t| t.acceptable)
        .map(|t| t.image_sigma_px.unwrap_or(f64::INFINITY))
        .min_by(f64::total_cmp)
    else {
        return;
    };
    for t in table.iter_mut().filter(|t| {
        t.sigma0.is_some()
            && !t.radial_test_passed
            && t.terms_significant
            && (t.one_to_one || !fold_disqualifies)
            && determined(t)
            && radial_bias_px(t) < undetermined_px
    }) {
        t.acceptable = true;
        t.note.push_str(&format!(
            "; accepted: its radial bias ({:.3} px) is smaller than the {undetermined_px:.2} px projection sigma over the image of the models that pass the radial test, which are not determined there",
            radial_bias_px(t)
        ));
    }
}

/// t of fx - fy for a model with both (OpenCV's pixel affinity, one parameter where Brown has
/// B1 B2, or B1 alone with the shear held): `(fx - fy) / sigma(fx - fy)` with the fit's covariance, as the term "fx-fy", so that
/// the affinity is tested in both families alike. Square pixels are Brown's candidates without
/// B; the rational model and the fisheye families are not tested on it (the rational model is
/// there for the radial function, and neither has a square-pixel candidate, so an
/// insignificant fx - fy would rule out the whole family rather than choose a smaller model).
fn aspect_t_value(fit: &Calibration) -> Option<(String, f64)> {
    let names = fit.camera.model.param_names();
    let fx = names.iter().position(|n| *n == "fx")?;
    let fy = names.iter().position(|n| *n == "fy")?;
    let (sx, sy) = (fit.param_sigmas[fx], fit.param_sigmas[fy]);
    let variance = sx * sx + sy * sy - 2.0 * fit.correlations[(fx, fy)] * sx * sy;
    let t = (fit.camera.params[fx] - fit.camera.params[fy]) / variance.max(0.0).sqrt();
    Some(("fx-fy".to_string(), if t.is_finite() { t } else { 0.0 }))
}

/// The OpenCV candidate among `candidates` that is exactly the Brown `model` with its shear
/// B2 held at 0: K1..K3 P1 P2 B1 are k1..k3 p2 p1 and fx / fy - 1 (collinear-camera's convert
/// module), so brown-k2-p-b is opencv4 and brown-k3-p-b opencv5.
fn opencv_twin(model: &LensModel, candidates: &[LensModel]) -> Option<LensModel> {
    let LensModel::Brown {
        radial,
        decentering: true,
        affinity: true,
    } = *model
    else {
        return None;
    };
    candidates.iter().copied().find(|c| {
        matches!(c, LensModel::OpenCv(t)
            if !t.rational && !t.thin_prism && !t.tilt && radial == if t.k3 { 3 } else { 2 })
    })
}

/// The table row of a candidate that was not adjusted because, with B2 held at 0, it is
/// `twin`.
fn not_tried(model: LensModel, twin: LensModel) -> ModelTrial {
    ModelTrial::unadjusted(
        model,
        format!("not adjusted: with B2 held at 0 it is {}", twin.name()),
    )
}

/// One model trial's model, the earlier candidate its added terms are counted against, and
/// whether a fold inside the image makes it unacceptable.
struct Candidate {
    model: LensModel,
    previous: Option<LensModel>,
    fold_disqualifies: bool,
    hold_shear: bool,
}

/// Adjusts one candidate on the cleaned observations and fills its row of the table.
fn try_model(
    cleaned_set: &ObservationSet,
    target: &TargetField,
    cleaned: &Calibration,
    candidate: Candidate,
    options: &PscOptions,
) -> (ModelTrial, Option<Calibration>) {
    let Candidate {
        model,
        previous,
        fold_disqualifies,
        hold_shear,
    } = candidate;
    let names = model.param_names();
    let held = shear_index(&model).filter(|_| hold_shear);
    let added_terms: Vec<String> = names
        .iter()
        .enumerate()
        .filter(|(i, n)| Some(*i) != held && previous.is_none_or(|p| !p.param_names().contains(n)))
        .map(|(_, n)| n)
        .map(|n| n.to_string())
        .collect();
    let mut trial = ModelTrial {
        added_terms,
        ..ModelTrial::unadjusted(model, String::new())
    };
    let free: Vec<usize> = (0..names.len()).filter(|&i| Some(i) != held).collect();
    let adjust = |mut camera: Camera| {
        if let Some(b2) = held {
            camera.params[b2] = 0.0;
        }
        refine_from(
            cleaned_set,
            target,
            camera,
            &cleaned.cam_from_target,
            &free,
            cleaned.board_warp.map(|e| e.warp),
            &options.lm,
        )
    };
    let fit = start_camera(cleaned_set, target, cleaned, model).and_then(adjust);
    let fit = match fit {
        Ok(f) => f,
        Err(e) => {
            trial.note = format!("adjustment failed: {e}");
            return (trial, None);
        }
    };
    let lin = match linearise(cleaned_set, target, &fit, &[], 1.0, false) {
        Ok(l) => l,
        Err(e) => {
            trial.note = format!("residuals failed: {e}");
            return (trial, None);
        }
    };
    let m = lin.residuals.len();
    let n = m - fit.redundancy;
    let rss = 2.0 * fit.final_cost;
    trial.aic = InformationCriterion::Aic.value(m, rss, n);
    trial.bic = InformationCriterion::Bic.value(m, rss, n);
    trial.sigma0 = Some(fit.sigma0);
    trial.redundancy = fit.redundancy;
    trial.rms_px = fit.rms_px;

    let extra: Vec<usize> = model
        .distortion_indices()
        .into_iter()
        .filter(|&i| Some(i) != held)
        .collect();
    trial.t_values = t_values(&fit.camera, &fit.param_sigmas, &extra)
        .into_iter()
        .chain(aspect_t_value(&fit).filter(|_| !is_rational(&model) && model.is_perspective()))
        .collect();
    // Correlations in the order of `t_values`; the fx-fy pseudo-term is a group of its own.
    let correlations =
        DMatrix::from_fn(trial.t_values.len(), trial.t_values.len(), |a, b| {
            match (extra.get(a), extra.get(b)) {
                (Some(&i), Some(&j)) => fit.correlations[(i, j)],
                _ => f64::from(u8::from(a == b)),
            }
        });
    let terms = TermTests::new(
        &trial.t_values,
        Some(&correlations),
        options.model_rule.t_critical,
        is_rational(&model),
    );
    trial.terms_significant = terms.significant;
    trial.max_correlation = strongest_correlation(&names, &fit.correlations);
    trial.radial_bins = radial_bins(&fit, &lin, options.radial_bins);
    let (radial_passed, radial_note) = radial_verdict(&trial.radial_bins, options.radial_factor);
    trial.radial_test_passed = radial_passed;
    let fold = first_pixel_without_ray(&fit.camera);
    trial.one_to_one = fold.is_none();
    let (cols, rows) = UNCERTAINTY_GRID;
    trial.image_sigma_px = calibration_uncertainty(&fit, cols, rows)
        .ok()
        .map(|map| map.rms_px)
        .filter(|s| s.is_finite());
    trial.acceptable = trial.radial_test_passed
        && trial.terms_significant
        && (trial.one_to_one || !fold_disqualifies);
    let notes = [
        held.map(|_| "B2 held at 0".to_string()),
        fold.map(|px| fold_note(&px)),
        Some(radial_note),
        Some(terms.note),
    ];
    trial.note = notes.into_iter().flatten().collect::<Vec<_>>().join("; ");
    (trial, Some(fit))
}

/// Radial components of the pixel residuals (observed - projected), in equal-count bins of
/// radial distance from the principal point.
fn radial_bins(fit: &Calibration, lin: &Linearisation, num_bins: usize) -> Vec<RadialBin> {
    let pp_indices = fit.camera.model.principal_point_indices();
    let pp = Vector2::new(
        fit.camera.params[pp_indices[0]],
        fit.camera.params[pp_indices[1]],
    );
    let samples = (0..lin.keys.len()).map(|k| {
        let residual =
            -Vector2::new(lin.residuals[2 * k], lin.residuals[2 * k + 1]) * lin.sigma_px[k];
        (lin.observed_px[k], residual)
    });
    radial_residual_bins(pp, samples, num_bins)
}

/// The binned radial residual test's bins (paper 001): the radial component (positive
/// outwards from `principal_point`) of each residual `observed - projected` (pixels, origin at
/// the centre of the top-left pixel), in `num_bins` bins of equal count by radial distance,
/// with each bin's mean and its standard error. A lens model that is too small leaves a
/// systematic radial pattern: a bin mean of several standard errors. Empty when there are
/// fewer than 2 samples per bin; non-finite residuals and points at the principal point are
/// left out.
pub fn radial_residual_bins(
    principal_point: Vector2<f64>,
    samples: impl IntoIterator<Item = (Vector2<f64>, Vector2<f64>)>,
    num_bins: usize,
) -> Vec<RadialBin> {
    let mut samples: Vec<(f64, f64)> = samples
        .into_iter()
        .filter_map(|(observed, v)| {
            let d = observed - principal_point;
            let rho = d.norm();
            (v.x.is_finite() && v.y.is_finite() && rho > 1e-9).then(|| (rho, v.dot(&d) / rho))
        })
        .collect();
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    let per_bin = samples.len() / num_bins.max(1);
    if per_bin < 2 {
        return Vec::new();
    }
    (0..num_bins)
        .map(|b| {
            let end = if b + 1 == num_bins {
                samples.len()
            } else {
                (b + 1) * per_bin
            };
            let bin = &samples[b * per_bin..end];
            let count = bin.len() as f64;
            let mean = bin.iter().map(|s| s.1).sum::<f64>() / count;
            let var = bin.iter().map(|s| (s.1 - mean).powi(2)).sum::<f64>() / (count - 1.0);
            RadialBin {
                r_min_px: bin.first().map_or(0.0, |s| s.0),
                r_max_px: bin.last().map_or(0.0, |s| s.0),
                count: bin.len(),
                mean_px: mean,
                std_error_px: (var / count).sqrt(),
            }
        })
        .collect()
}

/// The selection rule of the module header, and the reason in words.
fn choose(
    table: &[ModelTrial],
    options: &PscOptions,
    fold_disqualifies: bool,
    rational_ruled_out: bool,
) -> Result<(usize, String)> {
    let criterion = options.model_rule.criterion;
    let score = |t: &ModelTrial| criterion.of(t.aic, t.bic);
    let others = |chosen: usize| {
        table
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != chosen)
            .map(|(_, t)| format!("{} ({})", t.model.name(), t.note))
            .collect::<Vec<_>>()
            .join("; ")
    };
    // A model that folds over inside the image where the cleaning model does not, or a ruled-out
    // rational one, is the last resort even when nothing is acceptable.
    let usable = |t: &ModelTrial| {
        (t.one_to_one || !fold_disqualifies) && !(rational_ruled_out && is_rational(&t.model))
    };
    let pick = pick_candidate(
        table,
        |t| t.sigma0.is_some(),
        score,
        |t| t.acceptable,
        usable,
    );
    if let Some(Pick::Acceptable(i)) = pick {
        let t = &table[i];
        return Ok((
            i,
            format!(
                "{}: smallest {} ({:.1}) among the models that {}pass the binned radial residual test (|bin mean| <= {} SE) and whose every additional-parameter group is significant (|t| > {}); {}. Others: {}",
                t.model.name(),
                criterion.name(),
                score(t),
                if fold_disqualifies {
                    "are one-to-one over the image, "
                } else {
                    ""
                },
                options.radial_factor,
                options.model_rule.t_critical,
                t.note,
                others(i)
            ),
        ));
    }
    let Some(Pick::Fallback(i)) = pick else {
        return Err(CalibError::Undetermined(format!(
            "no candidate model could be adjusted: {}",
            table
                .iter()
                .map(|t| format!("{}: {}", t.model.name(), t.note))
                .collect::<Vec<_>>()
                .join("; ")
        )));
    };
    let t = &table[i];
    Ok((
        i,
        format!(
            "{}: NO candidate passes the radial and significance tests together (and is one-to-one where that is required), so the smallest {} ({:.1}) was taken; {}. Others: {}",
            t.model.name(),
            criterion.name(),
            score(t),
            t.note,
            others(i)
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_square_2_critical_value_is_closed_form() {
        // P(chi2_2 > c) = exp(-c / 2).
        let c: f64 = -2.0 * 1e-3f64.ln();
        assert!((c - 13.8155).abs() < 1e-3);
        assert!(((-c / 2.0).exp() - 1e-3).abs() < 1e-15);
    }

    #[test]
    fn familywise_critical_value_splits_alpha_over_the_observations() {
        let mut options = PscOptions {
            alpha: 1e-3,
            ..PscOptions::default()
        };
        assert!(options.familywise);
        let n = 1400;
        let c = snooping_critical_value(&options, n);
        // n P(chi2_2 > c) = alpha: the expected number of false rejections among n good points.
        assert!((n as f64 * (-c / 2.0).exp() - 1e-3).abs() < 1e-15);
        assert!((c - 28.31).abs() < 0.01, "{c}");
        options.familywise = false;
        assert!((snooping_critical_value(&options, n) - 13.8155).abs() < 1e-3);
    }

    #[test]
    fn robust_scale_of_rayleigh_median_is_sigma() {
        // A length equal to the Rayleigh median everywhere gives s = 1 before the redundancy
        // correction (n = 0).
        let l = vec![(2.0 * std::f64::consts::LN_2).sqrt(); 11];
        assert!((robust_scale(&l, 0).unwrap() - 1.0).abs() < 1e-12);
        assert!(robust_scale(&[0.0; 4], 0).is_err());
        assert!(robust_scale(&[1.0; 2], 4).is_err());
    }

    /// Where the target model contains the source (B2 = 0), `transfer` is collinear-camera's
    /// exact conversion, both ways; the shear B2 is dropped going to OpenCV.
    #[test]
    fn transfer_across_families_is_the_exact_conversion() {
        use collinear_camera::convert::{brown_to_opencv, opencv_to_brown};
        let size = collinear_camera::ImageSize {
            width: 1280,
            height: 960,
        };
        let full = LensModel::Brown {
            radial: 3,
            decentering: true,
            affinity: true,
        };
        let params = vec![
            760.0, 652.0, 471.0, -0.2, 0.06, -0.02, 1.2e-3, -8e-4, 2e-3, 0.0,
        ];
        let brown = Camera::new(full, params, size).unwrap();
        let exact = brown_to_opencv(&brown).unwrap();
        let moved = transfer(&brown, exact.model).unwrap();
        assert_eq!(moved.model, exact.model);
        for (a, b) in moved.params.iter().zip(&exact.params) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
        let back = transfer(&exact, full).unwrap();
        let exact_back = opencv_to_brown(&exact).unwrap();
        for (a, b) in back.params.iter().zip(&exact_back.params) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
        let mut sheared = brown.clone();
        sheared.params[9] = 1e-3;
        assert!(brown_to_opencv(&sheared).is_err());
        let dropped = transfer(&sheared, exact.model).unwrap();
        assert_eq!(dropped.params, moved.params);
    }

    #[test]
    fn terms_are_listed_against_a_contained_candidate() {
        let c = PscOptions::default().candidates;
        let name = |m: Option<LensModel>| m.map(|m| m.name());
        // brown-k3-p (index 5) follows brown-k2-b, which it does not contain.
        assert_eq!(c[5].name(), "brown-k3-p");
        assert_eq!(
            name(previous_candidate(&c[..5], &c[5])),
            Some("brown-k2-p".into())
        );
        assert_eq!(
            name(previous_candidate(&c[..6], &c[6])),
            Some("brown-k2-b".into())
        );
        // brown-k2-p-b (7) contains both brown-k2-p and brown-k2-b: the latest is taken.
        assert_eq!(c[7].name(), "brown-k2-p-b");
        assert_eq!(
            name(previous_candidate(&c[..7], &c[7])),
            Some("brown-k2-b".into())
        );
        // opencv4 (9), the first of its family.
        assert_eq!(name(previous_candidate(&c[..9], &c[9])), None);
    }

    #[test]
    fn same_family_compares_the_variant_only() {
        let brown = LensModel::Brown {
            radial: 1,
            decentering: false,
            affinity: false,
        };
        let opencv = PscOptions::default().candidates[10];
        assert!(matches!(opencv, LensModel::OpenCv(_)));
        assert!(same_family(&brown, &PscOptions::default().candidates[7]));
        assert!(!same_family(&brown, &opencv));
    }

    #[test]
    fn a_ladder_that_fails_reports_the_snooping_verdict_before_a_start_failure() {
        let start = || CalibError::Undetermined("non-finite value at the initial point".into());
        let outliers = || CalibError::TooManyOutliers {
            rejected: 171,
            total: 840,
            hint: String::new(),
        };
        let chosen = ladder_error(vec![start(), outliers(), start()]);
        assert!(matches!(
            chosen,
            CalibError::TooManyOutliers { rejected: 171, .. }
        ));
        assert!(matches!(
            ladder_error(vec![start()]),
            CalibError::Undetermined(_)
        ));
        assert!(matches!(ladder_error(vec![]), CalibError::InvalidInput(_)));
    }

    fn trial(name: &str, image_sigma_px: Option<f64>, acceptable: bool) -> ModelTrial {
        let model = LensModel::from_name(name).expect("a model name");
        ModelTrial {
            image_sigma_px,
            acceptable,
            ..ModelTrial::unadjusted(model, String::new())
        }
    }

    #[test]
    fn an_undetermined_candidate_loses_only_to_a_determined_acceptable_one() {
        let limit = MAX_PROJECTION_SIGMA_PX;
        let mut table = vec![
            trial("opencv8", Some(3.0 * limit), true),
            trial("kb-k1", Some(0.1 * limit), true),
            trial("mei", None, true),
            trial("brown-k3", Some(0.1 * limit), false),
        ];
        prefer_determined(&mut table);
        let acceptable: Vec<bool> = table.iter().map(|t| t.acceptable).collect();
        assert_eq!(acceptable, [false, true, false, false]);
        assert!(table[0].note.contains("kb-k1's is"), "{}", table[0].note);

        // No acceptable candidate is determined (a capture that leaves the corners unknown):
        // the criterion alone decides, as before.
        let mut table = vec![
            trial("opencv8", Some(3.0 * limit), true),
            trial("kb-k1", Some(1.5 * limit), true),
            trial("brown-k3", Some(0.1 * limit), false),
        ];
        prefer_determined(&mut table);
        assert!(table[0].acceptable && table[1].acceptable && !table[2].acceptable);
    }

    fn near_miss(name: &str, image_sigma_px: f64, bias_px: f64) -> ModelTrial {
        ModelTrial {
            sigma0: Some(1.0),
            terms_significant: true,
            one_to_one: true,
            radial_bins: vec![RadialBin {
                r_min_px: 0.0,
                r_max_px: 50.0,
                count: 100,
                mean_px: -bias_px,
                std_error_px: bias_px / 4.0,
            }],
            ..trial(name, Some(image_sigma_px), false)
        }
    }

    #[test]
    fn a_determined_near_miss_replaces_undetermined_acceptable_models_only() {
        let limit = MAX_PROJECTION_SIGMA_PX;
        // The sourishg half of the module header: opencv8 alone passes, at 4 x the limit; the
        // fisheye families fail the radial test by hundredths of a pixel.
        let mut table = vec![
            trial("opencv8", Some(4.0 * limit), true),
            near_miss("kb-k1", 0.2 * limit, 0.05),
            near_miss("kb-k6-p", 30.0 * limit, 0.03),
            near_miss("mei", 0.3 * limit, 5.0 * limit),
        ];
        table[0].sigma0 = Some(1.0);
        accept_determined_near_misses(&mut table, true);
        prefer_determined(&mut table);
        let acceptable: Vec<bool> = table.iter().map(|t| t.acceptable).collect();
        assert_eq!(acceptable, [false, true, false, false]);
        assert!(
            table[1].note.contains("radial bias (0.050 px)"),
            "{}",
            table[1].note
        );

        // A fold rules a near miss out where folds disqualify.
        let mut folded = vec![
            trial("opencv8", Some(4.0 * limit), true),
            ModelTrial {
                one_to_one: false,
                ..near_miss("kb-k1", 0.2 * limit, 0.05)
            },
        ];
        accept_determined_near_misses(&mut folded, true);
        assert!(folded[0].acceptable && !folded[1].acceptable);

        // With a determined acceptable model nothing is promoted.
        let mut settled = vec![
            trial("kb-k3", Some(0.2 * limit), true),
            near_miss("kb-k1", 0.1 * limit, 0.01),
        ];
        accept_determined_near_misses(&mut settled, true);
        assert!(settled[0].acceptable && !settled[1].acceptable);
    }
}
