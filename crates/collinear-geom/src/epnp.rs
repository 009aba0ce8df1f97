//! EPnP: a non-iterative pose `cam_from_world` from `n >= 4` world points and their
//! normalised image coordinates, coplanar or not (Lepetit, Moreno-Noguer, Fua, "EPnP: An
//! Accurate O(n) Solution to the PnP Problem", IJCV 81(2), 2009).
//!
//! Inputs follow the crate's conventions: world points in any unit, image points as normalised
//! coordinates `(x/z, y/z)` of the camera-frame point (x right, y down, z forward), so the
//! method is independent of the lens model. The result is meant as the starting point of
//! [`refine_pnp`](crate::pnp::refine_pnp); [`solve_pnp`](crate::pnp::solve_pnp) uses it that way.
//!
//! # Method
//!
//! Each world point is an affine combination of `k` control points,
//! `p_i = sum_j alpha_ij c_j` with `sum_j alpha_ij = 1`: `k = 4` in general, `k = 3` when the
//! points are coplanar (a fourth control point off the plane would have no data to fix it).
//! A rigid motion preserves affine combinations, so the camera-frame points are
//! `p_i^cam = sum_j alpha_ij c_j^cam` with the same alphas. The control points are the centroid
//! and the centroid plus the RMS spread along each principal axis of the points, which keeps
//! the alphas of order one whatever the units and the shape of the point set.
//!
//! With `x = [c_1^cam; ...; c_k^cam]` (3k unknowns), the projection `(u_i, v_i)` of `p_i^cam`
//! gives two equations linear in `x`:
//!
//! ```text
//! sum_j alpha_ij (c_j,x - u_i c_j,z) = 0,    sum_j alpha_ij (c_j,y - v_i c_j,z) = 0,
//! ```
//!
//! stacked as `M x = 0` (M is 2n x 3k). So `x = sum_m beta_m v_m` lies in the (approximate)
//! null space of `M`, spanned by the right singular vectors `v_m` of `M` with the smallest
//! singular values. (The paper takes the eigenvectors of `M^T M`; they are the same vectors,
//! and the SVD of `M` does not square its condition number.) For exact data the null space has
//! dimension 4 for 4 non-coplanar points, 2 for 5, and 1 for 6 or more or for coplanar points;
//! noise and near-degenerate geometry blur the count, hence several candidates for `N`, the
//! number of null vectors used. The betas follow from the rigidity constraints
//! `|c_a^cam - c_b^cam|^2 = |c_a - c_b|^2` for every pair of control points (6 for `k = 4`,
//! 3 for `k = 3`), which are quadratic in the betas:
//!
//! - `N = 1`: `beta |v^[a] - v^[b]| = |c_a - c_b|`, solved for `beta` in least squares
//!   (`v^[a]` is the block of `v` that belongs to control point `a`).
//! - `N = 2, 3` (linearisation): the products `beta_mn = beta_m beta_n` (m <= n) become the
//!   unknowns of a linear system with one row per pair,
//!   `sum_{m<=n} (2 - [m = n]) (v_m^[a] - v_m^[b]) . (v_n^[a] - v_n^[b]) beta_mn = |c_a - c_b|^2`:
//!   3 unknowns for `N = 2`, 6 for `N = 3` (non-coplanar only, as it needs 6 pairs). The betas
//!   are read back from the row of the largest diagonal product `beta_rr`:
//!   `beta_r = sqrt(beta_rr)`, `beta_m = beta_rm / beta_r`.
//! - `N = 4` (relinearisation, non-coplanar only): with 6 pairs the 10 products are fixed only
//!   up to a 4-dimensional affine space `b = b0 + W lambda`. The products of a rank-one matrix
//!   obey `beta_ab beta_cd = beta_ac beta_bd`; substituted, these are quadratic in `lambda`, and
//!   taking the products `lambda_k lambda_l` as further unknowns makes them linear (20
//!   independent equations in 14 unknowns). 4 non-coplanar points need it: their null space
//!   has dimension 4.
//! - Each estimate then starts a Gauss-Newton (here Levenberg-Marquardt) minimisation of
//!   `sum_(a,b) (|c_a^cam - c_b^cam|^2 - |c_a - c_b|^2)^2` over the betas of the 4 smallest
//!   null vectors (2 when coplanar, where 3 constraints would not fix 3 betas), the refinement
//!   of section 3.4 of the paper.
//!
//! Each candidate `x` is turned into a pose: its sign is chosen so that the points lie in front
//! of the camera (`x` and `-x` satisfy both `M x = 0` and the distances), and the rigid
//! transform from the world points to the camera-frame points `sum_j alpha_ij c_j^cam` is
//! fitted by Umeyama's method. A second pose comes from the camera-frame points reflected in
//! the plane through their centroid normal to the line of sight: for a narrow field of view
//! that reflection barely changes the image, and it is the other of the two poses of a
//! coplanar target (tilted either way) and the Necker reversal of a non-coplanar one, between
//! which noise can make the linear estimate land. [`epnp`] returns the pose with the lowest
//! squared reprojection error on the normalised image plane; [`epnp_candidates`] returns them
//! all for refinement.
//!
//! # Limits
//!
//! - Points with smallest-to-largest principal spread below `1e-6` count as coplanar; between
//!   that and `0.1` both formulations are tried and all their poses kept.
//! - Observations that a mirror image of non-coplanar points explains far better (a cost
//!   ratio of `1e4`) than any proper pose, i.e. points behind the camera, are an error.
//!   Coplanar points behind the camera are indistinguishable from their reflection in front of
//!   it, which is a valid pose and is returned. With noise, a narrow field of view and few
//!   points the test is weak: such data may instead give a pose with a large reprojection
//!   error.
//! - The linear estimate is close to, but not, the maximum-likelihood pose under image noise:
//!   refine it with [`refine_pnp`](crate::pnp::refine_pnp).

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};

use crate::error::{check_count, check_same_len, degenerate, non_finite, GeomError, Result};
use crate::linalg::{check_finite_points2, check_finite_points3, svd3};
use crate::lm::{levenberg_marquardt, LeastSquaresProblem, LmOptions};
use crate::transform::Rigid3;

/// Below this ratio of second to largest principal spread the points are collinear: the
/// rotation about their line is undetermined.
const COLLINEAR_RATIO: f64 = 1e-9;
/// Below this ratio of smallest to largest principal spread only the coplanar (3 control
/// point) formulation is used: the barycentric coordinate along the normal would be rounding
/// error divided by the spread. Above it the general formulation is exact for exact data, so
/// it runs even for nearly coplanar points (the coplanar one would project them onto a plane).
const PLANAR_RATIO: f64 = 1e-6;
/// Below this ratio the coplanar formulation is tried as well, because with noise the weakly
/// determined fourth control point can make the general one worse.
const NEAR_PLANAR_RATIO: f64 = 0.1;
/// The points count as behind the camera when a reflection of them reprojects with a cost
/// (sum of squares) this many times smaller than the best proper pose. For a narrow field of
/// view a reflection (the Necker reversal) fits nearly as well as the right pose, and with 4
/// points the ratio of the two costs under noise is about F(2, 2)-distributed, which exceeds
/// `r` with probability `1 / (1 + r)`: a large ratio keeps such chance wins from becoming
/// errors, while exact data behind the camera give ratios of 1e10 and more.
const MIRROR_COST_RATIO: f64 = 1e4;
/// Candidates whose rotations and (relative) translations differ by less than this are one.
const DUPLICATE_TOLERANCE: f64 = 1e-6;
/// Iteration cap of the SVD of the design matrix.
const SVD_MAX_ITERATIONS: usize = 10_000;
/// Iterations of the beta refinement; it converges in a handful from a good start.
const BETA_ITERATIONS: usize = 50;

/// The pose `cam_from_world` (`p_in_cam = R p_in_world + t`, translation in the units of the
/// world points) from `n >= 4` world points and their normalised image coordinates
/// `(x/z, y/z)`, by EPnP; see the module documentation for the method and its limits.
///
/// The result is exact for noise-free data and close to the optimum with noise; refine it with
/// [`refine_pnp`](crate::pnp::refine_pnp) for the maximum-likelihood pose.
///
/// Errors: fewer than 4 points ([`GeomError::TooFewPoints`]),
/// mismatched lengths (`InvalidInput`), NaN or infinity (`NonFinite`), collinear or coincident
/// world points, or observations that no pose with all points in front of the camera explains
/// (`Degenerate`).
pub fn epnp(p_in_world: &[Vector3<f64>], normalized: &[Vector2<f64>]) -> Result<Rigid3> {
    epnp_candidates(p_in_world, normalized)?
        .into_iter()
        .next()
        .ok_or_else(|| degenerate("EPnP found no solution"))
}

/// All distinct EPnP poses `cam_from_world` that put every point in front of the camera, by
/// increasing reprojection error; [`epnp`] returns the first.
///
/// With noise and few points, or a narrow field of view, the pose nearest the truth is not
/// always the one whose linear estimate reprojects best (coplanar points have a second,
/// flipped pose of similar cost), so a caller that refines should refine each of them and keep
/// the lowest refined cost, as [`solve_pnp`](crate::pnp::solve_pnp) does. There are at most
/// 12 (6 for coplanar points).
///
/// Errors: as for [`epnp`].
pub fn epnp_candidates(
    p_in_world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
) -> Result<Vec<Rigid3>> {
    check_same_len(
        p_in_world.len(),
        normalized.len(),
        "world points and image points",
    )?;
    check_count(p_in_world.len(), 4)?;
    check_finite_points3(p_in_world, "world points")?;
    check_finite_points2(normalized, "normalised image points")?;
    let frame = PrincipalFrame::new(p_in_world)?;
    let mut found: Vec<Candidate> = Vec::new();
    let mut best_mirror = f64::INFINITY;
    let mut formulations = Vec::with_capacity(2);
    if frame.spread[2] > PLANAR_RATIO * frame.spread[0] {
        formulations.push(4);
    }
    if frame.spread[2] < NEAR_PLANAR_RATIO * frame.spread[0] {
        formulations.push(3);
    }
    for k in formulations {
        let setup = ControlPoints::new(&frame, p_in_world, k);
        for outcome in setup.candidates(p_in_world, normalized)? {
            found.extend(outcome.proper);
            if let Some(m) = outcome.mirror_cost {
                best_mirror = best_mirror.min(m);
            }
        }
    }
    found.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    // A reflection of non-coplanar points that explains the image much better than any proper
    // pose means the points are behind the camera (or the image is mirrored).
    match found.first() {
        Some(c) if c.cost <= MIRROR_COST_RATIO * best_mirror => {}
        _ if best_mirror.is_finite() => {
            return Err(degenerate(
                "the image points fit a mirror image of the world points, i.e. the points \
                 lie behind the camera; check the correspondences and the sign of the image \
                 coordinates",
            ))
        }
        _ => {
            return Err(degenerate(
                "no EPnP solution puts all points in front of the camera; check the \
                 correspondences (points behind the camera cannot be imaged)",
            ))
        }
    }
    // Several starts usually converge to the same betas; keep one of each.
    let mut distinct: Vec<Rigid3> = Vec::with_capacity(found.len());
    for c in found {
        let duplicate = distinct.iter().any(|d| {
            (d.rotation - c.pose.rotation).amax() < DUPLICATE_TOLERANCE
                && (d.translation - c.pose.translation).norm()
                    < DUPLICATE_TOLERANCE * (frame.spread[0] + d.translation.norm())
        });
        if !duplicate {
            distinct.push(c.pose);
        }
    }
    Ok(distinct)
}

/// Principal axes of the world points (descending spread) and their RMS spread along each.
struct PrincipalFrame {
    centroid: Vector3<f64>,
    axes: [Vector3<f64>; 3],
    spread: Vector3<f64>,
}

impl PrincipalFrame {
    fn new(p_in_world: &[Vector3<f64>]) -> Result<Self> {
        let n = p_in_world.len() as f64;
        let centroid = p_in_world.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
        let scatter = p_in_world.iter().fold(Matrix3::zeros(), |acc, p| {
            let d = p - centroid;
            acc + d * d.transpose()
        });
        let (u, s, _) = svd3(&scatter)?;
        let spread = s.map(|v| (v.max(0.0) / n).sqrt());
        if !(spread[0].is_finite() && spread[0] > 0.0) || spread[1] <= COLLINEAR_RATIO * spread[0] {
            return Err(degenerate(
                "world points are collinear (or coincide): the rotation about their line is \
                 undetermined; use points spread over a plane or a volume",
            ));
        }
        Ok(Self {
            centroid,
            axes: [u.column(0).into(), u.column(1).into(), u.column(2).into()],
            spread,
        })
    }
}

struct Candidate {
    pose: Rigid3,
    /// Sum of squared normalised reprojection errors.
    cost: f64,
}

/// What one solution for the betas gives.
struct Outcome {
    /// Proper poses (the direct fit and its reversal) that put every point in front.
    proper: Vec<Candidate>,
    /// Reprojection cost of the best reflection `p -> Q p + t` (`det Q = -1`) when that fits the
    /// camera-frame points better than any rotation (non-coplanar formulation only).
    mirror_cost: Option<f64>,
}

/// One EPnP formulation: `k` control points and the barycentric coordinates of every point.
///
/// Lengths are divided by `scale` (the largest principal spread) so that the beta refinement
/// works on numbers of order one whatever the units of the world points.
struct ControlPoints {
    /// `k` control points in world coordinates (original units).
    in_world: Vec<Vector3<f64>>,
    /// n x k barycentric coordinates; each row sums to 1.
    alphas: DMatrix<f64>,
    scale: f64,
}

impl ControlPoints {
    fn new(frame: &PrincipalFrame, p_in_world: &[Vector3<f64>], k: usize) -> Self {
        let mut in_world = Vec::with_capacity(k);
        in_world.push(frame.centroid);
        for j in 0..k - 1 {
            in_world.push(frame.centroid + frame.axes[j] * frame.spread[j]);
        }
        let mut alphas = DMatrix::zeros(p_in_world.len(), k);
        for (i, p) in p_in_world.iter().enumerate() {
            let d = p - frame.centroid;
            // p = c_0 + sum_j a_j (c_j - c_0) with a_j = axis_j . d / spread_j; the coordinate
            // along a dropped (coplanar) axis is left out, which projects p onto the plane.
            let mut sum = 0.0;
            for j in 1..k {
                let a = frame.axes[j - 1].dot(&d) / frame.spread[j - 1];
                alphas[(i, j)] = a;
                sum += a;
            }
            alphas[(i, 0)] = 1.0 - sum;
        }
        Self {
            in_world,
            alphas,
            scale: frame.spread[0],
        }
    }

    fn k(&self) -> usize {
        self.in_world.len()
    }

    /// `M` (2n x 3k, padded with zero rows to at least 3k so that the SVD is complete).
    fn design_matrix(&self, normalized: &[Vector2<f64>]) -> DMatrix<f64> {
        let k = self.k();
        let rows = (2 * normalized.len()).max(3 * k);
        let mut m = DMatrix::zeros(rows, 3 * k);
        for (i, q) in normalized.iter().enumerate() {
            for j in 0..k {
                let a = self.alphas[(i, j)];
                m[(2 * i, 3 * j)] = a;
                m[(2 * i, 3 * j + 2)] = -a * q.x;
                m[(2 * i + 1, 3 * j + 1)] = a;
                m[(2 * i + 1, 3 * j + 2)] = -a * q.y;
            }
        }
        m
    }

    /// Every pose candidate of this formulation, or the reason it was dropped.
    fn candidates(
        &self,
        p_in_world: &[Vector3<f64>],
        normalized: &[Vector2<f64>],
    ) -> Result<Vec<Outcome>> {
        let k = self.k();
        // At most 4 null vectors: the dimension for 4 non-coplanar points; 2 when coplanar,
        // where 3 distance constraints cannot fix 3 betas.
        let n_null = if k == 4 { 4 } else { 2 };
        let null = null_vectors(&self.design_matrix(normalized), n_null)?;
        let constraints = Distances::new(self, &null);
        let mut starts: Vec<Vec<f64>> = constraints.one_vector().into_iter().collect();
        for n_lin in 2..=n_null {
            starts.extend(constraints.linearised(n_lin));
        }
        starts.extend(constraints.relinearised());
        let mut out = Vec::with_capacity(starts.len());
        for start in starts {
            let betas = constraints.refine(start);
            let mut x = DVector::zeros(3 * k);
            for (b, v) in betas.iter().zip(&null) {
                x += v * *b;
            }
            if x.iter().all(|v| v.is_finite()) {
                out.push(self.pose_from(&x, p_in_world, normalized));
            }
        }
        Ok(out)
    }

    /// The pose for camera-frame control points `x` (in units of `scale`).
    fn pose_from(
        &self,
        x: &DVector<f64>,
        p_in_world: &[Vector3<f64>],
        normalized: &[Vector2<f64>],
    ) -> Outcome {
        let k = self.k();
        let control_in_cam: Vec<Vector3<f64>> = (0..k).map(|j| block(x, j) * self.scale).collect();
        let combine = |i: usize, c: &[Vector3<f64>]| {
            (0..k).fold(Vector3::zeros(), |acc, j| acc + c[j] * self.alphas[(i, j)])
        };
        let n = p_in_world.len();
        let mut p_in_cam: Vec<Vector3<f64>> = (0..n).map(|i| combine(i, &control_in_cam)).collect();
        // x and -x fit M x = 0 and the distances equally; the points must be in front.
        if p_in_cam.iter().map(|p| p.z).sum::<f64>() < 0.0 {
            p_in_cam.iter_mut().for_each(|p| *p = -*p);
        }
        // Fit to the world points as the formulation models them (projected onto the plane
        // when coplanar), so the fit measures the shape, not the modelling error.
        let modelled: Vec<Vector3<f64>> = (0..n).map(|i| combine(i, &self.in_world)).collect();
        let Ok(fit) = rigid_fit(&modelled, &p_in_cam) else {
            return Outcome {
                proper: Vec::new(),
                mirror_cost: None,
            };
        };
        let mut proper: Vec<Candidate> =
            reprojection_cost(&fit.rotation, &fit.translation, p_in_world, normalized)
                .map(|cost| Candidate {
                    pose: Rigid3::new(fit.rotation, fit.translation),
                    cost,
                })
                .into_iter()
                .collect();
        let mirror_cost = match (k, fit.reflection) {
            (4, Some((q, t))) => reprojection_cost(&q, &t, p_in_world, normalized),
            _ => None,
        };
        // Under a narrow field of view, reflecting the points in the plane through their
        // centroid normal to the line of sight barely changes the image: for coplanar points
        // that is the well-known second pose (the target tilted the other way), for a
        // reconstruction shaped like a mirror image it is the Necker reversal with the right
        // handedness. Noise can make the linear estimate land near either, so both are tried.
        let centroid = p_in_cam.iter().fold(Vector3::zeros(), |a, p| a + p) / n as f64;
        let sight = centroid.normalize();
        let reversed: Vec<Vector3<f64>> = p_in_cam
            .iter()
            .map(|p| p - sight * (2.0 * (p - centroid).dot(&sight)))
            .collect();
        if let Ok(alt) = rigid_fit(&modelled, &reversed) {
            let alt_cost =
                reprojection_cost(&alt.rotation, &alt.translation, p_in_world, normalized);
            if let Some(cost) = alt_cost {
                proper.push(Candidate {
                    pose: Rigid3::new(alt.rotation, alt.translation),
                    cost,
                });
            }
        }
        Outcome {
            proper,
            mirror_cost,
        }
    }
}

/// `sum |proj(A p + t) - q|^2` on the normalised plane, or None when a point is not in front.
fn reprojection_cost(
    a: &Matrix3<f64>,
    t: &Vector3<f64>,
    p_in_world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
) -> Option<f64> {
    let mut cost = 0.0;
    for (p, q) in p_in_world.iter().zip(normalized) {
        let c = a * p + t;
        if c.z.is_nan() || c.z <= 0.0 {
            return None;
        }
        cost += (c.xy() / c.z - q).norm_squared();
    }
    cost.is_finite().then_some(cost)
}

/// The 3-vector of control point `j` in the stacked vector `x`.
fn block(x: &DVector<f64>, j: usize) -> Vector3<f64> {
    Vector3::new(x[3 * j], x[3 * j + 1], x[3 * j + 2])
}

/// The `count` right singular vectors of `m` with the smallest singular values, smallest first.
fn null_vectors(m: &DMatrix<f64>, count: usize) -> Result<Vec<DVector<f64>>> {
    if !m.iter().all(|v| v.is_finite()) {
        return Err(non_finite("EPnP design matrix"));
    }
    let svd = m
        .clone()
        .try_svd(false, true, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or(GeomError::NoConvergence {
            iterations: SVD_MAX_ITERATIONS,
        })?;
    let Some(v_t) = svd.v_t else {
        return Err(non_finite("SVD returned no singular vectors"));
    };
    let s = svd.singular_values;
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&a, &b| s[a].total_cmp(&s[b]));
    Ok(order
        .into_iter()
        .take(count)
        .map(|r| v_t.row(r).transpose())
        .collect())
}

/// The rigidity constraints `|c_a^cam - c_b^cam|^2 = |c_a - c_b|^2 / scale^2` in the betas.
struct Distances {
    /// `diffs[m][p] = v_m^[a] - v_m^[b]` for null vector `m` and pair `p = (a, b)`.
    diffs: Vec<Vec<Vector3<f64>>>,
    /// `|c_a - c_b|^2 / scale^2` for each pair.
    squared: Vec<f64>,
}

impl Distances {
    fn new(setup: &ControlPoints, null: &[DVector<f64>]) -> Self {
        let k = setup.k();
        let pairs: Vec<(usize, usize)> = (0..k)
            .flat_map(|a| (a + 1..k).map(move |b| (a, b)))
            .collect();
        let squared = pairs
            .iter()
            .map(|&(a, b)| ((setup.in_world[a] - setup.in_world[b]) / setup.scale).norm_squared())
            .collect();
        let diffs = null
            .iter()
            .map(|v| {
                pairs
                    .iter()
                    .map(|&(a, b)| block(v, a) - block(v, b))
                    .collect()
            })
            .collect();
        Self { diffs, squared }
    }

    fn n_betas(&self) -> usize {
        self.diffs.len()
    }

    /// `N = 1`: `beta = sum |dv| d / sum |dv|^2`, least squares of `beta |dv| = d`.
    fn one_vector(&self) -> Option<Vec<f64>> {
        let first = self.diffs.first()?;
        let (num, den) = first
            .iter()
            .zip(&self.squared)
            .fold((0.0, 0.0), |(num, den), (dv, d2)| {
                (num + dv.norm() * d2.sqrt(), den + dv.norm_squared())
            });
        let beta = num / den;
        beta.is_finite().then(|| self.padded(&[beta]))
    }

    /// The products `beta_mn` (m <= n < `n`) in the order of the columns of [`Self::lifted`].
    fn products(n: usize) -> Vec<(usize, usize)> {
        (0..n).flat_map(|m| (m..n).map(move |l| (m, l))).collect()
    }

    /// `L`: one row per pair, one column per product `beta_mn`, so that `L b = rho`.
    fn lifted(&self, products: &[(usize, usize)]) -> DMatrix<f64> {
        DMatrix::from_fn(self.squared.len(), products.len(), |p, c| {
            let (m, o) = products[c];
            let factor = if m == o { 1.0 } else { 2.0 };
            factor * self.diffs[m][p].dot(&self.diffs[o][p])
        })
    }

    /// `N >= 2` by linearisation; None when there are fewer pairs than products or the
    /// system is singular.
    fn linearised(&self, n: usize) -> Option<Vec<f64>> {
        let products = Self::products(n);
        if products.len() > self.squared.len() || n > self.n_betas() {
            return None;
        }
        let l = self.lifted(&products);
        let rho = DVector::from_column_slice(&self.squared);
        let svd = l.try_svd(true, true, f64::EPSILON, SVD_MAX_ITERATIONS)?;
        let b = svd.solve(&rho, 1e-12 * svd.singular_values.max()).ok()?;
        self.betas_from_products(&products, &b)
    }

    /// `N = 4` by relinearisation (see the module documentation); None when there are fewer
    /// than 4 null vectors or 6 pairs, or a system is singular.
    fn relinearised(&self) -> Option<Vec<f64>> {
        const N: usize = 4;
        if self.n_betas() < N || self.squared.len() < 6 {
            return None;
        }
        let products = Self::products(N);
        let n_prod = products.len();
        // Zero rows make the SVD complete (6 x 10 would give no null space).
        let mut l = DMatrix::zeros(n_prod, n_prod);
        l.view_mut((0, 0), (self.squared.len(), n_prod))
            .copy_from(&self.lifted(&products));
        let mut rho = DVector::zeros(n_prod);
        rho.rows_mut(0, self.squared.len())
            .copy_from_slice(&self.squared);
        let svd = l.try_svd(true, true, f64::EPSILON, SVD_MAX_ITERATIONS)?;
        let b0 = svd.solve(&rho, 1e-12 * svd.singular_values.max()).ok()?;
        let v_t = svd.v_t.as_ref()?;
        let s = &svd.singular_values;
        let mut order: Vec<usize> = (0..s.len()).collect();
        order.sort_by(|&a, &b| s[a].total_cmp(&s[b]));
        let w: Vec<DVector<f64>> = order[..N].iter().map(|&r| v_t.row(r).transpose()).collect();
        let index = |m: usize, o: usize| products.iter().position(|&pr| pr == (m.min(o), m.max(o)));
        // Unknowns y = [lambda_0..3, lambda_k lambda_l (k <= l)].
        let pairs_kl = Self::products(N);
        let mut rows: Vec<Vec<f64>> = Vec::new();
        let mut rhs: Vec<f64> = Vec::new();
        for a in 0..N {
            for b in 0..N {
                for c in 0..N {
                    for d in 0..N {
                        let (Some(ab), Some(cd), Some(ac), Some(bd)) =
                            (index(a, b), index(c, d), index(a, c), index(b, d))
                        else {
                            continue;
                        };
                        // beta_ab beta_cd - beta_ac beta_bd, each beta an affine form in lambda.
                        let mut row = vec![0.0; N + pairs_kl.len()];
                        let mut constant = 0.0;
                        for (sign, (i, j)) in [(1.0, (ab, cd)), (-1.0, (ac, bd))] {
                            constant += sign * b0[i] * b0[j];
                            for k in 0..N {
                                row[k] += sign * (b0[i] * w[k][j] + b0[j] * w[k][i]);
                            }
                            for (c_kl, &(k, m)) in pairs_kl.iter().enumerate() {
                                let coeff = if k == m {
                                    w[k][i] * w[k][j]
                                } else {
                                    w[k][i] * w[m][j] + w[m][i] * w[k][j]
                                };
                                row[N + c_kl] += sign * coeff;
                            }
                        }
                        if row.iter().any(|v| *v != 0.0) {
                            rows.push(row);
                            rhs.push(-constant);
                        }
                    }
                }
            }
        }
        let n_unknowns = N + pairs_kl.len();
        let a = DMatrix::from_fn(rows.len().max(n_unknowns), n_unknowns, |r, c| {
            rows.get(r).map_or(0.0, |row| row[c])
        });
        let rhs = DVector::from_fn(a.nrows(), |r, _| rhs.get(r).copied().unwrap_or(0.0));
        let svd = a.try_svd(true, true, f64::EPSILON, SVD_MAX_ITERATIONS)?;
        let y = svd.solve(&rhs, 1e-12 * svd.singular_values.max()).ok()?;
        let mut b = b0;
        for (k, wk) in w.iter().enumerate() {
            b += wk * y[k];
        }
        self.betas_from_products(&products, &b)
    }

    /// The betas from the products `b` (columns as in `products`), read from the row of the
    /// largest diagonal product `beta_rr`: `beta_r = sqrt(beta_rr)`, `beta_m = beta_rm / beta_r`.
    fn betas_from_products(
        &self,
        products: &[(usize, usize)],
        b: &DVector<f64>,
    ) -> Option<Vec<f64>> {
        let n = products.iter().map(|&(_, o)| o + 1).max()?;
        let product = |m: usize, o: usize| {
            products
                .iter()
                .position(|&pr| pr == (m.min(o), m.max(o)))
                .map_or(0.0, |c| b[c])
        };
        let r = (0..n).max_by(|&a, &c| product(a, a).total_cmp(&product(c, c)))?;
        let beta_r = product(r, r).max(0.0).sqrt();
        if !(beta_r.is_finite() && beta_r > 0.0) {
            return None;
        }
        let betas: Vec<f64> = (0..n)
            .map(|m| {
                if m == r {
                    beta_r
                } else {
                    product(r, m) / beta_r
                }
            })
            .collect();
        betas
            .iter()
            .all(|v| v.is_finite())
            .then(|| self.padded(&betas))
    }

    fn padded(&self, betas: &[f64]) -> Vec<f64> {
        let mut all = vec![0.0; self.n_betas()];
        for (dst, src) in all.iter_mut().zip(betas) {
            *dst = *src;
        }
        all
    }

    /// Least-squares refinement of all betas on the distance constraints; returns the start
    /// when the solver fails, since that is still a usable candidate.
    fn refine(&self, start: Vec<f64>) -> Vec<f64> {
        let options = LmOptions {
            max_iterations: BETA_ITERATIONS,
            ..LmOptions::default()
        };
        match levenberg_marquardt(self, DVector::from_vec(start.clone()), &options) {
            Ok(summary) if summary.final_cost <= summary.initial_cost => {
                summary.x.iter().copied().collect()
            }
            _ => start,
        }
    }
}

impl LeastSquaresProblem for Distances {
    fn num_params(&self) -> usize {
        self.n_betas()
    }
    fn num_residuals(&self) -> usize {
        self.squared.len()
    }
    fn evaluate(
        &self,
        x: &DVector<f64>,
        residuals: &mut DVector<f64>,
        mut jacobian: Option<&mut DMatrix<f64>>,
    ) -> Result<()> {
        for (p, d2) in self.squared.iter().enumerate() {
            let e: Vector3<f64> = self
                .diffs
                .iter()
                .zip(x.iter())
                .fold(Vector3::zeros(), |acc, (dm, b)| acc + dm[p] * *b);
            residuals[p] = e.norm_squared() - d2;
            if let Some(jac) = jacobian.as_deref_mut() {
                // d|e|^2 / d beta_m = 2 e . (v_m^[a] - v_m^[b]).
                for (m, dm) in self.diffs.iter().enumerate() {
                    jac[(p, m)] = 2.0 * e.dot(&dm[p]);
                }
            }
        }
        Ok(())
    }
}

struct RigidFit {
    /// `dst_from_src = (rotation, translation)`, a proper rotation.
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    /// The best orthogonal map with its translation when it is a reflection (`det = -1`).
    reflection: Option<(Matrix3<f64>, Vector3<f64>)>,
}

/// The rigid transform minimising `sum |dst_i - (R src_i + t)|^2` (Umeyama), and the best
/// reflection when that fits better.
fn rigid_fit(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Result<RigidFit> {
    let n = src.len() as f64;
    let mean_src = src.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mean_dst = dst.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mut cross = Matrix3::zeros();
    for (s, d) in src.iter().zip(dst) {
        cross += (d - mean_dst) * (s - mean_src).transpose();
    }
    // tr(A^T cross) is largest at A = U V^T over orthogonal A, and at U diag(1, 1, det) V^T
    // over rotations: the cheapest fix flips the direction of the smallest singular value.
    let (u, _, v_t) = svd3(&(cross / n))?;
    let best = u * v_t;
    let with_t = |a: Matrix3<f64>| (a, mean_dst - a * mean_src);
    if best.determinant() >= 0.0 {
        let (rotation, translation) = with_t(best);
        return Ok(RigidFit {
            rotation,
            translation,
            reflection: None,
        });
    }
    let rotation = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0)) * v_t;
    let (rotation, translation) = with_t(rotation);
    Ok(RigidFit {
        rotation,
        translation,
        reflection: Some(with_t(best)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pnp::refine_pnp;
    use crate::rotation::rotate_point_with_jacobians;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    /// A random rotation (angle-axis uniform in the ball of radius pi) and a translation that
    /// puts the unit cube around the origin 4 to 8 units in front of the camera.
    fn random_pose(rng: &mut StdRng) -> Rigid3 {
        let r = loop {
            let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            if v.norm() <= 1.0 {
                break v * std::f64::consts::PI;
            }
        };
        let t = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(4.0..8.0),
        );
        Rigid3::from_angle_axis(&r, &t)
    }

    /// `n` points in the cube `[-1, 1]^3`, or on a random plane through the origin.
    fn random_points(rng: &mut StdRng, n: usize, coplanar: bool) -> Vec<Vector3<f64>> {
        random_slab(rng, n, if coplanar { 0.0 } else { 1.0 })
    }

    /// `n` points in `[-1, 1]^2 x [-flat, flat]`, rotated randomly.
    fn random_slab(rng: &mut StdRng, n: usize, flat: f64) -> Vec<Vector3<f64>> {
        let tilt = random_pose(rng).rotation;
        (0..n)
            .map(|_| {
                let mut p = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                p.z *= flat;
                tilt * p
            })
            .collect()
    }

    fn project_all(pose: &Rigid3, pts: &[Vector3<f64>]) -> Vec<Vector2<f64>> {
        pts.iter()
            .map(|p| {
                let c = pose.apply(p);
                c.xy() / c.z
            })
            .collect()
    }

    fn rotation_error(a: &Rigid3, b: &Rigid3) -> f64 {
        crate::rotation::matrix_to_angle_axis(&(a.rotation * b.rotation.transpose())).norm()
    }

    #[test]
    fn exact_data_is_recovered() {
        let mut rng = StdRng::seed_from_u64(7);
        let mut worst = (0.0f64, 0.0f64);
        // Thickness 1 (a cube), nearly coplanar (both formulations run), and coplanar.
        for flat in [1.0, 1e-2, 0.0] {
            for n in [4, 5, 6, 10, 50] {
                for trial in 0..100 {
                    let pose = random_pose(&mut rng);
                    let pts = random_slab(&mut rng, n, flat);
                    let q = project_all(&pose, &pts);
                    let est = epnp(&pts, &q).unwrap();
                    let dr = rotation_error(&est, &pose);
                    let dt = (est.translation - pose.translation).norm();
                    worst = (worst.0.max(dr), worst.1.max(dt));
                    // 4 points in a thin slab are the worst conditioned: their null space has
                    // dimension 4 and the thin direction is fixed by the perspective alone.
                    assert!(
                        dr < 1e-7 && dt < 1e-6,
                        "thickness {flat} n {n} trial {trial}: rotation {dr:e} rad, \
                         translation {dt:e}"
                    );
                }
            }
        }
        println!(
            "worst rotation {:e} rad, translation {:e}",
            worst.0, worst.1
        );
    }

    /// Millimetre-scale world points (a 300 mm volume 2 m away) recover as well as unit ones.
    #[test]
    fn units_do_not_matter() {
        let mut rng = StdRng::seed_from_u64(8);
        let pose = random_pose(&mut rng);
        let pts = random_points(&mut rng, 8, false);
        let q = project_all(&pose, &pts);
        let scale = 300.0;
        let pts_mm: Vec<_> = pts.iter().map(|p| p * scale).collect();
        let est = epnp(&pts_mm, &q).unwrap();
        assert!(rotation_error(&est, &pose) < 1e-9);
        assert!((est.translation - pose.translation * scale).norm() < 1e-7 * scale);
    }

    /// Linearised covariance `sigma^2 (J^T J)^-1` of (angle-axis, translation) at the truth.
    fn covariance(pose: &Rigid3, pts: &[Vector3<f64>], sigma: f64) -> DMatrix<f64> {
        let r = pose.angle_axis();
        let mut j = DMatrix::zeros(2 * pts.len(), 6);
        for (i, p) in pts.iter().enumerate() {
            let (rp, d_rp_d_r, _) = rotate_point_with_jacobians(&r, p);
            let c = rp + pose.translation;
            let (u, v) = (c.x / c.z, c.y / c.z);
            let d_uv_d_c = nalgebra::Matrix2x3::new(1.0, 0.0, -u, 0.0, 1.0, -v) / c.z;
            j.fixed_view_mut::<2, 3>(2 * i, 0)
                .copy_from(&(d_uv_d_c * d_rp_d_r));
            j.fixed_view_mut::<2, 3>(2 * i, 3).copy_from(&d_uv_d_c);
        }
        (j.transpose() * j).try_inverse().unwrap() * (sigma * sigma)
    }

    /// (angle-axis, translation) of `pose`, the angle-axis on the branch nearest `near`
    /// (near an angle of pi, `r` and `r (1 - 2 pi / |r|)` are the same rotation).
    fn params(pose: &Rigid3, near: &Rigid3) -> [f64; 6] {
        let r = pose.angle_axis();
        let r0 = near.angle_axis();
        let other = r * (1.0 - 2.0 * std::f64::consts::PI / r.norm().max(1e-300));
        let r = if (other - r0).norm() < (r - r0).norm() {
            other
        } else {
            r
        };
        let t = pose.translation;
        [r.x, r.y, r.z, t.x, t.y, t.z]
    }

    /// 0.5 px noise at f = 800 px: the lowest-cost refinement of the EPnP candidates is within
    /// 4 standard errors of the truth in every parameter (two-sided p = 6e-5 each).
    ///
    /// Four coplanar points are left out: at this noise and a 0.25 rad field of view their
    /// cost has two minima (the pose and its flip about the line of sight) of similar depth,
    /// so the estimate is bimodal and the linearised covariance does not describe it.
    #[test]
    fn noisy_data_refines_within_predicted_standard_errors() {
        let mut rng = StdRng::seed_from_u64(9);
        let sigma = 0.5 / 800.0;
        let noise = Normal::new(0.0, sigma).unwrap();
        let mut worst_ratio = 0.0f64;
        let mut worst_linear = 0.0f64;
        for coplanar in [false, true] {
            let sizes: &[usize] = if coplanar {
                &[5, 6, 10, 50]
            } else {
                &[4, 5, 6, 10, 50]
            };
            for &n in sizes {
                for _ in 0..20 {
                    let pose = random_pose(&mut rng);
                    let pts = random_points(&mut rng, n, coplanar);
                    let mut q = project_all(&pose, &pts);
                    for v in &mut q {
                        *v += Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                    }
                    let init = epnp(&pts, &q).unwrap();
                    let (est, _) = epnp_candidates(&pts, &q)
                        .unwrap()
                        .iter()
                        .filter_map(|c| refine_pnp(&pts, &q, c).ok())
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .unwrap();
                    let cov = covariance(&pose, &pts, sigma);
                    let (x_est, x_init, x_true) = (
                        params(&est, &pose),
                        params(&init, &pose),
                        params(&pose, &pose),
                    );
                    for k in 0..6 {
                        let se = cov[(k, k)].sqrt();
                        let ratio = (x_est[k] - x_true[k]).abs() / se;
                        worst_ratio = worst_ratio.max(ratio);
                        worst_linear = worst_linear.max((x_init[k] - x_true[k]).abs() / se);
                        assert!(
                            ratio < 4.0,
                            "coplanar {coplanar} n {n} param {k}: {} vs {} (se {se:e})",
                            x_est[k],
                            x_true[k]
                        );
                    }
                }
            }
        }
        println!("worst |error| / se: refined {worst_ratio:.2}, EPnP alone {worst_linear:.2}");
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let mut rng = StdRng::seed_from_u64(10);
        let pose = random_pose(&mut rng);
        let pts = random_points(&mut rng, 8, false);
        let q = project_all(&pose, &pts);
        assert!(matches!(
            epnp(&pts[..3], &q[..3]),
            Err(GeomError::TooFewPoints { needed: 4, got: 3 })
        ));
        assert!(matches!(
            epnp(&[], &[]),
            Err(GeomError::TooFewPoints { .. })
        ));
        assert!(matches!(
            epnp(&pts, &q[..6]),
            Err(GeomError::InvalidInput { .. })
        ));
        let line: Vec<_> = (0..6)
            .map(|i| Vector3::new(i as f64, 2.0 * i as f64, 1.0))
            .collect();
        assert!(matches!(
            epnp(&line, &q[..6]),
            Err(GeomError::Degenerate { .. })
        ));
        let same = vec![Vector3::new(1.0, 2.0, 3.0); 6];
        assert!(matches!(
            epnp(&same, &q[..6]),
            Err(GeomError::Degenerate { .. })
        ));
        for bad in [f64::NAN, f64::INFINITY] {
            let mut q_bad = q.clone();
            q_bad[3].x = bad;
            assert!(matches!(
                epnp(&pts, &q_bad),
                Err(GeomError::NonFinite { .. })
            ));
            let mut p_bad = pts.clone();
            p_bad[5].z = bad;
            assert!(matches!(epnp(&p_bad, &q), Err(GeomError::NonFinite { .. })));
        }
        // All points behind the camera: the image is a mirror image of the structure.
        let behind = Rigid3::new(pose.rotation, -pose.translation);
        for n in [4, 5, 8, 30] {
            let pts = random_points(&mut rng, n, false);
            let q = project_all(&behind, &pts);
            assert!(pts.iter().all(|p| behind.apply(p).z < 0.0));
            assert!(
                matches!(epnp(&pts, &q), Err(GeomError::Degenerate { .. })),
                "n {n}"
            );
        }
        // Half in front, half behind: no pose explains it with all points in front.
        let mut rng2 = StdRng::seed_from_u64(11);
        let pts: Vec<_> = (0..10)
            .map(|i| {
                let z = if i % 2 == 0 { 3.0 } else { -3.0 };
                Vector3::new(
                    rng2.random_range(-1.0..1.0),
                    rng2.random_range(-1.0..1.0),
                    z,
                ) + Vector3::from_fn(|_, _| rng2.random_range(-0.3..0.3))
            })
            .collect();
        let q = project_all(&Rigid3::identity(), &pts);
        assert!(matches!(epnp(&pts, &q), Err(GeomError::Degenerate { .. })));
        // Garbage image points never panic.
        let zeros = vec![Vector2::zeros(); 8];
        let _ = epnp(&pts[..8], &zeros);
        let huge = vec![Vector2::new(1e300, -1e300); 8];
        let _ = epnp(&pts[..8], &huge);
    }
}
