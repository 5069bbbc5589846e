//! `grindmc report` and `grindmc sweep` through the real binary: the HTML is
//! well formed, self-contained and has every figure; a sweep point at the
//! study's own value reproduces a plain run; bad input is refused clearly.
//! (CI also renders the report in headless Chromium: tests/clients/check_report.py.)

use std::path::Path;
use std::process::{Command, Output};

use grindmc::app::simulate;
use grindmc::output::files::SWEEP_FILE;
use grindmc::output::sweep::read_sweep;

use crate::common::{load, study_path};

fn grindmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args(args)
        .env("GRINDMC_NO_PROGRESS", "1")
        .output()
        .expect("grindmc runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Checks that every non-void element is closed in order; returns the tag counts.
fn check_well_formed(html: &str) -> std::collections::HashMap<String, usize> {
    let void = ["meta", "br", "hr", "img", "link", "input", "!doctype"];
    let mut stack: Vec<String> = Vec::new();
    let mut counts = std::collections::HashMap::new();
    let mut rest = html;
    while let Some(start) = rest.find('<') {
        let end = rest[start..].find('>').expect("every tag is closed with >") + start;
        let tag = &rest[start + 1..end];
        rest = &rest[end + 1..];
        let self_closing = tag.ends_with('/');
        let name: String = tag
            .trim_start_matches('/')
            .split(|c: char| c.is_whitespace() || c == '/')
            .next()
            .unwrap_or("")
            .to_ascii_lowercase();
        if tag.starts_with('/') {
            let open = stack.pop().unwrap_or_else(|| panic!("</{name}> closes nothing"));
            assert_eq!(open, name, "<{open}> closed by </{name}>");
        } else if !self_closing && !void.contains(&name.as_str()) {
            *counts.entry(name.clone()).or_insert(0) += 1;
            stack.push(name);
        } else {
            *counts.entry(name).or_insert(0) += 1;
        }
    }
    assert!(stack.is_empty(), "unclosed elements: {stack:?}");
    counts
}

#[test]
fn report_is_self_contained_html_with_every_figure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let study = study_path("bench/basin-mixer-short.toml");
    let run = grindmc(&[
        "run",
        s(&study),
        "--variants",
        "400",
        "--backend",
        "cpu",
        "--out",
        s(&out),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let report = grindmc(&["report", s(&out)]);
    assert!(report.status.success(), "{}", text(&report));
    assert!(text(&report).contains("p_loss"), "the summary table is printed");
    let html = std::fs::read_to_string(out.join("report.html")).expect("report.html written");

    assert!(html.starts_with("<!DOCTYPE html>"));
    let counts = check_well_formed(&html);
    // p_loss, force envelope, fn_min and fn_max histograms of 3 segments,
    // drivers, the contributions of the 3 riskiest segments and of the
    // part, the nominal and the worst variant's trace.
    assert_eq!(counts.get("svg"), Some(&15), "{counts:?}");
    assert_eq!(counts.get("figure"), Some(&15));
    for id in [
        "fig-p-loss",
        "fig-force-envelope",
        "fig-drivers",
        "fig-trace",
        "fig-trace-worst",
        "fig-pareto-part",
        "id=\"verdict\"",
        "id=\"part\"",
        "id=\"varied\"",
        "truncated_normal(mean",
        "id=\"metadata\"",
    ] {
        assert!(html.contains(id), "missing {id}");
    }
    assert_eq!(html.matches("id=\"fig-fn-min-").count(), 3, "three fn_min histograms");
    assert_eq!(html.matches("id=\"fig-fn-max-").count(), 3, "three fn_max histograms");
    assert_eq!(html.matches("id=\"fig-pareto-").count(), 4, "four Pareto charts");
    // Self-contained: no scripts, no external resources, no links.
    assert!(!html.contains("<script"));
    assert!(!html.contains("src="));
    assert!(!html.contains("href="));
    assert_eq!(
        html.matches("http").count(),
        html.matches("http://www.w3.org/2000/svg").count(),
        "the only URLs are SVG namespaces"
    );
    // Axis labels carry units; metadata is there.
    for label in [
        "P(contact loss)  (log axis",
        "normal force Fn  [N]",
        "path time t  [s]",
        "fn_min of the segment  [N]  (0 = contact lost",
        "fn_max of the segment  [N]",
        "first-order index",
    ] {
        assert!(html.contains(label), "missing axis label {label}");
    }
    let short = load("bench/basin-mixer-short.toml");
    assert!(html.contains(&short.hash), "study file hash");
    assert!(html.contains("20261213"), "seed");
    for seg in &short.segments {
        assert!(html.contains(&seg.name), "segment {}", seg.name);
    }
    // The force limit is drawn where the study sets one.
    assert!(short.segments.iter().any(|s| s.fn_max_limit.is_some()));
    assert!(html.contains("stroke=\"#C81E1E\""), "limit line");
}

#[test]
fn sweep_reproduces_the_plain_run_at_the_study_value_and_reports_the_window() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    let file = study_path("bench/basin-mixer-short.toml");
    let study = load("bench/basin-mixer-short.toml");
    let speed = 31.8; // path.wheel_speed in the file
    let o = grindmc(&[
        "sweep",
        s(&file),
        "--param",
        "path.wheel_speed=27.8:35.8:3",
        "--param",
        "path.segment[2].duration=0.02:0.04:2",
        "--variants",
        "300",
        "--backend",
        "cpu",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let table = read_sweep(&out.join(SWEEP_FILE)).expect("sweep.parquet readable");
    assert_eq!(table.params, ["path.wheel_speed", "path.segment[2].duration"]);
    assert_eq!(table.points.len(), 6);
    assert_eq!(table.axis(0), [27.8, 31.8, 35.8]);
    assert_eq!(table.axis(1), [0.02, 0.04]);

    // Point (31.8, 0.02) is the study as written (segment 2 is 20 ms): same
    // seed, so the same statistics as a plain run.
    assert_eq!(study.segments[2].steps as f64 * study.solver.time_step, 0.02);
    let plain = simulate(
        &study,
        &grindmc::engine::cpu::CpuEngine::default(),
        study.seed,
        300,
        false,
    )
    .unwrap();
    let worst = plain
        .stats
        .iter()
        .zip(&study.segments)
        .filter(|(_, seg)| seg.expect_contact)
        .filter_map(|(st, _)| st.p_loss)
        .fold(0.0f64, f64::max);
    let at_study = table
        .points
        .iter()
        .find(|p| p.values == [speed, 0.02])
        .expect("the study's own point");
    assert_eq!(at_study.worst_p_loss, Some(worst));
    // The wheel speed changes the excitation, so the statistics change.
    let other = table.points.iter().find(|p| p.values == [35.8, 0.02]).unwrap();
    assert_ne!(other.worst_p_loss, at_study.worst_p_loss);

    // The window judged on one named segment only.
    let one = dir.path().join("one-segment");
    let name = &study.segments.iter().find(|s| s.expect_contact).unwrap().name;
    let o = grindmc(&[
        "sweep",
        s(&file),
        "--param",
        "path.wheel_speed=27.8:35.8:2",
        "--segment",
        name,
        "--variants",
        "100",
        "--backend",
        "cpu",
        "--out",
        s(&one),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let judged = read_sweep(&one.join(SWEEP_FILE)).unwrap();
    assert_eq!(judged.window_segments, [name.as_str()]);
    assert!(judged
        .points
        .iter()
        .all(|p| p.worst_segment.as_deref() == Some(name.as_str())));
    let o = grindmc(&[
        "sweep",
        s(&file),
        "--param",
        "path.wheel_speed=28:30:2",
        "--segment",
        "nope",
        "--out",
        s(&one),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("--segment nope"), "{}", text(&o));

    let report = grindmc(&["report", s(&out)]);
    assert!(report.status.success(), "{}", text(&report));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    check_well_formed(&html);
    assert!(html.contains("fig-process-window"));
    assert_eq!(
        html.matches("<svg").count(),
        1,
        "a sweep-only folder has the window figure only"
    );
}

#[test]
fn a_swept_time_step_is_the_step_each_point_integrates_at() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    let file = study_path("bench/basin-mixer-short.toml");
    let study = load("bench/basin-mixer-short.toml");
    let o = grindmc(&[
        "sweep",
        s(&file),
        "--param",
        "solver.time_step=1e-4:2e-4:2",
        "--variants",
        "100",
        "--backend",
        "cpu",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let table = read_sweep(&out.join(SWEEP_FILE)).expect("sweep.parquet readable");
    assert_eq!(table.axis(0), [1e-4, 2e-4], "the step of each point, in its column");
    for point in &table.points {
        let dt = point.values[0];
        let at_dt = study.with_fixed_time_step(dt).unwrap();
        let plain = simulate(
            &at_dt,
            &grindmc::engine::cpu::CpuEngine::default(),
            study.seed,
            100,
            false,
        )
        .unwrap();
        let ratio = plain
            .stats
            .iter()
            .filter_map(|st| Some(st.fn_max_p99? / st.fn_max_limit?))
            .fold(None, |w: Option<f64>, r| Some(w.map_or(r, |w| w.max(r))));
        assert_eq!(
            point.worst_force_ratio, ratio,
            "point at {dt} s = a plain run at {dt} s"
        );
    }
    assert_ne!(
        table.points[0].worst_force_ratio, table.points[1].worst_force_ratio,
        "the step changes the integration, so the force quantile"
    );
}

#[test]
fn sweep_and_report_refuse_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let file = study_path("bench/basin-mixer-short.toml");
    let out = dir.path().join("x");
    let cases: [(&[&str], &str); 8] = [
        (
            &["--param", "solver.time_step=1e-4:2e-4:2", "--time-step", "5e-5"],
            "drop --time-step",
        ),
        (&["--param", "study.seed=1:2:2"], "cannot be swept"),
        (&["--param", "sampling.design=1:2:2"], "plain Monte Carlo"),
        (&["--param", "solver.warmup_steps=10:20:2"], "only solver.time_step"),
        (&["--param", "machine.nope=1:2:2"], "machine.nope"),
        (&["--param", "path.segment[40].duration=0.1:0.2:2"], "index 0 to"),
        (&["--param", "path.wheel_speed=1:2"], "KEY=START:STOP:COUNT"),
        (&["--param", "path.wheel_speed=-5:5:3"], "path.wheel_speed"),
    ];
    for (args, expect) in cases {
        let mut all = vec![
            "sweep",
            s(&file),
            "--variants",
            "10",
            "--backend",
            "cpu",
            "--out",
            s(&out),
        ];
        all.extend_from_slice(args);
        let o = grindmc(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(
            text(&o).contains(expect),
            "{args:?}: message must name {expect}: {}",
            text(&o)
        );
        assert!(!out.join(SWEEP_FILE).exists(), "nothing written");
    }
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = grindmc(&["report", s(&empty)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("segments.parquet"), "{}", text(&o));
}

#[test]
fn a_report_with_targets_opens_with_the_verdict_and_draws_the_targets() {
    let dir = tempfile::tempdir().unwrap();
    let text_of = std::fs::read_to_string(study_path("bench/basin-mixer-short.toml")).unwrap();
    let file = dir.path().join("targets.toml");
    std::fs::write(
        &file,
        format!("{text_of}\n[targets]\nsegment_p_loss = 1e-6\npart_scrap = 0.01\n"),
    )
    .unwrap();
    let out = dir.path().join("run");
    let run = grindmc(&[
        "run",
        s(&file),
        "--variants",
        "200",
        "--backend",
        "cpu",
        "--out",
        s(&out),
    ]);
    assert_eq!(run.status.code(), Some(6), "{}", text(&run));
    let report = grindmc(&["report", s(&out)]);
    assert!(report.status.success(), "{}", text(&report));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    // The verdict comes before anything else on the page.
    let verdict = html.find("class=\"verdict fail\"").expect("a failing verdict line");
    assert!(
        verdict < html.find("id=\"metadata\"").unwrap(),
        "the verdict is the first line"
    );
    assert!(html[verdict..].starts_with("class=\"verdict fail\">program fails"));
    // One red target dash per contact segment in the p_loss figure.
    let figure = &html[html.find("id=\"fig-p-loss\"").unwrap()..];
    let figure = &figure[..figure.find("</figure>").unwrap()];
    let contact = load("bench/basin-mixer-short.toml")
        .segments
        .iter()
        .filter(|s| s.expect_contact)
        .count();
    let dashes = figure.matches("stroke=\"#C81E1E\" stroke-width=\"3\"").count();
    assert_eq!(dashes, contact, "target dashes in the p_loss figure");
}
