use collinear_io::{ImageObservations, PointObservation};
use nalgebra::Vector2;

/// Observations of image `name` by camera `camera`: point k of `points` gets id k (board order,
/// `id = row * cols + col`), in collinear's pixel convention, with an optional a priori sigma.
pub fn image_observations(
    name: &str,
    camera: usize,
    points: &[Vector2<f64>],
    sigma_px: Option<f64>,
) -> ImageObservations {
    ImageObservations {
        name: name.to_string(),
        camera,
        points: points
            .iter()
            .enumerate()
            .map(|(k, p)| PointObservation {
                id: k as u32,
                u: p.x,
                v: p.y,
                sigma_px,
            })
            .collect(),
    }
}
