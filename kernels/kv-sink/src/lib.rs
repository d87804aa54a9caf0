//! `kv_sink`: folds the join's results into an order-independent checksum.
//!
//! Reports `{"items": N, "found": F, "checksum": "<16 hex digits>"}` at the end of the run.
//! No configuration keys; no output ports.
//!
//! ```json
//! {"name": "sink", "plugin": "kv_sink"}
//! ```

use kv_common::{fold, ResultItem};
use outcore_kernel_api::{export_kernel, InitContext, Kernel, KernelSpec, Outputs, Results, Task};
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct KvSink {
    items: AtomicU64,
    found: AtomicU64,
    checksum: AtomicU64,
}

impl Kernel for KvSink {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config =
            serde_json::from_str(ctx.config_json).map_err(|e| format!("config: {e}"))?;
        let sink = KvSink {
            items: AtomicU64::new(0),
            found: AtomicU64::new(0),
            checksum: AtomicU64::new(0),
        };
        Ok((
            sink,
            KernelSpec::new(std::mem::size_of::<ResultItem>() as u32),
        ))
    }

    fn execute(&self, task: &Task<'_>, _out: &mut Outputs<'_>) -> Result<(), String> {
        let results = task.items.cast::<ResultItem>()?;
        let sum = results
            .iter()
            .fold(0u64, |acc, r| acc.wrapping_add(fold(r)));
        let found: u64 = results.iter().map(|r| r.found).sum();
        self.items.fetch_add(results.len() as u64, Relaxed);
        self.found.fetch_add(found, Relaxed);
        self.checksum.fetch_add(sum, Relaxed);
        Ok(())
    }

    fn finish(&self, _results: &mut Results<'_>) -> Result<Option<String>, String> {
        Ok(Some(format!(
            r#"{{"items": {}, "found": {}, "checksum": "{:016x}"}}"#,
            self.items.load(Relaxed),
            self.found.load(Relaxed),
            self.checksum.load(Relaxed)
        )))
    }
}

export_kernel!(KvSink);
