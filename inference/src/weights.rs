//! The weights file: what the trainer writes and the kernel loads (`furlod-aggregated-mlp`,
//! version 2: the tensors, the forward pass and the metadata are specified in `docs/formats.md`).
//!
//! Invariant: [`Weights::from_bytes`] refuses, with a message naming the tensor or key, any file
//! whose format, version, architecture, names, encodings, shapes or values this build does not
//! expect, so every loaded model decodes to finite, valid outputs.

#![allow(clippy::needless_range_loop)]

use bcsdf::aggregated::{INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT, OUTPUT_NAMES};
pub use bcsdf::aggregated::domain::InputScale;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use thiserror::Error;

/// Hidden layer width.
pub const HIDDEN: usize = 50;
/// `format` metadata value.
pub const FORMAT_NAME: &str = "furlod-aggregated-mlp";
/// `version` metadata value this code reads and writes. Older versions are refused, not converted
/// ([`WeightsError::UnsupportedVersion`]): version 1 had a boolean `norm.input_log` tensor instead
/// of `norm.input_scale` (a network trained on linear absorption inputs would be fed cube-rooted
/// ones); version 2 has this version's layout, but its networks learned bundles of the fiber model
/// before the escape factor and the mean medulla absorption (medulla tables version 1), whose
/// scattered lobes are up to a third brighter, so their predictions no longer match the fibers
/// they are rendered with.
pub const FORMAT_VERSION: u32 = 3;
/// `architecture` metadata value.
pub const ARCHITECTURE: &str = "13-50-50-15";
/// `weight_layout` metadata value.
pub const WEIGHT_LAYOUT: &str = "d_in,d_out";

/// How each output is encoded for the network (and decoded by the kernel).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// `t = ln(u / (1 − u))`, decoded with the logistic function.
    Logit,
    /// `t = θ / (π/2)`, decoded by clamping to [−1, 1] and scaling.
    Angle,
    /// `t = ln(max(v, 1e-8))`, decoded with `exp`.
    Log,
}

impl Encoding {
    pub fn name(self) -> &'static str {
        match self {
            Encoding::Logit => "logit",
            Encoding::Angle => "angle",
            Encoding::Log => "log",
        }
    }
}

/// Per-output encoding in [`OUTPUT_NAMES`] order.
pub const OUTPUT_ENCODING: [Encoding; OUTPUT_COUNT] = {
    use Encoding::*;
    [Logit, Angle, Angle, Angle, Log, Log, Log, Log, Log, Log, Log, Log, Log, Log, Log]
};

/// Bound of the logit before the logistic function (keeps u strictly inside (0, 1) in f32).
pub const LOGIT_LIMIT: f64 = 15.0;
/// Smallest value a log-encoded output decodes to (also the floor used when encoding zeros).
pub const LOG_FLOOR: f64 = 1e-8;
/// Largest log-encoded value (e^4 ≈ 54.6).
pub const LOG_MAX: f64 = 4.0;

/// Tensor names and shapes of a weights file, in file order.
pub const TENSORS: [(&str, &[usize]); 11] = [
    ("l1.weight", &[INPUT_COUNT, HIDDEN]),
    ("l1.bias", &[HIDDEN]),
    ("l2.weight", &[HIDDEN, HIDDEN]),
    ("l2.bias", &[HIDDEN]),
    ("l3.weight", &[HIDDEN, OUTPUT_COUNT]),
    ("l3.bias", &[OUTPUT_COUNT]),
    ("norm.input_min", &[INPUT_COUNT]),
    ("norm.input_max", &[INPUT_COUNT]),
    ("norm.input_scale", &[INPUT_COUNT]),
    ("norm.output_mean", &[OUTPUT_COUNT]),
    ("norm.output_std", &[OUTPUT_COUNT]),
];

/// Why a weights file was refused.
#[derive(Debug, Error, PartialEq)]
pub enum WeightsError {
    #[error("weights file: not a safetensors file: {0}")]
    Format(String),
    #[error("weights file: metadata key `{0}` is missing")]
    MissingMetadata(&'static str),
    #[error("weights file: metadata `{key}` is `{found}`, expected {expected}")]
    BadMetadata { key: &'static str, found: String, expected: String },
    #[error("weights file: tensor `{0}` is missing")]
    MissingTensor(&'static str),
    #[error("weights file: unexpected tensor `{0}`")]
    UnexpectedTensor(String),
    #[error("weights file: tensor `{name}` has dtype {found}, expected F32")]
    Dtype { name: &'static str, found: String },
    #[error("weights file: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    Shape { name: &'static str, found: Vec<usize>, expected: Vec<usize> },
    #[error("weights file: tensor `{name}` element {index} is {value}, which is not finite")]
    NotFinite { name: &'static str, index: usize, value: f32 },
    #[error("weights file: {0}")]
    Invalid(String),
    #[error("weights file: format version {version} is no longer supported (this build reads version {FORMAT_VERSION}; {why}); retrain the model with the current trainer (trainer/README.md)")]
    UnsupportedVersion { version: String, why: &'static str },
    #[error("weights file: cannot serialise: {0}")]
    Serialise(String),
}

/// The contents of a weights file, validated, in the file's own layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// `[d_in][d_out]` row-major.
    pub l1_weight: Vec<f32>,
    pub l1_bias: Vec<f32>,
    pub l2_weight: Vec<f32>,
    pub l2_bias: Vec<f32>,
    pub l3_weight: Vec<f32>,
    pub l3_bias: Vec<f32>,
    pub input_min: [f32; INPUT_COUNT],
    pub input_max: [f32; INPUT_COUNT],
    /// The scale each input is seen on.
    pub input_scale: [InputScale; INPUT_COUNT],
    pub output_mean: [f32; OUTPUT_COUNT],
    pub output_std: [f32; OUTPUT_COUNT],
    pub leaky_relu_slope: f32,
    /// Every metadata entry (the mandatory ones included).
    pub metadata: BTreeMap<String, String>,
}

fn json(v: &[&str]) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// Decodes `norm.input_scale`, refusing any code but 0, 1 or 2 with the input's name.
fn input_scales(codes: &[f32; INPUT_COUNT]) -> Result<[InputScale; INPUT_COUNT], WeightsError> {
    let mut out = [InputScale::Linear; INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        out[k] = InputScale::from_code(codes[k]).ok_or_else(|| {
            WeightsError::Invalid(format!(
                "input `{}`: norm.input_scale is {}, expected 0 (linear), 1 (log) or 2 (cube root)",
                INPUT_NAMES[k], codes[k]
            ))
        })?;
    }
    Ok(out)
}

fn encoding_names() -> Vec<&'static str> {
    OUTPUT_ENCODING.iter().map(|e| e.name()).collect()
}

impl Weights {
    /// Parses and validates a weights file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, WeightsError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| WeightsError::Format(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| WeightsError::Format(e.to_string()))?;
        let meta: BTreeMap<String, String> =
            header.metadata().clone().unwrap_or_default().into_iter().collect();
        let get = |k: &'static str| meta.get(k).ok_or(WeightsError::MissingMetadata(k));
        let expect = |k: &'static str, want: &str| -> Result<(), WeightsError> {
            let found = get(k)?;
            if found != want {
                return Err(WeightsError::BadMetadata { key: k, found: found.clone(), expected: format!("`{want}`") });
            }
            Ok(())
        };
        expect("format", FORMAT_NAME)?;
        let why = match get("version")?.as_str() {
            "1" => Some("its `norm.input_scale` replaces `norm.input_log`"),
            "2" => Some("version 2 models learned bundles of the fiber model before its escape factor (medulla tables version 1)"),
            _ => None,
        };
        if let Some(why) = why {
            return Err(WeightsError::UnsupportedVersion { version: get("version")?.clone(), why });
        }
        expect("version", &FORMAT_VERSION.to_string())?;
        expect("architecture", ARCHITECTURE)?;
        expect("activation", "leaky_relu")?;
        expect("weight_layout", WEIGHT_LAYOUT)?;
        expect("input_names", &json(&INPUT_NAMES))?;
        expect("output_names", &json(&OUTPUT_NAMES))?;
        expect("output_encoding", &json(&encoding_names()))?;
        let slope_s = get("leaky_relu_slope")?;
        let slope: f32 = slope_s.parse().map_err(|_| WeightsError::BadMetadata {
            key: "leaky_relu_slope",
            found: slope_s.clone(),
            expected: "a number in [0, 1)".into(),
        })?;
        if !(0.0..1.0).contains(&slope) {
            return Err(WeightsError::BadMetadata {
                key: "leaky_relu_slope",
                found: slope_s.clone(),
                expected: "a number in [0, 1)".into(),
            });
        }

        for name in st.names() {
            if !TENSORS.iter().any(|(n, _)| *n == name) {
                return Err(WeightsError::UnexpectedTensor(name.to_string()));
            }
        }
        let mut data: HashMap<&'static str, Vec<f32>> = HashMap::new();
        for (name, shape) in TENSORS {
            let t = st.tensor(name).map_err(|_| WeightsError::MissingTensor(name))?;
            if t.dtype() != Dtype::F32 {
                return Err(WeightsError::Dtype { name, found: format!("{:?}", t.dtype()) });
            }
            if t.shape() != shape {
                return Err(WeightsError::Shape { name, found: t.shape().to_vec(), expected: shape.to_vec() });
            }
            let v: Vec<f32> =
                t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(WeightsError::NotFinite { name, index, value });
            }
            data.insert(name, v);
        }
        let mut take = |n: &str| data.remove(n).unwrap_or_default();
        let arr13 = |v: Vec<f32>| -> [f32; INPUT_COUNT] { v.try_into().unwrap_or([0.0; INPUT_COUNT]) };
        let arr15 = |v: Vec<f32>| -> [f32; OUTPUT_COUNT] { v.try_into().unwrap_or([0.0; OUTPUT_COUNT]) };
        let w = Weights {
            l1_weight: take("l1.weight"),
            l1_bias: take("l1.bias"),
            l2_weight: take("l2.weight"),
            l2_bias: take("l2.bias"),
            l3_weight: take("l3.weight"),
            l3_bias: take("l3.bias"),
            input_min: arr13(take("norm.input_min")),
            input_max: arr13(take("norm.input_max")),
            input_scale: input_scales(&arr13(take("norm.input_scale")))?,
            output_mean: arr15(take("norm.output_mean")),
            output_std: arr15(take("norm.output_std")),
            leaky_relu_slope: slope,
            metadata: meta,
        };
        w.check_values()?;
        Ok(w)
    }

    /// Checks the normalisation values (bounds ordered, log inputs positive, cube-root inputs
    /// non-negative, std > 0).
    fn check_values(&self) -> Result<(), WeightsError> {
        for k in 0..INPUT_COUNT {
            let (lo, hi) = (self.input_min[k], self.input_max[k]);
            if lo >= hi {
                return Err(WeightsError::Invalid(format!(
                    "input `{}`: norm.input_min {lo} is not below norm.input_max {hi}",
                    INPUT_NAMES[k]
                )));
            }
            match self.input_scale[k] {
                InputScale::Log if lo <= 0.0 => {
                    return Err(WeightsError::Invalid(format!(
                        "input `{}` is on a log scale but norm.input_min is {lo} (must be > 0)",
                        INPUT_NAMES[k]
                    )));
                }
                InputScale::CubeRoot if lo < 0.0 => {
                    return Err(WeightsError::Invalid(format!(
                        "input `{}` is on a cube-root scale but norm.input_min is {lo} (must be ≥ 0)",
                        INPUT_NAMES[k]
                    )));
                }
                _ => {}
            }
        }
        for k in 0..OUTPUT_COUNT {
            if self.output_std[k] <= 0.0 {
                return Err(WeightsError::Invalid(format!(
                    "output `{}`: norm.output_std is {} (must be > 0)",
                    OUTPUT_NAMES[k], self.output_std[k]
                )));
            }
        }
        Ok(())
    }

    /// Serialises to a safetensors byte buffer. `extra` metadata is added to the mandatory keys
    /// (it may not override them).
    pub fn to_bytes(&self, extra: &BTreeMap<String, String>) -> Result<Vec<u8>, WeightsError> {
        self.check_values()?;
        let lens = [
            (&self.l1_weight, INPUT_COUNT * HIDDEN, "l1.weight"),
            (&self.l1_bias, HIDDEN, "l1.bias"),
            (&self.l2_weight, HIDDEN * HIDDEN, "l2.weight"),
            (&self.l2_bias, HIDDEN, "l2.bias"),
            (&self.l3_weight, HIDDEN * OUTPUT_COUNT, "l3.weight"),
            (&self.l3_bias, OUTPUT_COUNT, "l3.bias"),
        ];
        for (v, n, name) in lens {
            if v.len() != n {
                return Err(WeightsError::Serialise(format!("`{name}` has {} values, expected {n}", v.len())));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(WeightsError::Serialise(format!("`{name}` holds a non-finite value")));
            }
        }
        let scale: Vec<f32> = self.input_scale.iter().map(|s| s.code()).collect();
        let raw: Vec<Vec<u8>> = [
            &self.l1_weight[..],
            &self.l1_bias,
            &self.l2_weight,
            &self.l2_bias,
            &self.l3_weight,
            &self.l3_bias,
            &self.input_min,
            &self.input_max,
            &scale,
            &self.output_mean,
            &self.output_std,
        ]
        .iter()
        .map(|v| v.iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
        let mut views = Vec::new();
        for ((name, shape), bytes) in TENSORS.iter().zip(raw.iter()) {
            views.push((
                *name,
                TensorView::new(Dtype::F32, shape.to_vec(), bytes).map_err(|e| WeightsError::Serialise(e.to_string()))?,
            ));
        }
        let mut meta: HashMap<String, String> = extra.clone().into_iter().collect();
        let mandatory = [
            ("format", FORMAT_NAME.to_string()),
            ("version", FORMAT_VERSION.to_string()),
            ("architecture", ARCHITECTURE.to_string()),
            ("activation", "leaky_relu".to_string()),
            ("leaky_relu_slope", self.leaky_relu_slope.to_string()),
            ("weight_layout", WEIGHT_LAYOUT.to_string()),
            ("input_names", json(&INPUT_NAMES)),
            ("output_names", json(&OUTPUT_NAMES)),
            ("output_encoding", json(&encoding_names())),
        ];
        for (k, v) in mandatory {
            meta.insert(k.to_string(), v);
        }
        safetensors::serialize(views, Some(meta)).map_err(|e| WeightsError::Serialise(e.to_string()))
    }
}
