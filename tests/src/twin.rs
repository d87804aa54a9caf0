//! Runs a kernel plugin's CPU implementation and its GPU implementation on the same items,
//! outside the engine: for the tests that compare the two and for the ray-throughput
//! benchmark (`outcore-bench-rays`).

use outcore_kernel_api::abi::{DataRef, TaskDesc, LOCATION_CPU};
use outcore_kernel_api::NO_STATIC_DATA;
use outcore_runtime::cache::Cache;
use outcore_runtime::gpu::{self, ChunkArg, Gpu, GpuCount, GpuSettings};
use outcore_runtime::plugin::{HostKernel, OutputSink};
use outcore_runtime::static_data::StaticData;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// The first GPU adapter, software ones included, for tests. `None` (with a note on stderr)
/// when there is none, except under `CI=true`, where a missing adapter is a failure: CI
/// installs Mesa's lavapipe so that every GPU test runs for real.
pub fn require_adapter(what: &str) -> bool {
    let instance = wgpu_probe();
    if instance {
        return true;
    }
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{what}: no GPU adapter, and CI=true requires one (install mesa-vulkan-drivers)");
    }
    eprintln!("{what}: no GPU adapter on this machine; skipped (CI runs it on lavapipe)");
    false
}

fn wgpu_probe() -> bool {
    let settings = GpuSettings {
        count: GpuCount::Exactly(1),
        cache_bytes: 1 << 20,
        transient_bytes: 1 << 20,
        scratch_bytes: 1 << 20,
        fault_after_tasks: None,
    };
    gpu::open(&settings, &[]).is_ok()
}

/// One kernel loaded twice over: its plugin for the CPU, its WGSL on one GPU.
pub struct Twin {
    /// The plugin.
    pub kernel: HostKernel,
    /// The device.
    pub gpu: Gpu,
    cache: Cache,
}

struct Sink {
    sizes: Vec<usize>,
    bufs: Vec<Vec<u8>>,
    /// Per port: items of the latest reservation that may still be given back.
    reserved: Vec<usize>,
}

impl OutputSink for Sink {
    fn reserve(&mut self, port: usize, count: usize) -> Option<&mut [u8]> {
        let size = *self.sizes.get(port)?;
        let b = &mut self.bufs[port];
        let at = b.len();
        b.resize(at + count * size, 0);
        self.reserved[port] = count;
        Some(&mut b[at..])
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
        let b = &mut self.bufs[port];
        b.truncate(b.len() - count * size);
        true
    }
}

fn cpu_ref(bytes: &[u8]) -> DataRef {
    DataRef {
        ptr: if bytes.is_empty() {
            std::ptr::null()
        } else {
            bytes.as_ptr()
        },
        location: LOCATION_CPU,
        device: 0,
        size: bytes.len() as u64,
    }
}

impl Twin {
    /// Loads plugin `plugin` (e.g. `pt_ray_trace`) from `plugin_dir` for the scene in
    /// `static_dir` and opens the first adapter with `transient_bytes` of transient buffers.
    pub fn new(
        plugin_dir: &Path,
        plugin: &str,
        static_dir: &Path,
        transient_bytes: u64,
    ) -> Result<Twin, String> {
        Twin::on_adapter(plugin_dir, plugin, static_dir, transient_bytes, 0)
    }

    /// As [`Twin::new`], on adapter number `adapter` (hardware adapters first); an error when
    /// the machine has no such adapter.
    pub fn on_adapter(
        plugin_dir: &Path,
        plugin: &str,
        static_dir: &Path,
        transient_bytes: u64,
        adapter: usize,
    ) -> Result<Twin, String> {
        let data = StaticData::open(static_dir).map_err(|e| e.to_string())?;
        let lib = plugin_dir.join(format!(
            "{}{plugin}{}",
            std::env::consts::DLL_PREFIX,
            std::env::consts::DLL_SUFFIX
        ));
        let kernel = HostKernel::load(plugin, &lib, "{}", &data.application_json, "{}")
            .map_err(|e| e.to_string())?;
        let settings = GpuSettings {
            count: GpuCount::Exactly(adapter + 1),
            cache_bytes: 1 << 30,
            transient_bytes,
            scratch_bytes: transient_bytes / 4,
            fault_after_tasks: None,
        };
        let gpu = gpu::open(&settings, &[(plugin, &kernel.spec)])?
            .pop()
            .ok_or("no adapter")?;
        let cache = Cache::new(Arc::new(data), 1 << 30).map_err(|e| e.to_string())?;
        Ok(Twin { kernel, gpu, cache })
    }

    /// The items grouped by the chunk the kernel's queue filter sends them to.
    pub fn queue(&self, items: &[u8]) -> BTreeMap<u32, Vec<u8>> {
        let size = self.kernel.spec.input_item_size as usize;
        let mut ids = vec![0u32; items.len() / size];
        self.kernel
            .queue_filter(items, &mut ids)
            .expect("queue filter");
        let mut out: BTreeMap<u32, Vec<u8>> = BTreeMap::new();
        for (item, id) in items.chunks_exact(size).zip(ids) {
            out.entry(id).or_default().extend_from_slice(item);
        }
        out
    }

    fn count(&self, items: &[u8]) -> u64 {
        (items.len() / self.kernel.spec.input_item_size as usize) as u64
    }

    /// Each port's outputs of the CPU implementation on `items` of queue `chunk`.
    pub fn cpu(&self, chunk: u32, items: &[u8]) -> Vec<Vec<u8>> {
        let guard = (chunk != NO_STATIC_DATA).then(|| self.cache.acquire(chunk).expect("chunk"));
        let payload = guard.as_ref().map_or(&[][..], |g| g.payload());
        let desc = TaskDesc {
            task_id: 0,
            processor_kind: 0,
            processor_index: 0,
            chunk,
            pump: 0,
            items: cpu_ref(items),
            item_count: self.count(items),
            static_data: cpu_ref(payload),
        };
        let sizes: Vec<usize> = self
            .kernel
            .spec
            .ports
            .iter()
            .map(|p| p.item_size as usize)
            .collect();
        let mut sink = Sink {
            bufs: vec![Vec::new(); sizes.len()],
            reserved: vec![0; sizes.len()],
            sizes,
        };
        self.kernel.execute(&desc, &mut sink).expect("CPU execute");
        sink.bufs
    }

    /// Each port's outputs of the GPU implementation on `items` of queue `chunk`.
    pub fn gpu(&self, chunk: u32, items: &[u8]) -> Result<Vec<Vec<u8>>, String> {
        let guard = (chunk != NO_STATIC_DATA && !self.gpu.holds(chunk))
            .then(|| self.cache.acquire(chunk).expect("chunk"));
        let arg = match (chunk, &guard) {
            (NO_STATIC_DATA, _) => ChunkArg::None,
            (c, Some(g)) => ChunkArg::Upload(c, g.payload()),
            (c, None) => ChunkArg::Resident(c),
        };
        self.gpu
            .execute(0, arg, &self.cache, items, self.count(items))
            .map(|o| o.ports)
            .map_err(|e| format!("{e:?}"))
    }
}
