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

use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use std::mem::{size_of, size_of_val};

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

pub(super) const VERTEX_INDEX_BITS: u32 = 21;

pub(super) const VERTEX_INDEX_MASK: u32 = (1 << VERTEX_INDEX_BITS) - 1;

/// Quantization steps per axis of a [`BvhFrame`].
pub(super) const STEPS: u16 = u16::MAX;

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
    #[inline]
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
    #[inline]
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
pub(super) fn exact(origin: f32, q: u16, scale: f32) -> f64 {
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

pub(super) fn section<'a, T: Pod>(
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
pub(super) fn links_in_range(nodes: &[BvhNode], tri_count: usize) -> bool {
    let (Ok(len), Ok(tris)) = (u32::try_from(nodes.len()), u32::try_from(tri_count)) else {
        return false;
    };
    (0..len)
        .zip(nodes)
        .fold(true, |ok, (i, n)| ok & link_in_range(i, n, len, tris))
}

/// Node `i`'s link, of `len` nodes over `tris` triangles, as [`links_in_range`] checks it.
#[inline(always)]
pub(super) fn link_in_range(i: u32, n: &BvhNode, len: u32, tris: u32) -> bool {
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
pub(super) fn indices_in_range(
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
