//! The pipeline JSON: its schema, `--set` overrides, and validation that names the JSON path
//! of every problem. See `docs/pipeline.md` for the field reference.

use crate::error::{Error, Result};
use crate::memory_limit::MachineMemory;
use serde::Deserialize;
use serde_json::Value;
use std::path::{Path, PathBuf};

mod extends;
pub use extends::read_pipeline_json;

/// The paper's Table 1 for CPUs, as reconstructed in DESIGN.md.
pub const TABLE1_CPU: &[&str] = &[
    "P&C", "S&C", "P&N", "P&T", "P&!G", "S&N", "S&T&!G", "~P&N", "~P&C&!G", "~P&C", "S&!G",
    "~P&T&!G", "~P&!G", "P&G",
];

/// The paper's Table 1 for GPUs, as reconstructed in DESIGN.md.
pub const TABLE1_GPU: &[&str] = &[
    "P&N", "P&G", "S&G&!C", "P&C&!O", "P&T&!O", "P&!O", "P&O", "~P&G&!C", "~P&G", "~P&N", "~P&C",
    "~P&T", "~P", "S",
];

/// A parsed pipeline file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Settings every kernel shares (a seed, a sample count), given once and handed to each
    /// kernel's init beside its own `config`.
    #[serde(default)]
    pub parameters: serde_json::Map<String, Value>,
    /// Processors to run on.
    #[serde(default)]
    pub processors: Processors,
    /// Threads running queue filters; 0 = one per execution thread (CPU threads and GPUs).
    #[serde(default)]
    pub queueing_threads: usize,
    /// Outputs bound for a kernel whose queue filter has cost less than this many
    /// nanoseconds per item are queued by the thread that produced them, not through the
    /// job buffer; 0: never.
    #[serde(default = "default_queue_inline_below_ns")]
    pub queue_inline_below_ns: f64,
    /// Static-data cache budgets.
    #[serde(default)]
    pub cache: Cache,
    /// Transient-data pools.
    #[serde(default)]
    pub pools: Pools,
    /// How static data is read.
    #[serde(default)]
    pub storage: Storage,
    /// Extra directories to look for plugins in, relative to the pipeline file.
    #[serde(default)]
    pub plugin_path: Vec<String>,
    /// Directory holding `manifest.json` and chunk files, relative to the pipeline file.
    #[serde(default)]
    pub static_data: Option<String>,
    /// How to make the static data when it is not there yet (a command to run), said with
    /// the error that it is missing.
    #[serde(default)]
    pub static_data_hint: Option<String>,
    /// Kernel instances.
    pub kernels: Vec<KernelEntry>,
    /// Wiring of output ports to kernels.
    pub edges: Vec<Edge>,
    /// Scheduler category lists.
    #[serde(default)]
    pub scheduler: Scheduler,
    /// Directory of the pipeline file (not part of the JSON).
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The pipeline file's path (not part of the JSON).
    #[serde(skip)]
    pub source_path: PathBuf,
    /// The budgets given as `"auto"` or left out (`"cache.ram_bytes"`, `"pools.transient_bytes"`),
    /// which [`Pipeline::from_value`] sized from [`Pipeline::memory`].
    #[serde(skip)]
    pub auto_budgets: Vec<&'static str>,
    /// The memory the automatic budgets were sized from (`None`: it could not be read, and
    /// they took fixed defaults).
    #[serde(skip)]
    pub memory: Option<MachineMemory>,
    /// Whether the pipeline (its file or an override) gives `pools.spill_above_bytes`, so
    /// that a run out of core leaves it as it is.
    #[serde(skip)]
    pub spill_above_given: bool,
}

/// `processors`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Processors {
    /// CPU execution threads; 0 = one per available core.
    #[serde(default)]
    pub cpu_threads: usize,
    /// GPU processors: `"auto"` (every hardware adapter; the default), or a number (0 =
    /// none; software adapters such as lavapipe count when asked for by number).
    #[serde(default)]
    pub gpus: Gpus,
    /// Testing switch: each GPU behaves as lost when it starts its task number N (0-based),
    /// so its work goes back to the queues and the CPU threads finish the frame.
    #[serde(default)]
    pub gpu_fault_after_tasks: Option<u64>,
}

/// `processors.gpus`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Gpus {
    /// Every hardware adapter.
    #[default]
    Auto,
    /// Exactly this many adapters.
    Count(usize),
}

impl<'de> Deserialize<'de> for Gpus {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Count(usize),
            Word(String),
        }
        match Raw::deserialize(d)? {
            Raw::Count(n) => Ok(Gpus::Count(n)),
            Raw::Word(w) if w == "auto" => Ok(Gpus::Auto),
            Raw::Word(w) => w.parse().map(Gpus::Count).map_err(|_| {
                serde::de::Error::custom(format!(
                    "expected a number of GPUs or \"auto\", found {w:?}"
                ))
            }),
        }
    }
}

/// `cache`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cache {
    /// RAM budget for resident static chunks, in bytes (headers included).
    #[serde(default = "default_ram_bytes")]
    pub ram_bytes: u64,
    /// Per-GPU budget for resident static chunks in device memory.
    #[serde(default = "default_vram_bytes")]
    pub vram_bytes_per_gpu: u64,
}

fn default_vram_bytes() -> u64 {
    1 << 30
}

impl Default for Cache {
    fn default() -> Self {
        Cache {
            ram_bytes: default_ram_bytes(),
            vram_bytes_per_gpu: default_vram_bytes(),
        }
    }
}

/// `storage`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Storage {
    /// `"auto"` (default: bypass when the static data is larger than the RAM cache, else
    /// use), `"use"`, `"drop"` (fadvise DONTNEED after each read) or `"bypass"` (O_DIRECT).
    #[serde(default)]
    pub page_cache: crate::static_data::PageCache,
    /// Aggregate chunk-read bandwidth cap in MB/s; 0 = none.
    #[serde(default)]
    pub mbps: f64,
    /// Read the chunk with the most queued work ahead of need, on I/O threads, while the
    /// processors execute.
    #[serde(default = "yes")]
    pub prefetch: bool,
    /// Threads doing prefetch reads: how many reads may be in flight besides the
    /// processors' own.
    #[serde(default = "four")]
    pub io_threads: usize,
    /// With the RAM budget full, a prefetch may evict resident chunks that no queued item
    /// needs (never a pinned chunk or one with pending work).
    #[serde(default)]
    pub prefetch_evicts_idle: bool,
    /// When no queue in RAM holds a full batch for the asking processor and no prefetch is
    /// under way, a prefetch may evict resident chunks with under a quarter of its pending
    /// items (never a pinned chunk): the read a processor would soon start anyway, begun
    /// while there is still work in RAM.
    #[serde(default)]
    pub prefetch_when_dry: bool,
    /// When a processor finds no work in RAM, it starts reads of the next chunks in line on
    /// the I/O threads (up to `io_threads` in flight) and waits for one, instead of reading a
    /// single chunk itself: the reads a run ends with, mostly for a few paths each, go in
    /// parallel. A read ahead makes room only from chunks no queued item needs, and waits
    /// while a batch's worth of a small queue's kernel's items is still being queued.
    #[serde(default = "yes")]
    pub read_ahead_when_idle: bool,
    /// A chunk read is split into up to this many segments of at least 1 MiB, read
    /// concurrently; 1 = one sequential read.
    #[serde(default = "eight")]
    pub read_segments: usize,
    /// Which absent chunk to read when every queue that needs one is below its kernel's
    /// efficient batch: `"sweep"` (default) or `"largest"`.
    #[serde(default)]
    pub read_order: crate::scheduler::ReadOrder,
}

fn eight() -> usize {
    8
}

fn yes() -> bool {
    true
}

fn four() -> usize {
    4
}

impl Default for Storage {
    fn default() -> Self {
        Storage {
            page_cache: Default::default(),
            mbps: 0.0,
            prefetch: true,
            io_threads: four(),
            prefetch_evicts_idle: false,
            prefetch_when_dry: false,
            read_ahead_when_idle: true,
            read_segments: eight(),
            read_order: Default::default(),
        }
    }
}

/// `pools`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pools {
    /// Bytes of transient data (queued items, task buffers, outputs) the pool serves.
    /// Sources are not pumped while more than half of it is in use.
    #[serde(default = "default_transient_bytes")]
    pub transient_bytes: u64,
    /// Per GPU: device memory for a task's input and output items (the input gets a quarter,
    /// the raw and the compacted outputs three eighths each).
    #[serde(default = "default_gpu_transient_bytes")]
    pub gpu_transient_bytes: u64,
    /// Per GPU: device memory for compaction scratch (flags and prefix sums).
    #[serde(default = "default_gpu_scratch_bytes")]
    pub gpu_scratch_bytes: u64,
    /// Past this many bytes of transient data in RAM, queued blocks move to a spill file
    /// (0 = never); below `transient_bytes`, only from queues with 256 KiB or more to move.
    #[serde(default)]
    pub spill_above_bytes: u64,
    /// Directory of the spill file, relative to the pipeline file (default: the system
    /// temporary directory).
    #[serde(default)]
    pub spill_dir: Option<String>,
    /// The largest the spill file may grow before the run fails (default: nine tenths of
    /// its file system's free space when it is made).
    #[serde(default)]
    pub spill_max_bytes: Option<u64>,
}

fn default_gpu_transient_bytes() -> u64 {
    256 << 20
}

fn default_gpu_scratch_bytes() -> u64 {
    64 << 20
}

impl Default for Pools {
    fn default() -> Self {
        Pools {
            transient_bytes: default_transient_bytes(),
            gpu_transient_bytes: default_gpu_transient_bytes(),
            gpu_scratch_bytes: default_gpu_scratch_bytes(),
            spill_above_bytes: 0,
            spill_dir: None,
            spill_max_bytes: None,
        }
    }
}

/// What happens when a kernel returns an error or panics.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum OnError {
    /// Stop the run and exit with an error (default).
    #[default]
    Fail,
    /// Log the error, drop the kernel's pending work, and carry on without it.
    Disable,
}

/// One entry of `kernels`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KernelEntry {
    /// Name edges refer to.
    pub name: String,
    /// Plugin library: a bare name (`kv_source` -> `libkv_source.so`) or a path.
    pub plugin: String,
    /// Passed to the kernel's init as JSON.
    #[serde(default = "empty_object")]
    pub config: Value,
    /// Error policy.
    #[serde(default)]
    pub on_error: OnError,
    /// Restricts the kernel to some of the processor kinds it implements (`"cpu"`, `"gpu"`
    /// or `"both"`, the default): to measure one kind alone, or to keep work off one.
    #[serde(default)]
    pub processors: Option<KernelProcessors>,
}

/// `kernels[].processors`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KernelProcessors {
    /// CPU threads only.
    Cpu,
    /// GPU processors only.
    Gpu,
    /// Either.
    Both,
}

/// One entry of `edges`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Edge {
    /// `kernel.port`.
    pub from: String,
    /// Destination kernels; the post filter picks among them by index.
    pub to: Targets,
}

/// A single destination or a list of them.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum Targets {
    /// One kernel.
    One(String),
    /// Several kernels (possibly none: outputs are dropped).
    Many(Vec<String>),
}

impl Targets {
    /// The destinations as a list.
    pub fn as_slice(&self) -> &[String] {
        match self {
            Targets::One(s) => std::slice::from_ref(s),
            Targets::Many(v) => v,
        }
    }
}

/// `scheduler`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scheduler {
    /// Category list for CPU processors, highest priority first.
    #[serde(default = "default_cpu_table")]
    pub cpu: Vec<String>,
    /// Category list for GPU processors, highest priority first.
    #[serde(default = "default_gpu_table")]
    pub gpu: Vec<String>,
}

impl Default for Scheduler {
    fn default() -> Self {
        Scheduler {
            cpu: default_cpu_table(),
            gpu: default_gpu_table(),
        }
    }
}

fn default_queue_inline_below_ns() -> f64 {
    50.0
}
fn default_ram_bytes() -> u64 {
    1 << 30
}
fn default_transient_bytes() -> u64 {
    1 << 30
}
fn empty_object() -> Value {
    Value::Object(Default::default())
}
fn default_cpu_table() -> Vec<String> {
    TABLE1_CPU.iter().map(|s| s.to_string()).collect()
}
fn default_gpu_table() -> Vec<String> {
    TABLE1_GPU.iter().map(|s| s.to_string()).collect()
}

/// The most threads a run starts for one purpose (CPU processors, queueing, I/O, segments
/// of a read): far more than any machine has cores, few enough that the system can start
/// them.
pub const MAX_THREADS: usize = 1024;

impl Pipeline {
    /// Reads, overrides and parses a pipeline file. Structural validation (names, edges,
    /// categories) happens here; checks that need the plugins happen when they are loaded.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Pipeline> {
        let mut value = read_pipeline_json(path)?;
        for o in overrides {
            apply_override(&mut value, o).map_err(|m| Error::pipeline(path, "--set", m))?;
        }
        let mut pipeline = Self::from_value(value, path)?;
        pipeline.source_path = path.to_owned();
        pipeline.base_dir = path.parent().map(Path::to_owned).unwrap_or_default();
        Ok(pipeline)
    }

    /// Parses and validates a pipeline from a JSON value; `path` only names it in errors.
    /// The budgets that may be `"auto"` ([`AUTO_BUDGETS`]) and are, or are left out, are
    /// sized for this process's memory ([`MachineMemory::of_this_process`]).
    pub fn from_value(value: Value, path: &Path) -> Result<Pipeline> {
        Self::from_value_for(value, path, MachineMemory::of_this_process())
    }

    /// [`Pipeline::from_value`] with the automatic budgets sized for `memory`.
    pub fn from_value_for(
        mut value: Value,
        path: &Path,
        memory: Option<MachineMemory>,
    ) -> Result<Pipeline> {
        let auto = resolve_auto_budgets(&mut value, memory)
            .map_err(|(at, m)| Error::pipeline(path, &at, m))?;
        let spill_above_given = value["pools"].get("spill_above_bytes").is_some();
        let mut pipeline: Pipeline = serde_path_to_error::deserialize(value).map_err(|e| {
            let at = e.path().to_string();
            Error::pipeline(
                path,
                if at == "." { "" } else { &at },
                e.into_inner().to_string(),
            )
        })?;
        pipeline.validate(path)?;
        pipeline.auto_budgets = auto;
        pipeline.memory = memory;
        pipeline.spill_above_given = spill_above_given;
        Ok(pipeline)
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let err = |at: &str, msg: String| Err(Error::pipeline(path, at, msg));
        for (at, n) in [
            ("processors.cpu_threads", self.processors.cpu_threads),
            ("queueing_threads", self.queueing_threads),
            ("storage.io_threads", self.storage.io_threads),
            ("storage.read_segments", self.storage.read_segments),
        ] {
            if n > MAX_THREADS {
                return err(
                    at,
                    format!("{n} is more than {MAX_THREADS}, the most threads a run starts for one purpose"),
                );
            }
        }
        if !(self.storage.mbps >= 0.0 && self.storage.mbps.is_finite()) {
            return err(
                "storage.mbps",
                "must be 0 (no cap) or a positive rate".into(),
            );
        }
        if self.storage.prefetch && self.storage.io_threads == 0 {
            return err(
                "storage.io_threads",
                "must be at least 1 with prefetch on".into(),
            );
        }
        if !(1..=64).contains(&self.storage.read_segments) {
            return err(
                "storage.read_segments",
                format!("is {}; must be 1 to 64", self.storage.read_segments),
            );
        }
        if !(self.queue_inline_below_ns >= 0.0 && self.queue_inline_below_ns.is_finite()) {
            return err(
                "queue_inline_below_ns",
                "must be 0 (never) or a positive number of nanoseconds".into(),
            );
        }
        if self.cache.ram_bytes == 0 {
            return err("cache.ram_bytes", "must be positive".into());
        }
        if self.pools.transient_bytes == 0 {
            return err("pools.transient_bytes", "must be positive".into());
        }
        if self.kernels.is_empty() {
            return err("kernels", "the pipeline has no kernels".into());
        }
        for (i, k) in self.kernels.iter().enumerate() {
            if k.name.is_empty() || k.name.contains('.') {
                return err(
                    &format!("kernels[{i}].name"),
                    format!("{:?}: names must be non-empty and contain no '.'", k.name),
                );
            }
            if let Some(j) = self.kernels[..i].iter().position(|o| o.name == k.name) {
                return err(
                    &format!("kernels[{i}].name"),
                    format!("{:?} is already the name of kernels[{j}]", k.name),
                );
            }
            if !k.config.is_object() {
                return err(
                    &format!("kernels[{i}].config"),
                    "must be a JSON object".into(),
                );
            }
        }
        for (i, e) in self.edges.iter().enumerate() {
            let Some((kernel, port)) = e.from.split_once('.') else {
                return err(
                    &format!("edges[{i}].from"),
                    format!("{:?} is not of the form kernel.port", e.from),
                );
            };
            if self.kernel_index(kernel).is_none() {
                return err(
                    &format!("edges[{i}].from"),
                    format!("unknown kernel {kernel:?}"),
                );
            }
            if let Some(j) = self.edges[..i].iter().position(|o| o.from == e.from) {
                return err(
                    &format!("edges[{i}].from"),
                    format!("port {:?} is already wired by edges[{j}]", e.from),
                );
            }
            let _ = port;
            for (t, target) in e.to.as_slice().iter().enumerate() {
                if self.kernel_index(target).is_none() {
                    return err(
                        &format!("edges[{i}].to[{t}]"),
                        format!("unknown kernel {target:?}"),
                    );
                }
            }
        }
        for (kind, table) in [("cpu", &self.scheduler.cpu), ("gpu", &self.scheduler.gpu)] {
            for (i, c) in table.iter().enumerate() {
                if let Err(m) = crate::scheduler::Category::parse(c) {
                    return err(&format!("scheduler.{kind}[{i}]"), m);
                }
            }
        }
        Ok(())
    }

    /// Index of the kernel named `name`.
    pub fn kernel_index(&self, name: &str) -> Option<usize> {
        self.kernels.iter().position(|k| k.name == name)
    }

    /// Where the spill file goes.
    pub fn spill_dir(&self) -> PathBuf {
        match &self.pools.spill_dir {
            Some(d) => self.base_dir.join(d),
            None => std::env::temp_dir(),
        }
    }

    /// The static-data directory, resolved against the pipeline file's directory.
    pub fn static_data_dir(&self) -> Option<PathBuf> {
        self.static_data.as_ref().map(|d| self.base_dir.join(d))
    }
}

/// The budgets that may be `"auto"`, as `(section, key)`, in the order of
/// [`crate::memory_limit::auto_budgets`]'s pair: the RAM cache, the transient pool.
pub const AUTO_BUDGETS: [(&str, &str); 2] = [("cache", "ram_bytes"), ("pools", "transient_bytes")];

/// Replaces each of [`AUTO_BUDGETS`] that is `"auto"` or absent with its size for `memory`
/// (the fixed defaults when it is unknown), and returns their dotted names. Another string
/// is an error naming the key.
fn resolve_auto_budgets(
    value: &mut Value,
    memory: Option<MachineMemory>,
) -> std::result::Result<Vec<&'static str>, (String, String)> {
    let Some(root) = value.as_object_mut() else {
        return Ok(Vec::new());
    };
    let (cache, pool) = memory.map_or(
        (default_ram_bytes(), default_transient_bytes()),
        crate::memory_limit::auto_budgets,
    );
    let names = ["cache.ram_bytes", "pools.transient_bytes"];
    let mut auto = Vec::new();
    for (((section, key), bytes), name) in AUTO_BUDGETS.into_iter().zip([cache, pool]).zip(names) {
        let Some(map) = root
            .entry(section)
            .or_insert_with(empty_object)
            .as_object_mut()
        else {
            continue;
        };
        match map.get(key) {
            None => {}
            Some(Value::String(w)) if w == "auto" => {}
            Some(Value::String(w)) => {
                return Err((
                    name.to_owned(),
                    format!("{w:?}: expected a number of bytes or \"auto\""),
                ))
            }
            Some(_) => continue,
        }
        map.insert(key.to_owned(), bytes.into());
        auto.push(name);
    }
    Ok(auto)
}

/// Applies one `--set key.path=value` override. Path segments index objects by key, arrays
/// by number, and arrays of named objects (like `kernels`) by their `name`. The value is
/// parsed as JSON, or taken as a string when it is not valid JSON.
pub fn apply_override(root: &mut Value, assignment: &str) -> std::result::Result<(), String> {
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| format!("{assignment:?} is not of the form key.path=value"))?;
    let value = serde_json::from_str(raw).unwrap_or_else(|_| Value::String(raw.to_owned()));
    let segments: Vec<&str> = key.split('.').collect();
    if segments.iter().any(|s| s.is_empty()) {
        return Err(format!("{key:?}: empty path segment"));
    }
    let mut node = root;
    for (i, seg) in segments.iter().enumerate() {
        let last = i + 1 == segments.len();
        node = match node {
            Value::Object(map) => {
                if last {
                    map.insert(seg.to_string(), value);
                    return Ok(());
                }
                map.entry(seg.to_string()).or_insert_with(empty_object)
            }
            Value::Array(items) => {
                let index = match seg.parse::<usize>() {
                    Ok(n) if n < items.len() => n,
                    _ => items
                        .iter()
                        .position(|v| v.get("name").and_then(Value::as_str) == Some(seg))
                        .ok_or_else(|| format!("{key:?}: no element {seg:?}"))?,
                };
                if last {
                    items[index] = value;
                    return Ok(());
                }
                &mut items[index]
            }
            _ => {
                return Err(format!(
                    "{key:?}: {:?} is not an object or array",
                    segments[..i].join(".")
                ))
            }
        };
    }
    unreachable!("the loop returns at the last segment")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn override_by_kernel_name_and_index() {
        let mut v =
            json!({"kernels": [{"name": "a", "config": {}}, {"name": "b", "config": {"x": 1}}]});
        apply_override(&mut v, "kernels.b.config.x=5").unwrap();
        apply_override(&mut v, "kernels.0.config.y=\"s\"").unwrap();
        apply_override(&mut v, "cache.ram_bytes=100").unwrap();
        assert_eq!(v["kernels"][1]["config"]["x"], 5);
        assert_eq!(v["kernels"][0]["config"]["y"], "s");
        assert_eq!(v["cache"]["ram_bytes"], 100);
        assert!(apply_override(&mut v, "kernels.zz.config=1").is_err());
        assert!(apply_override(&mut v, "novalue").is_err());
    }

    #[test]
    fn auto_or_absent_budgets_are_sized_for_the_memory_and_numbers_are_kept() {
        let doc = |cache: Value, pools: Value| {
            json!({"cache": cache, "pools": pools,
                   "kernels": [{"name": "a", "plugin": "x"}], "edges": []})
        };
        let gib = MachineMemory {
            bytes: 1 << 30,
            limited: true,
        };
        let (cache, pool) = crate::memory_limit::auto_budgets(gib);
        let limit = Some(gib);
        let load = |v: Value, m| Pipeline::from_value_for(v, Path::new("p.json"), m);
        let p = load(doc(json!({"ram_bytes": "auto"}), json!({})), limit).unwrap();
        assert_eq!((p.cache.ram_bytes, p.pools.transient_bytes), (cache, pool));
        assert_eq!(p.auto_budgets, ["cache.ram_bytes", "pools.transient_bytes"]);
        let p = load(doc(json!({"ram_bytes": 12345}), json!({})), limit).unwrap();
        assert_eq!((p.cache.ram_bytes, p.pools.transient_bytes), (12345, pool));
        assert_eq!(p.auto_budgets, ["pools.transient_bytes"]);
        // Memory unknown: the fixed defaults.
        let p = load(doc(json!({}), json!({"transient_bytes": "auto"})), None).unwrap();
        assert_eq!(
            (p.cache.ram_bytes, p.pools.transient_bytes),
            (1 << 30, 1 << 30)
        );
        let e = load(doc(json!({"ram_bytes": "lots"}), json!({})), limit)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cache.ram_bytes")
                && e.contains("\"lots\": expected a number of bytes or \"auto\""),
            "{e}"
        );
    }

    #[test]
    fn default_tables_are_table1() {
        let p = Pipeline::from_value(
            json!({"kernels": [{"name": "a", "plugin": "x"}], "edges": []}),
            Path::new("p.json"),
        )
        .unwrap();
        assert_eq!(p.scheduler.cpu.len(), 14);
        assert_eq!(p.scheduler.gpu.len(), 14);
    }
}
