//! The layers of docs/architecture.md, checked on the source: every
//! `crate::…` path in a module names a module of a lower layer (or its own).
//! A new arrow upwards, or a cycle, fails here with the file and line.

use std::path::{Path, PathBuf};

/// Top-level modules of `src/` by layer, lowest first (docs/architecture.md).
const LAYERS: &[&[&str]] = &[
    &["model", "numbers"],
    &["study"],
    &["sampling"],
    &["engine", "stats"],
    &["output"],
    &["interrupt"],
    &["app"],
    &["present"],
    &["report"],
    &["cli"],
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read_dir").flatten() {
        let p = entry.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a source file belongs to (`src/app/merge.rs` → app).
fn module_of(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).expect("under src");
    let first = rel
        .components()
        .next()
        .expect("component")
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

/// Modules named by `crate::name` in `line`, inside `use crate::{a, b::c}` too.
fn crate_paths(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (k, _) in line.match_indices("crate::") {
        let rest = &line[k + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            for item in group.split([',', '}']) {
                let name: String = item
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    out.push(name);
                }
            }
        } else {
            out.push(rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect());
        }
    }
    out
}

#[test]
fn every_import_points_down_the_layers() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    let mut wrong = Vec::new();
    let mut checked = 0;
    for file in &files {
        let module = module_of(&src, file);
        let Some(own) = layer_of(&module) else {
            // lib.rs and main.rs sit above everything.
            assert!(
                matches!(module.as_str(), "lib" | "main"),
                "{}: module `{module}` has no layer in tests/layers.rs",
                file.display()
            );
            continue;
        };
        let text = std::fs::read_to_string(file).expect("source");
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("//") {
                continue;
            }
            for target in crate_paths(line) {
                checked += 1;
                if target == module || target == "self" {
                    continue;
                }
                match layer_of(&target) {
                    Some(l) if l < own => {}
                    _ => wrong.push(format!(
                        "{}:{}: {module} → {target}: {}",
                        file.display(),
                        n + 1,
                        line.trim()
                    )),
                }
            }
        }
    }
    assert!(checked > 50, "only {checked} crate paths found: the scan is broken");
    assert!(wrong.is_empty(), "imports against the layers:\n{}", wrong.join("\n"));
}

#[test]
fn the_scanner_reads_grouped_imports() {
    assert_eq!(crate_paths("use crate::{model, study::Study};"), ["model", "study"]);
    assert_eq!(
        crate_paths("let x = crate::stats::Z95 + crate::model::f();"),
        ["stats", "model"]
    );
}

/// The external crates of the results files: only `output` (and the
/// layers below it that never touch files) may name them, and only
/// `output` may name its own Parquet file layer, `output::parquet`.
const FILE_FORMAT_CRATES: [&str; 5] = ["arrow_array", "arrow_schema", "arrow_select", "arrow", "parquet"];

/// Layers above `output` that read and write results only through it.
const THROUGH_OUTPUT: [&str; 5] = ["interrupt", "app", "present", "report", "cli"];

/// The external crate a path in `line` starts at, if it is one of
/// [`FILE_FORMAT_CRATES`]: `arrow_array::RecordBatch` or `parquet::file`,
/// not `crate::output::parquet::RunMetadata` (a module of `output`).
fn file_format_paths(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    for name in FILE_FORMAT_CRATES {
        for (k, _) in line.match_indices(&format!("{name}::")) {
            let before = line[..k].chars().next_back();
            let at_root = !before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':');
            if at_root {
                out.push(name.to_string());
            }
        }
    }
    out
}

#[test]
fn only_output_names_the_file_format_crates() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    let mut wrong = Vec::new();
    let mut scanned = 0;
    for file in &files {
        let module = module_of(&src, file);
        if !THROUGH_OUTPUT.contains(&module.as_str()) {
            continue;
        }
        scanned += 1;
        let text = std::fs::read_to_string(file).expect("source");
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("//") {
                continue;
            }
            let own_layer = line.contains("output::parquet").then(|| "output::parquet".to_string());
            for name in file_format_paths(line).into_iter().chain(own_layer) {
                wrong.push(format!(
                    "{}:{}: {module} names {name}: {}",
                    file.display(),
                    n + 1,
                    line.trim()
                ));
            }
        }
    }
    assert!(
        scanned > 20,
        "only {scanned} files of app, report and cli found: the scan is broken"
    );
    assert!(
        wrong.is_empty(),
        "Arrow or Parquet, or output's Parquet layer, named outside output/ (add a typed reader or writer to the table's module instead):\n{}",
        wrong.join("\n")
    );
}

/// What `report` may use of `app`: computations on results it has read
/// through `output` (a comparison, a variant's trace), never file names or
/// readers.
const REPORT_USES_OF_APP: [&str; 2] = ["compare", "trace"];

#[test]
fn report_reads_results_only_through_output() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src/report");
    let mut files = Vec::new();
    sources(&dir, &mut files);
    let mut wrong = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).expect("source");
        for (n, line) in text.lines().enumerate() {
            for (k, _) in line.match_indices("crate::app::") {
                let module: String = line[k + "crate::app::".len()..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !REPORT_USES_OF_APP.contains(&module.as_str()) {
                    wrong.push(format!("{}:{}: app::{module}: {}", file.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(files.len() >= 3, "the report's sources were not found");
    assert!(
        wrong.is_empty(),
        "report uses app beyond its computations:\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_scanner_tells_a_crate_from_a_module() {
    assert_eq!(file_format_paths("use arrow_array::RecordBatch;"), ["arrow_array"]);
    assert_eq!(file_format_paths("let m = parquet::file::metadata::x();"), ["parquet"]);
    assert!(file_format_paths("use crate::output::parquet::RunMetadata;").is_empty());
    assert!(file_format_paths("use super::parquet::{read_table};").is_empty());
    assert_eq!(
        file_format_paths("f(&x, arrow_schema::ArrowError::X)"),
        ["arrow_schema"]
    );
}

/// The submodule of its layer a source file is part of: `src/output/segments.rs`
/// → `segments`, `src/app/tune/search.rs` → `tune`; `None` for a layer's
/// root (`mod.rs`, which declares and re-exports the others) and for
/// single-file layers.
fn submodule_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).expect("under src");
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    match parts.as_slice() {
        [_, f] if f == "mod.rs" => None,
        [_, f] => Some(f.trim_end_matches(".rs").to_string()),
        [_, sub, ..] => Some(sub.clone()),
        _ => None,
    }
}

/// The sibling submodules `line` of a file in layer `layer` names:
/// `super::x` (from a file directly in the layer's folder) and
/// `crate::layer::x`, grouped imports included.
fn sibling_paths(line: &str, layer: &str, depth: usize) -> Vec<String> {
    let mut out = Vec::new();
    let mut prefixes = vec![format!("crate::{layer}::")];
    if depth == 2 {
        prefixes.push("super::".to_string());
    }
    for prefix in &prefixes {
        for (k, _) in line.match_indices(prefix.as_str()) {
            let before = line[..k].chars().next_back();
            if prefix == "super::" && before.is_some_and(|c| c == ':' || c.is_alphanumeric()) {
                continue;
            }
            let rest = &line[k + prefix.len()..];
            let names: Vec<&str> = match rest.strip_prefix('{') {
                Some(group) => group.split([',', '}']).collect(),
                None => vec![rest],
            };
            for item in names {
                let name: String = item
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() && name != "self" {
                    out.push(name);
                }
            }
        }
    }
    out
}

/// No two submodules of one layer import each other, directly or round a
/// longer loop (a layer's root, `mod.rs`, aside): a cycle means the two
/// share a fact that belongs in a module of its own.
#[test]
fn no_layer_has_a_cycle_between_its_modules() {
    use std::collections::{BTreeMap, BTreeSet};
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    // layer → submodule → the siblings it imports
    let mut graph: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for file in &files {
        let layer = module_of(&src, file);
        let Some(own) = submodule_of(&src, file) else { continue };
        let depth = file.strip_prefix(&src).expect("under src").components().count();
        let text = std::fs::read_to_string(file).expect("source");
        let edges = graph.entry(layer.clone()).or_default().entry(own.clone()).or_default();
        for line in text.lines().filter(|l| !l.trim_start().starts_with("//")) {
            for target in sibling_paths(line, &layer, depth) {
                if target != own {
                    edges.insert(target);
                }
            }
        }
    }
    let mut cycles = Vec::new();
    for (layer, modules) in &graph {
        for start in modules.keys() {
            // Depth-first from `start`: a path back to it is a cycle.
            let mut stack = vec![(start.clone(), vec![start.clone()])];
            let mut seen = BTreeSet::new();
            while let Some((at, path)) = stack.pop() {
                for next in modules.get(&at).into_iter().flatten() {
                    if next == start {
                        let mut cycle = path.clone();
                        cycle.push(start.clone());
                        cycles.push(format!("{layer}: {}", cycle.join(" → ")));
                    } else if modules.contains_key(next) && seen.insert(next.clone()) {
                        let mut longer = path.clone();
                        longer.push(next.clone());
                        stack.push((next.clone(), longer));
                    }
                }
            }
        }
    }
    assert!(
        graph.get("output").is_some_and(|m| m.len() > 10),
        "the scan found too few modules of output"
    );
    assert!(
        cycles.is_empty(),
        "modules that import each other:\n{}",
        cycles.join("\n")
    );
}

#[test]
fn the_sibling_scanner_reads_super_and_crate_paths() {
    assert_eq!(
        sibling_paths("use super::{atomic::write_text_atomic, files::X};", "output", 2),
        ["atomic", "files"]
    );
    assert_eq!(
        sibling_paths("use crate::output::parquet::RunMetadata;", "output", 3),
        ["parquet"]
    );
    assert!(sibling_paths("use super::search::Window;", "app", 3).is_empty());
}
