//! Shared fixtures: the studies in `studies/` and a helper to run them.

use std::path::{Path, PathBuf};

use arrow_array::{Array, Float64Array, UInt32Array};

use grindmc::app::{simulate, RunResults};
use grindmc::engine::cpu::CpuEngine;
use grindmc::output::parquet::read_table;
use grindmc::study::Study;

pub fn study_path(relative: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("studies").join(relative)
}

/// The step the faucet studies had before they moved to `time_step =
/// "auto"`, the line [`fixed_step_study`] gives them.
pub const FIXED_STEP_LINE: &str = "time_step = 1.0e-4        # s; the fixed step of the run-path tests";

/// A study of `studies/` at the fixed step of [`FIXED_STEP_LINE`] instead
/// of `time_step = "auto"`, written once under the target's temporary
/// folder: for tests of the run's path (refusals, signals, shards, locks),
/// which a time-step pilot would only precede and slow down. A study on a
/// fixed step already is returned as it is.
pub fn fixed_step_study(relative: &str) -> PathBuf {
    let original = study_path(relative);
    let text = std::fs::read_to_string(&original).expect("study file readable");
    let Some(line) = text
        .lines()
        .find(|l| l.trim_start().starts_with("time_step = \"auto\""))
    else {
        return original;
    };
    let fixed = text.replacen(line, FIXED_STEP_LINE, 1);
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("fixed-step")
        .join(relative);
    std::fs::create_dir_all(path.parent().unwrap()).expect("the fixed-step folder");
    if std::fs::read_to_string(&path).ok().as_deref() != Some(fixed.as_str()) {
        // Tests run in parallel: each writes its own copy and renames it into place.
        let tmp = path.with_extension(format!("{}.{:?}.tmp", std::process::id(), std::thread::current().id()));
        std::fs::write(&tmp, &fixed).expect("the fixed-step copy");
        std::fs::rename(&tmp, &path).expect("the fixed-step copy in place");
    }
    path
}

/// A copy of the folder `from`'s files (not its folders) in a new folder
/// `to`: a results folder to damage or forge.
pub fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("the copy's folder");
    for entry in std::fs::read_dir(from).expect("the folder to copy") {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name())).expect("a file copied");
        }
    }
}

pub fn load(relative: &str) -> Study {
    match Study::load(&study_path(relative)) {
        Ok(s) => s,
        Err(e) => panic!("{relative} must be a valid study: {e}"),
    }
}

/// Loads a study after replacing `from` with `to` in its text.
pub fn load_edited(relative: &str, from: &str, to: &str) -> Study {
    let path = study_path(relative);
    let text = std::fs::read_to_string(&path).expect("study file readable");
    assert!(text.contains(from), "{relative} must contain `{from}`");
    Study::parse(&path, &text.replacen(from, to, 1), "edited".into()).expect("edited study must be valid")
}

pub fn run_cpu(study: &Study, variants: u64, threads: Option<usize>) -> RunResults {
    simulate(
        study,
        &CpuEngine {
            threads,
            ..Default::default()
        },
        study.seed,
        variants,
        false,
    )
    .expect("CPU run")
}

/// One segment of a trace: path times, Fn and Ft at its step ends.
#[derive(Default)]
pub struct SegmentTrace {
    pub t: Vec<f64>,
    pub fn_: Vec<f64>,
    pub ft: Vec<f64>,
    /// Penetration (m) and its rate (m/s).
    pub p: Vec<f64>,
    pub p_dot: Vec<f64>,
}

/// A `grindmc trace` file's rows, per segment.
pub fn read_trace(path: &Path, n_seg: usize) -> Vec<SegmentTrace> {
    let table = read_table(path).expect("trace file");
    let mut out: Vec<SegmentTrace> = (0..n_seg).map(|_| SegmentTrace::default()).collect();
    let f64_col = |b: &arrow_array::RecordBatch, name: &str| {
        b.column_by_name(name)
            .unwrap()
            .as_any()
            .downcast_ref::<Float64Array>()
            .unwrap()
            .clone()
    };
    for b in &table.batches {
        let seg = b
            .column_by_name("segment")
            .unwrap()
            .as_any()
            .downcast_ref::<UInt32Array>()
            .unwrap();
        let (t, fn_, ft) = (f64_col(b, "t"), f64_col(b, "fn"), f64_col(b, "ft"));
        let (p, p_dot) = (f64_col(b, "p"), f64_col(b, "p_dot"));
        for r in 0..b.num_rows() {
            let s = &mut out[seg.value(r) as usize];
            s.t.push(t.value(r));
            s.fn_.push(fn_.value(r));
            s.ft.push(ft.value(r));
            s.p.push(p.value(r));
            s.p_dot.push(p_dot.value(r));
        }
    }
    out
}

/// The grindmc binary with `args`, without a GPU adapter (`--backend auto`
/// then runs the CPU engine).
pub fn grindmc_cpu(args: &[&str]) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_grindmc"));
    c.args(args).env("WGPU_BACKEND", "metal");
    c
}

/// Runs `command` to the end, killing it and failing the test if it has
/// not ended within `seconds` (a refusal that went missing must not hang
/// the suite).
pub fn output_within(mut command: std::process::Command, seconds: u64) -> std::process::Output {
    use std::time::{Duration, Instant};
    let mut child = command
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(seconds);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            child.kill().unwrap();
            panic!("{command:?} did not end within {seconds} s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Runs [`grindmc_cpu`] to the end.
pub fn run_cli(args: &[&str]) -> std::process::Output {
    grindmc_cpu(args).output().expect("run grindmc")
}

/// A finished command's stdout and stderr, for assertion messages.
pub fn output_text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A path as a command-line argument.
pub fn path_arg(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// Every row of a Parquet file as one batch, read with the `parquet` crate
/// directly (not with grindmc's own reader).
pub fn read_batch(path: &Path) -> arrow_array::RecordBatch {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let builder = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).expect("a Parquet file");
    let schema = builder.schema().clone();
    let reader = builder.build().expect("reader");
    let batches: Vec<arrow_array::RecordBatch> = reader.map(|b| b.expect("batch")).collect();
    // The batches' schema (without the file's key-value metadata); the
    // file's own where it has no rows.
    let schema = batches.first().map_or(schema, |b| b.schema());
    arrow_select::concat::concat_batches(&schema, &batches).expect("concat")
}

/// Column `name` of `batch` as the Arrow array type `T` (panics naming it
/// when it is missing or of another type).
pub fn typed_column<T: Clone + 'static>(batch: &arrow_array::RecordBatch, name: &str) -> T {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("column {name}"))
        .as_any()
        .downcast_ref::<T>()
        .unwrap_or_else(|| panic!("column {name} has another type"))
        .clone()
}

/// The binomial probabilities P(B = k), k = 0..=n, of B ~ Binomial(n, q), by
/// the ratio P(k + 1)/P(k) = (n − k)/(k + 1) · q/(1 − q) in logarithms (so
/// that 0.01²⁰⁰ does not underflow), for 0 < q < 1.
pub fn binomial_probabilities(n: usize, q: f64) -> Vec<f64> {
    let mut log_p = n as f64 * (1.0 - q).ln();
    let odds = (q / (1.0 - q)).ln();
    let mut out = Vec::with_capacity(n + 1);
    for k in 0..=n {
        out.push(log_p.exp());
        log_p += ((n - k) as f64 / (k + 1) as f64).ln() + odds;
    }
    out
}

/// The root of `f`, rising on [lo, hi] with f(lo) < 0 < f(hi), by 200
/// bisections (to the last bits of an f64).
pub fn rising_root(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The result tables of folders `a` and `b` (the four, and the surface's
/// where `a` has them) hold the same rows, column
/// for column; fields only, not the metadata (which records timings).
/// `when` names the moment in a failure's message.
pub fn assert_same_results(a: &Path, b: &Path, when: &str) {
    use grindmc::output::files::{PART_FILE, PROFILE_FILE, SAMPLES_FILE, SEGMENTS_FILE, STATIONS_FILE, VARIANTS_FILE};
    let table = |path: &Path| {
        let t = read_table(path).unwrap_or_else(|e| panic!("{e}"));
        arrow_select::concat::concat_batches(&t.schema, &t.batches).expect("concat")
    };
    // The finished surface's files where the first folder has them (a study with [surface]).
    let surface = [PROFILE_FILE, STATIONS_FILE]
        .into_iter()
        .filter(|name| a.join(name).is_file());
    for name in [SEGMENTS_FILE, PART_FILE, VARIANTS_FILE, SAMPLES_FILE]
        .into_iter()
        .chain(surface)
    {
        let (x, y) = (table(&a.join(name)), table(&b.join(name)));
        assert_eq!(x.schema().fields(), y.schema().fields(), "{when}: {name}: schema");
        assert_eq!(x.num_rows(), y.num_rows(), "{when}: {name}: rows");
        for (k, (cx, cy)) in x.columns().iter().zip(y.columns()).enumerate() {
            let column = x.schema().field(k).name().clone();
            assert!(cx.as_ref() == cy.as_ref(), "{when}: {name}: column {column} differs");
        }
    }
}

/// `grindmc run` of the short study at a coarse step (cheap variants, result
/// files of the usual shape) into `out`, in batches of `batch`, with
/// `extra` arguments.
pub fn short_run(out: &Path, variants: &str, batch: &str, extra: &[&str]) -> Vec<String> {
    let study = study_path("bench/basin-mixer-short.toml");
    let args = [
        "run",
        path_arg(&study),
        "--variants",
        variants,
        "--batch-size",
        batch,
        "--time-step",
        "1e-3",
    ];
    let mut args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    args.extend(["--backend", "cpu", "--out", path_arg(out)].map(String::from));
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

/// Owned arguments as the `&str`s the runners take.
pub fn strs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}
