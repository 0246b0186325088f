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
//! Geometry, exact for a smooth cylinder: a ray leaving the medulla (radius κ) at projected impact
//! parameter κb (b ≤ 1) and axial cosine z crosses the cortex (in-plane length √(1 − κ²b²) −
//! κ√(1 − b²)) to the boundary. Untilted, every reflection keeps b and z, so every reflected ray
//! crosses the cortex, the medulla (2κ√(1 − b²)) and the cortex again to a boundary hit at the same
//! angle. The boundary's normal leans by the scales' angle α along the axis, as the physical
//! fiber's does, so each reflection moves z toward −x and b with it: [`CellRates`] follows every
//! exit reflection by reflection, with the sign of z, and what ends up missing the medulla under
//! total internal reflection is guided along the fiber and lost. The first walk leaves the medulla
//! with the (b, |z|) distribution of the medulla tables' own walks (`exit` in [`crate::medulla`]),
//! its |b| taken from the walks of the offset it entered at (so E is tabulated per entry offset,
//! [`EscapeFactor::at_offset`]) and its z split by sign as the longitudinal tables' exits are; a ray
//! that is sent back scatters at the b and z it has there and starts a walk from that offset and
//! angle, whose exits are followed in turn ([`Generations`]), absorbed all the while. E is what
//! gets out of all generations; without absorption, what the tilted boundary guides along the
//! fiber is let out too unless the model is built for an infinitely long fiber ([`GuidedLight`]).
//!
//! The same sums shape the scattered lobes ([`super::scattered_latitudes`]): B is the share of
//! what gets out that scattered again (spread uniformly in φ), the per-z share that gets out at
//! once weights the first walk's latitudes ([`EscapeFactor::exit_weight`]), and following the
//! light that is sent back through the walks it starts gives the later generations' latitudes
//! ([`EscapeFactor::later_bins`]).

use super::facets;
use crate::fresnel::{cos_outside, cuticle_reflectance, projected_index};
use crate::math::safe_sqrt;
use crate::medulla::MedullaProfiles;
use crate::{FiberParams, Rgb, Vec3};

/// Where a fiber without absorption sends the light its tilted boundary guides along it for good
/// (missing the medulla under total internal reflection: 2.5–4.1 % of the incident light for the
/// `lossless` preset at |θ_i| ≤ 60°). With any absorption that light is absorbed on its way, and
/// both choices are the same model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GuidedLight {
    /// Let out with the scattered light, as a fiber of finite length lets it out at its end: a
    /// lossless fiber's albedo is exactly 1 and its sample weights are 1, so a white furnace
    /// renders white. What [`super::FurBcsdf::new`] builds and every render uses.
    #[default]
    Returned,
    /// Lost to the far field, as in an infinitely long fiber: the model at vanishing absorption,
    /// and what `simulator fiber`'s ground truth (a smooth infinite double cylinder) simulates.
    Lost,
}

impl GuidedLight {
    /// Whether the guided light of channel `c` comes out: returned, and nothing in the fiber
    /// absorbs that channel.
    pub(super) fn lets_out(self, p: &FiberParams, c: usize) -> bool {
        self == GuidedLight::Returned && p.sigma_ca.0[c] == 0.0 && p.sigma_ma == 0.0
    }
}

/// The escape factor of one material at the medulla tables' entry angles θ_t (inside the fiber),
/// read linearly between them.
#[derive(Clone, Debug)]
pub(super) struct EscapeFactor {
    /// Spacing of the tables' entry angles.
    step: f64,
    /// How many: θ_t = j · step up to the first node past the largest refracted angle asin(1/η).
    angles: usize,
    /// At those angles and the tables' n_h entry offsets each: E, and the part of it that
    /// scattered again before it got out, for light whose first walk enters the medulla at that
    /// offset; for θ_t ≥ 0 and, the same angles negated, θ_t ≤ 0 (a tilted boundary lets out
    /// light that moves along +x and −x differently).
    by_offset: [Vec<[Rgb; 2]>; 2],
    n_h: usize,
    /// At the same angles, for θ_t ≥ 0 and θ_t ≤ 0, 2 n_exit values each: the share of the
    /// light leaving the medulla with axial cosine z in bin k over [−1, 1] (the `exit` table's
    /// |z| bins on either side) that gets out before it scatters again (the channel mean), the
    /// weight of that latitude in what leaves the fiber.
    exit_weights: [Vec<f64>; 2],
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
    pub(super) fn new(p: &FiberParams, profiles: &MedullaProfiles, guided: GuidedLight) -> Self {
        let grid = profiles.grid();
        let step = grid.theta_in(1);
        let (n_exit, n_out) = (grid.n_exit, grid.n_theta_out);
        if !p.has_medulla() {
            let later = vec![1.0 / n_out as f64; n_out];
            let one = vec![[Rgb::splat(1.0), Rgb::ZERO]];
            return Self { step, angles: 1, by_offset: [one.clone(), one], n_h: 1, exit_weights: [vec![1.0; 2 * n_exit], vec![1.0; 2 * n_exit]], n_exit, later, n_out };
        }
        let largest = (1.0 / p.eta).clamp(-1.0, 1.0).asin();
        let count = ((largest / step).ceil() as usize + 1).clamp(2, grid.n_theta_in);
        let (mut exit_weights, mut later, mut positive, mut negative) = ([vec![], vec![]], vec![], vec![], vec![]);
        let kernel = ReentryKernel::new(p, profiles);
        let rates = CellRates::new(p, profiles);
        let generations = Generations::new(p, profiles, &rates);
        for j in 0..count {
            let at = escape_at(p, profiles, grid.theta_in(j), &rates, &generations, guided);
            later.extend(kernel.later_generations(p, profiles, grid.theta_in(j), &at));
            let mirror = if j == 0 { None } else { Some(escape_at(p, profiles, -grid.theta_in(j), &rates, &generations, guided)) };
            let mirror = mirror.as_ref().unwrap_or(&at);
            exit_weights[1].extend_from_slice(&mirror.exit_weights);
            negative.extend_from_slice(&mirror.by_offset);
            exit_weights[0].extend(at.exit_weights);
            positive.extend(at.by_offset);
        }
        Self { step, angles: count, by_offset: [positive, negative], n_h: grid.n_h, exit_weights, n_exit, later, n_out }
    }

    /// The bin probabilities over exit z of the light that scattered again, at entry `at` (its
    /// two neighbouring angles and their weights).
    pub(super) fn later_bins(&self, at: ExitAngle) -> [(&[f64], f64); 2] {
        let n = self.n_out;
        let row = |i: usize| &self.later[i * n..(i + 1) * n];
        if self.angles == 1 {
            return [(row(0), 1.0), (row(0), 0.0)];
        }
        [(row(at.i), 1.0 - at.t), (row(at.i + 1), at.t)]
    }

    /// How many entry angles the factor is tabulated at (from θ_t = 0, the tables' spacing).
    pub(super) fn angles(&self) -> usize {
        self.angles
    }

    /// The interpolation position of θ_t (radians, either sign) for [`Self::exit_weight`].
    pub(super) fn exit_angle(&self, theta_t: f64) -> ExitAngle {
        let last = self.angles - 1;
        if last == 0 {
            return ExitAngle { i: 0, t: 0.0 };
        }
        let x = (theta_t.abs() / self.step).min(last as f64);
        let i = (x.floor() as usize).min(last - 1);
        ExitAngle { i, t: x - i as f64 }
    }

    /// The share of the light leaving the medulla at axial cosine `z` (the fiber's frame: + along
    /// the axis the scales' normals lean toward), at the entry angle `at` (`negative` if θ_t < 0),
    /// that gets out of the fiber before it scatters again: 0 where the boundary reflects it all
    /// (η |z| ≥ 1).
    pub(super) fn exit_weight(&self, at: ExitAngle, z: f64, negative: bool) -> f64 {
        let n = 2 * self.n_exit;
        let k = (((z + 1.0) * self.n_exit as f64) as usize).min(n - 1);
        let weights = &self.exit_weights[negative as usize];
        let w0 = weights[at.i * n + k];
        if at.t == 0.0 {
            return w0;
        }
        w0 + at.t * (weights[(at.i + 1) * n + k] - w0)
    }

    /// E and the part of it that scattered again, at entry `at` (of θ_t, `negative` if θ_t < 0)
    /// for light whose first walk enters the medulla at offset |h| `h_abs` (medulla radii).
    pub(super) fn at_offset(&self, at: ExitAngle, h_abs: f64, negative: bool) -> [Rgb; 2] {
        let table = &self.by_offset[negative as usize];
        if self.n_h == 1 {
            return table[0];
        }
        let lh = crate::medulla::Lerp::at(h_abs * (self.n_h - 1) as f64, self.n_h);
        let last = self.angles - 1;
        let (i0, i1) = (at.i, (at.i + 1).min(last));
        let mut out = [Rgb::ZERO; 2];
        for (i, wi) in [(i0, 1.0 - at.t), (i1, at.t)] {
            for (h, wh) in [(lh.i0, 1.0 - lh.t), (lh.i1, lh.t)] {
                let w = wi * wh;
                if w != 0.0 {
                    let v = table[i * self.n_h + h];
                    out[0] = out[0] + v[0] * w;
                    out[1] = out[1] + v[1] * w;
                }
            }
        }
        out
    }

}

/// The medulla's optical radius σ_m,s κ projected onto the cross-section for light whose axial
/// direction makes `planar` = cos θ (inside the fiber) with it, as the model's table lookups take
/// it: the tables' walks enter perpendicular to the axis.
pub(super) fn projected_optical_radius(p: &FiberParams, planar: f64) -> f64 {
    p.sigma_ms * p.kappa / planar.max(1e-6)
}

/// What [`escape_at`] finds at one entry angle.
struct EscapeAt {
    /// Per entry offset of the tables: E and its part that scattered again.
    by_offset: Vec<[Rgb; 2]>,
    /// Per signed z bin (2 n_exit over [−1, 1]): the share of an exit there that gets out before
    /// it scatters again (channel mean).
    exit_weights: Vec<f64>,
    /// Per |z| bin of the exit table, both signs together: that share, and the share of an exit
    /// there that scatters in the medulla again (channel means).
    folded_out: Vec<f64>,
    folded_again: Vec<f64>,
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
                let sigma = projected_optical_radius(p, safe_sqrt(1.0 - z * z));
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
        let n_exit = at.folded_out.len();
        let exit_bin = |bin: usize| {
            let z = grid.theta_out_centre(bin).abs();
            ((z * n_exit as f64) as usize).min(n_exit - 1)
        };
        let (out_w, again_w): (Vec<f64>, Vec<f64>) = (0..n).map(|b| (at.folded_out[exit_bin(b)], at.folded_again[exit_bin(b)])).unzip();
        let first = blended_profile(profiles, projected_optical_radius(p, theta_t.cos()), p.g, theta_t);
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

/// The straight path inside the fiber of a ray at projected impact parameter κb (b in medulla
/// radii) and axial cosine z, as 3D lengths: from the boundary to the medulla (or, where it misses
/// the medulla, b ≥ 1, half the way across), and across the medulla. A crossing from boundary to
/// boundary is cortex + medulla + cortex.
#[derive(Clone, Copy, Debug)]
pub(super) struct Chord {
    pub(super) cortex: f64,
    pub(super) medulla: f64,
}

impl Chord {
    pub(super) fn new(kappa: f64, b: f64, z: f64) -> Self {
        let planar = safe_sqrt(1.0 - z * z).max(1e-12);
        let across = safe_sqrt(1.0 - (kappa * b).min(1.0).powi(2));
        let medulla = if b < 1.0 { kappa * safe_sqrt(1.0 - b * b) } else { 0.0 };
        Self { cortex: (across - medulla).max(0.0) / planar, medulla: 2.0 * medulla / planar }
    }
}

/// The boundary's reflectance for light meeting it from inside at `cos_in` to its normal (1
/// under total internal reflection).
fn inside_reflectance(p: &FiberParams, cos_in: f64) -> f64 {
    cuticle_reflectance(cos_outside(cos_in, p.eta), p.eta, p.layers)
}

/// One exit from the medulla at projected impact parameter b (medulla radii) and |axial cosine|
/// z in an untilted fiber, followed to the outer boundary and, if reflected there, back across the
/// fiber to it (the boundary hits repeat).
pub(super) struct RoundTrip {
    /// The boundary's reflectance from inside (1 under total internal reflection).
    pub(super) reflectance: f64,
    /// Transmission of one crossing of the cortex, medulla to boundary, per channel.
    pub(super) cortex: Rgb,
    /// Share of a reflected ray that crosses the medulla unscattered.
    pub(super) through: f64,
}

impl RoundTrip {
    pub(super) fn new(p: &FiberParams, b: f64, z: f64) -> Self {
        let chord = Chord::new(p.kappa, b, z);
        // Angle to the outer normal inside.
        let cos_in = safe_sqrt(1.0 - z * z) * safe_sqrt(1.0 - (p.kappa * b).powi(2));
        Self {
            reflectance: inside_reflectance(p, cos_in),
            cortex: (p.sigma_ca * -chord.cortex).exp(),
            through: (-(p.sigma_ms + p.sigma_ma) * chord.medulla).exp(),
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
    /// `sigma` is the projected optical radius at θ_t.
    fn first_walk(&self, p: &FiberParams, theta_t: f64, sigma: f64) -> Vec<f64> {
        const OFFSETS: usize = 32;
        let sin_o = p.eta * theta_t.sin();
        let eta_p = projected_index(p.eta, sin_o, safe_sqrt(1.0 - sin_o * sin_o));
        let reach = (1.0 / (eta_p * p.kappa)).min(1.0);
        let mut coarse = vec![0.0; self.half];
        for k in 0..OFFSETS {
            let h = (k as f64 + 0.5) / OFFSETS as f64 * reach;
            let scatters = -(-2.0 * sigma * safe_sqrt(1.0 - h * h)).exp_m1();
            coarse.iter_mut().zip(self.coarse_exits(h)).for_each(|(c, x)| *c += scatters * x);
        }
        self.reweighted(&coarse)
    }
}

/// The signed exit cells: b bins (projected impact parameter, medulla radii, over [0, 1]) ×
/// 2 n_exit bins of the axial cosine z over [−1, 1], b-major. The sign of z matters once the
/// boundary is tilted: its normal leans toward +x, so light moving along +x meets it more nearly
/// head-on than light moving along −x, and every reflection moves z toward −x.
#[derive(Clone, Copy, Debug)]
struct SignedCells {
    n: usize,
}

impl SignedCells {
    fn count(self) -> usize {
        2 * self.n * self.n
    }
    fn centre_b(self, ib: usize) -> f64 {
        (ib as f64 + 0.5) / self.n as f64
    }
    fn centre_z(self, jz: usize) -> f64 {
        -1.0 + (jz as f64 + 0.5) / self.n as f64
    }
    /// The cell of (b, z); b ≥ 1 is clamped to the last bin (callers only bin b < 1).
    fn of(self, b: f64, z: f64) -> usize {
        let n = self.n;
        let ib = ((b * n as f64) as usize).min(n - 1);
        let jz = (((z + 1.0) * n as f64) as usize).min(2 * n - 1);
        ib * 2 * n + jz
    }
    /// The |z| bin (of the exit table's n) of signed z bin `jz`, and whether z > 0 there.
    fn folded(self, jz: usize) -> (usize, bool) {
        if jz >= self.n { (jz - self.n, true) } else { (self.n - 1 - jz, false) }
    }
    /// Unsigned exits (the exit table's cells, b-major over (b, |z|)) split by sign: `plus[k]` is
    /// the share of |z| bin k with z > 0.
    fn split(self, exits: &[f64], plus: &[f64]) -> Vec<f64> {
        let n = self.n;
        let mut out = vec![0.0; self.count()];
        for (cell, &m) in exits.iter().enumerate() {
            let (ib, iz) = (cell / n, cell % n);
            out[ib * 2 * n + n + iz] = m * plus[iz];
            out[ib * 2 * n + n - 1 - iz] = m * (1.0 - plus[iz]);
        }
        out
    }
}

/// Per |z| bin (of `n`), the share of a walk's exits with z > 0, from the medulla's longitudinal
/// profile at entry angle θ_e (either sign; a walk entering at θ_e > 0 moves toward −z and
/// forward-scattering walks keep that sense).
fn plus_share(profiles: &MedullaProfiles, sigma: f64, g: f64, theta_e: f64, n: usize) -> Vec<f64> {
    let grid = profiles.grid();
    let profile = blended_profile(profiles, sigma, g, theta_e);
    let (mut plus, mut minus) = (vec![0.0; n], vec![0.0; n]);
    for (bin, &m) in profile.iter().enumerate() {
        let z = grid.theta_out_centre(bin);
        let k = ((z.abs() * n as f64) as usize).min(n - 1);
        if z > 0.0 { plus[k] += m } else { minus[k] += m }
    }
    plus.iter().zip(&minus).map(|(&a, &b)| if a + b > 0.0 { a / (a + b) } else { 0.5 }).collect()
}

/// Reflections followed one by one per exit; what is still inside after them is guided along the
/// fiber for good (as the physical fiber's paths dropped at its event cap) and counts as lost.
const MAX_REFLECTIONS: usize = 512;

/// Per signed exit cell and channel, what one exit from the medulla there lets out of the fiber
/// before it scatters again, and where and how much of it scatters in the medulla again (times
/// the absorption of the walk it starts): each exit followed reflection by reflection off the
/// boundary, whose normal is tilted by α along the axis as the physical fiber's is, once per
/// material.
///
/// Untilted, a ray keeps its projected impact parameter κb and its axial cosine z under every
/// reflection, so its boundary hits repeat (the geometric series of one round trip). The tilt
/// turns each reflection: z moves by −2 (d·n) sin α and b with it, so light is driven steep along
/// −x, where the boundary reflects it totally, and some of it leaves the medulla's cross-section
/// (κb > κ) and is guided along the fiber by total internal reflection, never scattered out again:
/// absorbed along the way, or lost to the far field. (Not followed, the
/// tilted presets' TT^s was 1–3.5 % too bright at θ_i = 0° to 60° against the physical fiber and
/// 1 % too dark at −60°; untilted the total energy was within 0.8 %.)
struct CellRates {
    cells: SignedCells,
    out: Vec<Rgb>,
    again: Vec<Vec<(usize, Rgb)>>,
}

impl CellRates {
    fn new(p: &FiberParams, profiles: &MedullaProfiles) -> Self {
        let kappa = p.kappa;
        let n = profiles.grid().n_exit;
        let cells = SignedCells { n };
        // The walk a re-scattered ray starts at offset b and axial cosine z is absorbed as the
        // tables say, read at the projected optical radius as the first walk's are (per (b, |z|)
        // bin centre).
        let walk: Vec<f64> = (0..n * n)
            .map(|c| {
                let (b, z) = ((c / n) as f64 + 0.5, (c % n) as f64 + 0.5);
                let (b, z) = (b / n as f64, z / n as f64);
                let slice = profiles.slice(projected_optical_radius(p, safe_sqrt(1.0 - z * z)), p.g);
                profiles.transmission_in(&slice, b, p.sigma_ma * kappa)
            })
            .collect();
        let sigma_t = p.sigma_ms + p.sigma_ma;
        let (sa, ca) = p.alpha.sin_cos();
        // The hit point is put at +y: its outward radial is ŷ, the tilted normal leans toward +x.
        let normal = Vec3::new(sa, ca, 0.0);
        let mut rates = Self { cells, out: vec![Rgb::ZERO; cells.count()], again: vec![Vec::new(); cells.count()] };
        for ib in 0..n {
            for jz in 0..2 * n {
                let cell = ib * 2 * n + jz;
                let (mut b, mut z) = (cells.centre_b(ib), cells.centre_z(jz));
                // From the medulla to the boundary.
                let mut w = (p.sigma_ca * -Chord::new(kappa, b, z).cortex).exp();
                let mut out = Rgb::ZERO;
                let mut again: Vec<(usize, Rgb)> = Vec::new();
                for _ in 0..MAX_REFLECTIONS {
                    let planar = safe_sqrt(1.0 - z * z);
                    let d = Vec3::new(z, planar * safe_sqrt(1.0 - kappa * kappa * b * b), planar * kappa * b);
                    let cos_in = d.dot(normal).clamp(0.0, 1.0);
                    let f = inside_reflectance(p, cos_in);
                    out = out + w * (1.0 - f);
                    w = w * f;
                    if !(w.max_channel() > 1e-10) {
                        break;
                    }
                    let (back, _) = facets::reflect_off_facet(d, -normal, cos_in, -Vec3::Y);
                    let back = back.normalized();
                    let planar = (back.y * back.y + back.z * back.z).sqrt();
                    if !(planar > 1e-9) {
                        break; // along the axis: it never meets the boundary again
                    }
                    z = back.x;
                    b = back.z.abs() / planar / kappa.max(1e-12);
                    // Across the fiber: the cortex, the medulla (unless the ray now misses it:
                    // guided light), the cortex.
                    let chord = Chord::new(kappa, b, z);
                    let cortex = (p.sigma_ca * -chord.cortex).exp();
                    w = w * cortex;
                    if chord.medulla > 0.0 && sigma_t > 0.0 {
                        let scatter = p.sigma_ms / sigma_t * -(-sigma_t * chord.medulla).exp_m1();
                        let to = cells.of(b, z);
                        let (tb, tz) = (to / (2 * n), cells.folded(to % (2 * n)).0);
                        let sent = w * (scatter * walk[tb * n + tz]);
                        match again.iter_mut().find(|(c, _)| *c == to) {
                            Some((_, a)) => *a = *a + sent,
                            None => again.push((to, sent)),
                        }
                        w = w * (-sigma_t * chord.medulla).exp();
                    }
                    w = w * cortex;
                }
                rates.out[cell] = out;
                rates.again[cell] = again;
            }
        }
        rates
    }
}

/// What one signed exit distribution gives when followed through the boundary: per channel the
/// share that gets out before scattering again (A), per signed cell what it sends back to scatter
/// there (times the absorption of the walk it starts), and per signed z bin of the start the mass,
/// its part that gets out at once and its part that scatters again (channel means).
struct ExitSums {
    escaped: Rgb,
    sent: Vec<Rgb>,
    mass_z: Vec<f64>,
    out_z: Vec<f64>,
    again_z: Vec<f64>,
}

fn exit_sums(rates: &CellRates, exits: &[f64]) -> ExitSums {
    let cells = rates.cells;
    let n = cells.n;
    let mut sums = ExitSums { escaped: Rgb::ZERO, sent: vec![Rgb::ZERO; cells.count()], mass_z: vec![0.0; 2 * n], out_z: vec![0.0; 2 * n], again_z: vec![0.0; 2 * n] };
    for (cell, &mass) in exits.iter().enumerate() {
        if mass <= 0.0 {
            continue;
        }
        let iz = cell % (2 * n);
        sums.mass_z[iz] += mass;
        let out = rates.out[cell];
        sums.escaped = sums.escaped + out * mass;
        sums.out_z[iz] += mass * out.mean();
        for &(to, a) in &rates.again[cell] {
            sums.sent[to] = sums.sent[to] + a * mass;
            sums.again_z[iz] += mass * a.mean();
        }
    }
    sums
}

/// The light sent back into the medulla, followed generation by generation. Light reflected
/// back crosses the medulla at its impact parameter b and axial cosine z (the tilt moves both a
/// little at every reflection, [`CellRates`]), so the walk it starts is one entering at offset b
/// and angle θ_e = −asin z, and leaves with that offset's impact parameters (`cn_impact`), that
/// angle's exit geometry and that angle's split of z by sign: light trapped near the rim, or too
/// steep to get out (|z| > 1/η), starts walks that leave near the rim, or steep, and are trapped
/// again. (A renewal, every later generation leaving as the tables' walks from uniform offsets
/// do, let the re-scattered light of untilted red-fox at 0° out 1.3× too easily against a
/// physical fiber: 0.105 per photon against 0.082; this chain gives 0.096.) The state is the
/// signed exit cell (b, z).
struct Generations {
    cells: SignedCells,
    half: usize,
    /// Per entry |z| bin and b bin, the |b| distribution (the `cn_impact` table's coarse bins)
    /// of the walks it starts.
    coarse: Vec<Vec<Vec<f64>>>,
    /// Per signed entry z bin and coarse |b| bin, where (signed cells) the walks entering at that
    /// angle leave if they leave in that coarse bin: the walk from entry (b, z) leaves with
    /// Σ_c coarse[|z|][b][c] · split[z][c]. Each as the first cell with mass and the run from
    /// there to the last (a coarse bin's exits lie in its own b bins).
    split: Vec<Vec<(usize, Vec<f64>)>>,
    /// Per signed entry cell and channel: the share of the light that scatters there (entering
    /// the walk it starts) that gets out of the fiber in the end, over every later generation.
    eventual: Vec<Rgb>,
}

impl Generations {
    fn new(p: &FiberParams, profiles: &MedullaProfiles, rates: &CellRates) -> Self {
        let cells = rates.cells;
        let n = cells.n;
        let half = profiles.grid().n_impact / 2;
        let (mut coarse, mut split) = (Vec::with_capacity(n), vec![Vec::new(); 2 * n]);
        for iz in 0..n {
            let z = cells.centre_z(n + iz);
            let sigma = projected_optical_radius(p, safe_sqrt(1.0 - z * z));
            // The walks' impact parameters and exit geometry depend on |θ_e| only; the split of
            // their exits by the sign of z does not.
            let walks = WalkExits::at(p, profiles, z.asin(), sigma);
            let unsigned: Vec<Vec<f64>> = (0..half).map(|c| walks.reweighted(&(0..half).map(|k| if k == c { 1.0 } else { 0.0 }).collect::<Vec<_>>())).collect();
            for jz in [n + iz, n - 1 - iz] {
                let theta_e = -cells.centre_z(jz).asin();
                let plus = plus_share(profiles, sigma, p.g, theta_e, n);
                // The exits of the walks at this entry angle, one coarse |b| bin at a time.
                split[jz] = unsigned
                    .iter()
                    .map(|exits| {
                        let signed = cells.split(exits, &plus);
                        let first = signed.iter().position(|&w| w > 0.0).unwrap_or(0);
                        let last = signed.iter().rposition(|&w| w > 0.0).map_or(first, |l| l + 1);
                        (first, signed[first..last].to_vec())
                    })
                    .collect();
            }
            coarse.push((0..n).map(|ib| walks.coarse_exits(cells.centre_b(ib))).collect());
        }
        let mut generations = Self { cells, half, coarse, split, eventual: Vec::new() };
        generations.eventual = generations.solve(rates);
        generations
    }

    /// G[e] = Σ_x M[e][x] (out[x] + Σ_y again[x → y] G[y]) with
    /// M[(b, z)] = Σ_c coarse[|z|][b][c] split[z][c], iterated from G = 0 (each sweep adds a
    /// generation; the iterates rise to the solution) until no entry moves by more than 10⁻¹⁰.
    /// Solved once per material, for every entry angle.
    fn solve(&self, rates: &CellRates) -> Vec<Rgb> {
        let (cells, half) = (self.cells, self.half);
        let n = cells.n;
        let mut g = vec![Rgb::ZERO; cells.count()];
        for _ in 0..5000 {
            let value: Vec<Rgb> = (0..cells.count()).map(|x| rates.again[x].iter().fold(rates.out[x], |acc, &(y, a)| acc + a * g[y])).collect();
            // What gets out in the end of a walk entering at signed z bin jz that leaves in coarse bin c.
            let h: Vec<Rgb> = (0..2 * n * half)
                .map(|k| {
                    let (first, run) = &self.split[k / half][k % half];
                    run.iter().zip(&value[*first..]).fold(Rgb::ZERO, |acc, (&w, &v)| if w > 0.0 { acc + v * w } else { acc })
                })
                .collect();
            let mut change = 0.0f64;
            for (cell, slot) in g.iter_mut().enumerate() {
                let (ib, jz) = (cell / (2 * n), cell % (2 * n));
                let iz = cells.folded(jz).0;
                let next = self.coarse[iz][ib].iter().enumerate().fold(Rgb::ZERO, |acc, (c, &w)| acc + h[jz * half + c] * w);
                change = (0..3).fold(change, |m, ch| m.max((next.0[ch] - slot.0[ch]).abs()));
                *slot = next;
            }
            if !(change > 1e-10) {
                break;
            }
        }
        g
    }

    /// What of `sent` (per signed cell and channel: light sent back to scatter there) gets out in
    /// the end, per channel.
    fn escaping(&self, sent: &[Rgb]) -> Rgb {
        sent.iter().zip(&self.eventual).fold(Rgb::ZERO, |acc, (&s, &g)| acc + s * g)
    }
}

/// E and B from what the first walk lets out and what later generations do, per channel.
fn outcome(p: &FiberParams, first: Rgb, later: Rgb, guided: GuidedLight) -> (Rgb, Rgb) {
    let (mut e, mut b) = (Rgb::ZERO, Rgb::ZERO);
    for c in 0..3 {
        let total = first.0[c] + later.0[c];
        // Nothing is absorbed: what is missing from `total` is the guided light (and the last
        // 10⁻¹⁰ of each exit's reflections). Returned, E is exactly 1, so that a lossless fiber's
        // energies sum to 1.
        let v = if guided.lets_out(p, c) { 1.0 } else { total };
        e.0[c] = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
        b.0[c] = if total > 0.0 && total.is_finite() { (later.0[c] / total).clamp(0.0, 1.0) } else { 0.0 };
    }
    (e, b)
}

/// For light that entered the medulla at angle θ_t inside the fiber (either sign: the tilt tells
/// them apart): per entry offset of the tables, E and its part that scattered again (the first
/// walk leaves with that offset's impact parameters and that angle's split of z by sign, and what
/// it sends back follows [`Generations`]); and the per-latitude escape weights of the first walk
/// from every offset light reaches ([`WalkExits::first_walk`]).
fn escape_at(p: &FiberParams, profiles: &MedullaProfiles, theta_t: f64, rates: &CellRates, generations: &Generations, guided: GuidedLight) -> EscapeAt {
    // The azimuthal and longitudinal tables are read at the projected optical radius, as the
    // model's lookups are.
    let sigma = projected_optical_radius(p, theta_t.cos());
    let walks = WalkExits::at(p, profiles, theta_t, sigma);
    let cells = rates.cells;
    let plus = plus_share(profiles, sigma, p.g, theta_t, cells.n);
    let first = exit_sums(rates, &cells.split(&walks.first_walk(p, theta_t, sigma), &plus));
    // Per coarse |b| bin of the walks' exits, what its exits let out at once and in the end: the
    // exits of an offset are a mixture of those bins.
    let per_bin: Vec<[Rgb; 2]> = (0..walks.half)
        .map(|c| {
            let one: Vec<f64> = (0..walks.half).map(|k| if k == c { 1.0 } else { 0.0 }).collect();
            let sums = exit_sums(rates, &cells.split(&walks.reweighted(&one), &plus));
            [sums.escaped, generations.escaping(&sums.sent)]
        })
        .collect();
    let by_offset = walks
        .by_offset
        .iter()
        .map(|coarse| {
            let total: f64 = coarse.iter().sum();
            let [first, later] = coarse.iter().zip(&per_bin).fold([Rgb::ZERO; 2], |acc, (&w, v)| {
                let w = if total > 0.0 { w / total } else { 0.0 };
                [acc[0] + v[0] * w, acc[1] + v[1] * w]
            });
            let (e, b) = outcome(p, first, later, guided);
            [e, e * b]
        })
        .collect();
    let n = cells.n;
    let share = |m: f64, o: f64| if m > 0.0 { (o / m).clamp(0.0, 1.0) } else { 0.0 };
    let fold = |v: &[f64], k: usize| v[n + k] + v[n - 1 - k];
    EscapeAt {
        by_offset,
        exit_weights: first.mass_z.iter().zip(&first.out_z).map(|(&m, &o)| share(m, o)).collect(),
        folded_out: (0..n).map(|k| share(fold(&first.mass_z, k), fold(&first.out_z, k))).collect(),
        folded_again: (0..n).map(|k| share(fold(&first.mass_z, k), fold(&first.again_z, k))).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn embedded() -> &'static MedullaProfiles {
        MedullaProfiles::embedded()
    }

    /// E and its part that scattered again at θ_t and entry offset h.
    fn at(e: &EscapeFactor, theta_t: f64, h: f64) -> [Rgb; 2] {
        e.at_offset(e.exit_angle(theta_t), h, theta_t < 0.0)
    }

    /// The share of the scattered lobes' energy that scattered again, for light arriving at
    /// θ_i = 0: what the physical fiber's exit oracle measures.
    fn frame_rescattered(p: FiberParams) -> Rgb {
        super::super::quadrature::Quadrature::with_profiles(p, embedded()).prepare(crate::Vec3::new(0.0, 0.0, 1.0)).rescattered.share
    }

    #[test]
    fn without_absorption_everything_gets_out() {
        for name in crate::params::PRESET_NAMES {
            let p = FiberParams::preset(name).unwrap().lossless();
            let e = EscapeFactor::new(&p, embedded(), GuidedLight::Returned);
            for theta in [0.0, 0.3, 0.7, 1.5] {
                for h in [0.0, 0.37, 0.8, 1.0] {
                    let [escape, later] = at(&e, theta, h);
                    assert_eq!(escape, Rgb::splat(1.0), "{name} at θ_t {theta}, h {h}");
                    assert!(later.0.iter().all(|&l| (0.0..=1.0).contains(&l)), "{name} at θ_t {theta}, h {h}: {later:?}");
                }
            }
        }
    }

    #[test]
    fn absorption_keeps_light_in_and_the_factor_stays_a_fraction() {
        let base = FiberParams::preset("red-fox").unwrap();
        let mut last = Rgb::splat(1.0);
        for s in [0.0, 1e-6, 0.1, 1.0, 10.0, 1e3, 1e4] {
            let p = FiberParams { sigma_ca: Rgb::splat(s), ..base };
            let e = EscapeFactor::new(&p, embedded(), GuidedLight::Returned);
            for theta in [0.0, 0.4, 0.7] {
                for h in [0.0, 0.5, 1.0] {
                    let v = at(&e, theta, h)[0];
                    assert!(v.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "σ_c,a {s}: {v:?}");
                }
            }
            let v = at(&e, 0.0, 0.3)[0];
            assert!(v.0[0] <= last.0[0] + 1e-12, "σ_c,a {s}: {} after {}", v.0[0], last.0[0]);
            last = v;
        }
        // Opaque cortex: nothing that scattered gets out.
        assert!(last.0[0] < 1e-6, "{last:?}");
        // Medulla absorption alone also keeps light in.
        let p = FiberParams { sigma_ca: Rgb::ZERO, sigma_ma: 2.0, ..base };
        assert!(at(&EscapeFactor::new(&p, embedded(), GuidedLight::Returned), 0.0, 0.3)[0].0[1] < 0.95);
    }

    #[test]
    fn a_boundary_that_reflects_nothing_sends_nothing_back_to_scatter_again() {
        // η → 1: the boundary lets every exit out at once, so no light scatters twice and every
        // latitude gets out as far as the cortex lets it.
        let p = FiberParams { eta: 1.0 + 1e-9, ..FiberParams::preset("red-fox").unwrap() };
        let e = EscapeFactor::new(&p, embedded(), GuidedLight::Returned);
        for theta in [0.0, 0.6, 1.4] {
            for h in [0.0, 0.5, 1.0] {
                let later = at(&e, theta, h)[1];
                assert!(later.0.iter().all(|&b| b < 1e-6), "θ {theta}, h {h}: {later:?}");
            }
            assert!(e.exit_weight(e.exit_angle(theta), 0.5, false) > 0.1 && e.exit_weight(e.exit_angle(theta), -0.5, true) > 0.1);
        }
        // η = 1.55 reflects everything at |z| ≥ 1/η. Of what gets out of untilted red-fox at
        // θ_i = 0, 0.212 scattered in the medulla again (the physical fiber: 0.203 in green,
        // `simulator/examples/exit_oracle.rs`), and of lossless red-fox 0.427 (physical 0.422).
        let p = FiberParams { alpha: 0.0, ..FiberParams::preset("red-fox").unwrap() };
        let e = EscapeFactor::new(&p, embedded(), GuidedLight::Returned);
        assert_eq!(e.exit_weight(e.exit_angle(0.0), 0.99, false), 0.0);
        assert_eq!(e.exit_weight(e.exit_angle(0.0), -0.99, false), 0.0);
        let b = frame_rescattered(p).0[1];
        assert!((0.18..0.24).contains(&b), "B {b}");
        let b = frame_rescattered(p.lossless()).0[1];
        assert!((0.40..0.45).contains(&b), "lossless B {b}");
    }

    #[test]
    fn the_edges_of_the_parameter_space_give_finite_fractions() {
        let base = FiberParams::preset("red-fox").unwrap();
        for (kappa, sigma_ms, g, eta) in [(0.999, 3.0, 0.79, 1.55), (1e-3, 3.0, 0.0, 1.55), (0.5, 1e4, 0.95, 1.55), (0.5, 1e-9, 0.5, 1.55), (0.86, 3.15, 0.79, 1.0001), (0.86, 3.15, 0.79, 3.0)] {
            let p = FiberParams { kappa, sigma_ms, g, eta, ..base };
            let e = EscapeFactor::new(&p, embedded(), GuidedLight::Returned);
            for theta in [0.0, 0.5, -0.5, std::f64::consts::FRAC_PI_2] {
                for h in [0.0, 0.5, 1.0] {
                    let [v, later] = at(&e, theta, h);
                    assert!(v.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta} h {h}: {v:?}");
                    assert!(later.0.iter().zip(&v.0).all(|(l, v)| l.is_finite() && (0.0..=*v + 1e-12).contains(l)), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta} h {h}: {later:?} of {v:?}");
                }
                let b = frame_rescattered(p);
                assert!(b.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "κ {kappa} σ {sigma_ms} g {g} η {eta}: B {b:?}");
                let at = e.exit_angle(theta);
                for z in [-1.0, -0.999, -1.0 / eta, 0.0, 0.3, 1.0 / eta, 0.999, 1.0] {
                    let w = e.exit_weight(at, z, theta < 0.0);
                    assert!(w.is_finite() && (0.0..=1.0).contains(&w), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta} z {z}: weight {w}");
                }
            }
        }
    }

    /// What one exit cell lets out and what it sends back to scatter (in total), per channel.
    /// Without absorption the rest, 1 minus the two, is what the tilted boundary guides along the
    /// fiber for good.
    fn fates(rates: &CellRates, cell: usize) -> (Rgb, Rgb) {
        let again = rates.again[cell].iter().fold(Rgb::ZERO, |acc, &(_, a)| acc + a);
        (rates.out[cell], again)
    }

    #[test]
    fn untilted_the_chain_is_the_round_trips_series() {
        // α = 0: every reflection keeps b and z, so an exit's fate is the geometric series of one
        // round trip, the same for z and −z, and everything it sends back scatters in its own cell.
        let p = FiberParams { alpha: 0.0, ..FiberParams::preset("red-fox").unwrap() };
        let rates = CellRates::new(&p, embedded());
        let cells = rates.cells;
        let n = cells.n;
        for (ib, jz) in [(0, n), (3, n + 5), (9, n + 2), (12, n + 9), (15, 2 * n - 1), (5, n - 4)] {
            let (b, z) = (cells.centre_b(ib), cells.centre_z(jz));
            let rt = RoundTrip::new(&p, b, z.abs());
            let cell = ib * 2 * n + jz;
            let mirror = ib * 2 * n + (2 * n - 1 - jz);
            for c in 0..3 {
                let a = rt.cortex.0[c];
                let want = a * (1.0 - rt.reflectance) / (1.0 - rt.reflectance * a * a * rt.through);
                let got = rates.out[cell].0[c];
                assert!((got - want).abs() <= 1e-9 * want.max(1e-300), "b {b} z {z} channel {c}: {got} against {want}");
                assert!((rates.out[mirror].0[c] - got).abs() <= 1e-12, "b {b} z {z}: not even in z");
            }
            assert!(rates.again[cell].iter().all(|&(to, _)| to == cell), "b {b} z {z}: sent elsewhere {:?}", rates.again[cell]);
        }
    }

    #[test]
    fn the_tilt_lets_light_toward_its_lean_out_and_guides_some_for_good() {
        let base = FiberParams::preset("example-b").unwrap();
        // Without absorption outside the medulla's scattering, an exit gets out, scatters again
        // or is guided along the fiber (lost); untilted nothing is lost.
        let clear = |alpha: f64| FiberParams { alpha, sigma_ca: Rgb::ZERO, sigma_ma: 0.0, ..base };
        let (untilted, tilted) = (CellRates::new(&clear(0.0), embedded()), CellRates::new(&clear(base.alpha), embedded()));
        let cells = untilted.cells;
        let (mut lost_max, mut lost_min) = (0.0f64, 1.0f64);
        for cell in 0..cells.count() {
            let (out, again) = fates(&untilted, cell);
            assert!((out.0[1] + again.0[1] - 1.0).abs() < 1e-8, "untilted cell {cell}: {} + {}", out.0[1], again.0[1]);
            let (out, again) = fates(&tilted, cell);
            let lost = 1.0 - out.0[1] - again.0[1];
            assert!(lost > -1e-9, "tilted cell {cell}: more than came in ({lost})");
            lost_max = lost_max.max(lost);
            lost_min = lost_min.min(lost);
        }
        assert!(lost_max > 0.01, "the tilt guides nothing: {lost_max}");
        assert!(lost_min < 1e-6, "every cell loses light: {lost_min}");
        // Near the critical angle, light moving toward the lean (+x) gets out at once more easily
        // than its mirror image.
        let p = FiberParams { alpha: base.alpha, ..base };
        let rates = CellRates::new(&p, embedded());
        let n = cells.n;
        let z_bin = ((1.0 / p.eta) * n as f64) as usize; // the |z| bin holding 1/η
        let (plus, minus) = (n + z_bin, n - 1 - z_bin);
        for ib in [0, 4, 8] {
            let (o_plus, o_minus) = (rates.out[ib * 2 * n + plus].0[1], rates.out[ib * 2 * n + minus].0[1]);
            assert!(o_plus > o_minus, "b bin {ib}: +z {o_plus} against −z {o_minus}");
        }
    }

    #[test]
    fn the_escape_depends_on_the_sign_of_the_entry_angle_only_with_the_tilt() {
        for (alpha, differs) in [(0.0, false), (FiberParams::preset("example-b").unwrap().alpha, true)] {
            let p = FiberParams { alpha, ..FiberParams::preset("example-b").unwrap() };
            let e = EscapeFactor::new(&p, embedded(), GuidedLight::Returned);
            let (pos, neg) = (at(&e, 0.4, 0.5)[0], at(&e, -0.4, 0.5)[0]);
            let gap = (pos.0[1] - neg.0[1]).abs();
            if differs {
                assert!(gap > 1e-4, "α {alpha}: {pos:?} against {neg:?}");
            } else {
                assert!(gap < 1e-12, "α {alpha}: {pos:?} against {neg:?}");
            }
        }
    }
}
