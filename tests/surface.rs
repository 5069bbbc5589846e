//! The finished surface (docs/model.md §16) on the CPU engine against
//! answers derived by hand: Preston's uniform depth under a constant force,
//! and the error's distribution under a casting offset when the force
//! follows the offset statically.

use grindmc::stats::{wilson_interval, Z95};
use grindmc::study::Study;

use crate::common::{run_cpu, study_path};

/// The static worked example's normal force, docs/model.md §12 (N).
const FN_STATIC: f64 = 19.1422;

/// Case 3 (docs/model.md §11: no excitation, the force stays at its static
/// value) with removal, a feed speed and `[surface]`, and `extra` appended.
fn static_with_surface(extra: &str) -> Study {
    let path = study_path("validation/case3-static.toml");
    let text = std::fs::read_to_string(&path).expect("study");
    let text = text
        .replace("kappa = 1.0\n", "kappa = 1.0\nbelt_speed = 30.0\npreston = 1.0e-11\n")
        .replace("wheel_speed = 40.0\n", "wheel_speed = 40.0\nfeed_speed = 0.02\n");
    let text = format!(
        "{text}\n[surface]\nstation_spacing = 1.0e-3\npatch_width = 0.01\npatch_length = 0.004\nstock = 0.05e-3\ntolerance_above = 0.05e-3\ntolerance_below = 0.05e-3\n{extra}"
    );
    Study::parse(&path, &text, "surface".into()).expect("case 3 with [surface] is valid")
}

/// `surface.stock` of [`static_with_surface`], m.
const STOCK: f64 = 0.05e-3;

/// Kp·v_belt/(w·v_feed) of [`static_with_surface`], m/N: the depth per
/// newton of a constant force.
const DEPTH_PER_NEWTON: f64 = 1.0e-11 * 30.0 / (0.01 * 0.02);

/// A constant force F removes `Kp·v_belt·F/(w·v_feed)` at every station
/// whose window lies inside the path (0.5 s at 20 mm/s: 10 mm, stations
/// 2 mm from the ends are inside), and the finished-surface error there is
/// the stock minus it: 50 µm − 28.7 µm.
#[test]
fn a_constant_force_removes_prestons_uniform_depth() {
    let study = static_with_surface("");
    let layout = study.surface_layout().expect("a layout");
    assert_eq!(layout.stations.len(), 10);
    let results = run_cpu(&study, 2, None);
    let depth = DEPTH_PER_NEWTON * FN_STATIC;
    for o in &results.outcomes {
        let sample = grindmc::sampling::sample_variant(&study, study.seed, o.index);
        let errors = study.surface_errors(&layout, &sample.values, &o.probes);
        for (s, e) in layout.stations.iter().zip(&errors) {
            if s.position > 2e-3 && s.position < 8e-3 {
                let expected = STOCK - depth;
                assert!(
                    (e - expected).abs() <= 1e-5 * depth,
                    "station at {} m: error {e} vs {expected} m",
                    s.position
                );
            }
        }
        // The extremes over the segment: the interior error, and the end
        // stations' (half their window outside the path: half the depth).
        let m = o.segments[0];
        let (lo, hi) = (m.error_min.unwrap(), m.error_max.unwrap());
        assert!((lo - (STOCK - depth)).abs() <= 1e-5 * depth, "error_min {lo}");
        let end = STOCK - depth * 2.5e-3 / 4e-3;
        assert!((hi - end).abs() <= 1e-5 * depth, "error_max {hi} vs {end}");
    }
}

/// Standard normal CDF (Abramowitz–Stegun 7.1.26 through erf, |error| < 1.5e-7).
fn phi(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly =
        t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    0.5 * (1.0 + erf.copysign(x))
}

/// A placement offset c ~ N(0, sd) moves the planned intersection by c; the
/// static force is linear in it, F = F₀·(δ₀ + c)/δ₀ (docs/model.md §12's
/// static solution scales with δ), so the error at an interior station is
/// e = stock + c − A·F = (stock − A·F₀) + (1 − A·F₀/δ₀)·c: normal, with
/// its shares above and below the band in closed form. The run's shares at
/// a station must hold them within their 95 % intervals.
#[test]
fn a_casting_offset_gives_the_closed_form_error_distribution() {
    let sd = 0.05e-3;
    let study = static_with_surface("");
    let text = format!(
        "{}\n[tolerances]\nplacement = {{ dist = \"normal\", mean = 0.0, sd = {sd:e} }}\n",
        study.text
    );
    let study = Study::parse(&study.file, &text, "placement".into()).expect("valid");
    let layout = study.surface_layout().expect("a layout");
    let station = layout
        .stations
        .iter()
        .position(|s| (s.position - 5.5e-3).abs() < 1e-9)
        .unwrap();
    let n = 4000;
    let results = run_cpu(&study, n, None);
    let (delta0, a) = (3.0e-4, DEPTH_PER_NEWTON);
    let mean = STOCK - a * FN_STATIC;
    let slope = 1.0 - a * FN_STATIC / delta0;
    let spread = slope.abs() * sd;
    let (mut above, mut below) = (0u64, 0u64);
    for o in &results.outcomes {
        assert!(o.failure.is_none());
        let sample = grindmc::sampling::sample_variant(&study, study.seed, o.index);
        let e = study.surface_errors(&layout, &sample.values, &o.probes)[station];
        above += (e > 0.05e-3) as u64;
        below += (e < -0.05e-3) as u64;
    }
    let p_above = 1.0 - phi((0.05e-3 - mean) / spread);
    let p_below = phi((-0.05e-3 - mean) / spread);
    for (what, k, p) in [("above", above, p_above), ("below", below, p_below)] {
        let (lo, hi) = wilson_interval(k, n, Z95).unwrap();
        assert!(
            lo <= p && p <= hi,
            "share {what} the band: {k} of {n}, interval [{lo}, {hi}], closed form {p}"
        );
    }
    assert!(above > 100 && below > 100, "both sides are exercised: {above}, {below}");
}

/// Without removal (every probe's impulse zero) the error at a station is
/// the stock plus the casting offset there, linear between the segment's
/// two nodes at the station's place along it (docs/model.md §5): with nodes
/// 0 and 0.1 mm, stations at 0.5, 1.5, … 9.5 mm of 10 mm lie at
/// 5 %, 15 %, … 95 % of the way.
#[test]
fn the_casting_offset_is_interpolated_between_the_nodes_along_the_path() {
    let study = static_with_surface("\n[tolerances.casting]\nnodes = [0.0, 1.0e-4]\n");
    let layout = study.surface_layout().expect("a layout");
    let sample = study.nominal_sample();
    let errors = study.surface_errors(&layout, &sample, &vec![0.0; layout.probes.len()]);
    for (k, e) in errors.iter().enumerate() {
        let expected = STOCK + 1.0e-4 * (k as f64 + 0.5) / 10.0;
        assert!((e - expected).abs() < 1e-15, "station {k}: {e} vs {expected}");
    }
}

/// `static_with_surface`'s text written to `dir/name.toml`, for the command line.
fn surface_study_file(dir: &std::path::Path) -> std::path::PathBuf {
    let file = dir.join("surface.toml");
    std::fs::write(&file, &static_with_surface("").text).expect("write");
    file
}

/// The report reads `profile.parquet` only where the results manifest
/// vouches for it: one planted in a folder whose manifest does not list it
/// (here a run without `[surface]`), or altered after the run, is refused
/// with the file named, and no report is written.
#[test]
fn the_report_refuses_a_profile_the_manifest_does_not_vouch_for() {
    use crate::common::{output_text, path_arg, run_cli};
    let dir = tempfile::tempdir().unwrap();
    let run = |study: &std::path::Path, out: &std::path::Path| {
        let o = run_cli(&[
            "run",
            path_arg(study),
            "--variants",
            "8",
            "--backend",
            "cpu",
            "--out",
            path_arg(out),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    };
    let (with, without) = (dir.path().join("with"), dir.path().join("without"));
    run(&surface_study_file(dir.path()), &with);
    run(&study_path("validation/case3-static.toml"), &without);
    let profile = grindmc::output::files::PROFILE_FILE;
    std::fs::copy(with.join(profile), without.join(profile)).unwrap();
    let o = run_cli(&["report", path_arg(&without)]);
    assert_eq!(o.status.code(), Some(2), "{}", output_text(&o));
    assert!(output_text(&o).contains(profile), "{}", output_text(&o));
    assert!(!without.join("report.html").exists());
    // Altered after the run: one byte of the file's footer length changed.
    let path = with.join(profile);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() - 6;
    bytes[at] ^= 1;
    std::fs::write(&path, bytes).unwrap();
    let o = run_cli(&["report", path_arg(&with)]);
    assert_eq!(o.status.code(), Some(2), "{}", output_text(&o));
    assert!(output_text(&o).contains(profile), "{}", output_text(&o));
    // With --no-verify the folder is taken as it is: the report is written.
    let o = run_cli(&["report", path_arg(&without), "--no-verify"]);
    assert_eq!(o.status.code(), Some(0), "--no-verify reads it: {}", output_text(&o));
}

/// The profile of a run whose station columns do not fit the budget
/// (`GRINDMC_PROFILE_BUDGET` below the variant count: one station at a
/// time, its quantiles from passes over the batch files) is the profile
/// of the same run held in memory, bit for bit.
#[test]
fn the_profile_past_its_budget_equals_the_held_profile() {
    use crate::common::{grindmc_cpu, output_text, path_arg};
    let dir = tempfile::tempdir().unwrap();
    let study = surface_study_file(dir.path());
    let text = std::fs::read_to_string(&study).unwrap();
    std::fs::write(
        &study,
        text + "\n[tolerances.casting]\nmarginal = { dist = \"normal\", mean = 0.0, sd = 5.0e-5 }\n",
    )
    .unwrap();
    let run = |out: &std::path::Path, budget: Option<&str>| {
        let mut c = grindmc_cpu(&[
            "run",
            path_arg(&study),
            "--variants",
            "300",
            "--batch-size",
            "70",
            "--out",
            path_arg(out),
        ]);
        if let Some(b) = budget {
            c.env("GRINDMC_PROFILE_BUDGET", b);
        }
        let o = c.output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{}", output_text(&o));
    };
    let (held, streamed) = (dir.path().join("held"), dir.path().join("streamed"));
    run(&held, None);
    run(&streamed, Some("40"));
    let profile = |d: &std::path::Path| {
        grindmc::output::profile::read_profile(&d.join(grindmc::output::files::PROFILE_FILE))
            .unwrap()
            .profile
    };
    let (a, b) = (profile(&held), profile(&streamed));
    assert_eq!(a, b);
    assert!(
        a.stats.iter().all(|s| s.error_p01 < s.error_p99),
        "the errors vary: {:?}",
        a.stats[0]
    );
}

/// `targets.part_band` is judged as the part's other target is: its
/// verdict in part.parquet (`target_band`, `verdict_band`), in the printed
/// verdicts, and in the exit (6 when it fails); without `[surface]` it is
/// refused, naming the key.
#[test]
fn the_part_band_target_is_judged_and_needs_a_surface() {
    use crate::common::{output_text, path_arg, read_batch, run_cli};
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("band.toml");
    let text = static_with_surface("").text
        + "\n[tolerances]\nplacement = { dist = \"normal\", mean = 0.0, sd = 5.0e-5 }\n\n[targets]\npart_band = 0.01\n";
    std::fs::write(&study, &text).unwrap();
    let out = dir.path().join("out");
    let o = run_cli(&[
        "run",
        path_arg(&study),
        "--variants",
        "200",
        "--backend",
        "cpu",
        "--out",
        path_arg(&out),
    ]);
    assert_eq!(o.status.code(), Some(6), "{}", output_text(&o));
    assert!(output_text(&o).contains("p_part_band"), "{}", output_text(&o));
    let part = read_batch(&out.join("part.parquet"));
    let target = part.column_by_name("target_band").unwrap();
    let verdict = part.column_by_name("verdict_band").unwrap();
    use arrow_array::cast::AsArray;
    assert_eq!(target.as_primitive::<arrow_array::types::Float64Type>().value(0), 0.01);
    assert_eq!(verdict.as_string::<i32>().value(0), "fail");
    let plain = std::fs::read_to_string(study_path("validation/case3-static.toml")).unwrap()
        + "\n[targets]\npart_band = 0.01\n";
    let message = Study::parse(&study, &plain, "x".into()).unwrap_err().to_string();
    assert!(
        message.contains("targets.part_band") && message.contains("[surface]"),
        "{message}"
    );
}

/// A linear ramp of the planned intersection (0.3 → 0.6 mm over the 10 mm
/// segment) at constant stiffness: the depth at every station equals the
/// box window's integral of the force, computed here from the variant's
/// own step-end forces (`walk_variant`, the engine's arithmetic) without
/// the probes, to 1e-9; and it follows the closed form of the quasi-static
/// force F(s) = F₀·δ(s)/δ₀ (linear in the position s): A·F(x) inside,
/// A/l·∫ F over the covered part of the window at the ends, to 1 % (the
/// dynamics of the ramp).
#[test]
fn a_ramp_removes_the_box_window_of_its_force() {
    let mut study = static_with_surface("");
    let text = study
        .text
        .replacen("delta_start = 3.0e-4", "delta_start = 3.0e-4\ndelta_end = 6.0e-4", 1);
    study = Study::parse(&study.file, &text, "ramp".into()).expect("valid");
    let layout = study.surface_layout().expect("a layout");
    let sample = study.nominal_sample();
    let outcome = &run_cpu(&study, 1, None).outcomes[0];
    let errors = study.surface_errors(&layout, &sample, &outcome.probes);
    // The impulse against the position, from the traced forces.
    let vm = study.variant_model(&sample);
    let (kt, dt) = (vm.machine.kt, vm.machine.dt);
    let mut forces: Vec<f64> = Vec::new();
    grindmc::engine::cpu::walk_variant(&study, &vm, |s| {
        if forces.is_empty() {
            forces.push((kt * s.p_start + dt * s.p_dot_start).max(0.0));
        }
        forces.push(s.fn_);
    });
    let (n, length, step) = (study.segments[0].steps, 0.01, study.solver.time_step);
    assert_eq!(forces.len(), n + 1);
    let mut cumulative = vec![0.0];
    for k in 0..n {
        cumulative.push(cumulative[k] + 0.5 * (forces[k] + forces[k + 1]) * step);
    }
    let impulse_to = |s: f64| {
        let at = (s.clamp(0.0, length) / length) * n as f64;
        let k = (at.floor() as usize).min(n - 1);
        cumulative[k] + (at - k as f64) * (cumulative[k + 1] - cumulative[k])
    };
    let (rate, w, l) = (1.0e-11 * 30.0, 0.01, 0.004);
    let f = |s: f64| FN_STATIC * (3.0e-4 + 3.0e-4 * s / length) / 3.0e-4;
    let integral = |a: f64, b: f64| {
        let (a, b) = (a.max(0.0), b.min(length));
        FN_STATIC * ((b - a) + 0.5 * (b * b - a * a) / length)
    };
    for (s, e) in layout.stations.iter().zip(&errors) {
        let x = s.position;
        let depth = STOCK - e;
        let traced = rate / (w * l) * (impulse_to(x + l / 2.0) - impulse_to(x - l / 2.0));
        assert!(
            (depth - traced).abs() <= 1e-9 * traced,
            "{x} m: {depth} vs {traced} from the trace"
        );
        // The feed is 0.02 m/s: the impulse per unit length is F/v.
        let closed = rate / (w * l) * integral(x - l / 2.0, x + l / 2.0) / 0.02;
        assert!(
            (depth - closed).abs() <= 1e-2 * closed,
            "{x} m: {depth} vs {closed} in closed form"
        );
        if x > l / 2.0 && x < length - l / 2.0 {
            let centre = rate * f(x) / (w * 0.02);
            assert!(
                (closed - centre).abs() <= 1e-12 * centre,
                "a box of a linear force is its centre value"
            );
        }
    }
}
