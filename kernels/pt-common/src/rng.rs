//! Stateless random numbers keyed by (pixel, sample, bounce, purpose, seed).
//!
//! Every random decision of a path is a pure function of where it is made, never of the
//! thread or the order in which work happens: that is what makes images bit-identical across
//! thread counts, cache sizes and scheduling orders. Only 32-bit integer operations are used,
//! so a WGSL kernel can compute the same numbers.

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
}
