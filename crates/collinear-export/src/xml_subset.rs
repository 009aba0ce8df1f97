//! The subset of XML that OpenCV's FileStorage writes, read into the same tree as
//! [`crate::yaml_subset`] so that one set of readers serves both: `<opencv_storage>` holding
//! elements; an element with child elements is a mapping (children named `_` make a sequence,
//! as FileStorage writes unnamed items); an element with text only is a scalar, or a sequence
//! when the text holds several whitespace-separated tokens (FileStorage's `data` of a matrix,
//! or a list of quoted strings). Attributes (`type_id="opencv-matrix"`) are ignored, as are the
//! `<?xml ?>` declaration and `<!-- -->` comments. Text holds the five predefined entities and
//! character references (`&#10;`, `&#x0a;`, as FileStorage writes control characters); other
//! entities, CDATA and mixed content are errors that name the line. Elements nest at most
//! [`crate::MAX_NESTING_DEPTH`] levels.

use crate::error::check_depth;
use crate::yaml_subset::{Node, Value};
use crate::{ExportError, Result};

const FORMAT: &str = "OpenCV XML";

fn xml_error(line: usize, message: String) -> ExportError {
    ExportError::Parse {
        format: FORMAT,
        line,
        message,
    }
}

struct Cursor<'a> {
    text: &'a str,
    pos: usize,
    line: usize,
}

impl Cursor<'_> {
    fn rest(&self) -> &str {
        &self.text[self.pos..]
    }

    fn advance(&mut self, n: usize) {
        self.line += self.text[self.pos..self.pos + n].matches('\n').count();
        self.pos += n;
    }

    /// Skips whitespace, comments and processing instructions.
    fn skip_misc(&mut self) -> Result<()> {
        loop {
            let trimmed = self.rest().len() - self.rest().trim_start().len();
            self.advance(trimmed);
            let (open, close) = if self.rest().starts_with("<!--") {
                ("<!--", "-->")
            } else if self.rest().starts_with("<?") {
                ("<?", "?>")
            } else {
                return Ok(());
            };
            let end = self.rest().find(close).ok_or_else(|| {
                xml_error(
                    self.line,
                    format!("`{open}` is never closed with `{close}`"),
                )
            })?;
            self.advance(end + close.len());
        }
    }
}

/// Parses a FileStorage XML document; the root element (`opencv_storage`) becomes the
/// top-level mapping.
pub(crate) fn parse(text: &str) -> Result<Node> {
    let mut cursor = Cursor {
        text,
        pos: 0,
        line: 1,
    };
    cursor.skip_misc()?;
    if !cursor.rest().starts_with('<') {
        return Err(xml_error(cursor.line, "no root element".into()));
    }
    let (_, root) = element(&mut cursor, 1)?;
    cursor.skip_misc()?;
    if !cursor.rest().is_empty() {
        return Err(xml_error(cursor.line, "text after the root element".into()));
    }
    match root.value {
        Value::Map(_) => Ok(root),
        _ => Err(xml_error(
            root.line,
            "the root element holds no named elements".into(),
        )),
    }
}

/// One element at the cursor (which is on its `<`), `depth` elements deep: its name and value.
fn element(cursor: &mut Cursor, depth: usize) -> Result<(String, Node)> {
    let line = cursor.line;
    check_depth(FORMAT, line, depth)?;
    let end = cursor
        .rest()
        .find('>')
        .ok_or_else(|| xml_error(line, "a tag is never closed with `>`".into()))?;
    let tag = cursor.rest()[1..end].to_string();
    cursor.advance(end + 1);
    let self_closing = tag.ends_with('/');
    let name = tag
        .trim_end_matches('/')
        .split_whitespace()
        .next()
        .unwrap_or("")
        .to_string();
    if name.is_empty() || name.starts_with('/') || name.starts_with('!') {
        return Err(xml_error(line, format!("unexpected tag <{tag}>")));
    }
    if self_closing {
        return Ok((
            name,
            Node {
                line,
                value: Value::Scalar(String::new()),
            },
        ));
    }
    let mut children: Vec<(String, Node)> = Vec::new();
    let mut text = String::new();
    let mut text_line = cursor.line;
    loop {
        let next = cursor
            .rest()
            .find('<')
            .ok_or_else(|| xml_error(line, format!("<{name}> is never closed with </{name}>")))?;
        let chunk = &cursor.rest()[..next];
        if !chunk.trim().is_empty() {
            if text.is_empty() {
                text_line = cursor.line
                    + chunk[..chunk.len() - chunk.trim_start().len()]
                        .matches('\n')
                        .count();
            }
            text.push_str(chunk);
            text.push(' ');
        }
        cursor.advance(next);
        if cursor.rest().starts_with("<!--") || cursor.rest().starts_with("<?") {
            cursor.skip_misc()?;
            continue;
        }
        if cursor.rest().starts_with("<![CDATA[") {
            return Err(xml_error(
                cursor.line,
                "CDATA sections are not FileStorage XML".into(),
            ));
        }
        if let Some(after) = cursor.rest().strip_prefix("</") {
            let close_line = cursor.line;
            let close_end = after.find('>').ok_or_else(|| {
                xml_error(close_line, "a closing tag is never closed with `>`".into())
            })?;
            let closing = after[..close_end].trim().to_string();
            if closing != name {
                return Err(xml_error(
                    close_line,
                    format!("</{closing}> closes <{name}> (opened on line {line})"),
                ));
            }
            cursor.advance(2 + close_end + 1);
            break;
        }
        children.push(element(cursor, depth + 1)?);
    }
    if !children.is_empty() {
        if !text.trim().is_empty() {
            return Err(xml_error(
                text_line,
                format!("<{name}> mixes text and elements"),
            ));
        }
        let value = if children.iter().all(|(n, _)| n == "_") {
            Value::Seq(children.into_iter().map(|(_, n)| n).collect())
        } else {
            Value::Map(children)
        };
        return Ok((name, Node { line, value }));
    }
    let tokens = tokens(&text, text_line)?;
    let value = match tokens.len() {
        0 => Value::Scalar(String::new()),
        1 => Value::Scalar(tokens.into_iter().next().unwrap_or_default()),
        _ => Value::Seq(
            tokens
                .into_iter()
                .map(|t| Node {
                    line: text_line,
                    value: Value::Scalar(t),
                })
                .collect(),
        ),
    };
    Ok((
        name,
        Node {
            line: text_line.max(line),
            value,
        },
    ))
}

/// Whitespace-separated tokens, a double-quoted string being one token; entities decoded.
fn tokens(text: &str, line: usize) -> Result<Vec<String>> {
    let mut out = Vec::new();
    let mut chars = text.chars().peekable();
    while let Some(&c) = chars.peek() {
        if c.is_ascii_whitespace() {
            chars.next();
            continue;
        }
        let mut token = String::new();
        if c == '"' {
            chars.next();
            loop {
                match chars.next() {
                    Some('"') => break,
                    Some(ch) => token.push(ch),
                    None => return Err(xml_error(line, "a quoted string is never closed".into())),
                }
            }
        } else {
            while let Some(&ch) = chars.peek() {
                if ch.is_ascii_whitespace() {
                    break;
                }
                token.push(ch);
                chars.next();
            }
        }
        out.push(decode(&token, line)?);
    }
    Ok(out)
}

fn decode(token: &str, line: usize) -> Result<String> {
    if !token.contains('&') {
        return Ok(token.to_string());
    }
    let mut out = String::new();
    let mut rest = token;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        let end = rest[i..]
            .find(';')
            .ok_or_else(|| xml_error(line, format!("unterminated entity in {token:?}")))?;
        let entity = &rest[i + 1..i + end];
        out.push(match entity {
            "lt" => '<',
            "gt" => '>',
            "amp" => '&',
            "quot" => '"',
            "apos" => '\'',
            _ => character_reference(entity)
                .ok_or_else(|| xml_error(line, format!("unknown entity &{entity};")))?,
        });
        rest = &rest[i + end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The character of a reference `#NN` (decimal) or `#xHH` (hexadecimal).
fn character_reference(entity: &str) -> Option<char> {
    let number = entity.strip_prefix('#')?;
    let (digits, radix) = match number.strip_prefix(['x', 'X']) {
        Some(hex) => (hex, 16),
        None => (number, 10),
    };
    if digits.is_empty() || !digits.chars().all(|c| c.is_digit(radix)) {
        return None;
    }
    u32::from_str_radix(digits, radix)
        .ok()
        .and_then(char::from_u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_matrices_sequences_and_scalars_with_lines() {
        let text = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<!-- a comment -->\n\
                    <image_width>640</image_width>\n<names>\n  \"a b.png\" \"c.png\"</names>\n\
                    <m type_id=\"opencv-matrix\">\n  <rows>1</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n\
                    \x20 <data>\n    1. -2.5e-01\n    3e2</data></m>\n<items>\n  <_>1</_>\n  <_>2</_></items>\n\
                    <empty/>\n</opencv_storage>\n";
        let doc = parse(text).unwrap();
        assert_eq!(doc.get("image_width").unwrap().as_f64().unwrap(), 640.0);
        assert_eq!(doc.get("image_width").unwrap().line, 4);
        let Value::Seq(names) = &doc.get("names").unwrap().value else {
            panic!()
        };
        assert_eq!(names[0].value, Value::Scalar("a b.png".into()));
        let m = doc.get("m").unwrap();
        assert_eq!(
            m.get("data").unwrap().as_f64_list().unwrap(),
            vec![1.0, -0.25, 300.0]
        );
        // The data's first number is on line 12, below `<data>`.
        assert_eq!(m.get("data").unwrap().line, 12);
        assert_eq!(
            doc.get("items").unwrap().as_f64_list().unwrap(),
            vec![1.0, 2.0]
        );
        assert_eq!(
            doc.get("empty").unwrap().value,
            Value::Scalar(String::new())
        );
    }

    #[test]
    fn malformed_xml_names_the_line() {
        for (text, line, what) in [
            ("<opencv_storage>\n<a>1</b>\n</opencv_storage>", 2, "closes"),
            ("<opencv_storage>\n<a>1</a>\n", 1, "never closed"),
            (
                "<opencv_storage>\n<a>1<b>2</b></a>\n</opencv_storage>",
                2,
                "mixes",
            ),
            (
                "<opencv_storage>\n\n<a>&bogus;</a></opencv_storage>",
                3,
                "entity",
            ),
        ] {
            let err = parse(text).unwrap_err().to_string();
            assert!(
                err.contains(&format!("line {line}")) && err.contains(what),
                "{text:?}: {err}"
            );
        }
    }
}
