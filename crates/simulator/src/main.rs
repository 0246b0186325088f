//! `simulator`: Monte Carlo light transport inside fibers.

use anyhow::{Context, bail};
use bcsdf::medulla::ProfileGrid;
use clap::{Parser, Subcommand};
use simulator::io::write_atomic;
use simulator::medulla::{MedullaSettings, compute};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(name = "simulator", version, about = "Monte Carlo light transport inside fur fibers")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Tabulate the medulla scattering profiles the fur BCSDF embeds.
    Medulla {
        /// Output file.
        #[arg(long, default_value = "data/medulla_profiles.safetensors")]
        out: PathBuf,
        /// Photons per table cell.
        #[arg(long, default_value_t = 100_000)]
        paths: u64,
        /// Random seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Medulla { out, paths, seed, threads } => {
            if paths == 0 {
                bail!("--paths must be at least 1");
            }
            if threads > 0 {
                rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().context("thread pool")?;
            }
            let start = Instant::now();
            let command = format!("simulator medulla --out {} --paths {paths} --seed {seed}", out.display());
            let mut md = HashMap::new();
            md.insert("command".to_string(), command);
            md.insert("seed".to_string(), seed.to_string());
            md.insert("paths_per_cell".to_string(), paths.to_string());
            md.insert("threads".to_string(), rayon::current_num_threads().to_string());
            let settings = MedullaSettings { grid: ProfileGrid::DEFAULT, paths, seed };
            let mut profiles = compute(&settings, md, true)?;
            let secs = start.elapsed().as_secs_f64();
            profiles.metadata.insert("generation_seconds".to_string(), format!("{secs:.1}"));
            let bytes = profiles.to_bytes()?;
            write_atomic(&out, &bytes)?;
            println!("wrote {} ({} bytes) in {secs:.1} s", out.display(), bytes.len());
        }
    }
    Ok(())
}
