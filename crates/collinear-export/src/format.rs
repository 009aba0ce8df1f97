//! Which lens models each single-camera export holds, and which of them to fit to a camera it
//! cannot hold.

use collinear_camera::{Camera, LensModel, OpenCvTerms};

use crate::basalt::basalt_model;
use crate::colmap::colmap_model;
use crate::kalibr::kalibr_model;
use crate::mrcal::mrcal_model;
use crate::opencv_form::opencv_form;
use crate::Result;

/// A single-camera export format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ExportFormat {
    /// OpenCV FileStorage YAML ([`crate::opencv_yaml`]): OpenCV's perspective models,
    /// cv::fisheye (KB4) and cv::omnidir (Mei).
    OpenCvYaml,
    /// OpenCV's stereo YAML of a rig ([`crate::opencv_stereo_yaml`]): OpenCV's perspective
    /// models and cv::fisheye.
    OpenCvStereo,
    /// COLMAP `cameras.txt` ([`crate::colmap_cameras_txt`]): pinhole, OPENCV, FULL_OPENCV,
    /// OPENCV_FISHEYE (KB4).
    Colmap,
    /// mrcal `.cameramodel` ([`crate::mrcal_cameramodel`]): LENSMODEL_PINHOLE, OPENCV4..12
    /// and SPLINED_STEREOGRAPHIC.
    Mrcal,
    /// Kalibr camchain ([`crate::kalibr_camchain`]): pinhole-radtan (opencv4), pinhole-equi
    /// (KB4), omni-radtan (Mei), ds-none, eucm-none.
    Kalibr,
    /// Basalt `calibration.json` ([`crate::basalt_calibration`]): pinhole, kb4, ds, eucm.
    Basalt,
}

/// opencv4 (4), opencv5 (5) or opencv8 (8 coefficients).
fn opencv(n: usize) -> LensModel {
    LensModel::OpenCv(OpenCvTerms {
        k3: n >= 5,
        rational: n >= 8,
        thin_prism: false,
        tilt: false,
    })
}

impl ExportFormat {
    /// The tool's name, as errors say it.
    pub fn name(&self) -> &'static str {
        match self {
            ExportFormat::OpenCvYaml | ExportFormat::OpenCvStereo => "OpenCV",
            ExportFormat::Colmap => "COLMAP",
            ExportFormat::Mrcal => "mrcal",
            ExportFormat::Kalibr => "Kalibr",
            ExportFormat::Basalt => "Basalt",
        }
    }

    /// `Ok` when the format's writer holds `camera` exactly (directly or by an exact
    /// conversion); otherwise the writer's [`crate::ExportError::NotRepresentable`] that says
    /// why.
    pub fn holds(&self, camera: &Camera) -> Result<()> {
        match self {
            ExportFormat::OpenCvYaml if camera.model == LensModel::Mei => Ok(camera.validate()?),
            ExportFormat::OpenCvYaml | ExportFormat::OpenCvStereo => {
                opencv_form(camera).map(|_| ())
            }
            ExportFormat::Colmap => colmap_model(camera).map(|_| ()),
            ExportFormat::Mrcal => mrcal_model(camera).map(|_| ()),
            ExportFormat::Kalibr => kalibr_model(camera).map(|_| ()),
            ExportFormat::Basalt => basalt_model(camera).map(|_| ()),
        }
    }

    /// The models the format holds to fit, in order of preference, to a camera it does not
    /// hold: for a wide-angle camera (one whose model can see beyond 90 degrees) the format's
    /// wide-angle models where it has any, otherwise (and for a perspective camera) its
    /// perspective ones. Every model listed is one [`ExportFormat::holds`] accepts for any
    /// parameters, except mrcal's and COLMAP's perspective models, which cannot see at or
    /// beyond 90 degrees (the caller checks that the image needs no such ray).
    ///
    /// A splined camera may be a narrow lens or a fisheye (its parameters decide), so it gets
    /// the perspective models first and then the wide-angle ones.
    pub fn fit_models(&self, camera: &Camera) -> Vec<LensModel> {
        if let LensModel::SplinedStereographic { .. } = camera.model {
            let mut models = self.fit_models_for(false);
            for model in self.fit_models_for(true) {
                if !models.contains(&model) {
                    models.push(model);
                }
            }
            return models;
        }
        self.fit_models_for(camera.model.can_project_behind_camera())
    }

    /// [`ExportFormat::fit_models`] for a wide-angle (`wide`) or perspective camera.
    fn fit_models_for(&self, wide: bool) -> Vec<LensModel> {
        match (self, wide) {
            (ExportFormat::OpenCvYaml, true) => vec![LensModel::KB4, LensModel::Mei],
            (ExportFormat::OpenCvStereo | ExportFormat::Colmap, true) => vec![LensModel::KB4],
            (
                ExportFormat::OpenCvYaml | ExportFormat::OpenCvStereo | ExportFormat::Colmap,
                false,
            ) => {
                vec![opencv(5), opencv(8)]
            }
            (ExportFormat::Mrcal, true) => vec![opencv(8)],
            (ExportFormat::Mrcal, false) => vec![opencv(5), opencv(8)],
            (ExportFormat::Kalibr, true) => vec![
                LensModel::KB4,
                LensModel::DoubleSphere,
                LensModel::Eucm,
                LensModel::Mei,
            ],
            (ExportFormat::Kalibr, false) => vec![opencv(4), LensModel::KB4],
            (ExportFormat::Basalt, _) => {
                vec![LensModel::KB4, LensModel::DoubleSphere, LensModel::Eucm]
            }
        }
    }
}
