//! The network laid out for the kernels, and its public API.
//!
//! Weights are kept `[d_in][d_out]` (the file's and burn's layout) with each layer's output width
//! padded to a multiple of 8 (50 → [`HP`] = 56, 15 → [`OP`] = 16), so that a layer is a sequence of
//! 8-wide broadcast-FMA updates. The padding weights and biases are zero and padded outputs never
//! leave the crate.

use crate::decode::to_outputs;
use crate::kernel::{Kernel, Path};
use crate::weights::{InputScale, Weights, WeightsError, HIDDEN};
use bcsdf::aggregated::{AggregatedOutputs, AggregatedParams, INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT};
use bcsdf::FiberParams;
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};
use thiserror::Error;

/// Multiply-adds of one inference: 13·50 + 50·50 + 50·15.
pub const MULTIPLY_ADDS: usize = INPUT_COUNT * HIDDEN + HIDDEN * HIDDEN + HIDDEN * OUTPUT_COUNT;
/// Hidden width padded to the SIMD width.
pub(crate) const HP: usize = 56;
/// Output width padded to the SIMD width.
pub(crate) const OP: usize = 16;
/// Lanes of [`Mlp::forward_lanes`].
pub const LANES: usize = 8;

/// The embedded default model (see `models/README.md`).
pub static DEFAULT_MODEL_BYTES: &[u8] = include_bytes!("../../models/default.safetensors");

/// Errors of the caller-facing API.
#[derive(Debug, Error, PartialEq)]
pub enum InferenceError {
    #[error("network input `{name}` is {value}, which is not a finite number")]
    NotFinite { name: &'static str, value: f64 },
    #[error("direct transmission a_d is {0}, which is not a finite number")]
    NotFiniteDirect(f64),
    #[error("forward_batch: {inputs} inputs but {outputs} output slots")]
    BatchLength { inputs: usize, outputs: usize },
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("cannot read weights file {path}: {message}")]
    Io { path: String, message: String },
}

/// The network, laid out for the kernel. Immutable after loading; share it by reference.
#[repr(C, align(64))]
pub struct Mlp {
    pub(crate) w1: [[f32; HP]; INPUT_COUNT],
    pub(crate) b1: [f32; HP],
    pub(crate) w2: [[f32; HP]; HIDDEN],
    pub(crate) b2: [f32; HP],
    pub(crate) w3: [[f32; OP]; HIDDEN],
    pub(crate) b3: [f32; OP],
    in_min: [f32; INPUT_COUNT],
    in_max: [f32; INPUT_COUNT],
    in_kind: [InputScale; INPUT_COUNT],
    /// z = x' · in_scale + in_offset with x' = x, ln x or ∛x per `in_kind`.
    in_scale: [f32; INPUT_COUNT],
    in_offset: [f32; INPUT_COUNT],
    /// Output de-standardisation and per-output decode constants, padded to [`OP`].
    pub(crate) out_std: [f32; OP],
    pub(crate) out_mean: [f32; OP],
    pub(crate) slope: f32,
    /// The compiled path, chosen at load time.
    pub(crate) kernel: Kernel,
    metadata: BTreeMap<String, String>,
}

impl std::fmt::Debug for Mlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mlp")
            .field("slope", &self.slope)
            .field("path", &self.kernel.path())
            .field("metadata", &self.metadata)
            .finish()
    }
}

impl Mlp {
    /// Builds the kernel from validated weights.
    pub fn from_weights(w: &Weights) -> Box<Self> {
        let mut m = Box::new(Mlp {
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
            kernel: Kernel::detect(),
            metadata: w.metadata.clone(),
        });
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

    /// Parses, validates and lays out a weights file held in memory.
    pub fn from_bytes(bytes: &[u8]) -> Result<Box<Self>, WeightsError> {
        Ok(Self::from_weights(&Weights::from_bytes(bytes)?))
    }

    /// Loads a weights file from disk.
    pub fn load(path: &std::path::Path) -> Result<Box<Self>, InferenceError> {
        let bytes = std::fs::read(path)
            .map_err(|e| InferenceError::Io { path: path.display().to_string(), message: e.to_string() })?;
        Ok(Self::from_bytes(&bytes)?)
    }

    /// Metadata of the weights file (provenance, training command, ...).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// The domain the inputs are clamped to.
    pub fn domain(&self) -> [(f32, f32); INPUT_COUNT] {
        std::array::from_fn(|k| (self.in_min[k], self.in_max[k]))
    }

    /// Forces the portable (non-FMA) path, e.g. to compare both in tests.
    pub fn set_portable(&mut self, portable: bool) {
        self.kernel = if portable { Kernel::portable() } else { Kernel::detect() };
    }

    /// Whether the AVX2+FMA path is in use.
    pub fn uses_fma(&self) -> bool {
        self.kernel.path() != Path::Portable
    }

    /// The code path in use: `portable`, `avx2+fma` or `avx2+fma+avx512vl`.
    pub fn path_name(&self) -> &'static str {
        self.kernel.name()
    }

    /// Clamps to the domain, applies each input's scale and maps the domain to [−1, 1]: the first
    /// step of every kernel path.
    #[inline(always)]
    pub(crate) fn normalise(&self, x: &[f32; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
        // Three separate loops so the clamp and the affine map vectorise.
        let mut v = [0f32; INPUT_COUNT];
        for k in 0..INPUT_COUNT {
            // max/min (not clamp): NaN becomes the lower bound, ±inf the bounds.
            v[k] = x[k].max(self.in_min[k]).min(self.in_max[k]);
        }
        // Scalar, once per inference (13 values): negligible next to the 3 900 multiply-adds.
        // Clamped first, so ln sees a positive and cbrt a non-negative value (checked at load).
        for k in 0..INPUT_COUNT {
            v[k] = match self.in_kind[k] {
                InputScale::Linear => v[k],
                InputScale::Log => v[k].ln(),
                InputScale::CubeRoot => v[k].cbrt(),
            };
        }
        let mut z = [0f32; INPUT_COUNT];
        for k in 0..INPUT_COUNT {
            z[k] = v[k] * self.in_scale[k] + self.in_offset[k];
        }
        z
    }

    /// The network's raw (standardised, encoded) outputs after input clamping and normalisation.
    #[inline]
    pub fn forward_raw(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        let r = self.kernel.raw(self, x);
        std::array::from_fn(|k| r[k])
    }

    /// One inference: decoded outputs in `OUTPUT_NAMES` order. Inputs outside the domain are
    /// clamped (NaN to the lower bound); the result is always finite and valid.
    #[inline]
    pub fn forward(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        self.kernel.forward(self, x)
    }

    /// [`LANES`] inferences at once (SIMD across lanes); same semantics as [`Self::forward`].
    pub fn forward_lanes(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        self.kernel.forward_lanes(self, x)
    }

    /// Raw outputs of [`Self::forward_lanes`], `[lane][output]`.
    pub fn forward_lanes_raw(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = self.kernel.lanes(self, x);
        std::array::from_fn(|l| std::array::from_fn(|k| r[l][k]))
    }

    /// Any number of inferences (in blocks of [`LANES`]); `out.len()` must equal `x.len()`.
    pub fn forward_batch(&self, x: &[[f32; INPUT_COUNT]], out: &mut [[f32; OUTPUT_COUNT]]) -> Result<(), InferenceError> {
        if x.len() != out.len() {
            return Err(InferenceError::BatchLength { inputs: x.len(), outputs: out.len() });
        }
        let mut xc = x.chunks_exact(LANES);
        let mut oc = out.chunks_exact_mut(LANES);
        for (xs, os) in (&mut xc).zip(&mut oc) {
            let xs: &[[f32; INPUT_COUNT]; LANES] = xs.try_into().expect("chunk of LANES");
            os.copy_from_slice(&self.forward_lanes(xs));
        }
        for (xi, oi) in xc.remainder().iter().zip(oc.into_remainder()) {
            *oi = self.forward(xi);
        }
        Ok(())
    }

    /// The caller-facing API: checks the inputs (NaN/Inf refused with the input's name), then
    /// evaluates and decodes. Values outside the domain are clamped.
    pub fn predict(&self, x: &[f64; INPUT_COUNT]) -> Result<AggregatedOutputs, InferenceError> {
        let xf = check_inputs(x)?;
        Ok(to_outputs(&self.forward(&xf)))
    }

    /// The three colour channels of a fiber (σ_c,a differs per channel), in one call.
    pub fn predict_rgb(
        &self,
        fiber: &FiberParams,
        rho: f64,
        n_fibers: f64,
        theta_i: f64,
    ) -> Result<[AggregatedOutputs; 3], InferenceError> {
        let mut lanes = [[0f32; INPUT_COUNT]; LANES];
        for (c, lane) in lanes.iter_mut().enumerate().take(3) {
            let p = fiber.to_array(c);
            let mut x = [0f64; INPUT_COUNT];
            x[..10].copy_from_slice(&p);
            x[10] = rho;
            x[11] = n_fibers;
            x[12] = theta_i;
            *lane = check_inputs(&x)?;
        }
        for l in 3..LANES {
            lanes[l] = lanes[0];
        }
        let out = self.forward_lanes(&lanes);
        Ok([to_outputs(&out[0]), to_outputs(&out[1]), to_outputs(&out[2])])
    }
}

impl Mlp {
    /// [`Self::predict_rgb`] packed as [`AggregatedParams`]. The direct transmission `a_d` is not a
    /// network output (it comes from the fitted A_d(N, ρ) curve, see `docs/model.md`), so the caller
    /// passes it; it must be finite.
    pub fn predict_params(
        &self,
        fiber: &FiberParams,
        rho: f64,
        n_fibers: f64,
        theta_i: f64,
        a_d: f64,
    ) -> Result<AggregatedParams, InferenceError> {
        if !a_d.is_finite() {
            return Err(InferenceError::NotFiniteDirect(a_d));
        }
        let outputs = self.predict_rgb(fiber, rho, n_fibers, theta_i)?;
        Ok(AggregatedParams { fiber: *fiber, rho, n_fibers, outputs, a_d })
    }
}

fn check_inputs(x: &[f64; INPUT_COUNT]) -> Result<[f32; INPUT_COUNT], InferenceError> {
    let mut xf = [0f32; INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        if !x[k].is_finite() {
            return Err(InferenceError::NotFinite { name: INPUT_NAMES[k], value: x[k] });
        }
        xf[k] = x[k] as f32;
    }
    Ok(xf)
}

/// The embedded default model, parsed once per process on first use and shared. The embedded
/// file is validated by this crate's tests, so a failure here is a build defect.
pub fn shared_default_model() -> &'static Arc<Mlp> {
    static MODEL: OnceLock<Arc<Mlp>> = OnceLock::new();
    MODEL.get_or_init(|| Arc::from(Mlp::from_bytes(DEFAULT_MODEL_BYTES).expect("the embedded default model is valid")))
}

/// [`shared_default_model`] borrowed.
pub fn default_model() -> &'static Mlp {
    shared_default_model()
}
