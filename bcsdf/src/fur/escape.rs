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
//! hit at the same angle. The light leaves the medulla with the (b, z) distribution of the medulla
//! tables' own walks (`exit` in [`crate::medulla`]); a re-scattered ray is assumed to leave with the
//! same distribution as the first, which makes the process a renewal: with A the share of one exit
//! that gets out and B the share that scatters in the medulla again (times the absorption of its
//! walk, from the tables), E = A / (1 − B). Without absorption A + B = 1 and E = 1.
//!
//! The same sums shape the scattered lobes ([`super::scattered_latitudes`]): B is the share of
//! what gets out that scattered again (spread uniformly in φ), the per-|z| share that gets out at
//! once weights the first walk's latitudes ([`EscapeFactor::exit_weight`]), and following the
//! light that is sent back through the walks it starts gives the later generations' latitudes
//! ([`EscapeFactor::later_bins`]).

use crate::fresnel::{cos_outside, cuticle_reflectance};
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
    i: usize,
    t: f64,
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
        for j in 0..count {
            let at = escape_at(p, profiles, grid.theta_in(j));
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

/// E, the share of the escaping light that scattered again (B), and the per-latitude escape
/// weights, for light that entered the medulla at angle θ_t inside the fiber.
fn escape_at(p: &FiberParams, profiles: &MedullaProfiles, theta_t: f64) -> EscapeAt {
    let kappa = p.kappa;
    let optical_radius = p.sigma_ms * kappa;
    let exits = profiles.exit_distribution(optical_radius, p.g, theta_t);
    let slice = profiles.slice(optical_radius, p.g);
    let n = profiles.grid().n_exit;
    let sigma_t = p.sigma_ms + p.sigma_ma;
    let albedo = p.sigma_ms / sigma_t;
    let mut escaped = Rgb::ZERO;
    let mut rescattered = Rgb::ZERO;
    // Per |z| bin: the mass leaving the medulla there, and the part of it that gets out at once.
    let (mut mass_z, mut out_z, mut again_z) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for (ib, row) in exits.chunks_exact(n).enumerate() {
        // Bin centre b (in medulla radii); a re-scattered walk entering at offset b is absorbed
        // as the tables say.
        let b = (ib as f64 + 0.5) / n as f64;
        let walk = profiles.transmission_in(&slice, b, p.sigma_ma * kappa);
        let kb2 = kappa * kappa * b * b;
        for (iz, &mass) in row.iter().enumerate() {
            if mass <= 0.0 {
                continue;
            }
            // Bin centre of the axial cosine z.
            let z = (iz as f64 + 0.5) / n as f64;
            let planar = safe_sqrt(1.0 - z * z);
            let medulla_chord = 2.0 * kappa * safe_sqrt(1.0 - b * b) / planar;
            let cortex = (safe_sqrt(1.0 - kb2) - 0.5 * planar * medulla_chord) / planar;
            // Angle to the outer normal inside, and outside through Snell's law.
            let cos_in = planar * safe_sqrt(1.0 - kb2);
            let r = cuticle_reflectance(cos_outside(cos_in, p.eta), p.eta, p.layers);
            let through = (-sigma_t * medulla_chord).exp();
            let scatter = albedo * -(-sigma_t * medulla_chord).exp_m1();
            let a_c = (p.sigma_ca * -cortex).exp();
            mass_z[iz] += mass;
            for c in 0..3 {
                let a = a_c.0[c];
                // Boundary hit to boundary hit: back through the cortex, the medulla unscattered
                // and the cortex again; or scattered in the medulla on the way.
                let d = 1.0 - r * a * a * through;
                if !(d > 0.0) {
                    continue; // guided for ever (total internal reflection, nothing to scatter it)
                }
                escaped.0[c] += mass * a * (1.0 - r) / d;
                out_z[iz] += mass * a * (1.0 - r) / d / 3.0;
                rescattered.0[c] += mass * a * r * a * scatter * walk / d;
                again_z[iz] += mass * a * r * a * scatter * walk / d / 3.0;
            }
        }
    }
    let e = Rgb(std::array::from_fn(|c| {
        if p.sigma_ca.0[c] == 0.0 && p.sigma_ma == 0.0 {
            // Nothing is absorbed, so everything not guided for ever (a set of measure zero) gets
            // out: exactly 1, which the sum meets only up to rounding.
            return 1.0;
        }
        let e = escaped.0[c] / (1.0 - rescattered.0[c]).max(escaped.0[c]);
        if e.is_finite() { e.clamp(0.0, 1.0) } else { 0.0 }
    }));
    // Generation k gets out in proportion to Bᵏ, so the first is 1 − B of what escapes.
    let b = Rgb(std::array::from_fn(|c| {
        let b = rescattered.0[c];
        if b.is_finite() { b.clamp(0.0, 1.0) } else { 0.0 }
    }));
    let share = |v: &[f64]| mass_z.iter().zip(v).map(|(&m, &o)| if m > 0.0 { (o / m).clamp(0.0, 1.0) } else { 0.0 }).collect();
    EscapeAt { escape: e, rescattered: b, exit_weights: share(&out_z), again_weights: share(&again_z) }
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
        // η = 1.55 reflects everything at |z| ≥ 1/η, and red-fox sends a third of what gets out
        // through the medulla again (the physical fiber's share: 0.35–0.37).
        let p = FiberParams::preset("red-fox").unwrap();
        let e = EscapeFactor::new(&p, embedded());
        let at = e.exit_angle(0.0);
        assert_eq!(e.exit_weight(at, 0.99), 0.0);
        let b = e.rescattered_at(0.0).0[1];
        assert!((0.25..0.45).contains(&b), "B {b}");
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
