//! What `grindmc run` prints besides the tables: the line it starts with,
//! what it says over finished results of the same run, and the failures,
//! resumed batches, stop reason and throughput after the tables.

use std::fmt::Write;
use std::path::Path;

use crate::app::durable::shard_range;
use crate::app::{RunOptions, RunReport, StopReason};
use crate::numbers::count;
use crate::output::description::RunDescription;
use crate::study::Study;

/// The line `run` starts with on stderr: what is about to run, where.
pub fn start_line(study: &Study, opts: &RunOptions, device: &str) -> String {
    let range = shard_range(opts.variants, opts.shard);
    let shard = opts.shard;
    format!(
        "{}: variants {}..{} of {}{}, seed {}, {} sampling, {} steps each, batches of {}, on {device}",
        study.name,
        count(range.start),
        count(range.end),
        count(opts.variants),
        if shard.count > 1 {
            format!(" (shard {shard})")
        } else {
            String::new()
        },
        opts.seed,
        opts.design.name(),
        count(study.steps_per_variant()),
        count(opts.batch_size),
    )
}

/// What `run` says over the finished results of the same run.
pub fn already_complete(out: &Path, d: &RunDescription) -> String {
    let range = d
        .variant_range
        .map(|(a, b)| format!("variants {}..{}", count(a), count(b)))
        .unwrap_or_else(|| format!("{} variants", count(d.variants)));
    format!(
        "already complete: {} holds the finished results of this run ({range} of {}, seed {}, written {} on {}); nothing recomputed. `grindmc report {}` shows them; --force recomputes",
        out.display(),
        count(d.study_variants.unwrap_or(d.variants)),
        d.seed,
        d.date,
        d.device,
        out.display()
    )
}

/// Failures, resumed batches, the stop reason and the throughput, after the tables.
pub fn outcome_text(study: &Study, report: &RunReport, target_ci: Option<f64>, stop_rule: bool, out: &Path) -> String {
    let mut text = String::new();
    let failed: u64 = report.failures.values().sum();
    if failed > 0 {
        let list: Vec<String> = report
            .failures
            .iter()
            .map(|((place, why), c)| format!("{} in {place} ({why})", count(*c)))
            .collect();
        let _ = writeln!(
            text,
            "failed variants (excluded from the statistics): {}: {}",
            count(failed),
            list.join(", ")
        );
    }
    if report.batches_resumed > 0 {
        let _ = writeln!(
            text,
            "resumed: {} completed batches were found on disk and reused",
            report.batches_resumed
        );
    }
    let ended = match (report.stop, target_ci) {
        (StopReason::TargetReached, Some(w)) => Some(format!(
            "--target-ci {w} reached: every expect_contact segment's interval is at most that wide"
        )),
        (StopReason::Decided, _) => Some(
            "--until-decided: every target is decided (each look on an interval widened for the number of looks)"
                .to_string(),
        ),
        _ if stop_rule => Some("every requested variant was integrated".to_string()),
        _ => None,
    };
    if let Some(ended) = ended {
        let _ = writeln!(text, "stopped because {ended}");
    }
    let _ = writeln!(
        text,
        "{} variants, {:.2} s of integration ({:.3e} variant-steps/s) on {}; results in {}",
        count(report.variants_done),
        report.seconds,
        report.variants_done as f64 * study.steps_per_variant() as f64 / report.seconds.max(1e-9),
        report.device,
        out.display()
    );
    text
}
