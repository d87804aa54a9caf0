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
        F(zip(self.0, b.0, |a, b| if a > b { a } else { b }))
    }
    /// `self < b` per lane.
    #[inline(always)]
    pub fn lt(self, b: F<N>) -> M<N> {
        M::of(zip(self.0, b.0, |a, b| a < b))
    }
    /// `self <= b` per lane.
    #[inline(always)]
    pub fn le(self, b: F<N>) -> M<N> {
        M::of(zip(self.0, b.0, |a, b| a <= b))
    }
    /// `self > b` per lane.
    #[inline(always)]
    pub fn gt(self, b: F<N>) -> M<N> {
        M::of(zip(self.0, b.0, |a, b| a > b))
    }
    /// `self == b` per lane.
    #[inline(always)]
    pub fn eq(self, b: F<N>) -> M<N> {
        M::of(zip(self.0, b.0, |a, b| a == b))
    }
}

impl<const N: usize> M<N> {
    /// The mask of `b`.
    #[inline(always)]
    pub fn of(b: [bool; N]) -> M<N> {
        M(map(b, |b| if b { u32::MAX } else { 0 }))
    }
    /// Whether lane `l` holds.
    #[inline(always)]
    pub fn at(self, l: usize) -> bool {
        self.0[l] != 0
    }
    /// `if self { a } else { b }` per lane.
    #[inline(always)]
    pub fn select(self, a: F<N>, b: F<N>) -> F<N> {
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
        M(zip(self.0, b.0, |a, b| a & b))
    }
}

impl<const N: usize> BitOr for M<N> {
    type Output = M<N>;
    #[inline(always)]
    fn bitor(self, b: M<N>) -> M<N> {
        M(zip(self.0, b.0, |a, b| a | b))
    }
}

impl<const N: usize> Not for M<N> {
    type Output = M<N>;
    #[inline(always)]
    fn not(self) -> M<N> {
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
        U(zip(self.0, b.0, u32::wrapping_mul))
    }
    /// `u32::wrapping_add` per lane.
    #[inline(always)]
    pub fn wrapping_add(self, b: U<N>) -> U<N> {
        U(zip(self.0, b.0, u32::wrapping_add))
    }
    /// `a ^ b` per lane.
    #[inline(always)]
    pub fn xor(self, b: U<N>) -> U<N> {
        U(zip(self.0, b.0, |a, b| a ^ b))
    }
    /// `a >> b` per lane (`b` below 32).
    #[inline(always)]
    pub fn shift_right(self, b: U<N>) -> U<N> {
        U(zip(self.0, b.0, |a, b| a >> (b & 31)))
    }
    /// `self < b` per lane.
    #[inline(always)]
    pub fn lt(self, b: U<N>) -> M<N> {
        M::of(zip(self.0, b.0, |a, b| a < b))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Each lane of every vector operation is the scalar glam operation, bit for bit, on
    /// values that include zeros, infinities and NaN.
    #[test]
    fn every_lane_computes_what_glam_computes() {
        let specials = [0.0, -0.0, 1.0, -2.5, 1e-30, 3e38, f32::INFINITY, f32::NAN];
        let mut state = 7u32;
        let mut next = || {
            state = crate::rng::pcg(state);
            if state.is_multiple_of(5) {
                specials[(state >> 8) as usize % specials.len()]
            } else {
                (state >> 8) as f32 / 1e6 - 8.0
            }
        };
        let same = |a: f32, b: f32| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for _ in 0..200 {
            let a: [Vec3; LANES] = std::array::from_fn(|_| Vec3::new(next(), next(), next()));
            let b: [Vec3; LANES] = std::array::from_fn(|_| Vec3::new(next(), next(), next()));
            let (va, vb) = (V8::from_fn(|l| a[l]), V8::from_fn(|l| b[l]));
            let (dot, cross, norm, nz) = (
                va.dot(vb),
                va.cross(vb),
                va.normalize(),
                va.normalize_or_zero(),
            );
            let (max, zero, len) = (va.abs().max_element(), va.is_zero(), va.length());
            for l in 0..LANES {
                assert!(same(dot.0[l], a[l].dot(b[l])), "dot {:?} {:?}", a[l], b[l]);
                for k in 0..3 {
                    assert!(same(cross.at(l)[k], a[l].cross(b[l])[k]));
                    assert!(same(norm.at(l)[k], a[l].normalize()[k]));
                    assert!(same(nz.at(l)[k], a[l].normalize_or_zero()[k]));
                    assert!(same((va / dot).at(l)[k], (a[l] / dot.0[l])[k]));
                }
                let unit = a[l].normalize_or_zero();
                if unit != Vec3::ZERO {
                    let lanes = V8::from_fn(|_| unit).any_orthonormal_vector().at(l);
                    let one = V::<1>::splat(unit).any_orthonormal_vector().at(0);
                    for k in 0..3 {
                        assert!(same(lanes[k], unit.any_orthonormal_vector()[k]));
                        assert!(same(one[k], unit.any_orthonormal_vector()[k]));
                    }
                }
                assert!(same(max.0[l], a[l].abs().max_element()));
                assert!(same(va.x.max(vb.x).0[l], a[l].x.max(b[l].x)));
                assert!(same(len.0[l], a[l].length()));
                assert_eq!(zero.at(l), a[l] == Vec3::ZERO);
                assert_eq!(va.x.le(vb.y).at(l), a[l].x <= b[l].y);
            }
        }
    }
}
