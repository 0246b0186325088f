//! Bundles of parallel fibers: placement, ray intersection and the cross-section statistics.
//!
//! Fibers are infinite cylinders of unit radius parallel to the z axis, so all geometry happens in
//! the cross-section plane. N fibers sit without overlap inside a disk of radius R = √(N/ρ), giving
//! density ρ = N r²/R².

use bcsdf::sampling::Rng;
use thiserror::Error;

/// How fiber centres are distributed in the cross-section.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Placement {
    /// Equilibrium hard-disk fluid: uniform density, no overlap (random start on a triangular
    /// lattice, then Metropolis displacement sweeps).
    Uniform,
    /// Denser toward the axis: centres drawn with radial density ∝ 1 − (s/R)², relaxed the same way;
    /// mimics strands grouped around a centreline.
    Clumped,
}

#[derive(Debug, Error, PartialEq)]
pub enum BundleError {
    #[error("bundle fiber count N = {0} must be at least 1")]
    BadCount(usize),
    #[error("bundle density ρ = {0} must lie in [{min}, 0.7]: denser random packings of disks do not exist, and sparser bundles are too wide to grid", min = MIN_DENSITY)]
    BadDensity(f64),
    #[error("cannot place {n} non-overlapping fibers at density ρ = {rho} (too few fibers for so dense a disk)")]
    CannotPack { n: usize, rho: f64 },
}

/// A bundle cross-section with an acceleration grid.
#[derive(Clone, Debug)]
pub struct Bundle {
    pub centres: Vec<[f64; 2]>,
    /// Radius of the bounding (aggregated) cylinder, in fiber radii.
    pub radius: f64,
    pub rho: f64,
    grid: Grid,
}

#[derive(Clone, Debug)]
struct Grid {
    origin: f64,
    cell: f64,
    n: usize,
    cells: Vec<Vec<u32>>,
}

impl Grid {
    fn build(centres: &[[f64; 2]], radius: f64) -> Self {
        let cell = 2.0;
        let n = ((2.0 * radius / cell).ceil() as usize).max(1);
        let origin = -radius;
        let mut cells = vec![Vec::new(); n * n];
        for (i, c) in centres.iter().enumerate() {
            let lo = |v: f64| (((v - 1.0 - origin) / cell).floor().max(0.0) as usize).min(n - 1);
            let hi = |v: f64| (((v + 1.0 - origin) / cell).floor().max(0.0) as usize).min(n - 1);
            for gx in lo(c[0])..=hi(c[0]) {
                for gy in lo(c[1])..=hi(c[1]) {
                    cells[gy * n + gx].push(i as u32);
                }
            }
        }
        Self { origin, cell, n, cells }
    }
}

/// Distance along unit 2D direction `d` from `p` to the unit circle at `c`, entering from outside.
fn hit_circle(p: [f64; 2], d: [f64; 2], c: [f64; 2]) -> Option<f64> {
    let (ox, oy) = (p[0] - c[0], p[1] - c[1]);
    let b = ox * d[0] + oy * d[1];
    let cc = ox * ox + oy * oy - 1.0;
    if cc <= 0.0 || b >= 0.0 {
        // Inside or moving away: no entering hit.
        return None;
    }
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    Some(-b - disc.sqrt())
}

/// Smallest bundle density accepted: a bundle's radius is sqrt(N / ρ) fiber radii and its
/// neighbour grid has (radius)² cells, so ρ → 0 (a fuzzed `--rho 1e-320`) overflowed the grid.
pub const MIN_DENSITY: f64 = 1e-3;

impl Bundle {
    /// Places `n` fibers at density `rho`.
    pub fn generate(n: usize, rho: f64, placement: Placement, seed: u64) -> Result<Self, BundleError> {
        if n == 0 {
            return Err(BundleError::BadCount(n));
        }
        if !(rho >= MIN_DENSITY && rho <= 0.7) {
            return Err(BundleError::BadDensity(rho));
        }
        let radius = (n as f64 / rho).sqrt();
        let mut rng = Rng::for_stream(seed, 0xB0D1E);
        let inner = radius - 1.0;
        let weight = |s: &[f64; 2]| match placement {
            Placement::Uniform => 1.0,
            Placement::Clumped => 1.0 - (s[0] * s[0] + s[1] * s[1]) / (radius * radius) + 1e-3,
        };
        let mut centres = if n == 1 { vec![[0.0, 0.0]] } else { Vec::new() };
        if n > 1 && rho <= 0.45 {
            // Random sequential addition (weighted by rejection): fine below the jamming density.
            let mut attempts = 0usize;
            while centres.len() < n && attempts < 20_000 * n {
                attempts += 1;
                let q = [inner * (2.0 * rng.uniform() - 1.0), inner * (2.0 * rng.uniform() - 1.0)];
                if q[0] * q[0] + q[1] * q[1] > inner * inner || rng.uniform() > weight(&q) {
                    continue;
                }
                if centres.iter().all(|c: &[f64; 2]| (c[0] - q[0]).powi(2) + (c[1] - q[1]).powi(2) >= 4.0) {
                    centres.push(q);
                }
            }
        }
        let mut tries = 0;
        while centres.len() < n && tries < 16 {
            // Triangular lattice of spacing just over 2 with a random offset, sites chosen at random
            // (weighted by the radial profile: Efraimidis–Spirakis keys).
            tries += 1;
            let a = 2.0 + 1e-9;
            let (ox, oy) = (a * rng.uniform(), a * rng.uniform());
            let mut sites = Vec::new();
            let rows = (inner / (a * 0.866)).ceil() as i64 + 2;
            for j in -rows..=rows {
                let y = j as f64 * a * 0.75f64.sqrt() + oy;
                let off = if j % 2 == 0 { 0.0 } else { 0.5 * a };
                let cols = (inner / a).ceil() as i64 + 2;
                for i in -cols..=cols {
                    let x = i as f64 * a + off + ox;
                    if x * x + y * y <= inner * inner {
                        sites.push([x, y]);
                    }
                }
            }
            if sites.len() < n {
                continue;
            }
            let mut keyed: Vec<(f64, [f64; 2])> =
                sites.iter().map(|s| (rng.uniform().max(1e-300).ln() / weight(s), *s)).collect();
            keyed.sort_by(|x, y| y.0.total_cmp(&x.0));
            centres = keyed.into_iter().take(n).map(|k| k.1).collect();
        }
        if centres.len() < n {
            return Err(BundleError::CannotPack { n, rho });
        }
        // Metropolis sweeps: random displacements, rejected on overlap or leaving the disk.
        let mut grid = Grid::build(&centres, radius);
        let sweeps = 60;
        let step = 0.5;
        for _ in 0..sweeps {
            for i in 0..centres.len() {
                let c = centres[i];
                let q = [c[0] + step * (2.0 * rng.uniform() - 1.0), c[1] + step * (2.0 * rng.uniform() - 1.0)];
                let r2 = q[0] * q[0] + q[1] * q[1];
                if r2 > inner * inner {
                    continue;
                }
                if placement == Placement::Clumped && rng.uniform() > (1.0 - r2 / (radius * radius)) / (1.0 - (c[0] * c[0] + c[1] * c[1]) / (radius * radius)) {
                    continue;
                }
                // Neighbours within distance 2 are registered in the 3 × 3 cells around q, even
                // with this sweep's moves (≤ 0.71) not yet in the grid.
                let gx = (((q[0] - grid.origin) / grid.cell).floor().max(0.0) as usize).min(grid.n - 1);
                let gy = (((q[1] - grid.origin) / grid.cell).floor().max(0.0) as usize).min(grid.n - 1);
                let mut overlaps = false;
                for cy in gy.saturating_sub(1)..=(gy + 1).min(grid.n - 1) {
                    for cx in gx.saturating_sub(1)..=(gx + 1).min(grid.n - 1) {
                        overlaps |= grid.cells[cy * grid.n + cx].iter().any(|&j| {
                            let j = j as usize;
                            j != i && {
                                let (dx, dy) = (centres[j][0] - q[0], centres[j][1] - q[1]);
                                dx * dx + dy * dy < 4.0
                            }
                        });
                    }
                }
                if !overlaps {
                    centres[i] = q;
                }
            }
            grid = Grid::build(&centres, radius);
        }
        Ok(Self { centres, radius, rho, grid })
    }

    pub fn len(&self) -> usize {
        self.centres.len()
    }
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Nearest fiber entered along the 2D ray (p, unit d), skipping fiber `skip`.
    pub fn intersect(&self, p: [f64; 2], d: [f64; 2], skip: Option<usize>) -> Option<(usize, f64)> {
        let g = &self.grid;
        // Clip the ray to the grid square.
        let (lo, hi) = (g.origin, g.origin + g.cell * g.n as f64);
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for a in 0..2 {
            if d[a].abs() < 1e-300 {
                if p[a] < lo || p[a] > hi {
                    return None;
                }
            } else {
                let (ta, tb) = ((lo - p[a]) / d[a], (hi - p[a]) / d[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 > t1 {
            return None;
        }
        let start = [p[0] + d[0] * t0, p[1] + d[1] * t0];
        let cell_of = |v: f64| (((v - g.origin) / g.cell).floor().max(0.0) as i64).min(g.n as i64 - 1);
        let (mut cx, mut cy) = (cell_of(start[0]), cell_of(start[1]));
        let step = [if d[0] > 0.0 { 1 } else { -1 }, if d[1] > 0.0 { 1 } else { -1 }];
        let next_t = |c: i64, a: usize| {
            if d[a].abs() < 1e-300 {
                return f64::INFINITY;
            }
            let edge = g.origin + g.cell * (c + if d[a] > 0.0 { 1 } else { 0 }) as f64;
            (edge - p[a]) / d[a]
        };
        let (mut tx, mut ty) = (next_t(cx, 0), next_t(cy, 1));
        let mut best: Option<(usize, f64)> = None;
        loop {
            for &j in &g.cells[cy as usize * g.n + cx as usize] {
                let j = j as usize;
                if Some(j) == skip {
                    continue;
                }
                if let Some(t) = hit_circle(p, d, self.centres[j]) {
                    if best.is_none_or(|b| t < b.1) {
                        best = Some((j, t));
                    }
                }
            }
            let t_exit = tx.min(ty);
            if best.is_some_and(|b| b.1 <= t_exit) || t_exit > t1 {
                return best;
            }
            if tx < ty {
                cx += step[0];
                tx = next_t(cx, 0);
            } else {
                cy += step[1];
                ty = next_t(cy, 1);
            }
            if cx < 0 || cy < 0 || cx >= g.n as i64 || cy >= g.n as i64 {
                return best;
            }
        }
    }

    /// Radial density profile: the fraction of each of `bins` equal-width annuli covered by fiber
    /// centres' disks, estimated by sampling points.
    pub fn radial_density(&self, bins: usize, samples: usize, seed: u64) -> Vec<f64> {
        let mut rng = Rng::new(seed);
        let (mut hit, mut tot) = (vec![0.0; bins], vec![0.0; bins]);
        for _ in 0..samples {
            let (x, y) = (self.radius * (2.0 * rng.uniform() - 1.0), self.radius * (2.0 * rng.uniform() - 1.0));
            let s = (x * x + y * y).sqrt() / self.radius;
            if s >= 1.0 {
                continue;
            }
            let b = ((s * bins as f64) as usize).min(bins - 1);
            tot[b] += 1.0;
            if self.centres.iter().any(|c| (c[0] - x).powi(2) + (c[1] - y).powi(2) < 1.0) {
                hit[b] += 1.0;
            }
        }
        hit.iter().zip(&tot).map(|(h, t)| if *t > 0.0 { h / t } else { 0.0 }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placement_has_no_overlap_and_right_density() {
        for (n, rho) in [(1, 0.3), (2, 0.05), (2, 0.3), (5, 0.4), (100, 0.3), (300, 0.6), (1000, 0.1)] {
            for pl in [Placement::Uniform, Placement::Clumped] {
                let b = Bundle::generate(n, rho, pl, 7).unwrap();
                assert_eq!(b.len(), n);
                assert!((n as f64 / (b.radius * b.radius) - rho).abs() < 1e-12);
                for (i, c) in b.centres.iter().enumerate() {
                    assert!((c[0] * c[0] + c[1] * c[1]).sqrt() <= b.radius - 1.0 + 1e-9);
                    for d in &b.centres[..i] {
                        assert!((c[0] - d[0]).powi(2) + (c[1] - d[1]).powi(2) >= 4.0 - 1e-9, "overlap at N {n} ρ {rho}");
                    }
                }
            }
        }
        assert_eq!(Bundle::generate(0, 0.3, Placement::Uniform, 1).unwrap_err().to_string(), "bundle fiber count N = 0 must be at least 1");
        assert!(Bundle::generate(10, 0.9, Placement::Uniform, 1).is_err());
        assert_eq!(
            Bundle::generate(2, 0.6, Placement::Uniform, 1).unwrap_err().to_string(),
            "cannot place 2 non-overlapping fibers at density ρ = 0.6 (too few fibers for so dense a disk)"
        );
        assert!(Bundle::generate(10, f64::NAN, Placement::Uniform, 1).is_err());
    }

    #[test]
    fn grid_intersection_matches_brute_force() {
        let b = Bundle::generate(400, 0.4, Placement::Uniform, 3).unwrap();
        let mut rng = Rng::new(4);
        for _ in 0..5000 {
            let a = std::f64::consts::TAU * rng.uniform();
            let d = [a.cos(), a.sin()];
            let p = [b.radius * (2.0 * rng.uniform() - 1.0) * 1.2, b.radius * (2.0 * rng.uniform() - 1.0) * 1.2];
            let skip = Some(rng.below(400) as usize);
            let brute = b
                .centres
                .iter()
                .enumerate()
                .filter(|(j, _)| Some(*j) != skip)
                .filter_map(|(j, c)| hit_circle(p, d, *c).map(|t| (j, t)))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            assert_eq!(b.intersect(p, d, skip).map(|x| x.0), brute.map(|x| x.0));
        }
    }
}
