//! Chunk reads off the execution threads: prefetch on the I/O threads, and reads ahead of
//! idle processors.

use super::*;

impl Shared<'_> {
    /// I/O thread `t`: reads the chunks the scheduler asks to prefetch until it is told to
    /// stop ([`STOP_IO`], sent once every execution thread has ended).
    pub(super) fn io_thread(&self, t: u32, rx: Receiver<u32>) {
        let mut events = Vec::new();
        for chunk in rx.iter().take_while(|&c| c != STOP_IO) {
            let started = Instant::now();
            let read = self.cache.finish_prefetch(chunk);
            if let (Some(bytes), true) = (read, self.trace.is_some()) {
                events.push(TraceEvent::io(t, &self.start, started, chunk, bytes));
            }
            // The chunk's queues may now be runnable (`S&C`): wake the processors waiting
            // for work. Taking the lock first means a processor that found nothing before
            // the read finished is already waiting, so it is woken.
            drop(self.state.lock());
            self.work.notify_all();
        }
        if let Some(trace) = &self.trace {
            trace.lock().extend(events);
        }
    }

    /// The scheduler's reads ahead of need, for a processor that found `candidates`, with
    /// `absent` the absent chunks that queued items need (by [`Shared::schedule`]'s keys).
    ///
    /// Normally one: the best absent chunk, into free room (or as
    /// `storage.prefetch_evicts_idle` and `storage.prefetch_when_dry` allow). With
    /// `storage.read_ahead_when_idle` and nothing for the processor in RAM, the best absent
    /// chunks up to `storage.io_threads` reads in flight, each into free room or room made by
    /// evicting chunks no queued item needs; their candidates are then tagged T, so the
    /// processor waits for a read in flight rather than starting one of its own. Where no
    /// such room is, the processor reads as it would without the option: evicting a chunk
    /// that queued work still needs is left to one read at a time.
    pub(super) fn read_ahead(
        &self,
        s: &mut State,
        candidates: &mut [Candidate],
        absent: &mut [AbsentQueue],
    ) {
        let storage = &self.engine.pipeline.storage;
        let idle = storage.read_ahead_when_idle
            && !candidates.iter().any(|c| c.tags.c || c.tags.n || c.tags.g);
        if idle {
            let mut slots = storage
                .io_threads
                .saturating_sub(self.cache.prefetching() as usize);
            // Several kernels may queue for one chunk: it is read once.
            absent.sort_unstable_by_key(|a| (a.key, a.chunk));
            for a in absent.iter().filter(|a| !a.wait) {
                let chunk = a.chunk;
                if slots == 0 {
                    break;
                }
                if self.prefetch(chunk, PrefetchRoom::Idle) {
                    slots -= 1;
                    s.sweep.visit(chunk);
                    for c in candidates.iter_mut().filter(|c| c.chunk == Some(chunk)) {
                        c.tags.t = true;
                    }
                }
            }
            return;
        }
        // The first best, as the scan met them.
        let Some(chunk) = absent.iter().min_by_key(|a| a.key).map(|a| a.chunk) else {
            return;
        };
        let dry = storage.prefetch_when_dry
            && self.cache.prefetching() == 0
            && !candidates
                .iter()
                .any(|c| c.tags.class == Class::P && (c.tags.c || c.tags.n || c.tags.t));
        let room = if dry {
            PrefetchRoom::LighterChunks
        } else if storage.prefetch_evicts_idle {
            PrefetchRoom::Idle
        } else {
            PrefetchRoom::Free
        };
        if self.prefetch(chunk, room) {
            s.sweep.visit(chunk);
        }
    }

    /// Starts reading `chunk` ahead of need, if prefetch is on and the cache can make `room`
    /// for it ([`PrefetchRoom`]); true when the read started.
    pub(super) fn prefetch(&self, chunk: u32, room: PrefetchRoom) -> bool {
        if let Some(tx) = &self.prefetch {
            if self.cache.begin_prefetch(chunk, room) {
                let _ = tx.send(chunk);
                return true;
            }
        }
        false
    }
}

/// The trace span of a chunk pin: `read chunk` (with the bytes read) on a miss, else
/// `acquire chunk`.
pub(super) fn acquire_event(
    p: ProcessorId,
    origin: &Instant,
    started: Instant,
    task: &Task,
    guard: &crate::cache::ChunkGuard<'_>,
) -> TraceEvent {
    let name = if guard.was_read() {
        "read chunk"
    } else {
        "acquire chunk"
    };
    let e = TraceEvent::new(p, name, origin, started, task.id, task.chunk, 0);
    if guard.was_read() {
        e.with_bytes(guard.bytes())
    } else {
        e
    }
}
