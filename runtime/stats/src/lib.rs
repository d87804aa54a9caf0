//! `outcore-stats`: the statistics of one run (`--stats FILE.json`), as types.
//!
//! The runtime fills a [`RunStats`] at the end of a run and hands it back in its report;
//! front ends read it (time, rays, bytes read); `outcore report` reads it back from the file. docs/pipeline.md
//! documents each field. [`STATS_VERSION`] changes whenever a field changes meaning or goes
//! away; adding a field does not change it, and a reader fills what an older document lacks
//! with defaults.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Version of the schema this build writes.
pub const STATS_VERSION: u32 = 2;

/// The statistics document of one run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunStats {
    /// [`STATS_VERSION`] of the writer.
    pub version: u32,
    /// Run time in seconds.
    pub wall_seconds: f64,
    /// The run was cancelled before it finished.
    pub cancelled: bool,
    /// Every counter the kernels declared, summed by name over the kernels declaring it.
    pub counters: BTreeMap<String, u64>,
    /// The processors that ran.
    pub processors: Processors,
    /// Per kernel, by its name in the pipeline.
    pub kernels: BTreeMap<String, KernelStats>,
    /// Tasks picked per category, per processor kind (`cpu`, `gpu`), keyed `"NN CATEGORY"`.
    pub scheduler: BTreeMap<String, BTreeMap<String, u64>>,
    /// The RAM tier of the static-data cache.
    pub cache: CacheStats,
    /// The storage settings the run used.
    pub storage: StorageStats,
    /// The static data.
    pub static_data: StaticDataStats,
    /// What the automatic budgets were sized from.
    pub memory: MemoryStats,
    /// The transient pool.
    pub pool: PoolStats,
    /// The spill file.
    pub spill: SpillStats,
    /// What the runtime changed because the static data is larger than the RAM cache.
    pub out_of_core: OutOfCoreStats,
}

impl RunStats {
    /// The counter called `name`, summed over the kernels that declare it (0 when none does).
    pub fn counter(&self, name: &str) -> u64 {
        self.counters.get(name).copied().unwrap_or(0)
    }

    /// The document as JSON, as `--stats` writes it.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("statistics serialize")
    }

    /// Reads a statistics document, refusing one of another schema version.
    pub fn from_json(value: serde_json::Value) -> Result<RunStats, String> {
        let version = value.get("version").and_then(|v| v.as_u64());
        if version != Some(STATS_VERSION as u64) {
            return Err(match version {
                Some(v) => format!(
                    "statistics of schema version {v}; this build reads version {STATS_VERSION}"
                ),
                None => "not the statistics of a pipeline run (no schema version)".into(),
            });
        }
        serde_json::from_value(value).map_err(|e| format!("malformed statistics: {e}"))
    }
}

/// The processors of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Processors {
    /// CPU execution threads.
    pub cpu_threads: usize,
    /// GPU processors.
    pub gpus: usize,
    /// Per GPU.
    pub gpu: Vec<GpuStats>,
    /// Queueing threads, as resolved.
    pub queueing_threads: usize,
}

/// One GPU processor.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GpuStats {
    /// Its index among the GPUs.
    pub index: u32,
    /// The adapter's name.
    pub adapter: String,
    /// Tasks run.
    pub tasks: u64,
    /// Items taken in.
    pub items: u64,
    /// Seconds executing.
    pub execute_seconds: f64,
    /// Bytes of items uploaded.
    pub upload_bytes: u64,
    /// Seconds uploading items.
    pub upload_seconds: f64,
    /// Chunks uploaded to its VRAM tier.
    pub chunk_uploads: u64,
    /// Bytes of those chunks.
    pub chunk_upload_bytes: u64,
    /// Bytes read back.
    pub readback_bytes: u64,
    /// Seconds reading back.
    pub readback_seconds: f64,
    /// Most bytes its chunk tier held.
    pub vram_cache_peak_bytes: u64,
    /// Chunks its tier evicted.
    pub vram_cache_evictions: u64,
    /// Tasks handed back when it failed.
    pub requeued_tasks: u64,
    /// It failed (lost, out of memory) and retired.
    pub failed: bool,
}

/// One kernel.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KernelStats {
    /// On CPUs.
    pub cpu: KindStats,
    /// On GPUs.
    pub gpu: KindStats,
    /// Items emitted per port, by port name.
    pub ports: BTreeMap<String, u64>,
    /// The counters it declared, by name.
    pub counters: BTreeMap<String, u64>,
    /// Items its queue filter saw.
    pub queue_filter_items: u64,
    /// Seconds in its queue filter.
    pub queue_filter_seconds: f64,
    /// Of those items, the ones filtered by the thread that produced them.
    pub queue_filter_inline_items: u64,
    /// Host RAM it declared it holds.
    pub host_memory_bytes: u64,
    /// It was disabled by `on_error = "disable"`.
    pub disabled: bool,
    /// Items dropped because it was disabled.
    pub dropped_items: u64,
    /// Its own end-of-run report (JSON), or null.
    pub report: serde_json::Value,
}

impl KernelStats {
    /// Items taken in on both processor kinds.
    pub fn items_in(&self) -> u64 {
        self.cpu.items_in + self.gpu.items_in
    }
}

/// One kernel on one processor kind.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct KindStats {
    /// Tasks run.
    pub tasks: u64,
    /// Items taken in.
    pub items_in: u64,
    /// Items emitted.
    pub items_out: u64,
    /// Seconds executing.
    pub execute_seconds: f64,
    /// The same tasks by batch size, smallest first, non-empty buckets only.
    pub batches: Vec<BatchBucket>,
}

/// Tasks whose batches were above half of `max_items` and up to it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BatchBucket {
    /// The bucket's upper bound; `None` for the last bucket (everything larger).
    pub max_items: Option<u64>,
    /// Tasks in it.
    pub tasks: u64,
    /// Their items.
    pub items: u64,
    /// Their seconds executing.
    pub execute_seconds: f64,
}

/// The RAM tier of the static-data cache.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CacheStats {
    /// Its budget.
    pub ram_budget_bytes: u64,
    /// Acquires that found the chunk resident.
    pub hits: u64,
    /// Acquires that read it (prefetches included).
    pub misses: u64,
    /// Bytes read from storage.
    pub storage_bytes_read: u64,
    /// Chunks evicted.
    pub evictions: u64,
    /// Most bytes resident at once.
    pub peak_resident_bytes: u64,
    /// Seconds reading chunks.
    pub load_seconds: f64,
    /// Prefetch reads.
    pub prefetches: u64,
    /// Evictions made to prefetch.
    pub prefetch_evictions: u64,
}

/// The storage settings a run used.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StorageStats {
    /// The page-cache policy reads used (`auto` resolved).
    pub page_cache: String,
    /// The bandwidth cap in MB/s (0: none).
    pub mbps: f64,
    /// Prefetch on.
    pub prefetch: bool,
    /// I/O threads.
    pub io_threads: usize,
    /// Prefetches may evict idle chunks.
    pub prefetch_evicts_idle: bool,
    /// Prefetch when no queue in RAM holds a full batch.
    pub prefetch_when_dry: bool,
    /// Idle processors read ahead.
    pub read_ahead_when_idle: bool,
    /// Segments a chunk read is split into.
    pub read_segments: usize,
    /// The read order (as the pipeline names it).
    pub read_order: serde_json::Value,
}

/// What the runtime changed because the static data is larger than the RAM cache: the
/// parameters the kernels asked to raise, and the spill threshold and pool it set for them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OutOfCoreStats {
    /// The static data is larger than the RAM cache.
    pub data_larger_than_cache: bool,
    /// The parameters the kernels asked for were raised.
    pub raised: bool,
    /// The raised parameters, by name, with their values (empty where nothing was raised).
    pub parameters: BTreeMap<String, u64>,
    /// The spill threshold set for the raise.
    pub spill_above_bytes: Option<u64>,
    /// The transient pool, where an `"auto"` pool was made smaller for the raise to fit.
    pub transient_bytes: Option<u64>,
    /// Why nothing was raised, for data larger than the cache.
    pub why: Option<String>,
}

/// The static data of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StaticDataStats {
    /// Chunks.
    pub chunks: usize,
    /// Their resident bytes.
    pub bytes: u64,
    /// Bytes read from storage per byte of static data.
    pub storage_bytes_read_per_data_byte: f64,
}

/// What the automatic budgets were sized from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MemoryStats {
    /// The memory limit or the RAM; `None` when unknown.
    pub bytes: Option<u64>,
    /// The bytes are a cgroup's limit.
    pub limited: Option<bool>,
    /// The dotted names of the budgets that were `"auto"` or absent.
    pub auto_budgets: Vec<String>,
}

/// The transient pool.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PoolStats {
    /// Its capacity.
    pub capacity_bytes: u64,
    /// Most bytes in use at once.
    pub peak_in_use_bytes: u64,
    /// Buffers allocated.
    pub allocations: u64,
    /// Buffers reused.
    pub reuses: u64,
    /// Requests past the capacity.
    pub over_capacity_requests: u64,
}

/// The spill file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpillStats {
    /// Queued bytes past which queues spill.
    pub threshold_bytes: u64,
    /// Bytes written.
    pub bytes_written: u64,
    /// Bytes read back.
    pub bytes_read: u64,
    /// Bytes taken from memory while their block was being written.
    pub bytes_taken_while_writing: u64,
    /// The file's largest size.
    pub peak_file_bytes: u64,
    /// Reads that brought blocks back.
    pub read_calls: u64,
    /// Seconds tasks waited for them, summed over threads.
    pub read_wait_seconds: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_document_round_trips_and_another_version_is_refused() {
        let mut s = RunStats {
            version: STATS_VERSION,
            wall_seconds: 1.5,
            ..Default::default()
        };
        s.counters.insert("rays".into(), 42);
        s.kernels.insert("k".into(), KernelStats::default());
        let back = RunStats::from_json(s.to_json()).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.counter("rays"), 42);
        assert_eq!(back.counter("none"), 0);
        let mut old = s.to_json();
        old["version"] = 0.into();
        assert!(RunStats::from_json(old).unwrap_err().contains("version 0"));
        let e = RunStats::from_json(serde_json::json!({"engine": "incore"})).unwrap_err();
        assert!(e.contains("no schema version"), "{e}");
    }
}
