//! Straight lines through aggregated strands: what each root of a line with a strand's wall does
//! to the light along it, decided from that root and the line's origin alone.
//!
//! Light goes straight through an aggregated strand with probability A_d (its direct transport,
//! [`direct_transmission`]) per full crossing. A line is a ray from a scattering vertex (or the
//! camera) together with the pass-throughs that continue it. Each of its roots with a segment's
//! wall is, in order of the rules below:
//! - **skipped** when it belongs to the fiber the line leaves from (its [`Skip`]);
//! - **opaque** on a single fiber;
//! - **inside the strand** when it lies within another segment of the same strand (a joint of two
//!   segments, or the short fat segments of a coarse aggregate): no wall of the strand, so it
//!   passes;
//! - **an entry**, facing the line: A_d;
//! - **the far wall** of a strand the line entered, through the same segment or, when the line's
//!   origin is outside the strand, through any other: passes (the entry's A_d was for the chord);
//! - **a partial crossing** out of a strand the line started in: A_d^c with c the distance from
//!   the line's origin over the mean chord ([`exit_crossing`]).
//!
//! Since no rule depends on the other roots' order, a shadow ray can decide its roots in whatever
//! order a traversal meets them ([`Scene::transmittance_walk`]), and a path, which meets them in
//! order, gets the same product of pass probabilities (docs/lod.md, "Crossings along a line").

use super::query::Prim;
use super::{Hit, Scene, Skip};
use crate::geometry::{FiberHit, Ray};
use crate::lod::{crossing_transmission, exit_crossing};
use bcsdf::aggregated::direct_transmission;

/// What one root of a line with a fiber's wall does to the light along the line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Crossing {
    /// Not there for this line: the fiber it leaves from.
    Skipped,
    /// Stops the light: a single fiber (or a surface).
    Opaque,
    /// Lets the light through with this probability.
    Pass(f64),
}

/// A straight line: the ray it started as and what that ray left from.
#[derive(Clone, Copy, Debug)]
pub struct Line {
    pub ray: Ray,
    pub skip: Skip,
}

impl Scene {
    /// The rules of the module docs for the root `h` (distance `h.t` from the line's origin) of
    /// the line with segment `seg`, whose other root on the line is `other`.
    pub(crate) fn line_root(&self, line: &Line, seg: usize, h: &FiberHit, other: Option<&FiberHit>) -> Crossing {
        let strand = self.strands.seg_strand[seg];
        let skipped = |t: f64| seg as u32 == line.skip.prim || (strand == line.skip.strand && t < line.skip.strand_t);
        if skipped(h.t) {
            return Crossing::Skipped;
        }
        let (n, rho) = self.aggregate_of(strand, seg as u32);
        if n <= 1 {
            return Crossing::Opaque;
        }
        let d = line.ray.d;
        if self.strands.inside_near(seg, line.ray.at(h.t), true) {
            return Crossing::Pass(1.0);
        }
        let a_d = direct_transmission(n as f64, rho);
        if h.normal.dot(d) <= 0.0 {
            return Crossing::Pass(a_d);
        }
        if other.is_some_and(|o| o.t > 0.0 && o.t < h.t && o.normal.dot(d) < 0.0 && !skipped(o.t)) {
            return Crossing::Pass(1.0);
        }
        // Did the line start inside the strand? Probe just after its origin: the origin of a line
        // that leaves a strand's wall lies on that wall.
        let radius = self.strands.segments[seg].radius_at(h.v);
        let probe = line.ray.at((0.5 * h.t).min(1e-3 * radius));
        if self.strands.inside_near(seg, probe, false) {
            Crossing::Pass(crossing_transmission(a_d, exit_crossing(h.t, radius, d.dot(h.tangent))))
        } else {
            Crossing::Pass(1.0)
        }
    }

    /// [`Self::line_root`] for a hit that a query along `line` found at `t_line` from the line's
    /// origin (after pass-throughs, from a later point of the line).
    pub fn crossing_at(&self, line: &Line, hit: &Hit, t_line: f64) -> Crossing {
        let Prim::Segment(i) = self.prim(hit.prim) else { return Crossing::Opaque };
        let roots = self.strands.segments[i].intersect_both(&line.ray, 0.0, f64::INFINITY);
        let gap = |r: &Option<FiberHit>| r.map_or(f64::INFINITY, |h| (h.t - t_line).abs());
        let j = if gap(&roots[1]) < gap(&roots[0]) { 1 } else { 0 };
        match &roots[j] {
            Some(h) => self.line_root(line, i, h, roots[1 - j].as_ref()),
            // The line's own solve misses a hit the query found (a grazing ray, by rounding): an
            // entry, as the query saw it.
            None => {
                let strand = self.strands.seg_strand[i];
                match self.aggregate_of(strand, hit.prim) {
                    (n, rho) if n > 1 => Crossing::Pass(direct_transmission(n as f64, rho)),
                    _ => Crossing::Opaque,
                }
            }
        }
    }
}

/// A uniform number in [0, 1) that depends only on `seed` and the root's distance `t` along the
/// ray: the trial of a root is the same however often and in whatever order a traversal visits
/// it, and whatever the primitive's id (which the BVH build and the levels built decide).
pub(super) fn root_trial(seed: u64, t: f64) -> f64 {
    let mut z = seed ^ t.to_bits().wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::root_trial;

    #[test]
    fn root_trials_are_uniform_and_independent_of_the_visit() {
        // The same root gives the same trial; neighbouring distances and seeds give uniform,
        // uncorrelated ones (mean 1/2, variance 1/12, lag-one correlation 0 within 4 sigma).
        assert_eq!(root_trial(7, 0.125), root_trial(7, 0.125));
        let n = 200_000;
        let u: Vec<f64> = (0..n).map(|i| root_trial(12345 + (i / 1000) as u64, 1e-3 + 1e-9 * (i % 1000) as f64)).collect();
        assert!(u.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = u.iter().sum::<f64>() / n as f64;
        let var = u.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        let lag = u.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / (n - 1) as f64 / var;
        let sd_mean = (1.0 / 12.0 / n as f64).sqrt();
        assert!((mean - 0.5).abs() < 4.0 * sd_mean, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.002, "variance {var}");
        assert!(lag.abs() < 4.0 / (n as f64).sqrt(), "lag-one correlation {lag}");
    }
}
