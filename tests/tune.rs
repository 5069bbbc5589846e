//! `grindmc tune`: common random numbers, a tuned program that its
//! verification run (another seed) confirms, a tuned study file that
//! differs only in its infeed values, and an infeasible segment whose
//! reported casting tolerance makes it feasible when applied.

use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt32Type};
use arrow_array::RecordBatch;

use grindmc::app::simulate;
use grindmc::app::tune::{candidate_infeed, evaluate_candidate};
use grindmc::engine::cpu::CpuEngine;
use grindmc::study::Study;

use crate::common::{output_text, path_arg, read_batch, run_cli};

/// A short path (approach, ramp, face) on the default study's machine:
/// small enough that a tune takes seconds. `CASTING` is replaced by the
/// casting marginal.
const SMALL: &str = r#"
[study]
name = "tune-small"
seed = 7
variants = 200

[solver]
time_step = 2.0e-4        # s
warmup = 0.1              # s
max_displacement = 0.01

[robot]
m1 = 60.0
m2 = 20.0
k1 = { dist = "truncated_normal", mean = 1.2e6, sd = 0.1e6, min = 0.9e6, max = 1.5e6 }
k2 = 8.0e5
d1 = 900.0
d2 = 500.0

[machine]
ms = 8.0
ks = 3.0e5
ds = 600.0
kt = { dist = "truncated_normal", mean = 1.2e5, sd = 1.2e4, min = 0.85e5, max = 1.55e5 }
dt = 120.0
s0 = 60.0
eccentricity = { dist = "uniform", min = 1.0e-5, max = 6.0e-5 }
mu = 0.4

[path]
theta1 = 80.0
theta2 = -10.0
wheel_speed = 31.8
fn_max_limit = 120.0      # N
fn_min_limit = 5.0        # N

[[path.segment]]
name = "approach"
duration = 0.04
delta_start = -0.5e-3     # m; clear of the wheel
delta_end = 0.5e-3
alpha = 15.0
expect_contact = false

[[path.segment]]
name = "ramp"
duration = 0.06
delta_start = 0.5e-3
delta_end = 0.9e-3        # m; the face's infeed
alpha = 15.0

[[path.segment]]
name = "face"
duration = 0.1
delta_start = 0.9e-3      # m; planned infeed
alpha = 15.0

[tolerances]
placement = { dist = "truncated_normal", mean = 0.0, sd = 5.0e-5, min = -1.5e-4, max = 1.5e-4 }

[tolerances.casting]
marginal = CASTING
correlation = 0.6

[targets]
segment_p_loss = 0.05
segment_p_over = 0.05
segment_p_under = 0.05
"#;

/// Casting marginal with standard deviation `sd` m and limits ±3 sd.
fn casting(sd: f64) -> String {
    format!(
        "{{ dist = \"truncated_normal\", mean = 0.0, sd = {sd:e}, min = {:e}, max = {:e} }}",
        -3.0 * sd,
        3.0 * sd
    )
}

fn write_study(dir: &Path, name: &str, sd: f64) -> PathBuf {
    let file = dir.join(name);
    std::fs::write(&file, SMALL.replace("CASTING", &casting(sd))).expect("write study");
    file
}

fn tune(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    tune_within(file, out, "0.4e-3", extra)
}

/// [`tune`] with the search range `--max-shift max_shift`.
fn tune_within(file: &Path, out: &Path, max_shift: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "tune",
        path_arg(file),
        "--variants",
        "400",
        "--resolution",
        "5e-6",
        "--max-shift",
        max_shift,
        "--backend",
        "cpu",
        "--out",
        path_arg(out),
    ];
    args.extend_from_slice(extra);
    run_cli(&args)
}

/// `grindmc run FILE` with `variants` variants of `seed` on the CPU into `out`.
fn run_seeded(file: &Path, variants: &str, seed: &str, out: &Path) -> std::process::Output {
    run_cli(&[
        "run",
        path_arg(file),
        "--variants",
        variants,
        "--seed",
        seed,
        "--backend",
        "cpu",
        "--out",
        path_arg(out),
    ])
}

fn strings(batch: &RecordBatch, name: &str) -> Vec<Option<String>> {
    let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
    c.as_string::<i32>().iter().map(|v| v.map(str::to_string)).collect()
}

fn numbers(batch: &RecordBatch, name: &str) -> Vec<Option<f64>> {
    let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
    c.as_primitive::<Float64Type>().iter().collect()
}

fn flags(batch: &RecordBatch, name: &str) -> Vec<Option<bool>> {
    let c = batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}"));
    c.as_boolean().iter().collect()
}

#[test]
fn a_candidate_is_evaluated_on_the_same_variants_every_time() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = write_study(dir.path(), "s.toml", 1.0e-4);
    let study = Study::load(&file).expect("study");
    let engine = CpuEngine::default();
    let steps = [0, 30, -12];
    let first = evaluate_candidate(&study, &engine, 5, 150, &steps, 5e-6).expect("evaluate");
    let again = evaluate_candidate(&study, &engine, 5, 150, &steps, 5e-6).expect("evaluate");
    assert_eq!(first.0, again.0);
    assert_eq!(first.1, again.1);
    // It is a plain run of the shifted program with the same seed: the same
    // variants, only the infeed changed.
    let infeed = candidate_infeed(&study, &steps, 5e-6).expect("infeed");
    // The ramp: its start +150 µm (its own), its end -60 µm (the face's).
    assert_eq!(infeed[1], (0.65e-3, 0.84e-3));
    let mut shifted = study.clone();
    for (seg, &(a, b)) in shifted.segments.iter_mut().zip(&infeed) {
        seg.delta_start = grindmc::study::Param::Fixed(a);
        seg.delta_end = grindmc::study::Param::Fixed(b);
    }
    let plain = simulate(&shifted, &engine, 5, 150, false).expect("run");
    assert_eq!(first.0, plain.stats);
    // Another candidate on the same variants differs.
    let other = evaluate_candidate(&study, &engine, 5, 150, &[0, 30, 40], 5e-6).expect("evaluate");
    assert_ne!(first.0[2].fn_max, other.0[2].fn_max);
}

#[test]
fn a_tuned_program_passes_its_verification_run_and_its_file_changes_only_the_infeed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = write_study(dir.path(), "narrow.toml", 1.0e-4);
    let out = dir.path().join("out");
    let tuned_file = dir.path().join("tuned.toml");
    let o = tune(
        &file,
        &out,
        &[
            "--write-study",
            path_arg(&tuned_file),
            "--verify-seed",
            "99",
            "--verify-variants",
            "400",
        ],
    );
    let text = output_text(&o);
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(text.contains("TUNED PROGRAM MEETS TARGETS"), "{text}");
    let batch = read_batch(&out.join("tune.parquet"));
    let tuned = flags(&batch, "tuned");
    assert_eq!(tuned, [Some(false), Some(true), Some(true)]);
    assert_eq!(flags(&batch, "feasible"), [None, Some(true), Some(true)]);
    let verdicts = strings(&batch, "verify_verdict");
    assert_eq!(&verdicts[1..], [Some("pass".to_string()), Some("pass".to_string())]);

    // The verification run is an ordinary run of the written study with the
    // verification seed: `grindmc run` on it gives the same shares.
    let run_out = dir.path().join("verify");
    let r = run_seeded(&tuned_file, "400", "99", &run_out);
    assert!(
        matches!(r.status.code(), Some(0) | Some(6) | Some(7)),
        "{}",
        output_text(&r)
    );
    let seg = read_batch(&run_out.join("segments.parquet"));
    let run_p_loss = numbers(&seg, "p_loss");
    let verify_p_loss = numbers(&batch, "verify_p_loss");
    assert_eq!(run_p_loss, verify_p_loss);
    assert_eq!(numbers(&seg, "p_over_hi"), numbers(&batch, "verify_p_over_hi"));
    let run_verdicts = strings(&seg, "verdict_p_loss");
    assert_eq!(&run_verdicts[1..], [Some("pass".to_string()), Some("pass".to_string())]);

    // The file differs from the original only in infeed values, each with
    // a comment that gives the value it had.
    let before = std::fs::read_to_string(&file).expect("original");
    let after = std::fs::read_to_string(&tuned_file).expect("tuned");
    assert_eq!(std::fs::read_to_string(out.join("tuned.toml")).expect("copy"), after);
    let (b, a): (Vec<&str>, Vec<&str>) = (before.lines().collect(), after.lines().collect());
    assert_eq!(b.len(), a.len(), "{after}");
    let mut changed = 0;
    for (x, y) in b.iter().zip(&a) {
        if x == y {
            continue;
        }
        changed += 1;
        let key = x.split('=').next().unwrap().trim();
        assert!(key == "delta_start" || key == "delta_end", "changed line {x:?} → {y:?}");
        assert_eq!(y.split('=').next().unwrap().trim(), key);
        let old = x.split('=').nth(1).unwrap().split('#').next().unwrap().trim();
        assert!(y.contains(&format!("tuned by grindmc tune; was {old}")), "{y}");
        if let Some(comment) = x.split_once('#').map(|c| c.1) {
            assert!(y.contains(comment.trim()), "{x:?} lost its comment: {y:?}");
        }
    }
    assert!(changed >= 2, "{after}");
    // The report draws each tuned segment's search.
    let r = run_cli(&["report", path_arg(&out)]);
    assert_eq!(r.status.code(), Some(0), "{}", output_text(&r));
    let html = std::fs::read_to_string(out.join("report.html")).expect("report");
    for id in ["id=\"tune\"", "id=\"tune-1\"", "id=\"tune-2\""] {
        assert!(html.contains(id), "{id} missing from the report");
    }
    assert!(html.contains("The tuned program meets its targets"));
    assert!(!html.contains("id=\"tune-0\""), "the air move has no search to draw");

    // It loads, and its infeed is the one tune.parquet reports.
    let reread = Study::load(&tuned_file).expect("the tuned study loads");
    let starts = numbers(&batch, "delta_start");
    for (j, s) in reread.segments.iter().enumerate() {
        assert_eq!(s.delta_start, grindmc::study::Param::Fixed(starts[j].unwrap()));
    }
}

#[test]
fn an_infeasible_segment_is_made_feasible_by_the_casting_tolerance_it_reports() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sd = 3.0e-4;
    let file = write_study(dir.path(), "wide.toml", sd);
    let out = dir.path().join("out");
    let o = tune(&file, &out, &["--spread", "casting", "--max-rounds", "2"]);
    let text = output_text(&o);
    assert_eq!(o.status.code(), Some(6), "{text}");
    assert!(text.contains("no infeed meets its targets"), "{text}");
    let batch = read_batch(&out.join("tune.parquet"));
    let feasible = flags(&batch, "feasible");
    let scales = numbers(&batch, "needed_casting_scale");
    let infeasible: Vec<usize> = (0..feasible.len()).filter(|&j| feasible[j] == Some(false)).collect();
    assert!(!infeasible.is_empty(), "{text}");
    let grades = batch
        .column_by_name("needed_casting_dctg")
        .expect("dctg")
        .as_primitive::<UInt32Type>()
        .clone();
    for &j in &infeasible {
        let f = scales[j].unwrap_or_else(|| panic!("segment {j}: no needed scale\n{text}"));
        assert!(f > 0.0 && f < 1.0, "{f}");
        // ±3·sd·f total range against ISO 8062-3 (63-100 mm): the grade's
        // tolerance fits inside it, the next grade's does not.
        let total_mm = 6.0 * sd * f * 1e3;
        let table = [0.14, 0.2, 0.28, 0.4, 0.56, 0.78, 1.1, 1.6, 2.2, 3.2];
        let g = grades.value(j) as usize;
        assert!(
            table[g - 1] <= total_mm && total_mm < table[g],
            "{total_mm} mm, DCTG {g}"
        );
    }
    let r = run_cli(&["report", path_arg(&out)]);
    assert_eq!(r.status.code(), Some(0), "{}", output_text(&r));
    let html = std::fs::read_to_string(out.join("report.html")).expect("report");
    assert!(html.contains("Tolerances that would make an infeasible segment feasible"));
    assert!(html.contains("does not meet its targets"));

    // The factor holds with the other segments' infeed as tuned: apply it to
    // the casting marginal of the tuned study and search that segment again
    // on the same variants: it is feasible. (That it is the largest such
    // factor is the bisection's, tested on known functions in
    // src/app/tune/search.rs; here a wider spread could find a shift beyond
    // the first search's range around the tuned infeed.)
    let tuned_text = std::fs::read_to_string(out.join("tuned.toml")).expect("tuned study");
    assert!(tuned_text.contains(&casting(sd)));
    for &j in &infeasible {
        let f = scales[j].unwrap();
        let name = strings(&batch, "segment_name")[j].clone().unwrap();
        let narrowed = dir.path().join(format!("narrowed-{j}.toml"));
        std::fs::write(&narrowed, tuned_text.replace(&casting(sd), &casting(sd * f))).unwrap();
        let again_out = dir.path().join(format!("again-{j}"));
        let again = tune(&narrowed, &again_out, &["--no-tolerances", "--segment", &name]);
        let again_feasible = flags(&read_batch(&again_out.join("tune.parquet")), "feasible");
        assert_eq!(
            again_feasible[j],
            Some(true),
            "segment {j} at factor {f}\n{}",
            output_text(&again)
        );
    }
}

#[test]
fn tune_refuses_what_it_cannot_tune() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = write_study(dir.path(), "s.toml", 1.0e-4);
    let out = dir.path().join("out");
    // Writing over the study being tuned.
    let o = tune(&file, &out, &["--write-study", path_arg(&file)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        output_text(&o).contains("that is the study being tuned"),
        "{}",
        output_text(&o)
    );
    // No targets on the over-force side.
    let one_sided = dir.path().join("one.toml");
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("segment_p_over = 0.05\n", "");
    std::fs::write(&one_sided, text).unwrap();
    let o = tune(&one_sided, &out, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(output_text(&o).contains("no segment to tune"), "{}", output_text(&o));
    // An unknown segment name.
    let o = tune(&file, &out, &["--segment", "nose"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(output_text(&o).contains("--segment nose"), "{}", output_text(&o));
    // The search's and the verification's options with --belt-life, which
    // uses none of them: refused, not ignored.
    let belt = crate::common::study_path("basin-mixer.toml");
    for option in [
        &["--verify-variants", "10"][..],
        &["--verify-estimator", "importance"],
        &["--max-shift", "1e-4"],
        &["--segment", "front-face"],
    ] {
        let mut args = vec!["tune", path_arg(&belt), "--belt-life", "--out", path_arg(&out)];
        args.extend_from_slice(option);
        let o = run_cli(&args);
        assert_eq!(o.status.code(), Some(2), "{option:?}: {}", output_text(&o));
        assert!(
            output_text(&o).contains(&format!("'--belt-life' cannot be used with '{}", option[0])),
            "{}",
            output_text(&o)
        );
    }
    assert!(!out.join("belt_life.parquet").exists());
}

#[test]
fn the_gpu_engine_tunes_the_same_program_as_the_cpu_engine() {
    let Some(gpu) = crate::gpu_support::engine("tune on the GPU") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let study = Study::load(&write_study(dir.path(), "s.toml", 1.0e-4)).expect("study");
    let options = grindmc::app::tune::TuneOptions {
        variants: 300,
        seed: 3,
        verify_seed: 4,
        verify_variants: 300,
        verify_estimator: grindmc::study::Estimator::Mc,
        segments: Vec::new(),
        max_shift: 0.4e-3,
        resolution: 5e-6,
        max_rounds: 3,
        spreads: Vec::new(),
    };
    let cpu = grindmc::app::tune::tune(&study, &CpuEngine::default(), options.clone()).expect("cpu");
    let on_gpu = grindmc::app::tune::tune(&study, &gpu, options).expect("gpu");
    // The f32 engine agrees with the f64 one to about 1e-5 in the forces: a
    // variant next to a threshold may count differently, so a window edge
    // may move by a grid step or two; the verdicts are the same.
    for (c, g) in cpu.segments.iter().zip(&on_gpu.segments) {
        assert_eq!(c.feasible, g.feasible, "segment {}", c.segment);
        assert!(
            (c.shift - g.shift).abs() <= 2.0 * 5e-6 + 1e-12,
            "segment {}: {} vs {}",
            c.segment,
            c.shift,
            g.shift
        );
        assert_eq!(c.verify_verdict, g.verify_verdict, "segment {}", c.segment);
    }
    assert_eq!(cpu.meets_targets(), on_gpu.meets_targets());
}

/// The approach straight onto the face of [`SMALL`], the face needing a
/// deeper infeed (`fn_min_limit` 40 N) than the touch-down can take: the
/// approach's own `fn_max_limit` of 100 N against the path's 200 N.
fn touch_down_study(dir: &Path, name: &str, approach_limit: bool) -> PathBuf {
    let text = SMALL.replace("CASTING", &casting(1.0e-4));
    let (ramp, face) = (
        text.find("[[path.segment]]\nname = \"ramp\"").expect("ramp"),
        text.find("[[path.segment]]\nname = \"face\"").expect("face"),
    );
    let limit = if approach_limit {
        "\nfn_max_limit = 100.0      # N; the touch-down"
    } else {
        ""
    };
    let text = format!("{}{}", &text[..ramp], &text[face..])
        .replace(
            "delta_end = 0.5e-3\nalpha = 15.0\nexpect_contact = false",
            &format!("delta_end = 0.9e-3\nalpha = 15.0\nexpect_contact = false{limit}"),
        )
        .replace("fn_max_limit = 120.0      # N", "fn_max_limit = 200.0      # N")
        .replace("fn_min_limit = 5.0        # N", "fn_min_limit = 40.0       # N");
    let file = dir.join(name);
    std::fs::write(&file, text).expect("write study");
    file
}

#[test]
fn a_shift_that_over_presses_the_touch_down_is_not_chosen() {
    let dir = tempfile::tempdir().expect("tempdir");
    let limited = touch_down_study(dir.path(), "limited.toml", true);
    let free = touch_down_study(dir.path(), "free.toml", false);
    let out = dir.path().join("limited");
    let o = tune(&limited, &out, &["--verify-seed", "8", "--verify-variants", "2000"]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    let a = read_batch(&out.join("tune.parquet"));
    // The air move's p_over is a target ([targets] segment_p_over), judged
    // in the search of the face whose shift moves its end, and verified.
    assert_eq!(numbers(&a, "target_p_over")[0], Some(0.05));
    assert_eq!(
        numbers(&a, "target_p_loss")[0],
        None,
        "an air move loses contact by design"
    );
    assert_eq!(strings(&a, "window_hi_set_by")[1].as_deref(), Some("approach p_over"));
    assert_eq!(strings(&a, "window_lo_set_by")[1].as_deref(), Some("face p_under"));
    assert_eq!(strings(&a, "verify_verdict")[0].as_deref(), Some("pass"));
    let hi = numbers(&a, "delta_shift_hi")[1].expect("a window");
    let chosen = numbers(&a, "delta_shift")[1].expect("a shift");
    assert!(chosen <= hi + 1e-12, "{chosen} > {hi}");
    let r = run_cli(&["report", path_arg(&out)]);
    assert_eq!(r.status.code(), Some(0), "{}", output_text(&r));
    let html = std::fs::read_to_string(out.join("report.html")).expect("report");
    assert!(
        html.contains(
            "Segment 1 'face': its lower edge is set by face p_under; its upper edge is set by approach p_over."
        ),
        "the report says what sets the window"
    );

    // Without the touch-down's limit the face alone has a window open
    // upwards, and its choice does not move with the search's bound ...
    let shifts: Vec<f64> = ["0.4e-3", "1e-3"]
        .iter()
        .map(|max| {
            let out = dir.path().join(format!("free-{max}"));
            let o = tune_within(&free, &out, max, &["--verify-variants", "400"]);
            assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
            assert!(output_text(&o).contains("the window reaches the end of --max-shift"));
            let b = read_batch(&out.join("tune.parquet"));
            assert_eq!(flags(&b, "window_hi_open")[1], Some(true));
            assert_eq!(flags(&b, "window_lo_open")[1], Some(false));
            let r = run_cli(&["report", path_arg(&out)]);
            assert_eq!(r.status.code(), Some(0), "{}", output_text(&r));
            let html = std::fs::read_to_string(out.join("report.html")).expect("report");
            assert!(
                html.contains("its upper edge is the end of the search range"),
                "the report says the window is open"
            );
            assert!(html.contains("≥ +"), "the window's open edge is marked");
            numbers(&b, "delta_shift")[1].unwrap()
        })
        .collect();
    assert_eq!(shifts[0], shifts[1], "the choice depends on --max-shift");
    // ... and lies above the limited window: that program over-presses the
    // touch-down, as its run with the approach's limit shows.
    assert!(shifts[0] > hi, "{} vs {hi}", shifts[0]);
    let tuned_free = std::fs::read_to_string(dir.path().join("free-0.4e-3/tuned.toml")).unwrap();
    let judged = dir.path().join("free-judged.toml");
    std::fs::write(
        &judged,
        tuned_free.replacen(
            "expect_contact = false",
            "expect_contact = false\nfn_max_limit = 100.0",
            1,
        ),
    )
    .unwrap();
    let run_out = dir.path().join("free-run");
    let r = run_seeded(&judged, "2000", "8", &run_out);
    assert_eq!(r.status.code(), Some(6), "{}", output_text(&r));
    let seg = read_batch(&run_out.join("segments.parquet"));
    assert_eq!(strings(&seg, "verdict_p_over")[0].as_deref(), Some("fail"));
}

/// The part's scrap target as a constraint: after the segments' searches a
/// pass moves shifts inside their windows to the part's least scrap when
/// the target is not demonstrated on the search's variants, and never
/// when it is. The scrap before and after is recomputed here from the
/// candidates' whole-path statistics.
#[test]
fn the_part_scrap_target_moves_shifts_inside_their_windows_only_when_needed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = write_study(dir.path(), "s.toml", 1.0e-4);
    let options = grindmc::app::tune::TuneOptions {
        variants: 400,
        seed: 7,
        verify_seed: 8,
        verify_variants: 400,
        verify_estimator: grindmc::study::Estimator::Mc,
        segments: Vec::new(),
        max_shift: 0.4e-3,
        resolution: 5e-6,
        max_rounds: 4,
        spreads: Vec::new(),
    };
    let engine = CpuEngine::default();
    let with_target = |t: f64| {
        let mut study = Study::load(&file).expect("study");
        study.part_scrap_target = Some(t);
        let outcome = grindmc::app::tune::tune(&study, &engine, options.clone()).expect("tune");
        (study, outcome)
    };
    let steps_of = |o: &grindmc::app::tune::TuneOutcome| -> Vec<i64> {
        o.segments.iter().map(|s| (s.shift / 5e-6).round() as i64).collect()
    };
    // 5 %: demonstrated by the segments' choices, nothing moves.
    let (_, easy) = with_target(0.05);
    assert_eq!(easy.part_pass, None);
    // 1.5 %: not demonstrable with 400 variants at all (√(400·0.015/0.985)
    // = 2.47 < z = 2.50), so the pass runs and lowers the scrap it can.
    let (study, hard) = with_target(0.015);
    let pass = hard.part_pass.clone().expect("the part's pass ran");
    assert!(!pass.resolvable && !pass.met);
    let scrap = |steps: &[i64]| {
        let (_, part) = evaluate_candidate(&study, &engine, 7, 400, steps, 5e-6).expect("candidate");
        part.p_scrap.expect("a scrap share")
    };
    let after = steps_of(&hard);
    let mut before = after.clone();
    for &(j, from, _) in &pass.moved {
        before[j] = (from / 5e-6).round() as i64;
    }
    assert!((scrap(&before) - pass.before).abs() < 1e-12);
    assert!((scrap(&after) - pass.after).abs() < 1e-12);
    assert!(pass.after < pass.before, "{pass:?}");
    for &(j, _, to) in &pass.moved {
        let (lo, hi) = hard.segments[j].window.expect("a tuned segment's window");
        assert!(
            lo - 1e-12 <= to && to <= hi + 1e-12,
            "segment {j}: {to} outside {lo} … {hi}"
        );
    }
    assert_eq!(easy.segments.len(), hard.segments.len());
}

/// The known answer of issue 35: the static case of the worked example of
/// docs/model.md §12 (`studies/validation/case3-static.toml`: linear cover,
/// no eccentricity, no harmonics, no pretension), whose static normal force
/// is linear in the infeed, `Fn = K·(δ + s + c)` with `K = 19.1422 N /
/// 0.3 mm` (§12, which `known_answers::case3_static_equilibrium_holds`
/// checks), and one Gaussian offset `c ~ N(0, σ²)` (the placement, which
/// moves every casting node alike). Then `p_under(s) = Φ((Fmin/K − δ −
/// s)/σ)` and `p_over(s) = Φ((δ + s − Fmax/K)/σ)`. The hold is shortened
/// and its step coarsened (the static state does not depend on them), and
/// the force window, the offset and the targets added.
fn closed_form_study() -> String {
    use toml_edit::value;
    let text = std::fs::read_to_string(crate::common::study_path("validation/case3-static.toml")).unwrap();
    let mut doc: toml_edit::DocumentMut = text.parse().expect("the static case parses");
    doc["study"]["name"] = value("closed-form-tune");
    doc["study"]["seed"] = value(5);
    doc["solver"]["time_step"] = value(2.0e-4);
    doc["solver"]["warmup"] = value(0.2);
    doc["path"]["fn_min_limit"] = value(3.0);
    doc["path"]["fn_max_limit"] = value(38.2);
    doc["path"]["segment"][0]["duration"] = value(0.1);
    let added = r#"
[tolerances]
placement = { dist = "normal", mean = 0.0, sd = 1.0e-4 }

[targets]
segment_p_under = 0.05
segment_p_over = 0.01
"#;
    format!("{doc}{added}")
}

/// The search's window edges and its choice on [`closed_form_study`] against the
/// closed form. An edge is the shift where the share's score margin
/// `(t − p̂)·√n/√(t(1 − t))` reaches the search's z (Bonferroni over the
/// two edges: Φ⁻¹(1 − 0.025/2)), so where `p(s) = t − z·√(t(1 − t)/n)`;
/// the choice is the shift where the two sides' margins are equal (the
/// largest smallest margin). Tolerances: the edge's and the choice's
/// Monte Carlo scatter (the empirical quantile of `c` at the share `p`
/// has the standard deviation `σ·√(p(1 − p)/n)/φ(Φ⁻¹(p))`), four of it,
/// plus the search's grid.
#[test]
fn the_window_and_the_choice_of_a_linear_static_segment_follow_from_the_normal_quantiles() {
    use statrs::distribution::{Continuous, ContinuousCDF, Normal};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("closed-form.toml");
    std::fs::write(&file, closed_form_study()).unwrap();
    let out = dir.path().join("out");
    let o = run_cli(&[
        "tune",
        path_arg(&file),
        "--variants",
        "2000",
        "--resolution",
        "2e-6",
        "--max-shift",
        "0.4e-3",
        "--backend",
        "cpu",
        "--out",
        path_arg(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));

    let normal = Normal::new(0.0, 1.0).unwrap();
    let (k, sigma, delta, n) = (19.1422 / 3.0e-4, 1.0e-4, 3.0e-4, 2000.0);
    let (f_min, f_max, t_under, t_over) = (3.0, 38.2, 0.05, 0.01);
    let z = normal.inverse_cdf(1.0 - 0.025 / 2.0);
    let critical = |t: f64| t - z * (t * (1.0 - t) / n).sqrt();
    let lo = f_min / k - delta - sigma * normal.inverse_cdf(critical(t_under));
    let hi = f_max / k - delta + sigma * normal.inverse_cdf(critical(t_over));
    let p_under = |s: f64| normal.cdf((f_min / k - delta - s) / sigma);
    let p_over = |s: f64| normal.cdf((delta + s - f_max / k) / sigma);
    let margin = |p: f64, t: f64| (t - p) / (t * (1.0 - t)).sqrt();
    // The margins' difference rises with s: bisection for its root.
    let (mut a, mut b) = (lo, hi);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if margin(p_under(m), t_under) < margin(p_over(m), t_over) {
            a = m;
        } else {
            b = m;
        }
    }
    let chosen = 0.5 * (a + b);
    let scatter = |p: f64| sigma * (p * (1.0 - p) / n).sqrt() / normal.pdf(normal.inverse_cdf(p));
    // The choice is the root of margin_lo − margin_hi: its scatter is the
    // two margins' sampling scatter over the difference's slope.
    let choice_scatter = {
        let (pu, po) = (p_under(chosen), p_over(chosen));
        let (su, so) = ((t_under * (1.0 - t_under)).sqrt(), (t_over * (1.0 - t_over)).sqrt());
        let noise = ((pu * (1.0 - pu) / n) / (su * su) + (po * (1.0 - po) / n) / (so * so)).sqrt();
        let density = |p: f64| normal.pdf(normal.inverse_cdf(p)) / sigma;
        noise / (density(pu) / su + density(po) / so)
    };

    let tune = read_batch(&out.join("tune.parquet"));
    let value = |name: &str| numbers(&tune, name)[0].unwrap_or_else(|| panic!("{name} is null"));
    let resolution = value("delta_shift_resolution");
    let checks = [
        (
            "window's low edge",
            value("delta_shift_lo"),
            lo,
            scatter(critical(t_under)),
        ),
        (
            "window's high edge",
            value("delta_shift_hi"),
            hi,
            scatter(critical(t_over)),
        ),
        ("chosen shift", value("delta_shift"), chosen, choice_scatter),
    ];
    for (what, got, want, sd) in checks {
        let allowed = 4.0 * sd + resolution;
        assert!(
            (got - want).abs() <= allowed,
            "{what}: {:+.1} µm, the closed form {:+.1} µm (allowed ±{:.1} µm)",
            got * 1e6,
            want * 1e6,
            allowed * 1e6
        );
    }
    // The asymmetric targets put the choice off the window's middle, by
    // more than its tolerance: a rule that took the middle would fail above.
    assert!(((lo + hi) / 2.0 - chosen).abs() > 4.0 * choice_scatter + resolution);
}

/// `--verify-estimator importance` at plant level, in closed form
/// (`studies/validation/case6-plant-level-tune.toml`: a static force
/// K·(δ + s + c), c normal, targets of 1e-4 on both sides): the tuned
/// program passes, the study's own fails p_under (5.7e-3), and the
/// verification's shares in tune.parquet are importance sampling's for the
/// tuned program: the closed form's at the chosen shift,
/// `Φ((f_min/K − δ − s)/σ)` and `Φ((δ + s − f_max/K)/σ)`, within four of
/// the estimator's standard errors (its 95 % half-width over 1.96), and
/// below the targets. The summary and the metadata name the estimator.
#[test]
fn a_plant_level_tune_verified_by_importance_sampling_meets_the_closed_form() {
    use statrs::distribution::{ContinuousCDF, Normal};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let study = crate::common::study_path("validation/case6-plant-level-tune.toml");
    let o = run_cli(&[
        "tune",
        path_arg(&study),
        "--variants",
        "52000",
        "--verify-estimator",
        "importance",
        "--verify-variants",
        "20000",
        "--backend",
        "cpu",
        "--yes",
        "--out",
        path_arg(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    assert!(
        output_text(&o).contains("verification's verdicts by importance sampling"),
        "{}",
        output_text(&o)
    );
    let table = grindmc::output::parquet::read_table(&out.join("tune.parquet")).unwrap();
    assert_eq!(table.metadata.get("grindmc.estimator"), Some("importance"));
    let tune = read_batch(&out.join("tune.parquet"));
    let value = |name: &str| numbers(&tune, name)[0].unwrap_or_else(|| panic!("{name} is null"));
    let verdict = |name: &str| {
        tune.column_by_name(name)
            .unwrap()
            .as_any()
            .downcast_ref::<arrow_array::StringArray>()
            .unwrap()
            .value(0)
            .to_string()
    };
    assert_eq!(
        (verdict("verify_verdict"), verdict("verify_verdict_before")),
        ("pass".into(), "fail".into())
    );
    let normal = Normal::new(0.0, 1.0).unwrap();
    let (k, sigma, delta) = (19.1422 / 3.0e-4, 1.0e-4, 3.0e-4);
    let (f_min, f_max, target) = (3.0, 60.0, 1.0e-4);
    let s = value("delta_shift");
    let closed = [
        ("p_under", normal.cdf((f_min / k - delta - s) / sigma)),
        ("p_over", normal.cdf((delta + s - f_max / k) / sigma)),
    ];
    for (share, p) in closed {
        let (estimate, hi) = (value(&format!("verify_{share}")), value(&format!("verify_{share}_hi")));
        let standard_error = (hi - estimate) / 1.96;
        assert!(
            (estimate - p).abs() <= 4.0 * standard_error && hi < target,
            "{share} at {:+.1} µm: importance sampling {estimate:.3e} (upper {hi:.3e}), the closed form {p:.3e}",
            s * 1e6
        );
        assert!(
            p > 1e-8,
            "{share}: the case exercises a share the estimator resolves ({p:.2e})"
        );
    }
}

/// A target the search's variants cannot demonstrate even where no
/// variant fails (`√(n·t/(1 − t)) < z`) is refused before any work, with
/// the variants it needs: z = Φ⁻¹(1 − 0.025/2) = 2.2414 for one tuned
/// segment, so 1e-4 needs ⌈2.2414²·0.9999/1e-4⌉ = 50 234; with 50 234
/// variants `check_tunable` (what the command checks before the pilot)
/// accepts the same study.
#[test]
fn targets_the_search_cannot_demonstrate_are_refused_with_the_variants_they_need() {
    let study = crate::common::study_path("validation/case6-plant-level-tune.toml");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let o = run_cli(&["tune", path_arg(&study), "--variants", "50233", "--out", path_arg(&out)]);
    let text = output_text(&o);
    assert_eq!(o.status.code(), Some(2), "{text}");
    assert!(
        text.contains("cannot demonstrate hold p_over ≤ 1e-4, hold p_under ≤ 1e-4")
            && text.contains("--variants 50234"),
        "{text}"
    );
    assert!(
        !text.contains("time step") && !text.contains("work:"),
        "refused before the pilot: {text}"
    );
    assert!(!out.exists());
    let z = 2.241_402_727_604_945_f64;
    assert_eq!((z * z * (1.0 - 1e-4) / 1e-4).ceil(), 50_234.0);
    let refusal = |variants: u64| {
        let file = std::fs::read_to_string(&study).unwrap();
        let s = grindmc::study::Study::parse(&study, &file, String::new()).unwrap();
        let options = grindmc::app::tune::TuneOptions {
            variants,
            seed: 1,
            verify_seed: 2,
            verify_variants: 10,
            verify_estimator: grindmc::study::Estimator::Mc,
            segments: Vec::new(),
            max_shift: 0.5e-3,
            resolution: 2e-6,
            max_rounds: 1,
            spreads: Vec::new(),
        };
        grindmc::app::tune::check_tunable(&s, &options)
            .err()
            .map(|e| e.to_string())
    };
    assert!(refusal(50_233).is_some_and(|e| e.contains("50 234")));
    assert_eq!(refusal(50_234), None);
}
