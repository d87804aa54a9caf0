//! `kv_lookup`: looks keys up in the sorted key/value chunks of the static data.
//!
//! Its queue filter sends each key to the queue of the chunk whose key range holds it (from
//! the manifest's `application.kv.ranges`), so a chunk is read once for a whole batch of
//! keys. Each task binary-searches its chunk and emits one [`kv_common::ResultItem`] per key
//! on port `results`.
//!
//! | key | type | meaning | default |
//! |---|---|---|---|
//! | `min_batch` | integer | smallest efficient batch: smaller queues are tagged S, so the scheduler lets them grow before reading their chunk | keys per chunk range (reading a chunk is worth it once the batch is as large as the chunk) |
//!
//! ```json
//! {"name": "lookup", "plugin": "kv_lookup"}
//! ```

use kv_common::{KeyItem, ResultItem};
use outcore_kernel_api::{export_kernel, InitContext, Items, Kernel, KernelSpec, Outputs, Task};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    min_batch: Option<u32>,
}

struct KvLookup {
    /// Exclusive upper key of each chunk, ascending.
    upper: Vec<u64>,
}

impl Kernel for KvLookup {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let c: Config =
            serde_json::from_str(ctx.config_json).map_err(|e| format!("config: {e}"))?;
        let app: serde_json::Value =
            serde_json::from_str(ctx.application_json).map_err(|e| e.to_string())?;
        let ranges = app["kv"]["ranges"]
            .as_array()
            .ok_or("the static data has no kv.ranges: make it with kv-gen")?;
        let mut upper = Vec::with_capacity(ranges.len());
        for r in ranges {
            let hi = r[1]
                .as_u64()
                .ok_or("kv.ranges entries must be [lo, hi] integers")?;
            if upper.last().is_some_and(|&prev| prev >= hi) {
                return Err("kv.ranges must ascend".into());
            }
            upper.push(hi);
        }
        let keys_per_chunk = upper.last().map_or(1, |&hi| hi / upper.len() as u64);
        let min_batch = c
            .min_batch
            .unwrap_or(keys_per_chunk.clamp(1, u32::MAX as u64) as u32);
        let spec = KernelSpec::new(std::mem::size_of::<KeyItem>() as u32)
            .port_at_most("results", std::mem::size_of::<ResultItem>() as u32, 1)
            .cpu_batch(min_batch, 1 << 20);
        Ok((KvLookup { upper }, spec))
    }

    fn queue_filter(&self, items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        for (item, id) in items.cast::<KeyItem>()?.iter().zip(chunk_ids) {
            let chunk = self.upper.partition_point(|&hi| hi <= item.key);
            if chunk == self.upper.len() {
                return Err(format!(
                    "key {} lies beyond the data set's key space",
                    item.key
                ));
            }
            *id = chunk as u32;
        }
        Ok(())
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let pairs: &[[u64; 2]] = outcore_kernel_api::Items::new(task.static_data, 16).cast()?;
        let results: Vec<ResultItem> = task
            .items
            .cast::<KeyItem>()?
            .iter()
            .map(|k| match pairs.binary_search_by_key(&k.key, |p| p[0]) {
                Ok(i) => ResultItem {
                    index: k.index,
                    key: k.key,
                    value: pairs[i][1],
                    found: 1,
                },
                Err(_) => ResultItem {
                    index: k.index,
                    key: k.key,
                    value: 0,
                    found: 0,
                },
            })
            .collect();
        out.extend(0, &results)
    }
}

export_kernel!(KvLookup);
