//! The raw C ABI: `#[repr(C)]` structs, entry-point signatures, status codes and the layout
//! hash the host checks at load time.
//!
//! This module is the versioned boundary. Changing any struct here, or the meaning of a field,
//! requires bumping [`ABI_VERSION`]; the [`LAYOUT_HASH`] (computed at compile time from the size,
//! alignment and field offsets of every struct) catches accidental layout drift between a
//! plugin and a host built from different sources that claim the same version.
//!
//! The first two fields of [`KernelRoot`] (`abi_version`, `layout_hash`) are frozen forever:
//! a host of any version can read them from a plugin of any version and refuse it cleanly.

use core::ffi::c_void;
use core::mem::{align_of, offset_of, size_of};

/// Version of this ABI. A host refuses a plugin whose root carries another version.
pub const ABI_VERSION: u32 = 7;

/// Name of the one symbol a plugin exports: `extern "C" fn() -> *const KernelRoot`.
pub const ROOT_SYMBOL: &[u8] = b"outcore_kernel_root\0";

/// Chunk id a queue filter returns for an item that needs no static data.
pub const NO_STATIC_DATA: u32 = u32::MAX;

/// Destination a post filter returns for an output item that is to be dropped.
pub const DISCARD: u32 = u32::MAX;

/// Most output ports a kernel may declare.
pub const MAX_PORTS: usize = 8;

/// Bytes of a port name, NUL-padded UTF-8.
pub const PORT_NAME_LEN: usize = 32;

/// Most counters a kernel may declare.
pub const MAX_COUNTERS: usize = 4;

/// Bytes of a counter or result name, NUL-padded UTF-8.
pub const COUNTER_NAME_LEN: usize = 32;

/// [`CounterInfo::rule`]: the counter is the kernel's input items.
pub const COUNT_INPUT_ITEMS: u32 = 0;
/// [`CounterInfo::rule`]: the counter is the items the kernel emitted on port `port`.
pub const COUNT_PORT_ITEMS: u32 = 1;
/// [`CounterInfo::rule`]: the counter is the kernel's input items less those it emitted on
/// port `port` (e.g. rays traced: rays taken in, less those sent on to the next chunk).
pub const COUNT_INPUT_LESS_PORT: u32 = 2;

/// [`DataRef::location`]: the bytes are in host RAM.
pub const LOCATION_CPU: u32 = 0;
/// [`DataRef::location`]: the bytes are in a GPU's memory (`device` names which).
pub const LOCATION_GPU: u32 = 1;

/// Entry-point status: success.
pub const STATUS_OK: i32 = 0;
/// Entry-point status: the kernel returned an error; the message is in the [`ErrorBuf`].
pub const STATUS_ERROR: i32 = 1;
/// Entry-point status: the kernel panicked; the panic message is in the [`ErrorBuf`].
pub const STATUS_PANIC: i32 = 2;

/// [`KernelInfo::processors`] bit: the kernel has a CPU implementation.
pub const PROCESSOR_CPU: u32 = 1;
/// [`KernelInfo::processors`] bit: the kernel has a GPU implementation.
pub const PROCESSOR_GPU: u32 = 2;

/// [`KernelInfo::preferred`]: no preference.
pub const PREFER_NONE: u32 = 0;
/// [`KernelInfo::preferred`]: prefers CPUs.
pub const PREFER_CPU: u32 = 1;
/// [`KernelInfo::preferred`]: prefers GPUs.
pub const PREFER_GPU: u32 = 2;

/// [`KernelInfo::flags`] bit: the kernel is a source; the host gives it empty "pump" tasks.
pub const FLAG_SOURCE: u32 = 1;
/// [`KernelInfo::flags`] bit: at most one task of this kernel may execute at a time.
pub const FLAG_SERIAL: u32 = 2;

/// A `(pointer, location, size)` descriptor of bytes owned by the caller.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct DataRef {
    /// First byte. Host buffers are 16-byte aligned. Null when `size` is 0.
    pub ptr: *const u8,
    /// [`LOCATION_CPU`] or [`LOCATION_GPU`].
    pub location: u32,
    /// Device index when `location` is [`LOCATION_GPU`], else 0.
    pub device: u32,
    /// Length in bytes.
    pub size: u64,
}

impl DataRef {
    /// An empty CPU descriptor.
    pub const EMPTY: DataRef = DataRef {
        ptr: core::ptr::null(),
        location: LOCATION_CPU,
        device: 0,
        size: 0,
    };
}

/// A caller-owned byte buffer the callee writes a UTF-8 message into (truncated to `cap`).
#[repr(C)]
#[derive(Debug)]
pub struct ErrorBuf {
    /// Start of the buffer.
    pub ptr: *mut u8,
    /// Capacity in bytes.
    pub cap: u64,
    /// Bytes written (set by the callee).
    pub len: u64,
}

/// One output port as declared by `init`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct PortInfo {
    /// NUL-padded UTF-8 name, unique within the kernel.
    pub name: [u8; PORT_NAME_LEN],
    /// Size in bytes of one item on this port.
    pub item_size: u32,
    /// 1 where `max_per_input` holds, 0 where the kernel declares no bound.
    pub bounded: u32,
    /// Where `bounded`: the most items one input item may make on this port (0: only pump
    /// tasks emit on it). The host enforces it on CPU tasks and uses it to find the cycles
    /// of a pipeline that can amplify.
    pub max_per_input: u32,
}

/// A kernel's GPU implementation, declared by `init`: WGSL source the host compiles once per
/// device, and what it needs to bind and size the buffers (the convention is in
/// `kernel-api/README.md`). All pointers stay valid until `drop_state`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct GpuProgram {
    /// WGSL source of the kernel body (UTF-8, not NUL-terminated); null when the kernel has
    /// no GPU implementation.
    pub wgsl: *const u8,
    /// Length of `wgsl`.
    pub wgsl_len: u64,
    /// Constant parameter words bound as `params` (null when there are none).
    pub params: *const u32,
    /// Number of words in `params`.
    pub params_len: u64,
    /// Per port: the most items one input item may emit on it.
    pub max_outputs: [u32; MAX_PORTS],
    /// Invocations per workgroup (one invocation per input item).
    pub workgroup_size: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

impl GpuProgram {
    /// No GPU implementation.
    pub const NONE: GpuProgram = GpuProgram {
        wgsl: core::ptr::null(),
        wgsl_len: 0,
        params: core::ptr::null(),
        params_len: 0,
        max_outputs: [0; MAX_PORTS],
        workgroup_size: 0,
        reserved: 0,
    };
}

/// A named counter, declared by `init`: the host counts it from the items it moves, on every
/// processor kind, and reports it under the kernel's statistics and summed by name over all
/// kernels.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct CounterInfo {
    /// NUL-padded UTF-8 name, unique within the kernel.
    pub name: [u8; COUNTER_NAME_LEN],
    /// [`COUNT_INPUT_ITEMS`], [`COUNT_PORT_ITEMS`] or [`COUNT_INPUT_LESS_PORT`].
    pub rule: u32,
    /// The port the rule names (0 when it names none).
    pub port: u32,
}

/// What `init` declares about the kernel.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct KernelInfo {
    /// Size in bytes of one input item (0 for a pure source).
    pub input_item_size: u32,
    /// Number of valid entries in `ports`.
    pub port_count: u32,
    /// Output ports.
    pub ports: [PortInfo; MAX_PORTS],
    /// Bit set of [`PROCESSOR_CPU`], [`PROCESSOR_GPU`].
    pub processors: u32,
    /// One of [`PREFER_NONE`], [`PREFER_CPU`], [`PREFER_GPU`].
    pub preferred: u32,
    /// Smallest batch that runs efficiently on a CPU (the scheduler's S tag below it).
    pub min_batch_cpu: u32,
    /// Smallest batch that runs efficiently on a GPU.
    pub min_batch_gpu: u32,
    /// Largest batch handed to one CPU task (0 = no limit).
    pub max_batch_cpu: u32,
    /// Largest batch handed to one GPU task (0 = no limit).
    pub max_batch_gpu: u32,
    /// Bit set of [`FLAG_SOURCE`], [`FLAG_SERIAL`].
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Bytes of host RAM the kernel itself holds for the run (films, tables), beyond the
    /// items and chunks the runtime manages; counted against the process's memory limit.
    pub host_memory_bytes: u64,
    /// The GPU implementation ([`GpuProgram::NONE`] without [`PROCESSOR_GPU`]).
    pub gpu: GpuProgram,
    /// Number of valid entries in `counters`.
    pub counter_count: u32,
    /// Reserved, zero.
    pub reserved_counters: u32,
    /// Declared counters.
    pub counters: [CounterInfo; MAX_COUNTERS],
}

/// What `out_of_core` asks the host to change for a run whose static data is larger than
/// its RAM cache: one pipeline parameter raised (e.g. the work a source keeps in flight, so
/// that each chunk read serves more items), and what the raise costs. The host raises it, and
/// lets queues spill to disk, where every kernel's ask fits the run's memory and disk; it
/// then passes the raised value to every kernel's `init` in the pipeline's parameters.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct OutOfCoreInfo {
    /// NUL-padded UTF-8 name of the pipeline parameter to raise; all zero: the kernel asks
    /// for nothing.
    pub parameter: [u8; COUNTER_NAME_LEN],
    /// The value to raise it to.
    pub value: u64,
    /// Bytes of host RAM the kernel will declare in `init` with the raised value.
    pub host_memory_bytes: u64,
    /// Bytes of disk the spilled queues may take per unit of `value` (the spill directory
    /// must have that much free for the raise).
    pub spill_bytes_per_unit: u64,
}

/// Arguments of `init`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct InitArgs {
    /// The kernel's own `config` object from the pipeline JSON, serialized (UTF-8, not NUL-terminated).
    pub config_json: *const u8,
    /// Length of `config_json`.
    pub config_len: u64,
    /// The static-data manifest's `application` object, serialized (`null` when there is none).
    pub application_json: *const u8,
    /// Length of `application_json`.
    pub application_len: u64,
    /// The kernel's name in the pipeline (UTF-8, not NUL-terminated).
    pub name: *const u8,
    /// Length of `name`.
    pub name_len: u64,
    /// The pipeline's `parameters` object, serialized (`{}` when there is none): the
    /// settings every kernel of the pipeline shares (a seed, a sample count).
    pub parameters_json: *const u8,
    /// Length of `parameters_json`.
    pub parameters_len: u64,
}

/// One task handed to `execute`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct TaskDesc {
    /// Unique id of the task within the run (also its id in logs and traces).
    pub task_id: u64,
    /// 0 = CPU, 1 = GPU.
    pub processor_kind: u32,
    /// Index of the processor among those of its kind.
    pub processor_index: u32,
    /// The queue's chunk id, or [`NO_STATIC_DATA`].
    pub chunk: u32,
    /// 1 when this is an empty "pump" task given to a source kernel, else 0.
    pub pump: u32,
    /// The input items, packed, `item_count * input_item_size` bytes.
    pub items: DataRef,
    /// Number of input items.
    pub item_count: u64,
    /// The resident static chunk's payload ([`DataRef::EMPTY`] for [`NO_STATIC_DATA`]).
    pub static_data: DataRef,
}

/// Host-provided output sink handed to `execute`.
#[repr(C)]
#[derive(Debug)]
pub struct OutputWriter {
    /// Opaque host context.
    pub ctx: *mut c_void,
    /// Reserves room for `count` more items on `port` and returns where to write them
    /// (`count * item_size` bytes), or null if the port is unknown or memory ran out.
    /// The pointer is valid until the next `reserve` or `unreserve` call on the same port.
    pub reserve: unsafe extern "C" fn(ctx: *mut c_void, port: u32, count: u64) -> *mut u8,
    /// Gives back the last `count` items of the latest `reserve` on `port`, unwritten: the
    /// host drops them. Returns [`STATUS_OK`], or [`STATUS_ERROR`] when the port is unknown
    /// or `count` exceeds what that `reserve` returned.
    pub unreserve: unsafe extern "C" fn(ctx: *mut c_void, port: u32, count: u64) -> i32,
    /// Set by a source kernel after a pump: [`SOURCE_MORE`] (the default), [`SOURCE_DONE`]
    /// or [`SOURCE_WAIT`].
    pub source_state: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Work units the kernel has completed so far, for progress display (with `progress_total`).
    pub progress_done: u64,
    /// Total work units, 0 when the kernel reports no progress.
    pub progress_total: u64,
}

/// [`OutputWriter::source_state`]: pump me again when there is room.
pub const SOURCE_MORE: u32 = 0;
/// [`OutputWriter::source_state`]: I will emit nothing more unprompted.
pub const SOURCE_DONE: u32 = 1;
/// [`OutputWriter::source_state`]: do not pump me until I have received input (for a source
/// that throttles itself, such as one capping the work it has in flight).
pub const SOURCE_WAIT: u32 = 2;

/// Signature of `init`.
pub type InitFn = unsafe extern "C" fn(
    args: *const InitArgs,
    info: *mut KernelInfo,
    state: *mut *mut c_void,
    err: *mut ErrorBuf,
) -> i32;

/// Signature of `queue_filter`: writes one chunk id (or [`NO_STATIC_DATA`]) per item.
pub type QueueFilterFn = unsafe extern "C" fn(
    state: *mut c_void,
    items: *const DataRef,
    count: u64,
    chunk_ids: *mut u32,
    err: *mut ErrorBuf,
) -> i32;

/// Signature of `execute`.
pub type ExecuteFn = unsafe extern "C" fn(
    state: *mut c_void,
    task: *const TaskDesc,
    out: *mut OutputWriter,
    err: *mut ErrorBuf,
) -> i32;

/// Signature of `post_filter`: writes, per output item of `port`, the index of its
/// destination among that port's edge targets, or [`DISCARD`].
pub type PostFilterFn = unsafe extern "C" fn(
    state: *mut c_void,
    port: u32,
    items: *const DataRef,
    count: u64,
    destinations: *mut u32,
    err: *mut ErrorBuf,
) -> i32;

/// Host-provided sink for a kernel's results, handed to `finish`: named byte strings (an
/// image, a table) that the host copies and hands to whoever ran the pipeline.
#[repr(C)]
#[derive(Debug)]
pub struct ResultWriter {
    /// Opaque host context.
    pub ctx: *mut c_void,
    /// Copies `data_len` bytes at `data` as the result called `name` (UTF-8, `name_len`
    /// bytes, at most [`COUNTER_NAME_LEN`] - 1). Returns [`STATUS_OK`], or [`STATUS_ERROR`]
    /// for a bad or repeated name or when memory ran out.
    pub put: unsafe extern "C" fn(
        ctx: *mut c_void,
        name: *const u8,
        name_len: u64,
        data: *const u8,
        data_len: u64,
    ) -> i32,
}

/// Signature of `finish`: once the run ends (or is cancelled), writes a JSON report (possibly
/// empty) into `report` and hands any results to `results`.
pub type FinishFn = unsafe extern "C" fn(
    state: *mut c_void,
    report: *mut ErrorBuf,
    results: *mut ResultWriter,
    err: *mut ErrorBuf,
) -> i32;

/// Signature of `drop_state`: frees what `init` allocated.
pub type DropFn = unsafe extern "C" fn(state: *mut c_void);

/// Signature of `out_of_core`: called before `init`, with the arguments `init` will get,
/// only where the pipeline's static data is larger than its RAM cache. The host zeroes
/// `info`; the kernel fills it to ask for a raise ([`OutOfCoreInfo`]), or leaves its
/// `parameter` empty, writing into `why` why it asks for nothing where it has a setting it
/// could have asked to raise (the host logs it).
pub type OutOfCoreFn = unsafe extern "C" fn(
    args: *const InitArgs,
    info: *mut OutOfCoreInfo,
    why: *mut ErrorBuf,
    err: *mut ErrorBuf,
) -> i32;

/// The root a plugin exports through [`ROOT_SYMBOL`].
#[repr(C)]
#[derive(Clone, Copy)]
pub struct KernelRoot {
    /// [`ABI_VERSION`] the plugin was built with. Frozen at offset 0 forever.
    pub abi_version: u32,
    /// Reserved, zero. Frozen at offset 4.
    pub reserved: u32,
    /// [`LAYOUT_HASH`] the plugin was built with. Frozen at offset 8 forever.
    pub layout_hash: u64,
    /// The paper's init.
    pub init: InitFn,
    /// The paper's queueing filter.
    pub queue_filter: QueueFilterFn,
    /// The paper's execute.
    pub execute: ExecuteFn,
    /// The paper's post-execution filter.
    pub post_filter: PostFilterFn,
    /// End-of-run report.
    pub finish: FinishFn,
    /// Frees the state.
    pub drop_state: DropFn,
    /// What to change when the static data is larger than the RAM cache.
    pub out_of_core: OutOfCoreFn,
}

/// Signature of the exported root symbol.
pub type RootFn = unsafe extern "C" fn() -> *const KernelRoot;

const fn fnv1a(mut hash: u64, value: u64) -> u64 {
    let mut i = 0;
    while i < 8 {
        hash ^= (value >> (i * 8)) & 0xff;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    hash
}

macro_rules! layout_words {
    ($($ty:ty { $($field:ident),* }),* $(,)?) => {
        [$(
            size_of::<$ty>() as u64,
            align_of::<$ty>() as u64,
            $(offset_of!($ty, $field) as u64,)*
        )*]
    };
}

const LAYOUT_WORDS: &[u64] = &layout_words![
    DataRef {
        ptr,
        location,
        device,
        size
    },
    ErrorBuf { ptr, cap, len },
    PortInfo {
        name,
        item_size,
        bounded,
        max_per_input
    },
    GpuProgram {
        wgsl,
        wgsl_len,
        params,
        params_len,
        max_outputs,
        workgroup_size,
        reserved
    },
    KernelInfo {
        input_item_size,
        port_count,
        ports,
        processors,
        preferred,
        min_batch_cpu,
        min_batch_gpu,
        max_batch_cpu,
        max_batch_gpu,
        flags,
        reserved,
        host_memory_bytes,
        gpu,
        counter_count,
        reserved_counters,
        counters
    },
    CounterInfo { name, rule, port },
    OutOfCoreInfo {
        parameter,
        value,
        host_memory_bytes,
        spill_bytes_per_unit
    },
    InitArgs {
        config_json,
        config_len,
        application_json,
        application_len,
        name,
        name_len,
        parameters_json,
        parameters_len
    },
    ResultWriter { ctx, put },
    TaskDesc {
        task_id,
        processor_kind,
        processor_index,
        chunk,
        pump,
        items,
        item_count,
        static_data
    },
    OutputWriter {
        ctx,
        reserve,
        unreserve,
        source_state,
        reserved,
        progress_done,
        progress_total
    },
    KernelRoot {
        abi_version,
        reserved,
        layout_hash,
        init,
        queue_filter,
        execute,
        post_filter,
        finish,
        drop_state,
        out_of_core
    },
];

const fn layout_hash(words: &[u64]) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < words.len() {
        hash = fnv1a(hash, words[i]);
        i += 1;
    }
    let hash = fnv1a(hash, MAX_PORTS as u64 * 1000 + PORT_NAME_LEN as u64);
    fnv1a(hash, MAX_COUNTERS as u64 * 1000 + COUNTER_NAME_LEN as u64)
}

/// Hash of the size, alignment and field offsets of every ABI struct, for this build.
pub const LAYOUT_HASH: u64 = layout_hash(LAYOUT_WORDS);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frozen_root_prefix() {
        assert_eq!(offset_of!(KernelRoot, abi_version), 0);
        assert_eq!(offset_of!(KernelRoot, layout_hash), 8);
    }

    #[test]
    fn layout_hash_depends_on_layout() {
        let mut words = LAYOUT_WORDS.to_vec();
        words[0] += 8;
        assert_ne!(layout_hash(&words), LAYOUT_HASH);
    }
}
