//! # inference — the aggregated-fur MLP as a fixed-size CPU kernel
//!
//! Evaluates the 13 → 50 → 50 → 15 network of Zhu et al. 2022 (described in `docs/model.md`) at
//! every aggregated shading event: no burn, no allocation per call, sizes fixed at compile time.
//!
//! - [`Mlp::forward`], [`Mlp::forward_lanes`], [`Mlp::forward_batch`]: decoded physical outputs
//!   in [`OUTPUT_NAMES`](bcsdf::aggregated::OUTPUT_NAMES) order for 1, [`LANES`] or any number of
//!   inputs. Inputs are clamped to the model's domain (NaN to the lower bound); outputs are always
//!   finite and valid.
//! - [`Mlp::predict`], [`Mlp::predict_rgb`], [`Mlp::predict_params`]: the caller-facing API on
//!   `f64` values, which rejects NaN.
//! - [`default_model`]: the model embedded from `models/default.safetensors`; [`weights`] is the
//!   file format.
//! - [`export`]: a model as a C header, a GLSL shader or JSON, for evaluation in other renderers.
//!
//! The compiled code path (portable, AVX2, AVX-512VL) is chosen once at load time from the CPU's
//! features; [`Mlp::path_name`] reports it.

// Index loops over fixed-size arrays are the clearest form of the kernels (and what LLVM unrolls).
#![allow(clippy::needless_range_loop)]

mod decode;
pub mod export;
mod kernel;
mod layers;
mod model;
pub mod weights;

pub use decode::{decode_value, to_outputs, HALF_PI_BELOW};
pub use layers::{FiberPrefix, LANES};
pub use model::{default_model, shared_default_model, InferenceError, Mlp, DEFAULT_MODEL_BYTES, MULTIPLY_ADDS};
pub use weights::{Encoding, InputScale, Weights, WeightsError, HIDDEN, OUTPUT_ENCODING};

#[cfg(test)]
mod tests;
