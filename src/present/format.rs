//! Numbers in terminal text that are neither shares nor forces: a time in
//! seconds to four significant digits ("5.814e-4 s", not the seventeen of
//! the f64's shortest round trip), in one place.

/// A time step or another small time, in scientific notation to four
/// significant digits with trailing zeros dropped, and its unit:
/// `1.1627906976744186e-3` → "1.163e-3 s", `1e-4` → "1e-4 s".
pub fn seconds(x: f64) -> String {
    let text = format!("{x:.3e}");
    let (mantissa, exponent) = text.split_once('e').unwrap_or((&text, "0"));
    let mantissa = match mantissa.contains('.') {
        true => mantissa.trim_end_matches('0').trim_end_matches('.'),
        false => mantissa,
    };
    format!("{mantissa}e{exponent} s")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_time_step_has_four_significant_digits_and_no_trailing_zeros() {
        assert_eq!(seconds(1.1627906976744186e-3), "1.163e-3 s");
        assert_eq!(seconds(5.813953488372093e-4), "5.814e-4 s");
        assert_eq!(seconds(1e-4), "1e-4 s");
        assert_eq!(seconds(2.5e-5), "2.5e-5 s");
        assert_eq!(seconds(2.0e-4), "2e-4 s");
        assert_eq!(seconds(0.1), "1e-1 s");
        assert_eq!(seconds(9.99999e-4), "1e-3 s");
    }
}
