//! Queues that spill to the run's spill file past `pools.spill_above_bytes`, and the reads
//! that bring spilled items back for a task.

use super::*;

impl Shared<'_> {
    /// Past `pools.spill_above_bytes` of transient data in RAM, starts moving queued blocks
    /// to the spill file, largest queues first, until under it (or nothing more can move):
    /// only queues with at least [`SPILL_MIN_BYTES`] behind their front block, unless the
    /// pool is over its capacity. The blocks are returned for the caller to write once it
    /// has released the lock ([`Shared::write_spilled`]); blocks already on their way do not
    /// count as in RAM.
    pub(super) fn spill_if_needed(&self, s: &mut State) -> Option<SpillWrites> {
        let limit = self.engine.pipeline.pools.spill_above_bytes;
        if limit == 0 || s.failure.is_some() {
            return None;
        }
        let mut blocks = Vec::new();
        while self.pool.in_use().saturating_sub(s.spill_writing) > limit {
            let queues = s.kernels.iter().enumerate().flat_map(|(k, ks)| {
                ks.queues
                    .iter()
                    .map(move |(&c, q)| (q.spillable_bytes(), k, c))
            });
            let floor = spill_floor(self.pool.in_use(), self.pool.capacity());
            let Some((bytes, kernel, chunk)) = spill_victim(queues, floor) else {
                break;
            };
            if s.spill.is_none() {
                let dir = self.engine.pipeline.spill_dir();
                match crate::spill::SpillFile::create(&dir, limit) {
                    Ok(mut f) => {
                        f.limit = self.engine.pipeline.pools.spill_max_bytes.or_else(|| {
                            crate::out_of_core::free_bytes(&dir).map(|free| free / 10 * 9)
                        });
                        s.spill = Some(f);
                    }
                    Err(e) => {
                        s.failure.get_or_insert(e);
                        break;
                    }
                }
            }
            let file = s.spill.as_mut().expect("created above");
            if let Some(max) = file.limit.filter(|&max| file.len() + bytes as u64 > max) {
                let message = format!(
                    "the spill file would pass {} MiB, the most it may take ({}): the pipeline \
                     makes items faster than it consumes them{}",
                    max >> 20,
                    match self.engine.pipeline.pools.spill_max_bytes {
                        Some(_) => "pools.spill_max_bytes".to_owned(),
                        None => format!(
                            "nine tenths of the free space in {}",
                            self.engine.pipeline.spill_dir().display()
                        ),
                    },
                    match self.engine.warnings.is_empty() {
                        true => String::new(),
                        false => format!(" ({})", self.engine.warnings.join("; ")),
                    }
                );
                s.failure.get_or_insert(Error::pipeline(
                    &self.engine.pipeline.source_path,
                    "pools.spill_max_bytes",
                    message,
                ));
                self.work.notify_all();
                break;
            }
            let q = s.kernels[kernel]
                .queues
                .get_mut(&chunk)
                .expect("queue found above");
            let writes = q.spill(file);
            if writes.is_empty() {
                tracing::debug!("queue of {bytes} bytes has only its front block in RAM");
                break;
            }
            for (offset, data) in writes {
                s.spill_writing += data.len() as u64;
                blocks.push(SpillWrite {
                    kernel,
                    chunk,
                    offset,
                    data,
                });
            }
        }
        if blocks.is_empty() {
            return None;
        }
        let io = s
            .spill
            .as_ref()
            .expect("spilled blocks imply a spill file")
            .io();
        Some(SpillWrites { io, blocks })
    }

    /// Writes blocks [`Shared::spill_if_needed`] took out of RAM, without the lock; then,
    /// under it, records them written, which frees their memory; then, without it again,
    /// waits for the oldest writes past the spill window to reach the disk.
    pub(super) fn write_spilled(&self, writes: SpillWrites) {
        let results: Vec<Result<()>> = writes
            .blocks
            .iter()
            .map(|b| writes.io.write(b.data.as_slice(), b.offset))
            .collect();
        let settle = {
            let mut s = self.state.lock();
            let mut settle = Vec::new();
            for (b, result) in writes.blocks.iter().zip(results) {
                let len = b.data.len() as u64;
                s.spill_writing -= len;
                if let Err(e) = result {
                    // The block stays in memory, where its items are still taken from.
                    s.failure.get_or_insert(e);
                    self.work.notify_all();
                    continue;
                }
                let taken = s.kernels[b.kernel]
                    .queues
                    .get_mut(&b.chunk)
                    .and_then(|q| q.wrote(b.offset));
                let file = s.spill.as_mut().expect("spilled blocks imply a spill file");
                settle.extend(file.wrote(b.offset, len));
                file.discard(taken.map_or(len, |t| t as u64));
            }
            settle
        };
        let io = writes.io.clone();
        drop(writes);
        io.settle(&settle);
    }

    /// Reads a task's spilled items back into its batch, without the lock, then reports the
    /// ranges read (under it), which frees their space in the spill file.
    pub(super) fn read_spilled(&self, task: &mut Task) -> Result<()> {
        let Some((reader, reads)) = task.spilled.take() else {
            return Ok(());
        };
        let buf = task.items.as_mut().expect("spilled reads go into a batch");
        let started = Instant::now();
        let result = reader.read_all_into(buf, &reads);
        let waited = started.elapsed();
        let mut s = self.state.lock();
        let file = s.spill.as_mut().expect("spilled blocks imply a spill file");
        for r in &reads {
            file.finish_read(r);
        }
        file.read_calls += *result.as_ref().unwrap_or(&0);
        file.read_wait += waited;
        result.map(|_| ())
    }
}

/// The fewest bytes a queue must have behind its front block to be spilled while the
/// transient pool is within its capacity ([`spill_floor`]). Spilling any queue gave a
/// scene larger than the RAM limit batches whose items came back in many small reads, each
/// behind the chunk reads: its execution threads waited far longer for them than with this
/// floor, for about as many bytes spilled (docs/benchmarks.md, "Settings chosen by
/// measurement").
pub(super) const SPILL_MIN_BYTES: usize = 256 << 10;

/// The fewest bytes behind its front block that make a queue worth spilling, with `in_use`
/// bytes of the transient pool's `capacity` taken: [`SPILL_MIN_BYTES`], or any when the
/// pool is over its capacity (RAM's bound comes first). Late in a run most queues are
/// small, and their blocks would come back as many small reads, each waiting behind the
/// chunk reads for the disk.
pub(super) fn spill_floor(in_use: u64, capacity: u64) -> usize {
    if in_use > capacity {
        1
    } else {
        SPILL_MIN_BYTES
    }
}

/// Of `(spillable bytes, kernel, chunk)` per queue, the one to spill: the most bytes, at
/// least `floor`.
pub(super) fn spill_victim(
    queues: impl Iterator<Item = (usize, usize, u32)>,
    floor: usize,
) -> Option<(usize, usize, u32)> {
    queues.max().filter(|q| q.0 >= floor)
}
