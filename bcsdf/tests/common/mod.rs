//! Shared helpers of the BCSDF test suites: sphere quadrature, χ² test, random parameter sets.
#![allow(dead_code)]

use bcsdf::math::{PI, TAU, safe_sqrt};
use bcsdf::params::PARAM_SPECS;
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, Rgb, Vec3};

/// Direction from sin θ and φ in the fiber frame (tangent +x).
pub fn dir(sin_t: f64, phi: f64) -> Vec3 {
    let c = safe_sqrt(1.0 - sin_t * sin_t);
    Vec3::new(sin_t, c * phi.cos(), c * phi.sin())
}

/// Jittered-stratified estimate of ∫ f(w) dω over the sphere on an `nt` × `np` grid uniform in
/// (θ, φ), each sample weighted by its cell's solid angle cos θ dθ dφ. Uniform θ spacing resolves
/// narrow lobes near the poles, where an equal-area grid is coarse.
pub fn sphere_integral<T, F>(nt: usize, np: usize, seed: u64, zero: T, mut f: F) -> T
where
    T: std::ops::Add<Output = T> + std::ops::Mul<f64, Output = T> + Copy,
    F: FnMut(Vec3) -> T,
{
    let mut rng = Rng::new(seed);
    let (dt, dp) = (PI / nt as f64, TAU / np as f64);
    let mut acc = zero;
    for i in 0..nt {
        for j in 0..np {
            let t = -0.5 * PI + (i as f64 + rng.uniform()) * dt;
            let p = -PI + (j as f64 + rng.uniform()) * dp;
            acc = acc + f(dir(t.sin(), p)) * (t.cos() * dt * dp);
        }
    }
    acc
}

/// A random direction, uniform on the sphere.
pub fn random_dir(rng: &mut Rng) -> Vec3 {
    dir(2.0 * rng.uniform() - 1.0, TAU * rng.uniform())
}

/// A random parameter set from the training domain (σ_c,a per channel independently).
pub fn random_params(rng: &mut Rng) -> FiberParams {
    let mut v = [0.0; 10];
    for (x, s) in v.iter_mut().zip(PARAM_SPECS.iter()) {
        *x = s.domain.0 + rng.uniform() * (s.domain.1 - s.domain.0);
    }
    let ca = PARAM_SPECS[5].domain;
    let mut p = FiberParams::from_array(v).unwrap();
    p.sigma_ca = Rgb(std::array::from_fn(|_| ca.0 + rng.uniform() * (ca.1 - ca.0)));
    p
}

/// Regularised upper incomplete gamma Q(a, x) (series / continued fraction).
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let gln = ln_gamma(a);
    if x < a + 1.0 {
        let (mut sum, mut del, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..100_000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        1.0 - sum * (-x + a * x.ln() - gln).exp()
    } else {
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / 1e-300;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..100_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < 1e-300 {
                d = 1e-300;
            }
            c = b + an / c;
            if c.abs() < 1e-300 {
                c = 1e-300;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        (-x + a * x.ln() - gln).exp() * h
    }
}

/// ln Γ(x) for x > 0 (Lanczos).
pub fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 6] = [
        76.180_091_729_471_46,
        -86.505_320_329_416_77,
        24.014_098_240_830_91,
        -1.231_739_572_450_155,
        0.120_865_097_386_617_9e-2,
        -0.539_523_938_495_3e-5,
    ];
    let mut y = x;
    let tmp = x + 5.5;
    let tmp = tmp - (x + 0.5) * tmp.ln();
    let mut ser = 1.000_000_000_190_015;
    for g in G {
        y += 1.0;
        ser += g / y;
    }
    -tmp + (2.506_628_274_631_000_5 * ser / x).ln()
}

/// χ² goodness of fit of `samples` (directions) against `pdf` on an `nt` × `np` grid uniform in
/// (θ, φ), pooling cells whose expected count is under 5. Returns the p-value. Expected counts use
/// an 8 × 4 midpoint rule per cell, fine enough for lobes a quarter of a cell wide.
pub fn chi2_pvalue(samples: &[Vec3], pdf: impl Fn(Vec3) -> f64, nt: usize, np: usize) -> f64 {
    let n = samples.len() as f64;
    let (dt, dp) = (PI / nt as f64, TAU / np as f64);
    let mut observed = vec![0.0; nt * np];
    for w in samples {
        let t = ((w.x.clamp(-1.0, 1.0).asin() + 0.5 * PI) / dt) as usize;
        let p = ((w.z.atan2(w.y) + PI) / dp) as usize;
        observed[t.min(nt - 1) * np + p.min(np - 1)] += 1.0;
    }
    let (st, sp) = (8, 4);
    let mut expected = vec![0.0; nt * np];
    for i in 0..nt {
        for j in 0..np {
            let mut acc = 0.0;
            for a in 0..st {
                let t = -0.5 * PI + (i as f64 + (a as f64 + 0.5) / st as f64) * dt;
                for b in 0..sp {
                    let p = -PI + (j as f64 + (b as f64 + 0.5) / sp as f64) * dp;
                    acc += pdf(dir(t.sin(), p)) * t.cos();
                }
            }
            expected[i * np + j] = acc / (st * sp) as f64 * dt * dp * n;
        }
    }
    let (mut chi2, mut dof, mut pool_o, mut pool_e) = (0.0, 0usize, 0.0, 0.0);
    for (o, e) in observed.iter().zip(expected.iter()) {
        if *e < 5.0 {
            pool_o += o;
            pool_e += e;
        } else {
            chi2 += (o - e) * (o - e) / e;
            dof += 1;
        }
    }
    if pool_e > 0.0 {
        chi2 += (pool_o - pool_e) * (pool_o - pool_e) / pool_e.max(1e-12);
        dof += 1;
    }
    gamma_q((dof as f64 - 1.0) * 0.5, chi2 * 0.5)
}
