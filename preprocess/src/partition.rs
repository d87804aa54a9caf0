//! The top-level partition: a kd-tree over the scene whose leaf cells become geometry chunks,
//! built from a bounded sample of triangle bounds, and exact triangle-to-cell assignment by
//! clipping each triangle down the tree.
//!
//! A triangle belongs to every cell its surface touches (cells are closed boxes), found by
//! Sutherland-Hodgman clipping against each split plane; its part inside a cell gives the
//! tight bounds its chunk's BVH is built over.

use glam::Vec3;

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box.
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    /// Grows to include `p`.
    pub fn grow(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    /// Grows to include `b`.
    pub fn union(&mut self, b: &Aabb) {
        self.min = self.min.min(b.min);
        self.max = self.max.max(b.max);
    }
    /// True when nothing was added.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x
    }
    /// Surface area.
    pub fn area(&self) -> f32 {
        let d = (self.max - self.min).max(Vec3::ZERO);
        2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
    }
    /// The centre.
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
}

/// How to choose split planes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Surface area heuristic over binned candidate planes (default).
    Sah,
    /// The median of triangle centres along the cell's longest axis (the paper's choice).
    Median,
}

/// The built tree, in the `application.pt.top` layout.
#[derive(Clone, Debug, Default)]
pub struct KdTree {
    /// `(axis, split, left, right)`; axis 3 = leaf and `left` = cell index.
    pub nodes: Vec<(u32, f32, u32, u32)>,
    /// Leaf cell boxes.
    pub cells: Vec<Aabb>,
}

struct Builder<'a> {
    refs_per_sample: f64,
    max_refs: f64,
    split: Split,
    tree: &'a mut KdTree,
}

const MAX_DEPTH: u32 = 40;
const BINS: usize = 16;

impl Builder<'_> {
    fn build(&mut self, boxes: Vec<Aabb>, cell: Aabb, depth: u32) -> u32 {
        let id = self.tree.nodes.len() as u32;
        self.tree.nodes.push((3, 0.0, 0, 0));
        let estimate = boxes.len() as f64 * self.refs_per_sample;
        let choice = if estimate <= self.max_refs || depth >= MAX_DEPTH || boxes.len() < 2 {
            None
        } else {
            match self.split {
                Split::Sah => sah_split(&boxes, &cell).or_else(|| median_split(&boxes, &cell)),
                Split::Median => median_split(&boxes, &cell),
            }
        };
        let Some((axis, at)) = choice else {
            let leaf = self.tree.cells.len() as u32;
            self.tree.cells.push(cell);
            self.tree.nodes[id as usize] = (3, 0.0, leaf, 0);
            return id;
        };
        let (mut lcell, mut rcell) = (cell, cell);
        lcell.max[axis] = at;
        rcell.min[axis] = at;
        let clip = |b: &Aabb, c: &Aabb| Aabb {
            min: b.min.max(c.min),
            max: b.max.min(c.max),
        };
        let left: Vec<Aabb> = boxes
            .iter()
            .filter(|b| b.min[axis] <= at)
            .map(|b| clip(b, &lcell))
            .collect();
        let right: Vec<Aabb> = boxes
            .iter()
            .filter(|b| b.max[axis] >= at)
            .map(|b| clip(b, &rcell))
            .collect();
        drop(boxes);
        let l = self.build(left, lcell, depth + 1);
        let r = self.build(right, rcell, depth + 1);
        self.tree.nodes[id as usize] = (axis as u32, at, l, r);
        id
    }
}

fn median_split(boxes: &[Aabb], cell: &Aabb) -> Option<(usize, f32)> {
    let ext = cell.max - cell.min;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mut c: Vec<f32> = boxes.iter().map(|b| b.center()[axis]).collect();
    let mid = c.len() / 2;
    c.select_nth_unstable_by(mid, f32::total_cmp);
    let at = c[mid];
    (at > cell.min[axis] && at < cell.max[axis]).then_some((axis, at))
}

fn sah_split(boxes: &[Aabb], cell: &Aabb) -> Option<(usize, f32)> {
    let n = boxes.len() as f64;
    let mut best: Option<(f64, usize, f32)> = None;
    for axis in 0..3 {
        let (lo, hi) = (cell.min[axis], cell.max[axis]);
        if hi <= lo {
            continue;
        }
        // Counts of boxes starting / ending in each bin, then prefix sums.
        let mut starts = [0u32; BINS];
        let mut ends = [0u32; BINS];
        let bin = |v: f32| {
            (((v - lo) / (hi - lo) * BINS as f32) as isize).clamp(0, BINS as isize - 1) as usize
        };
        for b in boxes {
            starts[bin(b.min[axis])] += 1;
            ends[bin(b.max[axis])] += 1;
        }
        let mut left = 0u64;
        let mut ended = 0u64;
        for k in 1..BINS {
            left += starts[k - 1] as u64;
            ended += ends[k - 1] as u64;
            let at = lo + (hi - lo) * k as f32 / BINS as f32;
            let right = n as u64 - ended;
            let (mut lc, mut rc) = (*cell, *cell);
            lc.max[axis] = at;
            rc.min[axis] = at;
            let cost = left as f64 * lc.area() as f64 + right as f64 * rc.area() as f64;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, at));
            }
        }
    }
    let (cost, axis, at) = best?;
    // Keep the split only if it beats leaving the cell whole.
    (cost < n * cell.area() as f64 * 0.999).then_some((axis, at))
}

/// Builds the tree over `sample` (bounds of sampled triangles), each standing for
/// `refs_per_sample` triangles, so that no leaf is estimated to hold more than `max_refs`.
pub fn build(
    sample: Vec<Aabb>,
    refs_per_sample: f64,
    bounds: Aabb,
    max_refs: f64,
    split: Split,
) -> KdTree {
    let mut tree = KdTree::default();
    let mut b = Builder {
        refs_per_sample,
        max_refs,
        split,
        tree: &mut tree,
    };
    b.build(sample, bounds, 0);
    tree
}

/// Splits leaf cell `cell` of `tree` at `(axis, at)`, returning the two new cells' indices
/// (the old index is reused for the left one).
pub fn split_leaf(tree: &mut KdTree, cell: u32, axis: usize, at: f32) -> (u32, u32) {
    let node = tree
        .nodes
        .iter()
        .position(|n| n.0 == 3 && n.2 == cell)
        .expect("leaf of the cell");
    let b = tree.cells[cell as usize];
    let (mut l, mut r) = (b, b);
    l.max[axis] = at;
    r.min[axis] = at;
    tree.cells[cell as usize] = l;
    let right_cell = tree.cells.len() as u32;
    tree.cells.push(r);
    let (ln, rn) = (tree.nodes.len() as u32, tree.nodes.len() as u32 + 1);
    tree.nodes.push((3, 0.0, cell, 0));
    tree.nodes.push((3, 0.0, right_cell, 0));
    tree.nodes[node] = (axis as u32, at, ln, rn);
    (cell, right_cell)
}

/// A convex polygon of at most 9 vertices (a triangle clipped by up to 6 planes).
pub type Polygon = Vec<Vec3>;

/// The part of `poly` with coordinate `axis` `<= at` (`keep_low`) or `>= at`.
pub fn clip(poly: &[Vec3], axis: usize, at: f32, keep_low: bool) -> Polygon {
    let inside = |p: &Vec3| {
        if keep_low {
            p[axis] <= at
        } else {
            p[axis] >= at
        }
    };
    let mut out = Vec::with_capacity(poly.len() + 1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (ia, ib) = (inside(&a), inside(&b));
        if ia {
            out.push(a);
        }
        if ia != ib {
            let t = (at - a[axis]) / (b[axis] - a[axis]);
            let mut p = a + (b - a) * t;
            p[axis] = at;
            out.push(p);
        }
    }
    out
}

/// Every cell `tri` touches, with the bounds of its part inside that cell.
pub fn cells_of(tree: &KdTree, tri: &[Vec3; 3], out: &mut Vec<(u32, Aabb)>) {
    out.clear();
    let mut stack: Vec<(u32, Polygon)> = vec![(0, tri.to_vec())];
    while let Some((node, poly)) = stack.pop() {
        let (axis, at, l, r) = tree.nodes[node as usize];
        if axis == 3 {
            let mut b = Aabb::EMPTY;
            for p in &poly {
                b.grow(*p);
            }
            let cell = &tree.cells[l as usize];
            b.min = b.min.max(cell.min);
            b.max = b.max.min(cell.max);
            out.push((l, b));
            continue;
        }
        let a = axis as usize;
        let high = clip(&poly, a, at, false);
        if !high.is_empty() {
            stack.push((r, high));
        }
        let low = clip(&poly, a, at, true);
        if !low.is_empty() {
            stack.push((l, low));
        }
    }
    out.sort_by_key(|(c, _)| *c);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clipping_splits_a_straddling_triangle() {
        let tri = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 2.0, 0.0),
        ];
        let low = clip(&tri, 0, 1.0, true);
        let high = clip(&tri, 0, 1.0, false);
        assert_eq!(low.len(), 4);
        assert_eq!(high.len(), 3);
        assert!(clip(&tri, 0, 3.0, false).is_empty());
    }
}
