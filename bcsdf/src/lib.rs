//! # bcsdf — fur scattering models
//!
//! The bottom of the pipeline: everything that scatters light in this project goes through here.
//!
//! - [`FurBcsdf`]: the single-fiber far-field fur BCSDF of Yan et al. 2017 (lobes R, TT, TRT, TT^s,
//!   TRT^s, plus a residual lobe for the higher orders so a lossless fiber conserves energy exactly),
//!   with exact importance sampling.
//! - [`MedullaProfiles`]: the Monte Carlo medulla tables the scattered lobes read, computed by
//!   `simulator medulla` and embedded in this crate.
//! - [`FiberParams`]: the ten fiber parameters, their valid ranges and training domain, presets.
//! - [`aggregated`]: the aggregated-fiber BCSDF; [`aggregated::domain`]: the network's input domain
//!   and scales; [`shard`]: the dataset shard format; [`synthetic`]: the smooth synthetic dataset.
//! - [`sampling`]: our random number generator (also a `rand_core` RNG) and sampling helpers;
//!   [`io`]: atomic file writes.
//!
//! Conventions (`docs/conventions.md`): directions are unit vectors in the fiber's frame, tangent
//! +x (`sin θ = w.x`, `φ = atan2(w.z, w.y)`), both pointing away from the fiber. [`Bcsdf::eval`]
//! returns `S(wi, wo) · cos θ_i` (finite at θ_i = ±π/2), so the directional albedo of `wo` is
//! `∫ eval dω_i` and [`Bcsdf::pdf`] is a density over solid angle. The direction a call conditions
//! on (`wo`) is the one whose attenuation is used: the renderer passes the camera side, the bundle
//! simulator the light side.

pub mod math;
pub mod params;
pub mod sampling;
pub mod spline;
pub mod aggregated;
pub mod io;
pub mod fit_table;
pub mod shard;
pub mod synthetic;
pub mod azimuthal;
pub mod fresnel;
pub mod fur;
pub mod longitudinal;
pub mod medulla;

pub use fur::{FurBcsdf, FurFrame, GuidedLight, LobeBreakdown};
pub use medulla::MedullaProfiles;

pub use math::{Rgb, Vec3};
pub use aggregated::{AggregatedBcsdf, AggregatedFrame, AggregatedModel, AggregatedOutputs, AggregatedParams};
pub use params::{FiberParams, ParamError, ParamSpec, PARAM_SPECS};

/// The scattering lobes of the single-fiber model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Lobe {
    R,
    TT,
    TRT,
    TTs,
    TRTs,
    /// Orders beyond TRT (unscattered and scattered), lumped so the lossless total is exactly 1.
    Residual,
}

impl Lobe {
    pub const ALL: [Lobe; 6] = [Lobe::R, Lobe::TT, Lobe::TRT, Lobe::TTs, Lobe::TRTs, Lobe::Residual];
    pub fn name(self) -> &'static str {
        match self {
            Lobe::R => "R",
            Lobe::TT => "TT",
            Lobe::TRT => "TRT",
            Lobe::TTs => "TTs",
            Lobe::TRTs => "TRTs",
            Lobe::Residual => "residual",
        }
    }
}

/// A direction drawn by [`Bcsdf::sample`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BcsdfSample {
    /// The sampled direction (unit, local frame).
    pub wi: Vec3,
    /// `eval(wi, wo)`, i.e. `S · cos θ_i`.
    pub value: Rgb,
    /// Solid-angle density of `wi`; equal to `pdf(wi, wo)`.
    pub pdf: f64,
    /// The lobe the sample was drawn from.
    pub lobe: Lobe,
}

impl BcsdfSample {
    /// Monte Carlo weight `value / pdf`.
    pub fn weight(&self) -> Rgb {
        self.value / self.pdf
    }
}

/// What every fiber scattering model offers the simulator and the renderer.
pub trait Bcsdf: Send + Sync {
    /// `S(wi, wo) · cos θ_i` (see the crate docs), per RGB channel; finite and non-negative.
    fn eval(&self, wi: Vec3, wo: Vec3) -> Rgb;
    /// Solid-angle density with which [`Self::sample`] draws `wi` given `wo`.
    fn pdf(&self, wi: Vec3, wo: Vec3) -> f64;
    /// Draws `wi` given `wo` from four uniform numbers in [0, 1). `None` when nothing scatters.
    fn sample(&self, wo: Vec3, u: [f64; 4]) -> Option<BcsdfSample>;
    /// Directional albedo `∫ eval(wi, wo) dω_i` (exact, from the lobe energies).
    fn albedo(&self, wo: Vec3) -> Rgb;
}
