//! `grindmc compare`: two runs' results side by side (yesterday's program
//! and today's, the CPU and the GPU run): per segment and for the part,
//! both estimates, the difference with its 95 % interval and whether it is
//! significant (docs/model.md §10).

use std::path::{Path, PathBuf};

use crate::output::checksums::{verify_results, VerifyError};
use crate::output::compare::{write_compare, ComparedStatistic};
use crate::output::description::{compare_metadata, RunDescription, VariantRows};
use crate::output::estimates::read_rare;
use crate::output::files::{ESTIMATES_FILE, PART_FILE, RESULT_FILES, SEGMENTS_FILE, VARIANTS_FILE};
use crate::output::part::read_part;
use crate::output::path_segments::PathSegments;
use crate::output::segments::{read_segments, SegmentsTable};
use crate::output::variants::for_each_row;
use crate::output::OutputError;
use crate::stats::compare::{interval_difference, quantile_difference, share_difference, BetterWhen, Difference};
use crate::stats::{PartStats, SegmentStats};

/// Comparing failed.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// The folders cannot be compared (segment lists differ, not results).
    #[error("{0}")]
    Mismatch(String),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Verify(#[from] VerifyError),
    #[error("{path}: {message}")]
    Content { path: PathBuf, message: String },
    /// `--out` cannot be the comparison's file (bad input).
    #[error("--out {}: {why}", path.display())]
    BadOut { path: PathBuf, why: String },
    /// The comparison's file or page is there already and `--force` was not given.
    #[error("{} exists (an earlier comparison?); compare does not replace it: give --out with another name, or --force to replace it", path.display())]
    Exists { path: PathBuf },
    /// Ctrl-C or SIGTERM came before the comparison was written.
    #[error("interrupted: nothing written")]
    Interrupted,
}

/// A safe point of the comparison: after an interrupt it stops, and writes
/// nothing.
fn stop_if_interrupted() -> Result<(), CompareError> {
    crate::interrupt::stop_point(|| CompareError::Interrupted)
}

/// Refuses an `--out` that is not a Parquet file name the comparison may
/// take: a folder, a name without `.parquet` (its page, `.html` beside it,
/// would be the same file or an odd one), or a name grindmc writes in a
/// results folder (the comparison never replaces results).
fn check_out(out: &Path, force: bool) -> Result<(), CompareError> {
    use crate::output::files::{compare_page, LOCK_FILE, MANIFESTED_FILES, REPORT_FILE, RESULTS_MANIFEST};
    let bad = |why: &str| {
        Err(CompareError::BadOut {
            path: out.to_path_buf(),
            why: why.to_string(),
        })
    };
    if out.is_dir() {
        return bad("is a folder; give the comparison's Parquet file (its page goes beside it as .html)");
    }
    if out.extension().and_then(|e| e.to_str()) != Some("parquet") {
        return bad("must end in .parquet (the page is written beside it, with .html)");
    }
    let folder = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !folder.is_dir() {
        return bad(&format!(
            "its folder {} does not exist (compare creates no folders): create it, or give a file in an existing folder",
            folder.display()
        ));
    }
    let results_names = MANIFESTED_FILES
        .iter()
        .chain([&RESULTS_MANIFEST, &LOCK_FILE, &REPORT_FILE]);
    let page = compare_page(out);
    for path in [out, page.as_path()] {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if results_names.clone().any(|r| *r == name) {
            return bad(&format!(
                "{name} is a file of grindmc's results; compare never writes over results: give another name (e.g. compare.parquet)"
            ));
        }
        if !force && std::fs::symlink_metadata(path).is_ok() {
            return Err(CompareError::Exists {
                path: path.to_path_buf(),
            });
        }
    }
    Ok(())
}

/// One run as `compare` reads it.
pub struct ComparedRun {
    pub dir: PathBuf,
    pub description: RunDescription,
    pub path: PathSegments,
    pub stats: Vec<SegmentStats>,
    pub part: PartStats,
    /// fn_min and fn_max of every successful variant, per segment, ascending
    /// (none for a rare-event run: its variants are weighted).
    fn_min: Vec<Vec<f64>>,
    fn_max: Vec<Vec<f64>>,
    /// The rare-event estimator of the run (`importance`, `subset`);
    /// `None` for plain Monte Carlo.
    pub estimator: Option<String>,
    /// Per segment (and the part, last), the shares the estimator's
    /// diagnostics distrust: not compared.
    untrusted: Vec<Vec<&'static str>>,
    /// Per segment (and the part, last), the shares that are a bound (no
    /// failing variant), with the bound.
    bounds: Vec<Vec<(&'static str, f64)>>,
}

impl ComparedRun {
    /// The bound of share `statistic` at segment `j` (`None`: the part's),
    /// where the run's estimator found no failing variant.
    fn bound(&self, j: Option<usize>, statistic: &str) -> Option<f64> {
        let k = j.unwrap_or(self.path.names.len());
        self.bounds
            .get(k)?
            .iter()
            .find(|(s, _)| *s == statistic)
            .map(|(_, b)| *b)
    }
}

/// The comparison: the rows of `compare.parquet`, and the segments of
/// either run that found no partner (with `--by-name`).
pub struct Comparison {
    pub a: ComparedRun,
    pub b: ComparedRun,
    pub rows: Vec<ComparedStatistic>,
    pub unpaired: Vec<String>,
}

const SHARE_METHOD: &str = "two-proportion z-test (pooled); Newcombe hybrid score interval";
const ESTIMATOR_METHOD: &str =
    "MOVER interval from each run's own 95 % interval (a rare-event estimator's); significant when it excludes 0";
const QUANTILE_METHOD: &str = "order-statistic intervals combined by MOVER; significant when the interval excludes 0";

fn read_run(dir: &Path, verify: bool) -> Result<ComparedRun, CompareError> {
    if !dir.join(SEGMENTS_FILE).exists() && dir.join(ESTIMATES_FILE).exists() {
        return read_rare_run(dir, verify);
    }
    if verify {
        verify_results(dir, &RESULT_FILES)?;
    }
    let segments_path = dir.join(SEGMENTS_FILE);
    let SegmentsTable { metadata, path, stats } = read_segments(&segments_path)?;
    let content = |message: String| CompareError::Content {
        path: segments_path.clone(),
        message,
    };
    let description = RunDescription::from_metadata(&metadata).map_err(|e| content(e.to_string()))?;
    if let Some(rows @ (VariantRows::Flagged | VariantRows::None)) = description.variant_rows {
        return Err(CompareError::Mismatch(format!(
            "{}: its variants.parquet holds {}; compare tests the force quantiles on every variant's rows: rerun it with --keep all",
            dir.display(),
            rows.held()
        )));
    }
    let (part, _) = read_part(&dir.join(PART_FILE))?;
    let n_seg = path.names.len();
    let (mut fn_min, mut fn_max) = (vec![Vec::new(); n_seg], vec![Vec::new(); n_seg]);
    let mut stray = None;
    for_each_row(&dir.join(VARIANTS_FILE), |row| {
        let j = row.segment as usize;
        match (row.metrics, fn_min.get_mut(j), fn_max.get_mut(j)) {
            (Some(m), Some(lo), Some(hi)) => {
                lo.push(m.fn_min);
                hi.push(m.fn_max);
            }
            (_, None, _) => stray = Some(j),
            _ => {}
        }
    })?;
    if let Some(j) = stray {
        return Err(CompareError::Content {
            path: dir.join(VARIANTS_FILE),
            message: format!("a row of segment {j}, but segments.parquet has {n_seg} segments"),
        });
    }
    for v in fn_min.iter_mut().chain(fn_max.iter_mut()) {
        v.sort_by(f64::total_cmp);
    }
    Ok(ComparedRun {
        dir: dir.to_path_buf(),
        description,
        untrusted: vec![Vec::new(); n_seg + 1],
        bounds: vec![Vec::new(); n_seg + 1],
        path,
        stats,
        part,
        fn_min,
        fn_max,
        estimator: None,
    })
}

/// A rare-event run's folder (`estimates.parquet`) as `compare` reads it:
/// each share with the estimator's interval (the path from the study it
/// recorded), the distrusted ones kept aside.
fn read_rare_run(dir: &Path, verify: bool) -> Result<ComparedRun, CompareError> {
    if verify {
        verify_results(dir, &[ESTIMATES_FILE])?;
    }
    let rare = read_rare(dir)?;
    let file = dir.join(ESTIMATES_FILE);
    let content = |message: String| CompareError::Content {
        path: file.clone(),
        message,
    };
    let description = RunDescription::from_metadata(&rare.metadata).map_err(|e| content(e.to_string()))?;
    let text = description
        .study_toml
        .as_deref()
        .ok_or_else(|| content("its metadata does not hold the study it ran".into()))?;
    let study = crate::study::Study::from_recorded_text(&file, text, &description.study_sha256)
        .map_err(|e| content(format!("the study it embeds: {e}")))?;
    let path = PathSegments::of(&study);
    let n_seg = path.names.len();
    let mut stats = vec![SegmentStats::default(); n_seg];
    let mut part = PartStats::default();
    let mut untrusted = vec![Vec::new(); n_seg + 1];
    let mut bounds = vec![Vec::new(); n_seg + 1];
    for row in &rare.rows {
        let j = match &row.segment {
            Some(name) => Some(
                path.names
                    .iter()
                    .position(|n| n == name)
                    .ok_or_else(|| content(format!("segment `{name}` is not in the study it embeds")))?,
            ),
            None => None,
        };
        let e = &row.estimate;
        if matches!(e.status, crate::stats::rare::Status::Untrusted(_)) {
            untrusted[j.unwrap_or(n_seg)].push(row.share);
            continue;
        }
        if e.status == crate::stats::rare::Status::Bound {
            bounds[j.unwrap_or(n_seg)].push((row.share, e.hi));
        }
        let value = [Some(e.p), Some(e.lo), Some(e.hi)];
        match j {
            Some(j) => set_share(&mut stats[j], row.share, value),
            None => set_part_share(&mut part, row.share, value),
        }
    }
    for s in stats.iter_mut() {
        (s.n_variants, s.n_failed) = (description.variants, 0);
    }
    (part.n_variants, part.n_failed) = (description.variants, 0);
    Ok(ComparedRun {
        dir: dir.to_path_buf(),
        estimator: Some(rare.estimator),
        description,
        fn_min: vec![Vec::new(); n_seg],
        fn_max: vec![Vec::new(); n_seg],
        path,
        stats,
        part,
        untrusted,
        bounds,
    })
}

fn set_share(s: &mut SegmentStats, share: &str, [p, lo, hi]: [Option<f64>; 3]) {
    match share {
        "p_loss" => (s.p_loss, s.p_loss_lo, s.p_loss_hi) = (p, lo, hi),
        "p_over" => (s.p_over, s.p_over_lo, s.p_over_hi) = (p, lo, hi),
        "p_under" => (s.p_under, s.p_under_lo, s.p_under_hi) = (p, lo, hi),
        _ => {}
    }
}

fn set_part_share(s: &mut PartStats, share: &str, [p, lo, hi]: [Option<f64>; 3]) {
    match share {
        "p_part_loss" => (s.p_part_loss, s.p_part_loss_lo, s.p_part_loss_hi) = (p, lo, hi),
        "p_part_over" => (s.p_part_over, s.p_part_over_lo, s.p_part_over_hi) = (p, lo, hi),
        "p_part_under" => (s.p_part_under, s.p_part_under_lo, s.p_part_under_hi) = (p, lo, hi),
        "p_scrap" => (s.p_scrap, s.p_scrap_lo, s.p_scrap_hi) = (p, lo, hi),
        _ => {}
    }
}

/// The difference of a share with its interval in each run: the counts'
/// Newcombe interval and z-test where both runs are plain Monte Carlo
/// (the share is k/n exactly), else the MOVER interval of the two runs'
/// own intervals; `None` where either run lacks the share or its interval.
fn difference_of(
    a: &ComparedRun,
    b: &ComparedRun,
    (va, na): ([Option<f64>; 3], u64),
    (vb, nb): ([Option<f64>; 3], u64),
) -> Option<(Difference, &'static str)> {
    if a.estimator.is_none() && b.estimator.is_none() {
        return Some((
            share_difference(count(va[0]?, na), na, count(vb[0]?, nb), nb)?,
            SHARE_METHOD,
        ));
    }
    let ends = |v: [Option<f64>; 3]| Some((v[0]?, v[1]?, v[2]?));
    Some((interval_difference(ends(va)?, ends(vb)?), ESTIMATOR_METHOD))
}

/// Successes behind a share `p` of `n` (the share is k/n exactly).
fn count(p: f64, n: u64) -> u64 {
    (p * n as f64).round() as u64
}

/// The difference of one share of segment `ja` in A and `jb` in B, where
/// both runs have it.
fn segment_share(
    a: &ComparedRun,
    b: &ComparedRun,
    ja: usize,
    jb: usize,
    get: fn(&SegmentStats) -> [Option<f64>; 3],
) -> Option<(Difference, &'static str)> {
    let (sa, sb) = (&a.stats[ja], &b.stats[jb]);
    let (na, nb) = (sa.n_variants - sa.n_failed, sb.n_variants - sb.n_failed);
    difference_of(a, b, (get(sa), na), (get(sb), nb))
}

/// Pairs of segment indices (in A, in B), and the names found in one run only.
type Pairing = (Vec<(usize, usize)>, Vec<String>);

/// Pairs A's segments with B's: by position when the two lists of names are
/// equal; by name with `by_name` (the names found in one run only are
/// returned); refused otherwise.
fn pair_segments(a: &PathSegments, b: &PathSegments, by_name: bool) -> Result<Pairing, CompareError> {
    if a.names == b.names {
        return Ok(((0..a.names.len()).map(|j| (j, j)).collect(), Vec::new()));
    }
    if !by_name {
        return Err(CompareError::Mismatch(format!(
            "the runs have different segment lists (A: {}; B: {}); --by-name pairs the segments by name",
            a.names.join(", "),
            b.names.join(", ")
        )));
    }
    let pairs: Vec<(usize, usize)> = a
        .names
        .iter()
        .enumerate()
        .filter_map(|(ja, name)| b.names.iter().position(|n| n == name).map(|jb| (ja, jb)))
        .collect();
    let unpaired = a
        .names
        .iter()
        .filter(|n| !b.names.contains(n))
        .map(|n| format!("{n} (A only)"))
        .chain(
            b.names
                .iter()
                .filter(|n| !a.names.contains(n))
                .map(|n| format!("{n} (B only)")),
        )
        .collect();
    Ok((pairs, unpaired))
}

/// The side where a statistic's risk is smaller, on a contact segment and
/// on an air move. An air move is meant to be free of the wheel: its
/// contact loss and low force are no risk either way, its over-force is
/// (the touch-down hits the wheel).
#[derive(Clone, Copy)]
struct Sides {
    contact: BetterWhen,
    air: BetterWhen,
}

impl Sides {
    fn on(self, contact: bool) -> BetterWhen {
        if contact {
            self.contact
        } else {
            self.air
        }
    }
}

const LOWER: Sides = Sides {
    contact: BetterWhen::Lower,
    air: BetterWhen::Lower,
};
/// Contact loss and the low force: judged on contact segments only.
const CONTACT_ONLY_LOWER: Sides = Sides {
    contact: BetterWhen::Lower,
    air: BetterWhen::Neither,
};
const CONTACT_ONLY_HIGHER: Sides = Sides {
    contact: BetterWhen::Higher,
    air: BetterWhen::Neither,
};

/// A segment's share compared: its name, how to read it with its
/// interval, its sides.
type Share = (&'static str, fn(&SegmentStats) -> [Option<f64>; 3], Sides);
/// The segment shares compared; each is better lower where it is a risk.
const SHARES: [Share; 5] = [
    ("p_loss", |s| [s.p_loss, s.p_loss_lo, s.p_loss_hi], CONTACT_ONLY_LOWER),
    ("p_over", |s| [s.p_over, s.p_over_lo, s.p_over_hi], LOWER),
    ("p_under", |s| [s.p_under, s.p_under_lo, s.p_under_hi], LOWER),
    // The finished surface out of its band (docs/model.md §16), where both runs judge it.
    (
        "p_below",
        |s| [s.p_below, s.p_below_lo, s.p_below_hi],
        CONTACT_ONLY_LOWER,
    ),
    (
        "p_above",
        |s| [s.p_above, s.p_above_lo, s.p_above_hi],
        CONTACT_ONLY_LOWER,
    ),
];
/// A force quantile compared: its name, level, the force per segment it is
/// of, and its sides.
type Quantile = (&'static str, f64, fn(&ComparedRun) -> &[Vec<f64>], Sides);
/// fn_min's low quantile is better higher (away from contact loss),
/// fn_max's high one lower (away from over-force).
const QUANTILES: [Quantile; 2] = [
    ("fn_min_p01", 0.01, |r| &r.fn_min, CONTACT_ONLY_HIGHER),
    ("fn_max_p99", 0.99, |r| &r.fn_max, LOWER),
];
/// The part's shares compared, with their intervals; each is better lower.
type PartShare = (&'static str, fn(&PartStats) -> [Option<f64>; 3]);
const PART_SHARES: [PartShare; 5] = [
    ("p_part_loss", |p| [p.p_part_loss, p.p_part_loss_lo, p.p_part_loss_hi]),
    ("p_part_over", |p| [p.p_part_over, p.p_part_over_lo, p.p_part_over_hi]),
    ("p_part_under", |p| {
        [p.p_part_under, p.p_part_under_lo, p.p_part_under_hi]
    }),
    ("p_part_band", |p| [p.p_part_band, p.p_part_band_lo, p.p_part_band_hi]),
    ("p_scrap", |p| [p.p_scrap, p.p_scrap_lo, p.p_scrap_hi]),
];

/// The part's compared shares (the rows that come first).
fn part_rows(a: &ComparedRun, b: &ComparedRun) -> Vec<ComparedStatistic> {
    let (na, nb) = (a.part.n_variants - a.part.n_failed, b.part.n_variants - b.part.n_failed);
    PART_SHARES
        .iter()
        .filter_map(|&(statistic, get)| {
            let (difference, method) = difference_of(a, b, (get(&a.part), na), (get(&b.part), nb))?;
            Some(ComparedStatistic {
                segment: None,
                segment_name: "part".into(),
                statistic,
                difference,
                better_when: BetterWhen::Lower,
                method,
                bounds: (a.bound(None, statistic), b.bound(None, statistic)),
            })
        })
        .collect()
}

/// The shares not compared because a run's estimator distrusts them:
/// `B exit-ramp p_over`, `A part p_scrap`.
fn distrusted(a: &ComparedRun, b: &ComparedRun) -> Vec<String> {
    let mut out = Vec::new();
    for (label, run) in [("A", a), ("B", b)] {
        for (j, shares) in run.untrusted.iter().enumerate() {
            let at = run.path.names.get(j).map_or("part", String::as_str);
            out.extend(
                shares
                    .iter()
                    .map(|s| format!("{label} {at} {s} (untrusted by its estimator)")),
            );
        }
    }
    out
}

/// The compared statistics of segment `ja` of A paired with `jb` of B.
fn segment_rows(a: &ComparedRun, b: &ComparedRun, ja: usize, jb: usize) -> Vec<ComparedStatistic> {
    let row = |statistic, difference: Option<(Difference, &'static str)>, better_when| {
        let (difference, method) = difference?;
        Some(ComparedStatistic {
            segment: Some(ja),
            segment_name: a.path.names[ja].clone(),
            statistic,
            difference,
            better_when,
            method,
            bounds: (a.bound(Some(ja), statistic), b.bound(Some(jb), statistic)),
        })
    };
    let contact = a.path.expect_contact[ja];
    let shares = SHARES
        .iter()
        .map(|&(statistic, get, sides)| row(statistic, segment_share(a, b, ja, jb, get), sides.on(contact)));
    let quantiles = QUANTILES.iter().map(|&(statistic, q, force, sides)| {
        let difference = quantile_difference(&force(a)[ja], &force(b)[jb], q).map(|d| (d, QUANTILE_METHOD));
        row(statistic, difference, sides.on(contact))
    });
    shares.chain(quantiles).flatten().collect()
}

/// Compares the runs in folders `a` and `b` (each verified against its
/// results manifest unless `verify` is false) and writes the rows to `out`
/// (Parquet), the part's first; an `out` or its page that is there already
/// is replaced only with `force`.
pub fn compare(
    a: &Path,
    b: &Path,
    by_name: bool,
    verify: bool,
    out: &Path,
    force: bool,
) -> Result<Comparison, CompareError> {
    check_out(out, force)?;
    let a = read_run(a, verify)?;
    stop_if_interrupted()?;
    let b = read_run(b, verify)?;
    stop_if_interrupted()?;
    let (pairs, mut unpaired) = pair_segments(&a.path, &b.path, by_name)?;
    unpaired.extend(distrusted(&a, &b));
    let mut rows = part_rows(&a, &b);
    for &(ja, jb) in &pairs {
        rows.extend(segment_rows(&a, &b, ja, jb));
    }
    let meta = compare_metadata((&a.dir, &a.description), (&b.dir, &b.description));
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| CompareError::Mismatch(format!("{}: --out must name a file", out.display())))?;
    stop_if_interrupted()?;
    write_compare(dir, name, &rows, &meta)?;
    Ok(Comparison { a, b, rows, unpaired })
}
