//! Prints the per-hit energy of a network's aggregated model for lossless fibers over the grid of
//! `tests::energy` (mean, min, max; per N), and what the energy threshold drops.
//!
//! cargo run --release -p tests --bin energy_probe -- [--model W.safetensors] [--preset NAME]

use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "energy_probe", about = "Per-hit energy of the aggregated model for a fiber preset over the energy grid, before and after the repair rule")]
struct Args {
    /// Network weights (.safetensors) [default: the embedded model].
    #[arg(long)]
    model: Option<PathBuf>,
    /// Fiber preset.
    #[arg(long, default_value = "lossless")]
    preset: String,
    /// Lossless inputs drawn over the whole domain for the second summary.
    #[arg(long, default_value_t = 4096)]
    domain_points: usize,
}

fn main() -> Result<()> {
    let Args { model: model_path, preset, domain_points } = Args::parse();
    let model: &inference::Mlp = match &model_path {
        Some(p) => Box::leak(inference::Mlp::load(p).with_context(|| format!("--model {}", p.display()))?),
        None => inference::default_model(),
    };
    let fiber = bcsdf::FiberParams::preset(&preset).with_context(|| format!("unknown preset `{preset}`"))?;
    let v = tests::energy::grid(model, &fiber)?;
    let (mean, min, max) = tests::energy::summary(&v, 1);
    let drop = v.iter().flat_map(|h| (0..3).map(move |c| h.exact[c] - h.energy[c])).fold(0.0f64, f64::max);
    let raw_max = v.iter().map(|h| h.raw[1]).fold(f64::NEG_INFINITY, f64::max);
    let raw_min = v.iter().map(|h| h.raw[1]).fold(f64::INFINITY, f64::min);
    let raw_mean = v.iter().map(|h| h.raw[1]).sum::<f64>() / v.len() as f64;
    println!("{preset}, model {}: per-hit energy (green) over {} points: mean {mean:.4}, min {min:.4}, max {max:.4}; threshold drops at most {drop:.2e}; before repair: mean {raw_mean:.4}, min {raw_min:.4}, max {raw_max:.4}", model_path.as_ref().map_or("embedded".into(), |p| p.display().to_string()), v.len());
    for n in tests::energy::GRID_N {
        let sub: Vec<_> = v.iter().filter(|h| h.n == n).copied().collect();
        let (m, lo, hi) = tests::energy::summary(&sub, 1);
        println!("  N = {n:>4}: mean {m:.4}, min {lo:.4}, max {hi:.4}");
    }
    let d = tests::energy::domain_lossless(model, domain_points, 1)?;
    let e: Vec<f64> = d.iter().map(|p| p.1).collect();
    let worst = d.iter().max_by(|a, b| (a.1 - 1.0).abs().total_cmp(&(b.1 - 1.0).abs())).map(|p| p.0);
    let within = e.iter().filter(|x| (*x - 1.0).abs() <= 0.02).count();
    println!(
        "lossless inputs over the whole domain ({} draws, seed 1), before repair: mean {:.4}, min {:.4}, max {:.4}; {within} within 1 ± 0.02; worst at {worst:?}",
        e.len(),
        e.iter().sum::<f64>() / e.len().max(1) as f64,
        e.iter().copied().fold(f64::INFINITY, f64::min),
        e.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    Ok(())
}
