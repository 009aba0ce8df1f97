//! The subset of YAML that OpenCV's FileStorage writes (and that hand-written OpenCV calibration
//! files use): block mappings and sequences by indentation, flow sequences `[ ... ]` that may span
//! lines, plain or quoted scalars, `#` comments, `%YAML:1.0` and `---` lines, and tags such as
//! `!!opencv-matrix` (recorded and otherwise ignored). Anchors, aliases, multi-line scalars and
//! flow mappings are not part of it and are reported as errors rather than misread. Values nest
//! at most [`crate::MAX_NESTING_DEPTH`] levels. [`quoted`] writes the strings this reader (and
//! OpenCV's) reads back exactly.

use crate::error::check_depth;
use crate::{ExportError, Result};

const FORMAT: &str = "OpenCV YAML";

/// A parsed value with the line (1-based) it started on.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Node {
    pub line: usize,
    pub value: Value,
}

#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Value {
    Scalar(String),
    Seq(Vec<Node>),
    Map(Vec<(String, Node)>),
}

impl Node {
    /// The value at `key` of a mapping.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    pub fn as_f64(&self) -> Result<f64> {
        let Value::Scalar(s) = &self.value else {
            return Err(parse_error(self.line, "expected a number".into()));
        };
        parse_number(s).ok_or_else(|| parse_error(self.line, format!("{s:?} is not a number")))
    }

    /// A sequence of numbers (flow or block).
    pub fn as_f64_list(&self) -> Result<Vec<f64>> {
        let Value::Seq(items) = &self.value else {
            return Err(parse_error(self.line, "expected a list of numbers".into()));
        };
        items.iter().map(Node::as_f64).collect()
    }
}

pub(crate) fn parse_error(line: usize, message: String) -> ExportError {
    ExportError::Parse {
        format: FORMAT,
        line,
        message,
    }
}

fn parse_number(s: &str) -> Option<f64> {
    match s.to_ascii_lowercase().as_str() {
        ".nan" => Some(f64::NAN),
        ".inf" | "+.inf" => Some(f64::INFINITY),
        "-.inf" => Some(f64::NEG_INFINITY),
        _ => s.parse().ok(),
    }
}

struct Line<'a> {
    number: usize,
    indent: usize,
    text: &'a str,
}

/// Parses a document; the top level must be a mapping.
pub(crate) fn parse(text: &str) -> Result<Node> {
    let lines: Vec<Line> = text
        .lines()
        .enumerate()
        .filter_map(|(i, raw)| {
            let content = strip_comment(raw).trim_end();
            let text = content.trim_start();
            let skip = text.is_empty()
                || text.starts_with('%')
                || text == "---"
                || text == "..."
                || text.starts_with("--- ");
            (!skip).then(|| Line {
                number: i + 1,
                indent: content.len() - text.len(),
                text,
            })
        })
        .collect();
    let Some(first) = lines.first() else {
        return Err(parse_error(1, "the file holds no values".into()));
    };
    let mut i = 0;
    let root = parse_block(&lines, &mut i, first.indent, 1)?;
    if let Some(extra) = lines.get(i) {
        return Err(parse_error(
            extra.number,
            format!("unexpected indentation before {:?}", extra.text),
        ));
    }
    match root.value {
        Value::Map(_) => Ok(root),
        _ => Err(parse_error(
            root.line,
            "the top level is not a mapping of keys".into(),
        )),
    }
}

/// Drops a `#` comment that is not inside quotes.
fn strip_comment(line: &str) -> &str {
    Unquoted::new(line)
        .find(|&(_, c, previous)| c == '#' && previous.is_whitespace())
        .map_or(line, |(i, _, _)| &line[..i])
}

/// The characters of a line outside its quoted scalars, with their byte offsets and the
/// character before each. A quote opens a scalar at the start of the line or after white
/// space, `[`, `,` or `:`; an unclosed one runs to the end of the line.
struct Unquoted<'a> {
    text: &'a str,
    pos: usize,
    previous: char,
}

impl<'a> Unquoted<'a> {
    fn new(text: &'a str) -> Self {
        Unquoted {
            text,
            pos: 0,
            previous: ' ',
        }
    }
}

impl Iterator for Unquoted<'_> {
    type Item = (usize, char, char);

    fn next(&mut self) -> Option<(usize, char, char)> {
        loop {
            let rest = self.text.get(self.pos..)?;
            let c = rest.chars().next()?;
            let opens = (c == '"' || c == '\'')
                && (self.previous.is_whitespace() || matches!(self.previous, '[' | ',' | ':'));
            let at = self.pos;
            self.pos += if opens {
                quoted_len(rest).unwrap_or(rest.len())
            } else {
                c.len_utf8()
            };
            let previous = std::mem::replace(&mut self.previous, c);
            if !opens {
                return Some((at, c, previous));
            }
        }
    }
}

/// The byte length of the quoted scalar that `s` starts with (`"` with backslash escapes, or
/// `'` with `''` for a quote), closing quote included; `None` when it is never closed.
fn quoted_len(s: &str) -> Option<usize> {
    let quote = s.chars().next()?;
    let mut chars = s.char_indices().skip(1);
    while let Some((i, c)) = chars.next() {
        match c {
            '\\' if quote == '"' => {
                chars.next();
            }
            c if c == quote => {
                if quote == '\'' && s[i + 1..].starts_with('\'') {
                    chars.next();
                } else {
                    return Some(i + 1);
                }
            }
            _ => {}
        }
    }
    None
}

fn parse_block(lines: &[Line], i: &mut usize, indent: usize, depth: usize) -> Result<Node> {
    let Some(first) = lines.get(*i) else {
        return Err(parse_error(
            0,
            "the file ends where a value should be".into(),
        ));
    };
    let line = first.number;
    check_depth(FORMAT, line, depth)?;
    if is_item(first.text) {
        let mut items = Vec::new();
        while let Some(l) = lines
            .get(*i)
            .filter(|l| l.indent == indent && is_item(l.text))
        {
            let rest = l.text[1..].trim_start();
            *i += 1;
            if rest.is_empty() {
                items.push(nested_or_empty(lines, i, indent, l.number, depth)?);
            } else {
                items.push(inline_value(lines, i, rest, l.number, depth + 1)?);
            }
        }
        return Ok(Node {
            line,
            value: Value::Seq(items),
        });
    }
    let mut entries = Vec::new();
    while let Some(l) = lines
        .get(*i)
        .filter(|l| l.indent == indent && !is_item(l.text))
    {
        let (key, rest) = split_key(l.text).ok_or_else(|| {
            parse_error(
                l.number,
                format!("expected `key: value`, found {:?}", l.text),
            )
        })?;
        *i += 1;
        let rest = strip_tag(rest);
        let value = if rest.is_empty() {
            match lines.get(*i) {
                Some(next) if next.indent == indent && is_item(next.text) => {
                    parse_block(lines, i, indent, depth + 1)?
                }
                _ => nested_or_empty(lines, i, indent, l.number, depth)?,
            }
        } else {
            inline_value(lines, i, rest, l.number, depth + 1)?
        };
        entries.push((key, value));
    }
    Ok(Node {
        line,
        value: Value::Map(entries),
    })
}

fn is_item(text: &str) -> bool {
    text == "-" || text.starts_with("- ")
}

/// The block under a line that ends in `:` or `-` (of a block at `depth`), or an empty scalar
/// when nothing is indented deeper.
fn nested_or_empty(
    lines: &[Line],
    i: &mut usize,
    indent: usize,
    line: usize,
    depth: usize,
) -> Result<Node> {
    match lines.get(*i) {
        Some(next) if next.indent > indent => parse_block(lines, i, next.indent, depth + 1),
        _ => Ok(Node {
            line,
            value: Value::Scalar(String::new()),
        }),
    }
}

fn split_key(text: &str) -> Option<(String, &str)> {
    let (key, rest) = if text.starts_with(['"', '\'']) {
        let len = quoted_len(text)?;
        let rest = text[len..].trim_start().strip_prefix(':')?;
        (scalar(&text[..len], 0).ok()?, rest)
    } else {
        let colon = text
            .find(": ")
            .or_else(|| text.ends_with(':').then(|| text.len() - 1))?;
        (text[..colon].trim().to_string(), &text[colon + 1..])
    };
    Some((key, rest.trim()))
}

fn strip_tag(rest: &str) -> &str {
    if rest.starts_with('!') {
        rest.split_once(char::is_whitespace)
            .map_or("", |(_, after)| after.trim_start())
    } else {
        rest
    }
}

/// A value written on the line of its key or dash (at `depth`): a scalar, or a flow sequence
/// that may continue on the next lines.
fn inline_value(
    lines: &[Line],
    i: &mut usize,
    rest: &str,
    line: usize,
    depth: usize,
) -> Result<Node> {
    if rest.starts_with('{')
        || rest.starts_with('&')
        || rest.starts_with('*')
        || rest.starts_with('|')
        || rest.starts_with('>')
    {
        return Err(parse_error(
            line,
            format!("{rest:?}: flow mappings, anchors and block scalars are not OpenCV FileStorage YAML"),
        ));
    }
    if !rest.starts_with('[') {
        return Ok(Node {
            line,
            value: Value::Scalar(scalar(rest, line)?),
        });
    }
    let mut text = rest.to_string();
    let mut open = brackets(rest);
    while open > 0 {
        let Some(next) = lines.get(*i) else {
            return Err(parse_error(
                line,
                "a `[` list is never closed with `]`".into(),
            ));
        };
        text.push(' ');
        text.push_str(next.text);
        open += brackets(next.text);
        *i += 1;
    }
    let mut chars = text.char_indices().peekable();
    let node = parse_flow(&text, &mut chars, line, depth)?;
    if chars.any(|(_, c)| !c.is_whitespace()) {
        return Err(parse_error(
            line,
            format!("unexpected text after the list in {text:?}"),
        ));
    }
    Ok(node)
}

/// `[` less `]` outside the quoted scalars of a line.
fn brackets(text: &str) -> i64 {
    Unquoted::new(text).fold(0, |d, (_, c, _)| match c {
        '[' => d + 1,
        ']' => d - 1,
        _ => d,
    })
}

type Chars<'a> = std::iter::Peekable<std::str::CharIndices<'a>>;

/// A flow value at `depth`: a `[ ... ]` list or a scalar (plain or quoted).
fn parse_flow(text: &str, chars: &mut Chars, line: usize, depth: usize) -> Result<Node> {
    skip_space(chars);
    if chars.peek().map(|(_, c)| *c) == Some('[') {
        check_depth(FORMAT, line, depth)?;
        chars.next();
        let mut items = Vec::new();
        loop {
            skip_space(chars);
            match chars.peek().map(|(_, c)| *c) {
                Some(']') => {
                    chars.next();
                    break;
                }
                None => return Err(parse_error(line, "unterminated `[` list".into())),
                _ => {}
            }
            items.push(parse_flow(text, chars, line, depth + 1)?);
            skip_space(chars);
            match chars.next().map(|(_, c)| c) {
                Some(',') => {}
                Some(']') => break,
                other => {
                    return Err(parse_error(
                        line,
                        format!("expected `,` or `]` in a list, found {other:?}"),
                    ))
                }
            }
        }
        return Ok(Node {
            line,
            value: Value::Seq(items),
        });
    }
    let start = chars.peek().map_or(text.len(), |(i, _)| *i);
    let rest = &text[start..];
    let len = if rest.starts_with(['"', '\'']) {
        quoted_len(rest)
            .ok_or_else(|| parse_error(line, "a quoted string is never closed".into()))?
    } else {
        rest.find([',', ']', '[']).unwrap_or(rest.len())
    };
    let end = start + len;
    while chars.peek().is_some_and(|(i, _)| *i < end) {
        chars.next();
    }
    Ok(Node {
        line,
        value: Value::Scalar(scalar(&text[start..end], line)?),
    })
}

fn skip_space(chars: &mut Chars) {
    while chars.peek().is_some_and(|(_, c)| c.is_whitespace()) {
        chars.next();
    }
}

/// The text of a plain or quoted scalar (escapes decoded).
fn scalar(s: &str, line: usize) -> Result<String> {
    let s = s.trim();
    if !s.starts_with(['"', '\'']) {
        return Ok(s.to_string());
    }
    let len = quoted_len(s)
        .ok_or_else(|| parse_error(line, format!("the quoted string {s:?} is never closed")))?;
    if len != s.len() {
        return Err(parse_error(
            line,
            format!("unexpected text after the quoted string in {s:?}"),
        ));
    }
    let inner = &s[1..len - 1];
    if s.starts_with('\'') {
        return Ok(inner.replace("''", "'"));
    }
    Ok(unescape(inner))
}

/// The escapes of a double-quoted scalar decoded: `\\ \" \' \/ \n \r \t \0` and `\xHH`,
/// `\uHHHH`, `\UHHHHHHHH`; any other backslash is kept as it is.
fn unescape(inner: &str) -> String {
    let mut out = String::with_capacity(inner.len());
    let mut rest = inner;
    while let Some(at) = rest.find('\\') {
        out.push_str(&rest[..at]);
        let after = &rest[at + 1..];
        let (decoded, used) = match after.chars().next() {
            Some('n') => (Some('\n'), 1),
            Some('r') => (Some('\r'), 1),
            Some('t') => (Some('\t'), 1),
            Some('0') => (Some('\0'), 1),
            Some(c @ ('\\' | '"' | '\'' | '/')) => (Some(c), 1),
            Some(c @ ('x' | 'u' | 'U')) => {
                let digits = match c {
                    'x' => 2,
                    'u' => 4,
                    _ => 8,
                };
                let code = after
                    .get(1..=digits)
                    .filter(|h| h.chars().all(|d| d.is_ascii_hexdigit()))
                    .and_then(|h| u32::from_str_radix(h, 16).ok())
                    .and_then(char::from_u32);
                (code, 1 + digits)
            }
            _ => (None, 0),
        };
        match decoded {
            Some(c) => {
                out.push(c);
                rest = &after[used..];
            }
            None => {
                out.push('\\');
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// `s` as a double-quoted scalar that [`parse`] reads back exactly: `"`, `\`, newline, CR and
/// tab as `\"`, `\\`, `\n`, `\r`, `\t` (which OpenCV's FileStorage reads too), the other C0
/// control characters as YAML's `\u00HH`, everything else (DEL and non-ASCII too) as it is, in
/// UTF-8. No escape gets a C0 control character through OpenCV 5.1's reader: it drops the `\u`
/// (reading `00HH`), and its `\xHH` misreads and can swallow the closing quote, its own
/// writing of them included.
pub(crate) fn quoted(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c < ' ' => out.push_str(&format!("\\u{:04x}", u32::from(c))),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_opencv_matrices_lists_and_scalars() {
        let text = "%YAML:1.0\n---\nname: \"a # b\" # comment\nimages:\n  - left01.jpg\n  - left02.jpg\n\
                    m: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: d\n   data: [ 1., -2.5e-01,\n       3.0e+02 ]\nn: 7\n";
        let doc = parse(text).unwrap();
        assert_eq!(
            doc.get("name").unwrap().value,
            Value::Scalar("a # b".into())
        );
        let Value::Seq(images) = &doc.get("images").unwrap().value else {
            panic!()
        };
        assert_eq!(images.len(), 2);
        let m = doc.get("m").unwrap();
        assert_eq!(
            m.get("data").unwrap().as_f64_list().unwrap(),
            vec![1.0, -0.25, 300.0]
        );
        assert_eq!(doc.get("n").unwrap().as_f64().unwrap(), 7.0);
        assert_eq!(doc.get("n").unwrap().line, 13);
    }

    #[test]
    fn malformed_input_names_the_line() {
        let err = parse("a: 1\nb: [ 1, 2\n").unwrap_err().to_string();
        assert!(
            err.contains("line 2") && err.contains("never closed"),
            "{err}"
        );
        let err = parse("a: 1\n   b: 2\n").unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
        let err = parse("a: {x: 1}\n").unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
    }
}
