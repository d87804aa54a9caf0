//! Where a texture's encoded image (PNG or JPEG) comes from: a file of its own (OBJ's
//! `map_Kd`, pbrt's `imagemap`, a glTF image by URI), a range of a file (a glTF image in a
//! buffer view: in a GLB's BIN chunk or an external `.bin`), or bytes already in memory (a
//! glTF image in a `data:` URI, or in a buffer that is one). A range is read when the
//! texture is tiled, so that a model's images are not all held at once.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One texture's encoded image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TextureSource {
    /// A file of its own.
    File(PathBuf),
    /// `len` bytes of `file` from `offset`, called `name` (e.g. `model.glb#images/2`).
    Range {
        file: PathBuf,
        offset: u64,
        len: u64,
        name: String,
    },
    /// Bytes in memory, from the file `file`, called `name`.
    Bytes {
        file: PathBuf,
        name: String,
        bytes: Arc<Vec<u8>>,
    },
}

impl TextureSource {
    /// The file the image is in, for messages.
    pub fn file(&self) -> &Path {
        match self {
            TextureSource::File(p) => p,
            TextureSource::Range { file, .. } | TextureSource::Bytes { file, .. } => file,
        }
    }

    /// The texture's name in the scene: its file's name, or where in its file it is.
    pub fn name(&self) -> String {
        match self {
            TextureSource::File(p) => p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            TextureSource::Range { name, .. } | TextureSource::Bytes { name, .. } => name.clone(),
        }
    }

    /// The decoded image, or what went wrong: the file at fault and the message.
    pub fn decode(&self) -> Result<image::DynamicImage, (PathBuf, String)> {
        let describe = |e: image::ImageError| {
            let what = match &e {
                image::ImageError::IoError(_) => "cannot read texture",
                image::ImageError::Unsupported(_) => {
                    "unsupported texture format (PNG and JPEG are supported)"
                }
                _ => "cannot decode texture",
            };
            format!("{what}: {e}")
        };
        match self {
            TextureSource::File(p) => image::open(p).map_err(|e| (p.clone(), describe(e))),
            TextureSource::Range {
                file,
                offset,
                len,
                name,
            } => {
                let mut bytes = vec![0u8; *len as usize];
                std::fs::File::open(file)
                    .and_then(|mut f| {
                        f.seek(SeekFrom::Start(*offset))?;
                        f.read_exact(&mut bytes)
                    })
                    .map_err(|e| (file.clone(), format!("{name}: cannot read the image: {e}")))?;
                image::load_from_memory(&bytes)
                    .map_err(|e| (file.clone(), format!("{name}: {}", describe(e))))
            }
            TextureSource::Bytes { file, name, bytes } => image::load_from_memory(bytes)
                .map_err(|e| (file.clone(), format!("{name}: {}", describe(e)))),
        }
    }
}
