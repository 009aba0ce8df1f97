//! Bilinear resampling of an image through an [`UndistortMap`] (OpenCV's `remap` with
//! `INTER_LINEAR`).

use image::{DynamicImage, ImageBuffer, Pixel};
use rayon::prelude::*;

use crate::error::{RectifyError, Result};
use crate::map::UndistortMap;

/// A pixel sample type that [`remap`] interpolates in f32 and writes back.
trait Sample: Copy + Send + Sync + 'static {
    fn to_f32(self) -> f32;
    fn from_f32(v: f32) -> Self;
}

impl Sample for u8 {
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    fn from_f32(v: f32) -> Self {
        // Interpolated values are >= 0, so adding 0.5 rounds (and avoids a libm call on
        // baseline x86-64); `as` saturates, so an overshoot cannot wrap.
        (v + 0.5) as u8
    }
}

impl Sample for u16 {
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    fn from_f32(v: f32) -> Self {
        (v + 0.5) as u16
    }
}

impl Sample for f32 {
    fn to_f32(self) -> f32 {
        self
    }
    fn from_f32(v: f32) -> Self {
        v
    }
}

/// Resample `image` (the distorted image) through `map`: output pixel (u, v) is the bilinear
/// interpolation of the input at `map`'s source pixel (pixel centres at integer coordinates,
/// (0, 0) = centre of the top-left pixel; within half a pixel of the border the nearest edge
/// pixels are used), and 0 (black, transparent) where the map is invalid.
///
/// The output has the map's size and the input's pixel type (grey, grey+alpha, RGB, RGBA;
/// 8-bit, 16-bit or 32-bit float), so 16-bit data keep their precision. Rows run in parallel.
///
/// Errors: `Image` when the image size is not the map's source size or the pixel type is one
/// `image` adds in a later version.
pub fn remap(image: &DynamicImage, map: &UndistortMap) -> Result<DynamicImage> {
    let src = map.source_size();
    if (image.width(), image.height()) != (src.width, src.height) {
        return Err(RectifyError::Image {
            what: format!(
                "the image is {} x {} px but the map was made for a {} x {} px camera; \
                 undistort images with the calibration of the camera that took them",
                image.width(),
                image.height(),
                src.width,
                src.height
            ),
        });
    }
    Ok(match image {
        DynamicImage::ImageLuma8(b) => DynamicImage::ImageLuma8(remap_buffer(b, map)),
        DynamicImage::ImageLumaA8(b) => DynamicImage::ImageLumaA8(remap_buffer(b, map)),
        DynamicImage::ImageRgb8(b) => DynamicImage::ImageRgb8(remap_buffer(b, map)),
        DynamicImage::ImageRgba8(b) => DynamicImage::ImageRgba8(remap_buffer(b, map)),
        DynamicImage::ImageLuma16(b) => DynamicImage::ImageLuma16(remap_buffer(b, map)),
        DynamicImage::ImageLumaA16(b) => DynamicImage::ImageLumaA16(remap_buffer(b, map)),
        DynamicImage::ImageRgb16(b) => DynamicImage::ImageRgb16(remap_buffer(b, map)),
        DynamicImage::ImageRgba16(b) => DynamicImage::ImageRgba16(remap_buffer(b, map)),
        DynamicImage::ImageRgb32F(b) => DynamicImage::ImageRgb32F(remap_buffer(b, map)),
        DynamicImage::ImageRgba32F(b) => DynamicImage::ImageRgba32F(remap_buffer(b, map)),
        other => {
            return Err(RectifyError::Image {
                what: format!(
                    "pixel type {:?} is not supported; convert to 8/16-bit grey or RGB(A)",
                    other.color()
                ),
            })
        }
    })
}

fn remap_buffer<P>(
    input: &ImageBuffer<P, Vec<P::Subpixel>>,
    map: &UndistortMap,
) -> ImageBuffer<P, Vec<P::Subpixel>>
where
    P: Pixel,
    P::Subpixel: Sample,
{
    let channels = usize::from(P::CHANNEL_COUNT);
    let size = map.size();
    let row_len = size.width as usize * channels;
    let source = Source {
        data: input.as_raw(),
        width: input.width() as usize,
        height: input.height() as usize,
        channels,
    };
    let zero = P::Subpixel::from_f32(0.0);
    let mut out = vec![zero; row_len * size.height as usize];
    let entries = map.as_slice();
    out.par_chunks_mut(row_len)
        .zip(entries.par_chunks(size.width as usize))
        .for_each(|(row, row_map)| {
            for (px, e) in row.chunks_exact_mut(channels).zip(row_map) {
                if e[0].is_finite() && e[1].is_finite() {
                    source.bilinear(e[0], e[1], px);
                }
            }
        });
    // The buffer has exactly width * height * channels samples, so from_raw cannot fail; the
    // fallback keeps the no-panic rule.
    ImageBuffer::from_raw(size.width, size.height, out)
        .unwrap_or_else(|| ImageBuffer::new(size.width, size.height))
}

struct Source<'a, S> {
    data: &'a [S],
    width: usize,
    height: usize,
    channels: usize,
}

impl<S: Sample> Source<'_, S> {
    /// Writes the bilinear interpolation at (x, y) into `out`; neighbours beyond the border
    /// are clamped to it (the map only holds points within half a pixel of the image).
    fn bilinear(&self, x: f32, y: f32, out: &mut [S]) {
        let (x0, x1, fx) = split(x, self.width);
        let (y0, y1, fy) = split(y, self.height);
        let (r0, r1) = (y0 * self.width, y1 * self.width);
        let ch = self.channels;
        let corners = [
            (r0 + x0) * ch,
            (r0 + x1) * ch,
            (r1 + x0) * ch,
            (r1 + x1) * ch,
        ];
        let w = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        for (c, o) in out.iter_mut().enumerate() {
            let v: f32 = corners
                .iter()
                .zip(w)
                .map(|(&i, wi)| self.data.get(i + c).map_or(0.0, |s| s.to_f32()) * wi)
                .sum();
            *o = S::from_f32(v);
        }
    }
}

/// The two neighbouring pixel indices and the fraction of coordinate `x` on an axis of `n`
/// pixels, clamped to the pixel-centre range [0, n - 1].
fn split(x: f32, n: usize) -> (usize, usize, f32) {
    let x = x.clamp(0.0, (n - 1) as f32);
    // x >= 0, so truncation is floor (and needs no libm call).
    let i = (x as usize).min(n - 1);
    (i, (i + 1).min(n - 1), x - i as f32)
}
