//! Lane vectors for stages written once for any number of items at a time: [`F`] (`f32`),
//! [`U`] (`u32`), [`M`] (a per-lane condition) and [`V`] ([`Vec3`]s, structure of arrays),
//! each `N` lanes wide. The kernels run eight lanes ([`F8`], [`U8`], [`M8`], [`V8`]: one AVX2
//! register of `f32`); the in-core baseline runs the same code one lane wide.
//!
//! Every operation is the scalar operation of its lane written as a loop over the lanes, so
//! the compiler turns it into one vector instruction (AVX2 where the build has it) and each
//! lane gets exactly the bits the scalar code gets. [`V`]'s methods repeat glam's `Vec3`
//! formulas term by term, in glam's order, for the same reason: a stage written on these
//! types computes, at any width, what the one-item version computes.
//!
//! This module is the path tracer's one place for SIMD: the stages and the searches are
//! written on these types and hold no intrinsics. Where the compiler does not find the vector
//! instruction in a loop (compares, masks and selects next to vector arithmetic, the integer
//! hash, the gather of points into lanes, the BVH's test of two boxes at once), the
//! eight-lane case uses AVX2 directly (`lanes/x86.rs`, with the same results), and every
//! other width and build uses the loop.

use glam::Vec3;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// Lanes of the kernels' vectors: one AVX2 register of `f32`.
pub const LANES: usize = 8;

/// `N` `f32`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct F<const N: usize>(pub [f32; N]);

/// `N` `u32`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct U<const N: usize>(pub [u32; N]);

/// A condition per lane: all bits set where it holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct M<const N: usize>(pub [u32; N]);

/// `N` vectors, one per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V<const N: usize> {
    /// The x components.
    pub x: F<N>,
    /// The y components.
    pub y: F<N>,
    /// The z components.
    pub z: F<N>,
}

/// Eight `f32`.
pub type F8 = F<LANES>;
/// Eight `u32`.
pub type U8 = U<LANES>;
/// Eight conditions.
pub type M8 = M<LANES>;
/// Eight vectors.
pub type V8 = V<LANES>;

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod x86;

/// Returns `$avx2` (an expression on `x86`'s registers) where the lanes are eight and the
/// build has AVX2; otherwise the function goes on to its lane loop.
macro_rules! on_avx2 {
    ($n:expr, $avx2:expr) => {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        if $n == 8 {
            #[allow(unused_unsafe)]
            // SAFETY: AVX2 is enabled at compile time (the cfg above); register operations
            // and the whole-array loads and stores of `x86`.
            return unsafe {
                #[allow(unused_imports)]
                use x86::*;
                $avx2
            };
        }
    };
}

// Plain index loops: `[T; N]::map` and `array::from_fn` are not always inlined, and a call
// per lane would undo the point of the lanes.
#[inline(always)]
fn map<T: Copy, R: Copy + Default, const N: usize>(a: [T; N], f: impl Fn(T) -> R) -> [R; N] {
    let mut out = [R::default(); N];
    for i in 0..N {
        out[i] = f(a[i]);
    }
    out
}

#[inline(always)]
fn zip<T: Copy, S: Copy, R: Copy + Default, const N: usize>(
    a: [T; N],
    b: [S; N],
    f: impl Fn(T, S) -> R,
) -> [R; N] {
    let mut out = [R::default(); N];
    for i in 0..N {
        out[i] = f(a[i], b[i]);
    }
    out
}

/// A condition as a lane mask, all bits set where it holds: the sign extension that a
/// vector compare produces, so that compares and masks stay in vector registers.
#[inline(always)]
fn mask(b: bool) -> u32 {
    (b as u32).wrapping_neg()
}

#[inline(always)]
fn lanes<T: Copy + Default, const N: usize>(mut f: impl FnMut(usize) -> T) -> [T; N] {
    let mut out = [T::default(); N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

impl<const N: usize> F<N> {
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: f32) -> F<N> {
        F([v; N])
    }
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> f32) -> F<N> {
        F(lanes(f))
    }
    /// `f32::sqrt` per lane.
    #[inline(always)]
    pub fn sqrt(self) -> F<N> {
        F(map(self.0, f32::sqrt))
    }
    /// `f32::max` per lane.
    #[inline(always)]
    pub fn max(self, b: F<N>) -> F<N> {
        F(zip(self.0, b.0, f32::max))
    }
    /// `f32::abs` per lane.
    #[inline(always)]
    pub fn abs(self) -> F<N> {
        F(map(self.0, f32::abs))
    }
    /// `if a > b { a } else { b }` per lane (glam's `max_element` step).
    #[inline(always)]
    pub fn greater_of(self, b: F<N>) -> F<N> {
        on_avx2!(
            N,
            F(x86::out(_mm256_max_ps(x86::reg(&self.0), x86::reg(&b.0))))
        );
        F(zip(self.0, b.0, |a, b| if a > b { a } else { b }))
    }
    /// `if a < b { a } else { b }` per lane.
    #[inline(always)]
    pub fn lesser_of(self, b: F<N>) -> F<N> {
        on_avx2!(
            N,
            F(x86::out(_mm256_min_ps(x86::reg(&self.0), x86::reg(&b.0))))
        );
        F(zip(self.0, b.0, |a, b| if a < b { a } else { b }))
    }
    /// `self < b` per lane.
    #[inline(always)]
    pub fn lt(self, b: F<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_cmp_ps::<_CMP_LT_OQ>(
                x86::reg(&self.0),
                x86::reg(&b.0)
            )))
        );
        M(zip(self.0, b.0, |a, b| mask(a < b)))
    }
    /// `self <= b` per lane.
    #[inline(always)]
    pub fn le(self, b: F<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_cmp_ps::<_CMP_LE_OQ>(
                x86::reg(&self.0),
                x86::reg(&b.0)
            )))
        );
        M(zip(self.0, b.0, |a, b| mask(a <= b)))
    }
    /// `self > b` per lane.
    #[inline(always)]
    pub fn gt(self, b: F<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_cmp_ps::<_CMP_GT_OQ>(
                x86::reg(&self.0),
                x86::reg(&b.0)
            )))
        );
        M(zip(self.0, b.0, |a, b| mask(a > b)))
    }
    /// `self >= b` per lane.
    #[inline(always)]
    pub fn ge(self, b: F<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_cmp_ps::<_CMP_GE_OQ>(
                x86::reg(&self.0),
                x86::reg(&b.0)
            )))
        );
        M(zip(self.0, b.0, |a, b| mask(a >= b)))
    }
    /// `self * b + c` per lane, fused where the build has FMA (one rounding), else two
    /// operations: the one multiply-add of the searches that choose by build.
    #[inline(always)]
    pub fn madd(self, b: F<N>, c: F<N>) -> F<N> {
        F(lanes(|i| {
            #[cfg(target_feature = "fma")]
            {
                self.0[i].mul_add(b.0[i], c.0[i])
            }
            #[cfg(not(target_feature = "fma"))]
            {
                self.0[i] * b.0[i] + c.0[i]
            }
        }))
    }
    /// `self == b` per lane.
    #[inline(always)]
    pub fn eq(self, b: F<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_cmp_ps::<_CMP_EQ_OQ>(
                x86::reg(&self.0),
                x86::reg(&b.0)
            )))
        );
        M(zip(self.0, b.0, |a, b| mask(a == b)))
    }
}

impl<const N: usize> M<N> {
    /// The mask of `b`.
    #[inline(always)]
    pub fn of(b: [bool; N]) -> M<N> {
        M(map(b, mask))
    }
    /// Whether lane `l` holds.
    #[inline(always)]
    pub fn at(self, l: usize) -> bool {
        self.0[l] != 0
    }
    /// Lane `l`'s condition as bit `l` (the lanes past 32 are dropped).
    #[inline(always)]
    pub fn bits(self) -> u32 {
        on_avx2!(N, _mm256_movemask_ps(x86::reg(&self.0)) as u32);
        let mut bits = 0;
        for i in 0..N.min(32) {
            bits |= (self.0[i] >> 31) << i;
        }
        bits
    }
    /// Whether any lane holds.
    #[inline(always)]
    pub fn any(self) -> bool {
        if N <= 32 {
            return self.bits() != 0;
        }
        self.0.iter().fold(0, |m, &a| m | a) != 0
    }
    /// Whether every lane holds.
    #[inline(always)]
    pub fn all(self) -> bool {
        if N < 32 {
            return self.bits() == (1 << N) - 1;
        }
        self.0.iter().fold(u32::MAX, |m, &a| m & a) != 0
    }
    /// [`M::select`] for conditions.
    #[inline(always)]
    pub fn select_mask(self, a: M<N>, b: M<N>) -> M<N> {
        (self & a) | (!self & b)
    }
    /// [`M::select`] for `u32`.
    #[inline(always)]
    pub fn select_u(self, a: U<N>, b: U<N>) -> U<N> {
        on_avx2!(N, U(x86::out(x86::blend(&self.0, &a.0, &b.0))));
        U(lanes(|i| if self.0[i] != 0 { a.0[i] } else { b.0[i] }))
    }
    /// `if self { a } else { b }` per lane.
    #[inline(always)]
    pub fn select(self, a: F<N>, b: F<N>) -> F<N> {
        on_avx2!(N, F(x86::out(x86::blend(&self.0, &a.0, &b.0))));
        F(lanes(|i| if self.0[i] != 0 { a.0[i] } else { b.0[i] }))
    }
    /// [`M::select`] for vectors.
    #[inline(always)]
    pub fn select3(self, a: V<N>, b: V<N>) -> V<N> {
        V {
            x: self.select(a.x, b.x),
            y: self.select(a.y, b.y),
            z: self.select(a.z, b.z),
        }
    }
}

impl<const N: usize> BitAnd for M<N> {
    type Output = M<N>;
    #[inline(always)]
    fn bitand(self, b: M<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_and_ps(x86::reg(&self.0), x86::reg(&b.0))))
        );
        M(zip(self.0, b.0, |a, b| a & b))
    }
}

impl<const N: usize> BitOr for M<N> {
    type Output = M<N>;
    #[inline(always)]
    fn bitor(self, b: M<N>) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_or_ps(x86::reg(&self.0), x86::reg(&b.0))))
        );
        M(zip(self.0, b.0, |a, b| a | b))
    }
}

impl<const N: usize> Not for M<N> {
    type Output = M<N>;
    #[inline(always)]
    fn not(self) -> M<N> {
        on_avx2!(
            N,
            M(x86::out(_mm256_xor_ps(
                x86::reg(&self.0),
                x86::reg(&[u32::MAX; 8])
            )))
        );
        M(map(self.0, |a| !a))
    }
}

macro_rules! f8_binary {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const N: usize> $trait for F<N> {
            type Output = F<N>;
            #[inline(always)]
            fn $method(self, b: F<N>) -> F<N> {
                F(zip(self.0, b.0, |a, b| a $op b))
            }
        }
        impl<const N: usize> $trait<f32> for F<N> {
            type Output = F<N>;
            #[inline(always)]
            fn $method(self, b: f32) -> F<N> {
                F(map(self.0, |a| a $op b))
            }
        }
        impl<const N: usize> $trait<F<N>> for f32 {
            type Output = F<N>;
            #[inline(always)]
            fn $method(self, b: F<N>) -> F<N> {
                F(map(b.0, |b| self $op b))
            }
        }
    };
}
f8_binary!(Add, add, +);
f8_binary!(Sub, sub, -);
f8_binary!(Mul, mul, *);
f8_binary!(Div, div, /);

impl<const N: usize> Neg for F<N> {
    type Output = F<N>;
    #[inline(always)]
    fn neg(self) -> F<N> {
        F(map(self.0, |a| -a))
    }
}

impl<const N: usize> U<N> {
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: u32) -> U<N> {
        U([v; N])
    }
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> u32) -> U<N> {
        U(lanes(f))
    }
    /// `u32::wrapping_mul` per lane.
    #[inline(always)]
    pub fn wrapping_mul(self, b: U<N>) -> U<N> {
        on_avx2!(
            N,
            U(x86::out_i(_mm256_mullo_epi32(
                x86::reg_i(&self.0),
                x86::reg_i(&b.0)
            )))
        );
        U(zip(self.0, b.0, u32::wrapping_mul))
    }
    /// `u32::wrapping_add` per lane.
    #[inline(always)]
    pub fn wrapping_add(self, b: U<N>) -> U<N> {
        on_avx2!(
            N,
            U(x86::out_i(_mm256_add_epi32(
                x86::reg_i(&self.0),
                x86::reg_i(&b.0)
            )))
        );
        U(zip(self.0, b.0, u32::wrapping_add))
    }
    /// `a ^ b` per lane.
    #[inline(always)]
    pub fn xor(self, b: U<N>) -> U<N> {
        on_avx2!(
            N,
            U(x86::out_i(_mm256_xor_si256(
                x86::reg_i(&self.0),
                x86::reg_i(&b.0)
            )))
        );
        U(zip(self.0, b.0, |a, b| a ^ b))
    }
    /// `a >> b` per lane (`b` below 32).
    #[inline(always)]
    pub fn shift_right(self, b: U<N>) -> U<N> {
        on_avx2!(
            N,
            U(x86::out_i(_mm256_srlv_epi32(
                x86::reg_i(&self.0),
                _mm256_and_si256(x86::reg_i(&b.0), _mm256_set1_epi32(31)),
            )))
        );
        U(zip(self.0, b.0, |a, b| a >> (b & 31)))
    }
    /// `self < b` per lane.
    #[inline(always)]
    pub fn lt(self, b: U<N>) -> M<N> {
        M(zip(self.0, b.0, |a, b| mask(a < b)))
    }
    /// `a as f32` per lane.
    #[inline(always)]
    pub fn to_f32(self) -> F<N> {
        F(map(self.0, |a| a as f32))
    }
}

impl<const N: usize> V<N> {
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> Vec3) -> V<N> {
        let v: [Vec3; N] = lanes(f);
        V {
            x: F(map(v, |v| v.x)),
            y: F(map(v, |v| v.y)),
            z: F(map(v, |v| v.z)),
        }
    }
    /// The first `count` lanes `point(l)`, the others zero: a gather of `[x, y, z]` points
    /// (vertices, corners) into lanes.
    ///
    /// Eight lanes wide with AVX2, each point is loaded whole and four at a time are
    /// transposed in registers, so the lanes are written by full-width stores that the
    /// search reads back at once (lane-by-lane stores would stall that read until they
    /// retire). The same numbers either way: loads and shuffles only.
    #[inline(always)]
    pub fn gather<'p>(count: usize, point: impl Fn(usize) -> &'p [f32; 3]) -> V<N> {
        assert!(count <= N, "at most {N} points in {N} lanes");
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        if N == 8 {
            return x86::gather8(count, point);
        }
        let mut out = V::splat(Vec3::ZERO);
        for l in 0..count {
            let p = point(l);
            (out.x.0[l], out.y.0[l], out.z.0[l]) = (p[0], p[1], p[2]);
        }
        out
    }
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: Vec3) -> V<N> {
        V {
            x: F::splat(v.x),
            y: F::splat(v.y),
            z: F::splat(v.z),
        }
    }
    /// Lane `l`.
    #[inline(always)]
    pub fn at(&self, l: usize) -> Vec3 {
        Vec3::new(self.x.0[l], self.y.0[l], self.z.0[l])
    }
    /// `Vec3::dot` per lane.
    #[inline(always)]
    pub fn dot(self, b: V<N>) -> F<N> {
        (self.x * b.x) + (self.y * b.y) + (self.z * b.z)
    }
    /// `Vec3::cross` per lane.
    #[inline(always)]
    pub fn cross(self, b: V<N>) -> V<N> {
        V {
            x: self.y * b.z - b.y * self.z,
            y: self.z * b.x - b.z * self.x,
            z: self.x * b.y - b.x * self.y,
        }
    }
    /// `Vec3::length_squared` per lane.
    #[inline(always)]
    pub fn length_squared(self) -> F<N> {
        self.dot(self)
    }
    /// `Vec3::length` per lane.
    #[inline(always)]
    pub fn length(self) -> F<N> {
        self.dot(self).sqrt()
    }
    /// `Vec3::normalize` per lane.
    #[inline(always)]
    pub fn normalize(self) -> V<N> {
        self * (1.0 / self.length())
    }
    /// `Vec3::normalize_or_zero` per lane.
    #[inline(always)]
    pub fn normalize_or_zero(self) -> V<N> {
        let rcp = 1.0 / self.length();
        // glam's `is_finite() && > 0.0`, written so that the compiler keeps it in lanes: it
        // turns the plain tests into a scalar class check per lane. `r - r` is 0 just when
        // `r` is finite (NaN for infinities and NaN).
        let zero = F::splat(0.0);
        #[allow(clippy::eq_op)] // the point: NaN for infinities
        let ok = (rcp - rcp).eq(zero) & rcp.gt(zero);
        ok.select3(self * rcp, V::splat(Vec3::ZERO))
    }
    /// `Vec3::abs` per lane.
    #[inline(always)]
    pub fn abs(self) -> V<N> {
        V {
            x: self.x.abs(),
            y: self.y.abs(),
            z: self.z.abs(),
        }
    }
    /// `Vec3::max_element` per lane.
    #[inline(always)]
    pub fn max_element(self) -> F<N> {
        self.x.greater_of(self.y).greater_of(self.z)
    }
    /// `Vec3::any_orthonormal_vector` per lane (Duff et al., with `f32::signum`).
    #[inline(always)]
    pub fn any_orthonormal_vector(self) -> V<N> {
        let sign = F(map(self.z.0, f32::signum));
        let a = -1.0 / (sign + self.z);
        let b = self.x * self.y * a;
        V {
            x: b,
            y: sign + self.y * self.y * a,
            z: -self.y,
        }
    }
    /// `self == Vec3::ZERO` per lane.
    #[inline(always)]
    pub fn is_zero(self) -> M<N> {
        let zero = F::splat(0.0);
        self.x.eq(zero) & self.y.eq(zero) & self.z.eq(zero)
    }
}

impl<const N: usize> Add for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn add(self, b: V<N>) -> V<N> {
        V {
            x: self.x + b.x,
            y: self.y + b.y,
            z: self.z + b.z,
        }
    }
}

impl<const N: usize> Sub for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn sub(self, b: V<N>) -> V<N> {
        V {
            x: self.x - b.x,
            y: self.y - b.y,
            z: self.z - b.z,
        }
    }
}

impl<const N: usize> Mul for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn mul(self, b: V<N>) -> V<N> {
        V {
            x: self.x * b.x,
            y: self.y * b.y,
            z: self.z * b.z,
        }
    }
}

impl<const N: usize> Mul<F<N>> for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn mul(self, b: F<N>) -> V<N> {
        V {
            x: self.x * b,
            y: self.y * b,
            z: self.z * b,
        }
    }
}

impl<const N: usize> Div<F<N>> for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn div(self, b: F<N>) -> V<N> {
        V {
            x: self.x / b,
            y: self.y / b,
            z: self.z / b,
        }
    }
}

impl<const N: usize> Neg for V<N> {
    type Output = V<N>;
    #[inline(always)]
    fn neg(self) -> V<N> {
        V {
            x: -self.x,
            y: -self.y,
            z: -self.z,
        }
    }
}

/// The entry distances of a ray into two boxes at once, where the build has AVX2: `boxes`
/// holds each box as six `u16` bounds (lower corner, then upper) and four bytes the test
/// skips; bound `q` on an axis is met at `q * step + base` (`step` and `base` as
/// `[x, y, z, 0]` twice). `None` where the build lacks AVX2: the caller tests the boxes one at
/// a time, which gives the same answers. The traversal's hottest test; the compiler does
/// not find this shuffle-and-reduce in the one-box loop.
#[inline(always)]
#[allow(unused_variables)]
pub(crate) fn quantized_box_pair(
    boxes: &[u8; 32],
    step: &[f32; 8],
    base: &[f32; 8],
    t_max: f32,
) -> Option<(Option<f32>, Option<f32>)> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    return Some(x86::quantized_box_pair(boxes, step, base, t_max));
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    None
}

#[cfg(test)]
mod tests;
