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
            let class = |word: &str| {
                let cell = format!("  {word:<9}  ");
                stdout(&o).lines().filter(|l| l.contains(&cell)).count()
            };
            let claim = format!(
                "marks {} of the 21 points `in`, {} `out` and {} `undecided`",
                class("in"),
                class("out"),
                class("undecided")
            );
            assert!(
                tutorial.contains(&claim),
                "the tutorial's count of window points: want `{claim}`"
            );
        }
        if line.starts_with("grindmc tune") {
            let row = stdout(&o)
                .lines()
                .find(|l| l.contains("  lever-top  "))
                .map(|l| l.split_whitespace().nth(2).unwrap_or("").to_string())
                .unwrap_or_else(|| panic!("no lever-top row in\n{}", text(&o)));
            let claim = format!("It chooses {row} µm");
            assert!(tutorial.contains(&claim), "the tutorial's tuned shift: want `{claim}`");
            assert!(stdout(&o).contains("TUNED PROGRAM MEETS TARGETS"), "{}", text(&o));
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

/// The tutorial's sweep judges each grid point by the targets' 95 % rule,
/// recomputed here from sweep.parquet's own intervals and targets: in
/// when every target's interval lies at or below it, out when one lies
/// above, undecided otherwise. The targets are the study's (lever-top
/// `p_loss` 1 %, part scrap 5 %), else 1 % where the share applies
/// (`p_under` on the lever top, `p_over` wherever there is a limit), none
/// on an air move's contact; `--segment` judges only that segment, not the
/// part, and `--p-under-target` replaces the share's target.
/// The printed window words, the classes recomputed from the file, and
/// point 0's (segment, share, target) triples.
type Judged = (Vec<String>, Vec<&'static str>, Vec<(String, String, Option<f64>)>);

#[test]
fn the_tutorial_sweep_judges_every_target_on_its_interval() {
    use arrow_array::cast::AsArray;
    use arrow_array::types::Float64Type;
    use arrow_array::Array;

    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("lever.toml"), block(&tutorial(), "study")).unwrap();
    let sweep = "grindmc sweep lever.toml --param tolerances.placement=0:6e-4:7 --param path.wheel_speed=25:35:3";
    // (point, window word) from the printed table; per point the classes
    // recomputed from the file; (segment, share) → target per row.
    let judge_file = |options: &str, out: &str| -> Judged {
        let o = grindmc(dir.path(), &format!("{sweep} {options} --out {out}"));
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        let printed: Vec<String> = stdout(&o)
            .lines()
            .skip(1)
            .take(21)
            .map(|l| {
                let words: Vec<&str> = l.split_whitespace().collect();
                // The window word, and `scrap` where the part's scrap alone decides.
                match l.ends_with("  part p_scrap") {
                    true => format!("{} scrap", words[3]),
                    false => words[3].to_string(),
                }
            })
            .collect();
        let b = crate::common::read_batch(&dir.path().join(out).join("sweep.parquet"));
        let num = |c: &str| {
            b.column_by_name(c)
                .unwrap_or_else(|| panic!("{c}"))
                .as_primitive::<Float64Type>()
                .clone()
        };
        let at = |c: &arrow_array::PrimitiveArray<Float64Type>, r: usize| (!c.is_null(r)).then(|| c.value(r));
        let point = b
            .column_by_name("point")
            .unwrap()
            .as_primitive::<arrow_array::types::UInt32Type>()
            .clone();
        let names = b.column_by_name("segment_name").unwrap().as_string::<i32>().clone();
        // Per point: any fail, any undecided, any target.
        let mut state = [(false, false, false); 21];
        let mut targets = Vec::new();
        let mut judge = |k: usize, lo: Option<f64>, hi: Option<f64>, t: Option<f64>| {
            if let Some(t) = t {
                let s = &mut state[k];
                s.2 = true;
                match (lo, hi) {
                    (_, Some(hi)) if hi <= t => {}
                    (Some(lo), _) if lo > t => s.0 = true,
                    _ => s.1 = true,
                }
            }
        };
        for share in ["p_loss", "p_over", "p_under"] {
            let (lo, hi, t) = (
                num(&format!("{share}_lo")),
                num(&format!("{share}_hi")),
                num(&format!("target_{share}")),
            );
            for r in 0..b.num_rows() {
                judge(point.value(r) as usize, at(&lo, r), at(&hi, r), at(&t, r));
                if point.value(r) == 0 {
                    targets.push((names.value(r).to_string(), share.to_string(), at(&t, r)));
                }
            }
        }
        let (lo, hi, t) = (num("p_scrap_lo"), num("p_scrap_hi"), num("target_scrap"));
        let mut seen = [false; 21];
        for r in 0..b.num_rows() {
            let k = point.value(r) as usize;
            if !std::mem::replace(&mut seen[k], true) {
                judge(k, at(&lo, r), at(&hi, r), at(&t, r));
                if k == 0 {
                    targets.push(("part".into(), "p_scrap".into(), at(&t, r)));
                }
            }
        }
        let classes = state
            .iter()
            .map(|&(fail, undecided, _)| match (fail, undecided) {
                (true, _) => "out",
                (false, true) => "undecided",
                (false, false) => "in",
            })
            .collect();
        (printed, classes, targets)
    };

    let window = |printed: &[String]| {
        printed
            .iter()
            .map(|w| w.split(' ').next().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    let (printed, classes, targets) = judge_file("", "all");
    assert_eq!(window(&printed), classes, "the printed window against the 95 % rule");
    let want = |seg: &str, share: &str| {
        targets
            .iter()
            .find(|(s, h, _)| s == seg && h == share)
            .unwrap_or_else(|| panic!("{seg} {share}"))
            .2
    };
    assert_eq!(want("lever-top", "p_loss"), Some(0.01), "the study's");
    assert_eq!(want("lever-top", "p_under"), Some(0.01), "1 % where the study has none");
    assert_eq!(want("part", "p_scrap"), Some(0.05), "the study's part target");
    assert_eq!(want("approach", "p_loss"), None, "an air move's contact is not judged");
    assert_eq!(
        want("approach", "p_under"),
        None,
        "nor its under-force, though it has the path's fn_min_limit"
    );
    assert_eq!(
        want("approach", "p_over"),
        Some(0.01),
        "its over-force is: the touch-down"
    );
    let default = grindmc::output::sweep::read_sweep(&dir.path().join("all/sweep.parquet")).unwrap();
    assert_eq!(
        default.p_loss_target, 0.01,
        "the p_loss target of a segment without its own"
    );
    assert!(classes.contains(&"undecided") && classes.contains(&"in") && classes.contains(&"out"));

    // Every segment target lenient: the part's scrap target alone decides
    // some points, and they are out.
    let (printed, classes, _) = judge_file(
        "--p-loss-target 0.5 --p-under-target 0.5 --p-over-target 0.5",
        "lenient",
    );
    assert_eq!(window(&printed), classes, "the printed window against the 95 % rule");
    assert!(printed.iter().any(|w| w == "out scrap"), "{printed:?}");
    let lenient = grindmc::output::sweep::read_sweep(&dir.path().join("lenient/sweep.parquet")).unwrap();
    assert_eq!(lenient.p_loss_target, 0.5, "--p-loss-target");

    // One segment, with its own p_under target: the part is not judged.
    let o = grindmc(
        dir.path(),
        &format!("{sweep} --segment lever-top --p-under-target 0.5 --out one"),
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let b = crate::common::read_batch(&dir.path().join("one/sweep.parquet"));
    let names = b.column_by_name("segment_name").unwrap().as_string::<i32>().clone();
    let under = b
        .column_by_name("target_p_under")
        .unwrap()
        .as_primitive::<Float64Type>()
        .clone();
    let scrap = b
        .column_by_name("target_scrap")
        .unwrap()
        .as_primitive::<Float64Type>()
        .clone();
    let over = b
        .column_by_name("target_p_over")
        .unwrap()
        .as_primitive::<Float64Type>()
        .clone();
    for r in 0..b.num_rows() {
        assert!(scrap.is_null(r), "the part is not judged with --segment");
        if names.value(r) == "lever-top" {
            assert_eq!(under.value(r), 0.5);
        } else {
            assert!(under.is_null(r) && over.is_null(r), "{} is not judged", names.value(r));
        }
    }
}
