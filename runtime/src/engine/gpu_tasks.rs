//! A task on a GPU processor, and what happens when a device fails.

use super::*;

impl Shared<'_> {
    /// Runs a task on GPU processor `p`; false when the device failed (the task's items are
    /// back in the job buffer and the processor must retire).
    pub(super) fn run_gpu_task(
        &self,
        mut task: Task,
        p: ProcessorId,
        tx: &Sender<Job>,
        events: &mut Vec<TraceEvent>,
    ) -> bool {
        let gpu = &self.engine.gpus[p.index as usize];
        let kernel = &self.engine.kernels[task.kernel];
        let load_start = Instant::now();
        let mut guard = None;
        if let Some(c) = task.chunk.filter(|&c| !gpu.holds(c)) {
            // A chunk lives in at most one device's tier: take it from whichever holds it.
            for other in self.engine.gpus.iter().filter(|g| g.index != gpu.index) {
                if other.vram.lock().remove(c) {
                    self.cache.set_gpu_owner(c, None);
                }
            }
            match self.cache.acquire(c) {
                Ok(g) => guard = Some(g),
                Err(e) => {
                    self.fail(e);
                    self.task_done(&task, None, 0);
                    return true;
                }
            }
        }
        if let (Some(g), true) = (&guard, self.trace.is_some()) {
            events.push(acquire_event(p, &self.start, load_start, &task, g));
        }
        let chunk = match (task.chunk, &guard) {
            (None, _) => ChunkArg::None,
            (Some(c), Some(g)) => ChunkArg::Upload(c, g.payload()),
            (Some(c), None) => ChunkArg::Resident(c),
        };
        let items = task.items.as_ref().map_or(&[][..], |b| b.as_slice());
        let started = Instant::now();
        let result = gpu.execute(task.kernel, chunk, &self.cache, items, task.count);
        let elapsed = started.elapsed();
        drop(guard);
        if self.trace.is_some() {
            if let Ok(out) = &result {
                for &(name, start, dur) in &out.phases {
                    events.push(TraceEvent::span(
                        p,
                        name,
                        &self.start,
                        (start, dur),
                        task.id,
                        task.chunk,
                        task.count,
                    ));
                }
            }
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
        let outputs = match result {
            Ok(outputs) => outputs.ports,
            Err(e) => {
                let why = match e {
                    crate::gpu::GpuError::Lost(m) | crate::gpu::GpuError::TooLarge(m) => m,
                };
                tracing::warn!(
                    "GPU {} ({}) failed on task {} of kernel {:?}: {why}; its items go back to the queues and the other processors finish the run",
                    gpu.index,
                    gpu.name,
                    task.id,
                    kernel.name
                );
                gpu.counters
                    .requeued_tasks
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if let Some(items) = task.items.take() {
                    let mut s = self.state.lock();
                    s.pending_jobs += 1;
                    s.kernels[task.kernel].incoming_items += task.count;
                    drop(s);
                    tx.send(Job {
                        kernel: task.kernel,
                        data: items,
                    })
                    .expect("queueing threads outlive execution threads");
                }
                self.task_done(&task, None, 0);
                return false;
            }
        };
        let mut bufs = Vec::with_capacity(outputs.len());
        let mut produced = 0;
        for (port, (bytes, spec)) in outputs.iter().zip(&kernel.spec.ports).enumerate() {
            let n = (bytes.len() / spec.item_size as usize) as u64;
            self.counters.port(task.kernel, port, n);
            produced += n;
            bufs.push((!bytes.is_empty()).then(|| {
                let mut b = self.pool.get(bytes.len());
                b.extend_from_slice(bytes);
                b
            }));
        }
        self.counters.task(
            task.kernel,
            p.kind,
            task.count,
            produced,
            elapsed,
            task.category,
        );
        let outputs = PortBuffers::new(&self.pool, &kernel.spec, bufs, 0);
        self.route(task.kernel, outputs, tx);
        self.check_transient_limit(task.kernel);
        let executed = Executed {
            source: SourceState::More,
            progress: None,
        };
        self.task_done(&task, Some(executed), produced);
        true
    }

    /// Takes a failed GPU out of scheduling; fails the run if a kernel now has no processor.
    pub(super) fn retire_gpu(&self, p: ProcessorId) {
        let mut s = self.state.lock();
        s.retired_gpus.push(p.index);
        let alive = self.engine.gpus.len() > s.retired_gpus.len();
        drop(s);
        if !alive {
            if let Some(k) = self.engine.kernels.iter().find(|k| !k.spec.processors.cpu) {
                self.fail(Error::Kernel {
                    kernel: k.name.clone(),
                    during: "execute".into(),
                    message: "every GPU processor failed and the kernel has no CPU implementation"
                        .into(),
                });
            }
        }
        self.work.notify_all();
    }
}
