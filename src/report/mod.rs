//! `grindmc report DIR`: one self-contained HTML file (inline SVG, inline
//! CSS, no script, no network) from a finished run's Parquet files, for the
//! process engineer who wants to see where the path is at risk and why.

pub(crate) mod compare;
pub mod plots;
mod rare;
mod tune;

use maud::{html, Markup, PreEscaped, DOCTYPE};

use std::path::{Path, PathBuf};

use crate::numbers::count;
use crate::output::checksums::{verify_results, VerifyError};
use crate::output::description::{RunDescription, VariantRows};
use crate::output::files::{
    DESIGN_POINTS_FILE, ESTIMATES_FILE, FORCE_TAILS_FILE, PART_FILE, REPORT_FILE, RESULT_FILES, SAMPLES_FILE,
    SEGMENTS_FILE, SENSITIVITY_FILE, SWEEP_FILE, TUNE_CURVES_FILE, TUNE_FILE, VARIANTS_FILE,
};
use crate::output::part::read_part;
use crate::output::path_segments::PathSegments;
use crate::output::samples::read_sample;
use crate::output::segments::{read_segments, SegmentsTable};
use crate::output::sensitivity::read_sensitivity;
use crate::output::sweep::{read_sweep, SweepTable};
use crate::output::variants::for_each_row;
use crate::output::OutputError;
use crate::present::summary::{
    judgements, overall, part_lines, share_cell, share_text, summary_rows, verdict_headline, verdict_lines,
};
use crate::present::sweep::{deciding_text, window_counts, window_word};
use crate::stats::sensitivity::{largest_contributions, strongest, Groups};
use crate::stats::verdict::Verdict;
use crate::stats::{PartStats, SegmentStats};
use crate::study::Study;

/// Building the report failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ReportError {
    #[error(
        "{dir}: no results to report: none of {SEGMENTS_FILE} (grindmc run), {ESTIMATES_FILE} (grindmc run --estimator), {SWEEP_FILE} (grindmc sweep) or {TUNE_FILE} (grindmc tune) is there"
    )]
    NoResults { dir: PathBuf },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: {message}")]
    Content { path: PathBuf, message: String },
    #[error(transparent)]
    Plot(#[from] plots::PlotError),
    #[error(transparent)]
    Verify(#[from] VerifyError),
    /// Ctrl-C or SIGTERM came before the page was written.
    #[error("interrupted: nothing written (report.html, where there was one, is unchanged)")]
    Interrupted,
}

/// A safe point of the report: after an interrupt it stops before the next
/// section, and writes nothing.
fn stop_if_interrupted() -> Result<(), ReportError> {
    crate::interrupt::stop_point(|| ReportError::Interrupted)
}

/// What `grindmc report` prints after writing the file.
pub(crate) struct Report {
    pub path: PathBuf,
    /// The run's path and statistics, when the folder holds a run.
    pub run: Option<(PathSegments, Vec<SegmentStats>)>,
    /// The part's statistics, when the folder holds a run.
    pub part: Option<PartStats>,
    /// Notes on what the report could not show, and why.
    pub notes: Vec<String>,
}

fn content(path: &Path) -> impl Fn(String) -> ReportError + '_ {
    move |message| ReportError::Content {
        path: path.to_path_buf(),
        message,
    }
}

/// One segment's fn_min and fn_max over the successful variants.
type SegmentForces = (Vec<f64>, Vec<f64>);

/// fn_min and fn_max of every successful variant, for the chosen segments.
fn read_forces(path: &Path, segments: &[usize]) -> Result<Vec<SegmentForces>, ReportError> {
    let mut out = vec![(Vec::new(), Vec::new()); segments.len()];
    for_each_row(path, |row| {
        if let (Some(k), Some(m)) = (segments.iter().position(|&j| j == row.segment as usize), row.metrics) {
            out[k].0.push(m.fn_min);
            out[k].1.push(m.fn_max);
        }
    })?;
    Ok(out)
}

/// Segments in order of risk: contact segments by p_loss, then by the low
/// tail of fn_min.
fn riskiest(path: &PathSegments, stats: &[SegmentStats], count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..stats.len()).filter(|&j| path.expect_contact[j]).collect();
    order.sort_by(|&a, &b| {
        let pa = stats[a].p_loss.unwrap_or(0.0);
        let pb = stats[b].p_loss.unwrap_or(0.0);
        pb.total_cmp(&pa).then(
            stats[a]
                .fn_min_p01
                .unwrap_or(f64::INFINITY)
                .total_cmp(&stats[b].fn_min_p01.unwrap_or(f64::INFINITY)),
        )
    });
    order.truncate(count);
    order
}

pub(crate) const STYLE: &str =
    "body{font-family:sans-serif;max-width:1060px;margin:24px auto;color:#222;line-height:1.4}\
h1{font-size:1.6em;margin-bottom:0}h2{margin-top:1.8em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;font-size:0.9em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}\
td.l,th.l{text-align:left}td:not(.l){white-space:nowrap}tr.risk td{background:#fde2df}td.fail{background:#fde2df}td.undecided{background:#fff3cd}tr.better td{background:#dff3e3}tr.air td{color:#888}\
figure{margin:12px 0 28px}figcaption{font-size:0.9em;color:#444}.note{color:#8a4b00}\
ul.legend{list-style:none;padding:0;display:flex;flex-wrap:wrap;gap:6px 18px;font-size:0.9em}\
span.swatch{display:inline-block;width:18px;height:10px;margin-right:6px;border:1px solid #999}\
p.verdict{font-size:1.25em;font-weight:bold;padding:8px 12px;border-left:6px solid #888}\
p.verdict.pass{border-color:#2a7d2a}p.verdict.fail{border-color:#c0392b}p.verdict.undecided{border-color:#d4a017}";

/// Writes `DIR/report.html` from the run (and sweep) results in `dir`.
/// `study` overrides the study file named in the metadata (for the nominal trace).
/// Unless `verify` is false, every file read must match the folder's
/// results manifest.
pub(crate) fn write_report(dir: &Path, study: Option<&Path>, verify: bool) -> Result<Report, ReportError> {
    let segments_path = dir.join(SEGMENTS_FILE);
    let sweep_path = dir.join(SWEEP_FILE);
    let tune_path = dir.join(TUNE_FILE);
    let rare_path = dir.join(ESTIMATES_FILE);
    if !segments_path.exists() && !sweep_path.exists() && !tune_path.exists() && !rare_path.exists() {
        return Err(ReportError::NoResults { dir: dir.to_path_buf() });
    }
    if verify {
        let mut required: Vec<&str> = Vec::new();
        if segments_path.exists() {
            required.extend(RESULT_FILES);
            // The finished surface is read only where the manifest vouches for it.
            let profile = crate::output::files::PROFILE_FILE;
            if dir.join(profile).exists() {
                required.push(profile);
            }
        }
        if sweep_path.exists() {
            required.push(SWEEP_FILE);
        }
        if tune_path.exists() {
            required.extend([TUNE_FILE, TUNE_CURVES_FILE]);
        }
        if rare_path.exists() {
            required.extend([ESTIMATES_FILE, DESIGN_POINTS_FILE]);
            if dir.join(FORCE_TAILS_FILE).exists() {
                required.push(FORCE_TAILS_FILE);
            }
        }
        verify_results(dir, &required)?;
    }
    stop_if_interrupted()?;
    let mut notes = Vec::new();
    let mut sections: Vec<Markup> = Vec::new();
    let mut description: Option<RunDescription> = None;
    let mut run = None;
    let mut part = None;
    let mut verdict = None;

    if segments_path.exists() {
        let SegmentsTable { metadata, path, stats } = read_segments(&segments_path)?;
        let run_description =
            RunDescription::from_metadata(&metadata).map_err(|e| content(&segments_path)(e.to_string()))?;
        let (part_stats, targets) = read_part(&dir.join(PART_FILE))?;
        let mut path = path;
        (path.part_scrap_target, path.part_band_target) = (targets.scrap, targets.band);
        verdict = Some(verdict_section(&path, &stats, &part_stats));
        sections.push(part_section(&part_stats));
        sections.extend(run_sections(dir, &path, &stats, &run_description, study, &mut notes)?);
        part = Some(part_stats);
        description = Some(run_description);
        run = Some((path, stats));
        stop_if_interrupted()?;
    }
    if rare_path.exists() {
        let rare = rare::rare_sections(dir)?;
        if verdict.is_none() {
            verdict = Some(rare.verdict);
        }
        if description.is_none() {
            description = Some(rare.description);
        }
        sections.extend(rare.sections);
        stop_if_interrupted()?;
    }
    if sweep_path.exists() {
        let sweep = read_sweep(&sweep_path)?;
        if description.is_none() {
            description = Some(sweep.description.clone());
        }
        let study = recorded_study(&sweep.description, study, &mut notes);
        sections.push(sweep_section(&sweep, study.as_ref())?);
        stop_if_interrupted()?;
    }
    if tune_path.exists() {
        let (section, tune_description) = tune::tune_section(dir, &tune_path)?;
        if description.is_none() {
            description = Some(tune_description);
        }
        sections.push(section);
    }
    let name = description.as_ref().map_or("unnamed study", |d| d.study_name.as_str());
    let page = html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                title { "grindmc report: " (name) }
                style { (PreEscaped(STYLE)) }
            }
            body {
                h1 { "grindmc report: " (name) }
                @if let Some(v) = &verdict { (v) }
                (metadata_section(description.as_ref()))
                @if !notes.is_empty() {
                    ul.note { @for n in &notes { li { (n) } } }
                }
                @for s in &sections { (s) }
            }
        }
    };
    stop_if_interrupted()?;
    let out = dir.join(REPORT_FILE);
    crate::output::atomic::write_text_atomic(&out, &page.into_string())?;
    Ok(Report {
        path: out,
        run,
        part,
        notes,
    })
}

/// A statistic for the page: en dash where it is null.
fn cell(x: Option<f64>, digits: usize) -> String {
    crate::present::summary::cell(x, digits, MISSING)
}

/// What the page shows for a null statistic.
const MISSING: &str = "–";

fn metadata_section(description: Option<&RunDescription>) -> Markup {
    html! {
        section #metadata {
            h2 { "Run" }
            table {
                @for (label, value) in description.map(RunDescription::display_rows).unwrap_or_default() {
                    tr { th.l { (label) } td.l { (value) } }
                }
                tr { th.l { "report written" } td.l { (crate::output::description::utc_now()) } }
            }
        }
    }
}

/// A figure: the SVG plotters drew (its text escaped by plotters) and a caption.
pub(crate) fn figure(id: &str, svg: &str, caption: &str) -> Markup {
    html! {
        figure id=(id) {
            (PreEscaped(svg))
            figcaption { (caption) }
        }
    }
}

fn run_sections(
    dir: &Path,
    path: &PathSegments,
    stats: &[SegmentStats],
    description: &RunDescription,
    study_override: Option<&Path>,
    notes: &mut Vec<String>,
) -> Result<Vec<Markup>, ReportError> {
    let risky = riskiest(path, stats, 3);
    let study = recorded_study(description, study_override, notes);
    let rows = description.variant_rows.unwrap_or_default();
    if rows != VariantRows::All {
        notes.push(format!(
            "variants.parquet holds {}: no histograms and no worst-variant trace, which need every variant; the statistics are over all variants",
            rows.held()
        ));
    }
    Ok(vec![
        summary_section(path, stats),
        html! {
            section #contact-loss {
                h2 { "Contact-loss probability along the path" }
                (figure(
                    "fig-p-loss",
                    &plots::p_loss(path, stats)?,
                    "Share of variants that lose contact at least once in each segment, with its Wilson 95 % interval, on a log axis from 1 ppm (a share of 0 sits on the axis, hollow). Filled blue: segments that should be in contact; hollow grey: air moves (contact not expected, p_loss near 1 is normal there); red dashes: the segment's p_loss target.",
                ))
            }
            section #force-envelope {
                h2 { "Force envelope" }
                (figure(
                    "fig-force-envelope",
                    &plots::force_envelope(path, stats)?,
                    "Per segment: the band from the 1 % quantile of fn_min to the 99 % quantile of fn_max over the variants, the medians of both as the inner band, the mean force (black line), the extremes over all variants (x), and the study's force window: fn_max_limit (red line) and fn_min_limit (orange line). Grey: air moves.",
                ))
                ul.legend {
                    @for (label, colour) in plots::envelope_legend() {
                        li { span.swatch style=(format!("background:{colour}")) {} (label) }
                    }
                }
            }
        },
        surface_section(dir, notes)?,
        histograms_section(dir, path, stats, &risky, rows, notes)?,
        drivers_section(dir, path, &risky, notes)?,
        varied_section(study.as_ref()),
        trace_section(dir, path, &risky, rows, study.as_ref())?,
    ])
}

/// The finished surface along the path, where the folder has `profile.parquet`.
fn surface_section(dir: &Path, notes: &mut Vec<String>) -> Result<Markup, ReportError> {
    let file = dir.join(crate::output::files::PROFILE_FILE);
    if !file.is_file() {
        return Ok(html! {});
    }
    let profile = crate::output::profile::read_profile(&file)?.profile;
    if profile.places.is_empty() {
        notes.push(format!("{} has no stations", file.display()));
        return Ok(html! {});
    }
    Ok(html! {
        section #finished-surface {
            h2 { "Finished surface along the path" }
            (figure(
                "fig-surface-band",
                &plots::surface_band(&profile)?,
                "The finished-surface error at every station (stock + casting offset − removal depth, mm; positive: material left above the finished dimension): the band from its 1 % to its 99 % quantile over the variants (blue), its median (blue line), and the tolerance band's sides on the judged stations: red above (too little removed: casting skin left, oversize), orange below (too much removed: undersize). Grey: air moves, not judged.",
            ))
            (figure(
                "fig-surface-shares",
                &plots::surface_shares(&profile)?,
                "Share of variants out of the band at every judged station, on a log axis from 1 ppm (a share of 0 sits on the axis): red above the band, orange below it. Each station's Wilson 95 % interval is in profile.parquet.",
            ))
        }
    })
}

/// The page's first line: the verdict on the study's targets, or without
/// targets the part's scrap share; then every target that did not pass.
fn verdict_section(path: &PathSegments, stats: &[SegmentStats], part: &PartStats) -> Markup {
    let judged = judgements(path, stats, part);
    let headline = verdict_headline(&judged).unwrap_or_else(|| {
        format!(
            "no targets in the study; scrap: {} of the parts",
            share_text(part.p_scrap, part.p_scrap_lo, part.p_scrap_hi, MISSING)
        )
    });
    let class = match overall(&judged) {
        Some(Verdict::Pass) => "pass",
        Some(Verdict::Fail) => "fail",
        _ => "undecided",
    };
    html! {
        section #verdict {
            p class=(format!("verdict {class}")) { (headline) }
            ul { @for line in verdict_lines(&judged) { li { (line) } } }
        }
    }
}

/// The part: a variant is one part; its shares with their intervals.
fn part_section(part: &PartStats) -> Markup {
    html! {
        section #part {
            h2 { "Part" }
            table {
                tr { th.l { "a part (variant) is" } th { "share, 95 % interval" } }
                @for (label, text) in part_lines(part) {
                    tr { td.l { (label) } td { (text) } }
                }
            }
            p { (count(part.n_variants - part.n_failed)) " of " (count(part.n_variants)) " variants; " (count(part.n_failed)) " failed numerically and are left out." }
        }
    }
}

fn summary_section(path: &PathSegments, stats: &[SegmentStats]) -> Markup {
    html! {
        section #summary {
            h2 { "Segments" }
            table {
                tr {
                    th { "#" } th.l { "segment" } th { "contact" } th { "p_loss" } th { "95 % interval" }
                    th { "fn_min p01 (N)" } th { "fn_max p99 (N)" } th { "fn_max_limit (N)" } th { "p_over" }
                    th { "fn_min_limit (N)" } th { "p_under" } th { "failed" }
                }
                @for r in summary_rows(path, stats, MISSING) {
                    tr class=[row_class(r.contact == "air", r.at_risk)] {
                        td { (r.index) } td.l { (r.name) } td { (r.contact) } td { (r.p_loss) } td { (r.interval) }
                        td { (r.fn_min_p01) } td { (r.fn_max_p99) } td { (r.limit) } td { (r.p_over) }
                        td { (r.min_limit) } td { (r.p_under) } td { (r.failed) }
                    }
                }
            }
            p { "Red rows: contact segments where some variant lost contact or left the force window (fn_min_limit < Fn ≤ fn_max_limit). Grey: air moves (contact not expected)." }
        }
    }
}

fn row_class(air: bool, at_risk: bool) -> Option<&'static str> {
    if air {
        Some("air")
    } else if at_risk {
        Some("risk")
    } else {
        None
    }
}

fn histograms_section(
    dir: &Path,
    path: &PathSegments,
    stats: &[SegmentStats],
    risky: &[usize],
    rows: VariantRows,
    notes: &mut Vec<String>,
) -> Result<Markup, ReportError> {
    let variants_path = dir.join(VARIANTS_FILE);
    let mut figures = Vec::new();
    if !risky.is_empty() && variants_path.exists() && rows == VariantRows::All {
        let values = read_forces(&variants_path, risky)?;
        for (k, &j) in risky.iter().enumerate() {
            let name = &path.names[j];
            let (fn_min, fn_max) = &values[k];
            let lower: Vec<(f64, bool)> = path.fn_min_limit[j].map(|l| (l, false)).into_iter().collect();
            let upper: Vec<(f64, bool)> = path.fn_max_limit[j].map(|l| (l, true)).into_iter().collect();
            figures.push(figure(
                &format!("fig-fn-min-{j}"),
                &plots::histogram(
                    &format!("{name}: fn_min over {} variants", count(fn_min.len() as u64)),
                    "fn_min of the segment  [N]  (0 = contact lost; orange: fn_min_limit)",
                    fn_min,
                    &lower,
                )?,
                &format!(
                    "Smallest normal force in segment {j} ({name}); p_loss {}, p_under {}.",
                    share_cell(stats[j].p_loss, MISSING),
                    share_cell(stats[j].p_under, MISSING)
                ),
            ));
            figures.push(figure(
                &format!("fig-fn-max-{j}"),
                &plots::histogram(
                    &format!("{name}: fn_max over {} variants", count(fn_max.len() as u64)),
                    "fn_max of the segment  [N]  (red: fn_max_limit)",
                    fn_max,
                    &upper,
                )?,
                &format!(
                    "Largest normal force in segment {j} ({name}); p_over {}.",
                    share_cell(stats[j].p_over, MISSING)
                ),
            ));
        }
    } else if !risky.is_empty() {
        notes.push(format!("{} is missing: no force histograms", variants_path.display()));
    }
    Ok(html! {
        section #fn-min-histograms {
            h2 { "Smallest and largest force in the riskiest segments" }
            @if risky.is_empty() { p { "No contact segments." } }
            @for f in &figures { (f) }
        }
    })
}

fn drivers_section(
    dir: &Path,
    path: &PathSegments,
    risky: &[usize],
    notes: &mut Vec<String>,
) -> Result<Markup, ReportError> {
    let sens_path = dir.join(SENSITIVITY_FILE);
    if !sens_path.exists() {
        notes.push(format!("{} is missing: no input drivers", sens_path.display()));
        return Ok(html! { section #drivers { h2 { "Input drivers" } p { "No sensitivity results." } } });
    }
    let all = read_sensitivity(&sens_path)?;
    let drivers = Groups::of(&all);
    let top = |j: usize, outcome: &str, count: usize| {
        let mut rows = strongest(&drivers, Some(j), outcome, false);
        rows.truncate(count);
        rows
    };
    let list = |j: usize, outcome: &str| {
        let rows = top(j, outcome, 3);
        html! {
            @if rows.is_empty() { (MISSING) }
            @for (k, d) in rows.iter().enumerate() {
                @if k > 0 { ", " }
                @let text = format!("{} ({:+.2})", d.input, d.rho.unwrap_or(0.0));
                @if d.significant { b { (text) } } @else { (text) }
            }
        }
    };
    // Every casting node among the inputs, with its place on the path.
    let locations = path.node_locations();
    let mut seen = std::collections::HashSet::new();
    let nodes: Vec<(String, String)> = all
        .iter()
        .filter(|r| seen.insert(r.input.as_str()))
        .filter_map(|r| Some((r.input.clone(), locations.of(&r.input)?.to_string())))
        .collect();
    let mut chart = None;
    if let Some(&j) = risky.first() {
        let rows: Vec<(String, f64, bool)> = top(j, "fn_min", 8)
            .iter()
            .map(|d| (path.input_label(&d.input), d.rho.unwrap_or(0.0), d.significant))
            .collect();
        if !rows.is_empty() {
            let title = format!("segment {j} {}: what drives fn_min", path.names[j]);
            chart = Some(figure(
                "fig-drivers",
                &plots::drivers(&title, &rows)?,
                "Rank correlation of the inputs with fn_min in the riskiest segment: negative bars lower the minimum force (towards contact loss).",
            ));
        }
    }
    let mut paretos = Vec::new();
    let pareto_rows = |segment: Option<usize>, outcome: &str| -> Vec<(String, f64, f64, f64)> {
        largest_contributions(&drivers, segment, outcome)
            .iter()
            .take(10)
            .filter_map(|r| r.first_order.map(|f| (path.input_label(&r.input), f.index, f.lo, f.hi)))
            .collect()
    };
    let subjects = risky
        .iter()
        .map(|&j| {
            (
                Some(j),
                "fn_min",
                format!("{}: what makes fn_min vary", path.names[j]),
                format!("fig-pareto-{j}"),
            )
        })
        .chain(std::iter::once((
            None,
            "scrap",
            "the part: what makes it scrap".to_string(),
            "fig-pareto-part".to_string(),
        )));
    for (segment, outcome, title, id) in subjects {
        let rows = pareto_rows(segment, outcome);
        if !rows.is_empty() {
            paretos.push(figure(
                &id,
                &plots::contributions(&title, &rows)?,
                "First-order (Sobol') index of each input, largest first, with its 95 % interval: the share of the outcome's variance the input explains alone — what to tighten first. Correlated inputs (neighbouring casting nodes) share variance, so their indices overlap and can sum above 100 %.",
            ));
        }
    }
    Ok(html! {
        section #drivers {
            h2 { "Input drivers" }
            p { "Spearman rank correlation of each sampled input with the segment's outcome; the three strongest per segment (significant at 5 % in bold). All of them are in sensitivity.parquet." }
            table {
                tr { th { "#" } th.l { "segment" } th.l { "drivers of contact loss (lost)" } th.l { "drivers of fn_min" } }
                @for j in (0..path.names.len()).filter(|&j| path.expect_contact[j]) {
                    tr { td { (j) } td.l { (path.names[j]) } td.l { (list(j, "lost")) } td.l { (list(j, "fn_min")) } }
                }
            }
            @if let Some(c) = &chart { (c) }
            h2 { "Contributions" }
            @for p in &paretos { (p) }
            @if !nodes.is_empty() {
                h2 { "Where the casting nodes sit" }
                p { "Each casting node is the casting's offset at a segment boundary (linear between nodes along the path); the charts label it by the segments it bounds." }
                table {
                    tr { th.l { "input" } th.l { "on the path" } }
                    @for (input, place) in &nodes { tr { td.l { (input) } td.l { (place) } } }
                }
            }
        }
    })
}

/// The study the run recorded, read only if its file is unchanged (or
/// `--study`); a note says why not otherwise.
fn recorded_study(
    description: &RunDescription,
    study_override: Option<&Path>,
    notes: &mut Vec<String>,
) -> Option<Study> {
    let file = study_override
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(&description.study_file));
    // The traces at the step the run integrated with (a `--time-step` or
    // the step `time_step = "auto"` chose), not the file's.
    // The text the results embed is the study exactly as it ran: no file
    // needs to be there or unchanged (older results name only the file).
    let recorded = match (&description.study_toml, study_override) {
        (Some(text), None) => Study::from_recorded_text(&file, text, &description.study_sha256),
        _ => Study::load_recorded(&file, &description.study_sha256),
    };
    match recorded.and_then(|s| s.at_time_step(description.time_step_s)) {
        Ok(study) => Some(study),
        Err(e) => {
            notes.push(format!(
                "the study file is not read (no traces, inputs table or axis units): {e}"
            ));
            None
        }
    }
}

/// What was varied: every sampled input with its law as the study states it.
fn varied_section(study: Option<&Study>) -> Markup {
    html! {
        section #varied {
            h2 { "What was varied" }
            @match study {
                None => p { "The study file could not be read (see the notes above)." },
                Some(study) => {
                    p { "Every sampled input, with its distribution as the study file states it (its units); phases are uniform on [0, 360) deg." }
                    table {
                        tr { th.l { "input" } th.l { "distribution" } th.l { "unit" } }
                        @for input in &study.inputs {
                            tr {
                                td.l { (input.key) }
                                @match &input.stated {
                                    Some((law, unit)) => { td.l { (law.describe()) } td.l { (unit) } }
                                    None => { td.l { "uniform(min 0, max 360)" } td.l { "deg" } }
                                }
                            }
                        }
                    }
                    @if let Some(c) = &study.copula {
                        p { "Rank correlations between inputs: " (c.pairs.len()) " pairs (study's [[correlation]])." }
                    }
                    @if study.casting.correlation != 0.0 {
                        p { "Neighbouring casting nodes are correlated: ρ = " (study.casting.correlation) " (AR(1))." }
                    }
                }
            }
        }
    }
}

fn trace_section(
    dir: &Path,
    path: &PathSegments,
    risky: &[usize],
    rows: VariantRows,
    study: Option<&Study>,
) -> Result<Markup, ReportError> {
    let section = |content: Markup| html! { section #nominal-trace { h2 { "Traces" } (content) } };
    let Some(study) = study else {
        return Ok(section(
            html! { p { "The study file could not be read (see the notes above)." } },
        ));
    };
    let mut notes = Vec::new();
    let notes = &mut notes;
    let draw = |sample: &[f64], id: &str, who: &str| -> Result<Markup, ReportError> {
        stop_if_interrupted()?;
        let trace = crate::app::trace::trace_envelope(study, sample);
        let times: Vec<f64> = trace.steps.iter().map(|s| s.t).collect();
        let forces: Vec<f64> = trace.steps.iter().map(|s| s.fn_).collect();
        let boundaries: Vec<f64> = trace.model.segments.iter().map(|seg| seg.t_start).collect();
        let failed = trace.failure.map_or(String::new(), |f| {
            format!(" The variant failed: {} at t = {:.4} s.", f.reason(), f.time())
        });
        Ok(figure(
            id,
            &plots::trace(&times, &forces, &boundaries, &path.names)?,
            &format!("Normal force of {who} over the path, from the f64 CPU engine; grey lines: segment starts, labelled.{failed}"),
        ))
    };
    let nominal = draw(
        &study.nominal_sample(),
        "fig-trace",
        "the nominal variant (every input at its nominal value, phases 0)",
    )?;
    let worst = match risky.first().filter(|_| rows == VariantRows::All) {
        Some(&j) => match worst_variant(dir, j, study) {
            Ok(Some((variant, fn_min, sample))) => Some(draw(
                &sample,
                "fig-trace-worst",
                &format!(
                    "the worst variant: number {variant}, the smallest fn_min ({fn_min:.2} N) on the riskiest segment, {}",
                    path.names[j]
                ),
            )?),
            Ok(None) => None,
            Err(e) => {
                notes.push(format!("no worst-variant trace: {e}"));
                None
            }
        },
        None => None,
    };
    Ok(section(html! {
        (nominal)
        @if let Some(w) = &worst { (w) }
        @for n in notes.iter() { p.note { (n) } }
    }))
}

/// The variant with the smallest fn_min on segment `j` (the first of
/// equals), that value, and its sampled inputs read from samples.parquet in
/// the study's input order.
fn worst_variant(dir: &Path, j: usize, study: &Study) -> Result<Option<(u64, f64, Vec<f64>)>, ReportError> {
    let variants_path = dir.join(VARIANTS_FILE);
    let mut worst: Option<(u64, f64)> = None;
    for_each_row(&variants_path, |row| {
        if let (true, Some(m)) = (row.segment as usize == j, row.metrics) {
            if worst.is_none_or(|(_, f)| m.fn_min < f) {
                worst = Some((row.variant, m.fn_min));
            }
        }
    })?;
    let Some((variant, fn_min)) = worst else {
        return Ok(None);
    };
    let samples_path = dir.join(SAMPLES_FILE);
    let (names, values) = read_sample(&samples_path, variant)?;
    if names != study.inputs.iter().map(|i| i.key.as_str()).collect::<Vec<_>>() {
        return Err(content(&samples_path)("its inputs are not the study's".into()));
    }
    match values {
        Some(values) => Ok(Some((variant, fn_min, values))),
        None => Err(content(&samples_path)(format!("variant {variant} is missing"))),
    }
}

fn sweep_section(sweep: &SweepTable, study: Option<&Study>) -> Result<Markup, ReportError> {
    let target = sweep.p_loss_target;
    let judged = if sweep.window_segments.is_empty() {
        "every segment's targets and the part's scrap target".to_string()
    } else {
        format!("the targets of segment {}", sweep.window_segments.join(", "))
    };
    let xs = sweep.axis(0);
    let ys = if sweep.params.len() > 1 {
        sweep.axis(1)
    } else {
        vec![0.0]
    };
    let cells: Vec<plots::WindowCell> = sweep
        .points
        .iter()
        .map(|p| plots::WindowCell {
            x: p.values[0],
            y: p.values.get(1).copied().unwrap_or(0.0),
            p_loss: p.worst_p_loss,
            verdict: p.verdict,
        })
        .collect();
    let with_unit = |key: &str| match study.and_then(|s| s.unit_of(key)) {
        Some("") => format!("{key}  [1]"),
        Some(unit) => format!("{key}  [{unit}]"),
        None => format!("{key}  (unit as in the study file)"),
    };
    let x_label = with_unit(&sweep.params[0]);
    let y_label = sweep
        .params
        .get(1)
        .map_or_else(|| "(one parameter)".to_string(), |p| with_unit(p));
    let window = figure(
        "fig-process-window",
        &plots::process_window("process window", &x_label, &y_label, &xs, &ys, &cells, target)?,
        "Each cell is one grid point of grindmc sweep, labelled with its largest p_loss. Green: inside the window, every target demonstrated at 95 % (darker the further p_loss is below its target); red: some target fails (darker the further above); amber: undecided, none fails but some is not demonstrated (more variants per point would decide it). The black line surrounds the green cells. Values per segment, with each target and verdict, are in sweep.parquet.",
    );
    Ok(html! {
        section #sweep {
            h2 { "Process window" }
            p {
                (sweep.points.len()) " grid points of " (sweep.params.join(" × ")) "; " (sweep.variants)
                " variants each, judged on " (judged) " (" (format!("{} %", 100.0 * target))
                " where a contact segment's p_loss has no target of its own), each on its 95 % interval as a run's targets are: "
                (window_counts(sweep)) "."
            }
            (window)
            table {
                tr {
                    @for p in &sweep.params { th { (p) } }
                    th { "window" } th.l { "decided by" } th { "largest p_loss" } th.l { "at segment" } th { "largest fn_max p99 / limit" }
                }
                @for p in &sweep.points {
                    tr class=[(p.verdict == Some(Verdict::Fail)).then_some("risk")] {
                        @for v in &p.values { td { (v) } }
                        td { (window_word(p.verdict)) }
                        td.l { (deciding_text(p)) }
                        td { (share_cell(p.worst_p_loss, MISSING)) }
                        td.l { (p.worst_segment.as_deref().unwrap_or(MISSING)) }
                        td { (cell(p.worst_force_ratio, 3)) }
                    }
                }
            }
        }
    })
}
