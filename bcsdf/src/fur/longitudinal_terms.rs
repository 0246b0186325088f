//! The longitudinal half of every lobe for one conditioning direction: M_R (a cone whose width
//! follows φ), M_TT, M_TRT, the medulla's tabulated M for TT^s and TRT^s, and the residual's.
//!
//! None of them depends on the offset h, so the quadrature frame and the tabulated frame share
//! this one implementation: the tables replace only the h-integrated azimuthal terms.

use super::LOBE_COUNT;
use crate::longitudinal::{LobeWidth, Longitudinal, fur_lobe_width, r_cone_sin, r_lobe_width};
use crate::math::PI;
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
    /// Medulla longitudinal profile lookup (None without a medulla).
    cm: Option<LongitudinalCorners>,
}

impl LongitudinalTerms {
    /// `optical_radius` is the medulla's projected optical radius κ·σ′_m,s at this θ_o.
    pub(super) fn new(
        shape: &LongitudinalShape,
        p: &FiberParams,
        profiles: &MedullaProfiles,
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
            cm: p.has_medulla().then(|| profiles.longitudinal_corners(optical_radius, p.g, (sin_o / p.eta).asin())),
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
    pub(super) fn eval(&self, profiles: &MedullaProfiles, sin_i: f64, cos_i: f64, phi: f64) -> [f64; LOBE_COUNT] {
        let m_s = self.cm.as_ref().map_or(0.0, |c| profiles.longitudinal_pdf(c, sin_i, Self::w_back(phi)));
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
    pub(super) fn sample(&self, profiles: &MedullaProfiles, lobe: Lobe, phi: f64, u1: f64, u2: f64) -> Option<f64> {
        Some(match lobe {
            Lobe::R => self.m_r(phi).sample(u1, u2),
            Lobe::TT => self.m_tt.sample(u1, u2),
            Lobe::TRT => self.m_trt.sample(u1, u2),
            Lobe::TTs | Lobe::TRTs => profiles.sample_longitudinal(self.cm.as_ref()?, u1, Self::w_back(phi)),
            Lobe::Residual => self.m_res.sample(u1, u2),
        })
    }
}
