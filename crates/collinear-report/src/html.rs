//! HTML pieces: escaping, figures, tables, number formatting and base64 for data URIs.
//!
//! Every string that comes from a result file (image names, model notes, warnings) is user
//! input and goes through [`escape`] before it reaches the page.

use std::fmt::Write as _;

/// Escapes text for HTML element content and quoted attribute values (also valid in SVG/XML).
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            // Control characters are not allowed in XML; a result file may still carry them.
            c if c.is_control() && c != '\n' && c != '\t' => out.push('\u{fffd}'),
            c => out.push(c),
        }
    }
    out
}

/// A plot in a `<figure data-plot="name">` with its caption (caption text is escaped here; the
/// SVG is trusted markup made by [`crate::svg`]).
pub fn figure(name: &str, svg: &str, caption: &str) -> String {
    format!(
        "<figure data-plot=\"{}\">{svg}<figcaption>{}</figcaption></figure>",
        escape(name),
        escape(caption)
    )
}

/// A paragraph saying a section of the result is absent, and what would fill it.
pub fn absent(what: &str) -> String {
    format!("<p class=\"absent\">{}</p>", escape(what))
}

/// A table with a header row; cells are escaped here. `highlight` rows get class "hi".
pub fn table(header: &[&str], rows: &[Vec<String>], highlight: &[bool]) -> String {
    let mut out = String::from("<table><thead><tr>");
    for h in header {
        let _ = write!(out, "<th>{}</th>", escape(h));
    }
    out.push_str("</tr></thead><tbody>");
    for (k, row) in rows.iter().enumerate() {
        if highlight.get(k).copied().unwrap_or(false) {
            out.push_str("<tr class=\"hi\">");
        } else {
            out.push_str("<tr>");
        }
        for cell in row {
            let _ = write!(out, "<td>{}</td>", escape(cell));
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>");
    out
}

/// `value` with `sig` significant digits (plain decimal notation where that is short; whole
/// numbers keep all their integer digits).
pub fn sig(value: f64, sig: usize) -> String {
    if !value.is_finite() {
        return if value.is_nan() {
            "n/a".to_string()
        } else {
            format!("{value}")
        };
    }
    if value == 0.0 {
        return "0".to_string();
    }
    let magnitude = value.abs().log10().floor() as i32;
    if !(-4..6).contains(&magnitude) {
        return format!("{value:.prec$e}", prec = sig.saturating_sub(1));
    }
    let decimals = (sig as i32 - 1 - magnitude).max(0) as usize;
    format!("{value:.decimals$}")
}

/// [`sig`] without trailing zeros ("50" rather than "50.0"), for multipliers and round lengths.
pub fn short(value: f64, digits: usize) -> String {
    let s = sig(value, digits);
    if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A parameter value with as many decimals as its standard deviation shows in two significant
/// digits (value and sigma then read off the same decimal place). Without a useful sigma,
/// six significant digits.
pub fn value_with_sigma(value: f64, sigma: f64) -> (String, String) {
    if !(sigma.is_finite() && sigma > 0.0 && value.is_finite()) {
        let s = if sigma == 0.0 {
            "fixed".to_string()
        } else {
            sig(sigma, 2)
        };
        return (sig(value, 6), s);
    }
    let magnitude = sigma.log10().floor() as i32;
    if !(-8..6).contains(&magnitude) || value.abs() >= 1e7 {
        return (format!("{value:.6e}"), format!("{sigma:.1e}"));
    }
    let decimals = (1 - magnitude).max(0) as usize;
    (format!("{value:.decimals$}"), format!("{sigma:.decimals$}"))
}

const BASE64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with padding (RFC 4648), for data URIs.
pub fn base64(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        let symbols = chunk.len() + 1;
        for k in 0..4 {
            if k < symbols {
                out.push(char::from(BASE64[((n >> (18 - 6 * k)) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup_quotes_and_control_characters() {
        assert_eq!(
            escape("<img src=x onerror=\"alert('1')\"> & co"),
            "&lt;img src=x onerror=&quot;alert(&#39;1&#39;)&quot;&gt; &amp; co"
        );
        assert_eq!(escape("left01.jpg"), "left01.jpg");
        assert_eq!(escape("a\u{0}b"), "a\u{fffd}b");
        assert_eq!(escape("ünïcode ✓"), "ünïcode ✓");
        // Escaped text parses back to the original inside XML.
        let raw = "</figure><script>x</script>\"'&amp;";
        let xml = format!("<p a=\"{}\">{}</p>", escape(raw), escape(raw));
        let doc = roxmltree::Document::parse(&xml).unwrap();
        assert_eq!(doc.root_element().text(), Some(raw));
        assert_eq!(doc.root_element().attribute("a"), Some(raw));
    }

    #[test]
    fn tables_and_figures_escape_what_they_are_given() {
        let t = table(&["image"], &[vec!["<b>".into()]], &[true]);
        assert!(t.contains("<tr class=\"hi\"><td>&lt;b&gt;</td></tr>"));
        let f = figure("x\"y", "<svg/>", "a<b");
        assert!(f.starts_with("<figure data-plot=\"x&quot;y\"><svg/>"));
        assert!(f.contains("<figcaption>a&lt;b</figcaption>"));
    }

    #[test]
    fn values_are_shown_to_the_decimal_of_their_sigma() {
        assert_eq!(
            value_with_sigma(760.123456, 0.0346),
            ("760.123".to_string(), "0.035".to_string())
        );
        assert_eq!(
            value_with_sigma(-0.201234, 0.00123),
            ("-0.2012".to_string(), "0.0012".to_string())
        );
        assert_eq!(
            value_with_sigma(652.0, 12.0),
            ("652".to_string(), "12".to_string())
        );
        assert_eq!(value_with_sigma(1.5, 0.0).1, "fixed");
        assert_eq!(sig(0.000123456, 3), "0.000123");
        assert_eq!(sig(1234.56, 3), "1235");
        assert_eq!(sig(f64::NAN, 3), "n/a");
        assert_eq!(sig(2.5e-7, 2), "2.5e-7");
        assert_eq!(short(50.0, 3), "50");
        assert_eq!(short(0.2, 3), "0.2");
        assert_eq!(short(0.25, 3), "0.25");
        assert_eq!(short(100.0, 3), "100");
    }

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (input, expected) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(input.as_bytes()), expected);
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }
}
