//! A results folder trusted no more than user input (issue 40): batches of
//! another run, symlinks grindmc did not make, files that are no files,
//! manifests it did not write, and outputs over results.

use std::path::Path;

use grindmc::output::files::{RESULTS_MANIFEST, SAMPLES_FILE, VARIANTS_FILE, WORK_DIR};

use crate::common::{output_text as text, path_arg as s, read_batch, run_cli as run, study_path};

const STUDY: &str = "kitchen-spout.toml";

fn study() -> String {
    study_path(STUDY).to_string_lossy().into_owned()
}

/// A run of 200 variants in batches of 50 into `out` with `seed`.
fn run_200(out: &Path, seed: &str) -> std::process::Output {
    run_200_with(out, seed, &[])
}

/// [`run_200`] with `extra` arguments.
fn run_200_with(out: &Path, seed: &str, extra: &[&str]) -> std::process::Output {
    let path = study();
    let mut args = vec![
        "run",
        &path,
        "--variants",
        "200",
        "--batch-size",
        "50",
        "--seed",
        seed,
        "--keep",
        "all",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// A run of seed `seed` whose four batches stay in its working folder
/// (a folder stands where sensitivity.parquet goes, so assembly fails).
fn unfinished_run(out: &Path, seed: &str) {
    let blocker = out.join("sensitivity.parquet").join("blocker");
    std::fs::create_dir_all(&blocker).unwrap();
    let o = run_200(out, seed);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(out.join(WORK_DIR).join("batch-000001.sha256").exists(), "{}", text(&o));
    std::fs::remove_dir_all(out.join("sensitivity.parquet")).unwrap();
}

#[test]
fn a_batch_of_another_seed_is_integrated_again_not_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let (other, mine, clean) = (
        dir.path().join("seed2"),
        dir.path().join("seed1"),
        dir.path().join("clean"),
    );
    unfinished_run(&other, "2");
    unfinished_run(&mine, "1");
    // Batch 1 of the seed-2 run, checksums and all, copied over batch 1 of the seed-1 run.
    // Every file of the batch: its variants, samples, stations (the study has [surface]) and checksums.
    for entry in std::fs::read_dir(other.join(WORK_DIR)).unwrap() {
        let name = entry.unwrap().file_name();
        if name.to_string_lossy().starts_with("batch-000001.") {
            std::fs::copy(other.join(WORK_DIR).join(&name), mine.join(WORK_DIR).join(&name)).unwrap();
        }
    }
    assert!(other.join(WORK_DIR).join("batch-000001.stations.parquet").exists());
    let resumed = run_200(&mine, "1");
    assert_eq!(resumed.status.code(), Some(0), "{}", text(&resumed));
    let said = text(&resumed);
    assert!(
        said.contains("batch 1 is not this run's") && said.contains("seed"),
        "{said}"
    );
    assert!(said.contains("resumed: 3 completed batches"), "{said}");
    let o = run_200(&clean, "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    for file in [SAMPLES_FILE, VARIANTS_FILE] {
        assert_eq!(
            read_batch(&mine.join(file)),
            read_batch(&clean.join(file)),
            "{file}: the resumed seed-1 run must equal a clean one"
        );
    }
    assert!(mine.join(RESULTS_MANIFEST).exists());
}

/// `grindmc args…`, killed and failed after `seconds` (a hang is a failure,
/// not a stuck test).
fn run_within(args: &[&str], seconds: u64) -> std::process::Output {
    crate::common::output_within(crate::common::grindmc_cpu(args), seconds)
}

/// A finished run of 200 variants in `dir/NAME`.
fn finished(dir: &Path, name: &str) -> std::path::PathBuf {
    let out = dir.join(name);
    let o = run_200(&out, "1");
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    out
}

#[cfg(unix)]
#[test]
fn a_link_at_the_lock_or_the_working_folder_is_refused_and_nothing_outside_is_written() {
    use grindmc::output::files::LOCK_FILE;
    use std::os::unix::fs::symlink;
    let dir = tempfile::tempdir().unwrap();
    let outside_file = dir.path().join("precious.txt");
    std::fs::write(&outside_file, "keep me").unwrap();
    let outside_dir = dir.path().join("elsewhere");
    std::fs::create_dir(&outside_dir).unwrap();

    // A folder holding a link at `name` to `target`: the run refuses it as bad input, naming it.
    let refused_with_a_link = |folder: &str, name: &str, target: &Path| {
        let out = dir.path().join(folder);
        std::fs::create_dir(&out).unwrap();
        symlink(target, out.join(name)).unwrap();
        let o = run_200(&out, "1");
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(
            text(&o).contains(name) && text(&o).contains("symbolic link"),
            "{}",
            text(&o)
        );
    };
    refused_with_a_link("a", LOCK_FILE, &outside_file);
    assert_eq!(std::fs::read_to_string(&outside_file).unwrap(), "keep me");
    refused_with_a_link("b", WORK_DIR, &outside_dir);
    assert_eq!(
        std::fs::read_dir(&outside_dir).unwrap().count(),
        0,
        "nothing written outside"
    );
    // A results file linked out of the folder: the run does not write through it.
    refused_with_a_link("c", grindmc::output::files::SEGMENTS_FILE, &outside_file);
    assert_eq!(std::fs::read_to_string(&outside_file).unwrap(), "keep me");
}

#[cfg(unix)]
#[test]
fn a_manifest_of_dev_zero_a_fifo_or_a_linked_file_ends_at_once_with_bad_input() {
    use grindmc::output::files::SEGMENTS_FILE;
    use std::os::unix::fs::symlink;
    let dir = tempfile::tempdir().unwrap();
    let a = finished(dir.path(), "a");
    let b = finished(dir.path(), "b");
    let manifest = a.join(RESULTS_MANIFEST);
    let original = std::fs::read_to_string(&manifest).unwrap();
    // `report A` and `compare A B` each end within 60 s as bad input, saying `says`.
    let compare_out = dir.path().join("cmp.parquet");
    let each_refuses = |says: &str| {
        let commands: [&[&str]; 2] = [&["report", s(&a)], &["compare", s(&a), s(&b), "--out", s(&compare_out)]];
        for args in commands {
            let o = run_within(args, 60);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
            assert!(text(&o).contains(says), "{}", text(&o));
        }
    };
    // 1: the manifest is a link to /dev/zero.
    std::fs::remove_file(&manifest).unwrap();
    symlink("/dev/zero", &manifest).unwrap();
    each_refuses(RESULTS_MANIFEST);
    // 2: a listed file is a FIFO (opening and reading it would block for ever).
    std::fs::remove_file(&manifest).unwrap();
    std::fs::write(&manifest, &original).unwrap();
    std::fs::rename(a.join(SEGMENTS_FILE), dir.path().join("segments.moved")).unwrap();
    let status = std::process::Command::new("mkfifo")
        .arg(a.join(SEGMENTS_FILE))
        .status()
        .unwrap();
    assert!(status.success());
    each_refuses("not a regular file");
    // 3: a listed file is a link to /dev/zero.
    std::fs::remove_file(a.join(SEGMENTS_FILE)).unwrap();
    symlink("/dev/zero", a.join(SEGMENTS_FILE)).unwrap();
    each_refuses("symbolic link");
}

#[test]
fn the_manifest_is_rewritten_from_grindmcs_own_lines_and_reads_as_sha256sum_writes_it() {
    let dir = tempfile::tempdir().unwrap();
    let a = finished(dir.path(), "a");
    let manifest = a.join(RESULTS_MANIFEST);
    let original = std::fs::read_to_string(&manifest).unwrap();
    // sha256sum's binary mode (`*`) and upper-case digests are the same checksums.
    let binary: String = original
        .lines()
        .map(|l| {
            let (sum, name) = l.split_once("  ").unwrap();
            format!("{} *{name}\n", sum.to_uppercase())
        })
        .collect();
    std::fs::write(&manifest, &binary).unwrap();
    let o = run(&["report", s(&a)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // A sweep beside the run: its entry must survive the run's rewrite.
    let path = study();
    let o = run(&[
        "sweep",
        &path,
        "--param",
        "path.wheel_speed=30:31:2",
        "--variants",
        "20",
        "--seed",
        "1",
        "--out",
        s(&a),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let with_sweep = std::fs::read_to_string(&manifest).unwrap();
    let sweep_line = with_sweep
        .lines()
        .find(|l| l.ends_with("  sweep.parquet"))
        .expect("the sweep's entry")
        .to_string();
    // Lines grindmc did not write are not carried into the manifest it
    // rewrites: a foreign file, garbage, a grindmc name with no file there
    // and a second line for the sweep's file.
    let zeros = "0".repeat(64);
    let forged =
        format!("{with_sweep}{zeros}  notes.txt\nnot a checksum line\n{zeros}  tune.parquet\n{zeros}  sweep.parquet\n");
    std::fs::write(&manifest, forged).unwrap();
    let o = run(&[
        "run",
        &path,
        "--variants",
        "100",
        "--batch-size",
        "50",
        "--keep",
        "all",
        "--force",
        "--out",
        s(&a),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let rewritten = std::fs::read_to_string(&manifest).unwrap();
    assert!(
        !rewritten.contains("notes.txt") && !rewritten.contains("not a checksum"),
        "{rewritten}"
    );
    assert!(!rewritten.contains("tune.parquet"), "{rewritten}");
    let sweeps: Vec<&str> = rewritten.lines().filter(|l| l.ends_with("sweep.parquet")).collect();
    assert_eq!(
        sweeps,
        [sweep_line.as_str()],
        "the sweep's own entry, once: {rewritten}"
    );
    let o = run(&["report", s(&a)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
}

#[test]
fn compare_never_writes_over_results_nor_both_outputs_into_one_file() {
    use grindmc::output::files::SEGMENTS_FILE;
    let dir = tempfile::tempdir().unwrap();
    let a = finished(dir.path(), "a");
    let b = a.clone();
    let before = std::fs::read(a.join(SEGMENTS_FILE)).unwrap();
    let refused = |out: &Path, says: &str| {
        let o = run(&["compare", s(&a), s(&b), "--out", s(out)]);
        assert_eq!(o.status.code(), Some(2), "--out {}: {}", out.display(), text(&o));
        assert!(text(&o).contains(says), "--out {}: {}", out.display(), text(&o));
    };
    refused(&a.join(SEGMENTS_FILE), "never writes over results");
    refused(&a.join("report.parquet"), "never writes over results"); // its page: report.html
    refused(&dir.path().join("x.html"), "must end in .parquet");
    refused(dir.path(), "is a folder");
    refused(
        &dir.path().join("no/such/c.parquet"),
        "does not exist (compare creates no folders)",
    );
    assert_eq!(
        std::fs::read(a.join(SEGMENTS_FILE)).unwrap(),
        before,
        "A's results are left alone"
    );
    let o = run(&["report", s(&a)]);
    assert_eq!(o.status.code(), Some(0), "A still verifies: {}", text(&o));
    let fine = dir.path().join("a-vs-a.parquet");
    let o = run(&["compare", s(&a), s(&b), "--out", s(&fine)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(fine.exists() && fine.with_extension("html").exists());
}

#[test]
fn report_of_a_corrupted_file_read_without_verification_is_bad_input() {
    use grindmc::output::files::SEGMENTS_FILE;
    let dir = tempfile::tempdir().unwrap();
    let a = finished(dir.path(), "a");
    // Not Parquet any more: the footer's magic overwritten.
    let file = a.join(SEGMENTS_FILE);
    let mut bytes = std::fs::read(&file).unwrap();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(b"XXXX");
    std::fs::write(&file, bytes).unwrap();
    let o = run(&["report", s(&a), "--no-verify"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains(SEGMENTS_FILE), "{}", text(&o));
}

/// A segment name with an escape sequence in a results file (grindmc's
/// studies refuse such names, so only a forged file holds one) is refused
/// as bad input, not printed: `ESC[2J` would clear the terminal of whoever
/// runs the report.
#[test]
fn a_forged_segment_name_with_control_characters_is_refused_not_printed() {
    use arrow_array::{Array, ArrayRef, RecordBatch, StringArray};
    use grindmc::output::files::SEGMENTS_FILE;
    let dir = tempfile::tempdir().unwrap();
    let a = finished(dir.path(), "a");
    let file = a.join(SEGMENTS_FILE);
    let batch = read_batch(&file);
    let forged: ArrayRef = {
        let names = batch.column_by_name("segment_name").unwrap();
        let names = names.as_any().downcast_ref::<StringArray>().unwrap();
        let mut values: Vec<String> = (0..names.len()).map(|r| names.value(r).to_string()).collect();
        values[1] = "tip\u{1b}[2J\u{202e}".to_string();
        std::sync::Arc::new(StringArray::from(values))
    };
    let at = batch.schema().index_of("segment_name").unwrap();
    let mut columns = batch.columns().to_vec();
    columns[at] = forged;
    let forged_batch = RecordBatch::try_new(batch.schema(), columns).unwrap();
    // The file's own metadata kept: only the name is forged.
    let kv = {
        use parquet::file::reader::FileReader;
        let reader = parquet::file::reader::SerializedFileReader::new(std::fs::File::open(&file).unwrap()).unwrap();
        reader.metadata().file_metadata().key_value_metadata().cloned()
    };
    let props = parquet::file::properties::WriterProperties::builder()
        .set_key_value_metadata(kv)
        .build();
    let out = std::fs::File::create(&file).unwrap();
    let mut writer = parquet::arrow::ArrowWriter::try_new(out, forged_batch.schema(), Some(props)).unwrap();
    writer.write(&forged_batch).unwrap();
    writer.close().unwrap();
    let o = run(&["report", s(&a), "--no-verify"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("segment_name") && text(&o).contains(SEGMENTS_FILE),
        "{}",
        text(&o)
    );
    assert!(
        !text(&o).contains('\u{1b}') && !text(&o).contains('\u{202e}'),
        "printed raw: {:?}",
        text(&o)
    );
}

/// The identical re-run of a finished run says "already complete" only of
/// results that verify: with a result file cut short (found by the folder
/// fuzzer) it said so, printed nothing recomputed, and then failed on the
/// file. Now it refuses as a conflict, naming the file, and `--force`
/// computes the results again.
#[test]
fn a_finished_run_with_a_damaged_file_is_not_already_complete() {
    use grindmc::output::files::PART_FILE;
    let dir = tempfile::tempdir().unwrap();
    let a = finished(dir.path(), "a");
    let file = std::fs::OpenOptions::new().write(true).open(a.join(PART_FILE)).unwrap();
    file.set_len(0).unwrap();
    let o = run_200(&a, "1");
    let said = text(&o);
    assert_eq!(o.status.code(), Some(5), "{said}");
    assert!(!said.contains("already complete"), "{said}");
    assert!(said.contains(PART_FILE) && said.contains("--force"), "{said}");
    let forced = run_200_with(&a, "1", &["--force"]);
    assert_eq!(forced.status.code(), Some(0), "{}", text(&forced));
    let again = run_200(&a, "1");
    assert_eq!(again.status.code(), Some(0), "{}", text(&again));
    assert!(text(&again).contains("already complete"), "{}", text(&again));
}
