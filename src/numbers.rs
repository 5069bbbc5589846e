//! How grindmc writes a number for people, one rule per kind, used by every
//! command's terminal text, its messages and the report: a count
//! ([`count`]: `174 000`), a share ([`share`], [`share_with_interval`]:
//! `11.94 %`, `612 ppm`, `12.3 ppm`, `3.10e-7`) and a small time
//! ([`seconds`]: `1.163e-3 s`). Identifiers a user types back (a variant's
//! index, a command line's `--variants 1000000`) are written as typed, not
//! through these.

/// A count in groups of three digits separated by a space (ISO 80000-1),
/// from 1 000 up: `999`, `1 000`, `174 000`, `11 136 000`.
pub fn count(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::with_capacity(digits.len() + digits.len() / 3);
    for (k, c) in digits.chars().enumerate() {
        if k > 0 && (digits.len() - k).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// The scale a share is written in: percent from 1 % up, parts per million
/// from 1 ppm up to 1 %, scientific notation below 1 ppm (where ppm would
/// read 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    Percent,
    Ppm,
    Scientific,
}

impl Scale {
    /// The scale of a share of size `p` (a probability, or the larger of two
    /// compared shares).
    pub fn of(p: f64) -> Scale {
        let p = p.abs();
        if p >= 0.01 {
            Scale::Percent
        } else if p >= 1e-6 {
            Scale::Ppm
        } else {
            Scale::Scientific
        }
    }

    fn unit(self) -> &'static str {
        match self {
            Scale::Percent => " %",
            Scale::Ppm => " ppm",
            Scale::Scientific => "",
        }
    }

    /// `p` (not zero) in this scale without its unit: two decimals of
    /// percent; ppm to three significant digits (no decimals from 100 ppm);
    /// three significant digits in scientific notation.
    fn digits(self, p: f64) -> String {
        match self {
            Scale::Percent => format!("{:.2}", 100.0 * p),
            Scale::Ppm => {
                let ppm = 1e6 * p;
                let decimals = match ppm.abs() {
                    a if a >= 99.95 => 0,
                    a if a >= 9.995 => 1,
                    _ => 2,
                };
                format!("{ppm:.decimals$}")
            }
            Scale::Scientific => format!("{p:.2e}"),
        }
    }

    /// `p` in this scale with its unit (`0` alone for a zero).
    pub fn write(self, p: f64) -> String {
        match p == 0.0 {
            true => "0".into(),
            false => format!("{}{}", self.digits(p), self.unit()),
        }
    }
}

/// A share in its own scale: `12.34 %`, `1234 ppm`, `12.3 ppm`, `1.23e-8`, `0`.
pub fn share(p: f64) -> String {
    Scale::of(p).write(p)
}

/// A share with its interval, all three in the share's scale (a zero share
/// in its upper end's) and each with its unit: `41.20 % [40.24 %, 42.17 %]`,
/// `12.3 ppm [9.80 ppm, 15.1 ppm]`, `0 [0, 370 ppm]`.
pub fn share_with_interval(p: f64, lo: f64, hi: f64) -> String {
    format!("{} {}", interval_scale(p, hi).write(p), interval(p, lo, hi))
}

/// A share's interval alone, in the share's scale: `[40.24 %, 42.17 %]`
/// (a table's column beside the share's).
pub fn interval(p: f64, lo: f64, hi: f64) -> String {
    let scale = interval_scale(p, hi);
    format!("[{}, {}]", scale.write(lo), scale.write(hi))
}

/// The scale of a share's interval: the share's, or its upper end's where
/// the share is zero.
fn interval_scale(p: f64, hi: f64) -> Scale {
    Scale::of(if p == 0.0 { hi } else { p })
}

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
    fn a_count_has_groups_of_three_digits_from_a_thousand() {
        assert_eq!(count(0), "0");
        assert_eq!(count(999), "999");
        assert_eq!(count(1000), "1 000");
        assert_eq!(count(24_576), "24 576");
        assert_eq!(count(174_000), "174 000");
        assert_eq!(count(11_136_000), "11 136 000");
        assert_eq!(count(u64::MAX), "18 446 744 073 709 551 615");
    }

    #[test]
    fn a_share_is_in_percent_from_one_percent_ppm_from_one_ppm_and_scientific_below() {
        assert_eq!(share(1.0), "100.00 %");
        assert_eq!(share(0.1234), "12.34 %");
        assert_eq!(share(0.01), "1.00 %");
        assert_eq!(share(0.00999), "9990 ppm");
        assert_eq!(share(1.234e-3), "1234 ppm");
        assert_eq!(share(1.234e-4), "123 ppm");
        assert_eq!(share(9.996e-5), "100 ppm");
        assert_eq!(share(1.234e-5), "12.3 ppm");
        assert_eq!(share(1.234e-6), "1.23 ppm");
        assert_eq!(share(1e-6), "1.00 ppm");
        assert_eq!(share(9.9e-7), "9.90e-7");
        assert_eq!(share(1.234e-8), "1.23e-8");
        assert_eq!(share(0.0), "0");
    }

    #[test]
    fn an_interval_is_written_in_the_shares_scale() {
        assert_eq!(share_with_interval(0.412, 0.4024, 0.4217), "41.20 % [40.24 %, 42.17 %]");
        // The lower end below 1 % stays in percent, the share's scale.
        assert_eq!(share_with_interval(0.012, 0.009, 0.015), "1.20 % [0.90 %, 1.50 %]");
        assert_eq!(
            share_with_interval(1.01e-6, 8.9e-7, 1.12e-6),
            "1.01 ppm [0.89 ppm, 1.12 ppm]"
        );
        assert_eq!(share_with_interval(0.0, 0.0, 3.7e-4), "0 [0, 370 ppm]");
        assert_eq!(
            share_with_interval(2.2e-8, 1.0e-8, 4.9e-8),
            "2.20e-8 [1.00e-8, 4.90e-8]"
        );
    }

    #[test]
    fn a_compared_difference_is_written_in_the_scale_of_the_larger_share() {
        let scale = Scale::of(0.02);
        assert_eq!(scale.write(-0.001), "-0.10 %");
        assert_eq!(Scale::of(-5e-4).write(-5e-4), "-500 ppm");
    }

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
