use anyhow::{bail, Context, Result};
use bcsdf::shard::{read_shards, write_shard};
use bcsdf::synthetic::synthetic_shard;
use clap::{Parser, Subcommand};
use inference::{Mlp, Weights};
use std::path::PathBuf;
use trainer::train::{train, TrainConfig};

/// Trains, evaluates and checks the aggregated-fur MLP (13 → 50 → 50 → 15).
#[derive(Parser, Debug)]
#[command(name = "trainer", version)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Writes a synthetic dataset shard (smooth stand-in for the simulator's fits).
    Synth {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 20_000)]
        count: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Trains a model on dataset shards and writes the weights file, loss CSV and PNG.
    Train {
        /// Dataset shards (safetensors, `furlod-aggregated-dataset` v1 or v2).
        #[arg(long, num_args = 1.., required = true)]
        data: Vec<PathBuf>,
        /// Output weights file, e.g. models/default.safetensors.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 200)]
        epochs: usize,
        #[arg(long, default_value_t = 256)]
        batch_size: usize,
        #[arg(long, default_value_t = 3e-3)]
        lr: f64,
        #[arg(long, default_value_t = 3e-5)]
        lr_min: f64,
        #[arg(long, default_value_t = 0.1)]
        val_fraction: f64,
        #[arg(long, default_value_t = 20)]
        patience: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// L2 weight decay of Adam (0: none).
        #[arg(long, default_value_t = 0.0)]
        weight_decay: f64,
        /// Weight of the decoded-energy term of the loss (u, A_t, A_m, A_b compared in physical
        /// units; 0: encoded MSE only). See `trainer::train`.
        #[arg(long, default_value_t = 1.0)]
        energy_weight: f64,
        /// Weight of the RDM-space term: each pair's predicted map against its simulated one
        /// (relative L2 squared; needs the maps simulator shards carry; 0: off). See
        /// `trainer::map_term`.
        #[arg(long, default_value_t = 0.0)]
        map_weight: f64,
        /// Weight of the lossless-energy term: for fibers without absorption, the per-hit energy
        /// u·E_single + A_t + A_m + A_b + A_d pushed to 1 on inputs drawn over the whole domain
        /// (0: off). See `trainer::lossless_term`.
        #[arg(long, default_value_t = 0.0)]
        lossless_weight: f64,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Per-output error of a model on dataset rows, and its RDM-space error on validation RDMs.
    Eval {
        #[arg(long)]
        model: PathBuf,
        /// Dataset shards: by default the validation split the model was trained with is
        /// re-created from them; with --held-out every row is used.
        #[arg(long, num_args = 1..)]
        data: Vec<PathBuf>,
        /// The --data shards are a held-out set (e.g. validation-*.safetensors): use all rows.
        #[arg(long)]
        held_out: bool,
        /// Directory of validation RDMs (`sample-NNNNNN.safetensors`, written by `simulator dataset`):
        /// aggregated BCSDF with the network's outputs vs the simulated map, next to the fit's error.
        #[arg(long)]
        rdm_dir: Option<PathBuf>,
        /// Seed of the dataset's sampling sequence (default: the `seed` of the --data shards, else 1).
        #[arg(long)]
        rdm_seed: Option<u64>,
        /// The dataset's --max-fit-error: the RDM summary also reports the pairs whose fit is below it.
        #[arg(long, default_value_t = 0.5)]
        max_fit_error: f64,
    },
    /// burn forward vs the inference kernel on domain corners and random inputs.
    Parity {
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long, default_value_t = 100_000)]
        count: usize,
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Use the kernel's portable path instead of AVX2+FMA.
        #[arg(long)]
        portable: bool,
    },
    /// Writes a model, with its input normalisation and output decoding, for other renderers: a
    /// C99 header, a GLSL 4.50 compute shader or JSON (docs/formats.md, "Exported models").
    Export {
        /// Weights file (default: the embedded default model).
        #[arg(long, visible_alias = "model")]
        weights: Option<PathBuf>,
        /// c (C99 header), glsl (GLSL 4.50 compute shader) or json.
        #[arg(long)]
        format: inference::export::Format,
        #[arg(long)]
        out: PathBuf,
    },
}

fn command_line() -> String {
    trainer::compact_command(&std::env::args().collect::<Vec<_>>())
}

fn load(model: &Option<PathBuf>) -> Result<(Weights, Box<Mlp>)> {
    let bytes = match model {
        Some(p) => std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?,
        None => inference::DEFAULT_MODEL_BYTES.to_vec(),
    };
    let w = Weights::from_bytes(&bytes)?;
    let k = Mlp::from_weights(&w);
    Ok((w, k))
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Synth { out, count, seed } => {
            if count == 0 {
                bail!("--count must be positive");
            }
            if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
            }
            let shard = synthetic_shard(count, seed, &command_line());
            write_shard(&out, &shard)?;
            println!("wrote {} synthetic rows to {}", count, out.display());
        }
        Cmd::Train { data, out, epochs, batch_size, lr, lr_min, val_fraction, patience, seed, weight_decay, energy_weight, map_weight, lossless_weight, quiet } => {
            let shard = read_shards(&data)?;
            if !(weight_decay >= 0.0 && weight_decay.is_finite()) {
                bail!("--weight-decay {weight_decay} must be finite and >= 0");
            }
            let cfg = TrainConfig { max_epochs: epochs, batch_size, lr, lr_min, val_fraction, patience, seed, weight_decay, energy_weight, map_weight, lossless_weight, progress: !quiet };
            println!("training on {} rows ({}), seed {seed}", shard.len(), shard.info.source);
            let res = train(&shard, &cfg)?;
            trainer::save(&out, &shard, &cfg, &res, &command_line())?;
            let (csv, png) = trainer::curve_paths(&out);
            println!(
                "{} epochs in {:.1} s; best epoch {} with validation loss {:.4e} ({} train / {} val rows)",
                res.history.len(),
                res.seconds,
                res.best_epoch,
                res.best_val_loss,
                res.n_train,
                res.n_val
            );
            println!("wrote {}, {}, {}", out.display(), csv.display(), png.display());
        }
        Cmd::Eval { model, data, held_out, rdm_dir, rdm_seed, max_fit_error } => {
            if data.is_empty() && rdm_dir.is_none() {
                bail!("eval needs --data shards, --rdm-dir, or both");
            }
            let (w, k) = load(&Some(model))?;
            let mut data_seed = None;
            if !data.is_empty() {
                let shard = read_shards(&data)?;
                data_seed = Some(shard.info.seed);
                if held_out {
                    println!("per-output error on all {} rows of the held-out shards", shard.len());
                    let rows: Vec<usize> = (0..shard.len()).collect();
                    println!("{}", trainer::eval::evaluate_rows(&k, &shard, &rows));
                } else {
                    let seed: u64 = w.metadata.get("seed").and_then(|s| s.parse().ok()).unwrap_or(1);
                    let vf: f64 = w.metadata.get("val_fraction").and_then(|s| s.parse().ok()).unwrap_or(0.1);
                    if let Some(h) = w.metadata.get("training_data_hash") {
                        let now = trainer::encode::data_hash(&shard);
                        if &now != h {
                            println!(
                                "warning: data hash {now} differs from the model's training data {h}; the split is not \
                                 the training split (use --held-out for a held-out set)"
                            );
                        }
                    }
                    println!("{}", trainer::eval::evaluate(&k, &shard, vf, seed));
                }
            }
            if let Some(dir) = rdm_dir {
                let seed = rdm_seed.or(data_seed).unwrap_or(1);
                let t0 = std::time::Instant::now();
                let report = trainer::rdm_eval::evaluate_dir(&k, &dir, seed, max_fit_error)?;
                println!("{report}");
                println!("({} RDMs from {} with sequence seed {seed}, {:.1} s)", report.samples.len(), dir.display(), t0.elapsed().as_secs_f64());
            }
        }
        Cmd::Parity { model, count, seed, portable } => {
            if count == 0 || count > trainer::parity::MAX_COUNT {
                bail!("--count must be in [1, {}], got {count}", trainer::parity::MAX_COUNT);
            }
            let (w, mut k) = load(&model)?;
            k.set_portable(portable);
            let xs = trainer::parity::inputs(count, seed);
            let r = trainer::parity::run(&w, &k, &xs);
            println!("{r}");
            if !r.passed() {
                bail!("parity failed: max relative difference {:.3e} > {:.0e}", r.max_rel, trainer::parity::THRESHOLD);
            }
        }
        Cmd::Export { weights, format, out } => {
            let n = inference::export::export_file(weights.as_deref(), format, &out)?;
            println!("wrote {} ({format} format, {n} bytes)", out.display());
        }
    }
    Ok(())
}
