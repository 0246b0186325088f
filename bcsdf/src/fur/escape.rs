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
}

impl EscapeFactor {
    pub(super) fn new(p: &FiberParams, profiles: &MedullaProfiles) -> Self {
        let grid = profiles.grid();
        let step = grid.theta_in(1);
        if !p.has_medulla() {
            return Self { step, values: vec![Rgb::splat(1.0)] };
        }
        let largest = (1.0 / p.eta).clamp(-1.0, 1.0).asin();
        let count = ((largest / step).ceil() as usize + 1).clamp(2, grid.n_theta_in);
        let values = (0..count).map(|j| escape_at(p, profiles, grid.theta_in(j))).collect();
        Self { step, values }
    }

    /// E at the refracted angle θ_t (radians, either sign).
    pub(super) fn at(&self, theta_t: f64) -> Rgb {
        if self.values.len() == 1 {
            return self.values[0];
        }
        let x = (theta_t.abs() / self.step).min((self.values.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.values.len() - 2);
        let t = x - i as f64;
        self.values[i] * (1.0 - t) + self.values[i + 1] * t
    }
}

/// E for light that entered the medulla at angle θ_t inside the fiber.
fn escape_at(p: &FiberParams, profiles: &MedullaProfiles, theta_t: f64) -> Rgb {
    let kappa = p.kappa;
    let optical_radius = p.sigma_ms * kappa;
    let exits = profiles.exit_distribution(optical_radius, p.g, theta_t);
    let slice = profiles.slice(optical_radius, p.g);
    let n = profiles.grid().n_exit;
    let sigma_t = p.sigma_ms + p.sigma_ma;
    let albedo = p.sigma_ms / sigma_t;
    let mut escaped = Rgb::ZERO;
    let mut rescattered = Rgb::ZERO;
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
            for c in 0..3 {
                let a = a_c.0[c];
                // Boundary hit to boundary hit: back through the cortex, the medulla unscattered
                // and the cortex again; or scattered in the medulla on the way.
                let d = 1.0 - r * a * a * through;
                if !(d > 0.0) {
                    continue; // guided for ever (total internal reflection, nothing to scatter it)
                }
                escaped.0[c] += mass * a * (1.0 - r) / d;
                rescattered.0[c] += mass * a * r * a * scatter * walk / d;
            }
        }
    }
    Rgb(std::array::from_fn(|c| {
        if p.sigma_ca.0[c] == 0.0 && p.sigma_ma == 0.0 {
            // Nothing is absorbed, so everything not guided for ever (a set of measure zero) gets
            // out: exactly 1, which the sum meets only up to rounding.
            return 1.0;
        }
        let e = escaped.0[c] / (1.0 - rescattered.0[c]).max(escaped.0[c]);
        if e.is_finite() { e.clamp(0.0, 1.0) } else { 0.0 }
    }))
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
    fn the_edges_of_the_parameter_space_give_finite_fractions() {
        let base = FiberParams::preset("red-fox").unwrap();
        for (kappa, sigma_ms, g, eta) in [(0.999, 3.0, 0.79, 1.55), (1e-3, 3.0, 0.0, 1.55), (0.5, 1e4, 0.95, 1.55), (0.5, 1e-9, 0.5, 1.55), (0.86, 3.15, 0.79, 1.0001), (0.86, 3.15, 0.79, 3.0)] {
            let p = FiberParams { kappa, sigma_ms, g, eta, ..base };
            let e = EscapeFactor::new(&p, embedded());
            for theta in [0.0, 0.5, -0.5, std::f64::consts::FRAC_PI_2] {
                let v = e.at(theta);
                assert!(v.0.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)), "κ {kappa} σ {sigma_ms} g {g} η {eta} θ {theta}: {v:?}");
            }
        }
    }
}
