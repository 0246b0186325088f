//! Property tests (proptest, fixed seed) of the invariants the scattering models hold by
//! construction: energy ≤ 1, pdf ≥ 0 and equal to the sampled pdf, sample weight = f·cos/pdf,
//! φ symmetry of the aggregated lobes, and the repair rule's output ranges.
//!
//! Every block runs a fixed number of cases from a fixed seed with no failure persistence, so
//! CI is deterministic; a failure prints the minimal (shrunk) input to replay.

mod common;

use bcsdf::aggregated::domain::check_outputs;
use bcsdf::aggregated::{repair, AggregatedFrame, AggregatedOutputs, OUTPUT_COUNT};
use bcsdf::math::{FRAC_PI_2, PI};
use bcsdf::params::{MIN_ROUGHNESS, PARAM_SPECS};
use bcsdf::{FiberParams, FurBcsdf, Rgb, Vec3};
use common::dir;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0x5eed_1400), failure_persistence: None, max_shrink_iters: 256, ..Config::default() }
}

/// A fiber parameter set anywhere in the *valid* ranges (not only the training domain), with
/// the edges (σ = 0, κ → 0 and the maximum, g = 0 and its maximum, β at the minimum) drawn often.
fn fiber_params() -> impl Strategy<Value = FiberParams> {
    let param = |k: usize| {
        let (lo, hi) = PARAM_SPECS[k].valid;
        let (dlo, dhi) = PARAM_SPECS[k].domain;
        prop_oneof![4 => dlo..=dhi, 1 => lo..=hi, 1 => Just(lo), 1 => Just(hi)]
    };
    // σ ranges up to 10⁴ per radius: draw them log-uniformly so small values are covered too.
    let sigma = |k: usize| {
        let (_, hi) = PARAM_SPECS[k].valid;
        prop_oneof![1 => Just(0.0), 3 => (-4.0f64..hi.log10()).prop_map(|e| 10f64.powf(e))]
    };
    (
        (param(0), param(1), param(2), param(3), param(4)),
        (sigma(5), sigma(5), sigma(5), sigma(6), sigma(7)),
        (param(8), param(9)),
    )
        .prop_map(|((kappa, eta, alpha, beta_m, beta_n), (r, g, b, sigma_ma, sigma_ms), (hg, layers))| {
            FiberParams::new(kappa, eta, alpha, beta_m, beta_n, Rgb::new(r, g, b), sigma_ma, sigma_ms, hg, layers)
                .expect("drawn inside the valid ranges")
        })
}

/// A unit direction: sin θ in [−1, 1] with the poles and their neighbourhood drawn often, φ anywhere.
fn direction() -> impl Strategy<Value = Vec3> {
    let sin_t = prop_oneof![4 => -1.0f64..=1.0, 1 => Just(1.0), 1 => Just(-1.0), 1 => 0.999_999f64..1.0, 1 => -1.0f64..-0.999_999];
    (sin_t, -PI..=PI).prop_map(|(s, p)| dir(s, p))
}

fn uniforms() -> impl Strategy<Value = [f64; 4]> {
    let u = || prop_oneof![8 => 0.0f64..1.0, 1 => Just(0.0), 1 => Just(bcsdf::sampling::ONE_MINUS_EPSILON)];
    [u(), u(), u(), u()]
}

/// Any f64 at all (NaN, ±∞, subnormals, huge), or an ordinary value in a plausible range.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![2 => any::<f64>(), 2 => -3.0f64..3.0, 1 => Just(0.0), 1 => Just(f64::NAN), 1 => Just(f64::INFINITY), 1 => Just(-0.0)]
}

fn wild_outputs() -> impl Strategy<Value = AggregatedOutputs> {
    proptest::array::uniform15(wild()).prop_map(AggregatedOutputs::from_array)
}

/// Outputs that are valid (inside their ranges), so the repair rule changes at most the energies.
fn valid_outputs() -> impl Strategy<Value = AggregatedOutputs> {
    (
        0.0f64..1.0,
        proptest::array::uniform3(-FRAC_PI_2..=FRAC_PI_2),
        proptest::array::uniform3(MIN_ROUGHNESS..1.5),
        proptest::array::uniform3(0.0f64..0.4),
        proptest::array::uniform5(0.0f64..2.0),
    )
        .prop_map(|(u, t, b, a, mut y)| {
            if y.iter().sum::<f64>() <= 0.0 {
                y = [1.0; 5];
            }
            AggregatedOutputs { u, theta_t: t[0], theta_m: t[1], theta_b: t[2], beta_t: b[0], beta_m: b[1], beta_b: b[2], a_t: a[0], a_m: a[1], a_b: a[2], y }
        })
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b { 0.0 } else { (a - b).abs() / a.abs().max(b.abs()) }
}

/// Importance-sampled estimate of the directional albedo: mean and standard error of the
/// sample weights per channel (a refused sample counts 0).
fn mc_albedo(mut sample: impl FnMut([f64; 4]) -> Option<Rgb>, n: usize, seed: u64) -> (Rgb, Rgb) {
    let mut rng = bcsdf::sampling::Rng::new(seed);
    let (mut s, mut s2) = (Rgb::ZERO, Rgb::ZERO);
    for _ in 0..n {
        let u = [rng.uniform(), rng.uniform(), rng.uniform(), rng.uniform()];
        if let Some(w) = sample(u) {
            s += w;
            s2 += w * w;
        }
    }
    let mean = s / n as f64;
    let var = Rgb(std::array::from_fn(|c| (s2.0[c] / n as f64 - mean.0[c] * mean.0[c]).max(0.0)));
    (mean, Rgb(var.0.map(|v| (v / n as f64).sqrt())))
}

proptest! {
    #![proptest_config(config(48))]

    /// Energy ≤ 1: the stated albedo of the single-fiber model, and an importance-sampled
    /// estimate of ∫ eval dω that agrees with it.
    #[test]
    fn fur_energy_at_most_one(p in fiber_params(), wo in direction(), seed in any::<u64>()) {
        let fur = FurBcsdf::new(p);
        let frame = fur.prepare(wo);
        let stated = frame.albedo();
        let (est, err) = mc_albedo(|u| frame.sample(u).map(|s| s.weight()), 4000, seed);
        for c in 0..3 {
            prop_assert!(stated.0[c].is_finite() && stated.0[c] >= 0.0 && stated.0[c] <= 1.0 + 1e-9, "stated albedo {:?}", stated);
            let tol = 6.0 * err.0[c] + 0.02 * stated.0[c] + 1e-6;
            prop_assert!(est.0[c] <= 1.0 + tol, "estimated albedo {:?} ± {:?}", est, err);
            prop_assert!((est.0[c] - stated.0[c]).abs() <= tol, "channel {c}: estimate {} ± {} against stated {}", est.0[c], err.0[c], stated.0[c]);
        }
    }
}

proptest! {
    #![proptest_config(config(96))]

    /// pdf ≥ 0 everywhere; a sample's pdf equals pdf(wi); its value equals eval(wi) (= f·cos θ_i);
    /// its weight is value / pdf, finite and ≥ 0.
    #[test]
    fn fur_pdf_and_weight(p in fiber_params(), wo in direction(), wi in direction(), us in proptest::collection::vec(uniforms(), 16)) {
        let fur = FurBcsdf::new(p);
        let frame = fur.prepare(wo);
        let (v, pdf) = frame.eval_pdf(wi);
        prop_assert!(pdf.is_finite() && pdf >= 0.0, "pdf {pdf}");
        prop_assert!(v.is_finite() && v.0.iter().all(|&x| x >= 0.0), "eval {:?}", v);
        for u in us {
            if let Some(s) = frame.sample(u) {
                prop_assert!(s.pdf > 0.0 && s.pdf.is_finite());
                // A fresh evaluation re-derives the angles from wi, a few ulps off the drawn ones,
                // which the narrowest lobes amplify (`resample_tolerance`).
                let tol = bcsdf::fur::resample_tolerance(p.beta_m);
                prop_assert!(rel(s.pdf, frame.pdf(s.wi)) <= tol, "sampled pdf {} vs pdf {}", s.pdf, frame.pdf(s.wi));
                let f = frame.eval(s.wi);
                let w = s.weight();
                for c in 0..3 {
                    prop_assert!(rel(s.value.0[c], f.0[c]) <= tol, "sampled value {:?} vs eval {:?}", s.value, f);
                    prop_assert!(w.0[c].is_finite() && w.0[c] >= 0.0);
                    prop_assert!(rel(w.0[c], f.0[c] / s.pdf) <= tol, "weight {:?} vs f·cos/pdf", w);
                }
            }
        }
    }

    /// The repair rule maps any 15 numbers (NaN, ±∞, huge, negative) into the valid ranges with
    /// total energy u·E + A_t + A_m + A_b + A_d ≤ 1; outputs with u ∈ (0, 1) pass `check_outputs`.
    #[test]
    fn repair_output_in_range(o in wild_outputs(), e_single in wild(), a_d in wild()) {
        let (r, _) = repair(&o, e_single, a_d);
        let a = r.to_array();
        prop_assert!(a.iter().all(|v| v.is_finite()), "{:?}", a);
        prop_assert!((0.0..=1.0).contains(&r.u));
        for t in [r.theta_t, r.theta_m, r.theta_b] {
            prop_assert!((-FRAC_PI_2..=FRAC_PI_2).contains(&t));
        }
        for b in [r.beta_t, r.beta_m, r.beta_b] {
            prop_assert!((MIN_ROUGHNESS..=1.5).contains(&b));
        }
        prop_assert!(a[7..OUTPUT_COUNT].iter().all(|&v| v >= 0.0));
        prop_assert!(r.y.iter().sum::<f64>() > 0.0);
        let e = if e_single.is_finite() { e_single.clamp(0.0, 1.0) } else { 0.0 };
        let ad = if a_d.is_finite() { a_d.clamp(0.0, 1.0) } else { 0.0 };
        if e_single.is_finite() && a_d.is_finite() {
            let total = r.u * e + r.a_t + r.a_m + r.a_b + ad;
            prop_assert!(total <= 1.0 + 1e-12, "total energy {total}");
        }
        match check_outputs(&a) {
            Ok(()) => {}
            Err((k, rule)) => prop_assert!(k == 0 && (r.u == 0.0 || r.u == 1.0), "output {k} breaks `{rule}`: {:?}", a),
        }
    }
}

proptest! {
    #![proptest_config(config(48))]

    /// Aggregated BCSDF: energy ≤ 1 (stated and sampled) for any outputs, the sampled pdf equals
    /// pdf(wi), value = eval(wi), weight = value / pdf.
    #[test]
    fn aggregated_energy_pdf_weight(p in fiber_params(), wo in direction(), o in proptest::array::uniform3(prop_oneof![valid_outputs(), wild_outputs()]), a_d in prop_oneof![0.0f64..=1.0, wild()], seed in any::<u64>()) {
        let fur = FurBcsdf::new(p);
        let frame = AggregatedFrame::new(&fur, a_d, wo, &o);
        let stated = frame.albedo();
        for c in 0..3 {
            prop_assert!(stated.0[c].is_finite() && stated.0[c] >= 0.0 && stated.0[c] <= 1.0 + 1e-9, "stated albedo {:?}", stated);
        }
        let mut rng = bcsdf::sampling::Rng::new(seed);
        for _ in 0..16 {
            let u = [rng.uniform(), rng.uniform(), rng.uniform(), rng.uniform()];
            if let Some(s) = frame.sample(u) {
                // The inherited lobes are the fiber's and the extended ones may be as narrow:
                // the conditioning of the smallest roughness (`resample_tolerance`).
                let tol = bcsdf::fur::resample_tolerance(bcsdf::params::MIN_ROUGHNESS);
                prop_assert!(rel(s.pdf, frame.pdf(s.wi)) <= tol);
                let f = frame.eval(s.wi);
                for c in 0..3 {
                    prop_assert!(rel(s.value.0[c], f.0[c]) <= tol);
                    prop_assert!(rel(s.weight().0[c], f.0[c] / s.pdf) <= tol);
                }
            }
        }
        let (est, err) = mc_albedo(|u| frame.sample(u).map(|s| s.weight()), 4000, seed ^ 1);
        for c in 0..3 {
            let tol = 6.0 * err.0[c] + 0.03 * stated.0[c] + 1e-6;
            prop_assert!(est.0[c] <= 1.0 + tol, "estimated albedo {:?} ± {:?}", est, err);
        }
    }

    /// φ symmetry: every aggregated lobe (top, middle, bottom, direct) takes the same value at
    /// relative azimuths +φ and −φ. (The inherited single-fiber part is symmetric only up to the
    /// medulla tables' binning, ~0.2 % at κ → 1 near the poles, so it is not asserted here.)
    #[test]
    fn aggregated_lobes_symmetric_in_phi(p in fiber_params(), wo in direction(), o in proptest::array::uniform3(prop_oneof![valid_outputs(), wild_outputs()]), a_d in 0.0f64..=1.0, pairs in proptest::collection::vec((-1.0f64..=1.0, 0.0..=PI), 16)) {
        let fur = FurBcsdf::new(p);
        let frame = AggregatedFrame::with_threshold(&fur, a_d, wo, &o, 0.0);
        let phi_o = wo.z.atan2(wo.y);
        for (s, phi) in pairs {
            let a = frame.components(dir(s, phi_o + phi));
            let b = frame.components(dir(s, phi_o - phi));
            for (k, (x, y)) in a.iter().zip(&b).enumerate().skip(1) {
                for c in 0..3 {
                    prop_assert!(rel(x.0[c], y.0[c]) <= 1e-9 || (x.0[c] - y.0[c]).abs() <= 1e-12,
                        "component {k} channel {c} at sin θ = {s}, φ = ±{phi}: {} vs {}", x.0[c], y.0[c]);
                }
            }
        }
    }
}
