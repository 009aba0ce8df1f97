//! The subset of YAML that OpenCV's FileStorage writes (and that hand-written OpenCV calibration
//! files use): block mappings and sequences by indentation, flow sequences `[ ... ]` that may span
//! lines, plain or quoted scalars, `#` comments, `%YAML:1.0` and `---` lines, and tags such as
//! `!!opencv-matrix` (recorded and otherwise ignored). Anchors, aliases, multi-line scalars and
//! flow mappings are not part of it and are reported as errors rather than misread.

use crate::{ExportError, Result};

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
        format: "OpenCV YAML",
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
    let root = parse_block(&lines, &mut i, first.indent)?;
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
    let mut quote: Option<char> = None;
    let mut previous = ' ';
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && previous.is_whitespace() => return &line[..i],
            None => {}
        }
        previous = c;
    }
    line
}

fn parse_block(lines: &[Line], i: &mut usize, indent: usize) -> Result<Node> {
    let line = lines[*i].number;
    if is_item(lines[*i].text) {
        let mut items = Vec::new();
        while let Some(l) = lines
            .get(*i)
            .filter(|l| l.indent == indent && is_item(l.text))
        {
            let rest = l.text[1..].trim_start();
            *i += 1;
            if rest.is_empty() {
                items.push(nested_or_empty(lines, i, indent, l.number)?);
            } else {
                items.push(inline_value(lines, i, rest, l.number)?);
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
                    parse_block(lines, i, indent)?
                }
                _ => nested_or_empty(lines, i, indent, l.number)?,
            }
        } else {
            inline_value(lines, i, rest, l.number)?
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

/// The block under a line that ends in `:` or `-`, or an empty scalar when nothing is indented
/// deeper.
fn nested_or_empty(lines: &[Line], i: &mut usize, indent: usize, line: usize) -> Result<Node> {
    match lines.get(*i) {
        Some(next) if next.indent > indent => parse_block(lines, i, next.indent),
        _ => Ok(Node {
            line,
            value: Value::Scalar(String::new()),
        }),
    }
}

fn split_key(text: &str) -> Option<(String, &str)> {
    let (key, rest) = if let Some(quoted) = text.strip_prefix('"') {
        let end = quoted.find('"')?;
        let rest = quoted[end + 1..].trim_start().strip_prefix(':')?;
        (quoted[..end].to_string(), rest)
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

/// A value written on the line of its key or dash: a scalar, or a flow sequence that may
/// continue on the next lines.
fn inline_value(lines: &[Line], i: &mut usize, rest: &str, line: usize) -> Result<Node> {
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
            value: Value::Scalar(unquote(rest)),
        });
    }
    let mut text = rest.to_string();
    while depth(&text) > 0 {
        let Some(next) = lines.get(*i) else {
            return Err(parse_error(
                line,
                "a `[` list is never closed with `]`".into(),
            ));
        };
        text.push(' ');
        text.push_str(next.text);
        *i += 1;
    }
    let mut chars = text.char_indices().peekable();
    let node = parse_flow(&text, &mut chars, line)?;
    if chars.any(|(_, c)| !c.is_whitespace()) {
        return Err(parse_error(
            line,
            format!("unexpected text after the list in {text:?}"),
        ));
    }
    Ok(node)
}

fn depth(text: &str) -> i32 {
    text.chars().fold(0, |d, c| match c {
        '[' => d + 1,
        ']' => d - 1,
        _ => d,
    })
}

type Chars<'a> = std::iter::Peekable<std::str::CharIndices<'a>>;

fn parse_flow(text: &str, chars: &mut Chars, line: usize) -> Result<Node> {
    skip_space(chars);
    if chars.peek().map(|(_, c)| *c) == Some('[') {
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
            items.push(parse_flow(text, chars, line)?);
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
    let mut end = start;
    while let Some(&(i, c)) = chars.peek() {
        if c == ',' || c == ']' || c == '[' {
            break;
        }
        end = i + c.len_utf8();
        chars.next();
    }
    Ok(Node {
        line,
        value: Value::Scalar(unquote(text[start..end].trim())),
    })
}

fn skip_space(chars: &mut Chars) {
    while chars.peek().is_some_and(|(_, c)| c.is_whitespace()) {
        chars.next();
    }
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2 && s.starts_with('"') && s.ends_with('"') {
        return s[1..s.len() - 1]
            .replace("\\\"", "\"")
            .replace("\\\\", "\\");
    }
    if s.len() >= 2 && s.starts_with('\'') && s.ends_with('\'') {
        return s[1..s.len() - 1].replace("''", "'");
    }
    s.to_string()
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
