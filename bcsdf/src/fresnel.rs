//! Cuticle reflectance: dielectric Fresnel and the layered-cuticle model of Yan et al. 2017.

use crate::math::safe_sqrt;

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
