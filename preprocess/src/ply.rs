//! PLY meshes (the Stanford polygon format): ASCII and binary of either byte order, gzipped
//! or not, read in one pass with errors that name the file and where in it.
//!
//! The `vertex` element gives positions (`x`, `y`, `z`), normals where it has all of `nx`,
//! `ny`, `nz`, and texture coordinates where it has a pair of `u`/`v`, `s`/`t`,
//! `texture_u`/`texture_v` or `texture_s`/`texture_t`; the `face` element's list
//! `vertex_indices` (or `vertex_index`) gives polygons, each split into triangles by
//! [`crate::polygon`]. Every other element and
//! property is read past. The vertices are kept (positions, and normals and texture
//! coordinates where the file has them: faces may refer to any vertex), and the triangles
//! are handed out one at a time as the faces are read, so memory grows with the vertices,
//! not the faces.
//!
//! No crate fits: `ply-rs` parses every element into a map of property names per row (a
//! few hundred bytes a vertex, held for the whole file) and does not stream faces.

use crate::PreprocessError;
use glam::Vec3;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

/// A PLY file's vertices, as the faces refer to them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Vertices {
    /// Positions.
    pub positions: Vec<Vec3>,
    /// Normals, where the file has them.
    pub normals: Option<Vec<Vec3>>,
    /// Texture coordinates, where the file has them.
    pub uvs: Option<Vec<[f32; 2]>>,
}

/// Counts from reading one file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlyCounts {
    /// Faces read.
    pub faces: u64,
    /// Triangles handed out.
    pub triangles: u64,
    /// Faces of fewer than three vertices, skipped.
    pub short_faces: u64,
}

/// Most vertices a mesh may have: faces name them with 32-bit indices.
const MAX_VERTICES: u64 = u32::MAX as u64;
/// Most vertices one face may have.
const MAX_FACE_VERTICES: u64 = 1 << 16;
/// Most rows reserved ahead of reading them: a header's count is only a claim.
const RESERVE_ROWS: u64 = 1 << 20;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// The value of `bytes` (exactly [`Scalar::size`] of them) in `encoding`.
    fn decode(self, bytes: &[u8], encoding: Encoding) -> f64 {
        macro_rules! num {
            ($t:ty) => {{
                let b = bytes.try_into().expect("sized by the caller");
                if encoding == Encoding::Big {
                    <$t>::from_be_bytes(b) as f64
                } else {
                    <$t>::from_le_bytes(b) as f64
                }
            }};
        }
        match self {
            Scalar::I8 => bytes[0] as i8 as f64,
            Scalar::U8 => bytes[0] as f64,
            Scalar::I16 => num!(i16),
            Scalar::U16 => num!(u16),
            Scalar::I32 => num!(i32),
            Scalar::U32 => num!(u32),
            Scalar::F32 => num!(f32),
            Scalar::F64 => num!(f64),
        }
    }
}

#[derive(Clone, Debug)]
enum Kind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    kind: Kind,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Lines the header took (ASCII bodies count lines on from it).
    lines: usize,
}

/// Reads a header line by line, byte by byte up to each newline, so that the body starts
/// exactly after `end_header`.
fn read_header(r: &mut impl BufRead) -> Result<Header, String> {
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut line_no = 0;
    let mut raw = Vec::new();
    loop {
        raw.clear();
        // A header line is short; a file that is not PLY must not be read whole here.
        let n = r
            .take(4096)
            .read_until(b'\n', &mut raw)
            .map_err(|e| format!("cannot read: {e}"))?;
        line_no += 1;
        if n == 0 {
            return Err(format!(
                "line {line_no}: the file ends inside the header (no end_header)"
            ));
        }
        if raw.last() != Some(&b'\n') && n == 4096 {
            return Err(format!("line {line_no}: header line longer than 4 KiB"));
        }
        let line = std::str::from_utf8(&raw)
            .map_err(|_| format!("line {line_no}: the header is not text"))?
            .trim_end_matches(['\n', '\r']);
        let at = |m: String| format!("line {line_no}: {m}");
        let mut words = line.split_whitespace();
        let first = words.next();
        if line_no == 1 {
            if line.trim() != "ply" {
                return Err(at("not a PLY file (it does not start with \"ply\")".into()));
            }
            continue;
        }
        match first {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                let (kind, version) = (words.next(), words.next());
                encoding = Some(match kind {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::Little,
                    Some("binary_big_endian") => Encoding::Big,
                    other => {
                        return Err(at(format!(
                        "unknown format {:?} (ascii, binary_little_endian or binary_big_endian)",
                        other.unwrap_or("")
                    )))
                    }
                });
                if version != Some("1.0") {
                    return Err(at(format!(
                        "format version {:?}; only 1.0 is defined",
                        version.unwrap_or("")
                    )));
                }
            }
            Some("element") => {
                let name = words
                    .next()
                    .ok_or_else(|| at("element without a name".into()))?;
                let count = words
                    .next()
                    .and_then(|c| c.parse::<u64>().ok())
                    .ok_or_else(|| at(format!("element {name:?} without a count")))?;
                elements.push(Element {
                    name: name.to_owned(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| at("property before any element".into()))?;
                let words: Vec<&str> = words.collect();
                let scalar = |w: &str| {
                    Scalar::parse(w).ok_or_else(|| at(format!("unknown property type {w:?}")))
                };
                let property = match words.as_slice() {
                    ["list", count, item, name] => {
                        let count = scalar(count)?;
                        if !count.is_integer() {
                            return Err(at(format!("list {name:?} counted by a float type")));
                        }
                        Property {
                            name: (*name).to_owned(),
                            kind: Kind::List {
                                count,
                                item: scalar(item)?,
                            },
                        }
                    }
                    [ty, name] => Property {
                        name: (*name).to_owned(),
                        kind: Kind::Scalar(scalar(ty)?),
                    },
                    _ => return Err(at(format!("malformed property line {line:?}"))),
                };
                element.properties.push(property);
            }
            Some("end_header") => {
                let encoding =
                    encoding.ok_or_else(|| at("end_header before any format line".into()))?;
                return Ok(Header {
                    encoding,
                    elements,
                    lines: line_no,
                });
            }
            Some(other) => return Err(at(format!("unknown header keyword {other:?}"))),
        }
    }
}

/// Where the vertex element's wanted values are, by property index.
struct VertexLayout {
    position: [usize; 3],
    normal: Option<[usize; 3]>,
    uv: Option<[usize; 2]>,
}

impl VertexLayout {
    fn of(e: &Element) -> Result<VertexLayout, String> {
        let find = |name: &str| e.properties.iter().position(|p| p.name == name);
        let scalar = |i: usize| -> Result<usize, String> {
            match e.properties[i].kind {
                Kind::Scalar(_) => Ok(i),
                Kind::List { .. } => Err(format!(
                    "vertex property {:?} is a list, not a number",
                    e.properties[i].name
                )),
            }
        };
        let mut position = [0; 3];
        for (slot, name) in position.iter_mut().zip(["x", "y", "z"]) {
            let i = find(name).ok_or_else(|| format!("the vertex element has no {name:?}"))?;
            *slot = scalar(i)?;
        }
        let normal = match (find("nx"), find("ny"), find("nz")) {
            (Some(x), Some(y), Some(z)) => Some([scalar(x)?, scalar(y)?, scalar(z)?]),
            _ => None,
        };
        let uv = [
            ("u", "v"),
            ("s", "t"),
            ("texture_u", "texture_v"),
            ("texture_s", "texture_t"),
        ]
        .iter()
        .find_map(|(u, v)| Some((find(u)?, find(v)?)))
        .map(|(u, v)| Ok::<_, String>([scalar(u)?, scalar(v)?]))
        .transpose()?;
        Ok(VertexLayout {
            position,
            normal,
            uv,
        })
    }
}

/// The body reader: numbers in the file's encoding, with the position for errors.
struct Body<R> {
    r: R,
    encoding: Encoding,
    /// ASCII: the current line's words, and the line's number.
    words: std::vec::IntoIter<String>,
    line: usize,
    text: String,
}

impl<R: BufRead> Body<R> {
    /// Starts the next row (ASCII: reads its line; binary: nothing).
    fn row(&mut self) -> Result<(), String> {
        if self.encoding != Encoding::Ascii {
            return Ok(());
        }
        loop {
            self.text.clear();
            let n = (&mut self.r)
                .take(1 << 20)
                .read_line(&mut self.text)
                .map_err(|e| format!("line {}: cannot read: {e}", self.line + 1))?;
            self.line += 1;
            if n == 0 {
                return Err("the file ends early".into());
            }
            let words: Vec<String> = self.text.split_whitespace().map(str::to_owned).collect();
            // Blank lines carry no row.
            if !words.is_empty() {
                self.words = words.into_iter();
                return Ok(());
            }
        }
    }

    /// Ends a row (ASCII: refuses values left on its line).
    fn end_row(&mut self) -> Result<(), String> {
        if self.encoding == Encoding::Ascii && self.words.len() > 0 {
            return Err(format!(
                "line {}: {} values more than the header's properties",
                self.line,
                self.words.len()
            ));
        }
        Ok(())
    }

    fn value(&mut self, s: Scalar) -> Result<f64, String> {
        if self.encoding == Encoding::Ascii {
            let word = self.words.next().ok_or_else(|| {
                format!(
                    "line {}: fewer values than the header's properties",
                    self.line
                )
            })?;
            let v: f64 = word
                .parse()
                .map_err(|_| format!("line {}: {word:?} is not a number", self.line))?;
            if s.is_integer() && v.fract() != 0.0 {
                return Err(format!(
                    "line {}: {word:?} is not an integer, as its property's type says",
                    self.line
                ));
            }
            return Ok(v);
        }
        let mut b = [0u8; 8];
        let b = &mut b[..s.size()];
        self.r.read_exact(b).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => "the file ends early".to_owned(),
            _ => format!("cannot read: {e}"),
        })?;
        Ok(s.decode(b, self.encoding))
    }

    /// Reads a whole property, returning its value (a list: its length, the items read past).
    fn skip(&mut self, p: &Property) -> Result<(), String> {
        match p.kind {
            Kind::Scalar(s) => self.value(s).map(|_| ()),
            Kind::List { count, item } => {
                let n = self.value(count)?;
                if n < 0.0 {
                    return Err(format!("a list of {n} items"));
                }
                for _ in 0..n as u64 {
                    self.value(item)?;
                }
                Ok(())
            }
        }
    }
}

/// Reads the PLY file at `path`: its vertices first, then `each_triangle` for every
/// triangle of every face (vertex indices into the returned vertices' arrays, checked).
pub fn read(
    path: &Path,
    mut each_triangle: impl FnMut(&Vertices, [u32; 3]) -> Result<(), PreprocessError>,
) -> Result<(Vertices, PlyCounts), PreprocessError> {
    let fail = |m: String| PreprocessError::new(path, m);
    let file = std::fs::File::open(path).map_err(|e| fail(format!("cannot read model: {e}")))?;
    let mut file = BufReader::new(file);
    let gzipped = file
        .fill_buf()
        .map_err(|e| fail(format!("cannot read model: {e}")))?
        .starts_with(&[0x1f, 0x8b]);
    let r: Box<dyn BufRead> = if gzipped {
        Box::new(BufReader::new(flate2::bufread::MultiGzDecoder::new(file)))
    } else {
        Box::new(file)
    };
    read_from(r, &mut each_triangle).map_err(|e| match e {
        ReadError::Parse(m) if gzipped => fail(format!("(gzip) {m}")),
        ReadError::Parse(m) => fail(m),
        ReadError::Emit(e) => e,
    })
}

/// Why [`read_from`] stopped: the file (a message for [`read`] to put the file's name on),
/// or the triangle callback.
enum ReadError {
    Parse(String),
    Emit(PreprocessError),
}

impl From<String> for ReadError {
    fn from(m: String) -> ReadError {
        ReadError::Parse(m)
    }
}

impl From<&str> for ReadError {
    fn from(m: &str) -> ReadError {
        ReadError::Parse(m.to_owned())
    }
}

/// What [`read`] hands each triangle to.
type TriangleSink<'a> = dyn FnMut(&Vertices, [u32; 3]) -> Result<(), PreprocessError> + 'a;

/// [`read`] over any reader.
fn read_from(
    mut r: impl BufRead,
    each_triangle: &mut TriangleSink<'_>,
) -> Result<(Vertices, PlyCounts), ReadError> {
    let header = read_header(&mut r)?;
    let vertex = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or("the header has no vertex element")?;
    let face = header
        .elements
        .iter()
        .position(|e| e.name == "face")
        .ok_or("the header has no face element")?;
    if face < vertex {
        return Err("the face element comes before the vertex element".into());
    }
    let layout = VertexLayout::of(&header.elements[vertex])?;
    if header.elements[vertex].count > MAX_VERTICES {
        return Err(format!(
            "{} vertices; faces index at most {MAX_VERTICES}",
            header.elements[vertex].count
        )
        .into());
    }
    let face_list = {
        let e = &header.elements[face];
        let i = e
            .properties
            .iter()
            .position(|p| p.name == "vertex_indices" || p.name == "vertex_index")
            .ok_or("the face element has no vertex_indices list")?;
        match e.properties[i].kind {
            Kind::List { item, .. } if item.is_integer() => i,
            _ => return Err("the face element's vertex_indices is not a list of integers".into()),
        }
    };
    let mut body = Body {
        r,
        encoding: header.encoding,
        words: Vec::new().into_iter(),
        line: header.lines,
        text: String::new(),
    };
    let mut vertices = Vertices::default();
    let mut counts = PlyCounts::default();
    for (k, e) in header.elements.iter().enumerate() {
        if k > face {
            break;
        }
        let at = |row: u64, m: String| format!("{} {row} of {}: {m}", e.name, e.count);
        if k == vertex {
            let reserve = e.count.min(RESERVE_ROWS) as usize;
            vertices.positions.reserve(reserve);
            let mut normals = layout.normal.map(|_| Vec::with_capacity(reserve));
            let mut uvs = layout.uv.map(|_| Vec::with_capacity(reserve));
            let mut row = vec![0f64; e.properties.len()];
            // Binary rows of scalars only have one size: read whole, decoded in place.
            let fixed: Option<Vec<(usize, Scalar)>> = (body.encoding != Encoding::Ascii)
                .then(|| {
                    let mut offset = 0;
                    e.properties
                        .iter()
                        .map(|p| match p.kind {
                            Kind::Scalar(s) => {
                                offset += s.size();
                                Some((offset - s.size(), s))
                            }
                            Kind::List { .. } => None,
                        })
                        .collect()
                })
                .flatten();
            let row_bytes = fixed
                .as_ref()
                .map_or(0, |f| f.iter().map(|(_, s)| s.size()).sum());
            let mut bytes = vec![0u8; row_bytes];
            for v in 0..e.count {
                if let Some(fixed) = &fixed {
                    body.r.read_exact(&mut bytes).map_err(|e| {
                        at(
                            v,
                            match e.kind() {
                                std::io::ErrorKind::UnexpectedEof => "the file ends early".into(),
                                _ => format!("cannot read: {e}"),
                            },
                        )
                    })?;
                    for (slot, (offset, s)) in row.iter_mut().zip(fixed) {
                        *slot = s.decode(&bytes[*offset..offset + s.size()], body.encoding);
                    }
                } else {
                    body.row().map_err(|m| at(v, m))?;
                    for (slot, p) in row.iter_mut().zip(&e.properties) {
                        *slot = match p.kind {
                            Kind::Scalar(s) => body.value(s).map_err(|m| at(v, m))?,
                            Kind::List { .. } => body.skip(p).map(|_| 0.0).map_err(|m| at(v, m))?,
                        };
                    }
                    body.end_row().map_err(|m| at(v, m))?;
                }
                let p = Vec3::from(layout.position.map(|i| row[i] as f32));
                if !p.is_finite() {
                    return Err(at(v, format!("position {p} is not finite")).into());
                }
                vertices.positions.push(p);
                if let (Some(n), Some(i)) = (&mut normals, layout.normal) {
                    n.push(Vec3::from(i.map(|i| row[i] as f32)));
                }
                if let (Some(uv), Some(i)) = (&mut uvs, layout.uv) {
                    uv.push(i.map(|i| row[i] as f32));
                }
            }
            vertices.normals = normals;
            vertices.uvs = uvs;
        } else if k == face {
            let n = vertices.positions.len() as u64;
            let mut polygon: Vec<u32> = Vec::new();
            for f in 0..e.count {
                body.row().map_err(|m| at(f, m))?;
                for (i, p) in e.properties.iter().enumerate() {
                    let (Kind::List { count, item }, true) = (&p.kind, i == face_list) else {
                        body.skip(p).map_err(|m| at(f, m))?;
                        continue;
                    };
                    let len = body.value(*count).map_err(|m| at(f, m))?;
                    if !(0.0..=MAX_FACE_VERTICES as f64).contains(&len) {
                        return Err(at(
                            f,
                            format!("a face of {len} vertices (at most {MAX_FACE_VERTICES})"),
                        )
                        .into());
                    }
                    polygon.clear();
                    for _ in 0..len as u64 {
                        let index = body.value(*item).map_err(|m| at(f, m))?;
                        if !(0.0..n as f64).contains(&index) {
                            return Err(at(
                                f,
                                format!("refers to vertex {index}, but there are {n} vertices"),
                            )
                            .into());
                        }
                        polygon.push(index as u32);
                    }
                }
                body.end_row().map_err(|m| at(f, m))?;
                counts.faces += 1;
                if polygon.len() < 3 {
                    counts.short_faces += 1;
                    continue;
                }
                if polygon.len() == 3 {
                    each_triangle(&vertices, [polygon[0], polygon[1], polygon[2]])
                        .map_err(ReadError::Emit)?;
                    counts.triangles += 1;
                    continue;
                }
                let corners: Vec<Vec3> = polygon
                    .iter()
                    .map(|&i| vertices.positions[i as usize])
                    .collect();
                for t in crate::polygon::triangulate(&corners).map_err(|m| at(f, m))? {
                    each_triangle(&vertices, t.map(|k| polygon[k as usize]))
                        .map_err(ReadError::Emit)?;
                    counts.triangles += 1;
                }
            }
        } else if !e.properties.is_empty() {
            // (Rows of no properties hold nothing to read past, however many.)
            for row in 0..e.count {
                body.row().map_err(|m| at(row, m))?;
                for p in &e.properties {
                    body.skip(p).map_err(|m| at(row, m))?;
                }
                body.end_row().map_err(|m| at(row, m))?;
            }
        }
    }
    Ok((vertices, counts))
}

#[cfg(test)]
mod tests;
