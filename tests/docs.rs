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

/// The cluster recipe (docs/overnight.md) is the deployment files
/// themselves, shown whole, and the commands CI submits on its one-node
/// Slurm are the page's (with only the array size and CPUs overridden), so
/// that the three cannot drift.
#[test]
fn the_cluster_recipe_shows_the_deployment_files_ci_submits() {
    let readme = std::fs::read_to_string(root().join("docs/overnight.md")).expect("docs/overnight.md");
    for (file, fence) in [
        ("deploy/slurm/grindmc-array.sbatch", "```sh\n"),
        ("deploy/slurm/grindmc-merge.sbatch", "```sh\n"),
        ("deploy/k8s/grindmc-shards.yaml", "```yaml\n"),
    ] {
        let text = std::fs::read_to_string(root().join(file)).expect(file);
        assert!(
            readme.contains(&format!("{fence}{text}```\n")),
            "docs/overnight.md does not show {file} as it is"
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
            "merge=$(sbatch --parsable --dependency=afterok:\"$array\" --cpus-per-task=1 --mem=1G --output=\"$work/merge.log\" deploy/slurm/grindmc-merge.sbatch)",
        ),
    ] {
        assert!(readme.contains(readme_line), "docs/overnight.md lacks `{readme_line}`");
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

/// README and the pages it links to: the manual in docs/, TESTING.md and
/// BENCHMARKS.md.
fn manual_pages() -> Vec<PathBuf> {
    let mut pages: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    pages.sort();
    for file in ["README.md", "TESTING.md", "BENCHMARKS.md"] {
        pages.push(root().join(file));
    }
    pages
}

/// GitHub's anchor of a heading: lower case, punctuation dropped, spaces as dashes.
fn anchor_of(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == '-' || *c == '_' || *c == ' ')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The anchors of a Markdown page's headings (outside fenced blocks).
fn anchors(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            out.push(anchor_of(line.trim_start_matches('#')));
        }
    }
    out
}

/// The targets of the Markdown links `[text](target)` in `text`.
fn link_targets(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (k, _) in text.match_indices("](") {
        let rest = &text[k + 2..];
        if let Some(end) = rest.find(')') {
            out.push(rest[..end].to_string());
        }
    }
    out
}

#[test]
fn every_link_of_the_manual_resolves() {
    let mut checked = 0;
    let mut broken = Vec::new();
    for page in manual_pages() {
        let text = std::fs::read_to_string(&page).expect("page");
        for target in link_targets(&text) {
            if target.starts_with("http") || target.contains(' ') {
                continue;
            }
            checked += 1;
            let (file, anchor) = target.split_once('#').unwrap_or((&target, ""));
            let linked = match file {
                "" => page.clone(),
                f => page.parent().expect("folder").join(f),
            };
            let Ok(linked_text) = std::fs::read_to_string(&linked) else {
                broken.push(format!("{}: {target}: no such file", page.display()));
                continue;
            };
            if !anchor.is_empty() && !anchors(&linked_text).iter().any(|a| a == anchor) {
                broken.push(format!("{}: {target}: no such heading", page.display()));
            }
        }
    }
    assert!(checked > 20, "only {checked} links found: the scan is broken");
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn the_anchor_rule_is_githubs() {
    assert_eq!(
        anchor_of(" `[targets]` (the plant's targets, judged at 95 %)"),
        "targets-the-plants-targets-judged-at-95-"
    );
    assert_eq!(anchor_of("Exit codes"), "exit-codes");
    assert_eq!(
        link_targets("see [a](b.md#c) and [d](#e)."),
        ["b.md#c".to_string(), "#e".to_string()]
    );
}

/// README is the front door: short, with the one command that runs the
/// default study and the one that runs the tests, and links to the manual.
#[test]
fn readme_is_a_front_door() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let lines = readme.lines().count();
    assert!(lines <= 250, "README.md has {lines} lines; the manual belongs in docs/");
    assert!(readme.contains("\ncargo run --release -- run studies/basin-mixer.toml\n"));
    assert!(readme.contains("\ncargo test\n"));
    let ci = std::fs::read_to_string(root().join(".ci/run")).expect(".ci/run");
    assert!(
        ci.lines().any(|l| l.trim() == "cargo test"),
        ".ci/run does not run README's test command"
    );
    for page in [
        "docs/tutorial.md",
        "docs/commands.md",
        "docs/study-file.md",
        "docs/output.md",
        "docs/architecture.md",
    ] {
        assert!(readme.contains(&format!("]({page})")), "README does not link {page}");
    }
}

/// Every source file under `src/` is named, with its job, on the
/// architecture page.
#[test]
fn the_architecture_page_names_every_module() {
    let page = std::fs::read_to_string(root().join("docs/architecture.md")).expect("docs/architecture.md");
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).expect("read_dir").flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    let mut files = Vec::new();
    walk(&root().join("src"), &mut files);
    assert!(files.len() > 60, "only {} sources found", files.len());
    let missing: Vec<String> = files
        .iter()
        .map(|f| f.strip_prefix(root()).expect("under the root").display().to_string())
        .filter(|rel| !page.contains(&format!("| `{rel}` | ")))
        .collect();
    assert!(
        missing.is_empty(),
        "docs/architecture.md does not name (as a table row `| `path` | job |`):\n{}",
        missing.join("\n")
    );
    let stale: Vec<&str> = page
        .lines()
        .filter_map(|l| l.strip_prefix("| `")?.split('`').next())
        .filter(|rel| rel.starts_with("src/") && !root().join(rel).exists())
        .collect();
    assert!(
        stale.is_empty(),
        "docs/architecture.md names files that do not exist: {stale:?}"
    );
}

/// A generated page is committed as generated (`GRINDMC_BLESS_DOCS=1`
/// rewrites it first).
fn assert_committed_as_generated(page: &str, generated: &str) {
    let path = root().join(page);
    if std::env::var_os("GRINDMC_BLESS_DOCS").is_some() {
        std::fs::write(&path, generated).unwrap_or_else(|e| panic!("write {page}: {e}"));
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{page} is stale: regenerate it with GRINDMC_BLESS_DOCS=1 cargo test docs"
    );
}

/// docs/columns.md is what the schemas say (`GRINDMC_BLESS_DOCS=1`
/// rewrites it).
#[test]
fn the_column_reference_is_generated_from_the_schemas() {
    let generated = grindmc::output::reference::columns_markdown();
    assert_committed_as_generated("docs/columns.md", &generated);
    for column in ["`p_loss`", "`fn_max_p99`", "`p_scrap`", "`needed_casting_dctg`"] {
        assert!(generated.contains(column), "the reference lacks {column}");
    }
}

/// docs/study-keys.md is what the study's quantity list says
/// (`GRINDMC_BLESS_DOCS=1` rewrites it).
#[test]
fn the_study_key_reference_is_generated_from_the_validated_keys() {
    let generated = grindmc::study::keys::reference_markdown();
    assert_committed_as_generated("docs/study-keys.md", &generated);
    for key in [
        "`robot.m1`",
        "`machine.kt`",
        "`path.segment[].delta_start`",
        "`tolerances.placement`",
    ] {
        assert!(generated.contains(key), "the reference lacks {key}");
    }
}

/// The output block of README's Quick start is what the default study
/// prints: every line shown, in order (`...` stands for lines left out),
/// the last (the machine's speed and the results folder) by its start.
#[test]
fn readme_shows_what_the_default_study_prints() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let start = readme.find("```text\n").expect("README shows the run's output") + "```text\n".len();
    let end = start + readme[start..].find("```").expect("the block ends");
    let shown: Vec<&str> = readme[start..end].lines().collect();
    let dir = tempfile::tempdir().expect("temp dir");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args(["run", "studies/basin-mixer.toml", "--out"])
        .arg(dir.path().join("basin-mixer"))
        .current_dir(root())
        .output()
        .expect("grindmc runs");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let printed = String::from_utf8_lossy(&run.stdout).into_owned();
    let printed: Vec<&str> = printed.lines().map(str::trim_end).collect();
    let (last_shown, body) = shown.split_last().expect("lines shown");
    let mut at = 0;
    for line in body.iter().map(|l| l.trim_end()).filter(|l| l.trim() != "...") {
        match printed[at..].iter().position(|p| *p == line) {
            Some(k) => at += k + 1,
            None => panic!(
                "README shows `{line}`, which the run does not print (in this order):\n{}",
                printed.join("\n")
            ),
        }
    }
    // "10000 variants, 2.15 s of integration (…) on CPU, …; results in …":
    // the count is the study's, the rest the machine's.
    let count = |l: &str| l.split(", ").next().unwrap_or_default().to_string();
    let last_printed = printed.last().expect("the run prints");
    assert!(
        last_shown.contains(" s of integration ("),
        "README's last line is the timing line"
    );
    assert_eq!(
        count(last_shown),
        count(last_printed),
        "README's last line `{last_shown}` and the run's `{last_printed}` differ before the timing"
    );
}

/// The error messages docs/commands.md shows are what grindmc prints: each
/// from the kitchen spout (its comment header left out) with one mistake,
/// as `studies/spout.toml`; a shown line that ends in `…` is a prefix.
#[test]
fn the_error_messages_the_commands_page_shows_are_printed() {
    let page = std::fs::read_to_string(root().join("docs/commands.md")).expect("docs/commands.md");
    let at = page
        .find("Error messages name the file")
        .expect("the commands page shows error messages");
    let start = at + page[at..].find("```text\n").expect("a text block") + "```text\n".len();
    let end = start + page[start..].find("```").expect("the block ends");
    let shown: Vec<&str> = page[start..end].lines().collect();
    let spout = std::fs::read_to_string(root().join("studies/kitchen-spout.toml")).expect("kitchen spout");
    let base: Vec<&str> = spout
        .lines()
        .skip_while(|l| l.starts_with('#') || l.is_empty())
        .collect();
    let edited = |edit: &dyn Fn(&mut toml_edit::DocumentMut)| {
        let mut doc: toml_edit::DocumentMut = base.join("\n").parse().expect("the spout parses");
        edit(&mut doc);
        doc.to_string()
    };
    let mut with_typo = base.clone();
    with_typo.insert(26, "ktt = 5.3e5");
    let studies = [
        edited(&|d| d["path"]["segment"][3]["duration"] = toml_edit::value(-0.5)),
        edited(&|d| d["path"]["segment"][0]["delta_start"] = toml_edit::value(0.9)),
        with_typo.join("\n"),
    ];
    assert_eq!(shown.len(), studies.len(), "one study per message shown");
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::create_dir(dir.path().join("studies")).expect("studies/");
    for (line, study) in shown.iter().zip(&studies) {
        std::fs::write(dir.path().join("studies/spout.toml"), study).expect("write the study");
        let check = std::process::Command::new(env!("CARGO_BIN_EXE_grindmc"))
            .args(["check", "studies/spout.toml"])
            .current_dir(dir.path())
            .output()
            .expect("grindmc runs");
        assert_eq!(check.status.code(), Some(2), "a bad study exits 2");
        let stderr = String::from_utf8_lossy(&check.stderr);
        let printed = stderr.lines().find(|l| l.starts_with("error:")).unwrap_or_default();
        match line.strip_suffix("…)") {
            Some(prefix) => assert!(printed.starts_with(prefix), "shown `{line}`, printed `{printed}`"),
            None => assert_eq!(printed, *line, "shown and printed differ"),
        }
    }
}
