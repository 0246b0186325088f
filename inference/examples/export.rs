//! `trainer export` without burn: writes a model as a C header, a GLSL compute shader or JSON.
//!
//!     cargo run --release -p inference --example export -- --format c --out furlod_mlp.h

use clap::Parser;
use inference::export::{export_file, Format};
use std::path::PathBuf;

/// Writes a model, with its normalisation and decoding, for other renderers (docs/formats.md,
/// "Exported models").
#[derive(Parser, Debug)]
#[command(name = "export")]
struct Cli {
    /// Weights file (default: the embedded default model).
    #[arg(long, visible_alias = "model")]
    weights: Option<PathBuf>,
    /// c (C99 header), glsl (GLSL 4.50 compute shader) or json.
    #[arg(long)]
    format: Format,
    #[arg(long)]
    out: PathBuf,
}

fn main() {
    let cli = Cli::parse();
    match export_file(cli.weights.as_deref(), cli.format, &cli.out) {
        Ok(n) => println!("wrote {} ({} format, {n} bytes)", cli.out.display(), cli.format),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
