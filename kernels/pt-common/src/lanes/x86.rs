//! Eight-lane operations with AVX2, for those that the compiler does not always find in the
//! lane loops (compares, masks, selects, min/max and the integer hash's operations, which it
//! splits into scalar code in some stages). Each is the loop's operation exactly: ordered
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
