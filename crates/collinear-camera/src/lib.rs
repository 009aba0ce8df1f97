//! collinear-camera: lens models with projection, unprojection, analytic Jacobians and
//! conversions.
//!
//! Conventions (see `docs/conventions.md`): camera frame x right, y down, z forward; pixel
//! (0, 0) is the centre of the top-left pixel, u right, v down; "normalised" coordinates are
//! (x/z, y/z); Jacobians put the dependent variables on the rows and parameters in
//! [`LensModel::param_names`] order. Parameters are in pixels / on normalised coordinates; the
//! photogrammetric millimetre view is [`photogrammetric`].
//!
//! The lens-model table is [`LensModel`]; each model's mathematics is in its module:
//! [`pinhole`], [`opencv`], [`brown`], [`kannala_brandt`], [`double_sphere`], [`eucm`], [`mei`],
//! [`splined`].

// Library code returns typed errors; a panic on user input is a bug.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]
// `!(x > 0.0)` is the deliberate NaN-rejecting form of every range check in this crate:
// NaN fails the comparison and so takes the error branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]

pub mod brown;
mod camera;
pub mod convert;
pub mod double_sphere;
mod error;
pub mod eucm;
pub mod fit;
pub mod kannala_brandt;
pub mod mei;
mod model;
pub mod opencv;
mod perspective;
pub mod photogrammetric;
pub mod pinhole;
mod projector;
pub mod splined;
#[cfg(test)]
mod test_models;

pub use camera::{Camera, ImageSize, Projection, UNPROJECT_TOLERANCE_PX};
pub use error::{CameraError, Result};
pub use model::{LensModel, OpenCvTerms, BROWN_MAX_RADIAL, KB_MAX_RADIAL, SPLINED_MAX_KNOTS};
pub use projector::Projector;
