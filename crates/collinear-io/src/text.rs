//! Reading text files: one place that strips a byte-order mark, for every reader.

use std::path::Path;

use crate::{IoError, Result};

/// `text` without a leading UTF-8 byte-order mark (Windows editors write one), also when the
/// file was decoded as Latin-1 and the mark became the three characters `ï»¿`.
pub(crate) fn strip_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}')
        .or_else(|| text.strip_prefix("\u{ef}\u{bb}\u{bf}"))
        .unwrap_or(text)
}

/// The bytes of a file, with an error that names it.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// A UTF-8 text file, with an error that names it (and says it is not UTF-8 when it is not).
pub(crate) fn read_utf8(path: &Path) -> Result<String> {
    String::from_utf8(read_bytes(path)?).map_err(|e| IoError::Invalid {
        path: path.to_path_buf(),
        what: format!(
            "byte {} is not UTF-8; save the file as UTF-8 text",
            e.utf8_error().valid_up_to()
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_one_mark_in_either_decoding() {
        assert_eq!(strip_bom("\u{feff}{}"), "{}");
        assert_eq!(strip_bom("\u{ef}\u{bb}\u{bf}a"), "a");
        assert_eq!(strip_bom("\u{feff}\u{feff}a"), "\u{feff}a");
        assert_eq!(strip_bom("a\u{feff}"), "a\u{feff}");
    }
}
