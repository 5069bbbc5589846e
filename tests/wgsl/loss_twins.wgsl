// Test entry point (appended to kernels/model.wgsl in the tests): one
// recorded step's loss measures (loss_step) on host-made step ends, for
// comparison with src/model/loss.rs (LossRuns::step).

struct LossCase {
    machine: Machine,
    k: f32,
    h: f32,
    p0: f32,
    p_dot0: f32,
    p1: f32,
    p_dot1: f32,
    loss: f32,
    run: f32,
    longest: f32,
    first: f32,
    _pad0: f32,
    _pad1: f32,
}

@group(0) @binding(0) var<storage, read> cases: array<LossCase>;
@group(0) @binding(1) var<storage, read_write> results: array<LossRuns>;

@compute @workgroup_size(64)
fn loss_twins(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&cases)) {
        return;
    }
    let c = cases[i];
    let runs = LossRuns(c.loss, c.run, c.longest, c.first);
    results[i] = loss_step(runs, c.machine, c.k, vec2<f32>(c.p0, c.p_dot0), vec2<f32>(c.p1, c.p_dot1), c.h);
}
