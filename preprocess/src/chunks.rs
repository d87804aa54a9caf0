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

/// A built tree, nodes parents first, and the order of the references its leaves index.
type Tree = (Vec<BuiltNode>, Vec<u32>);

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
    let (nodes, order) = match built_by_obvhs(count, &bounds, bvh_params(count))? {
        Some(built) => built,
        // PLOC can stack overlapping slivers deeper than traversal's stack; a median split
        // traces such input more slowly but cannot.
        None => {
            let boxes: Vec<Aabb> = (0..count).map(&bounds).collect();
            median_split(&boxes, bvh_params(count).max_prims_per_leaf as usize)
        }
    };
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
    let mut vertices: Vec<[f32; 3]> = Vec::new();
    let mut vertex_of: HashMap<[u32; 3], u32> = HashMap::new();
    let mut tris = Vec::with_capacity(order.len());
    let mut materials = Vec::with_capacity(order.len());
    let mut attr_index = Vec::with_capacity(order.len());
    let mut attrs = Vec::new();
    for &i in &order {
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

/// The tree obvhs builds over the `count` references' bounds, nodes parents first, and its
/// order of the references; `None` where it is deeper than traversal can follow
/// ([`MAX_BVH_DEPTH`]).
fn built_by_obvhs(
    count: usize,
    bounds: impl Fn(usize) -> Aabb,
    params: BvhBuildParams,
) -> Result<Option<Tree>, String> {
    let prims: Vec<Bounded> = (0..count)
        .map(|i| {
            let b = bounds(i);
            Bounded(obvhs::aabb::Aabb::new(
                Vec3A::from(b.min),
                Vec3A::from(b.max),
            ))
        })
        .collect();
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
    if bvh_depth(&nodes) > MAX_BVH_DEPTH {
        return Ok(None);
    }
    Ok(Some((nodes, bvh.primitive_indices)))
}

/// A tree over `boxes` split at the median centre along the longest axis of the centres,
/// down to leaves of at most `leaf` references: its depth is at most log2 of the count, so
/// it exists for any input. Nodes parents first, and the order of the references.
fn median_split(boxes: &[Aabb], leaf: usize) -> Tree {
    let leaf = leaf.max(1);
    let centre = |i: u32| {
        let b = &boxes[i as usize];
        (b.min + b.max) * 0.5
    };
    let mut order: Vec<u32> = (0..boxes.len() as u32).collect();
    let mut nodes = vec![BuiltNode {
        min: glam::Vec3::ZERO,
        max: glam::Vec3::ZERO,
        prim_count: 0,
        first: 0,
    }];
    let mut pending = vec![(0usize, 0usize, boxes.len())];
    while let Some((node, start, end)) = pending.pop() {
        let refs = &mut order[start..end];
        let (mut min, mut max) = (glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY);
        let (mut cmin, mut cmax) = (glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY);
        for &i in refs.iter() {
            let b = &boxes[i as usize];
            min = min.min(b.min);
            max = max.max(b.max);
            cmin = cmin.min(centre(i));
            cmax = cmax.max(centre(i));
        }
        nodes[node].min = min;
        nodes[node].max = max;
        if refs.len() <= leaf {
            nodes[node].prim_count = refs.len() as u32;
            nodes[node].first = start as u32;
            continue;
        }
        let axis = (cmax - cmin).max_position();
        let half = refs.len() / 2;
        refs.select_nth_unstable_by(half, |&a, &b| centre(a)[axis].total_cmp(&centre(b)[axis]));
        let child = nodes.len();
        nodes[node].first = child as u32;
        nodes.extend([nodes[node]; 2]);
        pending.push((child, start, start + half));
        pending.push((child + 1, start + half, end));
    }
    (nodes, order)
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

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;
    use pt_common::items::Ray;

    /// A disk of `n` rim corners split as a fan from corner 0: slivers that all overlap.
    fn fan_of_disk(n: usize) -> Vec<[Vec3; 3]> {
        let rim = |i: usize| {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            Vec3::new(a.cos(), a.sin(), 0.0)
        };
        (1..n - 1).map(|j| [rim(0), rim(j), rim(j + 1)]).collect()
    }

    fn bounds_of(t: &[Vec3; 3]) -> Aabb {
        Aabb {
            min: t[0].min(t[1]).min(t[2]),
            max: t[0].max(t[1]).max(t[2]),
        }
    }

    #[test]
    fn a_fan_of_slivers_builds_a_chunk_that_finds_every_hit() {
        let tris = fan_of_disk(2000);
        let bounds = |i: usize| bounds_of(&tris[i]);
        // The case the median split is for: PLOC's tree of this fan is too deep to follow.
        assert!(built_by_obvhs(tris.len(), bounds, bvh_params(tris.len()))
            .unwrap()
            .is_none());
        let cell = Aabb {
            min: Vec3::new(-1.0, -1.0, -1.0),
            max: Vec3::ONE,
        };
        let (payload, _) = encode(&cell, tris.len(), bounds, |i| ChunkTri {
            p: tris[i].map(|v| v.to_array()),
            material: 0,
            attr: None,
        })
        .unwrap()
        .expect("a chunk");
        let chunk = geometry::GeometryChunk::parse(&payload).unwrap();
        for k in 0..200 {
            let a = k as f32 * 0.7;
            let r = 0.98 * (k as f32 / 200.0).sqrt();
            let ray = Ray {
                org: [r * a.cos(), r * a.sin(), 2.0],
                dir: [0.0, 0.0, -1.0],
                ..Default::default()
            };
            let hit = chunk
                .closest_hit(&ray, f32::INFINITY)
                .expect("inside the disk");
            assert!((hit.t - 2.0).abs() < 1e-5, "t {}", hit.t);
            assert!(chunk.any_hit(&ray, f32::INFINITY));
        }
        let outside = Ray {
            org: [1.01, 0.0, 2.0],
            dir: [0.0, 0.0, -1.0],
            ..Default::default()
        };
        assert!(chunk.closest_hit(&outside, f32::INFINITY).is_none());
    }

    #[test]
    fn the_median_split_is_shallow_and_holds_every_reference_once() {
        let tris = fan_of_disk(5000);
        let boxes: Vec<Aabb> = tris.iter().map(bounds_of).collect();
        let (nodes, order) = median_split(&boxes, 2);
        assert!(bvh_depth(&nodes) <= 13, "depth {}", bvh_depth(&nodes));
        let mut seen = vec![false; boxes.len()];
        for n in nodes.iter().filter(|n| n.prim_count > 0) {
            assert!(n.prim_count <= 2);
            for &i in &order[n.first as usize..(n.first + n.prim_count) as usize] {
                assert!(!seen[i as usize]);
                seen[i as usize] = true;
                let b = &boxes[i as usize];
                assert!(n.min.cmple(b.min).all() && n.max.cmpge(b.max).all());
            }
        }
        assert!(seen.iter().all(|&s| s));
        for n in nodes.iter().filter(|n| n.prim_count == 0) {
            assert!(n.first as usize > 0 && (n.first as usize) + 1 < nodes.len());
        }
    }
}
