//! The burn model, its initialisation, and conversion to and from the weights file.

use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};
use bcsdf::sampling::Rng;
use burn::module::Param;
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;
use inference::{Weights, HIDDEN};

/// Negative slope of the LeakyReLU activations (burn's and PyTorch's default).
pub const LEAKY_RELU_SLOPE: f64 = 0.01;

/// 13 → 50 → LeakyReLU → 50 → LeakyReLU → 15 (docs/model.md §4.3).
#[derive(Module, Debug)]
pub struct Mlp {
    pub l1: Linear,
    pub l2: Linear,
    pub l3: Linear,
}

fn linear(w: Vec<f32>, b: Vec<f32>, d_in: usize, d_out: usize, device: &Device) -> Linear {
    Linear {
        weight: Param::from_data(TensorData::new(w, [d_in, d_out]), device),
        bias: Some(Param::from_data(TensorData::new(b, [d_out]), device)),
    }
}

fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

impl Mlp {
    /// He-uniform weights (gain for LeakyReLU) and zero biases from our own seeded generator, so
    /// training is reproducible whatever burn's global RNG does.
    pub fn init(seed: u64, device: &Device) -> Self {
        let mut rng = Rng::new(seed ^ 0x6d6c_705f_696e_6974);
        let mut he = |d_in: usize, d_out: usize| -> Vec<f32> {
            let gain = (2.0 / (1.0 + LEAKY_RELU_SLOPE * LEAKY_RELU_SLOPE)).sqrt();
            let bound = gain * (3.0 / d_in as f64).sqrt();
            (0..d_in * d_out).map(|_| ((rng.uniform() * 2.0 - 1.0) * bound) as f32).collect()
        };
        let w1 = he(INPUT_COUNT, HIDDEN);
        let w2 = he(HIDDEN, HIDDEN);
        // Output layer scaled down so the first predictions sit near the target means.
        let w3: Vec<f32> = he(HIDDEN, OUTPUT_COUNT).into_iter().map(|v| v * 0.1).collect();
        Self {
            l1: linear(w1, vec![0.0; HIDDEN], INPUT_COUNT, HIDDEN, device),
            l2: linear(w2, vec![0.0; HIDDEN], HIDDEN, HIDDEN, device),
            l3: linear(w3, vec![0.0; OUTPUT_COUNT], HIDDEN, OUTPUT_COUNT, device),
        }
    }

    /// Layers from a weights file (the file keeps burn's `[d_in, d_out]` layout).
    pub fn from_weights(w: &Weights, device: &Device) -> Self {
        Self {
            l1: linear(w.l1_weight.clone(), w.l1_bias.clone(), INPUT_COUNT, HIDDEN, device),
            l2: linear(w.l2_weight.clone(), w.l2_bias.clone(), HIDDEN, HIDDEN, device),
            l3: linear(w.l3_weight.clone(), w.l3_bias.clone(), HIDDEN, OUTPUT_COUNT, device),
        }
    }

    /// Normalised inputs `[n, 13]` → raw (standardised, encoded) outputs `[n, 15]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let h = leaky_relu(self.l1.forward(x), LEAKY_RELU_SLOPE);
        let h = leaky_relu(self.l2.forward(h), LEAKY_RELU_SLOPE);
        self.l3.forward(h)
    }

    /// The layer tensors as host vectors: (w1, b1, w2, b2, w3, b3).
    pub fn layers(&self) -> [Vec<f32>; 6] {
        let b = |l: &Linear| -> Vec<f32> {
            l.bias.as_ref().expect("bias").val().into_data().try_to_vec::<f32>().expect("f32 tensor")
        };
        [
            host(self.l1.weight.val()),
            b(&self.l1),
            host(self.l2.weight.val()),
            b(&self.l2),
            host(self.l3.weight.val()),
            b(&self.l3),
        ]
    }
}
