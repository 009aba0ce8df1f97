use collinear_camera::{Camera, ImageSize, LensModel};
use serde::{Deserialize, Serialize};

/// A camera as stored in files: the lens model by name, its parameters by name (in the model's
/// order), and the image size in pixels. Parameters are in pixels / on normalised coordinates as
/// collinear-camera defines them (pixel origin at the centre of the top-left pixel).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraRecord {
    pub model: String,
    pub image_size: ImageSize,
    pub parameters: serde_json::Map<String, serde_json::Value>,
}

impl From<&Camera> for CameraRecord {
    fn from(camera: &Camera) -> Self {
        let parameters = camera
            .model
            .param_names()
            .iter()
            .zip(&camera.params)
            .map(|(name, value)| (name.to_string(), serde_json::Value::from(*value)))
            .collect();
        CameraRecord {
            model: camera.model.name(),
            image_size: camera.image_size,
            parameters,
        }
    }
}

impl CameraRecord {
    /// Rebuilds the camera; the error says which parameter is missing, unknown or invalid.
    pub fn to_camera(&self) -> Result<Camera, String> {
        let model = LensModel::from_name(&self.model).map_err(|e| e.to_string())?;
        let names = model.param_names();
        if let Some(unknown) = self
            .parameters
            .keys()
            .find(|k| !names.contains(&k.as_str()))
        {
            return Err(format!(
                "parameter \"{unknown}\" is not one of model \"{}\"'s parameters ({})",
                self.model,
                names.join(", ")
            ));
        }
        let params = names
            .iter()
            .map(|name| {
                self.parameters
                    .get(*name)
                    .and_then(serde_json::Value::as_f64)
                    .ok_or_else(|| {
                        format!(
                            "parameter \"{name}\" of model \"{}\" is missing or not a number",
                            self.model
                        )
                    })
            })
            .collect::<Result<Vec<f64>, String>>()?;
        Camera::new(model, params, self.image_size).map_err(|e| e.to_string())
    }
}

/// `#[serde(with = "collinear_io::camera_as_record")]` stores a [`Camera`] field as a
/// [`CameraRecord`] (model by name, parameters by name).
pub mod camera_as_record {
    use super::*;

    pub fn serialize<S: serde::Serializer>(camera: &Camera, s: S) -> Result<S::Ok, S::Error> {
        CameraRecord::from(camera).serialize(s)
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Camera, D::Error> {
        let record = CameraRecord::deserialize(d)?;
        record.to_camera().map_err(serde::de::Error::custom)
    }
}
