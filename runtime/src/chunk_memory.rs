//! Page-aligned, recycled memory for resident chunks.
//!
//! Each chunk buffer is an anonymous mapping of its own rather than a heap block. The heap
//! allocator keeps freed blocks of this size (megabytes) in its arenas, so a run that cycles
//! gigabytes of chunks through a fixed cache budget grew far past the budget (1.35 GB
//! resident for a 512 MiB cache, enough for a memory limit to kill the run); an unmapped
//! buffer goes back to the system at once. An evicted chunk's mapping goes to a small
//! [`Bin`] that the next read takes from, so steady-state out-of-core reads neither fault
//! in nor zero fresh pages.

use parking_lot::Mutex;
use std::ptr::NonNull;

/// The page size every buffer is a multiple of (and aligned to: direct I/O needs it).
pub const PAGE: usize = 4096;

/// An anonymous, page-aligned mapping of `len` bytes, unmapped on drop.
pub struct PageBuf {
    ptr: NonNull<u8>,
    len: usize,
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
        Ok(PageBuf { ptr, len })
    }

    /// The whole mapping.
    pub fn as_slice(&self) -> &[u8] {
        // SAFETY: len bytes are mapped readable for the value's lifetime.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }

    /// The whole mapping, writable.
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        // SAFETY: len bytes are mapped writable, and &mut self makes this the only view.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl Drop for PageBuf {
    fn drop(&mut self) {
        // SAFETY: ptr/len are the mapping made in `map`, unmapped only here.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), self.len) };
    }
}

/// Buffers of evicted chunks, kept for the next read up to `cap` bytes in all.
pub struct Bin {
    free: Mutex<Vec<PageBuf>>,
    cap: usize,
}

impl Bin {
    /// A bin holding at most `cap` bytes.
    pub fn new(cap: usize) -> Bin {
        Bin {
            free: Mutex::new(Vec::new()),
            cap,
        }
    }

    /// A buffer of at least `bytes`: the smallest binned one that fits without wasting more
    /// than a quarter of it, else a fresh mapping.
    pub fn take(&self, bytes: usize) -> std::io::Result<PageBuf> {
        let need = bytes.max(1).div_ceil(PAGE) * PAGE;
        {
            let mut free = self.free.lock();
            let best = free
                .iter()
                .enumerate()
                .filter(|(_, b)| b.len >= need && b.len - need <= b.len / 4)
                .min_by_key(|(_, b)| b.len)
                .map(|(i, _)| i);
            if let Some(i) = best {
                return Ok(free.swap_remove(i));
            }
        }
        PageBuf::map(need)
    }

    /// Keeps `buf` for a later [`Bin::take`] if there is room, else unmaps it.
    pub fn give(&self, buf: PageBuf) {
        let mut free = self.free.lock();
        let held: usize = free.iter().map(|b| b.len).sum();
        if held + buf.len <= self.cap {
            free.push(buf);
        }
    }

    /// Bytes held.
    #[cfg(test)]
    fn held_bytes(&self) -> usize {
        self.free.lock().iter().map(|b| b.len).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_returned_buffer_is_reused_for_a_read_of_similar_size() {
        let bin = Bin::new(1 << 20);
        let mut a = bin.take(10_000).unwrap();
        assert_eq!(a.len, 3 * PAGE);
        assert!(
            a.as_slice().iter().all(|&b| b == 0),
            "fresh mappings are zero-filled"
        );
        a.as_mut_slice()[0] = 7;
        let at = a.as_slice().as_ptr();
        bin.give(a);
        assert_eq!(bin.held_bytes(), 3 * PAGE);
        let b = bin.take(9_000).unwrap();
        assert_eq!(b.as_slice().as_ptr(), at, "the binned buffer comes back");
        assert_eq!(bin.held_bytes(), 0);
        // Far too big for a one-page read: a fresh mapping instead.
        bin.give(b);
        let c = bin.take(100).unwrap();
        assert_eq!(c.len, PAGE);
        assert_eq!(bin.held_bytes(), 3 * PAGE);
    }

    #[test]
    fn the_bin_never_holds_more_than_its_cap() {
        let bin = Bin::new(5 * PAGE);
        for _ in 0..4 {
            bin.give(PageBuf::map(2 * PAGE).unwrap());
        }
        assert_eq!(bin.held_bytes(), 4 * PAGE);
    }
}
