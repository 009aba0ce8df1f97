use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::text::{read_utf8, strip_bom};
use crate::{write_atomic, IoError, Result, MAX_JSON_DEPTH};

/// A kind of JSON file collinear reads and writes: its `"format"` tag and the newest `"version"`
/// this build understands.
pub trait JsonDocument: Serialize + DeserializeOwned {
    /// The value of the top-level `"format"` field, e.g. `"collinear-observations"`.
    const FORMAT: &'static str;
    /// The version written, and the newest one read.
    const VERSION: u32;
}

#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u32>,
}

#[derive(Serialize)]
struct Tagged<'a, T> {
    format: &'static str,
    version: u32,
    #[serde(flatten)]
    body: &'a T,
}

/// Serialises a document with its `"format"` and `"version"` fields first.
pub fn to_json_string<T: JsonDocument>(doc: &T) -> String {
    let tagged = Tagged {
        format: T::FORMAT,
        version: T::VERSION,
        body: doc,
    };
    // Serialising plain data with string keys cannot fail; fall back to an empty object rather
    // than panic should a future type break that.
    serde_json::to_string_pretty(&tagged).unwrap_or_else(|_| String::from("{}"))
}

/// The error of serde_json as an [`IoError::Parse`] naming `origin`, with a hint for the
/// errors a damaged or foreign file gives.
fn parse_error(origin: &Path, e: serde_json::Error) -> IoError {
    let mut message = e.to_string();
    if message.contains("recursion limit") {
        message.push_str(&format!(
            " (brackets nest deeper than {MAX_JSON_DEPTH} levels; collinear's files nest fewer than 10, so this is not one of them or it is damaged)"
        ));
    }
    IoError::Parse {
        path: origin.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message,
    }
}

/// Parses a document from text (a leading byte-order mark is skipped); `origin` names where
/// the text came from, for error messages.
pub fn from_json_str<T: JsonDocument>(text: &str, origin: &Path) -> Result<T> {
    let text = strip_bom(text);
    let parse_err = |e| parse_error(origin, e);
    let header: Header = serde_json::from_str(text).map_err(parse_err)?;
    let found = header.format.unwrap_or_default();
    if found != T::FORMAT {
        return Err(IoError::WrongFormat {
            path: origin.to_path_buf(),
            expected: T::FORMAT,
            found,
        });
    }
    let version = header.version.ok_or_else(|| IoError::Invalid {
        path: origin.to_path_buf(),
        what: "the top-level \"version\" field is missing".into(),
    })?;
    if version > T::VERSION {
        return Err(IoError::NewerVersion {
            path: origin.to_path_buf(),
            format: T::FORMAT,
            found: version,
            supported: T::VERSION,
        });
    }
    serde_json::from_str(text).map_err(parse_err)
}

/// Reads and checks a document from a file.
pub fn read_json<T: JsonDocument>(path: &Path) -> Result<T> {
    from_json_str(&read_utf8(path)?, path)
}

/// Writes a document whole or not at all.
pub fn write_json<T: JsonDocument>(path: &Path, doc: &T) -> Result<()> {
    let mut text = to_json_string(doc);
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Reads any plain JSON value (e.g. a simulation spec) with errors that name the file, line and
/// column.
pub fn read_json_value<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = read_utf8(path)?;
    serde_json::from_str(strip_bom(&text)).map_err(|e| parse_error(path, e))
}
