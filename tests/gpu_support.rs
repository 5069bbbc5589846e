//! Access to a GPU adapter for the tests. Without one a GPU test fails, so
//! that "ok" always means the test ran; `GRINDMC_SKIP_GPU=1` turns the failure
//! into a printed skip for a machine that knowingly has no adapter (not even
//! Mesa's lavapipe, `apt-get install mesa-vulkan-drivers`).

use grindmc::engine::gpu::{AdapterChoice, GpuEngine};
use grindmc::engine::EngineError;
use wgpu::util::DeviceExt;

fn skip_allowed() -> bool {
    std::env::var("GRINDMC_SKIP_GPU").is_ok_and(|v| v == "1")
}

fn skip(what: &str, why: &str) {
    assert!(
        skip_allowed(),
        "{what}: {why}. Install a Vulkan driver (Mesa's lavapipe: apt-get install \
         mesa-vulkan-drivers) or set GRINDMC_SKIP_GPU=1 to skip the GPU tests knowingly"
    );
    eprintln!("SKIPPED (GRINDMC_SKIP_GPU=1, the test did not run): {what}: {why}");
}

/// The GPU engine on any adapter, or `None` (skipped) without one.
pub fn engine(test: &str) -> Option<GpuEngine> {
    match GpuEngine::new(AdapterChoice::Any) {
        Ok(e) => Some(e),
        Err(EngineError::NoAdapter(why)) => {
            skip(test, &why);
            None
        }
        Err(e) => panic!("{test}: the GPU engine failed to start: {e}"),
    }
}

/// A raw device for the function-level tests.
pub fn device(test: &str) -> Option<(wgpu::Device, wgpu::Queue)> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    let Some(adapter) = adapters.into_iter().next() else {
        skip(test, "no GPU adapter");
        return None;
    };
    let limits = adapter.limits();
    let result = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("grindmc test device"),
        required_limits: limits,
        ..Default::default()
    }));
    Some(result.expect("request device"))
}

/// Runs `entry` of `source` `repeats` times with read-only storage `inputs`
/// (bindings 0..), then one read-write buffer initialised with `state` that
/// carries over between the dispatches; `groups` workgroups. Returns the state.
#[allow(clippy::too_many_arguments)] // a test helper mirroring one dispatch's parameters
pub fn run(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    source: &str,
    entry: &str,
    inputs: &[&[u8]],
    state: &[u8],
    groups: u32,
    repeats: u32,
) -> Vec<u8> {
    let output_len = state.len() as u64;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("grindmc test shader"),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: None,
        module: &module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    });
    let buffers: Vec<wgpu::Buffer> = inputs
        .iter()
        .map(|bytes| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("grindmc test input"),
                contents: bytes,
                usage: wgpu::BufferUsages::STORAGE,
            })
        })
        .collect();
    let output = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("grindmc test state"),
        contents: state,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    });
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("grindmc test readback"),
        size: output_len,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(k, b)| wgpu::BindGroupEntry {
            binding: k as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    entries.push(wgpu::BindGroupEntry {
        binding: inputs.len() as u32,
        resource: output.as_entire_binding(),
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("grindmc test bind group"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("grindmc test"),
    });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        for _ in 0..repeats {
            pass.dispatch_workgroups(groups, 1, 1);
        }
    }
    encoder.copy_buffer_to_buffer(&output, 0, &readback, 0, output_len);
    queue.submit([encoder.finish()]);
    if let Some(e) = pollster::block_on(scope.pop()) {
        panic!("{entry}: {e}");
    }
    readback.map_async(wgpu::MapMode::Read, .., |r| r.expect("map"));
    device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
    let data = readback.get_mapped_range(..).expect("mapped").to_vec();
    readback.unmap();
    data
}
