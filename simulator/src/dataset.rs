//! The training set: sample the 13-D input domain, simulate each bundle's RDM, fit the aggregated
//! model per colour channel, and write shards of (inputs, targets, fit_error) in the format of
//! [`bcsdf::shard`].
//!
//! Sampling: a randomly shifted Kronecker (generalised golden ratio, R_d) sequence over 15
//! dimensions — the ten fiber parameters uniform over the domain box, two more σ_c,a channels, ρ
//! uniform, N log-uniform over [1, 1000], θ_i uniform over [−π/2, π/2]. One sample is one bundle
//! simulation with a different σ_c,a in each colour channel, so it yields three training pairs.
//!
//! Sample k belongs to shard ⌊k / shard_size⌋. Every tenth sample (k mod 10 = 9) is held out for
//! validation: its pairs go to `validation-*.safetensors` and its RDM to `validation-rdm/`. A shard
//! file that exists is complete (it was renamed into place), so a rerun skips it: interrupted jobs
//! resume where they stopped, and `--shard i/n` splits the shards across machines.

use crate::bundle::{Bundle, BundleError, Placement};
use crate::fit::fit;
use crate::rdm::{Rdm, RdmSettings, simulate};
use bcsdf::aggregated::{N_DOMAIN, RHO_DOMAIN, THETA_I_DOMAIN};
use bcsdf::aggregated::domain::check_outputs;
use bcsdf::shard::{Shard, ShardInfo, ShardMaps, write_shard};
use bcsdf::params::PARAM_SPECS;
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, FurBcsdf, Rgb};
use std::path::{Path, PathBuf};

/// Dimensions of the sampling sequence.
pub const DIMS: usize = 15;

/// Settings of a dataset run.
#[derive(Clone, Debug)]
pub struct DatasetSettings {
    pub samples: u64,
    pub shard_size: u64,
    pub budget: SampleBudget,
    pub absorption: Absorption,
    pub seed: u64,
    /// Fits with a relative L2 error above this are dropped (counted).
    pub max_fit_error: f64,
    pub command: String,
}

/// One sampled input point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplePoint {
    pub fiber: FiberParams,
    pub rho: f64,
    pub n: usize,
    pub theta_i: f64,
}

/// The unique positive root of x^(d+1) = x + 1 (the generalised golden ratio).
fn phi_d(d: usize) -> f64 {
    let mut x = 2.0f64;
    for _ in 0..100 {
        x -= (x.powi(d as i32 + 1) - x - 1.0) / ((d as f64 + 1.0) * x.powi(d as i32) - 1.0);
    }
    x
}

/// Point `k` of the shifted R_15 sequence in [0, 1)^15.
pub fn sequence(k: u64, seed: u64) -> [f64; DIMS] {
    let g = phi_d(DIMS);
    let mut rng = Rng::for_stream(seed, 0x5E0_0E4CE);
    std::array::from_fn(|j| {
        let alpha = (1.0 / g.powi(j as i32 + 1)).fract();
        (rng.uniform() + alpha * k as f64).fract()
    })
}

/// How the absorption coefficients σ_c,a (every channel) and σ_m,a are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Absorption {
    /// Uniform over the domain.
    #[default]
    Uniform,
    /// σ = σ_max·x³ for x uniform: dense near 0, where a many-bounce bundle's albedo changes
    /// fastest (21.5% of the samples have σ below 1% of its range instead of 1%); the
    /// low-absorption supplement that teaches the network near-lossless bundles (energy
    /// conservation in a furnace).
    Cubic,
}

impl Absorption {
    pub fn name(self) -> &'static str {
        match self {
            Absorption::Uniform => "uniform",
            Absorption::Cubic => "cubic",
        }
    }
    fn warp(self, t: f64) -> f64 {
        match self {
            Absorption::Uniform => t,
            Absorption::Cubic => t * t * t,
        }
    }
}

/// Maps a point of the unit cube to the input domain with uniform absorption ([`map_point_with`]).
pub fn map_point(x: &[f64; DIMS]) -> SamplePoint {
    map_point_with(x, Absorption::Uniform)
}

/// Maps a point of the unit cube to the input domain. N is rounded to an integer; ρ is lowered to
/// what N fibers can fill (two disks cannot fill more than half their bounding disk).
pub fn map_point_with(x: &[f64; DIMS], absorption: Absorption) -> SamplePoint {
    let lerp = |t: f64, (a, b): (f64, f64)| a + t * (b - a);
    let mut v = [0.0; 10];
    for i in 0..10 {
        // σ_c,a and σ_m,a (indices 5 and 6) follow the absorption mode.
        let t = if i == 5 || i == 6 { absorption.warp(x[i]) } else { x[i] };
        v[i] = lerp(t, PARAM_SPECS[i].domain);
    }
    let ca = PARAM_SPECS[5].domain;
    let mut fiber = FiberParams::from_array(v).expect("domain points are valid");
    fiber.sigma_ca = Rgb::new(v[5], lerp(absorption.warp(x[10]), ca), lerp(absorption.warp(x[11]), ca));
    let n = (N_DOMAIN.0.ln() + x[13] * (N_DOMAIN.1.ln() - N_DOMAIN.0.ln())).exp().round().max(1.0) as usize;
    let mut rho = lerp(x[12], RHO_DOMAIN);
    if n == 2 {
        rho = rho.min(0.45);
    }
    SamplePoint { fiber, rho, n, theta_i: lerp(x[14], THETA_I_DOMAIN) }
}

/// `v` as the f32 nearest to it inside [lo, hi]: rounding to f32 can step outside a range whose
/// bound is not representable (f32(π/2) > π/2), and the shard reader checks ranges exactly.
pub fn f32_within(v: f64, lo: f64, hi: f64) -> f32 {
    let mut x = v.clamp(lo, hi) as f32;
    while x as f64 > hi {
        x = f32::from_bits(if x > 0.0 { x.to_bits() - 1 } else { x.to_bits() + 1 });
    }
    while (x as f64) < lo {
        x = f32::from_bits(if x >= 0.0 { x.to_bits() + 1 } else { x.to_bits() - 1 });
    }
    x
}

/// Whether sample `k` is held out for validation.
pub fn is_validation(k: u64) -> bool {
    k % 10 == 9
}

/// One training pair: inputs, targets, the fit's relative L2 error, and the colour channel of the
/// sample's map it was fitted to.
pub type Pair = ([f32; 13], [f32; 15], f32, usize);

/// Training pairs of one sample, its RDM, and where its time went.
#[derive(Debug)]
pub struct SampleResult {
    pub pairs: Vec<Pair>,
    pub rdm: Rdm,
    pub dropped: u32,
    /// Seconds spent in the bundle random walk and in the three channels' fits (one thread).
    pub simulation_seconds: f64,
    pub fit_seconds: f64,
}

/// How one bundle is simulated for a training pair (and for a fit-table node): a fixed photon and
/// interaction budget on an `n_theta` × `n_phi` map, no noise target (so every sample costs about
/// the same), over `realisations` placements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleBudget {
    pub rays: u64,
    /// Interaction budget per sample (see [`RdmSettings::max_interactions`]).
    pub max_interactions: u64,
    pub n_theta: usize,
    pub n_phi: usize,
    pub realisations: u64,
    pub placement: Placement,
}

impl SampleBudget {
    /// The settings `data/dataset-v2` was made with (data/README.md).
    pub const SHIPPED: SampleBudget =
        SampleBudget { rays: 65_536, max_interactions: 200_000, n_theta: 18, n_phi: 36, realisations: 8, placement: Placement::Clumped };

    /// The RDM settings of one simulation with random stream `seed`.
    pub fn rdm_settings(&self, seed: u64) -> RdmSettings {
        RdmSettings {
            n_theta: self.n_theta,
            n_phi: self.n_phi,
            max_rays: self.rays,
            noise_target: 0.0,
            batch: self.rays.min(8192),
            max_interactions: self.max_interactions,
            seed,
            ..Default::default()
        }
    }

    /// The `realisations` placements of `n` fibers at density `rho`, realisation r from seed `seed_of(r)`.
    pub fn bundles(&self, n: usize, rho: f64, seed_of: impl Fn(u64) -> u64) -> Result<Vec<Bundle>, BundleError> {
        (0..self.realisations).map(|r| Bundle::generate(n, rho, self.placement, seed_of(r))).collect()
    }
}

/// Simulates and fits sample `k`.
pub fn run_sample(k: u64, s: &DatasetSettings) -> Result<SampleResult, BundleError> {
    let p = map_point_with(&sequence(k, s.seed), s.absorption);
    let bundles = s.budget.bundles(p.n, p.rho, |r| s.seed ^ (k * 1_000_003 + r))?;
    let fiber = FurBcsdf::new(p.fiber);
    let settings = s.budget.rdm_settings(s.seed.wrapping_add(k));
    let clock = std::time::Instant::now();
    let rdm = simulate(&fiber, &bundles, p.theta_i, &settings, |_, _| {});
    let simulation_seconds = clock.elapsed().as_secs_f64();
    let f = fit(&fiber, &rdm);
    let fit_seconds = clock.elapsed().as_secs_f64() - simulation_seconds;
    let mut pairs = Vec::new();
    let mut dropped = 0;
    for c in 0..3 {
        let mut o = f.outputs[c];
        // The logit the network learns u through needs u strictly inside (0, 1).
        o.u = o.u.clamp(1e-4, 1.0 - 1e-4);
        let arr = o.to_array();
        if check_outputs(&arr).is_err() || !(f.rel_l2[c] <= s.max_fit_error) {
            dropped += 1;
            continue;
        }
        let x = p.fiber.to_array(c);
        let domain = bcsdf::aggregated::domain::input_domain();
        let raw = [x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], p.rho, p.n as f64, p.theta_i];
        let input: [f32; 13] = std::array::from_fn(|i| f32_within(raw[i], domain[i].0, domain[i].1));
        let h = std::f64::consts::FRAC_PI_2;
        let target: [f32; 15] =
            std::array::from_fn(|k| if (1..=3).contains(&k) { f32_within(arr[k], -h, h) } else { arr[k] as f32 });
        pairs.push((input, target, f.rel_l2[c] as f32, c));
    }
    Ok(SampleResult { pairs, rdm, dropped, simulation_seconds, fit_seconds })
}

/// File names of shard `j`.
pub fn shard_paths(dir: &Path, j: u64) -> (PathBuf, PathBuf) {
    (dir.join(format!("train-{j:05}.safetensors")), dir.join(format!("validation-{j:05}.safetensors")))
}

/// Counts of one shard run.
#[derive(Clone, Copy, Debug, Default)]
pub struct ShardStats {
    pub pairs: usize,
    pub dropped: u32,
    pub failed_samples: u32,
    /// Samples simulated, their fiber interactions, and their thread-seconds in the walk and the fit.
    pub samples: u64,
    pub interactions: u64,
    pub simulation_seconds: f64,
    pub fit_seconds: f64,
}

impl ShardStats {
    /// Adds another run's counts.
    pub fn add(&mut self, o: &ShardStats) {
        self.pairs += o.pairs;
        self.dropped += o.dropped;
        self.failed_samples += o.failed_samples;
        self.samples += o.samples;
        self.interactions += o.interactions;
        self.simulation_seconds += o.simulation_seconds;
        self.fit_seconds += o.fit_seconds;
    }
}

/// Simulates shard `j` (unless both files exist) and writes it.
pub fn run_shard(dir: &Path, j: u64, s: &DatasetSettings, on_sample: &(dyn Fn() + Sync)) -> anyhow::Result<Option<ShardStats>> {
    let (train_path, val_path) = shard_paths(dir, j);
    if train_path.exists() && val_path.exists() {
        return Ok(None);
    }
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let first = j * s.shard_size;
    let last = ((j + 1) * s.shard_size).min(s.samples);
    // Pairs, each with the φ ≥ 0 half of its channel's symmetrised map (what its fit was made to).
    let mut train: Vec<(Pair, Vec<f32>)> = Vec::new();
    let mut val: Vec<(Pair, Vec<f32>)> = Vec::new();
    let mut stats = ShardStats::default();
    // Samples in parallel (fits are single-threaded), results kept in sample order.
    let results: Vec<(u64, Result<SampleResult, BundleError>)> = {
        use rayon::prelude::*;
        (first..last)
            .into_par_iter()
            .map(|k| {
                let r = run_sample(k, s);
                on_sample();
                (k, r)
            })
            .collect()
    };
    for (k, result) in results {
        match result {
            Ok(r) => {
                stats.dropped += r.dropped;
                stats.samples += 1;
                stats.interactions += r.rdm.interactions;
                stats.simulation_seconds += r.simulation_seconds;
                stats.fit_seconds += r.fit_seconds;
                let symmetric = r.rdm.symmetrised();
                let (nt, np) = (r.rdm.n_theta(), r.rdm.n_phi());
                let with_maps = |pairs: Vec<Pair>| -> Vec<(Pair, Vec<f32>)> {
                    pairs
                        .into_iter()
                        .map(|pair| {
                            let full: Vec<f64> = symmetric.data.index_axis(ndarray::Axis(0), pair.3).iter().copied().collect();
                            (pair, ShardMaps::half_of(nt, np, &full))
                        })
                        .collect()
                };
                if is_validation(k) {
                    let point = map_point_with(&sequence(k, s.seed), s.absorption);
                    let meta = serde_json::json!({
                        "sample": k, "fiber": crate::cli::fiber_json(&point.fiber),
                        "point": format!("{point:?}"), "a_d": r.rdm.a_d, "rays": r.rdm.rays,
                        "absorption": s.absorption.name(),
                    });
                    crate::rdm::write(&dir.join("validation-rdm").join(format!("sample-{k:06}.safetensors")), &r.rdm, &meta)?;
                    val.extend(with_maps(r.pairs));
                } else {
                    train.extend(with_maps(r.pairs));
                }
            }
            Err(_) => stats.failed_samples += 1,
        }
    }
    let info = ShardInfo {
        source: format!("simulator dataset v2 (shard {j})"),
        seed: s.seed,
        command: s.command.clone(),
        generated_at: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        fiber_model: Some(bcsdf::fur::model_fingerprint().to_string()),
    };
    let to_shard = |v: &Vec<(Pair, Vec<f32>)>| Shard {
        inputs: v.iter().map(|(p, _)| p.0).collect(),
        targets: v.iter().map(|(p, _)| p.1).collect(),
        fit_error: v.iter().map(|(p, _)| p.2).collect(),
        maps: Some(ShardMaps { n_theta: s.budget.n_theta, n_phi: s.budget.n_phi, data: v.iter().flat_map(|(_, m)| m.iter().copied()).collect() }),
        info: info.clone(),
    };
    stats.pairs = train.len() + val.len();
    write_shard(&val_path, &to_shard(&val))?;
    write_shard(&train_path, &to_shard(&train))?;
    Ok(Some(stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_written_readable_and_resumed() {
        let dir = std::env::temp_dir().join(format!("furlod-dataset-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = DatasetSettings {
            samples: 10, shard_size: 10,
            budget: SampleBudget { rays: 3000, max_interactions: 30_000, n_theta: 8, n_phi: 16, realisations: 2, placement: Placement::Uniform },
            absorption: Absorption::Uniform, seed: 4, max_fit_error: 10.0, command: "test".into(),
        };
        let st = run_shard(&dir, 0, &s, &|| {}).unwrap().expect("first run does the shard");
        let (train, val) = shard_paths(&dir, 0);
        let t = bcsdf::shard::read_shard(&train).unwrap();
        let v = bcsdf::shard::read_shard(&val).unwrap();
        assert_eq!(t.len() + v.len(), st.pairs);
        assert!(st.pairs + st.dropped as usize + 3 * st.failed_samples as usize == 30);
        assert!(dir.join("validation-rdm").join("sample-000009.safetensors").exists() || st.failed_samples > 0);
        // Every pair carries its channel's symmetrised map, the φ ≥ 0 half, in f16: the held-out
        // sample 9 re-simulated (deterministic) gives the same map within f16 rounding.
        let maps = v.maps.as_ref().expect("version 2 shards carry maps");
        assert_eq!((maps.n_theta, maps.n_phi, maps.data.len()), (8, 16, v.len() * 8 * 8));
        assert!(t.maps.as_ref().is_some_and(|m| m.data.len() == t.len() * 64));
        if st.failed_samples == 0 {
            let again = run_sample(9, &s).unwrap();
            let sym = again.rdm.symmetrised();
            for (row, pair) in again.pairs.iter().enumerate() {
                let (stored, exact) = (maps.row(row), sym.data.index_axis(ndarray::Axis(0), pair.3));
                let (mut diff, mut norm) = (0.0, 0.0);
                for it in 0..8 {
                    for (k, ip) in (8..16).enumerate() {
                        let x = exact[[it, ip]];
                        diff += (stored[it * 8 + k] as f64 - x).powi(2);
                        norm += x * x;
                        assert!((stored[it * 8 + k] as f64 - x).abs() <= x.abs() / 2048.0 + 6e-8, "bin {it},{ip}: {} vs {x}", stored[it * 8 + k]);
                    }
                }
                assert!((diff / norm.max(1e-300)).sqrt() < 1e-3, "channel {}: f16 relative L2 {}", pair.3, (diff / norm).sqrt());
            }
        }
        // Resume: a complete shard is skipped.
        assert!(run_shard(&dir, 0, &s, &|| {}).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn f32_rounding_stays_inside_ranges() {
        let h = std::f64::consts::FRAC_PI_2;
        assert!((std::f32::consts::FRAC_PI_2 as f64) > h, "the trap this guards against");
        for v in [h, -h, h - 1e-9, 1.0, 0.0] {
            let x = f32_within(v, -h, h);
            assert!((x as f64).abs() <= h && ((x as f64) - v).abs() < 1e-6, "{v}: {x}");
        }
        assert_eq!(f32_within(5.0, 0.0, 4.0), 4.0);
    }

    #[test]
    fn cubic_absorption_concentrates_near_zero() {
        let range = PARAM_SPECS[5].domain.1;
        let frac = |a: Absorption| {
            (0..4000).filter(|&k| map_point_with(&sequence(k, 3), a).fiber.sigma_ca.0[1] < 0.01 * range).count() as f64 / 4000.0
        };
        assert!((frac(Absorption::Uniform) - 0.01).abs() < 0.005, "{}", frac(Absorption::Uniform));
        assert!((frac(Absorption::Cubic) - 0.215).abs() < 0.02, "{}", frac(Absorption::Cubic));
        // Everything else is the same point.
        let (u, c) = (map_point_with(&sequence(11, 3), Absorption::Uniform), map_point_with(&sequence(11, 3), Absorption::Cubic));
        assert_eq!((u.fiber.kappa, u.fiber.eta, u.rho, u.n, u.theta_i), (c.fiber.kappa, c.fiber.eta, c.rho, c.n, c.theta_i));
        assert!(c.fiber.sigma_ma <= u.fiber.sigma_ma);
    }

    #[test]
    fn sequence_is_deterministic_and_covers_the_domain() {
        assert_eq!(sequence(5, 1), sequence(5, 1));
        assert_ne!(sequence(5, 1), sequence(5, 2));
        let pts: Vec<SamplePoint> = (0..2000).map(|k| map_point(&sequence(k, 3))).collect();
        for p in &pts {
            p.fiber.validate().unwrap();
            assert!(p.fiber.in_domain());
            assert!(p.n >= 1 && p.n <= 1000 && p.rho >= RHO_DOMAIN.0 && p.rho <= RHO_DOMAIN.1);
            assert!(p.theta_i.abs() <= std::f64::consts::FRAC_PI_2);
        }
        // Stratification: every tenth of the θ_i range and of log N gets 10% ± 2%.
        for bin in 0..10 {
            let frac = pts.iter().filter(|p| (((p.theta_i / std::f64::consts::PI + 0.5) * 10.0) as usize).min(9) == bin).count() as f64 / 2000.0;
            assert!((frac - 0.1).abs() < 0.02, "θ bin {bin}: {frac}");
        }
        assert!(pts.iter().any(|p| p.n == 1) && pts.iter().any(|p| p.n > 700));
    }
}
