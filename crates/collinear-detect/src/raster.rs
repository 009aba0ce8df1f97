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
        // Inside [0, W-1) x [0, H-1) the four pixels exist and floor is a truncation; the
        // arithmetic is the same as on the clamped path, so results do not depend on the path.
        if u >= 0.0 && v >= 0.0 && u < (self.width as f64 - 1.0) && v < (self.height as f64 - 1.0) {
            let (x, y) = (u as usize, v as usize);
            let i = y * self.width + x;
            if let (Some(top), Some(bottom)) = (
                self.data.get(i..i + 2),
                self.data.get(i + self.width..i + self.width + 2),
            ) {
                let (a, b) = ((u - x as f64) as f32, (v - y as f64) as f32);
                return Self::bilinear(top[0], top[1], bottom[0], bottom[1], a, b);
            }
        }
        if !(u.is_finite() && v.is_finite()) {
            return 0.0;
        }
        let x0 = floor(u);
        let y0 = floor(v);
        let (a, b) = ((u - x0) as f32, (v - y0) as f32);
        let (x, y) = (x0 as isize, y0 as isize);
        Self::bilinear(
            self.at(x, y),
            self.at(x + 1, y),
            self.at(x, y + 1),
            self.at(x + 1, y + 1),
            a,
            b,
        )
    }

    #[inline]
    fn bilinear(p00: f32, p10: f32, p01: f32, p11: f32, a: f32, b: f32) -> f64 {
        let top = p00 * (1.0 - a) + p10 * a;
        let bottom = p01 * (1.0 - a) + p11 * a;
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
        let mut out = Raster {
            width: self.width,
            height: self.height,
            data: Vec::new(),
        };
        self.blur_into(sigma, &mut Vec::new(), &mut out);
        out
    }

    /// [`Raster::blurred`] into `out`, with `scratch` for the intermediate pass: repeated blurs
    /// reuse the buffers instead of allocating (and page-faulting) fresh ones each time.
    pub(crate) fn blur_into(&self, sigma: f64, scratch: &mut Vec<f32>, out: &mut Raster) {
        out.width = self.width;
        out.height = self.height;
        if sigma <= 0.0 || self.data.is_empty() {
            out.data.clone_from(&self.data);
            return;
        }
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-radius..=radius)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let total: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
        let (w, h) = (self.width, self.height);
        let r = radius as usize;
        // Each row padded with its edge values, so the taps need no clamping and the loop over
        // x vectorises. The sums run over the taps in the same order as a per-pixel loop would.
        let mut padded = vec![0.0f32; w + 2 * r];
        let tmp = scratch;
        tmp.clear();
        tmp.resize(self.data.len(), 0.0);
        for (row, out) in self.data.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
            let (first, last) = (row[0], row[w - 1]);
            padded[..r].fill(first);
            padded[r..r + w].copy_from_slice(row);
            padded[r + w..].fill(last);
            convolve_row(&kernel, w, |k| padded.get(k..k + w), out);
        }
        let data = &mut out.data;
        data.clear();
        data.resize(self.data.len(), 0.0);
        for (y, dst) in data.chunks_exact_mut(w).enumerate() {
            let source = |k: usize| {
                let yi = (y as isize + k as isize - radius).clamp(0, h as isize - 1) as usize;
                tmp.get(yi * w..(yi + 1) * w)
            };
            convolve_row(&kernel, w, source, dst);
        }
    }
}

/// `out[x] = sum_k kernel[k] * source(k)[x]`, the sum taken over k in order from 0. Blocks of
/// outputs stay in registers across the taps (the compiler vectorises the fixed-size block).
fn convolve_row<'a>(
    kernel: &[f32],
    w: usize,
    source: impl Fn(usize) -> Option<&'a [f32]>,
    out: &mut [f32],
) {
    const BLOCK: usize = 16;
    let sources: Vec<&[f32]> = (0..kernel.len()).filter_map(&source).collect();
    if sources.len() != kernel.len() || out.len() != w || sources.iter().any(|s| s.len() < w) {
        return;
    }
    let mut blocks = out.chunks_exact_mut(BLOCK);
    for (b, block) in blocks.by_ref().enumerate() {
        let x0 = b * BLOCK;
        let mut acc = [0.0f32; BLOCK];
        for (kv, src) in kernel.iter().zip(&sources) {
            if let Some(s) = src.get(x0..x0 + BLOCK) {
                for (a, s) in acc.iter_mut().zip(s) {
                    *a += kv * s;
                }
            }
        }
        for (o, a) in block.iter_mut().zip(acc) {
            *o = a;
        }
    }
    let rest = blocks.into_remainder();
    let x0 = w - rest.len();
    rest.fill(0.0);
    for (kv, src) in kernel.iter().zip(&sources) {
        for (o, s) in rest.iter_mut().zip(&src[x0..]) {
            *o += kv * s;
        }
    }
}

/// `x.floor()` without the library call that the baseline x86-64 target (no SSE4.1 `roundsd`)
/// makes for it: exact for |x| < 2^52 (where the cast is exact), `f64::floor` beyond.
#[inline]
pub(crate) fn floor(x: f64) -> f64 {
    if x.abs() < 4.0e15 {
        let t = x as i64 as f64;
        if t > x {
            t - 1.0
        } else {
            // Keeps floor(-0.0) = -0.0.
            t.copysign(x)
        }
    } else {
        x.floor()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-pixel definition of the blur: taps clamped at the edges, summed in order.
    fn reference_blur(r: &Raster, sigma: f64) -> Vec<f32> {
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f32> = (-radius..=radius)
            .map(|k| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp() as f32)
            .collect();
        let total: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
        let (w, h) = (r.width as isize, r.height as isize);
        let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
            let mut out = vec![0.0f32; src.len()];
            for y in 0..h {
                for x in 0..w {
                    let mut s = 0.0f32;
                    for (k, kv) in kernel.iter().enumerate() {
                        let d = k as isize - radius;
                        let (xi, yi) = if horizontal {
                            ((x + d).clamp(0, w - 1), y)
                        } else {
                            (x, (y + d).clamp(0, h - 1))
                        };
                        s += kv * src[(yi * w + xi) as usize];
                    }
                    out[(y * w + x) as usize] = s;
                }
            }
            out
        };
        pass(&pass(&r.data, true), false)
    }

    #[test]
    fn blur_equals_the_per_pixel_definition_bit_for_bit() {
        // Widths below, at and above the 16-pixel block, a kernel wider than the image.
        for (w, h) in [(1, 1), (5, 3), (16, 7), (37, 23)] {
            let img = GrayImage::from_fn(w, h, |x, y| {
                image::Luma([((x * 37 + y * 91 + x * y * 13) % 251) as u8])
            });
            let r = Raster::from_gray(&img);
            let mut scratch = vec![7.0; 3];
            let mut out = r.clone();
            for sigma in [0.6, 1.0, 3.5] {
                let expected = reference_blur(&r, sigma);
                assert_eq!(r.blurred(sigma).data, expected, "{w} x {h}, sigma {sigma}");
                // Reused (dirty) buffers give the same result.
                r.blur_into(sigma, &mut scratch, &mut out);
                assert_eq!(
                    out.data, expected,
                    "{w} x {h}, sigma {sigma}, reused buffers"
                );
            }
        }
    }

    #[test]
    fn interior_and_clamped_sampling_agree() {
        let img = GrayImage::from_fn(9, 7, |x, y| image::Luma([((x * 29 + y * 53) % 256) as u8]));
        let r = Raster::from_gray(&img);
        for k in 0..400 {
            let (u, v) = (-1.0 + 0.0271 * k as f64, -0.5 + 0.0199 * k as f64);
            let (x0, y0) = (u.floor(), v.floor());
            let (a, b) = ((u - x0) as f32, (v - y0) as f32);
            let (x, y) = (x0 as isize, y0 as isize);
            let top = r.at(x, y) * (1.0 - a) + r.at(x + 1, y) * a;
            let bottom = r.at(x, y + 1) * (1.0 - a) + r.at(x + 1, y + 1) * a;
            let expected = f64::from(top * (1.0 - b) + bottom * b);
            assert_eq!(
                r.sample(u, v).to_bits(),
                expected.to_bits(),
                "at ({u}, {v})"
            );
        }
    }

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
        for x in [
            -2.5, -2.0, -0.0, 0.0, 1e-300, -1e-300, 0.5, 3.0, -7.25, 4.5e15, -1e17, 123456.75,
        ] {
            assert_eq!(floor(x).to_bits(), x.floor().to_bits(), "floor({x})");
        }
        let empty = Raster {
            width: 0,
            height: 0,
            data: vec![],
        };
        assert_eq!(empty.sample(0.0, 0.0), 0.0);
    }
}
