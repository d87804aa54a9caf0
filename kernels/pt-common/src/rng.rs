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

/// How the numbers of a pixel's samples are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SamplerKind {
    /// Owen-scrambled Sobol points (Burley 2020, "Practical Hash-based Owen Scrambling"):
    /// each pair of numbers a bounce uses (the pixel position, the point on the lens, on a
    /// light, the BSDF direction) is a 2D Sobol point of the sample's index, shuffled and
    /// scrambled by a hash of the pixel, the bounce and the pair, so any prefix of a
    /// power of two of a pixel's samples is stratified in each pair.
    #[default]
    Sobol,
    /// Independent uniform numbers: a hash of the whole key.
    Independent,
}

/// The sampler: its kind and seed. The numbers depend on the seed, the pixel, the sample's
/// index, the bounce and the purpose only, never on a thread or an order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sampler {
    /// The seed.
    pub seed: u32,
    /// The kind.
    pub kind: SamplerKind,
}

impl Sampler {
    /// The independent sampler of `seed`.
    pub fn independent(seed: u32) -> Sampler {
        Sampler {
            seed,
            kind: SamplerKind::Independent,
        }
    }
}

impl Purpose {
    /// The pair of numbers the purpose draws from and its coordinate in it: the pairs are
    /// the 2D sample sets Sobol points stratify together.
    #[inline(always)]
    pub fn pair(self) -> (u32, u32) {
        match self {
            Purpose::PixelX => (0, 0),
            Purpose::PixelY => (0, 1),
            Purpose::LightSelect => (1, 0),
            Purpose::LightU => (2, 0),
            Purpose::LightV => (2, 1),
            Purpose::BsdfLobe => (3, 0),
            Purpose::BsdfU => (4, 0),
            Purpose::BsdfV => (4, 1),
            Purpose::Roulette => (5, 0),
            Purpose::LensU => (6, 0),
            Purpose::LensV => (6, 1),
        }
    }
}

/// A uniform number in `[0, 1)` for the given key.
#[inline]
pub fn uniform(sampler: Sampler, pixel: u32, sample: u32, bounce: u32, purpose: Purpose) -> f32 {
    uniform_lanes(sampler, U([pixel]), U([sample]), U([bounce]), purpose).0[0]
}

/// Laine and Karras's hash that permutes the bits of `x` as a nested uniform scramble of its
/// bit-reversed value does, with Burley's constants.
#[inline(always)]
fn laine_karras(mut x: u32, seed: u32) -> u32 {
    x = x.wrapping_add(seed);
    x ^= x.wrapping_mul(0x6c50_b47c);
    x ^= x.wrapping_mul(0xb82f_1e52);
    x ^= x.wrapping_mul(0xc7af_e638);
    x ^= x.wrapping_mul(0x8d22_f6e6);
    x
}

/// Owen's nested uniform scramble of the 32-bit fraction `x`.
#[inline(always)]
fn owen_scramble(x: u32, seed: u32) -> u32 {
    laine_karras(x.reverse_bits(), seed).reverse_bits()
}

/// The second dimension of the Sobol sequence at `index` (the first is its bit reversal).
///
/// Its generator matrix is Pascal's triangle mod 2: bit `31 - j` of the result is the parity
/// of the index's bits `k` with `C(k, j)` odd, which by Lucas's theorem are those whose
/// position `k` holds every bit of `j`. Five shifted XORs sum each bit over those supersets
/// (branch-free, where the direction-number loop is not), and a bit reversal puts bit `j` at
/// `31 - j`.
#[inline(always)]
fn sobol_second(index: u32) -> u32 {
    let mut x = index;
    x ^= (x >> 1) & 0x5555_5555;
    x ^= (x >> 2) & 0x3333_3333;
    x ^= (x >> 4) & 0x0f0f_0f0f;
    x ^= (x >> 8) & 0x00ff_00ff;
    x ^= (x >> 16) & 0x0000_ffff;
    x.reverse_bits()
}

/// Burley's `hash_combine`: the scrambling seed of coordinate `coordinate` of set `seed`.
#[inline(always)]
fn coordinate_seed(seed: u32, coordinate: u32) -> u32 {
    seed ^ (coordinate
        .wrapping_add(0x9e37_79b9)
        .wrapping_add(seed << 6)
        .wrapping_add(seed >> 2))
}

/// Coordinate `coordinate` of the Owen-scrambled Sobol point of sample `index` in the
/// sample set `seed` names, as a 32-bit fraction.
#[inline(always)]
pub fn sobol_owen(index: u32, seed: u32, coordinate: u32) -> u32 {
    // Each set shuffles the samples' order, so sets are not correlated with each other.
    let shuffled = owen_scramble(index, seed);
    let x = if coordinate == 0 {
        shuffled.reverse_bits()
    } else {
        sobol_second(shuffled)
    };
    owen_scramble(x, coordinate_seed(seed, coordinate))
}

/// Both coordinates of the point [`sobol_owen`] gives, shuffling the index once.
#[inline(always)]
fn sobol_owen_pair(index: u32, seed: u32) -> (u32, u32) {
    let shuffled = owen_scramble(index, seed);
    (
        owen_scramble(shuffled.reverse_bits(), coordinate_seed(seed, 0)),
        owen_scramble(sobol_second(shuffled), coordinate_seed(seed, 1)),
    )
}

/// The sample set of a pair (per pixel and bounce) for the Sobol sampler.
#[inline(always)]
fn sobol_set<const N: usize>(seed: u32, pixel: U<N>, bounce: U<N>, pair: u32) -> U<N> {
    let set = bounce.wrapping_mul(U::splat(16)).xor(U::splat(pair));
    pcg_lanes(U::splat(seed).xor(pcg_lanes(pixel.xor(pcg_lanes(set)))))
}

/// The two numbers of a pair, `first` and the purpose after it ([`Purpose::pair`]'s
/// coordinates 0 and 1): the bits [`uniform_lanes`] gives each, drawn together.
#[inline(always)]
pub fn uniform_pair_lanes<const N: usize>(
    sampler: Sampler,
    pixel: U<N>,
    sample: U<N>,
    bounce: U<N>,
    first: Purpose,
    second: Purpose,
) -> (F<N>, F<N>) {
    debug_assert_eq!(
        (first.pair().0, first.pair().1, second.pair().1),
        (second.pair().0, 0, 1)
    );
    match sampler.kind {
        SamplerKind::Independent => (
            uniform_lanes(sampler, pixel, sample, bounce, first),
            uniform_lanes(sampler, pixel, sample, bounce, second),
        ),
        SamplerKind::Sobol => {
            let set = sobol_set(sampler.seed, pixel, bounce, first.pair().0);
            let (mut a, mut b) = (U::splat(0), U::splat(0));
            for l in 0..N {
                (a.0[l], b.0[l]) = sobol_owen_pair(sample.0[l], set.0[l]);
            }
            let unit = |h: U<N>| h.shift_right(U::splat(8)).to_f32() * (1.0 / 16_777_216.0);
            (unit(a), unit(b))
        }
    }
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
    sampler: Sampler,
    pixel: U<N>,
    sample: U<N>,
    bounce: U<N>,
    purpose: Purpose,
) -> F<N> {
    let seed = sampler.seed;
    let h = match sampler.kind {
        SamplerKind::Independent => {
            let key = bounce
                .wrapping_mul(U::splat(16))
                .xor(U::splat(purpose as u32));
            pcg_lanes(
                U::splat(seed).xor(pcg_lanes(pixel.xor(pcg_lanes(sample.xor(pcg_lanes(key)))))),
            )
        }
        SamplerKind::Sobol => {
            let (pair, coordinate) = purpose.pair();
            let set = sobol_set(seed, pixel, bounce, pair);
            U::from_fn(|l| sobol_owen(sample.0[l], set.0[l], coordinate))
        }
    };
    h.shift_right(U::splat(8)).to_f32() * (1.0 / 16_777_216.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Sobol sequence's second dimension by its direction numbers, as generators do.
    fn sobol_second_by_directions(mut index: u32) -> u32 {
        let (mut x, mut v) = (0u32, 1u32 << 31);
        while index != 0 {
            if index & 1 != 0 {
                x ^= v;
            }
            index >>= 1;
            v ^= v >> 1;
        }
        x
    }

    #[test]
    fn the_second_sobol_dimension_is_its_direction_numbers_xor() {
        for i in (0..100_000u32).chain((0..100_000).map(pcg)) {
            assert_eq!(sobol_second(i), sobol_second_by_directions(i), "{i}");
        }
    }

    /// Every power-of-two prefix of a pixel's samples puts one point of each pair in each
    /// cell of every elementary interval of that size (here: the 2^k x 1, 1 x 2^k and
    /// square grids), whatever the pixel and bounce.
    #[test]
    fn sobol_pairs_are_stratified_in_every_power_of_two_prefix() {
        let sampler = Sampler::default();
        for (pixel, bounce) in [(0u32, 0u32), (77, 3), (123_456, 9)] {
            for log in [2u32, 4, 6] {
                let n = 1u32 << log;
                let side = 1u32 << (log / 2);
                let (mut rows, mut cols, mut cells) = (
                    vec![0u32; n as usize],
                    vec![0u32; n as usize],
                    vec![0u32; n as usize],
                );
                for sample in 0..n {
                    let (u, v) = uniform_pair_lanes(
                        sampler,
                        U([pixel]),
                        U([sample]),
                        U([bounce]),
                        Purpose::BsdfU,
                        Purpose::BsdfV,
                    );
                    let (u, v) = (u.0[0], v.0[0]);
                    assert_eq!(
                        u.to_bits(),
                        uniform(sampler, pixel, sample, bounce, Purpose::BsdfU).to_bits()
                    );
                    assert_eq!(
                        v.to_bits(),
                        uniform(sampler, pixel, sample, bounce, Purpose::BsdfV).to_bits()
                    );
                    rows[(u * n as f32) as usize] += 1;
                    cols[(v * n as f32) as usize] += 1;
                    cells[((v * side as f32) as u32 * side + (u * side as f32) as u32) as usize] +=
                        1;
                }
                assert!(
                    rows.iter().all(|&c| c == 1),
                    "{pixel} {bounce} {n}: {rows:?}"
                );
                assert!(
                    cols.iter().all(|&c| c == 1),
                    "{pixel} {bounce} {n}: {cols:?}"
                );
                if log % 2 == 0 {
                    assert!(
                        cells.iter().all(|&c| c == 1),
                        "{pixel} {bounce} {n}: {cells:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn streams_are_uniform_and_distinct() {
        let n = 100_000;
        let mut bins = [0u32; 10];
        let mut same = 0;
        for i in 0..n {
            let a = uniform(Sampler::independent(1), i, 3, 2, Purpose::BsdfU);
            let b = uniform(Sampler::independent(1), i, 3, 2, Purpose::BsdfV);
            assert!((0.0..1.0).contains(&a));
            bins[(a * 10.0) as usize] += 1;
            same += u32::from(a == b);
        }
        for b in bins {
            assert!((b as f64 - 10_000.0).abs() < 500.0, "{bins:?}");
        }
        assert!(same < 10);
        assert_ne!(
            uniform(Sampler::independent(1), 0, 0, 0, Purpose::PixelX),
            uniform(Sampler::independent(2), 0, 0, 0, Purpose::PixelX)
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
                Sampler::independent(i ^ 5),
                crate::lanes::U8::from_fn(|l| key(l).0),
                crate::lanes::U8::from_fn(|l| key(l).1),
                crate::lanes::U8::from_fn(|l| key(l).2),
                Purpose::LightV,
            );
            for l in 0..8 {
                let (p, s, b) = key(l);
                let expected = plain(i ^ 5, p, s, b, Purpose::LightV).to_bits();
                assert_eq!(lanes.0[l].to_bits(), expected);
                assert_eq!(
                    uniform(Sampler::independent(i ^ 5), p, s, b, Purpose::LightV).to_bits(),
                    expected
                );
            }
        }
    }
}
