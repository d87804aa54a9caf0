//! pbrt-v4 scene files (`outcore render scene.pbrt`): the tokenizer ([`tokens`]), parameter
//! lists ([`params`]), the directives and their graphics state ([`directives`]), shapes as
//! triangle meshes ([`shapes`], refined by [`subdivision`]) and the mapping of pbrt's materials and lights onto
//! outcore's ([`materials`]). docs/scene.md, "pbrt-v4", has the supported subset and every
//! mapping.
//!
//! pbrt's conventions are kept, so that a scene looks as pbrt-v4 renders it: camera space is
//! left-handed, so a camera whose transform keeps handedness sees the image mirrored against
//! outcore's right-handed one (files from right-handed tools carry `Scale -1 1 1` before
//! `LookAt`, which cancels it); `fov` is the angle of the image's shorter axis; transforms
//! before `WorldBegin` belong to the camera; `rgb L` is radiance in the film's RGB; area
//! lights emit on the side of the surface normal, which `ReverseOrientation` and a transform
//! that swaps handedness turn over, and which a mesh's shading normals choose; `maxdepth`
//! counts bounces (pbrt's 5 is outcore's `max_depth` 6); relative file names are relative
//! to the directory of the scene file first read.
//!
//! Object instances are flattened: every instance's triangles are written, transformed.
//! What outcore cannot render as pbrt does is mapped to the nearest it can, with one
//! warning per kind naming the directive, the file and line of its first use and how many
//! were affected; `--strict` makes the first one an error.
//!
//! No crate is used: the `pbrt4` parser crate reads a whole file into memory and builds its
//! own scene description, while scenes here stream triangles from files of any size.

pub mod directives;
pub mod materials;
pub mod params;
pub mod shapes;
pub mod subdivision;
pub mod tokens;

use crate::obj::InputTri;
use crate::PreprocessError;
use pt_common::scene::{Camera, Material};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What an import produced besides its triangles.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The camera and image size.
    pub camera: Camera,
    /// Samples per pixel (`Sampler`'s `pixelsamples`).
    pub spp: u32,
    /// Path segments including the camera ray (`Integrator`'s `maxdepth` + 1).
    pub max_depth: u32,
    /// Materials, which the triangles index.
    pub materials: Vec<Material>,
    /// Each material's diffuse texture file.
    pub textures: Vec<Option<PathBuf>>,
    /// Triangles handed out, and degenerate ones dropped.
    pub triangles: u64,
    /// Zero-area triangles dropped.
    pub degenerate: u64,
    /// Of `degenerate`, those whose area overflows f32.
    pub too_large: u64,
    /// One line per kind of thing mapped or ignored.
    pub warnings: Vec<String>,
    /// An `infinite` light's constant radiance, if the file has one.
    pub environment: Option<crate::sky::SkySource>,
    /// The point, spot and distant lights, in world space.
    pub lights: Vec<pt_common::lights::LightSource>,
}

/// Warnings gathered per kind: the first place, and how many times.
#[derive(Debug, Default)]
pub struct Warnings {
    strict: bool,
    kinds: BTreeMap<String, (String, u64)>,
}

impl Warnings {
    /// Records one occurrence of `kind` at `place` (`file line N`); under `--strict`, an error.
    pub fn add(&mut self, kind: String, place: impl FnOnce() -> String) -> Result<(), String> {
        if self.strict {
            return Err(format!(
                "{kind} (--strict refuses what outcore cannot render as pbrt-v4 does)"
            ));
        }
        self.kinds.entry(kind).or_insert_with(|| (place(), 0)).1 += 1;
        Ok(())
    }

    fn lines(self) -> Vec<String> {
        self.kinds
            .into_iter()
            .map(|(kind, (place, n))| {
                let times = if n == 1 {
                    String::new()
                } else {
                    format!(", {n} times")
                };
                format!("{kind} (first at {place}{times})")
            })
            .collect()
    }
}

/// Whether `path` names a pbrt scene file (`.pbrt`, or `.pbrt.gz`; any case).
pub fn is_pbrt(path: &Path) -> bool {
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    name.ends_with(".pbrt") || name.ends_with(".pbrt.gz")
}

/// The files a pbrt scene may read besides `path` itself: what its `Include` and `Import`
/// directives name (and theirs, in turn) and its `"string filename"` parameters (meshes,
/// textures), resolved as the importer resolves them. Found by a scan of the bytes rather
/// than a parse, so that a render of a cached scene can tell cheaply whether its inputs
/// changed; a name in a comment is included too, which costs nothing but a look at it.
pub fn referenced_files(path: &Path) -> Vec<PathBuf> {
    let root = path.parent().unwrap_or(Path::new("")).to_owned();
    let mut out: Vec<PathBuf> = Vec::new();
    let mut todo = vec![(path.to_owned(), 0)];
    while let Some((file, depth)) = todo.pop() {
        let Ok(mut r) = directives::open(&file) else {
            continue;
        };
        // Blocks, each searched with the end of the one before it (a name is shorter), so
        // that a scene file of gigabytes is never held whole.
        let mut text: Vec<u8> = Vec::new();
        let mut block = vec![0u8; 1 << 20];
        loop {
            let n = match std::io::Read::read(&mut r, &mut block) {
                Ok(0) | Err(_) => 0,
                Ok(n) => n,
            };
            text.extend_from_slice(&block[..n]);
            let last = n == 0;
            // Matches starting here are searched now; the rest waits for the next block.
            let searched = if last {
                text.len()
            } else {
                text.len().saturating_sub(CARRY)
            };
            for (key, nested) in [
                (&b"Include"[..], true),
                (b"Import", true),
                (b"\"string filename\"", false),
            ] {
                let mut from = 0;
                while let Some(k) = find(&text[from..searched], key) {
                    let start = from + k + key.len();
                    from = from + k + 1;
                    let Some(name) = quoted_after(&text[start..]) else {
                        continue;
                    };
                    let found = root.join(name);
                    if out.contains(&found) || found == path {
                        continue;
                    }
                    out.push(found.clone());
                    if nested && depth < directives::MAX_INCLUDE_DEPTH {
                        todo.push((found, depth + 1));
                    }
                }
            }
            if last {
                break;
            }
            text.drain(..searched);
        }
    }
    out
}

/// Bytes kept from one block for the next: longer than a key and the name after it.
const CARRY: usize = 4096;

/// The quoted string after optional spaces and a `[`.
fn quoted_after(rest: &[u8]) -> Option<&str> {
    let skip = rest
        .iter()
        .position(|b| !b.is_ascii_whitespace() && *b != b'[')?;
    let rest = rest[skip..].strip_prefix(b"\"")?;
    let end = rest.iter().position(|&b| b == b'"' || b == b'\n')?;
    std::str::from_utf8(&rest[..end]).ok()
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    if hay.len() < needle.len() {
        return None;
    }
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Reads the pbrt-v4 scene at `path`, handing every triangle to `emit` (its material an
/// index into [`Imported::materials`]). `strict`: refuse what would be mapped.
pub fn import(
    path: &Path,
    strict: bool,
    emit: impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<Imported, PreprocessError> {
    let mut warnings = Warnings {
        strict,
        ..Default::default()
    };
    let mut out = directives::run(path, &mut warnings, emit)?;
    out.warnings = warnings.lines();
    Ok(out)
}

#[cfg(test)]
mod tests;
