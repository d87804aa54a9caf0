//! Spilling of queued transient data to disk (`pools.spill_above_bytes`): when the transient
//! pool holds more than the threshold, queueing moves queue blocks, largest queues first
//! (and, within the pool's capacity, only queues with at least 256 KiB to move), into one
//! anonymous spill file, and a task taking items reads them back. So the work in flight
//! (paths, for the path tracer) is bounded by disk, not RAM.
//!
//! The file is created in `pools.spill_dir` (default: the system temporary directory) and
//! unlinked at once, so nothing is left behind, whatever happens to the process. Space is
//! reused when every spilled block has been read back.
//!
//! Under a memory limit that counts the page cache (a cgroup), a spill file must not fill
//! memory by other means, so its pages are dropped from the page cache once on disk, and
//! so are blocks read back. Writing a block only starts its write-out; the file keeps at
//! most a window of bytes (the spill threshold) written but not yet dropped, and waits for
//! the oldest to reach the disk only past it. Waiting for each write to reach the disk
//! held the engine's lock for the whole write: on a scene that fits in memory, spilling
//! took a large share of the render (docs/benchmarks.md, "Storage: page-cache policies, a
//! bandwidth cap, prefetch, spilling"). A block read back while still in the window comes
//! from memory.
//!
//! Neither writing nor reading back happens under the engine's lock. Spilling a block only
//! reserves its place in the file ([`SpillFile::reserve`]); the thread that spilled it
//! writes it ([`SpillIo::write`]) once the lock is released, then records it written
//! ([`SpillFile::wrote`]), and waits for the oldest writes past the window
//! ([`SpillIo::settle`]) without the lock again. Until then the block's items stay in
//! memory, where a task that takes them reads them. Holding the lock for the writes stalled
//! every thread while they lasted (docs/benchmarks.md, "Settings chosen by measurement").
//! Taking items from a queue only records which spilled ranges go where in the batch
//! ([`PendingRead`]); the thread that runs the task reads them ([`SpillIo::read_into`]) and
//! then reports them read ([`SpillFile::finish_read`]), which is when their space may be
//! reused.

use crate::error::{Error, Result};
use crate::pool::Buf;
use std::collections::VecDeque;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A spilled range a taken batch still has to read: `len` bytes at `offset` in the file, into
/// the batch buffer at `at`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct PendingRead {
    pub(crate) at: usize,
    pub(crate) offset: u64,
    pub(crate) len: usize,
}

/// Reads and writes the spill file without its bookkeeping (so without the engine's lock).
#[derive(Clone)]
pub(crate) struct SpillIo {
    file: Arc<File>,
    path: PathBuf,
}

impl SpillIo {
    /// Writes `bytes` at `offset` (reserved with [`SpillFile::reserve`]) and starts their
    /// write-out to disk without waiting for it.
    pub(crate) fn write(&self, bytes: &[u8], offset: u64) -> Result<()> {
        self.file
            .write_all_at(bytes, offset)
            .map_err(|e| Error::io(&self.path, format!("spill write failed: {e}")))?;
        start_write_out(&self.file, offset, bytes.len() as u64);
        Ok(())
    }

    /// Waits for the write-out of ranges [`SpillFile::wrote`] let go of, and drops their
    /// pages from the page cache.
    pub(crate) fn settle(&self, ranges: &[(u64, u64)]) {
        for &(offset, len) in ranges {
            drop_pages(&self.file, offset, len, true);
        }
    }

    /// Reads `r` into `buf` at `r.at`.
    pub(crate) fn read_into(&self, buf: &mut Buf, r: &PendingRead) -> Result<()> {
        let dst = buf
            .as_mut_slice()
            .get_mut(r.at..r.at + r.len)
            .expect("a pending read lies inside its batch");
        self.read_exact_at(dst, r.offset)
    }

    /// Reads every range of a batch into `buf`, ranges that follow each other both in the
    /// file and in the batch as one read; returns the number of reads.
    pub(crate) fn read_all_into(&self, buf: &mut Buf, reads: &[PendingRead]) -> Result<u64> {
        let runs = coalesce(reads);
        for r in &runs {
            self.read_into(buf, r)?;
        }
        Ok(runs.len() as u64)
    }

    fn read_exact_at(&self, dst: &mut [u8], offset: u64) -> Result<()> {
        self.file
            .read_exact_at(dst, offset)
            .map_err(|e| Error::io(&self.path, format!("spill read failed: {e}")))
    }
}

/// `reads` sorted by their place in the batch, with each range that continues the one
/// before it both in the file and in the batch merged into it.
fn coalesce(reads: &[PendingRead]) -> Vec<PendingRead> {
    let mut sorted = reads.to_vec();
    sorted.sort_unstable_by_key(|r| r.at);
    let mut runs: Vec<PendingRead> = Vec::with_capacity(sorted.len());
    for r in sorted {
        match runs.last_mut() {
            Some(last)
                if last.at + last.len == r.at && last.offset + last.len as u64 == r.offset =>
            {
                last.len += r.len;
            }
            _ => runs.push(r),
        }
    }
    runs
}

/// The run's spill file.
pub(crate) struct SpillFile {
    file: Arc<File>,
    path: PathBuf,
    /// Append position.
    end: u64,
    /// Bytes of blocks still on disk.
    live: u64,
    /// Ranges written whose pages may still be in the page cache, oldest first.
    unflushed: VecDeque<(u64, u64)>,
    /// Their bytes.
    unflushed_bytes: u64,
    /// Most bytes `unflushed` may hold.
    window: u64,
    /// Counters for stats.
    pub(crate) written: u64,
    pub(crate) read: u64,
    /// Bytes written whose items were taken from memory while the write was under way, so
    /// never read back: `written` = `read` + this once every block is taken.
    pub(crate) taken_while_writing: u64,
    pub(crate) peak: u64,
    /// Reads issued to bring blocks back, and the time tasks waited for them.
    pub(crate) read_calls: u64,
    pub(crate) read_wait: std::time::Duration,
    /// The largest the file may grow (`pools.spill_max_bytes`), if known.
    pub(crate) limit: Option<u64>,
}

impl SpillFile {
    /// Bytes from the file's start to its end: what it takes on disk.
    pub(crate) fn len(&self) -> u64 {
        self.end
    }

    /// Creates (and unlinks) a spill file in `dir` that keeps at most `window` bytes of
    /// written blocks in the page cache.
    pub(crate) fn create(dir: &Path, window: u64) -> Result<SpillFile> {
        let path = dir.join(format!("outcore-spill-{}-{:x}", std::process::id(), {
            use std::time::{SystemTime, UNIX_EPOCH};
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos())
        }));
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| Error::io(&path, format!("cannot create the spill file: {e}")))?;
        let _ = std::fs::remove_file(&path);
        // Read-backs are scattered: without this, the kernel read ahead of each one (up to
        // the device's read_ahead_kb, megabytes on a disk tuned for streaming) and filled
        // the page cache with blocks not yet wanted, which no drop covered: several times
        // the window under a memory limit (docs/benchmarks.md, "Settings chosen by
        // measurement").
        // SAFETY: a plain system call on a valid descriptor; advice only.
        unsafe {
            use std::os::fd::AsRawFd;
            libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_RANDOM);
        }
        Ok(SpillFile {
            file: Arc::new(file),
            path,
            end: 0,
            live: 0,
            unflushed: VecDeque::new(),
            unflushed_bytes: 0,
            window,
            written: 0,
            read: 0,
            taken_while_writing: 0,
            peak: 0,
            read_calls: 0,
            read_wait: std::time::Duration::ZERO,
            limit: None,
        })
    }

    /// Reserves `len` bytes at the end of the file for a block; returns their offset. The
    /// caller writes them ([`SpillIo::write`]) and then reports them with
    /// [`SpillFile::wrote`]; until then the file does not start over.
    pub(crate) fn reserve(&mut self, len: u64) -> u64 {
        let at = self.end;
        self.end += len;
        self.live += len;
        self.written += len;
        self.peak = self.peak.max(self.end);
        at
    }

    /// Records `len` bytes at `offset` as written; returns the oldest written ranges past
    /// the window, whose write-out the caller waits for and whose pages it drops
    /// ([`SpillIo::settle`]).
    pub(crate) fn wrote(&mut self, offset: u64, len: u64) -> Vec<(u64, u64)> {
        self.unflushed.push_back((offset, len));
        self.unflushed_bytes += len;
        let mut settle = Vec::new();
        while self.unflushed_bytes > self.window {
            let Some((offset, len)) = self.unflushed.pop_front() else {
                break;
            };
            self.unflushed_bytes -= len;
            settle.push((offset, len));
        }
        settle
    }

    /// Frees `len` bytes of spilled blocks that will never be read back: their items were
    /// taken from memory while the block was being written.
    pub(crate) fn discard(&mut self, len: u64) {
        self.live -= len;
        self.taken_while_writing += len;
        self.start_over_if_empty();
    }

    /// Appends `bytes` at once, as the engine does in three steps; returns their offset.
    #[cfg(test)]
    pub(crate) fn write(&mut self, bytes: &[u8]) -> Result<u64> {
        let at = self.reserve(bytes.len() as u64);
        let io = self.io();
        io.write(bytes, at)?;
        io.settle(&self.wrote(at, bytes.len() as u64));
        Ok(at)
    }

    /// Bytes written whose pages may still be in the page cache.
    #[cfg(test)]
    pub(crate) fn unflushed_bytes(&self) -> u64 {
        self.unflushed_bytes
    }

    /// The handle threads read and write the file with.
    pub(crate) fn io(&self) -> SpillIo {
        SpillIo {
            file: self.file.clone(),
            path: self.path.clone(),
        }
    }

    /// Records `r` as read back: drops its pages and frees its space. Once every spilled
    /// byte is back, the file starts over at the beginning; a range must not be reported
    /// before its read has finished.
    pub(crate) fn finish_read(&mut self, r: &PendingRead) {
        drop_pages(&self.file, r.offset, r.len as u64, false);
        self.read += r.len as u64;
        self.live -= r.len as u64;
        self.start_over_if_empty();
    }

    fn start_over_if_empty(&mut self) {
        if self.live == 0 {
            // Nothing left to read back: start over at the beginning, giving the space back (and
            // with it every page still cached).
            self.end = 0;
            let _ = self.file.set_len(0);
            self.unflushed.clear();
            self.unflushed_bytes = 0;
        }
    }
}

/// Starts writing a range of `file` out to disk without waiting for it. Advice only, as
/// below.
fn start_write_out(file: &File, offset: u64, len: u64) {
    use std::os::fd::AsRawFd;
    // SAFETY: a plain system call on a valid descriptor; no memory is passed.
    unsafe {
        libc::sync_file_range(
            file.as_raw_fd(),
            offset as i64,
            len as i64,
            libc::SYNC_FILE_RANGE_WRITE,
        );
    }
}

/// Drops the page-cache pages of a range of `file`, writing them out first if `dirty`.
/// Advice only: failure changes nothing but memory use.
///
/// The range is widened to whole pages: `POSIX_FADV_DONTNEED` drops only the pages a range
/// covers entirely, and blocks and reads start and end anywhere, so each would leave up to
/// two pages behind. Dropping a page that a neighbour still uses costs that neighbour at
/// most a page read: a clean page is on disk, and a dirty one is written out first
/// (`dirty`) or not dropped at all.
fn drop_pages(file: &File, offset: u64, len: u64, dirty: bool) {
    use std::os::fd::AsRawFd;
    let (offset, len) = whole_pages(offset, len);
    if len == 0 {
        // To the advice calls, a length of 0 means to the end of the file.
        return;
    }
    let fd = file.as_raw_fd();
    // SAFETY: plain system calls on a valid descriptor; no memory is passed.
    unsafe {
        if dirty {
            libc::sync_file_range(
                fd,
                offset as i64,
                len as i64,
                libc::SYNC_FILE_RANGE_WAIT_BEFORE
                    | libc::SYNC_FILE_RANGE_WRITE
                    | libc::SYNC_FILE_RANGE_WAIT_AFTER,
            );
        }
        libc::posix_fadvise(fd, offset as i64, len as i64, libc::POSIX_FADV_DONTNEED);
    }
}

/// The smallest run of whole pages that covers `len` bytes at `offset`.
fn whole_pages(offset: u64, len: u64) -> (u64, u64) {
    const PAGE: u64 = crate::chunk_memory::PAGE as u64;
    if len == 0 {
        return (offset, 0);
    }
    let start = offset / PAGE * PAGE;
    let end = (offset + len).div_ceil(PAGE) * PAGE;
    (start, end - start)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pool::Pool;

    #[test]
    fn pages_are_dropped_whole_around_ranges_that_start_and_end_inside_pages() {
        assert_eq!(whole_pages(0, 4096), (0, 4096));
        assert_eq!(whole_pages(100, 10), (0, 4096));
        assert_eq!(whole_pages(4000, 200), (0, 8192));
        assert_eq!(whole_pages(8192, 4097), (8192, 8192));
        assert_eq!(whole_pages(12_345, 0), (12_345, 0));
    }

    /// Which pages of `file`'s first `len` bytes are in the page cache (`mincore`).
    fn cached_pages(file: &File, len: usize) -> Vec<bool> {
        use std::os::fd::AsRawFd;
        let page = crate::chunk_memory::PAGE;
        let mut v = vec![0u8; len.div_ceil(page)];
        // SAFETY: a fresh read-only shared mapping of the file, unmapped before returning;
        // `v` has one byte per page of it.
        unsafe {
            let p = libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            );
            assert_ne!(p, libc::MAP_FAILED);
            assert_eq!(libc::mincore(p, len, v.as_mut_ptr()), 0);
            libc::munmap(p, len);
        }
        v.iter().map(|&b| b & 1 == 1).collect()
    }

    #[test]
    fn blocks_read_back_in_order_bring_no_other_block_into_the_page_cache() {
        // The package directory, on the disk the crate is built on: a memory file system
        // would keep every page whatever the advice.
        let dir = std::env::current_dir().unwrap();
        let block = 64 << 10;
        let mut spill = SpillFile::create(&dir, 0).unwrap();
        let at: Vec<u64> = (0..32u8)
            .map(|i| spill.write(&vec![i; block]).unwrap())
            .collect();
        let len = 32 * block;
        let cached = |spill: &SpillFile| -> Vec<usize> {
            let pages = cached_pages(&spill.file, len);
            (0..pages.len()).filter(|&p| pages[p]).collect()
        };
        assert_eq!(
            cached(&spill),
            Vec::<usize>::new(),
            "a window of 0 drops each block once written"
        );
        // Queues take their blocks in the order they were spilled: a sequential read, which
        // the kernel reads ahead of unless told otherwise.
        let pool = Pool::new(1 << 24);
        let reader = spill.io();
        for (i, &offset) in at.iter().enumerate().take(16) {
            let r = PendingRead {
                at: 0,
                offset,
                len: block,
            };
            let mut got = pool.get(block);
            got.extend_uninit(block);
            reader.read_into(&mut got, &r).unwrap();
            assert!(got.as_slice().iter().all(|&b| b == i as u8));
            spill.finish_read(&r);
            assert_eq!(
                cached(&spill),
                Vec::<usize>::new(),
                "after reading block {i}"
            );
        }
    }

    #[test]
    fn ranges_that_continue_each_other_in_file_and_batch_are_read_as_one() {
        let pool = Pool::new(1 << 24);
        let mut spill = SpillFile::create(&std::env::temp_dir(), 0).unwrap();
        let block = |i: u8| vec![i; 1000 + i as usize];
        let at: Vec<u64> = (0..4u8).map(|i| spill.write(&block(i)).unwrap()).collect();
        let len = |i: usize| block(i as u8).len();
        // Batch: blocks 0 and 1 end to end (one read), then block 3 (elsewhere in the file),
        // then block 2, which follows block 1 in the file but not in the batch.
        let order = [0usize, 1, 3, 2];
        let mut reads = Vec::new();
        let mut place = 0;
        for &i in &order {
            reads.push(PendingRead {
                at: place,
                offset: at[i],
                len: len(i),
            });
            place += len(i);
        }
        let mut got = pool.get(place);
        got.extend_uninit(place);
        // Given in any order, they are read by their place in the batch.
        reads.swap(0, 3);
        assert_eq!(spill.io().read_all_into(&mut got, &reads).unwrap(), 3);
        let expected: Vec<u8> = order.iter().flat_map(|&i| block(i as u8)).collect();
        assert_eq!(got.as_slice(), &expected[..]);
    }

    #[test]
    fn blocks_come_back_intact_and_at_most_the_window_waits_in_the_page_cache() {
        let pool = Pool::new(1 << 24);
        let window = 3 * 4096;
        let mut spill = SpillFile::create(&std::env::temp_dir(), window).unwrap();
        let block = |i: u8| vec![i; 4096 + i as usize];
        let mut at = Vec::new();
        for i in 0..8u8 {
            at.push(spill.write(&block(i)).unwrap());
            assert!(spill.unflushed_bytes() <= window, "block {i}");
        }
        assert!(
            spill.unflushed_bytes() > 0,
            "the newest blocks stay in the window"
        );
        let reader = spill.io();
        for (i, &offset) in at.iter().enumerate().rev() {
            let expected = block(i as u8);
            let r = PendingRead {
                at: 0,
                offset,
                len: expected.len(),
            };
            let mut got = pool.get(r.len);
            got.extend_uninit(r.len);
            reader.read_into(&mut got, &r).unwrap();
            assert_eq!(got.as_slice(), &expected[..], "block {i}");
            spill.finish_read(&r);
        }
        // Everything came back: the file starts over, with nothing left cached.
        assert_eq!(spill.unflushed_bytes(), 0);
        assert_eq!(spill.write(&block(9)).unwrap(), 0);
    }
}
