//! The search's first refusal: targets its variants per candidate cannot
//! demonstrate even where no variant fails (docs/model.md §14, "Margins").

use super::{constraint_label, constraints_of, neighbours, program, search, TuneError};
use crate::study::Study;

/// Refuses targets the search cannot demonstrate on its `variants` per
/// candidate even where no variant fails: the largest score margin `n`
/// variants can show for a target `t` is `√(n·t/(1 − t))` (§14), below
/// the search's z for `n < z²·(1 − t)/t` (5·10⁴ for 1e-4 on one segment).
/// Such a search could only call every segment infeasible; the message
/// says how many variants it needs.
pub(super) fn refuse_undemonstrable(
    study: &Study,
    program: &program::Program,
    searched: &[usize],
    variants: u64,
) -> Result<(), TuneError> {
    let z = search::search_z(2 * searched.len() as u64);
    let mut short: Vec<(String, f64)> = Vec::new();
    for &j in searched {
        for c in constraints_of(study, j, &neighbours(program, searched, j), z).list {
            let label = constraint_label(study, &c);
            if search::score_margin(0, variants, c.target) < z && !short.iter().any(|(l, _)| *l == label) {
                short.push((label, c.target));
            }
        }
    }
    let Some(smallest) = short.iter().map(|(_, t)| *t).reduce(f64::min) else {
        return Ok(());
    };
    let needed = (z * z * (1.0 - smallest) / smallest).ceil() as u64;
    let listed: Vec<String> = short.iter().map(|(l, t)| format!("{l} ≤ {t:e}")).collect();
    Err(TuneError::Study(format!(
        "{}: the search's {} variants per candidate (--variants) cannot demonstrate {} at z = {z:.2} even where no variant fails: a target t needs at least z²·(1 − t)/t variants, {} for {smallest:e}; give --variants {} or more (docs/commands.md, \"Plant-level targets\"), or targets of at least {:.2e}",
        study.file.display(),
        crate::numbers::count(variants),
        listed.join(", "),
        crate::numbers::count(needed),
        needed,
        z * z / (variants as f64 + z * z)
    )))
}
