//! The manifest of a static-data directory (`manifest.json`): a format version, the chunk
//! table, and an `application` object that only the application's kernels read.
//!
//! Field order is alphabetical so that the serialized manifest is the same, byte for byte, as
//! a `serde_json::Value` of it would be.

use serde::{Deserialize, Serialize};
use std::path::{Component, Path};

/// Manifest format version this build reads and writes.
pub const MANIFEST_VERSION: u32 = 1;

/// `manifest.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// What the application's kernels read (scene settings, chunk roles); opaque here.
    #[serde(default)]
    pub application: serde_json::Value,
    /// The chunks, by id.
    pub chunks: Vec<ManifestChunk>,
    /// [`MANIFEST_VERSION`].
    pub format_version: u32,
}

/// One row of the chunk table.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestChunk {
    /// Spatial bounds `[min, max]` of what the chunk covers, for tools; the runtime ignores it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds: Option<[[f32; 3]; 2]>,
    /// Payload bytes (the file is the chunk header plus these).
    pub bytes: u64,
    /// The payload's checksum (`outcore_kernel_api::chunk::checksum`), 16 hexadecimal digits.
    pub checksum: String,
    /// The chunk's file, relative to the directory.
    pub file: String,
    /// The chunk's id: its index in the table.
    pub id: u32,
    /// Application-defined kind.
    pub kind: u32,
}

impl Manifest {
    /// Parses manifest text. The error says what is malformed, without the file's name
    /// (callers add it).
    pub fn parse(text: &str) -> Result<Manifest, String> {
        let m: Manifest =
            serde_json::from_str(text).map_err(|e| format!("malformed manifest: {e}"))?;
        if m.format_version != MANIFEST_VERSION {
            return Err(format!(
                "manifest format version {}, this build reads version {MANIFEST_VERSION}",
                m.format_version
            ));
        }
        // Ids are the table's indices: a gap or a repeat is an entry removed, added or moved
        // by hand, found here rather than when a ray first reaches the chunk.
        if let Some((index, c)) = m
            .chunks
            .iter()
            .enumerate()
            .find(|(i, c)| c.id as usize != *i)
        {
            let what = if (c.id as usize) > index {
                format!("chunk {index} is missing")
            } else {
                format!("chunk {} is listed twice or out of order", c.id)
            };
            return Err(format!(
                "chunk table entry {index} has id {}: {what} (the ids must be 0 to {} in order)",
                c.id,
                m.chunks.len().saturating_sub(1)
            ));
        }
        Ok(m)
    }

    /// The manifest as the text `manifest.json` holds.
    pub fn to_text(&self) -> String {
        serde_json::to_string_pretty(self).expect("manifests serialize") + "\n"
    }
}

impl ManifestChunk {
    /// The chunk's file relative to the directory. A name that could reach outside it (an
    /// absolute path, `..`, an empty name) is refused: a manifest names only its own chunks.
    pub fn relative_file(&self) -> Result<&Path, String> {
        let path = Path::new(&self.file);
        let plain = path.components().all(|c| matches!(c, Component::Normal(_)));
        if self.file.is_empty() || !plain {
            return Err(format!(
                "file {:?} is not a plain name inside the static-data directory",
                self.file
            ));
        }
        Ok(path)
    }

    /// The checksum as a number.
    pub fn checksum_value(&self) -> Result<u64, String> {
        u64::from_str_radix(&self.checksum, 16)
            .map_err(|_| format!("checksum {:?} is not hexadecimal", self.checksum))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_round_trips_and_matches_its_json_value() {
        let m = Manifest {
            application: serde_json::json!({"b": 1, "a": [2]}),
            chunks: vec![ManifestChunk {
                bounds: Some([[0.5, 1.0, -2.0], [3.0, 4.25, 5.0]]),
                bytes: 12,
                checksum: format!("{:016x}", 0xabcdu64),
                file: "chunk-000000.bin".into(),
                id: 0,
                kind: 3,
            }],
            format_version: MANIFEST_VERSION,
        };
        let text = m.to_text();
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(text, serde_json::to_string_pretty(&value).unwrap() + "\n");
        let back = Manifest::parse(&text).unwrap();
        assert_eq!(back.chunks[0].checksum_value().unwrap(), 0xabcd);
        assert_eq!(back.chunks[0].bounds, m.chunks[0].bounds);
    }

    #[test]
    fn a_chunk_table_with_an_entry_removed_or_repeated_is_refused_at_read() {
        let entry = |id: u32| ManifestChunk {
            bounds: None,
            bytes: 8,
            checksum: "0000000000000000".into(),
            file: format!("chunk-{id}.bin"),
            id,
            kind: 0,
        };
        let manifest = |ids: &[u32]| Manifest {
            application: serde_json::Value::Null,
            chunks: ids.iter().map(|&i| entry(i)).collect(),
            format_version: MANIFEST_VERSION,
        };
        assert!(Manifest::parse(&manifest(&[0, 1, 2]).to_text()).is_ok());
        let gap = Manifest::parse(&manifest(&[0, 2]).to_text()).unwrap_err();
        assert!(
            gap.contains("entry 1 has id 2") && gap.contains("chunk 1 is missing"),
            "{gap}"
        );
        let twice = Manifest::parse(&manifest(&[0, 1, 1]).to_text()).unwrap_err();
        assert!(twice.contains("chunk 1 is listed twice"), "{twice}");
    }

    #[test]
    fn a_chunk_file_outside_the_directory_is_refused() {
        let chunk = |file: &str| ManifestChunk {
            bounds: None,
            bytes: 0,
            checksum: "0".into(),
            file: file.into(),
            id: 0,
            kind: 0,
        };
        assert_eq!(
            chunk("chunk-000001.bin").relative_file().unwrap(),
            Path::new("chunk-000001.bin")
        );
        assert!(chunk("sub/chunk.bin").relative_file().is_ok());
        for bad in ["/etc/passwd", "../../outside.bin", "a/../../b", "./x", ""] {
            let e = chunk(bad).relative_file().unwrap_err();
            assert!(e.contains("not a plain name"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_wrong_version_or_an_unknown_field_is_refused() {
        let e = Manifest::parse(r#"{"format_version": 9, "chunks": []}"#).unwrap_err();
        assert!(e.contains("version 9"), "{e}");
        let e = Manifest::parse(r#"{"format_version": 1, "chunks": [], "extra": 1}"#).unwrap_err();
        assert!(e.contains("extra"), "{e}");
    }
}
