//! The transient-data pool: 16-byte-aligned byte buffers in power-of-two size classes,
//! recycled through per-class free lists so that steady-state execution allocates nothing.
//!
//! The pool's capacity (`pools.transient_bytes`) is fixed at start-up. It is a budget, not a
//! hard wall: the engine stops pumping sources while more than half of it is in use, which
//! bounds the work in flight; a request past the capacity is still served (refusing it
//! mid-task could deadlock the pipeline) and counted as over-capacity in the statistics.
//! A returned buffer is kept for reuse while the bytes in use and on the free lists stay
//! within the capacity, and goes back to the system past it: so the pool's memory follows
//! its budget, and when queues spill to disk, what they free is reused instead of being
//! given back and faulted in again (a real share of a spilling run's time when only the
//! spill threshold's worth was kept).

use parking_lot::Mutex;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::Arc;

#[repr(C, align(16))]
#[derive(Clone, Copy)]
struct Block([u8; 16]);

const MIN_CLASS_BYTES: usize = 4096;
const CLASSES: usize = 40;

fn class_of(bytes: usize) -> usize {
    let bytes = bytes.max(MIN_CLASS_BYTES).next_power_of_two();
    (bytes.trailing_zeros() - MIN_CLASS_BYTES.trailing_zeros()) as usize
}

fn class_bytes(class: usize) -> usize {
    MIN_CLASS_BYTES << class
}

struct PoolInner {
    capacity: u64,
    free: Mutex<Vec<Vec<Vec<Block>>>>,
    free_bytes: AtomicU64,
    in_use: AtomicU64,
    peak_in_use: AtomicU64,
    allocations: AtomicU64,
    reuses: AtomicU64,
    over_capacity: AtomicU64,
}

/// Counters of a [`Pool`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PoolStats {
    /// Configured capacity in bytes.
    pub capacity_bytes: u64,
    /// Largest number of bytes handed out at once.
    pub peak_in_use_bytes: u64,
    /// Buffers created from the system allocator.
    pub allocations: u64,
    /// Buffers served from a free list.
    pub reuses: u64,
    /// Requests served while the pool was past its capacity.
    pub over_capacity_requests: u64,
}

/// A shared pool of transient buffers.
#[derive(Clone)]
pub struct Pool {
    inner: Arc<PoolInner>,
}

impl Pool {
    /// A pool with a budget of `capacity` bytes.
    pub fn new(capacity: u64) -> Pool {
        Pool {
            inner: Arc::new(PoolInner {
                capacity,
                free: Mutex::new(vec![Vec::new(); CLASSES]),
                free_bytes: AtomicU64::new(0),
                in_use: AtomicU64::new(0),
                peak_in_use: AtomicU64::new(0),
                allocations: AtomicU64::new(0),
                reuses: AtomicU64::new(0),
                over_capacity: AtomicU64::new(0),
            }),
        }
    }

    /// An empty buffer able to hold at least `min_bytes` without growing.
    pub fn get(&self, min_bytes: usize) -> Buf {
        let class = class_of(min_bytes);
        let bytes = class_bytes(class);
        let inner = &self.inner;
        let recycled = inner.free.lock()[class].pop();
        let words = match recycled {
            Some(words) => {
                inner.free_bytes.fetch_sub(bytes as u64, Relaxed);
                inner.reuses.fetch_add(1, Relaxed);
                words
            }
            None => {
                inner.allocations.fetch_add(1, Relaxed);
                vec![Block([0; 16]); bytes / 16]
            }
        };
        let now = inner.in_use.fetch_add(bytes as u64, Relaxed) + bytes as u64;
        inner.peak_in_use.fetch_max(now, Relaxed);
        if now > inner.capacity {
            inner.over_capacity.fetch_add(1, Relaxed);
        }
        Buf {
            words,
            len: 0,
            pool: Some(self.clone()),
        }
    }

    /// Bytes currently handed out.
    pub fn in_use(&self) -> u64 {
        self.inner.in_use.load(Relaxed)
    }

    /// The configured capacity.
    pub fn capacity(&self) -> u64 {
        self.inner.capacity
    }

    /// Counters so far.
    pub fn stats(&self) -> PoolStats {
        let i = &self.inner;
        PoolStats {
            capacity_bytes: i.capacity,
            peak_in_use_bytes: i.peak_in_use.load(Relaxed),
            allocations: i.allocations.load(Relaxed),
            reuses: i.reuses.load(Relaxed),
            over_capacity_requests: i.over_capacity.load(Relaxed),
        }
    }

    fn put(&self, words: Vec<Block>) {
        let bytes = words.len() * 16;
        let inner = &self.inner;
        let in_use = inner.in_use.fetch_sub(bytes as u64, Relaxed) - bytes as u64;
        // Keep it while in-use and free bytes fit the capacity; else back to the system.
        if in_use + inner.free_bytes.load(Relaxed) + bytes as u64 <= inner.capacity {
            inner.free_bytes.fetch_add(bytes as u64, Relaxed);
            inner.free.lock()[class_of(bytes)].push(words);
        }
    }
}

/// A 16-byte-aligned byte buffer from a [`Pool`]; returns to it on drop.
pub struct Buf {
    words: Vec<Block>,
    len: usize,
    pool: Option<Pool>,
}

impl Buf {
    /// Bytes in use.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no bytes are in use.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes the buffer holds without growing.
    pub fn capacity(&self) -> usize {
        self.words.len() * 16
    }

    /// The bytes in use.
    pub fn as_slice(&self) -> &[u8] {
        // SAFETY: Block is 16 plain bytes; len <= capacity.
        unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast(), self.len) }
    }

    /// The bytes in use, writable.
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        // SAFETY: as in `as_slice`; `&mut self` makes the view unique.
        unsafe { std::slice::from_raw_parts_mut(self.words.as_mut_ptr().cast(), self.len) }
    }

    /// Grows the used length by `n` bytes (zeroed only if never written before) and returns them.
    pub fn extend_uninit(&mut self, n: usize) -> &mut [u8] {
        let needed = self.len + n;
        if needed > self.capacity() {
            let pool = self.pool.clone().expect("pooled buffer");
            let mut bigger = pool.get(needed.max(self.capacity() * 2));
            bigger.extend_from_slice(self.as_slice());
            std::mem::swap(self, &mut bigger);
        }
        let start = self.len;
        self.len = needed;
        // SAFETY: as above; the range lies inside the allocation.
        unsafe {
            std::slice::from_raw_parts_mut(self.words.as_mut_ptr().cast::<u8>().add(start), n)
        }
    }

    /// Shortens the used length to `len` bytes (no-op if it is shorter already).
    pub fn truncate(&mut self, len: usize) {
        self.len = self.len.min(len);
    }

    /// Appends bytes.
    pub fn extend_from_slice(&mut self, bytes: &[u8]) {
        self.extend_uninit(bytes.len()).copy_from_slice(bytes);
    }
}

impl Drop for Buf {
    fn drop(&mut self) {
        if let Some(pool) = self.pool.take() {
            pool.put(std::mem::take(&mut self.words));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_are_aligned_recycled_and_counted() {
        let pool = Pool::new(1 << 20);
        let mut a = pool.get(100);
        assert_eq!(a.as_slice().as_ptr() as usize % 16, 0);
        a.extend_from_slice(&[7u8; 5000]);
        assert_eq!(a.len(), 5000);
        assert!(a.as_slice().iter().all(|&b| b == 7));
        assert_eq!(pool.in_use(), 8192);
        drop(a);
        assert_eq!(pool.in_use(), 0);
        let _b = pool.get(8000);
        let s = pool.stats();
        assert_eq!(s.reuses, 1);
        assert_eq!(s.peak_in_use_bytes, 4096 + 8192);
    }

    #[test]
    fn returned_buffers_are_kept_only_while_in_use_and_free_fit_the_capacity() {
        let pool = Pool::new(64 << 10);
        let held: Vec<Buf> = (0..12).map(|_| pool.get(4096)).collect();
        let mut big = pool.get(16 << 10);
        big.extend_from_slice(&[1; 100]);
        assert_eq!(pool.in_use(), (48 + 16) << 10);
        // 48 KiB in use: the 16 KiB buffer fits beside it and is kept.
        drop(big);
        let again = pool.get(16 << 10);
        assert_eq!(pool.stats().reuses, 1);
        drop(again);
        // Past the capacity nothing more is kept: 48 KiB in use, 16 KiB free, and another
        // 16 KiB buffer (over capacity while held) goes back to the system when returned.
        let extra = pool.get(16 << 10);
        assert_eq!(pool.stats().reuses, 2);
        let over = pool.get(16 << 10);
        assert_eq!(pool.stats().over_capacity_requests, 1);
        drop(over);
        drop(extra);
        drop(held);
        let kept = pool.inner.free_bytes.load(Relaxed);
        assert!(kept <= 64 << 10, "{kept} bytes kept");
        assert_eq!(kept, 64 << 10, "everything that fits is kept");
    }
}
