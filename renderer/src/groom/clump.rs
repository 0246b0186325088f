//! Clumps: guide strands and the nearest-guide lookup that assigns every strand to one.
//!
//! Invariants: a strand's clump is the guide whose root is nearest to its root (ties to the
//! lower guide index), found exactly with a uniform grid; the attraction moves no root (t = 0)
//! and is the identity for strays and for an attraction of 0.

use bcsdf::Vec3;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Grid cells keyed by their integer coordinates.
type Cells = HashMap<(i64, i64, i64), Vec<u32>, BuildHasherDefault<CellHasher>>;

/// Guide roots bucketed on a uniform grid of cubic cells.
#[derive(Debug)]
pub struct GuideGrid {
    roots: Vec<Vec3>,
    cell: f64,
    cells: Cells,
}

/// A hasher for cell coordinates: one rotate, xor and multiply per coordinate. A lookup probes
/// 27 cells or more, once per grown strand, and the default SipHash was a sixth of building a
/// groomed scene (`hamsters`, `perf`). Keys are grid coordinates, not input an adversary picks,
/// and the map is only looked up, never iterated, so nothing depends on the hash's values.
#[derive(Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(23) ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn finish(&self) -> u64 {
        // The multiply leaves the low bits weakest, and the map indexes by its low bits.
        self.0 ^ (self.0 >> 29)
    }
}

impl GuideGrid {
    /// A grid over `roots` with cells of edge `cell` (the mean guide spacing is a good choice:
    /// about one guide per cell on a surface).
    pub fn new(roots: Vec<Vec3>, cell: f64) -> Self {
        let cell = if cell.is_finite() && cell > 0.0 { cell } else { 1.0 };
        let mut cells = Cells::default();
        for (i, r) in roots.iter().enumerate() {
            cells.entry(cell_of(*r, cell)).or_default().push(i as u32);
        }
        GuideGrid { roots, cell, cells }
    }

    fn key(&self, p: Vec3) -> (i64, i64, i64) {
        cell_of(p, self.cell)
    }

    /// The index of the guide nearest to `p` (None without guides).
    pub fn nearest(&self, p: Vec3) -> Option<u32> {
        if self.roots.is_empty() {
            return None;
        }
        let (cx, cy, cz) = self.key(p);
        let mut best: Option<(f64, u32)> = None;
        let consider = |best: &mut Option<(f64, u32)>, i: u32| {
            let d = (self.roots[i as usize] - p).length_squared();
            if best.is_none_or(|(bd, bi)| d < bd || (d == bd && i < bi)) {
                *best = Some((d, i));
            }
        };
        // Shells of cells at Chebyshev distance r: every guide in shell r + 1 or beyond is at
        // least r cells away, so once the best is within r cells nothing farther can win.
        const MAX_SHELL: i64 = 8;
        for r in 0..=MAX_SHELL {
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                            continue;
                        }
                        if let Some(v) = self.cells.get(&(cx + dx, cy + dy, cz + dz)) {
                            v.iter().for_each(|&i| consider(&mut best, i));
                        }
                    }
                }
            }
            if let Some((d, _)) = best {
                if d.sqrt() <= r as f64 * self.cell {
                    return best.map(|b| b.1);
                }
            }
        }
        // Far outside the grid (never on a surface the guides were sampled on): brute force.
        (0..self.roots.len() as u32).for_each(|i| consider(&mut best, i));
        best.map(|b| b.1)
    }
}

/// The grid cell of `p` for cells of edge `cell`.
fn cell_of(p: Vec3, cell: f64) -> (i64, i64, i64) {
    let q = |v: f64| (v / cell).floor() as i64;
    (q(p.x), q(p.y), q(p.z))
}

/// Moves the vertices of a strand toward its guide's: vertex k of `n + 1` (t = k / n) goes
/// `f · t^p` of the way to the guide's vertex k. Both have the same vertex count.
pub fn attract(strand: &mut [(Vec3, f64)], guide: &[(Vec3, f64)], f: f64, p: f64) {
    let n = strand.len().saturating_sub(1).max(1) as f64;
    if f == 0.0 {
        return;
    }
    for (k, (v, g)) in strand.iter_mut().zip(guide).enumerate() {
        let w = f * (k as f64 / n).powf(p);
        v.0 = v.0 + (g.0 - v.0) * w;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::sampling::Rng;

    #[test]
    fn nearest_guide_matches_brute_force() {
        let mut rng = Rng::new(4);
        let guides: Vec<Vec3> = (0..500).map(|_| Vec3::new(rng.uniform(), rng.uniform(), 0.01 * rng.uniform())).collect();
        let grid = GuideGrid::new(guides.clone(), (1.0f64 / 500.0).sqrt());
        for _ in 0..2000 {
            // Also points well outside the guides' box.
            let p = Vec3::new(3.0 * rng.uniform() - 1.0, 3.0 * rng.uniform() - 1.0, rng.uniform() - 0.5);
            let brute = (0..guides.len()).min_by(|&a, &b| (guides[a] - p).length_squared().total_cmp(&(guides[b] - p).length_squared())).unwrap();
            let got = grid.nearest(p).unwrap() as usize;
            assert_eq!((guides[got] - p).length(), (guides[brute] - p).length(), "{p:?}");
        }
        assert_eq!(GuideGrid::new(Vec::new(), 0.1).nearest(Vec3::ZERO), None);
        // Guides on a line (a thin strip of mesh), with cells as fine as a surface estimate
        // would make them and as the line's spacing makes them: exact either way.
        let line: Vec<Vec3> = (0..300).map(|_| Vec3::new(rng.uniform(), 1e-7 * rng.uniform(), 0.0)).collect();
        for cell in [(1e-7f64 / 300.0).sqrt(), 1.0 / 300.0] {
            let grid = GuideGrid::new(line.clone(), cell);
            for _ in 0..300 {
                let p = Vec3::new(rng.uniform(), 1e-7 * rng.uniform(), 0.0);
                let brute = line.iter().map(|g| (*g - p).length()).fold(f64::INFINITY, f64::min);
                assert_eq!((line[grid.nearest(p).unwrap() as usize] - p).length(), brute);
            }
        }
    }

    #[test]
    fn attraction_keeps_the_root_and_reaches_the_guide_tip_at_full_strength() {
        let strand: Vec<(Vec3, f64)> = (0..5).map(|k| (Vec3::new(0.0, k as f64, 0.0), 1e-5)).collect();
        let guide: Vec<(Vec3, f64)> = (0..5).map(|k| (Vec3::new(1.0, k as f64, 0.0), 2e-5)).collect();
        let mut s = strand.clone();
        attract(&mut s, &guide, 1.0, 1.0);
        assert_eq!(s[0], strand[0]);
        assert_eq!(s[4].0, guide[4].0);
        assert_eq!(s[2].0, Vec3::new(0.5, 2.0, 0.0));
        // Radii are the strand's own.
        assert!(s.iter().all(|v| v.1 == 1e-5));
        let mut t = strand.clone();
        attract(&mut t, &guide, 0.0, 2.0);
        assert_eq!(t, strand);
        // A larger exponent keeps the strand closer to its own path except near the tip.
        let mut u = strand.clone();
        attract(&mut u, &guide, 1.0, 3.0);
        assert!(u[2].0.x < s[2].0.x && u[4].0 == guide[4].0);
    }
}
