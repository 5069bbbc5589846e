//! The GPU engine: the model of `kernels/*.wgsl` in f32 through wgpu.
//!
//! One invocation integrates one variant. Per-variant inputs are sampled by
//! the same sampler as the CPU engine and turned into f32 records on the host
//! (the static start is solved on the host in f64). The path runs as a
//! sequence of short dispatches (a few tens of milliseconds each, sized from a
//! timed first dispatch) so that no OS GPU watchdog fires; variant state and
//! metrics stay in storage buffers between dispatches and are read back once
//! per batch. Batches are sized from the adapter's real buffer limits.
//!
//! wgpu panics on uncaptured errors by default: every submission runs inside
//! validation and out-of-memory error scopes, an uncaptured-error handler and
//! a device-lost callback record what happened, and all of it becomes an
//! [`EngineError::Device`] carrying the variants finished so far.

pub mod layout;
pub mod shared;
mod surface;

use std::sync::{Arc, Mutex};
use std::time::Instant;

use wgpu::util::DeviceExt;

use self::layout::{
    fixed_phase, DispatchParams, HarmonicParams, MachineParams, ProbeParams, SegmentAccum, SegmentParams, VariantState,
};
use self::shared::{
    Access, BindingSpec, BINDINGS, FAILED_NON_FINITE, MAX_HARMONICS, MAX_PROBES_PER_STEP, NO_SLOT, RUNNING, WORKGROUP,
};
use self::surface::{check_probes, fill_surface, probe_table};
use super::{BackendInfo, Control, Engine, EngineError};
use crate::model::loss::LossRuns;
use crate::model::{Failure, StepReduction, VariantOutcome};
use crate::sampling::Sample;
use crate::study::Study;

/// Target wall time of one dispatch, s: well under OS watchdog limits.
const DISPATCH_TARGET_S: f64 = 0.02;
/// Target wall time of one submission (several dispatches), s.
const SUBMIT_TARGET_S: f64 = 0.25;
/// Dispatch records one submission may hold.
const MAX_DISPATCHES_PER_SUBMIT: usize = 256;
/// Most steps in one dispatch. llvmpipe (lavapipe) ends a shader invocation
/// after 65 535 loop iterations in all; the host also checks every variant's
/// step count, so a driver that cuts a loop short is caught, not trusted.
const MAX_STEPS_PER_DISPATCH: u64 = 60_000;
/// Message of a batch abandoned after Ctrl-C or SIGTERM.
const INTERRUPTED: &str = "interrupted";
/// Upper bound on the device memory one batch uses, bytes.
const BATCH_MEMORY: u64 = 1 << 30;

/// One adapter as wgpu reports it.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct AdapterSummary {
    pub name: String,
    pub device_type: wgpu::DeviceType,
    pub backend: wgpu::Backend,
    pub driver: String,
    pub driver_info: String,
}

impl AdapterSummary {
    fn from_info(info: &wgpu::AdapterInfo) -> Self {
        AdapterSummary {
            name: info.name.clone(),
            device_type: info.device_type,
            backend: info.backend,
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
        }
    }

    /// A discrete or integrated GPU (not a software rasteriser or virtual device).
    pub(crate) fn is_hardware(&self) -> bool {
        matches!(
            self.device_type,
            wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu
        )
    }

    /// Preference order: discrete, integrated, virtual, software, other.
    fn rank(&self) -> u8 {
        match self.device_type {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu => 2,
            wgpu::DeviceType::Cpu => 3,
            wgpu::DeviceType::Other => 4,
        }
    }

    /// "name (type, backend, driver …)".
    pub(crate) fn describe(&self) -> String {
        let driver = [self.driver.as_str(), self.driver_info.as_str()]
            .iter()
            .filter(|s| !s.is_empty())
            .copied()
            .collect::<Vec<_>>()
            .join(" ");
        format!(
            "{} ({:?}, {:?}, driver {})",
            self.name,
            self.device_type,
            self.backend,
            if driver.is_empty() { "unknown" } else { &driver }
        )
    }
}

/// Which adapters a GPU engine may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// Discrete or integrated GPUs only (`--backend auto`).
    HardwareOnly,
    /// Any adapter, software ones included (`--backend gpu`).
    Any,
}

/// Keeps the Vulkan loader from printing `error: XDG_RUNTIME_DIR is invalid
/// or not set in the environment.` on machines without a runtime folder
/// (cron, Slurm, containers): Mesa's implicit device-select layer connects to
/// a Wayland display to order the devices, and libwayland prints that line
/// when it cannot. Without a runtime folder there is no display to ask, and
/// grindmc ranks the adapters itself, so the layer is disabled through its
/// documented switch (`NODEVICE_SELECT=1`) unless the user set it. Call it
/// before any thread starts: it sets an environment variable.
pub fn quiet_vulkan_without_runtime_dir() {
    let runtime_dir = std::env::var_os("XDG_RUNTIME_DIR");
    let usable = runtime_dir.is_some_and(|d| std::path::Path::new(&d).is_dir());
    if !usable && std::env::var_os(DEVICE_SELECT_SWITCH).is_none() {
        std::env::set_var(DEVICE_SELECT_SWITCH, "1");
    }
}

/// The environment variable that disables Mesa's Vulkan device-select layer.
const DEVICE_SELECT_SWITCH: &str = "NODEVICE_SELECT";

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

fn adapters(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let mut list = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    list.sort_by_key(|a| AdapterSummary::from_info(&a.get_info()).rank());
    list
}

/// Every adapter wgpu sees, best first.
pub(crate) fn list_adapters() -> Vec<AdapterSummary> {
    adapters(&instance())
        .iter()
        .map(|a| AdapterSummary::from_info(&a.get_info()))
        .collect()
}

/// The adapter `choice` would pick, if any.
pub(crate) fn pick_adapter(list: &[AdapterSummary], choice: AdapterChoice) -> Option<usize> {
    list.iter()
        .position(|a| choice == AdapterChoice::Any || a.is_hardware())
}

/// Errors recorded by wgpu's callbacks, outside any error scope.
#[derive(Default)]
struct ErrorSink {
    messages: Vec<String>,
}

/// The f32 engine on a wgpu device.
pub struct GpuEngine {
    /// Caps the variants per batch below what the limits allow (tests, tuning).
    pub max_batch: Option<usize>,
    /// Fault injection for tests: fail as if the device were lost after this many batches.
    pub fail_after_batches: Option<usize>,
    /// Caps the workgroups along x below the adapter's limit, so that the
    /// 2-D grid used past 65 535 workgroups can be tested on small batches.
    pub max_grid_width: Option<u32>,
    adapter: AdapterSummary,
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    limits: wgpu::Limits,
    sink: Arc<Mutex<ErrorSink>>,
}

impl GpuEngine {
    /// Opens the best adapter allowed by `choice` and compiles the kernel.
    pub fn new(choice: AdapterChoice) -> Result<GpuEngine, EngineError> {
        let instance = instance();
        let mut list = adapters(&instance);
        let summaries: Vec<AdapterSummary> = list.iter().map(|a| AdapterSummary::from_info(&a.get_info())).collect();
        let Some(adapter) = pick_adapter(&summaries, choice).map(|k| list.swap_remove(k)) else {
            return Err(EngineError::NoAdapter(match choice {
                AdapterChoice::HardwareOnly => "no hardware GPU adapter found".into(),
                AdapterChoice::Any => "no GPU adapter found (install a Vulkan driver, e.g. mesa-vulkan-drivers)".into(),
            }));
        };
        let summary = AdapterSummary::from_info(&adapter.get_info());
        let limits = adapter.limits();
        let fail = |what: &str, e: &dyn std::fmt::Display| EngineError::Device {
            message: format!("{}: {what}: {e}", summary.describe()),
            completed: Vec::new(),
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("grindmc device"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| fail("cannot open the device", &e))?;
        let sink = Arc::new(Mutex::new(ErrorSink::default()));
        {
            let sink = sink.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut s) = sink.lock() {
                    s.messages.push(format!("uncaptured GPU error: {e}"));
                }
            }));
        }
        {
            let sink = sink.clone();
            device.set_device_lost_callback(move |reason, message| {
                if let Ok(mut s) = sink.lock() {
                    s.messages.push(format!("GPU device lost ({reason:?}): {message}"));
                }
            });
        }
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("grindmc integrate.wgsl"),
            source: wgpu::ShaderSource::Wgsl(shared::shader_source().into()),
        });
        let entries: Vec<wgpu::BindGroupLayoutEntry> = BINDINGS.iter().map(layout_entry).collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("grindmc integrate bindings"),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("grindmc integrate pipeline layout"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("grindmc integrate pipeline"),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some("integrate"),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(fail("cannot compile the kernel", &e));
        }
        Ok(GpuEngine {
            max_batch: None,
            fail_after_batches: None,
            max_grid_width: None,
            adapter: summary,
            device,
            queue,
            pipeline,
            layout,
            limits,
            sink,
        })
    }

    fn take_errors(&self) -> Option<String> {
        let mut sink = self.sink.lock().ok()?;
        if sink.messages.is_empty() {
            None
        } else {
            Some(std::mem::take(&mut sink.messages).join("; "))
        }
    }

    /// Variants per batch for a study, from the adapter's buffer limits.
    pub fn batch_size(&self, study: &Study) -> usize {
        let per_variant = per_variant_bytes(study);
        let largest = per_variant.iter().copied().max().unwrap_or(1).max(1);
        let binding = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        let by_binding = binding / largest;
        let by_memory = BATCH_MEMORY / per_variant.iter().sum::<u64>().max(1);
        by_binding.min(by_memory).clamp(1, 1 << 22) as usize
    }

    /// Runs one blocking wait on the device and reports any recorded error.
    fn wait(&self) -> Result<(), String> {
        if let Err(e) = self.device.poll(wgpu::PollType::wait_indefinitely()) {
            return Err(format!("waiting for the GPU failed: {e}"));
        }
        match self.take_errors() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Integrates one batch; errors are messages for [`EngineError::Device`].
    fn integrate_batch(
        &self,
        study: &Study,
        samples: &[Sample],
        control: Control<'_>,
    ) -> Result<Vec<VariantOutcome>, String> {
        let n = samples.len();
        let n_seg = study.segments.len();
        let inputs = BatchInputs::new(study, samples);
        let buffers = self.create_buffers(&inputs, n)?;
        let (grid_width, grid_height) = self.dispatch_grid(n)?;
        let base = DispatchParams {
            n_variants: n as u32,
            n_records: n_seg as u32 + 1,
            n_harmonics: study.machine.harmonics.len() as u32,
            n_slots: n_seg as u32,
            grid_width,
            time_step: study.solver.time_step as f32,
            bound: study.solver.max_displacement as f32,
            one: 1.0,
            ..Default::default()
        };
        let work = work_items(study);
        let total_steps: u64 = work.iter().map(|w| w.steps as u64).sum();
        let done_steps = self.run_dispatches(&buffers, base, &work, grid_height, control)?;
        debug_assert_eq!(done_steps, total_steps);
        let (states, accums, probe_values) = self.read_results(&buffers)?;
        check_step_counts(study, &states[..n], &accums[..n * n_seg], total_steps)?;
        let mut done = outcomes(study, samples, &inputs.host, &states[..n], &accums[..n * n_seg]);
        if let Some(layout) = study.surface_layout() {
            check_probes(&states[..n], layout.probes.len())?;
            fill_surface(study, &layout, samples, &probe_values, &mut done);
        }
        Ok(done)
    }

    /// Uploads one batch's inputs and creates its state, metric and
    /// read-back buffers and the bind group over them, in error scopes.
    fn create_buffers(&self, inputs: &BatchInputs, n: usize) -> Result<BatchBuffers, String> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let init = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
            self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let read_only = wgpu::BufferUsages::STORAGE;
        let read_write = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let machines = init("grindmc machines", bytemuck::cast_slice(&inputs.machines), read_only);
        let segments = init("grindmc segments", bytemuck::cast_slice(&inputs.segments), read_only);
        let harmonics = init("grindmc harmonics", bytemuck::cast_slice(&inputs.harmonics), read_only);
        let states = init("grindmc states", bytemuck::cast_slice(&inputs.states), read_write);
        let phases = init(
            "grindmc harmonic phases",
            bytemuck::cast_slice(&inputs.harmonic_phases),
            read_write,
        );
        let accums = init("grindmc accumulators", bytemuck::cast_slice(&inputs.accums), read_write);
        let probes = init(
            "grindmc surface probes",
            bytemuck::cast_slice(&inputs.probes),
            read_only,
        );
        let probe_values = init(
            "grindmc surface probe values",
            bytemuck::cast_slice(&vec![0f32; n * inputs.probes.len()]),
            read_write,
        );
        let stride = (size_of::<DispatchParams>() as u64)
            .next_multiple_of(self.limits.min_uniform_buffer_offset_alignment.max(16) as u64);
        let uniforms = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("grindmc dispatch parameters"),
            size: stride * MAX_DISPATCHES_PER_SUBMIT as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let readback = |label: &str, of: &wgpu::Buffer| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: of.size(),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let states_read = readback("grindmc states readback", &states);
        let accums_read = readback("grindmc accumulators readback", &accums);
        let probe_values_read = readback("grindmc surface probe values readback", &probe_values);
        // In the order of BINDINGS.
        let resources = [
            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &uniforms,
                offset: 0,
                size: wgpu::BufferSize::new(size_of::<DispatchParams>() as u64),
            }),
            machines.as_entire_binding(),
            segments.as_entire_binding(),
            harmonics.as_entire_binding(),
            states.as_entire_binding(),
            phases.as_entire_binding(),
            accums.as_entire_binding(),
            probes.as_entire_binding(),
            probe_values.as_entire_binding(),
        ];
        let entries: Vec<wgpu::BindGroupEntry> = BINDINGS
            .iter()
            .zip(resources)
            .map(|(spec, resource)| wgpu::BindGroupEntry {
                binding: spec.binding,
                resource,
            })
            .collect();
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("grindmc integrate bind group"),
            layout: &self.layout,
            entries: &entries,
        });
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(format!("cannot set up the batch: {e}"));
        }
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(format!("out of GPU memory for a batch of {n} variants: {e}"));
        }
        Ok(BatchBuffers {
            uniforms,
            stride,
            states,
            accums,
            states_read,
            accums_read,
            probe_values,
            probe_values_read,
            bind_group,
            _inputs: [machines, segments, harmonics, phases, probes],
        })
    }

    /// Workgroups per row and rows of the 2-D grid that covers `n` variants.
    fn dispatch_grid(&self, n: usize) -> Result<(u32, u32), String> {
        let groups = (n as u32).div_ceil(WORKGROUP);
        let max_dim = self.limits.max_compute_workgroups_per_dimension.max(1);
        let grid_width = groups.min(max_dim).min(self.max_grid_width.unwrap_or(u32::MAX)).max(1);
        let grid_height = groups.div_ceil(grid_width);
        if grid_height > max_dim {
            return Err(format!("a batch of {n} variants exceeds the adapter's workgroup grid"));
        }
        Ok((grid_width, grid_height))
    }

    /// Runs every work item as a sequence of submissions of short
    /// dispatches; returns the steps run. A short first dispatch measures
    /// the rate; later ones are sized from the last submission.
    fn run_dispatches(
        &self,
        buffers: &BatchBuffers,
        base: DispatchParams,
        work: &[WorkItem],
        grid_height: u32,
        control: Control<'_>,
    ) -> Result<u64, String> {
        let mut chunk: u32 = 16;
        let mut per_step_s: Option<f64> = None;
        let mut cursor = (0usize, 0u32); // (work item, local step)
        let mut done_steps = 0u64;
        while cursor.0 < work.len() {
            if control.stop_requested() {
                return Err(INTERRUPTED.to_string());
            }
            let per_submit = match per_step_s {
                None => 1,
                Some(t) => {
                    ((SUBMIT_TARGET_S / (t * chunk as f64)).floor() as usize).clamp(1, MAX_DISPATCHES_PER_SUBMIT)
                }
            };
            let batch = next_dispatches(work, &mut cursor, chunk, per_submit, base);
            let started = Instant::now();
            self.submit(buffers, &batch, base.grid_width, grid_height)?;
            let steps_run: u64 = batch.iter().map(|b| b.n_steps as u64).sum();
            done_steps += steps_run;
            // Re-sized after every submission: the first ones include the
            // driver's shader compilation and would make the chunks too short.
            let t = (started.elapsed().as_secs_f64() / steps_run as f64).max(1e-9);
            per_step_s = Some(t);
            chunk = ((DISPATCH_TARGET_S / t).floor() as u64).clamp(1, MAX_STEPS_PER_DISPATCH) as u32;
        }
        Ok(done_steps)
    }

    /// One submission of `batch`'s dispatches, waited for.
    fn submit(&self, buffers: &BatchBuffers, batch: &[DispatchParams], width: u32, height: u32) -> Result<(), String> {
        for (k, params) in batch.iter().enumerate() {
            self.queue
                .write_buffer(&buffers.uniforms, k as u64 * buffers.stride, bytemuck::bytes_of(params));
        }
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("grindmc integrate commands"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("grindmc integrate pass"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.pipeline);
            for k in 0..batch.len() {
                pass.set_bind_group(0, &buffers.bind_group, &[(k as u64 * buffers.stride) as u32]);
                pass.dispatch_workgroups(width, height, 1);
            }
        }
        self.queue.submit([encoder.finish()]);
        if let Some(e) = pollster::block_on(validation.pop()) {
            return Err(format!("dispatch failed: {e}"));
        }
        self.wait()
    }

    /// Copies the states, metric accumulators and surface probe values back to the host.
    fn read_results(&self, buffers: &BatchBuffers) -> Result<ReadBack, String> {
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("grindmc readback commands"),
        });
        let (states, accums) = (&buffers.states, &buffers.accums);
        encoder.copy_buffer_to_buffer(states, 0, &buffers.states_read, 0, states.size());
        encoder.copy_buffer_to_buffer(accums, 0, &buffers.accums_read, 0, accums.size());
        let probe_values = &buffers.probe_values;
        encoder.copy_buffer_to_buffer(probe_values, 0, &buffers.probe_values_read, 0, probe_values.size());
        self.queue.submit([encoder.finish()]);
        Ok((
            self.read_back(&buffers.states_read)?,
            self.read_back(&buffers.accums_read)?,
            self.read_back(&buffers.probe_values_read)?,
        ))
    }

    fn read_back<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer) -> Result<Vec<T>, String> {
        let status = Arc::new(Mutex::new(None));
        {
            let status = status.clone();
            buffer.map_async(wgpu::MapMode::Read, .., move |r| {
                if let Ok(mut s) = status.lock() {
                    *s = Some(r);
                }
            });
        }
        self.wait()?;
        match status.lock().ok().and_then(|mut s| s.take()) {
            Some(Ok(())) => {}
            Some(Err(e)) => return Err(format!("cannot read results back: {e}")),
            None => return Err("reading results back did not complete".into()),
        }
        let data = {
            let view = buffer
                .get_mapped_range(..)
                .map_err(|e| format!("cannot read results back: {e}"))?;
            bytemuck::pod_collect_to_vec(&view)
        };
        buffer.unmap();
        Ok(data)
    }
}

/// What a batch reads back: states, accumulators, surface probe values.
type ReadBack = (Vec<VariantState>, Vec<SegmentAccum>, Vec<f32>);

/// The device buffers of one batch and the bind group over them.
struct BatchBuffers {
    uniforms: wgpu::Buffer,
    /// Offset between dispatch records in `uniforms`, bytes.
    stride: u64,
    states: wgpu::Buffer,
    accums: wgpu::Buffer,
    states_read: wgpu::Buffer,
    accums_read: wgpu::Buffer,
    probe_values: wgpu::Buffer,
    probe_values_read: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    /// Machines, segments, harmonics, harmonic phases and probes: bound, never read back.
    _inputs: [wgpu::Buffer; 5],
}

/// One record of the path as the kernel runs it.
#[derive(Clone, Copy, Debug)]
struct WorkItem {
    /// Segment record (the warm-up is record `n_segments`).
    record: u32,
    steps: u32,
    /// Metrics slot, or [`NO_SLOT`] for the unrecorded warm-up.
    slot: u32,
}

/// Records in path order: the warm-up (not recorded), then each segment.
fn work_items(study: &Study) -> Vec<WorkItem> {
    let n_seg = study.segments.len() as u32;
    let mut work = Vec::with_capacity(study.segments.len() + 1);
    if study.solver.warmup_steps > 0 {
        work.push(WorkItem {
            record: n_seg,
            steps: study.solver.warmup_steps as u32,
            slot: NO_SLOT,
        });
    }
    for (j, seg) in study.segments.iter().enumerate() {
        work.push(WorkItem {
            record: j as u32,
            steps: seg.steps as u32,
            slot: j as u32,
        });
    }
    work
}

/// Up to `per_submit` dispatches of at most `chunk` steps each from `cursor`
/// (work item, local step) on, advancing it.
fn next_dispatches(
    work: &[WorkItem],
    cursor: &mut (usize, u32),
    chunk: u32,
    per_submit: usize,
    base: DispatchParams,
) -> Vec<DispatchParams> {
    let mut batch = Vec::new();
    while batch.len() < per_submit && cursor.0 < work.len() {
        let item = work[cursor.0];
        let take = chunk.min(item.steps - cursor.1);
        batch.push(DispatchParams {
            record: item.record,
            k_start: cursor.1,
            n_steps: take,
            metric_slot: item.slot,
            ..base
        });
        cursor.1 += take;
        if cursor.1 == item.steps {
            *cursor = (cursor.0 + 1, 0);
        }
    }
    batch
}

/// The bind group layout entry of one binding.
fn layout_entry(spec: &BindingSpec) -> wgpu::BindGroupLayoutEntry {
    let ty = match spec.access {
        Access::Uniform => wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: true,
            min_binding_size: wgpu::BufferSize::new(size_of::<DispatchParams>() as u64),
        },
        Access::ReadOnly | Access::ReadWrite => wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage {
                read_only: spec.access == Access::ReadOnly,
            },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
    };
    wgpu::BindGroupLayoutEntry {
        binding: spec.binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty,
        count: None,
    }
}

/// Every variant that did not fail must have integrated every step: a driver
/// that cuts a shader loop short must not pass for a result.
fn check_step_counts(
    study: &Study,
    states: &[VariantState],
    accums: &[SegmentAccum],
    total_steps: u64,
) -> Result<(), String> {
    let n_seg = study.segments.len();
    for (i, st) in states.iter().enumerate().filter(|(_, st)| st.failed == RUNNING) {
        let recorded_ok = study
            .segments
            .iter()
            .enumerate()
            .all(|(j, seg)| accums[i * n_seg + j].steps as usize == seg.steps);
        if st.steps_done as u64 != total_steps || !recorded_ok {
            return Err(format!(
                "the GPU integrated {} of {total_steps} steps for a variant: the driver cut the kernel short",
                st.steps_done
            ));
        }
    }
    Ok(())
}

/// Bytes per variant of each storage buffer (machines, segments, harmonics,
/// states, harmonic phases, accumulators, surface probe values).
fn per_variant_bytes(study: &Study) -> [u64; 7] {
    let n_seg = study.segments.len() as u64;
    let n_harm = study.machine.harmonics.len().max(1) as u64;
    let n_probes = probe_table(study).len() as u64;
    [
        size_of::<MachineParams>() as u64,
        (n_seg + 1) * size_of::<SegmentParams>() as u64,
        n_harm * size_of::<HarmonicParams>() as u64,
        size_of::<VariantState>() as u64,
        n_harm * 8,
        n_seg * size_of::<SegmentAccum>() as u64,
        n_probes * 4,
    ]
}

/// What the host keeps of each variant to finish its metrics in f64:
/// μ for `ft_max` and Kp·v_belt for `removal`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct HostVariant {
    pub mu: f64,
    pub removal_rate: Option<f64>,
}

/// The f32 records of one batch, built from the f64 variant models (one at
/// a time: the models themselves are not kept).
pub(crate) struct BatchInputs {
    pub machines: Vec<MachineParams>,
    pub segments: Vec<SegmentParams>,
    pub harmonics: Vec<HarmonicParams>,
    pub states: Vec<VariantState>,
    pub harmonic_phases: Vec<[u32; 2]>,
    pub accums: Vec<SegmentAccum>,
    /// The surface probes, the same for every variant ([`probe_table`]).
    pub probes: Vec<ProbeParams>,
    pub host: Vec<HostVariant>,
}

/// The f32 record of one segment (`Segment` in model.wgsl).
pub fn segment_params(seg: &crate::model::Segment, time_step: f64) -> SegmentParams {
    let step = fixed_phase(seg.omega * time_step);
    let half = fixed_phase(seg.omega * 0.5 * time_step);
    let r = &seg.robot;
    let g = &seg.geometry;
    SegmentParams {
        m1: r.m1 as f32,
        m2: r.m2 as f32,
        k1: r.k1 as f32,
        k2: r.k2 as f32,
        d1: r.d1 as f32,
        d2: r.d2 as f32,
        g0: g.g[0] as f32,
        g1: g.g[1] as f32,
        g2: g.g[2] as f32,
        h0: g.h[0] as f32,
        h1: g.h[1] as f32,
        h2: g.h[2] as f32,
        s: g.s as f32,
        omega: seg.omega as f32,
        delta_start: seg.delta_start as f32,
        delta_rate: seg.delta_rate as f32,
        phase_step_lo: step.0,
        phase_step_hi: step.1,
        phase_half_lo: half.0,
        phase_half_hi: half.1,
    }
}

/// The f32 record of a machine (`Machine` in model.wgsl).
pub fn machine_params(m: &crate::model::Machine) -> MachineParams {
    MachineParams {
        ms: m.ms as f32,
        ks: m.ks as f32,
        ds: m.ds as f32,
        kt: m.kt as f32,
        dt: m.dt as f32,
        exponent: m.exponent as f32,
        s0: m.s0 as f32,
        eccentricity: m.eccentricity as f32,
        kappa: m.kappa as f32,
        ..Default::default()
    }
}

impl BatchInputs {
    pub fn new(study: &Study, samples: &[Sample]) -> BatchInputs {
        let n = samples.len();
        let time_step = study.solver.time_step;
        let n_seg = study.segments.len();
        let n_harm = study.machine.harmonics.len();
        let warmup_time = study.solver.warmup_steps as f64 * time_step;
        let mut b = BatchInputs {
            machines: Vec::with_capacity(n),
            segments: Vec::with_capacity(n * (n_seg + 1)),
            harmonics: Vec::with_capacity(n * n_harm.max(1)),
            states: Vec::with_capacity(n),
            harmonic_phases: Vec::with_capacity(n * n_harm.max(1)),
            accums: vec![SegmentAccum::empty(); n * n_seg],
            probes: probe_table(study),
            host: Vec::with_capacity(n),
        };
        for sample in samples {
            let vm = study.variant_model(&sample.values);
            let vm = &vm;
            b.host.push(HostVariant {
                mu: vm.machine.mu,
                removal_rate: vm.machine.removal_rate,
            });
            b.machines.push(machine_params(&vm.machine));
            b.segments
                .extend(vm.segments.iter().map(|s| segment_params(s, time_step)));
            b.segments.push(segment_params(&vm.warmup, time_step));
            for h in &vm.machine.harmonics {
                let step = fixed_phase(h.omega * time_step);
                let half = fixed_phase(h.omega * 0.5 * time_step);
                b.harmonics.push(HarmonicParams {
                    amplitude: h.amplitude as f32,
                    step_lo: step.0,
                    step_hi: step.1,
                    half_lo: half.0,
                    half_hi: half.1,
                    ..Default::default()
                });
                let start = fixed_phase(h.phase - h.omega * warmup_time);
                b.harmonic_phases.push([start.0, start.1]);
            }
            if n_harm == 0 {
                b.harmonics.push(HarmonicParams::default());
                b.harmonic_phases.push([0, 0]);
            }
            let (q, v) = vm.initial_state();
            let first = if study.solver.warmup_steps > 0 {
                &vm.warmup
            } else {
                &vm.segments[0]
            };
            let wheel = fixed_phase(first.phase_start);
            b.states.push(VariantState {
                q0: q[0] as f32,
                q1: q[1] as f32,
                q2: q[2] as f32,
                v0: v[0] as f32,
                v1: v[1] as f32,
                v2: v[2] as f32,
                wheel_lo: wheel.0,
                wheel_hi: wheel.1,
                ..Default::default()
            });
        }
        b
    }
}

/// Turns read-back state and accumulators into outcomes (f64 on the host).
fn outcomes(
    study: &Study,
    samples: &[Sample],
    host: &[HostVariant],
    states: &[VariantState],
    accums: &[SegmentAccum],
) -> Vec<VariantOutcome> {
    let n_seg = study.segments.len();
    let time_step = study.solver.time_step;
    let times = study.segment_times();
    samples
        .iter()
        .enumerate()
        .map(|(i, sample)| {
            let st = &states[i];
            if st.failed != RUNNING {
                let record = st.fail_record as usize;
                let time = if record == n_seg {
                    -(study.solver.warmup_steps as f64 * time_step) + st.fail_step as f64 * time_step
                } else {
                    times[record.min(n_seg)] + st.fail_step as f64 * time_step
                };
                let failure = if st.failed == FAILED_NON_FINITE {
                    Failure::NonFinite { time }
                } else {
                    let q = [st.q0 as f64, st.q1 as f64, st.q2 as f64];
                    Failure::Diverged {
                        time,
                        displacement: (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt(),
                    }
                };
                return VariantOutcome {
                    index: sample.index,
                    failure: Some(failure),
                    ..VariantOutcome::default()
                };
            }
            let machine = &host[i];
            let segments = (0..n_seg)
                .map(|j| {
                    let a = &accums[i * n_seg + j];
                    StepReduction {
                        steps: a.steps as f64,
                        loss: LossRuns {
                            loss: a.loss as f64,
                            run: 0.0,
                            longest: a.longest as f64,
                            // NO_LOSS is LossRuns::NONE in f32.
                            first: a.first as f64,
                        },
                        fn_min: a.fn_min as f64,
                        fn_max: a.fn_max as f64,
                        sum: a.sum as f64 - a.sum_c as f64,
                        sum_sq: a.sum_sq as f64 - a.sum_sq_c as f64,
                        fn_start: a.fn_start as f64,
                        fn_end: a.fn_end as f64,
                    }
                    .metrics(time_step, machine.mu, machine.removal_rate)
                })
                .collect();
            VariantOutcome {
                index: sample.index,
                segments,
                ..VariantOutcome::default()
            }
        })
        .collect()
}

impl Engine for GpuEngine {
    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "gpu".into(),
            device: format!("GPU {}, f32", self.adapter.describe()),
        }
    }

    fn integrate(
        &self,
        study: &Study,
        samples: &[Sample],
        control: Control<'_>,
    ) -> Result<Vec<VariantOutcome>, EngineError> {
        if study.machine.harmonics.len() > MAX_HARMONICS as usize {
            return Err(EngineError::Unsupported(format!(
                "the GPU kernel holds at most {MAX_HARMONICS} residual harmonics; the study has {}",
                study.machine.harmonics.len()
            )));
        }
        if let Some(most) = study.surface_layout().map(|l| l.most_probes_per_step()) {
            if most > MAX_PROBES_PER_STEP as usize {
                return Err(EngineError::Unsupported(format!(
                    "the GPU kernel records at most {MAX_PROBES_PER_STEP} surface probes per step; this path passes {most} in one step (use a coarser surface.station_spacing)"
                )));
            }
        }
        let batch = self.batch_size(study).min(self.max_batch.unwrap_or(usize::MAX)).max(1);
        let mut done = Vec::with_capacity(samples.len());
        for (k, chunk) in samples.chunks(batch).enumerate() {
            let result = match self.fail_after_batches {
                Some(n) if k >= n => Err("injected device loss (test)".to_string()),
                _ => self.integrate_batch(study, chunk, control),
            };
            match result {
                Ok(outcomes) => {
                    control.report(outcomes.len() as u64);
                    done.extend(outcomes);
                }
                Err(message) if message == INTERRUPTED => return Err(EngineError::Interrupted),
                Err(message) => {
                    return Err(EngineError::Device {
                        message: format!("{}: {message}", self.adapter.describe()),
                        completed: done,
                    })
                }
            }
        }
        Ok(done)
    }
}
