//! The input drivers a run prints under its table: per contact segment the
//! strongest significant Spearman correlation for `lost` and `fn_min`, and
//! the largest first-order contributions.

use crate::output::path_segments::PathSegments;
use crate::stats::sensitivity::{largest_contributions, top_driver, Groups, Sensitivity};

/// The top input driver per `expect_contact` segment for `lost` and
/// `fn_min` (largest significant |Spearman ρ|); all of them are in sensitivity.parquet.
pub fn drivers_text(path: &PathSegments, rows: &[Sensitivity]) -> String {
    use std::fmt::Write;
    let rows = &Groups::of(rows);
    // The inputs named, in order of first mention, to say where each
    // casting node among them sits.
    let named = std::cell::RefCell::new(Vec::<String>::new());
    let name_input = |input: &str| {
        let mut named = named.borrow_mut();
        if !named.iter().any(|n| n == input) {
            named.push(input.to_string());
        }
    };
    let mut out = String::from("top input drivers (Spearman rho, significant at 5 %; all in sensitivity.parquet):\n");
    for (j, name) in path.names.iter().enumerate().filter(|(j, _)| path.expect_contact[*j]) {
        let show = |outcome: &str| match top_driver(rows, outcome, j) {
            Some(r) => {
                name_input(&r.input);
                format!("{outcome}: {} ({:+.2})", r.input, r.rho.unwrap_or(0.0))
            }
            None => format!("{outcome}: none significant"),
        };
        let _ = writeln!(out, "  {j:>2} {name}: {}; {}", show("lost"), show("fn_min"));
    }
    out.push_str(
        "contributions (first-order index: share of the variance an input explains alone; top three; correlated inputs overlap, so the sum can pass 100 %):\n",
    );
    let top_three = |segment: Option<usize>, outcome: &str| -> String {
        let all = largest_contributions(rows, segment, outcome);
        let list: Vec<String> = all
            .iter()
            .take(3)
            .filter_map(|r| {
                let f = r.first_order?;
                name_input(&r.input);
                Some(format!("{} {:.0} %", r.input, 100.0 * f.index.max(0.0)))
            })
            .collect();
        let sum: f64 = all.iter().filter_map(|r| r.first_order).map(|f| f.index.max(0.0)).sum();
        if list.is_empty() {
            "-".into()
        } else {
            format!("{} (all inputs {:.0} %)", list.join(", "), 100.0 * sum)
        }
    };
    for (j, name) in path.names.iter().enumerate().filter(|(j, _)| path.expect_contact[*j]) {
        let _ = writeln!(out, "  {j:>2} {name}: fn_min: {}", top_three(Some(j), "fn_min"));
    }
    let _ = writeln!(out, "     part: scrap: {}", top_three(None, "scrap"));
    let mut named = named.into_inner();
    named.sort_by_key(|input| crate::study::casting_node_of(input));
    let locations = path.node_locations();
    let places: Vec<String> = named
        .iter()
        .filter_map(|input| Some(format!("  {input}: {}", locations.of(input)?)))
        .collect();
    if !places.is_empty() {
        out.push_str("where the casting nodes named above sit on the path:\n");
        for line in places {
            let _ = writeln!(out, "{line}");
        }
    }
    out
}
