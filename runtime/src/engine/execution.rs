//! Execution threads: pick a queue (the scheduler), run its task on the CPU, route the
//! outputs along the edges, and keep the termination and failure bookkeeping.

use super::*;

impl Shared<'_> {
    pub(super) fn execution_thread(&self, p: ProcessorId, tx: Sender<Job>) {
        let mut events = Vec::new();
        loop {
            let task = {
                let mut s = self.state.lock();
                loop {
                    if s.stopped() {
                        break None;
                    }
                    if self
                        .engine
                        .cancel
                        .load(std::sync::atomic::Ordering::Relaxed)
                    {
                        // Cancelled: start nothing new; the run ends once nothing executes.
                        if s.executing == 0 {
                            s.cancelled = true;
                            s.done = true;
                            self.work.notify_all();
                            break None;
                        }
                    } else if let Some(task) = self.schedule(&mut s, p) {
                        break Some(task);
                    }
                    // A timeout, so that a cancellation is noticed without a state change.
                    self.work
                        .wait_for(&mut s, std::time::Duration::from_millis(50));
                }
            };
            let Some(mut task) = task else { break };
            if let Err(e) = self.read_spilled(&mut task) {
                self.fail(e);
                self.task_done(&task, None, 0);
                continue;
            }
            if p.kind == ProcessorKind::Gpu {
                if !self.run_gpu_task(task, p, &tx, &mut events) {
                    self.retire_gpu(p);
                    break;
                }
                continue;
            }
            self.run_task(task, p, &tx, &mut events);
        }
        if let Some(trace) = &self.trace {
            trace.lock().extend(events);
        }
    }

    /// The on-demand pick for processor `p`; called with the state locked.
    pub(super) fn schedule(&self, s: &mut State, p: ProcessorId) -> Option<Task> {
        let kind = p.kind;
        let source_room = self.pool.in_use() <= self.pool.capacity() / 2;
        // A waiting source is pumped only when nothing else could bring it input.
        let quiet =
            s.pending_jobs == 0 && s.executing == 0 && s.kernels.iter().all(|k| k.queued == 0);
        let mut candidates = Vec::new();
        let sweep = (self.engine.pipeline.storage.read_order == scheduler::ReadOrder::Sweep)
            .then_some(s.sweep);
        let chunk_count = self.cache.chunk_count() as u32;
        // The queues on absent chunks, to choose reads ahead from.
        let mut absent_queues: Vec<AbsentQueue> = Vec::new();
        for (k, ks) in s.kernels.iter().enumerate() {
            let kernel = &self.engine.kernels[k];
            if ks.disabled || !scheduler::eligible(&kernel.spec, kind, ks.running) {
                continue;
            }
            if kind == ProcessorKind::Gpu && s.retired_gpus.contains(&p.index) {
                continue;
            }
            for (&chunk, q) in &ks.queues {
                let chunk = (chunk != NO_STATIC_DATA).then_some(chunk);
                let residency = chunk.map(|c| self.cache.residency(c));
                let tags = Tags::of(&kernel.spec, Some(q.items), residency, p);
                // Lazy storage access: a small batch is not worth a chunk read while more
                // items for this kernel are still in the job buffer.
                let needs_read = !(tags.n || tags.c || tags.t || tags.g);
                let lazy = needs_read && tags.class == Class::S && ks.incoming_items > 0;
                // Nor read ahead for, while a batch's worth of items is still coming.
                let min_batch = match kind {
                    ProcessorKind::Cpu => kernel.spec.min_batch_cpu,
                    ProcessorKind::Gpu => kernel.spec.min_batch_gpu,
                } as u64;
                let wait_ahead = lazy && ks.incoming_items >= min_batch;
                let mut sweep_rank = 0;
                if let (Some(c), Some(r)) = (chunk, residency) {
                    let absent = !r.ram && !r.loading && r.gpu.is_none();
                    let small = tags.class == Class::S;
                    if absent && small {
                        sweep_rank = sweep.map_or(0, |w| w.rank(c, chunk_count));
                    }
                    let key = match sweep {
                        Some(_) if small => AbsentQueue::order(true, sweep_rank as u64),
                        _ => AbsentQueue::order(false, u64::MAX - q.items),
                    };
                    if absent {
                        absent_queues.push(AbsentQueue {
                            key,
                            chunk: c,
                            wait: wait_ahead,
                        });
                    }
                }
                if lazy {
                    continue;
                }
                candidates.push(Candidate {
                    kernel: k,
                    chunk,
                    items: q.items,
                    pump: false,
                    tags,
                    sweep: sweep_rank,
                });
            }
            let pumpable = match ks.source {
                SourceState::More => true,
                SourceState::Waiting => quiet,
                SourceState::Done => false,
            };
            // Sources are pumped on CPU threads only: a pump runs the kernel's own code.
            if kernel.spec.source && pumpable && source_room && kind == ProcessorKind::Cpu {
                candidates.push(Candidate {
                    kernel: k,
                    chunk: None,
                    items: 0,
                    pump: true,
                    tags: Tags::of(&kernel.spec, None, None, p),
                    sweep: 0,
                });
            }
        }
        self.read_ahead(s, &mut candidates, &mut absent_queues);
        let index = &self.engine.indexes[kind as usize];
        let (i, category) = scheduler::pick_indexed(index, &candidates)?;
        let c = candidates[i];
        if let (Some(chunk), false) = (c.chunk, c.tags.n || c.tags.c || c.tags.t || c.tags.g) {
            s.sweep.visit(chunk);
        }
        let id = s.next_task;
        s.next_task += 1;
        s.executing += 1;
        let ks = &mut s.kernels[c.kernel];
        ks.running += 1;
        let (items, count, spilled) = if c.pump {
            (None, 0, None)
        } else {
            let size = self.engine.kernels[c.kernel].spec.input_item_size as usize;
            let cap = match kind {
                ProcessorKind::Cpu => self.engine.kernels[c.kernel].spec.max_batch_cpu,
                ProcessorKind::Gpu => {
                    let fits = self.engine.gpus[p.index as usize]
                        .capacity(c.kernel)
                        .unwrap_or(1);
                    match self.engine.kernels[c.kernel].spec.max_batch_gpu {
                        0 => fits as u32,
                        m => m.min(fits as u32),
                    }
                }
            } as u64;
            let key = c.chunk.unwrap_or(NO_STATIC_DATA);
            let ks = &mut s.kernels[c.kernel];
            let q = ks.queues.get_mut(&key).expect("candidate queue");
            let most = if cap == 0 { q.items } else { q.items.min(cap) } as usize;
            // A front block big enough to be worth a task on its own goes as it is, not
            // copied into a fuller batch: for a CPU from WHOLE_BLOCK_BYTES, for a GPU (whose
            // tasks pay per dispatch) from half a batch.
            let whole = match kind {
                ProcessorKind::Cpu => (WHOLE_BLOCK_BYTES / size).clamp(1, most),
                ProcessorKind::Gpu => most.div_ceil(2),
            };
            let (buf, n, reads) = q.take(&self.pool, most, whole, size);
            let n = n as u64;
            q.items -= n;
            ks.queued -= n;
            let left = q.items;
            if left == 0 {
                ks.queues.remove(&key);
            }
            if let Some(chunk) = c.chunk {
                self.update_pending(s, chunk);
            }
            let spilled = (!reads.is_empty()).then(|| {
                let file = s.spill.as_ref().expect("spilled blocks imply a spill file");
                (file.io(), reads)
            });
            (Some(buf), n, spilled)
        };
        Some(Task {
            id,
            kernel: c.kernel,
            chunk: c.chunk,
            pump: c.pump,
            quiet_pump: c.pump && quiet,
            items,
            spilled,
            count,
            category,
        })
    }

    pub(super) fn run_task(
        &self,
        task: Task,
        p: ProcessorId,
        tx: &Sender<Job>,
        events: &mut Vec<TraceEvent>,
    ) {
        let kernel = &self.engine.kernels[task.kernel];
        let load_start = Instant::now();
        let guard = match task.chunk.map(|c| self.cache.acquire(c)).transpose() {
            Ok(g) => g,
            Err(e) => {
                self.fail(e);
                self.task_done(&task, None, 0);
                return;
            }
        };
        if let (Some(g), true) = (&guard, self.trace.is_some()) {
            events.push(acquire_event(p, &self.start, load_start, &task, g));
        }
        let items = task.items.as_ref().map_or(&[][..], |b| b.as_slice());
        let static_data = guard.as_ref().map_or(&[][..], |g| g.payload());
        let desc = TaskDesc {
            task_id: task.id,
            processor_kind: p.kind as u32,
            processor_index: p.index,
            chunk: task.chunk.unwrap_or(NO_STATIC_DATA),
            pump: u32::from(task.pump),
            items: data_ref(items),
            item_count: task.count,
            static_data: data_ref(static_data),
        };
        let mut outputs = PortBuffers::new(
            &self.pool,
            &kernel.spec,
            (0..kernel.spec.ports.len()).map(|_| None).collect(),
            (task.count as usize).max(64),
        );
        let started = Instant::now();
        let result = kernel.execute(&desc, &mut outputs);
        let elapsed = started.elapsed();
        drop(guard);
        if self.trace.is_some() {
            events.push(TraceEvent::new(
                p,
                &kernel.name,
                &self.start,
                started,
                task.id,
                task.chunk,
                task.count,
            ));
        }
        match result {
            Err(m) => self.kernel_failed(task.kernel, format!("execute of task {}", task.id), m),
            Ok(outcome) => {
                if let Some(message) = more_than_declared(&kernel.spec, &outputs, &task) {
                    self.kernel_failed(
                        task.kernel,
                        format!("execute of task {}", task.id),
                        message,
                    );
                    self.task_done(&task, None, 0);
                    return;
                }
                if let Some((done, total)) = outcome.progress {
                    self.engine.progress.report(task.kernel, done, total);
                }
                let mut produced = 0;
                for (port, (b, &s)) in outputs.bufs.iter().zip(&outputs.sizes).enumerate() {
                    let n = b.as_ref().map_or(0, |b| (b.len() / s) as u64);
                    self.counters.port(task.kernel, port, n);
                    produced += n;
                }
                self.counters.task(
                    task.kernel,
                    p.kind,
                    task.count,
                    produced,
                    elapsed,
                    task.category,
                );
                self.route(task.kernel, outputs, tx);
                self.check_transient_limit(task.kernel);
                self.task_done(&task, Some(outcome), produced);
                return;
            }
        }
        self.task_done(&task, None, 0);
    }

    /// Post-filters each port's outputs and sends them on as jobs.
    pub(super) fn route(&self, k: usize, outputs: PortBuffers<'_>, tx: &Sender<Job>) {
        let kernel = &self.engine.kernels[k];
        let mut jobs = Vec::new();
        for (port, buf) in outputs.bufs.into_iter().enumerate() {
            let Some(buf) = buf else { continue };
            let size = outputs.sizes[port];
            let count = buf.len() / size;
            let targets = &self.engine.routes[k][port];
            if count == 0 || targets.is_empty() {
                continue;
            }
            let mut dest = Scratch::zeroed(&DESTINATIONS, count);
            if let Err(m) = kernel.post_filter(port, buf.as_slice(), &mut dest) {
                self.kernel_failed(k, "post filter".into(), m);
                return;
            }
            if let Some(bad) = dest
                .iter()
                .find(|&&d| d != DISCARD && d as usize >= targets.len())
            {
                let msg = format!(
                    "returned destination {bad} for port {:?}, which has {} edge targets",
                    kernel.spec.ports[port].name,
                    targets.len()
                );
                self.kernel_failed(k, "post filter".into(), msg);
                return;
            }
            let first = dest[0];
            if dest.iter().all(|&d| d == first) {
                if first != DISCARD {
                    jobs.push(Job {
                        kernel: targets[first as usize],
                        data: buf,
                    });
                }
                continue;
            }
            let mut split: BTreeMap<u32, Buf> = BTreeMap::new();
            for (item, &d) in buf.as_slice().chunks_exact(size).zip(dest.iter()) {
                if d != DISCARD {
                    split
                        .entry(d)
                        .or_insert_with(|| self.pool.get(count * size))
                        .extend_from_slice(item);
                }
            }
            jobs.extend(split.into_iter().map(|(d, data)| Job {
                kernel: targets[d as usize],
                data,
            }));
        }
        if jobs.is_empty() {
            return;
        }
        let mut s = self.state.lock();
        s.pending_jobs += jobs.len();
        for job in &jobs {
            let size = self.engine.kernels[job.kernel].spec.input_item_size as usize;
            s.kernels[job.kernel].incoming_items += (job.data.len() / size) as u64;
        }
        drop(s);
        for job in jobs {
            if self.queue_inline(job.kernel) {
                self.queue_job(job, true);
            } else {
                tx.send(job)
                    .expect("queueing threads outlive execution threads");
            }
        }
        self.drain_backlog();
    }

    pub(super) fn task_done(&self, task: &Task, executed: Option<Executed>, produced: u64) {
        let mut s = self.state.lock();
        s.executing -= 1;
        // Another task started meanwhile (a concurrent pump may have taken the work this
        // one found missing): the source is not stuck, it is pumped again when quiet.
        let alone = s.next_task == task.id + 1;
        let ks = &mut s.kernels[task.kernel];
        ks.running -= 1;
        if ks.source != SourceState::Done {
            match executed.map(|e| e.source) {
                Some(state) if task.pump => ks.source = state,
                // Input arrived: a waiting source may be pumped again.
                Some(_) if ks.source == SourceState::Waiting => ks.source = SourceState::More,
                _ => {}
            }
        }
        let stuck = task.quiet_pump && alone && produced == 0 && ks.source == SourceState::Waiting;
        drop(s);
        if stuck {
            let name = &self.engine.kernels[task.kernel].name;
            self.fail(Error::Kernel {
                kernel: name.clone(),
                during: format!("execute of task {}", task.id),
                message: "the source asked to wait for input, but nothing is in flight that could reach it".into(),
            });
        }
        let mut s = self.state.lock();
        self.settle(&mut s);
    }

    /// Ends the run with `err`. The first failure is what the run returns, and its caller
    /// reports it, so it is only traced here; a later, different one (another thread failing
    /// before it stopped) would be lost and is logged. A later one that says the same (two
    /// threads reading the same corrupt chunk) is the failure already reported.
    pub(super) fn fail(&self, err: Error) {
        let mut s = self.state.lock();
        if let Some(first) = &s.failure {
            if first.to_string() != err.to_string() {
                tracing::warn!("after the run had failed: {err}");
            } else {
                tracing::debug!("the same failure again: {err}");
            }
        } else {
            tracing::debug!("{err}");
            s.failure = Some(err);
        }
        self.work.notify_all();
    }

    /// Fails the run where the transient data in RAM has passed
    /// [`Engine::transient_limit_bytes`] after a task of kernel `k`: the pipeline makes
    /// items faster than it consumes them, and would grow until the process is killed.
    pub(super) fn check_transient_limit(&self, k: usize) {
        let (in_use, limit) = (self.pool.in_use(), self.engine.transient_limit_bytes());
        if in_use <= limit {
            return;
        }
        let mut message = format!(
            "transient data reached {} MiB after a task of kernel {:?}, past the {} MiB a run \
             may hold (four times this budget, plus a batch per GPU): the pipeline makes \
             items faster than it consumes them",
            in_use >> 20,
            self.engine.kernels[k].name,
            limit >> 20
        );
        if !self.engine.warnings.is_empty() {
            message += &format!(" ({})", self.engine.warnings.join("; "));
        }
        message += "; raise pools.transient_bytes if it needs more";
        self.fail(Error::pipeline(
            &self.engine.pipeline.source_path,
            "pools.transient_bytes",
            message,
        ));
    }

    /// Applies the kernel's `on_error` policy to a failure in one of its entry points.
    pub(super) fn kernel_failed(&self, k: usize, during: String, message: String) {
        let kernel = &self.engine.kernels[k];
        let policy = self.engine.pipeline.kernels[k].on_error;
        let err = Error::Kernel {
            kernel: kernel.name.clone(),
            during,
            message,
        };
        if policy == OnError::Fail {
            return self.fail(err);
        }
        tracing::error!(
            "{err}; disabling kernel {:?} (on_error = \"disable\")",
            kernel.name
        );
        let mut s = self.state.lock();
        let ks = &mut s.kernels[k];
        if !ks.disabled {
            ks.disabled = true;
            ks.dropped_items += ks.queued;
            let chunks: Vec<u32> = ks.queues.keys().copied().collect();
            ks.queues.clear();
            ks.queued = 0;
            for chunk in chunks {
                self.update_pending(&s, chunk);
            }
        }
        self.settle(&mut s);
    }
}

pub(super) fn data_ref(bytes: &[u8]) -> DataRef {
    DataRef {
        ptr: if bytes.is_empty() {
            std::ptr::null()
        } else {
            bytes.as_ptr()
        },
        location: abi::LOCATION_CPU,
        device: 0,
        size: bytes.len() as u64,
    }
}

/// Why a task's outputs break the bounds its kernel declares on its ports (at most so many
/// items per input item; none on a pump task's ports, whose items come from no input), if
/// they do.
fn more_than_declared(spec: &KernelSpec, outputs: &PortBuffers<'_>, task: &Task) -> Option<String> {
    if task.pump {
        return None;
    }
    for ((port, buf), &size) in spec.ports.iter().zip(&outputs.bufs).zip(&outputs.sizes) {
        let (Some(bound), Some(buf)) = (port.max_per_input, buf) else {
            continue;
        };
        let made = (buf.len() / size) as u64;
        if made > u64::from(bound) * task.count {
            return Some(format!(
                "made {made} items on port {:?} from {} input items, more than the {bound} per \
                 input item it declares",
                port.name, task.count
            ));
        }
    }
    None
}
