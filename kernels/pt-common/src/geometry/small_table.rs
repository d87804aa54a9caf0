//! The small-chunk table: a chunk of at most `SMALL_CHUNK_TRIANGLES` triangles searched
//! without its BVH, each triangle held as its plane-space map (`PlaneSpace`), eight
//! triangles against one ray or each triangle against eight rays (`RayLanes`).

use super::format::*;
use super::primitives::*;
use crate::items::Ray;
use crate::lanes::{F, F8, M, M8, U8, V, V8};
use glam::Vec3;

/// Chunks of at most this many triangles are searched by [`SmallChunkTable`] rather than
/// through their BVH.
pub const SMALL_CHUNK_TRIANGLES: usize = 64;

/// One group of [`LANES`] triangles, structure of arrays: each triangle's [`PlaneSpace`]
/// rows, per row and column.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(super) struct PlaneLanes {
    /// `rows[r][c][lane]`: row `r` (b1, b2, plane), column `c` (x, y, z, offset).
    rows: [[[f32; LANES]; 4]; 3],
}

impl PlaneLanes {
    /// Every lane a degenerate triangle, never hit.
    pub(super) const DEGENERATE: PlaneLanes = PlaneLanes {
        rows: [[[0.0; LANES]; 4]; 3],
    };
}

/// A triangle as the affine map that takes corner 0, corner 1, corner 2 and corner 0 plus
/// the normal to the origin and the three unit points (Baldwin and Weber, "Fast Ray-Triangle
/// Intersections by Coordinate Transformation", JCGT 2016, in its general twelve-number
/// form). Rows are `[x, y, z, offset]`: row 0 gives `b1`, row 1 `b2`, row 2 the signed
/// distance from the plane in units of the normal. A ray meets the plane where row 2 of its
/// point is zero, and the hit's barycentrics are rows 0 and 1 there: about half the
/// arithmetic of Möller-Trumbore per ray and triangle, and no corner or edge loads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneSpace {
    /// The map's rows.
    pub rows: [[f32; 4]; 3],
}

impl PlaneSpace {
    /// The map of `c`, computed in `f64` and rounded once; all zeros (never hit) for a
    /// triangle without area or one whose map does not fit in `f32`.
    pub fn of(c: &Corners) -> PlaneSpace {
        let v = |v: Vec3| [f64::from(v.x), f64::from(v.y), f64::from(v.z)];
        let (p0, e1, e2) = (v(c.p0), v(c.e1), v(c.e2));
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let n = cross(e1, e2);
        let area2 = dot(n, n);
        let degenerate = PlaneSpace {
            rows: [[0.0; 4]; 3],
        };
        if !(area2 > 0.0 && area2.is_finite()) {
            return degenerate;
        }
        // The inverse of the matrix with columns e1, e2, n: its rows are e2 x n, n x e1 and
        // n, each over the determinant n . n.
        let row = |r: [f64; 3]| {
            let r = r.map(|x| x / area2);
            [r[0], r[1], r[2], -dot(r, p0)].map(|x| x as f32)
        };
        let rows = [row(cross(e2, n)), row(cross(n, e1)), row(n)];
        if rows.iter().flatten().all(|x| x.is_finite()) {
            PlaneSpace { rows }
        } else {
            degenerate
        }
    }
}

/// Whether the triangles of `rows` (one per lane, or one for all lanes) are hit within
/// `(0, t_max]` by the rays `org`, `dir` (one per lane, or one for all), and at what
/// `(t, b1, b2)`: the one ray-triangle test of every table search, eight triangles against
/// one ray, one triangle against eight rays, or one against one. A ray parallel to the plane
/// gets an infinite or NaN distance, and misses.
#[inline(always)]
pub(super) fn plane_space_test<const N: usize>(
    rows: &[[F<N>; 4]; 3],
    org: V<N>,
    dir: V<N>,
    t_max: F<N>,
) -> (M<N>, F<N>, F<N>, F<N>) {
    let t = plane_distance(&rows[2], org, dir);
    let (inside, b1, b2) = plane_inside(rows, org, dir, t);
    let ahead = t.gt(F::splat(0.0)) & t.le(t_max);
    (ahead & inside, t, b1, b2)
}

/// The distance at which each ray meets its plane (row 2 of a [`PlaneSpace`]):
/// [`plane_space_test`]'s first half.
#[inline(always)]
pub(super) fn plane_distance<const N: usize>(plane: &[F<N>; 4], org: V<N>, dir: V<N>) -> F<N> {
    let height = org.z.madd(
        plane[2],
        org.y.madd(plane[1], org.x.madd(plane[0], plane[3])),
    );
    let climb = dir.z.madd(plane[2], dir.y.madd(plane[1], dir.x * plane[0]));
    -height / climb
}

/// Whether each ray's point at distance `t` lies in its triangle, and its barycentrics
/// there: [`plane_space_test`]'s second half.
#[inline(always)]
pub(super) fn plane_inside<const N: usize>(
    rows: &[[F<N>; 4]; 3],
    org: V<N>,
    dir: V<N>,
    t: F<N>,
) -> (M<N>, F<N>, F<N>) {
    let (px, py, pz) = (
        t.madd(dir.x, org.x),
        t.madd(dir.y, org.y),
        t.madd(dir.z, org.z),
    );
    let b = |r: &[F<N>; 4]| pz.madd(r[2], py.madd(r[1], px.madd(r[0], r[3])));
    let (b1, b2) = (b(&rows[0]), b(&rows[1]));
    let zero = F::splat(0.0);
    let inside = b1.ge(zero) & b2.ge(zero) & (b1 + b2).le(F::splat(1.0));
    (inside, b1, b2)
}

/// A small chunk's triangles laid out to be tested all at once, eight at a time.
///
/// A ray meets most of a small chunk's BVH nodes anyway (in the Cornell box, a room seen from
/// inside, every ray starts within every wall's node), so testing each triangle without the
/// tree costs less than walking it. Each triangle is held as its [`PlaneSpace`] map, which
/// costs fewer operations per test than the BVH's Möller-Trumbore: distances and
/// barycentrics agree with the BVH's to rounding, not to the bit (a ray through an edge may
/// hit the triangle on one side in one and on the other in the other). Every search of the
/// table, eight rays at once or one, gives the same numbers, and the first triangle in chunk
/// order wins a tie. Lanes past the last triangle are degenerate and never hit.
pub struct SmallChunkTable {
    groups: Vec<PlaneLanes>,
    /// Triangles in the table; the lanes after them are padding.
    len: usize,
}

/// Up to [`RAY_LANES`] rays, each searched to its own `t_max`, as
/// [`GeometryChunk::closest_hits`] and [`GeometryChunk::any_hits`] take them (a scene of one
/// cell has no cell exit to stop at: [`crate::toplevel::Partition::is_one_cell`]), and how
/// many there are.
#[inline]
pub fn searches_to_t_max<'r>(
    rays: impl IntoIterator<Item = &'r Ray>,
) -> ([(Ray, f32); RAY_LANES], usize) {
    let mut search = [(Ray::default(), 0.0); RAY_LANES];
    let mut n = 0;
    for (ray, s) in rays.into_iter().zip(&mut search) {
        *s = (*ray, ray.t_max);
        n += 1;
    }
    (search, n)
}

/// Rays searched together by [`SmallChunkTable::closest_hits`] and
/// [`SmallChunkTable::any_hits`], one per SIMD lane.
pub const RAY_LANES: usize = LANES;

/// Up to [`RAY_LANES`] rays in lanes, each with the end of its search. Lanes past the rays
/// given are never hit.
#[derive(Clone, Copy)]
pub struct RayLanes {
    org: V8,
    dir: V8,
    t_max: F8,
    /// Lanes that hold a ray.
    live: M8,
}

impl RayLanes {
    /// The rays `(origin, direction, t_max)` of `rays`, at most [`RAY_LANES`].
    pub fn of(rays: impl IntoIterator<Item = (Vec3, Vec3, f32)>) -> RayLanes {
        let mut lanes = RayLanes {
            org: V8::splat(Vec3::ZERO),
            dir: V8::splat(Vec3::ZERO),
            t_max: F8::splat(-1.0),
            live: M8::of([false; LANES]),
        };
        for (l, (org, dir, t_max)) in rays.into_iter().enumerate() {
            assert!(l < LANES, "at most {LANES} rays in one RayLanes");
            (lanes.org.x.0[l], lanes.org.y.0[l], lanes.org.z.0[l]) = org.into();
            (lanes.dir.x.0[l], lanes.dir.y.0[l], lanes.dir.z.0[l]) = dir.into();
            lanes.t_max.0[l] = t_max;
            lanes.live.0[l] = u32::MAX;
        }
        lanes
    }
}

impl PlaneLanes {
    /// Lane `l`'s triangle, in every lane.
    #[inline(always)]
    fn broadcast(&self, l: usize) -> [[F8; 4]; 3] {
        std::array::from_fn(|r| std::array::from_fn(|c| F::splat(self.rows[r][c][l])))
    }

    /// Each lane's triangle in its lane.
    #[inline(always)]
    fn lanes(&self) -> [[F8; 4]; 3] {
        std::array::from_fn(|r| std::array::from_fn(|c| F(self.rows[r][c])))
    }
}

impl std::fmt::Debug for SmallChunkTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SmallChunkTable({} groups of {LANES})",
            self.groups.len()
        )
    }
}

impl SmallChunkTable {
    /// The table of the triangles `corners` (at most [`SMALL_CHUNK_TRIANGLES`]).
    pub fn build(corners: &[Corners]) -> SmallChunkTable {
        let mut groups = vec![PlaneLanes::DEGENERATE; corners.len().div_ceil(LANES)];
        for (i, c) in corners.iter().enumerate() {
            let map = PlaneSpace::of(c);
            let (g, l) = (&mut groups[i / LANES], i % LANES);
            for (r, row) in map.rows.iter().enumerate() {
                for (c, &x) in row.iter().enumerate() {
                    g.rows[r][c][l] = x;
                }
            }
        }
        SmallChunkTable {
            groups,
            len: corners.len(),
        }
    }

    /// Triangle `i`, in every lane.
    #[inline(always)]
    fn triangle(&self, i: usize) -> [[F8; 4]; 3] {
        self.groups[i / LANES].broadcast(i % LANES)
    }

    /// [`SmallChunkTable::closest_hit`] for each ray of `rays` at once: one triangle at a
    /// time against all of them, so choosing the closest is a per-lane select rather than a
    /// branch per triangle. The same hits, ties included, as one ray at a time.
    pub fn closest_hits(&self, rays: &RayLanes) -> [Option<Hit>; RAY_LANES] {
        let mut found = M8::of([false; LANES]);
        let mut best_t = rays.t_max;
        let (mut tri, mut best_b1, mut best_b2) = (U8::splat(0), F8::splat(0.0), F8::splat(0.0));
        for i in 0..self.len {
            let (hit, t, b1, b2) = plane_space_test(&self.triangle(i), rays.org, rays.dir, best_t);
            // Within `t_max` for a lane's first hit, strictly closer after it: the first
            // triangle in chunk order wins a tie.
            let take = hit & (!found | t.lt(best_t));
            found = found | take;
            best_t = take.select(t, best_t);
            tri = take.select_u(U8::splat(i as u32), tri);
            best_b1 = take.select(b1, best_b1);
            best_b2 = take.select(b2, best_b2);
        }
        std::array::from_fn(|l| {
            found.at(l).then_some(Hit {
                t: best_t.0[l],
                tri: tri.0[l],
                b1: best_b1.0[l],
                b2: best_b2.0[l],
            })
        })
    }

    /// [`SmallChunkTable::any_hit`] for each ray of `rays` at once (`false` for the lanes
    /// past them), ending when every ray is occluded.
    pub fn any_hits(&self, rays: &RayLanes) -> [bool; RAY_LANES] {
        let mut occluded = M8::of([false; LANES]);
        let zero = F8::splat(0.0);
        for i in 0..self.len {
            // Occluded by triangle `i`: meets its plane strictly inside the segment, at a
            // point inside it. A segment between two points on the same side of the plane
            // (inside a convex room, every wall's) needs no more than the first.
            let rows = self.triangle(i);
            let t = plane_distance(&rows[2], rays.org, rays.dir);
            let crosses = t.gt(zero) & t.lt(rays.t_max);
            if crosses.any() {
                let (inside, _, _) = plane_inside(&rows, rays.org, rays.dir, t);
                occluded = occluded | (crosses & inside);
            }
            if i % LANES == LANES - 1 && (occluded | !rays.live).all() {
                break;
            }
        }
        std::array::from_fn(|l| occluded.at(l))
    }

    /// The closest hit with `0 < t <= t_max`, the first triangle in chunk order on a tie.
    pub fn closest_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        let (org, dir) = (V8::splat(org), V8::splat(dir));
        for (gi, g) in self.groups.iter().enumerate() {
            let (hit, t, b1, b2) = plane_space_test(&g.lanes(), org, dir, F::splat(limit));
            for l in 0..LANES {
                if hit.at(l) && best.is_none_or(|b| t.0[l] < b.t) {
                    best = Some(Hit {
                        t: t.0[l],
                        tri: (gi * LANES + l) as u32,
                        b1: b1.0[l],
                        b2: b2.0[l],
                    });
                    limit = t.0[l];
                }
            }
        }
        best
    }

    /// True when any triangle is hit with `0 < t < t_max`.
    pub fn any_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let (org, dir, t_max) = (V8::splat(org), V8::splat(dir), F::splat(t_max));
        self.groups.iter().any(|g| {
            let (hit, t, _, _) = plane_space_test(&g.lanes(), org, dir, t_max);
            (hit & t.lt(t_max)).any()
        })
    }
}
