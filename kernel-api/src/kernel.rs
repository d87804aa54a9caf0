//! The safe side of the ABI: the [`Kernel`] trait a plugin implements and the views
//! ([`Task`], [`Items`], [`Outputs`]) the generated entry points hand to it.

use crate::abi::{self, OutputWriter, PORT_NAME_LEN};
use bytemuck::Pod;

/// Kind of processor a task runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ProcessorKind {
    /// A CPU execution thread.
    Cpu,
    /// A GPU processor.
    Gpu,
}

/// Which processor kinds a kernel has an implementation for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProcessorSet {
    /// Has a CPU implementation.
    pub cpu: bool,
    /// Has a GPU implementation.
    pub gpu: bool,
}

impl ProcessorSet {
    /// CPU only.
    pub const CPU: ProcessorSet = ProcessorSet {
        cpu: true,
        gpu: false,
    };
    /// GPU only.
    pub const GPU: ProcessorSet = ProcessorSet {
        cpu: false,
        gpu: true,
    };
    /// Both kinds.
    pub const BOTH: ProcessorSet = ProcessorSet {
        cpu: true,
        gpu: true,
    };
}

/// Which processor kind a kernel runs best on (the scheduler's P tag).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preference {
    /// Either kind is fine.
    None,
    /// Prefers CPUs.
    Cpu,
    /// Prefers GPUs.
    Gpu,
}

/// One output port.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Port {
    /// Name, unique within the kernel, at most 31 bytes; edges refer to `kernel.port`.
    pub name: String,
    /// Size in bytes of one item on this port.
    pub item_size: u32,
    /// The most items one input item may make on it (0: only pump tasks emit on it);
    /// `None`: no bound declared. Declared with [`KernelSpec::port_at_most`].
    pub max_per_input: Option<u32>,
}

/// What a declared counter counts. The host counts it from the items it moves, so it is the
/// same whichever processor kind ran the kernel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Counter {
    /// The kernel's input items.
    InputItems,
    /// The items the kernel emitted on the named port.
    PortItems(String),
    /// The kernel's input items less the items it emitted on the named port: work that
    /// comes back to the kernel itself (a ray sent on to the next chunk) is counted once.
    InputItemsLessPort(String),
}

/// What a kernel declares at init: its item sizes, ports, processors and batching.
#[derive(Clone, Debug)]
pub struct KernelSpec {
    /// Size of one input item in bytes (0 for a kernel that takes no input).
    pub input_item_size: u32,
    /// Output ports, in port-index order.
    pub ports: Vec<Port>,
    /// Processor kinds with an implementation.
    pub processors: ProcessorSet,
    /// Preferred processor kind.
    pub preference: Preference,
    /// Smallest efficient batch on a CPU (below it the task is tagged S rather than P).
    pub min_batch_cpu: u32,
    /// Smallest efficient batch on a GPU.
    pub min_batch_gpu: u32,
    /// Largest batch per CPU task (0 = unlimited).
    pub max_batch_cpu: u32,
    /// Largest batch per GPU task (0 = unlimited).
    pub max_batch_gpu: u32,
    /// The kernel is a source: it receives empty pump tasks until it reports it is done.
    pub source: bool,
    /// At most one task of this kernel may run at a time.
    pub serial: bool,
    /// The GPU implementation, if any (set with [`KernelSpec::gpu`]).
    pub gpu: Option<GpuKernel>,
    /// Bytes of host RAM the kernel holds for the run itself (set with
    /// [`KernelSpec::host_memory`]).
    pub host_memory_bytes: u64,
    /// Named counters (set with [`KernelSpec::counter`]), reported in the run's statistics.
    pub counters: Vec<(String, Counter)>,
}

/// A kernel's GPU implementation: a WGSL body the host wraps in its binding prelude (see
/// `kernel-api/README.md`), constant parameters, and output capacities.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GpuKernel {
    /// WGSL defining `fn execute(i: u32)`, run once per input item.
    pub wgsl: String,
    /// Words bound read-only as `params` (scene constants, tables).
    pub params: Vec<u32>,
    /// Per port, in port order: the most items one input item may emit on it.
    pub max_outputs: Vec<u32>,
    /// Invocations per workgroup.
    pub workgroup_size: u32,
}

impl KernelSpec {
    /// A CPU-only, non-source, parallel kernel taking items of `input_item_size` bytes, with
    /// no ports yet, a minimum efficient batch of 1 and a CPU batch cap of 65536 items.
    pub fn new(input_item_size: u32) -> Self {
        KernelSpec {
            input_item_size,
            ports: Vec::new(),
            processors: ProcessorSet::CPU,
            preference: Preference::Cpu,
            min_batch_cpu: 1,
            min_batch_gpu: 1,
            max_batch_cpu: 65536,
            max_batch_gpu: 0,
            source: false,
            serial: false,
            gpu: None,
            host_memory_bytes: 0,
            counters: Vec::new(),
        }
    }

    /// Declares a counter called `name` (at most [`abi::MAX_COUNTERS`] per kernel), which
    /// the statistics report under the kernel and summed by name over every kernel that
    /// declares it: a front end reads "rays" without knowing which kernels trace them.
    pub fn counter(mut self, name: &str, counter: Counter) -> Self {
        self.counters.push((name.to_owned(), counter));
        self
    }

    /// Adds a GPU implementation (the kernel then runs on both kinds) with the efficient
    /// minimum and the cap (0 = what the device's buffers allow) of a GPU batch.
    pub fn gpu(mut self, program: GpuKernel, min_batch: u32, max_batch: u32) -> Self {
        self.processors.gpu = true;
        self.min_batch_gpu = min_batch;
        self.max_batch_gpu = max_batch;
        self.gpu = Some(program);
        self
    }

    /// Adds an output port; ports are numbered in the order they are added.
    pub fn port(mut self, name: &str, item_size: u32) -> Self {
        self.ports.push(Port {
            name: name.to_owned(),
            item_size,
            max_per_input: None,
        });
        self
    }

    /// Adds an output port on which one input item makes at most `max_per_input` items (0:
    /// only pump tasks emit on it). The host fails a CPU task that makes more, and warns at
    /// start-up of a cycle in the pipeline through a port of more than one per input, or of
    /// none declared, since items could multiply around it without end.
    pub fn port_at_most(mut self, name: &str, item_size: u32, max_per_input: u32) -> Self {
        self.ports.push(Port {
            name: name.to_owned(),
            item_size,
            max_per_input: Some(max_per_input),
        });
        self
    }

    /// Marks the kernel as a source.
    pub fn source(mut self) -> Self {
        self.source = true;
        self
    }

    /// Marks the kernel as serial-only.
    pub fn serial(mut self) -> Self {
        self.serial = true;
        self
    }

    /// Declares the host RAM the kernel holds for the run beyond the items and chunks the
    /// runtime manages: films, lookup tables, anything sized by the config or the scene.
    /// The runtime counts it with its own budgets against the process's memory limit (a run
    /// past a cgroup's limit is killed without a message) and reports it in the statistics.
    pub fn host_memory(mut self, bytes: u64) -> Self {
        self.host_memory_bytes = bytes;
        self
    }

    /// Sets the efficient minimum and the cap (0 = none) of a CPU batch.
    pub fn cpu_batch(mut self, min: u32, max: u32) -> Self {
        self.min_batch_cpu = min;
        self.max_batch_cpu = max;
        self
    }

    /// Checks what the host would otherwise refuse, with a message naming the problem.
    pub(crate) fn to_info(&self) -> Result<abi::KernelInfo, String> {
        if self.ports.len() > abi::MAX_PORTS {
            return Err(format!(
                "declares {} ports, at most {} are allowed",
                self.ports.len(),
                abi::MAX_PORTS
            ));
        }
        let empty = abi::PortInfo {
            name: [0; PORT_NAME_LEN],
            item_size: 0,
            bounded: 0,
            max_per_input: 0,
        };
        let mut ports = [empty; abi::MAX_PORTS];
        for (slot, port) in ports.iter_mut().zip(&self.ports) {
            let bytes = port.name.as_bytes();
            if bytes.is_empty() || bytes.len() >= PORT_NAME_LEN {
                return Err(format!(
                    "port name {:?} must be 1 to {} bytes",
                    port.name,
                    PORT_NAME_LEN - 1
                ));
            }
            slot.name[..bytes.len()].copy_from_slice(bytes);
            slot.item_size = port.item_size;
            slot.bounded = u32::from(port.max_per_input.is_some());
            slot.max_per_input = port.max_per_input.unwrap_or(0);
        }
        if self.counters.len() > abi::MAX_COUNTERS {
            return Err(format!(
                "declares {} counters, at most {} are allowed",
                self.counters.len(),
                abi::MAX_COUNTERS
            ));
        }
        let no_counter = abi::CounterInfo {
            name: [0; abi::COUNTER_NAME_LEN],
            rule: 0,
            port: 0,
        };
        let mut counters = [no_counter; abi::MAX_COUNTERS];
        for (slot, (name, counter)) in counters.iter_mut().zip(&self.counters) {
            let bytes = name.as_bytes();
            if bytes.is_empty() || bytes.len() >= abi::COUNTER_NAME_LEN {
                return Err(format!(
                    "counter name {name:?} must be 1 to {} bytes",
                    abi::COUNTER_NAME_LEN - 1
                ));
            }
            slot.name[..bytes.len()].copy_from_slice(bytes);
            let port = |p: &str| {
                self.ports
                    .iter()
                    .position(|q| q.name == p)
                    .map(|i| i as u32)
                    .ok_or_else(|| format!("counter {name:?} names no port {p:?}"))
            };
            (slot.rule, slot.port) = match counter {
                Counter::InputItems => (abi::COUNT_INPUT_ITEMS, 0),
                Counter::PortItems(p) => (abi::COUNT_PORT_ITEMS, port(p)?),
                Counter::InputItemsLessPort(p) => (abi::COUNT_INPUT_LESS_PORT, port(p)?),
            };
        }
        let bit = |on: bool, flag: u32| if on { flag } else { 0 };
        let processors = bit(self.processors.cpu, abi::PROCESSOR_CPU)
            | bit(self.processors.gpu, abi::PROCESSOR_GPU);
        let preferred = match self.preference {
            Preference::None => abi::PREFER_NONE,
            Preference::Cpu => abi::PREFER_CPU,
            Preference::Gpu => abi::PREFER_GPU,
        };
        let flags = bit(self.source, abi::FLAG_SOURCE) | bit(self.serial, abi::FLAG_SERIAL);
        let gpu = match (&self.gpu, self.processors.gpu) {
            (None, false) => abi::GpuProgram::NONE,
            (None, true) => return Err("declares GPU support but no GPU program".into()),
            (Some(_), false) => {
                return Err("has a GPU program but does not declare GPU support".into())
            }
            (Some(g), true) => {
                if g.max_outputs.len() != self.ports.len() {
                    return Err(format!(
                        "GPU program gives output capacities for {} ports, the kernel has {}",
                        g.max_outputs.len(),
                        self.ports.len()
                    ));
                }
                if g.workgroup_size == 0 || g.wgsl.is_empty() {
                    return Err("GPU program needs WGSL source and a workgroup size".into());
                }
                if !self.input_item_size.is_multiple_of(4)
                    || self.ports.iter().any(|p| !p.item_size.is_multiple_of(4))
                {
                    return Err("GPU kernels need item sizes that are multiples of 4 bytes".into());
                }
                let mut max_outputs = [0; abi::MAX_PORTS];
                max_outputs[..g.max_outputs.len()].copy_from_slice(&g.max_outputs);
                abi::GpuProgram {
                    wgsl: g.wgsl.as_ptr(),
                    wgsl_len: g.wgsl.len() as u64,
                    params: if g.params.is_empty() {
                        core::ptr::null()
                    } else {
                        g.params.as_ptr()
                    },
                    params_len: g.params.len() as u64,
                    max_outputs,
                    workgroup_size: g.workgroup_size,
                    reserved: 0,
                }
            }
        };
        Ok(abi::KernelInfo {
            input_item_size: self.input_item_size,
            port_count: self.ports.len() as u32,
            ports,
            processors,
            preferred,
            min_batch_cpu: self.min_batch_cpu,
            min_batch_gpu: self.min_batch_gpu,
            max_batch_cpu: self.max_batch_cpu,
            max_batch_gpu: self.max_batch_gpu,
            flags,
            reserved: 0,
            host_memory_bytes: self.host_memory_bytes,
            gpu,
            counter_count: self.counters.len() as u32,
            reserved_counters: 0,
            counters,
        })
    }
}

/// What `init` receives.
#[derive(Clone, Copy, Debug)]
pub struct InitContext<'a> {
    /// The kernel's name in the pipeline.
    pub name: &'a str,
    /// The kernel's `config` object from the pipeline JSON, as JSON text (`{}` when absent).
    pub config_json: &'a str,
    /// The static-data manifest's `application` object as JSON text (`null` when absent).
    pub application_json: &'a str,
    /// The pipeline's `parameters` object as JSON text (`{}` when absent): the settings all
    /// of the pipeline's kernels share, given once.
    pub parameters_json: &'a str,
}

/// Where `finish` hands its results: named byte strings that the host copies and gives to
/// whoever ran the pipeline (`RunReport::results` in the runtime).
pub struct Results<'a> {
    writer: &'a mut abi::ResultWriter,
}

impl<'a> Results<'a> {
    /// Wraps the host's writer.
    pub(crate) fn new(writer: &'a mut abi::ResultWriter) -> Self {
        Results { writer }
    }

    /// Hands `bytes` to the host as the result called `name` (1 to 31 bytes, unique in the
    /// run).
    pub fn put(&mut self, name: &str, bytes: &[u8]) -> Result<(), String> {
        // SAFETY: the host's callback takes the pointers for the call only.
        let status = unsafe {
            (self.writer.put)(
                self.writer.ctx,
                name.as_ptr(),
                name.len() as u64,
                bytes.as_ptr(),
                bytes.len() as u64,
            )
        };
        if status == abi::STATUS_OK {
            Ok(())
        } else {
            Err(format!(
                "the host refused result {name:?} ({} bytes): a bad or repeated name, or no memory",
                bytes.len()
            ))
        }
    }
}

/// A packed array of fixed-size items.
#[derive(Clone, Copy, Debug)]
pub struct Items<'a> {
    bytes: &'a [u8],
    item_size: usize,
}

impl<'a> Items<'a> {
    /// Wraps `bytes` holding items of `item_size` bytes each.
    pub fn new(bytes: &'a [u8], item_size: usize) -> Self {
        Items { bytes, item_size }
    }

    /// Number of items.
    pub fn len(&self) -> usize {
        self.bytes.len().checked_div(self.item_size).unwrap_or(0)
    }

    /// True when there are no items.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The raw bytes.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The items as a typed slice; an error if `T`'s size is not the item size.
    pub fn cast<T: Pod>(&self) -> Result<&'a [T], String> {
        if core::mem::size_of::<T>() != self.item_size {
            return Err(format!(
                "item type is {} bytes but the items are {} bytes",
                core::mem::size_of::<T>(),
                self.item_size
            ));
        }
        bytemuck::try_cast_slice(self.bytes).map_err(|e| format!("cannot view items: {e}"))
    }
}

/// One task: a batch of one queue's items plus the queue's resident static chunk.
#[derive(Clone, Copy, Debug)]
pub struct Task<'a> {
    /// Unique id within the run.
    pub id: u64,
    /// Kind of processor running it.
    pub processor: ProcessorKind,
    /// Index of that processor among those of its kind.
    pub processor_index: u32,
    /// The queue's chunk, `None` for items that need no static data.
    pub chunk: Option<u32>,
    /// True for the empty pump task a source receives.
    pub pump: bool,
    /// The input items.
    pub items: Items<'a>,
    /// The chunk's payload (empty when `chunk` is `None`).
    pub static_data: &'a [u8],
}

/// Where `execute` writes its output items, per port.
///
/// [`Outputs::push`] writes each item straight into room the host reserved on that port (a
/// window of a few kilobytes, reserved again when full), so a kernel can emit item by item
/// without collecting or copying them. The unused end of a port's window goes back to the
/// host before an [`Outputs::extend`] on the same port and when `execute` returns. Order
/// within a port is kept.
pub struct Outputs<'a> {
    writer: &'a mut OutputWriter,
    port_sizes: &'a [u32],
    windows: Vec<Window>,
    /// Items of a port's first window: one per input item, within [`WINDOW_BYTES`].
    first_window_items: usize,
}

/// Room reserved on one port and not yet written: `next..end` in host memory.
#[derive(Clone, Copy)]
struct Window {
    next: *mut u8,
    end: *mut u8,
    /// Whether the port had a window before (later windows are full size).
    opened: bool,
}

impl Window {
    const CLOSED: Window = Window {
        next: core::ptr::null_mut(),
        end: core::ptr::null_mut(),
        opened: false,
    };

    fn room(&self) -> usize {
        self.end as usize - self.next as usize
    }
}

/// Bytes of a port's window after its first: small enough that the unused end given back at
/// the end of a task is little, large enough that reserving is rare.
const WINDOW_BYTES: usize = 16 << 10;

impl<'a> Outputs<'a> {
    /// Outputs of a task of `inputs` items.
    pub(crate) fn new(writer: &'a mut OutputWriter, port_sizes: &'a [u32], inputs: usize) -> Self {
        Outputs {
            writer,
            port_sizes,
            windows: vec![Window::CLOSED; port_sizes.len()],
            first_window_items: inputs.max(1),
        }
    }

    /// Gives every port's unwritten room back to the host.
    pub(crate) fn flush(&mut self) -> Result<(), String> {
        (0..self.windows.len()).try_for_each(|port| self.close_window(port))
    }

    fn close_window(&mut self, port: usize) -> Result<(), String> {
        let Some(w) = self.windows.get_mut(port) else {
            return Ok(());
        };
        let unused = w.room() / self.port_sizes[port].max(1) as usize;
        *w = Window {
            opened: w.opened,
            ..Window::CLOSED
        };
        if unused == 0 {
            return Ok(());
        }
        // SAFETY: the host's unreserve takes back the unwritten end of this port's latest
        // reservation; nothing points into it any more.
        let status =
            unsafe { (self.writer.unreserve)(self.writer.ctx, port as u32, unused as u64) };
        if status != abi::STATUS_OK {
            return Err(format!(
                "host refused to take back {unused} unused items on port {port}"
            ));
        }
        Ok(())
    }

    /// Closes `port`'s window and reserves a new one for items of `size` bytes.
    #[cold]
    fn open_window(&mut self, port: usize, size: usize) -> Result<(), String> {
        self.close_window(port)?;
        let most = (WINDOW_BYTES / size).max(1);
        let count = if self.windows[port].opened {
            most
        } else {
            self.first_window_items.min(most)
        };
        let room = self.reserve(port, count, size)?;
        let next = room.as_mut_ptr();
        // SAFETY: `room` is `count * size` bytes long.
        let end = unsafe { next.add(room.len()) };
        self.windows[port] = Window {
            next,
            end,
            opened: true,
        };
        Ok(())
    }

    fn reserve(
        &mut self,
        port: usize,
        count: usize,
        item_size: usize,
    ) -> Result<&mut [u8], String> {
        let declared = *self
            .port_sizes
            .get(port)
            .ok_or_else(|| format!("output port {port} is not declared"))?;
        if declared as usize != item_size {
            return Err(format!(
                "port {port} carries {declared}-byte items, got {item_size}-byte items"
            ));
        }
        if count == 0 {
            return Ok(&mut []);
        }
        // SAFETY: the host's reserve returns null or a writable region of count * item_size
        // bytes that stays valid until the next reserve or unreserve on this port, which
        // need &mut self.
        unsafe {
            let ptr = (self.writer.reserve)(self.writer.ctx, port as u32, count as u64);
            if ptr.is_null() {
                return Err(format!(
                    "host could not reserve {count} items on port {port}"
                ));
            }
            Ok(core::slice::from_raw_parts_mut(ptr, count * item_size))
        }
    }

    /// Appends one item to `port`, written in place (see [`Outputs`]).
    #[inline]
    pub fn push<T: Pod>(&mut self, port: usize, item: &T) -> Result<(), String> {
        let size = core::mem::size_of::<T>();
        match self.port_sizes.get(port) {
            Some(&declared) if declared as usize == size && size > 0 => {}
            _ => return self.extend(port, core::slice::from_ref(item)),
        }
        if self.windows[port].room() < size {
            self.open_window(port, size)?;
        }
        let w = &mut self.windows[port];
        // A typed store, not a slice copy: the compiler inlines a fixed-size store where
        // `copy_from_slice` calls `memmove` for every item.
        // SAFETY: the window has at least `size` bytes of room, checked above, in memory
        // the host reserved for this port and touches only in reserve/unreserve; `T: Pod`
        // may be stored at any alignment.
        unsafe {
            w.next.cast::<T>().write_unaligned(*item);
            w.next = w.next.add(size);
        }
        Ok(())
    }

    /// Appends items to `port`.
    pub fn extend<T: Pod>(&mut self, port: usize, items: &[T]) -> Result<(), String> {
        self.close_window(port)?;
        let dst = self.reserve(port, items.len(), core::mem::size_of::<T>())?;
        dst.copy_from_slice(bytemuck::cast_slice(items));
        Ok(())
    }

    /// Appends `count` items given as raw bytes to `port`.
    pub fn extend_bytes(&mut self, port: usize, bytes: &[u8]) -> Result<(), String> {
        let size = *self
            .port_sizes
            .get(port)
            .ok_or_else(|| format!("output port {port} is not declared"))?
            as usize;
        if size == 0 || !bytes.len().is_multiple_of(size) {
            return Err(format!(
                "{} bytes is not a whole number of {size}-byte items",
                bytes.len()
            ));
        }
        self.close_window(port)?;
        let dst = self.reserve(port, bytes.len() / size, size)?;
        dst.copy_from_slice(bytes);
        Ok(())
    }

    /// A source kernel calls this once it will emit nothing more unprompted.
    pub fn source_done(&mut self) {
        self.writer.source_state = abi::SOURCE_DONE;
    }

    /// A source kernel calls this from a pump when it wants no further pumps until it has
    /// received input (it is throttling itself). If nothing else is in flight it is pumped
    /// anyway, and answering `source_wait` again without output is an error.
    pub fn source_wait(&mut self) {
        self.writer.source_state = abi::SOURCE_WAIT;
    }

    /// Reports progress: `done` of `total` work units (shown by front ends; 0/0 = unknown).
    pub fn progress(&mut self, done: u64, total: u64) {
        self.writer.progress_done = done;
        self.writer.progress_total = total;
    }
}

/// A task that ends early (an error, a panic) still gives its unwritten room back, so the
/// host never holds reserved bytes nobody wrote.
impl Drop for Outputs<'_> {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// A kernel plugin. Implement it and register the type with [`crate::export_kernel!`].
///
/// One value is created per kernel instance in the pipeline and shared by every processor
/// thread, hence `Sync`: use interior mutability (atomics, a mutex) for mutable state, or
/// declare the kernel serial with [`KernelSpec::serial`].
pub trait Kernel: Send + Sync + Sized + 'static {
    /// Reads the kernel's configuration and declares its shape.
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String>;

    /// What to change for a run whose static data is larger than its RAM cache (see
    /// [`crate::out_of_core`]): called before `init`, with the context `init` will get, and
    /// only for such a run. Where the host raises the parameter asked for, `init` finds the
    /// raised value in `parameters_json`. The default asks for nothing.
    fn out_of_core(ctx: &InitContext<'_>) -> Result<crate::OutOfCore, String> {
        let _ = ctx;
        Ok(crate::OutOfCore::Nothing)
    }

    /// Writes, per input item, the id of the static chunk it needs or
    /// [`crate::NO_STATIC_DATA`]. The default says no item needs static data.
    fn queue_filter(&self, items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        let _ = items;
        chunk_ids.fill(crate::NO_STATIC_DATA);
        Ok(())
    }

    /// Runs one task.
    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String>;

    /// Writes, per output item of `port`, the index of its destination among the port's edge
    /// targets, or [`crate::DISCARD`]. The default sends everything to the first target.
    fn post_filter(
        &self,
        port: usize,
        items: Items<'_>,
        destinations: &mut [u32],
    ) -> Result<(), String> {
        let _ = (port, items);
        destinations.fill(0);
        Ok(())
    }

    /// Called once after the run (also after a cancelled one); the returned JSON text lands
    /// in the run's statistics, and what it puts in `results` goes to whoever ran the
    /// pipeline.
    fn finish(&self, results: &mut Results<'_>) -> Result<Option<String>, String> {
        let _ = results;
        Ok(None)
    }
}

#[cfg(test)]
mod tests;
