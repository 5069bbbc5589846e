//! `grindmc compare`'s text: the headline (better, worse or no significant
//! change, counted; the part's scrap share; both runs' target verdicts) and
//! the table of every compared statistic, whose cells the page uses too.

use std::fmt::Write;

use super::summary::{judgements, verdict_headline};
use crate::app::compare::{ComparedRun, Comparison};
use crate::numbers::Scale;
use crate::output::compare::ComparedStatistic;
use crate::stats::compare::Change;

/// One compared statistic's cells: shares in percent (ppm below 1 %, the
/// unit of the larger estimate for all of them), forces in N.
pub(crate) struct ComparedCells {
    pub a: String,
    pub b: String,
    pub difference: String,
    pub interval: String,
    pub p_value: String,
}

pub(crate) fn compared_cells(r: &ComparedStatistic, missing: &str) -> ComparedCells {
    let d = &r.difference;
    let text: Box<dyn Fn(f64) -> String> = if r.statistic.starts_with("p_") {
        let scale = Scale::of(d.a.max(d.b));
        Box::new(move |x: f64| scale.write(x))
    } else {
        Box::new(|x: f64| format!("{x:.2} N"))
    };
    let value = |x: f64, bound: Option<f64>| bound.map_or_else(|| text(x), |b| format!("< {}", text(b)));
    ComparedCells {
        a: value(d.a, r.bounds.0),
        b: value(d.b, r.bounds.1),
        difference: text(d.difference),
        interval: format!("[{}, {}]", text(d.lo), text(d.hi)),
        p_value: d.p_value.map_or(missing.to_string(), |p| format!("{p:.3}")),
    }
}

/// How many statistics got better, worse, or did not change significantly
/// (or are not judged: an air move's contact loss).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct ChangeCounts {
    pub better: usize,
    pub worse: usize,
    pub unchanged: usize,
    pub not_judged: usize,
}

impl ChangeCounts {
    pub(crate) fn of(rows: &[ComparedStatistic]) -> Self {
        rows.iter().fold(Self::default(), |mut c, r| {
            match r.change() {
                Change::Better => c.better += 1,
                Change::Worse => c.worse += 1,
                Change::Unchanged => c.unchanged += 1,
                Change::NotJudged => c.not_judged += 1,
            }
            c
        })
    }
}

/// The comparison in one line: `B is better than A: 12 of 47 statistics
/// better, none worse (33 without significant change at 5 %, 2 not
/// judged: …)`; `mixed: …` when some are better and some worse.
pub(crate) fn change_headline(rows: &[ComparedStatistic]) -> String {
    let ChangeCounts {
        better,
        worse,
        unchanged,
        not_judged,
    } = ChangeCounts::of(rows);
    let n = rows.len();
    let rest = match not_judged {
        0 => format!("({unchanged} without significant change at 5 %)"),
        k => format!("({unchanged} without significant change at 5 %, {k} not judged: air moves' contact loss)"),
    };
    match (better, worse) {
        (0, 0) => format!("no significant difference between A and B in {n} compared statistics"),
        (b, 0) => format!("B is better than A: {b} of {n} statistics better, none worse {rest}"),
        (0, w) => format!("B is worse than A: {w} of {n} statistics worse, none better {rest}"),
        (b, w) => format!("mixed: B is better than A in {b} and worse in {w} of {n} statistics {rest}"),
    }
}

/// The part's scrap share from A to B: `part p_scrap 57.20 % → 21.50 %:
/// better`; `None` where the part's scrap was not compared.
pub(crate) fn scrap_line(rows: &[ComparedStatistic]) -> Option<String> {
    let r = rows.iter().find(|r| r.segment.is_none() && r.statistic == "p_scrap")?;
    let c = compared_cells(r, "-");
    Some(format!("part p_scrap {} → {}: {}", c.a, c.b, r.change().words()))
}

/// A run's target verdict in one line (`None` when its study has no targets).
fn run_verdict(run: &ComparedRun) -> Option<String> {
    verdict_headline(&judgements(&run.path, &run.stats, &run.part))
}

/// The lines above the table: the change headline, the part's scrap, and
/// both runs' target verdicts where either study has targets.
pub(crate) fn compare_headlines(cmp: &Comparison) -> Vec<String> {
    let mut out = vec![change_headline(&cmp.rows)];
    out.extend(scrap_line(&cmp.rows));
    let verdicts = [run_verdict(&cmp.a), run_verdict(&cmp.b)];
    if verdicts.iter().any(Option::is_some) {
        for (label, v) in ["A", "B"].iter().zip(verdicts) {
            out.push(format!(
                "targets of {label}: {}",
                v.unwrap_or_else(|| "none in its study".into())
            ));
        }
    }
    out
}

/// The terminal table of a comparison.
pub(crate) fn compare_table(rows: &[ComparedStatistic]) -> String {
    let name_width = rows.iter().map(|r| r.segment_name.len()).max().unwrap_or(7).max(7);
    let mut out = String::new();
    let line = |out: &mut String, c: [&str; 8]| {
        let [seg, stat, a, b, d, i, p, s] = c;
        let _ = writeln!(
            out,
            "{seg:<name_width$}  {stat:<12}  {a:>12}  {b:>12}  {d:>12}  {i:>27}  {p:>7}  {s}"
        );
    };
    line(
        &mut out,
        [
            "segment",
            "statistic",
            "A",
            "B",
            "B - A",
            "95 % interval",
            "p",
            "change",
        ],
    );
    for r in rows {
        let c = compared_cells(r, "-");
        line(
            &mut out,
            [
                &r.segment_name,
                r.statistic,
                &c.a,
                &c.b,
                &c.difference,
                &c.interval,
                &c.p_value,
                r.change().words(),
            ],
        );
    }
    out
}
