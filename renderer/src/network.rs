//! The network that shades aggregated hits, and how it is evaluated: inline (one call for the
//! three colour channels per hit) or `--inference cached` (tabulated once per scene); or, with
//! `--inference table:FILE`, no network at all: outputs fitted to simulated bundles
//! ([`bcsdf::fit_table`]), interpolated the same way, the oracle that isolates the network's error.
//!
//! Cached tables: for every (fur material, N > 1) of the scene's strands, the 15 decoded outputs
//! of the three channels on [`RHO_NODES`] densities, log-spaced over the network's ρ domain, by
//! [`THETA_NODES`] incident angles uniform over [−π/2, π/2], interpolated bilinearly in
//! (ln ρ, θ_i). Invariant: interpolating decoded values keeps every output in its range (a
//! convex combination of in-range values); ρ and θ_i outside the grid are clamped to it, as the
//! network clamps its inputs to its domain.

use crate::lod::InferenceMode;
use crate::material::Material;
use bcsdf::aggregated::{AggregatedOutputs, OUTPUT_COUNT, RHO_DOMAIN};
use bcsdf::fit_table::{FitRequest, FitTable};
use bcsdf::FurBcsdf;
use inference::Mlp;
use std::path::Path;
use std::sync::Arc;

/// θ_i nodes per table.
pub const THETA_NODES: usize = 64;
/// ρ nodes per table.
pub const RHO_NODES: usize = 16;

const VALUES: usize = 3 * OUTPUT_COUNT;

/// One (material, N) table: `values[rho_node * n_theta + theta_node]`, three channels of 15
/// outputs each, on `n_rho` × `n_theta` nodes placed by [`bcsdf::fit_table::rho_node`] and
/// [`bcsdf::fit_table::theta_node`].
#[derive(Clone, Debug)]
struct Table {
    n_rho: usize,
    n_theta: usize,
    values: Vec<[f32; VALUES]>,
}

/// All tables of a scene, sorted by (material, N).
#[derive(Clone, Debug, Default)]
pub struct Tables {
    keys: Vec<(u32, u32)>,
    tables: Vec<Table>,
    /// Seconds spent building them.
    pub build_s: f64,
}

fn theta_node(j: usize) -> f64 {
    bcsdf::fit_table::theta_node(j, THETA_NODES)
}

fn rho_node(i: usize) -> f64 {
    bcsdf::fit_table::rho_node(i, RHO_NODES)
}

/// The distinct (material, N) pairs that get a table: fur materials, N > 1, sorted.
fn table_keys(materials: &[Material], pairs: impl IntoIterator<Item = (u32, u32)>) -> Vec<(u32, u32)> {
    let mut keys: Vec<(u32, u32)> = pairs.into_iter().filter(|&(m, n)| n > 1 && matches!(materials.get(m as usize), Some(Material::Fur(_)))).collect();
    keys.sort_unstable();
    keys.dedup();
    keys
}

fn pack(o: &[AggregatedOutputs; 3]) -> [f32; VALUES] {
    let mut v = [0f32; VALUES];
    for c in 0..3 {
        for (j, x) in o[c].to_array().iter().enumerate() {
            v[c * OUTPUT_COUNT + j] = *x as f32;
        }
    }
    v
}

/// Cell index and weight of `x` on `n` unit-spaced nodes (clamped).
#[inline]
fn cell(x: f64, n: usize) -> (usize, f64) {
    let x = if x.is_finite() { x.clamp(0.0, (n - 1) as f64) } else { 0.0 };
    let i = (x.floor() as usize).min(n - 2);
    (i, x - i as f64)
}

impl Tables {
    /// Tables for the `(material, N)` pairs (duplicates and N ≤ 1 are ignored), on the current
    /// rayon pool. Fails if the network refuses an input (never for finite parameters).
    pub fn build(model: &Mlp, materials: &[Material], pairs: impl IntoIterator<Item = (u32, u32)>) -> Result<Tables, inference::InferenceError> {
        use rayon::prelude::*;
        let t0 = std::time::Instant::now();
        let keys = table_keys(materials, pairs);
        let mut tables = Vec::with_capacity(keys.len());
        for &(m, n) in &keys {
            let Some(Material::Fur(f)) = materials.get(m as usize) else { continue };
            // From the material's prepared fiber: the bits of `predict_rgb`, a quarter faster
            // (a scene of many strand counts spent a tenth of its build here).
            let fiber = model.prepare_fiber(f.params())?;
            let values: Vec<[f32; VALUES]> = (0..RHO_NODES * THETA_NODES)
                .into_par_iter()
                .map(|k| Ok(pack(&model.predict_rgb_prepared(&fiber, rho_node(k / THETA_NODES), n as f64, theta_node(k % THETA_NODES))?)))
                .collect::<Result<_, inference::InferenceError>>()?;
            tables.push(Table { n_rho: RHO_NODES, n_theta: THETA_NODES, values });
        }
        Ok(Tables { keys, tables, build_s: t0.elapsed().as_secs_f64() })
    }

    /// Tables for the `(material, N)` pairs from the fits of `table`; the pairs it lacks, as a
    /// request for `simulator fit-table`, if any.
    pub fn from_fit_table(table: &FitTable, materials: &[Material], pairs: impl IntoIterator<Item = (u32, u32)>) -> Result<Tables, FitRequest> {
        let t0 = std::time::Instant::now();
        let keys = table_keys(materials, pairs);
        let mut tables = Vec::with_capacity(keys.len());
        let mut missing = Vec::new();
        for &(m, n) in &keys {
            let Some(Material::Fur(f)) = materials.get(m as usize) else { continue };
            match table.entry(f.params(), n) {
                Some(e) => tables.push(Table {
                    n_rho: table.rho_nodes,
                    n_theta: table.theta_nodes,
                    values: (0..e.outputs.len()).map(|k| pack(&FitTable::node(e, k))).collect(),
                }),
                None => missing.push((*f.params(), n)),
            }
        }
        if !missing.is_empty() {
            return Err(FitRequest::new(missing));
        }
        Ok(Tables { keys, tables, build_s: t0.elapsed().as_secs_f64() })
    }

    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Number of tables.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Bytes of table values.
    pub fn bytes(&self) -> usize {
        self.tables.iter().map(|t| t.values.len() * VALUES * 4).sum()
    }

    /// The interpolated outputs for `(material, N)` at (ρ, θ_i), or None without a table.
    #[inline]
    pub fn lookup(&self, material: u32, n: u32, rho: f64, theta_i: f64) -> Option<[AggregatedOutputs; 3]> {
        let k = self.keys.binary_search(&(material, n)).ok()?;
        let t = &self.tables[k];
        let (l0, l1) = (RHO_DOMAIN.0.ln(), RHO_DOMAIN.1.ln());
        let (ri, rw) = cell((rho.max(1e-300).ln() - l0) / (l1 - l0) * (t.n_rho - 1) as f64, t.n_rho);
        let (a, b) = bcsdf::aggregated::THETA_I_DOMAIN;
        let (ti, tw) = cell((theta_i - a) / (b - a) * (t.n_theta - 1) as f64, t.n_theta);
        let at = |i: usize, j: usize| &t.values[i * t.n_theta + j];
        let (v00, v01, v10, v11) = (at(ri, ti), at(ri, ti + 1), at(ri + 1, ti), at(ri + 1, ti + 1));
        let w = [(1.0 - rw) * (1.0 - tw), (1.0 - rw) * tw, rw * (1.0 - tw), rw * tw];
        let mut out = [[0f64; OUTPUT_COUNT]; 3];
        for c in 0..3 {
            for j in 0..OUTPUT_COUNT {
                let q = c * OUTPUT_COUNT + j;
                out[c][j] = w[0] * v00[q] as f64 + w[1] * v01[q] as f64 + w[2] * v10[q] as f64 + w[3] * v11[q] as f64;
            }
        }
        Some(out.map(AggregatedOutputs::from_array))
    }
}

/// The fit table of `--inference table:FILE`: FILE parsed and validated, or an empty table when
/// it does not exist yet (so the first render writes the request for all of the scene's pairs).
pub fn read_fit_table(path: &Path) -> anyhow::Result<FitTable> {
    if !path.exists() {
        return Ok(FitTable::empty(2, 2));
    }
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("--inference table:{}: cannot read it: {e}", path.display()))?;
    FitTable::parse(&text, &format!("--inference table:{}", path.display())).map_err(anyhow::Error::msg)
}

/// Where the request for a fit table's missing pairs is written: `T.request.json` next to `T.json`.
pub fn request_path(table: &Path) -> std::path::PathBuf {
    let stem = table.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "fit-table".into());
    table.with_file_name(format!("{stem}.request.json"))
}

/// Writes `request` next to `table` and returns the error that tells the user how to make the fits.
pub fn missing_fits(table: &Path, request: &FitRequest) -> anyhow::Error {
    let req = request_path(table);
    let written = serde_json::to_string_pretty(request)
        .map_err(std::io::Error::other)
        .and_then(|t| bcsdf::io::write_atomic(&req, t.as_bytes()));
    match written {
        Ok(()) => anyhow::anyhow!(
            "--inference table:{}: {} the fits of {} (fiber, N) pair(s) of this scene; wrote them to {}: make the table with\n    cargo run --release -p simulator -- fit-table --request {} --out {}",
            table.display(),
            if table.exists() { "the table lacks" } else { "there is no table yet, it needs" },
            request.entries.len(),
            req.display(),
            req.display(),
            table.display()
        ),
        Err(e) => anyhow::anyhow!("--inference table:{}: the table lacks fits for {} (fiber, N) pair(s) of this scene, and the request could not be written: {e}", table.display(), request.entries.len()),
    }
}

/// The embedded default model, shared.
pub fn default_model() -> Arc<Mlp> {
    inference::shared_default_model().clone()
}

/// The network behind `aggregated` and `lod`, as recorded in the statistics and bench reports.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelInfo {
    /// `embedded` or the `--model` path.
    pub path: String,
    /// The weights' `training_data_source` metadata.
    pub training_data_source: String,
    /// Whether the weights' `note` marks them as a placeholder (no physical meaning).
    pub placeholder: bool,
    /// The weights' `fiber_model` metadata: the single-fiber model their training data was
    /// simulated with (`bcsdf::fur::model_fingerprint`); empty when they do not say.
    pub fiber_model: String,
    /// Whether that is this build's single-fiber model (None when the weights do not say).
    pub fiber_model_matches: Option<bool>,
}

impl ModelInfo {
    /// What `model`'s metadata says of it; `path` is None for the embedded default.
    pub fn of(model: &Mlp, path: Option<&Path>) -> ModelInfo {
        let m = model.metadata();
        let get = |k: &str| m.get(k).cloned().unwrap_or_default();
        ModelInfo {
            path: path.map_or_else(|| "embedded".to_string(), |p| p.display().to_string()),
            training_data_source: get("training_data_source"),
            placeholder: get("note").contains("PLACEHOLDER"),
            fiber_model: get("fiber_model"),
            fiber_model_matches: m.get("fiber_model").map(|f| *f == bcsdf::fur::model_fingerprint()),
        }
    }

    /// The warning to print when the network was trained on another single-fiber model.
    pub fn fiber_model_warning(&self) -> Option<String> {
        (self.fiber_model_matches == Some(false)).then(|| {
            format!(
                "warning: the network ({}) was trained on bundles simulated with single-fiber model {}, this build's is {}: its aggregated lobes are of that model, not of the fibers rendered here; regenerate the dataset and retrain (trainer/README.md)",
                self.path,
                self.fiber_model,
                bcsdf::fur::model_fingerprint()
            )
        })
    }
}

/// Where a hit's aggregated outputs came from.
#[derive(Clone, Copy, Debug)]
pub enum Outputs {
    /// Interpolated from the `cached` tables.
    Table([AggregatedOutputs; 3]),
    /// One network call for the three channels.
    Network([AggregatedOutputs; 3]),
    /// The network refused its inputs (non-finite); the hit falls back to the single fiber.
    Refused,
}

/// The model a scene evaluates and its tables.
#[derive(Clone, Debug)]
pub struct Network {
    model: Arc<Mlp>,
    mode: InferenceMode,
    tables: Tables,
    /// Per material index, the fur fiber prepared for `model` (its share of the first layer,
    /// computed once: `Mlp::prepare_fiber`); None for other materials.
    prepared: Vec<Option<inference::FiberPrefix>>,
}

/// Every fur material prepared for `model` (fiber parameters are validated finite, so this never
/// fails for a built scene; a refused one is left unprepared and its hits use `predict_rgb`).
fn prepare(model: &Mlp, materials: &[Material]) -> Vec<Option<inference::FiberPrefix>> {
    materials.iter().map(|m| if let Material::Fur(f) = m { model.prepare_fiber(f.params()).ok() } else { None }).collect()
}

impl Network {
    /// `model` evaluated as `mode` says; for `cached`, tabulated for the `(material, N)` pairs.
    pub fn new(model: Arc<Mlp>, mode: InferenceMode, materials: &[Material], pairs: impl IntoIterator<Item = (u32, u32)>) -> Result<Network, inference::InferenceError> {
        let tables = match mode {
            InferenceMode::Cached => Tables::build(&model, materials, pairs)?,
            // A fit table comes through `from_fit_table`; without one the network shades inline.
            InferenceMode::Inline | InferenceMode::Table => Tables::default(),
        };
        Ok(Network { prepared: prepare(&model, materials), model, mode, tables })
    }

    /// `model` (kept for what the statistics report) with every aggregated hit shaded from the
    /// fits of `table` instead; the pairs `table` lacks, if any, as a request.
    pub fn from_fit_table(model: Arc<Mlp>, table: &FitTable, materials: &[Material], pairs: impl IntoIterator<Item = (u32, u32)>) -> Result<Network, FitRequest> {
        let tables = Tables::from_fit_table(table, materials, pairs)?;
        Ok(Network { prepared: prepare(&model, materials), model, mode: InferenceMode::Table, tables })
    }

    pub fn mode(&self) -> InferenceMode {
        self.mode
    }

    pub fn model_arc(&self) -> Arc<Mlp> {
        self.model.clone()
    }

    pub fn model(&self) -> &Mlp {
        &self.model
    }

    pub fn tables(&self) -> &Tables {
        &self.tables
    }

    /// The aggregated outputs of fiber `fur` (material index `material`) in a bundle of
    /// `n` fibers at density `rho`, seen at incidence `theta_i`.
    #[inline]
    pub fn outputs(&self, fur: &FurBcsdf, material: u32, n: u32, rho: f64, theta_i: f64) -> Outputs {
        if self.mode != InferenceMode::Inline {
            if let Some(o) = self.tables.lookup(material, n, rho, theta_i) {
                return Outputs::Table(o);
            }
        }
        let o = match self.prepared.get(material as usize) {
            Some(Some(p)) => self.model.predict_rgb_prepared(p, rho, n as f64, theta_i),
            _ => self.model.predict_rgb(fur.params(), rho, n as f64, theta_i),
        };
        match o {
            Ok(o) => Outputs::Network(o),
            Err(_) => Outputs::Refused,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn red_fox() -> Vec<Material> {
        vec![Material::Lambert(bcsdf::Rgb::ONE), Material::Fur(Box::new(bcsdf::FurBcsdf::new(bcsdf::FiberParams::preset("red-fox").unwrap())))]
    }

    #[test]
    fn a_network_of_another_fiber_model_is_named_in_a_warning() {
        let mut w = inference::Weights::from_bytes(inference::DEFAULT_MODEL_BYTES).unwrap();
        let of = |w: &inference::Weights| ModelInfo::of(&inference::Mlp::from_weights(w), Some(Path::new("net.safetensors")));
        // Weights that do not say which model they were trained on: nothing to compare.
        w.metadata.remove("fiber_model");
        assert_eq!((of(&w).fiber_model_matches, of(&w).fiber_model_warning()), (None, None));
        w.metadata.insert("fiber_model".into(), bcsdf::fur::model_fingerprint().to_string());
        assert_eq!((of(&w).fiber_model_matches, of(&w).fiber_model_warning()), (Some(true), None));
        w.metadata.insert("fiber_model".into(), "0123456789abcdef".into());
        let info = of(&w);
        assert_eq!(info.fiber_model_matches, Some(false));
        assert_eq!(
            info.fiber_model_warning().unwrap(),
            format!(
                "warning: the network (net.safetensors) was trained on bundles simulated with single-fiber model 0123456789abcdef, this build's is {}: its aggregated lobes are of that model, not of the fibers rendered here; regenerate the dataset and retrain (trainer/README.md)",
                bcsdf::fur::model_fingerprint()
            )
        );
    }

    #[test]
    fn tables_reproduce_the_network_at_their_nodes_and_stay_close_between() {
        let model = inference::default_model();
        let mats = red_fox();
        let t = Tables::build(model, &mats, [(1, 8), (1, 8), (1, 1), (0, 8)]).unwrap();
        assert_eq!(t.len(), 1, "duplicates, N = 1 and non-fur materials get no table");
        assert!(t.lookup(1, 9, 0.1, 0.0).is_none());
        let Material::Fur(f) = &mats[1] else { unreachable!() };
        let exact = model.predict_rgb(f.params(), rho_node(3), 8.0, theta_node(10)).unwrap();
        let got = t.lookup(1, 8, rho_node(3), theta_node(10)).unwrap();
        for c in 0..3 {
            for (a, b) in exact[c].to_array().iter().zip(got[c].to_array()) {
                assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
            }
        }
        // Between nodes, finite and inside the decoded ranges of the corner values.
        let mut rng = bcsdf::sampling::Rng::new(2);
        for _ in 0..200 {
            let rho = 0.05 + 0.55 * rng.uniform();
            let th = (rng.uniform() - 0.5) * std::f64::consts::PI;
            let o = t.lookup(1, 8, rho, th).unwrap();
            assert!(o.iter().all(|c| c.to_array().iter().all(|v| v.is_finite())));
            assert!(o.iter().all(|c| c.u > 0.0 && c.u < 1.0));
        }
    }
}
