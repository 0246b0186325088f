//! The training loop: Adam on the MSE of standardised encoded outputs plus an energy term, cosine
//! learning-rate decay, early stopping on the validation loss, best weights kept.
//!
//! **Energy term.** u and A_t, A_m, A_b are learned through a logit and logarithms; a least-squares
//! fit in that space predicts the conditional mean of log A, i.e. a geometric mean, which is
//! systematically below the arithmetic mean the energy needs (a lossless bundle then renders
//! dark). So these four outputs are also compared after decoding, in physical units scaled by the
//! standard deviation of each target: loss = MSE(encoded) + w·mean_k((decode(out_k) − t_k)/σ_k)²
//! over k ∈ {u, A_t, A_m, A_b}, w = `energy_weight`. The network and the kernel are unchanged.

use crate::encode::{network_inputs, shuffle, split, OutputNorm};
use crate::lossless_term::LosslessTerm;
use crate::model::{Mlp, LEAKY_RELU_SLOPE};
use anyhow::{bail, Result};
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};
use bcsdf::aggregated::domain::{input_domain, INPUT_SCALE};
use bcsdf::shard::Shard;
use bcsdf::sampling::Rng;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use indicatif::{ProgressBar, ProgressStyle};
use inference::Weights;
use std::collections::BTreeMap;

/// Hyper-parameters of one run.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    pub max_epochs: usize,
    pub batch_size: usize,
    /// Initial learning rate; decays with a cosine to `lr_min` over `max_epochs`.
    pub lr: f64,
    pub lr_min: f64,
    pub val_fraction: f64,
    /// Stop after this many epochs without a relative validation improvement of 1e-4.
    pub patience: usize,
    pub seed: u64,
    pub progress: bool,
    /// L2 penalty added to the gradients by Adam (0: none).
    pub weight_decay: f64,
    /// Weight of the decoded-energy term (see the module documentation; 0: encoded MSE only).
    pub energy_weight: f64,
    /// Weight of the RDM-space term ([`crate::map_term`]; 0: off). Needs shards with maps.
    pub map_weight: f64,
    /// Weight of the lossless-energy term ([`crate::lossless_term`]; 0: off).
    pub lossless_weight: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self { max_epochs: 200, batch_size: 256, lr: 3e-3, lr_min: 3e-5, val_fraction: 0.1, patience: 20, seed: 1, progress: true, weight_decay: 0.0, energy_weight: 1.0, map_weight: 0.0, lossless_weight: 0.0 }
    }
}

/// Lossless points the term draws from during training, and the disjoint ones it is validated on
/// (a few seconds to build: one fiber's tables each).
pub const LOSSLESS_TRAIN_POINTS: usize = 16384;
pub const LOSSLESS_VALID_POINTS: usize = 2048;

/// One row of the loss curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpochRecord {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    pub lr: f64,
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct TrainResult {
    /// The best weights (lowest validation loss); metadata still empty.
    pub weights: Weights,
    pub history: Vec<EpochRecord>,
    pub best_epoch: usize,
    pub best_val_loss: f64,
    pub n_train: usize,
    pub n_val: usize,
    pub seconds: f64,
}

/// Learning rate at `epoch` (0-based) of a cosine schedule.
pub fn lr_at(cfg: &TrainConfig, epoch: usize) -> f64 {
    let t = epoch as f64 / cfg.max_epochs.max(1) as f64;
    cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + (std::f64::consts::PI * t).cos())
}

fn gather(rows: &[usize], x: &[[f32; INPUT_COUNT]], y: &[[f32; OUTPUT_COUNT]]) -> (Vec<f32>, Vec<f32>) {
    let xb = rows.iter().flat_map(|&r| x[r]).collect();
    let yb = rows.iter().flat_map(|&r| y[r]).collect();
    (xb, yb)
}

/// Outputs with a decoded-energy term: u and A_t, A_m, A_b.
pub const ENERGY_OUTPUTS: [usize; 4] = [0, 7, 8, 9];

/// The constants of the energy term, as per-column rows (zero outside [`ENERGY_OUTPUTS`]).
#[derive(Clone, Debug)]
pub struct EnergyTerm {
    pub weight: f64,
    std: [f32; OUTPUT_COUNT],
    mean: [f32; OUTPUT_COUNT],
    is_logit: [f32; OUTPUT_COUNT],
    is_log: [f32; OUTPUT_COUNT],
    /// 1/σ of the physical target per energy output.
    inv_scale: [f32; OUTPUT_COUNT],
}

impl EnergyTerm {
    pub fn new(weight: f64, norm: &OutputNorm, targets: &[[f32; OUTPUT_COUNT]], rows: &[usize]) -> Self {
        let mut t = EnergyTerm { weight, std: norm.std, mean: norm.mean, is_logit: [0.0; OUTPUT_COUNT], is_log: [0.0; OUTPUT_COUNT], inv_scale: [0.0; OUTPUT_COUNT] };
        for k in ENERGY_OUTPUTS {
            let n = rows.len().max(1) as f64;
            let m = rows.iter().map(|&r| targets[r][k] as f64).sum::<f64>() / n;
            let v = rows.iter().map(|&r| (targets[r][k] as f64 - m).powi(2)).sum::<f64>() / n;
            t.inv_scale[k] = (1.0 / v.sqrt().max(1e-3)) as f32;
            if k == 0 { t.is_logit[k] = 1.0 } else { t.is_log[k] = 1.0 }
        }
        t
    }

    /// The physical targets of `rows` on the energy columns (zero elsewhere).
    fn targets(rows: &[usize], targets: &[[f32; OUTPUT_COUNT]]) -> Vec<f32> {
        rows.iter().flat_map(|&r| std::array::from_fn::<f32, OUTPUT_COUNT, _>(|k| if ENERGY_OUTPUTS.contains(&k) { targets[r][k] } else { 0.0 })).collect()
    }

    /// Host evaluation of the term for one row (raw standardised outputs, physical targets).
    fn row(&self, out: &[f32], target: &[f32; OUTPUT_COUNT]) -> f64 {
        ENERGY_OUTPUTS
            .iter()
            .map(|&k| {
                let enc = out[k] as f64 * self.std[k] as f64 + self.mean[k] as f64;
                let phys = crate::encode::decode(k, enc);
                ((phys - target[k] as f64) * self.inv_scale[k] as f64).powi(2)
            })
            .sum::<f64>()
            / ENERGY_OUTPUTS.len() as f64
    }

    /// The term on a batch of raw outputs, as an autodiff tensor.
    fn tensor(&self, out: Tensor<2>, target: Tensor<2>, b: usize, device: &Device) -> Tensor<1> {
        let row = |v: &[f32; OUTPUT_COUNT]| Tensor::<2>::from_data(TensorData::new(v.repeat(b), [b, OUTPUT_COUNT]), device);
        let enc = out * row(&self.std) + row(&self.mean);
        let logistic = burn::tensor::activation::sigmoid(enc.clone());
        let ln_floor = inference::weights::LOG_FLOOR.ln();
        let ex = enc.clamp(ln_floor, inference::weights::LOG_MAX).exp();
        let phys = logistic * row(&self.is_logit) + ex * row(&self.is_log);
        ((phys - target) * row(&self.inv_scale)).square().sum().div_scalar((b * ENERGY_OUTPUTS.len()) as f64)
    }
}

/// Validation loss of the (non-autodiff) model over `rows`: MSE in standardised encoded space plus
/// the energy term.
pub fn mse(
    model: &Mlp,
    rows: &[usize],
    x: &[[f32; INPUT_COUNT]],
    y: &[[f32; OUTPUT_COUNT]],
    energy: Option<(&EnergyTerm, &[[f32; OUTPUT_COUNT]])>,
    device: &Device,
) -> f64 {
    let mut sum = 0.0;
    let mut esum = 0.0;
    for chunk in rows.chunks(4096) {
        let (xb, yb) = gather(chunk, x, y);
        let out = model.forward(Tensor::from_data(TensorData::new(xb, [chunk.len(), INPUT_COUNT]), device));
        let out = out.into_data().try_to_vec::<f32>().expect("f32 tensor");
        sum += out.iter().zip(&yb).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>();
        if let Some((term, targets)) = energy {
            for (i, &r) in chunk.iter().enumerate() {
                esum += term.row(&out[i * OUTPUT_COUNT..(i + 1) * OUTPUT_COUNT], &targets[r]);
            }
        }
    }
    let n = rows.len().max(1) as f64;
    sum / (n * OUTPUT_COUNT as f64) + energy.map_or(0.0, |(t, _)| t.weight * esum / n)
}

/// The raw network outputs of `rows`, row-major.
pub fn raw_outputs(model: &Mlp, rows: &[usize], x: &[[f32; INPUT_COUNT]], device: &Device) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() * OUTPUT_COUNT);
    for chunk in rows.chunks(4096) {
        let xb: Vec<f32> = chunk.iter().flat_map(|&r| x[r]).collect();
        let o = model.forward(Tensor::from_data(TensorData::new(xb, [chunk.len(), INPUT_COUNT]), device));
        out.extend(o.into_data().try_to_vec::<f32>().expect("f32 tensor"));
    }
    out
}

/// Assembles a weights file body from host layers and the normalisation.
pub fn weights_from(layers: [Vec<f32>; 6], norm: &OutputNorm) -> Weights {
    let [l1_weight, l1_bias, l2_weight, l2_bias, l3_weight, l3_bias] = layers;
    let d = input_domain();
    Weights {
        l1_weight,
        l1_bias,
        l2_weight,
        l2_bias,
        l3_weight,
        l3_bias,
        input_min: d.map(|p| p.0 as f32),
        input_max: d.map(|p| p.1 as f32),
        input_scale: INPUT_SCALE,
        output_mean: norm.mean,
        output_std: norm.std,
        leaky_relu_slope: LEAKY_RELU_SLOPE as f32,
        metadata: BTreeMap::new(),
    }
}

/// Trains on `data` with `cfg`.
pub fn train(data: &Shard, cfg: &TrainConfig) -> Result<TrainResult> {
    if data.len() < 2 {
        bail!("the dataset holds {} samples; training needs at least 2", data.len());
    }
    if cfg.batch_size == 0 || cfg.max_epochs == 0 {
        bail!("batch size and epochs must be positive");
    }
    if !(cfg.val_fraction > 0.0 && cfg.val_fraction < 1.0) {
        bail!("validation fraction {} must lie in (0, 1)", cfg.val_fraction);
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0 && cfg.lr_min.is_finite() && cfg.lr_min >= 0.0) {
        bail!("learning rates must be finite and positive");
    }
    if !(cfg.energy_weight.is_finite() && cfg.energy_weight >= 0.0) {
        bail!("energy weight {} must be finite and >= 0", cfg.energy_weight);
    }
    if !(cfg.map_weight.is_finite() && cfg.map_weight >= 0.0) {
        bail!("map weight {} must be finite and >= 0", cfg.map_weight);
    }
    if !(cfg.lossless_weight.is_finite() && cfg.lossless_weight >= 0.0) {
        bail!("lossless weight {} must be finite and >= 0", cfg.lossless_weight);
    }
    let mut lossless = if cfg.lossless_weight > 0.0 {
        Some(LosslessTerm::new(cfg.lossless_weight, LOSSLESS_TRAIN_POINTS, LOSSLESS_VALID_POINTS, (cfg.batch_size / 4).max(1), cfg.seed)?)
    } else {
        None
    };
    let map = if cfg.map_weight > 0.0 { Some(crate::map_term::MapTerm::new(cfg.map_weight, data)?) } else { None };
    let start = std::time::Instant::now();
    let (train_rows, val_rows) = split(data.len(), cfg.val_fraction, cfg.seed);
    let norm = OutputNorm::fit(&data.targets, &train_rows);
    let x: Vec<[f32; INPUT_COUNT]> = data.inputs.iter().map(network_inputs).collect();
    let y: Vec<[f32; OUTPUT_COUNT]> = data.targets.iter().map(|t| norm.standardise(t)).collect();
    let energy = (cfg.energy_weight > 0.0).then(|| EnergyTerm::new(cfg.energy_weight, &norm, &data.targets, &train_rows));

    let device = crate::backend::device().autodiff();
    let valid_device = crate::backend::device();
    let mut model = Mlp::init(cfg.seed, &device);
    let decay = (cfg.weight_decay > 0.0).then(|| WeightDecayConfig::new(cfg.weight_decay as f32));
    let mut optim = AdamConfig::new().with_epsilon(1e-8).with_weight_decay(decay).init();
    let mut rng = Rng::new(cfg.seed ^ 0x0062_6174_6368);
    let mut order = train_rows.clone();
    let steps_per_epoch = order.len().div_ceil(cfg.batch_size);
    let bar = if cfg.progress {
        let b = ProgressBar::new((steps_per_epoch * cfg.max_epochs) as u64);
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} steps {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    } else {
        ProgressBar::hidden()
    };

    let mut history = Vec::new();
    let mut best = (f64::INFINITY, 0usize, model.valid().layers());
    let mut stale = 0;
    for epoch in 0..cfg.max_epochs {
        let lr = lr_at(cfg, epoch);
        shuffle(&mut order, &mut rng);
        let mut train_sum = 0.0;
        for batch in order.chunks(cfg.batch_size) {
            let (xb, yb) = gather(batch, &x, &y);
            let xt = Tensor::<2>::from_data(TensorData::new(xb, [batch.len(), INPUT_COUNT]), &device);
            let yt = Tensor::<2>::from_data(TensorData::new(yb, [batch.len(), OUTPUT_COUNT]), &device);
            let out = model.forward(xt);
            let mut loss = (out.clone() - yt).square().mean();
            if let Some(term) = &energy {
                let tt = Tensor::<2>::from_data(TensorData::new(EnergyTerm::targets(batch, &data.targets), [batch.len(), OUTPUT_COUNT]), &device);
                loss = loss + term.tensor(out.clone(), tt, batch.len(), &device).mul_scalar(term.weight);
            }
            let mut lv = loss.clone().into_scalar::<f32>() as f64;
            if let Some(term) = &map {
                // The map's gradient from the host, entered as a constant upstream gradient.
                let raw = out.clone().into_data().try_to_vec::<f32>().expect("f32 tensor");
                let (ml, g) = term.batch(&norm, batch, &raw);
                let gt = Tensor::<2>::from_data(TensorData::new(g, [batch.len(), OUTPUT_COUNT]), &device);
                loss = loss + (out * gt).sum().mul_scalar(term.weight);
                lv += term.weight * ml;
            }
            if let Some(term) = &mut lossless {
                let points = term.next_batch();
                let xl = Tensor::<2>::from_data(TensorData::new(LosslessTerm::inputs(&points), [points.len(), INPUT_COUNT]), &device);
                let out = model.forward(xl);
                let raw = out.clone().into_data().try_to_vec::<f32>().expect("f32 tensor");
                let (ll, g) = LosslessTerm::batch(&norm, &points, &raw);
                let gt = Tensor::<2>::from_data(TensorData::new(g, [points.len(), OUTPUT_COUNT]), &device);
                loss = loss + (out * gt).sum().mul_scalar(term.weight);
                lv += term.weight * ll;
            }
            if !lv.is_finite() {
                bail!("training diverged at epoch {epoch}: loss is {lv}; lower --lr");
            }
            train_sum += lv * batch.len() as f64;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(lr, model, grads);
            bar.inc(1);
        }
        let train_loss = train_sum / order.len() as f64;
        let valid = model.valid();
        let mut val_loss = mse(&valid, &val_rows, &x, &y, energy.as_ref().map(|t| (t, data.targets.as_slice())), &valid_device);
        if let Some(term) = &map {
            val_loss += term.weight * term.mean(&norm, &val_rows, &raw_outputs(&valid, &val_rows, &x, &valid_device));
        }
        if let Some(term) = &lossless {
            let xl = LosslessTerm::inputs(&term.valid);
            let out = valid.forward(Tensor::from_data(TensorData::new(xl, [term.valid.len(), INPUT_COUNT]), &valid_device));
            let raw = out.into_data().try_to_vec::<f32>().expect("f32 tensor");
            val_loss += term.weight * LosslessTerm::batch(&norm, &term.valid, &raw).0;
        }
        history.push(EpochRecord { epoch, train_loss, val_loss, lr });
        bar.set_message(format!("epoch {epoch} train {train_loss:.3e} val {val_loss:.3e} best {:.3e}", best.0.min(val_loss)));
        if val_loss < best.0 * (1.0 - 1e-4) {
            best = (val_loss, epoch, valid.layers());
            stale = 0;
        } else {
            stale += 1;
            if stale >= cfg.patience {
                bar.println(format!("early stop at epoch {epoch}: no improvement for {} epochs", cfg.patience));
                break;
            }
        }
    }
    bar.finish_and_clear();
    let (best_val_loss, best_epoch, layers) = best;
    Ok(TrainResult {
        weights: weights_from(layers, &norm),
        history,
        best_epoch,
        best_val_loss,
        n_train: train_rows.len(),
        n_val: val_rows.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The loss curve as CSV text.
pub fn history_csv(history: &[EpochRecord]) -> String {
    let mut s = String::from("epoch,train_loss,val_loss,lr\n");
    for r in history {
        s.push_str(&format!("{},{:.6e},{:.6e},{:.6e}\n", r.epoch, r.train_loss, r.val_loss, r.lr));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::synthetic::synthetic_shard;

    #[test]
    fn energy_term_tensor_and_host_agree_and_vanish_at_the_target() {
        let data = synthetic_shard(64, 3, "energy term test");
        let rows: Vec<usize> = (0..64).collect();
        let norm = OutputNorm::fit(&data.targets, &rows);
        let term = EnergyTerm::new(1.0, &norm, &data.targets, &rows);
        let device = crate::backend::device();
        // Raw outputs that decode to the targets: the term is ~0 (up to the clamps of the decode).
        let exact: Vec<f32> = rows.iter().flat_map(|&r| norm.standardise(&data.targets[r])).collect();
        let mut rng = Rng::new(5);
        let noisy: Vec<f32> = exact.iter().map(|v| v + (rng.uniform() as f32 - 0.5)).collect();
        for (raw, want_zero) in [(&exact, true), (&noisy, false)] {
            let host: f64 = rows.iter().map(|&r| term.row(&raw[r * OUTPUT_COUNT..(r + 1) * OUTPUT_COUNT], &data.targets[r])).sum::<f64>() / 64.0;
            let t = term.tensor(
                Tensor::<2>::from_data(TensorData::new(raw.clone(), [64, OUTPUT_COUNT]), &device),
                Tensor::<2>::from_data(TensorData::new(EnergyTerm::targets(&rows, &data.targets), [64, OUTPUT_COUNT]), &device),
                64,
                &device,
            );
            let tensor = t.into_scalar::<f32>() as f64;
            assert!((host - tensor).abs() <= 1e-4 * host.max(1e-3), "host {host} vs tensor {tensor}");
            assert_eq!(host < 1e-4, want_zero, "term {host}");
        }
    }

    fn tiny() -> TrainConfig {
        TrainConfig { max_epochs: 3, batch_size: 64, progress: false, seed: 9, ..TrainConfig::default() }
    }

    #[test]
    fn retraining_with_the_same_seed_reproduces_the_model() {
        let data = synthetic_shard(400, 2, "test");
        let a = train(&data, &tiny()).unwrap();
        let b = train(&data, &tiny()).unwrap();
        let max_diff = a
            .weights
            .l2_weight
            .iter()
            .zip(&b.weights.l2_weight)
            .chain(a.weights.l3_weight.iter().zip(&b.weights.l3_weight))
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(max_diff <= 1e-5, "weights differ by {max_diff}");
        assert!((a.best_val_loss - b.best_val_loss).abs() <= 1e-6 * a.best_val_loss);
        // And the loss went down.
        assert!(a.history.last().unwrap().train_loss < a.history[0].train_loss, "{:?}", a.history);
        let c = train(&data, &TrainConfig { seed: 10, ..tiny() }).unwrap();
        assert_ne!(a.weights.l1_weight, c.weights.l1_weight);
        // Weight decay shrinks the weights (same seed, same batches).
        let d = train(&data, &TrainConfig { weight_decay: 0.5, ..tiny() }).unwrap();
        let norm = |w: &Weights| w.l2_weight.iter().chain(&w.l3_weight).map(|x| x * x).sum::<f32>();
        assert!(norm(&d.weights) < norm(&a.weights), "{} vs {}", norm(&d.weights), norm(&a.weights));
    }

    #[test]
    fn cosine_schedule_ends_near_lr_min() {
        let cfg = TrainConfig { max_epochs: 100, lr: 1e-2, lr_min: 1e-4, ..TrainConfig::default() };
        assert!((lr_at(&cfg, 0) - 1e-2).abs() < 1e-12);
        assert!(lr_at(&cfg, 99) < 2e-4 && lr_at(&cfg, 99) > 1e-4);
        assert!((0..99).all(|e| lr_at(&cfg, e + 1) < lr_at(&cfg, e)));
    }
}
