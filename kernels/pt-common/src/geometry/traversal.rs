//! Searching a chunk: closest and any hit, one ray or up to eight, through the small-chunk
//! table, the wide BVH or the binary BVH, whichever the view has.

use super::format::*;
use super::primitives::*;
use super::small_table::*;
use super::view::*;
use crate::items::Ray;
use crate::lanes::V8;
use glam::Vec3;
use std::mem::MaybeUninit;

/// Traversal stack entries: a node and the distance at which the ray enters its box, so a
/// popped node beyond the current closest hit is skipped without touching its box again.
pub(super) const STACK: usize = MAX_BVH_DEPTH + 2;

impl GeometryChunk<'_> {
    /// Inner node `n`'s two children, adjacent in the node array.
    #[inline(always)]
    pub(super) fn children(&self, n: &BvhNode) -> &[BvhNode; 2] {
        let first = n.first() as usize;
        self.nodes[first..first + 2]
            .try_into()
            .expect("a range of two is two nodes")
    }

    /// Triangles `first .. first + count` (`count` at most [`LANES`]) gathered into lanes;
    /// lanes past `count` stay degenerate (zero edges), which [`intersect_lanes`] never hits.
    /// The edges are the same f32 subtractions as [`Self::corners`].
    #[inline(always)]
    pub(super) fn leaf_lanes(&self, first: u32, count: u32) -> TriangleLanes {
        let leaf = &self.tris[first as usize..(first + count) as usize];
        let corner = |k: usize| V8::gather(leaf.len(), |l| &self.vertices[leaf[l].v()[k] as usize]);
        let p0 = corner(0);
        TriangleLanes {
            p0,
            e1: corner(1) - p0,
            e2: corner(2) - p0,
        }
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
                if let Some((t, b1, b2)) = intersect(&c, org, dir, *limit) {
                    if best.is_none_or(|b| t < b.t) {
                        *best = Some(Hit { t, tri: i, b1, b2 });
                        *limit = t;
                    }
                }
            }
            return;
        }
        for group in (first..first + count).step_by(LANES) {
            let n = (first + count - group).min(LANES as u32);
            TriangleLanes::lanes_closest_hit(
                &self.leaf_lanes(group, n),
                group,
                org,
                dir,
                best,
                limit,
            );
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
                intersect(&c, org, dir, t_max).is_some_and(|(t, _, _)| t < t_max)
            });
        }
        (first..first + count).step_by(LANES).any(|group| {
            let n = (first + count - group).min(LANES as u32);
            TriangleLanes::lanes_any_hit(&self.leaf_lanes(group, n), org, dir, t_max)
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
