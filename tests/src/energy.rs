//! Energy of the aggregated model per hit: u·E_single + A_t + A_m + A_b + A_d after the repair
//! rule, for a network's outputs over a grid of (N, ρ, θ_i). Lossless fibers must give 1; the
//! same grid with the energy threshold off measures what the threshold drops.

use bcsdf::aggregated::{direct_transmission, AggregatedFrame, SKIP_ENERGY};
use bcsdf::{FiberParams, FurBcsdf, Vec3};
use inference::Mlp;

/// The grid: N × ρ × θ_i.
pub const GRID_N: [f64; 4] = [2.0, 8.0, 64.0, 512.0];
pub const GRID_RHO: [f64; 4] = [0.05, 0.2, 0.4, 0.6];
pub const GRID_THETA: [f64; 5] = [-1.4, -0.7, 0.0, 0.7, 1.4];

/// One grid point: energy per channel with the renderer's threshold and without.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct HitEnergy {
    pub n: f64,
    pub rho: f64,
    pub theta: f64,
    pub energy: [f64; 3],
    pub exact: [f64; 3],
    /// The network's own total before the repair rule (which caps it at 1): shows an overshoot
    /// the repaired values hide.
    pub raw: [f64; 3],
}

/// Evaluates `model` for `fiber` over the grid.
pub fn grid(model: &Mlp, fiber: &FiberParams) -> anyhow::Result<Vec<HitEnergy>> {
    let f = FurBcsdf::new(*fiber);
    let mut v = Vec::new();
    for n in GRID_N {
        for rho in GRID_RHO {
            for theta in GRID_THETA {
                let wo = Vec3::new(theta.sin(), theta.cos(), 0.0);
                let o = model.predict_rgb(fiber, rho, n, theta)?;
                let a_d = direct_transmission(n, rho);
                let energy = AggregatedFrame::with_threshold(&f, a_d, wo, &o, SKIP_ENERGY).albedo().0;
                let exact = AggregatedFrame::with_threshold(&f, a_d, wo, &o, 0.0).albedo().0;
                let single = f.prepare(wo).albedo().0;
                let raw = std::array::from_fn(|c| o[c].hit_energy(single[c], a_d));
                v.push(HitEnergy { n, rho, theta, energy, exact, raw });
            }
        }
    }
    Ok(v)
}

/// (mean, min, max) of channel `c` over the grid.
pub fn summary(v: &[HitEnergy], c: usize) -> (f64, f64, f64) {
    let e: Vec<f64> = v.iter().map(|h| h.energy[c]).collect();
    let mean = e.iter().sum::<f64>() / e.len().max(1) as f64;
    (mean, e.iter().copied().fold(f64::INFINITY, f64::min), e.iter().copied().fold(f64::NEG_INFINITY, f64::max))
}

/// Per-hit energy before the repair rule, u·E_single + A_t + A_m + A_b + A_d, of `count` lossless
/// inputs drawn over the whole network domain (both absorptions zero, every other input uniform
/// on the network's input scale, from `seed`): the condition the trainer's lossless term imposes,
/// checked on draws it never saw. Returns (inputs, energy) per point; lossless fibers are grey, so
/// one channel is enough.
pub fn domain_lossless(model: &Mlp, count: usize, seed: u64) -> anyhow::Result<Vec<([f64; bcsdf::aggregated::INPUT_COUNT], f64)>> {
    let mut rng = bcsdf::sampling::Rng::new(seed);
    let mut v = Vec::with_capacity(count);
    for _ in 0..count {
        let x = bcsdf::aggregated::domain::sample_lossless_input(&mut rng);
        let fiber = FiberParams::from_array(std::array::from_fn(|k| x[k]))?;
        let (rho, n, theta) = (x[10], x[11], x[12]);
        let o = model.predict(&x)?;
        let single = FurBcsdf::new(fiber).prepare(Vec3::new(theta.sin(), theta.cos(), 0.0)).albedo().0[0];
        v.push((x, o.hit_energy(single, direct_transmission(n, rho))));
    }
    Ok(v)
}
