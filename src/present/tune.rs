//! What `grindmc tune` prints: per segment the infeed before and after,
//! the window, the risks and the verification verdict; the tolerances an
//! infeasible segment needs; the headline.

use crate::app::tune::tolerance::describe_needed;
use crate::app::tune::TuneOutcome;
use crate::numbers::count;
use crate::present::summary::share_cell;
use crate::stats::verdict::Verdict;
use crate::study::Study;

/// Shift in µm with sign.
fn um(m: f64) -> String {
    format!("{:+.1} µm", m * 1e6)
}

/// The summary `tune` prints: per segment the infeed before and after, the
/// window, the risks on the search's variants and the verification verdict;
/// the tolerances infeasible segments need; the headline.
pub fn tune_summary(study: &Study, outcome: &TuneOutcome) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let o = &outcome.options;
    let _ = writeln!(
        out,
        "tune: {} variants per candidate (seed {}), {} engine evaluations in {} round{}{}, {:.1} s",
        count(o.variants),
        o.seed,
        count(outcome.evaluations),
        outcome.rounds,
        if outcome.rounds == 1 { "" } else { "s" },
        if outcome.converged {
            ", converged".to_string()
        } else {
            format!(
                ", NOT converged: the chosen shifts still changed in round {}",
                outcome.rounds
            )
        },
        outcome.seconds
    );
    let _ = writeln!(
        out,
        "{:>3}  {:<16} {:>10} {:>13}  {:<31} {:>9} {:>9} {:>9}  {:<9}",
        "#", "segment", "shift", "infeed mm", "feasible window", "p_loss", "p_over", "p_under", "verified"
    );
    for s in &outcome.segments {
        let j = s.segment;
        let name = &study.segments[j].name;
        let window = match (s.skipped.as_deref(), s.feasible, s.window) {
            (Some(why), _, _) => format!("not tuned: {why}"),
            (None, _, Some((lo, hi))) => format!(
                "{}{} … {}{}",
                if s.lo_open { "≤" } else { "" },
                um(lo),
                if s.hi_open { "≥" } else { "" },
                um(hi)
            ),
            (None, _, None) => "none: infeasible".to_string(),
        };
        let infeed = outcome.tuned_infeed[j];
        let _ = writeln!(
            out,
            "{j:>3}  {name:<16} {:>10} {:>13}  {:<31} {:>9} {:>9} {:>9}  {:<9}",
            if s.skipped.is_some() {
                "-".to_string()
            } else {
                um(s.shift)
            },
            if infeed.0 == infeed.1 {
                format!("{:.4}", infeed.0 * 1e3)
            } else {
                format!("{:.3}→{:.3}", infeed.0 * 1e3, infeed.1 * 1e3)
            },
            window,
            share_cell(s.search.p_loss, "-"),
            share_cell(s.search.p_over, "-"),
            share_cell(s.search.p_under, "-"),
            s.verify_verdict.map_or("-", Verdict::name)
        );
    }
    out.push_str(&window_notes(study, outcome));
    for s in outcome.segments.iter().filter(|s| s.feasible == Some(false)) {
        let name = &study.segments[s.segment].name;
        let _ = writeln!(out, "segment '{name}': no infeed meets its targets;");
        if o.spreads.is_empty() {
            let _ = writeln!(out, "  (tolerance search skipped: --no-tolerances)");
            continue;
        }
        for &spread in &o.spreads {
            if spread.inputs(study).is_empty() {
                continue;
            }
            let _ = match s.needed.get(spread) {
                Some(f) => writeln!(out, "  feasible with {}", describe_needed(study, spread, f)),
                None => writeln!(out, "  no {} spread alone makes it feasible", spread.name()),
            };
        }
    }
    out.push_str(&part_pass_note(study, outcome));
    out.push_str(&lost_targets(study, outcome));
    out.push_str(&verification_summary(study, outcome));
    out
}

/// What the table's window column cannot say: an edge at the end of
/// `--max-shift` (marked ≤ or ≥), and other segments' targets a segment's
/// shift moves but cannot meet.
fn window_notes(study: &Study, outcome: &TuneOutcome) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let bound = um(outcome.options.max_shift);
    for s in &outcome.segments {
        let name = &study.segments[s.segment].name;
        if s.lo_open || s.hi_open {
            let _ = writeln!(
                out,
                "segment '{name}': the window reaches the end of --max-shift (±{}) on its {} side; the true edge lies beyond, the chosen shift does not depend on it",
                &bound[1..],
                match (s.lo_open, s.hi_open) {
                    (true, true) => "both",
                    (true, false) => "low",
                    _ => "high",
                }
            );
        }
        if !s.unreachable.is_empty() {
            let names: Vec<String> = s
                .unreachable
                .iter()
                .map(|c| crate::app::tune::describe_constraint(study, c))
                .collect();
            let _ = writeln!(
                out,
                "segment '{name}': {} not demonstrated under target at any shift of '{name}' (left out of its search: no shift of it can meet {})",
                names.join(", "),
                if names.len() == 1 { "it" } else { "them" }
            );
        }
    }
    out
}

/// Targets the study's own program passed on the verification's variants
/// and the tuned program does not.
fn lost_targets(study: &Study, outcome: &TuneOutcome) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    for s in outcome.segments.iter().filter(|s| s.regressed()) {
        let _ = writeln!(
            out,
            "target lost by tuning: segment '{}' passed before tuning and is {} after, on the verification's variants",
            study.segments[s.segment].name,
            s.verify_verdict.map_or("-", Verdict::name)
        );
    }
    if outcome.verify_part_verdict_before == Some(Verdict::Pass)
        && outcome.verify_part_verdict.is_some_and(|v| v != Verdict::Pass)
    {
        let _ = writeln!(
            out,
            "target lost by tuning: the part's scrap share passed before tuning and is {} after",
            outcome.verify_part_verdict.map_or("-", Verdict::name)
        );
    }
    out
}

/// What the part's pass did, when the segments' choices left the part's
/// scrap target undemonstrated on the search's variants.
fn part_pass_note(study: &Study, outcome: &TuneOutcome) -> String {
    let Some(p) = &outcome.part_pass else {
        return String::new();
    };
    let moved: Vec<String> = p
        .moved
        .iter()
        .map(|&(j, from, to)| format!("'{}' {} → {}", study.segments[j].name, um(from), um(to)))
        .collect();
    format!(
        "part: scrap {} on the search's variants, not demonstrated under its target {} after the segments' search; {}: scrap {}{}\n",
        share_cell(Some(p.before), "-"),
        share_cell(study.part_scrap_target, "-"),
        if moved.is_empty() {
            "no shift inside the windows scraps fewer parts".to_string()
        } else {
            format!("moved inside their windows to the part's least scrap {}", moved.join(", "))
        },
        share_cell(Some(p.after), "-"),
        match (p.met, p.resolvable) {
            (true, _) => "".to_string(),
            (false, false) => format!(
                " (not demonstrable with {} variants at the search's z = {:.2} even with no part scrapped: more --variants would)",
                count(outcome.options.variants),
                outcome.search_z
            ),
            (false, true) => {
                " (still not demonstrated: the windows allow no less; tighter segment targets or tolerances would)".to_string()
            }
        }
    )
}

/// The verification by a rare-event estimator (`--verify-estimator`): each
/// targeted share's estimate and interval for the tuned program and the
/// study's own, and its verdict, which is the verification's.
fn rare_verification(study: &Study, outcome: &TuneOutcome) -> String {
    use crate::app::rare::{target_of, verdict};
    use crate::numbers::share_with_interval;
    use std::fmt::Write;
    let Some(rare) = &outcome.rare else {
        return String::new();
    };
    let (tuned, before) = (&rare.tuned, &rare.before);
    let mut out = format!(
        "verification's verdicts by {} (seed {}, {} of {} variants integrated for the tuned program, {} for the study's own):\n",
        tuned.method,
        outcome.options.verify_seed,
        count(tuned.evaluations),
        count(outcome.options.verify_variants),
        count(before.evaluations)
    );
    for (i, &label) in tuned.events.labels.iter().enumerate() {
        let Some(target) = target_of(study, label) else {
            continue;
        };
        let place = match label.0 {
            Some(j) => format!("'{}'", study.segments[j].name),
            None => "part".to_string(),
        };
        let of = |r: &crate::app::rare::RareReport| {
            let e = &r.estimates[i];
            let v = verdict(e, Some(target)).map_or("-", Verdict::name);
            format!("{} {v}", share_with_interval(e.p, e.lo, e.hi))
        };
        let _ = writeln!(
            out,
            "  {place:<18} {:<8} target {:>9}: tuned {}; before tuning {}",
            label.1,
            crate::numbers::share(target),
            of(tuned),
            of(before)
        );
    }
    out
}

/// The verification's lines: its run (and the part's scrap share before
/// and after), the rare-event estimator's block, and the tuned program's
/// verdict.
fn verification_summary(study: &Study, outcome: &TuneOutcome) -> String {
    use std::fmt::Write;
    let o = &outcome.options;
    let mut out = String::new();
    let scrap_of = |p: Option<f64>, verdict: Option<Verdict>| match (p, verdict) {
        (Some(p), Some(v)) => format!("{} ({})", share_cell(Some(p), "-"), v.name()),
        (Some(p), None) => share_cell(Some(p), "-"),
        _ => String::new(),
    };
    // With a rare-event estimator its block below gives the verdicts.
    let plain = |v: Option<Verdict>| v.filter(|_| outcome.rare.is_none());
    let scrap = match outcome.verify_part.p_scrap {
        Some(_) => format!(
            "; part scrap {}, before tuning {}",
            scrap_of(outcome.verify_part.p_scrap, plain(outcome.verify_part_verdict)),
            scrap_of(
                outcome.verify_part_before.p_scrap,
                plain(outcome.verify_part_verdict_before)
            )
        ),
        None => String::new(),
    };
    let _ = writeln!(
        out,
        "verification run: seed {}, {} variants{scrap}",
        o.verify_seed,
        count(o.verify_variants)
    );
    out.push_str(&rare_verification(study, outcome));
    let _ = writeln!(
        out,
        "{}",
        if outcome.meets_targets() {
            "TUNED PROGRAM MEETS TARGETS: every tuned segment feasible, every target passes in the verification run"
                .to_string()
        } else {
            format!(
                "TUNED PROGRAM DOES NOT MEET TARGETS: {}",
                match outcome.verdict() {
                    Verdict::Fail => "a segment is infeasible or a target fails in the verification run",
                    _ => "some target is undecided in the verification run (more --verify-variants would decide it)",
                }
            )
        }
    );
    out
}
