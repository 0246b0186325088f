//! Ray queries on a built scene: closest hit and occlusion, with the `lod` level choice.

use super::line::{Line, LineStops};
use super::{Hit, HitKind, Scene, Skip, NO_PRIM, PLANE_BASE};
use crate::geometry::{v3, Ray};
use crate::light::Light;
use crate::lod::ConeState;

/// A primitive id (BVH id space, or `PLANE_BASE + i`) decoded into its array and index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Prim {
    Segment(usize),
    Triangle(usize),
    Sphere(usize),
    Plane(usize),
}

impl Scene {
    #[inline]
    pub(super) fn prim(&self, id: u32) -> Prim {
        let nseg = self.strands.segments.len() as u32;
        let ntri = self.surfaces.triangles.len() as u32;
        if id >= PLANE_BASE {
            Prim::Plane((id - PLANE_BASE) as usize)
        } else if id < nseg {
            Prim::Segment(id as usize)
        } else if id < nseg + ntri {
            Prim::Triangle((id - nseg) as usize)
        } else {
            Prim::Sphere((id - nseg - ntri) as usize)
        }
    }

    /// Tests primitive `id` (BVH id space).
    #[inline]
    pub fn test_prim(&self, id: u32, ray: &Ray, tmax: f64, skip: &Skip) -> Option<f64> {
        if id == skip.prim {
            return None;
        }
        match self.prim(id) {
            Prim::Segment(i) => {
                let h = self.strands.segments[i].intersect(ray, 0.0, tmax)?;
                if self.strands.seg_strand[i] == skip.strand && h.t < skip.strand_t {
                    return None;
                }
                Some(h.t)
            }
            Prim::Triangle(i) => self.surfaces.triangles[i].intersect(ray, 0.0, tmax),
            Prim::Sphere(i) => self.surfaces.spheres[i].intersect(ray, 0.0, tmax),
            Prim::Plane(i) => self.surfaces.planes[i].0.intersect(ray, 0.0, tmax),
        }
    }

    /// The `lod` level of primitive `id` of the scene's BVH: a fur segment there belongs to an
    /// asset with one built level (0 for everything else).
    pub(super) fn scene_bvh_level(&self, id: u32) -> u8 {
        if !self.levels.assets.is_empty() && (id as usize) < self.strands.segments.len() {
            let ai = self.fur_asset(self.strands.seg_strand[id as usize]);
            self.levels.assets[ai].single_level.unwrap_or(0)
        } else {
            0
        }
    }

    /// The [`Skip`] for rays leaving the fiber of `hit`.
    pub fn fiber_skip(&self, hit: &Hit) -> Skip {
        let HitKind::Fiber { strand, radius } = hit.kind else {
            return Skip { prim: hit.prim, ..Skip::NONE };
        };
        Skip { prim: hit.prim, strand, strand_t: 4.0 * radius as f64 }
    }

    /// Closest hit with geometry or an emitting sphere (a camera ray's level choice for `lod`).
    pub fn intersect(&self, ray: &Ray, skip: &Skip) -> Option<Hit> {
        self.intersect_cone(ray, skip, ConeState::default())
    }

    /// [`Self::intersect`] for a ray with cone state `cone` (the level choice of `lod`).
    pub fn intersect_cone(&self, ray: &Ray, skip: &Skip, cone: ConeState) -> Option<Hit> {
        self.closest_with(ray, skip, cone, |id, tm, _| self.test_prim(id, ray, tm, skip))
    }

    /// Where the light along `line` first interacts: the nearest wall whose trial fails (each
    /// aggregated strand's wall lets it through with its line rule's probability, decided by
    /// `root_trial` with the seed of `stops`), single fiber, surface or emitting sphere. This is delta
    /// tracking through the aggregates in one traversal: the trials are independent, so the
    /// nearest failing one is distributed as the first failure of trials made in order, and no
    /// ray is re-traced after a pass-through. Partial crossings, whose probability depends on
    /// the line's previous stop, are kept aside and decided in order before the hit found.
    /// `stops.passed` holds the walls passed (for the counters). The level choice of `lod` is
    /// made once, from `cone` at the line's origin.
    pub fn intersect_line(&self, line: &Line, cone: ConeState, stops: &mut LineStops) -> Option<Hit> {
        let ray = &line.ray;
        let test = |id: u32, tm: f64, level: Option<u8>| -> Option<f64> {
            let Prim::Segment(i) = self.prim(id) else { return self.test_prim(id, ray, tm, &line.skip) };
            let roots = self.line_roots(i, ray, &line.skip, tm);
            self.decide_roots(line, &roots, i, || level.unwrap_or_else(|| self.scene_bvh_level(id)), stops)
        };
        let hit = self.closest_with(ray, &line.skip, cone, test);
        match stops.first_failing_partial(hit.map_or(f64::INFINITY, |h| h.t)) {
            Some(r) => {
                let Prim::Segment(i) = self.prim(r.prim) else { unreachable!("partial crossings are segments") };
                Some(self.segment_hit(ray, r.prim, i, r.t, r.level))
            }
            None => hit,
        }
    }

    /// The closest hit of `ray` with the BVHs' primitives as `test` sees them (Some(t) for a hit
    /// nearer than its bound), then planes and emitting spheres.
    /// (`test` gets the level of the BVH, None for the scene's, whose level is per primitive.)
    fn closest_with(&self, ray: &Ray, skip: &Skip, cone: ConeState, mut test: impl FnMut(u32, f64, Option<u8>) -> Option<f64>) -> Option<Hit> {
        let mut tmax = f64::INFINITY;
        let mut best = self.bvh.closest(ray, &mut tmax, |id, tm| test(id, tm, None));
        let mut best_level = best.map_or(0, |id| self.scene_bvh_level(id));
        for a in self.levels.multi_level() {
            let Some((l, b)) = self.levels.level_bvh(a, ray, cone, tmax) else { continue };
            if let Some(id) = b.closest(ray, &mut tmax, |id, tm| test(id, tm, Some(l as u8))) {
                best = Some(id);
                best_level = l as u8;
            }
        }
        for (i, (pl, _)) in self.surfaces.planes.iter().enumerate() {
            let id = PLANE_BASE + i as u32;
            if id == skip.prim {
                continue;
            }
            if let Some(t) = pl.intersect(ray, 0.0, tmax) {
                tmax = t;
                best = Some(id);
            }
        }
        let mut light_hit = None;
        for (i, l) in self.lights.lights().iter().enumerate() {
            if let Light::Sphere { sphere, .. } = l {
                if let Some(t) = sphere.intersect(ray, 0.0, tmax) {
                    tmax = t;
                    light_hit = Some((i as u32, sphere.center));
                }
            }
        }
        let t = tmax;
        let p = ray.at(t);
        let surface = |n, material, prim| Hit { t, p, n, kind: HitKind::Surface, material, h: 0.0, prim, level: 0 };
        if let Some((li, centre)) = light_hit {
            return Some(Hit { kind: HitKind::Light(li), ..surface((p - centre).normalized(), 0, NO_PRIM) });
        }
        let id = best?;
        Some(match self.prim(id) {
            Prim::Plane(i) => {
                let (pl, m) = &self.surfaces.planes[i];
                surface(pl.normal, *m, id)
            }
            Prim::Segment(i) => self.segment_hit(ray, id, i, t, best_level),
            Prim::Triangle(i) => surface(self.surfaces.triangles[i].normal(), self.surfaces.tri_material[i], id),
            Prim::Sphere(i) => {
                let s = &self.surfaces.spheres[i];
                surface((p - s.center).normalized(), self.surfaces.sphere_material[i], id)
            }
        })
    }

    /// The hit of `ray` with segment `i` (primitive `id`) at distance `t`, found at `level`.
    fn segment_hit(&self, ray: &Ray, id: u32, i: usize, t: f64, level: u8) -> Hit {
        let seg = &self.strands.segments[i];
        // Re-run the exact test for the tangent (cheap: one primitive).
        let fh = seg.intersect_both(ray, 0.0, f64::INFINITY).into_iter().flatten().find(|h| (h.t - t).abs() <= 1e-9 * (1.0 + t));
        let tangent = fh.map_or_else(|| (v3(seg.p1) - v3(seg.p0)).normalized(), |h| h.tangent);
        let strand = self.strands.seg_strand[i];
        Hit {
            t,
            p: ray.at(t),
            n: tangent,
            kind: HitKind::Fiber { strand, radius: seg.r0.max(seg.r1) },
            material: self.fur_material(strand),
            h: fh.map_or(0.0, |h| h.h),
            prim: id,
            level,
        }
    }

    /// Whether anything blocks the ray before `tmax` (emitting spheres do not block).
    pub fn occluded(&self, ray: &Ray, tmax: f64, skip: &Skip) -> bool {
        self.occluded_cone(ray, tmax, skip, ConeState::default())
    }

    /// [`Self::occluded`] for a ray with cone state `cone` (the level choice of `lod`).
    pub fn occluded_cone(&self, ray: &Ray, tmax: f64, skip: &Skip, cone: ConeState) -> bool {
        for (i, (pl, _)) in self.surfaces.planes.iter().enumerate() {
            if PLANE_BASE + i as u32 != skip.prim && pl.intersect(ray, 0.0, tmax).is_some() {
                return true;
            }
        }
        if self.bvh.any(ray, tmax, |id| self.test_prim(id, ray, tmax, skip).is_some()) {
            return true;
        }
        for a in self.levels.multi_level() {
            let Some((_, b)) = self.levels.level_bvh(a, ray, cone, tmax) else { continue };
            if b.any(ray, tmax, |id| self.test_prim(id, ray, tmax, skip).is_some()) {
                return true;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::BvhKind;
        use bcsdf::sampling::Rng;
    use bcsdf::Vec3;

    #[test]
    fn both_bvh_kinds_agree_on_a_fur_scene() {
        let a = crate::load::build_with("furball", BvhKind::Obvhs).unwrap();
        let b = crate::load::build_with("furball", BvhKind::Sah4).unwrap();
        assert_eq!(a.bvh().kind(), BvhKind::Obvhs);
        let mut rng = Rng::new(4);
        let mut hits = 0;
        for i in 0..3000 {
            let ray = if i % 2 == 0 {
                a.camera().ray(rng.uniform(), rng.uniform(), 1.0)
            } else {
                // Rays from inside the fur in random directions.
                let o = Vec3::new(rng.uniform() - 0.5, rng.uniform(), rng.uniform() - 0.5) * 0.12;
                let z = 1.0 - 2.0 * rng.uniform();
                let r = (1.0 - z * z).max(0.0).sqrt();
                let p = std::f64::consts::TAU * rng.uniform();
                Ray::new(o, Vec3::new(r * p.cos(), r * p.sin(), z))
            };
            let ha = a.intersect(&ray, &Skip::NONE).map(|h| h.t);
            let hb = b.intersect(&ray, &Skip::NONE).map(|h| h.t);
            assert_eq!(ha, hb, "ray {i}");
            hits += ha.is_some() as usize;
            for tmax in [f64::INFINITY, ha.unwrap_or(1.0) * 0.999] {
                assert_eq!(a.occluded(&ray, tmax, &Skip::NONE), b.occluded(&ray, tmax, &Skip::NONE), "ray {i}");
            }
        }
        assert!(hits > 1000);
    }
}
