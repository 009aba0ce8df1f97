//! Bundle Adjustment in the Large (BAL) text files: reader, writer and the adapter to
//! [`Problem`].
//!
//! A BAL file holds `nc np no`, then `no` lines `camera point x y`, then 9 numbers per camera
//! (angle-axis `R`, `t`, `f`, `k1`, `k2`) and 3 per point. Its camera looks down `-z`:
//!
//! ```text
//! P = R X + t,   p = -P / P.z,   p' = f (1 + k1 |p|^2 + k2 |p|^4) p      (origin at the centre, y up)
//! ```
//!
//! collinear's camera frame is x right, y down, z forward, so with `F = diag(1, -1, -1)`:
//! `R' = F R`, `t' = F t` (hence `P' = F P`, `P'.z = -P.z > 0`), `x' = P'.x / P'.z = p.x`,
//! `y' = -p.y`, and the observation `(u, v)` becomes `(u, -v)`. Each BAL camera is then a
//! Brown camera with two radial terms and its own intrinsics block: `c = f`, `cx = cy = 0`
//! (held fixed), `K1 = k1`, `K2 = k2`. Residuals have unit sigma, so the cost
//! `0.5 sum |e|^2` is in BAL pixel units and compares directly with Ceres's.
//!
//! The reader trusts no count: each is at most [`MAX_BAL_COUNT`], together they must fit in
//! the file's text, and the problem's [`bal_memory_estimate`] must be within a limit
//! ([`MAX_BAL_MEMORY_BYTES`] unless [`parse_bal_with_limit`] says otherwise) before anything
//! is allocated.

use std::path::Path;

use collinear_camera::{Camera, ImageSize, LensModel};
use collinear_geom::rotation::{angle_axis_to_matrix, matrix_to_angle_axis};
use collinear_geom::Rigid3;
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::engine::ObsEval;
use crate::error::{Result, SolveError};
use crate::problem::{IntrinsicsBlock, Observation, PointBlock, PoseBlock, Problem};

/// One BAL observation.
#[derive(Clone, Debug, PartialEq)]
pub struct BalObservation {
    /// Camera index.
    pub camera: usize,
    /// Point index.
    pub point: usize,
    /// Measured `(x, y)`, BAL convention (origin at the image centre, y up).
    pub xy: Vector2<f64>,
}

/// The content of a BAL file, in BAL's conventions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BalProblem {
    /// Per camera `[r (3, angle-axis), t (3), f, k1, k2]`.
    pub cameras: Vec<[f64; 9]>,
    /// Points.
    pub points: Vec<Vector3<f64>>,
    /// Observations.
    pub observations: Vec<BalObservation>,
}

/// The largest number of cameras, points or observations a BAL header may state (the largest
/// public BAL problems have some 30 million observations).
pub const MAX_BAL_COUNT: usize = u32::MAX as usize;

/// The memory limit of [`read_bal`] and [`parse_bal`]: 8 GiB.
pub const MAX_BAL_MEMORY_BYTES: u64 = 8 << 30;

/// Bytes a BAL problem of these counts needs at least, from the sizes of the types that hold
/// it: the [`BalProblem`], the [`Problem`] of [`BalProblem::to_problem`] and the solver's
/// per-observation residual and Jacobian. Saturates at `u64::MAX`.
pub fn bal_memory_estimate(cameras: usize, points: usize, observations: usize) -> u64 {
    use std::mem::size_of;
    let per_camera = size_of::<[f64; 9]>()
        + size_of::<IntrinsicsBlock>()
        + size_of::<PoseBlock>()
        + size_of::<Camera>()
        + 5 * (2 * size_of::<f64>() + size_of::<bool>())
        + size_of::<[f64; 6]>();
    let per_point = 2 * size_of::<Vector3<f64>>() + size_of::<PointBlock>();
    // The Jacobian of the free intrinsics (f, k1, k2) is 2 x 3.
    let per_observation = size_of::<BalObservation>()
        + size_of::<Observation>()
        + size_of::<ObsEval>()
        + 6 * size_of::<f64>();
    let total = cameras as u128 * per_camera as u128
        + points as u128 * per_point as u128
        + observations as u128 * per_observation as u128;
    u64::try_from(total).unwrap_or(u64::MAX)
}

fn flip() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

struct Tokens<'a> {
    path: &'a Path,
    text: &'a str,
    iter: std::iter::Peekable<Box<dyn Iterator<Item = (usize, &'a str)> + 'a>>,
    last_line: usize,
    /// The byte offset just after the last token read.
    end: usize,
}

impl<'a> Tokens<'a> {
    fn new(path: &'a Path, text: &'a str) -> Self {
        let it: Box<dyn Iterator<Item = (usize, &'a str)> + 'a> = Box::new(
            text.lines()
                .enumerate()
                .flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t))),
        );
        Self {
            path,
            text,
            iter: it.peekable(),
            last_line: text.lines().count(),
            end: 0,
        }
    }
    /// The byte offset just after the last token read.
    fn offset(&self) -> usize {
        self.end
    }
    fn err(&self, line: usize, reason: String) -> SolveError {
        SolveError::Bal {
            path: self.path.to_path_buf(),
            line,
            reason,
        }
    }
    fn next(&mut self, what: &str) -> Result<(usize, &'a str)> {
        let (line, token) = self.iter.next().ok_or_else(|| {
            self.err(
                self.last_line,
                format!("file ends early: expected {what}; the file is truncated or its counts are wrong"),
            )
        })?;
        // The token is a slice of the text: its end is its address's distance from the start.
        self.end = (token.as_ptr() as usize - self.text.as_ptr() as usize) + token.len();
        Ok((line, token))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        let (line, t) = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(line, format!("{what}: '{t}' is not a finite number"))),
        }
    }
    /// A header count (of `what`: "cameras", "points", "observations") and its line; at most
    /// [`MAX_BAL_COUNT`].
    fn count(&mut self, what: &'static str) -> Result<(usize, usize)> {
        let (line, t) = self.next(&format!("the number of {what}"))?;
        let count: u128 = t.parse().map_err(|_| {
            self.err(
                line,
                format!("header number of {what}: '{t}' is not a non-negative integer"),
            )
        })?;
        let fits = usize::try_from(count).ok().filter(|n| *n <= MAX_BAL_COUNT);
        let too_many = || SolveError::BalCount {
            path: self.path.to_path_buf(),
            line,
            what,
            count,
            limit: MAX_BAL_COUNT,
        };
        fits.map(|n| (n, line)).ok_or_else(too_many)
    }

    fn index(&mut self, what: &str, len: usize) -> Result<usize> {
        let (line, t) = self.next(what)?;
        let v = t
            .parse::<usize>()
            .map_err(|_| self.err(line, format!("{what}: '{t}' is not a non-negative integer")))?;
        if v >= len {
            return Err(self.err(
                line,
                format!("{what} {v} is out of range (the header says {len})"),
            ));
        }
        Ok(v)
    }
}

/// Reads a BAL text file (not compressed) within [`MAX_BAL_MEMORY_BYTES`]; see
/// [`read_bal_with_limit`].
pub fn read_bal(path: impl AsRef<Path>) -> Result<BalProblem> {
    read_bal_with_limit(path, MAX_BAL_MEMORY_BYTES)
}

/// Reads a BAL text file (not compressed) whose problem needs at most `max_memory_bytes`
/// (checked on the file's size before it is read, then as [`parse_bal_with_limit`]). Errors
/// name the line: a bad header, a bad number, an index out of range, a truncated file or data
/// after the last point.
pub fn read_bal_with_limit(path: impl AsRef<Path>, max_memory_bytes: u64) -> Result<BalProblem> {
    let path = path.as_ref();
    let cannot_read = |e: std::io::Error| SolveError::Bal {
        path: path.to_path_buf(),
        line: 0,
        reason: format!("cannot read the file: {e}"),
    };
    let size = std::fs::metadata(path).map_err(cannot_read)?.len();
    check_memory(
        path,
        || format!("the file ({size} bytes)"),
        size,
        max_memory_bytes,
    )?;
    let text = std::fs::read_to_string(path).map_err(cannot_read)?;
    parse_bal_with_limit(path, &text, max_memory_bytes)
}

/// [`SolveError::BalMemory`] when `estimate_bytes` exceeds `limit_bytes`.
fn check_memory(
    path: &Path,
    what: impl FnOnce() -> String,
    estimate_bytes: u64,
    limit_bytes: u64,
) -> Result<()> {
    if estimate_bytes <= limit_bytes {
        return Ok(());
    }
    Err(SolveError::BalMemory {
        path: path.to_path_buf(),
        what: what(),
        estimate_bytes,
        limit_bytes,
    })
}

/// Parses BAL text within [`MAX_BAL_MEMORY_BYTES`]; `path` is only used in error messages.
pub fn parse_bal(path: &Path, text: &str) -> Result<BalProblem> {
    parse_bal_with_limit(path, text, MAX_BAL_MEMORY_BYTES)
}

/// Parses BAL text; `path` is only used in error messages. Before allocating, the header's
/// counts must each be at most [`MAX_BAL_COUNT`], their numbers must fit in the text after the
/// header (each number takes at least one character and one separator), and
/// [`bal_memory_estimate`] plus the text must be at most `max_memory_bytes`.
pub fn parse_bal_with_limit(path: &Path, text: &str, max_memory_bytes: u64) -> Result<BalProblem> {
    let mut tk = Tokens::new(path, text);
    let (nc, _) = tk.count("cameras")?;
    let (np, _) = tk.count("points")?;
    let (no, line) = tk.count("observations")?;
    let rest = text.len().saturating_sub(tk.offset());
    let numbers = 4 * no as u128 + 9 * nc as u128 + 3 * np as u128;
    if 2 * numbers > rest as u128 + 1 {
        return Err(tk.err(line, format!(
            "the header promises {nc} cameras, {np} points and {no} observations, {numbers} numbers that need at least {} bytes, but {rest} bytes follow the header; the file is truncated or its counts are wrong",
            2 * numbers - 1
        )));
    }
    let estimate = bal_memory_estimate(nc, np, no).saturating_add(text.len() as u64);
    let what = || format!("the problem ({nc} cameras, {np} points, {no} observations)");
    check_memory(path, what, estimate, max_memory_bytes)?;
    let mut out = BalProblem {
        cameras: Vec::with_capacity(nc),
        points: Vec::with_capacity(np),
        observations: Vec::with_capacity(no),
    };
    for k in 0..no {
        let camera = tk.index(&format!("observation {k} camera index"), nc)?;
        let point = tk.index(&format!("observation {k} point index"), np)?;
        let x = tk.f64(&format!("observation {k} x"))?;
        let y = tk.f64(&format!("observation {k} y"))?;
        out.observations.push(BalObservation {
            camera,
            point,
            xy: Vector2::new(x, y),
        });
    }
    for k in 0..nc {
        let mut c = [0.0; 9];
        for (i, v) in c.iter_mut().enumerate() {
            *v = tk.f64(&format!("camera {k} parameter {i}"))?;
        }
        out.cameras.push(c);
    }
    for k in 0..np {
        let x = tk.f64(&format!("point {k} x"))?;
        let y = tk.f64(&format!("point {k} y"))?;
        let z = tk.f64(&format!("point {k} z"))?;
        out.points.push(Vector3::new(x, y, z));
    }
    if let Some((line, t)) = tk.iter.next() {
        return Err(tk.err(
            line,
            format!(
                "unexpected data '{t}' after the last point; the counts in the header are wrong"
            ),
        ));
    }
    Ok(out)
}

impl BalProblem {
    /// `0.5 * sum |p' - obs|^2` evaluated with BAL's own formula (pixels); observations of a
    /// point at or behind BAL's camera (P.z >= 0) are skipped.
    pub fn reprojection_cost(&self) -> f64 {
        let mut cost = 0.0;
        for o in &self.observations {
            let (Some(c), Some(x)) = (self.cameras.get(o.camera), self.points.get(o.point)) else {
                continue;
            };
            let Some(pred) = bal_project(c, x) else {
                continue;
            };
            cost += 0.5 * (pred - o.xy).norm_squared();
        }
        cost
    }

    /// `0.5 * sum |p' - obs|^2` with BAL's formula over every observation, including those
    /// behind the camera (what Ceres reports as the initial cost).
    pub fn reprojection_cost_all(&self) -> f64 {
        let mut cost = 0.0;
        for o in &self.observations {
            let (Some(c), Some(x)) = (self.cameras.get(o.camera), self.points.get(o.point)) else {
                continue;
            };
            let r = angle_axis_to_matrix(&Vector3::new(c[0], c[1], c[2]));
            let p = r * x + Vector3::new(c[3], c[4], c[5]);
            let q = Vector2::new(-p.x / p.z, -p.y / p.z);
            let r2 = q.norm_squared();
            let pred = q * (c[6] * (1.0 + c[7] * r2 + c[8] * r2 * r2));
            cost += 0.5 * (pred - o.xy).norm_squared();
        }
        cost
    }

    /// Indices of the observations whose point is at or behind BAL's camera (`P.z >= 0`) at
    /// the current values. BAL's formula still "projects" them (mirrored); collinear's
    /// perspective models do not.
    pub fn behind_camera(&self) -> Vec<usize> {
        self.observations
            .iter()
            .enumerate()
            .filter(
                |(_, o)| match (self.cameras.get(o.camera), self.points.get(o.point)) {
                    (Some(c), Some(x)) => bal_project(c, x).is_none(),
                    _ => true,
                },
            )
            .map(|(k, _)| k)
            .collect()
    }

    /// The equivalent collinear problem (see the module documentation): one Brown-k2
    /// intrinsics block and one pose per camera, unit sigmas.
    ///
    /// Observations listed by [`BalProblem::behind_camera`] are left out (a perspective
    /// camera cannot see them; Ceres keeps them, so costs then differ by their share), then
    /// the single remaining observation of a point seen only once (it would be undetermined);
    /// points without observations are held fixed. BAL scenes have no datum: solve them with
    /// [`crate::Datum::InnerConstraints`]. Errors: a focal length <= 0.
    pub fn to_problem(&self) -> Result<Problem> {
        let max_px = self
            .observations
            .iter()
            .map(|o| o.xy.amax())
            .fold(1.0, f64::max);
        let side = (2.0 * max_px.ceil() + 1.0).min(f64::from(u32::MAX)) as u32;
        let size = ImageSize {
            width: side,
            height: side,
        };
        let model = LensModel::Brown {
            radial: 2,
            decentering: false,
            affinity: false,
        };
        let mut problem = Problem::default();
        for (k, c) in self.cameras.iter().enumerate() {
            let camera = Camera::new(model, vec![c[6], 0.0, 0.0, c[7], c[8]], size)
                .map_err(|e| crate::error::invalid(format!("BAL camera {k}"), e.to_string()))?;
            problem.intrinsics.push(IntrinsicsBlock {
                camera,
                fixed: vec![false, true, true, false, false],
                prior: None,
            });
            let r = flip() * angle_axis_to_matrix(&Vector3::new(c[0], c[1], c[2]));
            let t = flip() * Vector3::new(c[3], c[4], c[5]);
            problem.poses.push(PoseBlock::free(Rigid3::new(r, t)));
        }
        problem.points = self.points.iter().map(|p| PointBlock::free(*p)).collect();
        let behind = self.behind_camera();
        let mut skip = vec![false; self.observations.len()];
        for k in behind {
            if let Some(s) = skip.get_mut(k) {
                *s = true;
            }
        }
        problem.observations = self
            .observations
            .iter()
            .zip(&skip)
            .filter(|(_, s)| !**s)
            .map(|(o, _)| Observation {
                intrinsics: o.camera,
                pose: o.camera,
                point: o.point,
                px: Vector2::new(o.xy.x, -o.xy.y),
                sigma_px: 1.0,
            })
            .collect();
        let mut seen = vec![0usize; problem.points.len()];
        for o in &problem.observations {
            if let Some(v) = seen.get_mut(o.point) {
                *v += 1;
            }
        }
        // A point seen once would be undetermined: drop that observation too (it can be
        // fitted exactly, so the optimal cost hardly changes), and hold unseen points fixed.
        problem
            .observations
            .retain(|o| seen.get(o.point).is_some_and(|n| *n >= 2));
        for (p, n) in problem.points.iter_mut().zip(seen) {
            if n < 2 {
                p.fixed = [true; 3];
            }
        }
        Ok(problem)
    }

    /// The BAL content of a problem made by [`BalProblem::to_problem`] (cameras, points and
    /// observations mapped back). Errors when an intrinsics block is not Brown-k2 with
    /// `cx = cy = 0`, or when a pose's intrinsics differ from its index.
    pub fn from_problem(problem: &Problem) -> Result<BalProblem> {
        let mut out = BalProblem::default();
        for (k, (b, p)) in problem.intrinsics.iter().zip(&problem.poses).enumerate() {
            let prm = &b.camera.params;
            let ok = matches!(
                b.camera.model,
                LensModel::Brown {
                    radial: 2,
                    decentering: false,
                    affinity: false
                }
            ) && prm.len() == 5
                && prm[1] == 0.0
                && prm[2] == 0.0;
            if !ok {
                return Err(crate::error::invalid(
                    format!("intrinsics block {k}"),
                    "BAL needs brown-k2 cameras with cx = cy = 0",
                ));
            }
            let r = matrix_to_angle_axis(&(flip() * p.cam_from_world.rotation));
            let t = flip() * p.cam_from_world.translation;
            out.cameras
                .push([r.x, r.y, r.z, t.x, t.y, t.z, prm[0], prm[3], prm[4]]);
        }
        out.points = problem.points.iter().map(|p| p.p_in_world).collect();
        for (k, o) in problem.observations.iter().enumerate() {
            if o.intrinsics != o.pose {
                return Err(crate::error::invalid(
                    format!("observation {k}"),
                    "BAL needs one intrinsics block per pose (intrinsics index = pose index)",
                ));
            }
            out.observations.push(BalObservation {
                camera: o.pose,
                point: o.point,
                xy: Vector2::new(o.px.x, -o.px.y),
            });
        }
        Ok(out)
    }

    /// BAL text of this problem (full precision).
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} {} {}",
            self.cameras.len(),
            self.points.len(),
            self.observations.len()
        );
        for o in &self.observations {
            let _ = writeln!(s, "{} {} {:e} {:e}", o.camera, o.point, o.xy.x, o.xy.y);
        }
        for c in &self.cameras {
            for v in c {
                let _ = writeln!(s, "{v:e}");
            }
        }
        for p in &self.points {
            let _ = writeln!(s, "{:e}\n{:e}\n{:e}", p.x, p.y, p.z);
        }
        s
    }

    /// Writes the file whole or not at all (temporary file beside it, then rename).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let io = |e: std::io::Error| SolveError::Bal {
            path: path.to_path_buf(),
            line: 0,
            reason: format!("cannot write: {e}"),
        };
        let tmp = path.with_extension("tmp-collinear");
        std::fs::write(&tmp, self.to_text()).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}

/// BAL's projection of point `x` by camera `c`; `None` when `P.z >= 0` (behind BAL's camera).
pub fn bal_project(c: &[f64; 9], x: &Vector3<f64>) -> Option<Vector2<f64>> {
    let r = angle_axis_to_matrix(&Vector3::new(c[0], c[1], c[2]));
    let p = r * x + Vector3::new(c[3], c[4], c[5]);
    if !(p.z < 0.0) {
        return None;
    }
    let q = Vector2::new(-p.x / p.z, -p.y / p.z);
    let r2 = q.norm_squared();
    Some(q * (c[6] * (1.0 + c[7] * r2 + c[8] * r2 * r2)))
}
