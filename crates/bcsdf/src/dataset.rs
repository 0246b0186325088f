//! File layout of the training pairs (13 inputs → 15 outputs) shared by the simulator (writer) and
//! the trainer (reader), plus a smooth synthetic generator used by tests and by the placeholder
//! default model until the simulator's dataset exists.
//!
//! # Shard format (`furlod-aggregated-dataset`, version 1)
//!
//! One shard is one [safetensors](https://github.com/huggingface/safetensors) file with
//!
//! | tensor      | dtype | shape     | meaning                                                        |
//! |-------------|-------|-----------|----------------------------------------------------------------|
//! | `inputs`    | F32   | `[n, 13]` | network inputs in [`INPUT_NAMES`] order, physical units (rad)   |
//! | `targets`   | F32   | `[n, 15]` | fitted outputs in [`OUTPUT_NAMES`] order, decoded, physical units |
//! | `fit_error` | F32   | `[n]`     | the fit's own error against its RDM (≥ 0; 0 for synthetic data) |
//!
//! and the string metadata map
//!
//! | key            | value                                                                  |
//! |----------------|------------------------------------------------------------------------|
//! | `format`       | `furlod-aggregated-dataset`                                            |
//! | `version`      | `1`                                                                    |
//! | `input_names`  | JSON array, must equal [`INPUT_NAMES`]                                 |
//! | `output_names` | JSON array, must equal [`OUTPUT_NAMES`]                                |
//! | `domain`       | JSON array of 13 `[min, max]` pairs, must equal [`input_domain`]       |
//! | `source`       | free text: `synthetic-v1` for [`synthetic_shard`], `simulator ...` otherwise |
//! | `seed`         | the generator seed                                                     |
//! | `command`      | the command line that produced the shard                               |
//! | `generated_at` | Unix seconds (UTC) when the shard was written                          |
//!
//! [`read_shard`] checks all of it and refuses a shard with a message naming the problem: a missing
//! tensor, a wrong dtype or shape, a non-finite value, an input outside the domain, a target outside
//! its valid range, a wrong format or version, mismatched names.

use crate::aggregated::{
    AggregatedOutputs, INPUT_COUNT, INPUT_NAMES, N_DOMAIN, OUTPUT_COUNT, OUTPUT_NAMES, RHO_DOMAIN, THETA_I_DOMAIN,
};
use crate::params::PARAM_SPECS;
use crate::sampling::Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// `format` metadata value of a shard.
pub const FORMAT_NAME: &str = "furlod-aggregated-dataset";
/// `version` metadata value this code reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// `source` metadata of [`synthetic_shard`].
pub const SYNTHETIC_SOURCE: &str = "synthetic-v1";

/// The inclusive domain of each network input, in [`INPUT_NAMES`] order: the ten fiber parameters'
/// training domains, then ρ, N and θ_i.
pub const fn input_domain() -> [(f64, f64); INPUT_COUNT] {
    let mut d = [(0.0, 0.0); INPUT_COUNT];
    let mut i = 0;
    while i < PARAM_SPECS.len() {
        d[i] = PARAM_SPECS[i].domain;
        i += 1;
    }
    d[10] = RHO_DOMAIN;
    d[11] = N_DOMAIN;
    d[12] = THETA_I_DOMAIN;
    d
}

/// The scale on which the network sees one input: the value and its domain bounds are mapped by
/// [`InputScale::apply`] first, then affinely onto [−1, 1] ([`normalise_inputs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputScale {
    /// `x` itself.
    Linear,
    /// `ln x` (domain minimum must be > 0).
    Log,
    /// `x^(1/3)` (domain minimum must be ≥ 0). For the absorption coefficients: a many-bounce
    /// bundle's albedo changes most within the first percent of the absorption range, which a
    /// linear scale squeezes into a sliver of [−1, 1]; the cube root spreads it (σ = σ_max·10⁻²
    /// sits at 21 % of the range instead of 1 %) while, unlike a log, keeping σ = 0 finite.
    CubeRoot,
}

impl InputScale {
    /// All scales, in the order of their [`code`](Self::code).
    pub const ALL: [InputScale; 3] = [InputScale::Linear, InputScale::Log, InputScale::CubeRoot];

    /// The value stored in a weights file's `norm.input_scale` tensor.
    pub fn code(self) -> f32 {
        match self {
            InputScale::Linear => 0.0,
            InputScale::Log => 1.0,
            InputScale::CubeRoot => 2.0,
        }
    }

    /// The scale of a stored code; `None` for anything but exactly 0, 1 or 2.
    pub fn from_code(c: f32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.code() == c)
    }

    /// Lower-case name (`linear`, `log`, `cube_root`), as written in model metadata.
    pub fn name(self) -> &'static str {
        match self {
            InputScale::Linear => "linear",
            InputScale::Log => "log",
            InputScale::CubeRoot => "cube_root",
        }
    }

    /// The scaled coordinate of a value inside the domain.
    pub fn apply(self, v: f64) -> f64 {
        match self {
            InputScale::Linear => v,
            InputScale::Log => v.ln(),
            InputScale::CubeRoot => v.cbrt(),
        }
    }

    /// Inverse of [`apply`](Self::apply).
    pub fn invert(self, s: f64) -> f64 {
        match self {
            InputScale::Linear => s,
            InputScale::Log => s.exp(),
            InputScale::CubeRoot => s * s * s,
        }
    }
}

/// The scale of each network input, in [`INPUT_NAMES`] order: cube root for the cortex and medulla
/// absorption σ_c,a, σ_m,a and the medulla scattering σ_m,s, log for the fibre count N, linear for
/// the rest. σ_m,s is included because it was measured to help: without it a lossless fibre's
/// per-hit energy at N = 512 still fell to 0.90 (crates/trainer/README.md, default model).
pub const INPUT_SCALE: [InputScale; INPUT_COUNT] = {
    use InputScale::*;
    [Linear, Linear, Linear, Linear, Linear, CubeRoot, CubeRoot, CubeRoot, Linear, Linear, Linear, Log, Linear]
};

/// Relative slack allowed when checking that an input lies in its domain (f32 rounding of the bounds).
const DOMAIN_SLACK: f64 = 1e-6;

/// Why a shard was refused.
#[derive(Debug, Error)]
pub enum DatasetError {
    #[error("dataset shard {path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("dataset shard {path}: not a safetensors file: {message}")]
    Format { path: PathBuf, message: String },
    #[error("dataset shard {path}: metadata: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("dataset shard {path}: tensor `{name}` is missing")]
    MissingTensor { path: PathBuf, name: &'static str },
    #[error("dataset shard {path}: tensor `{name}` has dtype {found}, expected F32")]
    Dtype { path: PathBuf, name: &'static str, found: String },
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
}

/// Provenance recorded in a shard's metadata.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShardInfo {
    pub source: String,
    pub seed: u64,
    pub command: String,
    /// Unix seconds (UTC).
    pub generated_at: u64,
}

/// One shard of training pairs, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct Shard {
    pub inputs: Vec<[f32; INPUT_COUNT]>,
    pub targets: Vec<[f32; OUTPUT_COUNT]>,
    pub fit_error: Vec<f32>,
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

/// The validity rule of each output, as a predicate and a description for error messages.
pub fn target_rule(k: usize) -> (fn(f64) -> bool, &'static str) {
    match k {
        0 => (|v| v > 0.0 && v < 1.0, "u must lie in (0, 1)"),
        1..=3 => (
            |v| (-std::f64::consts::FRAC_PI_2..=std::f64::consts::FRAC_PI_2).contains(&v),
            "lobe centres must lie in [-pi/2, pi/2]",
        ),
        4..=6 => (|v| v > 0.0, "lobe widths must be > 0"),
        _ => (|v| v >= 0.0, "energies and spline values must be >= 0"),
    }
}

/// Checks a decoded output vector against the rules of [`target_rule`]; returns the first violation.
pub fn check_outputs(o: &[f64; OUTPUT_COUNT]) -> Result<(), (usize, &'static str)> {
    for (k, &v) in o.iter().enumerate() {
        let (ok, rule) = target_rule(k);
        if !v.is_finite() || !ok(v) {
            return Err((k, rule));
        }
    }
    Ok(())
}

fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes a shard to `path` (via a temporary file in the same folder, then renamed).
pub fn write_shard(path: &Path, shard: &Shard) -> Result<(), DatasetError> {
    let werr = |message: String| DatasetError::Write { path: path.to_path_buf(), message };
    let n = shard.len();
    if shard.targets.len() != n || shard.fit_error.len() != n {
        return Err(werr(format!(
            "inconsistent lengths: {} inputs, {} targets, {} fit errors",
            n,
            shard.targets.len(),
            shard.fit_error.len()
        )));
    }
    let inputs = f32_bytes(shard.inputs.iter().flatten().copied());
    let targets = f32_bytes(shard.targets.iter().flatten().copied());
    let fit = f32_bytes(shard.fit_error.iter().copied());
    let tensors = vec![
        ("inputs", TensorView::new(Dtype::F32, vec![n, INPUT_COUNT], &inputs).map_err(|e| werr(e.to_string()))?),
        ("targets", TensorView::new(Dtype::F32, vec![n, OUTPUT_COUNT], &targets).map_err(|e| werr(e.to_string()))?),
        ("fit_error", TensorView::new(Dtype::F32, vec![n], &fit).map_err(|e| werr(e.to_string()))?),
    ];
    let mut meta = HashMap::new();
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
    let bytes = safetensors::serialize(tensors, Some(meta)).map_err(|e| werr(e.to_string()))?;
    write_atomic(path, &bytes).map_err(|e| werr(e.to_string()))
}

/// Writes `bytes` to a temporary sibling of `path` and renames it into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let file_name = path.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Reads and validates one shard.
pub fn read_shard(path: &Path) -> Result<Shard, DatasetError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io { path: path.to_path_buf(), source })?;
    parse_shard(path, &bytes)
}

/// Reads and validates several shards and concatenates them (provenance of the first is kept).
pub fn read_shards(paths: &[PathBuf]) -> Result<Shard, DatasetError> {
    let mut it = paths.iter();
    let first = it.next().ok_or(DatasetError::NoShards)?;
    let mut all = read_shard(first)?;
    for p in it {
        let s = read_shard(p)?;
        all.inputs.extend(s.inputs);
        all.targets.extend(s.targets);
        all.fit_error.extend(s.fit_error);
    }
    Ok(all)
}

/// Validates a shard held in memory; `path` is only used in error messages.
pub fn parse_shard(path: &Path, bytes: &[u8]) -> Result<Shard, DatasetError> {
    let p = || path.to_path_buf();
    let st = SafeTensors::deserialize(bytes).map_err(|e| DatasetError::Format { path: p(), message: e.to_string() })?;
    let (_, header) =
        SafeTensors::read_metadata(bytes).map_err(|e| DatasetError::Format { path: p(), message: e.to_string() })?;
    let empty = HashMap::new();
    let meta = header.metadata().as_ref().unwrap_or(&empty);
    let merr = |message: String| DatasetError::Metadata { path: p(), message };
    let get = |key: &str| meta.get(key).ok_or_else(|| merr(format!("key `{key}` is missing")));

    let format = get("format")?;
    if format != FORMAT_NAME {
        return Err(merr(format!("format is `{format}`, expected `{FORMAT_NAME}`")));
    }
    let version = get("version")?;
    if version.parse::<u32>().ok() != Some(FORMAT_VERSION) {
        return Err(merr(format!("version is `{version}`, this reader understands version {FORMAT_VERSION}")));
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
    let info = ShardInfo { source: get("source")?.clone(), seed, command: get("command")?.clone(), generated_at };

    let inputs = read_f32(path, &st, "inputs", Some(INPUT_COUNT))?;
    let n = inputs.len() / INPUT_COUNT;
    if n == 0 {
        return Err(DatasetError::Empty { path: p() });
    }
    let targets = read_f32(path, &st, "targets", Some(OUTPUT_COUNT))?;
    if targets.len() / OUTPUT_COUNT != n {
        return Err(DatasetError::Shape {
            path: p(),
            name: "targets",
            found: vec![targets.len() / OUTPUT_COUNT, OUTPUT_COUNT],
            expected: format!("[{n}, {OUTPUT_COUNT}] (as many rows as `inputs`)"),
        });
    }
    let fit_error = read_f32(path, &st, "fit_error", None)?;
    if fit_error.len() != n {
        return Err(DatasetError::Shape {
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
                return Err(DatasetError::NotFinite { path: p(), name: "inputs", row, column: INPUT_NAMES[k], value: v });
            }
            let (lo, hi) = domain[k];
            let slack = DOMAIN_SLACK * (hi - lo).max(1.0);
            if (v as f64) < lo - slack || (v as f64) > hi + slack {
                return Err(DatasetError::InputOutOfDomain {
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
                return Err(DatasetError::NotFinite {
                    path: p(),
                    name: "targets",
                    row,
                    column: OUTPUT_NAMES[k],
                    value: v,
                });
            }
            let (ok, rule) = target_rule(k);
            if !ok(v as f64) {
                return Err(DatasetError::InvalidTarget { path: p(), row, column: OUTPUT_NAMES[k], value: v, rule });
            }
            a[k] = v;
        }
        rows_out.push(a);
    }
    for (row, &v) in fit_error.iter().enumerate() {
        if !v.is_finite() {
            return Err(DatasetError::NotFinite { path: p(), name: "fit_error", row, column: "fit_error", value: v });
        }
        if v < 0.0 {
            return Err(DatasetError::NegativeFitError { path: p(), row, value: v });
        }
    }
    Ok(Shard { inputs: rows_in, targets: rows_out, fit_error, info })
}

fn read_f32(path: &Path, st: &SafeTensors<'_>, name: &'static str, cols: Option<usize>) -> Result<Vec<f32>, DatasetError> {
    let t = st.tensor(name).map_err(|_| DatasetError::MissingTensor { path: path.to_path_buf(), name })?;
    if t.dtype() != Dtype::F32 {
        return Err(DatasetError::Dtype { path: path.to_path_buf(), name, found: format!("{:?}", t.dtype()) });
    }
    let shape = t.shape().to_vec();
    let ok = match cols {
        Some(c) => shape.len() == 2 && shape[1] == c,
        None => shape.len() == 1,
    };
    if !ok {
        return Err(DatasetError::Shape {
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

/// Inputs mapped to [−1, 1] over the domain, each on its [`INPUT_SCALE`]; values outside the
/// domain are clamped first. This is the f64 reference of the kernel's normalisation.
pub fn normalise_inputs(x: &[f64; INPUT_COUNT]) -> [f64; INPUT_COUNT] {
    normalise_inputs_with(x, &INPUT_SCALE)
}

/// [`normalise_inputs`] with given scales (e.g. those a weights file records, which may differ from
/// this build's [`INPUT_SCALE`]).
pub fn normalise_inputs_with(x: &[f64; INPUT_COUNT], scale: &[InputScale; INPUT_COUNT]) -> [f64; INPUT_COUNT] {
    let d = input_domain();
    let mut z = [0.0; INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        let (lo, hi) = d[k];
        let s = scale[k];
        let (v, lo, hi) = (s.apply(x[k].clamp(lo, hi)), s.apply(lo), s.apply(hi));
        z[k] = 2.0 * (v - lo) / (hi - lo) - 1.0;
    }
    z
}

/// Draws one input vector uniformly in each input's scaled coordinate ([`INPUT_SCALE`]): N
/// log-uniformly, σ_c,a, σ_m,a and σ_m,s as σ_max·u³, the rest uniformly. Uniform in the space the network
/// sees, so tests and the parity check cover the low-absorption end as densely as the rest.
pub fn sample_input(rng: &mut Rng) -> [f64; INPUT_COUNT] {
    let d = input_domain();
    let mut x = [0.0; INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        let (lo, hi) = d[k];
        let s = INPUT_SCALE[k];
        let u = rng.uniform();
        let (slo, shi) = (s.apply(lo), s.apply(hi));
        x[k] = s.invert(slo + u * (shi - slo)).clamp(lo, hi);
    }
    x
}

fn sigmoid(t: f64) -> f64 {
    1.0 / (1.0 + (-t).exp())
}

/// A smooth, deterministic stand-in for the simulator's fitted outputs: valid by construction and
/// loosely shaped like the physics (u falls with density and fibre count, t/b lobes near ±π/2, the m
/// lobe follows −θ_i, energies below 1 in total, the spline decreasing from back to front). It
/// carries no physical meaning; it exists so the trainer and kernel can be built and tested before
/// the real dataset exists.
pub fn synthetic_outputs(x: &[f64; INPUT_COUNT]) -> AggregatedOutputs {
    // Its own fixed coordinates (linear, N on a log scale), not the network's INPUT_SCALE, so the
    // `synthetic-v1` function stays the same whatever scale the network is given.
    const SYNTHETIC_SCALE: [InputScale; INPUT_COUNT] = {
        use InputScale::*;
        [Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Linear, Log, Linear]
    };
    let z = normalise_inputs_with(x, &SYNTHETIC_SCALE);
    let (kappa, eta, alpha, beta_m, beta_n, sca, sma, sms, g, l, rho, n, ti) =
        (z[0], z[1], z[2], z[3], z[4], z[5], z[6], z[7], z[8], z[9], z[10], z[11], z[12]);
    let theta_i = x[12];
    let u = sigmoid(-0.3 - 1.2 * rho - 1.6 * n + 0.3 * (kappa * sms).sin() + 0.2 * l);
    let theta_t = 1.25 + 0.18 * (0.8 * ti + 0.3 * alpha + 0.2 * beta_m).tanh();
    let theta_b = -1.25 + 0.18 * (0.8 * ti - 0.3 * alpha - 0.2 * beta_m).tanh();
    let theta_m = (-0.8 * theta_i.sin() + 0.15 * alpha - 0.1 * eta).clamp(-1.2, 1.2);
    let beta_t = (-1.6 + 0.4 * beta_m + 0.2 * rho + 0.1 * (n * ti).cos()).exp();
    let beta_m_ext = (-0.6 + 0.3 * beta_n + 0.3 * rho + 0.2 * n).exp();
    let beta_b = (-1.6 + 0.4 * beta_m + 0.2 * rho - 0.1 * (n * ti).sin()).exp();
    // Energy left after the inherited lobes, reduced by absorption.
    let absorb = (-(0.9 * (sca + 1.0) + 0.4 * (sma + 1.0)) * (0.6 + 0.4 * (n + 1.0))).exp();
    let budget = (1.0 - u) * 0.85 * absorb;
    let wt = (0.6 * ti + 0.2 * g).exp();
    let wm = (0.8 + 0.3 * sms - 0.2 * ti * ti).exp();
    let wb = (-0.6 * ti - 0.2 * g).exp();
    let wsum = wt + wm + wb;
    let (a_t, a_m, a_b) = (budget * wt / wsum, budget * wm / wsum, budget * wb / wsum);
    // Spline control values at φ = −π … 0 (y4 = back), decreasing towards the front.
    let fwd = 0.5 + 0.3 * g + 0.1 * beta_n;
    let mut y = [0.0; 5];
    for (k, yk) in y.iter_mut().enumerate() {
        let s = (4 - k) as f64 / 4.0; // 1 at the front (k = 0), 0 at the back
        *yk = (0.2 - fwd * s * (1.2 + 0.2 * rho) + 0.05 * (s * 3.0 + kappa).sin()).exp() / std::f64::consts::TAU;
    }
    AggregatedOutputs {
        u,
        theta_t,
        theta_m,
        theta_b,
        beta_t,
        beta_m: beta_m_ext,
        beta_b,
        a_t,
        a_m,
        a_b,
        y,
    }
}

/// `n` synthetic pairs: inputs drawn with [`sample_input`] from `seed`, plus the domain's corners
/// of θ_i, ρ and N every 16th row so edges are covered; targets from [`synthetic_outputs`];
/// `fit_error` 0.
pub fn synthetic_shard(n: usize, seed: u64, command: &str) -> Shard {
    let mut rng = Rng::new(seed);
    let d = input_domain();
    let mut inputs = Vec::with_capacity(n);
    let mut targets = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = sample_input(&mut rng);
        if i % 16 == 15 {
            let c = rng.below(8);
            for (bit, k) in [10usize, 11, 12].into_iter().enumerate() {
                x[k] = if (c >> bit) & 1 == 1 { d[k].1 } else { d[k].0 };
            }
        }
        let y = synthetic_outputs(&x).to_array();
        let mut xi = [0f32; INPUT_COUNT];
        for k in 0..INPUT_COUNT {
            // Round into the domain so f32 conversion never steps outside it.
            xi[k] = (x[k] as f32).clamp(d[k].0 as f32, d[k].1 as f32);
        }
        let mut yo = [0f32; OUTPUT_COUNT];
        for k in 0..OUTPUT_COUNT {
            yo[k] = y[k] as f32;
        }
        inputs.push(xi);
        targets.push(yo);
    }
    let generated_at =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    Shard {
        inputs,
        targets,
        fit_error: vec![0.0; n],
        info: ShardInfo { source: SYNTHETIC_SOURCE.to_string(), seed, command: command.to_string(), generated_at },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("bcsdf-dataset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn synthetic_targets_are_valid_and_deterministic() {
        let a = synthetic_shard(500, 7, "test");
        let b = synthetic_shard(500, 7, "test");
        assert_eq!(a.inputs, b.inputs);
        assert_eq!(a.targets, b.targets);
        for t in &a.targets {
            let o: [f64; OUTPUT_COUNT] = t.map(|v| v as f64);
            check_outputs(&o).unwrap();
            assert!(o[7] + o[8] + o[9] < 1.0);
        }
    }

    #[test]
    fn input_scales_map_the_domain_onto_the_unit_interval() {
        let d = input_domain();
        let lo = normalise_inputs(&d.map(|p| p.0));
        let hi = normalise_inputs(&d.map(|p| p.1));
        for k in 0..INPUT_COUNT {
            assert!((lo[k] + 1.0).abs() < 1e-12 && (hi[k] - 1.0).abs() < 1e-12, "{}: {} {}", INPUT_NAMES[k], lo[k], hi[k]);
        }
        // The absorption inputs' first percent gets a fifth of the range (cube root), not 1 %.
        let mut x = d.map(|p| p.0);
        for k in [5, 6] {
            assert_eq!(INPUT_SCALE[k], InputScale::CubeRoot);
            x[k] = 0.01 * d[k].1;
        }
        let z = normalise_inputs(&x);
        for k in [5, 6] {
            assert!((z[k] - (2.0 * 0.01f64.cbrt() - 1.0)).abs() < 1e-12, "{}: {}", INPUT_NAMES[k], z[k]);
        }
        for s in InputScale::ALL {
            assert_eq!(InputScale::from_code(s.code()), Some(s));
            for v in [0.5, 1.0, 3.7] {
                assert!((s.invert(s.apply(v)) - v).abs() < 1e-12, "{s:?} {v}");
            }
        }
        assert_eq!(InputScale::from_code(3.0), None);
        assert_eq!(InputScale::from_code(0.5), None);
        assert_eq!(InputScale::from_code(f32::NAN), None);
        // Sampling is uniform in the scaled coordinate: about 21.5 % of the draws of σ_c,a fall
        // below σ_max/100 (cbrt 0.01), and every draw stays inside the domain.
        let mut rng = Rng::new(5);
        let n = 20_000;
        let mut below = 0;
        for _ in 0..n {
            let x = sample_input(&mut rng);
            for k in 0..INPUT_COUNT {
                assert!(x[k] >= d[k].0 && x[k] <= d[k].1, "{}: {}", INPUT_NAMES[k], x[k]);
            }
            below += usize::from(x[5] < 0.01 * d[5].1);
        }
        let frac = below as f64 / n as f64;
        assert!((frac - 0.01f64.cbrt()).abs() < 0.02, "fraction below 1 % of σ_max: {frac}");
    }

    #[test]
    fn round_trip() {
        let path = tmp("round_trip.safetensors");
        let s = synthetic_shard(64, 3, "round trip");
        write_shard(&path, &s).unwrap();
        let r = read_shard(&path).unwrap();
        assert_eq!(r, s);
        let both = read_shards(&[path.clone(), path.clone()]).unwrap();
        assert_eq!(both.len(), 128);
        std::fs::remove_file(&path).unwrap();
    }

    fn write_raw(path: &Path, tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)>, meta: HashMap<String, String>) {
        let views: Vec<(&str, TensorView<'_>)> =
            tensors.iter().map(|(n, d, s, b)| (*n, TensorView::new(*d, s.clone(), b).unwrap())).collect();
        std::fs::write(path, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
    }

    fn good_meta() -> HashMap<String, String> {
        let path = tmp("meta.safetensors");
        write_shard(&path, &synthetic_shard(2, 1, "m")).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let (_, h) = SafeTensors::read_metadata(&bytes).unwrap();
        h.metadata().clone().unwrap()
    }

    #[test]
    fn bad_shards_are_refused_with_a_clear_message() {
        let path = tmp("bad.safetensors");
        let s = synthetic_shard(4, 1, "bad");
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
            format!("dataset shard {shown}: metadata: version is `9`, this reader understands version 1")
        );

        std::fs::write(&path, b"not a safetensors file").unwrap();
        assert!(read_shard(&path).unwrap_err().to_string().starts_with(&format!("dataset shard {shown}: not a safetensors file")));
        std::fs::remove_file(&path).unwrap();

        let missing = tmp("does-not-exist.safetensors");
        assert!(read_shard(&missing).unwrap_err().to_string().starts_with("dataset shard"));
        assert_eq!(read_shards(&[]).unwrap_err().to_string(), "no dataset shards given");
    }
}
