//! The smooth synthetic stand-in for the simulator's dataset (`synthetic-v1`): valid, deterministic
//! training pairs used by tests and by the placeholder default model.

use crate::aggregated::domain::{input_domain, normalise_inputs_with, sample_input, InputScale};
use crate::aggregated::{AggregatedOutputs, INPUT_COUNT, OUTPUT_COUNT};
use crate::sampling::Rng;
use crate::shard::{Shard, ShardInfo};

/// `source` metadata of [`synthetic_shard`].
pub const SYNTHETIC_SOURCE: &str = "synthetic-v1";

fn sigmoid(t: f64) -> f64 {
    1.0 / (1.0 + (-t).exp())
}

/// A smooth, deterministic stand-in for the simulator's fitted outputs: valid by construction and
/// loosely shaped like the physics (u falls with density and fibre count, t/b lobes near ±π/2, the m
/// lobe follows −θ_i, energies below 1 in total, the spline decreasing from back to front). It
/// carries no physical meaning; it exists so the trainer and kernel can be built and tested before
/// the real dataset exists.
pub fn synthetic_outputs(x: &[f64; INPUT_COUNT]) -> AggregatedOutputs {
    // Its own fixed coordinates (linear, N on a log scale), not the network's INPUT_SCALE, so the
    // `synthetic-v1` function stays the same whatever scale the network is given.
    const SYNTHETIC_SCALE: [InputScale; INPUT_COUNT] = {
        use InputScale::*;
        [Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Log, Linear]
    };
    let z = normalise_inputs_with(x, &SYNTHETIC_SCALE);
    let (kappa, eta, alpha, beta_m, beta_n, sca, sma, sms, g, l, rho, n, ti) =
        (z[0], z[1], z[2], z[3], z[4], z[5], z[6], z[7], z[8], z[9], z[10], z[11], z[12]);
    let theta_i = x[12];
    let u = sigmoid(-0.3 - 1.2 * rho - 1.6 * n + 0.3 * (kappa * sms).sin() + 0.2 * l);
    let theta_t = 1.25 + 0.18 * (0.8 * ti + 0.3 * alpha + 0.2 * beta_m).tanh();
    let theta_b = -1.25 + 0.18 * (0.8 * ti - 0.3 * alpha - 0.2 * beta_m).tanh();
    let theta_m = (-0.8 * theta_i.sin() + 0.15 * alpha - 0.1 * eta).clamp(-1.2, 1.2);
    let beta_t = (-1.6 + 0.4 * beta_m + 0.2 * rho + 0.1 * (n * ti).cos()).exp();
    let beta_m_ext = (-0.6 + 0.3 * beta_n + 0.3 * rho + 0.2 * n).exp();
    let beta_b = (-1.6 + 0.4 * beta_m + 0.2 * rho - 0.1 * (n * ti).sin()).exp();
    // Energy left after the inherited lobes, reduced by absorption.
    let absorb = (-(0.9 * (sca + 1.0) + 0.4 * (sma + 1.0)) * (0.6 + 0.4 * (n + 1.0))).exp();
    let budget = (1.0 - u) * 0.85 * absorb;
    let wt = (0.6 * ti + 0.2 * g).exp();
    let wm = (0.8 + 0.3 * sms - 0.2 * ti * ti).exp();
    let wb = (-0.6 * ti - 0.2 * g).exp();
    let wsum = wt + wm + wb;
    let (a_t, a_m, a_b) = (budget * wt / wsum, budget * wm / wsum, budget * wb / wsum);
    // Spline control values at φ = −π … 0 (y4 = back), decreasing towards the front.
    let fwd = 0.5 + 0.3 * g + 0.1 * beta_n;
    let mut y = [0.0; 5];
    for (k, yk) in y.iter_mut().enumerate() {
        let s = (4 - k) as f64 / 4.0; // 1 at the front (k = 0), 0 at the back
        *yk = (0.2 - fwd * s * (1.2 + 0.2 * rho) + 0.05 * (s * 3.0 + kappa).sin()).exp() / std::f64::consts::TAU;
    }
    AggregatedOutputs {
        u,
        theta_t,
        theta_m,
        theta_b,
        beta_t,
        beta_m: beta_m_ext,
        beta_b,
        a_t,
        a_m,
        a_b,
        y,
    }
}

/// `n` synthetic pairs: inputs drawn with [`sample_input`] from `seed`, plus the domain's corners
/// of θ_i, ρ and N every 16th row so edges are covered; targets from [`synthetic_outputs`];
/// `fit_error` 0.
pub fn synthetic_shard(n: usize, seed: u64, command: &str) -> Shard {
    let mut rng = Rng::new(seed);
    let d = input_domain();
    let mut inputs = Vec::with_capacity(n);
    let mut targets = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = sample_input(&mut rng);
        if i % 16 == 15 {
            let c = rng.below(8);
            for (bit, k) in [10usize, 11, 12].into_iter().enumerate() {
                x[k] = if (c >> bit) & 1 == 1 { d[k].1 } else { d[k].0 };
            }
        }
        let y = synthetic_outputs(&x).to_array();
        let mut xi = [0f32; INPUT_COUNT];
        for k in 0..INPUT_COUNT {
            // Round into the domain so f32 conversion never steps outside it.
            xi[k] = (x[k] as f32).clamp(d[k].0 as f32, d[k].1 as f32);
        }
        let mut yo = [0f32; OUTPUT_COUNT];
        for k in 0..OUTPUT_COUNT {
            yo[k] = y[k] as f32;
        }
        inputs.push(xi);
        targets.push(yo);
    }
    let generated_at =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    Shard {
        inputs,
        targets,
        fit_error: vec![0.0; n],
        maps: None,
        info: ShardInfo { source: SYNTHETIC_SOURCE.to_string(), seed, command: command.to_string(), generated_at, fiber_model: None },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregated::domain::check_outputs;

    #[test]
    fn synthetic_targets_are_valid_and_deterministic() {
        let a = synthetic_shard(500, 7, "test");
        let b = synthetic_shard(500, 7, "test");
        assert_eq!(a.inputs, b.inputs);
        assert_eq!(a.targets, b.targets);
        for t in &a.targets {
            let o: [f64; OUTPUT_COUNT] = t.map(|v| v as f64);
            check_outputs(&o).unwrap();
            assert!(o[7] + o[8] + o[9] < 1.0);
        }
    }

    #[test]
    fn synthetic_shards_pass_the_shard_reader() {
        let dir = std::env::temp_dir().join(format!("bcsdf-synthetic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("synthetic.safetensors");
        let s = synthetic_shard(64, 3, "round trip");
        crate::shard::write_shard(&path, &s).unwrap();
        assert_eq!(crate::shard::read_shard(&path).unwrap(), s);
        std::fs::remove_file(&path).unwrap();
    }
}
