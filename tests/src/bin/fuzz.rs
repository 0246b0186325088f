//! `cargo run --release -p tests --bin fuzz -- --reader all --count N --seed S`: fuzzes every
//! reader (scene TOML, OBJ, weights, dataset shards, medulla tables, EXR, CLI flag values) with
//! the seeded structure-aware mutator of `tests::fuzz` and prints a table per reader: inputs,
//! accepted, rejected, panics, hangs, allocation blow-ups, rejections without a message, the
//! longest time per input and the largest single allocation. Any failure makes the exit non-zero
//! and writes the failing inputs to `--findings` (default `out/fuzz`) for replay.
//!
//! `--index I --dump FILE` writes input I of a reader (for a regression test); `--replay FILE`
//! runs one file through a reader and prints the verdict.

use anyhow::{bail, Context, Result};
use clap::Parser;
use std::path::PathBuf;
use std::time::Instant;
use tests::fuzz::{self, Reader, Verdict};

#[global_allocator]
static ALLOC: fuzz::alloc::Counting = fuzz::alloc::Counting;

#[derive(Parser, Debug)]
#[command(about = "Fuzz every reader with a seeded structure-aware mutator")]
struct Args {
    /// A reader (scene, obj, weights, shard, medulla, exr, cli) or `all`; repeatable, comma-separated.
    #[arg(long, default_value = "all", value_delimiter = ',')]
    reader: Vec<String>,
    /// Inputs per reader.
    #[arg(long, default_value_t = 10_000)]
    count: u64,
    /// Inputs for the `cli` reader (each spawns a process) [default: count / 10].
    #[arg(long)]
    cli_count: Option<u64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Folder for the failing inputs.
    #[arg(long, default_value = "out/fuzz")]
    findings: PathBuf,
    /// With --dump: the index of the input to write.
    #[arg(long)]
    index: Option<u64>,
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Run this file through the (single) reader.
    #[arg(long)]
    replay: Option<PathBuf>,
}

fn main() -> Result<()> {
    let a = Args::parse();
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new().num_threads(t).build_global().context("thread pool")?;
    }
    let scratch = std::env::temp_dir().join(format!("furlod-fuzz-{}", std::process::id()));
    let names: Vec<String> = if a.reader.iter().any(|r| r == "all") {
        fuzz::READER_NAMES.iter().map(|s| s.to_string()).collect()
    } else {
        a.reader.clone()
    };
    for n in &names {
        if !fuzz::READER_NAMES.contains(&n.as_str()) {
            bail!("unknown reader `{n}`; readers: {}", fuzz::READER_NAMES.join(", "));
        }
    }
    let readers: Vec<Box<dyn Reader>> =
        fuzz::all_readers(&scratch).into_iter().filter(|r| names.iter().any(|n| n == r.name())).collect();

    if a.dump.is_some() || a.replay.is_some() {
        let [r] = readers.as_slice() else { bail!("--dump and --replay need exactly one --reader") };
        if let Some(out) = &a.dump {
            let i = a.index.context("--dump needs --index")?;
            std::fs::write(out, fuzz::input_at(r.as_ref(), a.seed, i)).with_context(|| format!("cannot write {}", out.display()))?;
            println!("wrote input {i} of `{}` (seed {}) to {}", r.name(), a.seed, out.display());
        }
        if let Some(path) = &a.replay {
            let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
            let o = fuzz::run_one(r.as_ref(), &bytes);
            println!("{}: {:?} in {:.3} ms, largest allocation {} bytes", r.name(), o.verdict, o.time.as_secs_f64() * 1e3, o.largest_alloc);
        }
        let _ = std::fs::remove_dir_all(&scratch);
        return Ok(());
    }

    let t0 = Instant::now();
    let mut reports = Vec::new();
    for r in &readers {
        let count = if r.name() == "cli" { a.cli_count.unwrap_or(a.count / 10) } else { a.count };
        let rep = fuzz::run_reader(r.as_ref(), count, a.seed);
        eprintln!("{}: {} inputs in {:.1} s", rep.reader, rep.inputs, rep.wall.as_secs_f64());
        reports.push(rep);
    }
    let wall = t0.elapsed();
    let cmd: Vec<String> = std::env::args().skip(1).collect();
    println!("fuzz --{} (seed {}, {} threads, {:.1} s wall)\n", cmd.join(" ").trim_start_matches("--"), a.seed, rayon::current_num_threads(), wall.as_secs_f64());
    print!("{}", fuzz::table(&reports));
    let failures: u64 = reports.iter().map(|r| r.failures()).sum();
    for r in &reports {
        for s in &r.sample_rejections {
            println!("  {} rejected, e.g.: {}", r.reader, s.lines().next().unwrap_or(""));
        }
    }
    if failures > 0 {
        std::fs::create_dir_all(&a.findings).with_context(|| format!("cannot create {}", a.findings.display()))?;
        for r in &reports {
            for f in &r.findings {
                let p = a.findings.join(format!("{}-{}-{}.bin", f.reader, f.kind, f.index));
                std::fs::write(&p, &f.input)?;
                println!("{} {} at input {}: {} (written to {})", f.reader, f.kind, f.index, f.detail, p.display());
            }
        }
        let _ = std::fs::remove_dir_all(&scratch);
        eprintln!("fuzz: {failures} failing inputs");
        std::process::exit(1);
    }
    let _ = std::fs::remove_dir_all(&scratch);
    let _ = Verdict::Accepted;
    Ok(())
}
