//! The model document: every `docs/model.md §N` cited anywhere in the
//! repository names a section that exists, and nothing points outside the
//! repository for the model.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The numbers of the `## N. Title` headings of docs/model.md.
fn sections() -> Vec<u32> {
    let text = std::fs::read_to_string(root().join("docs/model.md")).expect("docs/model.md");
    text.lines()
        .filter_map(|l| l.strip_prefix("## "))
        .filter_map(|l| l.split('.').next()?.parse().ok())
        .collect()
}

/// Files of the repository that may cite the model: sources, kernels,
/// studies, tests, docs and the top-level Markdown.
fn repository_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).expect("read_dir").flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(&path, out);
            } else if matches!(
                path.extension().and_then(|e| e.to_str()),
                Some("rs" | "wgsl" | "toml" | "md" | "py" | "svg")
            ) {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    for dir in ["src", "kernels", "studies", "tests", "docs", ".ci"] {
        walk(&root().join(dir), &mut out);
    }
    for file in ["README.md", "BENCHMARKS.md", "Cargo.toml"] {
        out.push(root().join(file));
    }
    out.retain(|p| p.exists());
    out
}

/// Section numbers cited after `docs/model.md §` in `text`: `§7`, `§3–6`
/// and `§4-5` (a range cites both ends).
fn citations(text: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for part in text.split("docs/model.md §").skip(1) {
        let mut numbers: Vec<u32> = Vec::new();
        let mut rest = part;
        loop {
            let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
            if digits.is_empty() {
                break;
            }
            numbers.push(digits.parse().expect("section number"));
            rest = &rest[digits.len()..];
            match rest.chars().next() {
                Some(c @ ('–' | '-')) => rest = &rest[c.len_utf8()..],
                _ => break,
            }
        }
        out.extend(numbers);
    }
    out
}

#[test]
fn every_cited_model_section_exists() {
    let have = sections();
    assert!(have.len() >= 13, "docs/model.md has sections {have:?}");
    let mut cited = 0;
    let mut missing = Vec::new();
    for file in repository_files() {
        let text = std::fs::read_to_string(&file).unwrap_or_default();
        for n in citations(&text) {
            cited += 1;
            if !have.contains(&n) {
                missing.push(format!("{}: §{n}", file.display()));
            }
        }
    }
    assert!(cited > 40, "only {cited} citations found: the scan is broken");
    assert!(
        missing.is_empty(),
        "cited sections missing from docs/model.md:\n{}",
        missing.join("\n")
    );
}

#[test]
fn the_citation_scanner_reads_single_sections_and_ranges() {
    assert_eq!(
        citations("see docs/model.md §7, and docs/model.md §3–6 or docs/model.md §4-5."),
        vec![7, 3, 6, 4, 5]
    );
    assert_eq!(citations("docs/model.md §12 worked example"), vec![12]);
}

#[test]
fn the_model_is_documented_inside_the_repository() {
    let outside = ["shared/", "MODEL.md", "paper.md"];
    let mut found = Vec::new();
    for file in repository_files() {
        if file.ends_with("tests/docs.rs") {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap_or_default();
        for (n, line) in text.lines().enumerate() {
            if outside.iter().any(|o| line.contains(o)) {
                found.push(format!("{}:{}: {line}", file.display(), n + 1));
            }
        }
    }
    assert!(
        found.is_empty(),
        "references to a model outside the repository:\n{}",
        found.join("\n")
    );
    let svg = std::fs::read_to_string(root().join("docs/geometry.svg")).expect("docs/geometry.svg");
    for label in ["θ1", "θ2", "α", "δ", "contact normal", "contact wheel"] {
        assert!(svg.contains(label), "the geometry figure lacks {label}");
    }
}

/// README's cluster recipe is the deployment files themselves, shown whole,
/// and the commands CI submits on its one-node Slurm are README's (with
/// only the array size and CPUs overridden), so that the three cannot drift.
#[test]
fn readme_shows_the_deployment_files_ci_submits() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    for (file, fence) in [
        ("deploy/slurm/grindmc-array.sbatch", "```sh\n"),
        ("deploy/slurm/grindmc-merge.sbatch", "```sh\n"),
        ("deploy/k8s/grindmc-shards.yaml", "```yaml\n"),
    ] {
        let text = std::fs::read_to_string(root().join(file)).expect(file);
        assert!(
            readme.contains(&format!("{fence}{text}```\n")),
            "README does not show {file} as it is"
        );
    }
    let ci = std::fs::read_to_string(root().join("tests/slurm/array_and_merge.sh")).expect("CI's Slurm script");
    for (readme_line, ci_line) in [
        (
            "array=$(sbatch --parsable deploy/slurm/grindmc-array.sbatch)",
            "array=$(sbatch --parsable --array=0-3 --cpus-per-task=1 --output=\"$work/array-%a.log\" deploy/slurm/grindmc-array.sbatch)",
        ),
        (
            "sbatch --dependency=afterok:\"$array\" deploy/slurm/grindmc-merge.sbatch",
            "merge=$(sbatch --parsable --dependency=afterok:\"$array\" --cpus-per-task=1 --output=\"$work/merge.log\" deploy/slurm/grindmc-merge.sbatch)",
        ),
    ] {
        assert!(readme.contains(readme_line), "README lacks `{readme_line}`");
        assert!(ci.contains(ci_line), "tests/slurm/array_and_merge.sh lacks `{ci_line}`");
    }
    let ci_run = std::fs::read_to_string(root().join(".ci/run")).expect(".ci/run");
    assert!(
        ci_run.contains("tests/slurm/array_and_merge.sh"),
        ".ci/run does not run the Slurm recipe"
    );
    assert!(
        ci_run.contains("tests/clients/check_k8s.py deploy/k8s"),
        ".ci/run does not check the manifests"
    );
}
