//! Output reparametrisation (encode for training, decode in f64 as the trainer's reference) and the
//! preparation of a dataset into normalised network tensors.

use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};
use bcsdf::aggregated::domain::{normalise_inputs, normalise_inputs_with, InputScale};
use bcsdf::shard::Shard;
use bcsdf::sampling::Rng;
use inference::weights::{LOGIT_LIMIT, LOG_FLOOR, LOG_MAX};
use inference::{Encoding, OUTPUT_ENCODING};

/// Smallest distance of u from 0 and 1 before the logit (keeps the encoded value finite). 10⁻³
/// rather than smaller: dense bundles fit u ≈ 0, and a deep logit tail would make the target
/// bimodal in encoded space for no visible difference.
const U_EPS: f64 = 1e-3;
/// Smallest extended-lobe energy A_t, A_m, A_b as a training target. Lobes the fit switches off
/// have A = 0, which the log encoding would put at ln(10⁻⁸) ≈ −18 next to typical values near
/// ln(0.05) ≈ −3: a bimodal target whose least-squares compromise is a geometric mean, i.e. a
/// network that loses energy. At 10⁻³ the off-lobes sit just below the used ones and cost at most
/// 0.3% of energy per hit.
pub const ENERGY_TARGET_FLOOR: f64 = 1e-3;
/// Indices of A_t, A_m, A_b in the output order.
const ENERGY_OUTPUTS: std::ops::RangeInclusive<usize> = 7..=9;

/// Physical value → encoded value (the space the network's outputs live in, before standardisation).
pub fn encode(k: usize, v: f64) -> f64 {
    match OUTPUT_ENCODING[k] {
        Encoding::Logit => {
            let u = v.clamp(U_EPS, 1.0 - U_EPS);
            (u / (1.0 - u)).ln()
        }
        Encoding::Angle => (v / std::f64::consts::FRAC_PI_2).clamp(-1.0, 1.0),
        Encoding::Log if ENERGY_OUTPUTS.contains(&k) => v.max(ENERGY_TARGET_FLOOR).ln(),
        Encoding::Log => v.max(LOG_FLOOR).ln(),
    }
}

/// Encoded value → physical value, with the same clamps as the kernel (in f64).
pub fn decode(k: usize, t: f64) -> f64 {
    match OUTPUT_ENCODING[k] {
        Encoding::Logit => 1.0 / (1.0 + (-t.clamp(-LOGIT_LIMIT, LOGIT_LIMIT)).exp()),
        Encoding::Angle => t.clamp(-1.0, 1.0) * std::f64::consts::FRAC_PI_2,
        Encoding::Log => t.clamp(LOG_FLOOR.ln(), LOG_MAX).exp(),
    }
}

/// d decode(k, t) / dt: the slope the RDM-space term's gradient is carried back through (0 where
/// the decode clamps, as its value does not move there).
pub fn decode_slope(k: usize, t: f64) -> f64 {
    match OUTPUT_ENCODING[k] {
        Encoding::Logit if t.abs() < LOGIT_LIMIT => {
            let s = 1.0 / (1.0 + (-t).exp());
            s * (1.0 - s)
        }
        Encoding::Angle if t.abs() < 1.0 => std::f64::consts::FRAC_PI_2,
        Encoding::Log if t > LOG_FLOOR.ln() && t < LOG_MAX => t.exp(),
        _ => 0.0,
    }
}

/// Output standardisation: encoded = raw · std + mean.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputNorm {
    pub mean: [f32; OUTPUT_COUNT],
    pub std: [f32; OUTPUT_COUNT],
}

/// Smallest standard deviation used (a constant output would otherwise divide by 0).
const MIN_STD: f64 = 1e-3;

impl OutputNorm {
    /// Mean and standard deviation of the encoded targets of `rows`.
    pub fn fit(targets: &[[f32; OUTPUT_COUNT]], rows: &[usize]) -> Self {
        let mut mean = [0f32; OUTPUT_COUNT];
        let mut std = [0f32; OUTPUT_COUNT];
        for k in 0..OUTPUT_COUNT {
            let n = rows.len().max(1) as f64;
            let m = rows.iter().map(|&r| encode(k, targets[r][k] as f64)).sum::<f64>() / n;
            let v = rows.iter().map(|&r| (encode(k, targets[r][k] as f64) - m).powi(2)).sum::<f64>() / n;
            mean[k] = m as f32;
            std[k] = v.sqrt().max(MIN_STD) as f32;
        }
        Self { mean, std }
    }

    /// Physical targets → standardised network targets.
    pub fn standardise(&self, t: &[f32; OUTPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        std::array::from_fn(|k| ((encode(k, t[k] as f64) - self.mean[k] as f64) / self.std[k] as f64) as f32)
    }

    /// Raw network outputs → physical values (f64 reference decode).
    pub fn decode(&self, raw: &[f32]) -> [f64; OUTPUT_COUNT] {
        std::array::from_fn(|k| decode(k, raw[k] as f64 * self.std[k] as f64 + self.mean[k] as f64))
    }
}

/// Normalised inputs as the network sees them (f64 normalisation, rounded to f32).
pub fn network_inputs(x: &[f32; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
    normalise_inputs(&x.map(|v| v as f64)).map(|v| v as f32)
}

/// [`network_inputs`] on given input scales: burn's side of the parity check uses the scales the
/// weights file records, as the kernel does, so a model trained by another build is compared fairly.
pub fn network_inputs_with(x: &[f32; INPUT_COUNT], scale: &[InputScale; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
    normalise_inputs_with(&x.map(|v| v as f64), scale).map(|v| v as f32)
}

/// A deterministic train/validation split: a seeded permutation, the last `val_fraction` held out.
pub fn split(n: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    shuffle(&mut idx, &mut Rng::new(seed ^ 0x0073_706c_6974));
    let n_val = ((n as f64 * val_fraction).round() as usize).clamp(usize::from(n > 1), n.saturating_sub(1));
    let val = idx.split_off(n - n_val);
    (idx, val)
}

/// Fisher–Yates with our generator.
pub fn shuffle<T>(v: &mut [T], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        v.swap(i, j);
    }
}

/// FNV-1a 64 over the shard's tensors (inputs, targets, fit_error as little-endian f32), in order:
/// identifies the training data independent of file metadata such as timestamps.
pub fn data_hash(shard: &Shard) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |v: f32| {
        for b in v.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for r in &shard.inputs {
        r.iter().for_each(|&v| eat(v));
    }
    for r in &shard.targets {
        r.iter().for_each(|&v| eat(v));
    }
    shard.fit_error.iter().for_each(|&v| eat(v));
    format!("fnv1a64:{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_decode_round_trip() {
        let vals = [0.3, 1.2, -0.4, -1.5, 0.2, 0.7, 0.05, 0.1, 0.01, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01];
        for (k, &v) in vals.iter().enumerate() {
            let back = decode(k, encode(k, v));
            assert!((back - v).abs() <= 1e-12 * v.abs().max(1.0), "output {k}: {v} -> {back}");
        }
        assert!(decode(0, 1e9) < 1.0 && decode(0, -1e9) > 0.0);
        assert!(decode(5, -1e9) > 0.0 && decode(5, 1e9).is_finite());
    }

    #[test]
    fn split_is_deterministic_and_disjoint() {
        let (a, b) = split(100, 0.2, 4);
        assert_eq!((a.len(), b.len()), (80, 20));
        assert_eq!(split(100, 0.2, 4), (a.clone(), b.clone()));
        let mut all: Vec<usize> = a.into_iter().chain(b).collect();
        all.sort();
        assert_eq!(all, (0..100).collect::<Vec<_>>());
    }
}
