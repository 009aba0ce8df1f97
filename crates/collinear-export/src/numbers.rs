//! Number formatting shared by the text writers.

/// The shortest decimal text that reads back to the same `f64`, always with a decimal point and,
/// when an exponent is needed, a signed two-digit one (`1.5e-07`): the form that YAML 1.1
/// (PyYAML, which Kalibr uses), YAML 1.2, Python and OpenCV's FileStorage all read as a float.
/// Non-finite values are written as YAML's `.nan`, `.inf`, `-.inf`.
pub(crate) fn float_text(v: f64) -> String {
    if v.is_nan() {
        return ".nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 {
            ".inf".into()
        } else {
            "-.inf".into()
        };
    }
    let a = v.abs();
    if a == 0.0 || (1e-4..1e15).contains(&a) {
        let s = format!("{v}");
        return if s.contains('.') { s } else { format!("{s}.0") };
    }
    let s = format!("{v:e}");
    let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
    let mantissa = if mantissa.contains('.') {
        mantissa.to_string()
    } else {
        format!("{mantissa}.0")
    };
    let exponent: i32 = exponent.parse().unwrap_or(0);
    let sign = if exponent < 0 { '-' } else { '+' };
    format!("{mantissa}e{sign}{:02}", exponent.abs())
}

/// `values` as `[ a, b, c ]`.
pub(crate) fn float_list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| float_text(*v)).collect();
    format!("[ {} ]", items.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_reads_back_exactly_and_has_a_decimal_point() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -3.0,
            532.80992189,
            1e-5,
            -2.5e-12,
            1.0 / 3.0,
            6.02e23,
            1e15,
            0.0001,
        ] {
            let s = float_text(v);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
            assert!(s.contains('.'), "{s}");
            if let Some((_, e)) = s.split_once('e') {
                assert!(e.starts_with('-') || e.starts_with('+'), "{s}");
            }
        }
        assert_eq!(float_text(1e-5), "1.0e-05");
        assert_eq!(float_text(2.0), "2.0");
        assert_eq!(float_text(f64::NAN), ".nan");
    }
}
