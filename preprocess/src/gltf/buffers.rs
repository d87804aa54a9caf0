//! glTF's binary data: the `.glb` container (its JSON chunk and where its BIN chunk lies),
//! buffers in external files, in the GLB or in base64 `data:` URIs, and accessors decoded
//! from them. An accessor's bytes are read from the file when it is used, so that a scene
//! holds one primitive's data at a time, never its whole buffers.

use crate::texture_source::TextureSource;
use crate::PreprocessError;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// Where a buffer's bytes are.
#[derive(Debug)]
enum Source {
    /// `len` bytes of `file` from `offset` (an external `.bin`, or the GLB's BIN chunk).
    File {
        file: PathBuf,
        offset: u64,
        len: u64,
    },
    /// A `data:` URI, decoded.
    Memory(Vec<u8>),
}

impl Source {
    /// Bytes the buffer's data has.
    fn len(&self) -> u64 {
        match self {
            Source::File { len, .. } => *len,
            Source::Memory(v) => v.len() as u64,
        }
    }
}

/// Where a GLB's BIN chunk lies in its file: offset and length.
pub type BinChunk = (u64, u64);

/// The JSON text of a `.gltf` file, or of a `.glb`'s JSON chunk, and where the GLB's BIN
/// chunk lies.
pub fn open_document(path: &Path) -> Result<(Vec<u8>, Option<BinChunk>), PreprocessError> {
    let err = |m: String| PreprocessError::new(path, m);
    let mut f = File::open(path).map_err(|e| err(format!("cannot read model: {e}")))?;
    let mut magic = [0u8; 4];
    let n = f
        .read(&mut magic)
        .map_err(|e| err(format!("cannot read: {e}")))?;
    f.seek(SeekFrom::Start(0))
        .map_err(|e| err(format!("cannot read: {e}")))?;
    if n < 4 || &magic != b"glTF" {
        let mut text = Vec::new();
        f.read_to_end(&mut text)
            .map_err(|e| err(format!("cannot read: {e}")))?;
        return Ok((text, None));
    }
    let file_len = f
        .metadata()
        .map_err(|e| err(format!("cannot read: {e}")))?
        .len();
    let mut header = [0u8; 20];
    f.read_exact(&mut header)
        .map_err(|_| err("GLB: the file ends inside its 20-byte header".into()))?;
    let word = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().expect("4"));
    let (version, length) = (word(&header, 4), u64::from(word(&header, 8)));
    if version != 2 {
        return Err(err(format!("GLB: version {version}, not 2")));
    }
    if length > file_len {
        return Err(err(format!(
            "GLB: the header says {length} bytes, but the file has {file_len}"
        )));
    }
    let (json_len, json_type) = (u64::from(word(&header, 12)), &header[16..20]);
    if json_type != b"JSON" {
        return Err(err("GLB: the first chunk is not JSON".into()));
    }
    if 20 + json_len > length {
        return Err(err(format!(
            "GLB: the JSON chunk of {json_len} bytes runs past the file's {length}"
        )));
    }
    let mut json = vec![0u8; json_len as usize];
    f.read_exact(&mut json)
        .map_err(|e| err(format!("GLB: cannot read the JSON chunk: {e}")))?;
    let bin_at = 20 + json_len.next_multiple_of(4);
    let mut bin = None;
    if bin_at + 8 <= length {
        let mut chunk = [0u8; 8];
        f.seek(SeekFrom::Start(bin_at))
            .and_then(|_| f.read_exact(&mut chunk))
            .map_err(|e| err(format!("GLB: cannot read the BIN chunk's header: {e}")))?;
        let bin_len = u64::from(word(&chunk, 0));
        if &chunk[4..8] == b"BIN\0" {
            if bin_at + 8 + bin_len > length {
                return Err(err(format!(
                    "GLB: the BIN chunk of {bin_len} bytes runs past the file's {length}"
                )));
            }
            bin = Some((bin_at + 8, bin_len));
        }
    }
    Ok((json, bin))
}

/// The buffers of a document.
#[derive(Debug)]
pub struct Buffers {
    /// The glTF file, for messages.
    pub path: PathBuf,
    sources: Vec<Source>,
}

impl Buffers {
    /// Finds every buffer of `doc` (the file at `path`, whose GLB BIN chunk is `bin`).
    pub fn new(
        path: &Path,
        doc: &gltf::Document,
        bin: Option<BinChunk>,
    ) -> Result<Buffers, PreprocessError> {
        let dir = path.parent().unwrap_or(Path::new(""));
        let mut sources = Vec::new();
        for b in doc.buffers() {
            let at = format!("buffers/{}", b.index());
            let need = b.length() as u64;
            let source = match b.source() {
                gltf::buffer::Source::Bin => {
                    let (offset, len) = bin.ok_or_else(|| {
                        PreprocessError::new(
                            path,
                            format!("{at}: refers to a GLB BIN chunk, but there is none"),
                        )
                    })?;
                    Source::File {
                        file: path.to_owned(),
                        offset,
                        len,
                    }
                }
                gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                    let data = decode_data_uri(uri)
                        .map_err(|m| PreprocessError::new(path, format!("{at}: {m}")))?;
                    Source::Memory(data)
                }
                gltf::buffer::Source::Uri(uri) => {
                    let file = dir.join(percent_decode(uri));
                    let len = std::fs::metadata(&file)
                        .map_err(|e| {
                            PreprocessError::new(&file, format!("cannot read buffer ({at}): {e}"))
                        })?
                        .len();
                    Source::File {
                        file,
                        offset: 0,
                        len,
                    }
                }
            };
            let have = source.len();
            if have < need {
                return Err(PreprocessError::new(
                    path,
                    format!("{at}: byteLength is {need}, but the data has only {have} bytes"),
                ));
            }
            sources.push(source);
        }
        Ok(Buffers {
            path: path.to_owned(),
            sources,
        })
    }

    /// Where image `img` of the document is (its file relative to `dir`, a `data:` URI or
    /// a buffer view), as a texture, or what is wrong with it; the image is not read yet.
    pub fn image(&self, img: &gltf::Image, dir: &Path) -> Result<TextureSource, String> {
        let name = format!(
            "{}#images/{}",
            self.path.file_name().unwrap_or_default().to_string_lossy(),
            img.index()
        );
        match img.source() {
            gltf::image::Source::Uri { uri, .. } if uri.starts_with("data:") => {
                let bytes =
                    decode_data_uri(uri).map_err(|m| format!("images/{}: {m}", img.index()))?;
                Ok(TextureSource::Bytes {
                    file: self.path.clone(),
                    name,
                    bytes: std::sync::Arc::new(bytes),
                })
            }
            gltf::image::Source::Uri { uri, .. } => {
                Ok(TextureSource::File(dir.join(percent_decode(uri))))
            }
            gltf::image::Source::View { view, .. } => {
                let (buffer, start, len) = (
                    view.buffer().index(),
                    view.offset() as u64,
                    view.length() as u64,
                );
                let at = format!("images/{} (bufferViews/{})", img.index(), view.index());
                let source = self
                    .sources
                    .get(buffer)
                    .ok_or_else(|| format!("{at}: there is no buffer {buffer}"))?;
                let have = source.len();
                if start.checked_add(len).is_none_or(|end| end > have) {
                    return Err(format!(
                        "{at}: bytes {start} to {} of buffer {buffer}, which has {have}",
                        start.saturating_add(len)
                    ));
                }
                Ok(match source {
                    Source::File { file, offset, .. } => TextureSource::Range {
                        file: file.clone(),
                        offset: offset + start,
                        len,
                        name,
                    },
                    Source::Memory(v) => TextureSource::Bytes {
                        file: self.path.clone(),
                        name,
                        bytes: std::sync::Arc::new(
                            v[start as usize..(start + len) as usize].to_vec(),
                        ),
                    },
                })
            }
        }
    }

    fn read(&self, buffer: usize, start: u64, len: u64) -> Result<Vec<u8>, PreprocessError> {
        match &self.sources[buffer] {
            Source::Memory(v) => Ok(v[start as usize..(start + len) as usize].to_vec()),
            Source::File { file, offset, .. } => {
                let mut f = File::open(file)
                    .map_err(|e| PreprocessError::new(file, format!("cannot read: {e}")))?;
                f.seek(SeekFrom::Start(offset + start))
                    .map_err(|e| PreprocessError::new(file, format!("cannot read: {e}")))?;
                let mut out = vec![0u8; len as usize];
                f.read_exact(&mut out).map_err(|e| {
                    PreprocessError::new(file, format!("the file ends early ({e})"))
                })?;
                Ok(out)
            }
        }
    }

    /// The elements of `accessor` (the attribute `what`) as numbers (integers as they are,
    /// normalized integers scaled to [0, 1] or [-1, 1]), `dims` per element.
    pub fn floats(
        &self,
        accessor: &gltf::Accessor,
        dims: usize,
        what: &str,
    ) -> Result<Vec<f32>, PreprocessError> {
        let (bytes, stride, size) = self.raw(accessor, dims, what)?;
        let n = accessor.count();
        let norm = accessor.normalized();
        let mut out = Vec::with_capacity(n * dims);
        for e in 0..n {
            for c in 0..dims {
                let at = e * stride + c * size;
                let b = &bytes[at..at + size];
                use gltf::accessor::DataType as D;
                let v = match accessor.data_type() {
                    D::F32 => f32::from_le_bytes(b.try_into().expect("4")),
                    D::U8 if norm => f32::from(b[0]) / 255.0,
                    D::I8 if norm => (f32::from(b[0] as i8) / 127.0).max(-1.0),
                    D::U16 if norm => f32::from(u16::from_le_bytes([b[0], b[1]])) / 65535.0,
                    D::I16 if norm => {
                        (f32::from(i16::from_le_bytes([b[0], b[1]])) / 32767.0).max(-1.0)
                    }
                    D::U8 => f32::from(b[0]),
                    D::I8 => f32::from(b[0] as i8),
                    D::U16 => f32::from(u16::from_le_bytes([b[0], b[1]])),
                    D::I16 => f32::from(i16::from_le_bytes([b[0], b[1]])),
                    D::U32 => u32::from_le_bytes(b.try_into().expect("4")) as f32,
                };
                out.push(v);
            }
        }
        Ok(out)
    }

    /// The elements of an index accessor.
    pub fn indices(&self, accessor: &gltf::Accessor) -> Result<Vec<u32>, PreprocessError> {
        use gltf::accessor::DataType as D;
        if !matches!(accessor.data_type(), D::U8 | D::U16 | D::U32) {
            return Err(PreprocessError::new(
                &self.path,
                format!(
                    "accessors/{}: indices must be unsigned integers, not {:?}",
                    accessor.index(),
                    accessor.data_type()
                ),
            ));
        }
        let (bytes, stride, size) = self.raw(accessor, 1, "indices")?;
        Ok((0..accessor.count())
            .map(|e| {
                let b = &bytes[e * stride..e * stride + size];
                match size {
                    1 => u32::from(b[0]),
                    2 => u32::from(u16::from_le_bytes([b[0], b[1]])),
                    _ => u32::from_le_bytes(b.try_into().expect("4")),
                }
            })
            .collect())
    }

    /// The bytes `accessor` spans, its stride and its component size; `Err` names the
    /// accessor where it runs past its view or buffer, or has none.
    fn raw(
        &self,
        accessor: &gltf::Accessor,
        dims: usize,
        what: &str,
    ) -> Result<(Vec<u8>, usize, usize), PreprocessError> {
        let at = format!("accessors/{} ({what})", accessor.index());
        let err = |m: String| PreprocessError::new(&self.path, format!("{at}: {m}"));
        if accessor.dimensions().multiplicity() != dims {
            return Err(err(format!(
                "has {:?} elements where {dims} components are needed",
                accessor.dimensions()
            )));
        }
        if accessor.sparse().is_some() {
            return Err(err("sparse accessors are not read yet".into()));
        }
        let view = accessor
            .view()
            .ok_or_else(|| err("has no bufferView (an all-zero accessor is not read)".into()))?;
        let size = accessor.data_type().size();
        let elem = size * dims;
        let stride = view.stride().unwrap_or(elem);
        if stride < elem {
            return Err(err(format!(
                "bufferViews/{}: byteStride {stride} is smaller than an element ({elem} bytes)",
                view.index()
            )));
        }
        let n = accessor.count();
        let span = if n == 0 { 0 } else { (n - 1) * stride + elem } as u64;
        let start_in_view = accessor.offset() as u64;
        if start_in_view + span > view.length() as u64 {
            return Err(err(format!(
                "{n} elements from byte {start_in_view} need {span} bytes, but bufferViews/{} has {}",
                view.index(),
                view.length()
            )));
        }
        let buffer = view.buffer();
        let start = view.offset() as u64 + start_in_view;
        if start + span > buffer.length() as u64 {
            return Err(err(format!(
                "bufferViews/{} runs past the end of buffers/{} ({} bytes)",
                view.index(),
                buffer.index(),
                buffer.length()
            )));
        }
        Ok((self.read(buffer.index(), start, span)?, stride, size))
    }
}

/// The bytes of a base64 `data:` URI.
fn decode_data_uri(uri: &str) -> Result<Vec<u8>, String> {
    let (head, data) = uri.split_once(',').ok_or("a data: URI without a comma")?;
    if !head.ends_with(";base64") {
        return Err("a data: URI that is not base64".into());
    }
    base64(data)
}

fn base64(text: &str) -> Result<Vec<u8>, String> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        } as u32)
    };
    let mut out = Vec::with_capacity(text.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for (i, c) in text.bytes().enumerate() {
        if c == b'=' {
            break;
        }
        if c.is_ascii_whitespace() {
            continue;
        }
        let v = value(c).ok_or(format!("base64: byte {i} ({:?}) is not base64", c as char))?;
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Ok(out)
}

/// A URI's `%XX` escapes decoded (file names with spaces are written so).
pub fn percent_decode(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_and_percent_escapes_decode() {
        assert_eq!(base64("aGVsbG8=").unwrap(), b"hello");
        assert_eq!(base64("AAECAw==").unwrap(), [0, 1, 2, 3]);
        assert!(base64("a$b").unwrap_err().contains("byte 1"));
        assert_eq!(percent_decode("my%20mesh.bin"), "my mesh.bin");
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(
            decode_data_uri("data:application/octet-stream;base64,AAE=").unwrap(),
            [0, 1]
        );
    }
}
