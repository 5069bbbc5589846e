//! The program over the belt's life (docs/model.md §17) against answers
//! derived by hand on the static case: Preston's removal falls in
//! proportion with a coefficient that falls linearly, a thinner belt
//! presses less, and the first stage at which the finished surface leaves
//! its band is the first stage past the part count where it must.

use grindmc::app::belt_life::{first_failed, run_belt_life};
use grindmc::engine::cpu::CpuEngine;
use grindmc::output::path_segments::PathSegments;
use grindmc::study::Study;

use crate::common::study_path;

/// The static worked example's normal force, docs/model.md §12 (N), and
/// the depth it removes in the study below: Kp·v_belt·F/(w·v_feed), m.
const FN_STATIC: f64 = 19.1422;
const DEPTH: f64 = 1.0e-11 * 30.0 / (0.01 * 0.02) * FN_STATIC;

/// Case 3 (no excitation: the force stays static) with removal, `[surface]`
/// (stock 50 µm, band −50 … +`above` µm), a part-scrap target of 50 % and
/// `[belt_life]` as given.
fn static_over_belt_life(above: f64, belt_life: &str) -> Study {
    let path = study_path("validation/case3-static.toml");
    let text = std::fs::read_to_string(&path).expect("study");
    let text = text
        .replace("kappa = 1.0\n", "kappa = 1.0\nbelt_speed = 30.0\npreston = 1.0e-11\n")
        .replace("wheel_speed = 40.0\n", "wheel_speed = 40.0\nfeed_speed = 0.02\n");
    let text = format!(
        "{text}\n[targets]\npart_scrap = 0.5\n\n[surface]\npatch_width = 0.01\npatch_length = 0.004\nstock = 0.05e-3\ntolerance_above = {above:e}\ntolerance_below = 0.05e-3\n\n[belt_life]\n{belt_life}\n"
    );
    Study::parse(&path, &text, "belt".into()).expect("the static case over the belt's life is valid")
}

/// Kp falling by 4e-4 per part: every variant's removal (volume) at a
/// stage is (1 − 4e-4·n) times a new belt's, the force unchanged (Kp does
/// not act on the dynamics).
#[test]
fn a_falling_preston_coefficient_removes_in_proportion() {
    let study = static_over_belt_life(0.05e-3, "parts = [0, 500, 1000]\npreston_change = -4.0e-4");
    let stages = run_belt_life(&study, &CpuEngine::default(), study.seed, 4).expect("stages");
    assert_eq!(stages.len(), 3);
    let new = stages[0].stats[0].removal_mean.expect("removal");
    assert!((new - 1.0e-11 * 30.0 * FN_STATIC * 0.5).abs() < 1e-6 * new, "{new}");
    for stage in &stages {
        let n = stage.wear.parts as f64;
        let want = new * (1.0 - 4.0e-4 * n);
        let got = stage.stats[0].removal_mean.unwrap();
        assert!((got - want).abs() <= 1e-12 * new, "{n} parts: {got} vs {want}");
        let fn_mean = stage.stats[0].fn_mean_mean.unwrap();
        assert!(
            (fn_mean - FN_STATIC).abs() < 1e-4 * FN_STATIC,
            "{n} parts: force {fn_mean}"
        );
    }
}

/// A belt 0.1 µm thinner per part: after n parts every planned
/// intersection is 0.1·n µm smaller, and the static force falls in
/// proportion (F = F₀·(δ₀ − s)/δ₀, docs/model.md §12's solution is linear in δ).
#[test]
fn a_thinner_belt_presses_less_in_proportion() {
    let study = static_over_belt_life(0.05e-3, "parts = [0, 1000]\nthickness_loss = 1.0e-10");
    let stages = run_belt_life(&study, &CpuEngine::default(), study.seed, 2).expect("stages");
    let worn = stages[1].stats[0].fn_mean_mean.unwrap();
    let want = FN_STATIC * (3.0e-4 - 1.0e-7) / 3.0e-4;
    assert!((worn - want).abs() < 1e-4 * FN_STATIC, "{worn} vs {want}");
    assert!((stages[1].wear.delta_shift - 1.0e-7).abs() < 1e-20);
}

/// With the band's upper side at 35 µm the end stations (whose windows
/// reach past the path: 2.5 of 4 mm covered) leave the band once
/// 50 µm − 0.625·h₀·(1 − 5e-4·n) > 35 µm, i.e. past
/// n* = (1 − 15/(0.625·h₀))/5e-4 parts; stages every 100 parts find it at
/// the first stage past n*, and every stage before passes.
#[test]
fn the_first_stage_that_misses_the_minimum_removal_is_found_within_one_stage() {
    let parts: Vec<String> = (0..=10).map(|k| (100 * k).to_string()).collect();
    let belt = format!("parts = [{}]\npreston_change = -5.0e-4", parts.join(", "));
    let study = static_over_belt_life(0.035e-3, &belt);
    let stages = run_belt_life(&study, &CpuEngine::default(), study.seed, 8).expect("stages");
    let n_star = (1.0 - 15e-6 / (0.625 * DEPTH)) / 5.0e-4;
    assert!(
        n_star > 100.0 && n_star < 900.0,
        "the crossing lies inside the stages: {n_star}"
    );
    let expected = 100 * (n_star / 100.0).floor() as u64 + 100;
    let path = PathSegments::of(&study);
    let failed = first_failed(&path, &stages).expect("a stage fails");
    assert_eq!(failed[0].parts, expected, "n* = {n_star}");
    assert_eq!((failed[0].subject.as_str(), failed[0].share), ("part", "p_scrap"));
    for stage in stages.iter().filter(|s| s.wear.parts < expected) {
        assert_eq!(stage.part.p_part_band, Some(0.0), "{} parts", stage.wear.parts);
    }
}

/// `[belt_life]` that cannot describe a belt is refused, naming the key.
#[test]
fn belt_life_tables_that_cannot_hold_are_refused() {
    let path = study_path("validation/case3-static.toml");
    let text = std::fs::read_to_string(&path).expect("study");
    for (table, key) in [
        ("parts = [0]", "belt_life.parts"),
        ("parts = [100, 50]", "belt_life.parts"),
        ("parts = [0, 3000]\npreston_change = -5.0e-4", "belt_life.parts"),
        ("parts = [0, 10]\nthickness_loss = 1.0", "belt_life.thickness_loss"),
        ("parts = [0, 10]\nkt_change = inf", "belt_life.kt_change"),
    ] {
        let text = format!("{text}\n[belt_life]\n{table}\n");
        let message = Study::parse(&path, &text, "x".into()).unwrap_err().to_string();
        assert!(message.contains(key), "{table}: {message}");
    }
}

/// A cover that stiffens by 2e-4 per part: after 1000 parts the static
/// force is the static solution (docs/model.md §7, the linearisation's
/// `fn_static`) with kt 1.2 times a new cover's.
#[test]
fn a_stiffening_cover_presses_as_its_static_solution_says() {
    let study = static_over_belt_life(0.05e-3, "parts = [0, 1000]\nkt_change = 2.0e-4");
    let stages = run_belt_life(&study, &CpuEngine::default(), study.seed, 2).expect("stages");
    let sample = study.nominal_sample();
    let machine = grindmc::model::Machine {
        kt: study.machine(&sample).kt * 1.2,
        ..study.machine(&sample)
    };
    let (delta0, _) = study.delta_static(0, &sample);
    let lin = grindmc::model::linearise(&machine, &study.robot(0, &sample), &study.geometry(0, &sample), delta0);
    let worn = stages[1].stats[0].fn_mean_mean.unwrap();
    assert!(
        lin.fn_static > 1.05 * FN_STATIC,
        "a stiffer cover presses harder: {}",
        lin.fn_static
    );
    assert!(
        (worn - lin.fn_static).abs() < 1e-6 * lin.fn_static,
        "{worn} vs {}",
        lin.fn_static
    );
}

/// The compensation table (docs/model.md §17) on the static case, where
/// the static force is linear through 0 in δ (no pretension): a belt
/// thinner by s needs s more infeed; a Preston coefficient at f of a new
/// belt's needs δ·(1/f − 1), so that Kp·Fn is restored; and the
/// compensated stages then remove what a new belt removes.
#[test]
fn the_compensation_restores_a_new_belts_removal_rate() {
    use grindmc::app::belt_life::{compensation_table, run_compensated};
    let thinner = static_over_belt_life(0.05e-3, "parts = [0, 1000]\nthickness_loss = 1.0e-10");
    let table = compensation_table(&thinner);
    assert!(
        table[0].shifts[0].unwrap().abs() < 1e-9,
        "a new belt needs none: {table:?}"
    );
    assert!((table[1].shifts[0].unwrap() - 1.0e-7).abs() < 1e-9, "{table:?}");
    let duller = static_over_belt_life(0.05e-3, "parts = [0, 500, 1000]\npreston_change = -4.0e-4");
    let table = compensation_table(&duller);
    for c in &table {
        let f = 1.0 - 4.0e-4 * c.parts as f64;
        let want = 3.0e-4 * (1.0 / f - 1.0);
        assert!(
            (c.shifts[0].unwrap() - want).abs() < 1e-9,
            "{} parts: {:?} vs {want}",
            c.parts,
            c.shifts
        );
    }
    let stages = run_compensated(&duller, &CpuEngine::default(), duller.seed, 2, &table).expect("stages");
    let new = stages[0].stats[0].removal_mean.unwrap();
    for s in &stages {
        let got = s.stats[0].removal_mean.unwrap();
        assert!((got - new).abs() < 1e-5 * new, "{} parts: {got} vs {new}", s.wear.parts);
    }
}
