//! A new user's first study, through the real binary: no alarming lines on a
//! plain CPU machine, guards against unit slips and silent failure, finished
//! results protected, honest progress, results that describe themselves.

use std::process::Command;

use crate::common::{output_text as text, path_arg as s, study_path};
use grindmc::output::description::RESULTS_SCHEMA_VERSION;

/// The binary with the machine's real GPU probe (no backend override) and no
/// runtime folder, as under cron, Slurm or in a container.
fn without_runtime_dir(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args(args)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("WGPU_BACKEND")
        .output()
        .expect("run grindmc")
}

#[test]
fn no_line_starts_with_error_on_a_machine_without_a_runtime_folder() {
    let devices = without_runtime_dir(&["devices"]);
    assert!(devices.status.success(), "{}", text(&devices));
    let found_adapter = !String::from_utf8_lossy(&devices.stdout).contains("no GPU adapters found");
    if !found_adapter {
        // Without a Vulkan driver the loader never runs and the test would
        // prove nothing: the same rule as the GPU tests.
        assert!(
            std::env::var("GRINDMC_SKIP_GPU").is_ok_and(|v| v == "1"),
            "no Vulkan adapter: install mesa-vulkan-drivers or set GRINDMC_SKIP_GPU=1"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let study = study_path("bench/basin-mixer-short.toml");
    let out = dir.path().join("r");
    let run = without_runtime_dir(&["run", s(&study), "--variants", "40", "--out", s(&out)]);
    assert!(run.status.success(), "{}", text(&run));
    for output in [&devices, &run] {
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            !stderr.lines().any(|l| l.starts_with("error:")),
            "a normal command printed an error line:\n{stderr}"
        );
    }
}

/// `relative` (under studies/) with `from` replaced by `to`, written to `dir`.
fn edited_study(dir: &std::path::Path, relative: &str, edits: &[(&str, &str)]) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(study_path(relative)).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{relative} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    let path = dir.join(relative.replace('/', "-"));
    std::fs::write(&path, text).unwrap();
    path
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_length_typed_in_millimetres_and_its_absurd_force_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    // 0.04 m meant as 0.04 mm: within the refused range (|delta| <= 50 mm),
    // but 40 mm of intersection and about 3.5 kN of static force.
    let file = edited_study(
        dir.path(),
        "basin-mixer.toml",
        &[("delta_start = 0.9e-3\n", "delta_start = 0.04\n")],
    );
    let o = crate::common::run_cli(&["check", s(&file)]);
    assert!(o.status.success(), "{}", text(&o));
    let err = stderr(&o);
    assert!(
        err.contains("path.segment[2].delta_start = 0.04: 40.0 mm") && err.contains("did you mean 0.04e-3?"),
        "{err}"
    );
    assert!(
        err.contains("segment 2 'front-face': the nominal static normal force is")
            && err.contains("above fn_max_limit = 120 N")
            && err.contains("implausible for belt grinding"),
        "{err}"
    );
    // Over the limit but not absurd: 2 mm on the front face (about 157 N).
    let hard = edited_study(
        dir.path(),
        "basin-mixer.toml",
        &[("delta_start = 0.9e-3\n", "delta_start = 2.0e-3\n")],
    );
    let err = stderr(&crate::common::run_cli(&["check", s(&hard)]));
    assert!(
        err.contains("segment 2 'front-face': the nominal static normal force is")
            && err.contains("above fn_max_limit = 120 N")
            && !err.contains("implausible"),
        "{err}"
    );
    // 5 mm is still plausible (the limit itself).
    let limit = edited_study(
        dir.path(),
        "basin-mixer.toml",
        &[("delta_start = 0.9e-3\n", "delta_start = 5.0e-3\n")],
    );
    let err = stderr(&crate::common::run_cli(&["check", s(&limit)]));
    assert!(!err.contains("mm of intersection is implausible"), "{err}");
    // The shipped studies are plausible: none of these warnings.
    for study in ["basin-mixer.toml", "kitchen-spout.toml"] {
        let o = crate::common::run_cli(&["check", s(&study_path(study))]);
        assert!(!stderr(&o).contains("warning:"), "{study}: {}", text(&o));
    }
}

#[test]
fn an_out_of_contact_warning_gives_the_gap_and_its_causes() {
    let dir = tempfile::tempdir().unwrap();
    // Entry ramp from 0.1 mm: the pretension pushes the wheel back by
    // s0/ks = 60 N / 3e5 N/m = 0.2 mm, along the normal at alpha = 15 deg
    // cos(15 deg)*0.2 mm = 0.19319 mm, so the gap is 0.09319 mm.
    let file = edited_study(
        dir.path(),
        "basin-mixer.toml",
        &[("delta_start = 0.5e-3\n", "delta_start = 0.1e-3\n")],
    );
    let o = crate::common::run_cli(&["check", s(&file)]);
    let err = stderr(&o);
    assert!(
        err.contains(
            "segment 1 'entry-ramp': expects contact but the nominal static point is out of contact: gap 0.093 mm"
        ) && err.contains("= 0.193 mm")
            && err.contains("planned delta_start 0.100 mm")
            && err.contains("radius growth 0.000 mm")
            && err.contains("raise delta_start above 0.193 mm"),
        "{err}"
    );
    // With radius growth 5e-8 m/Hz^2 at 31.8 Hz (5e-8 * 31.8^2 = 0.05056 mm)
    // and a nominal placement offset of 0.02 mm, the static intersection is
    // 0.1 + 0.02 + 0.05056 = 0.17056 mm: gap 0.19319 - 0.17056 = 0.02263 mm,
    // closed by an infeed above 0.19319 - 0.02 - 0.05056 = 0.12263 mm.
    let grown = edited_study(
        dir.path(),
        "basin-mixer.toml",
        &[
            ("delta_start = 0.5e-3\n", "delta_start = 0.1e-3\n"),
            ("radius_growth = 0.0 ", "radius_growth = 5.0e-8 "),
            (
                "placement = { dist = \"truncated_normal\", mean = 0.0,",
                "placement = { dist = \"truncated_normal\", mean = 2.0e-5,",
            ),
        ],
    );
    let err = stderr(&crate::common::run_cli(&["check", s(&grown)]));
    assert!(
        err.contains("gap 0.023 mm")
            && err.contains("casting offset 0.020 mm")
            && err.contains("radius growth 0.051 mm")
            && err.contains("raise delta_start above 0.123 mm"),
        "{err}"
    );
}

#[test]
fn a_warmup_too_short_for_the_start_transient_is_warned_about_with_the_cure() {
    let dir = tempfile::tempdir().unwrap();
    let short = edited_study(
        dir.path(),
        "validation/case1-frequency-response.toml",
        &[("warmup = 3.0 ", "warmup = 0.05 ")],
    );
    let err = stderr(&crate::common::run_cli(&["check", s(&short)]));
    let line = err
        .lines()
        .find(|l| l.contains("solver.warmup = 0.05 s"))
        .unwrap_or_else(|| panic!("no warm-up warning:\n{err}"));
    // "... decays at S 1/s, so P % of the start transient is left ...; warmup >= W s ..."
    let number_before = |marker: &str| -> f64 {
        let head = &line[..line.find(marker).unwrap()];
        head.rsplit(' ').next().unwrap().parse().unwrap()
    };
    let sigma = number_before(" 1/s");
    let left = number_before(" % of the start");
    let cure: f64 = line
        .split("warmup >= ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((left - 100.0 * (-sigma * 0.05f64).exp()).abs() < 1.0, "{line}");
    assert!((cure - 100f64.ln() / sigma).abs() < 2e-3, "{line}");
    // The cure silences it; the file's own 3 s never warned.
    let cured = edited_study(
        dir.path(),
        "validation/case1-frequency-response.toml",
        &[("warmup = 3.0 ", &format!("warmup = {} ", cure + 0.001))],
    );
    assert!(!stderr(&crate::common::run_cli(&["check", s(&cured)])).contains("solver.warmup"));
    // A residual harmonic alone drives the start as well.
    let harmonic = edited_study(
        dir.path(),
        "validation/case1-frequency-response.toml",
        &[
            ("warmup = 3.0 ", "warmup = 0.05 "),
            ("eccentricity = 2.0e-5\n", "eccentricity = 0.0\n"),
            (
                "\n[path]\n",
                "\n[[machine.harmonics]]\namplitude = 2.0\nfrequency = 12.0\n\n[path]\n",
            ),
        ],
    );
    let err = stderr(&crate::common::run_cli(&["check", s(&harmonic)]));
    assert!(err.contains("solver.warmup = 0.05 s"), "{err}");
    // Without eccentricity or harmonics the static start is the motion: a
    // study that starts in contact with no warm-up needs none.
    let still = study_path("validation/case3-static.toml");
    assert!(!stderr(&crate::common::run_cli(&["check", s(&still)])).contains("solver.warmup"));
}

#[test]
fn a_run_in_which_most_variants_failed_exits_4_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let file = edited_study(
        dir.path(),
        "bench/basin-mixer-short.toml",
        &[("max_displacement = 0.01 ", "max_displacement = 1.0e-5 ")],
    );
    let out = dir.path().join("r");
    let o = crate::common::run_cli(&["run", s(&file), "--variants", "20", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(4), "{}", text(&o));
    assert!(
        text(&o).contains("more than --max-failed-fraction 0.01"),
        "{}",
        text(&o)
    );
    assert!(out.join(grindmc::output::files::SEGMENTS_FILE).exists());
    let o = crate::common::run_cli(&[
        "run",
        s(&file),
        "--variants",
        "20",
        "--out",
        s(&out),
        "--max-failed-fraction",
        "1",
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
}

/// The bytes and modification time of a results file: unchanged means not rewritten.
fn fingerprint(path: &std::path::Path) -> (Vec<u8>, std::time::SystemTime) {
    (
        std::fs::read(path).unwrap(),
        std::fs::metadata(path).unwrap().modified().unwrap(),
    )
}

#[test]
fn finished_results_are_protected_by_what_determines_them() {
    use grindmc::output::files::SEGMENTS_FILE;
    let dir = tempfile::tempdir().unwrap();
    let file = edited_study(dir.path(), "bench/basin-mixer-short.toml", &[]);
    let out = dir.path().join("r");
    let run = |file: &std::path::Path, extra: &[&str]| {
        let variants = if extra.contains(&"--variants") {
            &[][..]
        } else {
            &["--variants", "60"][..]
        };
        let mut args = vec!["run", s(file), "--out", s(&out)];
        args.extend_from_slice(variants);
        args.extend_from_slice(extra);
        crate::common::run_cli(&args)
    };
    let o = run(&file, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let before = fingerprint(&out.join(SEGMENTS_FILE));

    // The same command again: nothing recomputed, exit 0.
    let o = run(&file, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("already complete"), "{}", text(&o));
    assert_eq!(
        fingerprint(&out.join(SEGMENTS_FILE)),
        before,
        "identical re-run rewrote the results"
    );

    // Only comments and layout edited: the same study, still complete.
    let mut edited = std::fs::read_to_string(&file).unwrap();
    edited = edited.replace("# BENCHMARK ONLY", "# An edited comment. BENCHMARK ONLY");
    edited = edited.replace("time_step = 1.0e-4 ", "time_step   = 0.0001 ");
    std::fs::write(&file, &edited).unwrap();
    let o = run(&file, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("already complete"), "{}", text(&o));
    assert_eq!(fingerprint(&out.join(SEGMENTS_FILE)), before);

    // More variants, another sampling design: refused without --force.
    for (extra, difference) in [
        (&["--variants", "90"][..], "variants 60 (there) vs 90 (now)"),
        (&["--sampling", "sobol"][..], "sampling mc (there) vs sobol (now)"),
    ] {
        let o = run(&file, extra);
        assert_eq!(o.status.code(), Some(5), "{extra:?}: {}", text(&o));
        assert!(
            text(&o).contains(difference) && text(&o).contains("--force"),
            "{}",
            text(&o)
        );
        assert_eq!(fingerprint(&out.join(SEGMENTS_FILE)), before);
    }
    // A change of the model is another study: refused as before.
    std::fs::write(&file, edited.replace("s0 = 60.0 ", "s0 = 55.0 ")).unwrap();
    let o = run(&file, &[]);
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
    std::fs::write(&file, &edited).unwrap();
    // --force recomputes.
    let o = run(&file, &["--variants", "90", "--force"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(!text(&o).contains("already complete"));
    assert_ne!(fingerprint(&out.join(SEGMENTS_FILE)).0, before.0);
}

#[test]
fn results_describe_themselves_without_the_study_file() {
    use grindmc::output::files::SEGMENTS_FILE;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let dir = tempfile::tempdir().unwrap();
    let file = edited_study(dir.path(), "bench/basin-mixer-short.toml", &[]);
    let out = dir.path().join("r");
    let o = crate::common::run_cli(&["run", s(&file), "--variants", "40", "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    for name in ["segments", "part", "variants", "samples", "sensitivity"] {
        let path = out.join(format!("{name}.parquet"));
        let reader = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).unwrap()).unwrap();
        // The Arrow schema's metadata: what pyarrow's read_table, polars and
        // Spark show (not only the footer's key-value list).
        let meta = reader.schema().metadata().clone();
        assert_eq!(
            meta.get("grindmc.schema_version").cloned(),
            Some(RESULTS_SCHEMA_VERSION.to_string()),
            "{name}"
        );
        assert_eq!(
            meta.get("grindmc.study_name").map(String::as_str),
            Some("basin-mixer-short")
        );
        let attrs: serde_json::Value = serde_json::from_str(&meta["PANDAS_ATTRS"]).unwrap();
        assert_eq!(attrs["grindmc.seed"], meta["grindmc.seed"].as_str(), "{name}");
        // The embedded text is the file, byte for byte, and the same study.
        let embedded = &meta["grindmc.study_toml"];
        assert_eq!(embedded, &std::fs::read_to_string(&file).unwrap(), "{name}");
        let hash = meta["grindmc.study_sha256"].clone();
        let again = grindmc::study::Study::from_recorded_text(&file, embedded, &hash).unwrap();
        assert_eq!(again, grindmc::study::Study::load(&file).unwrap());
        assert!(
            reader
                .schema()
                .fields()
                .iter()
                .all(|f| f.metadata().get("description").is_some_and(|d| !d.is_empty())),
            "{name}: a column without a description"
        );
    }
    assert!(out.join(SEGMENTS_FILE).exists());
    // The report needs no study file: the text the results embed is read.
    std::fs::remove_file(&file).unwrap();
    let o = crate::common::run_cli(&["report", s(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(!text(&o).contains("not read"), "{}", text(&o));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("id=\"nominal-trace\"") && html.contains("<svg"),
        "no trace"
    );
    assert!(!html.contains("could not be read"), "the inputs table is missing");
}

#[test]
fn help_and_messages_guide_a_new_user() {
    let help = crate::common::run_cli(&["--help"]);
    let help_text = String::from_utf8_lossy(&help.stdout);
    let position = |name: &str| help_text.find(&format!("\n  {name} ")).unwrap_or(usize::MAX);
    assert!(
        position("check") < position("run") && position("run") < position("report"),
        "{help_text}"
    );
    assert!(
        help_text.contains("Order of work: `grindmc check STUDY`"),
        "{help_text}"
    );
    let run_help = String::from_utf8_lossy(&crate::common::run_cli(&["run", "--help"]).stdout).into_owned();
    for file in ["segments", "part", "variants", "samples", "sensitivity"] {
        assert!(
            run_help.contains(&format!("{file}.parquet")),
            "--out help misses {file}: {run_help}"
        );
    }

    let dir = tempfile::tempdir().unwrap();
    let file = edited_study(
        dir.path(),
        "basin-mixer.toml",
        &[("alpha = 15.0              # deg\n", "alpha = 0.2618rad\n")],
    );
    let o = crate::common::run_cli(&["check", s(&file)]);
    assert_eq!(o.status.code(), Some(2));
    // 0.2618 rad = 0.2618 * 180 / pi = 15.00002 deg.
    assert!(
        stderr(&o).contains("`0.2618rad` is not a number")
            && stderr(&o).contains("angles in degrees")
            && stderr(&o).contains("write `15.0000`"),
        "{}",
        text(&o)
    );

    let one = crate::common::run_cli(&["check", s(&study_path("validation/case1-frequency-response.toml"))]);
    assert!(
        String::from_utf8_lossy(&one.stdout).contains("valid (1 segment, 1 input sampled per variant)"),
        "{}",
        text(&one)
    );
}

#[test]
fn check_speaks_json_for_scripts() {
    let study = study_path("basin-mixer.toml");
    let o = crate::common::run_cli(&["check", "--json", s(&study)]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert_eq!(doc["valid"], true);
    assert_eq!(doc["segment_count"], 9);
    let segments = doc["segments"].as_array().unwrap();
    assert_eq!(segments.len(), 9);
    assert_eq!(segments[2]["name"], "front-face");
    // The text table prints the same static force (to 3 decimals).
    let table = String::from_utf8_lossy(&crate::common::run_cli(&["check", s(&study)]).stdout).into_owned();
    let front = table.lines().find(|l| l.contains(" front-face ")).unwrap();
    let printed: f64 = front.split_whitespace().nth(3).unwrap().parse().unwrap();
    assert!(
        (segments[2]["fn_static_N"].as_f64().unwrap() - printed).abs() < 1e-3,
        "{front}"
    );
    assert_eq!(segments[2]["natural_frequencies_Hz"].as_array().unwrap().len(), 3);

    let dir = tempfile::tempdir().unwrap();
    let bad = edited_study(dir.path(), "basin-mixer.toml", &[("kappa = 1.0 ", "kappa = -1.0 ")]);
    let o = crate::common::run_cli(&["check", "--json", s(&bad)]);
    assert_eq!(o.status.code(), Some(2));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("the error as JSON");
    assert_eq!(doc["valid"], false);
    assert!(doc["error"].as_str().unwrap().contains("machine.kappa"), "{doc}");
}
