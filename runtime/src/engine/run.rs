//! `Engine::run`: starts the queueing, execution and I/O threads, waits for the end, and
//! gathers the kernels' reports and results and the run's statistics.

use super::*;

impl Engine {
    /// Runs the pipeline to completion.
    pub fn run(&self, options: RunOptions) -> Result<RunReport> {
        let cache = Cache::new(self.data.clone(), self.pipeline.cache.ram_bytes)?;
        let pools = &self.pipeline.pools;
        let pool = Pool::new(pools.transient_bytes);
        let (tx, rx) = crossbeam_channel::unbounded::<Job>();
        let (prefetch_tx, prefetch_rx) = crossbeam_channel::unbounded::<u32>();
        let prefetch = self.pipeline.storage.prefetch && !self.data.chunks.is_empty();
        let shared = Shared {
            backlog: rx.clone(),
            prefetch: prefetch.then_some(prefetch_tx),
            engine: self,
            cache,
            pool,
            state: Mutex::new(State::new(self)),
            work: Condvar::new(),
            counters: Counters::new(
                &self
                    .kernels
                    .iter()
                    .map(|k| k.spec.ports.len())
                    .collect::<Vec<_>>(),
                self.tables.each_ref().map(|t| t.len() + 1),
            ),
            trace: options.trace.then(|| Mutex::new(Vec::new())),
            start: Instant::now(),
        };
        for gpu in &self.gpus {
            gpu.vram.lock().clear();
        }
        tracing::info!(
            kernels = ?self.kernel_names(),
            cpu_threads = self.cpu_threads,
            gpus = self.gpus.len(),
            queueing_threads = self.queueing_threads(),
            chunks = self.data.chunks.len(),
            ram_cache_bytes = self.pipeline.cache.ram_bytes,
            "run starting"
        );
        std::thread::scope(|scope| {
            for q in 0..self.queueing_threads() {
                let rx = rx.clone();
                let shared = &shared;
                let started = std::thread::Builder::new()
                    .name(format!("queueing-{q}"))
                    .spawn_scoped(scope, move || shared.queueing_thread(rx));
                if let Err(e) = started {
                    shared.fail(self.thread_error("queueing_threads", &format!("queueing-{q}"), e));
                }
            }
            drop(rx);
            if prefetch {
                for t in 0..self.pipeline.storage.io_threads {
                    let rx = prefetch_rx.clone();
                    let shared = &shared;
                    let started = std::thread::Builder::new()
                        .name(format!("io-{t}"))
                        .spawn_scoped(scope, move || shared.io_thread(t as u32, rx));
                    if let Err(e) = started {
                        shared.fail(self.thread_error("storage.io_threads", &format!("io-{t}"), e));
                    }
                }
            }
            drop(prefetch_rx);
            let cpus = (0..self.cpu_threads as u32).map(|index| ProcessorId {
                kind: ProcessorKind::Cpu,
                index,
            });
            let gpus = self.gpus.iter().map(|g| ProcessorId {
                kind: ProcessorKind::Gpu,
                index: g.index,
            });
            let executors: Vec<_> = cpus
                .chain(gpus)
                .map(|p| {
                    let tx = tx.clone();
                    let shared = &shared;
                    let name = match p.kind {
                        ProcessorKind::Cpu => format!("cpu-{}", p.index),
                        ProcessorKind::Gpu => format!("gpu-{}", p.index),
                    };
                    std::thread::Builder::new()
                        .name(name.clone())
                        .spawn_scoped(scope, move || shared.execution_thread(p, tx))
                        .map_err(|e| {
                            shared.fail(self.thread_error("processors.cpu_threads", &name, e))
                        })
                        .ok()
                })
                .collect();
            drop(tx);
            // Once every execution thread has ended, nothing can ask for a read: the I/O
            // threads finish the reads already asked for, then stop.
            let ended: Vec<_> = executors.into_iter().flatten().map(|h| h.join()).collect();
            if let Some(tx) = &shared.prefetch {
                for _ in 0..self.pipeline.storage.io_threads {
                    let _ = tx.send(STOP_IO);
                }
            }
            for outcome in ended {
                if let Err(panic) = outcome {
                    std::panic::resume_unwind(panic);
                }
            }
        });
        let wall = shared.start.elapsed().as_secs_f64();
        let state = shared.state.into_inner();
        if let Some(err) = state.failure {
            return Err(err);
        }
        let mut reports = Vec::new();
        let mut results = std::collections::BTreeMap::new();
        for k in &self.kernels {
            let finished = k.finish().map_err(|m| Error::Kernel {
                kernel: k.name.clone(),
                during: "finish".into(),
                message: m,
            })?;
            for (name, bytes) in finished.results {
                if results.insert(name.clone(), bytes).is_some() {
                    return Err(Error::Kernel {
                        kernel: k.name.clone(),
                        during: "finish".into(),
                        message: format!("another kernel already gave a result called {name:?}"),
                    });
                }
            }
            reports.push(finished.report);
        }
        let shape = self.shape();
        let stats = crate::stats::document(
            &shape,
            &shared.counters,
            &state
                .kernels
                .iter()
                .map(|k| (k.disabled, k.dropped_items))
                .collect::<Vec<_>>(),
            &reports,
            &shared.cache.stats(),
            &shared.pool.stats(),
            wall,
        );
        let mut stats = stats;
        stats.cancelled = state.cancelled;
        let (written, read, taken, peak, calls, wait) =
            state.spill.as_ref().map_or((0, 0, 0, 0, 0, 0.0), |f| {
                let wait = f.read_wait.as_secs_f64();
                (
                    f.written,
                    f.read,
                    f.taken_while_writing,
                    f.peak,
                    f.read_calls,
                    wait,
                )
            });
        stats.spill = outcore_stats::SpillStats {
            threshold_bytes: self.pipeline.pools.spill_above_bytes,
            bytes_written: written,
            bytes_read: read,
            bytes_taken_while_writing: taken,
            peak_file_bytes: peak,
            read_calls: calls,
            read_wait_seconds: wait,
        };
        let io_threads = if prefetch {
            self.pipeline.storage.io_threads
        } else {
            0
        };
        let trace = shared
            .trace
            .map(|t| crate::stats::trace_document(&shape, io_threads, t.into_inner()));
        tracing::info!(wall_seconds = wall, "run finished");
        Ok(RunReport {
            stats,
            trace,
            cancelled: state.cancelled,
            results,
        })
    }

    /// A thread the run needs could not be started: an error naming the pipeline setting
    /// that asked for it, so the run fails cleanly instead of panicking.
    fn thread_error(&self, setting: &str, thread: &str, e: std::io::Error) -> Error {
        Error::pipeline(
            &self.pipeline.source_path,
            setting,
            format!("cannot start thread {thread}: {e}; ask for fewer threads"),
        )
    }

    /// This engine as the statistics see it.
    fn shape(&self) -> crate::stats::RunShape<'_> {
        crate::stats::RunShape {
            kernels: &self.kernels,
            tables: &self.tables,
            data: &self.data,
            pipeline: &self.pipeline,
            cpu_threads: self.cpu_threads,
            gpus: &self.gpus,
            queueing_threads: self.queueing_threads(),
            out_of_core: &self.out_of_core,
        }
    }
}
