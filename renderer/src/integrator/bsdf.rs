//! The BSDF at a path vertex: Lambert, the single fiber, or the aggregated BCSDF with the
//! network's outputs, each in the frame of the hit.

use super::counters::Counters;
use super::settings::MeasureSwitches;
use crate::material::Material;
use crate::network::Outputs;
use crate::scene::{Hit, HitKind, Scene};
use bcsdf::aggregated::AggregatedFrame;
use bcsdf::math::{PI, TAU};
use bcsdf::sampling::Rng;
use bcsdf::{FurFrame, Rgb, Vec3};

/// Shading at one vertex (a stack value per vertex: boxing the large variant would allocate).
#[allow(clippy::large_enum_variant)]
pub(super) enum Bsdf<'a> {
    Lambert { albedo: Rgb, n: Vec3 },
    /// The fur BCSDF prepared once for this vertex's `wo` (eval, pdf and sample reuse it).
    Fur { f: FurFrame<'a>, u: Vec3, y: Vec3, z: Vec3 },
    /// The aggregated BCSDF prepared for this vertex (network outputs at θ_i of `wo`).
    Agg { f: AggregatedFrame<'a>, u: Vec3, y: Vec3, z: Vec3 },
}

impl Bsdf<'_> {
    pub(super) fn local(u: Vec3, y: Vec3, z: Vec3, w: Vec3) -> Vec3 {
        Vec3::new(w.dot(u), w.dot(y), w.dot(z))
    }
    /// f · cos (for fibers, the BCSDF's own cosine) and the solid-angle pdf of sampling `wi`.
    pub(super) fn eval_pdf(&self, wi: Vec3) -> (Rgb, f64) {
        match self {
            Bsdf::Lambert { albedo, n } => {
                let c = n.dot(wi);
                if c <= 0.0 { (Rgb::ZERO, 0.0) } else { (*albedo * (c / PI), c / PI) }
            }
            Bsdf::Fur { f, u, y, z } => {
                f.eval_pdf(Self::local(*u, *y, *z, wi))
            }
            Bsdf::Agg { f, u, y, z } => f.eval_pdf(Self::local(*u, *y, *z, wi)),
        }
    }
    /// (wi, weight = f·cos/pdf, pdf).
    pub(super) fn sample(&self, rng: &mut Rng) -> Option<(Vec3, Rgb, f64)> {
        match self {
            Bsdf::Lambert { albedo, n } => {
                let (u0, u1) = (rng.uniform(), rng.uniform());
                let r = u0.sqrt();
                let phi = TAU * u1;
                let (t, b) = n.orthonormal_basis();
                let cz = (1.0 - u0).max(0.0).sqrt();
                let wi = (t * (r * phi.cos()) + b * (r * phi.sin()) + *n * cz).normalized();
                let c = n.dot(wi);
                if c <= 0.0 {
                    return None;
                }
                Some((wi, *albedo, c / PI))
            }
            Bsdf::Fur { f, u, y, z } => Self::world_sample(f.sample(rng.uniform4())?, *u, *y, *z),
            Bsdf::Agg { f, u, y, z } => Self::world_sample(f.sample(rng.uniform4())?, *u, *y, *z),
        }
    }
    /// A fiber-frame sample as (world wi, weight, pdf); None for a zero or non-finite pdf.
    fn world_sample(s: bcsdf::BcsdfSample, u: Vec3, y: Vec3, z: Vec3) -> Option<(Vec3, Rgb, f64)> {
        if !(s.pdf > 0.0) || !s.pdf.is_finite() {
            return None;
        }
        let wi = (u * s.wi.x + y * s.wi.y + z * s.wi.z).normalized();
        Some((wi, s.weight(), s.pdf))
    }
}

/// What an aggregated hit is: its strand's fiber count N, density ρ and direct transmission
/// A_d (N = 1, A_d = 0 for single fibers and for methods without the network).
#[derive(Clone, Copy, Debug)]
pub(super) struct Bundle {
    pub n_fibers: u32,
    pub rho: f64,
    pub a_d: f64,
}

impl Bundle {
    pub(super) fn of(scene: &Scene, hit: &Hit, network: bool) -> Bundle {
        match hit.kind {
            HitKind::Fiber { strand, .. } if network => {
                let (n, rho) = scene.aggregate_of(strand, hit.prim);
                Bundle { n_fibers: n, rho, a_d: scene.direct_of(hit.prim) }
            }
            _ => Bundle { n_fibers: 1, rho: 1.0, a_d: 0.0 },
        }
    }
}

/// The BSDF at `hit` seen from `wo`: aggregated strands (N > 1) get the aggregated BCSDF with
/// the network's outputs at θ_i of `wo` (the single fiber if the network refuses), everything
/// else its material's own model. The direct part of the aggregated BCSDF is left out: the path
/// decided it already (a null collision).
pub(super) fn at_hit<'a>(scene: &'a Scene, hit: &Hit, wo: Vec3, bundle: Bundle, network: bool, measure: &MeasureSwitches, c: &mut Counters) -> Bsdf<'a> {
    match &scene.materials()[hit.material as usize] {
        Material::Lambert(a) => Bsdf::Lambert { albedo: *a, n: if hit.n.dot(wo) < 0.0 { -hit.n } else { hit.n } },
        Material::Fur(f) => {
            let (y, z) = hit.n.orthonormal_basis();
            let wo_local = Bsdf::local(hit.n, y, z, wo);
            // N = 1 is the single fiber: no network call (unless measuring that skip).
            let outputs = if bundle.n_fibers > 1 || (network && measure.network_at_n1 && matches!(hit.kind, HitKind::Fiber { .. })) {
                // θ_i of the conditioning direction (the network input).
                let theta = wo_local.x.clamp(-1.0, 1.0).asin();
                let theta = if theta.is_finite() { theta } else { 0.0 };
                match scene.network().outputs(f, hit.material, bundle.n_fibers, bundle.rho, theta) {
                    Outputs::Table(o) => {
                        c.table_lookups += 1;
                        Some(o)
                    }
                    Outputs::Network(o) => Some(o),
                    Outputs::Refused => {
                        c.inference_errors += 1;
                        None
                    }
                }
            } else {
                None
            };
            match outputs {
                Some(o) => {
                    c.network_calls += 1;
                    // Borrows the material's fiber model: no per-hit copy. Repaired against the
                    // real A_d; the direct part was decided by the path.
                    let frame = AggregatedFrame::scattering(f, bundle.a_d, wo_local, &o);
                    let r = frame.repairs();
                    c.repaired_range_hits += (r.clamped + r.non_finite > 0) as u64;
                    c.repaired_energy_hits += (r.energy_scaled > 0) as u64;
                    Bsdf::Agg { f: frame, u: hit.n, y, z }
                }
                None => Bsdf::Fur { f: f.prepare(wo_local), u: hit.n, y, z },
            }
        }
    }
}
