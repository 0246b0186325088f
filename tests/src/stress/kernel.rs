//! The inference kernel: the detected SIMD path against the portable path on the embedded model,
//! single inferences against [`Mlp::forward_lanes`], for inputs in the domain, at its bounds and
//! beyond (subnormals, ±1e6, ±Inf, NaN). Outputs must be finite and valid on every path.

use super::{Check, Component, Kind};
use bcsdf::aggregated::domain::{check_outputs, sample_input};
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT, OUTPUT_NAMES};
use bcsdf::sampling::Rng;
use inference::{Encoding, Mlp, DEFAULT_MODEL_BYTES, LANES, OUTPUT_ENCODING};

/// Bound on the relative difference between two kernel paths. Both evaluate the same f32
/// network; the FMA path rounds each multiply-add once instead of twice and sums in a different
/// order, so hidden activations differ by a few ulps (~1e-7 relative) per layer; the log-encoded
/// outputs turn an absolute error of the pre-activation into a relative one, and ~100-term sums
/// with cancellation amplify it. `inference`'s own tests bound each path against an f64
/// reference by 1e-5, so two paths may differ by 2e-5; 1e-4 leaves margin for the embedded
/// model's larger activations. Angles are compared relative to π/2 (absolute error).
pub const PATH_TOL: f64 = 1e-4;

/// Case: 13 inputs (f32 values stored exactly as f64).
#[derive(Debug)]
pub struct KernelStress {
    simd: Box<Mlp>,
    portable: Box<Mlp>,
}

impl KernelStress {
    pub fn new() -> Self {
        let simd = Mlp::from_bytes(DEFAULT_MODEL_BYTES).expect("embedded model");
        let mut portable = Mlp::from_bytes(DEFAULT_MODEL_BYTES).expect("embedded model");
        portable.set_portable(true);
        Self { simd, portable }
    }
    /// The two paths compared, e.g. `avx2+fma vs portable`.
    pub fn paths(&self) -> String {
        format!("{} vs {}", self.simd.path_name(), self.portable.path_name())
    }
}

impl Default for KernelStress {
    fn default() -> Self {
        Self::new()
    }
}

const SPECIAL: [f32; 14] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    1e6,
    -1e6,
    1e-40,
    -1e-40,
    f32::MIN_POSITIVE,
    1.4e-45,
    0.0,
    -0.0,
    f32::MAX,
    -f32::MAX,
    1.0,
];

fn floor(k: usize) -> f64 {
    if OUTPUT_ENCODING[k] == Encoding::Angle { std::f64::consts::FRAC_PI_2 } else { 1e-30 }
}

impl Component for KernelStress {
    fn name(&self) -> &'static str {
        "inference kernel"
    }
    fn other_name(&self) -> &'static str {
        "invalid output, SIMD ≠ portable, lanes ≠ single"
    }
    fn applies(&self) -> [bool; 3] {
        [false, false, false]
    }
    fn arity(&self) -> usize {
        INPUT_COUNT
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let mut x = sample_input(rng).map(|v| v as f32);
        let dom = self.simd.domain();
        let mode = rng.uniform();
        for k in 0..INPUT_COUNT {
            let y = rng.uniform();
            if mode < 0.3 && y < 0.15 {
                x[k] = SPECIAL[rng.below(SPECIAL.len() as u64) as usize];
            } else if mode < 0.5 && y < 0.3 {
                // Domain bounds and one f32 ulp outside.
                let (lo, hi) = dom[k];
                x[k] = [lo, hi, f32::from_bits(lo.to_bits().wrapping_sub(1)), hi * (1.0 + f32::EPSILON)][rng.below(4) as usize];
            } else if mode < 0.6 && y < 0.3 {
                let m = (rng.uniform() * 12.0 - 6.0).exp() as f32;
                x[k] = if rng.uniform() < 0.5 { m } else { -m };
            }
        }
        x.iter().map(|&v| v as f64).collect()
    }
    fn check(&self, v: &[f64], c: &mut Check<'_>) {
        let x: [f32; INPUT_COUNT] = std::array::from_fn(|k| v[k] as f32);
        let a = self.simd.forward(&x);
        let b = self.portable.forward(&x);
        let lanes_a = self.simd.forward_lanes(&[x; LANES]);
        let lanes_b = self.portable.forward_lanes(&[x; LANES]);
        for (name, o) in [("SIMD", &a), ("portable", &b), ("SIMD lanes", &lanes_a[LANES - 1]), ("portable lanes", &lanes_b[0])] {
            for k in 0..OUTPUT_COUNT {
                let y = o[k] as f64;
                if OUTPUT_ENCODING[k] == Encoding::Angle {
                    c.finite(OUTPUT_NAMES[k], y);
                } else {
                    c.value(OUTPUT_NAMES[k], y);
                }
            }
            if let Err((k, rule)) = check_outputs(&o.map(|y| y as f64)) {
                c.ensure(Kind::Other, false, || format!("{name} output {} = {}: {rule}", OUTPUT_NAMES[k], o[k]));
            }
        }
        for k in 0..OUTPUT_COUNT {
            let n = OUTPUT_NAMES[k];
            c.relative(Kind::Other, &format!("{n}: SIMD vs portable"), a[k] as f64, b[k] as f64, floor(k), PATH_TOL);
            c.relative(Kind::Other, &format!("{n}: SIMD lanes vs single"), lanes_a[LANES - 1][k] as f64, a[k] as f64, floor(k), PATH_TOL);
            c.relative(Kind::Other, &format!("{n}: portable lanes vs single"), lanes_b[0][k] as f64, b[k] as f64, floor(k), PATH_TOL);
        }
    }
}
