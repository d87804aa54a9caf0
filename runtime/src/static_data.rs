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
use serde::Deserialize;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How chunk reads treat the operating system's page cache.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PageCache {
    /// Ordinary buffered reads; the OS may keep the file pages.
    #[default]
    Use,
    /// Buffered reads, then `posix_fadvise(DONTNEED)`: the pages are dropped after each read.
    Drop,
    /// `O_DIRECT` reads that never enter the page cache (falls back to `Drop`, with a warning,
    /// on file systems without direct I/O).
    Bypass,
}

/// How the static data is read.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StorageOptions {
    /// Page-cache policy.
    pub page_cache: PageCache,
    /// Aggregate read bandwidth cap in MB/s (10^6 bytes); 0 = none.
    pub mbps: f64,
}

use crate::chunk_memory::{Bin, PageBuf, PAGE};
use std::sync::Arc;

/// Manifest format version this build reads.
pub const MANIFEST_VERSION: u32 = 1;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestFile {
    format_version: u32,
    chunks: Vec<ManifestChunk>,
    #[serde(default)]
    application: serde_json::Value,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestChunk {
    id: u32,
    file: String,
    kind: u32,
    bytes: u64,
    checksum: String,
    /// Spatial bounds `[min, max]` of what the chunk covers, for tools; the runtime ignores it.
    #[serde(default, rename = "bounds")]
    _bounds: Option<[[f64; 3]; 2]>,
}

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
    /// Buffers of dropped chunks, for the next reads (two of the largest chunk).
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
            bin: Arc::new(Bin::new(0)),
        }
    }

    /// Reads and checks `dir/manifest.json`; chunk files must exist with the declared size.
    pub fn open(dir: &Path) -> Result<StaticData> {
        let manifest_path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&manifest_path).map_err(|e| {
            Error::static_data(&manifest_path, format!("cannot read manifest: {e}"))
        })?;
        let file: ManifestFile = serde_json::from_str(&text)
            .map_err(|e| Error::static_data(&manifest_path, format!("malformed manifest: {e}")))?;
        let bad = |m: String| Error::static_data(&manifest_path, m);
        if file.format_version != MANIFEST_VERSION {
            return Err(bad(format!(
                "manifest format version {}, this build reads version {MANIFEST_VERSION}",
                file.format_version
            )));
        }
        let mut chunks = Vec::with_capacity(file.chunks.len());
        for (i, c) in file.chunks.iter().enumerate() {
            if c.id as usize != i {
                return Err(bad(format!(
                    "chunks[{i}] has id {}; ids must be 0, 1, 2, ... in order",
                    c.id
                )));
            }
            let checksum = u64::from_str_radix(&c.checksum, 16).map_err(|_| {
                bad(format!(
                    "chunks[{i}].checksum {:?} is not hexadecimal",
                    c.checksum
                ))
            })?;
            let path = dir.join(&c.file);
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
            bin: Arc::new(Bin::new(2 * (largest as usize + 2 * PAGE))),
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
        let (mut file, direct) = self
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
        let mut filled = 0;
        // Direct reads must be whole pages into page-aligned memory: ask for the rest of the
        // buffer and let the file's end shorten the last read.
        let want = if direct { bytes.len() } else { len + 1 };
        while filled < want {
            match file.read(&mut bytes[filled..want]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(fail(format!("read failed: {e}"))),
            }
            if direct && filled % PAGE != 0 {
                break;
            }
        }
        let trailing = filled > len;
        let filled = filled.min(len);
        if self.options.page_cache != PageCache::Use && !direct {
            use std::os::fd::AsRawFd;
            // SAFETY: a valid descriptor; advice has no memory effects.
            unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
        }
        let bytes = &bytes[..filled];
        let header = chunk::decode_header(bytes).map_err(|e| fail(e.to_string()))?;
        let found = (filled - HEADER_LEN.min(filled)) as u64 + u64::from(trailing);
        chunk::verify_payload(&header, &bytes[HEADER_LEN.min(filled)..filled])
            .map_err(|e| fail(e.to_string()))?;
        if trailing || header.payload_len != entry.payload_bytes {
            return Err(fail(format!(
                "payload is {found}{} bytes, the manifest expects {}",
                if trailing { "+" } else { "" },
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
