//! Golden results: every study in `studies/` run through the real binary at a
//! small variant count must give the same values, bit for bit, as the
//! recorded digests in `tests/golden/results.tsv`.
//!
//! The digests were recorded from the code before a refactoring; a change
//! that moves code without changing behaviour must leave every one of them
//! intact. A deliberate change of results (a model fix, a new sampling
//! stream) re-records them with `GRINDMC_BLESS_GOLDEN=1 cargo test golden`
//! and says why in its commit. Such a change also raises `RESULTS_REVISION`
//! (`src/output/description.rs`), so that batches and shards of the old
//! numbers are neither resumed nor merged with the new: the file records
//! the revision its digests were made under, and re-recording changed
//! digests under the same revision is refused.
//!
//! Each column is digested separately (SHA-256 over its values' bytes, a
//! marker for nulls), so a failure names the file and column that changed.
//! The files are read with the `parquet` crate directly, not with grindmc's
//! own reader, so the check does not depend on the code it guards.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::Path;
use std::process::Command;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, UInt32Type, UInt64Type};
use arrow_array::{Array, ArrayRef};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use sha2::{Digest, Sha256};

use crate::common::fixed_step_study;

/// The studies and the variant counts they are recorded at: enough variants
/// that every segment sees contact loss and the sensitivity has ranks.
/// (study, variants, `--sampling`; "" for the study's own design). No
/// study in `studies/` asks for Latin hypercube or Sobol' points, so the
/// short study runs once under each as well.
const STUDIES: &[(&str, u64, &str)] = &[
    ("basin-mixer.toml", 48, ""),
    ("kitchen-spout.toml", 48, ""),
    ("bench/basin-mixer-short.toml", 64, ""),
    ("bench/basin-mixer-short.toml", 64, "lhs"),
    ("bench/basin-mixer-short.toml", 64, "sobol"),
    ("validation/case1-frequency-response.toml", 4, ""),
    ("validation/case2-onset.toml", 40, ""),
    ("validation/case3-static.toml", 8, ""),
    ("validation/case3-static-nonlinear.toml", 8, ""),
    ("validation/case4-free-decay.toml", 4, ""),
];

const FILES: &[&str] = &[
    "segments.parquet",
    "part.parquet",
    "variants.parquet",
    "samples.parquet",
    "sensitivity.parquet",
];

const SEED: &str = "7";

fn golden_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/results.tsv")
}

/// Digest of one column's values: type-tagged bytes per row, 0xFF for null.
fn column_digest(column: &ArrayRef) -> String {
    let mut h = Sha256::new();
    h.update(format!("{:?}", column.data_type()).as_bytes());
    for row in 0..column.len() {
        if column.is_null(row) {
            h.update([0xFF]);
            continue;
        }
        h.update([0x00]);
        match column.data_type() {
            DataType::Float64 => h.update(column.as_primitive::<Float64Type>().value(row).to_bits().to_le_bytes()),
            DataType::UInt64 => h.update(column.as_primitive::<UInt64Type>().value(row).to_le_bytes()),
            DataType::UInt32 => h.update(column.as_primitive::<UInt32Type>().value(row).to_le_bytes()),
            DataType::Boolean => h.update([column.as_boolean().value(row) as u8]),
            DataType::Utf8 => {
                let s = column.as_string::<i32>().value(row);
                h.update((s.len() as u64).to_le_bytes());
                h.update(s.as_bytes());
            }
            other => panic!("golden digest: column type {other:?} not handled"),
        }
    }
    h.finalize().iter().take(12).map(|b| format!("{b:02x}")).collect()
}

/// `variants.parquet`'s rows by variant, then segment: the digests were
/// recorded in that order, and the file's own order (by segment, then
/// variant) is checked by `parquet_output`; the digests guard the values.
fn in_variant_order(batch: &arrow_array::RecordBatch) -> arrow_array::RecordBatch {
    let column = |name: &str| batch.column_by_name(name).expect(name).clone();
    let (variant, segment) = (column("variant"), column("segment"));
    let (variant, segment) = (
        variant.as_primitive::<UInt64Type>(),
        segment.as_primitive::<UInt32Type>(),
    );
    let mut order: Vec<u32> = (0..batch.num_rows() as u32).collect();
    order.sort_by_key(|&r| (variant.value(r as usize), segment.value(r as usize)));
    let indices = arrow_array::UInt32Array::from(order);
    let columns = batch
        .columns()
        .iter()
        .map(|c| arrow_select::take::take(c.as_ref(), &indices, None).expect("take"))
        .collect();
    arrow_array::RecordBatch::try_new(batch.schema(), columns).expect("batch")
}

/// `file/column` → `rows digest` for every column of every result file.
fn digests(dir: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    for file in FILES {
        let path = dir.join(file);
        let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(&path).expect("result file"))
            .expect("parquet footer")
            .build()
            .expect("reader");
        let batches: Vec<_> = reader.collect::<Result<_, _>>().expect("batches");
        let schema = batches[0].schema();
        let all = arrow_select::concat::concat_batches(&schema, &batches).expect("concat");
        let all = if *file == "variants.parquet" {
            in_variant_order(&all)
        } else {
            all
        };
        for (field, column) in schema.fields().iter().zip(all.columns()) {
            out.insert(
                format!("{file}/{}", field.name()),
                format!("{} {}", column.len(), column_digest(column)),
            );
        }
    }
    out
}

fn run_study(study: &str, variants: u64, sampling: &str, out: &Path) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_grindmc"));
    // A study on `time_step = "auto"` runs at the fixed step the faucet
    // studies had when their digests were recorded: the digests guard the
    // code's numbers; the step `auto` would choose at 48 variants is the
    // pilot's business (tests/auto_step.rs).
    command.arg("run").arg(fixed_step_study(study)).args([
        "--variants",
        &variants.to_string(),
        "--seed",
        SEED,
        "--backend",
        "cpu",
    ]);
    if !sampling.is_empty() {
        command.args(["--sampling", sampling]);
    }
    let o = command
        .arg("--out")
        .arg(out)
        .env("WGPU_BACKEND", "metal")
        .output()
        .expect("run grindmc");
    assert!(
        o.status.success(),
        "{study}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The results revision a run's files say they were computed under
/// (`grindmc.results_revision` in `segments.parquet`'s key-value metadata).
fn results_revision(dir: &Path) -> String {
    let path = dir.join("segments.parquet");
    let builder =
        ParquetRecordBatchReaderBuilder::try_new(File::open(&path).expect("segments.parquet")).expect("parquet footer");
    let metadata = builder.metadata().file_metadata().key_value_metadata();
    let entry = metadata
        .into_iter()
        .flatten()
        .find(|kv| kv.key == "grindmc.results_revision");
    entry.and_then(|kv| kv.value.clone()).expect("grindmc.results_revision")
}

/// Every study's digests, and the one results revision all their files carry.
fn current() -> (BTreeMap<String, String>, String) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut all = BTreeMap::new();
    let mut revisions = std::collections::BTreeSet::new();
    for (k, (study, variants, sampling)) in STUDIES.iter().enumerate() {
        let out = tmp.path().join(k.to_string());
        run_study(study, *variants, sampling, &out);
        let label = match *sampling {
            "" => study.to_string(),
            s => format!("{study} --sampling {s}"),
        };
        for (key, value) in digests(&out) {
            all.insert(format!("{label}\t{key}"), value);
        }
        revisions.insert(results_revision(&out));
    }
    assert_eq!(revisions.len(), 1, "one binary, one results revision: {revisions:?}");
    (all, revisions.pop_first().unwrap())
}

const REVISION_LINE: &str = "# results revision ";

/// The results revision recorded in the file's header, if any.
fn recorded_revision(text: &str) -> Option<&str> {
    text.lines()
        .find_map(|l| l.strip_prefix(REVISION_LINE)?.split_whitespace().next())
}

fn parse(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| {
            let mut parts = l.rsplitn(2, '\t');
            let value = parts.next().expect("digest").to_string();
            let key = parts.next().expect("key").to_string();
            (key, value)
        })
        .collect()
}

#[test]
fn every_study_gives_the_recorded_results_bit_for_bit() {
    let (now, revision) = current();
    let recorded_text = std::fs::read_to_string(golden_path()).unwrap_or_default();
    let recorded = parse(&recorded_text);
    if std::env::var_os("GRINDMC_BLESS_GOLDEN").is_some() {
        // New columns or studies are not a change of results; a digest that
        // differs or goes is.
        let changed = recorded.iter().any(|(k, v)| now.get(k) != Some(v));
        assert!(
            !changed || recorded_revision(&recorded_text) != Some(revision.as_str()),
            "the results changed under results revision {revision}, the one their digests were recorded \
             with: raise RESULTS_REVISION in src/output/description.rs, then re-record"
        );
        let mut text = String::from("# study\tfile/column\trows digest (tests/golden.rs; seed 7, CPU engine)\n");
        text.push_str(&format!(
            "{REVISION_LINE}{revision} (grindmc.results_revision of the files: raised whenever these digests change)\n"
        ));
        for (k, v) in &now {
            text.push_str(&format!("{k}\t{v}\n"));
        }
        std::fs::create_dir_all(golden_path().parent().unwrap()).unwrap();
        std::fs::write(golden_path(), text).unwrap();
        return;
    }
    assert!(!recorded.is_empty(), "tests/golden/results.tsv: no digests");
    let mut problems = Vec::new();
    if recorded_revision(&recorded_text) != Some(revision.as_str()) {
        problems.push(format!(
            "results revision {revision} (recorded {}): re-record with GRINDMC_BLESS_GOLDEN=1",
            recorded_revision(&recorded_text).unwrap_or("none")
        ));
    }
    for (key, want) in &recorded {
        match now.get(key) {
            None => problems.push(format!("{key}: column missing")),
            Some(got) if got != want => problems.push(format!("{key}: {got} (recorded {want})")),
            Some(_) => {}
        }
    }
    for key in now.keys().filter(|k| !recorded.contains_key(*k)) {
        problems.push(format!("{key}: new column, not recorded"));
    }
    assert!(problems.is_empty(), "results changed:\n{}", problems.join("\n"));
}

#[test]
fn the_digest_sees_a_single_bit() {
    let a: ArrayRef = std::sync::Arc::new(arrow_array::Float64Array::from(vec![1.0, 2.0]));
    let b: ArrayRef = std::sync::Arc::new(arrow_array::Float64Array::from(vec![
        1.0,
        f64::from_bits(2.0f64.to_bits() ^ 1),
    ]));
    let c: ArrayRef = std::sync::Arc::new(arrow_array::Float64Array::from(vec![Some(1.0), None]));
    assert_ne!(column_digest(&a), column_digest(&b));
    assert_ne!(column_digest(&a), column_digest(&c));
}
