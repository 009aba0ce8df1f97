//! The lens-model table.
//!
//! [`LensModel`] is the single list of lens models in collinear. Names, parameter names and
//! counts, parameter groups, capability flags and name parsing are all derived from it (and
//! [`LensModel::all`] enumerates every expressible configuration, so parsing is the exact inverse
//! of [`LensModel::name`] by construction).
//!
//! All parameters are in pixels or act on normalised image coordinates (x/z, y/z of a camera-frame
//! point, x right, y down, z forward); none is in millimetres. The photogrammetric millimetre
//! view lives in [`crate::photogrammetric`].

use serde::{Deserialize, Serialize};

use crate::error::{CameraError, Result};

/// Which optional OpenCV coefficient groups are present.
///
/// Parameter order always follows OpenCV:
/// `fx fy cx cy k1 k2 p1 p2 [k3] [k4 k5 k6] [s1 s2 s3 s4] [tau_x tau_y]`,
/// so OpenCV's 4 (`k3 = false`), 5, 8 (rational), 12 (thin_prism) and 14 (tilt) coefficient
/// models are expressible. An absent group means its coefficients are zero and not parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct OpenCvTerms {
    /// Third radial coefficient k3 (r^6).
    pub k3: bool,
    /// Rational denominator k4 k5 k6.
    pub rational: bool,
    /// Thin-prism coefficients s1 s2 s3 s4.
    pub thin_prism: bool,
    /// Sensor tilt angles tau_x tau_y (radians).
    pub tilt: bool,
}

impl OpenCvTerms {
    /// OpenCV's coefficient-vector models by their length (4, 5, 8, 12 or 14 distortion
    /// coefficients, as in `cv::calibrateCamera`); `None` for any other length.
    pub fn from_num_coeffs(n: usize) -> Option<OpenCvTerms> {
        let t = |k3, rational, thin_prism, tilt| OpenCvTerms {
            k3,
            rational,
            thin_prism,
            tilt,
        };
        match n {
            4 => Some(t(false, false, false, false)),
            5 => Some(t(true, false, false, false)),
            8 => Some(t(true, true, false, false)),
            12 => Some(t(true, true, true, false)),
            14 => Some(t(true, true, true, true)),
            _ => None,
        }
    }

    /// Number of distortion coefficients (everything after fx fy cx cy).
    pub fn num_coeffs(&self) -> usize {
        4 + usize::from(self.k3)
            + usize::from(self.rational) * 3
            + usize::from(self.thin_prism) * 4
            + usize::from(self.tilt) * 2
    }

    /// The OpenCV coefficient-vector length this configuration corresponds to, if it is one of
    /// OpenCV's own (4, 5, 8, 12, 14).
    pub fn opencv_num_coeffs(&self) -> Option<usize> {
        let n = self.num_coeffs();
        (OpenCvTerms::from_num_coeffs(n) == Some(*self)).then_some(n)
    }
}

/// Start indices (into the parameter vector) of the optional OpenCV groups.
#[derive(Clone, Copy, Debug)]
pub(crate) struct OpenCvLayout {
    pub k3: Option<usize>,
    pub rational: Option<usize>,
    pub thin_prism: Option<usize>,
    pub tilt: Option<usize>,
}

impl OpenCvLayout {
    pub(crate) fn new(t: &OpenCvTerms) -> OpenCvLayout {
        let mut next = 8;
        let mut take = |present: bool, len: usize| {
            present.then(|| {
                let start = next;
                next += len;
                start
            })
        };
        OpenCvLayout {
            k3: take(t.k3, 1),
            rational: take(t.rational, 3),
            thin_prism: take(t.thin_prism, 4),
            tilt: take(t.tilt, 2),
        }
    }
}

/// Start indices (into the parameter vector) of the optional Brown groups.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BrownLayout {
    pub radial: usize,
    pub decentering: Option<usize>,
    pub affinity: Option<usize>,
}

impl BrownLayout {
    pub(crate) const RADIAL_START: usize = 3;

    pub(crate) fn new(radial: u8, decentering: bool, affinity: bool) -> BrownLayout {
        let radial = usize::from(radial);
        let dec = Self::RADIAL_START + radial;
        let aff = dec + 2 * usize::from(decentering);
        BrownLayout {
            radial,
            decentering: decentering.then_some(dec),
            affinity: affinity.then_some(aff),
        }
    }
}

/// Largest number of radial terms of the Brown model (K1..K7, r^2 .. r^14).
pub const BROWN_MAX_RADIAL: u8 = 7;

const BROWN_K_NAMES: [&str; 7] = ["K1", "K2", "K3", "K4", "K5", "K6", "K7"];

/// A lens model: how a camera-frame point (x right, y down, z forward) maps to a pixel
/// ((0, 0) = centre of the top-left pixel, u right, v down).
///
/// Parameter order of every model is [`LensModel::param_names`]; Jacobians with respect to the
/// parameters use the same order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LensModel {
    /// `fx fy cx cy [skew]`: u = fx*x + skew*y + cx, v = fy*y + cy (x, y normalised).
    Pinhole {
        /// Whether the skew parameter is present (otherwise it is zero).
        skew: bool,
    },
    /// Photogrammetric pinhole with one principal distance c in pixels (square pixels):
    /// `c cx cy`, u = c*x + cx, v = c*y + cy.
    PinholeSquare,
    /// OpenCV's distortion model (see [`crate::opencv`]).
    OpenCv(OpenCvTerms),
    /// Brown-Conrady in the projection (distorting) direction, on normalised coordinates:
    /// params `c cx cy K1..K{radial} [P1 P2] [B1 B2]`, radial in 0..=7 (see [`crate::brown`]).
    Brown {
        /// Number of radial terms K1..K{radial}, 0..=7.
        radial: u8,
        /// Whether decentering P1 P2 are present.
        decentering: bool,
        /// Whether affinity/shear B1 B2 are present.
        affinity: bool,
    },
    /// Kannala-Brandt: `fx fy cx cy k1..k{radial} [p1 p2]`, radial in 1..=6;
    /// theta = atan2(sqrt(x^2+y^2), z), theta_d = theta (1 + k1 theta^2 + ...), optional
    /// OpenCV-style decentering on (xd, yd); valid for theta < pi (beyond 90 degrees)
    /// (see [`crate::kannala_brandt`]). [`LensModel::KB4`] (radial 4, no decentering) is
    /// OpenCV's `cv::fisheye`.
    KannalaBrandt {
        /// Number of radial terms k1..k{radial}, 1..=6.
        radial: u8,
        /// Whether decentering p1 p2 are present.
        decentering: bool,
    },
    /// Double Sphere (Usenko, Demmel, Cremers 2018): `fx fy cx cy xi alpha`
    /// (see [`crate::double_sphere`]).
    DoubleSphere,
    /// Extended Unified Camera Model (Khomenko et al. 2016): `fx fy cx cy alpha beta`
    /// (see [`crate::eucm`]).
    Eucm,
    /// Unified model with radial-tangential distortion (Mei, OpenCV's `cv::omnidir` without
    /// skew): `fx fy cx cy xi k1 k2 p1 p2` (see [`crate::mei`]).
    Mei,
    /// mrcal's `LENSMODEL_SPLINED_STEREOGRAPHIC`: the stereographic projection plus a B-spline
    /// correction over an `nx` x `ny` knot grid; params `fx fy cx cy` then `sx_i_j sy_i_j` at
    /// knot column i, row j, row by row (i fastest), as mrcal stores them (see
    /// [`crate::splined`]). Valid configurations: order 2 with nx, ny >= 3 or order 3 with
    /// nx, ny >= 4, both at most [`SPLINED_MAX_KNOTS`], and fov_x_deg in 1..=359.
    SplinedStereographic {
        /// Degree of the B-spline: 2 (quadratic) or 3 (cubic).
        order: u8,
        /// Knots across (x).
        nx: u16,
        /// Knots down (y).
        ny: u16,
        /// Horizontal field of view (degrees) the knots span; their spacing follows from it.
        fov_x_deg: u16,
    },
}

/// Largest number of knots of a splined model along either axis.
pub const SPLINED_MAX_KNOTS: u16 = 64;

/// The representative splined configurations of [`LensModel::all`]: mrcal's documentation
/// example (order 2, 4 x 3 knots, 200 degrees), a 16 x 12 cubic grid over 150 degrees and
/// mrcal's recommended dense 30 x 20 cubic grid over 170 degrees.
const SPLINED_EXAMPLES: [(u8, u16, u16, u16); 3] =
    [(2, 4, 3, 200), (3, 16, 12, 150), (3, 30, 20, 170)];

/// Largest number of radial terms of the Kannala-Brandt model (k1..k6, theta^3 .. theta^13).
pub const KB_MAX_RADIAL: u8 = 6;

const KB_K_NAMES: [&str; 6] = ["k1", "k2", "k3", "k4", "k5", "k6"];

impl LensModel {
    /// OpenCV's `cv::fisheye` (Kannala-Brandt with k1..k4, no decentering), named
    /// "kannala-brandt".
    pub const KB4: LensModel = LensModel::KannalaBrandt {
        radial: 4,
        decentering: false,
    };

    /// Every expressible lens model, in a fixed order (the table that tests and name parsing
    /// iterate over), except that of the splined models (one per grid) only a few
    /// representative configurations are listed; every valid one parses by name.
    pub fn all() -> Vec<LensModel> {
        let mut out = vec![
            LensModel::Pinhole { skew: false },
            LensModel::Pinhole { skew: true },
            LensModel::PinholeSquare,
        ];
        for bits in 0..16u8 {
            out.push(LensModel::OpenCv(OpenCvTerms {
                k3: bits & 1 != 0,
                rational: bits & 2 != 0,
                thin_prism: bits & 4 != 0,
                tilt: bits & 8 != 0,
            }));
        }
        for radial in 0..=BROWN_MAX_RADIAL {
            for (decentering, affinity) in
                [(false, false), (true, false), (false, true), (true, true)]
            {
                out.push(LensModel::Brown {
                    radial,
                    decentering,
                    affinity,
                });
            }
        }
        for radial in 1..=KB_MAX_RADIAL {
            for decentering in [false, true] {
                out.push(LensModel::KannalaBrandt {
                    radial,
                    decentering,
                });
            }
        }
        out.extend([LensModel::DoubleSphere, LensModel::Eucm, LensModel::Mei]);
        out.extend(SPLINED_EXAMPLES.map(|(order, nx, ny, fov_x_deg)| {
            LensModel::SplinedStereographic {
                order,
                nx,
                ny,
                fov_x_deg,
            }
        }));
        out
    }

    /// Stable text name: "pinhole", "pinhole-skew", "pinhole-square", "opencv4", "opencv5",
    /// "opencv8", "opencv12", "opencv14", "opencv(k3,rational,tilt)"-style for other OpenCV
    /// combinations (groups in parameter order; "opencv()" cannot occur since that is opencv4),
    /// "brown-k3", "brown-k3-p", "brown-k5-p-b", "brown-k0-b", ..., "kannala-brandt" (KB4, as
    /// `cv::fisheye`), "kb-k1" .. "kb-k6" and "kb-k1-p" .. "kb-k6-p" for the other
    /// Kannala-Brandt variants, "double-sphere", "eucm", "mei",
    /// "splined-stereographic-o3-16x12-fov150" (order, nx x ny knots, fov_x_deg).
    pub fn name(&self) -> String {
        match self {
            LensModel::Pinhole { skew: false } => "pinhole".to_string(),
            LensModel::Pinhole { skew: true } => "pinhole-skew".to_string(),
            LensModel::PinholeSquare => "pinhole-square".to_string(),
            LensModel::OpenCv(t) => opencv_name(t),
            LensModel::Brown {
                radial,
                decentering,
                affinity,
            } => {
                let mut s = format!("brown-k{radial}");
                if *decentering {
                    s.push_str("-p");
                }
                if *affinity {
                    s.push_str("-b");
                }
                s
            }
            LensModel::KannalaBrandt {
                radial: 4,
                decentering: false,
            } => "kannala-brandt".to_string(),
            LensModel::KannalaBrandt {
                radial,
                decentering,
            } => {
                let mut s = format!("kb-k{radial}");
                if *decentering {
                    s.push_str("-p");
                }
                s
            }
            LensModel::DoubleSphere => "double-sphere".to_string(),
            LensModel::Eucm => "eucm".to_string(),
            LensModel::Mei => "mei".to_string(),
            LensModel::SplinedStereographic {
                order,
                nx,
                ny,
                fov_x_deg,
            } => format!("{SPLINED_PREFIX}o{order}-{nx}x{ny}-fov{fov_x_deg}"),
        }
    }

    /// Inverse of [`LensModel::name`]; also accepts "kb-k4" as another name of
    /// "kannala-brandt" (KB4). A splined name must be the canonical one of a valid
    /// configuration (no leading zeros). The error lists the accepted names.
    pub fn from_name(name: &str) -> Result<LensModel> {
        if name == "kb-k4" {
            return Ok(LensModel::KB4);
        }
        if let Some(model) = parse_splined(name) {
            return Ok(model);
        }
        LensModel::all()
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| CameraError::UnknownModel {
                name: name.to_string(),
                known: "pinhole, pinhole-skew, pinhole-square, opencv4, opencv5, opencv8, \
                        opencv12, opencv14, opencv(<groups>) with groups a comma-separated \
                        subset of k3,rational,thin_prism,tilt in that order, \
                        brown-k<0..7>[-p][-b], kannala-brandt (= kb-k4), kb-k<1..6>[-p], \
                        double-sphere, eucm, mei, splined-stereographic-o<2|3>-<nx>x<ny>-fov<deg> \
                        (order 2: nx, ny >= 3; order 3: >= 4; at most 64 knots; deg 1..359)"
                    .to_string(),
            })
    }

    /// Number of parameters (the length of [`LensModel::param_names`]).
    pub fn num_params(&self) -> usize {
        match self {
            LensModel::Pinhole { skew } => 4 + usize::from(*skew),
            LensModel::PinholeSquare => 3,
            LensModel::OpenCv(t) => 4 + t.num_coeffs(),
            LensModel::Brown {
                radial,
                decentering,
                affinity,
            } => {
                3 + usize::from(*radial)
                    + 2 * usize::from(*decentering)
                    + 2 * usize::from(*affinity)
            }
            LensModel::KannalaBrandt {
                radial,
                decentering,
            } => 4 + usize::from(*radial) + 2 * usize::from(*decentering),
            LensModel::DoubleSphere | LensModel::Eucm => 6,
            LensModel::Mei => 9,
            LensModel::SplinedStereographic { nx, ny, .. } => {
                4 + 2 * usize::from(*nx) * usize::from(*ny)
            }
        }
    }

    /// Parameter names in parameter-vector order, e.g. `["fx","fy","cx","cy","k1",...]`;
    /// Brown uses `"c","cx","cy","K1".."K7","P1","P2","B1","B2"`.
    pub fn param_names(&self) -> Vec<&'static str> {
        match self {
            LensModel::Pinhole { skew } => {
                let mut v = vec!["fx", "fy", "cx", "cy"];
                if *skew {
                    v.push("skew");
                }
                v
            }
            LensModel::PinholeSquare => vec!["c", "cx", "cy"],
            LensModel::OpenCv(t) => {
                let mut v = vec!["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"];
                if t.k3 {
                    v.push("k3");
                }
                if t.rational {
                    v.extend(["k4", "k5", "k6"]);
                }
                if t.thin_prism {
                    v.extend(["s1", "s2", "s3", "s4"]);
                }
                if t.tilt {
                    v.extend(["tau_x", "tau_y"]);
                }
                v
            }
            LensModel::Brown {
                radial,
                decentering,
                affinity,
            } => {
                let mut v = vec!["c", "cx", "cy"];
                let n = usize::from(*radial).min(BROWN_K_NAMES.len());
                v.extend(BROWN_K_NAMES.iter().take(n));
                if *decentering {
                    v.extend(["P1", "P2"]);
                }
                if *affinity {
                    v.extend(["B1", "B2"]);
                }
                v
            }
            LensModel::KannalaBrandt {
                radial,
                decentering,
            } => {
                let mut v = vec!["fx", "fy", "cx", "cy"];
                let n = usize::from(*radial).min(KB_K_NAMES.len());
                v.extend(KB_K_NAMES.iter().take(n));
                if *decentering {
                    v.extend(["p1", "p2"]);
                }
                v
            }
            LensModel::DoubleSphere => vec!["fx", "fy", "cx", "cy", "xi", "alpha"],
            LensModel::Eucm => vec!["fx", "fy", "cx", "cy", "alpha", "beta"],
            LensModel::Mei => vec!["fx", "fy", "cx", "cy", "xi", "k1", "k2", "p1", "p2"],
            LensModel::SplinedStereographic { nx, ny, .. } => {
                let mut v = vec!["fx", "fy", "cx", "cy"];
                v.extend(spline_names(*nx, *ny));
                v
            }
        }
    }

    /// Whether points with z <= 0 (camera frame, z forward) can be projected, for suitable
    /// parameters: true for the wide-angle models (Kannala-Brandt, valid up to theta < pi;
    /// Double Sphere, EUCM and Mei, valid to a parameter-dependent angle that may exceed 90
    /// degrees; the splined stereographic model, which sees every direction but straight
    /// back), which do not go through normalised coordinates (x/z, y/z).
    pub fn can_project_behind_camera(&self) -> bool {
        matches!(
            self,
            LensModel::KannalaBrandt { .. }
                | LensModel::DoubleSphere
                | LensModel::Eucm
                | LensModel::Mei
                | LensModel::SplinedStereographic { .. }
        )
    }

    /// Whether the configuration is one the model accepts: Kannala-Brandt radial terms in
    /// 1..=6 and a splined grid as [`LensModel::SplinedStereographic`] says; `Err` says why
    /// not.
    pub fn check_config(&self) -> std::result::Result<(), String> {
        match *self {
            LensModel::KannalaBrandt { radial, .. } if !(1..=KB_MAX_RADIAL).contains(&radial) => {
                Err(format!("kannala-brandt radial terms 1..={KB_MAX_RADIAL}"))
            }
            LensModel::SplinedStereographic {
                order,
                nx,
                ny,
                fov_x_deg,
            } => check_splined(order, nx, ny, fov_x_deg),
            _ => Ok(()),
        }
    }

    /// Indices (into the parameters) of the focal length(s): fx, fy or c, in pixels.
    pub fn focal_indices(&self) -> Vec<usize> {
        (0..self.num_focal()).collect()
    }

    /// Number of focal-length parameters; they come first in every model.
    pub(crate) fn num_focal(&self) -> usize {
        match self {
            LensModel::PinholeSquare | LensModel::Brown { .. } => 1,
            _ => 2,
        }
    }

    /// Indices (into the parameters) of the principal point cx, cy, in pixels.
    pub fn principal_point_indices(&self) -> Vec<usize> {
        let f = self.num_focal();
        vec![f, f + 1]
    }

    /// Indices of every other parameter: distortion and the additional parameters (skew of
    /// the pinhole model and Brown's affinity B1 B2 count here, as they do in photogrammetric
    /// self-calibration).
    pub fn distortion_indices(&self) -> Vec<usize> {
        (self.num_focal() + 2..self.num_params()).collect()
    }

    /// Whether the model is a perspective model: one that maps normalised coordinates
    /// (x/z, y/z) to pixels and so needs z > 0.
    pub fn is_perspective(&self) -> bool {
        !self.can_project_behind_camera()
    }
}

const SPLINED_PREFIX: &str = "splined-stereographic-";

fn check_splined(order: u8, nx: u16, ny: u16, fov_x_deg: u16) -> std::result::Result<(), String> {
    let min = match order {
        2 => 3,
        3 => 4,
        _ => return Err(format!("splined order {order} is not 2 or 3")),
    };
    let knots_ok = |n: u16| (min..=SPLINED_MAX_KNOTS).contains(&n);
    if !(knots_ok(nx) && knots_ok(ny)) {
        return Err(format!(
            "a splined grid of order {order} needs {min}..={SPLINED_MAX_KNOTS} knots along each \
             axis, not {nx} x {ny}"
        ));
    }
    if !(1..=359).contains(&fov_x_deg) {
        return Err(format!(
            "splined fov_x_deg {fov_x_deg} is outside 1..=359 (the stereographic plane ends at \
             360 degrees)"
        ));
    }
    Ok(())
}

/// The splined model of a canonical name ("splined-stereographic-o3-16x12-fov150") of a valid
/// configuration.
fn parse_splined(name: &str) -> Option<LensModel> {
    let rest = name.strip_prefix(SPLINED_PREFIX)?.strip_prefix('o')?;
    let (order, rest) = rest.split_once('-')?;
    let (grid, fov) = rest.split_once("-fov")?;
    let (nx, ny) = grid.split_once('x')?;
    let model = LensModel::SplinedStereographic {
        order: order.parse().ok()?,
        nx: nx.parse().ok()?,
        ny: ny.parse().ok()?,
        fov_x_deg: fov.parse().ok()?,
    };
    (model.check_config().is_ok() && model.name() == name).then_some(model)
}

/// `sx_i_j sy_i_j` for knot column i, row j, row by row (i fastest): the names of the spline
/// values of an `nx` x `ny` grid, from one table built on first use.
fn spline_names(nx: u16, ny: u16) -> impl Iterator<Item = &'static str> {
    static NAMES: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    let max = usize::from(SPLINED_MAX_KNOTS);
    let table = NAMES.get_or_init(|| {
        (0..max)
            .flat_map(|j| {
                (0..max).flat_map(move |i| [format!("sx_{i}_{j}"), format!("sy_{i}_{j}")])
            })
            .collect()
    });
    let (nx, ny) = (usize::from(nx).min(max), usize::from(ny).min(max));
    (0..ny).flat_map(move |j| {
        table[2 * j * max..2 * (j * max + nx)]
            .iter()
            .map(String::as_str)
    })
}

fn opencv_name(t: &OpenCvTerms) -> String {
    if let Some(n) = t.opencv_num_coeffs() {
        return format!("opencv{n}");
    }
    let groups: Vec<&str> = [
        (t.k3, "k3"),
        (t.rational, "rational"),
        (t.thin_prism, "thin_prism"),
        (t.tilt, "tilt"),
    ]
    .iter()
    .filter(|(present, _)| *present)
    .map(|(_, name)| *name)
    .collect();
    format!("opencv({})", groups.join(","))
}

impl std::fmt::Display for LensModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn name_round_trip_for_every_model() {
        let all = LensModel::all();
        assert_eq!(all.len(), 3 + 16 + 32 + 12 + 3 + SPLINED_EXAMPLES.len());
        for m in &all {
            let name = m.name();
            assert_eq!(LensModel::from_name(&name).unwrap(), *m, "{name}");
            assert_eq!(m.param_names().len(), m.num_params(), "{name}");
        }
        let mut names: Vec<String> = all.iter().map(|m| m.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len(), "names must be unique");
    }

    #[test]
    fn well_known_names() {
        let ocv = |n| LensModel::OpenCv(OpenCvTerms::from_num_coeffs(n).unwrap());
        assert_eq!(ocv(4).name(), "opencv4");
        assert_eq!(ocv(5).name(), "opencv5");
        assert_eq!(ocv(8).name(), "opencv8");
        assert_eq!(ocv(12).name(), "opencv12");
        assert_eq!(ocv(14).name(), "opencv14");
        for n in [4, 5, 8, 12, 14] {
            assert_eq!(ocv(n).num_params(), 4 + n);
        }
        let odd = LensModel::OpenCv(OpenCvTerms {
            k3: true,
            rational: true,
            thin_prism: false,
            tilt: true,
        });
        assert_eq!(odd.name(), "opencv(k3,rational,tilt)");
        let brown = |radial, decentering, affinity| LensModel::Brown {
            radial,
            decentering,
            affinity,
        };
        assert_eq!(brown(3, false, false).name(), "brown-k3");
        assert_eq!(brown(3, true, false).name(), "brown-k3-p");
        assert_eq!(brown(5, true, true).name(), "brown-k5-p-b");
        assert_eq!(
            brown(7, true, true).param_names(),
            ["c", "cx", "cy", "K1", "K2", "K3", "K4", "K5", "K6", "K7", "P1", "P2", "B1", "B2"]
        );
        assert_eq!(LensModel::KB4.name(), "kannala-brandt");
        assert_eq!(
            LensModel::KB4.param_names(),
            ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
        );
        assert_eq!(LensModel::from_name("kb-k4").unwrap(), LensModel::KB4);
        let kb = |radial, decentering| LensModel::KannalaBrandt {
            radial,
            decentering,
        };
        assert_eq!(kb(4, true).name(), "kb-k4-p");
        assert_eq!(kb(1, false).name(), "kb-k1");
        assert_eq!(
            kb(6, true).param_names(),
            ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2"]
        );
        assert!(LensModel::from_name("kb-k7").is_err());
        assert!(LensModel::from_name("kb-k0").is_err());
        assert_eq!(LensModel::DoubleSphere.name(), "double-sphere");
        assert_eq!(LensModel::Eucm.name(), "eucm");
        assert_eq!(LensModel::Mei.name(), "mei");
        for m in [
            LensModel::DoubleSphere,
            LensModel::Eucm,
            LensModel::Mei,
            kb(2, true),
        ] {
            assert!(m.can_project_behind_camera() && !m.is_perspective(), "{m}");
        }
        assert_eq!(LensModel::Pinhole { skew: true }.name(), "pinhole-skew");
    }

    #[test]
    fn splined_names_and_parameters() {
        let m = LensModel::from_name("splined-stereographic-o3-16x12-fov150").unwrap();
        assert_eq!(
            m,
            LensModel::SplinedStereographic {
                order: 3,
                nx: 16,
                ny: 12,
                fov_x_deg: 150
            }
        );
        assert_eq!(m.num_params(), 4 + 2 * 16 * 12);
        let names = m.param_names();
        assert_eq!(
            names[..8],
            ["fx", "fy", "cx", "cy", "sx_0_0", "sy_0_0", "sx_1_0", "sy_1_0"]
        );
        // knot (i, j) = (3, 2) holds params 4 + 2 (2 * 16 + 3) and the next
        assert_eq!(names[4 + 2 * (2 * 16 + 3)], "sx_3_2");
        assert_eq!(names[5 + 2 * (2 * 16 + 3)], "sy_3_2");
        assert_eq!(names.last(), Some(&"sy_15_11"));
        assert!(m.can_project_behind_camera() && !m.is_perspective());
        assert_eq!(m.distortion_indices().len(), 2 * 16 * 12);
        // a config outside the valid range, or a non-canonical spelling, is not a name
        for bad in [
            "splined-stereographic-o4-16x12-fov150",
            "splined-stereographic-o3-3x12-fov150",
            "splined-stereographic-o2-2x3-fov150",
            "splined-stereographic-o3-65x12-fov150",
            "splined-stereographic-o3-16x12-fov360",
            "splined-stereographic-o3-16x12-fov0",
            "splined-stereographic-o3-016x12-fov150",
            "splined-stereographic-o3-16x12-fov150-",
            "splined-stereographic-o3-16x12",
        ] {
            assert!(LensModel::from_name(bad).is_err(), "{bad}");
        }
        let max = LensModel::SplinedStereographic {
            order: 2,
            nx: SPLINED_MAX_KNOTS,
            ny: SPLINED_MAX_KNOTS,
            fov_x_deg: 359,
        };
        assert_eq!(LensModel::from_name(&max.name()).unwrap(), max);
        let names = max.param_names();
        assert_eq!(names.len(), max.num_params());
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
    }

    #[test]
    fn unknown_name_lists_known_names() {
        let err = LensModel::from_name("opencv6").unwrap_err();
        match err {
            CameraError::UnknownModel { name, known } => {
                assert_eq!(name, "opencv6");
                assert!(known.contains("kannala-brandt") && known.contains("opencv8"));
                assert!(known.contains("double-sphere") && known.contains("kb-k<1..6>[-p]"));
            }
            other => panic!("wrong error {other:?}"),
        }
        assert!(LensModel::from_name("brown-k8").is_err());
        assert!(LensModel::from_name("opencv(tilt,k3)").is_err());
    }

    #[test]
    fn groups_partition_the_parameters() {
        for m in LensModel::all() {
            let mut all: Vec<usize> = m.focal_indices();
            all.extend(m.principal_point_indices());
            all.extend(m.distortion_indices());
            assert_eq!(all, (0..m.num_params()).collect::<Vec<_>>(), "{m}");
            let names = m.param_names();
            for i in m.focal_indices() {
                assert!(["fx", "fy", "c"].contains(&names[i]));
            }
            for i in m.principal_point_indices() {
                assert!(["cx", "cy"].contains(&names[i]));
            }
        }
    }

    #[test]
    fn layouts_match_param_names() {
        for m in LensModel::all() {
            let names = m.param_names();
            match m {
                LensModel::OpenCv(t) => {
                    let l = OpenCvLayout::new(&t);
                    if let Some(i) = l.k3 {
                        assert_eq!(names[i], "k3");
                    }
                    if let Some(i) = l.rational {
                        assert_eq!(names[i], "k4");
                    }
                    if let Some(i) = l.thin_prism {
                        assert_eq!(names[i], "s1");
                    }
                    if let Some(i) = l.tilt {
                        assert_eq!(names[i], "tau_x");
                    }
                }
                LensModel::Brown {
                    radial,
                    decentering,
                    affinity,
                } => {
                    let l = BrownLayout::new(radial, decentering, affinity);
                    if let Some(i) = l.decentering {
                        assert_eq!(names[i], "P1");
                    }
                    if let Some(i) = l.affinity {
                        assert_eq!(names[i], "B1");
                    }
                }
                _ => {}
            }
        }
    }
}
