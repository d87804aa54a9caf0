//! The tests a traversal is made of: a ray against a box (`slab`, `BoxRay` for quantized
//! nodes) and against triangles, one (`intersect`, Möller-Trumbore) or eight in lanes
//! (`TriangleLanes`), each lane with the one-triangle test's float operations.

use super::format::*;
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

/// Ray-triangle distance by Möller-Trumbore, or `None`. Returns `(t, b1, b2)`.
#[inline]
pub fn intersect(c: &Corners, org: Vec3, dir: Vec3) -> Option<(f32, f32, f32)> {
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
    Some((e2.dot(q) * inv, b1, b2))
}

/// Triangles searched together, one per SIMD lane (AVX2 holds eight `f32`).
pub(super) const LANES: usize = 8;

/// One group of [`LANES`] triangles, structure of arrays: corner 0, edge 1 and edge 2, each
/// per axis.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(crate) struct TriangleLanes {
    pub(super) p0: [[f32; LANES]; 3],
    pub(super) e1: [[f32; LANES]; 3],
    pub(super) e2: [[f32; LANES]; 3],
}

impl TriangleLanes {
    /// Puts triangle `c` in lane `l`.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    pub(super) fn set(&mut self, l: usize, c: &Corners) {
        for a in 0..3 {
            self.p0[a][l] = c.p0[a];
            self.e1[a][l] = c.e1[a];
            self.e2[a][l] = c.e2[a];
        }
    }

    /// Every lane a degenerate triangle at the origin, never hit.
    pub(super) const DEGENERATE: TriangleLanes = TriangleLanes {
        p0: [[0.0; LANES]; 3],
        e1: [[0.0; LANES]; 3],
        e2: [[0.0; LANES]; 3],
    };
}

/// Eight `[x, y, z, _]` vectors (one point or edge per lane) as `[x0..x7]`, `[y0..y7]`,
/// `[z0..z7]`: two 4x4 transposes in registers, for the leaf gathers.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[inline(always)]
pub(super) fn axes_of_points(
    c: &[std::arch::x86_64::__m128; LANES],
) -> [std::arch::x86_64::__m256; 3] {
    use std::arch::x86_64::*;
    // SAFETY: AVX2 is enabled at compile time (the cfg above); register operations only.
    unsafe {
        let transpose = |c: &[__m128]| {
            let (xy01, xy23) = (_mm_unpacklo_ps(c[0], c[1]), _mm_unpacklo_ps(c[2], c[3]));
            let (z01, z23) = (_mm_unpackhi_ps(c[0], c[1]), _mm_unpackhi_ps(c[2], c[3]));
            [
                _mm_movelh_ps(xy01, xy23),
                _mm_movehl_ps(xy23, xy01),
                _mm_movelh_ps(z01, z23),
            ]
        };
        let (lo, hi) = (transpose(&c[..4]), transpose(&c[4..]));
        [0, 1, 2].map(|a| _mm256_set_m128(hi[a], lo[a]))
    }
}

/// Per lane: whether triangle lane `l` of `g` is hit within `(0, t_max]`, and at what
/// `(t, b1, b2)`. Branch-free over the lanes, so the compiler vectorizes it.
#[inline(always)]
pub(super) fn intersect_lanes(
    g: &TriangleLanes,
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    lane_results(|l| {
        let e1 = Vec3::new(g.e1[0][l], g.e1[1][l], g.e1[2][l]);
        let e2 = Vec3::new(g.e2[0][l], g.e2[1][l], g.e2[2][l]);
        let p0 = Vec3::new(g.p0[0][l], g.p0[1][l], g.p0[2][l]);
        intersect_branchless(p0, e1, e2, org, dir, t_max)
    })
}

/// `test(l)`'s hit, distance and barycentrics for every lane `l`, as lane arrays: the loop
/// each per-lane search shares, which the compiler vectorizes.
#[inline(always)]
pub(super) fn lane_results(
    test: impl Fn(usize) -> (bool, f32, f32, f32),
) -> ([bool; LANES], [f32; LANES], [f32; LANES], [f32; LANES]) {
    let (mut hit, mut t, mut b1, mut b2) =
        ([false; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        (hit[l], t[l], b1[l], b2[l]) = test(l);
    }
    (hit, t, b1, b2)
}

/// [`intersect`] without branches, for one lane of a vectorized loop: whether the triangle
/// is hit within `(0, t_max]`, and `(t, b1, b2)`. The same float operations, and the same
/// outcome for NaN (a NaN `det` fails there at `u`, here at once).
#[inline(always)]
pub(super) fn intersect_branchless(
    p0: Vec3,
    e1: Vec3,
    e2: Vec3,
    org: Vec3,
    dir: Vec3,
    t_max: f32,
) -> (bool, f32, f32, f32) {
    let p = dir.cross(e2);
    let det = e1.dot(p);
    let inv = 1.0 / det;
    let s = org - p0;
    let u = s.dot(p) * inv;
    let q = s.cross(e1);
    let v = dir.dot(q) * inv;
    let d = e2.dot(q) * inv;
    let hit = (det.abs() >= 1e-20)
        & (0.0..=1.0).contains(&u)
        & !(v < 0.0 || u + v > 1.0)
        & (d > 0.0)
        & (d <= t_max);
    (hit, d, u, v)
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
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    step8: std::arch::x86_64::__m256,
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    base8: std::arch::x86_64::__m256,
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
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        // SAFETY: AVX2 is enabled at compile time.
        let (step8, base8) = unsafe {
            use std::arch::x86_64::_mm256_setr_ps;
            let twice = |v: [f32; 3]| _mm256_setr_ps(v[0], v[1], v[2], 0.0, v[0], v[1], v[2], 0.0);
            (twice(step), twice(base))
        };
        BoxRay {
            step,
            base,
            #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
            step8,
            #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
            base8,
        }
    }

    /// [`BoxRay::enter`] for an inner node's two children at once.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    pub(super) fn enter_pair(&self, pair: &[BvhNode; 2], t_max: f32) -> (Option<f32>, Option<f32>) {
        (self.enter(&pair[0], t_max), self.enter(&pair[1], t_max))
    }

    /// [`BoxRay::enter`] for an inner node's two children at once, with AVX2: one node per
    /// 128-bit half, its bounds in lanes 0-2 and a zero in lane 3, which stands for the
    /// search's `t = 0` on the near side and is replaced by `t_max` on the far side. The
    /// same multiplies, adds, compares and selects as [`BoxRay::enter`], so the same
    /// answers for any `t_max` but NaN: only the order in which the three axes' minima and
    /// maxima are taken differs, and for values that are never NaN that changes at most the
    /// sign of a zero entry distance, which no comparison sees. (A NaN `t_max` may open other
    /// nodes, but no triangle is hit within a NaN distance either way.)
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    pub(super) fn enter_pair(&self, pair: &[BvhNode; 2], t_max: f32) -> (Option<f32>, Option<f32>) {
        use std::arch::x86_64::*;
        const _: () = assert!(size_of::<[BvhNode; 2]>() == 32);
        // SAFETY: AVX2 is enabled at compile time; the load reads the 32 bytes of `pair`.
        unsafe {
            let raw = _mm256_loadu_si256(pair.as_ptr().cast());
            // Per half: u16 bounds 0-2 (`qmin`) or 3-5 (`qmax`) widened to u32 lanes 0-2,
            // lane 3 zero (an index with its top bit set writes a zero byte).
            let z = -128i8;
            #[rustfmt::skip]
            let (lo_bytes, hi_bytes) = (
                _mm256_setr_epi8(0, 1, z, z, 2, 3, z, z, 4, 5, z, z, z, z, z, z,
                                 0, 1, z, z, 2, 3, z, z, 4, 5, z, z, z, z, z, z),
                _mm256_setr_epi8(6, 7, z, z, 8, 9, z, z, 10, 11, z, z, z, z, z, z,
                                 6, 7, z, z, 8, 9, z, z, 10, 11, z, z, z, z, z, z),
            );
            let bound = |bytes| {
                let q = _mm256_cvtepi32_ps(_mm256_shuffle_epi8(raw, bytes));
                _mm256_add_ps(_mm256_mul_ps(q, self.step8), self.base8)
            };
            let (lo, hi) = (bound(lo_bytes), bound(hi_bytes));
            let near = _mm256_min_ps(lo, hi);
            let far = _mm256_blend_ps::<0b1000_1000>(_mm256_max_ps(lo, hi), _mm256_set1_ps(t_max));
            // Largest near and smallest far distance of each half, in all its lanes.
            let near = _mm256_max_ps(near, _mm256_permute_ps::<0b01_00_11_10>(near));
            let near = _mm256_max_ps(near, _mm256_permute_ps::<0b10_11_00_01>(near));
            let far = _mm256_min_ps(far, _mm256_permute_ps::<0b01_00_11_10>(far));
            let far = _mm256_min_ps(far, _mm256_permute_ps::<0b10_11_00_01>(far));
            let met = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(near, far));
            let t_a = _mm256_cvtss_f32(near);
            let t_b = _mm_cvtss_f32(_mm256_extractf128_ps::<1>(near));
            (
                (met & 1 != 0).then_some(t_a),
                (met & 0x10 != 0).then_some(t_b),
            )
        }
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
    /// [`Self::leaf_lanes`] gathers them from the vertices (the same numbers: the corners
    /// hold the same f32 subtractions); lanes past them stay degenerate.
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    #[inline(always)]
    pub(crate) fn corner_lanes(corners: &[Corners]) -> TriangleLanes {
        let mut g = TriangleLanes::DEGENERATE;
        for (l, c) in corners.iter().enumerate() {
            g.set(l, c);
        }
        g
    }

    /// [`Self::corner_lanes`] with AVX2: each corner loaded whole, four at a time transposed
    /// in registers, as [`Self::leaf_lanes`] does.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    pub(crate) fn corner_lanes(corners: &[Corners]) -> TriangleLanes {
        use std::arch::x86_64::*;
        assert!(
            corners.len() <= LANES,
            "at most {LANES} triangles in one group"
        );
        // SAFETY: AVX2 is enabled at compile time (the cfg above). Every load reads the
        // three floats of one `Vec3` of a `Corners` in the slice (the masked-off fourth lane
        // is not read); the stores write the 32-byte-aligned fields of `g`.
        unsafe {
            let xyz = _mm_setr_epi32(-1, -1, -1, 0);
            let mut part = [[_mm_setzero_ps(); LANES]; 3];
            for (l, c) in corners.iter().enumerate() {
                for (lanes, v) in part.iter_mut().zip([&c.p0, &c.e1, &c.e2]) {
                    lanes[l] = _mm_maskload_ps(v.as_ref().as_ptr(), xyz);
                }
            }
            let (p0, e1, e2) = (
                axes_of_points(&part[0]),
                axes_of_points(&part[1]),
                axes_of_points(&part[2]),
            );
            let mut g = TriangleLanes::DEGENERATE;
            for a in 0..3 {
                _mm256_store_ps(g.p0[a].as_mut_ptr(), p0[a]);
                _mm256_store_ps(g.e1[a].as_mut_ptr(), e1[a]);
                _mm256_store_ps(g.e2[a].as_mut_ptr(), e2[a]);
            }
            g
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
        let (hit, t, b1, b2) = intersect_lanes(g, org, dir, *limit);
        for l in 0..LANES {
            if hit[l] && best.is_none_or(|b| t[l] < b.t) {
                *best = Some(Hit {
                    t: t[l],
                    tri: first + l as u32,
                    b1: b1[l],
                    b2: b2[l],
                });
                *limit = t[l];
            }
        }
    }

    /// [`Self::leaf_any_hit`]'s test of the triangles held in lanes `g`.
    #[inline(always)]
    pub(crate) fn lanes_any_hit(g: &TriangleLanes, org: Vec3, dir: Vec3, t_max: f32) -> bool {
        let (hit, t, _, _) = intersect_lanes(g, org, dir, t_max);
        (0..LANES).any(|l| hit[l] & (t[l] < t_max))
    }
}
