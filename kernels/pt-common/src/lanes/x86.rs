//! Eight-lane operations with AVX2, for those that the compiler does not always find in the
//! lane loops (compares, masks, selects, min/max and the integer hash's operations, which it
//! splits into scalar code in some stages), and the BVH's test of two quantized boxes. Each is the loop's operation exactly: ordered
//! compares (false for NaN, as Rust's), `min`/`max` as compare-and-select, blends on the
//! mask's sign bit, wrapping integer arithmetic, shifts by the count modulo 32.

pub(super) use std::arch::x86_64::*;

/// Eight 4-byte lanes as a register (the caller checks that `N` is 8).
#[inline(always)]
pub(super) fn reg<T: Copy, const N: usize>(a: &[T; N]) -> __m256 {
    assert!(N == 8 && size_of::<T>() == 4);
    // SAFETY: AVX2 is enabled at compile time; the load reads the 32 bytes of `a`.
    unsafe { _mm256_loadu_ps(a.as_ptr().cast()) }
}

/// A register as eight 4-byte lanes.
#[inline(always)]
pub(super) fn out<T: Copy + Default, const N: usize>(v: __m256) -> [T; N] {
    assert!(N == 8 && size_of::<T>() == 4);
    let mut out = [T::default(); N];
    // SAFETY: AVX2 is enabled at compile time; the store writes the 32 bytes of `out`.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr().cast(), v) };
    out
}

/// [`reg`] for integer operations.
#[inline(always)]
pub(super) fn reg_i<T: Copy, const N: usize>(a: &[T; N]) -> __m256i {
    // SAFETY: AVX2 is enabled at compile time; a cast of register types.
    unsafe { _mm256_castps_si256(reg(a)) }
}

/// [`out`] for integer operations.
#[inline(always)]
pub(super) fn out_i<T: Copy + Default, const N: usize>(v: __m256i) -> [T; N] {
    // SAFETY: AVX2 is enabled at compile time; a cast of register types.
    out(unsafe { _mm256_castsi256_ps(v) })
}

/// `if mask { a } else { b }` per lane.
#[inline(always)]
pub(super) fn blend<T: Copy, const N: usize>(mask: &[u32; N], a: &[T; N], b: &[T; N]) -> __m256 {
    // SAFETY: AVX2 is enabled at compile time; register operations only.
    unsafe { _mm256_blendv_ps(reg(b), reg(a), reg(mask)) }
}

/// [`V::gather`] eight lanes wide with AVX2 (`N` is 8).
#[inline(always)]
pub(super) fn gather8<'p, const N: usize>(
    count: usize,
    point: impl Fn(usize) -> &'p [f32; 3],
) -> super::V<N> {
    assert!(N == 8 && count <= 8);
    // SAFETY: AVX2 is enabled at compile time (the cfg above). Every load reads the three
    // floats of one point (the masked-off fourth lane is not read); each store writes eight
    // floats into a lane array of eight (`N` is 8, asserted).
    unsafe {
        let xyz = _mm_setr_epi32(-1, -1, -1, 0);
        let mut p = [_mm_setzero_ps(); 8];
        for (l, p) in p.iter_mut().enumerate().take(count) {
            *p = _mm_maskload_ps(point(l).as_ptr(), xyz);
        }
        let transpose = |c: &[__m128]| {
            let (xy01, xy23) = (_mm_unpacklo_ps(c[0], c[1]), _mm_unpacklo_ps(c[2], c[3]));
            let (z01, z23) = (_mm_unpackhi_ps(c[0], c[1]), _mm_unpackhi_ps(c[2], c[3]));
            [
                _mm_movelh_ps(xy01, xy23),
                _mm_movehl_ps(xy23, xy01),
                _mm_movelh_ps(z01, z23),
            ]
        };
        let (lo, hi) = (transpose(&p[..4]), transpose(&p[4..]));
        let mut out = super::V::splat(glam::Vec3::ZERO);
        for (a, axis) in [&mut out.x, &mut out.y, &mut out.z].into_iter().enumerate() {
            _mm256_storeu_ps(axis.0.as_mut_ptr(), _mm256_set_m128(hi[a], lo[a]));
        }
        out
    }
}

/// [`super::quantized_box_pair`] with AVX2: one box per 128-bit half, its bounds in lanes
/// 0-2 and a zero in lane 3, which stands for the search's `t = 0` on the near side and is
/// replaced by `t_max` on the far side. The same multiplies, adds, compares and selects as
/// the one-box test, so the same answers for any `t_max` but NaN: only the order in which
/// the three axes' minima and maxima are taken differs, and for values that are never NaN
/// that changes at most the sign of a zero entry distance, which no comparison sees. (A NaN
/// `t_max` may open other boxes, but no triangle is hit within a NaN distance either way.)
#[inline(always)]
pub(super) fn quantized_box_pair(
    boxes: &[u8; 32],
    step: &[f32; 8],
    base: &[f32; 8],
    t_max: f32,
) -> (Option<f32>, Option<f32>) {
    // SAFETY: AVX2 is enabled at compile time; the loads read the 32 bytes of `boxes`,
    // `step` and `base`.
    unsafe {
        let raw = _mm256_loadu_si256(boxes.as_ptr().cast());
        let (step, base) = (
            _mm256_loadu_ps(step.as_ptr()),
            _mm256_loadu_ps(base.as_ptr()),
        );
        // Per half: u16 bounds 0-2 (the lower corner) or 3-5 (the upper) widened to u32
        // lanes 0-2, lane 3 zero (an index with its top bit set writes a zero byte).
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
            _mm256_add_ps(_mm256_mul_ps(q, step), base)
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
