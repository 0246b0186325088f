//! The medulla table lookups ([`bcsdf::MedullaProfiles`]): interpolated azimuthal and
//! longitudinal densities are finite, ≥ 0 and integrate to 1 over their bins; sampled values lie
//! in range where the density is positive; mean path lengths are finite and ≥ 0. Inputs cover the
//! grid, its edges (σ = 0 and the maximum, g = 0 and 0.95, θ → ±π/2, |h| → 1) and beyond.

use super::{draw, Check, Component, Kind};
use bcsdf::math::{FRAC_PI_2, PI, TAU};
use bcsdf::sampling::{Rng, ONE_MINUS_EPSILON};
use bcsdf::MedullaProfiles;

/// ∫ density = 1 bound: the tables are f32 histograms normalised in f64 before rounding, so each
/// of the ≤ 96 bins carries a relative error ≤ 2⁻²⁴ ≈ 6e-8; their sum is within ~6e-6 of 1.
/// 1e-5 leaves margin.
pub const NORM_TOL: f64 = 1e-5;

/// Case: σ, |h|, g, θ_in, φ, sin θ, u_φ, u_θ, w_back, mirrored (0/1).
#[derive(Debug)]
pub struct MedullaStress;

impl Component for MedullaStress {
    fn name(&self) -> &'static str {
        "medulla tables"
    }
    fn other_name(&self) -> &'static str {
        "sample out of range"
    }
    fn applies(&self) -> [bool; 3] {
        [true, false, true]
    }
    fn arity(&self) -> usize {
        10
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let gr = *MedullaProfiles::embedded().grid();
        let sigma = draw::pick(draw::log_range(rng, 1e-4, gr.sigma_max * 1.5), rng, 0.15, &[0.0, gr.sigma_max, 1e4, 1e-300]);
        let h = draw::pick(rng.uniform(), rng, 0.15, &[0.0, 1.0, 1.0 - 1e-15, 1.5]);
        let g = draw::pick(draw::range(rng, 0.0, gr.g_max), rng, 0.15, &[0.0, gr.g_max, 0.99]);
        let t = draw::pick(draw::range(rng, -FRAC_PI_2, FRAC_PI_2), rng, 0.15, &[FRAC_PI_2, -FRAC_PI_2, 0.0, gr.theta_max, -gr.theta_max]);
        let phi = draw::pick(draw::range(rng, -PI, PI), rng, 0.1, &[-PI, PI, 0.0]);
        let s = draw::pick(draw::range(rng, -1.0, 1.0), rng, 0.1, &[-1.0, 1.0, 0.0]);
        let mut u = || draw::pick(rng.uniform(), rng, 0.1, &[0.0, ONE_MINUS_EPSILON]);
        let (u1, u2, wb) = (u(), u(), u());
        vec![sigma, h, g, t, phi, s, u1, u2, wb, (rng.uniform() < 0.5) as u8 as f64]
    }
    fn check(&self, v: &[f64], c: &mut Check<'_>) {
        let m = MedullaProfiles::embedded();
        let gr = *m.grid();
        let (sigma, h, g, theta_in, phi, sin_t, u1, u2, wb, mirrored) = (v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9] != 0.0);
        let az = m.azimuthal_corners(sigma, h, g);
        c.value("azimuthal pdf", m.azimuthal_pdf(&az, phi, mirrored));
        let n = gr.n_phi;
        let total: f64 = (0..n).map(|k| m.azimuthal_pdf(&az, -PI + (k as f64 + 0.5) * TAU / n as f64, mirrored) * TAU / n as f64).sum();
        c.discrepancy((total - 1.0).abs());
        c.ensure(Kind::Energy, total <= 1.0 + NORM_TOL, || format!("∫ azimuthal pdf = {total:e}"));
        c.ensure(Kind::Pdf, total >= 1.0 - NORM_TOL, || format!("∫ azimuthal pdf = {total:e} < 1"));
        let p = m.sample_azimuthal(&az, u1, mirrored);
        if c.finite("sampled φ", p) {
            c.ensure(Kind::Other, (-PI..=PI).contains(&p), || format!("sampled φ {p}"));
            let d = m.azimuthal_pdf(&az, p, mirrored);
            c.ensure(Kind::Pdf, d > 0.0, || format!("sampled φ {p} has density {d:e}"));
        }
        c.value("mean path", m.mean_path(sigma, h, g));
        // The medulla's absorption exponent σ_m,a κ, drawn from the same σ (any non-negative value).
        let t = m.transmission_in(&m.slice(sigma, g), h, sigma * u1);
        if c.value("medulla transmission", t) {
            c.ensure(Kind::Energy, t <= 1.0, || format!("medulla transmission {t:e} > 1"));
        }
        let exits = m.exit_distribution(sigma, g, theta_in);
        c.value("smallest exit bin", exits.iter().copied().fold(f64::INFINITY, f64::min));
        let total: f64 = exits.iter().sum();
        c.discrepancy((total - 1.0).abs());
        c.ensure(Kind::Energy, total <= 1.0 + NORM_TOL, || format!("Σ exit distribution = {total:e}"));
        c.ensure(Kind::Pdf, total >= 1.0 - NORM_TOL, || format!("Σ exit distribution = {total:e} < 1"));
        let lc = m.longitudinal_corners(sigma, g, theta_in);
        c.value("longitudinal pdf", m.longitudinal_pdf(&lc, sin_t, wb));
        let n = gr.n_theta_out;
        let total: f64 = (0..n).map(|k| m.longitudinal_pdf(&lc, -1.0 + (k as f64 + 0.5) * 2.0 / n as f64, wb) * 2.0 / n as f64).sum();
        c.discrepancy((total - 1.0).abs());
        c.ensure(Kind::Energy, total <= 1.0 + NORM_TOL, || format!("∫ longitudinal pdf = {total:e}"));
        c.ensure(Kind::Pdf, total >= 1.0 - NORM_TOL, || format!("∫ longitudinal pdf = {total:e} < 1"));
        let s = m.sample_longitudinal(&lc, u2, wb);
        if c.finite("sampled sin θ", s) {
            c.ensure(Kind::Other, (-1.0..=1.0).contains(&s), || format!("sampled sin θ {s}"));
            let d = m.longitudinal_pdf(&lc, s, wb);
            c.ensure(Kind::Pdf, d > 0.0, || format!("sampled sin θ {s} has density {d:e}"));
        }
    }
}
