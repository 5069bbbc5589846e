//! The HTML page of `grindmc compare`: both runs, every compared statistic
//! with its difference and interval, and the differences of the shares as a
//! figure. Self-contained like the report.

use std::path::{Path, PathBuf};

use maud::{html, PreEscaped, DOCTYPE};

use super::{figure, plots, ReportError, STYLE};
use crate::app::compare::{ComparedRun, Comparison};
use crate::present::summary::compared_cells;

fn run_table(label: &str, run: &ComparedRun) -> maud::Markup {
    let d = &run.description;
    html! {
        tr {
            th.l { (label) } td.l { (run.dir.display()) } td.l { (d.study_name) } td.l { (d.study_sha256.get(..12).unwrap_or(&d.study_sha256)) }
            td { (d.seed) } td { (d.variants) } td.l { (d.backend) }
        }
    }
}

/// Writes the page next to `parquet_out` (same name, `.html`).
pub(crate) fn write_compare_page(cmp: &Comparison, parquet_out: &Path) -> Result<PathBuf, ReportError> {
    let shares: Vec<(String, f64, f64, f64, bool)> = cmp
        .rows
        .iter()
        .filter(|r| r.statistic.starts_with("p_"))
        .map(|r| {
            let d = &r.difference;
            (
                format!("{} {}", r.segment_name, r.statistic),
                d.difference,
                d.lo,
                d.hi,
                d.significant,
            )
        })
        .collect();
    let svg = plots::differences(
        "Shares: run B − run A with 95 % intervals (red: significant at 5 %)",
        "difference of the share  [1]",
        &shares,
    )?;
    let significant = cmp.rows.iter().filter(|r| r.difference.significant).count();
    let page = html! {
        (DOCTYPE)
        html lang="en" {
            head { meta charset="utf-8"; title { "grindmc compare" } style { (PreEscaped(STYLE)) } }
            body {
                h1 { "grindmc compare" }
                p.verdict { (significant) " of " (cmp.rows.len()) " compared statistics differ significantly at 5 % (B − A)" }
                @if !cmp.unpaired.is_empty() {
                    p.note { "Segments in one run only, not compared: " (cmp.unpaired.join(", ")) }
                }
                section #runs {
                    h2 { "Runs" }
                    table {
                        tr { th.l { "" } th.l { "folder" } th.l { "study" } th.l { "SHA-256" } th { "seed" } th { "variants" } th.l { "backend" } }
                        (run_table("A", &cmp.a))
                        (run_table("B", &cmp.b))
                    }
                }
                section #differences {
                    h2 { "Differences" }
                    (figure("fig-differences", &svg, "Each share of run B minus run A with its 95 % interval (Newcombe's hybrid score interval); a filled red dot is significant at 5 % (two-proportion z-test)."))
                    table {
                        tr { th.l { "segment" } th.l { "statistic" } th { "A" } th { "B" } th { "B − A" } th { "95 % interval" } th { "p-value" } th { "significant" } }
                        @for r in &cmp.rows {
                            @let c = compared_cells(r, "–");
                            tr class=[r.difference.significant.then_some("risk")] {
                                td.l { (r.segment_name) } td.l { (r.statistic) } td { (c.a) } td { (c.b) } td { (c.difference) }
                                td { (c.interval) } td { (c.p_value) } td { (if r.difference.significant { "yes" } else { "no" }) }
                            }
                        }
                    }
                    p { "Shares: two-proportion z-test with pooled variance and Newcombe's hybrid score interval, for independent runs. Runs with the same seed share their sampled inputs (common random numbers); the test then overstates the uncertainty of the difference (it is conservative). Quantiles: distribution-free order-statistic intervals of each run combined by MOVER; significant when the interval excludes 0." }
                }
            }
        }
    };
    let out = crate::output::files::compare_page(parquet_out);
    crate::output::atomic::write_text_atomic(&out, &page.into_string())?;
    Ok(out)
}
