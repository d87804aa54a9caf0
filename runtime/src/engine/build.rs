//! `Engine::build`: loads the plugins and the static data, raises what the kernels ask for
//! where the data is larger than the RAM cache, initialises the kernels, checks the wiring,
//! opens the GPUs, and weighs the run's memory budgets against the process's limit.

use super::*;
use crate::plugin::{InitTexts, Plugin};

impl Engine {
    /// Loads everything a pipeline names and checks that it fits together.
    pub fn build(mut pipeline: Pipeline) -> Result<Engine> {
        let file = pipeline.source_path.clone();
        let data = match pipeline.static_data_dir() {
            Some(dir) => {
                let data = StaticData::open(&dir).map_err(|e| {
                    match (
                        &pipeline.static_data_hint,
                        dir.join("manifest.json").exists(),
                    ) {
                        (Some(hint), false) => Error::StaticData {
                            file: dir.join("manifest.json"),
                            message: format!("no static data there yet; {hint}"),
                        },
                        _ => e,
                    }
                })?;
                let bytes: u64 = data.chunks.iter().map(|c| c.resident_bytes()).sum();
                let options = crate::static_data::StorageOptions {
                    page_cache: (pipeline.storage.page_cache)
                        .resolve(bytes, pipeline.cache.ram_bytes),
                    mbps: pipeline.storage.mbps,
                    read_segments: pipeline.storage.read_segments,
                };
                data.with_options(options)
            }
            None => StaticData::empty(),
        };
        let mut plugins = Vec::with_capacity(pipeline.kernels.len());
        for entry in &pipeline.kernels {
            let path = plugin::resolve(&pipeline, &entry.plugin)?;
            plugins.push((Plugin::open(&entry.name, &path)?, entry.config.to_string()));
        }
        let data_bytes = data.chunks.iter().map(|c| c.resident_bytes()).sum();
        // Before any init: a raised parameter reaches every kernel's init.
        let out_of_core =
            crate::out_of_core::raise(&mut pipeline, data_bytes, &plugins, &data.application_json)?;
        let parameters = serde_json::Value::Object(pipeline.parameters.clone()).to_string();
        let mut kernels = Vec::with_capacity(plugins.len());
        for (plugin, config) in plugins {
            kernels.push(plugin.init(&InitTexts {
                config: &config,
                application: &data.application_json,
                parameters: &parameters,
            })?);
        }
        log_auto_budgets(&pipeline);
        warn_of_memory_limit(&pipeline, data_bytes, &kernels);
        let mut routes: Vec<Vec<Vec<usize>>> = kernels
            .iter()
            .map(|k| vec![Vec::new(); k.spec.ports.len()])
            .collect();
        let mut wired: Vec<Vec<bool>> = kernels
            .iter()
            .map(|k| vec![false; k.spec.ports.len()])
            .collect();
        for (i, edge) in pipeline.edges.iter().enumerate() {
            let (kname, pname) = edge.from.split_once('.').expect("validated");
            let k = pipeline.kernel_index(kname).expect("validated");
            let Some(port) = kernels[k].port_index(pname) else {
                let ports: Vec<&str> = kernels[k]
                    .spec
                    .ports
                    .iter()
                    .map(|p| p.name.as_str())
                    .collect();
                return Err(Error::pipeline(
                    &file,
                    &format!("edges[{i}].from"),
                    format!("kernel {kname:?} has no port {pname:?}; its ports are {ports:?}"),
                ));
            };
            let size = kernels[k].spec.ports[port].item_size;
            for (t, target) in edge.to.as_slice().iter().enumerate() {
                let d = pipeline.kernel_index(target).expect("validated");
                let want = kernels[d].spec.input_item_size;
                if want != size {
                    return Err(Error::pipeline(
                        &file,
                        &format!("edges[{i}].to[{t}]"),
                        format!("port {:?} carries {size}-byte items but kernel {target:?} takes {want}-byte items", edge.from),
                    ));
                }
                routes[k][port].push(d);
            }
            wired[k][port] = true;
        }
        for (k, kernel) in kernels.iter().enumerate() {
            for (port, done) in wired[k].iter().enumerate() {
                if !done {
                    return Err(Error::pipeline(
                        &file,
                        "edges",
                        format!(
                            "port \"{}.{}\" is not wired; add an edge from it (\"to\": [] drops its outputs)",
                            kernel.name, kernel.spec.ports[port].name
                        ),
                    ));
                }
            }
        }
        let warnings = cycles::amplifying_cycles(&kernels, &routes);
        for w in &warnings {
            tracing::warn!("{}: {w}", file.display());
        }
        for (k, (kernel, entry)) in kernels.iter_mut().zip(&pipeline.kernels).enumerate() {
            let Some(only) = entry.processors else {
                continue;
            };
            let p = &mut kernel.spec.processors;
            let kind = match only {
                crate::pipeline::KernelProcessors::Cpu => {
                    p.gpu = false;
                    (!p.cpu).then_some("CPU")
                }
                crate::pipeline::KernelProcessors::Gpu => {
                    p.cpu = false;
                    (!p.gpu).then_some("GPU")
                }
                crate::pipeline::KernelProcessors::Both => None,
            };
            if let Some(kind) = kind {
                return Err(Error::pipeline(
                    &file,
                    &format!("kernels[{k}].processors"),
                    format!("kernel {:?} has no {kind} implementation", kernel.name),
                ));
            }
        }
        let settings = GpuSettings {
            count: match pipeline.processors.gpus {
                crate::pipeline::Gpus::Auto => GpuCount::Auto,
                crate::pipeline::Gpus::Count(n) => GpuCount::Exactly(n),
            },
            cache_bytes: pipeline.cache.vram_bytes_per_gpu,
            transient_bytes: pipeline.pools.gpu_transient_bytes,
            scratch_bytes: pipeline.pools.gpu_scratch_bytes,
            fault_after_tasks: pipeline.processors.gpu_fault_after_tasks,
        };
        let specs: Vec<(&str, &outcore_kernel_api::KernelSpec)> =
            kernels.iter().map(|k| (k.name.as_str(), &k.spec)).collect();
        let gpus = crate::gpu::open(&settings, &specs)
            .map_err(|m| Error::pipeline(&file, "processors.gpus", m))?;
        for (k, kernel) in kernels.iter().enumerate() {
            if !kernel.spec.processors.cpu && gpus.is_empty() {
                return Err(Error::pipeline(
                    &file,
                    &format!("kernels[{k}]"),
                    format!(
                        "kernel {:?} has no CPU implementation and no GPU processor is open",
                        kernel.name
                    ),
                ));
            }
        }
        if !kernels.iter().any(|k| k.spec.source) {
            let names: Vec<&str> = kernels.iter().map(|k| k.name.as_str()).collect();
            return Err(Error::pipeline(
                &file,
                "kernels",
                format!("the graph has no source: none of {names:?} declares itself a source"),
            ));
        }
        let parse = |t: &[String]| {
            t.iter()
                .map(|c| Category::parse(c).expect("validated"))
                .collect()
        };
        let tables: [Vec<Category>; 2] = [
            parse(&pipeline.scheduler.cpu),
            parse(&pipeline.scheduler.gpu),
        ];
        let indexes = tables.each_ref().map(|t| scheduler::CategoryIndex::new(t));
        let n_kernels = kernels.len();
        let cpu_threads = match pipeline.processors.cpu_threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        Ok(Engine {
            pipeline,
            kernels,
            routes,
            data: Arc::new(data),
            tables,
            indexes,
            cpu_threads,
            gpus,
            out_of_core,
            progress: Arc::new(Progress::new(n_kernels)),
            cancel: Arc::new(std::sync::atomic::AtomicBool::new(false)),
            warnings,
        })
    }
}

/// The RAM a run sets aside, named: as much of the RAM cache as `data_bytes` of static data
/// can fill, the transient pool, the spill window, and what each kernel declares it holds.
pub(super) fn memory_budgets(
    pipeline: &Pipeline,
    data_bytes: u64,
    kernels: &[HostKernel],
) -> Vec<crate::memory_limit::Budget> {
    use crate::memory_limit::Budget;
    let mut budgets = vec![
        Budget {
            what: "the RAM cache".into(),
            bytes: pipeline.cache.ram_bytes.min(data_bytes),
        },
        Budget {
            what: "the transient pool".into(),
            bytes: pipeline.pools.transient_bytes,
        },
        Budget {
            what: "the spill window".into(),
            bytes: pipeline.pools.spill_above_bytes,
        },
    ];
    budgets.extend(kernels.iter().map(|k| Budget {
        what: format!("kernel {}'s own memory", k.name),
        bytes: k.spec.host_memory_bytes,
    }));
    budgets
}

/// Says what the budgets left to `"auto"` came to, and from what memory.
pub(super) fn log_auto_budgets(pipeline: &Pipeline) {
    for &name in &pipeline.auto_budgets {
        let bytes = match name {
            "cache.ram_bytes" => pipeline.cache.ram_bytes,
            _ => pipeline.pools.transient_bytes,
        };
        match pipeline.memory {
            Some(m) => tracing::info!("{name} = auto: {} MiB, for {}", bytes >> 20, m.describe()),
            None => tracing::info!(
                "{name} = auto: {} MiB (the machine's memory is unknown)",
                bytes >> 20
            ),
        }
    }
}

/// Warns when the RAM the run budgets for ([`memory_budgets`]) comes near the process's
/// memory limit, past which the kernel would kill the run without a message.
pub(super) fn warn_of_memory_limit(pipeline: &Pipeline, data_bytes: u64, kernels: &[HostKernel]) {
    let Some(limit) = crate::memory_limit::memory_limit() else {
        return;
    };
    let budgets = memory_budgets(pipeline, data_bytes, kernels);
    if let Some(warning) = crate::memory_limit::budget_warning(&budgets, limit) {
        tracing::warn!("{}: {warning}", pipeline.source_path.display());
    }
}
