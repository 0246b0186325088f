//! Azimuthal lobe shape of the unscattered lobes: a Gaussian wrapped onto the circle.

use crate::math::{PI, TAU, wrap_angle};
use crate::sampling::inverse_normal_cdf;

/// Wrapped normal of standard deviation `s` centred at 0, evaluated at angle `d`.
/// Images farther than 7 s are dropped (each below e^{−24.5} ≈ 2e-11 of the peak), so the density
/// differs from what [`sample_wrapped_gaussian`] draws by less than that and integrates to 1 within
/// it; most lobes then cost a single exponential.
pub fn wrapped_gaussian(d: f64, s: f64) -> f64 {
    let d = wrap_angle(d);
    let reach = 7.0 * s;
    let inv = 1.0 / (2.0 * s * s);
    let norm = 1.0 / (s * (TAU).sqrt());
    if reach < PI {
        // Only the central image can be within reach.
        return if d.abs() < reach { (-d * d * inv).exp() * norm } else { 0.0 };
    }
    let images = ((reach / PI - 1.0) * 0.5).ceil().max(0.0) as i32;
    let mut sum = 0.0;
    for k in -images..=images {
        let x = d + TAU * k as f64;
        sum += (-x * x * inv).exp();
    }
    sum * norm
}

/// Draws an offset from the wrapped normal of width `s` (not yet wrapped: the caller adds the
/// centre and wraps). The uniform is kept off the outermost 1.4e-12 of either tail, so the offset
/// stays inside the 7 widths [`wrapped_gaussian`] evaluates (u = 1 − ε drew 8.1 widths out, a
/// direction of pdf 0: `tests --bin stress`, AggregatedBcsdf's direct lobe).
pub fn sample_wrapped_gaussian(u: f64, s: f64) -> f64 {
    s * inverse_normal_cdf(crate::sampling::off_the_tails(u))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_uniforms_sample_where_the_density_is_positive() {
        for s in [0.01, 0.1, 0.35] {
            for u in [0.0, 1e-300, 1e-13, 1.0 - f64::EPSILON, crate::sampling::ONE_MINUS_EPSILON] {
                let d = sample_wrapped_gaussian(u, s);
                assert!(d.is_finite() && wrapped_gaussian(d, s) > 0.0, "s {s}, u {u:e}: offset {d} has density 0");
            }
        }
    }

    #[test]
    fn integrates_to_one_for_all_widths() {
        for s in [0.01, 0.1, 0.35, 0.5, 1.3, 3.0] {
            let n = 100_000;
            let i: f64 =
                (0..n).map(|j| wrapped_gaussian(-PI + (j as f64 + 0.5) * TAU / n as f64, s) * TAU / n as f64).sum();
            assert!((i - 1.0).abs() < 1e-9, "s = {s}: {i}");
            assert!(wrapped_gaussian(PI, s) >= 0.0 && wrapped_gaussian(0.0, s).is_finite());
        }
    }
}
