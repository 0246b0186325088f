//! The loss of one training pair in RDM space, and its gradient with respect to the 15 decoded
//! outputs: what training the network against the simulated maps minimises, with the physics in
//! one place. The map a set of outputs predicts is the fit's model ([`crate::fit`]),
//! u·F + Σ_x A_x M_x ⊗ N, averaged over the bins of the shard's map grid and kept on its φ ≥ 0
//! half ([`bcsdf::shard::ShardMaps`]); the loss is its relative L2 error squared, weighted by
//! solid angle, against the pair's stored map, which is the error `simulator::fit` reports
//! (`rel_l2`) squared.
//!
//! F does not depend on the outputs, so it is computed once per pair ([`PairLoss::new`], one
//! prepared fur BCSDF and SUB_F² evaluations per bin). The gradient is exact for u and the three
//! amplitudes (the map is linear in them) and a central difference for the ten shape outputs
//! (centres, widths, spline values), whose lobes are re-averaged per row or per column only.
//! A trainer uses it as the upstream gradient of the network's decoded outputs.

use crate::fit::{SubGrid, single_fiber_map};
use bcsdf::aggregated::{AggregatedOutputs, OUTPUT_COUNT};
use bcsdf::FurBcsdf;
use ndarray::Array1;
use std::sync::Arc;

/// Relative step of the central differences (absolute for centres, relative to the value for
/// widths and spline values).
const STEP: f64 = 1e-5;

/// What every pair on one map grid shares: its size, the bins' solid angles and the sub-samples
/// of the extended lobes on the stored half.
#[derive(Clone, Debug)]
pub struct HalfGrid {
    n_theta: usize,
    n_phi: usize,
    /// Stored columns (the φ ≥ 0 half).
    half: usize,
    /// Solid angle of a bin, per θ row.
    row_weight: Vec<f64>,
    sub: SubGrid,
}

impl HalfGrid {
    /// The φ ≥ 0 half of an `n_theta` × `n_phi` grid (`n_phi` even).
    pub fn new(n_theta: usize, n_phi: usize) -> Arc<Self> {
        let half = n_phi / 2;
        let full = SubGrid::new(n_theta, n_phi);
        let sub = SubGrid { theta: full.theta, phi: full.phi[half..].to_vec() };
        let row_weight = (0..n_theta).map(|it| crate::rdm::bin_solid_angle(n_theta, n_phi, it)).collect();
        Arc::new(Self { n_theta, n_phi, half, row_weight, sub })
    }

    /// Bins of a stored half map.
    pub fn bins(&self) -> usize {
        self.n_theta * self.half
    }

    fn weight(&self, b: usize) -> f64 {
        self.row_weight[b / self.half]
    }
}

/// One pair's target map and the part of its predicted map that does not depend on the outputs
/// (f32, as the shards store maps: ≈ 2.6 KB per pair on the 18 × 36 grid).
#[derive(Clone, Debug)]
pub struct PairLoss {
    grid: Arc<HalfGrid>,
    /// The single fiber's bin averages for the pair's channel, row-major [θ][half].
    fiber: Vec<f32>,
    target: Vec<f32>,
    /// Σ weight · target², the loss's normalisation.
    norm2: f64,
}

impl PairLoss {
    /// The loss of a pair: `fiber` is its fiber (the pair's channel is `channel`), `theta_i` its
    /// incidence, `target` its stored half map on `grid`.
    pub fn new(fiber: &FurBcsdf, channel: usize, theta_i: f64, grid: &Arc<HalfGrid>, target: &[f32]) -> Self {
        let (n_theta, n_phi, half) = (grid.n_theta, grid.n_phi, grid.half);
        assert_eq!(target.len(), grid.bins(), "a half map of {n_theta} × {half} bins");
        let f = single_fiber_map(fiber, theta_i, n_theta, n_phi);
        let fiber_half = (0..n_theta).flat_map(|it| (half..n_phi).map(move |ip| (it, ip))).map(|(it, ip)| f[[channel, it, ip]] as f32).collect();
        let norm2 = target.iter().enumerate().map(|(b, &t)| grid.weight(b) * (t as f64).powi(2)).sum::<f64>();
        Self { grid: grid.clone(), fiber: fiber_half, target: target.to_vec(), norm2 }
    }

    /// The half map the outputs predict (row-major [θ][half]).
    pub fn predicted(&self, o: &AggregatedOutputs) -> Vec<f64> {
        let rows: [Array1<f64>; 3] = [(o.theta_t, o.beta_t), (o.theta_m, o.beta_m), (o.theta_b, o.beta_b)].map(|(t, b)| self.grid.sub.rows(t, b));
        self.predict_from(o.u, [o.a_t, o.a_m, o.a_b], &rows, &self.grid.sub.columns(o.y))
    }

    /// Relative L2 error squared of the predicted map (0 for a map of no energy predicted as none).
    pub fn loss(&self, o: &AggregatedOutputs) -> f64 {
        self.loss_of(&self.predicted(o))
    }

    fn loss_of(&self, pred: &[f64]) -> f64 {
        let e: f64 = pred.iter().zip(&self.target).enumerate().map(|(b, (p, &t))| self.grid.weight(b) * (p - t as f64).powi(2)).sum();
        e / self.norm2.max(1e-300)
    }

    /// The loss and its gradient with respect to the decoded outputs, in
    /// [`AggregatedOutputs::to_array`] order.
    pub fn gradient(&self, o: &AggregatedOutputs) -> (f64, [f64; OUTPUT_COUNT]) {
        let th = [o.theta_t, o.theta_m, o.theta_b];
        let be = [o.beta_t, o.beta_m, o.beta_b];
        let a = [o.a_t, o.a_m, o.a_b];
        let sub = &self.grid.sub;
        let half = self.grid.half;
        let rows: [Array1<f64>; 3] = std::array::from_fn(|x| sub.rows(th[x], be[x]));
        let cols = sub.columns(o.y);
        let pred = self.predict_from(o.u, a, &rows, &cols);
        let loss = self.loss_of(&pred);
        // d loss / d pred per bin.
        let scale = 2.0 / self.norm2.max(1e-300);
        let r: Vec<f64> = pred.iter().zip(&self.target).enumerate().map(|(b, (p, &t))| scale * self.grid.weight(b) * (p - t as f64)).collect();
        let dot = |v: &dyn Fn(usize, usize) -> f64| -> f64 { r.iter().enumerate().map(|(b, rb)| rb * v(b / half, b % half)).sum() };
        let mut grad = [0.0; OUTPUT_COUNT];
        grad[0] = r.iter().zip(&self.fiber).map(|(rb, &f)| rb * f as f64).sum();
        for x in 0..3 {
            grad[7 + x] = dot(&|it, ip| rows[x][it] * cols[ip]);
            // Centre and width move lobe x's rows only.
            let h = STEP;
            let dr_theta = (sub.rows(th[x] + h, be[x]) - sub.rows(th[x] - h, be[x])) / (2.0 * h);
            grad[1 + x] = a[x] * dot(&|it, ip| dr_theta[it] * cols[ip]);
            let h = STEP * be[x].abs().max(1e-3);
            let dr_beta = (sub.rows(th[x], be[x] + h) - sub.rows(th[x], be[x] - h)) / (2.0 * h);
            grad[4 + x] = a[x] * dot(&|it, ip| dr_beta[it] * cols[ip]);
        }
        // Spline values move the shared columns of all three lobes.
        for k in 0..5 {
            let h = STEP * o.y[k].abs().max(1e-3);
            let (mut up, mut down) = (o.y, o.y);
            up[k] += h;
            down[k] -= h;
            let dc = (sub.columns(up) - sub.columns(down)) / (2.0 * h);
            grad[10 + k] = dot(&|it, ip| (0..3).map(|x| a[x] * rows[x][it]).sum::<f64>() * dc[ip]);
        }
        (loss, grad)
    }

    fn predict_from(&self, u: f64, a: [f64; 3], rows: &[Array1<f64>; 3], cols: &Array1<f64>) -> Vec<f64> {
        let half = self.grid.half;
        (0..self.grid.bins())
            .map(|b| {
                let (it, ip) = (b / half, b % half);
                u * self.fiber[b] as f64 + (0..3).map(|x| a[x] * rows[x][it] * cols[ip]).sum::<f64>()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::FiberParams;
    use bcsdf::shard::ShardMaps;

    fn outputs() -> AggregatedOutputs {
        AggregatedOutputs {
            u: 0.4,
            theta_t: 0.6,
            theta_m: 0.05,
            theta_b: -0.7,
            beta_t: 0.2,
            beta_m: 0.4,
            beta_b: 0.25,
            a_t: 0.05,
            a_m: 0.12,
            a_b: 0.03,
            y: [1.3, 1.1, 0.9, 0.8, 0.9],
        }
    }

    fn fiber() -> FurBcsdf {
        FurBcsdf::new(FiberParams::preset("red-fox").unwrap())
    }

    /// A target made from `o` itself through the fit's own full map and the shard's halving.
    fn target_of(o: &AggregatedOutputs, theta_i: f64) -> Vec<f32> {
        let (nt, np) = (18, 36);
        let f = single_fiber_map(&fiber(), theta_i, nt, np);
        let g = SubGrid::new(nt, np).shapes([o.theta_t, o.theta_m, o.theta_b], [o.beta_t, o.beta_m, o.beta_b], o.y);
        let full: Vec<f64> = (0..nt * np)
            .map(|b| {
                let (it, ip) = (b / np, b % np);
                o.u * f[[1, it, ip]] + o.a_t * g[[0, it, ip]] + o.a_m * g[[1, it, ip]] + o.a_b * g[[2, it, ip]]
            })
            .collect();
        ShardMaps::half_of(nt, np, &full)
    }

    #[test]
    fn the_outputs_that_made_a_map_predict_it_up_to_f16() {
        let o = outputs();
        let l = PairLoss::new(&fiber(), 1, 0.3, &HalfGrid::new(18, 36), &target_of(&o, 0.3));
        // f16 rounds each bin by ≤ 2⁻¹¹ relative: the loss (an L2² error) is ≤ 2⁻²².
        assert!(l.loss(&o) < 3e-7, "{}", l.loss(&o));
        let mut off = o;
        off.u *= 1.1;
        assert!(l.loss(&off) > 1e-4, "{}", l.loss(&off));
    }

    #[test]
    fn the_gradient_matches_finite_differences_of_the_loss() {
        let truth = outputs();
        let l = PairLoss::new(&fiber(), 1, -0.5, &HalfGrid::new(18, 36), &target_of(&truth, -0.5));
        // Away from the minimum, so every component is well above rounding.
        let mut o = truth.to_array();
        for (k, v) in o.iter_mut().enumerate() {
            *v *= 1.0 + 0.07 * ((k % 3) as f64 - 1.0) + 0.03;
        }
        let o = AggregatedOutputs::from_array(o);
        let (loss, grad) = l.gradient(&o);
        assert!((loss - l.loss(&o)).abs() <= 1e-12 * loss.max(1e-12));
        for k in 0..OUTPUT_COUNT {
            let h = 1e-6 * o.to_array()[k].abs().max(1e-2);
            let (mut up, mut down) = (o.to_array(), o.to_array());
            up[k] += h;
            down[k] -= h;
            let fd = (l.loss(&AggregatedOutputs::from_array(up)) - l.loss(&AggregatedOutputs::from_array(down))) / (2.0 * h);
            let tol = 1e-4 * (fd.abs() + grad.iter().map(|g| g.abs()).fold(0.0, f64::max) * 1e-3);
            assert!((grad[k] - fd).abs() <= tol, "output {k}: gradient {} vs finite difference {fd}", grad[k]);
        }
    }

    #[test]
    fn edges_give_finite_losses() {
        let o = outputs();
        let l = PairLoss::new(&fiber(), 0, std::f64::consts::FRAC_PI_2, &HalfGrid::new(18, 36), &target_of(&o, std::f64::consts::FRAC_PI_2));
        let (loss, grad) = l.gradient(&o);
        assert!(loss.is_finite() && grad.iter().all(|g| g.is_finite()));
        // An empty target: the loss is the predicted energy over nothing, finite.
        let empty = PairLoss::new(&fiber(), 0, 0.0, &HalfGrid::new(18, 36), &vec![0.0; 18 * 18]);
        let (loss, grad) = empty.gradient(&o);
        assert!(loss.is_finite() && grad.iter().all(|g| g.is_finite()));
    }
}
