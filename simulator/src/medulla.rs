//! The medulla random walk that produces [`bcsdf::MedullaProfiles`].
//!
//! A photon enters a unit-radius infinite cylinder (axis z) filled with a non-absorbing medium of
//! scattering coefficient σ (per radius) and Henyey–Greenstein anisotropy g. The first interaction
//! is forced inside the entry chord (the profiles describe light that scattered at least once; the
//! unscattered part is the BCSDF's TT/TRT), after which the photon walks until it leaves. The
//! boundary is index-matched (the cortex around the medulla has the same η).

use bcsdf::math::{PI, TAU, Vec3, safe_sqrt, wrap_angle};
use bcsdf::medulla::{MedullaProfiles, ProfileGrid};
use bcsdf::sampling::Rng;
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::{Array3, Array4, s};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// Walks longer than this many scattering events are dropped (counted); at σ ≤ 32 it never
/// happens in practice.
const MAX_EVENTS: u32 = 1_000_000;

/// Where and how a photon left the cylinder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exit {
    /// Exit direction (unit).
    pub dir: Vec3,
    /// Exit point, on the unit cylinder.
    pub pos: Vec3,
    /// Path length after the first scattering event.
    pub path: f64,
    /// Length of the first flight, from entry to the first scattering event.
    pub first: f64,
    pub events: u32,
}

/// Henyey–Greenstein: a new direction around `d` with anisotropy `g`.
pub fn sample_hg(d: Vec3, g: f64, u1: f64, u2: f64) -> Vec3 {
    let cos_t = if g.abs() < 1e-3 {
        1.0 - 2.0 * u1
    } else {
        let s = (1.0 - g * g) / (1.0 + g - 2.0 * g * u1);
        ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
    };
    let sin_t = safe_sqrt(1.0 - cos_t * cos_t);
    let phi = TAU * u2;
    let (t, b) = d.orthonormal_basis();
    (d * cos_t + t * (sin_t * phi.cos()) + b * (sin_t * phi.sin())).normalized()
}

/// Distance along `d` from `p` (inside or on the unit cylinder) to the cylinder wall.
fn distance_to_wall(p: Vec3, d: Vec3) -> f64 {
    let a = d.x * d.x + d.y * d.y;
    if a < 1e-300 {
        return f64::INFINITY;
    }
    let b = p.x * d.x + p.y * d.y;
    let c = (p.x * p.x + p.y * p.y - 1.0).min(0.0);
    ((-b + safe_sqrt(b * b - a * c)) / a).max(0.0)
}

/// One walk: entry at cross-section offset `h` ∈ [−1, 1] with the photon travelling along +x and
/// longitudinal angle `theta_e` (the source direction has sin θ = sin θ_e, so the photon's z
/// velocity is −sin θ_e). Returns None if the walk exceeded [`MAX_EVENTS`].
pub fn walk(sigma: f64, g: f64, h: f64, theta_e: f64, rng: &mut Rng) -> Option<Exit> {
    let h = h.clamp(-0.999_999, 0.999_999);
    let x0 = -safe_sqrt(1.0 - h * h);
    let (st, ct) = theta_e.sin_cos();
    let mut d = Vec3::new(ct, 0.0, -st);
    let mut p = Vec3::new(x0, h, 0.0);
    // Forced first interaction inside the chord of 3D length L.
    let chord = distance_to_wall(p, d);
    let u = rng.uniform();
    let t = if sigma * chord < 1e-8 { u * chord } else { -(-u * -(-sigma * chord).exp_m1()).ln_1p() / sigma };
    let first = t.min(chord);
    p += d * first;
    let mut path = 0.0;
    let mut events = 0;
    loop {
        events += 1;
        if events > MAX_EVENTS {
            return None;
        }
        d = sample_hg(d, g, rng.uniform(), rng.uniform());
        let wall = distance_to_wall(p, d);
        let free = if sigma > 0.0 { -(1.0 - rng.uniform()).ln() / sigma } else { f64::INFINITY };
        if free >= wall {
            path += wall;
            return Some(Exit { dir: d, pos: p + d * wall, path, first, events });
        }
        p += d * free;
        path += free;
    }
}

/// Relative exit azimuth in the fiber convention (0 = back toward the source, ±π = through).
pub fn exit_azimuth(dir: Vec3) -> f64 {
    wrap_angle(dir.y.atan2(dir.x) - PI)
}

/// The signed projected impact parameter of a ray leaving at `pos` along `dir`: the z component
/// of pos × dir over the direction's length in the cross-section, positive for a ray circulating
/// counter-clockwise about the axis (the sense in which [`exit_azimuth`] grows); 0 along the axis.
pub fn signed_impact(pos: Vec3, dir: Vec3) -> f64 {
    let planar = (dir.x * dir.x + dir.y * dir.y).sqrt();
    if planar > 0.0 { ((pos.x * dir.y - pos.y * dir.x) / planar).clamp(-1.0, 1.0) } else { 0.0 }
}

/// The exit-geometry bin of a ray leaving at `pos` along `dir`: its projected impact parameter
/// (distance of the line from the axis in the cross-section) and its |axial cosine|, each in
/// `n` bins over [0, 1] (b-major).
pub fn exit_bin(pos: Vec3, dir: Vec3, n: usize) -> usize {
    let bin = |x: f64| ((x * n as f64) as usize).min(n - 1);
    bin(signed_impact(pos, dir).abs()) * n + bin(dir.z.abs())
}

/// Settings of one profile computation.
#[derive(Clone, Copy, Debug)]
pub struct MedullaSettings {
    pub grid: ProfileGrid,
    /// Photons per table cell.
    pub paths: u64,
    pub seed: u64,
}

/// Random stream of a table cell: its row-major number among the cells of `shape` (the table's
/// axes without the histogram's). Part of the reproducibility contract: `simulator medulla`
/// regenerates the shipped tables bit for bit.
fn cell_stream(shape: &[usize], cell: &[usize]) -> u64 {
    cell.iter().zip(shape).fold(0, |acc, (&i, &n)| acc * n as u64 + i as u64)
}

/// What the walks of one (σ, h, g) azimuthal cell give.
#[derive(Clone, Debug)]
pub struct AzimuthalCell {
    /// Exit azimuth histogram (probabilities per bin).
    pub hist: Vec<f64>,
    /// The same walks by exit azimuth and signed impact parameter, φ-major (n_phi · n_impact).
    pub by_impact: Vec<f64>,
    /// Mean path after the first scattering event.
    pub path: f64,
    /// Mean transmission per absorption exponent of the grid.
    pub transmission: Vec<f64>,
}

/// The azimuthal histograms, mean path and mean transmission per absorption exponent of one
/// (σ, h, g) cell.
pub fn azimuthal_cell(grid: &ProfileGrid, s: usize, h: usize, g: usize, paths: u64, seed: u64) -> AzimuthalCell {
    let cell = cell_stream(&[grid.n_sigma, grid.n_h, grid.n_g], &[s, h, g]);
    let mut rng = Rng::for_stream(seed, cell);
    let (sigma, hv, gv) = (grid.sigma(s), grid.h(h), grid.g(g));
    let mut hist = vec![0.0; grid.n_phi];
    let mut by_impact = vec![0.0; grid.n_phi * grid.n_impact];
    let (mut path, mut kept) = (0.0, 0u64);
    let exponents: Vec<f64> = (0..grid.n_absorption).map(|j| grid.absorption(j)).collect();
    let mut transmitted = vec![0.0; grid.n_absorption];
    let mut first_flight = vec![0.0; grid.n_absorption];
    for _ in 0..paths {
        if let Some(e) = walk(sigma, gv, hv, 0.0, &mut rng) {
            let x = (exit_azimuth(e.dir) + PI) / TAU * grid.n_phi as f64;
            let k = (x as usize).min(grid.n_phi - 1);
            hist[k] += 1.0;
            let b = (signed_impact(e.pos, e.dir) + 1.0) * 0.5 * grid.n_impact as f64;
            by_impact[k * grid.n_impact + (b as usize).min(grid.n_impact - 1)] += 1.0;
            path += e.path;
            kept += 1;
            // The first flight's own absorption weights the walk (numerator) and is divided out
            // (denominator): walks whose first scattering comes early, which scatter forward
            // through the whole medulla, then count as much as an absorbing medulla lets them.
            transmitted.iter_mut().zip(first_flight.iter_mut()).zip(&exponents).for_each(|((t, f), s)| {
                *t += (-s * (e.first + e.path)).exp();
                *f += (-s * e.first).exp();
            });
        }
    }
    let mean = |x: f64| if kept > 0 { x / kept as f64 } else { 0.0 };
    let transmission = transmitted.iter().zip(&first_flight).map(|(&t, &f)| if f > 0.0 { t / f } else { 1.0 }).collect();
    let per_path = |h: &[f64]| h.iter().map(|c| c / paths as f64).collect();
    AzimuthalCell { hist: per_path(&hist), by_impact: per_path(&by_impact), path: mean(path), transmission }
}

/// The backward and forward sin θ histograms and the exit-geometry histogram of one (σ, g, θ_in)
/// cell (offsets uniform).
pub fn longitudinal_cell(grid: &ProfileGrid, s: usize, g: usize, t: usize, paths: u64, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let cell = cell_stream(&[grid.n_sigma, grid.n_g, grid.n_theta_in], &[s, g, t]);
    let mut rng = Rng::for_stream(seed ^ 0x5EED_C0DE, cell);
    let (sigma, gv, theta) = (grid.sigma(s), grid.g(g), grid.theta_in(t));
    let n = grid.n_theta_out;
    let (mut back, mut fwd) = (vec![0.0; n], vec![0.0; n]);
    let mut exit = vec![0.0; grid.n_exit * grid.n_exit];
    for _ in 0..paths {
        let h = 2.0 * rng.uniform() - 1.0;
        if let Some(e) = walk(sigma, gv, h, theta, &mut rng) {
            exit[exit_bin(e.pos, e.dir, grid.n_exit)] += 1.0;
            let bin = (((e.dir.z + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
            if exit_azimuth(e.dir).abs() < 0.5 * PI {
                back[bin] += 1.0;
            } else {
                fwd[bin] += 1.0;
            }
        }
    }
    (back, fwd, exit)
}

/// Runs every cell (in parallel, deterministic per cell) and assembles the tables.
pub fn compute(settings: &MedullaSettings, metadata: HashMap<String, String>, progress: bool) -> anyhow::Result<MedullaProfiles> {
    let gr = settings.grid;
    let cn_cells: Vec<(usize, usize, usize)> = (0..gr.n_sigma)
        .flat_map(|s| (0..gr.n_h).flat_map(move |h| (0..gr.n_g).map(move |g| (s, h, g))))
        .collect();
    let cm_cells: Vec<(usize, usize, usize)> = (0..gr.n_sigma)
        .flat_map(|s| (0..gr.n_g).flat_map(move |g| (0..gr.n_theta_in).map(move |t| (s, g, t))))
        .collect();
    let bar = if progress { ProgressBar::new((cn_cells.len() + cm_cells.len()) as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} cells (ETA {eta})")
            .expect("valid template"),
    );
    bar.set_message("medulla profiles");
    let done = AtomicU64::new(0);
    // Largest σ first: those cells take longest, so the pool balances better.
    let cn: Vec<AzimuthalCell> = cn_cells
        .par_iter()
        .map(|&(s, h, g)| {
            let r = azimuthal_cell(&gr, s, h, g, settings.paths, settings.seed);
            bar.set_position(done.fetch_add(1, Ordering::Relaxed) + 1);
            r
        })
        .collect();
    let cm: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> = cm_cells
        .par_iter()
        .map(|&(s, g, t)| {
            let r = longitudinal_cell(&gr, s, g, t, settings.paths, settings.seed);
            bar.set_position(done.fetch_add(1, Ordering::Relaxed) + 1);
            r
        })
        .collect();
    bar.finish();
    let fill = |row: ndarray::ArrayViewMut1<f32>, hist: &[f64]| row.into_iter().zip(hist).for_each(|(t, &x)| *t = x as f32);
    let mut cn_table = Array4::zeros(gr.cn_impact_shape());
    let mut path = Array3::zeros(gr.path_shape());
    let mut absorption = Array4::zeros(gr.absorption_shape());
    for (&(si, h, g), cell) in cn_cells.iter().zip(&cn) {
        fill(cn_table.slice_mut(s![si, h, g, ..]), &cell.by_impact);
        path[[si, h, g]] = cell.path as f32;
        fill(absorption.slice_mut(s![si, h, g, ..]), &cell.transmission);
    }
    let (mut cm_back, mut cm_fwd) = (Array4::zeros(gr.cm_shape()), Array4::zeros(gr.cm_shape()));
    let mut exit = Array4::zeros(gr.exit_shape());
    for (&(si, g, t), (back, fwd, ex)) in cm_cells.iter().zip(&cm) {
        fill(cm_back.slice_mut(s![si, g, t, ..]), back);
        fill(cm_fwd.slice_mut(s![si, g, t, ..]), fwd);
        fill(exit.slice_mut(s![si, g, t, ..]), ex);
    }
    Ok(MedullaProfiles::from_tables(gr, cn_table, cm_back, cm_fwd, path, exit, absorption, metadata)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walk_exits_and_hg_mean_cosine_is_g() {
        let mut rng = Rng::new(1);
        for g in [0.0, 0.5, 0.9] {
            let n = 200_000;
            let m: f64 = (0..n).map(|_| sample_hg(Vec3::Z, g, rng.uniform(), rng.uniform()).z).sum::<f64>() / n as f64;
            assert!((m - g).abs() < 0.005, "g {g}: {m}");
        }
        for sigma in [0.0, 1.0, 30.0] {
            let e = walk(sigma, 0.5, 0.3, 0.4, &mut rng).expect("exits");
            assert!((e.dir.length() - 1.0).abs() < 1e-9 && e.path.is_finite());
        }
    }

    #[test]
    fn thin_medium_single_scatter_is_hg_shaped() {
        // σ → 0: one forced scatter at the chord midpoint region then straight out, so with g = 0.9
        // most light continues forward (|φ| > π/2).
        let mut rng = Rng::new(2);
        let n = 20_000;
        let fwd = (0..n).filter(|_| exit_azimuth(walk(1e-6, 0.9, 0.0, 0.0, &mut rng).unwrap().dir).abs() > 0.5 * PI).count();
        assert!(fwd as f64 / n as f64 > 0.9, "{fwd}");
    }
}
