//! `grindmc report DIR`: one self-contained HTML file (inline SVG, inline
//! CSS, no script, no network) from a finished run's Parquet files, for the
//! process engineer who wants to see where the path is at risk and why.

pub mod plots;

use std::fmt::Write;
use std::path::{Path, PathBuf};

use crate::app::sweep::{self, SweepTable, SWEEP_FILE};
use crate::output::description::RunDescription;
use crate::output::parquet::{self, segment_stats_from_batch, OutputError, PathSegments, SEGMENTS_FILE, VARIANTS_FILE};
use crate::output::sensitivity::{read_sensitivity, SENSITIVITY_FILE};
use crate::output::table::summary_rows;
use crate::stats::sensitivity::strongest;
use crate::stats::SegmentStats;
use crate::study::Study;

pub(crate) const REPORT_FILE: &str = "report.html";

/// Building the report failed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum ReportError {
    #[error(
        "{dir}: no results to report: neither {SEGMENTS_FILE} (grindmc run) nor {SWEEP_FILE} (grindmc sweep) is there"
    )]
    NoResults { dir: PathBuf },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: {message}")]
    Content { path: PathBuf, message: String },
    #[error(transparent)]
    Plot(#[from] plots::PlotError),
}

/// What `grindmc report` prints after writing the file.
pub(crate) struct Report {
    pub path: PathBuf,
    /// The run's path and statistics, when the folder holds a run.
    pub run: Option<(PathSegments, Vec<SegmentStats>)>,
    /// Notes on what the report could not show, and why.
    pub notes: Vec<String>,
}

fn content(path: &Path) -> impl Fn(String) -> ReportError + '_ {
    move |message| ReportError::Content {
        path: path.to_path_buf(),
        message,
    }
}

/// fn_min of every successful variant, for the chosen segments.
fn read_fn_min(path: &Path, segments: &[usize]) -> Result<Vec<Vec<f64>>, ReportError> {
    let (_, _, reader) = parquet::open_reader(path)?;
    let mut out = vec![Vec::new(); segments.len()];
    for batch in reader {
        let batch = batch.map_err(|e| content(path)(e.to_string()))?;
        for row in parquet::variant_rows(&batch).map_err(content(path))? {
            if let (Some(k), Some(m)) = (segments.iter().position(|&j| j == row.segment as usize), row.metrics) {
                out[k].push(m.fn_min);
            }
        }
    }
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

pub(crate) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn cell(x: Option<f64>, digits: usize) -> String {
    x.map_or("–".to_string(), |v| format!("{v:.digits$}"))
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1060px;margin:24px auto;color:#222;line-height:1.4}\
h1{font-size:1.6em;margin-bottom:0}h2{margin-top:1.8em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;font-size:0.9em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}\
td.l,th.l{text-align:left}tr.risk td{background:#fde2df}tr.air td{color:#888}\
figure{margin:12px 0}figcaption{font-size:0.9em;color:#444}.note{color:#8a4b00}";

/// Writes `DIR/report.html` from the run (and sweep) results in `dir`.
/// `study` overrides the study file named in the metadata (for the nominal trace).
pub(crate) fn write_report(dir: &Path, study: Option<&Path>) -> Result<Report, ReportError> {
    let segments_path = dir.join(SEGMENTS_FILE);
    let sweep_path = dir.join(SWEEP_FILE);
    if !segments_path.exists() && !sweep_path.exists() {
        return Err(ReportError::NoResults { dir: dir.to_path_buf() });
    }
    let mut notes = Vec::new();
    let mut html = String::new();
    let mut body = String::new();
    let mut description: Option<RunDescription> = None;
    let mut run = None;

    if segments_path.exists() {
        let table = parquet::read_table(&segments_path)?;
        let batch = single_batch(&segments_path, &table)?;
        let path = PathSegments::from_batch(&batch).map_err(content(&segments_path))?;
        let stats = segment_stats_from_batch(&batch).map_err(content(&segments_path))?;
        let run_description =
            RunDescription::from_metadata(&table.metadata).map_err(|e| content(&segments_path)(e.to_string()))?;
        body.push_str(&run_sections(dir, &path, &stats, &run_description, study, &mut notes)?);
        description = Some(run_description);
        run = Some((path, stats));
    }
    if sweep_path.exists() {
        let sweep = sweep::read_sweep(&sweep_path)?;
        if description.is_none() {
            description = Some(sweep.description.clone());
        }
        body.push_str(&sweep_section(&sweep)?);
    }
    let name = description.as_ref().map_or("unnamed study", |d| d.study_name.as_str());
    let _ = write!(
        html,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>grindmc report: {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        escape(name)
    );
    let _ = writeln!(html, "<h1>grindmc report: {}</h1>", escape(name));
    html.push_str(&metadata_section(description.as_ref()));
    if !notes.is_empty() {
        html.push_str("<ul class=\"note\">");
        for n in &notes {
            let _ = write!(html, "<li>{}</li>", escape(n));
        }
        html.push_str("</ul>\n");
    }
    html.push_str(&body);
    html.push_str("</body>\n</html>\n");

    let out = dir.join(REPORT_FILE);
    crate::output::store::write_text_atomic(&out, &html)?;
    Ok(Report { path: out, run, notes })
}

/// One batch of a small table (segments.parquet has one row per segment).
fn single_batch(path: &Path, table: &parquet::ParquetTable) -> Result<arrow_array::RecordBatch, ReportError> {
    arrow_select::concat::concat_batches(&table.schema, &table.batches).map_err(|e| content(path)(e.to_string()))
}

fn metadata_section(description: Option<&RunDescription>) -> String {
    let mut s = String::from("<section id=\"metadata\">\n<h2>Run</h2>\n<table>\n");
    for (label, value) in description.map(RunDescription::display_rows).unwrap_or_default() {
        let _ = writeln!(
            s,
            "<tr><th class=\"l\">{label}</th><td class=\"l\">{}</td></tr>",
            escape(&value)
        );
    }
    let _ = writeln!(
        s,
        "<tr><th class=\"l\">report written</th><td class=\"l\">{}</td></tr>",
        crate::output::description::utc_now()
    );
    s.push_str("</table>\n</section>\n");
    s
}

fn figure(id: &str, svg: &str, caption: &str) -> String {
    format!("<figure id=\"{id}\">\n{svg}\n<figcaption>{caption}</figcaption>\n</figure>\n")
}

fn run_sections(
    dir: &Path,
    path: &PathSegments,
    stats: &[SegmentStats],
    description: &RunDescription,
    study_override: Option<&Path>,
    notes: &mut Vec<String>,
) -> Result<String, ReportError> {
    let mut s = String::new();
    let risky = riskiest(path, stats, 3);

    // Summary table.
    s.push_str("<section id=\"summary\">\n<h2>Segments</h2>\n<table>\n<tr><th>#</th><th class=\"l\">segment</th><th>contact</th><th>p_loss</th><th>95 % interval</th><th>fn_min p01 (N)</th><th>fn_max p99 (N)</th><th>limit (N)</th><th>p_over</th><th>failed</th></tr>\n");
    for r in summary_rows(path, stats, "–") {
        let class = if r.contact == "air" {
            " class=\"air\""
        } else if r.at_risk {
            " class=\"risk\""
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "<tr{class}><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            r.index,
            escape(&r.name),
            r.contact,
            r.p_loss,
            r.interval,
            r.fn_min_p01,
            r.fn_max_p99,
            r.limit,
            r.p_over,
            r.failed
        );
    }
    s.push_str("</table>\n<p>Red rows: contact segments with contact loss or force above the limit in some variant. Grey: air moves (contact not expected).</p>\n</section>\n");

    s.push_str("<section id=\"contact-loss\">\n<h2>Contact-loss probability along the path</h2>\n");
    s.push_str(&figure(
        "fig-p-loss",
        &plots::p_loss(path, stats)?,
        "Share of variants that lose contact at least once in each segment, with its Wilson 95 % interval. Filled blue: segments that should be in contact; hollow grey: air moves (contact not expected, p_loss near 1 is normal there).",
    ));
    s.push_str("</section>\n<section id=\"force-envelope\">\n<h2>Force envelope</h2>\n");
    s.push_str(&figure(
        "fig-force-envelope",
        &plots::force_envelope(path, stats)?,
        "Per segment: the band from the 1 % quantile of fn_min to the 99 % quantile of fn_max over the variants, the medians of both as the inner band, the mean force, the mean force (black line), the extremes over all variants (x) and the study's force limit fn_max_limit (red line). Grey: air moves.",
    ));
    s.push_str("</section>\n");

    // Histograms of fn_min.
    s.push_str("<section id=\"fn-min-histograms\">\n<h2>Minimum force in the riskiest segments</h2>\n");
    let variants_path = dir.join(VARIANTS_FILE);
    if risky.is_empty() {
        s.push_str("<p>No contact segments.</p>\n");
    } else if variants_path.exists() {
        let values = read_fn_min(&variants_path, &risky)?;
        for (k, &j) in risky.iter().enumerate() {
            let title = format!(
                "segment {j} {}: fn_min over {} variants",
                path.names[j],
                values[k].len()
            );
            s.push_str(&figure(
                &format!("fig-fn-min-{j}"),
                &plots::histogram(&title, &values[k])?,
                &format!(
                    "Distribution of the smallest normal force in segment {j} ({}); p_loss {}.",
                    escape(&path.names[j]),
                    cell(stats[j].p_loss, 4)
                ),
            ));
        }
    } else {
        notes.push(format!("{} is missing: no fn_min histograms", variants_path.display()));
    }
    s.push_str("</section>\n");

    s.push_str(&drivers_section(dir, path, &risky, notes)?);
    s.push_str(&trace_section(description, study_override, notes)?);
    Ok(s)
}

fn drivers_section(
    dir: &Path,
    path: &PathSegments,
    risky: &[usize],
    notes: &mut Vec<String>,
) -> Result<String, ReportError> {
    let mut s = String::from("<section id=\"drivers\">\n<h2>Input drivers</h2>\n");
    let sens_path = dir.join(SENSITIVITY_FILE);
    if !sens_path.exists() {
        notes.push(format!("{} is missing: no input drivers", sens_path.display()));
        s.push_str("<p>No sensitivity results.</p>\n</section>\n");
        return Ok(s);
    }
    let drivers = read_sensitivity(&sens_path)?;
    let top = |j: usize, outcome: &str, count: usize| {
        let mut rows = strongest(&drivers, j, outcome, false);
        rows.truncate(count);
        rows
    };
    s.push_str("<p>Spearman rank correlation of each sampled input with the segment's outcome; the three strongest per segment (significant at 5 % in bold). All of them are in sensitivity.parquet.</p>\n");
    s.push_str("<table>\n<tr><th>#</th><th class=\"l\">segment</th><th class=\"l\">drivers of contact loss (lost)</th><th class=\"l\">drivers of fn_min</th></tr>\n");
    for j in (0..path.names.len()).filter(|&j| path.expect_contact[j]) {
        let list = |outcome: &str| {
            let rows = top(j, outcome, 3);
            if rows.is_empty() {
                return "–".to_string();
            }
            rows.iter()
                .map(|d| {
                    let text = format!("{} ({:+.2})", escape(&d.input), d.rho.unwrap_or(0.0));
                    if d.significant {
                        format!("<b>{text}</b>")
                    } else {
                        text
                    }
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            s,
            "<tr><td>{j}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td></tr>",
            escape(&path.names[j]),
            list("lost"),
            list("fn_min")
        );
    }
    s.push_str("</table>\n");
    if let Some(&j) = risky.first() {
        let rows: Vec<(String, f64, bool)> = top(j, "fn_min", 8)
            .iter()
            .map(|d| (d.input.clone(), d.rho.unwrap_or(0.0), d.significant))
            .collect();
        if !rows.is_empty() {
            let title = format!("segment {j} {}: what drives fn_min", path.names[j]);
            s.push_str(&figure(
                "fig-drivers",
                &plots::drivers(&title, &rows)?,
                "Rank correlation of the inputs with fn_min in the riskiest segment: negative bars lower the minimum force (towards contact loss).",
            ));
        }
    }
    s.push_str("</section>\n");
    Ok(s)
}

fn trace_section(
    description: &RunDescription,
    study_override: Option<&Path>,
    notes: &mut Vec<String>,
) -> Result<String, ReportError> {
    let mut s = String::from("<section id=\"nominal-trace\">\n<h2>Nominal trace</h2>\n");
    let file = study_override
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(&description.study_file));
    let study = match Study::load(&file) {
        Ok(study) => study,
        Err(e) => {
            notes.push(format!("no nominal trace: {e}"));
            s.push_str("<p>The study file could not be read.</p>\n</section>\n");
            return Ok(s);
        }
    };
    let hash = &description.study_sha256;
    if *hash != study.hash {
        notes.push(format!(
            "no nominal trace: {} changed since the run (SHA-256 {} now, {hash} in the results)",
            file.display(),
            study.hash
        ));
        s.push_str("<p>The study file changed since the run.</p>\n</section>\n");
        return Ok(s);
    }
    let trace = crate::app::trace::trace_variant(&study, &study.nominal_sample());
    let (vm, failure) = (&trace.model, trace.failure);
    let times: Vec<f64> = trace.steps.iter().map(|s| s.t).collect();
    let forces: Vec<f64> = trace.steps.iter().map(|s| s.fn_).collect();
    let boundaries: Vec<f64> = vm.segments.iter().map(|seg| seg.t_start).collect();
    s.push_str(&figure(
        "fig-trace",
        &plots::trace(&times, &forces, &boundaries)?,
        &format!(
            "Normal force of the nominal variant (every input at its nominal value, phases 0) over the path, from the f64 CPU engine; grey lines: segment starts.{}",
            failure.map_or(String::new(), |f| format!(" The nominal variant failed: {} at t = {:.4} s.", f.reason(), f.time()))
        ),
    ));
    s.push_str("</section>\n");
    Ok(s)
}

fn sweep_section(sweep: &SweepTable) -> Result<String, ReportError> {
    let mut s = String::from("<section id=\"sweep\">\n<h2>Process window</h2>\n");
    let target = sweep.p_loss_target;
    let judged = if sweep.window_segments.is_empty() {
        "every contact segment".to_string()
    } else {
        format!("segment {}", escape(&sweep.window_segments.join(", ")))
    };
    let _ = writeln!(
        s,
        "<p>{} grid points of {}; {} variants each. Green: {} keep{} p_loss ≤ {target} and fn_max_p99 under the force limit; red: not. Cells show the largest p_loss over {}.</p>",
        sweep.points.len(),
        sweep.params.iter().map(|p| escape(p)).collect::<Vec<_>>().join(" × "),
        sweep.variants,
        judged,
        if sweep.window_segments.len() > 1 { "" } else { "s" },
        judged
    );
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
            inside: p.inside,
        })
        .collect();
    let x_label = format!("{}  (study file units)", sweep.params[0]);
    let y_label = sweep
        .params
        .get(1)
        .map_or_else(|| "(one parameter)".to_string(), |p| format!("{p}  (study file units)"));
    s.push_str(&figure(
        "fig-process-window",
        &plots::process_window("process window", &x_label, &y_label, &xs, &ys, &cells)?,
        "Each cell is one grid point of grindmc sweep; values per segment are in sweep.parquet.",
    ));
    s.push_str("<table>\n<tr>");
    for p in &sweep.params {
        let _ = write!(s, "<th>{}</th>", escape(p));
    }
    s.push_str("<th>in window</th><th>largest p_loss</th><th class=\"l\">at segment</th><th>largest fn_max p99 / limit</th></tr>\n");
    for p in &sweep.points {
        s.push_str("<tr>");
        for v in &p.values {
            let _ = write!(s, "<td>{v}</td>");
        }
        let _ = writeln!(
            s,
            "<td>{}</td><td>{}</td><td class=\"l\">{}</td><td>{}</td></tr>",
            if p.inside { "yes" } else { "no" },
            cell(p.worst_p_loss, 4),
            escape(p.worst_segment.as_deref().unwrap_or("–")),
            cell(p.worst_force_ratio, 3)
        );
    }
    s.push_str("</table>\n</section>\n");
    Ok(s)
}
