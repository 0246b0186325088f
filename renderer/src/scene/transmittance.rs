//! Shadow rays through aggregated strands: every root of the ray decided in one any-hit
//! traversal per BVH, in whatever order the traversal meets them.
//!
//! The estimate is delta tracking over the aggregates the ray crosses: each root lets the ray
//! through with the probability its line rules give ([`super::line`]: A_d at an entry, A_d^c at
//! a partial crossing, 1 at a far wall), anything opaque stops it, so the estimate is 1 or 0 and
//! its mean is the product of the roots' pass probabilities. Only the partial crossings depend
//! on other roots (the distance from the previous stop), so the walk is an occlusion query whose
//! primitives are opaque with their probabilities: it stops at the first trial that fails, where
//! an ordered walk must find every root up to it, and keeps the partial crossings aside to decide
//! them in order once every nearer wall has passed. Each root's trial is a hash of the walk's
//! seed and the root's distance ([`super::line::root_trial`]), so a backend that reports a
//! primitive more than once (Embree calls its filter per hit) decides it the same way each
//! time, and the estimate depends neither on the traversal's order nor on the primitives' ids.
//!
//! With `lod`, each asset's level is chosen once per walk from the cone state at the walk's
//! origin (a path chooses again after every pass-through).

use super::line::{Line, LineStops};
use super::query::Prim;
use super::{Scene, Skip, PLANE_BASE};
use crate::geometry::Ray;
use crate::light::Light;
use crate::lod::ConeState;
use bcsdf::sampling::Rng;

impl Scene {
    /// One estimate (0 or 1) of the fraction of light that crosses `ray` up to `tmax` through
    /// aggregated strands (see the module docs). Emitting spheres do not block: the walk ends at
    /// the nearest one.
    pub fn transmittance_walk(&self, ray: &Ray, tmax: f64, skip: &Skip, cone: ConeState, rng: &mut Rng) -> f64 {
        for (i, (pl, _)) in self.surfaces.planes.iter().enumerate() {
            if PLANE_BASE + i as u32 != skip.prim && pl.intersect(ray, 0.0, tmax).is_some() {
                return 0.0;
            }
        }
        let mut tmax = tmax;
        for l in self.lights.lights() {
            if let Light::Sphere { sphere, .. } = l {
                if let Some(t) = sphere.intersect(ray, 0.0, tmax) {
                    tmax = t;
                }
            }
        }
        let line = Line { ray: *ray, skip: *skip };
        let mut stops = LineStops::new(rng.next_u64());
        let mut blocks = |id: u32, level: Option<u8>| -> bool {
            let Prim::Segment(i) = self.prim(id) else { return self.test_prim(id, ray, tmax, skip).is_some() };
            let roots = self.line_roots(i, ray, skip, tmax);
            self.decide_roots(&line, &roots, i, || level.unwrap_or_else(|| self.scene_bvh_level(id)), &mut stops).is_some()
        };
        if self.bvh.any(ray, tmax, |id| blocks(id, None)) {
            return 0.0;
        }
        for a in self.levels.multi_level() {
            let Some((l, b)) = self.levels.level_bvh(a, ray, cone, tmax) else { continue };
            if b.any(ray, tmax, |id| blocks(id, Some(l as u8))) {
                return 0.0;
            }
        }
        // Every other wall passed: the partial crossings, in order, from their previous stops.
        if stops.first_failing_partial(tmax).is_some() { 0.0 } else { 1.0 }
    }
}
