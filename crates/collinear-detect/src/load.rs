//! Reading images from disk as 8-bit grey.

use std::path::Path;

use image::GrayImage;

use crate::{DetectError, Result};

/// The largest image [`load_gray`] decodes, in pixels (width x height): 2^28, e.g. 16384 x 16384.
/// Larger headers are almost always corrupt; a genuine image that large should be tiled.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

/// Loads a PNG, JPEG or TIFF file (8- or 16-bit grey, grey + alpha, RGB or RGBA) as 8-bit grey.
///
/// Colour is converted to luma (Rec. 601 weights, as `image` does); 16-bit samples are scaled to
/// 8 bits by `round(v / 257)`. The format is taken from the file's bytes, not its extension.
/// Errors name the file: [`DetectError::Read`] (missing, unreadable), [`DetectError::Decode`]
/// (corrupt, truncated, not an image), [`DetectError::EmptyImage`] (0 x n) and
/// [`DetectError::TooLarge`] (more than [`MAX_IMAGE_PIXELS`], checked before decoding).
pub fn load_gray(path: impl AsRef<Path>) -> Result<GrayImage> {
    let path = path.as_ref();
    let read = |source| DetectError::Read {
        path: path.to_path_buf(),
        source,
    };
    let decode = |e: image::ImageError| match e {
        image::ImageError::IoError(source)
            if source.kind() != std::io::ErrorKind::UnexpectedEof =>
        {
            DetectError::Read {
                path: path.to_path_buf(),
                source,
            }
        }
        other => DetectError::Decode {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    };
    let (width, height) = image::ImageReader::open(path)
        .map_err(read)?
        .with_guessed_format()
        .map_err(read)?
        .into_dimensions()
        .map_err(decode)?;
    if width == 0 || height == 0 {
        return Err(DetectError::EmptyImage {
            path: path.to_path_buf(),
            width,
            height,
        });
    }
    if u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS {
        return Err(DetectError::TooLarge {
            path: path.to_path_buf(),
            width,
            height,
            max_pixels: MAX_IMAGE_PIXELS,
        });
    }
    let mut reader = image::ImageReader::open(path)
        .map_err(read)?
        .with_guessed_format()
        .map_err(read)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(width);
    limits.max_image_height = Some(height);
    // Room for the widest layout (16-bit RGBA) plus the decoder's working space.
    limits.max_alloc = Some(u64::from(width) * u64::from(height) * 16 + (64 << 20));
    reader.limits(limits);
    let decoded = reader.decode().map_err(decode)?;
    Ok(decoded.into_luma8())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_path(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("collinear-detect-{}-{name}", std::process::id()))
    }

    #[test]
    fn grey_16_bit_and_colour_pngs_load_as_8_bit_grey() {
        let path16 = temp_path("g16.png");
        let img16 = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(4, 3, |x, _| {
            image::Luma([(x as u16) * 20000])
        });
        img16.save(&path16).unwrap();
        let g = load_gray(&path16).unwrap();
        assert_eq!(g.dimensions(), (4, 3));
        assert_eq!(g.get_pixel(0, 0)[0], 0);
        assert_eq!(g.get_pixel(3, 0)[0], (60000.0f64 / 257.0).round() as u8);

        let path_rgb = temp_path("rgb.png");
        let rgb = image::RgbImage::from_pixel(5, 2, image::Rgb([200, 200, 200]));
        rgb.save(&path_rgb).unwrap();
        let g = load_gray(&path_rgb).unwrap();
        assert_eq!(g.dimensions(), (5, 2));
        assert!((i32::from(g.get_pixel(1, 1)[0]) - 200).abs() <= 1);
        let _ = std::fs::remove_file(path16);
        let _ = std::fs::remove_file(path_rgb);
    }

    #[test]
    fn tiff_16_bit_and_jpeg_load_too() {
        let tiff = temp_path("g16.tif");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(6, 4, |x, y| {
            image::Luma([(x * 10000 + y * 100) as u16])
        })
        .save(&tiff)
        .unwrap();
        let g = load_gray(&tiff).unwrap();
        assert_eq!(g.dimensions(), (6, 4));
        assert_eq!(g.get_pixel(5, 0)[0], (50000.0f64 / 257.0).round() as u8);
        let jpeg = temp_path("rgb.jpg");
        image::RgbImage::from_pixel(16, 8, image::Rgb([90, 90, 90]))
            .save(&jpeg)
            .unwrap();
        let g = load_gray(&jpeg).unwrap();
        assert_eq!(g.dimensions(), (16, 8));
        assert!((i32::from(g.get_pixel(3, 3)[0]) - 90).abs() <= 2);
        let _ = std::fs::remove_file(tiff);
        let _ = std::fs::remove_file(jpeg);
    }

    #[test]
    fn bad_files_are_typed_errors_naming_the_file() {
        let missing = temp_path("missing.png");
        let e = load_gray(&missing).unwrap_err();
        assert!(matches!(e, DetectError::Read { .. }), "{e}");
        assert!(e.to_string().contains("missing.png"), "{e}");

        let text = temp_path("text.png");
        std::fs::write(&text, "this is not an image\n").unwrap();
        let e = load_gray(&text).unwrap_err();
        assert!(matches!(e, DetectError::Decode { .. }), "{e}");
        assert!(e.to_string().contains("text.png"), "{e}");

        // A valid PNG cut in half: the header decodes, the pixel data does not.
        let good = temp_path("good.png");
        image::GrayImage::from_fn(64, 64, |x, y| image::Luma([((x * 7 + y * 13) % 256) as u8]))
            .save(&good)
            .unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let truncated = temp_path("truncated.png");
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        let e = load_gray(&truncated).unwrap_err();
        assert!(matches!(e, DetectError::Decode { .. }), "{e}");
        assert!(e.to_string().contains("truncated.png"), "{e}");

        // Corrupt bytes after a valid signature.
        let corrupt = temp_path("corrupt.png");
        let mut garbage = bytes[..8].to_vec();
        garbage.extend((0..200u32).map(|i| (i * 37 % 251) as u8));
        std::fs::write(&corrupt, garbage).unwrap();
        let e = load_gray(&corrupt).unwrap_err();
        assert!(matches!(e, DetectError::Decode { .. }), "{e}");
        assert!(e.to_string().contains("corrupt.png"), "{e}");
        for p in [text, good, truncated, corrupt] {
            let _ = std::fs::remove_file(p);
        }
    }

    /// A PNG with a valid signature and IHDR claiming `width` x `height` (8-bit grey, CRCs
    /// fixed up so the header parses), an empty IDAT and IEND.
    fn png_with_header(width: u32, height: u32) -> Vec<u8> {
        let mut ihdr = b"IHDR".to_vec();
        ihdr.extend(width.to_be_bytes());
        ihdr.extend(height.to_be_bytes());
        ihdr.extend([8, 0, 0, 0, 0]);
        let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
        for chunk in [ihdr, b"IDAT".to_vec(), b"IEND".to_vec()] {
            bytes.extend((chunk.len() as u32 - 4).to_be_bytes());
            bytes.extend(&chunk);
            bytes.extend(crc32(&chunk).to_be_bytes());
        }
        bytes
    }

    #[test]
    fn zero_size_images_are_refused() {
        // A TIFF with a 0 x 0 image cannot be written by `image`; a PNG header claiming 0 x 7
        // is what a broken writer produces.
        let bytes = png_with_header(0, 7);
        let path = temp_path("zero.png");
        std::fs::write(&path, bytes).unwrap();
        let e = load_gray(&path).unwrap_err();
        assert!(
            matches!(
                e,
                DetectError::EmptyImage { .. } | DetectError::Decode { .. }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("zero.png"), "{e}");
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn absurd_header_dimensions_are_refused_before_decoding() {
        // A PNG whose IHDR claims 100000 x 100000 pixels (CRC fixed up so the header parses).
        let bytes = png_with_header(100_000, 100_000);
        let path = temp_path("huge.png");
        std::fs::write(&path, bytes).unwrap();
        let e = load_gray(&path).unwrap_err();
        assert!(matches!(e, DetectError::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("huge.png"), "{e}");
        let _ = std::fs::remove_file(path);
    }

    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
}
