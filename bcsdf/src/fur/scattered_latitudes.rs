//! M of the scattered lobes (TT^s, TRT^s): the latitudes at which light that scattered in the
//! medulla gets out of the fiber.
//!
//! The medulla's tables give the axial cosine z with which light leaves the medulla (the walks'
//! exit sin θ, split backward and forward). In a smooth cylinder a reflection off the outer
//! boundary keeps z, and what gets out leaves at sin θ_i = η z. Two parts:
//!
//! - **The first walk's light**: each profile value is weighted by the share that gets out at its
//!   z before scattering again ([`EscapeFactor::exit_weight`], per sign of z: 0 where the
//!   boundary reflects it entirely, η |z| ≥ 1 untilted, and larger for light moving toward the
//!   scales' lean, which gets out a little beyond |z| = 1/η),
//!   then stretched by η onto sin θ_i and moved by the exit facet's tilt, sin θ_i = η z − (η − 1)
//!   sin α. Backward and forward are kept apart and blended by the relative azimuth, as the tables
//!   are.
//! - **The light that scattered again** ([`EscapeFactor::later_bins`]): a reflected ray re-enters
//!   the medulla with its z, so its new walk starts at that latitude; what gets out of those walks
//!   (and of the walks after them) has latitudes of its own, the same at every azimuth.
//!
//! Both are piecewise linear in z between the profile's bin centres (constant beyond the outer
//! two), cut where η z − (η − 1) sin α leaves [−1, 1] (beyond |z| = 1/η the exit weights are 0
//! but where the tilt lets light out) and normalised there: a piecewise-constant profile
//! stretched by η put steps of 0.1 in sin θ_i into the lobes, which the physical fiber's smooth
//! latitudes do not have. Sampling draws a segment by its mass and inverts the linear density within it, so it is
//! exact. Measured against the physical fiber in `docs/single-fiber-model.md`, "The scattered
//! light's way out".
//!
//! Built once per table row (and per prepared quadrature frame), so a prepared frame only reads
//! it.

use super::escape::EscapeFactor;
use crate::math::PI;
use crate::medulla::{MedullaProfiles, ProfileGrid};
use crate::sampling::{choose, invert_linear_segment, off_the_poles};

/// Which of the interpolants: the first walk's backward or forward light, or the light that
/// scattered again.
const BACK: usize = 0;
const FORWARD: usize = 1;
const LATER: usize = 2;

/// The scattered lobes' latitudes for one θ_o.
#[derive(Clone, Debug)]
pub(super) struct ScatteredLatitudes {
    /// Densities in z at the n bin centres (walk frame: mirrored for θ_t < 0), for the backward,
    /// forward and later parts, n each, each part normalised over [lo, hi] (an all-zero part is
    /// replaced by a flat one).
    knots: Vec<f64>,
    /// The tables' grid: where the knots sit (the exit sin θ bins' centres).
    grid: ProfileGrid,
    /// Per part, the cumulative mass of the interpolant's n + 1 segments (n + 2 entries from 0).
    cdf: Vec<f64>,
    eta: f64,
    /// What the scales' tilt takes off sin θ_i at the exit: sin θ_i = η z − shift (z in the
    /// fiber's frame).
    shift: f64,
    /// The walk-frame z that lands on the sphere: −1 ≤ η z − shift ≤ 1.
    lo: f64,
    hi: f64,
    mirrored: bool,
}

/// Weight of the medulla's backward profile at relative azimuth φ.
pub(super) fn w_back(phi: f64) -> f64 {
    ((PI - phi.abs()) / PI).clamp(0.0, 1.0)
}

impl ScatteredLatitudes {
    /// The latitudes for light that entered the medulla at θ_t (inside the fiber), looked up at
    /// optical radius `optical_radius` with anisotropy `g`.
    pub(super) fn new(profiles: &MedullaProfiles, escape: &EscapeFactor, optical_radius: f64, g: f64, theta_t: f64, eta: f64, alpha: f64) -> Self {
        let corners = profiles.longitudinal_corners(optical_radius, g, theta_t);
        let grid = profiles.grid();
        let n = grid.n_theta_out;
        let angle = escape.exit_angle(theta_t);
        let half = 0.5 * n as f64;
        let (back, fwd) = profiles.blended_longitudinal(&corners);
        let mut knots = [back, fwd, vec![0.0; n]].concat();
        let later = escape.later_bins(angle);
        let mirrored = corners.mirrored();
        for bin in 0..n {
            // The knots are in the walk's frame, mirrored for θ_t < 0; the weights in the fiber's.
            let z = grid.theta_out_centre(bin);
            let w = escape.exit_weight(angle, if mirrored { -z } else { z }, theta_t < 0.0);
            knots[BACK * n + bin] *= w * half;
            knots[FORWARD * n + bin] *= w * half;
            knots[LATER * n + bin] = later.iter().map(|(row, w)| w * row[bin]).sum::<f64>() * half;
        }
        // Refracted out through a facet tilted by α, a ray leaves with sin θ_i =
        // η z − sin α (η cos χ − cos χ_o) to first order in α (χ, χ_o its angles to the facet's
        // normal inside and out), taken at the normal exit (χ = 0), the most common one:
        // (η − 1) sin α. Only with the exit weights' own tilt (light moving toward the normal's
        // lean gets out more easily) does it help: alone it made every case worse, and so did
        // 1.6 times it (docs/single-fiber-model.md, "The escape by entry offset, the walks'
        // absorption and the tilted boundary").
        let shift = (eta - 1.0) * alpha.sin();
        // Where η z − shift stays on the sphere. Total internal reflection needs no cut of its
        // own: the exit weights are 0 there, and with the tilt it sets in beyond |z| = 1/η for
        // light moving toward the scales' lean (cutting at 1/η instead put example-b's sin θ
        // marginals at 0.053–0.068 against 0.024–0.032).
        let (lo_f, hi_f) = ((-1.0f64).max((shift - 1.0) / eta), 1.0f64.min((shift + 1.0) / eta));
        let (lo, hi) = if mirrored { (-hi_f, -lo_f) } else { (lo_f, hi_f) };
        let mut this = Self { knots, grid: *grid, cdf: vec![0.0; 3 * (n + 2)], eta, shift, lo, hi, mirrored };
        for part in [BACK, FORWARD, LATER] {
            let mut total = this.accumulate(part);
            if !(total > 0.0 && total.is_finite()) {
                // Nothing of this part gets out (an opaque cortex: its energy is 0 then); a flat
                // density keeps it a density.
                this.knots[part * n..(part + 1) * n].iter_mut().for_each(|v| *v = 1.0);
                total = this.accumulate(part);
            }
            this.knots[part * n..(part + 1) * n].iter_mut().for_each(|v| *v /= total);
            this.cdf[part * (n + 2)..(part + 1) * (n + 2)].iter_mut().for_each(|c| *c /= total);
        }
        this
    }

    /// Bins of the medulla's profiles over z ∈ [−1, 1), one knot each.
    fn n(&self) -> usize {
        self.grid.n_theta_out
    }

    /// Fills a part's segment CDF from its knots and returns its total mass.
    fn accumulate(&mut self, part: usize) -> f64 {
        let n = self.n();
        let mut acc = 0.0;
        for s in 0..=n {
            acc += self.segment(part, s).map_or(0.0, |(lo, hi, va, vb)| 0.5 * (va + vb) * (hi - lo));
            self.cdf[part * (n + 2) + s + 1] = acc;
        }
        acc
    }

    /// Segment s ∈ [0, n] of a part's interpolant: [centre(s − 1), centre(s)] with the ends at ±1
    /// (constant there), cut to [lo, hi]: (lower z, upper z, density at each), or None.
    fn segment(&self, part: usize, s: usize) -> Option<(f64, f64, f64, f64)> {
        let n = self.n();
        let (a, b) = (if s == 0 { -1.0 } else { self.grid.theta_out_centre(s - 1) }, if s == n { 1.0 } else { self.grid.theta_out_centre(s) });
        let (lo, hi) = (a.max(self.lo), b.min(self.hi));
        if !(hi > lo) {
            return None;
        }
        let knots = &self.knots[part * n..(part + 1) * n];
        let (va, vb) = (knots[s.saturating_sub(1)], knots[s.min(n - 1)]);
        let at = |z: f64| va + (vb - va) * (z - a) / (b - a);
        Some((lo, hi, at(lo), at(hi)))
    }

    /// Every part's density in sin θ_i (w.r.t. cos θ_i dθ_i) at sin θ_i: one position on the
    /// knots for all three.
    fn densities(&self, sin_i: f64) -> [f64; 3] {
        let z = (sin_i + self.shift) / self.eta;
        let z = if self.mirrored { -z } else { z };
        if !(z >= self.lo && z <= self.hi) {
            return [0.0; 3];
        }
        let n = self.n();
        // Position in knot units: knot k sits at its bin's centre; constant beyond the outer two.
        let x = ((z + 1.0) * 0.5 * n as f64 - 0.5).clamp(0.0, (n - 1) as f64);
        let k = (x.floor() as usize).min(n - 2);
        let t = x - k as f64;
        std::array::from_fn(|part| {
            let v = &self.knots[part * n + k..part * n + k + 2];
            (v[0] + t * (v[1] - v[0])) / self.eta
        })
    }

    /// M of both parts at (sin θ_i, φ): the first walk's light, and the light that scattered again
    /// (the same at every φ).
    pub(super) fn both(&self, sin_i: f64, phi: f64) -> (f64, f64) {
        let [back, fwd, later] = self.densities(sin_i);
        let w = w_back(phi);
        (w * back + (1.0 - w) * fwd, later)
    }

    /// M of the first walk's light at relative azimuth φ.
    #[cfg(test)]
    pub(super) fn first(&self, sin_i: f64, phi: f64) -> f64 {
        self.both(sin_i, phi).0
    }

    /// M of the light that scattered again.
    #[cfg(test)]
    pub(super) fn later(&self, sin_i: f64) -> f64 {
        self.both(sin_i, 0.0).1
    }

    /// Draws sin θ_i from [`Self::first`] at φ with one uniform.
    pub(super) fn sample_first(&self, u: f64, phi: f64) -> f64 {
        let w = w_back(phi);
        match choose(&[w, 1.0 - w], u) {
            Some((0, u, _)) => self.sample_part(BACK, u),
            Some((_, u, _)) => self.sample_part(FORWARD, u),
            None => self.sample_part(FORWARD, u),
        }
    }

    /// Draws sin θ_i from [`Self::later`].
    pub(super) fn sample_later(&self, u: f64) -> f64 {
        self.sample_part(LATER, u)
    }

    fn sample_part(&self, part: usize, u: f64) -> f64 {
        let n = self.n();
        let cdf = &self.cdf[part * (n + 2)..(part + 1) * (n + 2)];
        let target = u * cdf[n + 1];
        // The segment whose cumulative mass passes the target (it holds mass); u → 1 rounding can
        // land on the total, then step back to the last segment with mass.
        let mut s = (cdf.partition_point(|&c| c <= target).max(1) - 1).min(n);
        while s > 0 && !(cdf[s + 1] > cdf[s]) {
            s -= 1;
        }
        let Some((lo, hi, va, vb)) = self.segment(part, s) else { return 0.0 };
        let rem = (target.min(cdf[s + 1]) - cdf[s]) / (hi - lo);
        let x = invert_linear_segment(va, vb, rem.clamp(0.0, 0.5 * (va + vb)));
        let z = (lo + x * (hi - lo)).clamp(lo, hi);
        let z = if self.mirrored { -z } else { z };
        off_the_poles(self.eta * z - self.shift)
    }
}
#[cfg(test)]
mod tests {
    use super::super::quadrature::Quadrature;
    use super::*;
    use crate::sampling::Rng;
    use crate::{FiberParams, Rgb};

    /// Parameter sets whose scattered light leaves differently: the presets, an index barely above
    /// 1 (everything gets out at once), a large one (only |z| < 1/3 does), an opaque cortex (nothing
    /// gets out: the flat fallback) and a medulla filling the fiber.
    fn materials() -> Vec<(String, FiberParams)> {
        let base = FiberParams::preset("red-fox").unwrap();
        let mut out: Vec<_> = crate::params::PRESET_NAMES.iter().map(|n| (n.to_string(), FiberParams::preset(n).unwrap())).collect();
        out.push(("η 1.0001".into(), FiberParams { eta: 1.0001, ..base }));
        out.push(("η 3".into(), FiberParams { eta: 3.0, ..base }));
        out.push(("opaque cortex".into(), FiberParams { sigma_ca: Rgb::splat(1e4), ..base }));
        out.push(("κ → 1".into(), FiberParams { kappa: 0.999, ..base }));
        out
    }

    /// Checks that `density` integrates to 1 over sin θ_i and that `draw` samples it, on 40 bins.
    fn check(what: &str, density: impl Fn(f64) -> f64, mut draw: impl FnMut() -> f64) {
        let n = 20_000;
        let total: f64 = (0..n).map(|k| density(-1.0 + (k as f64 + 0.5) * 2.0 / n as f64) * 2.0 / n as f64).sum();
        assert!((total - 1.0).abs() < 1e-3, "{what}: ∫ M = {total}");
        let (bins, draws) = (40, 40_000);
        let mut hist = vec![0.0; bins];
        for _ in 0..draws {
            let s = draw();
            assert!(s.is_finite() && s.abs() < 1.0, "{what}: sample {s}");
            assert!(density(s) > 0.0, "{what}: sample {s} where the density is 0");
            hist[(((s + 1.0) * 0.5 * bins as f64) as usize).min(bins - 1)] += 1.0 / draws as f64;
        }
        for (b, &h) in hist.iter().enumerate() {
            let m = 500;
            let expected: f64 = (0..m).map(|k| density(-1.0 + (b as f64 + (k as f64 + 0.5) / m as f64) * 2.0 / bins as f64)).sum::<f64>() / m as f64 * 2.0 / bins as f64;
            let tol = 5.0 * (expected / draws as f64).sqrt() + 1e-3;
            assert!((h - expected).abs() < tol, "{what}, bin {b}: sampled {h}, density {expected}");
        }
    }

    #[test]
    fn both_parts_are_densities_and_sampled_exactly() {
        let mut rng = Rng::new(5);
        for (name, p) in materials() {
            let q = Quadrature::with_profiles(p, MedullaProfiles::embedded());
            for theta_o in [-1.2f64, -0.3, 0.0, 0.5, std::f64::consts::FRAC_PI_2] {
                let lat = q.scattered_latitudes(theta_o.sin()).unwrap();
                for phi in [0.0, 1.3, PI] {
                    check(&format!("{name} θ_o {theta_o} φ {phi}, first walk"), |s| lat.first(s, phi), || lat.sample_first(rng.uniform(), phi));
                }
                check(&format!("{name} θ_o {theta_o}, scattered again"), |s| lat.later(s), || lat.sample_later(rng.uniform()));
            }
        }
    }

    #[test]
    fn an_index_matched_clear_cortex_lets_the_walks_latitudes_out_as_they_are() {
        // η → 1 and no cortex absorption: nothing is reflected at the boundary and nothing
        // absorbed on the way, so every exit gets out at once, unrefracted: at the profile's bin
        // centres the first walk's latitudes are the medulla tables' own profile, up to the one
        // factor that normalises the interpolant between them.
        let p = FiberParams { eta: 1.0 + 1e-9, sigma_ca: Rgb::ZERO, ..FiberParams::preset("red-fox").unwrap() };
        let q = Quadrature::with_profiles(p, MedullaProfiles::embedded());
        let n = q.profiles().grid().n_theta_out;
        for theta_o in [-0.7f64, 0.0, 0.4] {
            let lat = q.scattered_latitudes(theta_o.sin()).unwrap();
            let corners = q.profiles().longitudinal_corners(q.optical_radius(theta_o.sin()), p.g, (theta_o.sin() / p.eta).asin());
            for phi in [0.0, 2.0] {
                let ratios: Vec<f64> = (0..n)
                    .map(|k| -1.0 + (k as f64 + 0.5) * 2.0 / n as f64)
                    .filter_map(|s| {
                        let table = q.profiles().longitudinal_pdf(&corners, s, w_back(phi));
                        (table > 1e-3).then(|| lat.first(s, phi) / table)
                    })
                    .collect();
                let first = ratios[0];
                assert!((first - 1.0).abs() < 0.03, "θ_o {theta_o} φ {phi}: normalisation {first}");
                assert!(ratios.iter().all(|r| (r - first).abs() < 1e-6), "θ_o {theta_o} φ {phi}: {ratios:?}");
            }
        }
    }

    #[test]
    fn light_the_boundary_reflects_entirely_does_not_leave_at_its_latitude() {
        // A large index reflects every exit with η z ≥ 1, so only |z| < 1/3 gets out: stretched
        // by η = 3 it covers all of sin θ_i; at η = 1.55 the first walk's latitudes fall to 0
        // toward the poles' bins past 1/η and both parts stay on the sphere.
        for eta in [1.55, 3.0] {
            let p = FiberParams { eta, ..FiberParams::preset("light").unwrap() };
            let q = Quadrature::with_profiles(p, MedullaProfiles::embedded());
            let lat = q.scattered_latitudes(0.0).unwrap();
            for s in [-0.999, -0.5, 0.0, 0.5, 0.999] {
                assert!(lat.first(s, 0.0).is_finite() && lat.later(s).is_finite(), "η {eta} sin θ_i {s}");
            }
            assert!(lat.first(0.0, 0.0) > lat.first(0.999, 0.0), "η {eta}: {} at the equator, {} at the pole", lat.first(0.0, 0.0), lat.first(0.999, 0.0));
        }
    }
}
