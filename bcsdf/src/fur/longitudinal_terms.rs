//! The longitudinal half of every lobe for one conditioning direction: M_R (a cone whose width
//! follows φ), M_TT, M_TRT, the medulla's tabulated M for TT^s and TRT^s, and the residual's.
//!
//! None of them depends on the offset h, so the quadrature frame and the tabulated frame share
//! this one implementation: the tables replace only the h-integrated azimuthal terms.

use super::LOBE_COUNT;
use super::escape::{EscapeFactor, ExitAngle};
use crate::longitudinal::{LobeWidth, Longitudinal, fur_lobe_width, r_cone_sin, r_lobe_width};
use crate::math::PI;
use crate::sampling::{ONE_MINUS_EPSILON, choose, off_the_poles};
use crate::medulla::{LongitudinalCorners, MedullaProfiles};
use crate::{FiberParams, Lobe};

/// What the longitudinal lobes take from the material, computed once per material.
#[derive(Clone, Copy, Debug)]
pub(super) struct LongitudinalShape {
    /// (sin, cos) of the cuticle tilt α and of 3α.
    alpha: (f64, f64),
    alpha3: (f64, f64),
    beta_m: f64,
    tt: LobeWidth,
    trt: LobeWidth,
    res: LobeWidth,
}

impl LongitudinalShape {
    pub(super) fn new(p: &FiberParams) -> Self {
        let width = |lobe| fur_lobe_width(lobe, p.beta_m, 0.0).expect("an unscattered lobe");
        Self {
            alpha: p.alpha.sin_cos(),
            alpha3: (3.0 * p.alpha).sin_cos(),
            beta_m: p.beta_m,
            tt: LobeWidth::new(width(Lobe::TT)),
            trt: LobeWidth::new(width(Lobe::TRT)),
            res: LobeWidth::new(width(Lobe::Residual)),
        }
    }
}

/// The longitudinal lobes prepared for one θ_o.
#[derive(Clone, Copy, Debug)]
pub(super) struct LongitudinalTerms {
    sin_o: f64,
    cos_o: f64,
    /// (sin α, cos α) of the cuticle tilt.
    alpha: (f64, f64),
    beta_m: f64,
    m_tt: Longitudinal,
    m_trt: Longitudinal,
    m_res: Longitudinal,
    /// The scattered lobes' longitudinal term (None without a medulla).
    cm: Option<ScatteredLongitudinal>,
}

/// M of the scattered lobes: where the light that leaves the medulla gets out of the fiber.
///
/// The medulla's tables give the axial cosine z with which light leaves the medulla (the walks'
/// exit sin θ, backward and forward). In a smooth cylinder every reflection off the outer
/// boundary keeps z, and what gets out leaves at sin θ = η z; the share that gets out at each z
/// before it scatters again is the escape factor's per-latitude weight (light at η z ≥ 1 never
/// does: the boundary reflects it all). Generations that scatter again leave with the same
/// distribution (the escape factor's renewal). So each profile bin is weighted by its escape
/// weight, stretched by η onto sin θ_i (cut at ±1) and the result normalised per corner, which
/// keeps the interpolated density exactly sampled: a corner by its weight times its escaping mass,
/// a bin by its escaping mass, uniform within the bin. Letting the tables' z out unrefracted and
/// unweighted put the scattered light's sin θ marginal 0.06–0.15 from the physical fiber's
/// (docs/single-fiber-model.md, "The scattered light's way out").
#[derive(Clone, Copy, Debug)]
struct ScatteredLongitudinal {
    corners: LongitudinalCorners,
    angle: ExitAngle,
    eta: f64,
    /// The walk-frame z whose light lands on sin θ_i ∈ [−1, 1].
    limits: (f64, f64),
    /// Per corner, the escaping mass of the backward and forward profiles (over sin θ_i ∈ [−1, 1]).
    mass: [[f64; 8]; 2],
    /// Σ corner weight × mass, per profile; both positive (else the fallback below holds).
    total: [f64; 2],
    /// Nothing gets out at any latitude (an opaque cortex; the lobes' energy is then 0): the
    /// tables' profiles are used as they are, so that the density stays normalised.
    unweighted: bool,
}

impl ScatteredLongitudinal {
    fn new(profiles: &MedullaProfiles, escape: &EscapeFactor, corners: LongitudinalCorners, theta_t: f64, eta: f64) -> Self {
        let angle = escape.exit_angle(theta_t);
        let limit = (1.0 / eta).min(1.0);
        let mut this = Self { corners, angle, eta, limits: (-limit, limit), mass: [[0.0; 8]; 2], total: [0.0; 2], unweighted: false };
        let n = profiles.grid().n_theta_out;
        for k in 0..8 {
            if corners.weights()[k] == 0.0 {
                continue;
            }
            let (back, fwd) = profiles.longitudinal_rows(&corners, k);
            for bin in 0..n {
                let w = this.bin_weight(escape, bin, n);
                if w > 0.0 {
                    this.mass[0][k] += back[bin] as f64 * w;
                    this.mass[1][k] += fwd[bin] as f64 * w;
                }
            }
        }
        for side in 0..2 {
            this.total[side] = (0..8).map(|k| corners.weights()[k] * this.mass[side][k]).sum();
        }
        this.unweighted = !(this.total[0] > 0.0 && this.total[1] > 0.0 && this.total.iter().all(|t| t.is_finite()));
        this
    }

    /// The part of profile bin `bin` (of `n` over z ∈ [−1, 1)) that lands on sin θ_i ∈ [−1, 1]
    /// after the stretch by η: (lower z, upper z).
    fn bin_range(&self, bin: usize, n: usize) -> (f64, f64) {
        let lo = -1.0 + 2.0 * bin as f64 / n as f64;
        (lo.max(self.limits.0), (lo + 2.0 / n as f64).min(self.limits.1))
    }

    /// A bin's escape weight times the share of it that lands on the sphere.
    fn bin_weight(&self, escape: &EscapeFactor, bin: usize, n: usize) -> f64 {
        let (lo, hi) = self.bin_range(bin, n);
        if !(hi > lo) {
            return 0.0;
        }
        let centre = -1.0 + (bin as f64 + 0.5) * 2.0 / n as f64;
        escape.exit_weight(self.angle, centre.abs()) * (hi - lo) * n as f64 * 0.5
    }

    fn eval(&self, profiles: &MedullaProfiles, escape: &EscapeFactor, sin_i: f64, w_back: f64) -> f64 {
        if self.unweighted {
            return profiles.longitudinal_pdf(&self.corners, sin_i, w_back);
        }
        let n = profiles.grid().n_theta_out;
        let z = sin_i / self.eta;
        let z = if self.corners.mirrored() { -z } else { z };
        if !(z.abs() < 1.0) {
            return 0.0;
        }
        let bin = (((z + 1.0) * 0.5 * n as f64) as usize).min(n - 1);
        let (lo, hi) = self.bin_range(bin, n);
        if !(hi > lo) || z < lo || z > hi {
            return 0.0;
        }
        let centre = -1.0 + (bin as f64 + 0.5) * 2.0 / n as f64;
        let w = escape.exit_weight(self.angle, centre.abs());
        let (mut b, mut f) = (0.0, 0.0);
        for k in 0..8 {
            let c = self.corners.weights()[k];
            if c == 0.0 {
                continue;
            }
            let (back, fwd) = profiles.longitudinal_rows(&self.corners, k);
            b += c * back[bin] as f64;
            f += c * fwd[bin] as f64;
        }
        // Bin probability → density in z (n/2), → density in sin θ_i (1/η).
        w * (w_back * b / self.total[0] + (1.0 - w_back) * f / self.total[1]) * n as f64 * 0.5 / self.eta
    }

    fn sample(&self, profiles: &MedullaProfiles, escape: &EscapeFactor, u: f64, w_back: f64) -> f64 {
        if self.unweighted {
            return profiles.sample_longitudinal(&self.corners, u, w_back);
        }
        let n = profiles.grid().n_theta_out;
        let (side, u) = match choose(&[w_back, 1.0 - w_back], u) {
            Some((side, u, _)) => (side, u),
            None => (1, u),
        };
        let weights: [f64; 8] = std::array::from_fn(|k| self.corners.weights()[k] * self.mass[side][k]);
        let (k, u, _) = choose(&weights, u).unwrap_or((0, u, 1.0));
        let (back, fwd) = profiles.longitudinal_rows(&self.corners, k);
        let row = if side == 0 { back } else { fwd };
        let target = u * self.mass[side][k];
        let (mut acc, mut last) = (0.0, None);
        for bin in 0..n {
            let m = row[bin] as f64 * self.bin_weight(escape, bin, n);
            if !(m > 0.0) {
                continue;
            }
            last = Some((bin, 1.0));
            if target < acc + m {
                last = Some((bin, ((target - acc) / m).clamp(0.0, ONE_MINUS_EPSILON)));
                break;
            }
            acc += m;
        }
        // The corner was chosen by a positive mass, so some bin holds it.
        let (bin, rem) = last.unwrap_or((n / 2, 0.5));
        let (lo, hi) = self.bin_range(bin, n);
        let z = lo + rem * (hi - lo);
        let z = if self.corners.mirrored() { -z } else { z };
        off_the_poles(self.eta * z)
    }
}

impl LongitudinalTerms {
    /// `optical_radius` is the medulla's projected optical radius κ·σ′_m,s at this θ_o.
    pub(super) fn new(
        shape: &LongitudinalShape,
        p: &FiberParams,
        profiles: &MedullaProfiles,
        escape: &EscapeFactor,
        sin_o: f64,
        cos_o: f64,
        optical_radius: f64,
    ) -> Self {
        // Centre −θ_o + 2α_p as a sine: sin(−θ_o − x) with x = −2α_p.
        let centre = |(sin_x, cos_x): (f64, f64)| -(sin_o * cos_x + cos_o * sin_x);
        Self {
            sin_o,
            cos_o,
            alpha: shape.alpha,
            beta_m: shape.beta_m,
            m_tt: Longitudinal::with_width(centre(shape.alpha), shape.tt),
            m_trt: Longitudinal::with_width(centre(shape.alpha3), shape.trt),
            m_res: Longitudinal::with_width(-sin_o, shape.res),
            // The tables were walked from inside the fiber, so their entry angle is the refracted
            // θ_t = asin(sin θ_o / η), not θ_o (same section: shape error 0.222 → 0.087 at 60°).
            cm: p.has_medulla().then(|| {
                let theta_t = (sin_o / p.eta).clamp(-1.0, 1.0).asin();
                ScatteredLongitudinal::new(profiles, escape, profiles.longitudinal_corners(optical_radius, p.g, theta_t), theta_t, p.eta)
            }),
        }
    }

    /// The R lobe's longitudinal shape: a cone centred at θ_cone(φ), narrowing toward φ = ±π.
    fn m_r(&self, phi: f64) -> Longitudinal {
        let c = (0.5 * phi).cos();
        Longitudinal::new(r_cone_sin(self.sin_o, self.cos_o, self.alpha, c), r_lobe_width(self.beta_m, c))
    }

    /// Weight of the medulla's backward profile at relative azimuth φ.
    fn w_back(phi: f64) -> f64 {
        ((PI - phi.abs()) / PI).clamp(0.0, 1.0)
    }

    /// M of every lobe at (θ_i, φ), in [`Lobe::ALL`] order; each is a density in θ_i (w.r.t.
    /// cos θ_i dθ_i) for every φ.
    pub(super) fn eval(&self, profiles: &MedullaProfiles, escape: &EscapeFactor, sin_i: f64, cos_i: f64, phi: f64) -> [f64; LOBE_COUNT] {
        let m_s = self.cm.as_ref().map_or(0.0, |c| c.eval(profiles, escape, sin_i, Self::w_back(phi)));
        [
            self.m_r(phi).eval(sin_i, cos_i),
            self.m_tt.eval(sin_i, cos_i),
            self.m_trt.eval(sin_i, cos_i),
            m_s,
            m_s,
            self.m_res.eval(sin_i, cos_i),
        ]
    }

    /// Draws sin θ_i for `lobe` at relative azimuth φ from two uniforms (the medulla lobes use
    /// one); None for a medulla lobe without a medulla.
    pub(super) fn sample(&self, profiles: &MedullaProfiles, escape: &EscapeFactor, lobe: Lobe, phi: f64, u1: f64, u2: f64) -> Option<f64> {
        Some(match lobe {
            Lobe::R => self.m_r(phi).sample(u1, u2),
            Lobe::TT => self.m_tt.sample(u1, u2),
            Lobe::TRT => self.m_trt.sample(u1, u2),
            Lobe::TTs | Lobe::TRTs => self.cm.as_ref()?.sample(profiles, escape, u1, Self::w_back(phi)),
            Lobe::Residual => self.m_res.sample(u1, u2),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::quadrature::Quadrature;
    use super::*;
    use crate::Rgb;
    use crate::sampling::Rng;

    /// Parameter sets whose scattered light leaves differently: the presets, an index barely above
    /// 1 (everything gets out at once) and a large one (only |z| < 1/3 does), an opaque cortex
    /// (nothing gets out: the fallback) and a medulla filling the fiber.
    fn materials() -> Vec<(String, FiberParams)> {
        let base = FiberParams::preset("red-fox").unwrap();
        let mut out: Vec<_> = crate::params::PRESET_NAMES.iter().map(|n| (n.to_string(), FiberParams::preset(n).unwrap())).collect();
        out.push(("η 1.0001".into(), FiberParams { eta: 1.0001, ..base }));
        out.push(("η 3".into(), FiberParams { eta: 3.0, ..base }));
        out.push(("opaque cortex".into(), FiberParams { sigma_ca: Rgb::splat(1e4), ..base }));
        out.push(("κ → 1".into(), FiberParams { kappa: 0.999, ..base }));
        out
    }

    #[test]
    fn the_scattered_latitudes_are_a_density_and_sampled_exactly() {
        let mut rng = Rng::new(5);
        for (name, p) in materials() {
            if !p.has_medulla() {
                continue;
            }
            let q = Quadrature::with_profiles(p, MedullaProfiles::embedded());
            let (profiles, escape) = (q.profiles(), q.escape());
            for theta_o in [-1.2, -0.3, 0.0, 0.5, std::f64::consts::FRAC_PI_2] {
                let (sin_o, cos_o) = f64::sin_cos(theta_o);
                let terms = q.longitudinal_terms(sin_o, cos_o);
                for phi in [0.0, 1.3, PI] {
                    // Its integral over sin θ_i: piecewise constant, so a fine midpoint sum is
                    // exact up to the bins its steps cut.
                    let n = 20_000;
                    let density = |s: f64| terms.eval(profiles, escape, s, (1.0 - s * s).max(0.0).sqrt(), phi)[Lobe::TTs as usize];
                    let total: f64 = (0..n).map(|k| density(-1.0 + (k as f64 + 0.5) * 2.0 / n as f64) * 2.0 / n as f64).sum();
                    assert!((total - 1.0).abs() < 2e-3, "{name} θ_o {theta_o} φ {phi}: ∫ M_s = {total}");
                    // Samples against the density, on 40 bins in sin θ_i.
                    let (bins, draws) = (40, 40_000);
                    let mut hist = vec![0.0; bins];
                    for _ in 0..draws {
                        let s = terms.sample(profiles, escape, Lobe::TTs, phi, rng.uniform(), rng.uniform()).unwrap();
                        assert!(s.is_finite() && s.abs() < 1.0, "{name}: sample {s}");
                        assert!(density(s) > 0.0, "{name} θ_o {theta_o} φ {phi}: sample {s} where the density is 0");
                        hist[(((s + 1.0) * 0.5 * bins as f64) as usize).min(bins - 1)] += 1.0 / draws as f64;
                    }
                    for (b, &h) in hist.iter().enumerate() {
                        let m = 500;
                        let expected: f64 = (0..m).map(|k| density(-1.0 + (b as f64 + (k as f64 + 0.5) / m as f64) * 2.0 / bins as f64)).sum::<f64>() / m as f64 * 2.0 / bins as f64;
                        let tol = 5.0 * (expected / draws as f64).sqrt() + 2e-3;
                        assert!((h - expected).abs() < tol, "{name} θ_o {theta_o} φ {phi}, bin {b}: sampled {h}, density {expected}");
                    }
                }
            }
        }
    }

    #[test]
    fn an_index_matched_clear_cortex_lets_the_walks_latitudes_out_as_they_are() {
        // η → 1 and no cortex absorption: nothing is reflected at the boundary and nothing
        // absorbed on the way, so every exit gets out at once, unrefracted, and the scattered
        // latitudes are the medulla tables' own profiles.
        let p = FiberParams { eta: 1.0 + 1e-9, sigma_ca: Rgb::ZERO, ..FiberParams::preset("red-fox").unwrap() };
        let q = Quadrature::with_profiles(p, MedullaProfiles::embedded());
        for theta_o in [-0.7, 0.0, 0.4] {
            let (sin_o, cos_o) = f64::sin_cos(theta_o);
            let terms = q.longitudinal_terms(sin_o, cos_o);
            let corners = q.profiles().longitudinal_corners(q.optical_radius(sin_o), p.g, (sin_o / p.eta).asin());
            for phi in [0.0, 2.0] {
                for k in 0..64 {
                    let s = -1.0 + (k as f64 + 0.5) / 32.0;
                    let m = terms.eval(q.profiles(), q.escape(), s, (1.0 - s * s).sqrt(), phi)[Lobe::TTs as usize];
                    let table = q.profiles().longitudinal_pdf(&corners, s, LongitudinalTerms::w_back(phi));
                    assert!((m - table).abs() < 1e-6 * (1.0 + table), "θ_o {theta_o} φ {phi} sin θ_i {s}: {m} against the table's {table}");
                }
            }
        }
    }
}
