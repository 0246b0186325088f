//! Cuticle reflectance: dielectric Fresnel and the layered-cuticle model of Yan et al. 2017, and
//! Snell's law in 3D, shared by the model's facet paths and the physical fiber simulator.

use crate::Vec3;
use crate::math::safe_sqrt;

/// Refracts unit `d` through a surface of unit normal `n` facing the incident side (d·n < 0), index
/// ratio `ratio` = n_incident / n_transmitted; None beyond the critical angle.
pub fn refract(d: Vec3, n: Vec3, ratio: f64) -> Option<Vec3> {
    let cos_i = -d.dot(n);
    let sin2_t = ratio * ratio * (1.0 - cos_i * cos_i).max(0.0);
    (sin2_t < 1.0).then(|| (d * ratio + n * (ratio * cos_i - safe_sqrt(1.0 - sin2_t))).normalized())
}

/// The cosine outside a medium of relative index `eta` of light meeting its boundary from inside
/// at `cos_in` to the normal (Snell's law); 0 beyond the critical angle, where every reflectance
/// here is exactly 1.
pub fn cos_outside(cos_in: f64, eta: f64) -> f64 {
    let sin2_out = eta * eta * (1.0 - cos_in * cos_in);
    if sin2_out >= 1.0 { 0.0 } else { safe_sqrt(1.0 - sin2_out) }
}

/// The projected (Bravais) index of a cylinder of index `eta` for light at sin θ = `sin_o`, cos θ =
/// `cos_o` to its normal plane outside: η′ = √(η² − sin²θ) / cos θ, the index Snell's law takes in
/// the normal plane. cos θ is bounded away from zero only to keep the division finite (θ = ±π/2
/// gives η′ → ∞, so h′ = h / η′ → 0, the right limit).
pub fn projected_index(eta: f64, sin_o: f64, cos_o: f64) -> f64 {
    safe_sqrt(eta * eta - sin_o * sin_o) / cos_o.max(1e-12)
}

/// Unpolarised dielectric Fresnel reflectance split into its (s, p) parts for light arriving at
/// `cos_i` ∈ [0, 1] from outside a medium of relative index `eta` > 1.
pub fn fresnel_sp(cos_i: f64, eta: f64) -> (f64, f64) {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let sin_t2 = (1.0 - cos_i * cos_i) / (eta * eta);
    let cos_t = safe_sqrt(1.0 - sin_t2);
    let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    (rs * rs, rp * rp)
}

/// Reflectance of a cuticle of `layers` (continuous) scale layers.
///
/// One layer is a thin slab with two interfaces: summing its inter-reflections gives
/// `R + (1−R)²R/(1−R²) = 2R/(1+R)` per polarisation; `l` layers combine as
/// `f = l·φ1 / (1 + (l−1)·φ1)` (docs/model.md §1.2).
pub fn cuticle_reflectance(cos_i: f64, eta: f64, layers: f64) -> f64 {
    let (rs, rp) = fresnel_sp(cos_i, eta);
    let slab = |r: f64| 2.0 * r / (1.0 + r);
    let phi1 = 0.5 * (slab(rs) + slab(rp));
    let f = layers * phi1 / (1.0 + (layers - 1.0) * phi1);
    f.clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_incidence_matches_closed_form() {
        let (rs, rp) = fresnel_sp(1.0, 1.5);
        let r0 = ((1.5f64 - 1.0) / 2.5).powi(2);
        assert!((rs - r0).abs() < 1e-15 && (rp - r0).abs() < 1e-15);
        // One layer: the slab 2R/(1+R).
        assert!((cuticle_reflectance(1.0, 1.5, 1.0) - 2.0 * r0 / (1.0 + r0)).abs() < 1e-15);
    }

    #[test]
    fn grazing_reflects_everything_and_layers_are_monotone() {
        assert_eq!(cuticle_reflectance(0.0, 1.55, 0.68), 1.0);
        let mut last = 0.0;
        for l in [0.01, 0.5, 1.0, 2.0, 5.0, 20.0] {
            let f = cuticle_reflectance(0.7, 1.55, l);
            assert!(f > last && f < 1.0, "l = {l}: {f}");
            last = f;
        }
    }
}
