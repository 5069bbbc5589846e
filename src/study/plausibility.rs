//! Warnings for a study that is valid but probably not what its author
//! meant: a length typed in millimetres, a static force no belt grinder
//! applies, a contact segment whose static point is out of contact (with
//! the gap and its causes), a warm-up too short for the start transient.

use super::Study;

/// m: the largest planned intersection a rubber-covered contact wheel takes
/// (its cover is pressed in by a few mm at most); beyond it a length was
/// probably typed in millimetres.
const PLAUSIBLE_INFEED: f64 = 5e-3;

/// N: the largest static normal force of belt grinding a faucet (typically
/// 10–300 N); beyond it a unit is probably wrong.
const PLAUSIBLE_FORCE: f64 = 2000.0;

/// The share of the start transient that may be left when the path begins.
const TRANSIENT_LEFT: f64 = 0.01;

/// Every plausibility warning of `study`, each naming the file.
pub(super) fn warnings(study: &Study) -> Vec<String> {
    let file = study.file.display();
    let mut out: Vec<String> = infeed_warnings(study)
        .into_iter()
        .map(|w| format!("{file}: {w}"))
        .collect();
    let segments = study.segment_linearisations();
    for (j, (seg, lin)) in study.segments.iter().zip(&segments).enumerate() {
        let fn_static = lin.linearisation.fn_static;
        if let Some(w) = static_force_warning(fn_static, seg.fn_max_limit) {
            out.push(format!("{file}: segment {j} '{}': {w}", seg.name));
        }
        if seg.expect_contact && fn_static == 0.0 {
            out.push(format!(
                "{file}: segment {j} '{}': {}",
                seg.name,
                out_of_contact(study, j)
            ));
        }
    }
    if let Some(w) = segments.first().and_then(|s| warmup_warning(study, &s.linearisation)) {
        out.push(format!("{file}: {w}"));
    }
    out
}

/// Planned intersections beyond [`PLAUSIBLE_INFEED`]: "did you mean mm?".
fn infeed_warnings(study: &Study) -> Vec<String> {
    let sample = study.nominal_sample();
    let mut out = Vec::new();
    for (j, seg) in study.segments.iter().enumerate() {
        for (key, param) in [("delta_start", &seg.delta_start), ("delta_end", &seg.delta_end)] {
            let v = param.value(&sample);
            if v.abs() > PLAUSIBLE_INFEED {
                out.push(format!(
                    "path.segment[{j}].{key} = {v}: {:.1} mm of intersection is implausible for a rubber-covered contact wheel (pressed in by a few mm at most); lengths are in metres: did you mean {v}e-3?",
                    1e3 * v
                ));
            }
        }
    }
    out
}

/// A nominal static force above the segment's `fn_max_limit` or above
/// [`PLAUSIBLE_FORCE`].
fn static_force_warning(fn_static: f64, limit: Option<f64>) -> Option<String> {
    let implausible = fn_static > PLAUSIBLE_FORCE;
    let over = limit.filter(|&l| fn_static > l);
    if !implausible && over.is_none() {
        return None;
    }
    let mut text = format!("the nominal static normal force is {fn_static:.0} N");
    if let Some(l) = over {
        text.push_str(&format!(
            ", above fn_max_limit = {l} N (most variants will be over-force)"
        ));
    }
    if implausible {
        text.push_str(&format!(
            ", implausible for belt grinding (typically 10-300 N, here more than {PLAUSIBLE_FORCE} N)"
        ));
    }
    text.push_str("; check delta_start/delta_end (m) and machine.kt (N/m)");
    Some(text)
}

/// Why an `expect_contact` segment's static point is out of contact: the
/// belt pretension pushes the wheel back by `s0/ks` along its suspension
/// (the robot's links carry none of it: K is block-diagonal, docs/model.md
/// §3), `cos α · s0/ks` along the contact normal, and the static
/// intersection (planned infeed + casting offset + radius growth) is less.
fn out_of_contact(study: &Study, j: usize) -> String {
    let sample = study.nominal_sample();
    let machine = study.machine(&sample);
    let seg = &study.segments[j];
    let cos_alpha = study.geometry(j, &sample).g[2];
    let push = cos_alpha * machine.s0 / machine.ks;
    let planned = seg.delta_start.value(&sample);
    let casting = study.casting_offset(j, &sample);
    let f = seg.wheel_speed.value(&sample);
    let growth = study.machine.radius_growth.value(&sample) * f * f;
    let delta = planned + casting + growth;
    let mm = |x: f64| format!("{:.3} mm", 1e3 * x);
    format!(
        "expects contact but the nominal static point is out of contact: gap {} = the belt pretension's push on the wheel, cos(alpha)*s0/ks = {:.3}*{} N/{:e} N/m = {}, less the static intersection {} (planned delta_start {}, casting offset {}, radius growth {}); raise delta_start above {} or lower machine.s0",
        mm(push - delta),
        cos_alpha,
        machine.s0,
        machine.ks,
        mm(push),
        mm(delta),
        mm(planned),
        mm(casting),
        mm(growth),
        mm(push - casting - growth),
    )
}

/// True when the static start is not the steady state: the wheel's
/// eccentricity or a residual harmonic drives it from rest (without them
/// the static start is already the motion, and no warm-up is needed).
fn excited_at_start(study: &Study) -> bool {
    let machine = study.machine(&study.nominal_sample());
    machine.eccentricity != 0.0 || machine.harmonics.iter().any(|h| h.amplitude != 0.0)
}

/// A warm-up that leaves more than [`TRANSIENT_LEFT`] of the start
/// transient when segment 0 begins in contact and something drives the
/// start (see [`excited_at_start`]): the slowest in-contact decay
/// rate σ (the least −Re λ of the linearisation) leaves e^(−σ·T) of it.
fn warmup_warning(study: &Study, lin: &crate::model::Linearisation) -> Option<String> {
    if lin.fn_static == 0.0 || lin.state_eigenvalues.is_empty() || !excited_at_start(study) {
        return None;
    }
    let sigma = lin
        .state_eigenvalues
        .iter()
        .map(|l| -l.re)
        .fold(f64::INFINITY, f64::min);
    if !(sigma > 0.0 && sigma.is_finite()) {
        return None;
    }
    let warmup = study.solver.warmup;
    let left = (-sigma * warmup).exp();
    if left <= TRANSIENT_LEFT {
        return None;
    }
    Some(format!(
        "solver.warmup = {warmup} s: segment 0 starts in contact and its slowest in-contact mode decays at {sigma:.3} 1/s, so {:.0} % of the start transient is left when the path begins; warmup >= {:.3} s brings it under {:.0} %",
        100.0 * left,
        (1.0 / TRANSIENT_LEFT).ln() / sigma,
        100.0 * TRANSIENT_LEFT
    ))
}
