//! Eight-lane vectors for stages that handle eight items at once: [`F8`] (`f32`), [`U8`]
//! (`u32`), [`M8`] (a per-lane condition) and [`V8`] (eight [`Vec3`]s, structure of arrays).
//!
//! Every operation is the scalar operation of its lane written as a loop over the lanes, so
//! the compiler turns it into one vector instruction (AVX2 where the build has it) and each
//! lane gets exactly the bits the scalar code gets. [`V8`]'s methods repeat glam's `Vec3`
//! formulas term by term, in glam's order, for the same reason: a stage written on these
//! types computes what the one-item version computes, lane by lane.

use glam::Vec3;
use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// Lanes in every vector here: one AVX2 register of `f32`.
pub const LANES: usize = 8;

/// Eight `f32`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct F8(pub [f32; LANES]);

/// Eight `u32`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct U8(pub [u32; LANES]);

/// A condition per lane: all bits set where it holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct M8(pub [u32; LANES]);

/// Eight vectors, one per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V8 {
    /// The x components.
    pub x: F8,
    /// The y components.
    pub y: F8,
    /// The z components.
    pub z: F8,
}

// Plain index loops: `[T; N]::map` and `array::from_fn` are not always inlined, and a call
// per lane would undo the point of the lanes.
#[inline(always)]
fn map<T: Copy, U: Copy + Default>(a: [T; LANES], f: impl Fn(T) -> U) -> [U; LANES] {
    let mut out = [U::default(); LANES];
    for i in 0..LANES {
        out[i] = f(a[i]);
    }
    out
}

#[inline(always)]
fn zip<T: Copy, U: Copy, R: Copy + Default>(
    a: [T; LANES],
    b: [U; LANES],
    f: impl Fn(T, U) -> R,
) -> [R; LANES] {
    let mut out = [R::default(); LANES];
    for i in 0..LANES {
        out[i] = f(a[i], b[i]);
    }
    out
}

#[inline(always)]
fn lanes<T: Copy + Default>(mut f: impl FnMut(usize) -> T) -> [T; LANES] {
    let mut out = [T::default(); LANES];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

impl F8 {
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: f32) -> F8 {
        F8([v; LANES])
    }
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> f32) -> F8 {
        F8(lanes(f))
    }
    /// `f32::sqrt` per lane.
    #[inline(always)]
    pub fn sqrt(self) -> F8 {
        F8(map(self.0, f32::sqrt))
    }
    /// `f32::max` per lane.
    #[inline(always)]
    pub fn max(self, b: F8) -> F8 {
        F8(zip(self.0, b.0, f32::max))
    }
    /// `f32::abs` per lane.
    #[inline(always)]
    pub fn abs(self) -> F8 {
        F8(map(self.0, f32::abs))
    }
    /// `if a > b { a } else { b }` per lane (glam's `max_element` step).
    #[inline(always)]
    pub fn greater_of(self, b: F8) -> F8 {
        F8(zip(self.0, b.0, |a, b| if a > b { a } else { b }))
    }
    /// `self < b` per lane.
    #[inline(always)]
    pub fn lt(self, b: F8) -> M8 {
        M8::of(zip(self.0, b.0, |a, b| a < b))
    }
    /// `self <= b` per lane.
    #[inline(always)]
    pub fn le(self, b: F8) -> M8 {
        M8::of(zip(self.0, b.0, |a, b| a <= b))
    }
    /// `self > b` per lane.
    #[inline(always)]
    pub fn gt(self, b: F8) -> M8 {
        M8::of(zip(self.0, b.0, |a, b| a > b))
    }
    /// `self == b` per lane.
    #[inline(always)]
    pub fn eq(self, b: F8) -> M8 {
        M8::of(zip(self.0, b.0, |a, b| a == b))
    }
}

impl M8 {
    /// The mask of `b`.
    #[inline(always)]
    pub fn of(b: [bool; LANES]) -> M8 {
        M8(map(b, |b| if b { u32::MAX } else { 0 }))
    }
    /// Whether lane `l` holds.
    #[inline(always)]
    pub fn at(self, l: usize) -> bool {
        self.0[l] != 0
    }
    /// `if self { a } else { b }` per lane.
    #[inline(always)]
    pub fn select(self, a: F8, b: F8) -> F8 {
        F8(lanes(|i| if self.0[i] != 0 { a.0[i] } else { b.0[i] }))
    }
    /// [`M8::select`] for vectors.
    #[inline(always)]
    pub fn select3(self, a: V8, b: V8) -> V8 {
        V8 {
            x: self.select(a.x, b.x),
            y: self.select(a.y, b.y),
            z: self.select(a.z, b.z),
        }
    }
}

impl BitAnd for M8 {
    type Output = M8;
    #[inline(always)]
    fn bitand(self, b: M8) -> M8 {
        M8(zip(self.0, b.0, |a, b| a & b))
    }
}

impl BitOr for M8 {
    type Output = M8;
    #[inline(always)]
    fn bitor(self, b: M8) -> M8 {
        M8(zip(self.0, b.0, |a, b| a | b))
    }
}

impl Not for M8 {
    type Output = M8;
    #[inline(always)]
    fn not(self) -> M8 {
        M8(map(self.0, |a| !a))
    }
}

macro_rules! f8_binary {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for F8 {
            type Output = F8;
            #[inline(always)]
            fn $method(self, b: F8) -> F8 {
                F8(zip(self.0, b.0, |a, b| a $op b))
            }
        }
        impl $trait<f32> for F8 {
            type Output = F8;
            #[inline(always)]
            fn $method(self, b: f32) -> F8 {
                F8(map(self.0, |a| a $op b))
            }
        }
        impl $trait<F8> for f32 {
            type Output = F8;
            #[inline(always)]
            fn $method(self, b: F8) -> F8 {
                F8(map(b.0, |b| self $op b))
            }
        }
    };
}
f8_binary!(Add, add, +);
f8_binary!(Sub, sub, -);
f8_binary!(Mul, mul, *);
f8_binary!(Div, div, /);

impl Neg for F8 {
    type Output = F8;
    #[inline(always)]
    fn neg(self) -> F8 {
        F8(map(self.0, |a| -a))
    }
}

impl U8 {
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: u32) -> U8 {
        U8([v; LANES])
    }
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> u32) -> U8 {
        U8(lanes(f))
    }
    /// `u32::wrapping_mul` per lane.
    #[inline(always)]
    pub fn wrapping_mul(self, b: U8) -> U8 {
        U8(zip(self.0, b.0, u32::wrapping_mul))
    }
    /// `u32::wrapping_add` per lane.
    #[inline(always)]
    pub fn wrapping_add(self, b: U8) -> U8 {
        U8(zip(self.0, b.0, u32::wrapping_add))
    }
    /// `a ^ b` per lane.
    #[inline(always)]
    pub fn xor(self, b: U8) -> U8 {
        U8(zip(self.0, b.0, |a, b| a ^ b))
    }
    /// `a >> b` per lane (`b` below 32).
    #[inline(always)]
    pub fn shift_right(self, b: U8) -> U8 {
        U8(zip(self.0, b.0, |a, b| a >> (b & 31)))
    }
    /// `a as f32` per lane.
    #[inline(always)]
    pub fn to_f32(self) -> F8 {
        F8(map(self.0, |a| a as f32))
    }
}

impl V8 {
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> Vec3) -> V8 {
        let v: [Vec3; LANES] = lanes(f);
        V8 {
            x: F8(map(v, |v| v.x)),
            y: F8(map(v, |v| v.y)),
            z: F8(map(v, |v| v.z)),
        }
    }
    /// Every lane `v`.
    #[inline(always)]
    pub fn splat(v: Vec3) -> V8 {
        V8 {
            x: F8::splat(v.x),
            y: F8::splat(v.y),
            z: F8::splat(v.z),
        }
    }
    /// Lane `l`.
    #[inline(always)]
    pub fn at(&self, l: usize) -> Vec3 {
        Vec3::new(self.x.0[l], self.y.0[l], self.z.0[l])
    }
    /// `Vec3::dot` per lane.
    #[inline(always)]
    pub fn dot(self, b: V8) -> F8 {
        (self.x * b.x) + (self.y * b.y) + (self.z * b.z)
    }
    /// `Vec3::cross` per lane.
    #[inline(always)]
    pub fn cross(self, b: V8) -> V8 {
        V8 {
            x: self.y * b.z - b.y * self.z,
            y: self.z * b.x - b.z * self.x,
            z: self.x * b.y - b.x * self.y,
        }
    }
    /// `Vec3::length_squared` per lane.
    #[inline(always)]
    pub fn length_squared(self) -> F8 {
        self.dot(self)
    }
    /// `Vec3::length` per lane.
    #[inline(always)]
    pub fn length(self) -> F8 {
        self.dot(self).sqrt()
    }
    /// `Vec3::normalize` per lane.
    #[inline(always)]
    pub fn normalize(self) -> V8 {
        self * (1.0 / self.length())
    }
    /// `Vec3::normalize_or_zero` per lane.
    #[inline(always)]
    pub fn normalize_or_zero(self) -> V8 {
        let rcp = 1.0 / self.length();
        // glam's `is_finite() && > 0.0`, written so that the compiler keeps it in lanes: it
        // turns the plain tests into a scalar class check per lane. `r - r` is 0 just when
        // `r` is finite (NaN for infinities and NaN).
        let zero = F8::splat(0.0);
        #[allow(clippy::eq_op)] // the point: NaN for infinities
        let ok = (rcp - rcp).eq(zero) & rcp.gt(zero);
        ok.select3(self * rcp, V8::splat(Vec3::ZERO))
    }
    /// `Vec3::abs` per lane.
    #[inline(always)]
    pub fn abs(self) -> V8 {
        V8 {
            x: self.x.abs(),
            y: self.y.abs(),
            z: self.z.abs(),
        }
    }
    /// `Vec3::max_element` per lane.
    #[inline(always)]
    pub fn max_element(self) -> F8 {
        self.x.greater_of(self.y).greater_of(self.z)
    }
    /// `self == Vec3::ZERO` per lane.
    #[inline(always)]
    pub fn is_zero(self) -> M8 {
        let zero = F8::splat(0.0);
        self.x.eq(zero) & self.y.eq(zero) & self.z.eq(zero)
    }
}

impl Add for V8 {
    type Output = V8;
    #[inline(always)]
    fn add(self, b: V8) -> V8 {
        V8 {
            x: self.x + b.x,
            y: self.y + b.y,
            z: self.z + b.z,
        }
    }
}

impl Sub for V8 {
    type Output = V8;
    #[inline(always)]
    fn sub(self, b: V8) -> V8 {
        V8 {
            x: self.x - b.x,
            y: self.y - b.y,
            z: self.z - b.z,
        }
    }
}

impl Mul for V8 {
    type Output = V8;
    #[inline(always)]
    fn mul(self, b: V8) -> V8 {
        V8 {
            x: self.x * b.x,
            y: self.y * b.y,
            z: self.z * b.z,
        }
    }
}

impl Mul<F8> for V8 {
    type Output = V8;
    #[inline(always)]
    fn mul(self, b: F8) -> V8 {
        V8 {
            x: self.x * b,
            y: self.y * b,
            z: self.z * b,
        }
    }
}

impl Div<F8> for V8 {
    type Output = V8;
    #[inline(always)]
    fn div(self, b: F8) -> V8 {
        V8 {
            x: self.x / b,
            y: self.y / b,
            z: self.z / b,
        }
    }
}

impl Neg for V8 {
    type Output = V8;
    #[inline(always)]
    fn neg(self) -> V8 {
        V8 {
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
                assert!(same(max.0[l], a[l].abs().max_element()));
                assert!(same(va.x.max(vb.x).0[l], a[l].x.max(b[l].x)));
                assert!(same(len.0[l], a[l].length()));
                assert_eq!(zero.at(l), a[l] == Vec3::ZERO);
                assert_eq!(va.x.le(vb.y).at(l), a[l].x <= b[l].y);
            }
        }
    }
}
