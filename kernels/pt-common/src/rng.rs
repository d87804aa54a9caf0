//! Stateless random numbers keyed by (pixel, sample, bounce, purpose, seed).
//!
//! Every random decision of a path is a pure function of where it is made, never of the
//! thread or the order in which work happens: that is what makes images bit-identical across
//! thread counts, cache sizes and scheduling orders. Only 32-bit integer operations are used,
//! so a WGSL kernel can compute the same numbers.

use crate::lanes::{F, U};

/// What a random number is for (one stream per purpose and bounce).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Purpose {
    /// Position in the pixel, x.
    PixelX = 0,
    /// Position in the pixel, y.
    PixelY = 1,
    /// Which light to sample.
    LightSelect = 2,
    /// Point on the light, first coordinate.
    LightU = 3,
    /// Point on the light, second coordinate.
    LightV = 4,
    /// Which BSDF lobe to sample.
    BsdfLobe = 5,
    /// BSDF direction, first coordinate.
    BsdfU = 6,
    /// BSDF direction, second coordinate.
    BsdfV = 7,
    /// Russian roulette.
    Roulette = 8,
    /// Point on the camera's lens, first coordinate.
    LensU = 9,
    /// Point on the camera's lens, second coordinate.
    LensV = 10,
}

/// PCG-style 32-bit integer hash (Jarzynski and Olano, "Hash Functions for GPU Rendering").
#[inline]
pub fn pcg(v: u32) -> u32 {
    pcg_lanes(U([v])).0[0]
}

/// A uniform number in `[0, 1)` for the given key.
#[inline]
pub fn uniform(seed: u32, pixel: u32, sample: u32, bounce: u32, purpose: Purpose) -> f32 {
    uniform_lanes(seed, U([pixel]), U([sample]), U([bounce]), purpose).0[0]
}

/// [`pcg`] per lane.
#[inline(always)]
pub fn pcg_lanes<const N: usize>(v: U<N>) -> U<N> {
    let state = v
        .wrapping_mul(U::splat(747_796_405))
        .wrapping_add(U::splat(2_891_336_453));
    let shift = state.shift_right(U::splat(28)).wrapping_add(U::splat(4));
    let word = state
        .shift_right(shift)
        .xor(state)
        .wrapping_mul(U::splat(277_803_737));
    word.shift_right(U::splat(22)).xor(word)
}

/// [`uniform`] per lane.
#[inline(always)]
pub fn uniform_lanes<const N: usize>(
    seed: u32,
    pixel: U<N>,
    sample: U<N>,
    bounce: U<N>,
    purpose: Purpose,
) -> F<N> {
    let key = bounce
        .wrapping_mul(U::splat(16))
        .xor(U::splat(purpose as u32));
    let h =
        pcg_lanes(U::splat(seed).xor(pcg_lanes(pixel.xor(pcg_lanes(sample.xor(pcg_lanes(key)))))));
    h.shift_right(U::splat(8)).to_f32() * (1.0 / 16_777_216.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_uniform_and_distinct() {
        let n = 100_000;
        let mut bins = [0u32; 10];
        let mut same = 0;
        for i in 0..n {
            let a = uniform(1, i, 3, 2, Purpose::BsdfU);
            let b = uniform(1, i, 3, 2, Purpose::BsdfV);
            assert!((0.0..1.0).contains(&a));
            bins[(a * 10.0) as usize] += 1;
            same += u32::from(a == b);
        }
        for b in bins {
            assert!((b as f64 - 10_000.0).abs() < 500.0, "{bins:?}");
        }
        assert!(same < 10);
        assert_ne!(
            uniform(1, 0, 0, 0, Purpose::PixelX),
            uniform(2, 0, 0, 0, Purpose::PixelX)
        );
    }

    /// The hash and the numbers in plain scalar code, one at a time, against every lane
    /// of eight.
    #[test]
    fn eight_lanes_draw_what_the_plain_formula_draws() {
        let plain_pcg = |v: u32| {
            let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
            let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
            (word >> 22) ^ word
        };
        let plain = |seed: u32, pixel: u32, sample: u32, bounce: u32, purpose: Purpose| {
            let key = bounce.wrapping_mul(16) ^ purpose as u32;
            let h = plain_pcg(seed ^ plain_pcg(pixel ^ plain_pcg(sample ^ plain_pcg(key))));
            (h >> 8) as f32 * (1.0 / 16_777_216.0)
        };
        for i in 0..1000u32 {
            assert_eq!(
                pcg(i.wrapping_mul(2_654_435_761)),
                plain_pcg(i.wrapping_mul(2_654_435_761))
            );
            let key = |l: usize| {
                (
                    pcg(i * 8 + l as u32),
                    i.wrapping_mul(l as u32),
                    (i + l as u32) % 40,
                )
            };
            let lanes = uniform_lanes(
                i ^ 5,
                crate::lanes::U8::from_fn(|l| key(l).0),
                crate::lanes::U8::from_fn(|l| key(l).1),
                crate::lanes::U8::from_fn(|l| key(l).2),
                Purpose::LightV,
            );
            for l in 0..8 {
                let (p, s, b) = key(l);
                let expected = plain(i ^ 5, p, s, b, Purpose::LightV).to_bits();
                assert_eq!(lanes.0[l].to_bits(), expected);
                assert_eq!(uniform(i ^ 5, p, s, b, Purpose::LightV).to_bits(), expected);
            }
        }
    }
}
