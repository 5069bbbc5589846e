//! Structured fuzzing of the study parser and validator: the studies in
//! `studies/` with one value replaced by an edge case of its kind (f64 edges
//! — subnormals, ±0, ±inf, NaN, 1e308 —, huge counts, long and unicode
//! strings, arrays and nested tables where a number belongs), a key removed
//! or duplicated, or the text cut short. Every case must give a study or a
//! clear error within a time bound, never a panic; an accepted study must
//! respect the documented ranges (docs/study-file.md, "Value ranges"). Runs
//! `GRINDMC_FUZZ_CASES` cases (default 3000, a few seconds); the inputs that
//! found defects are kept in `tests/fuzz/` as regression cases.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use grindmc::study::{Param, Study};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use crate::common::study_path;

/// Validation takes milliseconds; this much is a hang.
const PARSE_DEADLINE: Duration = Duration::from_secs(10);

fn seed_studies() -> Vec<(PathBuf, String)> {
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in [study_path(""), study_path("validation")] {
        for entry in std::fs::read_dir(&dir).expect("studies folder") {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                files.push(path);
            }
        }
    }
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            (p, text)
        })
        .collect()
}

/// Every leaf of a TOML document as a path of keys and array indices.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

fn leaves(value: &toml::Value, path: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                path.push(Step::Key(k.clone()));
                leaves(v, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                path.push(Step::Index(i));
                leaves(v, path, out);
                path.pop();
            }
        }
        _ => out.push(path.clone()),
    }
    if !path.is_empty() {
        out.push(path.clone());
    }
}

fn at<'a>(value: &'a mut toml::Value, path: &[Step]) -> Option<&'a mut toml::Value> {
    path.iter().try_fold(value, |v, step| match (step, v) {
        (Step::Key(k), toml::Value::Table(t)) => t.get_mut(k),
        (Step::Index(i), toml::Value::Array(a)) => a.get_mut(*i),
        _ => None,
    })
}

fn edge_value() -> impl Strategy<Value = toml::Value> {
    let floats = prop_oneof![
        Just(0.0),
        Just(-0.0),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::NAN),
        Just(1e308),
        Just(-1e308),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(5e-324),
        Just(1e-320),
        Just(1e-300),
        Just(-1.0),
        Just(1e6),
        Just(1e-9),
        any::<f64>(),
    ]
    .prop_map(toml::Value::Float);
    let integers = prop_oneof![
        Just(i64::MAX),
        Just(i64::MIN),
        Just(0i64),
        Just(-1i64),
        Just(1i64 << 40),
        any::<i64>(),
    ]
    .prop_map(toml::Value::Integer);
    let strings = prop_oneof![
        Just(String::new()),
        Just("x".repeat(70_000)),
        Just("Schleifbahn-äöü-研磨-🙂".to_string()),
        Just("../../etc/passwd".to_string()),
        Just("normal".to_string()),
        Just("lognormal".to_string()),
        "\\PC{0,40}",
    ]
    .prop_map(toml::Value::String);
    let nested = Just(toml::Value::Table(toml::map::Map::from_iter([(
        "deep".to_string(),
        toml::Value::Table(toml::map::Map::from_iter([(
            "deeper".to_string(),
            toml::Value::Array(vec![toml::Value::Float(1.0); 3]),
        )])),
    )])));
    prop_oneof![
        4 => floats,
        2 => integers,
        2 => strings,
        1 => Just(toml::Value::Boolean(true)),
        1 => Just(toml::Value::Array(Vec::new())),
        1 => nested,
    ]
}

/// A mutation of one seed study.
#[derive(Clone, Debug)]
enum Mutation {
    Replace { leaf: usize, value: toml::Value },
    Remove { leaf: usize },
    DuplicateLastLine,
    Truncate { fraction: f64 },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        8 => (any::<usize>(), edge_value()).prop_map(|(leaf, value)| Mutation::Replace { leaf, value }),
        2 => any::<usize>().prop_map(|leaf| Mutation::Remove { leaf }),
        1 => Just(Mutation::DuplicateLastLine),
        1 => (0.0..1.0f64).prop_map(|fraction| Mutation::Truncate { fraction }),
    ]
}

fn mutate(text: &str, m: &Mutation) -> String {
    let mut doc: toml::Value = toml::from_str(text).expect("seed study parses");
    let mut all = Vec::new();
    leaves(&doc, &mut Vec::new(), &mut all);
    match m {
        Mutation::Replace { leaf, value } => {
            if let Some(v) = at(&mut doc, &all[leaf % all.len()]) {
                *v = value.clone();
            }
            toml::to_string(&doc).unwrap_or_else(|_| text.to_string())
        }
        Mutation::Remove { leaf } => {
            let path = &all[leaf % all.len()];
            if let Some((Step::Key(k), parent)) = path.split_last() {
                if let Some(toml::Value::Table(t)) = at(&mut doc, parent) {
                    t.remove(k);
                }
            }
            toml::to_string(&doc).unwrap_or_else(|_| text.to_string())
        }
        Mutation::DuplicateLastLine => {
            let last = text.lines().rev().find(|l| l.contains('=')).unwrap_or("");
            format!("{text}\n{last}\n")
        }
        Mutation::Truncate { fraction } => {
            let mut cut = (text.len() as f64 * fraction) as usize;
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            text[..cut].to_string()
        }
    }
}

/// Parses on a worker thread: Ok(result) or Err when it took too long.
fn parse_bounded(text: String) -> Result<Result<Study, String>, String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let result = std::panic::catch_unwind(|| {
            Study::parse(Path::new("fuzz.toml"), &text, "0".repeat(64)).map_err(|e| e.to_string())
        });
        let _ = tx.send(result);
    });
    match rx.recv_timeout(PARSE_DEADLINE) {
        Ok(Ok(result)) => Ok(result),
        Ok(Err(_)) => Err("panicked".into()),
        Err(_) => Err(format!("no answer within {PARSE_DEADLINE:?}: a hang")),
    }
}

/// The documented ranges an accepted study must respect, checked on its
/// nominal values (docs/study-file.md, "Value ranges"; written out here, not read from
/// the validator).
fn check_documented_ranges(study: &Study) -> Result<(), String> {
    let nominal = study.nominal_sample();
    let value = |p: &Param| p.value(&nominal);
    let within = |what: &str, x: f64, lo: f64, hi: f64| {
        if (lo..=hi).contains(&x) {
            Ok(())
        } else {
            Err(format!("{what} = {x} accepted outside [{lo}, {hi}]"))
        }
    };
    within("solver.time_step", study.solver.time_step, 1e-9, 0.1)?;
    within("steps per variant", study.steps_per_variant() as f64, 1.0, 1e9)?;
    within("machine.ms", value(&study.machine.ms), 1e-3, 1e4)?;
    within("machine.ks", value(&study.machine.ks), 1.0, 1e10)?;
    within("machine.kt", value(&study.machine.kt), 1.0, 1e16)?;
    within("machine.eccentricity", value(&study.machine.eccentricity), 0.0, 0.01)?;
    within("segments", study.segments.len() as f64, 1.0, 1000.0)?;
    within("study.name bytes", study.name.len() as f64, 1.0, 64.0)?;
    for seg in &study.segments {
        within("robot.m1", value(&seg.robot.m1), 1e-3, 1e4)?;
        within("robot.m2", value(&seg.robot.m2), 1e-3, 1e4)?;
        within("robot.k1", value(&seg.robot.k1), 1.0, 1e10)?;
        within("delta_start", value(&seg.delta_start), -0.05, 0.05)?;
        within("segment name bytes", seg.name.len() as f64, 1.0, 64.0)?;
    }
    Ok(())
}

fn fuzz_cases() -> u32 {
    std::env::var("GRINDMC_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3000)
}

#[test]
fn mutated_studies_give_a_study_or_a_clear_error() {
    let seeds = seed_studies();
    assert!(seeds.len() >= 4, "the seed corpus is the studies folder");
    let mut runner = TestRunner::new(Config {
        cases: fuzz_cases(),
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (0..seeds.len(), mutation());
    let outcome = runner.run(&strategy, |(k, m)| {
        let (path, text) = &seeds[k];
        let mutated = mutate(text, &m);
        let result =
            parse_bounded(mutated).map_err(|e| TestCaseError::fail(format!("{}: {m:?}: {e}", path.display())))?;
        match result {
            Ok(study) => check_documented_ranges(&study)
                .map_err(|e| TestCaseError::fail(format!("{}: {m:?}: {e}", path.display())))?,
            Err(message) => prop_assert!(
                message.starts_with("fuzz.toml"),
                "{}: {m:?}: the error must name the file: {message}",
                path.display()
            ),
        }
        Ok(())
    });
    if let Err(e) = outcome {
        panic!("{e}");
    }
}

#[test]
fn the_inputs_that_found_defects_are_refused() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        match parse_bounded(text) {
            Ok(Err(message)) => assert!(message.starts_with("fuzz.toml"), "{}: {message}", path.display()),
            Ok(Ok(_)) => panic!("{}: accepted", path.display()),
            Err(e) => panic!("{}: {e}", path.display()),
        }
        count += 1;
    }
    assert!(count >= 8, "the regression corpus is in tests/fuzz");
}
