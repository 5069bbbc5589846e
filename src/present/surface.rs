//! The finished surface's lines under a run's tables (docs/model.md §16):
//! per judged segment the shares below and above the band with their
//! intervals and the error's range, and the worst station along the path.

use std::fmt::Write;

use super::summary::share_text;
use crate::output::path_segments::PathSegments;
use crate::output::profile::Profile;
use crate::stats::SegmentStats;

/// A length in m as millimetres with a sign: `+0.350 mm`.
fn mm(x: f64) -> String {
    format!("{:+.3}", 1e3 * x)
}

/// The surface block of a run's summary; empty where no segment is judged.
pub fn surface_summary(path: &PathSegments, stats: &[SegmentStats], profile: Option<&Profile>) -> String {
    let judged: Vec<usize> = (0..stats.len()).filter(|&j| path.band[j].is_some()).collect();
    let Some(band) = judged.first().and_then(|&j| path.band[j]) else {
        return String::new();
    };
    let mut out = String::new();
    let stations = profile.map_or(String::new(), |p| {
        let judged = p.places.judged.iter().filter(|&&j| j).count();
        format!("; {} stations, {judged} judged", p.places.len())
    });
    let _ = writeln!(
        out,
        "finished surface (error = material above the finished dimension, band {} … {} mm{stations}), share of parts with its 95 % interval:",
        mm(band.min),
        mm(band.max)
    );
    let name_width = judged.iter().map(|&j| path.names[j].len()).max().unwrap_or(7).max(7);
    let row = |out: &mut String, cells: [&str; 5]| {
        let [i, name, below, above, range] = cells;
        let _ = writeln!(out, "  {i:>3}  {name:<name_width$}  {below:<30}  {above:<30}  {range}");
    };
    row(
        &mut out,
        [
            "#",
            "segment",
            "below band (undersize)",
            "above band (skin left)",
            "error p01 … p99, mm",
        ],
    );
    for &j in &judged {
        let s = &stats[j];
        let range = match (s.error_min_p01, s.error_max_p99) {
            (Some(lo), Some(hi)) => format!("{} … {}", mm(lo), mm(hi)),
            _ => "-".into(),
        };
        row(
            &mut out,
            [
                &j.to_string(),
                &path.names[j],
                &share_text(s.p_below, s.p_below_lo, s.p_below_hi, "-"),
                &share_text(s.p_above, s.p_above_lo, s.p_above_hi, "-"),
                &range,
            ],
        );
    }
    if let Some(line) = profile.and_then(worst_station) {
        let _ = writeln!(out, "  {line}");
    }
    out
}

/// The judged station with the largest share out of the band, said with
/// its place along the path and which side.
fn worst_station(profile: &Profile) -> Option<String> {
    let out_of_band = |k: usize| {
        let s = &profile.stats[k];
        s.p_below.unwrap_or(0.0) + s.p_above.unwrap_or(0.0)
    };
    let k = (0..profile.stats.len())
        .filter(|&k| profile.places.judged[k])
        .max_by(|&a, &b| out_of_band(a).total_cmp(&out_of_band(b)))?;
    let s = &profile.stats[k];
    let (side, p, lo, hi) = match s.p_above >= s.p_below {
        true => (
            "above the band (too little removed)",
            s.p_above,
            s.p_above_lo,
            s.p_above_hi,
        ),
        false => (
            "below the band (too much removed)",
            s.p_below,
            s.p_below_lo,
            s.p_below_hi,
        ),
    };
    Some(format!(
        "worst station: {:.1} mm along the path ({}): {} {side}; every station in profile.parquet",
        1e3 * profile.places.position[k],
        profile.places.segment_name[k],
        share_text(p, lo, hi, "-")
    ))
}
