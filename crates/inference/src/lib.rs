//! # inference — the aggregated-fur MLP as a fixed-size CPU kernel
//!
//! Evaluates the 13 → 50 → 50 → 15 network of Zhu et al. 2022 (MODEL.md §4) at every aggregated
//! shading event. No burn, no allocation per call, sizes fixed at compile time.
//!
//! - [`Mlp::forward`]: `&[f32; 13] → [f32; 15]`, decoded physical outputs in
//!   [`OUTPUT_NAMES`](bcsdf::aggregated::OUTPUT_NAMES) order. Inputs are clamped to the model's
//!   domain (NaN maps to the lower bound); outputs are always finite and valid.
//! - [`Mlp::forward_lanes`]: 8 inputs at once, SIMD across the lanes.
//! - [`Mlp::predict`] / [`Mlp::predict_rgb`] / [`Mlp::predict_params`]: the caller-facing API on
//!   `f64` values that rejects NaN and returns [`AggregatedOutputs`] (per colour channel) or
//!   [`AggregatedParams`].
//! - [`default_model`]: the model embedded from `models/default.safetensors`.
//!
//! Layout: weights are kept `[d_in][d_out]` (the file's and burn's layout) with the output width
//! padded to a multiple of 8 (50 → 56, 15 → 16), so a layer is a sequence of broadcast-FMA updates
//! of 8-wide accumulators (`acc[j..j+8] += x_i · W[i][j..j+8]`), 7 registers for a hidden layer,
//! 2 for the output layer.
//!
//! Code paths, chosen once at load time from the CPU's features ([`Mlp::path_name`]):
//! - `avx2+fma+avx512vl`: explicit intrinsics on 256-bit registers, using AVX-512VL's 32 registers
//!   for two partial-sum chains per accumulator (single) and 4 interleaved inferences (lanes);
//! - `avx2+fma`: the same with one chain (single) and 2 interleaved inferences (lanes);
//! - `portable`: plain Rust that LLVM auto-vectorises for the baseline target (any CPU).
//!
//! All three are tested against an f64 reference. Decoding is branch-free over the 16 output slots
//! with a vectorised `exp` (Cephes `expf` polynomial, < 3e-7 relative).

// Index loops over fixed-size arrays are the clearest form of the kernels (and what LLVM unrolls).
#![allow(clippy::needless_range_loop)]

pub mod weights;

use bcsdf::aggregated::{AggregatedOutputs, AggregatedParams, INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT};
use bcsdf::FiberParams;
use std::collections::BTreeMap;
use std::sync::OnceLock;
use thiserror::Error;
pub use weights::{Encoding, InputScale, Weights, WeightsError, HIDDEN, OUTPUT_ENCODING};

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
    w1: [[f32; HP]; INPUT_COUNT],
    b1: [f32; HP],
    w2: [[f32; HP]; HIDDEN],
    b2: [f32; HP],
    w3: [[f32; OP]; HIDDEN],
    b3: [f32; OP],
    in_min: [f32; INPUT_COUNT],
    in_max: [f32; INPUT_COUNT],
    in_kind: [InputScale; INPUT_COUNT],
    /// z = x' · in_scale + in_offset with x' = x, ln x or ∛x per `in_kind`.
    in_scale: [f32; INPUT_COUNT],
    in_offset: [f32; INPUT_COUNT],
    /// Output de-standardisation and per-output decode constants, padded to [`OP`].
    out_std: [f32; OP],
    out_mean: [f32; OP],
    slope: f32,
    path: Path,
    metadata: BTreeMap<String, String>,
}

impl std::fmt::Debug for Mlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mlp").field("slope", &self.slope).field("path", &self.path).field("metadata", &self.metadata).finish()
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

/// Per-slot decode constants derived from [`OUTPUT_ENCODING`] (padding slots decode to 0).
struct DecodeTable {
    lo: [f32; OP],
    hi: [f32; OP],
    /// −1 for the logit (exp(−t) feeds the logistic), +1 for log outputs, 0 for angles/padding.
    exp_sign: [f32; OP],
    is_logit: [f32; OP],
    is_log: [f32; OP],
    is_angle: [f32; OP],
}

const DECODE: DecodeTable = {
    let mut d = DecodeTable {
        lo: [0.0; OP],
        hi: [0.0; OP],
        exp_sign: [0.0; OP],
        is_logit: [0.0; OP],
        is_log: [0.0; OP],
        is_angle: [0.0; OP],
    };
    let mut k = 0;
    while k < OUTPUT_COUNT {
        match OUTPUT_ENCODING[k] {
            Encoding::Logit => {
                d.lo[k] = -weights::LOGIT_LIMIT as f32;
                d.hi[k] = weights::LOGIT_LIMIT as f32;
                d.exp_sign[k] = -1.0;
                d.is_logit[k] = 1.0;
            }
            Encoding::Angle => {
                d.lo[k] = -1.0;
                d.hi[k] = 1.0;
                d.is_angle[k] = 1.0;
            }
            Encoding::Log => {
                d.lo[k] = LOG_FLOOR_LN;
                d.hi[k] = weights::LOG_MAX as f32;
                d.exp_sign[k] = 1.0;
                d.is_log[k] = 1.0;
            }
        }
        k += 1;
    }
    d
};

/// ln(1e-8) in f32.
const LOG_FLOOR_LN: f32 = -18.420_681;

/// `exp` for |x| ≤ 80 on 16 slots at once (Cephes `expf`: Cody–Waite reduction and a degree-6
/// polynomial, within 2 ulp); vectorises.
#[inline(always)]
fn exp_lanes<const FMA: bool>(x: &[f32; OP]) -> [f32; OP] {
    let mut out = [0f32; OP];
    for k in 0..OP {
        let v = x[k].clamp(-80.0, 80.0);
        // Round to nearest with the 1.5·2^23 trick (`floor` is a libm call without SSE4.1); the
        // integer is read from the mantissa bits, since an `as i32` cast (saturating) does not
        // vectorise.
        let shifted = v * std::f32::consts::LOG2_E + 12_582_912.0;
        let ni = shifted.to_bits().wrapping_sub(0x4b40_0000) as i32;
        let n = shifted - 12_582_912.0;
        let r = v - n * 0.693_359_4 - n * -2.121_944_4e-4;
        let z = r * r;
        let mut p = 1.987_569_1e-4f32;
        p = madd::<FMA>(p, r, 1.398_199_9e-3);
        p = madd::<FMA>(p, r, 8.333_452e-3);
        p = madd::<FMA>(p, r, 4.166_579_6e-2);
        p = madd::<FMA>(p, r, 1.666_666_5e-1);
        p = madd::<FMA>(p, r, 0.5);
        let y = madd::<FMA>(p, z, r + 1.0);
        let scale = f32::from_bits((ni.wrapping_add(127) as u32) << 23);
        out[k] = y * scale;
    }
    out
}

/// The largest f32 not above π/2 (`FRAC_PI_2` as f32 rounds up, past the valid range).
pub const HALF_PI_BELOW: f32 = f32::from_bits(0x3fc9_0fda);

fn sigmoid(t: f32) -> f32 {
    1.0 / (1.0 + (-t).exp())
}

/// Decodes one encoded output value `t` (after de-standardisation) with the standard library's
/// `exp`: the scalar reference of the kernel's vectorised decoding.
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
            in_kind: w.input_scale,
            in_scale: [0.0; INPUT_COUNT],
            in_offset: [0.0; INPUT_COUNT],
            out_std: std::array::from_fn(|k| if k < OUTPUT_COUNT { w.output_std[k] } else { 0.0 }),
            out_mean: std::array::from_fn(|k| if k < OUTPUT_COUNT { w.output_mean[k] } else { 0.0 }),
            slope: w.leaky_relu_slope,
            path: Path::detect(),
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
        self.path = if portable { Path::Portable } else { Path::detect() };
    }

    /// Whether the AVX2+FMA path is in use.
    pub fn uses_fma(&self) -> bool {
        self.path != Path::Portable
    }

    /// The code path in use: `portable`, `avx2+fma` or `avx2+fma+avx512vl`.
    pub fn path_name(&self) -> &'static str {
        match self.path {
            Path::Portable => "portable",
            Path::Avx2 => "avx2+fma",
            Path::Avx512 => "avx2+fma+avx512vl",
        }
    }

    #[inline(always)]
    fn normalise(&self, x: &[f32; INPUT_COUNT]) -> [f32; INPUT_COUNT] {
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
        match self.path {
            // SAFETY: the paths are only chosen when the CPU reports the features (`Path::detect`).
            Path::Avx512 => return unsafe { avx2::raw512(self, x) },
            Path::Avx2 => return unsafe { avx2::raw(self, x) },
            Path::Portable => {}
        }
        self.raw_impl::<false>(x)
    }

    /// Decodes a padded raw row; branch-free over the 16 slots so it vectorises (one vector
    /// `exp` for the logistic and the log outputs).
    #[inline(always)]
    fn decode_row<const FMA: bool>(&self, r: &[f32; OP]) -> [f32; OUTPUT_COUNT] {
        let mut arg = [0f32; OP];
        let mut ang = [0f32; OP];
        for k in 0..OP {
            let t = r[k] * self.out_std[k] + self.out_mean[k];
            let t = t.max(DECODE.lo[k]).min(DECODE.hi[k]);
            arg[k] = t * DECODE.exp_sign[k];
            ang[k] = t * HALF_PI_BELOW;
        }
        let e = exp_lanes::<FMA>(&arg);
        let mut out = [0f32; OUTPUT_COUNT];
        for k in 0..OUTPUT_COUNT {
            let logistic = 1.0 / (1.0 + e[k]);
            out[k] = DECODE.is_logit[k] * logistic + DECODE.is_log[k] * e[k] + DECODE.is_angle[k] * ang[k];
        }
        out
    }

    /// One inference: decoded outputs in `OUTPUT_NAMES` order. Inputs outside the domain are
    /// clamped (NaN to the lower bound); the result is always finite and valid.
    #[inline]
    pub fn forward(&self, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        #[cfg(target_arch = "x86_64")]
        match self.path {
            // SAFETY: the paths are only chosen when the CPU reports the features (`Path::detect`).
            Path::Avx512 => return unsafe { avx2::forward512(self, x) },
            Path::Avx2 => return unsafe { avx2::forward(self, x) },
            Path::Portable => {}
        }
        let r = self.dispatch_raw(x);
        self.decode_row::<false>(&r)
    }

    /// [`LANES`] inferences at once (SIMD across lanes); same semantics as [`Self::forward`].
    pub fn forward_lanes(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        #[cfg(target_arch = "x86_64")]
        match self.path {
            // SAFETY: the paths are only chosen when the CPU reports the features (`Path::detect`).
            Path::Avx512 => return unsafe { avx2::forward_lanes512(self, x) },
            Path::Avx2 => return unsafe { avx2::forward_lanes(self, x) },
            Path::Portable => {}
        }
        let r = self.dispatch_lanes(x);
        std::array::from_fn(|l| self.decode_row::<false>(&r[l]))
    }

    /// Raw outputs of [`Self::forward_lanes`], `[lane][output]`.
    pub fn forward_lanes_raw(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = self.dispatch_lanes(x);
        std::array::from_fn(|l| std::array::from_fn(|k| r[l][k]))
    }

    /// Raw lanes, `[lane][padded output]`.
    #[inline]
    fn dispatch_lanes(&self, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
        #[cfg(target_arch = "x86_64")]
        match self.path {
            // SAFETY: the paths are only chosen when the CPU reports the features (`Path::detect`).
            Path::Avx512 => return unsafe { avx2::lanes512(self, x) },
            Path::Avx2 => return unsafe { avx2::lanes(self, x) },
            Path::Portable => {}
        }
        let r = self.lanes_impl::<false>(x);
        std::array::from_fn(|l| std::array::from_fn(|k| r[k][l]))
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
    /// network output (it comes from the fitted A_d(N, ρ) curve of MODEL.md §3), so the caller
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

/// Decoded kernel outputs as [`AggregatedOutputs`].
pub fn to_outputs(o: &[f32; OUTPUT_COUNT]) -> AggregatedOutputs {
    AggregatedOutputs::from_array(o.map(|v| v as f64))
}

/// Explicit AVX2+FMA versions of the two kernels: accumulators live in registers (the
/// auto-vectorised portable code keeps them in memory), 8 outputs per register.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Mlp, HIDDEN, HP, INPUT_COUNT, LANES, OP, OUTPUT_COUNT};
    use std::arch::x86_64::*;

    /// Loads 8 floats at `p[at..at + 8]`.
    #[inline(always)]
    fn ld(p: &[f32], at: usize) -> __m256 {
        assert!(at + 8 <= p.len());
        // SAFETY: bounds checked above; `loadu` has no alignment requirement. Only reached from
        // functions compiled with AVX2 enabled.
        unsafe { _mm256_loadu_ps(p.as_ptr().add(at)) }
    }

    #[inline(always)]
    fn st(p: &mut [f32], at: usize, v: __m256) {
        assert!(at + 8 <= p.len());
        // SAFETY: as in `ld`.
        unsafe { _mm256_storeu_ps(p.as_mut_ptr().add(at), v) }
    }

    /// One inference; see [`Mlp::forward_raw`]. `P` interleaved partial sums in layers 1 and 2
    /// (2 needs 14 accumulators: only with AVX-512VL's 32 registers).
    #[inline(always)]
    fn raw_body<const P: usize>(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
        // SAFETY: only inlined into functions compiled with AVX2+FMA (checked at load time).
        unsafe { raw_body_inner::<P>(m, x) }
    }

    #[inline(always)]
    unsafe fn raw_body_inner<const P: usize>(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
      unsafe {
        let z = m.normalise(x);
        let slope = _mm256_set1_ps(m.slope);

        // Layer 1: 7 accumulators (56 outputs), one broadcast per input.
        let mut h = [0f32; HP];
        dense_p::<INPUT_COUNT, INPUT_COUNT, P>(&z, &m.w1, &m.b1, slope, &mut h);

        // Layer 2: the same, 50 inputs.
        let h1 = h;
        dense_p::<HIDDEN, HP, P>(&h1, &m.w2, &m.b2, slope, &mut h);

        // Layer 3: 16 outputs = 2 registers, 4 interleaved partial sums to shorten the chains.
        let mut c = [[_mm256_setzero_ps(); 2]; 4];
        c[0] = [ld(&m.b3, 0), ld(&m.b3, 8)];
        let full = HIDDEN / 4 * 4;
        for i0 in (0..full).step_by(4) {
            for (p, cp) in c.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(h[i0 + p]);
                cp[0] = _mm256_fmadd_ps(xb, ld(&m.w3[i0 + p], 0), cp[0]);
                cp[1] = _mm256_fmadd_ps(xb, ld(&m.w3[i0 + p], 8), cp[1]);
            }
        }
        for i in full..HIDDEN {
            let xb = _mm256_set1_ps(h[i]);
            c[0][0] = _mm256_fmadd_ps(xb, ld(&m.w3[i], 0), c[0][0]);
            c[0][1] = _mm256_fmadd_ps(xb, ld(&m.w3[i], 8), c[0][1]);
        }
        let mut out = [0f32; OP];
        for r in 0..2 {
            let s = _mm256_add_ps(_mm256_add_ps(c[0][r], c[1][r]), _mm256_add_ps(c[2][r], c[3][r]));
            st(&mut out, 8 * r, s);
        }
        out
      }
    }

    /// A hidden layer (56 padded outputs = 7 registers) with `P` interleaved partial sums, then
    /// LeakyReLU, stored to `out`.
    #[inline(always)]
    unsafe fn dense_p<const NI: usize, const XW: usize, const P: usize>(
        x: &[f32; XW],
        w: &[[f32; HP]; NI],
        b: &[f32; HP],
        slope: __m256,
        out: &mut [f32; HP],
    ) {
      unsafe {
        let mut a = [[_mm256_setzero_ps(); 7]; P];
        for j in 0..7 {
            a[0][j] = ld(b, 8 * j);
        }
        let full = NI / P * P;
        let mut i = 0;
        while i < full {
            for (p, ap) in a.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(x[i + p]);
                for (j, aj) in ap.iter_mut().enumerate() {
                    *aj = _mm256_fmadd_ps(xb, ld(&w[i + p], 8 * j), *aj);
                }
            }
            i += P;
        }
        while i < NI {
            let xb = _mm256_set1_ps(x[i]);
            for (j, aj) in a[0].iter_mut().enumerate() {
                *aj = _mm256_fmadd_ps(xb, ld(&w[i], 8 * j), *aj);
            }
            i += 1;
        }
        for j in 0..7 {
            let mut v = a[0][j];
            for ap in a.iter().skip(1) {
                v = _mm256_add_ps(v, ap[j]);
            }
            st(out, 8 * j, _mm256_max_ps(v, _mm256_mul_ps(v, slope)));
        }
      }
    }

    /// AVX2+FMA: one chain per accumulator (16 registers).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn raw(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
        raw_body::<1>(m, x)
    }

    /// AVX2+FMA with AVX-512VL's 32 ymm registers: two chains per accumulator.
    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    pub(super) fn raw512(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
        raw_body::<2>(m, x)
    }

    /// Decoded single inference (decoding vectorised with AVX2 too).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn forward(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        m.decode_row::<true>(&raw_body::<1>(m, x))
    }

    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    pub(super) fn forward512(m: &Mlp, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
        m.decode_row::<true>(&raw_body::<2>(m, x))
    }

    /// `L` inferences interleaved: each weight row is read once and used for all `L` inputs, and
    /// the `L × 7` accumulators are independent chains (no latency stall). `L = 2` fits AVX2's 16
    /// registers, `L = 4` AVX-512VL's 32.
    #[inline(always)]
    unsafe fn raw_multi<const L: usize>(m: &Mlp, x: &[[f32; INPUT_COUNT]]) -> [[f32; OP]; L] {
      unsafe {
        let slope = _mm256_set1_ps(m.slope);
        let mut z = [[0f32; INPUT_COUNT]; L];
        for l in 0..L {
            z[l] = m.normalise(&x[l]);
        }
        let mut h1 = [[0f32; HP]; L];
        hidden_multi::<INPUT_COUNT, INPUT_COUNT, L>(&z, &m.w1, &m.b1, slope, &mut h1);
        let mut h = [[0f32; HP]; L];
        hidden_multi::<HIDDEN, HP, L>(&h1, &m.w2, &m.b2, slope, &mut h);
        let mut c = [[_mm256_setzero_ps(); 2]; L];
        for cl in c.iter_mut() {
            *cl = [ld(&m.b3, 0), ld(&m.b3, 8)];
        }
        for i in 0..HIDDEN {
            let w0 = ld(&m.w3[i], 0);
            let w1 = ld(&m.w3[i], 8);
            for (l, cl) in c.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(h[l][i]);
                cl[0] = _mm256_fmadd_ps(xb, w0, cl[0]);
                cl[1] = _mm256_fmadd_ps(xb, w1, cl[1]);
            }
        }
        let mut out = [[0f32; OP]; L];
        for l in 0..L {
            st(&mut out[l], 0, c[l][0]);
            st(&mut out[l], 8, c[l][1]);
        }
        out
      }
    }

    #[inline(always)]
    unsafe fn hidden_multi<const NI: usize, const XW: usize, const L: usize>(
        x: &[[f32; XW]; L],
        w: &[[f32; HP]; NI],
        b: &[f32; HP],
        slope: __m256,
        out: &mut [[f32; HP]; L],
    ) {
      unsafe {
        let mut a = [[_mm256_setzero_ps(); 7]; L];
        for al in a.iter_mut() {
            for (j, aj) in al.iter_mut().enumerate() {
                *aj = ld(b, 8 * j);
            }
        }
        for i in 0..NI {
            for (l, al) in a.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(x[l][i]);
                for (j, aj) in al.iter_mut().enumerate() {
                    *aj = _mm256_fmadd_ps(xb, ld(&w[i], 8 * j), *aj);
                }
            }
        }
        for (l, al) in a.iter().enumerate() {
            for (j, aj) in al.iter().enumerate() {
                st(&mut out[l], 8 * j, _mm256_max_ps(*aj, _mm256_mul_ps(*aj, slope)));
            }
        }
      }
    }

    /// [`LANES`] raw inferences, `[lane][output]`, in groups of 2 (AVX2).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn lanes(m: &Mlp, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
        let mut out = [[0f32; OP]; LANES];
        for g in 0..LANES / 2 {
            // SAFETY: AVX2+FMA are enabled for this function.
            let r = unsafe { raw_multi::<2>(m, &x[2 * g..2 * g + 2]) };
            out[2 * g..2 * g + 2].copy_from_slice(&r);
        }
        out
    }

    /// The same in groups of 4 (AVX-512VL registers).
    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    pub(super) fn lanes512(m: &Mlp, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
        let mut out = [[0f32; OP]; LANES];
        for g in 0..LANES / 4 {
            // SAFETY: AVX2+FMA are enabled for this function.
            let r = unsafe { raw_multi::<4>(m, &x[4 * g..4 * g + 4]) };
            out[4 * g..4 * g + 4].copy_from_slice(&r);
        }
        out
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn forward_lanes(m: &Mlp, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = lanes(m, x);
        let mut out = [[0f32; OUTPUT_COUNT]; LANES];
        for l in 0..LANES {
            out[l] = m.decode_row::<true>(&r[l]);
        }
        out
    }

    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    pub(super) fn forward_lanes512(m: &Mlp, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
        let r = lanes512(m, x);
        let mut out = [[0f32; OUTPUT_COUNT]; LANES];
        for l in 0..LANES {
            out[l] = m.decode_row::<true>(&r[l]);
        }
        out
    }
}

/// Which compiled kernel runs, chosen once at load time from the CPU's features.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Path {
    Portable,
    Avx2,
    Avx512,
}

impl Path {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx2") && has!("fma") {
                if has!("avx512f") && has!("avx512vl") {
                    return Path::Avx512;
                }
                return Path::Avx2;
            }
        }
        Path::Portable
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
