//! The HTML page of `grindmc compare`: both runs, every compared statistic
//! with its difference and interval, and the differences of the shares as a
//! figure. Self-contained like the report.

use std::path::{Path, PathBuf};

use maud::{html, PreEscaped, DOCTYPE};

use super::{figure, plots, ReportError, STYLE};
use crate::app::compare::{ComparedRun, Comparison};
use crate::present::compare::{compare_headlines, compared_cells};
use crate::stats::compare::Change;

fn run_table(label: &str, run: &ComparedRun) -> maud::Markup {
    let d = &run.description;
    html! {
        tr {
            th.l { (label) } td.l { (run.dir.display()) } td.l { (d.study_name) } td.l { (d.study_sha256.get(..12).unwrap_or(&d.study_sha256)) }
            td { (d.seed) } td { (d.variants) } td.l { (run.estimator.as_deref().unwrap_or("mc")) } td.l { (d.backend) }
        }
    }
}

const PLAIN_CAPTION: &str = "Each share of run B minus run A with its 95 % interval (Newcombe's hybrid score interval); a filled dot is significant at 5 % (two-proportion z-test): green and labelled (better) where the share fell, red and labelled (worse) where it rose.";
const RARE_CAPTION: &str = "Each share of run B minus run A with its 95 % interval (MOVER of the two runs' own intervals: a run's shares come from a rare-event estimator); a filled dot is significant at 5 % (the interval excludes 0): green and labelled (better) where the share fell, red and labelled (worse) where it rose.";
const RARE_METHOD: &str = "A run with a rare-event estimator (the runs table's estimator): each share's difference has the MOVER interval of the two runs' own 95 % intervals (the estimator's, a bound as [0, bound], or Wilson's), significant when it excludes 0; no p-value. A share its estimator distrusts is not compared, and the force quantiles are not (its variants are weighted).";

/// The table row's class: red for worse, green for better.
fn change_class(change: Change) -> Option<&'static str> {
    match change {
        Change::Better => Some("better"),
        Change::Worse => Some("risk"),
        Change::Unchanged | Change::NotJudged => None,
    }
}

/// Writes the page next to `parquet_out` (same name, `.html`).
pub(crate) fn write_compare_page(cmp: &Comparison, parquet_out: &Path) -> Result<PathBuf, ReportError> {
    let shares: Vec<(String, f64, f64, f64, Change)> = cmp
        .rows
        .iter()
        .filter(|r| r.statistic.starts_with("p_"))
        .map(|r| {
            let d = &r.difference;
            let change = r.change();
            let label = match change {
                Change::Unchanged | Change::NotJudged => format!("{} {}", r.segment_name, r.statistic),
                c => format!("{} {} ({})", r.segment_name, r.statistic, c.name()),
            };
            (label, d.difference, d.lo, d.hi, change)
        })
        .collect();
    let svg = plots::differences(
        "Shares: run B − run A with 95 % intervals (green: better, red: worse, grey: no significant change)",
        "difference of the share  [1]",
        &shares,
    )?;
    let headlines = compare_headlines(cmp);
    let rare = cmp.a.estimator.is_some() || cmp.b.estimator.is_some();
    let page = html! {
        (DOCTYPE)
        html lang="en" {
            head { meta charset="utf-8"; title { "grindmc compare" } style { (PreEscaped(STYLE)) } }
            body {
                h1 { "grindmc compare" }
                @for (k, line) in headlines.iter().enumerate() {
                    p class=(if k == 0 { "verdict" } else { "note" }) { (line) }
                }
                @if !cmp.unpaired.is_empty() {
                    p.note { "Not compared: " (cmp.unpaired.join(", ")) }
                }
                section #runs {
                    h2 { "Runs" }
                    table {
                        tr { th.l { "" } th.l { "folder" } th.l { "study" } th.l { "SHA-256" } th { "seed" } th { "variants" } th.l { "estimator" } th.l { "backend" } }
                        (run_table("A", &cmp.a))
                        (run_table("B", &cmp.b))
                    }
                }
                section #differences {
                    h2 { "Differences" }
                    (figure("fig-differences", &svg, if rare { RARE_CAPTION } else { PLAIN_CAPTION }))
                    table {
                        tr { th.l { "segment" } th.l { "statistic" } th { "A" } th { "B" } th { "B − A" } th { "95 % interval" } th { "p-value" } th.l { "change" } th.l { "better when" } }
                        @for r in &cmp.rows {
                            @let c = compared_cells(r, "–");
                            @let change = r.change();
                            tr class=[change_class(change)] {
                                td.l { (r.segment_name) } td.l { (r.statistic) } td { (c.a) } td { (c.b) } td { (c.difference) }
                                td { (c.interval) } td { (c.p_value) } td.l { (change.words()) } td.l { (r.better_when.name()) }
                            }
                        }
                    }
                    @if rare { p { (RARE_METHOD) } }
                    p { "Shares of two plain runs: two-proportion z-test with pooled variance and Newcombe's hybrid score interval, for independent runs. Runs with the same seed share their sampled inputs (common random numbers); the test then overstates the uncertainty of the difference (it is conservative). Quantiles: distribution-free order-statistic intervals of each run combined by MOVER; significant when the interval excludes 0. Better or worse is judged against the risk: a share is better lower; fn_min_p01 better higher (further from contact loss), fn_max_p99 better lower (further from over-force)." }
                }
            }
        }
    };
    let out = crate::output::files::compare_page(parquet_out);
    crate::output::atomic::write_text_atomic(&out, &page.into_string())?;
    Ok(out)
}
