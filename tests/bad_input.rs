//! Every class of bad input: a clear message naming file, key and value,
//! exit code 2, and no output written.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::study_path;

const BASE: &str = "validation/case3-static.toml";

struct Outcome {
    code: Option<i32>,
    stderr: String,
}

/// How long bad input may take to be refused: validation is milliseconds, so
/// anything near this is a hang (killed, and the test fails).
const REFUSAL_DEADLINE: Duration = Duration::from_secs(30);

fn grindmc(args: &[&str]) -> Outcome {
    let stderr_file = tempfile::NamedTempFile::new().expect("stderr file");
    let mut child = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(stderr_file.reopen().expect("reopen stderr file"))
        .spawn()
        .expect("run grindmc");
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for grindmc") {
            break status;
        }
        if started.elapsed() > REFUSAL_DEADLINE {
            let _ = child.kill();
            let _ = child.wait();
            panic!("grindmc {args:?} still ran after {REFUSAL_DEADLINE:?}: a hang");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Outcome {
        code: status.code(),
        stderr: std::fs::read_to_string(stderr_file.path()).unwrap_or_default(),
    }
}

/// Writes `text` as a study, runs it, and checks exit code 2, that the
/// message holds every fragment, and that no output folder appeared.
fn rejects(text: &str, fragments: &[&str]) {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, text).expect("write study");
    let out_dir = dir.path().join("results");
    let run = grindmc(&[
        "run",
        file.to_str().unwrap(),
        "--variants",
        "2",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(run.code, Some(2), "exit code for {fragments:?}; stderr: {}", run.stderr);
    assert!(
        run.stderr.contains("bad.toml"),
        "message must name the file: {}",
        run.stderr
    );
    for f in fragments {
        assert!(run.stderr.contains(f), "message must contain `{f}`: {}", run.stderr);
    }
    assert!(!run.stderr.contains("panicked"), "{}", run.stderr);
    assert!(!out_dir.exists(), "no output may be written for bad input");
    let check = grindmc(&["check", file.to_str().unwrap()]);
    assert_eq!(check.code, Some(2), "check must reject it too: {}", check.stderr);
}

fn base() -> String {
    std::fs::read_to_string(study_path(BASE)).expect("base study")
}

fn edited(from: &str, to: &str) -> String {
    let text = base();
    assert!(text.contains(from), "base must contain {from}");
    text.replacen(from, to, 1)
}

#[test]
fn syntax_error_gives_line_and_column() {
    rejects(&edited("m2 = 20.0", "m2 = = 20.0"), &["bad.toml:18:"]);
}

#[test]
fn unknown_key_names_the_nearest_valid_key() {
    rejects(
        &edited("kt = 8.0e4", "ktt = 8.0e4"),
        &["machine", "unknown key `ktt`", "did you mean `kt`"],
    );
    rejects(
        &edited("[solver]", "[solvr]"),
        &["unknown key `solvr`", "did you mean `solver`"],
    );
    rejects(
        &edited("name = \"hold\"", "name = \"hold\"\ndurration = 1.0"),
        &["path.segment[0]", "`durration`", "`duration`"],
    );
}

#[test]
fn missing_key_is_named() {
    rejects(&edited("mu = 0.4\n", ""), &["machine.mu", "missing"]);
    rejects(&edited("alpha = 15.0\n", ""), &["path.segment[0].alpha", "path.alpha"]);
}

#[test]
fn wrong_type_is_reported() {
    rejects(
        &edited("m1 = 60.0", "m1 = \"sixty\""),
        &["robot.m1", "a number or a distribution table"],
    );
}

#[test]
fn physical_checks() {
    rejects(
        &edited("m1 = 60.0", "m1 = -60.0"),
        &["robot.m1 = -60", "must lie in [1e-3, 10000] kg"],
    );
    rejects(
        &edited("k2 = 8.0e5", "k2 = 0.0"),
        &["robot.k2 = 0", "must lie in [1, 1e10] N/m"],
    );
    rejects(
        &edited("ds = 600.0", "ds = -1.0"),
        &["machine.ds = -1", "must lie in [0, 1e7] N*s/m"],
    );
    rejects(
        &edited("duration = 0.5", "duration = 1.0e-6"),
        &["path.segment[0].duration = 0.000001", "at least one time step"],
    );
    rejects(
        &edited("duration = 0.5", "duration = -0.5"),
        &["path.segment[0].duration = -0.5", "must be > 0 and <= 3600 s"],
    );
    rejects(
        &edited("kappa = 1.0", "kappa = 1.5"),
        &["machine.kappa = 1.5", "[0, 1]"],
    );
    rejects(
        &edited("wheel_speed = 40.0", "wheel_speed = 40.0\nfn_max_limit = -5.0"),
        &["path.fn_max_limit = -5", "must be > 0 N"],
    );
}

#[test]
fn targets_are_shares_the_segment_can_produce() {
    rejects(
        &format!("{}\n[targets]\nsegment_p_loss = 5.0\n", base()),
        &["targets.segment_p_loss = 5", "a target is a share in (0, 1)"],
    );
    rejects(
        &format!("{}\n[targets]\npart_scrap = 0.0\n", base()),
        &["targets.part_scrap = 0", "a target is a share in (0, 1)"],
    );
    rejects(
        &edited("duration = 0.5", "duration = 0.5\ntarget_p_over = 0.01"),
        &[
            "path.segment[0].target_p_over = 0.01",
            "needs the segment's fn_max_limit",
        ],
    );
    rejects(
        &edited(
            "duration = 0.5",
            "duration = 0.5\nexpect_contact = false\ntarget_p_loss = 0.01",
        ),
        &["path.segment[0].target_p_loss = 0.01", "loses contact by design"],
    );
}

#[test]
fn a_force_window_must_be_a_window() {
    rejects(
        &edited("wheel_speed = 40.0", "wheel_speed = 40.0\nfn_min_limit = -1.0"),
        &["path.fn_min_limit = -1", "must be > 0 N"],
    );
    rejects(
        &edited(
            "wheel_speed = 40.0",
            "wheel_speed = 40.0\nfn_max_limit = 50.0\nfn_min_limit = 60.0",
        ),
        &["path.fn_min_limit = 60", "below the segment's fn_max_limit = 50 N"],
    );
    rejects(
        &edited(
            "duration = 0.5",
            "duration = 0.5\nfn_max_limit = 50.0\nfn_min_limit = 50.0",
        ),
        &[
            "path.segment[0].fn_min_limit = 50",
            "below the segment's fn_max_limit = 50 N",
        ],
    );
    rejects(
        &edited(
            "duration = 0.5",
            "duration = 0.5\nexpect_contact = false\nfn_min_limit = 5.0",
        ),
        &[
            "path.segment[0].fn_min_limit = 5",
            "an air move (expect_contact = false)",
        ],
    );
}

#[test]
fn subnormal_and_huge_values_are_refused_at_once() {
    // Subnormal masses once made the eigenvalue iteration of the step-size
    // rule spin for ever; every one must now be refused (a hang fails the
    // test through REFUSAL_DEADLINE).
    for (from, to, key) in [
        ("ms = 8.0", "ms = 1e-320", "machine.ms"),
        ("m1 = 60.0", "m1 = 5e-324", "robot.m1"),
        ("m2 = 20.0", "m2 = 1e-308", "robot.m2"),
        ("m2 = 20.0", "m2 = 1e-300", "robot.m2"),
        ("k1 = 1.2e6", "k1 = 1e300", "robot.k1"),
        ("kt = 8.0e4", "kt = 1e-310", "machine.kt"),
        ("ds = 600.0", "ds = 1e308", "machine.ds"),
    ] {
        rejects(&edited(from, to), &[key, "must lie in"]);
    }
    rejects(&edited("m1 = 60.0", "m1 = 0.0"), &["robot.m1 = 0", "[1e-3, 10000] kg"]);
}

#[test]
fn step_counts_that_do_not_fit_are_refused() {
    rejects(
        &edited("warmup = 0.0", "warmup = 1e308"),
        &["solver.warmup = 1e308", "[0, 600] s"],
    );
    rejects(
        &edited("time_step = 2.0e-5", "time_step = 1e-320"),
        &["solver.time_step", "must lie in [1e-9, 0.1] s"],
    );
    rejects(
        &edited("duration = 0.5", "duration = 1e6"),
        &["path.segment[0].duration = 1000000", "<= 3600 s"],
    );
    // Each value allowed, the product not: 3600 s at 1e-6 s is 3.6e9 steps.
    rejects(
        &edited("time_step = 2.0e-5", "time_step = 1.0e-6").replace("duration = 0.5", "duration = 3600.0"),
        &["solver.time_step", "steps per variant", "more than the 1e9 allowed"],
    );
}

#[test]
fn lengths_in_millimetres_get_a_hint() {
    rejects(
        &edited("delta_start = 3.0e-4", "delta_start = 0.3"),
        &[
            "path.segment[0].delta_start = 0.3",
            "[-0.05, 0.05] m",
            "looks like millimetres",
        ],
    );
    rejects(
        &edited("eccentricity = 0.0", "eccentricity = 0.05"),
        &["machine.eccentricity = 0.05", "looks like millimetres"],
    );
    // Out of range but not a factor 1000 off: no hint.
    let far = edited("delta_start = 3.0e-4", "delta_start = 300.0");
    rejects(&far, &["path.segment[0].delta_start = 300"]);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, far).unwrap();
    let check = grindmc(&["check", file.to_str().unwrap()]);
    assert!(!check.stderr.contains("millimetres"), "{}", check.stderr);
}

#[test]
fn names_and_segment_counts_are_bounded() {
    let long = "x".repeat(65_536);
    rejects(
        &edited("name = \"hold\"", &format!("name = \"{long}\"")),
        &["path.segment[0].name", "(65536 bytes)", "at most 64 bytes"],
    );
    let long = "s".repeat(5_000);
    rejects(
        &edited("name = \"case3-static\"", &format!("name = \"{long}\"")),
        &["study.name", "(5000 bytes)", "at most 64"],
    );
    let segment = |j: usize| format!("[[path.segment]]\nname = \"s{j}\"\nduration = 0.001\ndelta_start = 3.0e-4\n");
    let many: String = (1..=1000).map(segment).collect();
    rejects(
        &format!("{}\n{many}", base()),
        &["path.segment = 1001 segments", "at most 1000"],
    );
}

#[test]
fn names_that_would_act_on_a_terminal_are_refused_and_shown_escaped() {
    // TOML escapes: ESC clearing the screen, CR/LF forging a verdict line,
    // RIGHT-TO-LEFT OVERRIDE reordering what follows it.
    for (escape, shown) in [
        ("\\u001b[2J", "\\u{1b}[2J"),
        ("ok\\rPASS", "ok\\u{d}PASS"),
        ("a\\nverdict: passes", "a\\u{a}verdict: passes"),
        ("\\u202Eevil", "\\u{202e}evil"),
    ] {
        let text = edited("name = \"hold\"", &format!("name = \"{escape}\""));
        rejects(&text, &["path.segment[0].name", shown, "control characters"]);
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("bad.toml");
        std::fs::write(&file, &text).unwrap();
        let run = grindmc(&["check", file.to_str().unwrap()]);
        assert!(
            !run.stderr.contains('\u{1b}') && !run.stderr.contains('\u{202E}'),
            "{:?}",
            run.stderr
        );
    }
}

#[test]
fn distribution_checks() {
    rejects(
        &edited("kt = 8.0e4", "kt = { dist = \"normal\", mean = 8.0e4, sd = 4.0e3 }"),
        &["machine.kt", "must lie in [1, 1e16] N/m^n", "support"],
    );
    rejects(
        &edited("kt = 8.0e4", "kt = { dist = \"normel\", mean = 8.0e4, sd = 4.0e3 }"),
        &["machine.kt.dist", "did you mean \"normal\""],
    );
    rejects(
        &edited(
            "kt = 8.0e4",
            "kt = { dist = \"truncated_normal\", mean = 8.0e4, sd = 4.0e3, min = 8.5e4, max = 9.0e4 }",
        ),
        &["machine.kt", "min <= mean <= max"],
    );
    rejects(
        &edited("kt = 8.0e4", "kt = { dist = \"uniform\", min = 9.0e4, max = 8.0e4 }"),
        &["machine.kt", "min must be < max"],
    );
    rejects(
        &edited(
            "kt = 8.0e4",
            "kt = { dist = \"lognormal\", median = 8.0e4, sigma = -0.1 }",
        ),
        &["machine.kt", "sigma"],
    );
    rejects(
        &edited("kt = 8.0e4", "kt = { dist = \"uniform\", min = 7.0e4 }"),
        &["machine.kt", "needs min, max"],
    );
    rejects(
        &edited(
            "kt = 8.0e4",
            "kt = { dist = \"uniform\", min = 7.0e4, max = 9.0e4, sd = 1.0 }",
        ),
        &["machine.kt", "`sd` does not belong"],
    );
    rejects(
        &edited("kt = 8.0e4", "kt = { dist = \"normal\", mean = 8.0e4, sdev = 1.0 }"),
        &["unknown key `sdev`", "did you mean `sd`"],
    );
}

#[test]
fn casting_field_checks() {
    let with_casting = |block: &str| format!("{}\n{block}\n", base());
    rejects(
        &with_casting("[tolerances.casting]\ncorrelation = 1.5\n"),
        &["tolerances.casting.correlation = 1.5", "[-1, 1]"],
    );
    rejects(
        &with_casting("[tolerances.casting]\nnodes = [0.0, 0.0, 0.0]\n"),
        &["tolerances.casting.nodes", "1 segments, so 2 nodes"],
    );
}

#[test]
fn step_size_rule_rejects_a_large_time_step() {
    rejects(
        &edited("time_step = 2.0e-5", "time_step = 5.0e-3"),
        &["solver.time_step = 0.005", "> 1", "use Δt <="],
    );
}

#[test]
fn warns_when_the_time_step_is_close_to_the_limit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("warn.toml");
    std::fs::write(&file, edited("time_step = 2.0e-5", "time_step = 1.5e-3")).unwrap();
    let check = grindmc(&["check", file.to_str().unwrap()]);
    assert_eq!(check.code, Some(0), "{}", check.stderr);
    assert!(
        check.stderr.contains("warning") && check.stderr.contains("> 0.3"),
        "{}",
        check.stderr
    );
}

#[test]
fn missing_file_and_bad_arguments() {
    let missing = grindmc(&["run", "does/not/exist.toml"]);
    assert_eq!(missing.code, Some(2));
    assert!(
        missing.stderr.contains("does/not/exist.toml") && missing.stderr.contains("cannot read"),
        "{}",
        missing.stderr
    );
    let path = study_path(BASE);
    let zero = grindmc(&["run", path.to_str().unwrap(), "--variants", "0"]);
    assert_eq!(zero.code, Some(2), "{}", zero.stderr);
    let unknown = grindmc(&["run", path.to_str().unwrap(), "--bogus"]);
    assert_eq!(unknown.code, Some(2), "{}", unknown.stderr);
}

#[test]
fn a_valid_run_writes_the_three_files_and_the_summary() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out_dir = dir.path().join("res");
    let path = study_path(BASE);
    let out = Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args([
            "run",
            path.to_str().unwrap(),
            "--variants",
            "3",
            "--out",
            out_dir.to_str().unwrap(),
        ])
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("p_loss") && stdout.contains("hold") && stdout.contains("19.14"),
        "{stdout}"
    );
    for f in ["segments.parquet", "variants.parquet", "samples.parquet"] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
}
