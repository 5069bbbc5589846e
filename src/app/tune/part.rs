//! The part's scrap target in `grindmc tune`: a pass after the segments'
//! searches that moves shifts inside their windows to the part's least
//! scrap when the target is not demonstrated (docs/model.md §14).

use std::collections::HashMap;

use super::{search, Evaluator, Found};
use crate::app::RunError;

/// What the part's pass did: the part's scrap share on the search's
/// variants before and after it, and the shifts it moved (segment, from,
/// to, m).
#[derive(Clone, Debug, PartialEq)]
pub struct PartPass {
    pub before: f64,
    pub after: f64,
    pub moved: Vec<(usize, f64, f64)>,
    /// The part's target is demonstrated on the search's variants after it.
    pub met: bool,
    /// The search's variants could demonstrate it at all (with no part
    /// scrapped): `false` means more `--variants`, not another program.
    pub resolvable: bool,
}

/// The part's scrap target as a constraint of the search. The segments'
/// searches each keep their own targets, which together may still scrap
/// more parts than the part's target allows (a part is scrap when any
/// segment fails). When the target is not demonstrated on the search's
/// variants (at the search's z), each tuned segment in path order moves
/// its shift inside its feasible window to the part's least scrap there,
/// the others as they are; ties keep the shift it had. `None` when the
/// target already holds.
pub(super) fn part_pass(
    ev: &mut Evaluator<'_>,
    steps: &mut [i64],
    searched: &[usize],
    found: &HashMap<usize, Found>,
    target: f64,
    z: f64,
) -> Result<Option<PartPass>, RunError> {
    let share = |(k, n): (u64, u64)| if n == 0 { 1.0 } else { k as f64 / n as f64 };
    let start = ev.part_scrap(steps)?;
    if search::score_margin(start.0, start.1, target) >= z {
        return Ok(None);
    }
    let mut moved = Vec::new();
    for &j in searched {
        let w = found[&j].window;
        let (Some(lo), Some(hi)) = (w.lo, w.hi) else { continue };
        if lo > hi {
            continue;
        }
        let from = steps[j];
        let mut failure = None;
        let best = search::least_on_grid(
            &mut |k| {
                let mut candidate = steps.to_vec();
                candidate[j] = k;
                match ev.part_scrap(&candidate) {
                    Ok(c) => c.0,
                    Err(e) => {
                        failure.get_or_insert(e);
                        u64::MAX
                    }
                }
            },
            lo,
            hi,
            from,
        );
        if let Some(e) = failure {
            return Err(e);
        }
        if best != from {
            steps[j] = best;
            moved.push((j, from as f64 * ev.resolution, best as f64 * ev.resolution));
        }
    }
    let end = ev.part_scrap(steps)?;
    Ok(Some(PartPass {
        before: share(start),
        after: share(end),
        moved,
        met: search::score_margin(end.0, end.1, target) >= z,
        resolvable: search::score_margin(0, end.1, target) >= z,
    }))
}
