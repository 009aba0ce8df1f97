//! The rule that ranks candidate lens models, shared by psc (planar targets) and the network
//! route (3D fields): which information criterion, which significance level for the added
//! terms, and the check that a model is one-to-one over the image.
//!
//! Both criteria are the Gaussian log-likelihood with the variance factor estimated,
//! `m ln(r^T r / m)`, plus a penalty per unknown (`m` residual components, `n` unknowns):
//! AIC `2 n`, BIC `n ln m`. For nested models that differ by one parameter with true
//! noncentrality `delta` (its expected |t|), leaving the parameter out biases the projection by
//! `delta^2` in units of the parameter's own variance contribution, and keeping it costs that
//! variance once: leaving it out pays only while `|delta| < 1`. BIC's penalty (`ln m`, about 8
//! for a few thousand corners) drops terms up to |t| ~ 2.8, so a real but small term (a k3 of
//! -0.005 measured at |t| = 2.5) is dropped most of the time, at a projection error several
//! times its variance. AIC keeps terms from |t| ~ 1.4: it estimates the prediction error, which
//! is what a calibration is for. The t-test at `t_critical` (default 2, the 95% two-sided
//! level) then keeps a term that is indistinguishable from zero out of the chosen model.

use collinear_camera::{Camera, LensModel};
use collinear_geom::distribution::{chi2_quantile, chi2_sf};
use nalgebra::{DMatrix, DVector, Vector2};

use crate::psc::RadialBin;

/// The information criterion that ranks the acceptable candidates (module header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InformationCriterion {
    /// Akaike: `m ln(r^T r / m) + 2 n` (the default; prediction error).
    Aic,
    /// Schwarz: `m ln(r^T r / m) + n ln m` (consistent: the true model as m grows).
    Bic,
}

impl InformationCriterion {
    /// "AIC" or "BIC".
    pub fn name(self) -> &'static str {
        match self {
            InformationCriterion::Aic => "AIC",
            InformationCriterion::Bic => "BIC",
        }
    }

    /// Parses "aic" or "bic" (any case).
    pub fn from_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "aic" => Some(InformationCriterion::Aic),
            "bic" => Some(InformationCriterion::Bic),
            _ => None,
        }
    }

    /// This criterion's value of a trial that has both recorded.
    pub fn of(self, aic: f64, bic: f64) -> f64 {
        match self {
            InformationCriterion::Aic => aic,
            InformationCriterion::Bic => bic,
        }
    }

    /// The criterion of a fit with `num_residuals` residual components, weighted sum of
    /// squares `rss` and `num_unknowns` unknowns; infinite when it is undefined (no residuals
    /// or a zero sum of squares). Smaller is better.
    pub fn value(self, num_residuals: usize, rss: f64, num_unknowns: usize) -> f64 {
        let (m, n) = (num_residuals as f64, num_unknowns as f64);
        if !(m > 0.0 && rss > 0.0 && rss.is_finite()) {
            return f64::INFINITY;
        }
        let penalty = match self {
            InformationCriterion::Aic => 2.0,
            InformationCriterion::Bic => m.ln(),
        };
        m * (rss / m).ln() + n * penalty
    }
}

/// How the candidates are judged: a candidate is acceptable when every group of its additional
/// parameters is significant ([`group_significance`] > `t_critical`), it passes the binned radial residual test, and its
/// model is one-to-one over the image; among those, the smallest `criterion` wins.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelRule {
    pub criterion: InformationCriterion,
    /// |t| = |value / sigma| above which an additional parameter is significant; a group of
    /// several, when its Wald statistic has the p-value of a single parameter at this |t|
    /// ([`group_significance`]).
    pub t_critical: f64,
}

impl Default for ModelRule {
    fn default() -> Self {
        ModelRule {
            criterion: InformationCriterion::Aic,
            t_critical: 2.0,
        }
    }
}

impl ModelRule {
    /// `None` when the rule is usable, else what is wrong with it.
    pub fn problem(&self) -> Option<String> {
        (!(self.t_critical.is_finite() && self.t_critical > 0.0))
            .then(|| format!("t_critical = {} must be finite and > 0", self.t_critical))
    }
}

/// The rule's pick among candidates (see [`pick_candidate`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pick {
    /// The acceptable candidate with the smallest criterion.
    Acceptable(usize),
    /// No candidate is acceptable: the smallest criterion among the usable ones, or among all
    /// adjusted ones when none is usable.
    Fallback(usize),
}

/// One candidate model's adjustment and tests, a row of the table of models tried (psc's and
/// the network route's).
#[derive(Clone, Debug)]
pub struct ModelTrial {
    pub model: LensModel,
    /// Number of intrinsic parameters.
    pub num_intrinsics: usize,
    /// `None` when the adjustment failed (then `note` says why and the rest is empty).
    pub sigma0: Option<f64>,
    pub redundancy: usize,
    pub rms_px: f64,
    /// m ln(r^T r / m) + 2 n (see the module header); smaller is better.
    pub aic: f64,
    /// m ln(r^T r / m) + n ln m; smaller is better.
    pub bic: f64,
    /// (name, value / sigma) of every additional parameter (beyond focal length and principal
    /// point), model order, then "fx-fy" for a model with fx and fy (the pixel affinity).
    pub t_values: Vec<(String, f64)>,
    /// Parameters not in the previous candidate of its family (psc; empty in the network
    /// route).
    pub added_terms: Vec<String>,
    /// Whether every group of additional parameters is significant.
    pub terms_significant: bool,
    /// Largest |correlation| between two intrinsics: (name, name, rho).
    pub max_correlation: Option<(String, String, f64)>,
    pub radial_bins: Vec<RadialBin>,
    pub radial_test_passed: bool,
    /// Every pixel of the image has a ray ([`first_pixel_without_ray`]): the distortion does
    /// not fold over inside the image.
    pub one_to_one: bool,
    /// RMS over the image of the projection's standard deviation from the fit's own covariance
    /// (rotation-compensated, [`crate::uncertainty::UNCERTAINTY_GRID`]); `None` where it was not
    /// computed (the network route) or the grid could not be linearised.
    pub image_sigma_px: Option<f64>,
    /// Passes the radial test, all its term groups are significant, and it is one-to-one or
    /// the most flexible fit is not either (`calibrate_psc`'s module header).
    pub acceptable: bool,
    /// Why it is (not) acceptable, in words.
    pub note: String,
}

impl ModelTrial {
    /// The row of `model` before (or without) its adjustment: no sigma0, infinite criteria,
    /// nothing passed, and `note`.
    pub fn unadjusted(model: LensModel, note: String) -> ModelTrial {
        ModelTrial {
            model,
            num_intrinsics: model.num_params(),
            sigma0: None,
            redundancy: 0,
            rms_px: 0.0,
            aic: f64::INFINITY,
            bic: f64::INFINITY,
            t_values: Vec::new(),
            added_terms: Vec::new(),
            terms_significant: false,
            max_correlation: None,
            radial_bins: Vec::new(),
            radial_test_passed: false,
            one_to_one: false,
            image_sigma_px: None,
            acceptable: false,
            note,
        }
    }

    /// The value of `criterion` (smaller is better).
    pub fn score(&self, criterion: InformationCriterion) -> f64 {
        criterion.of(self.aic, self.bic)
    }

    /// The row as the result file records it; `chosen` marks the chosen model.
    pub fn to_record(&self, chosen: bool) -> collinear_io::ModelTrialRecord {
        collinear_io::ModelTrialRecord {
            model: self.model.name(),
            num_intrinsics: self.num_intrinsics,
            sigma0: self.sigma0,
            rms_px: self.rms_px,
            aic: self.aic,
            bic: self.bic,
            radial_test_passed: self.radial_test_passed,
            terms_significant: self.terms_significant,
            one_to_one: Some(self.one_to_one),
            acceptable: Some(self.acceptable),
            image_sigma_px: self.image_sigma_px,
            max_correlation: self.max_correlation.clone(),
            radial_bins: self
                .radial_bins
                .iter()
                .map(collinear_io::RadialBinRecord::from)
                .collect(),
            chosen,
            note: self.note.clone(),
        }
    }
}

/// The smallest RMS displacement of the observations, in units of the noise (a fit's sigma0
/// times each observation's a priori sigma), for which a deformation that no exchange format
/// holds is estimated: a significant board warp (`calibrate_psc`'s module header, "Board
/// warp") and Brown's shear B2 ([`ShearTest`]).
pub const MIN_EFFECT_SIGMAS: f64 = 1.0;

/// Whether the model trials estimate Brown's shear B2 (`calibrate_psc`'s module header,
/// "Shear"), decided on a fit with the model that contains every candidate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShearTest {
    /// RMS over the observations of the displacement the fit's B2 makes (against B2 = 0 at the
    /// same camera and poses), in units of the noise: sigma0 times each a priori sigma.
    pub effect_sigmas: f64,
    /// B2 is held at 0 in every trial: its effect is below [`MIN_EFFECT_SIGMAS`].
    pub held: bool,
}

impl ShearTest {
    /// The test of `camera`'s B2 on observations given as (v, a priori sigma), both in pixels,
    /// with the fit's a posteriori `sigma0`; `None` for a model without B2 or no observations.
    ///
    /// Brown's projection is u = cx + c (1 + B1) xd + c B2 yd, v = cy + c yd, so B2 moves a
    /// projection by exactly B2 (v - cy) along u; the observed v stands for the projected one
    /// (they differ by a residual, times B2 ~ 1e-3).
    pub fn of(
        camera: &Camera,
        observations: impl IntoIterator<Item = (f64, f64)>,
        sigma0: f64,
    ) -> Option<ShearTest> {
        let names = camera.model.param_names();
        let b2 = camera.params[names.iter().position(|n| *n == "B2")?];
        let cy = camera.params[camera.model.principal_point_indices()[1]];
        let (mut sum, mut count) = (0.0, 0usize);
        for (v, sigma) in observations {
            sum += (b2 * (v - cy) / sigma).powi(2);
            count += 1;
        }
        if count == 0 {
            return None;
        }
        let effect_sigmas = (sum / count as f64).sqrt() / sigma0;
        Some(ShearTest {
            effect_sigmas,
            // 0 / 0 (no shear, sigma0 = 0) holds it.
            held: effect_sigmas.is_nan() || effect_sigmas < MIN_EFFECT_SIGMAS,
        })
    }

    /// One sentence for the model-choice text.
    pub fn describe(&self) -> String {
        if self.held {
            format!(
                "Brown's shear B2 held at 0 in every candidate: the fit with the largest model moves the observations by {:.2} noise sigma with it (RMS), below {MIN_EFFECT_SIGMAS}",
                self.effect_sigmas
            )
        } else {
            format!(
                "Brown's shear B2 estimated: the fit with the largest model moves the observations by {:.2} noise sigma with it (RMS)",
                self.effect_sigmas
            )
        }
    }
}

/// The rule's pick shared by psc and the network route: the smallest `score` among the
/// `adjusted` candidates that are `acceptable`; when none is, the smallest among those that are
/// `usable`, then among all adjusted ones. `None` when no candidate was adjusted.
pub fn pick_candidate<T>(
    candidates: &[T],
    adjusted: impl Fn(&T) -> bool,
    score: impl Fn(&T) -> f64,
    acceptable: impl Fn(&T) -> bool,
    usable: impl Fn(&T) -> bool,
) -> Option<Pick> {
    let best = |keep: &dyn Fn(&T) -> bool| {
        candidates
            .iter()
            .enumerate()
            .filter(|(_, t)| adjusted(t) && keep(t))
            .min_by(|a, b| score(a.1).total_cmp(&score(b.1)))
            .map(|(i, _)| i)
    };
    best(&acceptable).map(Pick::Acceptable).or_else(|| {
        best(&usable)
            .or_else(|| best(&|_| true))
            .map(Pick::Fallback)
    })
}

/// Pixels per side of the image border that [`first_pixel_without_ray`] checks: a fold confined
/// to a sensor corner is found (1/64 of a side from it).
const BORDER_SAMPLES: usize = 65;

/// The first pixel on the image's outer border ((-0.5, -0.5) to (W - 0.5, H - 0.5)) that has
/// no ray through `camera`: its distortion folds over there, or the pixel lies beyond the
/// model's largest image radius. `None` when every border pixel has one. The border is where a
/// fold shows first: the pixels that have a ray under a radial distortion form a disc about
/// the principal point (up to the largest image radius of the radial function), so a pixel
/// without one has, farther out in its direction, border pixels without one too (exactly so
/// for a radial model; approximately with decentering, thin prism or tilt terms, which are
/// small next to the radial ones). A
/// calibration must be one-to-one over the image to be used (undistortion maps, rays).
pub fn first_pixel_without_ray(camera: &Camera) -> Option<Vector2<f64>> {
    let (w, h) = (
        f64::from(camera.image_size.width),
        f64::from(camera.image_size.height),
    );
    let steps = (BORDER_SAMPLES - 1) as f64;
    (0..BORDER_SAMPLES)
        .flat_map(|i| {
            let (u, v) = (-0.5 + w * i as f64 / steps, -0.5 + h * i as f64 / steps);
            [
                Vector2::new(u, -0.5),
                Vector2::new(u, h - 0.5),
                Vector2::new(-0.5, v),
                Vector2::new(w - 0.5, v),
            ]
        })
        .find(|px| camera.unproject(px).is_err())
}

/// The group of a rational model's radial terms, k1..k6, whose single t say nothing
/// (numerator and denominator trade a common factor): psc does not t-test it.
pub const RATIONAL_GROUP: &str = "k1..k6";

/// The note of a candidate that is not one-to-one: the border pixel without a ray.
pub fn fold_note(px: &Vector2<f64>) -> String {
    format!(
        "NOT one-to-one over the image: pixel ({:.1}, {:.1}) has no ray (the distortion folds over)",
        px.x, px.y
    )
}

/// Whether `model` has OpenCV's rational denominator k4..k6, whose terms psc tests as one
/// group with k1..k3 (a Kannala-Brandt k4 is a polynomial term like any other).
pub fn is_rational(model: &LensModel) -> bool {
    matches!(model, LensModel::OpenCv(t) if t.rational)
}

/// (group name, max |t|) of the additional parameters: K/k terms singly, P/p, B, s and tau as
/// pairs or sets; in a `rational` model ([`is_rational`]) k1..k6 are one group (module header
/// of `psc`).
pub fn term_groups(t_values: &[(String, f64)], rational: bool) -> Vec<(String, f64)> {
    let mut groups: Vec<(String, f64)> = Vec::new();
    for (name, t) in t_values {
        let group = group_of(name, rational);
        match groups.iter_mut().find(|(g, _)| *g == group) {
            Some(entry) => entry.1 = entry.1.max(t.abs()),
            None => groups.push((group, t.abs())),
        }
    }
    groups
}

/// The term group a parameter belongs to ([`term_groups`]).
fn group_of(name: &str, rational: bool) -> String {
    match name {
        "k1" | "k2" | "k3" | "k4" | "k5" | "k6" if rational => RATIONAL_GROUP.to_string(),
        "P1" | "P2" => "P1,P2".to_string(),
        "B1" | "B2" => "B1,B2".to_string(),
        "p1" | "p2" => "p1,p2".to_string(),
        "tau_x" | "tau_y" => "tau".to_string(),
        n if n.starts_with('s') => "s1..s4".to_string(),
        n => n.to_string(),
    }
}

/// (group name, significance) of each group of [`term_groups`] from the t values of its
/// parameters (`t_values`, value / sigma, in the order of `correlations`' rows and columns):
/// the group's Wald statistic W = t^T R^-1 t, R the parameters' correlations, which is
/// chi-square(d) for a group of d parameters that are zero, given as the |t| of a single
/// parameter with the same p-value (W^(1/2) itself for d = 1).
///
/// The largest |t| in a group is no test of the group: two correlated terms can each look
/// insignificant and be significant together, and of two independent ones that are zero one
/// exceeds 2 with probability 8.9%, not 4.6%. On a simulated K1 K2 lens with fx/fy 1.002 (the
/// test `model_selection_does_not_add_k3_to_a_k1_k2_lens`) the largest |t| admitted a
/// decentering and a shear together (brown-k2-p-b) that the Wald tests reject.
/// Where R is singular (a group of terms the data cannot tell apart) it falls back to the
/// largest |t|.
pub fn group_significance(
    t_values: &[(String, f64)],
    correlations: &DMatrix<f64>,
    rational: bool,
) -> Vec<(String, f64)> {
    let mut members: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, (name, _)) in t_values.iter().enumerate() {
        let group = group_of(name, rational);
        match members.iter_mut().find(|(g, _)| *g == group) {
            Some(entry) => entry.1.push(i),
            None => members.push((group, vec![i])),
        }
    }
    members
        .into_iter()
        .map(|(group, indices)| {
            let t = DVector::from_iterator(indices.len(), indices.iter().map(|&i| t_values[i].1));
            let max_t = t.amax();
            let r = DMatrix::from_fn(indices.len(), indices.len(), |a, b| {
                correlations[(indices[a], indices[b])]
            });
            let wald = r
                .cholesky()
                .map(|c| t.dot(&c.solve(&t)))
                .filter(|w| w.is_finite());
            let significance = match wald {
                Some(w) if indices.len() > 1 => equivalent_t(w, indices.len()),
                _ => max_t,
            };
            // A group with one member present (B1 with the shear held) is named by it.
            let label = match indices.as_slice() {
                [only] if group != RATIONAL_GROUP => t_values[*only].0.clone(),
                _ => group,
            };
            (label, significance)
        })
        .collect()
}

/// (name, value / sigma) of `camera`'s parameters at `indices` (model order), 0 where the
/// ratio is not finite (a zero sigma).
pub fn t_values(camera: &Camera, sigmas: &[f64], indices: &[usize]) -> Vec<(String, f64)> {
    let names = camera.model.param_names();
    indices
        .iter()
        .map(|&i| {
            let t = camera.params[i] / sigmas[i];
            (names[i].to_string(), if t.is_finite() { t } else { 0.0 })
        })
        .collect()
}

/// The significance tests of a trial's term groups: [`group_significance`] with the terms'
/// correlations (in the order of `t_values`), else [`term_groups`]; a group is significant
/// beyond `t_critical`. The rational group is not tested (`calibrate_psc`'s module header).
#[derive(Clone, Debug, PartialEq)]
pub struct TermTests {
    /// (group, significance as an equivalent |t|), the rational group included.
    pub groups: Vec<(String, f64)>,
    /// Every tested group is significant.
    pub significant: bool,
    /// "all term groups significant (min |t| = ..)", the insignificant groups with their |t|,
    /// or "no additional parameters".
    pub note: String,
}

impl TermTests {
    /// `rational`: the model has the rational denominator ([`is_rational`]).
    pub fn new(
        t_values: &[(String, f64)],
        correlations: Option<&DMatrix<f64>>,
        t_critical: f64,
        rational: bool,
    ) -> TermTests {
        let groups = match correlations {
            Some(rho) => group_significance(t_values, rho, rational),
            None => term_groups(t_values, rational),
        };
        let tested = || groups.iter().filter(|(g, _)| g != RATIONAL_GROUP);
        let weak: Vec<String> = tested()
            .filter(|(_, t)| *t <= t_critical)
            .map(|(g, t)| format!("{g} insignificant (|t| = {t:.1})"))
            .collect();
        let min_t = tested().map(|(_, t)| *t).fold(f64::INFINITY, f64::min);
        let note = if !weak.is_empty() {
            weak.join("; ")
        } else if min_t.is_finite() {
            format!("all term groups significant (min |t| = {min_t:.1})")
        } else {
            "no additional parameters".into()
        };
        TermTests {
            significant: weak.is_empty(),
            groups,
            note,
        }
    }
}

/// The two intrinsics with the largest |correlation| in `correlations` (rows and columns in the
/// order of `names`): (name, name, rho). Zero entries (parameters held fixed) and non-finite
/// ones never win.
pub fn strongest_correlation(
    names: &[&str],
    correlations: &DMatrix<f64>,
) -> Option<(String, String, f64)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for a in 0..names.len() {
        for b in a + 1..names.len() {
            let rho = correlations[(a, b)];
            if rho.is_finite() && rho != 0.0 && best.is_none_or(|(_, _, r)| rho.abs() > r.abs()) {
                best = Some((a, b, rho));
            }
        }
    }
    best.map(|(a, b, r)| (names[a].to_string(), names[b].to_string(), r))
}

/// The binned radial residual test on `bins` ([`radial_residual_bins`](crate::radial_residual_bins)):
/// passed when no bin mean exceeds `factor` standard errors, and the worst bin in words.
pub fn radial_verdict(bins: &[RadialBin], factor: f64) -> (bool, String) {
    let Some(worst) = bins.iter().max_by(|a, b| a.ratio().total_cmp(&b.ratio())) else {
        return (true, "radial test: too few residuals".into());
    };
    let passed = worst.ratio() <= factor;
    let note = format!(
        "radial test {}: worst bin {}-{} px mean {:+.3} px = {:.1} SE",
        if passed { "passed" } else { "FAILED" },
        worst.r_min_px.round(),
        worst.r_max_px.round(),
        worst.mean_px,
        worst.ratio()
    );
    (passed, note)
}

/// The |t| of one parameter whose chi-square(1) statistic t^2 has the p-value of `wald` under
/// chi-square(`dof`).
fn equivalent_t(wald: f64, dof: usize) -> f64 {
    let d = dof as f64;
    let p = chi2_sf(wald, d);
    if p > 1e-12 {
        chi2_quantile(1.0 - p, 1.0).max(0.0).sqrt()
    } else {
        // Far in the tail the chi-square(d) survival function is that of chi-square(1) at
        // W - (d - 1) ln W, up to a constant.
        (wald - (d - 1.0) * wald.ln()).max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use collinear_camera::{ImageSize, LensModel, OpenCvTerms};

    /// The Wald test of a group against its largest |t|: one term at 2.1 beside a zero is not a
    /// significant pair, two anti-correlated terms at 1.5 are, a single term keeps its |t|, and
    /// a singular group falls back to the largest |t|.
    #[test]
    fn groups_are_tested_jointly() {
        let names = |t: &[f64]| -> Vec<(String, f64)> {
            ["K1", "P1", "P2"]
                .iter()
                .zip(t)
                .map(|(n, t)| (n.to_string(), *t))
                .collect()
        };
        let independent = DMatrix::identity(3, 3);
        let g = group_significance(&names(&[-3.0, 2.1, 0.0]), &independent, false);
        assert_eq!(g[0], ("K1".to_string(), 3.0));
        // W = 4.41 ~ chi2(2): p = exp(-2.205) = 0.110, the p of a single |t| of 1.60.
        assert_eq!(g[1].0, "P1,P2");
        assert!((g[1].1 - 1.598).abs() < 0.005, "{}", g[1].1);
        let mut correlated = DMatrix::identity(3, 3);
        correlated[(1, 2)] = -0.9;
        correlated[(2, 1)] = -0.9;
        // W = t^T R^-1 t = 2 * 1.5^2 / (1 - 0.9) = 45: far beyond any level.
        let g = group_significance(&names(&[0.5, 1.5, 1.5]), &correlated, false);
        assert!(g[1].1 > 6.0, "{}", g[1].1);
        assert!(term_groups(&names(&[0.5, 1.5, 1.5]), false)[1].1 < 2.0);
        let mut singular = DMatrix::identity(3, 3);
        singular[(1, 2)] = 1.0;
        singular[(2, 1)] = 1.0;
        let g = group_significance(&names(&[0.5, 1.2, 1.7]), &singular, false);
        assert_eq!(g[1].1, 1.7);
        // Continuous into the far tail, where the survival function is not used.
        assert!(equivalent_t(60.0, 2) > equivalent_t(50.0, 2));
        assert!((equivalent_t(55.0, 2) - equivalent_t(55.5, 2)).abs() < 0.1);
    }

    #[test]
    fn criteria_differ_only_in_the_penalty() {
        let (m, rss) = (1000, 800.0);
        let base = 1000.0 * (0.8f64).ln();
        let aic = InformationCriterion::Aic.value(m, rss, 10);
        let bic = InformationCriterion::Bic.value(m, rss, 10);
        assert!((aic - (base + 20.0)).abs() < 1e-9);
        assert!((bic - (base + 10.0 * 1000f64.ln())).abs() < 1e-9);
        assert_eq!(InformationCriterion::Aic.value(0, rss, 1), f64::INFINITY);
        assert_eq!(InformationCriterion::Bic.value(m, 0.0, 1), f64::INFINITY);
        assert_eq!(
            InformationCriterion::from_name("BIC"),
            Some(InformationCriterion::Bic)
        );
        assert_eq!(InformationCriterion::from_name("x"), None);
        assert!(ModelRule::default().problem().is_none());
        let bad = ModelRule {
            t_critical: 0.0,
            ..ModelRule::default()
        };
        assert!(bad.problem().unwrap().contains("t_critical"));
    }

    /// A k3 large enough that the radial function turns back inside the image (at a distorted
    /// radius of about 0.65, 520 px from the centre): the corner pixels have no ray. Without it
    /// the radial function rises monotonically (its derivative 1 - 0.3 r^2 + 0.05 r^4 has no
    /// real root) and every pixel has one.
    #[test]
    fn a_folding_distortion_has_pixels_without_rays() {
        let size = ImageSize {
            width: 1280,
            height: 960,
        };
        let model = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: false,
            thin_prism: false,
            tilt: false,
        });
        let camera = |k3: f64| {
            Camera::new(
                model,
                vec![800.0, 800.0, 640.0, 480.0, -0.1, 0.01, 0.0, 0.0, k3],
                size,
            )
            .unwrap()
        };
        assert_eq!(first_pixel_without_ray(&camera(0.0)), None);
        let px = first_pixel_without_ray(&camera(-0.5)).expect("the corners fold");
        let from_centre = (px - Vector2::new(639.5, 479.5)).norm();
        assert!(from_centre > 520.0, "{px}");
    }

    #[test]
    fn the_pick_falls_back_to_usable_then_to_any_adjusted_candidate() {
        // (adjusted, score, acceptable, usable)
        let rows = [
            (true, 3.0, true, true),
            (true, 1.0, false, true),
            (false, 0.0, true, true),
            (true, 0.5, false, false),
        ];
        let pick = |rows: &[(bool, f64, bool, bool)]| {
            pick_candidate(rows, |r| r.0, |r| r.1, |r| r.2, |r| r.3)
        };
        assert_eq!(pick(&rows), Some(Pick::Acceptable(0)));
        let none_acceptable: Vec<_> = rows.iter().map(|r| (r.0, r.1, false, r.3)).collect();
        assert_eq!(pick(&none_acceptable), Some(Pick::Fallback(1)));
        let none_usable: Vec<_> = rows.iter().map(|r| (r.0, r.1, false, false)).collect();
        assert_eq!(pick(&none_usable), Some(Pick::Fallback(3)));
        assert_eq!(pick(&[(false, 1.0, true, true)]), None);
    }

    #[test]
    fn term_groups_pair_decentering_and_affinity() {
        let t = vec![
            ("K1".to_string(), 40.0),
            ("P1".to_string(), 3.0),
            ("P2".to_string(), -7.0),
            ("B1".to_string(), 0.5),
            ("B2".to_string(), -0.2),
        ];
        let g = term_groups(&t, false);
        assert_eq!(
            g,
            vec![
                ("K1".into(), 40.0),
                ("P1,P2".into(), 7.0),
                ("B1,B2".into(), 0.5)
            ]
        );
    }

    /// B2's displacement is exactly B2 (v - cy) along u (checked against two projections), its
    /// RMS is taken over the observations in units of sigma0 times each sigma, and the shear is
    /// held below one noise sigma.
    #[test]
    fn the_shear_test_measures_b2_in_noise_sigmas() {
        let model = LensModel::Brown {
            radial: 2,
            decentering: true,
            affinity: true,
        };
        let size = ImageSize {
            width: 1280,
            height: 960,
        };
        let params = vec![760.0, 652.0, 471.0, -0.2, 0.06, 1.2e-3, -8e-4, 2e-3, 3e-3];
        let sheared = Camera::new(model, params.clone(), size).unwrap();
        let mut square = params;
        square[8] = 0.0;
        let square = Camera::new(model, square, size).unwrap();
        for p in [[0.3, -0.2, 1.0], [-0.5, 0.4, 2.0], [0.1, 0.35, 0.8]] {
            let p = nalgebra::Vector3::from(p);
            let (a, b) = (sheared.project(&p).unwrap(), square.project(&p).unwrap());
            assert!((a.x - b.x - 3e-3 * (a.y - 471.0)).abs() < 1e-9, "{a} {b}");
            assert!((a.y - b.y).abs() < 1e-12);
        }
        // v - cy = +-100 px with sigma 0.5 px: B2 moves each by 0.3 px = 0.6 sigma, 1.2 noise
        // sigma at sigma0 0.5.
        let observations = [(571.0, 0.5), (371.0, 0.5)];
        let test = ShearTest::of(&sheared, observations, 0.5).unwrap();
        assert!((test.effect_sigmas - 1.2).abs() < 1e-12, "{test:?}");
        assert!(!test.held);
        let test = ShearTest::of(&sheared, observations, 0.75).unwrap();
        assert!(
            (test.effect_sigmas - 0.8).abs() < 1e-12 && test.held,
            "{test:?}"
        );
        assert!(ShearTest::of(&sheared, [], 0.5).is_none());
        let no_affinity = LensModel::Brown {
            radial: 2,
            decentering: true,
            affinity: false,
        };
        let unsheared = Camera::new(no_affinity, square.params[..7].to_vec(), size).unwrap();
        assert!(ShearTest::of(&unsheared, observations, 0.5).is_none());
    }

    /// The trial notes and verdicts both routes share: a weak group is named with its |t|, the
    /// rational group is reported but not tested, no correlations fall back to the largest |t|,
    /// held (zero) correlations never win, and the radial verdict names the worst bin.
    #[test]
    fn term_tests_and_verdicts_read_as_documented() {
        let t = |pairs: &[(&str, f64)]| -> Vec<(String, f64)> {
            pairs.iter().map(|(n, v)| (n.to_string(), *v)).collect()
        };
        let identity = |n: usize| DMatrix::<f64>::identity(n, n);
        let weak = TermTests::new(
            &t(&[("K1", 40.0), ("K2", 1.5)]),
            Some(&identity(2)),
            2.0,
            false,
        );
        assert!(!weak.significant);
        assert_eq!(weak.note, "K2 insignificant (|t| = 1.5)");
        let strong = TermTests::new(
            &t(&[("K1", 40.0), ("P1", 3.0)]),
            Some(&identity(2)),
            2.0,
            false,
        );
        assert!(strong.significant);
        assert_eq!(strong.note, "all term groups significant (min |t| = 3.0)");
        let rational = t(&[("k1", 0.5), ("k4", 0.1)]);
        let untested = TermTests::new(&rational, Some(&identity(2)), 2.0, true);
        assert!(
            untested.significant && untested.groups.len() == 1,
            "{untested:?}"
        );
        assert_eq!(untested.note, "no additional parameters");
        // A Kannala-Brandt k4 is a term of its own, tested like any other.
        let kb = TermTests::new(&rational, Some(&identity(2)), 2.0, false);
        assert!(!kb.significant && kb.groups.len() == 2, "{kb:?}");
        // Without correlations P1 P2 are judged by the larger |t| (term_groups): 2.3 passes.
        let fallback = TermTests::new(&t(&[("P1", 2.3), ("P2", 0.1)]), None, 2.0, false);
        assert!(fallback.significant, "{fallback:?}");
        // With them, the Wald test of the pair: 2.3 and 0.1, independent, W = 5.3, p = 0.07,
        // |t| = 1.8, fails.
        let joint = TermTests::new(
            &t(&[("P1", 2.3), ("P2", 0.1)]),
            Some(&identity(2)),
            2.0,
            false,
        );
        assert!(!joint.significant, "{joint:?}");

        let rho = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.4, 0.0, 1.0, -0.9, 0.4, -0.9, 1.0]);
        assert_eq!(
            strongest_correlation(&["c", "K1", "K2"], &rho),
            Some(("K1".into(), "K2".into(), -0.9))
        );
        assert_eq!(strongest_correlation(&["c", "B2"], &identity(2)), None);

        assert_eq!(
            radial_verdict(&[], 3.0),
            (true, "radial test: too few residuals".into())
        );
        let bin = |mean_px: f64| RadialBin {
            r_min_px: 100.0,
            r_max_px: 200.4,
            count: 50,
            mean_px,
            std_error_px: 0.01,
        };
        let (passed, note) = radial_verdict(&[bin(0.01), bin(-0.05)], 3.0);
        assert!(!passed);
        assert_eq!(
            note,
            "radial test FAILED: worst bin 100-200 px mean -0.050 px = 5.0 SE"
        );
        assert!(radial_verdict(&[bin(0.02)], 3.0).0);
    }
}
