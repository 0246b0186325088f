//! Deterministic random numbers and small sampling helpers.
//!
//! Our own generator keeps every random process seedable, identical across platforms and fast in
//! unoptimised builds (no generic machinery to inline). It also implements `rand_core`'s traits,
//! so `rand` distributions can run on it without changing its stream.

use crate::math::{Vec3, TAU};

/// xoshiro256++ seeded through SplitMix64.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        let mut st = seed;
        Self { s: [splitmix64(&mut st), splitmix64(&mut st), splitmix64(&mut st), splitmix64(&mut st)] }
    }

    /// An independent stream for `(seed, stream)`, e.g. one per pixel or per table cell, so results do
    /// not depend on scheduling.
    pub fn for_stream(seed: u64, stream: u64) -> Self {
        let mut st = seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03);
        let mixed = splitmix64(&mut st) ^ stream;
        Self::new(mixed)
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = (s[0].wrapping_add(s[3])).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    pub fn uniform4(&mut self) -> [f64; 4] {
        [self.uniform(), self.uniform(), self.uniform(), self.uniform()]
    }

    /// Uniform integer in [0, n).
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
}

/// `rand_core`'s view of the same generator, so `rand`'s distributions and helpers can be driven by
/// it: `try_next_u64` is [`Rng::next_u64`] (the stream is unchanged), `try_next_u32` its upper 32
/// bits, bytes are filled little-endian from whole words. `rand_core` 0.10 derives `Rng` (and the
/// deprecated `RngCore` alias) from this impl.
impl rand_core::TryRng for Rng {
    type Error = core::convert::Infallible;

    fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
        Ok((Rng::next_u64(self) >> 32) as u32)
    }

    fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
        Ok(Rng::next_u64(self))
    }

    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
        rand_core::utils::fill_bytes_via_next_word(dst, || self.try_next_u64())
    }
}

impl rand_core::SeedableRng for Rng {
    /// The four state words, little-endian.
    type Seed = [u8; 32];

    /// The state itself; the all-zero state (a fixed point of xoshiro) is replaced by `Rng::new(0)`.
    fn from_seed(seed: [u8; 32]) -> Self {
        let s: [u64; 4] = std::array::from_fn(|i| u64::from_le_bytes(seed[8 * i..8 * i + 8].try_into().expect("8 bytes")));
        if s == [0; 4] { Rng::new(0) } else { Rng { s } }
    }

    /// [`Rng::new`], so `seed_from_u64(k)` gives our own stream for seed `k`.
    fn seed_from_u64(seed: u64) -> Self {
        Rng::new(seed)
    }
}

/// A uniformly distributed unit vector from two uniforms in [0, 1): `z = 1 − 2·u0`, azimuth
/// `φ = 2π·u1` about +z, i.e. `(r cos φ, r sin φ, z)` with `r = √(1 − z²)`. Density 1/(4π).
pub fn uniform_sphere(u0: f64, u1: f64) -> Vec3 {
    let z = 1.0 - 2.0 * u0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = TAU * u1;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Largest f64 below 1: where a remapped uniform must stay inside [0, 1).
pub const ONE_MINUS_EPSILON: f64 = 1.0 - f64::EPSILON / 2.0;

/// How far a sampler keeps its uniform off 0 and 1 where the very ends of an inverse CDF land
/// where the density evaluates to 0 (an underflowing tail, a segment of subnormal mass): the
/// points moved carry 1.4e-12 of the probability, far below any estimate's noise.
pub const UNIFORM_TAIL: f64 = 1.4e-12;

/// `u` kept within [[`UNIFORM_TAIL`], 1 − [`UNIFORM_TAIL`]].
#[inline]
pub fn off_the_tails(u: f64) -> f64 {
    u.clamp(UNIFORM_TAIL, 1.0 - UNIFORM_TAIL)
}

/// A sampled sin θ kept off the fiber's poles: at sin θ = ±1 exactly (rounding of a lobe near a
/// pole) the direction along the axis has no azimuth left, `pdf(wi)` evaluates it at φ = 0
/// instead of the φ drawn, and a lobe narrow in φ has density 0 there (found by `stress`: 26
/// of 10⁸ FurBcsdf cases with the conditioning direction at a pole). One ulp inside, cos θ =
/// 1.5e-8 keeps the azimuth; the points moved have measure zero.
#[inline]
pub fn off_the_poles(sin_theta: f64) -> f64 {
    sin_theta.clamp(-ONE_MINUS_EPSILON, ONE_MINUS_EPSILON)
}

/// Where in a segment [0, 1] the mass of the linear density p0 → p1 (in units of the segment's
/// width) reaches `r` ∈ [0, (p0 + p1)/2]: the root of p0 x + (p1 − p0) x²/2 = r in the form
/// that is stable for either slope. Inverts the CDF of every piecewise-linear density here.
pub fn invert_linear_segment(p0: f64, p1: f64, r: f64) -> f64 {
    let disc = (p0 * p0 + 2.0 * (p1 - p0) * r.max(0.0)).max(0.0);
    let denom = p0 + disc.sqrt();
    if denom > 0.0 { (2.0 * r.max(0.0) / denom).clamp(0.0, 1.0) } else { 0.5 }
}

/// Picks an index from non-negative `weights` with `u` in [0, 1) and returns it with the
/// re-normalised remainder of `u` (so one uniform serves two choices) and the chosen probability.
/// Returns `None` when all weights are zero.
pub fn choose(weights: &[f64], u: f64) -> Option<(usize, f64, f64)> {
    let total: f64 = weights.iter().sum();
    if !(total > 0.0) {
        return None;
    }
    let target = u * total;
    let mut acc = 0.0;
    let mut last = None;
    for (i, &w) in weights.iter().enumerate() {
        if w <= 0.0 {
            continue;
        }
        last = Some(i);
        if target < acc + w {
            let rem = ((target - acc) / w).clamp(0.0, ONE_MINUS_EPSILON);
            return Some((i, rem, w / total));
        }
        acc += w;
    }
    // Rounding left `target` at the very top: the last positive weight owns it.
    last.map(|i| (i, ONE_MINUS_EPSILON, weights[i] / total))
}

/// Inverse of the standard normal CDF (Wichura's AS 241, relative error ~1e-16).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q
            * (((((((r * 2509.080_928_730_122_7 + 33430.575_583_588_128) * r + 67265.770_927_008_7) * r
                + 45921.953_931_549_87)
                * r
                + 13731.693_765_509_461)
                * r
                + 1971.590_950_306_551_3)
                * r
                + 133.141_667_891_784_38)
                * r
                + 3.387_132_872_796_366_5)
            / (((((((r * 5226.495_278_852_545 + 28729.085_735_721_943) * r + 39307.895_800_092_71) * r
                + 21213.794_301_586_597)
                * r
                + 5394.196_021_424_751)
                * r
                + 687.187_007_492_057_9)
                * r
                + 42.313_330_701_600_91)
                * r
                + 1.0);
    }
    let mut r = if q < 0.0 { p } else { 1.0 - p };
    r = (-r.ln()).sqrt();
    let val = if r <= 5.0 {
        let r = r - 1.6;
        (((((((r * 7.745_450_142_783_414e-4 + 0.022_723_844_989_269_184) * r + 0.241_780_725_177_450_6) * r
            + 1.270_458_252_452_368_4)
            * r
            + 3.647_848_324_763_204_5)
            * r
            + 5.769_497_221_460_691)
            * r
            + 4.630_337_846_156_546)
            * r
            + 1.423_437_110_749_683_5)
            / (((((((r * 1.050_750_071_644_416_9e-9 + 5.475_938_084_995_345e-4) * r
                + 0.015_198_666_563_616_457)
                * r
                + 0.148_103_976_427_480_08)
                * r
                + 0.689_767_334_985_1)
                * r
                + 1.676_384_830_183_803_8)
                * r
                + 2.053_191_626_637_759)
                * r
                + 1.0)
    } else {
        let r = r - 5.0;
        (((((((r * 2.010_334_399_292_288_1e-7 + 2.711_555_568_743_487_6e-5) * r
            + 0.001_242_660_947_388_078_4)
            * r
            + 0.026_532_189_526_576_124)
            * r
            + 0.296_560_571_828_504_9)
            * r
            + 1.784_826_539_917_291_3)
            * r
            + 5.463_784_911_164_114)
            * r
            + 6.657_904_643_501_103)
            / (((((((r * 2.044_263_103_389_939_7e-15 + 1.421_511_758_316_446e-7) * r
                + 1.846_318_317_510_054_8e-5)
                * r
                + 7.868_691_311_456_133e-4)
                * r
                + 0.014_875_361_290_850_615)
                * r
                + 0.136_929_880_922_735_8)
                * r
                + 0.599_832_206_555_888)
                * r
                + 1.0)
    };
    if q < 0.0 { -val } else { val }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_is_in_unit_interval_and_deterministic() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..10_000 {
            let x = a.uniform();
            assert!((0.0..1.0).contains(&x));
            assert_eq!(x, b.uniform());
        }
        assert_ne!(Rng::for_stream(1, 2).next_u64(), Rng::for_stream(1, 3).next_u64());
    }

    #[test]
    fn rand_core_view_is_our_stream_and_drives_rand_distributions() {
        use rand::distr::{Distribution, Uniform};
        use rand::RngExt;
        use rand_core::{Rng as _, SeedableRng};
        let (mut ours, mut theirs) = (Rng::new(11), Rng::new(11));
        for _ in 0..1000 {
            assert_eq!(rand_core::Rng::next_u64(&mut theirs), ours.next_u64());
        }
        assert_eq!(rand_core::Rng::next_u32(&mut theirs), (ours.next_u64() >> 32) as u32);
        let mut bytes = [0u8; 12];
        theirs.fill_bytes(&mut bytes);
        let (w0, w1) = (ours.next_u64().to_le_bytes(), ours.next_u64().to_le_bytes());
        assert_eq!(bytes[..8], w0);
        assert_eq!(bytes[8..], w1[..4]);
        assert_eq!(Rng::seed_from_u64(5).next_u64(), Rng::new(5).next_u64());
        assert_eq!(Rng::from_seed([0; 32]).next_u64(), Rng::new(0).next_u64());
        // Our uniform() is untouched by the impl; a rand distribution runs on the same generator.
        let mut r = Rng::new(3);
        let die = Uniform::new_inclusive(1u32, 6).unwrap();
        let rolls: Vec<u32> = (0..600).map(|_| die.sample(&mut r)).collect();
        assert!(rolls.iter().all(|v| (1..=6).contains(v)));
        assert!((1..=6).all(|f| rolls.contains(&f)));
        let x: f64 = r.random();
        assert!((0.0..1.0).contains(&x));
    }

    #[test]
    fn uniform_sphere_is_unit_and_follows_its_formula() {
        assert_eq!(uniform_sphere(0.0, 0.3), Vec3::new(0.0, 0.0, 1.0));
        for (u0, u1) in [(0.25, 0.1), (0.5, 0.75), (0.999, 0.3)] {
            let w = uniform_sphere(u0, u1);
            assert!((w.length() - 1.0).abs() < 1e-12);
            assert_eq!(w.z, 1.0 - 2.0 * u0);
            let dphi = (w.y.atan2(w.x) - TAU * u1).rem_euclid(TAU);
            assert!(dphi.min(TAU - dphi) < 1e-12, "{u1}: {dphi}");
        }
        let mut rng = Rng::new(9);
        let mean = (0..20_000).fold(Vec3::ZERO, |m, _| m + uniform_sphere(rng.uniform(), rng.uniform())) / 20_000.0;
        assert!(mean.length() < 0.03, "{mean:?}");
    }

    #[test]
    fn choose_respects_weights_and_remaps() {
        let w = [1.0, 0.0, 3.0];
        assert_eq!(choose(&w, 0.0).unwrap().0, 0);
        let (i, rem, p) = choose(&w, 0.5).unwrap();
        assert_eq!(i, 2);
        assert!((rem - (0.5 * 4.0 - 1.0) / 3.0).abs() < 1e-12);
        assert!((p - 0.75).abs() < 1e-12);
        assert_eq!(choose(&w, ONE_MINUS_EPSILON).unwrap().0, 2);
        assert!(choose(&[0.0, 0.0], 0.3).is_none());
    }

    #[test]
    fn inverse_normal_matches_known_quantiles() {
        assert!(inverse_normal_cdf(0.5).abs() < 1e-15);
        assert!((inverse_normal_cdf(0.975) - 1.959_963_984_540_054).abs() < 1e-12);
        assert!((inverse_normal_cdf(0.001) + 3.090_232_306_167_813_5).abs() < 1e-11);
        assert!(inverse_normal_cdf(0.0).is_finite());
    }
}
