//! docs/tutorial.md ("Your first study"), followed literally: its study
//! file, its commands (run by the real binary in a fresh folder) and the
//! outputs it shows must be what grindmc prints.

use std::path::Path;
use std::process::{Command, Output};

use crate::common::output_text as text;

/// The tutorial page.
fn tutorial() -> String {
    let page = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/tutorial.md")).unwrap();
    assert!(
        page.starts_with("# Your first study"),
        "docs/tutorial.md is the tutorial"
    );
    page
}

/// The fenced block right after `<!-- tutorial:NAME -->`.
fn block(tutorial: &str, name: &str) -> String {
    let marker = format!("<!-- tutorial:{name} -->\n");
    let at = tutorial.find(&marker).unwrap_or_else(|| panic!("no {marker}")) + marker.len();
    let body = &tutorial[at..];
    let open = body.find('\n').unwrap() + 1;
    let close = body[open..].find("```").unwrap();
    body[open..open + close].to_string()
}

/// Every `sh` block's lines, in order.
fn shell_lines(tutorial: &str) -> Vec<String> {
    let mut lines = Vec::new();
    let mut rest = tutorial;
    while let Some(at) = rest.find("```sh\n") {
        let body = &rest[at + 6..];
        let close = body.find("```").unwrap();
        lines.extend(body[..close].lines().map(str::to_string));
        rest = &body[close..];
    }
    lines
}

/// `grindmc ARGS` in `dir`, the words of a tutorial command line.
fn grindmc(dir: &Path, line: &str) -> Output {
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(words[0], "grindmc", "{line}");
    Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args(&words[1..])
        .current_dir(dir)
        .env("WGPU_BACKEND", "metal")
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn readme_tutorial_runs_as_written_and_prints_what_it_shows() {
    let tutorial = tutorial();
    let dir = tempfile::tempdir().unwrap();
    let study = block(&tutorial, "study");
    std::fs::write(dir.path().join("lever.toml"), &study).unwrap();

    let check = grindmc(dir.path(), "grindmc check lever.toml");
    assert_eq!(check.status.code(), Some(0), "{}", text(&check));
    assert_eq!(
        stdout(&check),
        block(&tutorial, "check"),
        "check's output differs from the tutorial's"
    );
    assert!(
        !String::from_utf8_lossy(&check.stderr).contains("warning"),
        "{}",
        text(&check)
    );

    let run = grindmc(dir.path(), "grindmc run lever.toml");
    assert_eq!(
        run.status.code(),
        Some(6),
        "the tutorial says exit status 6: {}",
        text(&run)
    );
    let before = block(&tutorial, "verdict-before");
    assert!(
        stdout(&run).contains(&before),
        "the tutorial's verdict {before} not in\n{}",
        stdout(&run)
    );

    let lines = shell_lines(&tutorial);
    let (sweep_lines, fix_lines) = lines.split_at(lines.iter().position(|l| l.starts_with("grindmc run")).unwrap());
    for line in sweep_lines {
        let o = grindmc(dir.path(), line);
        assert_eq!(o.status.code(), Some(0), "{line}: {}", text(&o));
        if line.starts_with("grindmc sweep") {
            let inside = stdout(&o).lines().filter(|l| l.contains("  in  ")).count();
            let claim = format!("marks {inside} of the 21 points `in`");
            assert!(
                tutorial.contains(&claim),
                "the tutorial's count of window points: want `{claim}`"
            );
        }
    }

    // "the three `0.4e-3` in the file become `0.8e-3`"
    assert_eq!(study.matches("0.4e-3").count(), 3);
    std::fs::write(dir.path().join("lever.toml"), study.replace("0.4e-3", "0.8e-3")).unwrap();
    let after = block(&tutorial, "verdict-after");
    for line in fix_lines {
        let o = grindmc(dir.path(), line);
        assert_eq!(o.status.code(), Some(0), "{line}: {}", text(&o));
        if line.starts_with("grindmc run") {
            assert!(
                stdout(&o).contains(&after),
                "the tutorial's verdict {after} not in\n{}",
                stdout(&o)
            );
        }
    }
    assert!(dir.path().join("results/lever-0.8mm/report.html").exists());
    // Over the first program's folder, the edited program is refused.
    let o = grindmc(dir.path(), "grindmc run lever.toml");
    assert_eq!(o.status.code(), Some(5), "{}", text(&o));
}
