//! Targets and verdicts (docs/model.md §10): the rule on hand-picked
//! intervals, the variant count that would decide, and the exit status and
//! verdict columns of real runs for pass, fail and undecided.

use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use grindmc::stats::verdict::{judge, variants_to_decide, Verdict};
use grindmc::stats::{wilson_interval, Z95};

use crate::common::{output_text, path_arg, run_cli, study_path};

#[test]
fn a_target_passes_at_or_above_the_upper_bound_and_fails_below_the_lower() {
    let j = |lo: f64, hi: f64, t: f64| judge(Some(lo), Some(hi), Some(t));
    assert_eq!(j(0.01, 0.05, 0.05), Some(Verdict::Pass));
    assert_eq!(j(0.01, 0.05, 0.2), Some(Verdict::Pass));
    assert_eq!(j(0.01, 0.05, 0.049), Some(Verdict::Undecided));
    assert_eq!(j(0.01, 0.05, 0.01), Some(Verdict::Undecided));
    assert_eq!(j(0.01, 0.05, 0.0099), Some(Verdict::Fail));
    assert_eq!(judge(Some(0.0), Some(0.1), None), None);
    assert_eq!(judge(None, None, Some(0.1)), None);
    // The worst verdict decides the exit status: fail over undecided over pass.
    assert!(Verdict::Fail > Verdict::Undecided && Verdict::Undecided > Verdict::Pass);
}

#[test]
fn the_count_that_would_decide_follows_the_wilson_bound() {
    // No loss in n variants: the Wilson upper bound is z²/(n + z²), at most
    // the target t from n = z²(1/t − 1) on: 380.3 for t = 1 %.
    let m = variants_to_decide(0.0, 40, 0.01).expect("decidable");
    let needed = Z95 * Z95 * (1.0 / 0.01 - 1.0);
    assert!(
        (needed.ceil() as u64..=(1.06 * needed) as u64 + 1).contains(&m),
        "{m} vs {needed}"
    );
    // 4 % observed against 5 %: at the count given the interval lies under
    // the target, at a tenth fewer it did not yet.
    let m = variants_to_decide(0.04, 400, 0.05).expect("decidable");
    let hi_at = |n: u64| wilson_interval((0.04 * n as f64).round() as u64, n, Z95).unwrap().1;
    assert!(hi_at(m) <= 0.05, "{m}: {}", hi_at(m));
    assert!(hi_at(m * 9 / 10) > 0.05, "{m}: decided already at {}", m * 9 / 10);
    // 20 % observed against 10 %: at the count given the lower bound has
    // risen above the target, at a tenth fewer it had not.
    let m = variants_to_decide(0.2, 40, 0.1).expect("decidable");
    let lo_at = |n: u64| wilson_interval((0.2 * n as f64).round() as u64, n, Z95).unwrap().0;
    assert!(lo_at(m) > 0.1, "{m}: {}", lo_at(m));
    assert!(lo_at(m * 9 / 10) <= 0.1, "{m}: decided already at {}", m * 9 / 10);
    // A share on its target is never decided.
    assert_eq!(variants_to_decide(0.05, 400, 0.05), None);
}

fn with_targets(dir: &Path, study: &str, targets: &str) -> String {
    let text = std::fs::read_to_string(study_path(study)).expect("study");
    let file = dir.join("targets.toml");
    std::fs::write(&file, format!("{text}\n[targets]\n{targets}\n")).expect("write");
    file.to_string_lossy().into_owned()
}

fn read(path: &Path) -> RecordBatch {
    let file = std::fs::File::open(path).expect("file");
    let reader = ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let batches: Vec<RecordBatch> = reader.map(|b| b.unwrap()).collect();
    arrow_select::concat::concat_batches(&batches[0].schema(), &batches).unwrap()
}

fn strings(batch: &RecordBatch, name: &str) -> Vec<Option<String>> {
    let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
    c.as_string::<i32>().iter().map(|v| v.map(str::to_string)).collect()
}

/// Runs `study` with `targets` and returns the exit code, stdout and the folder.
fn run(dir: &Path, study: &str, targets: &str, variants: &str) -> (Option<i32>, String, std::path::PathBuf) {
    let file = with_targets(dir, study, targets);
    let out = dir.join("out");
    let o = run_cli(&[
        "run",
        &file,
        "--variants",
        variants,
        "--backend",
        "cpu",
        "--force",
        "--out",
        path_arg(&out),
    ]);
    assert!(
        out.join("results.sha256").exists(),
        "results written: {}",
        output_text(&o)
    );
    (o.status.code(), String::from_utf8_lossy(&o.stdout).into_owned(), out)
}

#[test]
fn demonstrated_targets_exit_0_undecided_7_and_failed_6() {
    let dir = tempfile::tempdir().unwrap();
    // The static case never loses contact: with 20 variants the Wilson upper
    // bound of p_loss = 0 is z²/(20 + z²) = 0.161.
    let (code, stdout, out) = run(dir.path(), "validation/case3-static.toml", "segment_p_loss = 0.2", "20");
    assert_eq!(code, Some(0), "{stdout}");
    assert!(stdout.contains("program meets all 1 targets"), "{stdout}");
    let segments = read(&out.join("segments.parquet"));
    assert_eq!(strings(&segments, "verdict_p_loss"), [Some("pass".to_string())]);
    assert_eq!(strings(&segments, "verdict_p_over"), [None]);

    // Against 5 % the same run is undecided: about z²(1/0.05 − 1) = 73
    // variants would demonstrate it.
    let (code, stdout, out) = run(
        dir.path(),
        "validation/case3-static.toml",
        "segment_p_loss = 0.05",
        "20",
    );
    assert_eq!(code, Some(7), "{stdout}");
    assert!(
        stdout.contains("undecided: 1 of 1 targets need more variants"),
        "{stdout}"
    );
    let about: u64 = stdout
        .split("about ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("a variant count in {stdout}"));
    assert!((73..=78).contains(&about), "{about}");
    let segments = read(&out.join("segments.parquet"));
    assert_eq!(strings(&segments, "verdict_p_loss"), [Some("undecided".to_string())]);

    // The kitchen spout loses contact on its ramps in a fifth of the parts:
    // a 1 ppm target fails there, and so does a 1 % scrap target.
    let (code, stdout, out) = run(
        dir.path(),
        "kitchen-spout.toml",
        "segment_p_loss = 1e-6\npart_scrap = 0.01",
        "100",
    );
    assert_eq!(code, Some(6), "{stdout}");
    assert!(stdout.contains("program fails"), "{stdout}");
    assert!(stdout.contains("fail       part p_scrap"), "{stdout}");
    let segments = read(&out.join("segments.parquet"));
    let contact = segments.column_by_name("expect_contact").unwrap().as_boolean().clone();
    for (j, v) in strings(&segments, "verdict_p_loss").iter().enumerate() {
        // Air moves have no p_loss target; contact segments fail or stay undecided.
        assert_eq!(v.is_some(), contact.value(j), "segment {j}: {v:?}");
        assert_ne!(v.as_deref(), Some("pass"), "segment {j}");
    }
    let part = read(&out.join("part.parquet"));
    assert_eq!(strings(&part, "verdict_scrap"), [Some("fail".to_string())]);
}
