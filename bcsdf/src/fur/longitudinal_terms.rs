//! The longitudinal half of the unscattered lobes and the residual for one conditioning
//! direction: M_R (a cone whose width follows φ), M_TT, M_TRT and the residual's. (The scattered
//! lobes' is [`super::scattered_latitudes`].)
//!
//! Only R's depends on the offset h (each node's reflection leaves a little off the cone,
//! [`LongitudinalTerms::m_r`]), so the quadrature frame and the tabulated frame share this one
//! implementation: the tables replace the h-integrated azimuthal terms and hold R's offset per φ
//! point.

use super::LOBE_COUNT;
use crate::longitudinal::{LobeWidth, Longitudinal, fur_lobe_width, r_cone_sin, r_lobe_width};
use crate::math::safe_sqrt;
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

/// The sines of the TT and TRT cone centres by Marschner's shifts, −θ_o − α and −θ_o − 3α: what
/// the paths through the tilted facets move them from ([`LongitudinalTerms::new`]).
pub(super) fn marschner_centres(shape: &LongitudinalShape, sin_o: f64, cos_o: f64) -> [f64; 2] {
    // sin(−θ_o − x) for x = α, 3α.
    let centre = |(sin_x, cos_x): (f64, f64)| -(sin_o * cos_x + cos_o * sin_x);
    [centre(shape.alpha), centre(shape.alpha3)]
}

impl LongitudinalTerms {
    /// The lobes at θ_o, with the TT and TRT cone centres moved by `offsets` (in sine) from
    /// Marschner's shifts. The offsets are where the quadrature's paths through the tilted facets
    /// leave, energy-weighted over the offset h: the two facets a TT path crosses form a prism,
    /// which bends it by several times α at steep incidence (TT of `example-b` leaves at 45.7°
    /// for light from −60°, where −θ_o − α is 54.5°), while over h the exit latitude spreads by a
    /// tenth of β_m or less, so one centre per θ_o keeps the lobes separable
    /// (docs/single-fiber-model.md, "The exit latitudes of R, TT and TRT").
    pub(super) fn new(shape: &LongitudinalShape, sin_o: f64, cos_o: f64, offsets: [f64; 2]) -> Self {
        let [tt, trt] = marschner_centres(shape, sin_o, cos_o);
        Self {
            sin_o,
            cos_o,
            alpha: shape.alpha,
            beta_m: shape.beta_m,
            m_tt: Longitudinal::with_width(tt + offsets[0], shape.tt),
            m_trt: Longitudinal::with_width(trt + offsets[1], shape.trt),
            m_res: Longitudinal::with_width(-sin_o, shape.res),
        }
    }

    /// The R lobe's longitudinal shape at relative azimuth φ: a cone centred at θ_cone(φ), moved
    /// by `offset` = [mean, spread] (in sine; the spread widens it), narrowing toward φ = ±π.
    /// Each quadrature node's reflection leaves at a latitude `offset` off the cone at its own
    /// exit azimuth (the tilted facets turn its azimuth away from −2γ, which the cone assumes;
    /// `example-b` at −60°: 0.89 against 0.88 at h = 0.9), and its lobe keeps that offset along
    /// the cone, as the physical-fiber comparison's blur does (`simulator::fiber::blur`).
    pub(super) fn m_r(&self, phi: f64, [offset, spread]: [f64; 2]) -> Longitudinal {
        let c = (0.5 * phi).cos();
        let centre = (r_cone_sin(self.sin_o, self.cos_o, self.alpha, c) + offset).clamp(-1.0, 1.0);
        let width = r_lobe_width(self.beta_m, c);
        // A spread in sine is one of spread / cos θ_c in latitude (capped at a radian near the poles).
        let width = if spread > 0.0 { width.hypot((spread / safe_sqrt(1.0 - centre * centre)).min(1.0)) } else { width };
        Longitudinal::new(centre, width)
    }

    /// M of every lobe at (θ_i, φ), in [`Lobe::ALL`] order; each is a density in θ_i (w.r.t.
    /// cos θ_i dθ_i) for every φ. The scattered lobes' entries are 0: their latitudes depend on
    /// the light's history ([`super::scattered_latitudes`]), which the frames hold per table row.
    /// `r_offset` moves R's cone ([`Self::m_r`]).
    pub(super) fn eval(&self, sin_i: f64, cos_i: f64, phi: f64, r_offset: [f64; 2]) -> [f64; LOBE_COUNT] {
        [self.m_r(phi, r_offset).eval(sin_i, cos_i), self.m_tt.eval(sin_i, cos_i), self.m_trt.eval(sin_i, cos_i), 0.0, 0.0, self.m_res.eval(sin_i, cos_i)]
    }

    /// Draws sin θ_i for `lobe` at relative azimuth φ from two uniforms; None for the scattered
    /// lobes (drawn from [`super::scattered_latitudes::ScatteredLatitudes`]).
    pub(super) fn sample(&self, lobe: Lobe, phi: f64, u1: f64, u2: f64, r_offset: [f64; 2]) -> Option<f64> {
        Some(match lobe {
            Lobe::R => self.m_r(phi, r_offset).sample(u1, u2),
            Lobe::TT => self.m_tt.sample(u1, u2),
            Lobe::TRT => self.m_trt.sample(u1, u2),
            Lobe::TTs | Lobe::TRTs => return None,
            Lobe::Residual => self.m_res.sample(u1, u2),
        })
    }
}
