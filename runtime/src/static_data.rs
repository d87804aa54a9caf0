//! The static-data source: a directory with `manifest.json` and one file per chunk.
//!
//! The runtime reads only the manifest's `format_version` and `chunks` table; the
//! `application` object is handed, unread, to every kernel's init. Chunk files are read whole
//! and verified (header, id, kind, length, checksum against both header and manifest) before
//! anything sees them, so a corrupt or truncated chunk is an error naming its file.
//!
//! [`StorageOptions`] choose how reads treat the OS page cache (use it, drop what was read,
//! or bypass it with `O_DIRECT`) and can cap the aggregate read bandwidth, to reproduce a
//! slower storage system (the paper's 220 MB/s RAID) on a fast disk or measure out-of-core
//! behaviour without the page cache absorbing it.

use crate::error::{Error, Result};
use outcore_kernel_api::chunk::{self, HEADER_LEN};
use parking_lot::Mutex;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How chunk reads treat the operating system's page cache.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PageCache {
    /// [`PageCache::Bypass`] when the static data is larger than the RAM cache (out of core,
    /// the OS would keep a second copy of chunks the cache has to evict, and direct reads in
    /// segments are faster), else [`PageCache::Use`]. Resolved by [`PageCache::resolve`].
    #[default]
    Auto,
    /// Ordinary buffered reads; the OS may keep the file pages.
    Use,
    /// Buffered reads, then `posix_fadvise(DONTNEED)`: the pages are dropped after each read.
    Drop,
    /// `O_DIRECT` reads that never enter the page cache (falls back to `Drop`, with a warning,
    /// on file systems without direct I/O).
    Bypass,
}

impl PageCache {
    /// The policy for static data of `data_bytes` read through a RAM cache of `cache_bytes`.
    pub fn resolve(self, data_bytes: u64, cache_bytes: u64) -> PageCache {
        match self {
            PageCache::Auto if data_bytes > cache_bytes => PageCache::Bypass,
            PageCache::Auto => PageCache::Use,
            other => other,
        }
    }
}

/// How the static data is read.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StorageOptions {
    /// Page-cache policy ([`PageCache::Auto`] is read as [`PageCache::Use`]; the engine
    /// resolves it first).
    pub page_cache: PageCache,
    /// Aggregate read bandwidth cap in MB/s (10^6 bytes); 0 = none.
    pub mbps: f64,
    /// A chunk read is split into up to this many segments of at least [`MIN_SEGMENT`]
    /// bytes, read concurrently; 0 or 1 = one sequential read.
    pub read_segments: usize,
}

/// The smallest segment a chunk read is split into: below this, more requests in flight
/// cost more than they gain.
pub const MIN_SEGMENT: usize = 1 << 20;

use crate::chunk_memory::{Bin, PageBuf, PAGE};
use std::sync::Arc;

pub use outcore_static_data::{Manifest, MANIFEST_VERSION};

/// One chunk as the manifest describes it.
#[derive(Clone, Debug)]
pub struct ChunkEntry {
    /// The chunk's file.
    pub path: PathBuf,
    /// Application-defined kind.
    pub kind: u32,
    /// Payload bytes.
    pub payload_bytes: u64,
    /// Payload checksum.
    pub checksum: u64,
}

impl ChunkEntry {
    /// Bytes the chunk occupies when resident (header plus payload).
    pub fn resident_bytes(&self) -> u64 {
        self.payload_bytes + HEADER_LEN as u64
    }
}

/// A chunk loaded into RAM: the whole file in a page-aligned buffer, which goes back to the
/// static data's [`Bin`] when the chunk is dropped.
pub struct ChunkData {
    buf: Option<PageBuf>,
    len: usize,
    bin: Arc<Bin>,
}

impl ChunkData {
    /// The payload (16-byte aligned: it starts 64 bytes into a page).
    pub fn payload(&self) -> &[u8] {
        let all = self.buf.as_ref().map_or(&[][..], |b| b.as_slice());
        &all[HEADER_LEN..self.len]
    }

    /// Bytes held.
    pub fn resident_bytes(&self) -> u64 {
        self.len as u64
    }
}

impl Drop for ChunkData {
    fn drop(&mut self) {
        if let Some(buf) = self.buf.take() {
            self.bin.give(buf);
        }
    }
}

/// The static data of a run.
pub struct StaticData {
    /// The manifest's path.
    pub manifest_path: PathBuf,
    /// Chunks by id.
    pub chunks: Vec<ChunkEntry>,
    /// The manifest's `application` object, serialized.
    pub application_json: String,
    options: StorageOptions,
    /// When the bandwidth cap next lets a read finish.
    throttle: Mutex<Instant>,
    direct_unsupported: std::sync::atomic::AtomicBool,
    /// Buffers of dropped chunks, for the next reads (two of the largest chunk's size).
    bin: Arc<Bin>,
}

impl StaticData {
    /// No static data at all.
    pub fn empty() -> StaticData {
        StaticData {
            manifest_path: PathBuf::new(),
            chunks: Vec::new(),
            application_json: "null".into(),
            options: StorageOptions::default(),
            throttle: Mutex::new(Instant::now()),
            direct_unsupported: Default::default(),
            bin: Arc::new(Bin::new(0, 0)),
        }
    }

    /// Reads and checks `dir/manifest.json`; chunk files must exist with the declared size.
    pub fn open(dir: &Path) -> Result<StaticData> {
        let manifest_path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| {
            Error::static_data(&manifest_path, format!("cannot read manifest: {e}"))
        })?;
        let bad = |m: String| Error::static_data(&manifest_path, m);
        let file = Manifest::parse(&text).map_err(bad)?;
        let mut chunks = Vec::with_capacity(file.chunks.len());
        for (i, c) in file.chunks.iter().enumerate() {
            if c.id as usize != i {
                return Err(bad(format!(
                    "chunks[{i}] has id {}; ids must be 0, 1, 2, ... in order",
                    c.id
                )));
            }
            let checksum = c
                .checksum_value()
                .map_err(|e| bad(format!("chunks[{i}]: {e}")))?;
            let file = c
                .relative_file()
                .map_err(|e| bad(format!("chunks[{i}]: {e}")))?;
            let path = dir.join(file);
            let meta = std::fs::metadata(&path).map_err(|e| {
                Error::static_data(&path, format!("chunk {i} listed in the manifest: {e}"))
            })?;
            let expected = c.bytes + HEADER_LEN as u64;
            if meta.len() != expected {
                return Err(Error::static_data(
                    &path,
                    format!("chunk {i} is {} bytes, the manifest expects {expected} (truncated or replaced?)", meta.len()),
                ));
            }
            chunks.push(ChunkEntry {
                path,
                kind: c.kind,
                payload_bytes: c.bytes,
                checksum,
            });
        }
        let largest = chunks.iter().map(|c| c.resident_bytes()).max().unwrap_or(0);
        Ok(StaticData {
            manifest_path,
            chunks,
            application_json: file.application.to_string(),
            options: StorageOptions::default(),
            throttle: Mutex::new(Instant::now()),
            direct_unsupported: Default::default(),
            // One page more per chunk than its bytes: see `read`.
            bin: Arc::new(Bin::new(
                2 * (largest as usize + 2 * PAGE),
                largest as usize + 2 * PAGE,
            )),
        })
    }

    /// The same static data read with `options`.
    pub fn with_options(mut self, options: StorageOptions) -> StaticData {
        self.options = options;
        self
    }

    /// How reads are done.
    pub fn options(&self) -> StorageOptions {
        self.options
    }

    /// Opens a chunk file for the page-cache policy: `(file, direct)`.
    fn open_chunk(&self, path: &Path) -> std::io::Result<(std::fs::File, bool)> {
        use std::os::unix::fs::OpenOptionsExt;
        use std::sync::atomic::Ordering::Relaxed;
        if self.options.page_cache == PageCache::Bypass && !self.direct_unsupported.load(Relaxed) {
            match std::fs::OpenOptions::new()
                .read(true)
                .custom_flags(libc::O_DIRECT)
                .open(path)
            {
                Ok(f) => return Ok((f, true)),
                Err(e) if e.raw_os_error() == Some(libc::EINVAL) => {
                    if !self.direct_unsupported.swap(true, Relaxed) {
                        tracing::warn!(
                            "{}: the file system does not support direct I/O; dropping pages after each read instead",
                            path.display()
                        );
                    }
                }
                Err(e) => return Err(e),
            }
        }
        Ok((std::fs::File::open(path)?, false))
    }

    /// Waits until the bandwidth cap allows a read of `bytes` that started at `started`.
    fn throttle(&self, bytes: u64, started: Instant) {
        if self.options.mbps <= 0.0 {
            return;
        }
        let cost = Duration::from_secs_f64(bytes as f64 / (self.options.mbps * 1e6));
        let done = {
            let mut next = self.throttle.lock();
            let start = (*next).max(started);
            *next = start + cost;
            *next
        };
        let now = Instant::now();
        if done > now {
            std::thread::sleep(done - now);
        }
    }

    /// Reads chunk `id` from storage and verifies it.
    pub fn read(&self, id: u32) -> Result<ChunkData> {
        let entry = &self.chunks[id as usize];
        let path = &entry.path;
        let fail = |m: String| Error::static_data(path, format!("chunk {id}: {m}"));
        let started = Instant::now();
        let (file, direct) = self
            .open_chunk(path)
            .map_err(|e| fail(format!("cannot open: {e}")))?;
        let len = entry.resident_bytes() as usize;
        // One page more than needed, so that even a direct read of the last partial page and
        // the probe for trailing bytes below have room.
        let mut buf = self
            .bin
            .take(len + PAGE)
            .map_err(|e| fail(format!("cannot map {len} bytes: {e}")))?;
        let bytes = buf.as_mut_slice();
        // Direct reads must be whole pages into page-aligned memory: ask for the rest of the
        // buffer and let the file's end shorten the last read.
        let want = if direct { bytes.len() } else { len + 1 };
        // The payload's checksum is taken segment by segment as each arrives, while later
        // segments are still being read; `hashed` is where the payload fed to it ends.
        let mut sum = chunk::Checksum::new();
        let mut hashed = HEADER_LEN;
        let filled = read_segments(
            &file,
            &mut bytes[..want],
            direct,
            self.options.read_segments,
            |offset, segment| {
                let end = (offset + segment.len()).min(len);
                if offset <= hashed && hashed < end {
                    let part = &segment[hashed - offset..end - offset];
                    let whole = part.len() / 32 * 32;
                    sum.blocks(&part[..whole]);
                    hashed += whole;
                }
            },
        )
        .map_err(|e| fail(format!("read failed: {e}")))?;
        let trailing = filled > len;
        let filled = filled.min(len);
        if !matches!(self.options.page_cache, PageCache::Use | PageCache::Auto) && !direct {
            use std::os::fd::AsRawFd;
            // SAFETY: a valid descriptor; advice has no memory effects.
            unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
        }
        let bytes = &bytes[..filled];
        let header = chunk::decode_header(bytes).map_err(|e| fail(e.to_string()))?;
        let found = (filled - HEADER_LEN.min(filled)) as u64;
        let payload = &bytes[HEADER_LEN.min(filled)..filled];
        chunk::verify_payload_with(&header, payload.len() as u64, || {
            if filled == len {
                sum.finish(&bytes[hashed..len])
            } else {
                chunk::checksum(payload)
            }
        })
        .map_err(|e| fail(e.to_string()))?;
        if trailing || header.payload_len != entry.payload_bytes {
            return Err(fail(format!(
                "payload is {}{found} bytes, the manifest expects {}",
                if trailing { "more than " } else { "" },
                entry.payload_bytes
            )));
        }
        if header.chunk_id != id || header.kind != entry.kind || header.checksum != entry.checksum {
            return Err(fail(format!(
                "header (id {}, kind {}, checksum {:016x}) does not match the manifest (id {id}, kind {}, checksum {:016x})",
                header.chunk_id, header.kind, header.checksum, entry.kind, entry.checksum
            )));
        }
        self.throttle(filled as u64, started);
        Ok(ChunkData {
            buf: Some(buf),
            len,
            bin: self.bin.clone(),
        })
    }
}

/// Fills `bytes` from the start of `file` and returns how many bytes the file had for it
/// (fewer at its end). With `segments` > 1 the range is split into page-aligned segments of
/// at least [`MIN_SEGMENT`] bytes, each read on a thread of its own: a virtual or networked
/// disk serves several requests in flight faster than one stream (docs/benchmarks.md,
/// "Chunk-read policies"). `arrived(offset, bytes)` is called with each segment's bytes in
/// file order, as soon as it and those before it are read, up to the end of the file.
fn read_segments(
    file: &std::fs::File,
    bytes: &mut [u8],
    direct: bool,
    segments: usize,
    mut arrived: impl FnMut(usize, &[u8]),
) -> std::io::Result<usize> {
    let count = segments.clamp(1, (bytes.len() / MIN_SEGMENT).max(1));
    if count == 1 {
        let n = read_range(file, bytes, 0, direct)?;
        arrived(0, &bytes[..n]);
        return Ok(n);
    }
    let step = bytes.len().div_ceil(count).next_multiple_of(PAGE);
    std::thread::scope(|s| {
        let mut parts = bytes.chunks_mut(step);
        let first = parts.next().expect("a non-empty range");
        let others: Vec<_> = parts
            .enumerate()
            .map(|(i, part)| {
                let offset = ((i + 1) * step) as u64;
                s.spawn(move || (read_range(file, part, offset, direct), part))
            })
            .collect();
        let first = (read_range(file, first, 0, direct), first);
        let segments = std::iter::once(first).chain(
            others
                .into_iter()
                .map(|h| h.join().expect("a segment read panicked")),
        );
        // The file's bytes run up to the end of the first short segment (its end of file);
        // the caller's length check reports a file that changed under the read. Every
        // segment's thread is joined, whatever an earlier one found.
        let mut filled = 0;
        let mut ended = false;
        let mut error = None;
        for (i, (got, part)) in segments.enumerate() {
            match got {
                _ if ended || error.is_some() => {}
                Ok(n) => {
                    arrived(i * step, &part[..n]);
                    filled += n;
                    ended = n < part.len();
                }
                Err(e) => error = Some(e),
            }
        }
        match error {
            Some(e) => Err(e),
            None => Ok(filled),
        }
    })
}

/// Reads `bytes.len()` bytes at `offset` or up to the end of the file: the count read.
fn read_range(
    file: &std::fs::File,
    bytes: &mut [u8],
    offset: u64,
    direct: bool,
) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < bytes.len() {
        match file.read_at(&mut bytes[filled..], offset + filled as u64) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
        if direct && filled % PAGE != 0 {
            break;
        }
    }
    Ok(filled)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory with one chunk of `size` payload bytes that differ from position to
    /// position, so a segment read into the wrong place changes the data.
    fn one_chunk(name: &str, size: usize) -> (PathBuf, Vec<u8>) {
        let dir =
            std::env::temp_dir().join(format!("outcore-static-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let payload: Vec<u8> = (0..size as u64)
            .map(|i| (i.wrapping_mul(0x9e37_79b9) >> 11) as u8)
            .collect();
        let mut bytes = Vec::new();
        chunk::write_chunk(&mut bytes, 4, 0, &payload).unwrap();
        std::fs::write(dir.join("c0.bin"), bytes).unwrap();
        let manifest = serde_json::json!({"format_version": 1, "chunks": [{
            "id": 0, "file": "c0.bin", "kind": 4, "bytes": size,
            "checksum": format!("{:016x}", chunk::checksum(&payload))}]});
        std::fs::write(dir.join("manifest.json"), manifest.to_string()).unwrap();
        (dir, payload)
    }

    fn with(page_cache: PageCache, read_segments: usize) -> StorageOptions {
        StorageOptions {
            page_cache,
            mbps: 0.0,
            read_segments,
        }
    }

    #[test]
    fn segmented_reads_return_the_chunk_under_every_page_cache_policy() {
        // Not a whole number of pages or segments, so the last segment is short.
        let (dir, payload) = one_chunk("segments", 5 * MIN_SEGMENT + 12345);
        for policy in [PageCache::Use, PageCache::Drop, PageCache::Bypass] {
            for segments in [1, 2, 3, 8, 64] {
                let data = StaticData::open(&dir)
                    .unwrap()
                    .with_options(with(policy, segments));
                let chunk = data.read(0).unwrap();
                assert!(
                    chunk.payload() == payload,
                    "{policy:?}, {segments} segments: payload differs"
                );
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn segmented_reads_find_corruption_and_files_that_changed_size() {
        let (dir, payload) = one_chunk("corrupt", 4 * MIN_SEGMENT + 21);
        let file = dir.join("c0.bin");
        let good = std::fs::read(&file).unwrap();
        let data = StaticData::open(&dir)
            .unwrap()
            .with_options(with(PageCache::Use, 4));
        let refused = |what: &str| data.read(0).err().expect(what).to_string();
        // Flipped bytes in the first block, the third segment and the last block (the
        // checksum is taken segment by segment as they arrive, and the rest after them).
        for at in [
            HEADER_LEN,
            HEADER_LEN + 2 * MIN_SEGMENT + 77,
            good.len() - 1,
        ] {
            let mut bad = good.clone();
            bad[at] ^= 0x80;
            std::fs::write(&file, &bad).unwrap();
            let err = refused("a corrupt chunk is refused");
            assert!(
                err.contains("c0.bin") && err.contains("checksum"),
                "byte {at}: {err}"
            );
        }
        // One byte more than the manifest says (after `open` checked the size).
        let mut longer = good.clone();
        longer.push(0);
        std::fs::write(&file, &longer).unwrap();
        let err = refused("a longer chunk is refused");
        assert!(
            err.contains(&format!("more than {} bytes", payload.len())),
            "{err}"
        );
        // Cut inside the second segment.
        std::fs::write(&file, &good[..HEADER_LEN + MIN_SEGMENT + 5]).unwrap();
        let err = refused("a shorter chunk is refused");
        assert!(err.contains("c0.bin") && err.contains("truncated"), "{err}");
        std::fs::write(&file, &good).unwrap();
        assert!(data.read(0).unwrap().payload() == payload);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
