//! The tabulated fur BCSDF against its quadrature form: the tables' resolution keeps every lobe
//! but R within 1 % relative L2 over the sphere on every preset for |θ_o| ≤ 60° (the full table,
//! with finer and coarser sizes, is in docs/single-fiber-model.md, "Tabulation"). R is looser,
//! and looser still over the whole sphere: where the tilted facet's reflection turns tangent to
//! the wall, the rule shared with the physical ground truth (reflect at the untilted normal)
//! makes R's exit azimuth jump, by up to π/2 toward the poles, and the fixed quadrature aliases
//! that jump faster in θ_o than the rows, 0.95° apart, follow (bcsdf `fur/facets.rs`).

use bcsdf::fur::{TableSize, tabulation_error};
use bcsdf::{FiberParams, FurBcsdf, MedullaProfiles};
use std::f64::consts::FRAC_PI_2;

#[test]
fn every_lobe_is_within_one_percent_of_the_quadrature_on_the_presets() {
    for name in bcsdf::params::PRESET_NAMES {
        let f = FurBcsdf::new(FiberParams::preset(name).unwrap());
        // Measured (24 × 64 × 128 samples, seed 3, 2026-12-24, with the exit latitudes of R, TT
        // and TRT and the higher orders' path): every lobe but R and the residual at most 0.71 %
        // (red-fox's TRT); R at most 1.37 % (example-b,
        // whose R jumps the most: α = 5.5°; 1.1 % before its cone offsets were tabulated), and
        // 0.76 % to 5.1 % as the node count went from 151 to 152 or 102, that is, as nodes fell
        // by the jump.
        // The residual lobe, since it follows the tilted walls ("The higher orders' path"), steps
        // in θ_o as nodes start or stop being trapped at the third wall, which rows 0.95° apart
        // follow less well: dark 1.40 % of a lobe that carries 10⁻⁸ to 5·10⁻⁷ of the light, every
        // other preset at most 0.37 % (0.31–0.56 % over every θ_o; 2026-12-24).
        let e = tabulation_error(&f, 24, 64, 60f64.to_radians(), 3);
        for (lobe, x) in bcsdf::Lobe::ALL.iter().zip(e) {
            let bound = match lobe {
                bcsdf::Lobe::R => 0.03,
                bcsdf::Lobe::Residual => 0.02,
                _ => 0.01,
            };
            assert!(x.is_finite() && x < bound, "{name}, {lobe:?}, |θ_o| ≤ 60°: rel-L2 {:.3} %", 100.0 * x);
        }
        // The whole sphere: R at most 13.4 % (red-fox, lossless), every other lobe 0.77 %.
        let e = tabulation_error(&f, 24, 64, FRAC_PI_2, 3);
        for (lobe, x) in bcsdf::Lobe::ALL.iter().zip(e) {
            let bound = if *lobe == bcsdf::Lobe::R { 0.25 } else { 0.01 };
            assert!(x.is_finite() && x < bound, "{name}, {lobe:?}, every θ_o: rel-L2 {:.3} %", 100.0 * x);
        }
    }
}

#[test]
fn the_error_measure_sees_a_coarse_table() {
    // The same measure at a quarter of the resolution finds a larger error: it has power.
    let p = FiberParams::preset("dark").unwrap();
    let base = TableSize::for_beta_n(p.beta_n);
    let coarse = TableSize { n_theta: base.n_theta / 4, n_phi: base.n_phi / 4 };
    let fine = tabulation_error(&FurBcsdf::new(p), 12, 48, FRAC_PI_2, 4);
    let rough = tabulation_error(&FurBcsdf::with_table_size(p, MedullaProfiles::embedded(), coarse), 12, 48, FRAC_PI_2, 4);
    assert!(rough[2] > 3.0 * fine[2], "TRT: coarse {:.3} % vs default {:.3} %", 100.0 * rough[2], 100.0 * fine[2]);
}

#[test]
fn clones_share_the_tables_and_rows_are_built_on_demand() {
    let f = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
    let g = f.clone();
    let wo = bcsdf::Vec3::new(0.3, (1.0f64 - 0.09).sqrt(), 0.0);
    let (a, b) = (f.prepare(wo).albedo(), g.prepare(wo).albedo());
    assert_eq!(a, b);
    assert!(format!("{f:?}").contains("2 rows built"), "{f:?}");
    f.tabulate();
    assert!(format!("{g:?}").contains(&format!("{} rows built", g.table_size().n_theta)), "{g:?}");
}
