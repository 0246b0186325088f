//! Dataset shards: the file layout of the training pairs (13 inputs → 15 outputs) that the
//! simulator writes and the trainer reads (`furlod-aggregated-dataset`; tensors and metadata are
//! specified in `docs/formats.md`). Version 2 adds, per pair, the simulated map the pair's fit was
//! made to (φ-symmetrised, the φ ≥ 0 half, f16), which a loss in RDM space needs. The maps are
//! optional ([`Shard::maps`]; synthetic shards have none, nothing was simulated). Version 1 files are
//! refused: they were simulated on the fiber model before its escape factor, and carry no maps.
//!
//! Invariant: [`read_shard`] refuses a shard with a message naming the problem (a missing tensor,
//! a wrong dtype or shape, a non-finite value, an input outside the domain, a target outside its
//! valid range, a wrong format or version, mismatched names), so every pair the trainer sees is
//! valid.

use crate::aggregated::domain::{input_domain, target_rule};
use crate::aggregated::{INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT, OUTPUT_NAMES};
use crate::io::write_atomic;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// `format` metadata value of a shard.
pub const FORMAT_NAME: &str = "furlod-aggregated-dataset";
/// `version` metadata value this code writes and reads (version 1 is refused, see the module docs).
pub const FORMAT_VERSION: u32 = 2;

/// Relative slack allowed when checking that an input lies in its domain (f32 rounding of the bounds).
const DOMAIN_SLACK: f64 = 1e-6;

/// Why a shard was refused.
#[derive(Debug, Error)]
pub enum ShardError {
    #[error("dataset shard {path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("dataset shard {path}: not a safetensors file: {message}")]
    Format { path: PathBuf, message: String },
    #[error("dataset shard {path}: metadata: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("dataset shard {path}: tensor `{name}` is missing")]
    MissingTensor { path: PathBuf, name: &'static str },
    #[error("dataset shard {path}: tensor `{name}` has dtype {found}, expected {expected}")]
    Dtype { path: PathBuf, name: &'static str, found: String, expected: &'static str },
    #[error("dataset shard {path}: map of row {row}, bin {bin} is {value}, not a finite non-negative radiance")]
    BadMap { path: PathBuf, row: usize, bin: usize, value: f32 },
    #[error("dataset shard {path}: tensor `{name}` has shape {found:?}, expected {expected}")]
    Shape { path: PathBuf, name: &'static str, found: Vec<usize>, expected: String },
    #[error("dataset shard {path}: tensor `{name}` row {row} column `{column}` is {value}, which is not finite")]
    NotFinite { path: PathBuf, name: &'static str, row: usize, column: &'static str, value: f32 },
    #[error("dataset shard {path}: input row {row} `{column}` = {value} is outside the domain [{min}, {max}]")]
    InputOutOfDomain { path: PathBuf, row: usize, column: &'static str, value: f32, min: f64, max: f64 },
    #[error("dataset shard {path}: target row {row} `{column}` = {value} is invalid: {rule}")]
    InvalidTarget { path: PathBuf, row: usize, column: &'static str, value: f32, rule: &'static str },
    #[error("dataset shard {path}: `fit_error` row {row} = {value} is negative")]
    NegativeFitError { path: PathBuf, row: usize, value: f32 },
    #[error("dataset shard {path}: the shard holds no samples")]
    Empty { path: PathBuf },
    #[error("dataset shard {path}: cannot write: {message}")]
    Write { path: PathBuf, message: String },
    #[error("no dataset shards given")]
    NoShards,
    #[error("dataset shard {path}: simulated with single-fiber model {found}, the shards before it with {expected}: a dataset must come from one model (regenerate the older shards)")]
    MixedFiberModels { path: PathBuf, found: String, expected: String },
}

/// Provenance recorded in a shard's metadata.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShardInfo {
    pub source: String,
    pub seed: u64,
    pub command: String,
    /// Unix seconds (UTC).
    pub generated_at: u64,
    /// [`crate::fur::model_fingerprint`] of the single-fiber model the pairs were simulated with
    /// (None in shards written before it was recorded, and in synthetic ones): a network trained
    /// on them is of that model, and the renderer warns when its own model differs.
    pub fiber_model: Option<String>,
}

/// The simulated maps of a shard's pairs: per pair, the map of its colour channel, symmetrised
/// in φ (the fit's target), kept on the φ ≥ 0 half (the other half mirrors it).
#[derive(Clone, Debug, PartialEq)]
pub struct ShardMaps {
    /// θ_r bins over [−π/2, π/2] of the simulated map.
    pub n_theta: usize,
    /// φ bins over [−π, π) of the simulated map (even); `n_phi / 2` are stored per row.
    pub n_phi: usize,
    /// [pair][θ][φ ≥ 0 half], row-major, values as stored (f16, widened).
    pub data: Vec<f32>,
}

impl ShardMaps {
    /// Values per pair.
    pub fn bins(&self) -> usize {
        self.n_theta * self.n_phi / 2
    }
    /// The map of pair `row`.
    pub fn row(&self, row: usize) -> &[f32] {
        &self.data[row * self.bins()..(row + 1) * self.bins()]
    }
    /// The stored half of a full symmetrised [θ][φ] map (φ bins over [−π, π); bin j mirrors
    /// n_phi − 1 − j, so the half is bins n_phi/2 … n_phi − 1), rounded to f16 as a shard stores it.
    pub fn half_of(n_theta: usize, n_phi: usize, full: &[f64]) -> Vec<f32> {
        debug_assert_eq!(full.len(), n_theta * n_phi);
        (0..n_theta)
            .flat_map(|t| (n_phi / 2..n_phi).map(move |p| (t, p)))
            .map(|(t, p)| half::f16::from_f64(full[t * n_phi + p]).to_f32())
            .collect()
    }
}

/// One shard of training pairs, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct Shard {
    pub inputs: Vec<[f32; INPUT_COUNT]>,
    pub targets: Vec<[f32; OUTPUT_COUNT]>,
    pub fit_error: Vec<f32>,
    /// The pairs' simulated maps (simulator shards; None in synthetic ones).
    pub maps: Option<ShardMaps>,
    pub info: ShardInfo,
}

impl Shard {
    pub fn len(&self) -> usize {
        self.inputs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
}

fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes a shard to `path` (via a temporary file in the same folder, then renamed: [`write_atomic`]).
pub fn write_shard(path: &Path, shard: &Shard) -> Result<(), ShardError> {
    let werr = |message: String| ShardError::Write { path: path.to_path_buf(), message };
    let n = shard.len();
    if shard.targets.len() != n || shard.fit_error.len() != n {
        return Err(werr(format!(
            "inconsistent lengths: {} inputs, {} targets, {} fit errors",
            n,
            shard.targets.len(),
            shard.fit_error.len()
        )));
    }
    if let Some(m) = &shard.maps {
        if m.n_phi % 2 != 0 || m.n_theta == 0 || m.n_phi == 0 || m.data.len() != n * m.bins() {
            return Err(werr(format!(
                "maps of {} values for {n} pairs on a {} × {} grid (even φ bins, n_theta · n_phi / 2 per pair)",
                m.data.len(),
                m.n_theta,
                m.n_phi
            )));
        }
    }
    let inputs = f32_bytes(shard.inputs.iter().flatten().copied());
    let targets = f32_bytes(shard.targets.iter().flatten().copied());
    let fit = f32_bytes(shard.fit_error.iter().copied());
    let maps: Option<Vec<u8>> =
        shard.maps.as_ref().map(|m| m.data.iter().flat_map(|&x| half::f16::from_f32(x).to_le_bytes()).collect());
    let mut tensors = vec![
        ("inputs", TensorView::new(Dtype::F32, vec![n, INPUT_COUNT], &inputs).map_err(|e| werr(e.to_string()))?),
        ("targets", TensorView::new(Dtype::F32, vec![n, OUTPUT_COUNT], &targets).map_err(|e| werr(e.to_string()))?),
        ("fit_error", TensorView::new(Dtype::F32, vec![n], &fit).map_err(|e| werr(e.to_string()))?),
    ];
    let mut meta = HashMap::new();
    if let (Some(m), Some(bytes)) = (&shard.maps, &maps) {
        tensors.push((
            "maps",
            TensorView::new(Dtype::F16, vec![n, m.n_theta, m.n_phi / 2], bytes).map_err(|e| werr(e.to_string()))?,
        ));
        meta.insert("map_grid".to_string(), format!("{{\"n_theta\":{},\"n_phi\":{}}}", m.n_theta, m.n_phi));
    }
    meta.insert("format".to_string(), FORMAT_NAME.to_string());
    meta.insert("version".to_string(), FORMAT_VERSION.to_string());
    meta.insert("input_names".to_string(), serde_json::to_string(&INPUT_NAMES).expect("names serialise"));
    meta.insert("output_names".to_string(), serde_json::to_string(&OUTPUT_NAMES).expect("names serialise"));
    let domain: Vec<[f64; 2]> = input_domain().iter().map(|&(a, b)| [a, b]).collect();
    meta.insert("domain".to_string(), serde_json::to_string(&domain).expect("domain serialises"));
    meta.insert("source".to_string(), shard.info.source.clone());
    meta.insert("seed".to_string(), shard.info.seed.to_string());
    meta.insert("command".to_string(), shard.info.command.clone());
    meta.insert("generated_at".to_string(), shard.info.generated_at.to_string());
    if let Some(f) = &shard.info.fiber_model {
        meta.insert("fiber_model".to_string(), f.clone());
    }
    let bytes = safetensors::serialize(tensors, Some(meta)).map_err(|e| werr(e.to_string()))?;
    write_atomic(path, &bytes).map_err(|e| werr(e.to_string()))
}

/// Reads and validates one shard.
pub fn read_shard(path: &Path) -> Result<Shard, ShardError> {
    let bytes = std::fs::read(path).map_err(|source| ShardError::Io { path: path.to_path_buf(), source })?;
    parse_shard(path, &bytes)
}

/// Reads and validates several shards and concatenates them (provenance of the first is kept).
pub fn read_shards(paths: &[PathBuf]) -> Result<Shard, ShardError> {
    let mut it = paths.iter();
    let first = it.next().ok_or(ShardError::NoShards)?;
    let mut all = read_shard(first)?;
    for p in it {
        let s = read_shard(p)?;
        // One model per dataset; shards that do not say which model keep the whole set unknown.
        all.info.fiber_model = match (all.info.fiber_model.take(), s.info.fiber_model) {
            (Some(a), Some(b)) if a != b => return Err(ShardError::MixedFiberModels { path: p.clone(), found: b, expected: a }),
            (Some(a), Some(_)) => Some(a),
            _ => None,
        };
        all.inputs.extend(s.inputs);
        all.targets.extend(s.targets);
        all.fit_error.extend(s.fit_error);
        // Maps only where every shard has them on one grid (a loss in RDM space needs them all).
        all.maps = match (all.maps.take(), s.maps) {
            (Some(mut a), Some(b)) if a.n_theta == b.n_theta && a.n_phi == b.n_phi => {
                a.data.extend(b.data);
                Some(a)
            }
            _ => None,
        };
    }
    Ok(all)
}

/// Validates a shard held in memory; `path` is only used in error messages.
pub fn parse_shard(path: &Path, bytes: &[u8]) -> Result<Shard, ShardError> {
    let p = || path.to_path_buf();
    let st = SafeTensors::deserialize(bytes).map_err(|e| ShardError::Format { path: p(), message: e.to_string() })?;
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|e| ShardError::Format { path: p(), message: e.to_string() })?;
    let empty = HashMap::new();
    let meta = header.metadata().as_ref().unwrap_or(&empty);
    let merr = |message: String| ShardError::Metadata { path: p(), message };
    let get = |key: &str| meta.get(key).ok_or_else(|| merr(format!("key `{key}` is missing")));

    let format = get("format")?;
    if format != FORMAT_NAME {
        return Err(merr(format!("format is `{format}`, expected `{FORMAT_NAME}`")));
    }
    let version = get("version")?;
    match version.parse::<u32>() {
        Ok(FORMAT_VERSION) => {}
        Ok(1) => {
            return Err(merr(
                "version 1 shards are no longer read: they were simulated on the fiber model before its escape factor \
                 and carry no maps; regenerate the dataset with `cargo run --release -p simulator -- dataset` (data/README.md)"
                    .to_string(),
            ))
        }
        _ => return Err(merr(format!("version is `{version}`, this reader understands version {FORMAT_VERSION}"))),
    }
    let names: Vec<String> = serde_json::from_str(get("input_names")?)
        .map_err(|e| merr(format!("`input_names` is not a JSON array of strings: {e}")))?;
    if names != INPUT_NAMES {
        return Err(merr(format!("`input_names` is {names:?}, expected {INPUT_NAMES:?}")));
    }
    let names: Vec<String> = serde_json::from_str(get("output_names")?)
        .map_err(|e| merr(format!("`output_names` is not a JSON array of strings: {e}")))?;
    if names != OUTPUT_NAMES {
        return Err(merr(format!("`output_names` is {names:?}, expected {OUTPUT_NAMES:?}")));
    }
    let domain: Vec<[f64; 2]> = serde_json::from_str(get("domain")?)
        .map_err(|e| merr(format!("`domain` is not a JSON array of [min, max] pairs: {e}")))?;
    let expected: Vec<[f64; 2]> = input_domain().iter().map(|&(a, b)| [a, b]).collect();
    if domain != expected {
        return Err(merr(format!(
            "`domain` {domain:?} differs from this build's input domain {expected:?}; regenerate the dataset"
        )));
    }
    let seed = get("seed")?.parse::<u64>().map_err(|e| merr(format!("`seed` is not an integer: {e}")))?;
    let generated_at =
        get("generated_at")?.parse::<u64>().map_err(|e| merr(format!("`generated_at` is not an integer: {e}")))?;
    let info = ShardInfo { source: get("source")?.clone(), seed, command: get("command")?.clone(), generated_at, fiber_model: meta.get("fiber_model").cloned() };

    let inputs = read_f32(path, &st, "inputs", Some(INPUT_COUNT))?;
    let n = inputs.len() / INPUT_COUNT;
    if n == 0 {
        return Err(ShardError::Empty { path: p() });
    }
    let targets = read_f32(path, &st, "targets", Some(OUTPUT_COUNT))?;
    if targets.len() / OUTPUT_COUNT != n {
        return Err(ShardError::Shape {
            path: p(),
            name: "targets",
            found: vec![targets.len() / OUTPUT_COUNT, OUTPUT_COUNT],
            expected: format!("[{n}, {OUTPUT_COUNT}] (as many rows as `inputs`)"),
        });
    }
    let fit_error = read_f32(path, &st, "fit_error", None)?;
    if fit_error.len() != n {
        return Err(ShardError::Shape {
            path: p(),
            name: "fit_error",
            found: vec![fit_error.len()],
            expected: format!("[{n}] (one per row of `inputs`)"),
        });
    }

    let domain = input_domain();
    let mut rows_in = Vec::with_capacity(n);
    for (row, chunk) in inputs.chunks_exact(INPUT_COUNT).enumerate() {
        let mut a = [0f32; INPUT_COUNT];
        for (k, &v) in chunk.iter().enumerate() {
            if !v.is_finite() {
                return Err(ShardError::NotFinite { path: p(), name: "inputs", row, column: INPUT_NAMES[k], value: v });
            }
            let (lo, hi) = domain[k];
            let slack = DOMAIN_SLACK * (hi - lo).max(1.0);
            if (v as f64) < lo - slack || (v as f64) > hi + slack {
                return Err(ShardError::InputOutOfDomain {
                    path: p(),
                    row,
                    column: INPUT_NAMES[k],
                    value: v,
                    min: lo,
                    max: hi,
                });
            }
            a[k] = v;
        }
        rows_in.push(a);
    }
    let mut rows_out = Vec::with_capacity(n);
    for (row, chunk) in targets.chunks_exact(OUTPUT_COUNT).enumerate() {
        let mut a = [0f32; OUTPUT_COUNT];
        for (k, &v) in chunk.iter().enumerate() {
            if !v.is_finite() {
                return Err(ShardError::NotFinite {
                    path: p(),
                    name: "targets",
                    row,
                    column: OUTPUT_NAMES[k],
                    value: v,
                });
            }
            let (ok, rule) = target_rule(k);
            if !ok(v as f64) {
                return Err(ShardError::InvalidTarget { path: p(), row, column: OUTPUT_NAMES[k], value: v, rule });
            }
            a[k] = v;
        }
        rows_out.push(a);
    }
    for (row, &v) in fit_error.iter().enumerate() {
        if !v.is_finite() {
            return Err(ShardError::NotFinite { path: p(), name: "fit_error", row, column: "fit_error", value: v });
        }
        if v < 0.0 {
            return Err(ShardError::NegativeFitError { path: p(), row, value: v });
        }
    }
    let maps = if meta.contains_key("map_grid") || st.names().iter().any(|t| *t == "maps") { Some(read_maps(path, &st, meta, n)?) } else { None };
    Ok(Shard { inputs: rows_in, targets: rows_out, fit_error, maps, info })
}

/// The `maps` tensor of a shard and its `map_grid` metadata, validated.
fn read_maps(path: &Path, st: &SafeTensors<'_>, meta: &HashMap<String, String>, n: usize) -> Result<ShardMaps, ShardError> {
    let p = || path.to_path_buf();
    let merr = |message: String| ShardError::Metadata { path: p(), message };
    let grid = meta.get("map_grid").ok_or_else(|| merr("key `map_grid` is missing (a shard with maps names their grid)".into()))?;
    let v: serde_json::Value =
        serde_json::from_str(grid).map_err(|e| merr(format!("`map_grid` is not JSON: {e}")))?;
    let count = |k: &str| -> Result<usize, ShardError> {
        v.get(k)
            .and_then(|x| x.as_u64())
            .filter(|&x| (1..=4096).contains(&x))
            .map(|x| x as usize)
            .ok_or_else(|| merr(format!("`map_grid` needs `{k}`, a count in [1, 4096]")))
    };
    let (n_theta, n_phi) = (count("n_theta")?, count("n_phi")?);
    if n_phi % 2 != 0 {
        return Err(merr(format!("`map_grid` n_phi = {n_phi} is odd; the stored half needs an even count")));
    }
    let t = st.tensor("maps").map_err(|_| ShardError::MissingTensor { path: p(), name: "maps" })?;
    if t.dtype() != Dtype::F16 {
        return Err(ShardError::Dtype { path: p(), name: "maps", found: format!("{:?}", t.dtype()), expected: "F16" });
    }
    if t.shape() != [n, n_theta, n_phi / 2] {
        return Err(ShardError::Shape {
            path: p(),
            name: "maps",
            found: t.shape().to_vec(),
            expected: format!("[{n}, {n_theta}, {}] (one half map per row of `inputs`, as `map_grid` says)", n_phi / 2),
        });
    }
    let data: Vec<f32> = t.data().chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect();
    let bins = n_theta * n_phi / 2;
    if let Some(i) = data.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        return Err(ShardError::BadMap { path: p(), row: i / bins, bin: i % bins, value: data[i] });
    }
    Ok(ShardMaps { n_theta, n_phi, data })
}

fn read_f32(path: &Path, st: &SafeTensors<'_>, name: &'static str, cols: Option<usize>) -> Result<Vec<f32>, ShardError> {
    let t = st.tensor(name).map_err(|_| ShardError::MissingTensor { path: path.to_path_buf(), name })?;
    if t.dtype() != Dtype::F32 {
        return Err(ShardError::Dtype { path: path.to_path_buf(), name, found: format!("{:?}", t.dtype()), expected: "F32" });
    }
    let shape = t.shape().to_vec();
    let ok = match cols {
        Some(c) => shape.len() == 2 && shape[1] == c,
        None => shape.len() == 1,
    };
    if !ok {
        return Err(ShardError::Shape {
            path: path.to_path_buf(),
            name,
            found: shape,
            expected: match cols {
                Some(c) => format!("[n, {c}]"),
                None => "[n]".to_string(),
            },
        });
    }
    Ok(t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregated::domain::sample_input;
    use crate::sampling::Rng;

    /// `n` valid pairs from `seed` (inputs drawn in the domain, targets varied inside their valid
    /// ranges), built here so the format's tests need no data generator.
    fn test_shard(n: usize, seed: u64, command: &str) -> Shard {
        let mut rng = Rng::new(seed);
        let d = input_domain();
        let mut inputs = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        for _ in 0..n {
            let x = sample_input(&mut rng);
            // Rounded into the domain so the f32 conversion never steps outside it.
            inputs.push(std::array::from_fn(|k| (x[k] as f32).clamp(d[k].0 as f32, d[k].1 as f32)));
            targets.push(std::array::from_fn(|k| {
                let u = rng.uniform() as f32;
                match k {
                    0 => 0.05 + 0.9 * u,
                    1..=3 => 3.0 * u - 1.5,
                    4..=6 => 0.01 + u,
                    _ => 0.3 * u,
                }
            }));
        }
        let info = ShardInfo { source: "shard-test".to_string(), seed, command: command.to_string(), generated_at: 1, fiber_model: None };
        Shard { inputs, targets, fit_error: (0..n).map(|i| i as f32 * 1e-3).collect(), maps: None, info }
    }

    #[test]
    fn the_test_shard_is_valid() {
        let s = test_shard(500, 7, "test");
        assert_eq!(s, test_shard(500, 7, "test"));
        for t in &s.targets {
            crate::aggregated::domain::check_outputs(&t.map(|v| v as f64)).unwrap();
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("bcsdf-shard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn a_dataset_comes_from_one_fiber_model() {
        let with = |name: &str, model: Option<&str>| {
            let path = tmp(name);
            let mut s = test_shard(8, 5, "models");
            s.info.fiber_model = model.map(str::to_string);
            write_shard(&path, &s).unwrap();
            assert_eq!(read_shard(&path).unwrap().info.fiber_model.as_deref(), model, "round trip");
            path
        };
        let (a, a2, b, old) = (with("fm_a.safetensors", Some("aaaa")), with("fm_a2.safetensors", Some("aaaa")), with("fm_b.safetensors", Some("bbbb")), with("fm_none.safetensors", None));
        assert_eq!(read_shards(&[a.clone(), a2]).unwrap().info.fiber_model.as_deref(), Some("aaaa"));
        // A shard that does not say (written before the fingerprint) leaves the set unknown.
        assert_eq!(read_shards(&[a.clone(), old]).unwrap().info.fiber_model, None);
        let e = read_shards(&[a, b.clone()]).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("dataset shard {}: simulated with single-fiber model bbbb, the shards before it with aaaa: a dataset must come from one model (regenerate the older shards)", b.display())
        );
    }

    #[test]
    fn round_trip() {
        let path = tmp("round_trip.safetensors");
        let s = test_shard(64, 3, "round trip");
        write_shard(&path, &s).unwrap();
        let r = read_shard(&path).unwrap();
        assert_eq!(r, s);
        let both = read_shards(&[path.clone(), path.clone()]).unwrap();
        assert_eq!(both.len(), 128);
        std::fs::remove_file(&path).unwrap();
    }

    /// A version 2 shard: `test_shard` with a map per pair on an 18 × 36 grid.
    fn test_shard_with_maps(n: usize, seed: u64) -> Shard {
        let mut s = test_shard(n, seed, "maps");
        let (n_theta, n_phi) = (18, 36);
        let mut rng = Rng::new(seed ^ 99);
        let data = (0..n)
            .flat_map(|_| {
                let full: Vec<f64> = (0..n_theta * n_phi).map(|_| rng.uniform().powi(4) * 3.0).collect();
                ShardMaps::half_of(n_theta, n_phi, &full)
            })
            .collect();
        s.maps = Some(ShardMaps { n_theta, n_phi, data });
        s
    }

    #[test]
    fn maps_round_trip_in_f16_and_version_1_is_refused() {
        let path = tmp("maps.safetensors");
        let s = test_shard_with_maps(10, 5);
        write_shard(&path, &s).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (_, h) = SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!(h.metadata().as_ref().unwrap()["version"], "2");
        // Values were already f16-rounded by `half_of`, so they come back bit for bit.
        let r = read_shard(&path).unwrap();
        assert_eq!(r, s);
        assert_eq!(r.maps.as_ref().unwrap().row(3).len(), 18 * 18);
        // Concatenation keeps maps only where every shard has them.
        let mapless = tmp("mapless.safetensors");
        write_shard(&mapless, &test_shard(4, 1, "no maps")).unwrap();
        assert!(read_shard(&mapless).unwrap().maps.is_none());
        assert_eq!(read_shards(&[path.clone(), path.clone()]).unwrap().maps.unwrap().data.len(), 2 * 10 * 18 * 18);
        assert!(read_shards(&[path.clone(), mapless.clone()]).unwrap().maps.is_none());
        // A version 1 file says how to regenerate it.
        let v1 = tmp("v1.safetensors");
        let mut m = good_meta();
        m.insert("version".into(), "1".into());
        let t = test_shard(2, 1, "v1");
        write_raw(&v1, vec![
            ("inputs", Dtype::F32, vec![2, 13], f32_bytes(t.inputs.iter().flatten().copied())),
            ("targets", Dtype::F32, vec![2, 15], f32_bytes(t.targets.iter().flatten().copied())),
            ("fit_error", Dtype::F32, vec![2], f32_bytes(t.fit_error.iter().copied())),
        ], m);
        assert_eq!(
            read_shard(&v1).unwrap_err().to_string(),
            format!(
                "dataset shard {}: metadata: version 1 shards are no longer read: they were simulated on the fiber model before \
                 its escape factor and carry no maps; regenerate the dataset with `cargo run --release -p simulator -- dataset` (data/README.md)",
                v1.display()
            )
        );
        std::fs::remove_file(&mapless).unwrap();
        // half_of keeps the φ ≥ 0 half and rounds to f16 (relative 2⁻¹¹ at most in the normal range).
        let full: Vec<f64> = (0..2 * 4).map(|k| 0.1 + k as f64 / 3.0).collect();
        let h = ShardMaps::half_of(2, 4, &full);
        for (i, &(t, p)) in [(0, 2), (0, 3), (1, 2), (1, 3)].iter().enumerate() {
            let x = full[t * 4 + p];
            assert!(((h[i] as f64 - x) / x).abs() <= 1.0 / 2048.0, "{} vs {x}", h[i]);
        }
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(&v1).unwrap();
    }

    #[test]
    fn bad_maps_are_refused_with_a_clear_message() {
        let path = tmp("bad-maps.safetensors");
        let shown = path.display().to_string();
        let s = test_shard_with_maps(3, 2);
        let base = || -> (Vec<(&str, Dtype, Vec<usize>, Vec<u8>)>, HashMap<String, String>) {
            let t = vec![
                ("inputs", Dtype::F32, vec![3, 13], f32_bytes(s.inputs.iter().flatten().copied())),
                ("targets", Dtype::F32, vec![3, 15], f32_bytes(s.targets.iter().flatten().copied())),
                ("fit_error", Dtype::F32, vec![3], f32_bytes(s.fit_error.iter().copied())),
            ];
            let mut m = good_meta();
            m.insert("version".into(), "2".into());
            m.insert("map_grid".into(), r#"{"n_theta":18,"n_phi":36}"#.into());
            (t, m)
        };
        let f16s = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|&x| half::f16::from_f32(x).to_le_bytes()).collect() };
        let maps = s.maps.as_ref().unwrap().data.clone();
        let (mut t, m) = base();
        write_raw(&path, t.clone(), m.clone());
        assert_eq!(read_shard(&path).unwrap_err().to_string(), format!("dataset shard {shown}: tensor `maps` is missing"));
        t.push(("maps", Dtype::F32, vec![3, 18, 18], f32_bytes(maps.iter().copied())));
        write_raw(&path, t, m.clone());
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: tensor `maps` has dtype F32, expected F16")
        );
        let (mut t, _) = base();
        t.push(("maps", Dtype::F16, vec![3, 18, 18], f16s(&maps)));
        let (_, mut odd) = base();
        odd.insert("map_grid".into(), r#"{"n_theta":18,"n_phi":35}"#.into());
        write_raw(&path, t.clone(), odd);
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: metadata: `map_grid` n_phi = 35 is odd; the stored half needs an even count")
        );
        let (_, mut other) = base();
        other.insert("map_grid".into(), r#"{"n_theta":9,"n_phi":36}"#.into());
        write_raw(&path, t, other);
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!(
                "dataset shard {shown}: tensor `maps` has shape [3, 18, 18], expected [3, 9, 18] (one half map per row of `inputs`, as `map_grid` says)"
            )
        );
        let mut nan = maps.clone();
        nan[18 * 18 + 5] = f32::NAN;
        let (mut t, m) = base();
        t.push(("maps", Dtype::F16, vec![3, 18, 18], f16s(&nan)));
        write_raw(&path, t, m);
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: map of row 1, bin 5 is NaN, not a finite non-negative radiance")
        );
        let (t, mut m) = base();
        m.insert("version".into(), "3".into());
        write_raw(&path, t, m);
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: metadata: version is `3`, this reader understands version 2")
        );
        std::fs::remove_file(&path).unwrap();
    }

    fn write_raw(path: &Path, tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)>, meta: HashMap<String, String>) {
        let views: Vec<(&str, TensorView<'_>)> =
            tensors.iter().map(|(n, d, s, b)| (*n, TensorView::new(*d, s.clone(), b).unwrap())).collect();
        std::fs::write(path, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
    }

    fn good_meta() -> HashMap<String, String> {
        // A file of its own per call: tests run in parallel threads of one process, and the
        // atomic write's temporary name is per process.
        static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let k = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = tmp(&format!("meta-{k}.safetensors"));
        write_shard(&path, &test_shard(2, 1, "m")).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (_, h) = SafeTensors::read_metadata(&bytes).unwrap();
        h.metadata().clone().unwrap()
    }

    #[test]
    fn bad_shards_are_refused_with_a_clear_message() {
        let path = tmp("bad.safetensors");
        let s = test_shard(4, 1, "bad");
        let inp = f32_bytes(s.inputs.iter().flatten().copied());
        let tgt = f32_bytes(s.targets.iter().flatten().copied());
        let fit = f32_bytes(s.fit_error.iter().copied());
        let shown = path.display().to_string();

        write_raw(&path, vec![("inputs", Dtype::F32, vec![4, 13], inp.clone())], good_meta());
        assert_eq!(read_shard(&path).unwrap_err().to_string(), format!("dataset shard {shown}: tensor `targets` is missing"));

        let f64s: Vec<u8> = s.inputs.iter().flatten().flat_map(|&v| (v as f64).to_le_bytes()).collect();
        write_raw(
            &path,
            vec![("inputs", Dtype::F64, vec![4, 13], f64s), ("targets", Dtype::F32, vec![4, 15], tgt.clone())],
            good_meta(),
        );
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: tensor `inputs` has dtype F64, expected F32")
        );

        write_raw(
            &path,
            vec![
                ("inputs", Dtype::F32, vec![4, 13], inp.clone()),
                ("targets", Dtype::F32, vec![4, 15], tgt.clone()),
                ("fit_error", Dtype::F32, vec![2, 2], fit.clone()),
            ],
            good_meta(),
        );
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: tensor `fit_error` has shape [2, 2], expected [n]")
        );

        let mut bad = s.clone();
        bad.targets[2][4] = f32::NAN;
        let tgt_nan = f32_bytes(bad.targets.iter().flatten().copied());
        write_raw(
            &path,
            vec![
                ("inputs", Dtype::F32, vec![4, 13], inp.clone()),
                ("targets", Dtype::F32, vec![4, 15], tgt_nan),
                ("fit_error", Dtype::F32, vec![4], fit.clone()),
            ],
            good_meta(),
        );
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: tensor `targets` row 2 column `beta_t` is NaN, which is not finite")
        );

        let mut bad = s.clone();
        bad.targets[1][0] = 1.5;
        write_shard(&path, &bad).unwrap();
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: target row 1 `u` = 1.5 is invalid: u must lie in (0, 1)")
        );

        let mut bad = s.clone();
        bad.inputs[3][1] = 2.5;
        write_shard(&path, &bad).unwrap();
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: input row 3 `eta` = 2.5 is outside the domain [1.4, 1.7]")
        );

        let mut meta = good_meta();
        meta.insert("version".into(), "9".into());
        write_raw(&path, vec![("inputs", Dtype::F32, vec![4, 13], inp.clone())], meta);
        assert_eq!(
            read_shard(&path).unwrap_err().to_string(),
            format!("dataset shard {shown}: metadata: version is `9`, this reader understands version 2")
        );

        std::fs::write(&path, b"not a safetensors file").unwrap();
        assert!(read_shard(&path).unwrap_err().to_string().starts_with(&format!("dataset shard {shown}: not a safetensors file")));
        std::fs::remove_file(&path).unwrap();

        let missing = tmp("does-not-exist.safetensors");
        assert!(read_shard(&missing).unwrap_err().to_string().starts_with("dataset shard"));
        assert_eq!(read_shards(&[]).unwrap_err().to_string(), "no dataset shards given");
    }
}
