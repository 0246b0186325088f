//! # inference — the aggregated-fur MLP as a fixed-size CPU kernel
//!
//! Evaluates the 13 → 50 → 50 → 15 network of Zhu et al. 2022 (MODEL.md §4) at every aggregated
//! shading event. No burn, no allocation per call, sizes fixed at compile time.
//!
//! - [`Mlp::forward`]: `&[f32; 13] → [f32; 15]`, decoded physical outputs in
//!   [`OUTPUT_NAMES`](bcsdf::aggregated::OUTPUT_NAMES) order. Inputs are clamped to the model's
//!   domain (NaN maps to the lower bound); outputs are always finite and valid.
//! - [`Mlp::forward_lanes`]: 8 inputs at once, SIMD across the lanes.
//! - [`Mlp::predict`] / [`Mlp::predict_rgb`]: the caller-facing API on `f64` values that rejects NaN
//!   and returns [`AggregatedOutputs`].
//! - [`default_model`]: the model embedded from `models/default.safetensors`.
//!
//! Layout: weights are kept `[d_in][d_out]` (the file's and burn's layout) with the output width
//! padded to a multiple of 8 (50 → 56, 15 → 16), so a layer is a sequence of broadcast-FMA updates
//! of 8-wide accumulators, which LLVM vectorises. On x86-64 a copy compiled for AVX2+FMA is chosen
//! at load time when the CPU has them; elsewhere the portable path runs.

pub mod weights;

use bcsdf::aggregated::{AggregatedOutputs, INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT};
use bcsdf::FiberParams;
use std::collections::BTreeMap;
use std::sync::OnceLock;
use thiserror::Error;
pub use weights::{Encoding, Weights, WeightsError, HIDDEN, OUTPUT_ENCODING};

/// Multiply-adds of one inference: 13·50 + 50·50 + 50·15.
pub const MULTIPLY_ADDS: usize = INPUT_COUNT * HIDDEN + HIDDEN * HIDDEN + HIDDEN * OUTPUT_COUNT;
/// Hidden width padded to the SIMD width.
const HP: usize = 56;
/// Output width padded to the SIMD width.
const OP: usize = 16;
/// Lanes of [`Mlp::forward_lanes`].
pub const LANES: usize = 8;

/// The embedded default model (see `models/README.md`).
pub static DEFAULT_MODEL_BYTES: &[u8] = include_bytes!("../../../models/default.safetensors");

/// Errors of the caller-facing API.
#[derive(Debug, Error, PartialEq)]
pub enum InferenceError {
    #[error("network input `{name}` is {value}, which is not a finite number")]
    NotFinite { name: &'static str, value: f64 },
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("cannot read weights file {path}: {message}")]
    Io { path: String, message: String },
}

/// The network, laid out for the kernel. Immutable after loading; share it by reference.
#[repr(C, align(64))]
pub struct Mlp {
    w1: [[f32; HP]; INPUT_COUNT],
    b1: [f32; HP],
    w2: [[f32; HP]; HIDDEN],
    b2: [f32; HP],
    w3: [[f32; OP]; HIDDEN],
    b3: [f32; OP],
    in_min: [f32; INPUT_COUNT],
    in_max: [f32; INPUT_COUNT],
    in_log: [bool; INPUT_COUNT],
    /// z = x' · in_scale + in_offset with x' = x or ln x.
    in_scale: [f32; INPUT_COUNT],
    in_offset: [f32; INPUT_COUNT],
    out_std: [f32; OUTPUT_COUNT],
    out_mean: [f32; OUTPUT_COUNT],
    slope: f32,
    fma: bool,
    metadata: BTreeMap<String, String>,
}

impl std::fmt::Debug for Mlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mlp").field("slope", &self.slope).field("fma", &self.fma).field("metadata", &self.metadata).finish()
    }
}

#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// `acc = b + Σ_i x_i W_i` with `P` interleaved partial sums to shorten the dependency chains.
#[inline(always)]
fn dense<const NI: usize, const NO: usize, const P: usize, const FMA: bool>(
    x: &[f32; NI],
    w: &[[f32; NO]; NI],
    b: &[f32; NO],
) -> [f32; NO] {
    let mut acc = [[0f32; NO]; P];
    acc[0] = *b;
    let full = NI / P * P;
    let mut i = 0;
    while i < full {
        for p in 0..P {
            let xi = x[i + p];
            let wi = &w[i + p];
            let a = &mut acc[p];
            for j in 0..NO {
                a[j] = madd::<FMA>(xi, wi[j], a[j]);
            }
        }
        i += P;
    }
    while i < NI {
        let xi = x[i];
        for j in 0..NO {
            acc[0][j] = madd::<FMA>(xi, w[i][j], acc[0][j]);
        }
        i += 1;
    }
    let mut out = acc[0];
    for a in acc.iter().skip(1) {
        for j in 0..NO {
            out[j] += a[j];
        }
    }
    out
}

/// The same layer for [`LANES`] inputs stored `[feature][lane]`.
#[inline(always)]
fn dense_lanes<const NI: usize, const NO: usize, const FMA: bool>(
    x: &[[f32; LANES]; NI],
    w: &[[f32; NO]; NI],
    b: &[f32; NO],
) -> [[f32; LANES]; NO] {
    let mut out = [[0f32; LANES]; NO];
    // Blocks of 8 outputs: 8 independent accumulators of 8 lanes.
    let mut j0 = 0;
    while j0 < NO {
        let mut acc = [[0f32; LANES]; 8];
        for (jj, a) in acc.iter_mut().enumerate() {
            *a = [b[j0 + jj]; LANES];
        }
        for i in 0..NI {
            let xi = &x[i];
            for (jj, a) in acc.iter_mut().enumerate() {
                let wij = w[i][j0 + jj];
                for l in 0..LANES {
                    a[l] = madd::<FMA>(wij, xi[l], a[l]);
                }
            }
        }
        out[j0..j0 + 8].copy_from_slice(&acc);
        j0 += 8;
    }
    out
}

#[inline(always)]
fn leaky<const N: usize>(v: &mut [f32; N], slope: f32) {
    for x in v.iter_mut() {
        *x = x.max(*x * slope);
    }
}

/// The largest f32 not above π/2 (`FRAC_PI_2` as f32 rounds up, past the valid range).
pub const HALF_PI_BELOW: f32 = f32::from_bits(0x3fc9_0fda);

fn sigmoid(t: f32) -> f32 {
    1.0 / (1.0 + (-t).exp())
}

/// Decodes one encoded output value `t` (after de-standardisation).
#[inline]
pub fn decode_value(k: usize, t: f32) -> f32 {
    match OUTPUT_ENCODING[k] {
        Encoding::Logit => sigmoid(t.clamp(-weights::LOGIT_LIMIT as f32, weights::LOGIT_LIMIT as f32)),
        Encoding::Angle => t.clamp(-1.0, 1.0) * HALF_PI_BELOW,
        Encoding::Log => t.clamp(weights::LOG_FLOOR.ln() as f32, weights::LOG_MAX as f32).exp(),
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
            in_log: w.input_log,
            in_scale: [0.0; INPUT_COUNT],
            in_offset: [0.0; INPUT_COUNT],
            out_std: w.output_std,
            out_mean: w.output_mean,
            slope: w.leaky_relu_slope,
            fma: cpu_has_fma(),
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
            let (mut lo, mut hi) = (w.input_min[k] as f64, w.input_max[k] as f64);
            if w.input_log[k] {
                lo = lo.ln();
                hi = hi.ln();
            }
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
        self.fma = !portable && cpu_has_fma();
    }

    /// Whether the AVX2+FMA path is in use.
    pub fn uses_fma(&self) -> bool {
        self.fma
    }

    #[inline(always)]
    fn normalise(&self, x: &[f32; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
        let mut z = [0f32; INPUT_COUNT];
        for k in 0..INPUT_COUNT {
            // max/min (not clamp): NaN becomes the lower bound, ±inf the bounds.
            let mut v = x[k].max(self.in_min[k]).min(self.in_max[k]);
            if self.in_log[k] {
                v = v.ln();
            }
            z[k] = v * self.in_scale[k] + self.in_offset[k];
        }
        z
    }

    #[inline(always)]
    fn raw_impl<const FMA: bool>(&self, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
        let z = self.normalise(x);
        let mut h1 = dense::<INPUT_COUNT, HP, 1, FMA>(&z, &self.w1, &self.b1);
        leaky(&mut h1, self.slope);
        let h1: &[f32; HIDDEN] = h1[..HIDDEN].try_into().expect("HP >= HIDDEN");
        let mut h2 = dense::<HIDDEN, HP, 2, FMA>(h1, &self.w2, &self.b2);
        leaky(&mut h2, self.slope);
        let h2: &[f32; HIDDEN] = h2[..HIDDEN].try_into().expect("HP >= HIDDEN");
        dense::<HIDDEN, OP, 4, FMA>(h2, &self.w3, &self.b3)
    }

    #[inline(always)]
    fn lanes_impl<const FMA: bool>(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; LANES]; OP] {
        let mut z = [[0f32; LANES]; INPUT_COUNT];
        for (l, xl) in x.iter().enumerate() {
            let zl = self.normalise(xl);
            for k in 0..INPUT_COUNT {
                z[k][l] = zl[k];
            }
        }
        let mut h1 = dense_lanes::<INPUT_COUNT, HP, FMA>(&z, &self.w1, &self.b1);
        for row in h1.iter_mut() {
            leaky(row, self.slope);
        }
        let h1: &[[f32; LANES]; HIDDEN] = h1[..HIDDEN].try_into().expect("HP >= HIDDEN");
        let mut h2 = dense_lanes::<HIDDEN, HP, FMA>(h1, &self.w2, &self.b2);
        for row in h2.iter_mut() {
            leaky(row, self.slope);
        }
        let h2: &[[f32; LANES]; HIDDEN] = h2[..HIDDEN].try_into().expect("HP >= HIDDEN");
        dense_lanes::<HIDDEN, OP, FMA>(h2, &self.w3, &self.b3)
    }

    /// The network's raw (standardised, encoded) outputs after input clamping and normalisation.
    #[inline]
    pub fn forward_raw(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        let r = self.dispatch_raw(x);
        std::array::from_fn(|k| r[k])
    }

    #[inline]
    fn dispatch_raw(&self, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            // SAFETY: `fma` is only set when the CPU reports AVX2 and FMA (see `cpu_has_fma`).
            return unsafe { raw_avx2(self, x) };
        }
        self.raw_impl::<false>(x)
    }

    #[inline]
    fn decode_row(&self, r: impl Fn(usize) -> f32) -> [f32; OUTPUT_COUNT] {
        std::array::from_fn(|k| decode_value(k, r(k) * self.out_std[k] + self.out_mean[k]))
    }

    /// One inference: decoded outputs in `OUTPUT_NAMES` order. Inputs outside the domain are
    /// clamped (NaN to the lower bound); the result is always finite and valid.
    #[inline]
    pub fn forward(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        let r = self.dispatch_raw(x);
        self.decode_row(|k| r[k])
    }

    /// [`LANES`] inferences at once (SIMD across lanes); same semantics as [`Self::forward`].
    pub fn forward_lanes(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = self.dispatch_lanes(x);
        std::array::from_fn(|l| self.decode_row(|k| r[k][l]))
    }

    /// Raw outputs of [`Self::forward_lanes`], `[lane][output]`.
    pub fn forward_lanes_raw(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = self.dispatch_lanes(x);
        std::array::from_fn(|l| std::array::from_fn(|k| r[k][l]))
    }

    #[inline]
    fn dispatch_lanes(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; LANES]; OP] {
        #[cfg(target_arch = "x86_64")]
        if self.fma {
            // SAFETY: `fma` is only set when the CPU reports AVX2 and FMA.
            return unsafe { lanes_avx2(self, x) };
        }
        self.lanes_impl::<false>(x)
    }

    /// Any number of inferences (in blocks of [`LANES`]); `out.len()` must equal `x.len()`.
    pub fn forward_batch(&self, x: &[[f32; INPUT_COUNT]], out: &mut [[f32; OUTPUT_COUNT]]) {
        assert_eq!(x.len(), out.len(), "forward_batch: input and output lengths differ");
        let mut xc = x.chunks_exact(LANES);
        let mut oc = out.chunks_exact_mut(LANES);
        for (xs, os) in (&mut xc).zip(&mut oc) {
            let xs: &[[f32; INPUT_COUNT]; LANES] = xs.try_into().expect("chunk of LANES");
            os.copy_from_slice(&self.forward_lanes(xs));
        }
        for (xi, oi) in xc.remainder().iter().zip(oc.into_remainder()) {
            *oi = self.forward(xi);
        }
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

/// Decoded kernel outputs as [`AggregatedOutputs`].
pub fn to_outputs(o: &[f32; OUTPUT_COUNT]) -> AggregatedOutputs {
    AggregatedOutputs::from_array(o.map(|v| v as f64))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn raw_avx2(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    m.raw_impl::<true>(x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn lanes_avx2(m: &Mlp, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; LANES]; OP] {
    m.lanes_impl::<true>(x)
}

fn cpu_has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The embedded default model, parsed on first use. The embedded file is validated by this
/// crate's tests, so a failure here is a build defect.
pub fn default_model() -> &'static Mlp {
    static MODEL: OnceLock<Box<Mlp>> = OnceLock::new();
    MODEL.get_or_init(|| Mlp::from_bytes(DEFAULT_MODEL_BYTES).expect("the embedded default model is valid"))
}

#[cfg(test)]
mod tests;
