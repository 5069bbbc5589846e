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
    let path = study();
    run(&[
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
    ])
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
    for suffix in ["variants.parquet", "samples.parquet", "sha256"] {
        let name = format!("batch-000001.{suffix}");
        std::fs::copy(other.join(WORK_DIR).join(&name), mine.join(WORK_DIR).join(&name)).unwrap();
    }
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
