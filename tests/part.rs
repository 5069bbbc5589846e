//! The part (docs/model.md §10): hand-built variants with known defects, the
//! row-by-row count of `variants.parquet` against the whole-variant count,
//! and `part.parquet` of real runs against a recount of `variants.parquet`
//! and `segments.parquet` read with the `parquet` crate directly.

use std::collections::BTreeMap;
use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};

use grindmc::model::{Failure, SegmentMetrics, VariantOutcome};
use grindmc::stats::{part_statistics, wilson_interval, ForceWindow, PartColumns, PartStats, SegmentRule, Z95};

use crate::common::{output_text, path_arg, read_batch, run_cli, study_path};

fn m(fn_min: f64, fn_max: f64) -> SegmentMetrics {
    SegmentMetrics {
        lost: fn_min == 0.0,
        fn_min,
        fn_max,
        ..SegmentMetrics::default()
    }
}

/// An air move with an upper limit, then two contact segments: the first
/// with the window (5, 100] N, the second with only an upper limit.
fn rules() -> Vec<SegmentRule> {
    vec![
        SegmentRule {
            expect_contact: false,
            window: ForceWindow {
                min: None,
                max: Some(100.0),
            },
            band: None,
        },
        SegmentRule {
            expect_contact: true,
            window: ForceWindow {
                min: Some(5.0),
                max: Some(100.0),
            },
            band: None,
        },
        SegmentRule {
            expect_contact: true,
            window: ForceWindow {
                min: None,
                max: Some(80.0),
            },
            band: None,
        },
    ]
}

/// Six parts and one failed variant, each defect known by construction.
fn outcomes() -> Vec<VariantOutcome> {
    let part = |index: u64, segments: Vec<SegmentMetrics>| VariantOutcome {
        index,
        segments,
        failure: None,
        probes: Vec::new(),
    };
    vec![
        // 0: good everywhere (the air move's loss of contact does not count).
        part(0, vec![m(0.0, 0.0), m(20.0, 90.0), m(10.0, 70.0)]),
        // 1: contact lost on segment 2 (no lower limit there): loss only.
        part(1, vec![m(0.0, 0.0), m(20.0, 90.0), m(0.0, 70.0)]),
        // 2: 4 N on segment 1: under only.
        part(2, vec![m(0.0, 0.0), m(4.0, 90.0), m(10.0, 70.0)]),
        // 3: 85 N on segment 2 (limit 80): over only.
        part(3, vec![m(0.0, 0.0), m(20.0, 90.0), m(10.0, 85.0)]),
        // 4: loss on segment 1 is also under-force there, and over on segment 2.
        part(4, vec![m(0.0, 0.0), m(0.0, 100.0), m(10.0, 81.0)]),
        // 5: exactly at the limits (5 N, 100 N, 80 N): inside the window.
        part(5, vec![m(0.0, 0.0), m(5.0, 100.0), m(10.0, 80.0)]),
        // 6: failed; left out of every share.
        VariantOutcome {
            index: 6,
            segments: vec![],
            failure: Some(Failure::NonFinite { time: 0.1 }),
            probes: Vec::new(),
        },
    ]
}

fn share(k: u64, n: u64) -> (Option<f64>, Option<f64>, Option<f64>) {
    let (lo, hi) = wilson_interval(k, n, Z95).expect("n > 0");
    (Some(k as f64 / n as f64), Some(lo), Some(hi))
}

fn triples(p: &PartStats) -> [(Option<f64>, Option<f64>, Option<f64>); 4] {
    [
        (p.p_part_loss, p.p_part_loss_lo, p.p_part_loss_hi),
        (p.p_part_over, p.p_part_over_lo, p.p_part_over_hi),
        (p.p_part_under, p.p_part_under_lo, p.p_part_under_hi),
        (p.p_scrap, p.p_scrap_lo, p.p_scrap_hi),
    ]
}

#[test]
fn every_way_to_scrap_a_part_is_counted_once_per_part() {
    let p = part_statistics(&outcomes(), &rules());
    assert_eq!((p.n_variants, p.n_failed), (7, 1));
    // Of the six kept parts: loss 1 and 4; over 3 and 4; under 2 and 4;
    // scrap 1, 2, 3 and 4.
    assert_eq!(triples(&p), [share(2, 6), share(2, 6), share(2, 6), share(4, 6)]);
}

#[test]
fn a_share_no_segment_can_produce_is_null() {
    let contact_only = vec![SegmentRule {
        expect_contact: true,
        window: ForceWindow::default(),
        band: None,
    }];
    let outcomes = vec![VariantOutcome {
        index: 0,
        segments: vec![m(0.0, 50.0)],
        failure: None,
        probes: Vec::new(),
    }];
    let p = part_statistics(&outcomes, &contact_only);
    let none = (None, None, None);
    assert_eq!(triples(&p), [share(1, 1), none, none, share(1, 1)]);
    // One limit alone, on a segment without contact: its share and scrap.
    let alone = |window| {
        vec![SegmentRule {
            expect_contact: false,
            window,
            band: None,
        }]
    };
    let max_only = alone(ForceWindow {
        min: None,
        max: Some(40.0),
    });
    assert_eq!(
        triples(&part_statistics(&outcomes, &max_only)),
        [none, share(1, 1), none, share(1, 1)]
    );
    let min_only = alone(ForceWindow {
        min: Some(10.0),
        max: None,
    });
    assert_eq!(
        triples(&part_statistics(&outcomes, &min_only)),
        [none, none, share(1, 1), share(1, 1)]
    );
    let air_only = vec![SegmentRule::default()];
    assert_eq!(triples(&part_statistics(&outcomes, &air_only)), [none; 4]);
    // No variant succeeded: every share undefined, the counts kept.
    let failed = vec![VariantOutcome {
        index: 0,
        segments: vec![],
        failure: Some(Failure::NonFinite { time: 0.0 }),
        probes: Vec::new(),
    }];
    let p = part_statistics(&failed, &rules());
    assert_eq!((p.n_variants, p.n_failed, triples(&p)), (1, 1, [none; 4]));
}

/// The rows of `variants.parquet` for these outcomes, by variant then segment.
fn rows(outcomes: &[VariantOutcome], n_seg: usize) -> Vec<(u64, usize, Option<SegmentMetrics>)> {
    outcomes
        .iter()
        .flat_map(|o| (0..n_seg).map(move |j| (o.index, j, o.segments.get(j).copied())))
        .collect()
}

#[test]
fn rows_in_file_order_give_the_whole_variant_count_and_others_are_refused() {
    let rules = rules();
    let all = rows(&outcomes(), rules.len());
    let mut columns = PartColumns::new(rules.clone());
    for (v, j, metrics) in &all {
        columns.push_row(*v, *j, metrics.as_ref()).expect("rows in order");
    }
    // A look during a run counts the last variant once its rows are complete.
    assert_eq!(columns.scrap_count(), (4, 6));
    assert_eq!(columns.statistics(), Ok(part_statistics(&outcomes(), &rules)));

    let refused = |rows: &[(u64, usize, Option<SegmentMetrics>)]| {
        let mut columns = PartColumns::new(rules.clone());
        rows.iter()
            .try_for_each(|(v, j, metrics)| columns.push_row(*v, *j, metrics.as_ref()))
            .and_then(|_| columns.statistics().map(|_| ()))
            .is_err()
    };
    // A variant's rows cut short, by the next variant or by the end of the file.
    assert!(refused(&[all[0], all[1], all[3]]));
    assert!(refused(&all[..all.len() - 1]));
    // Segments out of order, a variant repeated, variants going backwards.
    assert!(refused(&[all[1], all[0], all[2]]));
    assert!(refused(&[all[0], all[1], all[2], all[0], all[1], all[2]]));
    assert!(refused(&[all[3], all[4], all[5], all[0], all[1], all[2]]));
    // A variant's middle row taken from the next variant (the segment index
    // right, the variant wrong), and a first variant whose first row is
    // missing, a later one repeated in its place (the row count right).
    assert!(refused(&[all[0], all[4], all[2]]));
    assert!(refused(&[all[1], all[1], all[2]]));
    // A segment beyond the path.
    let mut beyond = all[..3].to_vec();
    beyond.push((0, 3, beyond[2].2));
    assert!(refused(&beyond));
}

/// A look during a run (`scrap_count`) counts the last variant when its rows
/// are complete and it did not fail, and not before; counts kept apart
/// (two batch files read in parallel) combine into those of one pass.
#[test]
fn a_look_during_a_run_counts_the_last_variant_once_complete() {
    let rules = rules();
    let n_seg = rules.len();
    let all = rows(&outcomes(), n_seg);
    let push = |columns: &mut PartColumns, rows: &[(u64, usize, Option<SegmentMetrics>)]| {
        for (v, j, metrics) in rows {
            columns.push_row(*v, *j, metrics.as_ref()).expect("rows in order");
        }
    };
    // Variants 0 to 4, the last (4: loss, over and under) complete: of the
    // five parts, 1 to 4 are scrap.
    let mut columns = PartColumns::new(rules.clone());
    push(&mut columns, &all[..5 * n_seg]);
    assert_eq!(columns.scrap_count(), (4, 5));
    // Variant 4 without its last segment is not yet a part: 1 to 3 of four.
    let mut columns = PartColumns::new(rules.clone());
    push(&mut columns, &all[..5 * n_seg - 1]);
    assert_eq!(columns.scrap_count(), (3, 4));
    // Variant 0 alone, a good part: none of one; no rows: none of none.
    let mut columns = PartColumns::new(rules.clone());
    push(&mut columns, &all[..n_seg]);
    assert_eq!(columns.scrap_count(), (0, 1));
    assert_eq!(PartColumns::new(rules.clone()).scrap_count(), (0, 0));
    // A failed variant, then part 1 (loss): the failed one is no part.
    let (mut failed, mut lossy) = (outcomes()[6].clone(), outcomes()[1].clone());
    (failed.index, lossy.index) = (0, 1);
    let mut columns = PartColumns::new(rules.clone());
    push(&mut columns, &rows(&[failed, lossy], n_seg));
    assert_eq!(columns.scrap_count(), (1, 1));

    // Variants 0 to 2 and 3 to 6 counted apart, then combined.
    let (mut first, mut later) = (PartColumns::new(rules.clone()), PartColumns::new(rules.clone()));
    push(&mut first, &all[..3 * n_seg]);
    push(&mut later, &all[3 * n_seg..]);
    let combined = first.combine(later).expect("whole variants");
    assert_eq!(combined.statistics(), Ok(part_statistics(&outcomes(), &rules)));
    // A half whose last variant is cut short does not combine.
    let (mut first, mut later) = (PartColumns::new(rules.clone()), PartColumns::new(rules.clone()));
    push(&mut first, &all[..3 * n_seg - 1]);
    push(&mut later, &all[3 * n_seg..]);
    assert!(first.combine(later).is_err());
    let (mut first, mut later) = (PartColumns::new(rules.clone()), PartColumns::new(rules.clone()));
    push(&mut first, &all[..3 * n_seg]);
    push(&mut later, &all[3 * n_seg..all.len() - 1]);
    assert!(first.combine(later).is_err());
}

fn optional_f64(batch: &RecordBatch, name: &str, row: usize) -> Option<f64> {
    let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
    (!c.is_null(row)).then(|| c.as_primitive::<Float64Type>().value(row))
}

/// `part.parquet` recounted from `variants.parquet` and the limits, bands
/// and contact flags of `segments.parquet`: the any-segment rules written
/// out here, over the raw columns (docs/model.md §10, §16).
fn recount(dir: &Path) -> (u64, u64, [u64; 5], [bool; 4]) {
    let segments = read_batch(&dir.join("segments.parquet"));
    let n_seg = segments.num_rows();
    let contact = segments.column_by_name("expect_contact").unwrap().as_boolean().clone();
    let max: Vec<Option<f64>> = (0..n_seg).map(|j| optional_f64(&segments, "fn_max_limit", j)).collect();
    let min: Vec<Option<f64>> = (0..n_seg).map(|j| optional_f64(&segments, "fn_min_limit", j)).collect();
    let band_min: Vec<Option<f64>> = (0..n_seg).map(|j| optional_f64(&segments, "band_min", j)).collect();
    let band_max: Vec<Option<f64>> = (0..n_seg).map(|j| optional_f64(&segments, "band_max", j)).collect();
    let variants = read_batch(&dir.join("variants.parquet"));
    let variant = variants.column_by_name("variant").unwrap().as_primitive::<UInt64Type>();
    let segment = variants.column_by_name("segment").unwrap().as_primitive::<UInt32Type>();
    let failed = variants.column_by_name("failed").unwrap().as_boolean();
    let lost = variants.column_by_name("lost").unwrap().as_boolean();
    // Per variant: failed, loss, over, under, out of the surface band.
    let mut parts: BTreeMap<u64, [bool; 5]> = BTreeMap::new();
    for r in 0..variants.num_rows() {
        let e = parts.entry(variant.value(r)).or_default();
        if failed.value(r) {
            e[0] = true;
            continue;
        }
        let j = segment.value(r) as usize;
        let fn_min = optional_f64(&variants, "fn_min", r).expect("fn_min");
        let fn_max = optional_f64(&variants, "fn_max", r).expect("fn_max");
        e[1] |= contact.value(j) && lost.value(r);
        e[2] |= max[j].is_some_and(|l| fn_max > l);
        e[3] |= min[j].is_some_and(|l| fn_min < l);
        let below = band_min[j]
            .zip(optional_f64(&variants, "error_min", r))
            .is_some_and(|(l, e)| e < l);
        let above = band_max[j]
            .zip(optional_f64(&variants, "error_max", r))
            .is_some_and(|(l, e)| e > l);
        e[4] |= below || above;
    }
    let ok: Vec<&[bool; 5]> = parts.values().filter(|p| !p[0]).collect();
    let count = |f: &dyn Fn(&[bool; 5]) -> bool| ok.iter().filter(|p| f(p)).count() as u64;
    let counts = [
        count(&|p| p[1]),
        count(&|p| p[2]),
        count(&|p| p[3]),
        count(&|p| p[4]),
        count(&|p| p[1] || p[2] || p[3] || p[4]),
    ];
    let applies = [
        (0..n_seg).any(|j| contact.value(j)),
        max.iter().any(Option::is_some),
        min.iter().any(Option::is_some),
        band_max.iter().any(Option::is_some),
    ];
    (
        parts.len() as u64,
        parts.len() as u64 - ok.len() as u64,
        counts,
        applies,
    )
}

fn assert_part_file_matches_the_variants(dir: &Path) {
    let (n, failed, counts, applies) = recount(dir);
    let part = read_batch(&dir.join("part.parquet"));
    assert_eq!(part.num_rows(), 1);
    let count = |name: &str| part.column_by_name(name).unwrap().as_primitive::<UInt64Type>().value(0);
    assert_eq!((count("n_variants"), count("n_failed")), (n, failed));
    let names = ["p_part_loss", "p_part_over", "p_part_under", "p_part_band", "p_scrap"];
    let applies = [
        applies[0],
        applies[1],
        applies[2],
        applies[3],
        applies.iter().any(|&a| a),
    ];
    for ((name, k), applies) in names.iter().zip(counts).zip(applies) {
        let got = (
            optional_f64(&part, name, 0),
            optional_f64(&part, &format!("{name}_lo"), 0),
            optional_f64(&part, &format!("{name}_hi"), 0),
        );
        let want = if applies {
            share(k, n - failed)
        } else {
            (None, None, None)
        };
        assert_eq!(got, want, "{}: {name}", dir.display());
    }
}

#[test]
fn part_file_of_both_faucet_studies_matches_a_recount_of_the_variants() {
    let dir = tempfile::tempdir().unwrap();
    for study in ["basin-mixer.toml", "kitchen-spout.toml"] {
        let out = dir.path().join(study);
        let o = run_cli(&[
            "run",
            path_arg(&study_path(study)),
            "--variants",
            "300",
            "--backend",
            "cpu",
            "--out",
            path_arg(&out),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
        assert_part_file_matches_the_variants(&out);
        // The path's fn_min_limit holds on its contact segments only: an
        // air move has no force to keep up.
        let segments = read_batch(&out.join("segments.parquet"));
        let contact = segments.column_by_name("expect_contact").unwrap().as_boolean().clone();
        for j in 0..segments.num_rows() {
            let limit = optional_f64(&segments, "fn_min_limit", j);
            assert_eq!(
                limit.is_some(),
                contact.value(j),
                "{study}: segment {j}: fn_min_limit {limit:?}"
            );
        }
        let printed = String::from_utf8_lossy(&o.stdout);
        assert!(printed.contains("scrap (any of these)"), "{printed}");
    }
}
