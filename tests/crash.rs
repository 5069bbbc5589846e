//! Crash tests: SIGKILL (no handler runs, nothing is flushed) at several
//! moments of a run's assembly and of a merge. Whatever moment the kill
//! lands in, the same command run again ends with the results an
//! uninterrupted run gives, bit for bit, and never publishes a partial
//! folder.

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use grindmc::output::files::{LOCK_FILE, RESULTS_MANIFEST, WORK_DIR};

use crate::common::{
    assert_same_results, grindmc_cpu as grindmc, output_text as text, path_arg as s, run_cli as run, short_run, strs,
};

/// Batches of 2 000 variants: 50 per shard, so that assembly and merge
/// take long enough to be hit at several moments.
const VARIANTS: &str = "200000";
const BATCHES_PER_SHARD: usize = 50;

/// The short study at a coarse step: cheap batches, a long assembly.
fn args(out: &Path, shard: Option<&str>) -> Vec<String> {
    match shard {
        Some(k) => short_run(out, VARIANTS, "2000", &["--shard", k]),
        None => short_run(out, VARIANTS, "2000", &[]),
    }
}

fn durable_batches(out: &Path) -> usize {
    std::fs::read_dir(out.join(WORK_DIR)).map_or(0, |d| {
        d.filter_map(Result::ok)
            .filter(|e| e.file_name().to_string_lossy().ends_with(".sha256"))
            .count()
    })
}

fn spawn(args: &[&str]) -> Child {
    grindmc(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn grindmc")
}

/// Waits until `ready` holds (or the child ended), within two minutes.
fn wait_until(child: &mut Child, ready: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ready() && child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "never ready");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// SIGKILLs `child` `delay` after now; true when it was still running.
fn kill_after(mut child: Child, delay: Duration) -> bool {
    let end = Instant::now() + delay;
    while Instant::now() < end {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let running = child.try_wait().unwrap().is_none();
    child.kill().unwrap();
    child.wait().unwrap();
    running
}

/// A folder that says it is published (its manifest is there) must be
/// whole: the same command then finds it complete.
fn assert_published_or_absent(out: &Path, args: &[&str], when: &str) {
    if out.join(RESULTS_MANIFEST).exists() {
        let o = run(args);
        assert_eq!(o.status.code(), Some(0), "{when}: {}", text(&o));
        assert!(
            text(&o).contains("already complete"),
            "{when}: a published folder is whole: {}",
            text(&o)
        );
    }
}

/// Kill moments after the start of a phase: at once, then spread over the
/// assembly (about a second on two cores in the test build).
const DELAYS_MS: [u64; 6] = [0, 40, 120, 300, 700, 1500];

#[test]
fn kills_during_assembly_and_merge_resume_to_an_uninterrupted_runs_results() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("reference");
    let o = run(&strs(&args(&reference, None)));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));

    // Shard 0: killed as its last batch becomes durable (the assembly
    // starts), then killed again at later moments of each resumed assembly.
    let shard: Vec<PathBuf> = (0..2).map(|k| dir.path().join(format!("shard{k}"))).collect();
    let shard0 = args(&shard[0], Some("0/2"));
    let mut child = spawn(&strs(&shard0));
    wait_until(&mut child, || durable_batches(&shard[0]) >= BATCHES_PER_SHARD);
    let mut hits = usize::from(kill_after(child, Duration::ZERO));
    for ms in DELAYS_MS {
        let when = format!("shard 0, killed {ms} ms into a resumed assembly");
        assert_published_or_absent(&shard[0], &strs(&shard0), &when);
        hits += usize::from(kill_after(spawn(&strs(&shard0)), Duration::from_millis(ms)));
    }
    for (k, shard_dir) in shard.iter().enumerate() {
        let o = run(&strs(&args(shard_dir, Some(&format!("{k}/2")))));
        assert_eq!(o.status.code(), Some(0), "shard {k}: {}", text(&o));
    }

    // The merge: killed once its lock is taken, and at later moments; a
    // merge that was killed, or that finished, is merged again.
    let merged = dir.path().join("merged");
    let merge = ["merge", s(&merged), s(&shard[0]), s(&shard[1])];
    let locked = || {
        !std::fs::read_to_string(merged.join(LOCK_FILE))
            .unwrap_or_default()
            .is_empty()
    };
    for ms in DELAYS_MS {
        let mut child = spawn(&merge);
        wait_until(&mut child, locked);
        hits += usize::from(kill_after(child, Duration::from_millis(ms)));
        if merged.join(RESULTS_MANIFEST).exists() {
            assert_same_results(&merged, &reference, &format!("merge, killed {ms} ms after its lock"));
        }
    }
    let o = run(&merge);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        hits >= 6,
        "only {hits} of the kills landed while a command ran: the test hit nothing"
    );
    assert_same_results(&merged, &reference, "merge after kills");
}
