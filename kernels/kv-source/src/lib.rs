//! `kv_source`: emits the join example's key stream.
//!
//! A source kernel: each pump task emits the next `batch` keys of the stream
//! ([`kv_common::key_at`]) on port `keys` until `keys` keys have been emitted.
//!
//! | key | type | meaning | default |
//! |---|---|---|---|
//! | `keys` | integer | keys in the stream | 1000000 |
//! | `key_space` | integer | keys are uniform over `0..key_space` | the manifest's `kv.key_space` |
//! | `seed` | integer | seed of the stream | 1 |
//! | `batch` | integer | keys per pump task | 65536 |
//!
//! ```json
//! {"name": "source", "plugin": "kv_source", "config": {"keys": 1000000, "seed": 1}}
//! ```

use kv_common::{key_at, KeyItem};
use outcore_kernel_api::{export_kernel, InitContext, Kernel, KernelSpec, Outputs, Task};
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    #[serde(default = "default_keys")]
    keys: u64,
    key_space: Option<u64>,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default = "default_batch")]
    batch: u64,
}

fn default_keys() -> u64 {
    1_000_000
}
fn default_seed() -> u64 {
    1
}
fn default_batch() -> u64 {
    65536
}

struct KvSource {
    keys: u64,
    key_space: u64,
    seed: u64,
    batch: u64,
    next: AtomicU64,
}

impl Kernel for KvSource {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let c: Config =
            serde_json::from_str(ctx.config_json).map_err(|e| format!("config: {e}"))?;
        let app: serde_json::Value =
            serde_json::from_str(ctx.application_json).map_err(|e| e.to_string())?;
        let key_space = c
            .key_space
            .or_else(|| app["kv"]["key_space"].as_u64())
            .ok_or("config: key_space is not set and the static data has no kv.key_space")?;
        if key_space == 0 || c.batch == 0 {
            return Err("config: key_space and batch must be positive".into());
        }
        let spec = KernelSpec::new(0)
            .port_at_most("keys", std::mem::size_of::<KeyItem>() as u32, 0)
            .source();
        Ok((
            KvSource {
                keys: c.keys,
                key_space,
                seed: c.seed,
                batch: c.batch,
                next: AtomicU64::new(0),
            },
            spec,
        ))
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        if !task.pump {
            return Err("kv_source takes no input items".into());
        }
        let start = self
            .next
            .fetch_add(self.batch, Ordering::Relaxed)
            .min(self.keys);
        let end = (start + self.batch).min(self.keys);
        let items: Vec<KeyItem> = (start..end)
            .map(|index| KeyItem {
                key: key_at(self.seed, index, self.key_space),
                index,
            })
            .collect();
        out.extend(0, &items)?;
        if end >= self.keys {
            out.source_done();
        }
        Ok(())
    }
}

export_kernel!(KvSource);
