//! Prints the per-hit energy of a network's aggregated model for lossless fibers over the grid of
//! `tests::energy` (mean, min, max; per N), and what the energy threshold drops.
//!
//! cargo run --release -p tests --bin energy_probe -- [--model W.safetensors] [--preset NAME]

use anyhow::{Context, Result};

fn main() -> Result<()> {
    let mut model_path = None;
    let mut preset = "lossless".to_string();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--model" => model_path = Some(args.next().context("--model needs a file")?),
            "--preset" => preset = args.next().context("--preset needs a name")?,
            other => anyhow::bail!("unknown argument `{other}` (expected --model FILE, --preset NAME)"),
        }
    }
    let model: &inference::Mlp = match &model_path {
        Some(p) => Box::leak(inference::Mlp::load(std::path::Path::new(p))?),
        None => inference::default_model(),
    };
    let fiber = bcsdf::FiberParams::preset(&preset).with_context(|| format!("unknown preset `{preset}`"))?;
    let v = tests::energy::grid(model, &fiber)?;
    let (mean, min, max) = tests::energy::summary(&v, 1);
    let drop = v.iter().flat_map(|h| (0..3).map(move |c| h.exact[c] - h.energy[c])).fold(0.0f64, f64::max);
    let raw_max = v.iter().map(|h| h.raw[1]).fold(f64::NEG_INFINITY, f64::max);
    let raw_mean = v.iter().map(|h| h.raw[1]).sum::<f64>() / v.len() as f64;
    println!("{preset}, model {}: per-hit energy (green) over {} points: mean {mean:.4}, min {min:.4}, max {max:.4}; threshold drops at most {drop:.2e}; before repair: mean {raw_mean:.4}, max {raw_max:.4}", model_path.as_deref().unwrap_or("embedded"), v.len());
    for n in tests::energy::GRID_N {
        let sub: Vec<_> = v.iter().filter(|h| h.n == n).copied().collect();
        let (m, lo, hi) = tests::energy::summary(&sub, 1);
        println!("  N = {n:>4}: mean {m:.4}, min {lo:.4}, max {hi:.4}");
    }
    Ok(())
}
