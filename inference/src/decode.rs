//! Output decoding: de-standardise the network's raw outputs, clamp each to its encoding's range
//! and map it back to a physical value.
//!
//! The kernels use [`Layers::decode_row`], branch-free over the [`OP`] padded slots so it vectorises
//! (one vector `exp` serves the logistic and the log outputs); [`decode_value`] is its scalar
//! reference on the standard library's `exp`. Padding slots have all-zero constants and decode
//! to 0.

use crate::kernel::madd;
use crate::layers::{Layers, OP};
use crate::weights::{self, Encoding, OUTPUT_ENCODING};
use bcsdf::aggregated::{AggregatedOutputs, OUTPUT_COUNT};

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
        (d.lo[k], d.hi[k]) = clamp_range(OUTPUT_ENCODING[k]);
        match OUTPUT_ENCODING[k] {
            Encoding::Logit => {
                d.exp_sign[k] = -1.0;
                d.is_logit[k] = 1.0;
            }
            Encoding::Angle => d.is_angle[k] = 1.0,
            Encoding::Log => {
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

/// The range the kernel clamps an encoded output `t` to before decoding it (what the exporters
/// write, so that exported code clamps exactly where the kernel does).
pub(crate) const fn clamp_range(e: Encoding) -> (f32, f32) {
    match e {
        Encoding::Logit => (-weights::LOGIT_LIMIT as f32, weights::LOGIT_LIMIT as f32),
        Encoding::Angle => (-1.0, 1.0),
        Encoding::Log => (LOG_FLOOR_LN, weights::LOG_MAX as f32),
    }
}

/// `exp` for |x| ≤ 80 on 16 slots at once (Cephes `expf`: Cody–Waite reduction and a degree-6
/// polynomial, within 2 ulp); vectorises.
#[inline(always)]
pub(crate) fn exp_lanes<const FMA: bool>(x: &[f32; OP]) -> [f32; OP] {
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

impl Layers {
    /// Decodes a padded raw row. The FMA kernels pass `FMA = true` (one instruction inside their
    /// `target_feature` functions), the portable one `false`.
    #[inline(always)]
    pub(crate) fn decode_row<const FMA: bool>(&self, r: &[f32; OP]) -> [f32; OUTPUT_COUNT] {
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
}

/// Decoded kernel outputs as [`AggregatedOutputs`].
pub fn to_outputs(o: &[f32; OUTPUT_COUNT]) -> AggregatedOutputs {
    AggregatedOutputs::from_array(o.map(|v| v as f64))
}
