//! Run statistics (`--stats`) and the Chrome trace-event document (`--trace`).
//!
//! Counters are atomics updated by the execution and queueing threads; [`document`] turns
//! them into the typed statistics ([`outcore_stats::RunStats`], documented in
//! docs/pipeline.md).

use crate::cache::CacheStats;
use crate::gpu::Gpu;
use crate::pipeline::Pipeline;
use crate::plugin::HostKernel;
use crate::pool::PoolStats;
use crate::scheduler::Category;
use crate::scheduler::ProcessorId;
use crate::static_data::StaticData;
use outcore_kernel_api::{Counter, ProcessorKind};
use outcore_stats::{self as schema, RunStats};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::{Duration, Instant};

/// Batch-size buckets of the per-kind histogram: bucket `b` holds tasks of `2^(b-1) < items
/// <= 2^b` items (bucket 0: one item or none), the last one everything larger.
const BATCH_BUCKETS: usize = 25;

fn batch_bucket(items: u64) -> usize {
    let b = (64 - items.saturating_sub(1).leading_zeros()) as usize;
    b.min(BATCH_BUCKETS - 1)
}

#[derive(Default)]
struct Bucket {
    tasks: AtomicU64,
    items: AtomicU64,
    nanos: AtomicU64,
}

#[derive(Default)]
struct KindCounters {
    tasks: AtomicU64,
    items_in: AtomicU64,
    items_out: AtomicU64,
    nanos: AtomicU64,
    /// The same tasks by batch size: where small batches' per-item cost shows.
    batches: [Bucket; BATCH_BUCKETS],
}

#[derive(Default)]
struct KernelCounters {
    per_kind: [KindCounters; 2],
    ports: Vec<AtomicU64>,
    filtered_items: AtomicU64,
    filter_nanos: AtomicU64,
    /// Of `filtered_items`, those queue-filtered by the thread that produced them.
    inline_items: AtomicU64,
}

/// All counters of a run.
pub struct Counters {
    kernels: Vec<KernelCounters>,
    /// Picks per category, per processor kind (last slot: the implicit final category).
    picks: [Vec<AtomicU64>; 2],
}

impl Counters {
    /// Counters for kernels with the given port counts and the given category-table
    /// lengths (+1 each).
    pub fn new(ports: &[usize], categories: [usize; 2]) -> Counters {
        Counters {
            kernels: ports
                .iter()
                .map(|&n| KernelCounters {
                    ports: (0..n).map(|_| AtomicU64::new(0)).collect(),
                    ..Default::default()
                })
                .collect(),
            picks: categories.map(|n| (0..n).map(|_| AtomicU64::new(0)).collect()),
        }
    }

    /// Records one executed task.
    pub fn task(
        &self,
        k: usize,
        kind: ProcessorKind,
        items_in: u64,
        items_out: u64,
        time: Duration,
        category: usize,
    ) {
        let c = &self.kernels[k].per_kind[kind as usize];
        c.tasks.fetch_add(1, Relaxed);
        c.items_in.fetch_add(items_in, Relaxed);
        c.items_out.fetch_add(items_out, Relaxed);
        c.nanos.fetch_add(time.as_nanos() as u64, Relaxed);
        let b = &c.batches[batch_bucket(items_in)];
        b.tasks.fetch_add(1, Relaxed);
        b.items.fetch_add(items_in, Relaxed);
        b.nanos.fetch_add(time.as_nanos() as u64, Relaxed);
        self.picks[kind as usize][category].fetch_add(1, Relaxed);
    }

    /// Records items written on one output port.
    pub fn port(&self, k: usize, port: usize, items: u64) {
        self.kernels[k].ports[port].fetch_add(items, Relaxed);
    }

    /// Kernel `k`'s queue filter's mean cost per item so far, once it has filtered at least
    /// `min_items` items.
    pub fn queue_filter_nanos_per_item(&self, k: usize, min_items: u64) -> Option<f64> {
        let c = &self.kernels[k];
        let items = c.filtered_items.load(Relaxed);
        (items >= min_items.max(1)).then(|| c.filter_nanos.load(Relaxed) as f64 / items as f64)
    }

    /// Records one queue-filter call; `inline` when the producing thread ran it.
    pub fn queue_filter(&self, k: usize, items: u64, time: Duration, inline: bool) {
        let c = &self.kernels[k];
        c.filtered_items.fetch_add(items, Relaxed);
        c.filter_nanos.fetch_add(time.as_nanos() as u64, Relaxed);
        if inline {
            c.inline_items.fetch_add(items, Relaxed);
        }
    }
}

/// The non-empty buckets of a batch histogram, smallest first, each with its upper bound.
fn batches(buckets: &[Bucket; BATCH_BUCKETS]) -> Vec<schema::BatchBucket> {
    buckets
        .iter()
        .enumerate()
        .filter(|(_, b)| b.tasks.load(Relaxed) > 0)
        .map(|(i, b)| schema::BatchBucket {
            max_items: (i + 1 < BATCH_BUCKETS).then_some(1u64 << i),
            tasks: b.tasks.load(Relaxed),
            items: b.items.load(Relaxed),
            execute_seconds: b.nanos.load(Relaxed) as f64 * 1e-9,
        })
        .collect()
}

fn kind_name(kind: usize) -> &'static str {
    ["cpu", "gpu"][kind]
}

/// The values of the counters `kernel` declared, from the items the runtime moved for it.
fn declared_counters(kernel: &HostKernel, c: &KernelCounters) -> Vec<(String, u64)> {
    let input: u64 = c.per_kind.iter().map(|kc| kc.items_in.load(Relaxed)).sum();
    let port = |name: &str| {
        kernel
            .port_index(name)
            .map_or(0, |i| c.ports[i].load(Relaxed))
    };
    kernel
        .spec
        .counters
        .iter()
        .map(|(name, rule)| {
            let n = match rule {
                Counter::InputItems => input,
                Counter::PortItems(p) => port(p),
                Counter::InputItemsLessPort(p) => input.saturating_sub(port(p)),
            };
            (name.clone(), n)
        })
        .collect()
}

/// What the statistics report of the run's shape: its kernels, category tables, static
/// data, settings and processors. The engine hands this view of itself over when a run ends,
/// so that the statistics depend on the parts they read, not on the engine.
pub struct RunShape<'a> {
    /// The loaded kernels, in pipeline order.
    pub kernels: &'a [HostKernel],
    /// The category tables, CPU and GPU.
    pub tables: &'a [Vec<Category>; 2],
    /// The static data.
    pub data: &'a StaticData,
    /// The pipeline as resolved.
    pub pipeline: &'a Pipeline,
    /// CPU execution threads.
    pub cpu_threads: usize,
    /// GPU processors.
    pub gpus: &'a [Gpu],
    /// Queueing threads, as resolved.
    pub queueing_threads: usize,
    /// What the run changed because the static data is larger than the RAM cache.
    pub out_of_core: &'a schema::OutOfCoreStats,
}

/// The statistics of a run (its spill section and `cancelled` are the engine's to fill).
pub fn document(
    engine: &RunShape<'_>,
    counters: &Counters,
    kernel_state: &[(bool, u64)],
    reports: &[Option<String>],
    cache: &CacheStats,
    pool: &PoolStats,
    wall_seconds: f64,
) -> RunStats {
    let mut kernels = BTreeMap::new();
    let mut totals: BTreeMap<String, u64> = BTreeMap::new();
    for (k, kernel) in engine.kernels.iter().enumerate() {
        let c = &counters.kernels[k];
        let declared = declared_counters(kernel, c);
        for (name, n) in &declared {
            *totals.entry(name.clone()).or_default() += n;
        }
        let kind = |kind: usize| {
            let kc = &c.per_kind[kind];
            schema::KindStats {
                tasks: kc.tasks.load(Relaxed),
                items_in: kc.items_in.load(Relaxed),
                items_out: kc.items_out.load(Relaxed),
                execute_seconds: kc.nanos.load(Relaxed) as f64 * 1e-9,
                batches: batches(&kc.batches),
            }
        };
        let report = reports[k]
            .as_deref()
            .map(|r| serde_json::from_str(r).unwrap_or_else(|_| Value::String(r.to_owned())))
            .unwrap_or(Value::Null);
        let entry = schema::KernelStats {
            cpu: kind(0),
            gpu: kind(1),
            ports: kernel
                .spec
                .ports
                .iter()
                .zip(&c.ports)
                .map(|(p, n)| (p.name.clone(), n.load(Relaxed)))
                .collect(),
            counters: declared.into_iter().collect(),
            queue_filter_items: c.filtered_items.load(Relaxed),
            queue_filter_seconds: c.filter_nanos.load(Relaxed) as f64 * 1e-9,
            queue_filter_inline_items: c.inline_items.load(Relaxed),
            host_memory_bytes: kernel.spec.host_memory_bytes,
            disabled: kernel_state[k].0,
            dropped_items: kernel_state[k].1,
            report,
        };
        kernels.insert(kernel.name.clone(), entry);
    }
    let mut scheduler = BTreeMap::new();
    for kind in 0..2 {
        let table = &engine.tables[kind];
        let picks = counters.picks[kind]
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let name = table.get(i).map_or("(implicit last)", |c| c.text());
                (format!("{i:02} {name}"), n.load(Relaxed))
            })
            .collect();
        scheduler.insert(kind_name(kind).to_owned(), picks);
    }
    let data_bytes: u64 = engine.data.chunks.iter().map(|c| c.resident_bytes()).sum();
    let storage = &engine.pipeline.storage;
    RunStats {
        version: schema::STATS_VERSION,
        wall_seconds,
        cancelled: false,
        counters: totals,
        processors: schema::Processors {
            cpu_threads: engine.cpu_threads,
            gpus: engine.gpus.len(),
            gpu: engine.gpus.iter().map(gpu_stats).collect(),
            queueing_threads: engine.queueing_threads,
        },
        kernels,
        scheduler,
        cache: schema::CacheStats {
            ram_budget_bytes: cache.budget_bytes,
            hits: cache.hits,
            misses: cache.misses,
            storage_bytes_read: cache.bytes_read,
            evictions: cache.evictions,
            peak_resident_bytes: cache.peak_resident_bytes,
            load_seconds: cache.load_seconds,
            prefetches: cache.prefetches,
            prefetch_evictions: cache.prefetch_evictions,
        },
        storage: schema::StorageStats {
            // The policy reads used: `auto` resolved.
            page_cache: format!("{:?}", engine.data.options().page_cache).to_lowercase(),
            mbps: storage.mbps,
            prefetch: storage.prefetch,
            io_threads: storage.io_threads,
            prefetch_evicts_idle: storage.prefetch_evicts_idle,
            prefetch_when_dry: storage.prefetch_when_dry,
            read_ahead_when_idle: storage.read_ahead_when_idle,
            read_segments: storage.read_segments,
            read_order: serde_json::to_value(storage.read_order).unwrap_or(Value::Null),
        },
        static_data: schema::StaticDataStats {
            chunks: engine.data.chunks.len(),
            bytes: data_bytes,
            storage_bytes_read_per_data_byte: if data_bytes == 0 {
                0.0
            } else {
                cache.bytes_read as f64 / data_bytes as f64
            },
        },
        memory: schema::MemoryStats {
            bytes: engine.pipeline.memory.map(|m| m.bytes),
            limited: engine.pipeline.memory.map(|m| m.limited),
            auto_budgets: engine
                .pipeline
                .auto_budgets
                .iter()
                .map(|s| s.to_string())
                .collect(),
        },
        pool: schema::PoolStats {
            capacity_bytes: pool.capacity_bytes,
            peak_in_use_bytes: pool.peak_in_use_bytes,
            allocations: pool.allocations,
            reuses: pool.reuses,
            over_capacity_requests: pool.over_capacity_requests,
        },
        spill: schema::SpillStats::default(),
        out_of_core: engine.out_of_core.clone(),
    }
}

/// One GPU processor's counters.
fn gpu_stats(g: &crate::gpu::Gpu) -> schema::GpuStats {
    let c = &g.counters;
    let secs = |n: &std::sync::atomic::AtomicU64| n.load(Relaxed) as f64 * 1e-9;
    let vram = g.vram.lock();
    schema::GpuStats {
        index: g.index,
        adapter: g.name.clone(),
        tasks: c.tasks.load(Relaxed),
        items: c.items.load(Relaxed),
        execute_seconds: secs(&c.execute_nanos),
        upload_bytes: c.upload_bytes.load(Relaxed),
        upload_seconds: secs(&c.upload_nanos),
        chunk_uploads: c.chunk_uploads.load(Relaxed),
        chunk_upload_bytes: c.chunk_upload_bytes.load(Relaxed),
        readback_bytes: c.readback_bytes.load(Relaxed),
        readback_seconds: secs(&c.readback_nanos),
        vram_cache_peak_bytes: vram.peak_bytes,
        vram_cache_evictions: vram.evictions,
        requeued_tasks: c.requeued_tasks.load(Relaxed),
        failed: g.is_lost(),
    }
}

/// One span on a processor's or an I/O thread's track.
pub struct TraceEvent {
    track: Track,
    name: String,
    start_us: f64,
    dur_us: f64,
    task: u64,
    chunk: Option<u32>,
    items: u64,
    bytes: Option<u64>,
}

/// Whose track a span is on.
#[derive(Clone, Copy)]
enum Track {
    Processor(ProcessorId),
    /// An I/O thread's (prefetch reads), by index.
    Io(u32),
}

impl Track {
    /// The trace's thread id: CPUs from 0, GPUs from 1000, I/O threads from 2000.
    fn tid(self) -> u32 {
        match self {
            Track::Processor(p) => (p.kind as u32) * 1000 + p.index,
            Track::Io(t) => 2000 + t,
        }
    }
}

impl TraceEvent {
    /// A prefetch read of `chunk` (`bytes`) by I/O thread `thread`, from `started` until now.
    pub fn io(
        thread: u32,
        origin: &Instant,
        started: Instant,
        chunk: u32,
        bytes: u64,
    ) -> TraceEvent {
        TraceEvent {
            track: Track::Io(thread),
            name: "prefetch chunk".to_owned(),
            start_us: started.duration_since(*origin).as_secs_f64() * 1e6,
            dur_us: started.elapsed().as_secs_f64() * 1e6,
            task: 0,
            chunk: Some(chunk),
            items: 0,
            bytes: Some(bytes),
        }
    }

    /// The same span, recording `bytes` read from storage.
    pub fn with_bytes(mut self, bytes: u64) -> TraceEvent {
        self.bytes = Some(bytes);
        self
    }

    /// A span of `dur` from `start`.
    pub fn span(
        p: ProcessorId,
        name: &str,
        origin: &Instant,
        (start, dur): (Instant, std::time::Duration),
        task: u64,
        chunk: Option<u32>,
        items: u64,
    ) -> TraceEvent {
        TraceEvent {
            track: Track::Processor(p),
            name: name.to_owned(),
            start_us: start.duration_since(*origin).as_secs_f64() * 1e6,
            dur_us: dur.as_secs_f64() * 1e6,
            task,
            chunk,
            items,
            bytes: None,
        }
    }

    /// A span from `started` until now.
    pub fn new(
        p: ProcessorId,
        name: &str,
        origin: &Instant,
        started: Instant,
        task: u64,
        chunk: Option<u32>,
        items: u64,
    ) -> TraceEvent {
        let dur = started.elapsed();
        TraceEvent::span(p, name, origin, (started, dur), task, chunk, items)
    }
}

/// The Chrome trace-event document: one track (thread) per processor, and one per I/O
/// thread (`io_threads`, 0 when prefetch was off).
pub fn trace_document(
    engine: &RunShape<'_>,
    io_threads: usize,
    mut events: Vec<TraceEvent>,
) -> Value {
    events.sort_by(|a, b| a.start_us.total_cmp(&b.start_us));
    let name = |track: Track, name: String| json!({"name": "thread_name", "ph": "M", "pid": 1, "tid": track.tid(), "args": {"name": name}});
    let cpu = |index| {
        Track::Processor(ProcessorId {
            kind: ProcessorKind::Cpu,
            index,
        })
    };
    let gpu = |index| {
        Track::Processor(ProcessorId {
            kind: ProcessorKind::Gpu,
            index,
        })
    };
    let mut out: Vec<Value> = (0..engine.cpu_threads as u32)
        .map(|i| name(cpu(i), format!("cpu {i}")))
        .collect();
    out.extend(
        engine
            .gpus
            .iter()
            .map(|g| name(gpu(g.index), format!("gpu {}: {}", g.index, g.name))),
    );
    out.extend((0..io_threads as u32).map(|t| name(Track::Io(t), format!("io {t}"))));
    out.extend(events.into_iter().map(|e| {
        let cat = match e.track {
            Track::Processor(_) => "task",
            Track::Io(_) => "io",
        };
        json!({
            "name": e.name, "cat": cat, "ph": "X", "pid": 1, "tid": e.track.tid(),
            "ts": e.start_us, "dur": e.dur_us,
            "args": match e.bytes {
                Some(b) => json!({"task": e.task, "chunk": e.chunk, "bytes": b}),
                None => json!({"task": e.task, "chunk": e.chunk, "items": e.items}),
            },
        })
    }));
    json!({ "traceEvents": out, "displayTimeUnit": "ms" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batch_buckets_hold_the_powers_of_two_they_end_at() {
        assert_eq!(batch_bucket(0), 0);
        assert_eq!(batch_bucket(1), 0);
        assert_eq!(batch_bucket(2), 1);
        assert_eq!(batch_bucket(3), 2);
        assert_eq!(batch_bucket(64), 6);
        assert_eq!(batch_bucket(65), 7);
        assert_eq!(batch_bucket(1 << 23), 23);
        assert_eq!(batch_bucket((1 << 23) + 1), 24);
        assert_eq!(batch_bucket(u64::MAX), BATCH_BUCKETS - 1);
    }

    #[test]
    fn the_batch_histogram_lists_each_task_once_under_its_size() {
        let c = Counters::new(&[1], [1, 1]);
        let ms = Duration::from_millis(1);
        for items in [1, 40, 64, 65, 1 << 30] {
            c.task(0, ProcessorKind::Cpu, items, 0, ms, 0);
        }
        let rows = batches(&c.kernels[0].per_kind[0].batches);
        let summary: Vec<(Option<u64>, u64, u64)> = rows
            .iter()
            .map(|r| (r.max_items, r.tasks, r.items))
            .collect();
        assert_eq!(
            summary,
            vec![
                (Some(1), 1, 1),
                (Some(64), 2, 104),
                (Some(128), 1, 65),
                (None, 1, 1 << 30),
            ]
        );
        assert!((rows[1].execute_seconds - 0.002).abs() < 1e-9);
        assert!(batches(&c.kernels[0].per_kind[1].batches).is_empty());
    }
}
