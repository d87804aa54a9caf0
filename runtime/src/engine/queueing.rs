//! The job buffer's side: queueing threads run queue filters and append items to the
//! per-(kernel, chunk) queues; a producer may queue cheap-to-filter items itself.

use super::*;

impl Shared<'_> {
    pub(super) fn queueing_thread(&self, rx: Receiver<Job>) {
        for job in rx {
            self.queue_job(job, false);
        }
    }

    /// Queue-filters a job and appends its items to their queues; `inline` when the thread
    /// that produced it does this (for the stats).
    pub(super) fn queue_job(&self, job: Job, inline: bool) {
        let kernel = &self.engine.kernels[job.kernel];
        let size = kernel.spec.input_item_size as usize;
        let count = job.data.len() / size;
        let skip = {
            let mut s = self.state.lock();
            let ks = &mut s.kernels[job.kernel];
            if ks.disabled {
                ks.dropped_items += count as u64;
            }
            ks.disabled || s.failure.is_some()
        };
        if skip {
            self.job_done(job.kernel, count as u64, |_| {});
            return;
        }
        let mut ids = Scratch::zeroed(&QUEUE_IDS, count);
        let started = Instant::now();
        let filtered = kernel.queue_filter(job.data.as_slice(), &mut ids);
        self.counters
            .queue_filter(job.kernel, count as u64, started.elapsed(), inline);
        if let Err(m) = filtered {
            self.kernel_failed(job.kernel, "queue filter".into(), m);
            self.job_done(job.kernel, count as u64, |_| {});
            return;
        }
        let chunks = self.cache.chunk_count();
        if let Some(bad) = ids
            .iter()
            .find(|&&c| c != NO_STATIC_DATA && c as usize >= chunks)
        {
            self.kernel_failed(
                job.kernel,
                "queue filter".into(),
                format!("returned chunk id {bad}, but the static data has {chunks} chunks"),
            );
            self.job_done(job.kernel, count as u64, |_| {});
            return;
        }
        let buckets = self.bucket(job.data, &ids, size);
        let mut spilled = None;
        self.job_done(job.kernel, count as u64, |s| {
            let ks = &mut s.kernels[job.kernel];
            let mut chunks = Vec::with_capacity(buckets.len());
            for (chunk, buf) in buckets {
                let n = (buf.len() / size) as u64;
                ks.queues.entry(chunk).or_default().push(buf, n);
                ks.queued += n;
                chunks.push(chunk);
            }
            for chunk in chunks {
                self.update_pending(s, chunk);
            }
            spilled = self.spill_if_needed(s);
        });
        if let Some(writes) = spilled {
            self.write_spilled(writes);
        }
    }

    /// Tells the cache how many queued items, over all kernels, need `chunk`.
    pub(super) fn update_pending(&self, s: &State, chunk: u32) {
        if chunk == NO_STATIC_DATA {
            return;
        }
        let items = s
            .kernels
            .iter()
            .filter_map(|k| k.queues.get(&chunk))
            .map(|q| q.items)
            .sum();
        self.cache.set_pending(chunk, items);
    }

    /// Splits a job's items by chunk id, moving the buffer whole when they all agree.
    pub(super) fn bucket(&self, data: Buf, ids: &[u32], size: usize) -> Vec<(u32, Buf)> {
        let Some(&first) = ids.first() else {
            return Vec::new();
        };
        if ids.iter().all(|&c| c == first) {
            return vec![(first, data)];
        }
        let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
        for &c in ids {
            *counts.entry(c).or_default() += 1;
        }
        let mut out: BTreeMap<u32, Buf> = counts
            .iter()
            .map(|(&c, &n)| (c, self.pool.get(n * size)))
            .collect();
        for (item, &c) in data.as_slice().chunks_exact(size).zip(ids) {
            out.get_mut(&c).expect("counted").extend_from_slice(item);
        }
        out.into_iter().collect()
    }

    /// Finishes a job of `items` items for kernel `k` under the state lock: applies `f`,
    /// lowers the pending counts, wakes workers.
    pub(super) fn job_done(&self, k: usize, items: u64, f: impl FnOnce(&mut State)) {
        let mut s = self.state.lock();
        f(&mut s);
        s.pending_jobs -= 1;
        s.kernels[k].incoming_items -= items;
        self.settle(&mut s);
    }

    /// Marks the run done if it is quiescent, and wakes every waiting thread.
    pub(super) fn settle(&self, s: &mut State) {
        if !s.done && s.quiescent() {
            s.done = true;
        }
        self.work.notify_all();
    }

    /// True when outputs bound for kernel `k` are cheaper to queue-filter on this thread than
    /// to hand to a queueing thread: its filter has cost less than `queue_inline_below_ns`
    /// per item over its first [`INLINE_AFTER_ITEMS`] items. A hop through the job buffer
    /// costs microseconds per job (a wake-up, another thread's turn on a core, the items
    /// read from another core's cache); a filter that only says "no static data", or picks
    /// the only cell of a one-chunk scene, costs nanoseconds per item.
    pub(super) fn queue_inline(&self, k: usize) -> bool {
        let below = self.engine.pipeline.queue_inline_below_ns;
        below > 0.0
            && self
                .counters
                .queue_filter_nanos_per_item(k, INLINE_AFTER_ITEMS)
                .is_some_and(|ns| ns < below)
    }

    /// With the transient pool over its capacity, queues jobs on this thread until it is not
    /// (or the job buffer is empty). Jobs in the buffer cannot be spilled, only queued ones
    /// can: when executions outpace the queueing threads, producers must help them, or the
    /// buffer grows without bound, far past the spill threshold.
    pub(super) fn drain_backlog(&self) {
        while self.pool.in_use() > self.pool.capacity() {
            match self.backlog.try_recv() {
                Ok(job) => self.queue_job(job, false),
                Err(_) => return,
            }
        }
    }
}
