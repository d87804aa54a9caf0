//! Stateless random numbers keyed by (pixel, sample, bounce, purpose, seed).
//!
//! Every random decision of a path is a pure function of where it is made, never of the
//! thread or the order in which work happens: that is what makes images bit-identical across
//! thread counts, cache sizes and scheduling orders. Only 32-bit integer operations are used,
//! so a WGSL kernel can compute the same numbers.

use crate::lanes::{F8, U8};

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
}

/// PCG-style 32-bit integer hash (Jarzynski and Olano, "Hash Functions for GPU Rendering").
#[inline]
pub fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// A uniform number in `[0, 1)` for the given key.
#[inline]
pub fn uniform(seed: u32, pixel: u32, sample: u32, bounce: u32, purpose: Purpose) -> f32 {
    let h = pcg(seed ^ pcg(pixel ^ pcg(sample ^ pcg(bounce.wrapping_mul(16) ^ purpose as u32))));
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// [`pcg`] per lane.
#[inline(always)]
pub fn pcg8(v: U8) -> U8 {
    let state = v
        .wrapping_mul(U8::splat(747_796_405))
        .wrapping_add(U8::splat(2_891_336_453));
    let shift = state.shift_right(U8::splat(28)).wrapping_add(U8::splat(4));
    let word = state
        .shift_right(shift)
        .xor(state)
        .wrapping_mul(U8::splat(277_803_737));
    word.shift_right(U8::splat(22)).xor(word)
}

/// [`uniform`] per lane.
#[inline(always)]
pub fn uniform8(seed: u32, pixel: U8, sample: U8, bounce: U8, purpose: Purpose) -> F8 {
    let key = bounce
        .wrapping_mul(U8::splat(16))
        .xor(U8::splat(purpose as u32));
    let h = pcg8(U8::splat(seed).xor(pcg8(pixel.xor(pcg8(sample.xor(pcg8(key)))))));
    h.shift_right(U8::splat(8)).to_f32() * (1.0 / 16_777_216.0)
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

    #[test]
    fn eight_lanes_draw_what_one_draws() {
        for i in 0..1000u32 {
            let key = |l: usize| {
                (
                    pcg(i * 8 + l as u32),
                    i.wrapping_mul(l as u32),
                    (i + l as u32) % 40,
                )
            };
            let lanes = uniform8(
                i ^ 5,
                U8::from_fn(|l| key(l).0),
                U8::from_fn(|l| key(l).1),
                U8::from_fn(|l| key(l).2),
                Purpose::LightV,
            );
            for l in 0..8 {
                let (p, s, b) = key(l);
                assert_eq!(
                    lanes.0[l].to_bits(),
                    uniform(i ^ 5, p, s, b, Purpose::LightV).to_bits()
                );
            }
        }
    }
}
