//! Shadow rays through aggregated strands: the crossings of one shadow ray found in one traversal
//! per BVH, then decided in order.
//!
//! The estimate is delta tracking over the aggregates the ray crosses: each crossing lets it
//! through with probability A_d^c, anything opaque stops it, so the estimate is 1 or 0 and its
//! mean is the product of the crossings' A_d^c. Which hits are crossings depends on their order
//! (a hit is measured from the previous crossing, and a strand met again within four of its radii
//! of the previous crossing is the same crossing: [`Skip`]), so the walk keeps the nearest
//! [`ROOTS`] roots of the ray with every primitive in a sorted buffer. A closest-hit traversal
//! narrows its interval to the buffer's farthest root once the buffer is full, and to the first
//! opaque root, so it visits little more than one closest-hit query does. The roots are then
//! replayed under exactly the rules of a closest-hit step from crossing to crossing
//! (`integrator::transmittance_stepped`, which one traversal per crossing used to take): the
//! first trial that fails, or an opaque root, ends the estimate; the far wall of a strand the
//! ray entered on the way passes for certain ([`Entered`], as on a path). A ray that passes all
//! its buffered roots goes on from its last crossing with another walk.
//!
//! The one difference from the steps: with `lod`, each asset's level is chosen once per walk from
//! the cone state at the walk's origin, where a step chooses again after every crossing.

use super::query::Prim;
use super::{Scene, Skip, PLANE_BASE};
use crate::geometry::Ray;
use crate::light::Light;
use crate::lod::{exit_crossing, ConeState, Entered};
use bcsdf::aggregated::direct_transmission;
use bcsdf::sampling::Rng;

/// How many roots one walk keeps: enough that most shadow rays through fur are decided by their
/// first walk (a trial passes with A_d ≈ 0.3–0.7 for a full crossing).
const ROOTS: usize = 8;

/// One root of the ray with a primitive, with what the replay needs.
#[derive(Clone, Copy, Debug)]
struct Root {
    t: f64,
    prim: u32,
    /// The strand, or `NO_PRIM` for surfaces.
    strand: u32,
    /// Closes the buffer: nothing beyond it can matter (a surface, or a single fiber the first
    /// step does not skip).
    opaque: bool,
    /// The ray leaves the strand here (outward-facing wall of an aggregate).
    outward: bool,
    /// The strand's radius at the root, and cos(ray, strand axis): the partial crossing's chord.
    radius: f64,
    along: f64,
    /// The aggregate's N (0 for roots that stop the ray when accepted) and ρ.
    n: u32,
    rho: f64,
    /// Four times the segment's larger radius: the reach of the same-crossing rule.
    reach: f64,
    level: u8,
}

/// The nearest roots found so far, sorted by t; complete below `limit`.
struct Nearest {
    roots: [Option<Root>; ROOTS],
    len: usize,
    /// Every root nearer than this is in the buffer.
    limit: f64,
    /// The buffer ends at an opaque root or at tmax (not because it is full).
    closed: bool,
}

impl Nearest {
    fn new(tmax: f64) -> Self {
        Self { roots: [None; ROOTS], len: 0, limit: tmax, closed: true }
    }

    fn insert(&mut self, r: Root) {
        if !(r.t < self.limit) {
            return;
        }
        let mut i = self.len;
        while i > 0 && self.roots[i - 1].is_some_and(|q| q.t > r.t) {
            i -= 1;
        }
        let end = self.len.min(ROOTS - 1);
        for j in (i..end).rev() {
            self.roots[j + 1] = self.roots[j];
        }
        self.roots[i] = Some(r);
        self.len = (self.len + 1).min(ROOTS);
        if r.opaque {
            // Nothing beyond an opaque root matters: the replay ends there at the latest.
            self.len = i + 1;
            self.limit = r.t;
            self.closed = true;
        } else if self.len == ROOTS {
            self.limit = self.roots[ROOTS - 1].map_or(self.limit, |q| q.t);
            self.closed = false;
        }
    }
}

/// Where the replay stands: the distance of the last crossing and what the next must skip.
struct Chain {
    t: f64,
    skip: Skip,
    cone: ConeState,
    entered: Entered,
}

enum Verdict {
    Stopped,
    Passed,
    /// Every buffered root replayed; the ray goes on from the chain's last crossing.
    Continue,
}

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
        let (mut ray, mut chain) = (*ray, Chain { t: 0.0, skip: *skip, cone, entered: Entered::default() });
        loop {
            let nearest = self.nearest_roots(&ray, tmax, &chain);
            let before = chain.t;
            match replay(&nearest, &mut chain, rng) {
                Verdict::Stopped => return 0.0,
                Verdict::Passed => return 1.0,
                Verdict::Continue if chain.t > before => {
                    ray = Ray::new(ray.at(chain.t), ray.d);
                    tmax -= chain.t;
                    chain.t = 0.0;
                }
                // A full buffer with no crossing in it (every root skipped): step on instead.
                Verdict::Continue => return crate::integrator::stepped_from(self, &ray, tmax, &chain.skip, chain.cone, chain.entered, rng),
            }
        }
    }

    /// The nearest [`ROOTS`] roots of `ray` before `tmax` with every primitive, in one
    /// traversal per BVH.
    fn nearest_roots(&self, ray: &Ray, tmax: f64, chain: &Chain) -> Nearest {
        let mut nearest = Nearest::new(tmax);
        let skip = &chain.skip;
        let collect = |id: u32, level: u8, nearest: &mut Nearest| {
            let Prim::Segment(i) = self.prim(id) else {
                if let Some(t) = self.test_prim(id, ray, nearest.limit, skip) {
                    nearest.insert(Root { t, prim: id, strand: super::NO_PRIM, opaque: true, outward: false, radius: 0.0, along: 0.0, n: 0, rho: 0.0, reach: 0.0, level });
                }
                return;
            };
            let seg = &self.strands.segments[i];
            let roots = seg.intersect_both(ray, 0.0, nearest.limit);
            if roots[0].is_none() {
                return;
            }
            let strand = self.strands.seg_strand[i];
            let (n, rho) = self.aggregate_of(strand, id);
            let n = if n > 1 { n } else { 0 };
            let reach = 4.0 * seg.max_radius();
            // Both roots: a later step may start inside the segment and leave through the second.
            for h in roots.into_iter().flatten() {
                let skipped = id == skip.prim || (strand == skip.strand && h.t < skip.strand_t);
                let radius = seg.radius_at(h.v);
                let outward = n > 1 && h.normal.dot(ray.d) > 0.0;
                // A single fiber closes the buffer unless the first step skips it; a skipped one
                // stays a root that the replay may accept (and stop at) once the chain has moved
                // on.
                let opaque = n == 0 && !skipped;
                nearest.insert(Root { t: h.t, prim: id, strand, opaque, outward, radius, along: ray.d.dot(h.tangent), n, rho, reach, level });
                if opaque {
                    break;
                }
            }
        };
        let mut limit = tmax;
        self.bvh.closest(ray, &mut limit, |id, _| {
            collect(id, self.scene_bvh_level(id), &mut nearest);
            (nearest.limit < tmax).then_some(nearest.limit)
        });
        for a in self.levels.multi_level() {
            let Some((l, b)) = self.levels.level_bvh(a, ray, chain.cone, nearest.limit) else { continue };
            let (mut limit, start) = (nearest.limit, nearest.limit);
            b.closest(ray, &mut limit, |id, _| {
                collect(id, l as u8, &mut nearest);
                (nearest.limit < start).then_some(nearest.limit)
            });
        }
        nearest
    }
}

/// Decides the buffered roots in order under the rules of a closest-hit step (see the module
/// docs).
fn replay(nearest: &Nearest, chain: &mut Chain, rng: &mut Rng) -> Verdict {
    for r in nearest.roots[..nearest.len].iter().flatten() {
        let d = r.t - chain.t;
        if d <= 0.0 || r.prim == chain.skip.prim || (r.strand == chain.skip.strand && d < chain.skip.strand_t) {
            continue;
        }
        // Every root that is not an aggregate (N = 0 here) stops the ray once accepted.
        if r.n == 0 {
            return Verdict::Stopped;
        }
        let c = if r.outward { exit_crossing(d, r.radius, r.along) } else { 1.0 };
        if rng.uniform() >= chain.entered.pass_probability(r.strand, r.outward, direct_transmission(r.n as f64, r.rho), c) {
            return Verdict::Stopped;
        }
        chain.entered.passed(r.strand, r.outward);
        chain.cone = ConeState { path_len: chain.cone.path_len + d, floor: chain.cone.floor.max(r.level) };
        chain.t = r.t;
        chain.skip = Skip { prim: r.prim, strand: r.strand, strand_t: r.reach };
    }
    if nearest.closed { Verdict::Passed } else { Verdict::Continue }
}
