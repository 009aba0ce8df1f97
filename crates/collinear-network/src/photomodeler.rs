//! Network input from PhotoModeler exports and DBAT control files.

use std::collections::BTreeMap;

use collinear_camera::ImageSize;
use collinear_io::{
    CameraInfo, ImageObservations, ObservationSet, PmMark, PmPoint, PointObservation, PointRole,
    TargetField, TargetGeometry, TargetPoint, PM_PIXEL_OFFSET,
};

use crate::error::{NetworkError, Result};
use crate::network::NetworkInput;

/// The network of PhotoModeler marks (pixel coordinates converted to collinear's origin, see
/// [`PM_PIXEL_OFFSET`]) with `control` as control points (their sigmas, where given, become
/// priors) and `check_ids` withheld as check points (their surveyed coordinates taken from
/// `control`). Every other measured point is free. `image_names[i]` names photo `i`; marks
/// without a sigma get `default_sigma_px`.
pub fn network_from_pm(
    marks: &[PmMark],
    control: &[PmPoint],
    check_ids: &[u32],
    image_names: &[String],
    image_size: ImageSize,
    units: &str,
    default_sigma_px: f64,
) -> Result<NetworkInput> {
    let mut images: Vec<ImageObservations> = image_names
        .iter()
        .map(|name| ImageObservations {
            name: name.clone(),
            camera: 0,
            points: Vec::new(),
        })
        .collect();
    for m in marks {
        let image = images.get_mut(m.photo).ok_or_else(|| {
            NetworkError::InvalidInput(format!(
                "a mark of point {} names photo {} but only {} image names were given",
                m.id,
                m.photo + 1,
                image_names.len()
            ))
        })?;
        image.points.push(PointObservation {
            id: m.id,
            u: m.x_px - PM_PIXEL_OFFSET,
            v: m.y_px - PM_PIXEL_OFFSET,
            sigma_px: m.sigma_px,
        });
    }
    if let Some(id) = check_ids
        .iter()
        .find(|id| !control.iter().any(|c| c.id == **id))
    {
        return Err(NetworkError::InvalidInput(format!(
            "check point {id} has no surveyed coordinates in the control list"
        )));
    }
    let mut points: BTreeMap<u32, TargetPoint> = BTreeMap::new();
    for c in control {
        points.insert(
            c.id,
            TargetPoint {
                id: c.id,
                xyz: c.xyz,
                sigma: c.sigma,
                role: if check_ids.contains(&c.id) {
                    PointRole::Check
                } else {
                    PointRole::Control
                },
            },
        );
    }
    Ok(NetworkInput {
        observations: ObservationSet {
            cameras: vec![CameraInfo {
                name: "camera".into(),
                image_size,
            }],
            images,
        },
        target: TargetField {
            units: units.to_string(),
            geometry: TargetGeometry::Field3d,
            points: points.into_values().collect(),
            scale_bars: Vec::new(),
        },
        default_sigma_px,
    })
}

/// A PhotoModeler project as DBAT runs it: the export (camera, photos, marks with sigmas) and
/// a control-point file.
#[derive(Clone, Debug)]
pub struct PmProject {
    pub export: collinear_io::PmExport,
    pub control: Vec<PmPoint>,
    /// The export's camera in the correction convention.
    pub camera: crate::correction::CorrectionCamera,
}

impl PmProject {
    /// Reads `*-pmexport.txt` and a DBAT control file.
    pub fn load(
        export: impl AsRef<std::path::Path>,
        control: impl AsRef<std::path::Path>,
    ) -> Result<PmProject> {
        let export = collinear_io::read_pm_export(export)?;
        let control = collinear_io::read_control_points(control)?;
        let camera = crate::correction::CorrectionCamera::from_pm(&export.camera)?;
        Ok(PmProject {
            export,
            control,
            camera,
        })
    }

    /// The network input (units "m", as the prague2016 projects; the marks carry their
    /// sigmas) with `check_ids` of the control list withheld as check points.
    pub fn network(&self, check_ids: &[u32]) -> Result<NetworkInput> {
        let names: Vec<String> = self
            .export
            .photos
            .iter()
            .map(|p| p.file_name().to_string())
            .collect();
        network_from_pm(
            &self.export.marks,
            &self.control,
            check_ids,
            &names,
            self.export.camera.image_size,
            "m",
            0.1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mark(id: u32, photo: usize) -> PmMark {
        PmMark {
            id,
            photo,
            x_px: 10.0,
            y_px: 20.0,
            sigma_px: None,
        }
    }

    fn point(id: u32) -> PmPoint {
        PmPoint {
            id,
            name: String::new(),
            xyz: [0.0, 0.0, f64::from(id)],
            sigma: Some([1e-3; 3]),
        }
    }

    #[test]
    fn roles_and_errors() {
        let size = ImageSize {
            width: 100,
            height: 80,
        };
        let names = vec!["a".to_string(), "b".to_string()];
        let input = network_from_pm(
            &[mark(1, 0), mark(2, 1)],
            &[point(1), point(2)],
            &[2],
            &names,
            size,
            "m",
            0.1,
        )
        .unwrap();
        assert_eq!(input.observations.images[1].points[0].id, 2);
        assert_eq!(input.target.point(1).unwrap().role, PointRole::Control);
        assert_eq!(input.target.point(2).unwrap().role, PointRole::Check);
        let err = network_from_pm(&[mark(1, 2)], &[point(1)], &[], &names, size, "m", 0.1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("photo 3"), "{err}");
        let err = network_from_pm(&[mark(1, 0)], &[point(1)], &[7], &names, size, "m", 0.1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("check point 7"), "{err}");
    }
}
