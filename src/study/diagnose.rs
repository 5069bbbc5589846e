//! Study files that do not parse: a serde error turned into one that names
//! the file, line and column and says what to write instead ("did you
//! mean", a value written with its unit), and numbers shown as the file
//! could have written them.

use std::path::Path;

use super::StudyError;

/// A value as the study file could have written it: plain, or in
/// scientific notation where plain would be long (1e308, 5e-324).
pub(crate) fn format_number(x: f64) -> String {
    let plain = format!("{x}");
    if plain.len() <= 12 {
        plain
    } else {
        format!("{x:e}")
    }
}

/// Nearest valid name by edit distance, for "did you mean" hints.
pub(super) fn nearest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .into_iter()
        .map(|c| (strsim::damerau_levenshtein(word, c), c))
        .filter(|(d, c)| *d <= 3.max(c.len() / 2))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// The hint for a value written with its unit (`0.2rad`, `15deg`, `0.4mm`,
/// `120N`): the value at or just before `offset` is a number followed by
/// letters. Values are plain numbers in the units of docs/study-file.md.
pub(super) fn unit_suffix_hint(text: &str, offset: usize) -> Option<String> {
    let line_start = text[..offset.min(text.len())].rfind('\n').map_or(0, |k| k + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    let value = line.split_once('=')?.1.split('#').next()?.trim();
    let split = value.find(|c: char| !(c.is_ascii_digit() || "+-.eE_".contains(c)))?;
    let (number, unit) = value.split_at(split);
    let number: f64 = number.replace('_', "").parse().ok()?;
    let unit = unit.trim();
    if unit.is_empty() || !unit.chars().all(|c| c.is_alphabetic() || "°/%^*".contains(c)) {
        return None;
    }
    let plain = match unit {
        "rad" => format!("{:.4}", number.to_degrees()),
        "deg" | "°" => format_number(number),
        "mm" => format!("{}", number * 1e-3),
        "um" | "µm" => format!("{}", number * 1e-6),
        _ => format_number(number),
    };
    Some(format!(
        "`{value}` is not a number: values are plain numbers without units, angles in degrees, lengths in metres, forces in N, times in s (docs/study-file.md gives each key's unit); write `{plain}`"
    ))
}

pub(super) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Turns a serde error into a located, actionable study error.
pub(super) fn deserialize_error(
    file: &Path,
    text: &str,
    err: serde_path_to_error::Error<toml::de::Error>,
) -> StudyError {
    let path = err.path().to_string();
    let inner = err.into_inner();
    let message = inner.message().trim().to_string();
    let (line, column) = inner.span().map_or((1, 1), |s| line_column(text, s.start));
    // The path may or may not end in the offending key itself.
    let table_of = |path: &str, key: &str| -> String {
        let table = match path.rsplit_once('.') {
            Some((head, last)) if last == key => head.to_string(),
            None if path == key => String::new(),
            _ => path.to_string(),
        };
        if table.is_empty() || table == "." {
            "(top level)".to_string()
        } else {
            table
        }
    };
    if let Some(rest) = message.strip_prefix("unknown field `") {
        let unknown = rest.split('`').next().unwrap_or_default().to_string();
        let expected: Vec<&str> = rest.split('`').skip(2).step_by(2).collect();
        let hint = match nearest(&unknown, expected.iter().copied()) {
            Some(best) => format!(" (did you mean `{best}`? valid keys here: {})", expected.join(", ")),
            None if expected.is_empty() => " (this table takes no keys)".to_string(),
            None => format!(" (valid keys here: {})", expected.join(", ")),
        };
        return StudyError::UnknownKey {
            file: file.to_path_buf(),
            line,
            column,
            table: table_of(&path, &unknown),
            unknown,
            hint,
        };
    }
    if let Some(rest) = message.strip_prefix("missing field `") {
        let field = rest.split('`').next().unwrap_or_default();
        let key = if path == "." {
            field.to_string()
        } else {
            format!("{path}.{field}")
        };
        return StudyError::Missing {
            file: file.to_path_buf(),
            key,
            allowed: "this key is required (see the study-file reference, docs/study-file.md)".to_string(),
        };
    }
    StudyError::Syntax {
        file: file.to_path_buf(),
        line,
        column,
        message: if path == "." {
            message
        } else {
            format!("{path}: {message}")
        },
    }
}

/// A range bound as people write it: 0.05, 360, 1e-3, 1e10.
pub(super) fn format_bound(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-2..=1e4).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}
