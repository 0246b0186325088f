//! Medulla scattering profiles: Monte Carlo tables that give the scattered lobes TT^s and TRT^s
//! their shapes.
//!
//! The tables come from a 3D random walk in a unit-radius infinite cylinder filled with a
//! non-absorbing medium (scattering coefficient σ in units of the cylinder radius, Henyey–Greenstein
//! anisotropy g), conditioned on at least one scattering event (`simulator medulla` makes them).
//! Three quantities are tabulated:
//!
//! - **azimuthal profile by exit impact parameter** `cn_impact[σ][h][g][φ, b]`: probability of the
//!   exit azimuth bin and of the bin of the exiting ray's *signed* projected impact parameter b
//!   (n_impact bins over [−1, 1], medulla radii; positive for a ray circulating counter-clockwise
//!   about the axis, the sense in which φ grows), for light entering perpendicular to the axis at
//!   offset h ≥ 0 (mirrored for h < 0: φ and b change sign). φ uses the fiber convention (0 = back
//!   toward the source, ±π = straight through), measured from the entering ray. The outer
//!   boundary turns what leaves by an angle that depends on b and its sign (`fur/first_exit.rs`),
//!   so the model needs the two together (since version 3).
//! - **azimuthal profile** `cn[σ][h][g][φ]`: its marginal over b (computed on loading, not
//!   stored). Read as a density linear between bin centres (periodic), sampled exactly as such.
//! - **longitudinal profiles** `cm_back[σ][g][θ][s]`, `cm_fwd[…]`: probability of the exit sin θ bin
//!   for light entering at longitudinal angle θ ≥ 0 (uniform offset), split by whether it leaves
//!   backward (|φ| < π/2) or forward; each is normalised on its own.
//! - **mean path** `path[σ][h][g]`: mean path length after the first scattering event (radii);
//!   since version 2 the model absorbs with the `absorption` table instead, and this one stays as
//!   a summary of the walks (the re-simulation test checks it).
//! - **absorption** `absorption[σ][h][g][s]`: the share of the scattered light an absorbing
//!   medulla lets out, given the first flight's absorption: Σ e^{−s (x + L)} / Σ e^{−s x} over the
//!   walks of the azimuthal cells, x the first flight (entry to the first scattering) and L the
//!   path after it (medulla radii), at n_absorption values of s = σ_m,a κ uniform in ln(1 + s) over
//!   [0, absorption_max]. The model's chance of scattering, σ_s/σ_t (1 − e^{−σ_t ℓ}), already
//!   absorbs the first flight; what it leaves out is that a walk scattering early (which goes on
//!   forward through the whole medulla) is longer, so the two are not independent (the mean of
//!   e^{−s L} alone was 1.4 % too bright at dark's medulla; since version 4). The mean over the
//!   walks, not e^{−s·mean path}, which underestimates it (Jensen; 2.2× at σ_m,a = 2 against a
//!   physical fiber). Read log-linearly in s; 32 nodes keep that reading's own error (ln T is
//!   convex in s) below 0.2 % where 12 gave 1.3 %.
//! - **exit geometry** `exit[σ][g][θ][b, |z|]`: probability of the bin of the exiting ray's
//!   projected impact parameter b (its distance from the axis in the cross-section, in medulla
//!   radii) and of its axial direction cosine |z|, n_exit × n_exit bins uniform over [0, 1]², from
//!   the same walks as the longitudinal profiles. What happens to the light after it leaves the
//!   medulla (the cortex and the fiber's boundary, `fur/escape.rs`) depends on these two only.
//!
//! Lookups interpolate multilinearly between grid cells. Because a convex combination of normalised
//! distributions is normalised, sampling picks one corner with its interpolation weight and samples
//! that corner's histogram, which draws exactly from the interpolated density.
//!
//! The tables are `ndarray` arrays with the grid's shapes (the histogram axis last), always in
//! standard (row-major) layout: the lookups on the BCSDF's hot path read a corner's histogram from
//! the contiguous buffer at an offset computed once per corner.

use crate::math::{PI, TAU};
use crate::sampling::{ONE_MINUS_EPSILON, choose, invert_linear_segment};
use ndarray::{Array, Array3, Array4, ArrayBase, Axis, Data, Dimension, IntoDimension};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::sync::OnceLock;
use thiserror::Error;

/// Format identifier stored in the file's metadata.
pub const FORMAT: &str = "furlod-medulla-profiles";
/// Bumped whenever the layout or the meaning of a table changes.
pub const VERSION: u32 = 4;

/// The embedded tables (`data/medulla_profiles.safetensors`).
pub static EMBEDDED_BYTES: &[u8] = include_bytes!("../../data/medulla_profiles.safetensors");

/// Errors reading a profile file.
#[derive(Debug, Error)]
pub enum ProfileError {
    #[error("medulla profile file is not valid safetensors: {0}")]
    Format(String),
    #[error("medulla profile file has no metadata entry `{0}`")]
    MissingMetadata(&'static str),
    #[error("medulla profile file: {0}")]
    Invalid(String),
}

/// Grid resolution and ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileGrid {
    /// Optical radii σ_j = exp(j · ln(1 + σ_max) / (n_sigma − 1)) − 1.
    pub n_sigma: usize,
    pub sigma_max: f64,
    /// Offsets h_j = j / (n_h − 1).
    pub n_h: usize,
    /// Anisotropies g_j = j · g_max / (n_g − 1).
    pub n_g: usize,
    pub g_max: f64,
    /// Entry angles θ_j = j · theta_max / (n_theta_in − 1).
    pub n_theta_in: usize,
    pub theta_max: f64,
    /// Exit azimuth bins over [−π, π).
    pub n_phi: usize,
    /// Exit sin θ bins over [−1, 1).
    pub n_theta_out: usize,
    /// Bins per axis of the exit-geometry table (impact parameter, |axial cosine|), each over [0, 1].
    pub n_exit: usize,
    /// Bins of the signed exit impact parameter over [−1, 1] in the azimuthal table (even).
    pub n_impact: usize,
    /// Absorption exponents s_j = exp(j · ln(1 + s_max) / (n_absorption − 1)) − 1 of the absorption table.
    pub n_absorption: usize,
    pub absorption_max: f64,
}

impl ProfileGrid {
    /// The resolution shipped in `data/`.
    pub const DEFAULT: Self = Self {
        n_sigma: 14,
        sigma_max: 32.0,
        n_h: 12,
        n_g: 8,
        g_max: 0.95,
        n_theta_in: 10,
        theta_max: 85.0 * PI / 180.0,
        n_phi: 96,
        n_theta_out: 32,
        n_exit: 16,
        n_impact: 8,
        n_absorption: 32,
        absorption_max: 16.0,
    };

    pub fn sigma(&self, j: usize) -> f64 {
        ((j as f64) * (1.0 + self.sigma_max).ln() / (self.n_sigma - 1) as f64).exp() - 1.0
    }
    pub fn h(&self, j: usize) -> f64 {
        j as f64 / (self.n_h - 1) as f64
    }
    pub fn g(&self, j: usize) -> f64 {
        j as f64 * self.g_max / (self.n_g - 1) as f64
    }
    pub fn theta_in(&self, j: usize) -> f64 {
        j as f64 * self.theta_max / (self.n_theta_in - 1) as f64
    }
    /// The centre of exit sin θ bin k (of the longitudinal tables, over [−1, 1)).
    pub fn theta_out_centre(&self, k: usize) -> f64 {
        -1.0 + (k as f64 + 0.5) * 2.0 / self.n_theta_out as f64
    }
    /// Shape of the azimuthal table: [σ, h, g, φ].
    pub fn cn_shape(&self) -> (usize, usize, usize, usize) {
        (self.n_sigma, self.n_h, self.n_g, self.n_phi)
    }
    /// Shape of the azimuthal table by exit impact parameter: [σ, h, g, φ · n_impact + b].
    pub fn cn_impact_shape(&self) -> (usize, usize, usize, usize) {
        (self.n_sigma, self.n_h, self.n_g, self.n_phi * self.n_impact)
    }
    /// The |b| bin (of n_impact / 2, from b = 0 outward) of the azimuthal table's signed impact bin
    /// `signed`, and whether b < 0 there (the ray circulates clockwise).
    pub fn folded_impact(&self, signed: usize) -> (usize, bool) {
        let half = self.n_impact / 2;
        if signed >= half { (signed - half, false) } else { (half - 1 - signed, true) }
    }
    /// Shape of each longitudinal table: [σ, g, θ_in, sin θ_out].
    pub fn cm_shape(&self) -> (usize, usize, usize, usize) {
        (self.n_sigma, self.n_g, self.n_theta_in, self.n_theta_out)
    }
    /// The j-th absorption exponent of the absorption table.
    pub fn absorption(&self, j: usize) -> f64 {
        ((j as f64) * (1.0 + self.absorption_max).ln() / (self.n_absorption - 1) as f64).exp() - 1.0
    }
    /// Shape of the absorption table: [σ, h, g, s].
    pub fn absorption_shape(&self) -> (usize, usize, usize, usize) {
        (self.n_sigma, self.n_h, self.n_g, self.n_absorption)
    }
    /// Shape of the exit-geometry table: [σ, g, θ_in, b · n_exit + |z|].
    pub fn exit_shape(&self) -> (usize, usize, usize, usize) {
        (self.n_sigma, self.n_g, self.n_theta_in, self.n_exit * self.n_exit)
    }
    /// Shape of the mean-path table: [σ, h, g].
    pub fn path_shape(&self) -> (usize, usize, usize) {
        (self.n_sigma, self.n_h, self.n_g)
    }

    fn sigma_coord(&self, sigma: f64) -> f64 {
        (sigma.max(0.0)).ln_1p() / (1.0 + self.sigma_max).ln() * (self.n_sigma - 1) as f64
    }
    fn to_json(self) -> String {
        format!(
            "{{\"n_sigma\":{},\"sigma_max\":{},\"n_h\":{},\"n_g\":{},\"g_max\":{},\"n_theta_in\":{},\"theta_max\":{},\"n_phi\":{},\"n_theta_out\":{},\"n_exit\":{},\"n_impact\":{},\"n_absorption\":{},\"absorption_max\":{}}}",
            self.n_sigma,
            self.sigma_max,
            self.n_h,
            self.n_g,
            self.g_max,
            self.n_theta_in,
            self.theta_max,
            self.n_phi,
            self.n_theta_out,
            self.n_exit,
            self.n_impact,
            self.n_absorption,
            self.absorption_max
        )
    }
    fn from_json(s: &str) -> Result<Self, ProfileError> {
        let v: serde_json::Value =
            serde_json::from_str(s).map_err(|e| ProfileError::Invalid(format!("grid metadata: {e}")))?;
        let get = |k: &str| {
            v.get(k).and_then(|x| x.as_f64()).ok_or_else(|| ProfileError::Invalid(format!("grid metadata lacks `{k}`")))
        };
        let count = |k: &str| -> Result<usize, ProfileError> {
            let x = get(k)?;
            if !(2.0..=4096.0).contains(&x) || x.fract() != 0.0 {
                return Err(ProfileError::Invalid(format!("grid `{k}` = {x} is not a count in [2, 4096]")));
            }
            Ok(x as usize)
        };
        // The ranges: every lookup divides by them (σ on a log scale), so a zero, negative or
        // non-finite range would turn every interpolation weight into NaN.
        let range = |k: &str, lo: f64, hi: f64, what: &str| -> Result<f64, ProfileError> {
            let x = get(k)?;
            if !(x >= lo && x <= hi) {
                return Err(ProfileError::Invalid(format!("grid `{k}` = {x} is not {what}")));
            }
            Ok(x)
        };
        Ok(Self {
            n_sigma: count("n_sigma")?,
            sigma_max: range("sigma_max", 1e-3, 1e6, "a range in [1e-3, 1e6]")?,
            n_h: count("n_h")?,
            n_g: count("n_g")?,
            g_max: range("g_max", 1e-3, 1.0, "an anisotropy range in [1e-3, 1]")?,
            n_theta_in: count("n_theta_in")?,
            theta_max: range("theta_max", 1e-3, PI / 2.0, "an angle range in [1e-3, pi/2]")?,
            n_phi: count("n_phi")?,
            n_theta_out: count("n_theta_out")?,
            n_exit: count("n_exit")?,
            n_impact: {
                let n = count("n_impact")?;
                if n % 2 != 0 {
                    return Err(ProfileError::Invalid(format!("grid `n_impact` = {n} is odd: its bins must split at b = 0")));
                }
                n
            },
            n_absorption: count("n_absorption")?,
            absorption_max: range("absorption_max", 1e-3, 1e6, "a range in [1e-3, 1e6]")?,
        })
    }
}

/// Linear interpolation position on a uniform grid: lower index, upper index, upper weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lerp {
    pub i0: usize,
    pub i1: usize,
    pub t: f64,
}

impl Lerp {
    /// Position `x` (in grid units) on a grid of `n` nodes; outside the grid the end node is used.
    pub fn at(x: f64, n: usize) -> Self {
        let x = x.clamp(0.0, (n - 1) as f64);
        let i0 = (x.floor() as usize).min(n - 2);
        Self { i0, i1: i0 + 1, t: x - i0 as f64 }
    }
    fn pairs(self) -> [(usize, f64); 2] {
        [(self.i0, 1.0 - self.t), (self.i1, self.t)]
    }
}

/// Interpolation position in (σ, g), shared by all offsets of one conditioning direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SigmaG {
    s: Lerp,
    g: Lerp,
}

/// Interpolation weights of one azimuthal lookup: 8 cells (offsets of their histograms in the
/// table's row-major buffer, also valid in its cumulative table) with their weights.
#[derive(Clone, Copy, Debug)]
pub struct AzimuthalCorners {
    cells: [usize; 8],
    weights: [f64; 8],
}

/// Interpolation weights of the longitudinal profiles for one (σ, g, θ_in): 8 cells (histogram
/// offsets as in [`AzimuthalCorners`], valid in the backward and forward tables alike) with their
/// weights.
#[derive(Clone, Copy, Debug)]
pub struct LongitudinalCorners {
    cells: [usize; 8],
    weights: [f64; 8],
    /// Whether the entry angle was negative (profiles are mirrored in sin θ).
    mirrored: bool,
}

impl LongitudinalCorners {
    /// Whether the lookup reads the profiles mirrored in sin θ (a negative entry angle).
    pub fn mirrored(&self) -> bool {
        self.mirrored
    }
}

/// The tables, ready for lookups and sampling. Read-only once built (the cumulative tables are
/// derived from them), and in standard layout with the grid's shapes.
#[derive(Clone, Debug)]
pub struct MedullaProfiles {
    grid: ProfileGrid,
    cn: Array4<f32>,
    /// The joint of exit azimuth and signed exit impact parameter [σ, h, g, φ · n_impact + b]:
    /// each cell sums to 1, and `cn` is its marginal.
    cn_impact: Array4<f32>,
    cm_back: Array4<f32>,
    cm_fwd: Array4<f32>,
    path: Array3<f32>,
    /// Exit geometry [σ, g, θ_in, b · n_exit + |z|].
    exit: Array4<f32>,
    /// Mean transmission of the walks [σ, h, g, s] (not normalised: values in [0, 1]).
    absorption: Array4<f32>,
    /// Provenance metadata from the file (command, seed, paths per cell, time).
    pub metadata: HashMap<String, String>,
    cn_cdf: Array4<f32>,
    cm_back_cdf: Array4<f32>,
    cm_fwd_cdf: Array4<f32>,
}

/// The table's elements in row-major order. Every table is built in standard layout
/// ([`MedullaProfiles::from_tables`]), so this cannot fail.
fn flat<D: Dimension>(table: &Array<f32, D>) -> &[f32] {
    table.as_slice().expect("medulla tables are in standard layout")
}

/// Offset in [`flat`]'s buffer of the histogram at `cell` (the indices of every axis but the
/// last).
fn row_offset<S: Data, D: Dimension>(table: &ArrayBase<S, D>, cell: &[usize]) -> usize {
    debug_assert_eq!(cell.len() + 1, table.ndim());
    cell.iter().zip(table.strides()).map(|(&i, &s)| i * s as usize).sum()
}

/// The same table in standard layout (a copy only if it is not already).
fn standard<D: Dimension>(table: Array<f32, D>) -> Array<f32, D> {
    if table.is_standard_layout() { table } else { table.as_standard_layout().into_owned() }
}

/// Cumulative sums along the last (histogram) axis, accumulated in f64.
fn cdf_of<D: Dimension>(hist: &Array<f32, D>) -> Array<f32, D> {
    let mut out = hist.clone();
    let last = Axis(hist.ndim() - 1);
    for mut row in out.lanes_mut(last) {
        let mut acc = 0.0f64;
        for y in row.iter_mut() {
            acc += *y as f64;
            *y = acc as f32;
        }
    }
    out
}

/// Inverts a cumulative histogram row with `u` in [0, 1): returns the bin and the remapped uniform.
/// Cumulative masses of the segments between periodic bin centres along the last axis: segment k
/// joins bin k to bin k + 1 (the last wraps to the first) and holds half of each.
fn segment_cdf_of<D: Dimension>(hist: &Array<f32, D>) -> Array<f32, D> {
    let mut out = hist.clone();
    let last = Axis(hist.ndim() - 1);
    for (mut row, src) in out.lanes_mut(last).into_iter().zip(hist.lanes(last)) {
        let n = src.len();
        let mut acc = 0.0f64;
        for (k, y) in row.iter_mut().enumerate() {
            acc += 0.5 * (src[k] as f64 + src[(k + 1) % n] as f64);
            *y = acc as f32;
        }
    }
    out
}

fn invert_cdf<T: Copy + Into<f64>>(cdf: &[T], u: f64) -> (usize, f64) {
    let total = cdf.last().map_or(1.0, |&c| c.into());
    let target = u * total;
    let bin = cdf.partition_point(|&c| c.into() <= target).min(cdf.len() - 1);
    let lo = if bin == 0 { 0.0 } else { cdf[bin - 1].into() };
    let width = cdf[bin].into() - lo;
    let rem = if width > 0.0 { ((u * total - lo) / width).clamp(0.0, ONE_MINUS_EPSILON) } else { 0.5 };
    (bin, rem)
}

/// Draws φ (unmirrored) from a periodic profile read linearly between its bin centres, given its
/// segment CDF ([`segment_cdf_of`]'s rows): a segment by its mass, then the exact inverse of the
/// linear density within it. Shared by the medulla's profiles and the fiber's turned ones.
pub(crate) fn sample_between_centres<T: Copy + Into<f64>>(row: &[T], segment_cdf: &[T], u: f64) -> f64 {
    let n = row.len();
    let (seg, rem) = invert_cdf(segment_cdf, u);
    let (p0, p1): (f64, f64) = (row[seg].into(), row[(seg + 1) % n].into());
    let x = invert_linear_segment(p0, p1, rem * 0.5 * (p0 + p1));
    crate::math::wrap_angle(-PI + (seg as f64 + 0.5 + x) * TAU / n as f64)
}

/// The segment CDF of one periodic profile (bin probabilities), as [`segment_cdf_of`] makes per row.
pub(crate) fn periodic_segment_cdf(row: &[f64]) -> Vec<f64> {
    let n = row.len();
    let mut acc = 0.0;
    (0..n).map(|k| { acc += 0.5 * (row[k] + row[(k + 1) % n]); acc }).collect()
}

/// Reads tensor `name` as an array of the grid's `shape` (the file's row-major order).
fn tensor_f32<D: Dimension>(st: &SafeTensors, name: &str, shape: impl IntoDimension<Dim = D>) -> Result<Array<f32, D>, ProfileError> {
    let shape = shape.into_dimension();
    let t: TensorView = st.tensor(name).map_err(|_| ProfileError::Invalid(format!("missing tensor `{name}`")))?;
    if t.dtype() != Dtype::F32 {
        return Err(ProfileError::Invalid(format!("tensor `{name}` has dtype {:?}, expected F32", t.dtype())));
    }
    let (n, len): (usize, usize) = (t.shape().iter().product(), shape.size());
    if n != len {
        return Err(ProfileError::Invalid(format!("tensor `{name}` has {n} values, the grid needs {len}")));
    }
    let v: Vec<f32> = t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite() || *x < 0.0) {
        return Err(ProfileError::Invalid(format!("tensor `{name}` has a negative or non-finite value at {i}")));
    }
    Ok(Array::from_shape_vec(shape, v).expect("the length was checked"))
}

impl MedullaProfiles {
    /// Builds the tables from raw histograms with the grid's shapes ([`ProfileGrid::cn_impact_shape`],
    /// [`ProfileGrid::cm_shape`], [`ProfileGrid::path_shape`]); each histogram is normalised here,
    /// and the azimuthal profile is the marginal of `cn_impact` over the impact parameter.
    pub fn from_tables(
        grid: ProfileGrid,
        cn_impact: Array4<f32>,
        cm_back: Array4<f32>,
        cm_fwd: Array4<f32>,
        path: Array3<f32>,
        exit: Array4<f32>,
        absorption: Array4<f32>,
        metadata: HashMap<String, String>,
    ) -> Result<Self, ProfileError> {
        if cn_impact.dim() != grid.cn_impact_shape()
            || cm_back.dim() != grid.cm_shape()
            || cm_fwd.dim() != grid.cm_shape()
            || path.dim() != grid.path_shape()
            || exit.dim() != grid.exit_shape()
            || absorption.dim() != grid.absorption_shape()
        {
            return Err(ProfileError::Invalid("table shapes do not match the grid".into()));
        }
        let normalise = |t: Array4<f32>| {
            let mut t = standard(t);
            let bins = t.dim().3;
            for mut row in t.lanes_mut(Axis(3)) {
                let s: f64 = row.iter().map(|&x| x as f64).sum();
                if s > 0.0 {
                    row.iter_mut().for_each(|x| *x = (*x as f64 / s) as f32);
                } else {
                    // An empty histogram (no path left that way): uniform, so lookups stay normalised.
                    row.iter_mut().for_each(|x| *x = 1.0 / bins as f32);
                }
            }
            t
        };
        if let Some(x) = absorption.iter().find(|x| !(**x >= 0.0 && **x <= 1.0)) {
            return Err(ProfileError::Invalid(format!("tensor `absorption` holds {x}, a transmission must lie in [0, 1]")));
        }
        let (cn_impact, cm_back, cm_fwd, path, exit) = (normalise(cn_impact), normalise(cm_back), normalise(cm_fwd), standard(path), normalise(exit));
        let mut cn = Array4::zeros(grid.cn_shape());
        for (mut row, joint) in cn.lanes_mut(Axis(3)).into_iter().zip(cn_impact.lanes(Axis(3))) {
            for (k, y) in row.iter_mut().enumerate() {
                *y = (0..grid.n_impact).map(|b| joint[k * grid.n_impact + b] as f64).sum::<f64>() as f32;
            }
        }
        let absorption = standard(absorption);
        Ok(Self {
            cn_cdf: segment_cdf_of(&cn),
            cm_back_cdf: cdf_of(&cm_back),
            cm_fwd_cdf: cdf_of(&cm_fwd),
            grid,
            cn,
            cn_impact,
            cm_back,
            cm_fwd,
            path,
            exit,
            absorption,
            metadata,
        })
    }

    /// Parses a profile file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ProfileError> {
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| ProfileError::Format(e.to_string()))?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| ProfileError::Format(e.to_string()))?;
        let md: HashMap<String, String> = meta.metadata().clone().unwrap_or_default().into_iter().collect();
        let format = md.get("format").ok_or(ProfileError::MissingMetadata("format"))?;
        if format != FORMAT {
            return Err(ProfileError::Invalid(format!("format is `{format}`, expected `{FORMAT}`")));
        }
        let version = md.get("version").ok_or(ProfileError::MissingMetadata("version"))?;
        if version.parse::<u32>().ok() != Some(VERSION) {
            return Err(ProfileError::Invalid(format!(
                "version is `{version}`, this build reads version {VERSION} (version 4 weighted the absorption table by the first flight's absorption, version 3 split the azimuthal table by the exit impact parameter, version 2 added the exit-geometry and absorption tables); \
                 regenerate with `cargo run --release -p simulator -- medulla` (data/README.md has the shipped command)"
            )));
        }
        let grid = ProfileGrid::from_json(md.get("grid").ok_or(ProfileError::MissingMetadata("grid"))?)?;
        let cn_impact = tensor_f32(&st, "cn_impact", grid.cn_impact_shape())?;
        let cm_back = tensor_f32(&st, "cm_back", grid.cm_shape())?;
        let cm_fwd = tensor_f32(&st, "cm_fwd", grid.cm_shape())?;
        let path = tensor_f32(&st, "path", grid.path_shape())?;
        let exit = tensor_f32(&st, "exit", grid.exit_shape())?;
        let absorption = tensor_f32(&st, "absorption", grid.absorption_shape())?;
        Self::from_tables(grid, cn_impact, cm_back, cm_fwd, path, exit, absorption, md)
    }

    /// Serialises to the safetensors layout read by [`Self::from_bytes`]; `metadata` is added to the
    /// format, version and grid entries.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ProfileError> {
        let g = self.grid;
        let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let tables = [
            ("cn_impact", bytes(flat(&self.cn_impact)), self.cn_impact.shape().to_vec()),
            ("cm_back", bytes(flat(&self.cm_back)), self.cm_back.shape().to_vec()),
            ("cm_fwd", bytes(flat(&self.cm_fwd)), self.cm_fwd.shape().to_vec()),
            ("path", bytes(flat(&self.path)), self.path.shape().to_vec()),
            ("exit", bytes(flat(&self.exit)), self.exit.shape().to_vec()),
            ("absorption", bytes(flat(&self.absorption)), self.absorption.shape().to_vec()),
        ];
        let views: Vec<(String, TensorView)> = tables
            .iter()
            .map(|(n, b, s)| (n.to_string(), TensorView::new(Dtype::F32, s.clone(), b).expect("shape matches data")))
            .collect();
        let mut md = self.metadata.clone();
        md.insert("format".into(), FORMAT.into());
        md.insert("version".into(), VERSION.to_string());
        md.insert("grid".into(), g.to_json());
        safetensors::serialize(views, Some(md)).map_err(|e| ProfileError::Format(e.to_string()))
    }

    /// The tables compiled into this crate. Parsed once; a broken embedded file is a build defect,
    /// caught by this crate's tests.
    pub fn embedded() -> &'static Self {
        static CELL: OnceLock<MedullaProfiles> = OnceLock::new();
        CELL.get_or_init(|| {
            Self::from_bytes(EMBEDDED_BYTES).unwrap_or_else(|e| panic!("embedded medulla profiles are unusable: {e}"))
        })
    }

    /// The grid the tables are tabulated on.
    pub fn grid(&self) -> &ProfileGrid {
        &self.grid
    }
    /// Azimuthal profiles, [σ, h, g, φ]: each histogram sums to 1.
    pub fn cn(&self) -> &Array4<f32> {
        &self.cn
    }
    /// Azimuthal profiles by signed exit impact parameter, [σ, h, g, φ · n_impact + b]: each cell
    /// sums to 1.
    pub fn cn_impact(&self) -> &Array4<f32> {
        &self.cn_impact
    }
    /// The joint of exit azimuth and signed impact parameter at (σ, g) position `sg` and offset
    /// grid index `h`, blended over its (σ, g) corners: bin probabilities, φ-major.
    pub fn blended_impact(&self, sg: &SigmaG, h: usize) -> Vec<f64> {
        let n = self.grid.n_phi * self.grid.n_impact;
        let table = flat(&self.cn_impact);
        let mut out = vec![0.0; n];
        for (s, ws) in sg.s.pairs() {
            for (g, wg) in sg.g.pairs() {
                let start = row_offset(&self.cn_impact, &[s, h, g]);
                out.iter_mut().zip(&table[start..start + n]).for_each(|(o, &v)| *o += ws * wg * v as f64);
            }
        }
        out
    }
    /// Longitudinal profiles of light leaving backward, [σ, g, θ_in, sin θ_out]: each sums to 1.
    pub fn cm_back(&self) -> &Array4<f32> {
        &self.cm_back
    }
    /// Longitudinal profiles of light leaving forward, as [`Self::cm_back`].
    pub fn cm_fwd(&self) -> &Array4<f32> {
        &self.cm_fwd
    }
    /// Mean path after the first scattering event (radii), [σ, h, g].
    pub fn path(&self) -> &Array3<f32> {
        &self.path
    }
    pub fn exit(&self) -> &Array4<f32> {
        &self.exit
    }
    pub fn absorption(&self) -> &Array4<f32> {
        &self.absorption
    }

    /// The share of a walk entering at offset |h| that survives a medulla absorption of `s` =
    /// σ_m,a κ per medulla radius: the table read linearly in its (σ, h, g) position and linearly in
    /// ln T between its s nodes (ln T is convex and falls at least as fast as the walks are long, so
    /// the last segment's slope continues it past `absorption_max`).
    pub fn transmission_in(&self, sg: &SigmaG, h_abs: f64, s: f64) -> f64 {
        if !(s > 0.0) {
            return 1.0;
        }
        let gr = &self.grid;
        let coord = s.ln_1p() / (1.0 + gr.absorption_max).ln() * (gr.n_absorption - 1) as f64;
        let j = (coord.floor() as usize).min(gr.n_absorption - 2);
        let (s0, s1) = (gr.absorption(j), gr.absorption(j + 1));
        let table = flat(&self.absorption);
        let (mut t0, mut t1) = (0.0, 0.0);
        for (i, w) in self.shg_corners(sg, h_abs) {
            let start = row_offset(&self.absorption, &i);
            t0 += w * table[start + j] as f64;
            t1 += w * table[start + j + 1] as f64;
        }
        if !(t0 > 0.0 && t1 > 0.0) {
            return 0.0;
        }
        let slope = (t1.ln() - t0.ln()) / (s1 - s0);
        (t0.ln() + slope * (s - s0)).exp().clamp(0.0, 1.0)
    }

    /// The exit-geometry distribution (bin probabilities, b-major, summing to 1) for optical radius
    /// `sigma`, anisotropy `g` and entry angle |θ| inside the fiber, blended multilinearly.
    pub fn exit_distribution(&self, sigma: f64, g: f64, theta_in: f64) -> Vec<f64> {
        let n = self.grid.n_exit * self.grid.n_exit;
        let table = flat(&self.exit);
        let mut out = vec![0.0; n];
        for (i, w) in self.sgt_corners(sigma, g, theta_in) {
            let start = row_offset(&self.exit, &i);
            out.iter_mut().zip(&table[start..start + n]).for_each(|(o, &v)| *o += w * v as f64);
        }
        out
    }

    fn sg_lerps(&self, sigma: f64, g: f64) -> (Lerp, Lerp) {
        let gr = &self.grid;
        (Lerp::at(gr.sigma_coord(sigma), gr.n_sigma), Lerp::at(g / gr.g_max * (gr.n_g - 1) as f64, gr.n_g))
    }

    /// The (σ, g) interpolation position, computed once per conditioning direction.
    pub fn slice(&self, sigma: f64, g: f64) -> SigmaG {
        let (s, g) = self.sg_lerps(sigma, g);
        SigmaG { s, g }
    }

    /// The 8 interpolation corners ([σ, h, g] indices, weight) of the tables indexed by the entry
    /// offset, in σ, h, g order.
    fn shg_corners(&self, sg: &SigmaG, h_abs: f64) -> [([usize; 3], f64); 8] {
        let gr = &self.grid;
        let lh = Lerp::at(h_abs * (gr.n_h - 1) as f64, gr.n_h);
        let mut out = [([0; 3], 0.0); 8];
        let mut k = 0;
        for (s, ws) in sg.s.pairs() {
            for (h, wh) in lh.pairs() {
                for (gg, wg) in sg.g.pairs() {
                    out[k] = ([s, h, gg], ws * wh * wg);
                    k += 1;
                }
            }
        }
        out
    }

    /// The 8 interpolation corners ([σ, g, θ] indices, weight) of the tables indexed by the entry
    /// angle |θ|, in σ, g, θ order.
    fn sgt_corners(&self, sigma: f64, g: f64, theta_in: f64) -> [([usize; 3], f64); 8] {
        let gr = &self.grid;
        let (ls, lg) = self.sg_lerps(sigma, g);
        let lt = Lerp::at(theta_in.abs() / gr.theta_max * (gr.n_theta_in - 1) as f64, gr.n_theta_in);
        let mut out = [([0; 3], 0.0); 8];
        let mut k = 0;
        for (s, ws) in ls.pairs() {
            for (gg, wg) in lg.pairs() {
                for (t, wt) in lt.pairs() {
                    out[k] = ([s, gg, t], ws * wg * wt);
                    k += 1;
                }
            }
        }
        out
    }

    /// Corners of the azimuthal profile for optical radius `sigma`, offset |h| and anisotropy `g`.
    pub fn azimuthal_corners(&self, sigma: f64, h_abs: f64, g: f64) -> AzimuthalCorners {
        self.azimuthal_corners_in(&self.slice(sigma, g), h_abs)
    }

    /// [`Self::azimuthal_corners`] at a precomputed (σ, g) position.
    pub fn azimuthal_corners_in(&self, sg: &SigmaG, h_abs: f64) -> AzimuthalCorners {
        let corners = self.shg_corners(sg, h_abs);
        AzimuthalCorners { cells: corners.map(|(i, _)| row_offset(&self.cn, &i)), weights: corners.map(|c| c.1) }
    }

    /// Mean path length after the first scattering event, in cylinder radii.
    pub fn mean_path(&self, sigma: f64, h_abs: f64, g: f64) -> f64 {
        self.mean_path_in(&self.slice(sigma, g), h_abs)
    }

    /// [`Self::mean_path`] at a precomputed (σ, g) position.
    pub fn mean_path_in(&self, sg: &SigmaG, h_abs: f64) -> f64 {
        self.shg_corners(sg, h_abs).iter().fold(0.0, |acc, &(i, w)| acc + w * self.path[i] as f64)
    }

    /// Density over φ (per radian) of the azimuthal profile; `phi` in the fiber convention,
    /// `mirrored` for negative offsets.
    ///
    /// The histogram is read as samples at the bin centres joined linearly (periodically), not
    /// as steps: the Monte Carlo histogram estimates a smooth density, and steps 3.75° apart would
    /// be the only features of the fur BCSDF that its tables cannot follow.
    pub fn azimuthal_pdf(&self, c: &AzimuthalCorners, phi: f64, mirrored: bool) -> f64 {
        let n = self.grid.n_phi;
        let (k0, k1, t) = Self::between_centres(n, phi, mirrored);
        let cn = flat(&self.cn);
        let mut p = 0.0;
        for k in 0..8 {
            let row = &cn[c.cells[k]..c.cells[k] + n];
            p += c.weights[k] * ((1.0 - t) * row[k0] as f64 + t * row[k1] as f64);
        }
        p * n as f64 / TAU
    }

    /// The density over φ (per radian) of a periodic profile given as bin probabilities at the
    /// azimuthal table's bin centres (the fur BCSDF's turned profiles, blended over their corners),
    /// read as [`Self::azimuthal_pdf`] reads the table.
    pub fn blended_azimuthal_pdf(&self, blended: &[f64], phi: f64, mirrored: bool) -> f64 {
        let n = blended.len();
        let (k0, k1, t) = Self::between_centres(n, phi, mirrored);
        ((1.0 - t) * blended[k0] + t * blended[k1]) * n as f64 / TAU
    }

    /// The two bin centres around φ (periodic) and the weight of the second.
    pub(crate) fn between_centres(n: usize, phi: f64, mirrored: bool) -> (usize, usize, f64) {
        let phi = if mirrored { -phi } else { phi };
        let x = (crate::math::wrap_angle(phi) + PI) / TAU * n as f64 - 0.5;
        let lo = x.floor();
        let k0 = (lo as i64).rem_euclid(n as i64) as usize;
        (k0, (k0 + 1) % n, x - lo)
    }

    /// Draws φ from the azimuthal profile: a corner by its weight, a segment between bin centres
    /// by its mass, then the exact inverse of the linear density within it.
    pub fn sample_azimuthal(&self, c: &AzimuthalCorners, u: f64, mirrored: bool) -> f64 {
        let n = self.grid.n_phi;
        let (k, u, _) = choose(&c.weights, u).unwrap_or((0, u, 1.0));
        let start = c.cells[k];
        let phi = sample_between_centres(&flat(&self.cn)[start..start + n], &flat(&self.cn_cdf)[start..start + n], u);
        if mirrored { -phi } else { phi }
    }

    /// Corners of the longitudinal profiles for entry angle `theta_in` (sign handled by mirroring).
    pub fn longitudinal_corners(&self, sigma: f64, g: f64, theta_in: f64) -> LongitudinalCorners {
        let corners = self.sgt_corners(sigma, g, theta_in);
        LongitudinalCorners {
            cells: corners.map(|(i, _)| row_offset(&self.cm_back, &i)),
            weights: corners.map(|c| c.1),
            mirrored: theta_in < 0.0,
        }
    }

    /// Corner `k`'s backward and forward profiles: bin probabilities over sin θ ∈ [−1, 1) as the
    /// walks left (not mirrored), n_theta_out each.
    fn longitudinal_rows(&self, c: &LongitudinalCorners, k: usize) -> (&[f32], &[f32]) {
        let (n, start) = (self.grid.n_theta_out, c.cells[k]);
        (&flat(&self.cm_back)[start..start + n], &flat(&self.cm_fwd)[start..start + n])
    }

    /// The backward and forward profiles blended over the lookup's corners: bin probabilities
    /// over sin θ ∈ [−1, 1) as the walks left (not mirrored).
    pub fn blended_longitudinal(&self, c: &LongitudinalCorners) -> (Vec<f64>, Vec<f64>) {
        let n = self.grid.n_theta_out;
        let (mut back, mut fwd) = (vec![0.0; n], vec![0.0; n]);
        for k in 0..8 {
            let w = c.weights[k];
            if w == 0.0 {
                continue;
            }
            let (b, f) = self.longitudinal_rows(c, k);
            for bin in 0..n {
                back[bin] += w * b[bin] as f64;
                fwd[bin] += w * f[bin] as f64;
            }
        }
        (back, fwd)
    }

    /// Density w.r.t. cos θ dθ (= d sin θ) of the blended longitudinal profile at `sin_t`, with
    /// weight `w_back` on the backward table.
    pub fn longitudinal_pdf(&self, c: &LongitudinalCorners, sin_t: f64, w_back: f64) -> f64 {
        let n = self.grid.n_theta_out;
        let s = if c.mirrored { -sin_t } else { sin_t };
        let bin = (((s + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
        let (back, fwd) = (flat(&self.cm_back), flat(&self.cm_fwd));
        let (mut b, mut f) = (0.0, 0.0);
        for k in 0..8 {
            b += c.weights[k] * back[c.cells[k] + bin] as f64;
            f += c.weights[k] * fwd[c.cells[k] + bin] as f64;
        }
        (w_back * b + (1.0 - w_back) * f) * n as f64 * 0.5
    }

    /// Draws sin θ from the blended longitudinal profile.
    pub fn sample_longitudinal(&self, c: &LongitudinalCorners, u: f64, w_back: f64) -> f64 {
        let n = self.grid.n_theta_out;
        let (table, u) = match choose(&[w_back, 1.0 - w_back], u) {
            Some((0, u, _)) => (&self.cm_back_cdf, u),
            Some((_, u, _)) => (&self.cm_fwd_cdf, u),
            None => (&self.cm_fwd_cdf, u),
        };
        let (k, u, _) = choose(&c.weights, u).unwrap_or((0, u, 1.0));
        let start = c.cells[k];
        let (bin, rem) = invert_cdf(&flat(table)[start..start + n], u);
        let s = crate::sampling::off_the_poles(-1.0 + (bin as f64 + rem) * 2.0 / n as f64);
        if c.mirrored { -s } else { s }
    }
}
