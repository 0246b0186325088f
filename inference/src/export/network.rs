//! The network as the exporters write it: the kernel's own f32 constants, unpadded, in the
//! weights file's `[d_in][d_out]` layout, with the input scales and the output decoding spelled
//! out per input and output.

use crate::decode::{clamp_range, HALF_PI_BELOW};
use crate::weights::{Encoding, InputScale, HIDDEN, OUTPUT_ENCODING};
use crate::Mlp;
use bcsdf::aggregated::{INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT, OUTPUT_NAMES};
use std::collections::BTreeMap;

/// One input: clamp to `[min, max]` (NaN to `min`), apply `scale`, then `z = v · mul + add`.
pub(super) struct Input {
    pub name: &'static str,
    pub min: f32,
    pub max: f32,
    pub scale: InputScale,
    pub mul: f32,
    pub add: f32,
}

/// A dense layer `y_j = b_j + Σ_i x_i · weight[i · d_out + j]`, then LeakyReLU where `leaky`.
pub(super) struct Dense {
    pub d_in: usize,
    pub d_out: usize,
    /// `[d_in][d_out]` row-major.
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
    pub leaky: bool,
}

/// One output: `t = clamp(r · std + mean, lo, hi)`, then decoded per `encoding` (logistic,
/// `t · ANGLE_FACTOR`, or `exp`).
pub(super) struct Output {
    pub name: &'static str,
    pub mean: f32,
    pub std: f32,
    pub encoding: Encoding,
    pub lo: f32,
    pub hi: f32,
}

/// What an angle output's clamped `t` is multiplied by: the largest f32 not above π/2.
pub(super) const ANGLE_FACTOR: f32 = HALF_PI_BELOW;

/// Everything [`Mlp::forward`] computes with, in export order.
pub(super) struct Network<'a> {
    pub inputs: Vec<Input>,
    pub layers: [Dense; 3],
    pub slope: f32,
    pub outputs: Vec<Output>,
    pub metadata: &'a BTreeMap<String, String>,
}

impl<'a> Network<'a> {
    /// Reads the constants of a loaded model (those its kernel uses, not re-derived ones).
    pub fn of(mlp: &'a Mlp) -> Self {
        let l = &mlp.layers;
        let inputs = (0..INPUT_COUNT)
            .map(|k| Input {
                name: INPUT_NAMES[k],
                min: l.in_min[k],
                max: l.in_max[k],
                scale: l.in_kind[k],
                mul: l.in_scale[k],
                add: l.in_offset[k],
            })
            .collect();
        let dense = |rows: &[&[f32]], bias: &[f32], d_out: usize, leaky: bool| Dense {
            d_in: rows.len(),
            d_out,
            weight: rows.iter().flat_map(|r| r[..d_out].iter().copied()).collect(),
            bias: bias[..d_out].to_vec(),
            leaky,
        };
        let w1: Vec<&[f32]> = l.w1.iter().map(|r| &r[..]).collect();
        let w2: Vec<&[f32]> = l.w2.iter().map(|r| &r[..]).collect();
        let w3: Vec<&[f32]> = l.w3.iter().map(|r| &r[..]).collect();
        let outputs = (0..OUTPUT_COUNT)
            .map(|k| {
                let (lo, hi) = clamp_range(OUTPUT_ENCODING[k]);
                Output {
                    name: OUTPUT_NAMES[k],
                    mean: l.out_mean[k],
                    std: l.out_std[k],
                    encoding: OUTPUT_ENCODING[k],
                    lo,
                    hi,
                }
            })
            .collect();
        Network {
            inputs,
            layers: [
                dense(&w1, &l.b1, HIDDEN, true),
                dense(&w2, &l.b2, HIDDEN, true),
                dense(&w3, &l.b3, OUTPUT_COUNT, false),
            ],
            slope: l.slope,
            outputs,
            metadata: mlp.metadata(),
        }
    }
}
