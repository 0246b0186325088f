//! Where the first walk's light leaves the fiber in azimuth: the medulla's exit azimuth turned by
//! the outer boundary.
//!
//! The medulla tables were walked in an index-matched cylinder, so their exit azimuth is the
//! direction of the ray as it leaves the medulla, not as it leaves the fiber. On its way out the
//! ray keeps its projected impact parameter κb (b in medulla radii) and its axial cosine z, and at
//! the boundary either refracts out, turned by γ_o − γ (sin γ = κ|b|, sin γ_o = η′(z) κ|b| with the
//! Bravais index η′ of that z), or is reflected, turned by π − 2γ, crosses the fiber and meets the
//! boundary again at the same angle. Both turns have the sense of the ray's circulation about the
//! axis, the sign of b. So light leaving the medulla at (φ, b) leaves the fiber at
//! φ + sign(b) [k (π − 2γ) + γ_o − γ] after k reflections, with the weight T (R A²τ)ᵏ A of the
//! escape factor's round trip ([`RoundTrip`]; τ the medulla crossed unscattered; what scatters
//! there is the later generations', uniform in φ). Against a physical fiber this is the φ
//! marginal the model missed (docs/single-fiber-model.md, "The first walk turned").
//!
//! [`TurnedProfiles`] holds, per material, that distribution at the escape factor's entry angles
//! θ_t and the tables' entry offsets: the medulla's joint of exit azimuth and signed impact
//! parameter (`cn_impact`, blended in σ and g at the θ_t node's projected optical radius) turned
//! by a kernel per |b| bin. The kernel weights each exit-table cell (b, z) by its mass in the
//! medulla's exit geometry at that θ_t. Before the turn, the joint is weighted per φ by how much
//! of what leaves the medulla toward that azimuth gets out: forward more than backward, since
//! forward exits keep a small |z| ([`escape_by_azimuth`]). Lookups interpolate linearly in θ_t and
//! h, and sampling picks a corner by its weight, so it stays exact.

use super::escape::{ExitAngle, RoundTrip, projected_optical_radius};
use crate::math::{PI, TAU, safe_sqrt};
use crate::medulla::{Lerp, MedullaProfiles, ProfileGrid, periodic_segment_cdf, sample_between_centres};
use crate::sampling::choose;
use crate::FiberParams;

/// Reflections followed one by one; what is left after them is spread uniformly in φ (it has
/// turned by so many angles that its direction is lost), and it is at most (R A²τ)^256.
const MAX_REFLECTIONS: usize = 256;
/// Sub-samples of b per exit-geometry bin for the turn (the turn varies fastest near |b| = 1).
const SUBSAMPLES: usize = 4;

/// The turned azimuthal profiles of one material.
#[derive(Clone, Debug)]
pub(super) struct TurnedProfiles {
    n_h: usize,
    n_phi: usize,
    /// [θ_t node][h][φ] bin probabilities (each profile sums to 1), at the bin centres of the
    /// medulla's azimuthal table.
    values: Vec<f64>,
    /// The segment CDF of each profile (periodic, between bin centres).
    cdf: Vec<f64>,
}

/// Interpolation corners of one lookup: offsets of 4 profiles (θ_t pair × h pair) and weights.
#[derive(Clone, Copy, Debug)]
pub(super) struct TurnedCorners {
    cells: [usize; 4],
    weights: [f64; 4],
}

/// Per |b| bin of the `cn_impact` table, the distribution of the turn of what gets out, as masses
/// on the azimuthal grid's offsets (offset k: a turn of k · 2π/n_phi, split linearly between the
/// two nearest offsets). Not normalised: the sum is the share that gets out of the fiber before
/// scattering again, so the turn also weights each |b| by its escape. Also, per |z| bin of the
/// exit geometry, the share that gets out (over b, as the exits fall).
fn turn_kernel(p: &FiberParams, exits: &[f64], n_exit: usize, n_phi: usize, half: usize) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut kernel = vec![vec![0.0; n_phi]; half];
    let mut mass = vec![0.0; half];
    let (mut out_z, mut mass_z) = (vec![0.0; n_exit], vec![0.0; n_exit]);
    let step = TAU / n_phi as f64;
    let splat = |row: &mut Vec<f64>, turn: f64, w: f64| {
        let x = turn.rem_euclid(TAU) / step;
        let k = (x.floor() as usize).min(n_phi - 1);
        let t = x - k as f64;
        row[k] += w * (1.0 - t);
        row[(k + 1) % n_phi] += w * t;
    };
    for (ib, cells) in exits.chunks_exact(n_exit).enumerate() {
        for sub in 0..SUBSAMPLES {
            let b = (ib as f64 + (sub as f64 + 0.5) / SUBSAMPLES as f64) / n_exit as f64;
            let bin = ((b * half as f64) as usize).min(half - 1);
            let sin_g = p.kappa * b;
            let gamma = sin_g.asin();
            for (iz, &m) in cells.iter().enumerate() {
                let m = m / SUBSAMPLES as f64;
                if !(m > 0.0) {
                    continue;
                }
                mass[bin] += m;
                mass_z[iz] += m;
                let z = (iz as f64 + 0.5) / n_exit as f64;
                // The projected index of a ray with axial cosine z inside; beyond η z = 1 the
                // boundary reflects everything (and RoundTrip's reflectance is 1).
                let outside = 1.0 - p.eta * p.eta * z * z;
                if !(outside > 0.0) {
                    continue;
                }
                let sin_o = p.eta * safe_sqrt(1.0 - z * z) / outside.sqrt() * sin_g;
                if !(sin_o < 1.0) {
                    continue;
                }
                let rt = RoundTrip::new(p, b, z);
                let exit_turn = sin_o.asin() - gamma;
                let reflection_turn = PI - 2.0 * gamma;
                // Per channel the first pass and the ratio of one round trip; the kernel is
                // their channel mean, as the escape factor's latitude weights are.
                let first: [f64; 3] = std::array::from_fn(|c| rt.cortex.0[c] * (1.0 - rt.reflectance));
                let ratio: [f64; 3] = std::array::from_fn(|c| rt.reflectance * rt.cortex.0[c] * rt.cortex.0[c] * rt.through);
                let mut power = [1.0; 3];
                for k in 0..MAX_REFLECTIONS {
                    let w = (0..3).map(|c| first[c] * power[c]).sum::<f64>() / 3.0;
                    out_z[iz] += m * w;
                    splat(&mut kernel[bin], exit_turn + k as f64 * reflection_turn, m * w);
                    power.iter_mut().zip(&ratio).for_each(|(q, r)| *q *= r);
                    if power.iter().all(|&q| q < 1e-9) {
                        break;
                    }
                }
                // The series not followed: its geometric tail, uniformly.
                let tail = (0..3).map(|c| if ratio[c] < 1.0 { first[c] * power[c] / (1.0 - ratio[c]) } else { 0.0 }).sum::<f64>() / 3.0;
                if tail > 0.0 {
                    out_z[iz] += m * tail;
                    kernel[bin].iter_mut().for_each(|x| *x += m * tail / n_phi as f64);
                }
            }
        }
    }
    for (row, &m) in kernel.iter_mut().zip(&mass) {
        if m > 0.0 {
            row.iter_mut().for_each(|x| *x /= m);
        }
    }
    let by_z = out_z.iter().zip(&mass_z).map(|(&o, &m)| if m > 0.0 { o / m } else { 0.0 }).collect();
    (kernel, by_z)
}

/// The share of the first walk that gets out, for the walks that leave the medulla backward and
/// forward: the share per |z| (`by_z`, from the turn kernel) averaged over each hemisphere's
/// latitudes (`back`, `fwd`: bin probabilities over sin θ ∈ [−1, 1), as the medulla tables hold
/// them). Walks that leave forward keep the axial direction they came in with and meet the
/// boundary more steeply, where less is reflected; those that leave backward have scattered more
/// and spread in z. In the physical fiber (`exit_oracle`'s per-φ escape, lossless fur at 0°) the
/// share of the first walk that gets out falls from 0.81 forward to 0.69 backward at |b| < 0.25,
/// where the model had one share per |b| (docs/single-fiber-model.md, "The first walk's escape by
/// azimuth").
fn hemisphere_shares(by_z: &[f64], back: &[f64], fwd: &[f64]) -> [f64; 2] {
    let (n_z, n) = (by_z.len(), back.len());
    // Signed bin i covers sin θ ∈ [−1 + 2i/n, −1 + 2(i + 1)/n): its |z| bin of n_z over [0, 1].
    let share = |hist: &[f64]| {
        let (mut out, mut mass) = (0.0, 0.0);
        for (i, &w) in hist.iter().enumerate() {
            let z = (-1.0 + (2.0 * i as f64 + 1.0) / n as f64).abs();
            out += w * by_z[((z * n_z as f64) as usize).min(n_z - 1)];
            mass += w;
        }
        if mass > 0.0 { out / mass } else { 0.0 }
    };
    [share(back), share(fwd)]
}

/// How much more of the first walk gets out toward each exit azimuth than on average, per bin of
/// the medulla's azimuthal table: the two hemispheres' shares ([`hemisphere_shares`]) blended by
/// w_back = (π − |φ|)/π, as their latitudes are ([`super::scattered_latitudes`]), and normalised
/// under `marginal` (the medulla's azimuthal profile, bin probabilities over φ ∈ [−π, π), 0 back
/// toward the source), so it moves light between azimuths and keeps the first walk's energy.
fn escape_by_azimuth([c_back, c_fwd]: [f64; 2], marginal: &[f64]) -> Vec<f64> {
    let n_phi = marginal.len();
    let factor: Vec<f64> = (0..n_phi)
        .map(|k| {
            let w_back = 1.0 - (-PI + (k as f64 + 0.5) * TAU / n_phi as f64).abs() / PI;
            w_back * c_back + (1.0 - w_back) * c_fwd
        })
        .collect();
    let mean: f64 = factor.iter().zip(marginal).map(|(f, p)| f * p).sum::<f64>() / marginal.iter().sum::<f64>();
    if mean > 0.0 && mean.is_finite() { factor.iter().map(|f| f / mean).collect() } else { vec![1.0; n_phi] }
}

/// The joint (φ, signed b) of one cell turned by the kernel: bin probabilities over φ, or the
/// joint's marginal where nothing gets out (then the part is never weighted).
fn turned(grid: &ProfileGrid, joint: &[f64], kernel: &[Vec<f64>]) -> Vec<f64> {
    let (n_phi, n_impact) = (grid.n_phi, grid.n_impact);
    let mut out = vec![0.0; n_phi];
    let mut column = vec![0.0; n_phi];
    for bs in 0..n_impact {
        // Bins with b < 0 circulate clockwise: the turn subtracts.
        let (bin, clockwise) = grid.folded_impact(bs);
        let row = &kernel[bin];
        column.iter_mut().enumerate().for_each(|(k, c)| *c = joint[k * n_impact + bs]);
        if column.iter().all(|&m| m == 0.0) {
            continue;
        }
        // A turn by d bins moves bin k to k ± d (periodic): two contiguous runs each.
        for (d, &w) in row.iter().enumerate() {
            if w == 0.0 {
                continue;
            }
            let (to, from) = if clockwise { (n_phi - d, d) } else { (d, n_phi - d) };
            out[to % n_phi..].iter_mut().zip(&column).for_each(|(o, &m)| *o += w * m);
            out[..to % n_phi].iter_mut().zip(&column[from % n_phi..]).for_each(|(o, &m)| *o += w * m);
        }
    }
    let total: f64 = out.iter().sum();
    if total > 0.0 && total.is_finite() {
        out.iter_mut().for_each(|x| *x /= total);
        return out;
    }
    let marginal: Vec<f64> = (0..n_phi).map(|k| joint[k * n_impact..(k + 1) * n_impact].iter().sum()).collect();
    let total: f64 = marginal.iter().sum();
    if total > 0.0 { marginal.iter().map(|x| x / total).collect() } else { vec![1.0 / n_phi as f64; n_phi] }
}

impl TurnedProfiles {
    /// The profiles at the first `nodes` entry angles of the medulla tables (the escape factor's).
    pub(super) fn new(p: &FiberParams, profiles: &MedullaProfiles, nodes: usize) -> Self {
        let grid = profiles.grid();
        let (n_h, n_phi, n_impact, n_exit) = (grid.n_h, grid.n_phi, grid.n_impact, grid.n_exit);
        let mut values = Vec::with_capacity(nodes * n_h * n_phi);
        let mut cdf = Vec::with_capacity(values.capacity());
        for j in 0..nodes {
            let theta_t = grid.theta_in(j);
            // The exit geometry as the escape factor reads it, the profile as the model's
            // azimuthal lookups do (projected optical radius).
            let exits = profiles.exit_distribution(p.sigma_ms * p.kappa, p.g, theta_t);
            let (kernel, by_z) = turn_kernel(p, &exits, n_exit, n_phi, n_impact / 2);
            // The walks' latitudes per hemisphere come from the same walks as the exit geometry.
            let (back, fwd) = profiles.blended_longitudinal(&profiles.longitudinal_corners(p.sigma_ms * p.kappa, p.g, theta_t));
            let shares = hemisphere_shares(&by_z, &back, &fwd);
            let slice = profiles.slice(projected_optical_radius(p, theta_t.cos()), p.g);
            for h in 0..n_h {
                let mut joint = profiles.blended_impact(&slice, h);
                let marginal: Vec<f64> = joint.chunks_exact(n_impact).map(|c| c.iter().sum()).collect();
                let factor = escape_by_azimuth(shares, &marginal);
                joint.chunks_exact_mut(n_impact).zip(&factor).for_each(|(c, f)| c.iter_mut().for_each(|x| *x *= f));
                let profile = turned(grid, &joint, &kernel);
                cdf.extend(periodic_segment_cdf(&profile));
                values.extend(profile);
            }
        }
        Self { n_h, n_phi, values, cdf }
    }

    /// The corners for entry angle `at` (the escape factor's position) and offset |h|.
    pub(super) fn corners(&self, at: ExitAngle, h_abs: f64) -> TurnedCorners {
        let nodes = self.values.len() / (self.n_h * self.n_phi);
        let lh = Lerp::at(h_abs * (self.n_h - 1) as f64, self.n_h);
        let (i0, i1, t) = if nodes == 1 { (0, 0, 0.0) } else { (at.i, (at.i + 1).min(nodes - 1), at.t) };
        let cell = |i: usize, h: usize| (i * self.n_h + h) * self.n_phi;
        TurnedCorners {
            cells: [cell(i0, lh.i0), cell(i0, lh.i1), cell(i1, lh.i0), cell(i1, lh.i1)],
            weights: [(1.0 - t) * (1.0 - lh.t), (1.0 - t) * lh.t, t * (1.0 - lh.t), t * lh.t],
        }
    }

    /// The corners blended (bin probabilities over φ), for reading at many angles with
    /// [`MedullaProfiles::blended_azimuthal_pdf`].
    pub(super) fn blend(&self, c: &TurnedCorners) -> Vec<f64> {
        let mut out = vec![0.0; self.n_phi];
        for (&cell, &w) in c.cells.iter().zip(&c.weights) {
            if w != 0.0 {
                out.iter_mut().zip(&self.values[cell..cell + self.n_phi]).for_each(|(o, &v)| *o += w * v);
            }
        }
        out
    }

    /// Density over φ (per radian); `mirrored` for negative offsets.
    pub(super) fn pdf(&self, c: &TurnedCorners, phi: f64, mirrored: bool) -> f64 {
        let n = self.n_phi;
        let (k0, k1, t) = MedullaProfiles::between_centres(n, phi, mirrored);
        let mut p = 0.0;
        for (&cell, &w) in c.cells.iter().zip(&c.weights) {
            if w != 0.0 {
                p += w * ((1.0 - t) * self.values[cell + k0] + t * self.values[cell + k1]);
            }
        }
        p * n as f64 / TAU
    }

    /// Draws φ with one uniform: a corner by its weight, then the corner's profile exactly.
    pub(super) fn sample(&self, c: &TurnedCorners, u: f64, mirrored: bool) -> f64 {
        let n = self.n_phi;
        let (k, u, _) = choose(&c.weights, u).unwrap_or((0, u, 1.0));
        let cell = c.cells[k];
        let phi = sample_between_centres(&self.values[cell..cell + n], &self.cdf[cell..cell + n], u);
        if mirrored { -phi } else { phi }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::Rng;
    use crate::{FiberParams, Rgb};

    fn embedded() -> &'static MedullaProfiles {
        MedullaProfiles::embedded()
    }

    /// Every θ_t node of the escape factor's range at the presets' index.
    fn nodes(p: &FiberParams) -> usize {
        super::super::escape::EscapeFactor::new(p, embedded(), super::super::GuidedLight::Returned).angles()
    }

    /// The presets and red-fox at the edges of the material space.
    fn edge_materials() -> Vec<(String, FiberParams)> {
        let base = FiberParams::preset("red-fox").unwrap();
        let mut materials: Vec<(String, FiberParams)> = crate::params::PRESET_NAMES.iter().map(|n| (n.to_string(), FiberParams::preset(n).unwrap())).collect();
        materials.push(("η 1.0001".into(), FiberParams { eta: 1.0001, ..base }));
        materials.push(("η 3".into(), FiberParams { eta: 3.0, ..base }));
        materials.push(("opaque cortex".into(), FiberParams { sigma_ca: Rgb::splat(1e4), ..base }));
        materials.push(("κ → 1".into(), FiberParams { kappa: 0.999, ..base }));
        materials.push(("g = 0".into(), FiberParams { g: 0.0, ..base }));
        materials.push(("lossless".into(), base.lossless()));
        materials
    }

    #[test]
    fn profiles_are_densities_and_sampled_exactly() {
        let mut rng = Rng::new(11);
        for (name, p) in edge_materials() {
            let turned = TurnedProfiles::new(&p, embedded(), nodes(&p));
            assert!(turned.values.iter().all(|v| v.is_finite() && *v >= 0.0), "{name}");
            for (theta_t, h) in [(0.0, 0.0), (0.3, 0.45), (0.7, 1.0)] {
                let at = super::super::escape::EscapeFactor::new(&p, embedded(), super::super::GuidedLight::Returned).exit_angle(theta_t);
                let c = turned.corners(at, h);
                for mirrored in [false, true] {
                    let what = format!("{name} θ_t {theta_t} h {h} mirrored {mirrored}");
                    let n = 4000;
                    let total: f64 = (0..n).map(|k| turned.pdf(&c, -PI + (k as f64 + 0.5) * TAU / n as f64, mirrored) * TAU / n as f64).sum();
                    assert!((total - 1.0).abs() < 1e-5, "{what}: ∫ = {total}");
                    let (bins, draws) = (32, 40_000);
                    let mut hist = vec![0.0; bins];
                    for _ in 0..draws {
                        let phi = turned.sample(&c, rng.uniform(), mirrored);
                        assert!(phi.is_finite() && phi.abs() <= PI, "{what}: {phi}");
                        hist[(((phi + PI) / TAU * bins as f64) as usize).min(bins - 1)] += 1.0 / draws as f64;
                    }
                    for (b, &got) in hist.iter().enumerate() {
                        let m = 200;
                        let expected: f64 = (0..m).map(|k| turned.pdf(&c, -PI + (b as f64 + (k as f64 + 0.5) / m as f64) * TAU / bins as f64, mirrored)).sum::<f64>() / m as f64 * TAU / bins as f64;
                        let tol = 5.0 * (expected / draws as f64).sqrt() + 1e-3;
                        assert!((got - expected).abs() < tol, "{what}, bin {b}: sampled {got}, density {expected}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_first_walk_gets_out_more_toward_the_forward_direction() {
        // At θ_t = 0 and 0.3, the walks that leave forward meet the boundary more steeply and get
        // out more than those that leave backward; the factor only moves light between azimuths
        // (its mean under the profile is 1), it is finite and positive at the edges of the
        // material space, and where the boundary reflects nothing (η → 1) or nothing gets out (an
        // opaque cortex) it is flat.
        let prof = embedded();
        let grid = prof.grid();
        let clear = FiberParams { eta: 1.0 + 1e-9, sigma_ca: Rgb::ZERO, ..FiberParams::preset("red-fox").unwrap() };
        let mut materials = edge_materials();
        materials.push(("η → 1, clear cortex".into(), clear));
        for (name, p) in materials {
            for theta_t in [0.0, 0.3, 1.4] {
                let exits = prof.exit_distribution(p.sigma_ms * p.kappa, p.g, theta_t);
                let (_, by_z) = turn_kernel(&p, &exits, grid.n_exit, grid.n_phi, grid.n_impact / 2);
                let (back, fwd) = prof.blended_longitudinal(&prof.longitudinal_corners(p.sigma_ms * p.kappa, p.g, theta_t));
                let slice = prof.slice(p.sigma_ms * p.kappa, p.g);
                let joint = prof.blended_impact(&slice, 3);
                let marginal: Vec<f64> = joint.chunks_exact(grid.n_impact).map(|c| c.iter().sum()).collect();
                let f = escape_by_azimuth(hemisphere_shares(&by_z, &back, &fwd), &marginal);
                let what = format!("{name} θ_t {theta_t}");
                assert!(f.iter().all(|x| x.is_finite() && *x >= 0.0), "{what}: {f:?}");
                let mean: f64 = f.iter().zip(&marginal).map(|(a, b)| a * b).sum::<f64>() / marginal.iter().sum::<f64>();
                assert!((mean - 1.0).abs() < 1e-12 || f.iter().all(|&x| x == 1.0), "{what}: mean {mean}");
                let (forward, backward) = (f[0], f[grid.n_phi / 2]);
                if name.starts_with("opaque") || name.starts_with("η → 1") {
                    assert!((forward - backward).abs() < 1e-3 * backward, "{what}: forward {forward}, backward {backward}");
                } else if theta_t < 1.0 {
                    // The presets by a clear margin; at η 1.0001 only the cortex's absorption,
                    // longer for steeper z, favours forward.
                    let margin = if crate::params::PRESET_NAMES.contains(&name.as_str()) { 1.02 } else { 1.0 };
                    assert!(forward > margin * backward, "{what}: forward {forward}, backward {backward}");
                }
            }
        }
    }

    #[test]
    fn an_index_matched_clear_cortex_turns_nothing() {
        // η → 1 and no cortex absorption: the boundary neither bends nor reflects, and nothing is
        // absorbed on the way out, so the turned profile is the medulla's own azimuthal profile.
        let p = FiberParams { eta: 1.0 + 1e-9, sigma_ca: Rgb::ZERO, ..FiberParams::preset("red-fox").unwrap() };
        let prof = embedded();
        let turned = TurnedProfiles::new(&p, prof, 1);
        let grid = prof.grid();
        let slice = prof.slice(p.sigma_ms * p.kappa, p.g);
        for h in [0, 5, grid.n_h - 1] {
            let joint = prof.blended_impact(&slice, h);
            let c = turned.corners(ExitAngle { i: 0, t: 0.0 }, grid.h(h));
            let got = turned.blend(&c);
            for k in 0..grid.n_phi {
                let want: f64 = joint[k * grid.n_impact..(k + 1) * grid.n_impact].iter().sum();
                assert!((got[k] - want).abs() < 1e-6 * want + 1e-12, "h {h}, φ bin {k}: {} against {want}", got[k]);
            }
        }
    }

    #[test]
    fn the_turn_follows_the_circulation() {
        // One exit direction at b > 0 and another at b < 0: with κ → 0 every turn is the exit's
        // γ_o − γ → 0 plus k·π, so the light of a walk that leaves at φ = 0 comes out at 0 or ±π;
        // with a larger κ the first pass turns it by + (γ_o − γ) for b > 0 and − for b < 0.
        let p = FiberParams { sigma_ca: Rgb::ZERO, ..FiberParams::preset("red-fox").unwrap() };
        let grid = embedded().grid();
        let (n_phi, n_impact, n_exit) = (grid.n_phi, grid.n_impact, grid.n_exit);
        // Every exit-geometry mass in one cell: b in its 12th of 16 bins, z in its first.
        let mut exits = vec![0.0; n_exit * n_exit];
        exits[11 * n_exit] = 1.0;
        let (kernel, _) = turn_kernel(&p, &exits, n_exit, n_phi, n_impact / 2);
        let b = 11.5 / n_exit as f64;
        let row = &kernel[((b * (n_impact / 2) as f64) as usize).min(n_impact / 2 - 1)];
        let z = 0.5 / n_exit as f64;
        let (sin_g, eta_p) = (p.kappa * b, p.eta * (1.0 - z * z).sqrt() / (1.0 - p.eta * p.eta * z * z).sqrt());
        let first_turn = (eta_p * sin_g).asin() - sin_g.asin();
        // The heaviest offset is the first pass (nothing reflected yet), within the bin's spread.
        let (k_max, _) = row.iter().enumerate().fold((0, 0.0), |best, (k, &w)| if w > best.1 { (k, w) } else { best });
        let step = TAU / n_phi as f64;
        assert!((k_max as f64 * step - first_turn).abs() < 0.2, "heaviest turn {} against {first_turn}", k_max as f64 * step);
        // A joint with all its light at φ bin 40 and b > 0, against the same at b < 0: mirror images.
        let mut joint = vec![0.0; n_phi * n_impact];
        joint[40 * n_impact + n_impact - 2] = 1.0;
        let plus = turned(grid, &joint, &kernel);
        let mut joint = vec![0.0; n_phi * n_impact];
        joint[40 * n_impact + 1] = 1.0;
        let minus = turned(grid, &joint, &kernel);
        for d in 0..n_phi {
            let (a, b) = (plus[(40 + d) % n_phi], minus[(40 + n_phi - d) % n_phi]);
            assert!((a - b).abs() < 1e-12, "offset {d}: {a} against {b}");
        }
        assert!(plus[(40 + k_max) % n_phi] > plus[(40 + n_phi - k_max) % n_phi], "the b > 0 light turns counter-clockwise");
    }

    #[test]
    fn the_edges_of_the_parameter_space_give_finite_profiles() {
        let base = FiberParams::preset("red-fox").unwrap();
        for (kappa, sigma_ms, sigma_ca, eta) in [(0.999, 3.0, 0.2, 1.55), (1e-3, 3.0, 0.2, 1.55), (0.5, 1e4, 0.2, 1.55), (0.5, 1e-9, 0.2, 1.55), (0.86, 3.15, 0.0, 1.0001), (0.86, 3.15, 1e6, 3.0), (0.86, 3.15, 0.0, 3.0)] {
            let p = FiberParams { kappa, sigma_ms, sigma_ca: Rgb::splat(sigma_ca), eta, ..base };
            let turned = TurnedProfiles::new(&p, embedded(), nodes(&p));
            let per = turned.n_h * turned.n_phi;
            for profile in turned.values.chunks(turned.n_phi) {
                let total: f64 = profile.iter().sum();
                assert!(profile.iter().all(|v| v.is_finite() && *v >= 0.0) && (total - 1.0).abs() < 1e-9, "κ {kappa} σ {sigma_ms} σ_c,a {sigma_ca} η {eta}: {total}");
            }
            assert_eq!(turned.values.len() % per, 0);
        }
    }
}
