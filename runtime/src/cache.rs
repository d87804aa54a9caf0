//! The static-data cache, RAM tier.
//!
//! Invariants:
//! - resident plus in-flight bytes never exceed the budget (space is reserved before a read
//!   starts, and the peak is recorded so tests can check it);
//! - storage is read only on a miss, and a chunk being read by one thread is waited for, not
//!   read again, by the others (the scheduler's T tag);
//! - a pinned chunk (in use by a task) is never evicted; among unpinned chunks the victim is
//!   the one with the least pending work (queued items that need it), then the least recently
//!   used, so the cache keeps what the queues are about to ask for;
//! - a prefetch never evicts a chunk another prefetch brought in until a task has pinned it,
//!   so reads ahead cannot evict each other's chunks before their work runs.
//!
//! The GPU tier (one `gpu::VramTier` per device) sits above this one: a device uploads a
//! chunk from here and publishes that it holds it with [`Cache::set_gpu_owner`], which
//! [`Residency::gpu`] reports to the scheduler (tags G and O).

use crate::error::{Error, Result};
use crate::static_data::{ChunkData, StaticData};
use parking_lot::{Condvar, Mutex};
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Instant;

const NO_GPU: u32 = u32::MAX;

/// Where a chunk is, as the scheduler's location tags need it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Residency {
    /// In RAM (tag C).
    pub ram: bool,
    /// Being read into RAM (tag T).
    pub loading: bool,
    /// The GPU holding it, if any (tags G and O).
    pub gpu: Option<u32>,
}

enum Slot {
    Absent,
    Loading,
    Resident(Arc<ChunkData>),
}

impl Slot {
    /// The value [`Cache::located`] mirrors this slot as.
    fn location(&self) -> u8 {
        match self {
            Slot::Absent => ABSENT,
            Slot::Loading => LOADING,
            Slot::Resident(_) => RESIDENT,
        }
    }
}

const ABSENT: u8 = 0;
const LOADING: u8 = 1;
const RESIDENT: u8 = 2;

struct Entry {
    slot: Slot,
    pins: u32,
    last_use: u64,
    /// Read ahead and not pinned since: no prefetch evicts it, so reads ahead cannot undo
    /// each other before their work runs.
    fresh: bool,
}

struct CacheState {
    entries: Vec<Entry>,
    used: u64,
    clock: u64,
}

/// Cache counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CacheStats {
    /// RAM budget in bytes.
    pub budget_bytes: u64,
    /// Acquisitions served from RAM (including waits for another thread's read).
    pub hits: u64,
    /// Acquisitions that read storage.
    pub misses: u64,
    /// Bytes read from storage.
    pub bytes_read: u64,
    /// Chunks evicted.
    pub evictions: u64,
    /// Largest resident-plus-reserved byte count seen.
    pub peak_resident_bytes: u64,
    /// Seconds spent reading and verifying chunks.
    pub load_seconds: f64,
    /// Reads started ahead of need (by [`Cache::begin_prefetch`]).
    pub prefetches: u64,
    /// Evictions made to give a prefetch room (counted in `evictions` too).
    pub prefetch_evictions: u64,
}

/// What a prefetch may evict to make room ([`Cache::begin_prefetch`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrefetchRoom {
    /// Nothing: only free room.
    Free,
    /// Chunks no queued item needs (`storage.prefetch_evicts_idle`, and the reads ahead of
    /// `storage.read_ahead_when_idle`).
    Idle,
    /// Chunks with under 1/[`LIGHTER`] of the prefetched chunk's pending items (the engine
    /// allows it when the processors are about to run out of work in RAM:
    /// `storage.prefetch_when_dry`).
    LighterChunks,
}

/// See [`PrefetchRoom::LighterChunks`].
pub const LIGHTER: u64 = 4;

/// The RAM tier of the static-data cache.
pub struct Cache {
    data: Arc<StaticData>,
    budget: u64,
    state: Mutex<CacheState>,
    changed: Condvar,
    pending: Vec<AtomicU64>,
    /// Per chunk: where its slot is (`ABSENT`, `LOADING`, `RESIDENT`), written under the
    /// state lock with the slot, so that the scheduler reads residency without the lock.
    located: Vec<AtomicU8>,
    /// Per chunk: the GPU holding it, or `NO_GPU`.
    gpu_owner: Vec<std::sync::atomic::AtomicU32>,
    hits: AtomicU64,
    misses: AtomicU64,
    bytes_read: AtomicU64,
    evictions: AtomicU64,
    peak: AtomicU64,
    load_nanos: AtomicU64,
    prefetches: AtomicU64,
    prefetch_evictions: AtomicU64,
    /// Prefetches begun and not yet finished.
    prefetching: AtomicU64,
}

/// A chunk pinned in RAM for the lifetime of the guard.
pub struct ChunkGuard<'a> {
    cache: &'a Cache,
    chunk: u32,
    data: Arc<ChunkData>,
    read: bool,
}

impl ChunkGuard<'_> {
    /// Whether this acquisition read the chunk from storage (a miss).
    pub fn was_read(&self) -> bool {
        self.read
    }

    /// Bytes the chunk occupies.
    pub fn bytes(&self) -> u64 {
        self.data.resident_bytes()
    }

    /// The chunk's payload.
    pub fn payload(&self) -> &[u8] {
        self.data.payload()
    }
}

impl Drop for ChunkGuard<'_> {
    fn drop(&mut self) {
        let mut s = self.cache.state.lock();
        s.entries[self.chunk as usize].pins -= 1;
        drop(s);
        self.cache.changed.notify_all();
    }
}

impl Cache {
    /// A cache over `data` with a RAM budget of `budget` bytes. Every chunk must fit alone.
    pub fn new(data: Arc<StaticData>, budget: u64) -> Result<Cache> {
        if let Some((id, c)) = data
            .chunks
            .iter()
            .enumerate()
            .max_by_key(|(_, c)| c.resident_bytes())
        {
            if c.resident_bytes() > budget {
                return Err(Error::static_data(
                    &c.path,
                    format!(
                        "chunk {id} needs {} bytes, more than the whole RAM cache budget (cache.ram_bytes = {budget})",
                        c.resident_bytes()
                    ),
                ));
            }
        }
        let n = data.chunks.len();
        let entries = (0..n)
            .map(|_| Entry {
                slot: Slot::Absent,
                pins: 0,
                last_use: 0,
                fresh: false,
            })
            .collect();
        Ok(Cache {
            data,
            budget,
            state: Mutex::new(CacheState {
                entries,
                used: 0,
                clock: 0,
            }),
            changed: Condvar::new(),
            pending: (0..n).map(|_| AtomicU64::new(0)).collect(),
            located: (0..n).map(|_| AtomicU8::new(ABSENT)).collect(),
            gpu_owner: (0..n)
                .map(|_| std::sync::atomic::AtomicU32::new(NO_GPU))
                .collect(),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            bytes_read: AtomicU64::new(0),
            evictions: AtomicU64::new(0),
            peak: AtomicU64::new(0),
            load_nanos: AtomicU64::new(0),
            prefetches: AtomicU64::new(0),
            prefetch_evictions: AtomicU64::new(0),
            prefetching: AtomicU64::new(0),
        })
    }

    /// Number of chunks.
    pub fn chunk_count(&self) -> usize {
        self.pending.len()
    }

    /// Records how many queued items currently need `chunk`, over all kernels (guides
    /// eviction).
    pub fn set_pending(&self, chunk: u32, items: u64) {
        self.pending[chunk as usize].store(items, Relaxed);
    }

    /// Where `chunk` is now.
    pub fn residency(&self, chunk: u32) -> Residency {
        let owner = self.gpu_owner[chunk as usize].load(Relaxed);
        let gpu = (owner != NO_GPU).then_some(owner);
        let at = self.located[chunk as usize].load(Relaxed);
        Residency {
            ram: at == RESIDENT,
            loading: at == LOADING,
            gpu,
        }
    }

    /// Puts `slot` in entry `i` and mirrors where that leaves the chunk in `located`.
    fn set_slot(&self, s: &mut CacheState, i: usize, slot: Slot) {
        self.located[i].store(slot.location(), Relaxed);
        s.entries[i].fresh = false;
        s.entries[i].slot = slot;
    }

    /// Records which GPU's tier holds `chunk` (`None`: no GPU's).
    pub fn set_gpu_owner(&self, chunk: u32, gpu: Option<u32>) {
        self.gpu_owner[chunk as usize].store(gpu.unwrap_or(NO_GPU), Relaxed);
    }

    /// The GPU whose tier holds `chunk`.
    pub fn gpu_owner(&self, chunk: u32) -> Option<u32> {
        let o = self.gpu_owner[chunk as usize].load(Relaxed);
        (o != NO_GPU).then_some(o)
    }

    /// Pins `chunk` in RAM, reading it from storage if it is not there.
    pub fn acquire(&self, chunk: u32) -> Result<ChunkGuard<'_>> {
        let i = chunk as usize;
        let need = self.data.chunks[i].resident_bytes();
        let mut s = self.state.lock();
        loop {
            s.clock += 1;
            let now = s.clock;
            match &s.entries[i].slot {
                Slot::Resident(data) => {
                    let data = data.clone();
                    let e = &mut s.entries[i];
                    e.pins += 1;
                    e.last_use = now;
                    e.fresh = false;
                    self.hits.fetch_add(1, Relaxed);
                    return Ok(ChunkGuard {
                        cache: self,
                        chunk,
                        data,
                        read: false,
                    });
                }
                Slot::Loading => self.changed.wait(&mut s),
                Slot::Absent => {
                    if s.used + need > self.budget && !self.evict_one(&mut s) {
                        // Everything resident is pinned: wait for a task to finish.
                        self.changed.wait(&mut s);
                        continue;
                    }
                    if s.used + need > self.budget {
                        continue;
                    }
                    s.used += need;
                    self.peak.fetch_max(s.used, Relaxed);
                    self.set_slot(&mut s, i, Slot::Loading);
                    self.misses.fetch_add(1, Relaxed);
                    drop(s);
                    let started = Instant::now();
                    let loaded = self.data.read(chunk);
                    self.load_nanos
                        .fetch_add(started.elapsed().as_nanos() as u64, Relaxed);
                    self.bytes_read.fetch_add(need, Relaxed);
                    s = self.state.lock();
                    match loaded {
                        Ok(data) => {
                            let data = Arc::new(data);
                            self.set_slot(&mut s, i, Slot::Resident(data.clone()));
                            let e = &mut s.entries[i];
                            e.pins += 1;
                            e.last_use = now;
                            drop(s);
                            self.changed.notify_all();
                            return Ok(ChunkGuard {
                                cache: self,
                                chunk,
                                data,
                                read: true,
                            });
                        }
                        Err(err) => {
                            self.set_slot(&mut s, i, Slot::Absent);
                            s.used -= need;
                            drop(s);
                            self.changed.notify_all();
                            return Err(err);
                        }
                    }
                }
            }
        }
    }

    /// Reserves room for `chunk` and marks it as being read (tag T), if it is absent and has
    /// pending work; then the caller reads it with [`Cache::finish_prefetch`] on an I/O
    /// thread. False when nothing was started.
    ///
    /// Room comes from the free part of the budget, and `room` says what else a prefetch may
    /// evict to make it, only when that makes enough room: resident chunks that are unpinned
    /// and have little or no pending work, fewest pending items first, then least recently
    /// used.
    pub fn begin_prefetch(&self, chunk: u32, room: PrefetchRoom) -> bool {
        let i = chunk as usize;
        let need = self.data.chunks[i].resident_bytes();
        let pending = self.pending[i].load(Relaxed);
        if pending == 0 {
            return false;
        }
        let mut s = self.state.lock();
        if !matches!(s.entries[i].slot, Slot::Absent) {
            return false;
        }
        let evictable = match room {
            PrefetchRoom::Free => None,
            PrefetchRoom::Idle => Some(0),
            PrefetchRoom::LighterChunks => Some((pending - 1) / LIGHTER),
        };
        if s.used + need > self.budget
            && !evictable.is_some_and(|most| self.evict_for(&mut s, need, most))
        {
            return false;
        }
        s.used += need;
        self.peak.fetch_max(s.used, Relaxed);
        self.set_slot(&mut s, i, Slot::Loading);
        self.misses.fetch_add(1, Relaxed);
        self.prefetches.fetch_add(1, Relaxed);
        self.prefetching.fetch_add(1, Relaxed);
        true
    }

    /// Prefetches begun and not yet finished.
    pub fn prefetching(&self) -> u64 {
        self.prefetching.load(Relaxed)
    }

    /// Reads a chunk [`Cache::begin_prefetch`] reserved and makes it resident (unpinned). A
    /// failed read leaves it absent: the task that needs it reads it again and reports the
    /// error. The bytes read, or `None` when the read failed.
    pub fn finish_prefetch(&self, chunk: u32) -> Option<u64> {
        let i = chunk as usize;
        let need = self.data.chunks[i].resident_bytes();
        let started = Instant::now();
        let loaded = self.data.read(chunk);
        self.load_nanos
            .fetch_add(started.elapsed().as_nanos() as u64, Relaxed);
        self.bytes_read.fetch_add(need, Relaxed);
        let mut s = self.state.lock();
        s.clock += 1;
        let now = s.clock;
        let read = match loaded {
            Ok(data) => {
                self.set_slot(&mut s, i, Slot::Resident(Arc::new(data)));
                s.entries[i].last_use = now;
                s.entries[i].fresh = true;
                Some(need)
            }
            Err(err) => {
                tracing::debug!("prefetch of chunk {chunk} failed: {err}");
                self.set_slot(&mut s, i, Slot::Absent);
                s.used -= need;
                None
            }
        };
        self.prefetching.fetch_sub(1, Relaxed);
        drop(s);
        self.changed.notify_all();
        read
    }

    /// Evicts unpinned resident chunks with at most `most_pending` pending items, fewest first
    /// and then least recently used, until `need` more bytes fit; evicts nothing and returns
    /// false when they cannot make room. A chunk read ahead and not pinned since is not
    /// evicted: its work has not run yet.
    fn evict_for(&self, s: &mut CacheState, need: u64, most_pending: u64) -> bool {
        let mut idle: Vec<(u64, u64, usize)> = s
            .entries
            .iter()
            .enumerate()
            .filter(|&(_, e)| e.pins == 0 && !e.fresh && matches!(e.slot, Slot::Resident(_)))
            .map(|(j, e)| (self.pending[j].load(Relaxed), e.last_use, j))
            .filter(|&(pending, _, _)| pending <= most_pending)
            .collect();
        let idle_bytes: u64 = idle
            .iter()
            .map(|&(_, _, j)| self.data.chunks[j].resident_bytes())
            .sum();
        if s.used + need > self.budget + idle_bytes {
            return false;
        }
        idle.sort_unstable();
        for (_, _, j) in idle {
            if s.used + need <= self.budget {
                break;
            }
            self.set_slot(s, j, Slot::Absent);
            s.used -= self.data.chunks[j].resident_bytes();
            self.evictions.fetch_add(1, Relaxed);
            self.prefetch_evictions.fetch_add(1, Relaxed);
        }
        true
    }

    /// Evicts the best unpinned resident chunk; false if there is none.
    fn evict_one(&self, s: &mut CacheState) -> bool {
        let victim = s
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| e.pins == 0 && matches!(e.slot, Slot::Resident(_)))
            .min_by_key(|(i, e)| (self.pending[*i].load(Relaxed), e.last_use))
            .map(|(i, _)| i);
        let Some(v) = victim else { return false };
        self.set_slot(s, v, Slot::Absent);
        s.used -= self.data.chunks[v].resident_bytes();
        self.evictions.fetch_add(1, Relaxed);
        true
    }

    /// Counters so far.
    pub fn stats(&self) -> CacheStats {
        CacheStats {
            budget_bytes: self.budget,
            hits: self.hits.load(Relaxed),
            misses: self.misses.load(Relaxed),
            bytes_read: self.bytes_read.load(Relaxed),
            evictions: self.evictions.load(Relaxed),
            peak_resident_bytes: self.peak.load(Relaxed),
            load_seconds: self.load_nanos.load(Relaxed) as f64 * 1e-9,
            prefetches: self.prefetches.load(Relaxed),
            prefetch_evictions: self.prefetch_evictions.load(Relaxed),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    /// A test's chunk directory, removed when the test passes (kept for a look when it fails).
    struct ScratchChunks(PathBuf);

    impl std::ops::Deref for ScratchChunks {
        type Target = Path;
        fn deref(&self) -> &Path {
            &self.0
        }
    }

    impl Drop for ScratchChunks {
        fn drop(&mut self) {
            if !std::thread::panicking() {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
    }

    /// Writes `sizes.len()` chunks whose payload bytes are all `id as u8` and a manifest into
    /// a fresh directory named after the test.
    fn write_chunks(name: &str, sizes: &[usize]) -> ScratchChunks {
        let dir = std::env::temp_dir().join(format!("outcore-cache-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut table = Vec::new();
        for (id, &size) in sizes.iter().enumerate() {
            let payload = vec![id as u8; size];
            let file = format!("c{id}.bin");
            let mut bytes = Vec::new();
            outcore_kernel_api::chunk::write_chunk(&mut bytes, 9, id as u32, &payload).unwrap();
            std::fs::write(dir.join(&file), bytes).unwrap();
            table.push(
                serde_json::json!({"id": id, "file": file, "kind": 9, "bytes": size,
                "checksum": format!("{:016x}", outcore_kernel_api::chunk::checksum(&payload))}),
            );
        }
        let manifest = serde_json::json!({"format_version": 1, "chunks": table});
        std::fs::write(dir.join("manifest.json"), manifest.to_string()).unwrap();
        ScratchChunks(dir)
    }

    #[test]
    fn randomized_workload_never_exceeds_the_budget() {
        let sizes: Vec<usize> = (0..12).map(|i| 1000 + (i * 7919) % 5000).collect();
        let dir = write_chunks("random", &sizes);
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let largest = data
            .chunks
            .iter()
            .map(|c| c.resident_bytes())
            .max()
            .unwrap();
        let total: u64 = data.chunks.iter().map(|c| c.resident_bytes()).sum();
        for budget in [largest, largest * 2, total / 2, total] {
            let cache = Cache::new(data.clone(), budget).unwrap();
            std::thread::scope(|s| {
                for t in 0..4u64 {
                    let cache = &cache;
                    s.spawn(move || {
                        let mut x = 0x2545_f491_4f6c_dd1d ^ t;
                        for _ in 0..300 {
                            x ^= x << 13;
                            x ^= x >> 7;
                            x ^= x << 17;
                            let chunk = (x % 12) as u32;
                            cache.set_pending(chunk, x % 3);
                            let g = cache.acquire(chunk).unwrap();
                            assert!(g.payload().iter().all(|&b| b == chunk as u8));
                            assert_eq!(g.payload().len(), 1000 + (chunk as usize * 7919) % 5000);
                        }
                    });
                }
            });
            let s = cache.stats();
            assert!(
                s.peak_resident_bytes <= budget,
                "peak {} > budget {budget}",
                s.peak_resident_bytes
            );
            assert_eq!(s.hits + s.misses, 1200);
            if budget == total {
                assert_eq!(
                    s.misses, 12,
                    "with room for everything each chunk is read once"
                );
                assert_eq!(s.evictions, 0);
            }
        }
    }

    #[test]
    fn eviction_prefers_chunks_without_pending_work() {
        let dir = write_chunks("pending", &[100, 100, 100]);
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let one = data.chunks[0].resident_bytes();
        let cache = Cache::new(data, 2 * one).unwrap();
        drop(cache.acquire(0).unwrap());
        drop(cache.acquire(1).unwrap());
        // Chunk 0 is older, but chunk 1 has no pending work: chunk 1 goes.
        cache.set_pending(0, 5);
        drop(cache.acquire(2).unwrap());
        assert!(cache.residency(0).ram);
        assert!(!cache.residency(1).ram);
    }

    #[test]
    fn a_prefetch_evicts_only_idle_chunks_and_only_when_that_makes_room() {
        let dir = write_chunks("prefetch", &[100, 100, 100, 100]);
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let one = data.chunks[0].resident_bytes();
        let cache = Cache::new(data, 2 * one).unwrap();
        let pinned = cache.acquire(0).unwrap();
        drop(cache.acquire(1).unwrap());
        // Nothing queued for chunk 2: nothing to read ahead.
        assert!(!cache.begin_prefetch(2, PrefetchRoom::Idle));
        cache.set_pending(2, 7);
        // Full budget, and eviction not allowed: no room.
        assert!(!cache.begin_prefetch(2, PrefetchRoom::Free));
        // Chunk 1 has pending work: it does not go for a prefetch either.
        cache.set_pending(1, 1);
        assert!(!cache.begin_prefetch(2, PrefetchRoom::Idle));
        assert!(cache.residency(1).ram);
        // Idle and unpinned: it goes; the pinned chunk 0 stays.
        cache.set_pending(1, 0);
        assert!(cache.begin_prefetch(2, PrefetchRoom::Idle));
        assert!(cache.residency(2).loading && !cache.residency(1).ram && cache.residency(0).ram);
        cache.finish_prefetch(2);
        assert!(cache.residency(2).ram);
        // Only pinned or pending chunks are resident: no room is made.
        cache.set_pending(2, 1);
        cache.set_pending(3, 1);
        assert!(!cache.begin_prefetch(3, PrefetchRoom::Idle));
        assert!(cache.residency(2).ram);
        let s = cache.stats();
        assert_eq!((s.prefetches, s.prefetch_evictions), (1, 1));
        assert!(s.peak_resident_bytes <= 2 * one);
        drop(pinned);
    }

    #[test]
    fn a_prefetch_for_a_dry_spell_evicts_only_chunks_with_a_quarter_of_its_work() {
        let dir = write_chunks("lighter", &[100, 100, 100]);
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let one = data.chunks[0].resident_bytes();
        let cache = Cache::new(data, 2 * one).unwrap();
        let pinned = cache.acquire(0).unwrap();
        drop(cache.acquire(1).unwrap());
        cache.set_pending(1, 3);
        // 3 pending items are not under a quarter of 12.
        cache.set_pending(2, 12);
        assert!(!cache.begin_prefetch(2, PrefetchRoom::LighterChunks));
        assert!(!cache.begin_prefetch(2, PrefetchRoom::Idle));
        assert!(cache.residency(1).ram && cache.prefetching() == 0);
        // They are under a quarter of 13.
        cache.set_pending(2, 13);
        assert!(cache.begin_prefetch(2, PrefetchRoom::LighterChunks));
        assert!(cache.residency(2).loading && !cache.residency(1).ram && cache.residency(0).ram);
        assert_eq!(cache.prefetching(), 1);
        cache.finish_prefetch(2);
        assert!(cache.residency(2).ram && cache.prefetching() == 0);
        drop(pinned);
    }

    #[test]
    fn a_chunk_read_ahead_is_not_evicted_by_another_read_ahead_before_its_work_runs() {
        let dir = write_chunks("fresh", &[100, 100, 100]);
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let one = data.chunks[0].resident_bytes();
        let cache = Cache::new(data, one).unwrap();
        cache.set_pending(0, 1);
        assert!(cache.begin_prefetch(0, PrefetchRoom::Idle));
        cache.finish_prefetch(0);
        // Chunk 0's queue has moved on (no pending items), but nothing has run on it yet.
        cache.set_pending(0, 0);
        cache.set_pending(1, 1);
        assert!(!cache.begin_prefetch(1, PrefetchRoom::Idle));
        assert!(!cache.begin_prefetch(1, PrefetchRoom::LighterChunks));
        assert!(cache.residency(0).ram);
        // Once a task has pinned it, it may go.
        drop(cache.acquire(0).unwrap());
        assert!(cache.begin_prefetch(1, PrefetchRoom::Idle));
        assert!(!cache.residency(0).ram && cache.residency(1).loading);
        cache.finish_prefetch(1);
        let s = cache.stats();
        assert_eq!((s.prefetches, s.prefetch_evictions), (2, 1));
        assert!(s.peak_resident_bytes <= one);
    }

    #[test]
    fn a_chunk_larger_than_the_budget_is_refused_up_front() {
        let dir = write_chunks("big", &[100, 5000]);
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let e = Cache::new(data, 1000).err().expect("refused").to_string();
        assert!(e.contains("c1.bin") && e.contains("cache.ram_bytes"), "{e}");
    }

    #[test]
    fn corrupt_and_truncated_chunks_name_the_file() {
        let dir = write_chunks("corrupt", &[100, 100]);
        let path = dir.join("c1.bin");
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[64 + 50] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let data = Arc::new(StaticData::open(&dir).unwrap());
        let cache = Cache::new(data, 10_000).unwrap();
        assert!(cache.acquire(0).is_ok());
        let e = cache.acquire(1).err().expect("corrupt").to_string();
        assert!(e.contains("c1.bin") && e.contains("corrupt payload"), "{e}");
        std::fs::write(&path, &bytes[..120]).unwrap();
        let e = StaticData::open(&dir).err().expect("truncated").to_string();
        assert!(e.contains("c1.bin") && e.contains("truncated"), "{e}");
    }
}
