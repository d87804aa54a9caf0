//! The data flow of the paper's Figure 2: job buffer, queueing threads, per-(kernel, chunk)
//! queues, on-demand serial scheduling, execution threads and post-filter routing.
//!
//! [`Engine::build`] loads the plugins and static data and checks the wiring; [`Engine::run`]
//! runs the pipeline to completion:
//!
//! 1. a job (items bound for one kernel) arrives in the job buffer (a channel);
//! 2. a queueing thread runs that kernel's queue filter and appends the items to the kernel's
//!    per-chunk queues (for a kernel whose filter costs nanoseconds per item, the thread that
//!    produced the items does this itself: `pipeline.queue_inline_below_ns`);
//! 3. an idle execution thread locks the engine state, builds a candidate per non-empty queue
//!    (plus a pump per unfinished source), lets [`scheduler::pick`] choose, takes up to a
//!    batch of items, and unlocks;
//! 4. it pins the queue's chunk in the cache (reading it on a miss), runs `execute`, runs the
//!    post filter per output port and sends the outputs as new jobs along the pipeline edges;
//! 5. the run ends when no job is pending, nothing executes, every queue is empty and every
//!    source is done.
//!
//! Invariant: `pending_jobs` is raised before a job is sent and lowered only after its items
//! are queued, and a task's outputs are sent before its `executing` count is lowered, so the
//! termination test never sees an empty system while work is in transit.

use crate::cache::{Cache, PrefetchRoom};
use crate::error::{Error, Result};
use crate::gpu::{ChunkArg, Gpu, GpuCount, GpuSettings};
use crate::pipeline::{OnError, Pipeline};
use crate::plugin::{self, Executed, HostKernel, OutputSink, SourceState};
use crate::pool::{Buf, Pool};
use crate::queue::Queue;
use crate::scheduler::{self, Candidate, Category, Class, ProcessorId, Tags};
use crate::static_data::StaticData;
use crate::stats::{Counters, TraceEvent};
use crossbeam_channel::{Receiver, Sender};
use outcore_kernel_api::abi::{self, DataRef, TaskDesc};
use outcore_kernel_api::{KernelSpec, ProcessorKind, DISCARD, NO_STATIC_DATA};
use parking_lot::{Condvar, Mutex};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

/// Bytes of a queue's front block from which a CPU task takes it whole, without a copy.
/// Per-task costs are microseconds, per-item costs tens of nanoseconds: a block this size
/// amortizes its task, and copying blocks together for a bigger batch would cost more.
const WHOLE_BLOCK_BYTES: usize = 256 << 10;

thread_local! {
    /// This thread's spare buffer for a job's queue-filter answers ([`Scratch`]).
    static QUEUE_IDS: Cell<Vec<u32>> = const { Cell::new(Vec::new()) };
    /// This thread's spare buffer for a task's post-filter destinations.
    static DESTINATIONS: Cell<Vec<u32>> = const { Cell::new(Vec::new()) };
}

/// Zeroed `u32`s taken from a thread's spare buffer and given back to it on drop. The
/// per-job id and destination arrays reach megabytes, which the allocator maps fresh (see
/// `main.rs`) and the system zeroes page by page on every job; a kept buffer is only cleared.
struct Scratch {
    key: &'static std::thread::LocalKey<Cell<Vec<u32>>>,
    buf: Vec<u32>,
}

impl Scratch {
    fn zeroed(key: &'static std::thread::LocalKey<Cell<Vec<u32>>>, len: usize) -> Scratch {
        let mut buf = key.take();
        buf.clear();
        buf.resize(len, 0);
        Scratch { key, buf }
    }
}

impl std::ops::Deref for Scratch {
    type Target = [u32];
    fn deref(&self) -> &[u32] {
        &self.buf
    }
}

impl std::ops::DerefMut for Scratch {
    fn deref_mut(&mut self) -> &mut [u32] {
        &mut self.buf
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        self.key.set(std::mem::take(&mut self.buf));
    }
}

/// The fewest bytes a queue must have behind its front block to be spilled while the
/// transient pool is within its capacity ([`spill_floor`]). Spilling any queue gave a
/// scene larger than the RAM limit batches whose items came back in many small reads, each
/// behind the chunk reads: its execution threads waited far longer for them than with this
/// floor, for about as many bytes spilled (docs/benchmarks.md, "Settings chosen by
/// measurement").
const SPILL_MIN_BYTES: usize = 256 << 10;

/// The fewest bytes behind its front block that make a queue worth spilling, with `in_use`
/// bytes of the transient pool's `capacity` taken: [`SPILL_MIN_BYTES`], or any when the
/// pool is over its capacity (RAM's bound comes first). Late in a run most queues are
/// small, and their blocks would come back as many small reads, each waiting behind the
/// chunk reads for the disk.
fn spill_floor(in_use: u64, capacity: u64) -> usize {
    if in_use > capacity {
        1
    } else {
        SPILL_MIN_BYTES
    }
}

/// Of `(spillable bytes, kernel, chunk)` per queue, the one to spill: the most bytes, at
/// least `floor`.
fn spill_victim(
    queues: impl Iterator<Item = (usize, usize, u32)>,
    floor: usize,
) -> Option<(usize, usize, u32)> {
    queues.max().filter(|q| q.0 >= floor)
}

/// What the prefetch channel carries to stop an I/O thread (no chunk has this id: it is
/// [`NO_STATIC_DATA`]).
const STOP_IO: u32 = NO_STATIC_DATA;

/// Items a kernel's queue filter runs on the queueing threads before its cost per item
/// decides whether outputs bound for it are queued inline ([`Shared::queue_inline`]).
const INLINE_AFTER_ITEMS: u64 = 4096;

/// A pipeline ready to run: plugins loaded and initialised, static data opened, edges resolved.
pub struct Engine {
    pub(crate) pipeline: Pipeline,
    pub(crate) kernels: Vec<HostKernel>,
    /// `routes[kernel][port]` = destination kernel indices.
    pub(crate) routes: Vec<Vec<Vec<usize>>>,
    pub(crate) data: Arc<StaticData>,
    pub(crate) tables: [Vec<Category>; 2],
    /// `tables`, indexed for the scheduler's pick.
    indexes: [scheduler::CategoryIndex; 2],
    pub(crate) cpu_threads: usize,
    /// GPU processors, one per opened adapter.
    pub(crate) gpus: Vec<Gpu>,
    pub(crate) progress: Arc<Progress>,
    pub(crate) cancel: Arc<std::sync::atomic::AtomicBool>,
}

/// Progress reported by the kernels (see `Outputs::progress`), readable while a run goes on.
pub struct Progress {
    done: Vec<std::sync::atomic::AtomicU64>,
    total: Vec<std::sync::atomic::AtomicU64>,
}

impl Progress {
    fn new(kernels: usize) -> Progress {
        let zeros = || {
            (0..kernels)
                .map(|_| std::sync::atomic::AtomicU64::new(0))
                .collect()
        };
        Progress {
            done: zeros(),
            total: zeros(),
        }
    }

    fn report(&self, kernel: usize, done: u64, total: u64) {
        use std::sync::atomic::Ordering::Relaxed;
        self.total[kernel].store(total, Relaxed);
        self.done[kernel].fetch_max(done, Relaxed);
    }

    /// `(done, total)` of kernel `kernel`; total 0 means it reported nothing yet.
    pub fn get(&self, kernel: usize) -> (u64, u64) {
        use std::sync::atomic::Ordering::Relaxed;
        (
            self.done[kernel].load(Relaxed),
            self.total[kernel].load(Relaxed),
        )
    }
}

/// What a finished run produced.
pub struct RunReport {
    /// The run's statistics (`--stats` writes them as JSON).
    pub stats: outcore_stats::RunStats,
    /// The Chrome trace-event document (`--trace`), when tracing was on.
    pub trace: Option<serde_json::Value>,
    /// True when the run was cancelled (see [`Engine::canceller`]) before it finished.
    pub cancelled: bool,
    /// What the kernels' `finish` handed back (an image, a table), by name.
    pub results: std::collections::BTreeMap<String, Vec<u8>>,
}

/// Options of one run.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    /// Record a trace event per task.
    pub trace: bool,
}

impl Engine {
    /// Loads everything a pipeline names and checks that it fits together.
    pub fn build(pipeline: Pipeline) -> Result<Engine> {
        let file = pipeline.source_path.clone();
        let data = match pipeline.static_data_dir() {
            Some(dir) => {
                let data = StaticData::open(&dir)?;
                let bytes: u64 = data.chunks.iter().map(|c| c.resident_bytes()).sum();
                let options = crate::static_data::StorageOptions {
                    page_cache: (pipeline.storage.page_cache)
                        .resolve(bytes, pipeline.cache.ram_bytes),
                    mbps: pipeline.storage.mbps,
                    read_segments: pipeline.storage.read_segments,
                };
                data.with_options(options)
            }
            None => StaticData::empty(),
        };
        let mut kernels = Vec::with_capacity(pipeline.kernels.len());
        let parameters = serde_json::Value::Object(pipeline.parameters.clone()).to_string();
        for entry in &pipeline.kernels {
            let path = plugin::resolve(&pipeline, &entry.plugin)?;
            let config = entry.config.to_string();
            kernels.push(HostKernel::load(
                &entry.name,
                &path,
                &config,
                &data.application_json,
                &parameters,
            )?);
        }
        log_auto_budgets(&pipeline);
        let data_bytes = data.chunks.iter().map(|c| c.resident_bytes()).sum();
        warn_of_memory_limit(&pipeline, data_bytes, &kernels);
        let mut routes: Vec<Vec<Vec<usize>>> = kernels
            .iter()
            .map(|k| vec![Vec::new(); k.spec.ports.len()])
            .collect();
        let mut wired: Vec<Vec<bool>> = kernels
            .iter()
            .map(|k| vec![false; k.spec.ports.len()])
            .collect();
        for (i, edge) in pipeline.edges.iter().enumerate() {
            let (kname, pname) = edge.from.split_once('.').expect("validated");
            let k = pipeline.kernel_index(kname).expect("validated");
            let Some(port) = kernels[k].port_index(pname) else {
                let ports: Vec<&str> = kernels[k]
                    .spec
                    .ports
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect();
                return Err(Error::pipeline(
                    &file,
                    &format!("edges[{i}].from"),
                    format!("kernel {kname:?} has no port {pname:?}; its ports are {ports:?}"),
                ));
            };
            let size = kernels[k].spec.ports[port].item_size;
            for (t, target) in edge.to.as_slice().iter().enumerate() {
                let d = pipeline.kernel_index(target).expect("validated");
                let want = kernels[d].spec.input_item_size;
                if want != size {
                    return Err(Error::pipeline(
                        &file,
                        &format!("edges[{i}].to[{t}]"),
                        format!("port {:?} carries {size}-byte items but kernel {target:?} takes {want}-byte items", edge.from),
                    ));
                }
                routes[k][port].push(d);
            }
            wired[k][port] = true;
        }
        for (k, kernel) in kernels.iter().enumerate() {
            for (port, done) in wired[k].iter().enumerate() {
                if !done {
                    return Err(Error::pipeline(
                        &file,
                        "edges",
                        format!(
                            "port \"{}.{}\" is not wired; add an edge from it (\"to\": [] drops its outputs)",
                            kernel.name, kernel.spec.ports[port].name
                        ),
                    ));
                }
            }
        }
        for (k, (kernel, entry)) in kernels.iter_mut().zip(&pipeline.kernels).enumerate() {
            let Some(only) = entry.processors else {
                continue;
            };
            let p = &mut kernel.spec.processors;
            let kind = match only {
                crate::pipeline::KernelProcessors::Cpu => {
                    p.gpu = false;
                    (!p.cpu).then_some("CPU")
                }
                crate::pipeline::KernelProcessors::Gpu => {
                    p.cpu = false;
                    (!p.gpu).then_some("GPU")
                }
                crate::pipeline::KernelProcessors::Both => None,
            };
            if let Some(kind) = kind {
                return Err(Error::pipeline(
                    &file,
                    &format!("kernels[{k}].processors"),
                    format!("kernel {:?} has no {kind} implementation", kernel.name),
                ));
            }
        }
        let settings = GpuSettings {
            count: match pipeline.processors.gpus {
                crate::pipeline::Gpus::Auto => GpuCount::Auto,
                crate::pipeline::Gpus::Count(n) => GpuCount::Exactly(n),
            },
            cache_bytes: pipeline.cache.vram_bytes_per_gpu,
            transient_bytes: pipeline.pools.gpu_transient_bytes,
            scratch_bytes: pipeline.pools.gpu_scratch_bytes,
            fault_after_tasks: pipeline.processors.gpu_fault_after_tasks,
        };
        let specs: Vec<(&str, &outcore_kernel_api::KernelSpec)> =
            kernels.iter().map(|k| (k.name.as_str(), &k.spec)).collect();
        let gpus = crate::gpu::open(&settings, &specs)
            .map_err(|m| Error::pipeline(&file, "processors.gpus", m))?;
        for (k, kernel) in kernels.iter().enumerate() {
            if !kernel.spec.processors.cpu && gpus.is_empty() {
                return Err(Error::pipeline(
                    &file,
                    &format!("kernels[{k}]"),
                    format!(
                        "kernel {:?} has no CPU implementation and no GPU processor is open",
                        kernel.name
                    ),
                ));
            }
        }
        if !kernels.iter().any(|k| k.spec.source) {
            let names: Vec<&str> = kernels.iter().map(|k| k.name.as_str()).collect();
            return Err(Error::pipeline(
                &file,
                "kernels",
                format!("the graph has no source: none of {names:?} declares itself a source"),
            ));
        }
        let parse = |t: &[String]| {
            t.iter()
                .map(|c| Category::parse(c).expect("validated"))
                .collect()
        };
        let tables: [Vec<Category>; 2] = [
            parse(&pipeline.scheduler.cpu),
            parse(&pipeline.scheduler.gpu),
        ];
        let indexes = tables.each_ref().map(|t| scheduler::CategoryIndex::new(t));
        let n_kernels = kernels.len();
        let cpu_threads = match pipeline.processors.cpu_threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        Ok(Engine {
            pipeline,
            kernels,
            routes,
            data: Arc::new(data),
            tables,
            indexes,
            cpu_threads,
            gpus,
            progress: Arc::new(Progress::new(n_kernels)),
            cancel: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        })
    }

    /// A flag that, once set (from any thread, a signal handler's included), makes
    /// [`Engine::run`] start no new task, let the executing ones finish, call every kernel's
    /// `finish` and return a report marked `cancelled`. Work still queued is abandoned.
    pub fn canceller(&self) -> Arc<std::sync::atomic::AtomicBool> {
        self.cancel.clone()
    }

    /// The progress board the kernels report to; poll it from another thread during [`Engine::run`].
    pub fn progress(&self) -> Arc<Progress> {
        self.progress.clone()
    }

    /// The `plugin` value of the kernel called `name`.
    pub fn plugin_of(&self, name: &str) -> Option<&str> {
        self.pipeline
            .kernels
            .iter()
            .find(|k| k.name == name)
            .map(|k| k.plugin.as_str())
    }

    /// Names of the kernels, in pipeline order.
    pub fn kernel_names(&self) -> Vec<&str> {
        self.kernels.iter().map(|k| k.name.as_str()).collect()
    }

    /// Threads that run queue filters: `queueing_threads`, or with 0 one per execution
    /// thread. One thread for two CPU threads fell behind on the path tracer: its job buffer
    /// held a backlog of jobs, so the scheduler chose chunk reads for the small part of the
    /// work it could see, and a run read far more bytes (docs/benchmarks.md, "Settings
    /// chosen by measurement").
    pub fn queueing_threads(&self) -> usize {
        match self.pipeline.queueing_threads {
            0 => (self.cpu_threads + self.gpus.len()).max(1),
            n => n,
        }
    }

    /// Runs the pipeline to completion.
    pub fn run(&self, options: RunOptions) -> Result<RunReport> {
        let cache = Cache::new(self.data.clone(), self.pipeline.cache.ram_bytes)?;
        let pools = &self.pipeline.pools;
        let pool = Pool::new(pools.transient_bytes);
        let (tx, rx) = crossbeam_channel::unbounded::<Job>();
        let (prefetch_tx, prefetch_rx) = crossbeam_channel::unbounded::<u32>();
        let prefetch = self.pipeline.storage.prefetch && !self.data.chunks.is_empty();
        let shared = Shared {
            backlog: rx.clone(),
            prefetch: prefetch.then_some(prefetch_tx),
            engine: self,
            cache,
            pool,
            state: Mutex::new(State::new(self)),
            work: Condvar::new(),
            counters: Counters::new(
                &self
                    .kernels
                    .iter()
                    .map(|k| k.spec.ports.len())
                    .collect::<Vec<_>>(),
                self.tables.each_ref().map(|t| t.len() + 1),
            ),
            trace: options.trace.then(|| Mutex::new(Vec::new())),
            start: Instant::now(),
        };
        for gpu in &self.gpus {
            gpu.vram.lock().clear();
        }
        tracing::info!(
            kernels = ?self.kernel_names(),
            cpu_threads = self.cpu_threads,
            gpus = self.gpus.len(),
            queueing_threads = self.queueing_threads(),
            chunks = self.data.chunks.len(),
            ram_cache_bytes = self.pipeline.cache.ram_bytes,
            "run starting"
        );
        std::thread::scope(|scope| {
            for q in 0..self.queueing_threads() {
                let rx = rx.clone();
                let shared = &shared;
                std::thread::Builder::new()
                    .name(format!("queueing-{q}"))
                    .spawn_scoped(scope, move || shared.queueing_thread(rx))
                    .expect("spawn queueing thread");
            }
            drop(rx);
            if prefetch {
                for t in 0..self.pipeline.storage.io_threads {
                    let rx = prefetch_rx.clone();
                    let shared = &shared;
                    std::thread::Builder::new()
                        .name(format!("io-{t}"))
                        .spawn_scoped(scope, move || shared.io_thread(t as u32, rx))
                        .expect("spawn I/O thread");
                }
            }
            drop(prefetch_rx);
            let cpus = (0..self.cpu_threads as u32).map(|index| ProcessorId {
                kind: ProcessorKind::Cpu,
                index,
            });
            let gpus = self.gpus.iter().map(|g| ProcessorId {
                kind: ProcessorKind::Gpu,
                index: g.index,
            });
            let executors: Vec<_> = cpus
                .chain(gpus)
                .map(|p| {
                    let tx = tx.clone();
                    let shared = &shared;
                    let name = match p.kind {
                        ProcessorKind::Cpu => format!("cpu-{}", p.index),
                        ProcessorKind::Gpu => format!("gpu-{}", p.index),
                    };
                    std::thread::Builder::new()
                        .name(name)
                        .spawn_scoped(scope, move || shared.execution_thread(p, tx))
                        .expect("spawn execution thread")
                })
                .collect();
            drop(tx);
            // Once every execution thread has ended, nothing can ask for a read: the I/O
            // threads finish the reads already asked for, then stop.
            let ended: Vec<_> = executors.into_iter().map(|h| h.join()).collect();
            if let Some(tx) = &shared.prefetch {
                for _ in 0..self.pipeline.storage.io_threads {
                    let _ = tx.send(STOP_IO);
                }
            }
            for outcome in ended {
                if let Err(panic) = outcome {
                    std::panic::resume_unwind(panic);
                }
            }
        });
        let wall = shared.start.elapsed().as_secs_f64();
        let state = shared.state.into_inner();
        if let Some(err) = state.failure {
            return Err(err);
        }
        let mut reports = Vec::new();
        let mut results = std::collections::BTreeMap::new();
        for k in &self.kernels {
            let finished = k.finish().map_err(|m| Error::Kernel {
                kernel: k.name.clone(),
                during: "finish".into(),
                message: m,
            })?;
            for (name, bytes) in finished.results {
                if results.insert(name.clone(), bytes).is_some() {
                    return Err(Error::Kernel {
                        kernel: k.name.clone(),
                        during: "finish".into(),
                        message: format!("another kernel already gave a result called {name:?}"),
                    });
                }
            }
            reports.push(finished.report);
        }
        let stats = crate::stats::document(
            self,
            &shared.counters,
            &state
                .kernels
                .iter()
                .map(|k| (k.disabled, k.dropped_items))
                .collect::<Vec<_>>(),
            &reports,
            &shared.cache.stats(),
            &shared.pool.stats(),
            wall,
        );
        let mut stats = stats;
        stats.cancelled = state.cancelled;
        let (written, read, taken, peak, calls, wait) =
            state.spill.as_ref().map_or((0, 0, 0, 0, 0, 0.0), |f| {
                let wait = f.read_wait.as_secs_f64();
                (
                    f.written,
                    f.read,
                    f.taken_while_writing,
                    f.peak,
                    f.read_calls,
                    wait,
                )
            });
        stats.spill = outcore_stats::SpillStats {
            threshold_bytes: self.pipeline.pools.spill_above_bytes,
            bytes_written: written,
            bytes_read: read,
            bytes_taken_while_writing: taken,
            peak_file_bytes: peak,
            read_calls: calls,
            read_wait_seconds: wait,
        };
        let io_threads = if prefetch {
            self.pipeline.storage.io_threads
        } else {
            0
        };
        let trace = shared
            .trace
            .map(|t| crate::stats::trace_document(self, io_threads, t.into_inner()));
        tracing::info!(wall_seconds = wall, "run finished");
        Ok(RunReport {
            stats,
            trace,
            cancelled: state.cancelled,
            results,
        })
    }
}

/// The RAM a run sets aside, named: as much of the RAM cache as `data_bytes` of static data
/// can fill, the transient pool, the spill window, and what each kernel declares it holds.
fn memory_budgets(
    pipeline: &Pipeline,
    data_bytes: u64,
    kernels: &[HostKernel],
) -> Vec<crate::memory_limit::Budget> {
    use crate::memory_limit::Budget;
    let mut budgets = vec![
        Budget {
            what: "the RAM cache".into(),
            bytes: pipeline.cache.ram_bytes.min(data_bytes),
        },
        Budget {
            what: "the transient pool".into(),
            bytes: pipeline.pools.transient_bytes,
        },
        Budget {
            what: "the spill window".into(),
            bytes: pipeline.pools.spill_above_bytes,
        },
    ];
    budgets.extend(kernels.iter().map(|k| Budget {
        what: format!("kernel {}'s own memory", k.name),
        bytes: k.spec.host_memory_bytes,
    }));
    budgets
}

/// Says what the budgets left to `"auto"` came to, and from what memory.
fn log_auto_budgets(pipeline: &Pipeline) {
    for &name in &pipeline.auto_budgets {
        let bytes = match name {
            "cache.ram_bytes" => pipeline.cache.ram_bytes,
            _ => pipeline.pools.transient_bytes,
        };
        match pipeline.memory {
            Some(m) => tracing::info!("{name} = auto: {} MiB, for {}", bytes >> 20, m.describe()),
            None => tracing::info!(
                "{name} = auto: {} MiB (the machine's memory is unknown)",
                bytes >> 20
            ),
        }
    }
}

/// Warns when the RAM the run budgets for ([`memory_budgets`]) comes near the process's
/// memory limit, past which the kernel would kill the run without a message.
fn warn_of_memory_limit(pipeline: &Pipeline, data_bytes: u64, kernels: &[HostKernel]) {
    let Some(limit) = crate::memory_limit::memory_limit() else {
        return;
    };
    let budgets = memory_budgets(pipeline, data_bytes, kernels);
    if let Some(warning) = crate::memory_limit::budget_warning(&budgets, limit) {
        tracing::warn!("{}: {warning}", pipeline.source_path.display());
    }
}

/// A queue on a chunk that is not in RAM, as [`Shared::schedule`] found it.
struct AbsentQueue {
    /// Read order, ascending: large batches first, by most queued items, then small batches
    /// by their place in the sweep ([`AbsentQueue::order`]). One integer, where a `(bool,
    /// u64)` pair made the scan for the first minimum stall on its stack copies, which showed
    /// in the pick's time on a scene of many chunks.
    key: u128,
    chunk: u32,
    /// A small batch whose kernel still has a batch's worth of items coming: not read ahead
    /// for yet.
    wait: bool,
}

impl AbsentQueue {
    /// The read-order key of a queue: `small` (below its kernel's efficient batch) after
    /// every large one, each ordered by `rank` ascending.
    fn order(small: bool, rank: u64) -> u128 {
        u128::from(small) << 64 | u128::from(rank)
    }
}

/// Queued blocks taken out of RAM under the lock, to be written to the spill file without
/// it.
struct SpillWrites {
    io: crate::spill::SpillIo,
    blocks: Vec<SpillWrite>,
}

/// A block of kernel `kernel`'s queue for `chunk`, to be written at `offset`; the queue holds
/// the other reference to `data` until the write is recorded.
struct SpillWrite {
    kernel: usize,
    chunk: u32,
    offset: u64,
    data: Arc<Buf>,
}

/// Items bound for one kernel.
struct Job {
    kernel: usize,
    data: Buf,
}

struct KernelState {
    queues: BTreeMap<u32, Queue>,
    /// Items bound for this kernel that are in the job buffer, not yet queue-filtered (a job
    /// holds at least one).
    incoming_items: u64,
    queued: u64,
    running: usize,
    disabled: bool,
    dropped_items: u64,
    source: SourceState,
}

struct State {
    kernels: Vec<KernelState>,
    /// Where queued blocks go past `pools.spill_above_bytes` (created on first use).
    spill: Option<crate::spill::SpillFile>,
    /// Bytes of queued blocks being written to the spill file, still in the pool until then.
    spill_writing: u64,
    /// GPU processors that failed and take no more tasks.
    retired_gpus: Vec<u32>,
    pending_jobs: usize,
    executing: usize,
    failure: Option<Error>,
    done: bool,
    /// The run stopped early because [`Engine::cancel`] was set.
    cancelled: bool,
    next_task: u64,
    /// Where the read sweep is (`storage.read_order = "sweep"`).
    sweep: scheduler::Sweep,
}

impl State {
    fn new(engine: &Engine) -> State {
        let kernels = engine
            .kernels
            .iter()
            .map(|k| KernelState {
                queues: BTreeMap::new(),
                incoming_items: 0,
                queued: 0,
                running: 0,
                disabled: false,
                dropped_items: 0,
                source: if k.spec.source {
                    SourceState::More
                } else {
                    SourceState::Done
                },
            })
            .collect();
        State {
            kernels,
            spill: None,
            spill_writing: 0,
            retired_gpus: Vec::new(),
            pending_jobs: 0,
            executing: 0,
            failure: None,
            done: false,
            cancelled: false,
            next_task: 0,
            sweep: Default::default(),
        }
    }

    fn stopped(&self) -> bool {
        self.done || self.failure.is_some()
    }

    fn quiescent(&self) -> bool {
        self.pending_jobs == 0
            && self.executing == 0
            && self
                .kernels
                .iter()
                .all(|k| k.disabled || (k.queued == 0 && k.source == SourceState::Done))
    }
}

/// A task taken from a queue.
struct Task {
    id: u64,
    kernel: usize,
    chunk: Option<u32>,
    pump: bool,
    /// A pump issued while nothing else was in flight. If no other task starts before it
    /// ends, it saw the whole pipeline idle, so a waiting answer with no output means the
    /// source can never be fed.
    quiet_pump: bool,
    items: Option<Buf>,
    /// Spilled ranges of `items` still to be read back (outside the lock, before it runs).
    spilled: Option<(crate::spill::SpillIo, Vec<crate::spill::PendingRead>)>,
    count: u64,
    category: usize,
}

struct Shared<'e> {
    engine: &'e Engine,
    cache: Cache,
    pool: Pool,
    state: Mutex<State>,
    work: Condvar,
    counters: Counters,
    trace: Option<Mutex<Vec<TraceEvent>>>,
    start: Instant,
    /// Where the scheduler sends chunks to read ahead (`storage.prefetch`).
    prefetch: Option<Sender<u32>>,
    /// The job buffer's receiving end, for execution threads that help drain it.
    backlog: Receiver<Job>,
}

/// The host side of a task's output ports.
struct PortBuffers<'a> {
    pool: &'a Pool,
    sizes: Vec<usize>,
    bufs: Vec<Option<Buf>>,
    /// Per port: items of the latest reservation that may still be given back.
    reserved: Vec<usize>,
    size_hint: usize,
}

impl<'a> PortBuffers<'a> {
    fn new(pool: &'a Pool, spec: &KernelSpec, bufs: Vec<Option<Buf>>, size_hint: usize) -> Self {
        PortBuffers {
            pool,
            sizes: spec.ports.iter().map(|p| p.item_size as usize).collect(),
            bufs,
            reserved: vec![0; spec.ports.len()],
            size_hint,
        }
    }
}

impl OutputSink for PortBuffers<'_> {
    fn reserve(&mut self, port: usize, count: usize) -> Option<&mut [u8]> {
        let size = *self.sizes.get(port)?;
        let buf = self.bufs[port]
            .get_or_insert_with(|| self.pool.get((count * size).max(self.size_hint * size)));
        self.reserved[port] = count;
        Some(buf.extend_uninit(count * size))
    }

    fn unreserve(&mut self, port: usize, count: usize) -> bool {
        let (Some(&size), Some(reserved)) = (self.sizes.get(port), self.reserved.get_mut(port))
        else {
            return false;
        };
        if count > *reserved {
            return false;
        }
        *reserved -= count;
        if let Some(buf) = &mut self.bufs[port] {
            buf.truncate(buf.len() - count * size);
        }
        true
    }
}

impl Shared<'_> {
    fn queueing_thread(&self, rx: Receiver<Job>) {
        for job in rx {
            self.queue_job(job, false);
        }
    }

    /// Queue-filters a job and appends its items to their queues; `inline` when the thread
    /// that produced it does this (for the stats).
    fn queue_job(&self, job: Job, inline: bool) {
        let kernel = &self.engine.kernels[job.kernel];
        let size = kernel.spec.input_item_size as usize;
        let count = job.data.len() / size;
        let skip = {
            let mut s = self.state.lock();
            let ks = &mut s.kernels[job.kernel];
            if ks.disabled {
                ks.dropped_items += count as u64;
            }
            ks.disabled || s.failure.is_some()
        };
        if skip {
            self.job_done(job.kernel, count as u64, |_| {});
            return;
        }
        let mut ids = Scratch::zeroed(&QUEUE_IDS, count);
        let started = Instant::now();
        let filtered = kernel.queue_filter(job.data.as_slice(), &mut ids);
        self.counters
            .queue_filter(job.kernel, count as u64, started.elapsed(), inline);
        if let Err(m) = filtered {
            self.kernel_failed(job.kernel, "queue filter".into(), m);
            self.job_done(job.kernel, count as u64, |_| {});
            return;
        }
        let chunks = self.cache.chunk_count();
        if let Some(bad) = ids
            .iter()
            .find(|&&c| c != NO_STATIC_DATA && c as usize >= chunks)
        {
            self.kernel_failed(
                job.kernel,
                "queue filter".into(),
                format!("returned chunk id {bad}, but the static data has {chunks} chunks"),
            );
            self.job_done(job.kernel, count as u64, |_| {});
            return;
        }
        let buckets = self.bucket(job.data, &ids, size);
        let mut spilled = None;
        self.job_done(job.kernel, count as u64, |s| {
            let ks = &mut s.kernels[job.kernel];
            let mut chunks = Vec::with_capacity(buckets.len());
            for (chunk, buf) in buckets {
                let n = (buf.len() / size) as u64;
                ks.queues.entry(chunk).or_default().push(buf, n);
                ks.queued += n;
                chunks.push(chunk);
            }
            for chunk in chunks {
                self.update_pending(s, chunk);
            }
            spilled = self.spill_if_needed(s);
        });
        if let Some(writes) = spilled {
            self.write_spilled(writes);
        }
    }

    /// Tells the cache how many queued items, over all kernels, need `chunk`.
    fn update_pending(&self, s: &State, chunk: u32) {
        if chunk == NO_STATIC_DATA {
            return;
        }
        let items = s
            .kernels
            .iter()
            .filter_map(|k| k.queues.get(&chunk))
            .map(|q| q.items)
            .sum();
        self.cache.set_pending(chunk, items);
    }

    /// Past `pools.spill_above_bytes` of transient data in RAM, starts moving queued blocks
    /// to the spill file, largest queues first, until under it (or nothing more can move):
    /// only queues with at least [`SPILL_MIN_BYTES`] behind their front block, unless the
    /// pool is over its capacity. The blocks are returned for the caller to write once it
    /// has released the lock ([`Shared::write_spilled`]); blocks already on their way do not
    /// count as in RAM.
    fn spill_if_needed(&self, s: &mut State) -> Option<SpillWrites> {
        let limit = self.engine.pipeline.pools.spill_above_bytes;
        if limit == 0 || s.failure.is_some() {
            return None;
        }
        let mut blocks = Vec::new();
        while self.pool.in_use().saturating_sub(s.spill_writing) > limit {
            let queues = s.kernels.iter().enumerate().flat_map(|(k, ks)| {
                ks.queues
                    .iter()
                    .map(move |(&c, q)| (q.spillable_bytes(), k, c))
            });
            let floor = spill_floor(self.pool.in_use(), self.pool.capacity());
            let Some((bytes, kernel, chunk)) = spill_victim(queues, floor) else {
                break;
            };
            if s.spill.is_none() {
                let dir = self.engine.pipeline.spill_dir();
                match crate::spill::SpillFile::create(&dir, limit) {
                    Ok(f) => s.spill = Some(f),
                    Err(e) => {
                        s.failure.get_or_insert(e);
                        break;
                    }
                }
            }
            let file = s.spill.as_mut().expect("created above");
            let q = s.kernels[kernel]
                .queues
                .get_mut(&chunk)
                .expect("queue found above");
            let writes = q.spill(file);
            if writes.is_empty() {
                tracing::debug!("queue of {bytes} bytes has only its front block in RAM");
                break;
            }
            for (offset, data) in writes {
                s.spill_writing += data.len() as u64;
                blocks.push(SpillWrite {
                    kernel,
                    chunk,
                    offset,
                    data,
                });
            }
        }
        if blocks.is_empty() {
            return None;
        }
        let io = s
            .spill
            .as_ref()
            .expect("spilled blocks imply a spill file")
            .io();
        Some(SpillWrites { io, blocks })
    }

    /// Writes blocks [`Shared::spill_if_needed`] took out of RAM, without the lock; then,
    /// under it, records them written, which frees their memory; then, without it again,
    /// waits for the oldest writes past the spill window to reach the disk.
    fn write_spilled(&self, writes: SpillWrites) {
        let results: Vec<Result<()>> = writes
            .blocks
            .iter()
            .map(|b| writes.io.write(b.data.as_slice(), b.offset))
            .collect();
        let settle = {
            let mut s = self.state.lock();
            let mut settle = Vec::new();
            for (b, result) in writes.blocks.iter().zip(results) {
                let len = b.data.len() as u64;
                s.spill_writing -= len;
                if let Err(e) = result {
                    // The block stays in memory, where its items are still taken from.
                    s.failure.get_or_insert(e);
                    self.work.notify_all();
                    continue;
                }
                let taken = s.kernels[b.kernel]
                    .queues
                    .get_mut(&b.chunk)
                    .and_then(|q| q.wrote(b.offset));
                let file = s.spill.as_mut().expect("spilled blocks imply a spill file");
                settle.extend(file.wrote(b.offset, len));
                file.discard(taken.map_or(len, |t| t as u64));
            }
            settle
        };
        let io = writes.io.clone();
        drop(writes);
        io.settle(&settle);
    }

    /// Splits a job's items by chunk id, moving the buffer whole when they all agree.
    fn bucket(&self, data: Buf, ids: &[u32], size: usize) -> Vec<(u32, Buf)> {
        let Some(&first) = ids.first() else {
            return Vec::new();
        };
        if ids.iter().all(|&c| c == first) {
            return vec![(first, data)];
        }
        let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
        for &c in ids {
            *counts.entry(c).or_default() += 1;
        }
        let mut out: BTreeMap<u32, Buf> = counts
            .iter()
            .map(|(&c, &n)| (c, self.pool.get(n * size)))
            .collect();
        for (item, &c) in data.as_slice().chunks_exact(size).zip(ids) {
            out.get_mut(&c).expect("counted").extend_from_slice(item);
        }
        out.into_iter().collect()
    }

    /// Finishes a job of `items` items for kernel `k` under the state lock: applies `f`,
    /// lowers the pending counts, wakes workers.
    fn job_done(&self, k: usize, items: u64, f: impl FnOnce(&mut State)) {
        let mut s = self.state.lock();
        f(&mut s);
        s.pending_jobs -= 1;
        s.kernels[k].incoming_items -= items;
        self.settle(&mut s);
    }

    /// Marks the run done if it is quiescent, and wakes every waiting thread.
    fn settle(&self, s: &mut State) {
        if !s.done && s.quiescent() {
            s.done = true;
        }
        self.work.notify_all();
    }

    /// I/O thread `t`: reads the chunks the scheduler asks to prefetch until it is told to
    /// stop ([`STOP_IO`], sent once every execution thread has ended).
    fn io_thread(&self, t: u32, rx: Receiver<u32>) {
        let mut events = Vec::new();
        for chunk in rx.iter().take_while(|&c| c != STOP_IO) {
            let started = Instant::now();
            let read = self.cache.finish_prefetch(chunk);
            if let (Some(bytes), true) = (read, self.trace.is_some()) {
                events.push(TraceEvent::io(t, &self.start, started, chunk, bytes));
            }
            // The chunk's queues may now be runnable (`S&C`): wake the processors waiting
            // for work. Taking the lock first means a processor that found nothing before
            // the read finished is already waiting, so it is woken.
            drop(self.state.lock());
            self.work.notify_all();
        }
        if let Some(trace) = &self.trace {
            trace.lock().extend(events);
        }
    }

    /// The scheduler's reads ahead of need, for a processor that found `candidates`, with
    /// `absent` the absent chunks that queued items need (by [`Shared::schedule`]'s keys).
    ///
    /// Normally one: the best absent chunk, into free room (or as
    /// `storage.prefetch_evicts_idle` and `storage.prefetch_when_dry` allow). With
    /// `storage.read_ahead_when_idle` and nothing for the processor in RAM, the best absent
    /// chunks up to `storage.io_threads` reads in flight, each into free room or room made by
    /// evicting chunks no queued item needs; their candidates are then tagged T, so the
    /// processor waits for a read in flight rather than starting one of its own. Where no
    /// such room is, the processor reads as it would without the option: evicting a chunk
    /// that queued work still needs is left to one read at a time.
    fn read_ahead(&self, s: &mut State, candidates: &mut [Candidate], absent: &mut [AbsentQueue]) {
        let storage = &self.engine.pipeline.storage;
        let idle = storage.read_ahead_when_idle
            && !candidates.iter().any(|c| c.tags.c || c.tags.n || c.tags.g);
        if idle {
            let mut slots = storage
                .io_threads
                .saturating_sub(self.cache.prefetching() as usize);
            // Several kernels may queue for one chunk: it is read once.
            absent.sort_unstable_by_key(|a| (a.key, a.chunk));
            for a in absent.iter().filter(|a| !a.wait) {
                let chunk = a.chunk;
                if slots == 0 {
                    break;
                }
                if self.prefetch(chunk, PrefetchRoom::Idle) {
                    slots -= 1;
                    s.sweep.visit(chunk);
                    for c in candidates.iter_mut().filter(|c| c.chunk == Some(chunk)) {
                        c.tags.t = true;
                    }
                }
            }
            return;
        }
        // The first best, as the scan met them.
        let Some(chunk) = absent.iter().min_by_key(|a| a.key).map(|a| a.chunk) else {
            return;
        };
        let dry = storage.prefetch_when_dry
            && self.cache.prefetching() == 0
            && !candidates
                .iter()
                .any(|c| c.tags.class == Class::P && (c.tags.c || c.tags.n || c.tags.t));
        let room = if dry {
            PrefetchRoom::LighterChunks
        } else if storage.prefetch_evicts_idle {
            PrefetchRoom::Idle
        } else {
            PrefetchRoom::Free
        };
        if self.prefetch(chunk, room) {
            s.sweep.visit(chunk);
        }
    }

    /// Starts reading `chunk` ahead of need, if prefetch is on and the cache can make `room`
    /// for it ([`PrefetchRoom`]); true when the read started.
    fn prefetch(&self, chunk: u32, room: PrefetchRoom) -> bool {
        if let Some(tx) = &self.prefetch {
            if self.cache.begin_prefetch(chunk, room) {
                let _ = tx.send(chunk);
                return true;
            }
        }
        false
    }

    fn execution_thread(&self, p: ProcessorId, tx: Sender<Job>) {
        let mut events = Vec::new();
        loop {
            let task = {
                let mut s = self.state.lock();
                loop {
                    if s.stopped() {
                        break None;
                    }
                    if self
                        .engine
                        .cancel
                        .load(std::sync::atomic::Ordering::Relaxed)
                    {
                        // Cancelled: start nothing new; the run ends once nothing executes.
                        if s.executing == 0 {
                            s.cancelled = true;
                            s.done = true;
                            self.work.notify_all();
                            break None;
                        }
                    } else if let Some(task) = self.schedule(&mut s, p) {
                        break Some(task);
                    }
                    // A timeout, so that a cancellation is noticed without a state change.
                    self.work
                        .wait_for(&mut s, std::time::Duration::from_millis(50));
                }
            };
            let Some(mut task) = task else { break };
            if let Err(e) = self.read_spilled(&mut task) {
                self.fail(e);
                self.task_done(&task, None, 0);
                continue;
            }
            if p.kind == ProcessorKind::Gpu {
                if !self.run_gpu_task(task, p, &tx, &mut events) {
                    self.retire_gpu(p);
                    break;
                }
                continue;
            }
            self.run_task(task, p, &tx, &mut events);
        }
        if let Some(trace) = &self.trace {
            trace.lock().extend(events);
        }
    }

    /// The on-demand pick for processor `p`; called with the state locked.
    fn schedule(&self, s: &mut State, p: ProcessorId) -> Option<Task> {
        let kind = p.kind;
        let source_room = self.pool.in_use() <= self.pool.capacity() / 2;
        // A waiting source is pumped only when nothing else could bring it input.
        let quiet =
            s.pending_jobs == 0 && s.executing == 0 && s.kernels.iter().all(|k| k.queued == 0);
        let mut candidates = Vec::new();
        let sweep = (self.engine.pipeline.storage.read_order == scheduler::ReadOrder::Sweep)
            .then_some(s.sweep);
        let chunk_count = self.cache.chunk_count() as u32;
        // The queues on absent chunks, to choose reads ahead from.
        let mut absent_queues: Vec<AbsentQueue> = Vec::new();
        for (k, ks) in s.kernels.iter().enumerate() {
            let kernel = &self.engine.kernels[k];
            if ks.disabled || !scheduler::eligible(&kernel.spec, kind, ks.running) {
                continue;
            }
            if kind == ProcessorKind::Gpu && s.retired_gpus.contains(&p.index) {
                continue;
            }
            for (&chunk, q) in &ks.queues {
                let chunk = (chunk != NO_STATIC_DATA).then_some(chunk);
                let residency = chunk.map(|c| self.cache.residency(c));
                let tags = Tags::of(&kernel.spec, Some(q.items), residency, p);
                // Lazy storage access: a small batch is not worth a chunk read while more
                // items for this kernel are still in the job buffer.
                let needs_read = !(tags.n || tags.c || tags.t || tags.g);
                let lazy = needs_read && tags.class == Class::S && ks.incoming_items > 0;
                // Nor read ahead for, while a batch's worth of items is still coming.
                let min_batch = match kind {
                    ProcessorKind::Cpu => kernel.spec.min_batch_cpu,
                    ProcessorKind::Gpu => kernel.spec.min_batch_gpu,
                } as u64;
                let wait_ahead = lazy && ks.incoming_items >= min_batch;
                let mut sweep_rank = 0;
                if let (Some(c), Some(r)) = (chunk, residency) {
                    let absent = !r.ram && !r.loading && r.gpu.is_none();
                    let small = tags.class == Class::S;
                    if absent && small {
                        sweep_rank = sweep.map_or(0, |w| w.rank(c, chunk_count));
                    }
                    let key = match sweep {
                        Some(_) if small => AbsentQueue::order(true, sweep_rank as u64),
                        _ => AbsentQueue::order(false, u64::MAX - q.items),
                    };
                    if absent {
                        absent_queues.push(AbsentQueue {
                            key,
                            chunk: c,
                            wait: wait_ahead,
                        });
                    }
                }
                if lazy {
                    continue;
                }
                candidates.push(Candidate {
                    kernel: k,
                    chunk,
                    items: q.items,
                    pump: false,
                    tags,
                    sweep: sweep_rank,
                });
            }
            let pumpable = match ks.source {
                SourceState::More => true,
                SourceState::Waiting => quiet,
                SourceState::Done => false,
            };
            // Sources are pumped on CPU threads only: a pump runs the kernel's own code.
            if kernel.spec.source && pumpable && source_room && kind == ProcessorKind::Cpu {
                candidates.push(Candidate {
                    kernel: k,
                    chunk: None,
                    items: 0,
                    pump: true,
                    tags: Tags::of(&kernel.spec, None, None, p),
                    sweep: 0,
                });
            }
        }
        self.read_ahead(s, &mut candidates, &mut absent_queues);
        let index = &self.engine.indexes[kind as usize];
        let (i, category) = scheduler::pick_indexed(index, &candidates)?;
        let c = candidates[i];
        if let (Some(chunk), false) = (c.chunk, c.tags.n || c.tags.c || c.tags.t || c.tags.g) {
            s.sweep.visit(chunk);
        }
        let id = s.next_task;
        s.next_task += 1;
        s.executing += 1;
        let ks = &mut s.kernels[c.kernel];
        ks.running += 1;
        let (items, count, spilled) = if c.pump {
            (None, 0, None)
        } else {
            let size = self.engine.kernels[c.kernel].spec.input_item_size as usize;
            let cap = match kind {
                ProcessorKind::Cpu => self.engine.kernels[c.kernel].spec.max_batch_cpu,
                ProcessorKind::Gpu => {
                    let fits = self.engine.gpus[p.index as usize]
                        .capacity(c.kernel)
                        .unwrap_or(1);
                    match self.engine.kernels[c.kernel].spec.max_batch_gpu {
                        0 => fits as u32,
                        m => m.min(fits as u32),
                    }
                }
            } as u64;
            let key = c.chunk.unwrap_or(NO_STATIC_DATA);
            let ks = &mut s.kernels[c.kernel];
            let q = ks.queues.get_mut(&key).expect("candidate queue");
            let most = if cap == 0 { q.items } else { q.items.min(cap) } as usize;
            // A front block big enough to be worth a task on its own goes as it is, not
            // copied into a fuller batch: for a CPU from WHOLE_BLOCK_BYTES, for a GPU (whose
            // tasks pay per dispatch) from half a batch.
            let whole = match kind {
                ProcessorKind::Cpu => (WHOLE_BLOCK_BYTES / size).clamp(1, most),
                ProcessorKind::Gpu => most.div_ceil(2),
            };
            let (buf, n, reads) = q.take(&self.pool, most, whole, size);
            let n = n as u64;
            q.items -= n;
            ks.queued -= n;
            let left = q.items;
            if left == 0 {
                ks.queues.remove(&key);
            }
            if let Some(chunk) = c.chunk {
                self.update_pending(s, chunk);
            }
            let spilled = (!reads.is_empty()).then(|| {
                let file = s.spill.as_ref().expect("spilled blocks imply a spill file");
                (file.io(), reads)
            });
            (Some(buf), n, spilled)
        };
        Some(Task {
            id,
            kernel: c.kernel,
            chunk: c.chunk,
            pump: c.pump,
            quiet_pump: c.pump && quiet,
            items,
            spilled,
            count,
            category,
        })
    }

    /// Reads a task's spilled items back into its batch, without the lock, then reports the
    /// ranges read (under it), which frees their space in the spill file.
    fn read_spilled(&self, task: &mut Task) -> Result<()> {
        let Some((reader, reads)) = task.spilled.take() else {
            return Ok(());
        };
        let buf = task.items.as_mut().expect("spilled reads go into a batch");
        let started = Instant::now();
        let result = reader.read_all_into(buf, &reads);
        let waited = started.elapsed();
        let mut s = self.state.lock();
        let file = s.spill.as_mut().expect("spilled blocks imply a spill file");
        for r in &reads {
            file.finish_read(r);
        }
        file.read_calls += *result.as_ref().unwrap_or(&0);
        file.read_wait += waited;
        result.map(|_| ())
    }

    fn run_task(&self, task: Task, p: ProcessorId, tx: &Sender<Job>, events: &mut Vec<TraceEvent>) {
        let kernel = &self.engine.kernels[task.kernel];
        let load_start = Instant::now();
        let guard = match task.chunk.map(|c| self.cache.acquire(c)).transpose() {
            Ok(g) => g,
            Err(e) => {
                self.fail(e);
                self.task_done(&task, None, 0);
                return;
            }
        };
        if let (Some(g), true) = (&guard, self.trace.is_some()) {
            events.push(acquire_event(p, &self.start, load_start, &task, g));
        }
        let items = task.items.as_ref().map_or(&[][..], |b| b.as_slice());
        let static_data = guard.as_ref().map_or(&[][..], |g| g.payload());
        let desc = TaskDesc {
            task_id: task.id,
            processor_kind: p.kind as u32,
            processor_index: p.index,
            chunk: task.chunk.unwrap_or(NO_STATIC_DATA),
            pump: u32::from(task.pump),
            items: data_ref(items),
            item_count: task.count,
            static_data: data_ref(static_data),
        };
        let mut outputs = PortBuffers::new(
            &self.pool,
            &kernel.spec,
            (0..kernel.spec.ports.len()).map(|_| None).collect(),
            (task.count as usize).max(64),
        );
        let started = Instant::now();
        let result = kernel.execute(&desc, &mut outputs);
        let elapsed = started.elapsed();
        drop(guard);
        if self.trace.is_some() {
            events.push(TraceEvent::new(
                p,
                &kernel.name,
                &self.start,
                started,
                task.id,
                task.chunk,
                task.count,
            ));
        }
        match result {
            Err(m) => self.kernel_failed(task.kernel, format!("execute of task {}", task.id), m),
            Ok(outcome) => {
                if let Some((done, total)) = outcome.progress {
                    self.engine.progress.report(task.kernel, done, total);
                }
                let mut produced = 0;
                for (port, (b, &s)) in outputs.bufs.iter().zip(&outputs.sizes).enumerate() {
                    let n = b.as_ref().map_or(0, |b| (b.len() / s) as u64);
                    self.counters.port(task.kernel, port, n);
                    produced += n;
                }
                self.counters.task(
                    task.kernel,
                    p.kind,
                    task.count,
                    produced,
                    elapsed,
                    task.category,
                );
                self.route(task.kernel, outputs, tx);
                self.task_done(&task, Some(outcome), produced);
                return;
            }
        }
        self.task_done(&task, None, 0);
    }

    /// Runs a task on GPU processor `p`; false when the device failed (the task's items are
    /// back in the job buffer and the processor must retire).
    fn run_gpu_task(
        &self,
        mut task: Task,
        p: ProcessorId,
        tx: &Sender<Job>,
        events: &mut Vec<TraceEvent>,
    ) -> bool {
        let gpu = &self.engine.gpus[p.index as usize];
        let kernel = &self.engine.kernels[task.kernel];
        let load_start = Instant::now();
        let mut guard = None;
        if let Some(c) = task.chunk.filter(|&c| !gpu.holds(c)) {
            // A chunk lives in at most one device's tier: take it from whichever holds it.
            for other in self.engine.gpus.iter().filter(|g| g.index != gpu.index) {
                if other.vram.lock().remove(c) {
                    self.cache.set_gpu_owner(c, None);
                }
            }
            match self.cache.acquire(c) {
                Ok(g) => guard = Some(g),
                Err(e) => {
                    self.fail(e);
                    self.task_done(&task, None, 0);
                    return true;
                }
            }
        }
        if let (Some(g), true) = (&guard, self.trace.is_some()) {
            events.push(acquire_event(p, &self.start, load_start, &task, g));
        }
        let chunk = match (task.chunk, &guard) {
            (None, _) => ChunkArg::None,
            (Some(c), Some(g)) => ChunkArg::Upload(c, g.payload()),
            (Some(c), None) => ChunkArg::Resident(c),
        };
        let items = task.items.as_ref().map_or(&[][..], |b| b.as_slice());
        let started = Instant::now();
        let result = gpu.execute(task.kernel, chunk, &self.cache, items, task.count);
        let elapsed = started.elapsed();
        drop(guard);
        if self.trace.is_some() {
            if let Ok(out) = &result {
                for &(name, start, dur) in &out.phases {
                    events.push(TraceEvent::span(
                        p,
                        name,
                        &self.start,
                        (start, dur),
                        task.id,
                        task.chunk,
                        task.count,
                    ));
                }
            }
            events.push(TraceEvent::new(
                p,
                &kernel.name,
                &self.start,
                started,
                task.id,
                task.chunk,
                task.count,
            ));
        }
        let outputs = match result {
            Ok(outputs) => outputs.ports,
            Err(e) => {
                let why = match e {
                    crate::gpu::GpuError::Lost(m) | crate::gpu::GpuError::TooLarge(m) => m,
                };
                tracing::warn!(
                    "GPU {} ({}) failed on task {} of kernel {:?}: {why}; its items go back to the queues and the other processors finish the run",
                    gpu.index,
                    gpu.name,
                    task.id,
                    kernel.name
                );
                gpu.counters
                    .requeued_tasks
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if let Some(items) = task.items.take() {
                    let mut s = self.state.lock();
                    s.pending_jobs += 1;
                    s.kernels[task.kernel].incoming_items += task.count;
                    drop(s);
                    tx.send(Job {
                        kernel: task.kernel,
                        data: items,
                    })
                    .expect("queueing threads outlive execution threads");
                }
                self.task_done(&task, None, 0);
                return false;
            }
        };
        let mut bufs = Vec::with_capacity(outputs.len());
        let mut produced = 0;
        for (port, (bytes, spec)) in outputs.iter().zip(&kernel.spec.ports).enumerate() {
            let n = (bytes.len() / spec.item_size as usize) as u64;
            self.counters.port(task.kernel, port, n);
            produced += n;
            bufs.push((!bytes.is_empty()).then(|| {
                let mut b = self.pool.get(bytes.len());
                b.extend_from_slice(bytes);
                b
            }));
        }
        self.counters.task(
            task.kernel,
            p.kind,
            task.count,
            produced,
            elapsed,
            task.category,
        );
        let outputs = PortBuffers::new(&self.pool, &kernel.spec, bufs, 0);
        self.route(task.kernel, outputs, tx);
        let executed = Executed {
            source: SourceState::More,
            progress: None,
        };
        self.task_done(&task, Some(executed), produced);
        true
    }

    /// Takes a failed GPU out of scheduling; fails the run if a kernel now has no processor.
    fn retire_gpu(&self, p: ProcessorId) {
        let mut s = self.state.lock();
        s.retired_gpus.push(p.index);
        let alive = self.engine.gpus.len() > s.retired_gpus.len();
        drop(s);
        if !alive {
            if let Some(k) = self.engine.kernels.iter().find(|k| !k.spec.processors.cpu) {
                self.fail(Error::Kernel {
                    kernel: k.name.clone(),
                    during: "execute".into(),
                    message: "every GPU processor failed and the kernel has no CPU implementation"
                        .into(),
                });
            }
        }
        self.work.notify_all();
    }

    /// Post-filters each port's outputs and sends them on as jobs.
    fn route(&self, k: usize, outputs: PortBuffers<'_>, tx: &Sender<Job>) {
        let kernel = &self.engine.kernels[k];
        let mut jobs = Vec::new();
        for (port, buf) in outputs.bufs.into_iter().enumerate() {
            let Some(buf) = buf else { continue };
            let size = outputs.sizes[port];
            let count = buf.len() / size;
            let targets = &self.engine.routes[k][port];
            if count == 0 || targets.is_empty() {
                continue;
            }
            let mut dest = Scratch::zeroed(&DESTINATIONS, count);
            if let Err(m) = kernel.post_filter(port, buf.as_slice(), &mut dest) {
                self.kernel_failed(k, "post filter".into(), m);
                return;
            }
            if let Some(bad) = dest
                .iter()
                .find(|&&d| d != DISCARD && d as usize >= targets.len())
            {
                let msg = format!(
                    "returned destination {bad} for port {:?}, which has {} edge targets",
                    kernel.spec.ports[port].name,
                    targets.len()
                );
                self.kernel_failed(k, "post filter".into(), msg);
                return;
            }
            let first = dest[0];
            if dest.iter().all(|&d| d == first) {
                if first != DISCARD {
                    jobs.push(Job {
                        kernel: targets[first as usize],
                        data: buf,
                    });
                }
                continue;
            }
            let mut split: BTreeMap<u32, Buf> = BTreeMap::new();
            for (item, &d) in buf.as_slice().chunks_exact(size).zip(dest.iter()) {
                if d != DISCARD {
                    split
                        .entry(d)
                        .or_insert_with(|| self.pool.get(count * size))
                        .extend_from_slice(item);
                }
            }
            jobs.extend(split.into_iter().map(|(d, data)| Job {
                kernel: targets[d as usize],
                data,
            }));
        }
        if jobs.is_empty() {
            return;
        }
        let mut s = self.state.lock();
        s.pending_jobs += jobs.len();
        for job in &jobs {
            let size = self.engine.kernels[job.kernel].spec.input_item_size as usize;
            s.kernels[job.kernel].incoming_items += (job.data.len() / size) as u64;
        }
        drop(s);
        for job in jobs {
            if self.queue_inline(job.kernel) {
                self.queue_job(job, true);
            } else {
                tx.send(job)
                    .expect("queueing threads outlive execution threads");
            }
        }
        self.drain_backlog();
    }

    /// True when outputs bound for kernel `k` are cheaper to queue-filter on this thread than
    /// to hand to a queueing thread: its filter has cost less than `queue_inline_below_ns`
    /// per item over its first [`INLINE_AFTER_ITEMS`] items. A hop through the job buffer
    /// costs microseconds per job (a wake-up, another thread's turn on a core, the items
    /// read from another core's cache); a filter that only says "no static data", or picks
    /// the only cell of a one-chunk scene, costs nanoseconds per item.
    fn queue_inline(&self, k: usize) -> bool {
        let below = self.engine.pipeline.queue_inline_below_ns;
        below > 0.0
            && self
                .counters
                .queue_filter_nanos_per_item(k, INLINE_AFTER_ITEMS)
                .is_some_and(|ns| ns < below)
    }

    /// With the transient pool over its capacity, queues jobs on this thread until it is not
    /// (or the job buffer is empty). Jobs in the buffer cannot be spilled, only queued ones
    /// can: when executions outpace the queueing threads, producers must help them, or the
    /// buffer grows without bound, far past the spill threshold.
    fn drain_backlog(&self) {
        while self.pool.in_use() > self.pool.capacity() {
            match self.backlog.try_recv() {
                Ok(job) => self.queue_job(job, false),
                Err(_) => return,
            }
        }
    }

    fn task_done(&self, task: &Task, executed: Option<Executed>, produced: u64) {
        let mut s = self.state.lock();
        s.executing -= 1;
        // Another task started meanwhile (a concurrent pump may have taken the work this
        // one found missing): the source is not stuck, it is pumped again when quiet.
        let alone = s.next_task == task.id + 1;
        let ks = &mut s.kernels[task.kernel];
        ks.running -= 1;
        if ks.source != SourceState::Done {
            match executed.map(|e| e.source) {
                Some(state) if task.pump => ks.source = state,
                // Input arrived: a waiting source may be pumped again.
                Some(_) if ks.source == SourceState::Waiting => ks.source = SourceState::More,
                _ => {}
            }
        }
        let stuck = task.quiet_pump && alone && produced == 0 && ks.source == SourceState::Waiting;
        drop(s);
        if stuck {
            let name = &self.engine.kernels[task.kernel].name;
            self.fail(Error::Kernel {
                kernel: name.clone(),
                during: format!("execute of task {}", task.id),
                message: "the source asked to wait for input, but nothing is in flight that could reach it".into(),
            });
        }
        let mut s = self.state.lock();
        self.settle(&mut s);
    }

    fn fail(&self, err: Error) {
        tracing::error!("{err}");
        let mut s = self.state.lock();
        s.failure.get_or_insert(err);
        self.work.notify_all();
    }

    /// Applies the kernel's `on_error` policy to a failure in one of its entry points.
    fn kernel_failed(&self, k: usize, during: String, message: String) {
        let kernel = &self.engine.kernels[k];
        let policy = self.engine.pipeline.kernels[k].on_error;
        let err = Error::Kernel {
            kernel: kernel.name.clone(),
            during,
            message,
        };
        if policy == OnError::Fail {
            return self.fail(err);
        }
        tracing::error!(
            "{err}; disabling kernel {:?} (on_error = \"disable\")",
            kernel.name
        );
        let mut s = self.state.lock();
        let ks = &mut s.kernels[k];
        if !ks.disabled {
            ks.disabled = true;
            ks.dropped_items += ks.queued;
            let chunks: Vec<u32> = ks.queues.keys().copied().collect();
            ks.queues.clear();
            ks.queued = 0;
            for chunk in chunks {
                self.update_pending(&s, chunk);
            }
        }
        self.settle(&mut s);
    }
}

/// The trace span of a chunk pin: `read chunk` (with the bytes read) on a miss, else
/// `acquire chunk`.
fn acquire_event(
    p: ProcessorId,
    origin: &Instant,
    started: Instant,
    task: &Task,
    guard: &crate::cache::ChunkGuard<'_>,
) -> TraceEvent {
    let name = if guard.was_read() {
        "read chunk"
    } else {
        "acquire chunk"
    };
    let e = TraceEvent::new(p, name, origin, started, task.id, task.chunk, 0);
    if guard.was_read() {
        e.with_bytes(guard.bytes())
    } else {
        e
    }
}

fn data_ref(bytes: &[u8]) -> DataRef {
    DataRef {
        ptr: if bytes.is_empty() {
            std::ptr::null()
        } else {
            bytes.as_ptr()
        },
        location: abi::LOCATION_CPU,
        device: 0,
        size: bytes.len() as u64,
    }
}

#[cfg(test)]
mod tests {
    use super::AbsentQueue;

    #[test]
    fn reads_ahead_go_to_large_batches_by_size_then_small_ones_by_sweep_place() {
        // (small, queued items, sweep rank) as the pick's scan keys them.
        let queues = [
            (true, 3, 7),
            (false, 500, 0),
            (true, 9, 2),
            (false, 90_000, 0),
            (true, 1, u32::MAX),
            (false, 257, 0),
        ];
        let mut keyed: Vec<(u128, usize)> = queues
            .iter()
            .enumerate()
            .map(|(i, &(small, items, rank))| {
                let key = if small {
                    AbsentQueue::order(true, u64::from(rank))
                } else {
                    AbsentQueue::order(false, u64::MAX - items)
                };
                (key, i)
            })
            .collect();
        keyed.sort();
        let order: Vec<usize> = keyed.iter().map(|&(_, i)| i).collect();
        assert_eq!(order, [3, 1, 5, 2, 0, 4]);
    }

    #[test]
    fn small_queues_are_spilled_only_past_the_pool_s_capacity() {
        use super::{spill_floor, spill_victim, SPILL_MIN_BYTES};
        let small = [(SPILL_MIN_BYTES - 1, 0, 3), (4096, 1, 9), (0, 2, 1)];
        let within = spill_floor(100, 200);
        assert_eq!(spill_victim(small.into_iter(), within), None);
        let over = spill_floor(201, 200);
        assert_eq!(
            spill_victim(small.into_iter(), over),
            Some((SPILL_MIN_BYTES - 1, 0, 3))
        );
        // Nothing behind the front block: nothing to spill, even over capacity.
        assert_eq!(spill_victim([(0, 0, 0)].into_iter(), over), None);
        let mixed = small
            .into_iter()
            .chain([(SPILL_MIN_BYTES, 4, 2), (1 << 20, 5, 7)]);
        assert_eq!(spill_victim(mixed, within), Some((1 << 20, 5, 7)));
    }

    #[test]
    fn a_port_takes_back_only_the_unwritten_end_of_its_latest_reservation() {
        use super::{OutputSink, PortBuffers};
        let pool = crate::pool::Pool::new(1 << 20);
        let spec = outcore_kernel_api::KernelSpec::new(4)
            .port("a", 8)
            .port("b", 4);
        let mut ports = PortBuffers::new(&pool, &spec, vec![None, None], 16);
        ports.reserve(0, 10).unwrap().fill(1);
        ports.reserve(0, 5).unwrap().fill(2);
        assert!(!ports.unreserve(0, 6), "more than the latest reservation");
        assert!(ports.unreserve(0, 3));
        assert!(ports.unreserve(0, 2));
        assert!(!ports.unreserve(0, 1), "that reservation is used up");
        assert!(!ports.unreserve(2, 0), "an undeclared port");
        assert!(
            ports.unreserve(1, 0),
            "nothing back from a port never reserved"
        );
        let a = ports.bufs[0].as_ref().unwrap();
        assert_eq!(a.len(), 80);
        assert!(a.as_slice().iter().all(|&b| b == 1));
    }
}
