//! The longitudinal half of the unscattered lobes and the residual for one conditioning
//! direction: M_R (a cone whose width follows φ), M_TT, M_TRT and the residual's. (The scattered
//! lobes' is [`super::scattered_latitudes`].)
//!
//! None of them depends on the offset h, so the quadrature frame and the tabulated frame share
//! this one implementation: the tables replace only the h-integrated azimuthal terms.

use super::LOBE_COUNT;
use crate::longitudinal::{LobeWidth, Longitudinal, fur_lobe_width, r_cone_sin, r_lobe_width};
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
}

impl LongitudinalTerms {
    pub(super) fn new(shape: &LongitudinalShape, sin_o: f64, cos_o: f64) -> Self {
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
        }
    }

    /// The R lobe's longitudinal shape: a cone centred at θ_cone(φ), narrowing toward φ = ±π.
    fn m_r(&self, phi: f64) -> Longitudinal {
        let c = (0.5 * phi).cos();
        Longitudinal::new(r_cone_sin(self.sin_o, self.cos_o, self.alpha, c), r_lobe_width(self.beta_m, c))
    }

    /// M of every lobe at (θ_i, φ), in [`Lobe::ALL`] order; each is a density in θ_i (w.r.t.
    /// cos θ_i dθ_i) for every φ. The scattered lobes' entries are 0: their latitudes depend on
    /// the light's history ([`super::scattered_latitudes`]), which the frames hold per table row.
    pub(super) fn eval(&self, sin_i: f64, cos_i: f64, phi: f64) -> [f64; LOBE_COUNT] {
        [self.m_r(phi).eval(sin_i, cos_i), self.m_tt.eval(sin_i, cos_i), self.m_trt.eval(sin_i, cos_i), 0.0, 0.0, self.m_res.eval(sin_i, cos_i)]
    }

    /// Draws sin θ_i for `lobe` at relative azimuth φ from two uniforms; None for the scattered
    /// lobes (drawn from [`super::scattered_latitudes::ScatteredLatitudes`]).
    pub(super) fn sample(&self, lobe: Lobe, phi: f64, u1: f64, u2: f64) -> Option<f64> {
        Some(match lobe {
            Lobe::R => self.m_r(phi).sample(u1, u2),
            Lobe::TT => self.m_tt.sample(u1, u2),
            Lobe::TRT => self.m_trt.sample(u1, u2),
            Lobe::TTs | Lobe::TRTs => return None,
            Lobe::Residual => self.m_res.sample(u1, u2),
        })
    }
}
