//! The small-chunk table: a chunk of at most `SMALL_CHUNK_TRIANGLES` triangles searched
//! without its BVH, each triangle held as its plane-space map (`PlaneSpace`), eight
//! triangles against one ray or each triangle against eight rays (`RayLanes`).

use super::format::*;
use super::primitives::*;
use crate::items::Ray;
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

/// `a * b + c`, fused where the build has FMA (see [`PlaneSpace`]'s search): every search of
/// a table, in lanes or one ray at a time, uses this one, so all give the same numbers.
#[inline(always)]
pub(super) fn madd(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(target_feature = "fma")]
    {
        a.mul_add(b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        a * b + c
    }
}

/// [`madd`] in AVX2 lanes.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[inline(always)]
pub(super) unsafe fn madd8(
    a: std::arch::x86_64::__m256,
    b: std::arch::x86_64::__m256,
    c: std::arch::x86_64::__m256,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    #[cfg(target_feature = "fma")]
    {
        _mm256_fmadd_ps(a, b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        _mm256_add_ps(_mm256_mul_ps(a, b), c)
    }
}

/// Whether the triangle of `rows` is hit within `(0, t_max]`, and at what `(t, b1, b2)`.
/// Branch-free, so a loop over lanes vectorizes; the AVX2 search does these operations in
/// this order. A ray parallel to the plane gets an infinite or NaN distance, and misses.
#[inline(always)]
pub(super) fn plane_space_test(
    rows: &[[f32; 4]; 3],
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> (bool, f32, f32, f32) {
    let [r0, r1, r2] = rows;
    let height = madd(org.z, r2[2], madd(org.y, r2[1], madd(org.x, r2[0], r2[3])));
    let climb = madd(dir.z, r2[2], madd(dir.y, r2[1], dir.x * r2[0]));
    let t = -height / climb;
    let p = [
        madd(t, dir.x, org.x),
        madd(t, dir.y, org.y),
        madd(t, dir.z, org.z),
    ];
    let b = |r: &[f32; 4]| madd(p[2], r[2], madd(p[1], r[1], madd(p[0], r[0], r[3])));
    let (b1, b2) = (b(r0), b(r1));
    let hit = (t > 0.0) & (t <= t_max) & (b1 >= 0.0) & (b2 >= 0.0) & (b1 + b2 <= 1.0);
    (hit, t, b1, b2)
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

/// Up to [`RAY_LANES`] rays, structure of arrays, each with the end of its search. Lanes past
/// the rays given are never hit.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub struct RayLanes {
    org: [[f32; LANES]; 3],
    dir: [[f32; LANES]; 3],
    t_max: [f32; LANES],
    /// Lanes that hold a ray.
    live: [bool; LANES],
}

impl RayLanes {
    /// The rays `(origin, direction, t_max)` of `rays`, at most [`RAY_LANES`].
    pub fn of(rays: impl IntoIterator<Item = (Vec3, Vec3, f32)>) -> RayLanes {
        let mut lanes = RayLanes {
            org: [[0.0; LANES]; 3],
            dir: [[0.0; LANES]; 3],
            t_max: [-1.0; LANES],
            live: [false; LANES],
        };
        for (l, (org, dir, t_max)) in rays.into_iter().enumerate() {
            assert!(l < LANES, "at most {LANES} rays in one RayLanes");
            for a in 0..3 {
                lanes.org[a][l] = org[a];
                lanes.dir[a][l] = dir[a];
            }
            lanes.t_max[l] = t_max;
            lanes.live[l] = true;
        }
        lanes
    }
}

/// [`RayLanes`] in AVX2 registers.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
pub(super) struct RayRegs {
    org: [std::arch::x86_64::__m256; 3],
    dir: [std::arch::x86_64::__m256; 3],
    t_max: std::arch::x86_64::__m256,
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
impl RayRegs {
    #[inline(always)]
    pub(super) unsafe fn load(r: &RayLanes) -> RayRegs {
        use std::arch::x86_64::_mm256_load_ps;
        // SAFETY (caller: AVX2): `RayLanes` is 32-byte aligned, so is every lane array.
        let v = |a: &[f32; LANES]| unsafe { _mm256_load_ps(a.as_ptr()) };
        RayRegs {
            org: [v(&r.org[0]), v(&r.org[1]), v(&r.org[2])],
            dir: [v(&r.dir[0]), v(&r.dir[1]), v(&r.dir[2])],
            t_max: v(&r.t_max),
        }
    }
}

/// Per ray lane: whether the triangle of `rows` is hit within `(0, t_max]` of its lane's ray
/// (`t_max` given per lane), and at what `(t, b1, b2)`: [`plane_space_test`] with the
/// triangle fixed and the ray varying.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
#[inline(always)]
pub(super) fn intersect_rays(
    rows: &[[f32; 4]; 3],
    rays: &RayLanes,
    t_max: &[f32; LANES],
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    lane_results(|l| {
        let org = Vec3::new(rays.org[0][l], rays.org[1][l], rays.org[2][l]);
        let dir = Vec3::new(rays.dir[0][l], rays.dir[1][l], rays.dir[2][l]);
        plane_space_test(rows, org, dir, t_max[l])
    })
}

/// Per lane: whether triangle lane `l` of `g` is hit within `(0, t_max]`, and at what
/// `(t, b1, b2)`: [`plane_space_test`] with the ray fixed and the triangle varying.
#[inline(always)]
pub(super) fn plane_lanes(
    g: &PlaneLanes,
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    lane_results(|l| {
        let rows = std::array::from_fn(|r| std::array::from_fn(|c| g.rows[r][c][l]));
        plane_space_test(&rows, org, dir, t_max)
    })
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

    /// Triangle `i`'s map.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    pub(super) fn triangle(&self, i: usize) -> [[f32; 4]; 3] {
        let (g, l) = (&self.groups[i / LANES], i % LANES);
        std::array::from_fn(|r| std::array::from_fn(|c| g.rows[r][c][l]))
    }

    /// [`SmallChunkTable::closest_hit`] for each ray of `rays` at once: one triangle at a
    /// time against all of them, so choosing the closest is a per-lane select rather than a
    /// branch per triangle. The same hits, ties included, as one ray at a time.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    pub fn closest_hits(&self, rays: &RayLanes) -> [Option<Hit>; RAY_LANES] {
        let mut found = [false; LANES];
        let mut best_t = rays.t_max;
        let (mut tri, mut best_b1, mut best_b2) = ([0u32; LANES], [0.0; LANES], [0.0; LANES]);
        for i in 0..self.len {
            let (hit, t, b1, b2) = intersect_rays(&self.triangle(i), rays, &best_t);
            for l in 0..LANES {
                // Within `t_max` for a lane's first hit, strictly closer after it: the first
                // triangle in chunk order wins a tie.
                let take = hit[l] & (!found[l] | (t[l] < best_t[l]));
                found[l] |= take;
                best_t[l] = if take { t[l] } else { best_t[l] };
                tri[l] = if take { i as u32 } else { tri[l] };
                best_b1[l] = if take { b1[l] } else { best_b1[l] };
                best_b2[l] = if take { b2[l] } else { best_b2[l] };
            }
        }
        std::array::from_fn(|l| {
            found[l].then_some(Hit {
                t: best_t[l],
                tri: tri[l],
                b1: best_b1[l],
                b2: best_b2[l],
            })
        })
    }

    /// [`SmallChunkTable::any_hit`] for each ray of `rays` at once (`false` for the lanes
    /// past them), ending when every ray is occluded.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    pub fn any_hits(&self, rays: &RayLanes) -> [bool; RAY_LANES] {
        let mut occluded = [false; LANES];
        let mut done: [bool; LANES] = std::array::from_fn(|l| !rays.live[l]);
        for i in 0..self.len {
            let (hit, t, _, _) = intersect_rays(&self.triangle(i), rays, &rays.t_max);
            for l in 0..LANES {
                occluded[l] |= hit[l] & (t[l] < rays.t_max[l]);
                done[l] |= occluded[l];
            }
            if i % LANES == LANES - 1 && done.iter().all(|&d| d) {
                break;
            }
        }
        occluded
    }

    /// [`SmallChunkTable::closest_hits`] with AVX2: [`intersect_rays`]' operations, one
    /// ray per lane of each vector.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    pub fn closest_hits(&self, rays: &RayLanes) -> [Option<Hit>; RAY_LANES] {
        use std::arch::x86_64::*;
        // SAFETY: AVX2 is enabled at compile time; every load and store is of a whole
        // 32-byte lane array.
        unsafe {
            let r = RayRegs::load(rays);
            let (mut found, mut best_t) = (_mm256_setzero_ps(), r.t_max);
            let (mut tri, mut b1, mut b2) = (
                _mm256_setzero_ps(),
                _mm256_setzero_ps(),
                _mm256_setzero_ps(),
            );
            let all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
            for i in 0..self.len {
                let (hit, t, u, v) = self.intersect_avx2(i, &r, best_t);
                // Within `t_max` for a lane's first hit, strictly closer after it: the first
                // triangle in chunk order wins a tie.
                let closer = _mm256_cmp_ps::<_CMP_LT_OQ>(t, best_t);
                let take = _mm256_and_ps(hit, _mm256_or_ps(closer, _mm256_xor_ps(found, all)));
                found = _mm256_or_ps(found, take);
                best_t = _mm256_blendv_ps(best_t, t, take);
                let index = _mm256_castsi256_ps(_mm256_set1_epi32(i as i32));
                tri = _mm256_blendv_ps(tri, index, take);
                b1 = _mm256_blendv_ps(b1, u, take);
                b2 = _mm256_blendv_ps(b2, v, take);
            }
            let mut lanes = [[0.0f32; LANES]; 4];
            for (dst, v) in lanes.iter_mut().zip([best_t, tri, b1, b2]) {
                _mm256_storeu_ps(dst.as_mut_ptr(), v);
            }
            let found = _mm256_movemask_ps(found);
            std::array::from_fn(|l| {
                (found & (1 << l) != 0).then(|| Hit {
                    t: lanes[0][l],
                    tri: lanes[1][l].to_bits(),
                    b1: lanes[2][l],
                    b2: lanes[3][l],
                })
            })
        }
    }

    /// [`SmallChunkTable::any_hits`] with AVX2.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    pub fn any_hits(&self, rays: &RayLanes) -> [bool; RAY_LANES] {
        use std::arch::x86_64::*;
        // SAFETY: as in `closest_hits`.
        unsafe {
            let r = RayRegs::load(rays);
            let mut occluded = _mm256_setzero_ps();
            let idle = !rays
                .live
                .iter()
                .enumerate()
                .fold(0, |m, (l, &on)| m | (i32::from(on) << l))
                & 0xff;
            for i in 0..self.len {
                // Occluded by triangle `i`: meets its plane strictly inside the segment, at a
                // point inside it. A segment between two points on the same side of the
                // plane (inside a convex room, every wall's) needs no more than the first.
                let t = self.plane_avx2(i, &r);
                let crosses = _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(t, _mm256_setzero_ps()),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(t, r.t_max),
                );
                if _mm256_movemask_ps(crosses) != 0 {
                    let (inside, _, _) = self.inside_avx2(i, &r, t);
                    occluded = _mm256_or_ps(occluded, _mm256_and_ps(crosses, inside));
                }
                if i % LANES == LANES - 1 && (_mm256_movemask_ps(occluded) | idle) == 0xff {
                    break;
                }
            }
            let occluded = _mm256_movemask_ps(occluded);
            std::array::from_fn(|l| occluded & (1 << l) != 0)
        }
    }

    /// Triangle `i` against every lane of `r`: [`intersect_rays`] with AVX2 (the same
    /// operations in the same order, and the same answers for NaN). Returns the hit mask and
    /// `(t, b1, b2)`.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    pub(super) unsafe fn intersect_avx2(
        &self,
        i: usize,
        r: &RayRegs,
        t_max: std::arch::x86_64::__m256,
    ) -> (
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
    ) {
        use std::arch::x86_64::*;
        // SAFETY (both): the caller's.
        let t = unsafe { self.plane_avx2(i, r) };
        let (inside, b1, b2) = unsafe { self.inside_avx2(i, r, t) };
        let ahead = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GT_OQ>(t, _mm256_setzero_ps()),
            _mm256_cmp_ps::<_CMP_LE_OQ>(t, t_max),
        );
        (_mm256_and_ps(ahead, inside), t, b1, b2)
    }

    /// Per lane of `r`, the distance at which its ray meets triangle `i`'s plane:
    /// [`plane_space_test`]'s first half.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    pub(super) unsafe fn plane_avx2(&self, i: usize, r: &RayRegs) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        let (g, l) = (&self.groups[i / LANES], i % LANES);
        let plane = [0, 1, 2, 3].map(|c| _mm256_broadcast_ss(&g.rows[2][c][l]));
        let [ox, oy, oz] = r.org;
        let [dx, dy, dz] = r.dir;
        // SAFETY: the caller's (AVX2).
        unsafe {
            let height = madd8(
                oz,
                plane[2],
                madd8(oy, plane[1], madd8(ox, plane[0], plane[3])),
            );
            let climb = madd8(
                dz,
                plane[2],
                madd8(dy, plane[1], _mm256_mul_ps(dx, plane[0])),
            );
            _mm256_div_ps(_mm256_xor_ps(height, _mm256_set1_ps(-0.0)), climb)
        }
    }

    /// Per lane of `r`, whether its ray's point at distance `t` lies in triangle `i`, and
    /// its barycentrics there: [`plane_space_test`]'s second half.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    pub(super) unsafe fn inside_avx2(
        &self,
        i: usize,
        r: &RayRegs,
        t: std::arch::x86_64::__m256,
    ) -> (
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
        std::arch::x86_64::__m256,
    ) {
        use std::arch::x86_64::*;
        let (g, l) = (&self.groups[i / LANES], i % LANES);
        let row = |k: usize| [0, 1, 2, 3].map(|c| _mm256_broadcast_ss(&g.rows[k][c][l]));
        let [ox, oy, oz] = r.org;
        let [dx, dy, dz] = r.dir;
        // SAFETY: the caller's (AVX2).
        unsafe {
            let (px, py, pz) = (madd8(t, dx, ox), madd8(t, dy, oy), madd8(t, dz, oz));
            let b = |w: [__m256; 4]| madd8(pz, w[2], madd8(py, w[1], madd8(px, w[0], w[3])));
            let (b1, b2) = (b(row(0)), b(row(1)));
            let zero = _mm256_setzero_ps();
            let inside = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(b1, zero),
                    _mm256_cmp_ps::<_CMP_GE_OQ>(b2, zero),
                ),
                _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_add_ps(b1, b2), _mm256_set1_ps(1.0)),
            );
            (inside, b1, b2)
        }
    }

    /// The closest hit with `0 < t <= t_max`, the first triangle in chunk order on a tie.
    pub fn closest_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        for (gi, g) in self.groups.iter().enumerate() {
            let (hit, t, b1, b2) = plane_lanes(g, org, dir, limit);
            for l in 0..LANES {
                if hit[l] && best.is_none_or(|b| t[l] < b.t) {
                    best = Some(Hit {
                        t: t[l],
                        tri: (gi * LANES + l) as u32,
                        b1: b1[l],
                        b2: b2[l],
                    });
                    limit = t[l];
                }
            }
        }
        best
    }

    /// True when any triangle is hit with `0 < t < t_max`.
    pub fn any_hit(&self, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        self.groups.iter().any(|g| {
            let (hit, t, _, _) = plane_lanes(g, org, dir, t_max);
            (0..LANES).any(|l| hit[l] & (t[l] < t_max))
        })
    }
}
