//! Direct transport A_d(N, ρ): the fraction of light that crosses a bundle without touching a fiber,
//! measured on random bundles, and the fit of the seed's form (a + b·N·ρ)^c + d to it.

use crate::bundle::{Bundle, Placement};
use crate::linalg::solve;
use bcsdf::sampling::Rng;
use rayon::prelude::*;

/// The seed paper's coefficients (TuringBot fit to its own data).
pub const SEED_COEFFICIENTS: [f64; 4] = [1.216, 0.331, -0.623, -0.038];

/// (a + b·x)^c + d with x = N·ρ, clamped at 0 (the seed's form goes negative for N·ρ ≳ 570).
pub fn model(coef: &[f64; 4], n_rho: f64) -> f64 {
    let base = (coef[0] + coef[1] * n_rho).max(1e-12);
    (base.powf(coef[2]) + coef[3]).max(0.0)
}

/// Unclamped form, for fitting.
fn raw(coef: &[f64; 4], x: f64) -> f64 {
    (coef[0] + coef[1] * x).max(1e-12).powf(coef[2]) + coef[3]
}

/// Fraction of `rays` parallel rays (uniform over the width, random direction in the cross-section)
/// that miss every fiber, averaged over `bundles` random bundles.
pub fn measure(n: usize, rho: f64, placement: Placement, bundles: u32, rays: u32, seed: u64) -> anyhow::Result<(f64, f64)> {
    let per: Vec<f64> = (0..bundles)
        .into_par_iter()
        .map(|k| -> anyhow::Result<f64> {
            let b = Bundle::generate(n, rho, placement, seed.wrapping_add(k as u64 * 7919))?;
            let mut rng = Rng::for_stream(seed, 1_000_000 + k as u64);
            let r = b.radius;
            let mut miss = 0u32;
            for _ in 0..rays {
                let a = std::f64::consts::TAU * rng.uniform();
                let (d, perp) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
                let off = r * (2.0 * rng.uniform() - 1.0);
                let p = [-d[0] * (r + 1.0) + perp[0] * off, -d[1] * (r + 1.0) + perp[1] * off];
                if b.intersect(p, d, None).is_none() {
                    miss += 1;
                }
            }
            Ok(miss as f64 / rays as f64)
        })
        .collect::<anyhow::Result<_>>()?;
    let mean = per.iter().sum::<f64>() / per.len() as f64;
    let var = per.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (per.len().max(2) - 1) as f64;
    Ok((mean, (var / per.len() as f64).sqrt()))
}

/// Levenberg–Marquardt fit of (a + b·x)^c + d to `(x, y)` points (least squares on y).
pub fn fit(points: &[(f64, f64)], start: [f64; 4]) -> ([f64; 4], f64) {
    let cost = |c: &[f64; 4]| points.iter().map(|&(x, y)| (raw(c, x) - y).powi(2)).sum::<f64>();
    let mut c = start;
    let mut lambda = 1e-3;
    let mut current = cost(&c);
    for _ in 0..500 {
        // Numeric Jacobian.
        let mut jtj = [[0.0; 4]; 4];
        let mut jtr = [0.0; 4];
        for &(x, y) in points {
            let r = raw(&c, x) - y;
            let mut j = [0.0; 4];
            for k in 0..4 {
                let h = 1e-7 * c[k].abs().max(1e-3);
                let mut cp = c;
                cp[k] += h;
                j[k] = (raw(&cp, x) - raw(&c, x)) / h;
            }
            for a in 0..4 {
                jtr[a] += j[a] * r;
                for b in 0..4 {
                    jtj[a][b] += j[a] * j[b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..20 {
            let mut m = jtj;
            for a in 0..4 {
                m[a][a] *= 1.0 + lambda;
            }
            let augmented = (0..4).map(|r| m[r].iter().copied().chain([-jtr[r]]).collect()).collect();
            let Some(step) = solve(augmented) else { lambda *= 10.0; continue };
            let trial: [f64; 4] = std::array::from_fn(|k| c[k] + step[k]);
            let tc = cost(&trial);
            if tc.is_finite() && tc < current {
                c = trial;
                current = tc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (c, (current / points.len().max(1) as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_form_matches_its_published_value_and_clamps() {
        // docs/model.md §2.3: 0.185 at N = 100, ρ = 0.3.
        assert!((model(&SEED_COEFFICIENTS, 30.0) - 0.185).abs() < 0.002);
        assert_eq!(model(&SEED_COEFFICIENTS, 1e4), 0.0);
    }

    #[test]
    fn fit_recovers_known_coefficients() {
        let truth = [1.5, 0.2, -0.8, 0.01];
        let pts: Vec<(f64, f64)> = (0..40).map(|i| 10f64.powf(i as f64 / 10.0)).map(|x| (x, raw(&truth, x))).collect();
        let (c, rms) = fit(&pts, SEED_COEFFICIENTS);
        assert!(rms < 1e-6, "rms {rms}, {c:?}");
    }

    #[test]
    fn direct_transmission_is_bounded_and_decreasing() {
        let (a, _) = measure(1, 0.3, Placement::Uniform, 2, 20_000, 1).unwrap();
        // One fiber of width 2 in a disk of width 2√(1/0.3): miss fraction 1 − √0.3.
        assert!((a - (1.0 - 0.3f64.sqrt())).abs() < 0.01, "{a}");
        let (b, _) = measure(100, 0.3, Placement::Uniform, 4, 20_000, 1).unwrap();
        assert!(b < a && b > 0.0);
    }
}
