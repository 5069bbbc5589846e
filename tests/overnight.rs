//! Overnight robustness through the real binary: kill and resume, damaged
//! batches, interrupts, protected output folders, shards and merge,
//! --target-ci and --max-failed-fraction.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use arrow_array::{Array, Float64Array, RecordBatch};
use grindmc::output::description::RESULTS_REVISION;
use grindmc::output::files::WORK_DIR;
use grindmc::output::files::{SAMPLES_FILE, SEGMENTS_FILE, VARIANTS_FILE};
use grindmc::output::parquet::read_table;

use crate::common::{
    assert_same_results, copy_files, grindmc_cpu as grindmc, output_text as text, path_arg as s, run_cli as run,
    study_path,
};

const STUDY: &str = "kitchen-spout.toml";

fn study() -> String {
    study_path(STUDY).to_string_lossy().into_owned()
}

/// One table's rows as a single batch.
fn table(path: &Path) -> RecordBatch {
    let t = read_table(path).unwrap_or_else(|e| panic!("{e}"));
    arrow_select::concat::concat_batches(&t.schema, &t.batches).expect("concat")
}

fn reference(dir: &Path, variants: &str) -> PathBuf {
    let out = dir.join("reference");
    let o = run(&[
        "run",
        &study(),
        "--variants",
        variants,
        "--batch-size",
        "1000",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    out
}

fn complete_batches(out: &Path) -> usize {
    std::fs::read_dir(out.join(WORK_DIR)).map_or(0, |d| {
        d.filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().ends_with(".sha256"))
        })
        .count()
    })
}

/// Starts a run and waits until at least `batches` batches are durable.
fn start_and_wait(args: &[&str], out: &Path, batches: usize) -> Child {
    let mut child = grindmc(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let deadline = Instant::now() + Duration::from_secs(60);
    while complete_batches(out) < batches {
        assert!(Instant::now() < deadline, "no progress");
        if let Ok(Some(status)) = child.try_wait() {
            panic!("the run ended before it could be interrupted: {status}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

#[test]
fn killed_run_resumes_to_identical_results() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference(dir.path(), "800");
    let out = dir.path().join("killed");
    let args = [
        "run",
        &study(),
        "--variants",
        "800",
        "--batch-size",
        "40",
        "--out",
        s(&out),
    ];
    let mut child = start_and_wait(&args, &out, 3);
    child.kill().expect("SIGKILL");
    child.wait().unwrap();
    assert!(
        !out.join(SEGMENTS_FILE).exists(),
        "killed before the end: no final files"
    );
    let done = complete_batches(&out);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("resumed: {done} completed batches")),
        "{}",
        text(&o)
    );
    assert!(
        text(&o).contains(&format!("resuming: {} of 800 variants done", 40 * done)),
        "{}",
        text(&o)
    );
    assert!(!out.join(WORK_DIR).exists(), "the working folder is removed at the end");
    assert_same_results(&reference, &out, "");
}

#[test]
fn damaged_batch_is_recomputed_not_used() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference(dir.path(), "800");
    let out = dir.path().join("damaged");
    let args = [
        "run",
        &study(),
        "--variants",
        "800",
        "--batch-size",
        "40",
        "--out",
        s(&out),
    ];
    let mut child = start_and_wait(&args, &out, 3);
    child.kill().unwrap();
    child.wait().unwrap();
    let done = complete_batches(&out);
    // Truncate one finished batch file and flip a byte in another.
    let first = out.join(WORK_DIR).join("batch-000000.variants.parquet");
    let len = std::fs::metadata(&first).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&first)
        .unwrap()
        .set_len(len / 2)
        .unwrap();
    let second = out.join(WORK_DIR).join("batch-000001.samples.parquet");
    let mut bytes = std::fs::read(&second).unwrap();
    bytes[100] ^= 0xff;
    std::fs::write(&second, bytes).unwrap();
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("resumed: {} completed batches", done - 2)),
        "{}",
        text(&o)
    );
    assert_same_results(&reference, &out, "");
}

#[cfg(unix)]
#[test]
fn sigterm_stops_cleanly_and_the_run_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference(dir.path(), "800");
    let out = dir.path().join("term");
    let args = [
        "run",
        &study(),
        "--variants",
        "800",
        "--batch-size",
        "40",
        "--out",
        s(&out),
    ];
    let child = start_and_wait(&args, &out, 2);
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("run the same command again to resume"), "{stderr}");
    assert!(!out.join(SEGMENTS_FILE).exists());
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_same_results(&reference, &out, "");
}

#[test]
fn another_studys_results_are_protected() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let o = run(&["run", &study(), "--variants", "20", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let other = study_path("basin-mixer.toml");
    let o = run(&["run", s(&other), "--variants", "20", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    assert!(
        text(&o).contains("kitchen-spout") && text(&o).contains("--force"),
        "{}",
        text(&o)
    );
    // The same study with another seed is another result too.
    let o = run(&["run", &study(), "--variants", "20", "--seed", "9", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    let before = table(&out.join(SEGMENTS_FILE));
    assert_eq!(before.num_rows(), 10, "the old results are untouched");
    let o = run(&["run", s(&other), "--variants", "20", "--out", s(&out), "--force"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_eq!(table(&out.join(SEGMENTS_FILE)).num_rows(), 9);
    // Re-running the same study and seed is allowed.
    let o = run(&["run", s(&other), "--variants", "20", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
}

const REVISION_KEY: &str = "grindmc.results_revision";

/// Rewrites the results file `path` as if another grindmc had written it:
/// its `grindmc.results_revision` set to `revision`, or gone (`None`, a
/// file older than the key), in the key-value and Arrow schema metadata
/// alike. The values are kept.
fn with_results_revision(path: &Path, revision: Option<&str>) {
    with_metadata_value(path, REVISION_KEY, revision)
}

/// Rewrites `path` with the metadata key `key` set to `value` (removed
/// for `None`), in the file's and the Arrow schema's metadata alike.
fn with_metadata_value(path: &Path, key: &str, value: Option<&str>) {
    forge(path, Some((key, value)), |batch| batch);
}

/// `segments.parquet` with its first segment renamed and every metadata
/// key kept: a forged shard of the same study, seed and variant range.
fn with_first_segment_renamed(path: &Path) {
    forge(path, None, |batch| {
        let column = batch.schema().index_of("segment_name").unwrap();
        let names = batch
            .column(column)
            .as_any()
            .downcast_ref::<arrow_array::StringArray>()
            .unwrap();
        let renamed: arrow_array::StringArray = (0..names.len())
            .map(|i| Some(if i == 0 { "forged" } else { names.value(i) }))
            .collect();
        let mut columns = batch.columns().to_vec();
        columns[column] = std::sync::Arc::new(renamed);
        RecordBatch::try_new(batch.schema(), columns).unwrap()
    });
}

/// Rewrites the results file `path` as a forger with the arrow crates
/// would: `set` gives a metadata key its value (`None`: removed), in the
/// file's and the Arrow schema's metadata alike; `rows` edits each of its
/// record batches (the same columns).
fn forge(path: &Path, set: Option<(&str, Option<&str>)>, rows: impl Fn(RecordBatch) -> RecordBatch) {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use parquet::file::metadata::KeyValue;
    let builder = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(path).unwrap()).unwrap();
    let mut kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .cloned()
        .unwrap_or_default();
    kv.retain(|e| e.key != "ARROW:schema" && set.is_none_or(|(key, _)| e.key != key));
    let mut schema_meta = builder.schema().metadata().clone();
    if let Some((key, value)) = set {
        schema_meta.remove(key);
        if let Some(v) = value {
            kv.push(KeyValue::new(key.to_string(), v.to_string()));
            schema_meta.insert(key.to_string(), v.to_string());
        }
    }
    let schema = std::sync::Arc::new(builder.schema().as_ref().clone().with_metadata(schema_meta));
    let batches: Vec<RecordBatch> = builder.build().unwrap().map(|b| rows(b.unwrap())).collect();
    let props = parquet::file::properties::WriterProperties::builder()
        .set_key_value_metadata(Some(kv))
        .build();
    let file = std::fs::File::create(path).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(file, schema.clone(), Some(props)).unwrap();
    for b in batches {
        w.write(&RecordBatch::try_new(schema.clone(), b.columns().to_vec()).unwrap())
            .unwrap();
    }
    w.close().unwrap();
}

/// Batches integrated by a grindmc whose numbers differ (another results
/// revision, or one from before the revision was recorded) do not resume a
/// run: the result would be neither the old run nor the new. The refusal
/// names the revisions; `--force` starts over.
#[test]
fn batches_of_another_results_revision_do_not_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("old");
    let args = [
        "run",
        &study(),
        "--variants",
        "400",
        "--batch-size",
        "20",
        "--out",
        s(&out),
    ];
    let mut child = start_and_wait(&args, &out, 1);
    child.kill().expect("SIGKILL");
    child.wait().unwrap();
    let manifest = out.join(WORK_DIR).join("manifest.toml");
    let text_now = std::fs::read_to_string(&manifest).unwrap();
    let line = format!("results_revision = {RESULTS_REVISION}\n");
    assert!(text_now.contains(&line), "{text_now}");
    for (edited, there) in [
        (text_now.replace(&line, "results_revision = 7\n"), "7"),
        (text_now.replace(&line, ""), "0"),
    ] {
        std::fs::write(&manifest, edited).unwrap();
        let o = run(&args);
        assert_eq!(o.status.code(), Some(5), "{}", text(&o));
        let want = format!("results revision {there} (there) vs {RESULTS_REVISION} (now)");
        assert!(
            text(&o).contains(&want) && text(&o).contains("--force"),
            "{want}: {}",
            text(&o)
        );
        assert!(complete_batches(&out) >= 1, "the refused run's batches are kept");
    }
    let mut forced = args.to_vec();
    forced.push("--force");
    let o = run(&forced);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(!text(&o).contains("resum"), "--force starts over: {}", text(&o));
}

/// Finished results of another results revision are another run: the same
/// command refuses to call them complete (exit 5, naming the revisions), so
/// that a newer grindmc does not report the old numbers as its own.
#[test]
fn finished_results_of_another_results_revision_are_not_already_complete() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let args = ["run", &study(), "--variants", "20", "--out", s(&out)];
    let o = run(&args);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let o = run(&args);
    assert!(text(&o).contains("already complete"), "{}", text(&o));
    with_results_revision(&out.join(SEGMENTS_FILE), None);
    let o = run(&args);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("results revision 0 (there) vs {RESULTS_REVISION} (now)")),
        "{}",
        text(&o)
    );
}

fn shards(dir: &Path, n: u64, variants: &str) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let out = dir.join(format!("shard-{k}"));
            let o = run(&[
                "run",
                &study(),
                "--variants",
                variants,
                "--shard",
                &format!("{k}/{n}"),
                "--batch-size",
                "64",
                "--out",
                s(&out),
            ]);
            assert_eq!(o.status.code(), Some(0), "{}", text(&o));
            out
        })
        .collect()
}

#[test]
fn shards_merge_to_the_single_run() {
    let dir = tempfile::tempdir().unwrap();
    let reference = reference(dir.path(), "500");
    let parts = shards(dir.path(), 3, "500");
    let merged = dir.path().join("merged");
    let o = run(&["merge", s(&merged), s(&parts[2]), s(&parts[0]), s(&parts[1])]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_same_results(&reference, &merged, "");
    // The merged description names each backend and device once: the
    // three shards ran on the same CPU as the single run.
    let meta = |dir: &Path, key: &str| {
        read_table(&dir.join(SEGMENTS_FILE))
            .unwrap()
            .metadata
            .get(key)
            .map(str::to_string)
    };
    for key in ["grindmc.backend", "grindmc.device"] {
        let single = meta(&reference, key);
        assert!(single.as_deref().is_some_and(|v| !v.is_empty()), "{key}: {single:?}");
        assert_eq!(meta(&merged, key), single, "{key}");
    }
}

#[test]
fn merge_refuses_bad_shard_sets() {
    let dir = tempfile::tempdir().unwrap();
    let parts = shards(dir.path(), 3, "120");
    let out = dir.path().join("merged");
    let refuse = |args: Vec<&str>, needle: &str| {
        let mut full = vec!["merge", s(&out)];
        full.extend(args);
        let o = run(&full);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(needle), "expected `{needle}`: {}", text(&o));
        assert!(!text(&o).contains("panicked"));
        assert!(!out.join(SEGMENTS_FILE).exists(), "nothing written");
    };
    refuse(vec![s(&parts[0]), s(&parts[1])], "shards missing: 2/3");
    // The same shard twice is an overlap, an empty one too (2 variants in
    // 3 shards: shard 0/3 holds none).
    let tiny: Vec<PathBuf> = (0..3)
        .map(|k| {
            let out = dir.path().join(format!("tiny-{k}"));
            let o = run(&[
                "run",
                &study(),
                "--variants",
                "2",
                "--shard",
                &format!("{k}/3"),
                "--out",
                s(&out),
            ]);
            assert_eq!(o.status.code(), Some(0), "{}", text(&o));
            out
        })
        .collect();
    refuse(vec![s(&tiny[0]), s(&tiny[0]), s(&tiny[1]), s(&tiny[2])], "overlap");
    // Merged, the empty shard adds no device to the description.
    let tiny_merged = dir.path().join("tiny-merged");
    let o = run(&["merge", s(&tiny_merged), s(&tiny[0]), s(&tiny[1]), s(&tiny[2])]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let device = |d: &Path| {
        read_table(&d.join(SEGMENTS_FILE))
            .unwrap()
            .metadata
            .get("grindmc.device")
            .map(str::to_string)
    };
    assert_eq!(device(&tiny_merged), device(&tiny[1]), "the devices that integrated");
    // A gap in the middle is a missing shard, not an overlap.
    refuse(vec![s(&parts[0]), s(&parts[2])], "shards missing: 1/3");
    // A shard whose files say it ends short of its range (edited: `run`
    // refuses --target-ci with --shard), the manifest's check skipped.
    let incomplete = dir.path().join("incomplete");
    copy_files(&parts[2], &incomplete);
    for f in [SEGMENTS_FILE, VARIANTS_FILE, SAMPLES_FILE] {
        with_metadata_value(&incomplete.join(f), "grindmc.variant_end", Some("110"));
    }
    refuse(
        vec!["--no-verify", s(&parts[0]), s(&parts[1]), s(&incomplete)],
        "it is incomplete",
    );
    refuse(vec![s(&parts[0]), s(&parts[1]), s(&parts[1]), s(&parts[2])], "overlap");
    // A shard of another seed.
    let foreign_seed = dir.path().join("seed");
    let o = run(&[
        "run",
        &study(),
        "--variants",
        "120",
        "--shard",
        "2/3",
        "--seed",
        "5",
        "--out",
        s(&foreign_seed),
    ]);
    assert_eq!(o.status.code(), Some(0));
    refuse(vec![s(&parts[0]), s(&parts[1]), s(&foreign_seed)], "seed");
    // Into a folder that holds another seed's results: protected (exit 5).
    let o = run(&["merge", s(&foreign_seed), s(&parts[0]), s(&parts[1]), s(&parts[2])]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    assert!(
        text(&o).contains("seed") && text(&o).contains("--force"),
        "{}",
        text(&o)
    );
    // A shard computed by a grindmc of another results revision.
    let other_revision = dir.path().join("revision");
    copy_files(&parts[2], &other_revision);
    with_results_revision(&other_revision.join(SEGMENTS_FILE), Some("7"));
    refuse(
        vec!["--no-verify", s(&parts[0]), s(&parts[1]), s(&other_revision)],
        &format!("written by results revision 7, this grindmc writes revision {RESULTS_REVISION}"),
    );
    // A shard whose segments are named otherwise under the same study's
    // metadata (forged; the manifest's check skipped).
    let forged = dir.path().join("forged");
    copy_files(&parts[2], &forged);
    with_first_segment_renamed(&forged.join(SEGMENTS_FILE));
    refuse(
        vec!["--no-verify", s(&parts[0]), s(&parts[1]), s(&forged)],
        "different segments or sampled inputs",
    );
    // A shard split in another way.
    let halves = dir.path().join("half");
    let o = run(&[
        "run",
        &study(),
        "--variants",
        "120",
        "--shard",
        "1/2",
        "--out",
        s(&halves),
    ]);
    assert_eq!(o.status.code(), Some(0));
    refuse(vec![s(&parts[0]), s(&halves)], "shard count");
    // Corrupt and foreign Parquet files.
    let corrupt = dir.path().join("corrupt");
    std::fs::create_dir_all(&corrupt).unwrap();
    for f in [SEGMENTS_FILE, VARIANTS_FILE, SAMPLES_FILE] {
        std::fs::copy(parts[2].join(f), corrupt.join(f)).unwrap();
    }
    let seg = corrupt.join(SEGMENTS_FILE);
    let len = std::fs::metadata(&seg).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&seg)
        .unwrap()
        .set_len(len - 10)
        .unwrap();
    // Copied without its results.sha256: refused as unverified; with
    // --no-verify, the Parquet reader still finds the damage.
    refuse(vec![s(&parts[0]), s(&parts[1]), s(&corrupt)], "no results.sha256");
    refuse(vec!["--no-verify", s(&parts[0]), s(&parts[1]), s(&corrupt)], "corrupt");
    let foreign = dir.path().join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    let batch = RecordBatch::try_from_iter([(
        "x",
        std::sync::Arc::new(Float64Array::from(vec![1.0, 2.0])) as std::sync::Arc<dyn Array>,
    )])
    .unwrap();
    let file = std::fs::File::create(foreign.join(SEGMENTS_FILE)).unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    refuse(
        vec!["--no-verify", s(&parts[0]), s(&parts[1]), s(&foreign)],
        "not written by grindmc run",
    );
    refuse(
        vec![
            "--no-verify",
            s(&parts[0]),
            s(&parts[1]),
            s(&dir.path().join("nowhere")),
        ],
        "not a complete grindmc result",
    );
}

#[test]
fn target_ci_stops_when_every_interval_is_narrow_enough() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ci");
    let o = run(&[
        "run",
        &study(),
        "--variants",
        "4000",
        "--batch-size",
        "100",
        "--target-ci",
        "0.05",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("--target-ci 0.05 reached"), "{}", text(&o));
    let seg = table(&out.join(SEGMENTS_FILE));
    let n = seg
        .column_by_name("n_variants")
        .unwrap()
        .as_any()
        .downcast_ref::<arrow_array::UInt64Array>()
        .unwrap()
        .value(0);
    assert!(
        n > 100 && n < 4000 && n % 100 == 0,
        "stopped early at a batch boundary: {n}"
    );
    let lo = seg
        .column_by_name("p_loss_lo")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .clone();
    let hi = seg
        .column_by_name("p_loss_hi")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .clone();
    let expect = seg
        .column_by_name("expect_contact")
        .unwrap()
        .as_any()
        .downcast_ref::<arrow_array::BooleanArray>()
        .unwrap()
        .clone();
    for j in 0..seg.num_rows() {
        if expect.value(j) {
            assert!(hi.value(j) - lo.value(j) <= 0.05, "segment {j}");
        }
    }
    // One batch fewer would not have met the target (else it would have stopped there).
    let fewer = dir.path().join("fewer");
    let o = run(&[
        "run",
        &study(),
        "--variants",
        &(n - 100).to_string(),
        "--batch-size",
        "100",
        "--out",
        s(&fewer),
    ]);
    assert_eq!(o.status.code(), Some(0));
    let seg = table(&fewer.join(SEGMENTS_FILE));
    let lo = seg
        .column_by_name("p_loss_lo")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .clone();
    let hi = seg
        .column_by_name("p_loss_hi")
        .unwrap()
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .clone();
    assert!((0..seg.num_rows()).any(|j| expect.value(j) && hi.value(j) - lo.value(j) > 0.05));
}

#[test]
fn too_many_failed_variants_fail_the_run_with_their_reason() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("fragile.toml");
    let text_in = std::fs::read_to_string(study_path("validation/case3-static.toml")).unwrap();
    std::fs::write(
        &file,
        text_in.replace("warmup = 0.0", "warmup = 0.0\nmax_displacement = 1.0e-5"),
    )
    .unwrap();
    let out = dir.path().join("res");
    let o = run(&[
        "run",
        s(&file),
        "--variants",
        "10",
        "--max-failed-fraction",
        "0.5",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o));
    assert!(
        text(&o).contains("10 in hold (displacement bound exceeded)"),
        "{}",
        text(&o)
    );
    assert!(out.join(SEGMENTS_FILE).exists(), "results are still written");
    let o = run(&[
        "run",
        s(&file),
        "--variants",
        "10",
        "--out",
        s(&out),
        "--force",
        "--max-failed-fraction",
        "1",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "with the limit at 1 failures are reported, not fatal: {}",
        text(&o)
    );
}

#[test]
fn bad_shard_arguments_are_rejected() {
    for bad in ["3/3", "1", "a/4", "0/0"] {
        let o = run(&["run", &study(), "--shard", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", text(&o));
    }
    let o = run(&["run", &study(), "--shard", "0/2", "--target-ci", "0.1"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
}
