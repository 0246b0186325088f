//! burn's forward pass against the inference kernel on the same weights.

use crate::encode::{network_inputs_with, OutputNorm};
use crate::model::Mlp as BurnMlp;
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT, OUTPUT_NAMES};
use bcsdf::aggregated::domain::{input_domain, sample_input};
use bcsdf::sampling::Rng;
use burn::prelude::*;
use inference::{Encoding, Mlp, Weights, OUTPUT_ENCODING};

/// Pass threshold on the relative difference of decoded outputs.
pub const THRESHOLD: f64 = 1e-5;

/// Relative difference of output `k`: `|a − b| / max(|b|, floor)`, where the floor is π/2 for the
/// angles (their scale: a lobe centre near 0 is compared against the angle range, not against
/// itself) and 1e-30 for the positive outputs (fully relative).
pub fn rel_diff(k: usize, a: f64, b: f64) -> f64 {
    let floor = if OUTPUT_ENCODING[k] == Encoding::Angle { std::f64::consts::FRAC_PI_2 } else { 1e-30 };
    (a - b).abs() / b.abs().max(floor)
}

/// Summary of a parity run.
#[derive(Clone, Debug)]
pub struct ParityReport {
    pub count: usize,
    pub max_abs: f64,
    pub mean_abs: f64,
    pub max_rel: f64,
    pub mean_rel: f64,
    /// Worst relative difference per output.
    pub per_output_max_rel: [f64; OUTPUT_COUNT],
    pub raw_max_abs: f64,
    pub kernel_path: &'static str,
}

impl ParityReport {
    pub fn passed(&self) -> bool {
        self.max_rel <= THRESHOLD
    }
}

impl std::fmt::Display for ParityReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "parity: burn {} vs inference kernel ({} path) on {} inputs", crate::backend::NAME, self.kernel_path, self.count)?;
        writeln!(f, "  raw network outputs: max abs diff {:.3e}", self.raw_max_abs)?;
        writeln!(f, "  decoded outputs: max abs {:.3e}, mean abs {:.3e}, max rel {:.3e}, mean rel {:.3e}", self.max_abs, self.mean_abs, self.max_rel, self.mean_rel)?;
        write!(f, "  worst rel per output:")?;
        for k in 0..OUTPUT_COUNT {
            write!(f, " {}={:.1e}", OUTPUT_NAMES[k], self.per_output_max_rel[k])?;
        }
        writeln!(f)?;
        write!(f, "  threshold {THRESHOLD:.0e} relative: {}", if self.passed() { "PASS" } else { "FAIL" })
    }
}

/// Most inputs `parity --count` accepts (the inputs and both models' outputs are held in
/// memory: 10⁸ inputs are about 17 GB).
pub const MAX_COUNT: usize = 100_000_000;

/// The test inputs: every corner of the domain box (2^13 = 8192) and the domain centre, then
/// random points (`sample_input`: uniform on each input's scale) up to `count` in total.
pub fn inputs(count: usize, seed: u64) -> Vec<[f32; INPUT_COUNT]> {
    let d = input_domain();
    let mut v = Vec::with_capacity(count);
    let corners = 1usize << INPUT_COUNT;
    for c in 0..corners.min(count) {
        v.push(std::array::from_fn(|k| if (c >> k) & 1 == 1 { d[k].1 as f32 } else { d[k].0 as f32 }));
    }
    if v.len() < count {
        v.push(std::array::from_fn(|k| (0.5 * (d[k].0 + d[k].1)) as f32));
    }
    let mut rng = Rng::new(seed);
    while v.len() < count {
        v.push(sample_input(&mut rng).map(|x| x as f32));
    }
    v
}

/// Runs both implementations on `xs` and compares.
pub fn run(weights: &Weights, kernel: &Mlp, xs: &[[f32; INPUT_COUNT]]) -> ParityReport {
    let device = crate::backend::device();
    let model = BurnMlp::from_weights(weights, &device);
    let norm = OutputNorm { mean: weights.output_mean, std: weights.output_std };
    let mut r = ParityReport {
        count: xs.len(),
        max_abs: 0.0,
        mean_abs: 0.0,
        max_rel: 0.0,
        mean_rel: 0.0,
        per_output_max_rel: [0.0; OUTPUT_COUNT],
        raw_max_abs: 0.0,
        kernel_path: kernel.path_name(),
    };
    let (mut sum_abs, mut sum_rel) = (0.0, 0.0);
    for chunk in xs.chunks(8192) {
        let flat: Vec<f32> = chunk.iter().flat_map(|x| network_inputs_with(x, &weights.input_scale)).collect();
        let out = model.forward(Tensor::from_data(TensorData::new(flat, [chunk.len(), INPUT_COUNT]), &device));
        let out = out.into_data().try_to_vec::<f32>().expect("f32 tensor");
        for (x, raw) in chunk.iter().zip(out.chunks_exact(OUTPUT_COUNT)) {
            let burn_dec = norm.decode(raw);
            let kraw = kernel.forward_raw(x);
            let kdec = kernel.forward(x);
            for k in 0..OUTPUT_COUNT {
                r.raw_max_abs = r.raw_max_abs.max((kraw[k] - raw[k]).abs() as f64);
                let a = (kdec[k] as f64 - burn_dec[k]).abs();
                let rel = rel_diff(k, kdec[k] as f64, burn_dec[k]);
                r.max_abs = r.max_abs.max(a);
                r.max_rel = r.max_rel.max(rel);
                r.per_output_max_rel[k] = r.per_output_max_rel[k].max(rel);
                sum_abs += a;
                sum_rel += rel;
            }
        }
    }
    let n = (xs.len() * OUTPUT_COUNT).max(1) as f64;
    r.mean_abs = sum_abs / n;
    r.mean_rel = sum_rel / n;
    r
}
