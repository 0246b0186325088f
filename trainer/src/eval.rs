//! Per-output error of a trained model on the held-out validation rows (the RDM-space error is in
//! [`crate::rdm_eval`]).

use crate::encode::{encode, split};
use bcsdf::aggregated::{OUTPUT_COUNT, OUTPUT_NAMES};
use bcsdf::shard::Shard;
use inference::Mlp;

/// Error statistics of one output over the validation rows.
#[derive(Clone, Copy, Debug, Default)]
pub struct OutputError {
    /// Mean absolute error in physical units.
    pub mae: f64,
    pub rmse: f64,
    pub max_abs: f64,
    /// RMSE in the encoded space (logit / scaled angle / log), i.e. what the loss sees.
    pub rmse_encoded: f64,
}

#[derive(Clone, Debug)]
pub struct EvalReport {
    pub n_val: usize,
    pub per_output: [OutputError; OUTPUT_COUNT],
    /// Mean of the dataset's own fit error on the validation rows.
    pub mean_fit_error: f64,
}

/// Evaluates `model` on the rows that `split(n, val_fraction, seed)` holds out.
pub fn evaluate(model: &Mlp, data: &Shard, val_fraction: f64, seed: u64) -> EvalReport {
    let (_, val) = split(data.len(), val_fraction, seed);
    evaluate_rows(model, data, &val)
}

/// Per-output error on the given rows of `data` (all rows for a held-out set).
pub fn evaluate_rows(model: &Mlp, data: &Shard, val: &[usize]) -> EvalReport {
    let mut per = [OutputError::default(); OUTPUT_COUNT];
    let mut sq = [0.0; OUTPUT_COUNT];
    let mut sq_enc = [0.0; OUTPUT_COUNT];
    for &r in val {
        let pred = model.forward(&data.inputs[r]);
        for k in 0..OUTPUT_COUNT {
            let (p, t) = (pred[k] as f64, data.targets[r][k] as f64);
            let e = (p - t).abs();
            per[k].mae += e;
            per[k].max_abs = per[k].max_abs.max(e);
            sq[k] += e * e;
            sq_enc[k] += (encode(k, p) - encode(k, t)).powi(2);
        }
    }
    let n = val.len().max(1) as f64;
    for k in 0..OUTPUT_COUNT {
        per[k].mae /= n;
        per[k].rmse = (sq[k] / n).sqrt();
        per[k].rmse_encoded = (sq_enc[k] / n).sqrt();
    }
    let mean_fit_error = val.iter().map(|&r| data.fit_error[r] as f64).sum::<f64>() / n;
    EvalReport { n_val: val.len(), per_output: per, mean_fit_error }
}

impl std::fmt::Display for EvalReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "validation rows: {}", self.n_val)?;
        writeln!(f, "{:<11} {:>11} {:>11} {:>11} {:>13}", "output", "MAE", "RMSE", "max |err|", "RMSE encoded")?;
        for k in 0..OUTPUT_COUNT {
            let e = &self.per_output[k];
            writeln!(f, "{:<11} {:>11.3e} {:>11.3e} {:>11.3e} {:>13.3e}", OUTPUT_NAMES[k], e.mae, e.rmse, e.max_abs, e.rmse_encoded)?;
        }
        write!(f, "mean fit error of the dataset on these rows: {:.3e}", self.mean_fit_error)
    }
}
