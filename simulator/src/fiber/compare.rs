//! The fur BCSDF integrated over the bins of a [`FiberMap`], and the error measures between the
//! model and the simulated fiber.
//!
//! The model's exitant distribution for light from ω_i is `prepare(ω_i).eval(w)` per solid angle of
//! the exit direction w (eval already carries the cosine, `docs/conventions.md`), so its energy in a
//! bin is that integrated over the bin (a midpoint rule of `sub` × `sub` points in (sin θ, φ), exact
//! for the solid-angle measure). Bins have equal solid angle, so the relative L2 error of the bin
//! energies is the solid-angle-weighted one over the sphere.

use super::{FiberMap, LobeGroup};
use bcsdf::math::{PI, TAU, safe_sqrt};
use bcsdf::{FurBcsdf, Rgb, Vec3};
use rayon::prelude::*;

/// The model's energy per bin for light from θ_i (azimuth 0), its albedo and lobe energies.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelMap {
    /// Row-major [sin θ bin][φ bin], as [`FiberMap`].
    pub energy: Vec<Rgb>,
    /// `FurFrame::albedo()`: the model's own total.
    pub albedo: Rgb,
    pub lobe_energy: [Rgb; 6],
    /// `energy` split by [`LobeGroup`].
    pub groups: [Vec<Rgb>; LobeGroup::COUNT],
}

/// Which form of the fur BCSDF a comparison evaluates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelForm {
    /// The tabulated form, which the renderer and the bundle simulator use.
    #[default]
    Tables,
    /// The quadrature over the offset h that the tables are built from: the model without its
    /// tabulation error, and the form a change to the per-node physics can be measured in before
    /// the tables can hold it (the tilted facets were, while the tables were even in θ_o).
    Quadrature,
}

/// A prepared frame of either form, for the per-bin evaluation.
enum Prepared<'a> {
    Tables(bcsdf::FurFrame<'a>),
    Quadrature(bcsdf::fur::quadrature::QuadratureFrame<'a>),
}

impl Prepared<'_> {
    fn lobes(&self, w: Vec3) -> bcsdf::LobeBreakdown {
        match self {
            Prepared::Tables(f) => f.lobes(w),
            Prepared::Quadrature(f) => f.lobes(w),
        }
    }
    fn albedo(&self) -> Rgb {
        match self {
            Prepared::Tables(f) => f.albedo(),
            Prepared::Quadrature(f) => f.albedo(),
        }
    }
}

/// Integrates the tabulated model over the (n_sin × n_phi) bins.
pub fn model_map(model: &FurBcsdf, theta_i: f64, n_sin: usize, n_phi: usize, sub: usize) -> ModelMap {
    model_map_of(model, ModelForm::Tables, theta_i, n_sin, n_phi, sub)
}

/// Integrates the model in the form `form` over the (n_sin × n_phi) bins.
pub fn model_map_of(model: &FurBcsdf, form: ModelForm, theta_i: f64, n_sin: usize, n_phi: usize, sub: usize) -> ModelMap {
    let (st, ct) = theta_i.sin_cos();
    let wo = Vec3::new(st, ct, 0.0);
    let frame = match form {
        ModelForm::Tables => Prepared::Tables(model.prepare(wo)),
        ModelForm::Quadrature => Prepared::Quadrature(model.quadrature().prepare(wo)),
    };
    let sub = sub.max(1);
    let (ds, dp) = (2.0 / n_sin as f64, TAU / n_phi as f64);
    let weight = ds * dp / (sub * sub) as f64;
    let per_bin: Vec<[Rgb; LobeGroup::COUNT]> = (0..n_sin * n_phi)
        .into_par_iter()
        .map(|b| {
            let (i, j) = (b / n_phi, b % n_phi);
            let mut e = [Rgb::ZERO; LobeGroup::COUNT];
            for a in 0..sub {
                let s = -1.0 + (i as f64 + (a as f64 + 0.5) / sub as f64) * ds;
                let c = safe_sqrt(1.0 - s * s);
                for k in 0..sub {
                    let phi = -PI + (j as f64 + (k as f64 + 0.5) / sub as f64) * dp;
                    let lobes = frame.lobes(Vec3::new(s, c * phi.cos(), c * phi.sin()));
                    for (lobe, v) in bcsdf::Lobe::ALL.iter().zip(lobes.value) {
                        e[LobeGroup::of(*lobe) as usize] += v;
                    }
                }
            }
            e.map(|v| v * weight)
        })
        .collect();
    let groups: [Vec<Rgb>; LobeGroup::COUNT] = std::array::from_fn(|g| per_bin.iter().map(|b| b[g]).collect());
    let energy = per_bin.iter().map(|b| b.iter().fold(Rgb::ZERO, |a, &v| a + v)).collect();
    // (Every direction's breakdown carries the frame's lobe energies.)
    ModelMap { energy, albedo: frame.albedo(), lobe_energy: frame.lobes(wo).energy, groups }
}

fn sum(v: &[Rgb]) -> Rgb {
    v.iter().fold(Rgb::ZERO, |a, &b| a + b)
}

/// ‖a − b‖ / ‖reference‖ per channel over bins.
pub fn rel_l2(a: &[Rgb], b: &[Rgb], reference: &[Rgb]) -> Rgb {
    let num = a.iter().zip(b).fold(Rgb::ZERO, |acc, (&x, &y)| acc + (x - y) * (x - y));
    let den = reference.iter().fold(Rgb::ZERO, |acc, &x| acc + x * x);
    Rgb(std::array::from_fn(|c| if den.0[c] > 0.0 { (num.0[c] / den.0[c]).sqrt() } else { 0.0 }))
}

/// Model against simulation for one case.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// Relative L2 error of the model's bin energies against the simulation's.
    pub rel_l2: Rgb,
    /// The same with the model scaled to the simulated total: the error of the shape alone.
    pub rel_l2_shape: Rgb,
    /// Monte Carlo noise of the simulation in the same measure: ‖half₀ − half₁‖ / (2 ‖mean‖), the
    /// expected relative L2 distance of the full estimate from its limit.
    pub noise: Rgb,
    /// The part of `rel_l2` that noise does not explain: √max(0, rel_l2² − noise²).
    pub beyond_noise: Rgb,
    /// Total exitant energy: simulated, the model's albedo, the model summed over the bins (checks
    /// the bin integration).
    pub energy_sim: Rgb,
    pub energy_model: Rgb,
    pub energy_model_binned: Rgb,
    /// Standard error of `energy_sim` (from the spread of the per-stream totals).
    pub energy_noise: Rgb,
    pub lobes_sim: [Rgb; 6],
    pub lobes_model: [Rgb; 6],
    /// Where the error is: ‖model − simulated‖ of each [`LobeGroup`]'s map over ‖simulated‖ of the
    /// whole map (so the groups' squares add up to about `rel_l2`²; they would exactly if the
    /// groups' errors did not overlap in the bins).
    pub group_rel_l2: [Rgb; LobeGroup::COUNT],
    /// Shape-only relative L2 error of the scattered group's marginals in sin θ (over the map's
    /// rows) and in φ (over its columns): which of the scattered lobes' two factors departs.
    pub scattered_marginals: [Rgb; 2],
}

/// The sin θ marginal (sum over φ, per row) and the φ marginal (sum over sin θ, per column).
pub fn marginals(map: &[Rgb], n_sin: usize, n_phi: usize) -> [Vec<Rgb>; 2] {
    let mut rows = vec![Rgb::ZERO; n_sin];
    let mut cols = vec![Rgb::ZERO; n_phi];
    for (k, &v) in map.iter().enumerate() {
        rows[k / n_phi] += v;
        cols[k % n_phi] += v;
    }
    [rows, cols]
}

/// Relative L2 distance of `model` from `reference` after scaling each to unit total per channel.
pub fn shape_rel_l2(model: &[Rgb], reference: &[Rgb]) -> Rgb {
    let unit = |v: &[Rgb]| {
        let t = sum(v);
        let inv = Rgb(std::array::from_fn(|c| if t.0[c] > 0.0 { 1.0 / t.0[c] } else { 0.0 }));
        v.iter().map(|&x| x * inv).collect::<Vec<_>>()
    };
    let (a, b) = (unit(model), unit(reference));
    rel_l2(&a, &b, &b)
}

/// Compares a model map with a simulated map of the same bins.
pub fn compare(sim: &FiberMap, model: &ModelMap) -> Comparison {
    let g = sim.energy();
    assert_eq!(g.len(), model.energy.len(), "maps of different binning");
    let rel = rel_l2(&model.energy, &g, &g);
    let (es, em) = (sum(&g), sum(&model.energy));
    let scale = Rgb(std::array::from_fn(|c| if em.0[c] > 0.0 { es.0[c] / em.0[c] } else { 0.0 }));
    let scaled: Vec<Rgb> = model.energy.iter().map(|&v| v * scale).collect();
    let shape = rel_l2(&scaled, &g, &g);
    let noise = rel_l2(&sim.halves[0], &sim.halves[1], &g) * 0.5;
    let beyond = Rgb(std::array::from_fn(|c| (rel.0[c] * rel.0[c] - noise.0[c] * noise.0[c]).max(0.0).sqrt()));
    let group_rel_l2 = std::array::from_fn(|k| rel_l2(&model.groups[k], &sim.groups[k], &g));
    let scattered = LobeGroup::Scattered as usize;
    let (ms, ss) = (marginals(&model.groups[scattered], sim.n_sin, sim.n_phi), marginals(&sim.groups[scattered], sim.n_sin, sim.n_phi));
    let scattered_marginals = [shape_rel_l2(&ms[0], &ss[0]), shape_rel_l2(&ms[1], &ss[1])];
    Comparison {
        rel_l2: rel,
        rel_l2_shape: shape,
        noise,
        beyond_noise: beyond,
        energy_sim: sum(&g),
        energy_model: model.albedo,
        energy_model_binned: sum(&model.energy),
        energy_noise: sim.energy_se,
        lobes_sim: sim.lobe_energy,
        lobes_model: model.lobe_energy,
        group_rel_l2,
        scattered_marginals,
    }
}

/// Per-channel values as a JSON array.
pub fn rgb_json(v: Rgb) -> serde_json::Value {
    serde_json::json!(v.0)
}

impl Comparison {
    /// The comparison as a JSON object (lobes keyed by name).
    pub fn to_json(&self) -> serde_json::Value {
        let lobes = |l: &[Rgb; 6]| {
            bcsdf::Lobe::ALL.iter().zip(l).map(|(k, v)| (k.name().to_string(), rgb_json(*v))).collect::<serde_json::Map<_, _>>()
        };
        serde_json::json!({
            "rel_l2": rgb_json(self.rel_l2), "rel_l2_shape": rgb_json(self.rel_l2_shape), "noise": rgb_json(self.noise), "beyond_noise": rgb_json(self.beyond_noise),
            "energy_sim": rgb_json(self.energy_sim), "energy_model": rgb_json(self.energy_model),
            "energy_model_binned": rgb_json(self.energy_model_binned), "energy_noise": rgb_json(self.energy_noise),
            "lobes_sim": lobes(&self.lobes_sim), "lobes_model": lobes(&self.lobes_model),
            "group_rel_l2": LobeGroup::ALL.iter().map(|g| (g.name().to_string(), rgb_json(self.group_rel_l2[*g as usize]))).collect::<serde_json::Map<_, _>>(),
            "scattered_marginals_shape": { "sin_theta": rgb_json(self.scattered_marginals[0]), "phi": rgb_json(self.scattered_marginals[1]) },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::FiberParams;

    #[test]
    fn the_quadrature_form_bins_like_the_tables_within_their_error() {
        // The tables are the quadrature tabulated (0.04–0.8 % rel-L2 per lobe at the default
        // size and |θ_o| ≤ 60°, docs/single-fiber-model.md, "Tabulation"), so their binned maps,
        // albedos and lobe energies agree to about that (lobe energies read between two rows: up
        // to 0.5 %, example-b's TT at 0.6, where its exit facet's critical angle moves through
        // the nodes faster than the rows follow); tilted presets at θ_i of both signs, each on its
        // own rows since the tilted facets make the lobes odd in θ_o. A lobe of 10⁻⁶ (example-b's TRT
        // at 0.6) may be off by its own size: the quadrature aliases it between the rows.
        for (name, theta) in [("red-fox", -1.0), ("red-fox", 0.0), ("example-b", 0.6)] {
            let m = FurBcsdf::new(FiberParams::preset(name).unwrap());
            let t = model_map_of(&m, ModelForm::Tables, theta, 20, 36, 2);
            let q = model_map_of(&m, ModelForm::Quadrature, theta, 20, 36, 2);
            let err = rel_l2(&t.energy, &q.energy, &q.energy);
            // Two evaluations, not one twice: the tables' own interpolation error is there.
            assert!(err.0[1] > 1e-7, "{name} at {theta}: the two forms gave the same map");
            for c in 0..3 {
                assert!(err.0[c] < 2e-3, "{name} at {theta}: rel-L2 {err:?}");
                assert!((t.albedo.0[c] - q.albedo.0[c]).abs() < 1e-3 * q.albedo.0[c], "{name}: albedo {:?} against {:?}", t.albedo, q.albedo);
                for (a, b) in t.lobe_energy.iter().zip(&q.lobe_energy) {
                    assert!((a.0[c] - b.0[c]).abs() <= 1e-2 * b.0[c] + 1e-5, "{name}: lobe energy {a:?} against {b:?}");
                }
            }
        }
    }

    #[test]
    fn binned_model_keeps_its_albedo() {
        for name in ["red-fox", "dark"] {
            let m = FurBcsdf::new(FiberParams::preset(name).unwrap());
            for theta in [0.0, 1.0] {
                let map = model_map(&m, theta, 40, 72, 3);
                let (a, b) = (map.albedo, sum(&map.energy));
                // The lobe groups add up to eval: bins integrated with eval directly agree.
                let (st, ct) = f64::sin_cos(theta);
                let frame = m.prepare(Vec3::new(st, ct, 0.0));
                for k in [0, 37, 1000, 1441, 2879] {
                    let (i, j) = (k / 72, k % 72);
                    let mut e = Rgb::ZERO;
                    for a in 0..3 {
                        let s = -1.0 + (i as f64 + (a as f64 + 0.5) / 3.0) * (2.0 / 40.0);
                        let c = safe_sqrt(1.0 - s * s);
                        for q in 0..3 {
                            let phi = -PI + (j as f64 + (q as f64 + 0.5) / 3.0) * (TAU / 72.0);
                            e += frame.eval(Vec3::new(s, c * phi.cos(), c * phi.sin()));
                        }
                    }
                    let e = e * (2.0 / 40.0 * TAU / 72.0 / 9.0);
                    let v = map.energy[k];
                    assert!((0..3).all(|c| (e.0[c] - v.0[c]).abs() <= 1e-9 * v.0[c] + 1e-300), "{name} bin {k}: {e:?} vs {v:?}");
                }
                for c in 0..3 {
                    assert!((a.0[c] - b.0[c]).abs() < 5e-3 * a.0[c], "{name} θ {theta}: albedo {} binned {}", a.0[c], b.0[c]);
                }
            }
        }
    }

    #[test]
    fn rel_l2_of_equal_maps_is_zero() {
        let a = vec![Rgb::new(1.0, 2.0, 3.0), Rgb::new(0.5, 0.0, 1.0)];
        assert_eq!(rel_l2(&a, &a, &a), Rgb::ZERO);
        let b: Vec<Rgb> = a.iter().map(|&x| x * 1.1).collect();
        assert!((rel_l2(&b, &a, &a).0[0] - 0.1).abs() < 1e-12);
        // Scaling does not change a shape.
        assert!(shape_rel_l2(&b, &a).max_channel() < 1e-12);
        let [rows, cols] = marginals(&[Rgb::splat(1.0), Rgb::splat(2.0), Rgb::splat(3.0), Rgb::splat(4.0)], 2, 2);
        assert_eq!((rows, cols), (vec![Rgb::splat(3.0), Rgb::splat(7.0)], vec![Rgb::splat(4.0), Rgb::splat(6.0)]));
    }
}
