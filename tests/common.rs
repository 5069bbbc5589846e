//! Shared fixtures: the studies in `studies/` and a helper to run them.

use std::path::PathBuf;

use grindmc::app::{simulate, RunResults};
use grindmc::engine::cpu::CpuEngine;
use grindmc::study::Study;

pub fn study_path(relative: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("studies").join(relative)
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
