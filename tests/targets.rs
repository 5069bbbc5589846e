//! Targets and verdicts (docs/model.md §10): the rule on hand-picked
//! intervals, the variant count that would decide, and the exit status and
//! verdict columns of real runs for pass, fail and undecided.

use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::Float64Type;
use arrow_array::Array;
use arrow_array::RecordBatch;

use grindmc::stats::verdict::{judge, variants_to_decide, Verdict};
use grindmc::stats::{wilson_interval, Z95};

use crate::common::{output_text, path_arg, read_batch, run_cli, study_path};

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
    let segments = read_batch(&out.join("segments.parquet"));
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
    let segments = read_batch(&out.join("segments.parquet"));
    assert_eq!(strings(&segments, "verdict_p_loss"), [Some("undecided".to_string())]);

    // The kitchen spout loses contact on its ramps in a fifth of the parts:
    // a 1 ppm target fails there, and so does a 1 % scrap target.
    let (code, stdout, out) = run(
        dir.path(),
        "kitchen-spout.toml",
        "segment_p_loss = 1e-6\nsegment_p_over = 0.9\npart_scrap = 0.01",
        "100",
    );
    assert_eq!(code, Some(6), "{stdout}");
    assert!(stdout.contains("program fails"), "{stdout}");
    assert!(stdout.contains("fail       part p_scrap"), "{stdout}");
    let segments = read_batch(&out.join("segments.parquet"));
    let contact = segments.column_by_name("expect_contact").unwrap().as_boolean().clone();
    for (j, v) in strings(&segments, "verdict_p_loss").iter().enumerate() {
        // Air moves have no p_loss target; contact segments fail or stay undecided.
        assert_eq!(v.is_some(), contact.value(j), "segment {j}: {v:?}");
        assert_ne!(v.as_deref(), Some("pass"), "segment {j}");
    }
    // p_over is judged on every segment with a force limit, air moves
    // included: their touch-down can press the casting onto the wheel.
    let limits = segments
        .column_by_name("fn_max_limit")
        .unwrap()
        .as_primitive::<Float64Type>()
        .clone();
    let over = strings(&segments, "verdict_p_over");
    assert!((0..over.len()).any(|j| !contact.value(j)), "the spout has air moves");
    for (j, v) in over.iter().enumerate() {
        assert_eq!(v.is_some(), limits.is_valid(j), "segment {j}: {v:?}");
    }
    let part = read_batch(&out.join("part.parquet"));
    assert_eq!(strings(&part, "verdict_scrap"), [Some("fail".to_string())]);
}

/// The sequential rule against the naive one by simulation: a true share
/// just above its target (5.2 % against 5 %), looked at after each of 50
/// batches of 100. Looking at the plain 95 % interval every time passes the
/// target wrongly in about 7 % of runs (a NumPy simulation of the same
/// set-up gives 7.1 %), far above the 2.5 % a single look allows; the
/// widened interval of `sequential_z(50)` stays at or below 2.5 %.
#[test]
fn the_sequential_rule_keeps_its_false_pass_rate_where_repeated_looks_do_not() {
    use grindmc::stats::verdict::{judge_counts, sequential_z};
    use rand::{Rng, SeedableRng};
    let (target, p, batch, looks, runs) = (0.05, 0.052, 100u64, 50u64, 4000);
    let false_pass_rate = |z: f64, seed: u64| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut passed = 0;
        for _ in 0..runs {
            let mut k = 0;
            for look in 1..=looks {
                k += (0..batch).filter(|_| rng.random::<f64>() < p).count() as u64;
                match judge_counts(k, look * batch, target, z) {
                    Some(Verdict::Pass) => {
                        passed += 1;
                        break;
                    }
                    Some(Verdict::Fail) => break,
                    _ => {}
                }
            }
        }
        passed as f64 / runs as f64
    };
    let naive = false_pass_rate(Z95, 1);
    let sequential = false_pass_rate(sequential_z(looks), 2);
    // The naive rate's standard error over 4000 runs is 0.004: 7 % is far
    // from 2.5 %, so this part shows the problem is real.
    assert!(naive > 0.045, "naive repeated looks: {naive}");
    assert!(sequential <= 0.025, "sequential rule: {sequential}");
    // z for 50 looks: Φ⁻¹(1 − 0.05/100) = 3.2905.
    assert!((sequential_z(50) - 3.2905).abs() < 1e-3);
    assert!((sequential_z(1) - Z95).abs() < 1e-5);
}

#[test]
fn until_decided_stops_once_every_target_is_decided() {
    let dir = tempfile::tempdir().unwrap();
    // No loss ever: with 20 looks z = 3.02, and the upper bound z²/(n + z²)
    // is below 20 % from n = 37 on: the first batch of 100 decides.
    let file = with_targets(dir.path(), "validation/case3-static.toml", "segment_p_loss = 0.2");
    let out = dir.path().join("decided");
    let args = |out: &Path, extra: &[&str]| {
        let mut a = vec![
            "run".to_string(),
            file.clone(),
            "--variants".into(),
            "2000".into(),
            "--batch-size".into(),
            "100".into(),
            "--backend".into(),
            "cpu".into(),
            "--out".into(),
            path_arg(out).to_string(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run = |a: Vec<String>| run_cli(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let o = run(args(&out, &["--until-decided"]));
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let text = output_text(&o);
    assert!(text.contains("stopped because --until-decided"), "{text}");
    let segments = read_batch(&out.join("segments.parquet"));
    let n = segments
        .column_by_name("n_variants")
        .unwrap()
        .as_primitive::<arrow_array::types::UInt64Type>()
        .value(0);
    assert_eq!(n, 100, "one batch decides");
    // Against 0.5 % with at most 500 variants (5 looks, z = 2.576) the rule
    // needs n ≥ z²/0.005 = 1327: never decided, every variant integrated,
    // and the final 95 % interval [0, 0.76 %] still straddles it: exit 7.
    let file2 = with_targets(dir.path(), "validation/case3-static.toml", "segment_p_loss = 0.005");
    let out2 = dir.path().join("undecided");
    let o = run_cli(&[
        "run",
        &file2,
        "--variants",
        "500",
        "--batch-size",
        "100",
        "--backend",
        "cpu",
        "--until-decided",
        "--out",
        path_arg(&out2),
    ]);
    assert_eq!(o.status.code(), Some(7), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("every requested variant was integrated"),
        "{}",
        output_text(&o)
    );
    // Without targets the flag is refused before anything runs.
    let plain = study_path("validation/case3-static.toml");
    let o = run_cli(&[
        "run",
        path_arg(&plain),
        "--until-decided",
        "--out",
        path_arg(&dir.path().join("none")),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("--until-decided needs targets"),
        "{}",
        output_text(&o)
    );
}

/// The one rule for verdicts and exit codes (docs/commands.md, "Exit
/// codes"): a shard computes and exits 0, saying the merge judges; the
/// merge judges and exits with the verdict; the re-run of a finished run
/// prints the same summary and verdict and exits with the same code; with
/// `--no-verdict-exit` every command that succeeded exits 0, its verdict
/// still printed.
#[test]
fn shards_exit_0_the_merge_and_a_rerun_exit_with_the_verdict() {
    let dir = tempfile::tempdir().unwrap();
    // The kitchen spout fails a 1 ppm p_loss target on every contact segment.
    let study = with_targets(dir.path(), "kitchen-spout.toml", "segment_p_loss = 1e-6");
    let cli = |args: &[&str]| {
        let o = run_cli(args);
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stdout).into_owned(),
            output_text(&o),
        )
    };
    let run = ["run", study.as_str(), "--variants", "60", "--backend", "cpu"];
    let shard = |k: usize| dir.path().join(format!("shard-{k}"));
    for k in 0..2 {
        let (code, stdout, all) =
            cli(&[&run[..], &["--shard", &format!("{k}/2"), "--out", path_arg(&shard(k))]].concat());
        assert_eq!(code, Some(0), "a shard exits 0 whatever its share says: {all}");
        assert!(stdout.contains("judged by grindmc merge over all 2 shards"), "{stdout}");
        assert!(!stdout.contains("program fails"), "a shard gives no verdict: {stdout}");
    }
    let merged = dir.path().join("merged");
    let (shard0, shard1) = (shard(0), shard(1));
    let merge = |extra: &[&str]| {
        let mut args = vec![
            "merge",
            "--force",
            path_arg(&merged),
            path_arg(&shard0),
            path_arg(&shard1),
        ];
        args.extend_from_slice(extra);
        cli(&args)
    };
    let (code, stdout, all) = merge(&[]);
    assert_eq!(code, Some(6), "the merge judges: {all}");
    assert!(stdout.contains("program fails"), "{stdout}");
    let (code, stdout, all) = merge(&["--no-verdict-exit"]);
    assert_eq!(code, Some(0), "--no-verdict-exit: {all}");
    assert!(
        stdout.contains("program fails"),
        "the verdict is still printed: {stdout}"
    );

    // A whole run, then its identical re-run over the finished results.
    let whole = dir.path().join("whole");
    let run_whole = |extra: &[&str]| cli(&[&run[..], &["--out", path_arg(&whole)], extra].concat());
    let (first_code, first, all) = run_whole(&[]);
    assert_eq!(first_code, Some(6), "{all}");
    let (code, again, all) = run_whole(&[]);
    assert!(again.contains("already complete"), "{all}");
    assert_eq!(code, first_code, "the re-run exits as the first run did: {all}");
    let verdict = |text: &str| text.lines().find(|l| l.starts_with("targets")).map(str::to_string);
    assert!(verdict(&first).is_some(), "{first}");
    assert_eq!(verdict(&again), verdict(&first), "the re-run prints the same verdict");
    let table = |text: &str| {
        text.lines()
            .filter(|l| l.contains("entry"))
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    assert_eq!(table(&again), table(&first), "and the same table");
    let (code, _, all) = run_whole(&["--no-verdict-exit"]);
    assert_eq!(code, Some(0), "{all}");
}

/// `studies/kitchen-spout-release.toml` is the kitchen spout with the
/// plant's targets: the same study in every key but its name, description
/// and `[targets]`, so that a change to one file cannot leave the other
/// behind unnoticed.
#[test]
fn the_released_kitchen_spout_is_the_kitchen_spout_with_targets() {
    let read = |name: &str| -> toml::Table {
        let text = std::fs::read_to_string(study_path(name)).unwrap();
        text.parse().unwrap()
    };
    let (mut plain, mut released) = (read("kitchen-spout.toml"), read("kitchen-spout-release.toml"));
    assert!(plain.get("targets").is_none(), "kitchen-spout.toml has no targets");
    let targets = released
        .remove("targets")
        .expect("kitchen-spout-release.toml has [targets]");
    assert_eq!(targets.as_table().map(|t| t.len()), Some(3), "{targets}");
    for study in [&mut plain, &mut released] {
        let table = study.get_mut("study").and_then(|s| s.as_table_mut()).unwrap();
        assert!(table.remove("name").is_some() && table.remove("description").is_some());
    }
    assert_eq!(
        plain, released,
        "the two files differ beyond name, description and [targets]"
    );
}
