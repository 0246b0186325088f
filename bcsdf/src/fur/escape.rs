//! How much of the light scattered in the medulla gets out of the fiber.
//!
//! Light leaving the medulla crosses the cortex and meets the fiber's boundary from inside. At
//! η ≈ 1.55 much of it is reflected (total internal reflection beyond ≈ 40°), crosses the cortex
//! again, meets the medulla again and either passes it or scatters once more, absorbed all the
//! while. Letting it all out at the first boundary hit made the scattered lobes 10–70 % too
//! bright against a physical fiber (`docs/single-fiber-model.md`, "Checked against a physical
//! fiber", item 1). [`EscapeFactor`] is the share that does get out, per channel, counting every
//! round trip; it replaces the model's one-way cortex attenuation and unit exit transmission for
//! TT^s, TRT^s and the scattered part of the residual.
//!
//! Geometry of one round trip, exact for a smooth untilted cylinder: a ray leaving the medulla
//! (radius κ) at projected impact parameter κb (b ≤ 1) keeps b and its axial cosine z under every
//! reflection off the outer boundary, so every reflected ray crosses the cortex inward (in-plane
//! length √(1 − κ²b²) − κ√(1 − b²)), the medulla (2κ√(1 − b²)) and the cortex outward to a boundary
//! hit at the same angle. The first walk leaves the medulla with the (b, z) distribution of the
//! medulla tables' own walks (`exit` in [`crate::medulla`]), its |b| taken from the walks of the
//! offsets that light can enter the medulla at ([`WalkExits::first_walk`]); a ray that is sent
//! back scatters at the b and z it left with and starts a walk from that offset and angle, whose
//! exits are followed in turn ([`Generations`]), absorbed all the while. E is what gets out of all
//! generations; without absorption it is 1.
//!
//! The same sums shape the scattered lobes ([`super::scattered_latitudes`]): B is the share of
//! what gets out that scattered again (spread uniformly in φ), the per-|z| share that gets out at
//! once weights the first walk's latitudes ([`EscapeFactor::exit_weight`]), and following the
//! light that is sent back through the walks it starts gives the later generations' latitudes
//! ([`EscapeFactor::later_bins`]).

use crate::fresnel::{cos_outside, cuticle_reflectance, projected_index};
use crate::math::safe_sqrt;
use crate::medulla::MedullaProfiles;
use crate::{FiberParams, Rgb};

/// The escape factor of one material at the medulla tables' entry angles θ_t (inside the fiber),
/// read linearly between them.
#[derive(Clone, Debug)]
pub(super) struct EscapeFactor {
    /// Spacing of the tables' entry angles.
    step: f64,
    /// E at θ_t = j · step, up to the first node past the largest refracted angle asin(1/η).
    values: Vec<Rgb>,
    /// At the same angles, the share of the escaping light that scattered in the medulla again
    /// before it got out (B of the renewal: generation k escapes in proportion to Bᵏ).
    rescattered: Vec<Rgb>,
    /// At the same angles, n_exit values each: the share of the light leaving the medulla with
    /// |axial cosine| in bin k of the `exit` table that gets out before it scatters again (the
    /// channel mean), the weight of that latitude in what leaves the fiber.
    exit_weights: Vec<f64>,
    n_exit: usize,
    /// At the same angles, n_theta_out values each: where the light that scattered again gets
    /// out, as bin probabilities over the medulla's exit z (for θ_t ≥ 0; mirrored for θ_t < 0).
    later: Vec<f64>,
    n_out: usize,
}

/// Where θ_t falls between the entry angles: lower index and the weight of the next one.
#[derive(Clone, Copy, Debug)]
pub(super) struct ExitAngle {
    pub(super) i: usize,
    pub(super) t: f64,
}

impl EscapeFactor {
    pub(super) fn new(p: &FiberParams, profiles: &MedullaProfiles) -> Self {
        let grid = profiles.grid();
        let step = grid.theta_in(1);
        let (n_exit, n_out) = (grid.n_exit, grid.n_theta_out);
        if !p.has_medulla() {
            let later = vec![1.0 / n_out as f64; n_out];
            return Self { step, values: vec![Rgb::splat(1.0)], rescattered: vec![Rgb::ZERO], exit_weights: vec![1.0; n_exit], n_exit, later, n_out };
        }
        let largest = (1.0 / p.eta).clamp(-1.0, 1.0).asin();
        let count = ((largest / step).ceil() as usize + 1).clamp(2, grid.n_theta_in);
        let (mut values, mut rescattered, mut exit_weights, mut later) = (vec![], vec![], vec![], vec![]);
        let kernel = ReentryKernel::new(p, profiles);
        let rates = CellRates::new(p, profiles);
        let generations = Generations::new(p, profiles, &rates);
        for j in 0..count {
            let at = escape_at(p, profiles, grid.theta_in(j), &rates, &generations);
            later.extend(kernel.later_generations(p, profiles, grid.theta_in(j), &at));
            values.push(at.escape);
            rescattered.push(at.rescattered);
            exit_weights.extend(at.exit_weights);
        }
        Self { step, values, rescattered, exit_weights, n_exit, later, n_out }
    }

    /// The bin probabilities over exit z of the light that scattered again, at entry `at` (its
    /// two neighbouring angles and their weights).
    pub(super) fn later_bins(&self, at: ExitAngle) -> [(&[f64], f64); 2] {
        let n = self.n_out;
        let row = |i: usize| &self.later[i * n..(i + 1) * n];
        if self.values.len() == 1 {
            return [(row(0), 1.0), (row(0), 0.0)];
        }
        [(row(at.i), 1.0 - at.t), (row(at.i + 1), at.t)]
    }

    /// How many entry angles the factor is tabulated at (from θ_t = 0, the tables' spacing).
    pub(super) fn angles(&self) -> usize {
        self.values.len()
    }

    /// The interpolation position of θ_t (radians, either sign) for [`Self::exit_weight`].
    pub(super) fn exit_angle(&self, theta_t: f64) -> ExitAngle {
        let last = self.values.len() - 1;
        if last == 0 {
            return ExitAngle { i: 0, t: 0.0 };
        }
        let x = (theta_t.abs() / self.step).min(last as f64);
        let i = (x.floor() as usize).min(last - 1);
        ExitAngle { i, t: x - i as f64 }
    }

    /// The share of the light leaving the medulla at |axial cosine| `z_abs` (at the entry angle
    /// `at`) that gets out of the fiber before it scatters again: 0 where the boundary reflects
    /// it all (η z ≥ 1).
    pub(super) fn exit_weight(&self, at: ExitAngle, z_abs: f64) -> f64 {
        let n = self.n_exit;
        let k = ((z_abs * n as f64) as usize).min(n - 1);
        let w0 = self.exit_weights[at.i * n + k];
        if at.t == 0.0 {
            return w0;
        }
        w0 + at.t * (self.exit_weights[(at.i + 1) * n + k] - w0)
    }

    /// E at the refracted angle θ_t (radians, either sign).
    pub(super) fn at(&self, theta_t: f64) -> Rgb {
        self.read(&self.values, theta_t)
    }

    /// The share of the escaping light that scattered again, at θ_t: the part whose exit azimuth
    /// the medulla's profile no longer describes.
    pub(super) fn rescattered_at(&self, theta_t: f64) -> Rgb {
        self.read(&self.rescattered, theta_t)
    }

    fn read(&self, values: &[Rgb], theta_t: f64) -> Rgb {
        let ExitAngle { i, t } = self.exit_angle(theta_t);
        if t == 0.0 { values[i] } else { values[i] * (1.0 - t) + values[i + 1] * t }
    }
}

/// What [`escape_at`] finds at one entry angle.
struct EscapeAt {
    escape: Rgb,
    rescattered: Rgb,
    exit_weights: Vec<f64>,
    /// Per |z| bin of the exit table: the share of an exit there that scatters in the medulla
    /// again (channel mean).
    again_weights: Vec<f64>,
}

/// The medulla's longitudinal profile at (optical radius, g, entry angle), blended over its
/// corners and averaged over the backward and forward halves (light that comes back to the
/// medulla comes from every azimuth), as bin probabilities over the exit z.
fn blended_profile(profiles: &MedullaProfiles, sigma: f64, g: f64, theta_e: f64) -> Vec<f64> {
    let c = profiles.longitudinal_corners(sigma, g, theta_e);
    let (back, fwd) = profiles.blended_longitudinal(&c);
    let n = back.len();
    (0..n).map(|bin| if c.mirrored() { n - 1 - bin } else { bin }).map(|from| 0.5 * (back[from] + fwd[from])).collect()
}

/// Where light that re-enters the medulla leaves it again: a reflection off the outer boundary
/// keeps the ray's axial cosine z, so the walk it starts enters at θ_e = −asin z (the walks'
/// convention: a photon entering at θ_e moves with z = −sin θ_e), and leaves with the
/// longitudinal profile of that entry angle. One row per exit-z bin.
struct ReentryKernel {
    rows: Vec<Vec<f64>>,
}

impl ReentryKernel {
    fn new(p: &FiberParams, profiles: &MedullaProfiles) -> Self {
        let grid = profiles.grid();
        let rows = (0..grid.n_theta_out)
            .map(|bin| {
                let z = grid.theta_out_centre(bin);
                // The projected optical radius at that angle, as the model's own lookups take it.
                let sigma = p.sigma_ms * p.kappa / safe_sqrt(1.0 - z * z).max(1e-6);
                blended_profile(profiles, sigma, p.g, -z.asin())
            })
            .collect();
        Self { rows }
    }

    /// The exit-z bin probabilities of what gets out after scattering again, for light that
    /// entered the medulla at θ_t ≥ 0: the first walk's exits that are sent back to scatter, their
    /// new walks, what of those gets out, and so on until less than 10⁻⁹ is left.
    fn later_generations(&self, p: &FiberParams, profiles: &MedullaProfiles, theta_t: f64, at: &EscapeAt) -> Vec<f64> {
        let grid = profiles.grid();
        let n = grid.n_theta_out;
        let n_exit = at.exit_weights.len();
        let exit_bin = |bin: usize| {
            let z = grid.theta_out_centre(bin).abs();
            ((z * n_exit as f64) as usize).min(n_exit - 1)
        };
        let (out_w, again_w): (Vec<f64>, Vec<f64>) = (0..n).map(|b| (at.exit_weights[exit_bin(b)], at.again_weights[exit_bin(b)])).unzip();
        let first = blended_profile(profiles, p.sigma_ms * p.kappa / theta_t.cos().max(1e-6), p.g, theta_t);
        let mut sent: Vec<f64> = first.iter().zip(&again_w).map(|(x, r)| x * r).collect();
        let mut later = vec![0.0; n];
        for _ in 0..200 {
            let left: f64 = sent.iter().sum();
            if !(left > 1e-9) {
                break;
            }
            let mut exits = vec![0.0; n];
            for (bin, &m) in sent.iter().enumerate() {
                if m > 0.0 {
                    exits.iter_mut().zip(&self.rows[bin]).for_each(|(e, &r)| *e += m * r);
                }
            }
            later.iter_mut().zip(exits.iter().zip(&out_w)).for_each(|(l, (e, w))| *l += e * w);
            sent = exits.iter().zip(&again_w).map(|(x, r)| x * r).collect();
        }
        let total: f64 = later.iter().sum();
        if total > 0.0 && total.is_finite() {
            later.iter_mut().for_each(|l| *l /= total);
            later
        } else {
            // Nothing scatters again (then the share that does is 0 and this is never read):
            // the first walk's escaping latitudes keep the row a distribution.
            let escaping: Vec<f64> = first.iter().zip(&out_w).map(|(x, w)| x * w).collect();
            let total: f64 = escaping.iter().sum();
            if total > 0.0 { escaping.iter().map(|e| e / total).collect() } else { vec![1.0 / n as f64; n] }
        }
    }
}

/// One exit from the medulla at projected impact parameter b (medulla radii) and |axial cosine|
/// z, followed to the outer boundary and, if reflected there, back across the fiber to it.
pub(super) struct RoundTrip {
    /// The boundary's reflectance from inside (1 under total internal reflection).
    pub(super) reflectance: f64,
    /// Transmission of one crossing of the cortex, medulla to boundary, per channel.
    pub(super) cortex: Rgb,
    /// Share of a reflected ray that crosses the medulla unscattered.
    pub(super) through: f64,
    /// Share of a reflected ray that scatters in the medulla (the rest is absorbed there).
    pub(super) scatter: f64,
}

impl RoundTrip {
    pub(super) fn new(p: &FiberParams, b: f64, z: f64) -> Self {
        let kappa = p.kappa;
        let sigma_t = p.sigma_ms + p.sigma_ma;
        let kb2 = kappa * kappa * b * b;
        let planar = safe_sqrt(1.0 - z * z);
        let medulla_chord = 2.0 * kappa * safe_sqrt(1.0 - b * b) / planar;
        let cortex = (safe_sqrt(1.0 - kb2) - 0.5 * planar * medulla_chord) / planar;
        // Angle to the outer normal inside, and outside through Snell's law.
        let cos_in = planar * safe_sqrt(1.0 - kb2);
        Self {
            reflectance: cuticle_reflectance(cos_outside(cos_in, p.eta), p.eta, p.layers),
            cortex: (p.sigma_ca * -cortex).exp(),
            through: (-sigma_t * medulla_chord).exp(),
            scatter: p.sigma_ms / sigma_t * -(-sigma_t * medulla_chord).exp_m1(),
        }
    }
}

/// How the medulla's walks leave, by impact parameter, for the escape factor's generations.
struct WalkExits {
    /// Per offset of the tables, the |b| distribution of its walks over the `cn_impact` table's
    /// bins, folded (b and −b together).
    by_offset: Vec<Vec<f64>>,
    /// The tables' exit geometry at θ_t (offsets uniform over the medulla), b-major.
    table: Vec<f64>,
    /// Its mass per b bin, and per coarse (`cn_impact`) |b| bin.
    rows: Vec<f64>,
    per_coarse: Vec<f64>,
    n: usize,
    half: usize,
}

impl WalkExits {
    /// At entry angle `theta_e` with the azimuthal table read at optical radius `sigma`.
    fn at(p: &FiberParams, profiles: &MedullaProfiles, theta_e: f64, sigma: f64) -> Self {
        let grid = profiles.grid();
        let slice = profiles.slice(sigma, p.g);
        let half = grid.n_impact / 2;
        let by_offset = (0..grid.n_h)
            .map(|ih| {
                let joint = profiles.blended_impact(&slice, ih);
                let mut out = vec![0.0; half];
                for bs in 0..grid.n_impact {
                    let m: f64 = (0..grid.n_phi).map(|q| joint[q * grid.n_impact + bs]).sum();
                    out[grid.folded_impact(bs).0] += m;
                }
                out
            })
            .collect();
        let table = profiles.exit_distribution(p.sigma_ms * p.kappa, p.g, theta_e);
        let n = grid.n_exit;
        let rows: Vec<f64> = table.chunks_exact(n).map(|r| r.iter().sum()).collect();
        let mut walks = Self { by_offset, table, rows, per_coarse: vec![0.0; half], n, half };
        for ib in 0..n {
            let c = walks.coarse(ib);
            walks.per_coarse[c] += walks.rows[ib];
        }
        walks
    }

    /// The tables' exit geometry with its |b| distribution replaced by `coarse` (over the
    /// `cn_impact` table's |b| bins), keeping its split within each coarse bin and over |z|;
    /// sums to 1 if `coarse` has mass.
    fn reweighted(&self, coarse: &[f64]) -> Vec<f64> {
        let b_mass = self.fine(coarse);
        let mut exits = self.table.clone();
        for (ib, row) in exits.chunks_exact_mut(self.n).enumerate() {
            let m: f64 = row.iter().sum();
            row.iter_mut().for_each(|x| *x = if m > 0.0 { *x / m * b_mass[ib] } else { 0.0 });
        }
        exits
    }

    /// The `cn_impact` table's |b| bin of exit-geometry bin `ib`.
    fn coarse(&self, ib: usize) -> usize {
        (((ib as f64 + 0.5) / self.n as f64 * self.half as f64) as usize).min(self.half - 1)
    }

    /// The |b| distribution (the `cn_impact` table's bins, folded) of the walks entering at offset
    /// `h` (medulla radii), interpolated between the table's offsets.
    fn coarse_exits(&self, h: f64) -> Vec<f64> {
        let n_h = self.by_offset.len();
        let at = crate::medulla::Lerp::at(h * (n_h - 1) as f64, n_h);
        self.by_offset[at.i0].iter().zip(&self.by_offset[at.i1]).map(|(a, b)| a + at.t * (b - a)).collect()
    }

    /// A |b| distribution over the coarse bins spread onto the exit-geometry bins as the tables'
    /// exits are spread within each coarse bin (per b bin, the tables' mass share in its coarse bin).
    fn fine(&self, coarse: &[f64]) -> Vec<f64> {
        let total: f64 = coarse.iter().sum();
        (0..self.n)
            .map(|ib| {
                let c = self.coarse(ib);
                if self.per_coarse[c] > 0.0 && total > 0.0 { coarse[c] / total * self.rows[ib] / self.per_coarse[c] } else { 0.0 }
            })
            .collect()
    }

    /// The first walk's exit geometry: the tables' with its impact parameters reweighted to those
    /// of the offsets light can enter the medulla at. Refraction at the fiber's boundary keeps the
    /// projected offset of what reaches the medulla below 1/η′ (η′ the projected index), so for
    /// κ η′ > 1 the medulla's rim is never entered, and the walks from there, which leave near the
    /// rim where the boundary traps them most, must not count. Offsets uniform (the quadrature's h
    /// is, and h′ = h / η′), weighted by the share of the chord that scatters; within each b bin
    /// the tables' split over |z| is kept.
    fn first_walk(&self, p: &FiberParams, theta_t: f64) -> Vec<f64> {
        const OFFSETS: usize = 32;
        let sin_o = p.eta * theta_t.sin();
        let eta_p = projected_index(p.eta, sin_o, safe_sqrt(1.0 - sin_o * sin_o));
        let reach = (1.0 / (eta_p * p.kappa)).min(1.0);
        let sigma = p.sigma_ms * p.kappa / theta_t.cos().max(1e-6);
        let mut coarse = vec![0.0; self.half];
        for k in 0..OFFSETS {
            let h = (k as f64 + 0.5) / OFFSETS as f64 * reach;
            let scatters = -(-2.0 * sigma * safe_sqrt(1.0 - h * h)).exp_m1();
            coarse.iter_mut().zip(self.coarse_exits(h)).for_each(|(c, x)| *c += scatters * x);
        }
        self.reweighted(&coarse)
    }
}

/// Per exit cell (b-major: b the projected impact parameter, z the |axial cosine|, at the bin
/// centres) and channel, what one exit there lets out of the fiber before it scatters again, and
/// what it sends back to scatter in the medulla (times the absorption of the walk it starts):
/// the round trips of every cell, once per material.
struct CellRates {
    n: usize,
    out: Vec<Rgb>,
    again: Vec<Rgb>,
}

impl CellRates {
    fn new(p: &FiberParams, profiles: &MedullaProfiles) -> Self {
        let kappa = p.kappa;
        let slice = profiles.slice(p.sigma_ms * kappa, p.g);
        let n = profiles.grid().n_exit;
        let mut rates = Self { n, out: vec![Rgb::ZERO; n * n], again: vec![Rgb::ZERO; n * n] };
        for ib in 0..n {
            // Bin centre b (in medulla radii); a re-scattered walk entering at offset b is
            // absorbed as the tables say.
            let b = (ib as f64 + 0.5) / n as f64;
            let walk = profiles.transmission_in(&slice, b, p.sigma_ma * kappa);
            for iz in 0..n {
                let z = (iz as f64 + 0.5) / n as f64;
                let RoundTrip { reflectance: r, cortex: a_c, through, scatter } = RoundTrip::new(p, b, z);
                let cell = ib * n + iz;
                for c in 0..3 {
                    let a = a_c.0[c];
                    // Boundary hit to boundary hit: back through the cortex, the medulla
                    // unscattered and the cortex again; or scattered in the medulla on the way.
                    let d = 1.0 - r * a * a * through;
                    if !(d > 0.0) {
                        continue; // guided for ever (total internal reflection, nothing to scatter it)
                    }
                    rates.out[cell].0[c] = a * (1.0 - r) / d;
                    rates.again[cell].0[c] = a * r * a * scatter * walk / d;
                }
            }
        }
        rates
    }
}

/// What one exit distribution gives when followed through the round trips: per channel the
/// share that gets out before scattering again (A) and the share that scatters again (B, times
/// the absorption of the walk it starts), and per |z| bin the mass, its part that gets out at once
/// and its part that scatters again (channel means).
struct ExitSums {
    escaped: Rgb,
    rescattered: Rgb,
    mass_z: Vec<f64>,
    out_z: Vec<f64>,
    again_z: Vec<f64>,
}

fn exit_sums(rates: &CellRates, exits: &[f64]) -> ExitSums {
    let n = rates.n;
    let mut sums = ExitSums { escaped: Rgb::ZERO, rescattered: Rgb::ZERO, mass_z: vec![0.0; n], out_z: vec![0.0; n], again_z: vec![0.0; n] };
    for (cell, &mass) in exits.iter().enumerate() {
        if mass <= 0.0 {
            continue;
        }
        let iz = cell % n;
        sums.mass_z[iz] += mass;
        for c in 0..3 {
            let (out, again) = (rates.out[cell].0[c], rates.again[cell].0[c]);
            sums.escaped.0[c] += mass * out;
            sums.out_z[iz] += mass * out / 3.0;
            sums.rescattered.0[c] += mass * again;
            sums.again_z[iz] += mass * again / 3.0;
        }
    }
    sums
}

/// The light sent back into the medulla, followed generation by generation. Light reflected
/// back crosses the medulla at the impact parameter b and the axial cosine z it left with (a
/// reflection keeps both), so the walk it starts is one entering at offset b and angle
/// θ_e = −asin z, and leaves with that offset's impact parameters (`cn_impact`) and that angle's
/// exit geometry: light trapped near the rim, or too steep to get out (|z| > 1/η), starts walks
/// that leave near the rim, or steep, and are trapped again. (A renewal, every later
/// generation leaving as the tables' walks from uniform offsets do, let the re-scattered light of
/// untilted red-fox at 0° out 1.3× too easily against a physical fiber: 0.105 per photon against
/// 0.082; this chain gives 0.096.) The state is the exit-geometry cell (b, |z|).
struct Generations {
    n: usize,
    half: usize,
    /// Per entry |z| bin and b bin, the |b| distribution (the `cn_impact` table's coarse bins)
    /// of the walks it starts.
    coarse: Vec<Vec<Vec<f64>>>,
    /// Per entry |z| bin and coarse |b| bin, where in the exit geometry (cells, b-major) the
    /// walks entering at that angle leave if they leave in that coarse bin: the walk from entry
    /// (b, z) leaves with Σ_c coarse[z][b][c] · split[z][c].
    split: Vec<Vec<Vec<f64>>>,
    /// Per entry cell and channel: the share of the light that scatters there (entering the walk
    /// it starts) that gets out of the fiber in the end, over every later generation.
    eventual: Vec<Rgb>,
}

impl Generations {
    fn new(p: &FiberParams, profiles: &MedullaProfiles, rates: &CellRates) -> Self {
        let n = profiles.grid().n_exit;
        let centre = |i: usize| (i as f64 + 0.5) / n as f64;
        let half = profiles.grid().n_impact / 2;
        let (mut coarse, mut split) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let z = centre(i);
            let walks = WalkExits::at(p, profiles, -z.asin(), p.sigma_ms * p.kappa / safe_sqrt(1.0 - z * z).max(1e-6));
            // The exits of the walks at this entry angle, one coarse |b| bin at a time.
            split.push((0..half).map(|c| walks.reweighted(&(0..half).map(|k| if k == c { 1.0 } else { 0.0 }).collect::<Vec<_>>())).collect());
            coarse.push((0..n).map(|ib| walks.coarse_exits(centre(ib))).collect());
        }
        let mut generations = Self { n, half, coarse, split, eventual: Vec::new() };
        generations.eventual = generations.solve(&rates.out, &rates.again);
        generations
    }

    /// G[e] = Σ_x M[e][x] (out[x] + again[x] G[x]) with M[(b, z)] = Σ_c coarse[z][b][c] split[z][c],
    /// iterated from G = 0 (each sweep adds a generation; the iterates rise to the solution) until
    /// no entry moves by more than 10⁻¹⁰. Solved once per material, for every entry angle.
    fn solve(&self, out: &[Rgb], again: &[Rgb]) -> Vec<Rgb> {
        let (n, half) = (self.n, self.half);
        let mut g = vec![Rgb::ZERO; n * n];
        for _ in 0..5000 {
            // What gets out in the end of a walk entering at |z| bin iz that leaves in coarse bin c.
            let h: Vec<Rgb> = (0..n * half)
                .map(|k| self.split[k / half][k % half].iter().enumerate().fold(Rgb::ZERO, |acc, (x, &w)| if w > 0.0 { acc + (out[x] + again[x] * g[x]) * w } else { acc }))
                .collect();
            let mut change = 0.0f64;
            for (cell, value) in g.iter_mut().enumerate() {
                let (ib, iz) = (cell / n, cell % n);
                let next = self.coarse[iz][ib].iter().enumerate().fold(Rgb::ZERO, |acc, (c, &w)| acc + h[iz * half + c] * w);
                change = (0..3).fold(change, |m, ch| m.max((next.0[ch] - value.0[ch]).abs()));
                *value = next;
            }
            if !(change > 1e-10) {
                break;
            }
        }
        g
    }

    /// What of `sent` (per exit cell and channel: light sent back to scatter there) gets out in
    /// the end, per channel.
    fn escaping(&self, sent: &[Rgb]) -> Rgb {
        sent.iter().zip(&self.eventual).fold(Rgb::ZERO, |acc, (&s, &g)| acc + s * g)
    }
}

/// E, the share of the escaping light that scattered again (B), and the per-latitude escape
/// weights, for light that entered the medulla at angle θ_t inside the fiber: the first walk
/// leaves with [`WalkExits::first_walk`], and what it sends back follows [`Generations`].
fn escape_at(p: &FiberParams, profiles: &MedullaProfiles, theta_t: f64, rates: &CellRates, generations: &Generations) -> EscapeAt {
    // The azimuthal table is read at the projected optical radius, as the model's lookups are.
    let walks = WalkExits::at(p, profiles, theta_t, p.sigma_ms * p.kappa / theta_t.cos().max(1e-6));
    let first_exits = walks.first_walk(p, theta_t);
    let first = exit_sums(rates, &first_exits);
    let sent: Vec<Rgb> = first_exits.iter().zip(&rates.again).map(|(&m, &a)| a * m).collect();
    let later = generations.escaping(&sent);
    let (e, b): (Vec<f64>, Vec<f64>) = (0..3)
        .map(|c| {
            let total = first.escaped.0[c] + later.0[c];
            // Nothing is absorbed, so everything not guided for ever (a set of measure zero) gets
            // out: exactly 1, which the sums meet only up to rounding.
            let e = if p.sigma_ca.0[c] == 0.0 && p.sigma_ma == 0.0 { 1.0 } else { total };
            let e = if e.is_finite() { e.clamp(0.0, 1.0) } else { 0.0 };
            let b = if total > 0.0 && total.is_finite() { (later.0[c] / total).clamp(0.0, 1.0) } else { 0.0 };
            (e, b)
        })
        .unzip();
    let share = |v: &[f64]| first.mass_z.iter().zip(v).map(|(&m, &o)| if m > 0.0 { (o / m).clamp(0.0, 1.0) } else { 0.0 }).collect();
    EscapeAt {
        escape: Rgb([e[0], e[1], e[2]]),
        rescattered: Rgb([b[0], b[1], b[2]]),
        exit_weights: share(&first.out_z),
        again_weights: share(&first.again_z),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn embedded() -> &'static MedullaProfiles {
        MedullaProfiles::embedded()
    }

    #[test]
    fn without_absorption_everything_gets_out() {
        for name in crate::params::PRESET_NAMES {
            let p = FiberParams::preset(name).unwrap().lossless();
            let e = EscapeFactor::new(&p, embedded());
            for theta in [0.0, 0.3, 0.7, 1.5] {
                assert_eq!(e.at(theta), Rgb::splat(1.0), "{name} at θ_t {theta}");
            }
        }
    }

    #[test]
    fn absorption_keeps_light_in_and_the_factor_stays_a_fraction() {
        let base = FiberParams::preset("red-fox").unwrap();
        let mut last = Rgb::splat(1.0);
        for s in [0.0, 1e-6, 0.1, 1.0, 10.0, 1e3, 1e4] {
            let p = FiberParams { sigma_ca: Rgb::splat(s), ..base };
            let e = EscapeFactor::new(&p, embedded());
            for theta in [0.0, 0.4, 0.7] {
                let v = e.at(theta);
                assert!(v.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "σ_c,a {s}: {v:?}");
            }
            let v = e.at(0.0);
            assert!(v.0[0] <= last.0[0] + 1e-12, "σ_c,a {s}: {} after {}", v.0[0], last.0[0]);
            last = v;
        }
        // Opaque cortex: nothing that scattered gets out.
        assert!(last.0[0] < 1e-6, "{last:?}");
        // Medulla absorption alone also keeps light in.
        let p = FiberParams { sigma_ca: Rgb::ZERO, sigma_ma: 2.0, ..base };
        assert!(EscapeFactor::new(&p, embedded()).at(0.0).0[1] < 0.95);
    }

    #[test]
    fn a_boundary_that_reflects_nothing_sends_nothing_back_to_scatter_again() {
        // η → 1: the boundary lets every exit out at once, so no light scatters twice and every
        // latitude gets out as far as the cortex lets it.
        let p = FiberParams { eta: 1.0 + 1e-9, ..FiberParams::preset("red-fox").unwrap() };
        let e = EscapeFactor::new(&p, embedded());
        for theta in [0.0, 0.6, 1.4] {
            assert!(e.rescattered_at(theta).0.iter().all(|&b| b < 1e-6), "θ {theta}: {:?}", e.rescattered_at(theta));
            assert!(e.exit_weight(e.exit_angle(theta), 0.5) > 0.1);
        }
        // η = 1.55 reflects everything at |z| ≥ 1/η. Of what gets out of untilted red-fox at
        // θ_i = 0, 0.23 scattered in the medulla again (the physical fiber: 0.203 in green,
        // `simulator/examples/exit_oracle.rs`), and of lossless red-fox 0.42 (physical 0.422).
        let p = FiberParams::preset("red-fox").unwrap();
        let e = EscapeFactor::new(&p, embedded());
        let at = e.exit_angle(0.0);
        assert_eq!(e.exit_weight(at, 0.99), 0.0);
        let b = e.rescattered_at(0.0).0[1];
        assert!((0.17..0.27).contains(&b), "B {b}");
        let b = EscapeFactor::new(&p.lossless(), embedded()).rescattered_at(0.0).0[1];
        assert!((0.38..0.47).contains(&b), "lossless B {b}");
    }

    #[test]
    fn the_edges_of_the_parameter_space_give_finite_fractions() {
        let base = FiberParams::preset("red-fox").unwrap();
        for (kappa, sigma_ms, g, eta) in [(0.999, 3.0, 0.79, 1.55), (1e-3, 3.0, 0.0, 1.55), (0.5, 1e4, 0.95, 1.55), (0.5, 1e-9, 0.5, 1.55), (0.86, 3.15, 0.79, 1.0001), (0.86, 3.15, 0.79, 3.0)] {
            let p = FiberParams { kappa, sigma_ms, g, eta, ..base };
            let e = EscapeFactor::new(&p, embedded());
            for theta in [0.0, 0.5, -0.5, std::f64::consts::FRAC_PI_2] {
                let v = e.at(theta);
                assert!(v.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta}: {v:?}");
                let b = e.rescattered_at(theta);
                assert!(b.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta}: B {b:?}");
                let at = e.exit_angle(theta);
                for z in [0.0, 0.3, 1.0 / eta, 0.999, 1.0] {
                    let w = e.exit_weight(at, z);
                    assert!(w.is_finite() && (0.0..=1.0).contains(&w), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta} z {z}: weight {w}");
                }
            }
        }
    }
}
