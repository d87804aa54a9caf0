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
//!
//! This file holds the types every part shares (the engine, its state, jobs, tasks); the
//! parts are files of their own: `build` (loading, wiring, memory budgets), `run` (the
//! threads of a run and its end), `queueing` (steps 1-2), `execution` (steps 3-5 on a CPU),
//! `gpu_tasks` (step 4 on a GPU), `reads` (prefetch and reads ahead of idle processors) and
//! `spilling` (queues on disk).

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

mod build;
mod cycles;
mod execution;
mod gpu_tasks;
mod queueing;
mod reads;
mod run;
mod spilling;

use reads::acquire_event;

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
/// `runtime/cli/src/main.rs`) and the system zeroes page by page on every job; a kept
/// buffer is only cleared.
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
    /// What the run changed because the static data is larger than the RAM cache.
    pub(crate) out_of_core: outcore_stats::OutOfCoreStats,
    pub(crate) progress: Arc<Progress>,
    pub(crate) cancel: Arc<std::sync::atomic::AtomicBool>,
    /// What `build` found worth a warning (also logged): cycles that can amplify.
    pub(crate) warnings: Vec<String>,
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
    /// A flag that, once set (from any thread, a signal handler's included), makes
    /// [`Engine::run`] start no new task, let the executing ones finish, call every kernel's
    /// `finish` and return a report marked `cancelled`. Work still queued is abandoned.
    pub fn canceller(&self) -> Arc<std::sync::atomic::AtomicBool> {
        self.cancel.clone()
    }

    /// What building the engine warned of (each also logged at warn level): the graph's
    /// cycles through which items can multiply.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The most transient data in RAM a run may hold before it fails: four times
    /// `pools.transient_bytes` (the pool's budget is soft: sources pause at half of it, and a
    /// legitimate run passes it by a fraction), plus one GPU batch's outputs per GPU.
    pub fn transient_limit_bytes(&self) -> u64 {
        let pools = &self.pipeline.pools;
        pools
            .transient_bytes
            .saturating_mul(4)
            .saturating_add((self.gpus.len() as u64).saturating_mul(pools.gpu_transient_bytes))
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
        use super::spilling::{spill_floor, spill_victim, SPILL_MIN_BYTES};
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
