//! The static-data source: a directory with `manifest.json` and one file per chunk.
//!
//! The runtime reads only the manifest's `format_version` and `chunks` table; the
//! `application` object is handed, unread, to every kernel's init. Chunk files are read whole
//! and verified (header, id, kind, length, checksum against both header and manifest) before
//! anything sees them, so a corrupt or truncated chunk is an error naming its file.

use crate::error::{Error, Result};
use outcore_kernel_api::chunk::{self, HEADER_LEN};
use serde::Deserialize;
use std::io::Read;
use std::path::{Path, PathBuf};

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

/// A chunk loaded into RAM: the whole file in a 16-byte-aligned buffer.
pub struct ChunkData {
    words: Vec<u128>,
    len: usize,
}

impl ChunkData {
    /// The payload (16-byte aligned).
    pub fn payload(&self) -> &[u8] {
        // SAFETY: words holds len initialised bytes.
        let all = unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast::<u8>(), self.len) };
        &all[HEADER_LEN..]
    }

    /// Bytes held.
    pub fn resident_bytes(&self) -> u64 {
        self.len as u64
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
}

impl StaticData {
    /// No static data at all.
    pub fn empty() -> StaticData {
        StaticData {
            manifest_path: PathBuf::new(),
            chunks: Vec::new(),
            application_json: "null".into(),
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
        Ok(StaticData {
            manifest_path,
            chunks,
            application_json: file.application.to_string(),
        })
    }

    /// Reads chunk `id` from storage and verifies it.
    pub fn read(&self, id: u32) -> Result<ChunkData> {
        let entry = &self.chunks[id as usize];
        let path = &entry.path;
        let fail = |m: String| Error::static_data(path, format!("chunk {id}: {m}"));
        let mut file = std::fs::File::open(path).map_err(|e| fail(format!("cannot open: {e}")))?;
        let len = entry.resident_bytes() as usize;
        let mut words = vec![0u128; len.div_ceil(16)];
        // SAFETY: u128 has no invalid bit patterns; the view covers the allocation.
        let bytes = unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), len) };
        let mut filled = 0;
        while filled < len {
            match file.read(&mut bytes[filled..]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(fail(format!("read failed: {e}"))),
            }
        }
        let header = chunk::decode_header(&bytes[..filled]).map_err(|e| fail(e.to_string()))?;
        let mut extra = [0u8; 1];
        let trailing = file.read(&mut extra).map(|n| n > 0).unwrap_or(false);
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
        Ok(ChunkData { words, len })
    }
}
