//! The geometry chunk: one cell of the top-level partition, its triangles and a BVH over
//! them, in a flat layout that both the CPU kernels and a WGSL kernel can traverse.
//!
//! Payload layout (all little-endian, every record a whole number of 32-bit words):
//!
//! | section | count | record |
//! |---|---|---|
//! | [`GeomHeader`] | 1 | 64 bytes: magic, version, counts, cell bounds |
//! | [`BvhNode`] | `node_count` | 32 bytes; node 0 is the root |
//! | vertices | `vertex_count` | 12 bytes: a position, `[f32; 3]` |
//! | [`TriGeom`] | `tri_count` | 24 bytes: three vertex indices, material, light pdf, attributes |
//! | [`TriAttr`] | `attr_count` | 68 bytes: vertex normals and texture coordinates |
//!
//! A leaf node (`prim_count > 0`) covers triangles `first .. first + prim_count`; an inner
//! node's children are nodes `first` and `first + 1`. A triangle referenced by several cells
//! is stored in each, with its vertices. Triangles index a vertex table instead of carrying
//! their corners (24 + about 6 bytes per triangle of a mesh instead of 48): chunk bytes are
//! what an out-of-core render reads again and again, so they are kept small. The edges the
//! intersection test needs are computed on the fly, `p1 - p0` and `p2 - p0`, the same f32
//! operations the format stored before, so hits are bit-identical.

use crate::items::Ray;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use std::mem::{size_of, size_of_val, MaybeUninit};

/// `GeomHeader::magic`.
pub const GEOM_MAGIC: u32 = u32::from_le_bytes(*b"GEOM");
/// `GeomHeader::version`.
pub const GEOM_VERSION: u32 = 2;
/// Deepest BVH (root = depth 0) a chunk may hold; preprocess guarantees it and traversal's
/// fixed-size stack relies on it.
pub const MAX_BVH_DEPTH: usize = 126;
/// `TriGeom::attr` of a triangle without attributes.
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
    /// Reserved, zero.
    pub reserved: [u32; 2],
    /// The cell's lower corner.
    pub cell_min: [f32; 3],
    /// Reserved, zero.
    pub reserved2: u32,
    /// The cell's upper corner.
    pub cell_max: [f32; 3],
    /// Reserved, zero.
    pub reserved3: u32,
}

/// A BVH2 node.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BvhNode {
    /// Bounds, lower corner.
    pub min: [f32; 3],
    /// 0 for an inner node, else the number of triangles in the leaf.
    pub prim_count: u32,
    /// Bounds, upper corner.
    pub max: [f32; 3],
    /// First child (inner) or first triangle (leaf).
    pub first: u32,
}

/// A triangle: its corners as indices into the chunk's vertices (counter-clockwise side is
/// the front), material and attributes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TriGeom {
    /// Vertex indices of corners 0, 1, 2.
    pub v: [u32; 3],
    /// Material index.
    pub material: u32,
    /// Light-selection probability divided by area, for emitters (else 0).
    pub light_pdf_area: f32,
    /// Index of its [`TriAttr`], or [`NO_ATTR`].
    pub attr: u32,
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
    /// Attributes.
    pub attrs: &'a [TriAttr],
}

/// Serializes a chunk payload from its parts (the header's counts must match them).
pub fn encode(
    header: &GeomHeader,
    nodes: &[BvhNode],
    vertices: &[[f32; 3]],
    tris: &[TriGeom],
    attrs: &[TriAttr],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(
        size_of::<GeomHeader>()
            + size_of_val(nodes)
            + size_of_val(vertices)
            + size_of_val(tris)
            + size_of_val(attrs),
    );
    out.extend_from_slice(bytemuck::bytes_of(header));
    out.extend_from_slice(bytemuck::cast_slice(nodes));
    out.extend_from_slice(bytemuck::cast_slice(vertices));
    out.extend_from_slice(bytemuck::cast_slice(tris));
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

impl<'a> GeometryChunk<'a> {
    /// Views a payload, checking magic, version, sizes and index ranges.
    pub fn parse(payload: &'a [u8]) -> Result<Self, String> {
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
        let attrs = section::<TriAttr>(payload, &mut at, header.attr_count as usize, "attributes")?;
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
        for (i, n) in nodes.iter().enumerate() {
            let ok = if n.prim_count == 0 {
                (n.first as usize) > i && (n.first as usize + 1) < nodes.len()
            } else {
                n.first as usize + n.prim_count as usize <= tris.len()
            };
            if !ok {
                return Err(format!("geometry chunk BVH node {i} points out of range"));
            }
        }
        if let Some(t) = tris
            .iter()
            .find(|t| t.attr != NO_ATTR && t.attr as usize >= attrs.len())
        {
            return Err(format!(
                "geometry chunk triangle attribute index {} out of range",
                t.attr
            ));
        }
        if let Some(i) = tris
            .iter()
            .flat_map(|t| t.v)
            .find(|&i| i as usize >= vertices.len())
        {
            return Err(format!(
                "geometry chunk triangle vertex index {i} out of range ({} vertices)",
                vertices.len()
            ));
        }
        Ok(GeometryChunk {
            header,
            nodes,
            vertices,
            tris,
            attrs,
        })
    }

    /// Views a payload checking only its header and section sizes, not the BVH's indices:
    /// for callers that must not touch every page up front (a bad index is then a bounds
    /// panic, never undefined behaviour).
    pub fn parse_lazy(payload: &'a [u8]) -> Result<Self, String> {
        let mut at = 0;
        let header: &GeomHeader = &section::<GeomHeader>(payload, &mut at, 1, "header")?[0];
        if header.magic != GEOM_MAGIC || header.version != GEOM_VERSION {
            return Err("not a geometry chunk of this version".into());
        }
        let nodes = section::<BvhNode>(payload, &mut at, header.node_count as usize, "BVH nodes")?;
        let vertices =
            section::<[f32; 3]>(payload, &mut at, header.vertex_count as usize, "vertices")?;
        let tris = section::<TriGeom>(payload, &mut at, header.tri_count as usize, "triangles")?;
        let attrs = section::<TriAttr>(payload, &mut at, header.attr_count as usize, "attributes")?;
        Ok(GeometryChunk {
            header,
            nodes,
            vertices,
            tris,
            attrs,
        })
    }

    /// Triangle `tri`'s corner 0 and edges.
    #[inline(always)]
    pub fn corners(&self, tri: &TriGeom) -> Corners {
        let p0 = Vec3::from(self.vertices[tri.v[0] as usize]);
        Corners {
            p0,
            e1: Vec3::from(self.vertices[tri.v[1] as usize]) - p0,
            e2: Vec3::from(self.vertices[tri.v[2] as usize]) - p0,
        }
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
}

impl CheckedChunks {
    /// For a scene of `chunks` chunks.
    pub fn new(chunks: usize) -> CheckedChunks {
        CheckedChunks {
            checked: (0..chunks)
                .map(|_| std::sync::atomic::AtomicBool::new(false))
                .collect(),
        }
    }

    /// The view of chunk `id`'s payload, fully checked the first time.
    pub fn view<'a>(&self, id: u32, payload: &'a [u8]) -> Result<GeometryChunk<'a>, String> {
        use std::sync::atomic::Ordering::{Acquire, Release};
        let flag = self
            .checked
            .get(id as usize)
            .ok_or_else(|| format!("chunk {id} is out of range"))?;
        if flag.load(Acquire) {
            return GeometryChunk::parse_lazy(payload);
        }
        let chunk = GeometryChunk::parse(payload).map_err(|e| format!("chunk {id}: {e}"))?;
        flag.store(true, Release);
        Ok(chunk)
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

/// A ray prepared for box tests.
#[derive(Clone, Copy)]
struct BoxRay {
    org: [f32; 3],
    inv: [f32; 3],
}

impl BoxRay {
    /// `dir`'s inverse is clamped to finite values (a zero component gives `±f32::MAX`), so
    /// `(bound - org) * inv` is never `0 * inf = NaN`: the box test can then use plain
    /// compare-and-select min/max, one instruction each, instead of `f32::min`'s NaN rules.
    #[inline]
    fn new(org: Vec3, dir: Vec3) -> BoxRay {
        let inv = inv_dir(dir).clamp(Vec3::splat(-f32::MAX), Vec3::splat(f32::MAX));
        BoxRay {
            org: org.into(),
            inv: inv.into(),
        }
    }

    /// The entry distance into `n`'s box when the ray meets it within `[0, t_max]`, written
    /// per axis so it stays in registers.
    #[inline(always)]
    fn enter(&self, n: &BvhNode, t_max: f32) -> Option<f32> {
        let mut t0 = 0.0f32;
        let mut t1 = t_max;
        for a in 0..3 {
            let lo = (n.min[a] - self.org[a]) * self.inv[a];
            let hi = (n.max[a] - self.org[a]) * self.inv[a];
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

impl GeometryChunk<'_> {
    /// The closest triangle hit with `0 < t <= t_max`. Ties keep the first triangle in
    /// traversal order, which is fixed by the chunk, so the answer is deterministic.
    pub fn closest_hit(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        let (org, dir) = (Vec3::from(ray.org), Vec3::from(ray.dir));
        let br = BoxRay::new(org, dir);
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
                if node.prim_count > 0 {
                    for i in node.first..node.first + node.prim_count {
                        let c = self.corners(&self.tris[i as usize]);
                        if let Some((t, b1, b2)) = intersect(&c, org, dir) {
                            if t > 0.0 && t <= limit && best.is_none_or(|b| t < b.t) {
                                best = Some(Hit { t, tri: i, b1, b2 });
                                limit = t;
                            }
                        }
                    }
                } else {
                    let (a, b) = (node.first, node.first + 1);
                    let ta = br.enter(&self.nodes[a as usize], limit);
                    let tb = br.enter(&self.nodes[b as usize], limit);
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
        let br = BoxRay::new(org, dir);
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
            if node.prim_count > 0 {
                for i in node.first..node.first + node.prim_count {
                    let c = self.corners(&self.tris[i as usize]);
                    if let Some((t, _, _)) = intersect(&c, org, dir) {
                        if t > 0.0 && t < t_max {
                            return true;
                        }
                    }
                }
            } else {
                let (a, b) = (node.first, node.first + 1);
                let ha = br.enter(&self.nodes[a as usize], t_max).is_some();
                let hb = br.enter(&self.nodes[b as usize], t_max).is_some();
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
