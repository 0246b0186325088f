//! `cargo run --release -p tests --bin stress -- --count N --seed S`: the numerical stress table
//! of every component (see `tests::stress`); exit status 1 on any failure.

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;
use tests::stress;

#[derive(Parser, Debug)]
#[command(about = "Random evaluations of every numerical component over its domain and edges")]
struct Args {
    /// Evaluations per component (`1e6` notation accepted).
    #[arg(long, default_value = "1e6", value_parser = parse_count)]
    count: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Per-component counts overriding `--count`: `NAME=N` (repeatable).
    #[arg(long = "count-for", value_name = "NAME=N")]
    count_for: Vec<String>,
    /// Only these components (comma-separated names as in the table headings).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Consecutive cases sharing one material (fiber parameters) in the components that draw
    /// one (FurBcsdf, AggregatedBcsdf): a material's tables are built once per block, so 10⁸
    /// cases take minutes instead of a day. 1: a new material every case.
    #[arg(long, default_value = "1", value_parser = parse_block)]
    cases_per_material: u64,
    /// Re-run one case printed by a previous run (`NAME:HEX,HEX,...`) with every check shown.
    #[arg(long)]
    replay: Option<String>,
}

fn parse_count(s: &str) -> Result<u64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v >= 0.0 && v < 1e19 { Ok(v as u64) } else { Err(format!("{s} is not a count")) }
}

fn parse_block(s: &str) -> Result<u64, String> {
    match parse_count(s)? {
        0 => Err("a block holds at least 1 case".into()),
        n => Ok(n),
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let comps = stress::components();
    if let Some(r) = &args.replay {
        let (name, case) = stress::decode(r).map_err(anyhow::Error::msg)?;
        let comp = comps.iter().find(|c| c.name() == name).ok_or_else(|| anyhow::anyhow!("unknown component `{name}`"))?;
        eprintln!("case {case:?}");
        let mut t = stress::Tally::default();
        stress::run_case(comp.as_ref(), &case, &mut t, true);
        print!("{}", stress::table(comp.as_ref(), &t));
        std::process::exit(if t.failures() > 0 { 1 } else { 0 });
    }
    let t0 = Instant::now();
    println!("stress: --count {} --seed {} --cases-per-material {} {} ({} threads)\n", args.count, args.seed, args.cases_per_material, args.count_for.iter().map(|c| format!("--count-for {c}")).collect::<Vec<_>>().join(" "), rayon::current_num_threads());
    let mut failures = 0;
    for comp in &comps {
        if !args.only.is_empty() && !args.only.iter().any(|o| o == comp.name()) {
            continue;
        }
        let mut count = args.count;
        for o in &args.count_for {
            let (n, c) = o.split_once('=').ok_or_else(|| anyhow::anyhow!("--count-for `{o}` is not NAME=N"))?;
            if n == comp.name() {
                count = c.parse::<f64>().map_err(|e| anyhow::anyhow!("--count-for `{o}`: {e}"))? as u64;
            }
        }
        let bar = ProgressBar::new(count);
        bar.set_style(ProgressStyle::with_template("{msg:>18} {wide_bar} {pos}/{len} {per_sec} eta {eta}").unwrap());
        bar.set_message(comp.name());
        let t1 = Instant::now();
        let t = stress::run(comp.as_ref(), count, args.seed, args.cases_per_material, &|n| bar.inc(n));
        bar.finish_and_clear();
        print!("{}", stress::table(comp.as_ref(), &t));
        println!("({:.1} s)\n", t1.elapsed().as_secs_f64());
        failures += t.failures();
    }
    println!("total failures {failures}; wall {:.1} s", t0.elapsed().as_secs_f64());
    if failures > 0 {
        std::process::exit(1);
    }
    Ok(())
}
