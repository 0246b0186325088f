//! The tabulated fur BCSDF against its quadrature form: the tables' resolution keeps every lobe
//! within 0.5 % relative L2 over the sphere on every preset (the full table, with finer and
//! coarser sizes, is in docs/single-fiber-model.md, "Tabulation").

use bcsdf::fur::{TableSize, tabulation_error};
use bcsdf::{FiberParams, FurBcsdf, MedullaProfiles};

#[test]
fn every_lobe_is_within_half_a_percent_of_the_quadrature_on_the_presets() {
    for name in bcsdf::params::PRESET_NAMES {
        let f = FurBcsdf::new(FiberParams::preset(name).unwrap());
        let e = tabulation_error(&f, 24, 64, 3);
        for (lobe, x) in bcsdf::Lobe::ALL.iter().zip(e) {
            assert!(x.is_finite() && x < 0.005, "{name}, {lobe:?}: rel-L2 {:.3} %", 100.0 * x);
        }
    }
}

#[test]
fn the_error_measure_sees_a_coarse_table() {
    // The same measure at a quarter of the resolution finds a larger error: it has power.
    let p = FiberParams::preset("dark").unwrap();
    let base = TableSize::for_beta_n(p.beta_n);
    let coarse = TableSize { n_theta: base.n_theta / 4, n_phi: base.n_phi / 4 };
    let fine = tabulation_error(&FurBcsdf::new(p), 12, 48, 4);
    let rough = tabulation_error(&FurBcsdf::with_table_size(p, MedullaProfiles::embedded(), coarse), 12, 48, 4);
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
