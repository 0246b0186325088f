//! Brute-force physical ground truth for one fur fiber: a 3D Monte Carlo of a parallel beam on a
//! smooth, infinite double cylinder, binned like the single-fiber BCSDF so the two can be compared
//! ([`compare`]; `simulator fiber`).
//!
//! The fiber (unit radius, tangent +x, the BCSDF's local frame) has a cortex that absorbs σ_c,a per
//! unit 3D path length and per channel, a concentric medulla of radius κ (index-matched: no
//! refraction at r = κ) that scatters σ_m,s with Henyey–Greenstein g and absorbs σ_m,a, and an outer
//! dielectric boundary of index η whose normal is tilted by the cuticle scale angle α along the axis
//! (n = cos α r̂ + sin α x̂, the tilt that puts the model's R lobe at 2α − θ_i). At every boundary hit
//! the photon is reflected with probability f (unpolarised: the polarisations are averaged at each
//! event, as the model does) or refracted by Snell's law in 3D. With [`Boundary::Cuticle`] f is the
//! model's layered-cuticle reflectance at the local angle (the cosine outside the fiber, by Snell,
//! for hits from inside, total internal reflection included), so the boundary is the model's; with
//! [`Boundary::Dielectric`] it is a single dielectric interface ([`Boundary::ModelExit`] is a
//! diagnostic that reproduces the medulla tables' own exit, the model's assumption until 2026-12-24).
//!
//! Light arrives from ω_i = (sin θ_i, cos θ_i, 0) (pointing toward the light, azimuth 0) at offsets
//! h uniform in [−1, 1], the far-field flux per unit width. Absorption and the medulla's σ_m,a are
//! carried as per-channel weights (exact expectations); Russian roulette (unbiased: survivors are
//! re-weighted) only ends low-weight paths. Every exitant photon is classified by the model's lobe
//! bookkeeping (`docs/single-fiber-model.md`, "Energy split per node") so per-lobe energies can be
//! compared, and the exit directions are binned in (sin θ, φ) with φ relative to the incident
//! azimuth (0 = back toward the light), equal solid angle per bin.
//!
//! Invariant: with no absorption every photon's weight stays 1 and leaves the fiber unless it is
//! dropped at [`MAX_EVENTS`] (counted), so the exitant energy is 1 within Monte Carlo noise.

pub mod compare;

use crate::medulla::sample_hg;
use bcsdf::azimuthal::sample_wrapped_gaussian;
use bcsdf::fresnel::{cos_outside, cuticle_reflectance, fresnel_sp, refract};
use bcsdf::fur::{radial, reflect_off_facet, refract_through_facet};
use bcsdf::longitudinal::{Longitudinal, fur_lobe_width, r_cone_sin};
use bcsdf::math::{PI, TAU, safe_sqrt, wrap_angle};
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, Lobe, ParamError, Rgb, Vec3};
use rayon::prelude::*;
use thiserror::Error;

/// Paths with more events (boundary hits plus scatterings) are dropped and their weight counted.
pub const MAX_EVENTS: u32 = 2_000;
/// Below this channel maximum a path plays Russian roulette (survival ½, weight doubled).
const ROULETTE_WEIGHT: f64 = 1e-3;
/// Photons per random stream (the unit of parallel work; results do not depend on the threads).
const CHUNK: u64 = 1 << 15;

/// The outer boundary's reflectance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Boundary {
    /// The model's layered cuticle (`bcsdf::fresnel::cuticle_reflectance` with `layers`).
    Cuticle,
    /// One dielectric interface (unpolarised Fresnel; `layers` is ignored).
    Dielectric,
    /// A diagnostic, not physics: the cuticle, except that light which has scattered in the
    /// medulla leaves at its next boundary hit unreflected and unrefracted, the medulla tables'
    /// exit directions as they are (what the model's scattered lobes were until 2026-12-24, when
    /// they learnt the way out: `docs/single-fiber-model.md`, "The scattered light's way out").
    ModelExit,
}

/// Why a simulation was refused.
#[derive(Debug, Error, PartialEq)]
pub enum FiberError {
    #[error(transparent)]
    Params(#[from] ParamError),
    #[error("θ_i = {0} must lie in [-π/2, π/2] (radians)")]
    Angle(f64),
    #[error("the map needs at least 2 × 2 bins, got {0} × {1}")]
    Bins(usize, usize),
    #[error("at least one photon is needed")]
    NoPhotons,
}

/// One simulation's settings.
#[derive(Clone, Copy, Debug)]
pub struct FiberSettings {
    /// Incident longitudinal angle (radians).
    pub theta_i: f64,
    pub photons: u64,
    pub seed: u64,
    /// Bins uniform in sin θ over [−1, 1] and in φ over [−π, π).
    pub n_sin: usize,
    pub n_phi: usize,
    pub boundary: Boundary,
    /// Convolve the unscattered lobes with the model's roughness kernels (see [`blur`]).
    pub blur: bool,
}

impl Default for FiberSettings {
    fn default() -> Self {
        Self { theta_i: 0.0, photons: 1 << 20, seed: 1, n_sin: 40, n_phi: 72, boundary: Boundary::Cuticle, blur: true }
    }
}

/// The exitant distribution of one case: energy per bin as a fraction of the incident flux, kept in
/// two independent halves (even and odd random streams) for the noise estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct FiberMap {
    pub n_sin: usize,
    pub n_phi: usize,
    /// Row-major [sin θ bin][φ bin], each half normalised by its own photon count.
    pub halves: [Vec<Rgb>; 2],
    /// Photons in each half.
    pub half_photons: [u64; 2],
    /// Exitant energy per lobe class, in [`Lobe::ALL`] order.
    pub lobe_energy: [Rgb; 6],
    /// The full estimate split by [`LobeGroup`] (row-major like the halves, per incident photon):
    /// where in the map each kind of light lands, so an error can be traced to its lobes.
    pub groups: [Vec<Rgb>; LobeGroup::COUNT],
    pub photons: u64,
    /// Standard error of the total exitant energy, from the spread of the per-stream totals.
    pub energy_se: Rgb,
    /// Weight of the paths dropped at [`MAX_EVENTS`] (fraction of the incident flux).
    pub dropped: Rgb,
    /// Grazing boundary events on the scales: a facet met from behind (reflected totally), or a
    /// tilted-normal result on the wrong side of the geometric surface (resolved with the
    /// untilted normal).
    pub fixups: u64,
}

impl FiberMap {
    /// The full estimate (the halves weighted by their photon counts), energy per bin.
    pub fn energy(&self) -> Vec<Rgb> {
        let n = self.half_photons.map(|c| c as f64);
        let (w0, w1) = (n[0] / (n[0] + n[1]), n[1] / (n[0] + n[1]));
        self.halves[0].iter().zip(&self.halves[1]).map(|(&a, &b)| a * w0 + b * w1).collect()
    }

    /// Total exitant energy per channel.
    pub fn total(&self) -> Rgb {
        self.energy().iter().fold(Rgb::ZERO, |a, &b| a + b)
    }

    /// Solid angle of one bin.
    pub fn bin_solid_angle(&self) -> f64 {
        2.0 / self.n_sin as f64 * TAU / self.n_phi as f64
    }

    /// Bin of a direction (fiber frame, φ relative to the incident azimuth 0).
    pub fn bin(&self, w: Vec3) -> usize {
        bin_of(self.n_sin, self.n_phi, w.x, w.z.atan2(w.y))
    }
}

fn bin_of(n_sin: usize, n_phi: usize, sin_t: f64, phi: f64) -> usize {
    let i = (((sin_t + 1.0) * 0.5 * n_sin as f64) as usize).min(n_sin - 1);
    let j = (((wrap_angle(phi) + PI) / TAU * n_phi as f64) as usize).min(n_phi - 1);
    i * n_phi + j
}

/// Reflectance of the boundary for a photon meeting it at `cos_out`, the cosine of the angle to the
/// normal measured outside the fiber (0 for total internal reflection).
fn reflectance(boundary: Boundary, cos_out: f64, p: &FiberParams) -> f64 {
    match boundary {
        Boundary::Cuticle | Boundary::ModelExit => cuticle_reflectance(cos_out, p.eta, p.layers),
        Boundary::Dielectric => {
            let (rs, rp) = fresnel_sp(cos_out, p.eta);
            0.5 * (rs + rp)
        }
    }
}

/// Reflectance for a photon meeting the boundary from inside at `cos_in` to the normal: the
/// reflectance at the outside angle by Snell's law, 1 beyond the critical angle (the grazing
/// reflectance is exactly 1).
fn reflectance_inside(boundary: Boundary, cos_in: f64, p: &FiberParams) -> f64 {
    reflectance(boundary, cos_outside(cos_in, p.eta), p)
}

/// Distance from `p` along `d` to the cylinder of radius `r` (axis x) when leaving it from inside
/// or on it (the far root).
fn exit_distance(p: Vec3, d: Vec3, r: f64) -> f64 {
    let a = d.y * d.y + d.z * d.z;
    if a < 1e-300 {
        return f64::INFINITY;
    }
    let b = p.y * d.y + p.z * d.z;
    let c = (p.y * p.y + p.z * p.z - r * r).min(0.0);
    ((-b + safe_sqrt(b * b - a * c)) / a).max(0.0)
}

/// Distance from `p` (outside the cylinder of radius `r`) along `d` to where it enters, if it does.
fn entry_distance(p: Vec3, d: Vec3, r: f64) -> Option<f64> {
    let a = d.y * d.y + d.z * d.z;
    if a < 1e-300 {
        return None;
    }
    let b = p.y * d.y + p.z * d.z;
    let c = p.y * p.y + p.z * p.z - r * r;
    let disc = b * b - a * c;
    if b >= 0.0 || disc <= 0.0 {
        return None;
    }
    let t = c / (-b + disc.sqrt());
    (t >= 0.0).then_some(t)
}

/// Puts `p` exactly on the cylinder of radius `r`.
fn snap(p: Vec3, r: f64) -> Vec3 {
    let n = radial(p);
    Vec3::new(p.x, n.y * r, n.z * r)
}

/// The lobes a departure is traced to: the same classes on both sides of the comparison (the
/// simulator's bookkeeping, [`classify`], and the model's lobes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LobeGroup {
    /// R, TT, TRT: light that never scattered and left within two internal segments.
    Unscattered = 0,
    /// TT^s, TRT^s: light whose first scattering was in the first or second segment.
    Scattered = 1,
    /// Everything else (the model's residual lobe).
    Residual = 2,
}

impl LobeGroup {
    pub const COUNT: usize = 3;
    pub const ALL: [LobeGroup; 3] = [LobeGroup::Unscattered, LobeGroup::Scattered, LobeGroup::Residual];

    pub fn of(lobe: Lobe) -> Self {
        match lobe {
            Lobe::R | Lobe::TT | Lobe::TRT => Self::Unscattered,
            Lobe::TTs | Lobe::TRTs => Self::Scattered,
            Lobe::Residual => Self::Residual,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Unscattered => "unscattered",
            Self::Scattered => "scattered",
            Self::Residual => "residual",
        }
    }
}

/// How one photon left the fiber.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exit {
    pub dir: Vec3,
    /// Where it left: on the outer boundary (radius 1).
    pub pos: Vec3,
    pub weight: Rgb,
    pub lobe: Lobe,
    /// Internal segments between entering and leaving (0 for R): the order p of an unscattered path.
    pub segments: u32,
    /// Whether the photon scattered in the medulla.
    pub scattered: bool,
}

/// Result of [`trace`]: left the fiber, or dropped at the event cap / by roulette.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    Exit(Exit),
    Dropped(Rgb),
    Killed,
}

fn classify(segments: u32, first_scatter: Option<u32>) -> Lobe {
    match (segments, first_scatter) {
        (0, _) => Lobe::R,
        (1, None) => Lobe::TT,
        (2, None) => Lobe::TRT,
        (_, Some(1)) => Lobe::TTs,
        (_, Some(2)) => Lobe::TRTs,
        _ => Lobe::Residual,
    }
}

/// Traces one photon entering at offset `h` ∈ [−1, 1] from θ_i; `fixups` counts grazing
/// tilted-normal events. Parameters must be valid.
pub fn trace(p: &FiberParams, boundary: Boundary, theta_i: f64, h: f64, rng: &mut Rng, fixups: &mut u64) -> Outcome {
    let (st, ct) = theta_i.sin_cos();
    let (sa, ca) = p.alpha.sin_cos();
    let h = h.clamp(-1.0, 1.0);
    let mut d = Vec3::new(-st, -ct, 0.0);
    let mut pos = Vec3::new(0.0, safe_sqrt(1.0 - h * h), h);
    let mut w = Rgb::ONE;
    let scatters = p.has_medulla();
    let tilted = |r: Vec3| r * ca + Vec3::X * sa;

    // The first hit, from outside. A facet met from behind (the tilted normal faces away from the
    // light: grazing offsets, or within α of the poles) reflects all of it, the grazing limit of
    // Fresnel, so that reflectances stay continuous across it (the model's rule, bcsdf `facets`).
    let r = radial(pos);
    let n = tilted(r);
    if -d.dot(n) <= 0.0 {
        *fixups += 1;
    }
    let cos_in = (-d.dot(n)).max(0.0);
    if rng.uniform() < reflectance(boundary, cos_in, p) {
        let (out, fixed) = reflect_off_facet(d, n, cos_in, r);
        *fixups += fixed as u64;
        return Outcome::Exit(Exit { dir: out.normalized(), pos, weight: w, lobe: Lobe::R, segments: 0, scattered: false });
    }
    let (t, fixed) = refract_through_facet(d, n, r, 1.0 / p.eta);
    *fixups += fixed as u64;
    d = t;

    let mut segments = 1u32;
    let mut first_scatter = None;
    let mut in_medulla = false;
    let mut events = 0u32;
    loop {
        events += 1;
        if events > MAX_EVENTS {
            return Outcome::Dropped(w);
        }
        if w.max_channel() < ROULETTE_WEIGHT {
            if rng.uniform() < 0.5 {
                return Outcome::Killed;
            }
            w *= 2.0;
        }
        if in_medulla {
            let wall = exit_distance(pos, d, p.kappa);
            let free = if scatters { -(1.0 - rng.uniform()).ln() / p.sigma_ms } else { f64::INFINITY };
            let t = free.min(wall);
            pos += d * t;
            w *= (-p.sigma_ma * t).exp();
            if free < wall {
                first_scatter.get_or_insert(segments);
                d = sample_hg(d, p.g, rng.uniform(), rng.uniform());
            } else {
                pos = snap(pos, p.kappa);
                in_medulla = false;
            }
            continue;
        }
        let wall = exit_distance(pos, d, 1.0);
        let to_medulla = if p.kappa > 0.0 { entry_distance(pos, d, p.kappa).filter(|&t| t < wall) } else { None };
        let t = to_medulla.unwrap_or(wall);
        pos += d * t;
        w *= (p.sigma_ca * -t).exp();
        if to_medulla.is_some() {
            pos = snap(pos, p.kappa);
            in_medulla = true;
            continue;
        }
        // At the outer boundary, from inside.
        pos = snap(pos, 1.0);
        if boundary == Boundary::ModelExit && first_scatter.is_some() {
            return Outcome::Exit(Exit { dir: d, pos, weight: w, lobe: classify(segments, first_scatter), segments, scattered: true });
        }
        let r = radial(pos);
        let n = tilted(r);
        if d.dot(n) <= 0.0 {
            // A facet met from behind, from inside: reflected totally, as from outside.
            *fixups += 1;
        }
        let cos_in = d.dot(n).clamp(0.0, 1.0);
        if rng.uniform() < reflectance_inside(boundary, cos_in, p) {
            let (back, fixed) = reflect_off_facet(d, -n, cos_in, -r);
            *fixups += fixed as u64;
            d = back.normalized();
            segments += 1;
            continue;
        }
        // The fallback is only reachable through the tilt at grazing angles.
        let (out, fixed) = refract_through_facet(d, -n, -r, p.eta);
        *fixups += fixed as u64;
        return Outcome::Exit(Exit { dir: out, pos, weight: w, lobe: classify(segments, first_scatter), segments, scattered: first_scatter.is_some() });
    }
}

/// Follows light that left the medulla and met the boundary from inside (an [`Exit`] of
/// [`Boundary::ModelExit`]) through the boundary exactly, for an untilted fiber (α = 0): at each
/// hit the share 1 − F leaves, refracted, and is handed to `visit` with its weight; the rest is
/// reflected and crosses cortex, medulla and cortex again to the next hit, and what scatters in the
/// medulla on the way is not followed but summed into the returned weight (the re-scattered share,
/// per channel). A diagnostic of the model's exit assumptions (`docs/single-fiber-model.md`,
/// "Where the error is"), not part of [`trace`].
pub fn follow_exit(p: &FiberParams, e: &Exit, mut visit: impl FnMut(Vec3, Rgb)) -> Rgb {
    let sigma_t = p.sigma_ms + p.sigma_ma;
    let albedo = if sigma_t > 0.0 { p.sigma_ms / sigma_t } else { 0.0 };
    let (mut d, mut pos, mut w) = (e.dir, snap(e.pos, 1.0), e.weight);
    let mut rescattered = Rgb::ZERO;
    for _ in 0..MAX_EVENTS {
        let n = radial(pos);
        let cos_in = d.dot(n).clamp(0.0, 1.0);
        let f = reflectance_inside(Boundary::Cuticle, cos_in, p);
        if f < 1.0 {
            if let Some(out) = refract(d, -n, p.eta) {
                visit(out, w * (1.0 - f));
            }
        }
        d = (d - n * (2.0 * cos_in)).normalized();
        // In to the medulla (if the chord meets it), through it, and out to the next hit.
        let wall = exit_distance(pos, d, 1.0);
        let (to_medulla, medulla) = match (p.kappa > 0.0).then(|| entry_distance(pos, d, p.kappa)).flatten() {
            Some(t) => (t, exit_distance(pos + d * t, d, p.kappa)),
            None => (wall, 0.0),
        };
        let a_in = (p.sigma_ca * -to_medulla).exp();
        let through = (-sigma_t * medulla).exp();
        rescattered += w * f * a_in * (albedo * (1.0 - through));
        w = w * f * (p.sigma_ca * -(wall - medulla)).exp() * through;
        pos = snap(pos + d * wall, 1.0);
        if w.max_channel() < 1e-9 * e.weight.max_channel() {
            break;
        }
    }
    rescattered
}

/// Convolves an unscattered exit direction with the model's roughness kernel of its lobe (the
/// widths `docs/single-fiber-model.md` gives the model's lobes, [`fur_lobe_width`]): a wrapped
/// Gaussian around its φ (β_n √(p+1)), then a vMF latitude draw around its θ with the lobe's
/// width at the blurred φ. For R, whose cone centre the model moves with φ when the scales are
/// tilted ([`r_cone_sin`]), the centre moves along that cone with the blur. Light arrives from
/// latitude `theta_i`. Scattered light is left as it is (the model's scattered lobes have no
/// roughness). Returns (sin θ, φ).
pub fn blur(e: &Exit, p: &FiberParams, theta_i: f64, rng: &mut Rng) -> (f64, f64) {
    let sin_t = e.dir.x.clamp(-1.0, 1.0);
    let phi = e.dir.z.atan2(e.dir.y);
    if e.scattered || matches!(e.lobe, Lobe::TTs | Lobe::TRTs) {
        return (sin_t, phi);
    }
    let (u1, u2) = (rng.uniform(), rng.uniform());
    let u = rng.uniform().clamp(1e-300, 1.0 - 1e-16);
    let width_n = p.beta_n * ((e.segments + 1) as f64).sqrt();
    let blurred = wrap_angle(phi + sample_wrapped_gaussian(u, width_n));
    // The model's R lobe has its longitudinal width at the azimuth it is evaluated at, so the
    // width is taken after the azimuthal blur (taking it before made the forward R cone of dark
    // fur 12 % too wide in θ: 0.063 of rel-L2 beyond noise where the model is exact).
    let width_m = fur_lobe_width(e.lobe, p.beta_m, blurred).expect("an unscattered lobe");
    let centre = if e.lobe == Lobe::R {
        let (so, co) = theta_i.sin_cos();
        let cone = |phi: f64| r_cone_sin(so, co, p.alpha.sin_cos(), (0.5 * phi).cos());
        (sin_t + cone(blurred) - cone(phi)).clamp(-1.0, 1.0)
    } else {
        sin_t
    };
    (Longitudinal::new(centre, width_m).sample(u1, u2), blurred)
}

/// Runs `s.photons` photons for `params` (validated first) and bins them. Deterministic per seed
/// and independent of the number of threads.
pub fn simulate(params: &FiberParams, s: &FiberSettings) -> Result<FiberMap, FiberError> {
    params.validate()?;
    if s.theta_i.is_nan() || s.theta_i.abs() > 0.5 * PI {
        return Err(FiberError::Angle(s.theta_i));
    }
    if s.n_sin < 2 || s.n_phi < 2 {
        return Err(FiberError::Bins(s.n_sin, s.n_phi));
    }
    if s.photons == 0 {
        return Err(FiberError::NoPhotons);
    }
    let chunks = s.photons.div_ceil(CHUNK);
    let nb = s.n_sin * s.n_phi;
    struct Part {
        map: Vec<Rgb>,
        groups: [Vec<Rgb>; LobeGroup::COUNT],
        lobes: [Rgb; 6],
        dropped: Rgb,
        fixups: u64,
        photons: u64,
    }
    let parts: Vec<Part> = (0..chunks)
        .into_par_iter()
        .map(|k| {
            let mut rng = Rng::for_stream(s.seed, k);
            let mut part = Part {
                map: vec![Rgb::ZERO; nb],
                groups: std::array::from_fn(|_| vec![Rgb::ZERO; nb]),
                lobes: [Rgb::ZERO; 6],
                dropped: Rgb::ZERO,
                fixups: 0,
                photons: 0,
            };
            let n = CHUNK.min(s.photons - k * CHUNK);
            for _ in 0..n {
                part.photons += 1;
                let h = 2.0 * rng.uniform() - 1.0;
                match trace(params, s.boundary, s.theta_i, h, &mut rng, &mut part.fixups) {
                    Outcome::Exit(e) => {
                        let (sin_t, phi) = if s.blur { blur(&e, params, s.theta_i, &mut rng) } else { (e.dir.x, e.dir.z.atan2(e.dir.y)) };
                        let bin = bin_of(s.n_sin, s.n_phi, sin_t, phi);
                        part.map[bin] += e.weight;
                        part.groups[LobeGroup::of(e.lobe) as usize][bin] += e.weight;
                        part.lobes[e.lobe as usize] += e.weight;
                    }
                    Outcome::Dropped(w) => part.dropped += w,
                    Outcome::Killed => {}
                }
            }
            part
        })
        .collect();
    // Standard error of the total from the per-stream totals (weighted by their photon counts).
    let totals: Vec<(f64, Rgb)> = parts.iter().map(|p| (p.photons as f64, p.map.iter().fold(Rgb::ZERO, |a, &b| a + b))).collect();
    let grand = totals.iter().fold(Rgb::ZERO, |a, t| a + t.1) * (1.0 / s.photons as f64);
    // Per-photon variance σ² ≈ Σ n_k (ē_k − ē)² / (K − 1) over the K streams; s.e. = σ / √N.
    let energy_se = if totals.len() > 1 {
        let var = totals.iter().fold(Rgb::ZERO, |a, (n, t)| {
            let d = *t * (1.0 / n) - grand;
            a + d * d * *n
        }) * (1.0 / (totals.len() - 1) as f64);
        var.map(|v| (v / s.photons as f64).sqrt())
    } else {
        Rgb::ZERO
    };
    let mut halves = [vec![Rgb::ZERO; nb], vec![Rgb::ZERO; nb]];
    let mut counts = [0u64; 2];
    let (mut lobes, mut dropped, mut fixups) = ([Rgb::ZERO; 6], Rgb::ZERO, 0);
    let mut groups: [Vec<Rgb>; LobeGroup::COUNT] = std::array::from_fn(|_| vec![Rgb::ZERO; nb]);
    for (k, part) in parts.iter().enumerate() {
        let half = k % 2;
        counts[half] += part.photons;
        for (a, &b) in halves[half].iter_mut().zip(&part.map) {
            *a += b;
        }
        for (a, &b) in lobes.iter_mut().zip(&part.lobes) {
            *a += b;
        }
        for (g, pg) in groups.iter_mut().zip(&part.groups) {
            for (a, &b) in g.iter_mut().zip(pg) {
                *a += b;
            }
        }
        dropped += part.dropped;
        fixups += part.fixups;
    }
    // A single stream leaves the odd half empty: then both halves are that stream (no noise
    // estimate; the comparison reports zero noise).
    if counts[1] == 0 {
        counts[1] = counts[0];
        halves[1] = halves[0].clone();
    }
    for (half, &c) in halves.iter_mut().zip(&counts) {
        for v in half.iter_mut() {
            *v *= 1.0 / c as f64;
        }
    }
    let total = s.photons as f64;
    Ok(FiberMap {
        n_sin: s.n_sin,
        n_phi: s.n_phi,
        halves,
        half_photons: counts,
        lobe_energy: lobes.map(|l| l * (1.0 / total)),
        groups: groups.map(|g| g.into_iter().map(|v| v * (1.0 / total)).collect()),
        photons: s.photons,
        energy_se,
        dropped: dropped * (1.0 / total),
        fixups,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> FiberParams {
        FiberParams::preset("red-fox").unwrap()
    }

    fn run(p: &FiberParams, theta_i: f64, photons: u64, seed: u64) -> FiberMap {
        simulate(p, &FiberSettings { theta_i, photons, seed, ..Default::default() }).unwrap()
    }

    #[test]
    fn lossless_fiber_conserves_energy() {
        // Every photon carries weight 1 and no roulette can act, so exitant + dropped is exactly 1.
        // Without tilt and medulla nothing can be trapped (a smooth cylinder never totally
        // reflects what it let in), so all of it leaves. With tilt or a scattering medulla some
        // light is guided by total internal reflection and dropped at the event cap: a few
        // percent for the lossless preset (measured 3.5–4 % at θ_i 0 and 60°).
        let clear = FiberParams { kappa: 0.0, alpha: 0.0, ..base().lossless() };
        for (p, theta, guided) in [(clear, 0.3, 0.0), (clear, -1.2, 0.0), (FiberParams::preset("lossless").unwrap(), 1.0, 0.06)] {
            let m = run(&p, theta, 100_000, 3);
            for c in 0..3 {
                let e = m.total().0[c] + m.dropped.0[c];
                assert!((e - 1.0).abs() < 1e-9, "θ {theta}: exitant {} + dropped {}", m.total().0[c], m.dropped.0[c]);
                assert!(m.dropped.0[c] <= guided, "θ {theta}: dropped {}", m.dropped.0[c]);
            }
            let lobes = m.lobe_energy.iter().fold(Rgb::ZERO, |a, &b| a + b);
            assert!((lobes.0[0] - m.total().0[0]).abs() < 1e-9);
            // The groups split the same photons: bin by bin they add up to the full estimate.
            for (k, v) in m.energy().iter().enumerate() {
                let sum = m.groups.iter().fold(Rgb::ZERO, |a, g| a + g[k]);
                assert!((sum - *v).max_channel().abs() < 1e-12 && (*v - sum).max_channel() < 1e-12, "bin {k}: {sum:?} vs {v:?}");
            }
        }
    }

    #[test]
    fn following_an_exit_conserves_what_is_not_absorbed() {
        // Lossless and untilted: what leaves plus what scatters again is what arrived at the
        // boundary, up to the light still guided when the walk stops; every exit obeys Snell's law
        // along the axis.
        let p = FiberParams { alpha: 0.0, ..FiberParams::preset("lossless").unwrap() };
        let mut rng = Rng::new(11);
        let (mut fix, mut checked, mut conserved) = (0, 0, 0);
        while checked < 2_000 {
            let h = 2.0 * rng.uniform() - 1.0;
            let Outcome::Exit(e) = trace(&p, Boundary::ModelExit, 0.4, h, &mut rng, &mut fix) else { continue };
            if !e.scattered {
                continue;
            }
            checked += 1;
            let mut out = Rgb::ZERO;
            let again = follow_exit(&p, &e, |d, w| {
                assert!(d.is_finite() && (d.length() - 1.0).abs() < 1e-9 && w.is_finite(), "{d:?} {w:?}");
                assert!((d.x - p.eta * e.dir.x).abs() < 1e-9, "axial {} against η × {}", d.x, e.dir.x);
                out += w;
            });
            let total = (out + again).0[0];
            assert!(total <= e.weight.0[0] * (1.0 + 1e-9), "{total} > {:?}", e.weight);
            if (total - e.weight.0[0]).abs() < 1e-6 * e.weight.0[0] {
                conserved += 1;
            }
        }
        assert!(conserved >= 1_980, "{conserved} of {checked} conserved");
    }

    #[test]
    fn reflection_of_a_clear_fiber_matches_the_fresnel_integral() {
        // The R energy of a fiber is the offset average of the reflectance at cos θ_i cos γ,
        // γ = asin h: checked against a quadrature, within 4 standard errors of the binomial.
        let p = FiberParams { alpha: 0.0, ..base().lossless() };
        for boundary in [Boundary::Cuticle, Boundary::Dielectric] {
            for theta in [0.0, 0.7] {
                let n = 200_000;
                let m = simulate(&p, &FiberSettings { theta_i: theta, photons: n, seed: 5, boundary, ..Default::default() }).unwrap();
                let k = 20_000;
                let exact: f64 = (0..k)
                    .map(|j| {
                        let h = -1.0 + (j as f64 + 0.5) * 2.0 / k as f64;
                        reflectance(boundary, theta.cos() * safe_sqrt(1.0 - h * h), &p)
                    })
                    .sum::<f64>()
                    / k as f64;
                let got = m.lobe_energy[Lobe::R as usize].0[0];
                let se = (exact * (1.0 - exact) / n as f64).sqrt();
                assert!((got - exact).abs() < 4.0 * se, "{boundary:?} θ {theta}: {got} vs {exact} ± {se}");
            }
        }
    }

    #[test]
    fn fresnel_is_the_same_from_both_sides() {
        // Reciprocity of the interface: reflectance from inside at the refracted angle equals the
        // reflectance from outside at the incident angle; the model's cuticle formula shares it.
        let p = base();
        for cos_o in [0.05, 0.3, 0.7, 1.0] {
            let sin_in = safe_sqrt(1.0 - cos_o * cos_o) / p.eta;
            let cos_in = safe_sqrt(1.0 - sin_in * sin_in);
            // Inside, the dielectric reflectance with ratio η⁻¹ swapped: compute it directly.
            let (n1, n2) = (p.eta, 1.0);
            let rs = ((n1 * cos_in - n2 * cos_o) / (n1 * cos_in + n2 * cos_o)).powi(2);
            let rp = ((n2 * cos_in - n1 * cos_o) / (n2 * cos_in + n1 * cos_o)).powi(2);
            let inside = 0.5 * (rs + rp);
            let outside = reflectance(Boundary::Dielectric, cos_o, &p);
            assert!((inside - outside).abs() < 1e-12, "cos {cos_o}: {inside} vs {outside}");
        }
        // Snell's law preserves the axial component times the index.
        let d = Vec3::new(-0.3, -0.8, 0.2).normalized();
        let n = Vec3::Y;
        let t = refract(d, n, 1.0 / p.eta).unwrap();
        assert!((t.x * p.eta - d.x).abs() < 1e-12 && (t.z * p.eta - d.z).abs() < 1e-12);
        assert!(refract(t * -1.0, n * -1.0, p.eta).is_some());
    }

    #[test]
    fn grazing_and_polar_inputs_stay_finite() {
        let p = base();
        let mut rng = Rng::new(9);
        let mut fix = 0;
        for theta in [-0.5 * PI, 0.5 * PI, -1.5, 0.0, 1.5] {
            for h in [-1.0, -1.0 + 1e-15, 0.0, 1.0 - 1e-15, 1.0] {
                for _ in 0..200 {
                    match trace(&p, Boundary::Cuticle, theta, h, &mut rng, &mut fix) {
                        Outcome::Exit(e) => {
                            assert!(e.dir.is_finite() && e.weight.is_finite(), "θ {theta} h {h}: {e:?}");
                            assert!((e.dir.length() - 1.0).abs() < 1e-9, "θ {theta} h {h}: {e:?}");
                            let (s, phi) = blur(&e, &p, theta, &mut rng);
                            assert!(s.is_finite() && phi.is_finite());
                        }
                        Outcome::Dropped(w) => assert!(w.is_finite()),
                        Outcome::Killed => {}
                    }
                }
            }
        }
        for theta in [-0.5 * PI, 0.5 * PI] {
            let m = run(&p, theta, 5_000, 1);
            assert!(m.total().is_finite() && m.total().max_channel() <= 1.0 + 1e-12, "{:?}", m.total());
        }
    }

    #[test]
    fn invalid_inputs_are_refused_with_their_names() {
        let p = base();
        let e = simulate(&FiberParams { kappa: 1.2, ..p }, &FiberSettings::default()).unwrap_err();
        assert!(e.to_string().starts_with("fiber parameter `kappa` = 1.2 is outside its valid range"), "{e}");
        let e = simulate(&FiberParams { g: f64::NAN, ..p }, &FiberSettings::default()).unwrap_err();
        assert!(e.to_string().contains("`g` is NaN"), "{e}");
        let e = simulate(&p, &FiberSettings { theta_i: 2.0, ..Default::default() }).unwrap_err();
        assert_eq!(e.to_string(), "θ_i = 2 must lie in [-π/2, π/2] (radians)");
        assert_eq!(simulate(&p, &FiberSettings { photons: 0, ..Default::default() }).unwrap_err(), FiberError::NoPhotons);
        assert_eq!(simulate(&p, &FiberSettings { n_phi: 1, ..Default::default() }).unwrap_err(), FiberError::Bins(40, 1));
    }

    #[test]
    fn deterministic_per_seed() {
        let p = base();
        assert_eq!(run(&p, 0.4, 70_000, 2), run(&p, 0.4, 70_000, 2));
        assert_ne!(run(&p, 0.4, 70_000, 2).halves[0], run(&p, 0.4, 70_000, 3).halves[0]);
    }
}
