//! The geometry chunk: one cell of the top-level partition, its triangles and a BVH over
//! them, in a flat layout that both the CPU kernels and a WGSL kernel can traverse.
//!
//! Payload layout (all little-endian, every record a whole number of 32-bit words):
//!
//! | section | count | record |
//! |---|---|---|
//! | [`GeomHeader`] | 1 | 96 bytes: magic, version, counts, cell bounds, BVH frame |
//! | [`BvhNode`] | `node_count` | 16 bytes: quantized box and link; node 0 is the root |
//! | vertices | `vertex_count` | 12 bytes: a position, `[f32; 3]` |
//! | [`TriGeom`] | `tri_count` | 8 bytes: three 21-bit vertex indices |
//! | [`MaterialRun`] | `material_run_count` | 8 bytes: a first triangle and its material |
//! | attribute index | `attr_index_count` | 4 bytes: a triangle's [`TriAttr`], or [`NO_ATTR`] |
//! | [`TriAttr`] | `attr_count` | 68 bytes: vertex normals and texture coordinates |
//!
//! Which attribute record a triangle has depends on the chunk: none when `attr_count` is 0;
//! record `t` for triangle `t` when every triangle has one (`attr_count == tri_count`, no
//! index); else the index, one entry per triangle (`attr_index_count == tri_count`). Most
//! chunks are of the first two kinds, so their triangles carry no index.
//!
//! A leaf node (`prim_count > 0`) covers triangles `first .. first + prim_count`; an inner
//! node's children are nodes `first` and `first + 1`. A triangle referenced by several cells
//! is stored in each, with its vertices. Triangles index a vertex table instead of carrying
//! their corners (8 + about 6 bytes per triangle of a mesh instead of 48): chunk bytes are
//! what an out-of-core render reads again and again, so they are kept small. The three
//! indices are packed in 21 bits each (a chunk holds at most [`MAX_VERTICES`] vertices), and
//! a triangle's material is not stored with it: triangles in BVH order come in long runs of
//! one material (one mesh's leaves are neighbours), so the chunk lists where each run starts,
//! and only a hit looks its material up. The edges the
//! intersection test needs are computed on the fly, `p1 - p0` and `p2 - p0`, the same f32
//! operations the format stored before, so hits are bit-identical. What depends only on the
//! material (the light-sampling pdf of an emitter) lives in the scene's material table, not
//! in every triangle.
//!
//! Node boxes are quantized to 16 bits per bound in the chunk's [`BvhFrame`] (the root's box
//! divided into 65535 steps per axis), rounded outwards with a step to spare, so a quantized
//! box always contains the exact one: traversal may open a few more nodes, but the triangles
//! it tests are exact, so it finds the same closest hits (a tie between triangles at the same
//! distance may go the other way, by visiting order). That halves the nodes, the largest section
//! after the triangles (32 to 16 bytes).
//!
//! A chunk of at most [`SMALL_CHUNK_TRIANGLES`] triangles is searched without its BVH, by a
//! [`SmallChunkTable`] built once per kernel ([`CheckedChunks::view`]): in such a chunk a ray
//! meets most nodes anyway, and eight triangles tested at once cost less than the walk. The
//! table holds each triangle as its [`PlaneSpace`] map, whose test is cheaper than
//! Möller-Trumbore and agrees with it to rounding (a ray on an edge may fall either way). In
//! larger chunks, built with leaves of up to eight triangles, the BVH search tests a leaf's
//! triangles in the same eight lanes and, where AVX2 is enabled at build time, an inner
//! node's two children in one vector; each gives the scalar tests' exact numbers.

use crate::items::Ray;
use crate::wide::WideBvh;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use std::mem::{size_of, size_of_val, MaybeUninit};

/// `GeomHeader::magic`.
pub const GEOM_MAGIC: u32 = u32::from_le_bytes(*b"GEOM");
/// `GeomHeader::version`.
pub const GEOM_VERSION: u32 = 6;
/// Deepest BVH (root = depth 0) a chunk may hold; preprocess guarantees it and traversal's
/// fixed-size stack relies on it.
pub const MAX_BVH_DEPTH: usize = 126;
/// The most triangles a BVH leaf may hold (the width of [`BvhNode`]'s count field).
pub const MAX_LEAF_TRIANGLES: u32 = 15;
/// The largest triangle or node index a [`BvhNode`] link can hold.
pub const MAX_LINK_INDEX: u32 = (1 << 28) - 1;
/// The most vertices a chunk may hold: [`TriGeom`] packs each index in 21 bits.
pub const MAX_VERTICES: usize = 1 << VERTEX_INDEX_BITS;
const VERTEX_INDEX_BITS: u32 = 21;
const VERTEX_INDEX_MASK: u32 = (1 << VERTEX_INDEX_BITS) - 1;
/// Quantization steps per axis of a [`BvhFrame`].
const STEPS: u16 = u16::MAX;
/// An attribute index entry of a triangle without attributes.
pub const NO_ATTR: u32 = u32::MAX;
/// `TriAttr::flags`: the normals are valid.
pub const ATTR_NORMALS: u32 = 1;
/// `TriAttr::flags`: the texture coordinates are valid.
pub const ATTR_UV: u32 = 2;

/// Header of a geometry chunk payload.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GeomHeader {
    /// [`GEOM_MAGIC`].
    pub magic: u32,
    /// [`GEOM_VERSION`].
    pub version: u32,
    /// Triangles.
    pub tri_count: u32,
    /// Attribute records.
    pub attr_count: u32,
    /// BVH nodes.
    pub node_count: u32,
    /// Vertices.
    pub vertex_count: u32,
    /// Entries of the attribute index: 0, or `tri_count` when only some triangles have
    /// attributes.
    pub attr_index_count: u32,
    /// [`MaterialRun`] records: at least 1 when there are triangles.
    pub material_run_count: u32,
    /// The cell's lower corner.
    pub cell_min: [f32; 3],
    /// Reserved, zero.
    pub reserved2: u32,
    /// The cell's upper corner.
    pub cell_max: [f32; 3],
    /// Reserved, zero.
    pub reserved3: u32,
    /// The BVH frame's origin ([`BvhFrame::origin`]).
    pub bvh_origin: [f32; 3],
    /// Reserved, zero.
    pub reserved4: u32,
    /// The BVH frame's step per axis ([`BvhFrame::scale`]).
    pub bvh_scale: [f32; 3],
    /// Reserved, zero.
    pub reserved5: u32,
}

/// A BVH2 node: its box in steps of the chunk's [`BvhFrame`], and a link.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BvhNode {
    /// Lower corner, quantized (rounded down).
    pub qmin: [u16; 3],
    /// Upper corner, quantized (rounded up).
    pub qmax: [u16; 3],
    /// `first << 4 | prim_count`: `prim_count` is 0 for an inner node, else the number of
    /// triangles in the leaf; `first` is the first child (inner) or first triangle (leaf).
    pub link: u32,
}

impl BvhNode {
    /// A node with box `(qmin, qmax)`; `first` at most [`MAX_LINK_INDEX`] and `prim_count` at
    /// most [`MAX_LEAF_TRIANGLES`].
    pub fn new(qmin: [u16; 3], qmax: [u16; 3], first: u32, prim_count: u32) -> BvhNode {
        assert!(first <= MAX_LINK_INDEX && prim_count <= MAX_LEAF_TRIANGLES);
        BvhNode {
            qmin,
            qmax,
            link: first << 4 | prim_count,
        }
    }

    /// 0 for an inner node, else the number of triangles in the leaf.
    #[inline(always)]
    pub fn prim_count(&self) -> u32 {
        self.link & MAX_LEAF_TRIANGLES
    }

    /// First child (inner node) or first triangle (leaf).
    #[inline(always)]
    pub fn first(&self) -> u32 {
        self.link >> 4
    }

    /// A leaf's triangles: the first and how many.
    #[inline(always)]
    pub fn triangles(&self) -> (u32, u32) {
        (self.first(), self.prim_count())
    }
}

/// The grid a chunk's node boxes are quantized to: bound `q` on an axis stands for
/// `origin + q * scale` on it, `q` in `0..=65535`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BvhFrame {
    /// The root box's lower corner.
    pub origin: Vec3,
    /// One step per axis; 0 on an axis where the root box is flat.
    pub scale: Vec3,
}

impl BvhFrame {
    /// The frame of root box `(min, max)`: its last step reaches at least `max`, whether
    /// `origin + q * scale` is rounded once (a fused multiply-add) or twice.
    pub fn around(min: Vec3, max: Vec3) -> BvhFrame {
        let mut scale = [0.0f32; 3];
        for a in 0..3 {
            let (lo, hi) = (min[a], max[a]);
            if hi > lo {
                let mut s = ((f64::from(hi) - f64::from(lo)) / f64::from(STEPS)) as f32;
                while !(lo + f32::from(STEPS) * s >= hi && exact(lo, STEPS, s) >= f64::from(hi)) {
                    s = s.next_up();
                }
                scale[a] = s;
            }
        }
        BvhFrame {
            origin: min,
            scale: Vec3::from(scale),
        }
    }

    /// The frame a chunk's header holds.
    pub fn of(header: &GeomHeader) -> BvhFrame {
        BvhFrame {
            origin: Vec3::from(header.bvh_origin),
            scale: Vec3::from(header.bvh_scale),
        }
    }

    /// Box `(min, max)`, which must lie inside the root box, in steps: rounded outwards one
    /// step more than needed, then checked, so that dequantizing gives a box containing it
    /// however the multiply-add is rounded.
    pub fn quantize(&self, min: Vec3, max: Vec3) -> ([u16; 3], [u16; 3]) {
        let (mut qmin, mut qmax) = ([0u16; 3], [0u16; 3]);
        for a in 0..3 {
            let (o, s) = (self.origin[a], self.scale[a]);
            if s == 0.0 {
                continue;
            }
            let steps = |v: f32| (f64::from(v) - f64::from(o)) / f64::from(s);
            let mut lo = (steps(min[a]).floor() - 1.0).clamp(0.0, f64::from(STEPS)) as u16;
            // Step 0 is the origin, at or below every box in the frame.
            while lo > 0
                && !(o + f32::from(lo) * s <= min[a] && exact(o, lo, s) <= f64::from(min[a]))
            {
                lo -= 1;
            }
            let mut hi = (steps(max[a]).ceil() + 1.0).clamp(0.0, f64::from(STEPS)) as u16;
            // The last step reaches the root box's upper corner (`around`).
            while hi < STEPS
                && !(o + f32::from(hi) * s >= max[a] && exact(o, hi, s) >= f64::from(max[a]))
            {
                hi += 1;
            }
            (qmin[a], qmax[a]) = (lo, hi);
        }
        (qmin, qmax)
    }

    /// Node `n`'s box in space.
    pub fn dequantize(&self, n: &BvhNode) -> (Vec3, Vec3) {
        let at = |q: [u16; 3]| {
            Vec3::from(std::array::from_fn::<f32, 3, _>(|a| {
                self.origin[a] + f32::from(q[a]) * self.scale[a]
            }))
        };
        (at(n.qmin), at(n.qmax))
    }
}

/// `origin + q * scale` without rounding to f32 (the product of two f32 is exact in f64).
fn exact(origin: f32, q: u16, scale: f32) -> f64 {
    f64::from(origin) + f64::from(q) * f64::from(scale)
}

/// A triangle: its corners as indices into the chunk's vertices (counter-clockwise side is
/// the front), 21 bits each, `v0 | v1 << 21` in the first word and `v1 >> 11 | v2 << 10` in
/// the second (its top bit zero). Its material is [`GeometryChunk::material`], its attributes
/// [`GeometryChunk::attr`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TriGeom {
    /// The packed indices.
    pub packed: [u32; 2],
}

impl TriGeom {
    /// The triangle of corners `v`, each below [`MAX_VERTICES`].
    pub fn new(v: [u32; 3]) -> TriGeom {
        assert!(v.iter().all(|&i| (i as usize) < MAX_VERTICES));
        TriGeom {
            packed: [v[0] | v[1] << 21, v[1] >> 11 | v[2] << 10],
        }
    }

    /// Vertex indices of corners 0, 1, 2.
    #[inline(always)]
    pub fn v(&self) -> [u32; 3] {
        let [a, b] = self.packed;
        [a & VERTEX_INDEX_MASK, a >> 21 | (b & 0x3ff) << 11, b >> 10]
    }
}

/// Triangles `first ..` up to the next run's `first` have material `material`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct MaterialRun {
    /// The run's first triangle.
    pub first: u32,
    /// Material index.
    pub material: u32,
}

/// The runs of `materials`, triangle by triangle.
pub fn material_runs(materials: impl IntoIterator<Item = u32>) -> Vec<MaterialRun> {
    let mut runs: Vec<MaterialRun> = Vec::new();
    for (t, m) in materials.into_iter().enumerate() {
        if runs.last().is_none_or(|r| r.material != m) {
            runs.push(MaterialRun {
                first: t as u32,
                material: m,
            });
        }
    }
    runs
}

/// A triangle's corner 0 and its two edges, as the intersection test uses them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corners {
    /// Corner 0.
    pub p0: Vec3,
    /// Corner 1 minus corner 0.
    pub e1: Vec3,
    /// Corner 2 minus corner 0.
    pub e2: Vec3,
}

/// Per-vertex attributes of a triangle.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TriAttr {
    /// Vertex normals (valid with [`ATTR_NORMALS`]).
    pub n: [[f32; 3]; 3],
    /// Texture coordinates (valid with [`ATTR_UV`]).
    pub uv: [[f32; 2]; 3],
    /// [`ATTR_NORMALS`] | [`ATTR_UV`].
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// A geometry chunk payload, checked and viewed in place.
#[derive(Clone, Copy, Debug)]
pub struct GeometryChunk<'a> {
    /// The header.
    pub header: &'a GeomHeader,
    /// BVH nodes.
    pub nodes: &'a [BvhNode],
    /// Vertex positions.
    pub vertices: &'a [[f32; 3]],
    /// Triangles.
    pub tris: &'a [TriGeom],
    /// Where each material's run of triangles starts, ascending from triangle 0.
    pub material_runs: &'a [MaterialRun],
    /// Each triangle's attribute record, when only some have one; else empty.
    pub attr_index: &'a [u32],
    /// Attributes.
    pub attrs: &'a [TriAttr],
    /// The chunk's triangles as a [`SmallChunkTable`], searched instead of the BVH; only for
    /// chunks of at most [`SMALL_CHUNK_TRIANGLES`] ([`GeometryChunk::with_table`]).
    pub table: Option<&'a SmallChunkTable>,
    /// The chunk's eight-wide BVH, searched instead of the binary one when there is no
    /// table; only in scenes of one geometry chunk ([`GeometryChunk::with_wide`]).
    pub wide: Option<&'a WideBvh>,
}

/// Serializes a chunk payload from its parts (the header's counts must match them).
pub fn encode(
    header: &GeomHeader,
    nodes: &[BvhNode],
    vertices: &[[f32; 3]],
    tris: &[TriGeom],
    material_runs: &[MaterialRun],
    attr_index: &[u32],
    attrs: &[TriAttr],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(
        size_of::<GeomHeader>()
            + size_of_val(nodes)
            + size_of_val(vertices)
            + size_of_val(tris)
            + size_of_val(material_runs)
            + size_of_val(attr_index)
            + size_of_val(attrs),
    );
    out.extend_from_slice(bytemuck::bytes_of(header));
    out.extend_from_slice(bytemuck::cast_slice(nodes));
    out.extend_from_slice(bytemuck::cast_slice(vertices));
    out.extend_from_slice(bytemuck::cast_slice(tris));
    out.extend_from_slice(bytemuck::cast_slice(material_runs));
    out.extend_from_slice(bytemuck::cast_slice(attr_index));
    out.extend_from_slice(bytemuck::cast_slice(attrs));
    out
}

fn section<'a, T: Pod>(
    bytes: &'a [u8],
    offset: &mut usize,
    count: usize,
    what: &str,
) -> Result<&'a [T], String> {
    let len = count
        .checked_mul(std::mem::size_of::<T>())
        .ok_or_else(|| format!("{what} count overflows"))?;
    let part = bytes
        .get(*offset..*offset + len)
        .ok_or_else(|| format!("geometry chunk too short for {count} {what}"))?;
    *offset += len;
    bytemuck::try_cast_slice(part).map_err(|e| format!("geometry chunk {what}: {e}"))
}

/// Whether every node's link is in range: an inner node's children are a pair after it
/// (so traversal always moves forward and ends), a leaf's triangles lie inside `tri_count`.
/// Every chunk a kernel meets is checked once, so out of core this runs over gigabytes:
/// written without early exits or branches, in `u32`, so that it vectorizes.
fn links_in_range(nodes: &[BvhNode], tri_count: usize) -> bool {
    let (Ok(len), Ok(tris)) = (u32::try_from(nodes.len()), u32::try_from(tri_count)) else {
        return false;
    };
    (0..len)
        .zip(nodes)
        .fold(true, |ok, (i, n)| ok & link_in_range(i, n, len, tris))
}

/// Node `i`'s link, of `len` nodes over `tris` triangles, as [`links_in_range`] checks it.
#[inline(always)]
fn link_in_range(i: u32, n: &BvhNode, len: u32, tris: u32) -> bool {
    // `first` < 2^28 and `prims` < 16, so neither sum overflows.
    let (first, prims) = (n.first(), n.prim_count());
    let inner = (first > i) & (first + 1 < len);
    let leaf = first + prims <= tris;
    if prims == 0 {
        inner
    } else {
        leaf
    }
}

/// Whether every triangle's vertex indices are below `vertex_count`, and every attribute
/// index [`NO_ATTR`] or below `attr_count`; one pass each, vectorizable like
/// [`links_in_range`].
fn indices_in_range(
    tris: &[TriGeom],
    vertex_count: usize,
    attr_index: &[u32],
    attr_count: usize,
) -> bool {
    let (Ok(verts), Ok(attrs)) = (u32::try_from(vertex_count), u32::try_from(attr_count)) else {
        return tris.is_empty();
    };
    let mut highest = 0u32;
    for t in tris {
        let [a, b, c] = t.v();
        highest = highest.max(a).max(b).max(c);
    }
    let mut bad_attr = false;
    for &a in attr_index {
        bad_attr |= (a != NO_ATTR) & (a >= attrs);
    }
    (tris.is_empty() || highest < verts) && !bad_attr
}

impl<'a> GeometryChunk<'a> {
    /// Views a payload, checking magic, version, sizes and index ranges.
    pub fn parse(payload: &'a [u8]) -> Result<Self, String> {
        let (chunk, at) = Self::sections(payload)?;
        let GeometryChunk {
            header,
            nodes,
            vertices,
            tris,
            material_runs,
            attr_index,
            attrs,
            table: _,
            wide: _,
        } = chunk;
        if at != payload.len() {
            return Err(format!(
                "geometry chunk has {} trailing bytes",
                payload.len() - at
            ));
        }
        if nodes.is_empty() != tris.is_empty() {
            return Err(
                "geometry chunk has triangles but no BVH, or a BVH but no triangles".into(),
            );
        }
        if vertices.len() > MAX_VERTICES {
            return Err(format!(
                "geometry chunk has {} vertices (at most {MAX_VERTICES})",
                vertices.len()
            ));
        }
        let runs_ascend = material_runs.windows(2).all(|w| w[0].first < w[1].first);
        let runs_cover = match (material_runs.first(), material_runs.last()) {
            (Some(first), Some(last)) => first.first == 0 && (last.first as usize) < tris.len(),
            _ => tris.is_empty(),
        };
        if !(runs_ascend && runs_cover) {
            return Err(format!(
                "geometry chunk of {} triangles has material runs that do not start at \
                 triangle 0 and ascend within the triangles",
                tris.len()
            ));
        }
        let (t, i, a) = (tris.len(), attr_index.len(), attrs.len());
        if !(i == t || (i == 0 && (a == 0 || a == t))) {
            return Err(format!(
                "geometry chunk of {t} triangles has {i} attribute index entries and {a} \
                 attribute records (the index has one entry per triangle, or without it there \
                 is one record per triangle or none)"
            ));
        }
        let frame = [header.bvh_origin, header.bvh_scale].concat();
        if frame.iter().any(|v| !v.is_finite()) || header.bvh_scale.iter().any(|&s| s < 0.0) {
            return Err(format!(
                "geometry chunk BVH frame {frame:?} is not finite and positive"
            ));
        }
        // The fast checks below answer only yes or no; the loops after them find the
        // culprit for the message.
        if !links_in_range(nodes, tris.len()) {
            // Counts fit in u32 (the header's fields are u32), so the fast check's
            // arithmetic names the same node.
            let (len, tri_count) = (nodes.len() as u32, tris.len() as u32);
            if let Some(i) = (0..len)
                .zip(nodes)
                .position(|(i, n)| !link_in_range(i, n, len, tri_count))
            {
                return Err(format!("geometry chunk BVH node {i} points out of range"));
            }
        }
        if !indices_in_range(tris, vertices.len(), attr_index, attrs.len()) {
            if let Some(a) = attr_index
                .iter()
                .find(|&&a| a != NO_ATTR && a as usize >= attrs.len())
            {
                return Err(format!(
                    "geometry chunk triangle attribute index {a} out of range"
                ));
            }
            if let Some(i) = tris
                .iter()
                .flat_map(|t| t.v())
                .find(|&i| i as usize >= vertices.len())
            {
                return Err(format!(
                    "geometry chunk triangle vertex index {i} out of range ({} vertices)",
                    vertices.len()
                ));
            }
        }
        Ok(chunk)
    }

    /// Views a payload checking only its header and section sizes, not the BVH's indices:
    /// for callers that must not touch every page up front (a bad index is then a bounds
    /// panic, never undefined behaviour).
    pub fn parse_lazy(payload: &'a [u8]) -> Result<Self, String> {
        Self::sections(payload).map(|(chunk, _)| chunk)
    }

    /// The header (magic and version checked) and the sections it sizes, with the offset
    /// where the last one ends.
    fn sections(payload: &'a [u8]) -> Result<(Self, usize), String> {
        let mut at = 0;
        let header: &GeomHeader = &section::<GeomHeader>(payload, &mut at, 1, "header")?[0];
        if header.magic != GEOM_MAGIC || header.version != GEOM_VERSION {
            return Err(format!(
                "not a geometry chunk of version {GEOM_VERSION} (magic {:08x}, version {})",
                header.magic, header.version
            ));
        }
        let nodes = section::<BvhNode>(payload, &mut at, header.node_count as usize, "BVH nodes")?;
        let vertices =
            section::<[f32; 3]>(payload, &mut at, header.vertex_count as usize, "vertices")?;
        let tris = section::<TriGeom>(payload, &mut at, header.tri_count as usize, "triangles")?;
        let material_runs = section::<MaterialRun>(
            payload,
            &mut at,
            header.material_run_count as usize,
            "material runs",
        )?;
        let attr_index = section::<u32>(
            payload,
            &mut at,
            header.attr_index_count as usize,
            "attribute index entries",
        )?;
        let attrs = section::<TriAttr>(payload, &mut at, header.attr_count as usize, "attributes")?;
        let chunk = GeometryChunk {
            header,
            nodes,
            vertices,
            tris,
            material_runs,
            attr_index,
            attrs,
            table: None,
            wide: None,
        };
        Ok((chunk, at))
    }

    /// Triangle `tri`'s attributes, if it has any (see the module docs for where they are).
    #[inline]
    pub fn attr(&self, tri: u32) -> Option<&TriAttr> {
        if self.attr_index.is_empty() {
            self.attrs.get(tri as usize)
        } else {
            self.attrs.get(*self.attr_index.get(tri as usize)? as usize)
        }
    }

    /// Triangle `tri`'s material: that of the last run starting at or before it.
    #[inline]
    pub fn material(&self, tri: u32) -> u32 {
        self.material_span(tri).2
    }

    /// The run of triangles that holds `tri`: its first triangle, the first triangle after
    /// it (`u32::MAX` after the last run), and their material. A caller with many triangles
    /// to look up, often of one run, checks the span before searching again.
    #[inline]
    pub fn material_span(&self, tri: u32) -> (u32, u32, u32) {
        let next = self.material_runs.partition_point(|r| r.first <= tri);
        let run = &self.material_runs[next.saturating_sub(1)];
        let end = self.material_runs.get(next).map_or(u32::MAX, |r| r.first);
        (run.first, end, run.material)
    }

    /// Triangle `tri`'s corner 0 and edges.
    #[inline(always)]
    pub fn corners(&self, tri: &TriGeom) -> Corners {
        let [v0, v1, v2] = tri.v();
        let p0 = Vec3::from(self.vertices[v0 as usize]);
        Corners {
            p0,
            e1: Vec3::from(self.vertices[v1 as usize]) - p0,
            e2: Vec3::from(self.vertices[v2 as usize]) - p0,
        }
    }

    /// Triangle `tri`'s corner 0 and edges for a hit record: from the wide BVH's stored
    /// corners where there is one (the search has just read them, while the triangle and
    /// its vertices may be out of cache), else from the vertices. The same numbers.
    #[inline(always)]
    pub fn hit_corners(&self, tri: u32) -> Corners {
        match self.wide.and_then(|w| w.corners(tri)) {
            Some(c) => *c,
            None => self.corners(&self.tris[tri as usize]),
        }
    }

    /// This view searching `table` (built from this chunk by [`SmallChunkTable::of`])
    /// instead of the BVH.
    pub fn with_table(self, table: Option<&'a SmallChunkTable>) -> GeometryChunk<'a> {
        GeometryChunk { table, ..self }
    }

    /// This view searching `wide` (built from this chunk by [`WideBvh::of`]) instead of the
    /// binary BVH, unless it has a table.
    pub fn with_wide(self, wide: Option<&'a WideBvh>) -> GeometryChunk<'a> {
        GeometryChunk { wide, ..self }
    }

    /// The frame the node boxes are quantized in.
    pub fn frame(&self) -> BvhFrame {
        BvhFrame::of(self.header)
    }

    /// The cell's bounds.
    pub fn cell(&self) -> (Vec3, Vec3) {
        (
            Vec3::from(self.header.cell_min),
            Vec3::from(self.header.cell_max),
        )
    }
}

/// Checks each chunk's structure once per kernel instance, then views it without checking.
///
/// The runtime verifies a chunk's bytes against its checksum on every read, so a chunk that
/// passed [`GeometryChunk::parse`] once is the same bytes when it comes back after eviction;
/// re-checking its whole BVH on every task would cost more than the task for small batches.
pub struct CheckedChunks {
    checked: Vec<std::sync::atomic::AtomicBool>,
    tables: Vec<std::sync::OnceLock<Option<SmallChunkTable>>>,
    /// Per chunk, its [`WideBvh`] once built; only when `wide`.
    wides: Vec<std::sync::OnceLock<Option<WideBvh>>>,
    wide: bool,
}

impl CheckedChunks {
    /// For a scene of `chunks` chunks; `one_geometry_chunk` when a single one of them is
    /// geometry (its views then search a [`WideBvh`]: see [`crate::wide`]).
    pub fn new(chunks: usize, one_geometry_chunk: bool) -> CheckedChunks {
        CheckedChunks {
            checked: (0..chunks)
                .map(|_| std::sync::atomic::AtomicBool::new(false))
                .collect(),
            tables: (0..chunks).map(|_| std::sync::OnceLock::new()).collect(),
            wides: (0..chunks).map(|_| std::sync::OnceLock::new()).collect(),
            wide: one_geometry_chunk,
        }
    }

    /// The view of chunk `id`'s payload, fully checked the first time; a small chunk's view
    /// searches its [`SmallChunkTable`], and in a scene of one geometry chunk a larger one's
    /// searches its [`WideBvh`], each built on first use.
    pub fn view<'a>(&'a self, id: u32, payload: &'a [u8]) -> Result<GeometryChunk<'a>, String> {
        use std::sync::atomic::Ordering::{Acquire, Release};
        let flag = self
            .checked
            .get(id as usize)
            .ok_or_else(|| format!("chunk {id} is out of range"))?;
        let chunk = if flag.load(Acquire) {
            GeometryChunk::parse_lazy(payload)?
        } else {
            let chunk = GeometryChunk::parse(payload).map_err(|e| format!("chunk {id}: {e}"))?;
            flag.store(true, Release);
            chunk
        };
        let table = self.tables[id as usize].get_or_init(|| SmallChunkTable::of(&chunk));
        let wide = match (self.wide, table) {
            (true, None) => self.wides[id as usize].get_or_init(|| WideBvh::of(&chunk)),
            _ => &None,
        };
        Ok(chunk.with_table(table.as_ref()).with_wide(wide.as_ref()))
    }
}

/// A ray's entry and exit distances through a box (`t0 > t1` when it misses). The one
/// definition of "where a ray is in a cell", used by every stage that walks chunks.
#[inline]
pub fn slab(min: Vec3, max: Vec3, org: Vec3, inv_dir: Vec3) -> (f32, f32) {
    let a = (min - org) * inv_dir;
    let b = (max - org) * inv_dir;
    let lo = a.min(b);
    let hi = a.max(b);
    // NaN from 0 * inf (origin on a slab plane, direction parallel) counts as unbounded.
    let t0 = lo.x.max(lo.y).max(lo.z);
    let t1 = hi.x.min(hi.y).min(hi.z);
    (t0, t1)
}

/// Ray-triangle distance by Möller-Trumbore, or `None`. Returns `(t, b1, b2)`.
#[inline]
pub fn intersect(c: &Corners, org: Vec3, dir: Vec3) -> Option<(f32, f32, f32)> {
    let (e1, e2) = (c.e1, c.e2);
    let p = dir.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = org - c.p0;
    let b1 = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&b1) {
        return None;
    }
    let q = s.cross(e1);
    let b2 = dir.dot(q) * inv;
    if b2 < 0.0 || b1 + b2 > 1.0 {
        return None;
    }
    Some((e2.dot(q) * inv, b1, b2))
}

/// Chunks of at most this many triangles are searched by [`SmallChunkTable`] rather than
/// through their BVH.
pub const SMALL_CHUNK_TRIANGLES: usize = 64;

/// Triangles searched together, one per SIMD lane (AVX2 holds eight `f32`).
const LANES: usize = 8;

/// One group of [`LANES`] triangles, structure of arrays: corner 0, edge 1 and edge 2, each
/// per axis.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(crate) struct TriangleLanes {
    p0: [[f32; LANES]; 3],
    e1: [[f32; LANES]; 3],
    e2: [[f32; LANES]; 3],
}

impl TriangleLanes {
    /// Puts triangle `c` in lane `l`.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn set(&mut self, l: usize, c: &Corners) {
        for a in 0..3 {
            self.p0[a][l] = c.p0[a];
            self.e1[a][l] = c.e1[a];
            self.e2[a][l] = c.e2[a];
        }
    }

    /// Every lane a degenerate triangle at the origin, never hit.
    const DEGENERATE: TriangleLanes = TriangleLanes {
        p0: [[0.0; LANES]; 3],
        e1: [[0.0; LANES]; 3],
        e2: [[0.0; LANES]; 3],
    };
}

/// One group of [`LANES`] triangles, structure of arrays: each triangle's [`PlaneSpace`]
/// rows, per row and column.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct PlaneLanes {
    /// `rows[r][c][lane]`: row `r` (b1, b2, plane), column `c` (x, y, z, offset).
    rows: [[[f32; LANES]; 4]; 3],
}

impl PlaneLanes {
    /// Every lane a degenerate triangle, never hit.
    const DEGENERATE: PlaneLanes = PlaneLanes {
        rows: [[[0.0; LANES]; 4]; 3],
    };
}

/// A triangle as the affine map that takes corner 0, corner 1, corner 2 and corner 0 plus
/// the normal to the origin and the three unit points (Baldwin and Weber, "Fast Ray-Triangle
/// Intersections by Coordinate Transformation", JCGT 2016, in its general twelve-number
/// form). Rows are `[x, y, z, offset]`: row 0 gives `b1`, row 1 `b2`, row 2 the signed
/// distance from the plane in units of the normal. A ray meets the plane where row 2 of its
/// point is zero, and the hit's barycentrics are rows 0 and 1 there: about half the
/// arithmetic of Möller-Trumbore per ray and triangle, and no corner or edge loads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneSpace {
    /// The map's rows.
    pub rows: [[f32; 4]; 3],
}

impl PlaneSpace {
    /// The map of `c`, computed in `f64` and rounded once; all zeros (never hit) for a
    /// triangle without area or one whose map does not fit in `f32`.
    pub fn of(c: &Corners) -> PlaneSpace {
        let v = |v: Vec3| [f64::from(v.x), f64::from(v.y), f64::from(v.z)];
        let (p0, e1, e2) = (v(c.p0), v(c.e1), v(c.e2));
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let n = cross(e1, e2);
        let area2 = dot(n, n);
        let degenerate = PlaneSpace {
            rows: [[0.0; 4]; 3],
        };
        if !(area2 > 0.0 && area2.is_finite()) {
            return degenerate;
        }
        // The inverse of the matrix with columns e1, e2, n: its rows are e2 x n, n x e1 and
        // n, each over the determinant n . n.
        let row = |r: [f64; 3]| {
            let r = r.map(|x| x / area2);
            [r[0], r[1], r[2], -dot(r, p0)].map(|x| x as f32)
        };
        let rows = [row(cross(e2, n)), row(cross(n, e1)), row(n)];
        if rows.iter().flatten().all(|x| x.is_finite()) {
            PlaneSpace { rows }
        } else {
            degenerate
        }
    }
}

/// `a * b + c`, fused where the build has FMA (see [`PlaneSpace`]'s search): every search of
/// a table, in lanes or one ray at a time, uses this one, so all give the same numbers.
#[inline(always)]
fn madd(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(target_feature = "fma")]
    {
        a.mul_add(b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        a * b + c
    }
}

/// Eight `[x, y, z, _]` vectors (one point or edge per lane) as `[x0..x7]`, `[y0..y7]`,
/// `[z0..z7]`: two 4x4 transposes in registers, for the leaf gathers.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[inline(always)]
fn axes_of_points(c: &[std::arch::x86_64::__m128; LANES]) -> [std::arch::x86_64::__m256; 3] {
    use std::arch::x86_64::*;
    // SAFETY: AVX2 is enabled at compile time (the cfg above); register operations only.
    unsafe {
        let transpose = |c: &[__m128]| {
            let (xy01, xy23) = (_mm_unpacklo_ps(c[0], c[1]), _mm_unpacklo_ps(c[2], c[3]));
            let (z01, z23) = (_mm_unpackhi_ps(c[0], c[1]), _mm_unpackhi_ps(c[2], c[3]));
            [
                _mm_movelh_ps(xy01, xy23),
                _mm_movehl_ps(xy23, xy01),
                _mm_movelh_ps(z01, z23),
            ]
        };
        let (lo, hi) = (transpose(&c[..4]), transpose(&c[4..]));
        [0, 1, 2].map(|a| _mm256_set_m128(hi[a], lo[a]))
    }
}

/// [`madd`] in AVX2 lanes.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[inline(always)]
unsafe fn madd8(
    a: std::arch::x86_64::__m256,
    b: std::arch::x86_64::__m256,
    c: std::arch::x86_64::__m256,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    #[cfg(target_feature = "fma")]
    {
        _mm256_fmadd_ps(a, b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        _mm256_add_ps(_mm256_mul_ps(a, b), c)
    }
}

/// Whether the triangle of `rows` is hit within `(0, t_max]`, and at what `(t, b1, b2)`.
/// Branch-free, so a loop over lanes vectorizes; the AVX2 search does these operations in
/// this order. A ray parallel to the plane gets an infinite or NaN distance, and misses.
#[inline(always)]
fn plane_space_test(
    rows: &[[f32; 4]; 3],
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> (bool, f32, f32, f32) {
    let [r0, r1, r2] = rows;
    let height = madd(org.z, r2[2], madd(org.y, r2[1], madd(org.x, r2[0], r2[3])));
    let climb = madd(dir.z, r2[2], madd(dir.y, r2[1], dir.x * r2[0]));
    let t = -height / climb;
    let p = [
        madd(t, dir.x, org.x),
        madd(t, dir.y, org.y),
        madd(t, dir.z, org.z),
    ];
    let b = |r: &[f32; 4]| madd(p[2], r[2], madd(p[1], r[1], madd(p[0], r[0], r[3])));
    let (b1, b2) = (b(r0), b(r1));
    let hit = (t > 0.0) & (t <= t_max) & (b1 >= 0.0) & (b2 >= 0.0) & (b1 + b2 <= 1.0);
    (hit, t, b1, b2)
}

/// A small chunk's triangles laid out to be tested all at once, eight at a time.
///
/// A ray meets most of a small chunk's BVH nodes anyway (in the Cornell box, a room seen from
/// inside, every ray starts within every wall's node), so testing each triangle without the
/// tree costs less than walking it. Each triangle is held as its [`PlaneSpace`] map, which
/// costs fewer operations per test than the BVH's Möller-Trumbore: distances and
/// barycentrics agree with the BVH's to rounding, not to the bit (a ray through an edge may
/// hit the triangle on one side in one and on the other in the other). Every search of the
/// table, eight rays at once or one, gives the same numbers, and the first triangle in chunk
/// order wins a tie. Lanes past the last triangle are degenerate and never hit.
pub struct SmallChunkTable {
    groups: Vec<PlaneLanes>,
    /// Triangles in the table; the lanes after them are padding.
    len: usize,
}

/// Up to [`RAY_LANES`] rays, each searched to its own `t_max`, as
/// [`GeometryChunk::closest_hits`] and [`GeometryChunk::any_hits`] take them (a scene of one
/// cell has no cell exit to stop at: [`crate::toplevel::Partition::is_one_cell`]), and how
/// many there are.
pub fn searches_to_t_max<'r>(
    rays: impl IntoIterator<Item = &'r Ray>,
) -> ([(Ray, f32); RAY_LANES], usize) {
    let mut search = [(Ray::default(), 0.0); RAY_LANES];
    let mut n = 0;
    for (ray, s) in rays.into_iter().zip(&mut search) {
        *s = (*ray, ray.t_max);
        n += 1;
    }
    (search, n)
}

/// Rays searched together by [`SmallChunkTable::closest_hits`] and
/// [`SmallChunkTable::any_hits`], one per SIMD lane.
pub const RAY_LANES: usize = LANES;

/// Up to [`RAY_LANES`] rays, structure of arrays, each with the end of its search. Lanes past
/// the rays given are never hit.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub struct RayLanes {
    org: [[f32; LANES]; 3],
    dir: [[f32; LANES]; 3],
    t_max: [f32; LANES],
    /// Lanes that hold a ray.
    live: [bool; LANES],
}

impl RayLanes {
    /// The rays `(origin, direction, t_max)` of `rays`, at most [`RAY_LANES`].
    pub fn of(rays: impl IntoIterator<Item = (Vec3, Vec3, f32)>) -> RayLanes {
        let mut lanes = RayLanes {
            org: [[0.0; LANES]; 3],
            dir: [[0.0; LANES]; 3],
            t_max: [-1.0; LANES],
            live: [false; LANES],
        };
        for (l, (org, dir, t_max)) in rays.into_iter().enumerate() {
            assert!(l < LANES, "at most {LANES} rays in one RayLanes");
            for a in 0..3 {
                lanes.org[a][l] = org[a];
                lanes.dir[a][l] = dir[a];
            }
            lanes.t_max[l] = t_max;
            lanes.live[l] = true;
        }
        lanes
    }
}

/// [`RayLanes`] in AVX2 registers.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
struct RayRegs {
    org: [std::arch::x86_64::__m256; 3],
    dir: [std::arch::x86_64::__m256; 3],
    t_max: std::arch::x86_64::__m256,
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
impl RayRegs {
    #[inline(always)]
    unsafe fn load(r: &RayLanes) -> RayRegs {
        use std::arch::x86_64::_mm256_load_ps;
        // SAFETY (caller: AVX2): `RayLanes` is 32-byte aligned, so is every lane array.
        let v = |a: &[f32; LANES]| unsafe { _mm256_load_ps(a.as_ptr()) };
        RayRegs {
            org: [v(&r.org[0]), v(&r.org[1]), v(&r.org[2])],
            dir: [v(&r.dir[0]), v(&r.dir[1]), v(&r.dir[2])],
            t_max: v(&r.t_max),
        }
    }
}

/// Per ray lane: whether the triangle of `rows` is hit within `(0, t_max]` of its lane's ray
/// (`t_max` given per lane), and at what `(t, b1, b2)`: [`plane_space_test`] with the
/// triangle fixed and the ray varying.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
#[inline(always)]
fn intersect_rays(
    rows: &[[f32; 4]; 3],
    rays: &RayLanes,
    t_max: &[f32; LANES],
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    lane_results(|l| {
        let org = Vec3::new(rays.org[0][l], rays.org[1][l], rays.org[2][l]);
        let dir = Vec3::new(rays.dir[0][l], rays.dir[1][l], rays.dir[2][l]);
        plane_space_test(rows, org, dir, t_max[l])
    })
}

/// Per lane: whether triangle lane `l` of `g` is hit within `(0, t_max]`, and at what
/// `(t, b1, b2)`: [`plane_space_test`] with the ray fixed and the triangle varying.
#[inline(always)]
fn plane_lanes(
    g: &PlaneLanes,
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    lane_results(|l| {
        let rows = std::array::from_fn(|r| std::array::from_fn(|c| g.rows[r][c][l]));
        plane_space_test(&rows, org, dir, t_max)
    })
}

/// Per lane: whether triangle lane `l` of `g` is hit within `(0, t_max]`, and at what
/// `(t, b1, b2)`. Branch-free over the lanes, so the compiler vectorizes it.
#[inline(always)]
fn intersect_lanes(
    g: &TriangleLanes,
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    lane_results(|l| {
        let e1 = Vec3::new(g.e1[0][l], g.e1[1][l], g.e1[2][l]);
        let e2 = Vec3::new(g.e2[0][l], g.e2[1][l], g.e2[2][l]);
        let p0 = Vec3::new(g.p0[0][l], g.p0[1][l], g.p0[2][l]);
        intersect_branchless(p0, e1, e2, org, dir, t_max)
    })
}

/// `test(l)`'s hit, distance and barycentrics for every lane `l`, as lane arrays: the loop
/// each per-lane search shares, which the compiler vectorizes.
#[inline(always)]
fn lane_results(
    test: impl Fn(usize) -> (bool, f32, f32, f32),
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    let (mut hit, mut t, mut b1, mut b2) =
        ([false; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        (hit[l], t[l], b1[l], b2[l]) = test(l);
    }
    (hit, t, b1, b2)
}

/// [`intersect`] without branches, for one lane of a vectorized loop: whether the triangle
/// is hit within `(0, t_max]`, and `(t, b1, b2)`. The same float operations, and the same
/// outcome for NaN (a NaN `det` fails there at `u`, here at once).
#[inline(always)]
fn intersect_branchless(
    p0: Vec3,
    e1: Vec3,
    e2: Vec3,
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> (bool, f32, f32, f32) {
    let p = dir.cross(e2);
    let det = e1.dot(p);
    let inv = 1.0 / det;
    let s = org - p0;
    let u = s.dot(p) * inv;
    let q = s.cross(e1);
    let v = dir.dot(q) * inv;
    let d = e2.dot(q) * inv;
    let hit = (det.abs() >= 1e-20)
        & (0.0..=1.0).contains(&u)
        & !(v < 0.0 || u + v > 1.0)
        & (d > 0.0)
        & (d <= t_max);
    (hit, d, u, v)
}

impl std::fmt::Debug for SmallChunkTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SmallChunkTable({} groups of {LANES})",
            self.groups.len()
        )
    }
}

impl SmallChunkTable {
    /// The table of `chunk`'s triangles, or `None` when it has more than
    /// [`SMALL_CHUNK_TRIANGLES`] (or none).
    pub fn of(chunk: &GeometryChunk<'_>) -> Option<SmallChunkTable> {
        if chunk.tris.is_empty() || chunk.tris.len() > SMALL_CHUNK_TRIANGLES {
            return None;
        }
        let mut groups = vec![PlaneLanes::DEGENERATE; chunk.tris.len().div_ceil(LANES)];
        for (i, tri) in chunk.tris.iter().enumerate() {
            let map = PlaneSpace::of(&chunk.corners(tri));
            let (g, l) = (&mut groups[i / LANES], i % LANES);
            for (r, row) in map.rows.iter().enumerate() {
                for (c, &x) in row.iter().enumerate() {
                    g.rows[r][c][l] = x;
                }
            }
        }
        Some(SmallChunkTable {
            groups,
            len: chunk.tris.len(),
        })
    }

    /// Triangle `i`'s map.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn triangle(&self, i: usize) -> [[f32; 4]; 3] {
        let (g, l) = (&self.groups[i / LANES], i % LANES);
        std::array::from_fn(|r| std::array::from_fn(|c| g.rows[r][c][l]))
    }

    /// [`SmallChunkTable::closest_hit`] for each ray of `rays` at once: one triangle at a
    /// time against all of them, so choosing the closest is a per-lane select rather than a
    /// branch per triangle. The same hits, ties included, as one ray at a time.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    pub fn closest_hits(&self, rays: &RayLanes) -> [Option<Hit>; RAY_LANES] {
        let mut found = [false; LANES];
        let mut best_t = rays.t_max;
        let (mut tri, mut best_b1, mut best_b2) = ([0u32; LANES], [0.0; LANES], [0.0; LANES]);
        for i in 0..self.len {
            let (hit, t, b1, b2) = intersect_rays(&self.triangle(i), rays, &best_t);
            for l in 0..LANES {
                // Within `t_max` for a lane's first hit, strictly closer after it: the first
                // triangle in chunk order wins a tie.
                let take = hit[l] & (!found[l] | (t[l] < best_t[l]));
                found[l] |= take;
                best_t[l] = if take { t[l] } else { best_t[l] };
                tri[l] = if take { i as u32 } else { tri[l] };
                best_b1[l] = if take { b1[l] } else { best_b1[l] };
                best_b2[l] = if take { b2[l] } else { best_b2[l] };
            }
        }
        std::array::from_fn(|l| {
            found[l].then_some(Hit {
                t: best_t[l],
                tri: tri[l],
                b1: best_b1[l],
                b2: best_b2[l],
            })
        })
    }

    /// [`SmallChunkTable::any_hit`] for each ray of `rays` at once (`false` for the lanes
    /// past them), ending when every ray is occluded.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    pub fn any_hits(&self, rays: &RayLanes) -> [bool; RAY_LANES] {
        let mut occluded = [false; LANES];
        let mut done: [bool; LANES] = std::array::from_fn(|l| !rays.live[l]);
        for i in 0..self.len {
            let (hit, t, _, _) = intersect_rays(&self.triangle(i), rays, &rays.t_max);
            for l in 0..LANES {
                occluded[l] |= hit[l] & (t[l] < rays.t_max[l]);
                done[l] |= occluded[l];
            }
            if i % LANES == LANES - 1 && done.iter().all(|&d| d) {
                break;
            }
        }
        occluded
    }

    /// [`SmallChunkTable::closest_hits`] with AVX2: [`intersect_rays`]' operations, one
    /// ray per lane of each vector.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    pub fn closest_hits(&self, rays: &RayLanes) -> [Option<Hit>; RAY_LANES] {
        use std::arch::x86_64::*;
        // SAFETY: AVX2 is enabled at compile time; every load and store is of a whole
        // 32-byte lane array.
        unsafe {
            let r = RayRegs::load(rays);
            let (mut found, mut best_t) = (_mm256_setzero_ps(), r.t_max);
            let (mut tri, mut b1, mut b2) = (
                _mm256_setzero_ps(),
                _mm256_setzero_ps(),
                _mm256_setzero_ps(),
            );
            let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
            for i in 0..self.len {
                let (hit, t, u, v) = self.intersect_avx2(i, &r, best_t);
                // Within `t_max` for a lane's first hit, strictly closer after it: the first
                // triangle in chunk order wins a tie.
                let closer = _mm256_cmp_ps::<_CMP_LT_OQ>(t, best_t);
                let take = _mm256_and_ps(hit, _mm256_or_ps(closer, _mm256_xor_ps(found, all)));
                found = _mm256_or_ps(found, take);
                best_t = _mm256_blendv_ps(best_t, t, take);
                let index = _mm256_castsi256_ps(_mm256_set1_epi32(i as i32));
                tri = _mm256_blendv_ps(tri, index, take);
                b1 = _mm256_blendv_ps(b1, u, take);
                b2 = _mm256_blendv_ps(b2, v, take);
            }
            let mut lanes = [[0.0f32; LANES]; 4];
            for (dst, v) in lanes.iter_mut().zip([best_t, tri, b1, b2]) {
                _mm256_storeu_ps(dst.as_mut_ptr(), v);
            }
            let found = _mm256_movemask_ps(found);
            std::array::from_fn(|l| {
                (found & (1 << l) != 0).then(|| Hit {
                    t: lanes[0][l],
                    tri: lanes[1][l].to_bits(),
                    b1: lanes[2][l],
                    b2: lanes[3][l],
                })
            })
        }
    }

    /// [`SmallChunkTable::any_hits`] with AVX2.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    pub fn any_hits(&self, rays: &RayLanes) -> [bool; RAY_LANES] {
        use std::arch::x86_64::*;
        // SAFETY: as in `closest_hits`.
        unsafe {
            let r = RayRegs::load(rays);
            let mut occluded = _mm256_setzero_ps();
            let idle = !rays
                .live
                .iter()
                .enumerate()
                .fold(0, |m, (l, &on)| m | (i32::from(on) << l))
                & 0xff;
            for i in 0..self.len {
                // Occluded by triangle `i`: meets its plane strictly inside the segment, at a
                // point inside it. A segment between two points on the same side of the
                // plane (inside a convex room, every wall's) needs no more than the first.
                let t = self.plane_avx2(i, &r);
                let crosses = _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(t, _mm256_setzero_ps()),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(t, r.t_max),
                );
                if _mm256_movemask_ps(crosses) != 0 {
                    let (inside, _, _) = self.inside_avx2(i, &r, t);
                    occluded = _mm256_or_ps(occluded, _mm256_and_ps(crosses, inside));
                }
                if i % LANES == LANES - 1 && (_mm256_movemask_ps(occluded) | idle) == 0xff {
                    break;
                }
            }
            let occluded = _mm256_movemask_ps(occluded);
            std::array::from_fn(|l| occluded & (1 << l) != 0)
        }
    }

    /// Triangle `i` against every lane of `r`: [`intersect_rays`] with AVX2 (the same
    /// operations in the same order, and the same answers for NaN). Returns the hit mask and
    /// `(t, b1, b2)`.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn intersect_avx2(
        &self,
        i: usize,
        r: &RayRegs,
        t_max: std::arch::x86_64::__m256,
    ) -> (
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
    ) {
        use std::arch::x86_64::*;
        // SAFETY (both): the caller's.
        let t = unsafe { self.plane_avx2(i, r) };
        let (inside, b1, b2) = unsafe { self.inside_avx2(i, r, t) };
        let ahead = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GT_OQ>(t, _mm256_setzero_ps()),
            _mm256_cmp_ps::<_CMP_LE_OQ>(t, t_max),
        );
        (_mm256_and_ps(ahead, inside), t, b1, b2)
    }

    /// Per lane of `r`, the distance at which its ray meets triangle `i`'s plane:
    /// [`plane_space_test`]'s first half.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn plane_avx2(&self, i: usize, r: &RayRegs) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        let (g, l) = (&self.groups[i / LANES], i % LANES);
        let plane = [0, 1, 2, 3].map(|c| _mm256_broadcast_ss(&g.rows[2][c][l]));
        let [ox, oy, oz] = r.org;
        let [dx, dy, dz] = r.dir;
        // SAFETY: the caller's (AVX2).
        unsafe {
            let height = madd8(
                oz,
                plane[2],
                madd8(oy, plane[1], madd8(ox, plane[0], plane[3])),
            );
            let climb = madd8(
                dz,
                plane[2],
                madd8(dy, plane[1], _mm256_mul_ps(dx, plane[0])),
            );
            _mm256_div_ps(_mm256_xor_ps(height, _mm256_set1_ps(-0.0)), climb)
        }
    }

    /// Per lane of `r`, whether its ray's point at distance `t` lies in triangle `i`, and
    /// its barycentrics there: [`plane_space_test`]'s second half.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    unsafe fn inside_avx2(
        &self,
        i: usize,
        r: &RayRegs,
        t: std::arch::x86_64::__m256,
    ) -> (
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
    ) {
        use std::arch::x86_64::*;
        let (g, l) = (&self.groups[i / LANES], i % LANES);
        let row = |k: usize| [0, 1, 2, 3].map(|c| _mm256_broadcast_ss(&g.rows[k][c][l]));
        let [ox, oy, oz] = r.org;
        let [dx, dy, dz] = r.dir;
        // SAFETY: the caller's (AVX2).
        unsafe {
            let (px, py, pz) = (madd8(t, dx, ox), madd8(t, dy, oy), madd8(t, dz, oz));
            let b = |w: [__m256; 4]| madd8(pz, w[2], madd8(py, w[1], madd8(px, w[0], w[3])));
            let (b1, b2) = (b(row(0)), b(row(1)));
            let zero = _mm256_setzero_ps();
            let inside = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(b1, zero),
                    _mm256_cmp_ps::<_CMP_GE_OQ>(b2, zero),
                ),
                _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_add_ps(b1, b2), _mm256_set1_ps(1.0)),
            );
            (inside, b1, b2)
        }
    }

    /// The closest hit with `0 < t <= t_max`, the first triangle in chunk order on a tie.
    pub fn closest_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        for (gi, g) in self.groups.iter().enumerate() {
            let (hit, t, b1, b2) = plane_lanes(g, org, dir, limit);
            for l in 0..LANES {
                if hit[l] && best.is_none_or(|b| t[l] < b.t) {
                    best = Some(Hit {
                        t: t[l],
                        tri: (gi * LANES + l) as u32,
                        b1: b1[l],
                        b2: b2[l],
                    });
                    limit = t[l];
                }
            }
        }
        best
    }

    /// True when any triangle is hit with `0 < t < t_max`.
    pub fn any_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        self.groups.iter().any(|g| {
            let (hit, t, _, _) = plane_lanes(g, org, dir, t_max);
            (0..LANES).any(|l| hit[l] & (t[l] < t_max))
        })
    }
}

/// The closest hit found in a chunk.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance.
    pub t: f32,
    /// Index of the triangle in the chunk.
    pub tri: u32,
    /// Barycentric coordinate of vertex 1.
    pub b1: f32,
    /// Barycentric coordinate of vertex 2.
    pub b2: f32,
}

/// Inverse direction for slab tests.
#[inline]
pub fn inv_dir(dir: Vec3) -> Vec3 {
    Vec3::ONE / dir
}

/// A ray prepared for box tests against one chunk's quantized nodes: bound `q` on an axis is
/// met at `t = q * step + base`, that is `(origin + q * scale - org) / dir`, one multiply-add.
#[derive(Clone, Copy)]
struct BoxRay {
    step: [f32; 3],
    base: [f32; 3],
    /// `step` and `base` twice, `[x, y, z, 0, x, y, z, 0]`, for [`BoxRay::enter_pair`].
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    step8: std::arch::x86_64::__m256,
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    base8: std::arch::x86_64::__m256,
}

/// The largest inverse direction component a box test uses. Well below `f32::MAX`, so that
/// `scale * inv` and `(origin - org) * inv` stay finite for any scene extent below 1e18 and a
/// zero component cannot make `inf - inf`; a direction component below 1e-20 of a unit
/// direction moves the ray less than 1e-14 over 1e6 units, so no box test can tell.
const INV_DIR_LIMIT: f32 = 1e20;

impl BoxRay {
    /// Both per-axis terms are clamped to finite values, so `q * step + base` is never NaN:
    /// the box test can then use plain compare-and-select min/max, one instruction each,
    /// instead of `f32::min`'s NaN rules.
    #[inline]
    fn new(org: Vec3, dir: Vec3, frame: &BvhFrame) -> BoxRay {
        let finite = |v: Vec3| v.clamp(Vec3::splat(-f32::MAX), Vec3::splat(f32::MAX));
        let inv = inv_dir(dir).clamp(Vec3::splat(-INV_DIR_LIMIT), Vec3::splat(INV_DIR_LIMIT));
        let step: [f32; 3] = finite(frame.scale * inv).into();
        let base: [f32; 3] = finite((frame.origin - org) * inv).into();
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        // SAFETY: AVX2 is enabled at compile time.
        let (step8, base8) = unsafe {
            use std::arch::x86_64::_mm256_setr_ps;
            let twice = |v: [f32; 3]| _mm256_setr_ps(v[0], v[1], v[2], 0.0, v[0], v[1], v[2], 0.0);
            (twice(step), twice(base))
        };
        BoxRay {
            step,
            base,
            #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
            step8,
            #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
            base8,
        }
    }

    /// [`BoxRay::enter`] for an inner node's two children at once.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn enter_pair(&self, pair: &[BvhNode; 2], t_max: f32) -> (Option<f32>, Option<f32>) {
        (self.enter(&pair[0], t_max), self.enter(&pair[1], t_max))
    }

    /// [`BoxRay::enter`] for an inner node's two children at once, with AVX2: one node per
    /// 128-bit half, its bounds in lanes 0-2 and a zero in lane 3, which stands for the
    /// search's `t = 0` on the near side and is replaced by `t_max` on the far side. The
    /// same multiplies, adds, compares and selects as [`BoxRay::enter`], so the same
    /// answers for any `t_max` but NaN: only the order in which the three axes' minima and
    /// maxima are taken differs, and for values that are never NaN that changes at most the
    /// sign of a zero entry distance, which no comparison sees. (A NaN `t_max` may open other
    /// nodes, but no triangle is hit within a NaN distance either way.)
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    fn enter_pair(&self, pair: &[BvhNode; 2], t_max: f32) -> (Option<f32>, Option<f32>) {
        use std::arch::x86_64::*;
        const _: () = assert!(size_of::<[BvhNode; 2]>() == 32);
        // SAFETY: AVX2 is enabled at compile time; the load reads the 32 bytes of `pair`.
        unsafe {
            let raw = _mm256_loadu_si256(pair.as_ptr().cast());
            // Per half: u16 bounds 0-2 (`qmin`) or 3-5 (`qmax`) widened to u32 lanes 0-2,
            // lane 3 zero (an index with its top bit set writes a zero byte).
            let z = -128i8;
            #[rustfmt::skip]
            let (lo_bytes, hi_bytes) = (
                _mm256_setr_epi8(0, 1, z, z, 2, 3, z, z, 4, 5, z, z, z, z, z, z,
                                 0, 1, z, z, 2, 3, z, z, 4, 5, z, z, z, z, z, z),
                _mm256_setr_epi8(6, 7, z, z, 8, 9, z, z, 10, 11, z, z, z, z, z, z,
                                 6, 7, z, z, 8, 9, z, z, 10, 11, z, z, z, z, z, z),
            );
            let bound = |bytes| {
                let q = _mm256_cvtepi32_ps(_mm256_shuffle_epi8(raw, bytes));
                _mm256_add_ps(_mm256_mul_ps(q, self.step8), self.base8)
            };
            let (lo, hi) = (bound(lo_bytes), bound(hi_bytes));
            let near = _mm256_min_ps(lo, hi);
            let far = _mm256_blend_ps::<0b1000_1000>(_mm256_max_ps(lo, hi), _mm256_set1_ps(t_max));
            // Largest near and smallest far distance of each half, in all its lanes.
            let near = _mm256_max_ps(near, _mm256_permute_ps::<0b01_00_11_10>(near));
            let near = _mm256_max_ps(near, _mm256_permute_ps::<0b10_11_00_01>(near));
            let far = _mm256_min_ps(far, _mm256_permute_ps::<0b01_00_11_10>(far));
            let far = _mm256_min_ps(far, _mm256_permute_ps::<0b10_11_00_01>(far));
            let met = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(near, far));
            let t_a = _mm256_cvtss_f32(near);
            let t_b = _mm_cvtss_f32(_mm256_extractf128_ps::<1>(near));
            (
                (met & 1 != 0).then_some(t_a),
                (met & 0x10 != 0).then_some(t_b),
            )
        }
    }

    /// The entry distance into `n`'s box when the ray meets it within `[0, t_max]`, written
    /// per axis so it stays in registers.
    #[inline(always)]
    fn enter(&self, n: &BvhNode, t_max: f32) -> Option<f32> {
        let mut t0 = 0.0f32;
        let mut t1 = t_max;
        for a in 0..3 {
            let lo = f32::from(n.qmin[a]) * self.step[a] + self.base[a];
            let hi = f32::from(n.qmax[a]) * self.step[a] + self.base[a];
            t0 = max_fast(t0, min_fast(lo, hi));
            t1 = min_fast(t1, max_fast(lo, hi));
        }
        (t0 <= t1).then_some(t0)
    }
}

/// `min` for operands that are never NaN: a single `minss`.
#[inline(always)]
fn min_fast(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// `max` for operands that are never NaN: a single `maxss`.
#[inline(always)]
fn max_fast(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// Traversal stack entries: a node and the distance at which the ray enters its box, so a
/// popped node beyond the current closest hit is skipped without touching its box again.
const STACK: usize = MAX_BVH_DEPTH + 2;

/// Leaves of at least this many triangles are tested [`LANES`] at a time
/// ([`GeometryChunk::leaf_lanes`]); smaller ones, one by one. Large chunks have leaves of up
/// to eight (the preprocessor's `bvh_params`), small ones of at most two.
pub(crate) const LEAF_LANES_FROM: u32 = 3;

impl GeometryChunk<'_> {
    /// Inner node `n`'s two children, adjacent in the node array.
    #[inline(always)]
    fn children(&self, n: &BvhNode) -> &[BvhNode; 2] {
        let first = n.first() as usize;
        self.nodes[first..first + 2]
            .try_into()
            .expect("a range of two is two nodes")
    }

    /// Triangles `first .. first + count` (`count` at most [`LANES`]) gathered into lanes;
    /// lanes past `count` stay degenerate (zero edges), which [`intersect_lanes`] never hits.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    fn leaf_lanes(&self, first: u32, count: u32) -> TriangleLanes {
        let mut g = TriangleLanes::DEGENERATE;
        let leaf = &self.tris[first as usize..(first + count) as usize];
        for (l, tri) in leaf.iter().enumerate() {
            g.set(l, &self.corners(tri));
        }
        g
    }

    /// [`Self::leaf_lanes`] with AVX2: each corner is loaded whole and four at a time are
    /// transposed in registers, so the lanes are written by full-width stores that the search
    /// reads back at once (lane-by-lane stores would stall that read until they retire). The
    /// edges are the same f32 subtractions as [`Self::corners`].
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    fn leaf_lanes(&self, first: u32, count: u32) -> TriangleLanes {
        use std::arch::x86_64::*;
        // SAFETY: AVX2 is enabled at compile time (the cfg above). Every load reads the
        // three floats of a vertex reached through a bounds-checked index (the masked-off
        // fourth lane is not read); the stores write the 32-byte-aligned fields of `g`.
        unsafe {
            let xyz = _mm_setr_epi32(-1, -1, -1, 0);
            let mut corner = [[_mm_setzero_ps(); LANES]; 3];
            let leaf = &self.tris[first as usize..(first + count) as usize];
            for (l, tri) in leaf.iter().enumerate() {
                for (lanes, v) in corner.iter_mut().zip(tri.v()) {
                    let p: &[f32; 3] = &self.vertices[v as usize];
                    lanes[l] = _mm_maskload_ps(p.as_ptr(), xyz);
                }
            }
            let (p0, p1, p2) = (
                axes_of_points(&corner[0]),
                axes_of_points(&corner[1]),
                axes_of_points(&corner[2]),
            );
            let mut g = TriangleLanes::DEGENERATE;
            for a in 0..3 {
                _mm256_store_ps(g.p0[a].as_mut_ptr(), p0[a]);
                _mm256_store_ps(g.e1[a].as_mut_ptr(), _mm256_sub_ps(p1[a], p0[a]));
                _mm256_store_ps(g.e2[a].as_mut_ptr(), _mm256_sub_ps(p2[a], p0[a]));
            }
            g
        }
    }

    /// Triangles given by their stored corners (at most [`LANES`]) gathered into lanes, as
    /// [`Self::leaf_lanes`] gathers them from the vertices (the same numbers: the corners
    /// hold the same f32 subtractions); lanes past them stay degenerate.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    pub(crate) fn corner_lanes(corners: &[Corners]) -> TriangleLanes {
        let mut g = TriangleLanes::DEGENERATE;
        for (l, c) in corners.iter().enumerate() {
            g.set(l, c);
        }
        g
    }

    /// [`Self::corner_lanes`] with AVX2: each corner loaded whole, four at a time transposed
    /// in registers, as [`Self::leaf_lanes`] does.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    pub(crate) fn corner_lanes(corners: &[Corners]) -> TriangleLanes {
        use std::arch::x86_64::*;
        assert!(
            corners.len() <= LANES,
            "at most {LANES} triangles in one group"
        );
        // SAFETY: AVX2 is enabled at compile time (the cfg above). Every load reads the
        // three floats of one `Vec3` of a `Corners` in the slice (the masked-off fourth lane
        // is not read); the stores write the 32-byte-aligned fields of `g`.
        unsafe {
            let xyz = _mm_setr_epi32(-1, -1, -1, 0);
            let mut part = [[_mm_setzero_ps(); LANES]; 3];
            for (l, c) in corners.iter().enumerate() {
                for (lanes, v) in part.iter_mut().zip([&c.p0, &c.e1, &c.e2]) {
                    lanes[l] = _mm_maskload_ps(v.as_ref().as_ptr(), xyz);
                }
            }
            let (p0, e1, e2) = (
                axes_of_points(&part[0]),
                axes_of_points(&part[1]),
                axes_of_points(&part[2]),
            );
            let mut g = TriangleLanes::DEGENERATE;
            for a in 0..3 {
                _mm256_store_ps(g.p0[a].as_mut_ptr(), p0[a]);
                _mm256_store_ps(g.e1[a].as_mut_ptr(), e1[a]);
                _mm256_store_ps(g.e2[a].as_mut_ptr(), e2[a]);
            }
            g
        }
    }

    /// [`Self::leaf_closest_hit`]'s test of triangles `first ..` held in lanes `g`.
    #[inline(always)]
    pub(crate) fn lanes_closest_hit(
        g: &TriangleLanes,
        first: u32,
        org: Vec3,
        dir: Vec3,
        best: &mut Option<Hit>,
        limit: &mut f32,
    ) {
        let (hit, t, b1, b2) = intersect_lanes(g, org, dir, *limit);
        for l in 0..LANES {
            if hit[l] && best.is_none_or(|b| t[l] < b.t) {
                *best = Some(Hit {
                    t: t[l],
                    tri: first + l as u32,
                    b1: b1[l],
                    b2: b2[l],
                });
                *limit = t[l];
            }
        }
    }

    /// [`Self::leaf_any_hit`]'s test of the triangles held in lanes `g`.
    #[inline(always)]
    pub(crate) fn lanes_any_hit(g: &TriangleLanes, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let (hit, t, _, _) = intersect_lanes(g, org, dir, t_max);
        (0..LANES).any(|l| hit[l] & (t[l] < t_max))
    }

    /// Tests `leaf`'s triangles for a hit closer than `best` within `(0, limit]`, updating
    /// both. Either way each triangle gets [`intersect`]'s float operations and the first of
    /// equally close triangles wins, so the answer does not depend on which way is taken.
    #[inline(always)]
    pub(crate) fn leaf_closest_hit(
        &self,
        (first, count): (u32, u32),
        org: Vec3,
        dir: Vec3,
        best: &mut Option<Hit>,
        limit: &mut f32,
    ) {
        if count < LEAF_LANES_FROM {
            for i in first..first + count {
                let c = self.corners(&self.tris[i as usize]);
                if let Some((t, b1, b2)) = intersect(&c, org, dir) {
                    if t > 0.0 && t <= *limit && best.is_none_or(|b| t < b.t) {
                        *best = Some(Hit { t, tri: i, b1, b2 });
                        *limit = t;
                    }
                }
            }
            return;
        }
        for group in (first..first + count).step_by(LANES) {
            let n = (first + count - group).min(LANES as u32);
            Self::lanes_closest_hit(&self.leaf_lanes(group, n), group, org, dir, best, limit);
        }
    }

    /// Whether any of `leaf`'s triangles is hit within `(0, t_max)`.
    #[inline(always)]
    pub(crate) fn leaf_any_hit(
        &self,
        (first, count): (u32, u32),
        org: Vec3,
        dir: Vec3,
        t_max: f32,
    ) -> bool {
        if count < LEAF_LANES_FROM {
            return (first..first + count).any(|i| {
                let c = self.corners(&self.tris[i as usize]);
                intersect(&c, org, dir).is_some_and(|(t, _, _)| t > 0.0 && t < t_max)
            });
        }
        (first..first + count).step_by(LANES).any(|group| {
            let n = (first + count - group).min(LANES as u32);
            Self::lanes_any_hit(&self.leaf_lanes(group, n), org, dir, t_max)
        })
    }
}

impl GeometryChunk<'_> {
    /// [`GeometryChunk::closest_hit`] for each `(ray, t_max)` of `rays` (at most
    /// [`RAY_LANES`]), in order: through a small chunk's table all at once, otherwise one at
    /// a time. The same answers either way.
    pub fn closest_hits(&self, rays: &[(Ray, f32)]) -> [Option<Hit>; RAY_LANES] {
        if let Some(table) = self.table {
            let lanes = RayLanes::of(
                rays.iter()
                    .map(|(r, t)| (Vec3::from(r.org), Vec3::from(r.dir), *t)),
            );
            return table.closest_hits(&lanes);
        }
        let mut hits = [None; RAY_LANES];
        for ((ray, t_max), hit) in rays.iter().zip(&mut hits) {
            *hit = self.closest_hit(ray, *t_max);
        }
        hits
    }

    /// [`GeometryChunk::any_hit`] for each `(ray, t_max)` of `rays` (at most [`RAY_LANES`]),
    /// as [`GeometryChunk::closest_hits`] does it.
    pub fn any_hits(&self, rays: &[(Ray, f32)]) -> [bool; RAY_LANES] {
        if let Some(table) = self.table {
            let lanes = RayLanes::of(
                rays.iter()
                    .map(|(r, t)| (Vec3::from(r.org), Vec3::from(r.dir), *t)),
            );
            return table.any_hits(&lanes);
        }
        let mut hits = [false; RAY_LANES];
        for ((ray, t_max), hit) in rays.iter().zip(&mut hits) {
            *hit = self.any_hit(ray, *t_max);
        }
        hits
    }

    /// The closest triangle hit with `0 < t <= t_max`. Ties keep the first triangle in
    /// traversal order, which is fixed by the chunk, so the answer is deterministic.
    pub fn closest_hit(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        let (org, dir) = (Vec3::from(ray.org), Vec3::from(ray.dir));
        if let Some(table) = self.table {
            return table.closest_hit(org, dir, t_max);
        }
        if let Some(wide) = self.wide {
            return wide.closest_hit(org, dir, t_max);
        }
        let br = BoxRay::new(org, dir, &self.frame());
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        let root = self.nodes.first()?;
        let mut t_node = br.enter(root, limit)?;
        // Uninitialized: zeroing 1 KiB per ray would cost as much as a short traversal.
        let mut stack = [const { MaybeUninit::<(u32, f32)>::uninit() }; STACK];
        let mut top = 0;
        let mut node = root;
        loop {
            if t_node <= limit {
                if node.prim_count() > 0 {
                    self.leaf_closest_hit(node.triangles(), org, dir, &mut best, &mut limit);
                } else {
                    let (a, b) = (node.first(), node.first() + 1);
                    let (ta, tb) = br.enter_pair(self.children(node), limit);
                    // Descend into the near child now; the far one waits on the stack.
                    let next = match (ta, tb) {
                        (Some(x), Some(y)) => {
                            let ((near, tn), far) = if x <= y {
                                ((a, x), (b, y))
                            } else {
                                ((b, y), (a, x))
                            };
                            stack[top].write(far);
                            top += 1;
                            Some((near, tn))
                        }
                        (Some(x), None) => Some((a, x)),
                        (None, Some(y)) => Some((b, y)),
                        (None, None) => None,
                    };
                    if let Some((n, t)) = next {
                        node = &self.nodes[n as usize];
                        t_node = t;
                        continue;
                    }
                }
            }
            if top == 0 {
                return best;
            }
            top -= 1;
            // SAFETY: slots below the stack top were written above.
            let (n, t) = unsafe { stack[top].assume_init() };
            node = &self.nodes[n as usize];
            t_node = t;
        }
    }

    /// True when any triangle is hit with `0 < t < t_max`.
    pub fn any_hit(&self, ray: &Ray, t_max: f32) -> bool {
        let (org, dir) = (Vec3::from(ray.org), Vec3::from(ray.dir));
        if let Some(table) = self.table {
            return table.any_hit(org, dir, t_max);
        }
        if let Some(wide) = self.wide {
            return wide.any_hit(org, dir, t_max);
        }
        let br = BoxRay::new(org, dir, &self.frame());
        let Some(root) = self.nodes.first() else {
            return false;
        };
        if br.enter(root, t_max).is_none() {
            return false;
        }
        let mut stack = [const { MaybeUninit::<u32>::uninit() }; STACK];
        let mut top = 0;
        let mut node = root;
        loop {
            if node.prim_count() > 0 {
                if self.leaf_any_hit(node.triangles(), org, dir, t_max) {
                    return true;
                }
            } else {
                let (a, b) = (node.first(), node.first() + 1);
                let (ta, tb) = br.enter_pair(self.children(node), t_max);
                let (ha, hb) = (ta.is_some(), tb.is_some());
                match (ha, hb) {
                    (true, true) => {
                        stack[top].write(b);
                        top += 1;
                        node = &self.nodes[a as usize];
                        continue;
                    }
                    (true, false) => {
                        node = &self.nodes[a as usize];
                        continue;
                    }
                    (false, true) => {
                        node = &self.nodes[b as usize];
                        continue;
                    }
                    (false, false) => {}
                }
            }
            if top == 0 {
                return false;
            }
            top -= 1;
            // SAFETY: slots below the stack top were written above.
            node = &self.nodes[unsafe { stack[top].assume_init() } as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn searches_to_t_max_take_each_ray_to_its_own_end() {
        let rays: Vec<Ray> = (0..5)
            .map(|i| Ray {
                org: [i as f32, 0.0, 0.0],
                t_enter: 0.5,
                dir: [0.0, 1.0, 0.0],
                t_max: 2.0 + i as f32,
            })
            .collect();
        let (search, n) = searches_to_t_max(&rays);
        assert_eq!(n, 5);
        for (r, (s, t)) in rays.iter().zip(&search[..n]) {
            assert_eq!((s.org, s.t_max, *t), (r.org, r.t_max, r.t_max));
        }
    }

    /// Quantized boxes contain the exact ones, rounded once (a fused multiply-add, as GPUs
    /// may evaluate the WGSL) or twice (as the CPU does), on ordinary, tiny, offset and flat
    /// frames.
    #[test]
    fn quantized_boxes_contain_the_exact_boxes() {
        let mut state = 7u32;
        let mut next = move || {
            state = crate::rng::pcg(state);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        let frames = [
            (Vec3::new(-1.0, -2.0, -3.0), Vec3::new(1.0, 2.0, 3.0)),
            (Vec3::splat(1000.0), Vec3::splat(1000.001)),
            (Vec3::new(-5e4, 3.0, 0.0), Vec3::new(7e4, 3.0, 1e-3)),
        ];
        for (root_min, root_max) in frames {
            let frame = BvhFrame::around(root_min, root_max);
            let whole = frame.quantize(root_min, root_max);
            for a in 0..3 {
                let top = frame.origin[a] + f32::from(whole.1[a]) * frame.scale[a];
                assert!(top >= root_max[a], "axis {a}: {top} < {}", root_max[a]);
            }
            for _ in 0..20000 {
                let mut pick = || {
                    Vec3::from(std::array::from_fn::<f32, 3, _>(|a| {
                        root_min[a] + (root_max[a] - root_min[a]) * next()
                    }))
                };
                let (p, q) = (pick(), pick());
                let (min, max) = (p.min(q).max(root_min), p.max(q).min(root_max));
                let (qmin, qmax) = frame.quantize(min, max);
                let node = BvhNode::new(qmin, qmax, 0, 1);
                let (lo, hi) = frame.dequantize(&node);
                assert!(
                    lo.cmple(min).all() && hi.cmpge(max).all(),
                    "{min} {max}: {lo} {hi}"
                );
                for a in 0..3 {
                    let (o, s) = (frame.origin[a], frame.scale[a]);
                    let fused_lo = f32::from(qmin[a]).mul_add(s, o);
                    let fused_hi = f32::from(qmax[a]).mul_add(s, o);
                    assert!(fused_lo <= min[a] && fused_hi >= max[a], "axis {a}, fused");
                }
            }
        }
    }

    /// A chunk of two triangles under a root and two leaves, then the same with one index
    /// broken at a time: each is refused, naming the entry.
    #[test]
    fn a_chunk_with_an_index_out_of_range_is_refused_naming_it() {
        let header = GeomHeader {
            magic: GEOM_MAGIC,
            version: GEOM_VERSION,
            tri_count: 2,
            attr_count: 1,
            node_count: 3,
            vertex_count: 4,
            attr_index_count: 2,
            material_run_count: 1,
            bvh_scale: [1e-4; 3],
            ..Default::default()
        };
        let runs = [MaterialRun::default()];
        let nodes = [
            BvhNode::new([0; 3], [9; 3], 1, 0),
            BvhNode::new([0; 3], [9; 3], 0, 1),
            BvhNode::new([0; 3], [9; 3], 1, 1),
        ];
        let vertices = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        let tri = TriGeom::new;
        let tris = [tri([0, 1, 2]), tri([1, 3, 2])];
        let attr_index = [NO_ATTR, 0];
        let attrs = [TriAttr::default()];
        let parse_with = |nodes: &[BvhNode], tris: &[TriGeom], attr_index: &[u32]| {
            GeometryChunk::parse(&encode(
                &header, nodes, &vertices, tris, &runs, attr_index, &attrs,
            ))
            .map(|_| ())
        };
        let parse = |nodes: &[BvhNode], tris: &[TriGeom]| parse_with(nodes, tris, &attr_index);
        parse(&nodes, &tris).unwrap();
        let mut backwards = nodes;
        backwards[2] = BvhNode::new([0; 3], [9; 3], 0, 0);
        assert_eq!(
            parse(&backwards, &tris).unwrap_err(),
            "geometry chunk BVH node 2 points out of range"
        );
        let mut past_the_end = nodes;
        past_the_end[1] = BvhNode::new([0; 3], [9; 3], 1, 2);
        assert!(parse(&past_the_end, &tris).unwrap_err().contains("node 1"));
        // At the boundaries: children 2 and 3 of three nodes, vertex 4 of four.
        let mut one_past = nodes;
        one_past[0] = BvhNode::new([0; 3], [9; 3], 2, 0);
        assert!(parse(&one_past, &tris).unwrap_err().contains("node 0"));
        assert!(parse(&nodes, &[tris[0], tri([4, 1, 2])])
            .unwrap_err()
            .contains("vertex index 4 out of range"));
        let bad_vertex = [tris[0], tri([1, 7, 2])];
        assert_eq!(
            parse(&nodes, &bad_vertex).unwrap_err(),
            "geometry chunk triangle vertex index 7 out of range (4 vertices)"
        );
        assert_eq!(
            parse_with(&nodes, &tris, &[3, 0]).unwrap_err(),
            "geometry chunk triangle attribute index 3 out of range"
        );
        // Without an index, one record per triangle or none.
        let unindexed = |attr_count: u32, attrs: &[TriAttr]| {
            let header = GeomHeader {
                attr_index_count: 0,
                attr_count,
                ..header
            };
            GeometryChunk::parse(&encode(
                &header,
                &nodes,
                &vertices,
                &tris,
                &runs,
                &[],
                attrs,
            ))
            .map(|g| (0..2).map(|t| g.attr(t).is_some()).collect::<Vec<_>>())
        };
        assert_eq!(unindexed(0, &[]).unwrap(), [false, false]);
        let two = [TriAttr::default(); 2];
        assert_eq!(unindexed(2, &two).unwrap(), [true, true]);
        assert!(unindexed(1, &attrs)
            .unwrap_err()
            .contains("0 attribute index entries and 1 attribute records"));
    }

    /// Each triangle finds its own record, by the index or by its position.
    #[test]
    fn a_triangle_finds_its_attributes_by_the_index_or_its_position() {
        let record = |flags: u32| TriAttr {
            flags,
            ..TriAttr::default()
        };
        let header = |attr_index_count, attr_count| GeomHeader {
            magic: GEOM_MAGIC,
            version: GEOM_VERSION,
            tri_count: 3,
            attr_count,
            node_count: 1,
            vertex_count: 3,
            attr_index_count,
            material_run_count: 1,
            bvh_scale: [1e-4; 3],
            ..Default::default()
        };
        let runs = [MaterialRun::default()];
        let nodes = [BvhNode::new([0; 3], [9; 3], 0, 3)];
        let vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let tris = [TriGeom::new([0, 1, 2]); 3];
        let flags = |payload: &[u8]| {
            let g = GeometryChunk::parse(payload).unwrap();
            (0..3)
                .map(|t| g.attr(t).map(|a| a.flags))
                .collect::<Vec<_>>()
        };
        let indexed = encode(
            &header(3, 2),
            &nodes,
            &vertices,
            &tris,
            &runs,
            &[1, NO_ATTR, 0],
            &[record(5), record(6)],
        );
        assert_eq!(flags(&indexed), [Some(6), None, Some(5)]);
        let by_position = encode(
            &header(0, 3),
            &nodes,
            &vertices,
            &tris,
            &runs,
            &[],
            &[record(1), record(2), record(3)],
        );
        assert_eq!(flags(&by_position), [Some(1), Some(2), Some(3)]);
    }

    /// One random number in `[0, 1)` after another.
    fn uniforms(seed: u32) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state = crate::rng::pcg(state);
            (state >> 8) as f32 / (1u32 << 24) as f32
        }
    }

    /// An inner node's two children give the same entry distances tested together
    /// ([`BoxRay::enter_pair`]) as one at a time, over random boxes (flat ones among them),
    /// rays with zero direction components of both signs, and limits of zero, finite and
    /// infinite.
    #[test]
    fn a_child_pair_is_entered_as_each_child_alone() {
        let mut u = uniforms(11);
        let frame = BvhFrame::around(Vec3::new(-2.0, 0.0, 5.0), Vec3::new(3.0, 0.5, 9.0));
        let mut q = || (u() * 65536.0) as u16;
        let mut nodes = Vec::new();
        for i in 0..400 {
            // Lower bounds in the frame's lower half, upper ones in its upper half: boxes
            // large enough that about half the rays meet them.
            let mut lo = [q() / 2, q() / 2, q() / 2];
            let hi = [32768 + q() / 2, 32768 + q() / 2, 32768 + q() / 2];
            if i % 5 == 0 {
                lo[i % 3] = hi[i % 3];
            }
            nodes.push(BvhNode::new(lo, hi, 0, 1));
        }
        let mut u = uniforms(12);
        let mut met = [0; 2];
        for i in 0..4000 {
            // From in and around the frame towards a point in it.
            let at = |u: &mut dyn FnMut() -> f32, grow: f32| {
                Vec3::new(u(), u(), u()) * (1.0 + 2.0 * grow) - grow
            };
            let (size, low) = (Vec3::new(5.0, 0.5, 4.0), Vec3::new(-2.0, 0.0, 5.0));
            let org = low + size * at(&mut u, 0.5);
            let mut dir = low + size * at(&mut u, 0.0) - org;
            match i % 6 {
                0 => dir.x = 0.0,
                1 => (dir.y, dir.z) = (-0.0, 0.0),
                _ => {}
            }
            let t_max = [f32::INFINITY, 0.0, 20.0 * u()][i % 3];
            let br = BoxRay::new(org, dir, &frame);
            let pair: &[BvhNode; 2] = nodes[i % 399..i % 399 + 2].try_into().unwrap();
            let alone = (br.enter(&pair[0], t_max), br.enter(&pair[1], t_max));
            assert_eq!(
                br.enter_pair(pair, t_max),
                alone,
                "ray {org} {dir} to {t_max}"
            );
            met[usize::from(alone.0.is_some())] += 1;
        }
        assert!(met[0] > 500 && met[1] > 500, "{met:?}");
    }

    /// The closest hit with `0 < t <= t_max` found by testing every triangle of `g` in
    /// chunk order, the first on a tie: what every search must find.
    fn closest_in_order(g: &GeometryChunk<'_>, org: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
        let mut want: Option<Hit> = None;
        for (t, tri) in g.tris.iter().enumerate() {
            if let Some((d, b1, b2)) = intersect(&g.corners(tri), org, dir) {
                if d > 0.0 && d <= t_max && want.is_none_or(|w| d < w.t) {
                    want = Some(Hit {
                        t: d,
                        tri: t as u32,
                        b1,
                        b2,
                    });
                }
            }
        }
        want
    }

    /// Leaves of one to fifteen triangles, searched in lanes or one by one
    /// ([`LEAF_LANES_FROM`]), find what a search of every triangle in order finds: the
    /// nearest hit within the limit, the first of two equally near (a leaf repeats some of
    /// its triangles), with the same distance and barycentrics; and any hit just when there
    /// is one short of the limit.
    #[test]
    fn leaves_of_any_size_find_what_every_triangle_in_order_finds() {
        let mut u = uniforms(21);
        let mut hits = 0;
        for (n1, n2) in [(1, 2), (3, 8), (8, 15), (15, 4), (7, 7), (9, 1), (2, 6)] {
            let count = n1 + n2;
            let vertices: Vec<[f32; 3]> = (0..3 * count).map(|_| [u(), u(), u()]).collect();
            let tris: Vec<TriGeom> = (0..count)
                .map(|t| {
                    // Every fourth triangle repeats the one before it: a tie.
                    let c = if t % 4 == 3 { t - 1 } else { t };
                    TriGeom::new([3 * c, 3 * c + 1, 3 * c + 2])
                })
                .collect();
            let frame = BvhFrame::around(Vec3::ZERO, Vec3::ONE);
            let (lo, hi) = frame.quantize(Vec3::ZERO, Vec3::ONE);
            let nodes = [
                BvhNode::new(lo, hi, 1, 0),
                BvhNode::new(lo, hi, 0, n1),
                BvhNode::new(lo, hi, n1, n2),
            ];
            let header = GeomHeader {
                magic: GEOM_MAGIC,
                version: GEOM_VERSION,
                tri_count: count,
                node_count: 3,
                vertex_count: vertices.len() as u32,
                material_run_count: 1,
                bvh_origin: frame.origin.into(),
                bvh_scale: frame.scale.into(),
                ..Default::default()
            };
            let runs = [MaterialRun::default()];
            let payload = encode(&header, &nodes, &vertices, &tris, &runs, &[], &[]);
            let g = GeometryChunk::parse(&payload).unwrap();
            for i in 0..600 {
                let org = Vec3::new(3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0);
                let mut dir = (Vec3::new(u(), u(), u()) - org).normalize();
                if i % 7 == 0 {
                    dir.y = 0.0;
                }
                let t_max = if i % 2 == 0 { f32::INFINITY } else { 2.0 * u() };
                let want = closest_in_order(&g, org, dir, t_max);
                let ray = Ray {
                    org: org.into(),
                    t_enter: 0.0,
                    dir: dir.into(),
                    t_max,
                };
                assert_eq!(
                    g.closest_hit(&ray, t_max),
                    want,
                    "leaves {n1}, {n2}: ray {i}"
                );
                let short = want.is_some_and(|w| w.t < t_max);
                assert_eq!(g.any_hit(&ray, t_max), short, "leaves {n1}, {n2}: ray {i}");
                hits += usize::from(want.is_some());
            }
        }
        assert!(hits > 1000, "{hits} hits");
    }

    /// A small chunk's table finds what testing every triangle in order by Möller-Trumbore
    /// finds, to rounding: the same triangle, distance and barycentrics within 1e-4, except
    /// for rays that pass within 1e-4 of an edge or meet two triangles at nearly the same
    /// distance. Ties (a triangle repeated in another group and lane) go to the first in chunk
    /// order. Eight rays at once find exactly what each finds alone.
    #[test]
    fn a_small_chunk_table_finds_what_every_triangle_in_order_finds() {
        let mut u = uniforms(5);
        let (mut hits, mut borderline_rays) = (0, 0);
        for count in [1u32, 7, 8, 9, 23, SMALL_CHUNK_TRIANGLES as u32] {
            let vertices: Vec<[f32; 3]> = (0..3 * count).map(|_| [u(), u(), u()]).collect();
            let tris: Vec<TriGeom> = (0..count)
                .map(|t| {
                    // Every fifth triangle repeats one eleven before it: a tie across groups
                    // and lanes.
                    let c = if t % 5 == 4 && t >= 11 { t - 11 } else { t };
                    TriGeom::new([3 * c, 3 * c + 1, 3 * c + 2])
                })
                .collect();
            let frame = BvhFrame::around(Vec3::ZERO, Vec3::ONE);
            let (lo, hi) = frame.quantize(Vec3::ZERO, Vec3::ONE);
            // Any valid tree will do (the table ignores it): leaves of up to eight.
            let mut nodes = vec![BvhNode::new(lo, hi, 0, 0)];
            let mut todo = vec![(0, 0, count)];
            while let Some((at, first, end)) = todo.pop() {
                if end - first <= 8 {
                    nodes[at] = BvhNode::new(lo, hi, first, end - first);
                } else {
                    let child = nodes.len();
                    nodes[at] = BvhNode::new(lo, hi, child as u32, 0);
                    nodes.extend([nodes[at]; 2]);
                    let mid = (first + end) / 2;
                    todo.extend([(child, first, mid), (child + 1, mid, end)]);
                }
            }
            let header = GeomHeader {
                magic: GEOM_MAGIC,
                version: GEOM_VERSION,
                tri_count: count,
                node_count: nodes.len() as u32,
                vertex_count: vertices.len() as u32,
                material_run_count: 1,
                bvh_origin: frame.origin.into(),
                bvh_scale: frame.scale.into(),
                ..Default::default()
            };
            let payload = encode(
                &header,
                &nodes,
                &vertices,
                &tris,
                &[MaterialRun::default()],
                &[],
                &[],
            );
            let g = GeometryChunk::parse(&payload).unwrap();
            let table = SmallChunkTable::of(&g).expect("a small chunk");
            let mut batch = Vec::new();
            for i in 0..800 {
                let org = Vec3::new(3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0);
                let dir = (Vec3::new(u(), u(), u()) - org).normalize();
                let t_max = if i % 2 == 0 { f32::INFINITY } else { 2.0 * u() };
                let exact = closest_in_order(&g, org, dir, t_max);
                let want = table.closest_hit(org, dir, t_max);
                let short = table.any_hit(org, dir, t_max);
                if !agrees(want, exact) {
                    let near = [want, exact]
                        .iter()
                        .flatten()
                        .any(|h| borderline(&g.corners(&g.tris[h.tri as usize]), org, dir, t_max));
                    assert!(
                        near,
                        "{count}: ray {i}: table {want:?}, Möller-Trumbore {exact:?}"
                    );
                    borderline_rays += 1;
                } else {
                    assert_eq!(short, want.is_some_and(|w| w.t < t_max), "{count}: ray {i}");
                }
                assert!(
                    want.is_none_or(|w| {
                        let first = tris.iter().position(|t| *t == tris[w.tri as usize]);
                        first == Some(w.tri as usize)
                    }),
                    "{count}: ray {i}: a repeated triangle goes to its first copy"
                );
                hits += usize::from(want.is_some());
                batch.push((org, dir, t_max, want, short));
                // Batches of 1 to 8 rays: each lane finds what its ray finds alone.
                if batch.len() == 1 + i % RAY_LANES {
                    let lanes = RayLanes::of(batch.iter().map(|b| (b.0, b.1, b.2)));
                    let (found, occluded) = (table.closest_hits(&lanes), table.any_hits(&lanes));
                    for l in 0..RAY_LANES {
                        let (want, short) = batch.get(l).map_or((None, false), |b| (b.3, b.4));
                        assert_eq!(found[l], want, "{count}: ray {i}, lane {l}");
                        assert_eq!(occluded[l], short, "{count}: ray {i}, lane {l}");
                    }
                    batch.clear();
                }
            }
        }
        assert!(hits > 1000, "{hits} hits");
        assert!(borderline_rays <= 4, "{borderline_rays} rays on an edge");
    }

    /// The same triangle at the same distance and barycentrics within 1e-4 (relative for the
    /// distance), or no hit for either.
    fn agrees(a: Option<Hit>, b: Option<Hit>) -> bool {
        match (a, b) {
            (None, None) => true,
            (Some(a), Some(b)) => {
                a.tri == b.tri
                    && (a.t - b.t).abs() <= 1e-4 * b.t.max(1.0)
                    && (a.b1 - b.b1).abs() <= 1e-4
                    && (a.b2 - b.b2).abs() <= 1e-4
            }
            _ => false,
        }
    }

    /// Whether the ray meets triangle `c`'s plane within 1e-4 (in barycentrics, or relative
    /// distance) of the triangle's edges or of the search's ends, where two correct tests may
    /// disagree; or whether another triangle lies at nearly the same distance.
    fn borderline(c: &Corners, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let p = dir.cross(c.e2);
        let inv = 1.0 / c.e1.dot(p);
        let s = org - c.p0;
        let q = s.cross(c.e1);
        let (b1, b2, t) = (s.dot(p) * inv, dir.dot(q) * inv, c.e2.dot(q) * inv);
        let eps = 1e-4;
        b1.abs() < eps
            || b2.abs() < eps
            || (1.0 - b1 - b2).abs() < eps
            || t.abs() < eps
            || (t_max.is_finite() && (t - t_max).abs() < eps * t_max.max(1.0))
    }

    /// A triangle's plane-space map takes its corners to the origin and the unit points, and
    /// a triangle without area to the map that never hits.
    #[test]
    fn plane_space_maps_the_corners_to_the_unit_triangle() {
        let apply =
            |m: &PlaneSpace, p: Vec3| m.rows.map(|r| r[0] * p.x + r[1] * p.y + r[2] * p.z + r[3]);
        let mut u = uniforms(9);
        for _ in 0..100 {
            let p = [(); 3].map(|_| Vec3::new(500.0 * u(), 500.0 * u(), 500.0 * u()));
            let c = Corners {
                p0: p[0],
                e1: p[1] - p[0],
                e2: p[2] - p[0],
            };
            let m = PlaneSpace::of(&c);
            let n = c.e1.cross(c.e2);
            for (point, want) in [
                (p[0], [0.0, 0.0, 0.0]),
                (p[1], [1.0, 0.0, 0.0]),
                (p[2], [0.0, 1.0, 0.0]),
                (p[0] + n, [0.0, 0.0, 1.0]),
            ] {
                let got = apply(&m, point);
                for a in 0..3 {
                    assert!((got[a] - want[a]).abs() < 1e-3, "{c:?}: {point} -> {got:?}");
                }
            }
            // A ray from above the centroid straight down meets it at a third, a third.
            let centroid = p[0] + (c.e1 + c.e2) / 3.0;
            let up = n.normalize();
            let (hit, t, b1, b2) = plane_space_test(&m.rows, centroid + up * 2.0, -up, 10.0);
            assert!(hit && (t - 2.0).abs() < 1e-3, "{c:?}: {t}");
            assert!((b1 - 1.0 / 3.0).abs() < 1e-4 && (b2 - 1.0 / 3.0).abs() < 1e-4);
            // Parallel to the plane, it misses.
            let along = c.e1.normalize();
            assert!(
                !plane_space_test(&m.rows, centroid + up - along * 900.0, along, f32::INFINITY).0
            );
        }
        let flat = Corners {
            p0: Vec3::ONE,
            e1: Vec3::X,
            e2: Vec3::X * 2.0,
        };
        let m = PlaneSpace::of(&flat);
        assert_eq!(m.rows, [[0.0; 4]; 3]);
        assert!(!plane_space_test(&m.rows, Vec3::ZERO, Vec3::X, f32::INFINITY).0);
    }

    #[test]
    fn node_links_round_trip() {
        for (first, prims) in [
            (0, 0),
            (1, 2),
            (MAX_LINK_INDEX, MAX_LEAF_TRIANGLES),
            (12345, 0),
        ] {
            let n = BvhNode::new([1, 2, 3], [4, 5, 6], first, prims);
            assert_eq!((n.first(), n.prim_count()), (first, prims));
        }
    }

    #[test]
    fn packed_vertex_indices_round_trip() {
        let top = MAX_VERTICES as u32 - 1;
        for v in [
            [0, 0, 0],
            [1, 2, 3],
            [top, 0, top],
            [0, top, 0],
            [top; 3],
            [2047, 2048, 1 << 20],
        ] {
            let t = TriGeom::new(v);
            assert_eq!(t.v(), v);
            assert_eq!(t.packed[1] >> 31, 0, "{v:?}: the spare bit is zero");
        }
    }

    /// A triangle takes the material of the last run starting at or before it; runs that do
    /// not start at triangle 0, do not ascend or start past the last triangle are refused.
    #[test]
    fn a_triangle_finds_its_material_in_the_runs() {
        let runs = material_runs([4, 4, 7, 7, 7, 4, 9]);
        let first = |r: &[MaterialRun]| r.iter().map(|r| (r.first, r.material)).collect::<Vec<_>>();
        assert_eq!(first(&runs), [(0, 4), (2, 7), (5, 4), (6, 9)]);
        let tris = [TriGeom::new([0, 1, 2]); 7];
        let nodes = [BvhNode::new([0; 3], [9; 3], 0, 7)];
        let vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let chunk = |runs: &[MaterialRun]| {
            let header = GeomHeader {
                magic: GEOM_MAGIC,
                version: GEOM_VERSION,
                tri_count: 7,
                node_count: 1,
                vertex_count: 3,
                material_run_count: runs.len() as u32,
                bvh_scale: [1e-4; 3],
                ..Default::default()
            };
            encode(&header, &nodes, &vertices, &tris, runs, &[], &[])
        };
        let payload = chunk(&runs);
        let g = GeometryChunk::parse(&payload).unwrap();
        let materials: Vec<u32> = (0..7).map(|t| g.material(t)).collect();
        assert_eq!(materials, [4, 4, 7, 7, 7, 4, 9]);
        let run = |first, material| MaterialRun { first, material };
        for bad in [
            vec![],
            vec![run(1, 4)],
            vec![run(0, 4), run(3, 5), run(3, 6)],
            vec![run(0, 4), run(7, 5)],
        ] {
            let err = GeometryChunk::parse(&chunk(&bad)).unwrap_err();
            assert!(err.contains("material runs"), "{bad:?}: {err}");
        }
    }
}
