//! What the tabulated and the quadrature frame share about directions: the fiber-frame angles of
//! the conditioning direction, relative azimuths, and the direction-level API written once over
//! a frame's per-lobe evaluation.

use super::{LOBE_COUNT, LobeBreakdown};
use crate::math::safe_sqrt;
use crate::{Rgb, Vec3};

/// The conditioning direction in the fiber frame (tangent +x): sin θ_o, cos θ_o and its azimuth
/// as a unit vector (cos φ_o, sin φ_o), so that relative azimuths need one atan2 and no wrap.
#[derive(Clone, Copy, Debug)]
pub(super) struct Conditioning {
    pub(super) sin_o: f64,
    pub(super) cos_o: f64,
    azimuth: (f64, f64),
}

impl Conditioning {
    /// φ_o = 0 at the poles; a non-finite `wo` is taken as the normal direction (θ_o = 0).
    pub(super) fn of(wo: Vec3) -> Self {
        if !wo.is_finite() {
            return Self { sin_o: 0.0, cos_o: 1.0, azimuth: (1.0, 0.0) };
        }
        let s = wo.x.clamp(-1.0, 1.0);
        let r = wo.y.hypot(wo.z);
        Self { sin_o: s, cos_o: safe_sqrt(1.0 - s * s), azimuth: if r > 0.0 { (wo.y / r, wo.z / r) } else { (1.0, 0.0) } }
    }

    /// (sin θ_i, cos θ_i, φ_i − φ_o ∈ (−π, π]) of a finite `wi`, from the azimuths' dot and cross
    /// products.
    pub(super) fn relative(&self, wi: Vec3) -> Option<(f64, f64, f64)> {
        if !wi.is_finite() {
            return None;
        }
        let s = wi.x.clamp(-1.0, 1.0);
        let (c_o, s_o) = self.azimuth;
        Some((s, safe_sqrt(1.0 - s * s), (wi.z * c_o - wi.y * s_o).atan2(wi.y * c_o + wi.z * s_o)))
    }

    /// The direction at (θ_i, relative azimuth φ): the inverse of [`Self::relative`].
    pub(super) fn direction(&self, sin_i: f64, cos_i: f64, phi: f64) -> Vec3 {
        let (sp, cp) = phi.sin_cos();
        let (c_o, s_o) = self.azimuth;
        Vec3::new(sin_i, cos_i * (cp * c_o - sp * s_o), cos_i * (sp * c_o + cp * s_o))
    }
}

/// A frame's per-lobe evaluation at (θ_i, φ), from which the direction-level API follows.
pub(super) trait LobeSum {
    fn conditioning(&self) -> &Conditioning;
    /// Per-lobe `S · cos θ_i` (per channel) and the pdf at relative azimuth `phi`.
    fn evaluate(&self, sin_i: f64, cos_i: f64, phi: f64) -> ([Rgb; LOBE_COUNT], f64);
    fn energies(&self) -> [Rgb; LOBE_COUNT];
}

pub(super) fn lobes<F: LobeSum>(f: &F, wi: Vec3) -> LobeBreakdown {
    let value = f.conditioning().relative(wi).map_or([Rgb::ZERO; LOBE_COUNT], |(s, c, phi)| f.evaluate(s, c, phi).0);
    LobeBreakdown { value, energy: f.energies() }
}

pub(super) fn eval_pdf<F: LobeSum>(f: &F, wi: Vec3) -> (Rgb, f64) {
    match f.conditioning().relative(wi) {
        Some((s, c, phi)) => {
            let (v, pdf) = f.evaluate(s, c, phi);
            (v.iter().fold(Rgb::ZERO, |a, &b| a + b), pdf)
        }
        None => (Rgb::ZERO, 0.0),
    }
}
