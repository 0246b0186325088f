//! How far the tabulated model is from its quadrature form: the measurement behind the tables'
//! resolution (docs/single-fiber-model.md, "Tabulation"), shared by the test that bounds it and
//! the example that prints the table.

use super::{FurBcsdf, LOBE_COUNT};
use crate::Vec3;
use crate::math::{PI, TAU, safe_sqrt};
use crate::sampling::Rng;

/// The relative difference allowed between two evaluations by the same code of the same inputs
/// (rounding noise only).
pub const SAME_CODE_TOLERANCE: f64 = 1e-12;

/// The relative difference allowed between a sample's own pdf (or value, or weight) and a fresh
/// evaluation at its direction, for a fiber of longitudinal roughness `beta_m`. The fresh one
/// re-derives θ_i and φ from the unit vector `wi`, a few ulps (8 ε) off the drawn angles, and a
/// longitudinal lobe of width β has a relative sensitivity |∂ ln M / ∂θ| of up to π / β² (a
/// Gaussian's log-derivative over the whole range of θ); the narrowest lobe is R's toward φ = ±π,
/// β_m / 4. At the smallest roughness this is 2.3·10⁻¹⁰, above [`SAME_CODE_TOLERANCE`]: the stress
/// search found 1.8·10⁻¹² there (`stress --only FurBcsdf --count 200000 --cases-per-material
/// 10000`, β_m = 0.02), and so did `bcsdf/tests/properties.rs` once R's cone offsets were read
/// between φ points (2026-12-24).
pub fn resample_tolerance(beta_m: f64) -> f64 {
    let width = 0.25 * beta_m.max(crate::params::MIN_ROUGHNESS);
    SAME_CODE_TOLERANCE + 8.0 * f64::EPSILON * PI / (width * width)
}

/// Per-lobe relative L2 error of the tabulated eval against the quadrature's, over the sphere of
/// incident directions and `n_wo` conditioning directions stratified in sin θ_o over
/// |θ_o| ≤ `theta_o_max` (solid-angle weighted on both: every sample has the same measure).
/// `n_theta × 2 n_theta` jittered cells cover the incident sphere. A lobe the material does not
/// have reports 0.
pub fn tabulation_error(f: &FurBcsdf, n_wo: usize, n_theta: usize, theta_o_max: f64, seed: u64) -> [f64; LOBE_COUNT] {
    let sin_max = theta_o_max.clamp(0.0, 0.5 * PI).sin();
    let mut rng = Rng::new(seed);
    let mut diff = [0.0; LOBE_COUNT];
    let mut norm = [0.0; LOBE_COUNT];
    let n_phi = 2 * n_theta;
    let dir = |s: f64, phi: f64| {
        let c = safe_sqrt(1.0 - s * s);
        Vec3::new(s, c * phi.cos(), c * phi.sin())
    };
    for i in 0..n_wo {
        let wo = dir(sin_max * (-1.0 + (i as f64 + rng.uniform()) * 2.0 / n_wo as f64), TAU * rng.uniform());
        let (table, exact) = (f.prepare(wo), f.quadrature().prepare(wo));
        for a in 0..n_theta {
            for b in 0..n_phi {
                let s = -1.0 + (a as f64 + rng.uniform()) * 2.0 / n_theta as f64;
                let wi = dir(s, -PI + (b as f64 + rng.uniform()) * TAU / n_phi as f64);
                let (t, e) = (table.lobes(wi).value, exact.lobes(wi).value);
                for j in 0..LOBE_COUNT {
                    for c in 0..3 {
                        diff[j] += (t[j].0[c] - e[j].0[c]).powi(2);
                        norm[j] += e[j].0[c].powi(2);
                    }
                }
            }
        }
    }
    std::array::from_fn(|j| if norm[j] > 0.0 { (diff[j] / norm[j]).sqrt() } else { 0.0 })
}
