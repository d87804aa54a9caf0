//! Plugin loading and the host side of the kernel ABI.
//!
//! [`resolve`] finds a plugin library by name; [`Plugin::open`] opens it, reads the frozen
//! prefix of its root (ABI version, layout hash) before anything else and refuses a mismatch
//! with both versions named; [`Plugin::out_of_core`] asks what the kernel wants changed for a
//! scene larger than the RAM cache, and [`Plugin::init`] calls `init` and validates what the
//! kernel declared, making a [`HostKernel`]. Past this module
//! nothing in the runtime handles raw ABI pointers or status codes.

use crate::error::{Error, Result};
use crate::pipeline::Pipeline;
use outcore_kernel_api::abi::{
    self, DataRef, ErrorBuf, KernelInfo, KernelRoot, OutputWriter, ResultWriter,
};
use outcore_kernel_api::out_of_core::Raise;
use outcore_kernel_api::{
    Counter, GpuKernel, KernelSpec, OutOfCore, Port, Preference, ProcessorSet,
};
use std::ffi::c_void;
use std::path::{Path, PathBuf};

/// Platform file name of a plugin called `name` (`libNAME.so`, `libNAME.dylib`, `NAME.dll`).
pub fn library_file_name(name: &str) -> String {
    format!(
        "{}{name}{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// Finds the library for a kernel entry's `plugin` value.
///
/// A value containing a path separator or ending in the platform suffix is a path relative to
/// the pipeline file. A bare name is looked up, as `libNAME.so` (or the platform's form), in
/// order: each `plugin_path` entry (relative to the pipeline file), each directory of the
/// `OUTCORE_PLUGIN_PATH` environment variable, and the directory of the running executable.
pub fn resolve(pipeline: &Pipeline, plugin: &str) -> Result<PathBuf> {
    let is_path = plugin.contains('/')
        || plugin.contains(std::path::MAIN_SEPARATOR)
        || plugin.ends_with(std::env::consts::DLL_SUFFIX);
    if is_path {
        let path = pipeline.base_dir.join(plugin);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(Error::plugin(&path, "no such file"))
        };
    }
    let file = library_file_name(plugin);
    let mut dirs: Vec<PathBuf> = pipeline
        .plugin_path
        .iter()
        .map(|d| pipeline.base_dir.join(d))
        .collect();
    if let Some(env) = std::env::var_os("OUTCORE_PLUGIN_PATH") {
        dirs.extend(std::env::split_paths(&env));
    }
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_owned))
    {
        dirs.push(exe_dir);
    }
    for dir in &dirs {
        let candidate = dir.join(&file);
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    let searched: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    Err(Error::plugin(
        Path::new(&file),
        format!("not found; searched {}", searched.join(", ")),
    ))
}

const MESSAGE_CAP: usize = 4096;
const REPORT_CAP: usize = 1 << 20;

/// What a kernel's `finish` gave back.
#[derive(Debug, Default)]
pub struct Finished {
    /// Its JSON report, if any.
    pub report: Option<String>,
    /// Its results, in the order it put them.
    pub results: Vec<(String, Vec<u8>)>,
}

/// The host side of [`ResultWriter::put`]: copies one named result into the vector behind
/// `ctx`. Never unwinds (it is called from plugin code).
unsafe extern "C" fn put_result(
    ctx: *mut c_void,
    name: *const u8,
    name_len: u64,
    data: *const u8,
    data_len: u64,
) -> i32 {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: ctx is the vector `finish` passed, alive for the call; the plugin promised
        // `name_len` and `data_len` readable bytes.
        let results = unsafe { &mut *ctx.cast::<Vec<(String, Vec<u8>)>>() };
        let name = unsafe { bytes_at(name, name_len) };
        let Ok(name) = std::str::from_utf8(name) else {
            return abi::STATUS_ERROR;
        };
        if name.is_empty()
            || name.len() >= abi::COUNTER_NAME_LEN
            || results.iter().any(|(n, _)| n == name)
        {
            return abi::STATUS_ERROR;
        }
        let data = unsafe { bytes_at(data, data_len) };
        let mut copy = Vec::new();
        if copy.try_reserve_exact(data.len()).is_err() {
            return abi::STATUS_ERROR;
        }
        copy.extend_from_slice(data);
        results.push((name.to_owned(), copy));
        abi::STATUS_OK
    }))
    .unwrap_or(abi::STATUS_ERROR)
}

/// `len` bytes at `ptr`; empty for a null pointer.
///
/// # Safety
/// `ptr` must be valid for `len` bytes, or null.
unsafe fn bytes_at<'a>(ptr: *const u8, len: u64) -> &'a [u8] {
    if ptr.is_null() || len == 0 {
        &[]
    } else {
        unsafe { std::slice::from_raw_parts(ptr, len as usize) }
    }
}

/// A loaded, initialised kernel instance.
pub struct HostKernel {
    /// The kernel's name in the pipeline.
    pub name: String,
    /// The library it came from.
    pub path: PathBuf,
    /// What its init declared.
    pub spec: KernelSpec,
    root: KernelRoot,
    state: *mut c_void,
    // Dropped after `state` is released (see Drop).
    _library: libloading::Library,
}

// SAFETY: the ABI requires kernel state to be usable from any thread at once (the safe
// `Kernel` trait is `Send + Sync`); the host never mutates it.
unsafe impl Send for HostKernel {}
unsafe impl Sync for HostKernel {}

impl Drop for HostKernel {
    fn drop(&mut self) {
        // SAFETY: state came from this root's init and is released exactly once.
        unsafe { (self.root.drop_state)(self.state) }
    }
}

fn status_to_result(status: i32, message: &[u8]) -> std::result::Result<(), String> {
    let text = String::from_utf8_lossy(message).into_owned();
    match status {
        abi::STATUS_OK => Ok(()),
        abi::STATUS_ERROR => Err(text),
        abi::STATUS_PANIC => Err(if text.is_empty() {
            "panicked".to_owned()
        } else {
            text
        }),
        other => Err(format!("unknown status code {other}: {text}")),
    }
}

/// Calls an entry point with a fresh error buffer and maps its status.
fn call(f: impl FnOnce(*mut ErrorBuf) -> i32) -> std::result::Result<(), String> {
    let mut bytes = [0u8; MESSAGE_CAP];
    let mut err = ErrorBuf {
        ptr: bytes.as_mut_ptr(),
        cap: MESSAGE_CAP as u64,
        len: 0,
    };
    let status = f(&mut err);
    let len = (err.len as usize).min(MESSAGE_CAP);
    status_to_result(status, &bytes[..len])
}

fn cpu_ref(bytes: &[u8]) -> DataRef {
    DataRef {
        ptr: bytes.as_ptr(),
        location: abi::LOCATION_CPU,
        device: 0,
        size: bytes.len() as u64,
    }
}

/// A plugin library opened and checked against this host's ABI, not yet initialised: what
/// [`Plugin::out_of_core`] asks before [`Plugin::init`] makes it a [`HostKernel`].
pub struct Plugin {
    name: String,
    path: PathBuf,
    root: KernelRoot,
    library: libloading::Library,
}

/// The texts `init` (and `out_of_core` before it) receive.
#[derive(Clone, Copy, Debug)]
pub struct InitTexts<'a> {
    /// The kernel's `config` object, serialized.
    pub config: &'a str,
    /// The manifest's `application` object, serialized.
    pub application: &'a str,
    /// The pipeline's `parameters` object, serialized.
    pub parameters: &'a str,
}

impl InitTexts<'_> {
    fn args(&self, name: &str) -> abi::InitArgs {
        abi::InitArgs {
            config_json: self.config.as_ptr(),
            config_len: self.config.len() as u64,
            application_json: self.application.as_ptr(),
            application_len: self.application.len() as u64,
            name: name.as_ptr(),
            name_len: name.len() as u64,
            parameters_json: self.parameters.as_ptr(),
            parameters_len: self.parameters.len() as u64,
        }
    }
}

impl Plugin {
    /// Opens `path` for the kernel called `name` and checks its ABI version and layout.
    pub fn open(name: &str, path: &Path) -> Result<Plugin> {
        let fail = |m: String| Error::plugin(path, m);
        // SAFETY: loading a library runs its initialisers; plugins are trusted code by design.
        let library = unsafe { libloading::Library::new(path) }
            .map_err(|e| fail(format!("cannot load: {e}")))?;
        // SAFETY: the symbol's type is fixed by the ABI's frozen contract.
        let root_fn = unsafe { library.get::<abi::RootFn>(abi::ROOT_SYMBOL) }.map_err(|_| {
            fail("missing symbol outcore_kernel_root: not an outcore kernel plugin (forgot export_kernel!?)".into())
        })?;
        // SAFETY: the root function takes nothing and returns a pointer to static data.
        let root_ptr = unsafe { root_fn() };
        if root_ptr.is_null() {
            return Err(fail("outcore_kernel_root returned null".into()));
        }
        // Read the frozen prefix first: a root of another version may have another layout.
        // SAFETY: every version's root begins with these two fields.
        let (version, layout) = unsafe {
            let p = root_ptr.cast::<u8>();
            (
                p.cast::<u32>().read_unaligned(),
                p.add(8).cast::<u64>().read_unaligned(),
            )
        };
        if version != abi::ABI_VERSION {
            return Err(fail(format!(
                "built for kernel ABI version {version}, this outcore speaks version {}; rebuild the plugin against this outcore-kernel-api",
                abi::ABI_VERSION
            )));
        }
        if layout != abi::LAYOUT_HASH {
            return Err(fail(format!(
                "ABI version {version} matches but the layout hash {layout:016x} differs from the host's {:016x}; the plugin was built against a modified outcore-kernel-api",
                abi::LAYOUT_HASH
            )));
        }
        // SAFETY: version and layout match, so the root has this layout.
        let root = unsafe { *root_ptr };
        Ok(Plugin {
            name: name.to_owned(),
            path: path.to_owned(),
            root,
            library,
        })
    }

    /// The kernel's name in the pipeline.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// What the kernel asks to change for a run whose static data is larger than the RAM
    /// cache (see `outcore_kernel_api::out_of_core`).
    pub fn out_of_core(&self, texts: &InitTexts<'_>) -> Result<OutOfCore> {
        let args = texts.args(&self.name);
        let mut info = std::mem::MaybeUninit::<abi::OutOfCoreInfo>::zeroed();
        let mut why = [0u8; MESSAGE_CAP];
        let mut why_buf = ErrorBuf {
            ptr: why.as_mut_ptr(),
            cap: MESSAGE_CAP as u64,
            len: 0,
        };
        let failed = |m: String| Error::Kernel {
            kernel: self.name.clone(),
            during: "out_of_core".into(),
            message: m,
        };
        // SAFETY: all pointers are valid for the call.
        call(|err| unsafe { (self.root.out_of_core)(&args, info.as_mut_ptr(), &mut why_buf, err) })
            .map_err(failed)?;
        // SAFETY: zeroed is a valid value of this plain struct, and the call only wrote it.
        let info = unsafe { info.assume_init() };
        match Raise::from_info(&info).map_err(failed)? {
            Some(raise) => Ok(OutOfCore::Raise(raise)),
            None if why_buf.len > 0 => {
                let len = (why_buf.len as usize).min(MESSAGE_CAP);
                Ok(OutOfCore::Keep(
                    String::from_utf8_lossy(&why[..len]).into_owned(),
                ))
            }
            None => Ok(OutOfCore::Nothing),
        }
    }

    /// Initialises the kernel and validates what it declared.
    pub fn init(self, texts: &InitTexts<'_>) -> Result<HostKernel> {
        let Plugin {
            name,
            path,
            root,
            library,
        } = self;
        let args = texts.args(&name);
        let mut info = std::mem::MaybeUninit::<KernelInfo>::zeroed();
        let mut state: *mut c_void = std::ptr::null_mut();
        // SAFETY: all pointers are valid for the call.
        call(|err| unsafe { (root.init)(&args, info.as_mut_ptr(), &mut state, err) }).map_err(
            |m| Error::Kernel {
                kernel: name.clone(),
                during: "init".into(),
                message: m,
            },
        )?;
        // SAFETY: init succeeded, so it filled `info` (zeroed otherwise, which is also valid).
        let info = unsafe { info.assume_init() };
        let spec = match spec_from_info(&info) {
            Ok(spec) => spec,
            Err(m) => {
                // SAFETY: state came from this init and is not used again.
                unsafe { (root.drop_state)(state) };
                return Err(Error::plugin(
                    &path,
                    format!("kernel {name:?}: init declared {m}"),
                ));
            }
        };
        Ok(HostKernel {
            name,
            path,
            spec,
            root,
            state,
            _library: library,
        })
    }
}

impl HostKernel {
    /// Opens `path`, checks its ABI, and initialises it with `config`, the manifest's
    /// `application` JSON and the pipeline's `parameters` ([`Plugin::open`], then
    /// [`Plugin::init`]).
    pub fn load(
        name: &str,
        path: &Path,
        config: &str,
        application: &str,
        parameters: &str,
    ) -> Result<HostKernel> {
        Plugin::open(name, path)?.init(&InitTexts {
            config,
            application,
            parameters,
        })
    }

    /// Runs the queue filter over `count` items in `items`, writing one chunk id per item.
    pub fn queue_filter(
        &self,
        items: &[u8],
        chunk_ids: &mut [u32],
    ) -> std::result::Result<(), String> {
        let r = cpu_ref(items);
        // SAFETY: `items` and `chunk_ids` outlive the call; chunk_ids has one slot per item.
        call(|err| unsafe {
            (self.root.queue_filter)(
                self.state,
                &r,
                chunk_ids.len() as u64,
                chunk_ids.as_mut_ptr(),
                err,
            )
        })
    }

    /// Runs one task.
    pub fn execute(
        &self,
        desc: &abi::TaskDesc,
        sink: &mut dyn OutputSink,
    ) -> std::result::Result<Executed, String> {
        let mut ctx: &mut dyn OutputSink = sink;
        let mut writer = OutputWriter {
            ctx: (&mut ctx as *mut &mut dyn OutputSink).cast(),
            reserve: reserve_trampoline,
            unreserve: unreserve_trampoline,
            source_state: abi::SOURCE_MORE,
            reserved: 0,
            progress_done: 0,
            progress_total: 0,
        };
        // SAFETY: desc, its buffers and the writer outlive the call.
        call(|err| unsafe { (self.root.execute)(self.state, desc, &mut writer, err) })?;
        let source = match writer.source_state {
            abi::SOURCE_DONE => SourceState::Done,
            abi::SOURCE_WAIT => SourceState::Waiting,
            _ => SourceState::More,
        };
        let progress =
            (writer.progress_total > 0).then_some((writer.progress_done, writer.progress_total));
        Ok(Executed { source, progress })
    }

    /// Runs the post filter over the items of one output port.
    pub fn post_filter(
        &self,
        port: usize,
        items: &[u8],
        destinations: &mut [u32],
    ) -> std::result::Result<(), String> {
        let r = cpu_ref(items);
        // SAFETY: as for queue_filter.
        call(|err| unsafe {
            (self.root.post_filter)(
                self.state,
                port as u32,
                &r,
                destinations.len() as u64,
                destinations.as_mut_ptr(),
                err,
            )
        })
    }

    /// Asks for the end-of-run report and the kernel's results (named byte strings).
    pub fn finish(&self) -> std::result::Result<Finished, String> {
        let mut bytes = vec![0u8; REPORT_CAP];
        let mut report = ErrorBuf {
            ptr: bytes.as_mut_ptr(),
            cap: REPORT_CAP as u64,
            len: 0,
        };
        let mut results: Vec<(String, Vec<u8>)> = Vec::new();
        let mut writer = ResultWriter {
            ctx: (&mut results as *mut Vec<(String, Vec<u8>)>).cast(),
            put: put_result,
        };
        // SAFETY: the buffers and the results vector outlive the call.
        call(|err| unsafe { (self.root.finish)(self.state, &mut report, &mut writer, err) })?;
        let len = (report.len as usize).min(REPORT_CAP);
        Ok(Finished {
            report: (len > 0).then(|| String::from_utf8_lossy(&bytes[..len]).into_owned()),
            results,
        })
    }

    /// Index of the port called `name`.
    pub fn port_index(&self, name: &str) -> Option<usize> {
        self.spec.ports.iter().position(|p| p.name == name)
    }
}

/// What a source reported after a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceState {
    /// Pump again when there is room.
    More,
    /// Do not pump until input has arrived.
    Waiting,
    /// Never pump again.
    Done,
}

/// What `execute` reported besides its outputs.
#[derive(Clone, Copy, Debug)]
pub struct Executed {
    /// The source state (meaningful for pumps).
    pub source: SourceState,
    /// Progress `(done, total)`, if the kernel reported it.
    pub progress: Option<(u64, u64)>,
}

/// Where the host collects a task's outputs; see [`crate::engine`].
pub trait OutputSink {
    /// Room for `count` more items on `port`, or `None` if the port does not exist.
    fn reserve(&mut self, port: usize, count: usize) -> Option<&mut [u8]>;

    /// Drops the last `count` items of the latest [`OutputSink::reserve`] on `port`, which
    /// the kernel did not write; false if the port does not exist or `count` is more than
    /// that reservation's items.
    fn unreserve(&mut self, port: usize, count: usize) -> bool;
}

unsafe extern "C" fn reserve_trampoline(ctx: *mut c_void, port: u32, count: u64) -> *mut u8 {
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: ctx is the `&mut &mut dyn OutputSink` built in `execute`, alive for the call.
        let sink = unsafe { &mut **ctx.cast::<&mut dyn OutputSink>() };
        match sink.reserve(port as usize, count as usize) {
            Some(slice) => slice.as_mut_ptr(),
            None => std::ptr::null_mut(),
        }
    }));
    result.unwrap_or(std::ptr::null_mut())
}

unsafe extern "C" fn unreserve_trampoline(ctx: *mut c_void, port: u32, count: u64) -> i32 {
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: as in `reserve_trampoline`.
        let sink = unsafe { &mut **ctx.cast::<&mut dyn OutputSink>() };
        sink.unreserve(port as usize, count as usize)
    }));
    match result {
        Ok(true) => abi::STATUS_OK,
        _ => abi::STATUS_ERROR,
    }
}

fn spec_from_info(info: &KernelInfo) -> std::result::Result<KernelSpec, String> {
    if info.port_count as usize > abi::MAX_PORTS {
        return Err(format!(
            "{} ports (at most {})",
            info.port_count,
            abi::MAX_PORTS
        ));
    }
    let mut ports: Vec<Port> = Vec::new();
    for p in &info.ports[..info.port_count as usize] {
        let end = p.name.iter().position(|&b| b == 0).unwrap_or(p.name.len());
        let name = std::str::from_utf8(&p.name[..end])
            .map_err(|_| "a port name that is not UTF-8".to_string())?
            .to_owned();
        if name.is_empty() || ports.iter().any(|q| q.name == name) {
            return Err(format!("an empty or duplicate port name {name:?}"));
        }
        if p.item_size == 0 {
            return Err(format!("port {name:?} with 0-byte items"));
        }
        let max_per_input = match p.bounded {
            0 => None,
            1 => Some(p.max_per_input),
            other => return Err(format!("port {name:?}: bounded is {other}, not 0 or 1")),
        };
        ports.push(Port {
            name,
            item_size: p.item_size,
            max_per_input,
        });
    }
    let processors = ProcessorSet {
        cpu: info.processors & abi::PROCESSOR_CPU != 0,
        gpu: info.processors & abi::PROCESSOR_GPU != 0,
    };
    if !processors.cpu && !processors.gpu {
        return Err("no processor implementation".into());
    }
    let preference = match info.preferred {
        abi::PREFER_NONE => Preference::None,
        abi::PREFER_CPU => Preference::Cpu,
        abi::PREFER_GPU => Preference::Gpu,
        other => return Err(format!("unknown processor preference {other}")),
    };
    let source = info.flags & abi::FLAG_SOURCE != 0;
    if info.input_item_size == 0 && !source {
        return Err("0-byte input items but is not a source".into());
    }
    let gpu = if processors.gpu {
        Some(gpu_program(&info.gpu, ports.len())?)
    } else {
        None
    };
    let counters = counters_of(info, &ports)?;
    Ok(KernelSpec {
        gpu,
        input_item_size: info.input_item_size,
        ports,
        processors,
        preference,
        min_batch_cpu: info.min_batch_cpu.max(1),
        min_batch_gpu: info.min_batch_gpu.max(1),
        max_batch_cpu: info.max_batch_cpu,
        max_batch_gpu: info.max_batch_gpu,
        source,
        serial: info.flags & abi::FLAG_SERIAL != 0,
        host_memory_bytes: info.host_memory_bytes,
        counters,
    })
}

/// The counters `init` declared, with the ports their rules name.
fn counters_of(
    info: &KernelInfo,
    ports: &[Port],
) -> std::result::Result<Vec<(String, Counter)>, String> {
    if info.counter_count as usize > abi::MAX_COUNTERS {
        return Err(format!(
            "{} counters (at most {})",
            info.counter_count,
            abi::MAX_COUNTERS
        ));
    }
    let mut counters: Vec<(String, Counter)> = Vec::new();
    for c in &info.counters[..info.counter_count as usize] {
        let end = c.name.iter().position(|&b| b == 0).unwrap_or(c.name.len());
        let name = std::str::from_utf8(&c.name[..end])
            .map_err(|_| "a counter name that is not UTF-8".to_string())?
            .to_owned();
        if name.is_empty() || counters.iter().any(|(n, _)| *n == name) {
            return Err(format!("an empty or duplicate counter name {name:?}"));
        }
        let port = || {
            ports
                .get(c.port as usize)
                .map(|p| p.name.clone())
                .ok_or_else(|| format!("counter {name:?} on port {} it does not have", c.port))
        };
        let counter = match c.rule {
            abi::COUNT_INPUT_ITEMS => Counter::InputItems,
            abi::COUNT_PORT_ITEMS => Counter::PortItems(port()?),
            abi::COUNT_INPUT_LESS_PORT => Counter::InputItemsLessPort(port()?),
            other => return Err(format!("counter {name:?} with unknown rule {other}")),
        };
        counters.push((name, counter));
    }
    Ok(counters)
}

/// Copies a declared GPU program out of the plugin's memory.
fn gpu_program(g: &abi::GpuProgram, ports: usize) -> std::result::Result<GpuKernel, String> {
    if g.wgsl.is_null() || g.wgsl_len == 0 {
        return Err("GPU support without WGSL source".into());
    }
    if g.workgroup_size == 0 {
        return Err("a GPU program with workgroup size 0".into());
    }
    // SAFETY: init promised `wgsl_len` bytes at `wgsl` and `params_len` words at `params`,
    // valid until drop_state; they are copied here.
    let wgsl = unsafe { std::slice::from_raw_parts(g.wgsl, g.wgsl_len as usize) };
    let wgsl = std::str::from_utf8(wgsl)
        .map_err(|_| "GPU program source that is not UTF-8".to_string())?
        .to_owned();
    let params = if g.params.is_null() || g.params_len == 0 {
        Vec::new()
    } else {
        unsafe { std::slice::from_raw_parts(g.params, g.params_len as usize) }.to_vec()
    };
    Ok(GpuKernel {
        wgsl,
        params,
        max_outputs: g.max_outputs[..ports].to_vec(),
        workgroup_size: g.workgroup_size,
    })
}
