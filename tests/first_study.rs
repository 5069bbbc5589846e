//! A new user's first study, through the real binary: no alarming lines on a
//! plain CPU machine, guards against unit slips and silent failure, finished
//! results protected, honest progress, results that describe themselves.

use std::process::Command;

use crate::common::{output_text as text, path_arg as s, study_path};

/// The binary with the machine's real GPU probe (no backend override) and no
/// runtime folder, as under cron, Slurm or in a container.
fn without_runtime_dir(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_grindmc"))
        .args(args)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("WGPU_BACKEND")
        .output()
        .expect("run grindmc")
}

#[test]
fn no_line_starts_with_error_on_a_machine_without_a_runtime_folder() {
    let devices = without_runtime_dir(&["devices"]);
    assert!(devices.status.success(), "{}", text(&devices));
    let found_adapter = !String::from_utf8_lossy(&devices.stdout).contains("no GPU adapters found");
    if !found_adapter {
        // Without a Vulkan driver the loader never runs and the test would
        // prove nothing: the same rule as the GPU tests.
        assert!(
            std::env::var("GRINDMC_SKIP_GPU").is_ok_and(|v| v == "1"),
            "no Vulkan adapter: install mesa-vulkan-drivers or set GRINDMC_SKIP_GPU=1"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let study = study_path("bench/basin-mixer-short.toml");
    let out = dir.path().join("r");
    let run = without_runtime_dir(&["run", s(&study), "--variants", "40", "--out", s(&out)]);
    assert!(run.status.success(), "{}", text(&run));
    for output in [&devices, &run] {
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            !stderr.lines().any(|l| l.starts_with("error:")),
            "a normal command printed an error line:\n{stderr}"
        );
    }
}
