//! The tests a traversal is made of: a ray against a box (`slab`, `BoxRay` for quantized
//! nodes) and against triangles, one (`intersect`, Möller-Trumbore) or eight in lanes
//! (`TriangleLanes`), each lane with the one-triangle test's float operations.

use super::format::*;
use crate::lanes::{F, F8, M, M8, V, V8};
use glam::Vec3;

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

/// Ray-triangle hit by Möller-Trumbore within `(0, t_max]`, or `None`: `(t, b1, b2)`.
///
/// [`intersect_lanes`]' float operations for one triangle, with early exits: for the leaves
/// of one or two triangles, where a miss is most often known after the first test, the
/// branches cost less than the whole branch-free test. The same answers, NaN included (a
/// NaN `det` fails here at `b1`).
#[inline]
pub fn intersect(c: &Corners, org: Vec3, dir: Vec3, t_max: f32) -> Option<(f32, f32, f32)> {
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
    let t = e2.dot(q) * inv;
    (t > 0.0 && t <= t_max).then_some((t, b1, b2))
}

/// Triangles searched together, one per SIMD lane (AVX2 holds eight `f32`).
pub(super) const LANES: usize = crate::lanes::LANES;

/// One group of [`LANES`] triangles in lanes: corner 0, edge 1 and edge 2.
#[derive(Clone, Copy)]
pub(crate) struct TriangleLanes {
    pub(super) p0: V8,
    pub(super) e1: V8,
    pub(super) e2: V8,
}

/// Per lane: whether the triangle `p0`, `e1`, `e2` is hit within `(0, t_max]` by the ray
/// `org`, `dir`, and at what `(t, b1, b2)`: [`intersect`]'s float operations without its
/// branches (a NaN `det` misses), written per lane so that the compiler vectorizes the loop
/// over the lanes as a whole.
#[inline(always)]
pub(super) fn intersect_lanes<const N: usize>(
    p0: V<N>,
    e1: V<N>,
    e2: V<N>,
    org: V<N>,
    dir: V<N>,
    t_max: F<N>,
) -> (M<N>, F<N>, F<N>, F<N>) {
    let (mut hit, mut t, mut b1, mut b2) = ([false; N], [0.0; N], [0.0; N], [0.0; N]);
    for l in 0..N {
        let (e1, e2, org, dir) = (e1.at(l), e2.at(l), org.at(l), dir.at(l));
        let p = dir.cross(e2);
        let det = e1.dot(p);
        let inv = 1.0 / det;
        let s = org - p0.at(l);
        let u = s.dot(p) * inv;
        let q = s.cross(e1);
        let v = dir.dot(q) * inv;
        let d = e2.dot(q) * inv;
        hit[l] = (det.abs() >= 1e-20)
            & (0.0..=1.0).contains(&u)
            & !(v < 0.0 || u + v > 1.0)
            & (d > 0.0)
            & (d <= t_max.0[l]);
        (t[l], b1[l], b2[l]) = (d, u, v);
    }
    (M::of(hit), F(t), F(b1), F(b2))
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
pub(super) struct BoxRay {
    step: [f32; 3],
    base: [f32; 3],
    /// `step` and `base` twice, `[x, y, z, 0, x, y, z, 0]`, for [`BoxRay::enter_pair`].
    step2: [f32; 8],
    base2: [f32; 8],
}

/// The largest inverse direction component a box test uses. Well below `f32::MAX`, so that
/// `scale * inv` and `(origin - org) * inv` stay finite for any scene extent below 1e18 and a
/// zero component cannot make `inf - inf`; a direction component below 1e-20 of a unit
/// direction moves the ray less than 1e-14 over 1e6 units, so no box test can tell.
pub(super) const INV_DIR_LIMIT: f32 = 1e20;

impl BoxRay {
    /// Both per-axis terms are clamped to finite values, so `q * step + base` is never NaN:
    /// the box test can then use plain compare-and-select min/max, one instruction each,
    /// instead of `f32::min`'s NaN rules.
    #[inline]
    pub(super) fn new(org: Vec3, dir: Vec3, frame: &BvhFrame) -> BoxRay {
        let finite = |v: Vec3| v.clamp(Vec3::splat(-f32::MAX), Vec3::splat(f32::MAX));
        let inv = inv_dir(dir).clamp(Vec3::splat(-INV_DIR_LIMIT), Vec3::splat(INV_DIR_LIMIT));
        let step: [f32; 3] = finite(frame.scale * inv).into();
        let base: [f32; 3] = finite((frame.origin - org) * inv).into();
        let twice = |v: [f32; 3]| [v[0], v[1], v[2], 0.0, v[0], v[1], v[2], 0.0];
        BoxRay {
            step,
            base,
            step2: twice(step),
            base2: twice(base),
        }
    }

    /// [`BoxRay::enter`] for an inner node's two children.
    #[inline(always)]
    pub(super) fn enter_pair(&self, pair: &[BvhNode; 2], t_max: f32) -> (Option<f32>, Option<f32>) {
        let boxes: &[u8; 32] = bytemuck::cast_ref(pair);
        crate::lanes::quantized_box_pair(boxes, &self.step2, &self.base2, t_max)
            .unwrap_or_else(|| (self.enter(&pair[0], t_max), self.enter(&pair[1], t_max)))
    }

    /// The entry distance into `n`'s box when the ray meets it within `[0, t_max]`, written
    /// per axis so it stays in registers.
    #[inline(always)]
    pub(super) fn enter(&self, n: &BvhNode, t_max: f32) -> Option<f32> {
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
pub(super) fn min_fast(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// `max` for operands that are never NaN: a single `maxss`.
#[inline(always)]
pub(super) fn max_fast(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// Leaves of at least this many triangles are tested [`LANES`] at a time
/// ([`GeometryChunk::leaf_lanes`]); smaller ones, one by one. Large chunks have leaves of up
/// to eight (the preprocessor's `bvh_params`), small ones of at most two.
pub(crate) const LEAF_LANES_FROM: u32 = 3;

impl TriangleLanes {
    /// Triangles given by their stored corners (at most [`LANES`]) gathered into lanes, as
    /// `GeometryChunk::leaf_lanes` gathers them from the vertices (the same numbers: the
    /// corners hold the same f32 subtractions); lanes past them stay degenerate.
    #[inline(always)]
    pub(crate) fn corner_lanes(corners: &[Corners]) -> TriangleLanes {
        let n = corners.len();
        TriangleLanes {
            p0: V8::gather(n, |l| corners[l].p0.as_ref()),
            e1: V8::gather(n, |l| corners[l].e1.as_ref()),
            e2: V8::gather(n, |l| corners[l].e2.as_ref()),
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
        let (hit, t, b1, b2) = g.intersect(org, dir, *limit);
        for l in 0..LANES {
            if hit.at(l) && best.is_none_or(|b| t.0[l] < b.t) {
                *best = Some(Hit {
                    t: t.0[l],
                    tri: first + l as u32,
                    b1: b1.0[l],
                    b2: b2.0[l],
                });
                *limit = t.0[l];
            }
        }
    }

    /// [`Self::leaf_any_hit`]'s test of the triangles held in lanes `g`.
    #[inline(always)]
    pub(crate) fn lanes_any_hit(g: &TriangleLanes, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let (hit, t, _, _) = g.intersect(org, dir, t_max);
        (hit & t.lt(F::splat(t_max))).any()
    }

    /// [`intersect_lanes`] of one ray against the eight triangles.
    #[inline(always)]
    fn intersect(&self, org: Vec3, dir: Vec3, t_max: f32) -> (M8, F8, F8, F8) {
        let (org, dir) = (V8::splat(org), V8::splat(dir));
        intersect_lanes(self.p0, self.e1, self.e2, org, dir, F::splat(t_max))
    }
}
