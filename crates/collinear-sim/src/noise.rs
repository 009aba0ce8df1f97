use collinear_io::{Outlier, PointObservation};
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::{Result, SimError};

/// Measurement errors added to the exact projections.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseSpec {
    /// Standard deviation of the Gaussian noise on u and on v, in pixels.
    pub sigma_px: f64,
    /// Fraction of observations (0..1) replaced by gross errors.
    pub outlier_fraction: f64,
    /// Gross errors are displacements in a uniformly random direction with a length uniform in
    /// [outlier_min_px, outlier_max_px].
    pub outlier_min_px: f64,
    pub outlier_max_px: f64,
}

impl Default for NoiseSpec {
    fn default() -> Self {
        NoiseSpec {
            sigma_px: 0.3,
            outlier_fraction: 0.0,
            outlier_min_px: 5.0,
            outlier_max_px: 30.0,
        }
    }
}

/// Seed of the gross-error stream of a simulation with seed `seed` (see [`NoiseSpec::corrupt`]).
pub(crate) fn gross_error_seed(seed: u64) -> u64 {
    seed ^ 0x6f75_746c_6965_7273
}

impl NoiseSpec {
    pub(crate) fn validate(&self) -> Result<()> {
        let ok = self.sigma_px.is_finite()
            && self.sigma_px >= 0.0
            && (0.0..=1.0).contains(&self.outlier_fraction)
            && self.outlier_min_px.is_finite()
            && self.outlier_min_px >= 0.0
            && self.outlier_max_px >= self.outlier_min_px
            && self.outlier_max_px.is_finite();
        if ok {
            Ok(())
        } else {
            Err(SimError::InvalidSpec(format!(
                "noise needs sigma_px >= 0, 0 <= outlier_fraction <= 1 and 0 <= outlier_min_px <= outlier_max_px, got {self:?}"
            )))
        }
    }

    /// Adds noise (and gross errors) to the exact observations of one image, in place; returns
    /// the gross errors made. The gross errors are drawn from their own stream, `gross_rng`, so
    /// that a capture with outliers has the same poses and the same Gaussian noise as the clean
    /// capture of the same seed: comparing the two then measures the outliers alone.
    pub(crate) fn corrupt(
        &self,
        image: &str,
        points: &mut [PointObservation],
        rng: &mut StdRng,
        gross_rng: &mut StdRng,
    ) -> Vec<Outlier> {
        let mut outliers = Vec::new();
        // sigma_px was validated finite and >= 0, so Normal::new cannot fail; zero noise is skipped.
        let normal = Normal::new(0.0, self.sigma_px).ok();
        for p in points.iter_mut() {
            if let Some(n) = normal.filter(|_| self.sigma_px > 0.0) {
                p.u += n.sample(rng);
                p.v += n.sample(rng);
            }
            if self.outlier_fraction > 0.0 && gross_rng.random::<f64>() < self.outlier_fraction {
                let angle = gross_rng.random::<f64>() * std::f64::consts::TAU;
                let length = gross_rng.random_range(self.outlier_min_px..=self.outlier_max_px);
                p.u += length * angle.cos();
                p.v += length * angle.sin();
                outliers.push(Outlier {
                    image: image.to_string(),
                    id: p.id,
                    error_px: length,
                });
            }
        }
        outliers
    }
}
