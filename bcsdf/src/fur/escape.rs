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
        let n_exit = grid.n_exit;
        if !p.has_medulla() {
            return Self { step, values: vec![Rgb::splat(1.0)], rescattered: vec![Rgb::ZERO], exit_weights: vec![1.0; n_exit], n_exit };
        }
        let largest = (1.0 / p.eta).clamp(-1.0, 1.0).asin();
        let count = ((largest / step).ceil() as usize + 1).clamp(2, grid.n_theta_in);
        let (mut values, mut rescattered, mut exit_weights) = (vec![], vec![], vec![]);
        for j in 0..count {
            let at = escape_at(p, profiles, grid.theta_in(j));
            values.push(at.escape);
            rescattered.push(at.rescattered);
            exit_weights.extend(at.exit_weights);
        }
        Self { step, values, rescattered, exit_weights, n_exit }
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
        if values.len() == 1 {
            return values[0];
        }
        let x = (theta_t.abs() / self.step).min((values.len() - 1) as f64);
        let i = (x.floor() as usize).min(values.len() - 2);
        let t = x - i as f64;
        values[i] * (1.0 - t) + values[i + 1] * t
    }
}

/// What [`escape_at`] finds at one entry angle.
struct EscapeAt {
    escape: Rgb,
    rescattered: Rgb,
    exit_weights: Vec<f64>,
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
    let (mut mass_z, mut out_z) = (vec![0.0; n], vec![0.0; n]);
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
    let exit_weights = mass_z.iter().zip(&out_z).map(|(&m, &o)| if m > 0.0 { (o / m).clamp(0.0, 1.0) } else { 0.0 }).collect();
    EscapeAt { escape: e, rescattered: b, exit_weights }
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
