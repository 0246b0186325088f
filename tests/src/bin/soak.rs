//! `cargo run --release -p tests --bin soak -- --paths N --seed S`: renders the dense built-ins
//! with every method (see `tests::soak`) and prints the counts; exit status 1 on any NaN/Inf
//! sample, inference error or level decrease.

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;
use tests::soak;

#[derive(Parser, Debug)]
#[command(about = "Long renders of the dense built-ins with every method, counting NaN/Inf, repairs and errors")]
struct Args {
    /// Paths in total over all scenes and methods (split evenly; rounded up to whole spp).
    #[arg(long, default_value = "1e7", value_parser = parse_count)]
    paths: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Image edge in pixels.
    #[arg(long, default_value_t = 128)]
    size: u32,
    /// Scenes (default: the dense built-ins).
    #[arg(long, value_delimiter = ',')]
    scenes: Vec<String>,
}

fn parse_count(s: &str) -> Result<u64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v >= 1.0 && v < 1e19 { Ok(v as u64) } else { Err(format!("{s} is not a count")) }
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let scenes: Vec<String> = if a.scenes.is_empty() { soak::SCENES.iter().map(|s| s.to_string()).collect() } else { a.scenes.clone() };
    let renders = (scenes.len() * soak::VARIANTS.len()) as u64;
    let px = (a.size as u64) * (a.size as u64);
    let spp = a.paths.div_ceil(renders * px).max(1) as u32;
    println!("soak: --paths {} --seed {} --size {} ({} renders of {}² px × {} spp, {} threads)\n", a.paths, a.seed, a.size, renders, a.size, spp, rayon::current_num_threads());
    let t0 = Instant::now();
    let tiles_per = (a.size as u64).div_ceil(16).pow(2);
    let bar = ProgressBar::new(renders * tiles_per);
    bar.set_style(ProgressStyle::with_template("{msg:>32} {wide_bar} {pos}/{len} tiles eta {eta}").unwrap());
    let mut rows = Vec::new();
    for scene in &scenes {
        for v in &soak::VARIANTS {
            bar.set_message(format!("{scene} {}", v.name));
            rows.push(soak::soak_one(scene, v, a.size, spp, a.seed, &|| bar.inc(1))?);
            // Each finished render's row at once, so a run cut short still reports what it did.
            // (A hidden bar, output not a terminal, prints nothing: then stdout.)
            let row = soak::table(&rows[rows.len() - 1..]);
            if bar.is_hidden() {
                println!("{}", row.trim_end());
            } else {
                bar.println(row.trim_end());
            }
        }
    }
    bar.finish_and_clear();
    print!("{}", soak::table(&rows));
    let failures: u64 = rows.iter().map(|r| r.failures()).sum();
    println!("\ntotal failures {failures}; wall {:.1} s", t0.elapsed().as_secs_f64());
    if failures > 0 {
        std::process::exit(1);
    }
    Ok(())
}
