//! A floating-point grey image with border-safe access, Gaussian smoothing and bilinear sampling.
//!
//! Coordinates follow collinear's convention: pixel (x, y) has its centre at (u, v) = (x, y).
//! Every read clamps to the image, so no access near a border can panic.

use image::GrayImage;

#[derive(Clone, Debug)]
pub(crate) struct Raster {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) data: Vec<f32>,
}

impl Raster {
    pub(crate) fn from_gray(image: &GrayImage) -> Raster {
        Raster {
            width: image.width() as usize,
            height: image.height() as usize,
            data: image.as_raw().iter().map(|&g| f32::from(g)).collect(),
        }
    }

    /// The value of pixel (x, y), clamped to the image (edge pixels repeat outward).
    #[inline]
    pub(crate) fn at(&self, x: isize, y: isize) -> f32 {
        if self.width == 0 || self.height == 0 {
            return 0.0;
        }
        let xc = x.clamp(0, self.width as isize - 1) as usize;
        let yc = y.clamp(0, self.height as isize - 1) as usize;
        self.data.get(yc * self.width + xc).copied().unwrap_or(0.0)
    }

    /// Bilinear interpolation at (u, v), pixel centres at integers; clamped outside.
    #[inline]
    pub(crate) fn sample(&self, u: f64, v: f64) -> f64 {
        if !(u.is_finite() && v.is_finite()) {
            return 0.0;
        }
        let x0 = u.floor();
        let y0 = v.floor();
        let (a, b) = ((u - x0) as f32, (v - y0) as f32);
        let (x, y) = (x0 as isize, y0 as isize);
        let top = self.at(x, y) * (1.0 - a) + self.at(x + 1, y) * a;
        let bottom = self.at(x, y + 1) * (1.0 - a) + self.at(x + 1, y + 1) * a;
        f64::from(top * (1.0 - b) + bottom * b)
    }

    /// Whether (u, v) lies at least `margin` pixels inside the sampled area [0, W-1] x [0, H-1].
    pub(crate) fn inside(&self, u: f64, v: f64, margin: f64) -> bool {
        u >= margin
            && v >= margin
            && u <= self.width as f64 - 1.0 - margin
            && v <= self.height as f64 - 1.0 - margin
    }

    /// Separable Gaussian smoothing (kernel cut at 3 sigma, edges clamped); sigma <= 0 copies.
    pub(crate) fn blurred(&self, sigma: f64) -> Raster {
        if sigma <= 0.0 || self.data.is_empty() {
            return self.clone();
        }
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-radius..=radius)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let total: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
        let (w, h) = (self.width, self.height);
        let mut tmp = vec![0.0f32; self.data.len()];
        for y in 0..h {
            let row = &self.data[y * w..(y + 1) * w];
            let out = &mut tmp[y * w..(y + 1) * w];
            for (x, o) in out.iter_mut().enumerate() {
                let mut s = 0.0;
                for (k, kv) in kernel.iter().enumerate() {
                    let xi = (x as isize + k as isize - radius).clamp(0, w as isize - 1) as usize;
                    s += kv * row[xi];
                }
                *o = s;
            }
        }
        let mut data = vec![0.0f32; self.data.len()];
        for y in 0..h {
            for (k, kv) in kernel.iter().enumerate() {
                let yi = (y as isize + k as isize - radius).clamp(0, h as isize - 1) as usize;
                let src = &tmp[yi * w..(yi + 1) * w];
                let dst = &mut data[y * w..(y + 1) * w];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += kv * s;
                }
            }
        }
        Raster {
            width: w,
            height: h,
            data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_outside_and_at_borders_is_clamped_not_a_panic() {
        let img = GrayImage::from_fn(3, 2, |x, y| image::Luma([(10 * x + 100 * y) as u8]));
        let r = Raster::from_gray(&img);
        assert_eq!(r.at(-5, -5), 0.0);
        assert_eq!(r.at(10, 10), 120.0);
        assert!((r.sample(0.5, 0.0) - 5.0).abs() < 1e-6);
        assert!((r.sample(-3.0, 7.0) - 100.0).abs() < 1e-6);
        assert_eq!(r.sample(f64::NAN, 0.0), 0.0);
        let b = r.blurred(1.0);
        assert_eq!(b.data.len(), 6);
        let empty = Raster {
            width: 0,
            height: 0,
            data: vec![],
        };
        assert_eq!(empty.sample(0.0, 0.0), 0.0);
    }
}
