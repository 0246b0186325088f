//! The JSON document: the same tables as plain arrays (weights nested `[d_in][d_out]`), each
//! input's normalisation and each output's decoding named, and the weights file's metadata.

use super::network::{Network, ANGLE_FACTOR};
use super::EXPORT_VERSION;
use crate::weights::{Encoding, ARCHITECTURE};
use serde::Serialize;
use std::collections::BTreeMap;

/// `format` of the document.
pub const FORMAT_NAME: &str = "furlod-aggregated-mlp-json";

#[derive(Serialize)]
struct Document<'a> {
    format: &'static str,
    version: u32,
    architecture: &'static str,
    inputs: Vec<Input>,
    layers: Vec<Layer>,
    outputs: Vec<Output>,
    metadata: &'a BTreeMap<String, String>,
}

#[derive(Serialize)]
struct Input {
    name: &'static str,
    min: f32,
    max: f32,
    scale: &'static str,
    mul: f32,
    add: f32,
}

#[derive(Serialize)]
struct Layer {
    d_in: usize,
    d_out: usize,
    activation: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    leaky_relu_slope: Option<f32>,
    /// `weight[i][j]`: from input `i` to output `j`.
    weight: Vec<Vec<f32>>,
    bias: Vec<f32>,
}

#[derive(Serialize)]
struct Output {
    name: &'static str,
    mean: f32,
    std: f32,
    encoding: &'static str,
    clamp: [f32; 2],
    decode: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    factor: Option<f32>,
}

pub(super) fn document(net: &Network) -> String {
    let doc = Document {
        format: FORMAT_NAME,
        version: EXPORT_VERSION,
        architecture: ARCHITECTURE,
        inputs: net
            .inputs
            .iter()
            .map(|i| Input { name: i.name, min: i.min, max: i.max, scale: i.scale.name(), mul: i.mul, add: i.add })
            .collect(),
        layers: net
            .layers
            .iter()
            .map(|l| Layer {
                d_in: l.d_in,
                d_out: l.d_out,
                activation: if l.leaky { "leaky_relu" } else { "none" },
                leaky_relu_slope: l.leaky.then_some(net.slope),
                weight: l.weight.chunks(l.d_out).map(<[f32]>::to_vec).collect(),
                bias: l.bias.clone(),
            })
            .collect(),
        outputs: net
            .outputs
            .iter()
            .map(|o| Output {
                name: o.name,
                mean: o.mean,
                std: o.std,
                encoding: o.encoding.name(),
                clamp: [o.lo, o.hi],
                decode: match o.encoding {
                    Encoding::Logit => "logistic",
                    Encoding::Angle => "scale",
                    Encoding::Log => "exp",
                },
                factor: (o.encoding == Encoding::Angle).then_some(ANGLE_FACTOR),
            })
            .collect(),
        metadata: net.metadata,
    };
    let mut s = serde_json::to_string_pretty(&doc).expect("plain data serialises");
    s.push('\n');
    s
}
