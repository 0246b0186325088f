//! The shipped medulla table against fresh simulations of a few of its cells: every bin must agree
//! within the combined Monte Carlo error.

use bcsdf::MedullaProfiles;
use ndarray::{ArrayView1, s};
use simulator::medulla::{azimuthal_cell, longitudinal_cell};

/// Walks per re-simulated cell. Since version 4 the transmission is a ratio weighted by each walk's
/// first flight (e^{−s x}), whose spread at large s is wider than the plain mean's: at 2·10⁴ walks
/// one cell missed the 3 % tolerance below (0.1828 against 0.1752 at s = 2.94), at 10⁵ the largest
/// departure is 1.1 % where the tolerance's relative part decides.
const PATHS: u64 = 100_000;

fn table_paths(p: &MedullaProfiles) -> f64 {
    p.metadata["paths_per_cell"].parse().expect("paths_per_cell metadata")
}

/// Largest z-score between a fresh histogram (counts / paths) and the table's probabilities.
fn max_z(fresh: &[f64], table: ArrayView1<f32>, n_table: f64) -> f64 {
    let total: f64 = fresh.iter().sum();
    fresh
        .iter()
        .zip(table)
        .map(|(&c, &t)| {
            let a = c / total;
            let t = t as f64;
            let var = t.max(a).max(1e-9) * (1.0 / (PATHS as f64) + 1.0 / n_table);
            (a - t).abs() / var.sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn azimuthal_cells_resimulate() {
    let p = MedullaProfiles::embedded();
    let g = *p.grid();
    let n_table = table_paths(p);
    for (si, h, gg) in [(2, 3, 1), (6, 0, 4), (9, 7, 7), (13, 11, 0)] {
        let cell = azimuthal_cell(&g, si, h, gg, PATHS, 987_654);
        let (path, transmission) = (cell.path, &cell.transmission);
        let z = max_z(&cell.hist, p.cn().slice(s![si, h, gg, ..]), n_table);
        let zi = max_z(&cell.by_impact, p.cn_impact().slice(s![si, h, gg, ..]), n_table);
        assert!(z < 5.0 && zi < 5.0, "cell σ{si} h{h} g{gg}: max |z| = {z:.2}, by impact parameter {zi:.2}");
        let shipped = p.path()[[si, h, gg]] as f64;
        assert!((path - shipped).abs() < 0.05 * shipped + 1e-3, "mean path {path} vs {shipped}");
        for (j, &t) in transmission.iter().enumerate() {
            let shipped = p.absorption()[[si, h, gg, j]] as f64;
            assert!((t - shipped).abs() < 0.03 * shipped + 2e-3, "transmission at s = {}: {t} vs {shipped}", g.absorption(j));
        }
    }
}

#[test]
fn longitudinal_cells_resimulate() {
    let p = MedullaProfiles::embedded();
    let g = *p.grid();
    let n_table = table_paths(p);
    for (si, gg, t) in [(3, 2, 0), (8, 5, 6), (12, 7, 9)] {
        let (back, fwd, exit) = longitudinal_cell(&g, si, gg, t, PATHS, 55);
        let zb = max_z(&back, p.cm_back().slice(s![si, gg, t, ..]), n_table);
        let zf = max_z(&fwd, p.cm_fwd().slice(s![si, gg, t, ..]), n_table);
        let ze = max_z(&exit, p.exit().slice(s![si, gg, t, ..]), n_table);
        assert!(zb < 5.0 && zf < 5.0 && ze < 5.0, "cell σ{si} g{gg} θ{t}: max |z| back {zb:.2} fwd {zf:.2} exit {ze:.2}");
    }
}

#[test]
fn the_check_detects_a_wrong_cell() {
    // Power check: a neighbouring cell (different g) is rejected by the same criterion.
    let p = MedullaProfiles::embedded();
    let g = *p.grid();
    let cell = azimuthal_cell(&g, 6, 0, 7, PATHS, 987_654);
    assert!(max_z(&cell.hist, p.cn().slice(s![6, 0, 4, ..]), table_paths(p)) > 5.0);
    assert!(max_z(&cell.by_impact, p.cn_impact().slice(s![6, 0, 4, ..]), table_paths(p)) > 5.0);
}
