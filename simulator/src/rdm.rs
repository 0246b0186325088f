//! Radiance Distribution Maps: light transport through a bundle by random walk.
//!
//! Parallel light arrives from direction w_i = (cos θ_i, 0, sin θ_i) (bundle axis z), photons spread
//! uniformly over the bundle's width 2R. At every fiber hit the photon scatters with the
//! single-fiber far-field BCSDF, conditioned on the direction it came from, and continues from the
//! hit point (the far-field model is a point scatterer, so the photon does not re-hit the same fiber
//! at once). Exits are binned over (θ_r, φ) with φ relative to the source azimuth (φ = 0 is back
//! toward the light), as energy per solid angle, so `Σ rdm · dω` is the exitant fraction and a
//! lossless bundle gives `Σ rdm · dω + A_d = 1`. Photons that hit no fiber make the direct
//! transmission A_d and are kept out of the map.
//!
//! One random bundle is not symmetric in φ, but the aggregated model describes the expectation over
//! the random arrangement of fibers inside an aggregate. Photon k therefore walks in realisation
//! k mod K of K independently placed bundles.
//!
//! A map is an `ndarray` array [channel = 3, θ, φ] with its standard errors [θ, φ]: the shapes are
//! the resolution, with no separate bin counts to disagree with them.

use crate::bundle::Bundle;
use bcsdf::math::{PI, TAU, Vec3};
use bcsdf::sampling::Rng;
use bcsdf::{FurBcsdf, Rgb};
use ndarray::{Array2, Array3};
use rayon::prelude::*;

/// Map resolution and stopping rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RdmSettings {
    /// Bins uniform in θ_r over [−π/2, π/2].
    pub n_theta: usize,
    /// Bins uniform in φ over [−π, π).
    pub n_phi: usize,
    /// Path budget.
    pub max_rays: u64,
    /// Stop once the energy-weighted relative standard error of the bins falls under this.
    pub noise_target: f64,
    /// Photons per batch (the unit of parallel work and of the stopping check).
    pub batch: u64,
    /// Scattering events after which a photon is dropped (counted).
    pub max_bounces: u32,
    /// Stop after the batch in which the total number of fiber interactions passes this (bounds
    /// the cost of dense, large bundles where photons bounce hundreds of times).
    pub max_interactions: u64,
    pub seed: u64,
}

impl Default for RdmSettings {
    fn default() -> Self {
        Self { n_theta: 36, n_phi: 72, max_rays: 1 << 20, noise_target: 0.02, batch: 1 << 14, max_bounces: 100_000, max_interactions: u64::MAX, seed: 1 }
    }
}

/// Solid angle of a bin of row `it` of an `n_theta` × `n_phi` map (θ uniform over [−π/2, π/2],
/// φ over [−π, π)).
pub fn bin_solid_angle(n_theta: usize, n_phi: usize, it: usize) -> f64 {
    let dt = PI / n_theta as f64;
    let (a, b) = (-0.5 * PI + it as f64 * dt, -0.5 * PI + (it + 1) as f64 * dt);
    (b.sin() - a.sin()) * TAU / n_phi as f64
}

/// A simulated map.
#[derive(Clone, Debug, PartialEq)]
pub struct Rdm {
    /// [channel, θ, φ]: exitant energy per unit solid angle per unit incident energy.
    pub data: Array3<f64>,
    /// [θ, φ]: the standard error of the channel mean per bin (same (θ, φ) shape as `data`).
    pub std_err: Array2<f64>,
    /// Direct transmission: fraction of photons that hit no fiber.
    pub a_d: f64,
    pub rays: u64,
    /// Total fiber interactions.
    pub interactions: u64,
    /// Photons dropped at `max_bounces`.
    pub dropped: u64,
    pub theta_i: f64,
}

impl Rdm {
    /// A map of zeros (no rays) for light at `theta_i`.
    pub fn zeros(n_theta: usize, n_phi: usize, theta_i: f64) -> Self {
        Self {
            data: Array3::zeros((3, n_theta, n_phi)),
            std_err: Array2::zeros((n_theta, n_phi)),
            a_d: 0.0,
            rays: 0,
            interactions: 0,
            dropped: 0,
            theta_i,
        }
    }
    /// Bins in θ_r, uniform over [−π/2, π/2].
    pub fn n_theta(&self) -> usize {
        self.data.dim().1
    }
    /// Bins in φ, uniform over [−π, π).
    pub fn n_phi(&self) -> usize {
        self.data.dim().2
    }
    /// Solid angle of bin row `it`.
    pub fn bin_solid_angle(&self, it: usize) -> f64 {
        bin_solid_angle(self.n_theta(), self.n_phi(), it)
    }
    /// Centre (θ, φ) of bin (it, ip).
    pub fn bin_centre(&self, it: usize, ip: usize) -> (f64, f64) {
        (-0.5 * PI + (it as f64 + 0.5) * PI / self.n_theta() as f64, -PI + (ip as f64 + 0.5) * TAU / self.n_phi() as f64)
    }
    /// Exitant energy per channel, A_d excluded.
    pub fn energy(&self) -> Rgb {
        let mut e = Rgb::ZERO;
        for it in 0..self.n_theta() {
            let w = self.bin_solid_angle(it);
            for ip in 0..self.n_phi() {
                for c in 0..3 {
                    e.0[c] += self.data[[c, it, ip]] * w;
                }
            }
        }
        e
    }
    /// The map averaged with its mirror image φ → −φ. A bundle's expected RDM is symmetric in φ
    /// (the placement statistics and the light are), so the average estimates the same map with
    /// half the variance; standard errors are combined accordingly. The arrays returned are in
    /// standard (row-major) layout.
    pub fn symmetrised(&self) -> Rdm {
        let np = self.n_phi();
        let (d, se) = (&self.data, &self.std_err);
        Rdm {
            data: Array3::from_shape_fn(d.raw_dim(), |(c, it, ip)| 0.5 * (d[[c, it, ip]] + d[[c, it, np - 1 - ip]])),
            std_err: Array2::from_shape_fn(se.raw_dim(), |(it, ip)| {
                0.5 * (se[[it, ip]].powi(2) + se[[it, np - 1 - ip]].powi(2)).sqrt()
            }),
            a_d: self.a_d,
            rays: self.rays,
            interactions: self.interactions,
            dropped: self.dropped,
            theta_i: self.theta_i,
        }
    }
    /// Energy-weighted mean relative standard error.
    pub fn noise(&self) -> f64 {
        let (mut se, mut tot) = (0.0, 0.0);
        for it in 0..self.n_theta() {
            let w = self.bin_solid_angle(it);
            for ip in 0..self.n_phi() {
                let d = |c: usize| self.data[[c, it, ip]];
                se += self.std_err[[it, ip]] * w;
                tot += (d(0) + d(1) + d(2)) / 3.0 * w;
            }
        }
        if tot > 0.0 { se / tot } else { f64::INFINITY }
    }
}

/// The channel mean of a [channel = 3, θ, φ] map, [θ, φ].
pub fn channel_mean(m: &Array3<f64>) -> Array2<f64> {
    // Written out rather than `mean_axis`: the sum order (r + g + b) / 3 is the one the PNGs were made with.
    Array2::from_shape_fn((m.dim().1, m.dim().2), |(it, ip)| (m[[0, it, ip]] + m[[1, it, ip]] + m[[2, it, ip]]) / 3.0)
}

#[derive(Clone, Debug)]
struct Tally {
    /// [channel, θ, φ]: summed throughput of the photons leaving through each bin.
    sum: Array3<f64>,
    /// [θ, φ]: summed squared channel-mean throughput.
    sum_sq: Array2<f64>,
    direct: u64,
    rays: u64,
    interactions: u64,
    dropped: u64,
}

impl Tally {
    fn new(n_theta: usize, n_phi: usize) -> Self {
        Self { sum: Array3::zeros((3, n_theta, n_phi)), sum_sq: Array2::zeros((n_theta, n_phi)), direct: 0, rays: 0, interactions: 0, dropped: 0 }
    }
    fn merge(&mut self, o: &Tally) {
        self.sum += &o.sum;
        self.sum_sq += &o.sum_sq;
        self.direct += o.direct;
        self.rays += o.rays;
        self.interactions += o.interactions;
        self.dropped += o.dropped;
    }
}

/// World direction (bundle axis z) ↔ fiber-local frame (tangent +x).
fn to_local(d: Vec3) -> Vec3 {
    Vec3::new(d.z, d.x, d.y)
}
fn to_world(l: Vec3) -> Vec3 {
    Vec3::new(l.y, l.z, l.x)
}

fn trace(fiber: &FurBcsdf, bundles: &[Bundle], theta_i: f64, s: &RdmSettings, ray: u64, t: &mut Tally) {
    let bundle = &bundles[(ray % bundles.len() as u64) as usize];
    let mut rng = Rng::for_stream(s.seed, ray);
    let r = bundle.radius;
    let w_src = Vec3::new(theta_i.cos(), 0.0, theta_i.sin());
    let mut d = -w_src;
    let mut p = [r + 1.0, r * (2.0 * rng.uniform() - 1.0)];
    let mut current: Option<usize> = None;
    let mut throughput = Rgb::ONE;
    t.rays += 1;
    let mut bounces = 0u32;
    loop {
        let d2 = [d.x, d.y];
        let len = (d2[0] * d2[0] + d2[1] * d2[1]).sqrt();
        let hit = if len > 1e-12 { bundle.intersect(p, [d2[0] / len, d2[1] / len], current) } else { None };
        let Some((j, dist)) = hit else {
            if bounces == 0 {
                t.direct += 1;
                return;
            }
            let theta = d.z.clamp(-1.0, 1.0).asin();
            let phi = d.y.atan2(d.x);
            let it = (((theta + 0.5 * PI) / PI * s.n_theta as f64) as usize).min(s.n_theta - 1);
            let ip = (((phi + PI) / TAU * s.n_phi as f64) as usize).min(s.n_phi - 1);
            for c in 0..3 {
                t.sum[[c, it, ip]] += throughput.0[c];
            }
            t.sum_sq[[it, ip]] += throughput.mean() * throughput.mean();
            return;
        };
        bounces += 1;
        t.interactions += 1;
        if bounces > s.max_bounces {
            t.dropped += 1;
            return;
        }
        let u = [d2[0] / len, d2[1] / len];
        p = [p[0] + u[0] * dist, p[1] + u[1] * dist];
        current = Some(j);
        let frame = fiber.prepare(to_local(-d));
        let Some(smp) = frame.sample(rng.uniform4()) else { return };
        throughput *= smp.weight();
        d = to_world(smp.wi);
        // Russian roulette once the photon carries little energy (unbiased: survivors are boosted).
        let m = throughput.max_channel();
        if m < 0.05 {
            let q = m / 0.05;
            if rng.uniform() >= q {
                return;
            }
            throughput = throughput / q;
        }
    }
}

/// Simulates the map of `fiber` in the bundle `realisations` (one statistic, several random
/// placements) for light at longitudinal angle `theta_i`, in batches until the noise target or the
/// ray budget; `progress` is called with (rays so far, noise).
pub fn simulate(fiber: &FurBcsdf, realisations: &[Bundle], theta_i: f64, s: &RdmSettings, mut progress: impl FnMut(u64, f64)) -> Rdm {
    assert!(!realisations.is_empty(), "at least one bundle realisation");
    let mut total = Tally::new(s.n_theta, s.n_phi);
    let mut next_ray = 0u64;
    let chunk = 1024u64;
    loop {
        let batch = s.batch.min(s.max_rays - next_ray);
        let chunks: Vec<u64> = (0..batch.div_ceil(chunk)).map(|k| next_ray + k * chunk).collect();
        let end = next_ray + batch;
        let parts: Vec<Tally> = chunks
            .par_iter()
            .map(|&first| {
                let mut t = Tally::new(s.n_theta, s.n_phi);
                for ray in first..(first + chunk).min(end) {
                    trace(fiber, realisations, theta_i, s, ray, &mut t);
                }
                t
            })
            .collect();
        for p in &parts {
            total.merge(p);
        }
        next_ray = end;
        let rdm = finish(&total, s, theta_i);
        let noise = rdm.noise();
        progress(next_ray, noise);
        if noise <= s.noise_target || next_ray >= s.max_rays || total.interactions >= s.max_interactions {
            return rdm;
        }
    }
}

fn finish(t: &Tally, s: &RdmSettings, theta_i: f64) -> Rdm {
    let n = t.rays.max(1) as f64;
    let mut rdm = Rdm {
        a_d: t.direct as f64 / n,
        rays: t.rays,
        interactions: t.interactions,
        dropped: t.dropped,
        ..Rdm::zeros(s.n_theta, s.n_phi, theta_i)
    };
    for it in 0..s.n_theta {
        let w = rdm.bin_solid_angle(it);
        for ip in 0..s.n_phi {
            let sum = |c: usize| t.sum[[c, it, ip]];
            for c in 0..3 {
                rdm.data[[c, it, ip]] = sum(c) / n / w;
            }
            let mean = (sum(0) + sum(1) + sum(2)) / 3.0 / n;
            let var = (t.sum_sq[[it, ip]] / n - mean * mean).max(0.0);
            rdm.std_err[[it, ip]] = (var / n).sqrt() / w;
        }
    }
    rdm
}

/// Writes an RDM as safetensors: `rdm` f32 [3, n_theta, n_phi], `std_err` f32 [n_theta, n_phi],
/// metadata `format`, `version`, `info` (JSON: fiber, bundle, θ_i, A_d, rays, …).
pub fn write(path: &std::path::Path, rdm: &Rdm, info: &serde_json::Value) -> anyhow::Result<()> {
    use safetensors::tensor::{Dtype, TensorView};
    // `iter` visits elements in logical row-major order whatever the memory layout, which is the
    // file's order.
    let to_bytes = |v: &mut dyn Iterator<Item = &f64>| v.flat_map(|&x| (x as f32).to_le_bytes()).collect::<Vec<u8>>();
    let data = to_bytes(&mut rdm.data.iter());
    let se = to_bytes(&mut rdm.std_err.iter());
    let views = vec![
        ("rdm".to_string(), TensorView::new(Dtype::F32, rdm.data.shape().to_vec(), &data)?),
        ("std_err".to_string(), TensorView::new(Dtype::F32, rdm.std_err.shape().to_vec(), &se)?),
    ];
    let mut md = std::collections::HashMap::new();
    md.insert("format".to_string(), "furlod-rdm".to_string());
    md.insert("version".to_string(), "1".to_string());
    md.insert("info".to_string(), info.to_string());
    let bytes = safetensors::serialize(views, Some(md))?;
    Ok(bcsdf::io::write_atomic(path, &bytes)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::Placement;
    use bcsdf::FiberParams;

    fn quick() -> RdmSettings {
        RdmSettings { max_rays: 40_000, batch: 20_000, noise_target: 0.0, ..Default::default() }
    }

    #[test]
    fn lossless_bundle_conserves_energy() {
        let fiber = FurBcsdf::new(FiberParams::preset("lossless").unwrap());
        for (n, rho, theta) in [(1, 0.3, 0.0), (30, 0.3, -0.6), (200, 0.5, 1.2)] {
            let b = [Bundle::generate(n, rho, Placement::Uniform, 2).unwrap()];
            let rdm = simulate(&fiber, &b, theta, &quick(), |_, _| {});
            let e = rdm.energy();
            for c in 0..3 {
                assert!((e.0[c] + rdm.a_d - 1.0).abs() < 0.01, "N {n}: {} + {}", e.0[c], rdm.a_d);
            }
            assert_eq!(rdm.dropped, 0);
        }
    }

    #[test]
    fn rdm_is_symmetric_in_phi() {
        let fiber = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
        let b: Vec<Bundle> = (0..16).map(|k| Bundle::generate(50, 0.3, Placement::Uniform, 5 + k).unwrap()).collect();
        let s = RdmSettings { n_theta: 12, n_phi: 24, max_rays: 80_000, batch: 40_000, noise_target: 0.0, ..Default::default() };
        let rdm = simulate(&fiber, &b, 0.3, &s, |_, _| {});
        // Compare the halves φ < 0 and φ > 0 row by row, within 5 standard errors.
        let (mut worst, mut count) = (0.0f64, 0);
        for it in 0..s.n_theta {
            for ip in 0..s.n_phi / 2 {
                let (a, bb) = ([it, ip], [it, s.n_phi - 1 - ip]);
                let mean = |[it, ip]: [usize; 2]| (rdm.data[[0, it, ip]] + rdm.data[[1, it, ip]] + rdm.data[[2, it, ip]]) / 3.0;
                let se = (rdm.std_err[a].powi(2) + rdm.std_err[bb].powi(2)).sqrt();
                if se > 0.0 {
                    worst = worst.max((mean(a) - mean(bb)).abs() / se);
                    count += 1;
                }
            }
        }
        assert!(count > 50 && worst < 5.0, "asymmetry {worst:.2} σ over {count} bin pairs");
    }

    #[test]
    fn single_fiber_bundle_reproduces_the_fiber_albedo() {
        // N = 1 at the fiber's own radius (ρ = 1 is not a packing; use the tightest disk): every
        // photon that hits scatters exactly once, so the exitant energy is the fiber's mean albedo.
        let fiber = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
        let b = [Bundle::generate(1, 0.7, Placement::Uniform, 1).unwrap()];
        let rdm = simulate(&fiber, &b, 0.4, &quick(), |_, _| {});
        assert!(rdm.interactions as f64 / rdm.rays as f64 > 0.8);
        let hit = 1.0 - rdm.a_d;
        let albedo = fiber.prepare(to_local(Vec3::new(0.4f64.cos(), 0.0, 0.4f64.sin()))).albedo();
        let e = rdm.energy();
        for c in 0..3 {
            assert!((e.0[c] / hit - albedo.0[c]).abs() < 0.02 * albedo.0[c], "{} vs {}", e.0[c] / hit, albedo.0[c]);
        }
    }
}
