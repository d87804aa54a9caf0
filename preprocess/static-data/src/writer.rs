//! [`StaticDataWriter`] is the one way a directory of chunks is made: it writes every chunk
//! file (with the chunk header of `outcore_kernel_api::chunk`) and the manifest into a
//! temporary sibling directory and renames it into place only when [`StaticDataWriter::finish`]
//! succeeds, so an interrupted or failed preprocess never leaves a directory that looks valid.
//! An existing output directory is refused unless the caller passes `force`.

use crate::manifest::{Manifest, ManifestChunk, MANIFEST_VERSION};
use outcore_kernel_api::chunk;
use serde_json::Value;
use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A failure writing static data, naming the file at fault.
#[derive(Debug)]
pub struct FileError {
    /// The file or directory.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

impl FileError {
    /// An error about `path`.
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        FileError {
            path: path.to_owned(),
            message: message.into(),
        }
    }
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for FileError {}

struct Written {
    file: String,
    kind: u32,
    bytes: u64,
    checksum: u64,
    bounds: Option<[[f32; 3]; 2]>,
}

/// Writes a static-data directory atomically.
pub struct StaticDataWriter {
    out: PathBuf,
    tmp: PathBuf,
    force: bool,
    chunks: Vec<Written>,
    finished: bool,
}

impl StaticDataWriter {
    /// Starts a directory to be placed at `out`; refuses an existing `out` unless `force`.
    pub fn create(out: &Path, force: bool) -> Result<Self, FileError> {
        if out.exists() && !force {
            return Err(FileError::new(
                out,
                "already exists; pass --force to replace it",
            ));
        }
        if out.exists() && !replaceable(out)? {
            return Err(FileError::new(
                out,
                "is not a static-data directory (no manifest.json) and not empty; --force replaces only those, so remove it yourself if it is meant to go",
            ));
        }
        let name = out
            .file_name()
            .ok_or_else(|| FileError::new(out, "output path has no directory name"))?;
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent)
            .map_err(|e| FileError::new(parent, format!("cannot create: {e}")))?;
        let tmp = parent.join(format!(
            ".{}.partial-{}",
            name.to_string_lossy(),
            std::process::id()
        ));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .map_err(|e| FileError::new(&tmp, format!("cannot clear: {e}")))?;
        }
        std::fs::create_dir(&tmp)
            .map_err(|e| FileError::new(&tmp, format!("cannot create: {e}")))?;
        Ok(StaticDataWriter {
            out: out.to_owned(),
            tmp,
            force,
            chunks: Vec::new(),
            finished: false,
        })
    }

    /// Writes the next chunk and returns its id (0, 1, 2, ...).
    pub fn add_chunk(&mut self, kind: u32, payload: &[u8]) -> Result<u32, FileError> {
        self.add_chunk_with_bounds(kind, payload, None)
    }

    /// Writes the next chunk, recording the spatial bounds `[min, max]` it covers in the
    /// manifest's chunk table, and returns its id.
    pub fn add_chunk_with_bounds(
        &mut self,
        kind: u32,
        payload: &[u8],
        bounds: Option<[[f32; 3]; 2]>,
    ) -> Result<u32, FileError> {
        let id = self.chunks.len() as u32;
        let file = format!("chunk-{id:06}.bin");
        let path = self.tmp.join(&file);
        let write = || -> std::io::Result<()> {
            let mut w = BufWriter::new(File::create(&path)?);
            chunk::write_chunk(&mut w, kind, id, payload)?;
            w.into_inner().map_err(|e| e.into_error())?.sync_all()
        };
        write().map_err(|e| FileError::new(&path, format!("cannot write chunk: {e}")))?;
        self.chunks.push(Written {
            bounds,
            file,
            kind,
            bytes: payload.len() as u64,
            checksum: chunk::checksum(payload),
        });
        Ok(id)
    }

    /// Number of chunks written so far.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// Writes the manifest with the given `application` object and moves the directory into
    /// place. Returns the final path.
    pub fn finish(mut self, application: Value) -> Result<PathBuf, FileError> {
        let chunks = self
            .chunks
            .iter()
            .enumerate()
            .map(|(id, c)| ManifestChunk {
                bounds: c.bounds,
                bytes: c.bytes,
                checksum: format!("{:016x}", c.checksum),
                file: c.file.clone(),
                id: id as u32,
                kind: c.kind,
            })
            .collect();
        let manifest = Manifest {
            application,
            chunks,
            format_version: MANIFEST_VERSION,
        };
        let path = self.tmp.join("manifest.json");
        let text = manifest.to_text();
        let write = || -> std::io::Result<()> {
            let mut f = File::create(&path)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()
        };
        write().map_err(|e| FileError::new(&path, format!("cannot write manifest: {e}")))?;
        if self.out.exists() {
            debug_assert!(
                self.force,
                "create() refused an existing directory without force"
            );
            std::fs::remove_dir_all(&self.out)
                .map_err(|e| FileError::new(&self.out, format!("cannot replace: {e}")))?;
        }
        std::fs::rename(&self.tmp, &self.out)
            .map_err(|e| FileError::new(&self.out, format!("cannot move into place: {e}")))?;
        self.finished = true;
        Ok(self.out.clone())
    }
}

/// Whether `--force` may replace `out`: an empty directory, or one this writer made (it
/// holds a `manifest.json`). Anything else is the user's.
fn replaceable(out: &Path) -> Result<bool, FileError> {
    if !out.is_dir() {
        return Ok(false);
    }
    if out.join("manifest.json").is_file() {
        return Ok(true);
    }
    let mut entries =
        std::fs::read_dir(out).map_err(|e| FileError::new(out, format!("cannot read: {e}")))?;
    Ok(entries.next().is_none())
}

impl Drop for StaticDataWriter {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn scratch(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("outcore-static-data-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn writes_atomically_and_refuses_existing() {
        let d = scratch("atomic");
        let out = d.join("data");
        let mut w = StaticDataWriter::create(&out, false).unwrap();
        assert_eq!(w.add_chunk(5, b"hello").unwrap(), 0);
        assert!(!out.exists(), "nothing appears before finish");
        w.finish(json!({"x": 1})).unwrap();
        let manifest: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap())
                .unwrap();
        assert_eq!(manifest["chunks"][0]["bytes"], 5);
        assert_eq!(manifest["application"]["x"], 1);
        let e = StaticDataWriter::create(&out, false)
            .err()
            .expect("refused");
        assert!(e.to_string().contains("already exists"), "{e}");
        // An abandoned writer leaves neither a partial directory nor a changed output.
        let mut w = StaticDataWriter::create(&out, true).unwrap();
        w.add_chunk(5, b"other").unwrap();
        drop(w);
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        assert!(out.join("manifest.json").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn force_replaces_only_static_data_or_an_empty_directory() {
        let d = scratch("force");
        let theirs = d.join("theirs");
        std::fs::create_dir(&theirs).unwrap();
        std::fs::write(theirs.join("thesis.tex"), b"years of work").unwrap();
        let e = StaticDataWriter::create(&theirs, true)
            .err()
            .expect("refused");
        assert!(e.to_string().contains("not a static-data directory"), "{e}");
        assert!(theirs.join("thesis.tex").is_file(), "nothing removed");
        let file = d.join("file");
        std::fs::write(&file, b"x").unwrap();
        assert!(StaticDataWriter::create(&file, true).is_err());
        let empty = d.join("empty");
        std::fs::create_dir(&empty).unwrap();
        let mut w = StaticDataWriter::create(&empty, true).unwrap();
        w.add_chunk(1, b"a").unwrap();
        w.finish(json!({})).unwrap();
        let w = StaticDataWriter::create(&empty, true).unwrap();
        w.finish(json!({})).unwrap();
        assert!(empty.join("manifest.json").is_file());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
