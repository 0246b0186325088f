//! The aggregated model in a white furnace: lossless fibers must neither gain nor lose energy.
//!
//! Two levels: (1) per hit, the total energy u·E_single + A_t + A_m + A_b + A_d that the shipped
//! network gives lossless fibers over a grid of (N, ρ, θ_i); (2) the `furnace` scene (lossless fur
//! on a white ball under a uniform white sky) rendered with aggregates of 8 strands, which an
//! energy-conserving model renders as 1.

use bcsdf::aggregated::SKIP_ENERGY;
use bcsdf::FiberParams;
use renderer::accel::BvhKind;
use renderer::lod::{LodOptions, LodRule, Method};
use renderer::{render, Settings};
use renderer::scene::Scene;
use std::sync::atomic::AtomicBool;

#[test]
fn lossless_hits_conserve_energy() {
    let p = FiberParams::preset("lossless").unwrap();
    let v = tests::energy::grid(inference::default_model(), &p).unwrap();
    let mut skip_loss = 0.0f64;
    for h in &v {
        for c in 0..3 {
            assert!(h.energy[c].is_finite() && h.energy[c] <= 1.0 + 1e-9 && h.raw[c].is_finite(), "{h:?}");
            // Dropping components only removes energy, at most 4 × SKIP_ENERGY.
            let loss = h.exact[c] - h.energy[c];
            assert!((-1e-12..=4.0 * SKIP_ENERGY).contains(&loss), "{h:?}");
            skip_loss = skip_loss.max(loss);
        }
    }
    let (mean, min, _) = tests::energy::summary(&v, 1);
    let raw_max = v.iter().map(|h| h.raw[1]).fold(f64::NEG_INFINITY, f64::max);
    let raw_min = v.iter().map(|h| h.raw[1]).fold(f64::INFINITY, f64::min);
    eprintln!("lossless per-hit energy over {} (N, ρ, θ_i): mean {mean:.4}, min {min:.4}; before repair {raw_min:.4} … {raw_max:.4}; threshold loses at most {skip_loss:.2e}", v.len());
    assert!(mean >= 0.98 && min >= 0.95, "lossless per-hit energy: mean {mean:.4}, min {min:.4}");
    // The network itself conserves energy here, before the repair rule (trained with the lossless
    // term: 0.9945 … 1.0174 for the shipped model); the rule is a safety net, not the physics.
    for h in &v {
        for c in 0..3 {
            assert!((h.raw[c] - 1.0).abs() <= 0.02, "before repair, channel {c}: {h:?}");
        }
    }
}

/// Over the whole input domain, not only the lossless preset: lossless inputs drawn uniformly on
/// the network's input scales (draws the trainer's lossless term never saw) keep their per-hit
/// energy within 2 % before the repair rule for all but a sliver of the domain, and never stray far.
#[test]
fn lossless_inputs_over_the_domain_conserve_energy() {
    let v = tests::energy::domain_lossless(inference::default_model(), 2048, 7).unwrap();
    let within = v.iter().filter(|p| (p.1 - 1.0).abs() <= 0.02).count();
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    eprintln!("lossless inputs over the domain: {within} of {} within 1 ± 0.02, range {lo:.4} … {hi:.4}", v.len());
    assert!(v.iter().all(|p| p.1.is_finite()));
    assert!(within as f64 >= 0.99 * v.len() as f64, "{within} of {} within 1 ± 0.02", v.len());
    assert!(lo >= 0.9 && hi <= 1.1, "range {lo} … {hi}");
}

/// Lossless fur on a white ball under a white sky renders 1 with aggregates of 8 and 64 strands
/// and with the `lod` bounce rule (paths that move from single fibers to K = 64 aggregates).
#[test]
fn aggregated_furnace_renders_one() {
    let src = renderer::builtins::builtin("furnace").unwrap();
    let spec = renderer::parse(&src, "furnace").unwrap();
    let cases = [
        ("aggregated K = 8", LodOptions { method: Method::Aggregated, group_size: 8, ..LodOptions::default() }),
        ("aggregated K = 64", LodOptions { method: Method::Aggregated, group_size: 64, ..LodOptions::default() }),
        ("lod, bounce rule", LodOptions { method: Method::Lod, rule: LodRule::Bounce, image_height: 32, ..LodOptions::default() }),
    ];
    for (name, lod) in cases {
        let scene = Scene::build_lod(&spec, "furnace", std::path::Path::new("."), BvhKind::default(), lod).unwrap();
        let s = Settings { width: 32, height: 32, spp: 8, max_depth: 256, seed: 1, tile: 16, ..Default::default() };
        let img = render(&scene, &s, &AtomicBool::new(false), &|| {});
        assert_eq!(img.counters.invalid_samples, 0);
        assert!(img.counters.pass_throughs > 0, "{name}: {:?}", img.counters);
        let mean = renderer::mean_radiance(&img);
        let sigma = (img.variance.iter().sum::<f64>() / (img.variance.len() as f64).powi(2)).sqrt();
        eprintln!("furnace, {name}: mean {mean:?} ± {sigma:.4}");
        for c in mean {
            assert!((c - 1.0).abs() <= 0.02 + 3.0 * sigma, "furnace, {name}: {mean:?} ± {sigma:.4}");
        }
    }
}
