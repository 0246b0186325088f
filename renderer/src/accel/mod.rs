//! The acceleration structure behind [`crate::scene::Scene`]: the `obvhs` crate's compressed
//! 8-wide BVH (PLOC build, parallel; the default) or our own binned-SAH build collapsed to a
//! 4-wide BVH ([`sah4`]), or, with the cargo feature `embree`, Intel Embree 3 with its cone
//! curves ([`embree`]). `renderer bench-bvh --bvh …` measures each on the same scene.

#[cfg(feature = "embree")]
pub mod embree;
pub mod sah4;

pub use sah4::BuildRef;
use sah4::{Bvh, Bvh4};
use crate::geometry::{Ray, Segment};
use glam::Vec3A;
use obvhs::aabb::Aabb;
use obvhs::cwbvh::builder::build_cwbvh;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray as ORay, RayHit};
use obvhs::{Boundable, BvhBuildParams};

/// Which builder makes the scene's BVH.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BvhKind {
    /// `obvhs` CWBVH (compressed 8-wide), PLOC "fast" build with reinsertion.
    #[default]
    Obvhs,
    /// Our binned-SAH binary build collapsed to 4-wide nodes.
    Sah4,
    /// Intel Embree 3: its BVH, its cone curves for fur segments (built with `--features embree`).
    #[cfg(feature = "embree")]
    Embree,
}

#[derive(Debug)]
pub enum Accel {
    Sah4(Bvh4),
    Cw(CwBvh),
    #[cfg(feature = "embree")]
    Embree(embree::EmbreeBvh),
}

struct Prim(Aabb);

impl Boundable for Prim {
    fn aabb(&self) -> Aabb {
        self.0
    }
}

impl Accel {
    /// Builds over `refs` on the current rayon pool. Primitive ids are `refs[i].id`; ids below
    /// `segments.len()` are the fur segments `segments[id]` (which Embree builds from).
    pub fn build(refs: Vec<BuildRef>, kind: BvhKind, segments: &[Segment]) -> Accel {
        if refs.is_empty() || kind == BvhKind::Sah4 {
            return Accel::Sah4(Bvh4::from_binary(Bvh::build(refs)));
        }
        #[cfg(feature = "embree")]
        if kind == BvhKind::Embree {
            return Accel::Embree(embree::EmbreeBvh::build(&refs, segments));
        }
        let _ = segments;
        let prims: Vec<Prim> = refs
            .iter()
            .map(|r| {
                // Same relative padding as our own builder (f32 traversal vs f64 primitives).
                let pad = |v: f32| 1e-6 * (1.0 + v.abs());
                let lo = Vec3A::new(r.min[0] - pad(r.min[0]), r.min[1] - pad(r.min[1]), r.min[2] - pad(r.min[2]));
                let hi = Vec3A::new(r.max[0] + pad(r.max[0]), r.max[1] + pad(r.max[1]), r.max[2] + pad(r.max[2]));
                Prim(Aabb::new(lo, hi))
            })
            .collect();
        let mut core = std::time::Duration::ZERO;
        let mut cw = build_cwbvh(&prims, BvhBuildParams::fast_build(), &mut core);
        // Boxes that all overlap (fibers far thicker than the scene) can build a tree deeper than
        // obvhs's fixed traversal stack, which would drop nodes silently: our own BVH then.
        if !cw.fits_traversal_stack() {
            return Accel::Sah4(Bvh4::from_binary(Bvh::build(refs)));
        }
        // obvhs reports leaf slots in `primitive_indices`, indexing `prims`; map them to our ids.
        for p in cw.primitive_indices.iter_mut() {
            *p = refs[*p as usize].id;
        }
        Accel::Cw(cw)
    }

    pub fn kind(&self) -> BvhKind {
        match self {
            Accel::Sah4(_) => BvhKind::Sah4,
            Accel::Cw(_) => BvhKind::Obvhs,
            #[cfg(feature = "embree")]
            Accel::Embree(_) => BvhKind::Embree,
        }
    }

    /// Primitive ids in leaf order (each id once).
    pub fn prims_mut(&mut self) -> &mut Vec<u32> {
        match self {
            Accel::Sah4(b) => &mut b.prims,
            Accel::Cw(c) => &mut c.primitive_indices,
            #[cfg(feature = "embree")]
            Accel::Embree(e) => e.prims_mut(),
        }
    }

    pub fn node_count(&self) -> usize {
        match self {
            Accel::Sah4(b) => b.nodes.len(),
            Accel::Cw(c) => c.nodes.len(),
            // Embree does not report its nodes.
            #[cfg(feature = "embree")]
            Accel::Embree(_) => 0,
        }
    }

    /// Heap bytes of nodes and primitive indices.
    pub fn bytes(&self) -> usize {
        match self {
            Accel::Sah4(b) => b.bytes(),
            Accel::Cw(c) => {
                c.nodes.len() * std::mem::size_of_val(&c.nodes[0]) + c.primitive_indices.len() * 4
            }
            #[cfg(feature = "embree")]
            Accel::Embree(e) => e.bytes(),
        }
    }

    fn oray(ray: &Ray, tmax: f64) -> ORay {
        let tm = if tmax.is_finite() { tmax as f32 } else { f32::INFINITY };
        ORay::new(
            Vec3A::new(ray.o.x as f32, ray.o.y as f32, ray.o.z as f32),
            Vec3A::new(ray.d.x as f32, ray.d.y as f32, ray.d.z as f32),
            0.0,
            tm,
        )
    }

    /// Closest hit: `hit(id, tmax)` returns the primitive's distance if nearer than `tmax`.
    #[inline]
    pub fn closest<F: FnMut(u32, f64) -> Option<f64>>(&self, ray: &Ray, tmax: &mut f64, mut hit: F) -> Option<u32> {
        match self {
            Accel::Sah4(b) => b.closest(ray, tmax, hit),
            Accel::Cw(c) => {
                let mut best = None;
                let mut best_t = *tmax;
                let mut rh = RayHit::none();
                c.ray_traverse(Self::oray(ray, *tmax), &mut rh, |r, slot| {
                    let id = c.primitive_indices[slot];
                    let limit = best_t.min(r.tmax as f64 * (1.0 + 1e-6));
                    match hit(id, limit) {
                        Some(t) if t < best_t => {
                            best_t = t;
                            best = Some(id);
                            t as f32
                        }
                        _ => f32::INFINITY,
                    }
                });
                *tmax = best_t;
                best
            }
            #[cfg(feature = "embree")]
            Accel::Embree(e) => e.closest(ray, tmax, hit),
        }
    }

    /// Whether `hit(id)` holds for any primitive whose box the ray meets before `tmax`.
    #[inline]
    pub fn any<F: FnMut(u32) -> bool>(&self, ray: &Ray, tmax: f64, mut hit: F) -> bool {
        match self {
            Accel::Sah4(b) => b.any(ray, tmax, hit),
            Accel::Cw(c) => {
                let oray = Self::oray(ray, tmax);
                !c.ray_traverse_miss(oray, |_, slot| if hit(c.primitive_indices[slot]) { 0.0 } else { f32::INFINITY })
            }
            #[cfg(feature = "embree")]
            Accel::Embree(e) => e.any(ray, tmax, hit),
        }
    }
}
