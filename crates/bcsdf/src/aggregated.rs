//! Parameters of the aggregated-fiber BCSDF (MODEL.md §3, Zhu et al. 2022 §4.1).
//!
//! The BCSDF itself lands with the simulator issue; this module fixes the data layout that the
//! simulator's fitter, the trainer and the inference kernel share.

use crate::params::{FiberParams, FIBER_PARAM_COUNT, PARAM_SPECS};

/// Network inputs: the ten fiber parameters, then ρ, N, θ_i.
pub const INPUT_COUNT: usize = FIBER_PARAM_COUNT + 3;
/// Network outputs: u, θ_t, θ_m, θ_b, β_t, β_m', β_b, A_t, A_m, A_b, y0..y4.
pub const OUTPUT_COUNT: usize = 15;

/// Input names in network order.
pub const INPUT_NAMES: [&str; INPUT_COUNT] = [
    PARAM_SPECS[0].name,
    PARAM_SPECS[1].name,
    PARAM_SPECS[2].name,
    PARAM_SPECS[3].name,
    PARAM_SPECS[4].name,
    PARAM_SPECS[5].name,
    PARAM_SPECS[6].name,
    PARAM_SPECS[7].name,
    PARAM_SPECS[8].name,
    PARAM_SPECS[9].name,
    "rho",
    "n_fibers",
    "theta_i",
];

/// Output names in network order.
pub const OUTPUT_NAMES: [&str; OUTPUT_COUNT] = [
    "u", "theta_t", "theta_m", "theta_b", "beta_t", "beta_m_ext", "beta_b", "a_t", "a_m", "a_b", "y0", "y1",
    "y2", "y3", "y4",
];

/// Bundle-statistics domain of the network inputs beyond the fiber parameters.
pub const RHO_DOMAIN: (f64, f64) = (0.05, 0.6);
/// Number of fibers per aggregate; the network sees it on a log scale.
pub const N_DOMAIN: (f64, f64) = (1.0, 1000.0);
/// Incident longitudinal angle.
pub const THETA_I_DOMAIN: (f64, f64) = (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);

/// The 15 numbers that extend the single-fiber model to an aggregate, in network order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AggregatedOutputs {
    /// Scale of the inherited single-fiber lobes, in (0, 1).
    pub u: f64,
    /// Centres of the top, middle and bottom longitudinal lobes (rad).
    pub theta_t: f64,
    pub theta_m: f64,
    pub theta_b: f64,
    /// Their widths (rad, stdev.).
    pub beta_t: f64,
    pub beta_m: f64,
    pub beta_b: f64,
    /// Their energies.
    pub a_t: f64,
    pub a_m: f64,
    pub a_b: f64,
    /// Azimuthal spline control values at φ = −π, −3π/4, −π/2, −π/4, 0 (mirrored to (0, π)).
    pub y: [f64; 5],
}

impl AggregatedOutputs {
    pub fn to_array(&self) -> [f64; OUTPUT_COUNT] {
        let y = self.y;
        [
            self.u, self.theta_t, self.theta_m, self.theta_b, self.beta_t, self.beta_m, self.beta_b, self.a_t,
            self.a_m, self.a_b, y[0], y[1], y[2], y[3], y[4],
        ]
    }
    pub fn from_array(a: [f64; OUTPUT_COUNT]) -> Self {
        Self {
            u: a[0],
            theta_t: a[1],
            theta_m: a[2],
            theta_b: a[3],
            beta_t: a[4],
            beta_m: a[5],
            beta_b: a[6],
            a_t: a[7],
            a_m: a[8],
            a_b: a[9],
            y: [a[10], a[11], a[12], a[13], a[14]],
        }
    }
}

/// Everything the aggregated BCSDF needs: the member fibers, the bundle statistics, the fitted or
/// predicted outputs (one set per colour channel, since σ_c,a differs per channel) and the direct
/// transmission A_d.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AggregatedParams {
    pub fiber: FiberParams,
    /// Density ρ = N r² / R².
    pub rho: f64,
    /// Number of fibers N.
    pub n_fibers: f64,
    pub outputs: [AggregatedOutputs; 3],
    pub a_d: f64,
}
