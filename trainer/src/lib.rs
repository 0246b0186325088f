//! # trainer — trains, exports, evaluates and checks the aggregated-fur MLP
//!
//! burn 0.22, by default on the pure-Rust `flex` CPU backend ([`backend`]). The binary `trainer`
//! has the subcommands `synth` (synthetic dataset shards), `train`, `eval` and `parity`; see the
//! README.

#![allow(clippy::needless_range_loop)]

pub mod backend;
pub mod encode;
pub mod eval;
pub mod lossless_term;
pub mod map_term;
pub mod model;
pub mod parity;
pub mod plot;
pub mod rdm_eval;
pub mod train;

use anyhow::{Context, Result};
use bcsdf::aggregated::domain::{input_domain, INPUT_SCALE};
use bcsdf::io::write_atomic;
use bcsdf::shard::Shard;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use train::{TrainConfig, TrainResult};

/// Metadata note written into every model trained on synthetic data.
pub const SYNTHETIC_NOTE: &str = "PLACEHOLDER: trained on the synthetic dataset of bcsdf::synthetic::synthetic_shard, \
not on simulated RDM fits; its outputs carry no physical meaning. Retrain on the simulator dataset \
(see trainer/README.md).";

/// The provenance metadata of a trained model.
pub fn model_metadata(data: &Shard, cfg: &TrainConfig, res: &TrainResult, command: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let domain: Vec<[f64; 2]> = input_domain().iter().map(|&(a, b)| [a, b]).collect();
    m.insert("domain".into(), serde_json::to_string(&domain).unwrap_or_default());
    // Informational (the kernel reads the `norm.input_scale` tensor): each input's scale by name.
    let scales: Vec<&str> = INPUT_SCALE.iter().map(|s| s.name()).collect();
    m.insert("input_scale".into(), serde_json::to_string(&scales).unwrap_or_default());
    m.insert("training_data_hash".into(), encode::data_hash(data));
    m.insert("training_data_source".into(), data.info.source.clone());
    m.insert("training_data_rows".into(), data.len().to_string());
    if let Some(f) = &data.info.fiber_model {
        // The single-fiber model the data was simulated with: the renderer compares its own.
        m.insert("fiber_model".into(), f.clone());
    }
    m.insert("training_command".into(), command.to_string());
    m.insert("seed".into(), cfg.seed.to_string());
    m.insert("val_fraction".into(), cfg.val_fraction.to_string());
    m.insert("batch_size".into(), cfg.batch_size.to_string());
    m.insert("lr".into(), format!("{} cosine to {}", cfg.lr, cfg.lr_min));
    m.insert("optimizer".into(), format!("adam(beta1=0.9, beta2=0.999, eps=1e-8, weight_decay={})", cfg.weight_decay));
    m.insert(
        "loss".into(),
        format!(
            "mse of standardised encoded outputs + {} x decoded-energy term (u, A_t, A_m, A_b; trainer::train) + {} x RDM-space term (trainer::map_term) + {} x lossless-energy term (trainer::lossless_term)",
            cfg.energy_weight, cfg.map_weight, cfg.lossless_weight
        ),
    );
    m.insert("epochs_run".into(), res.history.len().to_string());
    m.insert("best_epoch".into(), res.best_epoch.to_string());
    m.insert("val_loss".into(), format!("{:.6e}", res.best_val_loss));
    m.insert("n_train".into(), res.n_train.to_string());
    m.insert("n_val".into(), res.n_val.to_string());
    m.insert("trainer".into(), format!("furlod trainer {} (burn 0.22.1, {})", env!("CARGO_PKG_VERSION"), backend::NAME));
    if data.info.source.starts_with("synthetic") {
        m.insert("note".into(), SYNTHETIC_NOTE.into());
    } else {
        m.insert(
            "note".into(),
            format!(
                "trained on simulator data: {} (fiber, bundle, θ_i) → fitted-output pairs of simulated bundle RDMs \
                 (first shard: {}); see training_command",
                data.len(),
                data.info.source
            ),
        );
    }
    m
}

/// A command line for a model's `training_command`: the arguments joined by spaces, except that a
/// run of more than four values after `--data` (a glob the shell expanded into hundreds of shard
/// paths) is written as its first and last path and a count; the shards themselves are identified
/// by `training_data_hash`.
pub fn compact_command(args: &[String]) -> String {
    let mut out: Vec<String> = Vec::with_capacity(args.len());
    let mut i = 0;
    while i < args.len() {
        out.push(args[i].clone());
        if args[i] == "--data" {
            let run = args[i + 1..].iter().take_while(|a| !a.starts_with("--")).count();
            if run > 4 {
                out.push(format!("{} … {} ({run} shard files)", args[i + 1], args[i + run]));
                i += run;
            }
        }
        i += 1;
    }
    out.join(" ")
}

/// Paths of the loss curve files next to a model: `<stem>.loss.csv` and `<stem>.loss.png`.
pub fn curve_paths(model: &Path) -> (PathBuf, PathBuf) {
    let stem = model.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "model".into());
    (model.with_file_name(format!("{stem}.loss.csv")), model.with_file_name(format!("{stem}.loss.png")))
}

/// Writes the model, its loss CSV and PNG (each via a temporary file and a rename).
pub fn save(out: &Path, data: &Shard, cfg: &TrainConfig, res: &TrainResult, command: &str) -> Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let meta = model_metadata(data, cfg, res, command);
    let bytes = res.weights.to_bytes(&meta)?;
    write_atomic(out, &bytes)?;
    let (csv, png) = curve_paths(out);
    write_atomic(&csv, train::history_csv(&res.history).as_bytes())?;
    write_atomic(&png, &plot::loss_plot_png(&res.history, res.best_epoch)?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_shard_lists_are_compacted_in_the_command() {
        let args = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let mut long = args(&["trainer", "train", "--data"]);
        long.extend((0..7).map(|k| format!("d/train-{k}.safetensors")));
        long.extend(args(&["--out", "m.safetensors", "--seed", "1"]));
        assert_eq!(
            super::compact_command(&long),
            "trainer train --data d/train-0.safetensors … d/train-6.safetensors (7 shard files) --out m.safetensors --seed 1"
        );
        let short = args(&["trainer", "train", "--data", "a", "b", "--out", "m"]);
        assert_eq!(super::compact_command(&short), "trainer train --data a b --out m");
        // A trailing run is compacted too, and an empty one is left alone.
        let mut tail = args(&["t", "--data"]);
        tail.extend((0..5).map(|k| k.to_string()));
        assert_eq!(super::compact_command(&tail), "t --data 0 … 4 (5 shard files)");
        assert_eq!(super::compact_command(&args(&["t", "--data"])), "t --data");
    }
}
