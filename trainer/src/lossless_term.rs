//! The lossless-energy term of the training loss: for fibers that absorb nothing, a bundle's
//! aggregated model must give back all the light it receives, u·E_single + A_t + A_m + A_b + A_d = 1
//! per hit (E_single: the single-fiber albedo at θ_i, A_d: the direct transmission).
//!
//! Why a term and not only data: the simulated pairs constrain the energy only where they lie, and
//! lossless bundles are a sliver of the absorption range, so a network trained on maps alone may
//! lose or gain tens of percent per hit there (trainer/README.md measures it); the renderer's
//! repair rule then does the physics' job. The condition is known exactly without simulating, so
//! it is imposed on inputs drawn anywhere in the domain with both absorptions set to zero.
//!
//! Like [`crate::map_term`], the gradient is computed on the host (it is linear in the decoded u
//! and A's: ∂E/∂u = E_single, ∂E/∂A_x = 1), carried back through the decode and standardisation,
//! and enters burn's graph as a constant upstream gradient of the raw outputs.

use crate::encode::{decode_slope, network_inputs, OutputNorm};
use anyhow::{bail, Result};
use bcsdf::aggregated::domain::sample_lossless_input;
use bcsdf::aggregated::{direct_transmission, INPUT_COUNT, OUTPUT_COUNT};
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, FurBcsdf, Vec3};
use rayon::prelude::*;

/// Index of u and of A_t, A_m, A_b in the output order.
const U: usize = 0;
const EXTENDED_ENERGIES: [usize; 3] = [7, 8, 9];

/// One lossless point: its normalised network inputs and the two energies that do not depend on
/// the network.
#[derive(Clone, Copy, Debug)]
pub struct LosslessPoint {
    /// The 13 inputs in physical units.
    pub physical: [f64; INPUT_COUNT],
    /// The same, normalised as the network sees them.
    pub inputs: [f32; INPUT_COUNT],
    /// Single-fiber albedo at θ_i (channel-independent: a lossless fiber is grey).
    pub single: f64,
    /// Direct transmission A_d(N, ρ).
    pub direct: f64,
}

impl LosslessPoint {
    /// Draws inputs uniformly on the network's input scales, then zeroes both absorptions.
    pub fn draw(rng: &mut Rng) -> Result<Self> {
        let x = sample_lossless_input(rng);
        let fiber = FiberParams::from_array(std::array::from_fn(|k| x[k]))?;
        let (rho, n, theta) = (x[INPUT_COUNT - 3], x[INPUT_COUNT - 2], x[INPUT_COUNT - 1]);
        let single = FurBcsdf::new(fiber).prepare(Vec3::new(theta.sin(), theta.cos(), 0.0)).albedo().0[0];
        Ok(Self { physical: x, inputs: network_inputs(&x.map(|v| v as f32)), single, direct: direct_transmission(n, rho) })
    }

    /// Per-hit energy of decoded outputs (the renderer's sum before its repair rule).
    pub fn energy(&self, decoded: &[f64; OUTPUT_COUNT]) -> f64 {
        // Summed in this order (not via `AggregatedOutputs::hit_energy`) because the shipped model
        // was trained with it: another rounding would not reproduce its weights bit for bit.
        decoded[U] * self.single + EXTENDED_ENERGIES.iter().map(|&k| decoded[k]).sum::<f64>() + self.direct
    }
}

/// Fixed pools of lossless points (training and validation, disjoint draws).
#[derive(Debug)]
pub struct LosslessTerm {
    pub weight: f64,
    pub train: Vec<LosslessPoint>,
    pub valid: Vec<LosslessPoint>,
    /// Lossless points appended to each mini-batch.
    pub per_batch: usize,
    next: usize,
}

impl LosslessTerm {
    /// `n_train` + `n_valid` points from `seed`; each point is its own stream, so the pools do not
    /// depend on the thread count.
    pub fn new(weight: f64, n_train: usize, n_valid: usize, per_batch: usize, seed: u64) -> Result<Self> {
        if n_train == 0 || n_valid == 0 || per_batch == 0 {
            bail!("the lossless term needs non-empty pools and at least one point per batch");
        }
        let draw = |i: usize| LosslessPoint::draw(&mut Rng::new(seed ^ 0x6c6f_7373_6c65_7373 ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)));
        let all = (0..n_train + n_valid).into_par_iter().map(draw).collect::<Result<Vec<_>>>()?;
        let (train, valid) = all.split_at(n_train);
        Ok(Self { weight, train: train.to_vec(), valid: valid.to_vec(), per_batch, next: 0 })
    }

    /// The next `per_batch` training points, cycling through the pool.
    pub fn next_batch(&mut self) -> Vec<LosslessPoint> {
        let v = (0..self.per_batch).map(|i| self.train[(self.next + i) % self.train.len()]).collect();
        self.next = (self.next + self.per_batch) % self.train.len();
        v
    }

    /// Mean of (E − 1)² over `points` (`raw[i]` the raw outputs for `points[i]`) and its gradient
    /// with respect to the raw outputs, row-major.
    pub fn batch(norm: &OutputNorm, points: &[LosslessPoint], raw: &[f32]) -> (f64, Vec<f32>) {
        let n = points.len().max(1) as f64;
        let mut loss = 0.0;
        let mut grad = vec![0f32; points.len() * OUTPUT_COUNT];
        for (i, p) in points.iter().enumerate() {
            let r = &raw[i * OUTPUT_COUNT..(i + 1) * OUTPUT_COUNT];
            let excess = p.energy(&norm.decode(r)) - 1.0;
            loss += excess * excess;
            let slope = |k: usize| decode_slope(k, r[k] as f64 * norm.std[k] as f64 + norm.mean[k] as f64) * norm.std[k] as f64;
            let g = &mut grad[i * OUTPUT_COUNT..(i + 1) * OUTPUT_COUNT];
            g[U] = (2.0 * excess * p.single * slope(U) / n) as f32;
            for k in EXTENDED_ENERGIES {
                g[k] = (2.0 * excess * slope(k) / n) as f32;
            }
        }
        (loss / n, grad)
    }

    /// The normalised inputs of `points`, row-major.
    pub fn inputs(points: &[LosslessPoint]) -> Vec<f32> {
        points.iter().flat_map(|p| p.inputs).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::params::PARAM_SPECS;
    use bcsdf::synthetic::synthetic_shard;

    #[test]
    fn the_gradient_matches_finite_differences() {
        let term = LosslessTerm::new(1.0, 8, 2, 8, 3).unwrap();
        let data = synthetic_shard(64, 2, "lossless term test");
        let rows: Vec<usize> = (0..64).collect();
        let norm = OutputNorm::fit(&data.targets, &rows);
        let mut rng = Rng::new(11);
        let raw: Vec<f32> = (0..8 * OUTPUT_COUNT).map(|_| (rng.uniform() as f32 - 0.5) * 2.0).collect();
        let (loss, grad) = LosslessTerm::batch(&norm, &term.train, &raw);
        assert!(loss.is_finite() && loss > 0.0);
        for j in 0..raw.len() {
            let h = 1e-2f32;
            let mut up = raw.clone();
            up[j] += h;
            let mut dn = raw.clone();
            dn[j] -= h;
            let fd = (LosslessTerm::batch(&norm, &term.train, &up).0 - LosslessTerm::batch(&norm, &term.train, &dn).0) / (2.0 * h as f64);
            assert!((fd - grad[j] as f64).abs() <= 2e-3 * fd.abs().max(1e-2), "raw {j}: finite difference {fd}, gradient {}", grad[j]);
        }
    }

    #[test]
    fn lossless_points_are_lossless_and_the_pools_are_reproducible() {
        let a = LosslessTerm::new(1.0, 16, 4, 4, 9).unwrap();
        let b = LosslessTerm::new(1.0, 16, 4, 4, 9).unwrap();
        for (p, q) in a.train.iter().zip(&b.train).chain(a.valid.iter().zip(&b.valid)) {
            assert_eq!(p.inputs, q.inputs);
            assert!(p.single > 0.0 && p.single <= 1.0 + 1e-9 && p.direct >= 0.0 && p.direct <= 1.0, "{p:?}");
        }
        // The absorption inputs sit at the bottom of their normalised range.
        for (k, spec) in PARAM_SPECS.iter().enumerate() {
            if spec.name == "sigma_ca" || spec.name == "sigma_ma" {
                assert!(a.train.iter().all(|p| p.inputs[k] == -1.0), "{}", spec.name);
            }
        }
        let err = LosslessTerm::new(1.0, 0, 4, 4, 9).unwrap_err().to_string();
        assert_eq!(err, "the lossless term needs non-empty pools and at least one point per batch");
    }

    #[test]
    fn training_with_the_term_conserves_lossless_energy() {
        use crate::train::{train, TrainConfig};
        let data = synthetic_shard(256, 5, "lossless training test");
        let probe = LosslessTerm::new(1.0, 1, 256, 1, 77).unwrap();
        let error = |cfg: &TrainConfig| {
            let kernel = inference::Mlp::from_weights(&train(&data, cfg).unwrap().weights);
            probe.valid.iter().map(|p| (p.energy(&kernel.predict(&p.physical).unwrap().to_array()) - 1.0).abs()).fold(0.0, f64::max)
        };
        let base = TrainConfig { max_epochs: 30, batch_size: 32, progress: false, seed: 4, ..TrainConfig::default() };
        let without = error(&base);
        let with = error(&TrainConfig { lossless_weight: 100.0, ..base.clone() });
        assert!(with.is_finite() && with < 0.5 * without, "worst lossless energy error with the term {with}, without {without}");
    }
}
