//! `AggregatedFrame` and its repair rule, fed the embedded network's outputs and wild outputs
//! (NaN, ±Inf, huge, subnormal, negative): the repaired outputs must be in range, energy ≤ 1, and
//! eval / pdf / sample consistent.

use super::fur::{draw_fiber, draw_u, fiber_of, resample_tol, ENERGY_EPS};
use super::{dir, draw, Check, Component, Kind};
use bcsdf::aggregated::{direct_transmission, repair, AggregatedFrame, AggregatedOutputs, MAX_EXTENDED_BETA, OUTPUT_COUNT, SKIP_ENERGY};
use bcsdf::math::{FRAC_PI_2, TAU};
use bcsdf::params::MIN_ROUGHNESS;
use bcsdf::sampling::Rng;

/// Case: 12 fiber values, ρ, N, sin θ_o, φ_o, sin θ_i, φ_i, u₀..u₃, mode (0 network, 1 wild),
/// 45 wild outputs (3 channels × 15).
#[derive(Debug)]
pub struct AggregatedStress;

const WILD: [f64; 14] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1e308,
    -1e308,
    1e-320,
    -1e-320,
    -1e-3,
    1e6,
    -1e6,
    FRAC_PI_2,
    1.0,
];

/// N and ρ with their edges (N = 1 and 1000, ρ = 0.05 and 0.6) and beyond the domain.
pub fn draw_n_rho(rng: &mut Rng) -> (f64, f64) {
    let n = draw::pick(draw::log_range(rng, 1.0, 1000.0), rng, 0.2, &[1.0, 2.0, 1000.0, 5000.0]);
    let rho = draw::pick(draw::range(rng, 0.05, 0.6), rng, 0.2, &[0.05, 0.6, 0.01, 0.9]);
    (n, rho)
}

impl Component for AggregatedStress {
    fn name(&self) -> &'static str {
        "AggregatedBcsdf"
    }
    fn other_name(&self) -> &'static str {
        "repair output out of range, bad sample"
    }
    fn applies(&self) -> [bool; 3] {
        [true, true, true]
    }
    fn arity(&self) -> usize {
        68
    }
    fn material_len(&self) -> usize {
        12
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let mut v = draw_fiber(rng).to_vec();
        let (n, rho) = draw_n_rho(rng);
        v.extend([rho, n]);
        v.push(draw::sin_theta(rng, 0.1));
        v.push(TAU * rng.uniform());
        v.push(draw::sin_theta(rng, 0.1));
        v.push(TAU * rng.uniform());
        for _ in 0..4 {
            v.push(draw_u(rng));
        }
        let wild = rng.uniform() < 0.5;
        v.push(if wild { 1.0 } else { 0.0 });
        for _ in 0..3 * OUTPUT_COUNT {
            let x = rng.uniform();
            v.push(if x < 0.2 {
                WILD[rng.below(WILD.len() as u64) as usize]
            } else if x < 0.6 {
                draw::range(rng, -0.2, 1.6)
            } else {
                // Any sign, any magnitude from 1e-6 to 1e3.
                let m = draw::log_range(rng, 1e-6, 1e3);
                if rng.uniform() < 0.2 { -m } else { m }
            });
        }
        v
    }
    fn check(&self, v: &[f64], c: &mut Check<'_>) {
        let p = match fiber_of(v) {
            Ok(p) => p,
            Err(e) => {
                c.ensure(Kind::Other, false, || format!("case is not a valid parameter set: {e}"));
                return;
            }
        };
        let (rho, n) = (v[12], v[13]);
        let (wo, wi) = (dir(v[14], v[15]), dir(v[16], v[17]));
        let u = [v[18], v[19], v[20], v[21]];
        let outputs: [AggregatedOutputs; 3] = if v[22] == 0.0 {
            match inference::default_model().predict_rgb(&p, rho, n, v[14].clamp(-1.0, 1.0).asin()) {
                Ok(o) => o,
                Err(e) => {
                    c.ensure(Kind::Other, false, || format!("network refused finite inputs: {e}"));
                    return;
                }
            }
        } else {
            std::array::from_fn(|ch| AggregatedOutputs::from_array(std::array::from_fn(|k| v[23 + ch * OUTPUT_COUNT + k])))
        };
        let pair = super::fur::fur_of(v, p);
        let f = &pair.0;
        let a_d = direct_transmission(n, rho);
        let e_single = f.prepare(wo).albedo();
        for ch in 0..3 {
            let (o, _) = repair(&outputs[ch], e_single.0[ch], a_d);
            let in_range = o.u >= 0.0
                && o.u <= 1.0
                && [o.theta_t, o.theta_m, o.theta_b].iter().all(|t| (-FRAC_PI_2..=FRAC_PI_2).contains(t))
                && [o.beta_t, o.beta_m, o.beta_b].iter().all(|b| (MIN_ROUGHNESS..=MAX_EXTENDED_BETA).contains(b))
                && [o.a_t, o.a_m, o.a_b].iter().all(|a| a.is_finite() && *a >= 0.0)
                && o.y.iter().all(|y| y.is_finite() && *y >= 0.0)
                && o.y.iter().sum::<f64>() > 0.0
                && o.y.iter().sum::<f64>().is_finite();
            c.ensure(Kind::Other, in_range, || format!("repair output out of range: {o:?}"));
            let e = o.u * e_single.0[ch] + o.a_t + o.a_m + o.a_b + a_d;
            if c.value("repaired energy", e) {
                c.ensure(Kind::Energy, e <= 1.0 + ENERGY_EPS, || format!("repaired energy {e:e} > 1 (channel {ch})"));
            }
        }
        for threshold in [SKIP_ENERGY, 0.0] {
            let frame = AggregatedFrame::with_threshold(&f, a_d, wo, &outputs, threshold);
            for &x in &frame.albedo().0 {
                if c.value("albedo", x) {
                    c.ensure(Kind::Energy, x <= 1.0 + ENERGY_EPS, || format!("albedo {x:e} > 1 (threshold {threshold})"));
                }
            }
            let (val, pdf) = frame.eval_pdf(wi);
            for &x in &val.0 {
                c.value("eval", x);
            }
            c.value("pdf", pdf);
            if let Some((w, lobe)) = frame.sample_direction(u) {
                if c.verbose {
                    eprintln!("  sampled {lobe:?}: {w:?}");
                }
                let (_, p2) = frame.eval_pdf(w);
                c.ensure(Kind::Pdf, !w.is_finite() || p2 > 0.0, || format!("sampled direction {w:?} has pdf {p2:e}"));
            }
            if let Some(s) = frame.sample(u) {
                c.value("sample pdf", s.pdf);
                // Re-evaluate from a fresh frame (same inputs): the deterministic code must agree.
                let fresh = AggregatedFrame::with_threshold(&f, a_d, wo, &outputs, threshold);
                let (f2, p2) = fresh.eval_pdf(s.wi);
                // The extended lobes may be as narrow as the smallest roughness (the repair
                // rule's floor), narrower than the inherited ones: the bound of the narrowest.
                let tol = resample_tol(MIN_ROUGHNESS);
                c.relative(Kind::Pdf, "sampled pdf vs pdf", s.pdf, p2, 1e-300, tol);
                let w = s.weight();
                for ch in 0..3 {
                    if c.value("weight", w.0[ch]) {
                        c.relative(Kind::Weight, "weight vs f·cos/pdf", w.0[ch], f2.0[ch] / p2, 1e-300, tol);
                    }
                }
            }
        }
    }
}
