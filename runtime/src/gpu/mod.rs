//! GPU processors: one per adapter, each owning a wgpu device and queue, driven by its own
//! execution thread (the engine's processor loop with `ProcessorKind::Gpu`).
//!
//! A device's memory is partitioned once, at start-up: the static-data cache tier
//! ([`vram::VramTier`], `cache.vram_bytes_per_gpu`), transient input and output buffers
//! (`pools.gpu_transient_bytes`) and scratch for compaction (`pools.gpu_scratch_bytes`). A
//! task uploads its items, binds the resident chunk (uploading it from the RAM tier on a
//! miss), runs the kernel's WGSL, compacts each port's outputs on the device
//! (`compact.wgsl`), and reads back only the packed items. No wgpu type reaches a plugin.
//!
//! Failures: a device that is lost, runs out of memory or hits the fault-injection switch
//! returns [`GpuError::Lost`]; the engine then puts the task's items back in their queues and
//! retires the processor, and the CPU threads finish the frame.

mod prelude;
mod vram;

use crate::cache::Cache;
use outcore_kernel_api::KernelSpec;
use parking_lot::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Instant;
pub use vram::VramTier;

// Per-task values (item count, chunk id) are bound as storage, not uniforms: Mesa's lavapipe
// specialises a shader on the uniform values it branches on, which would compile a new
// variant for every batch size.

/// Compaction works in blocks of this many slots.
const BLOCK: u64 = 256;
/// The most workgroups one dimension of a dispatch may have (WebGPU's guaranteed limit).
const MAX_GROUPS: u64 = 65535;

/// How many GPU processors to open.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpuCount {
    /// Every hardware adapter (software rasterizers such as lavapipe are left out).
    Auto,
    /// Exactly this many adapters, software ones included; an error if there are fewer.
    Exactly(usize),
}

/// Settings of the GPU processors, from the pipeline.
#[derive(Clone, Debug)]
pub struct GpuSettings {
    /// How many.
    pub count: GpuCount,
    /// Static-data cache budget per device.
    pub cache_bytes: u64,
    /// Transient input plus output bytes per device.
    pub transient_bytes: u64,
    /// Compaction scratch bytes per device.
    pub scratch_bytes: u64,
    /// Testing switch: a device behaves as lost when it starts its task number N (0-based).
    pub fault_after_tasks: Option<u64>,
}

/// Why a GPU task did not produce outputs.
#[derive(Debug)]
pub enum GpuError {
    /// The device is gone, out of memory, or faulted on purpose: requeue and retire.
    Lost(String),
    /// The task cannot run on this device (its items do not fit): requeue, keep the device.
    TooLarge(String),
}

/// What a GPU task produced.
pub struct GpuOutput {
    /// Each port's packed output items.
    pub ports: Vec<Vec<u8>>,
    /// The task's phases (chunk upload, item upload, dispatch with compaction, readback):
    /// name, start, duration; the engine shows them on the device's trace track.
    pub phases: Vec<(&'static str, Instant, std::time::Duration)>,
}

/// Upload and readback counters of one device.
#[derive(Debug, Default)]
pub struct GpuCounters {
    pub tasks: AtomicU64,
    pub items: AtomicU64,
    pub upload_bytes: AtomicU64,
    pub upload_nanos: AtomicU64,
    pub chunk_upload_bytes: AtomicU64,
    pub chunk_uploads: AtomicU64,
    pub readback_bytes: AtomicU64,
    pub readback_nanos: AtomicU64,
    pub execute_nanos: AtomicU64,
    pub requeued_tasks: AtomicU64,
}

struct Program {
    pipeline: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    /// Most items per task that fit the transient and scratch buffers.
    capacity: u64,
    slots_per_item: u64,
    workgroup_size: u64,
    /// Where each port's slots and words are.
    ports: Vec<PortLayout>,
    in_words: u64,
}

#[derive(Clone, Copy)]
struct PortLayout {
    max: u64,
    words: u64,
    slot_prefix: u64,
    word_prefix: u64,
}

struct Buffers {
    dispatch: wgpu::Buffer,
    compact: wgpu::Buffer,
    input: wgpu::Buffer,
    raw: wgpu::Buffer,
    packed: wgpu::Buffer,
    flags: wgpu::Buffer,
    scan: wgpu::Buffer,
    block_sums: wgpu::Buffer,
    counts: wgpu::Buffer,
    staging: wgpu::Buffer,
    empty_chunk: wgpu::Buffer,
}

struct Compactor {
    layout: wgpu::BindGroupLayout,
    scan_blocks: wgpu::ComputePipeline,
    scan_sums: wgpu::ComputePipeline,
    scatter: wgpu::ComputePipeline,
}

/// One GPU processor.
pub struct Gpu {
    /// Index among the GPU processors (the scheduler's device number).
    pub index: u32,
    /// Adapter name and backend, for logs and stats.
    pub name: String,
    device: wgpu::Device,
    queue: wgpu::Queue,
    layout: wgpu::BindGroupLayout,
    programs: Vec<Option<Program>>,
    compactor: Compactor,
    buffers: Buffers,
    /// This device's static-data tier (shared so other devices can take a chunk from it).
    pub vram: Arc<Mutex<VramTier>>,
    lost: Arc<AtomicBool>,
    fault_after: Option<u64>,
    started_tasks: AtomicU64,
    /// Counters for stats.
    pub counters: GpuCounters,
}

/// A task's static data as the GPU sees it.
pub enum ChunkArg<'a> {
    /// No static data.
    None,
    /// Chunk `id`, already in this device's tier.
    Resident(u32),
    /// Chunk `id`, to upload from these RAM bytes first.
    Upload(u32, &'a [u8]),
}

/// Opens the GPU processors `settings` ask for, compiling every GPU kernel on each.
/// `Ok(vec![])` with one log line when `Auto` finds no hardware adapter.
pub fn open(settings: &GpuSettings, kernels: &[(&str, &KernelSpec)]) -> Result<Vec<Gpu>, String> {
    if settings.count == GpuCount::Exactly(0) {
        return Ok(Vec::new());
    }
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN,
        ..wgpu::InstanceDescriptor::new_without_display_handle().with_env()
    });
    let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
    let chosen: Vec<wgpu::Adapter> = match settings.count {
        GpuCount::Auto => adapters
            .into_iter()
            .filter(|a| a.get_info().device_type != wgpu::DeviceType::Cpu)
            .collect(),
        GpuCount::Exactly(n) => {
            if adapters.len() < n {
                return Err(format!(
                    "{n} GPUs requested, but {} Vulkan adapter{} found{}",
                    adapters.len(),
                    if adapters.len() == 1 {
                        " was"
                    } else {
                        "s were"
                    },
                    if adapters.is_empty() {
                        " (install a Vulkan driver; Mesa's lavapipe, Debian package mesa-vulkan-drivers, is a software one)"
                    } else {
                        ""
                    }
                ));
            }
            // Hardware adapters first, then software ones.
            let mut a = adapters;
            a.sort_by_key(|a| a.get_info().device_type == wgpu::DeviceType::Cpu);
            a.into_iter().take(n).collect()
        }
    };
    if chosen.is_empty() {
        tracing::warn!(
            "no GPU adapter found: running on the CPU threads only (processors.gpus or --gpus 0 silences this)"
        );
        return Ok(Vec::new());
    }
    chosen
        .into_iter()
        .enumerate()
        .map(|(i, a)| Gpu::new(i as u32, a, settings, kernels))
        .collect()
}

fn storage(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn round4(n: u64) -> u64 {
    n.div_ceil(4) * 4
}

fn binding(buffer: &wgpu::Buffer, size: u64) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer,
        offset: 0,
        size: wgpu::BufferSize::new(round4(size).max(4)),
    })
}

impl Gpu {
    fn new(
        index: u32,
        adapter: wgpu::Adapter,
        settings: &GpuSettings,
        kernels: &[(&str, &KernelSpec)],
    ) -> Result<Gpu, String> {
        let info = adapter.get_info();
        let name = format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend);
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("outcore"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| format!("GPU {index} ({name}): cannot open a device: {e}"))?;
        let lost = Arc::new(AtomicBool::new(false));
        {
            let lost = lost.clone();
            let name = name.clone();
            device.set_device_lost_callback(move |reason, msg| {
                tracing::error!("GPU {index} ({name}) lost: {reason:?} {msg}");
                lost.store(true, Relaxed);
            });
        }
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            tracing::error!("GPU {index}: uncaptured error: {e}");
        }));
        let max_binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let clamp = |bytes: u64| round4(bytes.min(max_binding)).max(256);
        // Transient: input a quarter, raw and packed outputs three eighths each.
        let input_bytes = clamp(settings.transient_bytes / 4);
        let out_bytes = clamp(settings.transient_bytes * 3 / 8);
        // Scratch: flags and scan words per slot, plus block sums.
        let flag_bytes = clamp(settings.scratch_bytes * 15 / 32);
        let max_slots = (flag_bytes / 4).min(BLOCK * MAX_GROUPS);
        let buf = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        let scope = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buffers = Buffers {
            dispatch: buf("dispatch", 16, U::STORAGE | U::COPY_DST),
            compact: buf("compact", 128, U::STORAGE | U::COPY_DST),
            input: buf("input", input_bytes, U::STORAGE | U::COPY_DST),
            raw: buf("raw outputs", out_bytes, U::STORAGE | U::COPY_DST),
            packed: buf("packed outputs", out_bytes, U::STORAGE | U::COPY_SRC),
            flags: buf("flags", flag_bytes, U::STORAGE | U::COPY_DST),
            scan: buf("scan", flag_bytes, U::STORAGE),
            block_sums: buf(
                "block sums",
                round4((max_slots / BLOCK + 2) * 4),
                U::STORAGE,
            ),
            counts: buf("counts", 64, U::STORAGE | U::COPY_SRC),
            staging: buf("staging", out_bytes + 256, U::MAP_READ | U::COPY_DST),
            empty_chunk: buf("no chunk", 16, U::STORAGE),
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(format!(
                "GPU {index} ({name}): cannot allocate its transient buffers ({} bytes): {e}",
                input_bytes + 3 * out_bytes + 2 * flag_bytes
            ));
        }
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kernel"),
            entries: &[
                storage(0, true),
                storage(1, true),
                storage(2, true),
                storage(3, true),
                storage(4, false),
                storage(5, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kernel"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let mut programs = Vec::new();
        for (kname, spec) in kernels {
            let Some(g) = spec.gpu.as_ref().filter(|_| spec.processors.gpu) else {
                programs.push(None);
                continue;
            };
            let ports: Vec<PortLayout> = {
                let (mut slot_prefix, mut word_prefix) = (0, 0);
                spec.ports
                    .iter()
                    .zip(&g.max_outputs)
                    .map(|(p, &max)| {
                        let l = PortLayout {
                            max: max as u64,
                            words: p.item_size as u64 / 4,
                            slot_prefix,
                            word_prefix,
                        };
                        slot_prefix += l.max;
                        word_prefix += l.max * l.words;
                        l
                    })
                    .collect()
            };
            let slots_per_item: u64 = ports.iter().map(|p| p.max).sum();
            let words_per_item: u64 = ports.iter().map(|p| p.max * p.words).sum();
            let in_words = spec.input_item_size as u64 / 4;
            let capacity = [
                input_bytes / (in_words * 4).max(1),
                out_bytes / (words_per_item * 4).max(1),
                max_slots / slots_per_item.max(1),
                MAX_GROUPS * g.workgroup_size as u64,
            ]
            .into_iter()
            .min()
            .unwrap_or(0);
            if capacity == 0 {
                return Err(format!(
                    "GPU {index}: kernel {kname:?} does not fit one item in the transient buffers; raise pools.gpu_transient_bytes"
                ));
            }
            let source = prelude::wgsl(spec, g, &ports_words(&ports));
            let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(kname),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(kname),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some("outcore_main"),
                compilation_options: Default::default(),
                cache: None,
            });
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(format!(
                    "kernel {kname:?}: its GPU program does not compile on GPU {index} ({name}): {e}"
                ));
            }
            let params_words: &[u32] = if g.params.is_empty() { &[0] } else { &g.params };
            let params = buf(
                "params",
                (params_words.len() * 4) as u64,
                U::STORAGE | U::COPY_DST,
            );
            queue.write_buffer(&params, 0, bytemuck::cast_slice(params_words));
            programs.push(Some(Program {
                pipeline,
                params,
                capacity,
                slots_per_item,
                workgroup_size: g.workgroup_size as u64,
                ports,
                in_words,
            }));
        }
        let compactor = Compactor::new(&device)?;
        tracing::info!(
            gpu = index,
            adapter = %name,
            cache_bytes = settings.cache_bytes,
            transient_bytes = input_bytes + 2 * out_bytes,
            scratch_bytes = 2 * flag_bytes,
            "GPU processor ready"
        );
        Ok(Gpu {
            index,
            name,
            device,
            queue,
            layout,
            programs,
            compactor,
            buffers,
            vram: Arc::new(Mutex::new(VramTier::new(settings.cache_bytes, max_binding))),
            lost,
            fault_after: settings.fault_after_tasks,
            started_tasks: AtomicU64::new(0),
            counters: GpuCounters::default(),
        })
    }

    /// Whether kernel `k` runs here, and its largest batch.
    pub fn capacity(&self, k: usize) -> Option<u64> {
        self.programs.get(k)?.as_ref().map(|p| p.capacity)
    }

    /// Whether this device's tier holds chunk `id`.
    pub fn holds(&self, id: u32) -> bool {
        self.vram.lock().contains(id)
    }

    /// Runs `count` items of kernel `k` (packed in `items`) on this device and returns each
    /// port's packed outputs.
    pub fn execute(
        &self,
        k: usize,
        chunk: ChunkArg<'_>,
        cache: &Cache,
        items: &[u8],
        count: u64,
    ) -> Result<GpuOutput, GpuError> {
        if self.lost.load(Relaxed) {
            return Err(GpuError::Lost("the device was lost earlier".into()));
        }
        let n = self.started_tasks.fetch_add(1, Relaxed);
        if self.fault_after.is_some_and(|f| n >= f) {
            self.lost.store(true, Relaxed);
            return Err(GpuError::Lost(format!(
                "injected fault at task {n} (processors.gpu_fault_after_tasks)"
            )));
        }
        let program = self.programs[k]
            .as_ref()
            .expect("the scheduler only gives a GPU the kernels it compiled");
        if count > program.capacity {
            return Err(GpuError::TooLarge(format!(
                "{count} items, this device takes at most {}",
                program.capacity
            )));
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let result = self.run(program, chunk, cache, items, count);
        let oom = pollster::block_on(scope.pop());
        if let Some(e) = oom {
            self.lost.store(true, Relaxed);
            return Err(GpuError::Lost(format!("out of device memory: {e}")));
        }
        if self.lost.load(Relaxed) {
            return Err(GpuError::Lost("the device was lost".into()));
        }
        result
    }

    fn run(
        &self,
        program: &Program,
        chunk: ChunkArg<'_>,
        cache: &Cache,
        items: &[u8],
        count: u64,
    ) -> Result<GpuOutput, GpuError> {
        let started = Instant::now();
        let mut phases = Vec::with_capacity(4);
        let (chunk_id, chunk_buf) = match chunk {
            ChunkArg::None => (u32::MAX, None),
            ChunkArg::Resident(id) => (id, self.vram.lock().get(id)),
            ChunkArg::Upload(id, bytes) => {
                let buffer = self.upload_chunk(id, bytes, cache)?;
                phases.push(("upload chunk", started, started.elapsed()));
                (id, Some(buffer))
            }
        };
        let chunk_buf = match (chunk_id, chunk_buf) {
            (u32::MAX, _) => None,
            (_, Some(b)) => Some(b),
            (id, None) => {
                return Err(GpuError::TooLarge(format!(
                    "chunk {id} left this device's cache before its task ran"
                )))
            }
        };
        let b = &self.buffers;
        let slots = count * program.slots_per_item;
        let blocks = slots.div_ceil(BLOCK);
        let out_words: u64 = program.ports.iter().map(|p| p.max * p.words * count).sum();
        let t_up = Instant::now();
        if !items.is_empty() {
            let padded;
            let data = if items.len().is_multiple_of(4) {
                items
            } else {
                padded = [items, &[0u8; 3][..4 - items.len() % 4]].concat();
                &padded
            };
            self.queue.write_buffer(&b.input, 0, data);
        }
        let chunk_words = chunk_buf.as_ref().map_or(0, |c| c.size() / 4);
        self.queue.write_buffer(
            &b.dispatch,
            0,
            bytemuck::cast_slice(&[count as u32, chunk_id, chunk_words as u32, 0]),
        );
        self.queue.write_buffer(
            &b.compact,
            0,
            &compact_uniform(program, count, slots, blocks),
        );
        self.counters
            .upload_bytes
            .fetch_add(items.len() as u64 + 144, Relaxed);
        self.counters
            .upload_nanos
            .fetch_add(t_up.elapsed().as_nanos() as u64, Relaxed);
        phases.push(("upload items", t_up, t_up.elapsed()));
        let chunk_ref = chunk_buf.as_ref().unwrap_or(&b.empty_chunk);
        let kernel_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kernel"),
            layout: &self.layout,
            entries: &[
                entry(0, binding(&b.dispatch, 16)),
                entry(1, program.params.as_entire_binding()),
                entry(2, chunk_ref.as_entire_binding()),
                entry(3, binding(&b.input, count * program.in_words * 4)),
                entry(4, binding(&b.raw, out_words * 4)),
                entry(5, binding(&b.flags, slots * 4)),
            ],
        });
        let compact_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("compact"),
            layout: &self.compactor.layout,
            entries: &[
                entry(0, binding(&b.compact, 128)),
                entry(1, binding(&b.flags, slots * 4)),
                entry(2, binding(&b.scan, slots * 4)),
                entry(3, binding(&b.block_sums, (blocks + 1) * 4)),
                entry(4, binding(&b.raw, out_words * 4)),
                entry(5, binding(&b.packed, out_words * 4)),
                entry(6, binding(&b.counts, 64)),
            ],
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.clear_buffer(&b.flags, 0, Some(round4(slots * 4).max(4)));
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(&program.pipeline);
            pass.set_bind_group(0, &kernel_group, &[]);
            let groups = count.div_ceil(program.workgroup_size);
            pass.dispatch_workgroups(groups as u32, 1, 1);
            pass.set_bind_group(0, &compact_group, &[]);
            pass.set_pipeline(&self.compactor.scan_blocks);
            pass.dispatch_workgroups(blocks as u32, 1, 1);
            pass.set_pipeline(&self.compactor.scan_sums);
            pass.dispatch_workgroups(1, 1, 1);
            pass.set_pipeline(&self.compactor.scatter);
            pass.dispatch_workgroups(blocks as u32, 1, 1);
        }
        enc.copy_buffer_to_buffer(&b.counts, 0, &b.staging, 0, Some(64));
        let t_run = Instant::now();
        self.queue.submit([enc.finish()]);
        let counts_bytes = self.read_staging(64)?;
        phases.push(("dispatch + compaction", t_run, t_run.elapsed()));
        let counts: &[u32] = bytemuck::cast_slice(&counts_bytes);
        let ports = &program.ports;
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        let mut offsets = Vec::with_capacity(ports.len());
        let mut at = 0u64;
        for (p, l) in ports.iter().enumerate() {
            let n = counts[p] as u64;
            if n > l.max * count {
                self.lost.store(true, Relaxed);
                return Err(GpuError::Lost(format!(
                    "compaction reported {n} items on port {p}, more than its {} slots",
                    l.max * count
                )));
            }
            let bytes = n * l.words * 4;
            offsets.push((at, bytes));
            if bytes > 0 {
                enc.copy_buffer_to_buffer(
                    &b.packed,
                    l.word_prefix * count * 4,
                    &b.staging,
                    at,
                    Some(bytes),
                );
            }
            at += bytes;
        }
        let mut outputs: Vec<Vec<u8>> = vec![Vec::new(); ports.len()];
        if at > 0 {
            self.queue.submit([enc.finish()]);
            let t_read = Instant::now();
            let data = self.read_staging(at)?;
            self.counters
                .readback_nanos
                .fetch_add(t_read.elapsed().as_nanos() as u64, Relaxed);
            phases.push(("readback", t_read, t_read.elapsed()));
            for (out, &(off, len)) in outputs.iter_mut().zip(&offsets) {
                out.extend_from_slice(&data[off as usize..(off + len) as usize]);
            }
        }
        self.counters.readback_bytes.fetch_add(at + 64, Relaxed);
        self.counters.tasks.fetch_add(1, Relaxed);
        self.counters.items.fetch_add(count, Relaxed);
        self.counters
            .execute_nanos
            .fetch_add(started.elapsed().as_nanos() as u64, Relaxed);
        Ok(GpuOutput {
            ports: outputs,
            phases,
        })
    }

    /// Copies the first `len` bytes of the staging buffer out once the queue is done.
    fn read_staging(&self, len: u64) -> Result<Vec<u8>, GpuError> {
        let slice = self.buffers.staging.slice(0..round4(len).max(4));
        let (tx, rx) = crossbeam_channel::bounded(1);
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Lost(format!("waiting for the device: {e}")))?;
        match rx.recv() {
            Ok(Ok(())) => {}
            _ => return Err(GpuError::Lost("reading back outputs failed".into())),
        }
        let data = slice
            .get_mapped_range()
            .map_err(|e| GpuError::Lost(format!("mapping outputs: {e}")))?[..len as usize]
            .to_vec();
        self.buffers.staging.unmap();
        Ok(data)
    }

    /// Makes chunk `id` resident here: evicts what the budget needs, takes the chunk from
    /// any other device (a chunk is never in two devices' tiers), uploads it.
    fn upload_chunk(&self, id: u32, bytes: &[u8], cache: &Cache) -> Result<wgpu::Buffer, GpuError> {
        let size = round4(bytes.len() as u64).max(4);
        let mut vram = self.vram.lock();
        if let Some(b) = vram.get(id) {
            return Ok(b);
        }
        if !vram.fits(size) {
            return Err(GpuError::TooLarge(format!(
                "chunk {id} ({size} bytes) is larger than this device's cache or binding limit"
            )));
        }
        for evicted in vram.make_room(size) {
            cache.set_gpu_owner(evicted, None);
        }
        let t = Instant::now();
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("chunk"),
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        if bytes.len().is_multiple_of(4) {
            self.queue.write_buffer(&buffer, 0, bytes);
        } else {
            let padded = [bytes, &[0u8; 3][..4 - bytes.len() % 4]].concat();
            self.queue.write_buffer(&buffer, 0, &padded);
        }
        vram.insert(id, buffer.clone(), size);
        cache.set_gpu_owner(id, Some(self.index));
        self.counters
            .chunk_upload_bytes
            .fetch_add(bytes.len() as u64, Relaxed);
        self.counters.chunk_uploads.fetch_add(1, Relaxed);
        self.counters
            .upload_bytes
            .fetch_add(bytes.len() as u64, Relaxed);
        self.counters
            .upload_nanos
            .fetch_add(t.elapsed().as_nanos() as u64, Relaxed);
        Ok(buffer)
    }

    /// Whether the device has failed (no more tasks).
    pub fn is_lost(&self) -> bool {
        self.lost.load(Relaxed)
    }
}

fn entry(binding: u32, resource: wgpu::BindingResource<'_>) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry { binding, resource }
}

fn ports_words(ports: &[PortLayout]) -> Vec<(u64, u64, u64, u64)> {
    ports
        .iter()
        .map(|p| (p.max, p.words, p.slot_prefix, p.word_prefix))
        .collect()
}

/// The `Compact` uniform of `compact.wgsl`.
fn compact_uniform(program: &Program, count: u64, slots: u64, blocks: u64) -> Vec<u8> {
    let mut words = [0u32; 32];
    words[0] = slots as u32;
    words[1] = program.ports.len() as u32;
    words[2] = blocks as u32;
    for (p, l) in program.ports.iter().enumerate() {
        words[4 + p] = (l.slot_prefix * count) as u32;
        words[16 + p] = (l.word_prefix * count) as u32;
        words[24 + p] = l.words as u32;
    }
    words[4 + program.ports.len()] = slots as u32;
    bytemuck::cast_slice(&words).to_vec()
}

impl Compactor {
    fn new(device: &wgpu::Device) -> Result<Compactor, String> {
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("compact"),
            entries: &[
                storage(0, true),
                storage(1, true),
                storage(2, false),
                storage(3, false),
                storage(4, true),
                storage(5, false),
                storage(6, false),
            ],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("compact"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("compact"),
            source: wgpu::ShaderSource::Wgsl(include_str!("compact.wgsl").into()),
        });
        let make = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let c = Compactor {
            scan_blocks: make("scan_blocks"),
            scan_sums: make("scan_sums"),
            scatter: make("scatter"),
            layout,
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(format!("the compaction shader does not compile: {e}"));
        }
        Ok(c)
    }
}
