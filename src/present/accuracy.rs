//! What the time-step pilot prints: the one line about the step `auto`
//! chose, and `grindmc check --accuracy`'s table of every statistic's
//! estimated discretisation error.

use crate::numbers::{count, seconds};
use crate::study::format_number;
use std::fmt::Write;

use crate::app::auto_step::{LevelErrors, PilotPlan, StepAccuracy};
use crate::output::path_segments::PathSegments;
use crate::stats::step_error::StatError;
use crate::study::{StepRule, Study};

/// One line about the choice, for the run's stderr: the step, the worst
/// estimated error, the pilot's size and cost.
pub fn choice_line(study: &Study) -> Option<String> {
    let StepRule::Auto {
        accuracy,
        chosen: Some(c),
    } = &study.solver.step_rule
    else {
        return None;
    };
    let dt = study.solver.time_step;
    let judged = c.levels.iter().find(|l| l.time_step == dt).or(c.levels.last());
    let worst = judged.map_or_else(String::new, |l| {
        format!(
            "worst estimated error {:.2} of the 95 % half-width at {} variants ({})",
            l.worst_ratio,
            count(c.run_variants),
            l.worst
        )
    });
    let run_steps = c.run_variants as f64 * study.steps_per_variant() as f64;
    let cost = format!(
        "pilot {} variants at {} step{}, {:.1} s, {:.0} % of the run's steps",
        count(c.pilot_variants),
        c.levels.len() + 1,
        if c.levels.is_empty() { "" } else { "s" },
        c.pilot_seconds,
        100.0 * c.pilot_variant_steps as f64 / run_steps.max(1.0)
    );
    Some(if c.reached {
        format!(
            "time step auto: {} (accuracy {}): {worst}; {cost}",
            seconds(dt),
            format_number(*accuracy)
        )
    } else {
        format!(
            "warning: time step auto: no step of the ladder met accuracy {} down to {}; using {}, the finest the pilot integrated ({worst}); {cost}",
            format_number(*accuracy),
            seconds(c.levels.last().map_or(dt, |l| l.time_step)),
            seconds(dt)
        )
    })
}

/// What `check --accuracy` prints: every statistic's estimated error at
/// the study's own step (a fixed one) and at the step `auto` chooses, and
/// the speed-up.
pub fn accuracy_text(study: &Study, measured: &StepAccuracy, plan: &PilotPlan) -> String {
    let path = PathSegments::of(study);
    let (accuracy, own, chosen) = (measured.accuracy, &measured.own, &measured.chosen);
    let at_chosen = measured.at_chosen();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\ndiscretisation error against the 95 % Monte Carlo half-width at {} variants (pilot: the first {} variants of seed {}, each step against its half; error = 2 x the difference):",
        count(plan.run_variants),
        count(plan.pilot_variants()),
        plan.seed
    );
    let own_label = own.as_ref().map(|o| format!("dt = {}", seconds(o.time_step)));
    let auto_label = format!("auto: dt = {}", seconds(chosen.solver.time_step));
    let _ = writeln!(
        out,
        "{:<16} {:<13} {:>26}  {:>26}",
        "segment",
        "statistic",
        own_label.as_deref().unwrap_or("(study step is auto)"),
        auto_label
    );
    let _ = writeln!(
        out,
        "{:<16} {:<13} {:>26}  {:>26}",
        "", "", "error (x half-width)", "error (x half-width)"
    );
    let cell =
        |e: Option<&StatError>| e.map_or_else(|| "-".to_string(), |e| format!("{:.3e} ({:.2})", e.error, e.ratio()));
    let reference = own.as_ref().or(at_chosen).map(|l| l.errors.clone()).unwrap_or_default();
    fn find<'a>(l: Option<&'a LevelErrors>, e: &StatError) -> Option<&'a StatError> {
        l.and_then(|l| {
            l.errors
                .iter()
                .find(|x| x.statistic == e.statistic && x.segment == e.segment)
        })
    }
    for e in &reference {
        let segment = e.segment.map_or("(part)", |j| path.names[j].as_str());
        let _ = writeln!(
            out,
            "{:<16} {:<13} {:>26}  {:>26}",
            segment,
            e.statistic,
            cell(find(own.as_ref(), e)),
            cell(find(at_chosen, e))
        );
    }
    if let Some(own) = &own {
        let worst = own.worst_ratio();
        let _ = writeln!(
            out,
            "study step {}: worst error {worst:.2} of the half-width ({})",
            seconds(own.time_step),
            if worst <= accuracy {
                "within the accuracy"
            } else {
                "above the accuracy"
            }
        );
    }
    if let Some(line) = choice_line(chosen) {
        let _ = writeln!(out, "{line}");
    }
    let _ = writeln!(
        out,
        "time_step = \"auto\" (accuracy {}) would take {}: {} than the study's {}",
        format_number(accuracy),
        seconds(chosen.solver.time_step),
        step_ratio_text(study.steps_per_variant(), chosen.steps_per_variant()),
        seconds(study.solver.time_step)
    );
    out
}

/// How the chosen step's count compares with the study's own, as a factor
/// of at least 1: "2.50 x fewer steps", "51.20 x more steps".
fn step_ratio_text(own_steps: u64, chosen_steps: u64) -> String {
    let ratio = own_steps as f64 / chosen_steps.max(1) as f64;
    if own_steps == chosen_steps {
        "as many steps".to_string()
    } else if ratio > 1.0 {
        format!("{ratio:.2} x fewer steps")
    } else {
        format!("{:.2} x more steps", 1.0 / ratio)
    }
}

#[cfg(test)]
mod tests {
    use super::step_ratio_text;

    #[test]
    fn the_step_ratio_is_a_factor_of_at_least_one_either_way() {
        assert_eq!(step_ratio_text(1800, 720), "2.50 x fewer steps");
        // 1e-4 s against 1.953125e-6 s: 51.2 times the steps (it printed "0.02 x more").
        assert_eq!(step_ratio_text(1800, 92160), "51.20 x more steps");
        assert_eq!(step_ratio_text(1800, 1800), "as many steps");
    }
}
