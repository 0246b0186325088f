//! The network's public API: [`Mlp`] is the [`Layers`] of a weights file, the [`Kernel`] chosen
//! for this CPU and the file's metadata.

use crate::decode::to_outputs;
use crate::kernel::{Kernel, Path};
use crate::layers::{FiberPrefix, Layers, FIBER_INPUTS, LANES};
use crate::weights::{Weights, WeightsError, HIDDEN};
use bcsdf::aggregated::{AggregatedOutputs, AggregatedParams, INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT};
use bcsdf::FiberParams;
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};
use thiserror::Error;

/// Multiply-adds of one inference: 13·50 + 50·50 + 50·15.
pub const MULTIPLY_ADDS: usize = INPUT_COUNT * HIDDEN + HIDDEN * HIDDEN + HIDDEN * OUTPUT_COUNT;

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
    /// The padded parameters the kernels read.
    pub(crate) layers: Layers,
    /// The compiled path, chosen at load time.
    pub(crate) kernel: Kernel,
    metadata: BTreeMap<String, String>,
}

impl std::fmt::Debug for Mlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mlp")
            .field("slope", &self.layers.slope)
            .field("path", &self.kernel.path())
            .field("metadata", &self.metadata)
            .finish()
    }
}

impl Mlp {
    /// Builds the kernel from validated weights.
    pub fn from_weights(w: &Weights) -> Box<Self> {
        Box::new(Mlp { layers: Layers::from_weights(w), kernel: Kernel::detect(), metadata: w.metadata.clone() })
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
        std::array::from_fn(|k| (self.layers.in_min[k], self.layers.in_max[k]))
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

    /// The network's raw (standardised, encoded) outputs after input clamping and normalisation.
    #[inline]
    pub fn forward_raw(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        let r = self.kernel.raw(&self.layers, x);
        std::array::from_fn(|k| r[k])
    }

    /// One inference: decoded outputs in `OUTPUT_NAMES` order. Inputs outside the domain are
    /// clamped (NaN to the lower bound); the result is always finite and valid.
    #[inline]
    pub fn forward(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        self.kernel.forward(&self.layers, x)
    }

    /// [`LANES`] inferences at once (SIMD across lanes); same semantics as [`Self::forward`].
    pub fn forward_lanes(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        self.kernel.forward_lanes(&self.layers, x)
    }

    /// Raw outputs of [`Self::forward_lanes`], `[lane][output]`.
    pub fn forward_lanes_raw(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = self.kernel.lanes(&self.layers, x);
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

    /// The three colour channels of a fiber (σ_c,a differs per channel), in one call: a 3-lane
    /// pass that gives, per channel, the same bits as [`Self::forward_lanes`].
    pub fn predict_rgb(
        &self,
        fiber: &FiberParams,
        rho: f64,
        n_fibers: f64,
        theta_i: f64,
    ) -> Result<[AggregatedOutputs; 3], InferenceError> {
        let mut lanes = [[0f32; INPUT_COUNT]; 3];
        for (c, lane) in lanes.iter_mut().enumerate() {
            let p = fiber.to_array(c);
            let mut x = [0f64; INPUT_COUNT];
            x[..10].copy_from_slice(&p);
            x[10] = rho;
            x[11] = n_fibers;
            x[12] = theta_i;
            *lane = check_inputs(&x)?;
        }
        let out = self.kernel.forward_lanes3(&self.layers, &lanes);
        Ok(out.each_ref().map(to_outputs))
    }
}

impl Mlp {
    /// A fiber's ten parameters normalised and through the first layer once, per channel: what
    /// [`Self::predict_rgb_prepared`] continues from. For a renderer, once per material. NaN or
    /// infinite parameters are refused with the input's name, as by [`Self::predict_rgb`].
    pub fn prepare_fiber(&self, fiber: &FiberParams) -> Result<FiberPrefix, InferenceError> {
        let fma = self.kernel.fma();
        let mut h = [[0f32; crate::layers::HP]; 3];
        for (c, hc) in h.iter_mut().enumerate() {
            let mut x = [0f64; INPUT_COUNT];
            x[..FIBER_INPUTS].copy_from_slice(&fiber.to_array(c));
            // ρ, N and θ_i are not used by the prefix; any finite value passes the check.
            x[FIBER_INPUTS..].copy_from_slice(&[0.1, 8.0, 0.0]);
            let xf = check_inputs(&x)?;
            *hc = self.kernel.prefix(&self.layers, &xf);
        }
        Ok(FiberPrefix { h, fma })
    }

    /// [`Self::predict_rgb`] for a fiber prepared by [`Self::prepare_fiber`] of this model: the
    /// same bits, with only ρ, N and θ_i checked and normalised per call and the first layer's
    /// fiber share (10 of its 13 inputs) taken from the prefix.
    pub fn predict_rgb_prepared(&self, fiber: &FiberPrefix, rho: f64, n_fibers: f64, theta_i: f64) -> Result<[AggregatedOutputs; 3], InferenceError> {
        debug_assert_eq!(fiber.fma, self.kernel.fma(), "a prefix from a model on another kernel path");
        let mut x = [0f32; INPUT_COUNT];
        for (k, v) in [(10, rho), (11, n_fibers), (12, theta_i)] {
            if !v.is_finite() {
                return Err(InferenceError::NotFinite { name: INPUT_NAMES[k], value: v });
            }
            x[k] = v as f32;
        }
        let out = self.kernel.forward_lanes3_prefixed(&self.layers, fiber, &[x, x, x]);
        Ok(out.each_ref().map(to_outputs))
    }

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
