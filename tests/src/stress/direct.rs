//! The direct-transmission fit A_d(N, ρ) (both placements): in [0, 1], finite for any input
//! (non-finite and negative included), and non-increasing in N and in ρ.

use super::{draw, Check, Component, Kind};
use bcsdf::aggregated::{direct_transmission, direct_transmission_fit, DIRECT_FIT_CLUMPED, DIRECT_FIT_UNIFORM};
use bcsdf::sampling::Rng;

/// Case: N, ρ, N' ≥ N, ρ' ≥ ρ.
#[derive(Debug)]
pub struct DirectStress;

const WILD: [f64; 8] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -1.0, 1e308, 1e-320, 1e6];

impl Component for DirectStress {
    fn name(&self) -> &'static str {
        "A_d fit"
    }
    fn other_name(&self) -> &'static str {
        "out of [0, 1] or increasing"
    }
    fn applies(&self) -> [bool; 3] {
        [true, false, false]
    }
    fn arity(&self) -> usize {
        4
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let n = draw::pick(draw::log_range(rng, 1.0, 2000.0), rng, 0.1, &[1.0, 1000.0, 2.0, 1e4]);
        let rho = draw::pick(draw::range(rng, 0.0, 1.0), rng, 0.1, &[0.05, 0.6, 0.0, 1.0]);
        let (n2, rho2) = if rng.uniform() < 0.5 {
            // Nearby: one f64 ulp up to 1% larger.
            (n * (1.0 + draw::log_range(rng, f64::EPSILON, 1e-2)), rho * (1.0 + draw::log_range(rng, f64::EPSILON, 1e-2)))
        } else {
            (n * draw::range(rng, 1.0, 10.0), rho + draw::range(rng, 0.0, 1.0 - rho))
        };
        if rng.uniform() < 0.05 {
            // Any input, non-finite included (only checked for range).
            let mut w = || WILD[rng.below(WILD.len() as u64) as usize];
            return vec![w(), w(), w(), w()];
        }
        vec![n, rho, n2, rho2]
    }
    fn check(&self, v: &[f64], c: &mut Check<'_>) {
        let (n, rho, n2, rho2) = (v[0], v[1], v[2], v[3]);
        for coeffs in [&DIRECT_FIT_CLUMPED, &DIRECT_FIT_UNIFORM] {
            let a = direct_transmission_fit(coeffs, n, rho);
            if c.value("A_d", a) {
                c.ensure(Kind::Energy, a <= 1.0, || format!("A_d({n}, {rho}) = {a:e} > 1"));
            }
            let monotone_inputs = [n, rho, n2, rho2].iter().all(|x| x.is_finite() && *x >= 0.0) && n2 >= n && rho2 >= rho;
            if monotone_inputs {
                let b = direct_transmission_fit(coeffs, n2, rho);
                let d = direct_transmission_fit(coeffs, n, rho2);
                // Exactly non-increasing: x = Nρ grows, a + b·x grows, a negative power falls;
                // only equal rounded products may give equal values.
                c.ensure(Kind::Other, b <= a, || format!("A_d increases in N: A_d({n}, {rho}) = {a:e} < A_d({n2}, {rho}) = {b:e}"));
                c.ensure(Kind::Other, d <= a, || format!("A_d increases in ρ: A_d({n}, {rho}) = {a:e} < A_d({n}, {rho2}) = {d:e}"));
            }
        }
        let a = direct_transmission(n, rho);
        c.ensure(Kind::Other, (0.0..=1.0).contains(&a), || format!("direct_transmission({n}, {rho}) = {a:e}"));
    }
}
