//! `grindmc devices`: list the GPU adapters wgpu sees and say which one `--backend auto` would pick.

use super::CliError;
use crate::engine::gpu::{list_adapters, pick_adapter, AdapterChoice};

pub(super) fn devices() -> Result<(), CliError> {
    let list = list_adapters();
    if list.is_empty() {
        println!("no GPU adapters found; --backend auto uses the CPU engine, --backend gpu fails");
        return Ok(());
    }
    let hardware = pick_adapter(&list, AdapterChoice::HardwareOnly);
    let any = pick_adapter(&list, AdapterChoice::Any);
    for (k, a) in list.iter().enumerate() {
        let mut marks = Vec::new();
        if Some(k) == hardware {
            marks.push("auto");
        }
        if Some(k) == any {
            marks.push("gpu");
        }
        let marks = if marks.is_empty() {
            String::new()
        } else {
            format!("  <- --backend {}", marks.join(", "))
        };
        println!("{k}: {}{marks}", a.describe());
    }
    if hardware.is_none() {
        println!("no hardware GPU: --backend auto uses the CPU engine");
    }
    Ok(())
}
