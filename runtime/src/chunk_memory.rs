//! Page-aligned, recycled memory for resident chunks.
//!
//! Each chunk buffer is an anonymous mapping of its own rather than a heap block. The heap
//! allocator keeps freed blocks of this size (megabytes) in its arenas, so a run that cycles
//! gigabytes of chunks through a fixed cache budget grew far past the budget, enough for a
//! memory limit to kill the run; an unmapped buffer goes back to the system at once. An
//! evicted chunk's mapping goes to a small [`Bin`] that the next read takes from, so
//! steady-state out-of-core reads neither fault in nor zero fresh pages (beyond the
//! difference in size between the chunk evicted and the one read).

use parking_lot::Mutex;
use std::ptr::NonNull;

/// The page size every buffer is a multiple of (and aligned to: direct I/O needs it).
pub const PAGE: usize = 4096;

/// An anonymous, page-aligned mapping of `len` bytes, unmapped on drop.
pub struct PageBuf {
    ptr: NonNull<u8>,
    len: usize,
    /// Bytes from the start that may hold resident pages (whole pages); the rest of the
    /// mapping has never been written since it was mapped or last released.
    resident: usize,
}

// SAFETY: the mapping is owned exclusively by this value; shared access is read-only.
unsafe impl Send for PageBuf {}
// SAFETY: as above.
unsafe impl Sync for PageBuf {}

impl PageBuf {
    /// Maps at least `bytes` (rounded up to whole pages, at least one), zero-filled.
    pub fn map(bytes: usize) -> std::io::Result<PageBuf> {
        let len = bytes.max(1).div_ceil(PAGE) * PAGE;
        // SAFETY: a fresh private anonymous mapping; no existing memory is affected.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        let ptr = NonNull::new(ptr.cast::<u8>()).ok_or_else(std::io::Error::last_os_error)?;
        Ok(PageBuf {
            ptr,
            len,
            resident: len,
        })
    }

    /// Releases the pages from byte `from` (a page multiple) to the resident end; they read as
    /// zero again.
    fn release_from(&mut self, from: usize) {
        if from < self.resident {
            // SAFETY: a page-aligned range inside the mapping, which this value owns; the
            // pages become zero-fill-on-demand, which no reference can observe (&mut self).
            unsafe {
                libc::madvise(
                    self.ptr.as_ptr().add(from).cast(),
                    self.resident - from,
                    libc::MADV_DONTNEED,
                )
            };
        }
    }

    /// The part of the mapping the buffer was taken for (all of it unless a [`Bin`] handed
    /// it out for a smaller chunk).
    pub fn as_slice(&self) -> &[u8] {
        // SAFETY: resident <= len bytes are mapped readable for the value's lifetime.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.resident) }
    }

    /// The same, writable.
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        // SAFETY: resident <= len bytes are mapped writable, and &mut self makes this the
        // only view.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.resident) }
    }
}

impl Drop for PageBuf {
    fn drop(&mut self) {
        // SAFETY: ptr/len are the mapping made in `map`, unmapped only here.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), self.len) };
    }
}

/// Buffers of evicted chunks, kept for the next read: at most `cap` resident bytes in all.
///
/// Chunks of a scene vary in size, so a bin of exact-size buffers is soon holding ones no
/// read fits and every read maps and zeroes fresh pages (a visible share of an out-of-core
/// run's CPU time then goes to the kernel's page clearing and unmapping). Every buffer of a
/// large chunk (more than an eighth of `standard`) is instead a mapping of `standard` bytes,
/// the largest chunk's size, of which only the pages a read writes are resident; the bin
/// hands any of them to any large read, releasing the pages past the new chunk's end so that
/// residency stays what the chunk needs. Small chunks get exact mappings of their own and are
/// not binned.
pub struct Bin {
    free: Mutex<Vec<PageBuf>>,
    cap: usize,
    standard: usize,
}

/// Buffers a [`Bin`] keeps at most, whatever their residency, to bound its address space.
const MAX_BINNED: usize = 8;

impl Bin {
    /// A bin holding at most `cap` resident bytes of buffers of `standard` bytes.
    pub fn new(cap: usize, standard: usize) -> Bin {
        Bin {
            free: Mutex::new(Vec::new()),
            cap,
            standard: standard.div_ceil(PAGE) * PAGE,
        }
    }

    /// A buffer of at least `bytes`, of which the first `bytes` (in whole pages) are what the
    /// caller may write: a binned one if the read is large, its pages past `bytes` released,
    /// else a fresh mapping.
    pub fn take(&self, bytes: usize) -> std::io::Result<PageBuf> {
        let need = bytes.max(1).div_ceil(PAGE) * PAGE;
        if !self.is_large(need) {
            return PageBuf::map(need);
        }
        let reused = {
            let mut free = self.free.lock();
            // The one whose resident pages are closest to what this read writes: the fewest
            // pages to release or to fault in.
            let best = free
                .iter()
                .enumerate()
                .min_by_key(|(_, b)| b.resident.abs_diff(need))
                .map(|(i, _)| i);
            best.map(|i| free.swap_remove(i))
        };
        match reused {
            Some(mut buf) => {
                buf.release_from(need);
                buf.resident = need;
                Ok(buf)
            }
            None => {
                let mut buf = PageBuf::map(self.standard)?;
                buf.resident = need;
                Ok(buf)
            }
        }
    }

    /// Keeps `buf` for a later [`Bin::take`] if it is a large chunk's and there is room, else
    /// unmaps it.
    pub fn give(&self, buf: PageBuf) {
        if buf.len != self.standard || !self.is_large(buf.resident) {
            return;
        }
        let mut free = self.free.lock();
        let held: usize = free.iter().map(|b| b.resident).sum();
        if free.len() < MAX_BINNED && held + buf.resident <= self.cap {
            free.push(buf);
        }
    }

    fn is_large(&self, bytes: usize) -> bool {
        bytes > self.standard / 8 && bytes <= self.standard
    }

    /// Resident bytes held.
    #[cfg(test)]
    fn held_bytes(&self) -> usize {
        self.free.lock().iter().map(|b| b.resident).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Which of the mapping's pages are resident (`mincore`).
    fn resident_pages(b: &PageBuf) -> Vec<bool> {
        let mut v = vec![0u8; b.len / PAGE];
        // SAFETY: the mapping is b.len bytes, page-aligned; v has one byte per page.
        let rc = unsafe { libc::mincore(b.ptr.as_ptr().cast(), b.len, v.as_mut_ptr()) };
        assert_eq!(rc, 0);
        v.iter().map(|&p| p & 1 == 1).collect()
    }

    #[test]
    fn any_large_read_reuses_a_binned_buffer_and_keeps_only_its_own_pages() {
        let standard = 64 * PAGE;
        let bin = Bin::new(4 * standard, standard);
        let mut a = bin.take(40 * PAGE).unwrap();
        assert_eq!((a.len, a.as_slice().len()), (standard, 40 * PAGE));
        assert!(
            a.as_slice().iter().all(|&b| b == 0),
            "fresh mappings are zero-filled"
        );
        a.as_mut_slice().fill(7);
        assert_eq!(resident_pages(&a).iter().filter(|&&r| r).count(), 40);
        let at = a.as_slice().as_ptr();
        bin.give(a);
        assert_eq!(bin.held_bytes(), 40 * PAGE);
        // A smaller read: the same buffer, its pages past the new end released.
        let b = bin.take(20 * PAGE - 100).unwrap();
        assert_eq!(b.as_slice().as_ptr(), at, "the binned buffer comes back");
        assert_eq!(b.as_slice().len(), 20 * PAGE);
        assert!(
            b.as_slice().iter().all(|&x| x == 7),
            "kept pages keep their bytes"
        );
        let pages = resident_pages(&b);
        assert!(pages[..20].iter().all(|&r| r) && pages[20..].iter().all(|&r| !r));
        assert_eq!(bin.held_bytes(), 0);
        // A larger read than the buffer last held: reused too.
        bin.give(b);
        let c = bin.take(60 * PAGE).unwrap();
        assert_eq!((c.as_slice().as_ptr(), c.as_slice().len()), (at, 60 * PAGE));
        assert!(c.as_slice()[20 * PAGE..].iter().all(|&x| x == 0));
    }

    #[test]
    fn small_reads_get_exact_mappings_that_are_not_binned() {
        let standard = 64 * PAGE;
        let bin = Bin::new(4 * standard, standard);
        let a = bin.take(100).unwrap();
        assert_eq!((a.len, a.as_slice().len()), (PAGE, PAGE));
        bin.give(a);
        assert_eq!(bin.held_bytes(), 0);
    }

    #[test]
    fn the_bin_never_holds_more_than_its_cap() {
        let standard = 64 * PAGE;
        let bin = Bin::new(100 * PAGE, standard);
        let bufs: Vec<_> = (0..4).map(|_| bin.take(30 * PAGE).unwrap()).collect();
        for b in bufs {
            bin.give(b);
        }
        assert_eq!(bin.held_bytes(), 90 * PAGE);
        let bin = Bin::new(usize::MAX, standard);
        let bufs: Vec<_> = (0..MAX_BINNED + 3)
            .map(|_| bin.take(10 * PAGE).unwrap())
            .collect();
        for b in bufs {
            bin.give(b);
        }
        assert_eq!(bin.free.lock().len(), MAX_BINNED);
    }
}
