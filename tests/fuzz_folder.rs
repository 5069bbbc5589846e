//! Fuzzing through the real binary (issue 40): random damage to a finished
//! results folder — links to devices, to files and folders outside, FIFOs,
//! truncated and altered files, an oversized sparse manifest, lines grindmc
//! did not write, a foreign batch — read by `report`, `compare`, `merge`
//! and `run`; and random edge values of `sweep`, `tune` and `compare`
//! options on tiny runs. Every case must end within its bound, without a
//! panic or an abort, with a clear `error:` line when it fails, never write
//! outside the folders it was given, and never accept a damaged result as
//! good. Runs `GRINDMC_FUZZ_FOLDER_CASES` damaged folders (default 48) and
//! `GRINDMC_FUZZ_OPTION_CASES` option sets (default 48), about a minute
//! together on two cores, from a fixed seed (`GRINDMC_FUZZ_RANDOM=1` for
//! new cases).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use grindmc::output::files::{
    LOCK_FILE, PART_FILE, RESULTS_MANIFEST, SAMPLES_FILE, SEGMENTS_FILE, SENSITIVITY_FILE, VARIANTS_FILE, WORK_DIR,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use crate::common::{grindmc_cpu, output_text as text, output_within, path_arg as s, run_cli as run, strs, study_path};

/// The slowest case (a tiny run with its pilot, or verification of a
/// folder) takes seconds; this much is a hang.
const DEADLINE_S: u64 = 90;

/// The cases `cases_var` asks for (48 by default), drawn from a fixed seed
/// so that a CI run checks the same cases each time; `GRINDMC_FUZZ_RANDOM=1`
/// draws new ones (for long runs that look for new defects).
fn runner(cases_var: &str) -> TestRunner {
    let cases = std::env::var(cases_var).ok().and_then(|v| v.parse().ok()).unwrap_or(48);
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 16,
        ..Config::default()
    };
    if std::env::var("GRINDMC_FUZZ_RANDOM").is_ok_and(|v| v == "1") {
        TestRunner::new(config)
    } else {
        let rng = proptest::test_runner::TestRng::deterministic_rng(config.rng_algorithm);
        TestRunner::new_with_rng(config, rng)
    }
}

fn study() -> String {
    study_path("kitchen-spout.toml").to_string_lossy().into_owned()
}

/// The run every damaged folder starts from: 200 variants, batches of 50.
fn run_args(out: &Path) -> Vec<String> {
    let args = [
        "run",
        &study(),
        "--variants",
        "200",
        "--batch-size",
        "50",
        "--seed",
        "1",
        "--backend",
        "cpu",
        "--out",
    ];
    let mut args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    args.push(s(out).to_string());
    args
}

fn within(args: &[&str]) -> Output {
    output_within(grindmc_cpu(args), DEADLINE_S)
}

/// What a path holds, links not followed: kind, length, modification time
/// and, for small files, content; for every entry under `root`.
fn snapshot(root: &Path) -> BTreeMap<PathBuf, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(p) = stack.pop() {
        let Ok(meta) = std::fs::symlink_metadata(&p) else {
            continue;
        };
        let kind = meta.file_type();
        let what = if kind.is_symlink() {
            format!("link to {:?}", std::fs::read_link(&p).ok())
        } else if kind.is_dir() {
            if let Ok(entries) = std::fs::read_dir(&p) {
                stack.extend(entries.filter_map(Result::ok).map(|e| e.path()));
            }
            "folder".to_string()
        } else if kind.is_file() {
            let content = if meta.len() <= 4096 {
                std::fs::read(&p).ok()
            } else {
                None
            };
            format!("file {} {:?} {:?}", meta.len(), meta.modified().ok(), content)
        } else {
            "special".to_string()
        };
        out.insert(p, what);
    }
    out
}

/// A failed command says why on a line of its own.
fn check_exit(o: &Output, case: &str) -> Result<(), TestCaseError> {
    let said = text(o);
    prop_assert!(!said.contains("panicked"), "{case}: a panic: {said}");
    let Some(code) = o.status.code() else {
        return Err(TestCaseError::fail(format!(
            "{case}: killed by a signal ({:?}): {said}",
            o.status
        )));
    };
    // docs/commands.md, "Exit codes": 4, 6 and 7 are outcomes with results
    // written; 1, 2, 3 and 5 are refusals and failures, said on a line.
    prop_assert!((0..=7).contains(&code), "{case}: exit {code}: {said}");
    if [1, 2, 3, 5].contains(&code) {
        prop_assert!(
            said.lines().any(|l| l.starts_with("error: ")),
            "{case}: exit {code} without an error line: {said}"
        );
    }
    Ok(())
}

/// The files of a finished folder that damage may hit.
const TARGETS: [&str; 7] = [
    SEGMENTS_FILE,
    PART_FILE,
    VARIANTS_FILE,
    SAMPLES_FILE,
    SENSITIVITY_FILE,
    RESULTS_MANIFEST,
    LOCK_FILE,
];

#[derive(Clone, Debug)]
enum LinkTo {
    DevZero,
    DevNull,
    OutsideFile,
    OutsideFolder,
    Missing,
    TheFolderItself,
    OtherRunsFile,
}

#[derive(Clone, Debug)]
enum Damage {
    Link(usize, LinkTo),
    Fifo(usize),
    /// Cut to this many per mille of its length.
    Truncate(usize, u16),
    /// One byte flipped at this many per mille of its length.
    Flip(usize, u16),
    Remove(usize),
    /// The manifest grown to 8 GiB, sparse.
    OversizedManifest,
    /// A line grindmc did not write, appended to the manifest.
    ForeignLine(String),
    /// The working folder linked out of the folder.
    WorkLink,
    /// A batch of the other run (another seed) in a working folder.
    ForeignBatch,
}

impl Damage {
    /// Whether the folder's results are no longer the run's own: reading
    /// them as good (a verifying command exiting 0) is a wrong result.
    fn alters_results(&self) -> bool {
        match self {
            Damage::Link(k, _) | Damage::Fifo(k) | Damage::Remove(k) => *k < 6,
            Damage::Truncate(k, m) => *k < 6 && *m < 1000,
            Damage::Flip(k, _) => *k < 5,
            Damage::OversizedManifest => true,
            Damage::ForeignLine(_) | Damage::WorkLink | Damage::ForeignBatch => false,
        }
    }
}

fn damage() -> impl Strategy<Value = Damage> {
    let file = 0..TARGETS.len();
    let link = prop_oneof![
        Just(LinkTo::DevZero),
        Just(LinkTo::DevNull),
        Just(LinkTo::OutsideFile),
        Just(LinkTo::OutsideFolder),
        Just(LinkTo::Missing),
        Just(LinkTo::TheFolderItself),
        Just(LinkTo::OtherRunsFile),
    ];
    let line = prop_oneof![
        Just(format!("{}  notes.txt", "0".repeat(64))),
        Just(format!("{}  ../outside.txt", "0".repeat(64))),
        Just(format!("{}  /etc/passwd", "0".repeat(64))),
        Just(format!("{} *{SEGMENTS_FILE}", "f".repeat(64))),
        Just(format!("{}  {SEGMENTS_FILE}", "0".repeat(64))),
        Just("not a checksum line".to_string()),
        "[ -~]{0,80}",
    ];
    prop_oneof![
        (file.clone(), link).prop_map(|(k, t)| Damage::Link(k, t)),
        file.clone().prop_map(Damage::Fifo),
        (file.clone(), 0u16..=1000).prop_map(|(k, m)| Damage::Truncate(k, m)),
        (0..6usize, 0u16..1000).prop_map(|(k, m)| Damage::Flip(k, m)),
        file.prop_map(Damage::Remove),
        Just(Damage::OversizedManifest),
        line.prop_map(Damage::ForeignLine),
        Just(Damage::WorkLink),
        Just(Damage::ForeignBatch),
    ]
}

/// The scene of one case: `folder` (damaged), `other` (a good run of
/// another seed), `outside` (a file and a folder nothing may touch) and
/// `scratch` (where a command may write its outputs).
struct Scene {
    root: tempfile::TempDir,
    folder: PathBuf,
    other: PathBuf,
    outside_file: PathBuf,
    outside_folder: PathBuf,
    scratch: PathBuf,
}

impl Scene {
    fn new(base: &Path, other: &Path, foreign_batch: &Path) -> Scene {
        let root = tempfile::tempdir().unwrap();
        let folder = root.path().join("run");
        copy_folder(base, &folder);
        let other_copy = root.path().join("other");
        copy_folder(other, &other_copy);
        let outside_file = root.path().join("outside.txt");
        std::fs::write(&outside_file, "keep me").unwrap();
        let outside_folder = root.path().join("elsewhere");
        std::fs::create_dir(&outside_folder).unwrap();
        let batch = root.path().join("batch");
        copy_folder(foreign_batch, &batch);
        let scratch = root.path().join("scratch");
        std::fs::create_dir(&scratch).unwrap();
        Scene {
            root,
            folder,
            other: other_copy,
            outside_file,
            outside_folder,
            scratch,
        }
    }

    fn apply(&self, d: &Damage) {
        use std::os::unix::fs::symlink;
        let at = |k: usize| self.folder.join(TARGETS[k]);
        // Damage on damage: whatever stands at a path is replaced; a file
        // is cut or altered only where it still is a regular file (reading
        // a FIFO here would block the test itself).
        let clear = |p: &Path| {
            if std::fs::symlink_metadata(p).is_ok_and(|m| m.is_dir()) {
                std::fs::remove_dir_all(p).unwrap();
            } else {
                let _ = std::fs::remove_file(p);
            }
        };
        let regular = |p: &Path| std::fs::symlink_metadata(p).is_ok_and(|m| m.is_file());
        match d {
            Damage::Link(k, to) => {
                let target = match to {
                    LinkTo::DevZero => PathBuf::from("/dev/zero"),
                    LinkTo::DevNull => PathBuf::from("/dev/null"),
                    LinkTo::OutsideFile => self.outside_file.clone(),
                    LinkTo::OutsideFolder => self.outside_folder.clone(),
                    LinkTo::Missing => self.root.path().join("missing"),
                    LinkTo::TheFolderItself => self.folder.clone(),
                    LinkTo::OtherRunsFile => self.other.join(TARGETS[*k]),
                };
                clear(&at(*k));
                symlink(target, at(*k)).unwrap();
            }
            Damage::Fifo(k) => {
                clear(&at(*k));
                let status = std::process::Command::new("mkfifo").arg(at(*k)).status().unwrap();
                assert!(status.success());
            }
            Damage::Truncate(k, m) if regular(&at(*k)) => {
                let f = std::fs::OpenOptions::new().write(true).open(at(*k)).unwrap();
                let len = f.metadata().unwrap().len();
                f.set_len(len * u64::from(*m) / 1000).unwrap();
            }
            Damage::Flip(k, m) if regular(&at(*k)) => {
                let mut bytes = std::fs::read(at(*k)).unwrap();
                if !bytes.is_empty() {
                    let i = (bytes.len() * usize::from(*m) / 1000).min(bytes.len() - 1);
                    bytes[i] ^= 0x20;
                    std::fs::write(at(*k), bytes).unwrap();
                }
            }
            Damage::Truncate(..) | Damage::Flip(..) => {}
            Damage::Remove(k) => clear(&at(*k)),
            Damage::OversizedManifest | Damage::ForeignLine(_) => {
                let manifest = self.folder.join(RESULTS_MANIFEST);
                if !regular(&manifest) {
                    return;
                }
                let mut f = std::fs::OpenOptions::new().append(true).open(&manifest).unwrap();
                if let Damage::ForeignLine(line) = d {
                    use std::io::Write;
                    writeln!(f, "{line}").unwrap();
                } else {
                    f.set_len(8 << 30).unwrap();
                }
            }
            Damage::WorkLink => {
                clear(&self.folder.join(WORK_DIR));
                symlink(&self.outside_folder, self.folder.join(WORK_DIR)).unwrap();
            }
            Damage::ForeignBatch => {
                clear(&self.folder.join(WORK_DIR));
                copy_folder(&self.root.path().join("batch"), &self.folder.join(WORK_DIR));
            }
        }
    }

    /// Everything but the damaged folder and the scratch folder.
    fn protected(&self) -> BTreeMap<PathBuf, String> {
        let mut all = snapshot(self.root.path());
        all.retain(|p, _| !p.starts_with(&self.folder) && !p.starts_with(&self.scratch));
        all
    }
}

fn copy_folder(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum Reader {
    Report,
    ReportNoVerify,
    Compare,
    Merge,
    Run,
    RunForce,
}

fn reader_args(r: Reader, scene: &Scene) -> Vec<String> {
    let f = s(&scene.folder).to_string();
    let owned = |v: &[&str]| v.iter().map(|a| a.to_string()).collect::<Vec<_>>();
    match r {
        Reader::Report => owned(&["report", &f]),
        Reader::ReportNoVerify => owned(&["report", &f, "--no-verify"]),
        Reader::Compare => owned(&[
            "compare",
            &f,
            s(&scene.other),
            "--out",
            s(&scene.scratch.join("c.parquet")),
        ]),
        Reader::Merge => owned(&["merge", s(&scene.scratch.join("merged")), &f]),
        Reader::Run | Reader::RunForce => {
            let mut args = run_args(&scene.folder);
            if matches!(r, Reader::RunForce) {
                args.push("--force".into());
            }
            args
        }
    }
}

/// Finished runs: the base (seed 1), another seed's, and a working folder
/// holding one batch of the other seed.
fn fixtures(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let base = dir.join("base");
    let o = run(&strs(&run_args(&base)));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let other = dir.join("other");
    let mut args = run_args(&other);
    args[7] = "2".into();
    let o = run(&strs(&args));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // A working folder kept by a failed assembly (a folder where
    // sensitivity.parquet goes), reduced to its batch 1.
    let unfinished = dir.join("unfinished");
    std::fs::create_dir_all(unfinished.join(SENSITIVITY_FILE).join("blocker")).unwrap();
    let o = run(&strs(&args_with_out(&args, &unfinished)));
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let batch = dir.join("foreign-batch");
    std::fs::create_dir(&batch).unwrap();
    for suffix in ["variants.parquet", "samples.parquet", "sha256"] {
        let name = format!("batch-000001.{suffix}");
        std::fs::copy(unfinished.join(WORK_DIR).join(&name), batch.join(&name)).unwrap();
    }
    (base, other, batch)
}

fn args_with_out(args: &[String], out: &Path) -> Vec<String> {
    let mut args = args.to_vec();
    *args.last_mut().unwrap() = s(out).to_string();
    args
}

#[test]
fn damaged_results_folders_neither_hang_nor_write_outside_nor_pass_as_good() {
    let fixtures_dir = tempfile::tempdir().unwrap();
    let (base, other, batch) = fixtures(fixtures_dir.path());
    let mut runner = runner("GRINDMC_FUZZ_FOLDER_CASES");
    let reader = prop_oneof![
        Just(Reader::Report),
        Just(Reader::ReportNoVerify),
        Just(Reader::Compare),
        Just(Reader::Merge),
        Just(Reader::Run),
        Just(Reader::RunForce),
    ];
    let strategy = (prop::collection::vec(damage(), 1..=2), reader);
    let outcome = runner.run(&strategy, |(damages, reader)| {
        let scene = Scene::new(&base, &other, &batch);
        for d in &damages {
            scene.apply(d);
        }
        let before = scene.protected();
        let args = reader_args(reader, &scene);
        let case = format!("{damages:?} then {reader:?}");
        let o = within(&strs(&args));
        check_exit(&o, &case)?;
        prop_assert_eq!(
            &scene.protected(),
            &before,
            "{}: wrote outside the folders it was given: {}",
            case,
            text(&o)
        );
        let altered = damages.iter().any(Damage::alters_results);
        let verifying = matches!(reader, Reader::Report | Reader::Compare | Reader::Merge);
        prop_assert!(
            !(altered && verifying && o.status.success()),
            "{}: a damaged folder passed as good: {}",
            case,
            text(&o)
        );
        if matches!(reader, Reader::Run | Reader::RunForce) {
            prop_assert!(
                !(altered && text(&o).contains("already complete")),
                "{}: damaged results taken as complete: {}",
                case,
                text(&o)
            );
            if o.status.success() {
                // What a run publishes is whole: it verifies.
                let r = within(&["report", s(&scene.folder)]);
                prop_assert_eq!(
                    r.status.code(),
                    Some(0),
                    "{}: published, then refused: {}",
                    case,
                    text(&r)
                );
            }
        }
        Ok(())
    });
    if let Err(e) = outcome {
        panic!("{e}");
    }
}

/// Values an option may be given: edges of numbers and of text.
fn edge_number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1".to_string()),
        Just("2".to_string()),
        Just("0.5".to_string()),
        Just("1e-300".to_string()),
        Just("1e308".to_string()),
        Just("1e12".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("18446744073709551616".to_string()),
        Just("".to_string()),
        Just("1,5".to_string()),
        Just("x".repeat(300)),
        Just("\u{1b}[2J".to_string()),
        Just("0.01".to_string()),
        Just("20".to_string()),
    ]
}

fn sweep_param() -> impl Strategy<Value = String> {
    let key = prop_oneof![
        Just("path.wheel_speed"),
        Just("solver.time_step"),
        Just("path.segment[1].duration"),
        Just("path.segment[99].duration"),
        Just("machine.ks"),
        Just("machine.eccentricity"),
        Just("no.such.key"),
        Just(""),
    ];
    let range = prop_oneof![
        4 => Just("28:36:3".to_string()),
        1 => Just("1:1:1".to_string()),
        1 => Just("0:0:0".to_string()),
        1 => Just("-1:1:2".to_string()),
        1 => Just("36:28:2".to_string()),
        1 => Just("1e-5:2e-5:2".to_string()),
        1 => Just("nan:1:2".to_string()),
        1 => Just("1:2:100000000".to_string()),
        1 => Just("1:2".to_string()),
        1 => Just("1e308:1e309:2".to_string()),
        1 => edge_number(),
    ];
    (key, range).prop_map(|(k, r)| format!("{k}={r}"))
}

#[derive(Clone, Debug)]
enum OptionCase {
    Sweep {
        params: Vec<String>,
        variants: String,
    },
    Tune {
        option: &'static str,
        value: String,
        variants: String,
    },
    Compare {
        by_name: bool,
        out: usize,
        force: bool,
    },
}

fn option_case() -> impl Strategy<Value = OptionCase> {
    let variants = prop_oneof![3 => Just("20".to_string()), 1 => edge_number()];
    let tune_option = prop_oneof![
        Just("--p-loss-target"),
        Just("--p-over-target"),
        Just("--max-shift"),
        Just("--max-rounds"),
        Just("--verify-variants"),
        Just("--seed"),
    ];
    prop_oneof![
        (prop::collection::vec(sweep_param(), 1..=2), variants.clone())
            .prop_map(|(params, variants)| OptionCase::Sweep { params, variants }),
        (tune_option, edge_number(), variants).prop_map(|(option, value, variants)| OptionCase::Tune {
            option,
            value,
            variants
        }),
        (any::<bool>(), 0..8usize, any::<bool>()).prop_map(|(by_name, out, force)| OptionCase::Compare {
            by_name,
            out,
            force
        }),
    ]
}

/// The command line of one option case, on the runs `a` and `b`, with
/// outputs in `scratch`.
fn option_args(case: &OptionCase, a: &Path, b: &Path, scratch: &Path) -> Vec<String> {
    let mut args: Vec<String> = Vec::new();
    let mut push = |v: &[&str]| args.extend(v.iter().map(|x| x.to_string()));
    // The short study at a coarse step: a tune of it takes seconds.
    let study = study_path("bench/basin-mixer-short.toml");
    let path = s(&study);
    match case {
        OptionCase::Sweep { params, variants } => {
            push(&[
                "sweep",
                path,
                "--variants",
                variants,
                "--time-step",
                "1e-3",
                "--backend",
                "cpu",
                "--out",
                s(&scratch.join("sweep")),
            ]);
            for p in params {
                push(&["--param", p]);
            }
        }
        OptionCase::Tune {
            option,
            value,
            variants,
        } => {
            push(&[
                "tune",
                path,
                "--variants",
                variants,
                "--time-step",
                "1e-3",
                "--no-tolerances",
                "--backend",
                "cpu",
            ]);
            push(&["--out", s(&scratch.join("tune"))]);
            let defaults = [
                ("--verify-variants", "40"),
                ("--max-rounds", "1"),
                ("--p-loss-target", "0.01"),
                ("--p-over-target", "0.01"),
            ];
            for (o, v) in defaults.iter().filter(|(o, _)| o != option) {
                push(&[o, v]);
            }
            push(&[option, value]);
        }
        OptionCase::Compare { by_name, out, force } => {
            let outs = [
                scratch.join("c.parquet"),
                scratch.join("c.html"),
                scratch.to_path_buf(),
                a.join(SEGMENTS_FILE),
                a.join("report.parquet"),
                scratch.join("no/such/folder/c.parquet"),
                PathBuf::from("/dev/null"),
                b.join("c.parquet"),
            ];
            push(&["compare", s(a), s(b), "--out", s(&outs[*out])]);
            if *by_name {
                push(&["--by-name"]);
            }
            if *force {
                push(&["--force"]);
            }
        }
    }
    args
}

#[test]
fn edge_values_of_sweep_tune_and_compare_options_end_cleanly() {
    let fixtures_dir = tempfile::tempdir().unwrap();
    let (base, other, _) = fixtures(fixtures_dir.path());
    let mut runner = runner("GRINDMC_FUZZ_OPTION_CASES");
    let outcome = runner.run(&option_case(), |case| {
        let root = tempfile::tempdir().unwrap();
        let (a, b) = (root.path().join("a"), root.path().join("b"));
        copy_folder(&base, &a);
        copy_folder(&other, &b);
        let scratch = root.path().join("scratch");
        std::fs::create_dir(&scratch).unwrap();
        let results_before = (snapshot(&a), snapshot(&b));
        let args = option_args(&case, &a, &b, &scratch);
        let o = within(&strs(&args));
        let name = format!("{case:?}");
        check_exit(&o, &name)?;
        if let OptionCase::Compare { out, .. } = case {
            // A new file in an existing folder is taken; every other --out
            // of the list is refused as bad input.
            let expected = if [0, 7].contains(&out) { 0 } else { 2 };
            prop_assert_eq!(o.status.code(), Some(expected), "{}: {}", name, text(&o));
        }
        let (mut a_after, mut b_after) = (snapshot(&a), snapshot(&b));
        // compare may add its own files beside a run, never change one.
        a_after.retain(|p, _| results_before.0.contains_key(p));
        b_after.retain(|p, _| results_before.1.contains_key(p));
        prop_assert_eq!(
            &(a_after, b_after),
            &results_before,
            "{}: changed a run's files: {}",
            name,
            text(&o)
        );
        let outside: Vec<PathBuf> = snapshot(root.path())
            .into_keys()
            .filter(|p| !p.starts_with(&a) && !p.starts_with(&b) && !p.starts_with(&scratch) && p != root.path())
            .collect();
        prop_assert!(outside.is_empty(), "{}: wrote {:?}: {}", name, outside, text(&o));
        Ok(())
    });
    if let Err(e) = outcome {
        panic!("{e}");
    }
}
