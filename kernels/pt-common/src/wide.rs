//! A four-wide BVH over a chunk's binary one, for scenes of one geometry chunk.
//!
//! The chunk format stores a binary BVH with quantized boxes (what the GPU twin walks too).
//! A search through it takes a box test per level; collapsing every other level gives nodes
//! of up to four children whose boxes are tested together in one 4-wide vector, half the
//! levels, and half the stack traffic. The collapsed tree keeps the binary tree's leaves, so
//! the triangles are tested by the same leaf code ([`GeometryChunk`]'s), with the same
//! float operations, and a search finds the same distance; only between triangles at exactly
//! the same distance may the other one win, by visiting order.
//!
//! Building it costs a pass over the chunk's nodes, once per kernel, and its f32 boxes take
//! about twice the binary nodes' bytes (0.6x the chunk's payload on a test soup).
//! [`crate::geometry::CheckedChunks`] builds it only when the scene has a single geometry
//! chunk (every small scene: at most one chunk's worth, 16 MiB by default), which stays
//! resident, so the tree is made once, and a chunk is always searched the same way: images
//! stay the same whatever the threads, the cache or the engine (the in-core engine builds it
//! by the same rule).

use crate::geometry::{BvhNode, GeometryChunk, Hit, MAX_BVH_DEPTH};
use glam::{Vec3, Vec4};
use std::mem::MaybeUninit;

/// A child reference: a node of the wide tree, or (with this bit) a leaf of the binary one.
const LEAF: u32 = 1 << 31;

/// Up to four children's boxes, structure of arrays, and what each child is.
#[derive(Clone, Copy, Debug)]
struct Node4 {
    /// Lower corners' x, y, z; one child per lane.
    lo: [Vec4; 3],
    /// Upper corners.
    hi: [Vec4; 3],
    /// Children: a `Node4` index, or `LEAF |` a binary node index.
    child: [u32; 4],
    /// Children in use (lanes past it are never entered).
    count: u32,
}

/// The four-wide tree of one chunk (see the module docs).
#[derive(Debug)]
pub struct WideBvh {
    nodes: Vec<Node4>,
}

/// A ray prepared for the four-wide box tests: origin and clamped inverse direction per
/// axis, each in all four lanes.
struct Ray4 {
    org: [Vec4; 3],
    inv: [Vec4; 3],
}

/// As `geometry::INV_DIR_LIMIT`: finite, so `(bound - org) * inv` is never NaN.
const INV_DIR_LIMIT: f32 = 1e20;

impl Ray4 {
    fn new(org: Vec3, dir: Vec3) -> Ray4 {
        let inv = (Vec3::ONE / dir).clamp(Vec3::splat(-INV_DIR_LIMIT), Vec3::splat(INV_DIR_LIMIT));
        Ray4 {
            org: [org.x, org.y, org.z].map(Vec4::splat),
            inv: [inv.x, inv.y, inv.z].map(Vec4::splat),
        }
    }

    /// Per lane: the entry distance into the child's box, and whether the ray meets it
    /// within `[0, t_max]` (a bit per lane, lanes past `count` clear).
    #[inline(always)]
    fn enter(&self, n: &Node4, t_max: f32) -> (u32, Vec4) {
        let mut near = Vec4::ZERO;
        let mut far = Vec4::splat(t_max);
        for a in 0..3 {
            let t0 = (n.lo[a] - self.org[a]) * self.inv[a];
            let t1 = (n.hi[a] - self.org[a]) * self.inv[a];
            near = near.max(t0.min(t1));
            far = far.min(t0.max(t1));
        }
        let lanes = (1u32 << n.count) - 1;
        (near.cmple(far).bitmask() & lanes, near)
    }
}

/// Search stack: a child reference and its entry distance.
const STACK: usize = 3 * MAX_BVH_DEPTH + 4;

impl WideBvh {
    /// The wide tree of `chunk`'s BVH, or `None` when its root is a leaf.
    pub fn of(chunk: &GeometryChunk<'_>) -> Option<WideBvh> {
        let root = chunk.nodes.first()?;
        if root.prim_count() > 0 {
            return None;
        }
        let frame = chunk.frame();
        let mut nodes = Vec::with_capacity(chunk.nodes.len() / 3 + 1);
        // (binary inner node, wide slot to fill), parents before children.
        let mut todo = vec![(0u32, 0usize)];
        nodes.push(node_placeholder());
        while let Some((inner, slot)) = todo.pop() {
            // The node's children, then the largest inner one among them replaced by its
            // own two until there are four or only leaves.
            let first = chunk.nodes[inner as usize].first();
            let mut kids = vec![first, first + 1];
            while kids.len() < 4 {
                let area = |i: u32| {
                    let (lo, hi) = frame.dequantize(&chunk.nodes[i as usize]);
                    let d = hi - lo;
                    d.x * d.y + d.y * d.z + d.z * d.x
                };
                let Some((at, _)) = kids
                    .iter()
                    .enumerate()
                    .filter(|(_, &k)| chunk.nodes[k as usize].prim_count() == 0)
                    .max_by(|a, b| area(*a.1).total_cmp(&area(*b.1)))
                else {
                    break;
                };
                let open = chunk.nodes[kids[at] as usize].first();
                kids.splice(at..=at, [open, open + 1]);
            }
            let mut node = Node4 {
                lo: [Vec4::splat(f32::INFINITY); 3],
                hi: [Vec4::splat(f32::NEG_INFINITY); 3],
                child: [0; 4],
                count: kids.len() as u32,
            };
            for (lane, &k) in kids.iter().enumerate() {
                let n: &BvhNode = &chunk.nodes[k as usize];
                let (lo, hi) = frame.dequantize(n);
                for a in 0..3 {
                    node.lo[a][lane] = lo[a];
                    node.hi[a][lane] = hi[a];
                }
                node.child[lane] = if n.prim_count() > 0 {
                    LEAF | k
                } else {
                    nodes.push(node_placeholder());
                    todo.push((k, nodes.len() - 1));
                    (nodes.len() - 1) as u32
                };
            }
            nodes[slot] = node;
        }
        Some(WideBvh { nodes })
    }

    /// Bytes the tree takes.
    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Node4>()
    }

    /// The closest hit in `chunk` (the chunk this tree was built from) with `0 < t <= t_max`.
    pub fn closest_hit(
        &self,
        chunk: &GeometryChunk<'_>,
        org: Vec3,
        dir: Vec3,
        t_max: f32,
    ) -> Option<Hit> {
        let ray = Ray4::new(org, dir);
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        // Uninitialized: zeroing it would cost as much as a short search.
        let mut stack = [const { MaybeUninit::<(u32, f32)>::uninit() }; STACK];
        let mut top = 0;
        let mut current = (0u32, 0.0f32);
        loop {
            let (r, t) = current;
            if t <= limit {
                if r & LEAF != 0 {
                    let leaf = &chunk.nodes[(r & !LEAF) as usize];
                    chunk.leaf_closest_hit(leaf, org, dir, &mut best, &mut limit);
                } else {
                    let node = &self.nodes[r as usize];
                    let (mut met, near) = ray.enter(node, limit);
                    // The children met, farthest first: all but the nearest wait on the
                    // stack (the farthest deepest), the nearest is searched next.
                    let mut order = [(0u32, 0.0f32); 4];
                    let mut n = 0;
                    while met != 0 {
                        let lane = met.trailing_zeros() as usize;
                        met &= met - 1;
                        let entry = (node.child[lane], near[lane]);
                        let mut i = n;
                        while i > 0 && order[i - 1].1 < entry.1 {
                            order[i] = order[i - 1];
                            i -= 1;
                        }
                        order[i] = entry;
                        n += 1;
                    }
                    if n > 0 {
                        for &e in &order[..n - 1] {
                            stack[top].write(e);
                            top += 1;
                        }
                        current = order[n - 1];
                        continue;
                    }
                }
            }
            if top == 0 {
                return best;
            }
            top -= 1;
            // SAFETY: slots below the stack top were written above.
            current = unsafe { stack[top].assume_init() };
        }
    }

    /// Whether any triangle of `chunk` (the chunk this tree was built from) is hit with
    /// `0 < t < t_max`.
    pub fn any_hit(&self, chunk: &GeometryChunk<'_>, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let ray = Ray4::new(org, dir);
        let mut stack = [const { MaybeUninit::<u32>::uninit() }; STACK];
        let mut top = 0;
        let mut current = 0u32;
        loop {
            if current & LEAF != 0 {
                let leaf = &chunk.nodes[(current & !LEAF) as usize];
                if chunk.leaf_any_hit(leaf, org, dir, t_max) {
                    return true;
                }
            } else {
                let node = &self.nodes[current as usize];
                let (mut met, _) = ray.enter(node, t_max);
                if met != 0 {
                    let lane = met.trailing_zeros() as usize;
                    met &= met - 1;
                    current = node.child[lane];
                    while met != 0 {
                        let other = met.trailing_zeros() as usize;
                        met &= met - 1;
                        stack[top].write(node.child[other]);
                        top += 1;
                    }
                    continue;
                }
            }
            if top == 0 {
                return false;
            }
            top -= 1;
            // SAFETY: slots below the stack top were written above.
            current = unsafe { stack[top].assume_init() };
        }
    }
}

fn node_placeholder() -> Node4 {
    Node4 {
        lo: [Vec4::ZERO; 3],
        hi: [Vec4::ZERO; 3],
        child: [0; 4],
        count: 0,
    }
}
