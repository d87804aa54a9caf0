//! Spilling of queued transient data to disk (`pools.spill_above_bytes`): when the transient
//! pool holds more than the threshold, queueing moves queue blocks, largest queues first, into
//! one anonymous spill file, and a task taking items reads them back. So the work in flight
//! (paths, for the path tracer) is bounded by disk, not RAM.
//!
//! The file is created in `pools.spill_dir` (default: the system temporary directory) and
//! unlinked at once, so nothing is left behind, whatever happens to the process. Space is
//! reused when every spilled block has been read back. Written blocks are flushed and their
//! pages dropped from the page cache, and so are blocks read back: under a memory limit that
//! counts the page cache (a cgroup), a spill file must not fill memory by other means.

use crate::error::{Error, Result};
use crate::pool::{Buf, Pool};
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// The run's spill file.
pub(crate) struct SpillFile {
    file: File,
    path: PathBuf,
    /// Append position.
    end: u64,
    /// Bytes of blocks still on disk.
    live: u64,
    /// Counters for stats.
    pub(crate) written: u64,
    pub(crate) read: u64,
    pub(crate) peak: u64,
}

impl SpillFile {
    /// Creates (and unlinks) a spill file in `dir`.
    pub(crate) fn create(dir: &Path) -> Result<SpillFile> {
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
        Ok(SpillFile {
            file,
            path,
            end: 0,
            live: 0,
            written: 0,
            read: 0,
            peak: 0,
        })
    }

    /// Appends `bytes`; returns their offset.
    pub(crate) fn write(&mut self, bytes: &[u8]) -> Result<u64> {
        let at = self.end;
        self.file
            .write_all_at(bytes, at)
            .map_err(|e| Error::io(&self.path, format!("spill write failed: {e}")))?;
        self.drop_pages(at, bytes.len() as u64, true);
        self.end += bytes.len() as u64;
        self.live += bytes.len() as u64;
        self.written += bytes.len() as u64;
        self.peak = self.peak.max(self.end);
        Ok(at)
    }

    /// Drops the page-cache pages of a range, writing them out first if `dirty`. Advice only:
    /// failure changes nothing but memory use.
    fn drop_pages(&self, offset: u64, len: u64, dirty: bool) {
        use std::os::fd::AsRawFd;
        let fd = self.file.as_raw_fd();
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

    /// Reads back `len` bytes written at `offset` into a pool buffer and frees their space.
    pub(crate) fn read(&mut self, pool: &Pool, offset: u64, len: usize) -> Result<Buf> {
        let mut buf = pool.get(len);
        self.file
            .read_exact_at(buf.extend_uninit(len), offset)
            .map_err(|e| Error::io(&self.path, format!("spill read failed: {e}")))?;
        self.drop_pages(offset, len as u64, false);
        self.read += len as u64;
        self.live -= len as u64;
        if self.live == 0 {
            // Everything came back: start over at the beginning, giving the space back.
            self.end = 0;
            let _ = self.file.set_len(0);
        }
        Ok(buf)
    }
}
