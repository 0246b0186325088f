//! Fitting the aggregated model's 15 outputs to one simulated RDM, per colour channel.
//!
//! Model per bin: u·F(bin) + Σ_x A_x·G_x(bin) with F the single fiber's BCSDF and G_x the extended
//! lobe shapes, all integrated over the bin (16 and 4 sub-samples) so the sharp R lobe is compared
//! as energy per bin, not as a point value. The four amplitudes (u, A_t, A_m, A_b) enter linearly:
//! for given shapes they are the non-negative least-squares solution (variable projection), so
//! Levenberg–Marquardt only searches the ten shape parameters. The residual is weighted by each
//! bin's solid angle (an L2 error over the sphere), after averaging the map with its mirror image
//! in φ (the expected map is symmetric; the average halves the variance).
//!
//! Invariant: one answer per map (the network learns the fits as functions of the inputs): lobe
//! roles are ordered (θ_b ≤ θ_m ≤ θ_t), unused parameters take canonical values (a small
//! Tikhonov term, weight [`REG`]), the spline is reported normalised to mean 1, and every
//! parameter is a smooth bounded map of an unbounded one, never a clamp. The reasons:
//! `docs/bundle-simulation.md`, "Identifiability".

use crate::rdm::Rdm;
use bcsdf::aggregated::AggregatedOutputs;
use bcsdf::longitudinal::Longitudinal;
use bcsdf::math::{FRAC_PI_2, Vec3};
use bcsdf::spline::AzimuthalSpline;
use crate::linalg::solve;
use bcsdf::FurBcsdf;
use ndarray::{Array1, Array2, Array3, Axis, Zip};

/// Sub-samples per bin and axis of the single fiber's and the extended lobes' bin averages.
pub const SUB_F: usize = 4;
pub const SUB_G: usize = 4;
const NP: usize = 10;

/// Result of fitting one RDM.
#[derive(Clone, Debug)]
pub struct Fit {
    pub outputs: [AggregatedOutputs; 3],
    /// Relative L2 error over the whole map, per channel.
    pub rel_l2: [f64; 3],
    /// Relative L2 error per region (back |φ| < π/2, front, poles |θ| > 60°), channel mean.
    pub regions: [(String, f64); 3],
    /// The fitted model's map, [channel, θ, φ] like [`Rdm::data`].
    pub model: Array3<f64>,
}

fn world_dir(theta: f64, phi: f64) -> Vec3 {
    Vec3::new(theta.cos() * phi.cos(), theta.cos() * phi.sin(), theta.sin())
}
/// Bundle frame (axis z) → fiber frame (tangent +x), as in the random walk.
fn to_local(d: Vec3) -> Vec3 {
    Vec3::new(d.z, d.x, d.y)
}

fn sub_points(n_theta: usize, n_phi: usize, it: usize, ip: usize, k: usize) -> impl Iterator<Item = (f64, f64)> {
    let dt = std::f64::consts::PI / n_theta as f64;
    let dp = std::f64::consts::TAU / n_phi as f64;
    (0..k * k).map(move |s| {
        let (a, b) = (s / k, s % k);
        (-FRAC_PI_2 + (it as f64 + (a as f64 + 0.5) / k as f64) * dt, -std::f64::consts::PI + (ip as f64 + (b as f64 + 0.5) / k as f64) * dp)
    })
}

/// The fit of one (φ-symmetrised) map. Every array here is in standard layout, [θ, φ] per map, so
/// the least-squares sums can run over flat slices in the bins' row-major order.
struct Problem<'a> {
    rdm: &'a Rdm,
    /// √(solid angle) per bin, [θ, φ].
    w: Array2<f64>,
    /// Bin-averaged single-fiber eval, [channel, θ, φ].
    f: Array3<f64>,
    /// Sub-sample positions for the extended shapes.
    sub: SubGrid,
}

/// Weight of the Tikhonov term on the shape parameters, relative to the map's squared norm.
pub const REG: f64 = 1e-5;
/// Width ranges of the extended lobes (t, m, b).
const BETA_RANGE: [(f64, f64); 3] = [(0.03, 1.0), (0.03, 1.5), (0.03, 1.0)];
/// Largest |ln(y_k / y_4)|.
const LOG_Y_RANGE: f64 = 4.0;

fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Shape parameters (unbounded) → (θ_t, θ_m, θ_b), (β_t, β_m, β_b), y (mean 1).
fn decode(p: &[f64; NP]) -> ([f64; 3], [f64; 3], [f64; 5]) {
    let q = std::f64::consts::FRAC_PI_4;
    let theta_m = q * p[1].tanh();
    let t_lo = theta_m.max(0.0);
    let b_hi = theta_m.min(0.0);
    let theta_t = t_lo + (FRAC_PI_2 - t_lo) * logistic(p[0]);
    let theta_b = b_hi - (FRAC_PI_2 + b_hi) * logistic(p[2]);
    let be: [f64; 3] = std::array::from_fn(|x| {
        let (lo, hi) = BETA_RANGE[x];
        lo + (hi - lo) * logistic(p[3 + x])
    });
    let mut y = [(LOG_Y_RANGE * p[6].tanh()).exp(), (LOG_Y_RANGE * p[7].tanh()).exp(), (LOG_Y_RANGE * p[8].tanh()).exp(), (LOG_Y_RANGE * p[9].tanh()).exp(), 1.0];
    let mean = y.iter().sum::<f64>() / 5.0;
    y.iter_mut().for_each(|v| *v /= mean);
    ([theta_t, theta_m, theta_b], be, y)
}

/// Map `k` of a standard-layout [k, θ, φ] stack, its bins in row-major order.
fn flat_map(a: &Array3<f64>, k: usize) -> &[f64] {
    a.index_axis(Axis(0), k).to_slice().expect("fit maps are in standard layout")
}

/// Sub-sample positions of the extended lobes' bin averages: (sin θ, cos θ) per θ row and φ per φ
/// column of an `n_theta` × `n_phi` map.
#[derive(Clone, Debug)]
pub struct SubGrid {
    pub theta: Vec<[(f64, f64); SUB_G]>,
    pub phi: Vec<[f64; SUB_G]>,
}

impl SubGrid {
    pub fn new(n_theta: usize, n_phi: usize) -> Self {
        let dt = std::f64::consts::PI / n_theta as f64;
        let dp = std::f64::consts::TAU / n_phi as f64;
        let theta = (0..n_theta)
            .map(|it| {
                std::array::from_fn(|a| {
                    let t = -FRAC_PI_2 + (it as f64 + (a as f64 + 0.5) / SUB_G as f64) * dt;
                    (t.sin(), t.cos())
                })
            })
            .collect();
        let phi = (0..n_phi)
            .map(|ip| std::array::from_fn(|b| -std::f64::consts::PI + (ip as f64 + (b as f64 + 0.5) / SUB_G as f64) * dp))
            .collect();
        Self { theta, phi }
    }

    /// Bin averages of the spline N(φ) with control values `y`, per column.
    pub fn columns(&self, y: [f64; 5]) -> Array1<f64> {
        let spline = AzimuthalSpline::new(y);
        self.phi.iter().map(|ps| ps.iter().map(|&phi| spline.eval(phi)).sum::<f64>() / ps.len() as f64).collect()
    }

    /// Bin averages of the longitudinal lobe M(θ) centred at `theta` of width `beta`, per row.
    pub fn rows(&self, theta: f64, beta: f64) -> Array1<f64> {
        let m = Longitudinal::new(theta.sin(), beta);
        self.theta.iter().map(|ts| ts.iter().map(|&(s, c)| m.eval(s, c)).sum::<f64>() / ts.len() as f64).collect()
    }

    /// The extended lobe shapes (t, m, b) bin-averaged, [lobe, θ, φ]. The lobes are products
    /// M(θ)·N(φ), so their bin averages factor into a row average of M and a column average of N:
    /// O(rows + columns) evaluations per shape.
    pub fn shapes(&self, theta: [f64; 3], beta: [f64; 3], y: [f64; 5]) -> Array3<f64> {
        let cols = self.columns(y);
        let mut g = Array3::zeros((3, self.theta.len(), cols.len()));
        for (x, gx) in g.outer_iter_mut().enumerate() {
            let rows = self.rows(theta[x], beta[x]);
            Zip::from(gx)
                .and_broadcast(rows.view().insert_axis(Axis(1)))
                .and_broadcast(cols.view().insert_axis(Axis(0)))
                .for_each(|g, &r, &c| *g = r * c);
        }
        g
    }
}

/// The single fiber's eval averaged over each bin (SUB_F² sub-samples) of an `n_theta` × `n_phi`
/// map for light from θ_i, [channel, θ, φ]: the F of the aggregated model's u·F.
pub fn single_fiber_map(fiber: &FurBcsdf, theta_i: f64, n_theta: usize, n_phi: usize) -> Array3<f64> {
    let w_src = Vec3::new(theta_i.cos(), 0.0, theta_i.sin());
    let frame = fiber.prepare(to_local(w_src));
    bin_averages(n_theta, n_phi, |wi| frame.eval(wi))
}

/// `eval` (of a direction in the fiber frame) averaged over each bin of an `n_theta` × `n_phi`
/// map with SUB_F² sub-samples, [channel, θ, φ].
fn bin_averages(n_theta: usize, n_phi: usize, eval: impl Fn(Vec3) -> bcsdf::Rgb) -> Array3<f64> {
    let mut f = Array3::zeros((3, n_theta, n_phi));
    for it in 0..n_theta {
        for ip in 0..n_phi {
            let mut acc = bcsdf::Rgb::ZERO;
            for (t, p) in sub_points(n_theta, n_phi, it, ip, SUB_F) {
                acc += eval(to_local(world_dir(t, p)));
            }
            for c in 0..3 {
                f[[c, it, ip]] = acc.0[c] / (SUB_F * SUB_F) as f64;
            }
        }
    }
    f
}

impl Problem<'_> {
    /// The extended lobe shapes (t, m, b) bin-averaged, [lobe, θ, φ].
    fn shapes(&self, p: &[f64; NP]) -> Array3<f64> {
        let (th, be, y) = decode(p);
        self.sub.shapes(th, be, y)
    }

    /// Weighted NNLS for (u, A_t, A_m, A_b) by enumerating active sets; returns amplitudes and cost.
    fn amplitudes(&self, ch: usize, g: &Array3<f64>) -> ([f64; 4], f64) {
        let cols: [&[f64]; 4] = [flat_map(&self.f, ch), flat_map(g, 0), flat_map(g, 1), flat_map(g, 2)];
        let target = flat_map(&self.rdm.data, ch);
        let w = self.w.as_slice().expect("fit maps are in standard layout");
        let n = target.len();
        let mut ata = [[0.0; 4]; 4];
        let mut atb = [0.0; 4];
        let mut btb = 0.0;
        for b in 0..n {
            let w2 = w[b] * w[b];
            for i in 0..4 {
                atb[i] += w2 * cols[i][b] * target[b];
                for j in 0..4 {
                    ata[i][j] += w2 * cols[i][b] * cols[j][b];
                }
            }
            btb += w2 * target[b] * target[b];
        }
        let mut best = ([0.0; 4], btb);
        for mask in 1u32..16 {
            let idx: Vec<usize> = (0..4).filter(|i| mask & (1 << i) != 0).collect();
            let k = idx.len();
            let mut m = vec![vec![0.0; k + 1]; k];
            for (r, &i) in idx.iter().enumerate() {
                for (c, &j) in idx.iter().enumerate() {
                    m[r][c] = ata[i][j] + if r == c { 1e-12 * ata[i][i].max(1e-300) } else { 0.0 };
                }
                m[r][k] = atb[i];
            }
            let Some(x) = solve(m) else { continue };
            if x.iter().any(|&v| v < 0.0 || !v.is_finite()) {
                continue;
            }
            let mut a = [0.0; 4];
            for (r, &i) in idx.iter().enumerate() {
                a[i] = x[r];
            }
            if a[0] > 1.0 {
                continue;
            }
            // cost = |b|² − 2 aᵀAᵀb + aᵀAᵀA a
            let mut cost = btb;
            for i in 0..4 {
                cost -= 2.0 * a[i] * atb[i];
                for j in 0..4 {
                    cost += a[i] * ata[i][j] * a[j];
                }
            }
            if cost < best.1 {
                best = (a, cost.max(0.0));
            }
        }
        best
    }

    /// Squared weighted norm of channel `ch`'s map.
    fn norm2(&self, ch: usize) -> f64 {
        self.rdm.data.index_axis(Axis(0), ch).iter().zip(&self.w).map(|(d, w)| (d * w).powi(2)).sum()
    }

    /// Misfit plus the Tikhonov term that decides the directions the map leaves free.
    fn cost(&self, ch: usize, p: &[f64; NP], norm2: f64) -> f64 {
        self.amplitudes(ch, &self.shapes(p)).1 + REG * norm2 * p.iter().map(|v| v * v).sum::<f64>()
    }
}

/// Minimises `cost` over p by damped Gauss–Newton on its numeric gradient/Hessian
/// (a Levenberg–Marquardt step on the scalar cost).
fn minimise(cost: impl Fn(&[f64; NP]) -> f64, start: [f64; NP], iterations: usize) -> ([f64; NP], f64) {
    let mut p = start;
    let mut c = cost(&p);
    let mut lambda = 1e-2;
    let h = 1e-4;
    for _ in 0..iterations {
        let mut grad = [0.0; NP];
        let mut hess = [[0.0; NP]; NP];
        let mut cp = [0.0; NP];
        for i in 0..NP {
            let mut q = p;
            q[i] += h;
            cp[i] = cost(&q);
            let mut r = p;
            r[i] -= h;
            let cm = cost(&r);
            grad[i] = (cp[i] - cm) / (2.0 * h);
            hess[i][i] = ((cp[i] - 2.0 * c + cm) / (h * h)).max(1e-12);
        }
        for i in 0..NP {
            for j in i + 1..NP {
                let mut q = p;
                q[i] += h;
                q[j] += h;
                let v = (cost(&q) - cp[i] - cp[j] + c) / (h * h);
                hess[i][j] = v;
                hess[j][i] = v;
            }
        }
        let mut improved = false;
        for _ in 0..12 {
            let mut m = vec![vec![0.0; NP + 1]; NP];
            for i in 0..NP {
                for j in 0..NP {
                    m[i][j] = hess[i][j] + if i == j { lambda * hess[i][i].abs().max(1e-9) } else { 0.0 };
                }
                m[i][NP] = -grad[i];
            }
            if let Some(step) = solve(m) {
                let trial: [f64; NP] = std::array::from_fn(|i| p[i] + step[i].clamp(-2.0, 2.0));
                let tc = cost(&trial);
                if tc.is_finite() && tc < c {
                    let gain = (c - tc) / c.max(1e-300);
                    p = trial;
                    c = tc;
                    lambda = (lambda * 0.3).max(1e-9);
                    improved = true;
                    if gain < 1e-7 {
                        return (p, c);
                    }
                    break;
                }
            }
            lambda *= 8.0;
        }
        if !improved {
            break;
        }
    }
    (p, c)
}

/// Fits the aggregated model of `fiber` bundles to `rdm` (per channel). The map is first
/// symmetrised in φ ([`Rdm::symmetrised`]: the model is symmetric, and the average halves the
/// noise), and the errors and the model map refer to that symmetrised map.
pub fn fit(fiber: &FurBcsdf, rdm: &Rdm) -> Fit {
    // Standard layout whatever the input's (see `Problem`).
    let symmetric = rdm.symmetrised();
    let rdm = &symmetric;
    let (nt, np) = (rdm.n_theta(), rdm.n_phi());
    let f = single_fiber_map(fiber, rdm.theta_i, nt, np);
    let w = Array2::from_shape_fn((nt, np), |(it, _)| rdm.bin_solid_angle(it).sqrt());
    let prob = Problem { rdm, w, f, sub: SubGrid::new(nt, np) };
    // The canonical point (every parameter mid-range) and one with narrow t/b lobes near the poles,
    // a wide middle lobe and a spline falling towards the front.
    let starts = [[0.0; NP], [1.5, 0.0, 1.5, -1.0, 1.0, -1.0, -1.0, -0.6, -0.3, -0.1]];
    let mut outputs = [AggregatedOutputs::from_array([0.0; 15]); 3];
    let mut model = Array3::zeros((3, nt, np));
    let mut rel_l2 = [0.0; 3];
    for ch in 0..3 {
        let norm2 = prob.norm2(ch);
        let (p, _) = starts
            .iter()
            .map(|s| minimise(|p| prob.cost(ch, p, norm2), *s, 40))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("two starts");
        let g = prob.shapes(&p);
        let (a, cost) = prob.amplitudes(ch, &g);
        let (mut th, mut be, mut y) = decode(&p);
        // Lobes the map does not use get the canonical shape (they contribute nothing, and the
        // canonical values keep θ_b ≤ θ_m ≤ θ_t).
        let (th0, be0, y0) = decode(&[0.0; NP]);
        for x in 0..3 {
            if a[1 + x] == 0.0 {
                th[x] = th0[x];
                be[x] = be0[x];
            }
        }
        if a[1..].iter().all(|&v| v == 0.0) {
            y = y0;
        }
        outputs[ch] = AggregatedOutputs {
            u: a[0],
            theta_t: th[0],
            theta_m: th[1],
            theta_b: th[2],
            beta_t: be[0],
            beta_m: be[1],
            beta_b: be[2],
            a_t: a[1],
            a_m: a[2],
            a_b: a[3],
            y,
        };
        Zip::from(model.index_axis_mut(Axis(0), ch))
            .and(prob.f.index_axis(Axis(0), ch))
            .and(g.index_axis(Axis(0), 0))
            .and(g.index_axis(Axis(0), 1))
            .and(g.index_axis(Axis(0), 2))
            .for_each(|m, &f, &g0, &g1, &g2| *m = a[0] * f + a[1] * g0 + a[2] * g1 + a[3] * g2);
        rel_l2[ch] = (cost / norm2.max(1e-300)).sqrt();
    }
    // Regions, channel mean.
    let region = |sel: &dyn Fn(f64, f64) -> bool| -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for it in 0..nt {
            for ip in 0..np {
                let (t, p) = rdm.bin_centre(it, ip);
                if !sel(t, p) {
                    continue;
                }
                let w2 = prob.w[[it, ip]] * prob.w[[it, ip]];
                for c in 0..3 {
                    num += w2 * (model[[c, it, ip]] - rdm.data[[c, it, ip]]).powi(2);
                    den += w2 * rdm.data[[c, it, ip]].powi(2);
                }
            }
        }
        (num / den.max(1e-300)).sqrt()
    };
    let regions = [
        ("back (|φ| < π/2)".to_string(), region(&|_, p| p.abs() < FRAC_PI_2)),
        ("front (|φ| ≥ π/2)".to_string(), region(&|_, p| p.abs() >= FRAC_PI_2)),
        ("poles (|θ| > 60°)".to_string(), region(&|t, _| t.abs() > 60f64.to_radians())),
    ];
    Fit { outputs, rel_l2, regions, model }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::{Bundle, Placement};
    use crate::rdm::{RdmSettings, simulate};
    use bcsdf::{AggregatedBcsdf, FiberParams};

    #[test]
    fn fit_recovers_a_synthetic_map_exactly() {
        // A map made by the aggregated model itself must be fitted almost perfectly.
        let fiber = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
        let truth = AggregatedOutputs {
            u: 0.5, theta_t: 1.2, theta_m: 0.05, theta_b: -1.25, beta_t: 0.3, beta_m: 0.7, beta_b: 0.25,
            a_t: 0.08, a_m: 0.15, a_b: 0.06, y: [0.3, 0.4, 0.6, 0.8, 1.0],
        };
        let agg = AggregatedBcsdf::new(fiber.clone(), 0.3, 100.0, 0.0);
        let theta_i: f64 = 0.3;
        let w_src = Vec3::new(theta_i.cos(), 0.0, theta_i.sin());
        let frame = agg.prepare(to_local(w_src), &[truth; 3]);
        let (nt, np) = (24, 48);
        let rdm = Rdm { rays: 1, data: bin_averages(nt, np, |wi| frame.eval(wi)), ..Rdm::zeros(nt, np, theta_i) };
        let fit = fit(&fiber, &rdm);
        assert!(fit.rel_l2.iter().all(|&e| e < 0.05), "{:?}", fit.rel_l2);
    }

    #[test]
    fn fit_of_a_simulated_bundle_is_finite_and_bounded() {
        let fiber = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
        let b: Vec<Bundle> = (0..4).map(|k| Bundle::generate(30, 0.3, Placement::Uniform, k).unwrap()).collect();
        let s = RdmSettings { n_theta: 18, n_phi: 36, max_rays: 40_000, batch: 40_000, noise_target: 0.0, ..Default::default() };
        let rdm = simulate(&fiber, &b, 0.0, &s, |_, _| {});
        let fit = fit(&fiber, &rdm);
        for o in &fit.outputs {
            assert!(o.to_array().iter().all(|v| v.is_finite()));
            assert!(o.u >= 0.0 && o.u <= 1.0 && o.a_t >= 0.0 && o.a_m >= 0.0 && o.a_b >= 0.0);
        }
        assert!(fit.rel_l2.iter().all(|&e| e.is_finite() && e < 1.0), "{:?}", fit.rel_l2);
    }
}
