//! An eight-wide BVH over a chunk's binary one, for scenes of one geometry chunk.
//!
//! The chunk format stores a binary BVH with quantized boxes (what the GPU twin walks too).
//! A search through it takes a box test per level; collapsing two of every three levels gives
//! nodes of up to eight children whose boxes are tested together in one 8-wide vector (AVX2
//! where the build enables it), a third of the levels and of the stack traffic. The collapsed
//! tree keeps the binary tree's leaves, so the triangles are tested by the same leaf code
//! ([`GeometryChunk`]'s), with the same float operations, and a search finds the same
//! distance; only between triangles at exactly the same distance may the other one win, by
//! visiting order.
//!
//! Building it costs a pass over the chunk's nodes, once per kernel, and its f32 boxes take
//! about twice the binary nodes' bytes. It also keeps each triangle's corners, and the
//! triangles of leaves of three or more once more in lanes (288 bytes for up to eight), so
//! that a leaf test loads them as they are. [`crate::geometry::CheckedChunks`] builds it only
//! when the scene has a single geometry chunk (every small scene: at most one chunk's worth,
//! 16 MiB by default), which stays resident, so the tree is made once, and a chunk is always
//! searched the same way: images stay the same whatever the threads, the cache or the engine
//! (the in-core engine builds it by the same rule).

use super::format::{BvhFrame, BvhNode, Corners, MAX_BVH_DEPTH};
use super::primitives::{intersect, Hit, TriangleLanes, LANES, LEAF_LANES_FROM};
use crate::lanes::{F, F8};
use glam::{Vec3, Vec3A};
use std::mem::MaybeUninit;

/// Children per node.
const WIDTH: usize = 8;

/// A child reference: a node of the wide tree, or (with this bit) a leaf of the binary one,
/// its triangle count above [`LEAF_COUNT_SHIFT`] and below it, for a leaf of fewer than
/// [`LEAF_LANES_FROM`] triangles its first triangle, for a larger one its first group in
/// [`WideBvh::groups`], so that a search reaches the triangles without reading the binary
/// node.
const LEAF: u32 = 1 << 31;
/// Where a leaf reference's triangle count starts (four bits: `MAX_LEAF_TRIANGLES` is 15).
const LEAF_COUNT_SHIFT: u32 = 27;
/// Past this first triangle or group a leaf does not fit a reference, and the chunk keeps
/// its binary search (a chunk of more than 128M triangles).
const LEAF_FIRST_LIMIT: u32 = 1 << LEAF_COUNT_SHIFT;

/// A leaf reference's `(first, count)`: its first triangle or group, and its triangles.
#[inline(always)]
fn leaf_triangles(r: u32) -> (u32, u32) {
    (r & (LEAF_FIRST_LIMIT - 1), (r & !LEAF) >> LEAF_COUNT_SHIFT)
}

/// Up to [`WIDTH`] children's boxes, structure of arrays, and what each child is.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Node {
    /// Lower corners' x, y, z; one child per lane.
    lo: [[f32; WIDTH]; 3],
    /// Upper corners.
    hi: [[f32; WIDTH]; 3],
    /// Children: a `Node` index, or a leaf reference (`LEAF | count << 27 | first`).
    child: [u32; WIDTH],
    /// Children in use (lanes past it are never entered).
    count: u32,
}

/// The eight-wide tree of one chunk (see the module docs).
pub struct WideBvh {
    nodes: Vec<Node>,
    /// Each triangle's corner 0 and edges, as `GeometryChunk::corners` computes them: a
    /// small leaf's triangles are then one read each instead of an index and three corners.
    corners: Vec<Corners>,
    /// The triangles of each leaf of [`LEAF_LANES_FROM`] or more, [`LANES`] at a time in
    /// lanes (the last group of a leaf padded with triangles never hit), as
    /// `GeometryChunk::corner_lanes` puts them: a search loads them as they are, without
    /// the gather and transpose of eight corners.
    groups: Vec<TriangleLanes>,
    /// Each group's first triangle.
    group_first: Vec<u32>,
}

impl std::fmt::Debug for WideBvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WideBvh")
            .field("nodes", &self.nodes.len())
            .field("triangles", &self.corners.len())
            .field("groups", &self.groups.len())
            .finish()
    }
}

/// A ray prepared for the box tests: origin and clamped inverse direction per axis.
struct BoxRay {
    org: [f32; 3],
    inv: [f32; 3],
}

/// As `geometry::INV_DIR_LIMIT`: finite, so `(bound - org) * inv` is never NaN.
const INV_DIR_LIMIT: f32 = 1e20;

impl BoxRay {
    fn new(org: Vec3, dir: Vec3) -> BoxRay {
        // In a SIMD vector (`Vec3A`): one division instruction for the three, which start
        // every search and so are on its critical path; the same quotients.
        let inv = (Vec3A::ONE / Vec3A::from(dir))
            .clamp(Vec3A::splat(-INV_DIR_LIMIT), Vec3A::splat(INV_DIR_LIMIT));
        BoxRay {
            org: org.to_array(),
            inv: inv.to_array(),
        }
    }

    /// Per lane: the entry distance into the child's box, and whether the ray meets it
    /// within `[0, t_max]` (a bit per lane, lanes past `count` clear). The minima and maxima
    /// are compare-and-select, one instruction each: no operand is NaN (the inverse is
    /// clamped and the boxes are finite).
    #[inline(always)]
    fn enter(&self, n: &Node, t_max: f32) -> (u32, [f32; WIDTH]) {
        let mut near = F8::splat(0.0);
        let mut far = F8::splat(t_max);
        for a in 0..3 {
            let (org, inv) = (F8::splat(self.org[a]), F8::splat(self.inv[a]));
            let t0 = (F(n.lo[a]) - org) * inv;
            let t1 = (F(n.hi[a]) - org) * inv;
            near = near.greater_of(t0.lesser_of(t1));
            far = far.lesser_of(t0.greater_of(t1));
        }
        (near.le(far).bits() & ((1u32 << n.count) - 1), near.0)
    }
}

/// Search stack: a child reference and its entry distance.
const STACK: usize = (WIDTH - 1) * MAX_BVH_DEPTH + WIDTH;

impl WideBvh {
    /// The wide tree of `chunk`'s BVH, or `None` when its root is a leaf (or a leaf's first
    /// triangle is past [`LEAF_FIRST_LIMIT`]).
    pub fn build(binary: &[BvhNode], frame: BvhFrame, corners: Vec<Corners>) -> Option<WideBvh> {
        let root = binary.first()?;
        if root.prim_count() > 0 {
            return None;
        }
        let (mut groups, mut group_first) = (Vec::new(), Vec::new());
        let mut nodes = Vec::with_capacity(binary.len() / 3 + 1);
        // (binary inner node, wide slot to fill), parents before children.
        let mut todo = vec![(0u32, 0usize)];
        nodes.push(node_placeholder());
        while let Some((inner, slot)) = todo.pop() {
            // The node's children, then the largest inner one among them replaced by its
            // own two until there are eight or only leaves.
            let first = binary[inner as usize].first();
            let mut kids = vec![first, first + 1];
            while kids.len() < WIDTH {
                let area = |i: u32| {
                    let (lo, hi) = frame.dequantize(&binary[i as usize]);
                    let d = hi - lo;
                    d.x * d.y + d.y * d.z + d.z * d.x
                };
                let Some((at, _)) = kids
                    .iter()
                    .enumerate()
                    .filter(|(_, &k)| binary[k as usize].prim_count() == 0)
                    .max_by(|a, b| area(*a.1).total_cmp(&area(*b.1)))
                else {
                    break;
                };
                let open = binary[kids[at] as usize].first();
                kids.splice(at..=at, [open, open + 1]);
            }
            let mut node = Node {
                lo: [[f32::INFINITY; WIDTH]; 3],
                hi: [[f32::NEG_INFINITY; WIDTH]; 3],
                child: [0; WIDTH],
                count: kids.len() as u32,
            };
            for (lane, &k) in kids.iter().enumerate() {
                let n: &BvhNode = &binary[k as usize];
                let (lo, hi) = frame.dequantize(n);
                for a in 0..3 {
                    node.lo[a][lane] = lo[a];
                    node.hi[a][lane] = hi[a];
                }
                node.child[lane] = if n.prim_count() > 0 {
                    let (first, count) = (n.first(), n.prim_count());
                    let start = if count >= LEAF_LANES_FROM {
                        let start = groups.len() as u32;
                        for group in (first..first + count).step_by(LANES) {
                            let end = (group + LANES as u32).min(first + count);
                            let c = corners.get(group as usize..end as usize)?;
                            groups.push(TriangleLanes::corner_lanes(c));
                            group_first.push(group);
                        }
                        start
                    } else {
                        first
                    };
                    if start >= LEAF_FIRST_LIMIT {
                        return None;
                    }
                    LEAF | count << LEAF_COUNT_SHIFT | start
                } else {
                    nodes.push(node_placeholder());
                    todo.push((k, nodes.len() - 1));
                    (nodes.len() - 1) as u32
                };
            }
            nodes[slot] = node;
        }
        Some(WideBvh {
            nodes,
            corners,
            groups,
            group_first,
        })
    }

    /// Bytes the tree takes.
    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Node>()
            + self.corners.len() * std::mem::size_of::<Corners>()
            + self.groups.len() * (std::mem::size_of::<TriangleLanes>() + 4)
    }

    /// Triangle `tri`'s corners, as stored for the search (the chunk's own numbers).
    #[inline]
    pub fn corners(&self, tri: u32) -> Option<&Corners> {
        self.corners.get(tri as usize)
    }

    /// The closest hit among the triangles of the chunk this tree was built from, with
    /// `0 < t <= t_max` (the tree holds their corners).
    pub fn closest_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
        let ray = BoxRay::new(org, dir);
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
                    let (first, count) = leaf_triangles(r);
                    if count >= LEAF_LANES_FROM {
                        // `leaf_closest_hit`'s lanes, as stored.
                        let groups =
                            first as usize..(first + count.div_ceil(LANES as u32)) as usize;
                        for (g, &tri) in self.groups[groups.clone()]
                            .iter()
                            .zip(&self.group_first[groups])
                        {
                            TriangleLanes::lanes_closest_hit(
                                g, tri, org, dir, &mut best, &mut limit,
                            );
                        }
                    } else {
                        // `leaf_closest_hit`'s one-at-a-time test, on the stored corners.
                        for i in first..first + count {
                            if let Some((t, b1, b2)) =
                                intersect(&self.corners[i as usize], org, dir, limit)
                            {
                                if best.is_none_or(|b| t < b.t) {
                                    best = Some(Hit { t, tri: i, b1, b2 });
                                    limit = t;
                                }
                            }
                        }
                    }
                } else {
                    let node = &self.nodes[r as usize];
                    let (mut met, near) = ray.enter(node, limit);
                    // The children met, farthest first: all but the nearest wait on the
                    // stack (the farthest deepest), the nearest is searched next.
                    let mut order = [(0u32, 0.0f32); WIDTH];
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

    /// Whether any triangle of the chunk this tree was built from is hit with
    /// `0 < t < t_max`.
    pub fn any_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let ray = BoxRay::new(org, dir);
        let mut stack = [const { MaybeUninit::<u32>::uninit() }; STACK];
        let mut top = 0;
        let mut current = 0u32;
        loop {
            if current & LEAF != 0 {
                let (first, count) = leaf_triangles(current);
                let hit = if count >= LEAF_LANES_FROM {
                    let groups = first as usize..(first + count.div_ceil(LANES as u32)) as usize;
                    self.groups[groups]
                        .iter()
                        .any(|g| TriangleLanes::lanes_any_hit(g, org, dir, t_max))
                } else {
                    (first..first + count).any(|i| {
                        intersect(&self.corners[i as usize], org, dir, t_max)
                            .is_some_and(|(t, _, _)| t < t_max)
                    })
                };
                if hit {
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

fn node_placeholder() -> Node {
    Node {
        lo: [[0.0; WIDTH]; 3],
        hi: [[0.0; WIDTH]; 3],
        child: [0; WIDTH],
        count: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_leaf_reference_carries_its_triangles() {
        for (first, count) in [(0, 1), (5, 2), (LEAF_FIRST_LIMIT - 1, 15), (1 << 20, 8)] {
            let r = LEAF | count << LEAF_COUNT_SHIFT | first;
            assert_ne!(r & LEAF, 0);
            assert_eq!(leaf_triangles(r), (first, count));
        }
    }

    /// The box test, whichever way it is built, answers as one slab test per child: the same
    /// entry distance and the same met or missed, over random boxes, rays and child counts.
    #[test]
    fn the_eight_wide_box_test_answers_as_one_box_at_a_time() {
        let mut x = 7u32;
        let mut u = || {
            x = crate::rng::pcg(x);
            (x >> 8) as f32 / 16_777_216.0 * 4.0 - 2.0
        };
        let (mut met_some, mut missed_some) = (false, false);
        for case in 0..2000 {
            let mut node = node_placeholder();
            node.count = 1 + case % WIDTH as u32;
            for l in 0..WIDTH {
                for a in 0..3 {
                    let (p, q) = (u(), u());
                    node.lo[a][l] = p.min(q);
                    node.hi[a][l] = p.max(q);
                }
            }
            let org = Vec3::new(u(), u(), u());
            // Some directions with a zero component: the clamped inverse keeps them finite.
            let mut dir = Vec3::new(u(), u(), u());
            if case % 5 == 0 {
                dir.y = 0.0;
            }
            let t_max = if case % 3 == 0 {
                f32::INFINITY
            } else {
                u().abs()
            };
            let ray = BoxRay::new(org, dir);
            let (met, near) = ray.enter(&node, t_max);
            for (l, &entry) in near.iter().enumerate() {
                if l >= node.count as usize {
                    assert_eq!(met & (1 << l), 0, "lane {l} is past the children");
                    continue;
                }
                let (mut lo, mut hi) = (0.0f32, t_max);
                for a in 0..3 {
                    let t0 = (node.lo[a][l] - ray.org[a]) * ray.inv[a];
                    let t1 = (node.hi[a][l] - ray.org[a]) * ray.inv[a];
                    lo = lo.max(t0.min(t1));
                    hi = hi.min(t0.max(t1));
                }
                assert_eq!(met & (1 << l) != 0, lo <= hi, "case {case} lane {l}");
                if lo <= hi {
                    assert_eq!(entry, lo, "case {case} lane {l}");
                    met_some = true;
                } else {
                    missed_some = true;
                }
            }
        }
        assert!(
            met_some && missed_some,
            "the cases must both meet and miss boxes"
        );
    }
}
