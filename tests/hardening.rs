//! Hostile use of results folders through the real binary: two processes
//! on one folder, results changed after they were written, outputs that
//! cannot be folders, merges into their own inputs, and a failure after the
//! batches were assembled.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use grindmc::output::files::LOCK_FILE;
use grindmc::output::files::RESULTS_MANIFEST;
use grindmc::output::files::WORK_DIR;
use grindmc::output::files::{SEGMENTS_FILE, VARIANTS_FILE};

use crate::common::{
    copy_files, fixed_step_study, grindmc_cpu as grindmc, output_text as text, path_arg as s, run_cli as run,
    short_run, strs, study_path, FIXED_STEP_LINE,
};

const STUDY: &str = "kitchen-spout.toml";

/// The study of the run-path tests, at a fixed step: a time-step pilot
/// would precede every refusal and signal tested here.
fn study() -> String {
    fixed_step_study(STUDY).to_string_lossy().into_owned()
}

/// A run of `variants` variants into `out`, with `extra` arguments.
fn complete_run(out: &Path, variants: &str, extra: &[&str]) -> Output {
    let path = study();
    let mut args = vec!["run", path.as_str(), "--variants", variants, "--out", s(out)];
    args.extend_from_slice(extra);
    run(&args)
}

/// Flips one byte in the middle of `path`'s data pages, keeping the file's
/// length (a changed value; the footer stays valid Parquet).
fn alter(path: &Path) {
    let mut bytes = std::fs::read(path).unwrap();
    let k = bytes.len() / 3;
    bytes[k] ^= 0x01;
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn a_locked_folder_refuses_a_second_run_until_its_holder_dies() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("shared");
    let path = study();
    let long = [
        "run",
        &path,
        "--variants",
        "400000",
        "--batch-size",
        "2000",
        "--seed",
        "1",
        "--out",
        s(&out),
    ];
    let mut first = grindmc(&long)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(out.join(LOCK_FILE))
        .unwrap_or_default()
        .is_empty()
    {
        assert!(Instant::now() < deadline, "the first run never took the lock");
        assert!(first.try_wait().unwrap().is_none(), "the first run ended too early");
        std::thread::sleep(Duration::from_millis(20));
    }
    let second = complete_run(&out, "100", &["--seed", "2"]);
    let still_running = first.try_wait().unwrap().is_none();
    first.kill().unwrap();
    first.wait().unwrap();
    assert!(
        still_running,
        "the first run must still hold the folder during the test"
    );
    assert_eq!(second.status.code(), Some(5), "{}", text(&second));
    assert!(
        text(&second).contains("another grindmc process") && text(&second).contains(&format!("pid {}", first.id())),
        "the refusal names the other process: {}",
        text(&second)
    );
    // SIGKILL released the lock: the folder is free at once (--force: the
    // killed run's batches are of another configuration).
    let o = complete_run(&out, "300", &["--force"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "a SIGKILLed holder must not block the folder: {}",
        text(&o)
    );
}

#[test]
fn results_carry_a_manifest_and_changed_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let o = complete_run(&out, "200", &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let manifest = std::fs::read_to_string(out.join(RESULTS_MANIFEST)).expect("results.sha256 written");
    for name in [
        "segments.parquet",
        "variants.parquet",
        "samples.parquet",
        "sensitivity.parquet",
    ] {
        assert!(manifest.contains(&format!("  {name}\n")), "{name} listed: {manifest}");
    }
    // sha256sum's format: every line is 64 hex digits, two spaces, a name.
    for line in manifest.lines() {
        let (sum, _) = line.split_once("  ").unwrap();
        assert!(sum.len() == 64 && sum.chars().all(|c| c.is_ascii_hexdigit()), "{line}");
    }
    let report = run(&["report", s(&out)]);
    assert_eq!(report.status.code(), Some(0), "{}", text(&report));

    alter(&out.join(SEGMENTS_FILE));
    let report = run(&["report", s(&out)]);
    assert_eq!(report.status.code(), Some(2), "{}", text(&report));
    assert!(
        text(&report).contains("segments.parquet") && text(&report).contains("changed after grindmc wrote it"),
        "{}",
        text(&report)
    );
    // --no-verify reads it anyway (it may then fail on the altered bytes, but not on the manifest).
    let forced = run(&["report", s(&out), "--no-verify"]);
    assert!(
        !text(&forced).contains("changed after grindmc wrote it"),
        "{}",
        text(&forced)
    );

    std::fs::remove_file(out.join(RESULTS_MANIFEST)).unwrap();
    let report = run(&["report", s(&out)]);
    assert_eq!(report.status.code(), Some(2), "{}", text(&report));
    assert!(text(&report).contains("no results.sha256"), "{}", text(&report));
}

fn shards(dir: &Path) -> Vec<PathBuf> {
    (0..2)
        .map(|k| {
            let out = dir.join(format!("shard-{k}"));
            let shard = format!("{k}/2");
            let o = complete_run(&out, "120", &["--shard", &shard]);
            assert_eq!(o.status.code(), Some(0), "{}", text(&o));
            out
        })
        .collect()
}

#[test]
fn merge_refuses_altered_shards_and_its_own_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let parts = shards(dir.path());
    // OUT equal to, inside, or holding an input: refused before anything is written.
    let inside = parts[0].join("merged");
    // The same inside a shard reached through a link: refused too.
    let link = dir.path().join("link-to-shard-0");
    std::os::unix::fs::symlink(&parts[0], &link).unwrap();
    for out in [
        parts[0].clone(),
        inside.clone(),
        dir.path().to_path_buf(),
        link.join("merged"),
    ] {
        let o = run(&["merge", s(&out), s(&parts[0]), s(&parts[1])]);
        assert_eq!(o.status.code(), Some(2), "merge into {}: {}", out.display(), text(&o));
        assert!(text(&o).contains("shard folder"), "{}", text(&o));
    }
    assert!(!inside.exists(), "nothing written for a refused merge");
    let merged = dir.path().join("merged");
    let o = run(&["merge", s(&merged), s(&parts[0]), s(&parts[1])]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(merged.join(RESULTS_MANIFEST).exists(), "a merge writes its manifest");

    // A shard whose variants.parquet is the other shard's (the same study,
    // another range), merged without the manifest's check: refused by the
    // files' own descriptions.
    let swapped = dir.path().join("swapped");
    copy_files(&parts[0], &swapped);
    std::fs::copy(parts[1].join(VARIANTS_FILE), swapped.join(VARIANTS_FILE)).unwrap();
    let o = run(&[
        "merge",
        s(&dir.path().join("merged-swapped")),
        s(&swapped),
        s(&parts[1]),
        "--no-verify",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("variants.parquet belongs to another run than segments.parquet"),
        "{}",
        text(&o)
    );

    alter(&parts[1].join(VARIANTS_FILE));
    let again = dir.path().join("merged-again");
    let o = run(&["merge", s(&again), s(&parts[0]), s(&parts[1])]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("shard-1/variants.parquet") && text(&o).contains("changed after grindmc wrote it"),
        "{}",
        text(&o)
    );
    assert!(!again.join(SEGMENTS_FILE).exists());
}

/// The summary a shard that kept only flagged rows leaves is checked like
/// its other files: altered, it fails the shard's manifest; merged without
/// that check, a summary that is not grindmc's, one of another range, one
/// whose windows are malformed, or none at all is refused by name, with
/// nothing written.
#[test]
fn merge_refuses_altered_or_missing_shard_summaries() {
    use grindmc::output::files::SHARD_SUMMARY_FILE;
    let dir = tempfile::tempdir().unwrap();
    let parts: Vec<PathBuf> = (0..2)
        .map(|k| {
            let out = dir.path().join(format!("flagged-{k}"));
            let shard = format!("{k}/2");
            let o = complete_run(&out, "120", &["--shard", &shard, "--keep", "flagged"]);
            assert_eq!(o.status.code(), Some(0), "{}", text(&o));
            out
        })
        .collect();
    let summary = parts[1].join(SHARD_SUMMARY_FILE);
    let original = std::fs::read_to_string(&summary).unwrap();
    let merge = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["merge", s(&out), s(&parts[0]), s(&parts[1])];
        args.extend_from_slice(extra);
        let o = run(&args);
        let written = out.join(SEGMENTS_FILE).exists();
        assert_eq!(
            written,
            o.status.success(),
            "{name}: written only by a merge that succeeds"
        );
        o
    };
    let o = merge("intact", &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    std::fs::remove_dir_all(dir.path().join("intact")).unwrap();

    alter(&summary);
    let o = merge("altered", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("shard_summary.json") && text(&o).contains("changed after grindmc wrote it"),
        "{}",
        text(&o)
    );
    let edits = [
        ("not json", "not a grindmc shard summary"),
        (
            &*original.replacen("\"variant_range\":[60,120]", "\"variant_range\":[0,60]", 1),
            "belongs to another run than segments.parquet",
        ),
        (&*original.replacen("\"format\":1", "\"format\":9", 1), "format 9"),
        (&*original.replacen("\"counts\":[", "\"counts\":[1,", 1), "malformed"),
    ];
    for (edited, needle) in edits {
        assert_ne!(edited, original, "the edit for `{needle}` applies");
        std::fs::write(&summary, edited).unwrap();
        let o = merge("edited", &["--no-verify"]);
        assert_eq!(o.status.code(), Some(2), "{needle}: {}", text(&o));
        assert!(text(&o).contains(needle), "expected `{needle}`: {}", text(&o));
        assert!(!text(&o).contains("panicked"), "{}", text(&o));
    }
    std::fs::remove_file(&summary).unwrap();
    let o = merge("missing", &["--no-verify"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("its summary for a merge cannot be read"),
        "{}",
        text(&o)
    );
}

#[test]
fn an_output_that_is_a_file_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("not-a-folder");
    std::fs::write(&file, "x").unwrap();
    let o = complete_run(&file, "10", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("is a file, not a folder"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x", "the file is left alone");
}

#[test]
fn a_failure_after_assembly_keeps_the_batches() {
    // sensitivity.parquet cannot be written (a folder is in its place): the
    // run fails after the three assembled files, and its batches must still
    // be there for the next run to resume from.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    std::fs::create_dir_all(out.join("sensitivity.parquet").join("blocker")).unwrap();
    let o = complete_run(&out, "200", &["--batch-size", "50"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(out.join(WORK_DIR).exists(), "the batches are kept: {}", text(&o));
    assert!(
        !out.join(RESULTS_MANIFEST).exists(),
        "incomplete results have no manifest"
    );
    std::fs::remove_dir_all(out.join("sensitivity.parquet")).unwrap();
    let o = complete_run(&out, "200", &["--batch-size", "50"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("resumed: 4 completed batches"), "{}", text(&o));
    assert!(!out.join(WORK_DIR).exists());
}

#[test]
fn sigterm_ends_a_long_cpu_pack_within_a_second() {
    sigterm_ends_a_long_pack("cpu");
}

#[test]
fn sigterm_ends_a_long_gpu_batch_within_a_second() {
    if crate::gpu_support::engine("sigterm_ends_a_long_gpu_batch_within_a_second").is_none() {
        return;
    }
    sigterm_ends_a_long_pack("gpu");
}

fn sigterm_ends_a_long_pack(backend: &str) {
    // Δt = 1e-7 s: one pack of 16 variants is about a minute of integration,
    // so the interrupt arrives inside it; it must end the run at once with
    // exit 130 and nothing reported as complete.
    let dir = tempfile::tempdir().unwrap();
    let text_of = std::fs::read_to_string(study()).unwrap();
    let fine = text_of.replacen(FIXED_STEP_LINE, "time_step = 1.0e-7", 1);
    assert_ne!(fine, text_of, "the study's time step line");
    let file = dir.path().join("fine.toml");
    std::fs::write(&file, fine).unwrap();
    let out = dir.path().join("res");
    let mut command = grindmc(&[
        "run",
        s(&file),
        "--variants",
        "16",
        "--backend",
        backend,
        "--out",
        s(&out),
    ]);
    if backend == "gpu" {
        command.env_remove("WGPU_BACKEND"); // any adapter, lavapipe included
    }
    let mut child = command.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    // The work estimate is printed just before the integration starts.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !out.join(WORK_DIR).exists() {
        assert!(Instant::now() < deadline, "the run never started");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before the interrupt"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    let sent = Instant::now();
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let mut exited = None;
    while sent.elapsed() < Duration::from_secs(10) {
        if let Some(status) = child.try_wait().unwrap() {
            exited = Some((status, sent.elapsed()));
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let Some((status, after)) = exited else {
        child.kill().unwrap();
        panic!("SIGTERM did not end the run within 10 s");
    };
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(status.code(), Some(130), "{stderr}");
    assert!(after < Duration::from_secs(2), "ended {after:?} after SIGTERM");
    assert!(!out.join(SEGMENTS_FILE).exists(), "an interrupted pack is not complete");
}

#[test]
fn a_run_beyond_a_night_is_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let o = complete_run(&out, "18446744073709551615", &["--backend", "cpu"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("work: 18 446 744 073 709 551 615 variants") && text(&o).contains("pass --yes"),
        "{}",
        text(&o)
    );
    assert!(!out.exists(), "nothing is written before the refusal");
    // A sweep's work is every grid point's: 1 000 points of a million
    // variants (each point alone fits in memory and in a night).
    let path = study();
    let o = run(&[
        "sweep",
        &path,
        "--param",
        "path.wheel_speed=28:36:1000",
        "--variants",
        "1000000",
        "--backend",
        "cpu",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("work: 1 000 000 000 variants") && text(&o).contains("pass --yes"),
        "{}",
        text(&o)
    );
    assert!(!out.exists(), "nothing is written before the refusal");
}

#[test]
fn report_reads_no_device_or_foreign_file_as_the_study() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let o = complete_run(&out, "50", &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let other = dir.path().join("other.toml");
    std::fs::write(&other, "[study]\nname = \"x\"\n").unwrap();
    for (study, why) in [
        ("/dev/zero", "not a regular file"),
        (s(&other), "changed since the run"),
    ] {
        let started = Instant::now();
        let o = run(&["report", s(&out), "--study", study]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "report took {:?}",
            started.elapsed()
        );
        assert!(
            text(&o).contains("the study file is not read") && text(&o).contains(why),
            "{}",
            text(&o)
        );
    }
    // The digest of the file read is not handed out (its name may come
    // from a forged results file: any file grindmc can read).
    let digest = format!(
        "{:x}",
        <sha2::Sha256 as sha2::Digest>::digest(std::fs::read(&other).unwrap())
    );
    let o = run(&["report", s(&out), "--study", s(&other)]);
    assert!(!text(&o).contains(&digest), "{}", text(&o));
}

/// A run assembled from more batch files than the process may hold open
/// (`ulimit -n 48`; 64 batches of 1 024 variants, so that
/// `variants.parquet` is copied from their row groups) completes: the
/// assembly opens a batch file only while it reads or copies it. Holding
/// every batch file open for the copy stopped such a run (10⁸ variants
/// are 6 104 batches) with "Too many open files". What it does hold open
/// grows with the threads (each part-pass thread reads one file's
/// segments together), hence `--threads 2`; the coarse time step only
/// makes the run short.
#[cfg(unix)]
#[test]
fn assembly_of_more_batches_than_open_files_allowed_completes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("many-batches");
    let study = study_path("bench/basin-mixer-short.toml");
    let script = "ulimit -n 48 && exec \"$0\" run \"$1\" --variants 65536 --batch-size 1024 \
                  --threads 2 --time-step 1e-3 --out \"$2\" --yes";
    let o = Command::new("sh")
        .args(["-c", script, env!("CARGO_BIN_EXE_grindmc"), s(&study), s(&out)])
        .env("WGPU_BACKEND", "metal")
        .output()
        .expect("run sh");
    assert!(o.status.success(), "{}", text(&o));
    let segments = crate::common::read_batch(&out.join(SEGMENTS_FILE)).num_rows();
    let file = std::fs::File::open(out.join(VARIANTS_FILE)).expect("variants.parquet");
    let reader = parquet::file::reader::SerializedFileReader::new(file).expect("Parquet");
    use parquet::file::reader::FileReader;
    assert_eq!(
        reader.metadata().num_row_groups(),
        64 * segments,
        "copied: one row group per batch and segment"
    );
}

/// Results and the report are created as any file the user makes, 0666
/// less the umask (0644 by default), so that colleagues on a shared drive
/// can read them; not 0600.
#[cfg(unix)]
#[test]
fn results_are_created_with_the_users_umask() {
    use grindmc::output::files::{PART_FILE, REPORT_FILE, RESULT_FILES};
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let with_umask = |umask: &str, args: &[&str]| {
        let o = Command::new("sh")
            .arg("-c")
            .arg(format!("umask {umask} && exec \"$0\" \"$@\""))
            .arg(env!("CARGO_BIN_EXE_grindmc"))
            .args(args)
            .env("WGPU_BACKEND", "metal")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
    };
    for (umask, mode) in [("022", 0o644), ("027", 0o640)] {
        let out = dir.path().join(umask);
        with_umask(
            umask,
            &[
                "run",
                &study(),
                "--variants",
                "20",
                "--backend",
                "cpu",
                "--out",
                s(&out),
            ],
        );
        with_umask(umask, &["report", s(&out)]);
        let files = RESULT_FILES.iter().chain([&RESULTS_MANIFEST, &REPORT_FILE, &PART_FILE]);
        for file in files {
            let got = std::fs::metadata(out.join(file)).unwrap().permissions().mode() & 0o777;
            assert_eq!(got, mode, "{file} under umask {umask}: {got:o}");
        }
    }
}

/// Refusals come before any work: a results folder of another seed (run,
/// sweep, tune), a swept key the study does not have, and a tune with no
/// segment to tune are refused before the time-step pilot of
/// `--time-step auto` and before the work estimate.
#[test]
fn refusals_come_before_the_pilot_and_the_estimate() {
    let dir = tempfile::tempdir().unwrap();
    let study = study();
    let out = dir.path().join("seed-1");
    let first = complete_run(&out, "20", &["--backend", "cpu", "--seed", "1"]);
    assert!(first.status.success(), "{}", text(&first));
    let before_work = |o: &Output, code: i32, needle: &str| {
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{}", text(o));
        assert!(stderr.contains(needle), "expected `{needle}`: {stderr}");
        assert!(!stderr.contains("time step auto"), "the pilot ran first: {stderr}");
        assert!(!stderr.contains("work: "), "the estimate came first: {stderr}");
    };
    let auto = ["--time-step", "auto", "--backend", "cpu"];
    let o = complete_run(&out, "20", &[&auto[..], &["--seed", "2"]].concat());
    before_work(&o, 5, "with seed 2");
    let sweep = |extra: &[&str]| {
        let mut args = vec!["sweep", study.as_str(), "--variants", "20"];
        args.extend_from_slice(&auto);
        args.extend_from_slice(extra);
        run(&args)
    };
    before_work(
        &sweep(&["--param", "path.wheel_sped=30:34:2", "--out", s(&dir.path().join("sw"))]),
        2,
        "wheel_sped",
    );
    let swept = dir.path().join("swept");
    let grid = ["--param", "path.wheel_speed=30:34:2", "--out", s(&swept)];
    let o = sweep(&[&grid[..], &["--seed", "1"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    before_work(&sweep(&[&grid[..], &["--seed", "2"]].concat()), 5, "with seed 2");
    // The kitchen spout has no targets: nothing to tune, and the message
    // names the options that give them.
    let tune = run(&[
        &["tune", study.as_str(), "--out", s(&dir.path().join("tune"))][..],
        &auto,
    ]
    .concat());
    before_work(&tune, 2, "--p-over-target");
}

#[test]
fn a_batch_larger_than_memory_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    for yes in [false, true] {
        let mut extra = vec!["--batch-size", "1e12"];
        if yes {
            extra.push("--yes");
        }
        let o = complete_run(&out, "1e12", &extra);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let said = text(&o);
        assert!(
            said.contains("--batch-size 1000000000000") && said.contains("of memory"),
            "{said}"
        );
        assert!(said.contains("use --batch-size"), "{said}");
        assert!(!said.contains("work:"), "refused before the estimate: {said}");
        assert!(!out.join(WORK_DIR).exists());
    }
}

/// Work held in memory whole (a sweep's grid point, a tune's verification,
/// a rare-event run, each engine's run of `bench`) is refused before it runs where it does not fit, with
/// `--yes` too (found by the option fuzzer: `tune --verify-variants 1e12
/// --yes` aborted after the search, whose estimate of 3 200 variants left
/// the verification out, and `bench --variants 1e12` aborted at once;
/// `cli::tune`'s unit test checks the count).
#[test]
fn work_in_memory_larger_than_memory_is_refused_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let short = study_path("bench/basin-mixer-short.toml");
    let common = ["--time-step", "1e-3", "--backend", "cpu", "--yes"];
    let tune_out = dir.path().join("tune");
    let sweep_out = dir.path().join("sweep");
    let tune = [
        &[
            "tune",
            s(&short),
            // Enough for the search to demonstrate its 1 % targets (813 at
            // z = 2.87): fewer are refused first, for that.
            "--variants",
            "1000",
            "--verify-variants",
            "1e12",
            "--no-tolerances",
        ][..],
        &[
            "--p-loss-target",
            "0.01",
            "--p-over-target",
            "0.01",
            "--out",
            s(&tune_out),
        ],
        &common,
    ]
    .concat();
    let sweep = [
        &[
            "sweep",
            s(&short),
            "--variants",
            "1e12",
            "--param",
            "path.wheel_speed=30:32:2",
        ][..],
        &["--out", s(&sweep_out)],
        &common,
    ]
    .concat();
    let bench = vec![
        "bench",
        s(&short),
        "--variants",
        "1e12",
        "--time-step",
        "1e-3",
        "--backend",
        "cpu",
    ];
    for args in [tune, sweep, bench] {
        let o = crate::common::output_within(grindmc(&args), 60);
        let said = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {said}");
        assert!(
            said.contains("1 000 000 000 000 variants in memory") && said.contains("use fewer variants"),
            "{said}"
        );
        assert!(
            !said.contains("work:") && !said.contains("round 1"),
            "refused before any work: {said}"
        );
    }
    assert!(!tune_out.exists() && !sweep_out.exists());
}

#[test]
fn an_assembly_larger_than_memory_is_refused_before_anything_runs() {
    // The sensitivity keeps every input's values over its first variants:
    // a count the user raised to a trillion does not fit any machine.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let mut trillion = grindmc(&["run", &study(), "--variants", "1e12", "--yes", "--out", s(&out)]);
    trillion.env("GRINDMC_SENSITIVITY_VARIANTS", "1000000000000");
    let o = crate::common::output_within(trillion, 60);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let said = text(&o);
    assert!(
        said.contains("assembling the results of 1 000 000 000 000 variants"),
        "{said}"
    );
    assert!(
        said.contains("of memory") && said.contains("GRINDMC_SENSITIVITY_VARIANTS"),
        "{said}"
    );
    assert!(!out.join(WORK_DIR).exists(), "nothing ran: {said}");
    // At the default count the same run's assembly fits: the refusal is the memory's.
    let o = grindmc(&["run", &study(), "--variants", "1e12", "--out", s(&out)])
        .output()
        .unwrap();
    assert!(!text(&o).contains("assembling the results"), "{}", text(&o));
}

#[test]
fn the_last_shard_of_the_largest_variant_count_ends_where_the_range_ends() {
    // 2^64 − 1 variants in 2^64 − 1 shards: the last shard is the one
    // variant 2^64 − 2; its batch must not wrap past u64::MAX.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let max = u64::MAX.to_string();
    let last = format!("{}/{max}", u64::MAX - 1);
    let o = complete_run(&out, &max, &["--shard", &last, "--batch-size", "4"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let table = grindmc::output::parquet::read_table(&out.join(SEGMENTS_FILE)).unwrap();
    let meta = |key: &str| table.metadata.get(key).map(str::to_string);
    assert_eq!(meta("grindmc.variant_start"), Some((u64::MAX - 1).to_string()));
    assert_eq!(meta("grindmc.variant_end"), Some(max.clone()));
    assert_eq!(meta("grindmc.variants"), Some("1".into()));
}

/// Runs `args` until `ready` holds, then sends SIGTERM; returns the output.
fn sigterm_when(args: &[&str], ready: impl Fn() -> bool) -> Output {
    sigterm_when_pid(args, |_| ready())
}

/// True once process `pid` catches SIGTERM: its handler is installed
/// (the `SigCgt` mask of /proc/PID/status).
fn catches_sigterm(pid: u32) -> bool {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let mask = status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .and_then(|m| u64::from_str_radix(m.trim(), 16).ok());
    mask.is_some_and(|m| m & (1 << (libc::SIGTERM - 1)) != 0)
}

/// [`sigterm_when`] with a condition on the running process's id.
fn sigterm_when_pid(args: &[&str], ready: impl Fn(u32) -> bool) -> Output {
    let mut child = grindmc(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ready(child.id()) {
        assert!(Instant::now() < deadline, "never ready: {args:?}");
        if child.try_wait().unwrap().is_some() {
            let o = child.wait_with_output().unwrap();
            panic!("ended before the signal: {}", text(&o));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    child.wait_with_output().unwrap()
}

/// A run of the short study at a coarse step, long in assembly: 200 batches.
fn long_assembly(out: &Path, shard: Option<&str>) -> Vec<String> {
    match shard {
        Some(k) => short_run(out, "400000", "2000", &["--yes", "--shard", k]),
        None => short_run(out, "400000", "2000", &["--yes"]),
    }
}

#[test]
fn sigterm_during_assembly_publishes_nothing_exits_130_and_the_next_run_assembles() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let args = long_assembly(&out, None);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    // The last of the 200 batches is on disk: the run is assembling.
    let last = out.join(WORK_DIR).join("batch-000199.sha256");
    let o = sigterm_when(&args, || last.exists());
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    assert!(text(&o).contains("interrupted"), "{}", text(&o));
    assert!(!out.join(RESULTS_MANIFEST).exists(), "nothing published: {}", text(&o));
    assert!(last.exists(), "the batches are kept");
    let temporary = |dir: &Path| {
        std::fs::read_dir(dir)
            .unwrap()
            .filter_map(Result::ok)
            .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
            .count()
    };
    assert_eq!(temporary(&out), 0, "no temporary file left");
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("resumed: 200 completed batches"), "{}", text(&o));
    assert!(out.join(RESULTS_MANIFEST).exists());
}

#[test]
fn merge_answers_sigterm_with_130_and_leaves_no_partial_results() {
    let dir = tempfile::tempdir().unwrap();
    let shards: Vec<PathBuf> = (0..2).map(|k| dir.path().join(format!("shard{k}"))).collect();
    for (k, shard) in shards.iter().enumerate() {
        let args = long_assembly(shard, Some(&format!("{k}/2")));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = run(&args);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    }
    let out = dir.path().join("merged");
    let args = ["merge", s(&out), s(&shards[0]), s(&shards[1])];
    // The lock is taken after the handler is installed, before the assembly.
    let o = sigterm_when(&args, || {
        !std::fs::read_to_string(out.join(LOCK_FILE))
            .unwrap_or_default()
            .is_empty()
    });
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    assert!(!out.join(RESULTS_MANIFEST).exists(), "{}", text(&o));
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(out.join(RESULTS_MANIFEST).exists());
}

#[test]
fn temporary_files_of_a_killed_command_are_removed_by_the_next_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    std::fs::create_dir_all(out.join(WORK_DIR)).unwrap();
    let old = std::time::SystemTime::now() - Duration::from_secs(600);
    let stale = [
        out.join(".grindmc-a1b2c3.tmp"),
        out.join(WORK_DIR).join(".grindmc-d4e5f6.tmp"),
    ];
    for file in &stale {
        let f = std::fs::File::create(file).unwrap();
        f.set_modified(old).unwrap();
    }
    // One being written right now by a command that takes no lock (report).
    let fresh = out.join(".grindmc-g7h8i9.tmp");
    std::fs::write(&fresh, "in progress").unwrap();
    // Old files that are not grindmc's temporary files: the user's.
    let users = [out.join("notes.tmp"), out.join(".grindmc-notes.txt")];
    for file in &users {
        let f = std::fs::File::create(file).unwrap();
        f.set_modified(old).unwrap();
    }
    let o = complete_run(&out, "100", &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("removed 2 temporary file(s)"), "{}", text(&o));
    assert!(stale.iter().all(|f| !f.exists()));
    assert!(fresh.exists(), "a file written a moment ago is left alone");
    assert!(
        users.iter().all(|f| f.exists()),
        "only grindmc's temporary files are removed"
    );
}

#[test]
fn a_run_of_a_trillion_variants_starts_at_once_and_answers_sigterm() {
    // 6.1e7 batches: nothing may look at each of them before the work starts.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let path = study();
    let args = [
        "run",
        &path,
        "--variants",
        "1e12",
        "--batch-size",
        "16384",
        "--backend",
        "cpu",
        "--yes",
        "--out",
        s(&out),
    ];
    let started = out.join(WORK_DIR).join("manifest.toml");
    let mut child = grindmc(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !started.exists() {
        assert!(Instant::now() < deadline, "the run never opened its working folder");
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    let sent = Instant::now();
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    while child.try_wait().unwrap().is_none() {
        if sent.elapsed() > Duration::from_secs(10) {
            child.kill().unwrap();
            panic!("SIGTERM still pending after 10 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_long_time_step_pilot_says_its_bound_before_it_runs_and_answers_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let study = study_path(STUDY);
    let log = dir.path().join("stderr.txt");
    let out = dir.path().join("res");
    let args = [
        "run",
        s(&study),
        "--time-step",
        "auto",
        "--accuracy",
        "1e-300",
        "--variants",
        "300",
        "--backend",
        "cpu",
        "--out",
        s(&out),
    ];
    let mut child = grindmc(&args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let said = || std::fs::read_to_string(&log).unwrap_or_default();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !said().contains("pilot takes at most") {
        assert!(Instant::now() < deadline, "no bound said: {}", said());
        assert!(child.try_wait().unwrap().is_none(), "ended early: {}", said());
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{}", said());
    assert!(
        said().contains("accuracy 1e-300"),
        "as written, not 300 digits: {}",
        said()
    );
    assert!(!said().contains("0.00000000000"), "{}", said());
}

/// Sweep, tune, compare and report answer the first SIGTERM as `run` does:
/// they stop at the next safe point, write nothing and exit 130. The signal
/// comes as soon as each command has installed its handler, so it lands in
/// the command's first phase (the pilot or the reading of the results).
#[test]
fn sweep_tune_compare_and_report_answer_sigterm_with_130_and_write_nothing() {
    use grindmc::output::files::{REPORT_FILE, SWEEP_FILE, TUNED_STUDY_FILE, TUNE_FILE};
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    // 100 000 variants of the short study (45 MB of results: reading and
    // verifying them outlasts the signal's delivery), in two seconds.
    let o = run(&strs(&short_run(&a, "100000", "10000", &[])));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let path = study();
    let sweep_out = dir.path().join("sweep");
    let tune_out = dir.path().join("tune");
    let compared = dir.path().join("a-vs-a.parquet");
    let sweep = [
        "sweep",
        &path,
        "--param",
        "path.wheel_speed=28:36:5",
        "--variants",
        "20000",
        "--backend",
        "cpu",
        "--out",
        s(&sweep_out),
    ];
    let tune = [
        "tune",
        &path,
        "--variants",
        "20000",
        "--no-tolerances",
        "--backend",
        "cpu",
        "--p-loss-target",
        "0.01",
        "--p-over-target",
        "0.01",
        "--out",
        s(&tune_out),
    ];
    let compare = ["compare", s(&a), s(&a), "--out", s(&compared)];
    let report = ["report", s(&a)];
    let commands: [(&[&str], Vec<PathBuf>); 4] = [
        (
            &sweep,
            vec![sweep_out.join(SWEEP_FILE), sweep_out.join(RESULTS_MANIFEST)],
        ),
        (
            &tune,
            vec![
                tune_out.join(TUNE_FILE),
                tune_out.join(TUNED_STUDY_FILE),
                tune_out.join(RESULTS_MANIFEST),
            ],
        ),
        (&compare, vec![compared.clone(), compared.with_extension("html")]),
        (&report, vec![a.join(REPORT_FILE)]),
    ];
    for (args, outputs) in commands {
        let o = sigterm_when_pid(args, catches_sigterm);
        assert_eq!(o.status.code(), Some(130), "{}: {}", args[0], text(&o));
        assert!(text(&o).contains("interrupted"), "{}: {}", args[0], text(&o));
        for written in outputs {
            assert!(
                !written.exists(),
                "{}: {} written: {}",
                args[0],
                written.display(),
                text(&o)
            );
        }
    }
    let o = run(&report);
    assert_eq!(o.status.code(), Some(0), "the results are intact: {}", text(&o));
}

/// `command` with every file it writes bounded to `bytes` (RLIMIT_FSIZE,
/// SIGXFSZ ignored): a write past the bound fails with EFBIG as on a full
/// disk, for the files that outgrow it only.
fn with_file_size_limit(mut command: Command, bytes: u64) -> Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: between fork and exec the closure calls only signal(2) and
    // setrlimit(2), which are async-signal-safe, and allocates nothing.
    unsafe {
        command.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let limit = libc::rlimit {
                rlim_cur: bytes as libc::rlim_t,
                rlim_max: bytes as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command
}

/// A final file that cannot be written whole (the batches fit, the
/// assembled variants.parquet does not) fails naming the file being
/// written, publishes nothing, leaves no temporary file, keeps the batches,
/// and the same command resumes to a clean run's results.
#[test]
fn a_final_file_that_does_not_fit_names_itself_and_the_run_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let args = short_run(&out, "20000", "2000", &[]);
    let args = strs(&args);
    // A batch's files are about 0.9 MB, the assembled samples file 2.7 MB,
    // the variants file 5.9 MB.
    let o = with_file_size_limit(grindmc(&args), 4 << 20).output().unwrap();
    let said = text(&o);
    assert_ne!(o.status.code(), Some(0), "{said}");
    assert!(said.contains("File too large"), "the system's reason: {said}");
    let reason_line = said.lines().find(|l| l.contains("File too large")).unwrap();
    let final_path = out.join(VARIANTS_FILE);
    assert!(
        reason_line.starts_with(&format!("error: {}", final_path.display())),
        "names the file written, not a batch it reads: {said}"
    );
    assert!(!out.join(RESULTS_MANIFEST).exists(), "nothing published: {said}");
    let leftovers: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp") || n == VARIANTS_FILE)
        .collect();
    assert!(leftovers.is_empty(), "no partial file left: {leftovers:?}");
    let last = out.join(WORK_DIR).join("batch-000009.sha256");
    assert!(last.exists(), "the batches are kept: {said}");
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("resumed: 10 completed batches"), "{}", text(&o));
    let clean = dir.path().join("clean");
    let c = run(&strs(&short_run(&clean, "20000", "2000", &[])));
    assert_eq!(c.status.code(), Some(0), "{}", text(&c));
    for file in [SEGMENTS_FILE, VARIANTS_FILE] {
        let (x, y) = (
            grindmc::output::parquet::read_table(&out.join(file)).unwrap(),
            grindmc::output::parquet::read_table(&clean.join(file)).unwrap(),
        );
        assert_eq!(x.batches, y.batches, "{file}: the resumed run's rows are a clean run's");
    }
}
