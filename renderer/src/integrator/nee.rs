//! Next-event estimation: one light sample per vertex, its shadow ray, and the transmittance
//! of aggregated strands that the shadow ray crosses.

use super::bsdf::Bsdf;
use super::counters::Counters;
use super::mis::power_heuristic;
use super::settings::MeasureSwitches;
use crate::geometry::Ray;
use crate::lod::ConeState;
use crate::scene::{Crossing, Hit, HitKind, Line, Scene, Skip};
use bcsdf::sampling::Rng;
use bcsdf::{Rgb, Vec3};

/// Where a shadow ray leaves from and what it must not re-hit.
pub(super) struct ShadowOrigin<'a> {
    pub spawn_skip: Skip,
    pub cone: ConeState,
    pub origin: &'a dyn Fn(Vec3) -> Vec3,
}

/// The NEE contribution `beta · f · L_e · (visibility · w / pdf)` of one light sample at `hit`
/// (MIS-weighted against BSDF sampling with the power heuristic; delta lights unweighted), or
/// None when the sample contributes nothing.
#[allow(clippy::too_many_arguments)]
pub(super) fn next_event(scene: &Scene, hit: &Hit, bsdf: &Bsdf, beta: Rgb, from: &ShadowOrigin, network: bool, measure: &MeasureSwitches, rng: &mut Rng, c: &mut Counters) -> Option<Rgb> {
    let lights = scene.lights();
    let li_index = lights.choose(rng.uniform());
    let p_sel = lights.prob(li_index);
    let (u0, u1) = (rng.uniform(), rng.uniform());
    let ls = lights.sample(li_index, hit.p, u0, u1)?;
    if ls.radiance.is_black() {
        return None;
    }
    let (f, bpdf) = bsdf.eval_pdf(ls.wi);
    if f.is_black() {
        return None;
    }
    c.shadow_rays += 1;
    let sray = Ray::new((from.origin)(ls.wi), ls.wi);
    let tmax = if ls.dist.is_finite() { ls.dist * (1.0 - 1e-9) } else { f64::INFINITY };
    let visible = if network && measure.shadow_stepped {
        transmittance_stepped(scene, &sray, tmax, &from.spawn_skip, from.cone, rng)
    } else if network {
        transmittance(scene, &sray, tmax, &from.spawn_skip, from.cone, rng)
    } else if measure.shadow_closest {
        let blocked = scene.intersect_cone(&sray, &from.spawn_skip, from.cone).is_some_and(|h| h.t < tmax && !matches!(h.kind, HitKind::Light(_)));
        if blocked { 0.0 } else { 1.0 }
    } else if scene.occluded_cone(&sray, tmax, &from.spawn_skip, from.cone) {
        0.0
    } else {
        1.0
    };
    if !(visible > 0.0) {
        return None;
    }
    let lpdf = p_sel * ls.pdf;
    let w = if ls.delta { 1.0 } else { power_heuristic(lpdf, bpdf) };
    Some(beta * f * ls.radiance * (visible * w / lpdf))
}

/// An estimate (0 or 1) of the fraction of light that crosses `ray` up to `tmax`: 0 at an opaque
/// hit, else the product of the pass probabilities of the aggregated strands' walls the ray meets
/// (A_d at an entry, A_d^c at a partial crossing, 1 at a far wall: [`crate::scene::Line`]; their
/// direct transport, see [`super::trace`]), by delta tracking. One any-hit walk per BVH
/// ([`Scene::transmittance_walk`]), so only the methods with aggregated strands need it;
/// [`transmittance_stepped`] is the same estimate by one closest-hit query per wall, kept to
/// measure what the walk saves (renderer README, "Cost of a path vertex").
pub fn transmittance(scene: &Scene, ray: &Ray, tmax: f64, skip: &Skip, cone: ConeState, rng: &mut Rng) -> f64 {
    scene.transmittance_walk(ray, tmax, skip, cone, rng)
}

/// [`transmittance`] by closest-hit steps from wall to wall, in order, as a path meets them
/// (`--measure-shadow-stepped`): delta tracking ends at the first trial that fails.
pub fn transmittance_stepped(scene: &Scene, ray: &Ray, tmax: f64, skip: &Skip, cone: ConeState, rng: &mut Rng) -> f64 {
    let line = Line { ray: *ray, skip: *skip };
    let (mut travelled, mut last_stop) = (0.0, 0.0);
    let (mut r, mut sk, mut cn) = (*ray, *skip, cone);
    for _ in 0..MAX_LINE_STEPS {
        let Some(h) = scene.intersect_cone(&r, &sk, cn) else { return 1.0 };
        if travelled + h.t >= tmax || matches!(h.kind, HitKind::Light(_)) {
            return 1.0;
        }
        if !matches!(h.kind, HitKind::Fiber { .. }) {
            return 0.0;
        }
        let t = travelled + h.t;
        let p = match scene.crossing_at(&line, &h, t) {
            Crossing::Opaque => return 0.0,
            Crossing::Skipped | Crossing::Inside => None,
            Crossing::Pass(p) => Some(p),
            Crossing::Partial { a_d, radius, along } => Some(Crossing::partial_pass(a_d, radius, along, t, last_stop)),
        };
        if let Some(p) = p {
            if rng.uniform() >= p {
                return 0.0;
            }
            last_stop = t;
        }
        travelled = t;
        cn = ConeState { path_len: cn.path_len + h.t, floor: cn.floor.max(h.level) };
        sk = Skip { prim: h.prim, ..Skip::NONE };
        r = Ray::new(h.p, r.d);
    }
    // A line that meets this many walls is inside a degenerate tangle of coincident ones: call it
    // blocked rather than loop on.
    0.0
}

/// The most walls a stepped shadow ray may step through.
const MAX_LINE_STEPS: usize = 100_000;
