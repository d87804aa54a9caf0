//! The walk from chunk to chunk: which geometry chunk a ray is in next.
//!
//! A ray's search in chunk `c` covers the part of the ray inside `c`'s cell, `[t0, t1]` from
//! [`crate::geometry::slab`]; if nothing is hit there, the ray's `t_enter` becomes `t1` and it is
//! queued for the next non-empty cell whose exit lies beyond `t_enter`. Because acceptance
//! requires the exit to grow strictly, a ray's walk always ends.

use crate::geometry::{inv_dir, slab};
use crate::items::Ray;
use crate::scene::TopLevel;
use glam::{Vec3, Vec4};
use std::mem::MaybeUninit;

/// The top-level partition, ready for queries.
#[derive(Clone, Debug)]
pub struct Partition {
    nodes: Vec<(u32, f32, u32, u32)>,
    /// Per cell: chunk (or `u32::MAX`), lower and upper corner.
    cells: Vec<(u32, Vec3, Vec3)>,
    /// Per cell: the boxes that hold its chunk's geometry (none recorded: always entered).
    geometry: Vec<BoxGroups>,
    /// Per chunk: its cell's lower and upper corner.
    chunk_cells: Vec<Option<(Vec3, Vec3)>>,
    bounds: (Vec3, Vec3),
}

/// Where a ray goes next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The chunk.
    pub chunk: u32,
    /// Where the ray enters its cell (clamped to `t_enter`).
    pub t0: f32,
    /// Where it leaves.
    pub t1: f32,
}

impl Partition {
    /// Builds the query structure, checking node indices.
    pub fn new(top: &TopLevel, chunk_count: usize) -> Result<Partition, String> {
        let mut chunk_cells = vec![None; chunk_count];
        let mut cells = Vec::with_capacity(top.cells.len());
        for c in &top.cells {
            let (min, max) = (Vec3::from(c.min), Vec3::from(c.max));
            if let Some(id) = c.chunk {
                let slot = chunk_cells.get_mut(id as usize).ok_or_else(|| {
                    format!(
                        "the scene's top level names chunk {id}, and the static data's \
                             manifest lists {chunk_count} chunks (entries removed from \
                             manifest.json?)"
                    )
                })?;
                *slot = Some((min, max));
            }
            cells.push((c.chunk.unwrap_or(u32::MAX), min, max));
        }
        // Padded by a few ulps of the coordinates' magnitude, so that a ray along a face of the
        // box (a flat wall's) is inside it, as it is inside the chunk's own outward-rounded
        // root box, rather than on its edge.
        let geometry = top
            .cells
            .iter()
            .map(|c| {
                let padded: Vec<(Vec3, Vec3)> = c
                    .geometry
                    .iter()
                    .map(|&[min, max]| {
                        let (min, max) = (Vec3::from(min), Vec3::from(max));
                        let magnitude = min.abs().max(max.abs()).max_element();
                        let pad = Vec3::splat(1e-6 * (1.0 + magnitude));
                        (min - pad, max + pad)
                    })
                    .collect();
                BoxGroups::new(&padded)
            })
            .collect();
        for (i, &(axis, _, l, r)) in top.nodes.iter().enumerate() {
            let ok = match axis {
                0..=2 => {
                    (l as usize) < top.nodes.len()
                        && (r as usize) < top.nodes.len()
                        && l as usize > i
                        && r as usize > i
                }
                3 => (l as usize) < cells.len(),
                _ => false,
            };
            if !ok {
                return Err(format!("top-level node {i} is malformed"));
            }
        }
        if top.nodes.is_empty() {
            return Err("top-level partition has no nodes".into());
        }
        Ok(Partition {
            nodes: top.nodes.clone(),
            cells,
            geometry,
            chunk_cells,
            bounds: (Vec3::from(top.min), Vec3::from(top.max)),
        })
    }

    /// The query structure for the geometry chunks the partition names.
    pub fn for_geometry(top: &TopLevel) -> Result<Partition, String> {
        let chunks = top
            .cells
            .iter()
            .filter_map(|c| c.chunk)
            .max()
            .map_or(0, |m| m as usize + 1);
        Partition::new(top, chunks)
    }

    /// How many cells have a geometry chunk.
    pub fn geometry_chunks(&self) -> usize {
        self.cells.iter().filter(|c| c.0 != u32::MAX).count()
    }

    /// True when the partition is a single cell holding a chunk (a scene in one chunk). Its
    /// bounds are the scene's, padded (see `outcore-preprocess`), so every triangle lies
    /// strictly inside: a search of the chunk up to a ray's `t_max` finds what a search up
    /// to the cell's exit finds, and a ray that meets nothing there has left the scene. The
    /// tracing kernels then skip the exit, three divisions per ray.
    pub fn is_one_cell(&self) -> bool {
        matches!(self.nodes[..], [(3, _, cell, _)] if self.cells[cell as usize].0 != u32::MAX)
    }

    /// One more than the largest chunk id a cell names.
    pub fn chunk_bound(&self) -> usize {
        self.chunk_cells.len()
    }

    /// The queue-filter answer for each ray: the chunk of its next step, or
    /// `outcore_kernel_api::NO_STATIC_DATA` (`u32::MAX`) when it has left the scene.
    pub fn queue_ids<'r>(&self, rays: impl Iterator<Item = &'r Ray>, ids: &mut [u32]) {
        if let [(3, _, cell, _)] = self.nodes[..] {
            // One cell (a scene in one chunk, seen from inside, like the Cornell box): a ray
            // that starts strictly inside it, at t = 0, enters it at once, which is what the
            // slab test would find at the cost of three divisions.
            let (chunk, min, max) = self.cells[cell as usize];
            for (r, id) in rays.zip(ids) {
                let (o, d) = (Vec3::from(r.org), Vec3::from(r.dir));
                let starts_inside = o.cmpgt(min).all()
                    && o.cmplt(max).all()
                    && !d.is_nan()
                    && r.t_enter <= 0.0
                    && 0.0 <= r.t_max;
                *id = if chunk != u32::MAX && starts_inside {
                    chunk
                } else {
                    self.next(r).map_or(u32::MAX, |s| s.chunk)
                };
            }
            return;
        }
        for (r, id) in rays.zip(ids) {
            *id = self.next(r).map_or(u32::MAX, |s| s.chunk);
        }
    }

    /// The cell of `chunk`.
    pub fn cell_of(&self, chunk: u32) -> Option<(Vec3, Vec3)> {
        self.chunk_cells.get(chunk as usize).copied().flatten()
    }

    /// The interval of `ray` inside `chunk`'s cell, from its `t_enter` on.
    pub fn interval(&self, chunk: u32, ray: &Ray) -> Option<(f32, f32)> {
        let (min, max) = self.cell_of(chunk)?;
        let (t0, t1) = slab(min, max, Vec3::from(ray.org), inv_dir(Vec3::from(ray.dir)));
        Some((t0.max(ray.t_enter), t1))
    }

    /// Where the search for `ray` in `chunk` must stop: the cell's exit, `t1`. An error if
    /// the chunk has no cell (the queue filter and the static data disagree).
    pub fn exit(&self, chunk: u32, ray: &Ray) -> Result<f32, String> {
        self.interval(chunk, ray)
            .map(|(_, t1)| t1)
            .ok_or_else(|| format!("chunk {chunk} is not a cell of the top-level partition"))
    }

    /// The partition's bounds as GPU kernel `params` words: lower corner, then upper corner,
    /// as f32 bits (what the WGSL twin of [`Partition::leaves_scene_at`] reads).
    pub fn bounds_params(&self) -> Vec<u32> {
        let (min, max) = self.bounds;
        min.to_array()
            .into_iter()
            .chain(max.to_array())
            .map(f32::to_bits)
            .collect()
    }

    /// True when a ray that leaves a cell at `t1` has left the whole partition there, so no
    /// chunk can follow and it can retire without another queue-filter walk. A cell lies
    /// inside the bounds, so its slab exit is at most the bounds' (the same monotone
    /// arithmetic); for a direction with a zero component, where `0 * inf` could break that,
    /// the answer is false and the walk decides.
    pub fn leaves_scene_at(&self, ray: &Ray, t1: f32) -> bool {
        let dir = Vec3::from(ray.dir);
        if !dir.cmpne(Vec3::ZERO).all() {
            return false;
        }
        let (_, b1) = slab(
            self.bounds.0,
            self.bounds.1,
            Vec3::from(ray.org),
            inv_dir(dir),
        );
        t1 >= b1
    }

    /// The ray after a search up to its cell's exit `t1` found nothing: advanced to `t1`, if
    /// some chunk remains before its end; `None` when it is done with the scene.
    pub fn onward(&self, ray: &Ray, t1: f32) -> Option<Ray> {
        let next = Ray {
            t_enter: t1,
            ..*ray
        };
        (t1 < ray.t_max && self.next(&next).is_some()).then_some(next)
    }

    /// The leaf test of the walk: `cell`'s step for `ray` if the cell has a chunk, the ray's
    /// part in it lies past `t_enter` and before `t_max`, and (with `boxes`) that part reaches
    /// the cell's geometry.
    #[inline]
    fn accept(&self, cell: usize, ray: &Ray, org: Vec3, inv: Vec3, boxes: bool) -> Option<Step> {
        let (chunk, min, max) = self.cells[cell];
        if chunk == u32::MAX {
            return None;
        }
        let (c0, c1) = slab(min, max, org, inv);
        let (t0, t1) = (c0.max(ray.t_enter), c1.min(ray.t_max));
        let inside = c0 <= c1 && c1 > ray.t_enter && c0 <= ray.t_max;
        (inside && (!boxes || self.reaches_geometry(cell, org, inv, t0, t1))).then_some(Step {
            chunk,
            t0,
            t1: c1,
        })
    }

    /// False when the part `[t0, t1]` of a ray in `cell` misses every box of the cell's
    /// geometry, so that nothing in the cell can be hit. The box tests are widened like the
    /// walk's pruning, so rounding can only keep a cell, never skip one with a hit.
    #[inline]
    fn reaches_geometry(&self, cell: usize, org: Vec3, inv: Vec3, t0: f32, t1: f32) -> bool {
        let boxes = &self.geometry[cell];
        if boxes.0.is_empty() {
            return true;
        }
        // A clamped inverse, as the chunks' own box tests use (`geometry::BoxRay`): a ray in
        // the plane of a flat box's face along a zero direction component then meets it, as
        // it does the chunk's root node, where `0 * inf` would make the slab miss. With it
        // and finite boxes no slab term is NaN.
        let inv = inv.clamp(Vec3::splat(-1e20), Vec3::splat(1e20));
        boxes.reached(org, inv, t0, t1)
    }

    /// The first non-empty cell along `ray` whose exit lies beyond `ray.t_enter`, whose
    /// entry is before `ray.t_max`, and whose geometry the ray's part in it reaches.
    pub fn next(&self, ray: &Ray) -> Option<Step> {
        let org = Vec3::from(ray.org);
        let dir = Vec3::from(ray.dir);
        let inv = inv_dir(dir);
        if let [(3, _, cell, _)] = self.nodes[..] {
            // One cell (a scene in one chunk): no walk, just the leaf's acceptance test, without
            // the geometry boxes: skipping the only chunk saves no read or queue hop, only a
            // search that its own root box ends at once, and up to 32 box tests per ray are a
            // real share of a small scene's render time.
            return self
                .accept(cell as usize, ray, org, inv, false)
                .filter(|_| ray.t_enter <= ray.t_max);
        }
        let (b0, b1) = slab(self.bounds.0, self.bounds.1, org, inv);
        let (lo, hi) = (b0.max(ray.t_enter), b1.min(ray.t_max));
        if lo.partial_cmp(&hi).is_none_or(|o| o.is_gt()) {
            return None;
        }
        // Intervals are widened by a relative epsilon for pruning only; the acceptance test
        // at a leaf is the exact slab test every stage shares.
        let widen = |t: f32| t.abs() * 1e-5 + 1e-6;
        let mut stack = WalkStack::default();
        stack.push((0, lo - widen(lo), hi + widen(hi)));
        while let Some((node, t0, t1)) = stack.pop() {
            let (axis, split, left, right) = self.nodes[node as usize];
            if axis == 3 {
                if let Some(step) = self.accept(left as usize, ray, org, inv, true) {
                    return Some(step);
                }
                continue;
            }
            let a = axis as usize;
            let (o, d) = (org[a], dir[a]);
            let t_split = (split - o) * inv[a];
            // The child containing the origin side comes first.
            let (near, far) = if o < split || (o == split && d <= 0.0) {
                (left, right)
            } else {
                (right, left)
            };
            if d == 0.0 || !t_split.is_finite() {
                stack.push((near, t0, t1));
                continue;
            }
            let w = widen(t_split);
            if t_split > t1 + w || t_split < 0.0 {
                stack.push((near, t0, t1));
            } else if t_split < t0 - w {
                stack.push((far, t0, t1));
            } else {
                stack.push((far, (t_split - w).max(t0), t1));
                stack.push((near, t0, (t_split + w).min(t1)));
            }
        }
        None
    }
}

/// A cell's geometry boxes, four to a group in structure-of-arrays form, so that a group's
/// slab tests are a few 4-wide instructions (this runs for every cell a ray's walk enters,
/// in every queue filter). A short last group repeats its last box.
#[derive(Clone, Debug, Default)]
struct BoxGroups(Vec<BoxGroup>);

#[derive(Clone, Copy, Debug)]
struct BoxGroup {
    /// Lower corners' x, y and z, one box per lane.
    min: [Vec4; 3],
    /// Upper corners' x, y and z.
    max: [Vec4; 3],
}

impl BoxGroups {
    fn new(boxes: &[(Vec3, Vec3)]) -> BoxGroups {
        BoxGroups(
            boxes
                .chunks(4)
                .map(|g| {
                    let lanes = |f: fn(&(Vec3, Vec3)) -> Vec3, axis: usize| {
                        Vec4::from_array(std::array::from_fn(|i| f(&g[i.min(g.len() - 1)])[axis]))
                    };
                    BoxGroup {
                        min: [0, 1, 2].map(|a| lanes(|b| b.0, a)),
                        max: [0, 1, 2].map(|a| lanes(|b| b.1, a)),
                    }
                })
                .collect(),
        )
    }

    /// True when the part `[t0, t1]` of the ray from `org` with (clamped, finite) inverse
    /// direction `inv` meets a box: the slab test of `geometry::slab`, each end widened by
    /// a relative epsilon (infinite ends stay as they are: widening them would make NaN).
    #[inline]
    fn reached(&self, org: Vec3, inv: Vec3, t0: f32, t1: f32) -> bool {
        let o = [org.x, org.y, org.z].map(Vec4::splat);
        let d = [inv.x, inv.y, inv.z].map(Vec4::splat);
        let (t0, t1) = (Vec4::splat(t0), Vec4::splat(t1));
        let widen = |t: Vec4| {
            Vec4::select(
                t.is_finite_mask(),
                t.abs() * 1e-5 + Vec4::splat(1e-6),
                Vec4::ZERO,
            )
        };
        self.0.iter().any(|g| {
            let a = [0, 1, 2].map(|i| (g.min[i] - o[i]) * d[i]);
            let b = [0, 1, 2].map(|i| (g.max[i] - o[i]) * d[i]);
            let lo = a[0].min(b[0]).max(a[1].min(b[1])).max(a[2].min(b[2]));
            let hi = a[0].max(b[0]).min(a[1].max(b[1])).min(a[2].max(b[2]));
            let (g0, g1) = (lo - widen(lo), hi + widen(hi));
            let miss = g0.cmpgt(g1) | g1.cmplt(t0) | g0.cmpgt(t1);
            !miss.all()
        })
    }
}

/// The kd-tree walk's stack of `(node, t0, t1)`: inline for any realistic depth (this runs
/// once per ray per queue filter, where a heap allocation would cost more than the walk),
/// on the heap past it.
struct WalkStack {
    // Uninitialized: zeroing it would cost as much as a shallow walk.
    inline: [MaybeUninit<(u32, f32, f32)>; 32],
    len: usize,
    overflow: Vec<(u32, f32, f32)>,
}

impl Default for WalkStack {
    fn default() -> Self {
        WalkStack {
            inline: [const { MaybeUninit::uninit() }; 32],
            len: 0,
            overflow: Vec::new(),
        }
    }
}

impl WalkStack {
    #[inline]
    fn push(&mut self, entry: (u32, f32, f32)) {
        if self.len < self.inline.len() {
            self.inline[self.len].write(entry);
            self.len += 1;
        } else {
            self.overflow.push(entry);
        }
    }

    #[inline]
    fn pop(&mut self) -> Option<(u32, f32, f32)> {
        if let Some(e) = self.overflow.pop() {
            return Some(e);
        }
        self.len = self.len.checked_sub(1)?;
        // SAFETY: slots below `len` were written by `push`.
        Some(unsafe { self.inline[self.len].assume_init() })
    }
}

#[cfg(test)]
mod tests {
    use super::{BoxGroups, Partition, WalkStack};
    use crate::items::Ray;
    use crate::scene::{Cell, TopLevel};

    /// Two cells side by side along x, `[0, 1]` and `[1, 2]` (unit height and depth).
    fn two_cells() -> Partition {
        two_cells_with(Vec::new())
    }

    /// The same, with cell 1's geometry in the boxes `geometry`.
    fn two_cells_with(geometry: Vec<crate::scene::BoxBounds>) -> Partition {
        let cell = |x0: f32, chunk| Cell {
            chunk: Some(chunk),
            min: [x0, 0.0, 0.0],
            max: [x0 + 1.0, 1.0, 1.0],
            triangles: 1,
            geometry: if chunk == 1 {
                geometry.clone()
            } else {
                Vec::new()
            },
        };
        let top = TopLevel {
            min: [0.0; 3],
            max: [2.0, 1.0, 1.0],
            nodes: vec![(0, 1.0, 1, 2), (3, 0.0, 0, 0), (3, 0.0, 1, 0)],
            cells: vec![cell(0.0, 0), cell(1.0, 1)],
        };
        Partition::for_geometry(&top).unwrap()
    }

    fn ray(org: [f32; 3], dir: [f32; 3]) -> Ray {
        Ray {
            org,
            t_enter: 0.0,
            dir,
            t_max: f32::INFINITY,
        }
    }

    #[test]
    fn a_ray_leaves_the_scene_only_through_the_partitions_bounds() {
        let p = two_cells();
        let r = ray([0.5, 0.5, 0.5], [0.8, 0.36, 0.48]);
        let t1 = p.exit(0, &r).unwrap();
        // Out of cell 0 through its shared face with cell 1: the walk goes on.
        assert!(!p.leaves_scene_at(&r, t1));
        assert_eq!(p.next(&Ray { t_enter: t1, ..r }).map(|s| s.chunk), Some(1));
        let t2 = p.exit(1, &r).unwrap();
        assert!(p.leaves_scene_at(&r, t2));
        assert_eq!(p.next(&Ray { t_enter: t2, ..r }), None);
        // Out of cell 0 through a face on the bounds.
        let up = ray([0.5, 0.5, 0.5], [-0.36, 0.8, 0.48]);
        assert!(p.leaves_scene_at(&up, p.exit(0, &up).unwrap()));
        // A zero direction component: the shortcut declines, the walk decides.
        let flat = ray([1.5, 0.5, 0.5], [0.0, 0.6, 0.8]);
        assert!(!p.leaves_scene_at(&flat, p.exit(1, &flat).unwrap()));
    }

    #[test]
    fn four_wide_box_tests_answer_as_one_box_at_a_time() {
        use crate::geometry::slab;
        use glam::Vec3;
        let u = |i: u32, k: u32| {
            crate::rng::uniform(
                crate::rng::Sampler::independent(11),
                i,
                k,
                0,
                crate::rng::Purpose::LightU,
            )
        };
        let widen = |t: f32| {
            if t.is_finite() {
                t.abs() * 1e-5 + 1e-6
            } else {
                0.0
            }
        };
        let (mut met, mut missed) = (0, 0);
        for n in 1..=9u32 {
            // Small boxes in the unit cube, some flat along an axis.
            let boxes: Vec<(Vec3, Vec3)> = (0..n)
                .map(|b| {
                    let lo = Vec3::new(u(b, 0), u(b, 1), u(b, 2)) * 0.8;
                    let size = Vec3::new(u(b, 3), u(b, 4), u(b, 5)) * 0.2;
                    let size = if b % 3 == 0 {
                        size * Vec3::new(1.0, 0.0, 1.0)
                    } else {
                        size
                    };
                    (lo, lo + size)
                })
                .collect();
            let groups = BoxGroups::new(&boxes);
            for r in 0..400u32 {
                let i = n * 1000 + r;
                let org = Vec3::new(u(i, 6), u(i, 7), u(i, 8)) * 3.0 - 1.0;
                // Half of them aimed near a box, the rest anywhere.
                let (lo, hi) = boxes[r as usize % boxes.len()];
                let jitter = Vec3::new(u(i, 9), u(i, 10), u(i, 11)) * 1.4 - 0.2;
                let near = lo + (hi - lo) * jitter;
                let mut dir = if r % 2 == 0 {
                    near - org
                } else {
                    Vec3::new(u(i, 9), u(i, 10), u(i, 11)) * 2.0 - 1.0
                };
                if r % 5 == 0 {
                    dir.y = 0.0;
                }
                let dir = dir;
                let inv =
                    crate::geometry::inv_dir(dir).clamp(Vec3::splat(-1e20), Vec3::splat(1e20));
                let (t0, t1) = (u(i, 12), 1.0 + 3.0 * u(i, 13));
                let one_at_a_time = boxes.iter().any(|&(min, max)| {
                    let (g0, g1) = slab(min, max, org, inv);
                    let (g0, g1) = (g0 - widen(g0), g1 + widen(g1));
                    !(g0 > g1 || g1 < t0 || g0 > t1)
                });
                assert_eq!(
                    groups.reached(org, inv, t0, t1),
                    one_at_a_time,
                    "{n} boxes, ray {r}"
                );
                if one_at_a_time {
                    met += 1;
                } else {
                    missed += 1;
                }
            }
        }
        assert!(met > 200 && missed > 200, "met {met}, missed {missed}");
    }

    #[test]
    fn a_ray_skips_a_cell_whose_geometry_its_part_there_misses() {
        // Two boxes; the second one, high in the cell, is only there to be missed.
        let p = two_cells_with(vec![
            [[1.4, 0.4, 0.4], [1.6, 0.6, 0.6]],
            [[1.8, 0.95, 0.0], [1.9, 1.0, 0.1]],
        ]);
        let after_cell_0 = |r: Ray| Ray {
            t_enter: p.exit(0, &r).unwrap(),
            ..r
        };
        let next = |r: Ray| p.next(&after_cell_0(r)).map(|s| s.chunk);
        // Through the geometry's box: cell 1 is next, with its whole interval.
        let through = ray([0.5, 0.5, 0.5], [1.0, 0.0, 0.0]);
        let step = p.next(&after_cell_0(through)).unwrap();
        assert_eq!((step.chunk, step.t0, step.t1), (1, 0.5, 1.5));
        // Past it: nothing to hit in cell 1, so the ray is done with the scene.
        assert_eq!(next(ray([0.5, 0.9, 0.5], [1.0, 0.0, 0.0])), None);
        assert_eq!(next(ray([0.5, 0.5, 0.5], [0.6, 0.0, 0.8])), None);
        // Towards it but ending before it (a shadow ray): skipped too.
        let short = Ray {
            t_max: 0.8,
            ..through
        };
        assert_eq!(next(short), None);
        // Along the box's face with zero direction components: kept, never skipped.
        assert_eq!(next(ray([0.5, 0.4, 0.6], [1.0, 0.0, 0.0])), Some(1));
        // Without a recorded box the cell is always entered.
        let plain = two_cells();
        let r = ray([0.5, 0.9, 0.5], [1.0, 0.0, 0.0]);
        let r = Ray {
            t_enter: plain.exit(0, &r).unwrap(),
            ..r
        };
        assert_eq!(plain.next(&r).map(|s| s.chunk), Some(1));
    }

    /// One cell, `[0, 1] x [0, 2] x [0, 1]`, holding `chunk`.
    fn one_cell(chunk: Option<u32>) -> Partition {
        let top = TopLevel {
            min: [0.0; 3],
            max: [1.0, 2.0, 1.0],
            nodes: vec![(3, 0.0, 0, 0)],
            cells: vec![Cell {
                chunk,
                min: [0.0; 3],
                max: [1.0, 2.0, 1.0],
                triangles: u64::from(chunk.is_some()),
                geometry: Vec::new(),
            }],
        };
        Partition::for_geometry(&top).unwrap()
    }

    #[test]
    fn only_a_single_cell_with_a_chunk_is_one_cell() {
        assert!(one_cell(Some(0)).is_one_cell());
        assert!(!one_cell(None).is_one_cell());
        assert!(!two_cells().is_one_cell());
    }

    #[test]
    fn one_cell_queue_ids_answer_as_the_walk_does() {
        let p = one_cell(Some(0));
        // Origins inside, on the faces and outside; directions along and between the axes,
        // zero components of both signs; segments that start late or end before 0.
        let coords = [-0.5, 0.0, 1e-7, 0.25, 0.999_999_9, 1.0, 1.5, 2.0, 2.5];
        let dirs = [
            [1.0, 0.0, 0.0],
            [-1.0, -0.0, 0.0],
            [0.0, 1.0, -0.0],
            [0.6, -0.8, 0.0],
            [-0.48, 0.6, 0.64],
            [f32::NAN, 0.0, 1.0],
        ];
        let (mut rays, mut fast_path) = (Vec::new(), 0);
        for &x in &coords {
            for &y in &coords {
                for &z in &coords {
                    for d in dirs {
                        for (t_enter, t_max) in [(0.0, f32::INFINITY), (0.5, 3.0), (0.0, -1.0)] {
                            rays.push(Ray {
                                org: [x, y, z],
                                t_enter,
                                dir: d,
                                t_max,
                            });
                            fast_path +=
                                (x > 0.0 && x < 1.0 && y > 0.0 && y < 2.0 && z > 0.0 && z < 1.0)
                                    as usize;
                        }
                    }
                }
            }
        }
        assert!(fast_path > 100, "the cases must reach the shortcut");
        let mut ids = vec![7; rays.len()];
        p.queue_ids(rays.iter(), &mut ids);
        for (r, id) in rays.iter().zip(ids) {
            assert_eq!(id, p.next(r).map_or(u32::MAX, |s| s.chunk), "{r:?}");
        }
    }

    #[test]
    fn walk_stack_is_last_in_first_out_across_its_heap_overflow() {
        let mut s = WalkStack::default();
        for i in 0..100u32 {
            s.push((i, i as f32, 0.0));
        }
        for i in (0..100u32).rev() {
            assert_eq!(s.pop().map(|e| e.0), Some(i));
        }
        assert_eq!(s.pop(), None);
    }
}
