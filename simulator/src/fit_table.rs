//! `simulator fit-table`: simulated bundles fitted over a (ρ, θ_i) grid for the (fiber, N) pairs of a
//! request ([`bcsdf::fit_table`]), with the dataset's simulation settings, so that the table holds
//! what the network was trained to reproduce.
//!
//! A node whose bundle cannot be placed (dense ρ for large N, as in the dataset) or whose fit breaks
//! an output rule takes the outputs of the nearest valid ρ node at the same θ_i; such nodes are
//! listed per entry (`borrowed`) and counted in the summary.

use crate::dataset::SampleBudget;
use crate::fit::fit;
use crate::rdm::simulate;
use anyhow::{bail, Result};
use bcsdf::aggregated::domain::check_outputs;
use bcsdf::fit_table::{fiber_to_array, rho_node, theta_node, FitTable, TableEntry};
use bcsdf::aggregated::OUTPUT_COUNT;
use bcsdf::{FiberParams, FurBcsdf};
use rayon::prelude::*;

/// The grid, and how each node is simulated (default: the shipped dataset's budget).
#[derive(Clone, Debug)]
pub struct FitTableSettings {
    pub rho_nodes: usize,
    pub theta_nodes: usize,
    pub budget: SampleBudget,
    pub seed: u64,
}

impl Default for FitTableSettings {
    fn default() -> Self {
        Self { rho_nodes: 6, theta_nodes: 13, budget: SampleBudget::SHIPPED, seed: 1 }
    }
}

type NodeFit = Option<([[f64; OUTPUT_COUNT]; 3], [f64; 3])>;

/// Simulates and fits one node; `None` where the bundle cannot be placed or a fit breaks a rule.
fn fit_node(fiber: &FurBcsdf, n: u32, rho: f64, theta_i: f64, s: &FitTableSettings, stream: u64) -> NodeFit {
    let bundles = s.budget.bundles(n as usize, rho, |r| stream.wrapping_mul(1_000_003).wrapping_add(r)).ok()?;
    let settings = s.budget.rdm_settings(stream);
    let rdm = simulate(fiber, &bundles, theta_i, &settings, |_, _| {});
    let f = fit(fiber, &rdm);
    let mut out = [[0.0; OUTPUT_COUNT]; 3];
    for c in 0..3 {
        let mut o = f.outputs[c];
        // As the dataset keeps them (the network learns u through a logit).
        o.u = o.u.clamp(1e-4, 1.0 - 1e-4);
        out[c] = o.to_array();
        if check_outputs(&out[c]).is_err() || !f.rel_l2[c].is_finite() {
            return None;
        }
    }
    Some((out, f.rel_l2))
}

/// The table for `request`; `on_node` is called after each node (for a progress bar).
pub fn make_table(request: &[(FiberParams, u32)], s: &FitTableSettings, command: &str, on_node: &(dyn Fn() + Sync)) -> Result<FitTable> {
    if !(2..=bcsdf::fit_table::MAX_NODES).contains(&s.rho_nodes) || !(2..=bcsdf::fit_table::MAX_NODES).contains(&s.theta_nodes) {
        bail!("--rho-nodes and --theta-nodes must lie in [2, {}]", bcsdf::fit_table::MAX_NODES);
    }
    let start = std::time::Instant::now();
    let nodes = s.rho_nodes * s.theta_nodes;
    let mut entries = Vec::with_capacity(request.len());
    for (e, &(fiber, n)) in request.iter().enumerate() {
        let model = FurBcsdf::new(fiber);
        let fits: Vec<NodeFit> = (0..nodes)
            .into_par_iter()
            .map(|k| {
                let stream = s.seed ^ ((e * nodes + k) as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
                let r = fit_node(&model, n, rho_node(k / s.theta_nodes, s.rho_nodes), theta_node(k % s.theta_nodes, s.theta_nodes), s, stream);
                on_node();
                r
            })
            .collect();
        let mut borrowed = Vec::new();
        let mut outputs = Vec::with_capacity(nodes);
        let mut fit_error = Vec::with_capacity(nodes);
        for k in 0..nodes {
            let (i, j) = (k / s.theta_nodes, k % s.theta_nodes);
            let nearest = (0..s.rho_nodes).filter(|&i2| fits[i2 * s.theta_nodes + j].is_some()).min_by_key(|&i2| i2.abs_diff(i));
            let Some(i2) = nearest else {
                bail!(
                    "N = {n}: no ρ node at θ_i = {:.3} could be simulated (the bundle cannot be placed or every fit broke a rule)",
                    theta_node(j, s.theta_nodes)
                );
            };
            if i2 != i {
                borrowed.push(k);
            }
            let (o, err) = fits[i2 * s.theta_nodes + j].expect("checked");
            outputs.push(o);
            fit_error.push(err);
        }
        entries.push(TableEntry { fiber: fiber_to_array(&fiber).to_vec(), n, outputs, fit_error, borrowed });
    }
    let generated_at = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    Ok(FitTable { command: command.into(), seed: s.seed, generated_at, generation_seconds: start.elapsed().as_secs_f64(), entries, ..FitTable::empty(s.rho_nodes, s.theta_nodes) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::{Bundle, Placement};

    #[test]
    fn a_small_table_is_valid_deterministic_and_close_to_the_dataset_fits() {
        let fiber = FiberParams::preset("dark").unwrap();
        let budget = SampleBudget { rays: 4096, max_interactions: 20_000, realisations: 2, ..SampleBudget::SHIPPED };
        let s = FitTableSettings { rho_nodes: 2, theta_nodes: 2, budget, seed: 1 };
        let a = make_table(&[(fiber, 8)], &s, "test", &|| {}).unwrap();
        let text = serde_json::to_string(&a).unwrap();
        let back = FitTable::parse(&text, "test").unwrap();
        assert_eq!(back.entries[0].outputs.len(), 4);
        let b = make_table(&[(fiber, 8)], &s, "test", &|| {}).unwrap();
        assert_eq!(a.entries, b.entries, "same seed, same table");
        // Every fit is a fit: its own error is modest at this budget.
        assert!(a.entries[0].fit_error.iter().flatten().all(|&e| e < 0.6), "{:?}", a.entries[0].fit_error);
        // Eight clumped fibers cannot be packed at ρ = 0.6 (the domain's top): both θ_i nodes there
        // hold the ρ = 0.05 fits.
        assert!(Bundle::generate(8, 0.6, Placement::Clumped, 3).is_err());
        assert_eq!(a.entries[0].borrowed, vec![2, 3]);
        assert_eq!(a.entries[0].outputs[2], a.entries[0].outputs[0]);
        assert!(make_table(&[(fiber, 8)], &FitTableSettings { rho_nodes: 1, ..s }, "test", &|| {}).is_err());
    }
}
