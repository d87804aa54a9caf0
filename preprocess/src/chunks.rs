//! One cell's geometry chunk: a BVH (obvhs PLOC builder) over the cell's triangle references,
//! with triangles reordered so that leaves index them directly, encoded in the layout of
//! `pt_common::geometry`.

use crate::partition::Aabb;
use glam::Vec3A;
use obvhs::{bvh2::builder::build_bvh2, Boundable, BvhBuildParams};
use pt_common::geometry::{
    self, BvhFrame, BvhNode, GeomHeader, TriAttr, TriGeom, GEOM_MAGIC, GEOM_VERSION, MAX_BVH_DEPTH,
    MAX_LEAF_TRIANGLES, MAX_LINK_INDEX, MAX_VERTICES, NO_ATTR,
};
use std::collections::HashMap;

struct Bounded(obvhs::aabb::Aabb);

impl Boundable for Bounded {
    fn aabb(&self) -> obvhs::aabb::Aabb {
        self.0
    }
}

/// Bytes a chunk needs per triangle reference, roughly (triangle, its share of the vertices,
/// attributes, BVH nodes); used to size cells before the exact size is known.
pub fn estimated_bytes_per_ref(attr_fraction: f64) -> f64 {
    24.0 + 8.0 + 68.0 * attr_fraction + 12.0
}

/// A chunk payload and the boxes of its BVH a few levels below the root.
pub type Encoded = (Vec<u8>, Vec<pt_common::scene::BoxBounds>);

/// A BVH node as built, its box exact; quantized last.
#[derive(Clone, Copy)]
struct BuiltNode {
    min: glam::Vec3,
    max: glam::Vec3,
    prim_count: u32,
    first: u32,
}

/// A triangle reference as a chunk stores it, before its vertices are shared.
pub struct ChunkTri {
    /// Corners, counter-clockwise.
    pub p: [[f32; 3]; 3],
    /// Material index.
    pub material: u32,
    /// Vertex normals and texture coordinates, if any.
    pub attr: Option<TriAttr>,
}

/// Chunks of more triangles than this take larger leaves (see [`bvh_params`]).
const LARGE_CHUNK_TRIANGLES: usize = 65536;

/// The BVH builder's settings for a chunk of `count` triangles: reinsertion (the pass that
/// repairs PLOC's poorest subtrees, the big quality win on scenes of large overlapping
/// triangles such as the Cornell box) over the whole tree for small chunks, capped at about
/// 64K candidate nodes for large ones so preprocessing time stays linear; leaves of at most
/// two triangles in small chunks, and in large ones up to eight, with the collapse pass
/// pricing a node visit at twice obvhs's default so that it makes them. Large chunks are
/// what out-of-core scenes are made of, and their bytes are read again and again: larger
/// leaves take fewer nodes per triangle and fewer chunk bytes (docs/benchmarks.md, "Larger
/// leaves in large chunks"); while on a small scene such as the Cornell box two per leaf is
/// faster than four.
fn bvh_params(count: usize) -> BvhBuildParams {
    let mut params = BvhBuildParams::medium_build();
    params.reinsertion_batch_ratio = (65536.0 / count as f32).clamp(0.05, 1.0);
    if count > LARGE_CHUNK_TRIANGLES {
        params.max_prims_per_leaf = 8;
        params.collapse_traversal_cost =
            2.0 * BvhBuildParams::medium_build().collapse_traversal_cost;
    } else {
        params.max_prims_per_leaf = 2;
    }
    params
}

/// Builds and encodes the chunk payload of `cell` holding `count` triangle references, and
/// returns it with the boxes of its BVH a few levels below the root (which together hold
/// every reference's bounds: the cell's `geometry` in the scene); `bounds(i)` is the bounds
/// of reference `i`'s part inside the cell and `tri(i)` its triangle. Corners with the same
/// position bits become one vertex. References are asked for by index so that no second copy
/// of the cell's triangles is held. `None`: the triangles have more distinct corners than a
/// chunk can index ([`MAX_VERTICES`]), and the cell must be split.
pub fn encode(
    cell: &Aabb,
    count: usize,
    bounds: impl Fn(usize) -> Aabb,
    tri: impl Fn(usize) -> ChunkTri,
) -> Result<Option<Encoded>, String> {
    if count == 0 {
        return Err("a geometry chunk needs at least one triangle".into());
    }
    let prims: Vec<Bounded> = (0..count)
        .map(|i| {
            let b = bounds(i);
            Bounded(obvhs::aabb::Aabb::new(
                Vec3A::from(b.min),
                Vec3A::from(b.max),
            ))
        })
        .collect();
    let params = bvh_params(count);
    let bvh = build_bvh2(&prims, params, &mut Default::default());
    drop(prims);
    let mut nodes: Vec<BuiltNode> = bvh
        .nodes
        .iter()
        .map(|n| BuiltNode {
            min: n.aabb.min.into(),
            prim_count: n.prim_count,
            max: n.aabb.max.into(),
            first: n.first_index,
        })
        .collect();
    if nodes.is_empty() {
        return Err("the BVH builder returned no nodes".into());
    }
    // Single-primitive BVHs may come back as a lone leaf; make sure the root is well formed.
    if nodes.len() == 1 && nodes[0].prim_count == 0 {
        nodes[0].prim_count = count as u32;
        nodes[0].first = 0;
    }
    let nodes = parents_first(&nodes);
    let depth = bvh_depth(&nodes);
    if depth > MAX_BVH_DEPTH {
        return Err(format!("BVH depth {depth} exceeds {MAX_BVH_DEPTH}"));
    }
    if nodes.len() > MAX_LINK_INDEX as usize || count > MAX_LINK_INDEX as usize {
        return Err(format!(
            "{} BVH nodes over {count} triangles: a chunk holds at most {MAX_LINK_INDEX} of either",
            nodes.len()
        ));
    }
    if let Some(n) = nodes.iter().find(|n| n.prim_count > MAX_LEAF_TRIANGLES) {
        return Err(format!(
            "a BVH leaf of {} triangles (at most {MAX_LEAF_TRIANGLES})",
            n.prim_count
        ));
    }
    let boxes = geometry_boxes(&nodes);
    let frame = BvhFrame::around(nodes[0].min, nodes[0].max);
    let nodes: Vec<BvhNode> = nodes
        .iter()
        .map(|n| {
            let (qmin, qmax) = frame.quantize(n.min, n.max);
            BvhNode::new(qmin, qmax, n.first, n.prim_count)
        })
        .collect();
    let order = &bvh.primitive_indices;
    let mut vertices: Vec<[f32; 3]> = Vec::new();
    let mut vertex_of: HashMap<[u32; 3], u32> = HashMap::new();
    let mut tris = Vec::with_capacity(order.len());
    let mut materials = Vec::with_capacity(order.len());
    let mut attr_index = Vec::with_capacity(order.len());
    let mut attrs = Vec::new();
    for &i in order {
        let t = tri(i as usize);
        let v = t.p.map(|p| {
            *vertex_of.entry(p.map(f32::to_bits)).or_insert_with(|| {
                vertices.push(p);
                vertices.len() as u32 - 1
            })
        });
        attr_index.push(match t.attr {
            Some(a) => {
                attrs.push(a);
                attrs.len() as u32 - 1
            }
            None => NO_ATTR,
        });
        tris.push(v);
        materials.push(t.material);
    }
    drop(vertex_of);
    if vertices.len() > MAX_VERTICES {
        return Ok(None);
    }
    let tris: Vec<TriGeom> = tris.into_iter().map(TriGeom::new).collect();
    let material_runs = geometry::material_runs(materials);
    // With attributes on none or on all of the triangles, record t is triangle t's: no index.
    if attrs.is_empty() || attrs.len() == tris.len() {
        attr_index.clear();
    }
    let header = GeomHeader {
        magic: GEOM_MAGIC,
        version: GEOM_VERSION,
        tri_count: tris.len() as u32,
        attr_count: attrs.len() as u32,
        node_count: nodes.len() as u32,
        vertex_count: vertices.len() as u32,
        attr_index_count: attr_index.len() as u32,
        material_run_count: material_runs.len() as u32,
        cell_min: cell.min.into(),
        cell_max: cell.max.into(),
        bvh_origin: frame.origin.into(),
        bvh_scale: frame.scale.into(),
        ..Default::default()
    };
    let payload = geometry::encode(
        &header,
        &nodes,
        &vertices,
        &tris,
        &material_runs,
        &attr_index,
        &attrs,
    );
    geometry::GeometryChunk::parse(&payload).map_err(|e| format!("built an invalid chunk: {e}"))?;
    Ok(Some((payload, boxes)))
}

/// Levels below the root whose node boxes stand for a chunk's geometry in the scene. Deeper
/// boxes leave out more empty space but cost more tests per cell in every queue filter: on
/// a generated scene larger than memory, 5 levels read less and ran faster than 3 or none,
/// and 7 read a little less again but ran slower; with the boxes tested four at a time, 6
/// levels are within noise of 5 and 7 cost more (docs/benchmarks.md, "Settings chosen by
/// measurement"; `tests/bench/geometry-depth.py`).
const GEOMETRY_BOX_DEPTH: usize = 5;

/// The exact boxes of the nodes `GEOMETRY_BOX_DEPTH` levels below the root (and of the leaves
/// above that level): at most 32 boxes that together hold every reference's bounds.
fn geometry_boxes(nodes: &[BuiltNode]) -> Vec<pt_common::scene::BoxBounds> {
    let mut out = Vec::new();
    let mut stack = vec![(0usize, 0usize)];
    while let Some((i, depth)) = stack.pop() {
        let n = &nodes[i];
        if n.prim_count > 0 || depth == GEOMETRY_BOX_DEPTH {
            out.push([n.min.into(), n.max.into()]);
        } else {
            stack.push((n.first as usize + 1, depth + 1));
            stack.push((n.first as usize, depth + 1));
        }
    }
    out
}

/// The same tree with every node's children stored after it (in pairs), which the chunk
/// format requires so that a reader can prove traversal terminates.
fn parents_first(nodes: &[BuiltNode]) -> Vec<BuiltNode> {
    let mut out = vec![nodes[0]];
    let mut queue = vec![(0usize, 0usize)];
    while let Some((old, new)) = queue.pop() {
        let n = nodes[old];
        if n.prim_count == 0 {
            let c = out.len();
            out.push(nodes[n.first as usize]);
            out.push(nodes[n.first as usize + 1]);
            out[new].first = c as u32;
            queue.push((n.first as usize, c));
            queue.push((n.first as usize + 1, c + 1));
        }
    }
    out
}

fn bvh_depth(nodes: &[BuiltNode]) -> usize {
    let mut max = 0;
    let mut stack = vec![(0usize, 0usize)];
    while let Some((i, d)) = stack.pop() {
        max = max.max(d);
        let n = &nodes[i];
        if n.prim_count == 0 {
            stack.push((n.first as usize, d + 1));
            stack.push((n.first as usize + 1, d + 1));
        }
    }
    max
}
