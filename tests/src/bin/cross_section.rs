//! Prints the cross-section statistics of the renderer's aggregated strands (see
//! `tests::cross_section`) for built-in scenes and group sizes, as a table and as JSON.
//!
//! cargo run --release -p tests --bin cross_section -- [SCENE…] [--k 8,64,512] [--json FILE] [--ignore-clumps] [--keep-sparse]
//!
//! `--ignore-clumps` groups clumped assets as unclumped ones are (Morton runs over the roots),
//! to compare with the grouping that follows the groom; `--keep-sparse` measures every group,
//! also those the renderer leaves as fibers because they are too sparse for the model.

use anyhow::{Context, Result};

fn main() -> Result<()> {
    let mut scenes = Vec::new();
    let mut ks = vec![8usize, 64, 512];
    let mut json = None;
    let mut ignore_clumps = false;
    let mut keep_sparse = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--k" => {
                let v = args.next().context("--k needs a list such as 8,64,512")?;
                ks = v.split(',').map(|x| x.trim().parse::<usize>().with_context(|| format!("--k: `{x}` is not a group size"))).collect::<Result<_>>()?;
            }
            "--json" => json = Some(args.next().context("--json needs a file name")?),
            "--ignore-clumps" => ignore_clumps = true,
            "--keep-sparse" => keep_sparse = true,
            _ => scenes.push(a),
        }
    }
    if scenes.is_empty() {
        scenes = vec!["furball".into(), "critters".into()];
    }
    let mut out = Vec::new();
    println!("scene        K    groups  ρ q10     ρ median  ρ q90     <0.05   >0.6    E[(s/R)²]  rings (equal area, inner → outer)");
    for name in &scenes {
        let scene = renderer::build(name)?;
        let assets = tests::cross_section::strands(&scene);
        let clumps = if ignore_clumps { Vec::new() } else { tests::cross_section::clumps(&scene) };
        drop(scene);
        for &k in &ks {
            let c = tests::cross_section::measure(&assets, &clumps, k, !keep_sparse);
            let rings: Vec<String> = c.rings.iter().map(|r| format!("{:.3}", r)).collect();
            println!(
                "{name:<12} {k:<4} {:<7} {:<9.2e} {:<9.2e} {:<9.2e} {:<7.3} {:<7.3} {:<10.3} {}",
                c.groups, c.rho_q10, c.rho_median, c.rho_q90, c.below_floor, c.above_ceiling, c.mean_s2, rings.join(" ")
            );
            let by = |t: &[(usize, f64, f64)]| t.iter().map(|(_, b, a)| format!("{:.2}/{:.2}", b, a)).collect::<Vec<_>>().join(" ");
            println!("{:<17} below/above by vertex (root → tip): {}", "", by(&c.by_vertex));
            println!("{:<17} below/above by asset: {}; strands left single: {}; aggregates with a clamped vertex: {:.3}", "", by(&c.by_asset), c.singles, c.clamped_groups);
            out.push(serde_json::json!({ "scene": name, "stats": c }));
        }
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&out)?).with_context(|| format!("cannot write {path}"))?;
    }
    Ok(())
}
