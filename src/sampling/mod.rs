//! Drawing the variants: the per-variant random streams, the sampling
//! designs' points, and the Gaussian copula of the casting offset field.
//! The distributions themselves are part of the study
//! ([`crate::study::Distribution`]).
//!
//! Variant `i` draws from its own ChaCha stream (seed, stream `i`), so its
//! inputs depend only on the seed and `i`: any subset of variants, any thread
//! count and any later split into batches or shards reproduce the same values.
//! Every input is drawn as a uniform in (0, 1) and mapped through its inverse
//! CDF, in one fixed order (see [`crate::study::Study::inputs`]).

use rand::RngCore;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha12Rng;

use crate::study::{normal_cdf, normal_quantile, Design, InputKind, Study};

/// The random stream of variant `index` under `seed`.
pub fn variant_stream(seed: u64, index: u64) -> ChaCha12Rng {
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// The largest double below 1: every uniform is held at most there, so
/// that an inverse CDF never sees u = 1 (a normal's would be infinite).
const BELOW_ONE: f64 = 1.0 - f64::EPSILON / 2.0;

/// A uniform in the open interval (0, 1), 53 random bits: (k + ½)/2⁵³ for
/// the top 53 bits k of the next word. For the largest k, 2⁵³ − ½ rounds
/// to 2⁵³ (ties to even), which would give exactly 1; it is held below.
pub fn open_uniform(rng: &mut impl RngCore) -> f64 {
    (((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)).min(BELOW_ONE)
}

/// The uniform `u` in (0, 1) placed in stratum `stratum` of `n` equal
/// strata. In the top stratum `n − 1 + u` rounds to `n` for `u` within an
/// ulp of `n` of 1, which would give exactly 1; it is held below.
fn in_stratum(stratum: u64, n: u64, u: f64) -> f64 {
    ((stratum as f64 + u) / n as f64).min(BELOW_ONE)
}

/// The sampled inputs of one variant, in the order of `Study::inputs`, SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub index: u64,
    pub values: Vec<f64>,
}

/// Draws the inputs of variant `index` by plain Monte Carlo.
///
/// Scalar inputs map one uniform each through their inverse CDF. The casting
/// offset nodes share an AR(1) Gaussian field (neighbour correlation ρ); each
/// node's standard normal goes through Φ and then that node's inverse CDF,
/// so every node keeps the marginal the study states (Gaussian copula).
/// Phases are uniform on [0, 2π).
pub fn sample_variant(study: &Study, seed: u64, index: u64) -> Sample {
    Sampler {
        study,
        seed,
        design: Design::Mc,
        variants: 1,
    }
    .sample(index)
}

/// Draws variants under a design. Point `i` depends only on the seed, `i`
/// and (for LHS) the variant count, so shards and resumed runs agree.
#[derive(Clone, Copy, Debug)]
pub struct Sampler<'a> {
    pub study: &'a Study,
    pub seed: u64,
    pub design: Design,
    /// Variants of the whole study (the LHS strata).
    pub variants: u64,
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Rounds of the Feistel network behind [`permute`]: ten, as NIST's FF1
/// format-preserving encryption uses on small domains. Four (of an
/// xor-multiply-shift mix before) left where index 0 lands far from
/// uniform over keys for n below about 100 (TESTING.md).
const PERMUTE_ROUNDS: usize = 10;

/// A keyed bijection of `0..n`, close to a uniformly random permutation for
/// every n: a balanced Feistel network on the smallest even number of bits
/// that covers `0..n` (at least 2; the domain is then less than 4n), with
/// [`splitmix`] of the round key and the right half as round function, and
/// cycle-walking back into `0..n`.
pub fn permute(index: u64, n: u64, key: u64) -> u64 {
    debug_assert!(index < n);
    let needed = 64 - n.saturating_sub(1).leading_zeros();
    let half = needed.max(2).div_ceil(2);
    // At most 32 bits a half, so the shift stays inside a u64.
    let half_mask = (1u64 << half) - 1;
    let round_keys: [u64; PERMUTE_ROUNDS] =
        std::array::from_fn(|round| splitmix(key ^ (round as u64).wrapping_mul(0x2545_f491_4f6c_dd1d)));
    let mut x = index;
    loop {
        let (mut left, mut right) = (x >> half, x & half_mask);
        for k in &round_keys {
            (left, right) = (right, left ^ (splitmix(k ^ right) & half_mask));
        }
        x = (left << half) | right;
        if x < n {
            return x;
        }
    }
}

/// The spacing of `sobol_burley`'s points: an f32 in [1, 2) less 1 has 23
/// bits below the point, so every point is a multiple of 2⁻²³.
const SOBOL_RESOLUTION: f64 = 1.0 / (1u64 << 23) as f64;

/// Sobol' point `u` with the bits below its resolution filled from
/// `jitter` in (0, 1): uniform inside its cell of width 2⁻²³, and so inside
/// (0, 1) (a point at 0 would give a normal input of −∞).
fn below_resolution(u: f32, jitter: f64) -> f64 {
    (f64::from(u) + jitter * SOBOL_RESOLUTION).min(BELOW_ONE)
}

/// The Sobol' dimension and seed of input dimension `d` under `scramble`:
/// its own dimension while `sobol_burley` has one; past them, the first
/// four again with the seed changed by `d / 4`, so that no two inputs share
/// both (their points are then independently scrambled, not one net).
fn sobol_coordinates(d: usize, scramble: u32) -> (u32, u32) {
    if d < sobol_burley::NUM_DIMENSIONS as usize {
        (d as u32, scramble)
    } else {
        ((d % 4) as u32, scramble ^ (d / 4) as u32)
    }
}

impl Sampler<'_> {
    /// The uniform of dimension `d` of variant `index`; `rng` is the
    /// variant's own stream (MC draws, LHS jitter, Sobol' low bits).
    fn uniform(&self, d: usize, index: u64, rng: &mut ChaCha12Rng) -> f64 {
        match self.design {
            Design::Mc => open_uniform(rng),
            Design::Lhs => {
                let n = self.variants.max(1);
                let stratum = permute(index % n, n, splitmix(self.seed ^ splitmix(d as u64 + 1)));
                in_stratum(stratum, n, open_uniform(rng))
            }
            Design::Sobol => {
                let block = (index >> 16) as u32;
                let scramble = (splitmix(self.seed) as u32) ^ block.wrapping_mul(0x9e37_79b9);
                let (dim, seed) = sobol_coordinates(d, scramble);
                let u = sobol_burley::sample((index & 0xffff) as u32, dim, seed);
                below_resolution(u, open_uniform(rng))
            }
        }
    }

    /// Draws the inputs of variant `index`, as [`sample_variant`] for MC.
    pub fn sample(&self, index: u64) -> Sample {
        let mut rng = variant_stream(self.seed, index);
        // One uniform per input, in input order (the stream's draw order).
        let uniforms: Vec<f64> = (0..self.study.inputs.len())
            .map(|d| self.uniform(d, index, &mut rng))
            .collect();
        Sample {
            index,
            values: values_from_uniforms(self.study, uniforms),
        }
    }
}

/// The inputs of a variant given as a point `z` of the inputs' standard
/// normal space (one coordinate per input, in the order of
/// `Study::inputs`): every coordinate goes through Φ to the uniform that
/// plain Monte Carlo would have drawn, and from there as in
/// [`Sampler::sample`]. Standard normal `z` gives the study's own
/// distribution; the rare-event estimators draw `z` elsewhere and weigh.
pub fn sample_from_normals(study: &Study, index: u64, z: &[f64]) -> Sample {
    debug_assert_eq!(z.len(), study.inputs.len());
    let uniforms = z
        .iter()
        .map(|&x| normal_cdf(x).clamp(f64::MIN_POSITIVE, BELOW_ONE))
        .collect();
    Sample {
        index,
        values: values_from_uniforms(study, uniforms),
    }
}

/// The inputs from one uniform per input (in input order): the copula's
/// mixing, the casting field's AR(1) and every inverse CDF.
fn values_from_uniforms(study: &Study, mut uniforms: Vec<f64>) -> Vec<f64> {
    let rho = study.casting.correlation;
    let innovation = (1.0 - rho * rho).max(0.0).sqrt();
    let mut field: Option<f64> = None;
    if let Some(copula) = &study.copula {
        // Gaussian copula: normal scores mixed by the Cholesky factor.
        let z: Vec<f64> = copula.dims.iter().map(|&d| normal_quantile(uniforms[d])).collect();
        let n = z.len();
        for (i, &d) in copula.dims.iter().enumerate() {
            let mixed: f64 = (0..=i).map(|j| copula.cholesky[i * n + j] * z[j]).sum();
            uniforms[d] = normal_cdf(mixed).clamp(f64::MIN_POSITIVE, BELOW_ONE);
        }
    }
    study
        .inputs
        .iter()
        .enumerate()
        .map(|(d, input)| match &input.kind {
            InputKind::Scalar(dist) => dist.quantile(uniforms[d]),
            InputKind::CastingNode(dist) => {
                let n = normal_quantile(uniforms[d]);
                let z = match field {
                    None => n,
                    Some(prev) => rho * prev + innovation * n,
                };
                field = Some(z);
                dist.quantile(normal_cdf(z).clamp(f64::MIN_POSITIVE, BELOW_ONE))
            }
            InputKind::Phase => std::f64::consts::TAU * uniforms[d],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stream that returns one fixed word.
    struct Constant(u64);

    impl RngCore for Constant {
        fn next_u32(&mut self) -> u32 {
            self.0 as u32
        }
        fn next_u64(&mut self) -> u64 {
            self.0
        }
        fn fill_bytes(&mut self, dst: &mut [u8]) {
            dst.fill(self.0 as u8);
        }
    }

    /// The extreme words: k = 0 gives ½·2⁻⁵³ = 2⁻⁵⁴; the largest k,
    /// 2⁵³ − 1, would give (2⁵³ − ½)/2⁵³, which rounds to 1, and is held
    /// at 1 − 2⁻⁵³, the largest double below 1. The low 11 bits are dropped.
    #[test]
    fn open_uniforms_stay_inside_the_open_interval_at_the_extreme_words() {
        assert_eq!(open_uniform(&mut Constant(0)), 2f64.powi(-54));
        assert_eq!(open_uniform(&mut Constant(0x7ff)), 2f64.powi(-54));
        assert_eq!(open_uniform(&mut Constant(1 << 11)), 1.5 * 2f64.powi(-53));
        assert_eq!(open_uniform(&mut Constant(u64::MAX)), 1.0 - 2f64.powi(-53));
    }

    /// A stratum's uniforms stay inside it, and the top stratum's largest
    /// below 1: (n − 1 + (1 − 2⁻⁵³))/n rounds to 1 in f64 for n ≥ 2.
    #[test]
    fn stratified_uniforms_stay_below_one_in_the_top_stratum() {
        let top = 1.0 - 2f64.powi(-53);
        for n in [2u64, 3, 1000, 1 << 40] {
            assert_eq!(in_stratum(n - 1, n, top), top, "n = {n}");
            assert_eq!(in_stratum(0, n, 0.5), 0.5 / n as f64, "n = {n}");
        }
        assert_eq!(in_stratum(3, 8, 0.5), 3.5 / 8.0);
    }

    /// A Sobol' point k·2⁻²³ filled with jitter j lies at (k + j)·2⁻²³:
    /// the whole cell, and above 0 at the point 0; the top cell's largest
    /// below 1.
    #[test]
    fn sobol_points_are_filled_across_their_cell() {
        let cell = 2f64.powi(-23);
        assert_eq!(below_resolution(0.0, 0.5), 0.5 * cell);
        assert_eq!(below_resolution(0.0, 2f64.powi(-54)), 2f64.powi(-77));
        assert_eq!(below_resolution(0.25, 0.75), 0.25 + 0.75 * cell);
        let top = (1.0 - cell) as f32;
        assert_eq!(below_resolution(top, 1.0 - 2f64.powi(-53)), 1.0 - 2f64.powi(-53));
        assert_eq!(below_resolution(top, 0.5), 1.0 - 0.5 * cell);
    }

    /// Every input gets a Sobol' dimension that `sobol_burley` has (256), its
    /// own below 256, and no two inputs the same dimension and seed.
    #[test]
    fn every_input_gets_its_own_sobol_dimension_and_seed() {
        let scramble = 0x1234_5678;
        let mut seen = std::collections::HashSet::new();
        for d in 0..2048usize {
            let (dim, seed) = sobol_coordinates(d, scramble);
            assert!(dim < 256, "input {d}: dimension {dim}");
            assert!(seen.insert((dim, seed)), "input {d} repeats ({dim}, {seed:#x})");
            if d < 256 {
                assert_eq!((dim, seed), (d as u32, scramble), "input {d}");
            }
        }
    }

    /// `splitmix` is SplitMix64's output for state x (the state advanced by
    /// the golden gamma, then finalised): its published first outputs for
    /// seed 0 (Vigna, splitmix64.c) are those of states 0, γ and 2γ.
    #[test]
    fn splitmix_gives_splitmix64s_published_outputs() {
        let gamma = 0x9e37_79b9_7f4a_7c15u64;
        assert_eq!(
            [splitmix(0), splitmix(gamma), splitmix(gamma.wrapping_mul(2))],
            [0xe220_a839_7b1d_cdaf, 0x6e78_9e6a_a1b9_65f4, 0x06c4_5d18_8009_454f]
        );
        assert_eq!(splitmix(gamma.wrapping_mul(3)), 0xf88b_b8a8_724c_81ec);
    }

    /// Pearson's χ² of `counts` against equal expected counts.
    fn chi_square(counts: &[u64]) -> f64 {
        let total: u64 = counts.iter().sum();
        let expected = total as f64 / counts.len() as f64;
        counts.iter().map(|&c| (c as f64 - expected).powi(2) / expected).sum()
    }

    /// Over 20 000 consecutive keys (as a study's dimensions give them: one
    /// key per input), where `permute` sends index 0 and index 1 must be
    /// uniform over the n(n − 1) ordered pairs of places, by a χ² test at
    /// 0.1 %: one key's permutation tells nothing about the next's, and a
    /// rotation or any map that ties two indices' places fails. n = 5 (20
    /// cells) and 12 (132 cells), the cycle-walking back from 8 and 16.
    #[test]
    fn keyed_permutations_place_two_indices_uniformly_over_keys() {
        use statrs::distribution::{ChiSquared, ContinuousCDF};
        for n in [5u64, 12] {
            let cells = (n * (n - 1)) as usize;
            let mut counts = vec![0u64; cells];
            for key in 0..20_000u64 {
                let (a, b) = (permute(0, n, key), permute(1, n, key));
                assert_ne!(a, b, "n = {n}, key {key}");
                let b_among_rest = if b > a { b - 1 } else { b };
                counts[(a * (n - 1) + b_among_rest) as usize] += 1;
            }
            let critical = ChiSquared::new((cells - 1) as f64).unwrap().inverse_cdf(0.999);
            let x2 = chi_square(&counts);
            assert!(x2 < critical, "n = {n}: χ² {x2} ≥ {critical}");
        }
    }

    /// The place of the first and the last index over 20 000 consecutive
    /// keys is uniform over `0..n`, by a χ² test at 0.1 %, for small n
    /// (where a mix of few bits is weakest), powers of two and n just past
    /// one (the most cycle-walking). Before the Feistel network the first
    /// index of n = 5 gave χ² = 167 against a critical 18.5.
    #[test]
    fn keyed_permutations_place_each_index_uniformly_over_keys() {
        use statrs::distribution::{ChiSquared, ContinuousCDF};
        for n in [2u64, 3, 5, 8, 12, 17, 64, 100, 1025] {
            let critical = ChiSquared::new((n - 1) as f64).unwrap().inverse_cdf(0.999);
            for index in [0, n - 1] {
                let mut counts = vec![0u64; n as usize];
                for key in 0..20_000u64 {
                    counts[permute(index, n, key) as usize] += 1;
                }
                let x2 = chi_square(&counts);
                assert!(x2 < critical, "n = {n}, index {index}: χ² {x2} ≥ {critical}");
            }
        }
    }
}
