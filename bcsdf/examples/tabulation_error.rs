//! Prints the tabulated fur BCSDF's per-lobe relative L2 error against its quadrature form for
//! every preset, at the default table size and at coarser and finer ones, over conditioning
//! directions |θ_o| ≤ 60° and over the whole sphere (docs/single-fiber-model.md,
//! "Tabulation"):
//!
//!     cargo run --release -p bcsdf --example tabulation_error
use bcsdf::fur::{TableSize, tabulation_error};
use bcsdf::{FiberParams, FurBcsdf, MedullaProfiles};
use std::f64::consts::FRAC_PI_2;

fn main() {
    println!("| preset | β_n | table (θ × φ) | θ_o | R | TT | TRT | TT^s | TRT^s | residual |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let min = bcsdf::params::MIN_ROUGHNESS;
    let smooth = FiberParams { beta_m: min, beta_n: min, ..FiberParams::preset("red-fox").unwrap() };
    let cases = bcsdf::params::PRESET_NAMES.iter().map(|&n| (n, FiberParams::preset(n).unwrap())).chain([("red-fox, β = 0.02", smooth)]);
    for (name, p) in cases {
        let base = TableSize::for_beta_n(p.beta_n);
        let sizes = [
            TableSize { n_theta: base.n_theta / 2, n_phi: base.n_phi / 2 },
            base,
            TableSize { n_theta: base.n_theta * 2, n_phi: base.n_phi * 2 },
        ];
        let band = 60f64.to_radians();
        for size in sizes {
            let f = FurBcsdf::with_table_size(p, MedullaProfiles::embedded(), size);
            for (limit, label) in [(band, "≤ 60°".to_string()), (FRAC_PI_2, "all".to_string())] {
                let e = tabulation_error(&f, 48, 96, limit, 1);
                let cells: Vec<String> = e.iter().map(|x| format!("{:.3} %", 100.0 * x)).collect();
                let mark = if size == base { " (default)" } else { "" };
                println!("| {name} | {:.3} | {}×{}{mark} | {label} | {} |", p.beta_n, size.n_theta, size.n_phi, cells.join(" | "));
            }
        }
    }
}
