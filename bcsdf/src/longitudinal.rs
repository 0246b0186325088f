//! Longitudinal lobe shapes M(θ): the latitude marginal of a von Mises–Fisher distribution on the
//! sphere (d'Eon et al. 2011), centred at latitude θ_c with variance-like width v = β².
//!
//! Normalised so that `∫ M(θ) cos θ dθ = 1` over [−π/2, π/2] for every centre, which is what makes
//! each lobe's energy equal to its attenuation; sampled exactly by drawing the vMF point.

use crate::math::{TAU, safe_sqrt};

/// I0(x) for x ≥ 0 split as `factor · e^exponent`, relative error of I0 below 2e-7 (Abramowitz &
/// Stegun 9.8.1–9.8.2). Polynomials instead of the power series keep the cost flat in x, and the
/// split lets a lobe fold the exponential into its own: this runs for every lobe of every
/// evaluation.
fn bessel_i0_parts(x: f64) -> (f64, f64) {
    let x = x.abs();
    if x <= 3.75 {
        let t = (x / 3.75) * (x / 3.75);
        (0.0, 1.0 + t * (3.515_622_9 + t * (3.089_942_4 + t * (1.206_749_2 + t * (0.265_973_2 + t * (0.036_076_8 + t * 0.004_581_3))))))
    } else {
        let t = 3.75 / x;
        let p = 0.398_942_28
            + t * (0.013_285_92
                + t * (0.002_253_19
                    + t * (-0.001_575_65
                        + t * (0.009_162_81 + t * (-0.020_577_06 + t * (0.026_355_37 + t * (-0.016_476_33 + t * 0.003_923_77)))))));
        (x, p / x.sqrt())
    }
}

/// `ln I0(x)` for x ≥ 0 (see [`bessel_i0_parts`] for the accuracy).
pub fn ln_bessel_i0(x: f64) -> f64 {
    let (exponent, factor) = bessel_i0_parts(x);
    exponent + factor.ln()
}

/// The longitudinal width (rad) the fur BCSDF gives an unscattered lobe of a fiber of roughness
/// `beta_m` at relative azimuth `phi` (`docs/single-fiber-model.md`, "Lobe shapes"): TT β_m,
/// TRT 1.5 β_m, the residual 2 β_m, and R max(√2 β_m |cos(φ/2)|, β_m/4), which narrows toward
/// the forward direction; None for the scattered lobes, whose shape is tabulated. The one
/// definition the model and the physical-fiber comparison's blur share.
pub fn fur_lobe_width(lobe: crate::Lobe, beta_m: f64, phi: f64) -> Option<f64> {
    use crate::Lobe;
    Some(match lobe {
        Lobe::R => r_lobe_width(beta_m, (0.5 * phi).cos()),
        Lobe::TT => beta_m,
        Lobe::TRT => 1.5 * beta_m,
        Lobe::Residual => 2.0 * beta_m,
        Lobe::TTs | Lobe::TRTs => return None,
    })
}

/// The R lobe's width of [`fur_lobe_width`] from cos(φ/2), for callers that have it already.
pub fn r_lobe_width(beta_m: f64, cos_half_phi: f64) -> f64 {
    (std::f64::consts::SQRT_2 * beta_m * cos_half_phi.abs()).max(0.25 * beta_m)
}

/// The sine of the R lobe's cone centre at relative azimuth φ for light from the latitude with
/// sine and cosine (`sin_o`, `cos_o`) on scales tilted by α, given as (sin α, cos α), and cos(φ/2)
/// (`docs/model.md` §1.3): −(sin θ_o − 2 sin α (cos(φ/2) cos α cos θ_o + sin α sin θ_o)).
pub fn r_cone_sin(sin_o: f64, cos_o: f64, (sin_a, cos_a): (f64, f64), cos_half_phi: f64) -> f64 {
    -(sin_o - 2.0 * sin_a * (cos_half_phi * cos_a * cos_o + sin_a * sin_o))
}

/// A lobe width prepared once: the inverse of the variance-like v = β² (evaluation multiplies by
/// it, twice per call) and the normalisation with its exponential factored out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LobeWidth {
    inv_v: f64,
    scale: f64,
}

impl LobeWidth {
    /// Width for a standard-deviation-like `beta` (rad).
    pub fn new(beta: f64) -> Self {
        let v = (beta * beta).max(1e-8);
        let inv_v = 1.0 / v;
        // The normalisation 1 / (2v sinh(1/v)) is e^{−1/v} · scale with scale = (1/v) / (1 − e^{−2/v}):
        // the e^{−1/v} joins the density's own exponent (which never exceeds 1/v, so nothing
        // overflows), and scale is finite for every v. Once 2/v > 36, e^{−2/v} is below the
        // rounding of 1 and scale is 1/v, with no transcendental call; below that one `exp`
        // (this runs for every lobe of every aggregated frame and for the fiber's R lobe at every
        // evaluation; libm's `exp_m1` costs several `exp`s here).
        let y = 2.0 * inv_v;
        let scale = if y > 36.0 { inv_v } else { inv_v / one_minus_exp_neg(y) };
        Self { inv_v, scale }
    }
}

/// 1 − e^{−y} for y > 0 with a relative error near rounding: `1 - exp(-y)` loses log10(1/y)
/// digits to cancellation (at most 7·10⁻¹⁵ relative from y = 1/64 up), so below y = 1/64 it is a
/// Taylor series to y⁷ (its first left-out term, y⁸/8!, is below 10⁻¹⁷ of the sum there).
fn one_minus_exp_neg(y: f64) -> f64 {
    if y < 1.0 / 64.0 {
        y * (1.0 - y / 2.0 * (1.0 - y / 3.0 * (1.0 - y / 4.0 * (1.0 - y / 5.0 * (1.0 - y / 6.0 * (1.0 - y / 7.0))))))
    } else {
        1.0 - (-y).exp()
    }
}

/// `LobeWidth::new(1.0).scale`, 1 / (1 − e^{−2}), for [`Longitudinal::FLAT`].
const FLAT_SCALE: f64 = 1.156_517_642_749_665_7;

/// A longitudinal lobe: centre (as sine and cosine) and width.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Longitudinal {
    sin_c: f64,
    cos_c: f64,
    inv_v: f64,
    scale: f64,
}

impl Longitudinal {
    /// The lobe centred on the normal plane with β = 1 (`new(0.0, 1.0)`, as a constant): what a
    /// lobe without energy holds, never evaluated nor sampled.
    pub const FLAT: Longitudinal = Longitudinal { sin_c: 0.0, cos_c: 1.0, inv_v: 1.0, scale: FLAT_SCALE };

    /// A lobe centred at the latitude with sine `sin_c` (cos ≥ 0 implied), standard-deviation-like
    /// width `beta` (rad).
    pub fn new(sin_c: f64, beta: f64) -> Self {
        Self::with_width(sin_c, LobeWidth::new(beta))
    }

    /// A lobe centred at the latitude with sine `sin_c`, of a width prepared beforehand.
    pub fn with_width(sin_c: f64, width: LobeWidth) -> Self {
        let sin_c = sin_c.clamp(-1.0, 1.0);
        Self { sin_c, cos_c: safe_sqrt(1.0 - sin_c * sin_c), inv_v: width.inv_v, scale: width.scale }
    }

    /// Density (w.r.t. cos θ dθ) at latitude θ given as sine and cosine.
    pub fn eval(&self, sin_t: f64, cos_t: f64) -> f64 {
        let a = cos_t * self.cos_c * self.inv_v;
        let b = sin_t * self.sin_c * self.inv_v;
        let (exponent, factor) = bessel_i0_parts(a);
        (b + exponent - self.inv_v).exp() * (factor * self.scale)
    }

    /// Draws sin θ from two uniforms.
    pub fn sample(&self, u1: f64, u2: f64) -> f64 {
        let u1 = u1.max(1e-300);
        let cos_big = (1.0 + (u1 + (1.0 - u1) * (-2.0 * self.inv_v).exp()).ln() / self.inv_v).clamp(-1.0, 1.0);
        let sin_big = safe_sqrt(1.0 - cos_big * cos_big);
        crate::sampling::off_the_poles(cos_big * self.sin_c + sin_big * (TAU * u2).cos() * self.cos_c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{FRAC_PI_2, safe_sqrt};

    fn integrate(m: &Longitudinal) -> f64 {
        let n = 20_000;
        (0..n)
            .map(|i| {
                let t = -FRAC_PI_2 + (i as f64 + 0.5) * std::f64::consts::PI / n as f64;
                m.eval(t.sin(), t.cos()) * t.cos() * std::f64::consts::PI / n as f64
            })
            .sum()
    }

    #[test]
    fn bessel_matches_reference_values() {
        // I0(1) = 1.2660658777520082, I0(10) = 2815.716628466254, I0(30) = 781672297823.9775
        assert!((ln_bessel_i0(1.0) - 1.266_065_877_752_008_2f64.ln()).abs() < 3e-7);
        assert!((ln_bessel_i0(10.0) - 2815.716_628_466_254f64.ln()).abs() < 3e-7);
        assert!((ln_bessel_i0(30.0) - 781_672_297_823.977_5f64.ln()).abs() < 3e-7);
        assert!(ln_bessel_i0(0.0).abs() < 1e-15 && (ln_bessel_i0(1e4) - (1e4 - 0.5 * (std::f64::consts::TAU * 1e4).ln() + (1.0 + 1.0 / 8e4f64).ln())).abs() < 1e-6);
        let (lo, hi) = (ln_bessel_i0(3.75), ln_bessel_i0(3.750_001));
        assert!((hi - lo).abs() < 1e-6, "continuity across the branch: {}", hi - lo);
    }

    #[test]
    fn the_flat_constant_is_the_lobe_it_names() {
        let m = Longitudinal::new(0.0, 1.0);
        let f = Longitudinal::FLAT;
        assert_eq!((m.sin_c, m.cos_c, m.inv_v), (f.sin_c, f.cos_c, f.inv_v));
        assert!((m.scale - f.scale).abs() <= 2.0 * f64::EPSILON, "{} vs {}", m.scale, f.scale);
    }

    #[test]
    fn the_normalisation_is_continuous_where_its_tail_is_dropped() {
        // 2/v = 36 is where e^{−2/v} is left out of the scale: both sides agree to rounding.
        let beta = (2.0f64 / 36.0).sqrt();
        let (lo, hi) = (LobeWidth::new(beta * (1.0 - 1e-12)), LobeWidth::new(beta * (1.0 + 1e-12)));
        assert!((lo.scale / hi.scale - 1.0).abs() < 1e-9, "{} vs {}", lo.scale, hi.scale);
    }

    #[test]
    fn one_minus_exp_neg_is_accurate_on_both_sides_of_its_series() {
        // Against the library's exp_m1 (correctly rounded to within an ulp or so): the series to
        // rounding, the subtraction within its cancellation.
        for k in 0..=4000 {
            let y = 10f64.powf(-12.0 + 14.0 * k as f64 / 4000.0);
            let (a, b) = (one_minus_exp_neg(y), -(-y).exp_m1());
            let tol = if y < 1.0 / 64.0 { 1e-15 } else { 1e-14 };
            assert!((a / b - 1.0).abs() < tol, "y {y}: {a} vs {b}");
        }
        let y = 1.0 / 64.0;
        assert!((one_minus_exp_neg(y * (1.0 - 1e-15)) / one_minus_exp_neg(y) - 1.0).abs() < 1e-14);
    }

    #[test]
    fn normalised_for_all_centres_and_widths() {
        for beta in [0.02, 0.05, 0.2, 0.9, 1.5] {
            for sc in [-1.0, -0.7, 0.0, 0.3, 0.999, 1.0] {
                let m = Longitudinal::new(sc, beta);
                let i = integrate(&m);
                assert!((i - 1.0).abs() < 2e-3, "beta {beta} centre {sc}: {i}");
            }
        }
    }

    #[test]
    fn samples_follow_the_density() {
        let m = Longitudinal::new(0.4, 0.3);
        let bins = 40;
        let mut hist = vec![0.0; bins];
        let n = 200_000;
        let mut rng = crate::sampling::Rng::new(3);
        for _ in 0..n {
            let s = m.sample(rng.uniform(), rng.uniform());
            let b = (((s + 1.0) * 0.5 * bins as f64) as usize).min(bins - 1);
            hist[b] += 1.0 / n as f64;
        }
        for (b, &h) in hist.iter().enumerate() {
            // Expected probability: ∫ M d(sin θ) over the bin.
            let (s0, s1) = (b as f64 / bins as f64 * 2.0 - 1.0, (b + 1) as f64 / bins as f64 * 2.0 - 1.0);
            let k = 50;
            let p: f64 = (0..k)
                .map(|j| {
                    let s = s0 + (j as f64 + 0.5) * (s1 - s0) / k as f64;
                    m.eval(s, safe_sqrt(1.0 - s * s)) * (s1 - s0) / k as f64
                })
                .sum();
            let sd = (p / n as f64).sqrt();
            assert!((h - p).abs() < 5.0 * sd + 1e-4, "bin {b}: {h} vs {p}");
        }
    }

    #[test]
    fn samples_stay_off_the_poles() {
        // A narrow lobe at a pole, with the uniforms at their edges: sin θ never rounds to ±1
        // (a direction along the axis loses its azimuth).
        for sin_c in [1.0, -1.0, 1.0 - 1e-15] {
            let m = Longitudinal::new(sin_c, crate::params::MIN_ROUGHNESS);
            for u1 in [0.0, 1e-300, 0.5, crate::sampling::ONE_MINUS_EPSILON] {
                for u2 in [0.0, 0.25, 0.5] {
                    let s = m.sample(u1, u2);
                    assert!(s.abs() < 1.0 && s.is_finite(), "sin_c {sin_c}, u {u1} {u2}: {s}");
                }
            }
        }
    }
}