//! The fur BCSDF's azimuthal terms tabulated once per material (docs/single-fiber-model.md,
//! "Tabulation").
//!
//! Summed over the offset quadrature, each lobe's azimuthal term depends on the material, on θ_o
//! (through the projected index, the projected absorption, and the Fresnel factors and exit
//! azimuths at the tilted scales, which are odd in θ_o) and on the relative azimuth φ. A table
//! holds, per row θ_r and grid point φ_k:
//!
//! - `a_j(φ_k)` per channel: Σ_nodes w · E_j · N_j, the value eval multiplies by M_j;
//! - `p_j(φ_k)`: Σ_nodes (node pick) · (lobe pick) · N_j, the density sampling draws from.
//!
//! Between grid points both are linear in φ, between rows linear in θ_o. Sampling draws from that
//! same interpolant (a row with its θ weight, a lobe with its mass, a segment from the row's CDF,
//! then the exact inverse of the linear density within it), so `pdf` equals `sample.pdf` up to
//! rounding. Each row is rescaled so that its integrals are the quadrature's lobe energies and lobe
//! masses (the residual lobe, constant in φ, is not tabulated), which keeps every lossless row's
//! energy at exactly the quadrature's (1 with the guided light returned).
//!
//! Rows are built on first use (a stress test that draws 10⁴ materials touches two rows each) or
//! all at once with [`super::FurBcsdf::tabulate`].

use super::LOBE_COUNT;
use super::quadrature::Quadrature;
use super::scattered_latitudes::ScatteredLatitudes;
use crate::azimuthal::wrapped_gaussian;
use crate::math::{FRAC_PI_2, PI, TAU};
use crate::sampling::invert_linear_segment;
use crate::{Rgb, Vec3};
use std::sync::OnceLock;

/// Lobes with a tabulated azimuthal term: R, TT, TRT, TT^s, TRT^s (the residual is uniform in φ).
pub(super) const TABULATED: usize = 5;
/// Floats per grid point: `a_j` (3 channels) for each tabulated lobe, then `p_j`, then R's cone
/// offset and its spread.
const STRIDE: usize = 4 * TABULATED + 2;
/// Where R's cone offset is: the R-weighted mean over the nodes of how far (in sine) the latitude
/// each node's reflection leaves at lies from the model's R cone at its exit azimuth
/// ([`super::longitudinal_terms::LongitudinalTerms::m_r`]; the quadrature form keeps each node's).
/// Then its standard deviation over the nodes, which widens the lobe: where the tilted reflection
/// turns tangent to the wall and is taken at the untilted normal, nodes a few degrees apart in φ
/// leave on either side of the cone (`example-b` at −60°: offsets +0.015 and −0.014 at h = 0.9 and
/// 0.95), and one centre alone left R's table 3.1 % from the quadrature.
pub(super) const R_OFFSET: usize = 4 * TABULATED;
pub(super) const R_SPREAD: usize = R_OFFSET + 1;

/// Resolution of a material's tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TableSize {
    /// Rows in θ_o over [−π/2, π/2], ends included.
    pub n_theta: usize,
    /// Grid points in φ over [−π, π) (periodic).
    pub n_phi: usize,
}

impl TableSize {
    /// Grid steps at most β_n / 6 in φ: a linear interpolant of a Gaussian of width σ sampled at
    /// steps Δ has a relative L2 error of ≈ 0.08 (Δ/σ)², 0.2 % here, and every lobe is at least
    /// β_n wide; the cap (2048) is reached only near the smallest roughness. 191 rows in θ_o, the
    /// step of 96 rows over [0, π/2]: the absorbing presets' TRT lobes change fastest with θ_o,
    /// and 64 rows there left them at 0.7 % (docs/single-fiber-model.md, "Tabulation"); the rows
    /// cover both signs because the tilted scales make the lobes odd in θ_o.
    pub fn for_beta_n(beta_n: f64) -> Self {
        let n_phi = ((TAU * 6.0 / beta_n).ceil() as usize).div_ceil(8) * 8;
        Self { n_theta: 191, n_phi: n_phi.clamp(96, 2048) }
    }

    fn validate(self) -> Self {
        assert!(self.n_theta >= 2 && self.n_phi >= 8 && self.n_phi % 2 == 0, "table size {self:?}");
        self
    }
}

/// One θ_o row: the interpolation nodes in φ and what sampling needs.
#[derive(Clone, Debug)]
pub(super) struct Row {
    /// Per grid point: `a_j` (R, TT, TRT, TT^s, TRT^s, 3 channels each), then `p_j`, then R's
    /// cone offset and its spread.
    values: Vec<[f32; STRIDE]>,
    /// Per tabulated lobe: the CDF of `p_j`'s interpolant at the grid points (n_phi + 1 entries).
    cdf: Vec<f64>,
    /// Per tabulated lobe, n_phi entries: the segment where the CDF passes g/n_phi of the mass, so
    /// that sampling starts its search there (a binary search over the CDF was a seventh of the
    /// bundle simulator's time, in cache misses).
    guide: Vec<u32>,
    /// Lobe energies from the quadrature (what the `a_j` interpolants integrate to).
    pub(super) energy: [Rgb; LOBE_COUNT],
    /// Lobe masses (integrals of the `p_j` interpolants, plus for TT^s and TRT^s the part that
    /// scattered again; the residual's from the quadrature). They sum to `total`.
    pub(super) mass: [f64; LOBE_COUNT],
    pub(super) total: f64,
    /// TT^s and TRT^s hold, in `a_j` and `p_j`, only the light of the first walk; the light that
    /// scattered again is uniform in φ, with these energies and masses
    /// ([`super::quadrature::Rescattered`]).
    pub(super) later_energy: [Rgb; 2],
    pub(super) later_mass: [f64; 2],
    /// The scattered lobes' latitudes at this row's θ_o (None without a medulla).
    pub(super) scattered: Option<ScatteredLatitudes>,
    /// The quadrature's TT and TRT cone centres at this row's θ_o, as offsets (in sine) from
    /// Marschner's shifts: interpolated between rows and added to the shifts at the frame's own
    /// θ_o, which follow θ_o exactly.
    pub(super) latitude_offsets: [f64; 2],
}

/// The tables of one material; rows are built from the quadrature on first use.
pub(super) struct AzimuthalTable {
    size: TableSize,
    rows: Box<[OnceLock<Row>]>,
}

impl std::fmt::Debug for AzimuthalTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let built = self.rows.iter().filter(|r| r.get().is_some()).count();
        write!(f, "AzimuthalTable {{ {:?}, {built} rows built }}", self.size)
    }
}

/// Where a relative azimuth falls on the φ grid: the two grid points and the weight of the second.
#[derive(Clone, Copy, Debug)]
pub(super) struct PhiCell {
    k0: usize,
    k1: usize,
    t: f64,
}

impl AzimuthalTable {
    pub(super) fn new(size: TableSize) -> Self {
        let size = size.validate();
        Self { size, rows: (0..size.n_theta).map(|_| OnceLock::new()).collect() }
    }

    pub(super) fn size(&self) -> TableSize {
        self.size
    }

    fn step(&self) -> f64 {
        TAU / self.size.n_phi as f64
    }

    /// The two rows around θ_o and the weight of the second.
    pub(super) fn rows_for(&self, sin_o: f64, cos_o: f64) -> (usize, usize, f64) {
        let n = self.size.n_theta;
        let x = (sin_o.atan2(cos_o.max(0.0)) + FRAC_PI_2) / PI * (n - 1) as f64;
        let r0 = (x.floor().max(0.0) as usize).min(n - 2);
        (r0, r0 + 1, (x - r0 as f64).clamp(0.0, 1.0))
    }

    pub(super) fn row(&self, q: &Quadrature, r: usize) -> &Row {
        self.rows[r].get_or_init(|| self.build(q, r))
    }

    /// Builds every row not built yet.
    pub(super) fn build_all(&self, q: &Quadrature) {
        (0..self.size.n_theta).for_each(|r| {
            self.row(q, r);
        });
    }

    pub(super) fn phi_cell(&self, phi: f64) -> PhiCell {
        let n = self.size.n_phi;
        let x = ((phi + PI) / self.step()).max(0.0);
        let k0 = (x.floor() as usize).min(n - 1);
        PhiCell { k0, k1: (k0 + 1) % n, t: (x - k0 as f64).clamp(0.0, 1.0) }
    }

    /// Row `r` from the quadrature frame at θ_r (φ_o = 0).
    fn build(&self, q: &Quadrature, r: usize) -> Row {
        let TableSize { n_theta, n_phi: n } = self.size;
        let dphi = self.step();
        let theta = -FRAC_PI_2 + r as f64 / (n_theta - 1) as f64 * PI;
        let (s, c) = theta.sin_cos();
        let frame = q.prepare(Vec3::new(s, c, 0.0));
        let beta_n = q.params().beta_n;
        let widths = [beta_n, beta_n * std::f64::consts::SQRT_2, beta_n * 3f64.sqrt()];
        let profiles = q.profiles();
        let mut a = vec![[0.0f64; 3 * TABULATED]; n];
        let mut p = vec![[0.0f64; TABULATED]; n];
        // R's cone offset and its square, weighted by R's term, per grid point.
        let mut r_moved = vec![[0.0f64; 2]; n];
        let grid = |k: usize| -PI + k as f64 * dphi;
        let total = frame.node_total;
        for node in &frame.nodes {
            let pick = if total > 0.0 { node.weight / total } else { 0.0 };
            // The node's medulla profile with its 8 corners blended once, read at every φ point.
            let blended = node.cn.as_ref().zip(q.turned()).map(|(cn, turned)| turned.blend(cn));
            for j in 0..TABULATED {
                let (e, sel) = (node.energy[j] * node.quad, pick * node.select[j]);
                if e.0.iter().all(|&x| x == 0.0) && sel == 0.0 {
                    continue;
                }
                // R's offset and its square, weighted by R's term (0 for the other lobes).
                let moved = if j == 0 { [e.mean() * node.r_offset, e.mean() * node.r_offset * node.r_offset] } else { [0.0; 2] };
                // A lobe's azimuthal term per channel (the scattered lobes' differ) and its density.
                let mut add = |k: usize, (value, density): (Rgb, f64)| {
                    for ch in 0..3 {
                        a[k][3 * j + ch] += e.0[ch] * value.0[ch];
                    }
                    p[k][j] += sel * density;
                };
                let gaussian = |x: f64, w: f64| {
                    let g = wrapped_gaussian(x, w);
                    (Rgb::splat(g), g)
                };
                if j < 3 {
                    // Only grid points within the Gaussian's reach (7 widths) can be non-zero.
                    let (centre, reach) = (node.centre[j], 7.0 * widths[j]);
                    let mut put = |k: usize| {
                        let g = gaussian(grid(k) - centre, widths[j]);
                        add(k, g);
                        if j == 0 {
                            r_moved[k] = [r_moved[k][0] + moved[0] * g.1, r_moved[k][1] + moved[1] * g.1];
                        }
                    };
                    if reach >= PI {
                        (0..n).for_each(put);
                    } else {
                        let lo = ((centre - reach + PI) / dphi).ceil() as i64;
                        let hi = ((centre + reach + PI) / dphi).floor() as i64;
                        for i in lo..=hi {
                            put(i.rem_euclid(n as i64) as usize);
                        }
                    }
                } else if let Some(profile) = &blended {
                    let shift = node.shift[j - 3];
                    // The first walk's part only: the rest is uniform in φ (Row::later_energy).
                    (0..n).for_each(|k| add(k, frame.rescattered.mix(profiles.blended_azimuthal_pdf(profile, grid(k) - shift, node.mirrored), 0.0)));
                }
            }
        }
        let r_offset: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let weight = (a[k][0] + a[k][1] + a[k][2]) / 3.0;
                if weight > 0.0 {
                    let mean = r_moved[k][0] / weight;
                    [mean, (r_moved[k][1] / weight - mean * mean).max(0.0).sqrt()]
                } else {
                    [0.0; 2]
                }
            })
            .collect();
        // Rescale each lobe's interpolant to the quadrature's energy and mass (the periodic
        // trapezoid rule is the interpolant's exact integral).
        let mut mass_q = [0.0; LOBE_COUNT];
        if total > 0.0 {
            for node in &frame.nodes {
                for (m, s) in mass_q.iter_mut().zip(node.select) {
                    *m += node.weight / total * s;
                }
            }
        }
        let later_energy = [3, 4].map(|j| frame.energy[j] * frame.rescattered.share);
        let later_mass = [3, 4].map(|j| mass_q[j] * frame.rescattered.pick);
        for j in 0..TABULATED {
            let (first_energy, first_mass) = if j < 3 { (frame.energy[j], mass_q[j]) } else { (frame.energy[j] - later_energy[j - 3], mass_q[j] - later_mass[j - 3]) };
            for ch in 0..3 {
                let sum: f64 = a.iter().map(|v| v[3 * j + ch]).sum::<f64>() * dphi;
                let scale = if sum > 0.0 { first_energy.0[ch].max(0.0) / sum } else { 0.0 };
                a.iter_mut().for_each(|v| v[3 * j + ch] *= scale);
            }
            let sum: f64 = p.iter().map(|v| v[j]).sum::<f64>() * dphi;
            let scale = if sum > 0.0 { first_mass.max(0.0) / sum } else { 0.0 };
            p.iter_mut().for_each(|v| v[j] *= scale);
        }
        let values: Vec<[f32; STRIDE]> = (0..n)
            .map(|k| {
                std::array::from_fn(|i| match i {
                    R_OFFSET => r_offset[k][0] as f32,
                    R_SPREAD => r_offset[k][1] as f32,
                    i if i < 3 * TABULATED => a[k][i] as f32,
                    i => p[k][i - 3 * TABULATED] as f32,
                })
            })
            .collect();
        // Everything sampling and eval use is recomputed from the stored values, so the two agree.
        let mut cdf = vec![0.0; TABULATED * (n + 1)];
        let mut mass = [0.0; LOBE_COUNT];
        for j in 0..TABULATED {
            let c = &mut cdf[j * (n + 1)..(j + 1) * (n + 1)];
            for k in 0..n {
                let (p0, p1) = (values[k][3 * TABULATED + j] as f64, values[(k + 1) % n][3 * TABULATED + j] as f64);
                c[k + 1] = c[k] + 0.5 * dphi * (p0 + p1);
            }
            mass[j] = c[n];
        }
        // (Without a medulla the share that scattered again is 0, so the later parts are empty
        // exactly where a row has no latitudes to draw them from.)
        mass[3] += later_mass[0];
        mass[4] += later_mass[1];
        // The interpolants integrate to these up to the f32 rounding of the stored values (~1e-7);
        // the exact energies keep a lossless fiber's albedo at 1 to the last bits.
        let energy = frame.energy;
        mass[5] = mass_q[5];
        let total = mass.iter().sum();
        let mut guide = vec![0u32; TABULATED * n];
        for j in 0..TABULATED {
            let c = &cdf[j * (n + 1)..(j + 1) * (n + 1)];
            let mut k = 0;
            for g in 0..n {
                let target = g as f64 / n as f64 * c[n];
                while k + 1 < n && c[k + 1] <= target {
                    k += 1;
                }
                guide[j * n + g] = k as u32;
            }
        }
        Row { values, cdf, guide, energy, mass, total, later_energy, later_mass, scattered: frame.scattered.clone(), latitude_offsets: frame.latitude_offsets }
    }
}

impl Row {
    /// `a_j` per channel and `p_j` at a φ cell, each tabulated lobe.
    pub(super) fn at(&self, cell: PhiCell) -> [f64; STRIDE] {
        let (v0, v1) = (&self.values[cell.k0], &self.values[cell.k1]);
        std::array::from_fn(|i| v0[i] as f64 + cell.t * (v1[i] as f64 - v0[i] as f64))
    }

    /// R's cone offset and its spread at a φ cell.
    pub(super) fn r_offset_at(&self, cell: PhiCell) -> [f64; 2] {
        let (v0, v1) = (&self.values[cell.k0], &self.values[cell.k1]);
        [R_OFFSET, R_SPREAD].map(|i| v0[i] as f64 + cell.t * (v1[i] as f64 - v0[i] as f64))
    }

    /// Draws φ from lobe `j`'s interpolant (`j` < [`TABULATED`], positive mass) with one uniform:
    /// a segment from the CDF, then the inverse of the linear density within it.
    pub(super) fn sample_phi(&self, j: usize, u: f64) -> f64 {
        let n = self.values.len();
        let dphi = TAU / n as f64;
        let c = &self.cdf[j * (n + 1)..(j + 1) * (n + 1)];
        let target = u * c[n];
        // First segment whose upper CDF exceeds the target (it has positive mass), searched from
        // the guide's entry, which lies at or before it.
        let mut k = self.guide[j * n + ((u * n as f64) as usize).min(n - 1)] as usize;
        while k + 1 < n && c[k + 1] <= target {
            k += 1;
        }
        // u → 1 can round `target` up to the total: then the search ends on the last segment,
        // which may hold no mass; step back to the last one that does.
        while k > 0 && !(c[k + 1] > c[k]) {
            k -= 1;
        }
        let target = target.min(c[k + 1]);
        let (p0, p1) = (self.values[k][3 * TABULATED + j] as f64, self.values[(k + 1) % n][3 * TABULATED + j] as f64);
        let x = invert_linear_segment(p0, p1, (target - c[k]) / dphi);
        -PI + (k as f64 + x) * dphi
    }
}
