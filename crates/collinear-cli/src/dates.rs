//! The dates a calibration file records: when it was run (RFC 3339, UTC, from the system
//! clock) and when its images were taken (EXIF DateTimeOriginal, read through the `image`
//! crate's decoders, which hand over the raw EXIF block; the block is a TIFF structure: a byte
//! order mark, IFD0, whose tag 0x8769 points to the Exif IFD, whose tag 0x9003 is
//! DateTimeOriginal, ASCII "YYYY:MM:DD HH:MM:SS").

use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

/// Now, as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn now_rfc3339_utc() -> String {
    let seconds = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    rfc3339_utc(seconds)
}

/// `seconds` since 1970-01-01T00:00:00Z as `YYYY-MM-DDTHH:MM:SSZ`.
fn rfc3339_utc(seconds: u64) -> String {
    let (days, rest) = (seconds / 86_400, seconds % 86_400);
    let (year, month, day) = civil_from_days(days as i64);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}

/// The proleptic Gregorian date of a day count from 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// The earliest EXIF DateTimeOriginal of `images`, as `YYYY-MM-DDTHH:MM:SS` (the camera's
/// local time); `None` when no image has one.
pub fn capture_date(images: &[PathBuf]) -> Option<String> {
    images.iter().filter_map(|path| exif_date(path)).min()
}

fn exif_date(path: &std::path::Path) -> Option<String> {
    use image::ImageDecoder;
    let mut decoder = image::ImageReader::open(path)
        .ok()?
        .with_guessed_format()
        .ok()?
        .into_decoder()
        .ok()?;
    let exif = decoder.exif_metadata().ok()??;
    date_time_original(&exif)
}

/// DateTimeOriginal of a raw EXIF block (a TIFF structure, optionally after "Exif\0\0").
fn date_time_original(exif: &[u8]) -> Option<String> {
    let tiff = exif.strip_prefix(b"Exif\0\0").unwrap_or(exif);
    let little = match tiff.get(0..2)? {
        b"II" => true,
        b"MM" => false,
        _ => return None,
    };
    let u16_at = |at: usize| -> Option<u16> {
        let b: [u8; 2] = tiff.get(at..at + 2)?.try_into().ok()?;
        Some(if little {
            u16::from_le_bytes(b)
        } else {
            u16::from_be_bytes(b)
        })
    };
    let u32_at = |at: usize| -> Option<u32> {
        let b: [u8; 4] = tiff.get(at..at + 4)?.try_into().ok()?;
        Some(if little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    };
    // The value (or offset) field of `tag` in the IFD at `ifd`, with its count.
    let find = |ifd: usize, tag: u16| -> Option<(u32, usize)> {
        let entries = usize::from(u16_at(ifd)?);
        (0..entries).find_map(|k| {
            let entry = ifd + 2 + 12 * k;
            (u16_at(entry)? == tag).then_some((u32_at(entry + 4)?, entry + 8))
        })
    };
    let ifd0 = u32_at(4)? as usize;
    let (_, exif_pointer) = find(ifd0, 0x8769)?;
    let exif_ifd = u32_at(exif_pointer)? as usize;
    let (count, value) = find(exif_ifd, 0x9003)?;
    let start = if count > 4 {
        u32_at(value)? as usize
    } else {
        value
    };
    let text = tiff.get(start..start + 19)?;
    let text = std::str::from_utf8(text).ok()?;
    // "YYYY:MM:DD HH:MM:SS" -> "YYYY-MM-DDTHH:MM:SS".
    let bytes = text.as_bytes();
    let shaped = bytes.iter().enumerate().all(|(i, c)| match i {
        4 | 7 => *c == b':',
        10 => *c == b' ',
        13 | 16 => *c == b':',
        _ => c.is_ascii_digit(),
    });
    shaped.then(|| {
        format!(
            "{}-{}-{}T{}",
            &text[0..4],
            &text[5..7],
            &text[8..10],
            &text[11..]
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_seconds_become_rfc3339() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00Z");
        // 2026-12-22T14:00:32Z; 2000-02-29 (a leap day of a century's leap year).
        assert_eq!(rfc3339_utc(1_797_948_032), "2026-12-22T14:00:32Z");
        assert_eq!(rfc3339_utc(951_782_400), "2000-02-29T00:00:00Z");
    }

    /// A little-endian EXIF block: IFD0 with the Exif pointer, the Exif IFD with
    /// DateTimeOriginal stored after it.
    fn exif_block(date: &[u8; 20], little: bool) -> Vec<u8> {
        let w16 = |v: u16| {
            if little {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            }
        };
        let w32 = |v: u32| {
            if little {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            }
        };
        let mut t = Vec::new();
        t.extend(if little { b"II" } else { b"MM" });
        t.extend(w16(42));
        t.extend(w32(8));
        // IFD0 at 8: one entry (Exif pointer -> 26), next IFD 0.
        t.extend(w16(1));
        t.extend(w16(0x8769));
        t.extend(w16(4));
        t.extend(w32(1));
        t.extend(w32(26));
        t.extend(w32(0));
        // Exif IFD at 26: DateTimeOriginal, ASCII, 20 bytes at 44.
        t.extend(w16(1));
        t.extend(w16(0x9003));
        t.extend(w16(2));
        t.extend(w32(20));
        t.extend(w32(44));
        t.extend(w32(0));
        t.extend(date);
        let mut block = b"Exif\0\0".to_vec();
        block.extend(t);
        block
    }

    #[test]
    fn date_time_original_is_read_in_either_byte_order() {
        for little in [true, false] {
            let block = exif_block(b"2024:05:17 09:41:07\0", little);
            assert_eq!(
                date_time_original(&block).as_deref(),
                Some("2024-05-17T09:41:07")
            );
        }
        assert_eq!(
            date_time_original(&exif_block(b"    :  :     :  :  \0", true)),
            None
        );
        assert_eq!(date_time_original(b"Exif\0\0II"), None);
    }
}
