//! The aggregated-fiber BCSDF against the same contracts as the single fiber.

mod common;

use bcsdf::aggregated::{AggregatedBcsdf, AggregatedFrame, AggregatedOutputs, repair};
use bcsdf::math::{FRAC_PI_2, PI};
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, FurBcsdf, Rgb, Vec3};
use common::*;

fn outputs(u: f64, a: [f64; 3], y: [f64; 5]) -> AggregatedOutputs {
    AggregatedOutputs {
        u,
        theta_t: 1.3,
        theta_m: 0.1,
        theta_b: -1.35,
        beta_t: 0.25,
        beta_m: 0.6,
        beta_b: 0.3,
        a_t: a[0],
        a_m: a[1],
        a_b: a[2],
        y,
    }
}

fn cases() -> Vec<(&'static str, AggregatedBcsdf, [AggregatedOutputs; 3])> {
    let fox = FiberParams::preset("red-fox").unwrap();
    let o1 = outputs(0.4, [0.1, 0.2, 0.08], [0.2, 0.3, 0.5, 0.9, 1.4]);
    let o2 = outputs(0.7, [0.05, 0.1, 0.02], [1.0, 0.8, 0.5, 0.3, 0.1]);
    let o3 = AggregatedOutputs { theta_t: FRAC_PI_2, theta_b: -FRAC_PI_2, beta_m: 1.2, ..o1 };
    vec![
        ("fox grey outputs", AggregatedBcsdf::new(FurBcsdf::new(fox), 0.3, 100.0, 0.05), [o1; 3]),
        ("fox per-channel outputs", AggregatedBcsdf::new(FurBcsdf::new(fox), 0.3, 100.0, 0.02), [o1, o2, o3]),
        ("lossless", AggregatedBcsdf::new(FurBcsdf::new(fox.lossless()), 0.5, 30.0, 0.1), [o2; 3]),
        ("no direct, poles", AggregatedBcsdf::new(FurBcsdf::new(FiberParams::preset("dark").unwrap()), 0.2, 500.0, 0.0), [o3; 3]),
    ]
}

#[test]
fn furnace_equals_stated_energy() {
    let mut rng = Rng::new(21);
    for (name, agg, out) in cases() {
        for _ in 0..3 {
            let wo = random_dir(&mut rng);
            let frame = agg.prepare(wo, &out);
            assert!(!frame.repairs().any(), "{name}: valid outputs were repaired");
            let stated = frame.albedo();
            let est = sphere_integral(120, 240, rng.next_u64(), Rgb::ZERO, |wi| frame.eval(wi));
            for c in 0..3 {
                assert!((est.0[c] - stated.0[c]).abs() < 0.01 * stated.0[c], "{name} ch {c}: {} vs {}", est.0[c], stated.0[c]);
                assert!(stated.0[c] <= 1.0 + 1e-12);
            }
            let total_pdf = sphere_integral(120, 240, rng.next_u64(), 0.0, |wi| frame.pdf(wi));
            assert!((total_pdf - 1.0).abs() < 0.01, "{name}: ∫pdf = {total_pdf}");
        }
    }
}

#[test]
fn sampling_is_consistent() {
    let mut rng = Rng::new(22);
    for (name, agg, out) in cases() {
        let wo = random_dir(&mut rng);
        let frame = agg.prepare(wo, &out);
        let grey = out[0] == out[1] && out[1] == out[2] && agg.fiber().params().sigma_ca.0.iter().all(|&s| s == 0.0);
        for _ in 0..2000 {
            let s = frame.sample(rng.uniform4()).expect("scatters");
            let (v, pdf) = frame.eval_pdf(s.wi);
            assert!((pdf - s.pdf).abs() <= 1e-4 * pdf, "{name}");
            assert!(v.is_finite() && s.value == v);
            if grey {
                // Identical channels and a lossless fiber: every weight equals the total energy.
                let w = s.weight();
                let e = frame.albedo();
                for c in 0..3 {
                    assert!((w.0[c] - e.0[c]).abs() < 0.01 * e.0[c], "{name}: weight {} vs {}", w.0[c], e.0[c]);
                }
            }
        }
    }
}

#[test]
fn chi_square_goodness_of_fit() {
    let all = cases();
    let alpha = 1.0 - (1.0f64 - 0.01).powf(1.0 / all.len() as f64);
    let mut rng = Rng::new(23);
    for (name, agg, out) in all {
        let frame = agg.prepare(dir(0.4, 1.0), &out);
        let samples: Vec<Vec3> = (0..1_000_000).filter_map(|_| frame.sample_direction(rng.uniform4()).map(|s| s.0)).collect();
        let pv = chi2_pvalue(&samples, |w| frame.pdf(w), 80, 160);
        assert!(pv > alpha, "{name}: χ² p = {pv:.3e}");
    }
}

#[test]
fn repair_rule_keeps_energy_at_most_one() {
    let mut rng = Rng::new(24);
    let fox = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
    let mut repaired = 0;
    for i in 0..5000 {
        // Anything a network could emit: huge, negative, NaN, infinite.
        let mut wild = || match rng.below(6) {
            0 => f64::NAN,
            1 => f64::INFINITY * if rng.uniform() < 0.5 { 1.0 } else { -1.0 },
            2 => (rng.uniform() - 0.5) * 1e6,
            _ => (rng.uniform() - 0.3) * 3.0,
        };
        let o = AggregatedOutputs::from_array(std::array::from_fn(|_| wild()));
        let agg = AggregatedBcsdf::new(fox.clone(), 0.3, 100.0, if i % 2 == 0 { 0.2 } else { 2.0 });
        let wo = random_dir(&mut rng);
        let frame = agg.prepare(wo, &[o; 3]);
        repaired += frame.repairs().any() as u32;
        let e = frame.albedo();
        assert!(e.is_finite() && e.max_channel() <= 1.0 + 1e-12 && e.min_channel() >= 0.0, "{o:?}: {e:?}");
        let wi = random_dir(&mut rng);
        let (v, pdf) = frame.eval_pdf(wi);
        assert!(v.is_finite() && pdf.is_finite() && v.min_channel() >= 0.0);
        if let Some(s) = frame.sample(rng.uniform4()) {
            assert!(s.pdf.is_finite() && s.value.is_finite());
        }
    }
    assert!(repaired > 4000, "the wild outputs must be counted as repaired: {repaired}");
}

#[test]
fn repair_rule_examples() {
    let o = outputs(0.9, [0.3, 0.3, 0.3], [1.0; 5]);
    let (r, rep) = repair(&o, 0.8, 0.1);
    // Budget 1 − 0.1 − 0.72 = 0.18 shared in proportion.
    assert_eq!(rep.energy_scaled, 1);
    assert!((r.a_t + r.a_m + r.a_b - 0.18).abs() < 1e-12 && (r.a_t - 0.06).abs() < 1e-12);
    let (r, _) = repair(&AggregatedOutputs { u: 1.0, ..o }, 1.0, 0.5);
    assert!((r.u - 0.5).abs() < 1e-12 && r.a_t == 0.0);
    let (r, rep) = repair(&AggregatedOutputs { beta_t: f64::NAN, y: [0.0; 5], u: -1.0, ..o }, 0.5, 0.0);
    assert_eq!((rep.non_finite, r.beta_t, r.y, r.u), (1, 0.3, [1.0; 5], 0.0));
    let (_, rep) = repair(&outputs(0.3, [0.1, 0.1, 0.1], [1.0; 5]), 0.8, 0.1);
    assert!(!rep.any());
}

#[test]
fn edge_directions_are_finite() {
    for (name, agg, out) in cases() {
        for wo in [Vec3::X, -Vec3::X, dir(0.0, 0.0)] {
            let frame = agg.prepare(wo, &out);
            for wi in [Vec3::X, -Vec3::X, dir(0.0, PI), dir(0.0, 0.0), Vec3::new(f64::NAN, 0.0, 0.0)] {
                let (v, pdf) = frame.eval_pdf(wi);
                assert!(v.is_finite() && pdf.is_finite(), "{name}");
            }
            for u in [[0.0; 4], [0.999_999_999; 4]] {
                if let Some(s) = frame.sample(u) {
                    assert!(s.wi.is_finite() && s.pdf > 0.0, "{name}");
                }
            }
        }
    }
}

#[test]
fn the_scattering_frame_is_the_frame_without_direct_bit_for_bit() {
    // `scattering` builds `new(..).without_direct()` in place: same albedo, values, pdfs and
    // samples to the last bit, at random and at edge directions.
    let mut rng = Rng::new(28);
    for (name, agg, out) in cases() {
        for wo in [random_dir(&mut rng), Vec3::X, -Vec3::X, Vec3::new(f64::NAN, 0.0, 1.0)] {
            let moved = AggregatedFrame::new(agg.fiber(), agg.a_d(), wo, &out).without_direct();
            let built = AggregatedFrame::scattering(agg.fiber(), agg.a_d(), wo, &out);
            assert_eq!(moved.albedo(), built.albedo(), "{name}");
            assert_eq!(moved.repairs(), built.repairs(), "{name}");
            for _ in 0..50 {
                let wi = random_dir(&mut rng);
                assert_eq!(moved.eval_pdf(wi), built.eval_pdf(wi), "{name}");
                let u = rng.uniform4();
                assert_eq!(moved.sample(u).map(|s| (s.wi, s.pdf)), built.sample(u).map(|s| (s.wi, s.pdf)), "{name}");
            }
        }
    }
}

#[test]
fn without_direct_removes_exactly_the_direct_energy() {
    let mut rng = Rng::new(27);
    for (name, agg, out) in cases() {
        let wo = random_dir(&mut rng);
        let full = agg.prepare(wo, &out);
        let part = agg.prepare(wo, &out).without_direct();
        for c in 0..3 {
            assert!((full.albedo().0[c] - agg.a_d() - part.albedo().0[c]).abs() < 1e-12, "{name}");
        }
        let est = sphere_integral(120, 240, rng.next_u64(), Rgb::ZERO, |wi| part.eval(wi));
        let total_pdf = sphere_integral(120, 240, rng.next_u64(), 0.0, |wi| part.pdf(wi));
        assert!((total_pdf - 1.0).abs() < 0.01, "{name}: ∫pdf = {total_pdf}");
        for c in 0..3 {
            assert!((est.0[c] - part.albedo().0[c]).abs() < 0.01 * part.albedo().0[c], "{name} ch {c}");
        }
        for _ in 0..500 {
            let s = part.sample(rng.uniform4()).expect("scatters");
            assert!((part.pdf(s.wi) - s.pdf).abs() <= 1e-4 * s.pdf, "{name}");
        }
    }
}
