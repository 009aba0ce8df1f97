//! RFC 4180 CSV text: the cells of a record, and quoting on write.
//!
//! Cells are separated by commas. A cell in double quotes may hold commas, line breaks and
//! quotes written twice (`""`); spaces around the quotes are ignored. Unquoted cells are
//! trimmed and keep any quote inside them as it is.

use std::borrow::Cow;

/// One record: the line it starts on (1-based) and its cells.
#[derive(Debug)]
pub(crate) struct Record {
    pub line: usize,
    pub cells: Vec<String>,
}

#[derive(Clone, Copy, PartialEq)]
enum State {
    /// Before a cell's first character.
    Start,
    Unquoted,
    Quoted,
    /// After a quoted cell's closing quote.
    Closed,
}

/// The records of `text`. Blank lines are skipped, and so are lines starting with `#` outside
/// a record when `comments`. The error is the line and what is wrong there.
pub(crate) fn records(text: &str, comments: bool) -> Result<Vec<Record>, (usize, String)> {
    let mut out = Vec::new();
    let (mut pos, mut line) = (0, 1);
    while pos < text.len() {
        let rest = &text[pos..];
        let first = rest.split('\n').next().unwrap_or("").trim();
        if first.is_empty() || (comments && first.starts_with('#')) {
            let skip = rest.find('\n').map_or(rest.len(), |i| i + 1);
            pos += skip;
            line += 1;
            continue;
        }
        let (cells, used, breaks) = record(rest, line)?;
        out.push(Record { line, cells });
        pos += used;
        line += breaks;
    }
    Ok(out)
}

/// The cells of the one record `line` holds (see [`records`]).
pub(crate) fn cells(line: &str, number: usize) -> Result<Vec<String>, (usize, String)> {
    Ok(record(line, number)?.0)
}

/// Parses the record at the start of `text` (which starts on line `line`): its cells, the
/// bytes it used (with its line break) and the line breaks it used.
fn record(text: &str, line: usize) -> Result<(Vec<String>, usize, usize), (usize, String)> {
    let mut cells = Vec::new();
    let mut cell = String::new();
    let mut state = State::Start;
    let mut breaks = 0;
    let mut chars = text.char_indices().peekable();
    let finish = |cell: &mut String, state: State| {
        let text = std::mem::take(cell);
        if state == State::Unquoted {
            text.trim().to_string()
        } else {
            text
        }
    };
    while let Some((i, ch)) = chars.next() {
        match (state, ch) {
            (State::Quoted, '"') if chars.peek().is_some_and(|&(_, c)| c == '"') => {
                chars.next();
                cell.push('"');
            }
            (State::Quoted, '"') => state = State::Closed,
            (State::Quoted, c) => {
                breaks += usize::from(c == '\n');
                cell.push(c);
            }
            (_, '\n') => {
                cells.push(finish(&mut cell, state));
                return Ok((cells, i + 1, breaks + 1));
            }
            (_, ',') => {
                cells.push(finish(&mut cell, state));
                state = State::Start;
            }
            (State::Start, '"') => state = State::Quoted,
            (State::Start | State::Closed, c) if c.is_whitespace() => {}
            (State::Closed, c) => {
                return Err((
                    line + breaks,
                    format!(
                        "{c:?} after the closing quote of a cell; inside quotes, write a quote twice (\"\")"
                    ),
                ))
            }
            (State::Start | State::Unquoted, c) => {
                state = State::Unquoted;
                cell.push(c);
            }
        }
    }
    if state == State::Quoted {
        return Err((
            line,
            "a quoted cell that starts here is never closed; close it with a quote (\")".into(),
        ));
    }
    cells.push(finish(&mut cell, state));
    Ok((cells, text.len(), breaks))
}

/// `cell` as a CSV cell that reads back as exactly `cell`: in quotes (inner quotes doubled)
/// when it holds a comma, quote or line break, starts or ends with white space, or starts with
/// `#` (a comment where it starts a line).
pub(crate) fn quote(cell: &str) -> Cow<'_, str> {
    let needs = cell.contains([',', '"', '\n', '\r'])
        || cell.starts_with(char::is_whitespace)
        || cell.ends_with(char::is_whitespace)
        || cell.starts_with('#');
    if needs {
        Cow::Owned(format!("\"{}\"", cell.replace('"', "\"\"")))
    } else {
        Cow::Borrowed(cell)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(text: &str) -> Vec<(usize, Vec<String>)> {
        records(text, true)
            .unwrap()
            .into_iter()
            .map(|r| (r.line, r.cells))
            .collect()
    }

    #[test]
    fn quoted_cells_hold_commas_quotes_and_line_breaks() {
        let text = "# c\n a , \"b,\"\"c\"\"\" ,\"\"\n\n\"x\ny\",z\r\nlast";
        assert_eq!(
            all(text),
            vec![
                (2, vec!["a".into(), "b,\"c\"".into(), String::new()]),
                (4, vec!["x\ny".into(), "z".into()]),
                (6, vec!["last".into()]),
            ]
        );
        // A quote inside an unquoted cell is kept as it is.
        assert_eq!(cells("a\"b,c", 1).unwrap(), vec!["a\"b", "c"]);
    }

    #[test]
    fn broken_quoting_names_the_line() {
        let e = records("a\n\"b\nc\n", true).unwrap_err();
        assert!(e.0 == 2 && e.1.contains("never closed"), "{e:?}");
        let e = records("a\n\"b\nc\"d\n", true).unwrap_err();
        assert!(e.0 == 3 && e.1.contains("after the closing quote"), "{e:?}");
    }

    #[test]
    fn quoted_cells_read_back_exactly() {
        for name in [
            "plain", "a,b", "q\"q", " lead", "#x", "l\nb\r\n", "", "tab\t", "é\\",
        ] {
            let line = format!("{},1\n", quote(name));
            assert_eq!(cells(&line, 1).unwrap()[0], name, "{line:?}");
        }
        assert_eq!(quote("plain"), "plain");
    }
}
