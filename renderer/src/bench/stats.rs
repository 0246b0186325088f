//! Speed-ups from error curves: where a method's (seconds, relMSE) curve reaches a target, its
//! error at a given time, its converged error floor (bias) fitted as relMSE = b + v / spp, and
//! the time the reference needs to reach any error (the paper's equal-quality speed-up).
//!
//! The ground truth's own noise, measured from its two independent halves, and the relMSE
//! corrected for it ([`ground_truth_noise`], [`corrected_rel_mse`]).
//!
//! Invariant: every function is total: empty, flat or non-finite inputs give "not reached",
//! no projection or a floor of 0, never NaN.

use super::summary::Reach;
use crate::output::REL_MSE_EPS;
use bcsdf::Rgb;

/// The ground truth's noise as the relMSE it adds to every comparison, from its two independent
/// halves `a` and `b` (each half the spp, independent seeds) and the ground truth `gt` = (a + b)/2:
/// mean over pixels and channels of ((a − b)² / 4) / (gt² + ε), ε = [`REL_MSE_EPS`] (the
/// denominator of [`crate::output::metrics`]). (a − b)²/4 is an unbiased estimate of the variance
/// of (a + b)/2 in that pixel. Non-finite terms are skipped; 0 for empty images.
pub fn ground_truth_noise(a: &[Rgb], b: &[Rgb], gt: &[Rgb]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for ((p, q), g) in a.iter().zip(b).zip(gt) {
        for c in 0..3 {
            let d = p.0[c] - q.0[c];
            let t = d * d / 4.0 / (g.0[c] * g.0[c] + REL_MSE_EPS);
            if t.is_finite() {
                sum += t;
                n += 1;
            }
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// The smallest value [`corrected_rel_mse`] returns for ground-truth noise `noise`:
/// max(10⁻³ · noise, 10⁻¹²), so the log plots and fits keep a positive error.
pub fn corrected_floor(noise: f64) -> f64 {
    let n = if noise.is_finite() { noise.max(0.0) } else { 0.0 };
    (1e-3 * n).max(1e-12)
}

/// A measured relMSE less the ground truth's noise `noise` ([`ground_truth_noise`]): the relMSE
/// against the noise-free image, to first order (E[(x − gt)²] = E[(x − true)²] + Var gt for a
/// ground truth independent of x). Clamped at [`corrected_floor`]; a non-finite `measured` is
/// returned as is.
pub fn corrected_rel_mse(measured: f64, noise: f64) -> f64 {
    if !measured.is_finite() {
        return measured;
    }
    let n = if noise.is_finite() { noise.max(0.0) } else { 0.0 };
    (measured - n).max(corrected_floor(n))
}

/// Points (seconds, relMSE) interpolated linearly in log-log at `x` (a time) between `a` and `b`.
fn loglog(a: (f64, f64), b: (f64, f64), x: f64) -> f64 {
    let (la, lb) = (a.0.ln(), b.0.ln());
    if (lb - la).abs() < 1e-300 {
        return a.1;
    }
    let f = (x.ln() - la) / (lb - la);
    (a.1.ln() + f * (b.1.ln() - a.1.ln())).exp()
}

/// The time at which the curve `points` (seconds, relMSE; in spp order) first reaches `target`.
pub fn time_to_reach(points: &[(f64, f64)], target: f64) -> Reach {
    let Some(i) = points.iter().position(|p| p.1 <= target) else { return Reach::NotReached };
    if i == 0 {
        let (t0, e0) = points[0];
        return Reach::Extrapolated { seconds: t0 * e0 / target };
    }
    let (a, b) = (points[i - 1], points[i]);
    // Invert the log-log line through a and b at relMSE = target.
    let (la, lb) = (a.1.ln(), b.1.ln());
    let f = if (lb - la).abs() > 1e-300 { (target.ln() - la) / (lb - la) } else { 1.0 };
    Reach::Reached { seconds: (a.0.ln() + f * (b.0.ln() - a.0.ln())).exp() }
}

/// relMSE of the curve at time `t` (log-log interpolation; relMSE ∝ 1/t before its first point,
/// its last value after its last point). The flag says whether `t` was outside the points.
pub fn error_at(points: &[(f64, f64)], t: f64) -> (f64, bool) {
    let Some(first) = points.first() else { return (f64::NAN, true) };
    if t <= first.0 {
        return (first.1 * first.0 / t, t < first.0);
    }
    for w in points.windows(2) {
        if t <= w[1].0 {
            return (loglog(w[0], w[1], t), false);
        }
    }
    (points[points.len() - 1].1, true)
}

/// Least-squares fit relMSE = b + v / spp, each point weighted by 1/relMSE² (relative
/// residuals, so the noisy low-spp points do not dominate); returns b ≥ 0.
pub fn bias_floor(spp_err: &[(u32, f64)]) -> f64 {
    floor_fit(spp_err).0
}

/// The fit of [`bias_floor`]: (b, v), b ≥ 0 (v = 0 when there are fewer than two points).
pub fn floor_fit(spp_err: &[(u32, f64)]) -> (f64, f64) {
    let pts: Vec<(f64, f64, f64)> = spp_err.iter().filter(|p| p.1 > 0.0 && p.1.is_finite()).map(|p| (1.0 / p.0 as f64, p.1, 1.0 / (p.1 * p.1))).collect();
    if pts.len() < 2 {
        return (spp_err.first().map_or(0.0, |p| p.1.max(0.0)), 0.0);
    }
    let sw: f64 = pts.iter().map(|p| p.2).sum();
    let mx = pts.iter().map(|p| p.2 * p.0).sum::<f64>() / sw;
    let my = pts.iter().map(|p| p.2 * p.1).sum::<f64>() / sw;
    let sxx: f64 = pts.iter().map(|p| p.2 * (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = pts.iter().map(|p| p.2 * (p.0 - mx) * (p.1 - my)).sum();
    let v = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    ((my - v * mx).max(0.0), v)
}

/// For a method that does not reach `target` within its measured spp but whose fitted floor b
/// is below it: the spp at which the fit b + v/spp meets the target and the time that takes at
/// its measured seconds per spp (from its highest spp). None when the fit cannot get there
/// (including a floor within 0.1 % of the target).
pub fn projected_reach(spp_err: &[(u32, f64)], last: (u32, f64), target: f64) -> Option<(f64, f64)> {
    let (b, v) = floor_fit(spp_err);
    // A floor within 0.1 % of the target projects to an arbitrarily large spp: not meaningful.
    if !(b < 0.999 * target && v > 0.0 && last.0 > 0 && last.1 > 0.0 && target.is_finite()) {
        return None;
    }
    let spp = v / (target - b);
    let seconds = last.1 * spp / last.0 as f64;
    (spp.is_finite() && seconds.is_finite()).then_some((spp, seconds))
}

/// The time the reference curve `reference` (seconds, relMSE; in spp order) needs to reach
/// relMSE `e`: interpolated in log-log between its measurements, or from the fit relMSE = v / t
/// (least squares in log space over its points) where `e` lies outside them. The flag says
/// whether the fit was used. None for an empty curve or a non-positive `e`.
pub fn reference_time_for(reference: &[(f64, f64)], e: f64) -> Option<(f64, bool)> {
    let pts: Vec<(f64, f64)> = reference.iter().copied().filter(|p| p.0 > 0.0 && p.1 > 0.0 && p.0.is_finite() && p.1.is_finite()).collect();
    if pts.is_empty() || !(e > 0.0 && e.is_finite()) {
        return None;
    }
    let inside = pts.iter().any(|p| p.1 <= e) && pts.iter().any(|p| p.1 >= e);
    if inside {
        if let Reach::Reached { seconds } = time_to_reach(&pts, e) {
            return Some((seconds, false));
        }
        if pts[0].1 == e {
            return Some((pts[0].0, false));
        }
    }
    let ln_v = pts.iter().map(|p| p.0.ln() + p.1.ln()).sum::<f64>() / pts.len() as f64;
    Some((ln_v.exp() / e, true))
}

#[cfg(test)]
mod tests {
    use super::*;
    use super::super::summary::Reach;

    #[test]
    fn ground_truth_noise_is_the_halves_variance_over_the_metric_denominator() {
        // One pixel, halves 1 and 3 in every channel: gt = 2, (a − b)²/4 = 1, n = 1 / (4 + ε).
        let (a, b, gt) = ([Rgb::new(1.0, 1.0, 1.0)], [Rgb::new(3.0, 3.0, 3.0)], [Rgb::new(2.0, 2.0, 2.0)]);
        assert!((ground_truth_noise(&a, &b, &gt) - 1.0 / (4.0 + REL_MSE_EPS)).abs() < 1e-15);
        // Identical halves: no noise; empty images: 0.
        assert_eq!(ground_truth_noise(&gt, &gt, &gt), 0.0);
        assert_eq!(ground_truth_noise(&[], &[], &[]), 0.0);
        // Corrected = measured − n, clamped at max(1e-3 n, 1e-12); never negative or NaN.
        assert!((corrected_rel_mse(0.05, 0.01) - 0.04).abs() < 1e-15);
        assert_eq!(corrected_rel_mse(0.005, 0.01), 1e-5);
        assert_eq!(corrected_rel_mse(0.0, 0.0), 1e-12);
        assert_eq!(corrected_rel_mse(0.02, f64::NAN), 0.02);
        assert!(corrected_rel_mse(f64::NAN, 0.01).is_nan());
    }

    #[test]
    fn reach_interpolates_in_log_log_and_says_not_reached() {
        let pts = [(1.0, 0.1), (2.0, 0.05), (4.0, 0.025)];
        assert_eq!(time_to_reach(&pts, 0.2), Reach::Extrapolated { seconds: 0.5 });
        match time_to_reach(&pts, 0.035355339) {
            Reach::Reached { seconds } => assert!((seconds - 2f64.powf(1.5)).abs() < 1e-6, "{seconds}"),
            r => panic!("{r:?}"),
        }
        assert_eq!(time_to_reach(&pts, 0.01), Reach::NotReached);
        let (e, outside) = error_at(&pts, 2f64.powf(1.5));
        assert!((e - 0.035355339).abs() < 1e-6 && !outside);
        assert_eq!(error_at(&pts, 8.0), (0.025, true));
        // e = 0.01 + 0.1 / spp: the fit recovers the floor.
        let spp_err: Vec<(u32, f64)> = [1u32, 2, 4, 8, 16].iter().map(|&s| (s, 0.01 + 0.1 / s as f64)).collect();
        assert!((bias_floor(&spp_err) - 0.01).abs() < 1e-12);
        // The same curve meets 0.015 at 20 spp: at 0.5 s per spp (8 s at 16 spp) that is 10 s.
        let (spp, seconds) = projected_reach(&spp_err, (16, 8.0), 0.015).unwrap();
        assert!((spp - 20.0).abs() < 1e-9 && (seconds - 10.0).abs() < 1e-9, "{spp} {seconds}");
        // A target at or below the floor, a flat curve or bad inputs: no projection.
        assert_eq!(projected_reach(&spp_err, (16, 8.0), 0.01), None);
        assert_eq!(projected_reach(&spp_err, (16, 8.0), 0.005), None);
        assert_eq!(projected_reach(&[(1, 0.02), (2, 0.02)], (2, 1.0), 0.03), None);
        assert_eq!(projected_reach(&spp_err, (16, 8.0), f64::NAN), None);
        assert_eq!(projected_reach(&[], (16, 8.0), 0.015), None);
    }

    #[test]
    fn reference_time_inverts_the_reference_curve_and_fits_v_over_t_outside_it() {
        // An exact 1/t curve: relMSE = 0.2 / t.
        let reference = [(1.0, 0.2), (2.0, 0.1), (4.0, 0.05)];
        let (t, fitted) = reference_time_for(&reference, 0.1).unwrap();
        assert!((t - 2.0).abs() < 1e-12 && !fitted);
        let (t, fitted) = reference_time_for(&reference, 0.07071067811865475).unwrap();
        assert!((t - 2f64.powf(1.5)).abs() < 1e-9 && !fitted, "{t}");
        // Below its lowest error and above its highest: v / t with v = 0.2.
        let (t, fitted) = reference_time_for(&reference, 0.01).unwrap();
        assert!((t - 20.0).abs() < 1e-9 && fitted, "{t}");
        let (t, fitted) = reference_time_for(&reference, 0.4).unwrap();
        assert!((t - 0.5).abs() < 1e-9 && fitted, "{t}");
        assert_eq!(reference_time_for(&[], 0.1), None);
        assert_eq!(reference_time_for(&reference, 0.0), None);
        assert_eq!(reference_time_for(&reference, f64::NAN), None);
    }
}
