//! Upper bounds of the sizes the CLI accepts, checked before anything is allocated, so a typo
//! (`--grid 100000x100000`) is an error that names the limit instead of memory exhaustion.

use anyhow::bail;
use collinear_camera::ImageSize;

/// Most sampled pixels per side of `compare --grid`.
pub const MAX_GRID_SIDE: u32 = 4096;
/// Most cells per side of an SVG map (one rectangle each).
pub const MAX_SVG_GRID_SIDE: u32 = 256;
/// Largest image side (pixels) of an image size given or read from a calibration.
pub const MAX_IMAGE_SIDE: u32 = 65_536;
/// Most pixels of one image (2^28, 268 Mpx: an undistortion map of it takes 2 GiB).
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;
/// Most pixels of all images one `simulate --render` holds in memory (4 GiB of 8-bit grey).
pub const MAX_RENDERED_PIXELS: u64 = 1 << 32;

/// `--max-memory-gb` in bytes (saturating), or an error naming the flag when it is not a
/// positive number of GiB.
pub fn memory_limit_bytes(max_memory_gb: f64) -> anyhow::Result<u64> {
    if !(max_memory_gb.is_finite() && max_memory_gb > 0.0) {
        bail!("--max-memory-gb {max_memory_gb} is not a positive number of GiB; give e.g. --max-memory-gb 8");
    }
    // `as` saturates at u64::MAX for limits beyond 16 EiB.
    Ok((max_memory_gb * f64::from(1u32 << 30)) as u64)
}

/// `compare --grid`: at most [`MAX_GRID_SIDE`] per side.
pub fn check_grid(grid: ImageSize) -> anyhow::Result<()> {
    if grid.width > MAX_GRID_SIDE || grid.height > MAX_GRID_SIDE {
        bail!(
            "--grid {}x{} is larger than the limit {MAX_GRID_SIDE}x{MAX_GRID_SIDE}; give a smaller grid (the default 32x24 samples the image well)",
            grid.width,
            grid.height
        );
    }
    Ok(())
}

/// An image size (`what` names where it comes from) within [`MAX_IMAGE_SIDE`] per side and
/// [`MAX_IMAGE_PIXELS`] in all.
pub fn check_image_size(size: ImageSize, what: &str) -> anyhow::Result<()> {
    let pixels = u64::from(size.width) * u64::from(size.height);
    if size.width > MAX_IMAGE_SIDE || size.height > MAX_IMAGE_SIDE || pixels > MAX_IMAGE_PIXELS {
        bail!(
            "{what}: the image size {}x{} is beyond the limit ({MAX_IMAGE_SIDE} px per side, {} Mpx in all); check the size",
            size.width,
            size.height,
            MAX_IMAGE_PIXELS >> 20
        );
    }
    Ok(())
}

/// A count flag within `1..=max` (or `0..=max` when `zero_ok`).
pub fn check_count(value: usize, max: usize, flag: &str, zero_ok: bool) -> anyhow::Result<()> {
    if value > max || (value == 0 && !zero_ok) {
        let low = usize::from(!zero_ok);
        bail!("{flag} {value} is outside {low}..={max}; give a count in that range");
    }
    Ok(())
}

/// A real-valued flag that must be finite and within `low..=high`.
pub fn check_range(value: f64, low: f64, high: f64, flag: &str) -> anyhow::Result<()> {
    if !(low..=high).contains(&value) {
        bail!("{flag} {value} is outside {low}..={high}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_beyond_the_limits_name_them() {
        let big = ImageSize {
            width: 100_000,
            height: 100_000,
        };
        assert!(check_grid(big)
            .unwrap_err()
            .to_string()
            .contains("4096x4096"));
        let e = check_image_size(big, "--image-size")
            .unwrap_err()
            .to_string();
        assert!(e.contains("65536") && e.contains("--image-size"), "{e}");
        let ok = ImageSize {
            width: 6000,
            height: 4000,
        };
        assert!(
            check_image_size(ok, "x").is_ok()
                && check_grid(ImageSize {
                    width: 32,
                    height: 24
                })
                .is_ok()
        );
        assert!(check_count(0, 10, "--images", false).is_err());
        assert!(check_range(f64::NAN, 0.0, 1.0, "--alpha").is_err());
    }
}
