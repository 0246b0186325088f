//! The single-fiber fur BCSDF against its contracts: energy, sampling exactness, edge cases.
//! Mirrors pbrt-v4's hair tests (white furnace, sampling weights, sampling consistency) and adds
//! a χ² goodness-of-fit test, medulla configurations and numerical edge cases.

mod common;

use bcsdf::fur::LOBE_COUNT;
use bcsdf::math::PI;
use bcsdf::sampling::Rng;
use bcsdf::{Bcsdf, FiberParams, FurBcsdf, Rgb, Vec3};
use common::*;

const BETAS: [f64; 5] = [0.1, 0.3, 0.5, 0.7, 0.9];

fn lossless(kappa: f64, sigma_ms: f64, g: f64, beta_m: f64, beta_n: f64) -> FiberParams {
    FiberParams::new(kappa, 1.55, 0.035, beta_m, beta_n, Rgb::ZERO, 0.0, sigma_ms, g, 1.0).unwrap()
}

/// κ = 0 and κ ∈ {0.5, 0.9} × σ_m,s ∈ {0.5, 5} × g ∈ {0, 0.8}.
fn medulla_configs() -> Vec<(f64, f64, f64)> {
    let mut v = vec![(0.0, 0.0, 0.0)];
    for k in [0.5, 0.9] {
        for s in [0.5, 5.0] {
            for g in [0.0, 0.8] {
                v.push((k, s, g));
            }
        }
    }
    v
}

#[test]
fn white_furnace_uniform_sphere() {
    let mut rng = Rng::new(11);
    let mut worst: f64 = 0.0;
    for (k, s, g) in medulla_configs() {
        for bm in BETAS {
            for bn in BETAS {
                let f = FurBcsdf::new(lossless(k, s, g, bm, bn));
                let wo = random_dir(&mut rng);
                let frame = f.prepare(wo);
                let e = sphere_integral(120, 240, rng.next_u64(), Rgb::ZERO, |wi| frame.eval(wi));
                for c in e.0 {
                    worst = worst.max((c - 1.0).abs());
                    assert!((c - 1.0).abs() < 0.01, "κ {k} σs {s} g {g} βm {bm} βn {bn}: furnace {c}");
                }
            }
        }
    }
    eprintln!("worst furnace deviation (uniform sphere): {worst:.2e}");
}

#[test]
fn white_furnace_importance_sampling_and_sample_weights() {
    let mut rng = Rng::new(12);
    for (k, s, g) in medulla_configs() {
        for bm in BETAS {
            for bn in BETAS {
                let f = FurBcsdf::new(lossless(k, s, g, bm, bn));
                let wo = random_dir(&mut rng);
                let frame = f.prepare(wo);
                let albedo = frame.albedo().mean();
                let n = 2000;
                let mut sum = 0.0;
                for _ in 0..n {
                    let smp = frame.sample(rng.uniform4()).expect("lossless fiber always scatters");
                    let w = smp.weight();
                    for c in w.0 {
                        assert!((c - albedo).abs() < 0.01 * albedo, "κ {k} βm {bm} βn {bn}: weight {c} vs {albedo}");
                    }
                    sum += w.mean();
                }
                let est = sum / n as f64;
                assert!((est - 1.0).abs() < 0.01, "κ {k} σs {s} g {g} βm {bm} βn {bn}: {est}");
            }
        }
    }
}

#[test]
fn sampling_consistency_with_absorption() {
    // L_i(w) = w.z²: importance-sampled and uniform estimates of ∫ L_i eval dω agree within 5%.
    let mut rng = Rng::new(13);
    for (k, s, g) in [(0.0, 0.0, 0.0), (0.86, 3.15, 0.79), (0.5, 5.0, 0.0)] {
        for bm in [0.1, 0.4, 0.9] {
            for bn in [0.1, 0.4, 0.9] {
                let p = FiberParams::new(k, 1.55, 0.035, bm, bn, Rgb::splat(0.25), 0.1, s, g, 1.0).unwrap();
                let f = FurBcsdf::new(p);
                let wo = random_dir(&mut rng);
                let frame = f.prepare(wo);
                let li = |w: Vec3| w.z * w.z;
                let n = 20_000;
                let mut imp = Rgb::ZERO;
                for _ in 0..n {
                    if let Some(smp) = frame.sample(rng.uniform4()) {
                        imp += smp.weight() * li(smp.wi);
                    }
                }
                imp = imp / n as f64;
                let uni = sphere_integral(80, 160, rng.next_u64(), Rgb::ZERO, |wi| frame.eval(wi) * li(wi));
                for c in 0..3 {
                    let (a, b) = (imp.0[c], uni.0[c]);
                    assert!((a - b).abs() <= 0.05 * b.max(1e-3), "κ {k} βm {bm} βn {bn} ch {c}: {a} vs {b}");
                }
            }
        }
    }
}

#[test]
fn pdf_integrates_to_one_and_matches_samples() {
    let mut rng = Rng::new(14);
    for name in bcsdf::params::PRESET_NAMES {
        for bn_scale in [1.0, 0.4] {
            let mut p = FiberParams::preset(name).unwrap();
            p.beta_n = (p.beta_n * bn_scale).max(0.05);
            let f = FurBcsdf::new(p);
            for _ in 0..4 {
                let wo = random_dir(&mut rng);
                let frame = f.prepare(wo);
                let total = sphere_integral(120, 240, rng.next_u64(), 0.0, |wi| frame.pdf(wi));
                assert!((total - 1.0).abs() < 0.01, "{name}: ∫pdf = {total}");
                for _ in 0..500 {
                    let smp = frame.sample(rng.uniform4()).unwrap();
                    let (v, pdf) = frame.eval_pdf(smp.wi);
                    assert!((pdf - smp.pdf).abs() <= 1e-4 * smp.pdf, "{name}: pdf {pdf} vs {}", smp.pdf);
                    for c in 0..3 {
                        assert!((v.0[c] - smp.value.0[c]).abs() <= 1e-6 * v.0[c].max(1e-12));
                    }
                    assert!((smp.wi.length() - 1.0).abs() < 1e-9);
                }
            }
        }
    }
}

#[test]
fn chi_square_goodness_of_fit() {
    let sets: Vec<(&str, FiberParams)> = vec![
        ("red-fox", FiberParams::preset("red-fox").unwrap()),
        ("example-b", FiberParams::preset("example-b").unwrap()),
        ("dark", FiberParams::preset("dark").unwrap()),
        ("medulla-heavy", FiberParams::new(0.95, 1.5, 0.05, 0.2, 0.3, Rgb::splat(0.1), 0.05, 9.0, 0.9, 1.0).unwrap()),
        ("medulla-isotropic", FiberParams::new(0.9, 1.6, 0.0, 0.3, 0.5, Rgb::splat(0.3), 0.5, 4.0, 0.0, 0.5).unwrap()),
        ("hair-like", FiberParams::new(0.0, 1.55, 0.05, 0.08, 0.15, Rgb::new(0.2, 0.4, 0.8), 0.0, 0.0, 0.0, 1.0).unwrap()),
    ];
    let wos = [dir(0.3, 0.4), dir(-0.8, -2.0), dir(0.95, 1.0)];
    let tests = sets.len() as f64;
    // Šidák correction of the overall significance 0.01.
    let alpha = 1.0 - (1.0f64 - 0.01).powf(1.0 / tests);
    let mut rng = Rng::new(15);
    for (i, (name, p)) in sets.iter().enumerate() {
        let f = FurBcsdf::new(*p);
        // One conditioning direction per set, cycling through three latitudes.
        for wo in [wos[i % wos.len()]] {
            let frame = f.prepare(wo);
            let samples: Vec<Vec3> = (0..1_000_000).filter_map(|_| frame.sample_direction(rng.uniform4()).map(|s| s.0)).collect();
            let pv = chi2_pvalue(&samples, |w| frame.pdf(w), 80, 160);
            eprintln!("χ² {name}: p = {pv:.3}");
            assert!(pv > alpha, "{name} wo {wo:?}: χ² p-value {pv:.3e} < {alpha:.3e}");
            if i == 5 {
                // The test has power: the same samples against a 10% wider longitudinal roughness fail.
                let wrong = FurBcsdf::new(FiberParams { beta_m: p.beta_m * 1.1, ..*p });
                let wrong_frame = wrong.prepare(wo);
                let pv = chi2_pvalue(&samples, |w| wrong_frame.pdf(w), 80, 160);
                assert!(pv < 1e-6, "χ² failed to reject a wrong pdf: p = {pv:.3e}");
            }
        }
    }
}

#[test]
fn energy_never_exceeds_one() {
    let mut rng = Rng::new(16);
    for _ in 0..10_000 {
        let p = random_params(&mut rng);
        let f = FurBcsdf::new(p);
        let wo = random_dir(&mut rng);
        let a = f.albedo(wo);
        for c in a.0 {
            assert!(c.is_finite() && c >= 0.0 && c <= 1.0 + 1e-12, "{p:?} {wo:?}: albedo {c}");
        }
        let lossless = FurBcsdf::new(p.lossless()).albedo(wo);
        for c in lossless.0 {
            assert!((c - 1.0).abs() < 1e-12, "lossless albedo {c}");
        }
    }
}

fn assert_sane(f: &FurBcsdf, wo: Vec3, wi: Vec3, what: &str) {
    let frame = f.prepare(wo);
    let (v, pdf) = frame.eval_pdf(wi);
    assert!(v.is_finite() && v.min_channel() >= 0.0, "{what}: value {v:?}");
    assert!(pdf.is_finite() && pdf >= 0.0, "{what}: pdf {pdf}");
    let a = frame.albedo();
    assert!(a.is_finite() && a.max_channel() <= 1.0 + 1e-12, "{what}: albedo {a:?}");
    for u in [[0.0; 4], [0.999_999_999; 4], [0.5, 0.0, 0.999, 0.25]] {
        if let Some(s) = frame.sample(u) {
            assert!(s.wi.is_finite() && s.value.is_finite() && s.pdf.is_finite() && s.pdf > 0.0, "{what}: {s:?}");
        }
    }
}

#[test]
fn edge_cases_are_finite() {
    let base = FiberParams::preset("red-fox").unwrap();
    let poles = [Vec3::X, -Vec3::X, dir(1.0 - 1e-15, 0.3)];
    let mut variants: Vec<(String, FiberParams)> = vec![("red-fox".into(), base)];
    let min = bcsdf::params::MIN_ROUGHNESS;
    variants.push(("min roughness".into(), FiberParams { beta_m: min, beta_n: min, ..base }));
    variants.push(("kappa → 1".into(), FiberParams { kappa: 0.999, ..base }));
    variants.push(("kappa 0".into(), FiberParams { kappa: 0.0, ..base }));
    variants.push(("zero coefficients".into(), FiberParams { sigma_ca: Rgb::ZERO, sigma_ma: 0.0, sigma_ms: 0.0, ..base }));
    variants.push(("huge coefficients".into(), FiberParams { sigma_ca: Rgb::splat(1e3), sigma_ma: 1e3, sigma_ms: 1e3, ..base }));
    variants.push(("huge scattering only".into(), FiberParams { sigma_ca: Rgb::ZERO, sigma_ma: 0.0, sigma_ms: 1e4, ..base }));
    for l in [0.01, 20.0] {
        variants.push((format!("layers {l}"), FiberParams { layers: l, ..base }));
    }
    variants.push(("g max".into(), FiberParams { g: 0.99, ..base }));
    for (name, p) in &variants {
        p.validate().unwrap();
        let f = FurBcsdf::new(*p);
        let mut rng = Rng::new(17);
        let wos: Vec<Vec3> = poles.iter().copied().chain((0..20).map(|_| random_dir(&mut rng))).collect();
        let wis: Vec<Vec3> =
            poles.iter().copied().chain([dir(0.0, 0.0), dir(0.0, PI)]).chain((0..20).map(|_| random_dir(&mut rng))).collect();
        for &wo in &wos {
            for &wi in &wis {
                assert_sane(&f, wo, wi, name);
            }
            for h in [-1.0, -0.999_999, 0.0, 0.999_999, 1.0] {
                let e = f.energies_at(wo, h);
                let total: Rgb = e.iter().fold(Rgb::ZERO, |a, &b| a + b);
                assert!(e.iter().all(|x| x.is_finite() && x.min_channel() >= 0.0), "{name} h {h}: {e:?}");
                assert!(total.max_channel() <= 1.0 + 1e-12, "{name} h {h}: {total:?}");
            }
        }
        // NaN and zero directions give zero, not NaN.
        let frame = f.prepare(Vec3::new(0.2, 0.5, 0.3).normalized());
        assert_eq!(frame.eval_pdf(Vec3::new(f64::NAN, 0.0, 1.0)), (Rgb::ZERO, 0.0));
        assert!(f.prepare(Vec3::new(f64::NAN, 0.0, 0.0)).albedo().is_finite());
        let (v, pdf) = frame.eval_pdf(Vec3::ZERO);
        assert!(v.is_finite() && pdf.is_finite(), "{name}: zero direction");
    }
}

#[test]
fn random_domain_points_never_produce_nan() {
    // 10⁶ evaluations (optimised test profile): 10⁴ parameter sets × 100 direction pairs.
    let mut rng = Rng::new(18);
    let mut count = 0u64;
    for _ in 0..10_000 {
        let f = FurBcsdf::new(random_params(&mut rng));
        let wo = random_dir(&mut rng);
        let frame = f.prepare(wo);
        for _ in 0..100 {
            let wi = random_dir(&mut rng);
            let (v, pdf) = frame.eval_pdf(wi);
            assert!(v.is_finite() && v.min_channel() >= 0.0 && pdf.is_finite() && pdf >= 0.0, "{:?}", f.params());
            count += 1;
        }
        if let Some(s) = frame.sample(rng.uniform4()) {
            assert!(s.value.is_finite() && s.pdf.is_finite() && s.pdf > 0.0);
        }
    }
    assert_eq!(count, 1_000_000);
}

#[test]
fn medulla_free_lobe_energies_match_hair_formulas() {
    // κ = 0, l = 1: R = f, TT = (1−f)²T, TRT = (1−f)²fT² with T = exp(−2 σ'_c,a cos γ_t), averaged
    // over h by an independent fine quadrature uniform in h.
    let sigma = Rgb::new(0.1, 0.5, 2.0);
    let mut worst: f64 = 0.0;
    for eta in [1.33, 1.55, 1.9] {
        let p = FiberParams::new(0.0, eta, 0.0, 0.3, 0.3, sigma, 0.0, 0.0, 0.0, 1.0).unwrap();
        let f = FurBcsdf::new(p);
        for sin_o in [-0.9, -0.3, 0.0, 0.5, 0.95] {
            let wo = dir(sin_o, 0.7);
            let frame = f.prepare(wo);
            let e = frame.lobe_energies();
            let cos_o = (1.0 - sin_o * sin_o).sqrt();
            let eta_p = (eta * eta - sin_o * sin_o).sqrt() / cos_o;
            let cos_t = (1.0 - (sin_o / eta).powi(2)).sqrt();
            let n = 20_000;
            let mut expect = [Rgb::ZERO; 3];
            for k in 0..n {
                let h = -1.0 + (k as f64 + 0.5) * 2.0 / n as f64;
                let gamma_t = (h / eta_p).asin();
                let fr = bcsdf::fresnel::cuticle_reflectance(cos_o * (1.0 - h * h).sqrt(), eta, 1.0);
                let t = (sigma * (-2.0 * gamma_t.cos() / cos_t)).exp();
                expect[0] += Rgb::splat(fr) / n as f64;
                expect[1] += t * ((1.0 - fr) * (1.0 - fr)) / n as f64;
                expect[2] += t * t * ((1.0 - fr) * (1.0 - fr) * fr) / n as f64;
            }
            for j in 0..3 {
                for c in 0..3 {
                    let (a, b) = (e[j].0[c], expect[j].0[c]);
                    worst = worst.max((a - b).abs() / b);
                    assert!((a - b).abs() <= 1e-2 * b + 1e-6, "η {eta} sinθ {sin_o} lobe {j} ch {c}: {a} vs {b}");
                }
            }
            assert!(e[3].is_black() && e[4].is_black(), "no scattered lobes without a medulla");
        }
    }
    eprintln!("worst relative lobe-energy deviation from the continuous h integral: {worst:.2e}");
    assert_eq!(LOBE_COUNT, 6);
}

#[test]
fn lobe_breakdown_sums_to_eval() {
    let f = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
    let mut rng = Rng::new(19);
    for _ in 0..200 {
        let (wo, wi) = (random_dir(&mut rng), random_dir(&mut rng));
        let frame = f.prepare(wo);
        let b = frame.lobes(wi);
        let sum = b.value.iter().fold(Rgb::ZERO, |a, &x| a + x);
        let v = frame.eval(wi);
        for c in 0..3 {
            assert!((sum.0[c] - v.0[c]).abs() <= 1e-12 * v.0[c].max(1e-300));
        }
        let e = b.energy.iter().fold(Rgb::ZERO, |a, &x| a + x);
        assert_eq!(e, frame.albedo());
    }
}

#[test]
fn embedded_profiles_are_valid() {
    let p = bcsdf::MedullaProfiles::embedded();
    assert_eq!(*p.grid(), bcsdf::medulla::ProfileGrid::DEFAULT);
    for key in ["command", "seed", "paths_per_cell", "generation_seconds"] {
        assert!(p.metadata.contains_key(key), "metadata lacks {key}");
    }
}

#[test]
fn every_preset_is_symmetric_in_the_relative_azimuth() {
    // The ±h nodes mirror each other (the tilt is along the axis, which the mirror z → −z keeps),
    // and the node count is even so that no node sits at h = 0, where the medulla's azimuthal
    // profile is a few 10⁻³ from symmetric: with 65 nodes red-fox's TT^s was 0.28 % asymmetric.
    for name in bcsdf::params::PRESET_NAMES {
        let f = FurBcsdf::new(FiberParams::preset(name).unwrap());
        assert_eq!(f.node_count() % 2, 0, "{name}");
        for theta in [-1.2f64, -0.3, 0.0, 0.5, 1.4] {
            let frame = f.prepare(Vec3::new(theta.sin(), theta.cos(), 0.0));
            for k in 0..60 {
                let phi = -3.1 + k as f64 * 0.103;
                for s in [-0.9f64, -0.4, 0.1, 0.6, 0.95] {
                    let c = (1.0 - s * s).sqrt();
                    let (a, b) = (frame.eval(Vec3::new(s, c * phi.cos(), c * phi.sin())), frame.eval(Vec3::new(s, c * phi.cos(), -c * phi.sin())));
                    for ch in 0..3 {
                        assert!((a.0[ch] - b.0[ch]).abs() <= 1e-12 * a.0[ch].abs().max(1e-300), "{name} θ {theta} φ ±{phi} sin {s}: {a:?} against {b:?}");
                    }
                }
            }
        }
    }
}

/// Where an absorption-free fiber's guided light goes. Returned (every render, the white furnace)
/// its albedo is 1. Lost (the infinitely long fiber `simulator fiber` simulates) it is the model at
/// vanishing absorption: below 1 by what the tilted boundary guides along the fiber for good
/// (`lossless`: 2.5–4.1 % at |θ_i| ≤ 60°, the physical fiber's own 2.5–3.9 %,
/// `docs/single-fiber-model.md`, "The guided light"), nothing untilted. Absorbing fibers are the
/// same model either way, to the bit.
#[test]
fn guided_light_is_returned_for_renders_or_lost_as_at_vanishing_absorption() {
    use bcsdf::GuidedLight;
    use std::f64::consts::FRAC_PI_2;
    let mut rng = Rng::new(41);
    for name in bcsdf::params::PRESET_NAMES {
        let preset = FiberParams::preset(name).unwrap();
        let (lossless, untilted) = (preset.lossless(), FiberParams { alpha: 0.0, ..preset.lossless() });
        let lost = FurBcsdf::with_guided_light(lossless, GuidedLight::Lost);
        let returned = FurBcsdf::with_guided_light(lossless, GuidedLight::Returned);
        let vanishing = FurBcsdf::new(FiberParams { sigma_ma: 1e-12, ..lossless });
        let untilted_lost = FurBcsdf::with_guided_light(untilted, GuidedLight::Lost);
        let (preset_lost, preset_returned) = (FurBcsdf::with_guided_light(preset, GuidedLight::Lost), FurBcsdf::new(preset));
        assert_eq!((lost.guided_light(), preset_returned.guided_light()), (GuidedLight::Lost, GuidedLight::Returned));
        for theta in [-FRAC_PI_2, -1.0, -0.5, 0.0, 0.5, 1.0, FRAC_PI_2] {
            let wo = Vec3::new(theta.sin(), theta.cos(), 0.0);
            let (l, r, v) = (lost.albedo(wo).0[1], returned.albedo(wo).0[1], vanishing.albedo(wo).0[1]);
            assert!((r - 1.0).abs() < 1e-12, "{name} θ {theta}: returned albedo {r}");
            assert!((l - v).abs() < 1e-6, "{name} θ {theta}: lost {l} against vanishing absorption {v}");
            // Up to 12 % is guided in the physical fiber: lossless `dark` (κ = 0.5, so much of the
            // light misses the medulla) at 29° drops 12.1 % at its event cap, the model loses 10.9 %.
            assert!(l > 0.8 && l <= 1.0 + 1e-12, "{name} θ {theta}: lost albedo {l}");
            if name == "lossless" && theta.abs() <= 1.0 {
                assert!((0.955..0.985).contains(&l), "{name} θ {theta}: guided share {}", 1.0 - l);
            }
            let u = untilted_lost.albedo(wo).0[1];
            assert!((u - 1.0).abs() < 1e-6, "{name} θ {theta}: untilted lost albedo {u}");
            // Every channel absorbs (in the medulla or the cortex) in the four absorbing presets.
            let absorbing = preset.sigma_ma > 0.0 || preset.sigma_ca.min_channel() > 0.0;
            for _ in 0..if absorbing { 8 } else { 0 } {
                let wi = random_dir(&mut rng);
                assert_eq!(preset_lost.prepare(wo).eval(wi), preset_returned.prepare(wo).eval(wi), "{name} θ {theta}: absorbing fiber");
            }
        }
    }
}
