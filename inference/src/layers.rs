//! The network's data laid out for the kernels: padded weights, input normalisation and output
//! de-standardisation, and the sizes they are padded to.
//!
//! Weights are kept `[d_in][d_out]` (the file's and burn's layout) with each layer's output width
//! padded to a multiple of 8 (50 → [`HP`] = 56, 15 → [`OP`] = 16), so that a layer is a sequence of
//! 8-wide broadcast-FMA updates. The padding weights and biases are zero and padded outputs never
//! leave the crate.
//!
//! [`Layers`] is what the kernels (`kernel`) and the output decoding (`decode`) read; the public
//! `Mlp` owns one next to its chosen kernel.

use crate::weights::{InputScale, Weights, HIDDEN};
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};

/// Hidden width padded to the SIMD width.
pub(crate) const HP: usize = 56;
/// Output width padded to the SIMD width.
pub(crate) const OP: usize = 16;
/// Lanes of [`Mlp::forward_lanes`](crate::Mlp::forward_lanes).
pub const LANES: usize = 8;

/// The network's parameters, padded for the kernels. Immutable after loading.
#[repr(C, align(64))]
pub(crate) struct Layers {
    pub(crate) w1: [[f32; HP]; INPUT_COUNT],
    pub(crate) b1: [f32; HP],
    pub(crate) w2: [[f32; HP]; HIDDEN],
    pub(crate) b2: [f32; HP],
    pub(crate) w3: [[f32; OP]; HIDDEN],
    pub(crate) b3: [f32; OP],
    pub(crate) in_min: [f32; INPUT_COUNT],
    pub(crate) in_max: [f32; INPUT_COUNT],
    pub(crate) in_kind: [InputScale; INPUT_COUNT],
    /// z = x' · in_scale + in_offset with x' = x, ln x or ∛x per `in_kind`.
    pub(crate) in_scale: [f32; INPUT_COUNT],
    pub(crate) in_offset: [f32; INPUT_COUNT],
    /// Output de-standardisation and per-output decode constants, padded to [`OP`].
    pub(crate) out_std: [f32; OP],
    pub(crate) out_mean: [f32; OP],
    pub(crate) slope: f32,
}

impl Layers {
    /// Lays out validated weights.
    pub(crate) fn from_weights(w: &Weights) -> Self {
        let mut m = Layers {
            w1: [[0.0; HP]; INPUT_COUNT],
            b1: [0.0; HP],
            w2: [[0.0; HP]; HIDDEN],
            b2: [0.0; HP],
            w3: [[0.0; OP]; HIDDEN],
            b3: [0.0; OP],
            in_min: w.input_min,
            in_max: w.input_max,
            in_kind: w.input_scale,
            in_scale: [0.0; INPUT_COUNT],
            in_offset: [0.0; INPUT_COUNT],
            out_std: std::array::from_fn(|k| if k < OUTPUT_COUNT { w.output_std[k] } else { 0.0 }),
            out_mean: std::array::from_fn(|k| if k < OUTPUT_COUNT { w.output_mean[k] } else { 0.0 }),
            slope: w.leaky_relu_slope,
        };
        for i in 0..INPUT_COUNT {
            m.w1[i][..HIDDEN].copy_from_slice(&w.l1_weight[i * HIDDEN..(i + 1) * HIDDEN]);
        }
        m.b1[..HIDDEN].copy_from_slice(&w.l1_bias);
        for i in 0..HIDDEN {
            m.w2[i][..HIDDEN].copy_from_slice(&w.l2_weight[i * HIDDEN..(i + 1) * HIDDEN]);
            m.w3[i][..OUTPUT_COUNT].copy_from_slice(&w.l3_weight[i * OUTPUT_COUNT..(i + 1) * OUTPUT_COUNT]);
        }
        m.b2[..HIDDEN].copy_from_slice(&w.l2_bias);
        m.b3[..OUTPUT_COUNT].copy_from_slice(&w.l3_bias);
        for k in 0..INPUT_COUNT {
            // In f64, as the trainer's reference (`normalise_inputs`) does, then rounded once.
            let kind = w.input_scale[k];
            let (lo, hi) = (kind.apply(w.input_min[k] as f64), kind.apply(w.input_max[k] as f64));
            let s = 2.0 / (hi - lo);
            m.in_scale[k] = s as f32;
            m.in_offset[k] = (-1.0 - lo * s) as f32;
        }
        m
    }

    /// Clamps to the domain, applies each input's scale and maps the domain to [−1, 1]: the first
    /// step of every kernel path.
    #[inline(always)]
    pub(crate) fn normalise(&self, x: &[f32; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
        self.normalise_from::<0>(x)
    }

    /// [`Self::normalise`] of the inputs `FROM..` only (the others are left 0): a prepared fiber
    /// ([`FiberPrefix`]) needs only ρ, N and θ_i per call.
    #[inline(always)]
    pub(crate) fn normalise_from<const FROM: usize>(&self, x: &[f32; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
        // Three separate loops so the clamp and the affine map vectorise.
        let mut v = [0f32; INPUT_COUNT];
        for k in FROM..INPUT_COUNT {
            // max/min (not clamp): NaN becomes the lower bound, ±inf the bounds.
            v[k] = x[k].max(self.in_min[k]).min(self.in_max[k]);
        }
        // Scalar, once per inference (13 values; a cube root or log each for four of them).
        // Clamped first, so ln sees a positive and cbrt a non-negative value (checked at load).
        for k in FROM..INPUT_COUNT {
            v[k] = match self.in_kind[k] {
                InputScale::Linear => v[k],
                InputScale::Log => v[k].ln(),
                InputScale::CubeRoot => v[k].cbrt(),
            };
        }
        let mut z = [0f32; INPUT_COUNT];
        for k in FROM..INPUT_COUNT {
            z[k] = v[k] * self.in_scale[k] + self.in_offset[k];
        }
        z
    }

    /// The first layer's accumulators after the fiber's inputs `0..FIBER_INPUTS`: b1 + Σ z_k W1[k]
    /// in the order every kernel sums them (one chain per output, k ascending), so the kernels
    /// continue the same chains from here and give the same bits as from the bias. Inlined into
    /// each kernel path's `prefix`, so the FMA paths fuse in hardware.
    #[inline(always)]
    pub(crate) fn first_layer_prefix<const FMA: bool>(&self, x: &[f32; INPUT_COUNT]) -> [f32; HP] {
        let z = self.normalise(x);
        let mut a = self.b1;
        for k in 0..FIBER_INPUTS {
            for j in 0..HP {
                a[j] = crate::kernel::madd::<FMA>(z[k], self.w1[k][j], a[j]);
            }
        }
        a
    }
}

/// Inputs fixed per fiber and channel (the ten fiber parameters): their share of the first layer
/// is computed once per material ([`crate::Mlp::prepare_fiber`]).
pub(crate) const FIBER_INPUTS: usize = 10;

/// A fiber prepared for [`crate::Mlp::predict_rgb_prepared`]: per colour channel, the first
/// layer's accumulators after the ten fiber inputs, for the kernel path of the model that made it.
#[derive(Clone, Debug, PartialEq)]
pub struct FiberPrefix {
    pub(crate) h: [[f32; HP]; 3],
    /// The model's path when the prefix was made (FMA or not changes the bits).
    pub(crate) fma: bool,
}
