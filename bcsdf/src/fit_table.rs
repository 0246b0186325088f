//! Fit tables: the aggregated model's 15 outputs per colour channel *fitted to simulated bundles*
//! (no network) over a grid of (ρ, θ_i), for given fibers and bundle sizes N. The renderer's
//! `--inference table:FILE` shades aggregated hits from one, so that a render with it and a render
//! with the network differ only by the network's error: the oracle that separates the network's
//! share of the bias from the aggregated model's and the geometry's.
//!
//! Two JSON files (`docs/formats.md`): a **request** (`furlod-fit-table-request`: the (fiber, N)
//! pairs a scene needs, which the renderer writes when a table lacks them) and the **table**
//! (`furlod-fit-table`, which `simulator fit-table` makes from a request). Both sides place the
//! nodes with [`rho_node`] and [`theta_node`]: ρ log-spaced over the network's ρ domain, θ_i
//! uniform over [−π/2, π/2] — the layout of the renderer's `cached` tables, with fewer nodes.
//!
//! Invariant: [`FitTable::parse`] refuses, with a message naming the entry and value, a table whose
//! format, version, grid, fibers or outputs are not valid, so every value a renderer interpolates
//! is a valid output (a convex combination of valid outputs stays valid).

use crate::aggregated::domain::check_outputs;
use crate::aggregated::{AggregatedOutputs, OUTPUT_COUNT, OUTPUT_NAMES, RHO_DOMAIN, THETA_I_DOMAIN};
use crate::math::Rgb;
use crate::params::FiberParams;
use serde::{Deserialize, Serialize};

/// `format` of a table and of a request.
pub const TABLE_FORMAT: &str = "furlod-fit-table";
pub const REQUEST_FORMAT: &str = "furlod-fit-table-request";
/// `version` of both.
pub const VERSION: u32 = 1;
/// Most nodes per axis a table may have (a fit per node and bundle: hundreds already take minutes).
pub const MAX_NODES: usize = 256;

/// The 12 numbers of a fiber in a table or request, in this order: κ, η, α, β_m, β_n,
/// σ_c,a (R, G, B), σ_m,a, σ_m,s, g, layers.
pub fn fiber_to_array(f: &FiberParams) -> [f64; 12] {
    [f.kappa, f.eta, f.alpha, f.beta_m, f.beta_n, f.sigma_ca.0[0], f.sigma_ca.0[1], f.sigma_ca.0[2], f.sigma_ma, f.sigma_ms, f.g, f.layers]
}

/// Inverse of [`fiber_to_array`], validated.
pub fn fiber_from_array(a: &[f64]) -> Result<FiberParams, String> {
    if a.len() != 12 {
        return Err(format!("a fiber is 12 numbers (κ, η, α, β_m, β_n, σ_c,a R G B, σ_m,a, σ_m,s, g, layers), found {}", a.len()));
    }
    FiberParams::new(a[0], a[1], a[2], a[3], a[4], Rgb::new(a[5], a[6], a[7]), a[8], a[9], a[10], a[11]).map_err(|e| e.to_string())
}

/// ρ of node `i` of `count` (log-spaced over the network's ρ domain).
pub fn rho_node(i: usize, count: usize) -> f64 {
    let (a, b) = (RHO_DOMAIN.0.ln(), RHO_DOMAIN.1.ln());
    (a + (b - a) * i as f64 / (count.max(2) - 1) as f64).exp()
}

/// θ_i of node `j` of `count` (uniform over [−π/2, π/2]).
pub fn theta_node(j: usize, count: usize) -> f64 {
    let (a, b) = THETA_I_DOMAIN;
    a + (b - a) * j as f64 / (count.max(2) - 1) as f64
}

/// One (fiber, N) pair of a request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RequestEntry {
    pub fiber: Vec<f64>,
    pub n: u32,
}

/// The (fiber, N) pairs a scene needs fits for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitRequest {
    pub format: String,
    pub version: u32,
    pub entries: Vec<RequestEntry>,
}

impl FitRequest {
    /// A request for `pairs` (duplicates removed, order kept).
    pub fn new(pairs: impl IntoIterator<Item = (FiberParams, u32)>) -> Self {
        let mut entries: Vec<RequestEntry> = Vec::new();
        for (f, n) in pairs {
            let e = RequestEntry { fiber: fiber_to_array(&f).to_vec(), n };
            if !entries.contains(&e) {
                entries.push(e);
            }
        }
        FitRequest { format: REQUEST_FORMAT.into(), version: VERSION, entries }
    }

    /// Parses and validates a request (`what` names the file in messages).
    pub fn parse(text: &str, what: &str) -> Result<Vec<(FiberParams, u32)>, String> {
        let r: FitRequest = serde_json::from_str(text).map_err(|e| format!("{what}: not a fit-table request: {e}"))?;
        if r.format != REQUEST_FORMAT || r.version != VERSION {
            return Err(format!("{what}: format `{}` version {}, expected `{REQUEST_FORMAT}` version {VERSION}", r.format, r.version));
        }
        if r.entries.is_empty() {
            return Err(format!("{what}: the request lists no (fiber, N) pairs"));
        }
        r.entries
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let f = fiber_from_array(&e.fiber).map_err(|m| format!("{what}: entry {i}: {m}"))?;
                if !(2..=1000).contains(&e.n) {
                    return Err(format!("{what}: entry {i}: N = {} is outside the aggregated model's [2, 1000]", e.n));
                }
                Ok((f, e.n))
            })
            .collect()
    }
}

/// The fits of one (fiber, N): `outputs[i * theta_nodes + j]` at (ρ node i, θ_i node j), three
/// channels each, and the fits' own relative L2 errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableEntry {
    pub fiber: Vec<f64>,
    pub n: u32,
    pub outputs: Vec<[[f64; OUTPUT_COUNT]; 3]>,
    pub fit_error: Vec<[f64; 3]>,
    /// Nodes that could not be simulated (the bundle cannot be placed at that ρ) and hold the
    /// outputs of the nearest simulated ρ node at the same θ_i.
    #[serde(default)]
    pub borrowed: Vec<usize>,
}

/// A fit table (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitTable {
    pub format: String,
    pub version: u32,
    pub rho_nodes: usize,
    pub theta_nodes: usize,
    /// Provenance: the command line, its seed, when and how long.
    pub command: String,
    pub seed: u64,
    pub generated_at: u64,
    pub generation_seconds: f64,
    pub entries: Vec<TableEntry>,
}

impl FitTable {
    /// A table with no entries on `rho_nodes` × `theta_nodes` nodes and empty provenance (what a
    /// renderer reads when the file does not exist yet, and what tests fill).
    pub fn empty(rho_nodes: usize, theta_nodes: usize) -> FitTable {
        FitTable {
            format: TABLE_FORMAT.into(),
            version: VERSION,
            rho_nodes,
            theta_nodes,
            command: String::new(),
            seed: 0,
            generated_at: 0,
            generation_seconds: 0.0,
            entries: Vec::new(),
        }
    }

    /// Parses and validates a table (`what` names the file in messages).
    pub fn parse(text: &str, what: &str) -> Result<FitTable, String> {
        let t: FitTable = serde_json::from_str(text).map_err(|e| format!("{what}: not a fit table: {e}"))?;
        if t.format != TABLE_FORMAT || t.version != VERSION {
            return Err(format!("{what}: format `{}` version {}, expected `{TABLE_FORMAT}` version {VERSION}", t.format, t.version));
        }
        for (axis, count) in [("rho_nodes", t.rho_nodes), ("theta_nodes", t.theta_nodes)] {
            if !(2..=MAX_NODES).contains(&count) {
                return Err(format!("{what}: `{axis}` = {count}, expected 2 to {MAX_NODES}"));
            }
        }
        let nodes = t.rho_nodes * t.theta_nodes;
        for (i, e) in t.entries.iter().enumerate() {
            fiber_from_array(&e.fiber).map_err(|m| format!("{what}: entry {i}: {m}"))?;
            if !(2..=1000).contains(&e.n) {
                return Err(format!("{what}: entry {i}: N = {} is outside the aggregated model's [2, 1000]", e.n));
            }
            if e.outputs.len() != nodes || e.fit_error.len() != nodes {
                return Err(format!(
                    "{what}: entry {i}: {} outputs and {} fit errors, expected {nodes} of each ({} × {} nodes)",
                    e.outputs.len(),
                    e.fit_error.len(),
                    t.rho_nodes,
                    t.theta_nodes
                ));
            }
            for (k, node) in e.outputs.iter().enumerate() {
                for (c, o) in node.iter().enumerate() {
                    if let Err((j, rule)) = check_outputs(o) {
                        return Err(format!("{what}: entry {i}, node {k}, channel {c}: `{}` = {} is invalid: {rule}", OUTPUT_NAMES[j], o[j]));
                    }
                }
            }
            if let Some(k) = e.borrowed.iter().find(|&&k| k >= nodes) {
                return Err(format!("{what}: entry {i}: borrowed node {k} does not exist ({nodes} nodes)"));
            }
            if let Some(v) = e.fit_error.iter().flatten().find(|v| !(v.is_finite() && **v >= 0.0)) {
                return Err(format!("{what}: entry {i}: a fit error is {v}, expected a finite value ≥ 0"));
            }
        }
        Ok(t)
    }

    /// The entry of `fiber` at `n`, if any. Fibers match when every number agrees to 1e-9
    /// relative (a JSON round trip is exact; the slack absorbs a scene file's decimal rounding).
    pub fn entry(&self, fiber: &FiberParams, n: u32) -> Option<&TableEntry> {
        let want = fiber_to_array(fiber);
        self.entries.iter().find(|e| e.n == n && e.fiber.iter().zip(want).all(|(a, b)| (a - b).abs() <= 1e-9 * b.abs().max(1e-12)))
    }

    /// The decoded outputs of one node of `e`.
    pub fn node(e: &TableEntry, k: usize) -> [AggregatedOutputs; 3] {
        e.outputs[k].map(AggregatedOutputs::from_array)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> FitTable {
        let f = FiberParams::preset("red-fox").unwrap();
        let o = AggregatedOutputs::from_array([0.3, 0.1, -0.2, 0.0, 0.2, 0.3, 0.25, 0.05, 0.04, 0.03, 0.2, 0.1, 0.05, 0.02, 0.01]);
        FitTable {
            command: "test".into(),
            seed: 1,
            entries: vec![TableEntry { fiber: fiber_to_array(&f).to_vec(), n: 8, outputs: vec![[o.to_array(); 3]; 6], fit_error: vec![[0.1; 3]; 6], borrowed: vec![] }],
            ..FitTable::empty(2, 3)
        }
    }

    #[test]
    fn tables_round_trip_and_match_fibers() {
        let t = table();
        let text = serde_json::to_string(&t).unwrap();
        let back = FitTable::parse(&text, "t.json").unwrap();
        assert_eq!(back, t);
        let f = FiberParams::preset("red-fox").unwrap();
        assert!(back.entry(&f, 8).is_some());
        assert!(back.entry(&f, 64).is_none());
        assert!(back.entry(&FiberParams::preset("dark").unwrap(), 8).is_none());
        assert_eq!(fiber_from_array(&fiber_to_array(&f)).unwrap(), f);
        // Nodes span the domains.
        assert!((rho_node(0, 6) - RHO_DOMAIN.0).abs() < 1e-12 && (rho_node(5, 6) - RHO_DOMAIN.1).abs() < 1e-12);
        assert!((theta_node(0, 13) - THETA_I_DOMAIN.0).abs() < 1e-12 && (theta_node(12, 13) - THETA_I_DOMAIN.1).abs() < 1e-12);
    }

    #[test]
    fn bad_tables_and_requests_are_refused_with_a_clear_message() {
        let bad = |edit: &dyn Fn(&mut FitTable)| {
            let mut t = table();
            edit(&mut t);
            FitTable::parse(&serde_json::to_string(&t).unwrap(), "t.json").unwrap_err()
        };
        assert_eq!(bad(&|t| t.version = 2), "t.json: format `furlod-fit-table` version 2, expected `furlod-fit-table` version 1");
        assert_eq!(bad(&|t| t.theta_nodes = 1), "t.json: `theta_nodes` = 1, expected 2 to 256");
        assert_eq!(bad(&|t| t.entries[0].outputs.pop().map(|_| ()).unwrap()), "t.json: entry 0: 5 outputs and 6 fit errors, expected 6 of each (2 × 3 nodes)");
        assert_eq!(bad(&|t| t.entries[0].outputs[4][1][0] = 1.5), "t.json: entry 0, node 4, channel 1: `u` = 1.5 is invalid: u must lie in (0, 1)");
        assert_eq!(bad(&|t| t.entries[0].n = 1), "t.json: entry 0: N = 1 is outside the aggregated model's [2, 1000]");
        assert_eq!(bad(&|t| t.entries[0].fit_error[2][0] = -1.0), "t.json: entry 0: a fit error is -1, expected a finite value ≥ 0");
        assert!(bad(&|t| t.entries[0].fiber[1] = 9.0).starts_with("t.json: entry 0: fiber parameter `eta` = 9 is outside its valid range"));
        assert!(FitTable::parse("{", "t.json").unwrap_err().starts_with("t.json: not a fit table: "));

        let f = FiberParams::preset("dark").unwrap();
        let r = FitRequest::new([(f, 8), (f, 8), (f, 64)]);
        assert_eq!(r.entries.len(), 2);
        assert_eq!(FitRequest::parse(&serde_json::to_string(&r).unwrap(), "r.json").unwrap(), vec![(f, 8), (f, 64)]);
        let empty = FitRequest::new([]);
        assert_eq!(FitRequest::parse(&serde_json::to_string(&empty).unwrap(), "r.json").unwrap_err(), "r.json: the request lists no (fiber, N) pairs");
    }
}
