//! The fur BCSDF against the brute-force physical fiber (`simulator::fiber`), small: one preset,
//! two angles, 2¹⁸ photons on a 20 × 36 map (about 3 s in the test profile).
//!
//! Tolerances come from measurements at these settings (three seed sets, `red-fox`, 2026-12-24, the
//! model whose first walk gets out more toward the forward direction than backward,
//! `docs/single-fiber-model.md`, "The first walk's escape by azimuth", and whose unscattered lobes
//! leave at their paths' latitudes): the relative L2 error was 0.066–0.069 at θ_i = 0° and
//! 0.055–0.058 at 30°, with a Monte Carlo noise of 0.045–0.052 (with one escape for every azimuth,
//! the escape following the tilted boundary reflection by reflection, depending on the entry
//! offset, and reading the medulla tables of version 4, with the exit weights per sign of z and
//! the exit facet's latitude shift, "The escape by entry offset, the walks' absorption and the
//! tilted boundary": 0.078–0.082 and 0.065–0.068; with
//! the first walk turned by the boundary and its generations followed through the walks they
//! start, before those three: 0.081–0.085 and 0.076–0.077; with the scattered light's way out
//! alone, escape-weighted refracted latitudes and the share that scattered again uniform in φ:
//! 0.095–0.096 and 0.076–0.079; with the way out's first version, which let the light that
//! scattered again leave at the first walk's latitudes: 0.086–0.088 and 0.087–0.089; before the
//! way out, with the tilted scales: 0.132–0.134 and 0.137–0.144; with the untilted Fresnel
//! factors, 2026-12-22: 0.129–0.132 and 0.164–0.172; before the escape factor, when scattered
//! light left at its first boundary hit: 0.387–0.391 and 0.442–0.446; `docs/single-fiber-model.md`,
//! "Checked against a physical fiber"). The seeds are fixed, so each run is deterministic; the
//! bounds, 0.075 and 0.063, leave about twice the spread over seeds for changes to the
//! simulator's random streams, and both fail the model as it was with one escape for every
//! azimuth.

use bcsdf::{FiberParams, FurBcsdf, Lobe, Vec3};
use simulator::fiber::{FiberSettings, compare, simulate};

/// (θ_i, the bound on the relative L2 error).
const CASES: [(f64, f64); 2] = [(0.0, 0.075), (std::f64::consts::FRAC_PI_6, 0.063)];

#[test]
fn fur_bcsdf_stays_within_its_measured_error_of_the_physical_fiber() {
    let p = FiberParams::preset("red-fox").unwrap();
    let model = FurBcsdf::new(p);
    for (k, (theta, bound)) in CASES.into_iter().enumerate() {
        let s = FiberSettings { theta_i: theta, photons: 1 << 18, seed: 1 + k as u64, n_sin: 20, n_phi: 36, ..Default::default() };
        let sim = simulate(&p, &s).unwrap();
        let m = compare::model_map(&model, theta, s.n_sin, s.n_phi, 3);
        let c = compare::compare(&sim, &m);
        let g = 1; // green channel
        assert!(c.noise.0[g] > 0.02 && c.noise.0[g] < 0.08, "θ {theta}: noise {}", c.noise.0[g]);
        assert!(c.rel_l2.0[g] <= bound, "θ {theta}: rel-L2 {} > {bound}", c.rel_l2.0[g]);
        // Total energy: the model is 0.0–0.3 % (0°) and 0.5–0.8 % (30°) above the simulation
        // (2.2–2.4 % and 3.6–4.0 % before the escape followed the tilted boundary, depended on
        // the entry offset and read the walks' absorption given their first flight; 31.5 % and
        // 31.8 % before the escape factor); the 2 %.
        let ratio = c.energy_model.0[g] / c.energy_sim.0[g];
        assert!((0.98..=1.02).contains(&ratio), "θ {theta}: model/simulated energy {ratio}");
        // The scattered lobe itself, where the escape factor acts: 0.2–0.3 % (0°) and 0.7–0.9 %
        // (30°) apart at these settings (2.7–2.8 % and 4.4–4.5 % before); 2 % plus 4 binomial
        // standard errors.
        let (s_sim, s_model) = (c.lobes_sim[Lobe::TTs as usize].0[g], c.lobes_model[Lobe::TTs as usize].0[g]);
        let se = (s_sim * (1.0 - s_sim) / s.photons as f64).sqrt();
        assert!((s_sim - s_model).abs() <= 0.02 * s_model + 4.0 * se, "θ {theta}: TT^s {s_sim} vs {s_model}");
        // R is the part both describe the same way: 0.4 % and 0.3 % apart at 0° and 30° at 2²¹
        // photons since its Fresnel factor is taken at the tilted facet (6.6 % at 30° before, with
        // the untilted angle); 2 % plus 4 binomial standard errors.
        let (r_sim, r_model) = (c.lobes_sim[Lobe::R as usize].0[g], c.lobes_model[Lobe::R as usize].0[g]);
        let se = (r_sim * (1.0 - r_sim) / s.photons as f64).sqrt();
        assert!((r_sim - r_model).abs() <= 0.02 * r_model + 4.0 * se, "θ {theta}: R {r_sim} vs {r_model}");
        // Binning the model keeps its albedo.
        let binned = c.energy_model_binned.0[g];
        assert!((binned - c.energy_model.0[g]).abs() < 0.01 * c.energy_model.0[g], "θ {theta}: binned {binned}");
    }
}

/// The scattered lobes' shape: where the light that scattered in the medulla leaves the fiber. The
/// first walk's latitudes are the medulla's exit latitudes weighted by how much gets out at each
/// and refracted; the share that scattered again on its way out is spread uniformly in φ, at the
/// latitudes its own walks (started where the boundary sent it back) leave at. Measured at this
/// test's settings (2¹⁸ photons, 20 × 36 bins, three seed sets, 2026-12-24) at θ_i = 30°, shape
/// errors of the marginals of TT^s + TRT^s in sin θ and φ: untilted red-fox 0.031–0.032 and
/// 0.021–0.027, light 0.028–0.033 and 0.014–0.016 (with one escape for every azimuth of the first
/// walk: 0.032–0.036 and 0.046–0.049, 0.031–0.034 and 0.012–0.017; with the escape as it was before it depended
/// on the entry offset and followed the tilt: 0.031–0.035 and 0.051–0.054, 0.039–0.042 and
/// 0.018–0.022; without the turn of the first walk's azimuths by the boundary: 0.017–0.021 and
/// 0.073–0.078, 0.032–0.036 and 0.033–0.041; before the way out: 0.091 and 0.111 (untilted
/// red-fox), 0.112 and 0.184 (light), at 2²¹ photons on 40 × 72 (`docs/single-fiber-model.md`,
/// "The scattered light's way out", "The first walk turned").
#[test]
fn scattered_light_leaves_at_the_physical_fibers_latitudes_and_spreads_in_azimuth() {
    use simulator::fiber::LobeGroup;
    let cases = [("red-fox", true, 0.04, 0.035), ("light", false, 0.04, 0.022)];
    for (k, (name, untilted, sin_bound, phi_bound)) in cases.into_iter().enumerate() {
        let preset = FiberParams::preset(name).unwrap();
        let p = FiberParams { alpha: if untilted { 0.0 } else { preset.alpha }, ..preset };
        let theta = std::f64::consts::FRAC_PI_6;
        let s = FiberSettings { theta_i: theta, photons: 1 << 18, seed: 4 + k as u64, n_sin: 20, n_phi: 36, ..Default::default() };
        let c = compare::compare(&simulate(&p, &s).unwrap(), &compare::model_map(&FurBcsdf::new(p), theta, s.n_sin, s.n_phi, 3));
        let g = 1;
        let [sin_theta, phi] = c.scattered_marginals.map(|v| v.0[g]);
        assert!(sin_theta < sin_bound, "{name}: sin θ marginal of the scattered lobes: shape error {sin_theta}");
        assert!(phi < phi_bound, "{name}: φ marginal of the scattered lobes: shape error {phi}");
        // The groups' errors account for the whole map's: their squares add up to it, up to the
        // overlap of groups in the same bins.
        let parts: f64 = c.group_rel_l2.iter().map(|v| v.0[g] * v.0[g]).sum();
        let total = c.rel_l2.0[g] * c.rel_l2.0[g];
        assert!(parts > 0.5 * total && parts < 2.0 * total, "{name}: groups {parts} against the whole {total}");
        assert!(c.group_rel_l2[LobeGroup::Residual as usize].0[g] < 0.01, "{name}: residual {:?}", c.group_rel_l2);
    }
}

/// The hair part of the model is exact up to its lobes' roughness: a clear fiber (no medulla)
/// leaves nothing between the model and the blurred physical fiber but Monte Carlo noise, untilted
/// at 0° and 60° and, for dark fur, with its scales' tilt at 0°. Measured with the CLI at 2²¹
/// photons (2026-12-22): beyond noise 0.002 (dark, untilted) and 0.000 (red-fox) at 0°, 0.020 for
/// tilted dark. Tilted red-fox at 60° (2²¹ photons, seed 2, `--presets red-fox --kappa 0`): 0.020
/// beyond noise, energy +0.8 %, since the orders after TRT follow the tilted walls (with the
/// untilted walls' series 0.064 and +9.3 %: it let out 2.6 % of the light where the physical fiber
/// lets out none; docs/single-fiber-model.md, "The higher orders' path"). With the blur's old R lobe (its width taken before the azimuthal blur, its centre
/// not moved along the cone) untilted dark at 0° was 0.063 beyond noise (2²³ photons), which at
/// this test's 2²⁰ photons (noise ≈ 0.027) puts its rel-L2 near 0.069, above the bound below
/// (≈ 0.055).
#[test]
fn a_clear_fiber_agrees_with_the_physical_one_within_noise() {
    let sixty_degrees = std::f64::consts::FRAC_PI_3;
    let cases = [
        ("dark", true, 0.0),
        ("dark", true, sixty_degrees),
        ("red-fox", true, 0.0),
        ("red-fox", true, sixty_degrees),
        ("dark", false, 0.0),
        ("red-fox", false, sixty_degrees),
    ];
    for (k, (name, untilted, theta)) in cases.into_iter().enumerate() {
        let preset = FiberParams::preset(name).unwrap();
        let p = FiberParams { alpha: if untilted { 0.0 } else { preset.alpha }, kappa: 0.0, ..preset };
        let s = FiberSettings { theta_i: theta, photons: 1 << 20, seed: 11 + k as u64, n_sin: 20, n_phi: 36, ..Default::default() };
        let c = compare::compare(&simulate(&p, &s).unwrap(), &compare::model_map(&FurBcsdf::new(p), theta, s.n_sin, s.n_phi, 3));
        let g = 1;
        let bound = 1.5 * c.noise.0[g] + 0.015;
        assert!(c.rel_l2.0[g] <= bound, "{name} (untilted {untilted}) θ {theta}: rel-L2 {} > {bound} (noise {})", c.rel_l2.0[g], c.noise.0[g]);
        let ratio = c.energy_model.0[g] / c.energy_sim.0[g];
        assert!((ratio - 1.0).abs() < 0.01, "{name} (untilted {untilted}) θ {theta}: model/simulated energy {ratio}");
    }
}

/// The scales' tilt at steep incidence, where it matters most: clear dark fur with its tilt at
/// ±60°. The reflectances at the tilted facets, the exact exit azimuths and the exit latitudes of
/// R, TT and TRT put the model at rel-L2 0.019–0.022 (−60°) and 0.020–0.023 (+60°), with noise
/// 0.013–0.015 and 0.021, energy within 0.3 % (`simulator fiber --presets dark --fiber kappa=0`,
/// 2²⁰ photons, 20 × 36 bins, seeds 1–3, 2026-12-24). With Marschner's latitude shifts (R's cone
/// at the node's azimuth) it was 0.058–0.061 and 0.031–0.033; with the untilted Fresnel factors
/// 0.232 and 0.310, its energy −15 % and +18 %.
#[test]
fn the_tilted_scales_reflect_and_turn_light_as_the_physical_ones() {
    let p = FiberParams { kappa: 0.0, ..FiberParams::preset("dark").unwrap() };
    let model = FurBcsdf::new(p);
    for (k, theta) in [-std::f64::consts::FRAC_PI_3, std::f64::consts::FRAC_PI_3].into_iter().enumerate() {
        let s = FiberSettings { theta_i: theta, photons: 1 << 20, seed: 21 + k as u64, n_sin: 20, n_phi: 36, ..Default::default() };
        let c = compare::compare(&simulate(&p, &s).unwrap(), &compare::model_map(&model, theta, s.n_sin, s.n_phi, 3));
        let g = 1;
        assert!(c.rel_l2.0[g] <= 0.03, "θ {theta}: rel-L2 {} (noise {})", c.rel_l2.0[g], c.noise.0[g]);
        let ratio = c.energy_model.0[g] / c.energy_sim.0[g];
        assert!((ratio - 1.0).abs() < 0.015, "θ {theta}: model/simulated energy {ratio}");
    }
}

/// A fiber without absorption: the physical fiber's tilted boundary guides some of the light along
/// it for good (the paths dropped at the simulation's event cap), and the model built for an
/// infinitely long fiber ([`GuidedLight::Lost`]) loses the same share. At 2²¹ photons on 40 × 72
/// bins (`simulator fiber --presets lossless`, seed 1, 2026-12-24) the model's energy was 0.1 % and
/// 0.05 % from the simulated one at 0° and 30° (the guided share 3.4 % and 3.9 %), rel-L2 beyond
/// noise 0.041 and 0.036; returned, as renders use it, its energy is 1 and the map's error grows
/// to 0.047 and 0.056 beyond noise. At this test's 2¹⁷ photons on 20 × 36 bins: energy ratio
/// 1.0017 and 0.9999, guided share 3.36 % against 3.52 % simulated and 3.89 % against 3.88 %,
/// rel-L2 0.071 against 0.077 returned and 0.076 against 0.088 (noise 0.062, 0.067). The bounds:
/// the 2 % for the energy; 0.5 % for the guided share (about ten binomial standard errors).
#[test]
fn a_lossless_fiber_loses_what_its_tilted_boundary_guides_along_it() {
    use bcsdf::GuidedLight;
    let p = FiberParams::preset("lossless").unwrap();
    let (lost, returned) = (FurBcsdf::with_guided_light(p, GuidedLight::Lost), FurBcsdf::new(p));
    for (k, theta) in [0.0, std::f64::consts::FRAC_PI_6].into_iter().enumerate() {
        let s = FiberSettings { theta_i: theta, photons: 1 << 17, seed: 31 + k as u64, n_sin: 20, n_phi: 36, ..Default::default() };
        let sim = simulate(&p, &s).unwrap();
        let g = 1;
        let dropped = sim.dropped.0[g];
        let c = compare::compare(&sim, &compare::model_map(&lost, theta, s.n_sin, s.n_phi, 3));
        let ratio = c.energy_model.0[g] / c.energy_sim.0[g];
        assert!((0.98..=1.02).contains(&ratio), "θ {theta}: model/simulated energy {ratio}");
        let guided = 1.0 - lost.prepare(Vec3::new(theta.sin(), theta.cos(), 0.0)).albedo().0[g];
        assert!((0.02..0.05).contains(&dropped), "θ {theta}: simulated guided share {dropped}");
        assert!((guided - dropped).abs() < 0.005, "θ {theta}: guided share: model {guided}, simulated {dropped}");
        let r = compare::compare(&sim, &compare::model_map(&returned, theta, s.n_sin, s.n_phi, 3));
        assert!((r.energy_model.0[g] - 1.0).abs() < 0.01, "θ {theta}: returned energy {}", r.energy_model.0[g]);
        assert!(c.rel_l2.0[g] < r.rel_l2.0[g], "θ {theta}: lost {} against returned {}", c.rel_l2.0[g], r.rel_l2.0[g]);
    }
}
