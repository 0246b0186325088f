//! The aggregated model's azimuthal shape: a non-negative, symmetric, normalised cubic spline.
//!
//! Control values y0..y4 sit at |φ| = π, 3π/4, π/2, π/4, 0 (docs/model.md §3.2), mirrored to negative φ.
//! We interpolate with a monotone piecewise-cubic Hermite (Fritsch–Carlson) spline with zero slope
//! at φ = 0 and φ = π (the symmetric, periodic extension is then C¹). Each segment stays between
//! its end values, so non-negative control values give a non-negative curve, which a plain cubic
//! spline does not guarantee. The curve is divided by its integral over (−π, π] so the lobe energy
//! sits in A_x alone. Sampling inverts the exact piecewise-quartic CDF.

use crate::math::PI;

const SEGMENTS: usize = 4;
const STEP: f64 = PI / SEGMENTS as f64;

/// A normalised azimuthal spline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AzimuthalSpline {
    /// Values at |φ| = 0, π/4, π/2, 3π/4, π (already divided by the integral).
    y: [f64; SEGMENTS + 1],
    /// Slopes (per radian) at the same knots.
    m: [f64; SEGMENTS + 1],
    /// Integral of each segment over |φ| (sums to 1/2).
    seg: [f64; SEGMENTS],
}

fn hermite(y0: f64, y1: f64, m0: f64, m1: f64, h: f64, t: f64) -> f64 {
    let t2 = t * t;
    let t3 = t2 * t;
    (2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + t) * h * m0 + (-2.0 * t3 + 3.0 * t2) * y1 + (t3 - t2) * h * m1
}

/// ∫_0^t of the Hermite segment (in units of its length h).
fn hermite_integral(y0: f64, y1: f64, m0: f64, m1: f64, h: f64, t: f64) -> f64 {
    let t2 = t * t;
    let t3 = t2 * t;
    let t4 = t3 * t;
    h * ((0.5 * t4 - t3 + t) * y0
        + (0.25 * t4 - 2.0 / 3.0 * t3 + 0.5 * t2) * h * m0
        + (-0.5 * t4 + t3) * y1
        + (0.25 * t4 - t3 / 3.0) * h * m1)
}

impl AzimuthalSpline {
    /// The uniform density 1/(2π) (`new([1.0; 5])`, as a constant).
    pub const UNIFORM: AzimuthalSpline =
        AzimuthalSpline { y: [0.5 / PI; SEGMENTS + 1], m: [0.0; SEGMENTS + 1], seg: [0.5 / SEGMENTS as f64; SEGMENTS] };

    /// From the control values in network order y0 (φ = ±π) … y4 (φ = 0). Values must be finite
    /// and non-negative with a positive sum (the aggregated model repairs them before this).
    pub fn new(y_net: [f64; 5]) -> Self {
        // Knots in increasing |φ|: y4 at 0 … y0 at π.
        // The curve is normalised, so scale the control values to a peak of 1 first: differences
        // and integrals of values near f64::MAX overflowed to inf/NaN (and `sample` panicked).
        let peak = y_net.iter().copied().fold(0.0, f64::max);
        // (A division: 1/peak overflows for subnormal peaks.)
        let peak = if peak > 0.0 && peak.is_finite() { peak } else { 1.0 };
        let raw = [y_net[4], y_net[3], y_net[2], y_net[1], y_net[0]].map(|v| v / peak);
        let d: [f64; SEGMENTS] = std::array::from_fn(|i| (raw[i + 1] - raw[i]) * (1.0 / STEP));
        let mut m = [0.0; SEGMENTS + 1];
        for i in 1..SEGMENTS {
            // Harmonic mean of neighbouring secants, zero at local extrema (Fritsch–Carlson);
            // 2ab/(a + b) is 2/(1/a + 1/b) with one division (a, b of one sign: no cancellation,
            // and |a|, |b| ≤ 4/π after the scaling to a peak of 1, so no overflow).
            if d[i - 1] * d[i] > 0.0 {
                m[i] = 2.0 * d[i - 1] * d[i] / (d[i - 1] + d[i]);
            }
        }
        let seg: [f64; SEGMENTS] = std::array::from_fn(|i| hermite_integral(raw[i], raw[i + 1], m[i], m[i + 1], STEP, 1.0));
        let half: f64 = seg.iter().sum();
        let scale = if half > 0.0 { 0.5 / half } else { 0.0 };
        Self { y: raw.map(|v| v * scale), m: m.map(|v| v * scale), seg: seg.map(|v| v * scale) }
    }

    /// Density over φ ∈ (−π, π] (integrates to 1).
    pub fn eval(&self, phi: f64) -> f64 {
        let a = crate::math::wrap_angle(phi).abs();
        let i = ((a / STEP) as usize).min(SEGMENTS - 1);
        let t = (a - i as f64 * STEP) / STEP;
        hermite(self.y[i], self.y[i + 1], self.m[i], self.m[i + 1], STEP, t).max(0.0)
    }

    /// Draws φ: `u` picks the sign and the segment, the remainder inverts that segment's CDF.
    pub fn sample(&self, u: f64) -> f64 {
        // The half's own uniform is kept off its tails, so the mass sought is never 0 (nor the
        // whole half): u = 0 picked a first segment of subnormal mass (control values 0 and
        // 3e-313 after scaling to a 1e308 peak), and u = 1/2, the fold, landed 8e-7 from φ = 0
        // where the density had underflowed to 0 (`stress`: 26, then 11, of 10⁸ AggregatedBcsdf
        // cases drew a direction of pdf 0).
        let (sign, u) = if u < 0.5 { (-1.0, 2.0 * u) } else { (1.0, 2.0 * u - 1.0) };
        let u = crate::sampling::off_the_tails(u);
        let target = u * 0.5;
        let mut acc = 0.0;
        let mut i = SEGMENTS - 1;
        for (k, &s) in self.seg.iter().enumerate() {
            if target < acc + s || k == SEGMENTS - 1 {
                i = k;
                break;
            }
            acc += s;
        }
        let want = (target - acc).clamp(0.0, self.seg[i]);
        let (y0, y1, m0, m1) = (self.y[i], self.y[i + 1], self.m[i], self.m[i + 1]);
        // Bisection on the monotone CDF, refined by Newton steps where they stay bracketed.
        let (mut lo, mut hi) = (0.0, 1.0);
        let mut t = if self.seg[i] > 0.0 { want / self.seg[i] } else { 0.5 };
        for _ in 0..60 {
            let f = hermite_integral(y0, y1, m0, m1, STEP, t) - want;
            if f.abs() < 1e-15 {
                break;
            }
            if f > 0.0 {
                hi = t;
            } else {
                lo = t;
            }
            let dens = hermite(y0, y1, m0, m1, STEP, t) * STEP;
            let newton = t - f / dens;
            t = if dens > 0.0 && newton > lo && newton < hi { newton } else { 0.5 * (lo + hi) };
            if hi - lo < 1e-15 {
                break;
            }
        }
        // u on a CDF step (u = 0 where the curve starts at a zero control value) lands where
        // the density is 0, a direction `pdf` calls impossible: step just inside the segment.
        // (A density below 1e-12 of the segment's ends counts as 0: φ rounds back onto the step.)
        if !(hermite(y0, y1, m0, m1, STEP, t) > 1e-12 * y0.max(y1)) && self.seg[i] > 0.0 {
            t = t.clamp(1e-6, 1.0 - 1e-6);
        }
        sign * (i as f64 + t) * STEP
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::TAU;
    use crate::sampling::Rng;

    #[test]
    fn an_edge_uniform_skips_a_segment_of_subnormal_mass() {
        // The stress case's channel: 1e308 at 3π/4 scales φ = 0 … π/4 to 0 … 3e-313.
        let s = AzimuthalSpline::new([0.205, 1e308, 1.0, 2.97e-5, 0.0]);
        for u in [0.0, 1.0, 1.0 - f64::EPSILON / 2.0] {
            let phi = s.sample(u);
            // Before: φ = −8e-7 at u = 0, density 0 (at most 3e-313 in that segment).
            assert!(s.eval(phi) > 1e-12, "u = {u}: φ = {phi:e}, density {:e}", s.eval(phi));
        }
    }

    #[test]
    fn the_fold_at_one_half_skips_a_segment_of_subnormal_mass() {
        // u = 1/2 is u = 0 of the positive half. A zero at φ = 0 next to a subnormal control
        // value (wild outputs through the repair rule; `stress`, 11 of 10⁸ AggregatedBcsdf
        // cases) put the first segment's mass at ~1e-301: the sample landed 8e-7 from φ = 0,
        // where the density had underflowed to 0.
        let s = AzimuthalSpline::new([1.0, 0.5, 0.2, 1e-300, 0.0]);
        for u in [0.5, 0.5 - f64::EPSILON / 4.0, 0.0, 1.0 - f64::EPSILON / 2.0] {
            let phi = s.sample(u);
            assert!(s.eval(phi) > 1e-12, "u = {u}: φ = {phi:e}, density {:e}", s.eval(phi));
        }
    }

    #[test]
    fn huge_and_tiny_control_values_stay_finite() {
        // Found by `cargo run -p tests --bin stress` (AggregatedBcsdf, wild outputs through the
        // repair rule): control values near f64::MAX made the segment integrals inf/NaN and
        // `sample` panicked in `clamp`.
        for y in [[1e308, 1e307, 1e308, 0.0, 1e308], [1.7e308, 0.0, 1.7e308, 1.7e308, 1.7e308], [1e-320, 0.0, 5e-321, 1e-320, 0.0]] {
            let s = AzimuthalSpline::new(y);
            assert!((integral(&s) - 1.0).abs() < 1e-3, "{y:?}: ∫ = {}", integral(&s));
            for u in [0.0, 0.3, 0.5, 0.9, 1.0 - 1e-16] {
                let phi = s.sample(u);
                assert!(phi.is_finite() && phi.abs() <= PI, "{y:?}: φ = {phi}");
            }
        }
        // u = 0 with a zero control value at φ = 0 drew φ = 0, where the density is 0 (stress,
        // AggregatedBcsdf: "sampled direction has pdf 0").
        for y in [[1.0, 0.5, 0.2, 0.1, 0.0], [0.0, 0.5, 0.2, 0.1, 1.0]] {
            let s = AzimuthalSpline::new(y);
            for u in [0.0, 0.5, 1.0 - 1e-16] {
                let phi = s.sample(u);
                assert!(s.eval(phi) > 0.0, "{y:?} u {u}: φ = {phi} has density {}", s.eval(phi));
            }
        }
    }

    fn integral(s: &AzimuthalSpline) -> f64 {
        let n = 100_000;
        (0..n).map(|k| s.eval(-PI + (k as f64 + 0.5) * TAU / n as f64) * TAU / n as f64).sum()
    }

    #[test]
    fn the_uniform_constant_is_the_spline_of_equal_values() {
        let (s, u) = (AzimuthalSpline::new([1.0; 5]), AzimuthalSpline::UNIFORM);
        for i in 0..=SEGMENTS {
            assert!((s.y[i] - u.y[i]).abs() <= 1e-16 && s.m[i] == u.m[i], "knot {i}");
        }
        assert!(s.seg.iter().zip(u.seg).all(|(a, b)| (a - b).abs() <= 1e-16));
    }

    #[test]
    fn normalised_non_negative_and_interpolating() {
        for y in [[0.1, 0.2, 0.5, 1.0, 3.0], [1.0; 5], [0.0, 0.0, 0.0, 0.0, 1.0], [2.0, 0.0, 5.0, 0.0, 1.0], [1e-9, 1e3, 0.0, 7.0, 0.0]] {
            let s = AzimuthalSpline::new(y);
            assert!((integral(&s) - 1.0).abs() < 1e-9, "{y:?}");
            for k in 0..1000 {
                assert!(s.eval(-PI + k as f64 * TAU / 1000.0) >= 0.0);
            }
            // Interpolates the (scaled) control values and is symmetric.
            let ratio = s.eval(0.0) / y[4].max(1e-300);
            if y[4] > 0.0 && y[2] > 0.0 {
                assert!((s.eval(PI / 2.0) / y[2] - ratio).abs() < 1e-9 * ratio);
            }
            assert!((s.eval(1.0) - s.eval(-1.0)).abs() < 1e-15);
        }
    }

    #[test]
    fn extreme_uniforms_never_land_where_the_density_is_zero() {
        // Control values zero toward φ = ±π (y0, y1): the outer segments hold no mass, and u at
        // either end must still draw a φ of positive density.
        for y in [[0.0, 0.0, 0.4, 1.2, 2.0], [0.0, 0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0, 0.0]] {
            let s = AzimuthalSpline::new(y);
            for u in [0.0, 1e-300, 0.5, 0.5 - 1e-17, crate::sampling::ONE_MINUS_EPSILON, 1.0 - f64::EPSILON] {
                let phi = s.sample(u);
                assert!(phi.is_finite() && s.eval(phi) > 0.0, "{y:?}, u {u:e}: φ {phi} has density 0");
            }
        }
    }

    #[test]
    fn sampling_matches_density() {
        let s = AzimuthalSpline::new([0.1, 0.3, 0.4, 1.2, 2.0]);
        let mut rng = Rng::new(9);
        let bins = 64;
        let n = 400_000;
        let mut hist = vec![0.0; bins];
        for _ in 0..n {
            let p = s.sample(rng.uniform());
            hist[(((p + PI) / TAU * bins as f64) as usize).min(bins - 1)] += 1.0 / n as f64;
        }
        for (b, h) in hist.iter().enumerate() {
            let k = 64;
            let e: f64 = (0..k)
                .map(|j| s.eval(-PI + (b as f64 + (j as f64 + 0.5) / k as f64) * TAU / bins as f64) * TAU / bins as f64 / k as f64)
                .sum();
            assert!((h - e).abs() < 5.0 * (e / n as f64).sqrt() + 1e-6, "bin {b}: {h} vs {e}");
        }
    }
}
