//! What a study's names may hold: the study's name (it names the default
//! output folder) and the segments' names (table cells, Parquet values,
//! terminal lines), and how a refused name is shown in the message.

/// The longest segment and study name, bytes: names are table cells, folder
/// names and Parquet values.
const MAX_NAME_BYTES: usize = 64;

/// True for a character a name may not hold: a control character (ESC,
/// CR, LF, … would act on the terminal that prints the name, or forge a
/// line of grindmc's output) or a bidirectional formatting character
/// (U+202A–U+202E, U+2066–U+2069, the marks U+200E, U+200F, U+061C: they
/// reorder the text shown around them).
fn is_unprintable(c: char) -> bool {
    c.is_control()
        || matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200E}' | '\u{200F}' | '\u{061C}')
}

/// True when `name` holds a character no study may give a name (see
/// [`is_unprintable`]): a results file with such a name was not written by
/// grindmc, and printing it would act on the terminal.
pub fn holds_unprintable(name: &str) -> bool {
    name.chars().any(is_unprintable)
}

/// What a study name must be, when `name` (trimmed) is not one.
pub(super) fn study_name_problem(name: &str) -> Option<String> {
    let fine = !name.is_empty()
        && name.len() <= MAX_NAME_BYTES
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        && !name.starts_with('.');
    (!fine).then(|| {
        format!("must be a non-empty name of at most {MAX_NAME_BYTES} letters, digits, '-', '_' or '.' (it names the default output folder)")
    })
}

/// What a segment name must be, when `name` is not one.
pub(super) fn segment_name_problem(name: &str) -> Option<String> {
    if name.trim().is_empty() || name.len() > MAX_NAME_BYTES {
        return Some(format!("must be a non-empty name of at most {MAX_NAME_BYTES} bytes"));
    }
    holds_unprintable(name).then(|| {
        "must not hold control characters (escape, carriage return, line feed, tab, …) or bidirectional formatting characters (U+202A–U+202E, U+2066–U+2069, U+200E, U+200F, U+061C): names are printed on terminals and in reports".into()
    })
}

/// A name as the error message shows it: quoted, cut after 40 characters,
/// and each unprintable character written as its escape (`\u{1b}`).
pub(super) fn quoted_name(name: &str) -> String {
    const SHOWN: usize = 40;
    let shown = |c: char| {
        if is_unprintable(c) {
            c.escape_unicode().to_string()
        } else {
            c.to_string()
        }
    };
    let count = name.chars().count();
    let head: String = name.chars().take(SHOWN).map(shown).collect();
    if count <= SHOWN {
        format!("\"{head}\"")
    } else {
        format!("\"{head}…\" ({} bytes)", name.len())
    }
}
